//! The estimator: from the sensor samples only (never the plant's true state) it derives, per
//! wheel, the slip, the wheel deceleration, the friction coefficient, its slope and the MSD
//! variable (pure: no IPC, no clock, no files).
//!
//! # Equations
//!
//! ```text
//! λ_i  = (v_m − r ω_i) / v_m                                            (2)
//! d_i  = (ω_i(k) − ω_i(k−1)) / Δt         backward difference
//! ω̇_i  = LP(d_i),  T̃_i = LP(T_i)            the same first-order low-pass on both
//! η_i  = −ω̇_i r / g                                                       (2)
//! F_i  = (T̃_i + J ω̇_i) / r                 tyre force, from J ω̇ = r μ N − T    (12)
//! N_m  = (W (b − μ_f H) − H Σ F_i) / (a + b − μ_f H),   N_i = N_m / 4,   W = m g − k_y v_m²
//! μ_i  = F_i / N_i                                                        (12)
//! κ_i  = (μ_i(k) − μ_i(k−1)) / (λ_i(k) − λ_i(k−1))   if |Δλ| ≥ Δλ_min, else held   (13)
//! ε_i  = α λ_i + (1 − α) η_i
//! ```
//!
//! **Sign convention.** Eq. (12) prints `(T_b − ω̇ J)/r`; with eq. (1)'s `J ω̇ = r μ N − T_b`
//! the tyre force is `(T_b + J ω̇)/r` (a braked wheel decelerates, `ω̇ < 0`, so the tyre force
//! is less than `T/r`).
//!
//! **The load** uses the model with the estimated frictions. Eq. (1)'s moment balance with four
//! equal main-wheel loads needs `Σ μ_i N_i`, which is exactly the estimated total tyre force
//! `Σ F_i`, so the loads follow in closed form without iterating (see `antiskid_model::dynamics`
//! for the balance).
//!
//! **The derivative filter** is a backward difference followed by a first-order low-pass of
//! cut-off `decel_filter_hz` (`LP(x)_k = LP_{k−1} + β (x_k − LP_{k−1})`,
//! `β = 1 − exp(−2π f_c Δt)`). The backward difference over one period is exactly the mean
//! deceleration over the last period, which is what the torque applied over that period
//! produced, so eq. (12) is exact on noise-free data when the torque is filtered the same way
//! (both see the same delay). The low-pass limits the wheel-speed noise amplified by the
//! derivative (a 0.05 rad/s noise gives about 14 rad/s², η ≈ 0.6, unfiltered at 5 ms); 0 Hz
//! turns it off. The torque used is the actuator torque the BCU reads at the sample.
//!
//! **The paper's noise model** (`sensors.noise.model = "estimate"`, [`Estimator::update_with`]):
//! the error `n_λ` is added to `λ_i` and `n_η` to `η_i` (as `ω̇_i − n_η g / r`) before
//! eqs. (12), (13) and ε, so the friction, the slope and the load are those of the corrupted
//! signals.
//!
//! **The slope guard** holds the last slope while `|Δλ| < slope_min_dslip`: the ratio of two tiny
//! differences is noise.
//!
//! **The ground-speed observer.** The slip divides by the ground speed, and a BCU's ground-speed
//! reference is poor (section IV.B.2: larger errors than the wheel speeds, and spikes). At 6 m/s
//! a 2 m/s spike is a slip error of 0.3: enough to make any slip-based law lock a wheel. The
//! estimator therefore tracks the speed with the model's own deceleration, computed from the
//! tyre forces it has just estimated, and corrects it with the measurement:
//!
//! ```text
//! v̂⁻ = v̂ − Δt (Σ F_i + μ_f N_f + k_x v̂² − F_v) / m          (eq. 1b with the estimated forces)
//! e  = v_m − v̂⁻
//! v̂  = v̂⁻ + K e      if |e| ≤ gate · v̂⁻,   else v̂⁻ (a spike: rejected)
//! ```
//!
//! with `K = speed_observer_gain` and the relative `gate = speed_gate_rel`. After `speed_gate_reset` rejected
//! samples in a row the measurement is taken as it is (so a real disagreement cannot be
//! ignored for ever). `K = 1` turns the observer off (the slip uses the measured speed
//! directly, as in the paper).
//!
//! **The start.** The observer needs a first value. Before the first brake command the wheels
//! roll free, so `r ω_i` is the ground speed, measured about ten times better than the
//! ground-speed sensor (σ 0.05 rad/s on the wheels, 0.2 % at 10 m/s and four of them, against
//! 1 % and spikes). When the first sample is the stop's (step 0), no torque is applied and the
//! wheels agree within 0.5 %, the observer starts from their mean; otherwise (an estimator
//! restarted mid-stop, where a released wheel spins up below the ground speed) from the
//! measurement; with `K = 1` (no observer, the paper's) always from the measurement. The first slips of a stop are then accurate, which is what the
//! identifier's first verdict needs (measured: the noisy 10 m/s wet start, seed 4, read slip
//! −0.006 at the first sample where the truth is 0).

use antiskid_model::signals::{Estimate, EstimateError, SensorSample, msd};
use antiskid_model::{AircraftParams, WHEELS};
use serde::{Deserialize, Serialize};

/// Largest relative spread of the wheels' `r ω` for the first sample to count them free-rolling.
const FREE_ROLLING_SPREAD: f64 = 0.005;

/// Estimator settings (config section `[estimator]`).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct EstimatorConfig {
    /// Cut-off of the low-pass after the backward difference (Hz); 0 = no filter.
    pub decel_filter_hz: f64,
    /// Smallest slip change for which eq. (13) updates the slope.
    pub slope_min_dslip: f64,
    /// Ground speed below which the slip is computed with this floor (m/s).
    pub min_speed_mps: f64,
    /// Gain K of the ground-speed observer per sample, (0, 1]; 1 = use the measurement as it is.
    pub speed_observer_gain: f64,
    /// Relative innovation above which a ground-speed sample is rejected as a spike.
    pub speed_gate_rel: f64,
    /// Rejected samples in a row after which the measurement is accepted anyway.
    pub speed_gate_reset: u32,
}

impl Default for EstimatorConfig {
    fn default() -> Self {
        Self {
            decel_filter_hz: 0.0,
            slope_min_dslip: 2e-4,
            min_speed_mps: 0.5,
            speed_observer_gain: 0.1,
            speed_gate_rel: 0.04,
            speed_gate_reset: 10,
        }
    }
}

/// The estimator state.
#[derive(Clone, Debug)]
pub struct Estimator {
    p: AircraftParams,
    cfg: EstimatorConfig,
    alpha: f64,
    dt: f64,
    beta: f64,
    prev: Option<SensorSample>,
    omega_dot: [f64; WHEELS],
    torque: [f64; WHEELS],
    v_hat: f64,
    rejected: u32,
    force_sum: f64,
    n_front: f64,
    last: Estimate,
}

impl Estimator {
    /// `alpha` is the MSD weight of `ε = α λ + (1 − α) η`; `dt` the control period.
    pub fn new(p: AircraftParams, cfg: EstimatorConfig, alpha: f64, dt: f64) -> Self {
        let beta = if cfg.decel_filter_hz > 0.0 {
            1.0 - (-2.0 * core::f64::consts::PI * cfg.decel_filter_hz * dt).exp()
        } else {
            1.0
        };
        Self {
            p,
            cfg,
            alpha,
            dt,
            beta,
            prev: None,
            omega_dot: [0.0; WHEELS],
            torque: [0.0; WHEELS],
            v_hat: 0.0,
            rejected: 0,
            force_sum: 0.0,
            n_front: 0.0,
            last: Estimate::default(),
        }
    }

    /// The last estimate.
    pub fn last(&self) -> &Estimate {
        &self.last
    }

    /// The ground speed the wheels give at the start of the stop (module docs: the start):
    /// `r ω`, mean over the wheels, at step 0 with no torque applied and the wheels agreeing
    /// within `FREE_ROLLING_SPREAD`; `None` otherwise, and with no observer (`K = 1`).
    fn free_rolling_speed(&self, s: &SensorSample) -> Option<f64> {
        let r = self.p.wheel_radius_m;
        let observer = self.cfg.speed_observer_gain < 1.0;
        let free = s.step == 0 && s.torque_applied_nm.iter().all(|&t| t == 0.0);
        if !observer || !free || s.wheel_speed_radps.iter().any(|w| !w.is_finite()) {
            return None;
        }
        let speeds = s.wheel_speed_radps.map(|w| r * w);
        let mean = speeds.iter().sum::<f64>() / WHEELS as f64;
        let spread = speeds.iter().fold(0.0_f64, |m, &x| m.max((x - mean).abs()));
        (mean > self.cfg.min_speed_mps && spread <= FREE_ROLLING_SPREAD * mean).then_some(mean)
    }

    /// Process one sensor sample.
    pub fn update(&mut self, s: &SensorSample) -> Estimate {
        self.update_with(s, None)
    }

    /// Process one sensor sample, with `added` (the paper's noise model, module docs) added to
    /// the slip and the deceleration before the friction, its slope and ε are derived from
    /// them. The derivative filter keeps its own state (the noise is added to its output); the
    /// speed observer's force sum is the corrupted one, as a BCU's would be.
    pub fn update_with(&mut self, s: &SensorSample, added: Option<&EstimateError>) -> Estimate {
        let p = self.p;
        let r = p.wheel_radius_m;
        let v_meas = if s.ground_speed_mps.is_finite() { s.ground_speed_mps } else { self.v_hat };
        // the time since the last sample: one period, or more where the samples between were
        // never seen (a period the realtime plant skipped, or one the estimator fell behind
        // on); the observer predicts over it and the filters take as many steps
        let gap = self.prev.map_or(1, |q| s.step.saturating_sub(q.step).clamp(1, 1000));
        let (dt, beta) = if gap == 1 {
            (self.dt, self.beta)
        } else {
            (self.dt * gap as f64, 1.0 - (1.0 - self.beta).powi(gap as i32))
        };
        self.v_hat = match self.prev {
            None => self.free_rolling_speed(s).unwrap_or(v_meas),
            Some(_) => {
                let decel = (self.force_sum + p.mu_front * self.n_front + p.drag_coeff * self.v_hat * self.v_hat
                    - p.residual_thrust_n)
                    / p.mass_kg;
                let predicted = (self.v_hat - dt * decel).max(0.0);
                let innovation = v_meas - predicted;
                if innovation.abs() <= self.cfg.speed_gate_rel * predicted || self.rejected >= self.cfg.speed_gate_reset
                {
                    self.rejected = 0;
                    predicted + self.cfg.speed_observer_gain * innovation
                } else {
                    self.rejected += 1;
                    predicted
                }
            }
        };
        let v = self.v_hat.max(self.cfg.min_speed_mps);
        let mut e = Estimate { step: s.step, t_s: s.t_s, v_mps: self.v_hat, ..Estimate::default() };
        match &self.prev {
            None => {
                self.omega_dot = [0.0; WHEELS];
                self.torque = s.torque_applied_nm;
            }
            Some(prev) => {
                for i in 0..WHEELS {
                    let d = (s.wheel_speed_radps[i] - prev.wheel_speed_radps[i]) / dt;
                    self.omega_dot[i] += beta * (d - self.omega_dot[i]);
                    self.torque[i] += beta * (s.torque_applied_nm[i] - self.torque[i]);
                }
            }
        }
        let mut force = [0.0; WHEELS];
        for i in 0..WHEELS {
            e.slip[i] = (v - r * s.wheel_speed_radps[i]) / v;
            e.omega_dot[i] = self.omega_dot[i];
            if let Some(n) = added {
                e.slip[i] += n.slip[i];
                e.omega_dot[i] -= n.eta[i] * p.gravity_mps2 / r;
            }
            e.eta[i] = -e.omega_dot[i] * r / p.gravity_mps2;
            force[i] = (self.torque[i] + p.wheel_inertia_kgm2 * e.omega_dot[i]) / r;
            e.torque_nm[i] = self.torque[i];
            e.actuator_nm[i] = s.torque_applied_nm[i];
        }
        let w = p.mass_kg * p.gravity_mps2 - p.lift_coeff * v * v;
        let h = p.cg_height_m;
        let n_main = (w * (p.cg_to_nose_axle_m - p.mu_front * h) - h * force.iter().sum::<f64>())
            / (p.cg_to_main_axle_m + p.cg_to_nose_axle_m - p.mu_front * h);
        e.load_wheel_n = (n_main / WHEELS as f64).max(1.0);
        self.force_sum = force.iter().sum();
        self.n_front = (w - n_main).max(0.0);
        for i in 0..WHEELS {
            e.mu[i] = force[i] / e.load_wheel_n;
            e.eps[i] = msd(self.alpha, e.slip[i], e.eta[i]);
            let dl = e.slip[i] - self.last.slip[i];
            if self.prev.is_some() && dl.abs() >= self.cfg.slope_min_dslip {
                e.slope[i] = (e.mu[i] - self.last.mu[i]) / dl;
                e.slope_fresh[i] = true;
            } else {
                e.slope[i] = self.last.slope[i];
            }
        }
        self.prev = Some(*s);
        self.last = e;
        e
    }
}

#[cfg(test)]
mod tests;
