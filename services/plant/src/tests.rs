use super::*;
use crate::sensors::{NoiseConfig, Sensors};
use antiskid_model::Pacejka;

fn setup(runway: Runway) -> PlantSetup {
    PlantSetup::paper(runway, 72.0)
}

fn dry() -> Runway {
    Runway::uniform(antiskid_model::Surface::paper_set(), 0)
}

fn wet() -> Runway {
    Runway::uniform(antiskid_model::Surface::paper_set(), 1)
}

/// Brake with `torque` until 1 m/s or `max_steps`; returns the plant.
fn brake_constant(setup: PlantSetup, torque: f64, max_steps: usize) -> Plant {
    let mut plant = Plant::new(setup);
    for _ in 0..max_steps {
        if plant.state().v <= 1.0 {
            break;
        }
        plant.step(&[torque; WHEELS]).expect("the period integrates");
        let s = plant.state();
        assert!(s.v.is_finite() && s.x.is_finite());
        assert!(s.omega.iter().all(|w| w.is_finite() && *w >= 0.0), "{s:?}");
    }
    plant
}

/// Kinetic energy lost equals the work of tyre slip, brakes, nose rolling friction and drag.
#[test]
fn energy_balance_over_a_whole_stop() {
    // 5 kN·m on dry stays below the friction peak; 6 kN·m on wet locks the wheels
    for (runway, torque) in [(dry(), 5000.0), (wet(), 6000.0)] {
        let s = setup(runway);
        let ke0 = PlantState::initial(&s.aircraft, 72.0).kinetic_energy(&s.aircraft);
        let plant = brake_constant(s.clone(), torque, 20_000);
        let st = plant.state();
        assert!(st.v <= 1.0, "did not stop: {st:?}");
        let lost = ke0 - st.kinetic_energy(&s.aircraft);
        let ledger = st.energy.net_dissipated_j();
        let rel = (lost - ledger).abs() / ke0;
        assert!(rel < 1e-5, "torque {torque}: KE lost {lost}, ledger {ledger}, relative error {rel:e}");
        assert!(st.energy.drag_j > 0.0 && st.energy.nose_rolling_j > 0.0 && st.energy.tyre_slip_j > 0.0);
    }
}

/// Tmax on a free-rolling wheel locks it inside one period (notes: about 3 ms); it stays at
/// zero speed while the brake holds it and is released when the torque goes.
#[test]
fn tmax_locks_a_wheel_within_one_period_and_release_spins_it_up() {
    let mut plant = Plant::new(setup(dry()));
    plant.step(&[138_000.0, 0.0, 0.0, 0.0]).expect("the period integrates");
    let s = *plant.state();
    assert_eq!(s.omega[0], 0.0);
    assert!(s.locked[0]);
    assert!(s.omega[1] > 0.0 && !s.locked[1]);
    for _ in 0..5 {
        plant.step(&[138_000.0, 0.0, 0.0, 0.0]).expect("the period integrates");
        assert_eq!(plant.state().omega[0], 0.0);
    }
    for _ in 0..20 {
        plant.step(&[0.0; WHEELS]).expect("the period integrates");
    }
    let s = plant.state();
    let lam = antiskid_model::dynamics::slip(s.v, s.omega[0], 0.4);
    assert!(lam.abs() < 1e-3, "released wheel slip {lam}");
}

/// With no brake torque the wheel is decelerated only by its tyre, as drag and nose rolling
/// friction slow the aircraft: `μ = J v̇ / (r² N)` (slightly negative) and `λ = μ / μ'(0)`.
#[test]
fn no_torque_means_only_the_slip_that_decelerates_the_wheel() {
    let plant = brake_constant(setup(dry()), 0.0, 200);
    let t = plant.truth();
    let p = AircraftParams::default();
    let mu = p.wheel_inertia_kgm2 * t.v_dot / (p.wheel_radius_m.powi(2) * t.loads.wheel);
    let lam = mu / Pacejka::DRY.dmu(0.0);
    for l in t.slip {
        assert!(l < 0.0 && (l - lam).abs() < 1e-3 * lam.abs(), "{l} vs {lam}");
    }
}

/// Under a constant torque below the peak the slip settles at the quasi-steady value where the
/// tyre torque balances the brake, and stays finite and stable down to 1 m/s.
#[test]
fn quasi_steady_slip_is_stable_down_to_the_stop() {
    let torque = 5000.0;
    let plant = brake_constant(setup(dry()), torque, 20_000);
    let s = plant.state();
    let t = plant.truth();
    let p = AircraftParams::default();
    // J ω̇ = r μ N − T with ω̇ ≈ (1 − λ) v̇ / r
    for i in 0..WHEELS {
        let lhs = p.wheel_radius_m * t.mu[i] * t.loads.wheel - torque;
        let rhs = p.wheel_inertia_kgm2 * (1.0 - t.slip[i]) * t.v_dot / p.wheel_radius_m;
        assert!((lhs - rhs).abs() < 1.0, "wheel {i} at v {}: {lhs} vs {rhs}", s.v);
        assert!(t.slip[i] > 0.0 && t.slip[i] < Pacejka::DRY.optimal_slip());
    }
}

/// The sub-step converges at second order: one period from a braking transient, compared
/// with a reference at 1 µs sub-steps.
#[test]
fn one_period_converges_at_second_order() {
    let mut reference = setup(dry());
    reference.integrator.max_substep_s = 1e-6;
    let start = {
        let mut p = Plant::new(setup(dry()));
        p.step(&[7000.0; WHEELS]).expect("the period integrates");
        *p.state()
    };
    let ref_state = reference.predict(&start, &[2000.0, 5000.0, 9000.0, 12000.0]).unwrap();
    let mut errs = Vec::new();
    for h in [5e-4, 2.5e-4, 1.25e-4] {
        let mut s = setup(dry());
        s.integrator.max_substep_s = h;
        let next = s.predict(&start, &[2000.0, 5000.0, 9000.0, 12000.0]).unwrap();
        let err = (0..WHEELS).map(|i| (next.omega[i] - ref_state.omega[i]).abs()).fold(0.0, f64::max);
        errs.push(err);
    }
    // halving h divides the error by about 4
    for w in errs.windows(2) {
        let ratio = w[0] / w[1];
        assert!(ratio > 3.0 && ratio < 5.5, "errors {errs:?}");
    }
    assert!(errs[1] < 1e-2, "errors {errs:?}");
}

#[test]
fn commands_are_limited_and_non_finite_ones_keep_the_last() {
    let mut plant = Plant::new(setup(dry()));
    plant.step(&[-5.0, 200_000.0, 3000.0, 3000.0]).expect("the period integrates");
    assert_eq!(plant.last_command(), [0.0, 138_000.0, 3000.0, 3000.0]);
    plant.step(&[f64::NAN, f64::INFINITY, 1000.0, f64::NEG_INFINITY]).expect("the period integrates");
    assert_eq!(plant.last_command(), [0.0, 138_000.0, 1000.0, 3000.0]);
}

#[test]
fn sensors_are_exact_without_noise_and_reproducible_with_it() {
    let plant = Plant::new(setup(dry()));
    let mut exact = Sensors::new(NoiseConfig::default(), 0.005);
    let (s, n) = exact.measure(plant.state());
    assert_eq!(s.wheel_speed_radps, plant.state().omega);
    assert_eq!(s.ground_speed_mps, 72.0);
    assert_eq!(n.ground_speed_rel, 0.0);

    let cfg = NoiseConfig { enabled: true, ..NoiseConfig::default() };
    let run = |cfg: NoiseConfig| {
        let mut sensors = Sensors::new(cfg, 0.005);
        (0..20_000).map(|_| sensors.measure(plant.state()).1).collect::<Vec<_>>()
    };
    let a = run(cfg);
    let b = run(cfg);
    assert_eq!(a, b, "same seed, same noise");
    let c = run(NoiseConfig { seed: cfg.seed + 1, ..cfg });
    assert_ne!(a, c);

    // stationary standard deviation of the wheel noise is the configured sigma
    let w: Vec<f64> = a.iter().map(|n| n.wheel_speed_radps[0]).collect();
    let mean = w.iter().sum::<f64>() / w.len() as f64;
    let sd = (w.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / w.len() as f64).sqrt();
    assert!((sd / cfg.wheel_speed_sigma_radps - 1.0).abs() < 0.1, "sd {sd}");
    assert!(mean.abs() < 0.1 * cfg.wheel_speed_sigma_radps);
    // spikes: about rate × duration of the samples carry one
    let spiky = a.iter().filter(|n| n.ground_speed_rel.abs() > 0.75 * cfg.spike_amplitude_rel).count();
    let expected = 20_000.0 * 0.005 * cfg.spike_rate_hz * (cfg.spike_duration_s / 0.005);
    assert!((spiky as f64) > 0.5 * expected && (spiky as f64) < 1.5 * expected, "{spiky} vs {expected}");
}

/// A state the integrator cannot advance is an error the caller sees, not a panic, and the plant
/// stays as it was.
#[test]
fn a_period_that_cannot_be_integrated_is_an_error_and_leaves_the_plant_unchanged() {
    let mut plant = Plant::new(setup(dry()));
    plant.step(&[5000.0; WHEELS]).expect("the period integrates");
    let mut state = *plant.state();
    state.v = f64::NAN;
    let mut broken = Plant::resume(setup(dry()), state, [5000.0; WHEELS]);
    let e = broken.step(&[5000.0; WHEELS]).expect_err("a NaN speed cannot be integrated");
    assert!(e.to_string().contains("not finite"), "{e}");
    assert!(broken.state().v.is_nan() && broken.state().step == state.step);
    assert!(setup(dry()).predict(&state, &[0.0; WHEELS]).is_err());
}

/// The paper's noise model: reproducible from its seed, the same when a step is asked for out of
/// order (a restarted estimator fast-forwards), scaled exactly by `level` (the bias aside), one
/// slip error for all wheels, and the configured σ; the sensors stay exact under it.
#[test]
fn the_estimate_noise_is_reproducible_and_scaled_by_its_level() {
    use crate::sensors::{EstimateNoise, NoiseModel};
    let cfg = NoiseConfig { enabled: true, model: NoiseModel::Estimate, ..NoiseConfig::default() };
    let draw = |cfg: NoiseConfig| {
        let mut n = EstimateNoise::new(cfg, 0.005);
        (0..20_000u64).map(|k| n.at(k)).collect::<Vec<_>>()
    };
    let a = draw(cfg);
    assert_eq!(a, draw(cfg), "same seed, same noise");
    assert_ne!(a, draw(NoiseConfig { seed: cfg.seed + 1, ..cfg }));
    let mut late = EstimateNoise::new(cfg, 0.005);
    assert_eq!(late.at(12_345), a[12_345], "fast-forward from step 0");
    assert_eq!(late.at(12_346), a[12_346]);
    assert_eq!(late.at(100), a[12_346], "an earlier step repeats the last");
    for e in &a {
        assert!(e.slip.iter().all(|&s| s == e.slip[0]), "one slip error for all wheels");
    }
    let double = draw(NoiseConfig { level: 2.0, slip_bias: 0.01, ..cfg });
    for (one, two) in a.iter().zip(&double) {
        for i in 0..WHEELS {
            assert!((two.slip[i] - 0.01 - 2.0 * one.slip[i]).abs() < 1e-15);
            assert!((two.eta[i] - 2.0 * one.eta[i]).abs() < 1e-15);
        }
    }
    let eta: Vec<f64> = a.iter().map(|e| e.eta[2]).collect();
    let sd = (eta.iter().map(|x| x * x).sum::<f64>() / eta.len() as f64).sqrt();
    assert!((sd / cfg.decel_sigma - 1.0).abs() < 0.1, "sd {sd}");
    let spiky = a.iter().filter(|e| e.slip[0].abs() > 0.75 * cfg.slip_spike_amplitude).count();
    assert!(spiky > 0 && spiky < 800, "{spiky} spike samples");

    let plant = Plant::new(setup(dry()));
    let mut sensors = Sensors::new(cfg, 0.005);
    let (s, n) = sensors.measure(plant.state());
    assert_eq!(s.wheel_speed_radps, plant.state().omega, "sensors exact under the estimate model");
    assert_eq!(s.ground_speed_mps, 72.0);
    assert_eq!(n.estimate, a[0], "the trace's copy draws the estimator's noise");
}
