//! The four stages in one process: `antiskid simulate`.

use crate::controller::ControllerStage;
use crate::estimator::EstimatorStage;
use crate::identifier::IdentifierStage;
use crate::plant::PlantStage;
use crate::row::{Delivery, IntegratorTotals, Row};
use antiskid_config::{Config, ControllerName};
use antiskid_model::metrics::{self, Metrics, Sample};
use antiskid_model::signals::{Estimate, RunwayEstimate, SensorSample};
use antiskid_model::{PlantState, WHEELS};

/// Plant, estimator, identifier and controller wired in one process.
#[derive(Debug)]
pub struct ClosedLoop {
    pub plant: PlantStage,
    pub estimator: EstimatorStage,
    pub identifier: IdentifierStage,
    pub controller: ControllerStage,
}

impl ClosedLoop {
    /// The loop of `cfg` (its `controller.name`) at the start of braking.
    pub fn new(cfg: &Config) -> Self {
        Self::with_plant(cfg, PlantStage::new(cfg))
    }

    fn with_plant(cfg: &Config, plant: PlantStage) -> Self {
        Self {
            plant,
            estimator: EstimatorStage::new(cfg),
            identifier: IdentifierStage::new(cfg, None),
            controller: ControllerStage::new(cfg),
        }
    }

    /// One control step: sense, estimate, identify, command, apply; returns its trace row.
    pub fn step(&mut self) -> Row {
        self.step_observed(&mut |_, compute| compute())
    }

    /// [`ClosedLoop::step`], with the controller's computation run inside `around` (which must
    /// call it once), given what each stage received at this step: `antiskid bench` times the
    /// computation there, the micro-benchmarks and the QP agreement test record the inputs.
    pub fn step_observed(&mut self, around: &mut dyn FnMut(&StepInputs<'_>, &mut dyn FnMut())) -> Row {
        let sensed = self.plant.sense();
        let k = sensed.sample.step;
        let estimate = self.estimator.update(k, Some(&sensed.sample));
        let runway = self.identifier.update(k, Some(&estimate));
        let controller = &mut self.controller;
        let mut command = None;
        let inputs = StepInputs { sample: &sensed.sample, estimate: &estimate, runway: &runway, truth: &sensed.truth };
        around(&inputs, &mut || {
            command = Some(controller.command(k, Some(&estimate), Some(&runway), Some(&sensed.truth)));
        });
        self.plant.apply(Delivery::Fresh(command.expect("`around` runs the controller")))
    }
}

/// What the stages of one step were given: the sensor sample (estimator), its estimate
/// (identifier, controller), the runway result (controller) and the plant's true state (the
/// oracle and ideal identification).
#[derive(Clone, Copy, Debug)]
pub struct StepInputs<'a> {
    pub sample: &'a SensorSample,
    pub estimate: &'a Estimate,
    pub runway: &'a RunwayEstimate,
    pub truth: &'a PlantState,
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

impl Run {
    /// The run of `cfg`'s controller made of these trace rows.
    pub fn from_rows(cfg: &Config, rows: Vec<Row>) -> Self {
        Self {
            controller: cfg.controller.name,
            metrics: metrics_of(&rows, cfg.simulation.stop_speed_mps, &cfg.aircraft.wheel_lateral_m()),
            integrator: IntegratorTotals::of(&rows),
            surface_names: cfg.surfaces().into_iter().map(|s| s.name).collect(),
            rows,
        }
    }
}

/// The metrics of a stop from its trace rows (the same for `simulate` and `run`).
pub fn metrics_of(rows: &[Row], stop_speed: f64, wheel_y: &[f64; WHEELS]) -> Metrics {
    let samples: Vec<Sample> = rows
        .iter()
        .map(|r| Sample {
            t: r.t,
            x: r.x,
            v: r.v,
            slip: r.slip,
            torque: r.torque,
            surface: r.wheel_surface,
            ops: r.optimal_slip,
            runway: r.surface,
            identified: r.identified,
            force: r.mu.map(|m| m * r.load_wheel),
        })
        .collect();
    metrics::compute(&samples, stop_speed, wheel_y)
}

/// Run one stop of `cfg` with `controller` in one process. `progress` is called after every
/// step (for a progress line; the result does not depend on it).
pub fn simulate(cfg: &Config, controller: ControllerName, progress: &mut dyn FnMut(&Row)) -> Run {
    let mut cfg = cfg.clone();
    cfg.controller.name = controller;
    let mut lp = ClosedLoop::new(&cfg);
    let dt = cfg.simulation.control_period_s;
    let mut rows = Vec::with_capacity((cfg.simulation.max_time_s.min(60.0) / dt) as usize + 1);
    loop {
        let row = lp.step();
        rows.push(row);
        progress(&row);
        if row.last {
            break;
        }
    }
    Run::from_rows(&cfg, rows)
}
