//! The IPC edge: each domain type of the pure crates and its fixed-layout wire form, converted in
//! one place. Floating-point values pass unchanged (which is what makes a lockstep run
//! bit-identical to `simulate`); booleans become `u8`/`u32` flags, indices `u32`, `None` the
//! `NONE_U8` code. A round-trip test below pins every field.

use antiskid_model::PlantState;
use antiskid_model::integrator::{EnergyLedger, PeriodStats};
use antiskid_model::signals::{Estimate, RunwayEstimate, SensorSample, WheelRunway};
use antiskid_pipeline::{BrakeMode, Command, CommandKind, MonitorRule, Rejection, Row, Snapshot};
use antiskid_plant::sensors::{EstimateError, NoiseSample, NoiseState};
use antiskid_shared_types::ipc::{
    COMMAND_DOWN, COMMAND_FRESH, COMMAND_LATE, COMMAND_SKIPPED, Header, MODE_CONTROLLER, MODE_FALLBACK, MODE_HELD,
    MONITOR_PASSED, MONITOR_RANGE, MONITOR_SLIP, PlantSnapshot,
};
use antiskid_shared_types::{
    CommandBody, EstimateBody, NONE_U8, RowBody, RunwayBody, SensorBody, StateBody, WheelRunwayBody,
};

/// A wire body and the domain value it carries.
pub trait Wire {
    type Domain;
    fn from_domain(d: &Self::Domain) -> Self;
    fn to_domain(&self) -> Self::Domain;
}

impl Wire for SensorBody {
    type Domain = SensorSample;
    fn from_domain(d: &SensorSample) -> Self {
        Self {
            step: d.step,
            t_s: d.t_s,
            wheel_speed_radps: d.wheel_speed_radps,
            ground_speed_mps: d.ground_speed_mps,
            torque_applied_nm: d.torque_applied_nm,
        }
    }
    fn to_domain(&self) -> SensorSample {
        SensorSample {
            step: self.step,
            t_s: self.t_s,
            wheel_speed_radps: self.wheel_speed_radps,
            ground_speed_mps: self.ground_speed_mps,
            torque_applied_nm: self.torque_applied_nm,
        }
    }
}

impl Wire for EstimateBody {
    type Domain = Estimate;
    fn from_domain(d: &Estimate) -> Self {
        Self {
            step: d.step,
            t_s: d.t_s,
            v_mps: d.v_mps,
            slip: d.slip,
            eta: d.eta,
            omega_dot: d.omega_dot,
            mu: d.mu,
            slope: d.slope,
            slope_fresh: d.slope_fresh.map(u8::from),
            _pad: [0; 4],
            load_wheel_n: d.load_wheel_n,
            eps: d.eps,
            torque_nm: d.torque_nm,
            actuator_nm: d.actuator_nm,
        }
    }
    fn to_domain(&self) -> Estimate {
        Estimate {
            step: self.step,
            t_s: self.t_s,
            v_mps: self.v_mps,
            slip: self.slip,
            eta: self.eta,
            omega_dot: self.omega_dot,
            mu: self.mu,
            slope: self.slope,
            slope_fresh: self.slope_fresh.map(|f| f != 0),
            load_wheel_n: self.load_wheel_n,
            eps: self.eps,
            torque_nm: self.torque_nm,
            actuator_nm: self.actuator_nm,
        }
    }
}

fn verdict_code(v: Option<usize>) -> u8 {
    v.map_or(NONE_U8, |x| u8::try_from(x).unwrap_or(NONE_U8))
}

fn verdict(code: u8) -> Option<usize> {
    (code != NONE_U8).then_some(usize::from(code))
}

impl Wire for RunwayBody {
    type Domain = RunwayEstimate;
    fn from_domain(d: &RunwayEstimate) -> Self {
        Self {
            step: d.step,
            t_s: d.t_s,
            surface: d.surface as u32,
            fresh: u8::from(d.fresh),
            by_slip_mu: verdict_code(d.by_slip_mu),
            by_mu_slope: verdict_code(d.by_mu_slope),
            _pad: 0,
            theta: d.theta,
            optimal_slip: d.optimal_slip,
            eta_opt: d.eta_opt,
            eps_ref: d.eps_ref,
            wheels: d.wheels.map(|w| WheelRunwayBody {
                surface: w.surface as u32,
                _pad: 0,
                theta: w.theta,
                optimal_slip: w.optimal_slip,
                eta_opt: w.eta_opt,
                eps_ref: w.eps_ref,
            }),
        }
    }
    fn to_domain(&self) -> RunwayEstimate {
        RunwayEstimate {
            step: self.step,
            t_s: self.t_s,
            surface: self.surface as usize,
            fresh: self.fresh != 0,
            by_slip_mu: verdict(self.by_slip_mu),
            by_mu_slope: verdict(self.by_mu_slope),
            theta: self.theta,
            optimal_slip: self.optimal_slip,
            eta_opt: self.eta_opt,
            eps_ref: self.eps_ref,
            wheels: self.wheels.map(|w| WheelRunway {
                surface: w.surface as usize,
                theta: w.theta,
                optimal_slip: w.optimal_slip,
                eta_opt: w.eta_opt,
                eps_ref: w.eps_ref,
            }),
        }
    }
}

impl Wire for StateBody {
    type Domain = PlantState;
    fn from_domain(s: &PlantState) -> Self {
        let e = &s.energy;
        Self {
            step: s.step,
            t_s: s.t,
            x_m: s.x,
            v_mps: s.v,
            omega_radps: s.omega,
            torque_nm: s.torque,
            energy_j: [e.tyre_slip_j, e.brake_j, e.nose_rolling_j, e.drag_j, e.thrust_j],
            segment: s.segment as u32,
            locked: s.locked.iter().enumerate().map(|(i, &l)| u32::from(l) << i).sum(),
        }
    }
    fn to_domain(&self) -> PlantState {
        let [tyre_slip_j, brake_j, nose_rolling_j, drag_j, thrust_j] = self.energy_j;
        PlantState {
            step: self.step,
            t: self.t_s,
            x: self.x_m,
            v: self.v_mps,
            omega: self.omega_radps,
            torque: self.torque_nm,
            locked: std::array::from_fn(|i| self.locked & (1 << i) != 0),
            segment: self.segment as usize,
            energy: EnergyLedger { tyre_slip_j, brake_j, nose_rolling_j, drag_j, thrust_j },
        }
    }
}

impl Wire for CommandBody {
    type Domain = Command;
    fn from_domain(c: &Command) -> Self {
        Self {
            step: c.step,
            torque_nm: c.torque_nm,
            eps_ref: c.eps_ref,
            sqp_iterations: c.sqp_iterations,
            qp_iterations: c.qp_iterations,
            solver_fallback: u32::from(c.solver_fallback),
            identified: c.identified as u32,
            estimate: EstimateBody::from_domain(&c.estimate),
            runway: RunwayBody::from_domain(&c.runway),
        }
    }
    fn to_domain(&self) -> Command {
        Command {
            step: self.step,
            torque_nm: self.torque_nm,
            estimate: self.estimate.to_domain(),
            runway: self.runway.to_domain(),
            identified: self.identified as usize,
            eps_ref: self.eps_ref,
            sqp_iterations: self.sqp_iterations,
            qp_iterations: self.qp_iterations,
            solver_fallback: self.solver_fallback != 0,
        }
    }
}

/// `COMMAND_*` of a [`CommandKind`].
pub fn command_code(k: CommandKind) -> u32 {
    match k {
        CommandKind::Fresh => COMMAND_FRESH,
        CommandKind::Late => COMMAND_LATE,
        CommandKind::Skipped => COMMAND_SKIPPED,
        CommandKind::Down => COMMAND_DOWN,
    }
}

fn command_kind(code: u32) -> CommandKind {
    match code {
        COMMAND_FRESH => CommandKind::Fresh,
        COMMAND_LATE => CommandKind::Late,
        COMMAND_SKIPPED => CommandKind::Skipped,
        _ => CommandKind::Down,
    }
}

fn mode_code(m: BrakeMode) -> u32 {
    match m {
        BrakeMode::Controller => MODE_CONTROLLER,
        BrakeMode::Held => MODE_HELD,
        BrakeMode::Fallback => MODE_FALLBACK,
    }
}

fn brake_mode(code: u32) -> BrakeMode {
    match code {
        MODE_CONTROLLER => BrakeMode::Controller,
        MODE_HELD => BrakeMode::Held,
        _ => BrakeMode::Fallback,
    }
}

impl Wire for RowBody {
    type Domain = Row;
    fn from_domain(r: &Row) -> Self {
        let s = &r.integrator;
        Self {
            step: r.step,
            t_s: r.t,
            x_m: r.x,
            v_mps: r.v,
            optimal_slip: r.optimal_slip,
            omega_radps: r.omega,
            slip: r.slip,
            torque_nm: r.torque,
            torque_cmd_nm: r.torque_cmd,
            mu: r.mu,
            load_wheel_n: r.load_wheel,
            load_front_n: r.load_front,
            decel_mps2: r.decel,
            noise_ground_speed_rel: r.noise.ground_speed_rel,
            noise_wheel_speed_radps: r.noise.wheel_speed_radps,
            noise_slip: r.noise.estimate.slip,
            noise_eta: r.noise.estimate.eta,
            measured: SensorBody::from_domain(&r.measured),
            estimate: EstimateBody::from_domain(&r.estimate),
            runway: RunwayBody::from_domain(&r.runway),
            eps_ref: r.eps_ref,
            rejected_torque_nm: r.rejected.map_or(0.0, |j| j.torque_nm),
            rejected_bound_nm: r.rejected.map_or(0.0, |j| j.bound_nm),
            wheel_surface: r.wheel_surface.map(|s| s as u32),
            surface: r.surface as u32,
            identified: r.identified as u32,
            sqp_iterations: r.sqp_iterations,
            qp_iterations: r.qp_iterations,
            solver_fallback: u32::from(r.solver_fallback),
            command: command_code(r.command),
            brake_mode: mode_code(r.brake_mode),
            last: u32::from(r.last),
            integrator: [s.substeps, s.newton_iterations, s.lock_redos, s.newton_failures],
            halted: u32::from(r.halted),
            rejected_rule: r.rejected.map_or(MONITOR_PASSED, |j| match j.rule {
                MonitorRule::Range => MONITOR_RANGE,
                MonitorRule::Slip => MONITOR_SLIP,
            }),
            rejected_wheel: r.rejected.map_or(0, |j| j.wheel as u32),
        }
    }
    fn to_domain(&self) -> Row {
        let [substeps, newton_iterations, lock_redos, newton_failures] = self.integrator;
        Row {
            step: self.step,
            t: self.t_s,
            x: self.x_m,
            v: self.v_mps,
            surface: self.surface as usize,
            wheel_surface: self.wheel_surface.map(|s| s as usize),
            optimal_slip: self.optimal_slip,
            omega: self.omega_radps,
            slip: self.slip,
            torque: self.torque_nm,
            torque_cmd: self.torque_cmd_nm,
            mu: self.mu,
            load_wheel: self.load_wheel_n,
            load_front: self.load_front_n,
            decel: self.decel_mps2,
            measured: self.measured.to_domain(),
            noise: NoiseSample {
                wheel_speed_radps: self.noise_wheel_speed_radps,
                ground_speed_rel: self.noise_ground_speed_rel,
                estimate: EstimateError { slip: self.noise_slip, eta: self.noise_eta },
            },
            estimate: self.estimate.to_domain(),
            runway: self.runway.to_domain(),
            identified: self.identified as usize,
            eps_ref: self.eps_ref,
            sqp_iterations: self.sqp_iterations,
            qp_iterations: self.qp_iterations,
            solver_fallback: self.solver_fallback != 0,
            command: command_kind(self.command),
            brake_mode: brake_mode(self.brake_mode),
            integrator: PeriodStats { substeps, newton_iterations, lock_redos, newton_failures },
            last: self.last != 0,
            halted: self.halted != 0,
            rejected: match self.rejected_rule {
                MONITOR_PASSED => None,
                code => Some(Rejection {
                    rule: if code == MONITOR_RANGE { MonitorRule::Range } else { MonitorRule::Slip },
                    wheel: self.rejected_wheel as usize,
                    torque_nm: self.rejected_torque_nm,
                    bound_nm: self.rejected_bound_nm,
                }),
            },
        }
    }
}

/// The wire form of a plant [`Snapshot`], with `header`.
pub fn snapshot_msg(header: Header, s: &Snapshot) -> PlantSnapshot {
    let n = &s.noise;
    PlantSnapshot {
        header,
        state: StateBody::from_domain(&s.state),
        last_cmd_nm: s.last_cmd,
        noise_word_pos: [n.word_pos as u64, (n.word_pos >> 64) as u64],
        noise_wheel: n.wheel_noise,
        noise_ground: n.ground_noise,
        noise_spike_value: n.spike_value,
        noise_spike_left: n.spike_left,
        _pad: 0,
    }
}

/// The [`Snapshot`] a wire snapshot carries.
pub fn snapshot_of(m: &PlantSnapshot) -> Snapshot {
    let [lo, hi] = m.noise_word_pos;
    Snapshot {
        state: m.state.to_domain(),
        last_cmd: m.last_cmd_nm,
        noise: NoiseState {
            word_pos: u128::from(lo) | u128::from(hi) << 64,
            wheel_noise: m.noise_wheel,
            ground_noise: m.noise_ground,
            spike_left: m.noise_spike_left,
            spike_value: m.noise_spike_value,
        },
    }
}
