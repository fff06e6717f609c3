//! The hardware bridge end to end, against robot software we did not write: a Zenoh router
//! (eclipse-zenoh), the Robotarium's own simulator wrapped as ROS 2 robots by
//! `tests/bridge/robotarium_node.py` (zenoh-ros2-sdk, rmw_zenoh's wire format), and
//! `swarmseg run --bridge` with some robots' bodies owned by `swarmseg-bridge`.
//!
//! The Python side comes from `scripts/py-env.sh` (a pinned venv; `SWARMSEG_PEER_PYTHON` overrides).
//! Without it the tests print why and pass, unless `SWARMSEG_REQUIRE_BRIDGE_PEERS` is set (CI
//! sets it), in which case they fail. Every child has a watchdog and dies with the test.

use std::io::Write as _;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};
use swarmseg_bridge::ros2::{self, Measured, MsgType};
use zenoh::Wait;

#[path = "bridge_support/mod.rs"]
mod support;
use support::*;

/// A Zenoh router (eclipse-zenoh) on a free loopback port, multicast off: its endpoint.
fn start_router(procs: &mut Procs, py: &Path, stderr: Stdio) -> String {
    let mut r = Command::new(py);
    r.arg(repo().join("tests/bridge/zenoh_router.py"))
        .args(["--listen", "tcp/127.0.0.1:0"])
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(stderr);
    let k = procs.spawn("router", r);
    let ready = wait_line(procs.child(k), "READY", 30);
    ready
        .split_whitespace()
        .nth(1)
        .expect("READY <endpoint>")
        .to_string()
}

/// `--poses=x,y,θ;...` for the Robotarium node and the emulator.
fn poses_arg(poses: &[[f64; 3]]) -> String {
    let each: Vec<String> = poses
        .iter()
        .map(|p| format!("{},{},{}", p[0], p[1], p[2]))
        .collect();
    format!("--poses={}", each.join(";"))
}

struct Peers {
    procs: Procs,
    endpoint: String,
    node: usize,
    node_report: PathBuf,
}

/// A router on a free loopback port and the Robotarium node for `names` at `poses`.
fn start_peers(
    py: &Path,
    dir: &Path,
    names: &[String],
    poses: &[[f64; 3]],
    extra: &[&str],
) -> Peers {
    let mut procs = Procs::default();
    let endpoint = start_router(
        &mut procs,
        py,
        std::fs::File::create(dir.join("router.err"))
            .unwrap()
            .into(),
    );
    let node_report = dir.join("node.json");
    let mut n = Command::new(py);
    n.arg(repo().join("tests/bridge/robotarium_node.py"))
        .args(["--router", &endpoint, "--names", &names.join(",")])
        .arg(poses_arg(poses))
        .args(["--report".as_ref(), node_report.as_os_str()])
        .args(extra)
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(std::fs::File::create(dir.join("node.err")).unwrap());
    let node = procs.spawn("robotarium node", n);
    wait_line(procs.child(node), "READY", 60);
    Peers {
        procs,
        endpoint,
        node,
        node_report,
    }
}

/// The radial swarm of these tests: 15 robots in 5 groups at the Robotarium's scale, on
/// unicycle bodies, with `bridged` owned by the bridge. Returns the scenario path and each
/// bridged robot's initial pose (centre x, y, heading) for the Robotarium.
fn scenario(dir: &Path, seed: u64, steps: u64, bridged: &[u32]) -> (PathBuf, Vec<[f64; 3]>) {
    // spread-out start positions from a small deterministic generator
    let mut s = seed
        .wrapping_mul(6364136223846793005)
        .wrapping_add(1442695040888963407);
    let mut next = || {
        s = s
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (s >> 11) as f64 / (1u64 << 53) as f64
    };
    let mut pts: Vec<[f64; 2]> = Vec::new();
    while pts.len() < 15 {
        let p = [-1.3 + 2.6 * next(), -0.75 + 1.5 * next()];
        if pts.iter().all(|q| (q[0] - p[0]).hypot(q[1] - p[1]) > 0.3) {
            pts.push(p);
        }
    }
    let list: Vec<String> = pts
        .iter()
        .map(|p| format!("[{}, {}]", p[0], p[1]))
        .collect();
    let ids: Vec<String> = bridged.iter().map(u32::to_string).collect();
    let text = format!(
        "name = \"bridge-test\"\nseed = {seed}\nsteps = {steps}\ndt = 0.033\ncomm_radius = 0.48\n\
         [groups]\nsizes = [3, 3, 3, 3, 3]\n\
         [initial]\ndistribution = \"explicit\"\npositions = [{}]\n\
         [physics]\nbody = \"unicycle\"\n\
         [controller]\nkind = \"radial\"\nscenario = 2\nd = 0.19\ngamma = 4.0\nkp = 0.001\n\
         kd = 0.005\nkomega = 0.03\nkbeta = 0.1\nreference_point = [0.0, 0.0]\n\
         [record]\nevery = 1\n[bridge]\nrobots = [{}]\n",
        list.join(", "),
        ids.join(", ")
    );
    let path = dir.join("scenario.toml");
    std::fs::write(&path, text).unwrap();
    // the controlled point is 0.05 m ahead of the centre (the bridge's projection distance)
    let poses = bridged
        .iter()
        .map(|&i| {
            let th = 0.7 * f64::from(i) - 2.0;
            let p = pts[i as usize];
            [p[0] - 0.05 * th.cos(), p[1] - 0.05 * th.sin(), th]
        })
        .collect();
    (path, poses)
}

fn bridge_config(dir: &Path, endpoint: &str, extra: &str) -> PathBuf {
    let p = dir.join("bridge.toml");
    std::fs::write(
        &p,
        format!(
            "[zenoh]\nconnect = [\"{endpoint}\"]\nnode_name = \"swarmseg_bridge_test\"\n\
             [defaults]\nname_template = \"gb_{{id}}\"\n\
             [safety]\narena_min = [-1.6, -1.0]\narena_max = [1.6, 1.0]\n{extra}"
        ),
    )
    .unwrap();
    p
}

/// A plain zenoh client of the router (a tool, or a hostile peer).
fn client(endpoint: &str) -> zenoh::Session {
    let mut zc = zenoh::Config::default();
    zc.insert_json5("mode", "\"client\"").unwrap();
    zc.insert_json5("connect/endpoints", &format!("[\"{endpoint}\"]"))
        .unwrap();
    zc.insert_json5("scouting/multicast/enabled", "false")
        .unwrap();
    zenoh::open(zc).wait().unwrap()
}

/// `swarmseg run SC ARGS --no-viz -q --run-id RID [--bridge CFG] --out OUT`, with its own run
/// registry and its output in `dir/run.out`, `dir/run.err`.
fn run_cmd(
    dir: &Path,
    sc: &Path,
    args: &[&str],
    rid: &str,
    bridge: Option<&PathBuf>,
    out: &Path,
    runtime: &Path,
) -> Command {
    let mut c = Command::new(swarmseg_bin());
    c.arg("run")
        .arg(sc)
        .args(args)
        .args(["--no-viz", "-q", "--run-id", rid]);
    if let Some(b) = bridge {
        c.arg("--bridge").arg(b);
    }
    c.arg("--out")
        .arg(out)
        .env("SWARMSEG_RUNTIME_DIR", runtime)
        .stdin(Stdio::null())
        .stdout(std::fs::File::create(dir.join("run.out")).unwrap())
        .stderr(std::fs::File::create(dir.join("run.err")).unwrap());
    c
}

/// Wait (at most 120 s) until the run in `out` has written `bytes` of metrics: it is moving.
fn wait_metrics(out: &Path, bytes: u64) {
    let t = Instant::now();
    while std::fs::metadata(out.join("metrics.csv")).map_or(0, |m| m.len()) < bytes {
        assert!(
            t.elapsed() < Duration::from_secs(120),
            "the run in {} made no progress",
            out.display()
        );
        std::thread::sleep(Duration::from_millis(20));
    }
}

#[test]
fn a_bridged_swarm_segregates_with_the_robotarium_and_garbage_is_counted() {
    let Some(py) = python() else { return };
    let _one = serial();
    let t0 = std::time::SystemTime::now();
    let rid = run_id("bridge-e2e");
    let dir = unique_dir("e2e");
    let bridged = [2u32, 5, 8, 11, 14];
    let (sc, poses) = scenario(&dir, 11, 1200, &bridged);
    let names: Vec<String> = bridged.iter().map(|i| format!("gb_{i}")).collect();
    let mut peers = start_peers(
        &py,
        &dir,
        &names,
        &poses,
        &["--lockstep", "--cmd-timeout", "30"],
    );
    let cfg = bridge_config(&dir, &peers.endpoint, "barrier = true\n");
    let out = dir.join("run");
    let runtime = dir.join("runtime");
    let run = peers.procs.spawn(
        "swarmseg run",
        run_cmd(
            &dir,
            &sc,
            &["--mode", "lockstep"],
            &rid,
            Some(&cfg),
            &out,
            &runtime,
        ),
    );

    // once the swarm moves, inject what a broken or hostile peer might publish on a bridged
    // robot's pose topic: 4 undecodable payloads and 1 well-formed pose from the past
    wait_metrics(&out, 2000);
    // the ROS 2 graph, as zenoh-ros2-sdk's discovery (`ros2 topic info -v`) reads it
    let graph = Command::new(&py)
        .arg(repo().join("tests/bridge/ros_graph.py"))
        .args(["--router", &peers.endpoint, "/gb_5/cmd_vel", "/gb_5/odom"])
        .stdin(Stdio::null())
        .output()
        .unwrap();
    assert!(
        graph.status.success(),
        "ros_graph.py: {}",
        String::from_utf8_lossy(&graph.stderr)
    );
    let g: serde_json::Value = serde_json::from_slice(&graph.stdout).unwrap();
    let has = |topic: &str, side: &str, node: &str, ty: &str| {
        g[topic][side]
            .as_array()
            .is_some_and(|v| v.iter().any(|e| e["node"] == node && e["type"] == ty))
    };
    assert!(
        has(
            "/gb_5/cmd_vel",
            "publishers",
            "swarmseg_bridge_test",
            "geometry_msgs/msg/Twist"
        ),
        "the bridge does not show as the publisher of /gb_5/cmd_vel: {g}"
    );
    assert!(
        has(
            "/gb_5/odom",
            "subscribers",
            "swarmseg_bridge_test",
            "nav_msgs/msg/Odometry"
        ),
        "the bridge does not show as a subscriber of /gb_5/odom: {g}"
    );
    assert!(
        has(
            "/gb_5/cmd_vel",
            "subscribers",
            "robotarium_gb_5",
            "geometry_msgs/msg/Twist"
        ),
        "{g}"
    );
    let session = client(&peers.endpoint);
    let key = ros2::topic_key(0, "/gb_5/odom", MsgType::Odometry);
    let old = ros2::encode_measured(
        MsgType::Odometry,
        &Measured {
            stamp_ns: 0,
            x: 9.0,
            y: 9.0,
            theta: 0.0,
            twist: None,
        },
        "world",
        "gb_5/base_link",
    );
    let mut truncated = old.clone();
    truncated.truncate(100);
    let mut nan = old.clone();
    nan[44..52].copy_from_slice(&f64::NAN.to_le_bytes()); // pose.position.x
    let garbage: Vec<Vec<u8>> = vec![
        vec![],
        vec![0xde, 0xad, 0xbe, 0xef, 1, 2, 3],
        truncated,
        nan,
    ];
    for g in &garbage {
        session.put(key.clone(), g.clone()).wait().unwrap();
    }
    session.put(key.clone(), old).wait().unwrap();
    std::thread::sleep(Duration::from_millis(200));
    session.close().wait().unwrap();

    let st = peers.procs.wait(run, 240.0);
    assert!(
        st.success(),
        "swarmseg run failed: {st}: {}",
        std::fs::read_to_string(dir.join("run.err")).unwrap_or_default()
    );
    let st = peers.procs.term(peers.node, 60.0);
    assert!(st.success(), "robotarium node: {st}");

    let s = json(&out.join("summary.json"));
    let rt = &s["runtime"];
    assert_eq!(
        s["segregated"], true,
        "swarm not segregated: final error {}",
        s["final_error"]
    );
    assert!(s["first_segregated_tick"].as_u64().is_some());
    assert_eq!(rt["bridged_robots"], serde_json::json!(bridged));
    for r in rt["bridge_reports_per_robot"].as_array().unwrap() {
        assert!(
            r.as_u64().unwrap() >= 1190,
            "a bridged robot reported {r} times in 1200 ticks"
        );
    }
    assert_eq!(
        rt["bridge_late_ticks"], 0,
        "lockstep waited in vain for the bridge"
    );
    // tick 0 waits for the first pose: no tick without a fresh report (it was 1 per robot)
    assert_eq!(
        rt["bridge_stale_ticks_per_robot"],
        serde_json::json!([0, 0, 0, 0, 0]),
        "{rt}"
    );

    // the pictures mark the bridged robots (the replay's data names them)
    let o = Command::new(swarmseg_bin())
        .arg("report")
        .arg(&out)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let html = std::fs::read_to_string(out.join("report.html")).unwrap();
    assert!(
        html.contains("\"bridged\":[2,5,8,11,14]"),
        "report.html does not name the bridged robots"
    );

    let b = json(&out.join("bridge-ros2.json"));
    assert_eq!(b["exit"], "world said stop");
    assert_eq!(b["malformed_payloads"], garbage.len() as u64, "{b}");
    assert!(
        b["out_of_order_poses"].as_u64().unwrap() >= 1,
        "the pose from the past was taken: {b}"
    );
    assert_eq!(b["commands_from_world"], 1200);
    assert_eq!(b["barrier_failures"], 0, "{b}");
    assert!(b["latency_ms_p50"].as_f64().unwrap() > 0.0);

    let n = json(&peers.node_report);
    assert_eq!(
        n["validator_errors"],
        serde_json::json!({}),
        "the Robotarium's validator: {}",
        n["validator"]["output"]
    );
    assert_eq!(
        n["malformed"], 0,
        "the bridge sent something the robots could not decode"
    );
    for name in &names {
        assert!(
            n["commands_received"][name].as_u64().unwrap() >= 1200,
            "{name}: {}",
            n["commands_received"]
        );
    }
    // the world's record of a bridged robot is the Robotarium's pose (its controlled point)
    let last: Vec<Vec<f64>> = serde_json::from_value(n["final_poses"].clone()).unwrap();
    let traj = std::fs::read_to_string(out.join("trajectory.csv")).unwrap();
    let final_tick = traj
        .lines()
        .last()
        .unwrap()
        .split(',')
        .next()
        .unwrap()
        .to_string();
    for (k, &id) in bridged.iter().enumerate() {
        let row: Vec<f64> = traj
            .lines()
            .filter(|l| l.starts_with(&format!("{final_tick},")))
            .map(|l| {
                l.split(',')
                    .map(|x| x.parse().unwrap_or(f64::NAN))
                    .collect::<Vec<f64>>()
            })
            .find(|r| r[2] as u32 == id)
            .unwrap();
        let (x, y, th) = (last[k][0], last[k][1], last[k][2]);
        let (px, py) = (x + 0.05 * th.cos(), y + 0.05 * th.sin());
        let gap = (row[4] - px).hypot(row[5] - py);
        assert!(
            gap < 0.02,
            "robot {id}: world ({}, {}) vs Robotarium point ({px}, {py})",
            row[4],
            row[5]
        );
    }
    // every peer ended (router, Robotarium node, bridge, run): none left shared memory behind
    // (the router's shared-memory transport is off: with it on, eclipse-zenoh leaves a
    // `/dev/shm/<id>.zenoh` segment after a clean exit)
    drop(peers);
    let left = zenoh_segments_since(t0);
    assert!(left.is_empty(), "Zenoh shared memory left behind: {left:?}");
}

#[test]
fn the_watchdog_stops_the_robots_when_the_world_is_killed() {
    let Some(py) = python() else { return };
    let _one = serial();
    let rid = run_id("bridge-watchdog");
    let dir = unique_dir("watchdog");
    let bridged = [0u32, 6, 9, 13];
    let (sc, poses) = scenario(&dir, 23, 1_000_000, &bridged);
    let names: Vec<String> = bridged.iter().map(|i| format!("gb_{i}")).collect();
    let mut peers = start_peers(&py, &dir, &names, &poses, &["--cmd-timeout", "30"]);
    let cfg = bridge_config(&dir, &peers.endpoint, "world_gone_exit_s = 1.0\n");
    let out = dir.join("run");
    let runtime = dir.join("runtime");
    let run = peers.procs.spawn(
        "swarmseg run",
        run_cmd(
            &dir,
            &sc,
            &["--mode", "realtime", "--rate", "30.3"],
            &rid,
            Some(&cfg),
            &out,
            &runtime,
        ),
    );
    // the robots are moving (about 3 s of real time), then the world dies without a word
    wait_metrics(&out, 4000);
    // the e-stop: SIGUSR1 latches every robot to zero until `arm` on the bridge's Zenoh key
    let bridge_pid = pid_with_args(&["swarmseg-bridge", "--run", rid.as_str()])
        .expect("the bridge process of this run");
    let estop_ns = unix_ns();
    signal(bridge_pid, libc::SIGUSR1);
    std::thread::sleep(Duration::from_millis(1500));
    let session = client(&peers.endpoint);
    let arm_ns = unix_ns();
    session
        .put("swarmseg/swarmseg_bridge_test/estop", "arm")
        .wait()
        .unwrap();
    session.close().wait().unwrap();
    std::thread::sleep(Duration::from_millis(1500));
    let info = json(&runtime.join(format!("{rid}.json")));
    let world = info["world_pid"].as_u64().unwrap() as u32;
    let killed_ns = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .unwrap()
        .as_nanos() as i64;
    // SAFETY: the world process our own launcher child started (pid from its run registry).
    unsafe {
        libc::kill(world as i32, libc::SIGKILL);
    }
    peers.procs.wait(run, 60.0); // the launcher ends (without a summary: the world died)
    std::thread::sleep(Duration::from_millis(300));
    let st = peers.procs.term(peers.node, 60.0);
    // the moments, for whoever reads a failure
    std::fs::write(
        dir.join("times.json"),
        format!("{{\"estop_ns\": {estop_ns}, \"arm_ns\": {arm_ns}, \"killed_ns\": {killed_ns}}}\n"),
    )
    .unwrap();
    assert!(
        st.success(),
        "robotarium node: {st}: {}",
        std::fs::read_to_string(dir.join("node.err")).unwrap_or_default()
    );

    let b = json(&out.join("bridge-ros2.json"));
    assert_eq!(b["exit"], "world gone", "{b}");
    assert!(
        b["watchdog_trips"].as_u64().unwrap() >= bridged.len() as u64,
        "{b}"
    );
    let n = json(&peers.node_report);
    for name in &names {
        let log: Vec<(i64, f64, f64)> = n["command_log"][name]
            .as_array()
            .unwrap()
            .iter()
            .map(|e| {
                (
                    e[0].as_i64().unwrap(),
                    e[1].as_f64().unwrap(),
                    e[2].as_f64().unwrap(),
                )
            })
            .collect();
        assert!(
            log.iter()
                .any(|c| c.0 < killed_ns && (c.1 != 0.0 || c.2 != 0.0)),
            "{name} never moved before the kill"
        );
        let moving = |c: &&(i64, f64, f64)| c.1 != 0.0 || c.2 != 0.0;
        // e-stop: a zero at once, no motion while latched, motion again once re-armed
        let stop = log
            .iter()
            .find(|c| c.0 > estop_ns && !moving(c))
            .unwrap_or_else(|| panic!("{name}: no zero command after the e-stop"));
        // the bridge stops it at once (its own log); the robot has it a little later (the
        // Python peer's callbacks wait for its simulation step on a loaded machine)
        let id: u64 = name.trim_start_matches("gb_").parse().unwrap();
        let sent = b["stops"]
            .as_array()
            .unwrap()
            .iter()
            .find(|s| s[0] == id && s[1].as_i64().unwrap() > estop_ns && s[2] == "estop")
            .unwrap_or_else(|| panic!("{name}: the bridge logged no e-stop: {b}"));
        let sent_ms = (sent[1].as_i64().unwrap() - estop_ns) as f64 * 1e-6;
        assert!(
            sent_ms < 50.0,
            "{name}: the bridge's e-stop took {sent_ms:.0} ms"
        );
        let stop_ms = (stop.0 - estop_ns) as f64 * 1e-6;
        assert!(
            stop_ms < 500.0,
            "{name}: the robot got the e-stop after {stop_ms:.0} ms"
        );
        assert!(
            !log.iter()
                .any(|c| c.0 > stop.0 && c.0 < arm_ns && moving(&c)),
            "{name}: moved while the e-stop was latched"
        );
        assert!(
            log.iter()
                .any(|c| c.0 > arm_ns && c.0 < killed_ns && moving(&c)),
            "{name}: never moved again after re-arming"
        );
        let first_zero = log
            .iter()
            .find(|c| c.0 > killed_ns && c.1 == 0.0 && c.2 == 0.0)
            .unwrap_or_else(|| panic!("{name}: no zero command after the world died"));
        let after_ms = (first_zero.0 - killed_ns) as f64 * 1e-6;
        // when the bridge sent it (its own clock, the same machine's): the watchdog's promise
        let id: u64 = name.trim_start_matches("gb_").parse().unwrap();
        let sent = b["stops"]
            .as_array()
            .unwrap()
            .iter()
            .find(|s| s[0] == id && s[1].as_i64().unwrap() > killed_ns && s[2] == "watchdog")
            .unwrap_or_else(|| panic!("{name}: the bridge logged no watchdog stop: {b}"));
        let sent_ms = (sent[1].as_i64().unwrap() - killed_ns) as f64 * 1e-6;
        eprintln!("{name}: the bridge stopped it {sent_ms:.1} ms after the world was killed");
        // 250 ms from the last command, which went out before the kill (the bridge loop polls
        // every 2 ms; 50 ms for a loaded machine's scheduling)
        assert!(
            sent_ms <= 250.0 + 50.0,
            "{name}: the bridge stopped it {sent_ms:.0} ms after the kill"
        );
        eprintln!("{name}: zero command {after_ms:.1} ms after the world was killed");
        // and the robot has it soon after (the Python peer's callback latency on a loaded machine
        // adds to the bridge's)
        assert!(
            after_ms <= 250.0 + 400.0,
            "{name}: stopped {after_ms:.0} ms after the kill"
        );
        assert!(
            log.iter()
                .all(|c| c.0 < first_zero.0 || (c.1 == 0.0 && c.2 == 0.0)),
            "{name}: moved again after the watchdog stopped it"
        );
    }
}

#[test]
fn stamped_commands_and_motion_capture_poses_through_the_hw_emulator() {
    // the other message pair (TwistStamped out, PoseStamped in: a mocap set-up), with actuator
    // delay and pose noise, against our own ROS 2 robot emulator
    let Some(py) = python() else { return };
    let _one = serial();
    let rid = run_id("bridge-emu");
    let dir = unique_dir("emulator");
    let bridged = [1u32, 7, 12];
    let (sc, poses) = scenario(&dir, 5, 240, &bridged);
    // robot 7's controller freezes (SIGSTOP) for 60 ticks: its real body must stop meanwhile
    let mut text = std::fs::read_to_string(&sc).unwrap();
    text.push_str("[[faults.robot]]\ntick = 60\nrobot = 7\nkind = \"freeze\"\nticks = 60\n");
    std::fs::write(&sc, text).unwrap();
    let mut procs = Procs::default();
    let endpoint = start_router(&mut procs, &py, Stdio::null());
    let names: Vec<String> = bridged.iter().map(|i| format!("gb_{i}")).collect();
    let report = dir.join("emulator.json");
    let mut e = Command::new(env!("CARGO_BIN_EXE_swarmseg-hw-emulator"));
    e.args(["--connect", &endpoint, "--names", &names.join(",")])
        .arg(poses_arg(&poses))
        .args(["--feedback", "pose_stamped", "--command", "twist_stamped"])
        .args(["--pose-topic", "mocap/{name}/pose", "--rate", "30.3"])
        .args(["--latency-ms", "20", "--pose-noise", "0.002", "--seed", "9"])
        .arg("--report")
        .arg(&report)
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(std::fs::File::create(dir.join("emulator.err")).unwrap());
    let em = procs.spawn("hw emulator", e);
    wait_line(procs.child(em), "READY", 30);
    let cfg = bridge_config(&dir, &endpoint, "");
    let text = std::fs::read_to_string(&cfg).unwrap().replace(
        "name_template = \"gb_{id}\"\n",
        "name_template = \"gb_{id}\"\ncommand = \"twist_stamped\"\nfeedback = \"pose_stamped\"\n\
         pose_topic = \"mocap/{name}/pose\"\n",
    );
    std::fs::write(&cfg, text).unwrap();
    let out = dir.join("run");
    let run = procs.spawn(
        "swarmseg run",
        run_cmd(
            &dir,
            &sc,
            &["--mode", "realtime", "--rate", "30.3"],
            &rid,
            Some(&cfg),
            &out,
            &dir.join("runtime"),
        ),
    );
    let st = procs.wait(run, 120.0);
    assert!(
        st.success(),
        "swarmseg run: {st}: {}",
        std::fs::read_to_string(dir.join("run.err")).unwrap_or_default()
    );
    let st = procs.term(em, 30.0);
    assert!(st.success(), "emulator: {st}");

    let s = json(&out.join("summary.json"));
    for r in s["runtime"]["bridge_reports_per_robot"].as_array().unwrap() {
        assert!(
            r.as_u64().unwrap() >= 200,
            "a bridged robot reported {r} times in 240 ticks"
        );
    }
    let b = json(&out.join("bridge-ros2.json"));
    assert_eq!(b["malformed_payloads"], 0, "{b}");
    assert_eq!(b["missing_attachments"], 0, "{b}");
    assert_eq!(b["exit"], "world said stop");
    let n = json(&report);
    for name in &names {
        assert!(
            // about one per tick (none before the first pose); while frozen, gb_7 gets a zero
            // every stop_period (100 ms) instead
            n["commands_received"][name].as_u64().unwrap()
                >= if name == "gb_7" { 150 } else { 200 },
            "{name}: {n}"
        );
        assert_eq!(n["malformed"][name], 0, "{name}");
        assert_eq!(n["missing_attachments"][name], 0, "{name}");
        // the bridge saturates in wheel space: the robot never sees an over-limit command
        assert_eq!(
            n["saturated"][name], 0,
            "{name}: over-limit commands reached the robot"
        );
    }
    assert!(
        n["stamped_latency_ms"]["count"].as_u64().unwrap() >= 600,
        "{}",
        n["stamped_latency_ms"]
    );
    // the frozen controller: the bridge stopped its robot (the world's action_age_s grew past
    // the watchdog), and the robot got zero commands while the others moved on
    assert!(b["silent_controller_stops"].as_u64().unwrap() >= 1, "{b}");
    let log7 = n["command_log"]["gb_7"].as_array().unwrap();
    assert!(
        log7.iter()
            .any(|c| c[1].as_f64() == Some(0.0) && c[2].as_f64() == Some(0.0)),
        "gb_7 was never stopped"
    );
    // the robots moved from where they started (poses in, commands out)
    let start: Vec<Vec<f64>> = serde_json::from_value(n["initial_poses"].clone()).unwrap();
    let end: Vec<Vec<f64>> = serde_json::from_value(n["final_poses"].clone()).unwrap();
    let moved = start
        .iter()
        .zip(&end)
        .map(|(a, b)| (a[0] - b[0]).hypot(a[1] - b[1]))
        .fold(0.0f64, f64::max);
    assert!(moved > 0.05, "no robot moved more than {moved} m");
}

#[test]
fn a_bridge_attached_to_a_running_swarm_takes_over_its_robots() {
    // `swarmseg-bridge --run ID --robots 4,9` while the run goes: no [bridge] in the scenario
    let Some(py) = python() else { return };
    let _one = serial();
    let rid = run_id("bridge-attach");
    let dir = unique_dir("attach");
    let (sc, _) = scenario(&dir, 8, 1_000_000, &[4, 9]);
    let text = std::fs::read_to_string(&sc).unwrap();
    let text = &text[..text.find("[bridge]").unwrap()];
    std::fs::write(&sc, text).unwrap();
    let mut procs = Procs::default();
    let endpoint = start_router(&mut procs, &py, Stdio::null());
    let report = dir.join("emulator.json");
    let mut e = Command::new(env!("CARGO_BIN_EXE_swarmseg-hw-emulator"));
    e.args([
        "--connect",
        &endpoint,
        "--names",
        "gb_4,gb_9",
        "--rate",
        "30.3",
    ])
    .arg("--poses=0.5,0.5,0;-0.5,-0.5,1.5")
    .arg("--report")
    .arg(&report)
    .stdin(Stdio::null())
    .stdout(Stdio::piped())
    .stderr(Stdio::null());
    let em = procs.spawn("hw emulator", e);
    wait_line(procs.child(em), "READY", 30);
    let out = dir.join("run");
    let runtime = dir.join("runtime");
    let run = procs.spawn(
        "swarmseg run",
        run_cmd(
            &dir,
            &sc,
            &["--mode", "realtime", "--rate", "30.3"],
            &rid,
            None,
            &out,
            &runtime,
        ),
    );
    wait_metrics(&out, 3000);
    let cfg = bridge_config(&dir, &endpoint, "");
    let mut b = Command::new(env!("CARGO_BIN_EXE_swarmseg-bridge"));
    b.args(["--run", rid.as_str(), "--robots", "4,9", "--name", "late"])
        .arg("--config")
        .arg(&cfg)
        .env("SWARMSEG_RUNTIME_DIR", &runtime)
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(std::fs::File::create(dir.join("bridge.err")).unwrap());
    let br = procs.spawn("swarmseg-bridge", b);
    wait_line(procs.child(br), "READY 4,9", 30);
    std::thread::sleep(Duration::from_secs(3));
    // Ctrl-C to the launcher: the world stops, tells the bridge, writes the summary
    let st = procs.term(run, 60.0);
    assert_eq!(st.code(), Some(130), "an interrupted run exits 130");
    let st = procs.wait(br, 30.0);
    assert!(st.success(), "bridge: {st}");
    let s = json(&out.join("summary.json"));
    let rt = &s["runtime"];
    assert_eq!(rt["bridged_robots"], serde_json::json!([4, 9]));
    assert_eq!(rt["bridges"][0]["name"], "late");
    for r in rt["bridge_reports_per_robot"].as_array().unwrap() {
        assert!(r.as_u64().unwrap() >= 60, "{r} reports in 3 s at 30 Hz");
    }
    let b = json(&out.join("bridge-late.json"));
    assert_eq!(b["exit"], "world said stop", "{b}");
    assert!(b["cmd_vel_published"].as_u64().unwrap() >= 120, "{b}");
    // from the claim on, the world's record of a bridged robot is the emulator's robot (its
    // controlled point, 0.05 m ahead of the centre); after the final stop it stays there
    let st = procs.term(em, 30.0);
    assert!(st.success(), "emulator: {st}");
    let n = json(&report);
    let traj = std::fs::read_to_string(out.join("trajectory.csv")).unwrap();
    for (k, id) in [4u32, 9].into_iter().enumerate() {
        let row: Vec<f64> = traj
            .lines()
            .rev()
            .map(|l| {
                l.split(',')
                    .map(|x| x.parse().unwrap_or(f64::NAN))
                    .collect::<Vec<f64>>()
            })
            .find(|r| r[2] as u32 == id)
            .unwrap();
        let p = &n["final_poses"][k];
        let (x, y, th) = (
            p[0].as_f64().unwrap(),
            p[1].as_f64().unwrap(),
            p[2].as_f64().unwrap(),
        );
        let gap = (row[4] - x - 0.05 * th.cos()).hypot(row[5] - y - 0.05 * th.sin());
        assert!(
            gap < 0.02,
            "robot {id}: world ({}, {}), emulator ({x}, {y}, {th})",
            row[4],
            row[5]
        );
    }
}

#[test]
fn a_dead_bridge_fails_its_robots_and_the_run_goes_on() {
    // lockstep waits for the bridge like for a robot: when its process dies (kill -9), the
    // world must not wait for it every tick; its robots fail and the others finish the run
    let Some(py) = python() else { return };
    let _one = serial();
    let rid = run_id("bridge-dead");
    let dir = unique_dir("dead-bridge");
    let bridged = [3u32, 10];
    let (sc, poses) = scenario(&dir, 17, 400, &bridged);
    let mut procs = Procs::default();
    let endpoint = start_router(&mut procs, &py, Stdio::null());
    let mut e = Command::new(env!("CARGO_BIN_EXE_swarmseg-hw-emulator"));
    e.args([
        "--connect",
        &endpoint,
        "--names",
        "gb_3,gb_10",
        "--rate",
        "50",
    ])
    .arg(poses_arg(&poses))
    .stdin(Stdio::null())
    .stdout(Stdio::piped())
    .stderr(Stdio::null());
    let em = procs.spawn("hw emulator", e);
    wait_line(procs.child(em), "READY", 30);
    let cfg = bridge_config(&dir, &endpoint, "");
    let out = dir.join("run");
    let runtime = dir.join("runtime");
    let run = procs.spawn(
        "swarmseg run",
        run_cmd(
            &dir,
            &sc,
            &["--mode", "lockstep"],
            &rid,
            Some(&cfg),
            &out,
            &runtime,
        ),
    );
    wait_metrics(&out, 6000);
    let bridge = pid_with_args(&["swarmseg-bridge", "--run", rid.as_str()]).expect("the bridge");
    // SAFETY: the bridge our own launcher child started (found by its unique run id).
    unsafe {
        libc::kill(bridge as i32, libc::SIGKILL);
    }
    let st = procs.wait(run, 120.0);
    assert!(
        st.success(),
        "swarmseg run: {st}: {}",
        std::fs::read_to_string(dir.join("run.err")).unwrap_or_default()
    );
    let s = json(&out.join("summary.json"));
    assert_eq!(s["ticks_run"], 400, "the run did not finish");
    let failed: Vec<u64> = s["failed_robots"]
        .as_array()
        .unwrap()
        .iter()
        .map(|f| f["robot"].as_u64().unwrap())
        .collect();
    assert_eq!(failed, vec![3, 10], "{}", s["failed_robots"]);
    let lost = &s["runtime"]["bridges_lost"];
    assert_eq!(lost[0]["pid"], bridge, "{lost}");
    // one lockstep timeout (1 s) to notice, not one per remaining tick
    assert!(
        s["runtime"]["bridge_late_ticks"].as_u64().unwrap() <= 2,
        "{}",
        s["runtime"]
    );
    let _ = procs.term(em, 30.0);
}

#[test]
fn bad_bridge_input_is_refused_with_the_field_and_exit_code_2() {
    let dir = unique_dir("bad-input");
    let bad = dir.join("bad.toml");
    std::fs::write(&bad, "[safety]\nwatchdog_ms = -1\n").unwrap();
    let o = Command::new(env!("CARGO_BIN_EXE_swarmseg-bridge"))
        .args(["--run", "no-such-run", "--robots", "1", "--config"])
        .arg(&bad)
        .env("SWARMSEG_RUNTIME_DIR", dir.join("runtime"))
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(
        err.contains("safety.watchdog_ms = -1") && err.contains("must be > 0"),
        "{err}"
    );

    let good = dir.join("good.toml");
    std::fs::write(&good, "[zenoh]\nconnect = [\"tcp/127.0.0.1:9\"]\n").unwrap();
    let o = Command::new(env!("CARGO_BIN_EXE_swarmseg-bridge"))
        .args(["--run", "no-such-run", "--robots", "1", "--config"])
        .arg(&good)
        .env("SWARMSEG_RUNTIME_DIR", dir.join("runtime"))
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(err.contains("--run no-such-run"), "{err}");

    let o = Command::new(env!("CARGO_BIN_EXE_swarmseg-bridge"))
        .args(["--run", "x", "--config"])
        .arg(&good)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(err.contains("--robots"), "no robots named: {err}");

    // the launcher refuses a missing bridge file before it writes anything
    let (sc, _) = scenario(&dir, 1, 10, &[0]);
    let out = dir.join("never");
    let o = Command::new(swarmseg_bin())
        .arg("run")
        .arg(&sc)
        .args(["--bridge", "/no/such/bridge.toml", "--out"])
        .arg(&out)
        .env("SWARMSEG_RUNTIME_DIR", dir.join("runtime"))
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(
        err.contains("--bridge") && err.contains("/no/such/bridge.toml"),
        "{err}"
    );
    assert!(!out.exists(), "a refused run wrote {}", out.display());

    // a bridge that cannot start stops the run at once instead of a 60 s claim timeout
    let t = Instant::now();
    let mut c = Command::new(swarmseg_bin());
    c.arg("run")
        .arg(&sc)
        .args(["--no-viz", "-q", "--bridge"])
        .arg(&bad)
        .arg("--out")
        .arg(dir.join("run"))
        .env("SWARMSEG_RUNTIME_DIR", dir.join("runtime"))
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::piped());
    let mut procs = Procs::default();
    let k = procs.spawn("swarmseg run", c);
    let st = procs.wait(k, 60.0);
    let mut err = String::new();
    std::io::Read::read_to_string(procs.child(k).stderr.as_mut().unwrap(), &mut err).unwrap();
    assert!(!st.success(), "{err}");
    assert!(
        err.contains("safety.watchdog_ms = -1"),
        "the bridge's own message: {err}"
    );
    assert!(err.contains("swarmseg-bridge exited"), "{err}");
    assert!(
        t.elapsed() < Duration::from_secs(30),
        "took {:?}",
        t.elapsed()
    );
}

/// `swarmseg-hw-emulator` for `names` at `poses` (with `emulator_args`; its stderr in
/// `dir/emulator.err`) behind the router at `endpoint`, and a real-time run (30.3 Hz) bridged
/// to it.
struct EmulatedRun<'a> {
    endpoint: &'a str,
    dir: &'a Path,
    names: &'a [String],
    poses: &'a [[f64; 3]],
    emulator_args: &'a [&'a str],
}

impl EmulatedRun<'_> {
    /// Start the emulator, run `sc` with the bridge `cfg` to its end (watchdog `secs`), stop
    /// the emulator; both must succeed. The run directory.
    fn run(&self, sc: &Path, rid: &str, cfg: &PathBuf, secs: f64) -> PathBuf {
        let mut procs = Procs::default();
        let mut e = Command::new(env!("CARGO_BIN_EXE_swarmseg-hw-emulator"));
        e.args(["--connect", self.endpoint, "--names", &self.names.join(",")])
            .arg(poses_arg(self.poses))
            .args(["--rate", "30.3"])
            .args(self.emulator_args)
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(std::fs::File::create(self.dir.join("emulator.err")).unwrap());
        let em = procs.spawn("hw emulator", e);
        wait_line(procs.child(em), "READY", 30);
        let out = self.dir.join("run");
        let run = procs.spawn(
            "swarmseg run",
            run_cmd(
                self.dir,
                sc,
                &["--mode", "realtime", "--rate", "30.3"],
                rid,
                Some(cfg),
                &out,
                &self.dir.join("runtime"),
            ),
        );
        let st = procs.wait(run, secs);
        assert!(
            st.success(),
            "swarmseg run in {}: {st}: {}",
            self.dir.display(),
            std::fs::read_to_string(self.dir.join("run.err")).unwrap_or_default()
        );
        let st = procs.term(em, 30.0);
        assert!(st.success(), "emulator in {}: {st}", self.dir.display());
        out
    }
}

/// One real-time run of the radial swarm with 5 robots bridged to `swarmseg-hw-emulator`
/// (the emulator started `offset` away from the scenario's start, with `--zero-twist` if
/// asked) and the bridge's `velocity_source`: the summary, the bridge's counters, the
/// trajectory and the emulator's initial poses.
struct VelocityRun {
    summary: serde_json::Value,
    bridge: serde_json::Value,
    trajectory: String,
    initial: Vec<Vec<f64>>,
}

fn velocity_run(
    endpoint: &str,
    tag: &str,
    source: &str,
    zero_twist: bool,
    bridged: &[u32],
) -> VelocityRun {
    let rid = run_id(&format!("bridge-vel-{tag}"));
    let dir = unique_dir(&format!("vel-{tag}"));
    let (sc, mut poses) = scenario(&dir, 11, 600, bridged);
    // the robots stand elsewhere than the scenario's start: tick 0 must show where they are
    for p in &mut poses {
        p[0] += 0.04;
        p[1] -= 0.03;
    }
    let names: Vec<String> = bridged.iter().map(|i| format!("gb_{i}")).collect();
    let report = dir.join("emulator.json");
    let cfg = bridge_config(&dir, endpoint, "");
    let text = std::fs::read_to_string(&cfg).unwrap().replace(
        "name_template = \"gb_{id}\"\n",
        &format!("name_template = \"gb_{{id}}\"\nvelocity_source = \"{source}\"\n"),
    );
    std::fs::write(&cfg, text).unwrap();
    let node = format!("emu_{tag}");
    let mut extra = vec!["--node-name", &node, "--report", report.to_str().unwrap()];
    if zero_twist {
        extra.push("--zero-twist");
    }
    let run = EmulatedRun {
        endpoint,
        dir: &dir,
        names: &names,
        poses: &poses,
        emulator_args: &extra,
    };
    let out = run.run(&sc, &rid, &cfg, 150.0);
    let n = json(&report);
    VelocityRun {
        summary: json(&out.join("summary.json")),
        bridge: json(&out.join("bridge-ros2.json")),
        trajectory: std::fs::read_to_string(out.join("trajectory.csv")).unwrap(),
        initial: serde_json::from_value(n["initial_poses"].clone()).unwrap(),
    }
}

#[test]
fn velocities_from_poses_when_the_twist_is_zero_and_tick_0_is_measured() {
    // issue 20 items 1 and 2: a driver that publishes odometry with a zero twist; the bridge
    // differentiates its poses (`differentiate`, and `auto`, the default) and the swarm
    // segregates about as fast as with a filled twist; `twist` believes the zeros and is slow
    let Some(py) = python() else { return };
    let _one = serial();
    let dir = unique_dir("vel-router");
    let mut procs = Procs::default();
    let endpoint = start_router(
        &mut procs,
        &py,
        std::fs::File::create(dir.join("router.err"))
            .unwrap()
            .into(),
    );
    let bridged = [2u32, 5, 8, 11, 14];
    let runs: Vec<(&str, &str, bool)> = vec![
        ("filled", "twist", false),
        ("diff", "differentiate", true),
        ("auto", "auto", true),
        ("zeroed", "twist", true),
    ];
    let mut first = Vec::new();
    for &(tag, source, zero) in &runs {
        let r = velocity_run(&endpoint, tag, source, zero, &bridged);
        let rt = &r.summary["runtime"];
        // item 1: tick 0 holds each bridged robot's reported pose (its controlled point
        // 0.05 m ahead), not the scenario's start 5 cm away
        for (k, &id) in bridged.iter().enumerate() {
            let row: Vec<f64> = r
                .trajectory
                .lines()
                .skip(1)
                .map(|l| {
                    l.split(',')
                        .map(|x| x.parse().unwrap_or(f64::NAN))
                        .collect()
                })
                .find(|row: &Vec<f64>| row[0] == 0.0 && row[2] as u32 == id)
                .unwrap_or_else(|| panic!("{tag}: no tick-0 row of robot {id}"));
            let p = &r.initial[k];
            let (px, py) = (p[0] + 0.05 * p[2].cos(), p[1] + 0.05 * p[2].sin());
            let gap = (row[4] - px).hypot(row[5] - py);
            assert!(
                gap < 1e-6,
                "{tag}: robot {id} at tick 0: world ({}, {}), robot ({px}, {py})",
                row[4],
                row[5]
            );
        }
        let stale: Vec<u64> = rt["bridge_stale_ticks_per_robot"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_u64().unwrap())
            .collect();
        assert!(
            stale.iter().all(|&s| s <= 3),
            "{tag}: stale ticks {stale:?} (tick 0 is measured now)"
        );
        let diffed = r.bridge["differentiated_poses"].as_u64().unwrap();
        let reports = r.bridge["reports_to_world"].as_u64().unwrap();
        match source {
            // the filled twist's first poses (at rest) are zero: auto differentiates those
            "twist" => assert_eq!(diffed, 0, "{tag}: {}", r.bridge),
            _ => assert_eq!(diffed, reports, "{tag}: {}", r.bridge),
        }
        let t = r.summary["first_segregated_tick"].as_u64();
        let _ = writeln!(
            std::io::stderr(),
            "velocity source {source}, zero twist {zero}: first segregated at {t:?}, \
             stale ticks {stale:?}, min distance {}",
            r.summary["min_distance"]
        );
        first.push(t);
    }
    let base = first[0].expect("the twist-filled run segregated") as f64;
    for (k, &(tag, ..)) in runs.iter().enumerate().skip(1).take(2) {
        let t = first[k].unwrap_or_else(|| panic!("{tag}: not segregated in 600 ticks")) as f64;
        assert!(
            (t - base).abs() <= 0.15 * base,
            "{tag}: segregated at tick {t}, the twist-filled run at {base} (> 15 % apart)"
        );
    }
    // the control: believing the zeroed twist is what the issue saw (about twice as slow)
    assert!(
        first[3].is_none_or(|t| t as f64 > 1.15 * base),
        "twist with a zeroed twist segregated at {:?}, as fast as the filled run ({base})",
        first[3]
    );
}

#[test]
fn a_claimed_robot_without_a_pose_stops_the_run_before_tick_0() {
    // item 1's error: the bridge claims robots 3 and 6, but nothing publishes their poses
    let Some(py) = python() else { return };
    let _one = serial();
    let rid = run_id("bridge-nopose");
    let dir = unique_dir("no-pose");
    let (sc, _) = scenario(&dir, 3, 50, &[3, 6]);
    let mut text = std::fs::read_to_string(&sc).unwrap();
    text.push_str("claim_timeout = 4.0\n");
    std::fs::write(&sc, text).unwrap();
    let mut procs = Procs::default();
    let endpoint = start_router(&mut procs, &py, Stdio::null());
    let cfg = bridge_config(&dir, &endpoint, "");
    let out = dir.join("run");
    let t = Instant::now();
    let run = procs.spawn(
        "swarmseg run",
        run_cmd(
            &dir,
            &sc,
            &["--mode", "realtime", "--rate", "30.3"],
            &rid,
            Some(&cfg),
            &out,
            &dir.join("runtime"),
        ),
    );
    let st = procs.wait(run, 60.0);
    let err = std::fs::read_to_string(dir.join("run.err")).unwrap_or_default();
    assert!(!st.success(), "the run went on without poses: {err}");
    assert!(
        err.contains("reported no pose of robots [3, 6]")
            && err.contains("bridge.claim_timeout = 4"),
        "{err}"
    );
    assert!(
        t.elapsed() < Duration::from_secs(30),
        "took {:?}",
        t.elapsed()
    );
    assert!(
        !out.join("trajectory.csv").exists()
            || std::fs::read_to_string(out.join("trajectory.csv"))
                .unwrap()
                .lines()
                .count()
                <= 1,
        "a tick was recorded without the bridged robots' poses"
    );
}

/// The smallest distance between two robots' points in `trajectory.csv` (every tick), over
/// the pairs `which(i, j)` selects: (distance, tick, i, j).
fn closest_pair(traj: &str, which: impl Fn(u32, u32) -> bool) -> (f64, u64, u32, u32) {
    let mut best = (f64::INFINITY, 0, 0, 0);
    let mut tick: Option<u64> = None;
    let mut rows: Vec<(u32, f64, f64)> = Vec::new();
    let scan = |t: u64, rows: &[(u32, f64, f64)], best: &mut (f64, u64, u32, u32)| {
        for (a, &(i, xi, yi)) in rows.iter().enumerate() {
            for &(j, xj, yj) in &rows[a + 1..] {
                let d = (xi - xj).hypot(yi - yj);
                if which(i, j) && d < best.0 {
                    *best = (d, t, i, j);
                }
            }
        }
    };
    for l in traj.lines().skip(1) {
        let f: Vec<&str> = l.split(',').collect();
        let t: u64 = f[0].parse().unwrap();
        if tick != Some(t) {
            if let Some(k) = tick {
                scan(k, &rows, &mut best);
            }
            rows.clear();
            tick = Some(t);
        }
        rows.push((
            f[2].parse().unwrap(),
            f[4].parse().unwrap(),
            f[5].parse().unwrap(),
        ));
    }
    if let Some(k) = tick {
        scan(k, &rows, &mut best);
    }
    best
}

#[test]
fn a_mixed_swarm_keeps_the_safety_distance_with_the_scenario_barrier() {
    // issue 20 item 3: `[barrier]` in the scenario: the engine's certificate over all 15
    // robots, the 5 bridged ones (emulated, real time) driven by the same QP's answer
    let Some(py) = python() else { return };
    let _one = serial();
    let rid = run_id("bridge-barrier");
    let dir = unique_dir("barrier");
    let bridged = [2u32, 5, 8, 11, 14];
    let (sc, poses) = scenario(&dir, 11, 1500, &bridged);
    let mut text = std::fs::read_to_string(&sc).unwrap();
    text.push_str(
        "[barrier]\nsafety_distance = 0.22\narena_min = [-1.6, -1.0]\narena_max = [1.6, 1.0]\n",
    );
    std::fs::write(&sc, text).unwrap();
    let mut procs = Procs::default();
    let endpoint = start_router(&mut procs, &py, Stdio::null());
    let names: Vec<String> = bridged.iter().map(|i| format!("gb_{i}")).collect();
    let cfg = bridge_config(&dir, &endpoint, "");
    let run = EmulatedRun {
        endpoint: &endpoint,
        dir: &dir,
        names: &names,
        poses: &poses,
        emulator_args: &[],
    };
    let out = run.run(&sc, &rid, &cfg, 200.0);
    let s = json(&out.join("summary.json"));
    let b = &s["barrier"];
    assert_eq!(b["failures"], 0, "{b}");
    assert!(b["corrected"].as_u64().unwrap() > 0, "{b}");
    let traj = std::fs::read_to_string(out.join("trajectory.csv")).unwrap();
    let is_bridged = |i: u32| bridged.contains(&i);
    let all = closest_pair(&traj, |_, _| true);
    let mixed = closest_pair(&traj, |i, j| is_bridged(i) != is_bridged(j));
    let real = closest_pair(&traj, |i, j| is_bridged(i) && is_bridged(j));
    let _ = writeln!(
        std::io::stderr(),
        "barrier, mixed swarm: first segregated {}, closest pair {all:?}, closest \
         bridged–simulated {mixed:?}, closest bridged–bridged {real:?}, {b}",
        s["first_segregated_tick"]
    );
    // the start has every pair ≥ 0.3 m apart; a bridged robot follows its command a little
    // late (real time, one tick of transport): a few millimetres under D_s at most
    assert!(all.0 >= 0.21, "closest pair {all:?} (D_s = 0.22 m)");
    assert!(mixed.0 >= 0.21, "closest bridged–simulated pair {mixed:?}");
    assert!(
        s["first_segregated_tick"].as_u64().is_some(),
        "not segregated in 1500 ticks: {}",
        s["final_error"]
    );
}
