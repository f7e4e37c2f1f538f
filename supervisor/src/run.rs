//! `antiskid run`: the supervisor of the multi-process system.
//!
//! It validates the config (before anything starts), makes the run's iceoryx2 domain, writes the
//! resolved config where the stages read it, starts the four stage processes (this same
//! executable with the hidden `stage` subcommand), waits until each has reported ready, runs
//! the stop and shuts everything down: SIGTERM to every child, reaping them, and removing the
//! domain's shared memory and files, also on Ctrl-C/SIGTERM and on a failed stage.
//!
//! Implemented so far: `--mode lockstep` (the plant advances only when the torque of the step
//! and the supervisor's acknowledgement of its trace row are in; the trace is bit-identical to
//! `antiskid simulate`). Realtime mode, deadline monitoring, restarts and fault injection
//! follow.

use crate::sim::{IntegratorTotals, Row, Run};
use antiskid_config::{Config, ControllerName};
use antiskid_model::metrics::{self, Sample};
use antiskid_plant::sensors::NoiseSample;
use antiskid_runtime::Domain;
use antiskid_runtime::channel::{Receiver, Sender};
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

impl Drop for Children {
    fn drop(&mut self) {
        use nix::sys::signal::{Signal, kill};
        use nix::unistd::Pid;
        for (_, child) in &self.children {
            let _ = kill(Pid::from_raw(child.id() as i32), Signal::SIGTERM);
        }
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
    }
}

/// Run one stop in lockstep with the four stages as processes. `prefix` names the run's
/// iceoryx2 domain; `progress` is called after every row.
pub fn run_lockstep(cfg: &Config, prefix: &str, stop: Arc<AtomicBool>, progress: &mut dyn FnMut(&Row)) -> Result<Run, RunError> {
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

    // the supervisor's own ports exist before any stage starts
    let node = domain.node("supervisor").map_err(failed("supervisor node"))?;
    let row_rx: Receiver<RowMsg> = domain.receiver(&node, &domain.names.row()).map_err(failed("row channel"))?;
    let ack_tx: Sender<AckMsg> = domain.sender(&node, &domain.names.ack()).map_err(failed("ack channel"))?;
    let mut hb_rx = Vec::new();
    for s in Stage::ALL {
        let rx: Receiver<Heartbeat> = domain.receiver(&node, &domain.names.heartbeat(s)).map_err(failed("heartbeat channel"))?;
        hb_rx.push((s, rx));
    }

    let exe = std::env::current_exe().map_err(failed("find the antiskid executable"))?;
    let mut children = Children { domain: domain.clone(), children: Vec::new() };
    for s in Stage::ALL {
        let child = Command::new(&exe)
            .args(["stage", s.name(), "--prefix", prefix, "--config", &cfg_path])
            .spawn()
            .map_err(failed("start a stage process"))?;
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
    let mut k = 0u64;
    loop {
        let msg = loop {
            match row_rx.wait_for(|m| m.header.step == k, &stop, Duration::from_millis(500)).map_err(failed("receive a row"))? {
                Some(m) => break m,
                None => {
                    children.check_alive()?;
                    if stop.load(Ordering::Relaxed) {
                        return Err(RunError::Failed(format!("interrupted at step {k}")));
                    }
                }
            }
        };
        let row = row_from(&msg);
        progress(&row);
        rows.push(row);
        let [substeps, newton, redos, failures] = msg.integrator;
        totals.add_raw(substeps, newton, redos, failures);
        ack(k).map_err(failed("acknowledge a row"))?;
        if msg.last != 0 {
            break;
        }
        k += 1;
    }
    drop(children);
    drop(node);
    domain.remove_leftovers();

    let samples: Vec<Sample> = rows
        .iter()
        .map(|r| Sample { t: r.t, x: r.x, v: r.v, slip: r.slip, torque: r.torque, surface: r.surface, ops: r.optimal_slip, identified: r.identified })
        .collect();
    let metrics = metrics::compute(&samples, cfg.simulation.stop_speed_mps);
    let surface_names = cfg.surfaces().iter().map(|s| s.name.clone()).collect();
    Ok(Run { controller, rows, metrics, integrator: totals, surface_names })
}
