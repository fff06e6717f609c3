//! Service names, sizing and the per-run iceoryx2 config.

use crate::wire::Header;
use crate::{IpcError, ice};
use iceoryx2::prelude::*;
use iceoryx2::service::port_factory::{event, publish_subscribe};

pub type PubSub = publish_subscribe::PortFactory<ipc::Service, [u8], Header>;
pub type Event = event::PortFactory<ipc::Service>;

/// Event ids on the bridges' and the uplink's wake events (robots wake by the run's bell).
pub const EVENT_TICK: usize = 1;
pub const EVENT_STOP: usize = 2;

/// The longest single wait on a listener: callers loop to their own deadline, so an interrupt
/// flag raised during a restarted system call is still seen.
const MAX_WAIT: std::time::Duration = std::time::Duration::from_millis(100);

/// Wait on `l` for at most `timeout` (and at most [`MAX_WAIT`]); true if an event came.
///
/// iceoryx2 0.10 turns the timeout into a socket timeval truncated to whole microseconds, and
/// a zero timeval means "wait forever": a deadline less than 1 µs away blocked the world for
/// good once every robot had answered (the soak of issue 14 caught it). Under a millisecond
/// this only looks.
pub(crate) fn timed_wait(
    l: &iceoryx2::port::listener::Listener<ipc::Service>,
    timeout: std::time::Duration,
    what: &'static str,
) -> Result<bool, IpcError> {
    use iceoryx2::port::listener::ListenerWaitError;
    let mut any = false;
    let result = if timeout < std::time::Duration::from_millis(1) {
        l.try_wait(|_| any = true)
    } else {
        l.timed_wait(|_| any = true, timeout.min(MAX_WAIT))
    };
    match result {
        // a signal (Ctrl-C) cut the wait short: the caller checks its flag
        Ok(_) | Err(ListenerWaitError::InterruptSignal) => Ok(any),
        Err(e) => Err(IpcError::Iceoryx {
            what,
            detail: format!("{e:?}"),
        }),
    }
}

/// Where iceoryx2 keeps its service and node files (not the shared memory itself, which is in
/// `/dev/shm`): a directory of this user's in `/dev/shm`, a tmpfs. iceoryx2's default,
/// `/tmp/iceoryx2/`, is a disk directory on most machines: there every one of the ~3 files
/// per service was an ext4 inode allocation (slow after many runs created and deleted
/// thousands: the allocator scans for recently deleted inodes) and an `fsync` — most of the
/// world's start-up at N = 500 in a profile.
pub fn root_dir() -> std::path::PathBuf {
    // SAFETY: getuid has no preconditions.
    let uid = unsafe { libc::getuid() };
    std::path::PathBuf::from(format!("/dev/shm/swarmseg-iceoryx2-{uid}/"))
}

/// The iceoryx2 config of a run: its own prefix, so that its files and services are disjoint
/// from every other run's, its root in [`root_dir`], and the automatic dead-node scans off
/// (they cost O(N²) at start-up and shutdown with hundreds of robot nodes; the world and
/// `swarmseg clean` clean up explicitly instead).
pub fn config(prefix: &str) -> Result<Config, IpcError> {
    let mut c = Config::default();
    c.global.prefix = ice!(FileName::new(prefix.as_bytes()), "prefix")?;
    let root = root_dir();
    c.global.set_root_path(&ice!(
        iceoryx2::prelude::Path::new(root.as_os_str().as_encoded_bytes()),
        "root path"
    )?);
    c.global.node.cleanup_dead_nodes_on_creation = false;
    c.global.node.cleanup_dead_nodes_on_destruction = false;
    c.global.service.cleanup_dead_nodes_on_open = false;
    Ok(c)
}

/// A node of the run with iceoryx2 prefix `prefix`, named `name` (as `iox2 node list` shows
/// it); its signal handling off (the binaries own SIGINT/SIGTERM).
pub fn node(prefix: &str, name: &str) -> Result<Node<ipc::Service>, IpcError> {
    let cfg = config(prefix)?;
    ice!(
        NodeBuilder::new()
            .name(&ice!(NodeName::new(name), "node name")?)
            .config(&cfg)
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<ipc::Service>(),
        "node"
    )
}

/// A publisher on an action service (robots and tools on `swarmseg/act/<s>`, bridges and the
/// uplink on `swarmseg/act-bulk`), its samples starting at
/// `initial_len` bytes and growing by powers of two, already connected to the world.
pub fn action_publisher(
    actions: &PubSub,
    initial_len: usize,
) -> Result<iceoryx2::port::publisher::Publisher<ipc::Service, [u8], Header>, IpcError> {
    use iceoryx2::port::update_connections::UpdateConnections;
    let p = ice!(
        actions
            .publisher_builder()
            .initial_max_slice_len(initial_len)
            .allocation_strategy(AllocationStrategy::PowerOfTwo)
            .max_loaned_samples(2)
            .create(),
        "action publisher"
    )?;
    ice!(p.update_connections(), "connect action publisher")?;
    Ok(p)
}

/// The services of one run, opened (or created) with the scenario's sizes.
pub struct Services {
    pub observations: Vec<PubSub>,
    pub actions: PubSub,
    pub done: Event,
}

fn name(s: &str) -> Result<ServiceName, IpcError> {
    ice!(ServiceName::new(s), "service name")
}

/// Open the observation service of robot `i`.
pub fn observation_service(node: &Node<ipc::Service>, i: usize) -> Result<PubSub, IpcError> {
    ice!(
        node.service_builder(&name(&format!("swarmseg/obs/{i}"))?)
            .publish_subscribe::<[u8]>()
            .user_header::<Header>()
            .max_publishers(1)
            .max_subscribers(1)
            .max_nodes(2)
            .subscriber_max_buffer_size(4)
            .subscriber_max_borrowed_samples(2)
            .history_size(0)
            .open_or_create(),
        "observation service"
    )
}

/// The world's (or a host gateway's) publisher on robot i's observation service.
pub fn observation_publisher(
    obs: &PubSub,
) -> Result<iceoryx2::port::publisher::Publisher<ipc::Service, [u8], Header>, IpcError> {
    ice!(
        obs.publisher_builder()
            .initial_max_slice_len(4096)
            .allocation_strategy(AllocationStrategy::PowerOfTwo)
            .max_loaned_samples(2)
            .create(),
        "observation publisher"
    )
}

/// Samples one robot's publisher can have queued at the world: a tick's action, a round's
/// answer, a hello, and what a robot that fell behind in real time answers at once (its
/// observation queue holds 4). iceoryx2 keeps one queue of this size per publisher, and sizes
/// every publisher's shared memory by it: protocol ≤ 6 used 4N + 16 here, so each of N robots
/// preallocated 4N + 20 chunks (O(N²) memory and start-up; 2 MB per robot at N = 500).
pub const ROBOT_QUEUE: usize = 16;

/// The one subscriber of an action service (the world's, or a host gateway's).
fn action_subscriber(
    actions: &PubSub,
) -> Result<iceoryx2::port::subscriber::Subscriber<ipc::Service, [u8], Header>, IpcError> {
    ice!(
        actions
            .subscriber_builder()
            .buffer_size(ROBOT_QUEUE)
            .create(),
        "action subscriber"
    )
}

/// Robots per action service. The world drains `swarmseg/act/<s>` for s = 0 … ⌈N / 16⌉ − 1,
/// robot i publishing on shard i / 16. One service for all N robots (protocol ≤ 7) made the
/// world's drain O(N²) per tick: iceoryx2 0.10's `Subscriber::receive` scans its connections
/// from the first for one with data, so draining M samples from N publishers tested ~N·M/2
/// connections (16 % of the world's time in a profile of 300 robots in lockstep, 21 % at 500
/// in real time). With shards of 16 a drain tests at most 16 connections per sample.
pub const ACTION_SHARD: usize = 16;

/// The number of action services of a run of `n` robots (at least one, for tools).
pub fn action_shards(n: usize) -> usize {
    n.div_ceil(ACTION_SHARD).max(1)
}

/// The action service robot `robot` publishes on.
pub fn action_shard_of(robot: u32) -> usize {
    robot as usize / ACTION_SHARD
}

/// Action service `shard` of a run: the robots of that shard, one publisher each, plus spare
/// publishers for tools ([`crate::inject`] uses shard 0). Every shard has the same limits, so
/// that a robot and the world ask for the same service whatever N is.
pub fn action_service(node: &Node<ipc::Service>, shard: usize) -> Result<PubSub, IpcError> {
    ice!(
        node.service_builder(&name(&format!("swarmseg/act/{shard}"))?)
            .publish_subscribe::<[u8]>()
            .user_header::<Header>()
            .max_publishers(ACTION_SHARD + 4)
            .max_subscribers(1)
            .max_nodes(ACTION_SHARD + 5)
            .subscriber_max_buffer_size(ROBOT_QUEUE)
            .subscriber_max_borrowed_samples(2)
            .history_size(0)
            .open_or_create(),
        "action service"
    )
}

/// Every action service of a run of `n` robots, with one subscriber on each (the world's, or
/// a host gateway's).
#[allow(clippy::type_complexity)]
pub fn action_subscribers(
    node: &Node<ipc::Service>,
    n: usize,
) -> Result<
    (
        Vec<PubSub>,
        Vec<iceoryx2::port::subscriber::Subscriber<ipc::Service, [u8], Header>>,
    ),
    IpcError,
> {
    let shards = action_shards(n);
    let mut services = Vec::with_capacity(shards);
    let mut subs = Vec::with_capacity(shards);
    for s in 0..shards {
        let service = action_service(node, s)?;
        subs.push(action_subscriber(&service)?);
        services.push(service);
    }
    Ok((services, subs))
}

/// Publishers that speak for many robots at once: the bridges (a report per robot they own)
/// and the uplink (every remote robot's answers of a tick in one go).
pub const BULK_PUBLISHERS: usize = MAX_BRIDGES + 1;

/// The action service of the publishers that speak for many robots ([`BULK_PUBLISHERS`]):
/// the same samples as `swarmseg/act/<s>`, a queue of 4N + 16 per publisher.
pub fn bulk_service(node: &Node<ipc::Service>, n: usize) -> Result<PubSub, IpcError> {
    ice!(
        node.service_builder(&name("swarmseg/act-bulk")?)
            .publish_subscribe::<[u8]>()
            .user_header::<Header>()
            .max_publishers(BULK_PUBLISHERS)
            .max_subscribers(1)
            .max_nodes(BULK_PUBLISHERS + 1)
            .subscriber_max_buffer_size(4 * n + 16)
            .subscriber_max_borrowed_samples(2)
            .history_size(0)
            .open_or_create(),
        "bulk action service"
    )
}

/// The world's subscriber of the bulk action service.
pub fn bulk_subscriber(
    bulk: &PubSub,
    n: usize,
) -> Result<iceoryx2::port::subscriber::Subscriber<ipc::Service, [u8], Header>, IpcError> {
    ice!(
        bulk.subscriber_builder().buffer_size(4 * n + 16).create(),
        "bulk action subscriber"
    )
}

/// World → bridges: the bridged robots' commands of each tick (1 publisher, a few bridges).
pub fn bridge_service(node: &Node<ipc::Service>) -> Result<PubSub, IpcError> {
    ice!(
        node.service_builder(&name("swarmseg/bridge")?)
            .publish_subscribe::<[u8]>()
            .user_header::<Header>()
            .max_publishers(1)
            .max_subscribers(MAX_BRIDGES)
            .max_nodes(MAX_BRIDGES + 1)
            .subscriber_max_buffer_size(8)
            .subscriber_max_borrowed_samples(2)
            .history_size(0)
            .open_or_create(),
        "bridge service"
    )
}

/// Bridges attached to one run at most.
pub const MAX_BRIDGES: usize = 4;

/// Wakes the bridges when a command (or stop) was published.
pub fn bridge_wake_service(node: &Node<ipc::Service>) -> Result<Event, IpcError> {
    ice!(
        node.service_builder(&name("swarmseg/bridge-wake")?)
            .event()
            .max_listeners(MAX_BRIDGES)
            .max_notifiers(1)
            .max_nodes(MAX_BRIDGES + 1)
            .event_id_max_value(8)
            .open_or_create(),
        "bridge wake event"
    )
}

/// World → uplink (the relay to the robots on other hosts, docs/multihost.md): one sample per
/// tick or round holding every remote robot's observation.
pub fn uplink_service(node: &Node<ipc::Service>) -> Result<PubSub, IpcError> {
    ice!(
        node.service_builder(&name("swarmseg/uplink")?)
            .publish_subscribe::<[u8]>()
            .user_header::<Header>()
            .max_publishers(1)
            .max_subscribers(1)
            .max_nodes(2)
            .subscriber_max_buffer_size(16)
            .subscriber_max_borrowed_samples(2)
            .history_size(0)
            .open_or_create(),
        "uplink service"
    )
}

/// Wakes the uplink when a batch was published.
pub fn uplink_wake_service(node: &Node<ipc::Service>) -> Result<Event, IpcError> {
    ice!(
        node.service_builder(&name("swarmseg/uplink-wake")?)
            .event()
            .max_listeners(1)
            .max_notifiers(1)
            .max_nodes(2)
            .event_id_max_value(8)
            .open_or_create(),
        "uplink wake event"
    )
}

/// Remove what dead nodes of `prefix` left behind. With `all`, also the run's node-counter
/// segment (only when no process of the run is alive).
pub fn clean_prefix(prefix: &str, all: bool) -> Result<usize, IpcError> {
    use iceoryx2::node::NodeView;
    let cfg = config(prefix)?;
    let mut removed = 0;
    ice!(
        Node::<ipc::Service>::list(&cfg, |state| {
            if let NodeState::Dead(v) = state {
                let _ = v.id();
                if v.try_remove_stale_resources().is_ok() {
                    removed += 1;
                }
            }
            CallbackProgression::Continue
        }),
        "node list"
    )?;
    if all {
        // SAFETY: called only when no process of this run is alive (see registry::clean).
        let _ = unsafe { iceoryx2::testing::remove_global_mgmt_segment::<ipc::Service>(&cfg) };
        removed += remove_files_with_prefix(prefix);
    }
    Ok(removed)
}

/// Belt and braces: files of this prefix left in /dev/shm and iceoryx2's root path.
pub fn remove_files_with_prefix(prefix: &str) -> usize {
    let root = root_dir();
    let mut n = remove_in(std::path::Path::new("/dev/shm"), prefix);
    for dir in [root.clone(), root.join("services"), root.join("nodes")] {
        n += remove_in(&dir, prefix);
    }
    n
}

fn remove_in(dir: &std::path::Path, prefix: &str) -> usize {
    let mut n = 0;
    if let Ok(rd) = std::fs::read_dir(dir) {
        for e in rd.flatten() {
            let name = e.file_name().to_string_lossy().to_string();
            let p = e.path();
            if name.starts_with(prefix) {
                if std::fs::remove_file(&p).is_ok() {
                    n += 1;
                }
            } else if p.is_dir() && dir.ends_with("nodes") {
                n += remove_in(&p, prefix);
                let _ = std::fs::remove_dir(&p); // only succeeds when empty
            }
        }
    }
    n
}

/// Files of this prefix currently present (tests use it to check that nothing is left).
pub fn files_with_prefix(prefix: &str) -> Vec<std::path::PathBuf> {
    let mut out = Vec::new();
    fn walk(dir: &std::path::Path, prefix: &str, out: &mut Vec<std::path::PathBuf>) {
        if let Ok(rd) = std::fs::read_dir(dir) {
            for e in rd.flatten() {
                let p = e.path();
                if e.file_name().to_string_lossy().starts_with(prefix) {
                    out.push(p);
                } else if p.is_dir() {
                    walk(&p, prefix, out);
                }
            }
        }
    }
    // /dev/shm holds the root directory too
    walk(std::path::Path::new("/dev/shm"), prefix, &mut out);
    out
}

/// Take group and other permissions off every file of this prefix. iceoryx2 0.10 creates its
/// service segments owner-only, but the node-counter segment (`…global_mgmt`) `rw-rw-rw-`;
/// every process of a run is the same user, so none of them needs more than the owner's
/// bits. Returns how many files were changed.
pub fn restrict_to_owner(prefix: &str) -> usize {
    use std::os::unix::fs::PermissionsExt;
    let mut n = 0;
    for p in files_with_prefix(prefix) {
        if let Ok(m) = std::fs::metadata(&p) {
            let mode = m.permissions().mode();
            if mode & 0o077 != 0
                && std::fs::set_permissions(&p, std::fs::Permissions::from_mode(mode & !0o077))
                    .is_ok()
            {
                n += 1;
            }
        }
    }
    n
}
