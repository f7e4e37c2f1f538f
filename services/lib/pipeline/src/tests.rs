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
    // the row's MSD output is the fallback law's (the MSD-NMPC's weight), as a controller row's
    let alpha = ControllerName::MsdNmpc.alpha(&c.controller);
    for i in 0..antiskid_model::WHEELS {
        let e = &fb.estimate;
        assert_eq!(e.eps[i], antiskid_model::signals::msd(alpha, e.slip[i], e.eta[i]), "wheel {i}");
    }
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

/// The structured QP solver against clarabel on the QPs of recorded stops (the default mixed
/// runway, noise-free and with the sensor noise): every problem of every step is solved by
/// both; the solutions agree to 1e-6 of `T_max` per torque step (0.14 N·m) and 1e-5 in the
/// slack (its bound `s ≥ 0` is degenerate whenever no slip row binds, and an interior-point
/// method leaves it at about √μ there), and the active constraints are the same: a row is active where its slack
/// `b − A x` is below 1e-6, inactive where it is above 1e-4 (the data are O(1)); a row between
/// the two in either solution is within the solvers' tolerances of its bound and is not
/// compared (such rows are counted). A guess from each wheel's last active set
/// (`dense::solve_guess`, what the NMPC tries first) is checked against clarabel the same way
/// wherever it verifies.
#[test]
fn the_structured_qp_solver_agrees_with_clarabel_on_recorded_problems() {
    use antiskid_nmpc::dense;
    use antiskid_nmpc::qp::Qp;
    let mut noisy = cfg(ControllerName::MsdNmpc);
    noisy.sensors.noise.enabled = true;
    let (mut problems, mut worst_x, mut max_iter, mut fallbacks, mut weak) = (0usize, 0.0_f64, 0u32, 0u32, 0usize);
    let (mut failed, mut weak_slack, mut sum_iter) = (0usize, 0usize, 0u64);
    // the guess from each wheel's last active set, as the NMPC makes it
    let (mut guesses, mut guessed) = ([[false; dense::MAX_ROWS]; antiskid_model::WHEELS], 0usize);
    for c in [cfg(ControllerName::MsdNmpc), noisy] {
        let mut lp = ClosedLoop::new(&c);
        let mut nmpc = crate::nmpc_of(&c);
        loop {
            let mut stage = None;
            let row = lp.step_observed(&mut |inputs, compute| {
                compute();
                stage = Some((inputs.estimate.step, nmpc.command(inputs.estimate, inputs.runway)));
            });
            let (k, own) = stage.expect("the step ran");
            assert_eq!(own.torque, row.torque_cmd, "the NMPC replayed beside the stage is the stage's");
            fallbacks += own.checked_fallbacks;
            for (w, qp) in nmpc.last_problems().iter().enumerate() {
                problems += 1;
                let reference = Qp::clarabel_reference(qp).expect("clarabel solves the recorded problem");
                if let Some(g) = dense::solve_guess(qp, &guesses[w]) {
                    guessed += 1;
                    for j in 0..qp.n - 1 {
                        let d = (g.x[j] - reference.x[j]).abs();
                        assert!(d < 1e-6, "step {k}, guessed: x[{j}] {} vs clarabel {}", g.x[j], reference.x[j]);
                    }
                    assert!((g.x[qp.n - 1] - reference.x[qp.n - 1]).abs() < 1e-5, "step {k}, guessed slack");
                }
                let mine = match dense::solve_checked(qp) {
                    Ok(sol) => sol,
                    Err(e) => {
                        eprintln!(
                            "step {k}: {e:?} (clarabel's optimality error {:e})",
                            qp.kkt_error(&reference.x, &reference.z)
                        );
                        failed += 1;
                        continue;
                    }
                };
                max_iter = max_iter.max(mine.iterations);
                sum_iter += u64::from(mine.iterations);
                guesses[w] = dense::active_set(&mine, qp.m);
                for j in 0..qp.n {
                    let d = (mine.x[j] - reference.x[j]).abs();
                    if j + 1 < qp.n {
                        worst_x = worst_x.max(d);
                    }
                    let tolerance = if j + 1 == qp.n { 1e-5 } else { 1e-6 };
                    assert!(d < tolerance, "step {k}: x[{j}] {} vs clarabel {}", mine.x[j], reference.x[j]);
                }
                for i in 0..qp.m {
                    let active = |s: &dense::DenseSolution| {
                        if s.s[i] < 1e-6 {
                            Some(true)
                        } else if s.s[i] > 1e-4 {
                            Some(false)
                        } else {
                            None
                        }
                    };
                    let (a, b) = (active(&mine), active(&reference));
                    // the slack's own bound is degenerate whenever no slip row binds (slack and
                    // dual both zero at the optimum): counted apart
                    let is_weak = a.is_none() || b.is_none();
                    if i + 1 == qp.m {
                        weak_slack += usize::from(is_weak);
                    } else {
                        weak += usize::from(is_weak);
                    }
                    assert!(
                        a.is_none() || b.is_none() || a == b,
                        "step {k}, row {i}: s {} z {} vs clarabel s {} z {}",
                        mine.s[i],
                        mine.z[i],
                        reference.s[i],
                        reference.z[i]
                    );
                }
            }
            if row.last {
                break;
            }
        }
    }
    eprintln!(
        "{problems} problems: largest torque-step difference {worst_x:.2e} of T_max, iterations mean {:.1}, most {max_iter}, checked fallbacks {fallbacks}, weakly active rows {weak} (and slack bounds {weak_slack}), failed checks {failed}, verified guesses {guessed}",
        sum_iter as f64 / problems.max(1) as f64
    );
    assert!(problems > 40_000);
    // the structured solver may refuse a problem (clarabel then solves it), but rarely
    assert!(failed * 1000 <= problems, "{failed} of {problems} failed the check");
}

/// A fixed sequence of numbers in [0, 1] from `state` (splitmix64): the tests' random moments.
fn uniform(mut state: u64) -> impl FnMut() -> f64 {
    move || {
        state = state.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = state;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        (z ^ (z >> 31)) as f64 / u64::MAX as f64
    }
}

/// The realtime failure of a busy host, in simulated time: periods the chain never sees (the
/// plant woke a period late and skipped it, or the estimator fell behind), at random, singly
/// and in bursts of up to 10 and 40 periods, a sixth to two fifths of the stop, at 5 ms and at
/// 1 ms. The brake unit holds the last torque and then brakes with its own law; the estimator
/// and the identifier take the gaps for what they are. No wheel locks and the stop stays
/// within 1 % of the undisturbed one. Deterministic (a fixed splitmix64 sequence).
#[test]
fn skipped_periods_at_random_lock_no_wheel() {
    let mut next = uniform(0x9E37_79B9_7F4A_7C15);
    for period in [0.005, 0.001] {
        let mut c = cfg(ControllerName::MsdNmpc);
        c.simulation.control_period_s = period;
        let undisturbed = simulate(&c, c.controller.name, &mut |_| {}).metrics.stop_distance_m;
        for (p_start, burst) in [(0.33, 1u32), (0.06, 10), (0.01, 40), (0.1, 10)] {
            let mut lp = ClosedLoop::new(&c);
            let mut rows = Vec::new();
            let (mut left, mut skipped) = (0u32, 0usize);
            loop {
                if left == 0 && next() < p_start {
                    left = 1 + (next() * f64::from(burst)) as u32;
                }
                let row = if left > 0 {
                    left -= 1;
                    skipped += 1;
                    lp.plant.sense();
                    lp.plant.apply(Delivery::Skipped)
                } else {
                    lp.step()
                };
                let last = row.last;
                rows.push(row);
                if last {
                    break;
                }
            }
            let run = Run::from_rows(&c, rows);
            let share = skipped as f64 / run.rows.len() as f64;
            let m = &run.metrics;
            eprintln!(
                "period {period}, bursts of up to {burst}: {:.1} % skipped, efficiency {:.3} %, stop {:.2} m (undisturbed {undisturbed:.2} m), {} lock events",
                100.0 * share,
                100.0 * m.efficiency,
                m.stop_distance_m,
                m.locked_wheel_events
            );
            assert!(share > 0.15, "the pattern skips {share}");
            assert_eq!(m.locked_wheel_events, 0, "period {period}, bursts {burst}");
            assert!(m.stopped && m.stop_distance_m < 1.01 * undisturbed, "period {period}, bursts {burst}");
        }
    }
}

/// A spike the controller sends just before its commands stop (a realtime 1 ms stop on a busy
/// host: 9.3 kN·m for one period on ice at 27 m/s, then late torques) is neither held nor taken
/// over from at full size: the brake unit caps both at 1.25 × the torque the identified
/// surface's peak friction balances, and no wheel locks. At 1 ms, on each surface of the mixed
/// runway (dry, wet, ice at speed and ice at low speed), spikes of 9.3, 15 and 20 kN·m. (Before
/// the cap 4 of these 12 locked a wheel. At 5 ms the spike's own period can already lock a wheel
/// at low speed on ice, which no brake unit can undo: not asserted.)
#[test]
fn a_torque_spike_before_the_commands_stop_locks_no_wheel() {
    let period = 0.001;
    for t_spike in [2.5, 7.5, 10.9, 20.0] {
        for spike in [9300.0, 15_000.0, 20_000.0] {
            let mut c = cfg(ControllerName::MsdNmpc);
            c.simulation.control_period_s = period;
            let mut lp = ClosedLoop::new(&c);
            while lp.plant.state().t < t_spike {
                lp.step();
            }
            let s = lp.plant.sense();
            let torque = [f64::min(spike, c.brake.max_torque_nm); antiskid_model::WHEELS];
            let cmd = Command { step: s.sample.step, torque_nm: torque, ..Command::default() };
            let mut worst = lp.plant.apply(Delivery::Fresh(cmd)).slip;
            for _ in 0..(0.1 / period) as usize {
                lp.plant.sense();
                let row = lp.plant.apply(Delivery::Late);
                for i in 0..antiskid_model::WHEELS {
                    worst[i] = worst[i].max(row.slip[i]);
                }
            }
            let peak = worst.iter().fold(0.0_f64, |a, &b| a.max(b));
            assert!(peak < 0.5, "period {period}, spike {spike} at {t_spike} s: slip reached {peak}");
        }
    }
}

/// The stress suite's scenarios (`config/scenarios/stress`), by name.
fn stress_scenarios() -> Vec<(String, Config)> {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../../config/scenarios/stress");
    let mut scenarios: Vec<(String, Config)> = std::fs::read_dir(&dir)
        .expect("the stress suite")
        .flatten()
        .map(|e| e.path())
        .filter(|p| p.extension().is_some_and(|x| x == "toml"))
        .map(|p| {
            let text = std::fs::read_to_string(&p).unwrap();
            let c = Config::from_toml_str(&text).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
            (p.file_stem().unwrap().to_string_lossy().into_owned(), c)
        })
        .collect();
    scenarios.sort_by(|a, b| a.0.cmp(&b.0));
    assert!(scenarios.len() >= 30, "{} scenarios", scenarios.len());
    scenarios
}

/// The paper's runways (`config/scenarios/*.toml`: mixed, dry, wet, ice, with and without noise)
/// and the stress suite's, by name.
fn all_scenarios() -> Vec<(String, Config)> {
    let mut all = stress_scenarios();
    for n in ["mixed", "dry", "wet", "ice", "mixed-noise", "dry-noise"] {
        let p = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join(format!("../../../config/scenarios/{n}.toml"));
        all.push((n.to_string(), Config::from_toml_str(&std::fs::read_to_string(p).unwrap()).unwrap()));
    }
    all
}

/// The undisturbed msd-nmpc stop of every scenario of [`all_scenarios`], by name: simulated once
/// (on two threads, by whichever test asks first) for the three tests that compare with it.
fn undisturbed_msd_nmpc(name: &str) -> &'static Run {
    static RUNS: std::sync::OnceLock<Vec<(String, Run)>> = std::sync::OnceLock::new();
    let runs = RUNS.get_or_init(|| {
        on_two_threads(&all_scenarios(), |(n, c)| {
            let mut c = c.clone();
            c.controller.name = ControllerName::MsdNmpc;
            (n.clone(), simulate(&c, ControllerName::MsdNmpc, &mut |_| {}))
        })
    });
    &runs.iter().find(|(n, _)| n == name).unwrap_or_else(|| panic!("no scenario {name}")).1
}

/// `f` on every item, on two threads (the stops are independent), the results in the items'
/// order. Each thread takes the next item not yet taken, so that one long stop does not leave
/// the other thread idle (a split by parity did).
fn on_two_threads<T: Sync, R: Send>(items: &[T], f: impl Fn(&T) -> R + Sync) -> Vec<R> {
    let next = std::sync::atomic::AtomicUsize::new(0);
    let work = || {
        let mut done = Vec::new();
        loop {
            let i = next.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
            let Some(item) = items.get(i) else { return done };
            done.push((i, f(item)));
        }
    };
    let mut out = std::thread::scope(|s| {
        let other = s.spawn(work);
        let mut out = work();
        out.extend(other.join().unwrap());
        out
    });
    out.sort_by_key(|(i, _)| *i);
    out.into_iter().map(|(_, r)| r).collect()
}

/// The brake unit's monitor lane refuses no command of the two NMPCs on any runway the project
/// has: the paper's four with and without noise, and the 38 of the stress suite (grip drops at
/// 5–60 m/s, patchy and split runways, valve lags of 5–30 ms, noise, light and heavy aircraft).
/// (msd-pbm drives wheels deep past the peak on most of them and is refused there: 3 545
/// commands over these stops, 2 on the mixed runway.)
#[test]
fn the_monitor_lane_refuses_no_command_of_the_nmpcs() {
    let all = all_scenarios();
    let cases: Vec<(ControllerName, &(String, Config))> = [ControllerName::MsdNmpc, ControllerName::SlipNmpc]
        .into_iter()
        .flat_map(|n| all.iter().map(move |s| (n, s)))
        .collect();
    let refused: Vec<String> = on_two_threads(&cases, |(name, (sc, c))| {
        let run;
        let run = if *name == ControllerName::MsdNmpc {
            undisturbed_msd_nmpc(sc)
        } else {
            run = simulate(c, *name, &mut |_| {});
            &run
        };
        run.rows
            .iter()
            .filter_map(|r| r.rejected.map(|j| format!("{name:?} on {sc} at {:.3} s: {j:?}", r.t)))
            .collect::<Vec<_>>()
    })
    .into_iter()
    .flatten()
    .collect();
    assert!(cases.len() >= 80, "{} stops", cases.len());
    assert!(refused.is_empty(), "{} refused commands:\n{}", refused.len(), refused.join("\n"));
}

/// Commands forged into the controller's place (what a process that writes the torque segment
/// could make: the actuator's limit, a value far beyond it, a negative or non-finite one, random
/// torques, and a torque that creeps up 5 % a period from the controller's) for 1 s at a seeded
/// random moment of every stop of the paper's runways and the stress suite lock no wheel more
/// often than the undisturbed controller: the monitor lane refuses them and the unit brakes on
/// its own law. One known gap (`KNOWN_GAPS`): at 5 m/s with a 30 ms valve lag, the creeping
/// torque passes the monitor up to 21 % over the peak's torque, and the valve cannot release
/// fast enough: one lock event more than the undisturbed stop (an allowance that reckons with
/// the valve's release time refuses the NMPCs' own start of a lagged stop).
///
/// Each forged run ends 2 s after its forgery (or where the stop ends), and the undisturbed stop's
/// lock events are counted over the same steps: a lock the forgery causes shows while it lasts or
/// within the valve's release time after it (30 ms at most here), and the steps before it are the
/// undisturbed stop's own. Simulating every stop to its end spent half of this test's time on
/// the steps before the forgery and most of the rest on a stop the forgery no longer touched.
#[test]
fn forged_commands_lock_no_wheel() {
    #[derive(Clone, Copy, Debug)]
    enum Forgery {
        Limit,
        Huge,
        Negative,
        NotFinite,
        Random,
        Creep,
    }
    let all = all_scenarios();
    let forgeries =
        [Forgery::Limit, Forgery::Huge, Forgery::Negative, Forgery::NotFinite, Forgery::Random, Forgery::Creep];
    let cases: Vec<(usize, Forgery)> = (0..all.len())
        .flat_map(|i| forgeries.iter().map(move |f| (i, *f)))
        .filter(|(i, f)| (i + *f as usize).is_multiple_of(2))
        .collect();
    let failures: Vec<String> = on_two_threads(&cases, |&(i, forgery)| {
        let (name, c) = &all[i];
        let undisturbed = undisturbed_msd_nmpc(name);
        let last = undisturbed.rows.len() as u64 - 1;
        let mut next = uniform((i as u64 + 1).wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ forgery as u64);
        let period = (1.0 / c.simulation.control_period_s) as u64;
        let from = (next() * last.saturating_sub(period / 2) as f64) as u64;
        let end = from + 3 * period;
        let mut c = c.clone();
        c.controller.name = ControllerName::MsdNmpc;
        let mut lp = ClosedLoop::new(&c);
        let mut rows = Vec::new();
        let mut refused = 0;
        let mut creep = 0.0;
        loop {
            let k = lp.plant.state().step;
            let row = if (from..from + period).contains(&k) {
                let sensed = lp.plant.sense();
                let e = lp.estimator.update(k, Some(&sensed.sample));
                let r = lp.identifier.update(k, Some(&e));
                let mut cmd = lp.controller.command(k, Some(&e), Some(&r), Some(&sensed.truth));
                let t_max = c.brake.max_torque_nm;
                creep = if k == from { cmd.torque_nm[0] } else { creep * 1.05 };
                let forged = match forgery {
                    Forgery::Limit => t_max,
                    Forgery::Huge => 1e12,
                    Forgery::Negative => -5e3,
                    Forgery::NotFinite => f64::NAN,
                    Forgery::Random => next() * t_max,
                    Forgery::Creep => creep.min(t_max),
                };
                cmd.torque_nm = [forged; antiskid_model::WHEELS];
                let row = lp.plant.apply(Delivery::Fresh(cmd));
                refused += usize::from(row.rejected.is_some());
                row
            } else {
                lp.step()
            };
            rows.push(row);
            if row.last || k + 1 >= end {
                break;
            }
        }
        let ended = rows.last().is_some_and(|r| r.last);
        let same_steps = undisturbed.rows[..rows.len().min(undisturbed.rows.len())].to_vec();
        let allowed = Run::from_rows(&c, same_steps).metrics.locked_wheel_events_per_wheel;
        let m = Run::from_rows(&c, rows).metrics;
        let worse = (0..antiskid_model::WHEELS).any(|w| m.locked_wheel_events_per_wheel[w] > allowed[w]);
        let at = from as f64 * c.simulation.control_period_s;
        (worse || (ended && !m.stopped) || refused == 0).then(|| {
            format!(
                "{name}, {forgery:?} from {at:.3} s: locks {:?} vs {allowed:?}, stopped {}, {refused} refused",
                m.locked_wheel_events_per_wheel, m.stopped
            )
        })
    })
    .into_iter()
    .flatten()
    .collect();
    // the known gap by scenario and forgery: its moment is a share of the undisturbed stop, which
    // moves by a sample when the controller changes (24.910 s, then 24.915 s)
    const KNOWN_GAPS: [&str; 1] = ["lag-30ms, Creep from "];
    assert!(cases.len() >= 120, "{} stops", cases.len());
    let new: Vec<&String> = failures.iter().filter(|f| !KNOWN_GAPS.iter().any(|g| f.starts_with(g))).collect();
    eprintln!("forged stops that lock a wheel more often, known: {failures:?}");
    assert!(new.is_empty(), "{} of {} stops:\n{new:?}", new.len(), cases.len());
}

/// The brake unit's law, which brakes when fresh commands stop coming (a stage killed, hung or
/// exhausted), locks no wheel the controller itself would not have locked: on every scenario of
/// the stress suite (`config/scenarios/stress`: grip drops at 5–60 m/s, patchy runways, split
/// runways, valve lags of 5–30 ms, noise, light and heavy aircraft, 5–100 m/s), taking over
/// at the first step (it brakes the whole stop), around surface changes (the commands stop one
/// or two periods before a change, at it, or a period after it: the held torque meets the new
/// grip) and at a seeded random moment, each wheel has at most the lock events of the
/// undisturbed MSD-NMPC stop (whose locks no reference avoids: `docs/campaign/stress.json`).
/// The former law, the tuned MSD-PBM (`services.fallback_law = "msd-pbm"`), fails this on most
/// of these runways (measured in `fallback_stops`' figures, BENCHMARKS.md).
#[test]
fn the_brake_units_law_locks_no_wheel_the_controller_does_not() {
    let (stops, failures) = fallback_stops(antiskid_config::FallbackLaw::MsdNmpc);
    assert!(stops >= 100, "{stops} stops");
    assert!(
        failures.is_empty(),
        "{} of {stops} stops locked more wheels than the controller:\n{}",
        failures.len(),
        failures.join("\n")
    );
}

/// The stops of [`the_brake_units_law_locks_no_wheel_the_controller_does_not`] with `law`: how
/// many, and those that locked a wheel more often than the undisturbed controller.
fn fallback_stops(law: antiskid_config::FallbackLaw) -> (usize, Vec<String>) {
    let scenarios = stress_scenarios();
    let check = |(name, c): &(String, Config), seed: u64| -> (usize, Vec<String>) {
        let mut c = c.clone();
        c.controller.name = ControllerName::MsdNmpc;
        // the undisturbed stop does not use the law: the one all tests share (the default law)
        let shared = c.services.fallback_law == law;
        c.services.fallback_law = law;
        let own;
        let undisturbed = if shared {
            undisturbed_msd_nmpc(name)
        } else {
            own = simulate(&c, c.controller.name, &mut |_| {});
            &own
        };
        let allowed = undisturbed.metrics.locked_wheel_events_per_wheel;
        let last = undisturbed.rows.len() as u64 - 1;
        let mut next = uniform(seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ 0xD1B5_4A32_D192_ED03);
        // the steps at which a wheel's surface changes; two of them, at random
        let changes: Vec<u64> = undisturbed
            .rows
            .windows(2)
            .filter(|w| w[0].wheel_surface != w[1].wheel_surface)
            .map(|w| w[1].step)
            .collect();
        let mut from = vec![0, (next() * 0.8 * last as f64) as u64];
        for _ in 0..changes.len().min(2) {
            let k = changes[(next() * changes.len() as f64) as usize % changes.len()];
            from.push((k + 1).saturating_sub((next() * 4.0) as u64));
        }
        let mut failures = Vec::new();
        for &from in &from {
            let mut lp = ClosedLoop::new(&c);
            let mut rows = Vec::new();
            loop {
                let row = if lp.plant.state().step < from {
                    lp.step()
                } else {
                    lp.plant.sense();
                    lp.plant.apply(Delivery::Down)
                };
                rows.push(row);
                if row.last {
                    break;
                }
            }
            let run = Run::from_rows(&c, rows);
            let m = &run.metrics;
            let worse = (0..antiskid_model::WHEELS).any(|i| m.locked_wheel_events_per_wheel[i] > allowed[i]);
            let at = from as f64 * c.simulation.control_period_s;
            eprintln!(
                "{name}: {law:?} from {at:.3} s: efficiency {:.2} % (undisturbed {:.2} %), locks {:?} (undisturbed {allowed:?})",
                100.0 * m.efficiency,
                100.0 * undisturbed.metrics.efficiency,
                m.locked_wheel_events_per_wheel
            );
            if worse || !m.stopped {
                failures
                    .push(format!("{name} from {at:.3} s: locks {:?} vs {allowed:?}", m.locked_wheel_events_per_wheel));
            }
        }
        (from.len(), failures)
    };
    let seeded: Vec<(u64, &(String, Config))> = scenarios.iter().enumerate().map(|(i, sc)| (i as u64, sc)).collect();
    let all = on_two_threads(&seeded, |&(seed, sc)| check(sc, seed));
    (all.iter().map(|a| a.0).sum(), all.into_iter().flat_map(|a| a.1).collect())
}
