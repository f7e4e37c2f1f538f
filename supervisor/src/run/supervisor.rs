//! The supervisor's loop. Each turn: take what came in (rows, heartbeats, the stages' outputs,
//! snapshots), find deaths, handle the rows in order (with the faults and restarts due at each),
//! release a held acknowledgement when its gate opens, do what is due by wall time, find hangs,
//! and sleep until the next row, a missed heartbeat deadline or a few milliseconds.

use super::children::{Children, Launcher};
use super::report::{RunReport, StageStatus};
use super::{Observers, Ports, RunError, RunResult, counters, failed, restart_rule};
use antiskid_config::Config;
use antiskid_pipeline::{BrakeMode, CommandKind, Row, Run};
use antiskid_runtime::stage::Mode;
use antiskid_runtime::watch::{Waiter, Watch, Woke};
use antiskid_runtime::wire::Wire;
use antiskid_runtime::{Domain, NodeInfo, NodeWatch};
use antiskid_shared_types::ipc::{
    ACK_CONTROLLER, ACK_ROW, ACK_SKIP, AckMsg, BeatState, Header, PlantSnapshot, RowMsg, START_FRESH, Stage, VALID,
};
use antiskid_supervisor_core::hang;
use antiskid_supervisor_core::health::{self, ack_gate, chain_gate, down_mask};
use antiskid_supervisor_core::{
    Fault, FaultBook, FaultKind, Found, Gate, Health, Outcome, PerStage, StageState, Time, Verdict,
};
use nix::sys::signal::Signal;
use std::collections::VecDeque;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

/// A started stage that has not reported ready after this long is killed and handled as a death.
const READY_TIMEOUT: Duration = Duration::from_secs(10);
/// How soon the nodes are listed again after a change (and how often without inotify).
const NODE_POLL: Duration = Duration::from_millis(200);
/// How often a lockstep ACK_SKIP is sent again while the plant waits for that step's torque.
const SKIP_RESEND: Duration = Duration::from_millis(20);

/// An acknowledgement the supervisor holds back (lockstep; realtime: only the start).
#[derive(Clone, Copy, Debug, PartialEq)]
enum Ack {
    /// The plant may start (at the beginning, or after a restart).
    Start,
    /// Row `step` is recorded. `down`: the plant took it without waiting for a torque;
    /// `prepared`: the chain has taken it and the faults and restarts due are done.
    Row { step: u64, down: bool, prepared: bool },
}

pub(super) struct Supervisor<'a, 'o> {
    cfg: &'a Config,
    mode: Mode,
    dt: f64,
    domain: &'a Domain,
    ports: &'a Ports,
    watch: Watch<'a, 'a>,
    children: &'a mut Children,
    launcher: Launcher,
    obs: Observers<'o>,
    /// The supervisor's state of each stage, and what each reported.
    stages: PerStage<StageState>,
    status: PerStage<StageStatus>,
    book: FaultBook,
    /// Kills and hangs still to come, in time order.
    pending: VecDeque<Fault>,
    inbox: VecDeque<RowMsg>,
    rows: Vec<Row>,
    report: RunReport,
    /// The next row expected, and the time of the last one.
    k: u64,
    last_t: f64,
    held: Option<Ack>,
    /// The stage a held acknowledgement waits for.
    gate_wait: Option<Stage>,
    started: bool,
    done: bool,
    /// The plant died for good: the run ends with this message.
    fatal: Option<String>,
    /// Since when nothing has moved (no row, no new output, no acknowledgement).
    still_since: Time,
    stall_probe: Option<(Stage, u64, Time)>,
    /// The step the last ACK_SKIP was for, and when it went out: it is sent again every
    /// [`SKIP_RESEND`] while the plant still waits (a plant that restarts in between, or misses
    /// a sample, is not left waiting for a torque that will not come).
    skip_sent: Option<(u64, Instant)>,
    /// The plant's last snapshots (the newest last, steps increasing).
    snapshots: VecDeque<PlantSnapshot>,
    /// The snapshot a restarted plant resumes from, until its first row arrives, and when it
    /// was last sent.
    resume: Option<(PlantSnapshot, Instant)>,
    /// The identifier's last verdict, for a restarted identifier to resume from.
    last_surface: Option<[u32; 4]>,
    woke: Woke,
    /// PIDs of intruders already booked.
    intruders: Vec<u32>,
    last_row_wall: Instant,
    last_dead_scan: Instant,
    /// The domain's node directory under inotify (`None` if inotify failed: then the nodes are
    /// listed every [`NODE_POLL`]), and a follow-up listing that is due.
    node_watch: Option<NodeWatch>,
    rescan_at: Option<Instant>,
    last_status: Instant,
    /// The config's surfaces by index, for the status line and the debug log.
    surface_names: Vec<String>,
    start: Instant,
}

impl<'a, 'o> Supervisor<'a, 'o> {
    #[allow(clippy::too_many_arguments)] // the run's inputs and the resources `run_stages` owns
    pub fn new(
        cfg: &'a Config,
        mode: Mode,
        domain: &'a Domain,
        ports: &'a Ports,
        waiter: &'a Waiter,
        children: &'a mut Children,
        launcher: Launcher,
        faults: &[Fault],
        obs: Observers<'o>,
    ) -> Result<Self, RunError> {
        let timeout = Duration::from_secs_f64(cfg.services.heartbeat_timeout_ms / 1000.0);
        let watch = Watch::new(waiter, &ports.row, &ports.heartbeat, timeout).map_err(failed("watch"))?;
        let dt = cfg.simulation.control_period_s;
        let now = Instant::now();
        let mut s = Self {
            cfg,
            mode,
            dt,
            domain,
            ports,
            watch,
            children,
            launcher,
            obs,
            stages: PerStage::from_fn(|s| StageState::new(s, Time::ZERO)),
            status: PerStage::from_fn(|s| StageStatus { stage: s.name().into(), ..StageStatus::default() }),
            book: FaultBook::default(),
            pending: VecDeque::new(),
            inbox: VecDeque::new(),
            rows: Vec::new(),
            report: RunReport { mode: mode.name().into(), prefix: domain.names.prefix.clone(), ..RunReport::default() },
            k: 0,
            last_t: 0.0,
            held: Some(Ack::Start),
            gate_wait: None,
            started: false,
            done: false,
            fatal: None,
            still_since: Time::ZERO,
            stall_probe: None,
            skip_sent: None,
            snapshots: VecDeque::new(),
            resume: None,
            last_surface: None,
            woke: Woke::default(),
            intruders: Vec::new(),
            last_row_wall: now,
            last_dead_scan: now,
            node_watch: match NodeWatch::new(domain) {
                Ok(w) => Some(w),
                Err(e) => {
                    tracing::warn!("{e}: the run's nodes are listed every {} ms instead", NODE_POLL.as_millis());
                    None
                }
            },
            rescan_at: None,
            last_status: now,
            surface_names: cfg.surfaces().into_iter().map(|s| s.name).collect(),
            start: now,
        };
        let mut kills_and_hangs: Vec<Fault> = Vec::new();
        for f in faults {
            if f.kind == FaultKind::Nan {
                let k = (f.at_s / dt).round() as u64;
                s.stages[f.stage].corrupt_step = Some(k);
                s.book.fired(f, k, k as f64 * dt, None);
            } else {
                kills_and_hangs.push(*f);
            }
        }
        kills_and_hangs.sort_by(|a, b| a.at_s.total_cmp(&b.at_s));
        s.pending = kills_and_hangs.into();
        for stage in Stage::ALL {
            let child = s.launcher.spawn(stage, s.stages[stage].corrupt_step, None);
            let child = child.map_err(failed("start a stage process"))?;
            tracing::debug!("stage {} started as PID {}", stage.name(), child.id());
            s.stages[stage].pid = Some(child.id());
            s.children.add(stage, child);
        }
        Ok(s)
    }

    /// Run the stop to its end (or to Ctrl-C/SIGTERM, or to a plant that cannot be restarted).
    pub fn run(mut self, stop: &AtomicBool) -> RunResult {
        loop {
            self.take_inputs()?;
            // a shutdown signal to the whole process group ends the stages too: their exits are
            // the shutdown, not faults (the flag is set in the signal handler, before any stage
            // can have exited of the same signal)
            if !stop.load(Ordering::Relaxed) {
                self.find_deaths()?;
            }
            self.take_rows()?;
            if self.done || self.fatal.is_some() {
                break;
            }
            if stop.load(Ordering::Relaxed) {
                self.report.interrupted = true;
                break;
            }
            self.release_ack()?;
            self.send_resume(false)?;
            // a plant that subscribed after the last acknowledgement gets it
            self.ports.ack.refresh();
            self.show_status();
            self.wall_due()?;
            self.find_hangs()?;
            self.woke = if self.inbox.is_empty() {
                let ms = if self.mode == Mode::Lockstep { 5 } else { 2 };
                self.watch.wait(Duration::from_millis(ms)).map_err(failed("watch"))?
            } else {
                Woke::default()
            };
        }
        self.finish()
    }

    /// The supervisor's clock: the time since the run started.
    fn now(&self) -> Time {
        Time::from_nanos(u64::try_from(self.start.elapsed().as_nanos()).unwrap_or(u64::MAX))
    }

    fn send_ack(&self, kind: u32, step: u64, down_mask: u32) -> Result<(), RunError> {
        let header = Header { step, valid: VALID, pid: std::process::id(), ..Header::default() };
        let nmpc = &self.stages[Stage::Nmpc];
        // the plant applies torques from this process only
        let controller_pid = if nmpc.is_up() { nmpc.pid.unwrap_or(0) } else { 0 };
        let resume_step = self.resume.map_or(START_FRESH, |(s, _)| s.state.step);
        let ack = AckMsg { header, kind, down_mask, controller_pid, _pad: 0, resume_step };
        self.ports.ack.send(ack).map_err(failed("acknowledge"))
    }

    /// The start of a restarted plant names the snapshot it resumes from, and the plant waits
    /// for it: it goes with the start and again every 10 ms until the plant's first row (a
    /// sample published while a new subscriber is still connecting can miss it).
    fn send_resume(&mut self, force: bool) -> Result<(), RunError> {
        let Some((s, sent)) = self.resume.as_mut() else { return Ok(()) };
        if !force && (matches!(self.held, Some(Ack::Start)) || sent.elapsed() < Duration::from_millis(10)) {
            return Ok(());
        }
        *sent = Instant::now();
        self.ports.resume.send(*s).map_err(failed("send the resume snapshot"))
    }

    // ---- what came in ----------------------------------------------------------------------

    fn take_inputs(&mut self) -> Result<(), RunError> {
        let inbox = &mut self.inbox;
        self.ports.row.drain(|m| inbox.push_back(m)).map_err(failed("receive a row"))?;
        let timeout = Duration::from_secs_f64(self.cfg.services.heartbeat_timeout_ms / 1000.0);
        let now = self.now();
        for stage in Stage::ALL {
            let mut ready = false;
            let (t, st) = (&mut self.stages[stage], &mut self.status[stage]);
            let mut beat = false;
            self.ports.heartbeat[stage as usize]
                .drain(|h| {
                    t.last = counters(&h);
                    st.update(&h, &t.base);
                    beat = true;
                    ready |= h.beat_state().is_some_and(BeatState::answers);
                })
                .map_err(failed("heartbeat"))?;
            if beat {
                t.last_beat = now;
                t.silent = false;
            }
            if ready && t.starting() {
                self.on_ready(stage)?;
            }
            // iceoryx2's heartbeat deadline passed while the loop goes on (a frozen lockstep loop
            // is the hang check's business)
            let t = &mut self.stages[stage];
            if self.woke.missed[stage as usize] && !t.silent && t.is_up() && self.last_row_wall.elapsed() < timeout {
                t.silent = true;
                self.status[stage].silent_episodes += 1;
                tracing::warn!("stage {} has not answered for {:.0} ms", stage.name(), now.ms_since(t.last_beat));
            }
        }
        let outputs = |st: &PerStage<StageState>| PerStage::from_fn(|s| st[s].out_step);
        let before = outputs(&self.stages);
        let st = &mut self.stages;
        let newest = |o: &mut Option<u64>, s: u64| *o = Some(o.map_or(s, |x| x.max(s)));
        let p = self.ports;
        p.sensor.drain(|m| newest(&mut st[Stage::Plant].out_step, m.header.step)).map_err(failed("sensor"))?;
        p.estimate.drain(|m| newest(&mut st[Stage::Estimator].out_step, m.header.step)).map_err(failed("estimate"))?;
        let last_surface = &mut self.last_surface;
        p.runway
            .drain(|m| {
                newest(&mut st[Stage::Identifier].out_step, m.header.step);
                *last_surface = Some(m.body.wheels.map(|w| w.surface));
            })
            .map_err(failed("runway"))?;
        p.torque.drain(|m| newest(&mut st[Stage::Nmpc].out_step, m.header.step)).map_err(failed("torque"))?;
        let snaps = &mut self.snapshots;
        p.snapshot
            .drain(|m| {
                // only forward along the trajectory the trace keeps (after a resume from step s
                // the deque holds nothing newer than s)
                if snaps.back().is_some_and(|b| m.state.step <= b.state.step) {
                    return;
                }
                snaps.push_back(m);
                if snaps.len() > 4 {
                    snaps.pop_front();
                }
            })
            .map_err(failed("snapshot"))?;
        if outputs(&self.stages) != before {
            self.still_since = self.now();
        }
        Ok(())
    }

    /// A started process reported ready.
    fn on_ready(&mut self, stage: Stage) -> Result<(), RunError> {
        let restarted = self.stages[stage].health == Health::Restarting;
        self.stages[stage].ready(self.k);
        tracing::debug!("stage {} ready (step {})", stage.name(), self.k);
        self.still_since = self.now();
        // what the new process made in the domain: owner-only
        self.domain.restrict();
        if stage == Stage::Nmpc && self.started {
            // the plant's realtime loop learns the new controller process here
            self.send_ack(ACK_CONTROLLER, self.k, 0)?;
        }
        if !restarted {
            return Ok(());
        }
        self.status[stage].restarts = self.stages[stage].restarts;
        if let Some(f) = self.stages[stage].fault {
            let now = self.now();
            let wall = self.stages[stage].died_at.map(|d| now.ms_since(d));
            self.book.restarted(f, wall);
        }
        tracing::info!("stage {} restarted", stage.name());
        if stage == Stage::Plant {
            // the new plant resumes from the last snapshot: no physical state is lost
            // the state at the next row expected: a plant killed between its snapshot of step
            // k + 1 and its row k resumes from the snapshot before, and does step k again
            let k = self.k;
            // (sent with the start, and again until the plant's first row: see `release_ack`)
            if let Some(s) = self.snapshots.iter().rev().find(|s| s.state.step <= k).copied() {
                self.snapshots.retain(|x| x.state.step <= s.state.step);
                self.resume = Some((s, Instant::now()));
                self.k = s.state.step;
                tracing::debug!("the plant resumes from the snapshot of step {}", s.state.step);
            }
            self.held = Some(Ack::Start);
            self.last_row_wall = Instant::now();
        }
        Ok(())
    }

    // ---- deaths ------------------------------------------------------------------------------

    fn find_deaths(&mut self) -> Result<(), RunError> {
        for (stage, st) in self.children.reap() {
            if !matches!(self.stages[stage].health, Health::Dead | Health::Exhausted) {
                self.on_death(stage, &format!("reaped child ({st})"), Found::Died)?;
            }
        }
        // the nodes are listed when one came or went, and once more a little later (a node that
        // is being made may not be listed as alive yet; an intruder killed leaves a dead node;
        // an abandoned segment kept this time is removed then); without inotify, on a poll
        let now = Instant::now();
        let (changed, timer) = match &self.node_watch {
            Some(watch) => (watch.changed(), self.rescan_at.is_some_and(|t| now >= t)),
            None => (false, now - self.last_dead_scan > NODE_POLL),
        };
        if changed || timer {
            self.last_dead_scan = now;
            let scan = self.domain.scan_nodes();
            self.rescan_at = (changed || scan.kept > 0).then(|| now + NODE_POLL);
            for node in scan.dead {
                // by PID, not by name: another process's node of the same name is not our stage
                let ours = Stage::ALL.into_iter().find(|s| self.stages[*s].pid == Some(node.pid));
                if let Some(stage) = ours
                    && self.stages[stage].is_up()
                {
                    self.children.kill(stage);
                    self.on_death(stage, "iceoryx2 dead node", Found::Died)?;
                }
            }
            if self.book_intruders(&scan.alive) {
                self.rescan_at = Some(now + NODE_POLL);
            }
        }
        Ok(())
    }

    /// A live node of the domain that is neither the supervisor nor one of its stages: booked
    /// once and killed (the services admit only the run's own ports, so it could not publish).
    fn find_intruders(&mut self) {
        let alive = self.domain.live_nodes();
        self.book_intruders(&alive);
    }

    /// [`Self::find_intruders`] among the live nodes `alive`; whether one was found.
    fn book_intruders(&mut self, alive: &[NodeInfo]) -> bool {
        let me = std::process::id();
        let mut found = false;
        for node in alive {
            let ours = node.pid == me || self.stages.values().any(|t| t.pid == Some(node.pid));
            if ours || node.pid == 0 || self.intruders.contains(&node.pid) {
                continue;
            }
            self.intruders.push(node.pid);
            found = true;
            let killed = nix::sys::signal::kill(nix::unistd::Pid::from_raw(node.pid as i32), Signal::SIGKILL).is_ok();
            let outcome = if killed { Outcome::IntruderKilled } else { Outcome::IntruderGone };
            tracing::warn!("node {:?} of PID {} joined the run's domain: an intruder, {outcome}", node.name, node.pid);
            self.book.intruder(&node.name, node.pid, self.k, self.last_t, killed);
        }
        found
    }

    /// A stage is found dead: book it, clean its node, let the policy decide.
    fn on_death(&mut self, stage: Stage, why: &str, kind: Found) -> Result<(), RunError> {
        // an intruder holding one of the stage's ports would make every restart fail
        self.find_intruders();
        let dead_nodes = self.domain.clean_dead_nodes();
        let now = self.now();
        self.stages[stage].died(now);
        let pid = self.stages[stage].pid;
        let by = format!(
            "{why}{}",
            if dead_nodes.iter().any(|d| Some(d.pid) == pid) {
                " + iceoryx2 dead node (stale resources removed)"
            } else {
                ""
            }
        );
        let idx = self.book.detected(self.stages[stage].fault, kind, stage, self.k, self.last_t, &by);
        self.stages[stage].fault = Some(idx);
        let rule = restart_rule(&self.cfg.services.stage(stage.name()));
        match self.stages[stage].policy.after_death(&rule, now) {
            Verdict::Exhausted { reason } => {
                self.stages[stage].health = Health::Exhausted;
                if stage == Stage::Plant {
                    self.fatal =
                        Some(format!("stage plant died at t = {:.3} s and is not restarted: {reason}", self.last_t));
                    self.book.set_outcome(idx, Outcome::Lost { reason });
                    return Ok(());
                }
                let outcome = Outcome::FallbackFinished { reason };
                tracing::warn!("stage {} died at t = {:.3} s; {outcome}", stage.name(), self.last_t);
                self.book.set_outcome(idx, outcome);
            }
            Verdict::Restart { delay_ms } => {
                tracing::warn!(
                    "stage {} (PID {}) died at t = {:.3} s: {by}; restart {} in {delay_ms} ms",
                    stage.name(),
                    pid.map_or_else(|| "-".into(), |p| p.to_string()),
                    self.last_t,
                    self.stages[stage].policy.attempts() + 1
                );
                let lockstep = self.mode == Mode::Lockstep;
                let due = health::restart_due(delay_ms, stage, lockstep, self.started, self.k, self.dt, now);
                self.stages[stage].restart_due = Some(due);
            }
        }
        Ok(())
    }

    fn respawn(&mut self, stage: Stage) -> Result<(), RunError> {
        self.ports.heartbeat[stage as usize].drain(|_| {}).map_err(failed("heartbeat"))?;
        let child = self.launcher.spawn(stage, None, self.last_surface).map_err(failed("start a stage process"))?;
        tracing::debug!("stage {} restarting as PID {}", stage.name(), child.id());
        let now = self.now();
        self.stages[stage].respawned(child.id(), now);
        self.children.add(stage, child);
        Ok(())
    }

    // ---- rows --------------------------------------------------------------------------------

    fn take_rows(&mut self) -> Result<(), RunError> {
        while let Some(msg) = self.inbox.pop_front() {
            self.on_row(&msg)?;
            if self.done {
                break;
            }
        }
        Ok(())
    }

    fn on_row(&mut self, msg: &RowMsg) -> Result<(), RunError> {
        let step = msg.header.step;
        if step < self.k {
            return Ok(()); // a step a resumed plant did again (its row is kept once)
        }
        self.report.missing_rows += step - self.k;
        // the restarted plant has resumed
        self.resume = None;
        if let Some(p) = self.obs.profile.as_deref_mut() {
            p.record(msg);
        }
        let row = msg.body.to_domain();
        if let Some(f) = self.obs.progress.as_deref_mut() {
            f(&row);
        }
        if let Some(j) = row.rejected {
            self.report.monitor_refusals += 1;
            // one record per run of refused commands: the first one's value and bound
            if self.rows.last().is_none_or(|prev| prev.rejected.is_none()) {
                let wheel = antiskid_model::WHEEL_NAMES[j.wheel];
                tracing::warn!(
                    "t = {:.3} s: the brake unit's monitor lane refused the controller's torque {:.0} N·m on wheel {wheel} ({}: at most {:.0}); its own law brakes",
                    row.t,
                    j.torque_nm,
                    j.rule.name(),
                    j.bound_nm
                );
                self.book.refused(step, row.t, wheel, j.rule.name(), j.torque_nm, j.bound_nm);
            }
        }
        match row.command {
            CommandKind::Late => self.report.late_commands += 1,
            CommandKind::Skipped => self.report.skipped_periods += 1,
            CommandKind::Down => self.report.down_steps += 1,
            CommandKind::Fresh => {}
        }
        self.last_t = row.t;
        self.last_row_wall = Instant::now();
        self.still_since = self.now();
        // a hung plant that answers again
        if self.stages[Stage::Plant].health == Health::Hung {
            self.stages[Stage::Plant].health = Health::Up;
        }
        // recovery: the first fresh controller torque after the stage is back (restarted after
        // a death, or continued after a hang)
        if row.command == CommandKind::Fresh && row.brake_mode == BrakeMode::Controller {
            health::book_recovery(&mut self.stages, &mut self.book, row.t);
        }
        if let Some(prev) = self.rows.last() {
            self.log_changes(prev, &row);
        }
        self.rows.push(row);
        if row.last {
            if self.mode == Mode::Lockstep {
                self.send_ack(ACK_ROW, step, 0)?;
            }
            self.done = true;
            return Ok(());
        }
        self.k = step + 1;
        if self.mode == Mode::Lockstep {
            self.held = Some(Ack::Row { step, down: row.command == CommandKind::Down, prepared: false });
        } else {
            self.inject_due()?;
        }
        Ok(())
    }

    /// The name of surface `i` of the config ("?" for none), from `surface_names`.
    fn surface_name(names: &[String], i: usize) -> &str {
        names.get(i).map_or("?", String::as_str)
    }

    /// At debug level: the surface under the wheels and the identified one as they change, and
    /// the brake unit going over to its own law and back.
    fn log_changes(&self, prev: &Row, row: &Row) {
        if !tracing::enabled!(tracing::Level::DEBUG) {
            return;
        }
        let name = |i: usize| Self::surface_name(&self.surface_names, i);
        if row.surface != prev.surface {
            tracing::debug!(
                "t = {:.3} s: the runway changes from {} to {}",
                row.t,
                name(prev.surface),
                name(row.surface)
            );
        }
        if row.identified != prev.identified {
            tracing::debug!(
                "t = {:.3} s: the identifier calls the runway {} (was {})",
                row.t,
                name(row.identified),
                name(prev.identified)
            );
        }
        if row.brake_mode != prev.brake_mode {
            tracing::debug!("t = {:.3} s: brake mode {:?} (was {:?})", row.t, row.brake_mode, prev.brake_mode);
        }
    }

    /// The faults due before step `k` starts.
    fn inject_due(&mut self) -> Result<(), RunError> {
        let next_t = self.last_t + self.dt;
        while self.pending.front().is_some_and(|f| f.at_s <= next_t + 1e-9) {
            let f = self.pending.pop_front().expect("a fault");
            if !self.stages[f.stage].is_up() {
                self.book.fired(&f, self.k, next_t, Some(Outcome::NotInjected));
                continue;
            }
            let idx = self.book.fired(&f, self.k, next_t, None);
            self.stages[f.stage].fault = Some(idx);
            match f.kind {
                FaultKind::Kill => {
                    let at = self.now();
                    self.children.kill(f.stage);
                    self.on_death(f.stage, "reaped child (signal: 9 (SIGKILL))", Found::Died)?;
                    let ms = self.now().ms_since(at);
                    self.book.detected_after_wall(idx, ms);
                }
                FaultKind::Hang { duration_s } => {
                    self.children.signal(f.stage, Signal::SIGSTOP);
                    let now = self.now();
                    let t = &mut self.stages[f.stage];
                    t.stopped_at = Some(now);
                    let lockstep = self.mode == Mode::Lockstep;
                    t.sigcont_due = Some(health::hang_end(duration_s, f.stage, lockstep, self.k, self.dt, now));
                }
                FaultKind::Nan => {}
            }
        }
        Ok(())
    }

    /// Lockstep, after row `k - 1`: what is due by simulated time (ends of injected hangs,
    /// hangs that ended by themselves, hangs too long, restarts).
    fn lockstep_due(&mut self) -> Result<(), RunError> {
        let k = self.k;
        let hang_kill_steps = (self.cfg.services.hang_kill_after_ms / 1000.0 / self.dt).ceil() as u64;
        let now = self.now();
        for stage in Stage::CHAIN {
            if self.stages[stage].lockstep_hang_due(k, now) {
                self.children.signal(stage, Signal::SIGCONT);
            }
            if self.stages[stage].hung_for_steps(k, hang_kill_steps) {
                self.kill_hung(stage)?;
            }
            if self.stages[stage].restart_is_due(k, now, true) {
                self.respawn(stage)?;
            }
        }
        Ok(())
    }

    /// Send the held acknowledgement once its gate opens.
    fn release_ack(&mut self) -> Result<(), RunError> {
        let Some(ack) = self.held else { return Ok(()) };
        let lockstep = self.mode == Mode::Lockstep;
        if let Ack::Row { step, down, prepared: false } = ack {
            if down && let Gate::WaitFor(s) = chain_gate(&self.stages, step) {
                self.gate_wait = Some(s);
                return Ok(());
            }
            self.inject_due()?;
            self.lockstep_due()?;
            self.held = Some(Ack::Row { step, down, prepared: true });
        }
        let gate = match ack {
            // the plant starts (or resumes) only once it is up; the first start also waits for
            // every restart that is due, so the stop does not begin with a stage down
            Ack::Start => self.start_gate(),
            Ack::Row { .. } if lockstep => ack_gate(&self.stages),
            Ack::Row { .. } => Gate::Open,
        };
        if let Gate::WaitFor(s) = gate {
            self.gate_wait = Some(s);
            return Ok(());
        }
        for (_, t) in self.stages.iter_mut().filter(|(_, t)| t.catch_up.is_some()) {
            t.catch_up = None;
            t.health = Health::Up;
        }
        let mask = down_mask(&self.stages);
        match self.held.take().expect("held") {
            Ack::Start => {
                self.send_resume(true)?;
                self.send_ack(ACK_ROW, u64::MAX, mask)?;
                self.started = true;
            }
            Ack::Row { step, .. } => self.send_ack(ACK_ROW, step, mask)?,
        }
        self.gate_wait = None;
        self.still_since = self.now();
        self.last_row_wall = Instant::now();
        Ok(())
    }

    /// What the start of the plant (at the beginning, or after its restart) waits for.
    fn start_gate(&self) -> Gate {
        let plant = &self.stages[Stage::Plant];
        if !plant.is_up() {
            return Gate::WaitFor(Stage::Plant);
        }
        let pending = |t: &&StageState| !t.is_up() && t.health != Health::Exhausted;
        if let Some(t) = self.stages.values().find(pending).filter(|_| !self.started) {
            return Gate::WaitFor(t.stage);
        }
        if self.mode == Mode::Lockstep {
            return ack_gate(&self.stages);
        }
        Gate::Open
    }

    // ---- wall time ---------------------------------------------------------------------------

    /// What is due by wall time: ends of injected hangs (realtime, and the plant's), wall-time
    /// restarts, processes that do not become ready.
    fn wall_due(&mut self) -> Result<(), RunError> {
        let now = self.now();
        for stage in Stage::ALL {
            let wall_judged = self.mode == Mode::Realtime || stage == Stage::Plant;
            if wall_judged && self.stages[stage].wall_hang_due(self.k, now) {
                self.children.signal(stage, Signal::SIGCONT);
            }
            let t = &self.stages[stage];
            if t.restart_is_due(self.k, now, false) {
                self.respawn(stage)?;
            } else if t.starting() && now.since(t.spawned_at) > READY_TIMEOUT {
                tracing::warn!("stage {} not ready after {} s; killing it", stage.name(), READY_TIMEOUT.as_secs());
                self.children.kill(stage);
                self.on_death(stage, &format!("not ready after {} s", READY_TIMEOUT.as_secs()), Found::Died)?;
            }
        }
        Ok(())
    }

    // ---- hangs -------------------------------------------------------------------------------

    fn find_hangs(&mut self) -> Result<(), RunError> {
        if self.mode == Mode::Lockstep {
            self.find_lockstep_hang()?;
        } else {
            self.find_realtime_hangs();
        }
        let hang_kill_wall = Duration::from_secs_f64(self.cfg.services.hang_kill_after_ms / 1000.0);
        let now = self.now();
        for stage in Stage::ALL {
            // lockstep: simulated time decides (lockstep_due), except for the plant
            let wall_judged = self.mode == Mode::Realtime || stage == Stage::Plant;
            if wall_judged && self.stages[stage].hung_for(now, hang_kill_wall) {
                self.kill_hung(stage)?;
            }
        }
        Ok(())
    }

    /// Lockstep: the stage the loop waits for is hung when `/proc` shows it stopped, or when
    /// nothing has moved for `services.stall_timeout_ms` and it used no CPU time over a further
    /// [`hang::STALL_CONFIRM`] (a healthy stage delayed by a stall of the machine runs as soon as the
    /// machine does, so no wall-clock timer alone ever declares a healthy stage hung).
    fn find_lockstep_hang(&mut self) -> Result<(), RunError> {
        if self.held.is_some() {
            // the acknowledgement waits for a stage: is it hung?
            if let Some(stage) = self.gate_wait.filter(|s| self.stages[*s].is_up())
                && let Some(by) = self.stalled(stage)
            {
                self.found_hung(stage, &by);
            }
            return Ok(());
        }
        if !self.started {
            return Ok(());
        }
        // the plant waits for the torque of step k: whose output of step k is missing?
        let Some(stage) = Stage::ALL.into_iter().find(|s| !self.stages[*s].has_output(self.k)) else {
            self.stall_probe = None;
            return Ok(());
        };
        if self.stages[stage].is_up() {
            let Some(by) = self.stalled(stage) else { return Ok(()) };
            self.found_hung(stage, &by);
        }
        // a stage of the chain that is not up (hung, dead, restarting: killed at any moment of
        // its step) will not deliver: the plant stops waiting for the torque of step k
        let due = self.skip_sent.is_none_or(|(k, at)| k != self.k || at.elapsed() >= SKIP_RESEND);
        if stage != Stage::Plant && !self.stages[stage].is_up() && due {
            self.send_ack(ACK_SKIP, self.k, 0)?;
            self.skip_sent = Some((self.k, Instant::now()));
        }
        Ok(())
    }

    fn stalled(&mut self, stage: Stage) -> Option<String> {
        let proc = self.children.state(stage)?;
        let now = self.now();
        hang::lockstep_stall(
            &mut self.stall_probe,
            stage,
            proc,
            now,
            self.still_since,
            self.cfg.services.stall_timeout_ms,
        )
    }

    /// Realtime: the plant lags when no row has come for `services.hang_detect_ms`, a stage of
    /// the chain when its output has lagged its newest input for that long. A lagging stage is
    /// hung when `/proc` shows it stopped, when it used no CPU time over a further
    /// [`hang::STALL_CONFIRM`], or when it has lagged ten times as long (a stage that spins without
    /// output). A stage that is merely slow on a loaded machine is not.
    fn find_realtime_hangs(&mut self) {
        let row_lag_ms = self.last_row_wall.elapsed().as_secs_f64() * 1000.0;
        let now = self.now();
        if self.stages[Stage::Plant].is_up()
            && self.k > 0
            && let Some(by) = self.realtime_stuck(Stage::Plant, row_lag_ms, "no trace row")
        {
            self.found_hung(Stage::Plant, &by);
        }
        for stage in Stage::CHAIN {
            let out = |s: Stage| self.stages[s].out_step;
            // the NMPC's input is the older of estimate and runway result
            let input = match stage.upstream() {
                Some(Stage::Identifier) => out(Stage::Estimator).min(out(Stage::Identifier)),
                Some(up) => out(up),
                None => None,
            };
            let Some(input) = input else { continue };
            // outputs are expected from the step the stage was (re)started or continued at; behind
            // since when (wall time): a stage that just got a burst of input is not hung
            let t = &mut self.stages[stage];
            let behind = input > t.out_step.unwrap_or(0).max(t.up_step);
            let since = *t.behind_since.get_or_insert(now);
            if !behind {
                t.behind_since = None;
            }
            let lag_ms = if behind { now.ms_since(since) } else { 0.0 };
            if self.stages[stage].is_up() {
                if let Some(by) = self.realtime_stuck(stage, lag_ms, "output lag") {
                    self.found_hung(stage, &by);
                }
            } else if self.stages[stage].health == Health::Hung && !behind {
                self.stages[stage].health = Health::Up;
            }
        }
    }

    /// Whether a realtime stage that has lagged `lag_ms` is hung (see [`Self::find_realtime_hangs`]).
    fn realtime_stuck(&mut self, stage: Stage, lag_ms: f64, what: &str) -> Option<String> {
        let now = self.now();
        let children = &self.children;
        let proc = || children.state(stage);
        hang::realtime_stuck(
            &mut self.stages[stage].rt_probe,
            proc,
            lag_ms,
            self.cfg.services.hang_detect_ms,
            now,
            what,
        )
    }

    fn found_hung(&mut self, stage: Stage, by: &str) {
        let now = self.now();
        let t = &mut self.stages[stage];
        t.hung(self.k, now);
        let i = self.book.detected(t.fault, Found::Hung, stage, self.k, self.last_t, by);
        t.fault = Some(i);
        if let Some(at) = t.stopped_at {
            self.book.detected_after_wall(i, now.ms_since(at));
        }
        self.stall_probe = None;
        tracing::warn!("stage {} is not answering (t = {:.3} s, {by})", stage.name(), self.last_t);
    }

    /// A stage hung past `services.hang_kill_after_ms`: continue it (so that SIGKILL is not
    /// queued behind a stop), kill it, book the death (the policy restarts it).
    fn kill_hung(&mut self, stage: Stage) -> Result<(), RunError> {
        let ms = self.cfg.services.hang_kill_after_ms;
        tracing::warn!("stage {} hung for {ms} ms; killing it", stage.name());
        self.children.signal(stage, Signal::SIGCONT);
        self.children.kill(stage);
        self.on_death(stage, &format!("killed after a hang of {ms} ms"), Found::Hung)
    }

    // ---- status and the end ------------------------------------------------------------------

    /// The live status, once a second, labelled and short enough for an 80-column terminal:
    /// simulated time, speed, the surface under the wheels and the one identified, the
    /// end-to-end p99 (with a profile), deadline misses (in all, then by stage where any) and
    /// restarts, e.g. `t 12.35 s  v 45.6 m/s  wet (identified wet)  misses 2 (nmpc 2)  restarts 0`.
    fn show_status(&mut self) {
        let (Some(f), Some(last)) = (self.obs.status_line.as_deref_mut(), self.rows.last()) else { return };
        if self.last_status.elapsed() < Duration::from_secs(1) {
            return;
        }
        self.last_status = Instant::now();
        let names = &self.surface_names;
        let name = |i: usize| Self::surface_name(names, i);
        let p99 = match self.obs.profile.as_deref() {
            Some(p) => format!("e2e p99 {:.0} µs  ", p.histogram(7).value_at_quantile(0.99) as f64 / 1000.0),
            None => String::new(),
        };
        let total: u64 = self.status.values().map(|st| st.deadline_misses).sum();
        let by_stage: Vec<String> = Stage::ALL
            .iter()
            .zip(self.status.values())
            .filter(|(_, st)| st.deadline_misses > 0)
            .map(|(s, st)| format!("{} {}", s.name(), st.deadline_misses))
            .collect();
        let misses = if by_stage.is_empty() { "0".to_string() } else { format!("{total} ({})", by_stage.join(", ")) };
        let restarts: u32 = self.stages.values().map(|t| t.restarts).sum();
        f(&format!(
            "t {:.2} s  v {:.1} m/s  {} (identified {})  {p99}misses {misses}  restarts {restarts}",
            last.t,
            last.v,
            name(last.surface),
            name(last.identified),
        ));
    }

    /// Stop the stages, collect their final heartbeats (state 3) and build the result.
    fn finish(mut self) -> RunResult {
        self.children.terminate();
        let settle = Instant::now();
        let mut done = Stage::ALL.map(|s| !self.children.has(s));
        while settle.elapsed() < Duration::from_millis(800) && !done.iter().all(|d| *d) {
            for stage in Stage::ALL {
                let (t, st, d) = (&self.stages[stage], &mut self.status[stage], &mut done[stage as usize]);
                self.ports.heartbeat[stage as usize]
                    .drain(|h| {
                        st.update(&h, &t.base);
                        *d |= h.beat_state() == Some(BeatState::Finished);
                    })
                    .map_err(failed("heartbeat"))?;
            }
            std::thread::sleep(Duration::from_millis(5));
        }
        for ((_, st), t) in self.status.iter_mut().zip(self.stages.values()) {
            st.restarts = t.restarts;
        }
        while let Some(f) = self.pending.pop_front() {
            self.book.not_fired(&f, self.last_t);
        }
        let rejected = PerStage::from_fn(|s| self.status[s].rejected);
        let last_step = self.rows.last().map_or(0, |r| r.step);
        self.report.faults = self.book.finish(&rejected, last_step);
        self.report.stages = self.status.into_array().to_vec();
        self.report.wall_s = self.start.elapsed().as_secs_f64();
        let run = Run::from_rows(self.cfg, self.rows);
        if let Some(msg) = self.fatal {
            return Err(RunError::PlantLost(msg, Box::new((run, self.report))));
        }
        if self.report.interrupted {
            return Err(RunError::Interrupted(Box::new((run, self.report))));
        }
        Ok((run, self.report))
    }
}
