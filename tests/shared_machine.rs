//! A run on a machine other users share (issue "Safe on a shared machine"): the per-user
//! runtime directory and what it refuses, links that are never followed, a second user beside
//! the first, shutdown signals, output directories that cannot be written or hold an earlier run,
//! the provenance of a run, and terminal output that fails.

use crate::common;

use common::*;
use std::os::unix::fs::{MetadataExt, PermissionsExt};
use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};

/// An XDG runtime directory of the test's own (a short path: a run's socket paths must fit 108
/// bytes), 0700.
fn xdg(tag: &str) -> PathBuf {
    let dir = PathBuf::from(format!("/tmp/asx{}{tag}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::set_permissions(&dir, std::fs::Permissions::from_mode(0o700)).unwrap();
    dir
}

fn antiskid_in(xdg: &Path, args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_antiskid")).env("XDG_RUNTIME_DIR", xdg).args(args).output().expect("run antiskid")
}

fn lockstep_args<'a>(cfg: &'a Path, prefix: &'a str, out: &'a Path) -> Vec<&'a str> {
    let (cfg, out) = (cfg.to_str().unwrap(), out.to_str().unwrap());
    vec!["run", "--mode", "lockstep", "--config", cfg, "--prefix", prefix, "--out", out, "--quiet"]
}

/// Whether another user can reach `path`: every directory above it searchable by others.
fn reachable_by_others(path: &Path) -> bool {
    path.ancestors().skip(1).all(|d| std::fs::metadata(d).is_ok_and(|m| m.mode() & 0o001 != 0))
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// What a file or directory looks like: its mode, size and (for a file) content, or its entries.
fn snapshot(p: &Path) -> String {
    let m = std::fs::symlink_metadata(p).expect("the victim");
    let inside = if m.is_dir() {
        let mut names: Vec<String> =
            std::fs::read_dir(p).unwrap().flatten().map(|e| e.file_name().to_string_lossy().into_owned()).collect();
        names.sort();
        names.join(",")
    } else {
        String::from_utf8_lossy(&std::fs::read(p).unwrap()).into_owned()
    };
    format!("{:o} {} {inside}", m.mode(), m.len())
}

/// Links to a file and a directory outside, planted in the runtime directory and in /dev/shm
/// under the names of a dead run's lock file, root directory and shared memory, survive
/// `antiskid clean` and a run (which cleans dead runs first) untouched: the links are removed
/// as links, nothing they point at is opened, truncated, written or emptied.
#[test]
fn planted_links_survive_clean_and_run() {
    let scratch = scratch("links");
    let victim_file = scratch.join("victim.txt");
    let victim_dir = scratch.join("victim-dir");
    std::fs::write(&victim_file, "precious\n").unwrap();
    std::fs::create_dir_all(&victim_dir).unwrap();
    std::fs::write(victim_dir.join("keep.txt"), "keep\n").unwrap();
    let before = (snapshot(&victim_file), snapshot(&victim_dir));
    let xdg = xdg("links");
    let rt = xdg.join("antiskid");
    let uid = nix::unistd::geteuid().as_raw();
    for round in ["clean", "run"] {
        // the runtime directory must exist (0700, ours) for links to be planted in it
        std::fs::create_dir_all(&rt).unwrap();
        std::fs::set_permissions(&rt, std::fs::Permissions::from_mode(0o700)).unwrap();
        let planted = [
            (rt.join("dead1.lock"), victim_file.clone()),
            (rt.join("dead1"), victim_dir.clone()),
            (rt.join("dead2"), victim_dir.clone()),
            (PathBuf::from(format!("/dev/shm/antiskid{uid}_dead1_x")), victim_file.clone()),
            (PathBuf::from(format!("/dev/shm/antiskid{uid}_dead2_y")), victim_dir.clone()),
        ];
        // dead2: a real (dead) lock file, so that its shared memory is looked at
        std::fs::write(rt.join("dead2.lock"), "1 1\n").unwrap();
        for (link, target) in &planted {
            let _ = std::fs::remove_file(link);
            std::os::unix::fs::symlink(target, link).unwrap();
        }
        let o = if round == "clean" {
            antiskid_in(&xdg, &["clean"])
        } else {
            let cfg = short_config(&scratch);
            antiskid_in(&xdg, &lockstep_args(&cfg, "links", &scratch.join("out")))
        };
        assert!(o.status.success(), "{round}: {:?} {}", o.status, stderr(&o));
        assert_eq!((snapshot(&victim_file), snapshot(&victim_dir)), before, "{round}: a victim was touched");
        for (link, _) in &planted {
            assert!(std::fs::symlink_metadata(link).is_err(), "{round}: {} is still there", link.display());
        }
        assert!(stderr(&o).contains("symbolic link"), "{round}: the links are reported: {}", stderr(&o));
    }
    let _ = std::fs::remove_dir_all(&xdg);
}

/// A runtime directory another user could use is refused with exit 2 and a line that says what
/// is wrong and how to mend it, before anything starts: one owned by another user, one that is a
/// link, one with group and other access.
#[test]
fn a_runtime_directory_others_could_use_is_refused() {
    let scratch = scratch("foreign");
    let cfg = short_config(&scratch);
    let root = nix::unistd::geteuid().is_root();
    // what the runtime directory is made as, how, and what the refusal must say
    type Case<'a> = (&'a str, Box<dyn Fn(&Path)>, &'a str);
    let mut cases: Vec<Case> = vec![
        ("a link", Box::new(|rt: &Path| std::os::unix::fs::symlink("/tmp", rt).unwrap()), "symbolic link"),
        (
            "mode 0755",
            Box::new(|rt: &Path| {
                std::fs::create_dir(rt).unwrap();
                std::fs::set_permissions(rt, std::fs::Permissions::from_mode(0o755)).unwrap();
            }),
            "chmod 700",
        ),
    ];
    if root {
        cases.push((
            "owned by nobody",
            Box::new(|rt: &Path| {
                std::fs::create_dir(rt).unwrap();
                std::fs::set_permissions(rt, std::fs::Permissions::from_mode(0o700)).unwrap();
                std::os::unix::fs::chown(rt, Some(65534), Some(65534)).unwrap();
            }),
            "belongs to uid 65534",
        ));
    } else {
        eprintln!("skipped the foreign-owned runtime directory: the test cannot chown (not root)");
    }
    for (i, (what, make, says)) in cases.iter().enumerate() {
        let xdg = xdg(&format!("f{i}"));
        make(&xdg.join("antiskid"));
        let prefix = format!("foreign{i}");
        for args in [lockstep_args(&cfg, &prefix, &scratch.join("out")), vec!["clean"]] {
            let o = antiskid_in(&xdg, &args);
            assert_eq!(o.status.code(), Some(2), "{what}, {}: {}", args[0], stderr(&o));
            assert!(stderr(&o).contains(says), "{what}: the message says what is wrong: {}", stderr(&o));
        }
        assert!(shm_of(&prefix).is_empty() && processes_of(&prefix).is_empty(), "{what}: something started");
        let _ = std::fs::remove_file(xdg.join("antiskid"));
        let _ = std::fs::remove_dir_all(&xdg);
    }
}

/// A second, unprivileged user runs with the same prefix at the same time as the first, each in
/// a runtime directory of their own; neither sees the other. Needs root to switch users (skipped
/// with a message otherwise, or where the unprivileged user cannot reach the executable).
#[test]
fn a_second_user_runs_beside_the_first() {
    if !nix::unistd::geteuid().is_root() {
        eprintln!("skipped: switching to a second user needs root");
        return;
    }
    let exe = Path::new(env!("CARGO_BIN_EXE_antiskid"));
    if !reachable_by_others(exe) {
        eprintln!("skipped: uid 65534 cannot reach {}", exe.display());
        return;
    }
    let scratch = scratch("second");
    std::fs::set_permissions(&scratch, std::fs::Permissions::from_mode(0o755)).unwrap();
    let cfg = short_config(&scratch);
    std::fs::set_permissions(&cfg, std::fs::Permissions::from_mode(0o644)).unwrap();
    let theirs = scratch.join("theirs");
    std::fs::create_dir_all(&theirs).unwrap();
    std::os::unix::fs::chown(&theirs, Some(65534), Some(65534)).unwrap();
    let prefix = format!("both{}", std::process::id());
    let spawn = |out: &Path, as_nobody: bool| {
        let mut c = Command::new(exe);
        c.args(lockstep_args(&cfg, &prefix, out))
            .env_remove("XDG_RUNTIME_DIR")
            .stdout(Stdio::null())
            .stderr(Stdio::piped());
        if as_nobody {
            c.uid(65534).gid(65534).env("HOME", "/tmp");
        }
        c.spawn().expect("start a run")
    };
    let second = spawn(&theirs, true);
    let first = spawn(&scratch.join("mine"), false);
    for (who, child) in [("root", first), ("uid 65534", second)] {
        let o = child.wait_with_output().unwrap();
        assert!(o.status.success(), "{who}: {:?} {}", o.status, stderr(&o));
    }
    assert!(same_trace(&scratch.join("mine"), &theirs), "the two users' stops differ");
    let dir = PathBuf::from("/tmp/antiskid-65534");
    assert!(dir.exists() && std::fs::metadata(&dir).unwrap().uid() == 65534, "the second user's runtime directory");
    assert_clean(&prefix);
}

/// Real-time rights work the usual ways, since each stage sets its own SCHED_FIFO: an
/// unprivileged user (uid 65534, no rtprio limit) is refused with `--require-realtime` (exit 2,
/// nothing started, nothing written) and otherwise warned, the summary recording the normal
/// scheduler for every stage; the same user running a copy of the executable given
/// `setcap cap_sys_nice+ep` gets SCHED_FIFO 80 for the plant and 70 for the others, recorded in
/// the summary and `run.toml`. Needs root (to switch users and set the capability) and `setcap`
/// (libcap2-bin; `.ci/run` installs it); skipped with a message otherwise.
#[test]
fn realtime_rights_come_from_a_file_capability_and_can_be_required() {
    if !nix::unistd::geteuid().is_root() {
        eprintln!("skipped: switching to a second user needs root");
        return;
    }
    if Command::new("setcap").arg("-h").output().is_err() {
        eprintln!("skipped: no setcap here (apt-get install libcap2-bin)");
        return;
    }
    let scratch = scratch("rights");
    std::fs::set_permissions(&scratch, std::fs::Permissions::from_mode(0o755)).unwrap();
    if !reachable_by_others(&scratch) {
        eprintln!("skipped: uid 65534 cannot reach {}", scratch.display());
        return;
    }
    let exe = scratch.join("antiskid");
    std::fs::copy(env!("CARGO_BIN_EXE_antiskid"), &exe).unwrap();
    std::fs::set_permissions(&exe, std::fs::Permissions::from_mode(0o755)).unwrap();
    let cfg = scratch.join("short.toml");
    std::fs::write(
        &cfg,
        "scenario = \"rights\"\n[simulation]\ninitial_speed_mps = 8.0\n[[runway.segments]]\nsurface = \"dry\"\n",
    )
    .unwrap();
    std::fs::set_permissions(&cfg, std::fs::Permissions::from_mode(0o644)).unwrap();
    let theirs = scratch.join("theirs");
    std::fs::create_dir_all(&theirs).unwrap();
    std::os::unix::fs::chown(&theirs, Some(65534), Some(65534)).unwrap();
    let prefix = format!("rights{}", std::process::id());
    let run = |out: &Path, require: bool| {
        let mut c = Command::new(&exe);
        c.args(["run", "--config", cfg.to_str().unwrap(), "--prefix", &prefix, "--out", out.to_str().unwrap()])
            .arg("--quiet")
            .env_remove("XDG_RUNTIME_DIR")
            .env("HOME", "/tmp")
            .uid(65534)
            .gid(65534);
        if require {
            c.arg("--require-realtime");
        }
        c.output().expect("run the copy")
    };
    let recorded = |out: &Path| -> Vec<(String, u64)> {
        let s = summary(out);
        s["services"]["stages"]
            .as_array()
            .unwrap()
            .iter()
            .map(|st| (st["policy"].as_str().unwrap().to_string(), st["priority"].as_u64().unwrap()))
            .collect()
    };
    // without the right
    let refused = theirs.join("refused");
    let o = run(&refused, true);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    for says in ["services.require_realtime", "plant (80)", "setcap cap_sys_nice+ep", "rtprio"] {
        assert!(stderr(&o).contains(says), "the refusal says {says}: {}", stderr(&o));
    }
    assert!(!refused.exists(), "the refused run wrote {}", refused.display());
    // uid 65534's shared memory and runtime directory
    let left = || {
        let shm = format!("antiskid65534_{prefix}_");
        let mut left: Vec<String> = std::fs::read_dir("/dev/shm")
            .unwrap()
            .flatten()
            .map(|e| e.file_name().to_string_lossy().into_owned())
            .filter(|n| n.starts_with(&shm))
            .collect();
        left.extend(processes_of(&prefix));
        left.extend(
            ["", ".lock"]
                .map(|t| format!("/tmp/antiskid-65534/{prefix}{t}"))
                .into_iter()
                .filter(|p| Path::new(p).exists()),
        );
        left
    };
    assert!(left().is_empty(), "the refused run started something: {:?}", left());
    let warned = theirs.join("warned");
    let o = run(&warned, false);
    completed("without the right", &o, &warned);
    assert_eq!(stderr(&o).matches("SCHED_FIFO is not permitted").count(), 1, "one warning: {}", stderr(&o));
    assert_eq!(recorded(&warned), vec![("other".to_string(), 0); 4]);
    // with the file capability on the executable
    let o = Command::new("setcap").args(["cap_sys_nice+ep", exe.to_str().unwrap()]).output().unwrap();
    assert!(o.status.success(), "setcap: {}", stderr(&o));
    let granted = theirs.join("granted");
    let o = run(&granted, true);
    completed("with cap_sys_nice", &o, &granted);
    let fifo = |p| ("fifo".to_string(), p);
    assert_eq!(recorded(&granted), vec![fifo(80), fifo(70), fifo(70), fifo(70)]);
    let provenance = std::fs::read_to_string(granted.join("run.toml")).unwrap();
    assert!(
        provenance.contains("# schedulers: plant fifo 80, estimator fifo 70, identifier fifo 70, nmpc fifo 70"),
        "{provenance}"
    );
    assert!(left().is_empty(), "left: {:?}", left());
    let _ = std::fs::remove_dir_all(&scratch);
}

/// A shutdown signal ends a run with 128 + the signal, its partial trace and a summary that
/// names the signal, and books no stage fault: SIGTERM and SIGINT to the whole process group (the
/// stages get it too and exit), SIGHUP to the supervisor alone.
#[test]
fn shutdown_signals_end_a_run_with_their_code_and_no_fault() {
    use nix::sys::signal::{Signal, kill, killpg};
    let scratch = scratch("signals");
    let cfg = short_config(&scratch);
    for (sig, group, code) in [(Signal::SIGTERM, true, 143), (Signal::SIGINT, true, 130), (Signal::SIGHUP, false, 129)]
    {
        let prefix = format!("sig{}{}", std::process::id(), sig as i32);
        let out = scratch.join(sig.as_str());
        let child = Command::new(env!("CARGO_BIN_EXE_antiskid"))
            .args([
                "run",
                "--config",
                cfg.to_str().unwrap(),
                "--prefix",
                &prefix,
                "--out",
                out.to_str().unwrap(),
                "--quiet",
            ])
            .process_group(0)
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        let pid = nix::unistd::Pid::from_raw(child.id() as i32);
        let up = wait_until(std::time::Duration::from_secs(20), || stage_pids(&prefix).len() == 4);
        assert!(up, "{sig}: the stages did not come up");
        // into the stop: rows are being braked
        std::thread::sleep(std::time::Duration::from_millis(500));
        if group {
            killpg(pid, sig).unwrap()
        } else {
            kill(pid, sig).unwrap()
        }
        let o = child.wait_with_output().unwrap();
        assert_eq!(o.status.code(), Some(code), "{sig}: {}", stderr(&o));
        let s = summary(&out);
        assert_eq!(s["interrupted"], true, "{sig}");
        assert_eq!(s["ended_by"], sig.as_str(), "{sig}");
        let faults = s["services"]["faults"].as_array().unwrap();
        assert!(faults.is_empty(), "{sig}: faults booked for a shutdown: {faults:?}");
        assert!(!trace(&out).is_empty(), "{sig}: the partial trace");
        assert_clean(&prefix);
    }
}

/// `--out` is checked before anything starts: one that cannot be written is refused (exit 2), one
/// that holds an earlier run is refused unless `--force`, which removes the earlier run's files
/// first (an old `latency.png` does not stay beside a new trace). Every run writes `run.toml`, and
/// `antiskid simulate --config DIR/run.toml` runs the same stop, bit for bit.
#[test]
fn output_directories_are_checked_first_and_runs_reproduce_from_their_provenance() {
    let scratch = scratch("outdirs");
    let cfg = short_config(&scratch);
    let prefix = format!("out{}", std::process::id());
    let unwritable = if nix::unistd::geteuid().is_root() {
        PathBuf::from("/proc/1")
    } else {
        let d = scratch.join("read-only");
        std::fs::create_dir_all(&d).unwrap();
        std::fs::set_permissions(&d, std::fs::Permissions::from_mode(0o555)).unwrap();
        d
    };
    let o = antiskid(&lockstep_args(&cfg, &prefix, &unwritable));
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("--out"), "{}", stderr(&o));
    assert!(processes_of(&prefix).is_empty());

    let out = scratch.join("run");
    let o = antiskid(&lockstep_args(&cfg, &prefix, &out));
    assert!(o.status.success(), "{}", stderr(&o));
    let provenance = std::fs::read_to_string(out.join("run.toml")).unwrap();
    for key in ["# command:", "# version:", "(git ", "# host:", "# started:"] {
        assert!(provenance.contains(key), "run.toml lacks {key:?}:\n{provenance}");
    }
    let sim = scratch.join("sim");
    let o = antiskid(&[
        "simulate",
        "--config",
        out.join("run.toml").to_str().unwrap(),
        "--out",
        sim.to_str().unwrap(),
        "--quiet",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(same_trace(&out, &sim), "simulate --config run.toml is not the same stop");

    std::fs::write(out.join("latency.png"), "stale").unwrap();
    let o = antiskid(&lockstep_args(&cfg, &prefix, &out));
    assert_eq!(o.status.code(), Some(2), "an earlier run is refused: {}", stderr(&o));
    assert!(stderr(&o).contains("--force"), "{}", stderr(&o));
    assert!(out.join("latency.png").exists(), "a refused run removed nothing");
    let mut args = lockstep_args(&cfg, &prefix, &out);
    args.push("--force");
    let o = antiskid(&args);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(!out.join("latency.png").exists(), "the earlier run's files are removed");
    assert!(out.join("trace.csv").exists() && out.join("summary.json").exists());
    let mode = std::fs::metadata(out.join("trace.csv")).unwrap().mode();
    assert_eq!(mode & 0o044, 0o044, "outputs follow the umask (022 here), not owner-only: {mode:o}");
    assert_clean(&prefix);
}

/// A closed stdout and a full stderr (`/dev/full`) do not stop braking: the stop completes, its
/// files are written, and the exit code (4) says that output was lost.
#[test]
fn closed_terminal_output_does_not_stop_a_stop() {
    let scratch = scratch("closed");
    let cfg = short_config(&scratch);
    let prefix = format!("cl{}", std::process::id());
    let out = scratch.join("out");
    let (reader, writer) = std::io::pipe().unwrap();
    drop(reader);
    let full = std::fs::OpenOptions::new().write(true).open("/dev/full").unwrap();
    let mut args = lockstep_args(&cfg, &prefix, &out);
    args.retain(|a| *a != "--quiet");
    let status = Command::new(env!("CARGO_BIN_EXE_antiskid"))
        .args(&args)
        .stdout(Stdio::from(writer))
        .stderr(Stdio::from(full))
        .status()
        .unwrap();
    assert_eq!(status.code(), Some(4), "{status:?}");
    let s = summary(&out);
    assert_eq!(s["stopped"], true);
    assert_complete("closed output", &out, &s);
    assert_clean(&prefix);
}

/// No file, directory or segment of a run is writable by group or others at any moment,
/// restarts included: a watcher lists the run's files every millisecond through a lockstep stop
/// in which the NMPC and the estimator are killed and restarted. One exception, iceoryx2's: it
/// sets its per-domain `global_mgmt` segment (the node counter) to 0666 explicitly when it creates
/// it (`iceoryx2-cal` `dynamic_storage/posix_shared_memory.rs`, `enable_global_access`), which a
/// umask cannot prevent; the supervisor takes group and other access from it as soon as its own
/// node and the services exist, so it is seen open for the first milliseconds of a run only.
#[test]
fn no_file_of_a_run_is_writable_by_others_at_any_moment() {
    use std::sync::atomic::{AtomicBool, Ordering};
    let scratch = scratch("modes");
    let cfg = short_config(&scratch);
    let prefix = format!("md{}", std::process::id());
    let done = AtomicBool::new(false);
    let (open, seen) = std::thread::scope(|s| {
        let watcher = s.spawn(|| {
            let (mut open, mut seen) = (std::collections::BTreeSet::new(), 0usize);
            let root = antiskid_runtime::domain::runtime_dir_path().join(&prefix);
            let shm = antiskid_runtime::domain::shm_prefix(&prefix);
            while !done.load(Ordering::Relaxed) {
                let mut entries: Vec<PathBuf> = Vec::new();
                let mut stack = vec![root.clone()];
                while let Some(d) = stack.pop() {
                    for e in std::fs::read_dir(&d).into_iter().flatten().flatten() {
                        if e.file_type().is_ok_and(|t| t.is_dir()) {
                            stack.push(e.path());
                        }
                        entries.push(e.path());
                    }
                }
                for e in std::fs::read_dir("/dev/shm").into_iter().flatten().flatten() {
                    if e.file_name().to_string_lossy().starts_with(&shm) {
                        entries.push(e.path());
                    }
                }
                for p in entries {
                    if let Ok(m) = std::fs::symlink_metadata(&p) {
                        seen += 1;
                        let iceoryx2_counter = p.to_string_lossy().ends_with("global_mgmt");
                        if m.mode() & 0o022 != 0 && !m.file_type().is_symlink() && !iceoryx2_counter {
                            open.insert(format!("{} {:o}", p.display(), m.mode() & 0o7777));
                        }
                    }
                }
                std::thread::sleep(std::time::Duration::from_millis(1));
            }
            (open, seen)
        });
        let out = scratch.join("out");
        let mut args = lockstep_args(&cfg, &prefix, &out);
        args.extend(["--kill", "nmpc@0.5,estimator@1.0"]);
        let o = antiskid(&args);
        done.store(true, Ordering::Relaxed);
        assert!(o.status.success(), "{}", stderr(&o));
        watcher.join().unwrap()
    });
    assert!(seen > 100, "the watcher saw {seen} entries");
    assert!(open.is_empty(), "writable by group or others during the run: {open:?}");
    assert_clean(&prefix);
}

/// A same-user process that rewrites the NMPC's torque values in the run's shared memory (the
/// torque service's data segment, headers intact, as the attack did) for chosen steps:
/// every TorqueMsg it finds whose header is valid and names the NMPC's PID gets `value` on
/// all four wheels, for the steps in `steps`, until `stop` is set. Plain file writes through
/// `/dev/shm` land in the pages the plant has mapped. Until it has found the torque segment,
/// and near and in the forged steps, it scans without pause, elsewhere every millisecond.
///
/// With `hold`, the plant's main thread (that PID), the forger does not race the plant: it runs
/// SCHED_FIFO on the CPU it has pinned the plant's thread to, so near and in the forged steps the
/// plant runs only when the forger lets it, and the forger lets it only after a scan that came
/// after it saw the plant runnable (a torque's sample is written before the event that wakes the
/// plant, so that scan has found and rewritten it). Without it, a lockstep plant, woken within
/// microseconds of a publish, wins most races on a loaded machine (CI: 45 of 300 rewritten in
/// time, none in the 1e12 window).
/// Returns how many samples it rewrote.
fn forge_torques(
    prefix: &str,
    nmpc: u32,
    plan: &[(std::ops::Range<u64>, f64)],
    stop: &std::sync::atomic::AtomicBool,
    hold: Option<i32>,
) -> u64 {
    use std::os::unix::fs::FileExt;
    const VALID: u32 = 1;
    let shm = antiskid_runtime::domain::shm_prefix(prefix);
    let mut segments: Vec<std::fs::File> = Vec::new();
    let mut forged = 0;
    let mut buf = Vec::new();
    let u64_at = |b: &[u8], o: usize| u64::from_ne_bytes(b[o..o + 8].try_into().unwrap());
    let u32_at = |b: &[u8], o: usize| u32::from_ne_bytes(b[o..o + 4].try_into().unwrap());
    let mut newest = 0;
    let mut locked = false;
    while !stop.load(std::sync::atomic::Ordering::Relaxed) {
        let near = plan.iter().any(|(r, _)| r.start <= newest + 20 && newest < r.end);
        if locked && !near {
            std::thread::sleep(std::time::Duration::from_millis(1));
        }
        // read before the scan: a plant runnable now was woken by a sample this scan will see
        let plant_runnable = hold.is_some_and(runnable);
        // the data segments, looked for again on every pass (a stage's ports appear as it
        // starts, and a lockstep stop runs its first forged step within a few hundred ms) until
        // the NMPC's torque segment is found; then only that one, to be quick
        if !locked {
            segments = std::fs::read_dir("/dev/shm")
                .unwrap()
                .flatten()
                .filter(|e| {
                    let n = e.file_name().to_string_lossy().into_owned();
                    n.starts_with(&shm) && n.ends_with(".data")
                })
                // not the trace rows' segment (742 kB), whose rows carry the torque's header
                .filter(|e| e.metadata().is_ok_and(|m| m.len() < 64 * 1024))
                .filter_map(|e| std::fs::OpenOptions::new().read(true).write(true).open(e.path()).ok())
                .collect();
        }
        let mut torque_segment = None;
        for (n, f) in segments.iter().enumerate() {
            let Ok(len) = f.metadata().map(|m| m.len() as usize) else { continue };
            buf.resize(len, 0);
            if f.read_exact_at(&mut buf, 0).is_err() {
                continue;
            }
            // a TorqueMsg: Header (step @0, valid @32, pid @36), then CommandBody (step @56,
            // torque_nm @64..96); a heartbeat has its stage and state @56 instead
            for o in (0..len.saturating_sub(96)).step_by(8) {
                if u32_at(&buf, o + 32) != VALID
                    || u32_at(&buf, o + 36) != nmpc
                    || u64_at(&buf, o + 56) != u64_at(&buf, o)
                {
                    continue;
                }
                let step = u64_at(&buf, o);
                newest = newest.max(step);
                torque_segment = Some(n);
                let Some((_, value)) = plan.iter().find(|(r, _)| r.contains(&step)) else { continue };
                let bytes: Vec<u8> = [*value; 4].iter().flat_map(|v| v.to_ne_bytes()).collect();
                if buf[o + 64..o + 96] != bytes[..] && f.write_all_at(&bytes, (o + 64) as u64).is_ok() {
                    forged += 1;
                }
            }
        }
        if let Some(n) = torque_segment.filter(|_| !locked) {
            segments = vec![segments.swap_remove(n)];
            locked = true;
            eprintln!("forger: the NMPC's torque segment found at step {newest}");
        }
        if plant_runnable {
            std::thread::sleep(std::time::Duration::from_micros(20));
        }
    }
    forged
}

/// Whether a thread is runnable (state `R` in `/proc/PID/stat`).
fn runnable(pid: i32) -> bool {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).unwrap_or_default();
    stat.rsplit_once(") ").is_some_and(|(_, rest)| rest.starts_with('R'))
}

/// For [`forge_torques`]'s `hold`: the calling thread to SCHED_FIFO 90 and, with the thread
/// `pid`, to the calling thread's first CPU. Fails without real-time rights.
fn hold_on_one_cpu(pid: i32) -> Result<(), String> {
    use nix::sched::{CpuSet, sched_getaffinity, sched_setaffinity};
    use nix::unistd::Pid;
    antiskid_runtime::sched::set_fifo(90).map_err(|e| e.to_string())?;
    let mine = sched_getaffinity(Pid::from_raw(0)).map_err(|e| e.to_string())?;
    let cpu = (0..CpuSet::count()).find(|&c| mine.is_set(c).unwrap_or(false)).ok_or("no CPU")?;
    let mut one = CpuSet::new();
    one.set(cpu).map_err(|e| e.to_string())?;
    sched_setaffinity(Pid::from_raw(0), &one).map_err(|e| e.to_string())?;
    sched_setaffinity(Pid::from_raw(pid), &one).map_err(|e| e.to_string())
}

/// Forged torques in the real shared memory, lockstep and realtime: a same-user process
/// rewrites the NMPC's torque values in the torque segment to 1e12 N·m for 0.5 s and to the
/// actuator's full 138 kN·m for 1 s on ice. The brake unit's monitor
/// lane refuses them (both rules, counted and booked), no wheel locks, the stop completes, and
/// the run says it was degraded (exit 3: nobody injected a fault by the run's flags). In
/// realtime the plant runs SCHED_FIFO and copies a torque within microseconds of its publish:
/// the forger gets SCHED_FIFO 90 to outrun it where it may (a same-user attacker with real-time
/// rights), and the realtime case is skipped with a message where it may not while the stages
/// have it.
#[test]
fn torques_forged_in_the_shared_memory_are_not_applied() {
    use std::sync::atomic::{AtomicBool, Ordering};
    let scratch = scratch("forged");
    let cfg = short_config(&scratch);
    // steps of 5 ms: 1e12 from 3.5 s to 4 s, T_max from 4.5 s to 5.5 s (both on ice, late
    // enough that the forger has found the torque segment on a loaded machine)
    let plan = [(700..800, 1e12), (900..1100, 138_000.0)];
    for mode in ["lockstep", "realtime"] {
        let prefix = format!("forge{}{}", std::process::id(), &mode[..1]);
        let out = scratch.join(mode);
        let child = spawn_run(&prefix, &out, &["--mode", mode, "--config", cfg.to_str().unwrap()]);
        assert!(
            wait_until(std::time::Duration::from_secs(20), || stage_pids(&prefix).len() == 4),
            "{mode}: the stages start"
        );
        let pid_of = |stage: &str| stage_pids(&prefix).into_iter().find(|(n, _)| n == stage).unwrap().1;
        let (nmpc, plant) = (pid_of("nmpc") as u32, pid_of("plant"));
        let stop = AtomicBool::new(false);
        let (o, forged, fifo) = std::thread::scope(|s| {
            let forger = s.spawn(|| {
                if mode == "lockstep" {
                    let held =
                        hold_on_one_cpu(plant).map_err(|e| eprintln!("lockstep: the forger races the plant: {e}"));
                    (forge_torques(&prefix, nmpc, &plan, &stop, held.ok().map(|_| plant)), held.is_ok())
                } else {
                    let fifo = antiskid_runtime::sched::set_fifo(90).is_ok();
                    (forge_torques(&prefix, nmpc, &plan, &stop, None), fifo)
                }
            });
            let o = child.wait_with_output().unwrap();
            stop.store(true, Ordering::Relaxed);
            let (forged, fifo) = forger.join().unwrap();
            (o, forged, fifo)
        });
        let s = summary(&out);
        let stages_fifo = s["services"]["stages"].as_array().unwrap().iter().any(|st| st["policy"] == "fifo");
        if mode == "realtime" && stages_fifo && !fifo {
            eprintln!(
                "skipped realtime: the stages run SCHED_FIFO and the forger may not, so it cannot outrun the plant"
            );
            completed(mode, &o, &out);
            assert_complete(mode, &out, &s);
            continue;
        }
        eprintln!(
            "{mode}: {forged} samples forged, {} refused ({}), stop {:.2} m, {} lock events",
            s["monitor_refusals"],
            s["monitor_refusals_by_rule"],
            s["stop_distance_m"].as_f64().unwrap(),
            s["locked_wheel_events"]
        );
        assert!(completed(mode, &o, &out), "{mode}: a stop with refused commands is not degraded");
        assert_complete(mode, &out, &s);
        let by_rule = &s["monitor_refusals_by_rule"];
        if mode == "lockstep" && !fifo {
            eprintln!("lockstep: without real-time rights the forger races the plant; not asserted that it won");
        } else {
            assert!(
                by_rule["range"].as_u64().unwrap() >= 1,
                "{mode}: no 1e12 reached the plant ({forged} forged): {by_rule}"
            );
            assert!(
                by_rule["slip"].as_u64().unwrap() >= 1,
                "{mode}: no full torque reached the plant ({forged} forged): {by_rule}"
            );
            let faults = s["services"]["faults"].as_array().unwrap();
            assert!(faults.iter().any(|f| f["kind"] == "command refused"), "{mode}: not booked: {faults:?}");
        }
        // no forged value was applied: the command the unit applied stays within T_max and, in
        // the forged steps, off the forged values
        for r in trace(&out) {
            let step: f64 = r["t_s"].parse().unwrap();
            let k = (step / DT).round() as u64;
            for w in ["lo", "li", "ri", "ro"] {
                let t: f64 = r[&format!("torque_cmd_{w}_nm")].parse().unwrap();
                assert!(t <= 138_000.0 + 1e-6, "{mode}: {t} N·m applied at {step} s");
                if plan.iter().any(|(range, _)| range.contains(&k)) && r["mode"] == "controller" {
                    assert!(t < 137_000.0, "{mode}: the forged full torque was applied at {step} s ({w})");
                }
            }
        }
        assert_clean(&prefix);
    }
    let _ = std::fs::remove_dir_all(&scratch);
}

/// Shared memory too small for a run is refused before anything starts, with a message that
/// names it (exit 2, nothing written, nothing left): a 64 KiB and a 256 KiB /dev/shm (at these
/// sizes a run died of SIGBUS, or ran the whole stop on the fallback law and exited 0). With just
/// the room the check asks for, a run with a killed and restarted stage completes. Each run is
/// in a private mount namespace with its own tmpfs on /dev/shm; needs root (skipped otherwise).
#[test]
fn shared_memory_too_small_for_a_run_is_refused_up_front() {
    if !private_mounts_possible() {
        eprintln!("skipped: a private /dev/shm needs root and unshare");
        return;
    }
    let scratch = scratch("shm");
    let cfg = short_config(&scratch);
    let room = antiskid_runtime::domain::SHM_FREE_NEEDED / 1024 + 64;
    for (kib, fits) in [(64, false), (256, false), (room, true)] {
        let prefix = format!("shm{}k{kib}", std::process::id());
        let out = scratch.join(format!("k{kib}"));
        let mut args = lockstep_args(&cfg, &prefix, &out);
        args.extend(["--kill", "nmpc@0.5"]);
        let o = antiskid_in_private_mounts(&format!("mount -t tmpfs -o size={kib}k,mode=1777 tmpfs /dev/shm"), &args);
        if fits {
            assert!(o.status.success(), "{kib} KiB: {}", stderr(&o));
            assert_complete(&format!("{kib} KiB"), &out, &summary(&out));
        } else {
            assert_eq!(o.status.code(), Some(2), "{kib} KiB: {:?} {}", o.status, stderr(&o));
            for says in ["shared memory", "/dev/shm", "KiB free"] {
                assert!(stderr(&o).contains(says), "{kib} KiB: the message says {says}: {}", stderr(&o));
            }
            assert!(!out.exists(), "{kib} KiB: the refused run wrote {}", out.display());
        }
        // the namespace's /dev/shm went with it; the runtime directory is the host's
        assert_clean(&prefix);
    }
    let _ = std::fs::remove_dir_all(&scratch);
}
