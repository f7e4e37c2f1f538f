//! The simulated aircraft and its brake unit (pure: no IPC, no clock, no files).
//!
//! [`Plant`] owns the physical state ([`antiskid_model::PlantState`]) and the runway, limits the
//! brake command to `[0, T_max]` (a non-finite command is not applied: the last valid one is
//! kept), and advances the physics by one control period with
//! [`antiskid_model::advance_period`]. [`Plant::truth`] evaluates eq. (1) at the current state
//! for the trace (slip, friction, loads). [`sensors`] turns the state into what a brake control
//! unit measures.
#![forbid(unsafe_code)]

pub mod sensors;

use antiskid_model::dynamics::{self, Instant};
use antiskid_model::integrator::PeriodStats;
use antiskid_model::{AircraftParams, BrakeParams, IntegratorError, IntegratorSettings, PlantState, Runway, WHEELS};

/// Everything the plant needs besides its state.
#[derive(Clone, Debug, PartialEq)]
pub struct PlantSetup {
    pub aircraft: AircraftParams,
    pub brake: BrakeParams,
    pub integrator: IntegratorSettings,
    pub runway: Runway,
    /// Control period Δt (s).
    pub control_period_s: f64,
    /// Initial ground speed v0 (m/s).
    pub initial_speed_mps: f64,
}

impl PlantSetup {
    /// The paper's aircraft (Table 1), brake and 5 ms period on `runway`, braking from `v0`.
    pub fn paper(runway: Runway, initial_speed_mps: f64) -> Self {
        Self {
            aircraft: AircraftParams::default(),
            brake: BrakeParams::default(),
            integrator: IntegratorSettings::default(),
            runway,
            control_period_s: 0.005,
            initial_speed_mps,
        }
    }

    /// Advance a copy of `state` by one period with `cmd` (limited to `[0, T_max]`): what an
    /// oracle uses to look one step ahead.
    pub fn predict(&self, state: &PlantState, cmd: &[f64; WHEELS]) -> Result<PlantState, IntegratorError> {
        let mut next = *state;
        let limited = cmd.map(|t| t.clamp(0.0, self.brake.max_torque_nm));
        antiskid_model::advance_period(
            &self.aircraft,
            &self.brake,
            &self.runway,
            &self.integrator,
            self.control_period_s,
            &limited,
            &mut next,
        )?;
        Ok(next)
    }

    /// Indices (into the runway's surface list) of the surface under each wheel in `state`.
    pub fn wheel_surfaces(&self, state: &PlantState) -> [usize; WHEELS] {
        self.runway.segments[state.segment].surfaces
    }

    /// Index of the surface of least peak friction under the wheels in `state` (the surface
    /// under all of them, but on a split stretch).
    pub fn worst_surface(&self, state: &PlantState) -> usize {
        self.runway.worst_of(state.segment)
    }
}

/// The aircraft, its brakes and the runway under it.
#[derive(Clone, Debug)]
pub struct Plant {
    setup: PlantSetup,
    state: PlantState,
    last_cmd: [f64; WHEELS],
    last_stats: PeriodStats,
}

impl Plant {
    /// Start of braking: wheels free-rolling at `v0 / r`.
    pub fn new(setup: PlantSetup) -> Self {
        let state = PlantState::initial(&setup.aircraft, setup.initial_speed_mps);
        Self { setup, state, last_cmd: [0.0; WHEELS], last_stats: PeriodStats::default() }
    }

    /// Resume from a state snapshot (for example one published by a previous plant process).
    pub fn resume(setup: PlantSetup, state: PlantState, last_cmd: [f64; WHEELS]) -> Self {
        Self { setup, state, last_cmd, last_stats: PeriodStats::default() }
    }

    pub fn setup(&self) -> &PlantSetup {
        &self.setup
    }

    pub fn state(&self) -> &PlantState {
        &self.state
    }

    /// The limited command applied over the last step.
    pub fn last_command(&self) -> [f64; WHEELS] {
        self.last_cmd
    }

    pub fn last_stats(&self) -> PeriodStats {
        self.last_stats
    }

    /// Limit a command to `[0, T_max]`; a non-finite entry keeps that wheel's last valid command.
    pub fn limit(&self, cmd: &[f64; WHEELS]) -> [f64; WHEELS] {
        let mut out = [0.0; WHEELS];
        for i in 0..WHEELS {
            out[i] =
                if cmd[i].is_finite() { cmd[i].clamp(0.0, self.setup.brake.max_torque_nm) } else { self.last_cmd[i] };
        }
        out
    }

    /// Apply `cmd` (limited) over one control period and advance the physics. If the period
    /// cannot be integrated the plant stays as it was and says why.
    pub fn step(&mut self, cmd: &[f64; WHEELS]) -> Result<PeriodStats, IntegratorError> {
        let applied = self.limit(cmd);
        let s = &self.setup;
        let mut next = self.state;
        self.last_stats = antiskid_model::advance_period(
            &s.aircraft,
            &s.brake,
            &s.runway,
            &s.integrator,
            s.control_period_s,
            &applied,
            &mut next,
        )?;
        self.state = next;
        self.last_cmd = applied;
        Ok(self.last_stats)
    }

    /// Mean torque the actuator applies over the next period when driven to `cmd` (limited):
    /// `cmd` itself without valve lag; with lag `τ_a` the exact mean of
    /// `T(τ) = T_cmd + (T_0 − T_cmd) e^{−τ/τ_a}` over the period.
    pub fn mean_applied_torque(&self, cmd: &[f64; WHEELS]) -> [f64; WHEELS] {
        let limited = self.limit(cmd);
        let lag = self.setup.brake.actuator_time_constant_s;
        if lag <= 0.0 {
            return limited;
        }
        let dt = self.setup.control_period_s;
        let share = lag / dt * (1.0 - (-dt / lag).exp());
        let mut out = [0.0; WHEELS];
        for i in 0..WHEELS {
            out[i] = limited[i] + (self.state.torque[i] - limited[i]) * share;
        }
        out
    }

    /// Eq. (1) evaluated at the current state with the torque the actuator applies now.
    pub fn truth(&self) -> Instant {
        let s = &self.setup;
        let curves = s.runway.curves(self.state.segment);
        dynamics::evaluate(
            &s.aircraft,
            &curves,
            self.state.v,
            &self.state.omega,
            &self.state.torque,
            &self.state.locked,
        )
    }

    /// Optimal slip of the surface under each wheel now.
    pub fn true_optimal_slip(&self) -> [f64; WHEELS] {
        let seg = self.state.segment;
        std::array::from_fn(|i| self.setup.runway.surface_of(seg, i).optimal_slip)
    }

    /// Indices (into the runway's surface list) of the surface under each wheel now.
    pub fn true_surfaces(&self) -> [usize; WHEELS] {
        self.setup.wheel_surfaces(&self.state)
    }

    /// The surface of least peak friction under the wheels now.
    pub fn true_worst_surface(&self) -> usize {
        self.setup.worst_surface(&self.state)
    }
}

#[cfg(test)]
mod tests;
