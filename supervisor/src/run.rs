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
//! an absolute schedule; late torques are not applied and are counted). The supervisor watches
//! every stage by its heartbeat (a stage silent for `services.heartbeat_timeout_ms` is reported
//! as not answering) and by reaping its children (a stage that exits is reported by name).
//! Restarts and fault injection follow (issue 5).

use crate::sim::{IntegratorTotals, Row, Run};
use antiskid_config::{Config, ControllerName};
use antiskid_plant::sensors::NoiseSample;
use antiskid_runtime::Domain;
use antiskid_runtime::channel::{Receiver, Sender};
use antiskid_runtime::stages::Mode;
use antiskid_shared_types::ipc::{AckMsg, COMMAND_LATE, COMMAND_SKIPPED, Header, Heartbeat, RowMsg, Stage, VALID};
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
}

impl std::fmt::Display for RunError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Input(m) | Self::Failed(m) => write!(f, "{m}"),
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
    fn check_alive(&mut self) -> Result<(), RunError> {
        for (stage, child) in &mut self.children {
            if let Ok(Some(status)) = child.try_wait() {
                return Err(RunError::Failed(format!("stage {} exited unexpectedly ({status})", stage.name())));
            }
        }
        Ok(())
    }
}

impl Children {
    /// Ask every child to stop (SIGTERM: each stage sends its final heartbeat and exits).
    fn terminate(&self) {
        use nix::sys::signal::{Signal, kill};
        use nix::unistd::Pid;
        for (_, child) in &self.children {
            let _ = kill(Pid::from_raw(child.id() as i32), Signal::SIGTERM);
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

fn row_from(msg: &RowMsg) -> Row {
    let t = &msg.torque;
    Row {
        step: msg.header.step,
        t: msg.t_s,
        x: msg.x_m,
        v: msg.v_mps,
        surface: msg.surface as usize,
        optimal_slip: msg.optimal_slip,
        omega: msg.omega_radps,
        slip: msg.slip,
        torque: msg.torque_nm,
        torque_cmd: t.body.torque_nm,
        mu: msg.mu,
        load_wheel: msg.load_wheel_n,
        load_front: msg.load_front_n,
        decel: msg.decel_mps2,
        measured: msg.measured,
        noise: NoiseSample { wheel_speed_radps: msg.noise_wheel_speed_radps, ground_speed_rel: msg.noise_ground_speed_rel },
        estimate: t.estimate,
        runway: t.runway,
        identified: t.identified as usize,
        eps_ref: t.eps_ref,
        sqp_iterations: t.sqp_iterations,
        qp_iterations: t.qp_iterations,
        solver_fallback: t.solver_fallback != 0,
        brake_mode: msg.brake_mode,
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
}

impl StageStatus {
    /// Take the figures of a heartbeat.
    fn update(&mut self, h: &Heartbeat) {
        self.steps = h.steps;
        self.deadline_misses = h.deadline_misses;
        self.rejected = h.rejected;
        self.max_latency_us = h.max_latency_ns as f64 / 1000.0;
        self.last_compute_us = h.last_compute_ns as f64 / 1000.0;
        self.overruns = h.overruns;
    }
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
    /// Trace rows that never reached the supervisor.
    pub missing_rows: u64,
}

impl RunReport {
    /// The per-stage status table printed at the end of a run.
    pub fn table(&self) -> String {
        let mut s = format!(
            "  {:<11}{:>8}{:>10}{:>10}{:>14}{:>12}{:>10}\n",
            "stage", "steps", "misses", "rejected", "max lat. µs", "overruns", "silent"
        );
        for st in &self.stages {
            s += &format!(
                "  {:<11}{:>8}{:>10}{:>10}{:>14.1}{:>12}{:>10}\n",
                st.stage, st.steps, st.deadline_misses, st.rejected, st.max_latency_us, st.overruns, st.silent_episodes
            );
        }
        s += &format!(
            "  {} mode, run prefix {}, wall time {:.2} s; {} late torque commands, {} skipped periods, {} missing rows\n",
            self.mode, self.prefix, self.wall_s, self.late_commands, self.skipped_periods, self.missing_rows
        );
        s
    }
}

/// Run one stop with the four stages as processes. `prefix` names the run's iceoryx2 domain;
/// `progress` is called after every row.
pub fn run_stages(cfg: &Config, prefix: &str, mode: Mode, stop: Arc<AtomicBool>, progress: &mut dyn FnMut(&Row)) -> Result<(Run, RunReport), RunError> {
    let controller = cfg.controller.name;
    if !matches!(controller, ControllerName::MsdNmpc | ControllerName::SlipNmpc | ControllerName::MsdPbm) {
        return Err(RunError::Input(format!(
            "controller {}: `run` runs msd-nmpc, slip-nmpc or msd-pbm (the oracle and constant torque are single-process references: use `simulate`)",
            controller.as_str()
        )));
    }
    if cfg.controller.ideal_identification {
        return Err(RunError::Input("controller.ideal_identification = true: not supported by `run` yet (use `simulate`)".into()));
    }
    let domain = Domain::new(prefix).map_err(|e| RunError::Input(e.to_string()))?;
    domain.remove_leftovers();
    std::fs::create_dir_all(&domain.root).map_err(failed("create the run directory"))?;
    let cfg_path = format!("{}config.toml", domain.root);
    std::fs::write(&cfg_path, cfg.to_toml_string()).map_err(failed("write the run config"))?;

    // declared first so that it is dropped last: the supervisor's own ports and node go first,
    // then the children are stopped and reaped, then the domain's files are removed
    let mut children = Children { domain: domain.clone(), children: Vec::new() };
    // the supervisor's own ports exist before any stage starts
    let node = domain.node("supervisor").map_err(failed("supervisor node"))?;
    let row_rx: Receiver<RowMsg> = domain.receiver(&node, &domain.names.row()).map_err(failed("row channel"))?;
    let ack_tx: Sender<AckMsg> = domain.sender(&node, &domain.names.ack()).map_err(failed("ack channel"))?;
    // the supervisor creates every service of the run with the explicit limits of
    // `antiskid_shared_types::ipc::limits` before any stage starts; the stages only open them
    use antiskid_shared_types::ipc::{EstimateMsg, PlantSnapshot, RunwayMsg, SensorMsg, TorqueMsg};
    let n = &domain.names;
    let created = (
        domain.pubsub::<SensorMsg>(&node, &n.sensor()).map_err(failed("create the sensor service"))?,
        domain.pubsub::<EstimateMsg>(&node, &n.estimate()).map_err(failed("create the estimate service"))?,
        domain.pubsub::<RunwayMsg>(&node, &n.runway()).map_err(failed("create the runway service"))?,
        domain.pubsub::<TorqueMsg>(&node, &n.torque()).map_err(failed("create the torque service"))?,
        domain.pubsub::<PlantSnapshot>(&node, &n.snapshot()).map_err(failed("create the snapshot service"))?,
    );
    let mut hb_rx = Vec::new();
    for s in Stage::ALL {
        let rx: Receiver<Heartbeat> = domain.receiver(&node, &domain.names.heartbeat(s)).map_err(failed("heartbeat channel"))?;
        hb_rx.push((s, rx));
    }

    let exe = std::env::current_exe().map_err(failed("find the antiskid executable"))?;
    let mode_arg = if mode == Mode::Lockstep { "lockstep" } else { "realtime" };
    let chrt_ok = Command::new("chrt").arg("--version").output().is_ok_and(|o| o.status.success());
    for s in Stage::ALL {
        let sc = cfg.services.stage(s.name());
        let args = ["stage", s.name(), "--mode", mode_arg, "--prefix", prefix, "--config", &cfg_path];
        let mut cmd = if sc.fifo_priority > 0 && chrt_ok && fifo_permitted(sc.fifo_priority) {
            let mut c = Command::new("chrt");
            c.args(["-f", &sc.fifo_priority.to_string()]).arg(&exe).args(args);
            c
        } else {
            if sc.fifo_priority > 0 {
                eprintln!("warning: stage {}: SCHED_FIFO priority {} not permitted here; running with the default scheduler", s.name(), sc.fifo_priority);
            }
            let mut c = Command::new(&exe);
            c.args(args);
            c
        };
        let child = cmd.spawn().map_err(failed("start a stage process"))?;
        children.children.push((s, child));
    }

    // wait until every stage is ready
    let start = Instant::now();
    let mut ready = [false; 4];
    while !ready.iter().all(|r| *r) {
        children.check_alive()?;
        if stop.load(Ordering::Relaxed) {
            return Err(RunError::Failed("interrupted while the stages were starting".into()));
        }
        if start.elapsed() > Duration::from_secs(20) {
            let missing: Vec<&str> = Stage::ALL.iter().zip(ready).filter(|(_, r)| !r).map(|(s, _)| s.name()).collect();
            return Err(RunError::Failed(format!("stages not ready after 20 s: {}", missing.join(", "))));
        }
        for (i, (_, rx)) in hb_rx.iter().enumerate() {
            rx.drain(|h| ready[i] |= h.state >= 1).map_err(failed("heartbeat"))?;
        }
        std::thread::sleep(Duration::from_millis(2));
    }
    let ack = |step: u64| ack_tx.send(AckMsg { header: Header { step, valid: VALID, ..Header::default() } });
    ack(u64::MAX).map_err(failed("start the plant"))?;

    let mut rows = Vec::new();
    let mut totals = IntegratorTotals::default();
    let mut report = RunReport { mode: mode_arg.into(), prefix: prefix.into(), ..RunReport::default() };
    let mut status: Vec<StageStatus> = Stage::ALL.iter().map(|s| StageStatus { stage: s.name().into(), ..StageStatus::default() }).collect();
    let mut last_beat = [Instant::now(); 4];
    let mut silent = [false; 4];
    let timeout = Duration::from_secs_f64(cfg.services.heartbeat_timeout_ms / 1000.0);
    let mut k = 0u64;
    let mut pending: std::collections::VecDeque<RowMsg> = std::collections::VecDeque::new();
    'rows: loop {
        // every row is kept: take all that are waiting, in order
        while pending.is_empty() {
            row_rx.drain(|m| pending.push_back(m)).map_err(failed("receive a row"))?;
            if !pending.is_empty() {
                break;
            }
            for (i, (_, rx)) in hb_rx.iter().enumerate() {
                rx.drain(|h| {
                    status[i].update(&h);
                    last_beat[i] = Instant::now();
                    silent[i] = false;
                })
                .map_err(failed("heartbeat"))?;
                if !silent[i] && last_beat[i].elapsed() > timeout {
                    silent[i] = true;
                    status[i].silent_episodes += 1;
                    eprintln!("warning: stage {} has not answered for {:.0} ms", Stage::ALL[i].name(), last_beat[i].elapsed().as_secs_f64() * 1000.0);
                }
            }
            row_rx.wait(Duration::from_millis(100));
            row_rx.drain(|m| pending.push_back(m)).map_err(failed("receive a row"))?;
            if pending.is_empty() {
                children.check_alive()?;
                if stop.load(Ordering::Relaxed) {
                    return Err(RunError::Failed(format!("interrupted at step {k}")));
                }
            }
        }
        while let Some(msg) = pending.pop_front() {
            if msg.header.step < k {
                continue; // a duplicate (cannot happen with one plant; kept safe)
            }
            report.missing_rows += msg.header.step - k;
            k = msg.header.step;
            let row = row_from(&msg);
            progress(&row);
            rows.push(row);
            let [substeps, newton, redos, failures] = msg.integrator;
            totals.add_raw(substeps, newton, redos, failures);
            match msg.command {
                COMMAND_LATE => report.late_commands += 1,
                COMMAND_SKIPPED => report.skipped_periods += 1,
                _ => {}
            }
            if mode == Mode::Lockstep {
                ack(k).map_err(failed("acknowledge a row"))?;
            }
            if msg.last != 0 {
                break 'rows;
            }
            k += 1;
        }
    }
    // stop the stages and collect their final heartbeats (state 3) before reaping them
    children.terminate();
    let settle = Instant::now();
    let mut done = [false; 4];
    while settle.elapsed() < Duration::from_millis(800) && !done.iter().all(|d| *d) {
        for (i, (_, rx)) in hb_rx.iter().enumerate() {
            rx.drain(|h| {
                status[i].update(&h);
                done[i] |= h.state == 3;
            })
            .map_err(failed("heartbeat"))?;
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    report.stages = status;
    report.wall_s = start.elapsed().as_secs_f64();
    drop(row_rx);
    drop(ack_tx);
    drop(hb_rx);
    drop(created);
    drop(node);
    drop(children);

    let metrics = crate::sim::metrics_of(&rows, cfg.simulation.stop_speed_mps);
    let surface_names = cfg.surfaces().iter().map(|s| s.name.clone()).collect();
    Ok((Run { controller, rows, metrics, integrator: totals, surface_names }, report))
}

/// Whether this process may use SCHED_FIFO at `priority` (tried with `chrt` on a no-op).
fn fifo_permitted(priority: u32) -> bool {
    Command::new("chrt").args(["-f", &priority.to_string(), "true"]).output().is_ok_and(|o| o.status.success())
}
