//! Abstraction-based segregation with null-space collision avoidance (thesis Sec. 3.2,
//! eqs. 3.3–3.50, Algorithm 3.1), in 2D and 3D.
//!
//! Each group j is represented by its abstraction φ_j = (μ_j, σ_j) (3.6): the centroid μ_j
//! (3.3) and the mean squared spread σ_j (3.5), with the disc/ball C_φj = B(μ_j, √(N_j σ_j))
//! (3.7) that contains every member (3.9). The abstraction centres are moved as the agents of
//! an α-lattice (Olfati-Saber's potential, 3.11–3.17, U^μ = F of 3.28) and each spread is
//! driven to σ_des (3.30); the abstraction input ũ_j = (U^μ_j, U^σ_j) is mapped back to the
//! robots through the pseudo-inverse of Dφ_j (3.24, 3.32), so that φ̈_j = ũ_j (3.26).
//! Collisions are avoided in the null space of Dφ_j (3.35–3.47): one QP (3.46) per connected
//! component of the collision graph, solved with clarabel. When no robot of a group is in
//! imminent collision, the velocity dissipation of Algorithm 3.1 (3.48–3.50) removes, in the
//! null space, the velocity of the robots relative to their group's mean.
//!
//! # Readings of the garbled or inconsistent lines
//!
//! * **(3.24), (3.25), (3.32).** With the rows of Dφ_j (3.20) orthogonal (Σ_k (q_k − μ_j) = 0),
//!   Dφ_j Dφ_jᵀ = diag(1/N, 1/N, [1/N,] 4σ_j/N), so det = 4σ_j/N³ in 2D (4σ_j/N⁴ in 3D), not the
//!   printed 2σ_j/N³; and the robot-k row of the pseudo-inverse applied to w = ũ_j − (0, 2σ'_j)
//!   is `w_μ + (q_k − μ_j) w_σ / (2σ_j)`. So (3.32) is read as
//!   `S_k = U^μ_j + (q_k − μ_j)/(2σ_j) · [−2σ'_j − k1 σ̇_j + k2(σ_des − σ_j)]`. The printed
//!   factor 1/σ_j gives σ̈_j = 2U^σ_j − 2σ'_j instead of (3.26); the unit test
//!   `phi_ddot_equals_u_tilde` checks both by finite differences and keeps 1/(2σ_j).
//! * **(3.36)–(3.37).** A pair (k, l) is in imminent collision when ‖q_k − q_l‖ < 2R_b + δ and
//!   (q̇_k − q̇_l)·(q_k − q_l) < 0 (the text's "conditions 3.36 and 3.36" means 3.36 and 3.37).
//!   Discrete time (not in the thesis, whose argument is continuous): (i) the band 2R_b + δ is
//!   widened, pair by pair, by the distance the pair closes in one tick at its present approach
//!   speed, so that a pair cannot jump from outside the band to contact between two ticks
//!   (an 8 × 5 run had a group contracting at 3.8 m/s relative speed, 0.076 m per tick,
//!   across a 0.04 m margin); (ii) a pair in the band that is not approaching still gets a row
//!   in the QP of a robot's component (below): the robot may slow its retreat but not turn
//!   towards the other within the tick. Without (ii), a pair at zero relative speed was turned
//!   into contact by the next input (a 4 × 5 run, 11 collision pair-ticks).
//! * **(3.44)/(3.45).** Robot k must accelerate away from l at least at the Torricelli rate
//!   v₀²/(‖q_k − q_l‖ − 2R_b), v₀ = q̇_kᵀ(q_l − q_k)/‖q_l − q_k‖ (2Δs = ‖q_k − q_l‖ − 2R_b by
//!   3.40). The derivation (3.39)–(3.43) brakes an approach; a robot already moving away
//!   (v₀ < 0) needs no braking, so v₀ is read as max(v₀, 0) (otherwise a receding robot would
//!   be pushed further away for nothing): a robot with v₀ ≤ 0 gets the row u_k·n ≥ v₀/dt, i.e.
//!   its velocity towards l stays ≤ 0 after the tick. The constraint is on the whole input
//!   u_k = S_k + (N û)_k (3.34), with N = I − Dφᵀ(DφDφᵀ)⁻¹Dφ (3.35). Safeguard (not in the
//!   thesis): the braking term is min(v₀²/gap, v₀/dt), i.e. never more than stopping the
//!   approach within one tick, and for a gap at or below 1 % of 2R_b + δ (bodies in contact)
//!   just v₀/dt. The former floor (gap at 1 % of the band) asked for v₀²/0.0008 m/s² on
//!   pairs that start inside 2R_b: in a 12 × 5 run those inputs pumped the group's internal
//!   velocity (σ'_j 0.06 → 12 in 20 ticks, QP inputs 2.6e4 m/s²), and then the σ-term of
//!   (3.32) oscillated without bound (test `twelve_groups_starting_in_contact_do_not_diverge`).
//! * **(3.46)/(3.47).** min Σ_{s∈Ω_p} ‖û_s − û⁰_s‖² over the groups of one connected component
//!   of the collision graph (nodes: groups; edges: imminent pairs, intra-group pairs included,
//!   i = j), with one row per robot of the component and pair in the band. The thesis's û⁰ = 0
//!   leaves the velocities of a group in the QP undamped; with the default dissipation
//!   ([`Dissipation::Predicted`]) û⁰ is the group's dissipating input of Algorithm 3.1, so the QP
//!   keeps as much of the dissipation as the constraints allow (with no binding row it *is*
//!   Algorithm 3.1). Without it, a group held in the QP for a few ticks by one blocked robot
//!   gathered internal velocity (σ'_j 0.01 → 1 m²/s² in 5 ticks), the −2σ'_j term of (3.32)
//!   then contracted it at 2–4 m/s and its members collided (8 × 5, 39 collision pair-ticks).
//!   [`Dissipation::Literal`] keeps û⁰ = 0.
//!   Every robot of the component builds the same problem from the same data in the same order
//!   (groups ascending, robots by id, pairs by (k, l)) and takes its own rows of N û. When the
//!   hard QP fails (infeasible or not solved), a soft version with slack ξ ≥ 0 and the exact
//!   penalty W Σ ξ ([`AbstractionParams::slack_penalty`]) is solved; each fallback is counted.
//! * **Algorithm 3.1, (3.48)–(3.50).** The future velocity is f_q̇ = q̇ + dt(S + N û) (one step
//!   of the engine's semi-implicit Euler); the unconstrained minimiser of ‖f_q̇ − 1⊗μ̇‖² in the
//!   null space is N û* = −N w / dt, w = q̇ + dt S (N annihilates 1⊗μ̇, so it does not matter
//!   whether μ̇ is the present or the future mean velocity). This is a one-step (dead-beat)
//!   dissipation; [`AbstractionParams::dissipation_gain`] scales it (1 = the thesis).
//!   The literal rule (dissipate every group with no robot in imminent collision) can push two
//!   robots that were not yet imminent into each other within the step. The default
//!   ([`Dissipation::Predicted`]) re-checks (3.36)/(3.37) with the predicted velocities f_q̇ and
//!   sends the newly imminent pairs (and their groups) to the QP instead, until no new pair
//!   appears; for a pair with one robot already in the QP, the other robot must not approach
//!   on its own either (the QP robot's input is not known at that point).
//! * **(3.10).** Read pairwise: every two discs disjoint ([`disc_intersection`]).
//!
//! # Information and timing
//!
//! Every robot broadcasts `(tick, group, q, v, u)` on [`Channel::Group`] and
//! [`Channel::Global`] each tick. At tick k a robot holds, for every robot j (itself included),
//! j's latest broadcast, and advances it to tick k with the engine's integrator
//! ([`swarmseg_core::dynamics::Integrator::step`], same `dt`, `substeps`, `max_speed`) under
//! the broadcast u_j (held for further ticks if a message is older). A robot uses for itself
//! its own last broadcast advanced the same way, not its measurement: so all robots work on
//! bit-identical data and solve bit-identical QPs. In the fault-free case this prediction of
//! tick k from the tick-(k−1) broadcast is exact. Messages older than
//! [`AbstractionParams::max_message_age`] ticks are dropped (the robot is taken as gone). At
//! its first tick a robot has no data: it broadcasts and commands zero.
//!
//! Each robot evaluates every group's abstraction (O(N)) and the imminent pairs (O(N²)); it
//! solves only the QP of its own component. [`AbstractionController::neighbour_groups`] is
//! |B_i| of Fig. 5.3: the groups whose centre lies within r of its own group's centre.
//!
//! # Gains
//!
//! σ_j obeys σ̈ = −k1 σ̇ + k2(σ_des − σ) (3.30); its poles are the roots of s² + k1 s + k2.
//! * Sec. 5.1.1's k1 = 25, k2 = 0.05: poles ≈ −25 and ≈ −k2/k1 = −0.002, a 500 s time constant.
//!   The centres reach the lattice, but after 400 s (20,000 ticks) σ is still 2.2–6.2 σ_des
//!   and the discs intersect (`measure_gain_sets`, 4×5 seeds 0, 1 and 8×5 seed 0).
//! * Sec. 5.1.2's k1 = 3, k2 = 5: ζ ≈ 0.67, σ overshoots to 0.10–0.18 σ_des, where Dφ_j Dφ_jᵀ
//!   is nearly singular: robots of one group crowd and touch (closest 0.003–0.010 for
//!   2R_b = 0.04), QPs fall back, and in 2 of 3 runs the accelerations grow without bound
//!   (thousands of non-finite steps replaced by the safe −v, then a NaN state in the driver).
//! * Default k1 = 3, k2 = 1: ζ = 1.5 (poles −0.38, −2.62), no overshoot (smallest σ/σ_des
//!   seen 1.0005).
//!
//! # Measured
//!
//! `cargo test --release -p swarmseg-control measure_ -- --ignored --nocapture` (driver of the
//! tests: all-to-all, one-tick delay, engine integrator, dt = 0.02 s; d = 1, R_b = 0.02,
//! δ = 0.04; robots uniform in a box of side 2 (4 groups; 3D: cube of side 2), 3 (8 groups) or
//! 3.5 (12 groups), group = id mod M, redrawn closer than 3R_b; 5 robots per group):
//! * 4×5 2D, 20 seeds, ε = 0.5: [`Dissipation::Predicted`] 0/20 runs with two robots closer
//!   than 2R_b (closest 0.0422), 20/20 segregated (ticks 570–680), 0 QP fallbacks;
//!   [`Dissipation::Literal`] 11/20 runs with a collision (closest 0.0207); no dissipation
//!   0/20 (closest 0.0404). With ε = 0.1: 0/20, 7/20, 2/20.
//! * `swarmseg batch fig-5-1` (docs/results.md): 50 runs, no collision; 8×5 and 12×5 9/10
//!   segregated at 1,200 ticks (2/10 for 12×5 with ε = 0.1). Earlier figures of this list
//!   (3D 5×5 5/5 at ticks 700–740, 8×5 4/5) were measured before the discrete-time rows and
//!   ε = 0.5. After segregation the centres sit at d from their nearest neighbours to 1e-8.

//! # What does not work
//!
//! * Two groups can end on one lattice site: with ε = 0.1, 8×5 seed 2 (groups 0 and 2, 1 and
//!   4) and 12×5 seed 0 stay with two centres 1e-15 apart. Near zero distance a pair repels at
//!   |γ_α(0)| ≈ 4.39 per unit offset while each bond to a surrounding site restores at
//!   ≈ 7.03 (d = 1, r = 1.4 d, ε = 0.1, h = 0.3, c = 10), so with enough bonds the shared site
//!   is a stable minimum of V(μ) (test `two_groups_sharing_a_lattice_site_can_be_a_stable_
//!   minimum`, which holds for ε = 0.5 too; the default ε makes such ends rarer, not
//!   impossible). This contradicts Lemma 1 as quoted; Theorem 1 (ii) excludes only maxima and
//!   saddles.
//! * Two groups alone (the perturbed hexagon) do not settle at d: from coincident centres the
//!   repulsion releases ψ_α(0) ≈ 1.12, the well inside the cut-off is only ψ_α(r_α) ≈ 0.16
//!   deep, and nothing damps μ̇ beyond r, so they drift apart for good (still segregated).
//! * Nothing bounds the accelerations: the QP's Torricelli rows and the dead-beat dissipation
//!   can ask for large inputs, and σ near 0 makes (3.32) blow up (see k1 = 3, k2 = 5).

mod geometry;
mod qp;

pub use geometry::{
    DiscIntersection, GroupState, Lattice, abstractions, ball_intersection_volume, bump,
    disc_intersection, disc_intersection_area, disc_intersection_pairs, gamma_alpha, sigma_norm,
};
pub use qp::QpOutcome;

use crate::contract::{Action, Channel, Controller, Observation, StepCtx};
pub(crate) use geometry::{GroupAccumulator, flatten};
use serde::{Deserialize, Serialize};
use swarmseg_core::dynamics::{BodyState, Integrator};
use swarmseg_core::{GroupId, RobotId, Vec3};

/// How the desired spread σ_j^des of (3.29)/(3.30) is chosen.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub enum SigmaDes {
    /// The same σ_des for every group.
    Fixed(f64),
    /// σ_j^des = fraction · d²/(4 N_j), N_j the group's current size (Sec. 5.1.1: 0.9).
    Fraction(f64),
}

/// Which velocity dissipation (Sec. 3.2.2) runs.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Dissipation {
    /// Algorithm 3.1 on every group without an imminent pair, then (3.36)/(3.37) re-checked on
    /// the predicted velocities; newly imminent pairs go to the QP, whose reference input is
    /// the groups' dissipating input (default).
    Predicted,
    /// Algorithm 3.1 on every group without an imminent pair, and the QP (3.46) as printed
    /// (reference input zero), as the thesis words it.
    Literal,
    /// No dissipation.
    Off,
}

/// Parameters of the abstraction controller (names as in thesis Secs. 3.1.3, 3.2, 5.1.1).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AbstractionParams {
    /// 2 or 3.
    pub dims: u8,
    /// d: lattice distance between abstraction centres (3.18).
    pub d: f64,
    /// r: potential cut-off, d < r (< √3 d for Lemma 1); Sec. 5.1.1: 1.4 d.
    pub r: f64,
    /// h ∈ (0, 1) of the bump function (3.15); Sec. 5.1.1: 0.3.
    pub h: f64,
    /// c: gain of the potential (3.14); Sec. 5.1.1: 10.
    pub c: f64,
    /// ε of the σ-norm (3.11) (not given in the thesis; 0.5 as in the author's Robotarium
    /// script; Olfati-Saber 2006 uses 0.1).
    pub epsilon: f64,
    /// σ_j^des (3.29).
    pub sigma_des: SigmaDes,
    /// k1 (on σ̇) and k2 (on σ_des − σ) of (3.30).
    pub k1: f64,
    pub k2: f64,
    /// R_b: robot radius (3.36, 3.40).
    pub robot_radius: f64,
    /// δ: safety margin of (3.36).
    pub delta: f64,
    pub dissipation: Dissipation,
    /// Fraction of the one-step dissipation (3.50) applied per tick; 1 = the thesis.
    pub dissipation_gain: f64,
    /// W of the soft-constraint fallback QP.
    pub slack_penalty: f64,
    /// Broadcasts older than this many ticks are dropped.
    pub max_message_age: u32,
    /// The engine's integrator sub-steps and speed limit, to predict broadcasts exactly
    /// (set them from the engine's `Integrator`; defaults 1 and none).
    pub substeps: u32,
    pub max_speed: Option<f64>,
}

impl AbstractionParams {
    /// Sec. 5.1.1's potential (r = 1.4d, h = 0.3, c = 10, σ_des = 0.9 d²/(4N_j)), ε = 0.1,
    /// δ = 2R_b, and the default gains k1 = 3, k2 = 1 (see [`AbstractionFile`]).
    pub fn new(dims: u8, d: f64, robot_radius: f64) -> Self {
        Self {
            dims,
            d,
            r: 1.4 * d,
            h: 0.3,
            c: 10.0,
            epsilon: 0.5,
            sigma_des: SigmaDes::Fraction(0.9),
            k1: 3.0,
            k2: 1.0,
            robot_radius,
            delta: 2.0 * robot_radius,
            dissipation: Dissipation::Predicted,
            dissipation_gain: 1.0,
            slack_penalty: 1e6,
            max_message_age: 3,
            substeps: 1,
            max_speed: None,
        }
    }

    /// σ_j^des for a group of `n` robots.
    pub fn sigma_des_for(&self, n: u32) -> f64 {
        match self.sigma_des {
            SigmaDes::Fixed(s) => s,
            SigmaDes::Fraction(f) => f * self.d * self.d / (4.0 * f64::from(n.max(1))),
        }
    }

    pub fn lattice(&self) -> Lattice {
        Lattice::new(self.d, self.r, self.h, self.c, self.epsilon)
    }

    /// Take `substeps` and `max_speed` from the engine's integrator.
    pub fn with_integrator(mut self, integ: &Integrator) -> Self {
        self.substeps = integ.substeps;
        self.max_speed = integ.max_speed;
        self
    }
}

/// σ_j − σ_j^des for every group with an alive robot, by group id (per-tick metric; the
/// controller's `sigma_error` column is the same quantity as its robot sees it).
pub fn sigma_errors(
    positions: &[Vec3],
    groups: &[GroupId],
    alive: &[bool],
    params: &AbstractionParams,
) -> Vec<Option<f64>> {
    abstractions(positions, groups, alive, params.dims)
        .into_iter()
        .map(|g| g.map(|g| g.sigma - params.sigma_des_for(g.count)))
        .collect()
}

/// What an abstraction robot broadcasts each tick.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct AbstractionMsg {
    /// Tick at which q and v were measured and u applied.
    pub tick: u64,
    pub group: u16,
    pub q: [f64; 3],
    pub v: [f64; 3],
    pub u: [f64; 3],
}

impl AbstractionMsg {
    fn is_finite(&self) -> bool {
        self.q
            .iter()
            .chain(&self.v)
            .chain(&self.u)
            .all(|x| x.is_finite())
    }
}

/// Counters a controller accumulates (the engine may read them at the end of a run).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct AbstractionStats {
    /// QPs (3.46) this robot solved.
    pub qp_solves: u64,
    /// Of those, solved only in the soft-constraint version.
    pub qp_soft: u64,
    /// Of those, where the soft version failed too (null-space input zero).
    pub qp_failed: u64,
    /// Ticks where a non-finite acceleration was replaced by the safe one (−v).
    pub nonfinite: u64,
    /// Non-finite broadcasts ignored.
    pub bad_messages: u64,
    /// Ticks with at least one imminent pair involving this robot.
    pub imminent_ticks: u64,
    /// Pairs the predicted re-check of [`Dissipation::Predicted`] made imminent (whole swarm,
    /// as this robot sees it).
    pub predicted_pairs: u64,
}

impl AbstractionStats {
    /// QP fallbacks (soft or failed), the `qp_fallbacks` column.
    pub fn fallbacks(&self) -> u64 {
        self.qp_soft + self.qp_failed
    }
}

/// A pair of robots within 2R_b + δ (3.36), `imminent` once (3.37) holds.
#[derive(Clone, Copy, Debug)]
struct Close {
    a: u32,
    b: u32,
    imminent: bool,
}

/// One robot's abstraction controller: its identity, its record of the others' broadcasts and
/// the buffers of one tick (allocated in [`AbstractionController::new`], grown only if the
/// swarm turns out larger than announced).
#[derive(Clone, Debug)]
pub struct AbstractionController {
    pub params: AbstractionParams,
    lattice: Lattice,
    robot: RobotId,
    group: u16,
    last_sent: Option<AbstractionMsg>,
    /// Latest broadcast of each robot, by robot id.
    table: Vec<Option<AbstractionMsg>>,
    // --- per-tick buffers, by robot id ---
    q: Vec<Vec3>,
    v: Vec<Vec3>,
    g: Vec<u16>,
    present: Vec<bool>,
    s: Vec<Vec3>,
    diss: Vec<Vec3>,
    var_of: Vec<u32>,
    /// Present robots sorted by (group, id); group g's are `by_group[start[g]..start[g + 1]]`.
    by_group: Vec<u32>,
    // --- per group, by group id ---
    start: Vec<u32>,
    cursor: Vec<u32>,
    acc: Vec<GroupAccumulator>,
    /// F_j (3.16) and |B_j|.
    force: Vec<Vec3>,
    nbrs: Vec<u32>,
    /// w_σ/(2σ_j) of (3.32), 0 when σ_j is degenerate.
    coef: Vec<f64>,
    /// E_j = Σ ‖q_k − μ_j‖² = N_j σ_j, and whether it is large enough to project on.
    energy: Vec<f64>,
    in_qp: Vec<bool>,
    uf: Vec<u16>,
    // --- pairs and QP ---
    close: Vec<Close>,
    component: Vec<u16>,
    rows: qp::Rows,
    /// The QP's reference input (the dissipating input of the component's robots, or zero).
    x0: Vec<f64>,
    x: Vec<f64>,
    last_qp_tick: Option<u64>,
    stats: AbstractionStats,
    n_nbrs: u32,
    imminent_now: u32,
    sigma_err: f64,
}

impl AbstractionController {
    /// A robot `robot` of `group` in a swarm whose groups have `group_sizes` robots.
    pub fn new(
        params: AbstractionParams,
        robot: RobotId,
        group: GroupId,
        group_sizes: &[u32],
    ) -> Self {
        let n = (group_sizes.iter().map(|&s| s as usize).sum::<usize>()).max(robot.index() + 1);
        let m = group_sizes.len().max(group.index() + 1);
        let mut c = Self {
            params,
            lattice: params.lattice(),
            robot,
            group: group.0,
            last_sent: None,
            table: Vec::new(),
            q: Vec::new(),
            v: Vec::new(),
            g: Vec::new(),
            present: Vec::new(),
            s: Vec::new(),
            diss: Vec::new(),
            var_of: Vec::new(),
            by_group: Vec::with_capacity(n),
            start: Vec::new(),
            cursor: Vec::new(),
            acc: Vec::new(),
            force: Vec::new(),
            nbrs: Vec::new(),
            coef: Vec::new(),
            energy: Vec::new(),
            in_qp: Vec::new(),
            uf: Vec::new(),
            close: Vec::with_capacity(4 * n),
            component: Vec::with_capacity(m),
            rows: qp::Rows::default(),
            x0: Vec::new(),
            x: Vec::new(),
            last_qp_tick: None,
            stats: AbstractionStats::default(),
            n_nbrs: 0,
            imminent_now: 0,
            sigma_err: 0.0,
        };
        c.grow_robots(n);
        c.grow_groups(m);
        c
    }

    fn grow_robots(&mut self, n: usize) {
        if self.table.len() < n {
            self.table.resize(n, None);
            self.q.resize(n, Vec3::zeros());
            self.v.resize(n, Vec3::zeros());
            self.g.resize(n, 0);
            self.present.resize(n, false);
            self.s.resize(n, Vec3::zeros());
            self.diss.resize(n, Vec3::zeros());
            self.var_of.resize(n, u32::MAX);
        }
    }

    fn grow_groups(&mut self, m: usize) {
        if self.acc.len() < m {
            self.start.resize(m + 1, 0);
            self.cursor.resize(m, 0);
            self.acc.resize(m, GroupAccumulator::default());
            self.force.resize(m, Vec3::zeros());
            self.nbrs.resize(m, 0);
            self.coef.resize(m, 0.0);
            self.energy.resize(m, 0.0);
            self.in_qp.resize(m, false);
            self.uf.resize(m, 0);
        }
    }

    pub fn stats(&self) -> AbstractionStats {
        self.stats
    }

    /// |B_i| of the last tick: neighbouring abstractions of the robot's group (Fig. 5.3).
    pub fn neighbour_groups(&self) -> u32 {
        self.n_nbrs
    }

    /// The full solution x = (û_s)_{s∈Ω_p} of the last QP this robot solved, with the tick and
    /// the component's groups (ascending); every robot of the component has the same one.
    pub fn last_qp(&self) -> Option<(u64, &[u16], &[f64])> {
        self.last_qp_tick
            .map(|t| (t, self.component.as_slice(), self.x.as_slice()))
    }

    /// The abstraction of group `g` as this robot computed it at its last tick.
    pub fn group_state(&self, g: u16) -> Option<GroupState> {
        self.acc
            .get(g as usize)
            .filter(|a| a.count > 0)
            .map(|a| a.state)
    }

    fn integrator(&self, dt: f64) -> Integrator {
        Integrator {
            dt,
            substeps: self.params.substeps.max(1),
            max_speed: self.params.max_speed,
        }
    }

    /// Load every robot's state at tick `tick` from the record (broadcasts advanced with the
    /// engine's integrator), and group them.
    fn predict(&mut self, tick: u64, dt: f64) {
        let integ = self.integrator(dt);
        let dims = self.params.dims;
        let mut max_group = 0usize;
        for j in 0..self.table.len() {
            self.present[j] = false;
            let Some(m) = self.table[j] else { continue };
            let age = tick.saturating_sub(m.tick);
            if age == 0 || age > u64::from(self.params.max_message_age) {
                if age > u64::from(self.params.max_message_age) {
                    self.table[j] = None;
                }
                continue;
            }
            let mut st = BodyState {
                position: Vec3::from(m.q),
                velocity: Vec3::from(m.v),
            };
            let u = flatten(Vec3::from(m.u), dims);
            for _ in 0..age {
                integ.step(&mut st, &u);
            }
            self.q[j] = flatten(st.position, dims);
            self.v[j] = flatten(st.velocity, dims);
            self.g[j] = m.group;
            self.present[j] = true;
            max_group = max_group.max(m.group as usize + 1);
        }
        self.grow_groups(max_group);
        // counting sort of the present robots by group (ids ascending within a group)
        let m = self.acc.len();
        for s in &mut self.start {
            *s = 0;
        }
        for j in 0..self.table.len() {
            if self.present[j] {
                self.start[self.g[j] as usize + 1] += 1;
            }
        }
        for k in 0..m {
            self.start[k + 1] += self.start[k];
        }
        let total = self.start[m] as usize;
        self.by_group.clear();
        self.by_group.resize(total, 0);
        self.cursor[..m].copy_from_slice(&self.start[..m]);
        for j in 0..self.table.len() {
            if self.present[j] {
                let g = self.g[j] as usize;
                self.by_group[self.cursor[g] as usize] = j as u32;
                self.cursor[g] += 1;
            }
        }
    }

    fn members(&self, g: usize) -> std::ops::Range<usize> {
        self.start[g] as usize..self.start[g + 1] as usize
    }

    /// Abstractions (3.3)–(3.5), (3.22), (3.31); inputs ũ_j (3.16, 3.28, 3.30); and the
    /// segregation inputs S_k (3.32, read with 1/(2σ_j)) of every present robot.
    fn segregation(&mut self) {
        let p = self.params;
        let m = self.acc.len();
        for g in 0..m {
            let mut a = GroupAccumulator::default();
            for &j in &self.by_group[self.members(g)] {
                a.add_first(self.q[j as usize], self.v[j as usize]);
            }
            a.finish_first();
            for &j in &self.by_group[self.members(g)] {
                a.add_second(self.q[j as usize], self.v[j as usize]);
            }
            a.finish_second();
            self.acc[g] = a;
        }
        // floor under which σ_j is taken as degenerate (all members at one point)
        let floor = 1e-12 * p.d * p.d;
        for g in 0..m {
            self.force[g] = Vec3::zeros();
            self.nbrs[g] = 0;
            self.coef[g] = 0.0;
            self.energy[g] = 0.0;
            let a = self.acc[g];
            if a.count == 0 {
                continue;
            }
            let st = a.state;
            // U^μ_j = F_j (3.28), F_j of (3.16) over B_j
            for h in 0..m {
                if h == g || self.acc[h].count == 0 {
                    continue;
                }
                let o = self.acc[h].state;
                if let Some(f) = self
                    .lattice
                    .pair_force(&st.mu, &st.mu_dot, &o.mu, &o.mu_dot)
                {
                    self.force[g] += f;
                    self.nbrs[g] += 1;
                }
            }
            // U^σ_j (3.30) with constant σ_des: −k1 σ̇ + k2(σ_des − σ)
            let sdes = p.sigma_des_for(a.count);
            let u_sigma = -p.k1 * st.sigma_dot + p.k2 * (sdes - st.sigma);
            let e = f64::from(a.count) * st.sigma;
            if a.count >= 2 && e > floor {
                self.energy[g] = e;
                // (3.24)/(3.32): (q_k − μ)/(2σ) · (−2σ' + U^σ)
                self.coef[g] = (-2.0 * st.sigma_prime + u_sigma) / (2.0 * st.sigma);
            }
        }
        for g in 0..m {
            let (mu, f, k) = (self.acc[g].state.mu, self.force[g], self.coef[g]);
            for idx in self.members(g) {
                let j = self.by_group[idx] as usize;
                self.s[j] = f + (self.q[j] - mu) * k;
            }
        }
    }

    /// Pairs within 2R_b + δ (3.36), the band widened by the distance the pair closes in one
    /// tick at its present approach speed (so that a pair cannot cross the band between two
    /// ticks, module docs), flagged imminent when (3.37) holds on the present velocities,
    /// sorted by (a, b). Only groups whose discs (3.7) come within the widest band of each
    /// other are searched: by (3.9) every member lies inside its group's disc.
    fn find_pairs(&mut self, dt: f64) {
        let p = self.params;
        let band = 2.0 * p.robot_radius + p.delta;
        self.close.clear();
        if band <= 0.0 {
            return;
        }
        let m = self.acc.len();
        let mut vmax: f64 = 0.0;
        for g in 0..m {
            for ia in self.members(g) {
                vmax = vmax.max(self.v[self.by_group[ia] as usize].norm());
            }
        }
        let widest = band + 2.0 * dt * vmax;
        let widest2 = widest * widest;
        for g in 0..m {
            if self.acc[g].count == 0 {
                continue;
            }
            let (mu_g, r_g) = (self.acc[g].state.mu, self.acc[g].state.radius());
            for h in g..m {
                if self.acc[h].count == 0 {
                    continue;
                }
                let (mu_h, r_h) = (self.acc[h].state.mu, self.acc[h].state.radius());
                // a small relative slack keeps rounding in the radius from losing a pair
                if h != g && (mu_g - mu_h).norm() > (r_g + r_h + widest) * (1.0 + 1e-9) {
                    continue;
                }
                for ia in self.members(g) {
                    let a = self.by_group[ia] as usize;
                    let jb = if h == g {
                        ia + 1
                    } else {
                        self.start[h] as usize
                    };
                    for ib in jb..self.start[h + 1] as usize {
                        let b = self.by_group[ib] as usize;
                        let dq = self.q[a] - self.q[b];
                        let d2 = dq.norm_squared();
                        if d2 >= widest2 {
                            continue;
                        }
                        let rel = (self.v[a] - self.v[b]).dot(&dq);
                        let reach = if rel < 0.0 && d2 > 0.0 {
                            band - dt * rel / d2.sqrt()
                        } else {
                            band
                        };
                        if d2 < reach * reach {
                            let imminent = rel < 0.0; // (3.37)
                            let (a, b) = (a.min(b) as u32, a.max(b) as u32);
                            self.close.push(Close { a, b, imminent });
                        }
                    }
                }
            }
        }
        self.close.sort_unstable_by_key(|c| (c.a, c.b));
    }

    /// N û* of (3.50) for group g: −gain · N(q̇ + dt S)/dt (zero without a null space).
    fn dissipate(&mut self, g: usize, dt: f64) {
        let gain = self.params.dissipation_gain;
        let range = self.members(g);
        let e_g = self.energy[g];
        let mu = self.acc[g].state.mu;
        if self.acc[g].count < 2 || gain == 0.0 {
            for idx in range {
                self.diss[self.by_group[idx] as usize] = Vec3::zeros();
            }
            return;
        }
        let mut sum_w = Vec3::zeros();
        for idx in range.clone() {
            let j = self.by_group[idx] as usize;
            sum_w += self.v[j] + self.s[j] * dt;
        }
        let mean_w = sum_w / f64::from(self.acc[g].count);
        let mut ew = 0.0;
        if e_g > 0.0 {
            for idx in range.clone() {
                let j = self.by_group[idx] as usize;
                ew += (self.q[j] - mu).dot(&(self.v[j] + self.s[j] * dt - mean_w));
            }
        }
        let beta = if e_g > 0.0 { ew / e_g } else { 0.0 };
        for idx in range {
            let j = self.by_group[idx] as usize;
            let w = self.v[j] + self.s[j] * dt - mean_w;
            let pw = w - (self.q[j] - mu) * beta;
            self.diss[j] = pw * (-gain / dt);
        }
    }

    /// Velocity dissipation of every group outside the QP, and (for
    /// [`Dissipation::Predicted`]) the re-check of (3.36)/(3.37) on the predicted velocities.
    /// Returns the number of pairs the re-check made imminent.
    fn dissipation(&mut self, dt: f64) -> u64 {
        let m = self.acc.len();
        for g in 0..m {
            self.in_qp[g] = false;
        }
        for c in &self.close {
            if c.imminent {
                self.in_qp[self.g[c.a as usize] as usize] = true;
                self.in_qp[self.g[c.b as usize] as usize] = true;
            }
        }
        let mode = self.params.dissipation;
        for g in 0..m {
            // the default keeps the dissipating input of a group in the QP as the QP's
            // reference (module docs); the literal rule has none there
            if mode == Dissipation::Off || (self.in_qp[g] && mode == Dissipation::Literal) {
                for idx in self.members(g) {
                    self.diss[self.by_group[idx] as usize] = Vec3::zeros();
                }
            } else {
                self.dissipate(g, dt);
            }
        }
        if mode != Dissipation::Predicted {
            return 0;
        }
        let mut added = 0;
        for _ in 0..=m {
            let mut new = false;
            for k in 0..self.close.len() {
                let c = self.close[k];
                let (a, b) = (c.a as usize, c.b as usize);
                let (ga, gb) = (self.g[a] as usize, self.g[b] as usize);
                if c.imminent || (self.in_qp[ga] && self.in_qp[gb]) {
                    continue;
                }
                // Algorithm 3.1: f_q̇ = q̇ + dt(S + N û*)
                let fa = self.v[a] + (self.s[a] + self.diss[a]) * dt;
                let fb = self.v[b] + (self.s[b] + self.diss[b]) * dt;
                let dq = self.q[a] - self.q[b];
                // a robot in the QP has its own row against the other (it does not turn
                // towards it), but its QP input is not known here: the other robot must not
                // approach on its own either
                let approaches = (fa - fb).dot(&dq) < 0.0
                    || (self.in_qp[ga] && fb.dot(&dq) > 0.0)
                    || (self.in_qp[gb] && fa.dot(&dq) < 0.0);
                if approaches {
                    self.close[k].imminent = true;
                    added += 1;
                    new = true;
                    self.in_qp[ga] = true;
                    self.in_qp[gb] = true;
                }
            }
            if !new {
                break;
            }
        }
        added
    }

    fn find(&mut self, mut g: u16) -> u16 {
        while self.uf[g as usize] != g {
            let up = self.uf[self.uf[g as usize] as usize];
            self.uf[g as usize] = up;
            g = up;
        }
        g
    }

    /// The component Ω_p of `group` in the collision graph (groups ascending) into
    /// `self.component`.
    fn component_of(&mut self, group: u16) {
        let m = self.acc.len();
        for g in 0..m {
            self.uf[g] = g as u16;
        }
        for k in 0..self.close.len() {
            let c = self.close[k];
            if !c.imminent {
                continue;
            }
            let ra = self.find(self.g[c.a as usize]);
            let rb = self.find(self.g[c.b as usize]);
            if ra != rb {
                let (lo, hi) = (ra.min(rb), ra.max(rb));
                self.uf[hi as usize] = lo;
            }
        }
        let root = self.find(group);
        self.component.clear();
        for g in 0..m as u16 {
            if self.in_qp[g as usize] && self.find(g) == root {
                self.component.push(g);
            }
        }
    }

    /// One Torricelli row (3.44) for robot k braking against robot l:
    /// (S_k + (N û)_k)·n ≥ max(v₀, 0)²/gap, n = (q_k − q_l)/‖q_k − q_l‖.
    fn push_row(&mut self, k: usize, l: usize, dt: f64) {
        let p = self.params;
        let dims = p.dims as usize;
        let dq = self.q[k] - self.q[l];
        let dist = dq.norm();
        let n = if dist > 0.0 {
            dq / dist
        } else {
            Vec3::new(1.0, 0.0, 0.0) // coincident: any direction, the same for everyone
        };
        let v0 = -self.v[k].dot(&n); // (3.42): speed of k towards l
        let band = 2.0 * p.robot_radius + p.delta;
        let gap = dist - 2.0 * p.robot_radius; // 2Δs of (3.40)
        // (3.44): v₀²/2Δs for a robot approaching l; safeguards (module docs): never more
        // than stopping the approach within one tick (v₀/dt), and for bodies already in
        // contact (gap ≤ 1 % of the band) only that, so that a floored gap cannot ask for
        // v₀²/(0.01 band). A robot not approaching (v₀ ≤ 0) gets v₀/dt ≤ 0: it may slow its
        // retreat but not turn towards l within the tick (the discrete-time reading of
        // (3.37), module docs).
        let brake = if v0 > 0.0 && gap > 0.01 * band {
            (v0 * v0 / gap).min(v0 / dt)
        } else {
            v0 / dt
        };
        let rhs = brake - self.s[k].dot(&n);
        let g = self.g[k] as usize;
        let count = f64::from(self.acc[g].count);
        let e_g = self.energy[g];
        let mu = self.acc[g].state.mu;
        let ek_n = (self.q[k] - mu).dot(&n);
        let range = self.members(g);
        let row = self.rows.push(rhs);
        // (N û)_k·n = n·û_k − n·mean(û_s) − (e_k·n)(Σ_l e_l·û_l)/E_s  (3.35)
        for idx in range {
            let l2 = self.by_group[idx] as usize;
            let off = self.var_of[l2] as usize;
            let el = self.q[l2] - mu;
            for a in 0..dims {
                let mut c = -n[a] / count;
                if e_g > 0.0 {
                    c -= ek_n * el[a] / e_g;
                }
                if l2 == k {
                    c += n[a];
                }
                row[off + a] = c;
            }
        }
    }

    /// Build and solve the QP (3.46) of `self.component`; returns this robot's (N û)_i.
    fn solve_component(&mut self, me: usize, tick: u64, dt: f64) -> Vec3 {
        let dims = self.params.dims as usize;
        let mut nvar = 0u32;
        for ci in 0..self.component.len() {
            let g = self.component[ci] as usize;
            for idx in self.members(g) {
                let j = self.by_group[idx] as usize;
                self.var_of[j] = nvar;
                nvar += dims as u32;
            }
        }
        self.rows.reset(nvar as usize);
        // every pair within the band (3.36) with a robot in the component, imminent or not:
        // each robot of the component gets its own row against the other (module docs)
        for k in 0..self.close.len() {
            let c = self.close[k];
            let (a, b) = (c.a as usize, c.b as usize);
            if self.component.contains(&self.g[a]) {
                self.push_row(a, b, dt); // (3.44)
            }
            if self.component.contains(&self.g[b]) {
                self.push_row(b, a, dt); // (3.45)
            }
        }
        // the reference: each robot's dissipating input (zero where none is computed)
        self.x0.clear();
        self.x0.resize(nvar as usize, 0.0);
        for ci in 0..self.component.len() {
            let g = self.component[ci] as usize;
            for idx in self.members(g) {
                let j = self.by_group[idx] as usize;
                let off = self.var_of[j] as usize;
                for a in 0..dims {
                    self.x0[off + a] = self.diss[j][a];
                }
            }
        }
        let outcome = qp::solve(&self.rows, &self.x0, self.params.slack_penalty, &mut self.x);
        self.stats.qp_solves += 1;
        match outcome {
            QpOutcome::Hard => {}
            QpOutcome::Soft => self.stats.qp_soft += 1,
            QpOutcome::Failed => self.stats.qp_failed += 1,
        }
        self.last_qp_tick = Some(tick);
        // (N_s û_s)_me
        let g = self.g[me] as usize;
        let count = self.acc[g].count;
        let e_g = self.energy[g];
        let mu = self.acc[g].state.mu;
        let u_of = |x: &[f64], j: usize, var_of: &[u32]| -> Vec3 {
            let off = var_of[j] as usize;
            let mut u = Vec3::zeros();
            for a in 0..dims {
                u[a] = x[off + a];
            }
            u
        };
        let mut mean = Vec3::zeros();
        let mut eu = 0.0;
        for idx in self.members(g) {
            let j = self.by_group[idx] as usize;
            let u = u_of(&self.x, j, &self.var_of);
            mean += u;
            eu += (self.q[j] - mu).dot(&u);
        }
        mean /= f64::from(count.max(1));
        let mut out = u_of(&self.x, me, &self.var_of) - mean;
        if e_g > 0.0 {
            out -= (self.q[me] - mu) * (eu / e_g);
        }
        for ci in 0..self.component.len() {
            let g = self.component[ci] as usize;
            for idx in self.members(g) {
                let j = self.by_group[idx] as usize;
                self.var_of[j] = u32::MAX;
            }
        }
        out
    }

    /// The acceleration of this robot at tick `tick` (after its record holds every broadcast).
    fn control(&mut self, tick: u64, dt: f64) -> Vec3 {
        let me = self.robot.index();
        self.predict(tick, dt);
        if !self.present[me] {
            return Vec3::zeros();
        }
        self.segregation();
        self.find_pairs(dt);
        let added = self.dissipation(dt);
        let my_group = self.g[me];
        let gi = my_group as usize;
        self.n_nbrs = self.nbrs[gi];
        self.sigma_err = self.acc[gi].state.sigma - self.params.sigma_des_for(self.acc[gi].count);
        self.imminent_now = self
            .close
            .iter()
            .filter(|c| c.imminent && (c.a as usize == me || c.b as usize == me))
            .count() as u32;
        if self.imminent_now > 0 {
            self.stats.imminent_ticks += 1;
        }
        self.stats.predicted_pairs += added;
        if self.in_qp[gi] {
            self.component_of(my_group);
            let nu = self.solve_component(me, tick, dt);
            self.s[me] + nu // (3.34)/(3.38)
        } else {
            self.s[me] + self.diss[me]
        }
    }
}

impl Controller for AbstractionController {
    type Msg = AbstractionMsg;
    const COLUMNS: &'static [&'static str] = &[
        "n_neighbour_groups",
        "qp_fallbacks",
        "sigma_error",
        "imminent",
    ];

    fn step(
        &mut self,
        ctx: &mut StepCtx<'_>,
        obs: &Observation<'_, AbstractionMsg>,
        out: &mut Action<AbstractionMsg>,
    ) {
        let me = self.robot.index();
        let tick = obs.tick;
        for (d, m) in obs.inbox.iter() {
            let j = d.from.index();
            if j == me || m.tick >= tick {
                continue;
            }
            if !m.is_finite() {
                self.stats.bad_messages += 1;
                continue;
            }
            self.grow_robots(j + 1);
            if self.table[j].is_none_or(|o| o.tick < m.tick) {
                self.table[j] = Some(*m);
            }
        }
        let dims = self.params.dims;
        let meas_q = flatten(obs.state.position, dims);
        let meas_v = flatten(obs.state.velocity, dims);
        let mut u = match self.last_sent {
            Some(own) if own.tick < tick => {
                self.table[me] = Some(own);
                self.control(tick, ctx.dt)
            }
            _ => {
                self.n_nbrs = 0;
                self.imminent_now = 0;
                self.sigma_err = 0.0;
                Vec3::zeros()
            }
        };
        u = flatten(u, dims);
        if !(u.iter().all(|x| x.is_finite())) {
            self.stats.nonfinite += 1;
            u = if meas_v.iter().all(|x| x.is_finite()) {
                -meas_v
            } else {
                Vec3::zeros()
            };
        }
        out.accel = u;
        out.columns[0] = f64::from(self.n_nbrs);
        out.columns[1] = self.stats.fallbacks() as f64;
        out.columns[2] = self.sigma_err;
        out.columns[3] = f64::from(self.imminent_now);
        if let Some(g) = self.acc.get(self.group as usize).filter(|a| a.count > 0) {
            out.virtual_point = Some(g.state.mu);
        }
        let msg = AbstractionMsg {
            tick,
            group: self.group,
            q: meas_q.into(),
            v: meas_v.into(),
            u: u.into(),
        };
        out.broadcast_on(&[Channel::Group, Channel::Global], msg);
        self.last_sent = Some(msg);
    }

    /// The robot now belongs to `group`. Its next broadcast says so; until then (this tick)
    /// everyone, itself included, still counts it in its old group, so the robots keep agreeing.
    fn regroup(&mut self, group: GroupId) {
        self.group = group.0;
        self.grow_groups(group.index() + 1);
    }
}

mod file;
pub use file::{AbstractionFile, Invalid, validate};

#[cfg(test)]
mod tests;

impl AbstractionParams {
    /// The registry's view: the pairwise disc/ball intersection (3.10) as the segregation
    /// measure; |B_i|, the σ error and the QP fallbacks averaged into `metrics.csv`.
    pub fn info(&self) -> crate::registry::KindInfo {
        crate::registry::KindInfo {
            name: <AbstractionController as crate::registry::ControllerKind>::NAME,
            columns: AbstractionController::COLUMNS,
            measure: crate::registry::Measure::DiscIntersection {
                dims: self.dims,
                robot_radius: self.robot_radius,
            },
            dims: self.dims,
            needs_topology: false,
            overlay: crate::registry::Overlay::GroupDiscs,
            metric_columns: &["n_neighbour_groups", "sigma_error", "qp_fallbacks"],
            rounds_per_tick: 0,
            needs_connected_groups: false,
        }
    }
}

impl crate::registry::ControllerKind for AbstractionController {
    const NAME: &'static str = "abstraction";
    type Spec = AbstractionParams;
    fn build(spec: &AbstractionParams, ctx: crate::registry::BuildCtx<'_>) -> Self {
        AbstractionController::new(*spec, ctx.robot, ctx.group, ctx.group_sizes)
    }
}
