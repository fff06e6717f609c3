//! The bridge's MAVLink backend end to end, against a MAVLink implementation we did not write:
//! `tests/bridge/mavlink_vehicles.py`, N point-mass vehicles on pymavlink (MAVLink 2, common
//! dialect), one system id each, and `swarmseg run --bridge` on a 3D curve (helicoid) swarm
//! with some robots' bodies owned by `swarmseg-bridge` (`backend = "mavlink"`).
//!
//! The Python side comes from `scripts/py-env.sh` (`SWARMSEG_PEER_PYTHON` overrides). Without it
//! the tests print why and pass, unless `SWARMSEG_REQUIRE_BRIDGE_PEERS` is set, in which case
//! they fail. Every child has a watchdog and dies with the test.

use mavlink::dialects::common::MavMessage;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};
use swarmseg_bridge::mavlink::frame;

#[path = "bridge_support/mod.rs"]
mod support;
use support::*;

/// A free UDP port on loopback (bound and released; the bridge binds it a moment later).
fn free_udp_port() -> u16 {
    std::net::UdpSocket::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

/// A MAVLink 2 frame of `msg` from `system`/`component` (the crate's framing, as a tool would).
fn frame_bytes(system: u8, component: u8, msg: &MavMessage) -> Vec<u8> {
    let mut b = Vec::new();
    let h = mavlink::MavHeader {
        system_id: u32::from(system),
        component_id: component,
        sequence: 0,
    };
    mavlink::write_v2_msg(&mut b, h, msg).unwrap();
    b
}

fn foreign_heartbeat(system: u8) -> Vec<u8> {
    frame_bytes(
        system,
        1,
        &MavMessage::HEARTBEAT(mavlink::dialects::common::HEARTBEAT_DATA::DEFAULT),
    )
}

fn foreign_position(system: u8, component: u8) -> Vec<u8> {
    let p = mavlink::dialects::common::LOCAL_POSITION_NED_DATA {
        time_boot_ms: u32::MAX,
        x: 50.0,
        y: 50.0,
        z: -50.0,
        ..mavlink::dialects::common::LOCAL_POSITION_NED_DATA::DEFAULT
    };
    frame_bytes(system, component, &MavMessage::LOCAL_POSITION_NED(p))
}

/// The largest distance (max-norm) of a robot's trajectory rows to the nearest reported world
/// position: [ticks 0 and 1, ticks ≥ 2]. From tick 2 on a row must be exactly a reported pose
/// (float32 on the wire, the same f64 arithmetic on both sides). Ticks 0 and 1 may still hold
/// the scenario's start, where the vehicle started (to its float32 rounding): a lockstep world
/// does not wait for reports of tick 0 (`latest_tick < 0` never holds), so tick 1 takes whatever
/// arrived before — issue 20's item 1, handled on another branch.
fn row_gaps(rows: &[&Vec<f64>], reported: &[[f64; 3]]) -> [f64; 2] {
    let mut worst = [0.0f64; 2];
    for row in rows {
        let gap = reported
            .iter()
            .map(|p| {
                (0..3)
                    .map(|i| (p[i] - row[4 + i]).abs())
                    .fold(0.0, f64::max)
            })
            .fold(f64::INFINITY, f64::min);
        let w = &mut worst[usize::from(row[0] >= 2.0)];
        *w = w.max(gap);
    }
    worst
}

/// trajectory.csv as rows of numbers (tick, time, robot, group, x, y, z, ...).
fn trajectory(out: &Path) -> Vec<Vec<f64>> {
    std::fs::read_to_string(out.join("trajectory.csv"))
        .unwrap()
        .lines()
        .skip(1)
        .map(|l| {
            l.split(',')
                .map(|x| x.parse().unwrap_or(f64::NAN))
                .collect()
        })
        .collect()
}

/// `examples/curve-helicoid.toml` (Fig. 5.15b's curve, Robotarium scale: 20 robots in 7 uneven
/// groups, seed 1; `swarmseg sim` segregates it for good from tick 3,165) with `steps`, every
/// tick recorded, and `bridged` owned by the bridge. Returns the scenario and each bridged
/// robot's tick-0 position (from `swarmseg sim`, which a lockstep run reproduces bit for bit),
/// so that the vehicles start where the world starts them.
fn scenario(dir: &Path, steps: u64, bridged: &[u32]) -> (PathBuf, Vec<[f64; 3]>) {
    let base = std::fs::read_to_string(repo().join("examples/curve-helicoid.toml")).unwrap();
    let ids: Vec<String> = bridged.iter().map(u32::to_string).collect();
    let text = base
        .replace("steps = 20000", &format!("steps = {steps}"))
        .replace("[record]\nevery = 20", "[record]\nevery = 1")
        + &format!("\n[bridge]\nrobots = [{}]\n", ids.join(", "));
    assert!(text.contains(&format!("steps = {steps}\n")) && text.contains("every = 1\n"));
    let path = dir.join("scenario.toml");
    std::fs::write(&path, text).unwrap();
    let sim = dir.join("sim0");
    let o = Command::new(swarmseg_bin())
        .arg("sim")
        .arg(&path)
        .args(["--steps", "1", "--no-viz", "--force", "--out"])
        .arg(&sim)
        .env("SWARMSEG_RUNTIME_DIR", dir.join("runtime"))
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let rows = trajectory(&sim);
    let start = bridged
        .iter()
        .map(|&id| {
            let r = rows
                .iter()
                .find(|r| r[0] == 0.0 && r[2] as u32 == id)
                .expect("tick-0 row");
            [r[4], r[5], r[6]]
        })
        .collect();
    (path, start)
}

/// Each vehicle's local NED origin in the world: away from where it starts, so that a wrong
/// axis map or a forgotten origin shows in the trajectory check.
fn origins(start: &[[f64; 3]]) -> Vec<[f64; 3]> {
    start
        .iter()
        .enumerate()
        .map(|(k, p)| {
            let s = (k + 1) as f64;
            [p[0] - 0.3 * s, p[1] + 0.2 * s, p[2] - 0.5]
        })
        .collect()
}

fn bridge_config(
    dir: &Path,
    port: u16,
    bridged: &[u32],
    sysids: &[u8],
    origins: &[[f64; 3]],
    extra: &str,
) -> PathBuf {
    let mut t = format!(
        "backend = \"mavlink\"\n[mavlink]\nlisten = \"127.0.0.1:{port}\"\nmax_speed = 0.2\n\
         connect_timeout_s = 30\n"
    );
    for ((id, s), o) in bridged.iter().zip(sysids).zip(origins) {
        t.push_str(&format!(
            "[[mavlink.vehicle]]\nid = {id}\nsystem_id = {s}\norigin = [{}, {}, {}]\n",
            o[0], o[1], o[2]
        ));
    }
    t.push_str("[safety]\narena_min = [-8.0, -8.0]\narena_max = [8.0, 8.0]\n");
    t.push_str(extra);
    let p = dir.join("bridge.toml");
    std::fs::write(&p, t).unwrap();
    p
}

/// `--positions` for the vehicles: each one's start in its own local NED frame.
fn ned_positions(start: &[[f64; 3]], origins: &[[f64; 3]]) -> String {
    let each: Vec<String> = start
        .iter()
        .zip(origins)
        .map(|(p, o)| {
            let n = frame::world_position_to_ned(*o, &(*p).into());
            format!("{},{},{}", n[0], n[1], n[2])
        })
        .collect();
    format!("--positions={}", each.join(";"))
}

fn vehicles_cmd(py: &Path, dir: &Path, port: u16, sysids: &[u8], extra: &[&str]) -> Command {
    let ids: Vec<String> = sysids.iter().map(u8::to_string).collect();
    let mut c = Command::new(py);
    c.arg(repo().join("tests/bridge/mavlink_vehicles.py"))
        .args(["--bridge", &format!("127.0.0.1:{port}")])
        .args(["--sysids", &ids.join(",")])
        .arg("--report")
        .arg(dir.join("vehicles.json"))
        .args(extra)
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(std::fs::File::create(dir.join("vehicles.err")).unwrap());
    c
}

fn run_cmd(dir: &Path, sc: &Path, args: &[&str], rid: &str, bridge: &Path) -> Command {
    let mut c = Command::new(swarmseg_bin());
    c.arg("run")
        .arg(sc)
        .args(args)
        .args(["--no-viz", "-q", "--run-id", rid, "--bridge"])
        .arg(bridge)
        .arg("--out")
        .arg(dir.join("run"))
        .env("SWARMSEG_RUNTIME_DIR", dir.join("runtime"))
        .stdin(Stdio::null())
        .stdout(std::fs::File::create(dir.join("run.out")).unwrap())
        .stderr(std::fs::File::create(dir.join("run.err")).unwrap());
    c
}

/// No process of the run is left and its shared memory is gone.
fn assert_clean(rid: &str) {
    let t = Instant::now();
    while pid_with_args(&[rid]).is_some() && t.elapsed() < Duration::from_secs(5) {
        std::thread::sleep(Duration::from_millis(50));
    }
    assert_eq!(
        pid_with_args(&[rid]),
        None,
        "a process of run {rid} is left"
    );
    let prefix = swarmseg_ipc::registry::RunInfo::prefix_for(rid);
    let left = swarmseg_ipc::services::files_with_prefix(&prefix);
    assert!(left.is_empty(), "shared memory of {rid} left: {left:?}");
}

#[test]
fn a_helicoid_swarm_segregates_with_five_mavlink_vehicles() {
    let Some(py) = python() else { return };
    let _one = serial();
    let rid = run_id("mav-e2e");
    let dir = unique_dir("e2e");
    let bridged = [2u32, 6, 9, 13, 17];
    let sysids = [11u8, 12, 13, 14, 15];
    let steps = 4000;
    let (sc, start) = scenario(&dir, steps, &bridged);
    let orig = origins(&start);
    let port = free_udp_port();
    let cfg = bridge_config(&dir, port, &bridged, &sysids, &orig, "");
    let mut procs = Procs::default();
    let pos = ned_positions(&start, &orig);
    let veh = procs.spawn(
        "mavlink vehicles",
        vehicles_cmd(
            &py,
            &dir,
            port,
            &sysids,
            &["--lockstep", "--dt", "0.033", &pos],
        ),
    );
    wait_line(procs.child(veh), "READY", 60);
    let t = Instant::now();
    let run = procs.spawn(
        "swarmseg run",
        run_cmd(&dir, &sc, &["--mode", "lockstep"], &rid, &cfg),
    );
    // once the swarm moves, what a broken or foreign sender might put on the bridge's port:
    // 3 datagrams that are not MAVLink, a HEARTBEAT of a system that is not bridged, and a
    // far-away LOCAL_POSITION_NED of a bridged system from another component (a companion)
    let out = dir.join("run");
    let t_wait = Instant::now();
    while std::fs::metadata(out.join("metrics.csv")).map_or(0, |m| m.len()) < 40_000 {
        assert!(
            t_wait.elapsed() < Duration::from_secs(120),
            "the run made no progress"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    let rogue = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
    let to = format!("127.0.0.1:{port}");
    for g in [&[][..], &[0xfd, 1, 2, 3][..], &[0x55; 40][..]] {
        rogue.send_to(g, &to).unwrap();
    }
    rogue.send_to(&foreign_heartbeat(99), &to).unwrap();
    rogue.send_to(&foreign_position(sysids[0], 7), &to).unwrap();
    let st = procs.wait(run, 400.0);
    let run_s = t.elapsed().as_secs_f64();
    assert!(
        st.success(),
        "swarmseg run: {st}: {}",
        std::fs::read_to_string(dir.join("run.err")).unwrap_or_default()
    );
    let st = procs.term(veh, 30.0);
    assert!(
        st.success(),
        "vehicles: {st}: {}",
        std::fs::read_to_string(dir.join("vehicles.err")).unwrap_or_default()
    );
    let s = json(&out.join("summary.json"));
    let rt = &s["runtime"];
    eprintln!(
        "MAVLink e2e: {steps} ticks in {run_s:.1} s, first segregated at tick {}",
        s["first_segregated_tick"]
    );
    assert_eq!(
        s["segregated"], true,
        "not segregated: final error {}",
        s["final_error"]
    );
    assert!(s["first_segregated_tick"].as_u64().is_some());
    assert_eq!(rt["bridged_robots"], serde_json::json!(bridged));
    for r in rt["bridge_reports_per_robot"].as_array().unwrap() {
        assert!(
            r.as_u64().unwrap() >= steps - 10,
            "{r} reports in {steps} ticks"
        );
    }
    assert_eq!(rt["bridge_late_ticks"], 0, "lockstep waited in vain");

    let b = json(&out.join("bridge-mavlink.json"));
    assert_eq!(b["exit"], "world said stop", "{b}");
    assert_eq!(b["backend"], "mavlink");
    assert_eq!(b["commands_from_world"], steps, "{b}");
    // one per tick and vehicle, but ticks 0 and 1 may come in one poll (see row_gaps)
    assert!(
        b["setpoints_sent"].as_u64().unwrap() >= bridged.len() as u64 * (steps - 1),
        "{b}"
    );
    assert_eq!(b["malformed_datagrams"], 3, "{b}");
    assert_eq!(b["mavlink"]["unknown_systems"], 1, "{b}");
    assert_eq!(b["mavlink"]["other_components"], 1, "{b}");
    assert!(
        b["max_setpoint_norm"].as_f64().unwrap() <= 0.2 + 1e-9,
        "{b}"
    );
    assert!(
        b["mavlink"]["heartbeats_received"].as_u64().unwrap() >= bridged.len() as u64,
        "{b}"
    );

    let v = json(&dir.join("vehicles.json"));
    let rows = trajectory(&out);
    for (k, (&id, &sys)) in bridged.iter().zip(&sysids).enumerate() {
        let r = &v[sys.to_string()];
        assert_eq!(r["armed"], true, "{sys}: not armed");
        assert_eq!(r["custom_mode"], 4, "{sys}: not in GUIDED");
        assert_eq!(r["wrong_target"], 0, "{sys}");
        assert_eq!(r["wrong_frame"], 0, "{sys}");
        assert_eq!(
            r["bad_mask"], 0,
            "{sys}: a type mask other than velocity-only"
        );
        assert!(
            r["gcs_heartbeats"].as_u64().unwrap() >= 1,
            "{sys}: no HEARTBEAT from the bridge"
        );
        assert_eq!(r["gcs_sysids"], serde_json::json!([255]), "{sys}");
        let cmds: Vec<u64> = r["commands"]
            .as_array()
            .unwrap()
            .iter()
            .map(|c| c[0].as_u64().unwrap())
            .collect();
        assert!(
            cmds.contains(&176) && cmds.contains(&400),
            "{sys}: {cmds:?}"
        );
        assert!(
            r["setpoints"].as_u64().unwrap() >= steps,
            "{sys}: {}",
            r["setpoints"]
        );
        // commands within limits, as the vehicle received them (float32 on the wire)
        let max = r["max_speed"].as_f64().unwrap();
        assert!(max <= 0.2 * (1.0 + 1e-6), "{sys}: a set-point of {max} m/s");
        assert!(max > 0.01, "{sys}: never moved ({max} m/s)");
        // every trajectory row of a bridged robot, tick 0 included, is a pose this vehicle
        // reported, through the documented map world = origin + (ned.y, ned.x, −ned.z)
        let reported: Vec<[f64; 3]> = r["positions"]
            .as_array()
            .unwrap()
            .iter()
            .map(|p| {
                let n = [1, 2, 3].map(|i| p[i].as_f64().unwrap());
                let w = frame::ned_position_to_world(orig[k], n);
                [w.x, w.y, w.z]
            })
            .collect();
        let mine: Vec<&Vec<f64>> = rows.iter().filter(|r| r[2] as u32 == id).collect();
        assert_eq!(
            mine.len() as u64,
            steps,
            "robot {id}: rows (ticks 0 to {steps} − 1)"
        );
        let worst = row_gaps(&mine, &reported);
        eprintln!(
            "robot {id} (system {sys}): largest gap row ↔ reported pose {:.2e} m at ticks 0–1, \
             {:.2e} m after",
            worst[0], worst[1]
        );
        assert!(
            worst[0] < 1e-6,
            "robot {id}: ticks 0–1 are {} m off",
            worst[0]
        );
        assert!(
            worst[1] < 1e-12,
            "robot {id}: a trajectory row is {} m from every reported pose",
            worst[1]
        );
        // and it went somewhere in 3D (the helicoid climbs 0.1 per unit of its parameter)
        let (a, z) = (mine[0], mine[mine.len() - 1]);
        let moved = ((z[4] - a[4]).powi(2) + (z[5] - a[5]).powi(2) + (z[6] - a[6]).powi(2)).sqrt();
        assert!(moved > 0.05, "robot {id} moved {moved} m");
    }
    drop(procs);
    assert_clean(&rid);
}

#[test]
fn the_vehicles_get_hold_setpoints_when_the_world_is_killed_and_on_estop() {
    let Some(py) = python() else { return };
    let _one = serial();
    let rid = run_id("mav-watchdog");
    let dir = unique_dir("watchdog");
    let bridged = [0u32, 5];
    let sysids = [21u8, 22];
    let (sc, start) = scenario(&dir, 1_000_000, &bridged);
    let orig = origins(&start);
    let port = free_udp_port();
    let cfg = bridge_config(
        &dir,
        port,
        &bridged,
        &sysids,
        &orig,
        "world_gone_exit_s = 1.0\n",
    );
    let mut procs = Procs::default();
    let pos = ned_positions(&start, &orig);
    let veh = procs.spawn(
        "mavlink vehicles",
        vehicles_cmd(&py, &dir, port, &sysids, &["--rate", "50", &pos]),
    );
    wait_line(procs.child(veh), "READY", 60);
    let run = procs.spawn(
        "swarmseg run",
        run_cmd(
            &dir,
            &sc,
            &["--mode", "realtime", "--rate", "30.3"],
            &rid,
            &cfg,
        ),
    );
    let out = dir.join("run");
    let t = Instant::now();
    // about 3 s of real time (a metrics row is some 190 bytes)
    while std::fs::metadata(out.join("metrics.csv")).map_or(0, |m| m.len()) < 19_000 {
        assert!(
            t.elapsed() < Duration::from_secs(120),
            "the run made no progress"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    // e-stop: SIGUSR1 latches hold set-points until SIGUSR2
    let bridge = pid_with_args(&["swarmseg-bridge", "--run", rid.as_str()]).expect("the bridge");
    let estop_ns = unix_ns();
    signal(bridge, libc::SIGUSR1);
    std::thread::sleep(Duration::from_millis(1000));
    let arm_ns = unix_ns();
    signal(bridge, libc::SIGUSR2);
    std::thread::sleep(Duration::from_millis(1500));
    let info = json(&dir.join("runtime").join(format!("{rid}.json")));
    let world = info["world_pid"].as_u64().unwrap() as u32;
    let killed_ns = unix_ns();
    // SAFETY: the world process our own launcher child started (pid from its run registry).
    unsafe {
        libc::kill(world as i32, libc::SIGKILL);
    }
    procs.wait(run, 60.0);
    // the bridge stops its vehicles, lingers world_gone_exit_s, then exits
    let t = Instant::now();
    while pid_with_args(&["swarmseg-bridge", "--run", rid.as_str()]).is_some() {
        assert!(
            t.elapsed() < Duration::from_secs(20),
            "the bridge did not exit"
        );
        std::thread::sleep(Duration::from_millis(50));
    }
    let st = procs.term(veh, 30.0);
    assert!(st.success(), "vehicles: {st}");
    std::fs::write(
        dir.join("times.json"),
        format!("{{\"estop_ns\": {estop_ns}, \"arm_ns\": {arm_ns}, \"killed_ns\": {killed_ns}}}\n"),
    )
    .unwrap();

    let b = json(&out.join("bridge-mavlink.json"));
    assert_eq!(b["exit"], "world gone", "{b}");
    assert!(b["watchdog_trips"].as_u64().unwrap() >= 2, "{b}");
    assert_eq!(b["estop_trips"], 1, "{b}");
    let v = json(&dir.join("vehicles.json"));
    for &sys in &sysids {
        let log: Vec<(i64, [f64; 3])> = v[sys.to_string()]["command_log"]
            .as_array()
            .unwrap()
            .iter()
            .map(|c| {
                (
                    c[0].as_i64().unwrap(),
                    [1, 2, 3].map(|i| c[i].as_f64().unwrap()),
                )
            })
            .collect();
        let moving = |c: &(i64, [f64; 3])| c.1 != [0.0; 3];
        assert!(
            log.iter().any(|c| c.0 < estop_ns && moving(c)),
            "{sys}: never moved before the e-stop"
        );
        let hold = log
            .iter()
            .find(|c| c.0 > estop_ns && !moving(c))
            .unwrap_or_else(|| panic!("{sys}: no hold after the e-stop"));
        let hold_ms = (hold.0 - estop_ns) as f64 * 1e-6;
        eprintln!("system {sys}: hold {hold_ms:.1} ms after the e-stop");
        assert!(
            hold_ms < 100.0,
            "{sys}: hold {hold_ms:.0} ms after the e-stop"
        );
        assert!(
            !log.iter()
                .any(|c| c.0 > hold.0 && c.0 < arm_ns && moving(c)),
            "{sys}: moved while the e-stop was latched"
        );
        assert!(
            log.iter()
                .any(|c| c.0 > arm_ns && c.0 < killed_ns && moving(c)),
            "{sys}: never moved again after SIGUSR2"
        );
        let first = log
            .iter()
            .find(|c| c.0 > killed_ns && !moving(c))
            .unwrap_or_else(|| panic!("{sys}: no hold after the world died"));
        let after_ms = (first.0 - killed_ns) as f64 * 1e-6;
        eprintln!("system {sys}: hold {after_ms:.1} ms after the world was killed");
        // the 250 ms watchdog counts from the last command (before the kill), + scheduling
        assert!(
            after_ms <= 250.0 + 100.0,
            "{sys}: hold {after_ms:.0} ms after the kill"
        );
        assert!(
            !log.iter().any(|c| c.0 > first.0 && moving(c)),
            "{sys}: moved again after the watchdog held it"
        );
    }
    drop(procs);
    assert_clean(&rid);
}

#[test]
fn a_vehicle_that_refuses_to_arm_stops_the_start_with_its_name() {
    let Some(py) = python() else { return };
    let _one = serial();
    let rid = run_id("mav-arm");
    let dir = unique_dir("arm");
    let bridged = [2u32, 3];
    let sysids = [31u8, 32];
    let (sc, start) = scenario(&dir, 100, &bridged);
    let orig = origins(&start);
    let port = free_udp_port();
    let cfg = bridge_config(&dir, port, &bridged, &sysids, &orig, "");
    let mut procs = Procs::default();
    let pos = ned_positions(&start, &orig);
    let veh = procs.spawn(
        "mavlink vehicles",
        vehicles_cmd(
            &py,
            &dir,
            port,
            &sysids,
            &["--rate", "50", "--refuse-arm", "32", &pos],
        ),
    );
    wait_line(procs.child(veh), "READY", 60);
    let t = Instant::now();
    let run = procs.spawn(
        "swarmseg run",
        run_cmd(&dir, &sc, &["--mode", "lockstep"], &rid, &cfg),
    );
    let st = procs.wait(run, 60.0);
    assert!(!st.success(), "the run went on without an armed vehicle");
    let err = std::fs::read_to_string(dir.join("run.err")).unwrap();
    assert!(
        err.contains("system 32") && err.contains("MAV_RESULT_DENIED"),
        "the error does not name the vehicle and the refusal: {err}"
    );
    assert!(
        t.elapsed() < Duration::from_secs(30),
        "took {:?}",
        t.elapsed()
    );
    let st = procs.term(veh, 30.0);
    assert!(st.success(), "vehicles: {st}");
    let v = json(&dir.join("vehicles.json"));
    assert_eq!(v["32"]["armed"], false);
    // the one that did arm was disarmed again by the failed start-up
    assert_eq!(v["31"]["armed"], false, "system 31 was left armed");
    drop(procs);
    assert_clean(&rid);
}

#[test]
fn bad_mavlink_input_and_silent_vehicles_end_the_start_with_a_clear_error() {
    // no Python needed: a bad field is refused before anything starts (exit 2), and a
    // vehicle that never sends a HEARTBEAT stops the run after connect_timeout_s
    let _one = serial();
    let dir = unique_dir("bad-input");
    let bad = dir.join("bad.toml");
    std::fs::write(
        &bad,
        "backend = \"mavlink\"\n[mavlink]\nmax_speed = -1\n[[mavlink.vehicle]]\nid = 1\nsystem_id = 3\n",
    )
    .unwrap();
    let o = Command::new(env!("CARGO_BIN_EXE_swarmseg-bridge"))
        .args(["--run", "no-such-run", "--config"])
        .arg(&bad)
        .env("SWARMSEG_RUNTIME_DIR", dir.join("runtime"))
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(err.contains("mavlink.max_speed = -1: must be > 0"), "{err}");
    let nobody = dir.join("nobody.toml");
    std::fs::write(
        &nobody,
        "backend = \"mavlink\"\n[[mavlink.vehicle]]\nid = 1\nsystem_id = 3\n",
    )
    .unwrap();
    let o = Command::new(env!("CARGO_BIN_EXE_swarmseg-bridge"))
        .args(["--run", "x", "--robots", "1,2", "--config"])
        .arg(&nobody)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(
        err.contains("robot 2 has no [[mavlink.vehicle]] entry"),
        "{err}"
    );

    let rid = run_id("mav-silent");
    let (sc, start) = scenario(&dir, 100, &[1]);
    let port = free_udp_port();
    let cfg = bridge_config(&dir, port, &[1], &[3], &origins(&start), "");
    let text = std::fs::read_to_string(&cfg)
        .unwrap()
        .replace("connect_timeout_s = 30", "connect_timeout_s = 1");
    std::fs::write(&cfg, text).unwrap();
    let t = Instant::now();
    let mut procs = Procs::default();
    let run = procs.spawn(
        "swarmseg run",
        run_cmd(&dir, &sc, &["--mode", "lockstep"], &rid, &cfg),
    );
    let st = procs.wait(run, 60.0);
    assert!(!st.success(), "the run went on without its vehicle");
    let err = std::fs::read_to_string(dir.join("run.err")).unwrap();
    assert!(
        err.contains("within mavlink.connect_timeout_s = 1 s")
            && err.contains("vehicle mav_3 (system 3, robot 1): no HEARTBEAT"),
        "{err}"
    );
    assert!(
        t.elapsed() < Duration::from_secs(30),
        "took {:?}",
        t.elapsed()
    );
    drop(procs);
    assert_clean(&rid);
}

#[test]
fn px4_offboard_with_acceleration_setpoints_and_odometry_feedback() {
    // the other set-point kind and the other feedback message: OFFBOARD (PX4's custom mode
    // 6 << 16), SET_POSITION_TARGET_LOCAL_NED with the acceleration-only mask, ODOMETRY with
    // the velocity in the body frame of a vehicle yawed 0.9 rad
    let Some(py) = python() else { return };
    let _one = serial();
    let rid = run_id("mav-px4");
    let dir = unique_dir("px4");
    let bridged = [3u32, 11, 16];
    let sysids = [41u8, 42, 43];
    let steps = 600;
    let (sc, start) = scenario(&dir, steps, &bridged);
    let orig = origins(&start);
    let port = free_udp_port();
    let cfg = bridge_config(&dir, port, &bridged, &sysids, &orig, "");
    let text = std::fs::read_to_string(&cfg).unwrap().replace(
        "[mavlink]\n",
        "[mavlink]\nautopilot = \"px4\"\nsetpoint = \"acceleration\"\nfeedback = \"odometry\"\n",
    );
    std::fs::write(&cfg, text).unwrap();
    let mut procs = Procs::default();
    let pos = ned_positions(&start, &orig);
    let args = [
        "--lockstep",
        "--dt",
        "0.033",
        "--autopilot",
        "px4",
        "--feedback",
        "odometry",
        "--yaw",
        "0.9",
        &pos,
    ];
    let veh = procs.spawn(
        "mavlink vehicles",
        vehicles_cmd(&py, &dir, port, &sysids, &args),
    );
    wait_line(procs.child(veh), "READY", 60);
    let run = procs.spawn(
        "swarmseg run",
        run_cmd(&dir, &sc, &["--mode", "lockstep"], &rid, &cfg),
    );
    let st = procs.wait(run, 300.0);
    assert!(
        st.success(),
        "swarmseg run: {st}: {}",
        std::fs::read_to_string(dir.join("run.err")).unwrap_or_default()
    );
    let st = procs.term(veh, 30.0);
    assert!(st.success(), "vehicles: {st}");
    let out = dir.join("run");
    let b = json(&out.join("bridge-mavlink.json"));
    assert_eq!(b["exit"], "world said stop", "{b}");
    assert!(
        b["max_setpoint_norm"].as_f64().unwrap() <= 1.0 + 1e-9,
        "{b}"
    );
    assert_eq!(b["mavlink"]["odometry_frames_refused"], 0, "{b}");
    let v = json(&dir.join("vehicles.json"));
    let rows = trajectory(&out);
    for (k, (&id, &sys)) in bridged.iter().zip(&sysids).enumerate() {
        let r = &v[sys.to_string()];
        assert_eq!(r["custom_mode"], 6 << 16, "{sys}: not in OFFBOARD");
        assert_eq!(r["armed"], true, "{sys}");
        assert_eq!(r["bad_mask"], 0, "{sys}");
        let log = r["command_log"].as_array().unwrap();
        let accel = log.iter().filter(|c| c[7] == 0x0C3F).count() as u64;
        // one per tick; ticks 0 and 1 may come in one poll (lockstep does not wait on tick 0,
        // see row_gaps) and get one set-point
        assert!(accel >= steps - 1, "{sys}: {accel} acceleration set-points");
        // velocity-mask set-points are only the zero holds (start-up, final stop)
        assert_eq!(r["max_speed"], 0.0, "{sys}");
        let max = r["max_accel"].as_f64().unwrap();
        assert!(max > 0.0 && max <= 1.0 * (1.0 + 1e-6), "{sys}: {max} m/s²");
        // rows from tick 1 on are reported ODOMETRY poses; their velocities are the vehicle's
        // NED velocity through the body frame and back (float32 on the wire)
        let reported: Vec<([f64; 3], [f64; 3])> = r["positions"]
            .as_array()
            .unwrap()
            .iter()
            .map(|p| {
                let n = [1, 2, 3].map(|i| p[i].as_f64().unwrap());
                let nv = [4, 5, 6].map(|i| p[i].as_f64().unwrap());
                let w = frame::ned_position_to_world(orig[k], n);
                let wv = frame::ned_to_world(nv);
                ([w.x, w.y, w.z], [wv.x, wv.y, wv.z])
            })
            .collect();
        let mine: Vec<&Vec<f64>> = rows.iter().filter(|r| r[2] as u32 == id).collect();
        let positions: Vec<[f64; 3]> = reported.iter().map(|p| p.0).collect();
        let worst = row_gaps(&mine, &positions);
        let mut vgap = 0.0f64;
        for row in mine.iter().filter(|r| r[0] >= 2.0) {
            let (_, p) = reported
                .iter()
                .map(|p| {
                    (
                        (0..3)
                            .map(|i| (p.0[i] - row[4 + i]).abs())
                            .fold(0.0, f64::max),
                        p,
                    )
                })
                .min_by(|a, b| a.0.total_cmp(&b.0))
                .unwrap();
            vgap = vgap.max(
                (0..3)
                    .map(|i| (p.1[i] - row[7 + i]).abs())
                    .fold(0.0, f64::max),
            );
        }
        eprintln!(
            "robot {id} (system {sys}): position gap {:.2e} m (ticks 0–1), {:.2e} m (after), \
             velocity gap {vgap:.2e} m/s",
            worst[0], worst[1]
        );
        assert!(worst[0] < 1e-6, "robot {id}: ticks 0–1 {} m off", worst[0]);
        assert!(worst[1] < 1e-12, "robot {id}: position {} m off", worst[1]);
        assert!(vgap < 1e-5, "robot {id}: velocity {vgap} m/s off");
    }
    drop(procs);
    assert_clean(&rid);
}

#[test]
fn a_vehicle_whose_heartbeat_stops_or_that_disarms_is_held() {
    // real time: after 6 s system 51 stops its HEARTBEAT (positions go on) and system 52
    // disarms by itself; the bridge must hold each (reasons "heartbeat" and "mode") and count it
    let Some(py) = python() else { return };
    let _one = serial();
    let rid = run_id("mav-hb");
    let dir = unique_dir("heartbeat");
    let bridged = [4u32, 10];
    let sysids = [51u8, 52];
    let (sc, start) = scenario(&dir, 1_000_000, &bridged);
    let orig = origins(&start);
    let port = free_udp_port();
    let cfg = bridge_config(&dir, port, &bridged, &sysids, &orig, "");
    let text = std::fs::read_to_string(&cfg)
        .unwrap()
        .replace("[mavlink]\n", "[mavlink]\nheartbeat_timeout_ms = 2500\n");
    std::fs::write(&cfg, text).unwrap();
    let mut procs = Procs::default();
    let pos = ned_positions(&start, &orig);
    let args = [
        "--rate",
        "50",
        "--mute-heartbeat",
        "51:6",
        "--disarm-after",
        "52:6",
        &pos,
    ];
    let veh = procs.spawn(
        "mavlink vehicles",
        vehicles_cmd(&py, &dir, port, &sysids, &args),
    );
    wait_line(procs.child(veh), "READY", 60);
    let started = Instant::now();
    let run = procs.spawn(
        "swarmseg run",
        run_cmd(
            &dir,
            &sc,
            &["--mode", "realtime", "--rate", "30.3"],
            &rid,
            &cfg,
        ),
    );
    std::thread::sleep(Duration::from_secs(11).saturating_sub(started.elapsed()));
    let st = procs.term(run, 60.0);
    assert_eq!(st.code(), Some(130), "an interrupted run exits 130");
    let st = procs.term(veh, 30.0);
    assert!(st.success(), "vehicles: {st}");
    let b = json(&dir.join("run/bridge-mavlink.json"));
    assert_eq!(b["heartbeat_losses"], 1, "{b}");
    assert_eq!(b["disengaged"], 1, "{b}");
    let stops: Vec<(u64, i64, String)> = b["stops"]
        .as_array()
        .unwrap()
        .iter()
        .map(|s| {
            (
                s[0].as_u64().unwrap(),
                s[1].as_i64().unwrap(),
                s[2].as_str().unwrap().to_string(),
            )
        })
        .collect();
    let v = json(&dir.join("vehicles.json"));
    let log = |sys: u8| -> Vec<(i64, bool)> {
        v[sys.to_string()]["command_log"]
            .as_array()
            .unwrap()
            .iter()
            .map(|c| {
                let moving = [1, 2, 3].iter().any(|&i| c[i].as_f64().unwrap() != 0.0);
                (c[0].as_i64().unwrap(), moving)
            })
            .collect()
    };
    for (id, sys, why, key, bound_ms) in [
        // muted_ns is the first HEARTBEAT not sent, the last one went about 1 s earlier: held
        // 2.5 − 1 = 1.5 s after it (a 1 Hz HEARTBEAT needs a timeout of a few periods: with
        // 1 s both vehicles flapped on this machine)
        (4u64, 51u8, "heartbeat", "muted_ns", 2500.0),
        // the next HEARTBEAT says disarmed: held at once
        (10, 52, "mode", "self_disarmed_ns", 100.0),
    ] {
        let at = v[sys.to_string()][key]
            .as_i64()
            .unwrap_or_else(|| panic!("{sys}: no {key}: {}", v[sys.to_string()]));
        let stop = stops
            .iter()
            .find(|s| s.0 == id && s.2 == why)
            .unwrap_or_else(|| panic!("robot {id}: no {why} stop: {stops:?}"));
        let ms = (stop.1 - at) as f64 * 1e-6;
        eprintln!("system {sys}: held ({why}) {ms:.0} ms after the vehicle changed");
        assert!(
            ms > 0.0 && ms < bound_ms,
            "{sys}: {why} stop {ms:.0} ms after"
        );
        let l = log(sys);
        assert!(
            l.iter().any(|c| c.0 < at && c.1),
            "{sys}: never moved before"
        );
        assert!(
            !l.iter().any(|c| c.0 > stop.1 && c.1),
            "{sys}: moved again after the {why} stop"
        );
    }
    drop(procs);
    assert_clean(&rid);
}
