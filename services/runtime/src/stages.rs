//! The four stage loops. Each is a thin loop around its library: receive the inputs of step
//! `k`, call exactly the library functions `antiskid simulate` calls, publish the output.
//!
//! Lockstep mode: the plant publishes the sensor sample of step `k`, waits for the torque of
//! step `k`, publishes the complete trace row and waits for the supervisor's acknowledgement
//! before it advances. Every stage therefore sees exactly the inputs of the single-process
//! loop, in the same order, and the trace is bit-identical to `antiskid simulate` (tested).

use crate::channel::{Receiver, Sender};
use crate::{Domain, IpcError};
use antiskid_config::{Config, ControllerName};
use antiskid_estimator::Estimator;
use antiskid_identifier::Identifier;
use antiskid_nmpc::nmpc::Nmpc;
use antiskid_nmpc::pbm::Pbm;
use antiskid_plant::Plant;
use antiskid_plant::sensors::Sensors;
use antiskid_shared_types::ipc::{AckMsg, EstimateMsg, Header, Heartbeat, RowMsg, RunwayMsg, SensorMsg, Stage, TorqueMsg, VALID};
use antiskid_shared_types::TorqueCommand;
use std::sync::atomic::AtomicBool;
use std::time::Duration;

/// How long a stage waits for an input before it gives up (the supervisor watches it anyway).
const INPUT_TIMEOUT: Duration = Duration::from_secs(3600);

fn header(step: u64, seq: &mut u64) -> Header {
    *seq += 1;
    Header { step, seq: *seq, valid: VALID, ..Header::default() }
}

fn ready(domain: &Domain, node: &iceoryx2::node::Node<iceoryx2::prelude::ipc::Service>, stage: Stage) -> Result<Sender<Heartbeat>, IpcError> {
    let hb: Sender<Heartbeat> = domain.sender(node, &domain.names.heartbeat(stage))?;
    hb.send(Heartbeat { header: Header { valid: VALID, ..Header::default() }, stage: stage as u32, state: 1, ..Heartbeat::default() })?;
    Ok(hb)
}

/// The controller a stage runs (the NMPC stage runs msd-nmpc, slip-nmpc or msd-pbm).
enum Law {
    Nmpc(Box<Nmpc>),
    Pbm(Pbm),
}

/// Run stage `stage` of the run in `domain` with `cfg` until `stop` is set.
pub fn run_stage(stage: Stage, domain: &Domain, cfg: &Config, stop: &AtomicBool) -> Result<(), IpcError> {
    let node = domain.node(stage.name())?;
    let n = &domain.names;
    let controller = cfg.controller.name;
    let alpha = controller.alpha(&cfg.controller);
    let dt = cfg.simulation.control_period_s;
    let mut seq = 0u64;
    match stage {
        Stage::Plant => {
            let sensor_tx: Sender<SensorMsg> = domain.sender(&node, &n.sensor())?;
            let torque_rx: Receiver<TorqueMsg> = domain.receiver(&node, &n.torque())?;
            let row_tx: Sender<RowMsg> = domain.sender(&node, &n.row())?;
            let ack_rx: Receiver<AckMsg> = domain.receiver(&node, &n.ack())?;
            let _hb = ready(domain, &node, stage)?;
            let mut plant = Plant::new(cfg.plant_setup());
            let mut sensors = Sensors::new(cfg.sensors.noise, dt);
            let max_steps = (cfg.simulation.max_time_s / dt).ceil() as u64;
            if ack_rx.wait_for(|a| a.header.step == u64::MAX, stop, INPUT_TIMEOUT)?.is_none() {
                return Ok(());
            }
            loop {
                let (measured, noise) = sensors.measure(plant.state());
                let k = measured.step;
                sensor_tx.send(SensorMsg { header: header(k, &mut seq), body: measured })?;
                let Some(torque) = torque_rx.wait_for(|m| m.header.step == k, stop, INPUT_TIMEOUT)? else { return Ok(()) };
                let cmd = torque.body.torque_nm;
                let state = *plant.state();
                let truth = plant.truth();
                let last = state.v <= cfg.simulation.stop_speed_mps || state.step >= max_steps;
                let mut row = RowMsg {
                    header: header(k, &mut seq),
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
                    torque,
                    surface: plant.true_surface() as u32,
                    last: u32::from(last),
                    integrator: [0; 4],
                };
                if !last {
                    let s = plant.step(&cmd);
                    row.integrator = [s.substeps, s.newton_iterations, s.lock_redos, s.newton_failures];
                }
                row_tx.send(row)?;
                if ack_rx.wait_for(|a| a.header.step == k, stop, INPUT_TIMEOUT)?.is_none() || last {
                    return Ok(());
                }
            }
        }
        Stage::Estimator => {
            let sensor_rx: Receiver<SensorMsg> = domain.receiver(&node, &n.sensor())?;
            let est_tx: Sender<EstimateMsg> = domain.sender(&node, &n.estimate())?;
            let _hb = ready(domain, &node, stage)?;
            let mut estimator = Estimator::new(cfg.aircraft, cfg.estimator, alpha, dt);
            let mut next = 0u64;
            loop {
                let Some(m) = sensor_rx.wait_for(|m| m.header.step >= next, stop, INPUT_TIMEOUT)? else { return Ok(()) };
                let e = estimator.update(&m.body);
                est_tx.send(EstimateMsg { header: header(m.header.step, &mut seq), body: e })?;
                next = m.header.step + 1;
            }
        }
        Stage::Identifier => {
            let est_rx: Receiver<EstimateMsg> = domain.receiver(&node, &n.estimate())?;
            let rw_tx: Sender<RunwayMsg> = domain.sender(&node, &n.runway())?;
            let _hb = ready(domain, &node, stage)?;
            let surfaces = cfg.surfaces();
            let initial = surfaces.iter().position(|s| s.name == cfg.identifier.initial_surface).unwrap_or(0);
            let mut identifier = Identifier::new(cfg.aircraft, cfg.identifier.clone(), surfaces, initial, alpha, dt);
            let mut next = 0u64;
            loop {
                let Some(m) = est_rx.wait_for(|m| m.header.step >= next, stop, INPUT_TIMEOUT)? else { return Ok(()) };
                identifier.update(&m.body);
                let rw = identifier.reference_at(m.body.v_mps);
                rw_tx.send(RunwayMsg { header: header(m.header.step, &mut seq), body: rw })?;
                next = m.header.step + 1;
            }
        }
        Stage::Nmpc => {
            let est_rx: Receiver<EstimateMsg> = domain.receiver(&node, &n.estimate())?;
            let rw_rx: Receiver<RunwayMsg> = domain.receiver(&node, &n.runway())?;
            let torque_tx: Sender<TorqueMsg> = domain.sender(&node, &n.torque())?;
            let _hb = ready(domain, &node, stage)?;
            let tmax = cfg.brake.max_torque_nm;
            let mut law = match controller {
                ControllerName::MsdPbm => Law::Pbm(Pbm::new(cfg.controller.pbm, tmax, dt)),
                _ => Law::Nmpc(Box::new(Nmpc::new(cfg.controller.nmpc, cfg.aircraft, tmax, alpha, dt))),
            };
            let mut next = 0u64;
            loop {
                let Some(e) = est_rx.wait_for(|m| m.header.step >= next, stop, INPUT_TIMEOUT)? else { return Ok(()) };
                let k = e.header.step;
                let Some(r) = rw_rx.wait_for(|m| m.header.step == k, stop, INPUT_TIMEOUT)? else { return Ok(()) };
                let (est, rw) = (e.body, r.body);
                let mut msg = TorqueMsg { header: header(k, &mut seq), estimate: est, runway: rw, identified: rw.surface, ..TorqueMsg::default() };
                let torque = match &mut law {
                    Law::Nmpc(nm) => {
                        let out = nm.command(&est, &rw);
                        msg.sqp_iterations = out.sqp_iterations;
                        msg.qp_iterations = out.qp_iterations;
                        msg.solver_fallback = u32::from(out.fallback);
                        msg.eps_ref = nm.reference(&rw);
                        out.torque
                    }
                    Law::Pbm(b) => {
                        msg.eps_ref = alpha * rw.optimal_slip + (1.0 - alpha) * rw.eta_opt;
                        b.command(&est, &rw)
                    }
                };
                msg.body = TorqueCommand { step: k, torque_nm: torque };
                torque_tx.send(msg)?;
                next = k + 1;
            }
        }
    }
}
