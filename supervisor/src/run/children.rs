//! The stage processes of a run: how they are started (this executable's hidden `stage`
//! subcommand, under `chrt` for a SCHED_FIFO priority where permitted), signalled, killed and
//! reaped, and what `/proc` says about them. Dropping [`Children`] stops and reaps every child
//! and removes the run's shared memory and files.

use antiskid_config::Config;
use antiskid_runtime::Domain;
use antiskid_runtime::stage::Mode;
use antiskid_shared_types::ipc::Stage;
use nix::sys::signal::{Signal, kill};
use nix::unistd::Pid;
use std::path::PathBuf;
use std::process::{Child, Command};
use std::time::{Duration, Instant};

/// How a stage process is started.
pub struct Launcher {
    exe: PathBuf,
    mode: Mode,
    prefix: String,
    config: String,
    /// Per stage: run under `chrt -f PRIORITY` (the priority is permitted here).
    fifo: [Option<u32>; 4],
}

impl Launcher {
    pub fn new(cfg: &Config, mode: Mode, prefix: &str, config_path: &str) -> std::io::Result<Self> {
        let fifo = fifo_priorities(cfg, mode);
        Ok(Self { exe: std::env::current_exe()?, mode, prefix: prefix.into(), config: config_path.into(), fifo })
    }

    /// Start a process of `stage`. `corrupt`: the step whose output it corrupts (`--nan`);
    /// `surface`: the identifier's starting verdict under each wheel (a restarted identifier
    /// resumes from it).
    pub fn spawn(&self, stage: Stage, corrupt: Option<u64>, surface: Option<[u32; 4]>) -> std::io::Result<Child> {
        let me = std::process::id().to_string();
        let mut args: Vec<String> = [
            "stage",
            stage.name(),
            "--mode",
            self.mode.name(),
            "--prefix",
            &self.prefix,
            "--config",
            &self.config,
            "--supervisor-pid",
            &me,
        ]
        .map(String::from)
        .to_vec();
        if let Some(k) = corrupt {
            args.extend(["--corrupt-step".into(), k.to_string()]);
        }
        if let (Stage::Identifier, Some(s)) = (stage, surface) {
            args.extend(["--initial-surface".into(), s.map(|i| i.to_string()).join(",")]);
        }
        let mut cmd = fifo_command(&self.exe, self.fifo[stage as usize]);
        cmd.args(&args);
        if let Some(level) = antiskid_runtime::logging::level() {
            cmd.env("RUST_LOG", level);
        }
        cmd.spawn()
    }
}

/// The SCHED_FIFO priority each stage (in [`Stage::ALL`] order) runs at in `mode`: its
/// `services.STAGE.fifo_priority` in realtime mode where `chrt` may set it here, else `None` (the
/// default scheduler), with one warning naming the stages that could not have theirs. Lockstep
/// has no deadlines: its stages keep the default scheduler.
pub fn fifo_priorities(cfg: &Config, mode: Mode) -> [Option<u32>; 4] {
    let wanted = Stage::ALL.map(|s| cfg.services.stage(s.name()).fifo_priority);
    if mode != Mode::Realtime || wanted.iter().all(|&p| p == 0) {
        return [None; 4];
    }
    let chrt_ok = Command::new("chrt").arg("--version").output().is_ok_and(|o| o.status.success());
    let mut permitted: Vec<(u32, bool)> = Vec::new();
    let mut refused = Vec::new();
    let fifo = std::array::from_fn(|i| {
        let p = wanted[i];
        if p == 0 {
            return None;
        }
        let ok = match permitted.iter().find(|(q, _)| *q == p) {
            Some(&(_, ok)) => ok,
            None => {
                let ok = chrt_ok && fifo_permitted(p);
                permitted.push((p, ok));
                ok
            }
        };
        if !ok {
            refused.push(format!("{} ({p})", Stage::ALL[i].name()));
        }
        ok.then_some(p)
    });
    if !refused.is_empty() {
        tracing::warn!(
            "SCHED_FIFO not permitted here for {}: running with the default scheduler (`chrt -f` \
             missing or refused; it needs root, CAP_SYS_NICE or an RLIMIT_RTPRIO that high)",
            refused.join(", ")
        );
    }
    fifo
}

/// A command that runs `exe` at SCHED_FIFO `priority` (under `chrt -f`, which sets it and execs
/// `exe`), or on the default scheduler for `None`.
pub fn fifo_command(exe: &std::path::Path, priority: Option<u32>) -> Command {
    match priority {
        Some(p) => {
            let mut c = Command::new("chrt");
            c.args(["-f", &p.to_string()]).arg(exe);
            c
        }
        None => Command::new(exe),
    }
}

/// Whether `chrt -f PRIORITY` may start a process here (root, CAP_SYS_NICE or an RLIMIT_RTPRIO
/// at least `priority`).
fn fifo_permitted(priority: u32) -> bool {
    Command::new("chrt").args(["-f", &priority.to_string(), "true"]).output().is_ok_and(|o| o.status.success())
}

/// The children of a run; dropping it terminates and reaps them and cleans the domain.
pub struct Children {
    domain: Domain,
    children: Vec<(Stage, Child)>,
}

impl Children {
    pub fn new(domain: Domain) -> Self {
        Self { domain, children: Vec::new() }
    }

    pub fn add(&mut self, stage: Stage, child: Child) {
        self.children.push((stage, child));
    }

    pub fn has(&self, stage: Stage) -> bool {
        self.children.iter().any(|(s, _)| *s == stage)
    }

    pub fn pid(&self, stage: Stage) -> Option<Pid> {
        self.children.iter().find(|(s, _)| *s == stage).map(|(_, c)| Pid::from_raw(c.id() as i32))
    }

    pub fn signal(&self, stage: Stage, sig: Signal) {
        if let Some(pid) = self.pid(stage) {
            let _ = kill(pid, sig);
        }
    }

    /// SIGKILL the stage and reap it.
    pub fn kill(&mut self, stage: Stage) {
        if let Some(i) = self.children.iter().position(|(s, _)| *s == stage) {
            let (_, mut c) = self.children.remove(i);
            let _ = c.kill();
            let _ = c.wait();
        }
    }

    /// Reap every stage that has exited; returns them with their exit status.
    pub fn reap(&mut self) -> Vec<(Stage, String)> {
        let mut dead = Vec::new();
        self.children.retain_mut(|(s, c)| match c.try_wait() {
            Ok(Some(status)) => {
                dead.push((*s, status.to_string()));
                false
            }
            _ => true,
        });
        dead
    }

    /// Ask every child to stop (SIGCONT first, for a stopped one; then SIGTERM: each stage
    /// sends its final heartbeat and exits).
    pub fn terminate(&self) {
        for (_, child) in &self.children {
            let pid = Pid::from_raw(child.id() as i32);
            let _ = kill(pid, Signal::SIGCONT);
            let _ = kill(pid, Signal::SIGTERM);
        }
    }

    /// What `/proc` says of the stage's process now.
    pub fn state(&self, stage: Stage) -> Option<ProcState> {
        self.pid(stage).and_then(|p| ProcState::of(p.as_raw()))
    }
}

impl Drop for Children {
    fn drop(&mut self) {
        self.terminate();
        let deadline = Instant::now() + Duration::from_millis(800);
        for (_, child) in &mut self.children {
            loop {
                match child.try_wait() {
                    Ok(Some(_)) | Err(_) => break,
                    Ok(None) if Instant::now() >= deadline => {
                        let _ = child.kill();
                        let _ = child.wait();
                        break;
                    }
                    Ok(None) => std::thread::sleep(Duration::from_millis(5)),
                }
            }
        }
        self.domain.remove_leftovers();
    }
}

/// A process's scheduling state and CPU time, from `/proc/PID/stat`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ProcState {
    /// Stopped by a signal (`T`) or a tracer (`t`).
    pub stopped: bool,
    /// User plus system time (clock ticks).
    pub cpu_ticks: u64,
}

impl ProcState {
    pub fn of(pid: i32) -> Option<Self> {
        Self::parse(&std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?)
    }

    /// Fields after the command name (which may contain spaces and parentheses): state is the
    /// first, utime and stime the 12th and 13th.
    fn parse(stat: &str) -> Option<Self> {
        let rest = &stat[stat.rfind(')')? + 2..];
        let f: Vec<&str> = rest.split_whitespace().collect();
        let state = f.first()?;
        let utime: u64 = f.get(11)?.parse().ok()?;
        let stime: u64 = f.get(12)?.parse().ok()?;
        Some(Self { stopped: *state == "T" || *state == "t", cpu_ticks: utime + stime })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn proc_stat_is_read_past_a_command_name_with_spaces() {
        let line = "4242 (antiskid (x) y) T 1 4242 4242 0 -1 4194560 1000 0 0 0 37 5 0 0 20 0 1 0 12345 0 0";
        assert_eq!(ProcState::parse(line), Some(ProcState { stopped: true, cpu_ticks: 42 }));
        let own = ProcState::of(std::process::id() as i32).expect("our own /proc entry");
        assert!(!own.stopped);
    }
}
