//! `[montecarlo]`: the distribution `antiskid montecarlo` draws each stop's conditions from.
//!
//! Each stop is the config it is run with (the rest of the file: controller, estimator,
//! identifier, services), with its runway, surfaces, initial speed, aircraft loading, valve lag
//! and measurement noise replaced by a draw from the ranges below (uniform on each range,
//! independent; the `*_share` keys are probabilities). The keys are documented with their
//! defaults in `config/default.toml`.

use serde::{Deserialize, Serialize};

/// The Monte Carlo distribution (module docs).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MonteCarloConfig {
    /// Initial speed (m/s).
    pub speed_mps: [f64; 2],
    /// Number of runway segments (inclusive).
    pub segments: [u32; 2],
    /// Chance that a segment ends at a distance rather than at a time.
    pub distance_share: f64,
    /// Length of a segment that ends at a time (s).
    pub segment_s: [f64; 2],
    /// Length of a segment that ends at a distance (m).
    pub segment_m: [f64; 2],
    /// Chance that a surface is one of the built-in dry, wet and ice (each alike); otherwise it
    /// is a random tyre curve.
    pub builtin_share: f64,
    /// A random curve's peak friction θ1.
    pub peak_friction: [f64; 2],
    /// A random curve's optimal slip.
    pub optimal_slip: [f64; 2],
    /// A random curve's shape θ2 (θ3 follows from the optimal slip; a curve that
    /// `Pacejka::new` refuses is drawn again).
    pub shape: [f64; 2],
    /// Chance that a segment is split μ: the right gear on a surface of its own.
    pub split_share: f64,
    /// Chance that a segment has a surface of its own under each main wheel.
    pub patch_share: f64,
    /// Take-off mass (kg).
    pub mass_kg: [f64; 2],
    /// How far the c.g. lies aft of the config's, along the same wheelbase (m).
    pub cg_shift_m: [f64; 2],
    /// Height of the c.g. (m).
    pub cg_height_m: [f64; 2],
    /// Valve lag `brake.actuator_time_constant_s` (s).
    pub valve_lag_s: [f64; 2],
    /// Chance that a stop has measurement noise (with a seed of its own).
    pub noise_share: f64,
    /// `sensors.noise.level` of a stop with noise.
    pub noise_level: [f64; 2],
    /// Chance that a noisy stop has its noise on the estimates (the paper's model, `estimate`)
    /// rather than on the sensors.
    pub estimate_noise_share: f64,
}

impl Default for MonteCarloConfig {
    fn default() -> Self {
        Self {
            speed_mps: [5.0, 100.0],
            segments: [1, 4],
            distance_share: 0.5,
            segment_s: [0.3, 8.0],
            segment_m: [10.0, 400.0],
            builtin_share: 0.6,
            peak_friction: [0.05, 1.0],
            optimal_slip: [0.03, 0.35],
            shape: [1.2, 2.1],
            split_share: 0.15,
            patch_share: 0.05,
            mass_kg: [12000.0, 24000.0],
            cg_shift_m: [-0.3, 0.3],
            cg_height_m: [1.8, 2.6],
            valve_lag_s: [0.0, 0.03],
            noise_share: 0.5,
            noise_level: [0.5, 2.0],
            estimate_noise_share: 0.5,
        }
    }
}
