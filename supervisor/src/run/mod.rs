//! `antiskid run`: the supervisor of the multi-process system.
//!
//! It makes the run's iceoryx2 domain, writes the resolved config where the stages read it,
//! creates every service with its limits, starts the four stage processes (this same executable
//! with the hidden `stage` subcommand), runs the stop and shuts everything down: SIGTERM to every
//! child, reaping them, and removing the domain's shared memory and files, also on Ctrl-C/SIGTERM
//! and on a failure.
//!
//! Modes (see `services/plant/service/src/lib.rs`): `lockstep` (the plant advances only when the
//! torque of the step and the supervisor's acknowledgement of its trace row are in; the trace is
//! bit-identical to `antiskid simulate`) and `realtime` (the plant ticks every control period on
//! an absolute schedule; late torques are not applied and are counted).
//!
//! The supervisor watches every stage four ways: an iceoryx2 WaitSet deadline on its heartbeat
//! (`services.heartbeat_timeout_ms`; a missed one is reported and counted as `silent`), reaping
//! its children, iceoryx2's dead-node detection (which also removes a dead node's stale ports),
//! and the outputs it subscribes to (lockstep: the stage whose output the loop waits for, when
//! `/proc` shows it stopped, or when it has made no progress for `services.stall_timeout_ms` and
//! used no CPU time; realtime: whose output has lagged its newest input for longer than
//! `services.hang_detect_ms`). A dead stage is restarted by its policy, a hung one killed after
//! `services.hang_kill_after_ms`; `--kill`, `--hang`, `--nan` and `--chaos` inject faults
//! (see `crate::faults`), and the summary lists each with its detection, recovery and cost.
//!
//! The stages' health and the lockstep gates, the restart policies and the fault book are the
//! pure core's (`antiskid-supervisor-core`, on the supervisor's clock as [`Time`]); here:
//! [`report`] (what the summary says), `children` (the processes), `supervisor` (the loop).

mod children;
pub mod report;
mod supervisor;

pub use children::FifoPlan;
pub use report::{FaultRecord, RunReport, StageStatus};

use antiskid_config::{Config, RestartPolicy, StageConfig};
use antiskid_pipeline::{Row, Run};
use antiskid_runtime::Domain;
use antiskid_runtime::channel::{Receiver, Sender};
use antiskid_runtime::stage::Mode;
use antiskid_shared_types::ipc::{
    AckMsg, EstimateMsg, Heartbeat, PlantSnapshot, RowMsg, RunwayMsg, SensorMsg, Stage, TorqueMsg,
};
use antiskid_supervisor_core::{Counters, RestartRule};
use std::sync::Arc;
use std::sync::atomic::AtomicBool;

/// Why a run failed.
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    /// Bad input, found before anything started (exit code 2).
    #[error("{0}")]
    Input(String),
    /// Something failed while running (exit code 1).
    #[error("{0}")]
    Failed(String),
    /// Ctrl-C/SIGTERM: the rows received so far and the report.
    #[error("interrupted after {} steps", .0.0.rows.len())]
    Interrupted(Box<(Run, RunReport)>),
    /// The plant died and could not be restarted: the rows so far and the report (exit code 1).
    #[error("{0}")]
    PlantLost(String, Box<(Run, RunReport)>),
}

/// The core's restart rule of a stage's `[services.STAGE]`.
pub(crate) fn restart_rule(sc: &StageConfig) -> RestartRule {
    RestartRule {
        restart: sc.restart == RestartPolicy::OnFailure,
        max_restarts: sc.max_restarts,
        window_s: sc.restart_window_s,
        delay_ms: sc.restart_delay_ms,
        backoff: sc.restart_backoff,
    }
}

/// The counters of a heartbeat.
pub(crate) fn counters(h: &Heartbeat) -> Counters {
    Counters {
        steps: h.steps,
        deadline_misses: h.deadline_misses,
        rejected: h.rejected,
        max_latency_ns: h.max_latency_ns,
        overruns: h.overruns,
    }
}

pub(crate) fn failed<E: std::fmt::Display>(what: &str) -> impl FnOnce(E) -> RunError + '_ {
    move |e| RunError::Failed(format!("{what}: {e}"))
}

/// Everything `run_stages` returns.
pub type RunResult = Result<(Run, RunReport), RunError>;

/// Who watches a run from outside: the latency profile, a callback per trace row, the live
/// status line.
#[derive(Default)]
pub struct Observers<'a> {
    pub profile: Option<&'a mut crate::profile::Profile>,
    pub progress: Option<&'a mut dyn FnMut(&Row)>,
    pub status_line: Option<&'a mut dyn FnMut(&str)>,
}

/// The supervisor's own node and ports. It creates every service of the run with the limits of
/// `antiskid_shared_types::ipc::limits` before any stage starts (the stages only open them), and
/// subscribes to every stage's output to see who stopped answering.
pub(crate) struct Ports {
    pub row: Receiver<RowMsg>,
    pub ack: Sender<AckMsg>,
    pub resume: Sender<PlantSnapshot>,
    pub sensor: Receiver<SensorMsg>,
    pub estimate: Receiver<EstimateMsg>,
    pub runway: Receiver<RunwayMsg>,
    pub torque: Receiver<TorqueMsg>,
    pub snapshot: Receiver<PlantSnapshot>,
    pub heartbeat: Vec<Receiver<Heartbeat>>,
    // last: the ports go before their node
    _node: antiskid_runtime::IpcNode,
}

impl Ports {
    fn open(domain: &Domain) -> Result<Self, RunError> {
        let node = domain.node("supervisor").map_err(failed("supervisor node"))?;
        let n = &domain.names;
        let mut heartbeat = Vec::new();
        for s in Stage::ALL {
            heartbeat.push(domain.receiver(&node, &n.heartbeat(s)).map_err(failed("heartbeat channel"))?);
        }
        Ok(Self {
            row: domain.receiver(&node, &n.row()).map_err(failed("row channel"))?,
            ack: domain.sender(&node, &n.ack()).map_err(failed("ack channel"))?,
            resume: domain.sender(&node, &n.resume()).map_err(failed("resume channel"))?,
            sensor: domain.receiver(&node, &n.sensor()).map_err(failed("sensor channel"))?,
            estimate: domain.receiver(&node, &n.estimate()).map_err(failed("estimate channel"))?,
            runway: domain.receiver(&node, &n.runway()).map_err(failed("runway channel"))?,
            torque: domain.receiver(&node, &n.torque()).map_err(failed("torque channel"))?,
            snapshot: domain.receiver(&node, &n.snapshot()).map_err(failed("snapshot channel"))?,
            heartbeat,
            _node: node,
        })
    }
}

/// Run one stop with the four stages as processes. `prefix` names the run's iceoryx2 domain;
/// `faults` are injected as the stop reaches their times. On Ctrl-C/SIGTERM (`stop`) the rows
/// received so far come back as [`RunError::Interrupted`].
pub fn run_stages(
    cfg: &Config,
    prefix: &str,
    mode: Mode,
    faults: &[crate::faults::Fault],
    observers: Observers,
    stop: Arc<AtomicBool>,
) -> RunResult {
    let _span = tracing::info_span!("supervisor", run = prefix).entered();
    // declared first, dropped last: the run's IPC files are owner-only, what the caller writes
    // after the run follows the user's umask
    let _umask = antiskid_runtime::domain::OwnerOnlyUmask::set();
    let domain = Domain::new(prefix).map_err(|e| RunError::Input(e.to_string()))?;
    // the run's lock first: a prefix in use is refused before anything is started or removed;
    // held (declared first, dropped last) until everything of the run is gone
    let _lock = domain.lock().map_err(|e| match e {
        antiskid_runtime::LockError::InUse { .. } => RunError::Input(format!("--prefix: {e}")),
        other => RunError::Failed(other.to_string()),
    })?;
    for (dead, files) in antiskid_runtime::remove_dead_runs().map_err(|e| RunError::Input(e.to_string()))? {
        tracing::info!("removed {files} files of the dead run {dead}");
    }
    domain.remove_leftovers();
    // after the dead runs' segments are gone: the room left is this run's
    antiskid_runtime::domain::check_shm_space().map_err(|e| RunError::Input(e.to_string()))?;
    let fifo = FifoPlan::of(cfg, mode);
    if let Some(refusal) = fifo.refusal() {
        if cfg.services.require_realtime {
            return Err(RunError::Input(format!("services.require_realtime: {refusal}")));
        }
        tracing::warn!("{refusal}; those stages run on the default scheduler");
    }
    std::fs::create_dir_all(&domain.root).map_err(failed("create the run directory"))?;
    let cfg_path = format!("{}config.toml", domain.root);
    std::fs::write(&cfg_path, fifo.apply(cfg).to_toml_string()).map_err(failed("write the run config"))?;
    let launcher = children::Launcher::new(mode, prefix, &cfg_path).map_err(failed("find the executable"))?;
    // declared first, dropped last: the ports and the WaitSet go first, then the children are
    // stopped and reaped, then the domain's files are removed
    let mut children = children::Children::new(domain.clone());
    let ports = Ports::open(&domain)?;
    domain.restrict();
    let waiter = antiskid_runtime::watch::Waiter::new().map_err(failed("watch"))?;
    let sup =
        supervisor::Supervisor::new(cfg, mode, &domain, &ports, &waiter, &mut children, launcher, faults, observers)?;
    sup.run(&stop)
}
