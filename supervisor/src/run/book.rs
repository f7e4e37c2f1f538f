//! The fault book: one [`FaultRecord`] per fault, injected (`--kill`, `--hang`, `--nan`,
//! `--chaos`) or found (a stage that died or hung by itself), from its injection through its
//! detection and restarts to its recovery (the first fresh controller torque after it).

use super::report::FaultRecord;
use crate::faults::{Fault, FaultKind};
use antiskid_shared_types::ipc::Stage;
use std::collections::BTreeMap;

/// The outcome of a fault still being handled.
pub const PENDING: &str = "pending";

/// Every fault of a run.
#[derive(Clone, Debug, Default)]
pub struct FaultBook {
    records: Vec<FaultRecord>,
}

/// The stages that consume what `stage` publishes (who must reject its NaN).
pub fn consumers(stage: Stage) -> &'static [Stage] {
    match stage {
        Stage::Plant => &[Stage::Estimator],
        Stage::Estimator => &[Stage::Identifier, Stage::Nmpc],
        Stage::Identifier => &[Stage::Nmpc],
        Stage::Nmpc => &[Stage::Plant],
    }
}

fn kind_name(k: &FaultKind) -> &'static str {
    match k {
        FaultKind::Kill => "kill",
        FaultKind::Hang { .. } => "hang",
        FaultKind::Nan => "nan",
    }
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
    pub fn fired(&mut self, f: &Fault, step: u64, t_s: f64, outcome: Option<&str>) -> usize {
        let duration_s = match f.kind {
            FaultKind::Hang { duration_s } => Some(duration_s),
            _ => None,
        };
        let detected_by = if f.kind == FaultKind::Nan { "consumers reject the sample (non-finite field)" } else { "" };
        self.push(FaultRecord {
            kind: kind_name(&f.kind).into(),
            stage: f.stage.name().into(),
            at_s: f.at_s,
            duration_s,
            injected_step: step,
            injected_t_s: t_s,
            detected_by: detected_by.into(),
            outcome: outcome.unwrap_or(PENDING).into(),
            ..FaultRecord::default()
        })
    }

    /// A fault whose time the stop never reached.
    pub fn not_fired(&mut self, f: &Fault, last_t_s: f64) {
        self.fired(f, 0, f.at_s, Some(&format!("not fired: the stop ended at {last_t_s:.3} s")));
    }

    /// The record a detection of `stage` at step `step` (time `t_s`) belongs to: `current` (the
    /// fault being handled), or a new one of `kind` (a fault nobody injected), with how and when
    /// it was detected (the first detection counts).
    pub fn detected(
        &mut self,
        current: Option<usize>,
        kind: &str,
        stage: Stage,
        step: u64,
        t_s: f64,
        by: &str,
    ) -> usize {
        let i = current.unwrap_or_else(|| {
            self.push(FaultRecord {
                kind: kind.into(),
                stage: stage.name().into(),
                at_s: t_s,
                injected_step: step,
                injected_t_s: t_s,
                outcome: PENDING.into(),
                ..FaultRecord::default()
            })
        });
        let r = &mut self.records[i];
        if r.detected_t_s.is_none() {
            r.detected_by = by.into();
            r.detected_t_s = Some(t_s.max(r.injected_t_s));
            r.detection_ms = Some((t_s - r.injected_t_s).max(0.0) * 1000.0);
        }
        i
    }

    /// A process of another than this run joined its domain (it can neither publish nor
    /// subscribe: every service admits only the run's own ports).
    pub fn intruder(&mut self, name: &str, pid: u32, step: u64, t_s: f64, outcome: &str) {
        self.push(FaultRecord {
            kind: "intruder".into(),
            stage: name.into(),
            at_s: t_s,
            injected_step: step,
            injected_t_s: t_s,
            detected_by: format!("iceoryx2 node list: a live node of PID {pid}, not a stage of this run"),
            detected_t_s: Some(t_s),
            detection_ms: Some(0.0),
            outcome: outcome.into(),
            ..FaultRecord::default()
        });
    }

    /// A controller command the brake unit's monitor lane refused (the first of a run of them):
    /// the torque, the rule and its bound.
    pub fn refused(&mut self, step: u64, t_s: f64, wheel: &str, rule: &str, torque_nm: f64, bound_nm: f64) {
        self.push(FaultRecord {
            kind: "command refused".into(),
            stage: "nmpc".into(),
            at_s: t_s,
            injected_step: step,
            injected_t_s: t_s,
            detected_by: format!(
                "the brake unit's monitor lane: {torque_nm:.0} N·m on wheel {wheel} breaks its {rule} rule (at most {bound_nm:.0} N·m)"
            ),
            detected_t_s: Some(t_s),
            detection_ms: Some(0.0),
            outcome: "not applied; the brake unit's own law braked until the commands passed again".into(),
            ..FaultRecord::default()
        });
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

    pub fn set_outcome(&mut self, i: usize, outcome: &str) {
        self.records[i].outcome = outcome.into();
    }

    /// The first fresh controller torque after the fault, at `t_s`.
    pub fn recovered(&mut self, i: usize, t_s: f64) {
        let r = &mut self.records[i];
        r.recovered_t_s = Some(t_s);
        r.recovery_ms = Some(((t_s - r.injected_t_s) * 1000.0).max(0.0));
        if r.outcome == PENDING {
            r.outcome = "recovered".into();
        }
    }

    /// The records at the end of the run: a NaN fault is judged by the rejections of its own
    /// consumers (`rejected[stage]`, per stage) and by whether the stop reached it; a fault still
    /// pending was not recovered from.
    pub fn finish(mut self, rejected: &[u64; 4], last_step: u64) -> Vec<FaultRecord> {
        for r in &mut self.records {
            if r.kind == "nan" && r.outcome == PENDING {
                let stage = Stage::ALL.into_iter().find(|s| s.name() == r.stage).expect("a stage name");
                let by: BTreeMap<String, u64> =
                    consumers(stage).iter().map(|c| (c.name().to_string(), rejected[*c as usize])).collect();
                let missed: Vec<&str> = by.iter().filter(|(_, n)| **n == 0).map(|(c, _)| c.as_str()).collect();
                r.outcome = if r.injected_step > last_step {
                    "not fired: the stop ended before its step".into()
                } else if missed.is_empty() {
                    "rejected by its consumers; the last valid sample was used".into()
                } else {
                    format!("NOT rejected by {}", missed.join(", "))
                };
                r.rejected_by = Some(by);
            } else if r.outcome == PENDING {
                r.outcome = "not recovered before the stop".into();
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

    #[test]
    fn an_injected_kill_is_detected_restarted_and_recovered() {
        let mut b = FaultBook::default();
        let i = b.fired(&kill(Stage::Nmpc, 2.0), 400, 2.0, None);
        assert_eq!(b.detected(Some(i), "died", Stage::Nmpc, 400, 2.0, "reaped child"), i);
        b.detected_after_wall(i, 0.4);
        b.restarted(i, Some(12.0));
        b.recovered(i, 2.015);
        let r = &b.finish(&[0; 4], 500)[0];
        assert_eq!((r.kind.as_str(), r.outcome.as_str(), r.restarts), ("kill", "recovered", 1));
        assert_eq!(r.detection_ms, Some(0.0));
        assert!((r.recovery_ms.unwrap() - 15.0).abs() < 1e-9);
        assert_eq!(r.restart_wall_ms, Some(12.0));
    }

    #[test]
    fn a_fault_nobody_injected_gets_a_record_of_its_own_and_the_first_detection_counts() {
        let mut b = FaultBook::default();
        let i = b.detected(None, "hung", Stage::Identifier, 10, 0.05, "output lag");
        assert_eq!(b.detected(Some(i), "hung", Stage::Identifier, 12, 0.06, "killed after a hang"), i);
        let r = &b.records()[0];
        assert_eq!((r.kind.as_str(), r.detected_by.as_str()), ("hung", "output lag"));
        assert_eq!(r.detected_t_s, Some(0.05));
        let out = b.finish(&[0; 4], 100);
        assert_eq!(out[0].outcome, "not recovered before the stop");
    }

    #[test]
    fn a_nan_is_judged_by_its_own_consumers() {
        let nan = |stage| Fault { kind: FaultKind::Nan, stage, at_s: 1.0 };
        let mut b = FaultBook::default();
        b.fired(&nan(Stage::Estimator), 200, 1.0, None);
        b.fired(&nan(Stage::Nmpc), 200, 1.0, None);
        b.fired(&nan(Stage::Plant), 900, 4.5, None);
        // the identifier rejected one sample, the NMPC none; the plant one
        let out = b.finish(&[1, 0, 1, 0], 800);
        assert_eq!(out[0].outcome, "NOT rejected by nmpc");
        assert_eq!(out[0].rejected_by.as_ref().unwrap()["identifier"], 1);
        assert!(out[1].outcome.starts_with("rejected by its consumers"), "{}", out[1].outcome);
        assert!(out[2].outcome.starts_with("not fired"), "{}", out[2].outcome);
    }

    #[test]
    fn a_fault_beyond_the_stop_is_reported_as_not_fired() {
        let mut b = FaultBook::default();
        b.not_fired(&kill(Stage::Nmpc, 1e9), 27.2);
        let r = &b.finish(&[0; 4], 5000)[0];
        assert!(r.outcome.starts_with("not fired"), "{}", r.outcome);
        assert_eq!(r.at_s, 1e9);
    }
}
