//! `[mavlink]` of the bridge's TOML (docs/mavlink.md lists every field): the UDP address, the
//! autopilot's modes, the set-point kind and limits, the timeouts of the start-up sequence, and
//! one `[[mavlink.vehicle]]` per vehicle (robot id ↔ system id, and where its local NED origin
//! is in the world).

use crate::config::{Backend, BridgeConfig, ConfigError};
use serde::{Deserialize, Serialize};
use std::net::SocketAddr;

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MavlinkFile {
    /// The UDP address the bridge binds; the vehicles (or a mavlink-router / MAVProxy output)
    /// send to it, and the bridge answers each system id at the address its packets come from.
    #[serde(default = "default_listen")]
    pub listen: String,
    /// The bridge's own system and component id (a ground station's: 255 / 190).
    #[serde(default = "default_own_system")]
    pub system_id: u8,
    #[serde(default = "default_own_component")]
    pub component_id: u8,
    /// `ardupilot` (GUIDED = custom mode 4) or `px4` (OFFBOARD = main mode 6).
    #[serde(default)]
    pub autopilot: Autopilot,
    /// Switch every vehicle into the autopilot's external-control mode before the run.
    #[serde(default = "yes")]
    pub set_mode: bool,
    /// Arm every vehicle before the run (MAV_CMD_COMPONENT_ARM_DISARM).
    #[serde(default = "yes")]
    pub arm: bool,
    /// `velocity` or `acceleration` set-points (SET_POSITION_TARGET_LOCAL_NED).
    #[serde(default)]
    pub setpoint: Setpoint,
    /// `local_position_ned` or `odometry` (MAVLink ODOMETRY in MAV_FRAME_LOCAL_NED).
    #[serde(default)]
    pub feedback: Feedback,
    /// Norm limit of a velocity set-point, m/s.
    #[serde(default = "default_max_speed")]
    pub max_speed: f64,
    /// Norm limit of an acceleration set-point, m/s².
    #[serde(default = "default_max_accel")]
    pub max_accel: f64,
    /// The bridge's HEARTBEAT period, ms.
    #[serde(default = "default_heartbeat_period")]
    pub heartbeat_period_ms: f64,
    /// A vehicle whose HEARTBEAT stops this long is held (zero set-points) until it returns.
    #[serde(default = "default_heartbeat_timeout")]
    pub heartbeat_timeout_ms: f64,
    /// Seconds to wait for every vehicle's first HEARTBEAT and first position.
    #[serde(default = "default_connect_timeout")]
    pub connect_timeout_s: f64,
    /// Seconds each vehicle has to confirm the mode and then arming in its HEARTBEAT.
    #[serde(default = "default_arm_timeout")]
    pub arm_timeout_s: f64,
    /// COMMAND_LONG is repeated this often until the vehicle's HEARTBEAT shows the result, ms.
    #[serde(default = "default_retry")]
    pub command_retry_ms: f64,
    /// The world's z range the vehicles must stay in, metres (with `safety.arena_min/max` for
    /// x and y): outside it only set-points that bring the vehicle back pass.
    #[serde(default)]
    pub arena_z: Option<[f64; 2]>,
    #[serde(default, rename = "vehicle")]
    pub vehicles: Vec<VehicleFile>,
}

#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Autopilot {
    #[default]
    Ardupilot,
    Px4,
}

impl Autopilot {
    /// The custom mode of external control, as the vehicle's HEARTBEAT reports it: ArduCopter's
    /// GUIDED is 4; PX4 packs main mode OFFBOARD (6) into bits 16–23.
    pub fn external_mode(self) -> u32 {
        match self {
            Autopilot::Ardupilot => 4,
            Autopilot::Px4 => 6 << 16,
        }
    }

    pub fn mode_name(self) -> &'static str {
        match self {
            Autopilot::Ardupilot => "GUIDED",
            Autopilot::Px4 => "OFFBOARD",
        }
    }

    /// The (param2, param3) of MAV_CMD_DO_SET_MODE for that mode (param1 = custom mode flag).
    pub fn set_mode_params(self) -> (f32, f32) {
        match self {
            Autopilot::Ardupilot => (4.0, 0.0),
            Autopilot::Px4 => (6.0, 0.0),
        }
    }
}

#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Setpoint {
    #[default]
    Velocity,
    Acceleration,
}

#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Feedback {
    #[default]
    LocalPositionNed,
    Odometry,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VehicleFile {
    /// The swarmseg robot id.
    pub id: u32,
    /// The vehicle's MAVLink system id (1–255).
    pub system_id: u8,
    /// The autopilot's component id (MAV_COMP_ID_AUTOPILOT1 = 1).
    #[serde(default = "default_component")]
    pub component_id: u8,
    /// Where the vehicle's local NED origin is in the world's frame (x, y, z), metres.
    #[serde(default)]
    pub origin: [f64; 3],
    /// A name for logs and `bridge-<name>.json` (default `mav_<system_id>`).
    #[serde(default)]
    pub name: Option<String>,
}

fn default_listen() -> String {
    "127.0.0.1:14550".into()
}
fn default_own_system() -> u8 {
    255
}
fn default_own_component() -> u8 {
    190
}
fn default_component() -> u8 {
    1
}
fn yes() -> bool {
    true
}
fn default_max_speed() -> f64 {
    0.2
}
fn default_max_accel() -> f64 {
    1.0
}
fn default_heartbeat_period() -> f64 {
    1000.0
}
fn default_heartbeat_timeout() -> f64 {
    3000.0
}
fn default_connect_timeout() -> f64 {
    20.0
}
fn default_arm_timeout() -> f64 {
    10.0
}
fn default_retry() -> f64 {
    500.0
}

impl Default for MavlinkFile {
    fn default() -> Self {
        Self {
            listen: default_listen(),
            system_id: default_own_system(),
            component_id: default_own_component(),
            autopilot: Autopilot::default(),
            set_mode: true,
            arm: true,
            setpoint: Setpoint::default(),
            feedback: Feedback::default(),
            max_speed: default_max_speed(),
            max_accel: default_max_accel(),
            heartbeat_period_ms: default_heartbeat_period(),
            heartbeat_timeout_ms: default_heartbeat_timeout(),
            connect_timeout_s: default_connect_timeout(),
            arm_timeout_s: default_arm_timeout(),
            command_retry_ms: default_retry(),
            arena_z: None,
            vehicles: Vec::new(),
        }
    }
}

/// One bridged vehicle, resolved.
#[derive(Clone, Debug, PartialEq)]
pub struct VehicleSpec {
    pub id: u32,
    pub name: String,
    pub system_id: u8,
    pub component_id: u8,
    pub origin: [f64; 3],
}

fn invalid(path: &str, field: &str, value: String, constraint: &str) -> ConfigError {
    ConfigError::Invalid {
        path: path.into(),
        field: field.into(),
        value,
        constraint: constraint.into(),
    }
}

impl BridgeConfig {
    /// `[mavlink]`: checked whatever the backend (a typo should not wait for a switch), and
    /// with `backend = "mavlink"` the parts of `[safety]` it does not offer are refused.
    pub(crate) fn check_mavlink(&self, path: &str) -> Result<(), ConfigError> {
        let m = &self.mavlink;
        let bad = |f: &str, v: String, c: &str| invalid(path, f, v, c);
        if m.listen.parse::<SocketAddr>().is_err() {
            return Err(bad(
                "mavlink.listen",
                format!("{:?}", m.listen),
                "must be a UDP socket address like \"127.0.0.1:14550\"",
            ));
        }
        for (f, v) in [
            ("mavlink.max_speed", m.max_speed),
            ("mavlink.max_accel", m.max_accel),
            ("mavlink.heartbeat_period_ms", m.heartbeat_period_ms),
            ("mavlink.heartbeat_timeout_ms", m.heartbeat_timeout_ms),
            ("mavlink.connect_timeout_s", m.connect_timeout_s),
            ("mavlink.arm_timeout_s", m.arm_timeout_s),
            ("mavlink.command_retry_ms", m.command_retry_ms),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(bad(f, v.to_string(), "must be > 0"));
            }
        }
        if m.system_id == 0 {
            return Err(bad("mavlink.system_id", "0".into(), "must be 1–255"));
        }
        if let Some([lo, hi]) = m.arena_z
            && !(lo.is_finite() && hi.is_finite() && lo < hi)
        {
            return Err(bad(
                "mavlink.arena_z",
                format!("[{lo}, {hi}]"),
                "must be [min, max] with min < max",
            ));
        }
        let mut ids = std::collections::BTreeSet::new();
        let mut sys = std::collections::BTreeSet::new();
        for (k, v) in m.vehicles.iter().enumerate() {
            if !ids.insert(v.id) {
                return Err(bad(
                    &format!("mavlink.vehicle[{k}].id"),
                    v.id.to_string(),
                    "must not repeat a robot id",
                ));
            }
            if v.system_id == 0 || v.system_id == m.system_id {
                return Err(bad(
                    &format!("mavlink.vehicle[{k}].system_id"),
                    v.system_id.to_string(),
                    "must be 1–255 and differ from mavlink.system_id (the bridge's own)",
                ));
            }
            if !sys.insert(v.system_id) {
                return Err(bad(
                    &format!("mavlink.vehicle[{k}].system_id"),
                    v.system_id.to_string(),
                    "must not repeat a system id (one vehicle = one system id)",
                ));
            }
            if !v.origin.iter().all(|x| x.is_finite()) {
                return Err(bad(
                    &format!("mavlink.vehicle[{k}].origin"),
                    format!("{:?}", v.origin),
                    "must be finite",
                ));
            }
        }
        if self.backend == Backend::Mavlink {
            if self.safety.barrier {
                return Err(bad(
                    "safety.barrier",
                    "true".into(),
                    "the barrier certificate is not offered by the mavlink backend",
                ));
            }
            if !self.robots.is_empty() {
                return Err(bad(
                    "robot",
                    format!("{} [[robot]] entries", self.robots.len()),
                    "with backend = \"mavlink\" vehicles are [[mavlink.vehicle]] entries",
                ));
            }
        }
        Ok(())
    }

    /// The vehicles to bridge: `ids` (from `--robots`) if given, else every
    /// `[[mavlink.vehicle]]`. Every id needs an entry: its system id cannot be guessed.
    pub fn resolve_vehicles(&self, ids: Option<&[u32]>) -> Result<Vec<VehicleSpec>, String> {
        let m = &self.mavlink;
        let ids: Vec<u32> = match ids {
            Some(v) => v.to_vec(),
            None => m.vehicles.iter().map(|v| v.id).collect(),
        };
        if ids.is_empty() {
            return Err(
                "no vehicles to bridge: give [[mavlink.vehicle]] entries (id, system_id)".into(),
            );
        }
        ids.iter()
            .map(|&id| {
                let v = m.vehicles.iter().find(|v| v.id == id).ok_or_else(|| {
                    format!("robot {id} has no [[mavlink.vehicle]] entry: its system_id is needed")
                })?;
                Ok(VehicleSpec {
                    id,
                    name: v
                        .name
                        .clone()
                        .unwrap_or_else(|| format!("mav_{}", v.system_id)),
                    system_id: v.system_id,
                    component_id: v.component_id,
                    origin: v.origin,
                })
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::Path;

    fn err(text: &str) -> String {
        BridgeConfig::parse(text, "m.toml").unwrap_err().to_string()
    }

    #[test]
    fn vehicles_resolve_and_bad_fields_are_named() {
        let c = BridgeConfig::parse(
            "backend = \"mavlink\"\n[mavlink]\nautopilot = \"px4\"\n\
             [[mavlink.vehicle]]\nid = 4\nsystem_id = 7\norigin = [1.0, 2.0, 0.5]\n",
            "m.toml",
        )
        .unwrap();
        assert_eq!(c.backend, Backend::Mavlink);
        assert_eq!(c.mavlink.autopilot.external_mode(), 393_216);
        let v = c.resolve_vehicles(None).unwrap();
        assert_eq!((v[0].id, v[0].system_id, v[0].component_id), (4, 7, 1));
        assert_eq!(v[0].name, "mav_7");
        assert_eq!(v[0].origin, [1.0, 2.0, 0.5]);
        let e = c.resolve_vehicles(Some(&[4, 5])).unwrap_err();
        assert!(e.contains("robot 5"), "{e}");

        let e = err("[mavlink]\nlisten = \"nowhere\"\n");
        assert!(e.contains("mavlink.listen = \"nowhere\""), "{e}");
        let e = err("[mavlink]\nmax_speed = 0\n");
        assert!(e.contains("mavlink.max_speed = 0: must be > 0"), "{e}");
        let e = err(
            "[[mavlink.vehicle]]\nid = 1\nsystem_id = 3\n[[mavlink.vehicle]]\nid = 2\nsystem_id = 3\n",
        );
        assert!(e.contains("mavlink.vehicle[1].system_id = 3"), "{e}");
        let e = err("[[mavlink.vehicle]]\nid = 1\nsystem_id = 255\n");
        assert!(e.contains("mavlink.vehicle[0].system_id = 255"), "{e}");
        let e = err("[mavlink]\narena_z = [1.0, 0.0]\n");
        assert!(e.contains("mavlink.arena_z"), "{e}");
        let e = err("backend = \"mavlink\"\n[safety]\nbarrier = true\n");
        assert!(e.contains("safety.barrier = true"), "{e}");
        let e = err("backend = \"mavlink\"\n[[robot]]\nid = 1\n");
        assert!(e.contains("[[mavlink.vehicle]]"), "{e}");
        assert!(err("backend = \"dds\"\n").contains("backend"));
        assert!(err("[mavlink]\nsetpoint = \"position\"\n").contains("setpoint"));
    }

    #[test]
    fn the_example_file_is_valid_and_states_the_defaults() {
        let path = concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../../examples/bridge-mavlink.toml"
        );
        let c = BridgeConfig::load(Path::new(path)).unwrap();
        assert_eq!(c.backend, Backend::Mavlink);
        // the example's comment says "these are the defaults unless marked": keep it true
        let d = MavlinkFile::default();
        let mut m = c.mavlink.clone();
        m.vehicles.clear(); // marked "not a default"
        m.arena_z = None;
        assert_eq!(m, d);
        assert_eq!(c.resolve_vehicles(None).unwrap().len(), 3);
    }
}
