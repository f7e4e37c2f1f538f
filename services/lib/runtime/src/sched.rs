//! A stage's scheduling: SCHED_FIFO set by the stage process itself, and what it actually runs
//! at.
//!
//! The stage sets its own policy (`pthread_setschedparam` on its main thread, before it starts
//! any other thread, so that every thread of the process inherits it), so whatever grants the
//! right to the executable applies: root, the file capability `cap_sys_nice` (`setcap
//! cap_sys_nice+ep` on the binary) or an `RLIMIT_RTPRIO` at least the priority (`rtprio` in
//! `/etc/security/limits.conf`). Starting it through `chrt` would not do: exec'ing `chrt`, a
//! binary without the capability, drops it.

use thread_priority::{
    RealtimeThreadSchedulePolicy, ThreadPriority, ThreadPriorityValue, ThreadSchedulePolicy,
    set_thread_priority_and_policy, thread_native_id, thread_schedule_policy_param,
};

/// The POSIX codes of the policies (`sched(7)`), as a heartbeat carries them.
pub const SCHED_OTHER: u32 = 0;
pub const SCHED_FIFO: u32 = 1;
pub const SCHED_RR: u32 = 2;
pub const SCHED_BATCH: u32 = 3;
pub const SCHED_IDLE: u32 = 5;
pub const SCHED_DEADLINE: u32 = 6;

/// A scheduling policy and its real-time priority (0 for the normal policies).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Scheduling {
    /// One of the `SCHED_*` codes above.
    pub policy: u32,
    pub priority: u32,
}

impl Scheduling {
    /// `fifo`, `rr`, `other`, `batch`, `idle`, `deadline` (or `policy N`).
    pub fn policy_name(&self) -> String {
        policy_name(self.policy)
    }
}

impl std::fmt::Display for Scheduling {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self.policy {
            SCHED_FIFO | SCHED_RR => write!(f, "{} {}", self.policy_name(), self.priority),
            _ => f.write_str(&self.policy_name()),
        }
    }
}

/// The name of a `SCHED_*` code.
pub fn policy_name(policy: u32) -> String {
    match policy {
        SCHED_OTHER => "other".into(),
        SCHED_FIFO => "fifo".into(),
        SCHED_RR => "rr".into(),
        SCHED_BATCH => "batch".into(),
        SCHED_IDLE => "idle".into(),
        SCHED_DEADLINE => "deadline".into(),
        n => format!("policy {n}"),
    }
}

/// Why a thread could not be put on SCHED_FIFO.
#[derive(Debug, thiserror::Error)]
pub enum FifoError {
    #[error("SCHED_FIFO priority {0} is not within 1..=99")]
    OutOfRange(u32),
    /// The kernel refused (EPERM: no root, `cap_sys_nice` or `RLIMIT_RTPRIO` that high).
    #[error("SCHED_FIFO {priority}: {source}")]
    Refused {
        priority: u32,
        #[source]
        source: std::io::Error,
    },
    #[error("SCHED_FIFO {priority}: {message}")]
    Other { priority: u32, message: String },
    #[error("the SCHED_FIFO probe thread panicked")]
    ProbePanicked,
}

/// The calling thread to SCHED_FIFO at `priority` (1–99). The error says why not (EPERM: no
/// root, `cap_sys_nice` or `RLIMIT_RTPRIO` that high).
pub fn set_fifo(priority: u32) -> Result<(), FifoError> {
    let value = u8::try_from(priority)
        .ok()
        .filter(|p| (1..=99).contains(p))
        .and_then(|p| ThreadPriorityValue::try_from(p).ok())
        .ok_or(FifoError::OutOfRange(priority))?;
    let policy = ThreadSchedulePolicy::Realtime(RealtimeThreadSchedulePolicy::Fifo);
    set_thread_priority_and_policy(thread_native_id(), ThreadPriority::Crossplatform(value), policy).map_err(
        |e| match e {
            thread_priority::Error::OS(code) => {
                FifoError::Refused { priority, source: std::io::Error::from_raw_os_error(code) }
            }
            other => FifoError::Other { priority, message: other.to_string() },
        },
    )
}

/// The calling thread's policy and priority, as the kernel has them.
pub fn current() -> Scheduling {
    match thread_schedule_policy_param(thread_native_id()) {
        Ok((policy, params)) => Scheduling { policy: code(policy), priority: params.sched_priority.max(0) as u32 },
        Err(_) => Scheduling::default(),
    }
}

fn code(policy: ThreadSchedulePolicy) -> u32 {
    use thread_priority::NormalThreadSchedulePolicy as N;
    match policy {
        ThreadSchedulePolicy::Realtime(RealtimeThreadSchedulePolicy::Fifo) => SCHED_FIFO,
        ThreadSchedulePolicy::Realtime(RealtimeThreadSchedulePolicy::RoundRobin) => SCHED_RR,
        ThreadSchedulePolicy::Realtime(RealtimeThreadSchedulePolicy::Deadline) => SCHED_DEADLINE,
        ThreadSchedulePolicy::Normal(N::Batch) => SCHED_BATCH,
        ThreadSchedulePolicy::Normal(N::Idle) => SCHED_IDLE,
        ThreadSchedulePolicy::Normal(_) => SCHED_OTHER,
    }
}

/// Whether this process may set SCHED_FIFO `priority`: tried on a scratch thread, which then
/// ends (the caller's own scheduling is untouched). The same executable's stages have the same
/// rights, so this is what they will get.
pub fn fifo_permitted(priority: u32) -> Result<(), FifoError> {
    std::thread::scope(|s| s.spawn(|| set_fifo(priority)).join().unwrap_or(Err(FifoError::ProbePanicked)))
}
