//! The estimator stage.

use antiskid_config::Config;
use antiskid_estimator::Estimator;
use antiskid_model::signals::{Estimate, SensorSample};
use antiskid_plant::sensors::EstimateNoise;

/// Slip, wheel deceleration, friction and its slope, and ε, from the sensor samples; with the
/// paper's noise model (`sensors.noise.model = "estimate"`) the seeded estimate errors added.
#[derive(Clone, Debug)]
pub struct EstimatorStage {
    estimator: Estimator,
    noise: Option<EstimateNoise>,
}

impl EstimatorStage {
    /// With the MSD weight of the configured controller.
    pub fn new(cfg: &Config) -> Self {
        let alpha = cfg.controller.name.alpha(&cfg.controller);
        let dt = cfg.simulation.control_period_s;
        let noise = cfg.sensors.noise;
        Self {
            estimator: Estimator::new(cfg.aircraft, cfg.estimator, alpha, dt),
            noise: noise.on_estimates().then(|| EstimateNoise::new(noise, dt)),
        }
    }

    /// The estimate of step `step` from its sensor sample; without a usable sample the last
    /// estimate is held (relabelled with `step`).
    pub fn update(&mut self, step: u64, sample: Option<&SensorSample>) -> Estimate {
        match sample {
            Some(s) => match &mut self.noise {
                Some(n) => {
                    let added = n.at(s.step);
                    self.estimator.update_with(s, Some(&added))
                }
                None => self.estimator.update(s),
            },
            None => Estimate { step, ..*self.estimator.last() },
        }
    }
}
