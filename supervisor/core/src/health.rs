//! A stage's health as the supervisor sees it, its state of one stage, and the lockstep
//! acknowledgement gates.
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
//! and a stage that continued after a hang has caught up). So what every stage computes depends
//! on the steps, not on how fast the processes happen to run: the same faults give the same
//! trace.

use crate::policy::RestartBook;
use crate::{PerStage, Stage, Time};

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

/// When something is due: at a step (lockstep, simulated time) or at an instant of the
/// supervisor's clock.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Due {
    Step(u64),
    At(Time),
}

impl Due {
    /// Whether it is due at step `step`, time `now`.
    pub fn reached(&self, step: u64, now: Time) -> bool {
        match self {
            Due::Step(s) => step >= *s,
            Due::At(t) => now >= *t,
        }
    }

    pub fn is_step(&self) -> bool {
        matches!(self, Due::Step(_))
    }
}

/// What a stage's process counts and reports in its heartbeats.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Counters {
    pub steps: u64,
    pub deadline_misses: u64,
    pub rejected: u64,
    pub max_latency_ns: u64,
    pub overruns: u64,
}

impl Counters {
    /// What two processes of a stage counted, one after the other.
    pub fn then(&self, later: &Counters) -> Counters {
        Counters {
            steps: self.steps + later.steps,
            deadline_misses: self.deadline_misses + later.deadline_misses,
            rejected: self.rejected + later.rejected,
            max_latency_ns: self.max_latency_ns.max(later.max_latency_ns),
            overruns: self.overruns + later.overruns,
        }
    }
}

/// The supervisor's state of one stage.
#[derive(Clone, Debug)]
pub struct StageState {
    pub stage: Stage,
    pub health: Health,
    /// Its current (or last) process.
    pub pid: Option<u32>,
    pub policy: RestartBook,
    pub restart_due: Option<Due>,
    /// When its last process died (for the restart's wall time).
    pub died_at: Option<Time>,
    /// When its current process was started (Starting and Restarting end when it is ready).
    pub spawned_at: Time,
    pub hung_step: u64,
    pub hung_at: Time,
    /// When an injected SIGSTOP hit it (cleared when it continues or is restarted).
    pub stopped_at: Option<Time>,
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
    /// What its earlier processes counted, and its current process's last heartbeat.
    pub base: Counters,
    pub last: Counters,
    pub restarts: u32,
    /// The newest step of its output (plant: sensor sample; estimator: estimate; identifier:
    /// runway result; NMPC: torque).
    pub out_step: Option<u64>,
    /// Its last heartbeat, and whether it is in a silent episode (a missed heartbeat deadline).
    pub last_beat: Time,
    pub silent: bool,
    /// Realtime: since when its output has lagged its input.
    pub behind_since: Option<Time>,
    /// Realtime: a lagging stage's CPU time and when it was read.
    pub rt_probe: Option<(u64, Time)>,
}

impl StageState {
    pub fn new(stage: Stage, now: Time) -> Self {
        Self {
            stage,
            health: Health::Starting,
            pid: None,
            policy: RestartBook::default(),
            restart_due: None,
            died_at: None,
            spawned_at: now,
            hung_step: 0,
            hung_at: now,
            stopped_at: None,
            up_step: 0,
            sigcont_due: None,
            catch_up: None,
            fault: None,
            corrupt_step: None,
            base: Counters::default(),
            last: Counters::default(),
            restarts: 0,
            out_step: None,
            last_beat: now,
            silent: false,
            behind_since: None,
            rt_probe: None,
        }
    }

    pub fn is_up(&self) -> bool {
        self.health == Health::Up
    }

    /// Whether a process of it is being started.
    pub fn starting(&self) -> bool {
        matches!(self.health, Health::Starting | Health::Restarting)
    }

    /// Whether its output of step `step` (or a later one) is in.
    pub fn has_output(&self, step: u64) -> bool {
        self.out_step.is_some_and(|s| s >= step)
    }

    /// Everything its processes counted.
    pub fn counted(&self) -> Counters {
        self.base.then(&self.last)
    }

    /// Its process has exited: what it counted joins the earlier processes' figures.
    pub fn died(&mut self, now: Time) {
        self.base = self.counted();
        self.last = Counters::default();
        self.health = Health::Dead;
        self.died_at = Some(now);
        self.restart_due = None;
        self.sigcont_due = None;
        self.stopped_at = None;
        self.catch_up = None;
    }

    /// Found hung at step `step`, time `now`; an injected hang's clock runs from its SIGSTOP.
    pub fn hung(&mut self, step: u64, now: Time) {
        self.health = Health::Hung;
        self.hung_at = self.stopped_at.unwrap_or(now);
        self.hung_step = step;
    }

    /// A replacement process (`pid`) has been started at `now`.
    pub fn respawned(&mut self, pid: u32, now: Time) {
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
pub fn down_mask(stages: &PerStage<StageState>) -> u32 {
    Stage::CHAIN.into_iter().filter(|s| !stages[*s].is_up()).fold(0, |m, s| m | 1 << s as u32)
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
/// timing).
pub fn chain_gate(stages: &PerStage<StageState>, row: u64) -> Gate {
    for (i, s) in Stage::CHAIN.into_iter().enumerate() {
        if Stage::CHAIN[..=i].iter().all(|c| stages[*c].is_up()) && !stages[s].has_output(row) {
            return Gate::WaitFor(s);
        }
    }
    Gate::Open
}

/// Lockstep: whether the acknowledgement may go out: no stage starting or restarting, and a
/// stage that continued after a hang (and every stage after it that is up) has caught up.
pub fn ack_gate(stages: &PerStage<StageState>) -> Gate {
    if let Some(t) = stages.values().find(|t| t.starting()) {
        return Gate::WaitFor(t.stage);
    }
    for (i, t) in stages.values().enumerate() {
        let Some(s) = t.catch_up else { continue };
        for (j, later) in Stage::ALL.into_iter().enumerate().skip(i) {
            if j > i && !stages[later].is_up() {
                break;
            }
            if !stages[later].has_output(s) {
                return Gate::WaitFor(later);
            }
        }
    }
    Gate::Open
}

#[cfg(test)]
mod tests {
    use super::*;

    fn all_up() -> PerStage<StageState> {
        PerStage::from_fn(|s| {
            let mut t = StageState::new(s, Time::ZERO);
            t.ready(0);
            t
        })
    }

    fn outputs(st: &mut PerStage<StageState>, steps: [u64; 4]) {
        for ((_, t), s) in st.iter_mut().zip(steps) {
            t.out_step = Some(s);
        }
    }

    #[test]
    fn a_starting_or_restarting_stage_holds_the_acknowledgement() {
        let mut st = all_up();
        outputs(&mut st, [5; 4]);
        assert_eq!(ack_gate(&st), Gate::Open);
        st[Stage::Nmpc].died(Time::ZERO);
        assert_eq!(ack_gate(&st), Gate::Open, "a dead stage does not hold it");
        assert_eq!(down_mask(&st), 1 << 3);
        st[Stage::Nmpc].respawned(42, Time::ZERO);
        assert_eq!(ack_gate(&st), Gate::WaitFor(Stage::Nmpc));
        st[Stage::Nmpc].ready(6);
        assert_eq!(ack_gate(&st), Gate::Open);
        assert_eq!(down_mask(&st), 0);
        assert_eq!(st[Stage::Nmpc].restarts, 1);
    }

    #[test]
    fn a_down_step_waits_for_the_stages_before_the_down_one() {
        let mut st = all_up();
        st[Stage::Identifier].died(Time::ZERO);
        // the estimator has not taken step 7 yet: wait for it; the NMPC (after the down
        // identifier) is not waited for
        outputs(&mut st, [7, 6, 3, 3]);
        assert_eq!(chain_gate(&st, 7), Gate::WaitFor(Stage::Estimator));
        outputs(&mut st, [7, 7, 3, 3]);
        assert_eq!(chain_gate(&st, 7), Gate::Open);
    }

    #[test]
    fn a_continued_stage_and_those_after_it_catch_up_first() {
        let mut st = all_up();
        st[Stage::Estimator].hung(10, Time::ZERO);
        st[Stage::Estimator].catch_up = Some(19);
        outputs(&mut st, [19, 10, 9, 9]);
        assert_eq!(ack_gate(&st), Gate::WaitFor(Stage::Estimator));
        outputs(&mut st, [19, 19, 9, 9]);
        assert_eq!(ack_gate(&st), Gate::WaitFor(Stage::Identifier));
        outputs(&mut st, [19, 19, 19, 18]);
        assert_eq!(ack_gate(&st), Gate::WaitFor(Stage::Nmpc));
        // a dead NMPC is not waited for
        st[Stage::Nmpc].died(Time::ZERO);
        assert_eq!(ack_gate(&st), Gate::Open);
    }

    #[test]
    fn a_death_carries_the_counters_over_to_the_next_process() {
        let mut t = StageState::new(Stage::Estimator, Time::ZERO);
        t.ready(0);
        t.last = Counters { steps: 100, rejected: 2, max_latency_ns: 900, ..Counters::default() };
        t.died(Time::ZERO);
        t.last = Counters { steps: 50, rejected: 1, max_latency_ns: 400, ..Counters::default() };
        t.died(Time::ZERO);
        assert_eq!((t.base.steps, t.base.rejected, t.base.max_latency_ns), (150, 3, 900));
        assert_eq!(t.health, Health::Dead);
    }

    #[test]
    fn a_due_instant_is_reached_at_it_and_a_due_step_at_it() {
        assert!(Due::At(Time::from_millis(5)).reached(0, Time::from_millis(5)));
        assert!(!Due::At(Time::from_millis(5)).reached(1000, Time::from_millis(4)));
        assert!(Due::Step(7).reached(7, Time::ZERO) && !Due::Step(7).reached(6, Time::from_millis(1e6 as u64)));
    }
}
