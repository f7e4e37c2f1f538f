//! One Monte Carlo stop's conditions, drawn from `[montecarlo]` (pure: a function of the base
//! config, the seed and the stop's index, whatever the shard, the thread or the order).
//!
//! Stop `i` of seed `s` draws from ChaCha8 seeded with `s` on stream `i`, in this order:
//! initial speed; mass, c.g. shift, c.g. height; valve lag; noise (whether, model, level,
//! seed); the number of segments; then per segment its surfaces (one, a split pair or four
//! patches; each built-in or a random curve) and its end (a time or a distance). Drawn values
//! are rounded (speeds to 0.01 m/s, times to 1 ms, distances to 1 cm, tyre coefficients to
//! 1e-4, masses to 1 kg, lengths to 1 mm, the lag to 0.1 ms), so that a scenario file reads as
//! written by hand and reproduces the stop exactly (TOML keeps every digit of an f64).

use antiskid_config::{
    BUILTIN_SURFACES, Config, ConfigError, MonteCarloConfig, NoiseModel, SegmentConfig, SurfaceConfig,
    WheelSurfacesConfig,
};
use antiskid_model::Pacejka;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

/// What a draw chose, in the few numbers the report sorts and plots by (the whole draw is the
/// config itself).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct DrawFacts {
    pub initial_speed_mps: f64,
    pub mass_kg: f64,
    pub cg_shift_m: f64,
    pub cg_height_m: f64,
    pub valve_lag_s: f64,
    /// `sensor` or `estimate`; absent without noise.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub noise_model: Option<String>,
    pub noise_level: f64,
    pub segments: usize,
    /// Segments with more than one surface under the main wheels (split μ or patches).
    pub split_segments: usize,
    /// Random tyre curves on the runway.
    pub custom_surfaces: usize,
    /// The smallest and largest optimal slip, and the smallest peak friction, of the surfaces on
    /// the runway.
    pub optimal_slip_min: f64,
    pub optimal_slip_max: f64,
    pub peak_friction_min: f64,
}

/// A stop's config and what was drawn for it.
#[derive(Clone, Debug)]
pub struct Drawn {
    pub cfg: Config,
    pub facts: DrawFacts,
}

/// The scenario name of stop `index` of `seed`.
pub fn scenario_name(seed: u64, index: u64) -> String {
    format!("mc-{seed}-{index}")
}

/// Stop `index` of `seed`, drawn from `base.montecarlo` over `base` (module docs); the config
/// is validated (an error names the key: a distribution whose draws the config refuses).
pub fn draw(base: &Config, seed: u64, index: u64) -> Result<Drawn, ConfigError> {
    let m = &base.montecarlo;
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(index);
    let mut cfg = base.clone();
    cfg.scenario = scenario_name(seed, index);

    let v0 = round(uniform(&mut rng, m.speed_mps), 0.01);
    cfg.simulation.initial_speed_mps = v0;
    let mass = round(uniform(&mut rng, m.mass_kg), 1.0);
    let shift = round(uniform(&mut rng, m.cg_shift_m), 1e-3);
    let height = round(uniform(&mut rng, m.cg_height_m), 1e-3);
    let a = &mut cfg.aircraft;
    a.mass_kg = mass;
    // aft along the same wheelbase: nearer the main axle, farther from the nose axle
    a.cg_to_main_axle_m = round(a.cg_to_main_axle_m - shift, 1e-3);
    a.cg_to_nose_axle_m = round(a.cg_to_nose_axle_m + shift, 1e-3);
    a.cg_height_m = height;
    let lag = round(uniform(&mut rng, m.valve_lag_s), 1e-4);
    cfg.brake.actuator_time_constant_s = lag;

    let noisy = rng.random_bool(m.noise_share);
    let estimate = rng.random_bool(m.estimate_noise_share);
    let level = round(uniform(&mut rng, m.noise_level), 1e-3);
    let noise_seed: u64 = rng.random();
    let n = &mut cfg.sensors.noise;
    n.enabled = noisy;
    if noisy {
        n.model = if estimate { NoiseModel::Estimate } else { NoiseModel::Sensor };
        n.level = level;
        n.seed = noise_seed;
    }

    let count = rng.random_range(m.segments[0]..=m.segments[1]) as usize;
    let mut surfaces = Surfaces { m, drawn: Vec::new() };
    let (mut t_end, mut m_end) = (0.0, 0.0);
    let mut segments = Vec::with_capacity(count);
    let mut split_segments = 0;
    for j in 0..count {
        let mut seg = if rng.random_bool(m.patch_share) {
            let w: [String; 4] = std::array::from_fn(|_| surfaces.pick(&mut rng));
            let [lo, li, ri, ro] = w;
            wheels(lo, li, ri, ro)
        } else if rng.random_bool(m.split_share) {
            let (left, right) = (surfaces.pick(&mut rng), surfaces.pick(&mut rng));
            wheels(left.clone(), left, right.clone(), right)
        } else {
            SegmentConfig::uniform(&surfaces.pick(&mut rng), None)
        };
        if seg.wheel_names().iter().any(|s| *s != seg.wheel_names()[0]) {
            split_segments += 1;
        }
        if j + 1 < count {
            if rng.random_bool(m.distance_share) {
                m_end = round(m_end + uniform(&mut rng, m.segment_m), 0.01);
                seg.end_m = Some(m_end);
            } else {
                t_end = round(t_end + uniform(&mut rng, m.segment_s), 1e-3);
                seg.end_s = Some(t_end);
            }
        }
        segments.push(seg);
    }
    cfg.runway.segments = segments;
    for (name, s) in &surfaces.drawn {
        cfg.surfaces.insert(name.clone(), *s);
    }
    cfg.validate()?;

    let table = cfg.surfaces();
    let on_runway: Vec<Pacejka> = cfg
        .runway
        .segments
        .iter()
        .flat_map(|s| s.wheel_names())
        .flatten()
        .filter_map(|name| table.iter().find(|s| s.name == name).map(|s| s.curve))
        .collect();
    let slips = on_runway.iter().map(Pacejka::optimal_slip);
    let facts = DrawFacts {
        initial_speed_mps: v0,
        mass_kg: mass,
        cg_shift_m: shift,
        cg_height_m: height,
        valve_lag_s: lag,
        noise_model: noisy.then(|| if estimate { "estimate" } else { "sensor" }.to_string()),
        noise_level: if noisy { level } else { 0.0 },
        segments: count,
        split_segments,
        custom_surfaces: surfaces.drawn.len(),
        optimal_slip_min: slips.clone().fold(f64::INFINITY, f64::min),
        optimal_slip_max: slips.fold(f64::NEG_INFINITY, f64::max),
        peak_friction_min: on_runway.iter().map(|p| p.theta1).fold(f64::INFINITY, f64::min),
    };
    Ok(Drawn { cfg, facts })
}

/// The surfaces a draw picks from, and the random curves it has declared (`mc1`, `mc2`, ...).
struct Surfaces<'a> {
    m: &'a MonteCarloConfig,
    drawn: Vec<(String, SurfaceConfig)>,
}

impl Surfaces<'_> {
    /// A built-in surface (each alike) with `builtin_share`, else a new random tyre curve.
    fn pick(&mut self, rng: &mut ChaCha8Rng) -> String {
        if rng.random_bool(self.m.builtin_share) {
            return BUILTIN_SURFACES[rng.random_range(0..BUILTIN_SURFACES.len())].to_string();
        }
        let curve = random_curve(self.m, rng);
        let name = format!("mc{}", self.drawn.len() + 1);
        self.drawn.push((name.clone(), curve));
        name
    }
}

/// A tyre curve with a peak friction, an optimal slip and a shape from their ranges, one that
/// `Pacejka::new` accepts (drawn again until it does: a curve of θ2 > 2 with a low optimal slip
/// turns negative before a locked wheel).
fn random_curve(m: &MonteCarloConfig, rng: &mut ChaCha8Rng) -> SurfaceConfig {
    loop {
        let theta1 = round(uniform(rng, m.peak_friction), 1e-4);
        let slip = uniform(rng, m.optimal_slip);
        let theta2 = round(uniform(rng, m.shape), 1e-4);
        let theta3 = round((std::f64::consts::FRAC_PI_2 / theta2).tan() / slip, 1e-4);
        if Pacejka::new(theta1, theta2, theta3).is_ok() {
            return SurfaceConfig { theta1, theta2, theta3 };
        }
    }
}

fn wheels(lo: String, li: String, ri: String, ro: String) -> SegmentConfig {
    let w = WheelSurfacesConfig { lo: Some(lo), li: Some(li), ri: Some(ri), ro: Some(ro) };
    SegmentConfig { surface: None, wheel_surfaces: Some(w), start_s: None, start_m: None, end_s: None, end_m: None }
}

/// Uniform on `[lo, hi]` (`lo` when they are equal).
fn uniform(rng: &mut ChaCha8Rng, [lo, hi]: [f64; 2]) -> f64 {
    lo + (hi - lo) * rng.random::<f64>()
}

/// `x` to the nearest multiple of `step`.
fn round(x: f64, step: f64) -> f64 {
    let r = (x / step).round() * step;
    // 0.1 + 0.2 style residue: the shortest decimal that is the same multiple
    let digits = (-step.log10()).ceil().max(0.0) as i32;
    let p = 10f64.powi(digits);
    (r * p).round() / p
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_draw_is_a_function_of_seed_and_index_and_its_file_reproduces_it() {
        let base = Config::default();
        let m = &base.montecarlo;
        let mut distinct = std::collections::BTreeSet::new();
        let (mut split, mut custom, mut noisy, mut by_distance) = (0, 0, 0, 0);
        for i in 0..300 {
            let d = draw(&base, 7, i).unwrap();
            assert_eq!(d.cfg, draw(&base, 7, i).unwrap().cfg, "stop {i} drawn twice differs");
            // the scenario file is the config, every digit of it
            let again = Config::from_toml_str(&d.cfg.to_toml_string()).unwrap();
            assert_eq!(again, d.cfg, "stop {i}: its scenario file reads back another config");
            let f = &d.facts;
            assert!((m.speed_mps[0]..=m.speed_mps[1]).contains(&f.initial_speed_mps), "{f:?}");
            assert!((m.mass_kg[0]..=m.mass_kg[1]).contains(&f.mass_kg), "{f:?}");
            assert!((m.valve_lag_s[0]..=m.valve_lag_s[1]).contains(&f.valve_lag_s), "{f:?}");
            let n = d.cfg.runway.segments.len() as u32;
            assert!((m.segments[0]..=m.segments[1]).contains(&n), "{n} segments");
            for name in d.cfg.surfaces.keys() {
                let p = d.cfg.surfaces[name];
                let curve = Pacejka::new(p.theta1, p.theta2, p.theta3).unwrap();
                // θ3 is rounded: the optimal slip is its range's to within the rounding
                let slip = curve.optimal_slip();
                assert!(slip > 0.99 * m.optimal_slip[0] && slip < 1.01 * m.optimal_slip[1], "{name}: {slip}");
                assert!((m.peak_friction[0]..=m.peak_friction[1]).contains(&p.theta1), "{name}: {p:?}");
            }
            split += usize::from(f.split_segments > 0);
            custom += usize::from(f.custom_surfaces > 0);
            noisy += usize::from(f.noise_model.is_some());
            by_distance += usize::from(d.cfg.runway.segments.iter().any(|s| s.end_m.is_some()));
            distinct.insert(d.cfg.to_toml_string());
        }
        assert_eq!(distinct.len(), 300, "stops of one seed repeat");
        // every kind of draw occurs (300 stops: each count is far from 0 for the default shares)
        for (what, n) in [("split", split), ("custom", custom), ("noisy", noisy), ("by distance", by_distance)] {
            assert!(n >= 20, "{what}: only {n} of 300 stops");
        }
        assert_ne!(draw(&base, 8, 0).unwrap().cfg.runway, draw(&base, 7, 0).unwrap().cfg.runway, "seeds alike");
    }

    #[test]
    fn round_gives_short_decimals() {
        assert_eq!(round(0.1 + 0.2, 1e-3), 0.3);
        assert_eq!(round(12_345.678, 1.0), 12_346.0);
        assert_eq!(round(0.000_149_9, 1e-4), 0.0001);
        assert_eq!(format!("{}", round(72.123_456, 0.01)), "72.12");
    }
}
