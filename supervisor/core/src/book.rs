//! Faults: the ones to inject ([`Fault`]), and the fault book, one [`FaultRecord`] per fault,
//! injected (`--kill`, `--hang`, `--nan`, `--chaos`) or found (a stage that died or hung by
//! itself, an intruder, a refused command), from its injection through its detection and restarts
//! to its [`Outcome`] (recovered: the first fresh controller torque after it).

use crate::{PerStage, Stage};
use serde::{Serialize, Serializer};
use std::collections::BTreeMap;
use std::fmt;

/// What is done to the stage.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
#[serde(tag = "kind", rename_all = "kebab-case")]
pub enum FaultKind {
    /// SIGKILL.
    Kill,
    /// SIGSTOP, then SIGCONT after `duration_s` (simulated time; wall time for the plant).
    Hang { duration_s: f64 },
    /// The stage publishes its output of that step with a NaN in it.
    Nan,
}

/// One fault to inject.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Fault {
    #[serde(flatten)]
    pub kind: FaultKind,
    #[serde(serialize_with = "stage_name")]
    pub stage: Stage,
    /// Simulated time of braking at which it fires.
    pub at_s: f64,
}

fn stage_name<S: Serializer>(s: &Stage, ser: S) -> Result<S::Ok, S::Error> {
    ser.serialize_str(s.name())
}

/// What a fault found (not injected) was.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Found {
    /// Its process exited.
    Died,
    /// It stopped answering.
    Hung,
}

/// The kind of a record.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum RecordKind {
    Kill,
    Hang,
    Nan,
    Died,
    Hung,
    /// A process of another run (or of nobody's) joined the run's domain.
    Intruder,
    /// The brake unit's monitor lane refused a controller command.
    CommandRefused,
}

impl RecordKind {
    pub fn name(self) -> &'static str {
        match self {
            RecordKind::Kill => "kill",
            RecordKind::Hang => "hang",
            RecordKind::Nan => "nan",
            RecordKind::Died => "died",
            RecordKind::Hung => "hung",
            RecordKind::Intruder => "intruder",
            RecordKind::CommandRefused => "command refused",
        }
    }

    /// Whether the run's own flags injected it.
    pub fn injected(self) -> bool {
        matches!(self, RecordKind::Kill | RecordKind::Hang | RecordKind::Nan)
    }

    fn of(kind: &FaultKind) -> Self {
        match kind {
            FaultKind::Kill => RecordKind::Kill,
            FaultKind::Hang { .. } => RecordKind::Hang,
            FaultKind::Nan => RecordKind::Nan,
        }
    }
}

impl From<Found> for RecordKind {
    fn from(f: Found) -> Self {
        match f {
            Found::Died => RecordKind::Died,
            Found::Hung => RecordKind::Hung,
        }
    }
}

impl fmt::Display for RecordKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.pad(self.name())
    }
}

impl Serialize for RecordKind {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_str(self.name())
    }
}

/// How a fault ended (or that it is still being handled).
#[derive(Clone, Debug, Default, PartialEq)]
pub enum Outcome {
    #[default]
    Pending,
    /// Its stage was not up when it was due.
    NotInjected,
    /// The stop ended (at this time, s) before the fault's time.
    NotFired {
        stop_end_s: f64,
    },
    /// A NaN fault whose step the stop did not reach.
    NotFiredBeforeStep,
    /// The plant could not be restarted (why): the run ends.
    Lost {
        reason: String,
    },
    /// A chain stage could not be restarted (why): the brake unit's fallback law finished the stop.
    FallbackFinished {
        reason: String,
    },
    /// An intruder killed, or gone before it could be.
    IntruderKilled,
    IntruderGone,
    /// A refused command: not applied.
    NotApplied,
    Recovered,
    NotRecovered,
    /// A NaN fault its consumers rejected, or the consumers that did not.
    Rejected,
    NotRejectedBy(Vec<Stage>),
}

impl fmt::Display for Outcome {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Outcome::Pending => f.write_str("pending"),
            Outcome::NotInjected => f.write_str("not injected: the stage was not up"),
            Outcome::NotFired { stop_end_s } => write!(f, "not fired: the stop ended at {stop_end_s:.3} s"),
            Outcome::NotFiredBeforeStep => f.write_str("not fired: the stop ended before its step"),
            Outcome::Lost { reason } => f.write_str(reason),
            Outcome::FallbackFinished { reason } => {
                write!(f, "{reason}: the brake unit's fallback law finished the stop")
            }
            Outcome::IntruderKilled => f.write_str("killed (SIGKILL)"),
            Outcome::IntruderGone => f.write_str("gone before it could be killed"),
            Outcome::NotApplied => {
                f.write_str("not applied; the brake unit's own law braked until the commands passed again")
            }
            Outcome::Recovered => f.write_str("recovered"),
            Outcome::NotRecovered => f.write_str("not recovered before the stop"),
            Outcome::Rejected => f.write_str("rejected by its consumers; the last valid sample was used"),
            Outcome::NotRejectedBy(by) => {
                let names: Vec<&str> = by.iter().map(|s| s.name()).collect();
                write!(f, "NOT rejected by {}", names.join(", "))
            }
        }
    }
}

impl Serialize for Outcome {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.collect_str(self)
    }
}

/// One fault with when it was detected and how the loop recovered.
#[derive(Clone, Debug, Serialize)]
pub struct FaultRecord {
    pub kind: RecordKind,
    /// The stage (an intruder: its node's name).
    pub stage: String,
    /// Requested time (s of braking); for a found fault, when it was found.
    pub at_s: f64,
    /// Hang duration asked for (s).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub duration_s: Option<f64>,
    /// First step the fault could affect, and its time.
    pub injected_step: u64,
    pub injected_t_s: f64,
    /// How and when the supervisor noticed (simulated time; and wall time from the injection).
    pub detected_by: String,
    pub detected_t_s: Option<f64>,
    pub detection_ms: Option<f64>,
    pub detection_wall_ms: Option<f64>,
    /// Restarts this fault caused, and the wall time from the death to the new process's
    /// ready heartbeat (dead-node cleanup, delay, spawn, connect).
    pub restarts: u32,
    pub restart_wall_ms: Option<f64>,
    /// First step after the fault with a fresh controller torque applied, and the simulated
    /// time from the injection to it.
    pub recovered_t_s: Option<f64>,
    pub recovery_ms: Option<f64>,
    /// NaN faults: the samples each consumer of the stage rejected during the run (all causes).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub rejected_by: Option<BTreeMap<String, u64>>,
    pub outcome: Outcome,
}

impl FaultRecord {
    fn new(kind: RecordKind, stage: String, at_s: f64, step: u64, t_s: f64) -> Self {
        Self {
            kind,
            stage,
            at_s,
            duration_s: None,
            injected_step: step,
            injected_t_s: t_s,
            detected_by: String::new(),
            detected_t_s: None,
            detection_ms: None,
            detection_wall_ms: None,
            restarts: 0,
            restart_wall_ms: None,
            recovered_t_s: None,
            recovery_ms: None,
            rejected_by: None,
            outcome: Outcome::Pending,
        }
    }

    /// A record detected at once, at `t_s`, with its outcome.
    fn immediate(kind: RecordKind, stage: &str, step: u64, t_s: f64, by: String, outcome: Outcome) -> Self {
        Self {
            detected_by: by,
            detected_t_s: Some(t_s),
            detection_ms: Some(0.0),
            outcome,
            ..Self::new(kind, stage.into(), t_s, step, t_s)
        }
    }
}

/// Every fault of a run.
#[derive(Clone, Debug, Default)]
pub struct FaultBook {
    records: Vec<FaultRecord>,
}

impl FaultBook {
    pub fn records(&self) -> &[FaultRecord] {
        &self.records
    }

    fn push(&mut self, r: FaultRecord) -> usize {
        self.records.push(r);
        self.records.len() - 1
    }

    /// A fault that fires at step `step` (simulated time `t_s`): recorded as pending, or with
    /// `outcome` when it is not carried out.
    pub fn fired(&mut self, f: &Fault, step: u64, t_s: f64, outcome: Option<Outcome>) -> usize {
        let mut r = FaultRecord::new(RecordKind::of(&f.kind), f.stage.name().into(), f.at_s, step, t_s);
        if let FaultKind::Hang { duration_s } = f.kind {
            r.duration_s = Some(duration_s);
        }
        if f.kind == FaultKind::Nan {
            r.detected_by = "consumers reject the sample (non-finite field)".into();
        }
        r.outcome = outcome.unwrap_or_default();
        self.push(r)
    }

    /// A fault whose time the stop never reached.
    pub fn not_fired(&mut self, f: &Fault, last_t_s: f64) {
        self.fired(f, 0, f.at_s, Some(Outcome::NotFired { stop_end_s: last_t_s }));
    }

    /// The record a detection of `stage` at step `step` (time `t_s`) belongs to: `current` (the
    /// fault being handled), or a new one of `kind` (a fault nobody injected), with how and when
    /// it was detected (the first detection counts).
    pub fn detected(
        &mut self,
        current: Option<usize>,
        kind: Found,
        stage: Stage,
        step: u64,
        t_s: f64,
        by: &str,
    ) -> usize {
        let i =
            current.unwrap_or_else(|| self.push(FaultRecord::new(kind.into(), stage.name().into(), t_s, step, t_s)));
        let r = &mut self.records[i];
        if r.detected_t_s.is_none() {
            r.detected_by = by.into();
            r.detected_t_s = Some(t_s.max(r.injected_t_s));
            r.detection_ms = Some((t_s - r.injected_t_s).max(0.0) * 1000.0);
        }
        i
    }

    /// A process of another than this run joined its domain (it can neither publish nor
    /// subscribe: every service admits only the run's own ports); `killed`: by the supervisor.
    pub fn intruder(&mut self, name: &str, pid: u32, step: u64, t_s: f64, killed: bool) {
        let by = format!("iceoryx2 node list: a live node of PID {pid}, not a stage of this run");
        let outcome = if killed { Outcome::IntruderKilled } else { Outcome::IntruderGone };
        self.push(FaultRecord::immediate(RecordKind::Intruder, name, step, t_s, by, outcome));
    }

    /// A controller command the brake unit's monitor lane refused (the first of a run of them):
    /// the torque, the rule and its bound.
    pub fn refused(&mut self, step: u64, t_s: f64, wheel: &str, rule: &str, torque_nm: f64, bound_nm: f64) {
        let by = format!(
            "the brake unit's monitor lane: {torque_nm:.0} N·m on wheel {wheel} breaks its {rule} rule (at most {bound_nm:.0} N·m)"
        );
        self.push(FaultRecord::immediate(RecordKind::CommandRefused, "nmpc", step, t_s, by, Outcome::NotApplied));
    }

    /// The wall time from the injection to the detection (kept from the first call).
    pub fn detected_after_wall(&mut self, i: usize, ms: f64) {
        self.records[i].detection_wall_ms.get_or_insert(ms);
    }

    /// A replacement process of the stage is up, `wall_ms` after the death.
    pub fn restarted(&mut self, i: usize, wall_ms: Option<f64>) {
        let r = &mut self.records[i];
        r.restarts += 1;
        r.restart_wall_ms = wall_ms.or(r.restart_wall_ms);
    }

    pub fn set_outcome(&mut self, i: usize, outcome: Outcome) {
        self.records[i].outcome = outcome;
    }

    /// The first fresh controller torque after the fault, at `t_s`.
    pub fn recovered(&mut self, i: usize, t_s: f64) {
        let r = &mut self.records[i];
        r.recovered_t_s = Some(t_s);
        r.recovery_ms = Some(((t_s - r.injected_t_s) * 1000.0).max(0.0));
        if r.outcome == Outcome::Pending {
            r.outcome = Outcome::Recovered;
        }
    }

    /// The records at the end of the run: a NaN fault is judged by the rejections of its own
    /// consumers (`rejected`, per stage) and by whether the stop reached it; a fault still
    /// pending was not recovered from.
    pub fn finish(mut self, rejected: &PerStage<u64>, last_step: u64) -> Vec<FaultRecord> {
        for r in &mut self.records {
            if r.kind == RecordKind::Nan && r.outcome == Outcome::Pending {
                let stage: Stage = r.stage.parse().expect("a NaN fault's record names its stage");
                let consumers = stage.consumers();
                r.rejected_by = Some(consumers.iter().map(|c| (c.name().to_string(), rejected[*c])).collect());
                let mut missed: Vec<Stage> = consumers.iter().copied().filter(|c| rejected[*c] == 0).collect();
                missed.sort_by_key(|c| c.name());
                r.outcome = if r.injected_step > last_step {
                    Outcome::NotFiredBeforeStep
                } else if missed.is_empty() {
                    Outcome::Rejected
                } else {
                    Outcome::NotRejectedBy(missed)
                };
            } else if r.outcome == Outcome::Pending {
                r.outcome = Outcome::NotRecovered;
            }
        }
        self.records
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn kill(stage: Stage, at_s: f64) -> Fault {
        Fault { kind: FaultKind::Kill, stage, at_s }
    }

    fn rejected(by: [u64; 4]) -> PerStage<u64> {
        let mut p = PerStage::default();
        for (s, n) in Stage::ALL.into_iter().zip(by) {
            p[s] = n;
        }
        p
    }

    #[test]
    fn an_injected_kill_is_detected_restarted_and_recovered() {
        let mut b = FaultBook::default();
        let i = b.fired(&kill(Stage::Nmpc, 2.0), 400, 2.0, None);
        assert_eq!(b.detected(Some(i), Found::Died, Stage::Nmpc, 400, 2.0, "reaped child"), i);
        b.detected_after_wall(i, 0.4);
        b.restarted(i, Some(12.0));
        b.recovered(i, 2.015);
        let r = &b.finish(&rejected([0; 4]), 500)[0];
        assert_eq!((r.kind, &r.outcome, r.restarts), (RecordKind::Kill, &Outcome::Recovered, 1));
        assert_eq!(r.detection_ms, Some(0.0));
        assert!((r.recovery_ms.unwrap() - 15.0).abs() < 1e-9);
        assert_eq!(r.restart_wall_ms, Some(12.0));
    }

    #[test]
    fn a_fault_nobody_injected_gets_a_record_of_its_own_and_the_first_detection_counts() {
        let mut b = FaultBook::default();
        let i = b.detected(None, Found::Hung, Stage::Identifier, 10, 0.05, "output lag");
        assert_eq!(b.detected(Some(i), Found::Hung, Stage::Identifier, 12, 0.06, "killed after a hang"), i);
        let r = &b.records()[0];
        assert_eq!((r.kind, r.detected_by.as_str()), (RecordKind::Hung, "output lag"));
        assert_eq!(r.detected_t_s, Some(0.05));
        let out = b.finish(&rejected([0; 4]), 100);
        assert_eq!(out[0].outcome.to_string(), "not recovered before the stop");
    }

    #[test]
    fn a_nan_is_judged_by_its_own_consumers() {
        let nan = |stage| Fault { kind: FaultKind::Nan, stage, at_s: 1.0 };
        let mut b = FaultBook::default();
        b.fired(&nan(Stage::Estimator), 200, 1.0, None);
        b.fired(&nan(Stage::Nmpc), 200, 1.0, None);
        b.fired(&nan(Stage::Plant), 900, 4.5, None);
        // the identifier rejected one sample, the NMPC none; the plant one
        let out = b.finish(&rejected([1, 0, 1, 0]), 800);
        assert_eq!(out[0].outcome.to_string(), "NOT rejected by nmpc");
        assert_eq!(out[0].rejected_by.as_ref().unwrap()["identifier"], 1);
        assert!(out[1].outcome.to_string().starts_with("rejected by its consumers"), "{}", out[1].outcome);
        assert_eq!(out[2].outcome, Outcome::NotFiredBeforeStep);
    }

    #[test]
    fn a_fault_beyond_the_stop_is_reported_as_not_fired() {
        let mut b = FaultBook::default();
        b.not_fired(&kill(Stage::Nmpc, 1e9), 27.2);
        let r = &b.finish(&rejected([0; 4]), 5000)[0];
        assert_eq!(r.outcome.to_string(), "not fired: the stop ended at 27.200 s");
        assert_eq!(r.at_s, 1e9);
    }

    #[test]
    fn records_serialize_their_kind_and_outcome_as_the_summary_has_them() {
        let mut b = FaultBook::default();
        b.refused(10, 0.05, "lo", "capacity", 1e12, 9000.0);
        b.intruder("ghost", 77, 11, 0.055, true);
        let i = b.detected(None, Found::Died, Stage::Nmpc, 12, 0.06, "reaped child");
        b.set_outcome(i, Outcome::FallbackFinished { reason: "not restarted (restart = never)".into() });
        let json = serde_json::to_string(&b.finish(&rejected([0; 4]), 100)).unwrap();
        assert!(
            json.contains("\"kind\":\"command refused\"") && json.contains("\"outcome\":\"killed (SIGKILL)\""),
            "{json}"
        );
        assert!(json.contains("\"kind\":\"died\""), "{json}");
        assert!(json.contains("not restarted (restart = never): the brake unit's fallback law finished the stop"));
    }
}
