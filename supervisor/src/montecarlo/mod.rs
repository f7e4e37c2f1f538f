//! `antiskid montecarlo`: stops drawn at random from a documented distribution (`[montecarlo]`
//! of the config, [`draw`]), each run with the controller and with the causal reference
//! (`oracle-causal`, see `antiskid_reference`) on the same draw, on every core; the results as
//! one line per stop (`cases.jsonl`), a report with exact bounds and quantiles ([`report`]), and
//! every failing or worst stop as a scenario file that `antiskid simulate --config` reproduces.
//!
//! Every stop is a pure function of the base config, the seed and its index, so a shard
//! (`--shard K/M`: the stops whose index is `K − 1` modulo `M`) is a deterministic part of the
//! same draw, and [`merge`] joins shards into the files of the unsharded run, byte for byte.
//!
//! A run's directory: `plan.json` (seed, stops, controller, shard), `montecarlo.toml` (the base
//! config, resolved), `cases.jsonl`, `report.json`, `report.md`, `figures/gap.png`,
//! `worst/mc-SEED-INDEX.toml`.

pub mod draw;
pub mod report;
pub mod shrink;

use crate::batch;
use antiskid_config::{Config, ControllerName};
use antiskid_pipeline::simulate;
use serde::{Deserialize, Deserializer, Serialize};
use std::path::Path;

pub use draw::{DrawFacts, Drawn};

/// Which part of the draw a run computes: the stops whose index is `k − 1` modulo `m`
/// (`1 <= k <= m`; `1/1` is the whole draw).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Shard {
    pub k: u64,
    pub m: u64,
}

impl Shard {
    pub const WHOLE: Shard = Shard { k: 1, m: 1 };

    /// `K/M`, with `1 <= K <= M` (an error names the rule).
    pub fn parse(s: &str) -> Result<Self, String> {
        let bad = || format!("--shard {s}: must be K/M with 1 <= K <= M (e.g. 2/8)");
        let (k, m) = s.split_once('/').ok_or_else(bad)?;
        let (k, m): (u64, u64) = (k.trim().parse().map_err(|_| bad())?, m.trim().parse().map_err(|_| bad())?);
        if k == 0 || k > m {
            return Err(bad());
        }
        Ok(Self { k, m })
    }

    /// The indices of `0..stops` in this shard, in order.
    pub fn indices(&self, stops: u64) -> Vec<u64> {
        (self.k - 1..stops).step_by(self.m as usize).collect()
    }
}

impl std::fmt::Display for Shard {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}/{}", self.k, self.m)
    }
}

/// What a run is: `plan.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Plan {
    pub seed: u64,
    pub stops: u64,
    pub controller: String,
    pub shard: Shard,
    /// How many failing stops are shrunk ([`shrink`]): the worst first.
    pub shrink: usize,
}

impl Plan {
    /// The controller the plan names.
    pub fn controller(&self) -> Result<ControllerName, String> {
        ControllerName::parse(&self.controller).ok_or_else(|| format!("unknown controller {}", self.controller))
    }
}

/// One stop: the draw and how the controller did against the causal reference on it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Case {
    pub index: u64,
    pub scenario: String,
    pub draw: DrawFacts,
    #[serde(flatten)]
    pub outcome: Outcome,
}

impl Case {
    /// Whether the stop fails outright (the report's targets are over all stops; these fail
    /// each on its own): a lock the reference avoids, no stop, a speed that rises, or an
    /// efficiency more than [`report::WORST_GAP_PP`] below the reference's.
    pub fn fails(&self) -> bool {
        shrink::Failure::of(&self.outcome).is_some()
    }
}

/// How the controller did against the causal reference on one config.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Outcome {
    pub stopped: bool,
    pub reference_stopped: bool,
    /// Slip efficiency of eq. (20), a fraction (the controller's and the reference's).
    #[serde(deserialize_with = "nan_or")]
    pub efficiency: f64,
    #[serde(deserialize_with = "nan_or")]
    pub reference_efficiency: f64,
    /// `(reference_efficiency − efficiency) × 100`: percentage points below the reference
    /// (negative: above it).
    #[serde(deserialize_with = "nan_or")]
    pub gap_pp: f64,
    #[serde(deserialize_with = "nan_or")]
    pub stop_distance_m: f64,
    #[serde(deserialize_with = "nan_or")]
    pub reference_stop_distance_m: f64,
    /// `stop_distance_m / reference_stop_distance_m`.
    #[serde(deserialize_with = "nan_or")]
    pub stop_ratio: f64,
    #[serde(deserialize_with = "nan_or")]
    pub stop_time_s: f64,
    pub locked_wheel_events: u32,
    pub reference_locked_wheel_events: u32,
    /// Lock events beyond the reference's (0 when there are no more).
    pub avoidable_locked_wheel_events: u32,
    #[serde(deserialize_with = "nan_or")]
    pub peak_slip: f64,
    /// Share of samples at which the identifier reported the true surface.
    #[serde(deserialize_with = "nan_or")]
    pub identification_accuracy: f64,
    /// The speed rose over some control period (a braking stop never speeds up).
    pub speeds_up: bool,
    /// The stop ran to `simulation.max_time_s` without reaching the stop speed.
    pub ended_at_max_time: bool,
    pub solver_fallbacks: u64,
}

/// NaN is written as `null` by JSON; read it back as NaN.
fn nan_or<'de, D: Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
    Ok(Option::<f64>::deserialize(d)?.unwrap_or(f64::NAN))
}

/// The controller's stop and the reference's on `cfg` (its `controller.name` set to `controller`).
pub fn outcome(cfg: &Config, controller: ControllerName) -> Outcome {
    let mut cfg = cfg.clone();
    cfg.controller.name = controller;
    let run = simulate(&cfg, controller, &mut |_| {});
    let reference = simulate(&cfg, ControllerName::OracleCausal, &mut |_| {});
    let (m, r) = (&run.metrics, &reference.metrics);
    Outcome {
        stopped: m.stopped,
        reference_stopped: r.stopped,
        efficiency: m.efficiency,
        reference_efficiency: r.efficiency,
        gap_pp: (r.efficiency - m.efficiency) * 100.0,
        stop_distance_m: m.stop_distance_m,
        reference_stop_distance_m: r.stop_distance_m,
        stop_ratio: m.stop_distance_m / r.stop_distance_m,
        stop_time_s: m.stop_time_s,
        locked_wheel_events: m.locked_wheel_events,
        reference_locked_wheel_events: r.locked_wheel_events,
        avoidable_locked_wheel_events: m.locked_wheel_events.saturating_sub(r.locked_wheel_events),
        peak_slip: m.peak_slip,
        identification_accuracy: m.identification_accuracy,
        speeds_up: crate::output::speeds_up(&run),
        ended_at_max_time: crate::output::ended_at_max_time(&run, &cfg),
        solver_fallbacks: run.rows.iter().filter(|r| r.solver_fallback).count() as u64,
    }
}

/// Stop `index` of `seed` from `base`: the controller's stop and the reference's on one draw.
pub fn run_case(base: &Config, seed: u64, index: u64, controller: ControllerName) -> Result<Case, String> {
    let Drawn { cfg, facts } =
        draw::draw(base, seed, index).map_err(|e| format!("stop {index}: the draw is not a valid config: {e}"))?;
    Ok(Case { index, scenario: cfg.scenario.clone(), draw: facts, outcome: outcome(&cfg, controller) })
}

/// The scenario file of stop `index`: its config (controller set) headed by why it is there.
pub fn scenario_file(base: &Config, plan: &Plan, case: &Case, why: &str) -> Result<String, String> {
    let Drawn { mut cfg, .. } = draw::draw(base, plan.seed, case.index).map_err(|e| e.to_string())?;
    cfg.controller.name = plan.controller()?;
    Ok(format!(
        "# Monte Carlo stop {} of seed {} ({}): {why}.\n# `antiskid simulate --config THIS_FILE` runs it again, bit for bit.\n\n{}",
        case.index,
        plan.seed,
        plan.controller,
        cfg.to_toml_string()
    ))
}

/// Run the stops of `plan` (on the current rayon pool, with a progress bar) and write the run's
/// directory `out` (module docs).
pub fn run(base: &Config, plan: &Plan, out: &Path) -> Result<report::Report, String> {
    let controller = plan.controller()?;
    let indices = plan.shard.indices(plan.stops);
    let label = format!("montecarlo {} {}", plan.controller, plan.shard);
    let cases: Vec<Result<Case, String>> =
        batch::par_map(&label, &indices, |&i| run_case(base, plan.seed, i, controller));
    let cases: Vec<Case> = cases.into_iter().collect::<Result<_, _>>()?;
    write_dir(base, plan, &cases, out)
}

/// Write a run's directory from its cases (sorted by index): what [`run`] and [`merge`] share.
fn write_dir(base: &Config, plan: &Plan, cases: &[Case], out: &Path) -> Result<report::Report, String> {
    let io = |what: &str, p: &Path| {
        let p = p.display().to_string();
        let what = what.to_string();
        move |e: std::io::Error| format!("cannot write {what} {p}: {e}")
    };
    std::fs::create_dir_all(out.join("figures")).map_err(io("the directory", &out.join("figures")))?;
    let plan_json = serde_json::to_string_pretty(plan).map_err(|e| e.to_string())? + "\n";
    std::fs::write(out.join("plan.json"), plan_json).map_err(io("the plan", &out.join("plan.json")))?;
    std::fs::write(out.join("montecarlo.toml"), base.to_toml_string())
        .map_err(io("the base config", &out.join("montecarlo.toml")))?;
    let mut lines = String::new();
    for c in cases {
        lines += &serde_json::to_string(c).map_err(|e| e.to_string())?;
        lines.push('\n');
    }
    std::fs::write(out.join("cases.jsonl"), lines).map_err(io("the cases", &out.join("cases.jsonl")))?;
    let rep = report::Report::of(plan, cases);
    let json = serde_json::to_string_pretty(&rep).map_err(|e| e.to_string())? + "\n";
    std::fs::write(out.join("report.json"), json).map_err(io("the report", &out.join("report.json")))?;
    std::fs::write(out.join("report.md"), rep.markdown(plan)).map_err(io("the report", &out.join("report.md")))?;
    let worst = out.join("worst");
    if worst.exists() {
        std::fs::remove_dir_all(&worst).map_err(io("(removing) the worst cases", &worst))?;
    }
    if !rep.written.is_empty() {
        std::fs::create_dir_all(&worst).map_err(io("the directory", &worst))?;
    }
    for w in &rep.written {
        let case = cases.iter().find(|c| c.index == w.index).expect("a written case is a case of the run");
        let text = scenario_file(base, plan, case, &w.why)?;
        let path = worst.join(format!("{}.toml", case.scenario));
        std::fs::write(&path, text).map_err(io("a worst case", &path))?;
    }
    for (case, shrunk, failure) in shrunk_cases(base, plan, cases)? {
        let o = &shrunk.outcome;
        let text = format!(
            "# Monte Carlo stop {} of seed {} ({}), shrunk in {} candidate stops to the simplest scenario that still\n# fails with {}: gap {:.4} pp, {} avoidable lock events, stop ratio {:.4}.\n# `antiskid simulate --config THIS_FILE` runs it.\n\n{}",
            case.index,
            plan.seed,
            plan.controller,
            shrunk.tries,
            failure.name(),
            o.gap_pp,
            o.avoidable_locked_wheel_events,
            o.stop_ratio,
            shrunk.cfg.to_toml_string()
        );
        let path = worst.join(format!("{}.shrunk.toml", case.scenario));
        std::fs::write(&path, text).map_err(io("a shrunk case", &path))?;
    }
    crate::plots::montecarlo_figure(&out.join("figures/gap.png"), plan, cases)?;
    Ok(rep)
}

/// The failing stops to shrink, the worst first (avoidable lock events, then the gap; ties by
/// index), at most `plan.shrink` of them, each shrunk on the rayon pool.
fn shrunk_cases<'a>(
    base: &Config,
    plan: &Plan,
    cases: &'a [Case],
) -> Result<Vec<(&'a Case, shrink::Shrunk, shrink::Failure)>, String> {
    let controller = plan.controller()?;
    let mut failing: Vec<&Case> = cases.iter().filter(|c| c.fails()).collect();
    let severity = |c: &Case| (c.outcome.avoidable_locked_wheel_events, c.outcome.gap_pp);
    failing.sort_by(|a, b| {
        let (sa, sb) = (severity(a), severity(b));
        sb.0.cmp(&sa.0).then(sb.1.total_cmp(&sa.1)).then(a.index.cmp(&b.index))
    });
    failing.truncate(plan.shrink);
    let drawn: Vec<(&Case, Config)> = failing
        .into_iter()
        .map(|c| draw::draw(base, plan.seed, c.index).map(|d| (c, d.cfg)).map_err(|e| e.to_string()))
        .collect::<Result<_, _>>()?;
    let label = format!("shrinking {} failing stop(s)", drawn.len());
    if !drawn.is_empty() {
        crate::esayln!("{label} (up to {} candidate stops each)", shrink::MAX_TRIES);
    }
    Ok(batch::par_map(&label, &drawn, |(case, cfg)| {
        let failure = shrink::Failure::of(&case.outcome).expect("a failing stop");
        (*case, shrink::shrink(cfg, base, controller, failure, case.outcome.clone()), failure)
    }))
}

/// One shard's directory as read back.
struct ShardDir {
    plan: Plan,
    base_text: String,
    cases: Vec<Case>,
}

fn read_shard(dir: &Path) -> Result<ShardDir, String> {
    let read = |name: &str| {
        let p = dir.join(name);
        std::fs::read_to_string(&p).map_err(|e| format!("cannot read {}: {e}", p.display()))
    };
    let plan: Plan =
        serde_json::from_str(&read("plan.json")?).map_err(|e| format!("{}/plan.json: {e}", dir.display()))?;
    let base_text = read("montecarlo.toml")?;
    let cases = read("cases.jsonl")?
        .lines()
        .enumerate()
        .map(|(n, l)| serde_json::from_str(l).map_err(|e| format!("{}/cases.jsonl line {}: {e}", dir.display(), n + 1)))
        .collect::<Result<Vec<Case>, String>>()?;
    Ok(ShardDir { plan, base_text, cases })
}

/// Join the shard directories `dirs` of one draw (the same seed, stops, controller and base
/// config; shards `1/M` to `M/M`, each once) into `out`: the files an unsharded run of the
/// same draw writes, byte for byte. Errors name the directory and the rule (bad input).
pub fn merge(dirs: &[&Path], out: &Path) -> Result<report::Report, String> {
    let shards = dirs.iter().map(|d| read_shard(d)).collect::<Result<Vec<_>, _>>()?;
    let first = shards.first().ok_or("merge needs at least one shard directory")?;
    let m = first.plan.shard.m;
    let mut seen = vec![false; m as usize];
    for (s, dir) in shards.iter().zip(dirs) {
        let p = &s.plan;
        let same = p.seed == first.plan.seed
            && p.stops == first.plan.stops
            && p.controller == first.plan.controller
            && p.shrink == first.plan.shrink;
        if !same || p.shard.m != m || s.base_text != first.base_text {
            return Err(format!(
                "{}: not a shard of the same draw as {} (seed, stops, controller, shrink, shard count and montecarlo.toml must agree)",
                dir.display(),
                dirs[0].display()
            ));
        }
        let k = p.shard.k as usize;
        if std::mem::replace(&mut seen[k - 1], true) {
            return Err(format!("{}: shard {} is given twice", dir.display(), p.shard));
        }
    }
    if let Some(k) = seen.iter().position(|s| !s) {
        return Err(format!("shard {}/{m} is missing", k + 1));
    }
    let mut cases: Vec<Case> = shards.iter().flat_map(|s| s.cases.iter().cloned()).collect();
    cases.sort_by_key(|c| c.index);
    let complete = cases.len() as u64 == first.plan.stops && cases.iter().enumerate().all(|(i, c)| c.index == i as u64);
    if !complete {
        return Err(format!(
            "the shards hold {} stops, not the {} of the plan, each once (a shard that did not finish?)",
            cases.len(),
            first.plan.stops
        ));
    }
    let base = Config::from_toml_str(&first.base_text).map_err(|e| format!("montecarlo.toml: {e}"))?;
    let plan = Plan { shard: Shard::WHOLE, ..first.plan.clone() };
    write_dir(&base, &plan, &cases, out)
}
