//! The multi-process runtime (`swarmseg run`): lockstep == sim, failures, Ctrl-C, isolation,
//! malformed payloads, the custom robot example. Every child has a watchdog; every test has its
//! own run registry and run directories, so the tests run in parallel.

mod common;
use common::*;
use std::process::Stdio;
use std::time::{Duration, Instant};

fn sim_trajectory(runtime: &std::path::Path, args: &[&str]) -> String {
    let out = unique_dir("sim");
    let mut a = vec!["sim", "-q", "--no-viz", "--out", out.to_str().unwrap()];
    a.extend_from_slice(args);
    let (st, _, err) = run_ok(cmd(runtime, &a), 120);
    assert!(st.success(), "sim failed: {err}");
    std::fs::read_to_string(out.join("trajectory.csv")).unwrap()
}

#[test]
fn lockstep_run_with_21_robot_processes_equals_sim_bit_for_bit() {
    let rt = unique_dir("rt-eq");
    let out = unique_dir("run-eq");
    let args = [
        "--groups",
        "7,7,7",
        "--steps",
        "1500",
        "--seed",
        "11",
        "--record-every",
        "1",
    ];
    let mut a = vec!["run", "-q", "--out", out.to_str().unwrap()];
    a.extend_from_slice(&args);
    let (st, stdout, err) = run_ok(cmd(&rt, &a), 300);
    assert!(st.success(), "run failed: {stdout}\n{err}");
    let run_traj = std::fs::read_to_string(out.join("trajectory.csv")).unwrap();
    let sim_traj = sim_trajectory(&rt, &args);
    assert_eq!(run_traj.lines().count(), 1 + 21 * 1500);
    assert!(run_traj == sim_traj, "trajectory.csv of run and sim differ");
    let s = summary(&out);
    assert_eq!(s["mode"], "lockstep");
    assert_eq!(s["runtime"]["robot_processes"], 21);
    assert_eq!(s["runtime"]["late_actions"], 0);
    // nothing of the run is left in shared memory
    let id = s["runtime"]["run_id"].as_str().unwrap();
    assert!(swarmseg_ipc::services::files_with_prefix(&format!("ss_{id}_")).is_empty());
}

#[test]
fn a_killed_robot_is_marked_failed_and_the_run_goes_on() {
    let rt = unique_dir("rt-kill");
    let out = unique_dir("run-kill");
    let mut child = cmd(
        &rt,
        &[
            "run",
            "-q",
            "--out",
            out.to_str().unwrap(),
            "--steps",
            "6000",
            "--robot-timeout",
            "0.5",
            "--record-every",
            "20",
        ],
    )
    .stdout(Stdio::null())
    .spawn()
    .unwrap();
    let info = wait_run_info(&rt, 30);
    let id = info["run_id"].as_str().unwrap().to_string();
    // the registry has the world's pid as soon as it is spawned; the robots are there (and
    // have said hello) once the run is under way
    wait_progress(&out, 200, 60);
    let victims = pids_of_run(&id, Some("--robot 3"));
    assert_eq!(victims.len(), 1, "robot 3 of run {id}: {victims:?}");
    kill(victims[0], libc::SIGKILL);
    let st = wait_with_watchdog(&mut child, 120);
    assert!(st.success(), "{st}");
    let s = summary(&out);
    let failed = s["failed_robots"].as_array().unwrap();
    assert_eq!(failed.len(), 1, "{s}");
    assert_eq!(failed[0]["robot"], 3);
    assert_eq!(s["ticks_run"], 6000);
    assert!(
        pids_of_run(&id, None).is_empty(),
        "processes of the run are left"
    );
    assert!(swarmseg_ipc::services::files_with_prefix(&format!("ss_{id}_")).is_empty());
}

#[test]
fn when_the_world_dies_every_robot_exits_within_a_second() {
    let rt = unique_dir("rt-world");
    let out = unique_dir("run-world");
    let (mut child, info) = start_long_run(&rt, &out);
    let id = info["run_id"].as_str().unwrap().to_string();
    assert_eq!(pids_of_run(&id, Some("--robot")).len(), 15);
    kill(info["world_pid"].as_u64().unwrap() as u32, libc::SIGKILL);
    let t = Instant::now();
    while !pids_of_run(&id, Some("--robot")).is_empty() {
        assert!(
            t.elapsed() < Duration::from_secs(1),
            "robots still alive 1 s after the world died"
        );
        std::thread::sleep(Duration::from_millis(10));
    }
    let st = wait_with_watchdog(&mut child, 30);
    assert!(
        !st.success(),
        "a run whose world was killed must not report success"
    );
    // the launcher wrote the minimal summary of a lost world, with the ticks it saw
    let s = summary(&out);
    assert_eq!(s["world_lost"], true, "{s}");
    assert!(s["world_exit"].as_str().unwrap().contains('9'), "{s}");
    assert_eq!(s["runtime"]["run_id"], id.as_str());
    assert_eq!(s["robots"], 15);
    let ticks = s["ticks_run"].as_u64().unwrap();
    let recorded = s["last_recorded_tick"].as_u64().unwrap();
    // the world's progress line comes every 100 ms, its CSV flush too: the two agree to
    // within a few hundred ticks (it ran > 2000 bytes of metrics before the kill)
    assert!(ticks > 0 && recorded > 0, "{s}");
    assert!(ticks.abs_diff(recorded + 1) <= 2000, "{s}");
    assert_eq!(s["segregated"], serde_json::Value::Null);
    // and the directory stays readable: the report draws it and shows the mark
    let (st, _, err) = run_ok(cmd(&rt, &["report", out.to_str().unwrap()]), 120);
    assert!(st.success(), "report of a lost world's run: {err}");
    let html = std::fs::read_to_string(out.join("report.html")).unwrap();
    assert!(html.contains("world_lost"), "the report hides the mark");
    assert!(pids_of_run(&id, None).is_empty());
    // the launcher reaped everything and removed the run's shared memory
    assert!(swarmseg_ipc::services::files_with_prefix(&format!("ss_{id}_")).is_empty());
}

#[test]
fn when_the_launcher_is_killed_the_world_and_every_robot_exit_within_a_second() {
    let rt = unique_dir("rt-orphan");
    let out = unique_dir("run-orphan");
    let (mut child, info) = start_long_run(&rt, &out);
    let id = info["run_id"].as_str().unwrap().to_string();
    assert_eq!(pids_of_run(&id, None).len(), 16, "the world and 15 robots");
    kill(child.id(), libc::SIGKILL);
    let _ = child.wait();
    let t = Instant::now();
    while !pids_of_run(&id, None).is_empty() {
        assert!(
            t.elapsed() < Duration::from_secs(1),
            "still alive 1 s after the launcher died: {:?}",
            pids_of_run(&id, None)
        );
        std::thread::sleep(Duration::from_millis(10));
    }
    // the world ended the run as interrupted and wrote what it had
    let s = summary(&out);
    assert_eq!(s["interrupted"], true);
    let ticks = s["ticks_run"].as_u64().unwrap();
    assert!(ticks > 0 && ticks < 1_000_000);
    let traj = std::fs::read_to_string(out.join("trajectory.csv")).unwrap();
    assert!(traj.ends_with('\n'), "the trajectory ends with a whole row");
    // every process removed its own shared memory on the way out
    let prefix = format!("ss_{id}_");
    let t = Instant::now();
    while !swarmseg_ipc::services::files_with_prefix(&prefix).is_empty() {
        assert!(
            t.elapsed() < Duration::from_secs(2),
            "shared memory left: {:?}",
            swarmseg_ipc::services::files_with_prefix(&prefix)
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    // and the world, last of the run, took its entry out of the registry
    let entry = rt.join(format!("{id}.json"));
    let t = Instant::now();
    while entry.exists() {
        assert!(t.elapsed() < Duration::from_secs(2), "registry entry left");
        std::thread::sleep(Duration::from_millis(20));
    }
}

#[test]
fn sigint_to_the_launcher_stops_cleanly_with_a_readable_run_directory() {
    let rt = unique_dir("rt-int");
    let out = unique_dir("run-int");
    let (mut child, info) = start_long_run(&rt, &out);
    let id = info["run_id"].as_str().unwrap().to_string();
    kill(child.id(), libc::SIGINT);
    let st = wait_with_watchdog(&mut child, 30);
    assert_eq!(st.code(), Some(130));
    let s = summary(&out);
    assert_eq!(s["interrupted"], true);
    let ticks = s["ticks_run"].as_u64().unwrap();
    assert!(ticks > 0 && ticks < 1_000_000);
    let traj = std::fs::read_to_string(out.join("trajectory.csv")).unwrap();
    assert!(traj.starts_with("tick,time,robot,group,x,y,z,vx,vy,vz,radius\n"));
    assert!(traj.ends_with('\n'), "the trajectory ends with a whole row");
    assert!(pids_of_run(&id, None).is_empty());
    assert!(swarmseg_ipc::services::files_with_prefix(&format!("ss_{id}_")).is_empty());
}

/// The last tick recorded in `dir/metrics.csv` (0 before the first row).
fn last_recorded_tick(dir: &std::path::Path) -> u64 {
    let text = std::fs::read_to_string(dir.join("metrics.csv")).unwrap_or_default();
    text.lines()
        .rev()
        .find_map(|l| l.split(',').next()?.parse().ok())
        .unwrap_or(0)
}

#[test]
fn a_rogue_process_on_the_action_service_is_refused_and_the_run_equals_sim() {
    use swarmseg_ipc::wire::{self, ActionWire, Header, Hello, Kind};
    swarmseg_ipc::quiet_logs();
    let rt = unique_dir("rt-rogue");
    let out = unique_dir("run-rogue");
    let args = ["--steps", "2500", "--seed", "5", "--record-every", "1"];
    let mut a = vec!["run", "-q", "--out", out.to_str().unwrap()];
    a.extend_from_slice(&args);
    let mut child = cmd(&rt, &a)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let info: swarmseg_ipc::registry::RunInfo =
        serde_json::from_value(wait_run_info(&rt, 30)).unwrap();
    wait_progress(&out, 200, 60);
    // the run's shared memory is its user's alone (another user cannot even open it)
    use std::os::unix::fs::PermissionsExt;
    for f in swarmseg_ipc::services::files_with_prefix(&info.prefix) {
        if let Ok(m) = std::fs::metadata(&f) {
            let mode = m.permissions().mode();
            assert_eq!(mode & 0o077, 0, "{} is {mode:o}", f.display());
        }
    }
    let mut rogue = swarmseg_ipc::inject::Injector::open(&info).unwrap();
    assert!(
        rogue.try_publish_observations(3).is_err(),
        "a second publisher of robot 3's observations must be refused"
    );
    let mut body = Vec::new();
    // a plausible action for robot 3: full throttle to the north-east
    wire::encode(
        &ActionWire {
            accel: [5.0, 5.0, 0.0],
            columns: [0.0; swarmseg_control::MAX_COLUMNS],
            virtual_point: None,
            outbox: Default::default(),
            sent_ns: 0,
        },
        &mut body,
    );
    let mut hello = Vec::new();
    wire::encode(
        &Hello {
            pid: std::process::id(),
            protocol: wire::PROTOCOL_VERSION + 1,
        },
        &mut hello,
    );
    let tag = rogue.tag;
    let header = |robot, kind: Kind, tick, len: usize| Header {
        run: tag,
        tick,
        seq: 0,
        robot,
        kind: kind as u32,
        body_len: len as u32,
        round: 0,
    };
    let mut rounds = 0;
    while child.try_wait().unwrap().is_none() {
        let k = last_recorded_tick(&out);
        let sends = [
            // another robot's actions: this tick and the next few, and a replay of tick 0
            (header(3, Kind::Action, k + 1, body.len()), &body),
            (header(3, Kind::Action, k + 2, body.len()), &body),
            (header(0, Kind::Action, 0, body.len()), &body),
            // a hello of a future protocol version for a robot that is running
            (header(2, Kind::Hello, u64::MAX, hello.len()), &hello),
            // a robot that does not exist, another run's tag, a lying length, an unknown kind
            (header(999, Kind::Action, k, body.len()), &body),
            (
                Header {
                    run: tag ^ 1,
                    ..header(4, Kind::Action, k, body.len())
                },
                &body,
            ),
            (header(5, Kind::Action, k, body.len() + 3), &body),
            (
                Header {
                    kind: 77,
                    ..header(6, Kind::Action, k, body.len())
                },
                &body,
            ),
        ];
        for (h, b) in sends {
            if rogue.send(h, b).is_err() {
                break; // the run ended under us
            }
        }
        rounds += 1;
        std::thread::sleep(Duration::from_millis(2));
        assert!(rounds < 200_000, "the run did not end");
    }
    let st = wait_with_watchdog(&mut child, 120);
    assert!(st.success(), "the run must survive the rogue");
    drop(rogue);
    let run_traj = std::fs::read_to_string(out.join("trajectory.csv")).unwrap();
    assert!(
        run_traj == sim_trajectory(&rt, &args),
        "the rogue changed the run ({rounds} rounds of garbage)"
    );
    let s = summary(&out);
    let why = &s["runtime"]["rejected_by_reason"];
    for reason in [
        "foreign_publisher",
        "wrong_protocol",
        "unknown_robot",
        "wrong_run",
        "bad_length",
        "unknown_kind",
    ] {
        assert!(
            why[reason].as_u64().unwrap_or(0) > 0,
            "{reason} not counted: {why}"
        );
    }
    assert_eq!(s["runtime"]["late_actions"], 0);
}

#[test]
fn two_concurrent_runs_do_not_interfere() {
    let rt = unique_dir("rt-two");
    let (a, b) = (unique_dir("run-a"), unique_dir("run-b"));
    let spawn = |dir: &std::path::Path, seed: &str| {
        cmd(
            &rt,
            &[
                "run",
                "-q",
                "--out",
                dir.to_str().unwrap(),
                "--steps",
                "1500",
                "--seed",
                seed,
                "--groups",
                "4,4",
            ],
        )
        .stdout(Stdio::null())
        .spawn()
        .unwrap()
    };
    let (mut ca, mut cb) = (spawn(&a, "5"), spawn(&b, "6"));
    assert!(wait_with_watchdog(&mut ca, 300).success());
    assert!(wait_with_watchdog(&mut cb, 300).success());
    for (dir, seed) in [(&a, "5"), (&b, "6")] {
        let run = std::fs::read_to_string(dir.join("trajectory.csv")).unwrap();
        let sim = sim_trajectory(&rt, &["--steps", "1500", "--seed", seed, "--groups", "4,4"]);
        assert!(run == sim, "run with seed {seed} differs from sim");
    }
}

#[test]
fn malformed_payloads_are_rejected_and_counted() {
    let rt = unique_dir("rt-bad");
    let out = unique_dir("run-bad");
    let args = ["--steps", "800", "--seed", "2"];
    let mut a = vec![
        "run",
        "-q",
        "--out",
        out.to_str().unwrap(),
        "--malformed-from",
        "2",
    ];
    a.extend_from_slice(&args);
    let (st, stdout, err) = run_ok(cmd(&rt, &a), 120);
    assert!(st.success(), "{stdout}\n{err}");
    let s = summary(&out);
    assert_eq!(s["runtime"]["rejected_payloads"], 9, "{s}");
    assert_eq!(s["failed_robots"].as_array().unwrap().len(), 0);
    let run = std::fs::read_to_string(out.join("trajectory.csv")).unwrap();
    assert!(run == sim_trajectory(&rt, &args), "garbage changed the run");
}

#[test]
fn the_custom_robot_example_runs_in_a_swarm() {
    let bin = swarmseg().parent().unwrap().join("examples/custom-robot");
    assert!(
        bin.exists(),
        "{} (cargo test builds examples)",
        bin.display()
    );
    let rt = unique_dir("rt-custom");
    let out = unique_dir("run-custom");
    let (st, stdout, err) = run_ok(
        cmd(
            &rt,
            &[
                "run",
                "-q",
                "--out",
                out.to_str().unwrap(),
                "--steps",
                "500",
                "--robot-bin",
                bin.to_str().unwrap(),
                "--groups",
                "4,4",
            ],
        ),
        120,
    );
    assert!(st.success(), "{stdout}\n{err}");
    let s = summary(&out);
    assert_eq!(s["ticks_run"], 500);
    assert_eq!(s["runtime"]["late_actions"], 0);
    // the gatherer pulls the swarm together: the spread shrinks
    let traj = std::fs::read_to_string(out.join("trajectory.csv")).unwrap();
    let spread = |tick: &str| {
        let pts: Vec<(f64, f64)> = traj
            .lines()
            .skip(1)
            .filter(|l| l.split(',').next() == Some(tick))
            .map(|l| {
                let f: Vec<f64> = l.split(',').map(|x| x.parse().unwrap_or(0.0)).collect();
                (f[4], f[5])
            })
            .collect();
        let (mx, my) = (
            pts.iter().map(|p| p.0).sum::<f64>() / pts.len() as f64,
            pts.iter().map(|p| p.1).sum::<f64>() / pts.len() as f64,
        );
        pts.iter()
            .map(|p| ((p.0 - mx).powi(2) + (p.1 - my).powi(2)).sqrt())
            .sum::<f64>()
            / pts.len() as f64
    };
    let last = traj
        .lines()
        .last()
        .unwrap()
        .split(',')
        .next()
        .unwrap()
        .to_string();
    assert!(
        spread(&last) < spread("0"),
        "spread {} → {}",
        spread("0"),
        spread(&last)
    );
}

#[test]
fn clean_removes_a_dead_runs_memory_and_spares_a_live_run() {
    let rt = unique_dir("rt-clean");
    let dead_out = unique_dir("run-dead");
    // a run whose launcher and world are both killed -9 leaves its shared memory behind
    let (mut dead, info) = start_long_run(&rt, &dead_out);
    let dead_id = info["run_id"].as_str().unwrap().to_string();
    // the world is stopped first: it would otherwise take the launcher's death signal as an
    // interrupt and clean up after itself
    let world = info["world_pid"].as_u64().unwrap() as u32;
    kill(world, libc::SIGSTOP);
    kill(dead.id(), libc::SIGKILL);
    let _ = dead.wait();
    kill(world, libc::SIGKILL);
    let t = Instant::now();
    while !pids_of_run(&dead_id, None).is_empty() {
        assert!(t.elapsed() < Duration::from_secs(5));
        std::thread::sleep(Duration::from_millis(20));
    }
    let prefix = format!("ss_{dead_id}_");
    assert!(
        !swarmseg_ipc::services::files_with_prefix(&prefix).is_empty(),
        "kill -9 should leave files to clean"
    );
    // a live run in the same registry
    let live_out = unique_dir("run-live");
    let mut live = cmd(
        &rt,
        &[
            "run",
            "-q",
            "--out",
            live_out.to_str().unwrap(),
            "--steps",
            "4000",
        ],
    )
    .stdout(Stdio::null())
    .spawn()
    .unwrap();
    wait_progress(&live_out, 1000, 60);
    let (st, stdout, _) = run_ok(cmd(&rt, &["clean"]), 60);
    assert!(st.success());
    assert!(stdout.contains(&dead_id), "{stdout}");
    assert!(stdout.contains("left 1 live run"), "{stdout}");
    assert!(
        swarmseg_ipc::services::files_with_prefix(&prefix).is_empty(),
        "clean left files of the dead run"
    );
    assert!(
        wait_with_watchdog(&mut live, 120).success(),
        "clean disturbed the live run"
    );
    assert_eq!(summary(&live_out)["ticks_run"], 4000);
}

#[test]
fn lockstep_run_under_faults_equals_sim_and_the_crashed_robot_process_is_killed() {
    let rt = unique_dir("rt-faults");
    let out = unique_dir("run-faults");
    let scenario = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../examples/radial-s2-faults.toml");
    let sc = scenario.to_str().unwrap();
    let (st, stdout, err) = run_ok(
        cmd(&rt, &["run", sc, "-q", "--out", out.to_str().unwrap()]),
        300,
    );
    assert!(st.success(), "{stdout}\n{err}");
    let run = std::fs::read_to_string(out.join("trajectory.csv")).unwrap();
    let sim = sim_trajectory(&rt, &[sc]);
    assert!(run == sim, "faults hit run and sim differently");
    let s = summary(&out);
    assert_eq!(s["failed_robots"][0]["robot"], 3);
    // crash = SIGKILL of robot 3's process: it has no exit code; the others exit 0
    let codes = s["runtime"]["robot_exit_codes"].as_array().unwrap();
    assert!(codes[3].is_null(), "{codes:?}");
    assert!(
        codes.iter().enumerate().all(|(k, c)| k == 3 || c == 0),
        "{codes:?}"
    );
}

#[test]
fn realtime_mode_paces_the_world_on_the_wall_clock_and_reports_lateness() {
    let rt = unique_dir("rt-realtime");
    let out = unique_dir("run-realtime");
    let (st, stdout, err) = run_ok(
        cmd(
            &rt,
            &[
                "run",
                "-q",
                "--out",
                out.to_str().unwrap(),
                "--mode",
                "realtime",
                "--rate",
                "100",
                "--steps",
                "200",
            ],
        ),
        120,
    );
    assert!(st.success(), "{stdout}\n{err}");
    let s = summary(&out);
    assert_eq!(s["mode"], "realtime");
    assert_eq!(s["ticks_run"], 200);
    assert_eq!(s["runtime"]["rate_hz"], 100.0);
    // 200 ticks at 100 Hz cannot take less than 2 s of wall time
    assert!(
        s["wall_seconds"].as_f64().unwrap() >= 1.99,
        "{}",
        s["wall_seconds"]
    );
    let p50 = s["runtime"]["lateness_ms_p50"].as_f64().unwrap();
    let p99 = s["runtime"]["lateness_ms_p99"].as_f64().unwrap();
    assert!(p50 >= 0.0 && p99 >= p50, "p50 {p50} p99 {p99}");
    let (pub50, pub99) = (
        s["runtime"]["publish_ms_p50"].as_f64().unwrap(),
        s["runtime"]["publish_ms_p99"].as_f64().unwrap(),
    );
    assert!(
        pub50 >= 0.0 && pub99 >= pub50,
        "publish p50 {pub50} p99 {pub99}"
    );
    // a tick the world published past its deadline is a late tick of every robot
    let world_late = s["runtime"]["world_late_ticks"].as_u64().unwrap();
    let late = s["runtime"]["late_actions_per_robot"].as_array().unwrap();
    assert_eq!(late.len(), 15);
    for l in late {
        assert!(l.as_u64().unwrap() >= world_late, "{l} < {world_late}");
    }
}

#[test]
fn lockstep_run_of_scenario_1_over_the_topology_channel_equals_sim() {
    let rt = unique_dir("rt-s1");
    let out = unique_dir("run-s1");
    let scenario =
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../examples/radial-s1-24.toml");
    let sc = scenario.to_str().unwrap();
    let args = [sc, "--steps", "1500", "--record-every", "5"];
    let mut a = vec!["run", "-q", "--no-viz", "--out", out.to_str().unwrap()];
    a.extend_from_slice(&args);
    let (st, stdout, err) = run_ok(cmd(&rt, &a), 300);
    assert!(st.success(), "{stdout}\n{err}");
    let run = std::fs::read_to_string(out.join("trajectory.csv")).unwrap();
    assert!(
        run == sim_trajectory(&rt, &args),
        "Scenario 1 run and sim differ"
    );
    assert_eq!(summary(&out)["robots"], 24);
}

#[test]
fn lockstep_run_of_a_curve_scenario_equals_sim() {
    let rt = unique_dir("rt-curve");
    let out = unique_dir("run-curve");
    let scenario = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../examples/curve-robotarium.toml");
    let sc = scenario.to_str().unwrap();
    let args = [sc, "--steps", "1200"];
    let mut a = vec!["run", "-q", "--no-viz", "--out", out.to_str().unwrap()];
    a.extend_from_slice(&args);
    let (st, stdout, err) = run_ok(cmd(&rt, &a), 300);
    assert!(st.success(), "{stdout}\n{err}");
    let run = std::fs::read_to_string(out.join("trajectory.csv")).unwrap();
    assert!(run.starts_with("tick,time,robot,group,x,y,z,vx,vy,vz,hierarchy,b,W\n"));
    assert!(
        run == sim_trajectory(&rt, &args),
        "curve run and sim differ"
    );
}

/// The Sec. 3.2 controller over real messages (Group + Global channels, one process per
/// robot, the collision QP solved in every robot): the same bits as `sim`, in 2D and 3D,
/// trajectories and metrics (disc intersection, |B_i|, σ error, QP fallbacks).
#[test]
fn lockstep_run_of_the_abstraction_controller_equals_sim_in_2d_and_3d() {
    for (name, steps) in [("abstraction-4x5", "900"), ("abstraction-3d-5x5", "900")] {
        let rt = unique_dir("rt-abs");
        let out = unique_dir("run-abs");
        let sim_out = unique_dir("sim-abs");
        let scenario = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
            .join(format!("../../examples/{name}.toml"));
        let sc = scenario.to_str().unwrap();
        let args = [sc, "--steps", steps, "--record-every", "3"];
        let mut a = vec!["run", "-q", "--no-viz", "--out", out.to_str().unwrap()];
        a.extend_from_slice(&args);
        let (st, stdout, err) = run_ok(cmd(&rt, &a), 300);
        assert!(st.success(), "{name}: {stdout}\n{err}");
        let mut a = vec!["sim", "-q", "--no-viz", "--out", sim_out.to_str().unwrap()];
        a.extend_from_slice(&args);
        let (st, _, err) = run_ok(cmd(&rt, &a), 300);
        assert!(st.success(), "{name}: sim failed: {err}");
        for f in ["trajectory.csv", "metrics.csv"] {
            let run = std::fs::read_to_string(out.join(f)).unwrap();
            let sim = std::fs::read_to_string(sim_out.join(f)).unwrap();
            assert!(run == sim, "{name}: {f} of run and sim differ");
        }
        let metrics = std::fs::read_to_string(out.join("metrics.csv")).unwrap();
        assert!(
            metrics
                .lines()
                .next()
                .unwrap()
                .ends_with(",mean_n_neighbour_groups,mean_sigma_error,mean_qp_fallbacks")
        );
        let s = summary(&out);
        assert_eq!(s["segregation_metric"], "disc_intersection");
        assert_eq!(
            s["segregated"], true,
            "{name} did not segregate in {steps} ticks"
        );
        assert_eq!(s["collisions"], 0, "{name}: robots collided");
    }
}

/// The Sec. 3.3 estimators over real messages: K communication rounds per tick between the
/// robot processes (iceoryx2 round samples), then the tick. Lockstep `run` equals `sim` bit
/// for bit with the default K (137: the consensus converges within a tick, the thesis's
/// zero-time assumption) and with K = 10 under loss, delay and duplication (the rounds go
/// through the fault medium).
#[test]
fn lockstep_run_of_the_estimator_with_communication_rounds_equals_sim() {
    let example = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../examples/estimator-fig-5-11.toml");
    let base = std::fs::read_to_string(&example).unwrap();
    let faulty = format!(
        "{}\nrounds_per_tick = 10\n\n[faults]\nduplicate = 0.05\n\n[faults.loss]\nmodel = \"bernoulli\"\np = 0.1\n\n[faults.delay]\nmodel = \"uniform\"\nmin = 0\nmax = 2\n",
        base.trim_end()
    );
    let dir = unique_dir("est-scenarios");
    let faulty_path = dir.join("estimator-k10-faults.toml");
    std::fs::write(&faulty_path, faulty).unwrap();
    for (scenario, steps) in [(example.clone(), "150"), (faulty_path, "150")] {
        let rt = unique_dir("rt-est");
        let out = unique_dir("run-est");
        let sim_out = unique_dir("sim-est");
        let sc = scenario.to_str().unwrap();
        let args = [sc, "--steps", steps, "--record-every", "2"];
        let mut a = vec!["run", "-q", "--no-viz", "--out", out.to_str().unwrap()];
        a.extend_from_slice(&args);
        let (st, stdout, err) = run_ok(cmd(&rt, &a), 300);
        assert!(st.success(), "{sc}: {stdout}\n{err}");
        let mut a = vec!["sim", "-q", "--no-viz", "--out", sim_out.to_str().unwrap()];
        a.extend_from_slice(&args);
        let (st, _, err) = run_ok(cmd(&rt, &a), 300);
        assert!(st.success(), "{sc}: sim failed: {err}");
        for f in ["trajectory.csv", "metrics.csv"] {
            let run = std::fs::read_to_string(out.join(f)).unwrap();
            let sim = std::fs::read_to_string(sim_out.join(f)).unwrap();
            assert!(run == sim, "{sc}: {f} of run and sim differ");
        }
        let s = summary(&out);
        assert_eq!(s["controller"], "estimator");
        assert!(s["disconnected_group_ticks"].is_u64());
        assert!(s["messages"]["sent"].as_u64().unwrap() > 0);
    }
}

/// The numbers of the launcher's closing `live view: …` line: frames offered, dropped before
/// the server, dropped for browsers behind, largest browser queue.
fn live_counters(stdout: &str) -> [u64; 4] {
    let line = stdout
        .lines()
        .find(|l| l.starts_with("live view: ") && l.contains("frames offered"))
        .unwrap_or_else(|| panic!("no live view summary in:\n{stdout}"));
    let nums: Vec<u64> = line
        .split(|c: char| !c.is_ascii_digit())
        .filter(|s| !s.is_empty())
        .map(|s| s.parse().unwrap())
        .collect();
    [nums[0], nums[1], nums[2], nums[3]]
}

/// `--live` only reads the engine: a lockstep `run` and a `sim` with a browser-like client
/// attached write the bits of a `sim` without it.
#[test]
fn lockstep_run_and_sim_with_live_write_the_bits_of_sim_without_it() {
    let rt = unique_dir("rt-live-eq");
    let args = ["--groups", "4,4,4", "--steps", "3000", "--seed", "5"];
    let plain = unique_dir("sim-plain");
    let mut a = vec!["sim", "-q", "--no-viz", "--out", plain.to_str().unwrap()];
    a.extend_from_slice(&args);
    let (st, _, err) = run_ok(cmd(&rt, &a), 120);
    assert!(st.success(), "{err}");
    for sub in ["sim", "run"] {
        let out = unique_dir(&format!("{sub}-live"));
        let mut a = vec![sub, "-q", "--no-viz", "--out", out.to_str().unwrap()];
        a.extend_from_slice(&args);
        a.extend_from_slice(&["--live-linger", "0", "--live", "0"]);
        let mut live = spawn_live(cmd(&rt, &a), 60);
        let reader = {
            let s = open_events(&live.url);
            std::thread::spawn(move || count_events(s, 120))
        };
        let st = wait_with_watchdog(&mut live.child, 300);
        let stdout = live.stdout.join().unwrap();
        let err = live.stderr.join().unwrap();
        assert!(st.success(), "{sub} --live failed: {stdout}\n{err}");
        let events = reader.join().unwrap();
        assert_eq!(events.get("meta"), Some(&1), "{sub}: {events:?}");
        assert!(
            events.contains_key("end"),
            "{sub}: no end event: {events:?}"
        );
        let [offered, ..] = live_counters(&stdout);
        assert!(offered > 0, "{sub}: the live view got no frame\n{stdout}");
        for f in ["trajectory.csv", "metrics.csv"] {
            let a = std::fs::read(plain.join(f)).unwrap();
            let b = std::fs::read(out.join(f)).unwrap();
            assert!(a == b, "{sub} --live: {f} differs from sim without --live");
        }
    }
}

/// A browser that sends its request and never reads: frames for it are dropped (counted), its
/// queue stays within its bound, the run ends on its own, and a second browser that reads gets
/// the frames and the end.
#[test]
fn a_browser_that_never_reads_neither_stalls_the_run_nor_queues_without_bound() {
    let rt = unique_dir("rt-live-slow");
    let out = unique_dir("sim-live-slow");
    // 4,000 robots: frames of ~180 kB; the server's send buffer (at most 4 MB, the kernel's
    // tcp_wmem) and the stalled socket's small window hold ~25 of them, a 3,000-tick run offers
    // several times as many whatever the machine's speed (~30 a second at most)
    let a = [
        "sim",
        "-q",
        "--no-viz",
        "--out",
        out.to_str().unwrap(),
        "--groups",
        "1334,1333,1333",
        "--steps",
        "3000",
        "--record-every",
        "100",
        "--live-linger",
        "0",
        "--live",
        "0",
    ];
    let mut live = spawn_live(cmd(&rt, &a), 60);
    let stalled = open_events_small_window(&live.url);
    let reader = {
        let s = open_events(&live.url);
        std::thread::spawn(move || count_events(s, 300))
    };
    let st = wait_with_watchdog(&mut live.child, 300);
    let stdout = live.stdout.join().unwrap();
    let err = live.stderr.join().unwrap();
    assert!(st.success(), "{stdout}\n{err}");
    let [offered, _, dropped_for_browsers, largest_queue] = live_counters(&stdout);
    assert!(
        dropped_for_browsers > 0,
        "no frame was dropped for the browser that never reads ({offered} offered): {stdout}"
    );
    // 8 queued, and at most one more counted while its writer takes it off the queue
    assert!(
        largest_queue <= 9,
        "a browser's queue grew past its bound of 8: {largest_queue}"
    );
    let events = reader.join().unwrap();
    assert!(
        events.get("frame").copied().unwrap_or(0) > 0 && events.contains_key("end"),
        "the reading browser was held up by the stalled one: {events:?}"
    );
    drop(stalled);
    assert_eq!(summary(&out)["ticks_run"], 3000);
    // ~12 MB of trajectory rows: not left in target/tmp after a passing run
    let _ = std::fs::remove_dir_all(&out);
}

/// `swarmseg watch RUN_ID` serves the live view of a run started without `--live`, and ends on
/// its own (after telling its browsers) when the run ends.
#[test]
fn watch_attaches_to_a_run_started_without_live() {
    let rt = unique_dir("rt-watch");
    let out = unique_dir("run-watch");
    let (mut run, info) = start_long_run(&rt, &out);
    let id = info["run_id"].as_str().unwrap().to_string();
    let mut watch = spawn_live(
        cmd(&rt, &["watch", &id, "--port", "0", "--linger", "0"]),
        60,
    );
    let got = count_events_until(open_events(&watch.url), 60, 5);
    assert_eq!(got.get("meta"), Some(&1), "{got:?}");
    assert_eq!(
        got.get("frame"),
        Some(&5),
        "watch served no frames: {got:?}"
    );
    let ending = {
        let s = open_events(&watch.url);
        std::thread::spawn(move || count_events(s, 120))
    };
    kill(run.id(), libc::SIGINT);
    let st = wait_with_watchdog(&mut run, 120);
    assert_eq!(st.code(), Some(130));
    let wst = wait_with_watchdog(&mut watch.child, 120);
    let wout = watch.stdout.join().unwrap();
    let werr = watch.stderr.join().unwrap();
    assert!(wst.success(), "watch did not end cleanly: {wout}\n{werr}");
    assert!(wout.contains(&format!("run {id} ended")), "{wout}");
    let ended = ending.join().unwrap();
    assert!(
        ended.contains_key("end"),
        "the browser was not told: {ended:?}\n{wout}\n{werr}"
    );
    // the launcher drew report.html after the run: the page gets its link
    assert!(out.join("report.html").is_file());
    assert_eq!(ended.get("report"), Some(&1), "no report link: {ended:?}");
    // nothing of the run is left in shared memory (the watcher's node included)
    assert!(swarmseg_ipc::services::files_with_prefix(&format!("ss_{id}_")).is_empty());
}

/// `watch` of an id no run has is refused with the id and why.
#[test]
fn watch_of_an_unknown_run_is_refused() {
    let rt = unique_dir("rt-watch-bad");
    let (st, _, err) = run_ok(cmd(&rt, &["watch", "no-such-run", "--port", "0"]), 30);
    assert_eq!(st.code(), Some(2), "{err}");
    assert!(
        err.contains("RUN_ID") && err.contains("no-such-run"),
        "{err}"
    );
}

/// After the run the page gets the `end` and `report` events, and the server (lingering while
/// a browser is connected) serves the run's `report.html`; once the last browser has gone it
/// exits on its own.
#[test]
fn after_the_run_the_live_view_links_and_serves_report_html() {
    use std::io::{Read as _, Write as _};
    let rt = unique_dir("rt-live-report");
    let out = unique_dir("sim-live-report");
    let a = [
        "sim",
        "-q",
        "--out",
        out.to_str().unwrap(),
        "--steps",
        "600",
        "--live-linger",
        "120",
        "--live",
        "0",
    ];
    let mut live = spawn_live(cmd(&rt, &a), 60);
    // a browser that stays connected keeps the server up
    let keeper = open_events(&live.url);
    let got = count_events(open_events(&live.url), 120);
    assert_eq!(got.get("end"), Some(&1), "{got:?}");
    assert_eq!(got.get("report"), Some(&1), "{got:?}");
    let mut s = std::net::TcpStream::connect(host_port(&live.url)).unwrap();
    write!(
        s,
        "GET /report.html HTTP/1.1\r\nHost: {}\r\nConnection: close\r\n\r\n",
        host_port(&live.url)
    )
    .unwrap();
    s.set_read_timeout(Some(Duration::from_secs(60))).unwrap();
    let mut body = Vec::new();
    let _ = s.read_to_end(&mut body);
    let text = String::from_utf8_lossy(&body);
    assert!(
        text.starts_with("HTTP/1.1 200"),
        "{}",
        &text[..text.len().min(300)]
    );
    assert!(
        text.contains("swarmseg report"),
        "not the run's report.html"
    );
    drop(keeper);
    let st = wait_with_watchdog(&mut live.child, 60);
    let stdout = live.stdout.join().unwrap();
    assert!(st.success(), "{stdout}");
}

#[test]
fn lockstep_run_with_the_barrier_certificate_equals_sim_bit_for_bit() {
    // `[barrier]` runs in the engine, after the actions are in and before the bridges' commands
    // leave: the same QP on the same states in both drivers
    let rt = unique_dir("rt-barrier");
    let sc = unique_dir("sc-barrier").join("barrier.toml");
    let base = std::fs::read_to_string(
        std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../../examples/radial-robotarium-unicycle.toml"),
    )
    .unwrap();
    std::fs::write(
        &sc,
        format!(
            "{base}\n[barrier]\nsafety_distance = 0.22\narena_min = [-1.6, -1.0]\n\
             arena_max = [1.6, 1.0]\n"
        ),
    )
    .unwrap();
    let out = unique_dir("run-barrier");
    let args = ["--steps", "600", "--seed", "2", "--record-every", "1"];
    let mut a = vec!["run", sc.to_str().unwrap(), "-q", "--no-viz", "--out"];
    a.push(out.to_str().unwrap());
    a.extend_from_slice(&args);
    let (st, stdout, err) = run_ok(cmd(&rt, &a), 300);
    assert!(st.success(), "run failed: {stdout}\n{err}");
    let run_traj = std::fs::read_to_string(out.join("trajectory.csv")).unwrap();
    let mut s_args = vec![sc.to_str().unwrap()];
    s_args.extend_from_slice(&args);
    let sim_traj = sim_trajectory(&rt, &s_args);
    assert_eq!(run_traj.lines().count(), 1 + 15 * 600);
    assert!(run_traj == sim_traj, "trajectory.csv of run and sim differ");
    let s = summary(&out);
    assert!(s["barrier"]["corrected"].as_u64().unwrap() > 0, "{s}");
    assert_eq!(s["barrier"]["failures"], 0);
}
