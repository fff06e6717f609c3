//! The vehicles on the MAVLink side: what each last said (HEARTBEAT, COMMAND_ACK, position),
//! the start-up sequence (first HEARTBEAT and position of every vehicle, then the mode, then
//! arming, each confirmed by the vehicle's own HEARTBEAT within a timeout) and the messages the
//! bridge sends (HEARTBEAT, COMMAND_LONG, SET_POSITION_TARGET_LOCAL_NED).

use super::config::{Feedback, MavlinkFile, VehicleSpec};
use super::frame::{self, Target};
use super::link::{Link, Received};
use crate::safety::{PoseFilter, PoseVerdict};
use ::mavlink::dialects::common::{
    COMMAND_LONG_DATA, HEARTBEAT_DATA, MavAutopilot, MavCmd, MavFrame, MavMessage, MavModeFlag,
    MavResult, MavState, MavType, PositionTargetTypemask, SET_POSITION_TARGET_LOCAL_NED_DATA,
};
use std::net::SocketAddr;
use std::time::{Duration, Instant};
use swarmseg_core::Vec3;
use swarmseg_runtime::cli::Interrupt;

/// A measured state of a vehicle, in the world's frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Measured {
    pub position: Vec3,
    pub velocity: Vec3,
    /// World heading (rad), NaN until an ATTITUDE or ODOMETRY gave one.
    pub heading: f64,
    /// The vehicle's clock (time since boot), ns.
    pub stamp_ns: i64,
}

/// What the bridge knows of one vehicle.
pub struct Vehicle {
    pub spec: VehicleSpec,
    /// Where its packets come from (the bridge answers there).
    pub addr: Option<SocketAddr>,
    pub last_heartbeat: Option<Instant>,
    pub custom_mode: u32,
    pub armed: bool,
    pub heartbeats: u64,
    /// The latest COMMAND_ACK: (command id, result).
    pub last_ack: Option<(u32, MavResult)>,
    pub state: Option<Measured>,
    pub last_pose: Option<Instant>,
    pub filter: PoseFilter,
    /// The yaw of the latest ATTITUDE (NED, rad).
    yaw: Option<f64>,
    /// Did the bridge send it an arm command (then it disarms it if the start-up fails)?
    pub armed_by_us: bool,
}

impl Vehicle {
    fn label(&self) -> String {
        format!(
            "vehicle {} (system {}, robot {})",
            self.spec.name, self.spec.system_id, self.spec.id
        )
    }

    fn ack_text(&self, cmd: MavCmd) -> String {
        match self.last_ack {
            Some((c, r)) if c == cmd as u32 => format!("{r:?}"),
            _ => "none".into(),
        }
    }
}

/// Counters of the MAVLink side (in `bridge-<name>.json`).
#[derive(Debug, Default, Clone, serde::Serialize)]
pub struct FleetStats {
    pub heartbeats_received: u64,
    pub heartbeats_sent: u64,
    pub positions_received: u64,
    pub out_of_order_poses: u64,
    pub non_finite_poses: u64,
    /// Frames from a system id that is not one of the bridged vehicles.
    pub unknown_systems: u64,
    /// Frames from another component of a bridged vehicle's system (camera, companion).
    pub other_components: u64,
    /// ODOMETRY in a frame the bridge does not convert (it takes MAV_FRAME_LOCAL_NED poses
    /// with LOCAL_NED or BODY_FRD velocities).
    pub odometry_frames_refused: u64,
    pub commands_sent: u64,
    /// Seconds of the start-up phases.
    pub connect_s: f64,
    pub mode_s: f64,
    pub arm_s: f64,
}

pub struct Fleet {
    pub link: Link,
    pub vehicles: Vec<Vehicle>,
    pub cfg: MavlinkFile,
    pub stats: FleetStats,
    last_heartbeat_out: Option<Instant>,
    rx: Vec<Received>,
    t0: Instant,
    /// `safety.pose_timeout_ms`: after a gap this long a vehicle's pose order starts afresh.
    pose_timeout: Duration,
}

impl Fleet {
    pub fn open(
        cfg: &MavlinkFile,
        specs: &[VehicleSpec],
        pose_timeout: Duration,
    ) -> anyhow::Result<Self> {
        let link = Link::bind(&cfg.listen, cfg.system_id, cfg.component_id)?;
        Ok(Self {
            link,
            vehicles: specs
                .iter()
                .map(|s| Vehicle {
                    spec: s.clone(),
                    addr: None,
                    last_heartbeat: None,
                    custom_mode: 0,
                    armed: false,
                    heartbeats: 0,
                    last_ack: None,
                    state: None,
                    last_pose: None,
                    // the vehicle's boot clock, not ours: no age check, order only
                    filter: PoseFilter::new(0.0),
                    yaw: None,
                    armed_by_us: false,
                })
                .collect(),
            cfg: cfg.clone(),
            stats: FleetStats::default(),
            last_heartbeat_out: None,
            rx: Vec::new(),
            t0: Instant::now(),
            pose_timeout,
        })
    }

    /// Take every waiting frame; the indices of vehicles with a new accepted pose go to `poses`.
    pub fn pump(&mut self, poses: &mut Vec<usize>) -> anyhow::Result<()> {
        let mut rx = std::mem::take(&mut self.rx);
        self.link.recv(&mut rx)?;
        for r in rx.drain(..) {
            if let Some(k) = self.take(r) {
                poses.push(k);
            }
        }
        self.rx = rx;
        Ok(())
    }

    /// One frame; `Some(k)` when it was an accepted pose of vehicle k.
    fn take(&mut self, r: Received) -> Option<usize> {
        let Some(k) = self
            .vehicles
            .iter()
            .position(|v| u32::from(v.spec.system_id) == r.header.system_id)
        else {
            self.stats.unknown_systems += 1;
            return None;
        };
        let feedback = self.cfg.feedback;
        let v = &mut self.vehicles[k];
        if r.header.component_id != v.spec.component_id {
            self.stats.other_components += 1;
            return None;
        }
        v.addr = Some(r.from);
        let now = Instant::now();
        let m = match r.msg {
            MavMessage::HEARTBEAT(h) => {
                v.last_heartbeat = Some(now);
                v.custom_mode = h.custom_mode;
                v.armed = h
                    .base_mode
                    .contains(MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED);
                v.heartbeats += 1;
                self.stats.heartbeats_received += 1;
                return None;
            }
            MavMessage::COMMAND_ACK(a) => {
                v.last_ack = Some((a.command as u32, a.result));
                return None;
            }
            MavMessage::ATTITUDE(a) => {
                v.yaw = Some(f64::from(a.yaw));
                return None;
            }
            MavMessage::LOCAL_POSITION_NED(p) if feedback == Feedback::LocalPositionNed => {
                let n = [p.x, p.y, p.z].map(f64::from);
                let vel = [p.vx, p.vy, p.vz].map(f64::from);
                Measured {
                    position: frame::ned_position_to_world(v.spec.origin, n),
                    velocity: frame::ned_to_world(vel),
                    heading: v.yaw.map_or(f64::NAN, frame::yaw_to_heading),
                    stamp_ns: i64::from(p.time_boot_ms) * 1_000_000,
                }
            }
            MavMessage::ODOMETRY(o) if feedback == Feedback::Odometry => {
                let vel = [o.vx, o.vy, o.vz].map(f64::from);
                let vel_ned = match o.child_frame_id {
                    MavFrame::MAV_FRAME_LOCAL_NED => vel,
                    MavFrame::MAV_FRAME_BODY_FRD => frame::body_to_ned(o.q, vel),
                    _ => {
                        self.stats.odometry_frames_refused += 1;
                        return None;
                    }
                };
                if o.frame_id != MavFrame::MAV_FRAME_LOCAL_NED {
                    self.stats.odometry_frames_refused += 1;
                    return None;
                }
                Measured {
                    position: frame::ned_position_to_world(
                        v.spec.origin,
                        [o.x, o.y, o.z].map(f64::from),
                    ),
                    velocity: frame::ned_to_world(vel_ned),
                    heading: frame::yaw_to_heading(frame::quaternion_yaw(o.q)),
                    stamp_ns: (o.time_usec as i64).saturating_mul(1000),
                }
            }
            _ => return None,
        };
        self.stats.positions_received += 1;
        if !(m
            .position
            .iter()
            .chain(m.velocity.iter())
            .all(|x| x.is_finite()))
        {
            self.stats.non_finite_poses += 1;
            return None;
        }
        // a vehicle whose poses stopped for the pose timeout may have rebooted (its clock
        // starts again): forget the order then, as the ROS 2 backend does for a new publisher
        if v.last_pose.is_some_and(|t| t.elapsed() > self.pose_timeout) {
            v.filter.restart();
        }
        if v.filter.check(None, None, m.stamp_ns, 0) != PoseVerdict::Accept {
            self.stats.out_of_order_poses += 1;
            return None;
        }
        v.state = Some(m);
        v.last_pose = Some(now);
        Some(k)
    }

    /// Send the bridge's HEARTBEAT to every vehicle with a known address, when it is due.
    pub fn heartbeat(&mut self) -> anyhow::Result<()> {
        let period = Duration::from_secs_f64(self.cfg.heartbeat_period_ms * 1e-3);
        if self
            .last_heartbeat_out
            .is_some_and(|t| t.elapsed() < period)
        {
            return Ok(());
        }
        self.last_heartbeat_out = Some(Instant::now());
        let hb = MavMessage::HEARTBEAT(HEARTBEAT_DATA {
            custom_mode: 0,
            mavtype: MavType::MAV_TYPE_GCS,
            autopilot: MavAutopilot::MAV_AUTOPILOT_INVALID,
            base_mode: MavModeFlag::empty(),
            system_status: MavState::MAV_STATE_ACTIVE,
            mavlink_version: 3,
        });
        for k in 0..self.vehicles.len() {
            if let Some(a) = self.vehicles[k].addr {
                self.link.send(a, &hb)?;
                self.stats.heartbeats_sent += 1;
            }
        }
        Ok(())
    }

    /// Is vehicle k's HEARTBEAT fresh?
    pub fn alive(&self, k: usize) -> bool {
        let timeout = Duration::from_secs_f64(self.cfg.heartbeat_timeout_ms * 1e-3);
        self.vehicles[k]
            .last_heartbeat
            .is_some_and(|t| t.elapsed() <= timeout)
    }

    /// Is vehicle k in the state the start-up put it in (mode, armed)?
    pub fn engaged(&self, k: usize) -> bool {
        let v = &self.vehicles[k];
        (!self.cfg.set_mode || v.custom_mode == self.cfg.autopilot.external_mode())
            && (!self.cfg.arm || v.armed)
    }

    /// One SET_POSITION_TARGET_LOCAL_NED to vehicle k (nothing while its address is unknown).
    pub fn send_target(&mut self, k: usize, t: &Target) -> anyhow::Result<bool> {
        let v = &self.vehicles[k];
        let Some(addr) = v.addr else {
            return Ok(false);
        };
        let f = t.ned.map(|x| x as f32);
        let velocity = t.type_mask == frame::mask::VELOCITY;
        let msg = MavMessage::SET_POSITION_TARGET_LOCAL_NED(SET_POSITION_TARGET_LOCAL_NED_DATA {
            time_boot_ms: self.t0.elapsed().as_millis() as u32,
            vx: if velocity { f[0] } else { 0.0 },
            vy: if velocity { f[1] } else { 0.0 },
            vz: if velocity { f[2] } else { 0.0 },
            afx: if velocity { 0.0 } else { f[0] },
            afy: if velocity { 0.0 } else { f[1] },
            afz: if velocity { 0.0 } else { f[2] },
            type_mask: PositionTargetTypemask::from_bits_retain(t.type_mask),
            target_system: v.spec.system_id,
            target_component: v.spec.component_id,
            coordinate_frame: MavFrame::MAV_FRAME_LOCAL_NED,
            ..SET_POSITION_TARGET_LOCAL_NED_DATA::DEFAULT
        });
        self.link.send(addr, &msg)?;
        Ok(true)
    }

    fn command_long(&mut self, k: usize, cmd: MavCmd, p: [f32; 3]) -> anyhow::Result<()> {
        let v = &self.vehicles[k];
        let Some(addr) = v.addr else {
            return Ok(());
        };
        let msg = MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
            param1: p[0],
            param2: p[1],
            param3: p[2],
            command: cmd,
            target_system: v.spec.system_id,
            target_component: v.spec.component_id,
            ..COMMAND_LONG_DATA::DEFAULT
        });
        self.link.send(addr, &msg)?;
        self.stats.commands_sent += 1;
        Ok(())
    }

    /// Before the claim: every vehicle's first HEARTBEAT and position, then (as configured) the
    /// external-control mode and arming, each confirmed by the vehicle's HEARTBEAT. A vehicle
    /// that refuses (COMMAND_ACK DENIED, FAILED, UNSUPPORTED) ends the start-up at once; one
    /// that stays silent ends it after the phase's timeout. Zero-velocity set-points stream at
    /// 10 Hz meanwhile (PX4 leaves OFFBOARD, or refuses it, without a set-point stream).
    pub fn start(&mut self, quit: &Interrupt) -> anyhow::Result<()> {
        let t = Instant::now();
        self.wait_for(quit, self.cfg.connect_timeout_s, "mavlink.connect_timeout_s", |f, k| {
            let v = &f.vehicles[k];
            (v.last_heartbeat.is_some() && v.state.is_some())
                .then_some(())
                .ok_or_else(|| {
                    format!(
                        "{}: {} on {}",
                        v.label(),
                        match (v.last_heartbeat.is_some(), v.state.is_some()) {
                            (false, _) => "no HEARTBEAT",
                            (true, _) => "a HEARTBEAT but no position (is it streaming \
                                          LOCAL_POSITION_NED / ODOMETRY, as mavlink.feedback says?)",
                        },
                        f.cfg.listen
                    )
                })
        }, None)?;
        self.stats.connect_s = t.elapsed().as_secs_f64();
        if self.cfg.set_mode {
            let t = Instant::now();
            let want = self.cfg.autopilot.external_mode();
            let (p2, p3) = self.cfg.autopilot.set_mode_params();
            let name = self.cfg.autopilot.mode_name();
            let cmd = MavCmd::MAV_CMD_DO_SET_MODE;
            self.wait_for(
                quit,
                self.cfg.arm_timeout_s,
                "mavlink.arm_timeout_s",
                |f, k| {
                    let v = &f.vehicles[k];
                    (v.custom_mode == want).then_some(()).ok_or_else(|| {
                    format!(
                        "{} did not enter {name} (custom mode {want}): its HEARTBEAT says custom \
                         mode {}; last COMMAND_ACK of MAV_CMD_DO_SET_MODE: {}",
                        v.label(),
                        v.custom_mode,
                        v.ack_text(cmd)
                    )
                })
                },
                Some((cmd, [1.0, p2, p3])),
            )?;
            self.stats.mode_s = t.elapsed().as_secs_f64();
        }
        if self.cfg.arm {
            let t = Instant::now();
            let cmd = MavCmd::MAV_CMD_COMPONENT_ARM_DISARM;
            let r = self.wait_for(
                quit,
                self.cfg.arm_timeout_s,
                "mavlink.arm_timeout_s",
                |f, k| {
                    let v = &f.vehicles[k];
                    v.armed.then_some(()).ok_or_else(|| {
                        format!(
                            "{} did not arm: its HEARTBEAT says disarmed; last COMMAND_ACK of \
                         MAV_CMD_COMPONENT_ARM_DISARM: {}",
                            v.label(),
                            v.ack_text(cmd)
                        )
                    })
                },
                Some((cmd, [1.0, 0.0, 0.0])),
            );
            if let Err(e) = r {
                self.disarm_ours();
                return Err(e);
            }
            self.stats.arm_s = t.elapsed().as_secs_f64();
        }
        Ok(())
    }

    /// Wait until `ok` holds for every vehicle, sending `command` (every `command_retry_ms`)
    /// to those it does not hold for yet; a refusal in a COMMAND_ACK of that command, the
    /// timeout or a signal ends the wait with an error naming the vehicles and why.
    fn wait_for(
        &mut self,
        quit: &Interrupt,
        timeout_s: f64,
        field: &str,
        ok: impl Fn(&Fleet, usize) -> Result<(), String>,
        command: Option<(MavCmd, [f32; 3])>,
    ) -> anyhow::Result<()> {
        let t = Instant::now();
        let retry = Duration::from_secs_f64(self.cfg.command_retry_ms * 1e-3);
        let mut last_cmd: Option<Instant> = None;
        let mut last_hold: Option<Instant> = None;
        let mut poses = Vec::new();
        if let Some((cmd, _)) = command {
            for v in self.vehicles.iter_mut() {
                if v.last_ack.is_some_and(|(c, _)| c == cmd as u32) {
                    v.last_ack = None;
                }
            }
        }
        loop {
            self.pump(&mut poses)?;
            poses.clear();
            self.heartbeat()?;
            let missing: Vec<String> = (0..self.vehicles.len())
                .filter_map(|k| ok(self, k).err())
                .collect();
            if missing.is_empty() {
                return Ok(());
            }
            if let Some((cmd, _)) = command {
                for v in &self.vehicles {
                    if let Some((c, r)) = v.last_ack
                        && c == cmd as u32
                        && matches!(
                            r,
                            MavResult::MAV_RESULT_DENIED
                                | MavResult::MAV_RESULT_UNSUPPORTED
                                | MavResult::MAV_RESULT_FAILED
                        )
                    {
                        anyhow::bail!("{} refused {cmd:?}: {r:?}", v.label());
                    }
                }
            }
            if quit.is_set() {
                anyhow::bail!(
                    "interrupted during the MAVLink start-up: {}",
                    missing.join("; ")
                );
            }
            if t.elapsed().as_secs_f64() > timeout_s {
                anyhow::bail!("within {field} = {timeout_s} s: {}", missing.join("; "));
            }
            if last_hold.is_none_or(|h| h.elapsed() >= Duration::from_millis(100)) {
                last_hold = Some(Instant::now());
                for k in 0..self.vehicles.len() {
                    self.send_target(k, &Target::hold())?;
                }
            }
            if let Some((cmd, p)) = command
                && last_cmd.is_none_or(|c| c.elapsed() >= retry)
            {
                last_cmd = Some(Instant::now());
                for k in 0..self.vehicles.len() {
                    if ok(self, k).is_err() {
                        self.command_long(k, cmd, p)?;
                        if cmd == MavCmd::MAV_CMD_COMPONENT_ARM_DISARM {
                            self.vehicles[k].armed_by_us = true;
                        }
                    }
                }
            }
        }
    }

    /// A failed arming phase leaves no vehicle armed that the bridge asked to arm (best effort:
    /// three disarm commands each, 20 ms apart; a vehicle that was already disarmed ignores it).
    fn disarm_ours(&mut self) {
        for _ in 0..3 {
            for k in 0..self.vehicles.len() {
                if self.vehicles[k].armed_by_us {
                    let _ = self.command_long(k, MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, [0.0; 3]);
                }
            }
            std::thread::sleep(Duration::from_millis(20));
        }
    }
}
