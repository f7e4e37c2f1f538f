//! Outputs of a run: `trace.csv`, `summary.json` and the printed summary table.

use crate::sim::{IntegratorTotals, Run};
use antiskid_model::metrics::ChangeResponse;
use antiskid_model::WHEEL_NAMES;
use serde::Serialize;
use std::collections::BTreeMap;
use std::io;
use std::path::Path;

/// The trace columns, in order.
pub fn trace_header() -> Vec<String> {
    let mut h: Vec<String> = ["t_s", "x_m", "v_mps", "runway_true", "ops_true"].map(String::from).to_vec();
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
    h.push("noise_v_mps".into());
    for w in WHEEL_NAMES {
        h.push(format!("noise_omega_{w}_radps"));
    }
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
        rec.push(run.surface_names[r.surface].clone());
        rec.push(r.optimal_slip.to_string());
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
        rec.push(r.noise.ground_speed_mps.to_string());
        for i in 0..4 {
            rec.push(r.noise.wheel_speed_radps[i].to_string());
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
}

/// `summary.json`.
#[derive(Clone, Debug, Serialize)]
pub struct Summary {
    pub controller: String,
    pub scenario: String,
    pub noise: bool,
    pub stopped: bool,
    pub stop_distance_m: f64,
    pub stop_time_s: f64,
    pub efficiency: f64,
    pub efficiency_per_wheel: BTreeMap<String, f64>,
    pub peak_slip: f64,
    pub locked_wheel_events: u32,
    pub locked_wheel_events_per_wheel: BTreeMap<String, u32>,
    pub oracle_stop_distance_m: f64,
    pub stop_distance_ratio: f64,
    pub surface_changes: Vec<ChangeReport>,
    pub torque_rms_rate_nm_per_s: f64,
    pub peak_deceleration_mps2: f64,
    pub steps: usize,
    pub control_period_s: f64,
    pub integrator: IntegratorTotals,
}

impl Summary {
    pub fn new(run: &Run, scenario: &str, noise: bool, oracle_stop_distance_m: f64, dt: f64) -> Self {
        let m = &run.metrics;
        let by_wheel = |v: [f64; 4]| WHEEL_NAMES.iter().zip(v).map(|(n, x)| (n.to_string(), x)).collect();
        let change = |c: &ChangeResponse| ChangeReport {
            t_s: c.t_s,
            from: run.surface_names[c.from].clone(),
            to: run.surface_names[c.to].clone(),
            peak_slip: c.peak_slip,
            overshoot: c.overshoot,
        };
        Self {
            controller: run.controller.as_str().into(),
            scenario: scenario.into(),
            noise,
            stopped: m.stopped,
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
            oracle_stop_distance_m,
            stop_distance_ratio: m.stop_distance_m / oracle_stop_distance_m,
            surface_changes: m.surface_changes.iter().map(change).collect(),
            torque_rms_rate_nm_per_s: m.torque_rms_rate_nm_per_s,
            peak_deceleration_mps2: m.peak_deceleration_mps2,
            steps: run.rows.len().saturating_sub(1),
            control_period_s: dt,
            integrator: run.integrator,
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
        s += &format!("scenario {}, controller {}{}\n", self.scenario, self.controller, if self.noise { ", with noise" } else { "" });
        s += &format!("  {:<22}{:>10.2} m   (oracle {:.2} m, ratio {:.4})\n", "stop distance", self.stop_distance_m, self.oracle_stop_distance_m, self.stop_distance_ratio);
        s += &format!("  {:<22}{:>10.3} s{}\n", "stop time", self.stop_time_s, if self.stopped { "" } else { "   (did NOT stop: max_time_s reached)" });
        s += &format!("  {:<22}{:>10.2} %   ({})\n", "slip efficiency", self.efficiency * 100.0, eff.join(", "));
        s += &format!("  {:<22}{:>10.4}\n", "peak slip", self.peak_slip);
        s += &format!("  {:<22}{:>10}\n", "locked-wheel events", self.locked_wheel_events);
        for c in &self.surface_changes {
            s += &format!("  {:<22}{:>10.4}   (peak slip in the 1 s after {} -> {} at {:.3} s)\n", "overshoot", c.overshoot, c.from, c.to, c.t_s);
        }
        s += &format!("  {:<22}{:>10.0} N·m/s\n", "RMS torque rate", self.torque_rms_rate_nm_per_s);
        s += &format!("  {:<22}{:>10.2} m/s²\n", "peak deceleration", self.peak_deceleration_mps2);
        s += &format!("  {:<22}{:>10}\n", "control steps", self.steps);
        s
    }
}
