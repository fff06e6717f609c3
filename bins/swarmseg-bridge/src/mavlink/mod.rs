//! The MAVLink backend (docs/mavlink.md): the bridge as a ground station of N vehicles over
//! UDP, one MAVLink system id per bridged robot. Selected by `backend = "mavlink"` in the
//! bridge's TOML; the world side (claim, commands, reports) is the same as for ROS 2.
//!
//! - [`config`]: `[mavlink]` and `[[mavlink.vehicle]]`;
//! - [`frame`]: NED ↔ world, set-points and their type masks (pure, unit-tested);
//! - [`link`]: the UDP socket and MAVLink framing (the `mavlink` crate, common dialect);
//! - [`fleet`]: each vehicle's HEARTBEAT, mode, arming and position; the start-up sequence;
//! - [`driver`]: the loop, with the ROS 2 backend's safety layer.

pub mod config;
pub mod driver;
pub mod fleet;
pub mod frame;
pub mod link;
