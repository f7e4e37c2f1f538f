//! The estimator stage.

use antiskid_config::Config;
use antiskid_estimator::Estimator;
use antiskid_model::signals::{Estimate, SensorSample};

/// Slip, wheel deceleration, friction and its slope, and ε, from the sensor samples.
#[derive(Clone, Debug)]
pub struct EstimatorStage {
    estimator: Estimator,
}

impl EstimatorStage {
    /// With the MSD weight of the configured controller.
    pub fn new(cfg: &Config) -> Self {
        let alpha = cfg.controller.name.alpha(&cfg.controller);
        Self { estimator: Estimator::new(cfg.aircraft, cfg.estimator, alpha, cfg.simulation.control_period_s) }
    }

    /// The estimate of step `step` from its sensor sample; without a usable sample the last
    /// estimate is held (relabelled with `step`).
    pub fn update(&mut self, step: u64, sample: Option<&SensorSample>) -> Estimate {
        match sample {
            Some(s) => self.estimator.update(s),
            None => Estimate { step, ..*self.estimator.last() },
        }
    }
}
