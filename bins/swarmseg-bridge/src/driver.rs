//! The bridge's loop as a type: [`Bridge::open`] attaches to a run and to the robots' ROS 2
//! topics, [`Bridge::run`] repeats [`Bridge::step`] until the world says stop, disappears, or
//! a signal comes, and [`Bridge::shutdown`] stops every robot and writes the counters.
//!
//! One step: take the world's commands (the controllers' double-integrator accelerations),
//! turn each into (v, ω) by the feedback linearization of App. A.1.2 with wheel saturation,
//! pass it through the safety layer (e-stop, watchdog, arena, optional barrier certificate)
//! and publish it on `cmd_vel`; take every pose the robots publish, drop stale, reordered and
//! malformed ones, and report the rest to the world as the robots' states.

use crate::barrier::{BarrierFilter, BarrierParams};
use crate::body::{Differentiator, Tracked};
use crate::config::{BridgeConfig, RobotSpec};
use crate::node::{self, RosNode, RosPublisher, now_ns};
use crate::ros2;
use crate::safety::{Arena, EStop, PoseFilter, PoseVerdict, Watchdog};
use anyhow::{Context, anyhow};
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};
use swarmseg_core::Vec3;
use swarmseg_core::unicycle::UnicycleLimits;
use swarmseg_ipc::bridge::{BridgeLink, FromWorld};
use swarmseg_ipc::wire::{BridgeEntry, BridgeReport};
use swarmseg_runtime::cli::Interrupt;
use zenoh::Wait;
use zenoh::handlers::FifoChannelHandler;
use zenoh::pubsub::Subscriber;
use zenoh::sample::Sample;

static ESTOP: AtomicBool = AtomicBool::new(false);
static ARM: AtomicBool = AtomicBool::new(false);

extern "C" fn on_operator_signal(sig: libc::c_int) {
    match sig {
        libc::SIGUSR1 => ESTOP.store(true, Ordering::SeqCst),
        _ => ARM.store(true, Ordering::SeqCst),
    }
}

/// SIGUSR1 latches the e-stop, SIGUSR2 re-arms it. (SIGINT and SIGTERM are the process's
/// [`Interrupt`].)
pub fn install_operator_signals() {
    for s in [libc::SIGUSR1, libc::SIGUSR2] {
        // SAFETY: the handler only stores to atomics, which is async-signal-safe.
        unsafe {
            libc::signal(s, on_operator_signal as *const () as libc::sighandler_t);
        }
    }
}

/// The operator signals that came since the last call, applied to `estop` (both backends call
/// this once per loop).
pub fn apply_operator_signals(estop: &mut EStop) {
    if ESTOP.swap(false, Ordering::SeqCst) {
        estop.trip();
    }
    if ARM.swap(false, Ordering::SeqCst) {
        estop.arm();
    }
}

/// Why a backend's loop ends this round, if it does: the world said stop, a signal came, or the
/// world has been gone for longer than `gone_exit_s`.
pub fn exit_reason(
    stop: bool,
    quit: &Interrupt,
    world_gone: Option<Instant>,
    gone_exit_s: f64,
) -> Option<Exit> {
    if stop {
        return Some(Exit::WorldSaidStop);
    }
    if quit.is_set() {
        return Some(Exit::Signal);
    }
    let gone_for = world_gone.map(|t| t.elapsed().as_secs_f64());
    if gone_for.is_some_and(|s| s > gone_exit_s) {
        return Some(Exit::WorldGone);
    }
    None
}

/// Why the loop ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Exit {
    WorldSaidStop,
    Signal,
    WorldGone,
    Error,
}

impl Exit {
    pub fn as_str(self) -> &'static str {
        match self {
            Exit::WorldSaidStop => "world said stop",
            Exit::Signal => "signal",
            Exit::WorldGone => "world gone",
            Exit::Error => "error",
        }
    }
}

/// One bridged robot: its topics and the safety state around it.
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

/// `bridge-<name>.json`: the bridge's counters at exit.
#[derive(Debug, Default, serde::Serialize)]
pub struct Stats {
    pub robots: Vec<u32>,
    pub names: Vec<String>,
    pub commands_from_world: u64,
    pub cmd_vel_published: u64,
    pub zero_commands: u64,
    pub saturated_commands: u64,
    pub arena_stops: u64,
    pub barrier_solves: u64,
    pub barrier_corrected: u64,
    pub barrier_failures: u64,
    /// Most simulated neighbours the barrier kept the bridged robots clear of at once.
    pub barrier_neighbours_max: u64,
    pub pose_timeouts: u64,
    pub silent_controller_stops: u64,
    pub non_finite_commands: u64,
    pub foreign_poses: u64,
    pub pose_source_switches: u64,
    pub watchdog_trips: u64,
    pub estop_trips: u64,
    pub poses_received: u64,
    pub reports_to_world: u64,
    pub malformed_payloads: u64,
    pub missing_attachments: u64,
    pub stale_poses: u64,
    pub out_of_order_poses: u64,
    /// Accepted poses whose (v, ω) came from finite differences, not the twist.
    pub differentiated_poses: u64,
    pub rejected_from_world: u64,
    /// Moving robots stopped by the safety layer: (robot, unix ns of the zero command, why).
    pub stops: Vec<(u32, i64, &'static str)>,
    /// World publish → cmd_vel put done, ms.
    pub latency_ms_p50: f64,
    pub latency_ms_p99: f64,
    pub latency_ms_max: f64,
    pub exit: String,
}

/// What a bridge is started with (the `swarmseg-bridge` flags, resolved).
pub struct BridgeSetup {
    pub run: String,
    pub name: String,
    pub cfg: BridgeConfig,
    pub specs: Vec<RobotSpec>,
    /// Default: `<run dir>/bridge-<name>.json`.
    pub stats: Option<PathBuf>,
    pub quit: Interrupt,
}

/// What this round's world commands said.
#[derive(Default)]
struct Round {
    stop: bool,
    /// When the world published the latest command (unix ns).
    sent_ns: Option<i64>,
}

/// The bridge between a run and its ROS 2 robots.
pub struct Bridge {
    cfg: BridgeConfig,
    ids: Vec<u32>,
    ros: RosNode,
    robots: Vec<Robot>,
    estop_sub: Subscriber<FifoChannelHandler<Sample>>,
    link: BridgeLink,
    stats_path: PathBuf,
    stats: Stats,
    quit: Interrupt,
    /// A hair under the wheel limit (see [`Bridge::open`]).
    limits: UnicycleLimits,
    /// The projection distance d of App. A.1.2.
    d: f64,
    arena: Option<Arena>,
    barrier: Option<BarrierFilter>,
    /// This round's point velocity per robot.
    wanted: Vec<Option<Vec3>>,
    estop: EStop,
    latencies: Vec<f64>,
    from_world: Vec<FromWorld>,
    last_tick: u64,
    dt: f64,
    t0: Instant,
    last_alive_check: Instant,
    world_gone: Option<Instant>,
    me: u32,
    watchdog_s: f64,
    pose_timeout: Duration,
    stop_period: Duration,
    accepted: bool,
    last_claim: Instant,
}

impl Bridge {
    /// Open the Zenoh session and the robots' topics, then claim the robots in the run.
    pub fn open(setup: BridgeSetup) -> anyhow::Result<Self> {
        let BridgeSetup {
            run,
            name,
            cfg,
            specs,
            stats,
            quit,
        } = setup;
        let ids: Vec<u32> = specs.iter().map(|s| s.id).collect();
        let mut ros = RosNode::open(&cfg.zenoh)?;
        let watchdog_s = cfg.safety.watchdog_ms * 1e-3;
        let mut robots = Vec::new();
        for s in &specs {
            robots.push(Robot::open(&mut ros, s, &cfg, watchdog_s)?);
        }
        let estop_key = format!("swarmseg/{}/estop", cfg.zenoh.node_name);
        let estop_sub = ros
            .session
            .declare_subscriber(estop_key.clone())
            .wait()
            .map_err(|e| anyhow!("subscriber {estop_key}: {e}"))?;
        let link = BridgeLink::connect(&run, &ids, &name)?;
        let stats_path =
            stats.unwrap_or_else(|| link.info.run_dir.join(format!("bridge-{name}.json")));
        // a hair under the wheel limit, so that the robot recomputing its wheel speeds from
        // (v, ω) never reads a rounding error as an actuator violation
        let mut limits = cfg.limits();
        limits.max_wheel_speed *= 1.0 - 1e-6;
        let arena = match (cfg.safety.arena_min, cfg.safety.arena_max) {
            (Some(min), Some(max)) => Some(Arena { min, max }),
            _ => None,
        };
        let barrier = cfg.safety.barrier.then(|| {
            BarrierFilter::new(BarrierParams {
                gain: cfg.safety.barrier_gain,
                safety_distance: cfg.safety.barrier_safety_distance,
                max_speed: cfg.safety.barrier_max_speed,
                boundary: arena.map(|a| (a.min, a.max)),
                ..BarrierParams::default()
            })
        });
        Ok(Self {
            stats: Stats {
                robots: ids.clone(),
                names: specs.iter().map(|s| s.name.clone()).collect(),
                ..Stats::default()
            },
            wanted: vec![None; specs.len()],
            d: cfg.defaults.projection_distance,
            stop_period: Duration::from_secs_f64(cfg.safety.stop_period_ms * 1e-3),
            pose_timeout: Duration::from_secs_f64(cfg.safety.pose_timeout_ms * 1e-3),
            ids,
            ros,
            robots,
            estop_sub,
            link,
            stats_path,
            quit,
            limits,
            arena,
            barrier,
            estop: EStop::default(),
            latencies: Vec::new(),
            from_world: Vec::new(),
            last_tick: 0,
            dt: 0.02,
            t0: Instant::now(),
            last_alive_check: Instant::now(),
            world_gone: None,
            me: std::process::id(),
            watchdog_s,
            accepted: false,
            last_claim: Instant::now(),
            cfg,
        })
    }

    /// The robot ids this bridge claimed.
    pub fn ids(&self) -> &[u32] {
        &self.ids
    }

    /// Step until the world says stop, the world is gone, or a signal comes.
    pub fn run(&mut self) -> anyhow::Result<Exit> {
        loop {
            if let Some(exit) = self.step()? {
                return Ok(exit);
            }
        }
    }

    /// One round; `Some` when the bridge should end.
    pub fn step(&mut self) -> anyhow::Result<Option<Exit>> {
        let round = self.take_commands()?;
        self.check_claim()?;
        self.operator_commands();
        self.plan_velocities();
        self.apply_barrier();
        self.command_robots(round.sent_ns)?;
        // after the commands, so that in lockstep a report tagged k was received after
        // command k went out
        self.report_poses()?;
        self.check_world();
        Ok(self.exit(round.stop))
    }

    fn secs(&self) -> f64 {
        self.t0.elapsed().as_secs_f64()
    }

    /// 1. The world's commands (only the entries this bridge owns).
    fn take_commands(&mut self) -> anyhow::Result<Round> {
        self.link
            .poll(Duration::from_millis(2), &mut self.from_world)?;
        let mut round = Round::default();
        let mut msgs = std::mem::take(&mut self.from_world);
        for m in msgs.drain(..) {
            match m {
                FromWorld::Stop { .. } => round.stop = true,
                FromWorld::Command { tick, command } => {
                    self.stats.commands_from_world += 1;
                    self.last_tick = tick;
                    self.dt = command.dt;
                    round.sent_ns = Some(command.sent_unix_ns);
                    self.set_obstacles(&command.neighbours);
                    for e in command.robots {
                        self.take_entry(e);
                    }
                }
            }
        }
        self.from_world = msgs;
        Ok(round)
    }

    /// The simulated robots around the bridged ones become the barrier's obstacles.
    fn set_obstacles(&mut self, neighbours: &[[f64; 4]]) {
        if let Some(bf) = self.barrier.as_mut()
            && self.cfg.safety.barrier_neighbours
        {
            let obs: Vec<([f64; 2], [f64; 2])> = neighbours
                .iter()
                .map(|o| ([o[0], o[1]], [o[2], o[3]]))
                .collect();
            self.stats.barrier_neighbours_max =
                self.stats.barrier_neighbours_max.max(obs.len() as u64);
            bf.set_obstacles(&obs);
        }
    }

    fn take_entry(&mut self, e: BridgeEntry) {
        if e.owner != self.me {
            return; // another bridge's robot
        }
        self.accepted = true;
        let now = self.secs();
        if let Some(r) = self.robots.iter_mut().find(|r| r.spec.id == e.robot) {
            // a controller that stopped answering is as silent as the world
            if e.action_age_s <= self.watchdog_s {
                r.watchdog.feed(now);
            } else {
                r.controller_silent = true;
            }
            r.pending = Some(e);
        }
    }

    /// Until the world sends our robots' commands, repeat the claim; give up after
    /// `safety.claim_wait_s`.
    fn check_claim(&mut self) -> anyhow::Result<()> {
        if self.accepted {
            return Ok(());
        }
        if self.secs() > self.cfg.safety.claim_wait_s {
            anyhow::bail!(
                "the world did not accept the claim of robots {:?} within \
                 safety.claim_wait_s = {} s (another bridge owns one of them?)",
                self.ids,
                self.cfg.safety.claim_wait_s
            );
        }
        if self.last_claim.elapsed() > Duration::from_millis(500) {
            self.link.reclaim()?;
            self.last_claim = Instant::now();
        }
        Ok(())
    }

    /// 2. Operator commands: the signals, and the Zenoh key `swarmseg/<node>/estop`.
    fn operator_commands(&mut self) {
        apply_operator_signals(&mut self.estop);
        while let Ok(Some(s)) = self.estop_sub.try_recv() {
            match &*String::from_utf8_lossy(&s.payload().to_bytes()) {
                "stop" => self.estop.trip(),
                "arm" => self.estop.arm(),
                _ => self.stats.malformed_payloads += 1,
            }
        }
    }

    /// 3a. Each command → the point velocity it asks for (u·dt on the measured velocity).
    fn plan_velocities(&mut self) {
        for (k, r) in self.robots.iter().enumerate() {
            self.wanted[k] = r
                .pending
                .as_ref()
                .and_then(|e| r.tracked.desired(&Vec3::from(e.accel), self.dt, self.d));
        }
    }

    /// 3b. Optionally the barrier certificate over all bridged robots; robots without a new
    /// command keep their current point velocity as nominal. No certificate: nobody moves.
    fn apply_barrier(&mut self) {
        let Some(bf) = self.barrier.as_mut() else {
            return;
        };
        if !self.wanted.iter().any(Option::is_some) {
            return;
        }
        let d = self.d;
        let idx: Vec<usize> = (0..self.robots.len())
            .filter(|&k| self.robots[k].tracked.state.is_some())
            .collect();
        let point = |k: usize| self.robots[k].tracked.point(d).expect("has a state");
        let points: Vec<[f64; 2]> = idx.iter().map(|&k| [point(k).0.x, point(k).0.y]).collect();
        let nominal: Vec<[f64; 2]> = idx
            .iter()
            .map(|&k| {
                let w = self.wanted[k].unwrap_or_else(|| point(k).1);
                [w.x, w.y]
            })
            .collect();
        self.stats.barrier_solves += 1;
        match bf.filter(&points, &nominal) {
            Ok(safe) => {
                for (j, &k) in idx.iter().enumerate() {
                    if let Some(w) = self.wanted[k].as_mut() {
                        if (safe[j][0] - w.x).hypot(safe[j][1] - w.y) > 1e-9 {
                            self.stats.barrier_corrected += 1;
                        }
                        *w = Vec3::new(safe[j][0], safe[j][1], 0.0);
                    }
                }
            }
            Err(e) => {
                self.stats.barrier_failures += 1;
                tracing::warn!("barrier certificate failed ({e}): stopping the robots");
                for w in self.wanted.iter_mut().flatten() {
                    *w = Vec3::zeros();
                }
            }
        }
    }

    /// 3c. (v, ω) through the safety layer to each robot's `cmd_vel`, or a zero command to a
    /// robot the safety layer holds.
    fn command_robots(&mut self, sent_ns: Option<i64>) -> anyhow::Result<()> {
        let now = self.secs();
        for k in 0..self.robots.len() {
            self.command_robot(k, now, sent_ns)?;
        }
        Ok(())
    }

    fn command_robot(&mut self, k: usize, now: f64, sent_ns: Option<i64>) -> anyhow::Result<()> {
        let r = &mut self.robots[k];
        // never steer on a pose that stopped coming
        let pose_fresh = r
            .last_pose
            .is_some_and(|t| t.elapsed() <= self.pose_timeout);
        if !pose_fresh && r.pose_was_fresh {
            self.stats.pose_timeouts += 1;
        }
        r.pose_was_fresh = pose_fresh;
        let silent = std::mem::take(&mut r.controller_silent);
        if silent {
            self.stats.silent_controller_stops += 1;
        }
        let allowed = !self.estop.latched() && r.watchdog.ok(now) && pose_fresh && !silent;
        if r.pending.take().is_some() && allowed {
            let (v, w) = self.safe_command(k);
            let r = &mut self.robots[k];
            let stamp = sent_ns.unwrap_or_else(now_ns);
            r.publisher.put(ros2::encode_command(
                r.spec.command,
                v,
                w,
                stamp,
                &self.cfg.defaults.frame_id,
            ))?;
            self.stats.cmd_vel_published += 1;
            r.moving = v != 0.0 || w != 0.0;
            if let Some(s) = sent_ns {
                self.latencies.push((now_ns() - s) as f64 * 1e-6);
            }
            return Ok(());
        }
        if allowed || !(r.moving || r.last_zero.is_none_or(|t| t.elapsed() >= self.stop_period)) {
            return Ok(());
        }
        if r.moving && self.stats.stops.len() < 1000 {
            // why a moving robot was stopped, and when (the tests read this)
            let why = if self.estop.latched() {
                "estop"
            } else if silent {
                "controller"
            } else if !pose_fresh {
                "pose"
            } else {
                "watchdog"
            };
            self.stats.stops.push((r.spec.id, now_ns(), why));
        }
        r.publisher
            .put(ros2::encode_command(r.spec.command, 0.0, 0.0, now_ns(), ""))?;
        self.stats.zero_commands += 1;
        r.last_zero = Some(Instant::now());
        r.moving = false;
        Ok(())
    }

    /// Robot `k`'s (v, ω) for its wanted point velocity: wheel-saturated, zero where the arena
    /// forbids the motion, never non-finite.
    fn safe_command(&mut self, k: usize) -> (f64, f64) {
        let r = &self.robots[k];
        let d = self.d;
        let (mut v, mut w, scale) = match self.wanted[k] {
            Some(want) => r.tracked.command_for(&want, d, &self.limits),
            None => (0.0, 0.0, 1.0), // no pose yet: nothing to steer
        };
        if scale < 1.0 {
            self.stats.saturated_commands += 1;
        }
        if let (Some(ar), Some(s)) = (self.arena, r.tracked.state) {
            let (p, _) = s.projection(d);
            // the point's velocity under (v, ω), eq. (A.8)
            let (st, ct) = s.theta.sin_cos();
            let pv = [v * ct - d * w * st, v * st + d * w * ct];
            if !ar.allows([p.x, p.y], pv) {
                v = 0.0;
                w = 0.0;
                self.stats.arena_stops += 1;
            }
        }
        if !(v.is_finite() && w.is_finite()) {
            v = 0.0; // belt and braces: nothing non-finite reaches a motor
            w = 0.0;
            self.stats.non_finite_commands += 1;
        }
        (v, w)
    }

    /// 4. The robots' poses → the world.
    fn report_poses(&mut self) -> anyhow::Result<()> {
        let now_wall = now_ns();
        for k in 0..self.robots.len() {
            while let Ok(Some(s)) = self.robots[k].poses.try_recv() {
                self.take_pose(k, &s, now_wall)?;
            }
        }
        Ok(())
    }

    /// One pose sample of robot `k`: decoded, from the robot's one publisher, fresh and in
    /// order, or dropped and counted.
    fn take_pose(&mut self, k: usize, s: &Sample, now_wall: i64) -> anyhow::Result<()> {
        let r = &mut self.robots[k];
        self.stats.poses_received += 1;
        let (payload, att) = node::split_sample(s);
        if att.is_none() {
            self.stats.missing_attachments += 1;
        }
        let m = match ros2::decode_measured(r.spec.feedback, &payload) {
            Ok(m) => m,
            Err(e) => {
                self.stats.malformed_payloads += 1;
                tracing::debug!("{}: malformed pose: {e}", r.spec.name);
                return Ok(());
            }
        };
        // one publisher per robot: lock onto the first, switch only when it has been silent
        // for the pose timeout (a restarted driver has a new GID)
        if let Some(a) = att {
            match r.source {
                Some(g) if g == a.gid => {}
                Some(_)
                    if r.last_pose
                        .is_some_and(|t| t.elapsed() <= self.pose_timeout) =>
                {
                    self.stats.foreign_poses += 1;
                    return Ok(());
                }
                prev => {
                    if prev.is_some() {
                        self.stats.pose_source_switches += 1;
                        r.filter.restart();
                        r.tracked.restart();
                    }
                    r.source = Some(a.gid);
                }
            }
        }
        let verdict = r.filter.check(
            att.map(|a| a.seq),
            att.map(|a| a.stamp_ns),
            m.stamp_ns,
            now_wall,
        );
        if verdict != PoseVerdict::Accept {
            return Ok(());
        }
        r.tracked.update(m);
        r.last_pose = Some(Instant::now());
        let (p, v) = r.tracked.point(self.d).expect("just updated");
        r.report_seq += 1;
        self.link.report(
            r.spec.id,
            self.last_tick,
            &BridgeReport {
                bridge_pid: self.me,
                seq: r.report_seq,
                stamp_ns: m.stamp_ns,
                position: p.into(),
                velocity: v.into(),
                heading: m.theta,
            },
        )?;
        self.stats.reports_to_world += 1;
        Ok(())
    }

    /// 5. The world's health, every 50 ms.
    fn check_world(&mut self) {
        if self.last_alive_check.elapsed() > Duration::from_millis(50) {
            self.last_alive_check = Instant::now();
            if !self.link.world_alive() {
                self.world_gone.get_or_insert_with(Instant::now);
            }
        }
    }

    fn exit(&self, stop: bool) -> Option<Exit> {
        exit_reason(
            stop,
            &self.quit,
            self.world_gone,
            self.cfg.safety.world_gone_exit_s,
        )
    }

    /// Stop every robot (several times: a lossy link may drop one), write the counters,
    /// close the session. Every way out of [`Bridge::run`] comes through here.
    pub fn shutdown(mut self, exit: Exit) -> anyhow::Result<()> {
        for k in 0..self.cfg.safety.stop_repeats {
            for r in self.robots.iter_mut() {
                let _ =
                    r.publisher
                        .put(ros2::encode_command(r.spec.command, 0.0, 0.0, now_ns(), ""));
                self.stats.zero_commands += 1;
            }
            if k + 1 < self.cfg.safety.stop_repeats {
                std::thread::sleep(Duration::from_millis(20));
            }
        }
        self.finish_stats(exit);
        std::fs::write(
            &self.stats_path,
            serde_json::to_string_pretty(&self.stats)? + "\n",
        )
        .with_context(|| format!("writing {}", self.stats_path.display()))?;
        drop(self.robots);
        // give the last zero commands time to leave before the session closes
        std::thread::sleep(Duration::from_millis(50));
        self.ros.close()
    }

    fn finish_stats(&mut self, exit: Exit) {
        let s = &mut self.stats;
        s.watchdog_trips = self.robots.iter().map(|r| r.watchdog.trips).sum();
        s.estop_trips = self.estop.trips;
        s.stale_poses = self.robots.iter().map(|r| r.filter.stale).sum();
        s.out_of_order_poses = self.robots.iter().map(|r| r.filter.out_of_order).sum();
        s.differentiated_poses = self.robots.iter().map(|r| r.tracked.differentiated).sum();
        s.rejected_from_world = self.link.rejected;
        s.latency_ms_p50 = swarmseg_core::metrics::percentile(&mut self.latencies, 0.5);
        s.latency_ms_p99 = swarmseg_core::metrics::percentile(&mut self.latencies, 0.99);
        s.latency_ms_max = self.latencies.last().copied().unwrap_or(0.0);
        s.exit = exit.as_str().into();
    }
}

impl Robot {
    fn open(
        ros: &mut RosNode,
        s: &RobotSpec,
        cfg: &BridgeConfig,
        watchdog_s: f64,
    ) -> anyhow::Result<Self> {
        Ok(Self {
            publisher: ros.publisher(&s.cmd_topic, s.command)?,
            poses: ros.subscriber(&s.pose_topic, s.feedback)?,
            spec: s.clone(),
            tracked: Tracked::new(
                s.velocity_source,
                Differentiator::new(
                    cfg.defaults.velocity_filter_ms * 1e-3,
                    cfg.safety.pose_timeout_ms * 1e-3,
                ),
            ),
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
        })
    }
}
