//! The controller stage process: pairs the estimate and the runway result of each step (see
//! `antiskid_runtime::pairing`), runs [`antiskid_pipeline::ControllerStage`] on them and
//! publishes the command with the headers of its inputs. It runs the configured controller
//! (`controller.name`): MSD-NMPC by default, slip-NMPC, MSD-PBM, or the references (oracle,
//! constant), which read the plant's truth that travels with the estimate. A rejected runway
//! result keeps the last valid one; a rejected estimate holds the last command.
#![forbid(unsafe_code)]

use antiskid_pipeline::ControllerStage;
use antiskid_runtime::IpcError;
use antiskid_runtime::channel::{Input, Receiver, Sender};
use antiskid_runtime::pairing::Pairing;
use antiskid_runtime::stage::{INPUT_TIMEOUT, Monitor, StageContext};
use antiskid_runtime::wire::Wire;
use antiskid_shared_types::CommandBody;
use antiskid_shared_types::ipc::{EstimateMsg, RunwayMsg, TorqueMsg};
use std::cell::Cell;

/// The controller's loop (until the stop request).
pub fn run(ctx: &StageContext) -> Result<(), IpcError> {
    let node = ctx.domain.node(ctx.stage.name())?;
    let n = &ctx.domain.names;
    let est_rx: Receiver<EstimateMsg> = ctx.domain.receiver(&node, &n.estimate())?;
    let rw_rx: Receiver<RunwayMsg> = ctx.domain.receiver(&node, &n.runway())?;
    let torque_tx: Sender<TorqueMsg> = ctx.domain.sender(&node, &n.torque())?;
    let mut mon = Monitor::new(ctx, &node)?;
    let mut controller = ControllerStage::new(ctx.cfg);
    let mut pairing = Pairing::default();
    // the pairing's waits end the loop on an error; the error is returned after it
    let ipc_error = Cell::new(None);
    // while it waits, the torque publisher hands its last torque to a plant that restarted in
    // the middle of that step (it does the step again and waits for the torque)
    let idle = || torque_tx.refresh();
    while let Some((e, r)) = pairing.next(
        |s| keep(&ipc_error, est_rx.wait_input_idle(s, ctx.stop, INPUT_TIMEOUT, &idle)),
        |s| keep(&ipc_error, rw_rx.wait_input_idle(s, ctx.stop, INPUT_TIMEOUT, &idle)),
    ) {
        let k = e.header().step;
        let t0 = antiskid_runtime::now_ns();
        let (estimate, truth) = match &e {
            Input::Fresh(m) => (Some(m.body.to_domain()), Some(m.truth.to_domain())),
            Input::Rejected(_) => (None, None),
        };
        let runway = match &r {
            Input::Fresh(m) => Some(m.body.to_domain()),
            Input::Rejected(_) => None,
        };
        let cmd = controller.command(k, estimate.as_ref(), runway.as_ref(), truth.as_ref());
        let mut body = CommandBody::from_domain(&cmd);
        if ctx.corrupt(k) {
            body.torque_nm[1] = f64::NAN;
        }
        let (eh, rh) = (*e.header(), *r.header());
        let header = mon.header_from(k, eh.sensor_ts_ns, t0, eh.publish_ts_ns.max(rh.publish_ts_ns));
        let msg = TorqueMsg { header, body, inputs: [eh, rh] };
        torque_tx.send(msg)?;
        mon.status.rejected = est_rx.rejected() + rw_rx.rejected();
        mon.step_done(&msg.header, t0)?;
    }
    mon.finish();
    ipc_error.into_inner().map_or(Ok(()), Err)
}

/// The value of a wait, or `None` with the error kept in `slot`.
fn keep<T>(slot: &Cell<Option<IpcError>>, r: Result<Option<T>, IpcError>) -> Option<T> {
    r.unwrap_or_else(|e| {
        slot.set(Some(e));
        None
    })
}
