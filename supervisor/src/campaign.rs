//! `antiskid campaign`: the paper's experiments, the sweeps behind the choices the paper leaves
//! open, and their figures.
//!
//! 1. Mixed runway (Figs. 8–13): slip-NMPC with ideal and identified surface, MSD-PBM,
//!    MSD-NMPC with P = 2e-7 and 2e-6, the oracle and constant torque.
//! 2. Measurement noise (Figs. 14–17): slip-NMPC and MSD-NMPC on the dry and the mixed runway
//!    with noise, against the same runs without.
//! 3. Sweeps on the mixed runway: α of the MSD-NMPC (with and without noise), the identification
//!    window T, the move-penalty unit, and real-time iteration against converged SQP.

use crate::output::{References, Summary, write_trace};
use crate::plots;
use antiskid_config::{Config, ControllerName, RunwayConfig, SegmentConfig};
use antiskid_nmpc::nmpc::SqpMode;
use antiskid_pipeline::{Run, simulate};
use serde::Serialize;
use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// One run of the campaign, as `results.json` lists it.
#[derive(Clone, Debug, Serialize)]
pub struct RunResult {
    pub name: String,
    pub group: String,
    pub controller: String,
    pub scenario: String,
    pub identification: String,
    pub noise: bool,
    #[serde(rename = "P")]
    pub p: Option<f64>,
    pub alpha: f64,
    pub efficiency: f64,
    pub stop_distance_m: f64,
    pub oracle_stop_distance_m: f64,
    pub stop_distance_ratio: f64,
    pub peak_slip: f64,
    pub overshoot_after_change: f64,
    pub torque_rms_rate: f64,
    pub identification_accuracy: f64,
    pub identification_lag_s: Option<f64>,
    pub locked_wheel_events: u32,
    pub solver_fallbacks: u64,
    pub sqp_iterations_max: u32,
    pub trace: String,
}

/// A run to do: a name, a config and a controller.
struct Job {
    name: String,
    group: &'static str,
    cfg: Config,
    controller: ControllerName,
    figure: bool,
}

fn with_runway(cfg: &Config, scenario: &str, segments: Vec<SegmentConfig>, noise: bool) -> Config {
    let mut c = cfg.clone();
    c.scenario = scenario.into();
    c.runway = RunwayConfig { segments };
    c.sensors.noise.enabled = noise;
    c
}

fn seg(surface: &str, end_s: Option<f64>) -> SegmentConfig {
    SegmentConfig::uniform(surface, end_s)
}

fn jobs(base: &Config) -> Vec<Job> {
    let mixed = with_runway(base, "mixed", base.runway.segments.clone(), false);
    let mixed_noise = with_runway(base, "mixed-noise", base.runway.segments.clone(), true);
    let dry = with_runway(base, "dry", vec![seg("dry", None)], false);
    let dry_noise = with_runway(base, "dry-noise", vec![seg("dry", None)], true);
    let mut out = Vec::new();
    let mut job = |name: String, group: &'static str, cfg: Config, controller: ControllerName, figure: bool| {
        out.push(Job { name, group, cfg, controller, figure })
    };
    let ideal = |c: &Config| {
        let mut c = c.clone();
        c.controller.ideal_identification = true;
        c
    };
    let with_p = |c: &Config, p: f64| {
        let mut c = c.clone();
        c.controller.nmpc.p = p;
        c
    };
    use ControllerName as C;
    // 1. mixed runway
    job("slip-nmpc-ideal".into(), "mixed", ideal(&mixed), C::SlipNmpc, true);
    job("slip-nmpc".into(), "mixed", mixed.clone(), C::SlipNmpc, true);
    job("msd-pbm".into(), "mixed", mixed.clone(), C::MsdPbm, true);
    job("msd-nmpc-P2e-7".into(), "mixed", with_p(&mixed, 2e-7), C::MsdNmpc, true);
    job("msd-nmpc-P2e-6".into(), "mixed", with_p(&mixed, 2e-6), C::MsdNmpc, true);
    job("oracle".into(), "mixed", mixed.clone(), C::Oracle, true);
    job("constant".into(), "mixed", mixed.clone(), C::Constant, true);
    // 2. noise
    for (scen, clean, noisy) in [("dry", &dry, &dry_noise), ("mixed", &mixed, &mixed_noise)] {
        for c in [C::SlipNmpc, C::MsdNmpc] {
            if scen == "dry" {
                job(format!("{}-{scen}", c.as_str()), "noise", clean.clone(), c, false);
            }
            job(format!("{}-{scen}-noise", c.as_str()), "noise", noisy.clone(), c, true);
        }
    }
    // 2b. the same with the raw measured ground speed (no observer), as the paper's estimator
    for (scen, noisy) in [("dry", &dry_noise), ("mixed", &mixed_noise)] {
        for c in [C::SlipNmpc, C::MsdNmpc] {
            let mut n = noisy.clone();
            n.estimator.speed_observer_gain = 1.0;
            job(format!("{}-{scen}-noise-raw-speed", c.as_str()), "noise-raw", n, c, false);
        }
    }
    // 3. sweeps
    for a in [0.0, 0.25, 0.5, 0.75, 1.0] {
        let mut c = mixed.clone();
        c.controller.alpha = a;
        job(format!("alpha-{a}"), "alpha", c.clone(), C::MsdNmpc, false);
        c.sensors.noise.enabled = true;
        c.scenario = "mixed-noise".into();
        job(format!("alpha-{a}-noise"), "alpha-noise", c, C::MsdNmpc, false);
    }
    for t in [0.025, 0.05, 0.1, 0.2] {
        let mut c = mixed.clone();
        c.identifier.window_s = t;
        job(format!("window-{t}"), "window", c, C::MsdNmpc, false);
    }
    for u in [1.0, 100.0, 1000.0, 10_000.0] {
        for p in [2e-7, 2e-6] {
            let mut c = with_p(&mixed, p);
            c.controller.nmpc.move_unit_nm = u;
            job(format!("unit-{u}-P{p:e}"), "move-unit", c, C::MsdNmpc, false);
        }
    }
    for mode in [SqpMode::Rti, SqpMode::Converged] {
        let mut c = mixed.clone();
        c.controller.nmpc.sqp = mode;
        let m = if mode == SqpMode::Rti { "rti" } else { "converged" };
        job(format!("sqp-{m}"), "sqp", c, C::MsdNmpc, false);
    }
    out
}

/// Run the campaign into `dir`: every stop, then the references of each runway, on all cores
/// ([`crate::batch`]: the same results as one after the other), then the files in order.
pub fn run(base: &Config, dir: &Path) -> Result<Vec<RunResult>, String> {
    let runs_dir = dir.join("runs");
    let fig_dir = dir.join("figures");
    std::fs::create_dir_all(&runs_dir).map_err(|e| format!("cannot create {}: {e}", runs_dir.display()))?;
    std::fs::create_dir_all(&fig_dir).map_err(|e| format!("cannot create {}: {e}", fig_dir.display()))?;
    let jobs = jobs(base);
    let key = |job: &Job| format!("{}|{:?}", job.cfg.scenario, job.cfg.runway);
    let runs = crate::batch::par_map("campaign: stops", &jobs, |job| {
        let mut cfg = job.cfg.clone();
        cfg.controller.name = job.controller;
        simulate(&cfg, job.controller, &mut |_| {})
    });
    // the references of each runway, from the first job on it (a run of a reference is reused)
    let mut firsts: Vec<usize> = Vec::new();
    for (i, job) in jobs.iter().enumerate() {
        if !firsts.iter().any(|&f| key(&jobs[f]) == key(job)) {
            firsts.push(i);
        }
    }
    let measured =
        crate::batch::par_map("campaign: references", &firsts, |&i| References::measure(&jobs[i].cfg, &runs[i]));
    let references: BTreeMap<String, References> =
        firsts.iter().zip(measured).map(|(&i, r)| (key(&jobs[i]), r)).collect();
    let mut results = Vec::new();
    let mut kept: BTreeMap<String, Run> = BTreeMap::new();
    let mut figures: Vec<String> = Vec::new();
    for (job, r) in jobs.iter().zip(runs) {
        let mut cfg = job.cfg.clone();
        cfg.controller.name = job.controller;
        let refs = &references[&key(job)];
        let run_dir = runs_dir.join(&job.name);
        std::fs::create_dir_all(&run_dir).map_err(|e| format!("cannot create {}: {e}", run_dir.display()))?;
        let trace = run_dir.join("trace.csv");
        write_trace(&trace, &r).map_err(|e| format!("cannot write {}: {e}", trace.display()))?;
        let s = Summary::new(&r, &cfg, refs);
        s.write(&run_dir.join("summary.json")).map_err(|e| format!("cannot write summary: {e}"))?;
        if job.figure {
            let title = format!("{} on {} ({})", job.controller.as_str(), cfg.scenario, s.identification);
            plots::run_figure(&fig_dir.join(format!("{}.png", job.name)), &title, &r)?;
            figures.push(job.name.clone());
        }
        let trace_name = trace.strip_prefix(dir).unwrap_or(&trace).display().to_string();
        results.push(RunResult::of(job, &s, trace_name));
        if job.name == "msd-nmpc-dry-noise" {
            kept.insert(job.name.clone(), r);
        }
    }
    summary_figures(base, &fig_dir, &results, kept.get("msd-nmpc-dry-noise"))?;
    let json = serde_json::to_string_pretty(&results).map_err(|e| e.to_string())?;
    std::fs::write(dir.join("results.json"), json + "\n").map_err(|e| format!("cannot write results.json: {e}"))?;
    std::fs::write(dir.join("results.md"), markdown(&results, &figures))
        .map_err(|e| format!("cannot write results.md: {e}"))?;
    Ok(results)
}

/// The campaign's summary figures in `fig_dir`: the noise signals of the noisy dry stop (cf.
/// Fig. 14) and the efficiency bars of the mixed runway and of the noise group (cf. Figs. 13, 17).
fn summary_figures(base: &Config, fig_dir: &Path, results: &[RunResult], noisy: Option<&Run>) -> Result<(), String> {
    if let Some(noisy) = noisy {
        let scale = base.aircraft.wheel_radius_m / (base.aircraft.gravity_mps2 * base.simulation.control_period_s);
        plots::noise_figure(
            &fig_dir.join("noise-signals.png"),
            "measurement noise, dry runway, MSD-NMPC (cf. Fig. 14)",
            noisy,
            scale,
        )?;
    }
    let eff = |group: &str| -> Vec<(String, f64)> {
        results.iter().filter(|r| r.group == group).map(|r| (r.name.clone(), r.efficiency * 100.0)).collect()
    };
    let mixed = eff("mixed");
    plots::bars(
        &fig_dir.join("efficiency-mixed.png"),
        "slip efficiency on the mixed runway (cf. Fig. 13)",
        "efficiency (%)",
        &mixed,
        plots::bar_range(mixed.iter().map(|x| x.1)),
    )?;
    let noise = eff("noise");
    plots::bars(
        &fig_dir.join("efficiency-noise.png"),
        "slip efficiency with and without noise (cf. Fig. 17)",
        "efficiency (%)",
        &noise,
        plots::bar_range(noise.iter().map(|x| x.1)),
    )?;
    Ok(())
}

impl RunResult {
    /// The row of `job`'s stop, from its summary `s`; its trace at `trace` (relative to the
    /// campaign's directory).
    fn of(job: &Job, s: &Summary, trace: String) -> Self {
        RunResult {
            name: job.name.clone(),
            group: job.group.into(),
            controller: s.controller.clone(),
            scenario: s.scenario.clone(),
            identification: s.identification.clone(),
            noise: s.noise,
            p: s.p_weight,
            alpha: s.alpha,
            efficiency: s.efficiency,
            stop_distance_m: s.stop_distance_m,
            oracle_stop_distance_m: s.oracle_stop_distance_m,
            stop_distance_ratio: s.stop_distance_ratio,
            peak_slip: s.peak_slip,
            overshoot_after_change: s.overshoot_after_change,
            torque_rms_rate: s.torque_rms_rate_nm_per_s,
            identification_accuracy: s.identification_accuracy,
            identification_lag_s: s.identification_lag_s,
            locked_wheel_events: s.locked_wheel_events,
            solver_fallbacks: s.solver_fallbacks,
            sqp_iterations_max: s.sqp_iterations_max,
            trace,
        }
    }
}

fn opt(x: Option<f64>, digits: usize) -> String {
    x.map_or("–".into(), |v| format!("{v:.digits$}"))
}

/// The results as Markdown tables, one per group.
/// `results.md`: the tables of every group, then the figures (the bars, the noise signals, and
/// the runs in `figures`, by name).
pub fn markdown(results: &[RunResult], figures: &[String]) -> String {
    let mut s = String::from(
        "# antiskid campaign results\n\nEvery figure below was measured by `antiskid campaign` on simulated time (5 ms control period); stop distances are compared with the oracle on the same runway. Traces: `runs/NAME/trace.csv`; figures: `figures/`.\n",
    );
    let groups = [
        ("mixed", "Mixed runway (dry 0–5 s, wet 5–10 s, ice after), no noise — Figs. 8–13"),
        ("noise", "Measurement noise — Figs. 14–17"),
        ("noise-raw", "Measurement noise with the raw measured ground speed (observer off)"),
        ("alpha", "α sweep, MSD-NMPC, mixed runway"),
        ("alpha-noise", "α sweep, MSD-NMPC, mixed runway with noise"),
        ("window", "Identification window T, MSD-NMPC, mixed runway"),
        ("move-unit", "Torque unit of the move penalty, MSD-NMPC, mixed runway"),
        ("sqp", "Real-time iteration against converged SQP, MSD-NMPC, mixed runway"),
    ];
    for (g, title) in groups {
        let _ = writeln!(s, "\n## {title}\n");
        s += "| run | controller | identification | noise | P | α | efficiency % | stop m | oracle m | ratio | peak slip | overshoot | RMS dT/dt kN·m/s | ident. % | lag s | locked | fallbacks |\n";
        s += "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|\n";
        for r in results.iter().filter(|r| r.group == g) {
            let _ = writeln!(
                s,
                "| {} | {} | {} | {} | {} | {:.2} | {:.2} | {:.2} | {:.2} | {:.4} | {:.4} | {:.4} | {:.1} | {:.1} | {} | {} | {} |",
                r.name,
                r.controller,
                r.identification,
                if r.noise { "yes" } else { "no" },
                r.p.map_or("–".into(), |p| format!("{p:e}")),
                r.alpha,
                r.efficiency * 100.0,
                r.stop_distance_m,
                r.oracle_stop_distance_m,
                r.stop_distance_ratio,
                r.peak_slip,
                r.overshoot_after_change,
                r.torque_rms_rate / 1000.0,
                r.identification_accuracy * 100.0,
                opt(r.identification_lag_s, 3),
                r.locked_wheel_events,
                r.solver_fallbacks
            );
        }
    }
    // efficiency drop with noise
    s += "\n## Efficiency lost to noise\n\n| controller | runway | speed | without noise % | with noise % | drop (pp) | stop ratio with noise |\n|---|---|---|---|---|---|---|\n";
    for c in ["slip-nmpc", "msd-nmpc"] {
        for suffix in ["", "-raw-speed"] {
            for (scen, clean_name, noisy_name) in [
                ("dry", format!("{c}-dry"), format!("{c}-dry-noise{suffix}")),
                (
                    "mixed",
                    if c == "slip-nmpc" { "slip-nmpc".into() } else { "msd-nmpc-P2e-6".into() },
                    format!("{c}-mixed-noise{suffix}"),
                ),
            ] {
                let find = |n: &str| results.iter().find(|r| r.name == n);
                if let (Some(a), Some(b)) = (find(&clean_name), find(&noisy_name)) {
                    let _ = writeln!(
                        s,
                        "| {c} | {scen} | {} | {:.2} | {:.2} | {:.2} | {:.4} |",
                        if suffix.is_empty() { "observer" } else { "raw" },
                        a.efficiency * 100.0,
                        b.efficiency * 100.0,
                        (a.efficiency - b.efficiency) * 100.0,
                        b.stop_distance_ratio
                    );
                }
            }
        }
    }
    s += "\n## Figures\n\n";
    s += "![slip efficiency on the mixed runway per run (cf. Fig. 13)](figures/efficiency-mixed.png)\n\n";
    s += "![slip efficiency with and without noise (cf. Fig. 17)](figures/efficiency-noise.png)\n\n";
    s += "![measurement noise on dry, MSD-NMPC: the slip and deceleration errors (cf. Fig. 14)](figures/noise-signals.png)\n\n";
    for name in figures {
        let _ = writeln!(s, "### {name}\n\n![speed, slip, torque and surface of {name}](figures/{name}.png)\n");
    }
    s
}

/// Where `campaign` writes by default.
pub fn default_dir() -> PathBuf {
    PathBuf::from("out/campaign")
}
