//! The antiskid configuration: TOML schema, the embedded paper default, and validation.
//!
//! Every key is documented in `config/default.toml`, which is the paper's setup and is compiled
//! into the binary ([`DEFAULT_TOML`]). A user file only needs the keys it changes: every missing
//! key takes the value of the default (a test checks that `default.toml` and [`Config::default`]
//! agree). Unknown keys and wrong types are rejected by the parser with the line, the key and
//! the expected type; [`Config::validate`] then checks every value against its rule and reports
//! the first violation as a [`ConfigError`] naming the key, the value and the rule.
#![forbid(unsafe_code)]

mod montecarlo;
mod validate;

pub use montecarlo::MonteCarloConfig;

pub use validate::{MAX_DURATION_MS, MAX_STEPS, MIN_CONTROL_PERIOD_S};

use antiskid_estimator::EstimatorConfig;
use antiskid_identifier::IdentifierConfig;
use antiskid_model::runway::{Segment, SegmentEnd};
use antiskid_model::{AircraftParams, BrakeParams, IntegratorSettings, Pacejka, Runway, Surface, WHEELS};
use antiskid_nmpc::nmpc::NmpcConfig;
use antiskid_nmpc::pbm::PbmConfig;
use antiskid_plant::PlantSetup;
pub use antiskid_plant::sensors::{NoiseConfig, NoiseModel};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::fmt;

/// The paper's setup, as shipped in `config/default.toml`.
pub const DEFAULT_TOML: &str = include_str!("../../../../config/default.toml");

/// Names of the built-in surfaces, in their index order.
pub const BUILTIN_SURFACES: [&str; 3] = ["dry", "wet", "ice"];

/// A configuration value that breaks its rule.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum ConfigError {
    /// The file is not valid TOML or does not match the schema (unknown key, wrong type).
    #[error("{}", message.trim_end())]
    Parse { message: String },
    /// A value is out of its allowed range.
    #[error("key `{key}` = {value}: {rule}")]
    Invalid { key: String, value: String, rule: String },
}

impl ConfigError {
    fn invalid(key: impl Into<String>, value: impl fmt::Display, rule: impl Into<String>) -> Self {
        Self::Invalid { key: key.into(), value: value.to_string(), rule: rule.into() }
    }
}

/// Run-time settings of the simulation.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SimulationConfig {
    pub control_period_s: f64,
    pub initial_speed_mps: f64,
    pub stop_speed_mps: f64,
    pub max_time_s: f64,
    pub integrator: IntegratorSettings,
}

impl Default for SimulationConfig {
    fn default() -> Self {
        Self {
            control_period_s: 0.005,
            initial_speed_mps: 72.0,
            stop_speed_mps: 1.0,
            max_time_s: 600.0,
            integrator: IntegratorSettings::default(),
        }
    }
}

/// A custom surface: three Pacejka coefficients.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SurfaceConfig {
    pub theta1: f64,
    pub theta2: f64,
    pub theta3: f64,
}

/// The surface under each main wheel of a split-μ segment (`wheel_surfaces = { lo = "ice", li =
/// "ice", ri = "dry", ro = "dry" }`); all four must be named.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WheelSurfacesConfig {
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub lo: Option<String>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub li: Option<String>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub ri: Option<String>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub ro: Option<String>,
}

impl WheelSurfacesConfig {
    /// The four names in wheel order (`lo, li, ri, ro`), `None` where one is missing.
    pub fn names(&self) -> [Option<&str>; WHEELS] {
        [&self.lo, &self.li, &self.ri, &self.ro].map(|n| n.as_deref())
    }
}

/// One runway segment: one `surface` under every wheel, or `wheel_surfaces` (split μ).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SegmentConfig {
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub surface: Option<String>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub wheel_surfaces: Option<WheelSurfacesConfig>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub start_s: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub start_m: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub end_s: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub end_m: Option<f64>,
}

impl SegmentConfig {
    /// One surface under every wheel, ending at `end_s` seconds (`None`: the last segment).
    pub fn uniform(surface: &str, end_s: Option<f64>) -> Self {
        Self { surface: Some(surface.into()), wheel_surfaces: None, start_s: None, start_m: None, end_s, end_m: None }
    }

    /// The surface name under each wheel (`None` where the segment names none).
    pub fn wheel_names(&self) -> [Option<&str>; WHEELS] {
        match (&self.surface, &self.wheel_surfaces) {
            (Some(s), _) => [Some(s.as_str()); WHEELS],
            (None, Some(w)) => w.names(),
            (None, None) => [None; WHEELS],
        }
    }
}

/// The runway.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RunwayConfig {
    pub segments: Vec<SegmentConfig>,
}

impl Default for RunwayConfig {
    fn default() -> Self {
        Self {
            segments: vec![
                SegmentConfig::uniform("dry", Some(5.0)),
                SegmentConfig::uniform("wet", Some(10.0)),
                SegmentConfig::uniform("ice", None),
            ],
        }
    }
}

/// Sensor settings.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SensorsConfig {
    pub noise: NoiseConfig,
}

/// The controllers `simulate` can run.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Hash)]
#[serde(rename_all = "kebab-case")]
pub enum ControllerName {
    /// The paper's controller: NMPC on the mixed slip–deceleration variable.
    MsdNmpc,
    /// The same NMPC on slip alone (α = 1).
    SlipNmpc,
    /// PD plus pressure-bias modulation on the MSD variable, eq. (19).
    MsdPbm,
    /// Knows the true state and surface: puts every wheel on the optimal slip at the next sample.
    Oracle,
    /// The oracle with the surface learnt one control period late: the achievable reference.
    OracleCausal,
    /// One torque for the whole stop: the "no anti-skid" case.
    Constant,
}

impl ControllerName {
    pub const ALL: [ControllerName; 6] =
        [Self::MsdNmpc, Self::SlipNmpc, Self::MsdPbm, Self::Oracle, Self::OracleCausal, Self::Constant];

    pub fn as_str(&self) -> &'static str {
        match self {
            Self::MsdNmpc => "msd-nmpc",
            Self::SlipNmpc => "slip-nmpc",
            Self::MsdPbm => "msd-pbm",
            Self::Oracle => "oracle",
            Self::OracleCausal => "oracle-causal",
            Self::Constant => "constant",
        }
    }

    /// A reference of the problem (told the truth, or braking without anti-skid), not a
    /// controller a brake unit would run: the monitor lane does not watch it (`services.monitor`).
    pub fn is_reference(&self) -> bool {
        matches!(self, Self::Oracle | Self::OracleCausal | Self::Constant)
    }

    /// The MSD weight this controller uses under `cfg`: `controller.alpha` for msd-nmpc,
    /// 1 for slip-nmpc, `controller.pbm.alpha` for msd-pbm (oracle and constant use none; their
    /// estimates are reported with `controller.alpha`).
    pub fn alpha(&self, cfg: &ControllerConfig) -> f64 {
        match self {
            Self::SlipNmpc => 1.0,
            Self::MsdPbm => cfg.pbm.alpha,
            _ => cfg.alpha,
        }
    }

    pub fn parse(name: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|c| c.as_str() == name)
    }
}

/// Settings of the constant-torque controller.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ConstantConfig {
    /// The surface whose optimal slip the torque holds at the start of braking.
    pub surface: String,
}

impl Default for ConstantConfig {
    fn default() -> Self {
        Self { surface: "dry".into() }
    }
}

/// Controller selection and settings.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ControllerConfig {
    pub name: ControllerName,
    /// MSD weight α of ε = α λ + (1 − α) η (slip-nmpc always uses 1).
    pub alpha: f64,
    /// Tell the controller the true surface instead of the identifier's result.
    pub ideal_identification: bool,
    pub nmpc: NmpcConfig,
    pub pbm: PbmConfig,
    pub constant: ConstantConfig,
}

impl Default for ControllerConfig {
    fn default() -> Self {
        Self {
            name: ControllerName::MsdNmpc,
            alpha: 0.75,
            ideal_identification: false,
            nmpc: NmpcConfig::default(),
            pbm: PbmConfig::default(),
            constant: ConstantConfig::default(),
        }
    }
}

/// One stage process's deadline and real-time settings.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct StageConfig {
    /// Budget from the sensor timestamp of the step to this stage's publish (ms); for the plant
    /// the end-to-end budget (sensor published → torque received).
    pub deadline_ms: f64,
    /// SCHED_FIFO priority 1–99 in realtime mode (lockstep has no deadlines and keeps the
    /// default scheduler); 0 keeps the default scheduler.
    pub fifo_priority: u32,
    /// CPU to pin the process to; -1 = no pinning.
    pub cpu: i32,
    /// Lock the process's memory (mlockall).
    pub lock_memory: bool,
    /// What the supervisor does when the stage dies (or hangs past `services.hang_kill_after_ms`).
    pub restart: RestartPolicy,
    /// At most this many restarts within `restart_window_s`; then the policy is exhausted
    /// (estimator, identifier, NMPC: the brake unit's fallback law finishes the stop; plant:
    /// the run fails).
    pub max_restarts: u32,
    /// The window of `max_restarts` (seconds of wall time).
    pub restart_window_s: f64,
    /// Delay before the first restart (ms); each further restart within the window waits
    /// `restart_backoff` times longer (as Erlang/OTP supervisors and dora do).
    pub restart_delay_ms: f64,
    pub restart_backoff: f64,
}

/// The law the brake unit brakes with when fresh commands stop coming (`services.fallback_law`).
/// It runs on the brake unit's own estimator and identifier, in the plant's process.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum FallbackLaw {
    /// The MSD-NMPC of `[controller.nmpc]` (MSD weight `controller.alpha`): on the stress
    /// suite's runways, taking over at the first step, around surface changes and at random
    /// moments, no wheel locks more often than under the undisturbed controller (a test).
    MsdNmpc,
    /// The tuned MSD-PBM of `[controller.pbm]`, the paper's baseline: cheaper, but it locks on
    /// sudden grip drops at speed, patchy runways and valve lag (the same test, measured).
    MsdPbm,
}

/// A stage's restart policy.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum RestartPolicy {
    /// Restart the stage when it dies or is killed after a hang.
    OnFailure,
    /// Never restart: a dead estimator, identifier or NMPC leaves the stop to the fallback law;
    /// a dead plant ends the run.
    Never,
}

impl StageConfig {
    const fn with_deadline(deadline_ms: f64, fifo_priority: u32) -> Self {
        Self {
            deadline_ms,
            fifo_priority,
            cpu: -1,
            lock_memory: false,
            restart: RestartPolicy::OnFailure,
            max_restarts: 3,
            restart_window_s: 10.0,
            restart_delay_ms: 10.0,
            restart_backoff: 2.0,
        }
    }

    /// The delay before restart number `n` (0 = the first) within the window (ms).
    pub fn restart_delay_for(&self, n: u32) -> f64 {
        self.restart_delay_ms * self.restart_backoff.powi(n as i32)
    }
}

impl Default for StageConfig {
    fn default() -> Self {
        Self::with_deadline(1.0, 0)
    }
}

/// The multi-process system (`antiskid run`).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ServicesConfig {
    pub plant: StageConfig,
    pub estimator: StageConfig,
    pub identifier: StageConfig,
    pub nmpc: StageConfig,
    /// Steps between two heartbeats of a stage.
    pub heartbeat_period_steps: u32,
    /// The supervisor reports a stage that sent no heartbeat for this long (ms).
    pub heartbeat_timeout_ms: f64,
    /// The brake unit switches to its local fallback law after this many periods in a row
    /// without a fresh torque command.
    pub fallback_after_periods: u32,
    /// The brake unit's local law.
    pub fallback_law: FallbackLaw,
    /// The brake unit's monitor lane: a fresh command of the controller that would drive a wheel
    /// deep past the friction peak (on the unit's own estimate) or lies outside the actuator's
    /// range is not applied. It watches the controllers a brake unit runs (msd-nmpc, slip-nmpc,
    /// msd-pbm); the reference controllers (oracle, oracle-causal, constant) are bounds of the
    /// problem and are applied as they are.
    pub monitor: bool,
    /// Realtime: every stage with a `fifo_priority` must get SCHED_FIFO at it; where this
    /// machine does not permit it the run ends with exit 2 before anything starts (otherwise
    /// it runs on the default scheduler with a warning). Lockstep has no deadlines and ignores it.
    pub require_realtime: bool,
    /// Lockstep: a step whose torque has not come after this long (wall ms) is looked into:
    /// the stage whose output is missing is declared hung (or dead, if it has exited).
    pub stall_timeout_ms: f64,
    /// Realtime: a stage whose output has lagged its newest input for longer than this (ms)
    /// is declared hung.
    pub hang_detect_ms: f64,
    /// A hung stage that has not continued after this long (ms of simulated time; wall time for
    /// the plant, whose hang stops simulated time) is killed, then restarted by its policy.
    pub hang_kill_after_ms: f64,
}

impl Default for ServicesConfig {
    fn default() -> Self {
        Self {
            plant: StageConfig::with_deadline(4.0, 80),
            estimator: StageConfig::with_deadline(0.5, 70),
            identifier: StageConfig::with_deadline(1.0, 70),
            nmpc: StageConfig::with_deadline(3.0, 70),
            heartbeat_period_steps: 20,
            heartbeat_timeout_ms: 500.0,
            fallback_after_periods: 2,
            fallback_law: FallbackLaw::MsdNmpc,
            monitor: true,
            require_realtime: false,
            stall_timeout_ms: 500.0,
            hang_detect_ms: 50.0,
            hang_kill_after_ms: 1000.0,
        }
    }
}

impl ServicesConfig {
    /// The settings of stage `name` (`plant`, `estimator`, `identifier` or `nmpc`).
    pub fn stage(&self, name: &str) -> StageConfig {
        match name {
            "plant" => self.plant,
            "estimator" => self.estimator,
            "identifier" => self.identifier,
            "nmpc" => self.nmpc,
            other => panic!("no stage named {other}"),
        }
    }
}

/// The whole configuration.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Config {
    /// Scenario name, reported in the summary.
    pub scenario: String,
    pub aircraft: AircraftParams,
    pub brake: BrakeParams,
    pub simulation: SimulationConfig,
    /// Custom surfaces by name, in addition to the built-in `dry`, `wet` and `ice`.
    pub surfaces: BTreeMap<String, SurfaceConfig>,
    pub runway: RunwayConfig,
    pub sensors: SensorsConfig,
    pub estimator: EstimatorConfig,
    pub identifier: IdentifierConfig,
    pub controller: ControllerConfig,
    pub services: ServicesConfig,
    /// The distribution of `antiskid montecarlo` (unused by a single stop).
    pub montecarlo: MonteCarloConfig,
}

impl Default for Config {
    fn default() -> Self {
        Self {
            scenario: "mixed".into(),
            aircraft: AircraftParams::default(),
            brake: BrakeParams::default(),
            simulation: SimulationConfig::default(),
            surfaces: BTreeMap::new(),
            runway: RunwayConfig::default(),
            sensors: SensorsConfig::default(),
            estimator: EstimatorConfig::default(),
            identifier: IdentifierConfig::default(),
            controller: ControllerConfig::default(),
            services: ServicesConfig::default(),
            montecarlo: MonteCarloConfig::default(),
        }
    }
}

impl Config {
    /// Parse a TOML document (missing keys take their defaults) and validate it.
    pub fn from_toml_str(text: &str) -> Result<Self, ConfigError> {
        let cfg: Config = toml::from_str(text).map_err(|e| ConfigError::Parse { message: e.to_string() })?;
        cfg.validate()?;
        Ok(cfg)
    }

    /// The embedded default (the paper's mixed-runway setup).
    pub fn embedded_default() -> Self {
        Self::from_toml_str(DEFAULT_TOML).expect("the embedded default config is valid")
    }

    /// Render as TOML (every key, resolved).
    pub fn to_toml_string(&self) -> String {
        toml::to_string(self).expect("a config always serialises")
    }

    /// The surface table: built-ins first (dry, wet, ice), then custom surfaces by name.
    pub fn surfaces(&self) -> Vec<Surface> {
        let mut out = Surface::paper_set();
        for (name, s) in &self.surfaces {
            out.push(Surface::new(name.clone(), Pacejka { theta1: s.theta1, theta2: s.theta2, theta3: s.theta3 }));
        }
        out
    }

    /// Index of `identifier.initial_surface` in [`Config::surfaces`] (validated to exist).
    pub fn initial_surface_index(&self) -> usize {
        self.surfaces()
            .iter()
            .position(|s| s.name == self.identifier.initial_surface)
            .expect("validated initial surface")
    }

    /// The runway (call after [`Config::validate`]).
    pub fn runway(&self) -> Runway {
        let surfaces = self.surfaces();
        let segments = self
            .runway
            .segments
            .iter()
            .map(|s| Segment {
                surfaces: s.wheel_names().map(|name| {
                    surfaces.iter().position(|x| Some(x.name.as_str()) == name).expect("validated surface name")
                }),
                end: match (s.end_s, s.end_m) {
                    (Some(t), _) => Some(SegmentEnd::Time(t)),
                    (None, Some(m)) => Some(SegmentEnd::Distance(m)),
                    (None, None) => None,
                },
            })
            .collect();
        Runway { surfaces, segments }
    }

    /// Everything the plant needs.
    pub fn plant_setup(&self) -> PlantSetup {
        PlantSetup {
            aircraft: self.aircraft,
            brake: self.brake,
            integrator: self.simulation.integrator,
            runway: self.runway(),
            control_period_s: self.simulation.control_period_s,
            initial_speed_mps: self.simulation.initial_speed_mps,
        }
    }
}

pub(crate) fn surface_list(s: &[Surface]) -> String {
    s.iter().map(|x| x.name.as_str()).collect::<Vec<_>>().join(", ")
}

#[cfg(test)]
mod tests;
