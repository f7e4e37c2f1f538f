//! The `antiskid` command line, run as a real process.

use std::path::Path;

use crate::common;
use common::*;

fn repo(path: &str) -> String {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..").join(path).to_string_lossy().into_owned()
}

#[test]
fn oracle_on_the_mixed_runway_stops_without_locking_on_the_optimal_slip() {
    let dir = scratch("oracle");
    let out = antiskid(&["simulate", "--controller", "oracle", "--out", dir.to_str().unwrap(), "--quiet"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let s = summary(&dir);
    for key in [
        "controller",
        "scenario",
        "stop_distance_m",
        "stop_time_s",
        "efficiency",
        "efficiency_per_wheel",
        "peak_slip",
        "locked_wheel_events",
        "oracle_stop_distance_m",
        "stop_distance_ratio",
        "steps",
    ] {
        assert!(s.get(key).is_some(), "summary lacks {key}");
    }
    assert_eq!(s["controller"], "oracle");
    assert_eq!(s["scenario"], "mixed");
    assert_eq!(s["locked_wheel_events"], 0);
    assert_eq!(s["stopped"], true);
    assert!(s["efficiency"].as_f64().unwrap() > 0.999);
    // the best stop: peak slip is the largest optimal slip on the runway (ice, 0.1300)
    assert!((s["peak_slip"].as_f64().unwrap() - 0.1300).abs() < 1e-4);

    let trace = std::fs::read_to_string(dir.join("trace.csv")).unwrap();
    let mut lines = trace.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    for col in ["t_s", "x_m", "v_mps", "runway_true", "load_front_n"] {
        assert!(header.contains(&col), "trace lacks {col}");
    }
    for w in ["lo", "li", "ri", "ro"] {
        for c in ["omega_{w}_radps", "slip_{w}", "torque_{w}_nm", "torque_cmd_{w}_nm", "mu_{w}", "load_{w}_n"] {
            let c = c.replace("{w}", w);
            assert!(header.contains(&c.as_str()), "trace lacks {c}");
        }
    }
    let rows: Vec<&str> = lines.collect();
    assert_eq!(rows.len() as u64, s["steps"].as_u64().unwrap() + 1);
    // the summary agrees with the trace: the stop (interpolated at the stop speed, 1 m/s) lies
    // between the last two rows
    let xv = |r: &str| -> (f64, f64) {
        let f: Vec<f64> = r.split(',').skip(1).take(2).map(|v| v.parse().unwrap()).collect();
        (f[0], f[1])
    };
    let ((x0, v0), (x1, v1)) = (xv(rows[rows.len() - 2]), xv(rows[rows.len() - 1]));
    let distance = s["stop_distance_m"].as_f64().unwrap();
    assert!(v0 > 1.0 && v1 <= 1.0, "speeds {v0} {v1}");
    assert!(x0 <= distance && distance <= x1, "stop distance {distance} outside [{x0}, {x1}]");
    let surfaces: std::collections::BTreeSet<&str> = rows.iter().map(|r| r.split(',').nth(3).unwrap()).collect();
    assert_eq!(surfaces.into_iter().collect::<Vec<_>>(), ["dry", "ice", "wet"]);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn constant_torque_on_the_mixed_runway_locks_wheels() {
    let dir = scratch("constant");
    let out = antiskid(&["simulate", "--controller", "constant", "--out", dir.to_str().unwrap(), "--quiet"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let s = summary(&dir);
    assert!(s["locked_wheel_events"].as_u64().unwrap() >= 4, "{s}");
    assert!(s["stop_distance_ratio"].as_f64().unwrap() > 2.0);
    assert_eq!(s["stopped"], true);
    let table = String::from_utf8_lossy(&out.stdout);
    assert!(table.contains("locked-wheel events"), "{table}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn check_config_accepts_the_scenarios_and_rejects_a_bad_file_with_exit_2() {
    for s in ["mixed", "dry", "wet", "ice", "dry-noise", "mixed-noise"] {
        let path = repo(&format!("config/scenarios/{s}.toml"));
        let out = antiskid(&["check-config", &path]);
        assert!(out.status.success(), "{s}: {}", String::from_utf8_lossy(&out.stderr));
    }
    let dir = scratch("badcfg");
    let bad = dir.join("bad.toml");
    std::fs::write(&bad, "[aircraft]\nmass_kg = -17256.0\n").unwrap();
    let out = antiskid(&["check-config", bad.to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("aircraft.mass_kg") && err.contains("-17256") && err.contains("> 0"), "{err}");

    // simulate refuses the same file before doing anything
    let out_dir = dir.join("never");
    let out = antiskid(&["simulate", "--config", bad.to_str().unwrap(), "--out", out_dir.to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(2));
    assert!(!out_dir.exists(), "nothing half-started");

    let out = antiskid(&["check-config", dir.join("missing.toml").to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(2));
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn unknown_controller_is_a_usage_error() {
    let out = antiskid(&["simulate", "--controller", "pid"]);
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("pid") && err.contains("oracle"), "{err}");
}

/// Arguments that make no sense are usage errors (exit 2, naming the flag), and every flag of
/// every visible command has help text.
#[test]
fn nonsensical_arguments_are_refused_and_every_flag_is_explained() {
    for args in [&["tune-pbm", "--trials", "0"][..], &["noise-study", "--seeds", "1"]] {
        let out = antiskid(args);
        assert_eq!(out.status.code(), Some(2), "{args:?}");
        assert!(String::from_utf8_lossy(&out.stderr).contains(args[1]), "{args:?}: the message names the flag");
    }
    for cmd in
        ["simulate", "run", "campaign", "noise-study", "bench", "tune-pbm", "clean", "check-config", "show-config"]
    {
        let help = String::from_utf8_lossy(&antiskid(&[cmd, "--help"]).stdout).into_owned();
        let lines: Vec<&str> = help.lines().collect();
        // clap prints an option without help text as its line alone, the next option (or the
        // end) right after it
        for (i, l) in lines.iter().enumerate() {
            let t = l.trim_start();
            if t.starts_with("--")
                || (t.starts_with('-') && t.len() > 1 && t.as_bytes()[1] != b'-' && t.contains(", --"))
            {
                let explained = t.split("  ").skip(1).any(|part| !part.trim().is_empty())
                    || lines.get(i + 1).is_some_and(|n| !n.trim().is_empty() && !n.trim_start().starts_with('-'));
                assert!(explained, "{cmd}: `{t}` has no help text:\n{help}");
            }
        }
    }
}
