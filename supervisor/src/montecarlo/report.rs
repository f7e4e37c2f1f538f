//! The Monte Carlo report: the avoidable-lock rate with its exact one-sided 95 % upper bound
//! (Clopper–Pearson), quantiles of the efficiency gap and of the stop ratio against the causal
//! reference, the stops that fail and the worst by each measure. A pure function of the plan and
//! the cases (no time, no host), so that merged shards give the unsharded run's report.
//!
//! Quantiles are nearest-rank: the `p` quantile of `n` sorted values is the `⌈p·n⌉`-th (p99 of
//! 10 000 stops is the 9 900th smallest); NaN (a stop that did not end) sorts above everything.

use super::shrink::Failure;
use super::{Case, Plan};
use serde::Serialize;
use std::fmt::Write as _;

/// The targets (issue 29): avoidable-lock rate's upper bound, gap p99 and worst, stop ratio p99.
pub const LOCK_RATE_BOUND: f64 = 3e-4;
pub const P99_GAP_PP: f64 = 0.5;
pub const WORST_GAP_PP: f64 = 1.5;
pub const P99_STOP_RATIO: f64 = 1.005;
/// How many worst stops by each measure are written as scenario files.
pub const WORST_PER_MEASURE: usize = 3;

/// p50, p99 and the largest of a measure over the stops, and the mean of the finite values.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Quantiles {
    pub p50: f64,
    pub p99: f64,
    pub max: f64,
    pub mean: f64,
}

impl Quantiles {
    pub fn of(values: impl Iterator<Item = f64>) -> Self {
        let mut v: Vec<f64> = values.collect();
        v.sort_by(f64::total_cmp);
        let finite: Vec<f64> = v.iter().copied().filter(|x| x.is_finite()).collect();
        let mean = finite.iter().sum::<f64>() / finite.len() as f64;
        Self {
            p50: nearest_rank(&v, 0.5),
            p99: nearest_rank(&v, 0.99),
            max: v.last().copied().unwrap_or(f64::NAN),
            mean,
        }
    }
}

/// The `p` quantile of sorted `v` by nearest rank (module docs); NaN for none.
pub fn nearest_rank(v: &[f64], p: f64) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    let rank = (p * v.len() as f64).ceil().max(1.0) as usize;
    v[rank.min(v.len()) - 1]
}

/// The exact one-sided upper confidence bound at `level` on a rate of `x` events in `n` trials
/// (Clopper–Pearson: the rate at which `x` or fewer events have probability `1 − level`):
/// `1 − (1 − level)^(1/n)` for `x = 0` (the "rule of three": about 3/n at 95 %), else the
/// `level` quantile of Beta(x + 1, n − x); 1 for `x = n`.
pub fn clopper_pearson_upper(x: u64, n: u64, level: f64) -> f64 {
    use statrs::distribution::{Beta, ContinuousCDF};
    if n == 0 || x >= n {
        return 1.0;
    }
    if x == 0 {
        return 1.0 - (1.0 - level).powf(1.0 / n as f64);
    }
    Beta::new((x + 1) as f64, (n - x) as f64).map_or(f64::NAN, |b| b.inverse_cdf(level))
}

/// A kind of stop and its figures.
#[derive(Clone, Debug, Serialize)]
pub struct KindRow {
    pub kind: String,
    pub stops: u64,
    pub stops_with_avoidable_locks: u64,
    pub avoidable_lock_rate_upper_95: f64,
    pub failing: u64,
    pub gap_pp: Quantiles,
    pub stop_ratio: Quantiles,
}

impl KindRow {
    fn of(kind: &str, cases: &[&Case]) -> Self {
        let n = cases.len() as u64;
        let locks = cases.iter().filter(|c| c.outcome.avoidable_locked_wheel_events > 0).count() as u64;
        Self {
            kind: kind.into(),
            stops: n,
            stops_with_avoidable_locks: locks,
            avoidable_lock_rate_upper_95: clopper_pearson_upper(locks, n, 0.95),
            failing: cases.iter().filter(|c| c.fails()).count() as u64,
            gap_pp: Quantiles::of(cases.iter().map(|c| c.outcome.gap_pp)),
            stop_ratio: Quantiles::of(cases.iter().map(|c| c.outcome.stop_ratio)),
        }
    }
}

/// The kinds of [`Report::by_kind`], each with its test.
type Kind = (&'static str, fn(&Case) -> bool);
const KINDS: [Kind; 4] = [
    ("no noise, built-in surfaces", |c| c.draw.noise_model.is_none() && c.draw.custom_surfaces == 0),
    ("no noise, a random curve", |c| c.draw.noise_model.is_none() && c.draw.custom_surfaces > 0),
    ("noise, built-in surfaces", |c| c.draw.noise_model.is_some() && c.draw.custom_surfaces == 0),
    ("noise, a random curve", |c| c.draw.noise_model.is_some() && c.draw.custom_surfaces > 0),
];

/// One target and whether the run meets it.
#[derive(Clone, Debug, Serialize)]
pub struct Target {
    pub what: String,
    pub limit: f64,
    pub value: f64,
    pub met: bool,
}

/// A stop written as a scenario file, and why.
#[derive(Clone, Debug, Serialize)]
pub struct Written {
    pub index: u64,
    pub scenario: String,
    pub why: String,
}

/// `report.json`.
#[derive(Clone, Debug, Serialize)]
pub struct Report {
    pub seed: u64,
    pub stops: u64,
    pub controller: String,
    pub shard: String,
    /// Stops with at least one lock event the reference does not have, and their events.
    pub stops_with_avoidable_locks: u64,
    pub avoidable_locked_wheel_events: u64,
    /// Their share of the stops, and its exact one-sided 95 % upper bound.
    pub avoidable_lock_rate: f64,
    pub avoidable_lock_rate_upper_95: f64,
    pub not_stopped: u64,
    pub reference_not_stopped: u64,
    pub speeds_up: u64,
    pub ended_at_max_time: u64,
    /// Lock events of the reference itself (unavoidable at this period with perfect sensors).
    pub reference_locked_wheel_events: u64,
    pub solver_fallbacks: u64,
    pub gap_pp: Quantiles,
    pub stop_ratio: Quantiles,
    pub identification_accuracy_mean: f64,
    pub failing: u64,
    /// The same figures by kind of stop: without and with noise, on the built-in surfaces only
    /// and with a random tyre curve (where each failure class shows first).
    pub by_kind: Vec<KindRow>,
    pub targets: Vec<Target>,
    /// The stops written to `worst/` (each failing one, and the worst by each measure).
    pub written: Vec<Written>,
}

impl Report {
    pub fn of(plan: &Plan, cases: &[Case]) -> Self {
        let n = cases.len() as u64;
        let count = |f: &dyn Fn(&Case) -> bool| cases.iter().filter(|c| f(c)).count() as u64;
        let with_locks = count(&|c| c.outcome.avoidable_locked_wheel_events > 0);
        let upper = clopper_pearson_upper(with_locks, n, 0.95);
        let gap = Quantiles::of(cases.iter().map(|c| c.outcome.gap_pp));
        let ratio = Quantiles::of(cases.iter().map(|c| c.outcome.stop_ratio));
        let target =
            |what: &str, limit: f64, value: f64| Target { what: what.into(), limit, value, met: value <= limit };
        let targets = vec![
            target("avoidable-lock rate, 95 % upper bound", LOCK_RATE_BOUND, upper),
            target("efficiency gap to the reference, p99 (pp)", P99_GAP_PP, gap.p99),
            target("efficiency gap to the reference, worst (pp)", WORST_GAP_PP, gap.max),
            target("stop distance / the reference's, p99", P99_STOP_RATIO, ratio.p99),
        ];
        Self {
            seed: plan.seed,
            stops: plan.stops,
            controller: plan.controller.clone(),
            shard: plan.shard.to_string(),
            stops_with_avoidable_locks: with_locks,
            avoidable_locked_wheel_events: cases.iter().map(|c| c.outcome.avoidable_locked_wheel_events as u64).sum(),
            avoidable_lock_rate: with_locks as f64 / n as f64,
            avoidable_lock_rate_upper_95: upper,
            not_stopped: count(&|c| !c.outcome.stopped),
            reference_not_stopped: count(&|c| !c.outcome.reference_stopped),
            speeds_up: count(&|c| c.outcome.speeds_up),
            ended_at_max_time: count(&|c| c.outcome.ended_at_max_time),
            reference_locked_wheel_events: cases.iter().map(|c| c.outcome.reference_locked_wheel_events as u64).sum(),
            solver_fallbacks: cases.iter().map(|c| c.outcome.solver_fallbacks).sum(),
            gap_pp: gap,
            stop_ratio: ratio,
            identification_accuracy_mean: cases.iter().map(|c| c.outcome.identification_accuracy).sum::<f64>()
                / n as f64,
            failing: count(&|c| c.fails()),
            by_kind: KINDS
                .iter()
                .map(|(kind, is)| KindRow::of(kind, &cases.iter().filter(|c| is(c)).collect::<Vec<_>>()))
                .collect(),
            targets,
            written: written(cases),
        }
    }

    /// `report.md`.
    pub fn markdown(&self, plan: &Plan) -> String {
        let mut s = String::new();
        let _ = writeln!(
            s,
            "# Monte Carlo: {} stops of seed {}, {} against the causal reference\n",
            self.stops, self.seed, self.controller
        );
        if plan.shard.m > 1 {
            let _ = writeln!(s, "Shard {} of the draw (`antiskid montecarlo merge` joins the shards).\n", self.shard);
        }
        let _ = writeln!(
            s,
            "Each stop's runway, surfaces, speed, loading, valve lag and noise are drawn from `[montecarlo]` \
             of `montecarlo.toml` (`docs/montecarlo.md`); one line per stop in `cases.jsonl`.\n"
        );
        let _ = writeln!(s, "| target | limit | this run | met |\n|---|---|---|---|");
        for t in &self.targets {
            let _ = writeln!(
                s,
                "| {} | {} | {} | {} |",
                t.what,
                t.limit,
                fmt(t.value),
                if t.met { "yes" } else { "**no**" }
            );
        }
        let _ = writeln!(
            s,
            "\n- stops with a lock the reference avoids: {} of {} ({} avoidable lock events; the reference's own: {})",
            self.stops_with_avoidable_locks,
            self.stops,
            self.avoidable_locked_wheel_events,
            self.reference_locked_wheel_events
        );
        let _ = writeln!(
            s,
            "- not stopped: {} (the reference: {}); ended at max_time_s: {}; speed rose: {}; QP fallbacks: {}",
            self.not_stopped, self.reference_not_stopped, self.ended_at_max_time, self.speeds_up, self.solver_fallbacks
        );
        let _ = writeln!(s, "- mean identification accuracy: {:.2} %", self.identification_accuracy_mean * 100.0);
        let _ = writeln!(s, "\n| measure | mean | p50 | p99 | max |\n|---|---|---|---|---|");
        for (name, q) in [("efficiency gap (pp below the reference)", &self.gap_pp), ("stop ratio", &self.stop_ratio)] {
            let _ = writeln!(s, "| {name} | {} | {} | {} | {} |", fmt(q.mean), fmt(q.p50), fmt(q.p99), fmt(q.max));
        }
        let _ = writeln!(
            s,
            "\n| kind of stop | stops | with avoidable locks (95 % bound) | failing | gap p50 / p99 / max (pp) | stop ratio p99 |\n|---|---|---|---|---|---|"
        );
        for k in &self.by_kind {
            if k.stops == 0 {
                // a kind the distribution did not draw (e.g. `noise_share = 0`)
                let _ = writeln!(s, "| {} | 0 | – | – | – | – |", k.kind);
                continue;
            }
            let _ = writeln!(
                s,
                "| {} | {} | {} ({}) | {} | {} / {} / {} | {} |",
                k.kind,
                k.stops,
                k.stops_with_avoidable_locks,
                fmt(k.avoidable_lock_rate_upper_95),
                k.failing,
                fmt(k.gap_pp.p50),
                fmt(k.gap_pp.p99),
                fmt(k.gap_pp.max),
                fmt(k.stop_ratio.p99)
            );
        }
        let _ =
            writeln!(s, "\nQuantiles are nearest-rank; the bounds are exact one-sided 95 % Clopper–Pearson bounds.");
        let _ = writeln!(s, "\n![gap against the draw](figures/gap.png)\n");
        if self.written.is_empty() {
            let _ = writeln!(s, "No stop written.");
        } else {
            let _ = writeln!(
                s,
                "## Failing and worst stops\n\nEach is a scenario file: `antiskid simulate --config worst/NAME.toml` runs it again.\n"
            );
            for w in &self.written {
                let _ = writeln!(s, "- `worst/{}.toml`: {}", w.scenario, w.why);
            }
        }
        s
    }
}

fn fmt(x: f64) -> String {
    if x.is_finite() { format!("{x:.4}") } else { "not finite".into() }
}

/// Every failing stop, and the worst [`WORST_PER_MEASURE`] by gap, stop ratio and avoidable
/// lock events (each stop once, with every reason; in index order).
fn written(cases: &[Case]) -> Vec<Written> {
    let mut why: std::collections::BTreeMap<u64, Vec<String>> = Default::default();
    for c in cases.iter().filter(|c| c.fails()) {
        let r: Vec<String> =
            Failure::ALL.into_iter().filter(|f| f.holds(&c.outcome)).map(|f| f.describe(&c.outcome)).collect();
        why.entry(c.index).or_default().push(format!("fails: {}", r.join(", ")));
    }
    let mut worst_by = |name: &str, key: &dyn Fn(&Case) -> f64| {
        let mut v: Vec<&Case> = cases.iter().collect();
        // largest first; NaN the largest; ties by index
        v.sort_by(|a, b| key(b).total_cmp(&key(a)).then(a.index.cmp(&b.index)));
        for (rank, c) in v.iter().take(WORST_PER_MEASURE).enumerate() {
            why.entry(c.index).or_default().push(format!("worst {} by {name} ({})", rank + 1, fmt(key(c))));
        }
    };
    worst_by("efficiency gap", &|c| c.outcome.gap_pp);
    worst_by("stop ratio", &|c| c.outcome.stop_ratio);
    worst_by("avoidable lock events", &|c| c.outcome.avoidable_locked_wheel_events as f64);
    why.into_iter()
        .map(|(index, r)| {
            let c = cases.iter().find(|c| c.index == index).expect("a case of the run");
            Written { index, scenario: c.scenario.clone(), why: r.join("; ") }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn clopper_pearson_is_the_exact_bound() {
        // no event in 10 000: 1 − 0.05^(1/10000) = 2.9953e-4 (the target is 3e-4)
        let b = clopper_pearson_upper(0, 10_000, 0.95);
        assert!((b - 2.995_32e-4).abs() < 1e-8, "{b}");
        // the bound p solves P(X <= x | n, p) = 0.05: check it by the binomial sum
        for (x, n) in [(1u64, 100u64), (3, 50), (10, 1000)] {
            let p = clopper_pearson_upper(x, n, 0.95);
            let mut cdf = 0.0;
            let mut term = (1.0 - p).powi(n as i32);
            for k in 0..=x {
                cdf += term;
                term *= (n - k) as f64 / (k + 1) as f64 * p / (1.0 - p);
            }
            assert!((cdf - 0.05).abs() < 1e-9, "x {x} n {n}: P(X <= x) = {cdf} at p = {p}");
        }
        assert_eq!(clopper_pearson_upper(5, 5, 0.95), 1.0);
    }

    #[test]
    fn nearest_rank_quantiles() {
        let v: Vec<f64> = (1..=100).map(f64::from).collect();
        assert_eq!(nearest_rank(&v, 0.5), 50.0);
        assert_eq!(nearest_rank(&v, 0.99), 99.0);
        assert_eq!(nearest_rank(&v[..1], 0.99), 1.0);
        let q = Quantiles::of([3.0, f64::NAN, 1.0, 2.0].into_iter());
        assert!(q.max.is_nan(), "a stop that did not end is the worst");
        assert_eq!(q.p50, 2.0);
        assert_eq!(q.mean, 2.0);
    }
}
