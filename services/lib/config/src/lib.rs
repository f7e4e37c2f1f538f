//! The antiskid configuration: TOML schema, the embedded paper default, and validation.
//!
//! Every key is documented in `config/default.toml`, which is the paper's setup and is compiled
//! into the binary ([`DEFAULT_TOML`]). A user file only needs the keys it changes: every missing
//! key takes the value of the default (a test checks that `default.toml` and [`Config::default`]
//! agree). Unknown keys and wrong types are rejected by the parser with the line, the key and
//! the expected type; [`Config::validate`] then checks every value against its rule and reports
//! the first violation as a [`ConfigError`] naming the key, the value and the rule.
#![forbid(unsafe_code)]

use antiskid_estimator::EstimatorConfig;
use antiskid_identifier::IdentifierConfig;
use antiskid_model::runway::{Segment, SegmentEnd};
use antiskid_model::{AircraftParams, BrakeParams, IntegratorSettings, Pacejka, Runway, Surface};
use antiskid_nmpc::nmpc::NmpcConfig;
use antiskid_nmpc::pbm::PbmConfig;
use antiskid_plant::PlantSetup;
use antiskid_plant::sensors::NoiseConfig;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::fmt;

/// The paper's setup, as shipped in `config/default.toml`.
pub const DEFAULT_TOML: &str = include_str!("../../../../config/default.toml");

/// Names of the built-in surfaces, in their index order.
pub const BUILTIN_SURFACES: [&str; 3] = ["dry", "wet", "ice"];

/// A configuration value that breaks its rule.
#[derive(Clone, Debug, PartialEq)]
pub enum ConfigError {
    /// The file is not valid TOML or does not match the schema (unknown key, wrong type).
    Parse { message: String },
    /// A value is out of its allowed range.
    Invalid { key: String, value: String, rule: String },
}

impl ConfigError {
    fn invalid(key: impl Into<String>, value: impl fmt::Display, rule: impl Into<String>) -> Self {
        Self::Invalid { key: key.into(), value: value.to_string(), rule: rule.into() }
    }
}

impl fmt::Display for ConfigError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Parse { message } => write!(f, "{}", message.trim_end()),
            Self::Invalid { key, value, rule } => write!(f, "key `{key}` = {value}: {rule}"),
        }
    }
}

impl std::error::Error for ConfigError {}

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

/// One runway segment.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SegmentConfig {
    pub surface: String,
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
    fn time(surface: &str, end_s: Option<f64>) -> Self {
        Self { surface: surface.into(), start_s: None, start_m: None, end_s, end_m: None }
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
                SegmentConfig::time("dry", Some(5.0)),
                SegmentConfig::time("wet", Some(10.0)),
                SegmentConfig::time("ice", None),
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
    /// One torque for the whole stop: the "no anti-skid" case.
    Constant,
}

impl ControllerName {
    pub const ALL: [ControllerName; 5] = [Self::MsdNmpc, Self::SlipNmpc, Self::MsdPbm, Self::Oracle, Self::Constant];

    pub fn as_str(&self) -> &'static str {
        match self {
            Self::MsdNmpc => "msd-nmpc",
            Self::SlipNmpc => "slip-nmpc",
            Self::MsdPbm => "msd-pbm",
            Self::Oracle => "oracle",
            Self::Constant => "constant",
        }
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
    /// SCHED_FIFO priority 1–99; 0 keeps the default scheduler.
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
    const fn with_deadline(deadline_ms: f64) -> Self {
        Self {
            deadline_ms,
            fifo_priority: 0,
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
        Self::with_deadline(1.0)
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
            plant: StageConfig::with_deadline(4.0),
            estimator: StageConfig::with_deadline(0.5),
            identifier: StageConfig::with_deadline(1.0),
            nmpc: StageConfig::with_deadline(3.0),
            heartbeat_period_steps: 20,
            heartbeat_timeout_ms: 500.0,
            fallback_after_periods: 2,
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
        }
    }
}

fn positive(key: &str, v: f64) -> Result<(), ConfigError> {
    if v.is_finite() && v > 0.0 { Ok(()) } else { Err(ConfigError::invalid(key, v, "must be finite and > 0")) }
}

fn non_negative(key: &str, v: f64) -> Result<(), ConfigError> {
    if v.is_finite() && v >= 0.0 { Ok(()) } else { Err(ConfigError::invalid(key, v, "must be finite and >= 0")) }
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
                surface: surfaces.iter().position(|x| x.name == s.surface).expect("validated surface name"),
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

    /// Check every value against its rule.
    pub fn validate(&self) -> Result<(), ConfigError> {
        let a = &self.aircraft;
        for (key, v) in [
            ("aircraft.mass_kg", a.mass_kg),
            ("aircraft.cg_height_m", a.cg_height_m),
            ("aircraft.cg_to_nose_axle_m", a.cg_to_nose_axle_m),
            ("aircraft.cg_to_main_axle_m", a.cg_to_main_axle_m),
            ("aircraft.wheel_radius_m", a.wheel_radius_m),
            ("aircraft.wheel_inertia_kgm2", a.wheel_inertia_kgm2),
            ("aircraft.gravity_mps2", a.gravity_mps2),
        ] {
            positive(key, v)?;
        }
        non_negative("aircraft.drag_coeff", a.drag_coeff)?;
        non_negative("aircraft.lift_coeff", a.lift_coeff)?;
        non_negative("aircraft.residual_thrust_n", a.residual_thrust_n)?;
        if !(a.mu_front.is_finite() && (0.0..0.5).contains(&a.mu_front)) {
            return Err(ConfigError::invalid("aircraft.mu_front", a.mu_front, "must be in [0, 0.5)"));
        }
        if a.cg_to_nose_axle_m - a.mu_front * a.cg_height_m <= 0.0 {
            return Err(ConfigError::invalid(
                "aircraft.cg_to_nose_axle_m",
                a.cg_to_nose_axle_m,
                "must exceed mu_front × cg_height_m, or the main gear carries no load",
            ));
        }

        let b = &self.brake;
        positive("brake.max_torque_nm", b.max_torque_nm)?;
        non_negative("brake.actuator_time_constant_s", b.actuator_time_constant_s)?;

        let s = &self.simulation;
        positive("simulation.control_period_s", s.control_period_s)?;
        if s.control_period_s > 0.1 {
            return Err(ConfigError::invalid("simulation.control_period_s", s.control_period_s, "must be <= 0.1 s"));
        }
        positive("simulation.stop_speed_mps", s.stop_speed_mps)?;
        positive("simulation.initial_speed_mps", s.initial_speed_mps)?;
        if s.initial_speed_mps <= s.stop_speed_mps {
            return Err(ConfigError::invalid(
                "simulation.initial_speed_mps",
                s.initial_speed_mps,
                format!("must be greater than simulation.stop_speed_mps ({})", s.stop_speed_mps),
            ));
        }
        let lift = a.lift_coeff * s.initial_speed_mps * s.initial_speed_mps;
        if lift >= a.mass_kg * a.gravity_mps2 {
            return Err(ConfigError::invalid(
                "simulation.initial_speed_mps",
                s.initial_speed_mps,
                "lift_coeff × v0² must stay below the weight (the aircraft would be flying)",
            ));
        }
        positive("simulation.max_time_s", s.max_time_s)?;
        let i = &s.integrator;
        positive("simulation.integrator.max_substep_s", i.max_substep_s)?;
        if i.max_substep_s > s.control_period_s {
            return Err(ConfigError::invalid(
                "simulation.integrator.max_substep_s",
                i.max_substep_s,
                "must be <= simulation.control_period_s",
            ));
        }
        positive("simulation.integrator.min_substep_s", i.min_substep_s)?;
        if i.min_substep_s > i.max_substep_s {
            return Err(ConfigError::invalid(
                "simulation.integrator.min_substep_s",
                i.min_substep_s,
                "must be <= simulation.integrator.max_substep_s",
            ));
        }
        if !(i.unstable_resolution.is_finite() && i.unstable_resolution > 0.0 && i.unstable_resolution <= 1.0) {
            return Err(ConfigError::invalid(
                "simulation.integrator.unstable_resolution",
                i.unstable_resolution,
                "must be in (0, 1]",
            ));
        }

        for (name, c) in &self.surfaces {
            if BUILTIN_SURFACES.contains(&name.as_str()) {
                return Err(ConfigError::invalid(
                    format!("surfaces.{name}"),
                    name,
                    "is a built-in surface name (dry, wet, ice); give the custom surface another name",
                ));
            }
            if let Err(e) = Pacejka::new(c.theta1, c.theta2, c.theta3) {
                let (coef, value) = match &e {
                    antiskid_model::tyre::PacejkaError::NotPositive { coefficient, value } => (*coefficient, *value),
                    antiskid_model::tyre::PacejkaError::NoPeak { theta2 } => ("theta2", *theta2),
                    antiskid_model::tyre::PacejkaError::PeakBeyondLock { .. } => ("theta3", c.theta3),
                };
                let rule = match &e {
                    antiskid_model::tyre::PacejkaError::NotPositive { .. } => "must be finite and > 0".to_string(),
                    other => other.to_string(),
                };
                return Err(ConfigError::invalid(format!("surfaces.{name}.{coef}"), value, rule));
            }
        }

        self.validate_runway()?;

        let n = &self.sensors.noise;
        let nyquist = 0.5 / s.control_period_s;
        for (key, v) in [
            ("sensors.noise.wheel_speed_sigma_radps", n.wheel_speed_sigma_radps),
            ("sensors.noise.ground_speed_sigma_rel", n.ground_speed_sigma_rel),
            ("sensors.noise.spike_rate_hz", n.spike_rate_hz),
            ("sensors.noise.spike_amplitude_rel", n.spike_amplitude_rel),
            ("sensors.noise.spike_duration_s", n.spike_duration_s),
        ] {
            non_negative(key, v)?;
        }
        for (key, v) in [
            ("sensors.noise.wheel_speed_bandwidth_hz", n.wheel_speed_bandwidth_hz),
            ("sensors.noise.ground_speed_bandwidth_hz", n.ground_speed_bandwidth_hz),
        ] {
            positive(key, v)?;
            if v > nyquist {
                return Err(ConfigError::invalid(
                    key,
                    v,
                    format!("must not exceed the Nyquist frequency 1/(2 × control_period_s) = {nyquist} Hz"),
                ));
            }
        }
        if n.spike_rate_hz * s.control_period_s > 1.0 {
            return Err(ConfigError::invalid(
                "sensors.noise.spike_rate_hz",
                n.spike_rate_hz,
                "must be <= 1 / control_period_s (at most one spike per sample)",
            ));
        }

        self.validate_stages()?;
        self.validate_services()?;

        let known = self.surfaces();
        if !known.iter().any(|x| x.name == self.controller.constant.surface) {
            return Err(ConfigError::invalid(
                "controller.constant.surface",
                format!("\"{}\"", self.controller.constant.surface),
                format!("must be a known surface ({})", surface_list(&known)),
            ));
        }
        Ok(())
    }

    fn validate_stages(&self) -> Result<(), ConfigError> {
        let dt = self.simulation.control_period_s;
        let e = &self.estimator;
        non_negative("estimator.decel_filter_hz", e.decel_filter_hz)?;
        if e.decel_filter_hz > 0.5 / dt {
            return Err(ConfigError::invalid(
                "estimator.decel_filter_hz",
                e.decel_filter_hz,
                "must not exceed the Nyquist frequency 1/(2 × control_period_s)",
            ));
        }
        non_negative("estimator.slope_min_dslip", e.slope_min_dslip)?;
        positive("estimator.min_speed_mps", e.min_speed_mps)?;
        if !(e.speed_observer_gain.is_finite() && e.speed_observer_gain > 0.0 && e.speed_observer_gain <= 1.0) {
            return Err(ConfigError::invalid(
                "estimator.speed_observer_gain",
                e.speed_observer_gain,
                "must be in (0, 1]",
            ));
        }
        positive("estimator.speed_gate_rel", e.speed_gate_rel)?;

        let i = &self.identifier;
        positive("identifier.window_s", i.window_s)?;
        if i.window_s < dt {
            return Err(ConfigError::invalid("identifier.window_s", i.window_s, "must be at least one control period"));
        }
        non_negative("identifier.min_separation", i.min_separation)?;
        positive("identifier.slope_scale", i.slope_scale)?;
        positive("identifier.slope_clip", i.slope_clip)?;
        if !(i.min_fresh_share.is_finite() && (0.0..=1.0).contains(&i.min_fresh_share)) {
            return Err(ConfigError::invalid("identifier.min_fresh_share", i.min_fresh_share, "must be in [0, 1]"));
        }
        let known = self.surfaces();
        if !known.iter().any(|x| x.name == i.initial_surface) {
            return Err(ConfigError::invalid(
                "identifier.initial_surface",
                format!("\"{}\"", i.initial_surface),
                format!("must be a known surface ({})", surface_list(&known)),
            ));
        }
        if known.len() > 250 {
            return Err(ConfigError::invalid("surfaces", known.len(), "at most 250 surfaces"));
        }

        let c = &self.controller;
        if !(c.alpha.is_finite() && (0.0..=1.0).contains(&c.alpha)) {
            return Err(ConfigError::invalid("controller.alpha", c.alpha, "must be in [0, 1]"));
        }
        let n = &c.nmpc;
        let max_h = antiskid_nmpc::prediction::MAX_HORIZON;
        if n.nc < 1 || n.nc > max_h {
            return Err(ConfigError::invalid("controller.nmpc.nc", n.nc, format!("must be in 1..={max_h}")));
        }
        if n.np < n.nc || n.np > max_h {
            return Err(ConfigError::invalid(
                "controller.nmpc.np",
                n.np,
                format!("must be >= controller.nmpc.nc ({}) and <= {max_h}", n.nc),
            ));
        }
        positive("controller.nmpc.s", n.s)?;
        non_negative("controller.nmpc.p", n.p)?;
        non_negative("controller.nmpc.kappa", n.kappa)?;
        positive("controller.nmpc.move_unit_nm", n.move_unit_nm)?;
        positive("controller.nmpc.cost_scale", n.cost_scale)?;
        positive("controller.nmpc.sqp_tolerance_nm", n.sqp_tolerance_nm)?;
        if !(n.slip_max.is_finite() && n.slip_max > 0.0 && n.slip_max < 1.0) {
            return Err(ConfigError::invalid("controller.nmpc.slip_max", n.slip_max, "must be in (0, 1)"));
        }
        if !(n.reference_slip_ratio.is_finite() && n.reference_slip_ratio > 0.0 && n.reference_slip_ratio <= 1.0) {
            return Err(ConfigError::invalid(
                "controller.nmpc.reference_slip_ratio",
                n.reference_slip_ratio,
                "must be in (0, 1]",
            ));
        }
        if !(n.lock_release_slip.is_finite() && n.lock_release_slip > 0.0 && n.lock_release_slip <= 1.0) {
            return Err(ConfigError::invalid(
                "controller.nmpc.lock_release_slip",
                n.lock_release_slip,
                "must be in (0, 1]",
            ));
        }
        non_negative("controller.nmpc.low_speed_mps", n.low_speed_mps)?;
        if !(n.low_speed_cap_ratio.is_finite() && n.low_speed_cap_ratio > 0.0 && n.low_speed_cap_ratio <= 1.0) {
            return Err(ConfigError::invalid(
                "controller.nmpc.low_speed_cap_ratio",
                n.low_speed_cap_ratio,
                "must be in (0, 1]",
            ));
        }
        if n.line_search_steps > 30 {
            return Err(ConfigError::invalid(
                "controller.nmpc.line_search_steps",
                n.line_search_steps,
                "must be <= 30",
            ));
        }
        if n.sqp_max_iterations < 1 {
            return Err(ConfigError::invalid(
                "controller.nmpc.sqp_max_iterations",
                n.sqp_max_iterations,
                "must be >= 1",
            ));
        }
        if n.prediction_substeps < 1 || n.prediction_substeps > 1000 {
            return Err(ConfigError::invalid(
                "controller.nmpc.prediction_substeps",
                n.prediction_substeps,
                "must be in 1..=1000",
            ));
        }
        let b = &c.pbm;
        for (key, v) in [
            ("controller.pbm.kp", b.kp),
            ("controller.pbm.kd", b.kd),
            ("controller.pbm.ki", b.ki),
            ("controller.pbm.k1", b.k1),
            ("controller.pbm.k2", b.k2),
            ("controller.pbm.initial_torque_nm", b.initial_torque_nm),
            ("controller.pbm.pd_speed_mps", b.pd_speed_mps),
        ] {
            non_negative(key, v)?;
        }
        if !(b.threshold_low.is_finite() && b.threshold_high.is_finite() && b.threshold_low < b.threshold_high) {
            return Err(ConfigError::invalid(
                "controller.pbm.threshold_high",
                b.threshold_high,
                format!("must be finite and greater than controller.pbm.threshold_low ({})", b.threshold_low),
            ));
        }
        if !(b.alpha.is_finite() && (0.0..=1.0).contains(&b.alpha)) {
            return Err(ConfigError::invalid("controller.pbm.alpha", b.alpha, "must be in [0, 1]"));
        }
        if b.initial_torque_nm > self.brake.max_torque_nm {
            return Err(ConfigError::invalid(
                "controller.pbm.initial_torque_nm",
                b.initial_torque_nm,
                "must be <= brake.max_torque_nm",
            ));
        }
        Ok(())
    }

    fn validate_services(&self) -> Result<(), ConfigError> {
        let sv = &self.services;
        let period_ms = self.simulation.control_period_s * 1000.0;
        for (name, st) in
            [("plant", &sv.plant), ("estimator", &sv.estimator), ("identifier", &sv.identifier), ("nmpc", &sv.nmpc)]
        {
            let key = format!("services.{name}.deadline_ms");
            positive(&key, st.deadline_ms)?;
            if st.deadline_ms > period_ms {
                return Err(ConfigError::invalid(
                    key,
                    st.deadline_ms,
                    format!("must not exceed the control period ({period_ms} ms)"),
                ));
            }
            if st.fifo_priority > 99 {
                return Err(ConfigError::invalid(
                    format!("services.{name}.fifo_priority"),
                    st.fifo_priority,
                    "must be 0 (off) or 1..=99",
                ));
            }
            if st.cpu < -1 {
                return Err(ConfigError::invalid(
                    format!("services.{name}.cpu"),
                    st.cpu,
                    "must be -1 (no pinning) or a CPU number",
                ));
            }
            if st.restart == RestartPolicy::OnFailure && st.max_restarts == 0 {
                return Err(ConfigError::invalid(
                    format!("services.{name}.max_restarts"),
                    st.max_restarts,
                    "must be >= 1 with restart = \"on-failure\" (use restart = \"never\" for no restarts)",
                ));
            }
            positive(&format!("services.{name}.restart_window_s"), st.restart_window_s)?;
            if !(st.restart_delay_ms.is_finite() && st.restart_delay_ms >= 0.0) {
                return Err(ConfigError::invalid(
                    format!("services.{name}.restart_delay_ms"),
                    st.restart_delay_ms,
                    "must be >= 0",
                ));
            }
            if !(st.restart_backoff.is_finite() && st.restart_backoff >= 1.0) {
                return Err(ConfigError::invalid(
                    format!("services.{name}.restart_backoff"),
                    st.restart_backoff,
                    "must be >= 1 (the delay grows per restart)",
                ));
            }
            if st.restart == RestartPolicy::OnFailure {
                let first = st.restart_delay_for(0);
                if first / 1000.0 >= st.restart_window_s {
                    return Err(ConfigError::invalid(
                        format!("services.{name}.restart_delay_ms"),
                        st.restart_delay_ms,
                        format!(
                            "must be shorter than services.{name}.restart_window_s ({} s): no restart could happen within the window",
                            st.restart_window_s
                        ),
                    ));
                }
            }
        }
        positive("services.stall_timeout_ms", sv.stall_timeout_ms)?;
        positive("services.hang_detect_ms", sv.hang_detect_ms)?;
        positive("services.hang_kill_after_ms", sv.hang_kill_after_ms)?;
        if sv.hang_kill_after_ms < sv.hang_detect_ms {
            return Err(ConfigError::invalid(
                "services.hang_kill_after_ms",
                sv.hang_kill_after_ms,
                "must be >= services.hang_detect_ms",
            ));
        }
        if sv.heartbeat_period_steps < 1 {
            return Err(ConfigError::invalid(
                "services.heartbeat_period_steps",
                sv.heartbeat_period_steps,
                "must be >= 1",
            ));
        }
        positive("services.heartbeat_timeout_ms", sv.heartbeat_timeout_ms)?;
        if sv.fallback_after_periods < 1 {
            return Err(ConfigError::invalid(
                "services.fallback_after_periods",
                sv.fallback_after_periods,
                "must be >= 1",
            ));
        }
        Ok(())
    }

    fn validate_runway(&self) -> Result<(), ConfigError> {
        let segs = &self.runway.segments;
        if segs.is_empty() {
            return Err(ConfigError::invalid("runway.segments", "[]", "must list at least one segment"));
        }
        let known = self.surfaces();
        let mut prev_end: Option<(bool, f64)> = None; // (is_time, value)
        let mut last_time = 0.0_f64;
        let mut last_dist = 0.0_f64;
        for (j, seg) in segs.iter().enumerate() {
            let key = |field: &str| format!("runway.segments[{j}].{field}");
            if !known.iter().any(|x| x.name == seg.surface) {
                return Err(ConfigError::invalid(
                    key("surface"),
                    format!("\"{}\"", seg.surface),
                    format!("must be a known surface ({}) or one defined under [surfaces]", surface_list(&known)),
                ));
            }
            let end = match (seg.end_s, seg.end_m) {
                (Some(_), Some(_)) => {
                    return Err(ConfigError::invalid(
                        key("end_m"),
                        seg.end_m.unwrap_or_default(),
                        "give end_s or end_m, not both",
                    ));
                }
                (Some(t), None) => Some((true, t)),
                (None, Some(m)) => Some((false, m)),
                (None, None) => None,
            };
            let last = j + 1 == segs.len();
            match (end, last) {
                (None, false) => {
                    return Err(ConfigError::invalid(
                        key("end_s"),
                        "(none)",
                        "every segment but the last needs an end (end_s or end_m)",
                    ));
                }
                (Some((is_time, v)), true) => {
                    return Err(ConfigError::invalid(
                        key(if is_time { "end_s" } else { "end_m" }),
                        v,
                        "the last segment must have no end, so that the runway covers the whole stop",
                    ));
                }
                _ => {}
            }
            let start = match (seg.start_s, seg.start_m) {
                (Some(_), Some(_)) => {
                    return Err(ConfigError::invalid(
                        key("start_m"),
                        seg.start_m.unwrap_or_default(),
                        "give start_s or start_m, not both",
                    ));
                }
                (Some(t), None) => Some((true, t)),
                (None, Some(m)) => Some((false, m)),
                (None, None) => None,
            };
            if let Some((is_time, v)) = start {
                let field = if is_time { "start_s" } else { "start_m" };
                let expected = match prev_end {
                    None => Some((is_time, 0.0)),
                    Some(pe) if pe.0 == is_time => Some(pe),
                    Some(_) => None, // start in another unit than the previous end: cannot be compared
                };
                match expected {
                    None => {
                        return Err(ConfigError::invalid(
                            key(field),
                            v,
                            "must be given in the same unit as the previous segment's end",
                        ));
                    }
                    Some((_, e)) if !(v.is_finite() && v == e) => {
                        let what = if !v.is_finite() {
                            "must be finite"
                        } else if v < e {
                            "overlaps the previous segment"
                        } else {
                            "leaves a gap after the previous segment"
                        };
                        return Err(ConfigError::invalid(
                            key(field),
                            v,
                            format!(
                                "{what}: it must equal {}",
                                if j == 0 {
                                    "0 (the start of braking)".to_string()
                                } else {
                                    format!("the previous end, {e}")
                                }
                            ),
                        ));
                    }
                    _ => {}
                }
            }
            if let Some((is_time, v)) = end {
                let field = if is_time { "end_s" } else { "end_m" };
                positive(&key(field), v)?;
                let floor = if is_time { &mut last_time } else { &mut last_dist };
                if v <= *floor {
                    return Err(ConfigError::invalid(
                        key(field),
                        v,
                        format!(
                            "segment ends must increase: the previous {} end was {}",
                            if is_time { "time" } else { "distance" },
                            floor
                        ),
                    ));
                }
                *floor = v;
                prev_end = Some((is_time, v));
            }
        }
        Ok(())
    }
}

fn surface_list(s: &[Surface]) -> String {
    s.iter().map(|x| x.name.as_str()).collect::<Vec<_>>().join(", ")
}

#[cfg(test)]
mod tests;
