//! The signals the stages hand to each other, as the pure libraries see them: plain Rust types
//! with booleans, options and indices.
//!
//! Their fixed-layout wire forms (`#[repr(C)]`, `u8`/`u32` flags, padding) are in the
//! `antiskid-shared-types` crate and are converted once, at the IPC edge
//! (`services/lib/runtime/src/wire.rs`), so no pure crate knows how a sample travels.
//!
//! The MSD variable of the paper (section III.A) is [`msd`]: `ε = α λ + (1 − α) η`.

use crate::WHEELS;

/// The mixed slip–deceleration (MSD) variable `ε = α λ + (1 − α) η` of a slip `λ` and a
/// normalised wheel deceleration `η`, with MSD weight `α` (`α = 1`: slip alone).
pub fn msd(alpha: f64, slip: f64, eta: f64) -> f64 {
    alpha * slip + (1.0 - alpha) * eta
}

/// What the brake control unit measures at the start of control step `step` (plant → estimator).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct SensorSample {
    /// Control step index `k`.
    pub step: u64,
    /// Simulated time of the sample, `k Δt` (s).
    pub t_s: f64,
    /// Measured main-wheel angular speeds (rad/s).
    pub wheel_speed_radps: [f64; WHEELS],
    /// Measured aircraft ground-speed reference (m/s).
    pub ground_speed_mps: f64,
    /// Brake torque the actuator applies at this instant (N·m).
    pub torque_applied_nm: [f64; WHEELS],
}

/// What the estimator derives from the sensor samples (estimator → identifier and controller).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Estimate {
    pub step: u64,
    pub t_s: f64,
    /// Ground speed used for the slip (m/s).
    pub v_mps: f64,
    /// Slip λ_i of eq. (2).
    pub slip: [f64; WHEELS],
    /// Normalised wheel deceleration η_i = −ω̇_i r / g of eq. (2).
    pub eta: [f64; WHEELS],
    /// Filtered wheel angular acceleration ω̇_i (rad/s²).
    pub omega_dot: [f64; WHEELS],
    /// Friction coefficient μ_i of eq. (12).
    pub mu: [f64; WHEELS],
    /// Friction slope κ_i of eq. (13) (held while the slip barely moves).
    pub slope: [f64; WHEELS],
    /// Where `slope` was updated this step (false: held).
    pub slope_fresh: [bool; WHEELS],
    /// Load on each main wheel from the model with the estimated frictions (N).
    pub load_wheel_n: f64,
    /// MSD variable ε_i = [`msd`]`(α, λ_i, η_i)`.
    pub eps: [f64; WHEELS],
    /// Brake torque used in eq. (12) (N·m).
    pub torque_nm: [f64; WHEELS],
}

/// What the runway identifier concluded (identifier → controller).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct RunwayEstimate {
    pub step: u64,
    pub t_s: f64,
    /// Index of the identified surface in the configured surface table.
    pub surface: usize,
    /// Whether this window gave a verdict (false: the last one is held).
    pub fresh: bool,
    /// Verdict of the slip–friction plane (None: no evidence).
    pub by_slip_mu: Option<usize>,
    /// Verdict of the friction–slope plane (None: no evidence).
    pub by_mu_slope: Option<usize>,
    /// Pacejka coefficients θ1, θ2, θ3 of the identified surface.
    pub theta: [f64; 3],
    /// Its optimal slip λ_opt.
    pub optimal_slip: f64,
    /// Normalised wheel deceleration η_opt when holding λ_opt at the current speed.
    pub eta_opt: f64,
    /// MSD reference [`msd`]`(α, λ_opt, η_opt)`.
    pub eps_ref: f64,
}
