//! The stage objects' contracts, on simulated time: what each does without a usable input, the
//! brake unit's takeover, and a plant that cannot integrate.

use super::*;
use antiskid_config::{Config, ControllerName};

fn cfg(controller: ControllerName) -> Config {
    let mut c = Config::embedded_default();
    c.controller.name = controller;
    c
}

#[test]
fn the_closed_loop_is_the_four_stages_in_order() {
    // the same steps wired by hand give the same rows as ClosedLoop
    let c = cfg(ControllerName::MsdNmpc);
    let mut lp = ClosedLoop::new(&c);
    let (mut plant, mut est, mut id, mut ctl) =
        (PlantStage::new(&c), EstimatorStage::new(&c), IdentifierStage::new(&c, None), ControllerStage::new(&c));
    for _ in 0..200 {
        let s = plant.sense();
        let e = est.update(s.sample.step, Some(&s.sample));
        let r = id.update(s.sample.step, Some(&e));
        let cmd = ctl.command(s.sample.step, Some(&e), Some(&r), Some(&s.truth));
        assert_eq!(plant.apply(Delivery::Fresh(cmd)), lp.step());
    }
}

#[test]
fn without_a_usable_input_each_stage_holds_what_it_had() {
    let c = cfg(ControllerName::MsdNmpc);
    let mut lp = ClosedLoop::new(&c);
    for _ in 0..50 {
        lp.step();
    }
    let s = lp.plant.sense();
    let k = s.sample.step;
    let e = lp.estimator.update(k, Some(&s.sample));
    let r = lp.identifier.update(k, Some(&e));
    let cmd = lp.controller.command(k, Some(&e), Some(&r), Some(&s.truth));
    // a rejected sample: the estimate of the step before, relabelled
    let held_e = lp.estimator.update(k + 1, None);
    assert_eq!(held_e, Estimate { step: k + 1, ..e });
    // a rejected estimate: the identifier's verdict holds
    let held_r = lp.identifier.update(k + 1, None);
    assert_eq!((held_r.step, held_r.surface, held_r.optimal_slip), (k + 1, r.surface, r.optimal_slip));
    // a rejected estimate: the last torque holds, without this step's solver figures
    let held = lp.controller.command(k + 1, None, Some(&held_r), Some(&s.truth));
    assert_eq!(held.torque_nm, cmd.torque_nm);
    assert_eq!((held.step, held.sqp_iterations, held.qp_iterations), (k + 1, 0, 0));
}

use antiskid_model::signals::Estimate;

#[test]
fn the_brake_unit_holds_then_takes_over_and_hands_back() {
    let c = cfg(ControllerName::MsdNmpc);
    assert_eq!(c.services.fallback_after_periods, 2);
    let mut lp = ClosedLoop::new(&c);
    for _ in 0..100 {
        lp.step();
    }
    let applied = |lp: &mut ClosedLoop, d: Delivery| {
        lp.plant.sense();
        lp.plant.apply(d)
    };
    let before = lp.plant.snapshot().last_cmd;
    let held = applied(&mut lp, Delivery::Late);
    assert_eq!((held.brake_mode, held.command), (BrakeMode::Held, CommandKind::Late));
    assert_eq!(held.torque_cmd, before, "the first missing command holds the last one");
    let fb = applied(&mut lp, Delivery::Down);
    assert_eq!(fb.brake_mode, BrakeMode::Fallback);
    assert!(fb.eps_ref.is_nan() && fb.torque_cmd.iter().all(|t| t.is_finite() && *t >= 0.0));
    // fresh commands hand the brakes back at once
    let back = lp.step();
    assert_eq!((back.brake_mode, back.command), (BrakeMode::Controller, CommandKind::Fresh));
}

#[test]
fn a_plant_that_cannot_integrate_ends_the_stop_on_that_row() {
    let c = cfg(ControllerName::Constant);
    let mut lp = ClosedLoop::new(&c);
    lp.step();
    let mut snap = lp.plant.snapshot();
    snap.state.v = f64::NAN;
    lp.plant = PlantStage::resume(&c, &snap);
    let row = lp.step();
    assert!(row.halted && row.last, "{row:?}");
    assert!(lp.plant.halted().is_some());
    // the plant is left as it was before the failed step
    assert!(lp.plant.state().v.is_nan() && lp.plant.state().step == snap.state.step);
}

#[test]
fn simulate_ends_at_the_stop_speed_with_the_integrator_totals_of_its_rows() {
    let mut c = cfg(ControllerName::Oracle);
    c.simulation.initial_speed_mps = 10.0;
    let run = simulate(&c, ControllerName::Oracle, &mut |_| {});
    let last = run.rows.last().unwrap();
    assert!(last.last && last.v <= c.simulation.stop_speed_mps);
    assert!(run.rows[..run.rows.len() - 1].iter().all(|r| !r.last && r.v > c.simulation.stop_speed_mps));
    assert_eq!(run.integrator.substeps, run.rows.iter().map(|r| u64::from(r.integrator.substeps)).sum::<u64>());
    assert!(run.metrics.stopped);
}
