"""A ROS 2 node (over Zenoh, rmw_zenoh wire format) that drives the Robotarium's own simulator.

    python robotarium_node.py --router tcp/127.0.0.1:7447 --names robot_3,robot_7 \
        --poses "0.0,0.0,0.0;0.5,0.0,3.14" --max-steps 300 --report report.json

It wraps ``rps.robotarium.Robotarium`` (robotarium-python-simulator, no figure) as N unicycle
robots. Each robot ``<name>`` subscribes ``/<name>/cmd_vel`` (geometry_msgs/msg/Twist:
linear.x = v, angular.z = omega) and publishes ``/<name>/odom`` (nav_msgs/msg/Odometry, frame
"world", child "<name>/base_link", stamped with simulated time). The ROS 2 side is the
zenoh-ros2-sdk package in Zenoh client mode; its message registry is pointed at ./msg and its
Git download path is disabled (see ``sdk_offline``), so nothing is ever fetched.

Each Robotarium step (0.033 s, paced on the wall clock unless --no-realtime) applies the latest
command of every robot (zero if none yet or older than --cmd-timeout), calls
``set_velocities`` and ``step``, and publishes the odometry of all robots (one odometry at
t = 0 is published before the first step). On SIGTERM/SIGINT or after --max-steps it runs the
simulator's validator, ``call_at_scripts_end``, and writes a JSON report to --report.

Prints ``READY`` on stdout once all publishers and subscribers are declared. Exit status:
0 done, 2 bad arguments or initial conditions, 3 cannot reach the router or set up the SDK.
"""

import argparse
import contextlib
import io
import json
import math
import os
import re
import signal
import sys
import threading
import time
from pathlib import Path

import numpy as np

MSG_DIR = Path(__file__).resolve().parent / "msg"

# Message types the bridge tests use, with everything they reference.
MSG_TYPES = (
    "builtin_interfaces/msg/Time",
    "std_msgs/msg/Header",
    "geometry_msgs/msg/Vector3",
    "geometry_msgs/msg/Point",
    "geometry_msgs/msg/Quaternion",
    "geometry_msgs/msg/Pose",
    "geometry_msgs/msg/PoseStamped",
    "geometry_msgs/msg/PoseWithCovariance",
    "geometry_msgs/msg/Twist",
    "geometry_msgs/msg/TwistStamped",
    "geometry_msgs/msg/TwistWithCovariance",
    "nav_msgs/msg/Odometry",
)
TWIST = "geometry_msgs/msg/Twist"
ODOMETRY = "nav_msgs/msg/Odometry"
COMMAND_LOG = 20000  # commands kept per robot for the report

# The Robotarium arena and robot (rps/robotarium_abc.py): boundaries are [x0, y0, width, height].
ARENA = (-1.6, -1.0, 3.2, 2.0)
ROBOT_DIAMETER = 0.11
MAX_ROBOTS = 50
ROS_NAME = re.compile(r"^[A-Za-z][A-Za-z0-9_]*$")


class UsageError(Exception):
    """Bad arguments or initial conditions: reported, exit status 2."""


class SetupError(Exception):
    """The router or the SDK could not be set up: reported, exit status 3."""


# --------------------------------------------------------------------------- SDK, offline


def _refuse_download(*args, **kwargs):
    raise RuntimeError(
        "zenoh-ros2-sdk tried to download message definitions; the bridge tests are offline: "
        f"add the .msg file under {MSG_DIR} instead")


def sdk_offline(msg_dir: Path = MSG_DIR):
    """Import zenoh-ros2-sdk with its message registry on ``msg_dir`` and Git fetching disabled.

    The SDK looks for ``<messages_dir>/<package>/msg/<Type>.msg`` and, when a file is missing,
    clones the package's interface repository with GitPython (``_cache.clone_to_cache``, keyed
    by ``PACKAGE_TO_REPOSITORY``). Here: the global registry is created first with our directory;
    the package-to-repository map is emptied so no lookup reaches Git; the clone helpers are
    replaced by a function that raises; and git itself is limited to the ``file`` transport.
    Every type in MSG_TYPES is checked to resolve inside ``msg_dir``. Returns the SDK module.
    """
    os.environ["GIT_ALLOW_PROTOCOL"] = "file"
    os.environ["GIT_TERMINAL_PROMPT"] = "0"
    os.environ.setdefault("GIT_PYTHON_REFRESH", "quiet")  # import even where git is absent

    try:
        import zenoh_ros2_sdk as sdk
        from zenoh_ros2_sdk import _cache, message_registry
    except ImportError as exc:
        raise SetupError(f"{exc}: run with the python printed by scripts/py-env.sh") from None

    _cache.PACKAGE_TO_REPOSITORY.clear()
    for module in (_cache, message_registry):
        module.clone_to_cache = _refuse_download
        module.get_message_file_path = _refuse_download

    msg_dir = Path(msg_dir).resolve()
    registry = sdk.get_registry(str(msg_dir))
    if Path(registry.messages_dir).resolve() != msg_dir:
        raise SetupError(f"the SDK registry was already created on {registry.messages_dir}")
    for msg_type in MSG_TYPES:
        path = registry.get_msg_file_path(msg_type)
        if path is None or msg_dir not in Path(path).resolve().parents:
            raise SetupError(f"{msg_type}: no definition under {msg_dir}")
    return sdk


def parse_router(endpoint: str):
    """(host, port) of a ``tcp/HOST:PORT`` endpoint, or UsageError."""
    match = re.fullmatch(r"(?:tcp|udp|quic|tls)/(\[[^\]]+\]|[^:/\[\]]+):(\d+)", endpoint)
    if not match:
        raise UsageError(f"--router {endpoint!r}: expected tcp/HOST:PORT")
    return match.group(1), int(match.group(2))


def connect(sdk, endpoint: str):
    """Open the SDK's (process-wide, singleton) Zenoh session on ``endpoint``, client mode.

    The SDK opens its session from its bundled rmw_zenoh-like config, then applies the
    ``ZENOH_CONFIG_OVERRIDE`` environment variable; ours is appended so it wins. Opening it
    here, before any message type is loaded, turns a missing router into a clear SetupError.
    Returns (host, port) for the SDK's ``router_ip``/``router_port`` arguments.
    """
    host, port = parse_router(endpoint)
    override = ";".join([
        'mode="client"',
        f"connect/endpoints={json.dumps([endpoint])}",
        "listen/endpoints=[]",
        "scouting/multicast/enabled=false",
    ])
    previous = os.environ.get("ZENOH_CONFIG_OVERRIDE", "").strip()
    os.environ["ZENOH_CONFIG_OVERRIDE"] = f"{previous};{override}" if previous else override
    try:
        sdk.ZenohSession.get_instance(host, port)
    except Exception as exc:
        raise SetupError(f"cannot connect to the Zenoh router {endpoint}: {exc}") from None
    return host, port


def checked_subscriber_class(sdk):
    """ROS2Subscriber that counts undecodable payloads instead of only logging a traceback."""

    class CheckedSubscriber(sdk.ROS2Subscriber):
        def __init__(self, *args, on_malformed, **kwargs):
            self._on_malformed = on_malformed
            super().__init__(*args, **kwargs)

        def _process_sample(self, sample):
            try:
                payload = bytes(sample.payload.to_bytes())
                msg = self.session_mgr.store.deserialize_cdr(payload, self.msg_type)
            except Exception as exc:  # any decoding failure is a malformed message
                self._on_malformed(exc)
                return
            self.callback(msg)

    return CheckedSubscriber


# --------------------------------------------------------------------------- arguments


def parse_names(text: str) -> list:
    names = [n.strip() for n in text.split(",") if n.strip()]
    if not names:
        raise UsageError("--names: at least one robot name is needed")
    for name in names:
        if not ROS_NAME.match(name):
            raise UsageError(f"--names: {name!r} is not a valid ROS name token "
                             "(letter first, then letters, digits, '_')")
    if len(set(names)) != len(names):
        raise UsageError(f"--names: duplicate names in {names}")
    if len(names) > MAX_ROBOTS:
        raise UsageError(f"--names: {len(names)} robots; "
                         f"the Robotarium allows at most {MAX_ROBOTS}")
    return names


def parse_poses(text: str, count: int) -> list:
    """``x,y,theta;x,y,theta;...`` (or a JSON list of triples), one per robot."""
    text = text.strip()
    try:
        if text.startswith("["):
            poses = [[float(v) for v in p] for p in json.loads(text)]
        else:
            poses = [[float(v) for v in p.split(",")] for p in text.split(";") if p.strip()]
    except (ValueError, TypeError) as exc:
        raise UsageError(f"--poses: cannot parse {text!r}: {exc}") from None
    if len(poses) != count:
        raise UsageError(f"--poses: {len(poses)} poses for {count} robots")
    for i, pose in enumerate(poses):
        if len(pose) != 3 or not all(math.isfinite(v) for v in pose):
            raise UsageError(f"--poses: pose {i} is {pose}; "
                             "expected three finite numbers x,y,theta")
    return poses


def initial_condition_warnings(names: list, poses: list) -> list:
    """What the validator will count at the first step: robots off the arena or touching."""
    x0, y0, width, height = ARENA
    out = []
    for name, (x, y, _) in zip(names, poses):
        if not (x0 <= x <= x0 + width and y0 <= y <= y0 + height):
            out.append(f"{name} starts outside the arena [{x0}, {x0 + width}] x "
                       f"[{y0}, {y0 + height}] at ({x}, {y})")
    for i in range(len(poses)):
        for j in range(i + 1, len(poses)):
            d = math.dist(poses[i][:2], poses[j][:2])
            if d <= ROBOT_DIAMETER:
                out.append(f"{names[i]} and {names[j]} start {d:.3f} m apart "
                           f"(<= robot diameter {ROBOT_DIAMETER} m: counted as a collision)")
    return out


def parse_args(argv):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--router", default="tcp/127.0.0.1:7447", help="Zenoh router endpoint")
    p.add_argument("--domain", type=int, default=0, help="ROS domain id (default 0)")
    p.add_argument("--names", required=True,
                   help="comma-separated robot names, e.g. robot_3,robot_7")
    p.add_argument("--poses", help="initial poses 'x,y,theta;...' (or JSON [[x,y,theta],...]), one "
                                   "per name; default: the Robotarium's random initial conditions")
    p.add_argument("--seed", type=int, help="numpy seed for the random initial conditions")
    p.add_argument("--realtime", action=argparse.BooleanOptionalAction, default=True,
                   help="pace steps on the wall clock (default) or run as fast as possible")
    p.add_argument("--cmd-timeout", type=float, default=0.5,
                   help="seconds after which a robot's last command counts as zero (default 0.5)")
    p.add_argument("--lockstep", action="store_true",
                   help="step once each time every robot got a new command (for a lockstep "
                        "swarmseg run: one simulator step per world tick), instead of on a clock")
    p.add_argument("--speed", type=float, default=1.0,
                   help="with --realtime, simulated seconds per wall second (default 1)")
    p.add_argument("--max-steps", type=int, default=0, help="stop after this many steps (0: never)")
    p.add_argument("--report", help="write the JSON report here at the end")
    args = p.parse_args(argv)
    if args.domain < 0:
        raise UsageError("--domain must be >= 0")
    if args.cmd_timeout <= 0:
        raise UsageError("--cmd-timeout must be > 0")
    if args.max_steps < 0:
        raise UsageError("--max-steps must be >= 0")
    if not (args.speed > 0 and math.isfinite(args.speed)):
        raise UsageError(f"--speed = {args.speed}: must be > 0")
    return args


# --------------------------------------------------------------------------- simulator


def make_robotarium(names, poses, seed):
    """The Robotarium itself, without a figure; its own assertions become UsageError."""
    os.environ.setdefault("MPLBACKEND", "Agg")  # rps imports pyplot: never open a window
    try:
        from rps.robotarium import Robotarium
    except ImportError as exc:
        raise SetupError(f"{exc}: run with the python printed by scripts/py-env.sh") from None

    if seed is not None:
        np.random.seed(seed)
    initial = np.array(poses, dtype=float).T.copy() if poses is not None else np.array([])
    try:
        # sim_in_real_time only paces figure updates inside rps; this node paces itself.
        return Robotarium(number_of_robots=len(names), show_figure=False,
                          sim_in_real_time=False, initial_conditions=initial)
    except AssertionError as exc:
        raise UsageError(f"the Robotarium rejected the set-up: {exc}") from None


_VALIDATOR_KEYS = (("outside the boundaries", "boundary"), ("collided", "collision"),
                   ("actuator limits", "actuator"))


def run_validator(robotarium) -> dict:
    """Call ``call_at_scripts_end`` and parse what it prints.

    It prints '##### DEBUG OUTPUT #####', the estimated deployment time, then either one line
    'Simulation had <count> <description>' per kind of error (boundary, collision, actuator)
    or 'No errors in your simulation! ...'. It returns None; a SystemExit is caught too.
    """
    out = io.StringIO()
    exit_code = None
    exception = None
    with contextlib.redirect_stdout(out):
        try:
            robotarium.call_at_scripts_end()
        except SystemExit as exc:
            exit_code = exc.code
        except Exception as exc:
            exception = f"{type(exc).__name__}: {exc}"
    text = out.getvalue()
    errors = {}
    for count, description in re.findall(r"Simulation had (\d+) (.+)", text):
        key = next((k for phrase, k in _VALIDATOR_KEYS if phrase in description),
                   description.strip())
        errors[key] = errors.get(key, 0) + int(count)
    seconds = re.search(r"approximately (\d+) real seconds", text)
    return {
        "errors": errors,
        "no_errors_message": "No errors in your simulation" in text,
        "deployment_seconds": int(seconds.group(1)) if seconds else None,
        "output": text,
        "exit_code": exit_code,
        "exception": exception,
    }


# --------------------------------------------------------------------------- the node


class RobotariumNode:
    """The simulator, one cmd_vel subscriber and one odom publisher per robot."""

    def __init__(self, sdk, robotarium, names, domain, router, cmd_timeout):
        self.sdk = sdk
        self.sim = robotarium
        self.names = names
        self.cmd_timeout = cmd_timeout
        self.lock = threading.Lock()
        self.latest = [None] * len(names)  # (v, omega, monotonic receive time)
        self.received = {name: 0 for name in names}
        self.stepped_at = [0] * len(names)  # received count of each robot at the last step
        # per robot: the last COMMAND_LOG commands as [arrival unix ns, v, omega]
        self.command_log = {name: [] for name in names}
        self.malformed = 0
        self.steps = 0
        self.step_ns = round(robotarium.time_step * 1e9)

        host, port = router
        self.cls = {t: sdk.get_message_class(t) for t in MSG_TYPES}
        if any(c is None for c in self.cls.values()):
            missing = [t for t, c in self.cls.items() if c is None]
            raise SetupError(f"the SDK could not load {missing}")
        subscriber = checked_subscriber_class(sdk)
        self.pubs, self.subs = [], []
        for i, name in enumerate(names):
            common = dict(node_name=f"robotarium_{name}", domain_id=domain,
                          router_ip=host, router_port=port)
            self.pubs.append(sdk.ROS2Publisher(topic=f"/{name}/odom", msg_type=ODOMETRY, **common))
            self.subs.append(subscriber(topic=f"/{name}/cmd_vel", msg_type=TWIST,
                                        callback=self._command_callback(i),
                                        on_malformed=self._on_malformed, **common))

    def _command_callback(self, index):
        def on_twist(msg):
            v, omega = msg.linear.x, msg.angular.z
            with self.lock:
                if not (math.isfinite(v) and math.isfinite(omega)):
                    self.malformed += 1
                    return
                self.latest[index] = (float(v), float(omega), time.monotonic())
                self.received[self.names[index]] += 1
                log = self.command_log[self.names[index]]
                log.append([time.time_ns(), float(v), float(omega)])
                if len(log) > COMMAND_LOG:
                    del log[: len(log) - COMMAND_LOG]
        return on_twist

    def _on_malformed(self, _exc):
        with self.lock:
            self.malformed += 1

    def commands(self):
        """(v, omega) per robot: the latest command, or zero if none or stale."""
        now = time.monotonic()
        with self.lock:
            latest = list(self.latest)
        return [(c[0], c[1]) if c is not None and now - c[2] <= self.cmd_timeout else (0.0, 0.0)
                for c in latest]

    def step(self):
        cmds = self.commands()
        self.sim.get_poses()  # rps requires one get_poses() before each step()
        velocities = np.array([[v for v, _ in cmds], [w for _, w in cmds]], dtype=float)
        self.sim.set_velocities(np.arange(len(self.names)), velocities)
        self.sim.step()
        self.steps += 1

    def publish_odometry(self):
        c = self.cls
        total_ns = self.steps * self.step_ns
        stamp = c["builtin_interfaces/msg/Time"](sec=total_ns // 1_000_000_000,
                                                 nanosec=total_ns % 1_000_000_000)
        header = c["std_msgs/msg/Header"](stamp=stamp, frame_id="world")
        zeros36 = np.zeros(36)
        poses, velocities = self.sim.poses, self.sim.velocities
        vec3, quat = c["geometry_msgs/msg/Vector3"], c["geometry_msgs/msg/Quaternion"]
        for i, name in enumerate(self.names):
            x, y, theta = (float(poses[k, i]) for k in range(3))
            v, omega = float(velocities[0, i]), float(velocities[1, i])
            pose = c["geometry_msgs/msg/Pose"](
                position=c["geometry_msgs/msg/Point"](x=x, y=y, z=0.0),
                orientation=quat(x=0.0, y=0.0, z=math.sin(theta / 2), w=math.cos(theta / 2)))
            twist = c["geometry_msgs/msg/Twist"](linear=vec3(x=v, y=0.0, z=0.0),
                                                 angular=vec3(x=0.0, y=0.0, z=omega))
            self.pubs[i].publish(
                header=header,
                child_frame_id=f"{name}/base_link",
                pose=c["geometry_msgs/msg/PoseWithCovariance"](pose=pose, covariance=zeros36),
                twist=c["geometry_msgs/msg/TwistWithCovariance"](twist=twist, covariance=zeros36))

    def all_commanded(self):
        """Has every robot received a command since the last step?"""
        with self.lock:
            fresh = all(self.received[n] > self.stepped_at[i] for i, n in enumerate(self.names))
            if fresh:
                self.stepped_at = [self.received[n] for n in self.names]
            return fresh

    def run_lockstep(self, stop, max_steps):
        """One step per round of commands (every robot has a new one).

        Until the first step the t = 0 odometry is repeated every 100 ms (same stamp), as a
        driver publishing at its own rate would: a subscriber that comes later (the bridge,
        whose world waits for every robot's first pose before tick 0) still hears it."""
        self.publish_odometry()
        published = time.monotonic()
        while not stop.is_set():
            if max_steps and self.steps >= max_steps:
                return "max_steps"
            if not self.all_commanded():
                if self.steps == 0 and time.monotonic() - published > 0.1:
                    self.publish_odometry()
                    published = time.monotonic()
                stop.wait(0.0002)
                continue
            self.step()
            self.publish_odometry()
        return "signal"

    def run(self, stop, max_steps, realtime, speed=1.0):
        """Step until ``stop`` is set or ``max_steps`` is reached; returns why it stopped."""
        dt = self.sim.time_step / speed
        self.publish_odometry()
        deadline = time.monotonic()
        while not stop.is_set():
            if max_steps and self.steps >= max_steps:
                return "max_steps"
            self.step()
            self.publish_odometry()
            if realtime:
                deadline += dt
                lag = deadline - time.monotonic()
                if lag > 0:
                    stop.wait(lag)
                elif lag < -dt:  # fell behind by more than a step: don't burst to catch up
                    deadline = time.monotonic()
        return "signal"

    def close(self):
        for entity in self.subs + self.pubs:
            with contextlib.suppress(Exception):
                entity.close()
        with contextlib.suppress(Exception):
            self.sdk.ZenohSession.get_instance().close()

    def counts(self):
        with self.lock:
            return dict(self.received), self.malformed, {k: list(v) for k, v in self.command_log.items()}


# --------------------------------------------------------------------------- main


def write_report(path, report):
    if not path:
        return
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(report, indent=2) + "\n")
    tmp.replace(path)


class StopFlag:
    """What the signal handlers set: a plain attribute, no lock. (A ``threading.Event`` set from
    a handler can deadlock: the handler runs in the main thread, and if the signal lands while
    that thread holds the Event's condition lock inside ``Event.wait`` — the lockstep loop waits
    0.2 ms at a time, thousands of times a second — ``set`` blocks on that lock for ever. Seen
    once in CI: the node never exited after SIGTERM.)"""

    def __init__(self):
        self.flag = False

    def set(self):
        self.flag = True

    def is_set(self):
        return self.flag

    def wait(self, timeout):
        if not self.flag and timeout > 0:
            time.sleep(timeout)
        return self.flag


def main(argv=None) -> int:
    stop = StopFlag()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    signal.signal(signal.SIGINT, lambda *_: stop.set())

    report_path = None
    try:
        args = parse_args(argv)
        report_path = args.report
        names = parse_names(args.names)
        poses = parse_poses(args.poses, len(names)) if args.poses else None
        parse_router(args.router)  # validate --router before anything slow
        robotarium = make_robotarium(names, poses, args.seed)
        initial = robotarium.poses.T.tolist()
        warnings = initial_condition_warnings(names, initial)
        for w in warnings:
            print(f"robotarium_node: warning: {w}", file=sys.stderr)
        sdk = sdk_offline()
        router = connect(sdk, args.router)
        try:
            node = RobotariumNode(sdk, robotarium, names, args.domain, router, args.cmd_timeout)
        except (UsageError, SetupError):
            raise
        except Exception as exc:
            raise SetupError(f"cannot join the ROS 2 graph via {args.router}: "
                             f"{type(exc).__name__}: {exc}") from None
    except UsageError as exc:
        print(f"robotarium_node: error: {exc}", file=sys.stderr)
        write_report(report_path, {"error": str(exc), "steps": 0})
        return 2
    except SetupError as exc:
        print(f"robotarium_node: error: {exc}", file=sys.stderr)
        write_report(report_path, {"error": str(exc), "steps": 0})
        return 3

    print("READY", flush=True)
    try:
        if args.lockstep:
            stopped_by = node.run_lockstep(stop, args.max_steps)
        else:
            stopped_by = node.run(stop, args.max_steps, args.realtime, args.speed)
    finally:
        received, malformed, command_log = node.counts()
        node.close()
    validator = run_validator(robotarium)
    report = {
        "steps": node.steps,
        "validator_errors": validator["errors"],
        "final_poses": robotarium.poses.T.tolist(),
        "names": names,
        "commands_received": received,
        "command_log": command_log,
        "malformed": malformed,
        "stopped_by": stopped_by,
        "sim_time": node.steps * robotarium.time_step,
        "time_step": robotarium.time_step,
        "realtime": args.realtime,
        "speed": args.speed,
        "lockstep": args.lockstep,
        "initial_poses": initial,
        "initial_warnings": warnings,
        "validator": {k: validator[k] for k in ("no_errors_message", "deployment_seconds",
                                                "output", "exit_code", "exception")},
        "error": None,
    }
    write_report(args.report, report)
    print(validator["output"], end="", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
