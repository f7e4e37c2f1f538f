//! The plant stage process: [`antiskid_pipeline::PlantStage`] (the simulated aircraft and its
//! brake unit) on iceoryx2.
//!
//! Every step it senses, publishes the sensor sample (with the plant's truth, for the reference
//! controllers), gets the step's command as a [`Delivery`], applies it, and publishes the state
//! snapshot and then the trace row.
//!
//! **Lockstep mode**: it waits for the torque of step `k` and, after its row, for the
//! supervisor's acknowledgement before it advances. Every stage therefore sees exactly the
//! inputs of the single-process loop, in the same order, and the trace is bit-identical to
//! `antiskid simulate` (tested). While the supervisor has declared a stage of the chain down
//! (the acknowledgement's `down_mask`) it waits for no torque ([`Delivery::Down`]); an
//! `ACK_SKIP` for step `k` ends a wait for a torque that will not come.
//!
//! **Realtime mode**: it ticks on an absolute schedule of one control period (CLOCK_MONOTONIC,
//! `clock_nanosleep(TIMER_ABSTIME)`, with the thread's timer slack at 1 ns instead of the
//! kernel's 50 µs for normal threads: [`antiskid_runtime::precise_timers`]). At each tick it
//! publishes the sensor sample and waits for the torque of that step until the end-to-end
//! deadline (`services.plant.deadline_ms` after the scheduled tick). A torque that has not arrived by then is not applied to the step
//! ([`Delivery::Late`]; a late torque of step `k` is never applied to step `k + 1`). When it
//! wakes more than a period late it skips the period, as ros2_control does: the physics still
//! advances with the brake unit's command (the aircraft does not wait), the skip counts as an
//! overrun and the row says so ([`Delivery::Skipped`]).
//!
//! Without a fresh command for `services.fallback_after_periods` periods the brake unit brakes
//! with its own law (see `antiskid_pipeline`); a restarted plant resumes from the last snapshot
//! the supervisor hands it (`plant-resume`).
#![forbid(unsafe_code)]

use antiskid_pipeline::{Delivery, PlantStage, Row, Sensed};
use antiskid_runtime::channel::{Receiver, Sender};
use antiskid_runtime::stage::{INPUT_TIMEOUT, Mode, Monitor, StageContext};
use antiskid_runtime::watch::{Deadline, Waiter};
use antiskid_runtime::wire::{Wire, snapshot_msg, snapshot_of};
use antiskid_runtime::{IpcError, now_ns, sleep_until_ns};
use antiskid_shared_types::ipc::{
    ACK_ROW, AckMsg, Checked, Header, PlantSnapshot, RowMsg, START_FRESH, SensorMsg, Skips, TorqueMsg,
};
use antiskid_shared_types::{RowBody, SensorBody, StateBody};
use std::time::Duration;

/// The plant's ports.
struct Ports {
    sensor: Sender<SensorMsg>,
    torque: Receiver<TorqueMsg>,
    row: Sender<RowMsg>,
    ack: Receiver<AckMsg>,
    snapshot: Sender<PlantSnapshot>,
    resume: Receiver<PlantSnapshot>,
}

impl Ports {
    fn open(ctx: &StageContext, node: &antiskid_runtime::IpcNode) -> Result<Self, IpcError> {
        let (d, n) = (ctx.domain, &ctx.domain.names);
        Ok(Self {
            sensor: d.sender(node, &n.sensor())?,
            torque: d.receiver(node, &n.torque())?,
            row: d.sender(node, &n.row())?,
            ack: d.receiver(node, &n.ack())?,
            snapshot: d.sender(node, &n.snapshot())?,
            resume: d.receiver(node, &n.resume())?,
        })
    }
}

/// The timestamps of one step, for the row (`--profile` rebuilds the step's timeline from them).
#[derive(Clone, Copy, Default)]
struct Timing {
    /// The step's scheduled tick (realtime) or the time its sensing began (lockstep).
    tick: u64,
    sensor_ts: u64,
    sensor_publish: u64,
    torque_received: u64,
    tick_late: u64,
    torque_header: Header,
    inputs: [Header; 2],
}

/// The plant's loop: until the last row (lockstep: acknowledged) or the stop request.
pub fn run(ctx: &StageContext) -> Result<(), IpcError> {
    let node = ctx.domain.node(ctx.stage.name())?;
    let ports = Ports::open(ctx, &node)?;
    let waiter = Waiter::new()?;
    let torque_wait = Deadline::new(&waiter, &ports.torque)?;
    let mut mon = Monitor::new(ctx, &node)?;
    // the only process whose torques are applied (an intruder's are rejected): every
    // acknowledgement names it, the newest counts
    let mut controller = 0u32;
    // every acknowledgement taken, whatever the wait, is noted for the skips (`Skips`)
    let mut skips = Skips::default();
    let Some((mut plant, mut down_mask)) = start(ctx, &ports, &mut controller, &mut skips)? else {
        return Ok(());
    };
    let period_ns = (ctx.cfg.simulation.control_period_s * 1e9).round() as u64;
    // the tick and the torque wait's fine sleeps on time, not up to 50 µs late (BENCHMARKS.md:
    // at 1 ms the tick's lateness p50 fell from about 75 to 25 µs, the late torques by half)
    if ctx.mode == Mode::Realtime && !antiskid_runtime::precise_timers() {
        tracing::warn!("cannot set the timer slack to 1 ns; ticks may wake up to 50 µs late");
    }
    let mut next_tick = now_ns();
    loop {
        let mut timing = Timing { tick: next_tick, ..Timing::default() };
        if ctx.mode == Mode::Realtime {
            sleep_until_ns(next_tick);
        }
        timing.sensor_ts = now_ns();
        timing.tick_late = if ctx.mode == Mode::Realtime { timing.sensor_ts.saturating_sub(next_tick) } else { 0 };
        let sensed = plant.sense();
        if ctx.mode == Mode::Realtime {
            // ACK_CONTROLLER: the controller process changed
            ports.ack.drain(|a| controller = a.controller_pid)?;
        }
        // woke more than a period late: this period is skipped (the physics runs on)
        let skipped = ctx.mode == Mode::Realtime && timing.sensor_ts >= next_tick + period_ns && !sensed.last;
        let delivery = if skipped {
            mon.status.overruns += 1;
            mon.tick()?;
            Delivery::Skipped
        } else {
            publish_sensor(ctx, &ports, &mut mon, &sensed, &mut timing)?;
            let k = sensed.sample.step;
            let mut foreign = 0u64;
            let mut ours = |m: &TorqueMsg| {
                let from_controller = controller != 0 && m.header.pid == controller;
                foreign += u64::from(m.header.step == k && !from_controller);
                m.header.step == k && from_controller
            };
            let got = match ctx.mode {
                // a stage of the chain is down: no torque is waited for
                Mode::Lockstep if down_mask != 0 => None,
                Mode::Lockstep => lockstep_torque(ctx, &ports, k, &mut ours, &mut skips)?,
                // the end-to-end budget runs from the scheduled tick, not from a late wake
                Mode::Realtime => torque_wait.wait_until(&mut ours, ctx.stop, next_tick + mon.deadline_ns)?,
            };
            if foreign > 0 {
                // a fault, not the control path's business: reported when it happens
                tracing::warn!(
                    "step {k}: {foreign} torque(s) not from the run's controller (PID {controller}) rejected"
                );
            }
            mon.status.rejected += foreign;
            if ctx.stopped() {
                mon.finish();
                return Ok(());
            }
            delivery_of(ctx, &mut mon, got, down_mask, &mut timing)?
        };
        let row = plant.apply(delivery);
        if let Some(e) = plant.halted() {
            tracing::error!("halted at t = {:.3} s: {e}", row.t);
        }
        publish_row(&ports, &mut mon, &plant, &row, &timing)?;
        if ctx.mode == Mode::Lockstep {
            let Some(a) = wait_ack(ctx, &ports, row.step, &mut controller, &mut skips)? else {
                return Ok(());
            };
            down_mask = a.down_mask;
        }
        if row.last {
            mon.finish();
            return Ok(());
        }
        next_tick += period_ns;
    }
}

/// Wait for the supervisor's acknowledgement of `step` (`u64::MAX`: the start), noting the
/// controller's PID from every acknowledgement seen and the step of every skip. `None`: stopped.
fn wait_ack(
    ctx: &StageContext,
    ports: &Ports,
    step: u64,
    controller: &mut u32,
    skips: &mut Skips,
) -> Result<Option<AckMsg>, IpcError> {
    let mine = |a: &AckMsg| {
        *controller = a.controller_pid;
        skips.note(a);
        a.kind == ACK_ROW && a.header.step == step
    };
    ports.ack.wait_for(mine, ctx.stop, INPUT_TIMEOUT)
}

/// Wait for the start; the plant (new or resumed) and the first step's down mask.
fn start(
    ctx: &StageContext,
    ports: &Ports,
    controller: &mut u32,
    skips: &mut Skips,
) -> Result<Option<(PlantStage, u32)>, IpcError> {
    let Some(start) = wait_ack(ctx, ports, u64::MAX, controller, skips)? else {
        return Ok(None);
    };
    Ok(resume_or_start(ctx, ports, &start)?.map(|p| (p, start.down_mask)))
}

/// A new plant, or one resumed from the snapshot the start names (it waits for that snapshot:
/// the supervisor sends it with the start and again until the first row). `None`: stopped.
fn resume_or_start(ctx: &StageContext, ports: &Ports, start: &AckMsg) -> Result<Option<PlantStage>, IpcError> {
    if start.resume_step == START_FRESH {
        return Ok(Some(PlantStage::new(ctx.cfg)));
    }
    let step = start.resume_step;
    let Some(s) = ports.resume.wait_for(|s| s.state.step == step, ctx.stop, INPUT_TIMEOUT)? else {
        return Ok(None);
    };
    let snap = snapshot_of(&s);
    tracing::info!("resumed at step {} (t = {:.3} s, v = {:.2} m/s)", snap.state.step, snap.state.t, snap.state.v);
    Ok(Some(PlantStage::resume(ctx.cfg, &snap)))
}

fn publish_sensor(
    ctx: &StageContext,
    ports: &Ports,
    mon: &mut Monitor,
    sensed: &Sensed,
    timing: &mut Timing,
) -> Result<(), IpcError> {
    let k = sensed.sample.step;
    let header = mon.header(k, timing.sensor_ts);
    timing.sensor_publish = header.publish_ts_ns;
    let mut msg = SensorMsg {
        header,
        body: SensorBody::from_domain(&sensed.sample),
        truth: StateBody::from_domain(&sensed.truth),
    };
    if ctx.corrupt(k) {
        msg.body.ground_speed_mps = f64::NAN;
    }
    ports.sensor.send(msg)
}

/// What the plant does with the torque it got (or did not get) for the step.
fn delivery_of(
    ctx: &StageContext,
    mon: &mut Monitor,
    got: Option<TorqueMsg>,
    down_mask: u32,
    timing: &mut Timing,
) -> Result<Delivery, IpcError> {
    let in_time = ctx.mode == Mode::Lockstep || now_ns() <= timing.tick + mon.deadline_ns;
    Ok(match got {
        Some(t) if in_time && t.usable() => {
            timing.torque_received = now_ns();
            timing.torque_header = t.header;
            timing.inputs = t.inputs;
            // the plant's latency: from its sensor timestamp to taking the torque
            let done = Header { sensor_ts_ns: timing.sensor_ts, publish_ts_ns: timing.torque_received, ..t.header };
            mon.step_done(&done, timing.sensor_ts)?;
            Delivery::Fresh(t.body.to_domain())
        }
        _ if ctx.mode == Mode::Lockstep && down_mask != 0 => {
            mon.tick()?;
            Delivery::Down
        }
        _ => {
            mon.tick()?;
            mon.status.deadline_misses += 1;
            // a torque that came but was late or not finite is not applied
            mon.status.rejected += u64::from(got.is_some_and(|t| !t.usable()));
            Delivery::Late
        }
    })
}

/// The snapshot first (whoever has row k also finds the state after it), then the row.
fn publish_row(ports: &Ports, mon: &mut Monitor, plant: &PlantStage, row: &Row, t: &Timing) -> Result<(), IpcError> {
    let snap = plant.snapshot();
    ports.snapshot.send(snapshot_msg(mon.header(snap.state.step, t.sensor_ts), &snap))?;
    ports.row.send(RowMsg {
        header: mon.header(row.step, t.sensor_ts),
        body: RowBody::from_domain(row),
        torque_header: t.torque_header,
        inputs: t.inputs,
        sensor_publish_ns: t.sensor_publish,
        torque_received_ns: t.torque_received,
        tick_late_ns: t.tick_late,
    })
}

/// Lockstep: wait for the torque of step `k` that `ours` accepts, or for the supervisor's word that
/// it will not come (`ACK_SKIP` for step `k`: a stage of the chain was found dead or hung).
fn lockstep_torque(
    ctx: &StageContext,
    ports: &Ports,
    k: u64,
    ours: &mut dyn FnMut(&TorqueMsg) -> bool,
    skips: &mut Skips,
) -> Result<Option<TorqueMsg>, IpcError> {
    loop {
        if let Some(t) = ports.torque.wait_for(&mut *ours, ctx.stop, Duration::from_millis(2))? {
            return Ok(Some(t));
        }
        ports.ack.drain(|a| skips.note(&a))?;
        if skips.skips(k) || ctx.stopped() {
            return Ok(None);
        }
    }
}
