//! The estimator stage process: takes each sensor sample, runs
//! [`antiskid_pipeline::EstimatorStage`] on it and publishes the estimate, passing on the
//! plant's truth that came with the sample (for the reference controllers). A rejected sample
//! (not finite, stale) holds the last estimate for its step.
#![forbid(unsafe_code)]

use antiskid_pipeline::EstimatorStage;
use antiskid_runtime::IpcError;
use antiskid_runtime::channel::{Receiver, Sender};
use antiskid_runtime::stage::{Monitor, StageContext, relay};
use antiskid_runtime::wire::Wire;
use antiskid_shared_types::EstimateBody;
use antiskid_shared_types::ipc::{EstimateMsg, SensorMsg};

/// The estimator's loop (until the stop request).
pub fn run(ctx: &StageContext) -> Result<(), IpcError> {
    let node = ctx.domain.node(ctx.stage.name())?;
    let n = &ctx.domain.names;
    let sensor_rx: Receiver<SensorMsg> = ctx.domain.receiver(&node, &n.sensor())?;
    let est_tx: Sender<EstimateMsg> = ctx.domain.sender(&node, &n.estimate())?;
    let mut mon = Monitor::new(ctx, &node)?;
    let mut estimator = EstimatorStage::new(ctx.cfg);
    let mut truth = Default::default();
    relay(
        ctx,
        &mut mon,
        &sensor_rx,
        &est_tx,
        |step, m: Option<&SensorMsg>| {
            if let Some(m) = m {
                truth = m.truth;
            }
            let e = estimator.update(step, m.map(|m| m.body.to_domain()).as_ref());
            EstimateMsg { header: Default::default(), body: EstimateBody::from_domain(&e), truth }
        },
        |out| out.body.mu[0] = f64::NAN,
        |out| &mut out.header,
    )
}
