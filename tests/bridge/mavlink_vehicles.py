#!/usr/bin/env python3
"""N simulated MAVLink vehicles for the bridge's MAVLink backend tests, written on pymavlink
(MAVLink 2, common dialect) — a MAVLink implementation we did not write.

Each vehicle is one system id (component 1, the autopilot) with its own UDP socket sending to
the bridge (`udpout`), like a flight controller configured with a ground-station output. It:

- sends HEARTBEAT at 1 Hz (MAV_TYPE_QUADROTOR; armed flag and custom mode as they are);
- honours MAV_CMD_DO_SET_MODE (COMMAND_LONG) and SET_MODE, and MAV_CMD_COMPONENT_ARM_DISARM,
  answering COMMAND_ACK (`--refuse-arm` answers DENIED, `--ignore-arm` never answers);
- `--mute-heartbeat SYSID:S` stops that vehicle's HEARTBEAT after S s (positions go on),
  `--disarm-after SYSID:S` disarms it by itself after S s;
- takes SET_POSITION_TARGET_LOCAL_NED in MAV_FRAME_LOCAL_NED with the velocity-only
  (0x0DC7) or acceleration-only (0x0C3F) type mask, only while armed and in the external
  control mode (GUIDED = 4 for ardupilot, OFFBOARD = 6 << 16 for px4), as an autopilot would;
- integrates a point mass per vehicle: velocity set-points are followed at once, acceleration
  set-points integrate into the velocity; no set-point for `--cmd-timeout` s = stop;
- publishes LOCAL_POSITION_NED and ATTITUDE, or with `--feedback odometry` ODOMETRY (pose in
  MAV_FRAME_LOCAL_NED, velocity in MAV_FRAME_BODY_FRD, rotated by the vehicle's constant
  `--yaw`).

`--lockstep`: one integration step of `--dt` per set-point received, then the position at once
(a lockstep world waits for it); otherwise steps at `--rate` Hz of wall clock.

Prints `READY` when the sockets are open; SIGTERM / SIGINT write `--report` (JSON) and exit 0.
"""

import argparse
import json
import math
import os
import signal
import struct
import sys
import time

os.environ["MAVLINK20"] = "1"
from pymavlink import mavutil  # noqa: E402

VELOCITY_MASK = 0x0DC7
ACCEL_MASK = 0x0C3F


def f32(x):
    """x as the float32 it becomes on the wire."""
    return struct.unpack("<f", struct.pack("<f", x))[0]


class Vehicle:
    def __init__(self, args, sysid, ned):
        self.sysid = sysid
        self.conn = mavutil.mavlink_connection(
            "udpout:" + args.bridge,
            source_system=sysid,
            source_component=1,
            dialect="common",
        )
        self.autopilot = args.autopilot
        self.feedback = args.feedback
        self.yaw = args.yaw
        self.p = list(ned)
        self.v = [0.0, 0.0, 0.0]
        self.a = [0.0, 0.0, 0.0]
        self.mask = VELOCITY_MASK
        self.armed = False
        self.custom_mode = 0
        self.refuse_arm = sysid in args.refuse_arm
        self.ignore_arm = sysid in args.ignore_arm
        self.t_ms = 0.0
        t0 = time.monotonic()
        self.mute_at = t0 + args.mute_heartbeat[sysid] if sysid in args.mute_heartbeat else None
        self.disarm_at = t0 + args.disarm_after[sysid] if sysid in args.disarm_after else None
        self.last_sp = None
        self.last_hb = 0.0
        self.last_pub = 0.0
        self.report = {
            "setpoints": 0,
            "ignored_not_engaged": 0,
            "wrong_target": 0,
            "wrong_frame": 0,
            "bad_mask": 0,
            "max_speed": 0.0,
            "max_accel": 0.0,
            "gcs_heartbeats": 0,
            "gcs_sysids": [],
            "commands": [],
            "command_log": [],
            "positions": [],
            "initial_ned": [f32(x) for x in ned],
        }

    def engaged(self):
        want = 4 if self.autopilot == "ardupilot" else 6 << 16
        return self.armed and self.custom_mode == want

    def heartbeat(self, now):
        if now - self.last_hb < 1.0:
            return
        if self.mute_at is not None and now >= self.mute_at:
            # a vehicle whose link half-failed: positions, but no HEARTBEAT
            self.report.setdefault("muted_ns", time.time_ns())
            return
        if self.disarm_at is not None and now >= self.disarm_at and self.armed:
            # a vehicle that disarms by itself (a failsafe, the pilot); the HEARTBEAT says so
            self.armed = False
            self.report["self_disarmed_ns"] = time.time_ns()
        self.last_hb = now
        base = mavutil.mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        if self.armed:
            base |= mavutil.mavlink.MAV_MODE_FLAG_SAFETY_ARMED
        ap = (
            mavutil.mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA
            if self.autopilot == "ardupilot"
            else mavutil.mavlink.MAV_AUTOPILOT_PX4
        )
        self.conn.mav.heartbeat_send(
            mavutil.mavlink.MAV_TYPE_QUADROTOR,
            ap,
            base,
            self.custom_mode,
            mavutil.mavlink.MAV_STATE_ACTIVE,
        )

    def ack(self, cmd, result):
        self.conn.mav.command_ack_send(cmd, result)

    def on_command(self, m):
        if m.target_system != self.sysid:
            self.report["wrong_target"] += 1
            return
        self.report["commands"].append([m.command, m.param1, m.param2, m.param3])
        if m.command == mavutil.mavlink.MAV_CMD_DO_SET_MODE:
            if self.autopilot == "ardupilot":
                self.custom_mode = int(m.param2)
            else:
                self.custom_mode = (int(m.param2) << 16) | (int(m.param3) << 24)
            self.ack(m.command, mavutil.mavlink.MAV_RESULT_ACCEPTED)
            self.last_hb = 0.0  # report the new mode at once
        elif m.command == mavutil.mavlink.MAV_CMD_COMPONENT_ARM_DISARM:
            if self.ignore_arm:
                return
            if m.param1 == 1.0 and self.refuse_arm:
                self.ack(m.command, mavutil.mavlink.MAV_RESULT_DENIED)
                return
            self.armed = m.param1 == 1.0
            self.ack(m.command, mavutil.mavlink.MAV_RESULT_ACCEPTED)
            self.last_hb = 0.0
        else:
            self.ack(m.command, mavutil.mavlink.MAV_RESULT_UNSUPPORTED)

    def on_setpoint(self, m, now_ns):
        if m.target_system != self.sysid or m.target_component != 1:
            self.report["wrong_target"] += 1
            return False
        if m.coordinate_frame != mavutil.mavlink.MAV_FRAME_LOCAL_NED:
            self.report["wrong_frame"] += 1
            return False
        if m.type_mask not in (VELOCITY_MASK, ACCEL_MASK):
            self.report["bad_mask"] += 1
            return False
        self.report["setpoints"] += 1
        log = self.report["command_log"]
        if len(log) < 20000:
            log.append([now_ns, m.vx, m.vy, m.vz, m.afx, m.afy, m.afz, m.type_mask])
        if m.type_mask == VELOCITY_MASK:
            s = math.sqrt(m.vx * m.vx + m.vy * m.vy + m.vz * m.vz)
            self.report["max_speed"] = max(self.report["max_speed"], s)
        else:
            s = math.sqrt(m.afx * m.afx + m.afy * m.afy + m.afz * m.afz)
            self.report["max_accel"] = max(self.report["max_accel"], s)
        if not self.engaged():
            self.report["ignored_not_engaged"] += 1
            return True
        self.mask = m.type_mask
        if m.type_mask == VELOCITY_MASK:
            self.v = [m.vx, m.vy, m.vz]
            self.a = [0.0, 0.0, 0.0]
        else:
            self.a = [m.afx, m.afy, m.afz]
        self.last_sp = time.monotonic()
        return True

    def step(self, dt, cmd_timeout):
        if self.last_sp is None or time.monotonic() - self.last_sp > cmd_timeout:
            self.v = [0.0, 0.0, 0.0]
            self.a = [0.0, 0.0, 0.0]
        if self.mask == ACCEL_MASK:
            self.v = [self.v[k] + self.a[k] * dt for k in range(3)]
        self.p = [self.p[k] + self.v[k] * dt for k in range(3)]
        self.t_ms += dt * 1000.0

    def publish(self, now):
        self.last_pub = now
        t = int(self.t_ms)
        if self.feedback == "odometry":
            c, s = math.cos(self.yaw), math.sin(self.yaw)
            # NED → body FRD for a vehicle yawed by `yaw` (level): the transpose of Rz(yaw)
            body = [c * self.v[0] + s * self.v[1], -s * self.v[0] + c * self.v[1], self.v[2]]
            q = [math.cos(self.yaw / 2), 0.0, 0.0, math.sin(self.yaw / 2)]
            self.conn.mav.odometry_send(
                int(self.t_ms * 1000),
                mavutil.mavlink.MAV_FRAME_LOCAL_NED,
                mavutil.mavlink.MAV_FRAME_BODY_FRD,
                *self.p,
                q,
                *body,
                0.0,
                0.0,
                0.0,
                [float("nan")] * 21,
                [float("nan")] * 21,
            )
        else:
            self.conn.mav.local_position_ned_send(t, *self.p, *self.v)
            self.conn.mav.attitude_send(t, 0.0, 0.0, self.yaw, 0.0, 0.0, 0.0)
        pos = self.report["positions"]
        if len(pos) < 50000:
            pos.append([t] + [f32(x) for x in self.p] + list(self.v))

    def poll(self, args, now_ns):
        """Every waiting message; True when a set-point moved this vehicle (lockstep)."""
        moved = False
        while True:
            try:
                m = self.conn.recv_match(blocking=False)
            except (ConnectionRefusedError, OSError):
                m = None
            if m is None:
                return moved
            t = m.get_type()
            if t == "HEARTBEAT":
                self.report["gcs_heartbeats"] += 1
                sid = m.get_srcSystem()
                if sid not in self.report["gcs_sysids"]:
                    self.report["gcs_sysids"].append(sid)
            elif t == "COMMAND_LONG":
                self.on_command(m)
            elif t == "SET_MODE":
                if m.target_system == self.sysid:
                    self.custom_mode = m.custom_mode
                    self.last_hb = 0.0
            elif t == "SET_POSITION_TARGET_LOCAL_NED":
                if self.on_setpoint(m, now_ns) and args.lockstep:
                    self.step(args.dt, args.cmd_timeout)
                    moved = True


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--bridge", required=True, help="HOST:PORT the bridge listens on")
    ap.add_argument("--sysids", required=True, help="system ids, e.g. 1,2,3")
    ap.add_argument("--positions", default="", help="initial local NED n,e,d;... per vehicle")
    ap.add_argument("--autopilot", choices=["ardupilot", "px4"], default="ardupilot")
    ap.add_argument("--lockstep", action="store_true")
    ap.add_argument("--dt", type=float, default=0.033)
    ap.add_argument("--rate", type=float, default=50.0)
    ap.add_argument("--feedback", choices=["local_position_ned", "odometry"], default="local_position_ned")
    ap.add_argument("--yaw", type=float, default=0.0, help="every vehicle's constant yaw (NED, rad)")
    ap.add_argument("--cmd-timeout", type=float, default=3.0)
    ap.add_argument("--refuse-arm", default="", help="system ids that answer DENIED to arming")
    ap.add_argument("--ignore-arm", default="", help="system ids that never answer arming")
    ap.add_argument("--mute-heartbeat", default="", help="SYSID:S,... stop HEARTBEAT after S s")
    ap.add_argument("--disarm-after", default="", help="SYSID:S,... disarm by itself after S s")
    ap.add_argument("--max-seconds", type=float, default=900.0, help="exit after this long")
    ap.add_argument("--report", default=None)
    args = ap.parse_args()
    ids = lambda s: [int(x) for x in s.split(",") if x.strip()]  # noqa: E731
    args.refuse_arm = ids(args.refuse_arm)
    args.ignore_arm = ids(args.ignore_arm)
    after = lambda s: {int(k): float(v) for k, v in (x.split(":") for x in s.split(",") if x)}  # noqa: E731
    args.mute_heartbeat = after(args.mute_heartbeat)
    args.disarm_after = after(args.disarm_after)
    sysids = ids(args.sysids)
    poses = [[float(x) for x in p.split(",")] for p in args.positions.split(";") if p]
    if not poses:
        poses = [[0.0, 0.0, 0.0] for _ in sysids]
    if len(poses) != len(sysids):
        sys.exit(f"--positions: {len(poses)} positions for {len(sysids)} vehicles")
    vehicles = [Vehicle(args, s, p) for s, p in zip(sysids, poses)]

    stop = {"now": False}

    def on_signal(*_):
        stop["now"] = True

    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGINT, on_signal)
    print("READY", flush=True)
    start = time.monotonic()
    next_step = start
    period = 1.0 / args.rate
    while not stop["now"] and time.monotonic() - start < args.max_seconds:
        now = time.monotonic()
        now_ns = time.time_ns()
        for v in vehicles:
            v.heartbeat(now)
            if v.poll(args, now_ns):
                v.publish(now)
        if args.lockstep:
            # positions also while no set-point comes (start-up, a stopped bridge)
            for v in vehicles:
                if now - v.last_pub > 0.2:
                    v.publish(now)
            time.sleep(0.0005)
            continue
        if now >= next_step:
            next_step += period
            if next_step < now:
                next_step = now + period
            for v in vehicles:
                v.step(period, args.cmd_timeout)
                v.publish(now)
        time.sleep(min(0.001, max(0.0, next_step - time.monotonic())))

    if args.report:
        out = {
            str(v.sysid): dict(
                v.report,
                final_ned=[f32(x) for x in v.p],
                armed=v.armed,
                custom_mode=v.custom_mode,
            )
            for v in vehicles
        }
        with open(args.report, "w") as f:
            json.dump(out, f)
    return 0


if __name__ == "__main__":
    sys.exit(main())
