//! The single-process closed loop: sensors → controller → brake unit → physics, at the control
//! period, until the aircraft has stopped. The same library functions are what the
//! multi-process services call.

use antiskid_config::{Config, ControllerName};
use antiskid_estimator::Estimator;
use antiskid_identifier::Identifier;
use antiskid_model::WHEELS;
use antiskid_model::dynamics::optimal_eta;
use antiskid_model::integrator::PeriodStats;
use antiskid_model::metrics::{self, Metrics, Sample};
use antiskid_nmpc::nmpc::Nmpc;
use antiskid_nmpc::pbm::Pbm;
use antiskid_plant::Plant;
use antiskid_plant::sensors::{NoiseSample, Sensors};
use antiskid_reference::{ConstantTorque, Oracle};
use antiskid_shared_types::{Estimate, RunwayEstimate, SensorSample};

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
    /// Who set the torque: 0 the controller, 1 the brake unit holding the last command,
    /// 2 the brake unit's fallback law (`antiskid_shared_types::ipc::MODE_*`; always 0 here).
    pub brake_mode: u32,
    /// Wall time of the controller's computation of this step (ns; for `antiskid bench`, not
    /// in the trace).
    pub controller_ns: u64,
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
        self.add_raw(s.substeps, s.newton_iterations, s.lock_redos, s.newton_failures);
    }

    /// Add one period's counts.
    pub fn add_raw(&mut self, substeps: u32, newton_iterations: u32, lock_redos: u32, newton_failures: u32) {
        self.substeps += u64::from(substeps);
        self.max_substeps_per_period = self.max_substeps_per_period.max(substeps);
        self.newton_iterations += u64::from(newton_iterations);
        self.lock_redos += u64::from(lock_redos);
        self.newton_failures += u64::from(newton_failures);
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
    Nmpc(Box<Nmpc>),
    Pbm(Pbm),
    Oracle(Oracle),
    Constant(ConstantTorque),
}

/// The runway result for the true surface under the wheels (ideal identification).
fn ideal_runway(cfg: &Config, plant: &Plant, alpha: f64, est: &Estimate) -> RunwayEstimate {
    let idx = plant.true_surface();
    let s = &plant.setup().runway.surfaces[idx];
    let eta_opt = optimal_eta(&cfg.aircraft, est.v_mps, s.optimal_slip, s.peak_mu);
    RunwayEstimate {
        step: est.step,
        t_s: est.t_s,
        surface: idx as u32,
        fresh: 1,
        by_slip_mu: u8::MAX,
        by_mu_slope: u8::MAX,
        _pad: 0,
        theta: [s.curve.theta1, s.curve.theta2, s.curve.theta3],
        optimal_slip: s.optimal_slip,
        eta_opt,
        eps_ref: alpha * s.optimal_slip + (1.0 - alpha) * eta_opt,
    }
}

/// The metrics of a stop from its trace rows (shared by `simulate` and `run`).
pub fn metrics_of(rows: &[Row], stop_speed: f64) -> Metrics {
    let samples: Vec<Sample> = rows
        .iter()
        .map(|r| Sample {
            t: r.t,
            x: r.x,
            v: r.v,
            slip: r.slip,
            torque: r.torque,
            surface: r.surface,
            ops: r.optimal_slip,
            identified: r.identified,
        })
        .collect();
    metrics::compute(&samples, stop_speed)
}

/// Run one stop with `controller`. `progress` is called after every step (for a progress
/// line; it must not be needed for the result).
pub fn simulate(cfg: &Config, controller: ControllerName, progress: &mut dyn FnMut(&Row)) -> Run {
    let setup = cfg.plant_setup();
    let surface_names = setup.runway.surfaces.iter().map(|s| s.name.clone()).collect();
    let dt = setup.control_period_s;
    let alpha = controller.alpha(&cfg.controller);
    let surfaces = setup.runway.surfaces.clone();
    let initial = cfg.initial_surface_index();
    let mut plant = Plant::new(setup);
    let mut sensors = Sensors::new(cfg.sensors.noise, dt);
    let mut estimator = Estimator::new(cfg.aircraft, cfg.estimator, alpha, dt);
    let mut identifier = Identifier::new(cfg.aircraft, cfg.identifier.clone(), surfaces, initial, alpha, dt);
    let tmax = cfg.brake.max_torque_nm;
    let mut active = match controller {
        ControllerName::MsdNmpc | ControllerName::SlipNmpc => {
            Active::Nmpc(Box::new(Nmpc::new(cfg.controller.nmpc, cfg.aircraft, tmax, alpha, dt)))
        }
        ControllerName::MsdPbm => Active::Pbm(Pbm::new(cfg.controller.pbm, tmax, dt)),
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
        let estimate = estimator.update(&measured);
        identifier.update(&estimate);
        let identified_rw = identifier.reference_at(estimate.v_mps);
        let runway = if cfg.controller.ideal_identification {
            ideal_runway(cfg, &plant, alpha, &estimate)
        } else {
            identified_rw
        };
        let (mut sqp_iterations, mut qp_iterations, mut solver_fallback, mut eps_ref) = (0, 0, false, f64::NAN);
        let started = std::time::Instant::now();
        let cmd = match &mut active {
            Active::Nmpc(n) => {
                let out = n.command(&estimate, &runway);
                sqp_iterations = out.sqp_iterations;
                qp_iterations = out.qp_iterations;
                solver_fallback = out.fallback;
                eps_ref = n.reference(&runway);
                out.torque
            }
            Active::Pbm(b) => {
                eps_ref = b.reference(&runway);
                b.command(&estimate, &runway)
            }
            Active::Oracle(o) => o.command(&plant),
            Active::Constant(c) => c.command(),
        };
        let controller_ns = started.elapsed().as_nanos() as u64;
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
            estimate,
            runway,
            identified: identified_rw.surface as usize,
            eps_ref,
            sqp_iterations,
            qp_iterations,
            solver_fallback,
            brake_mode: 0,
            controller_ns,
        };
        rows.push(row);
        progress(&row);
        if state.v <= stop_speed || state.step >= max_steps {
            break;
        }
        totals.add(&plant.step(&cmd));
    }
    let metrics = metrics_of(&rows, stop_speed);
    Run { controller, rows, metrics, integrator: totals, surface_names }
}
