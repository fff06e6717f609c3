//! From a measured pose to the controller's state, and from the controller's command to the
//! robot's (v, ω): the feedback linearization of thesis App. A.1.2 for velocity-controlled
//! differential-drive robots, with wheel-space saturation (`swarmseg_core::unicycle`).

use crate::ros2::Measured;
use serde::{Deserialize, Serialize};
use swarmseg_core::Vec3;
use swarmseg_core::unicycle::{self, UnicycleLimits, UnicycleState};

/// Where a robot's body velocities (v, ω) come from (`defaults.velocity_source`,
/// docs/bridge.md "Velocities").
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum VelocitySource {
    /// Odometry's twist as published (a bare pose: finite differences, as `differentiate`).
    Twist,
    /// Finite differences of successive stamped poses, low-pass filtered ([`Differentiator`]).
    Differentiate,
    /// The twist once the robot has published a non-zero one; `differentiate` until then (a
    /// driver that leaves the twist zero, or sends only a pose, is differentiated throughout).
    #[default]
    Auto,
}

/// Body velocities from successive stamped poses: the raw rates over the stamps' interval
/// dt = t₂ − t₁ (header stamps, not arrival times), v = (Δx cos θ̄ + Δy sin θ̄)/dt with θ̄ the
/// mid heading, ω = wrap(Δθ)/dt, then a first-order low-pass with time constant τ:
/// x̂ ← x̂ + α (raw − x̂), α = dt/(τ + dt) (τ = 0: the raw rates). A pose with the same stamp as
/// the last (a repeat) keeps the estimate; after a gap longer than `max_gap` the estimate
/// restarts from the raw rates.
#[derive(Clone, Copy, Debug, Default)]
pub struct Differentiator {
    /// τ, seconds.
    pub tau: f64,
    /// Seconds; 0: no gap rule.
    pub max_gap: f64,
    last: Option<Measured>,
    estimate: Option<(f64, f64)>,
}

impl Differentiator {
    pub fn new(tau: f64, max_gap: f64) -> Self {
        Self {
            tau,
            max_gap,
            ..Self::default()
        }
    }

    /// Take pose `m`; the current (v, ω) estimate (None until two poses with distinct stamps).
    pub fn update(&mut self, m: &Measured) -> Option<(f64, f64)> {
        if let Some(p) = self.last
            && m.stamp_ns > p.stamp_ns
        {
            let dt = (m.stamp_ns - p.stamp_ns) as f64 * 1e-9;
            let dth = wrap(m.theta - p.theta);
            let (dx, dy) = (m.x - p.x, m.y - p.y);
            let mid = p.theta + 0.5 * dth;
            let raw = ((dx * mid.cos() + dy * mid.sin()) / dt, dth / dt);
            let gap = self.max_gap > 0.0 && dt > self.max_gap;
            self.estimate = Some(match self.estimate {
                Some(e) if !gap && self.tau > 0.0 => {
                    let a = dt / (self.tau + dt);
                    (e.0 + a * (raw.0 - e.0), e.1 + a * (raw.1 - e.1))
                }
                _ => raw,
            });
        }
        if self.last.is_none_or(|p| m.stamp_ns >= p.stamp_ns) {
            self.last = Some(*m);
        }
        self.estimate
    }

    /// Forget the stream (a new publisher: another clock); τ and the gap stay.
    pub fn restart(&mut self) {
        self.last = None;
        self.estimate = None;
    }
}

/// What the bridge knows about one robot's body.
#[derive(Clone, Copy, Debug, Default)]
pub struct Tracked {
    /// Centre pose and body velocities (v forward, ω yaw rate).
    pub state: Option<UnicycleState>,
    pub source: VelocitySource,
    pub diff: Differentiator,
    /// A non-zero twist came from this robot's publisher (`auto` then uses the twist).
    twist_seen: bool,
    /// Poses whose velocities came from the differentiator (the others: from the twist).
    pub differentiated: u64,
}

impl Tracked {
    pub fn new(source: VelocitySource, diff: Differentiator) -> Self {
        Self {
            source,
            diff,
            ..Self::default()
        }
    }

    /// Take a new measurement; (v, ω) by [`VelocitySource`].
    pub fn update(&mut self, m: Measured) {
        // the differentiator sees every pose, so that `auto` has its estimate ready
        let diff = self.diff.update(&m);
        if m.twist.is_some_and(|(v, w)| v != 0.0 || w != 0.0) {
            self.twist_seen = true;
        }
        let twist = match self.source {
            VelocitySource::Twist => m.twist,
            VelocitySource::Auto => m.twist.filter(|_| self.twist_seen),
            VelocitySource::Differentiate => None,
        };
        let (v, omega) = match twist {
            Some(t) => t,
            None => {
                self.differentiated += 1;
                diff.unwrap_or((0.0, 0.0))
            }
        };
        self.state = Some(UnicycleState {
            x: m.x,
            y: m.y,
            theta: m.theta,
            v,
            omega,
        });
    }

    /// A new publisher of this robot's poses: its stamps and twists start afresh.
    pub fn restart(&mut self) {
        self.diff.restart();
        self.twist_seen = false;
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

    /// A robot driving at v = 0.1 m/s, ω = 0.2 rad/s, sampled every 50 ms from t = 0.
    fn arc(k: i64, twist: Option<(f64, f64)>) -> Measured {
        let t = k as f64 * 0.05;
        let th = 0.2 * t;
        // the exact arc of radius v/ω = 0.5 m
        Measured {
            stamp_ns: k * 50_000_000,
            x: 0.5 * th.sin(),
            y: 0.5 * (1.0 - th.cos()),
            theta: th,
            twist,
        }
    }

    #[test]
    fn velocity_sources_twist_differentiate_and_auto() {
        let zero = Some((0.0, 0.0));
        for (src, twist, want) in [
            // a zeroed twist: `twist` believes it, the others differentiate
            (VelocitySource::Twist, zero, (0.0, 0.0)),
            (VelocitySource::Differentiate, zero, (0.1, 0.2)),
            (VelocitySource::Auto, zero, (0.1, 0.2)),
            // a filled (here deliberately wrong) twist: auto takes it, differentiate does not
            (VelocitySource::Auto, Some((0.3, 0.0)), (0.3, 0.0)),
            (VelocitySource::Differentiate, Some((0.3, 0.0)), (0.1, 0.2)),
            (VelocitySource::Twist, None, (0.1, 0.2)),
        ] {
            let mut t = Tracked::new(src, Differentiator::new(0.0, 0.5));
            for k in 0..5 {
                t.update(arc(k, twist));
            }
            let s = t.state.unwrap();
            assert!(
                (s.v - want.0).abs() < 1e-6 && (s.omega - want.1).abs() < 1e-9,
                "{src:?} with twist {twist:?}: ({}, {}) instead of {want:?}",
                s.v,
                s.omega
            );
        }
        // auto switches to the twist once it has seen a non-zero one, and stays with it
        let mut t = Tracked::new(VelocitySource::Auto, Differentiator::new(0.0, 0.5));
        t.update(arc(0, zero));
        t.update(arc(1, zero));
        assert!((t.state.unwrap().omega - 0.2).abs() < 1e-9);
        t.update(arc(2, Some((0.1, 0.2))));
        t.update(arc(3, zero)); // the robot reports a stop: believed
        assert_eq!(t.state.unwrap().omega, 0.0);
        assert_eq!(t.differentiated, 2);
    }

    #[test]
    fn the_differentiator_filters_keeps_repeats_and_restarts_after_gaps() {
        // τ = 50 ms at dt = 50 ms: α = 1/2, so a step of the raw rate from 0 to ω is halved
        let mut d = Differentiator::new(0.05, 0.5);
        let still = |k: i64, th: f64| Measured {
            stamp_ns: k * 50_000_000,
            x: 0.0,
            y: 0.0,
            theta: th,
            twist: None,
        };
        assert_eq!(d.update(&still(0, 0.0)), None);
        assert_eq!(d.update(&still(1, 0.0)), Some((0.0, 0.0)));
        let (_, w) = d.update(&still(2, 0.01)).unwrap(); // raw ω = 0.2
        assert!((w - 0.1).abs() < 1e-12, "{w}");
        // the same stamp again (a repeated message): the estimate stays
        let (_, w2) = d.update(&still(2, 0.01)).unwrap();
        assert_eq!(w, w2);
        // 1 s later (beyond max_gap): the raw rate over the gap, unfiltered
        let (_, w3) = d.update(&still(22, 0.11)).unwrap();
        assert!((w3 - 0.1).abs() < 1e-12, "{w3}");
        // the stamps, not the arrival times, give dt; stamps wrap heading differences
        let mut d = Differentiator::new(0.0, 0.0);
        d.update(&still(0, 3.1));
        let (_, w) = d.update(&still(1, -3.1)).unwrap();
        assert!(
            (w - (std::f64::consts::TAU - 6.2) / 0.05).abs() < 1e-9,
            "{w}"
        );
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
