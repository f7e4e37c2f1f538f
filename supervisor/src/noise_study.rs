//! `antiskid noise-study`: how much efficiency each controller loses to measurement noise, with
//! confidence intervals that can tell a difference from chance (issue: the paper's Figs. 15–17).
//!
//! For both noise models (`sensors.noise.model` = `sensor` and `estimate`, the paper's), the
//! controllers msd-nmpc, slip-nmpc and msd-pbm (and, at level 1, both NMPCs with the kinematic
//! slip filter and msd-nmpc with the disturbance observer of `antiskid_nmpc::feedback`), the dry
//! and the mixed runway, the noise levels 0.5, 1, 2 and 4 ×
//! the default and `seeds` noise seeds each, one stop per case (`antiskid_pipeline::simulate`,
//! single process, simulated time). Per cell: the efficiency drop against the same controller's
//! noise-free stop (percentage points) and the stop-distance increase (m), as mean and 95 %
//! confidence interval (Student's t over the seeds), and the lock events. Then the α sweep of
//! msd-nmpc under the paper's model (dry, level 1).
//!
//! The runs are independent and spread over all cores (rayon); each result is stored at its
//! case's index, so the output does not depend on the number of threads.

use crate::plots;
use antiskid_config::NoiseModel;
use antiskid_config::{Config, ControllerName, RunwayConfig, SegmentConfig};
use antiskid_pipeline::simulate;
use rayon::prelude::*;
use serde::Serialize;
use std::fmt::Write as _;
use std::path::Path;
use std::sync::atomic::{AtomicUsize, Ordering};

/// The study's noise levels (multiples of the default σ and spike amplitudes).
pub const LEVELS: [f64; 4] = [0.5, 1.0, 2.0, 4.0];

/// The NMPC's output feedback in a variant (`antiskid_nmpc::feedback`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Feedback {
    /// The default: none.
    Off,
    /// The kinematic slip filter (`feedback.kinematic`).
    Kinematic,
    /// The tyre-model disturbance observer (`feedback.enabled`).
    Observer,
}

/// A controller of the study: a controller name and its output feedback.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
struct Variant {
    controller: ControllerName,
    feedback: Feedback,
}

impl Variant {
    fn name(&self) -> String {
        let c = self.controller.as_str();
        match self.feedback {
            Feedback::Off => c.into(),
            Feedback::Kinematic => format!("{c}+kinematic"),
            Feedback::Observer => format!("{c}+observer"),
        }
    }

    fn plain(&self) -> bool {
        self.feedback == Feedback::Off
    }
}

const VARIANTS: [Variant; 6] = [
    Variant { controller: ControllerName::MsdNmpc, feedback: Feedback::Off },
    Variant { controller: ControllerName::SlipNmpc, feedback: Feedback::Off },
    Variant { controller: ControllerName::MsdPbm, feedback: Feedback::Off },
    Variant { controller: ControllerName::MsdNmpc, feedback: Feedback::Kinematic },
    Variant { controller: ControllerName::SlipNmpc, feedback: Feedback::Kinematic },
    Variant { controller: ControllerName::MsdNmpc, feedback: Feedback::Observer },
];

/// One stop to run.
#[derive(Clone, Debug)]
struct Case {
    model: NoiseModel,
    variant: Variant,
    runway: &'static str,
    level: f64,
    seed: u64,
    alpha: Option<f64>,
}

/// One stop's result.
#[derive(Clone, Copy, Debug, Default, Serialize)]
struct Outcome {
    efficiency: f64,
    stop_distance_m: f64,
    locked_wheel_events: u32,
}

/// Mean and 95 % confidence interval of a sample.
#[derive(Clone, Copy, Debug, Serialize)]
pub struct Interval {
    pub mean: f64,
    /// Half-width of the 95 % interval (Student's t).
    pub half_width: f64,
    pub n: usize,
}

impl Interval {
    /// `mean ± half-width` with `digits` decimals.
    pub fn show(&self, digits: usize) -> String {
        format!("{:.digits$} ± {:.digits$}", self.mean, self.half_width)
    }

    pub fn of(x: &[f64]) -> Self {
        let n = x.len();
        let mean = x.iter().sum::<f64>() / n.max(1) as f64;
        if n < 2 {
            return Self { mean, half_width: f64::NAN, n };
        }
        let var = x.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1) as f64;
        Self { mean, half_width: t975(n - 1) * (var / n as f64).sqrt(), n }
    }

    fn lo(&self) -> f64 {
        self.mean - self.half_width
    }

    fn hi(&self) -> f64 {
        self.mean + self.half_width
    }
}

/// The 97.5 % quantile of Student's t with `dof` degrees of freedom (statrs); NaN for none.
fn t975(dof: usize) -> f64 {
    use statrs::distribution::{ContinuousCDF, StudentsT};
    StudentsT::new(0.0, 1.0, dof as f64).map_or(f64::NAN, |t| t.inverse_cdf(0.975))
}

/// One cell of the study's table.
#[derive(Clone, Debug, Serialize)]
pub struct Cell {
    pub model: String,
    pub controller: String,
    pub runway: String,
    pub level: f64,
    pub alpha: f64,
    pub noise_free_efficiency: f64,
    /// Efficiency drop in percentage points (noise-free minus noisy).
    pub drop_pp: Interval,
    pub stop_increase_m: Interval,
    pub locked_wheel_events: u32,
    pub runs: usize,
}

#[derive(Serialize)]
struct Report {
    seeds: u64,
    levels: Vec<f64>,
    cells: Vec<Cell>,
    alpha_sweep: Vec<Cell>,
    /// msd-nmpc's mean drop over slip-nmpc's under the paper's model at level 1 on dry.
    paper_target: Target,
}

#[derive(Serialize)]
struct Target {
    msd_drop: Interval,
    slip_drop: Interval,
    ratio: f64,
    intervals_overlap: bool,
    met: bool,
}

fn model_name(m: NoiseModel) -> &'static str {
    match m {
        NoiseModel::Sensor => "sensor",
        NoiseModel::Estimate => "estimate",
    }
}

fn config_of(base: &Config, c: &Case) -> Config {
    let mut cfg = base.clone();
    cfg.scenario = format!("{}-{}", c.runway, model_name(c.model));
    if c.runway == "dry" {
        cfg.runway = RunwayConfig { segments: vec![SegmentConfig::uniform("dry", None)] };
    }
    let n = &mut cfg.sensors.noise;
    n.enabled = c.level > 0.0;
    n.model = c.model;
    n.level = c.level;
    n.seed = c.seed;
    cfg.controller.nmpc.feedback.kinematic = c.variant.feedback == Feedback::Kinematic;
    cfg.controller.nmpc.feedback.enabled = c.variant.feedback == Feedback::Observer;
    if let Some(a) = c.alpha {
        cfg.controller.alpha = a;
    }
    cfg
}

fn run_all(base: &Config, cases: &[Case], label: &str) -> Vec<Outcome> {
    let done = AtomicUsize::new(0);
    let total = cases.len();
    cases
        .par_iter()
        .map(|c| {
            let cfg = config_of(base, c);
            let run = simulate(&cfg, c.variant.controller, &mut |_| {});
            let k = done.fetch_add(1, Ordering::Relaxed) + 1;
            if k.is_multiple_of(20) || k == total {
                crate::esayln!("  {label}: {k}/{total} stops");
            }
            Outcome {
                efficiency: run.metrics.efficiency,
                stop_distance_m: run.metrics.stop_distance_m,
                locked_wheel_events: run.metrics.locked_wheel_events,
            }
        })
        .collect()
}

/// The cells of `cases`/`outcomes` grouped by everything but the seed; the noise-free stop of
/// each group is the one with `level == 0`.
fn cells_of(base: &Config, cases: &[Case], outcomes: &[Outcome]) -> Vec<Cell> {
    let key = |c: &Case| (model_name(c.model), c.variant.name(), c.runway, c.alpha.map(f64::to_bits));
    let mut out = Vec::new();
    let mut groups: Vec<(usize, Vec<usize>)> = Vec::new(); // (noise-free index, noisy indices)
    for (i, c) in cases.iter().enumerate() {
        if c.level == 0.0 {
            groups.push((i, Vec::new()));
        }
    }
    for (g, members) in &mut groups {
        let k = key(&cases[*g]);
        members.extend(cases.iter().enumerate().filter(|(_, c)| c.level > 0.0 && key(c) == k).map(|(i, _)| i));
    }
    for (g, members) in groups {
        let free = outcomes[g];
        let mut levels: Vec<f64> = members.iter().map(|&i| cases[i].level).collect();
        levels.sort_by(f64::total_cmp);
        levels.dedup();
        for level in levels {
            let at: Vec<usize> = members.iter().copied().filter(|&i| cases[i].level == level).collect();
            let drops: Vec<f64> = at.iter().map(|&i| 100.0 * (free.efficiency - outcomes[i].efficiency)).collect();
            let stops: Vec<f64> = at.iter().map(|&i| outcomes[i].stop_distance_m - free.stop_distance_m).collect();
            let c = &cases[g];
            out.push(Cell {
                model: model_name(c.model).into(),
                controller: c.variant.name(),
                runway: c.runway.into(),
                level,
                alpha: c.alpha.unwrap_or_else(|| c.variant.controller.alpha(&base.controller)),
                noise_free_efficiency: free.efficiency,
                drop_pp: Interval::of(&drops),
                stop_increase_m: Interval::of(&stops),
                locked_wheel_events: at.iter().map(|&i| outcomes[i].locked_wheel_events).sum(),
                runs: at.len(),
            });
        }
    }
    out
}

/// Run the study; writes `noise-study.json`, `noise-study.md` and `figures/noise-study.png`
/// into `out`. `quick`: 3 seeds, level 1 only, dry only (a smoke run).
pub fn run(base: &Config, out: &Path, seeds: u64, quick: bool) -> Result<(), String> {
    std::fs::create_dir_all(out.join("figures")).map_err(|e| format!("{}: {e}", out.display()))?;
    let levels: Vec<f64> = if quick { vec![1.0] } else { LEVELS.to_vec() };
    let runways: &[&'static str] = if quick { &["dry"] } else { &["dry", "mixed"] };
    let mut cases = Vec::new();
    for &runway in runways {
        for variant in VARIANTS {
            for model in [NoiseModel::Sensor, NoiseModel::Estimate] {
                cases.push(Case { model, variant, runway, level: 0.0, seed: 0, alpha: None });
                // the feedback variants at level 1 only
                let lv: &[f64] = if variant.plain() { &levels } else { &[1.0] };
                for &level in lv {
                    for seed in 1..=seeds {
                        cases.push(Case { model, variant, runway, level, seed, alpha: None });
                    }
                }
            }
        }
    }
    crate::esayln!("noise study: {} stops on {} threads", cases.len(), rayon::current_num_threads());
    let outcomes = run_all(base, &cases, "noise study");
    let mut cells = cells_of(base, &cases, &outcomes);
    cells.retain(|c| c.runs > 0);
    let alphas: &[f64] = if quick { &[0.5, 1.0] } else { &[0.25, 0.5, 0.75, 0.9, 1.0] };
    let mut sweep_cases = Vec::new();
    for &a in alphas {
        let variant = Variant { controller: ControllerName::MsdNmpc, feedback: Feedback::Off };
        let case =
            |level, seed| Case { model: NoiseModel::Estimate, variant, runway: "dry", level, seed, alpha: Some(a) };
        sweep_cases.push(case(0.0, 0));
        for seed in 1..=seeds {
            sweep_cases.push(case(1.0, seed));
        }
    }
    let sweep_outcomes = run_all(base, &sweep_cases, "alpha sweep");
    let alpha_sweep = cells_of(base, &sweep_cases, &sweep_outcomes);
    let find = |controller: &str| {
        cells
            .iter()
            .find(|c| c.model == "estimate" && c.runway == "dry" && c.level == 1.0 && c.controller == controller)
            .map(|c| c.drop_pp)
            .ok_or_else(|| format!("no {controller} cell at level 1 on dry"))
    };
    let (msd, slip) = (find("msd-nmpc")?, find("slip-nmpc")?);
    let overlap = msd.hi() >= slip.lo() && slip.hi() >= msd.lo();
    let ratio = msd.mean / slip.mean;
    let paper_target =
        Target { msd_drop: msd, slip_drop: slip, ratio, intervals_overlap: overlap, met: ratio <= 0.7 && !overlap };
    let report = Report { seeds, levels: levels.clone(), cells, alpha_sweep, paper_target };
    let json = serde_json::to_string_pretty(&report).map_err(|e| e.to_string())?;
    std::fs::write(out.join("noise-study.json"), json).map_err(|e| e.to_string())?;
    std::fs::write(out.join("noise-study.md"), markdown(&report)).map_err(|e| e.to_string())?;
    figure(&out.join("figures/noise-study.png"), &report, runways)?;
    // the paper's Fig. 14: the noise the estimate model adds, on one dry stop
    let variant = Variant { controller: ControllerName::MsdNmpc, feedback: Feedback::Off };
    let case = Case { model: NoiseModel::Estimate, variant, runway: "dry", level: 1.0, seed: 1, alpha: None };
    let example = simulate(&config_of(base, &case), variant.controller, &mut |_| {});
    let scale = base.aircraft.wheel_radius_m / (base.aircraft.gravity_mps2 * base.simulation.control_period_s);
    plots::noise_figure(
        &out.join("figures/noise-estimate-signals.png"),
        "the paper's noise model: errors of the estimates, dry runway, MSD-NMPC, seed 1 (cf. Fig. 14)",
        &example,
        scale,
    )?;
    crate::esayln!(
        "paper's model, dry, level 1: msd-nmpc drop {:.3} ± {:.3} pp, slip-nmpc {:.3} ± {:.3} pp, ratio {:.2}{}",
        msd.mean,
        msd.half_width,
        slip.mean,
        slip.half_width,
        ratio,
        if overlap { " (intervals overlap)" } else { "" }
    );
    Ok(())
}

fn markdown(r: &Report) -> String {
    let mut s = String::new();
    let _ = writeln!(s, "# Noise study\n");
    let _ = writeln!(
        s,
        "Written by `antiskid noise-study` ({} seeds per cell; single-process stops, simulated time). Drop: \
         efficiency of the controller's noise-free stop minus the noisy one, percentage points; stop: the stop \
         distance's increase. Mean ± half-width of the 95 % confidence interval over the seeds (Student's t). \
         Locks: lock events summed over the seeds.\n",
        r.seeds
    );
    let _ = writeln!(
        s,
        "![the efficiency drop against the noise level, per noise model and runway, mean and 95 % interval](figures/noise-study.png)\n\n\
         ![the paper's noise model on dry: what it adds to the slip and deceleration estimates (cf. Fig. 14)](figures/noise-estimate-signals.png)\n"
    );
    let t = &r.paper_target;
    let _ = writeln!(
        s,
        "**The paper's claim** (estimate model, dry, level 1): msd-nmpc drop {:.3} ± {:.3} pp, slip-nmpc {:.3} ± \
         {:.3} pp: ratio {:.2} (target ≤ 0.70 with intervals apart): {}.\n",
        t.msd_drop.mean,
        t.msd_drop.half_width,
        t.slip_drop.mean,
        t.slip_drop.half_width,
        t.ratio,
        if t.met {
            "met"
        } else if t.intervals_overlap {
            "not met, the intervals overlap"
        } else {
            "not met"
        }
    );
    let _ =
        writeln!(s, "| noise model | runway | controller | level | noise-free % | drop pp | stop increase m | locks |");
    let _ = writeln!(s, "|---|---|---|---|---|---|---|---|");
    for c in &r.cells {
        let _ = writeln!(
            s,
            "| {} | {} | {} | {} | {:.2} | {} | {} | {} |",
            c.model,
            c.runway,
            c.controller,
            c.level,
            100.0 * c.noise_free_efficiency,
            c.drop_pp.show(3),
            c.stop_increase_m.show(2),
            c.locked_wheel_events
        );
    }
    let _ = writeln!(s, "\n## α sweep of msd-nmpc under the paper's model (dry, level 1)\n");
    let _ = writeln!(s, "| α | noise-free % | drop pp | stop increase m | locks |");
    let _ = writeln!(s, "|---|---|---|---|---|");
    for c in &r.alpha_sweep {
        let _ = writeln!(
            s,
            "| {} | {:.2} | {} | {} | {} |",
            c.alpha,
            100.0 * c.noise_free_efficiency,
            c.drop_pp.show(3),
            c.stop_increase_m.show(2),
            c.locked_wheel_events
        );
    }
    s
}

fn figure(path: &Path, r: &Report, runways: &[&str]) -> Result<(), String> {
    let mut panels = Vec::new();
    for model in ["sensor", "estimate"] {
        for &runway in runways {
            let mut series = Vec::new();
            for v in VARIANTS.iter().filter(|v| v.plain()) {
                let pts: Vec<(f64, f64, f64, f64)> = r
                    .cells
                    .iter()
                    .filter(|c| c.model == model && c.runway == runway && c.controller == v.name())
                    .map(|c| (c.level, c.drop_pp.mean, c.drop_pp.lo(), c.drop_pp.hi()))
                    .collect();
                series.push((v.name(), pts));
            }
            panels.push((format!("{model} noise, {runway}"), series));
        }
    }
    plots::interval_figure(path, "efficiency drop to noise (mean, 95 % interval)", "noise level", "drop (pp)", &panels)
}

#[cfg(test)]
mod tests {
    #[test]
    fn the_t_quantiles_are_the_tables() {
        // two-sided 95 % critical values of Student's t (any statistics table)
        for (dof, t) in [(1, 12.706), (4, 2.776), (9, 2.262), (29, 2.045), (40, 2.021), (120, 1.980)] {
            assert!((super::t975(dof) - t).abs() < 1e-3, "dof {dof}: {} against {t}", super::t975(dof));
        }
        assert!(super::t975(0).is_nan());
    }
}
