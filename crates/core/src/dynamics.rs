//! The double integrator of thesis eq. (4.1): q̇ = v, v̇ = u.
//!
//! Integration scheme: semi-implicit (symplectic) Euler with `substeps` equal sub-steps of
//! `dt / substeps` per tick, the control held constant over the tick (zero-order hold):
//!
//! ```text
//! v ← v + u·h;   v ← sat(v, v_max);   q ← q + v·h        (h = dt / substeps)
//! ```
//!
//! Semi-implicit Euler is the usual choice for a double integrator under a consensus law: unlike
//! explicit Euler it does not pump energy into an undamped oscillator, and it costs the same.
//! `sat` scales the velocity down to `v_max` when a speed limit is configured.

use crate::Vec3;
use serde::{Deserialize, Serialize};

/// Position and velocity of one body.
#[derive(Clone, Copy, Debug, PartialEq, Default, Serialize, Deserialize)]
pub struct BodyState {
    pub position: Vec3,
    pub velocity: Vec3,
}

/// How the engine integrates the double integrator.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Integrator {
    /// Length of one tick, seconds.
    pub dt: f64,
    /// Equal sub-steps per tick (≥ 1).
    pub substeps: u32,
    /// Optional speed limit, m/s.
    pub max_speed: Option<f64>,
}

impl Integrator {
    /// Advance `state` by one tick under the constant acceleration `u` (eq. 4.1).
    #[inline]
    pub fn step(&self, state: &mut BodyState, u: &Vec3) {
        let h = self.dt / f64::from(self.substeps);
        for _ in 0..self.substeps {
            state.velocity += u * h;
            if let Some(vmax) = self.max_speed {
                let s = state.velocity.norm();
                if s > vmax {
                    state.velocity *= vmax / s;
                }
            }
            state.position += state.velocity * h;
        }
    }
}

/// The velocity-command discretisation of the author's Robotarium script (thesis Sec. 5.2.2.2,
/// Fig. 5.19): the robots take velocity commands, so the acceleration u of (4.40) becomes a
/// command once per tick, and the velocity the next tick's controller sees is that command:
///
/// ```text
/// v_cmd = sat(v + dt·u, v_max);   v ← g·v_cmd;   q ← q + dt·v
/// ```
///
/// `g` is the linear gain the script's single-integrator-to-unicycle mapping applies to the
/// command (0.75 there); the robot moves at, and the next tick reads back, g·v_cmd. With g = 1
/// this is the semi-implicit Euler step of [`Integrator`] with one substep (same arithmetic);
/// g < 1 damps the stepped consensus: one mode z̈ = −λ(z + γż) is stable iff
/// λ < 2(1 + g) / (g·(2·dt·γ + dt²)) (docs/controllers.md, "The velocity-command step").
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct VelocityCommand {
    /// Length of one tick (the command is held over it), seconds.
    pub dt: f64,
    /// Optional cap on the command's speed, m/s (applied before the gain, as in the script).
    pub max_speed: Option<f64>,
    /// g ∈ (0, 1]: the fraction of the command the robot executes and reports.
    pub gain: f64,
}

impl VelocityCommand {
    /// Advance `state` by one tick under the acceleration `u` of (4.40).
    #[inline]
    pub fn step(&self, state: &mut BodyState, u: &Vec3) {
        let mut cmd = state.velocity + u * self.dt;
        if let Some(vmax) = self.max_speed {
            let s = cmd.norm();
            if s > vmax {
                cmd *= vmax / s;
            }
        }
        state.velocity = cmd * self.gain;
        state.position += state.velocity * self.dt;
    }

    /// The largest eigenvalue λ of the (leader-augmented) Laplacian for which one consensus mode
    /// z̈ = −λ(z + γż) stepped this way decays (Jury's test, the binding condition).
    pub fn lambda_limit(&self, gamma: f64) -> f64 {
        let dt = self.dt;
        2.0 * (1.0 + self.gain) / (self.gain * (2.0 * dt * gamma + dt * dt))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn constant_acceleration_matches_hand_values() {
        let integ = Integrator {
            dt: 0.1,
            substeps: 1,
            max_speed: None,
        };
        let mut s = BodyState::default();
        integ.step(&mut s, &Vec3::new(1.0, 0.0, 0.0));
        // v = 0.1, q = 0.01 (semi-implicit: position uses the new velocity)
        assert!((s.velocity.x - 0.1).abs() < 1e-15);
        assert!((s.position.x - 0.01).abs() < 1e-15);
        integ.step(&mut s, &Vec3::new(1.0, 0.0, 0.0));
        assert!((s.velocity.x - 0.2).abs() < 1e-15);
        assert!((s.position.x - 0.03).abs() < 1e-15);
    }

    #[test]
    fn substeps_refine_and_speed_limit_clamps() {
        let coarse = Integrator {
            dt: 1.0,
            substeps: 1,
            max_speed: None,
        };
        let fine = Integrator {
            dt: 1.0,
            substeps: 1000,
            max_speed: None,
        };
        let u = Vec3::new(0.0, 2.0, 0.0);
        let (mut a, mut b) = (BodyState::default(), BodyState::default());
        coarse.step(&mut a, &u);
        fine.step(&mut b, &u);
        // exact: y = 0.5·2·1² = 1
        assert!((a.position.y - 2.0).abs() < 1e-12);
        assert!((b.position.y - 1.0).abs() < 2e-3);
        let limited = Integrator {
            dt: 1.0,
            substeps: 10,
            max_speed: Some(0.5),
        };
        let mut c = BodyState::default();
        limited.step(&mut c, &u);
        assert!((c.velocity.norm() - 0.5).abs() < 1e-12);
    }

    #[test]
    fn velocity_command_with_unit_gain_is_semi_implicit_euler() {
        let integ = Integrator {
            dt: 0.033,
            substeps: 1,
            max_speed: Some(0.15),
        };
        let cmd = VelocityCommand {
            dt: 0.033,
            max_speed: Some(0.15),
            gain: 1.0,
        };
        let (mut a, mut b) = (BodyState::default(), BodyState::default());
        for k in 0..50 {
            let u = Vec3::new((k as f64 * 0.7).sin() * 3.0, 1.0 - k as f64 * 0.1, 0.0);
            integ.step(&mut a, &u);
            cmd.step(&mut b, &u);
            assert_eq!(a, b, "tick {k}");
        }
    }

    #[test]
    fn velocity_command_caps_then_scales_and_reads_back_the_scaled_command() {
        let cmd = VelocityCommand {
            dt: 0.1,
            max_speed: Some(0.2),
            gain: 0.75,
        };
        let mut s = BodyState::default();
        cmd.step(&mut s, &Vec3::new(10.0, 0.0, 0.0));
        // v + dt·u = 1.0, capped to 0.2, then ×0.75 = 0.15; q = 0.1·0.15
        assert!((s.velocity.x - 0.15).abs() < 1e-15);
        assert!((s.position.x - 0.015).abs() < 1e-15);
        cmd.step(&mut s, &Vec3::zeros());
        // no acceleration: the read-back command decays by g each tick
        assert!((s.velocity.x - 0.1125).abs() < 1e-15);
    }

    /// One mode z̈ = −λ(z + γż) at 0.99 and 1.01 times the limit: decays / grows.
    #[test]
    fn velocity_command_lambda_limit_separates_decay_from_growth() {
        let gamma = 8.0;
        let cmd = VelocityCommand {
            dt: 0.033,
            max_speed: None,
            gain: 0.75,
        };
        let lim = cmd.lambda_limit(gamma);
        assert!((lim - 8.820).abs() < 1e-3, "{lim}");
        for (f, decays) in [(0.99, true), (1.01, false)] {
            let lambda = f * lim;
            let mut s = BodyState {
                position: Vec3::new(1.0, 0.0, 0.0),
                velocity: Vec3::zeros(),
            };
            for _ in 0..20_000 {
                let u = -(s.position + s.velocity * gamma) * lambda;
                cmd.step(&mut s, &u);
            }
            assert_eq!(s.position.norm() < 1e-3, decays, "λ = {lambda}: {s:?}");
        }
    }
}
