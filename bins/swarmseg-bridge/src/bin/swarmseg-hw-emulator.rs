//! `swarmseg-hw-emulator --names robot_3,robot_7`: a stand-in for real robots, for demos and
//! tests without hardware.
//!
//! One ROS 2 node over Zenoh (rmw_zenoh's wire format and liveliness tokens, see
//! [`swarmseg_bridge::node`]) that simulates N differential-drive (unicycle) robots. Each robot
//! `<name>` subscribes `<name>/cmd_vel` (`geometry_msgs/msg/Twist` or `TwistStamped`: linear.x
//! = v, angular.z = ω) and publishes `<name>/odom` (`nav_msgs/msg/Odometry` or
//! `geometry_msgs/msg/PoseStamped`), relative names going under `--namespace`.
//!
//! Every period of `--rate` (paced on the wall clock) the emulator:
//!
//! 1. takes the commands that arrived (they are drained every millisecond while it waits, so
//!    arrival times are exact to about 1 ms): a payload that does not decode is counted as
//!    malformed and ignored; for the others it records the arrival time and, from the
//!    sample's attachment (and the header of a `TwistStamped`), the transport latency;
//! 2. applies every command whose arrival + `--latency-ms` has passed (the actuators' delay);
//! 3. zeroes the velocity if the command in force was applied more than `--cmd-timeout`
//!    seconds ago (the robot's own watchdog, like ROS 2's diff_drive_controller);
//! 4. integrates each robot over the wall time since the last step with
//!    `swarmseg_core::unicycle::step` (wheel-space saturation to `--max-wheel-speed`);
//! 5. publishes each robot's pose stamped with the wall clock, with Gaussian noise of std
//!    `--pose-noise` on x and y; odometry's twist is the (v, ω) actually applied (zero with
//!    `--zero-twist`, like a driver that fills only the pose).
//!
//! It prints `READY` once every publisher and subscriber exists, runs for `--duration` seconds
//! (0: until SIGINT / SIGTERM) and writes a JSON report to `--report`. Exit status: 0 done,
//! 2 bad arguments, 1 anything else (e.g. no router to connect to).

use anyhow::{Context, anyhow};
use clap::{Parser, ValueEnum};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use serde::Serialize;
use std::collections::{BTreeMap, VecDeque};
use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::{Duration, Instant};
use swarmseg_bridge::config::ZenohFile;
use swarmseg_bridge::node::{self, RosNode, RosPublisher, now_ns};
use swarmseg_bridge::ros2::{self, Measured, MsgType};
use swarmseg_bridge::safety::Watchdog;
use swarmseg_core::unicycle::{self, UnicycleCommand, UnicycleLimits, UnicycleState};
use swarmseg_runtime::cli::Interrupt;
use swarmseg_runtime::console;

const DEFAULT_CONNECT: &str = "tcp/127.0.0.1:7447";
/// How often the command queues are drained while waiting for the next step.
const POLL: Duration = Duration::from_millis(1);
/// Entries of each robot's command log kept for the report (the most recent ones).
const COMMAND_LOG_LEN: usize = 2000;
/// Latency samples kept for the percentiles (the most recent ones; count and max are exact).
const LATENCY_SAMPLES: usize = 200_000;
/// Spacing of the default initial poses, m.
const DEFAULT_SPACING: f64 = 0.3;
/// Highest accepted --rate, Hz (the queues are polled every millisecond).
const MAX_RATE: f64 = 1000.0;
/// Longest step integrated at once, in periods: after a stall (SIGSTOP, a loaded machine) the
/// robots do not jump.
const MAX_STEP_PERIODS: f64 = 5.0;

#[derive(Parser, Debug)]
#[command(
    version,
    allow_negative_numbers = true,
    about = "Emulate N differential-drive robots as one ROS 2 node over Zenoh (cmd_vel in, odometry out)"
)]
struct Args {
    /// Zenoh endpoint to connect to (repeatable) [default: tcp/127.0.0.1:7447; none for a
    /// peer given --listen].
    #[arg(long, value_name = "ENDPOINT")]
    connect: Vec<String>,
    /// Zenoh endpoint to listen on (repeatable), e.g. tcp/127.0.0.1:7448.
    #[arg(long, value_name = "ENDPOINT")]
    listen: Vec<String>,
    /// Zenoh session mode: through a router (rmw_zenoh's default) or as a peer.
    #[arg(long, value_enum, default_value_t = Mode::Client)]
    mode: Mode,
    /// ROS_DOMAIN_ID.
    #[arg(long, default_value_t = 0)]
    domain: u32,
    /// The ROS 2 node's name.
    #[arg(long, default_value = "swarmseg_hw_emulator")]
    node_name: String,
    /// The node's namespace; relative topic names go under it.
    #[arg(long, default_value = "/")]
    namespace: String,
    /// Robot names, e.g. robot_3,robot_7.
    #[arg(long, required = true, value_delimiter = ',')]
    names: Vec<String>,
    /// Command topic of each robot; {name} is replaced by the robot's name.
    #[arg(long, default_value = "{name}/cmd_vel", value_name = "TEMPLATE")]
    cmd_topic: String,
    /// Pose topic of each robot; {name} is replaced by the robot's name.
    #[arg(long, default_value = "{name}/odom", value_name = "TEMPLATE")]
    pose_topic: String,
    /// Initial poses "x,y,theta;x,y,theta" (m, m, rad), one per name [default: on the x axis,
    /// 0.3 m apart, centred on the origin, heading +x].
    #[arg(long, allow_hyphen_values = true)]
    poses: Option<String>,
    /// Physics and publish rate, Hz.
    #[arg(long, default_value_t = 50.0)]
    rate: f64,
    /// Pose message type published.
    #[arg(long, value_enum, default_value_t = Feedback::Odometry)]
    feedback: Feedback,
    /// Command message type subscribed.
    #[arg(long, value_enum, default_value_t = Command::Twist)]
    command: Command,
    /// Wheel radius, m (the defaults of the three limits are the Robotarium's GRITSbot).
    #[arg(long, default_value_t = UnicycleLimits::robotarium().wheel_radius)]
    wheel_radius: f64,
    /// Distance between the wheels, m.
    #[arg(long, default_value_t = UnicycleLimits::robotarium().axle_length)]
    axle_length: f64,
    /// Top wheel speed, rad/s (both wheels are scaled down together above it).
    #[arg(long, default_value_t = UnicycleLimits::robotarium().max_wheel_speed)]
    max_wheel_speed: f64,
    /// Actuator delay: a command takes effect this long after it arrived, ms.
    #[arg(long, default_value_t = 0.0)]
    latency_ms: f64,
    /// Standard deviation of the Gaussian noise on the published x and y, m.
    #[arg(long, default_value_t = 0.0)]
    pose_noise: f64,
    /// Seed of the pose noise (ChaCha8, one stream per robot).
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// The robot's own safety: zero velocity when the command in force is older than this, s.
    #[arg(long, default_value_t = 0.5)]
    cmd_timeout: f64,
    /// Run this many seconds, then exit (0: until SIGINT or SIGTERM).
    #[arg(long, default_value_t = 0.0)]
    duration: f64,
    /// Write a JSON report here at exit.
    #[arg(long)]
    report: Option<PathBuf>,
    /// frame_id of the published poses (odometry's child frame is "<name>/base_link").
    #[arg(long, default_value = "world")]
    frame_id: String,
    /// Publish odometry with a zero twist, as many real drivers do (the pose stays true).
    #[arg(long)]
    zero_twist: bool,
}

#[derive(ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
enum Mode {
    Client,
    Peer,
}

#[derive(ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
enum Feedback {
    Odometry,
    #[value(name = "pose_stamped", alias = "pose-stamped")]
    PoseStamped,
}

#[derive(ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
enum Command {
    Twist,
    #[value(name = "twist_stamped", alias = "twist-stamped")]
    TwistStamped,
}

// ---------------------------------------------------------------- arguments → set-up

/// One emulated robot, resolved from the arguments.
#[derive(Clone, Debug, PartialEq)]
struct RobotSetup {
    name: String,
    cmd_topic: String,
    pose_topic: String,
    pose: [f64; 3],
}

/// Everything the emulator runs with, checked.
#[derive(Clone, Debug)]
struct Setup {
    zenoh: ZenohFile,
    robots: Vec<RobotSetup>,
    command: MsgType,
    feedback: MsgType,
    limits: UnicycleLimits,
    period: Duration,
    latency: Duration,
    pose_noise: f64,
    seed: u64,
    cmd_timeout: f64,
    duration: Option<Duration>,
    frame_id: String,
    zero_twist: bool,
}

/// A ROS 2 name token: a letter or '_' first, then letters, digits and '_'.
fn is_token(s: &str) -> bool {
    let mut c = s.chars();
    c.next()
        .is_some_and(|f| f.is_ascii_alphabetic() || f == '_')
        && c.all(|ch| ch.is_ascii_alphanumeric() || ch == '_')
}

/// Tokens separated by single '/', no leading or trailing '/'.
fn is_relative_name(s: &str) -> bool {
    !s.is_empty() && s.split('/').all(is_token)
}

/// A fully qualified ROS 2 name: '/' then a relative name.
fn is_absolute_name(s: &str) -> bool {
    s.strip_prefix('/').is_some_and(is_relative_name)
}

fn check_names(names: &[String]) -> Result<Vec<String>, String> {
    let names: Vec<String> = names.iter().map(|n| n.trim().to_string()).collect();
    if names.is_empty() || names.iter().all(String::is_empty) {
        return Err("--names: at least one robot name is needed, e.g. robot_3,robot_7".into());
    }
    for n in &names {
        if !is_relative_name(n) {
            return Err(format!(
                "--names: {n:?} is not a ROS 2 name (letters, digits and '_', not starting \
                 with a digit; '/' only between such parts)"
            ));
        }
    }
    for (k, n) in names.iter().enumerate() {
        if names[..k].contains(n) {
            return Err(format!("--names: {n:?} is given twice"));
        }
    }
    Ok(names)
}

/// The topic of robot `name` from `template` (`--cmd-topic` or `--pose-topic`, named by
/// `arg`), fully qualified under `namespace`.
fn resolve_topic(arg: &str, template: &str, name: &str, namespace: &str) -> Result<String, String> {
    let topic = ros2::qualify(namespace, &template.replace("{name}", name));
    if is_absolute_name(&topic) {
        Ok(topic)
    } else {
        Err(format!(
            "{arg}: template {template:?} gives {topic:?} for robot {name:?}, which is not a \
             ROS 2 topic name (parts of letters, digits and '_' separated by single '/')"
        ))
    }
}

/// `x,y,theta;x,y,theta;...`, exactly `count` poses of three finite numbers.
fn parse_poses(text: &str, count: usize) -> Result<Vec<[f64; 3]>, String> {
    let parts: Vec<&str> = text
        .split(';')
        .map(str::trim)
        .filter(|p| !p.is_empty())
        .collect();
    if parts.is_empty() {
        return Err(format!(
            "--poses: {text:?} holds no pose; expected \"x,y,theta;x,y,theta\""
        ));
    }
    let mut poses = Vec::with_capacity(parts.len());
    for (k, p) in parts.iter().enumerate() {
        let fields: Vec<&str> = p.split(',').map(str::trim).collect();
        if fields.len() != 3 {
            return Err(format!(
                "--poses: pose {k} ({p:?}) has {} numbers; expected three: x,y,theta",
                fields.len()
            ));
        }
        let mut pose = [0.0; 3];
        for (slot, (field, axis)) in pose.iter_mut().zip(fields.iter().zip(["x", "y", "theta"])) {
            let v: f64 = field.parse().map_err(|_| {
                format!("--poses: pose {k} ({p:?}): {axis} = {field:?} is not a number")
            })?;
            if !v.is_finite() {
                return Err(format!(
                    "--poses: pose {k} ({p:?}): {axis} = {field} must be finite"
                ));
            }
            *slot = v;
        }
        poses.push(pose);
    }
    if poses.len() != count {
        return Err(format!("--poses: {} poses for {count} names", poses.len()));
    }
    Ok(poses)
}

/// `count` robots on the x axis, `DEFAULT_SPACING` apart, centred on the origin, heading +x.
fn default_poses(count: usize) -> Vec<[f64; 3]> {
    let mid = (count as f64 - 1.0) / 2.0;
    (0..count)
        .map(|k| [(k as f64 - mid) * DEFAULT_SPACING, 0.0, 0.0])
        .collect()
}

fn check_endpoint(arg: &str, e: &str) -> Result<(), String> {
    match e.split_once('/') {
        Some((proto, addr)) if !proto.is_empty() && !addr.is_empty() => Ok(()),
        _ => Err(format!(
            "{arg}: {e:?} is not a Zenoh endpoint; expected PROTOCOL/ADDRESS, e.g. \
             tcp/127.0.0.1:7447"
        )),
    }
}

/// `value` must be finite and > 0 (`positive`) or ≥ 0.
fn check_number(arg: &str, value: f64, positive: bool, what: &str) -> Result<(), String> {
    let ok = value.is_finite() && if positive { value > 0.0 } else { value >= 0.0 };
    if ok {
        Ok(())
    } else {
        let bound = if positive { "> 0" } else { "≥ 0" };
        Err(format!(
            "--{arg}: {value} must be finite and {bound} ({what})"
        ))
    }
}

fn setup(a: &Args) -> Result<Setup, String> {
    let names = check_names(&a.names)?;
    let connect = connect_endpoints(a)?;
    check_node_and_templates(a, names.len())?;
    let robots = robot_setups(a, &names)?;
    let limits = check_numbers(a)?;
    Ok(Setup {
        zenoh: ZenohFile {
            mode: match a.mode {
                Mode::Client => "client".into(),
                Mode::Peer => "peer".into(),
            },
            connect,
            listen: a.listen.clone(),
            domain_id: a.domain,
            node_name: a.node_name.clone(),
            namespace: a.namespace.clone(),
        },
        robots,
        command: match a.command {
            Command::Twist => MsgType::Twist,
            Command::TwistStamped => MsgType::TwistStamped,
        },
        feedback: match a.feedback {
            Feedback::Odometry => MsgType::Odometry,
            Feedback::PoseStamped => MsgType::PoseStamped,
        },
        limits,
        period: Duration::from_secs_f64(1.0 / a.rate),
        latency: Duration::from_secs_f64(a.latency_ms * 1e-3),
        pose_noise: a.pose_noise,
        seed: a.seed,
        cmd_timeout: a.cmd_timeout,
        duration: (a.duration > 0.0).then(|| Duration::from_secs_f64(a.duration)),
        frame_id: a.frame_id.clone(),
        zero_twist: a.zero_twist,
    })
}

/// The `--connect` and `--listen` endpoints; returns where to connect (the default unless a
/// listening peer).
fn connect_endpoints(a: &Args) -> Result<Vec<String>, String> {
    for e in &a.connect {
        check_endpoint("--connect", e)?;
    }
    for e in &a.listen {
        check_endpoint("--listen", e)?;
    }
    Ok(if !a.connect.is_empty() {
        a.connect.clone()
    } else if a.mode == Mode::Peer && !a.listen.is_empty() {
        Vec::new()
    } else {
        vec![DEFAULT_CONNECT.to_string()]
    })
}

/// The node name, the namespace, and `{name}` in the topic templates when several robots.
fn check_node_and_templates(a: &Args, robot_count: usize) -> Result<(), String> {
    if !is_token(&a.node_name) {
        return Err(format!(
            "--node-name: {:?} is not a ROS 2 node name (letters, digits and '_', not \
             starting with a digit)",
            a.node_name
        ));
    }
    if a.namespace != "/" && !is_absolute_name(&a.namespace) {
        return Err(format!(
            "--namespace: {:?} is not a ROS 2 namespace (\"/\" or \"/part/part\", parts of \
             letters, digits and '_')",
            a.namespace
        ));
    }
    if robot_count > 1 {
        for (arg, t) in [
            ("--cmd-topic", &a.cmd_topic),
            ("--pose-topic", &a.pose_topic),
        ] {
            if !t.contains("{name}") {
                return Err(format!(
                    "{arg}: template {t:?} has no {{name}}, so all {} robots would share one \
                     topic",
                    robot_count
                ));
            }
        }
    }
    Ok(())
}

/// Each robot's topics and pose; no topic used twice.
fn robot_setups(a: &Args, names: &[String]) -> Result<Vec<RobotSetup>, String> {
    let poses = match &a.poses {
        Some(text) => parse_poses(text, names.len())?,
        None => default_poses(names.len()),
    };
    let mut robots = Vec::with_capacity(names.len());
    for (name, pose) in names.iter().zip(poses) {
        robots.push(RobotSetup {
            cmd_topic: resolve_topic("--cmd-topic", &a.cmd_topic, name, &a.namespace)?,
            pose_topic: resolve_topic("--pose-topic", &a.pose_topic, name, &a.namespace)?,
            name: name.clone(),
            pose,
        });
    }
    let mut topics: Vec<&str> = Vec::new();
    for r in &robots {
        for t in [&r.cmd_topic, &r.pose_topic] {
            if topics.contains(&t.as_str()) {
                return Err(format!(
                    "--cmd-topic / --pose-topic: topic {t:?} is used twice (robot {:?})",
                    r.name
                ));
            }
            topics.push(t);
        }
    }
    Ok(robots)
}

/// The rate, the unicycle's limits, latency, noise, timeout and duration; returns the limits.
fn check_numbers(a: &Args) -> Result<UnicycleLimits, String> {
    check_number("rate", a.rate, true, "Hz")?;
    if a.rate > MAX_RATE {
        return Err(format!(
            "--rate: {} Hz is above the {MAX_RATE} Hz this emulator can pace",
            a.rate
        ));
    }
    check_number("wheel-radius", a.wheel_radius, true, "m")?;
    check_number("axle-length", a.axle_length, true, "m")?;
    check_number("max-wheel-speed", a.max_wheel_speed, true, "rad/s")?;
    check_number("latency-ms", a.latency_ms, false, "ms")?;
    check_number("pose-noise", a.pose_noise, false, "m, a standard deviation")?;
    check_number("cmd-timeout", a.cmd_timeout, true, "s")?;
    check_number("duration", a.duration, false, "s; 0 = until a signal")?;
    let limits = UnicycleLimits {
        wheel_radius: a.wheel_radius,
        axle_length: a.axle_length,
        max_wheel_speed: a.max_wheel_speed,
    };
    limits.validate()?;
    Ok(limits)
}

// ---------------------------------------------------------------- statistics

/// Latency samples in ms: exact count, mean and max; percentiles over the most recent ones.
#[derive(Debug, Default)]
struct Samples {
    recent: VecDeque<f64>,
    count: u64,
    sum: f64,
    max: f64,
}

#[derive(Debug, Serialize, PartialEq)]
struct Summary {
    count: u64,
    p50: f64,
    p99: f64,
    max: f64,
    mean: f64,
}

impl Samples {
    fn push(&mut self, ms: f64) {
        if self.recent.len() == LATENCY_SAMPLES {
            self.recent.pop_front();
        }
        self.recent.push_back(ms);
        self.max = if self.count == 0 {
            ms
        } else {
            self.max.max(ms)
        };
        self.count += 1;
        self.sum += ms;
    }

    fn summary(&self) -> Option<Summary> {
        if self.count == 0 {
            return None;
        }
        let mut v: Vec<f64> = self.recent.iter().copied().collect();
        Some(Summary {
            count: self.count,
            p50: swarmseg_core::metrics::percentile(&mut v, 0.5),
            p99: swarmseg_core::metrics::percentile(&mut v, 0.99),
            max: self.max,
            mean: self.sum / self.count as f64,
        })
    }
}

#[derive(Debug, Serialize, Default)]
struct Report {
    names: Vec<String>,
    cmd_topics: Vec<String>,
    pose_topics: Vec<String>,
    command_type: String,
    feedback_type: String,
    rate_hz: f64,
    steps: u64,
    elapsed_s: f64,
    /// "duration", "signal" or "error".
    stopped_by: String,
    /// True poses (no noise), [x, y, theta] per robot in --names order.
    initial_poses: Vec<[f64; 3]>,
    final_poses: Vec<[f64; 3]>,
    /// Commands decoded and queued, per robot.
    commands_received: BTreeMap<String, u64>,
    /// Payloads that did not decode as the command type, per robot (not applied).
    malformed: BTreeMap<String, u64>,
    /// Commands whose (v, ω) needed a wheel faster than --max-wheel-speed, per robot.
    saturated: BTreeMap<String, u64>,
    /// Times the command in force went stale (--cmd-timeout), per robot.
    timeouts: BTreeMap<String, u64>,
    /// Commands without a valid rmw_zenoh attachment, per robot.
    missing_attachments: BTreeMap<String, u64>,
    /// Steps that started more than one period late.
    overruns: u64,
    /// Arrival − attachment source timestamp, ms.
    latency_ms: Option<Summary>,
    /// Arrival − TwistStamped header stamp, ms (stamped commands only).
    #[serde(skip_serializing_if = "Option::is_none")]
    stamped_latency_ms: Option<Summary>,
    /// The last commands of each robot: [arrival unix ns, v, ω].
    command_log: BTreeMap<String, Vec<(i64, f64, f64)>>,
    error: Option<String>,
}

fn write_report(path: &Path, r: &Report) -> anyhow::Result<()> {
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    let tmp = path.with_extension("json.tmp");
    std::fs::write(&tmp, serde_json::to_string_pretty(r)? + "\n")
        .with_context(|| format!("writing {}", tmp.display()))?;
    std::fs::rename(&tmp, path).with_context(|| format!("writing {}", path.display()))
}

// ---------------------------------------------------------------- the robots

/// A command waiting for the actuator delay.
#[derive(Clone, Copy, Debug)]
struct Pending {
    due: Instant,
    v: f64,
    omega: f64,
}

struct Robot {
    name: String,
    child_frame: String,
    commands: node::StampedSubscriber,
    poses: RosPublisher,
    state: UnicycleState,
    pending: VecDeque<Pending>,
    /// The command in force (before the timeout).
    active: (f64, f64),
    watchdog: Watchdog,
    rng: ChaCha8Rng,
    received: u64,
    malformed: u64,
    saturated: u64,
    missing_attachments: u64,
    log: VecDeque<(i64, f64, f64)>,
}

/// Everything the drain of the command queues measures across robots.
#[derive(Debug, Default)]
struct Latencies {
    attachment: Samples,
    stamped: Samples,
}

impl Robot {
    /// Take every queued command: decode, record, and schedule it `latency` after arrival.
    fn drain(&mut self, s: &Setup, lat: &mut Latencies) {
        while let Some((arrived_ns, sample)) = self.commands.try_recv() {
            // the arrival as zenoh delivered it (stamped in its thread), on the monotonic clock
            let age = Duration::from_nanos((now_ns() - arrived_ns).max(0) as u64);
            let arrived = Instant::now().checked_sub(age).unwrap_or_else(Instant::now);
            let (payload, att) = node::split_sample(&sample);
            let (v, omega, stamp) = match ros2::decode_command(s.command, &payload) {
                Ok(c) => c,
                Err(e) => {
                    self.malformed += 1;
                    tracing::debug!(
                        "{}: malformed command ({} bytes): {e}",
                        self.name,
                        payload.len()
                    );
                    continue;
                }
            };
            self.received += 1;
            match att {
                Some(a) => lat.attachment.push((arrived_ns - a.stamp_ns) as f64 * 1e-6),
                None => self.missing_attachments += 1,
            }
            if let Some(t) = stamp {
                lat.stamped.push((arrived_ns - t) as f64 * 1e-6);
            }
            if unicycle::saturate(v, omega, &s.limits).2 < 1.0 {
                self.saturated += 1;
            }
            if self.log.len() == COMMAND_LOG_LEN {
                self.log.pop_front();
            }
            self.log.push_back((arrived_ns, v, omega));
            self.pending.push_back(Pending {
                due: arrived + s.latency,
                v,
                omega,
            });
        }
    }

    /// Apply the commands that are due, then integrate over `dt` seconds.
    fn step(&mut self, s: &Setup, now: Instant, t0: Instant, dt: f64) {
        while let Some(p) = self.pending.front().copied().filter(|p| p.due <= now) {
            self.pending.pop_front();
            self.active = (p.v, p.omega);
            self.watchdog.feed(p.due.duration_since(t0).as_secs_f64());
        }
        let (v, omega) = if self.watchdog.ok(now.duration_since(t0).as_secs_f64()) {
            self.active
        } else {
            (0.0, 0.0)
        };
        self.state = unicycle::step(
            &self.state,
            UnicycleCommand::Velocity { v, omega },
            &s.limits,
            dt,
        );
    }

    fn publish(&mut self, s: &Setup, noise: Option<&Normal<f64>>) -> anyhow::Result<()> {
        let (dx, dy) = match noise {
            Some(n) => (n.sample(&mut self.rng), n.sample(&mut self.rng)),
            None => (0.0, 0.0),
        };
        let m = Measured {
            stamp_ns: now_ns(),
            x: self.state.x + dx,
            y: self.state.y + dy,
            theta: self.state.theta,
            twist: Some(if s.zero_twist {
                (0.0, 0.0)
            } else {
                (self.state.v, self.state.omega)
            }),
        };
        self.poses.put(ros2::encode_measured(
            s.feedback,
            &m,
            &s.frame_id,
            &self.child_frame,
        ))
    }
}

// ---------------------------------------------------------------- main

fn main() -> ExitCode {
    swarmseg_runtime::cli::init();
    let args = Args::parse();
    let s = match setup(&args) {
        Ok(s) => s,
        Err(e) => {
            console::error(Some("swarmseg-hw-emulator"), &e);
            if let Some(p) = &args.report {
                let r = Report {
                    stopped_by: "error".into(),
                    error: Some(e),
                    ..Report::default()
                };
                let _ = write_report(p, &r);
            }
            return ExitCode::from(2);
        }
    };
    // SIGINT / SIGTERM end the run (the report says "signal")
    let quit = match Interrupt::install() {
        Ok(q) => q,
        Err(e) => {
            console::error(Some("swarmseg-hw-emulator"), e);
            return ExitCode::from(1);
        }
    };
    let mut report = Report {
        names: s.robots.iter().map(|r| r.name.clone()).collect(),
        cmd_topics: s.robots.iter().map(|r| r.cmd_topic.clone()).collect(),
        pose_topics: s.robots.iter().map(|r| r.pose_topic.clone()).collect(),
        command_type: s.command.ros_name().into(),
        feedback_type: s.feedback.ros_name().into(),
        rate_hz: 1.0 / s.period.as_secs_f64(),
        initial_poses: s.robots.iter().map(|r| r.pose).collect(),
        ..Report::default()
    };
    let result = run(&s, &mut report, &quit);
    if let Err(e) = &result {
        console::error(Some("swarmseg-hw-emulator"), format_args!("{e:#}"));
        report.stopped_by = "error".into();
        report.error = Some(format!("{e:#}"));
    }
    if let Some(p) = &args.report
        && let Err(e) = write_report(p, &report)
    {
        console::error(Some("swarmseg-hw-emulator"), format_args!("{e:#}"));
        return ExitCode::from(1);
    }
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(_) => ExitCode::from(1),
    }
}

fn run(s: &Setup, report: &mut Report, quit: &Interrupt) -> anyhow::Result<()> {
    let mut ros = RosNode::open(&s.zenoh)?;
    let mut robots = open_robots(s, &mut ros)?;
    let noise = pose_noise(s)?;
    {
        let mut out = std::io::stdout().lock();
        writeln!(out, "READY")?;
        out.flush()?;
    }
    let mut lat = Latencies::default();
    let t0 = Instant::now();
    for r in robots.iter_mut() {
        r.publish(s, noise.as_ref())?;
    }
    let stopped_by =
        step_until_stopped(s, &mut robots, noise.as_ref(), &mut lat, report, quit, t0)?;
    report.elapsed_s = t0.elapsed().as_secs_f64();
    report.stopped_by = stopped_by.into();
    record_robots(report, &robots);
    report.latency_ms = lat.attachment.summary();
    report.stamped_latency_ms = lat.stamped.summary();
    drop(robots);
    ros.close()
}

/// One emulated robot per setup entry, its topics open, at rest at its initial pose.
fn open_robots(s: &Setup, ros: &mut RosNode) -> anyhow::Result<Vec<Robot>> {
    let mut robots = Vec::with_capacity(s.robots.len());
    for (k, r) in s.robots.iter().enumerate() {
        let mut rng = ChaCha8Rng::seed_from_u64(s.seed);
        rng.set_stream(k as u64);
        let [x, y, theta] = r.pose;
        robots.push(Robot {
            name: r.name.clone(),
            child_frame: format!("{}/base_link", r.name),
            commands: ros.subscriber_stamped(&r.cmd_topic, s.command)?,
            poses: ros.publisher(&r.pose_topic, s.feedback)?,
            // through `step` once so θ is wrapped like every later pose
            state: unicycle::step(
                &UnicycleState::at_rest(x, y, theta),
                UnicycleCommand::Velocity { v: 0.0, omega: 0.0 },
                &s.limits,
                0.0,
            ),
            pending: VecDeque::new(),
            active: (0.0, 0.0),
            watchdog: Watchdog::new(s.cmd_timeout),
            rng,
            received: 0,
            malformed: 0,
            saturated: 0,
            missing_attachments: 0,
            log: VecDeque::new(),
        });
    }
    Ok(robots)
}

/// The pose noise's distribution, if any.
fn pose_noise(s: &Setup) -> anyhow::Result<Option<Normal<f64>>> {
    Ok(if s.pose_noise > 0.0 {
        Some(Normal::new(0.0, s.pose_noise).map_err(|e| anyhow!("--pose-noise: {e}"))?)
    } else {
        None
    })
}

/// Step the robots each period from `t0` until a signal or the duration; returns which.
fn step_until_stopped(
    s: &Setup,
    robots: &mut [Robot],
    noise: Option<&Normal<f64>>,
    lat: &mut Latencies,
    report: &mut Report,
    quit: &Interrupt,
    t0: Instant,
) -> anyhow::Result<&'static str> {
    let mut last = t0;
    let mut next = t0 + s.period;
    Ok('run: loop {
        // wait for the next step, taking commands as they arrive
        loop {
            for r in robots.iter_mut() {
                r.drain(s, lat);
            }
            if quit.is_set() {
                break 'run "signal";
            }
            let now = Instant::now();
            if now >= next {
                break;
            }
            std::thread::sleep((next - now).min(POLL));
        }
        let now = Instant::now();
        if s.duration.is_some_and(|d| now.duration_since(t0) >= d) {
            break 'run "duration";
        }
        let dt = now
            .duration_since(last)
            .as_secs_f64()
            .min(MAX_STEP_PERIODS * s.period.as_secs_f64());
        last = now;
        for r in robots.iter_mut() {
            r.step(s, now, t0, dt);
            r.publish(s, noise)?;
        }
        report.steps += 1;
        next += s.period;
        let after = Instant::now();
        if after > next + s.period {
            // more than a period behind: count it and do not burst to catch up
            report.overruns += 1;
            next = after + s.period;
        }
    })
}

/// Each robot's final pose and counters into the report.
fn record_robots(report: &mut Report, robots: &[Robot]) {
    for r in robots {
        report
            .final_poses
            .push([r.state.x, r.state.y, r.state.theta]);
        let n = r.name.clone();
        report.commands_received.insert(n.clone(), r.received);
        report.malformed.insert(n.clone(), r.malformed);
        report.saturated.insert(n.clone(), r.saturated);
        report.timeouts.insert(n.clone(), r.watchdog.trips);
        report
            .missing_attachments
            .insert(n.clone(), r.missing_attachments);
        report
            .command_log
            .insert(n, r.log.iter().copied().collect());
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn args(extra: &[&str]) -> Args {
        let mut v = vec!["swarmseg-hw-emulator", "--names", "robot_3,robot_7"];
        v.extend_from_slice(extra);
        Args::try_parse_from(v).unwrap()
    }

    fn err(extra: &[&str]) -> String {
        setup(&args(extra)).unwrap_err()
    }

    #[test]
    fn poses_parse_and_errors_name_the_pose() {
        assert_eq!(
            parse_poses(" 0,0,0 ; 0.5, -0.3 ,1.5;", 2).unwrap(),
            vec![[0.0, 0.0, 0.0], [0.5, -0.3, 1.5]]
        );
        let e = parse_poses("0,0,0;1,1,1;2,2,2", 2).unwrap_err();
        assert_eq!(e, "--poses: 3 poses for 2 names");
        let e = parse_poses("0,0;1,1,1", 2).unwrap_err();
        assert!(e.contains("pose 0") && e.contains("has 2 numbers"), "{e}");
        let e = parse_poses("0,0,0;1,abc,1", 2).unwrap_err();
        assert!(
            e.contains("pose 1") && e.contains("y = \"abc\" is not a number"),
            "{e}"
        );
        let e = parse_poses("0,0,inf", 1).unwrap_err();
        assert!(e.contains("theta = inf must be finite"), "{e}");
        let e = parse_poses(" ; ", 1).unwrap_err();
        assert!(e.contains("holds no pose"), "{e}");
    }

    #[test]
    fn default_poses_are_spread_on_a_line() {
        assert_eq!(default_poses(1), vec![[0.0, 0.0, 0.0]]);
        let p = default_poses(3);
        assert_eq!(p.len(), 3);
        assert!((p[0][0] + DEFAULT_SPACING).abs() < 1e-12);
        assert!(p[1][0].abs() < 1e-12);
        assert!((p[2][0] - DEFAULT_SPACING).abs() < 1e-12);
        assert!(p.iter().all(|q| q[1] == 0.0 && q[2] == 0.0));
    }

    #[test]
    fn defaults_give_ros_topics_and_robotarium_limits() {
        let s = setup(&args(&[])).unwrap();
        assert_eq!(s.zenoh.connect, vec![DEFAULT_CONNECT.to_string()]);
        assert_eq!(s.zenoh.mode, "client");
        assert_eq!(s.zenoh.node_name, "swarmseg_hw_emulator");
        assert_eq!(s.robots[0].cmd_topic, "/robot_3/cmd_vel");
        assert_eq!(s.robots[1].pose_topic, "/robot_7/odom");
        assert_eq!(s.limits, UnicycleLimits::robotarium());
        assert_eq!(s.command, MsgType::Twist);
        assert_eq!(s.feedback, MsgType::Odometry);
        assert_eq!(s.period, Duration::from_millis(20));
        assert_eq!(s.latency, Duration::ZERO);
        assert_eq!(s.duration, None);
        assert_eq!(s.cmd_timeout, 0.5);
    }

    #[test]
    fn options_override_the_defaults() {
        let s = setup(&args(&[
            "--namespace",
            "/lab",
            "--cmd-topic",
            "{name}/cmd",
            "--pose-topic",
            "/mocap/{name}",
            "--command",
            "twist_stamped",
            "--feedback",
            "pose_stamped",
            "--mode",
            "peer",
            "--listen",
            "tcp/127.0.0.1:7448",
            "--latency-ms",
            "30",
            "--duration",
            "2.5",
            "--poses",
            "-1,2,3;4,5,6",
        ]))
        .unwrap();
        assert_eq!(s.robots[0].cmd_topic, "/lab/robot_3/cmd");
        assert_eq!(s.robots[1].pose_topic, "/mocap/robot_7");
        assert_eq!(s.robots[0].pose, [-1.0, 2.0, 3.0]);
        assert_eq!(s.robots[1].pose, [4.0, 5.0, 6.0]);
        assert_eq!(s.command, MsgType::TwistStamped);
        assert_eq!(s.feedback, MsgType::PoseStamped);
        assert!(
            s.zenoh.connect.is_empty(),
            "a listening peer connects nowhere by default"
        );
        assert_eq!(s.latency, Duration::from_millis(30));
        assert_eq!(s.duration, Some(Duration::from_millis(2500)));
    }

    #[test]
    fn bad_arguments_are_named_with_value_and_constraint() {
        assert_eq!(
            err(&["--poses", "0,0,0;1,1,1;2,2,2"]),
            "--poses: 3 poses for 2 names"
        );
        let e = err(&["--rate", "0"]);
        assert!(e.starts_with("--rate: 0 must be finite and > 0"), "{e}");
        let e = err(&["--rate", "5000"]);
        assert!(e.starts_with("--rate: 5000 Hz"), "{e}");
        let e = err(&["--latency-ms", "-1"]);
        assert!(
            e.starts_with("--latency-ms: -1 must be finite and ≥ 0"),
            "{e}"
        );
        let e = err(&["--pose-noise", "NaN"]);
        assert!(e.starts_with("--pose-noise: NaN"), "{e}");
        let e = err(&["--cmd-timeout", "0"]);
        assert!(
            e.starts_with("--cmd-timeout: 0 must be finite and > 0"),
            "{e}"
        );
        let e = err(&["--wheel-radius", "-0.1"]);
        assert!(e.starts_with("--wheel-radius: -0.1"), "{e}");
        let e = err(&["--cmd-topic", "cmd_vel"]);
        assert!(
            e.contains("--cmd-topic") && e.contains("has no {name}"),
            "{e}"
        );
        let e = err(&["--pose-topic", "{name}//odom"]);
        assert!(
            e.contains("\"/robot_3//odom\"") && e.contains("not a ROS 2 topic"),
            "{e}"
        );
        let e = err(&["--connect", "localhost"]);
        assert!(e.starts_with("--connect: \"localhost\""), "{e}");
        let e = err(&["--namespace", "lab"]);
        assert!(e.starts_with("--namespace: \"lab\""), "{e}");
        let e = err(&["--node-name", "9lives"]);
        assert!(e.starts_with("--node-name: \"9lives\""), "{e}");
        let e = err(&["--pose-topic", "{name}/cmd_vel"]);
        assert!(e.contains("\"/robot_3/cmd_vel\" is used twice"), "{e}");
    }

    #[test]
    fn names_must_be_ros_names_and_distinct() {
        let bad = |n: &str| {
            let a = Args::try_parse_from(["x", "--names", n]).unwrap();
            setup(&a).unwrap_err()
        };
        assert!(bad("robot_3,robot_3").contains("\"robot_3\" is given twice"));
        assert!(bad("3robot").contains("\"3robot\" is not a ROS 2 name"));
        assert!(bad("robot-3").contains("\"robot-3\""));
        assert!(bad("robot_1,").contains("\"\""));
        assert!(bad("").contains("at least one robot name"));
        let a = Args::try_parse_from(["x", "--names", "lab/gb_1", "--cmd-topic", "cmd"]).unwrap();
        let s = setup(&a).unwrap();
        assert_eq!(s.robots[0].pose_topic, "/lab/gb_1/odom");
        assert_eq!(
            s.robots[0].cmd_topic, "/cmd",
            "one robot may use a fixed topic"
        );
        assert!(Args::try_parse_from(["x"]).is_err(), "--names is required");
        assert!(Args::try_parse_from(["x", "--names", "a", "--command", "odometry"]).is_err());
    }

    #[test]
    fn latency_summary_uses_nearest_rank() {
        let mut s = Samples::default();
        assert_eq!(s.summary(), None);
        for k in (1..=100).rev() {
            s.push(f64::from(k));
        }
        let m = s.summary().unwrap();
        assert_eq!((m.count, m.p50, m.p99, m.max), (100, 51.0, 99.0, 100.0));
        assert!((m.mean - 50.5).abs() < 1e-12);
    }
}
