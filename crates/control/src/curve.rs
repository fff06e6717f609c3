//! Cluster segregation in curves (thesis Sec. 4.2, Alg. 4.1, eqs. 4.3–4.11).
//!
//! Robot i steers towards a desired position s(d_i) + w_i on an open curve known to every robot
//! (`swarmseg_core::curves`). A formation consensus over the fixed topology (4.3)–(4.4) makes
//! the position errors e_i = q_i − s(d_i) − w_i agree; the distance travelled d_i = r_i b_i
//! (4.5) is the product of an integer hierarchy estimate r_i (Alg. 4.1 lines 9–13, 17–20) and a
//! segregation distance b_i that grows by δ_b while robots of other groups are in range (4.6)
//! and is agreed by consensus (4.7). Robots of one group spread over a square (cube) of
//! half-side W_i around s(d_i) (lines 21–24), and a potential field between c_in and c_out
//! keeps them apart (4.8)–(4.10). The complete law is (4.11).
//!
//! The hierarchy estimate is kept as an integer: Alg. 4.1 starts it at 0 and only ever sets it
//! to r_j or r_j + 1, so r_i ∈ ℕ (proof of Theorem 2), and integers avoid float equality tests.
//! See `docs/controllers.md` ("Our reading of the garbled lines 17–24") for the reading of the garbled lines 17–24 of Alg. 4.1 and for
//! the step ε of the consensus (4.7).

use crate::contract::{Action, Channel, Controller, Observation, StepCtx};
use crate::registry::{BuildCtx, ControllerKind, Invalid, KindInfo, Measure, Overlay, ScenarioCtx};
use serde::{Deserialize, Serialize};
use swarmseg_core::Vec3;
use swarmseg_core::curves::{Curve, CurveKind};

/// The weight ε_ij of neighbour j in the segregation-distance consensus
/// b_i ← b_i − Σ_j ε_ij (b_i − b_j) (eq. 4.7 with a step).
///
/// Eq. (4.7) as printed has ε_ij = a_ij = 1: the iteration matrix I − L then has the eigenvalue
/// 1 − λ_max(L) ≤ −Δ (Δ the largest degree), so b diverges as soon as one robot has two
/// topology neighbours, and oscillates for ever with one (two robots swap their values). Every
/// variant here is stable on a connected topology.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub enum ConsensusStep {
    /// ε_ij = ε for every neighbour. Stable for ε < 2/λ_max(L); ε ≤ 1/(Δ + 1) is sufficient.
    /// A robot does not know Δ, so this is a scenario value (the author's code uses 0.1).
    Fixed(f64),
    /// ε_ij = 1/(deg_i + 1): purely local and always stable (the iteration matrix is row
    /// stochastic with a positive diagonal), but it agrees on a degree-weighted mean, not on the
    /// average.
    Degree,
    /// ε_ij = 1/(1 + max(deg_i, deg_j)) (Metropolis–Hastings weights; deg_j travels in the
    /// message): symmetric and doubly stochastic, so the consensus keeps Σ b_i and agrees on the
    /// average, as the proof of Theorem 2 assumes.
    Metropolis,
}

/// Parameters of the curve controller, named as in thesis Secs. 4.2 and 5.2.1.2.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct CurveParams {
    /// The curve s(d) every robot knows (Sec. 4.2.2).
    pub curve: CurveKind,
    /// c: the range within which robots exchange h, r, q, w (Alg. 4.1 line 7; R_com).
    pub comm_radius: f64,
    /// c_out: collision avoidance acts below this distance (4.8); also the same-group
    /// desired-offset conflict distance of Alg. 4.1 line 21.
    pub c_out: f64,
    /// c_in: the radius considered for collision (4.8)–(4.9).
    pub c_in: f64,
    /// γ: absolute velocity damping of the formation law (4.4).
    pub gamma: f64,
    /// δ_b: increment of the segregation distance (4.6).
    pub delta_b: f64,
    /// δ_W: growth of the half-side W_i of the offset region (Alg. 4.1 line 22).
    pub delta_w: f64,
    /// Q_col of the potential (4.9): bounds its peak at c_in (Sec. 4.2.7.2, eq. 4.27).
    pub q_col: f64,
    /// ε_ij of the consensus (4.7); see [`ConsensusStep`].
    pub consensus_step: ConsensusStep,
    /// Advance each neighbour's broadcast e_j and q_j by dt·v_j before using them in (4.4) and
    /// (4.10): a message is one tick old when it arrives (`docs/controllers.md`, "Timing").
    pub predict_neighbours: bool,
}

impl CurveParams {
    /// The Robotarium experiment of Fig. 5.16 (Sec. 5.2.1.2): δ_b = 0.0003, δ_W = 0.001, γ = 3,
    /// c = 0.30 m, c_out = 0.15 m, c_in = 0.11 m, on the spiral. The thesis gives no Q_col; the
    /// author's code uses 600 000 (with a different potential, see `docs/controllers.md`, "Parameters"),
    /// and ε = 0.1.
    pub fn robotarium() -> Self {
        Self {
            curve: CurveKind::Spiral,
            comm_radius: 0.30,
            c_out: 0.15,
            c_in: 0.11,
            gamma: 3.0,
            delta_b: 0.0003,
            delta_w: 0.001,
            q_col: 600_000.0,
            consensus_step: ConsensusStep::Metropolis,
            predict_neighbours: false,
        }
    }

    /// Saturation of W_i: c/(2√2), so the region has side c/√2 and diagonal c (Alg. 4.1
    /// line 22, Fig. 4.4): two robots anywhere in one region are within range of each other.
    pub fn w_max(&self) -> f64 {
        self.comm_radius / (2.0 * std::f64::consts::SQRT_2)
    }
}

/// What a curve robot broadcasts each tick. The same message goes on `Range` (read: h, r, q, w,
/// Alg. 4.1 lines 3 and 8) and on `Topology` (read: e, b, deg, Alg. 4.1 lines 3–5 and eq. 4.7);
/// `v` serves [`CurveParams::predict_neighbours`]. Plain data: no allocation per tick.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct CurveMsg {
    /// h_i
    pub group: u16,
    /// r_i, the estimated position of i's group in the hierarchy (0 = first)
    pub rank: u32,
    /// q_i, v_i (the measured state this tick)
    pub q: [f64; 3],
    pub v: [f64; 3],
    /// w_i, the desired offset from s(d_i)
    pub w: [f64; 3],
    /// e_i of (4.3)
    pub e: [f64; 3],
    /// b_i after this tick's (4.7) and (4.6)
    pub b: f64,
    /// deg_i: topology messages i received this tick (for [`ConsensusStep::Metropolis`])
    pub degree: u16,
}

/// One robot's curve controller state.
#[derive(Clone, Debug)]
pub struct CurveController {
    pub params: CurveParams,
    group: u16,
    /// r_i
    rank: u32,
    /// b_i
    b: f64,
    /// w_i
    w: Vec3,
    /// W_i
    w_half: f64,
    /// deg_i as counted at the last step
    degree: u16,
}

fn v3(a: [f64; 3]) -> Vec3 {
    Vec3::new(a[0], a[1], a[2])
}

fn arr(v: &Vec3) -> [f64; 3] {
    [v.x, v.y, v.z]
}

/// One consensus step (4.7) on the segregation distance: b_i − Σ_j ε_ij (b_i − b_j) over the
/// `(b_j, deg_j)` of the topology neighbours, with `deg_i` the number of them.
pub fn consensus_b(
    step: ConsensusStep,
    b_i: f64,
    deg_i: u16,
    neighbours: impl Iterator<Item = (f64, u16)>,
) -> f64 {
    let mut acc = 0.0;
    for (b_j, deg_j) in neighbours {
        let eps = match step {
            ConsensusStep::Fixed(e) => e,
            ConsensusStep::Degree => 1.0 / (f64::from(deg_i) + 1.0),
            ConsensusStep::Metropolis => 1.0 / (1.0 + f64::from(deg_i.max(deg_j))),
        };
        acc += eps * (b_i - b_j);
    }
    b_i - acc // (4.7)
}

/// −∇_{q_i} ψ_col(‖q_ij‖) for one neighbour, q_ij = q_i − q_j (eqs. 4.8–4.10).
///
/// ψ_col(x) = ∫_{c_out}^x φ_col(s) ds on [c_in, c_out), 0 otherwise (4.8), with
/// φ_col(s) = −s / ((s − c_in)² + 1/Q_col) (4.9). Then ∇_{q_i} ψ = φ_col(‖q_ij‖) q_ij/‖q_ij‖, so
/// the term pushes i away from j with magnitude ‖q_ij‖/((‖q_ij‖ − c_in)² + 1/Q_col).
/// Zero outside (c_in, c_out), as (4.8) is written.
pub fn collision_push(q_ij: &Vec3, c_in: f64, c_out: f64, q_col: f64) -> Vec3 {
    let x = q_ij.norm();
    if !(x > c_in && x < c_out) {
        return Vec3::zeros();
    }
    let phi = -x / ((x - c_in).powi(2) + 1.0 / q_col); // (4.9)
    -(q_ij / x) * phi // −∇ψ_col (4.10)
}

impl CurveController {
    /// Alg. 4.1 line 1: r_i = 0, w_i = 0, W_i = 0; and b_i = 0 (Sec. 4.2.4.2: "initialized with
    /// zero for all robots"). No random draw happens before the first conflict (line 23), so
    /// `_rng` is unused; it is taken for the same constructor shape as the radial controller.
    pub fn new(params: CurveParams, group: u16, _rng: &mut impl rand::Rng) -> Self {
        Self {
            params,
            group,
            rank: 0,
            b: 0.0,
            w: Vec3::zeros(),
            w_half: 0.0,
            degree: 0,
        }
    }

    /// r_i
    pub fn rank(&self) -> u32 {
        self.rank
    }

    /// b_i
    pub fn b(&self) -> f64 {
        self.b
    }

    /// d_i = r_i b_i (4.5)
    pub fn distance(&self) -> f64 {
        f64::from(self.rank) * self.b // (4.5)
    }

    /// w_i
    pub fn offset(&self) -> Vec3 {
        self.w
    }

    /// W_i
    pub fn offset_half_side(&self) -> f64 {
        self.w_half
    }

    /// s(d_i) + w_i: the desired position (4.3). The formation law only makes the errors agree,
    /// so robots settle at this point plus a common offset ē.
    pub fn desired(&self) -> Vec3 {
        self.params.curve.point(self.distance()) + self.w
    }

    /// Alg. 4.1 lines 9–13 and 17–20 for one robot j in range: the hierarchy estimate.
    pub fn hierarchy_step(&mut self, h_j: u16, r_j: u32) {
        // lines 9–13: j is of a lower group and not behind me → one place after j
        if self.group > h_j && r_j >= self.rank {
            self.rank = r_j + 1;
        }
        // lines 17–20: same group, j knows of a further place → adopt it
        if self.group == h_j && r_j > self.rank {
            self.rank = r_j;
        }
    }

    /// Alg. 4.1 lines 21–24 for one robot j of my group in range: when our desired offsets are
    /// closer than c_out, grow W_i by δ_W (saturated at c/(2√2)) and draw a new w_i uniformly
    /// from the square (2D) or cube (3D) of half-side W_i. Returns whether it redrew.
    pub fn offset_step(&mut self, w_j: &Vec3, rng: &mut impl rand::Rng) -> bool {
        let p = self.params;
        if (w_j - self.w).norm() >= p.c_out {
            return false;
        }
        self.w_half = (self.w_half + p.delta_w).min(p.w_max()); // line 22
        let half = self.w_half;
        let mut draw = || (2.0 * rng.random::<f64>() - 1.0) * half; // rand(−W_i, W_i)
        let x = draw();
        let y = draw();
        let z = if p.curve.dims() == 3 { draw() } else { 0.0 };
        self.w = Vec3::new(x, y, z); // line 23
        true
    }
}

impl Controller for CurveController {
    type Msg = CurveMsg;
    const COLUMNS: &'static [&'static str] = &["hierarchy", "b", "W"];

    fn step(
        &mut self,
        ctx: &mut StepCtx<'_>,
        obs: &Observation<'_, CurveMsg>,
        out: &mut Action<CurveMsg>,
    ) {
        let p = self.params;
        let q = obs.state.position;
        let v = obs.state.velocity;
        let me = ctx.robot;

        // Alg. 4.1 lines 7–26: robots within c.
        let mut enemy_in_range = false;
        for (from, m) in obs.inbox.on(Channel::Range) {
            if from == me || (v3(m.q) - q).norm() >= p.comm_radius {
                continue; // line 7
            }
            self.hierarchy_step(m.group, m.rank); // lines 9–13, 17–20
            if m.group != self.group {
                enemy_in_range = true; // lines 14–16
            } else {
                self.offset_step(&v3(m.w), ctx.rng); // lines 21–24
            }
        }

        // Line 27: consensus (4.7) on the values every neighbour broadcast last tick, then the
        // increment (4.6) once per tick with another group in range.
        let neighbours = || {
            obs.inbox
                .on(Channel::Topology)
                .filter(move |(from, _)| *from != me)
        };
        let degree = u16::try_from(neighbours().count()).unwrap_or(u16::MAX);
        self.b = consensus_b(
            p.consensus_step,
            self.b,
            degree,
            neighbours().map(|(_, m)| (m.b, m.degree)),
        );
        if enemy_in_range {
            self.b += p.delta_b; // (4.6)
        }
        self.degree = degree;

        // Line 28: d_i = r_i b_i (4.5); the error (4.3).
        let s = p.curve.point(self.distance());
        let e = q - s - self.w; // (4.3)

        // Formation law (4.4): −Σ a_ij (e_i − e_j) − γ q̇_i over the fixed topology.
        let mut u = -p.gamma * v;
        for (_, m) in neighbours() {
            let mut e_j = v3(m.e);
            if p.predict_neighbours {
                e_j += ctx.dt * v3(m.v); // ė_j = v_j between the discrete changes of d_j, w_j
            }
            u -= e - e_j; // (4.4)
        }

        // Collision avoidance (4.10) with the robots in range closer than c_out.
        for (from, m) in obs.inbox.on(Channel::Range) {
            if from == me {
                continue;
            }
            let mut q_j = v3(m.q);
            if p.predict_neighbours {
                q_j += ctx.dt * v3(m.v);
            }
            u += collision_push(&(q - q_j), p.c_in, p.c_out, p.q_col); // (4.8)–(4.10)
        }

        // Line 29: the complete law (4.11) = (4.4) + (4.10).
        if p.curve.dims() == 2 {
            u.z = 0.0;
        }
        out.accel = u;
        out.columns[0] = f64::from(self.rank);
        out.columns[1] = self.b;
        out.columns[2] = self.w_half;

        let msg = CurveMsg {
            group: self.group,
            rank: self.rank,
            q: arr(&q),
            v: arr(&v),
            w: arr(&self.w),
            e: arr(&e),
            b: self.b,
            degree,
        };
        // line 3: to the robots in range, and e_i, b_i to the topology neighbours
        out.broadcast_on(&[Channel::Range, Channel::Topology], msg);
    }

    /// A robot that changes group starts over as a new member would (Alg. 4.1 line 1):
    /// r_i = 0, w_i = 0, W_i = 0 — r never decreases under Alg. 4.1, so a robot that moved to
    /// a lower group would otherwise stay too far along the curve. b_i is kept: it is the
    /// swarm's shared segregation distance, not a property of the group.
    fn regroup(&mut self, group: swarmseg_core::GroupId) {
        self.group = group.0;
        self.rank = 0;
        self.w = Vec3::zeros();
        self.w_half = 0.0;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::contract::{Delivery, Inbox};
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;
    use swarmseg_core::dynamics::BodyState;
    use swarmseg_core::{GroupId, RobotId};

    fn params() -> CurveParams {
        CurveParams {
            curve: CurveKind::A,
            ..CurveParams::robotarium()
        }
    }

    fn robot(group: u16, rank: u32) -> CurveController {
        let mut r = CurveController::new(params(), group, &mut ChaCha8Rng::seed_from_u64(0));
        r.rank = rank;
        r
    }

    fn msg(group: u16, rank: u32, q: [f64; 3]) -> CurveMsg {
        CurveMsg {
            group,
            rank,
            q,
            v: [0.0; 3],
            w: [0.0; 3],
            e: [0.0; 3],
            b: 0.0,
            degree: 0,
        }
    }

    /// Step `c` once at `q`, `v` with the given (sender, channel, message) deliveries.
    fn step_with(
        c: &mut CurveController,
        q: Vec3,
        v: Vec3,
        dels: &[(u32, Channel, CurveMsg)],
        dt: f64,
        rng: &mut ChaCha8Rng,
    ) -> Action<CurveMsg> {
        let msgs: Vec<CurveMsg> = dels.iter().map(|d| d.2).collect();
        let deliveries: Vec<Delivery> = dels
            .iter()
            .enumerate()
            .map(|(k, d)| Delivery {
                from: RobotId(d.0),
                channel: d.1,
                index: k as u32,
            })
            .collect();
        let obs = Observation {
            tick: 0,
            time: 0.0,
            state: BodyState {
                position: q,
                velocity: v,
            },
            inbox: Inbox {
                deliveries: &deliveries,
                messages: &msgs,
            },
        };
        let mut ctx = StepCtx {
            tick: 0,
            time: 0.0,
            dt,
            robot: RobotId(0),
            group: GroupId(c.group),
            rng,
        };
        let mut out = Action::default();
        c.step(&mut ctx, &obs, &mut out);
        out
    }

    #[test]
    fn hierarchy_rules_of_alg_4_1() {
        // lines 9–13: a lower group at my place or beyond pushes me one place after it
        let mut i = robot(2, 0);
        i.hierarchy_step(0, 0);
        assert_eq!(i.rank, 1);
        i.hierarchy_step(1, 3); // r_j > r_i: r_i = r_j + 1, not r_i + 1
        assert_eq!(i.rank, 4);
        i.hierarchy_step(1, 2); // r_j < r_i: nothing
        assert_eq!(i.rank, 4);
        i.hierarchy_step(3, 9); // a higher group never moves me
        assert_eq!(i.rank, 4);
        // lines 17–20: same group, strictly greater → adopt
        let mut k = robot(1, 1);
        k.hierarchy_step(1, 3);
        assert_eq!(k.rank, 3);
        k.hierarchy_step(1, 2);
        assert_eq!(k.rank, 3);
        // the first group never leaves r = 0 (proof of Theorem 2)
        let mut first = robot(0, 0);
        for (h, r) in [(0, 0), (1, 5), (2, 0), (0, 0)] {
            first.hierarchy_step(h, r);
        }
        assert_eq!(first.rank, 0);
    }

    #[test]
    fn offset_redraw_grows_and_saturates_the_region() {
        let mut i = robot(0, 0);
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        // far apart desired offsets: no redraw
        assert!(!i.offset_step(&Vec3::new(0.2, 0.0, 0.0), &mut rng));
        assert_eq!(i.w_half, 0.0);
        // conflicting (both 0): W = δ_W = 0.001, w ∈ (−W, W)², z = 0 in 2D
        assert!(i.offset_step(&Vec3::zeros(), &mut rng));
        assert!((i.w_half - 0.001).abs() < 1e-15);
        assert!(i.w.x.abs() <= 0.001 && i.w.y.abs() <= 0.001 && i.w.z == 0.0);
        assert_ne!(i.w, Vec3::zeros());
        // keep conflicting: W saturates at c/(2√2) = 0.30/(2√2) ≈ 0.10607
        for _ in 0..500 {
            let w = i.w;
            i.offset_step(&w, &mut rng);
            assert!(i.w.x.abs() <= i.w_half && i.w.y.abs() <= i.w_half);
        }
        assert!((i.w_half - 0.3 / (2.0 * 2f64.sqrt())).abs() < 1e-15);
        // 3D curve: the cube, z drawn too
        let mut j = CurveController::new(
            CurveParams {
                curve: CurveKind::Line3,
                ..params()
            },
            0,
            &mut rng,
        );
        j.offset_step(&Vec3::zeros(), &mut rng);
        assert!(j.w.z != 0.0 && j.w.z.abs() <= 0.001);
    }

    #[test]
    fn collision_push_is_eqs_4_8_to_4_10() {
        let (c_in, c_out, q) = (0.11, 0.15, 600_000.0);
        // ‖q_ij‖ = 0.13 along x: magnitude 0.13 / (0.02² + 1/Q), away from j
        let f = collision_push(&Vec3::new(0.13, 0.0, 0.0), c_in, c_out, q);
        let mag = 0.13 / (0.0004 + 1.0 / q);
        assert!((f.x - mag).abs() < 1e-9 && f.y == 0.0, "{f}");
        // direction follows q_ij: (−0.06, 0.08) has norm 0.10 < c_in → 0 as (4.8) is written
        assert_eq!(
            collision_push(&Vec3::new(-0.06, 0.08, 0.0), c_in, c_out, q),
            Vec3::zeros()
        );
        // (−0.072, 0.096): norm 0.12, magnitude 0.12/(0.01² + 1/Q), direction (−0.6, 0.8)
        let f = collision_push(&Vec3::new(-0.072, 0.096, 0.0), c_in, c_out, q);
        let mag = 0.12 / (0.0001 + 1.0 / q);
        assert!((f.x + 0.6 * mag).abs() < 1e-9 && (f.y - 0.8 * mag).abs() < 1e-9);
        // at and beyond c_out: nothing
        assert_eq!(
            collision_push(&Vec3::new(0.15, 0.0, 0.0), c_in, c_out, q),
            Vec3::zeros()
        );
        assert_eq!(
            collision_push(&Vec3::new(0.0, 0.2, 0.0), c_in, c_out, q),
            Vec3::zeros()
        );
    }

    #[test]
    fn consensus_steps_of_eq_4_7() {
        // b_i = 1 with neighbours b = 0 (deg 1) and b = 4 (deg 3); deg_i = 2
        let nb = [(0.0, 1), (4.0, 3)];
        // a_ij = 1 as printed: 1 − (1 − 0) − (1 − 4) = 3
        let b = consensus_b(ConsensusStep::Fixed(1.0), 1.0, 2, nb.into_iter());
        assert!((b - 3.0).abs() < 1e-15);
        // ε = 1/(deg_i+1) = 1/3: 1 − (1 − 3)/3 = 5/3
        let b = consensus_b(ConsensusStep::Degree, 1.0, 2, nb.into_iter());
        assert!((b - 5.0 / 3.0).abs() < 1e-15);
        // Metropolis: ε = 1/3 for j1 (max(2,1)=2), 1/4 for j2 (max(2,3)=3): 1 − 1/3 + 3/4
        let b = consensus_b(ConsensusStep::Metropolis, 1.0, 2, nb.into_iter());
        assert!((b - (1.0 - 1.0 / 3.0 + 0.75)).abs() < 1e-15);
        assert_eq!(
            consensus_b(ConsensusStep::Metropolis, 2.5, 0, std::iter::empty()),
            2.5
        );
    }

    /// Iterate (4.7) synchronously on an undirected graph given by its adjacency lists.
    fn iterate(step: ConsensusStep, adj: &[Vec<usize>], b0: &[f64], n: usize) -> Vec<f64> {
        let mut b = b0.to_vec();
        for _ in 0..n {
            let prev = b.clone();
            for i in 0..b.len() {
                let deg = |k: usize| adj[k].len() as u16;
                b[i] = consensus_b(
                    step,
                    prev[i],
                    deg(i),
                    adj[i].iter().map(|&j| (prev[j], deg(j))),
                );
            }
        }
        b
    }

    #[test]
    fn eq_4_7_with_unit_weights_is_unstable_and_the_steps_are_not() {
        let path3 = vec![vec![1], vec![0, 2], vec![1]];
        let ring6: Vec<Vec<usize>> = (0..6).map(|i| vec![(i + 5) % 6, (i + 1) % 6]).collect();
        let pair = vec![vec![1], vec![0]];
        let spread = |b: &[f64]| {
            b.iter().cloned().fold(f64::MIN, f64::max) - b.iter().cloned().fold(f64::MAX, f64::min)
        };
        // a_ij = 1: path of 3 has λ_max(L) = 3 → eigenvalue −2 of I − L: the spread doubles
        let b = iterate(ConsensusStep::Fixed(1.0), &path3, &[1.0, 0.0, 0.0], 20);
        assert!(spread(&b) > 1e5, "{b:?}");
        let b = iterate(
            ConsensusStep::Fixed(1.0),
            &ring6,
            &[1.0, 0.0, 0.0, 0.0, 0.0, 0.0],
            20,
        );
        assert!(spread(&b) > 1e5, "{b:?}");
        // two robots just swap their values for ever
        let b = iterate(ConsensusStep::Fixed(1.0), &pair, &[1.0, 0.0], 21);
        assert_eq!(b, vec![0.0, 1.0]);
        // ε = 1/(Δ+1) = 1/3, 1/(deg_i+1) and Metropolis agree; Metropolis keeps the average
        for (g, b0) in [
            (&path3, vec![1.0, 0.0, 0.0]),
            (&ring6, vec![1.0, 0.0, 0.0, 0.0, 0.0, 0.0]),
            (&pair, vec![1.0, 0.0]),
        ] {
            for step in [
                ConsensusStep::Fixed(1.0 / 3.0),
                ConsensusStep::Degree,
                ConsensusStep::Metropolis,
            ] {
                let b = iterate(step, g, &b0, 300);
                assert!(spread(&b) < 1e-9, "{step:?} {b:?}");
                if step == ConsensusStep::Metropolis {
                    let mean = 1.0 / b0.len() as f64;
                    assert!((b[0] - mean).abs() < 1e-9, "{b:?}");
                }
            }
        }
        // ε = 1/2 = 1/Δ on the even ring is marginal (eigenvalue −1): it never agrees
        let b = iterate(
            ConsensusStep::Fixed(0.5),
            &ring6,
            &[1.0, 0.0, 1.0, 0.0, 1.0, 0.0],
            300,
        );
        assert!(spread(&b) > 0.5, "{b:?}");
    }

    #[test]
    fn complete_law_matches_hand_computation() {
        // Robot 0 of group 1, r = 0, b = 0.5, at q = (0.2, 0.1), v = (0.1, −0.2).
        // Range: robot 1 (group 0, r = 0) at (0.33, 0.1), 0.13 away → r_i = 1, enemy → +δ_b.
        // Topology: robot 2 with e = (0.3, 0.0), b = 1.5, deg 1; robot 3 with e = (0, 0.4),
        // b = 0.5, deg 2. deg_i = 2.
        let mut i = robot(1, 0);
        i.b = 0.5;
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let j1 = msg(0, 0, [0.33, 0.1, 0.0]);
        let mut t2 = msg(5, 0, [9.0, 9.0, 0.0]);
        t2.e = [0.3, 0.0, 0.0];
        t2.b = 1.5;
        t2.degree = 1;
        let mut t3 = msg(5, 0, [9.0, 9.0, 0.0]);
        t3.e = [0.0, 0.4, 0.0];
        t3.b = 0.5;
        t3.degree = 2;
        let out = step_with(
            &mut i,
            Vec3::new(0.2, 0.1, 0.0),
            Vec3::new(0.1, -0.2, 0.0),
            &[
                (1, Channel::Range, j1),
                (2, Channel::Topology, t2),
                (3, Channel::Topology, t3),
            ],
            0.033,
            &mut rng,
        );
        assert_eq!(i.rank, 1); // lines 9–13
        // (4.7) Metropolis: 0.5 − (0.5 − 1.5)/3 − 0 = 0.8333…; (4.6): + 0.0003
        let b = 0.5 + 1.0 / 3.0 + 0.0003;
        assert!((i.b - b).abs() < 1e-15, "{}", i.b);
        // (4.5) d = 1·b; curve A: s = (b, 0); (4.3) e = (0.2 − b, 0.1)
        let e = [0.2 - b, 0.1];
        // (4.4): −[(e − e2) + (e − e3)] − 3v
        let ux = -((e[0] - 0.3) + (e[0] - 0.0)) - 3.0 * 0.1;
        let uy = -((e[1] - 0.0) + (e[1] - 0.4)) + 3.0 * 0.2;
        // (4.10): q_ij = (−0.13, 0): push −x with 0.13/(0.02² + 1/Q)
        let push = 0.13 / (0.0004 + 1.0 / 600_000.0);
        assert!((out.accel.x - (ux - push)).abs() < 1e-9, "{}", out.accel.x);
        assert!((out.accel.y - uy).abs() < 1e-12, "{}", out.accel.y);
        assert_eq!(out.accel.z, 0.0);
        assert_eq!(out.columns[..3], [1.0, b, 0.0]);
        let sent = *out.outbox.get(Channel::Topology).unwrap();
        assert_eq!(sent, *out.outbox.get(Channel::Range).unwrap());
        assert!((sent.e[0] - e[0]).abs() < 1e-15 && (sent.e[1] - e[1]).abs() < 1e-15);
        assert_eq!((sent.rank, sent.degree, sent.group), (1, 2, 1));
        assert!(out.virtual_point.is_none());
    }

    #[test]
    fn out_of_range_and_own_messages_are_ignored() {
        let mut i = robot(1, 0);
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        // 0.30 away (line 7 needs < c) and my own echo
        let far = msg(0, 0, [0.3, 0.0, 0.0]);
        let own = msg(0, 4, [0.0, 0.0, 0.0]);
        let out = step_with(
            &mut i,
            Vec3::zeros(),
            Vec3::zeros(),
            &[(0, Channel::Range, own), (1, Channel::Range, far)],
            0.033,
            &mut rng,
        );
        assert_eq!((i.rank, i.b), (0, 0.0));
        assert_eq!(out.accel, Vec3::zeros());
    }

    #[test]
    fn same_group_in_range_redraws_the_offset_and_is_no_enemy() {
        let mut i = robot(0, 0);
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let mate = msg(0, 2, [0.2, 0.0, 0.0]);
        step_with(
            &mut i,
            Vec3::zeros(),
            Vec3::zeros(),
            &[(1, Channel::Range, mate)],
            0.033,
            &mut rng,
        );
        assert_eq!(i.rank, 2); // lines 17–20
        assert_eq!(i.b, 0.0); // no (4.6)
        assert!((i.w_half - 0.001).abs() < 1e-15); // lines 21–24
    }

    #[test]
    fn prediction_advances_neighbour_errors_by_one_tick() {
        let mut p = params();
        p.predict_neighbours = true;
        let mut i = CurveController::new(p, 0, &mut ChaCha8Rng::seed_from_u64(0));
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let mut t = msg(0, 0, [5.0, 0.0, 0.0]);
        t.e = [1.0, 0.0, 0.0];
        t.v = [2.0, 0.0, 0.0];
        let out = step_with(
            &mut i,
            Vec3::zeros(),
            Vec3::zeros(),
            &[(1, Channel::Topology, t)],
            0.1,
            &mut rng,
        );
        // e_j ← 1 + 0.1·2 = 1.2; u_x = −(0 − 1.2) = 1.2
        assert!((out.accel.x - 1.2).abs() < 1e-12, "{}", out.accel.x);
    }

    #[test]
    fn regroup_restarts_the_estimate_and_keeps_b() {
        let mut i = robot(1, 3);
        i.b = 0.7;
        i.w_half = 0.05;
        i.w = Vec3::new(0.01, 0.02, 0.0);
        i.regroup(GroupId(0));
        assert_eq!((i.group, i.rank, i.w_half, i.w), (0, 0, 0.0, Vec3::zeros()));
        assert_eq!(i.b, 0.7);
    }

    #[test]
    fn message_round_trips_through_bincode() {
        let mut m = msg(3, 2, [0.1, -0.2, 0.0]);
        m.b = 0.25;
        m.degree = 4;
        let cfg = bincode::config::standard();
        let bytes = bincode::serde::encode_to_vec(m, cfg).unwrap();
        let (back, _): (CurveMsg, usize) = bincode::serde::decode_from_slice(&bytes, cfg).unwrap();
        assert_eq!(back, m);
    }

    /// A closed loop without the engine: every robot steps on the messages broadcast at the
    /// previous tick (Range: senders within c at send time; Topology: the given graph), then
    /// the bodies advance by one semi-implicit Euler step (eq. 4.1).
    fn closed_loop(
        p: CurveParams,
        groups: &[u16],
        topology: &[Vec<usize>],
        start: &[Vec3],
        dt: f64,
        ticks: usize,
        vmax: f64,
    ) -> (Vec<CurveController>, Vec<BodyState>, f64) {
        let n = groups.len();
        let mut rngs: Vec<ChaCha8Rng> = (0..n as u64).map(ChaCha8Rng::seed_from_u64).collect();
        let mut ctl: Vec<CurveController> = (0..n)
            .map(|i| CurveController::new(p, groups[i], &mut rngs[i]))
            .collect();
        let mut st: Vec<BodyState> = start
            .iter()
            .map(|&q| BodyState {
                position: q,
                velocity: Vec3::zeros(),
            })
            .collect();
        let mut sent: Vec<Option<CurveMsg>> = vec![None; n];
        let mut sent_at: Vec<Vec3> = start.to_vec();
        let mut min_dist = f64::MAX;
        let mut outs: Vec<Action<CurveMsg>> = (0..n).map(|_| Action::default()).collect();
        for tick in 0..ticks {
            for i in 0..n {
                let mut dels = Vec::new();
                let mut msgs = Vec::new();
                for j in 0..n {
                    if let Some(m) = sent[j]
                        && j != i
                        && (sent_at[j] - sent_at[i]).norm() < p.comm_radius
                    {
                        dels.push(Delivery {
                            from: RobotId(j as u32),
                            channel: Channel::Range,
                            index: msgs.len() as u32,
                        });
                        msgs.push(m);
                    }
                }
                for &j in &topology[i] {
                    if let Some(m) = sent[j] {
                        dels.push(Delivery {
                            from: RobotId(j as u32),
                            channel: Channel::Topology,
                            index: msgs.len() as u32,
                        });
                        msgs.push(m);
                    }
                }
                let obs = Observation {
                    tick: tick as u64,
                    time: tick as f64 * dt,
                    state: st[i],
                    inbox: Inbox {
                        deliveries: &dels,
                        messages: &msgs,
                    },
                };
                let mut ctx = StepCtx {
                    tick: tick as u64,
                    time: tick as f64 * dt,
                    dt,
                    robot: RobotId(i as u32),
                    group: GroupId(groups[i]),
                    rng: &mut rngs[i],
                };
                outs[i].clear();
                ctl[i].step(&mut ctx, &obs, &mut outs[i]);
            }
            for i in 0..n {
                sent[i] = outs[i].outbox.get(Channel::Range).copied();
                sent_at[i] = st[i].position;
                let b = &mut st[i];
                b.velocity += outs[i].accel * dt;
                let sp = b.velocity.norm();
                if sp > vmax {
                    b.velocity *= vmax / sp;
                }
                b.position += b.velocity * dt;
            }
            for i in 0..n {
                for j in 0..i {
                    min_dist = min_dist.min((st[i].position - st[j].position).norm());
                }
            }
        }
        (ctl, st, min_dist)
    }

    fn six_on_a_ring() -> ([u16; 6], Vec<Vec<usize>>, Vec<Vec3>) {
        let groups = [0, 1, 0, 1, 0, 1];
        let ring: Vec<Vec<usize>> = (0..6).map(|i| vec![(i + 5) % 6, (i + 1) % 6]).collect();
        // alternating groups on a circle of radius 0.2: neighbours 0.2 apart (> c_out), all
        // within 0.4 of each other (not all within c)
        let start: Vec<Vec3> = (0..6)
            .map(|k| {
                let a = k as f64 * std::f64::consts::TAU / 6.0;
                Vec3::new(0.2 * a.cos(), 0.2 * a.sin(), 0.0)
            })
            .collect();
        (groups, ring, start)
    }

    fn check_segregated(
        p: &CurveParams,
        groups: &[u16],
        ctl: &[CurveController],
        st: &[BodyState],
        min_dist: f64,
    ) {
        let n = groups.len();
        for i in 0..n {
            // r_i converges to the hierarchy rank (group 0 first)
            assert_eq!(ctl[i].rank, u32::from(groups[i]), "robot {i}");
            // (4.7): one segregation distance, and it grew
            assert!((ctl[i].b - ctl[0].b).abs() < 1e-9 && ctl[0].b > 0.2);
            assert!(st[i].velocity.norm() < 1e-6, "robot {i} still moving");
            // (4.4): the errors agree, e_i = ē: every robot sits at s(d_i) + w_i + ē
            let e = |k: usize| st[k].position - ctl[k].desired();
            assert!(
                (e(i) - e(0)).norm() < 1e-6,
                "robot {i}: {} vs {}",
                e(i),
                e(0)
            );
            assert!(ctl[i].w.x.abs() <= p.w_max() && ctl[i].w.y.abs() <= p.w_max());
        }
        // no collision: the potential keeps every pair beyond c_in (4.29)
        assert!(min_dist > p.c_in, "min distance {min_dist}");
        // groups are apart: b stops growing only when no robot sees another group
        let mut max_x0 = f64::MIN;
        let mut min_x1 = f64::MAX;
        for i in 0..n {
            let x = st[i].position.x;
            if groups[i] == 0 {
                max_x0 = max_x0.max(x);
            } else {
                min_x1 = min_x1.min(x);
            }
            for j in 0..n {
                if groups[i] != groups[j] {
                    let dist = (st[i].position - st[j].position).norm();
                    assert!(dist >= p.comm_radius - 1e-9, "{i}–{j}: {dist}");
                }
            }
        }
        // and ordered along curve A: the first group nearer the origin of the curve
        assert!(max_x0 < min_x1, "{max_x0} {min_x1}");
    }

    #[test]
    fn two_groups_of_three_segregate_along_curve_a() {
        // Fig. 5.16 parameters on curve A, dt = 0.033 s, and the robots' speed limit: the
        // GRITSBot X tops out at 0.2 m/s (the author's code thresholds at 3/4 of it).
        // Every consensus step of (4.7), with and without neighbour prediction.
        let (groups, ring, start) = six_on_a_ring();
        for consensus_step in [
            ConsensusStep::Metropolis,
            ConsensusStep::Degree,
            ConsensusStep::Fixed(0.1),
        ] {
            for predict_neighbours in [false, true] {
                let p = CurveParams {
                    consensus_step,
                    predict_neighbours,
                    ..params()
                };
                let (ctl, st, min_dist) = closed_loop(p, &groups, &ring, &start, 0.033, 6000, 0.2);
                check_segregated(&p, &groups, &ctl, &st, min_dist);
            }
        }
    }

    #[test]
    fn thesis_potential_needs_a_small_step_without_a_speed_limit() {
        let (groups, ring, start) = six_on_a_ring();
        let p = params();
        // At dt = 0.001 the unbounded double integrator segregates without a collision …
        let (ctl, st, min_dist) = closed_loop(p, &groups, &ring, &start, 0.001, 60_000, f64::MAX);
        check_segregated(&p, &groups, &ctl, &st, min_dist);
        // … at dt = 0.033 the first contact at c_out kicks the robots by
        // 0.15/(0.04² + 1/Q)·dt ≈ 3 m/s in one tick: they fly off and collide
        let (_, st, min_dist) = closed_loop(p, &groups, &ring, &start, 0.033, 6000, f64::MAX);
        assert!(min_dist < p.c_in, "{min_dist}");
        assert!(st.iter().any(|s| s.position.norm() > 10.0));
    }
}

/// `consensus_step` as written: `"metropolis"`, `"degree"` or a number ε in (0, 1].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ConsensusStepFile(pub ConsensusStep);

impl Serialize for ConsensusStepFile {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        match self.0 {
            ConsensusStep::Metropolis => s.serialize_str("metropolis"),
            ConsensusStep::Degree => s.serialize_str("degree"),
            ConsensusStep::Fixed(e) => s.serialize_f64(e),
        }
    }
}

impl<'de> Deserialize<'de> for ConsensusStepFile {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct V;
        const WHAT: &str =
            "\"metropolis\", \"degree\" or a number in (0, 1] (≤ 1/(Δ+1) is stable, eq. 4.7)";
        impl serde::de::Visitor<'_> for V {
            type Value = ConsensusStepFile;
            fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                f.write_str(WHAT)
            }
            fn visit_str<E: serde::de::Error>(self, v: &str) -> Result<Self::Value, E> {
                match v {
                    "metropolis" => Ok(ConsensusStepFile(ConsensusStep::Metropolis)),
                    "degree" => Ok(ConsensusStepFile(ConsensusStep::Degree)),
                    _ => Err(E::invalid_value(serde::de::Unexpected::Str(v), &self)),
                }
            }
            fn visit_f64<E: serde::de::Error>(self, e: f64) -> Result<Self::Value, E> {
                if e > 0.0 && e <= 1.0 {
                    Ok(ConsensusStepFile(ConsensusStep::Fixed(e)))
                } else {
                    Err(E::invalid_value(serde::de::Unexpected::Float(e), &self))
                }
            }
            fn visit_i64<E: serde::de::Error>(self, e: i64) -> Result<Self::Value, E> {
                if e == 1 {
                    Ok(ConsensusStepFile(ConsensusStep::Fixed(1.0)))
                } else {
                    Err(E::invalid_value(serde::de::Unexpected::Signed(e), &self))
                }
            }
        }
        d.deserialize_any(V)
    }
}

/// `[controller] kind = "curve"`: thesis Sec. 4.2 (Alg. 4.1), over a fixed topology (required)
/// plus range. Collision radii c_in < c_out < comm_radius (= c).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CurveFile {
    pub curve: CurveKind,
    pub c_out: f64,
    pub c_in: f64,
    pub gamma: f64,
    pub delta_b: f64,
    pub delta_w: f64,
    /// Q_col of (4.9); the author's code uses 600,000.
    #[serde(default = "q_col_default")]
    pub q_col: f64,
    /// ε of (4.7): "metropolis" (default), "degree", or a number ≤ 1/(Δ + 1).
    #[serde(default = "metropolis")]
    pub consensus_step: ConsensusStepFile,
    #[serde(default)]
    pub predict_neighbours: bool,
    /// R_b, for the disc overlap and the collision count (default c_in / 2, as in Fig. 5.16).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub robot_radius: Option<f64>,
}

fn q_col_default() -> f64 {
    600_000.0
}
fn metropolis() -> ConsensusStepFile {
    ConsensusStepFile(ConsensusStep::Metropolis)
}

/// A validated curve swarm: the controller's parameters and the robot radius R_b the
/// collision count and the disc overlap use.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CurveSpec {
    pub params: CurveParams,
    pub robot_radius: f64,
}

impl CurveFile {
    pub fn validate(&self, ctx: &ScenarioCtx<'_>) -> Result<CurveSpec, Invalid> {
        for (name, v) in [
            ("gamma", self.gamma),
            ("q_col", self.q_col),
            ("c_in", self.c_in),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(Invalid::new(format!("controller.{name}"), v, "must be > 0"));
            }
        }
        for (name, v) in [("delta_b", self.delta_b), ("delta_w", self.delta_w)] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(Invalid::new(
                    format!("controller.{name}"),
                    v,
                    "must be ≥ 0 (Alg. 4.1)",
                ));
            }
        }
        if self.c_in >= self.c_out {
            return Err(Invalid::new(
                "controller.c_in",
                self.c_in,
                format!("must be < controller.c_out = {} (eq. 4.8)", self.c_out),
            ));
        }
        if self.c_out >= ctx.comm_radius {
            return Err(Invalid::new(
                "controller.c_out",
                self.c_out,
                format!("must be < comm_radius = {} (Sec. 4.2.7.3)", ctx.comm_radius),
            ));
        }
        let rb = self.robot_radius.unwrap_or(self.c_in / 2.0);
        if !(rb.is_finite() && rb > 0.0) {
            return Err(Invalid::new("controller.robot_radius", rb, "must be > 0"));
        }
        Ok(CurveSpec {
            params: CurveParams {
                curve: self.curve,
                comm_radius: ctx.comm_radius,
                c_out: self.c_out,
                c_in: self.c_in,
                gamma: self.gamma,
                delta_b: self.delta_b,
                delta_w: self.delta_w,
                q_col: self.q_col,
                consensus_step: self.consensus_step.0,
                predict_neighbours: self.predict_neighbours,
            },
            robot_radius: rb,
        })
    }
}

impl CurveSpec {
    /// The registry's view of a curve swarm: cross-group pairs within R_com.
    pub fn info(&self) -> KindInfo {
        KindInfo {
            name: CurveController::NAME,
            columns: CurveController::COLUMNS,
            measure: Measure::CrossPairsWithinRange {
                robot_radius: self.robot_radius,
            },
            dims: self.params.curve.dims(),
            needs_topology: true,
            overlay: Overlay::None,
            metric_columns: &[],
            rounds_per_tick: 0,
            needs_connected_groups: false,
        }
    }
}

impl ControllerKind for CurveController {
    const NAME: &'static str = "curve";
    type Spec = CurveSpec;
    fn build(spec: &CurveSpec, ctx: BuildCtx<'_>) -> Self {
        CurveController::new(spec.params, ctx.group.0, ctx.rng)
    }
}
