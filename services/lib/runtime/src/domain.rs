//! One run's iceoryx2 domain, who owns it, and the per-user directory every run lives in.
//!
//! Every run of a user lives in that user's runtime directory ([`runtime_dir`]):
//! `$XDG_RUNTIME_DIR/antiskid` where `XDG_RUNTIME_DIR` names a directory, else
//! `/tmp/antiskid-<uid>`. It is created 0700 and checked on every start with `lstat` (a
//! directory, not a link, owned by the user, mode 0700); anything else is refused with a line
//! that says what is wrong and how to mend it ([`RuntimeDirError`]), so another user can neither
//! plant files in it nor rename what is there, and two users never meet.
//!
//! A run's files are: the root directory `<runtime dir>/<prefix>/` (iceoryx2's node and service
//! files, the resolved config), the shared memory `/dev/shm/antiskid<uid>_<prefix>_*`, and the
//! lock file `<runtime dir>/<prefix>.lock`. The supervisor that owns the run holds an exclusive
//! `flock` on the lock file for the whole run ([`RunLock`]) and writes its PID and start time
//! into it. The kernel drops the lock when the process dies, however it dies, so a domain whose
//! lock is free belongs to a dead run: [`remove_dead_runs`] (at the start of every run and in
//! `antiskid clean`) removes exactly those, and a second run with a prefix in use is refused.
//!
//! Nothing is followed: the lock file is opened `O_NOFOLLOW`, leftovers are looked at with
//! `lstat` and a link found where a run's file or folder should be is removed as a link (and
//! reported), never resolved; only names of the project's own patterns are touched, and in
//! `/dev/shm` only files of the user's own.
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
use std::os::unix::fs::{DirBuilderExt, MetadataExt, OpenOptionsExt, PermissionsExt};
use std::path::{Path as StdPath, PathBuf};

/// The runtime directory's name under `XDG_RUNTIME_DIR`, and the stem of its `/tmp` fallback.
const RUNTIME_NAME: &str = "antiskid";

/// Where this user's runs live: `$XDG_RUNTIME_DIR/antiskid` where `XDG_RUNTIME_DIR` is an
/// absolute path to a directory, else `/tmp/antiskid-<uid>` (not created or checked here:
/// [`runtime_dir`] does that).
pub fn runtime_dir_path() -> PathBuf {
    match std::env::var_os("XDG_RUNTIME_DIR").map(PathBuf::from) {
        Some(x) if x.is_absolute() && x.is_dir() => x.join(RUNTIME_NAME),
        _ => PathBuf::from(format!("/tmp/{RUNTIME_NAME}-{}", euid())),
    }
}

/// This user's runtime directory ([`runtime_dir_path`]), created 0700 where it is missing, and
/// checked with `lstat` where it is there: a directory, not a link, owned by the user, mode 0700,
/// in a parent nobody else may rename it in.
pub fn runtime_dir() -> Result<PathBuf, RuntimeDirError> {
    let dir = runtime_dir_path();
    match std::fs::DirBuilder::new().mode(0o700).create(&dir) {
        Ok(()) => {}
        Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => {}
        Err(e) => return Err(RuntimeDirError::Create { dir, cause: e.to_string() }),
    }
    check_private_dir(&dir)?;
    Ok(dir)
}

/// Why the runtime directory cannot be used: each says what is wrong and how to mend it.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum RuntimeDirError {
    #[error("cannot create the runtime directory {}: {cause}", dir.display())]
    Create { dir: PathBuf, cause: String },
    #[error("cannot inspect the runtime directory {}: {cause}", dir.display())]
    Inspect { dir: PathBuf, cause: String },
    #[error(
        "the runtime directory {} is a symbolic link, not a directory (refused: it is never followed); remove the link (`rm {0}`) and run again",
        dir.display()
    )]
    Link { dir: PathBuf },
    #[error("the runtime directory {} is not a directory; remove it and run again", dir.display())]
    NotDirectory { dir: PathBuf },
    #[error(
        "the runtime directory {} belongs to uid {owner}, not to you (uid {me}): another user made it, and a run cannot trust it; have it removed (by its owner or root), or set XDG_RUNTIME_DIR to a directory of your own",
        dir.display()
    )]
    Foreign { dir: PathBuf, owner: u32, me: u32 },
    #[error(
        "the runtime directory {} has mode {mode:o}, not 700 (group or others may use it); `chmod 700 {0}` and run again",
        dir.display()
    )]
    Mode { dir: PathBuf, mode: u32 },
    #[error(
        "XDG_RUNTIME_DIR {} may be written by uid {owner} or by others (mode {mode:o}): they could rename the runs in it; point XDG_RUNTIME_DIR at a directory of your own, or unset it",
        parent.display()
    )]
    Parent { parent: PathBuf, owner: u32, mode: u32 },
}

/// `dir` is a directory (not a link) of this user's with mode 0700, and its parent is not one
/// another user may rename entries in (owned by the user or root, and not writable by group or
/// others unless sticky).
pub fn check_private_dir(dir: &StdPath) -> Result<(), RuntimeDirError> {
    let inspect = |e: std::io::Error| RuntimeDirError::Inspect { dir: dir.to_path_buf(), cause: e.to_string() };
    let meta = std::fs::symlink_metadata(dir).map_err(inspect)?;
    let me = euid();
    if meta.file_type().is_symlink() {
        return Err(RuntimeDirError::Link { dir: dir.to_path_buf() });
    }
    if !meta.is_dir() {
        return Err(RuntimeDirError::NotDirectory { dir: dir.to_path_buf() });
    }
    if meta.uid() != me {
        return Err(RuntimeDirError::Foreign { dir: dir.to_path_buf(), owner: meta.uid(), me });
    }
    if meta.mode() & 0o777 != 0o700 {
        return Err(RuntimeDirError::Mode { dir: dir.to_path_buf(), mode: meta.mode() & 0o7777 });
    }
    if let Some(parent) = dir.parent() {
        let p = std::fs::metadata(parent).map_err(inspect)?;
        let sticky = p.mode() & 0o1000 != 0;
        let others_write = p.mode() & 0o022 != 0;
        if (p.uid() != me && p.uid() != 0) || (others_write && !sticky) {
            return Err(RuntimeDirError::Parent {
                parent: parent.to_path_buf(),
                owner: p.uid(),
                mode: p.mode() & 0o7777,
            });
        }
    }
    Ok(())
}

/// This process's effective user ID.
pub fn euid() -> u32 {
    nix::unistd::geteuid().as_raw()
}

/// The file-name prefix of run `prefix`'s shared memory (and of iceoryx2's files in its root
/// directory): `antiskid<uid>_<prefix>_`, so that two users' runs of the same prefix never meet.
pub fn shm_prefix(prefix: &str) -> String {
    format!("{RUNTIME_NAME}{}_{prefix}_", euid())
}

/// Where iceoryx2 keeps a run's shared memory (a tmpfs).
pub const SHM_DIR: &str = "/dev/shm";

/// The shared memory one run's segments take at most: the sum of their sizes, which follow
/// from the sample types and `antiskid_shared_types::ipc::limits`, not from the config
/// (measured: 862,056 bytes in 71 files during a lockstep run of the default config; the trace
/// rows' 512-sample buffer is 742,562 of them). Rounded up to 1 MiB.
pub const SHM_RUN_BYTES: u64 = 1 << 20;

/// The free shared memory a run starts with at least: its own segments and as much again for a
/// restarted stage's new segments beside the dead one's, which stay until its death is found.
/// Less, and a stage's segment cannot be made (the stop runs on the brake unit's fallback law),
/// or a process touching a page that cannot be had dies of SIGBUS.
pub const SHM_FREE_NEEDED: u64 = 2 * SHM_RUN_BYTES;

/// Why a run does not fit in [`SHM_DIR`].
#[derive(Debug, thiserror::Error)]
pub enum ShmSpaceError {
    #[error("shared memory: cannot look at {SHM_DIR}: {0}")]
    Unreadable(#[source] nix::Error),
    #[error(
        "shared memory: {SHM_DIR} has {free_kib} KiB free, a run needs {needed_kib} KiB (its segments and room for a \
         restarted stage's); free some (`antiskid clean` removes dead runs' segments) or give the tmpfs more room \
         (`mount -o remount,size=64M {SHM_DIR}`)"
    )]
    TooLittle { free_kib: u64, needed_kib: u64 },
}

/// Whether [`SHM_DIR`] has room for a run ([`SHM_FREE_NEEDED`]); the error says how much it
/// has and what to do.
pub fn check_shm_space() -> Result<(), ShmSpaceError> {
    let st = nix::sys::statvfs::statvfs(SHM_DIR).map_err(ShmSpaceError::Unreadable)?;
    let free = st.blocks_available().saturating_mul(st.fragment_size());
    if free < SHM_FREE_NEEDED {
        return Err(ShmSpaceError::TooLittle { free_kib: free / 1024, needed_kib: SHM_FREE_NEEDED / 1024 });
    }
    Ok(())
}

/// One run's iceoryx2 domain.
#[derive(Clone, Debug)]
pub struct Domain {
    pub names: ServiceNames,
    pub config: Config,
    /// The user's runtime directory the run lives in.
    pub dir: PathBuf,
    /// Root directory of the domain's node and service files, with a trailing `/` (as iceoryx2
    /// takes it; [`Domain::root_dir`] is the same without it, for file operations that must not
    /// resolve a link in its place).
    pub root: String,
    /// The file-name prefix of the domain's shared memory ([`shm_prefix`]).
    pub shm_prefix: String,
}

/// A node of the domain that iceoryx2 lists: its name and its process.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct NodeInfo {
    pub name: String,
    pub pid: u32,
}

impl Domain {
    /// The domain of run `prefix` (see [`ServiceNames::new`] for the rule on the prefix) in this
    /// user's runtime directory ([`runtime_dir`]: created or checked here).
    pub fn new(prefix: &str) -> Result<Self, IpcError> {
        let dir = runtime_dir().map_err(|e| IpcError::new("runtime directory", e.to_string()))?;
        Self::in_dir(prefix, dir)
    }

    /// [`Domain::new`] in the runtime directory `dir`, already checked.
    fn in_dir(prefix: &str, dir: PathBuf) -> Result<Self, IpcError> {
        let names = ServiceNames::new(prefix).map_err(|e| IpcError::new("run prefix", e))?;
        let mut config = Config::default();
        let shm = shm_prefix(&names.prefix);
        config.global.prefix = FileName::new(shm.as_bytes()).map_err(ipc_err(format!("domain prefix {shm}")))?;
        let root = format!("{}/{}/", dir.display(), names.prefix);
        let longest = root.len() + shm.len() + LONGEST_SOCKET_TAIL;
        if longest > SOCKET_PATH_MAX {
            let room = SOCKET_PATH_MAX - (longest - 2 * names.prefix.len());
            return Err(IpcError::new(
                "run prefix",
                format!(
                    "{:?} is {} characters; in the runtime directory {} a prefix can have at most {} (the run's socket paths must fit 108 bytes)",
                    names.prefix,
                    names.prefix.len(),
                    dir.display(),
                    room / 2
                ),
            ));
        }
        config.global.set_root_path(&Path::new(root.as_bytes()).map_err(ipc_err(format!("root path {root}")))?);
        Ok(Self { names, config, dir, root, shm_prefix: shm })
    }

    /// [`Domain::root`] without its trailing `/`.
    pub fn root_dir(&self) -> PathBuf {
        self.dir.join(&self.names.prefix)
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
    pub(crate) fn pubsub<T: Debug + ZeroCopySend + 'static>(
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
    ///
    /// A lock file is removed while still held when its run ends ([`RunLock`]'s drop), so the
    /// file opened here may be unlinked by its holder between the open and the lock: a lock
    /// taken on that file guards nothing (the next opener creates a new file and takes that
    /// one), and a `clean` or a starting run could then remove a live run's directory (a test
    /// run with four runs starting at once saw a run's config vanish under its stages). So the
    /// lock counts only when the path still names the locked file afterwards; else it is taken
    /// again on the new one.
    pub fn lock(&self) -> Result<RunLock, LockError> {
        const ATTEMPTS: u32 = 100;
        let path = self.lock_path();
        let shown = path.display().to_string();
        for _ in 0..ATTEMPTS {
            let file = open_no_follow(&path, true).map_err(|e| LockError::Io(format!("lock file {shown}: {e}")))?;
            if let Some(lock) = self.lock_opened(file)? {
                return Ok(lock);
            }
        }
        Err(LockError::Io(format!("lock file {shown}: replaced {ATTEMPTS} times while it was being locked")))
    }

    /// One attempt of [`Domain::lock`] on `file`, the lock file as opened earlier: `None` when
    /// the file was unlinked or replaced since (its lock would guard nothing).
    pub fn lock_opened(&self, file: File) -> Result<Option<RunLock>, LockError> {
        let path = self.lock_path();
        let shown = path.display().to_string();
        let meta = file.metadata().map_err(|e| LockError::Io(format!("lock file {shown}: {e}")))?;
        if !meta.is_file() || meta.uid() != euid() {
            return Err(LockError::Io(format!("lock file {shown}: not a regular file of yours (refused)")));
        }
        match nix::fcntl::Flock::lock(file, nix::fcntl::FlockArg::LockExclusiveNonblock) {
            Ok(mut lock) => {
                let same = std::fs::symlink_metadata(&path)
                    .is_ok_and(|now| now.dev() == meta.dev() && now.ino() == meta.ino());
                if !same {
                    // unlinked (or replaced) by its last holder: unlock and try the path again
                    return Ok(None);
                }
                // who owns it: PID and start time (clock ticks since boot), for `antiskid clean`
                let me = std::process::id();
                let _ = lock.set_len(0);
                let _ = writeln!(&mut *lock, "{me} {}", start_time(me).unwrap_or(0));
                Ok(Some(RunLock { _lock: lock, path }))
            }
            Err((mut file, nix::errno::Errno::EWOULDBLOCK)) => {
                let mut owner = String::new();
                let _ = std::io::Read::read_to_string(&mut file, &mut owner);
                Err(LockError::InUse { prefix: self.names.prefix.clone(), owner: owner.trim().to_string() })
            }
            Err((_, e)) => Err(LockError::Io(format!("lock {shown}: {e}"))),
        }
    }

    /// Remove what the domain leaves behind once no process of it runs: the root directory and
    /// every `/dev/shm` file with the domain prefix (iceoryx2 keeps a 16-byte `global_mgmt` file
    /// per domain even after a clean exit, and everything of a node killed with SIGKILL).
    /// Returns the number of files removed. Only for the owner of the domain (or a dead run's).
    /// Nothing is followed: a link in the place of the root directory or of a segment is removed
    /// as a link (and reported), and a segment of another user's is left alone.
    pub fn remove_leftovers(&self) -> usize {
        let mut removed = remove_no_follow(&self.root_dir());
        for f in self.shm_files() {
            removed += remove_no_follow(&StdPath::new("/dev/shm").join(f));
        }
        removed
    }

    /// Take group and other access from every file and directory of the domain (links are not
    /// followed, and in `/dev/shm` only the user's own segments are touched).
    pub fn restrict(&self) {
        restrict_tree(&self.root_dir());
        for f in self.shm_files() {
            if let Ok(file) = open_no_follow(&StdPath::new("/dev/shm").join(f), false)
                && file.metadata().is_ok_and(|m| m.is_file() && m.uid() == euid())
            {
                let _ = file.set_permissions(std::fs::Permissions::from_mode(0o600));
            }
        }
    }

    /// The run's lock file.
    pub fn lock_path(&self) -> PathBuf {
        self.dir.join(format!("{}.lock", self.names.prefix))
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
        shm_names().into_iter().filter(|n| n.starts_with(&self.shm_prefix)).collect()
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
    path: PathBuf,
}

impl Drop for RunLock {
    fn drop(&mut self) {
        // removed while still held, so no other run can take the old file in between
        let _ = std::fs::remove_file(&self.path);
    }
}

/// The longest socket path of a domain is its root directory, the shm prefix, and this much more
/// (iceoryx2's event sockets, `<root>/<shm prefix><31 digits>.event`; measured: with the root
/// `/tmp/antiskid-0/<20 characters>/` the sockets' paths were 105 characters; before the uid was
/// in the shm prefix, 20 characters ran and 21 failed with `ResourceCreationFailed`).
const LONGEST_SOCKET_TAIL: usize = 37;

/// A unix socket's path, without its terminating zero.
const SOCKET_PATH_MAX: usize = 107;

/// Open `path` read-write without following a link in its place (`O_NOFOLLOW`: a link is
/// `ELOOP`, reported as such), creating it 0600 where `create`.
fn open_no_follow(path: &StdPath, create: bool) -> std::io::Result<File> {
    let no_follow = nix::fcntl::OFlag::O_NOFOLLOW.bits() | nix::fcntl::OFlag::O_CLOEXEC.bits();
    File::options()
        .read(true)
        .write(true)
        .create(create)
        .truncate(false)
        .mode(0o600)
        .custom_flags(no_follow)
        .open(path)
        .map_err(|e| {
            if e.raw_os_error() == Some(nix::errno::Errno::ELOOP as i32) {
                std::io::Error::other("it is a symbolic link (refused, not followed)")
            } else {
                e
            }
        })
}

/// Remove `path` without resolving a link in its place: a link is removed as a link (and
/// reported), a directory with everything in it (links inside are not followed either:
/// `std::fs::remove_dir_all`), a file of the user's as a file; a file or directory of another
/// user's is left (and reported). Returns the number of entries removed.
fn remove_no_follow(path: &StdPath) -> usize {
    let Ok(meta) = std::fs::symlink_metadata(path) else { return 0 };
    let mine = meta.uid() == euid();
    if meta.file_type().is_symlink() {
        let target = std::fs::read_link(path).map(|t| t.display().to_string()).unwrap_or_default();
        tracing::warn!(
            "{} is a symbolic link (to {target}) where a run's file was expected: removed the link, nothing followed",
            path.display()
        );
        return usize::from(std::fs::remove_file(path).is_ok());
    }
    if !mine {
        tracing::warn!("{} belongs to uid {}, not to this user: left as it is", path.display(), meta.uid());
        return 0;
    }
    if meta.is_dir() {
        let n = count_files(path);
        return if std::fs::remove_dir_all(path).is_ok() { n + 1 } else { 0 };
    }
    usize::from(std::fs::remove_file(path).is_ok())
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

/// The entries under `dir`, links counted and not followed.
fn count_files(dir: &StdPath) -> usize {
    std::fs::read_dir(dir)
        .map(|it| {
            it.flatten()
                .map(|e| if e.file_type().is_ok_and(|t| t.is_dir()) { 1 + count_files(&e.path()) } else { 1 })
                .sum()
        })
        .unwrap_or(0)
}

fn restrict_tree(path: &StdPath) {
    let Ok(meta) = std::fs::symlink_metadata(path) else { return };
    if meta.file_type().is_symlink() {
        return;
    }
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

/// New files of this process get no group or other access (a stage process: every file it
/// makes is IPC).
pub fn owner_only_umask() {
    nix::sys::stat::umask(nix::sys::stat::Mode::from_bits_truncate(0o077));
}

/// [`owner_only_umask`] for as long as the guard lives, and the umask before it again after (the
/// supervisor: its IPC files are owner-only, its outputs follow the user's umask like any other
/// program's).
#[derive(Debug)]
pub struct OwnerOnlyUmask {
    before: nix::sys::stat::Mode,
}

impl OwnerOnlyUmask {
    pub fn set() -> Self {
        Self { before: nix::sys::stat::umask(nix::sys::stat::Mode::from_bits_truncate(0o077)) }
    }
}

impl Drop for OwnerOnlyUmask {
    fn drop(&mut self) {
        nix::sys::stat::umask(self.before);
    }
}

/// The prefixes of every run that has a lock file or a root directory in the runtime directory
/// `dir` (names of the project's patterns only: `PREFIX.lock` and `PREFIX`, a valid prefix).
fn known_prefixes(dir: &StdPath) -> Vec<String> {
    let mut out = std::collections::BTreeSet::new();
    for e in std::fs::read_dir(dir).into_iter().flatten().flatten() {
        let name = e.file_name().to_string_lossy().into_owned();
        out.insert(name.strip_suffix(".lock").unwrap_or(&name).to_string());
    }
    out.into_iter().filter(|p| ServiceNames::new(p).is_ok()).collect()
}

/// Remove every run of this user's whose lock no live process holds: its root directory, shared
/// memory and lock file. Returns each removed run's prefix with the number of files removed. A
/// run that is alive is never touched (its supervisor holds the lock from before it creates
/// anything). A link in the place of a lock file is removed as a link and counted.
pub fn remove_dead_runs() -> Result<Vec<(String, usize)>, RuntimeDirError> {
    let dir = runtime_dir()?;
    let mut removed = Vec::new();
    for prefix in known_prefixes(&dir) {
        let Ok(domain) = Domain::in_dir(&prefix, dir.clone()) else { continue };
        let lock_path = domain.lock_path();
        let lock_is_link = std::fs::symlink_metadata(&lock_path).is_ok_and(|m| m.file_type().is_symlink());
        let mut n = if lock_is_link { remove_no_follow(&lock_path) } else { 0 };
        // taking the lock proves nobody holds it; keep it while cleaning
        if let Ok(lock) = domain.lock() {
            n += domain.remove_leftovers();
            drop(lock);
        }
        if n > 0 {
            removed.push((prefix, n));
        }
    }
    Ok(removed)
}
