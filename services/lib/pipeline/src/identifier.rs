//! The runway identifier stage.

use antiskid_config::Config;
use antiskid_identifier::Identifier;
use antiskid_model::WHEELS;
use antiskid_model::signals::{Estimate, RunwayEstimate};

/// The runway verdict over a window of estimates, with the speed-dependent reference refreshed
/// every step.
#[derive(Clone, Debug)]
pub struct IdentifierStage {
    identifier: Identifier,
    /// Ground speed of the last usable estimate (for η_opt).
    v_last: f64,
}

impl IdentifierStage {
    /// Starting from `initial` (the surface under each wheel, indices into the config's
    /// surfaces; a restarted identifier resumes from the last verdict), or from
    /// `identifier.initial_surface`.
    pub fn new(cfg: &Config, initial: Option<[usize; WHEELS]>) -> Self {
        let surfaces = cfg.surfaces();
        let initial =
            initial.filter(|i| i.iter().all(|&s| s < surfaces.len())).unwrap_or([cfg.initial_surface_index(); WHEELS]);
        let alpha = cfg.controller.name.alpha(&cfg.controller);
        let dt = cfg.simulation.control_period_s;
        Self {
            identifier: Identifier::new(cfg.aircraft, cfg.identifier.clone(), surfaces, initial, alpha, dt)
                .with_actuator_lag(cfg.brake.actuator_time_constant_s),
            v_last: cfg.simulation.initial_speed_mps,
        }
    }

    /// The result of step `step`; without a usable estimate the identifier's state stays as it
    /// was (the last verdict holds).
    pub fn update(&mut self, step: u64, estimate: Option<&Estimate>) -> RunwayEstimate {
        if let Some(e) = estimate {
            self.identifier.update(e);
            self.v_last = e.v_mps;
        }
        RunwayEstimate { step, ..self.identifier.reference_at(self.v_last) }
    }
}
