//! The runway identifier stage process: takes each estimate, runs
//! [`antiskid_pipeline::IdentifierStage`] on it and publishes the runway result. A rejected
//! estimate leaves the identifier as it was (the last verdict holds). A restarted identifier
//! starts from the last verdict the supervisor saw (`--initial-surface`).
#![forbid(unsafe_code)]

use antiskid_pipeline::IdentifierStage;
use antiskid_runtime::IpcError;
use antiskid_runtime::channel::{Receiver, Sender};
use antiskid_runtime::stage::{Monitor, StageContext, relay};
use antiskid_runtime::wire::Wire;
use antiskid_shared_types::RunwayBody;
use antiskid_shared_types::ipc::{EstimateMsg, RunwayMsg};

/// The identifier's loop (until the stop request).
pub fn run(ctx: &StageContext) -> Result<(), IpcError> {
    let node = ctx.domain.node(ctx.stage.name())?;
    let n = &ctx.domain.names;
    let est_rx: Receiver<EstimateMsg> = ctx.domain.receiver(&node, &n.estimate())?;
    let rw_tx: Sender<RunwayMsg> = ctx.domain.sender(&node, &n.runway())?;
    let mut mon = Monitor::new(ctx, &node)?;
    let mut identifier = IdentifierStage::new(ctx.cfg, ctx.args.initial_surfaces());
    relay(
        ctx,
        &mut mon,
        &est_rx,
        &rw_tx,
        |step, m: Option<&EstimateMsg>| {
            let rw = identifier.update(step, m.map(|m| m.body.to_domain()).as_ref());
            RunwayMsg { header: Default::default(), body: RunwayBody::from_domain(&rw) }
        },
        |out| out.body.optimal_slip = f64::NAN,
        |out| &mut out.header,
    )
}
