//! The signals the stages hand to each other, as the pure libraries see them: plain Rust types
//! with booleans, options and indices.
//!
//! Their fixed-layout wire forms (`#[repr(C)]`, `u8`/`u32` flags, padding) are in the
//! `antiskid-shared-types` crate and are converted once, at the IPC edge
//! (`services/lib/runtime/src/wire.rs`), so no pure crate knows how a sample travels.
//!
//! The MSD variable of the paper (section III.A) is [`msd`]: `ε = α λ + (1 − α) η`.

use crate::dynamics::optimal_eta;
use crate::{AircraftParams, Pacejka, Surface, WHEELS};

/// The mixed slip–deceleration (MSD) variable `ε = α λ + (1 − α) η` of a slip `λ` and a
/// normalised wheel deceleration `η`, with MSD weight `α` (`α = 1`: slip alone).
pub fn msd(alpha: f64, slip: f64, eta: f64) -> f64 {
    alpha * slip + (1.0 - alpha) * eta
}

/// The slip change over one period `dt` that the wheel's own deceleration and the speed change
/// give, without a tyre model: with `λ = 1 − r ω / v` and `−r Δω = g η Δt`,
/// `Δλ = (g η Δt + (1 − λ) Δv) / v`, from slip `slip_from`, with the speed change `dv` to the
/// speed `v` at the end of the period. The identifier's spike test and the NMPC's kinematic
/// filter use it.
pub fn kinematic_slip_change(g: f64, eta: f64, dt: f64, slip_from: f64, dv: f64, v: f64) -> f64 {
    (g * eta * dt + (1.0 - slip_from) * dv) / v
}

/// The tuning of a [`KinematicFilter`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct KinematicTuning {
    /// σ of the propagation's error per sample.
    pub propagation_sigma: f64,
    /// σ of the slip estimate's noise.
    pub slip_sigma: f64,
    /// The filtered slip stays within this of the estimate.
    pub max_correction: f64,
}

impl KinematicTuning {
    /// The defaults of the NMPC's filter (`controller.nmpc.feedback`), which the identifier's
    /// rise test uses too.
    pub const DEFAULT: Self = Self { propagation_sigma: 0.002, slip_sigma: 0.01, max_correction: 0.05 };
}

/// One wheel's (or one group's) kinematic slip filter: the part of the deceleration's
/// information that needs no tyre model. Over one period the slip changes by what the wheel
/// speed and the ground speed did ([`kinematic_slip_change`]), so
///
/// ```text
/// λ⁻_k = λ̃_{k−1} + (g η_k Δt + (1 − λ̃_{k−1}) (v̂_k − v̂_{k−1})) / v̂_k
/// λ̃_k  = λ⁻_k + K_k (λ̂_k − λ⁻_k),   K_k = P⁻/(P⁻ + σ_λ²),   P⁻ = P + σ_k²,   P = (1 − K) P⁻
/// ```
///
/// with `|λ̃ − λ̂| ≤ max_correction` (at σ_k = 0.002, σ_λ = 0.01, `K → 0.18`). A slip-estimate
/// error that the wheel speeds do not show (a poor aircraft speed, a spike of the paper's noise
/// model) is filtered; a real slip change passes at once, since the measured deceleration
/// carries it. It cannot remove a constant bias (it tracks the estimate's mean). The NMPC
/// (`controller.nmpc.feedback.kinematic`) and the identifier's rise test use it.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct KinematicFilter {
    /// λ̃ and the speed of the last sample (`None` before the first).
    last: Option<(f64, f64)>,
    variance: f64,
}

/// Below this speed (m/s) the propagation divides by this.
const KINEMATIC_MIN_SPEED: f64 = 0.5;

impl KinematicFilter {
    /// The filtered slip of this sample from the estimate's slip `slip`, its deceleration `eta`
    /// (units of g, the period's mean) and speed `v`; `g` is gravity, `dt` the period.
    pub fn update(&mut self, tuning: &KinematicTuning, dt: f64, g: f64, slip: f64, eta: f64, v: f64) -> f64 {
        let filtered = match self.last {
            Some((prev, v_prev)) if slip.is_finite() && eta.is_finite() && v.is_finite() => {
                let vs = v.max(KINEMATIC_MIN_SPEED);
                let predicted = prev + kinematic_slip_change(g, eta, dt, prev, v - v_prev, vs);
                let prior = self.variance + tuning.propagation_sigma * tuning.propagation_sigma;
                let k = prior / (prior + tuning.slip_sigma * tuning.slip_sigma);
                self.variance = (1.0 - k) * prior;
                let x = predicted + k * (slip - predicted);
                slip + (x - slip).clamp(-tuning.max_correction, tuning.max_correction)
            }
            _ => {
                self.variance = tuning.slip_sigma * tuning.slip_sigma;
                slip
            }
        };
        self.last = Some((filtered, v));
        filtered
    }

    /// Start again from the estimate (a released wheel).
    pub fn restart(&mut self) {
        *self = Self::default();
    }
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
    /// The torque the actuator applies at the sample instant, as measured (N·m): where a
    /// lagging valve starts from.
    pub actuator_nm: [f64; WHEELS],
}

/// The identifier's verdict for one wheel: the surface under it and the reference it gives.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct WheelRunway {
    /// Index of the identified surface in the configured surface table.
    pub surface: usize,
    /// Pacejka coefficients θ1, θ2, θ3 of the identified surface.
    pub theta: [f64; 3],
    /// Its optimal slip λ_opt.
    pub optimal_slip: f64,
    /// Normalised wheel deceleration η_opt when holding λ_opt at the current speed.
    pub eta_opt: f64,
    /// MSD reference [`msd`]`(α, λ_opt, η_opt)`.
    pub eps_ref: f64,
}

impl WheelRunway {
    /// The verdict "surface `index` (`s`)" at speed `v` with MSD weight `alpha`, the main wheels'
    /// peak frictions averaging `mean_peak` (the body's deceleration, and with it `η_opt`, is
    /// that of all wheels at their optimum: on a split runway less than `s` alone would give).
    pub fn on(p: &AircraftParams, index: usize, s: &Surface, v: f64, alpha: f64, mean_peak: f64) -> Self {
        let eta_opt = optimal_eta(p, v, s.optimal_slip, mean_peak);
        Self {
            surface: index,
            theta: [s.curve.theta1, s.curve.theta2, s.curve.theta3],
            optimal_slip: s.optimal_slip,
            eta_opt,
            eps_ref: msd(alpha, s.optimal_slip, eta_opt),
        }
    }

    /// The identified friction curve.
    pub fn curve(&self) -> Pacejka {
        Pacejka { theta1: self.theta[0], theta2: self.theta[1], theta3: self.theta[2] }
    }

    /// The verdict for each wheel of the surfaces `wheels` (indices into `surfaces`).
    pub fn of_surfaces(
        p: &AircraftParams,
        surfaces: &[Surface],
        wheels: [usize; WHEELS],
        v: f64,
        alpha: f64,
    ) -> [Self; WHEELS] {
        // the mean of the peaks, exact when they are all the same
        let first = surfaces[wheels[0]].peak_mu;
        let mean_peak = first + wheels.iter().map(|&w| surfaces[w].peak_mu - first).sum::<f64>() / WHEELS as f64;
        wheels.map(|w| Self::on(p, w, &surfaces[w], v, alpha, mean_peak))
    }
}

/// What the runway identifier concluded (identifier → controller).
///
/// `wheels` holds the verdict under each wheel (they differ on a split-μ runway, when the
/// identifier pools its evidence per gear or per wheel); the top-level `surface`, `theta`,
/// `optimal_slip`, `eta_opt` and `eps_ref` are those of the runway as a whole, the worst of the
/// wheels' verdicts (lowest peak friction), as the paper's identifier takes the worse result.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct RunwayEstimate {
    pub step: u64,
    pub t_s: f64,
    /// Index of the identified surface in the configured surface table.
    pub surface: usize,
    /// Whether this sample gave a verdict (false: the last one is held).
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
    /// The verdict under each wheel.
    pub wheels: [WheelRunway; WHEELS],
}

impl RunwayEstimate {
    /// The estimate of these wheel verdicts; the runway as a whole is wheel `worst`'s.
    pub fn of_wheels(
        step: u64,
        t_s: f64,
        fresh: bool,
        (by_slip_mu, by_mu_slope): (Option<usize>, Option<usize>),
        wheels: [WheelRunway; WHEELS],
        worst: usize,
    ) -> Self {
        let w = wheels[worst];
        Self {
            step,
            t_s,
            surface: w.surface,
            fresh,
            by_slip_mu,
            by_mu_slope,
            theta: w.theta,
            optimal_slip: w.optimal_slip,
            eta_opt: w.eta_opt,
            eps_ref: w.eps_ref,
            wheels,
        }
    }

    /// The verdict of the runway as a whole (the top-level fields) as a wheel's.
    pub fn verdict(&self) -> WheelRunway {
        WheelRunway {
            surface: self.surface,
            theta: self.theta,
            optimal_slip: self.optimal_slip,
            eta_opt: self.eta_opt,
            eps_ref: self.eps_ref,
        }
    }

    /// Whether the wheels' verdicts differ (a split runway identified).
    pub fn split(&self) -> bool {
        self.wheels.iter().any(|w| w.surface != self.wheels[0].surface)
    }
}

/// What the paper's noise model adds to one estimate (`antiskid_plant::sensors`, `model =
/// "estimate"`): the estimator adds it to its slip and deceleration signals.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct EstimateError {
    /// Added to each wheel's slip estimate.
    pub slip: [f64; WHEELS],
    /// Added to each wheel's normalised deceleration η (units of g).
    pub eta: [f64; WHEELS],
}
