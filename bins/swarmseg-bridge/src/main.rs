//! `swarmseg-bridge --run ID --config bridge.toml [--robots 3,7]`: owns the bodies of some
//! robots of a running swarm and drives them as ROS 2 robots over Zenoh (docs/bridge.md).
//!
//! Every loop: take the world's commands (the controllers' double-integrator accelerations),
//! turn each into (v, ω) by the feedback linearization of App. A.1.2 with wheel saturation,
//! pass it through the safety layer (e-stop, watchdog, arena) and publish it on `cmd_vel`;
//! take every pose the robots publish, drop stale, reordered and malformed ones, and report
//! the rest to the world as the robots' states.
//!
//! Signals: SIGUSR1 latches the e-stop, SIGUSR2 re-arms it (so does the Zenoh key
//! `swarmseg/<node_name>/estop` with payload `stop` / `arm`); SIGINT / SIGTERM stop the robots
//! and exit.

use anyhow::{Context, anyhow};
use clap::Parser;
use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};
use swarmseg_bridge::barrier::{BarrierFilter, BarrierParams};
use swarmseg_bridge::body::Tracked;
use swarmseg_bridge::config::{BridgeConfig, RobotSpec};
use swarmseg_bridge::node::{self, RosNode, RosPublisher, now_ns};
use swarmseg_bridge::ros2;
use swarmseg_bridge::safety::{Arena, EStop, PoseFilter, PoseVerdict, Watchdog};
use swarmseg_core::Vec3;
use swarmseg_ipc::bridge::{BridgeLink, FromWorld};
use swarmseg_ipc::wire::{BridgeEntry, BridgeReport};
use zenoh::Wait;
use zenoh::handlers::FifoChannelHandler;
use zenoh::pubsub::Subscriber;
use zenoh::sample::Sample;

#[derive(Parser, Debug)]
#[command(
    version,
    about = "Drive some robots of a swarmseg run as ROS 2 robots over Zenoh"
)]
struct Args {
    /// The run to attach to (`swarmseg run` prints its id; `--run-id` chooses it).
    #[arg(long)]
    run: String,
    /// The bridge's TOML file (router, topics, body, safety; docs/bridge.md).
    #[arg(long)]
    config: PathBuf,
    /// Robot ids to claim, e.g. 3,7 (default: the [[robot]] entries of the config).
    #[arg(long, value_delimiter = ',')]
    robots: Option<Vec<u32>>,
    /// A name for this bridge in logs and the run directory.
    #[arg(long, default_value = "ros2")]
    name: String,
    /// Where to write the counters at exit (default: <run dir>/bridge-<name>.json).
    #[arg(long)]
    stats: Option<PathBuf>,
}

static ESTOP: AtomicBool = AtomicBool::new(false);
static ARM: AtomicBool = AtomicBool::new(false);
static QUIT: AtomicBool = AtomicBool::new(false);

extern "C" fn on_signal(sig: libc::c_int) {
    match sig {
        libc::SIGUSR1 => ESTOP.store(true, Ordering::SeqCst),
        libc::SIGUSR2 => ARM.store(true, Ordering::SeqCst),
        _ => QUIT.store(true, Ordering::SeqCst),
    }
}

fn install_signals() {
    for s in [libc::SIGUSR1, libc::SIGUSR2, libc::SIGINT, libc::SIGTERM] {
        // SAFETY: the handler only stores to atomics, which is async-signal-safe.
        unsafe {
            libc::signal(s, on_signal as *const () as libc::sighandler_t);
        }
    }
}

struct Robot {
    spec: RobotSpec,
    publisher: RosPublisher,
    poses: Subscriber<FifoChannelHandler<Sample>>,
    tracked: Tracked,
    filter: PoseFilter,
    watchdog: Watchdog,
    pending: Option<BridgeEntry>,
    report_seq: u64,
    last_zero: Option<Instant>,
    moving: bool,
    /// When the last accepted pose arrived, and whether it was fresh at the last command.
    last_pose: Option<Instant>,
    pose_was_fresh: bool,
    /// The GID of the publisher whose poses this robot follows.
    source: Option<[u8; 16]>,
    /// The world said this robot's controller is silent (this round).
    controller_silent: bool,
}

#[derive(Debug, Default, serde::Serialize)]
struct Stats {
    robots: Vec<u32>,
    names: Vec<String>,
    commands_from_world: u64,
    cmd_vel_published: u64,
    zero_commands: u64,
    saturated_commands: u64,
    arena_stops: u64,
    barrier_solves: u64,
    barrier_corrected: u64,
    barrier_failures: u64,
    /// Most simulated neighbours the barrier kept the bridged robots clear of at once.
    barrier_neighbours_max: u64,
    pose_timeouts: u64,
    silent_controller_stops: u64,
    non_finite_commands: u64,
    foreign_poses: u64,
    pose_source_switches: u64,
    watchdog_trips: u64,
    estop_trips: u64,
    poses_received: u64,
    reports_to_world: u64,
    malformed_payloads: u64,
    missing_attachments: u64,
    stale_poses: u64,
    out_of_order_poses: u64,
    rejected_from_world: u64,
    /// Moving robots stopped by the safety layer: (robot, unix ns of the zero command, why).
    stops: Vec<(u32, i64, &'static str)>,
    /// World publish → cmd_vel put done, ms.
    latency_ms_p50: f64,
    latency_ms_p99: f64,
    latency_ms_max: f64,
    exit: String,
}

fn main() -> ExitCode {
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env().unwrap_or_else(|_| "warn".into()),
        )
        .with_writer(std::io::stderr)
        .init();
    swarmseg_ipc::quiet_logs();
    match run(Args::parse()) {
        Ok(c) => c,
        Err(e) => {
            eprintln!("swarmseg-bridge: error: {e:#}");
            // bad input (config, robot ids, run id) is 2, as for swarmseg; a failure while
            // running is 1
            ExitCode::from(if e.is::<BadInput>() { 2 } else { 1 })
        }
    }
}

/// An error in what the user gave: nothing was started.
#[derive(Debug, thiserror::Error)]
#[error("{0}")]
struct BadInput(String);

fn run(a: Args) -> anyhow::Result<ExitCode> {
    let cfg = BridgeConfig::load(&a.config).map_err(|e| BadInput(e.to_string()))?;
    let specs = cfg.resolve(a.robots.as_deref()).map_err(BadInput)?;
    let ids: Vec<u32> = specs.iter().map(|s| s.id).collect();
    // the run and the ids first: a typo should not wait for a Zenoh session
    let info = swarmseg_ipc::registry::RunInfo::load(&a.run)
        .map_err(|e| BadInput(format!("--run {}: {e}", a.run)))?;
    swarmseg_ipc::bridge::check_claim(&info, &ids)
        .map_err(|e| BadInput(format!("--robots: {e}")))?;
    install_signals();
    let mut ros = RosNode::open(&cfg.zenoh)?;
    let watchdog_s = cfg.safety.watchdog_ms * 1e-3;
    let mut robots = Vec::new();
    for s in &specs {
        robots.push(Robot {
            publisher: ros.publisher(&s.cmd_topic, s.command)?,
            poses: ros.subscriber(&s.pose_topic, s.feedback)?,
            spec: s.clone(),
            tracked: Tracked::default(),
            filter: PoseFilter::new(cfg.safety.max_pose_age_ms * 1e-3),
            watchdog: Watchdog::new(watchdog_s),
            pending: None,
            report_seq: 0,
            last_zero: None,
            moving: false,
            last_pose: None,
            pose_was_fresh: false,
            source: None,
            controller_silent: false,
        });
    }
    let estop_key = format!("swarmseg/{}/estop", cfg.zenoh.node_name);
    let estop_sub = ros
        .session
        .declare_subscriber(estop_key.clone())
        .wait()
        .map_err(|e| anyhow!("subscriber {estop_key}: {e}"))?;
    let mut link = BridgeLink::connect(&a.run, &ids, &a.name)?;
    let stats_path = a
        .stats
        .clone()
        .unwrap_or_else(|| link.info.run_dir.join(format!("bridge-{}.json", a.name)));
    println!(
        "READY {}",
        ids.iter().map(u32::to_string).collect::<Vec<_>>().join(",")
    );
    // a hair under the wheel limit, so that the robot recomputing its wheel speeds from (v, ω)
    // never reads a rounding error as an actuator violation
    let mut limits = cfg.limits();
    limits.max_wheel_speed *= 1.0 - 1e-6;
    let d = cfg.defaults.projection_distance;
    let arena = match (cfg.safety.arena_min, cfg.safety.arena_max) {
        (Some(min), Some(max)) => Some(Arena { min, max }),
        _ => None,
    };
    let stop_period = Duration::from_secs_f64(cfg.safety.stop_period_ms * 1e-3);
    let mut barrier = cfg.safety.barrier.then(|| {
        BarrierFilter::new(BarrierParams {
            gain: cfg.safety.barrier_gain,
            safety_distance: cfg.safety.barrier_safety_distance,
            max_speed: cfg.safety.barrier_max_speed,
            boundary: arena.map(|a| (a.min, a.max)),
            ..BarrierParams::default()
        })
    });
    let mut wanted: Vec<Option<Vec3>> = vec![None; specs.len()];
    let t0 = Instant::now();
    let secs = || t0.elapsed().as_secs_f64();
    let mut stats = Stats {
        robots: ids.clone(),
        names: specs.iter().map(|s| s.name.clone()).collect(),
        ..Stats::default()
    };
    let mut estop = EStop::default();
    let mut latencies: Vec<f64> = Vec::new();
    let mut from_world = Vec::new();
    let mut last_tick = 0u64;
    let mut dt = 0.02;
    let mut last_alive_check = Instant::now();
    let mut world_gone: Option<Instant> = None;
    let me = std::process::id();
    let pose_timeout = Duration::from_secs_f64(cfg.safety.pose_timeout_ms * 1e-3);
    let mut accepted = false;
    let mut last_claim = Instant::now();
    // the loop; every way out of it (an error too) goes through the final stop below
    let outcome = (|| -> anyhow::Result<&'static str> {
        loop {
            // 1. the world's commands (only the entries this bridge owns)
            from_world.clear();
            link.poll(Duration::from_millis(2), &mut from_world)?;
            let mut stop = false;
            let mut sent_ns = None;
            for m in from_world.drain(..) {
                match m {
                    FromWorld::Stop { .. } => stop = true,
                    FromWorld::Command { tick, command } => {
                        stats.commands_from_world += 1;
                        last_tick = tick;
                        dt = command.dt;
                        sent_ns = Some(command.sent_unix_ns);
                        if let Some(bf) = barrier.as_mut()
                            && cfg.safety.barrier_neighbours
                        {
                            let obs: Vec<([f64; 2], [f64; 2])> = command
                                .neighbours
                                .iter()
                                .map(|o| ([o[0], o[1]], [o[2], o[3]]))
                                .collect();
                            stats.barrier_neighbours_max =
                                stats.barrier_neighbours_max.max(obs.len() as u64);
                            bf.set_obstacles(&obs);
                        }
                        for e in command.robots {
                            if e.owner != me {
                                continue; // another bridge's robot
                            }
                            accepted = true;
                            if let Some(r) = robots.iter_mut().find(|r| r.spec.id == e.robot) {
                                // a controller that stopped answering is as silent as the world
                                if e.action_age_s <= watchdog_s {
                                    r.watchdog.feed(secs());
                                } else {
                                    r.controller_silent = true;
                                }
                                r.pending = Some(e);
                            }
                        }
                    }
                }
            }
            if !accepted {
                if t0.elapsed().as_secs_f64() > cfg.safety.claim_wait_s {
                    anyhow::bail!(
                        "the world did not accept the claim of robots {ids:?} within \
                         safety.claim_wait_s = {} s (another bridge owns one of them?)",
                        cfg.safety.claim_wait_s
                    );
                }
                if last_claim.elapsed() > Duration::from_millis(500) {
                    link.reclaim()?;
                    last_claim = Instant::now();
                }
            }
            // 2. operator commands
            if ESTOP.swap(false, Ordering::SeqCst) {
                estop.trip();
            }
            if ARM.swap(false, Ordering::SeqCst) {
                estop.arm();
            }
            while let Ok(Some(s)) = estop_sub.try_recv() {
                match &*String::from_utf8_lossy(&s.payload().to_bytes()) {
                    "stop" => estop.trip(),
                    "arm" => estop.arm(),
                    _ => stats.malformed_payloads += 1,
                }
            }
            // 3. commands → the point velocities they ask for (u·dt on the measured velocity)
            // → optionally the barrier certificate over all bridged robots → (v, ω) → safety
            for (k, r) in robots.iter().enumerate() {
                wanted[k] = r
                    .pending
                    .as_ref()
                    .and_then(|e| r.tracked.desired(&Vec3::from(e.accel), dt, d));
            }
            if let Some(bf) = barrier.as_mut()
                && wanted.iter().any(Option::is_some)
            {
                let idx: Vec<usize> = (0..robots.len())
                    .filter(|&k| robots[k].tracked.state.is_some())
                    .collect();
                let points: Vec<[f64; 2]> = idx
                    .iter()
                    .map(|&k| {
                        let (p, _) = robots[k].tracked.point(d).expect("has a state");
                        [p.x, p.y]
                    })
                    .collect();
                // robots without a new command keep their current point velocity as nominal
                let nominal: Vec<[f64; 2]> = idx
                    .iter()
                    .map(|&k| {
                        let w = wanted[k]
                            .unwrap_or_else(|| robots[k].tracked.point(d).expect("state").1);
                        [w.x, w.y]
                    })
                    .collect();
                stats.barrier_solves += 1;
                match bf.filter(&points, &nominal) {
                    Ok(safe) => {
                        for (j, &k) in idx.iter().enumerate() {
                            if let Some(w) = wanted[k].as_mut() {
                                if (safe[j][0] - w.x).hypot(safe[j][1] - w.y) > 1e-9 {
                                    stats.barrier_corrected += 1;
                                }
                                *w = Vec3::new(safe[j][0], safe[j][1], 0.0);
                            }
                        }
                    }
                    Err(e) => {
                        // no certificate: nobody moves this round
                        stats.barrier_failures += 1;
                        tracing::warn!("barrier certificate failed ({e}): stopping the robots");
                        for w in wanted.iter_mut().flatten() {
                            *w = Vec3::zeros();
                        }
                    }
                }
            }
            let now = secs();
            for (k, r) in robots.iter_mut().enumerate() {
                // never steer on a pose that stopped coming
                let pose_fresh = r.last_pose.is_some_and(|t| t.elapsed() <= pose_timeout);
                if !pose_fresh && r.pose_was_fresh {
                    stats.pose_timeouts += 1;
                }
                r.pose_was_fresh = pose_fresh;
                let silent = std::mem::take(&mut r.controller_silent);
                if silent {
                    stats.silent_controller_stops += 1;
                }
                let allowed = !estop.latched() && r.watchdog.ok(now) && pose_fresh && !silent;
                if r.pending.take().is_some() && allowed {
                    let (mut v, mut w, scale) = match wanted[k] {
                        Some(want) => r.tracked.command_for(&want, d, &limits),
                        None => (0.0, 0.0, 1.0), // no pose yet: nothing to steer
                    };
                    if scale < 1.0 {
                        stats.saturated_commands += 1;
                    }
                    if let (Some(ar), Some(s)) = (arena, r.tracked.state) {
                        let (p, _) = s.projection(d);
                        // the point's velocity under (v, ω), eq. (A.8)
                        let (st, ct) = s.theta.sin_cos();
                        let pv = [v * ct - d * w * st, v * st + d * w * ct];
                        if !ar.allows([p.x, p.y], pv) {
                            v = 0.0;
                            w = 0.0;
                            stats.arena_stops += 1;
                        }
                    }
                    if !(v.is_finite() && w.is_finite()) {
                        v = 0.0; // belt and braces: nothing non-finite reaches a motor
                        w = 0.0;
                        stats.non_finite_commands += 1;
                    }
                    let stamp = sent_ns.unwrap_or_else(now_ns);
                    r.publisher.put(ros2::encode_command(
                        r.spec.command,
                        v,
                        w,
                        stamp,
                        &cfg.defaults.frame_id,
                    ))?;
                    stats.cmd_vel_published += 1;
                    r.moving = v != 0.0 || w != 0.0;
                    if let Some(s) = sent_ns {
                        latencies.push((now_ns() - s) as f64 * 1e-6);
                    }
                    continue;
                }
                if !allowed && (r.moving || r.last_zero.is_none_or(|t| t.elapsed() >= stop_period))
                {
                    if r.moving && stats.stops.len() < 1000 {
                        // why a moving robot was stopped, and when (the tests read this)
                        let why = if estop.latched() {
                            "estop"
                        } else if silent {
                            "controller"
                        } else if !pose_fresh {
                            "pose"
                        } else {
                            "watchdog"
                        };
                        stats.stops.push((r.spec.id, now_ns(), why));
                    }
                    r.publisher.put(ros2::encode_command(
                        r.spec.command,
                        0.0,
                        0.0,
                        now_ns(),
                        "",
                    ))?;
                    stats.zero_commands += 1;
                    r.last_zero = Some(Instant::now());
                    r.moving = false;
                }
            }
            // 4. the robots' poses → the world (after the commands, so that in lockstep a
            // report tagged k was received after command k went out)
            let now_wall = now_ns();
            for r in robots.iter_mut() {
                while let Ok(Some(s)) = r.poses.try_recv() {
                    stats.poses_received += 1;
                    let (payload, att) = node::split_sample(&s);
                    if att.is_none() {
                        stats.missing_attachments += 1;
                    }
                    let m = match ros2::decode_measured(r.spec.feedback, &payload) {
                        Ok(m) => m,
                        Err(e) => {
                            stats.malformed_payloads += 1;
                            tracing::debug!("{}: malformed pose: {e}", r.spec.name);
                            continue;
                        }
                    };
                    // one publisher per robot: lock onto the first, switch only when it has
                    // been silent for the pose timeout (a restarted driver has a new GID)
                    if let Some(a) = att {
                        match r.source {
                            Some(g) if g == a.gid => {}
                            Some(_) if r.last_pose.is_some_and(|t| t.elapsed() <= pose_timeout) => {
                                stats.foreign_poses += 1;
                                continue;
                            }
                            prev => {
                                if prev.is_some() {
                                    stats.pose_source_switches += 1;
                                    r.filter.restart();
                                }
                                r.source = Some(a.gid);
                            }
                        }
                    }
                    match r.filter.check(
                        att.map(|a| a.seq),
                        att.map(|a| a.stamp_ns),
                        m.stamp_ns,
                        now_wall,
                    ) {
                        PoseVerdict::Accept => {}
                        _ => continue,
                    }
                    r.tracked.update(m);
                    r.last_pose = Some(Instant::now());
                    let (p, v) = r.tracked.point(d).expect("just updated");
                    r.report_seq += 1;
                    link.report(
                        r.spec.id,
                        last_tick,
                        &BridgeReport {
                            bridge_pid: me,
                            seq: r.report_seq,
                            stamp_ns: m.stamp_ns,
                            position: p.into(),
                            velocity: v.into(),
                            heading: m.theta,
                        },
                    )?;
                    stats.reports_to_world += 1;
                }
            }
            // 5. the world's health
            if last_alive_check.elapsed() > Duration::from_millis(50) {
                last_alive_check = Instant::now();
                if !link.world_alive() {
                    world_gone.get_or_insert_with(Instant::now);
                }
            }
            if stop {
                return Ok("world said stop");
            }
            if QUIT.load(Ordering::SeqCst) {
                return Ok("signal");
            }
            if world_gone.is_some_and(|t| t.elapsed().as_secs_f64() > cfg.safety.world_gone_exit_s)
            {
                return Ok("world gone");
            }
        }
    })();
    let exit = match &outcome {
        Ok(e) => *e,
        Err(_) => "error",
    };
    // final stop: every robot, several times (a lossy link may drop one)
    for k in 0..cfg.safety.stop_repeats {
        for r in robots.iter_mut() {
            let _ = r
                .publisher
                .put(ros2::encode_command(r.spec.command, 0.0, 0.0, now_ns(), ""));
            stats.zero_commands += 1;
        }
        if k + 1 < cfg.safety.stop_repeats {
            std::thread::sleep(Duration::from_millis(20));
        }
    }
    stats.watchdog_trips = robots.iter().map(|r| r.watchdog.trips).sum();
    stats.estop_trips = estop.trips;
    stats.stale_poses = robots.iter().map(|r| r.filter.stale).sum();
    stats.out_of_order_poses = robots.iter().map(|r| r.filter.out_of_order).sum();
    stats.rejected_from_world = link.rejected;
    stats.latency_ms_p50 = swarmseg_core::metrics::percentile(&mut latencies, 0.5);
    stats.latency_ms_p99 = swarmseg_core::metrics::percentile(&mut latencies, 0.99);
    stats.latency_ms_max = latencies.last().copied().unwrap_or(0.0);
    stats.exit = exit.into();
    std::fs::write(&stats_path, serde_json::to_string_pretty(&stats)? + "\n")
        .with_context(|| format!("writing {}", stats_path.display()))?;
    drop(robots);
    // give the last zero commands time to leave before the session closes
    std::thread::sleep(Duration::from_millis(50));
    ros.close()?;
    outcome?;
    Ok(if exit == "world gone" {
        ExitCode::from(3)
    } else {
        ExitCode::SUCCESS
    })
}
