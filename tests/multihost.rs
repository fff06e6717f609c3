//! One swarm across hosts (docs/multihost.md), each "host" a Linux network namespace of its own
//! (its own network stack, reached over a veth pair) with its own `swarmseg host` daemon,
//! registry and iceoryx2 prefix; the world and the launcher in another namespace.
//!
//! Needs root (network namespaces, iptables). Without it each test says so and passes, unless
//! `SWARMSEG_REQUIRE_NETNS=1` (as `.ci/run` sets), when it fails. Every child has a watchdog,
//! every test its own namespaces, run ids and directories, so the tests run in parallel.

#[path = "support/watchdog.rs"]
mod watchdog;
use watchdog::wait_with_watchdog;
#[path = "support/procs.rs"]
mod procs;
use procs::{pids_of_cmd, pids_of_run};

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::sync::atomic::{AtomicU32, Ordering};
use std::time::{Duration, Instant};

fn host_bin() -> PathBuf {
    PathBuf::from(env!("CARGO_BIN_EXE_swarmseg-host"))
}

/// A binary of package swarmseg, built into the same directory (`cargo test --workspace`
/// builds it; a narrow run needs `cargo build -p swarmseg` first).
fn sibling(name: &str) -> PathBuf {
    let p = host_bin().with_file_name(name);
    assert!(
        p.exists(),
        "{} is missing: build it first (cargo build -p swarmseg)",
        p.display()
    );
    p
}

fn unique(tag: &str) -> String {
    static N: AtomicU32 = AtomicU32::new(0);
    format!(
        "{tag}{}x{}",
        std::process::id() % 100_000,
        N.fetch_add(1, Ordering::SeqCst)
    )
}

fn tmp_dir(tag: &str) -> PathBuf {
    let d = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join(unique(tag));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn sh(args: &[&str]) -> Result<(), String> {
    let out = Command::new(args[0])
        .args(&args[1..])
        .stdin(Stdio::null())
        .output()
        .map_err(|e| format!("{}: {e}", args.join(" ")))?;
    if out.status.success() {
        Ok(())
    } else {
        Err(format!(
            "{}: {}",
            args.join(" "),
            String::from_utf8_lossy(&out.stderr)
        ))
    }
}

/// The world's namespace and one per host, host k at 10.77.k.2 behind veth `vk`, the world
/// at 10.77.k.1. Dropped: the namespaces (and their veths) are deleted.
struct Net {
    world: String,
    hosts: Vec<String>,
}

impl Net {
    /// None (after saying why) where namespaces cannot be made and they are not required.
    fn new(hosts: usize) -> Option<Self> {
        let tag = unique("ss");
        let net = Net {
            world: format!("{tag}w"),
            hosts: (1..=hosts).map(|k| format!("{tag}h{k}")).collect(),
        };
        match net.build() {
            Ok(()) => Some(net),
            Err(e) => {
                if std::env::var("SWARMSEG_REQUIRE_NETNS").is_ok_and(|v| v == "1") {
                    panic!("SWARMSEG_REQUIRE_NETNS=1 but network namespaces failed: {e}");
                }
                eprintln!("skipped: cannot create network namespaces here ({e}); run as root");
                None
            }
        }
    }

    fn build(&self) -> Result<(), String> {
        sh(&["ip", "netns", "add", &self.world])?;
        sh(&["ip", "-n", &self.world, "link", "set", "lo", "up"])?;
        for (k, h) in self.hosts.iter().enumerate() {
            let k = k + 1;
            let v = format!("v{k}");
            sh(&["ip", "netns", "add", h])?;
            sh(&["ip", "-n", h, "link", "set", "lo", "up"])?;
            sh(&[
                "ip",
                "-n",
                &self.world,
                "link",
                "add",
                &v,
                "type",
                "veth",
                "peer",
                "name",
                &v,
                "netns",
                h,
            ])?;
            sh(&[
                "ip",
                "-n",
                &self.world,
                "addr",
                "add",
                &format!("10.77.{k}.1/24"),
                "dev",
                &v,
            ])?;
            sh(&[
                "ip",
                "-n",
                h,
                "addr",
                "add",
                &format!("10.77.{k}.2/24"),
                "dev",
                &v,
            ])?;
            sh(&["ip", "-n", &self.world, "link", "set", &v, "up"])?;
            sh(&["ip", "-n", h, "link", "set", &v, "up"])?;
        }
        Ok(())
    }

    fn endpoint(k: usize) -> String {
        format!("tcp/10.77.{k}.2:7447")
    }

    fn connect_all(&self) -> String {
        (1..=self.hosts.len())
            .map(Self::endpoint)
            .collect::<Vec<_>>()
            .join(",")
    }

    fn exec(&self, ns: &str, program: &Path) -> Command {
        let mut c = Command::new("ip");
        c.args(["netns", "exec", ns])
            .arg(program)
            .stdin(Stdio::null());
        c
    }
}

impl Drop for Net {
    fn drop(&mut self) {
        for n in self.hosts.iter().chain([&self.world]) {
            let _ = sh(&["ip", "netns", "del", n]);
        }
    }
}

/// A `swarmseg host` daemon in host namespace k (1-based), killed and reaped on drop.
struct Daemon {
    child: Option<Child>,
    name: String,
    dir: PathBuf,
}

impl Daemon {
    fn start(net: &Net, k: usize, base: &Path) -> Self {
        Self::start_with(net, k, base, &[])
    }

    fn start_with(net: &Net, k: usize, base: &Path, extra: &[&str]) -> Self {
        let name = format!("h{k}");
        let dir = base.join(&name);
        let mut child = net
            .exec(&net.hosts[k - 1], &host_bin())
            .args(["daemon", "--name", &name, "--listen", &Net::endpoint(k)])
            .arg("--runtime-dir")
            .arg(&dir)
            .arg("--robot-bin")
            .arg(sibling("swarmseg-robot"))
            .args(extra)
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit())
            .spawn()
            .unwrap();
        // its READY line, within 20 s
        let out = child.stdout.take().unwrap();
        let (tx, rx) = std::sync::mpsc::channel();
        std::thread::spawn(move || {
            for l in BufReader::new(out).lines().map_while(Result::ok) {
                if l == "READY" {
                    let _ = tx.send(());
                }
            }
        });
        if rx.recv_timeout(Duration::from_secs(20)).is_err() {
            let _ = child.kill();
            let _ = child.wait();
            panic!("host daemon {name} not ready within 20 s");
        }
        Daemon {
            child: Some(child),
            name,
            dir,
        }
    }

    fn pid(&self) -> u32 {
        self.child.as_ref().unwrap().id()
    }

    /// kill -9, reaped.
    fn kill9(&mut self) {
        if let Some(mut c) = self.child.take() {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

impl Drop for Daemon {
    fn drop(&mut self) {
        if let Some(mut c) = self.child.take() {
            // SAFETY: a pid this test spawned and has not reaped.
            unsafe { libc::kill(c.id() as i32, libc::SIGTERM) };
            let t = Instant::now();
            while matches!(c.try_wait(), Ok(None)) && t.elapsed() < Duration::from_secs(10) {
                std::thread::sleep(Duration::from_millis(20));
            }
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

/// The run in `out` is under way: its metrics file holds `bytes` (within 60 s).
fn wait_started(out: &Path, bytes: u64) {
    let t = Instant::now();
    while std::fs::metadata(out.join("metrics.csv")).map_or(0, |m| m.len()) < bytes {
        assert!(
            t.elapsed() < Duration::from_secs(60),
            "the run did not start"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// `swarmseg run … --hosts HOSTS` into `out` under run id `id`, quiet and without pictures,
/// connecting to every host of `net`; `extra` after (a scenario file may come first in it).
fn over_hosts(
    net: &Net,
    base: &Path,
    out: &Path,
    id: &str,
    hosts: &str,
    extra: &[&str],
) -> Command {
    let connect = net.connect_all();
    let out = out.to_str().unwrap();
    let mut args = extra.to_vec();
    args.extend_from_slice(&[
        "-q",
        "--no-viz",
        "--out",
        out,
        "--run-id",
        id,
        "--hosts",
        hosts,
        "--zenoh-connect",
        &connect,
    ]);
    launcher(net, base, &args)
}

/// `swarmseg run` in the world's namespace with its own registry.
fn launcher(net: &Net, base: &Path, args: &[&str]) -> Command {
    let mut c = net.exec(&net.world, &sibling("swarmseg"));
    c.arg("run")
        .args(args)
        .env("SWARMSEG_RUNTIME_DIR", base.join("world"))
        .stdout(Stdio::piped())
        .stderr(Stdio::piped());
    c
}

fn run_to_end(mut c: Command, secs: u64) -> (ExitStatus, String) {
    let mut child = c.spawn().unwrap();
    let err = child.stderr.take().unwrap();
    let h = std::thread::spawn(move || {
        let mut s = String::new();
        let _ = std::io::Read::read_to_string(&mut BufReader::new(err), &mut s);
        s
    });
    let st = wait_with_watchdog(&mut child, secs);
    (st, h.join().unwrap())
}

fn json(p: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(p).unwrap()).unwrap()
}

/// Every robot pid the hosts reported (hosts.json).
fn remote_pids(hosts: &serde_json::Value) -> Vec<u32> {
    hosts["hosts"]
        .as_array()
        .unwrap()
        .iter()
        .flat_map(|h| h["pids"].as_array().unwrap().clone())
        .map(|p| p[1].as_u64().unwrap() as u32)
        .collect()
}

/// Nothing of run `id` left: no robot process, no file of the world's or a host's prefix.
fn assert_clean(id: &str, daemons: &[&Daemon], pids: &[u32], within: Duration) {
    let t = Instant::now();
    loop {
        let alive: Vec<u32> = pids
            .iter()
            .copied()
            .filter(|&p| swarmseg_ipc::pid_alive(p))
            .collect();
        let mut files = swarmseg_ipc::services::files_with_prefix(&format!("ss_{id}_"));
        for d in daemons {
            files.extend(swarmseg_ipc::services::files_with_prefix(
                &swarmseg_ipc::registry::RunInfo::host_prefix(&d.name, id),
            ));
        }
        if alive.is_empty() && files.is_empty() {
            return;
        }
        assert!(
            t.elapsed() < within,
            "run {id} left robots {alive:?} and files {files:?}"
        );
        std::thread::sleep(Duration::from_millis(50));
    }
}

#[test]
fn thirty_robots_over_three_hosts_in_lockstep_equal_sim_bit_for_bit() {
    let Some(net) = Net::new(3) else { return };
    let base = tmp_dir("mh-eq");
    let daemons: Vec<Daemon> = (1..=3).map(|k| Daemon::start(&net, k, &base)).collect();
    let out = base.join("run");
    let id = unique("eq");
    let common = [
        "--groups",
        "10,10,10",
        "--steps",
        "400",
        "--seed",
        "5",
        "--record-every",
        "1",
    ];
    // a loaded box must not make an action late (lockstep waits for it, then holds it)
    let timeout = ["--robot-timeout", "30"];
    let hosts = "h1:10,h2:10,h3:10";
    let args = [&common[..], &timeout[..]].concat();
    let (st, err) = run_to_end(over_hosts(&net, &base, &out, &id, hosts, &args), 300);
    assert!(st.success(), "multi-host run failed: {err}");
    let sim_out = base.join("sim");
    let mut sim = Command::new(sibling("swarmseg"));
    sim.args(["sim", "-q", "--no-viz", "--out", sim_out.to_str().unwrap()])
        .args(common)
        .stdout(Stdio::null())
        .stderr(Stdio::null());
    let sim_st = sim.status().unwrap();
    assert!(sim_st.success());
    let a = std::fs::read_to_string(out.join("trajectory.csv")).unwrap();
    let b = std::fs::read_to_string(sim_out.join("trajectory.csv")).unwrap();
    assert_eq!(a.lines().count(), 1 + 30 * 400);
    assert!(a == b, "trajectory.csv over three hosts differs from sim");
    // which robot ran where: the run directory and the summary say it
    let hosts = json(&out.join("hosts.json"));
    let names: Vec<&str> = hosts["hosts"]
        .as_array()
        .unwrap()
        .iter()
        .map(|h| h["name"].as_str().unwrap())
        .collect();
    assert_eq!(names, ["h1", "h2", "h3"]);
    assert_eq!(
        hosts["hosts"][1]["robots"],
        serde_json::json!((10..20).collect::<Vec<u32>>())
    );
    let s = json(&out.join("summary.json"));
    assert_eq!(s["runtime"]["late_actions"], 0, "{s}");
    assert_eq!(s["runtime"]["hosts"][2]["late_actions"], 0);
    assert!(
        s["runtime"]["hosts"][0]["round_trip_ms_p50"]
            .as_f64()
            .unwrap()
            > 0.0
    );
    // the launcher spawned no robot of its own: all 30 pids are the hosts'
    assert_eq!(remote_pids(&hosts).len(), 30);
    let refs: Vec<&Daemon> = daemons.iter().collect();
    assert_clean(&id, &refs, &remote_pids(&hosts), Duration::from_secs(10));
}

#[test]
fn a_host_killed_mid_run_fails_its_robots_at_one_tick_and_leaves_nothing() {
    let Some(net) = Net::new(3) else { return };
    let base = tmp_dir("mh-kill");
    let mut daemons: Vec<Daemon> = (1..=3).map(|k| Daemon::start(&net, k, &base)).collect();
    let out = base.join("run");
    let id = unique("kill");
    let args = [
        "--groups",
        "5,5,5",
        "--steps",
        "6000",
        "--failed-body",
        "remove",
        "--record-every",
        "20",
    ];
    let hosts = "h1,h2,h3";
    let mut c = over_hosts(&net, &base, &out, &id, hosts, &args);
    c.stderr(Stdio::null());
    let mut child = c.spawn().unwrap();
    // under way: metrics rows on disk
    wait_started(&out, 2000);
    let victim_robots: Vec<u32> = (0..15).filter(|r| r % 3 == 1).collect();
    let h2_dir = daemons[1].dir.clone();
    let h2_pid = daemons[1].pid();
    // one of h2's robots is stopped: it cannot leave by itself, the janitor must kill it
    let stuck = pids_of_run(&id, Some("--robot 4"));
    assert_eq!(stuck.len(), 1, "{stuck:?}");
    // SAFETY: a robot process of this test's run.
    unsafe { libc::kill(stuck[0] as i32, libc::SIGSTOP) };
    let janitor = pids_of_cmd(&format!("janitor --daemon-pid {h2_pid}"));
    assert_eq!(janitor.len(), 1, "h2's janitor: {janitor:?}");
    daemons[1].kill9();
    let st = wait_with_watchdog(&mut child, 300);
    assert!(st.success(), "{st}");
    let s = json(&out.join("summary.json"));
    let lost = &s["runtime"]["lost_hosts"];
    assert_eq!(lost.as_array().map(Vec::len), Some(1), "{s}");
    assert_eq!(lost[0]["name"], "h2");
    assert_eq!(lost[0]["robots"], serde_json::json!(victim_robots));
    // every robot of h2 failed at the same tick, the one the lost host names
    let failed = s["failed_robots"].as_array().unwrap();
    assert_eq!(failed.len(), 5, "{s}");
    for f in failed {
        assert!(victim_robots.contains(&(f["robot"].as_u64().unwrap() as u32)));
        assert_eq!(f["tick"], lost[0]["tick"], "{s}");
    }
    assert_eq!(s["ticks_run"], 6000);
    assert_eq!(s["segregated"], true, "the others did not segregate: {s}");
    let hosts = json(&out.join("hosts.json"));
    assert!(hosts["hosts"][1]["lost"].is_string());
    // the janitor of h2 stopped its robots and removed its shared memory; h1 and h3 reaped
    let refs: Vec<&Daemon> = daemons.iter().collect();
    assert_clean(&id, &refs, &remote_pids(&hosts), Duration::from_secs(10));
    assert!(
        !swarmseg_ipc::pid_alive(stuck[0]),
        "the stopped robot of h2 was not killed"
    );
    let t = Instant::now();
    while swarmseg_ipc::pid_alive(janitor[0]) {
        assert!(
            t.elapsed() < Duration::from_secs(10),
            "h2's janitor did not exit"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    let left = std::fs::read_dir(h2_dir.join("runs")).map_or(0, |d| d.count());
    assert_eq!(left, 0, "h2's scratch of the run is left");
}

#[test]
fn real_time_over_two_hosts_reports_latency_and_a_two_second_drop_shows_as_late_actions() {
    let Some(net) = Net::new(2) else { return };
    let base = tmp_dir("mh-rt");
    let daemons: Vec<Daemon> = (1..=2).map(|k| Daemon::start(&net, k, &base)).collect();
    let out = base.join("run");
    let id = unique("rt");
    let args = ["--mode", "realtime", "--rate", "50", "--steps", "400"];
    let hosts = "h1:5,h2:5";
    let mut c = over_hosts(&net, &base, &out, &id, hosts, &args);
    c.stderr(Stdio::null());
    let mut child = c.spawn().unwrap();
    let t = Instant::now();
    while !out.join("metrics.csv").exists() || t.elapsed() < Duration::from_millis(200) {
        assert!(
            t.elapsed() < Duration::from_secs(60),
            "the run did not start"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    // ~2 s in: the world's link to h1 drops every packet for 2 s, then heals
    std::thread::sleep(Duration::from_millis(1500));
    let rule = ["OUTPUT", "-o", "v1", "-j", "DROP"];
    let ipt = |op: &str| {
        let mut a = vec!["ip", "netns", "exec", &net.world, "iptables", op];
        a.extend_from_slice(&rule);
        sh(&a)
    };
    ipt("-A").expect("iptables in the world's namespace");
    std::thread::sleep(Duration::from_secs(2));
    ipt("-D").unwrap();
    let st = wait_with_watchdog(&mut child, 120);
    assert!(st.success(), "{st}");
    let s = json(&out.join("summary.json"));
    let rt = &s["runtime"];
    assert_eq!(s["ticks_run"], 400, "{s}");
    assert!(
        rt["lost_hosts"].is_null(),
        "a 2 s drop is within the lease: {s}"
    );
    let (h1, h2) = (&rt["hosts"][0], &rt["hosts"][1]);
    let late1 = h1["late_actions"].as_u64().unwrap();
    let late2 = h2["late_actions"].as_u64().unwrap();
    // 2 s at 50 Hz is 100 ticks of 5 robots: h1's were late then, and not after it healed
    assert!(late1 >= 5 * 50, "h1 late {late1}: {s}");
    assert!(late1 < 5 * 300, "h1 never recovered: {late1}: {s}");
    assert!(late2 < late1, "h2 {late2} ≥ h1 {late1}");
    for h in [h1, h2] {
        let p50 = h["round_trip_ms_p50"].as_f64().unwrap();
        let p99 = h["round_trip_ms_p99"].as_f64().unwrap();
        assert!(p50 > 0.0 && p99 >= p50, "{h}");
    }
    assert!(rt["late_fraction"].as_f64().unwrap() > 0.0);
    assert!(rt["lateness_ms_p99"].as_f64().unwrap() > 0.0, "{s}");
    let hosts = json(&out.join("hosts.json"));
    let refs: Vec<&Daemon> = daemons.iter().collect();
    assert_clean(&id, &refs, &remote_pids(&hosts), Duration::from_secs(10));
}

#[test]
fn a_missing_host_stops_the_run_before_tick_0_with_its_name() {
    let Some(net) = Net::new(1) else { return };
    let base = tmp_dir("mh-miss");
    let _d = Daemon::start(&net, 1, &base);
    let out = base.join("run");
    let id = unique("miss");
    let args = ["--hosts-timeout", "2"];
    let hosts = "h1,nowhere";
    let (st, err) = run_to_end(over_hosts(&net, &base, &out, &id, hosts, &args), 120);
    assert!(!st.success());
    assert!(err.contains("[\"nowhere\"]"), "{err}");
    assert!(err.contains("--hosts-timeout"), "{err}");
    assert!(swarmseg_ipc::services::files_with_prefix(&format!("ss_{id}_")).is_empty());
}

#[test]
fn communication_rounds_cross_hosts_bit_for_bit() {
    // the Sec. 3.3 estimators: 137 consensus rounds per tick, each a batch each way
    let Some(net) = Net::new(2) else { return };
    let base = tmp_dir("mh-rounds");
    let _daemons: Vec<Daemon> = (1..=2).map(|k| Daemon::start(&net, k, &base)).collect();
    let scenario =
        PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../examples/estimator-fig-5-11.toml");
    let out = base.join("run");
    let id = unique("rounds");
    let sc = scenario.to_str().unwrap();
    let args = [sc, "--steps", "12", "--record-every", "1"];
    let hosts = "h1,h2";
    let (st, err) = run_to_end(over_hosts(&net, &base, &out, &id, hosts, &args), 300);
    assert!(st.success(), "{err}");
    let sim_out = base.join("sim");
    let sim_st = Command::new(sibling("swarmseg"))
        .args([
            "sim",
            sc,
            "-q",
            "--no-viz",
            "--steps",
            "12",
            "--record-every",
            "1",
        ])
        .arg("--out")
        .arg(&sim_out)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .status()
        .unwrap();
    assert!(sim_st.success());
    let a = std::fs::read_to_string(out.join("trajectory.csv")).unwrap();
    let b = std::fs::read_to_string(sim_out.join("trajectory.csv")).unwrap();
    assert!(a.lines().count() > 12);
    assert!(
        a == b,
        "the estimator's rounds across hosts differ from sim"
    );
    let s = json(&out.join("summary.json"));
    assert_eq!(s["rounds_per_tick"], 137);
    assert_eq!(s["runtime"]["late_actions"], 0);
}

#[test]
fn a_remote_robot_process_that_dies_fails_like_a_local_one() {
    let Some(net) = Net::new(1) else { return };
    let base = tmp_dir("mh-robot");
    let d = Daemon::start(&net, 1, &base);
    let out = base.join("run");
    let id = unique("rdie");
    let args = ["--steps", "3000", "--record-every", "20"];
    let hosts = "h1:5";
    let mut c = over_hosts(&net, &base, &out, &id, hosts, &args);
    c.stderr(Stdio::null());
    let mut child = c.spawn().unwrap();
    wait_started(&out, 2000);
    // robot 3 runs on h1 (robots 0–4 there): the daemon spawned it
    let victims = pids_of_run(&id, Some("--robot 3"));
    assert_eq!(victims.len(), 1, "{victims:?}");
    // SAFETY: a robot process of this test's run (its daemon is this test's child).
    unsafe { libc::kill(victims[0] as i32, libc::SIGKILL) };
    let st = wait_with_watchdog(&mut child, 300);
    assert!(st.success(), "{st}");
    let s = json(&out.join("summary.json"));
    let failed = s["failed_robots"].as_array().unwrap();
    assert_eq!(failed.len(), 1, "{s}");
    assert_eq!(failed[0]["robot"], 3);
    assert_eq!(s["ticks_run"], 3000);
    // one robot, not its host: no lost host is named
    assert!(s["runtime"]["lost_hosts"].is_null(), "{s}");
    let hosts = json(&out.join("hosts.json"));
    assert!(
        hosts["hosts"][0]["lost"].is_null(),
        "the host itself was not lost"
    );
    assert_clean(&id, &[&d], &remote_pids(&hosts), Duration::from_secs(10));
}

#[test]
fn a_host_of_another_protocol_is_refused_naming_both_versions() {
    // no namespaces needed: a zenoh session of this test plays a host of protocol 5, on a
    // free port (asked of the kernel, then bound by zenoh: another test may take it in
    // between, so a port in use is tried again with another)
    let (ep, old) = (0..10)
        .find_map(|_| {
            let port = std::net::TcpListener::bind("127.0.0.1:0")
                .ok()?
                .local_addr()
                .ok()?
                .port();
            let ep = format!("tcp/127.0.0.1:{port}");
            swarmseg_net::open(&swarmseg_net::Endpoints::peer(vec![], vec![ep.clone()]))
                .ok()
                .map(|s| (ep, s))
        })
        .expect("no free port for the old host's zenoh session in 10 tries");
    use swarmseg_net::zenoh::Wait;
    let _token = old
        .liveliness()
        .declare_token(swarmseg_net::keys::host_token("old", 5, 2))
        .wait()
        .unwrap();
    let base = tmp_dir("mh-proto");
    let id = unique("proto");
    let out = base.join("run");
    let mut c = Command::new(sibling("swarmseg"));
    c.args(["run", "-q", "--no-viz", "--run-id", &id, "--hosts", "old"])
        .args(["--zenoh-connect", &ep, "--hosts-timeout", "5", "--out"])
        .arg(&out)
        .env("SWARMSEG_RUNTIME_DIR", base.join("world"))
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::piped());
    let (st, err) = run_to_end(c, 120);
    assert!(!st.success());
    assert!(
        err.contains("host old speaks swarmseg protocol 5")
            && err.contains(&format!(
                "this run {}",
                swarmseg_ipc::wire::PROTOCOL_VERSION
            )),
        "{err}"
    );
    assert!(swarmseg_ipc::services::files_with_prefix(&format!("ss_{id}_")).is_empty());
}

#[test]
fn a_partition_longer_than_the_lease_loses_the_host_and_its_return_is_refused() {
    let Some(net) = Net::new(2) else { return };
    let base = tmp_dir("mh-part");
    let daemons: Vec<Daemon> = (1..=2)
        .map(|k| Daemon::start_with(&net, k, &base, &["--lease-ms", "1500"]))
        .collect();
    let out = base.join("run");
    let id = unique("part");
    let args = [
        "--lease-ms",
        "1500",
        "--mode",
        "realtime",
        "--rate",
        "50",
        "--steps",
        "600",
    ];
    let hosts = "h1:5,h2:5";
    let mut c = over_hosts(&net, &base, &out, &id, hosts, &args);
    c.stderr(Stdio::null());
    let mut child = c.spawn().unwrap();
    wait_started(&out, 500);
    // h1 unreachable for 4 s, well past the 1.5 s lease, then reachable again
    let ipt = |op: &str| {
        sh(&[
            "ip", "netns", "exec", &net.world, "iptables", op, "OUTPUT", "-o", "v1", "-j", "DROP",
        ])
    };
    ipt("-A").expect("iptables in the world's namespace");
    std::thread::sleep(Duration::from_secs(4));
    ipt("-D").unwrap();
    let st = wait_with_watchdog(&mut child, 120);
    assert!(st.success(), "{st}");
    let s = json(&out.join("summary.json"));
    assert_eq!(s["ticks_run"], 600, "the run goes on: {s}");
    let lost = &s["runtime"]["lost_hosts"];
    assert_eq!(lost.as_array().map(Vec::len), Some(1), "{s}");
    assert_eq!(lost[0]["name"], "h1");
    let failed = s["failed_robots"].as_array().unwrap();
    assert_eq!(failed.len(), 5, "{s}");
    assert!(failed.iter().all(|f| f["robot"].as_u64().unwrap() < 5));
    let hosts = json(&out.join("hosts.json"));
    assert!(hosts["hosts"][0]["lost"].is_string());
    assert!(hosts["hosts"][1]["lost"].is_null());
    // the partitioned host stopped its robots when it lost the world side, and came back
    // (its token returned): refused for this run
    assert_eq!(hosts["hosts"][0]["refused_rejoin"], true, "{hosts}");
    let refs: Vec<&Daemon> = daemons.iter().collect();
    assert_clean(&id, &refs, &remote_pids(&hosts), Duration::from_secs(10));
}
