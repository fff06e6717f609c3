//! What the bridge tests (`tests/bridge.rs`, ROS 2 over Zenoh; `tests/bridge_mavlink.rs`,
//! MAVLink) share: the repository and binaries, unique run ids and directories, the pinned
//! Python venv of the peers, and children that die with the test under a watchdog.
//! Included by both with `#[path = "bridge_support/mod.rs"] mod support;`.

#![allow(dead_code)] // each test binary uses its own part

#[path = "../support/venv.rs"]
mod venv;
use std::io::{BufRead, BufReader};
use std::os::unix::process::CommandExt as _;
use std::path::{Path, PathBuf};
use std::process::{Child, Command};
use std::time::{Duration, Instant};

/// One bridge test at a time: each runs a 15-robot swarm, a router and a robot peer, and two of
/// them measure reaction times that a machine running four such swarms at once would blur.
pub static SERIAL: std::sync::Mutex<()> = std::sync::Mutex::new(());

pub fn serial() -> std::sync::MutexGuard<'static, ()> {
    SERIAL.lock().unwrap_or_else(|e| e.into_inner())
}

pub fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

/// swarmseg, swarmseg-world and swarmseg-robot live in another package: next to our own binary.
pub fn swarmseg_bin() -> PathBuf {
    let own = PathBuf::from(env!("CARGO_BIN_EXE_swarmseg-bridge"));
    let p = own.with_file_name("swarmseg");
    assert!(
        p.exists(),
        "{} missing: build the workspace (cargo test --workspace builds it)",
        p.display()
    );
    p
}

/// A run id of this test process only (the iceoryx2 prefix is made from it: two `cargo test`s
/// on one machine must not share services).
pub fn run_id(tag: &str) -> String {
    format!("{tag}-{}", std::process::id())
}

pub fn unique_dir(tag: &str) -> PathBuf {
    static K: std::sync::atomic::AtomicU32 = std::sync::atomic::AtomicU32::new(0);
    let k = K.fetch_add(1, std::sync::atomic::Ordering::SeqCst);
    let d = PathBuf::from(env!("CARGO_TARGET_TMPDIR"))
        .join(format!("bridge-{tag}-{}-{k}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// The venv's python, or None (skip) when it cannot be set up here.
pub fn python() -> Option<PathBuf> {
    venv::venv_python(
        "SWARMSEG_REQUIRE_BRIDGE_PEERS",
        "bridge test: the Python peers are not available",
    )
}

/// Children that die with the test (SIGTERM, then SIGKILL), whatever happens.
#[derive(Default)]
pub struct Procs(pub Vec<(String, Child)>);

impl Procs {
    pub fn spawn(&mut self, name: &str, mut c: Command) -> usize {
        let child = c
            .process_group(0)
            .spawn()
            .unwrap_or_else(|e| panic!("spawning {name}: {e}"));
        self.0.push((name.into(), child));
        self.0.len() - 1
    }

    pub fn child(&mut self, k: usize) -> &mut Child {
        &mut self.0[k].1
    }

    /// Wait for child k at most `secs` (the watchdog): its exit status.
    pub fn wait(&mut self, k: usize, secs: f64) -> std::process::ExitStatus {
        let t = Instant::now();
        loop {
            if let Some(st) = self.child(k).try_wait().unwrap() {
                return st;
            }
            if t.elapsed().as_secs_f64() > secs {
                panic!("watchdog: {} still running after {secs} s", self.0[k].0);
            }
            std::thread::sleep(Duration::from_millis(20));
        }
    }

    pub fn term(&mut self, k: usize, secs: f64) -> std::process::ExitStatus {
        signal(self.child(k).id(), libc::SIGTERM);
        self.wait(k, secs)
    }
}

impl Drop for Procs {
    fn drop(&mut self) {
        for (_, c) in &mut self.0 {
            if c.try_wait().ok().flatten().is_none() {
                signal(c.id(), libc::SIGTERM);
            }
        }
        let t = Instant::now();
        for (_, c) in &mut self.0 {
            while c.try_wait().ok().flatten().is_none() && t.elapsed() < Duration::from_secs(3) {
                std::thread::sleep(Duration::from_millis(20));
            }
            if c.try_wait().ok().flatten().is_none() {
                // a swarmseg launcher reaps its own children; the group catches strays
                // SAFETY: signalling the process group of a child this test started.
                unsafe {
                    libc::kill(-(c.id() as i32), libc::SIGKILL);
                }
                let _ = c.kill();
                let _ = c.wait();
            }
        }
    }
}

pub fn signal(pid: u32, sig: i32) {
    // SAFETY: a pid of a child this test started and has not reaped.
    unsafe {
        libc::kill(pid as i32, sig);
    }
}

/// Read a child's stdout until a line starting with `prefix` (under a watchdog).
pub fn wait_line(child: &mut Child, prefix: &str, secs: u64) -> String {
    let out = child.stdout.take().expect("piped stdout");
    let (tx, rx) = std::sync::mpsc::channel();
    let want = prefix.to_string();
    std::thread::spawn(move || {
        for line in BufReader::new(out).lines().map_while(Result::ok) {
            if line.starts_with(&want) {
                let _ = tx.send(line);
                break;
            }
        }
    });
    rx.recv_timeout(Duration::from_secs(secs))
        .unwrap_or_else(|_| panic!("no {prefix:?} line within {secs} s"))
}

pub fn unix_ns() -> i64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .unwrap()
        .as_nanos() as i64
}

/// The pid of a live process whose command line holds all of `args` (a child of our child).
pub fn pid_with_args(args: &[&str]) -> Option<u32> {
    for e in std::fs::read_dir("/proc").ok()?.flatten() {
        let Ok(pid) = e.file_name().to_string_lossy().parse::<u32>() else {
            continue;
        };
        let Ok(raw) = std::fs::read(format!("/proc/{pid}/cmdline")) else {
            continue;
        };
        let line = String::from_utf8_lossy(&raw).replace('\0', " ");
        if args.iter().all(|a| line.contains(a)) && swarmseg_ipc::pid_alive(pid) {
            return Some(pid);
        }
    }
    None
}

pub fn json(p: &Path) -> serde_json::Value {
    let t = std::fs::read_to_string(p).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
    serde_json::from_str(&t).unwrap()
}

/// Zenoh's shared-memory segments (`/dev/shm/<id>.zenoh`) changed at or after `t0`. The bridge
/// tests run one at a time (`serial`), so a segment from since a test began is that test's.
pub fn zenoh_segments_since(t0: std::time::SystemTime) -> Vec<PathBuf> {
    let Ok(dir) = std::fs::read_dir("/dev/shm") else {
        return Vec::new();
    };
    dir.flatten()
        .map(|e| e.path())
        .filter(|p| p.extension().is_some_and(|x| x == "zenoh"))
        .filter(|p| {
            std::fs::metadata(p)
                .and_then(|m| m.modified())
                .is_ok_and(|t| t >= t0)
        })
        .collect()
}
