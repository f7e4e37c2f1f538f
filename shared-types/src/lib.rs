//! Fixed-layout samples exchanged between the anti-skid stages.
//!
//! Every sample is a `#[repr(C)]`, `Copy` struct of numbers and fixed arrays, so it can be sent
//! over shared memory unchanged, and the single-process simulator passes exactly the same
//! values from stage to stage. Layout tests pin size, alignment and field offsets.
//!
//! With the `ipc` feature every sample also derives iceoryx2's `ZeroCopySend` with a versioned
//! type name (iceoryx2 checks only the name, size and alignment when a service is opened, so a
//! version in the name plus the layout tests stop silent mismatches). The pure libraries use the
//! samples without the feature and stay free of iceoryx2.
#![forbid(unsafe_code)]

#[cfg(feature = "ipc")]
use iceoryx2::prelude::ZeroCopySend;

pub mod ipc;

/// Number of braked main wheels (lo, li, ri, ro).
pub const WHEELS: usize = 4;

/// What the brake control unit measures at the start of control step `step` (plant → estimator).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq)]
#[cfg_attr(feature = "ipc", derive(ZeroCopySend), type_name("antiskid.SensorSample.v1"))]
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

/// A brake torque command for the step that starts at `step` (controller → plant).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq)]
#[cfg_attr(feature = "ipc", derive(ZeroCopySend), type_name("antiskid.TorqueCommand.v1"))]
pub struct TorqueCommand {
    pub step: u64,
    pub torque_nm: [f64; WHEELS],
}

/// What the estimator derives from the sensor samples (estimator → identifier and NMPC).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq)]
#[cfg_attr(feature = "ipc", derive(ZeroCopySend), type_name("antiskid.Estimate.v1"))]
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
    /// 1 where `slope` was updated this step, 0 where it is held.
    pub slope_fresh: [u8; WHEELS],
    pub _pad: [u8; 4],
    /// Load on each main wheel from the model with the estimated frictions (N).
    pub load_wheel_n: f64,
    /// MSD variable ε_i = α λ_i + (1 − α) η_i.
    pub eps: [f64; WHEELS],
    /// Brake torque used in eq. (12) (N·m).
    pub torque_nm: [f64; WHEELS],
}

/// What the runway identifier concluded (identifier → NMPC).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq)]
#[cfg_attr(feature = "ipc", derive(ZeroCopySend), type_name("antiskid.RunwayEstimate.v1"))]
pub struct RunwayEstimate {
    pub step: u64,
    pub t_s: f64,
    /// Index of the identified surface in the configured surface table.
    pub surface: u32,
    /// 1 if this window gave a verdict, 0 if the last one is held.
    pub fresh: u8,
    /// Verdict of the slip–friction plane (`u8::MAX` = no evidence).
    pub by_slip_mu: u8,
    /// Verdict of the friction–slope plane (`u8::MAX` = no evidence).
    pub by_mu_slope: u8,
    pub _pad: u8,
    /// Pacejka coefficients θ1, θ2, θ3 of the identified surface.
    pub theta: [f64; 3],
    /// Its optimal slip λ_opt.
    pub optimal_slip: f64,
    /// Normalised wheel deceleration η_opt when holding λ_opt at the current speed.
    pub eta_opt: f64,
    /// MSD reference `α λ_opt + (1 − α) η_opt`.
    pub eps_ref: f64,
}

#[cfg(test)]
mod tests {
    use super::*;
    use core::mem::{align_of, offset_of, size_of};

    #[test]
    fn sensor_sample_layout() {
        assert_eq!(size_of::<SensorSample>(), 88);
        assert_eq!(align_of::<SensorSample>(), 8);
        assert_eq!(offset_of!(SensorSample, step), 0);
        assert_eq!(offset_of!(SensorSample, t_s), 8);
        assert_eq!(offset_of!(SensorSample, wheel_speed_radps), 16);
        assert_eq!(offset_of!(SensorSample, ground_speed_mps), 48);
        assert_eq!(offset_of!(SensorSample, torque_applied_nm), 56);
    }

    #[test]
    fn estimate_layout() {
        assert_eq!(size_of::<Estimate>(), 264);
        assert_eq!(align_of::<Estimate>(), 8);
        assert_eq!(offset_of!(Estimate, slip), 24);
        assert_eq!(offset_of!(Estimate, slope_fresh), 184);
        assert_eq!(offset_of!(Estimate, load_wheel_n), 192);
        assert_eq!(offset_of!(Estimate, eps), 200);
        assert_eq!(offset_of!(Estimate, torque_nm), 232);
    }

    #[test]
    fn runway_estimate_layout() {
        assert_eq!(size_of::<RunwayEstimate>(), 72);
        assert_eq!(offset_of!(RunwayEstimate, eps_ref), 64);
        assert_eq!(offset_of!(RunwayEstimate, surface), 16);
        assert_eq!(offset_of!(RunwayEstimate, fresh), 20);
        assert_eq!(offset_of!(RunwayEstimate, theta), 24);
        assert_eq!(offset_of!(RunwayEstimate, optimal_slip), 48);
    }

    #[test]
    fn torque_command_layout() {
        assert_eq!(size_of::<TorqueCommand>(), 40);
        assert_eq!(align_of::<TorqueCommand>(), 8);
        assert_eq!(offset_of!(TorqueCommand, step), 0);
        assert_eq!(offset_of!(TorqueCommand, torque_nm), 8);
    }
}
