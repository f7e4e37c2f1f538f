//! The plant stage: the simulated aircraft and its brake unit.

use crate::row::{BrakeMode, Delivery, Row};
use antiskid_config::{Config, ControllerName, FallbackLaw};
use antiskid_estimator::Estimator;
use antiskid_identifier::Identifier;
use antiskid_model::signals::{Estimate, RunwayEstimate, SensorSample};
use antiskid_model::{IntegratorError, PlantState, WHEELS};
use antiskid_nmpc::nmpc::Nmpc;
use antiskid_nmpc::pbm::Pbm;
use antiskid_plant::Plant;
use antiskid_plant::sensors::{NoiseSample, NoiseState, Sensors};

/// What the plant stage measured at the start of a step.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Sensed {
    /// What the brake control unit measures (to the estimator).
    pub sample: SensorSample,
    /// The noise the sensors added.
    pub noise: NoiseSample,
    /// The simulated plant's true state: what the reference controllers (the oracles) and ideal
    /// identification are given, and no real controller could have.
    pub truth: PlantState,
    /// This is the last step of the stop (stopped, or `simulation.max_time_s` reached): its row
    /// is recorded, the physics is not advanced.
    pub last: bool,
}

/// What a restarted plant resumes from: the complete physical state after a step, and the
/// sensor-noise generator's state (so the resumed plant measures what the dead one would have).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Snapshot {
    pub state: PlantState,
    /// The limited command applied over the last step.
    pub last_cmd: [f64; WHEELS],
    pub noise: NoiseState,
}

/// A wheel whose estimated slip exceeds this multiple of the identified optimal slip is deep past
/// the friction peak (twice the optimum: 0.23–0.26 on the built-in surfaces, where μ has fallen
/// well below its peak and the wheel decelerates by itself).
const DEEP_SLIP_FACTOR: f64 = 2.0;

/// The brake unit never holds, nor takes over from, more than this multiple of the torque the
/// identified surface's peak friction balances, `r μ_max N̂` (`μ_max` = θ1 of the wheel's
/// identified surface, `N̂` the estimated wheel load): a larger torque drives the wheel past the
/// peak within periods whatever comes next (measured: a realtime 1 ms stop on ice at 27 m/s held
/// the controller's one-period 9.3 kN·m, 3.4 times that torque, and the fallback law, starting
/// from it, let four wheels reach slip 0.69).
const HOLD_MARGIN: f64 = 1.25;

/// The brake unit's own law (`services.fallback_law`).
#[derive(Debug)]
enum Law {
    Nmpc(Box<Nmpc>),
    Pbm(Box<Pbm>),
}

impl Law {
    fn new(cfg: &Config) -> Self {
        match cfg.services.fallback_law {
            FallbackLaw::MsdNmpc => {
                let mut c = cfg.clone();
                c.controller.name = ControllerName::MsdNmpc;
                Self::Nmpc(Box::new(crate::nmpc_of(&c)))
            }
            FallbackLaw::MsdPbm => Self::Pbm(Box::new(Pbm::new(
                cfg.controller.pbm,
                cfg.brake.max_torque_nm,
                cfg.aircraft.wheel_radius_m,
                cfg.simulation.control_period_s,
            ))),
        }
    }

    fn take_over_from(&mut self, torque: &[f64; WHEELS]) {
        match self {
            Self::Nmpc(n) => n.take_over_from(torque),
            Self::Pbm(p) => p.take_over_from(torque),
        }
    }

    fn command(&mut self, est: &Estimate, rw: &RunwayEstimate) -> [f64; WHEELS] {
        match self {
            Self::Nmpc(n) => n.command(est, rw).torque,
            Self::Pbm(p) => p.command(est, rw),
        }
    }
}

/// The brake unit's own anti-skid: an estimator, an identifier and a law
/// (`services.fallback_law`: the MSD-NMPC by default, or the tuned MSD-PBM) on its own sensors;
/// the estimator and identifier are kept warm on every sample, the law runs when fresh commands
/// stop coming.
#[derive(Debug)]
struct BrakeUnit {
    /// The estimator and identifier take every sample (off only where every command is
    /// delivered fresh: [`PlantStage::fresh_commands_only`]).
    warm: bool,
    estimator: Estimator,
    identifier: Identifier,
    law: Law,
    wheel_radius_m: f64,
    /// Periods without a fresh command after which the fallback law takes over.
    after: u32,
    without_fresh: u32,
    in_fallback: bool,
    estimate: Estimate,
    runway: RunwayEstimate,
}

impl BrakeUnit {
    fn new(cfg: &Config) -> Self {
        let dt = cfg.simulation.control_period_s;
        let alpha = cfg.controller.pbm.alpha;
        let identifier = Identifier::new(
            cfg.aircraft,
            cfg.identifier.clone(),
            cfg.surfaces(),
            [cfg.initial_surface_index(); antiskid_model::WHEELS],
            alpha,
            dt,
        )
        .with_actuator_lag(cfg.brake.actuator_time_constant_s);
        Self {
            warm: true,
            estimator: Estimator::new(cfg.aircraft, cfg.estimator, alpha, dt),
            runway: *identifier.last(),
            identifier,
            law: Law::new(cfg),
            wheel_radius_m: cfg.aircraft.wheel_radius_m,
            after: cfg.services.fallback_after_periods,
            without_fresh: 0,
            in_fallback: false,
            estimate: Estimate::default(),
        }
    }

    fn observe(&mut self, sample: &SensorSample) {
        self.estimate = self.estimator.update(sample);
        self.identifier.update(&self.estimate);
        self.runway = self.identifier.reference_at(self.estimate.v_mps);
    }

    /// Who brakes this step, with what, when no fresh command came; `held` is the last command
    /// (capped at [`HOLD_MARGIN`] times the torque the identified surface can take).
    /// The last command is held for `after - 1` periods, unless a wheel is already deep past the
    /// friction peak: holding its torque would lock it within a period or two (measured: a dry →
    /// wet change at 20 m/s with the controller killed at the change locked all four wheels), so
    /// the fallback law takes over at once and starts from a released brake.
    fn without_command(&mut self, held: [f64; WHEELS]) -> ([f64; WHEELS], BrakeMode) {
        self.without_fresh += 1;
        let load = self.estimate.load_wheel_n;
        let held: [f64; WHEELS] = core::array::from_fn(|i| {
            held[i].min(HOLD_MARGIN * self.wheel_radius_m * self.runway.wheels[i].theta[0] * load)
        });
        let deep = self.estimate.slip.iter().any(|&l| l > DEEP_SLIP_FACTOR * self.runway.optimal_slip);
        if self.without_fresh < self.after && !deep {
            return (held, BrakeMode::Held);
        }
        if !self.in_fallback {
            // bumpless transfer from the (capped) torque applied; from zero for a wheel past the peak
            self.law.take_over_from(if deep { &[0.0; WHEELS] } else { &held });
            self.in_fallback = true;
        }
        (self.law.command(&self.estimate, &self.runway), BrakeMode::Fallback)
    }

    fn fresh(&mut self) {
        self.without_fresh = 0;
        self.in_fallback = false;
    }
}

/// The simulated aircraft on its runway, its sensors and its brake unit.
#[derive(Debug)]
pub struct PlantStage {
    plant: Plant,
    sensors: Sensors,
    unit: BrakeUnit,
    stop_speed: f64,
    max_steps: u64,
    /// What [`PlantStage::sense`] measured for the step [`PlantStage::apply`] completes.
    sensed: Option<Sensed>,
    halted: Option<IntegratorError>,
}

impl PlantStage {
    /// Start of braking (wheels free-rolling at `v0 / r`).
    pub fn new(cfg: &Config) -> Self {
        Self::with_plant(cfg, Plant::new(cfg.plant_setup()))
    }

    /// The same, for a loop that delivers every command fresh (`antiskid simulate` and the
    /// batch commands: [`crate::simulate`]): the brake unit's estimator and identifier, which
    /// serve only its fallback, do not run (a sixth of the step's time), and the rows are the
    /// same bit for bit (a test). [`PlantStage::apply`] panics on any other delivery.
    pub fn fresh_commands_only(cfg: &Config) -> Self {
        let mut stage = Self::new(cfg);
        stage.unit.warm = false;
        stage
    }

    /// Resume from a snapshot a previous plant published (a restarted plant process).
    pub fn resume(cfg: &Config, snapshot: &Snapshot) -> Self {
        let mut stage = Self::with_plant(cfg, Plant::resume(cfg.plant_setup(), snapshot.state, snapshot.last_cmd));
        stage.sensors.restore(&snapshot.noise);
        stage
    }

    fn with_plant(cfg: &Config, plant: Plant) -> Self {
        let dt = cfg.simulation.control_period_s;
        Self {
            plant,
            sensors: Sensors::new(cfg.sensors.noise, dt),
            unit: BrakeUnit::new(cfg),
            stop_speed: cfg.simulation.stop_speed_mps,
            max_steps: (cfg.simulation.max_time_s / dt).ceil() as u64,
            sensed: None,
            halted: None,
        }
    }

    /// The physical state now (before the step's command is applied).
    pub fn state(&self) -> &PlantState {
        self.plant.state()
    }

    /// The state to resume from after the last [`PlantStage::apply`].
    pub fn snapshot(&self) -> Snapshot {
        Snapshot { state: *self.plant.state(), last_cmd: self.plant.last_command(), noise: self.sensors.state() }
    }

    /// Measure the start of the step (the brake unit takes the sample too).
    pub fn sense(&mut self) -> Sensed {
        let state = *self.plant.state();
        let (sample, noise) = self.sensors.measure(&state);
        if self.unit.warm {
            self.unit.observe(&sample);
        }
        let last = state.v <= self.stop_speed || state.step >= self.max_steps;
        let sensed = Sensed { sample, noise, truth: state, last };
        self.sensed = Some(sensed);
        sensed
    }

    /// Apply the step's command as delivered (or the brake unit's own), record the step's row
    /// and advance the physics by one period (not after the last row). Called once after each
    /// [`PlantStage::sense`].
    pub fn apply(&mut self, delivery: Delivery) -> Row {
        let sensed = self.sensed.take().expect("apply follows sense");
        let kind = delivery.kind();
        let (cmd, brake_mode, command) = match delivery {
            Delivery::Fresh(c) => {
                self.unit.fresh();
                (c.torque_nm, BrakeMode::Controller, c)
            }
            Delivery::Late | Delivery::Skipped | Delivery::Down => {
                assert!(self.unit.warm, "a plant stage for fresh commands only was delivered {kind:?}");
                let (torque, mode) = self.unit.without_command(self.plant.last_command());
                // the row shows what the brake unit itself knew
                let own = crate::Command {
                    step: sensed.sample.step,
                    torque_nm: torque,
                    estimate: self.unit.estimate,
                    runway: self.unit.runway,
                    identified: self.unit.runway.surface,
                    eps_ref: f64::NAN,
                    ..crate::Command::default()
                };
                (torque, mode, own)
            }
        };
        let state = *self.plant.state();
        let truth = self.plant.truth();
        let mut row = Row {
            step: state.step,
            t: state.t,
            x: state.x,
            v: state.v,
            surface: self.plant.true_worst_surface(),
            wheel_surface: self.plant.true_surfaces(),
            optimal_slip: self.plant.true_optimal_slip(),
            omega: state.omega,
            slip: truth.slip,
            torque: self.plant.mean_applied_torque(&cmd),
            torque_cmd: cmd,
            mu: truth.mu,
            load_wheel: truth.loads.wheel,
            load_front: truth.loads.front,
            decel: -truth.v_dot,
            measured: sensed.sample,
            noise: sensed.noise,
            estimate: command.estimate,
            runway: command.runway,
            identified: command.identified,
            eps_ref: command.eps_ref,
            sqp_iterations: command.sqp_iterations,
            qp_iterations: command.qp_iterations,
            solver_fallback: command.solver_fallback,
            command: kind,
            brake_mode,
            integrator: Default::default(),
            last: sensed.last,
            halted: false,
        };
        if !sensed.last {
            match self.plant.step(&cmd) {
                Ok(stats) => row.integrator = stats,
                Err(e) => {
                    // the physics cannot go on: the stop ends on this row
                    self.halted = Some(e);
                    row.last = true;
                    row.halted = true;
                }
            }
        }
        row
    }

    /// Why the plant could not go on, if its integrator failed.
    pub fn halted(&self) -> Option<IntegratorError> {
        self.halted
    }
}
