//! Frames and set-points, as pure functions (unit-tested here).
//!
//! swarmseg's world frame is ENU-like: x east, y north, z up. A vehicle's MAVLink local frame
//! (MAV_FRAME_LOCAL_NED) is x north, y east, z down, with its origin wherever the autopilot put
//! it (usually where its estimator started). The map is the swap of the first two axes and the
//! sign of the third, plus the vehicle's `origin` (its NED origin in world coordinates):
//!
//! ```text
//! world = origin + (ned.y, ned.x, -ned.z)      ned = (w.y - o.y, w.x - o.x, -(w.z - o.z))
//! heading_world = π/2 − yaw_ned                 (yaw from north clockwise → from x anticlockwise)
//! ```
//!
//! Velocities and accelerations use the same axis map without the origin.

use super::config::Setpoint;
use swarmseg_core::Vec3;

/// A vector in MAV_FRAME_LOCAL_NED → the world's axes (no origin).
pub fn ned_to_world(n: [f64; 3]) -> Vec3 {
    Vec3::new(n[1], n[0], -n[2])
}

/// A world vector → MAV_FRAME_LOCAL_NED axes (no origin).
pub fn world_to_ned(w: &Vec3) -> [f64; 3] {
    [w.y, w.x, -w.z]
}

/// A local NED position of a vehicle whose NED origin is at `origin` → the world position.
pub fn ned_position_to_world(origin: [f64; 3], n: [f64; 3]) -> Vec3 {
    Vec3::from(origin) + ned_to_world(n)
}

/// The world position `w` → the local NED position of a vehicle whose origin is at `origin`.
pub fn world_position_to_ned(origin: [f64; 3], w: &Vec3) -> [f64; 3] {
    world_to_ned(&(w - Vec3::from(origin)))
}

/// A NED yaw (rad, from north, clockwise seen from above) → the world heading (rad, from +x,
/// anticlockwise), wrapped to (−π, π].
pub fn yaw_to_heading(yaw: f64) -> f64 {
    crate::body::wrap(std::f64::consts::FRAC_PI_2 - yaw)
}

/// The yaw of a MAVLink attitude quaternion (w, x, y, z; ZYX convention).
pub fn quaternion_yaw(q: [f32; 4]) -> f64 {
    let [w, x, y, z] = q.map(f64::from);
    (2.0 * (w * z + x * y)).atan2(1.0 - 2.0 * (y * y + z * z))
}

/// Rotate a body-frame (FRD) vector into the local NED frame by the attitude quaternion
/// (w, x, y, z).
pub fn body_to_ned(q: [f32; 4], v: [f64; 3]) -> [f64; 3] {
    let [w, x, y, z] = q.map(f64::from);
    let r = [
        [
            1.0 - 2.0 * (y * y + z * z),
            2.0 * (x * y - w * z),
            2.0 * (x * z + w * y),
        ],
        [
            2.0 * (x * y + w * z),
            1.0 - 2.0 * (x * x + z * z),
            2.0 * (y * z - w * x),
        ],
        [
            2.0 * (x * z - w * y),
            2.0 * (y * z + w * x),
            1.0 - 2.0 * (x * x + y * y),
        ],
    ];
    [0, 1, 2].map(|i| r[i][0] * v[0] + r[i][1] * v[1] + r[i][2] * v[2])
}

/// POSITION_TARGET_TYPEMASK bits (MAVLink common.xml).
pub mod mask {
    pub const X_IGNORE: u16 = 1;
    pub const Y_IGNORE: u16 = 2;
    pub const Z_IGNORE: u16 = 4;
    pub const VX_IGNORE: u16 = 8;
    pub const VY_IGNORE: u16 = 16;
    pub const VZ_IGNORE: u16 = 32;
    pub const AX_IGNORE: u16 = 64;
    pub const AY_IGNORE: u16 = 128;
    pub const AZ_IGNORE: u16 = 256;
    pub const YAW_IGNORE: u16 = 1024;
    pub const YAW_RATE_IGNORE: u16 = 2048;
    /// Velocity only: position, acceleration, yaw and yaw rate ignored (0x0DC7 = 3527).
    pub const VELOCITY: u16 = X_IGNORE
        | Y_IGNORE
        | Z_IGNORE
        | AX_IGNORE
        | AY_IGNORE
        | AZ_IGNORE
        | YAW_IGNORE
        | YAW_RATE_IGNORE;
    /// Acceleration only: position, velocity, yaw and yaw rate ignored (0x0C3F = 3135).
    pub const ACCELERATION: u16 = X_IGNORE
        | Y_IGNORE
        | Z_IGNORE
        | VX_IGNORE
        | VY_IGNORE
        | VZ_IGNORE
        | YAW_IGNORE
        | YAW_RATE_IGNORE;
}

/// What goes into one SET_POSITION_TARGET_LOCAL_NED: the type mask and the three numbers of
/// the kind it does not ignore, in NED.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Target {
    pub type_mask: u16,
    /// Velocity (m/s) or acceleration (m/s²) in MAV_FRAME_LOCAL_NED.
    pub ned: [f64; 3],
}

impl Target {
    /// Hold: zero velocity (a multicopter in GUIDED / OFFBOARD hovers on it).
    pub fn hold() -> Self {
        Self {
            type_mask: mask::VELOCITY,
            ned: [0.0; 3],
        }
    }
}

/// `v` scaled down to norm `limit` if it is longer: the direction is kept. Returns whether it
/// was cut.
pub fn clamp_norm(v: Vec3, limit: f64) -> (Vec3, bool) {
    let n = v.norm();
    if n > limit {
        (v * (limit / n), true)
    } else {
        (v, false)
    }
}

/// The set-point for the controller's double-integrator command `u` (world frame) over one
/// control period `dt`, for a vehicle measured at velocity `v` (world frame):
/// - velocity: `v + u·dt` (eq. A.13 over one tick), its norm cut to `max_speed`;
/// - acceleration: `u`, its norm cut to `max_accel`.
///
/// Returns the target and whether a limit cut it.
pub fn setpoint(
    kind: Setpoint,
    u: &Vec3,
    v: &Vec3,
    dt: f64,
    max_speed: f64,
    max_accel: f64,
) -> (Target, bool) {
    let (w, type_mask, cut) = match kind {
        Setpoint::Velocity => {
            let (w, cut) = clamp_norm(v + u * dt, max_speed);
            (w, mask::VELOCITY, cut)
        }
        Setpoint::Acceleration => {
            let (w, cut) = clamp_norm(*u, max_accel);
            (w, mask::ACCELERATION, cut)
        }
    };
    (
        Target {
            type_mask,
            ned: world_to_ned(&w),
        },
        cut,
    )
}

/// May a vehicle at world position `p` move with world velocity `v` in the box [lo, hi]?
/// Outside it only motion back in passes (per axis, as `safety::Arena`).
pub fn box_allows(p: &Vec3, v: &Vec3, lo: [f64; 3], hi: [f64; 3]) -> bool {
    (0..3).all(|k| !((p[k] < lo[k] && v[k] < 0.0) || (p[k] > hi[k] && v[k] > 0.0)))
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::{FRAC_PI_2, PI};

    #[test]
    fn ned_and_world_axes_map_as_documented() {
        // 1 m north, 2 m east, 3 m down of an origin at (10, 20, 30)
        let w = ned_position_to_world([10.0, 20.0, 30.0], [1.0, 2.0, 3.0]);
        assert_eq!(w, Vec3::new(12.0, 21.0, 27.0));
        assert_eq!(
            world_position_to_ned([10.0, 20.0, 30.0], &w),
            [1.0, 2.0, 3.0]
        );
        assert_eq!(ned_to_world([0.0, 0.0, -1.0]), Vec3::new(0.0, 0.0, 1.0));
        // facing north: world heading +y; facing east: +x
        assert!((yaw_to_heading(0.0) - FRAC_PI_2).abs() < 1e-12);
        assert!(yaw_to_heading(FRAC_PI_2).abs() < 1e-12);
        assert!((yaw_to_heading(-FRAC_PI_2).abs() - PI).abs() < 1e-12);
    }

    #[test]
    fn quaternions_give_yaw_and_rotate_body_velocities() {
        let yaw = 0.7f64;
        let q = [(yaw / 2.0).cos() as f32, 0.0, 0.0, (yaw / 2.0).sin() as f32];
        assert!((quaternion_yaw(q) - yaw).abs() < 1e-6);
        // 1 m/s forward at yaw 0.7: north cos 0.7, east sin 0.7
        let n = body_to_ned(q, [1.0, 0.0, 0.0]);
        assert!((n[0] - yaw.cos()).abs() < 1e-6 && (n[1] - yaw.sin()).abs() < 1e-6);
        assert!(n[2].abs() < 1e-9);
    }

    #[test]
    fn setpoints_carry_the_right_mask_and_respect_the_limits() {
        assert_eq!(mask::VELOCITY, 0x0DC7);
        assert_eq!(mask::ACCELERATION, 0x0C3F);
        let u = Vec3::new(1.0, 0.0, 0.5);
        let v = Vec3::new(0.0, 0.05, 0.0);
        let (t, cut) = setpoint(Setpoint::Velocity, &u, &v, 0.1, 0.2, 1.0);
        assert!(!cut);
        assert_eq!(t.type_mask, mask::VELOCITY);
        // world (0.1, 0.05, 0.05) → NED (0.05, 0.1, −0.05)
        let want = [0.05, 0.1, -0.05];
        assert!((0..3).all(|k| (t.ned[k] - want[k]).abs() < 1e-12), "{t:?}");
        let (t, cut) = setpoint(Setpoint::Velocity, &(u * 10.0), &v, 0.1, 0.2, 1.0);
        assert!(cut);
        let n = t.ned.iter().map(|x| x * x).sum::<f64>().sqrt();
        assert!((n - 0.2).abs() < 1e-12);
        let (t, cut) = setpoint(Setpoint::Acceleration, &(u * 3.0), &v, 0.1, 0.2, 1.0);
        assert!(cut);
        assert_eq!(t.type_mask, mask::ACCELERATION);
        assert!((t.ned.iter().map(|x| x * x).sum::<f64>().sqrt() - 1.0).abs() < 1e-12);
        assert_eq!(Target::hold().ned, [0.0; 3]);
    }

    #[test]
    fn the_box_lets_a_vehicle_back_in_only() {
        let (lo, hi) = ([-1.0; 3], [1.0; 3]);
        let inside = Vec3::new(0.0, 0.0, 0.0);
        assert!(box_allows(&inside, &Vec3::new(5.0, -5.0, 5.0), lo, hi));
        let high = Vec3::new(0.0, 0.0, 1.2);
        assert!(!box_allows(&high, &Vec3::new(0.0, 0.0, 0.1), lo, hi));
        assert!(box_allows(&high, &Vec3::new(0.3, 0.0, -0.1), lo, hi));
    }
}
