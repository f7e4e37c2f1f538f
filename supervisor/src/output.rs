//! Outputs of a run: `trace.csv`, `summary.json` and the printed summary table.

use antiskid_config::{Config, ControllerName};
use antiskid_model::WHEEL_NAMES;
use antiskid_model::metrics::ChangeResponse;
use antiskid_pipeline::{BrakeMode, IntegratorTotals, Run, simulate};
use serde::Serialize;
use std::collections::BTreeMap;
use std::io;
use std::path::Path;

/// The trace columns, in order.
pub fn trace_header() -> Vec<String> {
    let mut h: Vec<String> = ["t_s", "x_m", "v_mps", "runway_true"].map(String::from).to_vec();
    for w in WHEEL_NAMES {
        h.push(format!("surface_{w}"));
        h.push(format!("ops_{w}"));
    }
    for w in WHEEL_NAMES {
        for c in ["omega_{w}_radps", "slip_{w}", "torque_{w}_nm", "torque_cmd_{w}_nm", "mu_{w}", "load_{w}_n"] {
            h.push(c.replace("{w}", w));
        }
    }
    h.push("load_front_n".into());
    h.push("decel_mps2".into());
    h.push("v_meas_mps".into());
    for w in WHEEL_NAMES {
        h.push(format!("omega_meas_{w}_radps"));
    }
    h.push("noise_v_rel".into());
    for w in WHEEL_NAMES {
        h.push(format!("noise_omega_{w}_radps"));
    }
    for w in WHEEL_NAMES {
        h.push(format!("noise_slip_{w}"));
        h.push(format!("noise_eta_{w}"));
    }
    h.push("runway_identified".into());
    h.push("runway_controller".into());
    for w in WHEEL_NAMES {
        h.push(format!("runway_controller_{w}"));
    }
    h.push("eps_ref".into());
    for w in WHEEL_NAMES {
        for c in ["slip_est_{w}", "eta_est_{w}", "mu_est_{w}", "eps_{w}"] {
            h.push(c.replace("{w}", w));
        }
    }
    h.push("sqp_iterations".into());
    h.push("qp_iterations".into());
    h.push("solver_fallback".into());
    h.push("mode".into());
    h.push("monitor".into());
    h.push("monitor_wheel".into());
    h.push("monitor_torque_nm".into());
    h.push("monitor_bound_nm".into());
    h
}

/// Write the trace: one row per control step, full double precision (shortest round-trip form).
pub fn write_trace(path: &Path, run: &Run) -> io::Result<()> {
    let mut w = csv::Writer::from_path(path)?;
    w.write_record(trace_header())?;
    let mut rec: Vec<String> = Vec::new();
    for r in &run.rows {
        rec.clear();
        rec.push(r.t.to_string());
        rec.push(r.x.to_string());
        rec.push(r.v.to_string());
        rec.push(if r.split() { "split".into() } else { run.surface_names[r.surface].clone() });
        for i in 0..4 {
            rec.push(run.surface_names[r.wheel_surface[i]].clone());
            rec.push(r.optimal_slip[i].to_string());
        }
        for i in 0..4 {
            for v in [r.omega[i], r.slip[i], r.torque[i], r.torque_cmd[i], r.mu[i], r.load_wheel] {
                rec.push(v.to_string());
            }
        }
        rec.push(r.load_front.to_string());
        rec.push(r.decel.to_string());
        rec.push(r.measured.ground_speed_mps.to_string());
        for i in 0..4 {
            rec.push(r.measured.wheel_speed_radps[i].to_string());
        }
        rec.push(r.noise.ground_speed_rel.to_string());
        for i in 0..4 {
            rec.push(r.noise.wheel_speed_radps[i].to_string());
        }
        for i in 0..4 {
            rec.push(r.noise.estimate.slip[i].to_string());
            rec.push(r.noise.estimate.eta[i].to_string());
        }
        rec.push(run.surface_names[r.identified].clone());
        rec.push(run.surface_names[r.runway.surface].clone());
        for w in &r.runway.wheels {
            rec.push(run.surface_names[w.surface].clone());
        }
        rec.push(r.eps_ref.to_string());
        let e = &r.estimate;
        for i in 0..4 {
            for v in [e.slip[i], e.eta[i], e.mu[i], e.eps[i]] {
                rec.push(v.to_string());
            }
        }
        rec.push(r.sqp_iterations.to_string());
        rec.push(r.qp_iterations.to_string());
        rec.push(u8::from(r.solver_fallback).to_string());
        rec.push(r.brake_mode.name().to_string());
        match r.rejected {
            Some(j) => {
                rec.push(j.rule.name().to_string());
                rec.push(WHEEL_NAMES[j.wheel].to_string());
                rec.push(j.torque_nm.to_string());
                rec.push(j.bound_nm.to_string());
            }
            None => rec.extend(std::iter::repeat_n(String::new(), 4)),
        }
        w.write_record(&rec)?;
    }
    w.flush()
}

/// A surface change as reported (names instead of indices).
#[derive(Clone, Debug, Serialize)]
pub struct ChangeReport {
    pub t_s: f64,
    pub from: String,
    pub to: String,
    pub peak_slip: f64,
    pub overshoot: f64,
    /// The window judged: 1 s, or up to the next change ([`ChangeResponse::window_s`]).
    pub window_s: f64,
    pub identification_lag_s: Option<f64>,
}

/// A change of who sets the torque.
#[derive(Clone, Debug, Serialize)]
pub struct ModeSwitch {
    pub t_s: f64,
    pub to: String,
}

/// What a stop is measured against, on the same runway and aircraft: the clairvoyant oracle's
/// stop distance, and the stop of the causal reference (`oracle-causal`: the true state, the
/// surface learnt one control period late), which is what a controller with perfect sensors can
/// achieve at this period.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct References {
    pub oracle_stop_distance_m: f64,
    pub causal_stop_distance_m: f64,
    pub causal_efficiency: f64,
    pub causal_locked_wheel_events: Option<u32>,
}

impl References {
    /// Simulate both references of `cfg` (single process, simulated time); when `run` is of one
    /// of them, its own metrics are used.
    pub fn measure(cfg: &Config, run: &Run) -> Self {
        let metrics = |name: ControllerName| {
            if run.controller == name { run.metrics.clone() } else { simulate(cfg, name, &mut |_| {}).metrics }
        };
        // the two references are independent stops: one on each core
        let (oracle, causal) =
            rayon::join(|| metrics(ControllerName::Oracle), || metrics(ControllerName::OracleCausal));
        Self {
            oracle_stop_distance_m: oracle.stop_distance_m,
            causal_stop_distance_m: causal.stop_distance_m,
            causal_efficiency: causal.efficiency,
            causal_locked_wheel_events: Some(causal.locked_wheel_events),
        }
    }

    /// No reference measured (a run that did not end as a stop): the figures are null.
    pub fn unmeasured() -> Self {
        Self {
            oracle_stop_distance_m: f64::NAN,
            causal_stop_distance_m: f64::NAN,
            causal_efficiency: f64::NAN,
            causal_locked_wheel_events: None,
        }
    }
}

/// Whether the speed of `run` rose over some control period.
pub fn speeds_up(run: &Run) -> bool {
    run.rows.windows(2).any(|w| w[1].v > w[0].v)
}

/// Whether `run` reached `max_time_s` without stopping.
pub fn ended_at_max_time(run: &Run, cfg: &Config) -> bool {
    let last = run.rows.last().map_or(0.0, |r| r.t);
    !run.metrics.stopped && last >= cfg.simulation.max_time_s - 0.5 * cfg.simulation.control_period_s
}

/// `summary.json`.
#[derive(Clone, Debug, Serialize)]
pub struct Summary {
    pub controller: String,
    pub scenario: String,
    /// `ideal` (the controller is told the true surface) or `identified`.
    pub identification: String,
    pub noise: bool,
    /// MSD weight the controller used.
    pub alpha: f64,
    /// NMPC move weight P (NMPC controllers only).
    #[serde(rename = "P", skip_serializing_if = "Option::is_none")]
    pub p_weight: Option<f64>,
    pub stopped: bool,
    /// The speed rose over some control period: a braking stop never speeds up (a plant or
    /// config fault; also in the Monte Carlo report).
    pub speeds_up: bool,
    /// The stop ran to `simulation.max_time_s` without reaching the stop speed.
    pub ended_at_max_time: bool,
    pub stop_distance_m: f64,
    pub stop_time_s: f64,
    pub efficiency: f64,
    pub efficiency_per_wheel: BTreeMap<String, f64>,
    pub peak_slip: f64,
    pub locked_wheel_events: u32,
    pub locked_wheel_events_per_wheel: BTreeMap<String, u32>,
    pub oracle_stop_distance_m: f64,
    pub stop_distance_ratio: f64,
    /// The causal reference's stop on the same runway ([`References`]).
    pub reference_stop_distance_m: f64,
    pub reference_efficiency: f64,
    pub reference_locked_wheel_events: Option<u32>,
    /// `stop_distance_m / reference_stop_distance_m`.
    pub reference_stop_distance_ratio: f64,
    /// Lock events beyond the causal reference's (0 when there are no more).
    pub avoidable_locked_wheel_events: Option<u32>,
    pub surface_changes: Vec<ChangeReport>,
    pub torque_rms_rate_nm_per_s: f64,
    pub peak_deceleration_mps2: f64,
    /// Peak `|M_z|` of the yaw moment of the brake forces about the c.g. (N·m; positive `M_z`
    /// swings the nose right).
    pub yaw_moment_peak_nm: f64,
    /// RMS of the yaw moment over the stop (N·m).
    pub yaw_moment_rms_nm: f64,
    pub steps: usize,
    pub control_period_s: f64,
    pub identification_accuracy: f64,
    /// Largest identification lag over the surface changes (s); null if a change was never identified.
    pub identification_lag_s: Option<f64>,
    /// Peak slip over the optimum of the new surface in the window after a change (1 s or up to
    /// the next change), largest over changes.
    pub overshoot_after_change: f64,
    pub solver_fallbacks: u64,
    pub sqp_iterations_max: u32,
    /// Steps the brake unit's fallback law braked, and switches between modes (with `run`).
    pub fallback_steps: u64,
    pub mode_switches: Vec<ModeSwitch>,
    /// Fresh commands of the controller the brake unit's monitor lane refused (not applied), by
    /// rule, and the first of them.
    pub monitor_refusals: u64,
    pub monitor_refusals_by_rule: BTreeMap<String, u64>,
    pub first_monitor_refusal: Option<Refusal>,
    pub integrator: IntegratorTotals,
    /// Ctrl-C/SIGTERM ended the run before the stop (the trace is partial).
    pub interrupted: bool,
    /// The shutdown signal that ended it (SIGINT, SIGTERM, SIGHUP), if one did.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub ended_by: Option<String>,
    /// The plant's integrator failed at this time and the stop ended there (not stopped).
    pub halted_at_s: Option<f64>,
    /// `antiskid run` only: mode, per-stage deadline misses, overruns, late commands, faults.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub services: Option<crate::run::RunReport>,
    /// `antiskid run` with faults: the same stop without them (single-process loop).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub fault_free: Option<FaultFree>,
}

/// A command the monitor lane refused: when, by which rule, on which wheel, the torque and the
/// largest the rule allowed.
#[derive(Clone, Debug, Serialize)]
pub struct Refusal {
    pub t_s: f64,
    pub rule: String,
    pub wheel: String,
    pub torque_nm: f64,
    pub bound_nm: f64,
}

/// The fault-free reference of a run with injected faults.
#[derive(Clone, Debug, Serialize)]
pub struct FaultFree {
    pub efficiency: f64,
    pub stop_distance_m: f64,
    /// Efficiency lost to the faults (percentage points).
    pub efficiency_cost_pp: f64,
    /// Stop distance added by the faults (m).
    pub extra_stop_distance_m: f64,
}

impl Summary {
    pub fn new(run: &Run, cfg: &Config, refs: &References) -> Self {
        let scenario = cfg.scenario.as_str();
        let noise = cfg.sensors.noise.enabled;
        let dt = cfg.simulation.control_period_s;
        use antiskid_config::ControllerName as C;
        let is_nmpc = matches!(run.controller, C::MsdNmpc | C::SlipNmpc);
        let m = &run.metrics;
        let by_wheel = |v: [f64; 4]| WHEEL_NAMES.iter().zip(v).map(|(n, x)| (n.to_string(), x)).collect();
        let change = |c: &ChangeResponse| ChangeReport {
            t_s: c.t_s,
            from: run.surface_names[c.from].clone(),
            to: run.surface_names[c.to].clone(),
            peak_slip: c.peak_slip,
            overshoot: c.overshoot,
            window_s: c.window_s,
            identification_lag_s: c.identification_lag_s,
        };
        let lags: Vec<Option<f64>> = m.surface_changes.iter().map(|c| c.identification_lag_s).collect();
        let identification_lag_s = if lags.iter().any(Option::is_none) {
            None
        } else {
            Some(lags.iter().flatten().fold(0.0, |a: f64, &b| a.max(b)))
        };
        Self {
            controller: run.controller.as_str().into(),
            scenario: scenario.into(),
            identification: if cfg.controller.ideal_identification { "ideal" } else { "identified" }.into(),
            noise,
            alpha: run.controller.alpha(&cfg.controller),
            p_weight: is_nmpc.then_some(cfg.controller.nmpc.p),
            stopped: m.stopped,
            speeds_up: speeds_up(run),
            ended_at_max_time: ended_at_max_time(run, cfg),
            stop_distance_m: m.stop_distance_m,
            stop_time_s: m.stop_time_s,
            efficiency: m.efficiency,
            efficiency_per_wheel: by_wheel(m.efficiency_per_wheel),
            peak_slip: m.peak_slip,
            locked_wheel_events: m.locked_wheel_events,
            locked_wheel_events_per_wheel: WHEEL_NAMES
                .iter()
                .zip(m.locked_wheel_events_per_wheel)
                .map(|(n, x)| (n.to_string(), x))
                .collect(),
            oracle_stop_distance_m: refs.oracle_stop_distance_m,
            stop_distance_ratio: m.stop_distance_m / refs.oracle_stop_distance_m,
            reference_stop_distance_m: refs.causal_stop_distance_m,
            reference_efficiency: refs.causal_efficiency,
            reference_locked_wheel_events: refs.causal_locked_wheel_events,
            reference_stop_distance_ratio: m.stop_distance_m / refs.causal_stop_distance_m,
            avoidable_locked_wheel_events: refs
                .causal_locked_wheel_events
                .map(|r| m.locked_wheel_events.saturating_sub(r)),
            surface_changes: m.surface_changes.iter().map(change).collect(),
            torque_rms_rate_nm_per_s: m.torque_rms_rate_nm_per_s,
            peak_deceleration_mps2: m.peak_deceleration_mps2,
            yaw_moment_peak_nm: m.yaw_moment_peak_nm,
            yaw_moment_rms_nm: m.yaw_moment_rms_nm,
            steps: run.rows.len().saturating_sub(1),
            control_period_s: dt,
            identification_accuracy: m.identification_accuracy,
            identification_lag_s,
            overshoot_after_change: m.surface_changes.iter().map(|c| c.overshoot).fold(0.0, f64::max),
            solver_fallbacks: run.rows.iter().filter(|r| r.solver_fallback).count() as u64,
            sqp_iterations_max: run.rows.iter().map(|r| r.sqp_iterations).max().unwrap_or(0),
            fallback_steps: run.rows.iter().filter(|r| r.brake_mode == BrakeMode::Fallback).count() as u64,
            monitor_refusals: run.rows.iter().filter(|r| r.rejected.is_some()).count() as u64,
            monitor_refusals_by_rule: antiskid_pipeline::MonitorRule::ALL
                .iter()
                .map(|rule| {
                    let n = run.rows.iter().filter(|r| r.rejected.is_some_and(|j| j.rule == *rule)).count();
                    (rule.name().to_string(), n as u64)
                })
                .collect(),
            first_monitor_refusal: run.rows.iter().find_map(|r| {
                r.rejected.map(|j| Refusal {
                    t_s: r.t,
                    rule: j.rule.name().into(),
                    wheel: WHEEL_NAMES[j.wheel].into(),
                    torque_nm: j.torque_nm,
                    bound_nm: j.bound_nm,
                })
            }),
            mode_switches: run
                .rows
                .windows(2)
                .filter(|w| w[0].brake_mode != w[1].brake_mode)
                .map(|w| ModeSwitch { t_s: w[1].t, to: w[1].brake_mode.name().into() })
                .collect(),
            integrator: run.integrator,
            interrupted: false,
            ended_by: None,
            halted_at_s: run.rows.iter().find(|r| r.halted).map(|r| r.t),
            services: None,
            fault_free: None,
        }
    }

    pub fn write(&self, path: &Path) -> io::Result<()> {
        let text = serde_json::to_string_pretty(self).map_err(io::Error::other)?;
        std::fs::write(path, text + "\n")
    }

    /// The short table `simulate` prints.
    pub fn table(&self) -> String {
        let mut s = String::new();
        let eff: Vec<String> = self.efficiency_per_wheel.iter().map(|(k, v)| format!("{k} {:.2}", v * 100.0)).collect();
        s += &format!(
            "scenario {}, controller {} ({} runway{}){}\n",
            self.scenario,
            self.controller,
            self.identification,
            self.p_weight.map_or(String::new(), |p| format!(", P = {p:e}")),
            if self.noise { ", with noise" } else { "" }
        );
        if self.speeds_up || self.ended_at_max_time || !self.stopped {
            let flags: Vec<&str> = [
                (!self.stopped, "did not reach the stop speed"),
                (self.ended_at_max_time, "ran to simulation.max_time_s"),
                (self.speeds_up, "the speed rose over some control period"),
            ]
            .into_iter()
            .filter_map(|(on, what)| on.then_some(what))
            .collect();
            s += &format!("  NOT A STOP: {}\n", flags.join("; "));
        }
        s += &format!(
            "  {:<22}{:>10.2} m   (oracle {:.2} m, ratio {:.4}; causal reference {:.2} m, ratio {:.4})\n",
            "stop distance",
            self.stop_distance_m,
            self.oracle_stop_distance_m,
            self.stop_distance_ratio,
            self.reference_stop_distance_m,
            self.reference_stop_distance_ratio
        );
        s += &format!(
            "  {:<22}{:>10.3} s{}\n",
            "stop time",
            self.stop_time_s,
            match (self.stopped, self.halted_at_s) {
                (true, _) => String::new(),
                (false, Some(t)) => format!("   (did NOT stop: the plant's integrator failed at {t:.3} s)"),
                (false, None) => "   (did NOT stop: max_time_s reached)".into(),
            }
        );
        s += &format!("  {:<22}{:>10.2} %   ({})\n", "slip efficiency", self.efficiency * 100.0, eff.join(", "));
        s += &format!("  {:<22}{:>10.4}\n", "peak slip", self.peak_slip);
        let opt = |n: Option<u32>| n.map_or("-".into(), |n| n.to_string());
        s += &format!(
            "  {:<22}{:>10}   (causal reference {}, avoidable {}; reference efficiency {:.2} %)\n",
            "locked-wheel events",
            self.locked_wheel_events,
            opt(self.reference_locked_wheel_events),
            opt(self.avoidable_locked_wheel_events),
            self.reference_efficiency * 100.0
        );
        for c in &self.surface_changes {
            s += &format!(
                "  {:<22}{:>10.4}   (peak slip in the {:.3} s after {} -> {} at {:.3} s)\n",
                "overshoot", c.overshoot, c.window_s, c.from, c.to, c.t_s
            );
        }
        s += &format!("  {:<22}{:>10.0} N·m/s\n", "RMS torque rate", self.torque_rms_rate_nm_per_s);
        s += &format!("  {:<22}{:>10.2} m/s²\n", "peak deceleration", self.peak_deceleration_mps2);
        s += &format!(
            "  {:<22}{:>10.1} kN·m   (RMS {:.1} kN·m; left/right brake forces about the c.g.)\n",
            "peak yaw moment",
            self.yaw_moment_peak_nm / 1000.0,
            self.yaw_moment_rms_nm / 1000.0
        );
        s += &format!(
            "  {:<22}{:>10.2} %   (lag {})\n",
            "identification",
            self.identification_accuracy * 100.0,
            self.identification_lag_s.map_or("never caught up".into(), |l| format!("{:.3} s at most", l))
        );
        s += &format!("  {:<22}{:>10}\n", "solver fallbacks", self.solver_fallbacks);
        s += &format!("  {:<22}{:>10}\n", "control steps", self.steps);
        s
    }
}

/// The git revision the program was built from (`build.rs`; `unknown` outside a git checkout).
pub const GIT_REVISION: &str = env!("ANTISKID_GIT_REVISION");

/// The comment lines that head an output directory's `run.toml`: what made it (the command line,
/// quoted as a shell would take it), the version and git revision, the host and kernel, the start
/// time, and how to run the same stop again.
pub fn provenance_header(what: &str, scheduling: Option<&str>) -> String {
    let quote = |a: String| {
        if !a.is_empty() && a.bytes().all(|b| b.is_ascii_alphanumeric() || b"-_./=@,:+".contains(&b)) {
            a
        } else {
            format!("'{}'", a.replace('\'', "'\\''"))
        }
    };
    let command: Vec<String> = std::env::args().map(quote).collect();
    let read = |p: &str| std::fs::read_to_string(p).map_or_else(|_| "unknown".to_string(), |s| s.trim().to_string());
    format!(
        "# antiskid {what}: where this output directory came from\n\
         # command:  {}\n\
         # version:  antiskid {} (git {GIT_REVISION})\n\
         # host:     {} (Linux {}, {})\n\
         # started:  {}\n{}\
         # the resolved config follows: `antiskid simulate --config run.toml` runs the same stop\n\
         # (for a lockstep run without faults, the same trace bit for bit)\n\n",
        command.join(" "),
        env!("CARGO_PKG_VERSION"),
        read("/proc/sys/kernel/hostname"),
        read("/proc/sys/kernel/osrelease"),
        std::env::consts::ARCH,
        humantime::format_rfc3339_seconds(std::time::SystemTime::now()),
        scheduling.map_or(String::new(), |s| format!(
            "# schedulers: {s} (each stage's own, read back: summary.json services.stages)\n"
        )),
    )
}
