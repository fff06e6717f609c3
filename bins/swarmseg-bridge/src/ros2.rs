//! ROS 2 over Zenoh, as rmw_zenoh puts it on the wire (docs/bridge.md, "Wire format"):
//!
//! - data key: `<domain>/<topic without its leading '/'>/<pkg>::msg::dds_::<Name>_/<RIHS01 hash>`;
//! - liveliness tokens under `@ros2_lv/<domain>/<zid>/<nid>/<eid>/<NN|MP|MS>/...`, with every
//!   `/` inside a name written `%` (and an empty name `%`);
//! - each sample carries a 33-byte attachment: sequence number (i64 LE), source timestamp in
//!   ns (i64 LE), then the 16-byte publisher GID behind a length byte 0x10;
//! - the payload is CDR: the encapsulation header `00 01 00 00` (little endian), then the
//!   fields with natural alignment counted from after the header.
//!
//! The message types are the ROS 2 definitions shipped in `ros2/msg/` (field names and types
//! only); their type hashes are the REP-2011 hashes of those definitions.

use serde::{Deserialize, Serialize};
use serde_big_array::BigArray;

/// The message types the bridge speaks.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum MsgType {
    Twist,
    TwistStamped,
    Odometry,
    PoseStamped,
}

impl MsgType {
    /// The ROS name, e.g. `geometry_msgs/msg/Twist`.
    pub fn ros_name(self) -> &'static str {
        match self {
            MsgType::Twist => "geometry_msgs/msg/Twist",
            MsgType::TwistStamped => "geometry_msgs/msg/TwistStamped",
            MsgType::Odometry => "nav_msgs/msg/Odometry",
            MsgType::PoseStamped => "geometry_msgs/msg/PoseStamped",
        }
    }

    /// The DDS type name rmw_zenoh puts in keys and tokens.
    pub fn dds_name(self) -> &'static str {
        match self {
            MsgType::Twist => "geometry_msgs::msg::dds_::Twist_",
            MsgType::TwistStamped => "geometry_msgs::msg::dds_::TwistStamped_",
            MsgType::Odometry => "nav_msgs::msg::dds_::Odometry_",
            MsgType::PoseStamped => "geometry_msgs::msg::dds_::PoseStamped_",
        }
    }

    /// REP-2011 type hash (the hash of the type description of the ROS 2 Jazzy definition);
    /// `tests/bridge` checks these against the hashes zenoh-ros2-sdk computes from the shipped
    /// `.msg` files.
    pub fn type_hash(self) -> &'static str {
        match self {
            MsgType::Twist => {
                "RIHS01_9c45bf16fe0983d80e3cfe750d6835843d265a9a6c46bd2e609fcddde6fb8d2a"
            }
            MsgType::TwistStamped => {
                "RIHS01_5f0fcd4f81d5d06ad9b4c4c63e3ea51b82d6ae4d0558f1d475229b1121db6f64"
            }
            MsgType::Odometry => {
                "RIHS01_3cc97dc7fb7502f8714462c526d369e35b603cfc34d946e3f2eda2766dfec6e0"
            }
            MsgType::PoseStamped => {
                "RIHS01_10f3786d7d40fd2b54367835614bff85d4ad3b5dab62bf8bca0cc232d73b4cd8"
            }
        }
    }
}

/// A fully qualified topic: `/ns/name` (a relative name gets the namespace in front).
pub fn qualify(namespace: &str, topic: &str) -> String {
    if topic.starts_with('/') {
        topic.to_string()
    } else {
        let ns = namespace.trim_end_matches('/');
        format!("{ns}/{topic}")
    }
}

/// The data key expression of a topic.
pub fn topic_key(domain: u32, topic: &str, ty: MsgType) -> String {
    let t = topic.trim_start_matches('/').trim_end_matches('/');
    format!("{domain}/{t}/{}/{}", ty.dds_name(), ty.type_hash())
}

/// The key a subscription listens on: any type hash of the right type (a Humble peer writes
/// `TypeHashNotSupported` there).
pub fn subscription_key(domain: u32, topic: &str, ty: MsgType) -> String {
    let t = topic.trim_start_matches('/').trim_end_matches('/');
    format!("{domain}/{t}/{}/*", ty.dds_name())
}

/// A name inside a liveliness token: `/` → `%`, empty → `%`.
pub fn mangle(name: &str) -> String {
    if name.is_empty() || name == "/" {
        "%".into()
    } else {
        name.replace('/', "%")
    }
}

/// The QoS rmw_zenoh writes for the default profile (reliable, volatile, keep last 10): fields
/// equal to the default are left empty.
pub const DEFAULT_QOS: &str = "::,10:,:,:,,";

/// The node's liveliness token.
pub fn node_token(domain: u32, zid: &str, nid: u32, namespace: &str, node: &str) -> String {
    format!(
        "@ros2_lv/{domain}/{zid}/{nid}/{nid}/NN/%/{}/{}",
        mangle(namespace),
        mangle(node)
    )
}

/// Publisher (`MP`) or subscription (`MS`) token.
pub fn endpoint_token(
    domain: u32,
    zid: &str,
    nid: u32,
    eid: u32,
    kind: &str,
    namespace: &str,
    node: &str,
    topic: &str,
    ty: MsgType,
) -> String {
    format!(
        "@ros2_lv/{domain}/{zid}/{nid}/{eid}/{kind}/%/{}/{}/{}/{}/{}/{DEFAULT_QOS}",
        mangle(namespace),
        mangle(node),
        mangle(topic),
        ty.dds_name(),
        ty.type_hash()
    )
}

/// The per-sample attachment of rmw_zenoh.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Attachment {
    pub seq: i64,
    pub stamp_ns: i64,
    pub gid: [u8; 16],
}

impl Attachment {
    pub const LEN: usize = 33;

    pub fn encode(&self) -> [u8; Self::LEN] {
        let mut b = [0u8; Self::LEN];
        b[0..8].copy_from_slice(&self.seq.to_le_bytes());
        b[8..16].copy_from_slice(&self.stamp_ns.to_le_bytes());
        b[16] = 16;
        b[17..33].copy_from_slice(&self.gid);
        b
    }

    pub fn decode(b: &[u8]) -> Option<Self> {
        if b.len() != Self::LEN || b[16] != 16 {
            return None;
        }
        let mut gid = [0u8; 16];
        gid.copy_from_slice(&b[17..33]);
        Some(Self {
            seq: i64::from_le_bytes(b[0..8].try_into().ok()?),
            stamp_ns: i64::from_le_bytes(b[8..16].try_into().ok()?),
            gid,
        })
    }
}

// ---- the message definitions (see ros2/msg/*.msg) ----

#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Time {
    pub sec: i32,
    pub nanosec: u32,
}

impl Time {
    pub fn from_ns(ns: i64) -> Self {
        Self {
            sec: ns.div_euclid(1_000_000_000) as i32,
            nanosec: ns.rem_euclid(1_000_000_000) as u32,
        }
    }
    pub fn to_ns(self) -> i64 {
        i64::from(self.sec) * 1_000_000_000 + i64::from(self.nanosec)
    }
}

#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Header {
    pub stamp: Time,
    #[serde(deserialize_with = "cdr_string")]
    pub frame_id: String,
}

/// A CDR string read as what it is on the wire, a u32 length and that many bytes (the last a
/// NUL), element by element. The `cdr` crate's own string reader allocates the claimed length
/// before it checks that the payload holds it, so a garbled or hostile length field of ~4e9
/// made the bridge allocate 4 GB per message (found by tests/props.rs).
fn cdr_string<'de, D: serde::Deserializer<'de>>(d: D) -> Result<String, D::Error> {
    struct Bytes;
    impl<'de> serde::de::Visitor<'de> for Bytes {
        type Value = Vec<u8>;
        fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
            f.write_str("a CDR string")
        }
        fn visit_seq<A: serde::de::SeqAccess<'de>>(self, mut seq: A) -> Result<Vec<u8>, A::Error> {
            // grows with what is actually there, never from the claimed length
            let mut out = Vec::new();
            while let Some(b) = seq.next_element::<u8>()? {
                out.push(b);
            }
            Ok(out)
        }
    }
    let mut bytes = d.deserialize_seq(Bytes)?;
    // length 0 (no NUL) is read as the empty string, as the `cdr` crate did
    if !matches!(bytes.pop(), Some(0) | None) {
        return Err(serde::de::Error::custom("a CDR string must end in NUL"));
    }
    String::from_utf8(bytes).map_err(serde::de::Error::custom)
}

#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Vector3 {
    pub x: f64,
    pub y: f64,
    pub z: f64,
}

#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Quaternion {
    pub x: f64,
    pub y: f64,
    pub z: f64,
    pub w: f64,
}

impl Quaternion {
    /// Rotation by `yaw` about z.
    pub fn from_yaw(yaw: f64) -> Self {
        Self {
            x: 0.0,
            y: 0.0,
            z: (0.5 * yaw).sin(),
            w: (0.5 * yaw).cos(),
        }
    }
    /// The yaw of this rotation (ZYX convention).
    pub fn yaw(&self) -> f64 {
        (2.0 * (self.w * self.z + self.x * self.y))
            .atan2(1.0 - 2.0 * (self.y * self.y + self.z * self.z))
    }
}

#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Pose {
    pub position: Vector3,
    pub orientation: Quaternion,
}

#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct PoseStamped {
    pub header: Header,
    pub pose: Pose,
}

#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Twist {
    pub linear: Vector3,
    pub angular: Vector3,
}

#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct TwistStamped {
    pub header: Header,
    pub twist: Twist,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PoseWithCovariance {
    pub pose: Pose,
    #[serde(with = "BigArray")]
    pub covariance: [f64; 36],
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TwistWithCovariance {
    pub twist: Twist,
    #[serde(with = "BigArray")]
    pub covariance: [f64; 36],
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Odometry {
    pub header: Header,
    #[serde(deserialize_with = "cdr_string")]
    pub child_frame_id: String,
    pub pose: PoseWithCovariance,
    pub twist: TwistWithCovariance,
}

/// CDR (little endian) with its encapsulation header.
pub fn to_cdr<T: Serialize>(v: &T) -> Vec<u8> {
    cdr::serialize::<_, _, cdr::CdrLe>(v, cdr::Infinite).expect("CDR of a plain message")
}

/// Decode a CDR payload; anything that is not exactly one `T` is an error.
pub fn from_cdr<T: for<'de> Deserialize<'de>>(bytes: &[u8]) -> Result<T, String> {
    if bytes.len() < 4 || bytes[0] != 0 || bytes[1] > 1 {
        return Err(format!(
            "not a plain CDR payload (encapsulation {:02x?})",
            &bytes[..bytes.len().min(4)]
        ));
    }
    cdr::deserialize::<T>(bytes).map_err(|e| e.to_string())
}

/// A measured pose (and, from odometry, body velocities) of one robot.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Measured {
    pub stamp_ns: i64,
    pub x: f64,
    pub y: f64,
    pub theta: f64,
    /// Body-frame forward and yaw rates (odometry only).
    pub twist: Option<(f64, f64)>,
}

/// Decode a pose report of type `ty`; non-finite numbers are malformed.
pub fn decode_measured(ty: MsgType, bytes: &[u8]) -> Result<Measured, String> {
    let m = match ty {
        MsgType::Odometry => {
            let o: Odometry = from_cdr(bytes)?;
            Measured {
                stamp_ns: o.header.stamp.to_ns(),
                x: o.pose.pose.position.x,
                y: o.pose.pose.position.y,
                theta: o.pose.pose.orientation.yaw(),
                twist: Some((o.twist.twist.linear.x, o.twist.twist.angular.z)),
            }
        }
        MsgType::PoseStamped => {
            let p: PoseStamped = from_cdr(bytes)?;
            Measured {
                stamp_ns: p.header.stamp.to_ns(),
                x: p.pose.position.x,
                y: p.pose.position.y,
                theta: p.pose.orientation.yaw(),
                twist: None,
            }
        }
        other => return Err(format!("{} is not a pose type", other.ros_name())),
    };
    let ok = [m.x, m.y, m.theta].iter().all(|v| v.is_finite())
        && m.twist.is_none_or(|(v, w)| v.is_finite() && w.is_finite());
    if ok {
        Ok(m)
    } else {
        Err("non-finite pose".into())
    }
}

/// Encode a velocity command (v forward, ω yaw rate) as `ty`.
pub fn encode_command(ty: MsgType, v: f64, omega: f64, stamp_ns: i64, frame: &str) -> Vec<u8> {
    let twist = Twist {
        linear: Vector3 {
            x: v,
            ..Vector3::default()
        },
        angular: Vector3 {
            z: omega,
            ..Vector3::default()
        },
    };
    match ty {
        MsgType::TwistStamped => to_cdr(&TwistStamped {
            header: Header {
                stamp: Time::from_ns(stamp_ns),
                frame_id: frame.to_string(),
            },
            twist,
        }),
        _ => to_cdr(&twist),
    }
}

/// Decode a velocity command: (v, ω, stamp if stamped).
pub fn decode_command(ty: MsgType, bytes: &[u8]) -> Result<(f64, f64, Option<i64>), String> {
    let (t, stamp) = match ty {
        MsgType::Twist => (from_cdr::<Twist>(bytes)?, None),
        MsgType::TwistStamped => {
            let s: TwistStamped = from_cdr(bytes)?;
            (s.twist, Some(s.header.stamp.to_ns()))
        }
        other => return Err(format!("{} is not a command type", other.ros_name())),
    };
    if t.linear.x.is_finite() && t.angular.z.is_finite() {
        Ok((t.linear.x, t.angular.z, stamp))
    } else {
        Err("non-finite command".into())
    }
}

/// Encode an odometry or pose report.
pub fn encode_measured(ty: MsgType, m: &Measured, frame: &str, child: &str) -> Vec<u8> {
    let pose = Pose {
        position: Vector3 {
            x: m.x,
            y: m.y,
            z: 0.0,
        },
        orientation: Quaternion::from_yaw(m.theta),
    };
    let header = Header {
        stamp: Time::from_ns(m.stamp_ns),
        frame_id: frame.to_string(),
    };
    match ty {
        MsgType::PoseStamped => to_cdr(&PoseStamped { header, pose }),
        _ => {
            let (v, w) = m.twist.unwrap_or((0.0, 0.0));
            to_cdr(&Odometry {
                header,
                child_frame_id: child.to_string(),
                pose: PoseWithCovariance {
                    pose,
                    covariance: [0.0; 36],
                },
                twist: TwistWithCovariance {
                    twist: Twist {
                        linear: Vector3 {
                            x: v,
                            ..Vector3::default()
                        },
                        angular: Vector3 {
                            z: w,
                            ..Vector3::default()
                        },
                    },
                    covariance: [0.0; 36],
                },
            })
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn hex(b: &[u8]) -> String {
        b.iter().map(|x| format!("{x:02x}")).collect()
    }

    #[test]
    fn keys_and_tokens_have_rmw_zenoh_shape() {
        assert_eq!(
            topic_key(0, "/robot_1/cmd_vel", MsgType::Twist),
            "0/robot_1/cmd_vel/geometry_msgs::msg::dds_::Twist_/\
             RIHS01_9c45bf16fe0983d80e3cfe750d6835843d265a9a6c46bd2e609fcddde6fb8d2a"
        );
        assert_eq!(
            subscription_key(7, "/r/odom", MsgType::Odometry),
            "7/r/odom/nav_msgs::msg::dds_::Odometry_/*"
        );
        assert_eq!(mangle("/robot_1/cmd_vel"), "%robot_1%cmd_vel");
        assert_eq!(mangle(""), "%");
        assert_eq!(
            node_token(0, "abc", 0, "/", "swarmseg_bridge"),
            "@ros2_lv/0/abc/0/0/NN/%/%/swarmseg_bridge"
        );
        let t = endpoint_token(
            0,
            "abc",
            0,
            1,
            "MP",
            "/",
            "swarmseg_bridge",
            "/robot_1/cmd_vel",
            MsgType::Twist,
        );
        let f: Vec<&str> = t.split('/').collect();
        // @ros2_lv / domain / zid / nid / eid / kind / enclave / ns / node / topic / type / hash / qos
        assert_eq!(f.len(), 13);
        assert_eq!(f[5], "MP");
        assert_eq!(f[9], "%robot_1%cmd_vel");
        assert_eq!(f[10], "geometry_msgs::msg::dds_::Twist_");
        assert_eq!(f[12], DEFAULT_QOS);
        assert_eq!(qualify("/ns", "odom"), "/ns/odom");
        assert_eq!(qualify("/", "odom"), "/odom");
    }

    #[test]
    fn cdr_matches_the_reference_bytes() {
        // Twist(linear.x = 0.5, angular.z = 0.25), as a ROS 2 CDR serializer writes it
        let b = encode_command(MsgType::Twist, 0.5, 0.25, 0, "");
        assert_eq!(
            hex(&b),
            "00010000000000000000e03f\
             0000000000000000000000000000000000000000000000000000000000000000\
             000000000000d03f"
        );
        // PoseStamped: stamp 7 s 8 ns, frame "map", position (1, 2, 3), identity rotation
        let p = PoseStamped {
            header: Header {
                stamp: Time { sec: 7, nanosec: 8 },
                frame_id: "map".into(),
            },
            pose: Pose {
                position: Vector3 {
                    x: 1.0,
                    y: 2.0,
                    z: 3.0,
                },
                orientation: Quaternion {
                    x: 0.0,
                    y: 0.0,
                    z: 0.0,
                    w: 1.0,
                },
            },
        };
        assert_eq!(
            hex(&to_cdr(&p)),
            "000100000700000008000000040000006d617000000000000000f03f0000000000000040\
             0000000000000840000000000000000000000000000000000000000000000000000000000000f03f"
        );
        // Odometry with frames "odom" / "base_link": 724 bytes on the wire
        let m = Measured {
            stamp_ns: 1,
            x: 1.0,
            y: 2.0,
            theta: 0.3,
            twist: Some((0.1, 0.2)),
        };
        let o = encode_measured(MsgType::Odometry, &m, "odom", "base_link");
        assert_eq!(o.len(), 724);
        let back = decode_measured(MsgType::Odometry, &o).unwrap();
        assert_eq!(back.stamp_ns, 1);
        assert!((back.theta - 0.3).abs() < 1e-12);
        assert_eq!(back.twist, Some((0.1, 0.2)));
    }

    #[test]
    fn garbage_is_rejected() {
        assert!(decode_measured(MsgType::Odometry, &[]).is_err());
        assert!(decode_measured(MsgType::Odometry, &[0, 1, 0, 0, 1, 2]).is_err());
        assert!(decode_measured(MsgType::PoseStamped, &[9; 80]).is_err());
        let mut nan = encode_measured(
            MsgType::PoseStamped,
            &Measured {
                stamp_ns: 0,
                x: 0.0,
                y: 0.0,
                theta: 0.0,
                twist: None,
            },
            "",
            "",
        );
        let n = nan.len();
        nan[n - 8..].copy_from_slice(&f64::NAN.to_le_bytes());
        assert!(decode_measured(MsgType::PoseStamped, &nan).is_err());
        assert!(decode_command(MsgType::Twist, &[0, 1, 0, 0]).is_err());
    }

    #[test]
    fn attachment_round_trips_and_checks_its_length() {
        let a = Attachment {
            seq: 3,
            stamp_ns: 1_700_000_000_000_000_000,
            gid: [7; 16],
        };
        let b = a.encode();
        assert_eq!(b[16], 0x10);
        assert_eq!(Attachment::decode(&b), Some(a));
        assert_eq!(Attachment::decode(&b[..32]), None);
        assert_eq!(Time::from_ns(-1).to_ns(), -1);
        assert!((Quaternion::from_yaw(2.5).yaw() - 2.5).abs() < 1e-12);
    }
}
