//! Closed-loop stops with the paper's controllers on the mixed runway (single process,
//! simulated time, deterministic): no locked wheel, and the stop close to the oracle's.

use antiskid_config::{Config, ControllerName};
use antiskid_pipeline::simulate;

fn run(controller: ControllerName, ideal: bool) -> antiskid_model::metrics::Metrics {
    let mut cfg = Config::embedded_default();
    cfg.controller.ideal_identification = ideal;
    simulate(&cfg, controller, &mut |_| {}).metrics
}

#[test]
fn nmpc_controllers_stop_on_the_mixed_runway_without_locking_near_the_oracle() {
    let oracle = run(ControllerName::Oracle, false);
    for (controller, ideal) in
        [(ControllerName::MsdNmpc, false), (ControllerName::SlipNmpc, false), (ControllerName::SlipNmpc, true)]
    {
        let m = run(controller, ideal);
        let ratio = m.stop_distance_m / oracle.stop_distance_m;
        println!(
            "{} ({}): efficiency {:.2} %, stop {:.2} m, ratio {ratio:.4}, identification {:.2} %",
            controller.as_str(),
            if ideal { "ideal" } else { "identified" },
            m.efficiency * 100.0,
            m.stop_distance_m,
            m.identification_accuracy * 100.0
        );
        assert!(m.stopped);
        assert_eq!(m.locked_wheel_events, 0, "{}", controller.as_str());
        assert!(m.efficiency > 0.9734, "{}: below the paper's 97.34 %: {}", controller.as_str(), m.efficiency);
        assert!(ratio < 1.01, "{}: stop ratio {ratio}", controller.as_str());
        if !ideal {
            assert!(m.identification_accuracy > 0.95, "identification {}", m.identification_accuracy);
            for c in &m.surface_changes {
                // the identifier's goal: a lag no longer than its window T + 50 ms
                let bound = Config::embedded_default().identifier.window_s + 0.05;
                assert!(c.identification_lag_s.is_some_and(|l| l <= bound + 1e-9), "{c:?}");
            }
        }
    }
}

/// The tuned MSD-PBM baseline stops without locking a wheel, below the NMPC (the paper's
/// ranking) and above the paper's 95.61 %.
#[test]
fn msd_pbm_stops_without_locking_below_the_nmpc() {
    let pbm = run(ControllerName::MsdPbm, false);
    let nmpc = run(ControllerName::MsdNmpc, false);
    println!("msd-pbm: efficiency {:.2} %, stop {:.2} m", pbm.efficiency * 100.0, pbm.stop_distance_m);
    assert!(pbm.stopped);
    assert_eq!(pbm.locked_wheel_events, 0);
    assert!(pbm.efficiency > 0.9561, "{}", pbm.efficiency);
    assert!(pbm.efficiency < nmpc.efficiency && pbm.stop_distance_m > nmpc.stop_distance_m);
}

/// The causal reference lies between the clairvoyant oracle and every real controller: it
/// stops no shorter than the oracle (it learns each change a period later) and no longer than
/// the NMPC, on the mixed runway.
#[test]
fn the_causal_reference_lies_between_the_oracle_and_the_nmpc() {
    let oracle = run(ControllerName::Oracle, false);
    let causal = run(ControllerName::OracleCausal, false);
    let nmpc = run(ControllerName::MsdNmpc, false);
    println!(
        "stop: oracle {:.3} m, causal {:.3} m, msd-nmpc {:.3} m",
        oracle.stop_distance_m, causal.stop_distance_m, nmpc.stop_distance_m
    );
    assert!(causal.stopped && causal.locked_wheel_events == 0);
    assert!(causal.stop_distance_m >= oracle.stop_distance_m, "the causal reference beat the clairvoyant oracle");
    assert!(causal.stop_distance_m <= nmpc.stop_distance_m);
    assert!(causal.efficiency <= oracle.efficiency && causal.efficiency >= nmpc.efficiency);
}

/// Sudden drops of grip at low speed (the stress suite's scenarios): msd-nmpc locks no wheel
/// more often than the causal reference (one short lock per wheel is unavoidable there at 5 ms),
/// and from the second sample after the change, while a wheel is past the new surface's peak
/// (where any torque above what the tyre carries deepens the slip), it never commands more than
/// the new surface can carry (`r μ_max N`, 2 % over for the wheel's own inertia). Below the
/// peak a torque a few percent over builds the slip up to the optimum, as it should.
#[test]
fn after_a_sudden_drop_of_grip_no_avoidable_lock_and_no_torque_above_capacity() {
    let scenarios = [
        include_str!("../config/scenarios/stress/drop-dry-ice-5.toml"),
        include_str!("../config/scenarios/stress/drop-dry-wet-10.toml"),
        include_str!("../config/scenarios/stress/drop-wet-ice-5.toml"),
        include_str!("../config/scenarios/stress/drop-dry-ice-20.toml"),
    ];
    for text in scenarios {
        let cfg = Config::from_toml_str(text).unwrap();
        let nmpc = simulate(&cfg, ControllerName::MsdNmpc, &mut |_| {});
        let causal = simulate(&cfg, ControllerName::OracleCausal, &mut |_| {}).metrics;
        let m = &nmpc.metrics;
        println!(
            "{}: locks {} (causal {}), efficiency {:.2} % (causal {:.2} %)",
            cfg.scenario,
            m.locked_wheel_events,
            causal.locked_wheel_events,
            m.efficiency * 100.0,
            causal.efficiency * 100.0
        );
        assert!(m.stopped);
        assert!(m.locked_wheel_events <= causal.locked_wheel_events, "{}", cfg.scenario);
        let change = m.surface_changes[0].t_s;
        let setup = cfg.plant_setup();
        let r = setup.aircraft.wheel_radius_m;
        for row in nmpc.rows.iter().filter(|row| row.t >= change + 2.0 * cfg.simulation.control_period_s - 1e-9) {
            for i in (0..4).filter(|&i| row.slip[i] > row.optimal_slip[i]) {
                let capacity = r * setup.runway.surfaces[row.wheel_surface[i]].peak_mu * row.load_wheel;
                assert!(
                    row.torque_cmd[i] <= 1.02 * capacity,
                    "{} at t = {:.3} s: wheel {i} commanded {:.0} N·m, capacity {:.0}",
                    cfg.scenario,
                    row.t,
                    row.torque_cmd[i],
                    capacity
                );
            }
        }
    }
}

/// Split-μ runways (the stress suite's): each wheel is identified and controlled on the surface
/// under it. msd-nmpc locks no wheel, every wheel brakes at over 99 % efficiency, the stop is
/// within 0.5 pp of the causal reference's efficiency, the identifier's verdict under each wheel
/// is the true surface on at least 98 % of the samples, and the yaw moment is the physical one
/// of the split (the causal reference's, within 2 %).
#[test]
fn on_split_runways_each_wheel_is_identified_and_braked_on_its_own_surface() {
    let scenarios = [
        include_str!("../config/scenarios/stress/split-whole.toml"),
        include_str!("../config/scenarios/stress/split-one-wheel.toml"),
    ];
    for text in scenarios {
        let cfg = Config::from_toml_str(text).unwrap();
        let nmpc = simulate(&cfg, ControllerName::MsdNmpc, &mut |_| {});
        let causal = simulate(&cfg, ControllerName::OracleCausal, &mut |_| {}).metrics;
        let m = &nmpc.metrics;
        let rows = &nmpc.rows;
        let right = (0..4)
            .map(|i| rows.iter().filter(|r| r.runway.wheels[i].surface == r.wheel_surface[i]).count() as f64)
            .fold(f64::INFINITY, f64::min)
            / rows.len() as f64;
        println!(
            "{}: efficiency {:.2} % (causal {:.2} %), per wheel {:?}, locks {}, identified per wheel {:.2} %, yaw peak {:.1} kN·m (causal {:.1})",
            cfg.scenario,
            m.efficiency * 100.0,
            causal.efficiency * 100.0,
            m.efficiency_per_wheel,
            m.locked_wheel_events,
            right * 100.0,
            m.yaw_moment_peak_nm / 1000.0,
            causal.yaw_moment_peak_nm / 1000.0
        );
        assert!(
            m.stopped
                && rows
                    .iter()
                    .any(|r| r.wheel_surface[0] != r.wheel_surface[3] || r.wheel_surface[0] != r.wheel_surface[1])
        );
        assert_eq!(m.locked_wheel_events, 0, "{}", cfg.scenario);
        assert!(m.efficiency_per_wheel.iter().all(|&e| e > 0.99), "{}: {:?}", cfg.scenario, m.efficiency_per_wheel);
        assert!(m.efficiency >= causal.efficiency - 0.005, "{}", cfg.scenario);
        assert!(right >= 0.98, "{}: {right}", cfg.scenario);
        assert!(causal.yaw_moment_peak_nm > 10_000.0, "{}: a split brakes unevenly", cfg.scenario);
        assert!((m.yaw_moment_peak_nm / causal.yaw_moment_peak_nm - 1.0).abs() < 0.02, "{}", cfg.scenario);
    }
}

/// MSD-PBM, the paper's baseline (and `services.fallback_law = "msd-pbm"`), locks no wheel on the
/// paper's four runways with the default measurement noise (seeds not used in its tuning or in
/// the figures of its docs); near the stop its torque is capped at the tyre's capacity.
#[test]
fn msd_pbm_locks_no_wheel_on_the_paper_runways_with_noise() {
    for seed in [101, 202, 303] {
        for surface in [None, Some("dry"), Some("wet"), Some("ice")] {
            let m = noisy_stop(ControllerName::MsdPbm, seed, surface, None);
            let name = surface.unwrap_or("mixed");
            println!("msd-pbm {name}, seed {seed}: {:.2} %, {} locks", m.efficiency * 100.0, m.locked_wheel_events);
            assert!(m.stopped, "{name}, seed {seed}");
            assert_eq!(m.locked_wheel_events, 0, "{name}, seed {seed}");
        }
    }
}

/// One stop with the default measurement noise, seed `seed`: the embedded default (the mixed
/// runway from 72 m/s), or one `surface` for the whole stop, from `v0` if given.
fn noisy_stop(
    controller: ControllerName,
    seed: u64,
    surface: Option<&str>,
    v0: Option<f64>,
) -> antiskid_model::metrics::Metrics {
    let mut cfg = Config::embedded_default();
    cfg.sensors.noise.enabled = true;
    cfg.sensors.noise.seed = seed;
    if let Some(s) = surface {
        cfg.runway.segments = vec![antiskid_config::SegmentConfig::uniform(s, None)];
    }
    if let Some(v) = v0 {
        cfg.simulation.initial_speed_mps = v;
    }
    simulate(&cfg, controller, &mut |_| {}).metrics
}

/// Short noisy stops from 10 m/s (the start, where the identifier still assumes ice, and the
/// low-speed cap): msd-nmpc locks no wheel on dry, wet or ice. Seeds 4, 5 and 9 locked wheels
/// on wet with earlier designs (a one-sample rise at the start, the cap only below 5 m/s).
#[test]
fn short_noisy_stops_lock_no_wheel() {
    for seed in [4, 5, 9, 31] {
        for surface in ["dry", "wet", "ice"] {
            let m = noisy_stop(ControllerName::MsdNmpc, seed, Some(surface), Some(10.0));
            println!(
                "msd-nmpc {surface} from 10 m/s, seed {seed}: {:.2} %, {} locks",
                m.efficiency * 100.0,
                m.locked_wheel_events
            );
            assert!(m.stopped, "{surface}, seed {seed}");
            assert_eq!(m.locked_wheel_events, 0, "{surface}, seed {seed}");
        }
    }
}

/// Noise on split and patchy runways, seeds the design was not tuned on: a split runway (ice
/// under the left gear, wet under the right, mid-stop) locks no wheel; dry/ice patches of 0.2 s
/// lock a wheel only where the causal reference (noise-free) does, with at most one event per
/// wheel more (the dry → ice change at about 21 m/s is at the edge of unavoidable: with noise a
/// slip a few thousandths higher tips it over; seed 4 of the stress seeds). Before the low-speed
/// cap used the load at the identified peak, these patches had 14–27 extra events below
/// 2.5 m/s (seeds 1–3).
#[test]
fn noisy_split_and_patchy_runways_lock_no_wheel_beyond_the_reference() {
    for seed in [41, 42] {
        let mut cfg = Config::from_toml_str(include_str!("../config/scenarios/stress/split-noise.toml")).unwrap();
        cfg.sensors.noise.seed = seed;
        let m = simulate(&cfg, ControllerName::MsdNmpc, &mut |_| {}).metrics;
        println!("split, seed {seed}: {:.2} %, {} locks", m.efficiency * 100.0, m.locked_wheel_events);
        assert!(m.stopped, "split, seed {seed}");
        assert_eq!(m.locked_wheel_events, 0, "split, seed {seed}");

        let mut cfg = Config::from_toml_str(include_str!("../config/scenarios/stress/patchy-0.2s.toml")).unwrap();
        let reference = simulate(&cfg, ControllerName::OracleCausal, &mut |_| {}).metrics;
        cfg.sensors.noise.enabled = true;
        cfg.sensors.noise.seed = seed;
        let m = simulate(&cfg, ControllerName::MsdNmpc, &mut |_| {}).metrics;
        println!(
            "patches, seed {seed}: {:.2} %, {} locks (reference {})",
            m.efficiency * 100.0,
            m.locked_wheel_events,
            reference.locked_wheel_events
        );
        assert!(m.stopped, "patches, seed {seed}");
        assert!(
            m.locked_wheel_events <= reference.locked_wheel_events + 4,
            "patches, seed {seed}: {} lock events, reference {}",
            m.locked_wheel_events,
            reference.locked_wheel_events
        );
    }
}

/// A dry stop from 40 m/s with the paper's noise model (`sensors.noise.model = "estimate"`) as
/// `noise` sets it.
fn estimate_noise_stop(controller: ControllerName, noise: &str, feedback: bool, ideal: bool) -> antiskid_pipeline::Run {
    let text = format!(
        "[simulation]\ninitial_speed_mps = 40.0\n[[runway.segments]]\nsurface = \"dry\"\n\
         [controller]\nideal_identification = {ideal}\n[controller.nmpc.feedback]\nenabled = {feedback}\n\
         [sensors.noise]\nmodel = \"estimate\"\n{noise}\n"
    );
    let cfg = Config::from_toml_str(&text).expect("valid config");
    simulate(&cfg, controller, &mut |_| {})
}

/// With the paper's noise model off, or on at level 0 without a bias, every row is the noise-free
/// stop's (the injection adds exactly nothing), and the output feedback on an exact estimate
/// changes the stop by less than 0.05 pp.
#[test]
fn the_estimate_noise_model_at_zero_changes_no_row() {
    let reference = estimate_noise_stop(ControllerName::MsdNmpc, "enabled = false", false, false);
    let zero = estimate_noise_stop(ControllerName::MsdNmpc, "enabled = true\nlevel = 0.0", false, false);
    assert_eq!(reference.rows.len(), zero.rows.len());
    for (a, b) in reference.rows.iter().zip(&zero.rows) {
        assert_eq!(a, b, "step {}", a.step);
    }
    let fb = estimate_noise_stop(ControllerName::MsdNmpc, "enabled = false", true, false);
    assert_eq!(fb.metrics.locked_wheel_events, 0);
    assert!((fb.metrics.efficiency - reference.metrics.efficiency).abs() < 5e-4, "{:?}", fb.metrics.efficiency);
}

/// A constant slip-estimate error of +0.02 (the estimate reads high: the controller holds the
/// wheel short of the peak) is removed by msd-nmpc's output feedback: the measured deceleration
/// says where the slip really is (`antiskid_nmpc::feedback`). The true slip is averaged above
/// 10 m/s after the first 0.25 s; the surface is told (ideal identification), so only the
/// controller's use of the estimate is tested.
#[test]
fn output_feedback_removes_a_slip_bias() {
    let mean_slip = |run: &antiskid_pipeline::Run| {
        let s: Vec<f64> = run.rows.iter().filter(|r| r.t > 0.25 && r.v > 10.0).flat_map(|r| r.slip).collect();
        s.iter().sum::<f64>() / s.len() as f64
    };
    let bias = "enabled = true\nlevel = 0.0\nslip_bias = 0.02";
    let without = estimate_noise_stop(ControllerName::MsdNmpc, bias, false, true);
    let with = estimate_noise_stop(ControllerName::MsdNmpc, bias, true, true);
    let optimum = with.rows[10].optimal_slip[0];
    let (a, b) = (mean_slip(&without), mean_slip(&with));
    println!(
        "optimum {optimum:.4}: without feedback slip {a:.4}, efficiency {:.4}; with {b:.4}, {:.4}",
        without.metrics.efficiency, with.metrics.efficiency
    );
    assert!(a < optimum - 0.012, "without feedback the bias shows: {a}");
    assert!((b - optimum).abs() < 0.003, "with feedback the slip is at the optimum: {b}");
    assert!(with.metrics.efficiency > without.metrics.efficiency + 0.02);
    assert_eq!(with.metrics.locked_wheel_events, 0);
}

/// A causal reference written apart from `oracle-causal` (`services/lib/reference`), to check it:
/// the same knowledge (the true state, each wheel's surface of the sample before, at the start the
/// initial one) and the same goal (each wheel's slip on its surface's optimum at the next sample),
/// but its own model and solver: the wheel equation `J ω̇ = r μ(λ) N − T` alone, with the load
/// and the aircraft's deceleration frozen over the period at their values with every wheel at its
/// peak, integrated in 100 linearly implicit sub-steps (the valve lag as a first-order response
/// from the applied torque), the torque found by bisection. Returns the stop's metrics.
fn independent_causal_stop(cfg: &Config) -> antiskid_model::metrics::Metrics {
    use antiskid_pipeline::{Command, Delivery, PlantStage, Run};
    let setup = cfg.plant_setup();
    let surfaces = cfg.surfaces();
    let p = cfg.aircraft;
    let (dt, lag, tmax) =
        (cfg.simulation.control_period_s, cfg.brake.actuator_time_constant_s, cfg.brake.max_torque_nm);
    let (r, j) = (p.wheel_radius_m, p.wheel_inertia_kgm2);
    // the periods of a release that the goal looks along (module docs of the reference)
    let tail = if lag > 0.0 { (3.0 * lag / dt).ceil() as u32 } else { 0 };
    let mut known = [cfg.initial_surface_index(); 4];
    let mut plant = PlantStage::new(cfg);
    let mut rows = Vec::new();
    loop {
        let sensed = plant.sense();
        let s = sensed.truth;
        let believed = known;
        known = setup.wheel_surfaces(&s);
        let peak = believed.iter().map(|&k| surfaces[k].peak_mu).sum::<f64>() / 4.0;
        let load = antiskid_model::dynamics::loads(&p, s.v, peak).wheel;
        let decel = antiskid_model::dynamics::deceleration_at(&p, s.v, peak);
        let torque = std::array::from_fn(|i| {
            let curve = &surfaces[believed[i]].curve;
            let target = surfaces[believed[i]].optimal_slip;
            // how far the slip ends above the goal (`> 0`: too much torque); with a valve lag
            // also how far it rises over 3 τ after the brake is released at the next sample
            // (coarser sub-steps), beyond 1.1 times the optimum
            let excess = |u: f64| {
                let mut omega = s.omega[i];
                let mut applied = s.torque[i];
                let mut worst = f64::NEG_INFINITY;
                let mut t = 0.0;
                for period in 0..=tail {
                    let (n, command) = if period == 0 { (100_u32, u) } else { (10, 0.0) };
                    let h = dt / f64::from(n);
                    let start = applied;
                    for k in 0..n {
                        let tk = (f64::from(k) + 0.5) * h;
                        let v = (s.v - decel * (t + tk)).max(0.1);
                        let torque = if lag > 0.0 { command + (start - command) * (-tk / lag).exp() } else { command };
                        let (mu, dmu) = curve.mu_and_slope(1.0 - omega * r / v);
                        let f = (r * mu * load - torque) / j;
                        let df = -r * r * load * dmu / (j * v);
                        omega = (omega + h * f / (1.0 - h * df).max(1.0)).max(0.0);
                    }
                    t += dt;
                    applied = if lag > 0.0 { command + (start - command) * (-dt / lag).exp() } else { command };
                    let slip = 1.0 - omega * r / (s.v - decel * t).max(0.1);
                    worst = if period == 0 { slip - target } else { worst.max(slip - 1.1 * target) };
                }
                worst
            };
            let (mut lo, mut hi) = (0.0, tmax);
            if excess(hi) <= 0.0 {
                return hi;
            }
            if excess(lo) >= 0.0 {
                return lo;
            }
            for _ in 0..50 {
                let mid = 0.5 * (lo + hi);
                if excess(mid) < 0.0 { lo = mid } else { hi = mid }
            }
            0.5 * (lo + hi)
        });
        let command = Command { step: sensed.sample.step, torque_nm: torque, ..Command::default() };
        let row = plant.apply(Delivery::Fresh(command));
        rows.push(row);
        if row.last {
            break;
        }
    }
    Run::from_rows(cfg, rows).metrics
}

/// `oracle-causal`, which every avoidable-lock figure rests on, checked against the independent
/// causal reference above at every speed down to the stop speed: on uniform runways of dry, wet,
/// ice, an early-peak curve (0.9 at slip 0.06) and a late-peak one (0.97 at slip 0.34) from 2 to
/// 40 m/s, and on grip drops at 2.5 m/s, without a valve lag and (dry, ice, early; the drops)
/// with one of 20 ms, it locks no more wheels than the independent one and brakes no less
/// efficiently (within 0.1 pp: the early-peak curve from 2 m/s is 0.05 pp below), and on the
/// uniform runways it never holds a wheel more than 0.005 above the optimal slip (no overshoot
/// at low speed; with the lag, above 1.1 times it, the margin a release may use).
#[test]
fn the_causal_reference_is_no_worse_than_an_independent_one_at_any_speed() {
    let curves = "[surfaces.early]\ntheta1 = 0.9\ntheta2 = 1.9\ntheta3 = 18.0\n\
                  [surfaces.late]\ntheta1 = 0.9738\ntheta2 = 1.2729\ntheta3 = 8.4768\n";
    let mut cases = Vec::new();
    for surface in ["dry", "wet", "ice", "early", "late"] {
        for v0 in [2.0, 3.0, 5.0, 10.0, 40.0] {
            let runway = format!("[[runway.segments]]\nsurface = \"{surface}\"\n");
            cases.push((format!("{surface} from {v0} m/s"), v0, runway.clone(), 0.0, true));
            if ["dry", "ice", "early"].contains(&surface) && [3.0, 10.0].contains(&v0) {
                cases.push((format!("{surface} from {v0} m/s, lag 20 ms"), v0, runway, 0.02, true));
            }
        }
    }
    for (from, to) in [("dry", "ice"), ("dry", "wet"), ("wet", "ice")] {
        let runway = format!(
            "[[runway.segments]]\nsurface = \"{from}\"\nend_s = 0.1\n[[runway.segments]]\nsurface = \"{to}\"\n"
        );
        cases.push((format!("{from} -> {to} at 2.5 m/s"), 3.0, runway.clone(), 0.0, false));
        cases.push((format!("{from} -> {to} at 2.5 m/s, lag 20 ms"), 3.0, runway, 0.02, false));
    }
    for (name, v0, runway, lag, uniform) in cases {
        let cfg = Config::from_toml_str(&format!(
            "[simulation]\ninitial_speed_mps = {v0:?}\n[brake]\nactuator_time_constant_s = {lag:?}\n{curves}{runway}"
        ))
        .unwrap();
        let run = simulate(&cfg, ControllerName::OracleCausal, &mut |_| {});
        let (causal, independent) = (&run.metrics, independent_causal_stop(&cfg));
        println!(
            "{name}: oracle-causal {:.4} % ({} locks), independent {:.4} % ({} locks)",
            causal.efficiency * 100.0,
            causal.locked_wheel_events,
            independent.efficiency * 100.0,
            independent.locked_wheel_events
        );
        assert!(causal.stopped && independent.stopped, "{name}");
        assert!(causal.locked_wheel_events <= independent.locked_wheel_events, "{name}: locks");
        assert!(causal.efficiency >= independent.efficiency - 1e-3, "{name}: efficiency");
        if uniform {
            // from the third sample on (the first plans on the initial surface, ice); with a
            // lag a release may carry the slip to 1.1 times the optimum, by design
            let allowed = if lag > 0.0 { 1.1 } else { 1.0 };
            let worst = run
                .rows
                .iter()
                .skip(2)
                .flat_map(|r| (0..4).map(move |i| r.slip[i] - allowed * r.optimal_slip[i]))
                .fold(f64::MIN, f64::max);
            assert!(worst <= 0.005, "{name}: a wheel {worst} above its optimal slip");
        }
    }
}
