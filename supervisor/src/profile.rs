//! `antiskid run --profile`: where the microseconds of a control step go.
//!
//! Every message carries the publish time of its input, the time its stage took that input and
//! its own publish time (`Header::input_publish_ns`, `received_ns`, `publish_ts_ns`); the NMPC's
//! torque carries the headers of the estimate and the runway result it used, and the plant's
//! trace row the sensor publish time, the time it took the torque and its tick lateness. So the
//! supervisor rebuilds each step's timeline from the trace row alone, after the loop has done
//! its work: the stages only stamp clock readings, nothing allocates or logs on their path. The
//! supervisor records into HDR histograms (hdrhistogram crate, 3 significant digits, 1 ns to
//! 10 s) and writes `latency.json` and `latency.png`.

use antiskid_shared_types::ipc::{COMMAND_FRESH, RowMsg};
use hdrhistogram::Histogram;
use serde::Serialize;

/// The measured quantities, in the order of a step.
pub const NAMES: [&str; 9] = [
    "plant->estimator",
    "estimator",
    "estimator->identifier",
    "identifier",
    "estimator/identifier->nmpc",
    "nmpc",
    "nmpc->plant",
    "end_to_end",
    "plant_tick_lateness",
];

/// What each quantity is (for the JSON).
const KINDS: [&str; 9] = ["hop", "stage", "hop", "stage", "hop", "stage", "hop", "end_to_end", "timer"];

/// Histograms of one run.
pub struct Profile {
    hist: Vec<Histogram<u64>>,
    /// Stage deadlines (ns) for the stage rows and the end-to-end row: latency from the sensor
    /// timestamp over the budget counts as a miss.
    deadlines_ns: [u64; 4],
    misses: [u64; 9],
    /// End-to-end latency over time: (t_s, µs), for the plot.
    pub series: Vec<(f64, f64)>,
    /// Surface changes (t_s), for the plot.
    pub changes: Vec<f64>,
    last_surface: Option<u32>,
    /// The plant's ticks more than 1 ms late (the first [`LATE_TICKS_KEPT`]): where a tail is.
    pub late_ticks: Vec<LateTick>,
}

/// Late ticks kept per run.
pub const LATE_TICKS_KEPT: usize = 64;

/// A plant tick more than 1 ms late.
#[derive(Clone, Copy, Debug, Serialize)]
pub struct LateTick {
    pub step: u64,
    pub t_s: f64,
    pub late_us: f64,
}

/// One quantity's figures (µs).
#[derive(Clone, Debug, Serialize)]
pub struct Figures {
    pub name: String,
    pub kind: String,
    pub count: u64,
    pub p50_us: f64,
    pub p90_us: f64,
    pub p99_us: f64,
    pub p999_us: f64,
    pub max_us: f64,
    /// Stages and end to end: steps over the deadline (latency from the sensor timestamp).
    pub deadline_misses: Option<u64>,
}

impl Profile {
    /// `deadlines_ms`: estimator, identifier, NMPC, plant (end to end).
    pub fn new(deadlines_ms: [f64; 4]) -> Self {
        let hist =
            (0..NAMES.len()).map(|_| Histogram::new_with_bounds(1, 10_000_000_000, 3).expect("valid bounds")).collect();
        Self {
            hist,
            deadlines_ns: deadlines_ms.map(|d| (d * 1e6) as u64),
            misses: [0; 9],
            series: Vec::new(),
            changes: Vec::new(),
            last_surface: None,
            late_ticks: Vec::new(),
        }
    }

    fn rec(&mut self, i: usize, ns: u64) {
        self.hist[i].saturating_record(ns.max(1));
    }

    /// Take one trace row. Only steps with a fresh torque have a whole timeline; the tick
    /// lateness is taken from every row.
    pub fn record(&mut self, m: &RowMsg) {
        if self.last_surface.is_some_and(|s| s != m.body.surface) {
            self.changes.push(m.body.t_s);
        }
        self.last_surface = Some(m.body.surface);
        self.rec(8, m.tick_late_ns);
        if m.tick_late_ns > 1_000_000 && self.late_ticks.len() < LATE_TICKS_KEPT {
            self.late_ticks.push(LateTick {
                step: m.header.step,
                t_s: m.body.t_s,
                late_us: m.tick_late_ns as f64 / 1e3,
            });
        }
        if m.body.command != COMMAND_FRESH || m.torque_received_ns == 0 {
            return;
        }
        let [e, r] = m.inputs;
        let t = m.torque_header;
        let d = |a: u64, b: u64| a.saturating_sub(b);
        let sensor_ts = m.header.sensor_ts_ns;
        self.rec(0, d(e.received_ns, e.input_publish_ns));
        self.rec(1, d(e.publish_ts_ns, e.received_ns));
        self.rec(2, d(r.received_ns, r.input_publish_ns));
        self.rec(3, d(r.publish_ts_ns, r.received_ns));
        self.rec(4, d(t.received_ns, t.input_publish_ns));
        self.rec(5, d(t.publish_ts_ns, t.received_ns));
        self.rec(6, d(m.torque_received_ns, t.publish_ts_ns));
        let e2e = d(m.torque_received_ns, m.sensor_publish_ns);
        self.rec(7, e2e);
        for (slot, (publish, deadline)) in [
            (1, (e.publish_ts_ns, 0)),
            (3, (r.publish_ts_ns, 1)),
            (5, (t.publish_ts_ns, 2)),
            (7, (m.torque_received_ns, 3)),
        ] {
            if d(publish, sensor_ts) > self.deadlines_ns[deadline] {
                self.misses[slot] += 1;
            }
        }
        self.series.push((m.body.t_s, e2e as f64 / 1000.0));
    }

    pub fn figures(&self) -> Vec<Figures> {
        let us = |v: u64| v as f64 / 1000.0;
        NAMES
            .iter()
            .enumerate()
            .map(|(i, n)| {
                let h = &self.hist[i];
                Figures {
                    name: n.to_string(),
                    kind: KINDS[i].to_string(),
                    count: h.len(),
                    p50_us: us(h.value_at_quantile(0.5)),
                    p90_us: us(h.value_at_quantile(0.9)),
                    p99_us: us(h.value_at_quantile(0.99)),
                    p999_us: us(h.value_at_quantile(0.999)),
                    max_us: us(h.max()),
                    deadline_misses: matches!(i, 1 | 3 | 5 | 7).then_some(self.misses[i]),
                }
            })
            .collect()
    }

    /// The histogram of quantity `i` (ns).
    pub fn histogram(&self, i: usize) -> &Histogram<u64> {
        &self.hist[i]
    }

    /// The quantiles of quantity `i` for a CDF plot: (µs, fraction at or below).
    pub fn cdf(&self, i: usize) -> Vec<(f64, f64)> {
        let h = &self.hist[i];
        if h.is_empty() {
            return Vec::new();
        }
        (0..=200).map(|j| j as f64 / 200.0).map(|q| (h.value_at_quantile(q) as f64 / 1000.0, q)).collect()
    }
}

/// `DIR/latency.json`.
#[derive(Serialize)]
pub struct LatencyReport {
    pub mode: String,
    pub what: String,
    pub quantities: Vec<Figures>,
    /// The plant's ticks more than 1 ms late (the first 64).
    pub late_ticks: Vec<LateTick>,
}

#[cfg(test)]
mod tests {
    use super::*;
    use antiskid_shared_types::ipc::Header;

    fn hdr(input_publish: u64, received: u64, publish: u64) -> Header {
        Header { input_publish_ns: input_publish, received_ns: received, publish_ts_ns: publish, ..Header::default() }
    }

    /// A hand-made timeline comes out hop by hop.
    #[test]
    fn a_step_timeline_is_split_into_hops_and_stages() {
        let mut p = Profile::new([0.5, 1.0, 3.0, 4.0]);
        let mut m = RowMsg {
            sensor_publish_ns: 1_000_000,
            torque_received_ns: 1_300_000,
            tick_late_ns: 20_000,
            ..RowMsg::default()
        };
        m.header.sensor_ts_ns = 1_000_000;
        m.body.command = COMMAND_FRESH;
        m.inputs = [hdr(1_000_000, 1_010_000, 1_030_000), hdr(1_030_000, 1_040_000, 1_050_000)];
        m.torque_header = hdr(1_050_000, 1_060_000, 1_280_000);
        p.record(&m);
        let f = p.figures();
        let at = |n: &str| f.iter().find(|x| x.name == n).unwrap().p50_us;
        assert!((at("plant->estimator") - 10.0).abs() < 0.1);
        assert!((at("estimator") - 20.0).abs() < 0.1);
        assert!((at("estimator->identifier") - 10.0).abs() < 0.1);
        assert!((at("identifier") - 10.0).abs() < 0.1);
        assert!((at("estimator/identifier->nmpc") - 10.0).abs() < 0.1);
        assert!((at("nmpc") - 220.0).abs() < 0.5);
        assert!((at("nmpc->plant") - 20.0).abs() < 0.1);
        assert!((at("end_to_end") - 300.0).abs() < 0.5);
        assert!((at("plant_tick_lateness") - 20.0).abs() < 0.1);
        assert_eq!(f.iter().map(|x| x.deadline_misses.unwrap_or(0)).sum::<u64>(), 0);
        // a late row has no timeline, but its tick counts
        let mut late = RowMsg { tick_late_ns: 5_000, ..RowMsg::default() };
        late.body.command = antiskid_shared_types::ipc::COMMAND_LATE;
        p.record(&late);
        let f = p.figures();
        assert_eq!(f[7].count, 1);
        assert_eq!(f[8].count, 2);
    }
}
