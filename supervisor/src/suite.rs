//! `antiskid campaign --suite DIR`: every real controller on every scenario file of a directory
//! (the stress suite is `config/scenarios/stress`), each judged against the causal reference on
//! the same scenario (`oracle-causal`: what a controller with perfect sensors can do at this
//! period, see `antiskid_reference`). Single process, simulated time, deterministic.
//!
//! The targets the table checks for MSD-NMPC (the project's controller): no lock event beyond
//! the reference's (`avoidable = 0`), efficiency at least the reference's − 0.5 pp, and a stop no
//! longer than 1.005 × the reference's.

use crate::output::{References, Summary, write_trace};
use crate::plots;
use antiskid_config::{Config, ControllerName};
use antiskid_pipeline::simulate;
use serde::Serialize;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// The controllers the suite runs (the references come with every summary).
pub const CONTROLLERS: [ControllerName; 3] =
    [ControllerName::MsdNmpc, ControllerName::SlipNmpc, ControllerName::MsdPbm];

/// Efficiency MSD-NMPC may give away against the causal reference (percentage points).
pub const EFFICIENCY_MARGIN_PP: f64 = 0.5;
/// Stop distance MSD-NMPC may need over the causal reference's (ratio).
pub const STOP_RATIO_LIMIT: f64 = 1.005;

/// One controller on one scenario.
#[derive(Clone, Debug, Serialize)]
pub struct SuiteRow {
    pub scenario: String,
    pub controller: String,
    pub stopped: bool,
    pub efficiency: f64,
    pub reference_efficiency: f64,
    /// `efficiency − reference_efficiency` (percentage points).
    pub efficiency_gap_pp: f64,
    pub stop_distance_m: f64,
    pub reference_stop_distance_m: f64,
    pub reference_stop_distance_ratio: f64,
    pub locked_wheel_events: u32,
    pub reference_locked_wheel_events: u32,
    pub avoidable_locked_wheel_events: u32,
    pub peak_slip: f64,
    /// Peak yaw moment of the brake forces (N·m).
    pub yaw_moment_peak_nm: f64,
}

impl SuiteRow {
    /// Whether the row meets the MSD-NMPC targets (module docs).
    pub fn meets_targets(&self) -> bool {
        self.stopped
            && self.avoidable_locked_wheel_events == 0
            && self.efficiency_gap_pp >= -EFFICIENCY_MARGIN_PP
            && self.reference_stop_distance_ratio <= STOP_RATIO_LIMIT
    }
}

/// The scenario files of `dir` (`*.toml`, in name order), each validated; an error names the
/// file.
pub fn load(dir: &Path) -> Result<Vec<(String, Config)>, String> {
    let entries =
        std::fs::read_dir(dir).map_err(|e| format!("cannot read the suite directory {}: {e}", dir.display()))?;
    let mut files: Vec<PathBuf> = entries
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "toml"))
        .collect();
    files.sort();
    if files.is_empty() {
        return Err(format!("the suite directory {} holds no scenario (*.toml)", dir.display()));
    }
    files
        .iter()
        .map(|p| {
            let text = std::fs::read_to_string(p).map_err(|e| format!("cannot read {}: {e}", p.display()))?;
            let cfg = Config::from_toml_str(&text).map_err(|e| format!("invalid scenario {}: {e}", p.display()))?;
            let name = p.file_stem().map_or_else(String::new, |s| s.to_string_lossy().into_owned());
            Ok((name, cfg))
        })
        .collect()
}

/// Run the suite into `out` (`runs/SCENARIO-CONTROLLER/{trace.csv,summary.json}`): every stop,
/// then each scenario's references, on all cores ([`crate::batch`]: the same results as one
/// after the other), then the files in order.
pub fn run(scenarios: &[(String, Config)], out: &Path) -> Result<Vec<SuiteRow>, String> {
    let pairs: Vec<(usize, ControllerName)> =
        (0..scenarios.len()).flat_map(|s| CONTROLLERS.into_iter().map(move |c| (s, c))).collect();
    let config = |s: usize, controller: ControllerName| {
        let mut cfg = scenarios[s].1.clone();
        cfg.controller.name = controller;
        cfg
    };
    let runs = crate::batch::par_map("suite: stops", &pairs, |&(s, c)| simulate(&config(s, c), c, &mut |_| {}));
    let firsts: Vec<usize> = (0..scenarios.len()).map(|s| s * CONTROLLERS.len()).collect();
    let references = crate::batch::par_map("suite: references", &firsts, |&i| {
        let (s, c) = pairs[i];
        References::measure(&config(s, c), &runs[i])
    });
    let mut rows = Vec::with_capacity(pairs.len());
    for (&(s, controller), r) in pairs.iter().zip(runs) {
        let name = &scenarios[s].0;
        let run_name = format!("{name}-{}", controller.as_str());
        let cfg = config(s, controller);
        let refs = references[s];
        let summary = Summary::new(&r, &cfg, &refs);
        let dir = out.join("runs").join(&run_name);
        std::fs::create_dir_all(&dir).map_err(|e| format!("cannot create {}: {e}", dir.display()))?;
        write_trace(&dir.join("trace.csv"), &r).map_err(|e| format!("cannot write the trace of {run_name}: {e}"))?;
        summary.write(&dir.join("summary.json")).map_err(|e| format!("cannot write the summary of {run_name}: {e}"))?;
        rows.push(SuiteRow {
            scenario: name.clone(),
            controller: controller.as_str().into(),
            stopped: summary.stopped,
            efficiency: summary.efficiency,
            reference_efficiency: summary.reference_efficiency,
            efficiency_gap_pp: (summary.efficiency - summary.reference_efficiency) * 100.0,
            stop_distance_m: summary.stop_distance_m,
            reference_stop_distance_m: summary.reference_stop_distance_m,
            reference_stop_distance_ratio: summary.reference_stop_distance_ratio,
            locked_wheel_events: summary.locked_wheel_events,
            reference_locked_wheel_events: summary.reference_locked_wheel_events.unwrap_or(0),
            avoidable_locked_wheel_events: summary.avoidable_locked_wheel_events.unwrap_or(0),
            peak_slip: summary.peak_slip,
            yaw_moment_peak_nm: summary.yaw_moment_peak_nm,
        });
    }
    Ok(rows)
}

/// MSD-NMPC's rows that meet the targets, and its rows.
pub fn targets_met(rows: &[SuiteRow]) -> (usize, usize) {
    let nmpc = rows.iter().filter(|r| r.controller == ControllerName::MsdNmpc.as_str());
    (nmpc.clone().filter(|r| r.meets_targets()).count(), nmpc.count())
}

/// `stress.md`: one table row per scenario and controller, MSD-NMPC's targets marked.
pub fn markdown(rows: &[SuiteRow], suite: &str) -> String {
    let (met, of) = targets_met(rows);
    let mut s = format!(
        "# antiskid stress suite\n\nEvery figure below was measured by `antiskid campaign --suite {suite}` (single process, simulated time, 5 ms period unless a scenario says otherwise). Each controller is compared with the causal reference on the same scenario (`oracle-causal`: the true state, the surface learnt one control period late). Targets for msd-nmpc: no lock event beyond the reference's, efficiency ≥ the reference's − {EFFICIENCY_MARGIN_PP} pp, stop ≤ {STOP_RATIO_LIMIT} × the reference's. msd-nmpc meets them on **{met} of {of}** scenarios. Traces: `runs/SCENARIO-CONTROLLER/`.\n\n![each controller's efficiency gap to the causal reference per scenario, and its avoidable lock events](figures/stress.png)\n\n"
    );
    s += "| scenario | controller | efficiency % | reference % | gap pp | stop m | reference m | ratio | locks | reference locks | avoidable | peak slip | peak yaw kN·m | targets |\n";
    s += "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|\n";
    for r in rows {
        let mark = if r.controller != ControllerName::MsdNmpc.as_str() {
            ""
        } else if r.meets_targets() {
            "met"
        } else {
            "**missed**"
        };
        let _ = writeln!(
            s,
            "| {} | {} | {:.2} | {:.2} | {:+.2} | {:.2} | {:.2} | {:.4} | {} | {} | {} | {:.3} | {:.1} | {mark} |",
            r.scenario,
            r.controller,
            r.efficiency * 100.0,
            r.reference_efficiency * 100.0,
            r.efficiency_gap_pp,
            r.stop_distance_m,
            r.reference_stop_distance_m,
            r.reference_stop_distance_ratio,
            r.locked_wheel_events,
            r.reference_locked_wheel_events,
            r.avoidable_locked_wheel_events,
            r.peak_slip,
            r.yaw_moment_peak_nm / 1000.0
        );
    }
    s
}

/// The figure: efficiency gap and avoidable locks per scenario and controller.
pub fn figure(path: &Path, rows: &[SuiteRow]) -> Result<(), String> {
    let mut scenarios: Vec<String> = Vec::new();
    for r in rows {
        if !scenarios.contains(&r.scenario) {
            scenarios.push(r.scenario.clone());
        }
    }
    let series: Vec<plots::SuiteSeries> = CONTROLLERS
        .iter()
        .map(|c| {
            let of = |s: &String| rows.iter().find(|r| &r.scenario == s && r.controller == c.as_str());
            plots::SuiteSeries {
                name: c.as_str().into(),
                gap_pp: scenarios.iter().map(|s| of(s).map_or(f64::NAN, |r| r.efficiency_gap_pp)).collect(),
                avoidable: scenarios.iter().map(|s| of(s).map_or(0, |r| r.avoidable_locked_wheel_events)).collect(),
            }
        })
        .collect();
    plots::suite_figure(path, "stress suite: against the causal reference", &scenarios, &series)
}
