//! The floor of a lockstep tick across processes (issue 17, item 4): the world wakes N robot
//! processes, each replies once, no payload, no controller. Three wake-up paths, side by side:
//!
//! - `event`: swarmseg's up to protocol 6 — one iceoryx2 event per robot (`swarmseg/wake/<i>`,
//!   the world notifies each), one shared `swarmseg/done` event the robots notify (the services
//!   and sizes it had, a unique prefix per measurement);
//! - `futex`: one shared-memory page with a generation word and a countdown: the world bumps
//!   the generation and wakes every robot with one `FUTEX_WAKE`, the robot that takes the
//!   countdown to zero wakes the world;
//! - `bell`: swarmseg's since protocol 7, [`swarmseg_ipc::bell::Bell`] as the world and the
//!   robots use it — one word and one `FUTEX_WAKE` per robot (so a robot starts while the world
//!   still publishes the others' observations), the countdown back.
//!
//! ```sh
//! cargo bench -p swarmseg-ipc --bench lockstep_floor              # N = 10, 100, 300
//! cargo bench -p swarmseg-ipc --bench lockstep_floor -- 10 100    # other N
//! ```
//!
//! Prints ticks/s and µs per tick for each path and N (docs/benchmarks.md). The bench spawns its
//! own executable as the robot processes, reaps each, and removes its shared-memory files.

use iceoryx2::prelude::*;
use std::process::{Child, Command};
use std::sync::atomic::{AtomicU32, Ordering};
use std::time::{Duration, Instant};
use swarmseg_ipc::bell::{Bell, futex_wait, futex_wake};
use swarmseg_ipc::services::{self, EVENT_STOP, EVENT_TICK};

/// The `done` event's id for an answer (protocol ≤ 6).
const EVENT_ACTION: usize = 2;

/// Robot i's wake-up event of protocol ≤ 6.
fn wake_service(
    node: &Node<ipc::Service>,
    i: usize,
) -> Result<services::Event, Box<dyn std::error::Error>> {
    Ok(node
        .service_builder(&ServiceName::new(&format!("swarmseg/wake/{i}"))?)
        .event()
        .max_listeners(1)
        .max_notifiers(1)
        .max_nodes(2)
        .event_id_max_value(8)
        .open_or_create()?)
}

/// The shared answer event of protocol ≤ 6.
fn done_service(
    node: &Node<ipc::Service>,
    n: usize,
) -> Result<services::Event, Box<dyn std::error::Error>> {
    Ok(node
        .service_builder(&ServiceName::new("swarmseg/done")?)
        .event()
        .max_listeners(1)
        .max_notifiers(n + 4)
        .max_nodes(n + 5)
        .event_id_max_value(8)
        .open_or_create()?)
}

const CHILD_ENV: &str = "SWARMSEG_LOCKSTEP_FLOOR_CHILD";
/// Longest a robot or the world waits for one step of the protocol before it gives up.
const PATIENCE: Duration = Duration::from_secs(20);

fn main() {
    if let Ok(spec) = std::env::var(CHILD_ENV) {
        robot(&spec);
        return;
    }
    swarmseg_ipc::quiet_logs();
    let ns: Vec<usize> = std::env::args()
        .skip(1)
        .filter_map(|a| a.parse().ok())
        .collect();
    let ns = if ns.is_empty() {
        vec![10, 100, 300]
    } else {
        ns
    };
    println!("path    N     ticks   ticks/s   µs/tick   µs/robot/tick");
    for &n in &ns {
        let ticks = (200_000 / n).clamp(300, 5_000);
        for path in ["event", "futex", "bell"] {
            let dt = match path {
                "event" => world_event(n, ticks),
                "futex" => world_futex(n, ticks),
                _ => world_bell(n, ticks),
            };
            let per = dt.as_secs_f64() / ticks as f64;
            println!(
                "{path:<6} {n:>4} {ticks:>8} {:>9.0} {:>9.1} {:>15.2}",
                1.0 / per,
                per * 1e6,
                per * 1e6 / n as f64
            );
        }
    }
}

fn spawn(spec: String) -> Child {
    Command::new(std::env::current_exe().expect("own executable"))
        .env(CHILD_ENV, spec)
        .spawn()
        .expect("spawn a robot process")
}

fn reap(children: Vec<Child>) {
    for mut c in children {
        let t0 = Instant::now();
        loop {
            match c.try_wait() {
                Ok(Some(_)) => break,
                _ if t0.elapsed() > PATIENCE => {
                    let _ = c.kill(); // only our own child, by its handle
                    let _ = c.wait();
                    break;
                }
                _ => std::thread::sleep(Duration::from_millis(1)),
            }
        }
    }
}

fn robot(spec: &str) {
    let parts: Vec<&str> = spec.split(':').collect();
    let (path, i, arg) = (parts[0], parts[1].parse::<usize>().unwrap(), parts[2]);
    match path {
        "event" => robot_event(i, arg),
        "futex" => robot_futex(arg),
        _ => robot_bell(i, arg),
    }
}

// ---- iceoryx2 events, as swarmseg's world and robots use them -------------------------------

fn world_event(n: usize, ticks: usize) -> Duration {
    let prefix = format!("lsfloor{}_{n}_", std::process::id());
    let node = services::node(&prefix, "world").expect("world node");
    let done = done_service(&node, n).expect("done service");
    let listener = done.listener_builder().create().expect("done listener");
    let wakes: Vec<_> = (0..n)
        .map(|i| {
            let s = wake_service(&node, i).expect("wake service");
            let notifier = s.notifier_builder().create().expect("wake notifier");
            (s, notifier)
        })
        .collect();
    let children: Vec<Child> = (0..n)
        .map(|i| spawn(format!("event:{i}:{prefix}")))
        .collect();
    // hello: every robot notifies once when its ports are up
    collect(&listener, n);
    let t0 = Instant::now();
    for _ in 0..ticks {
        for (_, w) in &wakes {
            w.notify_with_custom_event_id(EventId::new(EVENT_TICK))
                .expect("notify wake");
        }
        collect(&listener, n);
    }
    let dt = t0.elapsed();
    for (_, w) in &wakes {
        let _ = w.notify_with_custom_event_id(EventId::new(EVENT_STOP));
    }
    reap(children);
    drop(wakes);
    drop(listener);
    drop(done);
    drop(node);
    let _ = services::clean_prefix(&prefix, true);
    dt
}

/// Wait until `n` notifications arrived on `listener`.
fn collect(listener: &iceoryx2::port::listener::Listener<ipc::Service>, n: usize) {
    let mut got = 0u64;
    let t0 = Instant::now();
    while got < n as u64 {
        listener
            .timed_wait(|a| got += a.count.max(1), Duration::from_millis(100))
            .expect("wait for robots");
        assert!(t0.elapsed() < PATIENCE, "{got} of {n} robots answered");
    }
}

fn robot_event(i: usize, prefix: &str) {
    swarmseg_ipc::quiet_logs();
    let node = services::node(prefix, &format!("robot-{i}")).expect("robot node");
    let wake = wake_service(&node, i).expect("wake service");
    let listener = wake.listener_builder().create().expect("wake listener");
    // the done service is created by the world before any robot starts
    let done = done_service(&node, 0).expect("done service");
    let notifier = done.notifier_builder().create().expect("done notifier");
    let notify = || {
        notifier
            .notify_with_custom_event_id(EventId::new(EVENT_ACTION))
            .expect("notify done")
    };
    notify(); // hello
    // SAFETY: getppid has no preconditions.
    let parent = unsafe { libc::getppid() };
    loop {
        let mut stop = false;
        let mut ticks = 0;
        listener
            .timed_wait(
                |a| {
                    if a.id.as_value() == EVENT_STOP {
                        stop = true;
                    } else {
                        ticks += a.count.max(1);
                    }
                },
                Duration::from_millis(100),
            )
            .expect("wait for the world");
        if stop || orphaned(parent) {
            return;
        }
        for _ in 0..ticks {
            notify();
        }
    }
}

/// The bench (our parent) is gone: a robot never outlives it.
fn orphaned(parent: libc::pid_t) -> bool {
    // SAFETY: getppid has no preconditions.
    unsafe { libc::getppid() != parent }
}

// ---- one futex word in shared memory ---------------------------------------------------------

/// The shared page: generation (robots wait on it), countdown, done word (the world waits on
/// it), stop flag, ready count.
#[repr(C)]
struct Barrier {
    generation: AtomicU32,
    remaining: AtomicU32,
    done: AtomicU32,
    stop: AtomicU32,
    ready: AtomicU32,
}

/// Map the shared page at `path` (created by the world, opened by the robots).
fn map(path: &str, create: bool) -> &'static Barrier {
    let c = std::ffi::CString::new(path).expect("path");
    // SAFETY: plain open/ftruncate/mmap of a file we own; the mapping is never unmapped while
    // the process runs (it is leaked on purpose: 4 KiB).
    unsafe {
        let flags = if create {
            libc::O_RDWR | libc::O_CREAT | libc::O_EXCL
        } else {
            libc::O_RDWR
        };
        let fd = libc::open(c.as_ptr(), flags, 0o600);
        assert!(fd >= 0, "open {path}");
        if create {
            assert_eq!(libc::ftruncate(fd, 4096), 0, "ftruncate {path}");
        }
        let p = libc::mmap(
            std::ptr::null_mut(),
            4096,
            libc::PROT_READ | libc::PROT_WRITE,
            libc::MAP_SHARED,
            fd,
            0,
        );
        assert_ne!(p, libc::MAP_FAILED, "mmap {path}");
        libc::close(fd);
        &*(p as *const Barrier)
    }
}

fn world_futex(n: usize, ticks: usize) -> Duration {
    let path = format!("/dev/shm/swarmseg-lsfloor-{}-{n}", std::process::id());
    let _ = std::fs::remove_file(&path);
    let b = map(&path, true);
    let children: Vec<Child> = (0..n).map(|i| spawn(format!("futex:{i}:{path}"))).collect();
    let t0 = Instant::now();
    while b.ready.load(Ordering::Acquire) < n as u32 {
        assert!(t0.elapsed() < PATIENCE, "robots did not map the page");
        std::thread::sleep(Duration::from_micros(200));
    }
    let t0 = Instant::now();
    for _ in 0..ticks {
        b.remaining.store(n as u32, Ordering::Relaxed);
        b.done.store(0, Ordering::Relaxed);
        b.generation.fetch_add(1, Ordering::Release);
        futex_wake(&b.generation);
        while b.done.load(Ordering::Acquire) == 0 {
            futex_wait(&b.done, 0, Duration::from_secs(1));
        }
    }
    let dt = t0.elapsed();
    b.stop.store(1, Ordering::Release);
    b.generation.fetch_add(1, Ordering::Release);
    futex_wake(&b.generation);
    reap(children);
    let _ = std::fs::remove_file(&path);
    dt
}

fn robot_futex(path: &str) {
    let b = map(path, false);
    let mut seen = b.generation.load(Ordering::Acquire);
    b.ready.fetch_add(1, Ordering::AcqRel);
    // SAFETY: getppid has no preconditions.
    let parent = unsafe { libc::getppid() };
    loop {
        let g = b.generation.load(Ordering::Acquire);
        if g == seen {
            futex_wait(&b.generation, g, Duration::from_secs(1));
            if orphaned(parent) {
                return;
            }
            continue;
        }
        seen = g;
        if b.stop.load(Ordering::Acquire) != 0 {
            return;
        }
        if b.remaining.fetch_sub(1, Ordering::AcqRel) == 1 {
            b.done.store(1, Ordering::Release);
            futex_wake(&b.done);
        }
    }
}

// ---- swarmseg's bell -------------------------------------------------------------------------

fn world_bell(n: usize, ticks: usize) -> Duration {
    let prefix = format!("lsbell{}_{n}_", std::process::id());
    let bell = Bell::create(&prefix, n as u32).expect("bell");
    // hello: every robot answers once when it has mapped the bell
    bell.publishing(true);
    bell.publishing_done(n as u32);
    let children: Vec<Child> = (0..n)
        .map(|i| spawn(format!("bell:{i}:{prefix}")))
        .collect();
    let t0 = Instant::now();
    while bell.outstanding() > 0 {
        bell.wait(Duration::from_millis(100));
        assert!(t0.elapsed() < PATIENCE, "robots did not map the bell");
    }
    let t0 = Instant::now();
    for _ in 0..ticks {
        bell.publishing(true);
        for i in 0..n {
            bell.wake(i as u32);
        }
        bell.publishing_done(n as u32);
        while bell.outstanding() > 0 {
            bell.wait(Duration::from_millis(100));
            assert!(t0.elapsed() < PATIENCE, "robots did not answer");
        }
    }
    let dt = t0.elapsed();
    bell.stop_all();
    reap(children);
    drop(bell);
    dt
}

fn robot_bell(i: usize, prefix: &str) {
    let n: usize = prefix
        .trim_end_matches('_')
        .rsplit('_')
        .next()
        .unwrap()
        .parse()
        .unwrap();
    let bell = Bell::open(prefix, n as u32).expect("open bell");
    let mut seen = bell.robot_word(i as u32);
    bell.answered(); // hello
    // SAFETY: getppid has no preconditions.
    let parent = unsafe { libc::getppid() };
    loop {
        let (now, woke, stop) = bell.sleep(i as u32, seen, Duration::from_millis(200));
        if stop || orphaned(parent) {
            return;
        }
        if woke {
            seen = now;
            bell.answered();
        }
    }
}
