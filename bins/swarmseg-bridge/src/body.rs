//! From a measured pose to the controller's state, and from the controller's command to the
//! robot's (v, ω): the feedback linearization of thesis App. A.1.2 for velocity-controlled
//! differential-drive robots, with wheel-space saturation (`swarmseg_core::unicycle`).

use crate::ros2::Measured;
use swarmseg_core::Vec3;
use swarmseg_core::unicycle::{self, UnicycleLimits, UnicycleState};

/// What the bridge knows about one robot's body.
#[derive(Clone, Copy, Debug, Default)]
pub struct Tracked {
    last: Option<Measured>,
    /// Centre pose and body velocities (v forward, ω yaw rate).
    pub state: Option<UnicycleState>,
}

impl Tracked {
    /// Take a new measurement. Odometry carries (v, ω); a bare pose (motion capture) gets them
    /// by finite differences of the last two poses.
    pub fn update(&mut self, m: Measured) {
        let (v, omega) = match (m.twist, self.last) {
            (Some(t), _) => t,
            (None, Some(p)) if m.stamp_ns > p.stamp_ns => {
                let dt = (m.stamp_ns - p.stamp_ns) as f64 * 1e-9;
                let dth = wrap(m.theta - p.theta);
                let (dx, dy) = (m.x - p.x, m.y - p.y);
                let mid = p.theta + 0.5 * dth;
                ((dx * mid.cos() + dy * mid.sin()) / dt, dth / dt)
            }
            _ => (0.0, 0.0),
        };
        self.last = Some(m);
        self.state = Some(UnicycleState {
            x: m.x,
            y: m.y,
            theta: m.theta,
            v,
            omega,
        });
    }

    /// The controlled point at distance d (eq. A.8) and its velocity: what the controller sees.
    pub fn point(&self, d: f64) -> Option<(Vec3, Vec3)> {
        self.state.map(|s| s.projection(d))
    }

    /// The velocity command for the double-integrator command `u` over one control period
    /// `dt`: the point's velocity advanced by u·dt, eq. (A.8) inverted for (v, ω), then both
    /// wheels scaled together to the limits. Returns (v, ω, scale ≤ 1).
    pub fn command(&self, u: &Vec3, dt: f64, d: f64, limits: &UnicycleLimits) -> (f64, f64, f64) {
        match self.desired(u, dt, d) {
            Some(want) => self.command_for(&want, d, limits),
            None => (0.0, 0.0, 1.0),
        }
    }
}

impl Tracked {
    /// The point velocity the double-integrator command `u` asks for over one period `dt`.
    pub fn desired(&self, u: &Vec3, dt: f64, d: f64) -> Option<Vec3> {
        let s = self.state?;
        let (_, pv) = s.projection(d);
        Some(unicycle::desired_point_velocity(&pv, u, dt))
    }

    /// (v, ω) for a desired point velocity (eq. A.8 inverted), saturated in wheel space.
    pub fn command_for(&self, want: &Vec3, d: f64, limits: &UnicycleLimits) -> (f64, f64, f64) {
        let Some(s) = self.state else {
            return (0.0, 0.0, 1.0);
        };
        let (v, w) = unicycle::velocity_command(s.theta, d, want);
        unicycle::saturate(v, w, limits)
    }
}

pub fn wrap(a: f64) -> f64 {
    (a + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU) - std::f64::consts::PI
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pose_only_estimates_body_velocities() {
        let mut t = Tracked::default();
        let s = 1_000_000_000;
        t.update(Measured {
            stamp_ns: 0,
            x: 0.0,
            y: 0.0,
            theta: 0.0,
            twist: None,
        });
        t.update(Measured {
            stamp_ns: s / 10,
            x: 0.01,
            y: 0.0,
            theta: 0.02,
            twist: None,
        });
        let st = t.state.unwrap();
        assert!((st.omega - 0.2).abs() < 1e-9);
        assert!((st.v - 0.1).abs() < 1e-3);
    }

    #[test]
    fn command_steers_the_point_and_respects_the_wheels() {
        let mut t = Tracked::default();
        t.update(Measured {
            stamp_ns: 0,
            x: 0.0,
            y: 0.0,
            theta: 0.0,
            twist: Some((0.0, 0.0)),
        });
        let lim = UnicycleLimits::robotarium();
        // u = +y for 1 s at rest: the point must move sideways: v = 0, ω = 0.1/d
        let (v, w, k) = t.command(&Vec3::new(0.0, 0.1, 0.0), 1.0, 0.05, &lim);
        assert!(v.abs() < 1e-12);
        assert!((w - 2.0).abs() < 1e-12);
        assert_eq!(k, 1.0);
        // a large forward command is cut to the 0.2 m/s the wheels allow
        let (v, _, k) = t.command(&Vec3::new(10.0, 0.0, 0.0), 1.0, 0.05, &lim);
        assert!((v - 0.2).abs() < 1e-12);
        assert!(k < 1.0);
        assert_eq!(
            Tracked::default().command(&Vec3::new(1.0, 1.0, 0.0), 1.0, 0.05, &lim),
            (0.0, 0.0, 1.0)
        );
    }
}
