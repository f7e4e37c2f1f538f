//! `antiskid montecarlo`: a small draw run whole and in two shards, the shards merged into the
//! unsharded run's files byte for byte; a worst stop's scenario file reproduces its case through
//! `simulate`; bad input is refused with exit 2 before anything runs.

use crate::common;
use common::*;
use std::path::Path;

/// Slow stops are not the point here: speeds of 5–15 m/s keep each stop a few seconds long.
const DRAW: &str = "[montecarlo]\nspeed_mps = [5.0, 15.0]\n";

fn files_of(dir: &Path) -> Vec<String> {
    let mut out = Vec::new();
    for sub in ["", "figures", "worst"] {
        let Ok(entries) = std::fs::read_dir(dir.join(sub)) else { continue };
        for e in entries.flatten().filter(|e| e.path().is_file()) {
            out.push(Path::new(sub).join(e.file_name()).display().to_string());
        }
    }
    out.sort();
    out
}

#[test]
fn shards_merge_into_the_unsharded_run_and_a_worst_stop_reproduces() {
    let dir = scratch("montecarlo");
    let cfg = dir.join("draw.toml");
    std::fs::write(&cfg, DRAW).unwrap();
    let cfg = cfg.to_str().unwrap();
    let mc = |out: &str, extra: &[&str]| {
        let out = dir.join(out);
        let mut args =
            vec!["montecarlo", "--config", cfg, "--stops", "6", "--seed", "11", "--jobs", "2", "--shrink", "1"];
        args.extend_from_slice(extra);
        args.extend_from_slice(&["--out", out.to_str().unwrap()]);
        let o = antiskid(&args);
        assert!(o.status.success(), "{args:?}: {}", String::from_utf8_lossy(&o.stderr));
        out
    };
    let whole = mc("whole", &[]);
    let s1 = mc("s1", &["--shard", "1/2"]);
    let s2 = mc("s2", &["--shard", "2/2"]);
    let lines = |d: &Path| std::fs::read_to_string(d.join("cases.jsonl")).unwrap().lines().count();
    assert_eq!((lines(&whole), lines(&s1), lines(&s2)), (6, 3, 3));
    let merged = dir.join("merged");
    let o = antiskid(&[
        "montecarlo",
        "merge",
        "--out",
        merged.to_str().unwrap(),
        s2.to_str().unwrap(),
        s1.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let files = files_of(&whole);
    assert_eq!(files, files_of(&merged));
    for f in ["cases.jsonl", "report.json", "report.md", "plan.json", "montecarlo.toml", "figures/gap.png"] {
        assert!(files.contains(&f.to_string()), "{f} missing: {files:?}");
    }
    for f in &files {
        assert!(std::fs::read(whole.join(f)).unwrap() == std::fs::read(merged.join(f)).unwrap(), "{f} differs");
    }
    // the report's figures are the cases'
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(whole.join("report.json")).unwrap()).unwrap();
    let cases: Vec<serde_json::Value> = std::fs::read_to_string(whole.join("cases.jsonl"))
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    let max_gap = cases.iter().map(|c| c["gap_pp"].as_f64().unwrap()).fold(f64::NEG_INFINITY, f64::max);
    assert_eq!(report["gap_pp"]["max"].as_f64().unwrap(), max_gap);
    assert_eq!(report["stops"], 6);
    // a worst stop, run again by simulate from its scenario file: the case's own figures
    let written = report["written"].as_array().unwrap();
    assert!(!written.is_empty(), "the worst stops by each measure are written");
    let name = written[0]["scenario"].as_str().unwrap();
    let case = cases.iter().find(|c| c["scenario"] == name).unwrap();
    let again = dir.join("again");
    let file = whole.join("worst").join(format!("{name}.toml"));
    let o = antiskid(&["simulate", "--quiet", "--config", file.to_str().unwrap(), "--out", again.to_str().unwrap()]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let s = summary(&again);
    for (summary_key, case_key) in [
        ("efficiency", "efficiency"),
        ("stop_distance_m", "stop_distance_m"),
        ("reference_efficiency", "reference_efficiency"),
        ("locked_wheel_events", "locked_wheel_events"),
        ("peak_slip", "peak_slip"),
    ] {
        assert_eq!(s[summary_key], case[case_key], "{summary_key} of {name}");
    }
    // the shrunk failing stop still fails, run by simulate from its file (this draw has failing
    // stops: if the controller ever passes all six, the test needs a draw that fails)
    let shrunk: Vec<String> = files.iter().filter(|f| f.ends_with(".shrunk.toml")).cloned().collect();
    assert_eq!(shrunk.len(), 1, "--shrink 1 shrinks one failing stop: {files:?}");
    let again = dir.join("shrunk");
    let file = whole.join(&shrunk[0]);
    let o = antiskid(&["simulate", "--quiet", "--config", file.to_str().unwrap(), "--out", again.to_str().unwrap()]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let s = summary(&again);
    let gap = (s["reference_efficiency"].as_f64().unwrap() - s["efficiency"].as_f64().unwrap()) * 100.0;
    let fails = s["avoidable_locked_wheel_events"].as_u64().unwrap() > 0 || gap > 1.5 || s["stopped"] == false;
    assert!(
        fails,
        "{}: the shrunk stop does not fail (gap {gap} pp, {})",
        shrunk[0], s["avoidable_locked_wheel_events"]
    );
}

#[test]
fn bad_montecarlo_input_is_refused_before_anything_runs() {
    let dir = scratch("montecarlo-bad");
    let bad = dir.join("bad.toml");
    std::fs::write(&bad, "[montecarlo]\nspeed_mps = [0.5, 3.0]\n").unwrap();
    let out = dir.join("out");
    let o = antiskid(&["montecarlo", "--config", bad.to_str().unwrap(), "--out", out.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2));
    assert!(
        String::from_utf8_lossy(&o.stderr).contains("montecarlo.speed_mps"),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    assert!(!out.exists(), "a refused run made its output directory");
    for shard in ["0/2", "3/2", "x"] {
        let o = antiskid(&["montecarlo", "--shard", shard, "--out", out.to_str().unwrap()]);
        assert_eq!(o.status.code(), Some(2), "--shard {shard}");
        assert!(String::from_utf8_lossy(&o.stderr).contains("K/M"), "--shard {shard}");
    }
    // a merge of one shard of two: the missing one is named
    let good = dir.join("good.toml");
    std::fs::write(&good, DRAW).unwrap();
    let s1 = dir.join("s1");
    let first_half = || {
        antiskid(&[
            "montecarlo",
            "--config",
            good.to_str().unwrap(),
            "--stops",
            "2",
            "--shard",
            "1/2",
            "--out",
            s1.to_str().unwrap(),
        ])
    };
    let o = first_half();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let o = antiskid(&["montecarlo", "merge", "--out", dir.join("m").to_str().unwrap(), s1.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2));
    assert!(
        String::from_utf8_lossy(&o.stderr).contains("shard 2/2 is missing"),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    // an earlier run is not replaced without --force
    let o = first_half();
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("--force"));
}
