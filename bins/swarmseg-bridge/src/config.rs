//! The bridge's TOML file (docs/bridge.md gives a complete one): where the Zenoh router is,
//! which ROS 2 topics and types each robot has, its body, and the safety limits.

use crate::body::VelocitySource;
use crate::ros2::MsgType;
use serde::{Deserialize, Serialize};
use std::path::Path;
use swarmseg_core::unicycle::UnicycleLimits;

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BridgeConfig {
    #[serde(default)]
    pub zenoh: ZenohFile,
    #[serde(default)]
    pub defaults: RobotDefaults,
    #[serde(default)]
    pub safety: SafetyFile,
    /// One entry per bridged robot; robots given only by `--robots` get `name_template`.
    #[serde(default, rename = "robot")]
    pub robots: Vec<RobotFile>,
    /// Which robots the bridge speaks to: ROS 2 over Zenoh (the tables above) or MAVLink
    /// (`[mavlink]`, docs/mavlink.md).
    #[serde(default)]
    pub backend: Backend,
    #[serde(default)]
    pub mavlink: crate::mavlink::config::MavlinkFile,
}

/// The bridge's backend (`backend = "ros2"` or `"mavlink"`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Backend {
    #[default]
    Ros2,
    Mavlink,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ZenohFile {
    /// "client" (through a router, rmw_zenoh's default) or "peer".
    #[serde(default = "default_mode")]
    pub mode: String,
    /// Endpoints to connect to, e.g. "tcp/127.0.0.1:7447" (rmw_zenoh's router default).
    #[serde(default = "default_connect")]
    pub connect: Vec<String>,
    #[serde(default)]
    pub listen: Vec<String>,
    /// ROS_DOMAIN_ID.
    #[serde(default)]
    pub domain_id: u32,
    #[serde(default = "default_node")]
    pub node_name: String,
    #[serde(default = "default_ns")]
    pub namespace: String,
}

fn default_mode() -> String {
    "client".into()
}
fn default_connect() -> Vec<String> {
    vec!["tcp/127.0.0.1:7447".into()]
}
fn default_node() -> String {
    "swarmseg_bridge".into()
}
fn default_ns() -> String {
    "/".into()
}

impl Default for ZenohFile {
    fn default() -> Self {
        Self {
            mode: default_mode(),
            connect: default_connect(),
            listen: Vec::new(),
            domain_id: 0,
            node_name: default_node(),
            namespace: default_ns(),
        }
    }
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RobotDefaults {
    /// Robot names for ids given without an entry; `{id}` is replaced by the robot id.
    #[serde(default = "default_template")]
    pub name_template: String,
    /// `twist` or `twist_stamped`.
    #[serde(default = "default_command")]
    pub command: MsgType,
    /// `odometry` or `pose_stamped` (e.g. motion capture).
    #[serde(default = "default_feedback")]
    pub feedback: MsgType,
    /// Topic templates; `{name}` is the robot's name. A relative name goes under
    /// `zenoh.namespace`, as in ROS 2.
    #[serde(default = "default_cmd_topic")]
    pub cmd_topic: String,
    #[serde(default = "default_pose_topic")]
    pub pose_topic: String,
    /// d_a of App. A.1.2 eq. (A.8), metres.
    #[serde(default = "default_projection")]
    pub projection_distance: f64,
    #[serde(default = "default_wheel_radius")]
    pub wheel_radius: f64,
    #[serde(default = "default_axle")]
    pub axle_length: f64,
    #[serde(default = "default_wheel_speed")]
    pub max_wheel_speed: f64,
    /// frame_id of stamped commands.
    #[serde(default)]
    pub frame_id: String,
    /// Where (v, ω) come from: `twist`, `differentiate` or `auto` (docs/bridge.md).
    #[serde(default)]
    pub velocity_source: VelocitySource,
    /// τ of the differentiator's low-pass, ms (0: raw finite differences).
    #[serde(default = "default_velocity_filter")]
    pub velocity_filter_ms: f64,
}

fn default_velocity_filter() -> f64 {
    30.0
}

fn default_template() -> String {
    "robot_{id}".into()
}
fn default_command() -> MsgType {
    MsgType::Twist
}
fn default_feedback() -> MsgType {
    MsgType::Odometry
}
fn default_cmd_topic() -> String {
    "{name}/cmd_vel".into()
}
fn default_pose_topic() -> String {
    "{name}/odom".into()
}
fn default_projection() -> f64 {
    0.05
}
fn default_wheel_radius() -> f64 {
    swarmseg_core::unicycle::UnicycleLimits::robotarium().wheel_radius
}
fn default_axle() -> f64 {
    swarmseg_core::unicycle::UnicycleLimits::robotarium().axle_length
}
fn default_wheel_speed() -> f64 {
    swarmseg_core::unicycle::UnicycleLimits::robotarium().max_wheel_speed
}

impl Default for RobotDefaults {
    fn default() -> Self {
        Self {
            name_template: default_template(),
            command: default_command(),
            feedback: default_feedback(),
            cmd_topic: default_cmd_topic(),
            pose_topic: default_pose_topic(),
            projection_distance: default_projection(),
            wheel_radius: default_wheel_radius(),
            axle_length: default_axle(),
            max_wheel_speed: default_wheel_speed(),
            frame_id: String::new(),
            velocity_source: VelocitySource::default(),
            velocity_filter_ms: default_velocity_filter(),
        }
    }
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RobotFile {
    pub id: u32,
    #[serde(default)]
    pub name: Option<String>,
    #[serde(default)]
    pub cmd_topic: Option<String>,
    #[serde(default)]
    pub pose_topic: Option<String>,
    #[serde(default)]
    pub command: Option<MsgType>,
    #[serde(default)]
    pub feedback: Option<MsgType>,
    #[serde(default)]
    pub velocity_source: Option<VelocitySource>,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SafetyFile {
    /// Zero velocity when the world or the robot's controller is silent this long (ms).
    #[serde(default = "default_watchdog")]
    pub watchdog_ms: f64,
    /// Zero velocity when no accepted pose of the robot arrived for this long (ms): the bridge
    /// never steers on a pose it no longer gets (mocap dropout, a driver restart).
    #[serde(default = "default_pose_timeout")]
    pub pose_timeout_ms: f64,
    /// Give up (exit 1) when the world has not accepted the claim within this many seconds.
    #[serde(default = "default_claim_wait")]
    pub claim_wait_s: f64,
    /// Drop pose reports whose attachment timestamp is older than this (ms; 0 = no check).
    #[serde(default = "default_max_age")]
    pub max_pose_age_ms: f64,
    /// The box the controlled points must stay in, metres (both or neither).
    #[serde(default)]
    pub arena_min: Option<[f64; 2]>,
    #[serde(default)]
    pub arena_max: Option<[f64; 2]>,
    /// Zero commands sent to every robot on shutdown (and repeated while stopped, every
    /// `stop_period_ms`).
    #[serde(default = "default_stop_repeats")]
    pub stop_repeats: u32,
    #[serde(default = "default_stop_period")]
    pub stop_period_ms: f64,
    /// Seconds the bridge keeps its robots stopped after the world disappeared, then exits.
    #[serde(default = "default_linger")]
    pub world_gone_exit_s: f64,
    /// A barrier-certificate safety filter over the bridged robots' controlled points, as the
    /// Robotarium applies before sending (a QP, solved by clarabel; `crate::barrier`).
    #[serde(default)]
    pub barrier: bool,
    /// γ of the barrier (class-K h³, as the Robotarium's).
    #[serde(default = "default_barrier_gain")]
    pub barrier_gain: f64,
    /// Least distance between two controlled points, m: the robot diameter plus twice the
    /// projection distance keeps the bodies apart whatever their headings (0.11 + 0.1 + margin).
    #[serde(default = "default_barrier_distance")]
    pub barrier_safety_distance: f64,
    /// Also keep clear of the simulated robots within R_com of a bridged one (the world sends
    /// their points). Off by default: they do not yield, and in our tests the bridged robots
    /// were then pushed off their rings (no segregation within 1,200 ticks).
    #[serde(default)]
    pub barrier_neighbours: bool,
    /// Speed limit of the filtered point velocities, m/s.
    #[serde(default = "default_barrier_speed")]
    pub barrier_max_speed: f64,
}

fn default_barrier_gain() -> f64 {
    100.0
}
fn default_barrier_distance() -> f64 {
    0.22
}
fn default_barrier_speed() -> f64 {
    0.2
}

fn default_pose_timeout() -> f64 {
    500.0
}
fn default_claim_wait() -> f64 {
    30.0
}
fn default_watchdog() -> f64 {
    250.0
}
fn default_max_age() -> f64 {
    500.0
}
fn default_stop_repeats() -> u32 {
    5
}
fn default_stop_period() -> f64 {
    100.0
}
fn default_linger() -> f64 {
    2.0
}

impl Default for SafetyFile {
    fn default() -> Self {
        Self {
            watchdog_ms: default_watchdog(),
            pose_timeout_ms: default_pose_timeout(),
            claim_wait_s: default_claim_wait(),
            max_pose_age_ms: default_max_age(),
            arena_min: None,
            arena_max: None,
            stop_repeats: default_stop_repeats(),
            stop_period_ms: default_stop_period(),
            world_gone_exit_s: default_linger(),
            barrier: false,
            barrier_neighbours: false,
            barrier_gain: default_barrier_gain(),
            barrier_safety_distance: default_barrier_distance(),
            barrier_max_speed: default_barrier_speed(),
        }
    }
}

/// One bridged robot, resolved.
#[derive(Clone, Debug, PartialEq)]
pub struct RobotSpec {
    pub id: u32,
    pub name: String,
    pub cmd_topic: String,
    pub pose_topic: String,
    pub command: MsgType,
    pub feedback: MsgType,
    pub velocity_source: VelocitySource,
}

#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    #[error("{path}: {message}")]
    Parse { path: String, message: String },
    #[error("{path}: {field} = {value}: {constraint}")]
    Invalid {
        path: String,
        field: String,
        value: String,
        constraint: String,
    },
}

impl BridgeConfig {
    pub fn load(path: &Path) -> Result<Self, ConfigError> {
        let text = std::fs::read_to_string(path).map_err(|e| ConfigError::Parse {
            path: path.display().to_string(),
            message: e.to_string(),
        })?;
        Self::parse(&text, &path.display().to_string())
    }

    pub fn parse(text: &str, path: &str) -> Result<Self, ConfigError> {
        let c: Self = toml::from_str(text).map_err(|e| ConfigError::Parse {
            path: path.into(),
            message: e.to_string(),
        })?;
        c.check(path)?;
        Ok(c)
    }

    fn check(&self, path: &str) -> Result<(), ConfigError> {
        self.check_zenoh(path)?;
        self.check_defaults(path)?;
        self.check_positive(path)?;
        self.check_safety(path)?;
        self.check_robots(path)?;
        self.check_mavlink(path)
    }

    /// The zenoh mode, its endpoints and the node name.
    fn check_zenoh(&self, path: &str) -> Result<(), ConfigError> {
        let bad =
            |field: &str, value: String, constraint: &str| invalid(path, field, value, constraint);
        if !matches!(self.zenoh.mode.as_str(), "client" | "peer") {
            return Err(bad(
                "zenoh.mode",
                format!("{:?}", self.zenoh.mode),
                "must be \"client\" or \"peer\"",
            ));
        }
        if self.zenoh.connect.is_empty() && self.zenoh.listen.is_empty() {
            return Err(bad(
                "zenoh.connect",
                "[]".into(),
                "must name an endpoint (e.g. \"tcp/127.0.0.1:7447\") when zenoh.listen is empty",
            ));
        }
        for (k, e) in self
            .zenoh
            .connect
            .iter()
            .chain(&self.zenoh.listen)
            .enumerate()
        {
            if !e.contains('/') {
                return Err(bad(
                    &format!("zenoh endpoint [{k}]"),
                    format!("{e:?}"),
                    "must look like \"tcp/HOST:PORT\"",
                ));
            }
        }
        let n = &self.zenoh.node_name;
        if n.is_empty() || !n.chars().all(|c| c.is_ascii_alphanumeric() || c == '_') {
            return Err(bad(
                "zenoh.node_name",
                format!("{n:?}"),
                "must be a ROS 2 node name: letters, digits and '_'",
            ));
        }
        Ok(())
    }

    /// The default command and feedback message types.
    fn check_defaults(&self, path: &str) -> Result<(), ConfigError> {
        let bad =
            |field: &str, value: String, constraint: &str| invalid(path, field, value, constraint);
        let d = &self.defaults;
        if !matches!(d.command, MsgType::Twist | MsgType::TwistStamped) {
            return Err(bad(
                "defaults.command",
                format!("{:?}", d.command),
                "must be \"twist\" or \"twist_stamped\"",
            ));
        }
        if !matches!(d.feedback, MsgType::Odometry | MsgType::PoseStamped) {
            return Err(bad(
                "defaults.feedback",
                format!("{:?}", d.feedback),
                "must be \"odometry\" or \"pose_stamped\"",
            ));
        }
        Ok(())
    }

    /// The lengths, speeds, gains and periods that must be finite and > 0.
    fn check_positive(&self, path: &str) -> Result<(), ConfigError> {
        let bad =
            |field: &str, value: String, constraint: &str| invalid(path, field, value, constraint);
        let d = &self.defaults;
        for (f, v) in [
            ("defaults.projection_distance", d.projection_distance),
            ("defaults.wheel_radius", d.wheel_radius),
            ("defaults.axle_length", d.axle_length),
            ("defaults.max_wheel_speed", d.max_wheel_speed),
            ("safety.watchdog_ms", self.safety.watchdog_ms),
            ("safety.pose_timeout_ms", self.safety.pose_timeout_ms),
            ("safety.claim_wait_s", self.safety.claim_wait_s),
            ("safety.stop_period_ms", self.safety.stop_period_ms),
            ("safety.world_gone_exit_s", self.safety.world_gone_exit_s),
            ("safety.barrier_gain", self.safety.barrier_gain),
            (
                "safety.barrier_safety_distance",
                self.safety.barrier_safety_distance,
            ),
            ("safety.barrier_max_speed", self.safety.barrier_max_speed),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(bad(f, v.to_string(), "must be > 0"));
            }
        }
        Ok(())
    }

    /// The stop repeats, the pose age and the arena's corners.
    fn check_safety(&self, path: &str) -> Result<(), ConfigError> {
        let bad =
            |field: &str, value: String, constraint: &str| invalid(path, field, value, constraint);
        if self.safety.stop_repeats == 0 {
            return Err(bad(
                "safety.stop_repeats",
                "0".into(),
                "must be at least 1 (the final stop on shutdown)",
            ));
        }
        if !(self.safety.max_pose_age_ms.is_finite() && self.safety.max_pose_age_ms >= 0.0) {
            return Err(bad(
                "safety.max_pose_age_ms",
                self.safety.max_pose_age_ms.to_string(),
                "must be ≥ 0 (0 = no age check)",
            ));
        }
        let tau = self.defaults.velocity_filter_ms;
        if !(tau.is_finite() && tau >= 0.0) {
            return Err(bad(
                "defaults.velocity_filter_ms",
                tau.to_string(),
                "must be ≥ 0 (0 = raw finite differences)",
            ));
        }
        match (self.safety.arena_min, self.safety.arena_max) {
            (None, None) => {}
            (Some(lo), Some(hi)) => {
                if !(lo[0] < hi[0] && lo[1] < hi[1]) {
                    return Err(bad(
                        "safety.arena_max",
                        format!("{hi:?}"),
                        "must be above safety.arena_min in x and y",
                    ));
                }
            }
            _ => {
                return Err(bad(
                    "safety.arena_min",
                    format!("{:?}", self.safety.arena_min),
                    "arena_min and arena_max go together",
                ));
            }
        }
        Ok(())
    }

    /// No robot id twice.
    fn check_robots(&self, path: &str) -> Result<(), ConfigError> {
        let bad =
            |field: &str, value: String, constraint: &str| invalid(path, field, value, constraint);
        let mut seen = std::collections::BTreeSet::new();
        for (k, r) in self.robots.iter().enumerate() {
            if !seen.insert(r.id) {
                return Err(bad(
                    &format!("robot[{k}].id"),
                    r.id.to_string(),
                    "must not repeat a robot id",
                ));
            }
        }
        Ok(())
    }

    pub fn limits(&self) -> UnicycleLimits {
        UnicycleLimits {
            wheel_radius: self.defaults.wheel_radius,
            axle_length: self.defaults.axle_length,
            max_wheel_speed: self.defaults.max_wheel_speed,
        }
    }

    /// The robots to bridge: `ids` (from `--robots`) if given, else every `[[robot]]` entry.
    pub fn resolve(&self, ids: Option<&[u32]>) -> Result<Vec<RobotSpec>, String> {
        let ids: Vec<u32> = match ids {
            Some(v) => v.to_vec(),
            None => self.robots.iter().map(|r| r.id).collect(),
        };
        if ids.is_empty() {
            return Err("no robots to bridge: give --robots 3,7 or [[robot]] entries".into());
        }
        let d = &self.defaults;
        let mut out = Vec::new();
        for id in ids {
            let entry = self.robots.iter().find(|r| r.id == id);
            let name = entry
                .and_then(|r| r.name.clone())
                .unwrap_or_else(|| d.name_template.replace("{id}", &id.to_string()));
            let feedback = entry.and_then(|r| r.feedback).unwrap_or(d.feedback);
            let command = entry.and_then(|r| r.command).unwrap_or(d.command);
            let ns = &self.zenoh.namespace;
            let cmd = entry
                .and_then(|r| r.cmd_topic.clone())
                .unwrap_or_else(|| d.cmd_topic.replace("{name}", &name));
            let pose = entry
                .and_then(|r| r.pose_topic.clone())
                .unwrap_or_else(|| d.pose_topic.replace("{name}", &name));
            out.push(RobotSpec {
                id,
                cmd_topic: crate::ros2::qualify(ns, &cmd),
                pose_topic: crate::ros2::qualify(ns, &pose),
                name,
                command,
                feedback,
                velocity_source: entry
                    .and_then(|r| r.velocity_source)
                    .unwrap_or(d.velocity_source),
            });
        }
        Ok(out)
    }
}

/// The [`ConfigError::Invalid`] for `field` of the file at `path`.
fn invalid(path: &str, field: &str, value: String, constraint: &str) -> ConfigError {
    ConfigError::Invalid {
        path: path.into(),
        field: field.into(),
        value,
        constraint: constraint.into(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_resolve_to_ros_names() {
        let c = BridgeConfig::parse("", "x.toml").unwrap();
        let r = c.resolve(Some(&[3, 7])).unwrap();
        assert_eq!(r[0].name, "robot_3");
        assert_eq!(r[1].cmd_topic, "/robot_7/cmd_vel");
        assert_eq!(r[1].pose_topic, "/robot_7/odom");
        assert!(c.resolve(None).is_err());
    }

    #[test]
    fn entries_override_and_errors_name_the_field() {
        let c = BridgeConfig::parse(
            "[zenoh]\nnamespace = \"/lab\"\n[[robot]]\nid = 2\nname = \"gb_2\"\nfeedback = \"pose_stamped\"\npose_topic = \"mocap/gb_2\"\n",
            "x.toml",
        )
        .unwrap();
        let r = c.resolve(None).unwrap();
        assert_eq!(r[0].pose_topic, "/lab/mocap/gb_2");
        assert_eq!(r[0].cmd_topic, "/lab/gb_2/cmd_vel");
        assert_eq!(r[0].feedback, MsgType::PoseStamped);
        let e = BridgeConfig::parse("[safety]\nwatchdog_ms = -1\n", "b.toml")
            .unwrap_err()
            .to_string();
        assert!(e.contains("safety.watchdog_ms = -1"), "{e}");
        let e = BridgeConfig::parse("[zenoh]\nmode = \"router\"\n", "b.toml")
            .unwrap_err()
            .to_string();
        assert!(e.contains("zenoh.mode"), "{e}");
        let e = BridgeConfig::parse("[defaults]\ncommand = \"odometry\"\n", "b.toml")
            .unwrap_err()
            .to_string();
        assert!(e.contains("defaults.command"), "{e}");
        assert!(BridgeConfig::parse("[zenoh]\nbogus = 1\n", "b.toml").is_err());
        let e = BridgeConfig::parse("[defaults]\nvelocity_filter_ms = -5\n", "b.toml")
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("defaults.velocity_filter_ms = -5") && e.contains("≥ 0"),
            "{e}"
        );
        let e = BridgeConfig::parse("[defaults]\nvelocity_source = \"guess\"\n", "b.toml")
            .unwrap_err()
            .to_string();
        assert!(e.contains("velocity_source") && e.contains("auto"), "{e}");
        let c = BridgeConfig::parse(
            "[defaults]\nvelocity_source = \"twist\"\n[[robot]]\nid = 4\nvelocity_source = \"differentiate\"\n",
            "x.toml",
        )
        .unwrap();
        let r = c.resolve(Some(&[4, 5])).unwrap();
        assert_eq!(r[0].velocity_source, VelocitySource::Differentiate);
        assert_eq!(r[1].velocity_source, VelocitySource::Twist);
        assert_eq!(
            BridgeConfig::parse("", "x")
                .unwrap()
                .defaults
                .velocity_source,
            VelocitySource::Auto
        );
    }

    #[test]
    fn the_example_file_is_valid_and_states_the_defaults() {
        let path = concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../../examples/bridge-ros2.toml"
        );
        let c = BridgeConfig::load(Path::new(path)).unwrap();
        let d = BridgeConfig::parse("", "empty").unwrap();
        // the example's comment says "these are the defaults unless marked": keep it true
        assert_eq!(c.zenoh, d.zenoh);
        assert_eq!(c.defaults, d.defaults);
        let mut s = c.safety.clone();
        s.arena_min = None; // marked "not a default"
        s.arena_max = None;
        assert_eq!(s, d.safety);
    }
}
