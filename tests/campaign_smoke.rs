//! Smoke test of `antiskid campaign` on a short stop: it runs every experiment, writes the
//! results in both forms with the keys `docs/campaign/results.md` documents, a trace per run and
//! the figures.

use crate::common;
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

/// `campaign --suite DIR` on a directory of two short scenarios: every controller on each,
/// judged against the causal reference, in the table, the JSON and the figure; a bad scenario
/// file is refused with its name (exit 2).
#[test]
fn a_suite_runs_every_controller_on_every_scenario_against_the_causal_reference() {
    let dir = scratch("suite");
    let suite = dir.join("mini");
    std::fs::create_dir_all(&suite).unwrap();
    std::fs::write(
        suite.join("a-dry.toml"),
        "scenario = \"a-dry\"\n[simulation]\ninitial_speed_mps = 8.0\n[[runway.segments]]\nsurface = \"dry\"\n",
    )
    .unwrap();
    std::fs::write(suite.join("b-drop.toml"), "scenario = \"b-drop\"\n[simulation]\ninitial_speed_mps = 10.0\n[[runway.segments]]\nsurface = \"dry\"\nend_s = 0.3\n[[runway.segments]]\nsurface = \"ice\"\n").unwrap();
    std::fs::write(suite.join("notes.txt"), "not a scenario").unwrap();
    let out = dir.join("out");
    let o = antiskid(&["campaign", "--suite", suite.to_str().unwrap(), "--out", out.to_str().unwrap()]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let rows: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("stress.json")).unwrap()).unwrap();
    let rows = rows.as_array().unwrap();
    assert_eq!(rows.len(), 6, "two scenarios × three controllers");
    for r in rows {
        let (eff, reference) = (r["efficiency"].as_f64().unwrap(), r["reference_efficiency"].as_f64().unwrap());
        assert!(reference > 0.9 && reference <= 1.0, "{r}");
        assert!((r["efficiency_gap_pp"].as_f64().unwrap() - (eff - reference) * 100.0).abs() < 1e-9, "{r}");
        let (locks, rl) =
            (r["locked_wheel_events"].as_u64().unwrap(), r["reference_locked_wheel_events"].as_u64().unwrap());
        assert_eq!(r["avoidable_locked_wheel_events"].as_u64().unwrap(), locks.saturating_sub(rl));
    }
    assert_eq!(rows[0]["scenario"], "a-dry");
    assert_eq!(rows[3]["scenario"], "b-drop");
    let md = std::fs::read_to_string(out.join("stress.md")).unwrap();
    assert_eq!(md.lines().filter(|l| l.starts_with("| a-dry") || l.starts_with("| b-drop")).count(), 6, "{md}");
    assert!(out.join("figures/stress.png").metadata().unwrap().len() > 10_000);
    assert!(out.join("runs/b-drop-msd-nmpc/trace.csv").exists());
    std::fs::write(suite.join("c-bad.toml"), "[aircraft]\nmass_kg = -1.0\n").unwrap();
    let o = antiskid(&["campaign", "--suite", suite.to_str().unwrap(), "--out", out.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("c-bad.toml") && err.contains("mass_kg"), "{err}");
    let _ = std::fs::remove_dir_all(&dir);
}

/// Smoke test of `antiskid noise-study --quick` on a short stop: every cell has its seeds, finite
/// intervals, the paper's target is evaluated, the figures are written.
#[test]
fn the_noise_study_writes_its_table_and_figures() {
    let dir = scratch("noise-study");
    let cfg = dir.join("short.toml");
    std::fs::write(&cfg, "scenario = \"short\"\n[simulation]\ninitial_speed_mps = 15.0\n").unwrap();
    let out = dir.join("n");
    let run = antiskid(&[
        "noise-study",
        "--config",
        cfg.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--seeds",
        "2",
        "--quick",
    ]);
    assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("noise-study.json")).unwrap()).unwrap();
    let cells = report["cells"].as_array().unwrap();
    // 3 controllers × 2 noise models, and the 3 feedback variants under each model
    assert_eq!(cells.len(), 12, "{cells:?}");
    for c in cells.iter().chain(report["alpha_sweep"].as_array().unwrap()) {
        assert_eq!(c["runs"], 2, "{c}");
        assert!(c["drop_pp"]["mean"].as_f64().unwrap().is_finite(), "{c}");
        assert!(c["drop_pp"]["half_width"].as_f64().unwrap().is_finite(), "{c}");
    }
    assert!(report["paper_target"]["ratio"].as_f64().unwrap().is_finite());
    for f in ["noise-study.md", "figures/noise-study.png", "figures/noise-estimate-signals.png"] {
        assert!(std::fs::metadata(out.join(f)).is_ok_and(|m| m.len() > 0), "{f}");
    }
}
