//! Helpers for tests that spawn processes: unique directories, a watchdog on every child, and
//! process lookup by run id (only processes our own child started).
#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::time::{Duration, Instant};

pub fn swarmseg() -> PathBuf {
    PathBuf::from(env!("CARGO_BIN_EXE_swarmseg"))
}

/// A fresh directory under the target tmp dir, unique per test and process.
pub fn unique_dir(tag: &str) -> PathBuf {
    static COUNTER: std::sync::atomic::AtomicU32 = std::sync::atomic::AtomicU32::new(0);
    let k = COUNTER.fetch_add(1, std::sync::atomic::Ordering::SeqCst);
    let d = PathBuf::from(env!("CARGO_TARGET_TMPDIR"))
        .join(format!("{tag}-{}-{k}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// `swarmseg <args>` with its own run registry (so tests never see each other's runs).
pub fn cmd(runtime: &Path, args: &[&str]) -> Command {
    let mut c = Command::new(swarmseg());
    c.args(args)
        .env("SWARMSEG_RUNTIME_DIR", runtime)
        .stdin(Stdio::null());
    c
}

#[path = "../support/watchdog.rs"]
mod watchdog;
pub use watchdog::wait_with_watchdog;
#[path = "../support/procs.rs"]
mod procs;
#[allow(unused_imports)]
pub use procs::pids_of_run;

/// Run to completion under a watchdog; returns (status, stdout, stderr).
pub fn run_ok(mut c: Command, secs: u64) -> (ExitStatus, String, String) {
    let mut child = c
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut out = child.stdout.take().unwrap();
    let mut err = child.stderr.take().unwrap();
    let t_out = std::thread::spawn(move || {
        let mut s = String::new();
        std::io::Read::read_to_string(&mut out, &mut s).ok();
        s
    });
    let t_err = std::thread::spawn(move || {
        let mut s = String::new();
        std::io::Read::read_to_string(&mut err, &mut s).ok();
        s
    });
    let st = wait_with_watchdog(&mut child, secs);
    (st, t_out.join().unwrap(), t_err.join().unwrap())
}

/// The run registered in `runtime` (waits until the launcher wrote it).
pub fn wait_run_info(runtime: &Path, secs: u64) -> serde_json::Value {
    let deadline = Instant::now() + Duration::from_secs(secs);
    loop {
        if let Ok(rd) = std::fs::read_dir(runtime) {
            for e in rd.flatten() {
                if e.path().extension().is_some_and(|x| x == "json")
                    && let Ok(t) = std::fs::read_to_string(e.path())
                    && let Ok(v) = serde_json::from_str::<serde_json::Value>(&t)
                    && v["world_pid"].as_u64().is_some()
                {
                    return v;
                }
            }
        }
        assert!(
            Instant::now() < deadline,
            "no run registered in {}",
            runtime.display()
        );
        std::thread::sleep(Duration::from_millis(20));
    }
}

pub fn kill(pid: u32, sig: i32) {
    // SAFETY: signalling a pid that a child of this test started.
    unsafe {
        libc::kill(pid as i32, sig);
    }
}

pub fn summary(dir: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(dir.join("summary.json")).unwrap()).unwrap()
}

/// `swarmseg run` of the default scenario for a million ticks (the test stops it), recording
/// every 20th tick into `out`, once it is under way: the launcher and its registry entry.
/// Its stdout and stderr are discarded.
pub fn start_long_run(runtime: &Path, out: &Path) -> (Child, serde_json::Value) {
    let child = cmd(
        runtime,
        &[
            "run",
            "-q",
            "--out",
            out.to_str().unwrap(),
            "--steps",
            "1000000",
            "--record-every",
            "20",
        ],
    )
    .stdout(Stdio::null())
    .stderr(Stdio::null())
    .spawn()
    .unwrap();
    let info = wait_run_info(runtime, 30);
    wait_progress(out, 2000, 60);
    (child, info)
}

/// Wait until `dir/trajectory.csv` has more than `bytes` bytes (the run is under way).
pub fn wait_progress(dir: &Path, bytes: u64, secs: u64) {
    let deadline = Instant::now() + Duration::from_secs(secs);
    while std::fs::metadata(dir.join("metrics.csv"))
        .map(|m| m.len())
        .unwrap_or(0)
        < bytes
    {
        assert!(
            Instant::now() < deadline,
            "run in {} made no progress",
            dir.display()
        );
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// Final robot (group, x, y) of a fresh 1,500-tick default run written to `dir`.
pub fn small_run(dir: &Path) -> Vec<(u16, f64, f64)> {
    let mut file = swarmseg_world::scenario::ScenarioFile::default_scenario();
    file.steps = 1500;
    let scenario = file.validate().expect("the default scenario validates");
    swarmseg_world::recorder::claim_run_dir(dir, false).expect("claim run dir");
    let mut rec = swarmseg_world::recorder::Recorder::create(
        dir,
        &scenario.file.to_toml(),
        scenario.controller.columns(),
    )
    .expect("recorder");
    let mut sim = swarmseg_world::sim::Sim::<swarmseg_control::radial::Radial>::new(scenario);
    while !sim.engine.is_done() {
        sim.step(Some(&mut rec)).expect("step");
    }
    rec.finish(&swarmseg_world::recorder::Summary::from_engine(
        &sim.engine,
        "sim",
        0.0,
        false,
    ))
    .expect("finish");
    sim.engine
        .states()
        .iter()
        .zip(sim.engine.groups())
        .map(|(s, g)| (*g, s.position.x, s.position.y))
        .collect()
}

/// A child started with `--live 0`: the address its live view printed, and its output so far.
pub struct LiveChild {
    pub child: Child,
    /// `http://127.0.0.1:PORT/`
    pub url: String,
    pub stdout: std::thread::JoinHandle<String>,
    pub stderr: std::thread::JoinHandle<String>,
}

/// Spawn `c` (which has `--live 0`) and wait, at most `secs`, for its `live view: URL` line.
pub fn spawn_live(mut c: Command, secs: u64) -> LiveChild {
    use std::io::BufRead as _;
    let mut child = c
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut out = child.stdout.take().unwrap();
    let err = child.stderr.take().unwrap();
    let (tx, rx) = std::sync::mpsc::channel::<String>();
    let stderr = std::thread::spawn(move || {
        let mut all = String::new();
        for line in std::io::BufReader::new(err).lines().map_while(Result::ok) {
            if let Some(u) = line.strip_prefix("live view: http://") {
                let _ = tx.send(format!("http://{u}"));
            }
            all.push_str(&line);
            all.push('\n');
        }
        all
    });
    let stdout = std::thread::spawn(move || {
        let mut s = String::new();
        std::io::Read::read_to_string(&mut out, &mut s).ok();
        s
    });
    let url = match rx.recv_timeout(Duration::from_secs(secs)) {
        Ok(u) => u,
        Err(_) => {
            let _ = child.kill();
            let _ = child.wait();
            panic!(
                "no `live view:` line within {secs} s; stderr:\n{}",
                stderr.join().unwrap_or_default()
            );
        }
    };
    LiveChild {
        child,
        url,
        stdout,
        stderr,
    }
}

/// `host:port` of a `http://host:port/` url.
pub fn host_port(url: &str) -> String {
    url.trim_start_matches("http://")
        .trim_end_matches('/')
        .to_string()
}

/// Open `/events` of a live view; the request is sent, nothing is read.
pub fn open_events(url: &str) -> std::net::TcpStream {
    let mut s = std::net::TcpStream::connect(host_port(url)).unwrap();
    request_events(&mut s, url);
    s
}

/// Send the `/events` request on `s`.
fn request_events(s: &mut std::net::TcpStream, url: &str) {
    use std::io::Write as _;
    write!(
        s,
        "GET /events HTTP/1.1\r\nHost: {}\r\nAccept: text/event-stream\r\n\r\n",
        host_port(url)
    )
    .unwrap();
}

/// [`open_events`] from a socket whose receive buffer is 4 kB (set before it connects, so the
/// window it offers stays small): a browser that never reads then holds the server's frames
/// back after a few of them, however fast the run goes (with the kernel's default buffers a
/// stalled loopback socket absorbs megabytes, more than a quick run offers).
pub fn open_events_small_window(url: &str) -> std::net::TcpStream {
    use std::os::fd::FromRawFd as _;
    let addr: std::net::SocketAddrV4 = host_port(url).parse().expect("an IPv4 live view");
    // SAFETY: plain socket calls on a descriptor this function owns until it is handed to
    // the TcpStream (which closes it); the pointers are to locals that outlive the calls
    let s = unsafe {
        let fd = libc::socket(libc::AF_INET, libc::SOCK_STREAM, 0);
        assert!(fd >= 0, "socket: {}", std::io::Error::last_os_error());
        let size: libc::c_int = 4096;
        let r = libc::setsockopt(
            fd,
            libc::SOL_SOCKET,
            libc::SO_RCVBUF,
            (&size as *const libc::c_int).cast(),
            std::mem::size_of::<libc::c_int>() as libc::socklen_t,
        );
        assert_eq!(r, 0, "SO_RCVBUF: {}", std::io::Error::last_os_error());
        let sa = libc::sockaddr_in {
            sin_family: libc::AF_INET as libc::sa_family_t,
            sin_port: addr.port().to_be(),
            sin_addr: libc::in_addr {
                s_addr: u32::from(*addr.ip()).to_be(),
            },
            sin_zero: [0; 8],
        };
        let r = libc::connect(
            fd,
            (&sa as *const libc::sockaddr_in).cast(),
            std::mem::size_of::<libc::sockaddr_in>() as libc::socklen_t,
        );
        let stream = std::net::TcpStream::from_raw_fd(fd);
        assert_eq!(r, 0, "connect {addr}: {}", std::io::Error::last_os_error());
        stream
    };
    let mut s = s;
    request_events(&mut s, url);
    s
}

/// Read an event stream to its end (or `secs` without a byte); returns how many `event: NAME`
/// lines it had.
pub fn count_events(s: std::net::TcpStream, secs: u64) -> std::collections::BTreeMap<String, u64> {
    count_events_until(s, secs, u64::MAX)
}

/// [`count_events`], stopping after `frames` frame events (or a `report` event).
pub fn count_events_until(
    s: std::net::TcpStream,
    secs: u64,
    frames: u64,
) -> std::collections::BTreeMap<String, u64> {
    use std::io::BufRead as _;
    s.set_read_timeout(Some(Duration::from_secs(secs))).unwrap();
    let mut counts = std::collections::BTreeMap::new();
    for line in std::io::BufReader::new(s).lines() {
        let Ok(line) = line else { break };
        if let Some(name) = line.strip_prefix("event: ") {
            let n = counts.entry(name.to_string()).or_insert(0);
            *n += 1;
            if name == "report" || (name == "frame" && *n >= frames) {
                break;
            }
        }
    }
    counts
}
