//! `antiskid`: aircraft anti-skid brake control, after "MSD-Based NMPC Aircraft Anti-Skid Brake
//! Control Method Considering Runway Variation".
#![forbid(unsafe_code)]

use antiskid::output::{References, Summary, write_trace};
use antiskid_config::{Config, ControllerName};
use antiskid_pipeline::{self as sim, Row};
use antiskid_runtime::stage::Mode;
use clap::{Parser, Subcommand};
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::time::{Duration, Instant};

#[derive(Parser)]
#[command(name = "antiskid", version, about = "Aircraft anti-skid brake control: plant, controllers, experiments")]
struct Cli {
    #[command(subcommand)]
    command: Command,
    /// Log level: error, warn, info, debug or trace [default: RUST_LOG, else info]. `run` passes
    /// it on to its stage processes.
    #[arg(long, global = true, value_name = "LEVEL")]
    log_level: Option<String>,
}

#[derive(Subcommand)]
enum Command {
    /// Run one stop in a single process and write DIR/trace.csv and DIR/summary.json.
    Simulate {
        /// Config file (TOML); without it the embedded paper default (mixed runway) is used.
        #[arg(long, value_name = "FILE")]
        config: Option<PathBuf>,
        /// Controller, overriding `controller.name` of the config: msd-nmpc, slip-nmpc, msd-pbm,
        /// oracle, oracle-causal or constant.
        #[arg(long, value_name = "NAME", value_parser = controller_name)]
        controller: Option<ControllerName>,
        /// Tell the controller the true surface instead of the identifier's result.
        #[arg(long)]
        ideal_identification: bool,
        /// Output directory [default: out/SCENARIO-CONTROLLER]. One that holds an earlier run is
        /// refused unless --force; the default one is replaced.
        #[arg(long, value_name = "DIR")]
        out: Option<PathBuf>,
        /// Replace the earlier run in --out (its files are removed first).
        #[arg(long)]
        force: bool,
        /// No progress line.
        #[arg(long)]
        quiet: bool,
    },
    /// Run the paper's experiments and the sweeps; write DIR/results.md, DIR/results.json,
    /// DIR/runs/NAME/{trace.csv,summary.json} and DIR/figures/*.png. With --suite: every
    /// controller on every scenario file of a directory against the causal reference; write
    /// DIR/stress.md, DIR/stress.json, DIR/runs/ and DIR/figures/stress.png.
    Campaign {
        /// Base config [default: the embedded paper setup] (not with --suite).
        #[arg(long, value_name = "FILE", conflicts_with = "suite")]
        config: Option<PathBuf>,
        /// Output directory [default: out/campaign, or out/SUITE with --suite].
        #[arg(long, value_name = "DIR")]
        out: Option<PathBuf>,
        /// A directory of scenario files, e.g. config/scenarios/stress.
        #[arg(long, value_name = "DIR")]
        suite: Option<PathBuf>,
    },
    /// The noise study: both noise models, msd-nmpc, slip-nmpc and msd-pbm, dry and mixed, noise
    /// levels 0.5/1/2/4, SEEDS seeds each, on all cores; write DIR/noise-study.{md,json} and
    /// DIR/figures/noise-study.png.
    NoiseStudy {
        /// Base config [default: the embedded paper setup].
        #[arg(long, value_name = "FILE")]
        config: Option<PathBuf>,
        /// Output directory.
        #[arg(long, value_name = "DIR", default_value = "out/noise-study")]
        out: PathBuf,
        /// Noise seeds per cell.
        #[arg(long, default_value_t = 20, value_parser = clap::value_parser!(u64).range(2..=1000))]
        seeds: u64,
        /// A smoke run: level 1, dry only.
        #[arg(long)]
        quick: bool,
    },
    /// Stops drawn at random (runway, surfaces, speed, loading, valve lag, noise: `[montecarlo]`
    /// of the config), each with the controller and its causal reference, on all cores; write
    /// DIR/cases.jsonl, DIR/report.{md,json}, DIR/figures/gap.png and DIR/worst/*.toml.
    /// `antiskid montecarlo merge --out DIR SHARD_DIR...` joins shards of one draw.
    Montecarlo(MonteCarloArgs),
    /// Random search over the MSD-PBM gains on the mixed, dry, wet and ice runways; prints the
    /// best set as a [controller.pbm] section.
    TunePbm {
        /// Base config [default: the embedded paper setup].
        #[arg(long, value_name = "FILE")]
        config: Option<PathBuf>,
        /// Number of random gain sets to try (1 to 100000).
        #[arg(long, default_value_t = 200, value_parser = clap::value_parser!(u32).range(1..=100_000))]
        trials: u32,
        /// Seed of the search.
        #[arg(long, default_value_t = 1)]
        seed: u64,
    },
    /// Run one stop with plant, estimator, identifier and NMPC as separate processes over
    /// iceoryx2 shared memory; writes the same DIR/trace.csv and DIR/summary.json as `simulate`.
    Run(RunArgs),
    /// Benchmarks against this machine's floors: NMPC step time (RTI and converged SQP), a raw
    /// iceoryx2 ping-pong against the project's hops, lockstep against single-process, a plain
    /// sleep loop against the plant's ticks; writes DIR/bench.json.
    Bench {
        /// Config whose mixed-runway stop is measured [default: the embedded paper setup].
        #[arg(long, value_name = "FILE")]
        config: Option<PathBuf>,
        /// Output directory [default: out/bench].
        #[arg(long, value_name = "DIR")]
        out: Option<PathBuf>,
        /// Short runs (the CI smoke: checks the files, not the times).
        #[arg(long)]
        quick: bool,
    },
    /// The pong process of `bench`'s IPC floor.
    #[command(hide = true)]
    BenchPong {
        /// The ping's run prefix.
        #[arg(long, value_name = "PREFIX")]
        prefix: String,
        /// Run at SCHED_FIFO at this priority.
        #[arg(long, value_name = "P")]
        fifo_priority: Option<u32>,
    },
    /// One stage process of `run` (started by the supervisor).
    #[command(hide = true)]
    Stage {
        /// The stage: plant, estimator, identifier or nmpc.
        #[arg(value_parser = stage_name_parser())]
        stage: antiskid_shared_types::ipc::Stage,
        #[command(flatten)]
        args: antiskid_runtime::stage::StageArgs,
    },
    /// Remove what dead runs left behind (their shared memory, iceoryx2 files and locks): every
    /// run whose supervisor is gone, whatever its prefix. Live runs are not touched.
    Clean,
    /// Validate a config file: exit 0 if it is valid, 2 with the offending key otherwise.
    CheckConfig {
        /// The config file (TOML).
        file: PathBuf,
    },
    /// Print the resolved config (every key), from FILE or the embedded default.
    ShowConfig {
        /// Config file (TOML) [default: the embedded paper setup].
        #[arg(long, value_name = "FILE")]
        config: Option<PathBuf>,
    },
}

/// The arguments of `antiskid run`.
#[derive(clap::Args)]
struct RunArgs {
    /// Config file (TOML); without it the embedded paper default (mixed runway) is used.
    #[arg(long, value_name = "FILE")]
    config: Option<PathBuf>,
    /// Controller, overriding `controller.name` of the config: msd-nmpc, slip-nmpc, msd-pbm,
    /// oracle, oracle-causal or constant.
    #[arg(long, value_name = "NAME", value_parser = controller_name)]
    controller: Option<ControllerName>,
    /// Tell the controller the true surface instead of the identifier's result.
    #[arg(long)]
    ideal_identification: bool,
    /// realtime: the plant ticks every control period on an absolute schedule; lockstep: the
    /// plant advances only when the step's torque is in (deterministic; the trace is
    /// bit-identical to `simulate`).
    #[arg(long, value_name = "MODE", default_value = "realtime")]
    mode: Mode,
    /// Output directory [default: out/run-SCENARIO-CONTROLLER]. Checked writable before anything
    /// starts; one that holds an earlier run is refused unless --force; the default one is
    /// replaced.
    #[arg(long, value_name = "DIR")]
    out: Option<PathBuf>,
    /// Replace the earlier run in --out (its files are removed first).
    #[arg(long)]
    force: bool,
    /// Run prefix: names the run's iceoryx2 domain [default: run<pid>].
    #[arg(long, value_name = "PREFIX")]
    prefix: Option<String>,
    /// Realtime: end with exit 2 before anything starts if a stage cannot get its SCHED_FIFO
    /// priority here (services.require_realtime).
    #[arg(long)]
    require_realtime: bool,
    /// No live status line.
    #[arg(long)]
    quiet: bool,
    /// SIGKILL SERVICE (plant, estimator, identifier, nmpc) at SECONDS of braking; comma-separated list.
    #[arg(long, value_name = "SERVICE@SECONDS[,...]")]
    kill: Option<String>,
    /// SIGSTOP SERVICE at SECONDS for DURATION seconds, then SIGCONT; comma-separated list.
    #[arg(long, value_name = "SERVICE@SECONDS+DURATION[,...]")]
    hang: Option<String>,
    /// SERVICE publishes its output of that step with a NaN in it; comma-separated list.
    #[arg(long, value_name = "SERVICE@SECONDS[,...]")]
    nan: Option<String>,
    /// Random kills and hangs of random services at random times, reproducible from SEED.
    #[arg(long, value_name = "SEED")]
    chaos: Option<u64>,
    /// How many faults --chaos injects.
    #[arg(long, value_name = "N", default_value_t = 4)]
    chaos_faults: usize,
    /// Record every hop's, stage's and the end-to-end latency in HDR histograms; write
    /// DIR/latency.json and DIR/latency.png.
    #[arg(long)]
    profile: bool,
}

/// The arguments of `antiskid montecarlo`.
#[derive(clap::Args)]
#[command(args_conflicts_with_subcommands = true)]
struct MonteCarloArgs {
    #[command(subcommand)]
    merge: Option<MonteCarloCommand>,
    /// Base config, `[montecarlo]` included [default: the embedded paper setup].
    #[arg(long, value_name = "FILE")]
    config: Option<PathBuf>,
    /// Number of stops of the draw (1 to 10000000).
    #[arg(long, default_value_t = 1000, value_parser = clap::value_parser!(u64).range(1..=10_000_000))]
    stops: u64,
    /// Seed of the draw: stop i is the same for the same seed, whatever the shard or the threads.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Threads [default: one per core, or RAYON_NUM_THREADS].
    #[arg(long, value_name = "N", value_parser = clap::value_parser!(u16).range(1..=1024))]
    jobs: Option<u16>,
    /// Run only the stops whose index is K-1 modulo M (1 <= K <= M), e.g. from a Slurm array:
    /// --shard $((SLURM_ARRAY_TASK_ID + 1))/$SLURM_ARRAY_TASK_COUNT.
    #[arg(long, value_name = "K/M", value_parser = antiskid::montecarlo::Shard::parse)]
    shard: Option<antiskid::montecarlo::Shard>,
    /// Controller [default: controller.name of the config]: msd-nmpc, slip-nmpc, msd-pbm, ...
    #[arg(long, value_name = "NAME", value_parser = controller_name)]
    controller: Option<ControllerName>,
    /// Output directory [default: out/montecarlo]. One that holds an earlier run is refused
    /// unless --force; the default one is replaced.
    #[arg(long, value_name = "DIR")]
    out: Option<PathBuf>,
    /// Replace the earlier run in --out.
    #[arg(long)]
    force: bool,
    /// Shrink the N worst failing stops to the simplest scenarios that still fail
    /// (worst/NAME.shrunk.toml; up to 80 candidate stops each).
    #[arg(long, value_name = "N", default_value_t = 5, value_parser = clap::value_parser!(u16).range(0..=1000))]
    shrink: u16,
}

#[derive(Subcommand)]
enum MonteCarloCommand {
    /// Join the shard directories of one draw into DIR: the files of the unsharded run, byte for
    /// byte.
    Merge {
        /// Output directory (refused if it holds an earlier run, unless --force).
        #[arg(long, value_name = "DIR")]
        out: PathBuf,
        /// Replace the earlier run in --out.
        #[arg(long)]
        force: bool,
        /// The shard directories (each written by `montecarlo --shard K/M`).
        #[arg(required = true, value_name = "SHARD_DIR")]
        dirs: Vec<PathBuf>,
    },
}

/// Refuse an output directory that holds an earlier Monte Carlo run unless `replace`.
fn prepare_montecarlo_out(out: &Path, replace: bool) -> Result<(), Failure> {
    if out.join("plan.json").exists() && !replace {
        return Err(Failure::Input(format!(
            "--out {}: holds an earlier Monte Carlo run (plan.json); pass --force to replace it, or choose another directory",
            out.display()
        )));
    }
    std::fs::create_dir_all(out).map_err(|e| Failure::Input(format!("--out {}: cannot create it: {e}", out.display())))
}

fn montecarlo(args: MonteCarloArgs) -> Result<(), Failure> {
    use antiskid::montecarlo::{self as mc, Plan, Shard};
    if let Some(MonteCarloCommand::Merge { out, force, dirs }) = args.merge {
        prepare_montecarlo_out(&out, force)?;
        let dirs: Vec<&Path> = dirs.iter().map(PathBuf::as_path).collect();
        let rep = mc::merge(&dirs, &out).map_err(Failure::Input)?;
        antiskid::sayln!("merged {} shard(s): {} stops", dirs.len(), rep.stops);
        return say_report(&rep, &out);
    }
    let cfg = load_config(args.config.as_deref())?;
    let controller = args.controller.unwrap_or(cfg.controller.name);
    let plan = Plan {
        seed: args.seed,
        stops: args.stops,
        controller: controller.as_str().into(),
        shard: args.shard.unwrap_or(Shard::WHOLE),
        shrink: args.shrink.into(),
    };
    let replace = args.force || args.out.is_none();
    let out = args.out.unwrap_or_else(|| PathBuf::from("out/montecarlo"));
    // a distribution whose draws the config refuses is bad input, before anything runs
    antiskid::montecarlo::draw::draw(&cfg, plan.seed, plan.shard.k - 1)
        .map_err(|e| Failure::Input(format!("[montecarlo] of the config draws an invalid stop: {e}")))?;
    prepare_montecarlo_out(&out, replace)?;
    let mut pool = rayon::ThreadPoolBuilder::new();
    if let Some(j) = args.jobs {
        pool = pool.num_threads(j.into());
    }
    let pool = pool.build().map_err(|e| Failure::Other(format!("cannot start the threads: {e}")))?;
    let threads = pool.current_num_threads();
    let n = plan.shard.indices(plan.stops).len();
    antiskid::esayln!(
        "montecarlo: {n} stops (shard {} of {} stops, seed {}), {controller} and oracle-causal on each, {threads} threads",
        plan.shard,
        plan.stops,
        plan.seed,
        controller = plan.controller
    );
    let start = Instant::now();
    let rep = pool.install(|| mc::run(&cfg, &plan, &out)).map_err(Failure::Other)?;
    let wall = start.elapsed().as_secs_f64();
    antiskid::sayln!(
        "{n} stops in {wall:.1} s: {:.2} stops per second, {:.3} per core-second ({threads} thread{})",
        n as f64 / wall,
        n as f64 / wall / threads as f64,
        if threads == 1 { "" } else { "s" }
    );
    say_report(&rep, &out)
}

fn say_report(rep: &antiskid::montecarlo::report::Report, out: &Path) -> Result<(), Failure> {
    for t in &rep.targets {
        antiskid::sayln!(
            "  {:<46} {:>12.6} (limit {}){}",
            t.what,
            t.value,
            t.limit,
            if t.met { "" } else { "  NOT MET" }
        );
    }
    antiskid::sayln!(
        "  {} failing stop(s); wrote {}/report.md, cases.jsonl, figures/gap.png and {} scenario file(s) in worst/",
        rep.failing,
        out.display(),
        rep.written.len()
    );
    Ok(())
}

fn controller_name(s: &str) -> Result<ControllerName, String> {
    ControllerName::parse(s).ok_or_else(|| {
        let names: Vec<&str> = ControllerName::ALL.iter().map(|c| c.as_str()).collect();
        format!("unknown controller `{s}`: expected one of {}", names.join(", "))
    })
}

/// A failure of a command, with the exit code it maps to (the CLI's one error type).
#[derive(Debug, thiserror::Error)]
enum Failure {
    /// Bad input (config, arguments, an output directory that cannot be made): exit 2.
    #[error("{0}")]
    Input(String),
    /// Anything else (I/O, a run that failed): exit 1.
    #[error("{0}")]
    Other(String),
    /// The stop completed degraded and nobody injected a fault (the reasons): every output
    /// is written; exit 3.
    #[error("the stop completed degraded: {0} (summary.json services.degraded_why)")]
    Degraded(String),
    /// A shutdown signal (SIGINT, SIGTERM, SIGHUP; its number): the partial outputs are
    /// written; exit 128 + the signal (130, 143, 129).
    #[error("ended by {}", signal_name(*.0))]
    Signalled(i32),
}

/// The name of a shutdown signal.
fn signal_name(sig: i32) -> String {
    nix::sys::signal::Signal::try_from(sig).map_or_else(|_| format!("signal {sig}"), |s| s.as_str().to_string())
}

impl Failure {
    fn exit_code(&self) -> u8 {
        match self {
            Self::Input(_) => 2,
            Self::Other(_) => 1,
            Self::Degraded(_) => 3,
            Self::Signalled(sig) => (128 + sig).clamp(0, 255) as u8,
        }
    }
}

fn load_config(path: Option<&Path>) -> Result<Config, Failure> {
    match path {
        None => Ok(Config::embedded_default()),
        Some(p) => {
            let text = std::fs::read_to_string(p)
                .map_err(|e| Failure::Input(format!("cannot read config {}: {e}", p.display())))?;
            Config::from_toml_str(&text).map_err(|e| Failure::Input(format!("invalid config {}: {e}", p.display())))
        }
    }
}

fn io_err<'a>(what: &str, path: &'a Path) -> impl Fn(std::io::Error) -> Failure + 'a {
    let what = what.to_string();
    move |e| Failure::Other(format!("cannot write {what} {}: {e}", path.display()))
}

/// The progress of a single-process stop, once a second, for stops that take longer than a
/// second (a [`StatusLine`](antiskid::console::StatusLine): in place on a terminal, a plain line
/// every few seconds in a log).
struct Progress {
    start: Instant,
    next: Duration,
    quiet: bool,
    line: antiskid::console::StatusLine,
    label: String,
}

impl Progress {
    fn new(label: String, quiet: bool) -> Self {
        let line = antiskid::console::StatusLine::stderr();
        Self { start: Instant::now(), next: Duration::from_secs(1), quiet, line, label }
    }

    fn tick(&mut self, row: &Row, v0: f64, stop: f64) {
        if self.quiet || !row.step.is_multiple_of(64) {
            return;
        }
        let el = self.start.elapsed();
        if el >= self.next {
            self.next = el + Duration::from_secs(1);
            let done = ((v0 - row.v) / (v0 - stop)).clamp(0.0, 1.0) * 100.0;
            self.line.show(&format!(
                "{}: t {:.2} s  v {:.1} m/s  x {:.1} m  braked {done:.0} %",
                self.label, row.t, row.v, row.x
            ));
        }
    }

    fn finish(&mut self) {
        self.line.finish();
    }
}

fn run_one(cfg: &Config, controller: ControllerName, quiet: bool) -> sim::Run {
    let mut progress = Progress::new(format!("{} on {}", controller.as_str(), cfg.scenario), quiet);
    let (v0, stop) = (cfg.simulation.initial_speed_mps, cfg.simulation.stop_speed_mps);
    let run = sim::simulate(cfg, controller, &mut |r| progress.tick(r, v0, stop));
    progress.finish();
    run
}

/// The files `run` and `simulate` write into their output directory.
const OUTPUT_FILES: [&str; 5] = ["trace.csv", "summary.json", "run.toml", "latency.json", "latency.png"];

/// Make `out` ready for a stop's files before anything starts: created where it is missing,
/// refused (exit 2) where it holds an earlier run's files and `replace` is not given (`--force`,
/// or the default directory, which is the program's own), those files removed where it is,
/// and refused where a file cannot be written in it (a probe file is written and removed).
fn prepare_out(out: &Path, replace: bool) -> Result<(), Failure> {
    let refuse = |what: String| Failure::Input(format!("--out {}: {what}", out.display()));
    std::fs::create_dir_all(out).map_err(|e| refuse(format!("cannot create it: {e}")))?;
    let earlier: Vec<&str> =
        OUTPUT_FILES.into_iter().filter(|f| std::fs::symlink_metadata(out.join(f)).is_ok()).collect();
    if !earlier.is_empty() && !replace {
        return Err(refuse(format!(
            "holds an earlier run ({}); pass --force to replace it, or choose another directory",
            earlier.join(", ")
        )));
    }
    for f in earlier {
        std::fs::remove_file(out.join(f)).map_err(|e| refuse(format!("cannot remove the earlier {f}: {e}")))?;
    }
    let probe = out.join(format!(".antiskid-probe-{}", std::process::id()));
    std::fs::write(&probe, b"probe").map_err(|e| refuse(format!("cannot be written: {e}")))?;
    let _ = std::fs::remove_file(&probe);
    Ok(())
}

/// `DIR/run.toml`: the resolved config (so that `antiskid simulate --config DIR/run.toml` runs
/// the same stop), headed by comments that say where it came from: the command line, the
/// version and git revision, the host and the start time.
fn write_provenance(out: &Path, cfg: &Config, what: &str, scheduling: Option<&str>) -> Result<(), Failure> {
    let path = out.join("run.toml");
    let text = format!("{}{}", antiskid::output::provenance_header(what, scheduling), cfg.to_toml_string());
    std::fs::write(&path, text).map_err(io_err("provenance", &path))
}

fn simulate(
    config: Option<PathBuf>,
    controller: Option<ControllerName>,
    ideal: bool,
    out: Option<PathBuf>,
    force: bool,
    quiet: bool,
) -> Result<(), Failure> {
    let mut cfg = load_config(config.as_deref())?;
    let controller = controller.unwrap_or(cfg.controller.name);
    cfg.controller.name = controller;
    cfg.controller.ideal_identification |= ideal;
    let replace = force || out.is_none();
    let out = out.unwrap_or_else(|| PathBuf::from(format!("out/{}-{}", cfg.scenario, controller.as_str())));
    prepare_out(&out, replace)?;
    write_provenance(&out, &cfg, "simulate", None)?;

    let start = std::time::Instant::now();
    let run = run_one(&cfg, controller, quiet);
    let wall_s = start.elapsed().as_secs_f64();
    let refs = References::measure(&cfg, &run);
    let trace = out.join("trace.csv");
    write_trace(&trace, &run).map_err(io_err("trace", &trace))?;
    let summary = Summary::new(&run, &cfg, &refs);
    let path = out.join("summary.json");
    summary.write(&path).map_err(io_err("summary", &path))?;
    antiskid::say!("{}", summary.table());
    antiskid::sayln!(
        "  the stop took {wall_s:.2} s of wall time, {:.0} x real time (the reference stops not counted)",
        run.metrics.stop_time_s / wall_s
    );
    antiskid::sayln!("  wrote {} and {}", trace.display(), path.display());
    Ok(())
}

/// The shutdown signals (SIGINT, SIGTERM, SIGHUP): `stop` is set and `signal` holds the number
/// of the last one, both from inside the signal handler (no thread in between: a signal to the
/// whole process group is seen here before any stage can have exited of it, so the supervisor
/// never books that exit as a fault).
struct Shutdown {
    stop: Arc<AtomicBool>,
    signal: Arc<AtomicUsize>,
}

impl Shutdown {
    fn install() -> Result<Self, Failure> {
        use signal_hook::consts::{SIGHUP, SIGINT, SIGTERM};
        let (stop, signal) = (Arc::new(AtomicBool::new(false)), Arc::new(AtomicUsize::new(0)));
        for sig in [SIGINT, SIGTERM, SIGHUP] {
            signal_hook::flag::register_usize(sig, signal.clone(), sig as usize)
                .and_then(|_| signal_hook::flag::register(sig, stop.clone()))
                .map_err(|e| Failure::Other(format!("cannot install the signal handler: {e}")))?;
        }
        Ok(Self { stop, signal })
    }

    /// The failure of a command a shutdown signal ended (exit 128 + the signal).
    fn failure(&self) -> Failure {
        Failure::Signalled(self.signal.load(Ordering::Relaxed) as i32)
    }
}

/// The faults of `run`'s fault-injection flags, checked before anything starts.
fn faults_of(args: &RunArgs, max_time_s: f64) -> Result<Vec<antiskid::faults::Fault>, Failure> {
    let mut faults = Vec::new();
    for (flag, value) in [("--kill", &args.kill), ("--hang", &args.hang), ("--nan", &args.nan)] {
        if let Some(v) = value {
            let parsed = antiskid::faults::parse(flag, v).map_err(Failure::Input)?;
            antiskid::faults::within(flag, &parsed, max_time_s).map_err(Failure::Input)?;
            faults.extend(parsed);
        }
    }
    if let Some(seed) = args.chaos {
        faults.extend(antiskid::faults::chaos(seed, args.chaos_faults, 20.0_f64.min(max_time_s)));
    }
    Ok(faults)
}

fn run(args: RunArgs) -> Result<(), Failure> {
    let mut cfg = load_config(args.config.as_deref())?;
    let faults = faults_of(&args, cfg.simulation.max_time_s)?;
    let RunArgs {
        controller, ideal_identification, mode, out, force, prefix, quiet, profile, require_realtime, ..
    } = args;
    if let Some(c) = controller {
        cfg.controller.name = c;
    }
    cfg.controller.ideal_identification |= ideal_identification;
    cfg.services.require_realtime |= require_realtime;
    // the stages' scheduling as this machine permits it: refused with require_realtime before
    // anything is written (run_stages warns otherwise)
    let fifo = antiskid::run::FifoPlan::of(&cfg, mode);
    if cfg.services.require_realtime
        && let Some(refusal) = fifo.refusal()
    {
        return Err(Failure::Input(format!("services.require_realtime: {refusal}")));
    }
    let prefix = prefix.unwrap_or_else(|| format!("run{}", std::process::id()));
    antiskid_shared_types::ipc::ServiceNames::new(&prefix).map_err(|e| Failure::Input(format!("--prefix: {e}")))?;
    // the runtime directory before anything is written: a refused one leaves nothing behind
    antiskid_runtime::domain::runtime_dir().map_err(|e| Failure::Input(e.to_string()))?;
    // and the room in shared memory (run_stages looks again once dead runs are removed)
    antiskid_runtime::domain::check_shm_space().map_err(|e| Failure::Input(e.to_string()))?;
    let replace = force || out.is_none();
    let out =
        out.unwrap_or_else(|| PathBuf::from(format!("out/run-{}-{}", cfg.scenario, cfg.controller.name.as_str())));
    // a directory that cannot be written is found before the stop, not after it
    prepare_out(&out, replace)?;
    let schedulers = (mode == Mode::Realtime).then(|| fifo.describe());
    write_provenance(&out, &cfg, &format!("run --mode {}", mode.name()), schedulers.as_deref())?;
    let shutdown = Shutdown::install()?;
    let sv = &cfg.services;
    // the histograms feed the live status too; the files are written with --profile
    let mut prof = antiskid::profile::Profile::new([
        sv.estimator.deadline_ms,
        sv.identifier.deadline_ms,
        sv.nmpc.deadline_ms,
        sv.plant.deadline_ms,
    ]);
    let mut line = antiskid::console::StatusLine::stderr();
    let mut show = |text: &str| line.show(text);
    let status: Option<&mut dyn FnMut(&str)> = if quiet { None } else { Some(&mut show) };
    let observers = antiskid::run::Observers { profile: Some(&mut prof), progress: None, status_line: status };
    let result = antiskid::run::run_stages(&cfg, &prefix, mode, &faults, observers, shutdown.stop.clone());
    line.finish(); // the last status line stays on screen
    // a run that ended early (Ctrl-C, or a plant that could not be restarted) still writes what
    // was braked: the partial trace and a summary that says so
    let (run, report, ended) = match result {
        Ok((run, report)) => (run, report, None),
        Err(antiskid::run::RunError::Interrupted(b)) => {
            let (run, report) = *b;
            (run, report, Some(shutdown.failure()))
        }
        Err(antiskid::run::RunError::PlantLost(m, b)) => {
            let (run, report) = *b;
            (run, report, Some(Failure::Other(m)))
        }
        Err(antiskid::run::RunError::Input(m)) => return Err(Failure::Input(m)),
        Err(antiskid::run::RunError::Failed(m)) => return Err(Failure::Other(m)),
    };
    write_run(&out, &cfg, &run, report, ended, !faults.is_empty(), profile.then_some((mode, &prof)))
}

/// What a run leaves in `out`: the trace and the summary (a partial one for a run that `ended`
/// early, with the failure it exits with), the tables on stdout, the profile if asked for; the
/// exit's verdict (a stop degraded without injected faults fails).
fn write_run(
    out: &Path,
    cfg: &Config,
    run: &antiskid_pipeline::Run,
    report: antiskid::run::RunReport,
    ended: Option<Failure>,
    injected: bool,
    profile: Option<(Mode, &antiskid::profile::Profile)>,
) -> Result<(), Failure> {
    let trace = out.join("trace.csv");
    write_trace(&trace, run).map_err(io_err("trace", &trace))?;
    let path = out.join("summary.json");
    if let Some(failure) = ended {
        // no reference runs: the stop did not end as a stop
        let mut summary = Summary::new(run, cfg, &References::unmeasured());
        summary.interrupted = report.interrupted;
        if let Failure::Signalled(sig) = failure {
            summary.ended_by = Some(signal_name(sig));
        }
        summary.services = Some(report.clone());
        summary.write(&path).map_err(io_err("summary", &path))?;
        antiskid::say!("{}", report.table());
        antiskid::sayln!(
            "  ended after {} steps; wrote the partial {} and {}",
            run.rows.len(),
            trace.display(),
            path.display()
        );
        return Err(failure);
    }
    let summary = run_summary(cfg, run, report, injected);
    let degraded = summary.services.as_ref().filter(|r| r.degraded).map(|r| r.degraded_why.join("; "));
    summary.write(&path).map_err(io_err("summary", &path))?;
    antiskid::say!("{}", summary.table());
    if let Some(r) = &summary.services {
        antiskid::say!("{}", r.table());
    }
    if let Some(f) = &summary.fault_free {
        antiskid::sayln!(
            "  against the same stop without faults: efficiency {:.2} % -> {:.2} % ({:+.2} pp), stop distance {:.2} m -> {:.2} m ({:+.2} m)",
            f.efficiency * 100.0,
            run.metrics.efficiency * 100.0,
            -f.efficiency_cost_pp,
            f.stop_distance_m,
            run.metrics.stop_distance_m,
            f.extra_stop_distance_m
        );
    }
    antiskid::sayln!("  wrote {} and {}", trace.display(), path.display());
    if let Some((mode, prof)) = profile {
        write_profile(out, cfg, mode, prof)?;
    }
    match degraded {
        // injected faults degrade a stop on purpose: the summary says how, the exit code does not
        Some(why) if !injected => Err(Failure::Degraded(why)),
        Some(why) => {
            antiskid::sayln!("  degraded, by the injected faults: {why}");
            Ok(())
        }
        None => Ok(()),
    }
}

/// The summary of a completed `run`: the references' stops on the same runway and, with faults, the
/// same stop without them (the single-process loop, which the fault-free lockstep run equals
/// bit for bit).
fn run_summary(cfg: &Config, run: &sim::Run, report: antiskid::run::RunReport, faulty: bool) -> Summary {
    let mut summary = Summary::new(run, cfg, &References::measure(cfg, run));
    if faulty {
        let clean = antiskid_pipeline::simulate(cfg, cfg.controller.name, &mut |_| {}).metrics;
        summary.fault_free = Some(antiskid::output::FaultFree {
            efficiency: clean.efficiency,
            stop_distance_m: clean.stop_distance_m,
            efficiency_cost_pp: (clean.efficiency - run.metrics.efficiency) * 100.0,
            extra_stop_distance_m: run.metrics.stop_distance_m - clean.stop_distance_m,
        });
    }
    let mut report = report;
    // degraded by the steps the brake unit's own law braked, as the summary counts them
    report.judge(summary.fallback_steps);
    summary.services = Some(report);
    summary
}

/// `run --profile`: DIR/latency.json, DIR/latency.png and the table.
fn write_profile(out: &Path, cfg: &Config, mode: Mode, p: &antiskid::profile::Profile) -> Result<(), Failure> {
    let figures = p.figures();
    let report = antiskid::profile::LatencyReport {
        mode: mode.name().into(),
        what: "µs per step with a fresh torque (hops: publish -> taken by the next stage; stages: taken -> published; end_to_end: sensor published -> torque taken by the plant); plant_tick_lateness: every step".into(),
        quantities: figures.clone(),
        late_ticks: p.late_ticks.clone(),
    };
    let lj = out.join("latency.json");
    std::fs::write(&lj, serde_json::to_string_pretty(&report).expect("serialise") + "\n")
        .map_err(io_err("latency", &lj))?;
    let lp = out.join("latency.png");
    let title = format!("latency, {} run of {} on {}", report.mode, cfg.controller.name.as_str(), cfg.scenario);
    antiskid::plots::latency_figure(&lp, &title, p).map_err(|e| Failure::Other(format!("latency plot: {e}")))?;
    antiskid::sayln!(
        "  {:<28}{:>8}{:>10}{:>10}{:>10}{:>10}{:>10}{:>8}",
        "latency µs",
        "count",
        "p50",
        "p90",
        "p99",
        "p99.9",
        "max",
        "misses"
    );
    for f in &figures {
        antiskid::sayln!(
            "  {:<28}{:>8}{:>10.1}{:>10.1}{:>10.1}{:>10.1}{:>10.1}{:>8}",
            f.name,
            f.count,
            f.p50_us,
            f.p90_us,
            f.p99_us,
            f.p999_us,
            f.max_us,
            f.deadline_misses.map_or("-".into(), |m| m.to_string())
        );
    }
    antiskid::sayln!("  wrote {} and {}", lj.display(), lp.display());
    Ok(())
}

/// `antiskid stage NAME …`: the stage's loop, as its own binary would run it.
/// The stage names as clap's possible values (in the usage and the errors), parsed to a [`Stage`].
///
/// [`Stage`]: antiskid_shared_types::ipc::Stage
fn stage_name_parser() -> impl clap::builder::TypedValueParser<Value = antiskid_shared_types::ipc::Stage> {
    use antiskid_shared_types::ipc::Stage;
    use clap::builder::TypedValueParser;
    clap::builder::PossibleValuesParser::new(Stage::ALL.map(Stage::name))
        .map(|name| name.parse::<Stage>().expect("a possible value is a stage's name"))
}

fn stage(which: antiskid_shared_types::ipc::Stage, args: &antiskid_runtime::stage::StageArgs) -> ExitCode {
    use antiskid_shared_types::ipc::Stage;
    let stage_loop: antiskid_runtime::stage::StageLoop = match which {
        Stage::Plant => antiskid_plant_service::run,
        Stage::Estimator => antiskid_estimator_service::run,
        Stage::Identifier => antiskid_identifier_service::run,
        Stage::Nmpc => antiskid_nmpc_service::run,
    };
    antiskid_runtime::stage::stage_main(which, args, stage_loop)
}

fn bench(config: Option<PathBuf>, out: Option<PathBuf>, quick: bool) -> Result<(), Failure> {
    let cfg = load_config(config.as_deref())?;
    let dir = out.unwrap_or_else(|| PathBuf::from("out/bench"));
    std::fs::create_dir_all(&dir).map_err(|e| Failure::Other(format!("cannot create {}: {e}", dir.display())))?;
    let start = Instant::now();
    let b = antiskid::bench::run(&cfg, quick, &mut |what| {
        antiskid::esayln!("bench: {what} ({:.0} s)", start.elapsed().as_secs_f64())
    })
    .map_err(Failure::Other)?;
    let path = dir.join("bench.json");
    std::fs::write(&path, serde_json::to_string_pretty(&b).expect("serialise") + "\n")
        .map_err(io_err("bench", &path))?;
    let trace_1khz = dir.join("realtime-1khz-trace.csv");
    write_trace(&trace_1khz, &b.realtime_1khz_run).map_err(io_err("trace", &trace_1khz))?;
    let s = |x: &antiskid::bench::Spread| format!("p50 {:.1}, p99 {:.1}, max {:.1}", x.p50, x.p99, x.max);
    let l = |x: &antiskid::bench::Lateness| {
        format!("p50 {:.1}, p99 {:.1}, max {:.1} µs, {:.3} % over 1 ms", x.p50, x.p99, x.max, x.over_1ms_ratio * 100.0)
    };
    let fifo = b.fifo_priorities.map(|p| p.map_or("default".to_string(), |p| format!("FIFO {p}"))).join(", ");
    antiskid::sayln!("realtime scheduling (plant, estimator, identifier, nmpc; the floors alike): {fifo}");
    antiskid::sayln!("NMPC step, real-time iteration (µs)   {}", s(&b.nmpc_rti_us));
    antiskid::sayln!("NMPC step, converged SQP (µs)         {}", s(&b.nmpc_sqp_us));
    antiskid::sayln!("raw iceoryx2 hop, paced at 5 ms (µs)  {}", s(&b.ipc_floor_hop_us));
    antiskid::sayln!("raw iceoryx2 hop, back to back (µs)   {}", s(&b.ipc_floor_back_to_back_hop_us));
    antiskid::sayln!("project hop plant -> estimator (µs)   {}", s(&b.project_hop_us));
    antiskid::sayln!("end to end (µs)                       {}", s(&b.end_to_end_us));
    antiskid::sayln!(
        "lockstep stop {:.2} s, simulate {:.2} s ({:.0} x real time)",
        b.lockstep_wall_s,
        b.simulate_wall_s,
        b.realtime_factor_simulate
    );
    antiskid::sayln!("sleep loop lateness, idle             {}", l(&b.sleep_loop_lateness_us));
    antiskid::sayln!("sleep loop lateness, during the stop  {}", l(&b.sleep_loop_during_stop_us));
    antiskid::sayln!("plant tick lateness                   {}", l(&b.plant_tick_lateness_us));
    antiskid::sayln!("plant deadline-miss ratio             {:.4} %", b.plant_deadline_miss_ratio * 100.0);
    let steal = |x: Option<f64>| x.map_or("not readable".to_string(), |s| format!("{s:.2} s"));
    antiskid::sayln!("host steal during the stop            {}", steal(b.host_steal_during_stop_s));
    let p = &b.parallel_runs;
    antiskid::sayln!(
        "parallel runs                         {} stops: serial {:.2} s, on {} threads {:.2} s",
        p.runs,
        p.serial_wall_s,
        p.jobs,
        p.parallel_wall_s
    );
    let k = &b.realtime_1khz;
    antiskid::sayln!(
        "realtime stop at 1 ms                 {} steps, {} late ({:.3} %; {} skipped periods), efficiency {:.2} %, {} locked, host steal {}",
        k.steps,
        k.late_commands,
        k.late_ratio * 100.0,
        k.skipped_periods,
        k.efficiency * 100.0,
        k.locked_wheel_events,
        steal(k.host_steal_s)
    );
    // four significant digits: the shares of steps are small numbers
    let sig = |x: f64| if x != 0.0 && x.abs() < 0.01 { format!("{x:.3e}") } else { format!("{x:.2}") };
    for t in &b.targets {
        antiskid::sayln!(
            "  [{}] {}: {} against {} (ratio {:.2})",
            if t.met { "met" } else { "MISSED" },
            t.what,
            sig(t.measured),
            sig(t.bound),
            t.ratio
        );
    }
    antiskid::sayln!("wrote {} and {} ({:.0} s)", path.display(), trace_1khz.display(), start.elapsed().as_secs_f64());
    Ok(())
}

fn campaign(config: Option<PathBuf>, out: Option<PathBuf>) -> Result<(), Failure> {
    let cfg = load_config(config.as_deref())?;
    let dir = out.unwrap_or_else(antiskid::campaign::default_dir);
    let start = Instant::now();
    antiskid::esayln!("campaign: {} threads", antiskid::batch::jobs());
    let results = antiskid::campaign::run(&cfg, &dir).map_err(Failure::Other)?;
    antiskid::sayln!("{:<24} {:>12} {:>10} {:>8} {:>7}", "run", "efficiency %", "stop m", "ratio", "locked");
    for r in results.iter().filter(|r| r.group == "mixed" || r.group == "noise") {
        antiskid::sayln!(
            "{:<24} {:>12.2} {:>10.2} {:>8.4} {:>7}",
            r.name,
            r.efficiency * 100.0,
            r.stop_distance_m,
            r.stop_distance_ratio,
            r.locked_wheel_events
        );
    }
    antiskid::sayln!(
        "wrote {}/results.md, results.json, runs/ and figures/ ({} runs, {:.0} s)",
        dir.display(),
        results.len(),
        start.elapsed().as_secs_f64()
    );
    Ok(())
}

fn run_suite(suite: &Path, out: Option<PathBuf>) -> Result<(), Failure> {
    let scenarios = antiskid::suite::load(suite).map_err(Failure::Input)?;
    let name = suite.file_name().map_or_else(|| "suite".into(), |n| n.to_string_lossy().into_owned());
    let dir = out.unwrap_or_else(|| PathBuf::from("out").join(&name));
    let figures = dir.join("figures");
    std::fs::create_dir_all(&figures)
        .map_err(|e| Failure::Other(format!("cannot create {}: {e}", figures.display())))?;
    let start = Instant::now();
    antiskid::esayln!("suite {name}: {} scenarios on {} threads", scenarios.len(), antiskid::batch::jobs());
    let rows = antiskid::suite::run(&scenarios, &dir).map_err(Failure::Other)?;
    let md = dir.join("stress.md");
    std::fs::write(&md, antiskid::suite::markdown(&rows, &suite.display().to_string()))
        .map_err(io_err("table", &md))?;
    let json = dir.join("stress.json");
    let text = serde_json::to_string_pretty(&rows).map_err(|e| Failure::Other(e.to_string()))?;
    std::fs::write(&json, text + "\n").map_err(io_err("results", &json))?;
    antiskid::suite::figure(&figures.join("stress.png"), &rows).map_err(Failure::Other)?;
    let (met, of) = antiskid::suite::targets_met(&rows);
    antiskid::sayln!(
        "msd-nmpc meets the targets on {met} of {of} scenarios; wrote {}, {} and {} ({} runs, {:.0} s)",
        md.display(),
        json.display(),
        figures.join("stress.png").display(),
        rows.len(),
        start.elapsed().as_secs_f64()
    );
    Ok(())
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    if let Err(e) = antiskid_runtime::logging::init(cli.log_level.as_deref()) {
        antiskid::esayln!("error: {e}");
        return ExitCode::from(2);
    }

    let result = match cli.command {
        Command::Simulate { config, controller, ideal_identification, out, force, quiet } => {
            simulate(config, controller, ideal_identification, out, force, quiet)
        }
        Command::Campaign { config: _, out, suite: Some(suite) } => run_suite(&suite, out),
        Command::Campaign { config, out, suite: None } => campaign(config, out),
        Command::Bench { config, out, quick } => bench(config, out, quick),
        Command::NoiseStudy { config, out, seeds, quick } => load_config(config.as_deref()).and_then(|cfg| {
            let start = Instant::now();
            antiskid::noise_study::run(&cfg, &out, seeds, quick).map_err(Failure::Other)?;
            antiskid::sayln!("wrote {}/noise-study.md, noise-study.json and figures/ ({:.0} s)", out.display(), start.elapsed().as_secs_f64());
            Ok(())
        }),
        Command::BenchPong { prefix, fifo_priority } => Shutdown::install().and_then(|s| {
            antiskid::bench::set_fifo(fifo_priority);
            antiskid::bench::pong(&prefix, &s.stop).map_err(Failure::Other)
        }),
        Command::Run(args) => run(args),
        Command::Montecarlo(args) => montecarlo(args),
        Command::Stage { stage: which, args } => return stage(which, &args),
        Command::TunePbm { config, trials, seed } => load_config(config.as_deref()).map(|cfg| {
            let start = Instant::now();
            antiskid::esayln!("tune-pbm: {trials} trials on {} threads", antiskid::batch::jobs());
            let best = antiskid::tune::search(&cfg, trials, seed);
            antiskid::sayln!("# best of {trials} trials (seed {seed}): score {:.4}, stop ratios mixed/dry/wet/ice {:.4?}, {} locked-wheel events, mixed efficiency {:.2} % ({:.0} s)", best.score, best.ratios, best.locked, best.efficiency_mixed * 100.0, start.elapsed().as_secs_f64());
            #[derive(serde::Serialize)]
            struct Out {
                controller: Ctl,
            }
            #[derive(serde::Serialize)]
            struct Ctl {
                pbm: antiskid_nmpc::pbm::PbmConfig,
            }
            antiskid::say!("{}", toml::to_string(&Out { controller: Ctl { pbm: best.pbm } }).expect("serialise"));
        }),
        Command::Clean => antiskid_runtime::remove_dead_runs().map_err(|e| Failure::Input(e.to_string())).map(|removed| {
            for (prefix, files) in &removed {
                antiskid::sayln!("removed run {prefix}: {files} files");
            }
            antiskid::sayln!("{} dead run(s) removed", removed.len());
        }),
        Command::CheckConfig { file } => load_config(Some(&file)).map(|cfg| {
            antiskid::sayln!(
                "{}: valid (scenario {}, {} runway segment(s), controller {})",
                file.display(),
                cfg.scenario,
                cfg.runway.segments.len(),
                cfg.controller.name.as_str()
            );
        }),
        Command::ShowConfig { config } => load_config(config.as_deref()).map(|cfg| antiskid::say!("{}", cfg.to_toml_string())),
    };
    let code = match result {
        Ok(()) => 0,
        Err(f) => {
            if !matches!(f, Failure::Signalled(_)) {
                antiskid::esayln!("error: {f}");
            }
            f.exit_code()
        }
    };
    // a command that did its work but lost terminal output says so once, and in its exit code
    if antiskid::console::report_failures() && code == 0 {
        return ExitCode::from(antiskid::console::OUTPUT_INCOMPLETE);
    }
    ExitCode::from(code)
}
