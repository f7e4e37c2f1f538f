//! Service plumbing shared by the stage processes and the supervisor (the only library that
//! touches iceoryx2, besides the wire types).
//!
//! - [`Domain`]: one run's isolated iceoryx2 domain: a prefix for every shared-memory file and
//!   a root directory of its own, both derived from the run prefix, so that runs and tests never
//!   see each other's nodes or services; the lock its owner holds, and the removal of dead
//!   runs ([`domain`]).
//! - [`Domain::node`]: a node named after its stage, with iceoryx2's signal handling disabled
//!   (each process owns its signals with the ctrlc crate: iceoryx2's handler, installed by its
//!   first wait, would swallow SIGTERM in a busy loop or make it kill without cleanup).
//! - `Domain::pubsub`: a publish-subscribe service with the limits of
//!   [`antiskid_shared_types::ipc::limits`]: safe overflow (a producer never blocks), history 1
//!   (a late or restarted subscriber gets the latest sample), a small buffer.
//! - [`channel`]: a typed sender/receiver pair (pub/sub plus an event service of the same name)
//!   with checked inputs; [`watch`]: WaitSet-based waits with deadlines; [`pairing`]: the
//!   controller's two inputs; [`wire`]: the conversions between the pure crates' domain types
//!   and the wire samples; [`stage`]: what every stage process shares (command line, context,
//!   monitor, heartbeat, the one-input loop); [`logging`]: the tracing subscriber.
#![forbid(unsafe_code)]

pub mod channel;
pub mod domain;
pub mod logging;
pub mod pairing;
pub mod sched;
pub mod stage;
pub mod watch;
pub mod wire;

/// CLOCK_MONOTONIC in nanoseconds: the same clock in every process of the machine.
pub fn now_ns() -> u64 {
    let t = nix::time::clock_gettime(nix::time::ClockId::CLOCK_MONOTONIC).expect("CLOCK_MONOTONIC is always available");
    t.tv_sec() as u64 * 1_000_000_000 + t.tv_nsec() as u64
}

/// Sleep until CLOCK_MONOTONIC reaches `deadline_ns` (absolute; returns at once if past).
pub fn sleep_until_ns(deadline_ns: u64) {
    use nix::sys::time::TimeSpec;
    use nix::time::{ClockId, ClockNanosleepFlags, clock_nanosleep};
    let ts = TimeSpec::new((deadline_ns / 1_000_000_000) as i64, (deadline_ns % 1_000_000_000) as i64);
    while clock_nanosleep(ClockId::CLOCK_MONOTONIC, ClockNanosleepFlags::TIMER_ABSTIME, &ts).is_err() {
        if now_ns() >= deadline_ns {
            break;
        }
    }
}

/// Timer wake-ups of the calling thread on time: its timer slack (the kernel may defer a timer of
/// a normal-priority thread by up to 50 µs to batch wake-ups, `prctl(PR_SET_TIMERSLACK)`) to 1
/// ns. Returns whether it was set.
pub fn precise_timers() -> bool {
    nix::sys::prctl::set_timerslack(1).is_ok()
}

/// Apply a stage's real-time settings to the calling process where permitted; returns one
/// warning per setting that could not be applied.
pub fn apply_realtime(cpu: i32, lock_memory: bool) -> Vec<String> {
    let mut warnings = Vec::new();
    if cpu >= 0 {
        let mut set = nix::sched::CpuSet::new();
        let ok =
            set.set(cpu as usize).is_ok() && nix::sched::sched_setaffinity(nix::unistd::Pid::from_raw(0), &set).is_ok();
        if !ok {
            warnings.push(format!("cannot pin to CPU {cpu}; running unpinned"));
        }
    }
    if lock_memory {
        use nix::sys::mman::{MlockAllFlags, mlockall};
        if let Err(e) = mlockall(MlockAllFlags::MCL_CURRENT | MlockAllFlags::MCL_FUTURE) {
            warnings.push(format!("cannot lock memory ({e}); running unlocked"));
        }
    }
    warnings
}

pub use domain::{Domain, LockError, NodeInfo, NodeScan, NodeWatch, RunLock, remove_dead_runs};
use iceoryx2::node::Node;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;

/// A failure of the IPC plumbing, naming what was being done, with the error that made it
/// (iceoryx2's, the kernel's) as its source.
#[derive(Debug, thiserror::Error)]
#[error("{what}: {cause}")]
pub struct IpcError {
    pub what: String,
    #[source]
    pub cause: Box<dyn std::error::Error + Send + Sync>,
}

impl IpcError {
    /// A failure found by this crate itself, described by `cause`.
    pub fn new(what: impl Into<String>, cause: impl Into<Box<dyn std::error::Error + Send + Sync>>) -> Self {
        Self { what: what.into(), cause: cause.into() }
    }
}

fn ipc_err<E: std::error::Error + Send + Sync + 'static>(what: impl Into<String>) -> impl FnOnce(E) -> IpcError {
    let what = what.into();
    move |e| IpcError { what, cause: Box::new(e) }
}

/// A node of a run's domain.
pub type IpcNode = Node<ipc::Service>;

/// A typed publisher.
pub type Pub<T> = Publisher<ipc::Service, T, ()>;
/// A typed subscriber.
pub type Sub<T> = Subscriber<ipc::Service, T, ()>;
