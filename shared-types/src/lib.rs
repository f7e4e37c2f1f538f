//! Fixed-layout samples exchanged between the anti-skid stages.
//!
//! Every sample is a `#[repr(C)]`, `Copy` struct of numbers and fixed arrays, so it can be sent
//! over shared memory unchanged, and the single-process simulator passes exactly the same
//! values from stage to stage. Layout tests pin size, alignment and field offsets.
#![forbid(unsafe_code)]

/// Number of braked main wheels (lo, li, ri, ro).
pub const WHEELS: usize = 4;

/// What the brake control unit measures at the start of control step `step` (plant → estimator).
#[repr(C)]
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

/// A brake torque command for the step that starts at `step` (controller → plant).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct TorqueCommand {
    pub step: u64,
    pub torque_nm: [f64; WHEELS],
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
    fn torque_command_layout() {
        assert_eq!(size_of::<TorqueCommand>(), 40);
        assert_eq!(align_of::<TorqueCommand>(), 8);
        assert_eq!(offset_of!(TorqueCommand, step), 0);
        assert_eq!(offset_of!(TorqueCommand, torque_nm), 8);
    }
}
