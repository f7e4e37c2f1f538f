//! What every stage process shares: its command line, its context (mode, domain, config,
//! options, stop flag), its deadline monitor and heartbeat, and the loop of a stage with one
//! input and one output (estimator, identifier).
//!
//! **Deadline monitoring**: every stage measures, every step, its compute time and its latency
//! from the step's sensor timestamp to its own publish, counts the steps over its budget
//! (`services.STAGE.deadline_ms`), and reports them in its heartbeat every
//! `services.heartbeat_period_steps` steps. The estimator, identifier and controller sleep on
//! iceoryx2 events (a listener per input, woken by the producer's notifier) rather than
//! spinning: on 2 cores, four spinning stages would starve each other and the plant.

use crate::channel::{Input, Payload, Receiver, Sender};
use crate::{Domain, IpcError};
use antiskid_config::Config;
use antiskid_shared_types::ipc::{BeatState, Checked, Header, Heartbeat, Stage, VALID};
use iceoryx2::node::Node;
use iceoryx2::prelude::ipc;
use std::fmt::Debug;
use std::io::Write;
use std::path::PathBuf;
use std::sync::atomic::AtomicBool;
use std::time::Duration;

/// How long a stage waits for an input before it gives up (the supervisor watches it anyway).
pub const INPUT_TIMEOUT: Duration = Duration::from_secs(3600);

/// Lockstep or realtime (see `services/plant/service/src/lib.rs`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum Mode {
    /// The plant advances only when the step's torque and the supervisor's acknowledgement are
    /// in: deterministic, bit-identical to `simulate`.
    Lockstep,
    /// The plant ticks every control period on an absolute schedule.
    Realtime,
}

impl Mode {
    pub fn name(self) -> &'static str {
        match self {
            Mode::Lockstep => "lockstep",
            Mode::Realtime => "realtime",
        }
    }
}

/// The command line of a stage process: `antiskid stage NAME …` and the stage binaries
/// (`plant`, `estimator`, `identifier`, `nmpc`) take the same arguments.
#[derive(Clone, Debug, clap::Args)]
pub struct StageArgs {
    #[arg(long, value_name = "MODE")]
    pub mode: Mode,
    /// The run prefix: names the run's iceoryx2 domain.
    #[arg(long, value_name = "PREFIX")]
    pub prefix: String,
    /// The run's resolved config (the supervisor writes it into the run directory).
    #[arg(long, value_name = "FILE")]
    pub config: PathBuf,
    /// Fault injection: publish the output of this step with a NaN in it.
    #[arg(long, value_name = "STEP")]
    pub corrupt_step: Option<u64>,
    /// Identifier: start from these surface indices, one per wheel (lo,li,ri,ro) or one for
    /// all (a restart resumes from the last verdict).
    #[arg(long, value_name = "INDEX,...", value_delimiter = ',')]
    pub initial_surface: Vec<usize>,
    /// The supervisor that started this stage: the stage exits if that process is not (or no
    /// longer) its parent, and gets SIGTERM when it dies.
    #[arg(long, value_name = "PID")]
    pub supervisor_pid: Option<u32>,
}

impl StageArgs {
    /// `--initial-surface` as one surface per wheel (one index stands for all four); `None`
    /// when not given (or not one or four indices).
    pub fn initial_surfaces(&self) -> Option<[usize; antiskid_shared_types::WHEELS]> {
        match self.initial_surface[..] {
            [all] => Some([all; antiskid_shared_types::WHEELS]),
            [lo, li, ri, ro] => Some([lo, li, ri, ro]),
            _ => None,
        }
    }
}

/// Everything a stage loop runs with.
pub struct StageContext<'a> {
    pub stage: Stage,
    pub mode: Mode,
    pub domain: &'a Domain,
    pub cfg: &'a Config,
    pub args: &'a StageArgs,
    /// Set by SIGINT/SIGTERM: the loop finishes and the stage exits cleanly.
    pub stop: &'a AtomicBool,
}

impl StageContext<'_> {
    /// Whether the output of `step` is to be corrupted (fault injection).
    pub fn corrupt(&self, step: u64) -> bool {
        self.args.corrupt_step == Some(step)
    }

    pub fn stopped(&self) -> bool {
        self.stop.load(std::sync::atomic::Ordering::Relaxed)
    }
}

/// A stage loop: runs until the stop (lockstep: the last row) or `stop` is set.
pub type StageLoop = fn(&StageContext) -> Result<(), IpcError>;

/// A stage's own bookkeeping: sequence numbers, latency and compute time, deadline misses,
/// heartbeats. Fixed-size state only: nothing allocates in the loop.
pub struct Monitor {
    hb: Sender<Heartbeat>,
    pid: u32,
    pub deadline_ns: u64,
    /// Realtime mode: a latency over the deadline is a miss (in lockstep simulated time waits
    /// for every stage, so a wall-clock latency misses nothing).
    realtime: bool,
    period: u64,
    seq: u64,
    pub status: Heartbeat,
}

impl Monitor {
    /// Opens the stage's heartbeat, applies its real-time settings and reports it ready.
    pub fn new(ctx: &StageContext, node: &Node<ipc::Service>) -> Result<Self, IpcError> {
        let stage = ctx.stage;
        let sc = ctx.cfg.services.stage(stage.name());
        for w in crate::apply_realtime(sc.cpu, sc.lock_memory) {
            tracing::warn!("{w}");
        }
        let hb: Sender<Heartbeat> = ctx.domain.sender(node, &ctx.domain.names.heartbeat(stage))?;
        let mut m = Self {
            hb,
            pid: std::process::id(),
            deadline_ns: (sc.deadline_ms * 1e6) as u64,
            realtime: ctx.mode == Mode::Realtime,
            period: u64::from(ctx.cfg.services.heartbeat_period_steps),
            seq: 0,
            status: Heartbeat { stage: stage as u32, state: BeatState::Ready as u32, ..Heartbeat::default() },
        };
        // what the kernel has for the loop's thread (set in `stage_main`), in every heartbeat
        let sched = crate::sched::current();
        (m.status.sched_policy, m.status.sched_priority) = (sched.policy, sched.priority);
        m.beat()?; // ready
        m.status.state = BeatState::Running as u32;
        Ok(m)
    }

    fn beat(&mut self) -> Result<(), IpcError> {
        self.status.header = Header {
            step: self.status.steps,
            valid: VALID,
            pid: self.pid,
            publish_ts_ns: crate::now_ns(),
            ..Header::default()
        };
        self.hb.send(self.status)
    }

    /// The header of an output of step `step` derived from a sensor sample stamped `sensor_ts`.
    pub fn header(&mut self, step: u64, sensor_ts: u64) -> Header {
        self.seq += 1;
        Header {
            step,
            seq: self.seq,
            sensor_ts_ns: sensor_ts,
            publish_ts_ns: crate::now_ns(),
            valid: VALID,
            pid: self.pid,
            ..Header::default()
        }
    }

    /// [`Monitor::header`] of an output computed from an input published at `input_publish`
    /// and taken at `received` (for the hop latencies of `--profile`).
    pub fn header_from(&mut self, step: u64, sensor_ts: u64, received: u64, input_publish: u64) -> Header {
        Header { received_ns: received, input_publish_ns: input_publish, ..self.header(step, sensor_ts) }
    }

    /// Book one step: compute started at `start_ns`, output published with header `h`.
    pub fn step_done(&mut self, h: &Header, start_ns: u64) -> Result<(), IpcError> {
        let s = &mut self.status;
        s.steps += 1;
        s.last_compute_ns = h.publish_ts_ns.saturating_sub(start_ns);
        s.last_latency_ns = h.publish_ts_ns.saturating_sub(h.sensor_ts_ns);
        s.max_latency_ns = s.max_latency_ns.max(s.last_latency_ns);
        if self.realtime && s.last_latency_ns > self.deadline_ns {
            s.deadline_misses += 1;
        }
        if s.steps.is_multiple_of(self.period) { self.beat() } else { Ok(()) }
    }

    /// Book a step without an output of this stage's own (the plant's held or fallback steps):
    /// the heartbeat keeps coming.
    pub fn tick(&mut self) -> Result<(), IpcError> {
        self.status.steps += 1;
        if self.status.steps.is_multiple_of(self.period) { self.beat() } else { Ok(()) }
    }

    /// The last heartbeat (state "finished").
    pub fn finish(&mut self) {
        self.status.state = BeatState::Finished as u32;
        let _ = self.beat();
    }
}

/// The loop of a stage with one input and one output: wait for the input of the next step,
/// compute the output with `compute` (given `None` for a rejected input), corrupt it if the
/// fault injection asks (`corrupt`), publish it with its header, book the step. Runs until the
/// input stops (stop request).
pub fn relay<I, O>(
    ctx: &StageContext,
    mon: &mut Monitor,
    rx: &Receiver<I>,
    tx: &Sender<O>,
    mut compute: impl FnMut(u64, Option<&I>) -> O,
    corrupt: impl Fn(&mut O),
    header_of: impl Fn(&mut O) -> &mut Header,
) -> Result<(), IpcError>
where
    I: Payload + Checked,
    O: Payload,
{
    let mut next = 0u64;
    while let Some(input) = rx.wait_input(next, ctx.stop, INPUT_TIMEOUT)? {
        let t0 = crate::now_ns();
        let m = *input.header();
        let mut out = match &input {
            Input::Fresh(i) => compute(m.step, Some(i)),
            Input::Rejected(_) => compute(m.step, None),
        };
        if ctx.corrupt(m.step) {
            corrupt(&mut out);
        }
        let h = mon.header_from(m.step, m.sensor_ts_ns, t0, m.publish_ts_ns);
        *header_of(&mut out) = h;
        tx.send(out)?;
        mon.status.rejected = rx.rejected();
        mon.step_done(&h, t0)?;
        next = m.step + 1;
    }
    mon.finish();
    Ok(())
}

/// How long a stage may take to stop after SIGTERM/SIGINT before it exits without cleaning up.
const STOP_GRACE: std::time::Duration = std::time::Duration::from_secs(2);

/// The `main` of a stage process: parse [`StageArgs`] (usage and exit 2 on bad ones), load the
/// config (exit 2 with the key, value and rule), set up logging, install the SIGINT/SIGTERM
/// handler and run `stage_loop` until it ends (exit 0) or fails (exit 1).
pub fn stage_main(stage: Stage, args: &StageArgs, stage_loop: StageLoop) -> std::process::ExitCode {
    use std::process::ExitCode;
    let cfg = match std::fs::read_to_string(&args.config)
        .map_err(|e| e.to_string())
        .and_then(|t| Config::from_toml_str(&t).map_err(|e| e.to_string()))
    {
        Ok(c) => c,
        Err(e) => {
            let _ = writeln!(std::io::stderr(), "error: config {}: {e}", args.config.display());
            return ExitCode::from(2);
        }
    };
    let domain = match Domain::new(&args.prefix) {
        Ok(d) => d,
        Err(e) => {
            let _ = writeln!(std::io::stderr(), "error: {e}");
            return ExitCode::from(2);
        }
    };
    let _span = tracing::info_span!("stage", run = %args.prefix, stage = stage.name()).entered();
    crate::domain::owner_only_umask();
    // the scheduling first, on the main thread, before any other thread is started: they all
    // inherit it (the signal handler's included)
    let priority = cfg.services.stage(stage.name()).fifo_priority;
    if args.mode == Mode::Realtime
        && priority > 0
        && let Err(e) = crate::sched::set_fifo(priority)
    {
        if cfg.services.require_realtime {
            tracing::error!("services.require_realtime: {e}; not starting");
            return ExitCode::from(2);
        }
        tracing::warn!("{e}; running on the default scheduler");
    }
    let stop = std::sync::Arc::new(AtomicBool::new(false));
    let s = stop.clone();
    let handler = move || {
        s.store(true, std::sync::atomic::Ordering::Relaxed);
        // the loop sees the request within a period or an input timeout; a stage stuck where it
        // cannot (a wait inside iceoryx2 that has no end: `Domain::remove_abandoned_segments`)
        // must not outlive its supervisor: it exits anyway, leaving its resources as a kill does
        std::thread::sleep(STOP_GRACE);
        tracing::error!("not stopped {} s after the stop request; exiting", STOP_GRACE.as_secs());
        std::process::exit(1);
    };
    if let Err(e) = ctrlc::set_handler(handler) {
        tracing::error!("cannot install the signal handler: {e}");
        return ExitCode::from(1);
    }
    if let Some(pid) = args.supervisor_pid {
        // SIGTERM (the stop request above) when the supervisor dies; and if it died before this
        // was set, the parent is no longer it
        if let Err(e) = nix::sys::prctl::set_pdeathsig(nix::sys::signal::Signal::SIGTERM) {
            tracing::error!("cannot ask for the parent-death signal: {e}");
            return ExitCode::from(1);
        }
        if nix::unistd::getppid().as_raw() as u32 != pid {
            tracing::error!("the supervisor (PID {pid}) is gone; not starting");
            return ExitCode::from(1);
        }
    }
    let ctx = StageContext { stage, mode: args.mode, domain: &domain, cfg: &cfg, args, stop: &stop };
    match stage_loop(&ctx) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            tracing::error!("{e}");
            ExitCode::from(1)
        }
    }
}

/// The command line of a stage binary: [`StageArgs`] and the log level.
#[derive(Clone, Debug, clap::Parser)]
#[command(about = "One stage process of an antiskid run (normally started by `antiskid run`)")]
pub struct StageCli {
    #[command(flatten)]
    pub args: StageArgs,
    /// error, warn, info, debug or trace [default: RUST_LOG, else info].
    #[arg(long, value_name = "LEVEL")]
    pub log_level: Option<String>,
}

/// The `main` of a stage binary: parse [`StageCli`] (clap prints the usage and exits 2 on bad
/// arguments), set up logging, then [`stage_main`].
pub fn binary_main(stage: Stage, stage_loop: StageLoop) -> std::process::ExitCode {
    let cli = <StageCli as clap::Parser>::parse();
    if let Err(e) = crate::logging::init(cli.log_level.as_deref()) {
        let _ = writeln!(std::io::stderr(), "error: {e}");
        return std::process::ExitCode::from(2);
    }
    stage_main(stage, &cli.args, stage_loop)
}

/// For the stage binaries' own tests (`services/STAGE/service/tests/usage.rs`).
pub mod testing {
    use std::process::Command;

    /// The stage binary `bin` prints its usage and exits 2 on wrong or missing arguments, a bad
    /// prefix or a missing config, and prints its usage on `--help`.
    pub fn assert_usage_errors(bin: &str) {
        let cases: [&[&str]; 5] = [
            &[],
            &["--mode", "fast", "--prefix", "x", "--config", "c.toml"],
            &["--mode", "lockstep", "--prefix", "x"],
            &["--mode", "lockstep", "--prefix", "a/b", "--config", "/nonexistent.toml"],
            &["--bogus"],
        ];
        for args in cases {
            let o = Command::new(bin).args(args).output().expect("run the stage binary");
            assert_eq!(o.status.code(), Some(2), "{bin} {args:?}");
            let err = String::from_utf8_lossy(&o.stderr);
            assert!(err.contains("error"), "{bin} {args:?}: {err}");
        }
        let o = Command::new(bin).arg("--help").output().expect("run the stage binary");
        assert!(o.status.success() && String::from_utf8_lossy(&o.stdout).contains("Usage"), "{bin} --help");
    }
}
