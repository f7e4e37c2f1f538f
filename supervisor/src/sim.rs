//! The single-process closed loop: sensors → controller → brake unit → physics, at the control
//! period, until the aircraft has stopped. The same library functions are what the
//! multi-process services call.

use antiskid_config::{Config, ControllerName};
use antiskid_model::integrator::PeriodStats;
use antiskid_model::metrics::{self, Metrics, Sample};
use antiskid_model::WHEELS;
use antiskid_plant::sensors::{NoiseSample, Sensors};
use antiskid_plant::Plant;
use antiskid_reference::{ConstantTorque, Oracle};
use antiskid_shared_types::SensorSample;

/// One control step as the trace records it. Physical values are at the instant `t`; the
/// torques are those of the step that starts at `t`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Row {
    pub step: u64,
    pub t: f64,
    pub x: f64,
    pub v: f64,
    /// Index of the true surface (into the config's surface table).
    pub surface: usize,
    pub optimal_slip: f64,
    pub omega: [f64; WHEELS],
    pub slip: [f64; WHEELS],
    /// Mean torque applied over the step that starts here (N·m).
    pub torque: [f64; WHEELS],
    /// The controller's command for this step, before the brake unit's limits.
    pub torque_cmd: [f64; WHEELS],
    pub mu: [f64; WHEELS],
    pub load_wheel: f64,
    pub load_front: f64,
    /// Aircraft deceleration `−v̇` at this instant (m/s²).
    pub decel: f64,
    pub measured: SensorSample,
    pub noise: NoiseSample,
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
    fn add(&mut self, s: &PeriodStats) {
        self.substeps += u64::from(s.substeps);
        self.max_substeps_per_period = self.max_substeps_per_period.max(s.substeps);
        self.newton_iterations += u64::from(s.newton_iterations);
        self.lock_redos += u64::from(s.lock_redos);
        self.newton_failures += u64::from(s.newton_failures);
    }
}

/// The result of one stop.
#[derive(Clone, Debug)]
pub struct Run {
    pub controller: ControllerName,
    pub rows: Vec<Row>,
    pub metrics: Metrics,
    pub integrator: IntegratorTotals,
    /// Surface names, by index.
    pub surface_names: Vec<String>,
}

enum Active {
    Oracle(Oracle),
    Constant(ConstantTorque),
}

/// Run one stop with `controller`. `progress` is called after every step (for a progress
/// line; it must not be needed for the result).
pub fn simulate(cfg: &Config, controller: ControllerName, progress: &mut dyn FnMut(&Row)) -> Run {
    let setup = cfg.plant_setup();
    let surface_names = setup.runway.surfaces.iter().map(|s| s.name.clone()).collect();
    let dt = setup.control_period_s;
    let mut plant = Plant::new(setup);
    let mut sensors = Sensors::new(cfg.sensors.noise, dt);
    let mut active = match controller {
        ControllerName::Oracle => Active::Oracle(Oracle::new()),
        ControllerName::Constant => {
            let surfaces = cfg.surfaces();
            let s = surfaces
                .iter()
                .find(|s| s.name == cfg.controller.constant.surface)
                .expect("validated constant-controller surface");
            Active::Constant(ConstantTorque::holding_optimal_slip(&plant, s))
        }
    };
    let max_steps = (cfg.simulation.max_time_s / dt).ceil() as u64;
    let stop_speed = cfg.simulation.stop_speed_mps;
    let mut rows = Vec::with_capacity((30.0 / dt) as usize);
    let mut totals = IntegratorTotals::default();
    loop {
        let (measured, noise) = sensors.measure(plant.state());
        let cmd = match &mut active {
            Active::Oracle(o) => o.command(&plant),
            Active::Constant(c) => c.command(),
        };
        let state = *plant.state();
        let truth = plant.truth();
        let row = Row {
            step: state.step,
            t: state.t,
            x: state.x,
            v: state.v,
            surface: plant.true_surface(),
            optimal_slip: plant.true_optimal_slip(),
            omega: state.omega,
            slip: truth.slip,
            torque: plant.mean_applied_torque(&cmd),
            torque_cmd: cmd,
            mu: truth.mu,
            load_wheel: truth.loads.wheel,
            load_front: truth.loads.front,
            decel: -truth.v_dot,
            measured,
            noise,
        };
        rows.push(row);
        progress(&row);
        if state.v <= stop_speed || state.step >= max_steps {
            break;
        }
        totals.add(&plant.step(&cmd));
    }
    let samples: Vec<Sample> = rows
        .iter()
        .map(|r| Sample { t: r.t, x: r.x, v: r.v, slip: r.slip, torque: r.torque, surface: r.surface, ops: r.optimal_slip })
        .collect();
    let metrics = metrics::compute(&samples, stop_speed);
    Run { controller, rows, metrics, integrator: totals, surface_names }
}
