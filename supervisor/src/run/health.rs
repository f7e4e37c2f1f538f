//! A stage's health as the supervisor sees it, and the lockstep acknowledgement gate.
//!
//! ```text
//!   Starting ──ready──▶ Up ──no output──▶ Hung ──continues──▶ Up
//!                        │                 │
//!                        └──exits──▶ Dead ◀┘ (killed after services.hang_kill_after_ms)
//!                                     │ policy: restart after a delay   │ policy: no more
//!                                     ▼                                 ▼
//!                                 Restarting ──ready──▶ Up           Exhausted
//!                                     └──dies or not ready──▶ Dead
//! ```
//!
//! In lockstep the supervisor holds the acknowledgement of a trace row (which lets the plant take
//! the next step) until two gates have opened: [`chain_gate`] (every stage before a down one has
//! taken the step the plant took without waiting for a torque), after which the faults and
//! restarts due at the step are carried out, then [`ack_gate`] (no stage starting or restarting,
//! and a stage that continued after a hang has caught up). So what every stage computes depends on the steps, not on
//! how fast the processes happen to run: the same faults give the same trace.

use super::policy::RestartBook;
use antiskid_shared_types::ipc::{Heartbeat, Stage};
use std::time::Instant;

/// The health of a stage.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Health {
    /// Its first process is starting (not ready yet).
    Starting,
    Up,
    /// Alive but not answering.
    Hung,
    /// Its process has exited; the policy has scheduled a restart.
    Dead,
    /// A replacement process has been started and is not ready yet.
    Restarting,
    /// Dead for good: its restart policy is exhausted (or `never`).
    Exhausted,
}

/// When something is due: at a step (lockstep, simulated time) or at a wall-clock instant.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Due {
    Step(u64),
    Wall(Instant),
}

impl Due {
    pub fn reached(&self, step: u64) -> bool {
        match self {
            Due::Step(s) => step >= *s,
            Due::Wall(t) => Instant::now() >= *t,
        }
    }
}

/// The supervisor's bookkeeping of one stage.
#[derive(Clone, Debug)]
pub struct Tracked {
    pub stage: Stage,
    pub health: Health,
    /// Its current (or last) process.
    pub pid: Option<u32>,
    pub policy: RestartBook,
    pub restart_due: Option<Due>,
    /// When its last process died (for the restart's wall time).
    pub died_at: Option<Instant>,
    /// When its current process was started (Starting and Restarting end when it is ready).
    pub spawned_at: Instant,
    pub hung_step: u64,
    pub hung_wall: Instant,
    /// When an injected SIGSTOP hit it (cleared when it continues or is restarted).
    pub stopped_at: Option<Instant>,
    /// The step from which its outputs are expected (it was started or continued then).
    pub up_step: u64,
    /// An injected SIGSTOP ends then.
    pub sigcont_due: Option<Due>,
    /// Lockstep: continued after a hang, it counts as up once it has caught up on this step.
    pub catch_up: Option<u64>,
    /// Index of the fault record being handled.
    pub fault: Option<usize>,
    /// `--nan`: the step whose output its processes corrupt.
    pub corrupt_step: Option<u64>,
    /// Heartbeat figures of the stage's earlier processes.
    pub base: Heartbeat,
    pub last: Heartbeat,
    pub restarts: u32,
}

impl Tracked {
    pub fn new(stage: Stage) -> Self {
        let now = Instant::now();
        Self {
            stage,
            health: Health::Starting,
            pid: None,
            policy: RestartBook::default(),
            restart_due: None,
            died_at: None,
            spawned_at: now,
            hung_step: 0,
            hung_wall: now,
            stopped_at: None,
            up_step: 0,
            sigcont_due: None,
            catch_up: None,
            fault: None,
            corrupt_step: None,
            base: Heartbeat::default(),
            last: Heartbeat::default(),
            restarts: 0,
        }
    }

    pub fn is_up(&self) -> bool {
        self.health == Health::Up
    }

    /// Whether a process of it is being started.
    pub fn starting(&self) -> bool {
        matches!(self.health, Health::Starting | Health::Restarting)
    }

    /// Its process has exited: what it counted joins the earlier processes' figures.
    pub fn died(&mut self, now: Instant) {
        let (b, l) = (&self.base, &self.last);
        self.base = Heartbeat {
            steps: b.steps + l.steps,
            deadline_misses: b.deadline_misses + l.deadline_misses,
            rejected: b.rejected + l.rejected,
            max_latency_ns: b.max_latency_ns.max(l.max_latency_ns),
            overruns: b.overruns + l.overruns,
            ..Heartbeat::default()
        };
        self.last = Heartbeat::default();
        self.health = Health::Dead;
        self.died_at = Some(now);
        self.restart_due = None;
        self.sigcont_due = None;
        self.stopped_at = None;
        self.catch_up = None;
    }

    /// Found hung at step `step`; an injected hang's wall clock runs from its SIGSTOP.
    pub fn hung(&mut self, step: u64) {
        self.health = Health::Hung;
        self.hung_wall = self.stopped_at.unwrap_or_else(Instant::now);
        self.hung_step = step;
    }

    /// A replacement process (`pid`) has been started.
    pub fn respawned(&mut self, pid: u32, now: Instant) {
        self.pid = Some(pid);
        self.health = Health::Restarting;
        self.spawned_at = now;
        self.restart_due = None;
        self.restarts += 1;
        self.policy.attempted(now);
    }

    /// Its process reported ready; its outputs are expected from step `step` on.
    pub fn ready(&mut self, step: u64) {
        self.health = Health::Up;
        self.up_step = step;
        self.stopped_at = None;
        self.sigcont_due = None;
        self.catch_up = None;
    }
}

/// `AckMsg::down_mask`: a bit `1 << Stage` for each stage of the chain that is not up.
pub fn down_mask(stages: &[Tracked]) -> u32 {
    stages.iter().filter(|t| !t.is_up() && t.stage != Stage::Plant).fold(0, |m, t| m | 1 << t.stage as u32)
}

/// What the lockstep acknowledgement waits for.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Gate {
    Open,
    /// The output (or readiness) of this stage.
    WaitFor(Stage),
}

/// Lockstep, before anything else is done after row `row` of a step the plant took without
/// waiting for a torque (a stage was down): every stage before the down one must have taken that
/// step (a stage that fell behind would skip a sample, and what it computes would depend on
/// timing). `out_step[i]`: the newest output step of stage `i`.
pub fn chain_gate(stages: &[Tracked; 4], out_step: &[Option<u64>; 4], row: u64) -> Gate {
    for i in 1..4 {
        if stages[1..=i].iter().all(Tracked::is_up) && out_step[i].is_none_or(|s| s < row) {
            return Gate::WaitFor(stages[i].stage);
        }
    }
    Gate::Open
}

/// Lockstep: whether the acknowledgement may go out: no stage starting or restarting, and a
/// stage that continued after a hang (and every stage after it that is up) has caught up.
pub fn ack_gate(stages: &[Tracked; 4], out_step: &[Option<u64>; 4]) -> Gate {
    if let Some(t) = stages.iter().find(|t| t.starting()) {
        return Gate::WaitFor(t.stage);
    }
    for (i, t) in stages.iter().enumerate() {
        let Some(s) = t.catch_up else { continue };
        for j in i..4 {
            if j > i && !stages[j].is_up() {
                break;
            }
            if out_step[j].is_none_or(|o| o < s) {
                return Gate::WaitFor(stages[j].stage);
            }
        }
    }
    Gate::Open
}

#[cfg(test)]
mod tests {
    use super::*;

    fn all_up() -> [Tracked; 4] {
        Stage::ALL.map(|s| {
            let mut t = Tracked::new(s);
            t.ready(0);
            t
        })
    }

    #[test]
    fn a_starting_or_restarting_stage_holds_the_acknowledgement() {
        let mut st = all_up();
        assert_eq!(ack_gate(&st, &[Some(5); 4]), Gate::Open);
        st[3].died(Instant::now());
        assert_eq!(ack_gate(&st, &[Some(5); 4]), Gate::Open, "a dead stage does not hold it");
        assert_eq!(down_mask(&st), 1 << 3);
        st[3].respawned(42, Instant::now());
        assert_eq!(ack_gate(&st, &[Some(5); 4]), Gate::WaitFor(Stage::Nmpc));
        st[3].ready(6);
        assert_eq!(ack_gate(&st, &[Some(5); 4]), Gate::Open);
        assert_eq!(down_mask(&st), 0);
        assert_eq!(st[3].restarts, 1);
    }

    #[test]
    fn a_down_step_waits_for_the_stages_before_the_down_one() {
        let mut st = all_up();
        st[2].died(Instant::now()); // identifier down
        // the estimator has not taken step 7 yet: wait for it; the NMPC (after the down
        // identifier) is not waited for
        assert_eq!(chain_gate(&st, &[Some(7), Some(6), Some(3), Some(3)], 7), Gate::WaitFor(Stage::Estimator));
        assert_eq!(chain_gate(&st, &[Some(7), Some(7), Some(3), Some(3)], 7), Gate::Open);
    }

    #[test]
    fn a_continued_stage_and_those_after_it_catch_up_first() {
        let mut st = all_up();
        st[1].hung(10);
        st[1].catch_up = Some(19);
        assert_eq!(ack_gate(&st, &[Some(19), Some(10), Some(9), Some(9)]), Gate::WaitFor(Stage::Estimator));
        assert_eq!(ack_gate(&st, &[Some(19), Some(19), Some(9), Some(9)]), Gate::WaitFor(Stage::Identifier));
        assert_eq!(ack_gate(&st, &[Some(19), Some(19), Some(19), Some(18)]), Gate::WaitFor(Stage::Nmpc));
        // a dead NMPC is not waited for
        st[3].died(Instant::now());
        assert_eq!(ack_gate(&st, &[Some(19), Some(19), Some(19), Some(18)]), Gate::Open);
    }

    #[test]
    fn a_death_carries_the_counters_over_to_the_next_process() {
        let mut t = Tracked::new(Stage::Estimator);
        t.ready(0);
        t.last = Heartbeat { steps: 100, rejected: 2, max_latency_ns: 900, ..Heartbeat::default() };
        t.died(Instant::now());
        t.last = Heartbeat { steps: 50, rejected: 1, max_latency_ns: 400, ..Heartbeat::default() };
        t.died(Instant::now());
        assert_eq!((t.base.steps, t.base.rejected, t.base.max_latency_ns), (150, 3, 900));
        assert_eq!(t.health, Health::Dead);
    }
}
