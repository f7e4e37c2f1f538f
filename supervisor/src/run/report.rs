//! What a run reports about its processes: the per-stage status, the faults and the table.

use antiskid_shared_types::ipc::Heartbeat;
use antiskid_supervisor_core::Counters;
use antiskid_supervisor_core::book::RecordKind;

/// What each stage reported in its last heartbeat, and what the supervisor saw.
#[derive(Clone, Debug, Default, serde::Serialize)]
pub struct StageStatus {
    pub stage: String,
    /// The scheduling policy (`fifo`, `other`, ...) and real-time priority its process ran at,
    /// as the stage read them back from the kernel (its last heartbeat's).
    pub policy: String,
    pub priority: u32,
    pub steps: u64,
    pub deadline_misses: u64,
    pub rejected: u64,
    pub max_latency_us: f64,
    pub last_compute_us: f64,
    /// Plant only: periods skipped because it woke too late.
    pub overruns: u64,
    /// Times the supervisor found the stage silent for longer than the heartbeat timeout.
    pub silent_episodes: u64,
    /// Times the supervisor restarted the stage.
    pub restarts: u32,
}

impl StageStatus {
    /// Take the figures of a heartbeat. Counters of a restarted stage start again from zero:
    /// what its earlier processes counted is kept in `base`.
    pub fn update(&mut self, h: &Heartbeat, base: &Counters) {
        let all = base.then(&super::counters(h));
        self.steps = all.steps;
        self.deadline_misses = all.deadline_misses;
        self.rejected = all.rejected;
        self.max_latency_us = all.max_latency_ns as f64 / 1000.0;
        self.last_compute_us = h.last_compute_ns as f64 / 1000.0;
        self.overruns = all.overruns;
        self.policy = antiskid_runtime::sched::policy_name(h.sched_policy);
        self.priority = h.sched_priority;
    }
}

pub use antiskid_supervisor_core::FaultRecord;

/// The multi-process part of a run's report.
#[derive(Clone, Debug, Default, serde::Serialize)]
pub struct RunReport {
    pub mode: String,
    pub prefix: String,
    pub wall_s: f64,
    pub stages: Vec<StageStatus>,
    /// Steps whose torque came late or not at all (the last valid one was held).
    pub late_commands: u64,
    /// Steps in periods the plant skipped.
    pub skipped_periods: u64,
    /// Steps the plant did not wait for a torque because a stage of the chain was down.
    pub down_steps: u64,
    /// Trace rows that never reached the supervisor.
    pub missing_rows: u64,
    /// Fresh controller commands the brake unit's monitor lane refused.
    pub monitor_refusals: u64,
    /// Whether Ctrl-C/SIGTERM ended the run before the stop.
    pub interrupted: bool,
    pub faults: Vec<FaultRecord>,
    /// Whether the stop completed degraded, and why ([`RunReport::degradation`]); a degraded
    /// stop nobody injected a fault into exits with code 3.
    pub degraded: bool,
    pub degraded_why: Vec<String>,
}

impl RunReport {
    /// Why a completed stop counts as degraded (empty: it does not): steps the brake unit's
    /// fallback law braked (`fallback_steps`, from the trace), periods the plant skipped, torque
    /// commands late or missing, trace rows lost, commands the monitor lane refused, and every
    /// fault nobody injected (a stage that died or hung by itself, an intruder) with its
    /// outcome (a stage lost for good says "not recovered").
    pub fn degradation(&self, fallback_steps: u64) -> Vec<String> {
        let mut why = Vec::new();
        let mut count = |n: u64, what: &str| {
            if n > 0 {
                why.push(format!("{n} {what}"));
            }
        };
        count(fallback_steps, "steps braked by the brake unit's fallback law");
        count(self.skipped_periods, "steps in periods the plant skipped");
        count(self.late_commands, "torque commands late or missing");
        count(self.missing_rows, "trace rows lost");
        count(self.monitor_refusals, "commands refused by the brake unit's monitor");
        for f in self.faults.iter().filter(|f| !f.kind.injected() && f.kind != RecordKind::CommandRefused) {
            why.push(format!("{} {} at {:.3} s: {}", f.stage, f.kind, f.at_s, f.outcome));
        }
        why
    }

    /// Set [`RunReport::degraded`] and its reasons.
    pub fn judge(&mut self, fallback_steps: u64) {
        self.degraded_why = self.degradation(fallback_steps);
        self.degraded = !self.degraded_why.is_empty();
    }

    /// The per-stage status table printed at the end of a run.
    pub fn table(&self) -> String {
        let mut s = format!(
            "  {:<11}{:>9}{:>8}{:>10}{:>10}{:>14}{:>12}{:>10}{:>10}\n",
            "stage", "sched", "steps", "misses", "rejected", "max lat. µs", "overruns", "silent", "restarts"
        );
        for st in &self.stages {
            let sched = if st.priority > 0 { format!("{} {}", st.policy, st.priority) } else { st.policy.clone() };
            s += &format!(
                "  {:<11}{:>9}{:>8}{:>10}{:>10}{:>14.1}{:>12}{:>10}{:>10}\n",
                st.stage,
                sched,
                st.steps,
                st.deadline_misses,
                st.rejected,
                st.max_latency_us,
                st.overruns,
                st.silent_episodes,
                st.restarts
            );
        }
        s += &format!(
            "  {} mode, run prefix {}, wall time {:.2} s; {} late torque commands, {} skipped periods, {} steps with a stage down, {} missing rows, {} commands refused by the brake unit's monitor\n",
            self.mode,
            self.prefix,
            self.wall_s,
            self.late_commands,
            self.skipped_periods,
            self.down_steps,
            self.missing_rows,
            self.monitor_refusals
        );
        if !self.faults.is_empty() {
            s += &format!(
                "  {:<6}{:<12}{:>8}{:>11}{:>13}{:>10}{:>14}{:>13}  {}\n",
                "fault",
                "stage",
                "at s",
                "detect ms",
                "detect wall",
                "restarts",
                "restart wall",
                "recovery ms",
                "outcome"
            );
            let f = |x: Option<f64>| x.map_or("-".to_string(), |v| format!("{v:.1}"));
            for r in &self.faults {
                s += &format!(
                    "  {:<6}{:<12}{:>8.3}{:>11}{:>13}{:>10}{:>14}{:>13}  {}\n",
                    r.kind,
                    r.stage,
                    r.at_s,
                    f(r.detection_ms),
                    f(r.detection_wall_ms),
                    r.restarts,
                    f(r.restart_wall_ms),
                    f(r.recovery_ms),
                    r.outcome
                );
            }
        }
        s
    }
}
