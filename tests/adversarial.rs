//! Supervision under faults nobody scripted, with real processes: a replacement killed as soon as
//! it starts, stages killed while the run starts, external SIGKILLs at random wall times (lockstep
//! and realtime), the supervisor killed, an intruder publisher, prefixes in use or overlapping,
//! values the run cannot honour, Ctrl-C while the stages start. What is asserted: the stop
//! completes (or, for the supervisor's death, everything goes), no wheel locks, the trace has no
//! gap, no intruder torque is applied, nothing is left behind; never a time.

use crate::common;
use common::*;
use rand::{Rng, SeedableRng};
use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

/// `antiskid run` of `cfg` in `mode`, once its four stages have started.
fn start_run(prefix: &str, out: &Path, mode: &str, cfg: &Path) -> Child {
    let child = spawn_run(prefix, out, &["--mode", mode, "--config", cfg.to_str().unwrap()]);
    assert!(wait_until(Duration::from_secs(20), || stage_pids(prefix).len() == 4), "the stages start");
    child
}

/// [`start_run`] with the supervisor's debug log read, once the stop has reached its first
/// surface change (in the middle of the stop).
fn start_run_into_the_stop(prefix: &str, out: &Path, mode: &str, cfg: &Path) -> (Child, Log) {
    let mut child =
        spawn_run(prefix, out, &["--mode", mode, "--config", cfg.to_str().unwrap(), "--log-level", "debug"]);
    let log = Log::of(&mut child);
    assert!(wait_until(Duration::from_secs(20), || stage_pids(prefix).len() == 4), "the stages start");
    assert!(log.wait_for(SURFACE_CHANGE, Duration::from_secs(120)), "the stop reaches its first surface change");
    (child, log)
}

/// [`finish`] for a run whose log `log` read; the output's stderr is the log.
fn finish_logged(child: Child, log: Log, limit: Duration, what: &str) -> std::process::Output {
    let mut o = finish(child, limit, what);
    o.stderr = log.text().into_bytes();
    o
}

/// Wait for the run to end (at most `limit`: a run that does not end has deadlocked).
fn finish(mut child: Child, limit: Duration, what: &str) -> std::process::Output {
    let t0 = Instant::now();
    while child.try_wait().unwrap().is_none() {
        if t0.elapsed() > limit {
            let _ = child.kill();
            let out = child.wait_with_output().unwrap();
            panic!(
                "{what}: the run did not end within {limit:?} (deadlock?)\n{}",
                String::from_utf8_lossy(&out.stderr)
            );
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    child.wait_with_output().unwrap()
}

/// The stop completed, no wheel locked, every step is in the trace; its summary.
fn assert_stopped(what: &str, out: &Path) -> serde_json::Value {
    let s = summary(out);
    assert_complete(what, out, &s);
    s
}

fn restarts(s: &serde_json::Value, stage: &str) -> u64 {
    let st = s["services"]["stages"].as_array().unwrap();
    st.iter().find(|x| x["stage"] == stage).unwrap()["restarts"].as_u64().unwrap()
}

fn pid_of(prefix: &str, stage: &str) -> Option<i32> {
    stage_pids(prefix).into_iter().find(|(n, _)| n == stage).map(|(_, p)| p)
}

/// Each stage is killed, and its replacement killed again within a few milliseconds of its
/// start; the policy restarts it a third time and the stop completes.
#[test]
fn a_replacement_killed_as_it_starts_is_restarted_again() {
    let dir = scratch("replacement");
    let cfg = short_config(&dir);
    for stage in ["nmpc", "estimator", "identifier", "plant"] {
        let prefix = format!("rp{}{}", std::process::id(), &stage[..3]);
        let out = dir.join(stage);
        // at 5 s of the 11.4-s stop: a lockstep run reaches 0.5 s within a tenth of a second of
        // wall time, and a loaded test thread once saw the nmpc's first process only after its
        // replacement had started (so it waited for a third for ever); 5 s leaves about a second
        let kill = format!("{stage}@5.0");
        let child =
            spawn_run(&prefix, &out, &["--mode", "lockstep", "--config", cfg.to_str().unwrap(), "--kill", &kill]);
        // the first process, then the first replacement, killed the moment it appears
        let first =
            wait_until(Duration::from_secs(20), || pid_of(&prefix, stage).is_some()).then(|| pid_of(&prefix, stage));
        let first = first.flatten().expect("the stage starts");
        let replaced = wait_until(Duration::from_secs(30), || pid_of(&prefix, stage).is_some_and(|p| p != first));
        if !replaced {
            // the run's own account of it (a stall, or a first process the test never saw)
            let o = finish(child, Duration::from_secs(1), stage);
            panic!("{stage}: no replacement of PID {first} appeared\n{}", String::from_utf8_lossy(&o.stderr));
        }
        sigkill(pid_of(&prefix, stage).unwrap());
        let o = finish(child, Duration::from_secs(60), stage);
        let log = String::from_utf8_lossy(&o.stderr);
        assert!(o.status.success(), "{stage}: {log}");
        let s = summary(&out);
        let fault = &s["services"]["faults"][0];
        // (a clean-clone CI run once saw four deaths here for the test's two kills, every
        // replacement dead before it was ready, and the fallback law then locked the wheels;
        // each death is logged with its cause, shown on a failure)
        eprintln!(
            "{stage}: {} restarts, {} steps down, {}",
            restarts(&s, stage),
            s["services"]["down_steps"],
            fault["outcome"]
        );
        assert_complete(&format!("{stage}: {}\n{log}", s["services"]), &out, &s);
        assert!(restarts(&s, stage) >= 2, "{stage}: {}\n{log}", s["services"]);
        assert_clean(&prefix);
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// Every stage's first process is killed before it is ready: each is restarted and the stop runs.
#[test]
fn stages_killed_while_the_run_starts_are_restarted() {
    let dir = scratch("startup");
    let cfg = short_config(&dir);
    let prefix = format!("su{}", std::process::id());
    let out = dir.join("out");
    let child = spawn_run(&prefix, &out, &["--mode", "lockstep", "--config", cfg.to_str().unwrap()]);
    let mut killed = std::collections::BTreeSet::new();
    wait_until(Duration::from_secs(20), || {
        for (name, pid) in stage_pids(&prefix) {
            if killed.insert(name) {
                sigkill(pid);
            }
        }
        killed.len() == 4
    });
    assert_eq!(killed.len(), 4, "{killed:?}");
    let o = finish(child, Duration::from_secs(60), "start-up kills");
    // the deaths were nobody's injection: a degraded stop, exit 3
    assert!(completed("start-up kills", &o, &out), "the deaths are not in services.degraded_why");
    let s = assert_stopped("start-up kills", &out);
    for stage in ["plant", "estimator", "identifier", "nmpc"] {
        assert!(restarts(&s, stage) >= 1, "{stage}: {}", s["services"]);
    }
    assert_clean(&prefix);
    let _ = std::fs::remove_dir_all(&dir);
}

/// SIGKILLs of random stages at random wall times, whatever each was doing: the run never
/// deadlocks, the stop completes, nothing is left.
fn random_kills(mode: &str, seed: u64, kills: usize) {
    let dir = scratch(&format!("random-{mode}-{seed}"));
    let cfg = short_config(&dir);
    let prefix = format!("rk{}{}{seed}", std::process::id(), &mode[..1]);
    let out = dir.join("out");
    let child = start_run(&prefix, &out, mode, &cfg);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    for _ in 0..kills {
        std::thread::sleep(Duration::from_millis(rng.random_range(20..250)));
        let pids = stage_pids(&prefix);
        if pids.is_empty() {
            break;
        }
        sigkill(pids[rng.random_range(0..pids.len())].1);
    }
    let o = finish(child, Duration::from_secs(90), mode);
    assert!(
        completed(&format!("{mode} seed {seed}"), &o, &out),
        "{mode} seed {seed}: the kills did not degrade the stop"
    );
    assert_stopped(&format!("{mode} seed {seed}"), &out);
    assert_clean(&prefix);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn random_external_kills_never_deadlock_lockstep() {
    for seed in [1, 2] {
        random_kills("lockstep", seed, 5);
    }
}

#[test]
fn random_external_kills_in_realtime_leave_the_stop_complete() {
    random_kills("realtime", 3, 4);
}

/// Realtime: the plant killed three times, each replacement a few rows after it has resumed.
/// Every replacement resumes from the snapshot its start names (a replacement that missed the
/// snapshot and began a new stop sent the trace back to t = 0.02 s in 4 of 5 such runs).
#[test]
fn realtime_plant_replacements_resume_where_the_last_one_stopped() {
    let dir = scratch("plant-replacements");
    let cfg = short_config(&dir);
    let prefix = format!("rr{}", std::process::id());
    let out = dir.join("out");
    let child = start_run(&prefix, &out, "realtime", &cfg);
    for ms in [100, 250, 80] {
        std::thread::sleep(Duration::from_millis(ms));
        if let Some(p) = pid_of(&prefix, "plant") {
            sigkill(p);
        }
        wait_until(Duration::from_secs(10), || pid_of(&prefix, "plant").is_some());
    }
    let o = finish(child, Duration::from_secs(90), "plant replacements");
    assert!(completed("plant replacements", &o, &out));
    let s = assert_stopped("plant replacements", &out);
    assert!(restarts(&s, "plant") >= 2, "{}", s["services"]);
    assert_clean(&prefix);
    let _ = std::fs::remove_dir_all(&dir);
}

/// In lockstep a plant killed at any moment resumes from its snapshot and noise state: the trace
/// is the one of the same stop without the kills, bit for bit, with sensor noise on.
#[test]
fn a_killed_plant_resumes_where_it_was_noise_included() {
    let dir = scratch("plant-resume");
    let cfg = dir.join("noisy.toml");
    let text = std::fs::read_to_string(short_config(&dir)).unwrap();
    std::fs::write(&cfg, text + "[sensors.noise]\nenabled = true\nseed = 11\n").unwrap();
    let sim = dir.join("sim");
    let o = antiskid(&["simulate", "--config", cfg.to_str().unwrap(), "--out", sim.to_str().unwrap(), "--quiet"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let prefix = format!("pr{}", std::process::id());
    let out = dir.join("run");
    let child = start_run(&prefix, &out, "lockstep", &cfg);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
    for _ in 0..3 {
        std::thread::sleep(Duration::from_millis(rng.random_range(100..300)));
        if let Some(p) = pid_of(&prefix, "plant") {
            sigkill(p);
        }
        wait_until(Duration::from_secs(10), || pid_of(&prefix, "plant").is_some());
    }
    let o = finish(child, Duration::from_secs(60), "plant kills");
    assert!(completed("plant kills", &o, &out));
    let s = assert_stopped("plant kills", &out);
    assert!(restarts(&s, "plant") >= 1, "{}", s["services"]);
    assert!(same_trace(&sim, &out), "the resumed plant's trace differs from the stop without kills");
    assert_clean(&prefix);
    let _ = std::fs::remove_dir_all(&dir);
}

/// A SIGKILLed supervisor takes its stages with it (parent-death signal) within 1 s; the next
/// run, whatever its prefix, removes what the dead run left, and `antiskid clean` does it on
/// demand and lists it.
#[test]
fn the_stages_die_with_the_supervisor_and_the_next_run_or_clean_removes_the_rest() {
    let dir = scratch("supervisor-death");
    let cfg = short_config(&dir);
    let kill_supervisor = |prefix: &str, mode: &str| {
        // --force: the second run into the same directory replaces the first, killed one
        let args = ["--mode", mode, "--config", cfg.to_str().unwrap(), "--force", "--log-level", "debug"];
        let mut child = spawn_run(prefix, &dir.join(prefix), &args);
        let log = Log::of(&mut child);
        assert!(wait_until(Duration::from_secs(20), || stage_pids(prefix).len() == 4), "the stages start");
        assert!(log.wait_for(SURFACE_CHANGE, Duration::from_secs(120)), "{mode}: the stop reaches a surface change");
        sigkill(child.id() as i32);
        let _ = child.wait();
        assert!(
            wait_until(Duration::from_secs(1), || processes_of(prefix).is_empty()),
            "{mode}: orphans 1 s after the supervisor's death: {:?}",
            processes_of(prefix)
        );
    };
    let dead = format!("sd{}", std::process::id());
    kill_supervisor(&dead, "realtime");
    let next = format!("sn{}", std::process::id());
    let o = run_stop("lockstep", &cfg, &next, &dir.join("next"), &[]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert_clean(&dead);
    assert_clean(&next);
    // a run another test starts meanwhile removes dead runs too (it once did, between the kill
    // and `clean`): `clean` must list the dead run in one of three tries, and each try leaves
    // nothing of it
    let mut listed = false;
    for _ in 0..3 {
        kill_supervisor(&dead, "lockstep");
        let o = antiskid(&["clean"]);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        assert_clean(&dead);
        listed = String::from_utf8_lossy(&o.stdout).contains(&dead);
        if listed {
            break;
        }
    }
    assert!(listed, "`antiskid clean` never listed the dead run {dead}");
    let _ = std::fs::remove_dir_all(&dir);
}

/// The process of [`a_foreign_node_that_joins_mid_stop_is_booked_and_killed`]: with
/// `ANTISKID_INTRUDE` set to a run prefix, it makes a node in that run's domain and stays (the
/// supervisor should kill it); otherwise it does nothing.
#[test]
#[ignore = "run by a_foreign_node_that_joins_mid_stop_is_booked_and_killed as its intruder"]
fn intruder_process() {
    let Ok(prefix) = std::env::var("ANTISKID_INTRUDE") else { return };
    let domain = antiskid_runtime::Domain::new(&prefix).expect("the run's domain");
    let _node = domain.node("intruder").expect("a node in the run's domain");
    std::thread::sleep(Duration::from_secs(60));
}

/// A foreign process whose node joins the run's domain in the middle of a realtime stop (and
/// stays: it opens no port) is seen by the supervisor, booked as an intruder and killed, and the
/// stop completes untouched. The supervisor lists the nodes when the domain's node directory
/// changes (inotify), not on a timer.
#[test]
fn a_foreign_node_that_joins_mid_stop_is_booked_and_killed() {
    let dir = scratch("foreign-node");
    let cfg = short_config(&dir);
    let prefix = format!("fn{}", std::process::id());
    let out = dir.join("run");
    let (child, log) = start_run_into_the_stop(&prefix, &out, "realtime", &cfg);
    let mut intruder = Command::new(std::env::current_exe().unwrap())
        .args(["--exact", "adversarial::intruder_process", "--ignored", "--nocapture"])
        .env("ANTISKID_INTRUDE", &prefix)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let ipid = intruder.id();
    let o = finish_logged(child, log, Duration::from_secs(60), "foreign node");
    let log = String::from_utf8_lossy(&o.stderr);
    assert!(completed("foreign node", &o, &out), "the intruder is not in services.degraded_why");
    assert!(!log.contains("listed every"), "the node directory was not watched: {log}");
    let status = intruder.wait().unwrap();
    use std::os::unix::process::ExitStatusExt;
    assert_eq!(status.signal(), Some(9), "the intruder was not killed: {status:?}");
    let s = assert_stopped("foreign node", &out);
    let faults = s["services"]["faults"].as_array().unwrap();
    let booked =
        faults.iter().find(|f| f["kind"] == "intruder").unwrap_or_else(|| panic!("no intruder booked: {faults:?}"));
    assert!(booked["detected_by"].as_str().unwrap().contains(&format!("PID {ipid}")), "{booked}");
    assert_eq!(booked["outcome"], "killed (SIGKILL)");
    assert_clean(&prefix);
}

/// A second controller started into a running stop with a full-torque config cannot publish a
/// torque; the run's own NMPC is not touched, and the lockstep trace is that of `simulate`.
#[test]
fn an_intruder_cannot_command_the_brakes() {
    let dir = scratch("intruder");
    let cfg = short_config(&dir);
    let sim = dir.join("sim");
    let o = antiskid(&["simulate", "--config", cfg.to_str().unwrap(), "--out", sim.to_str().unwrap(), "--quiet"]);
    assert!(o.status.success());
    let evil = dir.join("evil.toml");
    std::fs::write(&evil, "[controller]\nname = \"constant\"\n[controller.constant]\nsurface = \"dry\"\n").unwrap();
    let prefix = format!("in{}", std::process::id());
    let out = dir.join("run");
    let (child, log) = start_run_into_the_stop(&prefix, &out, "lockstep", &cfg);
    let intruder = Command::new(env!("CARGO_BIN_EXE_antiskid"))
        .args(["stage", "nmpc", "--mode", "lockstep", "--prefix", &prefix, "--config", evil.to_str().unwrap()])
        .output()
        .unwrap();
    assert!(!intruder.status.success(), "the intruder ran: {}", String::from_utf8_lossy(&intruder.stderr));
    let o = finish_logged(child, log, Duration::from_secs(60), "intruder");
    // (degraded, exit 3, where the supervisor saw the intruder's node before it gave up)
    completed("intruder", &o, &out);
    let s = assert_stopped("intruder", &out);
    assert_eq!(restarts(&s, "nmpc"), 0, "the run's NMPC was touched: {}", s["services"]);
    assert!(same_trace(&sim, &out), "an intruder changed the stop");
    assert_clean(&prefix);
    let _ = std::fs::remove_dir_all(&dir);
}

/// A prefix in use is refused before anything is touched; a prefix that merely starts the same
/// runs beside it; the longest allowed prefix runs, one character more is refused.
#[test]
fn prefixes_in_use_are_refused_and_runs_stay_apart() {
    let dir = scratch("prefixes");
    let cfg_path = short_config(&dir);
    let cfg = cfg_path.to_str().unwrap();
    let a = format!("px{}", std::process::id());
    // a realtime run of 4 s, long enough for the two runs beside it to start while it is alive
    let (first, first_log) = start_run_into_the_stop(&a, &dir.join("a"), "realtime", &brief_config(&dir));
    // while it runs, every file of its domain is owner-only
    assert_owner_only(&a);
    let again =
        antiskid(&["run", "--prefix", &a, "--config", cfg, "--out", dir.join("b").to_str().unwrap(), "--quiet"]);
    assert_eq!(again.status.code(), Some(2), "{}", String::from_utf8_lossy(&again.stderr));
    assert!(String::from_utf8_lossy(&again.stderr).contains("in use"), "{}", String::from_utf8_lossy(&again.stderr));
    assert!(!dir.join("b").join("trace.csv").exists());
    let beside = format!("{a}-1");
    let o = antiskid(&[
        "run",
        "--mode",
        "lockstep",
        "--prefix",
        &beside,
        "--config",
        cfg,
        "--out",
        dir.join("c").to_str().unwrap(),
        "--quiet",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert_clean(&beside);
    let o = finish_logged(first, first_log, Duration::from_secs(60), "the first run");
    completed("the first run", &o, &dir.join("a"));
    assert_stopped("first run", &dir.join("a"));
    assert_clean(&a);
    let longest = format!("l{}", "x".repeat(19));
    let o = antiskid(&[
        "run",
        "--mode",
        "lockstep",
        "--prefix",
        &longest,
        "--config",
        cfg,
        "--out",
        dir.join("d").to_str().unwrap(),
        "--quiet",
    ]);
    assert!(o.status.success(), "a prefix of 20 characters: {}", String::from_utf8_lossy(&o.stderr));
    assert_clean(&longest);
    for bad in [format!("{longest}y"), "with_underscore".to_string()] {
        let o = antiskid(&["run", "--prefix", &bad, "--quiet"]);
        assert_eq!(o.status.code(), Some(2), "{bad}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// No group or other access to any file, directory or shared-memory segment of run `prefix`.
fn assert_owner_only(prefix: &str) {
    use std::os::unix::fs::PermissionsExt;
    fn walk(p: &Path, out: &mut Vec<(String, u32)>) {
        let Ok(m) = std::fs::symlink_metadata(p) else { return };
        out.push((p.display().to_string(), m.permissions().mode()));
        if m.is_dir() {
            for e in std::fs::read_dir(p).into_iter().flatten().flatten() {
                walk(&e.path(), out);
            }
        }
    }
    let mut entries = Vec::new();
    let dir = antiskid_runtime::domain::runtime_dir_path();
    walk(&dir.join(prefix), &mut entries);
    walk(&dir.join(format!("{prefix}.lock")), &mut entries);
    for f in shm_of(prefix) {
        walk(Path::new(&format!("/dev/shm/{f}")), &mut entries);
    }
    assert!(entries.len() > 10, "the run's files: {entries:?}");
    let open: Vec<&(String, u32)> = entries.iter().filter(|(_, m)| m & 0o077 != 0).collect();
    assert!(open.is_empty(), "files with group or other access: {open:?}");
}

/// Values the run cannot honour are refused with exit 2 before anything starts.
#[test]
fn values_the_run_cannot_honour_are_refused_up_front() {
    let dir = scratch("extremes");
    for (text, key) in [
        ("[services]\nheartbeat_timeout_ms = 1e300\n", "services.heartbeat_timeout_ms"),
        ("[services]\nstall_timeout_ms = 1e300\n", "services.stall_timeout_ms"),
        ("[services.nmpc]\nrestart_delay_ms = 1e300\n", "services.nmpc.restart_delay_ms"),
        ("[simulation]\ncontrol_period_s = 1e-7\n", "simulation.control_period_s"),
        ("[simulation]\nmax_time_s = 1e9\n", "simulation.max_time_s"),
        ("[aircraft]\nmass_kg = 1e308\n", "aircraft"),
    ] {
        let f = dir.join("x.toml");
        std::fs::write(&f, text).unwrap();
        let o = antiskid(&["check-config", f.to_str().unwrap()]);
        assert_eq!(o.status.code(), Some(2), "{text}");
        assert!(String::from_utf8_lossy(&o.stderr).contains(key), "{text}: {}", String::from_utf8_lossy(&o.stderr));
    }
    let prefix = format!("ex{}", std::process::id());
    for args in [vec!["--kill", "nmpc@1e9"], vec!["--hang", "nmpc@2.3+1e300"], vec!["--out", "/proc/antiskid-out"]] {
        let mut a = vec!["run", "--prefix", &prefix, "--quiet"];
        a.extend(args.iter());
        let o = antiskid(&a);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {}", String::from_utf8_lossy(&o.stderr));
        assert_clean(&prefix);
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// Ctrl-C while the stages are still starting: exit 130, a summary that says so, nothing left.
#[test]
fn ctrl_c_while_the_stages_start_exits_130_and_leaves_nothing() {
    use nix::sys::signal::{Signal, kill};
    let dir = scratch("early-ctrlc");
    let prefix = format!("ec{}", std::process::id());
    let out = dir.join("out");
    let child = spawn_run(&prefix, &out, &["--mode", "lockstep"]);
    assert!(wait_until(Duration::from_secs(20), || !stage_pids(&prefix).is_empty()));
    kill(nix::unistd::Pid::from_raw(child.id() as i32), Signal::SIGINT).unwrap();
    let o = finish(child, Duration::from_secs(10), "early Ctrl-C");
    assert_eq!(o.status.code(), Some(130), "{}", String::from_utf8_lossy(&o.stderr));
    assert_eq!(summary(&out)["interrupted"], true);
    assert_clean(&prefix);
    let _ = std::fs::remove_dir_all(&dir);
}

/// A stage killed between creating one of its shared-memory segments and sizing it (the
/// moment a replacement killed as it starts can die at) leaves an empty, write-only segment.
/// iceoryx2 0.10's stale-resource cleanup then waits for that segment to be sized, without end
/// (its open retries a zero-size mapping with no timeout), so the supervisor that cleaned up
/// after the death hung: a lockstep run hung for 42 minutes until the segment was removed by
/// hand. Here the segment is made on purpose, beside the identifier's own connections (an
/// empty, write-only connection to each port it receives on, from a sender that does not
/// exist), and the identifier is killed: the supervisor removes the abandoned segments (no
/// process has them open), cleans up, restarts the identifier and the stop completes.
#[test]
fn an_abandoned_empty_segment_does_not_hang_the_cleanup() {
    use std::os::unix::fs::{OpenOptionsExt, PermissionsExt};
    let dir = scratch("abandoned");
    let cfg = short_config(&dir);
    let prefix = format!("ab{}", std::process::id());
    let out = dir.join("out");
    let child = start_run(&prefix, &out, "lockstep", &cfg);
    let pid = pid_of(&prefix, "identifier").expect("the identifier runs");
    // the identifier's connections: `<domain><hash>_<sender port>_<receiver port>.connection`
    let connections = || -> Vec<String> {
        let Ok(fds) = std::fs::read_dir(format!("/proc/{pid}/fd")) else { return Vec::new() };
        fds.flatten()
            .filter_map(|fd| std::fs::read_link(fd.path()).ok())
            .filter_map(|t| t.file_name().map(|n| n.to_string_lossy().into_owned()))
            .filter(|n| n.ends_with(".connection"))
            .collect()
    };
    assert!(wait_until(Duration::from_secs(20), || !connections().is_empty()), "the identifier connects");
    std::thread::sleep(Duration::from_millis(200));
    let mut made = Vec::new();
    for name in connections() {
        let stem = name.strip_suffix(".connection").unwrap();
        let mut parts = stem.rsplitn(3, '_');
        let (Some(receiver), Some(_sender), Some(head)) = (parts.next(), parts.next(), parts.next()) else { continue };
        let fake = format!("/dev/shm/{head}_1_{receiver}.connection");
        if !made.contains(&fake) {
            std::fs::OpenOptions::new().write(true).create_new(true).mode(0o200).open(&fake).unwrap();
            std::fs::set_permissions(&fake, std::fs::Permissions::from_mode(0o200)).unwrap();
            made.push(fake);
        }
    }
    assert!(!made.is_empty(), "the identifier has no connection open");
    sigkill(pid);
    let o = finish(child, Duration::from_secs(60), "abandoned segment");
    let log = String::from_utf8_lossy(&o.stderr);
    assert!(completed("abandoned segment", &o, &out), "{log}");
    let s = summary(&out);
    assert_complete("abandoned segment", &out, &s);
    assert!(restarts(&s, "identifier") >= 1, "{}\n{log}", s["services"]);
    assert!(made.iter().all(|f| !Path::new(f).exists()), "left: {made:?}");
    assert_clean(&prefix);
    let _ = std::fs::remove_dir_all(&dir);
}
