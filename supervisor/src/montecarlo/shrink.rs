//! Shrinking a failing Monte Carlo stop to the smallest scenario that still fails the same way,
//! as property-based testers shrink a counterexample: candidates simpler than the scenario are
//! tried in a fixed order (stressors removed, then segments, split segments made uniform,
//! unused surfaces dropped, numbers rounded), the first that still fails is taken, and the search
//! starts again from it, until no candidate fails or [`MAX_TRIES`] stops have been run. Pure and
//! deterministic: the same failing stop shrinks to the same scenario on every machine.

use super::Outcome;
use antiskid_config::{Config, ControllerName, SegmentConfig};

/// The most candidate stops one shrink runs (each is a stop of the controller and one of the
/// reference).
pub const MAX_TRIES: usize = 80;

/// How a stop fails, which its shrunk scenario must keep.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Failure {
    AvoidableLocks,
    NotStopped,
    SpeedsUp,
    Gap,
}

impl Failure {
    pub const ALL: [Self; 4] = [Self::AvoidableLocks, Self::NotStopped, Self::SpeedsUp, Self::Gap];

    /// The first way `o` fails (the order of [`Failure::ALL`]), if it does.
    pub fn of(o: &Outcome) -> Option<Self> {
        Self::ALL.into_iter().find(|f| f.holds(o))
    }

    /// This failure of `o`, with its figure (the report's reasons).
    pub fn describe(self, o: &Outcome) -> String {
        let worst = super::report::WORST_GAP_PP;
        match self {
            Self::AvoidableLocks => format!("{} avoidable lock events", o.avoidable_locked_wheel_events),
            Self::NotStopped => "did not stop".into(),
            Self::SpeedsUp => "the speed rose".into(),
            Self::Gap if o.gap_pp.is_finite() => format!("gap {:.4} pp > {worst}", o.gap_pp),
            Self::Gap => format!("gap not finite > {worst}"),
        }
    }

    pub fn holds(self, o: &Outcome) -> bool {
        match self {
            Self::AvoidableLocks => o.avoidable_locked_wheel_events > 0,
            Self::NotStopped => !o.stopped,
            Self::SpeedsUp => o.speeds_up,
            Self::Gap => !(o.gap_pp <= super::report::WORST_GAP_PP),
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            Self::AvoidableLocks => "avoidable lock events",
            Self::NotStopped => "no stop",
            Self::SpeedsUp => "the speed rose",
            Self::Gap => "an efficiency gap over 1.5 pp",
        }
    }
}

/// The shrunk scenario, its outcome, and how many candidate stops were run.
#[derive(Clone, Debug)]
pub struct Shrunk {
    pub cfg: Config,
    pub outcome: Outcome,
    pub tries: usize,
}

/// Shrink `cfg`, which fails as `failure` with `controller`; `base` is the config the draw
/// started from (its aircraft is the one stressors are reset to).
pub fn shrink(cfg: &Config, base: &Config, controller: ControllerName, failure: Failure, first: Outcome) -> Shrunk {
    let mut best = Shrunk { cfg: cfg.clone(), outcome: first, tries: 0 };
    'search: while best.tries < MAX_TRIES {
        for candidate in candidates(&best.cfg, base) {
            if candidate == best.cfg || candidate.validate().is_err() {
                continue;
            }
            if best.tries >= MAX_TRIES {
                break 'search;
            }
            best.tries += 1;
            let outcome = super::outcome(&candidate, controller);
            if failure.holds(&outcome) {
                best.cfg = candidate;
                best.outcome = outcome;
                continue 'search;
            }
        }
        break;
    }
    best
}

/// The candidates simpler than `cfg`, simplest change first.
fn candidates(cfg: &Config, base: &Config) -> Vec<Config> {
    let mut out = Vec::new();
    let mut with = |f: &dyn Fn(&mut Config)| {
        let mut c = cfg.clone();
        f(&mut c);
        out.push(c);
    };
    // stressors removed, one at a time
    with(&|c| c.sensors.noise.enabled = false);
    with(&|c| c.brake.actuator_time_constant_s = 0.0);
    with(&|c| c.aircraft = base.aircraft);
    // fewer segments
    for j in 0..cfg.runway.segments.len() {
        with(&|c| {
            if c.runway.segments.len() > 1 {
                c.runway.segments.remove(j);
                let last = c.runway.segments.last_mut().expect("one segment left");
                (last.end_s, last.end_m) = (None, None);
            }
        });
    }
    // a split segment made uniform, on the surface of each of its wheels
    for (j, seg) in cfg.runway.segments.iter().enumerate() {
        if seg.surface.is_none() {
            for name in seg.wheel_names().into_iter().flatten() {
                let name = name.to_string();
                with(&|c| {
                    let s = &mut c.runway.segments[j];
                    *s = SegmentConfig { surface: Some(name.clone()), wheel_surfaces: None, ..s.clone() };
                });
            }
        }
    }
    // declared surfaces no segment uses (the identifier knows them, so they may matter)
    let used: Vec<String> =
        cfg.runway.segments.iter().flat_map(|s| s.wheel_names()).flatten().map(str::to_string).collect();
    for name in cfg.surfaces.keys().filter(|n| !used.contains(n)) {
        with(&|c| {
            c.surfaces.remove(name);
        });
    }
    // round numbers: the initial speed, the segment ends, the tyre coefficients, the noise
    for step in [10.0, 5.0, 1.0] {
        with(&|c| c.simulation.initial_speed_mps = round_up(c.simulation.initial_speed_mps, step));
    }
    for step in [10.0, 1.0, 0.1] {
        with(&|c| {
            for s in &mut c.runway.segments {
                s.end_s = s.end_s.map(|t| round_up(t, step));
                s.end_m = s.end_m.map(|m| round_up(m, 10.0 * step));
            }
        });
    }
    for step in [0.1, 0.01] {
        with(&|c| {
            for s in c.surfaces.values_mut() {
                (s.theta1, s.theta2) = (round_near(s.theta1, step), round_near(s.theta2, step));
                s.theta3 = round_near(s.theta3, 10.0 * step);
            }
        });
    }
    with(&|c| c.sensors.noise.level = round_near(c.sensors.noise.level, 0.5).max(0.5));
    with(&|c| c.brake.actuator_time_constant_s = round_near(c.brake.actuator_time_constant_s, 0.005));
    out
}

/// `x` up to the next multiple of `step` (at least `step`).
fn round_up(x: f64, step: f64) -> f64 {
    let r = (x / step).ceil() * step;
    (r * 1e6).round() / 1e6
}

/// `x` to the nearest multiple of `step`.
fn round_near(x: f64, step: f64) -> f64 {
    let r = (x / step).round() * step;
    (r * 1e6).round() / 1e6
}
