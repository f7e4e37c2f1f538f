use super::*;
use antiskid_model::{Runway, Surface};
use antiskid_plant::sensors::{NoiseConfig, Sensors};
use antiskid_plant::{Plant, PlantSetup};

fn plant(surface: usize) -> Plant {
    Plant::new(PlantSetup::paper(Runway::uniform(Surface::paper_set(), surface), 72.0))
}

fn raw_speed() -> EstimatorConfig {
    EstimatorConfig { speed_observer_gain: 1.0, ..EstimatorConfig::default() }
}

/// On noise-free plant data the estimator (with the measured speed used as it is) recovers the
/// slip exactly, and the friction, load and deceleration to within the error of a one-period
/// backward difference.
#[test]
fn recovers_slip_and_friction_on_noise_free_data() {
    for surface in 0..3 {
        let mut p = plant(surface);
        let mut sensors = Sensors::new(NoiseConfig::default(), 0.005);
        let mut est = Estimator::new(AircraftParams::default(), raw_speed(), 0.5, 0.005);
        let (mut worst_mu, mut worst_slip, mut worst_eta) = (0.0_f64, 0.0_f64, 0.0_f64);
        let mut prev_omega = p.state().omega;
        for k in 0..600 {
            // a slowly varying torque keeps the slip in the stable zone and moving
            let base = [8000.0, 4000.0, 2000.0][surface];
            let torque = base * (0.8 + 0.2 * (k as f64 * 0.05).sin());
            let e = est.update(&sensors.measure(p.state()).0);
            let truth = p.truth();
            if k > 2 {
                for i in 0..WHEELS {
                    worst_slip = worst_slip.max((e.slip[i] - truth.slip[i]).abs());
                    worst_mu = worst_mu.max((e.mu[i] - truth.mu[i]).abs());
                    // η is the mean deceleration over the last period, exactly
                    let mean_eta = (prev_omega[i] - p.state().omega[i]) / 0.005 * 0.4 / 9.81;
                    worst_eta = worst_eta.max((e.eta[i] - mean_eta).abs());
                }
                assert!((e.load_wheel_n - truth.loads.wheel).abs() < 0.01 * truth.loads.wheel);
            }
            prev_omega = p.state().omega;
            p.step(&[torque; WHEELS]).expect("the period integrates");
        }
        assert!(worst_slip < 1e-12, "surface {surface}: slip error {worst_slip}");
        // eq. (12) gives the mean friction over the last period; the torque steps at every
        // period boundary, so the mean differs from the value at the sample by the transient
        assert!(worst_mu < 0.01, "surface {surface}: mu error {worst_mu}");
        assert!(worst_eta < 1e-9, "surface {surface}: eta error {worst_eta}");
    }
}

/// The slope of eq. (13) matches the curve's slope while the slip moves in the stable zone,
/// and is held (not updated) when the slip barely moves.
#[test]
fn slope_follows_the_curve_and_is_guarded() {
    let mut p = plant(0);
    let mut sensors = Sensors::new(NoiseConfig::default(), 0.005);
    let mut est = Estimator::new(AircraftParams::default(), EstimatorConfig::default(), 0.5, 0.005);
    let mut checked = 0;
    let mut prev_slip = 0.0;
    for k in 0..60 {
        let torque = 1000.0 + 120.0 * k as f64; // slip ramps up through the stable zone
        let e = est.update(&sensors.measure(p.state()).0);
        if k > 5 && e.slope_fresh[0] && e.slip[0] < 0.08 {
            let mid = 0.5 * (e.slip[0] + prev_slip); // eq. (13) is a chord: compare at its midpoint
            let true_slope = antiskid_model::Pacejka::DRY.dmu(mid);
            assert!((e.slope[0] - true_slope).abs() < 0.05 * true_slope, "k {k}: {} vs {true_slope}", e.slope[0]);
            checked += 1;
        }
        prev_slip = e.slip[0];
        p.step(&[torque; WHEELS]).expect("the period integrates");
    }
    assert!(checked > 30, "{checked}");

    // constant slip: no fresh slope, the last one is held
    let mut est = Estimator::new(AircraftParams::default(), EstimatorConfig::default(), 0.5, 0.005);
    let s = SensorSample {
        step: 0,
        t_s: 0.0,
        wheel_speed_radps: [160.0; 4],
        ground_speed_mps: 72.0,
        torque_applied_nm: [5000.0; 4],
    };
    est.update(&s);
    let e = est.update(&SensorSample { step: 1, t_s: 0.005, ..s });
    assert_eq!(e.slope_fresh, [false; 4]);
}

#[test]
fn msd_variable_mixes_slip_and_deceleration() {
    let mut est = Estimator::new(AircraftParams::default(), raw_speed(), 0.25, 0.005);
    let s0 = SensorSample {
        step: 0,
        t_s: 0.0,
        wheel_speed_radps: [160.0; 4],
        ground_speed_mps: 72.0,
        torque_applied_nm: [5000.0; 4],
    };
    est.update(&s0);
    let e = est.update(&SensorSample { step: 1, t_s: 0.005, wheel_speed_radps: [159.9; 4], ..s0 });
    let eta = 0.1 / 0.005 * 0.4 / 9.81;
    let slip = (72.0 - 0.4 * 159.9) / 72.0;
    assert!((e.eta[0] - eta).abs() < 1e-9);
    assert!((e.eps[0] - (0.25 * slip + 0.75 * eta)).abs() < 1e-9);
}

/// The ground-speed observer follows the true speed on noise-free data to a small fraction of
/// the slip, and cuts the slip-estimation error of the default noise (band-limited 1 % plus 8 %
/// spikes) well below that of the raw measurement.
#[test]
fn speed_observer_tracks_and_rejects_spikes() {
    for noise in [false, true] {
        let mut p = plant(0);
        let cfg = NoiseConfig { enabled: noise, ..NoiseConfig::default() };
        let mut sensors = Sensors::new(cfg, 0.005);
        let mut est = Estimator::new(AircraftParams::default(), EstimatorConfig::default(), 0.5, 0.005);
        let (mut raw_sq, mut obs_sq, mut worst_raw, mut worst_obs, mut n) = (0.0, 0.0, 0.0_f64, 0.0_f64, 0.0);
        for k in 0..2000 {
            let (sample, _) = sensors.measure(p.state());
            let e = est.update(&sample);
            let v = p.state().v;
            if k > 20 {
                let raw = (sample.ground_speed_mps - v) / v;
                let obs = (e.v_mps - v) / v;
                raw_sq += raw * raw;
                obs_sq += obs * obs;
                worst_raw = worst_raw.max(raw.abs());
                worst_obs = worst_obs.max(obs.abs());
                n += 1.0;
            }
            p.step(&[7000.0; WHEELS]).expect("the period integrates");
        }
        let (raw_rms, obs_rms) = ((raw_sq / n).sqrt(), (obs_sq / n).sqrt());
        if noise {
            assert!(obs_rms < 0.6 * raw_rms, "rms {obs_rms} vs raw {raw_rms}");
            assert!(worst_obs < 0.5 * worst_raw, "worst {worst_obs} vs raw {worst_raw}");
        } else {
            assert!(worst_obs < 2e-3, "noise-free tracking error {worst_obs}");
        }
    }
}

/// The start: the wheels roll free before the first command, so the observer starts from their
/// speed, not from the ground-speed sensor. Over 200 noise seeds at 10 m/s the first sample's
/// speed error is below 0.6 % (the sensor's, with its spikes, over five times that); the paper's raw speed
/// (K = 1), a first sample with a torque applied or one later in the stop (an estimator
/// restarted mid-stop) start from the measurement, as does one whose wheels disagree.
#[test]
fn the_observer_starts_from_the_free_rolling_wheels() {
    let (mut worst_start, mut worst_raw) = (0.0_f64, 0.0_f64);
    for seed in 0..200 {
        let p = Plant::new(PlantSetup::paper(Runway::uniform(Surface::paper_set(), 1), 10.0));
        let cfg = NoiseConfig { enabled: true, seed, ..NoiseConfig::default() };
        let (sample, _) = Sensors::new(cfg, 0.005).measure(p.state());
        let v = p.state().v;
        let mut est = Estimator::new(AircraftParams::default(), EstimatorConfig::default(), 0.5, 0.005);
        worst_start = worst_start.max((est.update(&sample).v_mps - v).abs() / v);
        worst_raw = worst_raw.max((sample.ground_speed_mps - v).abs() / v);
        let mut raw = Estimator::new(AircraftParams::default(), raw_speed(), 0.5, 0.005);
        assert_eq!(raw.update(&sample).v_mps, sample.ground_speed_mps);
        let braked = SensorSample { torque_applied_nm: [1000.0, 0.0, 0.0, 0.0], ..sample };
        let mut est = Estimator::new(AircraftParams::default(), EstimatorConfig::default(), 0.5, 0.005);
        assert_eq!(est.update(&braked).v_mps, sample.ground_speed_mps);
        let later = SensorSample { step: 7, ..sample };
        let mut est = Estimator::new(AircraftParams::default(), EstimatorConfig::default(), 0.5, 0.005);
        assert_eq!(est.update(&later).v_mps, sample.ground_speed_mps);
        let mut skewed = sample;
        skewed.wheel_speed_radps[0] *= 0.98;
        let mut est = Estimator::new(AircraftParams::default(), EstimatorConfig::default(), 0.5, 0.005);
        assert_eq!(est.update(&skewed).v_mps, sample.ground_speed_mps);
    }
    assert!(worst_start < 6e-3, "worst start error {worst_start}");
    assert!(worst_raw > 5.0 * worst_start, "raw {worst_raw} vs start {worst_start}");
}

/// Samples the estimator never saw (a period the realtime plant skipped, or one the estimator
/// fell behind on) widen the gap to the next: the wheel deceleration is the mean over the whole
/// gap, not the change over it taken as one period (which would report it several times too
/// large), and the slip stays exact.
#[test]
fn a_gap_in_the_samples_spans_its_whole_time() {
    let mut p = plant(0);
    let mut sensors = Sensors::new(NoiseConfig::default(), 0.005);
    let mut est = Estimator::new(AircraftParams::default(), raw_speed(), 0.5, 0.005);
    let mut last: Option<(u64, [f64; WHEELS])> = None;
    let mut gaps = 0;
    for k in 0..300u64 {
        let torque = 6000.0 * (0.8 + 0.2 * (k as f64 * 0.05).sin());
        let seen = !(k % 7 == 3 || (100..104).contains(&k));
        if seen {
            let e = est.update(&sensors.measure(p.state()).0);
            let truth = p.truth();
            if let Some((step, omega)) = last {
                let span = (k - step) as f64 * 0.005;
                gaps += usize::from(k - step > 1);
                for i in 0..WHEELS {
                    assert!((e.slip[i] - truth.slip[i]).abs() < 1e-12);
                    let mean_eta = (omega[i] - p.state().omega[i]) / span * 0.4 / 9.81;
                    assert!((e.eta[i] - mean_eta).abs() < 1e-9, "step {k}: eta {} vs {mean_eta}", e.eta[i]);
                }
            }
            last = Some((k, p.state().omega));
        } else {
            sensors.measure(p.state());
        }
        p.step(&[torque; WHEELS]).expect("the period integrates");
    }
    assert!(gaps > 40, "{gaps} gaps");
}
