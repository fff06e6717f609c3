//! Differential-drive (unicycle) robots driven by the double-integrator controllers, by the
//! feedback linearization of thesis Appendix A.1.2, eqs. (A.5)–(A.13).
//!
//! Every controller in this workspace outputs an acceleration `u` for a point robot with the
//! double-integrator dynamics of eq. (A.5), q̇ = v, v̇ = u. A differential-drive robot cannot
//! follow such a command directly: its center can only move along its heading (eq. A.6). It
//! can, however, move the point at distance `d` (the thesis's d_a) ahead of the wheel axle in
//! any direction, because that point's velocity (eq. A.8) and acceleration (eqs. A.9–A.11) are
//! related to the robot's inputs by a matrix A whose determinant is `d`. For `d > 0` A is
//! invertible and the controller's `u` can be handed to that point exactly (eqs. A.12, A.13).
//!
//! Two input modes are offered:
//!
//! * [`UnicycleMode::Acceleration`]: the robot takes a linear acceleration `a` and an angular
//!   acceleration `Υ` (the thesis's assumption, eq. A.7). [`accel_command`] solves eq. (A.12).
//! * [`UnicycleMode::Velocity`]: the robot takes body velocities `(v, ω)`, as the Robotarium's
//!   GRITSbots do. The double-integrator command is integrated over one control period into a
//!   desired point velocity ([`desired_point_velocity`]) and eq. (A.8) is inverted for `(v, ω)`
//!   ([`velocity_command`]).
//!
//! Either way the body velocities are then limited in wheel space ([`saturate`]) and the pose
//! is advanced by [`step`]; [`drive`] chains the three for one tick.
//!
//! Design decision: the wheel limit scales both wheel speeds by one common factor instead of
//! clipping each wheel on its own. Clipping one wheel changes the ratio v/ω, i.e. the radius of
//! the arc the robot follows, and so the direction in which the projected point moves; a common
//! factor only slows the robot down along the arc it was asked to follow. (The Robotarium
//! simulator clips each wheel independently; this module deliberately differs.)
//!
//! Everything here is a pure function of its arguments: no allocation, no randomness.

use crate::Vec3;
use serde::{Deserialize, Serialize};
use std::f64::consts::PI;

/// Below this |ω| (rad/s) the pose is advanced along a straight line instead of an arc, to
/// avoid dividing by a vanishing ω.
const STRAIGHT_LINE_OMEGA: f64 = 1e-9;

/// Physical parameters of a differential-drive robot.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct UnicycleLimits {
    /// Wheel radius r, m.
    pub wheel_radius: f64,
    /// Distance L between the two wheels (the "base length"), m.
    pub axle_length: f64,
    /// Largest wheel angular speed |φ̇| either wheel may reach, rad/s.
    pub max_wheel_speed: f64,
}

impl UnicycleLimits {
    /// The GRITSbot X of the Robotarium (Pickem et al., "The Robotarium: A remotely accessible
    /// swarm robotics research testbed", ICRA 2017), with the constants of the Robotarium's
    /// Python simulator: wheel radius 0.016 m, base length 0.105 m and a top linear speed of
    /// 0.2 m/s, i.e. a top wheel speed of 0.2 / 0.016 = 12.5 rad/s.
    pub fn robotarium() -> Self {
        Self {
            wheel_radius: 0.016,
            axle_length: 0.105,
            max_wheel_speed: 12.5,
        }
    }

    /// Check that every field is finite and strictly positive. The message names the offending
    /// field, its value and the constraint it breaks.
    pub fn validate(&self) -> Result<(), String> {
        let fields = [
            ("wheel_radius", self.wheel_radius, "m"),
            ("axle_length", self.axle_length, "m"),
            ("max_wheel_speed", self.max_wheel_speed, "rad/s"),
        ];
        for (name, value, unit) in fields {
            if !(value.is_finite() && value > 0.0) {
                return Err(format!(
                    "unicycle limits: {name} = {value} {unit}, but it must be finite and > 0"
                ));
            }
        }
        Ok(())
    }

    /// Top linear speed r·φ̇_max, reached with both wheels at the limit, m/s.
    pub fn max_linear_speed(&self) -> f64 {
        self.wheel_radius * self.max_wheel_speed
    }

    /// Top angular speed 2·r·φ̇_max / L, reached turning in place, rad/s.
    pub fn max_angular_speed(&self) -> f64 {
        2.0 * self.wheel_radius * self.max_wheel_speed / self.axle_length
    }
}

/// Pose of the wheel-axle center and body velocities of a differential-drive robot.
#[derive(Clone, Copy, Debug, PartialEq, Default, Serialize, Deserialize)]
pub struct UnicycleState {
    /// Center position, m.
    pub x: f64,
    pub y: f64,
    /// Heading θ, rad, kept in [-π, π) by [`step`].
    pub theta: f64,
    /// Linear speed along the heading, m/s.
    pub v: f64,
    /// Angular speed ω = θ̇, rad/s.
    pub omega: f64,
}

impl UnicycleState {
    /// The robot standing still at `(x, y)` with heading `theta`.
    pub fn at_rest(x: f64, y: f64, theta: f64) -> Self {
        Self {
            x,
            y,
            theta,
            v: 0.0,
            omega: 0.0,
        }
    }

    /// Center of the wheel axle, z = 0.
    pub fn center(&self) -> Vec3 {
        Vec3::new(self.x, self.y, 0.0)
    }

    /// The controlled point at distance `d` ahead of the center and its velocity.
    ///
    /// Position: (x_a, y_a) = (x + d cos θ, y + d sin θ), the point chosen before eq. (A.8).
    /// Velocity, eq. (A.8) with ẋ, ẏ from eq. (A.6):
    ///
    /// ```text
    /// ẋ_a = v cos θ − d ω sin θ
    /// ẏ_a = v sin θ + d ω cos θ
    /// ```
    pub fn projection(&self, d: f64) -> (Vec3, Vec3) {
        let (s, c) = self.theta.sin_cos();
        let point = Vec3::new(self.x + d * c, self.y + d * s, 0.0);
        let velocity = Vec3::new(
            self.v * c - d * self.omega * s,
            self.v * s + d * self.omega * c,
            0.0,
        );
        (point, velocity)
    }
}

/// Solve `A(θ, d) · [p, q]ᵀ = [r_x, r_y]ᵀ` for the matrix A of eqs. (A.8) and (A.10),
///
/// ```text
///     ⎡ cos θ   −d sin θ ⎤            ⎡  cos θ      sin θ   ⎤
/// A = ⎣ sin θ    d cos θ ⎦,   A⁻¹ =   ⎣ −sin θ / d  cos θ / d ⎦   (det A = d).
/// ```
#[inline]
fn solve_a(theta: f64, d: f64, rx: f64, ry: f64) -> (f64, f64) {
    debug_assert!(
        d > 0.0,
        "the look-ahead distance d must be > 0 (det A = d), got {d}"
    );
    let (s, c) = theta.sin_cos();
    (c * rx + s * ry, (c * ry - s * rx) / d)
}

/// Acceleration mode: the linear and angular accelerations `(a, Υ)` that give the point at
/// distance `d` ahead of the center the acceleration `u` (its x and y; z is ignored).
///
/// Substituting eq. (A.7) into eq. (A.9) gives eq. (A.10), [ẍ_a, ÿ_a]ᵀ = A·[a, Υ]ᵀ + C, with A
/// as in [`velocity_command`] and the velocity-dependent term of eq. (A.11),
///
/// ```text
/// C = [ −ω v sin θ − d ω² cos θ,   ω v cos θ − d ω² sin θ ]ᵀ.
/// ```
///
/// Asking for [ẍ_a, ÿ_a]ᵀ = u (eq. A.13) and solving gives eq. (A.12): [a, Υ]ᵀ = A⁻¹ (u − C).
///
/// `d` must be > 0: A is singular at d = 0 (det A = d).
pub fn accel_command(state: &UnicycleState, d: f64, u: &Vec3) -> (f64, f64) {
    let (s, c) = state.theta.sin_cos();
    let w = state.omega;
    let cx = -w * state.v * s - d * w * w * c;
    let cy = w * state.v * c - d * w * w * s;
    solve_a(state.theta, d, u.x - cx, u.y - cy)
}

/// Velocity mode: the body velocities `(v, ω)` that give the point at distance `d` ahead of
/// the center the velocity `point_velocity_desired` (its x and y; z is ignored), for heading
/// `theta`.
///
/// Eq. (A.8) written in matrix form is [ẋ_a, ẏ_a]ᵀ = A·[v, ω]ᵀ with the same A as eq. (A.10),
///
/// ```text
///     ⎡ cos θ   −d sin θ ⎤
/// A = ⎣ sin θ    d cos θ ⎦,
/// ```
///
/// so `(v, ω) = A⁻¹ · point_velocity_desired`: v is the desired velocity's component along the
/// heading and d·ω its component across it.
///
/// `d` must be > 0: A is singular at d = 0 (det A = d).
pub fn velocity_command(theta: f64, d: f64, point_velocity_desired: &Vec3) -> (f64, f64) {
    solve_a(theta, d, point_velocity_desired.x, point_velocity_desired.y)
}

/// The double-integrator command `u` integrated over one control period `dt`: the point
/// velocity the controller asks for at the end of the tick, `current + u·dt` (eq. A.5 under a
/// zero-order hold). The z component is zeroed.
pub fn desired_point_velocity(current_point_velocity: &Vec3, u: &Vec3, dt: f64) -> Vec3 {
    let mut w = current_point_velocity + u * dt;
    w.z = 0.0;
    w
}

/// Angular speeds of the two wheels, rad/s (positive drives the robot forward).
#[derive(Clone, Copy, Debug, PartialEq, Default, Serialize, Deserialize)]
pub struct WheelSpeeds {
    pub left: f64,
    pub right: f64,
}

/// Body velocities to wheel speeds: φ̇_r = (v + ω L/2) / r, φ̇_l = (v − ω L/2) / r.
pub fn to_wheels(v: f64, omega: f64, limits: &UnicycleLimits) -> WheelSpeeds {
    let half_turn = 0.5 * omega * limits.axle_length;
    WheelSpeeds {
        left: (v - half_turn) / limits.wheel_radius,
        right: (v + half_turn) / limits.wheel_radius,
    }
}

/// Wheel speeds to body velocities `(v, ω)`: v = r (φ̇_r + φ̇_l) / 2, ω = r (φ̇_r − φ̇_l) / L.
pub fn from_wheels(wheels: WheelSpeeds, limits: &UnicycleLimits) -> (f64, f64) {
    let r = limits.wheel_radius;
    (
        0.5 * r * (wheels.right + wheels.left),
        r * (wheels.right - wheels.left) / limits.axle_length,
    )
}

/// Limit `(v, ω)` in wheel space. Returns `(v, ω, scale)`.
///
/// When neither wheel would exceed `max_wheel_speed`, the inputs come back unchanged with
/// `scale = 1`. Otherwise both wheel speeds are multiplied by the same `scale < 1`, chosen so
/// that the faster wheel runs exactly at the limit, and converted back. Since the map between
/// (v, ω) and the wheel speeds is linear, v and ω are both multiplied by `scale`: the ratio
/// v/ω, the radius of the arc being driven, is kept.
pub fn saturate(v: f64, omega: f64, limits: &UnicycleLimits) -> (f64, f64, f64) {
    let wheels = to_wheels(v, omega, limits);
    let fastest = wheels.left.abs().max(wheels.right.abs());
    if fastest <= limits.max_wheel_speed {
        return (v, omega, 1.0);
    }
    let scale = limits.max_wheel_speed / fastest;
    // Pin the faster wheel to the limit itself rather than to fastest·scale, so that a
    // saturated wheel is not left a rounding error above the limit.
    let pin = |w: f64| {
        if w.abs() == fastest {
            limits.max_wheel_speed.copysign(w)
        } else {
            w * scale
        }
    };
    let limited = WheelSpeeds {
        left: pin(wheels.left),
        right: pin(wheels.right),
    };
    let (v, omega) = from_wheels(limited, limits);
    (v, omega, scale)
}

/// The input a differential-drive robot receives for one tick.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum UnicycleCommand {
    /// Linear acceleration `a` (m/s²) and angular acceleration `upsilon` = Υ (rad/s²), eq. (A.7).
    Acceleration { a: f64, upsilon: f64 },
    /// Body velocities (m/s, rad/s), as a velocity-controlled robot takes them.
    Velocity { v: f64, omega: f64 },
}

/// Which input a differential-drive robot accepts; see the module documentation.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum UnicycleMode {
    /// Accelerations (a, Υ) from eq. (A.12).
    Acceleration,
    /// Velocities (v, ω) from the inverse of eq. (A.8).
    Velocity,
}

/// Advance `state` by one tick of length `dt` under `command`, held constant over the tick.
///
/// 1. Body velocities: for [`UnicycleCommand::Acceleration`], v ← v + a·dt and ω ← ω + Υ·dt;
///    for [`UnicycleCommand::Velocity`], (v, ω) are the commanded ones. Either way they are
///    then limited by [`saturate`].
/// 2. Pose: the kinematics of eq. (A.6) are integrated exactly with the new (v, ω), as in the
///    semi-implicit scheme of [`crate::dynamics`]. For |ω| > 1e-9 the robot follows an arc,
///
///    ```text
///    x ← x + (v/ω)(sin(θ + ω dt) − sin θ),   y ← y − (v/ω)(cos(θ + ω dt) − cos θ),
///    θ ← θ + ω dt,
///    ```
///
///    otherwise a straight line, x ← x + v cos θ dt, y ← y + v sin θ dt. θ is wrapped into
///    [-π, π).
pub fn step(
    state: &UnicycleState,
    command: UnicycleCommand,
    limits: &UnicycleLimits,
    dt: f64,
) -> UnicycleState {
    let (v_raw, omega_raw) = match command {
        UnicycleCommand::Acceleration { a, upsilon } => {
            (state.v + a * dt, state.omega + upsilon * dt)
        }
        UnicycleCommand::Velocity { v, omega } => (v, omega),
    };
    let (v, omega, _) = saturate(v_raw, omega_raw, limits);

    let theta0 = state.theta;
    let (x, y, theta) = if omega.abs() > STRAIGHT_LINE_OMEGA {
        let theta1 = theta0 + omega * dt;
        let radius = v / omega;
        (
            state.x + radius * (theta1.sin() - theta0.sin()),
            state.y - radius * (theta1.cos() - theta0.cos()),
            theta1,
        )
    } else {
        let (s, c) = theta0.sin_cos();
        (state.x + v * c * dt, state.y + v * s * dt, theta0)
    };
    UnicycleState {
        x,
        y,
        theta: wrap_angle(theta),
        v,
        omega,
    }
}

/// One control tick of a differential-drive robot asked to behave like a double integrator:
/// the controller's acceleration `u` for the point at distance `d` ahead of the center is
/// converted according to `mode` (eq. A.12, or eq. A.8 inverted after
/// [`desired_point_velocity`]), limited in wheel space and integrated by [`step`].
pub fn drive(
    state: &UnicycleState,
    d: f64,
    u: &Vec3,
    mode: UnicycleMode,
    limits: &UnicycleLimits,
    dt: f64,
) -> UnicycleState {
    let command = match mode {
        UnicycleMode::Acceleration => {
            let (a, upsilon) = accel_command(state, d, u);
            UnicycleCommand::Acceleration { a, upsilon }
        }
        UnicycleMode::Velocity => {
            let (_, point_velocity) = state.projection(d);
            let desired = desired_point_velocity(&point_velocity, u, dt);
            let (v, omega) = velocity_command(state.theta, d, &desired);
            UnicycleCommand::Velocity { v, omega }
        }
    };
    step(state, command, limits, dt)
}

/// θ mapped into [-π, π).
#[inline]
fn wrap_angle(theta: f64) -> f64 {
    if (-PI..PI).contains(&theta) {
        theta
    } else {
        (theta + PI).rem_euclid(2.0 * PI) - PI
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::FRAC_PI_2;

    fn close(a: f64, b: f64, tol: f64) -> bool {
        (a - b).abs() <= tol
    }

    /// Limits loose enough that nothing saturates.
    fn unlimited() -> UnicycleLimits {
        UnicycleLimits {
            wheel_radius: 0.016,
            axle_length: 0.105,
            max_wheel_speed: 1e9,
        }
    }

    #[test]
    fn robotarium_limits_are_the_gritsbot_values() {
        let l = UnicycleLimits::robotarium();
        assert_eq!(l.validate(), Ok(()));
        assert_eq!(l.wheel_radius, 0.016);
        assert_eq!(l.axle_length, 0.105);
        assert_eq!(l.max_wheel_speed, 12.5);
        assert!(close(l.max_linear_speed(), 0.2, 1e-15));
        // 2 · 0.016 · 12.5 / 0.105 = 0.4 / 0.105
        assert!(close(l.max_angular_speed(), 0.4 / 0.105, 1e-12));
    }

    #[test]
    fn a12_at_theta_zero_matches_hand_values() {
        // θ = 0: A = [[1, 0], [0, d]], C = [−d ω², ω v].
        // a = u_x + d ω² = 0.3 + 0.05·4 = 0.5;  Υ = (u_y − ω v) / d = (−0.2 − 0.2) / 0.05 = −8.
        let s = UnicycleState {
            x: 1.0,
            y: -2.0,
            theta: 0.0,
            v: 0.1,
            omega: 2.0,
        };
        let (a, upsilon) = accel_command(&s, 0.05, &Vec3::new(0.3, -0.2, 0.0));
        assert!(close(a, 0.5, 1e-12), "a = {a}");
        assert!(close(upsilon, -8.0, 1e-12), "Υ = {upsilon}");
    }

    #[test]
    fn a12_at_theta_half_pi_matches_hand_values() {
        // θ = π/2: A = [[0, −d], [1, 0]], C = [−ω v, −d ω²].
        // u − C = [0.3 + 0.2, −0.2 + 0.2] = [0.5, 0];  a = 0,  Υ = −0.5 / 0.05 = −10.
        let s = UnicycleState {
            x: 0.0,
            y: 0.0,
            theta: FRAC_PI_2,
            v: 0.1,
            omega: 2.0,
        };
        let (a, upsilon) = accel_command(&s, 0.05, &Vec3::new(0.3, -0.2, 0.0));
        assert!(close(a, 0.0, 1e-12), "a = {a}");
        assert!(close(upsilon, -10.0, 1e-12), "Υ = {upsilon}");
    }

    #[test]
    fn projection_matches_hand_values() {
        // θ = π/2, d = 0.1: point = (1, 2.1); velocity = (−d ω, v) = (−0.05, 0.2).
        let s = UnicycleState {
            x: 1.0,
            y: 2.0,
            theta: FRAC_PI_2,
            v: 0.2,
            omega: 0.5,
        };
        let (p, w) = s.projection(0.1);
        assert!(close(p.x, 1.0, 1e-15) && close(p.y, 2.1, 1e-15) && p.z == 0.0);
        assert!(close(w.x, -0.05, 1e-15) && close(w.y, 0.2, 1e-15) && w.z == 0.0);
    }

    #[test]
    fn projected_point_accelerates_at_u() {
        // The point of the linearization: driven through eq. (A.12), the look-ahead point's
        // acceleration, measured by finite differences of `step`, is the commanded u.
        let limits = unlimited();
        let d = 0.05;
        let u = Vec3::new(0.1, -0.05, 0.0);
        let s0 = UnicycleState {
            x: 0.3,
            y: -0.4,
            theta: 0.7,
            v: 0.05,
            omega: 0.8,
        };

        // From the point's velocity over one short tick.
        let h = 1e-6;
        let s1 = drive(&s0, d, &u, UnicycleMode::Acceleration, &limits, h);
        let acc = (s1.projection(d).1 - s0.projection(d).1) / h;
        assert!((acc - u).norm() < 1e-5, "acceleration {acc:?} vs u {u:?}");

        // From the point's position over two ticks (second difference).
        let h = 1e-4;
        let s1 = drive(&s0, d, &u, UnicycleMode::Acceleration, &limits, h);
        let s2 = drive(&s1, d, &u, UnicycleMode::Acceleration, &limits, h);
        let (p0, p1, p2) = (s0.projection(d).0, s1.projection(d).0, s2.projection(d).0);
        let acc = (p2 - 2.0 * p1 + p0) / (h * h);
        assert!((acc - u).norm() < 1e-3, "acceleration {acc:?} vs u {u:?}");
    }

    #[test]
    fn velocity_inversion_round_trips() {
        let d = 0.07;
        for &theta in &[0.0, 0.4, FRAC_PI_2, 2.5, -1.9] {
            let desired = Vec3::new(0.12, -0.08, 0.0);
            let (v, omega) = velocity_command(theta, d, &desired);
            let s = UnicycleState {
                x: 0.0,
                y: 0.0,
                theta,
                v,
                omega,
            };
            let (_, w) = s.projection(d);
            assert!((w - desired).norm() < 1e-14, "θ = {theta}: {w:?}");
        }
        // θ = 0 by hand: v = desired_x, ω = desired_y / d.
        let (v, omega) = velocity_command(0.0, 0.05, &Vec3::new(0.1, 0.02, 0.0));
        assert!(close(v, 0.1, 1e-15) && close(omega, 0.4, 1e-14));
    }

    #[test]
    fn desired_point_velocity_integrates_u() {
        let w = desired_point_velocity(&Vec3::new(0.1, 0.2, 0.0), &Vec3::new(1.0, -2.0, 5.0), 0.5);
        assert_eq!(w, Vec3::new(0.6, -0.8, 0.0));
    }

    #[test]
    fn wheels_round_trip_and_match_hand_values() {
        let l = UnicycleLimits::robotarium();
        // v = 0.1, ω = 1: φ̇_r = (0.1 + 0.0525) / 0.016 = 9.53125, φ̇_l = 0.0475 / 0.016 = 2.96875
        let w = to_wheels(0.1, 1.0, &l);
        assert!(close(w.right, 9.53125, 1e-12) && close(w.left, 2.96875, 1e-12));
        let (v, omega) = from_wheels(w, &l);
        assert!(close(v, 0.1, 1e-15) && close(omega, 1.0, 1e-13));
    }

    #[test]
    fn straight_saturation_gives_the_top_speed_exactly() {
        let l = UnicycleLimits::robotarium();
        let (v, omega, scale) = saturate(0.3, 0.0, &l);
        assert_eq!(v, 0.2);
        assert_eq!(omega, 0.0);
        assert!(close(scale, 2.0 / 3.0, 1e-15));
        // Backwards too.
        let (v, _, _) = saturate(-0.3, 0.0, &l);
        assert_eq!(v, -0.2);
    }

    #[test]
    fn turning_saturation_keeps_the_turning_radius() {
        let l = UnicycleLimits::robotarium();
        // φ̇_r = (0.15 + 2·0.0525) / 0.016 = 15.9375 > 12.5; φ̇_l = 0.045 / 0.016 = 2.8125.
        let (v0, w0) = (0.15, 2.0);
        let (v, omega, scale) = saturate(v0, w0, &l);
        assert!(close(scale, 12.5 / 15.9375, 1e-15), "scale = {scale}");
        assert!(
            close(v / omega, v0 / w0, 1e-12),
            "radius {} vs {}",
            v / omega,
            v0 / w0
        );
        assert!(close(v, v0 * scale, 1e-15) && close(omega, w0 * scale, 1e-14));
        let w = to_wheels(v, omega, &l);
        assert!(close(w.right, 12.5, 1e-12), "right wheel {}", w.right);
        assert!(w.left.abs() < 12.5);
    }

    #[test]
    fn no_saturation_below_the_limit() {
        let l = UnicycleLimits::robotarium();
        assert_eq!(saturate(0.1, 1.0, &l), (0.1, 1.0, 1.0));
        assert_eq!(saturate(-0.05, -2.0, &l), (-0.05, -2.0, 1.0));
    }

    #[test]
    fn arc_matches_many_small_straight_steps() {
        let s0 = UnicycleState {
            x: 0.2,
            y: -0.1,
            theta: 0.3,
            v: 0.0,
            omega: 0.0,
        };
        let (v, omega, dt) = (0.1, 1.5, 0.5);
        let arc = step(
            &s0,
            UnicycleCommand::Velocity { v, omega },
            &unlimited(),
            dt,
        );

        let n = 100_000;
        let h = dt / f64::from(n);
        let (mut x, mut y, mut theta) = (s0.x, s0.y, s0.theta);
        for _ in 0..n {
            // Midpoint heading: second-order accurate straight segments.
            let mid = theta + 0.5 * omega * h;
            x += v * mid.cos() * h;
            y += v * mid.sin() * h;
            theta += omega * h;
        }
        assert!(close(arc.x, x, 1e-10), "x {} vs {x}", arc.x);
        assert!(close(arc.y, y, 1e-10), "y {} vs {y}", arc.y);
        assert!(close(arc.theta, theta, 1e-10));
        assert_eq!((arc.v, arc.omega), (v, omega));

        // A full circle comes back to its start.
        let circle = step(
            &s0,
            UnicycleCommand::Velocity { v: 0.1, omega: 1.0 },
            &unlimited(),
            2.0 * PI,
        );
        assert!(close(circle.x, s0.x, 1e-14) && close(circle.y, s0.y, 1e-14));
        assert!(close(circle.theta, s0.theta, 1e-14));
    }

    #[test]
    fn straight_line_when_not_turning() {
        let s0 = UnicycleState::at_rest(1.0, 1.0, FRAC_PI_2);
        let s1 = step(
            &s0,
            UnicycleCommand::Velocity { v: 0.1, omega: 0.0 },
            &unlimited(),
            2.0,
        );
        assert!(close(s1.x, 1.0, 1e-15) && close(s1.y, 1.2, 1e-15));
        assert_eq!(s1.theta, FRAC_PI_2);
    }

    #[test]
    fn step_integrates_then_saturates() {
        let l = UnicycleLimits::robotarium();
        let s0 = UnicycleState {
            x: 0.0,
            y: 0.0,
            theta: 0.0,
            v: 0.1,
            omega: 0.0,
        };
        // Below the limit: v = 0.1 + 0.5·0.1 = 0.15, x = 0.15·0.1.
        let s1 = step(
            &s0,
            UnicycleCommand::Acceleration {
                a: 0.5,
                upsilon: 0.0,
            },
            &l,
            0.1,
        );
        assert!(close(s1.v, 0.15, 1e-15) && close(s1.x, 0.015, 1e-15));
        // Above it: 0.1 + 2·0.1 = 0.3 is cut to 0.2.
        let s2 = step(
            &s0,
            UnicycleCommand::Acceleration {
                a: 2.0,
                upsilon: 0.0,
            },
            &l,
            0.1,
        );
        assert_eq!(s2.v, 0.2);
        // A velocity command is saturated before it is applied.
        let s3 = step(
            &s0,
            UnicycleCommand::Velocity { v: 0.3, omega: 0.0 },
            &l,
            0.1,
        );
        assert_eq!(s3.v, 0.2);
        assert!(close(s3.x, 0.02, 1e-15));
    }

    #[test]
    fn velocity_mode_drive_reaches_the_desired_point_velocity() {
        // Velocity mode sets (v, ω) so that A.8 at the start-of-tick heading gives current + u dt.
        let l = unlimited();
        let d = 0.05;
        let s0 = UnicycleState {
            x: 0.0,
            y: 0.0,
            theta: 1.1,
            v: 0.04,
            omega: -0.3,
        };
        let u = Vec3::new(-0.2, 0.1, 0.0);
        let dt = 0.033;
        let s1 = drive(&s0, d, &u, UnicycleMode::Velocity, &l, dt);
        let desired = s0.projection(d).1 + u * dt;
        let at_start = UnicycleState {
            theta: s0.theta,
            ..s1
        };
        assert!((at_start.projection(d).1 - desired).norm() < 1e-14);
    }

    #[test]
    fn theta_is_wrapped() {
        let s0 = UnicycleState::at_rest(0.0, 0.0, 3.0);
        let s1 = step(
            &s0,
            UnicycleCommand::Velocity { v: 0.0, omega: 1.0 },
            &unlimited(),
            1.0,
        );
        assert!(close(s1.theta, 4.0 - 2.0 * PI, 1e-15), "θ = {}", s1.theta);
        assert_eq!(wrap_angle(PI), -PI);
        assert_eq!(wrap_angle(-PI), -PI);
    }

    #[test]
    fn validate_names_field_value_and_constraint() {
        let ok = UnicycleLimits::robotarium();
        let e = UnicycleLimits {
            wheel_radius: -0.016,
            ..ok
        }
        .validate()
        .unwrap_err();
        assert!(
            e.contains("wheel_radius") && e.contains("-0.016") && e.contains("> 0"),
            "{e}"
        );
        let e = UnicycleLimits {
            axle_length: 0.0,
            ..ok
        }
        .validate()
        .unwrap_err();
        assert!(e.contains("axle_length") && e.contains("= 0"), "{e}");
        let e = UnicycleLimits {
            max_wheel_speed: f64::NAN,
            ..ok
        }
        .validate()
        .unwrap_err();
        assert!(
            e.contains("max_wheel_speed") && e.contains("NaN") && e.contains("finite"),
            "{e}"
        );
        let e = UnicycleLimits {
            max_wheel_speed: f64::INFINITY,
            ..ok
        }
        .validate()
        .unwrap_err();
        assert!(e.contains("max_wheel_speed") && e.contains("inf"), "{e}");
    }

    #[test]
    fn mode_uses_snake_case_names() {
        // serde_json is not a dependency of this crate, so read the variant names through
        // serde's own string deserializer.
        use serde::de::IntoDeserializer;
        use serde::de::value::{Error, StrDeserializer};
        let de: StrDeserializer<'_, Error> = "velocity".into_deserializer();
        assert_eq!(UnicycleMode::deserialize(de), Ok(UnicycleMode::Velocity));
        let de: StrDeserializer<'_, Error> = "acceleration".into_deserializer();
        assert_eq!(
            UnicycleMode::deserialize(de),
            Ok(UnicycleMode::Acceleration)
        );
        let de: StrDeserializer<'_, Error> = "Velocity".into_deserializer();
        assert!(UnicycleMode::deserialize(de).is_err());
    }
}
