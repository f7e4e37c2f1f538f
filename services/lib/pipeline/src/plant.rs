//! The plant stage: the simulated aircraft and its brake unit.

use crate::row::{BrakeMode, Delivery, MonitorRule, Rejection, Row};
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

/// Torques within this of the actuator's range `[0, T_max]` are in it (rounding in a solver).
const RANGE_TOLERANCE_NM: f64 = 1e-6;

/// On the stable side of the friction peak the monitor lane lets the friction it reckons with be
/// this much larger than its own estimate says (errors of its load and surface estimates: at 1.0
/// one command of msd-nmpc was refused on the noisy split runway, 1.5 % above the bound); a wheel
/// already deep past the peak gets no margin, so that no torque, however it was made, can walk
/// it deeper.
const FRICTION_MARGIN: f64 = 1.1;

/// After the monitor lane refused a command, the controller's commands are not applied again
/// until they have passed it for this long in a row (s); the unit's own law brakes meanwhile. A
/// stream of forged commands that are refused now and then (random torques, a torque creeping
/// up) locked wheels when each passing one was applied (5 of 129 forged stops).
const DISTRUST_S: f64 = 0.2;

/// The monitor's slip step divides by the ground speed; below this (far below any stop speed)
/// it is taken as this.
const MIN_MONITOR_SPEED_MPS: f64 = 0.1;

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
/// the estimator and identifier take every sample, the law runs when fresh commands stop coming.
///
/// It is also the unit's monitor lane (the command/monitor split of a brake control unit): every
/// fresh command is checked against the unit's own view before it is applied ([`BrakeUnit::check`]),
/// and one outside the envelope is not applied; the unit brakes as if no command had come.
#[derive(Debug)]
struct BrakeUnit {
    estimator: Estimator,
    identifier: Identifier,
    law: Law,
    /// The monitor lane watches the controller's commands (`services.monitor`, for the
    /// controllers a brake unit runs).
    monitor: bool,
    wheel_radius_m: f64,
    wheel_inertia_kgm2: f64,
    max_torque_nm: f64,
    dt: f64,
    /// The share of the gap between the valve's torque and the command left at the end of a
    /// period, `e^{−dt/τ_a}` (0 without valve lag).
    valve_share: f64,
    /// Periods without a fresh command after which the fallback law takes over.
    after: u32,
    without_fresh: u32,
    /// Periods of commands the monitor lane must still pass before the controller is trusted
    /// again (after a refused one).
    distrust: u32,
    distrust_periods: u32,
    /// Periods the monitor lane still waits before it judges: a unit that starts mid-stop (a
    /// restarted plant) has an estimator and identifier that have not seen the stop yet.
    warming: u32,
    in_fallback: bool,
    estimate: Estimate,
    runway: RunwayEstimate,
}

impl BrakeUnit {
    fn new(cfg: &Config) -> Self {
        let dt = cfg.simulation.control_period_s;
        // the MSD weight of the unit's own law, so that its estimate's ε (the trace's eps_*
        // columns in the rows it brakes) and its runway's reference are that law's
        let alpha = match cfg.services.fallback_law {
            FallbackLaw::MsdNmpc => ControllerName::MsdNmpc.alpha(&cfg.controller),
            FallbackLaw::MsdPbm => ControllerName::MsdPbm.alpha(&cfg.controller),
        };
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
            estimator: Estimator::new(cfg.aircraft, cfg.estimator, alpha, dt),
            runway: *identifier.last(),
            identifier,
            law: Law::new(cfg),
            monitor: cfg.services.monitor && !cfg.controller.name.is_reference(),
            wheel_radius_m: cfg.aircraft.wheel_radius_m,
            wheel_inertia_kgm2: cfg.aircraft.wheel_inertia_kgm2,
            max_torque_nm: cfg.brake.max_torque_nm,
            dt,
            valve_share: match cfg.brake.actuator_time_constant_s {
                tau if tau > 0.0 => (-dt / tau).exp(),
                _ => 0.0,
            },
            after: cfg.services.fallback_after_periods,
            without_fresh: 0,
            distrust: 0,
            distrust_periods: (DISTRUST_S / dt).ceil() as u32,
            warming: 0,
            in_fallback: false,
            estimate: Estimate::default(),
        }
    }

    fn observe(&mut self, sample: &SensorSample) {
        self.warming = self.warming.saturating_sub(1);
        self.estimate = self.estimator.update(sample);
        self.identifier.update(&self.estimate);
        self.runway = self.identifier.reference_at(self.estimate.v_mps);
    }

    /// The torque the identified surface's peak friction balances under each wheel, `r μ_max N̂`
    /// (`μ_max` = θ1 of the surface the unit identifies under the wheel, `N̂` its estimated load).
    fn capacity(&self) -> [f64; WHEELS] {
        let load = self.estimate.load_wheel_n;
        core::array::from_fn(|i| self.wheel_radius_m * self.runway.wheels[i].theta[0] * load)
    }

    /// The monitor lane: whether the controller's command `cmd` may be applied, judged on the
    /// unit's own estimate and identified surface. Each wheel's torque must be finite and within
    /// the actuator's range `[0, T_max]`, and it must not surely drive the wheel deep past the
    /// friction peak within the period. With the wheel's equation (eq. 1a) and `λ = 1 − rω/v`,
    /// the slip grows at `dλ/dt = r (T − r μ(λ) N) / (J v)` (less the aircraft's own
    /// deceleration's share, which is left out: it only lowers slip), so over a period it grows
    /// at least by
    ///
    /// `dt r (T̄ − r μ̄ N̂) / (J v̂)`,
    ///
    /// where `T̄` is the torque the valve delivers on average over the period (the command
    /// without valve lag; `T + (T_a − T) τ_a/dt (1 − e^{−dt/τ_a})` from the measured actuator
    /// torque `T_a` with it) and `μ̄` the largest friction (eq. 3, on the surface the unit
    /// identifies under the wheel) on the way from the slip now, `λ̂`, to the limit
    /// `max(2 λ_opt, λ̂)`. A command is refused when even that growth takes the slip beyond the
    /// limit: past twice the optimal slip, or, for a wheel already beyond it, deeper still (there
    /// `μ̄ = μ(λ̂)`, and the torque must be at most what the friction at that slip balances). So
    /// the controller may build slip on the stable side as fast as it likes (its start of a stop
    /// commands 2–5 times `r μ_max N̂` for a period or two), and a torque of any size, forged or
    /// faulty, holds a wheel at twice the optimal slip at worst. The first wheel that breaks a
    /// rule is reported, with the largest command the rule allowed.
    fn check(&self, cmd: &[f64; WHEELS]) -> Option<Rejection> {
        if !self.monitor || self.warming > 0 {
            return None;
        }
        let e = &self.estimate;
        let r = self.wheel_radius_m;
        let v = e.v_mps.max(MIN_MONITOR_SPEED_MPS);
        (0..WHEELS).find_map(|i| {
            let t = cmd[i];
            let reject = |rule, bound_nm| Some(Rejection { rule, wheel: i, torque_nm: t, bound_nm });
            if !(t >= -RANGE_TOLERANCE_NM && t <= self.max_torque_nm + RANGE_TOLERANCE_NM) {
                return reject(MonitorRule::Range, self.max_torque_nm);
            }
            let w = &self.runway.wheels[i];
            let [t1, t2, t3] = w.theta;
            let mu = |l: f64| t1 * (t2 * (t3 * l).atan()).sin();
            let slip = e.slip[i];
            let limit = (DEEP_SLIP_FACTOR * w.optimal_slip).max(slip);
            // μ is unimodal: its largest value on [slip, limit] is the peak where the peak lies
            // there, else the value at the end nearer to it
            let mu_path = if (slip..=limit).contains(&w.optimal_slip) { t1 } else { mu(slip).max(mu(limit)) };
            // the mean torque over the period that takes the slip to `limit` at the slowest; on
            // the stable side with a margin for the unit's own errors of load and surface
            let margin = if slip < limit { FRICTION_MARGIN } else { 1.0 };
            let friction = margin * r * mu_path * e.load_wheel_n;
            let mean_bound = friction + (limit - slip) * self.wheel_inertia_kgm2 * v / (self.dt * r);
            // the command whose mean torque is that; a full release is always allowed (with valve
            // lag the valve may still be above the bound whatever is commanded)
            let bound = ((mean_bound - e.actuator_nm[i] * self.valve_share) / (1.0 - self.valve_share)).max(0.0);
            if t > bound + RANGE_TOLERANCE_NM {
                return reject(MonitorRule::Slip, bound);
            }
            None
        })
    }

    /// Who brakes this step, with what, when no fresh command came; `held` is the last command
    /// (capped at [`HOLD_MARGIN`] times the torque the identified surface can take).
    /// The last command is held for `after - 1` periods, unless a wheel is already deep past the
    /// friction peak: holding its torque would lock it within a period or two (measured: a dry →
    /// wet change at 20 m/s with the controller killed at the change locked all four wheels), so
    /// the fallback law takes over at once and starts from a released brake.
    fn without_command(&mut self, held: [f64; WHEELS]) -> ([f64; WHEELS], BrakeMode) {
        self.without_fresh += 1;
        if self.without_fresh < self.after && !self.deep() {
            let capacity = self.capacity();
            return (core::array::from_fn(|i| held[i].min(HOLD_MARGIN * capacity[i])), BrakeMode::Held);
        }
        self.fall_back(Some(held))
    }

    /// The unit's own law brakes this step, taking over from `held`, the last torque applied
    /// (capped at [`HOLD_MARGIN`] times the capacity), or from a released brake where a wheel is
    /// deep past the peak or the torques applied are suspect (`None`: the monitor lane refused
    /// the controller's command; measured: taking over from a forged torque that crept up 5 % a
    /// period locked a wheel once more than the undisturbed stop, at 1 m/s with a 30 ms valve lag).
    fn fall_back(&mut self, held: Option<[f64; WHEELS]>) -> ([f64; WHEELS], BrakeMode) {
        let capacity = self.capacity();
        if !self.in_fallback {
            let from = match held {
                Some(h) if !self.deep() => core::array::from_fn(|i| h[i].min(HOLD_MARGIN * capacity[i])),
                _ => [0.0; WHEELS],
            };
            self.law.take_over_from(&from);
            self.in_fallback = true;
        }
        (self.law.command(&self.estimate, &self.runway), BrakeMode::Fallback)
    }

    /// Whether a wheel's estimated slip is beyond [`DEEP_SLIP_FACTOR`] times the identified
    /// optimal slip (the runway's verdict, not each wheel's own: on a split runway the stricter
    /// per-wheel test is a possible refinement, not made here so that every measured trace stays).
    fn deep(&self) -> bool {
        self.estimate.slip.iter().any(|&l| l > DEEP_SLIP_FACTOR * self.runway.optimal_slip)
    }

    fn fresh(&mut self) {
        self.without_fresh = 0;
        self.in_fallback = false;
    }

    /// The monitor lane's verdict on a fresh command: the rule it broke, if any, and whether
    /// it is applied. After a refused command the unit distrusts the controller and brakes on
    /// its own law until [`DISTRUST_S`] worth of the controller's commands in a row have passed.
    fn judge(&mut self, cmd: &[f64; WHEELS]) -> (Option<Rejection>, bool) {
        let rejected = self.check(cmd);
        self.distrust = if rejected.is_some() { self.distrust_periods } else { self.distrust.saturating_sub(1) };
        (rejected, rejected.is_none() && self.distrust == 0)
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

    /// Resume from a snapshot a previous plant published (a restarted plant process).
    pub fn resume(cfg: &Config, snapshot: &Snapshot) -> Self {
        let mut stage = Self::with_plant(cfg, Plant::resume(cfg.plant_setup(), snapshot.state, snapshot.last_cmd));
        stage.sensors.restore(&snapshot.noise);
        // its estimator and identifier start now: the monitor lane judges once they have seen
        // as much of the stop as it takes to trust a controller again
        stage.unit.warming = stage.unit.distrust_periods;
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
        self.unit.observe(&sample);
        let last = state.v <= self.stop_speed || state.step >= self.max_steps;
        let sensed = Sensed { sample, noise, truth: state, last };
        self.sensed = Some(sensed);
        sensed
    }

    /// Apply the step's command as delivered (or the brake unit's own), record the step's row
    /// and advance the physics by one period (not after the last row). Called once after each
    /// [`PlantStage::sense`]. A fresh command the brake unit's monitor lane refuses is not
    /// applied: the unit brakes as without a command, and the row says why (`rejected`).
    pub fn apply(&mut self, delivery: Delivery) -> Row {
        let sensed = self.sensed.take().expect("apply follows sense");
        let kind = delivery.kind();
        let (rejected, trusted) = match &delivery {
            Delivery::Fresh(c) => self.unit.judge(&c.torque_nm),
            _ => (None, false),
        };
        let (cmd, brake_mode, command) = match delivery {
            Delivery::Fresh(c) if trusted => {
                self.unit.fresh();
                (c.torque_nm, BrakeMode::Controller, c)
            }
            _ => {
                let (torque, mode) = match delivery {
                    // a command the monitor lane refused, or one while it distrusts the controller
                    Delivery::Fresh(_) => self.unit.fall_back(None),
                    _ => self.unit.without_command(self.plant.last_command()),
                };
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
            rejected,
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
