//! The controller stage: every controller of the project behind one call.

use antiskid_config::{Config, ControllerName};
use antiskid_model::runway::worst_wheel;
use antiskid_model::signals::{Estimate, RunwayEstimate, WheelRunway};
use antiskid_model::{PlantState, WHEELS};
use antiskid_nmpc::nmpc::Nmpc;
use antiskid_nmpc::pbm::Pbm;
use antiskid_plant::PlantSetup;
use antiskid_reference::{CausalOracle, ConstantTorque, Oracle};

/// A controller's command for one step, with what it was computed from (for the trace row).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Command {
    pub step: u64,
    /// Brake torque per wheel for the step (N·m), before the brake unit's limits.
    pub torque_nm: [f64; WHEELS],
    pub estimate: Estimate,
    /// The runway result the controller used (the identifier's, or the truth when ideal).
    pub runway: RunwayEstimate,
    /// The identifier's own verdict.
    pub identified: usize,
    /// The controller's reference for ε (NaN for controllers without one).
    pub eps_ref: f64,
    pub sqp_iterations: u32,
    pub qp_iterations: u32,
    /// The NMPC's QP failed and it used its shifted previous plan.
    pub solver_fallback: bool,
}

/// The control law of a stage.
#[derive(Debug)]
#[allow(clippy::large_enum_variant)] // one per stage, built once
enum Law {
    Nmpc(Box<Nmpc>),
    Pbm(Pbm),
    Oracle(Oracle),
    CausalOracle(CausalOracle),
    Constant(ConstantTorque),
}

/// MSD-NMPC, slip-NMPC, MSD-PBM, either oracle or the constant torque (`controller.name`), with the
/// identifier's runway result or, with `controller.ideal_identification`, the true surface.
#[derive(Debug)]
pub struct ControllerStage {
    law: Law,
    /// The plant's setup: what the oracle looks ahead with, and where ideal identification finds
    /// the true surface.
    setup: PlantSetup,
    alpha: f64,
    ideal: bool,
    /// The last usable runway result.
    runway: Option<RunwayEstimate>,
    last: Command,
    /// The NMPC's QPs the structured solver refused since the start (clarabel solved them).
    checked_fallbacks: u64,
}

/// The NMPC of `cfg` (its `controller.name` gives α: 0 for slip-NMPC; the valve lag is modelled
/// when `controller.nmpc.model_valve_lag` is set), as [`ControllerStage::new`] builds it.
pub fn nmpc_of(cfg: &Config) -> Nmpc {
    let n = &cfg.controller.nmpc;
    let lag = if n.model_valve_lag { cfg.brake.actuator_time_constant_s } else { 0.0 };
    let alpha = cfg.controller.name.alpha(&cfg.controller);
    Nmpc::new(*n, cfg.aircraft, cfg.brake.max_torque_nm, lag, alpha, cfg.simulation.control_period_s)
}

impl ControllerStage {
    pub fn new(cfg: &Config) -> Self {
        let setup = cfg.plant_setup();
        let dt = cfg.simulation.control_period_s;
        let tmax = cfg.brake.max_torque_nm;
        let name = cfg.controller.name;
        let alpha = name.alpha(&cfg.controller);
        let law = match name {
            ControllerName::MsdNmpc | ControllerName::SlipNmpc => Law::Nmpc(Box::new(nmpc_of(cfg))),
            ControllerName::MsdPbm => Law::Pbm(Pbm::new(cfg.controller.pbm, tmax, cfg.aircraft.wheel_radius_m, dt)),
            ControllerName::Oracle => Law::Oracle(Oracle::new()),
            ControllerName::OracleCausal => Law::CausalOracle(CausalOracle::new(&setup, cfg.initial_surface_index())),
            ControllerName::Constant => {
                let surfaces = cfg.surfaces();
                let s = surfaces
                    .iter()
                    .find(|s| s.name == cfg.controller.constant.surface)
                    .expect("validated constant-controller surface");
                Law::Constant(ConstantTorque::holding_optimal_slip(&setup, s))
            }
        };
        Self {
            law,
            setup,
            alpha,
            ideal: cfg.controller.ideal_identification,
            runway: None,
            last: Command { eps_ref: f64::NAN, ..Command::default() },
            checked_fallbacks: 0,
        }
    }

    /// The command of step `step`. Without a usable estimate (or before the first usable runway
    /// result) the last command is held. `truth` is the plant's true state, which only the oracle
    /// and ideal identification read.
    pub fn command(
        &mut self,
        step: u64,
        estimate: Option<&Estimate>,
        runway: Option<&RunwayEstimate>,
        truth: Option<&PlantState>,
    ) -> Command {
        if let Some(r) = runway {
            self.runway = Some(*r);
        }
        let needs_truth = self.ideal || matches!(self.law, Law::Oracle(_) | Law::CausalOracle(_));
        let inputs = match (estimate, self.runway, truth) {
            (Some(e), Some(r), t) if t.is_some() || !needs_truth => Some((e, r, t)),
            _ => None,
        };
        let Some((est, identified, truth)) = inputs else {
            // hold: the torque and what it came from, without this step's solver figures
            self.last = Command { step, sqp_iterations: 0, qp_iterations: 0, solver_fallback: false, ..self.last };
            return self.last;
        };
        let runway = match truth {
            Some(t) if self.ideal => self.ideal_runway(t, est),
            _ => identified,
        };
        let mut c = Command {
            step,
            estimate: *est,
            runway,
            identified: identified.surface,
            eps_ref: f64::NAN,
            ..Command::default()
        };
        c.torque_nm = match &mut self.law {
            Law::Nmpc(n) => {
                let out = n.command(est, &runway);
                c.sqp_iterations = out.sqp_iterations;
                c.qp_iterations = out.qp_iterations;
                c.solver_fallback = out.fallback;
                self.checked_fallbacks += u64::from(out.checked_fallbacks);
                c.eps_ref = n.reference(&runway.verdict());
                out.torque
            }
            Law::Pbm(b) => {
                c.eps_ref = b.reference(&runway.verdict());
                b.command(est, &runway)
            }
            Law::Oracle(o) => o.command(&self.setup, truth.expect("the oracle is only called with the truth")),
            Law::CausalOracle(o) => o.command(&self.setup, truth.expect("the oracle is only called with the truth")),
            Law::Constant(k) => k.command(),
        };
        self.last = c;
        c
    }

    /// The NMPC's QPs the structured solver refused its check on since the start (clarabel
    /// solved them; `controller.nmpc.qp_solver`).
    pub fn checked_fallbacks(&self) -> u64 {
        self.checked_fallbacks
    }

    /// The runway result for the true surface under each wheel (ideal identification).
    fn ideal_runway(&self, truth: &PlantState, est: &Estimate) -> RunwayEstimate {
        let surfaces = &self.setup.runway.surfaces;
        let under = self.setup.wheel_surfaces(truth);
        let wheels = WheelRunway::of_surfaces(&self.setup.aircraft, surfaces, under, est.v_mps, self.alpha);
        let worst = worst_wheel(surfaces, &under);
        RunwayEstimate::of_wheels(est.step, est.t_s, true, (None, None), wheels, worst)
    }
}
