//! `antiskid bench`: the project's timings against this machine's floors, measured side by side
//! in one run so that the ratios hold on a noisy machine.
//!
//! 1. NMPC step compute time over a whole stop (single process, the controller call timed),
//!    real-time iteration and converged SQP, with the QP iterations.
//! 2. The IPC floor: a raw two-process iceoryx2 ping-pong with the services' wait strategy
//!    (pub/sub + event, the consumer sleeping on its listener), one way = round trip / 2;
//!    against the project's own hops from a profiled realtime run.
//! 3. Lockstep throughput: the wall time of a whole stop multi-process against `simulate` (the
//!    median of three single-process stops).
//! 4. The timer floor: the wake-up lateness of a plain absolute-time sleep loop at the control
//!    period, against the plant's tick lateness in the realtime run. The loop runs twice: on
//!    the idle machine before the stop, and in a thread of this process during the profiled
//!    realtime stop, which is the one the targets compare with (the host's stalls come and go:
//!    a loop measured at another time does not see the moments the plant saw).
//!
//! The floors run under the stages' scheduling ([`crate::run::FifoPlan`]): the sleep
//! loops and the ping at the plant's SCHED_FIFO priority, the pong at the estimator's, so that a
//! ratio compares the project with the bare mechanism, not one scheduler with another.
//!
//! Benchmarks are not tests: the CI smoke (`tests/bench_smoke.rs`) checks the files, never a time.

use crate::profile::Profile;
use crate::run::Observers;
use antiskid_config::{Config, ControllerName};
use antiskid_nmpc::nmpc::SqpMode;
use antiskid_runtime::Domain;
use antiskid_runtime::channel::{Receiver, Sender};
use antiskid_runtime::stage::Mode;
use antiskid_shared_types::ipc::{AckMsg, Header, Stage, VALID};
use hdrhistogram::Histogram;
use serde::Serialize;
use std::sync::Arc;
use std::sync::atomic::AtomicBool;
use std::time::{Duration, Instant};

/// p50, p99, max (µs).
#[derive(Clone, Copy, Debug, Default, Serialize)]
pub struct Spread {
    pub p50: f64,
    pub p99: f64,
    pub max: f64,
}

/// p50, p99, max (µs) and the share over 1 ms.
#[derive(Clone, Copy, Debug, Default, Serialize)]
pub struct Lateness {
    pub p50: f64,
    pub p99: f64,
    pub max: f64,
    pub over_1ms_ratio: f64,
}

/// A target and how it came out.
#[derive(Clone, Debug, Serialize)]
pub struct Target {
    pub what: String,
    pub measured: f64,
    pub bound: f64,
    /// measured / bound (≤ 1 met, for "at most" targets; ≥ 1 for "at least").
    pub ratio: f64,
    pub met: bool,
}

/// The same short stops one after the other and on all cores (`crate::batch`).
#[derive(Clone, Copy, Debug, Default, Serialize)]
pub struct ParallelRuns {
    pub jobs: usize,
    pub runs: usize,
    pub serial_wall_s: f64,
    pub parallel_wall_s: f64,
}

/// The mixed stop at a 1 ms control period in realtime, four processes.
#[derive(Clone, Copy, Debug, Default, Serialize)]
pub struct Realtime1khz {
    pub steps: usize,
    /// Steps whose torque missed the plant's deadline (late or skipped periods).
    pub late_commands: u64,
    /// Of those, the periods the plant's own tick woke more than a period late (skipped).
    pub skipped_periods: u64,
    pub late_ratio: f64,
    /// A plain 1 ms absolute-time sleep loop running through the same stop: its wakes, and those
    /// later than the plant's deadline (`services.plant.deadline_ms` at 1 ms).
    pub plain_loop_wakes: u64,
    pub plain_loop_misses: u64,
    pub plain_loop_miss_ratio: f64,
    pub efficiency: f64,
    pub locked_wheel_events: u32,
    /// CPU time the hypervisor took from this VM during the stop ([`host_steal_s`]).
    pub host_steal_s: Option<f64>,
}

/// The CPU time (summed over CPUs, s) the hypervisor has taken from this machine since boot: the
/// `steal` column of `/proc/stat`'s first line, in USER_HZ ticks (100 per second on Linux);
/// `None` where it cannot be read. A stalled vCPU delays every process on it, whatever it waits
/// on: the difference over a stop says how much of its lateness was the host's.
pub fn host_steal_s() -> Option<f64> {
    let stat = std::fs::read_to_string("/proc/stat").ok()?;
    let steal: u64 = stat.lines().next()?.split_whitespace().nth(8)?.parse().ok()?;
    Some(steal as f64 / 100.0)
}

/// What the hypervisor took between two readings of [`host_steal_s`].
fn steal_between(before: Option<f64>, after: Option<f64>) -> Option<f64> {
    Some((after? - before?).max(0.0))
}

/// `cfg` at a 1 ms period: the stage deadlines scaled with the period where they would not fit
/// (plant 0.9 ms end to end, estimator 0.3, identifier 0.5, NMPC 0.8 ms from the sensor
/// timestamp).
pub fn at_1khz(cfg: &Config) -> Config {
    let mut c = cfg.clone();
    c.simulation.control_period_s = 0.001;
    c.simulation.integrator.max_substep_s = c.simulation.integrator.max_substep_s.min(0.001);
    let sv = &mut c.services;
    sv.plant.deadline_ms = sv.plant.deadline_ms.min(0.9);
    sv.estimator.deadline_ms = sv.estimator.deadline_ms.min(0.3);
    sv.identifier.deadline_ms = sv.identifier.deadline_ms.min(0.5);
    sv.nmpc.deadline_ms = sv.nmpc.deadline_ms.min(0.8);
    c
}

/// `DIR/bench.json`.
#[derive(Clone, Debug, Serialize)]
pub struct Bench {
    pub quick: bool,
    pub scenario: String,
    pub steps: usize,
    pub nmpc_rti_us: Spread,
    pub nmpc_sqp_us: Spread,
    pub nmpc_rti_qp_iterations: Spread,
    pub nmpc_sqp_qp_iterations: Spread,
    /// SQP iterations whose QP the structured solver refused (clarabel solved them), RTI stop.
    pub nmpc_rti_checked_fallbacks: u64,
    pub parallel_runs: ParallelRuns,
    /// The realtime stages' SCHED_FIFO priorities (plant, estimator, identifier, NMPC; `null`:
    /// the default scheduler), which the floors ran under too.
    pub fifo_priorities: [Option<u32>; 4],
    pub realtime_1khz: Realtime1khz,
    /// The 1 kHz stop itself (`bench` writes its trace beside `bench.json`: its late torques and
    /// the brake unit's modes, step by step).
    #[serde(skip)]
    pub realtime_1khz_run: antiskid_pipeline::Run,
    /// The raw hop paced at the control period (the floor the target compares with).
    pub ipc_floor_hop_us: Spread,
    pub ipc_floor_round_trips: u64,
    /// The raw hop back to back (hot caches, the consumer never sleeps long).
    pub ipc_floor_back_to_back_hop_us: Spread,
    /// The plant → estimator hop of the profiled realtime run (the same mechanism as the floor).
    pub project_hop_us: Spread,
    /// Every hop and stage of that run.
    pub project_profile: Vec<crate::profile::Figures>,
    pub end_to_end_us: Spread,
    pub lockstep_wall_s: f64,
    /// The median of three single-process stops.
    pub simulate_wall_s: f64,
    pub realtime_factor_simulate: f64,
    /// The sleep loop alone, before the stop (the idle machine's timer).
    pub sleep_loop_lateness_us: Lateness,
    /// CPU time the hypervisor took from this VM during the profiled realtime stop
    /// ([`host_steal_s`]).
    pub host_steal_during_stop_s: Option<f64>,
    /// The sleep loop in a thread of the supervisor during the profiled realtime stop: the same
    /// moments of the host as the plant's ticks (what the tick and deadline targets compare with).
    pub sleep_loop_during_stop_us: Lateness,
    pub sleep_loop_during_stop_wakes: u64,
    pub plant_tick_lateness_us: Lateness,
    /// Plant deadline misses (late torques) over the realtime run's steps.
    pub plant_deadline_miss_ratio: f64,
    pub targets: Vec<Target>,
}

fn spread(h: &Histogram<u64>, scale: f64) -> Spread {
    Spread {
        p50: h.value_at_quantile(0.5) as f64 * scale,
        p99: h.value_at_quantile(0.99) as f64 * scale,
        max: h.max() as f64 * scale,
    }
}

fn lateness(h: &Histogram<u64>) -> Lateness {
    let over = h.count_between(1_000_001, u64::MAX >> 8) as f64 / h.len().max(1) as f64;
    let s = spread(h, 1e-3);
    Lateness { p50: s.p50, p99: s.p99, max: s.max, over_1ms_ratio: over }
}

fn hist() -> Histogram<u64> {
    Histogram::new_with_bounds(1, 100_000_000_000, 3).expect("valid bounds")
}

/// NMPC compute time and QP iterations over one stop in `mode`.
fn nmpc_timing(cfg: &Config, mode: SqpMode) -> (Spread, Spread, usize, u64) {
    let mut c = cfg.clone();
    c.controller.nmpc.sqp = mode;
    c.controller.name = ControllerName::MsdNmpc;
    let mut lp = antiskid_pipeline::ClosedLoop::new(&c);
    let (mut t, mut q) = (hist(), hist());
    let mut steps = 0;
    loop {
        // the controller's computation alone, timed around the library call
        let row = lp.step_observed(&mut |_, compute| {
            let start = std::time::Instant::now();
            compute();
            t.saturating_record((start.elapsed().as_nanos() as u64).max(1));
        });
        q.saturating_record(u64::from(row.qp_iterations).max(1));
        steps += 1;
        if row.last {
            break;
        }
    }
    (spread(&t, 1e-3), spread(&q, 1.0), steps, lp.controller.checked_fallbacks())
}

/// `runs` short noisy stops (msd-nmpc from `v0`, one seed each), one after the other, then on
/// all cores.
fn parallel_runs(cfg: &Config, runs: usize, v0: f64) -> ParallelRuns {
    let configs: Vec<Config> = (0..runs)
        .map(|k| {
            let mut c = cfg.clone();
            c.simulation.initial_speed_mps = v0;
            c.controller.name = ControllerName::MsdNmpc;
            c.sensors.noise.enabled = true;
            c.sensors.noise.seed = 1 + k as u64;
            c
        })
        .collect();
    let one = |c: &Config| antiskid_pipeline::simulate(c, c.controller.name, &mut |_| {}).metrics.stop_distance_m;
    let t = Instant::now();
    let serial: Vec<f64> = configs.iter().map(one).collect();
    let serial_wall_s = t.elapsed().as_secs_f64();
    let t = Instant::now();
    let parallel = crate::batch::par_map("parallel runs", &configs, one);
    let parallel_wall_s = t.elapsed().as_secs_f64();
    assert_eq!(serial, parallel, "a stop is a pure function of its config");
    ParallelRuns { jobs: crate::batch::jobs(), runs, serial_wall_s, parallel_wall_s }
}

/// The plain absolute-time sleep loop: `n` periods of `period_ns`, wake-up lateness.
fn sleep_loop(period_ns: u64, n: usize) -> Histogram<u64> {
    sleep_loop_while(period_ns, |h| h.len() < n as u64)
}

/// The same loop while `more` says so after each wake (at least one period).
fn sleep_loop_while(period_ns: u64, mut more: impl FnMut(&Histogram<u64>) -> bool) -> Histogram<u64> {
    let mut h = hist();
    let mut next = antiskid_runtime::now_ns() + period_ns;
    loop {
        antiskid_runtime::sleep_until_ns(next);
        h.saturating_record(antiskid_runtime::now_ns().saturating_sub(next).max(1));
        next += period_ns;
        if !more(&h) {
            return h;
        }
    }
}

/// `f`, with the plain sleep loop at `period_ns` (SCHED_FIFO `fifo`) running in a thread
/// through it: `f`'s result and the loop's lateness.
fn beside_sleep_loop<R: Send>(period_ns: u64, fifo: Option<u32>, f: impl FnOnce() -> R + Send) -> (R, Histogram<u64>) {
    let stop = AtomicBool::new(false);
    std::thread::scope(|scope| {
        let sleeper = scope.spawn(|| {
            set_fifo(fifo);
            sleep_loop_while(period_ns, |_| !stop.load(std::sync::atomic::Ordering::Relaxed))
        });
        let result = f();
        stop.store(true, std::sync::atomic::Ordering::Relaxed);
        (result, sleeper.join().expect("the sleep loop thread does not panic"))
    })
}

/// The pong side of the IPC floor (`antiskid bench-pong --prefix P`): answers every ping with
/// the same step until it sees step `u64::MAX`.
pub fn pong(prefix: &str, stop: &AtomicBool) -> Result<(), String> {
    let domain = Domain::new(prefix).map_err(|e| e.to_string())?;
    let node = domain.node("pong").map_err(|e| e.to_string())?;
    let rx: Receiver<AckMsg> = domain.receiver(&node, &format!("antiskid/{prefix}/ping")).map_err(|e| e.to_string())?;
    let tx: Sender<AckMsg> = domain.sender(&node, &format!("antiskid/{prefix}/pong")).map_err(|e| e.to_string())?;
    let mut next = 0u64;
    loop {
        let Some(m) =
            rx.wait_for(|m| m.header.step >= next, stop, Duration::from_secs(20)).map_err(|e| e.to_string())?
        else {
            return Ok(());
        };
        if m.header.step == u64::MAX {
            return Ok(());
        }
        tx.send(m).map_err(|e| e.to_string())?;
        next = m.header.step + 1;
    }
}

/// The ping side: `n` round trips with a pong process, one way = round trip / 2; a round trip
/// every `pace_ns` (0: back to back). Paced at the control period, both sides sleep between
/// samples as the stages do, which is the like-for-like floor of a stage's hop.
fn ipc_floor(n: u64, pace_ns: u64, pong_fifo: Option<u32>) -> Result<Histogram<u64>, String> {
    let prefix = format!("bench{}p{}", std::process::id(), pace_ns / 1000);
    let domain = Domain::new(&prefix).map_err(|e| e.to_string())?;
    let _lock = domain.lock().map_err(|e| e.to_string())?;
    domain.remove_leftovers();
    let stop = AtomicBool::new(false);
    let mut h = hist();
    {
        let node = domain.node("ping").map_err(|e| e.to_string())?;
        let tx: Sender<AckMsg> = domain.sender(&node, &format!("antiskid/{prefix}/ping")).map_err(|e| e.to_string())?;
        let rx: Receiver<AckMsg> =
            domain.receiver(&node, &format!("antiskid/{prefix}/pong")).map_err(|e| e.to_string())?;
        let exe = std::env::current_exe().map_err(|e| e.to_string())?;
        let mut pong = std::process::Command::new(&exe);
        pong.args(["bench-pong", "--prefix", &prefix]);
        if let Some(p) = pong_fifo {
            pong.args(["--fifo-priority", &p.to_string()]);
        }
        let mut child = pong.spawn().map_err(|e| e.to_string())?;
        let ping = |step: u64| {
            tx.send(AckMsg { header: Header { step, valid: VALID, ..Header::default() }, ..AckMsg::default() })
        };
        // warm up until the pong answers
        let t0 = Instant::now();
        let mut step = 0u64;
        loop {
            ping(step).map_err(|e| e.to_string())?;
            if rx
                .wait_for(|m| m.header.step == step, &stop, Duration::from_millis(20))
                .map_err(|e| e.to_string())?
                .is_some()
            {
                break;
            }
            step += 1;
            if t0.elapsed() > Duration::from_secs(10) {
                let _ = child.kill();
                let _ = child.wait();
                return Err("bench-pong did not answer within 10 s".into());
            }
        }
        let mut next = antiskid_runtime::now_ns() + pace_ns;
        for _ in 0..n {
            step += 1;
            if pace_ns > 0 {
                antiskid_runtime::sleep_until_ns(next);
                next += pace_ns;
            }
            let start = antiskid_runtime::now_ns();
            ping(step).map_err(|e| e.to_string())?;
            if rx
                .wait_for(|m| m.header.step == step, &stop, Duration::from_secs(1))
                .map_err(|e| e.to_string())?
                .is_some()
            {
                h.saturating_record(((antiskid_runtime::now_ns() - start) / 2).max(1));
            }
        }
        let _ = ping(u64::MAX);
        let _ = child.wait();
    }
    domain.remove_leftovers();
    Ok(h)
}

/// `f` in a thread of its own at SCHED_FIFO `priority` (`None`: the default scheduler).
fn scheduled<T: Send>(priority: Option<u32>, f: impl FnOnce() -> T + Send) -> T {
    std::thread::scope(|scope| {
        scope
            .spawn(|| {
                set_fifo(priority);
                f()
            })
            .join()
            .expect("a floor's thread does not panic")
    })
}

/// The calling thread to SCHED_FIFO `priority` (`None`: left on the default scheduler); a
/// warning where that is refused (the floor then runs on the default scheduler, as the stages
/// would).
pub fn set_fifo(priority: Option<u32>) {
    if let Some(Err(e)) = priority.map(antiskid_runtime::sched::set_fifo) {
        tracing::warn!("{e}: this floor's thread runs on the default scheduler");
    }
}

/// Run the benchmarks on `cfg` (its mixed-runway stop); `quick` shortens them (the CI smoke).
pub fn run(cfg: &Config, quick: bool, progress: &mut dyn FnMut(&str)) -> Result<Bench, String> {
    let period_ns = (cfg.simulation.control_period_s * 1e9).round() as u64;
    progress("NMPC real-time iteration over a stop");
    let (rti, rti_q, steps, rti_fallbacks) = nmpc_timing(cfg, SqpMode::Rti);
    progress("NMPC converged SQP over a stop");
    let (sqp, sqp_q, _, _) = nmpc_timing(cfg, SqpMode::Converged);
    progress("short stops, one after the other and on all cores");
    let parallel = if quick { parallel_runs(cfg, 8, 5.0) } else { parallel_runs(cfg, 8, 20.0) };
    progress("single-process stop (simulate), three times");
    let (simulate_wall_s, stop_time) = simulate_wall(cfg);
    progress("lockstep stop, four processes");
    let stop = Arc::new(AtomicBool::new(false));
    let prefix = format!("benchls{}", std::process::id());
    let t = Instant::now();
    crate::run::run_stages(cfg, &prefix, Mode::Lockstep, &[], Observers::default(), stop.clone())
        .map_err(|e| e.to_string())?;
    let lockstep_wall_s = t.elapsed().as_secs_f64();
    // the floors under the realtime stages' scheduling
    let fifo = crate::run::FifoPlan::of(cfg, Mode::Realtime).priorities;
    let (plant_fifo, estimator_fifo) = (fifo[Stage::Plant as usize], fifo[Stage::Estimator as usize]);
    progress("IPC floor: two-process ping-pong, back to back and paced at the control period");
    let floor_b2b = scheduled(plant_fifo, || ipc_floor(if quick { 500 } else { 5000 }, 0, estimator_fifo))?;
    let floor = scheduled(plant_fifo, || ipc_floor(if quick { 200 } else { 2000 }, period_ns, estimator_fifo))?;
    progress("timer floor: plain 5 ms sleep loop");
    let sleep = scheduled(plant_fifo, || sleep_loop(period_ns, if quick { 200 } else { 2000 }));
    progress("realtime stop, four processes, profiled");
    let sv = &cfg.services;
    let mut prof =
        Profile::new([sv.estimator.deadline_ms, sv.identifier.deadline_ms, sv.nmpc.deadline_ms, sv.plant.deadline_ms]);
    let prefix = format!("benchrt{}", std::process::id());
    // the sleep loop again, in a thread, through the same stop
    let steal_before = host_steal_s();
    let (result, sleep_during) = beside_sleep_loop(period_ns, plant_fifo, || {
        crate::run::run_stages(
            cfg,
            &prefix,
            Mode::Realtime,
            &[],
            Observers { profile: Some(&mut prof), ..Observers::default() },
            stop,
        )
    });
    let host_steal_during_stop_s = steal_between(steal_before, host_steal_s());
    let (rt, report) = result.map_err(|e| e.to_string())?;
    let figures = prof.figures();
    let fig = |name: &str| figures.iter().find(|f| f.name == name).expect("known quantity").clone();
    let hop = fig("plant->estimator");
    let e2e = fig("end_to_end");
    let tick = prof.histogram(crate::profile::NAMES.iter().position(|n| *n == "plant_tick_lateness").expect("known"));
    let plant_deadline_miss_ratio = report.late_commands as f64 / rt.rows.len().max(1) as f64;

    progress("realtime stop at 1 ms, four processes");
    let (realtime_1khz, k1run) = realtime_1khz(cfg, plant_fifo)?;

    let floor_s = spread(&floor, 1e-3);
    Ok(Bench {
        quick,
        scenario: cfg.scenario.clone(),
        steps,
        nmpc_rti_us: rti,
        nmpc_sqp_us: sqp,
        nmpc_rti_qp_iterations: rti_q,
        nmpc_sqp_qp_iterations: sqp_q,
        nmpc_rti_checked_fallbacks: rti_fallbacks,
        parallel_runs: parallel,
        fifo_priorities: fifo,
        realtime_1khz,
        realtime_1khz_run: k1run,
        ipc_floor_hop_us: floor_s,
        ipc_floor_round_trips: floor.len(),
        ipc_floor_back_to_back_hop_us: spread(&floor_b2b, 1e-3),
        project_hop_us: Spread { p50: hop.p50_us, p99: hop.p99_us, max: hop.max_us },
        project_profile: figures.clone(),
        end_to_end_us: Spread { p50: e2e.p50_us, p99: e2e.p99_us, max: e2e.max_us },
        lockstep_wall_s,
        simulate_wall_s,
        realtime_factor_simulate: stop_time / simulate_wall_s,
        sleep_loop_lateness_us: lateness(&sleep),
        host_steal_during_stop_s,
        sleep_loop_during_stop_us: lateness(&sleep_during),
        sleep_loop_during_stop_wakes: sleep_during.len(),
        plant_tick_lateness_us: lateness(tick),
        plant_deadline_miss_ratio,
        targets: Vec::new(),
    }
    .with_targets())
}

/// The median wall time of three single-process stops (one is 0.3-0.5 s, short enough for a
/// host's busy moment to move it by a third), and the stop's simulated time.
fn simulate_wall(cfg: &Config) -> (f64, f64) {
    let mut walls = [0.0; 3];
    let mut sim = None;
    for w in &mut walls {
        let t = Instant::now();
        sim = Some(antiskid_pipeline::simulate(cfg, cfg.controller.name, &mut |_| {}));
        *w = t.elapsed().as_secs_f64();
    }
    let sim = sim.expect("three stops ran");
    walls.sort_by(f64::total_cmp);
    (walls[1], sim.metrics.stop_time_s)
}

/// The realtime stop at a 1 ms period, with a plain 1 ms sleep loop through the same stop (its
/// wakes later than the plant's deadline are what the host alone did to a 1 ms schedule): its
/// figures and its run.
fn realtime_1khz(cfg: &Config, plant_fifo: Option<u32>) -> Result<(Realtime1khz, antiskid_pipeline::Run), String> {
    let k1 = at_1khz(cfg);
    let prefix = format!("bench1k{}", std::process::id());
    let stop = Arc::new(AtomicBool::new(false));
    let steal_before = host_steal_s();
    let k1_period_ns = (k1.simulation.control_period_s * 1e9).round() as u64;
    let (result, plain) = beside_sleep_loop(k1_period_ns, plant_fifo, || {
        crate::run::run_stages(&k1, &prefix, Mode::Realtime, &[], Observers::default(), stop)
    });
    let (k1run, k1report) = result.map_err(|e| e.to_string())?;
    let deadline_ns = (k1.services.plant.deadline_ms * 1e6).round() as u64;
    let plain_misses = plain.count_between(deadline_ns + 1, u64::MAX >> 8);
    let k1late = k1report.late_commands + k1report.skipped_periods;
    let figures = Realtime1khz {
        steps: k1run.rows.len(),
        late_commands: k1late,
        skipped_periods: k1report.skipped_periods,
        late_ratio: k1late as f64 / k1run.rows.len().max(1) as f64,
        plain_loop_wakes: plain.len(),
        plain_loop_misses: plain_misses,
        plain_loop_miss_ratio: plain_misses as f64 / plain.len().max(1) as f64,
        efficiency: k1run.metrics.efficiency,
        locked_wheel_events: k1run.metrics.locked_wheel_events,
        host_steal_s: steal_between(steal_before, host_steal_s()),
    };
    Ok((figures, k1run))
}

impl Bench {
    /// The targets of `BENCHMARKS.md`, each with its bound from this run's own floors.
    fn with_targets(mut self) -> Self {
        let at_most = |what: &str, measured: f64, bound: f64| Target {
            what: what.into(),
            measured,
            bound,
            ratio: if bound > 0.0 {
                measured / bound
            } else if measured > 0.0 {
                f64::INFINITY
            } else {
                1.0
            },
            met: measured <= bound,
        };
        let (tick, sleep) = (&self.plant_tick_lateness_us, &self.sleep_loop_during_stop_us);
        let factor = self.realtime_factor_simulate;
        let at_least = |what: &str, measured: f64, bound: f64| Target {
            what: what.into(),
            measured,
            bound,
            ratio: measured / bound,
            met: measured >= bound,
        };
        let par = &self.parallel_runs;
        self.targets = vec![
            at_most("NMPC real-time-iteration step p99 <= 100 µs", self.nmpc_rti_us.p99, 100.0),
            at_most("NMPC converged-SQP step p99 <= 500 µs", self.nmpc_sqp_us.p99, 500.0),
            at_least("single process (simulate) >= 100 x faster than real time", factor, 100.0),
            at_most(
                "parallel runs: wall <= 1.2 x serial wall / jobs (s)",
                par.parallel_wall_s,
                1.2 * par.serial_wall_s / par.jobs.max(1) as f64,
            ),
            at_most(
                "per-hop p50 <= 1.25 x the raw iceoryx2 floor paced at the period (plant -> estimator hop, µs)",
                self.project_hop_us.p50,
                1.25 * self.ipc_floor_hop_us.p50,
            ),
            at_most("lockstep whole stop <= 3 x single process (s)", self.lockstep_wall_s, 3.0 * self.simulate_wall_s),
            at_most(
                "plant tick lateness p99 <= 1.5 x the sleep loop's p99 during the stop (µs)",
                tick.p99,
                1.5 * sleep.p99,
            ),
            at_most(
                "plant tick lateness max <= 2 x the sleep loop's max during the stop (µs)",
                tick.max,
                2.0 * sleep.max,
            ),
            at_most(
                "1 kHz realtime stop: late torques <= 1.5 x the plain 1 ms loop's wakes past the deadline (share of steps)",
                self.realtime_1khz.late_ratio,
                1.5 * self.realtime_1khz.plain_loop_miss_ratio,
            ),
            at_most(
                "plant deadline-miss ratio <= the sleep loop's share of wakes > 1 ms late during the stop",
                self.plant_deadline_miss_ratio,
                sleep.over_1ms_ratio,
            ),
        ];
        self
    }
}
