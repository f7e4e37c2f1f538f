//! The trace row: one per control step, from the plant stage to `trace.csv`.

use crate::controller::Command;
use antiskid_model::WHEELS;
use antiskid_model::integrator::PeriodStats;
use antiskid_model::signals::{Estimate, RunwayEstimate, SensorSample};
use antiskid_plant::sensors::NoiseSample;

/// How the plant got the command of a step.
#[derive(Clone, Debug, PartialEq)]
#[allow(clippy::large_enum_variant)] // one per step, on the stack: boxing would allocate in the loop
pub enum Delivery {
    /// The controller's command, in time.
    Fresh(Command),
    /// Missing, after the deadline or not finite: not applied.
    Late,
    /// The plant woke more than a period late and skipped the period (realtime).
    Skipped,
    /// A stage of the chain was declared down; no command was waited for (lockstep).
    Down,
}

impl Delivery {
    pub fn kind(&self) -> CommandKind {
        match self {
            Self::Fresh(_) => CommandKind::Fresh,
            Self::Late => CommandKind::Late,
            Self::Skipped => CommandKind::Skipped,
            Self::Down => CommandKind::Down,
        }
    }
}

/// [`Delivery`] without its command, as the trace row records it.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum CommandKind {
    #[default]
    Fresh,
    Late,
    Skipped,
    Down,
}

/// The rule of the brake unit's monitor lane a controller command broke ([`Rejection`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum MonitorRule {
    /// Not finite, or outside the actuator's range `[0, T_max]`.
    Range,
    /// It would drive the wheel deep past the friction peak within the period (beyond twice the
    /// optimal slip of the surface the unit identifies under it), or, for a wheel already there,
    /// deeper still.
    Slip,
}

impl MonitorRule {
    pub const ALL: [Self; 2] = [Self::Range, Self::Slip];

    /// The name in the trace's `monitor` column and the summary.
    pub fn name(self) -> &'static str {
        match self {
            Self::Range => "range",
            Self::Slip => "slip",
        }
    }
}

/// A controller command the brake unit's monitor lane did not apply: the first wheel whose
/// torque broke a rule, the torque commanded and the largest command the rule allowed.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Rejection {
    pub rule: MonitorRule,
    pub wheel: usize,
    pub torque_nm: f64,
    pub bound_nm: f64,
}

/// Who set a step's torque.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum BrakeMode {
    /// The controller's command.
    #[default]
    Controller,
    /// The brake unit held the last command (a late or missing one).
    Held,
    /// The brake unit's own fallback law (`services.fallback_law`, on its local estimator and
    /// identifier).
    Fallback,
}

impl BrakeMode {
    /// The name in the trace's `mode` column.
    pub fn name(self) -> &'static str {
        match self {
            Self::Controller => "controller",
            Self::Held => "held",
            Self::Fallback => "fallback",
        }
    }
}

/// One control step as the trace records it. Physical values are at the instant `t`; the
/// torques are those of the step that starts at `t`.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Row {
    pub step: u64,
    pub t: f64,
    pub x: f64,
    pub v: f64,
    /// Index of the true surface (into the config's surface table): the one under every wheel,
    /// or on a split stretch the one of least peak friction.
    pub surface: usize,
    /// The true surface under each wheel.
    pub wheel_surface: [usize; WHEELS],
    /// The optimal slip of the surface under each wheel.
    pub optimal_slip: [f64; WHEELS],
    pub omega: [f64; WHEELS],
    pub slip: [f64; WHEELS],
    /// Mean torque applied over the step that starts here (N·m).
    pub torque: [f64; WHEELS],
    /// The command of this step (the controller's, or the brake unit's own), before the brake
    /// unit's limits.
    pub torque_cmd: [f64; WHEELS],
    pub mu: [f64; WHEELS],
    pub load_wheel: f64,
    pub load_front: f64,
    /// Aircraft deceleration `−v̇` at this instant (m/s²).
    pub decel: f64,
    pub measured: SensorSample,
    pub noise: NoiseSample,
    /// What the torque was computed from: the controller's inputs, or the brake unit's own.
    pub estimate: Estimate,
    /// What the controller was told about the runway (identified, or the truth when ideal).
    pub runway: RunwayEstimate,
    /// The identifier's own result (also when the controller is told the truth).
    pub identified: usize,
    /// The controller's reference for ε (NaN for controllers without one).
    pub eps_ref: f64,
    pub sqp_iterations: u32,
    pub qp_iterations: u32,
    /// The NMPC's QP failed this step and it used its shifted previous plan.
    pub solver_fallback: bool,
    pub command: CommandKind,
    pub brake_mode: BrakeMode,
    /// The controller's command of this step was fresh but outside the brake unit's monitor
    /// envelope, and not applied (the unit braked as without a command: `brake_mode`).
    pub rejected: Option<Rejection>,
    /// The plant integrator's work over the step (zero on the last row: it is not stepped).
    pub integrator: PeriodStats,
    /// The last row of the stop (stopped, `simulation.max_time_s` reached, or halted).
    pub last: bool,
    /// The plant could not integrate this step (its integrator failed: a state or parameters far
    /// outside the model's range); the stop ends on this row, not stopped.
    pub halted: bool,
}

impl Row {
    /// Whether the wheels stand on different surfaces (a split stretch).
    pub fn split(&self) -> bool {
        self.wheel_surface.iter().any(|&s| s != self.wheel_surface[0])
    }
}

/// Work done by the plant integrator over a run.
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize)]
pub struct IntegratorTotals {
    pub substeps: u64,
    pub max_substeps_per_period: u32,
    pub newton_iterations: u64,
    pub lock_redos: u64,
    pub newton_failures: u64,
}

impl IntegratorTotals {
    /// Add one period's counts.
    pub fn add(&mut self, s: &PeriodStats) {
        self.substeps += u64::from(s.substeps);
        self.max_substeps_per_period = self.max_substeps_per_period.max(s.substeps);
        self.newton_iterations += u64::from(s.newton_iterations);
        self.lock_redos += u64::from(s.lock_redos);
        self.newton_failures += u64::from(s.newton_failures);
    }

    /// The totals of a trace.
    pub fn of(rows: &[Row]) -> Self {
        let mut t = Self::default();
        for r in rows {
            t.add(&r.integrator);
        }
        t
    }
}
