use super::*;

#[test]
fn default_toml_is_config_default() {
    let parsed: Config = toml::from_str(DEFAULT_TOML).unwrap();
    assert_eq!(parsed, Config::default());
    Config::default().validate().unwrap();
    assert_eq!(Config::embedded_default().runway(), Runway::paper_mixed());
}

#[test]
fn an_empty_file_is_the_default_and_round_trips() {
    assert_eq!(Config::from_toml_str("").unwrap(), Config::default());
    let text = Config::default().to_toml_string();
    assert_eq!(Config::from_toml_str(&text).unwrap(), Config::default());
}

#[test]
fn shipped_scenarios_are_valid() {
    let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/../../../config/scenarios");
    let mut names = Vec::new();
    // the scenarios and the stress suite's (each named as its file)
    for (sub, named_as_file) in [("", false), ("/stress", true)] {
        for entry in std::fs::read_dir(format!("{dir}{sub}")).unwrap() {
            let path = entry.unwrap().path();
            if path.extension().is_none_or(|x| x != "toml") {
                continue;
            }
            let text = std::fs::read_to_string(&path).unwrap();
            let cfg = Config::from_toml_str(&text).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
            if named_as_file {
                assert_eq!(
                    Some(cfg.scenario.as_str()),
                    path.file_stem().and_then(|s| s.to_str()),
                    "{}",
                    path.display()
                );
            }
            names.push(cfg.scenario.clone());
        }
    }
    names.sort();
    for want in ["dry", "dry-noise", "ice", "mixed", "mixed-noise", "wet", "drop-dry-ice-5", "patchy-0.2s", "lag-20ms"]
    {
        assert!(names.iter().any(|n| n == want), "missing scenario {want}: {names:?}");
    }
}

#[test]
fn custom_surface_joins_the_table_after_the_builtins() {
    let cfg = Config::from_toml_str(
        "[surfaces.snow]\ntheta1 = 0.3\ntheta2 = 2.0\ntheta3 = 7.5\n[[runway.segments]]\nsurface = \"snow\"\nend_m = 300\n[[runway.segments]]\nsurface = \"dry\"\n",
    )
    .unwrap();
    let rw = cfg.runway();
    assert_eq!(rw.surfaces.len(), 4);
    assert_eq!(rw.surfaces[3].name, "snow");
    assert_eq!(rw.segments[0].surfaces, [3; 4]);
    assert_eq!(rw.segments[0].end, Some(SegmentEnd::Distance(300.0)));
    assert!((rw.surfaces[3].optimal_slip - (std::f64::consts::FRAC_PI_4).tan() / 7.5).abs() < 1e-12);
}

#[test]
fn a_split_segment_names_the_surface_under_each_wheel() {
    let cfg = Config::from_toml_str(
        "[surfaces.snow]\ntheta1 = 0.3\ntheta2 = 2.0\ntheta3 = 7.5\n[[runway.segments]]\nsurface = \"dry\"\nend_s = 2.0\n[[runway.segments]]\nwheel_surfaces = { lo = \"ice\", li = \"snow\", ri = \"dry\", ro = \"wet\" }\n",
    )
    .unwrap();
    let rw = cfg.runway();
    assert_eq!(rw.segments[0].surfaces, [0; 4]);
    assert_eq!(rw.segments[1].surfaces, [2, 3, 0, 1]);
    // the resolved config reads back the same
    let again = Config::from_toml_str(&cfg.to_toml_string()).unwrap();
    assert_eq!(again.runway(), rw);
}

/// Each bad file is rejected, and the message names the key, the value and the rule.
#[test]
fn bad_configs_are_rejected_with_key_value_and_rule() {
    let seg3 = "[[runway.segments]]\nsurface = \"dry\"\nend_s = 5.0\n[[runway.segments]]\nsurface = \"wet\"\nend_s = 10.0\n[[runway.segments]]\nsurface = \"ice\"\n";
    let cases: Vec<(&str, String, &[&str])> = vec![
        ("unknown key", "[aircraft]\nmass = 3.0\n".into(), &["mass", "unknown field"]),
        ("unknown top-level key", "colour = \"red\"\n".into(), &["colour", "unknown field"]),
        ("wrong type", "[aircraft]\nmass_kg = \"heavy\"\n".into(), &["mass_kg", "heavy", "f64"]),
        ("negative mass", "[aircraft]\nmass_kg = -5.0\n".into(), &["aircraft.mass_kg", "-5", "> 0"]),
        ("zero mass", "[aircraft]\nmass_kg = 0.0\n".into(), &["aircraft.mass_kg", "= 0", "> 0"]),
        ("NaN", "[aircraft]\nwheel_radius_m = nan\n".into(), &["aircraft.wheel_radius_m", "NaN", "finite"]),
        ("infinite torque", "[brake]\nmax_torque_nm = inf\n".into(), &["brake.max_torque_nm", "inf", "finite"]),
        ("unknown surface", "[[runway.segments]]\nsurface = \"snow\"\n".into(), &["runway.segments[0].surface", "snow", "known surface"]),
        ("unknown controller", "[controller]\nname = \"pid\"\n".into(), &["pid", "msd-nmpc", "constant"]),
        ("no segments", "[runway]\nsegments = []\n".into(), &["runway.segments", "at least one"]),
        ("last segment ends", "[[runway.segments]]\nsurface = \"dry\"\nend_s = 5.0\n".into(), &["runway.segments[0].end_s", "5", "covers the whole stop"]),
        ("middle segment has no end", "[[runway.segments]]\nsurface = \"dry\"\n[[runway.segments]]\nsurface = \"wet\"\n".into(), &["runway.segments[0].end_s", "needs an end"]),
        ("ends decrease", "[[runway.segments]]\nsurface = \"dry\"\nend_s = 5.0\n[[runway.segments]]\nsurface = \"wet\"\nend_s = 4.0\n[[runway.segments]]\nsurface = \"ice\"\n".into(), &["runway.segments[1].end_s", "4", "increase"]),
        ("gap", seg3.to_string().replace("surface = \"wet\"\n", "surface = \"wet\"\nstart_s = 6.0\n"), &["runway.segments[1].start_s", "6", "gap"]),
        ("overlap", seg3.to_string().replace("surface = \"wet\"\n", "surface = \"wet\"\nstart_s = 4.0\n"), &["runway.segments[1].start_s", "4", "overlaps"]),
        ("both ends", "[[runway.segments]]\nsurface = \"dry\"\nend_s = 5.0\nend_m = 30.0\n[[runway.segments]]\nsurface = \"ice\"\n".into(), &["runway.segments[0].end_m", "not both"]),
        ("surface without peak", "[surfaces.mud]\ntheta1 = 0.3\ntheta2 = 0.9\ntheta3 = 7.0\n".into(), &["surfaces.mud.theta2", "0.9", "> 1"]),
        (
            "surface with negative friction before lock",
            "[surfaces.mud]\ntheta1 = 0.3\ntheta2 = 2.5\ntheta3 = 7.5\n".into(),
            &["surfaces.mud.theta2", "2.5", "negative at slip 0.4104", "<= pi"],
        ),
        ("built-in surface redefined", "[surfaces.dry]\ntheta1 = 0.3\ntheta2 = 2.0\ntheta3 = 7.0\n".into(), &["surfaces.dry", "built-in"]),
        ("stop above start", "[simulation]\nstop_speed_mps = 80.0\n".into(), &["simulation.initial_speed_mps", "72", "greater than"]),
        ("substep above period", "[simulation.integrator]\nmax_substep_s = 0.01\n".into(), &["simulation.integrator.max_substep_s", "0.01", "control_period_s"]),
        ("noise above Nyquist", "[sensors.noise]\nwheel_speed_bandwidth_hz = 500.0\n".into(), &["sensors.noise.wheel_speed_bandwidth_hz", "500", "Nyquist"]),
        ("negative noise", "[sensors.noise]\nground_speed_sigma_rel = -0.1\n".into(), &["sensors.noise.ground_speed_sigma_rel", "-0.1", ">= 0"]),
        ("negative slip noise", "[sensors.noise]\nslip_sigma = -0.01\n".into(), &["sensors.noise.slip_sigma", "-0.01", ">= 0"]),
        ("unknown noise model", "[sensors.noise]\nmodel = \"gyro\"\n".into(), &["model", "gyro"]),
        ("feedback without a bound", "[controller.nmpc.feedback]\nmax_disturbance = 0.0\n".into(), &["controller.nmpc.feedback.max_disturbance", "0"]),
        ("zero period", "[simulation]\ncontrol_period_s = 0.0\n".into(), &["simulation.control_period_s", "0", "> 0"]),
        ("flying aircraft", "[aircraft]\nlift_coeff = 100.0\n".into(), &["simulation.initial_speed_mps", "lift"]),
        ("Np < Nc", "[controller.nmpc]\nnp = 2\nnc = 3\n".into(), &["controller.nmpc.np", "2", ">= controller.nmpc.nc"]),
        ("a cap below the capacity", "[controller.nmpc]\ncapacity_cap_ratio = 0.5\n".into(), &["controller.nmpc.capacity_cap_ratio", "0.5", "[1, 100]"]),
        ("a negative hold speed", "[controller.nmpc]\ncap_hold_mps = -1.0\n".into(), &["controller.nmpc.cap_hold_mps", "-1", ">= 0"]),
        ("a negative grip margin", "[controller.nmpc]\ngrip_evidence_margin = -0.1\n".into(), &["controller.nmpc.grip_evidence_margin", "-0.1", "[0, 100]"]),
        ("alpha above 1", "[controller]\nalpha = 1.5\n".into(), &["controller.alpha", "1.5", "[0, 1]"]),
        ("zero window", "[identifier]\nwindow_s = 0.0\n".into(), &["identifier.window_s", "0", "> 0"]),
        ("PBM thresholds inverted", "[controller.pbm]\nthreshold_low = 0.1\nthreshold_high = 0.05\n".into(), &["controller.pbm.threshold_high", "0.05", "greater than"]),
        ("unknown SQP mode", "[controller.nmpc]\nsqp = \"newton\"\n".into(), &["newton", "rti", "converged"]),
        ("zero deadline", "[services.nmpc]\ndeadline_ms = 0.0\n".into(), &["services.nmpc.deadline_ms", "0", "> 0"]),
        ("deadline above the period", "[services.plant]\ndeadline_ms = 6.0\n".into(), &["services.plant.deadline_ms", "6", "control period"]),
        ("no restarts on failure", "[services.nmpc]\nmax_restarts = 0\n".into(), &["services.nmpc.max_restarts", "0", "restart = \"never\""]),
        ("shrinking restart delay", "[services.estimator]\nrestart_backoff = 0.5\n".into(), &["services.estimator.restart_backoff", "0.5", "[1, 10]"]),
        ("restart delay beyond its window", "[services.plant]\nrestart_delay_ms = 20000.0\nrestart_window_s = 10.0\n".into(), &["services.plant.restart_delay_ms", "20000", "within the window"]),
        ("unknown restart policy", "[services.identifier]\nrestart = \"always\"\n".into(), &["always", "on-failure", "never"]),
        ("NaN mass", "[aircraft]\nmass_kg = nan\n".into(), &["aircraft.mass_kg", "NaN"]),
        ("wrong type", "[controller.nmpc]\nnp = \"three\"\n".into(), &["np", "three", "expected usize"]),
        ("unknown key", "[services.nmpc]\ndeadline = 3.0\n".into(), &["deadline", "unknown field"]),
        ("kill before detection", "[services]\nhang_kill_after_ms = 10.0\n".into(), &["services.hang_kill_after_ms", "10", "hang_detect_ms"]),
        ("split wheel missing", "[[runway.segments]]\nwheel_surfaces = { lo = \"ice\", li = \"ice\", ri = \"dry\" }\n".into(), &["runway.segments[0].wheel_surfaces.ro", "(none)", "lo, li, ri and ro"]),
        ("split wheel unknown", "[[runway.segments]]\nwheel_surfaces = { lo = \"ice\", li = \"mud\", ri = \"dry\", ro = \"dry\" }\n".into(), &["runway.segments[0].wheel_surfaces.li", "mud", "known surface"]),
        ("split wheel misnamed", "[[runway.segments]]\nwheel_surfaces = { left = \"ice\" }\n".into(), &["left", "unknown field"]),
        ("surface and wheel surfaces", "[[runway.segments]]\nsurface = \"dry\"\nwheel_surfaces = { lo = \"ice\", li = \"ice\", ri = \"dry\", ro = \"dry\" }\n".into(), &["runway.segments[0].surface", "dry", "exactly one"]),
        ("segment without surface", "[[runway.segments]]\nend_s = 1.0\n[[runway.segments]]\nsurface = \"dry\"\n".into(), &["runway.segments[0].surface", "(none)", "exactly one"]),
        ("wheels wider than the track", "[aircraft]\nmain_wheel_spacing_m = 5.0\n".into(), &["aircraft.main_wheel_spacing_m", "5", "main_gear_track_m"]),
        ("unknown pooling", "[identifier]\npooling = \"side\"\n".into(), &["side", "runway", "gear", "wheel"]),
        ("Monte Carlo speeds below the stop speed", "[montecarlo]\nspeed_mps = [0.5, 3.0]\n".into(), &["montecarlo.speed_mps", "[0.5, 3]", "stop_speed_mps"]),
        ("Monte Carlo range inverted", "[montecarlo]\noptimal_slip = [0.3, 0.1]\n".into(), &["montecarlo.optimal_slip", "[0.3, 0.1]", "lo <= hi"]),
        ("Monte Carlo share above 1", "[montecarlo]\nsplit_share = 1.5\n".into(), &["montecarlo.split_share", "1.5", "[0, 1]"]),
        ("Monte Carlo no segments", "[montecarlo]\nsegments = [0, 2]\n".into(), &["montecarlo.segments", "[0, 2]", "1 <= lo"]),
        ("Monte Carlo c.g. beyond the main axle", "[montecarlo]\ncg_shift_m = [-2.0, 0.3]\n".into(), &["montecarlo.cg_shift_m", "[-2, 0.3]", "between the axles"]),
        ("gravity of no planet with runways", "[aircraft]\ngravity_mps2 = 1e15\n".into(), &["aircraft.gravity_mps2", "1000000000000000", "[9.7, 9.9]", "Earth"]),
        ("a track wider than any aircraft", "[aircraft]\nmain_gear_track_m = 1e300\n".into(), &["aircraft.main_gear_track_m", "[0.5, 30]"]),
        ("identifier blind between wet and ice", "[identifier]\nmin_separation = 0.2\n".into(), &["identifier.min_separation", "0.2", "<= 0.1", "wet from ice"]),
        ("thrust that never stops", "[aircraft]\nresidual_thrust_n = 50000.0\n".into(), &["aircraft.residual_thrust_n", "50000", "0.2 × the weight"]),
        ("constant on unknown surface", "[controller.constant]\nsurface = \"sand\"\n".into(), &["controller.constant.surface", "sand", "known surface"]),
    ];
    // a copied case would test nothing new
    let texts: std::collections::BTreeSet<&String> = cases.iter().map(|c| &c.1).collect();
    assert_eq!(texts.len(), cases.len(), "two cases share a file");
    for (what, text, needles) in cases {
        let err = Config::from_toml_str(&text).expect_err(what).to_string();
        for n in needles {
            assert!(err.contains(n), "{what}: message {err:?} lacks {n:?}");
        }
    }
}
