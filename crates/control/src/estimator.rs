//! Decentralized segregation with estimators (thesis Sec. 3.3, eqs. 3.51–3.62, Figs. 3.8/3.9;
//! simulations Sec. 5.1.2), in 2D and 3D.
//!
//! Each robot k of group j runs the control law (3.51) of the Sec. 3.2 controller on its *own
//! estimates* (μ̂_j^k, μ̂̇_j^k, σ̂_j^k, σ̂̇_j^k, σ̂'_j^k) of its group's abstraction, obtained by
//! fixed-time consensus (3.56) with the same-group robots within R_com; and it takes the
//! abstraction states of the other groups from the nearest robot of each of them that it hears
//! (3.52), (3.53). Nothing is global: no robot needs the positions of the others.
//!
//! # Readings of the garbled or inconsistent lines
//!
//! * **(3.51).** The same law as (3.32) with estimates; read, as [`crate::abstraction`] reads
//!   (3.32), with the factor 1/(2σ̂) (the printed 1/σ̂ would make σ̈ = 2U^σ − 2σ'):
//!   `u_k = Û^μ_j,k + (q_k − μ̂_j^k)/(2σ̂_j^k) · [−2σ̂'_j^k − k1 σ̂̇_j^k + k2(σ_j^des − σ̂_j^k)]`.
//!   σ_j^des = fraction · d²/(4N_j) (3.29) with N_j the group's size as the scenario gives it
//!   (known a priori, like the bound on N_j the thesis assumes). When σ̂ ≤ 1e-12 d² the spread
//!   term is dropped.
//! * **(3.52), (3.53).** Û^μ_j,k = Σ_{i∈B_j^k} γ_α(‖μ̂_i^k − μ̂_j^k‖_σ) n̂_ji^k +
//!   ρ_h(‖μ̂_i^k − μ̂_j^k‖_σ/r_α)(μ̂̇_i^k − μ̂̇_j^k): the Sec. 3.2 α-lattice term
//!   ([`crate::abstraction::Lattice::pair_force`], shared), where μ̂_i^k, μ̂̇_i^k are the
//!   estimates that the *nearest* robot of group i heard by k (on `Range`, at its last `step`)
//!   holds of its own group, and B_j^k = those groups whose μ̂_i^k lies within the cut-off r of
//!   μ̂_j^k. (3.53) prints n̂ = (μ̂_i − μ̂_j)/√(1 + ‖μ̂_i − μ̂_j‖²) without the ε of (3.17); read
//!   as (3.17) (the OCR lost ε; the potential is Olfati-Saber's throughout). A robot that
//!   hears no other group has Û^μ = 0 (Sec. 3.3.2).
//! * **(3.56).** ū_k = α Σ_l a_lk sig(z̄_l − z̄_k)^{m/n} + β Σ_l a_lk sig(z̄_l − z̄_k)^{p/q}.
//!   The OCR prints the first exponent m̄/r̄ and then lists the parameters as m̄, n̄, p̄, q̄;
//!   read m/n (Zhang & Jia's notation), m > n, p < q odd positive integers. For odd m, n the
//!   real power (x)^{m/n} is the signed power sig(x)^{m/n} = |x|^{m/n} sign(x)
//!   ([`consensus::sig_pow`]), which is what is computed for any exponent. a_lk ∈ {0, 1}: l is
//!   a same-group robot whose message k received in the previous slot.
//! * **(3.57).** T_max = π q N_j^{(q−p)/(2q)} / (2 λ₂ (q−p) √(αβ)) (the printed fraction's
//!   parentheses are unbalanced; this is the balanced reading). It does not involve m, n: it
//!   is the settling-time bound of the *symmetric* case m/n = 2 − p/q. Rederived
//!   ([`consensus::FixedTime::t_max`]) from V = ½‖z̄ − mean‖², V̇ ≤ −aV^{1+γ} − bV^{1−γ},
//!   γ = (q−p)/(2q), and Parsegov's lemma: T ≤ π q E^{γ/2}/(2λ₂(q−p)√(αβ)) with E ≤ N²/2 edges,
//!   which (3.57) bounds. For non-symmetric exponents the general bound
//!   2/(a(m/n−1)) + 2/(b(1−p/q)) is used instead. λ₂ must be a **lower** bound on the
//!   algebraic connectivity (T_max falls as λ₂ grows). The thesis bounds λ₂ from *above* by
//!   N_j, which gives a T_max too short for most graphs; the default here is Fiedler's lower
//!   bound for connected graphs on N̄_j nodes, λ₂ ≥ 2(1 − cos(π/N̄_j)) (the path), with N̄_j
//!   the upper bound on the group size (`group_size_bound`, default the largest group). A
//!   user `lambda2` is accepted in (0, N̄_j].
//! * **(3.58)–(3.60).** Stage 2 averages z̄_σ = ‖q_k − μ̂‖², z̄_σ̇ = 2(q_k − μ̂)·q̇_k and
//!   z̄_σ' = ‖q̇_k − μ̂̇‖², μ̂, μ̂̇ the stage-1 result, q_k, q̇_k the robot's state *at the start of
//!   stage 1* (the snapshot), so that the five estimates describe one instant. Seven consensus
//!   variables in 2D (Fig. 3.9), nine in 3D; stage 1 (μ, μ̇) then stage 2 (σ, σ̇, σ'), total
//!   2 T_max.
//! * **Sec. 5.1.2's parameters.** "r = 1.4 d" (potential cut-off) and "d = 0.8 r, r the
//!   communication radius" cannot both hold for one r; Fig. 5.11 (R_com = 2.5 m, d = 2 m)
//!   resolves it: d = 0.8 R_com (the default of `d`), cut-off r = 1.4 d = 1.12 R_com (the
//!   default of `r`). So the cut-off exceeds R_com, and (3.62), R_com ≥ √((R_i + r)² + R_j²),
//!   does not hold: a robot sees a neighbouring group only once some of its robots are within
//!   R_com, not as soon as its centre is within r.
//! * **Collisions.** Sec. 3.3 and Sec. 5.1.2 do not avoid collisions ("in all simulations in
//!   this section, collisions were not considered"; the Sec. 3.2 QP needs every robot of the
//!   groups involved). So this controller has no collision QP and no dissipation (no
//!   `qp_fallbacks` column); the measure counts collisions at 2R_b.
//!
//! # Discretisation of (3.56) and rounds
//!
//! The protocol runs in discrete *slots*; one slot is one explicit Euler step of length
//! h = `consensus_step` (thesis 0.01): z̄_k ← z̄_k + Σ_l c(h φ(z̄_l − z̄_k)), φ the right-hand
//! side of one edge of (3.56), from the values the neighbours sent in the previous slot. The
//! literal Euler step (`limiter = false`) chatters at |δ| ≈ (hβ)^{1/(1−p/q)} near consensus
//! (the fractional power's slope is infinite at 0) and diverges when hα|δ|^{m/n−1} exceeds
//! ~2/deg (large disagreements, e.g. positions tens of metres apart). The default caps each
//! edge's move at |δ|/N̄_j: c(x) = clamp(x, −|δ|/N̄_j, |δ|/N̄_j). The cap is odd in δ, so both
//! ends of an edge move by exactly opposite amounts and the group sum (the average) is kept
//! bit for bit up to rounding; every step is a convex combination (Σ weights ≤ deg/N̄_j < 1),
//! so no overshoot, and the weights are bounded below, so it converges on a connected graph;
//! where the cap is inactive it is the Euler step of (3.56).
//!
//! With K = `rounds_per_tick` ≥ 2 the slots are the engine's communication rounds
//! ([`crate::Controller::round`], `Range` channel, other groups' consensus messages ignored):
//! round 0 of a tick has an empty inbox, so it either starts a new epoch (snapshot of the
//! robot's state, stage-1 values) or re-sends the current values; rounds 1 … K−1 each take
//! one step. One epoch is 1 + 2 n_s slots, n_s = ⌈T_max/h⌉. The default
//! K = 1 + 2 n_s runs exactly one epoch per tick: the estimate used at tick k is the abstraction
//! at tick k (the zero-time assumption of Secs. 3.3.2/5.1.2.1, up to the protocol's residual).
//! With a smaller K the protocol state is kept across ticks, an epoch spans several ticks and
//! each robot latches the estimate at the end of each epoch and restarts (the zero-order hold
//! of Sec. 3.3.1); the estimate is then up to ⌈(1 + 2n_s)/(K − 1)⌉ ticks old. With K = 1 the
//! single round cannot pass anything (its messages are dropped), so the slot is the `step`
//! itself: the consensus values ride on the step broadcast and take one step per tick.
//! `extrapolate = true` advances held estimates to the present by first order
//! (μ̂ + τ μ̂̇, σ̂ + τ σ̂̇, τ the estimate's age); the thesis's ZOH does not (default false).
//!
//! # Messages and information
//!
//! One message type, [`EstimatorMsg`] (fixed size: a tick, a group, the consensus tag and six
//! values, the sender's q, q̇, u and its held estimate μ̂, μ̂̇ with the tick of its snapshot).
//! Rounds: `Range`, consensus part only. Step: `Range` (what (3.52) needs: the sender's group,
//! position and held estimate; its consensus part when K = 1), and with `oracle` or
//! `telemetry` the same message on `Group`, from which a robot computes its group's exact
//! abstraction (members' broadcasts of tick k−1 advanced by the engine's integrator, plus its
//! own measurement) — for control when `oracle = true`, only for the error columns otherwise.
//! `telemetry` is diagnostic: it adds a `Group` broadcast per robot and tick that the
//! estimator itself does not need; an engine counting the information of Fig. 5.13 should
//! leave the `Group` channel out (or run with `telemetry = false`, then the error columns
//! are NaN and the engine can compare [`EstimatorController::estimate`] with the truth).
//!
//! # Gains
//!
//! Default k1 = 3, k2 = 5 (Sec. 5.1.2, literal; [`DEFAULT_K2`]). On Fig. 5.11 (2 × 3,
//! R_com = 2.5, d = 2, dt = 0.01, 5 seeds) k2 = 5 and k2 = 1 both segregate 5/5 (ticks 66–83
//! and 66–82), no non-finite input; no tuned default was needed there. The (3.56) gains
//! α = β = 5, m/n = 5/3, p/q = 1/3 are this crate's choice (the thesis gives none).
//!
//! # Measured
//!
//! `cargo test -p swarmseg-control estimator -- --nocapture` and
//! `cargo test --release -p swarmseg-control measure_estimator -- --ignored --nocapture`:
//! * discrete protocol, ⌈T_max/h⌉ steps with Fiedler's λ₂: residual ≤ 6e-9 from disagreements
//!   of ~10–70 on path3/6, ring8, star5, complete4; the continuous protocol settles within
//!   (3.57) with the graphs' own λ₂ from disagreements of 1 and 1e3.
//! * Fig. 5.11 with the default K = 137 (T_max = 0.68 s, n_s = 68): ‖μ̂ − μ‖, |σ̂ − σ| ≤ 1e-15
//!   every tick, positions within 3e-15 of the oracle run after 300 ticks, segregated at tick
//!   83 (both). K = 10 (estimates ≤ 14 ticks old): segregates (tick 106; 96 with
//!   `extrapolate`), errors up to 0.9 (0.23). K = 1: does not segregate (diverges).
//!   Collisions happen (no avoidance, as in the thesis): closest pair 0.000–0.33 for
//!   2R_b = 0.2.
//!
//! # What does not work
//!
//! * Fig. 5.12 (a) (5 × 10, R_b = 0.5, R_com = 35, d = 28) from robots uniform in a 60 m box
//!   (seeds 0, 1, 3000 ticks): not segregated, neither with the estimator (K = 2077) nor with
//!   the oracle: the groups' graphs are disconnected in ~2800 of 3000 ticks, and with
//!   disconnected groups the estimates are those of components and the inputs grow without
//!   bound (Sec. 5.1.2.2: "if the graph is disconnected at any time, the entire proposal is
//!   invalid"). From a square of side 0.6 R_com (21 m) all three sizes of Fig. 5.12
//!   segregate with connected graphs (`swarmseg batch fig-5-13`, docs/results.md). The
//!   thesis's initial distribution is not given.
//! * The zero-order hold with few rounds (K = 1) diverges; nothing bounds the inputs.
//! * No collision avoidance (Sec. 3.3 leaves a local one to future work).
//!
//! # Columns
//!
//! `mu_error` = ‖μ̂ − μ‖ and `sigma_error` = |σ̂ − σ| of the robot's own group at this tick
//! (estimate as used for control, or in oracle mode the estimate the consensus produced;
//! μ, σ exact from telemetry; NaN without telemetry or before the first estimate);
//! `consensus_neighbours` = same-group messages combined in the robot's last consensus step;
//! `n_neighbour_groups` = |B_j^k| of (3.52); `est_mu_x`, `est_mu_y`, `est_mu_z`, `est_sigma` =
//! the estimate (μ̂, σ̂) the control used this tick (NaN before the first), which the pictures
//! draw as the robot's estimated disc B(μ̂, √(N_j σ̂)).

pub mod consensus;
mod file;
mod protocol;

pub use consensus::{FixedTime, fiedler_lower_bound, group_graph_connected, sig_pow};
pub use file::EstimatorFile;
pub use protocol::{ConsensusPart, Estimate, Protocol};

use crate::abstraction::{GroupAccumulator, GroupState, Lattice, SigmaDes, flatten};
use crate::contract::{Action, Channel, Controller, Observation, StepCtx};
use serde::{Deserialize, Serialize};
use swarmseg_core::dynamics::{BodyState, Integrator};
use swarmseg_core::{GroupId, RobotId, Vec3};

/// Default k2 (Sec. 5.1.2's literal value): see the module docs, "Gains".
pub const DEFAULT_K2: f64 = 5.0;

/// Parameters of the estimator controller (validated from [`EstimatorFile`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct EstimatorParams {
    /// 2 or 3.
    pub dims: u8,
    /// d, the lattice distance; r, the potential cut-off; h, c, ε of (3.11)–(3.15).
    pub d: f64,
    pub r: f64,
    pub h: f64,
    pub c: f64,
    pub epsilon: f64,
    pub sigma_des: SigmaDes,
    /// k1, k2 of (3.51).
    pub k1: f64,
    pub k2: f64,
    /// R_b, for the measure only (no collision avoidance, Sec. 3.3).
    pub robot_radius: f64,
    /// α, β, m, n, p, q of (3.56).
    pub consensus: FixedTime,
    /// h of the discrete protocol (thesis 0.01).
    pub consensus_step: f64,
    /// N̄_j, the upper bound on a group's size the robots know.
    pub group_size_bound: u32,
    /// The lower bound on λ₂ used in (3.57).
    pub lambda2: f64,
    /// T_max per stage (≥ (3.57)).
    pub t_max: f64,
    /// n_s = ⌈T_max / consensus_step⌉.
    pub steps_per_stage: u32,
    /// K: communication rounds per tick.
    pub rounds_per_tick: u32,
    /// Cap each edge's step at |δ|/N̄_j (see the module docs); false = literal Euler.
    pub limiter: bool,
    /// Control with the exact group state instead of the estimate.
    pub oracle: bool,
    /// Broadcast on `Group` for the error columns.
    pub telemetry: bool,
    /// Advance held estimates to the present (first order).
    pub extrapolate: bool,
    /// Step broadcasts older than this many ticks are ignored.
    pub max_message_age: u32,
    /// The engine's integrator (to advance broadcasts).
    pub substeps: u32,
    pub max_speed: Option<f64>,
}

impl EstimatorParams {
    /// ⌈T_max/h⌉ and K = 1 + 2⌈T_max/h⌉ (one whole epoch per tick).
    pub fn default_rounds(t_max: f64, step: f64) -> (u32, u32) {
        let n_s = (t_max / step).ceil().max(1.0) as u32;
        (n_s, 1 + 2 * n_s)
    }

    /// Slots in one epoch of the protocol.
    pub fn slots_per_epoch(&self) -> u32 {
        1 + 2 * self.steps_per_stage
    }

    pub fn sigma_des_for(&self, n: u32) -> f64 {
        match self.sigma_des {
            SigmaDes::Fixed(s) => s,
            SigmaDes::Fraction(f) => f * self.d * self.d / (4.0 * f64::from(n.max(1))),
        }
    }

    pub fn lattice(&self) -> Lattice {
        Lattice::new(self.d, self.r, self.h, self.c, self.epsilon)
    }

    fn integrator(&self, dt: f64) -> Integrator {
        Integrator {
            dt,
            substeps: self.substeps.max(1),
            max_speed: self.max_speed,
        }
    }

    /// The registry's view: the disc intersection (3.10) as the measure, the four columns
    /// averaged into `metrics.csv`, and K.
    pub fn info(&self) -> crate::registry::KindInfo {
        crate::registry::KindInfo {
            name: <EstimatorController as crate::registry::ControllerKind>::NAME,
            columns: EstimatorController::COLUMNS,
            measure: crate::registry::Measure::DiscIntersection {
                dims: self.dims,
                robot_radius: self.robot_radius,
            },
            dims: self.dims,
            needs_topology: false,
            overlay: crate::registry::Overlay::GroupDiscs,
            // the estimates (columns 4–7) are per group: their swarm mean means nothing
            metric_columns: &EstimatorController::COLUMNS[..4],
            rounds_per_tick: self.rounds_per_tick,
            needs_connected_groups: true,
        }
    }
}

/// What an estimator robot broadcasts, in rounds and at its step.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct EstimatorMsg {
    /// Tick of sending.
    pub tick: u64,
    pub group: u16,
    /// Consensus values (stage 0: none).
    pub consensus: ConsensusPart,
    /// Step messages: the sender's measured q, q̇ and applied u at `tick` (zeros in rounds).
    pub q: [f64; 3],
    pub v: [f64; 3],
    pub u: [f64; 3],
    /// Step messages: the sender's held estimate of its group's μ, μ̇ and the tick of its
    /// snapshot; `est_valid` false before its first estimate.
    pub mu: [f64; 3],
    pub mu_dot: [f64; 3],
    pub est_tick: u64,
    pub est_valid: bool,
}

impl EstimatorMsg {
    fn is_finite(&self) -> bool {
        self.q
            .iter()
            .chain(&self.v)
            .chain(&self.u)
            .chain(&self.mu)
            .chain(&self.mu_dot)
            .chain(&self.consensus.z)
            .all(|x| x.is_finite())
    }
}

/// Counters of one robot.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct EstimatorStats {
    /// Epochs completed (estimates latched).
    pub estimates: u64,
    /// Ticks without an estimate (zero input).
    pub blind_ticks: u64,
    /// Non-finite inputs replaced by −q̇.
    pub nonfinite: u64,
    pub bad_messages: u64,
}

/// One robot's estimator controller.
#[derive(Clone, Debug)]
pub struct EstimatorController {
    pub params: EstimatorParams,
    lattice: Lattice,
    robot: RobotId,
    group: u16,
    group_sizes: Vec<u32>,
    proto: Protocol,
    /// Nearest heard robot of each group: (squared distance, μ̂, μ̂̇).
    nearest: Vec<Option<(f64, Vec3, Vec3)>>,
    members: Vec<(u32, Vec3, Vec3)>,
    parts: Vec<ConsensusPart>,
    used: Option<Estimate>,
    exact: Option<GroupState>,
    n_groups: u32,
    stats: EstimatorStats,
}

impl EstimatorController {
    pub fn new(
        params: EstimatorParams,
        robot: RobotId,
        group: GroupId,
        group_sizes: &[u32],
    ) -> Self {
        let m = group_sizes.len().max(group.index() + 1);
        Self {
            params,
            lattice: params.lattice(),
            robot,
            group: group.0,
            group_sizes: group_sizes.to_vec(),
            proto: Protocol::new(
                params.consensus,
                params.consensus_step,
                params.limiter,
                params.group_size_bound,
                params.steps_per_stage,
                params.dims,
            ),
            nearest: vec![None; m],
            members: Vec::with_capacity(params.group_size_bound as usize),
            parts: Vec::with_capacity(params.group_size_bound as usize),
            used: None,
            exact: None,
            n_groups: 0,
            stats: EstimatorStats::default(),
        }
    }

    pub fn stats(&self) -> EstimatorStats {
        self.stats
    }

    /// The last converged (latched) consensus estimate.
    pub fn estimate(&self) -> Option<Estimate> {
        self.proto.estimate()
    }

    /// The group state the last `step` controlled with (estimate or, with `oracle`, exact;
    /// extrapolated when `extrapolate`).
    pub fn used_estimate(&self) -> Option<Estimate> {
        self.used
    }

    /// The exact abstraction of the robot's group at its last step (from telemetry).
    pub fn exact_group_state(&self) -> Option<GroupState> {
        self.exact
    }

    /// |B_j^k| of the last step.
    pub fn neighbour_groups(&self) -> u32 {
        self.n_groups
    }

    fn single_slot(&self) -> bool {
        self.params.rounds_per_tick < 2
    }

    fn own_size(&self) -> u32 {
        self.group_sizes
            .get(self.group as usize)
            .copied()
            .unwrap_or(self.params.group_size_bound)
    }

    fn advance(&self, e: Estimate, tick: u64, dt: f64) -> Estimate {
        if !self.params.extrapolate {
            return e;
        }
        let tau = tick.saturating_sub(e.tick) as f64 * dt;
        Estimate {
            mu: e.mu + e.mu_dot * tau,
            sigma: e.sigma + e.sigma_dot * tau,
            tick,
            ..e
        }
    }

    /// The exact abstraction of the own group from the `Group` broadcasts of tick k−1
    /// (advanced by the integrator) and the own measurement, in robot id order; None unless
    /// all N_j members were heard (e.g. at tick 0).
    fn exact_state(&mut self, obs: &Observation<'_, EstimatorMsg>, q: Vec3, v: Vec3, dt: f64) {
        let me = self.robot.0;
        let dims = self.params.dims;
        let integ = self.params.integrator(dt);
        self.members.clear();
        self.members.push((me, q, v));
        for (from, m) in obs.inbox.on(Channel::Group) {
            if from.0 == me || m.group != self.group || !m.is_finite() {
                continue;
            }
            let age = obs.tick.saturating_sub(m.tick);
            if age == 0 || age > u64::from(self.params.max_message_age) {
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
            self.members.push((
                from.0,
                flatten(st.position, dims),
                flatten(st.velocity, dims),
            ));
        }
        self.members.sort_unstable_by_key(|x| x.0);
        self.members.dedup_by_key(|x| x.0);
        let mut a = GroupAccumulator::default();
        for &(_, q, v) in &self.members {
            a.add_first(q, v);
        }
        a.finish_first();
        for &(_, q, v) in &self.members {
            a.add_second(q, v);
        }
        a.finish_second();
        // exact only when every member was heard (N_j as the scenario gives it)
        self.exact = (a.count == self.own_size()).then_some(a.state);
    }

    /// (3.52): the nearest heard robot of every other group and its held estimate.
    fn hear_neighbours(&mut self, obs: &Observation<'_, EstimatorMsg>, q: Vec3, dt: f64) {
        let dims = self.params.dims;
        let integ = self.params.integrator(dt);
        for n in &mut self.nearest {
            *n = None;
        }
        for (_, m) in obs.inbox.on(Channel::Range) {
            if m.group == self.group || !m.est_valid {
                continue;
            }
            if !m.is_finite() {
                self.stats.bad_messages += 1;
                continue;
            }
            let age = obs.tick.saturating_sub(m.tick);
            if age == 0 || age > u64::from(self.params.max_message_age) {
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
            let d2 = (flatten(st.position, dims) - q).norm_squared();
            let g = m.group as usize;
            if self.nearest.len() <= g {
                self.nearest.resize(g + 1, None);
            }
            if self.nearest[g].is_none_or(|(b, _, _)| d2 < b) {
                let e = self.advance(
                    Estimate {
                        mu: flatten(Vec3::from(m.mu), dims),
                        mu_dot: flatten(Vec3::from(m.mu_dot), dims),
                        tick: m.est_tick,
                        ..Estimate::default()
                    },
                    obs.tick,
                    dt,
                );
                self.nearest[g] = Some((d2, e.mu, e.mu_dot));
            }
        }
    }

    /// (3.51) with (3.52).
    fn control(&mut self, e: &Estimate, q: Vec3) -> Vec3 {
        let p = self.params;
        let mut force = Vec3::zeros();
        let mut count = 0;
        for (g, n) in self.nearest.iter().enumerate() {
            if g == self.group as usize {
                continue;
            }
            if let Some((_, mu, mu_dot)) = n
                && let Some(f) = self.lattice.pair_force(&e.mu, &e.mu_dot, mu, mu_dot)
            {
                force += f;
                count += 1;
            }
        }
        self.n_groups = count;
        let sdes = p.sigma_des_for(self.own_size());
        let coef = if e.sigma > 1e-12 * p.d * p.d {
            (-2.0 * e.sigma_prime - p.k1 * e.sigma_dot + p.k2 * (sdes - e.sigma)) / (2.0 * e.sigma)
        } else {
            0.0
        };
        force + (q - e.mu) * coef
    }

    fn consensus_parts(&mut self, obs: &Observation<'_, EstimatorMsg>, sent_tick: u64) {
        self.parts.clear();
        for (from, m) in obs.inbox.on(Channel::Range) {
            if from == self.robot
                || m.group != self.group
                || m.consensus.stage == 0
                || m.tick != sent_tick
            {
                continue;
            }
            if !m.is_finite() {
                self.stats.bad_messages += 1;
                continue;
            }
            self.parts.push(m.consensus);
        }
    }

    fn message(&self, tick: u64) -> EstimatorMsg {
        EstimatorMsg {
            tick,
            group: self.group,
            consensus: ConsensusPart::default(),
            q: [0.0; 3],
            v: [0.0; 3],
            u: [0.0; 3],
            mu: [0.0; 3],
            mu_dot: [0.0; 3],
            est_tick: 0,
            est_valid: false,
        }
    }
}

impl Controller for EstimatorController {
    type Msg = EstimatorMsg;
    const COLUMNS: &'static [&'static str] = &[
        "mu_error",
        "sigma_error",
        "consensus_neighbours",
        "n_neighbour_groups",
        "est_mu_x",
        "est_mu_y",
        "est_mu_z",
        "est_sigma",
    ];

    fn round(
        &mut self,
        _ctx: &mut StepCtx<'_>,
        round: u32,
        obs: &Observation<'_, EstimatorMsg>,
        out: &mut Action<EstimatorMsg>,
    ) {
        if self.single_slot() {
            return;
        }
        let dims = self.params.dims;
        let q = flatten(obs.state.position, dims);
        let v = flatten(obs.state.velocity, dims);
        self.consensus_parts(obs, obs.tick);
        let parts = std::mem::take(&mut self.parts);
        let sent = self.proto.slot(obs.tick, q, v, round > 0, parts.iter());
        self.parts = parts;
        if let Some(part) = sent {
            let mut msg = self.message(obs.tick);
            msg.consensus = part;
            out.broadcast(Channel::Range, msg);
        }
    }

    fn step(
        &mut self,
        ctx: &mut StepCtx<'_>,
        obs: &Observation<'_, EstimatorMsg>,
        out: &mut Action<EstimatorMsg>,
    ) {
        let p = self.params;
        let tick = obs.tick;
        let dt = ctx.dt;
        let dims = p.dims;
        let q = flatten(obs.state.position, dims);
        let v = flatten(obs.state.velocity, dims);
        let mut part = None;
        if self.single_slot() {
            self.consensus_parts(obs, tick.wrapping_sub(1));
            let parts = std::mem::take(&mut self.parts);
            part = self.proto.slot(tick, q, v, true, parts.iter());
            self.parts = parts;
        }
        self.exact = None;
        if p.oracle || p.telemetry {
            self.exact_state(obs, q, v, dt);
        }
        self.hear_neighbours(obs, q, dt);
        let consensus = self.proto.estimate().map(|e| self.advance(e, tick, dt));
        let exact = self.exact.map(|s| Estimate {
            mu: s.mu,
            mu_dot: s.mu_dot,
            sigma: s.sigma,
            sigma_dot: s.sigma_dot,
            sigma_prime: s.sigma_prime,
            tick,
        });
        // oracle: exact when every member was heard (not at tick 0), else the estimate
        self.used = if p.oracle {
            exact.or(consensus)
        } else {
            consensus
        };
        let mut u = match self.used {
            Some(e) => self.control(&e, q),
            None => {
                self.stats.blind_ticks += 1;
                self.n_groups = 0;
                Vec3::zeros()
            }
        };
        u = flatten(u, dims);
        if !u.iter().all(|x| x.is_finite()) {
            self.stats.nonfinite += 1;
            u = if v.iter().all(|x| x.is_finite()) {
                -v
            } else {
                Vec3::zeros()
            };
        }
        self.stats.estimates = self.proto.completed;
        out.accel = u;
        let (mu_err, sigma_err) = match (consensus, self.exact) {
            (Some(e), Some(s)) => ((e.mu - s.mu).norm(), (e.sigma - s.sigma).abs()),
            _ => (f64::NAN, f64::NAN),
        };
        out.columns[0] = mu_err;
        out.columns[1] = sigma_err;
        out.columns[2] = f64::from(self.proto.last_neighbours);
        out.columns[3] = f64::from(self.n_groups);
        // the estimate the control used (μ̂, σ̂), for the pictures' estimated discs
        let (mu_hat, sigma_hat) = self
            .used
            .map_or((Vec3::repeat(f64::NAN), f64::NAN), |e| (e.mu, e.sigma));
        out.columns[4] = mu_hat.x;
        out.columns[5] = mu_hat.y;
        out.columns[6] = mu_hat.z;
        out.columns[7] = sigma_hat;
        if let Some(e) = self.used {
            out.virtual_point = Some(e.mu);
        }
        let mut msg = self.message(tick);
        if let Some(part) = part {
            msg.consensus = part;
        }
        msg.q = q.into();
        msg.v = v.into();
        msg.u = u.into();
        // what (3.52) needs from this robot: its held estimate (exact in oracle mode)
        let held = if p.oracle {
            exact.or(self.proto.estimate())
        } else {
            self.proto.estimate()
        };
        if let Some(e) = held {
            msg.mu = e.mu.into();
            msg.mu_dot = e.mu_dot.into();
            msg.est_tick = e.tick;
            msg.est_valid = true;
        }
        out.broadcast(Channel::Range, msg);
        if p.oracle || p.telemetry {
            let mut g = msg;
            g.consensus = ConsensusPart::default();
            out.broadcast(Channel::Group, g);
        }
    }

    /// The robot now belongs to `group`: its estimate (of the old group) is dropped and it
    /// sits out the rest of the current epoch, then joins its new group's consensus.
    fn regroup(&mut self, group: GroupId) {
        self.group = group.0;
        if self.nearest.len() <= group.index() {
            self.nearest.resize(group.index() + 1, None);
        }
        self.proto.regroup();
    }
}

impl crate::registry::ControllerKind for EstimatorController {
    const NAME: &'static str = "estimator";
    type Spec = EstimatorParams;
    fn build(spec: &EstimatorParams, ctx: crate::registry::BuildCtx<'_>) -> Self {
        EstimatorController::new(*spec, ctx.robot, ctx.group, ctx.group_sizes)
    }
}

#[cfg(test)]
mod tests;
