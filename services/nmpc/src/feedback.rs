//! Output feedback: the measured ε corrects the slip the prediction starts from (offset-free
//! MPC with a disturbance on the slip estimate).
//!
//! Without it the NMPC is a state-feedback law on the *estimated* slip: the prediction starts
//! from `λ̂`, and the measured wheel deceleration never enters the loop (ε only weights the
//! cost). Here, per wheel, the slip estimate is modelled as the true slip plus a slowly varying
//! disturbance `d` (the estimate's error: a poor aircraft-speed reference, section IV.B.2),
//! estimated from the controlled output `y = ε = α λ + (1 − α) η` as measured:
//!
//! ```text
//! λ̂_k      = λ_k + d_k,           d_{k+1} = d_k + w_k,   w_k ~ N(0, σ_d²)
//! x0_k     = λ̂_k − d̂_k                                   the slip the prediction starts from
//! ŷ_{k+1}  = α (λ_1 + d̂_k) + (1 − α) η̄_1                 predicted measurement of ε at k+1
//! η̄_1      = r (ω_0 − ω_1) / (g Δt)                       the period's mean wheel deceleration
//! ```
//!
//! where `λ_1`, `ω_1` are the prediction's slip and wheel speed at the end of the sample from
//! `x0_k` under the torque applied and `ω_0 = (1 − x0_k) v̂ / r`. `η̄_1` is what the estimator
//! measures at `k+1` (its backward difference of the wheel speeds, which are accurate). At `k+1`
//! the innovation `e = ε_m − ŷ` updates `d̂` by a scalar Kalman filter (random-walk state,
//! measurement noise σ_y):
//!
//! ```text
//! H  = ∂ŷ/∂d̂ = α (1 − ∂λ_1/∂x0) − (1 − α) ∂η̄_1/∂x0       (finite difference of the prediction)
//! P⁻ = P + σ_d²,   K = P⁻ H / (H² P⁻ + σ_y²),   d̂ ← clamp(d̂ + K e, ±d_max),   P = (1 − K H) P⁻
//! ```
//!
//! Why the deceleration makes `d` observable: the wheel settles on the equilibrium slip of its
//! torque within a few milliseconds (the slip time constant is 1–9 ms, [`crate::prediction`]),
//! so `ω_1` hardly depends on where it started, and `η̄_1` does, through `ω_0`:
//! `∂η̄_1/∂x0 ≈ −v (1 − ∂λ_1/∂x0) / (g Δt)`, about −1000 per unit slip at 50 m/s. A slip error
//! of 0.01 is a deceleration error of about 10 g in that output, against a deceleration noise of
//! a few thousandths of g: with `α < 1` the filter is almost dead-beat (`K ≈ 1/H`), `d̂` follows
//! the estimate's error within a sample and what is left in `x0` is its change over one period.
//! With `α = 1` (slip-NMPC, `y = λ`) the same filter has `H = 1 − ∂λ_1/∂x0` (the model's
//! equilibrium slip against the measured one) and a gain set by σ_d / σ_y: it removes a slow
//! error but trusts the model's equilibrium only as far as the ratio says. The two controllers
//! differ only in α.
//!
//! A constant error is removed (the closed-loop test `output_feedback_removes_a_slip_bias`:
//! a +0.02 bias on dry, msd-nmpc held the true slip at 0.099 without it, at 0.119 with it, the
//! optimum 0.117; efficiency 96.7 → 99.8 %). Model mismatch is absorbed into `d̂` as well (a
//! wrong surface shifts the equilibrium), so `d̂` and `P` restart when the surface under the
//! wheel changes or the wheel was released, `d̂` is clamped to `±max_disturbance` and changes
//! by at most `max_rate_per_s`.
//!
//! **Where it fails: at the friction peak.** The controller holds the wheel at the optimum slip,
//! where `∂μ/∂λ = 0`: there the tyre force, hence the wheel's deceleration and the slip's
//! evolution over a period, do not depend on the slip to first order (`∂λ_1/∂x0 → 1`,
//! `∂η̄_1/∂x0 → 0`, so `H → 0`), and past it `H` changes sign. The slip error is unobservable
//! from the output exactly where the wheel is held. Measured on dry (msd-nmpc, the bias run
//! above): `H` is 100–200 in the first braked samples, about −0.7 at the operating point. The
//! filter therefore updates only where `H ≥ 20` (it learns a bias in the transients below the
//! peak and holds it). With noise the trouble is worse: a wheel that a noise excursion pushed
//! past the peak decelerates faster than the model at `x0` predicts, which the filter reads as
//! "the slip is lower than measured", and the NMPC brakes harder: without the `H` gate the
//! noisy dry stop ran at slip 0.17–0.19 with `d̂` at its clamp; with it, the noise study still
//! measures a larger drop with the observer than without (`docs/campaign/noise-study.md`). The
//! observer is off by default (`enabled = false`).
//!
//! # The kinematic filter (`kinematic = true`)
//!
//! The part of the deceleration's information that needs no tyre model: over one period
//! `λ = 1 − r ω / v` changes by what the wheel speed and the ground speed did,
//!
//! ```text
//! λ⁻_k = λ̃_{k−1} + (g η_k Δt + (1 − λ̃_{k−1}) (v̂_k − v̂_{k−1})) / v̂_k      (−r Δω = g η Δt)
//! λ̃_k  = λ⁻_k + K_k (λ̂_k − λ⁻_k),   K_k = P⁻/(P⁻ + σ_λ²),   P⁻ = P + σ_k²,   P = (1 − K) P⁻
//! ```
//!
//! (`kinematic_sigma` = σ_k, the propagation's error per sample; `slip_sigma` = σ_λ, the slip
//! estimate's noise; at the defaults `K → 0.18`), with `|λ̃ − λ̂| ≤ max_disturbance`, restarted
//! at a released wheel. It holds at the peak as anywhere: the wheel speeds are accurate, so a
//! slip-estimate error that the wheels do not show (the paper's noise model: a poor aircraft
//! speed) is filtered, a real slip change passes at once. It cannot remove a constant bias (it
//! tracks the estimate's mean). It uses the measured deceleration, not the output ε: it serves
//! slip-NMPC as well as MSD-NMPC, and the noise study gives it to both.

use antiskid_model::signals::KinematicTuning;
use serde::{Deserialize, Serialize};

/// Output-feedback settings (config section `[controller.nmpc.feedback]`).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FeedbackConfig {
    /// Correct the prediction's initial slip by the measured output (module docs).
    pub enabled: bool,
    /// σ_d: how much the slip-estimate error may change per sample.
    pub disturbance_sigma: f64,
    /// σ_y: noise of the measured output ε (the slip's share and the deceleration's).
    pub output_sigma: f64,
    /// |d̂| never exceeds this.
    pub max_disturbance: f64,
    /// |d̂| changes by at most this per second.
    pub max_rate_per_s: f64,
    /// Filter the slip estimate with the measured deceleration first (module docs).
    pub kinematic: bool,
    /// σ of the kinematic propagation's error per sample.
    pub kinematic_sigma: f64,
    /// σ of the slip estimate's noise the kinematic filter assumes.
    pub slip_sigma: f64,
}

impl FeedbackConfig {
    /// The kinematic filter's tuning (`kinematic_sigma`, `slip_sigma`, `max_disturbance`).
    pub fn kinematic_tuning(&self) -> KinematicTuning {
        KinematicTuning {
            propagation_sigma: self.kinematic_sigma,
            slip_sigma: self.slip_sigma,
            max_correction: self.max_disturbance,
        }
    }
}

impl Default for FeedbackConfig {
    fn default() -> Self {
        Self {
            enabled: false,
            disturbance_sigma: 0.005,
            output_sigma: 0.01,
            max_disturbance: KinematicTuning::DEFAULT.max_correction,
            max_rate_per_s: 10.0,
            kinematic: true,
            kinematic_sigma: KinematicTuning::DEFAULT.propagation_sigma,
            slip_sigma: KinematicTuning::DEFAULT.slip_sigma,
        }
    }
}

/// What the last sample predicted for the next measurement of one wheel.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Predicted {
    /// `α λ_1 + (1 − α) η̄_1` (without the `α d̂` term).
    pub output: f64,
    /// `∂ŷ/∂d̂`.
    pub gain: f64,
    /// The surface the prediction was made on.
    pub surface: usize,
}

/// One wheel's estimate of the slip-estimate error.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SlipObserver {
    /// d̂.
    pub disturbance: f64,
    /// Its variance P.
    pub variance: f64,
    pub pending: Option<Predicted>,
}

impl SlipObserver {
    pub fn new(cfg: &FeedbackConfig) -> Self {
        Self { disturbance: 0.0, variance: initial_variance(cfg), pending: None }
    }

    /// Update `d̂` with the measured output `measured` (ε with the controller's α) of a sample
    /// whose wheel stands on `surface`; returns the corrected slip `λ̂ − d̂`.
    pub fn update(
        &mut self,
        cfg: &FeedbackConfig,
        alpha: f64,
        dt: f64,
        slip: f64,
        measured: f64,
        surface: usize,
    ) -> f64 {
        match self.pending.take() {
            // past the friction peak the model's slip diverges from its start (∂λ_1/∂x0 > 1) and
            // H changes sign: the deceleration no longer pins the slip, `d̂` is held
            Some(p) if p.surface == surface && measured.is_finite() && p.gain < MIN_GAIN => {}
            Some(p) if p.surface == surface && measured.is_finite() => {
                let innovation = measured - (p.output + alpha * self.disturbance);
                let prior = self.variance + cfg.disturbance_sigma * cfg.disturbance_sigma;
                let s = p.gain * p.gain * prior + cfg.output_sigma * cfg.output_sigma;
                let k = if s > 0.0 { prior * p.gain / s } else { 0.0 };
                let rate = cfg.max_rate_per_s * dt;
                let d = self.disturbance + (k * innovation).clamp(-rate, rate);
                if d.is_finite() {
                    self.disturbance = d.clamp(-cfg.max_disturbance, cfg.max_disturbance);
                    self.variance = ((1.0 - k * p.gain) * prior).max(0.0);
                }
            }
            Some(_) => self.restart(cfg),
            None => {}
        }
        slip - self.disturbance
    }

    /// Forget `d̂` (a new surface, a released wheel).
    pub fn restart(&mut self, cfg: &FeedbackConfig) {
        *self = Self::new(cfg);
    }
}

/// Smallest `H = ∂ŷ/∂d̂` at which the filter updates.
const MIN_GAIN: f64 = 20.0;

/// The prior variance of `d̂`: the slip estimate's error, about the output noise.
fn initial_variance(cfg: &FeedbackConfig) -> f64 {
    cfg.output_sigma * cfg.output_sigma
}
