//! Random search over the MSD-PBM gains (`antiskid tune-pbm`).
//!
//! The paper's PBM gains are "manually tuned" and not given. This search makes the tuning
//! reproducible: it draws `trials` gain sets from the ranges below (log-uniform where the scale
//! is unknown) with a seeded ChaCha8 generator, runs each on the mixed, dry, wet and ice
//! runways (no noise, identified surface), and scores a set by its mean stopping-distance ratio
//! to the oracle (10 for a run that has not stopped in three times the oracle's stop time)
//! plus 0.05 per locked-wheel event, so that a set that locks a wheel never wins
//! over one that does not at comparable distance.

use antiskid_config::{Config, ControllerName, RunwayConfig, SegmentConfig};
use antiskid_nmpc::pbm::PbmConfig;
use antiskid_pipeline::simulate;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Score of one gain set.
#[derive(Clone, Debug)]
pub struct Trial {
    pub pbm: PbmConfig,
    pub score: f64,
    pub ratios: [f64; 4],
    pub locked: u32,
    pub efficiency_mixed: f64,
}

fn log_uniform(rng: &mut ChaCha8Rng, lo: f64, hi: f64) -> f64 {
    (lo.ln() + rng.random::<f64>() * (hi.ln() - lo.ln())).exp()
}

/// Draw one gain set.
pub fn draw(rng: &mut ChaCha8Rng, base: &PbmConfig) -> PbmConfig {
    let low = -0.05 + 0.07 * rng.random::<f64>();
    PbmConfig {
        alpha: 0.5 + 0.5 * rng.random::<f64>(),
        kp: if rng.random::<f64>() < 0.2 { 0.0 } else { log_uniform(rng, 100.0, 40_000.0) },
        kd: if rng.random::<f64>() < 0.5 { 0.0 } else { log_uniform(rng, 1.0, 200.0) },
        ki: log_uniform(rng, 1e4, 1e7),
        threshold_low: low,
        threshold_high: low + log_uniform(rng, 0.01, 0.3),
        k1: log_uniform(rng, 1e5, 1e7),
        k2: log_uniform(rng, 1e4, 1e7),
        pd_speed_mps: if rng.random::<f64>() < 0.3 { 0.0 } else { 40.0 * rng.random::<f64>() },
        initial_torque_nm: base.initial_torque_nm,
        low_speed_mps: base.low_speed_mps,
        low_speed_cap_ratio: base.low_speed_cap_ratio,
    }
}

fn uniform(cfg: &Config, surface: &str) -> Config {
    let mut c = cfg.clone();
    c.scenario = surface.into();
    c.runway = RunwayConfig { segments: vec![SegmentConfig::uniform(surface, None)] };
    c
}

/// Evaluate a gain set on the four runways; `oracle` holds the oracle's distances.
pub fn evaluate(runways: &[Config; 4], oracle: &[f64; 4], pbm: PbmConfig) -> Trial {
    let mut ratios = [0.0; 4];
    let mut locked = 0;
    let mut efficiency_mixed = 0.0;
    for (j, base) in runways.iter().enumerate() {
        let mut cfg = base.clone();
        cfg.controller.pbm = pbm;
        let m = simulate(&cfg, ControllerName::MsdPbm, &mut |_| {}).metrics;
        ratios[j] = if m.stopped { m.stop_distance_m / oracle[j] } else { 10.0 };
        locked += m.locked_wheel_events;
        if j == 0 {
            efficiency_mixed = m.efficiency;
        }
    }
    let score = ratios.iter().sum::<f64>() / 4.0 + 0.05 * f64::from(locked);
    Trial { pbm, score, ratios, locked, efficiency_mixed }
}

/// The four runways (mixed = `cfg`'s runway, then dry, wet, ice) and their oracle distances.
pub fn runways(cfg: &Config) -> ([Config; 4], [f64; 4]) {
    let mut base = cfg.clone();
    base.sensors.noise.enabled = false;
    base.controller.ideal_identification = false;
    let rws = [base.clone(), uniform(&base, "dry"), uniform(&base, "wet"), uniform(&base, "ice")];
    let mut rws = rws;
    let mut oracle = [0.0; 4];
    for (j, c) in rws.iter_mut().enumerate() {
        let m = simulate(c, ControllerName::Oracle, &mut |_| {}).metrics;
        oracle[j] = m.stop_distance_m;
        // a gain set that takes three times the best stop's time is hopeless: cut it short
        c.simulation.max_time_s = 3.0 * m.stop_time_s;
    }
    (rws, oracle)
}

/// Run the search: the trials are drawn from `seed` in order, evaluated on all cores
/// ([`crate::batch`]), and the best is the first with the lowest score (as one after the other).
pub fn search(cfg: &Config, trials: u32, seed: u64) -> Trial {
    let (rws, oracle) = runways(cfg);
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut candidates = vec![cfg.controller.pbm];
    candidates.extend((0..trials).map(|_| draw(&mut rng, &cfg.controller.pbm)));
    let evaluated = crate::batch::par_map("tune-pbm: trials", &candidates, |&pbm| evaluate(&rws, &oracle, pbm));
    let mut best = evaluated[0].clone();
    for cand in &evaluated[1..] {
        if cand.score < best.score {
            best = cand.clone();
        }
    }
    best
}
