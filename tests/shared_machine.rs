//! A run on a machine other users share (issue "Safe on a shared machine"): the per-user
//! runtime directory and what it refuses, links that are never followed, a second user beside
//! the first, shutdown signals, output directories that cannot be written or hold an earlier run,
//! the provenance of a run, and terminal output that fails.

mod common;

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
    let reachable = exe.ancestors().skip(1).all(|d| std::fs::metadata(d).is_ok_and(|m| m.mode() & 0o001 != 0));
    if !reachable {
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
