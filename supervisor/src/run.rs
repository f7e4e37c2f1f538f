//! `antiskid run`: the supervisor of the multi-process system.
//!
//! It validates the config (before anything starts), makes the run's iceoryx2 domain, writes the
//! resolved config where the stages read it, starts the four stage processes (this same
//! executable with the hidden `stage` subcommand), waits until each has reported ready, runs
//! the stop and shuts everything down: SIGTERM to every child, reaping them, and removing the
//! domain's shared memory and files, also on Ctrl-C/SIGTERM and on a failed stage.
//!
//! Modes (see `antiskid_runtime::stages`): `lockstep` (the plant advances only when the torque
//! of the step and the supervisor's acknowledgement of its trace row are in; the trace is
//! bit-identical to `antiskid simulate`) and `realtime` (the plant ticks every control period on
//! an absolute schedule; late torques are not applied and are counted).
//!
//! The supervisor watches every stage four ways: an iceoryx2 WaitSet deadline on its heartbeat
//! (`services.heartbeat_timeout_ms`; a missed one is reported and counted as `silent`), reaping
//! its children, iceoryx2's dead-node detection (which also removes a dead node's stale ports),
//! and the outputs it subscribes to (lockstep: whose output of the waiting step is missing after
//! `services.stall_timeout_ms`; realtime: whose output has lagged its newest input for longer
//! than `services.hang_detect_ms`). A dead stage is restarted by its policy, a hung one killed after
//! `services.hang_kill_after_ms`; `--kill`, `--hang`, `--nan` and `--chaos` inject faults
//! (see `crate::faults`), and the summary lists each with its detection, recovery and cost.

use antiskid_config::Config;
use antiskid_pipeline::{BrakeMode, CommandKind, Row, Run};
use antiskid_runtime::Domain;
use antiskid_runtime::channel::{Receiver, Sender};
use antiskid_runtime::stage::Mode;
use antiskid_runtime::watch::{Waiter, Watch, Woke};
use antiskid_runtime::wire::Wire;
use antiskid_shared_types::ipc::{AckMsg, Header, Heartbeat, RowMsg, Stage, VALID};

use std::process::{Child, Command};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

/// Why a run failed.
#[derive(Debug)]
pub enum RunError {
    /// Bad input, found before anything started (exit code 2).
    Input(String),
    /// Something failed while running (exit code 1).
    Failed(String),
    /// Ctrl-C/SIGTERM: the rows received so far and the report.
    Interrupted(Box<(Run, RunReport)>),
}

impl std::fmt::Display for RunError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Input(m) | Self::Failed(m) => write!(f, "{m}"),
            Self::Interrupted(r) => write!(f, "interrupted after {} steps", r.0.rows.len()),
        }
    }
}

fn failed<E: std::fmt::Display>(what: &str) -> impl FnOnce(E) -> RunError + '_ {
    move |e| RunError::Failed(format!("{what}: {e}"))
}

/// The children of a run; dropping it terminates and reaps them and cleans the domain.
struct Children {
    domain: Domain,
    children: Vec<(Stage, Child)>,
}

impl Children {
    fn child(&mut self, stage: Stage) -> Option<&mut Child> {
        self.children.iter_mut().find(|(s, _)| *s == stage).map(|(_, c)| c)
    }

    fn pid(&mut self, stage: Stage) -> Option<nix::unistd::Pid> {
        self.child(stage).map(|c| nix::unistd::Pid::from_raw(c.id() as i32))
    }

    fn signal(&mut self, stage: Stage, sig: nix::sys::signal::Signal) {
        if let Some(pid) = self.pid(stage) {
            let _ = nix::sys::signal::kill(pid, sig);
        }
    }

    /// SIGKILL the stage and reap it.
    fn kill(&mut self, stage: Stage) {
        if let Some(i) = self.children.iter().position(|(s, _)| *s == stage) {
            let (_, mut c) = self.children.remove(i);
            let _ = c.kill();
            let _ = c.wait();
        }
    }

    /// Reap every stage that has exited; returns them with their exit status.
    fn reap(&mut self) -> Vec<(Stage, String)> {
        let mut dead = Vec::new();
        self.children.retain_mut(|(s, c)| match c.try_wait() {
            Ok(Some(status)) => {
                dead.push((*s, status.to_string()));
                false
            }
            _ => true,
        });
        dead
    }

    /// Ask every child to stop (SIGCONT first, for a stopped one; then SIGTERM: each stage
    /// sends its final heartbeat and exits).
    fn terminate(&self) {
        use nix::sys::signal::{Signal, kill};
        use nix::unistd::Pid;
        for (_, child) in &self.children {
            let pid = Pid::from_raw(child.id() as i32);
            let _ = kill(pid, Signal::SIGCONT);
            let _ = kill(pid, Signal::SIGTERM);
        }
    }
}

impl Drop for Children {
    fn drop(&mut self) {
        self.terminate();
        let deadline = Instant::now() + Duration::from_millis(800);
        for (_, child) in &mut self.children {
            loop {
                match child.try_wait() {
                    Ok(Some(_)) | Err(_) => break,
                    Ok(None) if Instant::now() >= deadline => {
                        let _ = child.kill();
                        let _ = child.wait();
                        break;
                    }
                    Ok(None) => std::thread::sleep(Duration::from_millis(5)),
                }
            }
        }
        self.domain.remove_leftovers();
    }
}

/// What each stage reported in its last heartbeat, and what the supervisor saw.
#[derive(Clone, Debug, Default, serde::Serialize)]
pub struct StageStatus {
    pub stage: String,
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
    fn update(&mut self, h: &Heartbeat, base: &Heartbeat) {
        self.steps = base.steps + h.steps;
        self.deadline_misses = base.deadline_misses + h.deadline_misses;
        self.rejected = base.rejected + h.rejected;
        self.max_latency_us = (base.max_latency_ns.max(h.max_latency_ns)) as f64 / 1000.0;
        self.last_compute_us = h.last_compute_ns as f64 / 1000.0;
        self.overruns = base.overruns + h.overruns;
    }
}

/// One fault: injected (`--kill`, `--hang`, `--nan`, `--chaos`) or found (a stage that died or
/// hung by itself), with when it was detected and how the loop recovered.
#[derive(Clone, Debug, Default, serde::Serialize)]
pub struct FaultRecord {
    /// kill | hang | nan | died | hung
    pub kind: String,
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
    /// NaN faults: samples the consumers rejected during the run (all causes).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub rejected_by_consumers: Option<u64>,
    pub outcome: String,
}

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
    /// Whether Ctrl-C/SIGTERM ended the run before the stop.
    pub interrupted: bool,
    pub faults: Vec<FaultRecord>,
}

impl RunReport {
    /// The per-stage status table printed at the end of a run.
    pub fn table(&self) -> String {
        let mut s = format!(
            "  {:<11}{:>8}{:>10}{:>10}{:>14}{:>12}{:>10}{:>10}\n",
            "stage", "steps", "misses", "rejected", "max lat. µs", "overruns", "silent", "restarts"
        );
        for st in &self.stages {
            s += &format!(
                "  {:<11}{:>8}{:>10}{:>10}{:>14.1}{:>12}{:>10}{:>10}\n",
                st.stage,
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
            "  {} mode, run prefix {}, wall time {:.2} s; {} late torque commands, {} skipped periods, {} steps with a stage down, {} missing rows\n",
            self.mode,
            self.prefix,
            self.wall_s,
            self.late_commands,
            self.skipped_periods,
            self.down_steps,
            self.missing_rows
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

/// A stage's health as the supervisor sees it.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Health {
    Up,
    /// Dead; a restart may be due.
    Down,
    /// Alive but not answering.
    Hung,
    /// Dead for good: its restart policy is exhausted (or `never`).
    Exhausted,
}

/// When something is due: at a step (lockstep, simulated time) or at a wall-clock instant.
#[derive(Clone, Copy, Debug)]
enum Due {
    Step(u64),
    Wall(Instant),
}

impl Due {
    fn reached(&self, step: u64) -> bool {
        match self {
            Due::Step(s) => step >= *s,
            Due::Wall(t) => Instant::now() >= *t,
        }
    }
}

/// The supervisor's bookkeeping of one stage.
struct Tracked {
    stage: Stage,
    health: Health,
    restart_times: Vec<Instant>,
    restart_due: Option<Due>,
    died_at: Option<Instant>,
    hung_step: u64,
    hung_wall: Instant,
    /// When an injected SIGSTOP hit it (cleared when it continues or is restarted).
    stopped_at: Option<Instant>,
    /// The step from which its outputs are expected (it was started or continued then).
    up_step: u64,
    /// An injected SIGSTOP ends then.
    sigcont_due: Option<Due>,
    /// Index of the fault record being handled.
    fault: Option<usize>,
    corrupt_step: Option<u64>,
    /// Heartbeat figures of the stage's earlier processes.
    base: Heartbeat,
    last: Heartbeat,
    restarts: u32,
}

/// `AckMsg::down_mask`: a bit `1 << Stage` for each stage of the chain that is not up.
fn down_mask(tracked: &[Tracked]) -> u32 {
    tracked.iter().filter(|t| t.health != Health::Up && t.stage != Stage::Plant).fold(0, |m, t| m | 1 << t.stage as u32)
}

/// Everything `run_stages` returns.
pub type RunResult = Result<(Run, RunReport), RunError>;

/// Run one stop with the four stages as processes. `prefix` names the run's iceoryx2 domain;
/// `faults` are injected as the stop reaches their times; `progress` is called after every row.
/// On Ctrl-C/SIGTERM (`stop`) the rows received so far come back as [`RunError::Interrupted`].
#[allow(clippy::too_many_arguments)] // the run's inputs and its three observers (profile, progress, status line)
pub fn run_stages(
    cfg: &Config,
    prefix: &str,
    mode: Mode,
    faults: &[crate::faults::Fault],
    mut profile: Option<&mut crate::profile::Profile>,
    stop: Arc<AtomicBool>,
    progress: &mut dyn FnMut(&Row),
    mut status_line: Option<&mut dyn FnMut(&str)>,
) -> RunResult {
    use crate::faults::FaultKind;
    use antiskid_shared_types::ipc::{ACK_ROW, ACK_SKIP, EstimateMsg, PlantSnapshot, RunwayMsg, SensorMsg, TorqueMsg};
    use nix::sys::signal::Signal;

    let domain = Domain::new(prefix).map_err(|e| RunError::Input(e.to_string()))?;
    domain.remove_leftovers();
    std::fs::create_dir_all(&domain.root).map_err(failed("create the run directory"))?;
    let cfg_path = format!("{}config.toml", domain.root);
    std::fs::write(&cfg_path, cfg.to_toml_string()).map_err(failed("write the run config"))?;
    let dt = cfg.simulation.control_period_s;
    let sv = &cfg.services;

    // declared first so that it is dropped last: the supervisor's own ports and node go first,
    // then the children are stopped and reaped, then the domain's files are removed
    let mut children = Children { domain: domain.clone(), children: Vec::new() };
    // the supervisor's own ports exist before any stage starts
    let node = domain.node("supervisor").map_err(failed("supervisor node"))?;
    let row_rx: Receiver<RowMsg> = domain.receiver(&node, &domain.names.row()).map_err(failed("row channel"))?;
    let ack_tx: Sender<AckMsg> = domain.sender(&node, &domain.names.ack()).map_err(failed("ack channel"))?;
    let resume_tx: Sender<PlantSnapshot> =
        domain.sender(&node, &domain.names.resume()).map_err(failed("resume channel"))?;
    // the supervisor creates every service of the run with the explicit limits of
    // `antiskid_shared_types::ipc::limits` before any stage starts; the stages only open them.
    // It also watches every stage's output, to find a stage that stopped answering.
    let n = &domain.names;
    let sensor_rx: Receiver<SensorMsg> = domain.receiver(&node, &n.sensor()).map_err(failed("sensor channel"))?;
    let est_rx: Receiver<EstimateMsg> = domain.receiver(&node, &n.estimate()).map_err(failed("estimate channel"))?;
    let rw_rx: Receiver<RunwayMsg> = domain.receiver(&node, &n.runway()).map_err(failed("runway channel"))?;
    let torque_rx: Receiver<TorqueMsg> = domain.receiver(&node, &n.torque()).map_err(failed("torque channel"))?;
    let snap_rx: Receiver<PlantSnapshot> = domain.receiver(&node, &n.snapshot()).map_err(failed("snapshot channel"))?;
    let mut hb_rx = Vec::new();
    for s in Stage::ALL {
        let rx: Receiver<Heartbeat> =
            domain.receiver(&node, &domain.names.heartbeat(s)).map_err(failed("heartbeat channel"))?;
        hb_rx.push(rx);
    }

    let exe = std::env::current_exe().map_err(failed("find the antiskid executable"))?;
    let mode_arg = if mode == Mode::Lockstep { "lockstep" } else { "realtime" };
    let chrt_ok = Command::new("chrt").arg("--version").output().is_ok_and(|o| o.status.success());
    let spawn = |s: Stage, corrupt: Option<u64>, surface: Option<u32>| -> Result<Child, RunError> {
        let sc = cfg.services.stage(s.name());
        let mut args: Vec<String> = ["stage", s.name(), "--mode", mode_arg, "--prefix", prefix, "--config", &cfg_path]
            .iter()
            .map(|a| a.to_string())
            .collect();
        if let Some(k) = corrupt {
            args.extend(["--corrupt-step".into(), k.to_string()]);
        }
        if let (Stage::Identifier, Some(i)) = (s, surface) {
            args.extend(["--initial-surface".into(), i.to_string()]);
        }
        let mut cmd = if sc.fifo_priority > 0 && chrt_ok && fifo_permitted(sc.fifo_priority) {
            let mut c = Command::new("chrt");
            c.args(["-f", &sc.fifo_priority.to_string()]).arg(&exe).args(&args);
            c
        } else {
            if sc.fifo_priority > 0 {
                eprintln!(
                    "warning: stage {}: SCHED_FIFO priority {} not permitted here; running with the default scheduler",
                    s.name(),
                    sc.fifo_priority
                );
            }
            let mut c = Command::new(&exe);
            c.args(&args);
            c
        };
        if let Some(level) = antiskid_runtime::logging::level() {
            cmd.env("RUST_LOG", level);
        }
        cmd.spawn().map_err(failed("start a stage process"))
    };

    let mut tracked: Vec<Tracked> = Stage::ALL
        .iter()
        .map(|&stage| Tracked {
            stage,
            health: Health::Up,
            restart_times: Vec::new(),
            restart_due: None,
            died_at: None,
            hung_step: 0,
            hung_wall: Instant::now(),
            stopped_at: None,
            up_step: 0,
            sigcont_due: None,
            fault: None,
            corrupt_step: None,
            base: Heartbeat::default(),
            last: Heartbeat::default(),
            restarts: 0,
        })
        .collect();
    let mut records: Vec<FaultRecord> = Vec::new();
    let mut pending_faults: Vec<crate::faults::Fault> = Vec::new();
    for f in faults {
        if f.kind == FaultKind::Nan {
            let k = (f.at_s / dt).round() as u64;
            tracked[f.stage as usize].corrupt_step = Some(k);
            records.push(FaultRecord {
                kind: "nan".into(),
                stage: f.stage.name().into(),
                at_s: f.at_s,
                injected_step: k,
                injected_t_s: k as f64 * dt,
                detected_by: "consumers reject the sample (non-finite field)".into(),
                outcome: "pending".into(),
                ..FaultRecord::default()
            });
        } else {
            pending_faults.push(*f);
        }
    }
    pending_faults.sort_by(|a, b| a.at_s.total_cmp(&b.at_s));

    for s in Stage::ALL {
        let c = spawn(s, tracked[s as usize].corrupt_step, None)?;
        children.children.push((s, c));
    }

    // wait until every stage is ready
    let start = Instant::now();
    let mut ready = [false; 4];
    while !ready.iter().all(|r| *r) {
        if let Some((stage, status)) = children.reap().into_iter().next() {
            return Err(RunError::Failed(format!(
                "stage {} exited unexpectedly while starting ({status})",
                stage.name()
            )));
        }
        if stop.load(Ordering::Relaxed) {
            return Err(RunError::Failed("interrupted while the stages were starting".into()));
        }
        if start.elapsed() > Duration::from_secs(20) {
            let missing: Vec<&str> = Stage::ALL.iter().zip(ready).filter(|(_, r)| !r).map(|(s, _)| s.name()).collect();
            return Err(RunError::Failed(format!("stages not ready after 20 s: {}", missing.join(", "))));
        }
        for (i, rx) in hb_rx.iter().enumerate() {
            rx.drain(|h| ready[i] |= h.state >= 1).map_err(failed("heartbeat"))?;
        }
        std::thread::sleep(Duration::from_millis(2));
    }
    let ack = |kind: u32, step: u64, down_mask: u32| {
        ack_tx.send(AckMsg { header: Header { step, valid: VALID, ..Header::default() }, kind, down_mask })
    };
    ack(ACK_ROW, u64::MAX, 0).map_err(failed("start the plant"))?;

    let mut rows: Vec<Row> = Vec::new();
    let mut report = RunReport { mode: mode_arg.into(), prefix: prefix.into(), ..RunReport::default() };
    let mut status: Vec<StageStatus> =
        Stage::ALL.iter().map(|s| StageStatus { stage: s.name().into(), ..StageStatus::default() }).collect();
    let mut last_beat = [Instant::now(); 4];
    let mut silent = [false; 4];
    let timeout = Duration::from_secs_f64(sv.heartbeat_timeout_ms / 1000.0);
    let stall = Duration::from_secs_f64(sv.stall_timeout_ms / 1000.0);
    let hang_kill_steps = (sv.hang_kill_after_ms / 1000.0 / dt).ceil() as u64;
    let hang_kill_wall = Duration::from_secs_f64(sv.hang_kill_after_ms / 1000.0);
    // the latest output step of each stage (sensor, estimate, runway, torque)
    let mut out_step: [Option<u64>; 4] = [None; 4];
    let mut latest_snapshot: Option<PlantSnapshot> = None;
    // the identifier's last verdict, for a restarted identifier to resume from
    let mut last_surface: Option<u32> = None;
    let mut k = 0u64; // the next row expected
    let mut last_t = 0.0_f64; // time of the last row
    let mut last_row_wall = Instant::now();
    let mut skip_sent_for = u64::MAX;
    let mut last_dead_scan = Instant::now();
    let mut pending: std::collections::VecDeque<RowMsg> = std::collections::VecDeque::new();
    let chain = [Stage::Estimator, Stage::Identifier, Stage::Nmpc];
    let mut behind_since: [Option<Instant>; 4] = [None; 4];
    let mut last_status = Instant::now();

    // a stage is found dead (reaped): book it, clean its node, schedule the restart
    macro_rules! on_death {
        ($stage:expr, $why:expr, $kind:expr) => {{
            let stage: Stage = $stage;
            let dead_nodes = domain.clean_dead_nodes();
            let t = &mut tracked[stage as usize];
            t.base = Heartbeat {
                steps: t.base.steps + t.last.steps,
                deadline_misses: t.base.deadline_misses + t.last.deadline_misses,
                rejected: t.base.rejected + t.last.rejected,
                max_latency_ns: t.base.max_latency_ns.max(t.last.max_latency_ns),
                overruns: t.base.overruns + t.last.overruns,
                ..Heartbeat::default()
            };
            t.last = Heartbeat::default();
            t.health = Health::Down;
            t.died_at = Some(Instant::now());
            let by = format!(
                "{}{}",
                $why,
                if dead_nodes.iter().any(|d| d == stage.name()) {
                    " + iceoryx2 dead node (stale resources removed)"
                } else {
                    ""
                }
            );
            let idx = book_detection(t, &mut records, $kind, k, last_t, by);
            let rec = &mut records[idx];
            let sc = cfg.services.stage(stage.name());
            let now = Instant::now();
            t.restart_times.retain(|x| now.duration_since(*x).as_secs_f64() < sc.restart_window_s);
            if sc.restart == antiskid_config::RestartPolicy::Never || t.restart_times.len() as u32 >= sc.max_restarts {
                t.health = Health::Exhausted;
                rec.outcome = if sc.restart == antiskid_config::RestartPolicy::Never {
                    "not restarted (restart = never)".into()
                } else {
                    format!("restart policy exhausted ({} restarts within {} s)", sc.max_restarts, sc.restart_window_s)
                };
                if stage == Stage::Plant {
                    return Err(RunError::Failed(format!(
                        "stage plant died at t = {last_t:.3} s and is not restarted: {}",
                        rec.outcome
                    )));
                }
                rec.outcome += ": the brake unit's fallback law finished the stop";
                eprintln!("warning: stage {} died at t = {:.3} s; {}", stage.name(), last_t, rec.outcome);
            } else {
                let delay_ms = sc.restart_delay_for(t.restart_times.len() as u32);
                t.restart_due = Some(if mode == Mode::Lockstep && stage != Stage::Plant {
                    // lockstep: the delay passes in simulated time (the brake unit brakes on)
                    Due::Step(k + ((delay_ms / 1000.0 / dt).ceil() as u64).max(1))
                } else {
                    Due::Wall(now + Duration::from_secs_f64(delay_ms / 1000.0))
                });
            }
        }};
    }

    // one WaitSet: the row notification and a deadline on every stage's heartbeat
    let waiter = Waiter::new().map_err(failed("watch"))?;
    let watch = Watch::new(&waiter, &row_rx, &hb_rx, timeout).map_err(failed("watch"))?;
    let mut woke = Woke::default();
    // a stage hung past `services.hang_kill_after_ms`: continue it (so that SIGKILL is not
    // queued behind a stop), kill it, book the death (the policy restarts it)
    macro_rules! kill_hung {
        ($stage:expr) => {{
            let stage: Stage = $stage;
            eprintln!("warning: stage {} hung for {} ms; killing it", stage.name(), sv.hang_kill_after_ms);
            children.signal(stage, Signal::SIGCONT);
            children.kill(stage);
            on_death!(stage, format!("killed after a hang of {} ms", sv.hang_kill_after_ms), "hung");
        }};
    }

    'rows: loop {
        // 1. what came in
        row_rx.drain(|m| pending.push_back(m)).map_err(failed("receive a row"))?;
        for (i, rx) in hb_rx.iter().enumerate() {
            rx.drain(|h| {
                tracked[i].last = h;
                status[i].update(&h, &tracked[i].base);
                last_beat[i] = Instant::now();
                silent[i] = false;
            })
            .map_err(failed("heartbeat"))?;
            // iceoryx2's heartbeat deadline passed while the loop goes on (a frozen lockstep loop
            // is the stall check's business)
            if woke.missed[i] && !silent[i] && tracked[i].health == Health::Up && last_row_wall.elapsed() < timeout {
                silent[i] = true;
                status[i].silent_episodes += 1;
                eprintln!(
                    "warning: stage {} has not answered for {:.0} ms",
                    Stage::ALL[i].name(),
                    last_beat[i].elapsed().as_secs_f64() * 1000.0
                );
            }
        }
        let newest = |o: &mut Option<u64>, s: u64| *o = Some(o.map_or(s, |x| x.max(s)));
        sensor_rx.drain(|m| newest(&mut out_step[0], m.header.step)).map_err(failed("sensor"))?;
        take_outputs(&est_rx, &rw_rx, &torque_rx, &mut out_step, &mut last_surface)?;
        snap_rx.drain(|m| latest_snapshot = Some(m)).map_err(failed("snapshot"))?;

        // 2. deaths: reaped children, and iceoryx2's dead nodes now and then
        for (stage, st) in children.reap() {
            if tracked[stage as usize].health == Health::Up || tracked[stage as usize].health == Health::Hung {
                on_death!(stage, format!("reaped child ({st})"), "died");
            }
        }
        if last_dead_scan.elapsed() > Duration::from_millis(200) {
            last_dead_scan = Instant::now();
            for name in domain.clean_dead_nodes() {
                if let Some(stage) = Stage::ALL.into_iter().find(|s| s.name() == name)
                    && tracked[stage as usize].health == Health::Up
                {
                    children.kill(stage);
                    on_death!(stage, "iceoryx2 dead node", "died");
                }
            }
        }

        // 3. the rows, in order
        while let Some(msg) = pending.pop_front() {
            if msg.header.step < k {
                continue; // a step a resumed plant did again (its row is kept once)
            }
            report.missing_rows += msg.header.step - k;
            if let Some(p) = profile.as_deref_mut() {
                p.record(&msg);
            }
            let row = msg.body.to_domain();
            progress(&row);
            match row.command {
                CommandKind::Late => report.late_commands += 1,
                CommandKind::Skipped => report.skipped_periods += 1,
                CommandKind::Down => report.down_steps += 1,
                CommandKind::Fresh => {}
            }
            last_t = row.t;
            last_row_wall = Instant::now();
            // a hung plant that answers again
            if tracked[0].health == Health::Hung {
                tracked[0].health = Health::Up;
            }
            // recovery: the first fresh controller torque after the stage is back
            if row.command == CommandKind::Fresh && row.brake_mode == BrakeMode::Controller {
                // (the stage is up again: restarted after a death, or continued after a hang)
                for t in tracked.iter_mut().filter(|t| t.health == Health::Up && t.sigcont_due.is_none()) {
                    if let Some(i) = t.fault.take() {
                        let r = &mut records[i];
                        r.recovered_t_s = Some(row.t);
                        r.recovery_ms = Some(((row.t - r.injected_t_s) * 1000.0).max(0.0));
                        if r.outcome == "pending" {
                            r.outcome = "recovered".into();
                        }
                    }
                }
            }
            rows.push(row);
            if row.last {
                if mode == Mode::Lockstep {
                    ack(ACK_ROW, msg.header.step, 0).map_err(failed("acknowledge the last row"))?;
                }
                break 'rows;
            }
            k = msg.header.step + 1;
            let next_t = row.t + dt;

            // lockstep with a stage down: the plant did not wait for a torque, so the supervisor
            // waits until the stages before the down one have taken this step (a stage that
            // fell behind would skip a sample, and what it computes would depend on timing)
            if mode == Mode::Lockstep && row.command == CommandKind::Down {
                let step = msg.header.step;
                let until = Instant::now() + stall;
                loop {
                    let waiting = (1..4).any(|i| {
                        tracked[1..=i].iter().all(|t| t.health == Health::Up) && out_step[i].is_none_or(|s| s < step)
                    });
                    if !waiting || Instant::now() > until {
                        break;
                    }
                    est_rx.wait(Duration::from_millis(1));
                    take_outputs(&est_rx, &rw_rx, &torque_rx, &mut out_step, &mut last_surface)?;
                }
            }

            // faults due before step k
            while pending_faults.first().is_some_and(|f| f.at_s <= next_t + 1e-9) {
                let f = pending_faults.remove(0);
                let t = &mut tracked[f.stage as usize];
                let mut rec = FaultRecord {
                    stage: f.stage.name().into(),
                    at_s: f.at_s,
                    injected_step: k,
                    injected_t_s: next_t,
                    outcome: "pending".into(),
                    ..FaultRecord::default()
                };
                if t.health != Health::Up {
                    rec.kind = match f.kind {
                        FaultKind::Hang { .. } => "hang".into(),
                        _ => "kill".into(),
                    };
                    rec.outcome = "not injected: the stage was not up".into();
                    records.push(rec);
                    continue;
                }
                match f.kind {
                    FaultKind::Kill => {
                        rec.kind = "kill".into();
                        records.push(rec);
                        t.fault = Some(records.len() - 1);
                        let kill_at = Instant::now();
                        children.kill(f.stage);
                        on_death!(f.stage, "reaped child (signal: 9 (SIGKILL))", "died");
                        let r = records.last_mut().expect("pushed");
                        r.detection_wall_ms = Some(kill_at.elapsed().as_secs_f64() * 1000.0);
                    }
                    FaultKind::Hang { duration_s } => {
                        rec.kind = "hang".into();
                        rec.duration_s = Some(duration_s);
                        records.push(rec);
                        t.fault = Some(records.len() - 1);
                        children.signal(f.stage, Signal::SIGSTOP);
                        t.stopped_at = Some(Instant::now());
                        let steps = (duration_s / dt).round() as u64;
                        t.sigcont_due = Some(if mode == Mode::Lockstep && f.stage != Stage::Plant {
                            Due::Step(k + steps)
                        } else {
                            Due::Wall(Instant::now() + Duration::from_secs_f64(duration_s))
                        });
                    }
                    FaultKind::Nan => {}
                }
            }

            // lockstep: what is due by simulated time, then the acknowledgement
            if mode == Mode::Lockstep {
                for i in 1..4 {
                    let stage = Stage::ALL[i];
                    if tracked[i].sigcont_due.is_some_and(|d| d.reached(k)) {
                        tracked[i].sigcont_due = None;
                        tracked[i].stopped_at = None;
                        children.signal(stage, Signal::SIGCONT);
                        if tracked[i].health == Health::Hung {
                            // the chain catches up on the last step published (simulated time
                            // waits), so that what it computes does not depend on timing
                            let until = Instant::now() + Duration::from_secs(5);
                            while out_step[3].is_none_or(|s| s < k - 1) && Instant::now() < until {
                                torque_rx.wait(Duration::from_millis(2));
                                torque_rx
                                    .drain(|m| newest(&mut out_step[3], m.header.step))
                                    .map_err(failed("torque"))?;
                            }
                            if out_step[3].is_some_and(|s| s >= k - 1) {
                                tracked[i].health = Health::Up;
                            }
                        }
                    }
                    // a stage found hung that answers again by itself
                    if tracked[i].health == Health::Hung
                        && tracked[i].sigcont_due.is_none()
                        && out_step[i].is_some_and(|s| s + 1 >= k)
                    {
                        tracked[i].health = Health::Up;
                    }
                    if tracked[i].health == Health::Hung && k.saturating_sub(tracked[i].hung_step) >= hang_kill_steps {
                        kill_hung!(stage);
                    }
                    if tracked[i].health == Health::Down && tracked[i].restart_due.is_some_and(|d| d.reached(k)) {
                        restart(
                            &mut children,
                            &mut tracked[i],
                            &mut records,
                            &hb_rx[i],
                            &|s| spawn(s, None, last_surface),
                            &mut status[i],
                            k,
                        )?;
                    }
                }
                ack(ACK_ROW, msg.header.step, down_mask(&tracked)).map_err(failed("acknowledge a row"))?;
            }
        }
        if stop.load(Ordering::Relaxed) {
            report.interrupted = true;
            break 'rows;
        }

        // the live status, once a second: simulated time, speed, surface true and identified,
        // per-stage p99 (with a profile) and misses so far, restarts
        if let (Some(f), Some(last)) = (status_line.as_deref_mut(), rows.last())
            && last_status.elapsed() >= Duration::from_secs(1)
        {
            last_status = Instant::now();
            let names = &cfg.surfaces();
            let name = |i: usize| names.get(i).map_or("?", |s| s.name.as_str()).to_string();
            let p99 = match profile.as_deref() {
                Some(p) => {
                    let q = |i: usize| p.histogram(i).value_at_quantile(0.99) as f64 / 1000.0;
                    format!("p99 µs est {:.0} id {:.0} nmpc {:.0} e2e {:.0}; ", q(1), q(3), q(5), q(7))
                }
                None => String::new(),
            };
            let misses: Vec<String> = status.iter().map(|st| st.deadline_misses.to_string()).collect();
            let restarts: u32 = tracked.iter().map(|t| t.restarts).sum();
            f(&format!(
                "t {:6.2} s  v {:5.1} m/s  surface {}/{}  {p99}misses {}  restarts {restarts}",
                last.t,
                last.v,
                name(last.surface),
                name(last.identified),
                misses.join("/")
            ));
        }

        // 4. what is due by wall time: plant restarts and hang ends; realtime restarts
        for i in 0..4 {
            let stage = Stage::ALL[i];
            if (mode == Mode::Realtime || i == 0) && tracked[i].sigcont_due.is_some_and(|d| d.reached(k)) {
                tracked[i].sigcont_due = None;
                tracked[i].stopped_at = None;
                tracked[i].up_step = k;
                children.signal(stage, Signal::SIGCONT);
            }
            if tracked[i].health == Health::Down
                && tracked[i].restart_due.is_some_and(|d| matches!(d, Due::Wall(_)) && d.reached(k))
            {
                restart(
                    &mut children,
                    &mut tracked[i],
                    &mut records,
                    &hb_rx[i],
                    &|s| spawn(s, None, last_surface),
                    &mut status[i],
                    k,
                )?;
                if stage == Stage::Plant {
                    // the new plant resumes from the last snapshot: no physical state is lost
                    if let Some(s) = latest_snapshot {
                        resume_tx.send(s).map_err(failed("send the resume snapshot"))?;
                        k = k.min(s.header.step);
                    }
                    ack(ACK_ROW, u64::MAX, down_mask(&tracked)).map_err(failed("start the restarted plant"))?;
                    last_row_wall = Instant::now();
                }
            }
        }

        // 5. hangs
        let row_silence = last_row_wall.elapsed();
        if mode == Mode::Lockstep {
            if row_silence > stall && skip_sent_for != k && tracked[0].health == Health::Up {
                // which stage's output of step k is missing?
                let culprit = (0..4).find(|&i| out_step[i].is_none_or(|s| s < k)).map(|i| Stage::ALL[i]);
                if let Some(stage) = culprit {
                    let t = &mut tracked[stage as usize];
                    if t.health == Health::Up {
                        found_hung(t, &mut records, k, last_t, "missing output (lockstep stall)");
                    }
                    if stage != Stage::Plant {
                        ack(ACK_SKIP, k, 0).map_err(failed("skip a step"))?;
                        skip_sent_for = k;
                    }
                }
            }
        } else {
            if row_silence.as_secs_f64() * 1000.0 > sv.hang_detect_ms && tracked[0].health == Health::Up && k > 0 {
                found_hung(&mut tracked[0], &mut records, k, last_t, "no trace row (output lag)");
            }
            // a stage whose inputs keep coming but whose outputs do not: its lag behind its
            // newest input (the NMPC's input is the older of estimate and runway result)
            for (j, &stage) in chain.iter().enumerate() {
                let i = stage as usize;
                let input = if stage == Stage::Nmpc { out_step[1].min(out_step[2]) } else { out_step[j] };
                let Some(input) = input else { continue };
                // outputs are expected from the step the stage was (re)started or continued at
                // behind since when (wall time): a stage that just got a burst of input is not hung
                let behind = input > out_step[j + 1].unwrap_or(0).max(tracked[i].up_step);
                let since = *behind_since[i].get_or_insert_with(Instant::now);
                if !behind {
                    behind_since[i] = None;
                }
                let lagging = behind && since.elapsed().as_secs_f64() * 1000.0 > sv.hang_detect_ms;
                if tracked[i].health == Health::Up && lagging {
                    found_hung(&mut tracked[i], &mut records, k, last_t, "output lag");
                } else if tracked[i].health == Health::Hung && !behind {
                    tracked[i].health = Health::Up;
                }
            }
        }
        for i in 0..4 {
            let stage = Stage::ALL[i];
            let too_long = if mode == Mode::Lockstep && i > 0 {
                false
            } else {
                tracked[i].health == Health::Hung && tracked[i].hung_wall.elapsed() > hang_kill_wall
            };
            if too_long {
                kill_hung!(stage);
            }
        }

        // 6. sleep until the next row, a missed heartbeat deadline, or a short while
        woke = if pending.is_empty() {
            watch.wait(Duration::from_millis(if mode == Mode::Lockstep { 5 } else { 2 })).map_err(failed("watch"))?
        } else {
            Woke::default()
        };
    }
    // stop the stages and collect their final heartbeats (state 3) before reaping them
    children.terminate();
    let settle = Instant::now();
    let mut done = [false; 4];
    for (i, t) in tracked.iter().enumerate() {
        done[i] = !children.children.iter().any(|(s, _)| *s == t.stage);
    }
    while settle.elapsed() < Duration::from_millis(800) && !done.iter().all(|d| *d) {
        for (i, rx) in hb_rx.iter().enumerate() {
            rx.drain(|h| {
                status[i].update(&h, &tracked[i].base);
                done[i] |= h.state == 3;
            })
            .map_err(failed("heartbeat"))?;
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    for (i, t) in tracked.iter().enumerate() {
        status[i].restarts = t.restarts;
    }
    let rejected: u64 = status.iter().map(|s| s.rejected).sum();
    for r in records.iter_mut() {
        if r.kind == "nan" {
            r.rejected_by_consumers = Some(rejected);
            r.outcome = if rejected > 0 {
                "rejected by its consumers; the last valid sample was used".into()
            } else {
                "NOT rejected".into()
            };
        } else if r.outcome == "pending" {
            r.outcome = "not recovered before the stop".into();
        }
    }
    report.faults = records;
    report.stages = status;
    report.wall_s = start.elapsed().as_secs_f64();
    drop(watch);
    drop(waiter);
    drop((row_rx, ack_tx, resume_tx, sensor_rx, est_rx, rw_rx, torque_rx, snap_rx, hb_rx));
    drop(node);
    drop(children);

    let run = Run::from_rows(cfg, rows);
    if report.interrupted {
        return Err(RunError::Interrupted(Box::new((run, report))));
    }
    Ok((run, report))
}

/// Note the newest step of the estimator's, identifier's and NMPC's outputs (and the
/// identifier's last verdict).
fn take_outputs(
    est: &Receiver<antiskid_shared_types::ipc::EstimateMsg>,
    rw: &Receiver<antiskid_shared_types::ipc::RunwayMsg>,
    torque: &Receiver<antiskid_shared_types::ipc::TorqueMsg>,
    out_step: &mut [Option<u64>; 4],
    last_surface: &mut Option<u32>,
) -> Result<(), RunError> {
    let newest = |o: &mut Option<u64>, s: u64| *o = Some(o.map_or(s, |x| x.max(s)));
    est.drain(|m| newest(&mut out_step[1], m.header.step)).map_err(failed("estimate"))?;
    rw.drain(|m| {
        newest(&mut out_step[2], m.header.step);
        *last_surface = Some(m.body.surface);
    })
    .map_err(failed("runway"))?;
    torque.drain(|m| newest(&mut out_step[3], m.header.step)).map_err(failed("torque"))
}

/// The fault record a detection belongs to (a new one, of `kind`, if nothing was injected into
/// the stage), with how and when it was detected.
fn book_detection(
    t: &mut Tracked,
    records: &mut Vec<FaultRecord>,
    kind: &str,
    k: u64,
    last_t: f64,
    by: String,
) -> usize {
    let idx = t.fault.unwrap_or_else(|| {
        records.push(FaultRecord {
            kind: kind.into(),
            stage: t.stage.name().into(),
            at_s: last_t,
            injected_step: k,
            injected_t_s: last_t,
            outcome: "pending".into(),
            ..FaultRecord::default()
        });
        records.len() - 1
    });
    t.fault = Some(idx);
    let r = &mut records[idx];
    if r.detected_t_s.is_none() {
        r.detected_by = by;
        r.detected_t_s = Some(last_t.max(r.injected_t_s));
        r.detection_ms = Some((last_t - r.injected_t_s).max(0.0) * 1000.0);
    }
    idx
}

/// Book a stage found hung (at step `k`) and mark it so.
fn found_hung(t: &mut Tracked, records: &mut Vec<FaultRecord>, k: u64, last_t: f64, by: &str) {
    t.health = Health::Hung;
    // an injected hang: the wall clock runs from the SIGSTOP
    t.hung_wall = t.stopped_at.unwrap_or_else(Instant::now);
    t.hung_step = k;
    let i = book_detection(t, records, "hung", k, last_t, by.into());
    if let Some(at) = t.stopped_at
        && records[i].detection_wall_ms.is_none()
    {
        records[i].detection_wall_ms = Some(at.elapsed().as_secs_f64() * 1000.0);
    }
    eprintln!("warning: stage {} is not answering (t = {:.3} s, {by})", t.stage.name(), last_t);
}

/// Start a dead stage again (it joins at step `k`) and wait for its ready heartbeat.
fn restart(
    children: &mut Children,
    t: &mut Tracked,
    records: &mut [FaultRecord],
    hb: &Receiver<Heartbeat>,
    spawn: &dyn Fn(Stage) -> Result<Child, RunError>,
    status: &mut StageStatus,
    k: u64,
) -> Result<(), RunError> {
    hb.drain(|_| {}).map_err(failed("heartbeat"))?;
    let child = spawn(t.stage)?;
    children.children.push((t.stage, child));
    let until = Instant::now() + Duration::from_secs(10);
    let mut ready = false;
    while !ready {
        if Instant::now() > until {
            return Err(RunError::Failed(format!("restarted stage {} not ready after 10 s", t.stage.name())));
        }
        if let Some(c) = children.child(t.stage)
            && let Ok(Some(st)) = c.try_wait()
        {
            return Err(RunError::Failed(format!("restarted stage {} exited at once ({st})", t.stage.name())));
        }
        hb.drain(|h| ready |= h.state >= 1).map_err(failed("heartbeat"))?;
        std::thread::sleep(Duration::from_millis(1));
    }
    t.restart_times.push(Instant::now());
    t.restarts += 1;
    status.restarts = t.restarts;
    t.restart_due = None;
    t.health = Health::Up;
    t.stopped_at = None;
    t.sigcont_due = None;
    // its outputs are expected from step k on
    t.up_step = k;
    if let Some(i) = t.fault {
        let r = &mut records[i];
        r.restarts += 1;
        if let Some(d) = t.died_at {
            r.restart_wall_ms = Some(d.elapsed().as_secs_f64() * 1000.0);
        }
    }
    eprintln!("stage {} restarted", t.stage.name());
    Ok(())
}

/// Whether this process may use SCHED_FIFO at `priority` (tried with `chrt` on a no-op).
fn fifo_permitted(priority: u32) -> bool {
    Command::new("chrt").args(["-f", &priority.to_string(), "true"]).output().is_ok_and(|o| o.status.success())
}
