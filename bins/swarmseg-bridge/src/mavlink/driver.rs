//! The MAVLink bridge's loop, the twin of [`crate::driver::Bridge`]: [`MavBridge::open`] binds
//! the UDP socket and runs the start-up ([`Fleet::start`]) before it claims the robots,
//! [`MavBridge::run`] repeats [`MavBridge::step`], [`MavBridge::shutdown`] sends every vehicle
//! zero-velocity set-points and writes the counters.
//!
//! One step: take the world's commands (double-integrator accelerations u, world frame), turn
//! each into a SET_POSITION_TARGET_LOCAL_NED (velocity `v + u·dt` or acceleration `u`, norm
//! limited, NED) through the same safety layer as the ROS 2 backend (e-stop, command watchdog,
//! silent-controller stop, pose timeout, arena) plus the vehicle's HEARTBEAT timeout and its
//! mode/arming; take every position the vehicles sent and report the accepted ones.

use super::config::{Setpoint, VehicleSpec};
use super::fleet::{Fleet, FleetStats};
use super::frame::{self, Target};
use crate::config::BridgeConfig;
use crate::driver::{Exit, exit_reason};
use crate::node::now_ns;
use crate::safety::{EStop, Watchdog};
use anyhow::Context;
use std::path::PathBuf;
use std::time::{Duration, Instant};
use swarmseg_core::Vec3;
use swarmseg_ipc::bridge::{BridgeLink, FromWorld};
use swarmseg_ipc::wire::{BridgeEntry, BridgeReport};
use swarmseg_runtime::cli::Interrupt;

/// `bridge-<name>.json` of a MAVLink bridge.
#[derive(Debug, Default, serde::Serialize)]
pub struct Stats {
    pub backend: &'static str,
    pub robots: Vec<u32>,
    pub names: Vec<String>,
    pub system_ids: Vec<u8>,
    pub commands_from_world: u64,
    pub setpoints_sent: u64,
    /// Zero-velocity (hold) set-points: stops, and the final stop.
    pub zero_commands: u64,
    /// Set-points whose norm was cut to `mavlink.max_speed` / `max_accel`.
    pub saturated_commands: u64,
    /// Largest norm of a velocity set-point sent (m/s), or of an acceleration one (m/s²).
    pub max_setpoint_norm: f64,
    pub arena_stops: u64,
    pub pose_timeouts: u64,
    pub silent_controller_stops: u64,
    pub non_finite_commands: u64,
    pub watchdog_trips: u64,
    pub estop_trips: u64,
    /// A vehicle's HEARTBEAT went silent past `mavlink.heartbeat_timeout_ms` (counted once per loss).
    pub heartbeat_losses: u64,
    /// A vehicle left the mode or disarmed during the run (counted once per change).
    pub disengaged: u64,
    pub reports_to_world: u64,
    pub malformed_datagrams: u64,
    pub undecodable_frames: u64,
    pub rejected_from_world: u64,
    pub mavlink: FleetStats,
    /// Moving vehicles stopped by the safety layer: (robot, unix ns of the hold, why).
    pub stops: Vec<(u32, i64, &'static str)>,
    /// World publish → set-point sent, ms.
    pub latency_ms_p50: f64,
    pub latency_ms_p99: f64,
    pub latency_ms_max: f64,
    pub exit: String,
}

/// What a MAVLink bridge is started with.
pub struct MavSetup {
    pub run: String,
    pub name: String,
    pub cfg: BridgeConfig,
    pub vehicles: Vec<VehicleSpec>,
    pub stats: Option<PathBuf>,
    pub quit: Interrupt,
}

/// The safety state of one bridged vehicle.
#[derive(Default)]
struct Guard {
    watchdog: Option<Watchdog>,
    pending: Option<BridgeEntry>,
    report_seq: u64,
    last_zero: Option<Instant>,
    moving: bool,
    pose_was_fresh: bool,
    was_alive: bool,
    was_engaged: bool,
    controller_silent: bool,
}

pub struct MavBridge {
    cfg: BridgeConfig,
    ids: Vec<u32>,
    fleet: Fleet,
    guards: Vec<Guard>,
    link: BridgeLink,
    stats_path: PathBuf,
    stats: Stats,
    quit: Interrupt,
    estop: EStop,
    latencies: Vec<f64>,
    from_world: Vec<FromWorld>,
    poses: Vec<usize>,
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
    /// The arena box in the world frame (x, y from `safety`, z from `mavlink.arena_z`).
    arena: Option<([f64; 3], [f64; 3])>,
}

impl MavBridge {
    /// Bind the socket, bring every vehicle up (heartbeat, position, mode, arming), then claim
    /// the robots in the run.
    pub fn open(setup: MavSetup) -> anyhow::Result<Self> {
        let MavSetup {
            run,
            name,
            cfg,
            vehicles,
            stats,
            quit,
        } = setup;
        let ids: Vec<u32> = vehicles.iter().map(|v| v.id).collect();
        let pose_timeout = Duration::from_secs_f64(cfg.safety.pose_timeout_ms * 1e-3);
        let mut fleet = Fleet::open(&cfg.mavlink, &vehicles, pose_timeout)?;
        fleet.start(&quit)?;
        let link = BridgeLink::connect(&run, &ids, &name)?;
        let stats_path =
            stats.unwrap_or_else(|| link.info.run_dir.join(format!("bridge-{name}.json")));
        let xy = cfg.safety.arena_min.zip(cfg.safety.arena_max);
        let arena = match (xy, cfg.mavlink.arena_z) {
            (None, None) => None,
            (xy, z) => {
                let ((lx, ly), (hx, hy)) = xy.map_or(
                    (
                        (f64::NEG_INFINITY, f64::NEG_INFINITY),
                        (f64::INFINITY, f64::INFINITY),
                    ),
                    |(lo, hi)| ((lo[0], lo[1]), (hi[0], hi[1])),
                );
                let (lz, hz) = z.map_or((f64::NEG_INFINITY, f64::INFINITY), |[a, b]| (a, b));
                Some(([lx, ly, lz], [hx, hy, hz]))
            }
        };
        let watchdog_s = cfg.safety.watchdog_ms * 1e-3;
        Ok(Self {
            stats: Stats {
                backend: "mavlink",
                robots: ids.clone(),
                names: vehicles.iter().map(|v| v.name.clone()).collect(),
                system_ids: vehicles.iter().map(|v| v.system_id).collect(),
                ..Stats::default()
            },
            guards: vehicles
                .iter()
                .map(|_| Guard {
                    watchdog: Some(Watchdog::new(watchdog_s)),
                    was_alive: true,
                    was_engaged: true,
                    ..Guard::default()
                })
                .collect(),
            stop_period: Duration::from_secs_f64(cfg.safety.stop_period_ms * 1e-3),
            pose_timeout,
            ids,
            fleet,
            link,
            stats_path,
            quit,
            estop: EStop::default(),
            latencies: Vec::new(),
            from_world: Vec::new(),
            poses: Vec::new(),
            last_tick: 0,
            dt: 0.02,
            t0: Instant::now(),
            last_alive_check: Instant::now(),
            world_gone: None,
            me: std::process::id(),
            watchdog_s,
            accepted: false,
            last_claim: Instant::now(),
            arena,
            cfg,
        })
    }

    /// The UDP address the bridge listens on (a port of 0 in the file is resolved here).
    pub fn local_addr(&self) -> std::io::Result<std::net::SocketAddr> {
        self.fleet.link.local_addr()
    }

    pub fn run(&mut self) -> anyhow::Result<Exit> {
        loop {
            if let Some(exit) = self.step()? {
                return Ok(exit);
            }
        }
    }

    pub fn step(&mut self) -> anyhow::Result<Option<Exit>> {
        let stop = self.take_commands()?;
        self.check_claim()?;
        crate::driver::apply_operator_signals(&mut self.estop);
        let sent_ns = stop.1;
        for k in 0..self.fleet.vehicles.len() {
            self.command(k, sent_ns)?;
        }
        // after the commands, so that in lockstep a report tagged k was received after
        // command k went out
        let mut poses = std::mem::take(&mut self.poses);
        self.fleet.pump(&mut poses)?;
        for k in poses.drain(..) {
            self.report(k)?;
        }
        self.poses = poses;
        self.fleet.heartbeat()?;
        if self.last_alive_check.elapsed() > Duration::from_millis(50) {
            self.last_alive_check = Instant::now();
            if !self.link.world_alive() {
                self.world_gone.get_or_insert_with(Instant::now);
            }
        }
        Ok(self.exit(stop.0))
    }

    /// The world's commands: (stop?, when the latest was published).
    fn take_commands(&mut self) -> anyhow::Result<(bool, Option<i64>)> {
        self.link
            .poll(Duration::from_millis(2), &mut self.from_world)?;
        let (mut stop, mut sent) = (false, None);
        let now = self.t0.elapsed().as_secs_f64();
        let mut msgs = std::mem::take(&mut self.from_world);
        for m in msgs.drain(..) {
            match m {
                FromWorld::Stop { .. } => stop = true,
                FromWorld::Command { tick, command } => {
                    self.stats.commands_from_world += 1;
                    self.last_tick = tick;
                    self.dt = command.dt;
                    sent = Some(command.sent_unix_ns);
                    for e in command.robots {
                        if e.owner != self.me {
                            continue; // another bridge's robot
                        }
                        self.accepted = true;
                        let Some(k) = self.ids.iter().position(|&i| i == e.robot) else {
                            continue;
                        };
                        let g = &mut self.guards[k];
                        if e.action_age_s <= self.watchdog_s {
                            g.watchdog.as_mut().expect("set in open").feed(now);
                        } else {
                            g.controller_silent = true;
                        }
                        g.pending = Some(e);
                    }
                }
            }
        }
        self.from_world = msgs;
        Ok((stop, sent))
    }

    fn check_claim(&mut self) -> anyhow::Result<()> {
        if self.accepted {
            return Ok(());
        }
        if self.t0.elapsed().as_secs_f64() > self.cfg.safety.claim_wait_s {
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

    /// Vehicle k's set-point this round, or a hold when the safety layer stops it.
    fn command(&mut self, k: usize, sent_ns: Option<i64>) -> anyhow::Result<()> {
        let now = self.t0.elapsed().as_secs_f64();
        let alive = self.fleet.alive(k);
        let engaged = self.fleet.engaged(k);
        let v = &self.fleet.vehicles[k];
        let state = v.state;
        let pose_fresh = v
            .last_pose
            .is_some_and(|t| t.elapsed() <= self.pose_timeout);
        let g = &mut self.guards[k];
        if !pose_fresh && g.pose_was_fresh {
            self.stats.pose_timeouts += 1;
        }
        g.pose_was_fresh = pose_fresh;
        if !alive && g.was_alive {
            self.stats.heartbeat_losses += 1;
            tracing::warn!("{}: HEARTBEAT lost", v.spec.name);
        }
        g.was_alive = alive;
        if !engaged && g.was_engaged {
            self.stats.disengaged += 1;
            tracing::warn!(
                "{}: left the mode or disarmed (custom mode {}, armed {})",
                v.spec.name,
                v.custom_mode,
                v.armed
            );
        }
        g.was_engaged = engaged;
        let silent = std::mem::take(&mut g.controller_silent);
        if silent {
            self.stats.silent_controller_stops += 1;
        }
        let watchdog_ok = g.watchdog.as_mut().expect("set in open").ok(now);
        let allowed =
            !self.estop.latched() && watchdog_ok && pose_fresh && !silent && alive && engaged;
        if let (Some(e), true, Some(s)) = (g.pending.take(), allowed, state) {
            let target = self.target(&e, &s.position, &s.velocity);
            if self.fleet.send_target(k, &target)? {
                self.stats.setpoints_sent += 1;
            }
            let g = &mut self.guards[k];
            g.moving = target.ned != [0.0; 3];
            if let Some(s) = sent_ns {
                self.latencies.push((now_ns() - s) as f64 * 1e-6);
            }
            return Ok(());
        }
        let g = &mut self.guards[k];
        if allowed || !(g.moving || g.last_zero.is_none_or(|t| t.elapsed() >= self.stop_period)) {
            return Ok(());
        }
        if g.moving && self.stats.stops.len() < 1000 {
            let why = if self.estop.latched() {
                "estop"
            } else if silent {
                "controller"
            } else if !pose_fresh {
                "pose"
            } else if !alive {
                "heartbeat"
            } else if !engaged {
                "mode"
            } else {
                "watchdog"
            };
            self.stats
                .stops
                .push((self.fleet.vehicles[k].spec.id, now_ns(), why));
        }
        self.fleet.send_target(k, &Target::hold())?;
        self.stats.zero_commands += 1;
        g.last_zero = Some(Instant::now());
        g.moving = false;
        Ok(())
    }

    /// The set-point for the world's entry `e` of a vehicle at `p` moving at `v` (world frame):
    /// limited, held where the arena forbids the motion, never non-finite.
    fn target(&mut self, e: &BridgeEntry, p: &Vec3, v: &Vec3) -> Target {
        let m = &self.cfg.mavlink;
        let u = Vec3::from(e.accel);
        let (t, cut) = frame::setpoint(m.setpoint, &u, v, self.dt, m.max_speed, m.max_accel);
        if cut {
            self.stats.saturated_commands += 1;
        }
        if !t.ned.iter().all(|x| x.is_finite()) {
            self.stats.non_finite_commands += 1;
            return Target::hold();
        }
        if let Some((lo, hi)) = self.arena {
            // the world velocity this set-point leads to over the next tick
            let w = match m.setpoint {
                Setpoint::Velocity => frame::ned_to_world(t.ned),
                Setpoint::Acceleration => v + frame::ned_to_world(t.ned) * self.dt,
            };
            if !frame::box_allows(p, &w, lo, hi) {
                self.stats.arena_stops += 1;
                return Target::hold();
            }
        }
        let n = t.ned.iter().map(|x| x * x).sum::<f64>().sqrt();
        self.stats.max_setpoint_norm = self.stats.max_setpoint_norm.max(n);
        t
    }

    /// Vehicle k's latest accepted state → the world.
    fn report(&mut self, k: usize) -> anyhow::Result<()> {
        let v = &self.fleet.vehicles[k];
        let Some(m) = v.state else {
            return Ok(());
        };
        let g = &mut self.guards[k];
        g.report_seq += 1;
        self.link.report(
            v.spec.id,
            self.last_tick,
            &BridgeReport {
                bridge_pid: self.me,
                seq: g.report_seq,
                stamp_ns: m.stamp_ns,
                position: m.position.into(),
                velocity: m.velocity.into(),
                heading: m.heading,
            },
        )?;
        self.stats.reports_to_world += 1;
        Ok(())
    }

    fn exit(&self, stop: bool) -> Option<Exit> {
        exit_reason(
            stop,
            &self.quit,
            self.world_gone,
            self.cfg.safety.world_gone_exit_s,
        )
    }

    /// Hold set-points to every vehicle (`stop_repeats` times, 20 ms apart), then the
    /// counters. The vehicles stay armed and in their mode, hovering: landing is the
    /// operator's (or the autopilot's own failsafe once the set-points stop).
    pub fn shutdown(mut self, exit: Exit) -> anyhow::Result<()> {
        for r in 0..self.cfg.safety.stop_repeats {
            for k in 0..self.fleet.vehicles.len() {
                if self.fleet.send_target(k, &Target::hold()).unwrap_or(false) {
                    self.stats.zero_commands += 1;
                }
            }
            if r + 1 < self.cfg.safety.stop_repeats {
                std::thread::sleep(Duration::from_millis(20));
            }
        }
        let s = &mut self.stats;
        s.watchdog_trips = self
            .guards
            .iter()
            .filter_map(|g| g.watchdog.map(|w| w.trips))
            .sum();
        s.estop_trips = self.estop.trips;
        s.rejected_from_world = self.link.rejected;
        s.malformed_datagrams = self.fleet.link.malformed;
        s.undecodable_frames = self.fleet.link.undecodable;
        s.mavlink = self.fleet.stats.clone();
        s.latency_ms_p50 = swarmseg_core::metrics::percentile(&mut self.latencies, 0.5);
        s.latency_ms_p99 = swarmseg_core::metrics::percentile(&mut self.latencies, 0.99);
        s.latency_ms_max = self.latencies.last().copied().unwrap_or(0.0);
        s.exit = exit.as_str().into();
        std::fs::write(
            &self.stats_path,
            serde_json::to_string_pretty(&self.stats)? + "\n",
        )
        .with_context(|| format!("writing {}", self.stats_path.display()))
    }
}
