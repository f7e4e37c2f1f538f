//! The stage processes of a run: how they are started (this executable's hidden `stage`
//! subcommand, which sets its own SCHED_FIFO priority where permitted), signalled, killed and
//! reaped, and what `/proc` says about them. Dropping [`Children`] stops and reaps every child
//! and removes the run's shared memory and files.

use antiskid_config::Config;
use antiskid_runtime::Domain;
use antiskid_runtime::stage::Mode;
use antiskid_shared_types::ipc::Stage;
use antiskid_supervisor_core::ProcState;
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
}

impl Launcher {
    pub fn new(mode: Mode, prefix: &str, config_path: &str) -> std::io::Result<Self> {
        Ok(Self { exe: std::env::current_exe()?, mode, prefix: prefix.into(), config: config_path.into() })
    }

    /// Start a process of `stage`. `corrupt`: the step whose output it corrupts (`--nan`);
    /// `surface`: the identifier's starting verdict under each wheel (a restarted identifier
    /// resumes from it). The stage sets its own scheduling (`antiskid_runtime::sched`).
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
        let mut cmd = Command::new(&self.exe);
        cmd.args(&args);
        if let Some(level) = antiskid_runtime::logging::level() {
            cmd.env("RUST_LOG", level);
        }
        cmd.spawn()
    }
}

/// The SCHED_FIFO priorities of a run's stages and those this machine refuses.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct FifoPlan {
    /// Per stage (in [`Stage::ALL`] order): the priority it will run at, `None` for the
    /// default scheduler.
    pub priorities: [Option<u32>; 4],
    /// The stages whose `fifo_priority` is refused here, with the reason.
    pub refused: Vec<(Stage, u32, String)>,
}

impl FifoPlan {
    /// Each stage's `services.STAGE.fifo_priority` in realtime mode where this process may set
    /// it (tried on a scratch thread: the stages are this executable, with its capabilities and
    /// limits), else `None`. Lockstep has no deadlines: its stages keep the default scheduler.
    pub fn of(cfg: &Config, mode: Mode) -> Self {
        let mut plan = Self::default();
        if mode != Mode::Realtime {
            return plan;
        }
        // the probe's verdict per priority, as the sentence `refusal` quotes
        let mut tried: Vec<(u32, Result<(), String>)> = Vec::new();
        for (i, stage) in Stage::ALL.into_iter().enumerate() {
            let p = cfg.services.stage(stage.name()).fifo_priority;
            if p == 0 {
                continue;
            }
            if !tried.iter().any(|(q, _)| *q == p) {
                tried.push((p, antiskid_runtime::sched::fifo_permitted(p).map_err(|e| e.to_string())));
            }
            match &tried.iter().find(|(q, _)| *q == p).expect("tried above").1 {
                Ok(()) => plan.priorities[i] = Some(p),
                Err(e) => plan.refused.push((stage, p, e.clone())),
            }
        }
        plan
    }

    /// What is refused, in one sentence with the ways to grant it; `None` if nothing is.
    pub fn refusal(&self) -> Option<String> {
        let (_, _, why) = self.refused.first()?;
        let stages: Vec<String> = self.refused.iter().map(|(s, p, _)| format!("{} ({p})", s.name())).collect();
        Some(format!(
            "SCHED_FIFO is not permitted here for {} ({why}): run as root, grant the executable \
             `setcap cap_sys_nice+ep`, or raise the user's rtprio limit (README, \"Real-time rights\")",
            stages.join(", ")
        ))
    }

    /// `cfg` as the stages are to read it: a refused `fifo_priority` is 0, so that each stage
    /// tries only what it will get (the supervisor has warned once for all).
    pub fn apply(&self, cfg: &Config) -> Config {
        let mut c = cfg.clone();
        for (stage, _, _) in &self.refused {
            let sc = match stage {
                Stage::Plant => &mut c.services.plant,
                Stage::Estimator => &mut c.services.estimator,
                Stage::Identifier => &mut c.services.identifier,
                Stage::Nmpc => &mut c.services.nmpc,
            };
            sc.fifo_priority = 0;
        }
        c
    }

    /// `plant fifo 80, estimator fifo 70, ...` (`other` for the default scheduler).
    pub fn describe(&self) -> String {
        Stage::ALL
            .into_iter()
            .zip(self.priorities)
            .map(|(s, p)| format!("{} {}", s.name(), p.map_or("other".into(), |p| format!("fifo {p}"))))
            .collect::<Vec<_>>()
            .join(", ")
    }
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
        self.pid(stage).and_then(|p| proc_state(p.as_raw()))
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
fn proc_state(pid: i32) -> Option<ProcState> {
    parse_stat(&std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?)
}

/// Fields after the command name (which may contain spaces and parentheses): state is the first,
/// utime and stime the 12th and 13th.
fn parse_stat(stat: &str) -> Option<ProcState> {
    let rest = &stat[stat.rfind(')')? + 2..];
    let f: Vec<&str> = rest.split_whitespace().collect();
    let state = f.first()?;
    let utime: u64 = f.get(11)?.parse().ok()?;
    let stime: u64 = f.get(12)?.parse().ok()?;
    Some(ProcState { stopped: *state == "T" || *state == "t", cpu_ticks: utime + stime })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn proc_stat_is_read_past_a_command_name_with_spaces() {
        let line = "4242 (antiskid (x) y) T 1 4242 4242 0 -1 4194560 1000 0 0 0 37 5 0 0 20 0 1 0 12345 0 0";
        assert_eq!(parse_stat(line), Some(ProcState { stopped: true, cpu_ticks: 42 }));
        let own = proc_state(std::process::id() as i32).expect("our own /proc entry");
        assert!(!own.stopped);
    }
}
