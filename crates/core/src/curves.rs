//! The open curves s(d) of thesis Sec. 4.2 ("segregation in curves"), parametrised by the
//! distance travelled d ≥ 0 from the curve's origin (Sec. 4.2.1).
//!
//! The catalogue is the one of the thesis's Ch. 5: curves A, B and C of the 2D simulations
//! (Sec. 5.2.1.1, Fig. 5.14), the spiral of the Robotarium experiment (Sec. 5.2.1.2,
//! Fig. 5.16) and the line and helicoid of the 3D simulations (Fig. 5.15). 2D curves keep
//! z = 0.
//!
//! Design decision: the curves that take √d (B, Spiral, Helicoid) clamp d at 0, so that a
//! negative argument gives the curve's origin instead of NaN. The controller never produces a
//! negative d (d_i = r_i b_i with r_i, b_i ≥ 0, eq. 4.5), but a NaN in a desired position would
//! poison the whole consensus.

use crate::Vec3;
use serde::{Deserialize, Serialize};

/// A parametric open curve known to every robot (Sec. 4.2.2: "all robots must have the
/// knowledge of the parametric equations of the same open curve").
pub trait Curve {
    /// s(d): the point at parameter d (the "distance travelled" of Sec. 4.2.4).
    fn point(&self, d: f64) -> Vec3;
    /// 2 or 3. A 2D curve has z = 0 everywhere and its robots draw 2D offsets w_i.
    fn dims(&self) -> u8;
}

/// The curves the thesis uses.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum CurveKind {
    /// Curve A (Fig. 5.14): s = [d, 0].
    A,
    /// Curve B (Fig. 5.14): s = [√(2d) cos √(2d), √(2d) sin √(2d)].
    B,
    /// Curve C (Fig. 5.14): s = [5d cos 2d, 5d sin d].
    C,
    /// The Robotarium spiral (Fig. 5.16): s = [1.4 √d cos √(140d), √d sin √(140d)].
    Spiral,
    /// The 3D line (Fig. 5.15a): s = [d, 0, 0].
    Line3,
    /// The helicoid (Fig. 5.15b): s = [5 cos √(2d), 5 sin √(2d), 0.1 d].
    Helicoid,
}

impl CurveKind {
    pub const ALL: [CurveKind; 6] = [
        CurveKind::A,
        CurveKind::B,
        CurveKind::C,
        CurveKind::Spiral,
        CurveKind::Line3,
        CurveKind::Helicoid,
    ];

    /// The name used in scenario files: "a", "b", "c", "spiral", "line3", "helicoid".
    pub fn name(self) -> &'static str {
        match self {
            CurveKind::A => "a",
            CurveKind::B => "b",
            CurveKind::C => "c",
            CurveKind::Spiral => "spiral",
            CurveKind::Line3 => "line3",
            CurveKind::Helicoid => "helicoid",
        }
    }

    /// Inverse of [`CurveKind::name`], case-insensitive ("A" and "a" are both curve A).
    pub fn from_name(name: &str) -> Option<Self> {
        Self::ALL
            .into_iter()
            .find(|k| k.name().eq_ignore_ascii_case(name.trim()))
    }
}

/// Read by name, case-insensitively ([`CurveKind::from_name`]); an unknown name is an error
/// that names the field, the value and the choices.
impl<'de> Deserialize<'de> for CurveKind {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let name = String::deserialize(d)?;
        CurveKind::from_name(&name).ok_or_else(|| {
            let all: Vec<&str> = CurveKind::ALL.iter().map(|k| k.name()).collect();
            serde::de::Error::custom(format!(
                "controller.curve = {name:?} must be one of {} (thesis Sec. 5.2.1)",
                all.join(", ")
            ))
        })
    }
}

impl std::fmt::Display for CurveKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

impl Curve for CurveKind {
    fn point(&self, d: f64) -> Vec3 {
        match self {
            CurveKind::A => Vec3::new(d, 0.0, 0.0),
            CurveKind::B => {
                let t = (2.0 * d.max(0.0)).sqrt();
                let (s, c) = t.sin_cos();
                Vec3::new(t * c, t * s, 0.0)
            }
            CurveKind::C => Vec3::new(5.0 * d * (2.0 * d).cos(), 5.0 * d * d.sin(), 0.0),
            CurveKind::Spiral => {
                let d = d.max(0.0);
                let (s, c) = (140.0 * d).sqrt().sin_cos();
                let r = d.sqrt();
                Vec3::new(1.4 * r * c, r * s, 0.0)
            }
            CurveKind::Line3 => Vec3::new(d, 0.0, 0.0),
            CurveKind::Helicoid => {
                let d = d.max(0.0);
                let (s, c) = (2.0 * d).sqrt().sin_cos();
                Vec3::new(5.0 * c, 5.0 * s, 0.1 * d)
            }
        }
    }

    fn dims(&self) -> u8 {
        match self {
            CurveKind::A | CurveKind::B | CurveKind::C | CurveKind::Spiral => 2,
            CurveKind::Line3 | CurveKind::Helicoid => 3,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: Vec3, b: [f64; 3]) -> bool {
        (a - Vec3::new(b[0], b[1], b[2])).norm() < 1e-12
    }

    #[test]
    fn curve_a_and_line3_are_the_x_axis() {
        assert!(close(CurveKind::A.point(2.5), [2.5, 0.0, 0.0]));
        assert!(close(CurveKind::Line3.point(0.7), [0.7, 0.0, 0.0]));
        assert_eq!(CurveKind::A.dims(), 2);
        assert_eq!(CurveKind::Line3.dims(), 3);
    }

    #[test]
    fn curve_b_hand_values() {
        // d = 2: √(2d) = 2 → [2 cos 2, 2 sin 2]
        let p = CurveKind::B.point(2.0);
        assert!(close(p, [2.0 * 2f64.cos(), 2.0 * 2f64.sin(), 0.0]), "{p}");
        // d = π²/2: √(2d) = π → [−π, 0]
        let p = CurveKind::B.point(std::f64::consts::PI.powi(2) / 2.0);
        assert!(close(p, [-std::f64::consts::PI, 0.0, 0.0]), "{p}");
        assert!(close(CurveKind::B.point(0.0), [0.0, 0.0, 0.0]));
    }

    #[test]
    fn curve_c_hand_values() {
        // d = π/2: [5·π/2·cos π, 5·π/2·sin π/2] = [−5π/2, 5π/2]
        let h = std::f64::consts::FRAC_PI_2;
        let p = CurveKind::C.point(h);
        assert!(close(p, [-5.0 * h, 5.0 * h, 0.0]), "{p}");
        // d = 1: [5 cos 2, 5 sin 1]
        let p = CurveKind::C.point(1.0);
        assert!(close(p, [5.0 * 2f64.cos(), 5.0 * 1f64.sin(), 0.0]), "{p}");
    }

    #[test]
    fn spiral_hand_values() {
        // d = 1/140: √d = 1/√140, √(140 d) = 1 → [1.4 cos 1 /√140, sin 1 /√140]
        let r = (1.0f64 / 140.0).sqrt();
        let p = CurveKind::Spiral.point(1.0 / 140.0);
        assert!(close(p, [1.4 * r * 1f64.cos(), r * 1f64.sin(), 0.0]), "{p}");
        // d = π²/140: √(140d) = π → [−1.4 π/√140, 0]
        let d = std::f64::consts::PI.powi(2) / 140.0;
        let p = CurveKind::Spiral.point(d);
        assert!(close(p, [-1.4 * d.sqrt(), 0.0, 0.0]), "{p}");
        assert_eq!(CurveKind::Spiral.dims(), 2);
    }

    #[test]
    fn helicoid_hand_values() {
        // d = 0: [5, 0, 0]; d = π²/8: √(2d) = π/2 → [0, 5, 0.1 π²/8]
        assert!(close(CurveKind::Helicoid.point(0.0), [5.0, 0.0, 0.0]));
        let d = std::f64::consts::PI.powi(2) / 8.0;
        let p = CurveKind::Helicoid.point(d);
        assert!(close(p, [0.0, 5.0, 0.1 * d]), "{p}");
        assert_eq!(CurveKind::Helicoid.dims(), 3);
    }

    #[test]
    fn square_roots_clamp_negative_parameters() {
        for k in [CurveKind::B, CurveKind::Spiral, CurveKind::Helicoid] {
            let p = k.point(-1.0);
            assert_eq!(p, k.point(0.0), "{k}");
            assert!(p.iter().all(|x| x.is_finite()));
        }
    }

    #[test]
    fn names_round_trip() {
        for k in CurveKind::ALL {
            assert_eq!(CurveKind::from_name(k.name()), Some(k));
            assert_eq!(CurveKind::from_name(&k.name().to_uppercase()), Some(k));
        }
        assert_eq!(CurveKind::from_name("A"), Some(CurveKind::A));
        assert_eq!(CurveKind::from_name("spiral"), Some(CurveKind::Spiral));
        assert_eq!(CurveKind::from_name("circle"), None);
    }
}
