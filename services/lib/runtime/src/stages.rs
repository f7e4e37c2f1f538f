//! The four stage loops. Each is a thin loop around its library: receive the inputs of step
//! `k`, call exactly the library functions `antiskid simulate` calls, publish the output.
//!
//! **Lockstep mode**: the plant publishes the sensor sample of step `k`, waits for the torque
//! of step `k`, publishes the complete trace row and waits for the supervisor's acknowledgement
//! before it advances. Every stage therefore sees exactly the inputs of the single-process
//! loop, in the same order, and the trace is bit-identical to `antiskid simulate` (tested).
//!
//! **Realtime mode**: the plant ticks on an absolute schedule of one control period
//! (CLOCK_MONOTONIC, `clock_nanosleep(TIMER_ABSTIME)`). At each tick it publishes the sensor
//! sample and waits for the torque of that step until the end-to-end deadline
//! (`services.plant.deadline_ms` after the sensor timestamp). A torque that has not arrived by
//! then is not applied to the step: the plant holds the last valid command and counts a miss
//! (a late torque of step `k` is never applied to step `k + 1`). When the plant wakes more
//! than a period late it skips whole periods, as ros2_control does: the physics still advances
//! through them with the held command (the aircraft does not wait), each counts as an overrun,
//! and the trace row says so.
//!
//! **Fail-safe braking.** The plant process stands in for the aircraft *and* its hydraulic brake
//! unit, which has the wheel-speed and ground-speed sensors of its own. It runs a local
//! estimator and runway identifier on every sample, warm, and when `fallback_after_periods`
//! periods in a row pass without a fresh torque command (late, missing, or a skipped period)
//! it hands the brakes to a local fallback law, the tuned MSD-PBM of `controller.pbm`, with a
//! bumpless transfer from the torque applied; it hands back as soon as fresh commands return.
//! The trace's `mode` column says who set each step's torque.
//!
//! **Deadline monitoring**: every stage measures, every step, its compute time and its latency
//! from the step's sensor timestamp to its own publish, counts the steps over its budget
//! (`services.STAGE.deadline_ms`), and reports them in its heartbeat every
//! `services.heartbeat_period_steps` steps. The estimator, identifier and NMPC sleep on
//! iceoryx2 events (a listener per input, woken by the producer's notifier) rather than
//! spinning: on 2 cores, four spinning stages would starve each other and the plant.

use crate::channel::{Input, Receiver, Sender};
use crate::{Domain, IpcError};
use antiskid_config::{Config, ControllerName};
use antiskid_estimator::Estimator;
use antiskid_identifier::Identifier;
use antiskid_model::PlantState;
use antiskid_nmpc::nmpc::Nmpc;
use antiskid_nmpc::pbm::Pbm;
use antiskid_plant::Plant;
use antiskid_plant::sensors::Sensors;
use antiskid_shared_types::Estimate;
use antiskid_shared_types::ipc::{
    ACK_ROW, ACK_SKIP, AckMsg, COMMAND_DOWN, COMMAND_FRESH, COMMAND_LATE, COMMAND_SKIPPED, Checked, EstimateMsg,
    Header, Heartbeat, MODE_CONTROLLER, MODE_FALLBACK, MODE_HELD, PlantSnapshot, RowMsg, RunwayMsg, SensorMsg, Stage,
    TorqueMsg, VALID,
};

/// The plant's state as the snapshot a restarted plant resumes from.
fn snapshot(header: Header, s: &PlantState, last_cmd: &[f64; 4]) -> PlantSnapshot {
    let e = &s.energy;
    PlantSnapshot {
        header,
        t_s: s.t,
        x_m: s.x,
        v_mps: s.v,
        omega_radps: s.omega,
        torque_nm: s.torque,
        last_cmd_nm: *last_cmd,
        energy_j: [e.tyre_slip_j, e.brake_j, e.nose_rolling_j, e.drag_j, e.thrust_j],
        segment: s.segment as u32,
        locked: s.locked.iter().enumerate().map(|(i, &l)| u32::from(l) << i).sum(),
    }
}
/// The state a restarted plant resumes from (the inverse of [`snapshot`]).
fn state_of(s: &PlantSnapshot) -> PlantState {
    let [tyre_slip_j, brake_j, nose_rolling_j, drag_j, thrust_j] = s.energy_j;
    PlantState {
        step: s.header.step,
        t: s.t_s,
        x: s.x_m,
        v: s.v_mps,
        omega: s.omega_radps,
        torque: s.torque_nm,
        locked: std::array::from_fn(|i| s.locked & (1 << i) != 0),
        segment: s.segment as usize,
        energy: antiskid_model::integrator::EnergyLedger { tyre_slip_j, brake_j, nose_rolling_j, drag_j, thrust_j },
    }
}

/// Options of a stage process beyond its mode: fault injection for tests.
#[derive(Clone, Copy, Debug, Default)]
pub struct StageOptions {
    /// Publish the output of this step with a NaN in it (the consumers must reject it).
    pub corrupt_step: Option<u64>,
    /// Identifier: start from this surface (index into the config's surfaces) instead of
    /// `identifier.initial_surface`: a restarted identifier resumes from the last verdict.
    pub initial_surface: Option<usize>,
}

use antiskid_shared_types::TorqueCommand;
use std::sync::atomic::AtomicBool;
use std::time::Duration;

/// How long a stage waits for an input before it gives up (the supervisor watches it anyway).
const INPUT_TIMEOUT: Duration = Duration::from_secs(3600);

/// Lockstep or realtime.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Mode {
    Lockstep,
    Realtime,
}

/// A stage's own bookkeeping: sequence numbers, latency and compute time, deadline misses,
/// heartbeats. Fixed-size state only: nothing allocates in the loop.
struct Monitor {
    hb: Sender<Heartbeat>,
    deadline_ns: u64,
    period: u64,
    seq: u64,
    status: Heartbeat,
}

impl Monitor {
    fn new(
        domain: &Domain,
        node: &iceoryx2::node::Node<iceoryx2::prelude::ipc::Service>,
        stage: Stage,
        cfg: &Config,
    ) -> Result<Self, IpcError> {
        let sc = cfg.services.stage(stage.name());
        for w in crate::apply_realtime(sc.cpu, sc.lock_memory) {
            eprintln!("warning: stage {}: {w}", stage.name());
        }
        let hb: Sender<Heartbeat> = domain.sender(node, &domain.names.heartbeat(stage))?;
        let mut m = Self {
            hb,
            deadline_ns: (sc.deadline_ms * 1e6) as u64,
            period: u64::from(cfg.services.heartbeat_period_steps),
            seq: 0,
            status: Heartbeat { stage: stage as u32, state: 1, ..Heartbeat::default() },
        };
        m.beat()?; // ready
        m.status.state = 2;
        Ok(m)
    }

    fn beat(&mut self) -> Result<(), IpcError> {
        self.status.header =
            Header { step: self.status.steps, valid: VALID, publish_ts_ns: crate::now_ns(), ..Header::default() };
        self.hb.send(self.status)
    }

    /// The header of an output of step `step` derived from a sensor sample stamped `sensor_ts`.
    fn header(&mut self, step: u64, sensor_ts: u64) -> Header {
        self.seq += 1;
        Header {
            step,
            seq: self.seq,
            sensor_ts_ns: sensor_ts,
            publish_ts_ns: crate::now_ns(),
            valid: VALID,
            ..Header::default()
        }
    }

    /// [`Monitor::header`] of an output computed from an input published at `input_publish`
    /// and taken at `received` (for the hop latencies of `--profile`).
    fn header_from(&mut self, step: u64, sensor_ts: u64, received: u64, input_publish: u64) -> Header {
        Header { received_ns: received, input_publish_ns: input_publish, ..self.header(step, sensor_ts) }
    }

    /// Book one step: compute started at `start_ns`, output published with header `h`.
    fn step_done(&mut self, h: &Header, start_ns: u64) -> Result<(), IpcError> {
        let s = &mut self.status;
        s.steps += 1;
        s.last_compute_ns = h.publish_ts_ns.saturating_sub(start_ns);
        s.last_latency_ns = h.publish_ts_ns.saturating_sub(h.sensor_ts_ns);
        s.max_latency_ns = s.max_latency_ns.max(s.last_latency_ns);
        if s.last_latency_ns > self.deadline_ns {
            s.deadline_misses += 1;
        }
        if s.steps.is_multiple_of(self.period) { self.beat() } else { Ok(()) }
    }

    /// Book a step without an output of this stage's own (the plant's held or fallback steps):
    /// the heartbeat keeps coming.
    fn tick(&mut self) -> Result<(), IpcError> {
        self.status.steps += 1;
        if self.status.steps.is_multiple_of(self.period) { self.beat() } else { Ok(()) }
    }

    fn finish(&mut self) {
        self.status.state = 3;
        let _ = self.beat();
    }
}

/// The controller a stage runs (the NMPC stage runs msd-nmpc, slip-nmpc or msd-pbm).
#[allow(clippy::large_enum_variant)] // one per process, built once
enum Law {
    Nmpc(Box<Nmpc>),
    Pbm(Pbm),
}

/// Run stage `stage` of the run in `domain` with `cfg` until `stop` is set.
pub fn run_stage(
    stage: Stage,
    mode: Mode,
    domain: &Domain,
    cfg: &Config,
    opts: StageOptions,
    stop: &AtomicBool,
) -> Result<(), IpcError> {
    let corrupt = |step: u64| opts.corrupt_step == Some(step);
    let node = domain.node(stage.name())?;
    let n = &domain.names;
    let controller = cfg.controller.name;
    let alpha = controller.alpha(&cfg.controller);
    let dt = cfg.simulation.control_period_s;
    match stage {
        Stage::Plant => {
            let sensor_tx: Sender<SensorMsg> = domain.sender(&node, &n.sensor())?;
            let torque_rx: Receiver<TorqueMsg> = domain.receiver(&node, &n.torque())?;
            let row_tx: Sender<RowMsg> = domain.sender(&node, &n.row())?;
            let ack_rx: Receiver<AckMsg> = domain.receiver(&node, &n.ack())?;
            let snap_tx: Sender<PlantSnapshot> = domain.sender(&node, &n.snapshot())?;
            let resume_rx: Receiver<PlantSnapshot> = domain.receiver(&node, &n.resume())?;
            let waiter = crate::watch::Waiter::new()?;
            let torque_wait = crate::watch::Deadline::new(&waiter, &torque_rx)?;
            let mut mon = Monitor::new(domain, &node, stage, cfg)?;
            let mut plant = Plant::new(cfg.plant_setup());
            let mut sensors = Sensors::new(cfg.sensors.noise, dt);
            let max_steps = (cfg.simulation.max_time_s / dt).ceil() as u64;
            let period_ns = (dt * 1e9).round() as u64;
            let Some(start) =
                ack_rx.wait_for(|a| a.kind == ACK_ROW && a.header.step == u64::MAX, stop, INPUT_TIMEOUT)?
            else {
                return Ok(());
            };
            // a restarted plant: the supervisor published the last snapshot before the start
            let mut resumed = None;
            resume_rx.drain(|s| resumed = Some(s))?;
            if let Some(s) = resumed {
                plant = Plant::resume(cfg.plant_setup(), state_of(&s), s.last_cmd_nm);
                eprintln!("plant: resumed at step {} (t = {:.3} s, v = {:.2} m/s)", s.header.step, s.t_s, s.v_mps);
            }
            let mut down_mask = start.down_mask;
            let mut held = TorqueMsg::default();
            let mut next_tick = crate::now_ns();
            // the brake unit's own estimator, identifier and fallback law, kept warm
            let surfaces = cfg.surfaces();
            let initial = cfg.initial_surface_index();
            let fb_alpha = cfg.controller.pbm.alpha;
            let mut fb_est = Estimator::new(cfg.aircraft, cfg.estimator, fb_alpha, dt);
            let mut fb_id = Identifier::new(cfg.aircraft, cfg.identifier.clone(), surfaces, initial, fb_alpha, dt);
            let mut fb_law = Pbm::new(cfg.controller.pbm, cfg.brake.max_torque_nm, dt);
            let mut without_fresh = 0u32;
            let mut in_fallback = false;
            loop {
                let state = *plant.state();
                let k = state.step;
                let last = state.v <= cfg.simulation.stop_speed_mps || state.step >= max_steps;
                let mut command = COMMAND_FRESH;
                let mut sensor_ts = crate::now_ns();
                let (mut sensor_publish, mut torque_received, mut tick_late) = (0u64, 0u64, 0u64);
                if mode == Mode::Realtime {
                    crate::sleep_until_ns(next_tick);
                    sensor_ts = crate::now_ns();
                    tick_late = sensor_ts.saturating_sub(next_tick);
                    // woke more than a period late: this period is skipped (physics runs on)
                    if sensor_ts >= next_tick + period_ns && !last {
                        mon.status.overruns += 1;
                        command = COMMAND_SKIPPED;
                    }
                }
                let (measured, noise) = sensors.measure(plant.state());
                let local_est = fb_est.update(&measured);
                fb_id.update(&local_est);
                let local_rw = fb_id.reference_at(local_est.v_mps);
                let torque = if command == COMMAND_SKIPPED {
                    mon.tick()?;
                    held
                } else {
                    let h = mon.header(k, sensor_ts);
                    sensor_publish = h.publish_ts_ns;
                    let mut sample = SensorMsg { header: h, body: measured };
                    if corrupt(k) {
                        sample.body.ground_speed_mps = f64::NAN;
                    }
                    sensor_tx.send(sample)?;
                    let got = match mode {
                        // a stage of the chain is down: no torque is waited for
                        Mode::Lockstep if down_mask != 0 => None,
                        Mode::Lockstep => lockstep_torque(&torque_rx, &ack_rx, k, stop)?,
                        // the end-to-end budget runs from the scheduled tick, not from a late wake
                        Mode::Realtime => {
                            torque_wait.wait_until(|m| m.header.step == k, stop, next_tick + mon.deadline_ns)?
                        }
                    };
                    if stop.load(std::sync::atomic::Ordering::Relaxed) {
                        mon.finish();
                        return Ok(());
                    }
                    let in_time = mode == Mode::Lockstep || crate::now_ns() <= next_tick + mon.deadline_ns;
                    match got {
                        Some(t) if in_time && t.usable() => {
                            let done = Header { publish_ts_ns: crate::now_ns(), ..h };
                            torque_received = done.publish_ts_ns;
                            mon.step_done(&done, sensor_ts)?;
                            held = t;
                            t
                        }
                        _ if mode == Mode::Lockstep && down_mask != 0 => {
                            mon.tick()?;
                            command = COMMAND_DOWN;
                            held
                        }
                        _ => {
                            mon.tick()?;
                            mon.status.deadline_misses += 1;
                            // a torque that came but was late or not finite is not applied
                            mon.status.rejected += u64::from(got.is_some_and(|t| !t.usable()));
                            command = COMMAND_LATE;
                            held
                        }
                    }
                };
                let (cmd, brake_mode) = if command == COMMAND_FRESH {
                    without_fresh = 0;
                    in_fallback = false;
                    (torque.body.torque_nm, MODE_CONTROLLER)
                } else {
                    without_fresh += 1;
                    if without_fresh >= cfg.services.fallback_after_periods {
                        if !in_fallback {
                            fb_law.take_over_from(&plant.last_command());
                            in_fallback = true;
                        }
                        (fb_law.command(&local_est, &local_rw), MODE_FALLBACK)
                    } else {
                        (plant.last_command(), MODE_HELD)
                    }
                };
                let truth = plant.truth();
                let mut row = RowMsg {
                    header: mon.header(k, sensor_ts),
                    t_s: state.t,
                    x_m: state.x,
                    v_mps: state.v,
                    optimal_slip: plant.true_optimal_slip(),
                    omega_radps: state.omega,
                    slip: truth.slip,
                    mu: truth.mu,
                    torque_nm: plant.mean_applied_torque(&cmd),
                    load_wheel_n: truth.loads.wheel,
                    load_front_n: truth.loads.front,
                    decel_mps2: -truth.v_dot,
                    noise_ground_speed_rel: noise.ground_speed_rel,
                    noise_wheel_speed_radps: noise.wheel_speed_radps,
                    measured,
                    // without a fresh command the row shows what the brake unit itself knew
                    torque: if command == COMMAND_FRESH {
                        TorqueMsg { body: TorqueCommand { step: k, torque_nm: cmd }, ..torque }
                    } else {
                        TorqueMsg {
                            body: TorqueCommand { step: k, torque_nm: cmd },
                            estimate: local_est,
                            runway: local_rw,
                            identified: local_rw.surface,
                            eps_ref: f64::NAN,
                            ..TorqueMsg::default()
                        }
                    },
                    surface: plant.true_surface() as u32,
                    last: u32::from(last),
                    command,
                    brake_mode,
                    integrator: [0; 4],
                    sensor_publish_ns: sensor_publish,
                    torque_received_ns: torque_received,
                    tick_late_ns: tick_late,
                };
                if !last {
                    let s = plant.step(&cmd);
                    row.integrator = [s.substeps, s.newton_iterations, s.lock_redos, s.newton_failures];
                }
                // the snapshot goes first: whoever has row k also finds the state after it
                snap_tx.send(snapshot(
                    mon.header(plant.state().step, sensor_ts),
                    plant.state(),
                    &plant.last_command(),
                ))?;
                row_tx.send(row)?;
                if mode == Mode::Lockstep {
                    let Some(a) = ack_rx.wait_for(|a| a.kind == ACK_ROW && a.header.step == k, stop, INPUT_TIMEOUT)?
                    else {
                        return Ok(());
                    };
                    down_mask = a.down_mask;
                }
                if last {
                    mon.finish();
                    return Ok(());
                }
                next_tick += period_ns;
            }
        }
        Stage::Estimator => {
            let sensor_rx: Receiver<SensorMsg> = domain.receiver(&node, &n.sensor())?;
            let est_tx: Sender<EstimateMsg> = domain.sender(&node, &n.estimate())?;
            let mut mon = Monitor::new(domain, &node, stage, cfg)?;
            let mut estimator = Estimator::new(cfg.aircraft, cfg.estimator, alpha, dt);
            let mut next = 0u64;
            while let Some(input) = sensor_rx.wait_input(next, stop, INPUT_TIMEOUT)? {
                let t0 = crate::now_ns();
                let m = *input.header();
                let mut e = match input {
                    Input::Fresh(s) => estimator.update(&s.body),
                    // a rejected sensor sample: the last estimate is held for this step
                    Input::Rejected(_) => Estimate { step: m.step, ..*estimator.last() },
                };
                if corrupt(m.step) {
                    e.mu[0] = f64::NAN;
                }
                let h = mon.header_from(m.step, m.sensor_ts_ns, t0, m.publish_ts_ns);
                est_tx.send(EstimateMsg { header: h, body: e })?;
                mon.status.rejected = sensor_rx.rejected();
                mon.step_done(&h, t0)?;
                next = m.step + 1;
            }
            mon.finish();
            Ok(())
        }
        Stage::Identifier => {
            let est_rx: Receiver<EstimateMsg> = domain.receiver(&node, &n.estimate())?;
            let rw_tx: Sender<RunwayMsg> = domain.sender(&node, &n.runway())?;
            let mut mon = Monitor::new(domain, &node, stage, cfg)?;
            let surfaces = cfg.surfaces();
            let initial =
                opts.initial_surface.filter(|&i| i < surfaces.len()).unwrap_or_else(|| cfg.initial_surface_index());
            let mut identifier = Identifier::new(cfg.aircraft, cfg.identifier.clone(), surfaces, initial, alpha, dt);
            let mut next = 0u64;
            let mut v_last = cfg.simulation.initial_speed_mps;
            while let Some(input) = est_rx.wait_input(next, stop, INPUT_TIMEOUT)? {
                let t0 = crate::now_ns();
                let m = *input.header();
                // a rejected estimate: the identifier's state stays as it was (the last verdict holds)
                if let Input::Fresh(e) = input {
                    identifier.update(&e.body);
                    v_last = e.body.v_mps;
                }
                let mut rw = identifier.reference_at(v_last);
                rw.step = m.step;
                if corrupt(m.step) {
                    rw.optimal_slip = f64::NAN;
                }
                let h = mon.header_from(m.step, m.sensor_ts_ns, t0, m.publish_ts_ns);
                rw_tx.send(RunwayMsg { header: h, body: rw })?;
                mon.status.rejected = est_rx.rejected();
                mon.step_done(&h, t0)?;
                next = m.step + 1;
            }
            mon.finish();
            Ok(())
        }
        Stage::Nmpc => {
            let est_rx: Receiver<EstimateMsg> = domain.receiver(&node, &n.estimate())?;
            let rw_rx: Receiver<RunwayMsg> = domain.receiver(&node, &n.runway())?;
            let torque_tx: Sender<TorqueMsg> = domain.sender(&node, &n.torque())?;
            let mut mon = Monitor::new(domain, &node, stage, cfg)?;
            let tmax = cfg.brake.max_torque_nm;
            let mut law = match controller {
                ControllerName::MsdPbm => Law::Pbm(Pbm::new(cfg.controller.pbm, tmax, dt)),
                _ => Law::Nmpc(Box::new(Nmpc::new(cfg.controller.nmpc, cfg.aircraft, tmax, alpha, dt))),
            };
            let mut pairing = crate::pairing::Pairing::default();
            let mut last_rw = None;
            let mut last_torque = [0.0; antiskid_shared_types::WHEELS];
            let mut msg = TorqueMsg::default();
            let ipc_error = std::cell::Cell::new(None);
            loop {
                let pair = pairing.next(
                    |s| {
                        est_rx.wait_input(s, stop, INPUT_TIMEOUT).unwrap_or_else(|e| {
                            ipc_error.set(Some(e));
                            None
                        })
                    },
                    |s| {
                        rw_rx.wait_input(s, stop, INPUT_TIMEOUT).unwrap_or_else(|e| {
                            ipc_error.set(Some(e));
                            None
                        })
                    },
                );
                let Some((e, r)) = pair else { break };
                let k = e.header().step;
                let t0 = crate::now_ns();
                // a rejected runway result: the last valid one is used; a rejected estimate:
                // the last torque is held for this step
                if let Input::Fresh(r) = r {
                    last_rw = Some(r.body);
                }
                let fresh = match (e, last_rw) {
                    (Input::Fresh(e), Some(rw)) => Some((e.body, rw)),
                    _ => None,
                };
                let torque = match fresh {
                    None => {
                        msg = TorqueMsg {
                            estimate: msg.estimate,
                            runway: msg.runway,
                            identified: msg.identified,
                            eps_ref: msg.eps_ref,
                            ..TorqueMsg::default()
                        };
                        msg.body.torque_nm
                    }
                    Some((est, rw)) => {
                        msg = TorqueMsg { estimate: est, runway: rw, identified: rw.surface, ..TorqueMsg::default() };
                        match &mut law {
                            Law::Nmpc(nm) => {
                                let out = nm.command(&est, &rw);
                                msg.sqp_iterations = out.sqp_iterations;
                                msg.qp_iterations = out.qp_iterations;
                                msg.solver_fallback = u32::from(out.fallback);
                                msg.eps_ref = nm.reference(&rw);
                                out.torque
                            }
                            Law::Pbm(b) => {
                                msg.eps_ref = b.reference(&rw);
                                b.command(&est, &rw)
                            }
                        }
                    }
                };
                let torque = if fresh.is_some() { torque } else { last_torque };
                last_torque = torque;
                msg.body = TorqueCommand { step: k, torque_nm: torque };
                if corrupt(k) {
                    msg.body.torque_nm[1] = f64::NAN;
                }
                msg.inputs = [*e.header(), *r.header()];
                msg.header = mon.header_from(
                    k,
                    e.header().sensor_ts_ns,
                    t0,
                    e.header().publish_ts_ns.max(r.header().publish_ts_ns),
                );
                torque_tx.send(msg)?;
                mon.status.rejected = est_rx.rejected() + rw_rx.rejected();
                mon.step_done(&msg.header, t0)?;
            }
            mon.finish();
            ipc_error.into_inner().map_or(Ok(()), Err)
        }
    }
}

/// Lockstep: wait for the torque of step `k`, or for the supervisor's word that it will not come
/// ([`ACK_SKIP`] for step `k`: a stage of the chain was found dead or hung).
fn lockstep_torque(
    torque_rx: &Receiver<TorqueMsg>,
    ack_rx: &Receiver<AckMsg>,
    k: u64,
    stop: &AtomicBool,
) -> Result<Option<TorqueMsg>, IpcError> {
    loop {
        if let Some(t) = torque_rx.wait_for(|m| m.header.step == k, stop, Duration::from_millis(2))? {
            return Ok(Some(t));
        }
        let mut skip = false;
        ack_rx.drain(|a| skip |= a.kind == ACK_SKIP && a.header.step == k)?;
        if skip || stop.load(std::sync::atomic::Ordering::Relaxed) {
            return Ok(None);
        }
    }
}
