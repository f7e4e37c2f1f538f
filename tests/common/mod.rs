//! Helpers of the tests that run the multi-process system with real processes.
#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

pub fn antiskid(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_antiskid")).args(args).output().expect("run antiskid")
}

/// `antiskid run --mode MODE --config CONFIG --prefix PREFIX --out OUT --quiet EXTRA…`.
pub fn run_stop(mode: &str, config: &Path, prefix: &str, out: &Path, extra: &[&str]) -> Output {
    let mut args = vec![
        "run",
        "--mode",
        mode,
        "--config",
        config.to_str().unwrap(),
        "--prefix",
        prefix,
        "--out",
        out.to_str().unwrap(),
        "--quiet",
    ];
    args.extend_from_slice(extra);
    antiskid(&args)
}

/// `antiskid run --prefix PREFIX --out OUT --quiet EXTRA…` started (stdout discarded, stderr
/// piped), not waited for.
pub fn spawn_run(prefix: &str, out: &Path, extra: &[&str]) -> std::process::Child {
    Command::new(env!("CARGO_BIN_EXE_antiskid"))
        .args(["run", "--prefix", prefix, "--out", out.to_str().unwrap(), "--quiet"])
        .args(extra)
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .expect("start antiskid run")
}

/// A run's stderr read line by line in a thread, so that a test waits for what the run logs
/// (`--log-level debug`: each surface change of the runway, the identifier's verdicts, the stages
/// ready) instead of sleeping for a time that is too short on a slow machine and too long on a
/// fast one.
pub struct Log {
    lines: std::sync::mpsc::Receiver<String>,
    reader: std::thread::JoinHandle<String>,
}

impl Log {
    /// Take `child`'s stderr (spawned with it piped).
    pub fn of(child: &mut std::process::Child) -> Self {
        use std::io::BufRead;
        let stderr = child.stderr.take().expect("the run's stderr, piped");
        let (tx, lines) = std::sync::mpsc::channel();
        let reader = std::thread::spawn(move || {
            let mut text = String::new();
            for line in std::io::BufReader::new(stderr).lines().map_while(Result::ok) {
                text += &line;
                text.push('\n');
                let _ = tx.send(line);
            }
            text
        });
        Self { lines, reader }
    }

    /// Wait for a line that contains `pattern`; `guard` is how long a run that never logs it is
    /// given (a guard against a hang, not a measure of speed).
    pub fn wait_for(&self, pattern: &str, guard: std::time::Duration) -> bool {
        let deadline = std::time::Instant::now() + guard;
        while let Some(left) = deadline.checked_duration_since(std::time::Instant::now()) {
            match self.lines.recv_timeout(left) {
                Ok(line) if line.contains(pattern) => return true,
                Ok(_) => {}
                Err(_) => return false,
            }
        }
        false
    }

    /// Everything the run logged, once it has ended.
    pub fn text(self) -> String {
        self.reader.join().expect("the log reader")
    }
}

/// What the supervisor's debug log says when the stop reaches a change of the runway's surface:
/// rows have been braked, and (before the last change) more are to come.
pub const SURFACE_CHANGE: &str = "the runway changes";

pub fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("antiskid-it-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// Shared-memory files of a run prefix.
pub fn shm_of(prefix: &str) -> Vec<String> {
    let domain = antiskid_runtime::domain::shm_prefix(prefix);
    std::fs::read_dir("/dev/shm")
        .map(|it| {
            it.flatten()
                .map(|e| e.file_name().to_string_lossy().into_owned())
                .filter(|n| n.starts_with(&domain))
                .collect()
        })
        .unwrap_or_default()
}

/// Processes whose command line mentions `--prefix PREFIX`.
pub fn processes_of(prefix: &str) -> Vec<String> {
    let mut out = Vec::new();
    for e in std::fs::read_dir("/proc").unwrap().flatten() {
        if let Ok(cmd) = std::fs::read(e.path().join("cmdline")) {
            let args: Vec<String> = cmd.split(|b| *b == 0).map(|a| String::from_utf8_lossy(a).into_owned()).collect();
            if args.windows(2).any(|w| w[0] == "--prefix" && w[1] == prefix) {
                out.push(args.join(" "));
            }
        }
    }
    out
}

pub fn assert_clean(prefix: &str) {
    assert!(shm_of(prefix).is_empty(), "shared memory left: {:?}", shm_of(prefix));
    assert!(processes_of(prefix).is_empty(), "processes left: {:?}", processes_of(prefix));
    let dir = antiskid_runtime::domain::runtime_dir_path();
    assert!(!dir.join(prefix).exists(), "run directory left");
    assert!(!dir.join(format!("{prefix}.lock")).exists(), "lock file left");
}

/// The stage processes of run `prefix`: (stage name, PID).
pub fn stage_pids(prefix: &str) -> Vec<(String, i32)> {
    let mut out = Vec::new();
    for e in std::fs::read_dir("/proc").unwrap().flatten() {
        let Ok(pid) = e.file_name().to_string_lossy().parse::<i32>() else { continue };
        let Ok(cmd) = std::fs::read(e.path().join("cmdline")) else { continue };
        let args: Vec<String> = cmd.split(|b| *b == 0).map(|a| String::from_utf8_lossy(a).into_owned()).collect();
        let ours = args.windows(2).any(|w| w[0] == "--prefix" && w[1] == prefix);
        if let Some(i) = args.iter().position(|a| a == "stage")
            && ours
            && let Some(name) = args.get(i + 1)
        {
            out.push((name.clone(), pid));
        }
    }
    out
}

/// Wait until `cond` holds (polling every 2 ms) or `timeout` passes; whether it held.
pub fn wait_until(timeout: std::time::Duration, mut cond: impl FnMut() -> bool) -> bool {
    let t0 = std::time::Instant::now();
    while t0.elapsed() < timeout {
        if cond() {
            return true;
        }
        std::thread::sleep(std::time::Duration::from_millis(2));
    }
    cond()
}

/// SIGKILL a process.
pub fn sigkill(pid: i32) {
    let _ = nix::sys::signal::kill(nix::unistd::Pid::from_raw(pid), nix::sys::signal::Signal::SIGKILL);
}

/// The config file `DIR/NAME.toml` with `text`.
fn config_file(dir: &Path, name: &str, text: &str) -> PathBuf {
    let cfg = dir.join(format!("{name}.toml"));
    std::fs::write(&cfg, text).unwrap();
    cfg
}

pub fn short_config(dir: &Path) -> PathBuf {
    config_file(
        dir,
        "short",
        "scenario = \"short\"\n[simulation]\ninitial_speed_mps = 25.0\n[[runway.segments]]\nsurface = \"dry\"\nend_s = 1.0\n[[runway.segments]]\nsurface = \"wet\"\nend_s = 2.0\n[[runway.segments]]\nsurface = \"ice\"\n",
    )
}

/// A stop of 4 s (simulated) over dry, wet, ice and dry again from 20 m/s: for the tests that
/// need a realtime run with every surface change and nothing longer (a realtime stop takes its
/// simulated time; [`short_config`]'s takes 11.4 s).
pub fn brief_config(dir: &Path) -> PathBuf {
    config_file(
        dir,
        "brief",
        "scenario = \"brief\"\n[simulation]\ninitial_speed_mps = 20.0\n[[runway.segments]]\nsurface = \"dry\"\nend_s = 0.5\n[[runway.segments]]\nsurface = \"wet\"\nend_s = 1.0\n[[runway.segments]]\nsurface = \"ice\"\nend_s = 1.5\n[[runway.segments]]\nsurface = \"dry\"\n",
    )
}

/// The summary of a run's output directory.
pub fn summary(out: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).expect("summary.json")).expect("JSON")
}

/// The trace's rows as maps of column name to text.
pub fn trace(out: &Path) -> Vec<std::collections::HashMap<String, String>> {
    let mut r = csv::Reader::from_path(out.join("trace.csv")).expect("trace.csv");
    let header: Vec<String> = r.headers().unwrap().iter().map(str::to_string).collect();
    r.records().map(|rec| header.iter().cloned().zip(rec.unwrap().iter().map(str::to_string)).collect()).collect()
}

/// Control period of the shipped configs and of [`short_config`] (s).
pub const DT: f64 = 0.005;

/// The stop of `out` (summary `s`) completed, no wheel locked, no row went missing, and the
/// trace holds every step without a gap; its rows, for further checks.
pub fn assert_complete(
    what: &str,
    out: &Path,
    s: &serde_json::Value,
) -> Vec<std::collections::HashMap<String, String>> {
    assert_eq!(s["stopped"], true, "{what}: the stop did not complete");
    assert_eq!(s["locked_wheel_events"], 0, "{what}: a wheel locked");
    assert_eq!(s["services"]["missing_rows"], 0, "{what}: rows missing");
    let rows = trace(out);
    assert_eq!(rows.len() as u64, s["steps"].as_u64().unwrap() + 1, "{what}: trace length");
    let t: Vec<f64> = rows.iter().map(|r| r["t_s"].parse().unwrap()).collect();
    for w in t.windows(2) {
        assert!((w[1] - w[0] - DT).abs() < 1e-9, "{what}: a gap in the trace at t = {}", w[0]);
    }
    rows
}

/// Whether two output directories hold the same `trace.csv`, byte for byte.
pub fn same_trace(a: &Path, b: &Path) -> bool {
    std::fs::read(a.join("trace.csv")).unwrap() == std::fs::read(b.join("trace.csv")).unwrap()
}

/// A run that completed, with the exit code its summary calls for: 3 when the stop completed
/// degraded (`services.degraded`, with its reasons) and nobody injected a fault, else 0.
/// Returns whether it was degraded (a realtime stop can be, where the host stalls a stage past
/// its deadline: this VM does now and then).
pub fn completed(what: &str, o: &Output, out: &Path) -> bool {
    let s = summary(out);
    let sv = &s["services"];
    let degraded = sv["degraded"].as_bool().expect("services.degraded");
    let why = sv["degraded_why"].as_array().expect("services.degraded_why");
    assert_eq!(degraded, !why.is_empty(), "{what}: degraded {degraded}, reasons {why:?}");
    let injected =
        sv["faults"].as_array().unwrap().iter().any(|f| ["kill", "hang", "nan"].contains(&f["kind"].as_str().unwrap()));
    let want = if degraded && !injected { 3 } else { 0 };
    assert_eq!(
        o.status.code(),
        Some(want),
        "{what}: degraded {degraded} ({why:?}): {}",
        String::from_utf8_lossy(&o.stderr)
    );
    degraded
}

/// Whether this test may give a run private mounts (root and `unshare`).
pub fn private_mounts_possible() -> bool {
    nix::unistd::geteuid().is_root() && Command::new("unshare").arg("--version").output().is_ok()
}

/// `antiskid ARGS…` in a private mount namespace, after the shell commands `setup` (which mount
/// what the run should see instead of the host's; a failing `setup` is the run's exit code).
pub fn antiskid_in_private_mounts(setup: &str, args: &[&str]) -> Output {
    Command::new("unshare")
        .args(["--mount", "sh", "-c", &format!("{setup} && exec \"$0\" \"$@\""), env!("CARGO_BIN_EXE_antiskid")])
        .args(args)
        .output()
        .expect("unshare")
}
