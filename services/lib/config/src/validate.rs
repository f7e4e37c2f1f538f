//! [`Config::validate`]: every value against its rule, one function per section. Each check is
//! written so that NaN fails it (`x.is_finite() && x > 0.0`, never `!(x <= 0.0)` alone), and the
//! first violation is reported as a [`ConfigError`] naming the key, the value and the rule.

use crate::{BUILTIN_SURFACES, Config, ConfigError, RestartPolicy, StageConfig, surface_list};
use antiskid_model::tyre::PacejkaError;
use antiskid_model::{Pacejka, WHEEL_NAMES};

type Check = Result<(), ConfigError>;

/// The longest duration a `services` timer may have (ms): an hour.
pub const MAX_DURATION_MS: f64 = 3_600_000.0;
/// The shortest control period (s) and the most steps a stop may take: a trace is kept in memory
/// (about 1 kB a row), and one period must leave the processes time to run.
pub const MIN_CONTROL_PERIOD_S: f64 = 1e-4;
pub const MAX_STEPS: f64 = 1e6;

/// A duration in ms, `(0, MAX_DURATION_MS]`.
fn duration_ms(key: &str, v: f64) -> Check {
    positive(key, v)?;
    require(v <= MAX_DURATION_MS, key, v, format!("must be <= {MAX_DURATION_MS} ms (an hour)"))
}

fn positive(key: &str, v: f64) -> Check {
    if v.is_finite() && v > 0.0 { Ok(()) } else { Err(ConfigError::invalid(key, v, "must be finite and > 0")) }
}

fn non_negative(key: &str, v: f64) -> Check {
    if v.is_finite() && v >= 0.0 { Ok(()) } else { Err(ConfigError::invalid(key, v, "must be finite and >= 0")) }
}

/// `v` in `(0, 1]`.
fn fraction(key: &str, v: f64) -> Check {
    if v.is_finite() && v > 0.0 && v <= 1.0 { Ok(()) } else { Err(ConfigError::invalid(key, v, "must be in (0, 1]")) }
}

/// `v` in `[0, 1]`.
fn weight(key: &str, v: f64) -> Check {
    if v.is_finite() && (0.0..=1.0).contains(&v) {
        Ok(())
    } else {
        Err(ConfigError::invalid(key, v, "must be in [0, 1]"))
    }
}

/// `rule` must hold, else `key` = `value` breaks it.
fn require(ok: bool, key: impl Into<String>, value: impl std::fmt::Display, rule: impl Into<String>) -> Check {
    if ok { Ok(()) } else { Err(ConfigError::invalid(key, value, rule)) }
}

impl Config {
    /// Check every value against its rule.
    pub fn validate(&self) -> Result<(), ConfigError> {
        self.validate_aircraft()?;
        positive("brake.max_torque_nm", self.brake.max_torque_nm)?;
        require(
            self.brake.max_torque_nm <= 1e6,
            "brake.max_torque_nm",
            self.brake.max_torque_nm,
            "must be <= 1e6 N·m (the paper's 138 000 is already several times what one wheel's brake gives)",
        )?;
        non_negative("brake.actuator_time_constant_s", self.brake.actuator_time_constant_s)?;
        require(
            self.brake.actuator_time_constant_s <= 1.0,
            "brake.actuator_time_constant_s",
            self.brake.actuator_time_constant_s,
            "must be <= 1 s (brake valves respond in tens of milliseconds)",
        )?;
        self.validate_simulation()?;
        self.validate_surfaces()?;
        self.validate_runway()?;
        self.validate_sensors()?;
        self.validate_estimator()?;
        self.validate_identifier()?;
        self.validate_controller()?;
        self.validate_services()?;
        self.validate_montecarlo()?;
        self.validate_plant_is_finite()
    }

    /// Whatever the values, the plant must be able to take its first step: evaluated, not
    /// guessed (a mass of 1e308 makes the weight infinite, and every state NaN).
    fn validate_plant_is_finite(&self) -> Check {
        let setup = self.plant_setup();
        let start = antiskid_model::PlantState::initial(&self.aircraft, self.simulation.initial_speed_mps);
        for torque in [0.0, self.brake.max_torque_nm] {
            let next = setup.predict(&start, &[torque; antiskid_model::WHEELS]);
            let finite = next.as_ref().is_ok_and(|n| n.v.is_finite() && n.omega.iter().all(|w| w.is_finite()));
            if !finite {
                let why = next.err().map_or("a non-finite state".to_string(), |e| e.to_string());
                return Err(ConfigError::invalid(
                    "aircraft",
                    format!(
                        "mass_kg = {}, simulation.initial_speed_mps = {}",
                        self.aircraft.mass_kg, self.simulation.initial_speed_mps
                    ),
                    format!("the plant cannot take its first step with these values ({why})"),
                ));
            }
        }
        Ok(())
    }

    fn validate_aircraft(&self) -> Check {
        let a = &self.aircraft;
        // ranges from physics: what an aircraft on a runway can have (each with its reason)
        for (key, v, lo, hi, why) in [
            (
                "aircraft.mass_kg",
                a.mass_kg,
                100.0,
                1e6,
                "kg: a light aircraft to above the heaviest built (An-225, 640 t)",
            ),
            ("aircraft.cg_height_m", a.cg_height_m, 0.1, 15.0, "m: the c.g. of an aircraft on its gear"),
            ("aircraft.cg_to_nose_axle_m", a.cg_to_nose_axle_m, 0.1, 60.0, "m: wheelbases reach about 35 m"),
            ("aircraft.cg_to_main_axle_m", a.cg_to_main_axle_m, 0.01, 60.0, "m: wheelbases reach about 35 m"),
            ("aircraft.wheel_radius_m", a.wheel_radius_m, 0.05, 1.5, "m: aircraft tyres are 0.3 to 2.3 m across"),
            ("aircraft.wheel_inertia_kgm2", a.wheel_inertia_kgm2, 1e-3, 1e3, "kg m²: a wheel with its brake"),
            (
                "aircraft.gravity_mps2",
                a.gravity_mps2,
                9.7,
                9.9,
                "m/s²: the Earth's surface gravity, 9.78 at the equator to 9.83 at the poles",
            ),
            ("aircraft.main_gear_track_m", a.main_gear_track_m, 0.5, 30.0, "m: main-gear tracks reach about 12 m"),
            ("aircraft.main_wheel_spacing_m", a.main_wheel_spacing_m, 0.05, 30.0, "m: between two wheels of one gear"),
        ] {
            positive(key, v)?;
            require((lo..=hi).contains(&v), key, v, format!("must be in [{lo}, {hi}] {why}"))?;
        }
        non_negative("aircraft.drag_coeff", a.drag_coeff)?;
        non_negative("aircraft.lift_coeff", a.lift_coeff)?;
        non_negative("aircraft.residual_thrust_n", a.residual_thrust_n)?;
        require(
            a.residual_thrust_n < 0.2 * a.mass_kg * a.gravity_mps2,
            "aircraft.residual_thrust_n",
            a.residual_thrust_n,
            "must be below 0.2 × the weight: idle thrust is a few percent of it, and more than ice can brake would never stop",
        )?;
        require(
            a.mu_front.is_finite() && (0.0..0.5).contains(&a.mu_front),
            "aircraft.mu_front",
            a.mu_front,
            "must be in [0, 0.5)",
        )?;
        require(
            a.cg_to_nose_axle_m - a.mu_front * a.cg_height_m > 0.0,
            "aircraft.cg_to_nose_axle_m",
            a.cg_to_nose_axle_m,
            "must exceed mu_front × cg_height_m, or the main gear carries no load",
        )?;
        require(
            a.main_wheel_spacing_m < a.main_gear_track_m,
            "aircraft.main_wheel_spacing_m",
            a.main_wheel_spacing_m,
            format!(
                "must be less than aircraft.main_gear_track_m ({} m): the gears' wheels would overlap",
                a.main_gear_track_m
            ),
        )
    }

    fn validate_simulation(&self) -> Check {
        let (s, a) = (&self.simulation, &self.aircraft);
        positive("simulation.control_period_s", s.control_period_s)?;
        require(
            (MIN_CONTROL_PERIOD_S..=0.1).contains(&s.control_period_s),
            "simulation.control_period_s",
            s.control_period_s,
            format!("must be in [{MIN_CONTROL_PERIOD_S}, 0.1] s"),
        )?;
        positive("simulation.stop_speed_mps", s.stop_speed_mps)?;
        positive("simulation.initial_speed_mps", s.initial_speed_mps)?;
        require(
            s.initial_speed_mps > s.stop_speed_mps,
            "simulation.initial_speed_mps",
            s.initial_speed_mps,
            format!("must be greater than simulation.stop_speed_mps ({})", s.stop_speed_mps),
        )?;
        require(
            a.lift_coeff * s.initial_speed_mps * s.initial_speed_mps < a.mass_kg * a.gravity_mps2,
            "simulation.initial_speed_mps",
            s.initial_speed_mps,
            "lift_coeff × v0² must stay below the weight (the aircraft would be flying)",
        )?;
        positive("simulation.max_time_s", s.max_time_s)?;
        require(
            s.max_time_s / s.control_period_s <= MAX_STEPS,
            "simulation.max_time_s",
            s.max_time_s,
            format!("must be <= {MAX_STEPS} control periods ({} s at this period)", MAX_STEPS * s.control_period_s),
        )?;
        let i = &s.integrator;
        positive("simulation.integrator.max_substep_s", i.max_substep_s)?;
        require(
            i.max_substep_s <= s.control_period_s,
            "simulation.integrator.max_substep_s",
            i.max_substep_s,
            "must be <= simulation.control_period_s",
        )?;
        positive("simulation.integrator.min_substep_s", i.min_substep_s)?;
        require(
            i.min_substep_s <= i.max_substep_s,
            "simulation.integrator.min_substep_s",
            i.min_substep_s,
            "must be <= simulation.integrator.max_substep_s",
        )?;
        fraction("simulation.integrator.unstable_resolution", i.unstable_resolution)
    }

    fn validate_surfaces(&self) -> Check {
        for (name, c) in &self.surfaces {
            require(
                !BUILTIN_SURFACES.contains(&name.as_str()),
                format!("surfaces.{name}"),
                name,
                "is a built-in surface name (dry, wet, ice); give the custom surface another name",
            )?;
            if let Err(e) = Pacejka::new(c.theta1, c.theta2, c.theta3) {
                let (coef, value, rule) = match &e {
                    PacejkaError::NotPositive { coefficient, value } => {
                        (*coefficient, *value, "must be finite and > 0".to_string())
                    }
                    PacejkaError::NoPeak { theta2 } => ("theta2", *theta2, e.to_string()),
                    PacejkaError::PeakBeyondLock { .. } => ("theta3", c.theta3, e.to_string()),
                    PacejkaError::NegativeBeforeLock { .. } => ("theta2", c.theta2, e.to_string()),
                };
                return Err(ConfigError::invalid(format!("surfaces.{name}.{coef}"), value, rule));
            }
        }
        let known = self.surfaces();
        require(known.len() <= 250, "surfaces", known.len(), "at most 250 surfaces")
    }

    fn validate_sensors(&self) -> Check {
        let (n, dt) = (&self.sensors.noise, self.simulation.control_period_s);
        for (key, v) in [
            ("sensors.noise.wheel_speed_sigma_radps", n.wheel_speed_sigma_radps),
            ("sensors.noise.ground_speed_sigma_rel", n.ground_speed_sigma_rel),
            ("sensors.noise.spike_rate_hz", n.spike_rate_hz),
            ("sensors.noise.spike_amplitude_rel", n.spike_amplitude_rel),
            ("sensors.noise.spike_duration_s", n.spike_duration_s),
            ("sensors.noise.level", n.level),
            ("sensors.noise.slip_sigma", n.slip_sigma),
            ("sensors.noise.slip_spike_rate_hz", n.slip_spike_rate_hz),
            ("sensors.noise.slip_spike_amplitude", n.slip_spike_amplitude),
            ("sensors.noise.slip_spike_duration_s", n.slip_spike_duration_s),
            ("sensors.noise.decel_sigma", n.decel_sigma),
        ] {
            non_negative(key, v)?;
        }
        require(
            n.slip_bias.is_finite() && n.slip_bias.abs() < 1.0,
            "sensors.noise.slip_bias",
            n.slip_bias,
            "must be in (-1, 1)",
        )?;
        let nyquist = 0.5 / dt;
        for (key, v) in [
            ("sensors.noise.wheel_speed_bandwidth_hz", n.wheel_speed_bandwidth_hz),
            ("sensors.noise.ground_speed_bandwidth_hz", n.ground_speed_bandwidth_hz),
            ("sensors.noise.slip_bandwidth_hz", n.slip_bandwidth_hz),
            ("sensors.noise.decel_bandwidth_hz", n.decel_bandwidth_hz),
        ] {
            positive(key, v)?;
            require(
                v <= nyquist,
                key,
                v,
                format!("must not exceed the Nyquist frequency 1/(2 × control_period_s) = {nyquist} Hz"),
            )?;
        }
        for (key, v) in [
            ("sensors.noise.spike_rate_hz", n.spike_rate_hz),
            ("sensors.noise.slip_spike_rate_hz", n.slip_spike_rate_hz),
        ] {
            require(v * dt <= 1.0, key, v, "must be <= 1 / control_period_s (at most one spike per sample)")?;
        }
        Ok(())
    }

    fn validate_estimator(&self) -> Check {
        let (e, dt) = (&self.estimator, self.simulation.control_period_s);
        non_negative("estimator.decel_filter_hz", e.decel_filter_hz)?;
        require(
            e.decel_filter_hz <= 0.5 / dt,
            "estimator.decel_filter_hz",
            e.decel_filter_hz,
            "must not exceed the Nyquist frequency 1/(2 × control_period_s)",
        )?;
        non_negative("estimator.slope_min_dslip", e.slope_min_dslip)?;
        positive("estimator.min_speed_mps", e.min_speed_mps)?;
        fraction("estimator.speed_observer_gain", e.speed_observer_gain)?;
        positive("estimator.speed_gate_rel", e.speed_gate_rel)
    }

    fn validate_identifier(&self) -> Check {
        let (i, dt) = (&self.identifier, self.simulation.control_period_s);
        positive("identifier.window_s", i.window_s)?;
        require(i.window_s >= dt, "identifier.window_s", i.window_s, "must be at least one control period")?;
        non_negative("identifier.min_separation", i.min_separation)?;
        require(
            i.min_separation <= 0.1,
            "identifier.min_separation",
            i.min_separation,
            "must be <= 0.1, half the smallest gap between the built-in peaks (wet 0.4, ice 0.2): above it the \
             slip-friction plane can never tell wet from ice (0.2 held the wrong verdict and locked the wheels)",
        )?;
        positive("identifier.slope_scale", i.slope_scale)?;
        positive("identifier.slope_clip", i.slope_clip)?;
        weight("identifier.min_fresh_share", i.min_fresh_share)?;
        self.known_surface("identifier.initial_surface", &i.initial_surface)
    }

    fn known_surface(&self, key: &str, name: &str) -> Check {
        let known = self.surfaces();
        require(
            known.iter().any(|x| x.name == name),
            key,
            format!("\"{name}\""),
            format!("must be a known surface ({})", surface_list(&known)),
        )
    }

    fn validate_controller(&self) -> Check {
        let c = &self.controller;
        weight("controller.alpha", c.alpha)?;
        self.validate_nmpc()?;
        let b = &c.pbm;
        for (key, v) in [
            ("controller.pbm.kp", b.kp),
            ("controller.pbm.kd", b.kd),
            ("controller.pbm.ki", b.ki),
            ("controller.pbm.k1", b.k1),
            ("controller.pbm.k2", b.k2),
            ("controller.pbm.initial_torque_nm", b.initial_torque_nm),
            ("controller.pbm.pd_speed_mps", b.pd_speed_mps),
            ("controller.pbm.low_speed_mps", b.low_speed_mps),
        ] {
            non_negative(key, v)?;
        }
        fraction("controller.pbm.low_speed_cap_ratio", b.low_speed_cap_ratio)?;
        require(
            b.threshold_low.is_finite() && b.threshold_high.is_finite() && b.threshold_low < b.threshold_high,
            "controller.pbm.threshold_high",
            b.threshold_high,
            format!("must be finite and greater than controller.pbm.threshold_low ({})", b.threshold_low),
        )?;
        weight("controller.pbm.alpha", b.alpha)?;
        require(
            b.initial_torque_nm <= self.brake.max_torque_nm,
            "controller.pbm.initial_torque_nm",
            b.initial_torque_nm,
            "must be <= brake.max_torque_nm",
        )?;
        self.known_surface("controller.constant.surface", &c.constant.surface)
    }

    fn validate_nmpc(&self) -> Check {
        let n = &self.controller.nmpc;
        let max_h = antiskid_nmpc::prediction::MAX_HORIZON;
        require((1..=max_h).contains(&n.nc), "controller.nmpc.nc", n.nc, format!("must be in 1..={max_h}"))?;
        require(
            n.np >= n.nc && n.np <= max_h,
            "controller.nmpc.np",
            n.np,
            format!("must be >= controller.nmpc.nc ({}) and <= {max_h}", n.nc),
        )?;
        positive("controller.nmpc.s", n.s)?;
        non_negative("controller.nmpc.p", n.p)?;
        non_negative("controller.nmpc.kappa", n.kappa)?;
        positive("controller.nmpc.move_unit_nm", n.move_unit_nm)?;
        positive("controller.nmpc.cost_scale", n.cost_scale)?;
        positive("controller.nmpc.sqp_tolerance_nm", n.sqp_tolerance_nm)?;
        require(
            n.slip_max.is_finite() && n.slip_max > 0.0 && n.slip_max < 1.0,
            "controller.nmpc.slip_max",
            n.slip_max,
            "must be in (0, 1)",
        )?;
        fraction("controller.nmpc.reference_slip_ratio", n.reference_slip_ratio)?;
        fraction("controller.nmpc.lock_release_slip", n.lock_release_slip)?;
        non_negative("controller.nmpc.low_speed_mps", n.low_speed_mps)?;
        non_negative("controller.nmpc.cap_hold_mps", n.cap_hold_mps)?;
        fraction("controller.nmpc.low_speed_cap_ratio", n.low_speed_cap_ratio)?;
        let c = n.capacity_cap_ratio;
        require(
            c == 0.0 || (c.is_finite() && (1.0..=100.0).contains(&c)),
            "controller.nmpc.capacity_cap_ratio",
            c,
            "must be 0 (no cap) or in [1, 100] (a multiple of the identified capacity)",
        )?;
        let g = n.grip_evidence_margin;
        require(
            g.is_finite() && (0.0..=100.0).contains(&g),
            "controller.nmpc.grip_evidence_margin",
            g,
            "must be in [0, 100] (a share over the torque the measured friction carries; 100 = off)",
        )?;
        let f = &n.feedback;
        non_negative("controller.nmpc.feedback.disturbance_sigma", f.disturbance_sigma)?;
        positive("controller.nmpc.feedback.output_sigma", f.output_sigma)?;
        fraction("controller.nmpc.feedback.max_disturbance", f.max_disturbance)?;
        positive("controller.nmpc.feedback.max_rate_per_s", f.max_rate_per_s)?;
        non_negative("controller.nmpc.feedback.kinematic_sigma", f.kinematic_sigma)?;
        positive("controller.nmpc.feedback.slip_sigma", f.slip_sigma)?;
        require(n.line_search_steps <= 30, "controller.nmpc.line_search_steps", n.line_search_steps, "must be <= 30")?;
        require(n.sqp_max_iterations >= 1, "controller.nmpc.sqp_max_iterations", n.sqp_max_iterations, "must be >= 1")?;
        require(
            (1..=1000).contains(&n.prediction_substeps),
            "controller.nmpc.prediction_substeps",
            n.prediction_substeps,
            "must be in 1..=1000",
        )
    }

    fn validate_services(&self) -> Check {
        let sv = &self.services;
        for (name, st) in
            [("plant", &sv.plant), ("estimator", &sv.estimator), ("identifier", &sv.identifier), ("nmpc", &sv.nmpc)]
        {
            self.validate_stage(name, st)?;
        }
        duration_ms("services.stall_timeout_ms", sv.stall_timeout_ms)?;
        duration_ms("services.hang_detect_ms", sv.hang_detect_ms)?;
        duration_ms("services.hang_kill_after_ms", sv.hang_kill_after_ms)?;
        require(
            sv.hang_kill_after_ms >= sv.hang_detect_ms,
            "services.hang_kill_after_ms",
            sv.hang_kill_after_ms,
            "must be >= services.hang_detect_ms",
        )?;
        require(
            sv.heartbeat_period_steps >= 1,
            "services.heartbeat_period_steps",
            sv.heartbeat_period_steps,
            "must be >= 1",
        )?;
        duration_ms("services.heartbeat_timeout_ms", sv.heartbeat_timeout_ms)?;
        require(
            sv.fallback_after_periods >= 1,
            "services.fallback_after_periods",
            sv.fallback_after_periods,
            "must be >= 1",
        )
    }

    fn validate_stage(&self, name: &str, st: &StageConfig) -> Check {
        let key = |field: &str| format!("services.{name}.{field}");
        let period_ms = self.simulation.control_period_s * 1000.0;
        positive(&key("deadline_ms"), st.deadline_ms)?;
        require(
            st.deadline_ms <= period_ms,
            key("deadline_ms"),
            st.deadline_ms,
            format!("must not exceed the control period ({period_ms} ms)"),
        )?;
        require(st.fifo_priority <= 99, key("fifo_priority"), st.fifo_priority, "must be 0 (off) or 1..=99")?;
        require(st.cpu >= -1, key("cpu"), st.cpu, "must be -1 (no pinning) or a CPU number")?;
        let on_failure = st.restart == RestartPolicy::OnFailure;
        require(
            !on_failure || st.max_restarts > 0,
            key("max_restarts"),
            st.max_restarts,
            "must be >= 1 with restart = \"on-failure\" (use restart = \"never\" for no restarts)",
        )?;
        positive(&key("restart_window_s"), st.restart_window_s)?;
        require(
            st.restart_window_s <= MAX_DURATION_MS / 1000.0,
            key("restart_window_s"),
            st.restart_window_s,
            "must be <= 3600 s (an hour)",
        )?;
        require(
            st.restart_delay_ms.is_finite() && (0.0..=MAX_DURATION_MS).contains(&st.restart_delay_ms),
            key("restart_delay_ms"),
            st.restart_delay_ms,
            format!("must be in [0, {MAX_DURATION_MS}] ms"),
        )?;
        require(
            st.restart_backoff.is_finite() && (1.0..=10.0).contains(&st.restart_backoff),
            key("restart_backoff"),
            st.restart_backoff,
            "must be in [1, 10] (the delay grows per restart)",
        )?;
        require(
            st.restart_delay_for(st.max_restarts) <= MAX_DURATION_MS,
            key("restart_backoff"),
            st.restart_backoff,
            format!("the delay before the last restart would exceed {MAX_DURATION_MS} ms (an hour)"),
        )?;
        require(
            !on_failure || st.restart_delay_for(0) / 1000.0 < st.restart_window_s,
            key("restart_delay_ms"),
            st.restart_delay_ms,
            format!(
                "must be shorter than services.{name}.restart_window_s ({} s): no restart could happen within the window",
                st.restart_window_s
            ),
        )
    }

    /// `[montecarlo]`: every range ordered and inside what the config itself accepts, so that
    /// every draw is a valid stop (the draw validates each config it makes as well).
    fn validate_montecarlo(&self) -> Check {
        let m = &self.montecarlo;
        let stop = self.simulation.stop_speed_mps;
        range(
            "montecarlo.speed_mps",
            m.speed_mps,
            (stop, false),
            (150.0, true),
            "m/s: above simulation.stop_speed_mps, at most 150",
        )?;
        let [lo, hi] = m.segments;
        require(
            (1..=16).contains(&lo) && (lo..=16).contains(&hi),
            "montecarlo.segments",
            format!("[{lo}, {hi}]"),
            "must be [lo, hi] with 1 <= lo <= hi <= 16",
        )?;
        for (key, v) in [
            ("montecarlo.distance_share", m.distance_share),
            ("montecarlo.builtin_share", m.builtin_share),
            ("montecarlo.split_share", m.split_share),
            ("montecarlo.patch_share", m.patch_share),
            ("montecarlo.noise_share", m.noise_share),
            ("montecarlo.estimate_noise_share", m.estimate_noise_share),
        ] {
            weight(key, v)?;
        }
        let max_t = self.simulation.max_time_s;
        range("montecarlo.segment_s", m.segment_s, (0.0, false), (max_t, true), "s: in (0, simulation.max_time_s]")?;
        range("montecarlo.segment_m", m.segment_m, (0.0, false), (1e5, true), "m: in (0, 100000]")?;
        range("montecarlo.peak_friction", m.peak_friction, (0.0, false), (2.0, true), "in (0, 2]")?;
        range("montecarlo.optimal_slip", m.optimal_slip, (0.0, false), (1.0, false), "in (0, 1)")?;
        range("montecarlo.shape", m.shape, (1.0, false), (3.0, true), "theta2: in (1, 3] (a peak needs theta2 > 1)")?;
        range("montecarlo.mass_kg", m.mass_kg, (0.0, false), (1e6, true), "kg: in (0, 1000000]")?;
        let a = &self.aircraft;
        // the c.g. must stay between the axles with the nose gear loaded (validate_aircraft)
        let (aft, fwd) = (a.cg_to_nose_axle_m - a.mu_front * a.cg_height_m, a.cg_to_main_axle_m);
        range(
            "montecarlo.cg_shift_m",
            m.cg_shift_m,
            (-fwd, false),
            (aft, false),
            &format!("m: the c.g. must stay between the axles, in ({:.3}, {:.3})", -fwd, aft),
        )?;
        range("montecarlo.cg_height_m", m.cg_height_m, (0.0, false), (10.0, true), "m: in (0, 10]")?;
        range("montecarlo.valve_lag_s", m.valve_lag_s, (0.0, true), (1.0, true), "s: in [0, 1]")?;
        range("montecarlo.noise_level", m.noise_level, (0.0, true), (10.0, true), "in [0, 10]")
    }

    fn validate_runway(&self) -> Check {
        let segs = &self.runway.segments;
        require(!segs.is_empty(), "runway.segments", "[]", "must list at least one segment")?;
        let known = self.surfaces();
        // the previous segment's end (is_time, value), and the last time and distance ends
        let mut prev_end: Option<(bool, f64)> = None;
        let mut floors = (0.0_f64, 0.0_f64);
        for (j, seg) in segs.iter().enumerate() {
            let key = |field: &str| format!("runway.segments[{j}].{field}");
            require(
                seg.surface.is_some() != seg.wheel_surfaces.is_some(),
                key("surface"),
                seg.surface.as_deref().map_or("(none)".into(), |s| format!("\"{s}\"")),
                "give surface (every wheel) or wheel_surfaces (each wheel: lo, li, ri, ro), exactly one of them",
            )?;
            for (i, name) in seg.wheel_names().into_iter().enumerate() {
                let field =
                    if seg.surface.is_some() { "surface".into() } else { format!("wheel_surfaces.{}", WHEEL_NAMES[i]) };
                let Some(name) = name else {
                    return Err(ConfigError::invalid(
                        key(&field),
                        "(none)",
                        "every main wheel needs a surface: name all of lo, li, ri and ro",
                    ));
                };
                require(
                    known.iter().any(|x| x.name == name),
                    key(&field),
                    format!("\"{name}\""),
                    format!("must be a known surface ({}) or one defined under [surfaces]", surface_list(&known)),
                )?;
            }
            let end = one_of(seg.end_s, seg.end_m, &key("end_m"), "give end_s or end_m, not both")?;
            let last = j + 1 == segs.len();
            require(
                end.is_some() || last,
                key("end_s"),
                "(none)",
                "every segment but the last needs an end (end_s or end_m)",
            )?;
            if let (Some((is_time, v)), true) = (end, last) {
                return Err(ConfigError::invalid(
                    key(if is_time { "end_s" } else { "end_m" }),
                    v,
                    "the last segment must have no end, so that the runway covers the whole stop",
                ));
            }
            let start = one_of(seg.start_s, seg.start_m, &key("start_m"), "give start_s or start_m, not both")?;
            if let Some(start) = start {
                check_start(j, start, prev_end, &key)?;
            }
            if let Some((is_time, v)) = end {
                let field = if is_time { "end_s" } else { "end_m" };
                positive(&key(field), v)?;
                let floor = if is_time { &mut floors.0 } else { &mut floors.1 };
                require(
                    v > *floor,
                    key(field),
                    v,
                    format!(
                        "segment ends must increase: the previous {} end was {}",
                        if is_time { "time" } else { "distance" },
                        floor
                    ),
                )?;
                *floor = v;
                prev_end = Some((is_time, v));
            }
        }
        Ok(())
    }
}

/// `[lo, hi]` with `lo <= hi`, both finite and inside the bounds (each `(value, inclusive)`).
fn range(key: &str, [lo, hi]: [f64; 2], min: (f64, bool), max: (f64, bool), rule: &str) -> Check {
    let above = |v: f64| if min.1 { v >= min.0 } else { v > min.0 };
    let below = |v: f64| if max.1 { v <= max.0 } else { v < max.0 };
    let ok = lo.is_finite() && hi.is_finite() && lo <= hi && above(lo) && below(hi);
    require(ok, key, format!("[{lo}, {hi}]"), format!("must be [lo, hi] with lo <= hi, {rule}"))
}

/// A segment bound given in seconds or metres (`(is_time, value)`), not both.
fn one_of(s: Option<f64>, m: Option<f64>, key: &str, rule: &str) -> Result<Option<(bool, f64)>, ConfigError> {
    match (s, m) {
        (Some(_), Some(v)) => Err(ConfigError::invalid(key, v, rule)),
        (Some(t), None) => Ok(Some((true, t))),
        (None, Some(v)) => Ok(Some((false, v))),
        (None, None) => Ok(None),
    }
}

/// An explicit segment start must equal the previous segment's end (0 for the first), in the
/// same unit.
fn check_start(
    j: usize,
    (is_time, v): (bool, f64),
    prev_end: Option<(bool, f64)>,
    key: &dyn Fn(&str) -> String,
) -> Check {
    let field = if is_time { "start_s" } else { "start_m" };
    let expected = match prev_end {
        None => (is_time, 0.0),
        Some(pe) if pe.0 == is_time => pe,
        // a start in another unit than the previous end cannot be compared
        Some(_) => {
            return Err(ConfigError::invalid(
                key(field),
                v,
                "must be given in the same unit as the previous segment's end",
            ));
        }
    };
    let e = expected.1;
    if v.is_finite() && v == e {
        return Ok(());
    }
    let what = if !v.is_finite() {
        "must be finite"
    } else if v < e {
        "overlaps the previous segment"
    } else {
        "leaves a gap after the previous segment"
    };
    let must = if j == 0 { "0 (the start of braking)".to_string() } else { format!("the previous end, {e}") };
    Err(ConfigError::invalid(key(field), v, format!("{what}: it must equal {must}")))
}
