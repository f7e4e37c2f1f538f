//! The multi-process system in lockstep mode, with real processes: its trace is bit-identical to
//! the single-process simulator's; runs with different prefixes run side by side; Ctrl-C in the
//! middle of a run leaves no process and no shared memory behind.

use std::path::Path;
use std::process::Command;
use std::time::{Duration, Instant};

use crate::common;
use common::*;

/// `simulate` and a lockstep `run` of the same stop give the same trace and summary, bit for bit,
/// for every controller: the paper's msd-nmpc on the mixed runway, the others (and ideal
/// identification) on a short stop over dry, wet and ice, and msd-nmpc on a short split-μ stop.
#[test]
fn lockstep_trace_is_bit_identical_to_simulate_for_every_controller() {
    let dir = scratch("identical");
    let short = short_config(&dir);
    let short = short.to_str().unwrap();
    // a split-μ stop: every wheel's surface and verdict travel over the wire
    let split = dir.join("split.toml");
    std::fs::write(
        &split,
        "scenario = \"split\"\n[simulation]\ninitial_speed_mps = 25.0\n[[runway.segments]]\nsurface = \"dry\"\nend_s = 1.0\n[[runway.segments]]\nwheel_surfaces = { lo = \"ice\", li = \"ice\", ri = \"dry\", ro = \"wet\" }\n",
    )
    .unwrap();
    let split = split.to_str().unwrap();
    // the paper's noise model (drawn in the estimator process, and again in the plant for the
    // trace) and the NMPC's output feedback (state kept in the nmpc process)
    let paper = dir.join("paper-noise.toml");
    std::fs::write(
        &paper,
        "scenario = \"paper-noise\"\n[simulation]\ninitial_speed_mps = 20.0\n[[runway.segments]]\nsurface = \"dry\"\n[sensors.noise]\nenabled = true\nmodel = \"estimate\"\n[controller.nmpc.feedback]\nenabled = true\nkinematic = true\n",
    )
    .unwrap();
    let paper = paper.to_str().unwrap();
    let prefix = format!("ls{}", std::process::id());
    let cases: [(&str, Option<&str>, bool); 9] = [
        ("msd-nmpc", None, false),
        ("msd-nmpc", Some(paper), false),
        ("msd-nmpc", Some(split), false),
        ("slip-nmpc", Some(short), false),
        ("msd-pbm", Some(short), false),
        ("oracle", Some(short), false),
        ("oracle-causal", Some(short), false),
        ("constant", Some(short), false),
        ("msd-nmpc", Some(short), true),
    ];
    for (controller, config, ideal) in cases {
        let what = format!("{controller}{}", if ideal { " (ideal identification)" } else { "" });
        let tag = format!(
            "{controller}-{}-{ideal}",
            config.map_or("default", |c| if c == split {
                "split"
            } else if c == paper {
                "paper"
            } else {
                "short"
            })
        );
        let (sim, run) = (dir.join(format!("sim-{tag}")), dir.join(format!("run-{tag}")));
        let mut common = vec!["--controller", controller, "--quiet"];
        if let Some(c) = config {
            common.extend(["--config", c]);
        }
        if ideal {
            common.push("--ideal-identification");
        }
        let mut a_args = vec!["simulate", "--out", sim.to_str().unwrap()];
        a_args.extend(&common);
        let a = antiskid(&a_args);
        assert!(a.status.success(), "{what}: {}", String::from_utf8_lossy(&a.stderr));
        let mut b_args = vec!["run", "--mode", "lockstep", "--prefix", &prefix, "--out", run.to_str().unwrap()];
        b_args.extend(&common);
        let b = antiskid(&b_args);
        // exit 3 where the stop is degraded (msd-pbm: the monitor refuses its commands at the
        // surface changes, in simulate alike)
        completed(&what, &b, &run);
        assert!(std::fs::metadata(sim.join("trace.csv")).unwrap().len() > 20_000, "{what}: a short trace");
        assert!(same_trace(&sim, &run), "{what}: the lockstep trace differs from simulate's");
        let read = |p: &Path| -> serde_json::Value {
            serde_json::from_str(&std::fs::read_to_string(p.join("summary.json")).unwrap()).unwrap()
        };
        let (sa, mut sb) = (read(&sim), read(&run));
        let services = sb.as_object_mut().unwrap().remove("services").expect("run reports its services");
        assert_eq!(services["mode"], "lockstep");
        assert_eq!(sa, sb, "{what}: summaries differ");
        assert_eq!(sa["controller"], controller);
        assert_eq!(sa["identification"], if ideal { "ideal" } else { "identified" });
        assert_clean(&prefix);
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn two_runs_with_different_prefixes_run_side_by_side() {
    let dir = scratch("parallel");
    let cfg = short_config(&dir);
    let pid = std::process::id();
    let handles: Vec<_> = (0..2)
        .map(|i| {
            let (cfg, dir) = (cfg.clone(), dir.clone());
            std::thread::spawn(move || {
                let prefix = format!("par{pid}x{i}");
                let out = dir.join(format!("run{i}"));
                let o = run_stop("lockstep", &cfg, &prefix, &out, &[]);
                assert!(o.status.success(), "run {i}: {}", String::from_utf8_lossy(&o.stderr));
                assert_clean(&prefix);
                std::fs::read(out.join("trace.csv")).unwrap()
            })
        })
        .collect();
    let traces: Vec<Vec<u8>> = handles.into_iter().map(|h| h.join().unwrap()).collect();
    assert_eq!(traces[0], traces[1], "the same config must give the same trace in both runs");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn ctrl_c_in_the_middle_of_a_run_leaves_no_process_and_no_shared_memory() {
    use nix::sys::signal::{Signal, kill};
    use nix::unistd::Pid;
    let dir = scratch("ctrlc");
    let prefix = format!("cc{}", std::process::id());
    // the supervisor's debug log says when the stop reaches the runway's first surface change
    // (5 s of braking, about a fifth of the stop): rows have been braked, more are to come
    let mut child = spawn_run(&prefix, &dir.join("out"), &["--mode", "lockstep", "--log-level", "debug"]);
    let log = Log::of(&mut child);
    assert!(log.wait_for(SURFACE_CHANGE, Duration::from_secs(300)), "the stop reaches its first surface change");
    assert_eq!(processes_of(&prefix).len(), 5, "supervisor and four stages: {:?}", processes_of(&prefix));
    kill(Pid::from_raw(child.id() as i32), Signal::SIGINT).unwrap();
    let t0 = Instant::now();
    let status = loop {
        if let Some(s) = child.try_wait().unwrap() {
            break s;
        }
        // (a guard against a supervisor that never exits, not a measure of speed)
        assert!(t0.elapsed() < Duration::from_secs(60), "the supervisor did not exit after Ctrl-C");
        std::thread::sleep(Duration::from_millis(10));
    };
    let log = log.text();
    assert_eq!(status.code(), Some(130), "an interrupted run exits 130: {log}");
    assert_clean(&prefix);
    // what was braked so far is written: a partial trace and a summary that says so
    let rows = trace(&dir.join("out"));
    assert!(rows.len() >= 1000, "an interrupted run writes its partial trace, 5 s of braking or more: {}", rows.len());
    let s = summary(&dir.join("out"));
    assert_eq!(s["services"]["interrupted"], true);
    assert_eq!(s["stopped"], false);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_stage_started_by_hand_with_bad_arguments_prints_usage_and_exits_2() {
    for args in [vec!["stage"], vec!["stage", "brakes", "--prefix", "x", "--config", "c.toml"], vec!["stage", "plant"]]
    {
        let o = antiskid(&args);
        assert_eq!(o.status.code(), Some(2), "{args:?}");
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(err.contains("Usage") || err.contains("--help"), "{args:?}: {err}");
    }
}

/// A realtime run completes, keeps every trace row, and reports per-stage deadline misses and
/// overruns (this VM stalls for milliseconds now and then: the test asserts that misses are
/// counted and handled, never that there are none).
#[test]
fn a_realtime_run_completes_and_reports_its_misses() {
    let dir = scratch("realtime");
    let cfg = brief_config(&dir);
    let prefix = format!("rt{}", std::process::id());
    let out = dir.join("out");
    let o = run_stop("realtime", &cfg, &prefix, &out, &[]);
    // exit 3 where a stall made a torque late (a degraded stop, with its reasons), else 0
    completed("realtime", &o, &out);
    let stdout = String::from_utf8_lossy(&o.stdout);
    for stage in ["plant", "estimator", "identifier", "nmpc"] {
        assert!(stdout.contains(stage), "status table lacks {stage}: {stdout}");
    }
    let s: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    let sv = &s["services"];
    assert_eq!(sv["mode"], "realtime");
    let stages = sv["stages"].as_array().unwrap();
    assert_eq!(stages.len(), 4);
    let steps = s["steps"].as_u64().unwrap();
    for st in stages {
        for key in ["deadline_misses", "overruns", "max_latency_us", "rejected", "silent_episodes"] {
            assert!(st.get(key).is_some(), "{st} lacks {key}");
        }
        let n = st["steps"].as_u64().unwrap();
        assert!(n > 0 && n <= steps + 1, "{st}");
    }
    // every late or missing torque is a plant deadline miss, and nothing else is
    assert_eq!(stages[0]["deadline_misses"], sv["late_commands"]);
    assert!(sv["late_commands"].as_u64().unwrap() + sv["skipped_periods"].as_u64().unwrap() <= steps + 1);
    let rows = std::fs::read_to_string(out.join("trace.csv")).unwrap().lines().count() as u64 - 1;
    assert_eq!(rows + sv["missing_rows"].as_u64().unwrap(), steps + 1);
    assert_eq!(s["stopped"], true);
    assert_eq!(s["locked_wheel_events"], 0);
    assert_clean(&prefix);
    let _ = std::fs::remove_dir_all(&dir);
}

/// The scheduling policy and real-time priority of a stage process (`/proc/PID/stat` fields 41
/// and 40) once it has set them: when its second thread (the signal handler's, started after
/// the scheduling) runs (field 20).
fn scheduling(pid: i32) -> Option<(u32, u32)> {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    let fields: Vec<&str> = stat[stat.rfind(')')? + 2..].split_whitespace().collect();
    let threads: u32 = fields.get(17)?.parse().ok()?;
    (threads >= 2).then_some(())?;
    Some((fields.get(38)?.parse().ok()?, fields.get(37)?.parse().ok()?))
}

/// In realtime mode the stages run at their `services.STAGE.fifo_priority` (SCHED_FIFO: by
/// default 80 for the plant, 70 for the others), set by each stage process itself, where this
/// machine permits it, else on the normal scheduler with one warning; in lockstep always on the
/// normal scheduler. The summary records what each stage read back from the kernel, and /proc
/// agrees with it.
#[test]
fn realtime_stages_run_sched_fifo_where_permitted_and_lockstep_ones_do_not() {
    const SCHED_FIFO: u32 = 1;
    let permitted = Command::new("chrt").args(["-f", "80", "true"]).output().is_ok_and(|o| o.status.success());
    let dir = scratch("fifo");
    let brief = brief_config(&dir);
    // lockstep: the default stop (about a second), so that its stages live long enough to be read
    for (mode, cfg) in [("realtime", Some(&brief)), ("lockstep", None)] {
        let prefix = format!("ff{}{}", std::process::id(), &mode[..1]);
        let out = dir.join(mode);
        let mut extra = vec!["--mode", mode];
        if let Some(c) = cfg {
            extra.extend(["--config", c.to_str().unwrap()]);
        }
        let child = spawn_run(&prefix, &out, &extra);
        let mut seen = std::collections::HashMap::new();
        let started = wait_until(Duration::from_secs(20), || {
            for (name, pid) in stage_pids(&prefix) {
                if let Some(s) = scheduling(pid) {
                    seen.entry(name).or_insert(s);
                }
            }
            seen.len() == 4
        });
        let o = child.wait_with_output().unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(started, "{mode}: the four stages start: {seen:?}\n{err}");
        completed(mode, &o, &out);
        let s = summary(&out);
        let stages = s["services"]["stages"].as_array().unwrap();
        for (name, priority) in [("plant", 80), ("estimator", 70), ("identifier", 70), ("nmpc", 70)] {
            let want = if mode == "realtime" && permitted { (SCHED_FIFO, priority) } else { (0, 0) };
            assert_eq!(seen[name], want, "{mode}: {name} (policy, priority) in /proc");
            let st = stages.iter().find(|x| x["stage"] == name).unwrap();
            let recorded = (st["policy"].as_str().unwrap(), st["priority"].as_u64().unwrap() as u32);
            assert_eq!(
                recorded,
                (if want.0 == SCHED_FIFO { "fifo" } else { "other" }, want.1),
                "{mode}: {name} in the summary"
            );
        }
        if mode == "realtime" && !permitted {
            assert_eq!(err.matches("SCHED_FIFO is not permitted").count(), 1, "one warning: {err}");
        }
        assert_clean(&prefix);
    }
    let _ = std::fs::remove_dir_all(&dir);
}
