//! Smoke test of `antiskid campaign` on a short stop: it runs every experiment, writes the
//! results in both forms with the keys `docs/campaign/results.md` documents, a trace per run and
//! the figures.

mod common;
use common::*;

#[test]
fn campaign_writes_results_traces_and_figures() {
    let dir = scratch("campaign");
    // a short stop: 20 m/s, so that every run of the campaign takes a fraction of a second
    let cfg = dir.join("short.toml");
    std::fs::write(&cfg, "scenario = \"short\"\n[simulation]\ninitial_speed_mps = 20.0\n[[runway.segments]]\nsurface = \"dry\"\nend_s = 1.0\n[[runway.segments]]\nsurface = \"wet\"\nend_s = 2.0\n[[runway.segments]]\nsurface = \"ice\"\n").unwrap();
    let out = antiskid(&["campaign", "--config", cfg.to_str().unwrap(), "--out", dir.join("c").to_str().unwrap()]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let c = dir.join("c");
    let results: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(c.join("results.json")).unwrap()).unwrap();
    let runs = results.as_array().unwrap();
    assert!(runs.len() >= 13, "{}", runs.len());
    let keys = [
        "name",
        "controller",
        "scenario",
        "identification",
        "noise",
        "P",
        "alpha",
        "efficiency",
        "stop_distance_m",
        "oracle_stop_distance_m",
        "stop_distance_ratio",
        "peak_slip",
        "overshoot_after_change",
        "torque_rms_rate",
        "identification_accuracy",
        "identification_lag_s",
        "locked_wheel_events",
        "solver_fallbacks",
        "trace",
    ];
    for r in runs {
        for k in keys {
            assert!(r.get(k).is_some(), "run {} lacks {k}", r["name"]);
        }
        let trace = c.join(r["trace"].as_str().unwrap());
        assert!(trace.exists(), "{}", trace.display());
        assert!(trace.with_file_name("summary.json").exists());
    }
    let names: Vec<&str> = runs.iter().map(|r| r["name"].as_str().unwrap()).collect();
    for n in [
        "slip-nmpc-ideal",
        "slip-nmpc",
        "msd-pbm",
        "msd-nmpc-P2e-7",
        "msd-nmpc-P2e-6",
        "oracle",
        "constant",
        "msd-nmpc-dry-noise",
        "slip-nmpc-mixed-noise",
    ] {
        assert!(names.contains(&n), "missing run {n}");
    }
    let md = std::fs::read_to_string(c.join("results.md")).unwrap();
    assert!(md.contains("| msd-nmpc-P2e-6 |") && md.contains("Efficiency lost to noise"));
    for f in [
        "efficiency-mixed.png",
        "efficiency-noise.png",
        "noise-signals.png",
        "msd-nmpc-P2e-6.png",
        "slip-nmpc-ideal.png",
    ] {
        let path = c.join("figures").join(f);
        let bytes = std::fs::read(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        assert_eq!(&bytes[1..4], b"PNG", "{f} is not a PNG");
    }
    let _ = std::fs::remove_dir_all(&dir);
}
