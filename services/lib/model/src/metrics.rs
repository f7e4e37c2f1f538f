//! Braking metrics: the AC25-7D slip efficiency of eq. (20) and the figures that go with it.
//!
//! # Slip efficiency, eq. (20)
//!
//! With `q = WSR / OPS` (wheel slip ratio over the optimal slip of the surface under the wheel):
//!
//! ```text
//! eff = 1.5 q − 0.5 q³                        WSR ≤ OPS
//! eff = 0.5 (1 + (1 − WSR) / (1 − OPS))       WSR > OPS
//! EFFICIENCY = ∫ eff dS / S
//! ```
//!
//! Both branches give 1 at `WSR = OPS`; `WSR = 0` gives 0, a locked wheel (`WSR = 1`) 0.5.
//! Negative slip (a wheel spun up past the ground speed) is counted as 0, the value at zero slip.
//! The integral over distance is taken with the trapezoidal rule between control samples, per
//! wheel; the overall efficiency is the mean of the four wheels (they cover the same distance).
//!
//! # The other figures
//!
//! Stopping distance and time (linearly interpolated to the sample where the speed crosses
//! `stop_speed`), peak slip, locked-wheel events (per wheel, each entry into slip > 0.5 is one
//! event), peak slip and overshoot over the optimal slip of the new surface in the window after
//! each surface change (1 s, or up to the next change if that comes sooner: an overshoot is
//! blamed on the change that caused it; a change is any change of the surface under any wheel,
//! and the overshoot is over each wheel's own optimal slip), RMS torque rate `sqrt(mean((ΔT/Δt)²))` of the applied torque over wheels
//! and steps (crew comfort), and peak deceleration.
//!
//! # Yaw moment
//!
//! Unequal brake forces left and right (a split-μ runway, or a controller that treats the wheels
//! differently) yaw the aircraft. About the c.g., with `y_i` the lateral position of wheel `i`
//! (positive to the right, [`crate::AircraftParams::wheel_lateral_m`]) and `F_i = μ_i N_i` its
//! tyre force (backwards), `M_z = Σ y_i F_i` (N·m, positive: the nose swings right). The pilot
//! holds it with the nose wheel and the rudder; the metrics report its peak `max |M_z|` and RMS
//! over the samples of the stop.

use crate::dynamics::WHEELS;
use serde::Serialize;

/// Slip above which a wheel counts as locked.
pub const LOCK_SLIP: f64 = 0.5;
/// Longest window after a surface change (s); it ends earlier at the next change.
pub const CHANGE_WINDOW_S: f64 = 1.0;

/// Instantaneous slip efficiency of eq. (20).
#[inline]
pub fn slip_efficiency(wsr: f64, ops: f64) -> f64 {
    let wsr = wsr.max(0.0);
    if wsr <= ops {
        let q = wsr / ops;
        1.5 * q - 0.5 * q * q * q
    } else {
        0.5 * (1.0 + (1.0 - wsr) / (1.0 - ops))
    }
}

/// One control sample as the metrics need it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Sample {
    pub t: f64,
    pub x: f64,
    pub v: f64,
    pub slip: [f64; WHEELS],
    /// Brake torque applied over the step that starts at this sample.
    pub torque: [f64; WHEELS],
    /// Index of the true surface under each wheel.
    pub surface: [usize; WHEELS],
    /// Optimal slip of the surface under each wheel.
    pub ops: [f64; WHEELS],
    /// Index of the true surface of the runway as a whole (under every wheel, or on a split
    /// stretch the one of least peak friction): what the identifier is judged against.
    pub runway: usize,
    /// Index of the surface the runway identifier reports at this sample.
    pub identified: usize,
    /// Tyre force of each wheel `μ_i N_i` (N).
    pub force: [f64; WHEELS],
}

/// Slip behaviour in the window after a surface change.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ChangeResponse {
    pub t_s: f64,
    /// Length of the window judged: [`CHANGE_WINDOW_S`], or less when the next change (or the
    /// stop) comes sooner (s).
    pub window_s: f64,
    /// The runway as a whole before and after (the surface of least peak friction).
    pub from: usize,
    pub to: usize,
    pub peak_slip: f64,
    /// `max(0, max_i slip_i − OPS_i(new surface under wheel i))` over the window.
    pub overshoot: f64,
    /// Time from the change until the identifier first reports the new surface (s); `None` if
    /// it never does before the next change or the stop.
    pub identification_lag_s: Option<f64>,
}

/// The metrics of one stop.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct Metrics {
    pub stop_distance_m: f64,
    pub stop_time_s: f64,
    pub stopped: bool,
    pub efficiency: f64,
    pub efficiency_per_wheel: [f64; WHEELS],
    pub peak_slip: f64,
    pub locked_wheel_events: u32,
    pub locked_wheel_events_per_wheel: [u32; WHEELS],
    pub surface_changes: Vec<ChangeResponse>,
    pub torque_rms_rate_nm_per_s: f64,
    pub peak_deceleration_mps2: f64,
    /// Share of samples at which the identifier reports the true surface.
    pub identification_accuracy: f64,
    /// Peak `|M_z|` of the yaw moment of the brake forces about the c.g. (N·m, module docs).
    pub yaw_moment_peak_nm: f64,
    /// RMS of `M_z` over the stop's samples (N·m).
    pub yaw_moment_rms_nm: f64,
}

/// Compute the metrics of a stop from its samples `0..=K`. The stop is where the speed first
/// reaches `stop_speed` (interpolated between the two samples around it); if it never does,
/// the last sample ends the run and `stopped` is false. A run of fewer than two samples (one
/// interrupted at its start) has no interval to measure: it is reported as not stopped, with its
/// one sample's distance and time and everything else zero. `wheel_y` is the lateral position
/// of each wheel (m, positive to the right) for the yaw moment.
pub fn compute(samples: &[Sample], stop_speed: f64, wheel_y: &[f64; WHEELS]) -> Metrics {
    if samples.len() < 2 {
        let (x, t) = samples.first().map_or((0.0, 0.0), |s| (s.x, s.t));
        return Metrics { stop_distance_m: x, stop_time_s: t, ..Metrics::default() };
    }
    let n = samples.len();
    let (stop_distance_m, stop_time_s, stopped, last_frac) = stop_point(samples, stop_speed);

    let mut eff_int = [0.0; WHEELS];
    let mut peak_slip = f64::NEG_INFINITY;
    let mut events = [0u32; WHEELS];
    let mut above = [false; WHEELS];
    let mut rate_sq = 0.0;
    let mut peak_decel = 0.0_f64;
    let (mut yaw_peak, mut yaw_sq) = (0.0_f64, 0.0);
    for k in 0..n {
        let s = &samples[k];
        let yaw: f64 = (0..WHEELS).map(|i| wheel_y[i] * s.force[i]).sum();
        yaw_peak = yaw_peak.max(yaw.abs());
        yaw_sq += yaw * yaw;
        for i in 0..WHEELS {
            peak_slip = peak_slip.max(s.slip[i]);
            let is_above = s.slip[i] > LOCK_SLIP;
            if is_above && !above[i] {
                events[i] += 1;
            }
            above[i] = is_above;
        }
        if k + 1 < n {
            let nx = &samples[k + 1];
            let frac = if k + 2 == n { last_frac } else { 1.0 };
            let dx = (nx.x - s.x) * frac;
            for i in 0..WHEELS {
                let e0 = slip_efficiency(s.slip[i], s.ops[i]);
                let e1 = slip_efficiency(nx.slip[i], nx.ops[i]);
                eff_int[i] += 0.5 * (e0 + e1) * dx;
            }
            let dt = nx.t - s.t;
            peak_decel = peak_decel.max((s.v - nx.v) / dt);
            if k + 2 < n {
                for i in 0..WHEELS {
                    let d = (nx.torque[i] - s.torque[i]) / dt;
                    rate_sq += d * d;
                }
            }
        }
    }
    let rate_count = ((n.saturating_sub(2)) * WHEELS).max(1) as f64;

    let surface_changes = surface_changes(samples);
    let correct = samples.iter().filter(|s| s.identified == s.runway).count();
    let dist = stop_distance_m.max(f64::MIN_POSITIVE);
    let per_wheel = eff_int.map(|e| e / dist);
    Metrics {
        stop_distance_m,
        stop_time_s,
        stopped,
        efficiency: per_wheel.iter().sum::<f64>() / WHEELS as f64,
        efficiency_per_wheel: per_wheel,
        peak_slip,
        locked_wheel_events: events.iter().sum(),
        locked_wheel_events_per_wheel: events,
        surface_changes,
        torque_rms_rate_nm_per_s: (rate_sq / rate_count).sqrt(),
        peak_deceleration_mps2: peak_decel,
        identification_accuracy: correct as f64 / n as f64,
        yaw_moment_peak_nm: yaw_peak,
        yaw_moment_rms_nm: (yaw_sq / n as f64).sqrt(),
    }
}

/// Where the stop ends: the distance, the time and whether the speed fell to `stop_speed`, the
/// last interval cut at the interpolated stop point (and the share of it kept). `samples` holds
/// two or more.
fn stop_point(samples: &[Sample], stop_speed: f64) -> (f64, f64, bool, f64) {
    let n = samples.len();
    let (a, b) = (&samples[n - 2], &samples[n - 1]);
    if b.v <= stop_speed && a.v > stop_speed {
        let frac = (a.v - stop_speed) / (a.v - b.v);
        (a.x + frac * (b.x - a.x), a.t + frac * (b.t - a.t), true, frac)
    } else {
        (b.x, b.t, b.v <= stop_speed, 1.0)
    }
}

/// The response to each change of the surface under the wheels: the peak slip and the overshoot
/// over the optimum within [`CHANGE_WINDOW_S`], and how long the identifier took to name it.
fn surface_changes(samples: &[Sample]) -> Vec<ChangeResponse> {
    let n = samples.len();
    let mut surface_changes = Vec::new();
    for k in 1..n {
        if samples[k].surface != samples[k - 1].surface {
            let t_c = samples[k].t;
            let new = samples[k].surface;
            let runway = samples[k].runway;
            let identification_lag_s = samples[k..]
                .iter()
                .take_while(|s| s.surface == new)
                .find(|s| s.identified == runway)
                .map(|s| s.t - t_c);
            let window: Vec<&Sample> =
                samples[k..].iter().take_while(|s| s.t < t_c + CHANGE_WINDOW_S && s.surface == new).collect();
            let peak = window.iter().flat_map(|s| s.slip).fold(f64::NEG_INFINITY, f64::max);
            let over =
                window.iter().flat_map(|s| (0..WHEELS).map(|i| s.slip[i] - s.ops[i])).fold(f64::NEG_INFINITY, f64::max);
            // up to the next sample after the window (the next change's, or one period on)
            let end = samples.get(k + window.len()).map_or(samples[n - 1].t, |s| s.t);
            surface_changes.push(ChangeResponse {
                t_s: t_c,
                window_s: (end - t_c).min(CHANGE_WINDOW_S),
                from: samples[k - 1].runway,
                to: runway,
                peak_slip: peak,
                overshoot: over.max(0.0),
                identification_lag_s,
            });
        }
    }

    surface_changes
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn efficiency_formula_hand_worked_cases() {
        let ops = 0.12;
        assert_eq!(slip_efficiency(ops, ops), 1.0);
        assert_eq!(slip_efficiency(0.0, ops), 0.0);
        assert_eq!(slip_efficiency(-0.02, ops), 0.0);
        // q = 0.5: 0.75 − 0.0625 = 0.6875
        assert!((slip_efficiency(0.06, ops) - 0.6875).abs() < 1e-12);
        // q = 0.9: 1.35 − 0.3645 = 0.9855 (the notes' "about 0.985")
        assert!((slip_efficiency(0.108, ops) - 0.9855).abs() < 1e-12);
        // WSR > OPS branch: WSR = 0.56, OPS = 0.12 -> 0.5 (1 + 0.44/0.88) = 0.75
        assert!((slip_efficiency(0.56, ops) - 0.75).abs() < 1e-12);
        assert!((slip_efficiency(1.0, ops) - 0.5).abs() < 1e-12);
        // continuous at OPS from above
        assert!((slip_efficiency(ops + 1e-9, ops) - 1.0).abs() < 1e-8);
    }

    const Y: [f64; 4] = [-2.3, -1.7, 1.7, 2.3];

    fn sample(k: usize, v: f64, x: f64, slip: f64, surface: usize) -> Sample {
        Sample {
            t: k as f64 * 0.005,
            x,
            v,
            slip: [slip; 4],
            torque: [1000.0 * k as f64; 4],
            surface: [surface; 4],
            ops: [0.1; 4],
            runway: surface,
            identified: 0,
            force: [0.0; 4],
        }
    }

    #[test]
    fn constant_slip_at_ops_scores_one_and_stop_is_interpolated() {
        // speed 2, 1.5, 1.0 -> crosses 1.2 at 60 % of the last interval
        let s = vec![sample(0, 2.0, 0.0, 0.1, 0), sample(1, 1.5, 1.0, 0.1, 0), sample(2, 1.0, 2.0, 0.1, 0)];
        let m = compute(&s, 1.2, &Y);
        assert!(m.stopped);
        assert!((m.stop_distance_m - 1.6).abs() < 1e-12);
        assert!((m.stop_time_s - 0.008).abs() < 1e-12);
        assert!((m.efficiency - 1.0).abs() < 1e-12);
        assert_eq!(m.locked_wheel_events, 0);
        // torque ramps 1000 N·m per 5 ms = 2e5 N·m/s, over the applied steps
        assert!((m.torque_rms_rate_nm_per_s - 2e5).abs() < 1e-6);
        assert!((m.peak_deceleration_mps2 - 100.0).abs() < 1e-9);
    }

    #[test]
    fn lock_events_and_change_response() {
        let slips = [0.1, 0.6, 0.7, 0.2, 0.9, 0.1];
        let s: Vec<Sample> = slips
            .iter()
            .enumerate()
            .map(|(k, &l)| sample(k, 10.0 - k as f64, k as f64, l, usize::from(k >= 1)))
            .collect();
        let m = compute(&s, 0.5, &Y);
        assert_eq!(m.locked_wheel_events, 8); // two entries per wheel
        assert_eq!(m.surface_changes.len(), 1);
        assert_eq!(m.surface_changes[0].peak_slip, 0.9);
        assert!((m.surface_changes[0].overshoot - 0.8).abs() < 1e-12);
        // the identifier (always 0 here) never reports the new surface 1
        assert_eq!(m.surface_changes[0].identification_lag_s, None);
        assert!((m.identification_accuracy - 1.0 / 6.0).abs() < 1e-12);
        assert!(!m.stopped);
    }

    #[test]
    fn a_change_window_ends_at_the_next_change() {
        // 0 -> 1 at sample 1, 1 -> 0 at sample 3; the deep slip at sample 4 follows the second
        // change and is not the first's
        let slips = [0.1, 0.2, 0.3, 0.1, 0.9, 0.1];
        let surf = [0, 1, 1, 0, 0, 0];
        let s: Vec<Sample> = (0..6).map(|k| sample(k, 10.0 - k as f64, k as f64, slips[k], surf[k])).collect();
        let m = compute(&s, 0.5, &Y);
        assert_eq!(m.surface_changes.len(), 2);
        let (a, b) = (&m.surface_changes[0], &m.surface_changes[1]);
        assert_eq!(a.peak_slip, 0.3);
        assert!((a.window_s - 0.010).abs() < 1e-12, "{}", a.window_s);
        assert_eq!(b.peak_slip, 0.9);
        assert!((b.window_s - 0.010).abs() < 1e-12, "{}", b.window_s);
    }

    /// A split stretch under the right gear (dry left, ice right: more force on the left) yaws
    /// the nose left; its peak and RMS are the moment's.
    #[test]
    fn yaw_moment_of_unequal_brake_forces() {
        let mut s: Vec<Sample> = (0..4).map(|k| sample(k, 10.0 - k as f64, k as f64, 0.1, 0)).collect();
        for (k, x) in s.iter_mut().enumerate() {
            let f = 1000.0 * (k + 1) as f64;
            x.force = [f, f, 0.2 * f, 0.2 * f];
        }
        let m = compute(&s, 0.5, &Y);
        // M = Σ y F = -(2.3 + 1.7) f + (1.7 + 2.3) 0.2 f = -3.2 f
        assert!((m.yaw_moment_peak_nm - 3.2 * 4000.0).abs() < 1e-9, "{}", m.yaw_moment_peak_nm);
        let rms = (3.2 * 1000.0) * ((1.0 + 4.0 + 9.0 + 16.0) / 4.0_f64).sqrt();
        assert!((m.yaw_moment_rms_nm - rms).abs() < 1e-9);
        // equal forces: no moment
        for x in &mut s {
            x.force = [500.0; 4];
        }
        assert_eq!(compute(&s, 0.5, &Y).yaw_moment_peak_nm, 0.0);
    }

    /// On a split change only the wheels that change see a new optimal slip; the overshoot is
    /// each wheel's over its own.
    #[test]
    fn overshoot_is_over_each_wheels_own_optimal_slip() {
        let mut s: Vec<Sample> = (0..4).map(|k| sample(k, 10.0 - k as f64, k as f64, 0.1, 0)).collect();
        for x in &mut s[2..] {
            x.surface = [0, 0, 2, 2];
            x.ops = [0.1, 0.1, 0.2, 0.2];
            x.slip = [0.15, 0.1, 0.25, 0.1];
            x.runway = 2;
        }
        let m = compute(&s, 0.5, &Y);
        assert_eq!(m.surface_changes.len(), 1);
        let c = &m.surface_changes[0];
        assert_eq!((c.from, c.to), (0, 2));
        assert!((c.overshoot - 0.05).abs() < 1e-12, "{}", c.overshoot);
        assert_eq!(c.peak_slip, 0.25);
    }
}
