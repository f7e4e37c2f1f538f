//! One run's iceoryx2 domain, and who owns it.
//!
//! A run's files are: the root directory `/tmp/antiskid-iox2/<prefix>/` (iceoryx2's node and
//! service files, the resolved config), the shared memory `/dev/shm/antiskid_<prefix>_*`, and the
//! lock file `/tmp/antiskid-iox2/<prefix>.lock`. The supervisor that owns the run holds an
//! exclusive `flock` on the lock file for the whole run ([`RunLock`]) and writes its PID and start
//! time into it. The kernel drops the lock when the process dies, however it dies, so a domain
//! whose lock is free belongs to a dead run: [`remove_dead_runs`] (at the start of every run and in
//! `antiskid clean`) removes exactly those, and a second run with a prefix in use is refused.
//!
//! Permissions: iceoryx2 creates its per-domain `global_mgmt` segment world-writable (0666, a
//! constant in `iceoryx2::node::global_management_segment`) and its directories 0750/0755.
//! [`Domain::restrict`] takes group and other access from every file and directory of the domain
//! (the supervisor calls it whenever a stage has started), and [`owner_only_umask`] keeps new
//! files owner-only.

use crate::{IpcError, ipc_err};
use antiskid_shared_types::ipc::{ServiceNames, limits};
use iceoryx2::node::Node;
use iceoryx2::prelude::*;
use std::fmt::Debug;
use std::fs::File;
use std::io::Write;
use std::os::unix::fs::PermissionsExt;
use std::path::Path as StdPath;

/// Where every run's root directory and lock file live.
pub const RUNS_DIR: &str = "/tmp/antiskid-iox2";

/// One run's iceoryx2 domain.
#[derive(Clone, Debug)]
pub struct Domain {
    pub names: ServiceNames,
    pub config: Config,
    /// Root directory of the domain's node and service files.
    pub root: String,
}

/// A node of the domain that iceoryx2 lists: its name and its process.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct NodeInfo {
    pub name: String,
    pub pid: u32,
}

impl Domain {
    /// The domain of run `prefix` (see [`ServiceNames::new`] for the rule on the prefix).
    pub fn new(prefix: &str) -> Result<Self, IpcError> {
        let names = ServiceNames::new(prefix).map_err(|e| IpcError { what: "run prefix".into(), cause: e })?;
        let mut config = Config::default();
        let domain = names.domain();
        config.global.prefix = FileName::new(domain.as_bytes()).map_err(ipc_err(format!("domain prefix {domain}")))?;
        let root = format!("{RUNS_DIR}/{}/", names.prefix);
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

    /// Open (or create) the publish-subscribe service `name` for payload `T`, admitting exactly
    /// the ports of [`ServiceNames::limits_of`].
    pub fn pubsub<T: Debug + ZeroCopySend + 'static>(
        &self,
        node: &Node<ipc::Service>,
        name: &str,
    ) -> Result<iceoryx2::service::port_factory::publish_subscribe::PortFactory<ipc::Service, T, ()>, IpcError> {
        let buffer = if name == self.names.row() { limits::ROW_BUFFER } else { limits::SUBSCRIBER_BUFFER };
        let ports = self.names.limits_of(name);
        node.service_builder(&ServiceName::new(name).map_err(ipc_err(format!("service name {name}")))?)
            .publish_subscribe::<T>()
            .history_size(limits::HISTORY)
            .subscriber_max_buffer_size(buffer)
            .enable_safe_overflow(true)
            .max_publishers(ports.publishers)
            .max_subscribers(ports.subscribers)
            .max_nodes(ports.nodes())
            .open_or_create()
            .map_err(ipc_err(format!("open service {name}")))
    }

    /// Take the run's lock (the supervisor, or any other owner of a domain, for as long as the
    /// domain is in use). Fails with [`LockError::InUse`] when a live process holds it.
    pub fn lock(&self) -> Result<RunLock, LockError> {
        let io = |e: std::io::Error| LockError::Io(format!("{RUNS_DIR}: {e}"));
        std::fs::create_dir_all(RUNS_DIR).map_err(io)?;
        let path = lock_path(&self.names.prefix);
        let file = File::options().read(true).write(true).create(true).truncate(false).open(&path).map_err(io)?;
        let _ = file.set_permissions(std::fs::Permissions::from_mode(0o600));
        match nix::fcntl::Flock::lock(file, nix::fcntl::FlockArg::LockExclusiveNonblock) {
            Ok(mut lock) => {
                // who owns it: PID and start time (clock ticks since boot), for `antiskid clean`
                let me = std::process::id();
                let _ = lock.set_len(0);
                let _ = writeln!(&mut *lock, "{me} {}", start_time(me).unwrap_or(0));
                Ok(RunLock { _lock: lock, path })
            }
            Err((_, nix::errno::Errno::EWOULDBLOCK)) => Err(LockError::InUse {
                prefix: self.names.prefix.clone(),
                owner: std::fs::read_to_string(&path).unwrap_or_default().trim().to_string(),
            }),
            Err((_, e)) => Err(LockError::Io(format!("lock {path}: {e}"))),
        }
    }

    /// Remove what the domain leaves behind once no process of it runs: the root directory and
    /// every `/dev/shm` file with the domain prefix (iceoryx2 keeps a 16-byte `global_mgmt` file
    /// per domain even after a clean exit, and everything of a node killed with SIGKILL).
    /// Returns the number of files removed. Only for the owner of the domain (or a dead run's).
    pub fn remove_leftovers(&self) -> usize {
        let mut removed = count_files(StdPath::new(&self.root));
        let _ = std::fs::remove_dir_all(&self.root);
        for f in self.shm_files() {
            if std::fs::remove_file(format!("/dev/shm/{f}")).is_ok() {
                removed += 1;
            }
        }
        removed
    }

    /// Take group and other access from every file and directory of the domain.
    pub fn restrict(&self) {
        restrict_tree(StdPath::new(&self.root));
        for f in self.shm_files() {
            let _ = std::fs::set_permissions(format!("/dev/shm/{f}"), std::fs::Permissions::from_mode(0o600));
        }
    }

    /// iceoryx2's dead-node detection: every node of this domain whose process is gone
    /// (`NodeState::Dead`) has its stale resources removed (its ports, so that a restarted
    /// stage can connect: without it the restarted publisher meets
    /// `ExceedsMaxSupportedPublishers`). Returns the dead nodes. Abandoned segments
    /// ([`Domain::remove_abandoned_segments`]) are removed first; while one cannot be (a process
    /// has it open), nothing is cleaned and no node is returned: the cleanup would wait for it
    /// for ever. The caller tries again later.
    pub fn clean_dead_nodes(&self) -> Vec<NodeInfo> {
        self.scan_nodes().dead
    }

    /// [`Domain::clean_dead_nodes`] and [`Domain::live_nodes`] in one listing of the nodes (each
    /// iceoryx2 `Node::list` is about 1 ms of system calls here); `kept` abandoned segments
    /// (nothing cleaned then, as there) mean the caller should scan again soon.
    pub fn scan_nodes(&self) -> NodeScan {
        use iceoryx2::node::{NodeState, NodeView};
        let kept = self.remove_abandoned_segments().kept;
        let mut scan = NodeScan { kept, ..NodeScan::default() };
        let _ = Node::<ipc::Service>::list(&self.config, |state| {
            match state {
                NodeState::Dead(view) if kept == 0 => {
                    scan.dead.push(info(view.details()));
                    let _ = view.try_remove_stale_resources();
                }
                NodeState::Alive(view) => scan.alive.push(info(view.details())),
                _ => {}
            }
            CallbackProgression::Continue
        });
        scan
    }

    /// Remove the empty shared-memory segments of this domain that no process has open: what a
    /// process killed between creating a segment and sizing it leaves (a replacement killed as
    /// it starts can die there). iceoryx2 0.10's stale-resource cleanup, run by the supervisor
    /// after a death and by every process of the domain that meets the dead node, waits for such
    /// a segment to be sized without end (`iceoryx2-cal` `posix_shared_memory.rs`: a zero-size
    /// mapping is retried with no timeout; as root, who may open a write-only file): a lockstep
    /// run hung in that wait for 42 minutes. A segment being made by a live process is open in
    /// it, so it is kept; so is one a waiting cleanup has open at that instant (`kept`).
    pub fn remove_abandoned_segments(&self) -> Abandoned {
        let dev = StdPath::new("/dev/shm");
        let empty: Vec<String> = self
            .shm_files()
            .into_iter()
            .filter(|f| std::fs::symlink_metadata(dev.join(f)).is_ok_and(|m| m.is_file() && m.len() == 0))
            .collect();
        if empty.is_empty() {
            return Abandoned::default();
        }
        let open = open_shm_files();
        let mut out = Abandoned::default();
        for f in empty {
            if open.contains(&f) {
                out.kept += 1;
            } else if std::fs::remove_file(dev.join(&f)).is_ok() {
                tracing::warn!("removed the abandoned empty shared-memory segment {f}");
                out.removed.push(f);
            }
        }
        out
    }

    /// The nodes of this domain whose processes are alive.
    pub fn live_nodes(&self) -> Vec<NodeInfo> {
        use iceoryx2::node::{NodeState, NodeView};
        let mut alive = Vec::new();
        let _ = Node::<ipc::Service>::list(&self.config, |state| {
            if let NodeState::Alive(view) = state {
                alive.push(info(view.details()));
            }
            CallbackProgression::Continue
        });
        alive
    }

    /// Shared-memory files of this domain now in `/dev/shm`.
    pub fn shm_files(&self) -> Vec<String> {
        let domain = self.names.domain();
        shm_names().into_iter().filter(|n| n.starts_with(&domain)).collect()
    }
}

/// What [`Domain::scan_nodes`] found: the dead nodes (their stale resources removed), the live
/// ones, and the abandoned segments it had to keep.
#[derive(Clone, Debug, Default)]
pub struct NodeScan {
    pub dead: Vec<NodeInfo>,
    pub alive: Vec<NodeInfo>,
    pub kept: usize,
}

/// Nodes joining or leaving the domain, seen by inotify on its node directory (a node's creation
/// writes its monitor files there). The supervisor lists the nodes when this reports a change
/// instead of every 200 ms: that listing, about 2 ms of system calls in one burst every 200 ms,
/// made most of the late torques of a 1 kHz realtime stop (BENCHMARKS.md, "What bounds the
/// misses"). A node killed with SIGKILL leaves its files, so a death makes no event: the
/// supervisor's children are reaped, and it scans after every death anyway.
#[derive(Debug)]
pub struct NodeWatch {
    inotify: nix::sys::inotify::Inotify,
}

impl NodeWatch {
    /// Watch `domain`'s node directory (it exists once a node of the domain does).
    pub fn new(domain: &Domain) -> Result<Self, IpcError> {
        use nix::sys::inotify::{AddWatchFlags, InitFlags, Inotify};
        let dir = domain.config.global.node_dir().to_string();
        let inotify = Inotify::init(InitFlags::IN_NONBLOCK | InitFlags::IN_CLOEXEC).map_err(ipc_err("inotify"))?;
        let mask = AddWatchFlags::IN_CREATE
            | AddWatchFlags::IN_DELETE
            | AddWatchFlags::IN_MOVED_TO
            | AddWatchFlags::IN_MOVED_FROM
            | AddWatchFlags::IN_DELETE_SELF;
        inotify.add_watch(dir.as_str(), mask).map_err(ipc_err(format!("inotify watch on {dir}")))?;
        Ok(Self { inotify })
    }

    /// Whether the node directory changed since the last call (the events are drained). Any
    /// error but "no event", an overflowed queue among them, counts as a change: a scan is never
    /// skipped for it.
    pub fn changed(&self) -> bool {
        let mut changed = false;
        loop {
            match self.inotify.read_events() {
                Ok(events) if events.is_empty() => return changed,
                Ok(_) => changed = true,
                Err(nix::errno::Errno::EAGAIN) => return changed,
                Err(_) => return true,
            }
        }
    }
}

fn info(details: &Option<iceoryx2::node::NodeDetails>) -> NodeInfo {
    match details {
        Some(d) => NodeInfo { name: d.name().to_string(), pid: d.process_id().value() as u32 },
        None => NodeInfo { name: "?".into(), pid: 0 },
    }
}

/// Why a run's lock could not be taken.
#[derive(Debug, thiserror::Error)]
pub enum LockError {
    #[error("run prefix {prefix:?} is in use by a running supervisor (PID and start time: {owner})")]
    InUse { prefix: String, owner: String },
    #[error("{0}")]
    Io(String),
}

/// The exclusive lock of a live run; dropped (or its process dead), the run is over. Dropping it
/// removes the lock file.
#[derive(Debug)]
pub struct RunLock {
    _lock: nix::fcntl::Flock<File>,
    path: String,
}

impl Drop for RunLock {
    fn drop(&mut self) {
        // removed while still held, so no other run can take the old file in between
        let _ = std::fs::remove_file(&self.path);
    }
}

fn lock_path(prefix: &str) -> String {
    format!("{RUNS_DIR}/{prefix}.lock")
}

/// A process's start time (clock ticks after boot, field 22 of `/proc/PID/stat`).
pub fn start_time(pid: u32) -> Option<u64> {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    stat[stat.rfind(')')? + 2..].split_whitespace().nth(19)?.parse().ok()
}

/// What [`Domain::remove_abandoned_segments`] did.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct Abandoned {
    /// The segments removed.
    pub removed: Vec<String>,
    /// Empty segments kept because a process has them open.
    pub kept: usize,
}

/// The names of the `/dev/shm` files some process has open (of the processes whose descriptors
/// this one may read).
fn open_shm_files() -> std::collections::BTreeSet<String> {
    let mut open = std::collections::BTreeSet::new();
    let Ok(procs) = std::fs::read_dir("/proc") else { return open };
    for p in procs.flatten() {
        if !p.file_name().to_string_lossy().bytes().all(|b| b.is_ascii_digit()) {
            continue;
        }
        let Ok(fds) = std::fs::read_dir(p.path().join("fd")) else { continue };
        for fd in fds.flatten() {
            if let Ok(target) = std::fs::read_link(fd.path())
                && let Ok(name) = target.strip_prefix("/dev/shm")
            {
                open.insert(name.to_string_lossy().into_owned());
            }
        }
    }
    open
}

fn shm_names() -> Vec<String> {
    std::fs::read_dir("/dev/shm")
        .map(|it| it.flatten().map(|e| e.file_name().to_string_lossy().into_owned()).collect())
        .unwrap_or_default()
}

fn count_files(dir: &StdPath) -> usize {
    std::fs::read_dir(dir)
        .map(|it| it.flatten().map(|e| if e.path().is_dir() { 1 + count_files(&e.path()) } else { 1 }).sum())
        .unwrap_or(0)
}

fn restrict_tree(path: &StdPath) {
    let Ok(meta) = std::fs::symlink_metadata(path) else { return };
    let mode = if meta.is_dir() { 0o700 } else { meta.permissions().mode() & 0o700 };
    let _ = std::fs::set_permissions(path, std::fs::Permissions::from_mode(mode));
    if meta.is_dir()
        && let Ok(it) = std::fs::read_dir(path)
    {
        for e in it.flatten() {
            restrict_tree(&e.path());
        }
    }
}

/// New files of this process get no group or other access.
pub fn owner_only_umask() {
    nix::sys::stat::umask(nix::sys::stat::Mode::from_bits_truncate(0o077));
}

/// The prefixes of every run that has files here (a lock, a root directory or shared memory).
fn known_prefixes() -> Vec<String> {
    let mut out = std::collections::BTreeSet::new();
    for e in std::fs::read_dir(RUNS_DIR).into_iter().flatten().flatten() {
        let name = e.file_name().to_string_lossy().into_owned();
        out.insert(name.strip_suffix(".lock").unwrap_or(&name).to_string());
    }
    for n in shm_names() {
        // antiskid_<prefix>_…: prefixes have no `_`
        if let Some(rest) = n.strip_prefix("antiskid_")
            && let Some((p, _)) = rest.split_once('_')
        {
            out.insert(p.to_string());
        }
    }
    out.into_iter().filter(|p| ServiceNames::new(p).is_ok()).collect()
}

/// Remove every run whose lock no live process holds: its root directory, shared memory and
/// lock file. Returns each removed run's prefix with the number of files removed. A run that is
/// alive is never touched (its supervisor holds the lock from before it creates anything).
pub fn remove_dead_runs() -> Vec<(String, usize)> {
    let mut removed = Vec::new();
    for prefix in known_prefixes() {
        let Ok(domain) = Domain::new(&prefix) else { continue };
        // taking the lock proves nobody holds it; keep it while cleaning
        let Ok(lock) = domain.lock() else { continue };
        let n = domain.remove_leftovers();
        drop(lock);
        if n > 0 {
            removed.push((prefix, n));
        }
    }
    removed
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
        let (_la, _lb) = (a.lock().unwrap(), b.lock().unwrap());
        {
            let plant = a.node("plant").unwrap();
            let est = a.node("estimator").unwrap();
            let other = b.node("estimator").unwrap();
            let svc_p = a.pubsub::<SensorMsg>(&plant, &a.names.sensor()).unwrap();
            let svc_e = a.pubsub::<SensorMsg>(&est, &a.names.sensor()).unwrap();
            let svc_o = b.pubsub::<SensorMsg>(&other, &a.names.sensor()).unwrap();
            let publisher = svc_p.publisher_builder().create().unwrap();
            // the sensor service admits one publisher: a second one (an intruder) is refused
            assert!(svc_e.publisher_builder().create().is_err(), "a second publisher");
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
            let got = crate::newest(&sub).unwrap().expect("a sample");
            assert_eq!(got.header.step, 3);
            assert_eq!(got.body.wheel_speed_radps, [177.0; 4]);
            assert!(crate::newest(&sub_other).unwrap().is_none(), "another domain must not see the data");
            a.restrict();
            for f in a.shm_files() {
                let mode = std::fs::metadata(format!("/dev/shm/{f}")).unwrap().permissions().mode();
                assert_eq!(mode & 0o077, 0, "{f}: {mode:o}");
            }
        }
        for d in [&a, &b] {
            // a clean exit leaves only the domain's global_mgmt file, which remove_leftovers takes
            let shm = d.shm_files();
            assert!(shm.iter().all(|f| f.ends_with("global_mgmt")), "{shm:?}");
            d.remove_leftovers();
            assert!(d.shm_files().is_empty());
            assert!(!StdPath::new(&d.root).exists());
        }
    }

    /// A prefix in use is refused; a dead run's files are removed, a live run's never.
    #[test]
    fn a_live_run_keeps_its_prefix_and_a_dead_run_is_cleaned() {
        let tag = format!("u{}", std::process::id());
        let live = Domain::new(&format!("{tag}live")).unwrap();
        let dead = Domain::new(&format!("{tag}dead")).unwrap();
        let lock = live.lock().unwrap();
        assert!(matches!(live.lock(), Err(LockError::InUse { .. })));
        for d in [&live, &dead] {
            std::fs::create_dir_all(&d.root).unwrap();
            std::fs::write(format!("{}x", d.root), "x").unwrap();
            std::fs::write(format!("/dev/shm/{}test", d.names.domain()), "x").unwrap();
        }
        // the dead run: a lock file nobody holds
        drop(dead.lock().unwrap());
        let removed = remove_dead_runs();
        assert!(removed.iter().any(|(p, n)| *p == dead.names.prefix && *n >= 2), "{removed:?}");
        assert!(!removed.iter().any(|(p, _)| *p == live.names.prefix));
        assert!(StdPath::new(&live.root).exists() && !live.shm_files().is_empty());
        assert!(!StdPath::new(&dead.root).exists() && dead.shm_files().is_empty());
        live.remove_leftovers();
        drop(lock);
        assert!(!StdPath::new(&lock_path(&live.names.prefix)).exists(), "the lock file goes with the lock");
    }

    /// Only the empty segments nobody has open are abandoned: one held open (as by its creator
    /// between creating and sizing it) and a sized one stay.
    #[test]
    fn only_empty_segments_nobody_has_open_are_removed() {
        let d = Domain::new(&format!("e{}", std::process::id())).unwrap();
        let path = |n: &str| format!("/dev/shm/{}{n}", d.names.domain());
        let abandoned = std::fs::File::create(path("abandoned")).unwrap();
        drop(abandoned);
        let held = std::fs::File::create(path("held")).unwrap();
        std::fs::write(path("sized"), "x").unwrap();
        let out = d.remove_abandoned_segments();
        assert_eq!(out.removed, vec![format!("{}abandoned", d.names.domain())]);
        assert_eq!(out.kept, 1);
        assert!(!StdPath::new(&path("abandoned")).exists());
        assert!(StdPath::new(&path("held")).exists() && StdPath::new(&path("sized")).exists());
        drop(held);
        assert_eq!(d.remove_abandoned_segments().kept, 0, "closed, the held one is abandoned too");
        d.remove_leftovers();
        assert!(d.shm_files().is_empty());
    }
}
