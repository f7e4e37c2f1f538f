use crate::nmpc::{Nmpc, NmpcConfig, SqpMode};
use crate::pbm::{Pbm, PbmConfig};
use antiskid_model::signals::{Estimate, RunwayEstimate, WheelRunway};
use antiskid_model::{AircraftParams, Surface, WHEELS};
use proptest::prelude::*;

fn runway(surface: usize, eta_opt: f64) -> RunwayEstimate {
    let s = &Surface::paper_set()[surface];
    let w = WheelRunway {
        surface,
        theta: [s.curve.theta1, s.curve.theta2, s.curve.theta3],
        optimal_slip: s.optimal_slip,
        eta_opt,
        eps_ref: 0.0,
    };
    RunwayEstimate::of_wheels(0, 0.0, true, (None, None), [w; WHEELS], 0)
}

/// An estimate with every wheel alike: its slip, friction and actuator torque, the load `load`.
fn alike(step: u64, v_mps: f64, slip: f64, mu: f64, load: f64, actuator_nm: f64) -> Estimate {
    Estimate {
        step,
        v_mps,
        slip: [slip; WHEELS],
        mu: [mu; WHEELS],
        load_wheel_n: load,
        actuator_nm: [actuator_nm; WHEELS],
        ..Estimate::default()
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]
    /// For any state and input in range, the NMPC (both SQP modes) and the PBM return finite
    /// torques in [0, Tmax], over several consecutive samples.
    #[test]
    fn every_controller_returns_finite_torques_in_range(
        v in 0.5f64..90.0,
        slips in proptest::array::uniform4(-0.05f64..1.0),
        etas in proptest::array::uniform4(-5.0f64..5.0),
        surface in 0usize..3,
        eta_opt in 0.0f64..1.0,
        alpha in 0.0f64..=1.0,
        converged in any::<bool>(),
    ) {
        let p = AircraftParams::default();
        let cfg = NmpcConfig { sqp: if converged { SqpMode::Converged } else { SqpMode::Rti }, ..NmpcConfig::default() };
        let mut nmpc = Nmpc::new(cfg, p, 138_000.0, 0.0, alpha, 0.005);
        let mut pbm = Pbm::new(PbmConfig { alpha, ..PbmConfig::default() }, 138_000.0, 0.4, 0.005);
        let rw = runway(surface, eta_opt);
        for k in 0..4u64 {
            let est = Estimate { step: k, v_mps: v, slip: slips, eta: etas, ..Estimate::default() };
            let out = nmpc.command(&est, &rw);
            let t2 = pbm.command(&est, &rw);
            for i in 0..WHEELS {
                prop_assert!(out.torque[i].is_finite() && (0.0..=138_000.0).contains(&out.torque[i]), "{:?}", out);
                prop_assert!(t2[i].is_finite() && (0.0..=138_000.0).contains(&t2[i]));
            }
        }
    }
}

/// A NaN in the estimate never reaches the torque.
#[test]
fn nan_estimates_give_finite_torques() {
    let p = AircraftParams::default();
    let mut nmpc = Nmpc::new(NmpcConfig::default(), p, 138_000.0, 0.0, 0.5, 0.005);
    let mut pbm = Pbm::new(PbmConfig::default(), 138_000.0, 0.4, 0.005);
    let rw = runway(0, 0.5);
    let est = Estimate {
        v_mps: 50.0,
        slip: [f64::NAN, 0.1, 0.1, 0.1],
        eta: [0.5, f64::NAN, 0.5, 0.5],
        ..Estimate::default()
    };
    let out = nmpc.command(&est, &rw);
    assert!(out.torque.iter().all(|t| t.is_finite() && (0.0..=138_000.0).contains(t)), "{out:?}");
    assert!(pbm.command(&est, &rw).iter().all(|t| t.is_finite() && (0.0..=138_000.0).contains(t)));
}

/// The QP against small hand-solved cases (one sample, one torque per wheel).
#[test]
fn qp_matches_hand_solved_cases() {
    use crate::qp::{Qp, Weights, WheelData};
    let w = Weights { s: 1.0, p: 1e-8, kappa: 1.0, move_unit_nm: 1.0, max_torque_nm: 138_000.0, cost_scale: 1e4 };
    let wheel = |previous: f64, eps: f64, dslip: f64| {
        let mut d = WheelData { previous, reference: 0.1, slip_max: 0.13, ..WheelData::default() };
        d.iterate[0] = previous;
        d.eps[0] = eps;
        d.deps[0][0] = 1e-4;
        d.slip[0] = 0.05;
        d.dslip[0][0] = dslip;
        d
    };
    // 1. no active constraint: ΔT = −S g (c − r) / (S g² + P) = 1e-4 · 0.05 / 2e-8 = 250 N·m
    // 2. the upper torque bound cuts the step: T = T_max
    // 3. the slip bound: λ = 0.05 + 1e-3 ΔT would pass 0.13 at ΔT = 80; with κ = 1 the slack
    //    is cheap, so the optimum balances the three terms:
    //    min (0.05 + 1e-4 d − 0.1)² + 1e-8 d² + (0.05 + 1e-3 d − 0.13)² (for d > 80)
    //    → d = (1e-4·0.05 + 1e-3·0.08) / (1e-8 + 1e-8 + 1e-6) = 83.333…
    let data =
        [wheel(5000.0, 0.05, 1e-6), wheel(137_900.0, 0.05, 1e-6), wheel(5000.0, 0.05, 1e-3), wheel(5000.0, 0.1, 1e-6)];
    // both solvers: clarabel, and the structured one (which must not need clarabel here)
    for structured in [false, true] {
        let mut qp = Qp::new(1, 1, &data, &w);
        let res = qp.solve(&data, &w, structured);
        assert!(res.ok && !res.checked_fallback, "{res:?}");
        let t = |i: usize| data[i].iterate[0] + qp.step_nm[i][0];
        assert!((t(0) - 5250.0).abs() < 0.1, "{}", t(0));
        assert!((t(1) - 138_000.0).abs() < 0.1, "{}", t(1));
        let d = (1e-4 * 0.05 + 1e-3 * 0.08) / (1e-8 + 1e-8 + 1e-6);
        assert!((t(2) - (5000.0 + d)).abs() < 0.1, "{} vs {}", t(2), 5000.0 + d);
        assert!((qp.slack[2] - (0.05 + 1e-3 * d - 0.13)).abs() < 1e-5, "slack {}", qp.slack[2]);
        // 4. already on the reference: no move
        assert!((t(3) - 5000.0).abs() < 0.1, "{}", t(3));
        // the same QP solved again after an in-place update gives the same answer
        let res = qp.solve(&data, &w, structured);
        assert!(res.ok);
        assert!((data[0].iterate[0] + qp.step_nm[0][0] - 5250.0).abs() < 0.1);
    }
}

/// From `low_speed_mps` up, with `capacity_cap_ratio`, the torque the brake applies by the end
/// of each period stays within the ratio times the identified capacity `r μ_max N + J a / r`
/// (from the fourth period on: the first sample is not capped), for a wheel far below its
/// reference slip: without a valve lag the
/// command itself, which without the cap goes beyond; with a lag the lagged response (the
/// command may lead it: a cap on the command slowed the lagged brake down, `docs/montecarlo.md`);
/// for a wheel at 0.9 of its optimal slip within the capacity itself, and past the optimum
/// within the share of the peak friction the curve gives there.
#[test]
fn the_capacity_cap_bounds_the_applied_torque_through_the_valve_lag() {
    let p = AircraftParams::default();
    let wet = &Surface::paper_set()[1];
    let v = 50.0;
    let load = antiskid_model::dynamics::loads(&p, v, wet.peak_mu).wheel;
    let capacity = p.wheel_radius_m * wet.peak_mu * load + p.wheel_inertia_kgm2 * p.gravity_mps2 / p.wheel_radius_m;
    let dt = 0.005;
    // the largest applied torque from the fourth period on
    let run_at = |ratio: f64, lag: f64, slip: f64| {
        let cfg = NmpcConfig { capacity_cap_ratio: ratio, ..NmpcConfig::default() };
        let mut nmpc = Nmpc::new(cfg, p, 138_000.0, lag, 0.75, dt);
        let rw = runway(1, 0.3);
        let decay = if lag > 0.0 { (-dt / lag).exp() } else { 0.0 };
        let (mut applied, mut most) = (0.0f64, 0.0f64);
        for k in 0..8u64 {
            let u = nmpc.command(&alike(k, v, slip, 0.0, load, applied), &rw).torque[0];
            applied = u + (applied - u) * decay;
            // the first sample is not capped, and the lagged brake may carry its torque a
            // period or two
            if k >= 3 {
                most = most.max(applied);
            }
        }
        most
    };
    let run = |ratio: f64, lag: f64| run_at(ratio, lag, 0.01);
    let cap = 1.5 * capacity * (1.0 + 1e-9);
    let capped = run(1.5, 0.0);
    assert!(capped <= cap, "no lag: {capped} > 1.5 × {capacity}");
    assert!(run(0.0, 0.0) > cap, "no lag: the uncapped wheel stays within the cap anyway");
    for ratio in [1.0, 1.5] {
        let capped = run(ratio, 0.02);
        assert!(capped <= ratio * capacity * (1.0 + 1e-9), "lag: {capped} applied > {ratio} × {capacity}");
    }
    // near the peak no torque over the capacity, past it no more than the curve carries there
    for lag in [0.0, 0.02] {
        let near = run_at(1.5, lag, 0.9 * wet.optimal_slip);
        assert!(near <= capacity * (1.0 + 1e-9), "near the peak: {near} applied > {capacity}");
        let past = 1.5 * wet.optimal_slip;
        let share = wet.curve.mu(past) / wet.peak_mu;
        let applied = run_at(1.5, lag, past);
        assert!(
            share < 0.99 && applied <= share * capacity * (1.0 + 1e-9),
            "past the peak: {applied} > {share} × {capacity}"
        );
    }
}

/// Grip is earned: a wheel braking on ice whose surface is then identified as dry applies, by
/// the end of each period, at most `1 + grip_evidence_margin` times the torque its measured
/// friction carries while that friction stays at ice's (with and without a valve lag); with the
/// rule off it goes beyond; when the measured friction shows dry's grip the rule does not bind
/// (the same torques as without it).
#[test]
fn a_verdict_of_more_grip_is_not_applied_before_the_friction_shows_it() {
    let p = AircraftParams::default();
    let set = Surface::paper_set();
    let (dry, ice) = (&set[0], &set[2]);
    let (v, dt, slip) = (50.0, 0.005, 0.1);
    let load = antiskid_model::dynamics::loads(&p, v, ice.peak_mu).wheel;
    let tyre = |mu: f64| p.wheel_radius_m * mu * load;
    // the largest torque applied in the periods after the change, the measured friction `shown`
    let run = |margin: f64, lag: f64, shown: f64| {
        let cfg = NmpcConfig { grip_evidence_margin: margin, ..NmpcConfig::default() };
        let mut nmpc = Nmpc::new(cfg, p, 138_000.0, lag, 0.75, dt);
        let decay = if lag > 0.0 { (-dt / lag).exp() } else { 0.0 };
        let (mut applied, mut most) = (tyre(ice.curve.mu(slip)), 0.0f64);
        for k in 0..12u64 {
            let after = k >= 4;
            let (rw, mu) = if after { (runway(0, 0.3), shown) } else { (runway(2, 0.1), ice.curve.mu(slip)) };
            let u = nmpc.command(&alike(k, v, slip, mu, load, applied), &rw).torque[0];
            applied = u + (applied - u) * decay;
            if after {
                most = most.max(applied);
            }
        }
        most
    };
    let on_ice = ice.curve.mu(slip);
    for lag in [0.0, 0.02] {
        let held = run(0.1, lag, on_ice);
        assert!(held <= 1.1 * tyre(on_ice) * (1.0 + 1e-9), "lag {lag}: {held} > 1.1 × {}", tyre(on_ice));
        let off = run(100.0, lag, on_ice);
        assert!(off > 2.0 * tyre(on_ice), "lag {lag}: with the rule off only {off}");
        let (shown, free) = (run(0.1, lag, dry.curve.mu(slip)), run(100.0, lag, dry.curve.mu(slip)));
        assert!(
            shown == free && shown > 2.0 * tyre(on_ice),
            "lag {lag}: dry's grip shown, {shown} applied, {free} without the rule"
        );
    }
}

/// Below `cap_hold_mps`, in a stop that was faster, a wheel's cap does not rise: a wheel braking
/// on wet at 2 m/s whose surface is then identified as dry, with the measured friction what dry
/// gives at its slip (the identified curve explains it, so the rule of more grip earned would
/// let the torque up), applies no more than before the verdict; with the hold off it applies
/// more; and a stop that starts below the hold speed is not held.
#[test]
fn below_the_hold_speed_the_cap_does_not_rise() {
    let p = AircraftParams::default();
    let set = Surface::paper_set();
    let (dry, wet) = (&set[0], &set[1]);
    let (dt, slip) = (0.005, 0.03);
    let load = antiskid_model::dynamics::loads(&p, 2.0, wet.peak_mu).wheel;
    // the largest torque applied before and after the verdict
    let run = |hold: f64, start_fast: bool| {
        let cfg = NmpcConfig { cap_hold_mps: hold, ..NmpcConfig::default() };
        let mut nmpc = Nmpc::new(cfg, p, 138_000.0, 0.0, 0.75, dt);
        let (mut before, mut after) = (0.0f64, 0.0f64);
        for k in 0..16u64 {
            let v = if start_fast && k == 0 { 10.0 } else { 2.0 };
            let on_dry = k >= 8;
            let (rw, mu) =
                if on_dry { (runway(0, 0.3), dry.curve.mu(slip)) } else { (runway(1, 0.3), wet.curve.mu(slip)) };
            let t = nmpc.command(&alike(k, v, slip, mu, load, 0.0), &rw).torque[0];
            if k >= 2 && !on_dry {
                before = before.max(t);
            } else if on_dry {
                after = after.max(t);
            }
        }
        (before, after)
    };
    let (before, after) = run(3.0, true);
    assert!(before > 0.0 && after <= before * (1.0 + 1e-12), "held: {after} after the verdict, {before} before");
    let (before_off, after_off) = run(0.0, true);
    assert!(after_off > 1.5 * before_off, "hold off: {after_off} after, {before_off} before");
    let (before_slow, after_slow) = run(3.0, false);
    assert!(after_slow > 1.5 * before_slow, "a slow start is not held: {after_slow} after, {before_slow} before");
}

/// A drop of grip read in one period releases the brake at once: a wheel held at dry's optimum
/// (no valve lag: through one the plan itself lets go there) whose slip then jumps 30 % past it
/// at the same torque, with the measured
/// friction fallen below what dry gives there, gets no torque; the same jump with the friction
/// dry gives (a slip-estimate spike) or a small rise with the friction fallen does not release.
#[test]
fn a_drop_of_grip_read_in_one_period_releases_the_brake() {
    let p = AircraftParams::default();
    let dry = &Surface::paper_set()[0];
    let (v, dt) = (40.0, 0.005);
    let load = antiskid_model::dynamics::loads(&p, v, dry.peak_mu).wheel;
    let held = p.wheel_radius_m * dry.peak_mu * load;
    // the torque commanded at the sample after the jump to `slip` with friction `mu`
    let after = |slip: f64, mu: f64| {
        let mut nmpc = Nmpc::new(NmpcConfig::default(), p, 138_000.0, 0.0, 0.75, dt);
        let rw = runway(0, 0.3);
        let mut u = 0.0;
        for k in 0..10u64 {
            let (s, m) = if k < 9 { (dry.optimal_slip, dry.peak_mu) } else { (slip, mu) };
            u = nmpc.command(&alike(k, v, s, m, load, held), &rw).torque[0];
        }
        u
    };
    let jump = dry.optimal_slip * 1.3;
    assert_eq!(after(jump, 0.6), 0.0, "a drop read in one period");
    let spike = after(jump, dry.curve.mu(jump));
    assert!(spike > 0.5 * held, "a slip spike with dry's friction released the brake: {spike}");
    let small = after(dry.optimal_slip * 1.1, 0.6);
    assert!(small > 0.5 * held, "a small rise released the brake: {small}");
}
