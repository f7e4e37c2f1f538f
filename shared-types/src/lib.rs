//! The fixed-layout samples the antiskid processes exchange over iceoryx2 shared memory.
//!
//! Every sample is a `#[repr(C)]`, `Copy` struct of numbers and fixed arrays with iceoryx2's
//! `ZeroCopySend` derive and a versioned type name: iceoryx2 checks only the name, size and
//! alignment when a service is opened, so a version in the name plus the layout tests stop silent
//! mismatches. Flags are `u8`/`u32`, indices `u32`, "none" is `u8::MAX`.
//!
//! These are *wire* types. The pure libraries use domain types (`antiskid_model::signals`, the
//! pipeline's `Command` and `Row`); the two are converted once, at the IPC edge, in
//! `services/lib/runtime/src/wire.rs`, where a round-trip test pins every field.
//!
//! - this module: the bodies (sensor sample, estimate, runway result, plant state, command, trace
//!   row);
//! - [`ipc`]: the messages (a [`ipc::Header`] and a body), the acknowledgements and heartbeats,
//!   the service names of a run and the limits the services are created with.
#![forbid(unsafe_code)]

use iceoryx2::prelude::ZeroCopySend;

pub mod ipc;

/// Number of braked main wheels (lo, li, ri, ro).
pub const WHEELS: usize = 4;

/// "No verdict" in a `u8` surface field.
pub const NONE_U8: u8 = u8::MAX;

/// A sensor sample (`antiskid_model::signals::SensorSample`).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, ZeroCopySend)]
#[type_name("antiskid.SensorBody.v1")]
pub struct SensorBody {
    pub step: u64,
    pub t_s: f64,
    pub wheel_speed_radps: [f64; WHEELS],
    pub ground_speed_mps: f64,
    pub torque_applied_nm: [f64; WHEELS],
}

/// An estimate (`antiskid_model::signals::Estimate`).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, ZeroCopySend)]
#[type_name("antiskid.EstimateBody.v2")]
pub struct EstimateBody {
    pub step: u64,
    pub t_s: f64,
    pub v_mps: f64,
    pub slip: [f64; WHEELS],
    pub eta: [f64; WHEELS],
    pub omega_dot: [f64; WHEELS],
    pub mu: [f64; WHEELS],
    pub slope: [f64; WHEELS],
    /// 1 where the slope was updated this step.
    pub slope_fresh: [u8; WHEELS],
    pub _pad: [u8; 4],
    pub load_wheel_n: f64,
    pub eps: [f64; WHEELS],
    pub torque_nm: [f64; WHEELS],
    pub actuator_nm: [f64; WHEELS],
}

/// One wheel's runway verdict (`antiskid_model::signals::WheelRunway`).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, ZeroCopySend)]
#[type_name("antiskid.WheelRunwayBody.v1")]
pub struct WheelRunwayBody {
    pub surface: u32,
    pub _pad: u32,
    pub theta: [f64; 3],
    pub optimal_slip: f64,
    pub eta_opt: f64,
    pub eps_ref: f64,
}

/// A runway result (`antiskid_model::signals::RunwayEstimate`).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, ZeroCopySend)]
#[type_name("antiskid.RunwayBody.v2")]
pub struct RunwayBody {
    pub step: u64,
    pub t_s: f64,
    pub surface: u32,
    /// 1 if this window gave a verdict.
    pub fresh: u8,
    /// Verdicts of the two planes ([`NONE_U8`]: no evidence).
    pub by_slip_mu: u8,
    pub by_mu_slope: u8,
    pub _pad: u8,
    pub theta: [f64; 3],
    pub optimal_slip: f64,
    pub eta_opt: f64,
    pub eps_ref: f64,
    /// The verdict under each wheel.
    pub wheels: [WheelRunwayBody; WHEELS],
}

/// The plant's complete physical state at a step boundary (`antiskid_model::PlantState`).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, ZeroCopySend)]
#[type_name("antiskid.StateBody.v1")]
pub struct StateBody {
    pub step: u64,
    pub t_s: f64,
    pub x_m: f64,
    pub v_mps: f64,
    pub omega_radps: [f64; WHEELS],
    pub torque_nm: [f64; WHEELS],
    /// Energy ledger: tyre slip, brake, nose rolling, drag, thrust (J).
    pub energy_j: [f64; 5],
    pub segment: u32,
    /// Bit `i` set when wheel `i` is locked.
    pub locked: u32,
}

/// A controller's command and what it was computed from (`antiskid_pipeline::Command`).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, ZeroCopySend)]
#[type_name("antiskid.CommandBody.v3")]
pub struct CommandBody {
    pub step: u64,
    pub torque_nm: [f64; WHEELS],
    pub eps_ref: f64,
    pub sqp_iterations: u32,
    pub qp_iterations: u32,
    pub solver_fallback: u32,
    /// The identifier's own verdict.
    pub identified: u32,
    pub estimate: EstimateBody,
    /// The runway result the controller used.
    pub runway: RunwayBody,
}

/// One trace row (`antiskid_pipeline::Row`).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, ZeroCopySend)]
#[type_name("antiskid.RowBody.v6")]
pub struct RowBody {
    pub step: u64,
    pub t_s: f64,
    pub x_m: f64,
    pub v_mps: f64,
    /// The optimal slip of the surface under each wheel.
    pub optimal_slip: [f64; WHEELS],
    pub omega_radps: [f64; WHEELS],
    pub slip: [f64; WHEELS],
    pub torque_nm: [f64; WHEELS],
    pub torque_cmd_nm: [f64; WHEELS],
    pub mu: [f64; WHEELS],
    pub load_wheel_n: f64,
    pub load_front_n: f64,
    pub decel_mps2: f64,
    pub noise_ground_speed_rel: f64,
    pub noise_wheel_speed_radps: [f64; WHEELS],
    /// The paper's noise model: what the estimator added to each wheel's slip and η.
    pub noise_slip: [f64; WHEELS],
    pub noise_eta: [f64; WHEELS],
    pub measured: SensorBody,
    pub estimate: EstimateBody,
    pub runway: RunwayBody,
    pub eps_ref: f64,
    /// The torque of the controller's command the monitor lane refused, and the largest it
    /// allowed (N·m; 0 when it refused none).
    pub rejected_torque_nm: f64,
    pub rejected_bound_nm: f64,
    /// The true surface under each wheel.
    pub wheel_surface: [u32; WHEELS],
    /// The true surface of least peak friction under the wheels.
    pub surface: u32,
    pub identified: u32,
    pub sqp_iterations: u32,
    pub qp_iterations: u32,
    pub solver_fallback: u32,
    /// `ipc::COMMAND_*`.
    pub command: u32,
    /// `ipc::MODE_*`.
    pub brake_mode: u32,
    /// 1 on the last row of the stop.
    pub last: u32,
    /// Integrator work of the step: sub-steps, Newton iterations, lock redos, Newton failures.
    pub integrator: [u32; 4],
    /// 1 when the plant could not integrate the step (the stop ends on this row).
    pub halted: u32,
    /// `ipc::MONITOR_*`: whether the brake unit's monitor lane refused the controller's command,
    /// by which rule, and the wheel that broke it.
    pub rejected_rule: u32,
    pub rejected_wheel: u32,
}

#[cfg(test)]
mod tests {
    use super::*;
    use core::mem::{align_of, offset_of, size_of};

    #[test]
    fn body_layouts() {
        assert_eq!(size_of::<SensorBody>(), 88);
        assert_eq!(offset_of!(SensorBody, wheel_speed_radps), 16);
        assert_eq!(offset_of!(SensorBody, ground_speed_mps), 48);
        assert_eq!(offset_of!(SensorBody, torque_applied_nm), 56);
        assert_eq!(size_of::<EstimateBody>(), 296);
        assert_eq!(offset_of!(EstimateBody, actuator_nm), 264);
        assert_eq!(offset_of!(EstimateBody, slip), 24);
        assert_eq!(offset_of!(EstimateBody, slope_fresh), 184);
        assert_eq!(offset_of!(EstimateBody, load_wheel_n), 192);
        assert_eq!(offset_of!(EstimateBody, eps), 200);
        assert_eq!(offset_of!(EstimateBody, torque_nm), 232);
        assert_eq!(size_of::<WheelRunwayBody>(), 56);
        assert_eq!(offset_of!(WheelRunwayBody, theta), 8);
        assert_eq!(size_of::<RunwayBody>(), 72 + 4 * 56);
        assert_eq!(offset_of!(RunwayBody, wheels), 72);
        assert_eq!(offset_of!(RunwayBody, surface), 16);
        assert_eq!(offset_of!(RunwayBody, fresh), 20);
        assert_eq!(offset_of!(RunwayBody, theta), 24);
        assert_eq!(offset_of!(RunwayBody, eps_ref), 64);
        assert_eq!(size_of::<StateBody>(), 32 + 64 + 40 + 8);
        assert_eq!(offset_of!(StateBody, energy_j), 96);
        assert_eq!(offset_of!(StateBody, segment), 136);
        assert_eq!(size_of::<CommandBody>(), 40 + 8 + 16 + 296 + 296);
        assert_eq!(offset_of!(CommandBody, estimate), 64);
        assert_eq!(offset_of!(CommandBody, runway), 360);
        assert_eq!(offset_of!(RowBody, noise_slip), 288);
        assert_eq!(offset_of!(RowBody, measured), 352);
        assert_eq!(offset_of!(RowBody, estimate), 440);
        assert_eq!(offset_of!(RowBody, runway), 736);
        assert_eq!(offset_of!(RowBody, eps_ref), 1032);
        assert_eq!(offset_of!(RowBody, rejected_bound_nm), 1048);
        // 19 u32 after the rejected torques, padded to 8
        assert_eq!(size_of::<RowBody>(), 1056 + 19 * 4 + 4);
        for a in [
            align_of::<SensorBody>(),
            align_of::<EstimateBody>(),
            align_of::<WheelRunwayBody>(),
            align_of::<RunwayBody>(),
            align_of::<StateBody>(),
            align_of::<CommandBody>(),
            align_of::<RowBody>(),
        ] {
            assert_eq!(a, 8);
        }
    }
}
