//! Service plumbing shared by the stage processes and the supervisor (the only library that
//! touches iceoryx2, besides the wire types).
//!
//! - [`Domain`]: one run's isolated iceoryx2 domain: a prefix for every shared-memory file and
//!   a root directory of its own, both derived from the run prefix, so that runs and tests never
//!   see each other's nodes or services.
//! - [`Domain::node`]: a node named after its stage, with iceoryx2's signal handling disabled
//!   (each process owns its signals with the ctrlc crate: iceoryx2's handler, installed by its
//!   first wait, would swallow SIGTERM in a busy loop or make it kill without cleanup).
//! - [`Domain::pubsub`]: a publish-subscribe service with the limits of
//!   [`antiskid_shared_types::ipc::limits`]: safe overflow (a producer never blocks), history 1
//!   (a late or restarted subscriber gets the latest sample), a small buffer.
//! - [`channel`]: a typed sender/receiver pair (pub/sub plus an event service of the same name)
//!   with checked inputs; [`watch`]: WaitSet-based waits with deadlines; [`pairing`]: the
//!   controller's two inputs; [`wire`]: the conversions between the pure crates' domain types
//!   and the wire samples; [`stage`]: what every stage process shares (command line, context,
//!   monitor, heartbeat, the one-input loop); [`logging`]: the tracing subscriber.
#![forbid(unsafe_code)]

pub mod channel;
pub mod logging;
pub mod pairing;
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

use antiskid_shared_types::ipc::{ServiceNames, limits};
use iceoryx2::node::Node;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use std::fmt::Debug;

/// A failure of the IPC plumbing, naming what was being done.
#[derive(Debug, thiserror::Error)]
#[error("{what}: {cause}")]
pub struct IpcError {
    pub what: String,
    pub cause: String,
}

fn ipc_err<E: Debug>(what: impl Into<String>) -> impl FnOnce(E) -> IpcError {
    let what = what.into();
    move |e| IpcError { what, cause: format!("{e:?}") }
}

/// One run's iceoryx2 domain.
#[derive(Clone, Debug)]
pub struct Domain {
    pub names: ServiceNames,
    pub config: Config,
    /// Root directory of the domain's node and service files.
    pub root: String,
}

impl Domain {
    /// The domain of run `prefix` (see [`ServiceNames::new`] for the rule on the prefix).
    pub fn new(prefix: &str) -> Result<Self, IpcError> {
        let names = ServiceNames::new(prefix).map_err(|e| IpcError { what: "run prefix".into(), cause: e })?;
        let mut config = Config::default();
        let domain = names.domain();
        config.global.prefix = FileName::new(domain.as_bytes()).map_err(ipc_err(format!("domain prefix {domain}")))?;
        let root = format!("/tmp/antiskid-iox2/{}/", names.prefix);
        config.global.set_root_path(&Path::new(root.as_bytes()).map_err(ipc_err(format!("root path {root}")))?);
        Ok(Self { names, config, root })
    }

    /// A node of this domain named `name`, iceoryx2 signal handling off.
    pub fn node(&self, name: &str) -> Result<Node<ipc::Service>, IpcError> {
        NodeBuilder::new()
            .name(&NodeName::new(name).map_err(ipc_err(format!("node name {name}")))?)
            .config(&self.config)
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<ipc::Service>()
            .map_err(ipc_err(format!("create node {name}")))
    }

    /// Open (or create) the publish-subscribe service `name` for payload `T`.
    pub fn pubsub<T: Debug + ZeroCopySend + 'static>(
        &self,
        node: &Node<ipc::Service>,
        name: &str,
    ) -> Result<iceoryx2::service::port_factory::publish_subscribe::PortFactory<ipc::Service, T, ()>, IpcError> {
        let buffer = if name == self.names.row() { limits::ROW_BUFFER } else { limits::SUBSCRIBER_BUFFER };
        node.service_builder(&ServiceName::new(name).map_err(ipc_err(format!("service name {name}")))?)
            .publish_subscribe::<T>()
            .history_size(limits::HISTORY)
            .subscriber_max_buffer_size(buffer)
            .enable_safe_overflow(true)
            .max_publishers(limits::MAX_PUBLISHERS)
            .max_subscribers(limits::MAX_SUBSCRIBERS)
            .max_nodes(limits::MAX_NODES)
            .open_or_create()
            .map_err(ipc_err(format!("open service {name}")))
    }
}

impl Domain {
    /// Remove what the domain leaves behind once no process of it runs: the root directory and
    /// every `/dev/shm` file with the domain prefix (iceoryx2 keeps a 16-byte `global_mgmt` file
    /// per domain even after a clean exit, and everything of a node killed with SIGKILL).
    /// Returns the number of shared-memory files removed.
    pub fn remove_leftovers(&self) -> usize {
        let _ = std::fs::remove_dir_all(&self.root);
        let domain = self.names.domain();
        let mut removed = 0;
        if let Ok(entries) = std::fs::read_dir("/dev/shm") {
            for e in entries.flatten() {
                if e.file_name().to_string_lossy().starts_with(&domain) && std::fs::remove_file(e.path()).is_ok() {
                    removed += 1;
                }
            }
        }
        removed
    }

    /// iceoryx2's dead-node detection: every node of this domain whose process is gone
    /// (`NodeState::Dead`) has its stale resources removed (its ports, so that a restarted
    /// stage can connect: without it a restarted publisher meets `ExceedsMaxSupportedPublishers`). Returns the dead nodes' names.
    pub fn clean_dead_nodes(&self) -> Vec<String> {
        use iceoryx2::node::{NodeState, NodeView};
        let mut dead = Vec::new();
        let _ = Node::<ipc::Service>::list(&self.config, |state| {
            if let NodeState::Dead(view) = state {
                let name = view.details().as_ref().map(|d| d.name().to_string()).unwrap_or_else(|| "?".into());
                let _ = view.try_remove_stale_resources();
                dead.push(name);
            }
            CallbackProgression::Continue
        });
        dead
    }

    /// Shared-memory files of this domain now in `/dev/shm`.
    pub fn shm_files(&self) -> Vec<String> {
        let domain = self.names.domain();
        std::fs::read_dir("/dev/shm")
            .map(|it| {
                it.flatten()
                    .map(|e| e.file_name().to_string_lossy().into_owned())
                    .filter(|n| n.starts_with(&domain))
                    .collect()
            })
            .unwrap_or_default()
    }
}

/// A node of a run's domain.
pub type IpcNode = Node<ipc::Service>;

/// A typed publisher.
pub type Pub<T> = Publisher<ipc::Service, T, ()>;
/// A typed subscriber.
pub type Sub<T> = Subscriber<ipc::Service, T, ()>;

/// The newest sample waiting on `sub`, if any (older ones are dropped).
pub fn newest<T: Debug + ZeroCopySend + Copy + 'static>(sub: &Sub<T>) -> Result<Option<T>, IpcError> {
    let mut last = None;
    while let Some(s) = sub.receive().map_err(ipc_err("receive"))? {
        last = Some(*s);
    }
    Ok(last)
}

#[cfg(test)]
mod tests {
    use super::*;
    use antiskid_shared_types::ipc::{Header, SensorMsg, VALID};

    /// Two nodes of one domain exchange a sensor message; another domain with the same service
    /// name sees nothing; the domain's directory holds no node or service file afterwards.
    #[test]
    fn isolated_domains_exchange_fixed_layout_samples() {
        let tag = format!("t{}", std::process::id());
        let a = Domain::new(&format!("{tag}a")).unwrap();
        let b = Domain::new(&format!("{tag}b")).unwrap();
        {
            let plant = a.node("plant").unwrap();
            let est = a.node("estimator").unwrap();
            let other = b.node("estimator").unwrap();
            let svc_p = a.pubsub::<SensorMsg>(&plant, &a.names.sensor()).unwrap();
            let svc_e = a.pubsub::<SensorMsg>(&est, &a.names.sensor()).unwrap();
            let svc_o = b.pubsub::<SensorMsg>(&other, &a.names.sensor()).unwrap();
            let publisher = svc_p.publisher_builder().create().unwrap();
            let sub = svc_e.subscriber_builder().create().unwrap();
            let sub_other = svc_o.subscriber_builder().create().unwrap();
            for k in 1..=3u64 {
                let mut m = SensorMsg {
                    header: Header { step: k, seq: k, valid: VALID, ..Header::default() },
                    ..SensorMsg::default()
                };
                m.body.step = k;
                m.body.wheel_speed_radps = [180.0 - k as f64; 4];
                publisher.send_copy(m).unwrap();
            }
            let got = newest(&sub).unwrap().expect("a sample");
            assert_eq!(got.header.step, 3);
            assert_eq!(got.body.wheel_speed_radps, [177.0; 4]);
            assert!(newest(&sub_other).unwrap().is_none(), "another domain must not see the data");
        }
        for d in [&a, &b] {
            // a clean exit leaves only the domain's global_mgmt file, which remove_leftovers takes
            let shm = d.shm_files();
            assert!(shm.iter().all(|f| f.ends_with("global_mgmt")), "{shm:?}");
            d.remove_leftovers();
            assert!(d.shm_files().is_empty());
            assert!(!std::path::Path::new(&d.root).exists());
        }
    }
}
