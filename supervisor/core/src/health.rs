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

impl StageState {
    /// Lockstep, before step `k` (simulated time): whether an injected hang of this chain stage
    /// ends now (the driver continues it: SIGCONT), a hung stage then catching up on step `k − 1`
    /// (simulated time waits for it, so what it computes does not depend on timing); and a stage
    /// found hung that answers again by itself (its output of step `k − 1` is in) is up again.
    pub fn lockstep_hang_due(&mut self, k: u64, now: Time) -> bool {
        let cont = self.hang_ends(k, now);
        if cont && self.health == Health::Hung {
            self.catch_up = Some(k - 1);
        }
        let answered = self.out_step.is_some_and(|s| s + 1 >= k);
        if self.health == Health::Hung && self.sigcont_due.is_none() && self.catch_up.is_none() && answered {
            self.health = Health::Up;
        }
        cont
    }

    /// On the supervisor's clock (realtime, and the plant's in either mode): whether an injected
    /// hang ends now (the driver continues it); its outputs are expected from step `k` on.
    pub fn wall_hang_due(&mut self, k: u64, now: Time) -> bool {
        let cont = self.hang_ends(k, now);
        if cont {
            self.up_step = k;
        }
        cont
    }

    /// Whether an injected hang ends at step `k`, time `now`; if so it is over (no longer
    /// stopped, nothing more due).
    fn hang_ends(&mut self, k: u64, now: Time) -> bool {
        let ends = self.sigcont_due.is_some_and(|d| d.reached(k, now));
        if ends {
            self.sigcont_due = None;
            self.stopped_at = None;
        }
        ends
    }

    /// Lockstep: hung for `kill_steps` steps or more (the driver kills it; its policy decides).
    pub fn hung_for_steps(&self, k: u64, kill_steps: u64) -> bool {
        self.health == Health::Hung && k.saturating_sub(self.hung_step) >= kill_steps
    }

    /// On the supervisor's clock: hung for longer than `kill_after`.
    pub fn hung_for(&self, now: Time, kill_after: std::time::Duration) -> bool {
        self.health == Health::Hung && now.since(self.hung_at) > kill_after
    }

    /// Whether its restart is due at step `k`, time `now`, among the restarts due by steps
    /// (`by_step`) or by the clock.
    pub fn restart_is_due(&self, k: u64, now: Time, by_step: bool) -> bool {
        self.health == Health::Dead && self.restart_due.is_some_and(|d| d.is_step() == by_step && d.reached(k, now))
    }
}

/// When a restart the policy grants after `delay_ms` is due, decided at step `k`, time `now`:
/// in lockstep a chain stage's after the start waits in simulated time, at least a step (the
/// brake unit brakes on meanwhile, and the same faults give the same trace); the plant's, and
/// every restart before the start or in realtime, on the supervisor's clock.
pub fn restart_due(delay_ms: f64, stage: Stage, lockstep: bool, started: bool, k: u64, dt: f64, now: Time) -> Due {
    if lockstep && stage != Stage::Plant && started {
        Due::Step(k + ((delay_ms / 1000.0 / dt).ceil() as u64).max(1))
    } else {
        Due::At(now + std::time::Duration::from_secs_f64(delay_ms / 1000.0))
    }
}

/// When an injected hang of `duration_s` that starts at step `k`, time `now`, ends: in lockstep a
/// chain stage's after that many steps; the plant's (whose hang stops simulated time) and every
/// realtime one's on the supervisor's clock.
pub fn hang_end(duration_s: f64, stage: Stage, lockstep: bool, k: u64, dt: f64, now: Time) -> Due {
    if lockstep && stage != Stage::Plant {
        Due::Step(k + (duration_s / dt).round() as u64)
    } else {
        Due::At(now + std::time::Duration::from_secs_f64(duration_s))
    }
}

/// A fresh controller torque applied at `t_s`: each stage that is up and not waiting for the
/// end of an injected hang has recovered from the fault it was handling.
pub fn book_recovery(stages: &mut PerStage<StageState>, book: &mut crate::FaultBook, t_s: f64) {
    for (_, t) in stages.iter_mut().filter(|(_, t)| t.is_up() && t.sigcont_due.is_none()) {
        if let Some(i) = t.fault.take() {
            book.recovered(i, t_s);
        }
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
    use std::time::Duration;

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
    fn lockstep_a_hang_ends_in_steps_and_the_continued_stage_catches_up_on_the_step_before() {
        let mut st = all_up();
        let t = &mut st[Stage::Identifier];
        t.stopped_at = Some(Time::ZERO);
        t.sigcont_due = Some(hang_end(0.05, Stage::Identifier, true, 100, 0.005, Time::ZERO));
        assert_eq!(t.sigcont_due, Some(Due::Step(110)));
        t.hung(102, Time::from_millis(30));
        assert_eq!(t.hung_at, Time::ZERO, "an injected hang counts from its SIGSTOP");
        assert!(!t.lockstep_hang_due(109, Time::from_millis(1e6 as u64)), "wall time does not end it");
        assert!(t.lockstep_hang_due(110, Time::ZERO));
        assert_eq!((t.catch_up, t.health, t.stopped_at), (Some(109), Health::Hung, None));
        assert_eq!(ack_gate(&st), Gate::WaitFor(Stage::Identifier), "it catches up before the next step");
    }

    #[test]
    fn a_stage_found_hung_that_answers_again_is_up_and_one_that_does_not_is_killed_in_time() {
        let mut t = StageState::new(Stage::Nmpc, Time::ZERO);
        t.ready(0);
        t.hung(50, Time::from_millis(250));
        t.out_step = Some(49);
        assert!(!t.lockstep_hang_due(51, Time::ZERO));
        assert_eq!(t.health, Health::Hung);
        assert!(!t.hung_for_steps(149, 100) && t.hung_for_steps(150, 100));
        assert!(!t.hung_for(Time::from_millis(750), Duration::from_millis(500)));
        assert!(t.hung_for(Time::from_millis(751), Duration::from_millis(500)));
        t.out_step = Some(51);
        t.lockstep_hang_due(52, Time::ZERO);
        assert_eq!(t.health, Health::Up);
    }

    #[test]
    fn restarts_wait_in_simulated_time_only_for_chain_stages_in_a_started_lockstep_run() {
        let now = Time::from_millis(10);
        assert_eq!(restart_due(10.0, Stage::Nmpc, true, true, 100, 0.005, now), Due::Step(102));
        assert_eq!(restart_due(0.0, Stage::Nmpc, true, true, 100, 0.005, now), Due::Step(101), "at least a step");
        assert_eq!(restart_due(10.0, Stage::Plant, true, true, 100, 0.005, now), Due::At(Time::from_millis(20)));
        assert_eq!(restart_due(10.0, Stage::Nmpc, true, false, 0, 0.005, now), Due::At(Time::from_millis(20)));
        assert_eq!(restart_due(10.0, Stage::Nmpc, false, true, 100, 0.005, now), Due::At(Time::from_millis(20)));
        let mut t = StageState::new(Stage::Nmpc, Time::ZERO);
        t.died(Time::ZERO);
        t.restart_due = Some(Due::Step(102));
        assert!(!t.restart_is_due(101, now, true) && t.restart_is_due(102, now, true));
        assert!(!t.restart_is_due(102, now, false), "a restart due by steps is not one due by the clock");
    }

    #[test]
    fn recovery_is_booked_for_the_stages_up_and_not_still_in_an_injected_hang() {
        let mut st = all_up();
        let mut book = crate::FaultBook::default();
        let f = crate::Fault { kind: crate::FaultKind::Kill, stage: Stage::Nmpc, at_s: 1.0 };
        st[Stage::Nmpc].fault = Some(book.fired(&f, 200, 1.0, None));
        let h = crate::Fault { kind: crate::FaultKind::Hang { duration_s: 0.1 }, stage: Stage::Estimator, at_s: 1.0 };
        st[Stage::Estimator].fault = Some(book.fired(&h, 200, 1.0, None));
        st[Stage::Estimator].sigcont_due = Some(Due::Step(220));
        st[Stage::Nmpc].died(Time::ZERO);
        book_recovery(&mut st, &mut book, 1.005);
        assert!(st[Stage::Nmpc].fault.is_some() && st[Stage::Estimator].fault.is_some(), "neither is back");
        st[Stage::Nmpc].ready(202);
        book_recovery(&mut st, &mut book, 1.015);
        assert_eq!(st[Stage::Nmpc].fault, None);
        assert_eq!(book.records()[0].recovered_t_s, Some(1.015));
        assert!(st[Stage::Estimator].fault.is_some(), "still stopped");
    }

    #[test]
    fn a_due_instant_is_reached_at_it_and_a_due_step_at_it() {
        assert!(Due::At(Time::from_millis(5)).reached(0, Time::from_millis(5)));
        assert!(!Due::At(Time::from_millis(5)).reached(1000, Time::from_millis(4)));
        assert!(Due::Step(7).reached(7, Time::ZERO) && !Due::Step(7).reached(6, Time::from_millis(1e6 as u64)));
    }
}
