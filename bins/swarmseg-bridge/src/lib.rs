//! # swarmseg-bridge
//!
//! The hardware side of a swarmseg run: a bridge process that owns some robots' bodies and
//! talks to them as a ROS 2 node over Zenoh (rmw_zenoh's wire format), and a ROS 2 robot
//! emulator for demos without hardware; or, with `backend = "mavlink"`, a ground station of
//! MAVLink vehicles over UDP (`mavlink`, docs/mavlink.md). The only crate that names zenoh.
//! See docs/bridge.md.

/// The barrier certificate lives in `swarmseg_core` (the engine runs it too).
pub use swarmseg_core::barrier;
pub mod body;
pub mod config;
pub mod driver;
pub mod mavlink;
pub mod node;
pub mod ros2;
pub mod safety;
