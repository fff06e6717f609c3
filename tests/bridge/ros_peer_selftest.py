"""Self-test of the Python ROS 2 peers: router, Robotarium node, and a zenoh-ros2-sdk client.

    PY=$(scripts/py-env.sh | tail -n1); "$PY" tests/bridge/ros_peer_selftest.py

Starts ``zenoh_router.py`` on a free loopback port and ``robotarium_node.py`` with two robots,
then, as a third peer: checks the RIHS01 type hashes the SDK computes from ./msg, waits for
odometry, publishes a forward Twist to robot_3 for about a second and checks that it moved
forward (and robot_7, never commanded, did not), that the command times out to zero, and
that a garbage payload is counted as malformed. Finally it SIGTERMs both processes and checks
their exit status and the node's JSON report. Exit status 0 when every check passes. A
watchdog kills everything and fails the test if it takes longer than --timeout seconds.
"""

import argparse
import json
import math
import os
import queue
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.dont_write_bytecode = True  # no __pycache__ in the source tree
sys.path.insert(0, str(HERE))
import robotarium_node  # noqa: E402  (sdk_offline, connect: the node's own SDK set-up)

# RIHS01 hashes of the ROS 2 (Jazzy) interfaces; the SDK must compute the same from ./msg.
EXPECTED_HASHES = {
    "geometry_msgs/msg/Twist":
        "RIHS01_9c45bf16fe0983d80e3cfe750d6835843d265a9a6c46bd2e609fcddde6fb8d2a",
    "geometry_msgs/msg/TwistStamped":
        "RIHS01_5f0fcd4f81d5d06ad9b4c4c63e3ea51b82d6ae4d0558f1d475229b1121db6f64",
    "nav_msgs/msg/Odometry":
        "RIHS01_3cc97dc7fb7502f8714462c526d369e35b603cfc34d946e3f2eda2766dfec6e0",
}
NAMES = ("robot_3", "robot_7")
POSES = "0.0,0.0,0.0;0.5,0.3,1.5708"
SPEED = 0.1  # m/s forward, within the Robotarium's 0.2 m/s limit
CMD_TIMEOUT = 0.5


class Failed(Exception):
    """A check failed."""


class Peers:
    """The child processes, their output, and the checks' tally."""

    def __init__(self, workdir: Path):
        self.workdir = workdir
        self.procs = {}
        self.lines = {}
        self.passed = 0

    def check(self, condition, what):
        if not condition:
            raise Failed(what)
        self.passed += 1
        print(f"ok {self.passed} - {what}", flush=True)

    def start(self, name, args):
        err = open(self.workdir / f"{name}.stderr", "w")
        proc = subprocess.Popen([sys.executable, *args], stdin=subprocess.DEVNULL,
                                stdout=subprocess.PIPE, stderr=err, text=True, cwd=HERE)
        lines = queue.Queue()
        threading.Thread(target=lambda: [lines.put(ln.rstrip("\n")) for ln in proc.stdout],
                         daemon=True).start()
        self.procs[name], self.lines[name] = proc, lines
        return proc

    def wait_line(self, name, prefix, timeout):
        """The first stdout line of ``name`` starting with ``prefix``, or Failed."""
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            try:
                line = self.lines[name].get(timeout=0.1)
            except queue.Empty:
                if self.procs[name].poll() is not None:
                    raise Failed(f"{name} exited with {self.procs[name].returncode} "
                                 f"before printing {prefix!r}") from None
                continue
            if line.startswith(prefix):
                return line
        raise Failed(f"{name} printed no {prefix!r} line within {timeout} s")

    def terminate(self, name, timeout):
        proc = self.procs[name]
        if proc.poll() is None:
            proc.send_signal(signal.SIGTERM)
        try:
            return proc.wait(timeout)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(5)
            raise Failed(f"{name} did not exit within {timeout} s of SIGTERM") from None

    def kill_all(self):
        for proc in self.procs.values():
            if proc.poll() is None:
                proc.kill()

    def dump_stderr(self):
        for name in self.procs:
            text = (self.workdir / f"{name}.stderr").read_text(errors="replace")
            if text.strip():
                print(f"--- {name} stderr (last lines) ---", file=sys.stderr)
                print("\n".join(text.splitlines()[-30:]), file=sys.stderr)


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def start_router(peers: Peers) -> str:
    """Router on a random free port; retried if another process grabbed the port meanwhile."""
    for _ in range(3):
        endpoint = f"tcp/127.0.0.1:{free_port()}"
        peers.start("router", ["zenoh_router.py", "--listen", endpoint])
        try:
            line = peers.wait_line("router", "READY", 15)
        except Failed:
            if peers.procs["router"].poll() is None:
                raise
            continue
        return line.split(maxsplit=1)[1]
    raise Failed("the router could not listen on a free port (3 tries)")


class OdomLog:
    """Odometry received per robot, from the SDK subscriber's callback thread."""

    def __init__(self):
        self.lock = threading.Lock()
        self.msgs = {name: [] for name in NAMES}

    def callback(self, name):
        def on_odom(msg):
            with self.lock:
                self.msgs[name].append(msg)
        return on_odom

    def wait(self, name, count, timeout):
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            with self.lock:
                if len(self.msgs[name]) >= count:
                    return list(self.msgs[name])
            time.sleep(0.02)
        raise Failed(f"fewer than {count} odometry messages for {name} within {timeout} s")

    def wait_for(self, name, predicate, timeout):
        """The first message after now that satisfies ``predicate``, or None."""
        with self.lock:
            seen = len(self.msgs[name])
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            with self.lock:
                fresh = self.msgs[name][seen:]
                seen = len(self.msgs[name])
            for msg in fresh:
                if predicate(msg):
                    return msg
            time.sleep(0.02)
        return None

    def last(self, name):
        with self.lock:
            return self.msgs[name][-1]


def pose_of(odom):
    q = odom.pose.pose.orientation
    return (odom.pose.pose.position.x, odom.pose.pose.position.y,
            2 * math.atan2(q.z, q.w))


def stamp_of(odom):
    return odom.header.stamp.sec + odom.header.stamp.nanosec * 1e-9


def run(peers: Peers) -> None:
    report_path = peers.workdir / "report.json"
    endpoint = start_router(peers)
    peers.check(endpoint.startswith("tcp/127.0.0.1:"), f"router READY on {endpoint}")

    peers.start("node", ["robotarium_node.py", "--router", endpoint, "--names", ",".join(NAMES),
                         "--poses", POSES, "--cmd-timeout", str(CMD_TIMEOUT),
                         "--report", str(report_path)])
    peers.wait_line("node", "READY", 60)
    peers.check(True, "robotarium node READY")

    sdk = robotarium_node.sdk_offline()
    host, port = robotarium_node.connect(sdk, endpoint)
    odom = OdomLog()
    subs = [sdk.ROS2Subscriber(topic=f"/{name}/odom", msg_type="nav_msgs/msg/Odometry",
                               callback=odom.callback(name), node_name="selftest_listener",
                               router_ip=host, router_port=port)
            for name in NAMES]
    cmd = sdk.ROS2Publisher(topic=f"/{NAMES[0]}/cmd_vel", msg_type="geometry_msgs/msg/Twist",
                            node_name="selftest_driver", router_ip=host, router_port=port)
    twist_stamped = sdk.ROS2Publisher(topic="/selftest/unused", node_name="selftest_driver",
                                      msg_type="geometry_msgs/msg/TwistStamped",
                                      router_ip=host, router_port=port)
    hashes = {"geometry_msgs/msg/Twist": cmd.type_hash,
              "geometry_msgs/msg/TwistStamped": twist_stamped.type_hash,
              "nav_msgs/msg/Odometry": subs[0].type_hash}
    peers.check(hashes == EXPECTED_HASHES, f"SDK type hashes match ROS 2: {hashes}")

    first = {name: odom.wait(name, 3, 15)[-1] for name in NAMES}
    o = first[NAMES[0]]
    peers.check(o.header.frame_id == "world" and o.child_frame_id == f"{NAMES[0]}/base_link",
                f"odom frames: {o.header.frame_id!r} -> {o.child_frame_id!r}")
    start = {name: pose_of(first[name]) for name in NAMES}
    peers.check(abs(start[NAMES[0]][0]) < 1e-9 and abs(start[NAMES[1]][2] - 1.5708) < 1e-6,
                f"odom poses start at the initial conditions: {start}")

    vector3 = sdk.get_message_class("geometry_msgs/msg/Vector3")
    sent = 0
    t_end = time.monotonic() + 1.0
    while time.monotonic() < t_end:
        cmd.publish(linear=vector3(x=SPEED, y=0.0, z=0.0), angular=vector3(x=0.0, y=0.0, z=0.0))
        sent += 1
        time.sleep(0.05)
    echoed = [m.twist.twist.linear.x for m in odom.wait(NAMES[0], 1, 1)]
    peers.check(any(abs(v - SPEED) < 1e-9 for v in echoed),
                f"odom twist echoes the applied command: v={max(echoed)}")

    # A payload that is not CDR for a Twist: the node must count it, not apply it.
    zenoh_session = sdk.ZenohSession.get_instance().session
    zenoh_session.put(cmd.keyexpr, b"\x00\x01\x00\x00\x07")

    time.sleep(CMD_TIMEOUT)  # the last command goes stale: the robot stops
    stopped = odom.wait_for(NAMES[0], lambda m: m.twist.twist.linear.x == 0.0, 10)
    peers.check(stopped is not None, f"command older than {CMD_TIMEOUT} s counts as zero")
    time.sleep(0.2)
    stopped = odom.last(NAMES[0])
    x, y, theta = pose_of(stopped)
    dx, dy = x - start[NAMES[0]][0], y - start[NAMES[0]][1]
    peers.check(0.02 < dx < 0.2 and abs(dy) < 1e-3 and abs(theta) < 1e-3,
                f"{NAMES[0]} moved forward along +x: dx={dx:.4f} dy={dy:.2e} theta={theta:.2e}")
    still = pose_of(odom.last(NAMES[1]))
    peers.check(math.dist(still[:2], start[NAMES[1]][:2]) < 1e-9,
                f"{NAMES[1]} (no commands) did not move")
    log = odom.wait(NAMES[0], 1, 1)
    stamps = [stamp_of(m) for m in log]
    peers.check(all(b > a for a, b in zip(stamps, stamps[1:])) and stamps[-1] > 0.5,
                f"odom stamps are simulated time, increasing ({len(stamps)} msgs, "
                f"last {stamps[-1]:.3f} s)")

    for entity in subs + [cmd, twist_stamped]:
        entity.close()
    sdk.ZenohSession.get_instance().close()

    rc = peers.terminate("node", 20)
    peers.check(rc == 0, f"node exits 0 on SIGTERM (got {rc})")
    report = json.loads(report_path.read_text())
    peers.check(report["names"] == list(NAMES) and report["error"] is None
                and report["stopped_by"] == "signal", "report names and stop reason")
    peers.check(report["steps"] * 0.033 >= stamps[-1] - 1e-9, f"report steps: {report['steps']}")
    received = report["commands_received"]
    peers.check(0 < received[NAMES[0]] <= sent and received[NAMES[1]] == 0,
                f"commands_received {received} (sent {sent} to {NAMES[0]})")
    peers.check(report["malformed"] == 1, f"malformed count: {report['malformed']}")
    final = report["final_poses"][0]
    peers.check(math.dist(final[:2], (x, y)) < 1e-9, f"report final pose of {NAMES[0]}: {final}")
    peers.check(report["validator_errors"] == {} and report["validator"]["no_errors_message"],
                f"validator: no errors ({report['validator_errors']})")

    rc = peers.terminate("router", 10)
    peers.check(rc == 0, f"router exits 0 on SIGTERM (got {rc})")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--timeout", type=float, default=120.0,
                        help="watchdog: fail after this many seconds (default 120)")
    parser.add_argument("--keep", action="store_true", help="keep the work directory")
    args = parser.parse_args(argv)

    workdir = Path(tempfile.mkdtemp(prefix="ros-peer-selftest-"))
    peers = Peers(workdir)

    def watchdog():
        print(f"selftest: watchdog: still running after {args.timeout} s; killing everything",
              file=sys.stderr, flush=True)
        peers.kill_all()
        peers.dump_stderr()
        print(f"selftest: {peers.passed} passed, 1 failed", flush=True)
        os._exit(1)

    timer = threading.Timer(args.timeout, watchdog)
    timer.daemon = True
    timer.start()
    ok = False
    try:
        run(peers)
        ok = True
    except Failed as exc:
        print(f"not ok {peers.passed + 1} - {exc}", flush=True)
    except Exception as exc:
        print(f"not ok {peers.passed + 1} - {type(exc).__name__}: {exc}", flush=True)
    finally:
        peers.kill_all()
        if not ok:
            peers.dump_stderr()
        timer.cancel()
    print(f"selftest: {peers.passed} passed, {0 if ok else 1} failed", flush=True)
    if ok and not args.keep:
        for path in workdir.iterdir():
            path.unlink()
        workdir.rmdir()
    else:
        print(f"selftest: work directory {workdir}", file=sys.stderr)
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
