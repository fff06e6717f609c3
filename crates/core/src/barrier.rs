//! Barrier-certificate safety filter: the minimal change to the robots' nominal velocities that
//! keeps them apart and inside the arena, as the Robotarium applies before it sends commands
//! (Ames et al. 2014; Wang, Ames & Egerstedt 2017, "Safety barrier certificates for
//! collisions-free multirobot systems"; the Robotarium simulator's
//! `create_single_integrator_barrier_certificate_with_boundary`).
//!
//! It works on single-integrator velocities of the robots' projection points, the point
//! `p = (x + d·cosθ, y + d·sinθ)` a distance `d` ahead of the axle, whose velocity a
//! differential-drive robot can follow exactly. So it fits between a controller's nominal point
//! velocity and the conversion to `(v, ω)` and wheel saturation.
//!
//! # Formulation
//!
//! With `M` robots at points `p_i`, nominal velocities `û_i` (first scaled down to
//! `‖û_i‖ ≤ s`, as rps does), speed limit `s`, gain `γ`, safety distance `D_s` and the class-K
//! function `α` of [`ClassK`], one QP over `u ∈ R^{2M}`:
//!
//! ```text
//! minimise   Σ_i ‖u_i − û_i‖²
//! subject to −2 (p_i − p_j)ᵀ (u_i − u_j) ≤ γ α(h_ij),  h_ij = ‖p_i − p_j‖² − D_s²   (pairs i < j)
//!             u_i,x ≤ 0.4 γ α_b(x_max − D_s/2 − x_i),  −u_i,x ≤ 0.4 γ α_b(x_i − x_min − D_s/2)
//!             u_i,y ≤ 0.4 γ α_b(y_max − D_s/2 − y_i),  −u_i,y ≤ 0.4 γ α_b(y_i − y_min − D_s/2)
//!             ‖u_i‖₂ ≤ s                                                  (second-order cone)
//! ```
//!
//! The pair constraint is `ḣ_ij ≥ −γ α(h_ij)`: the set `h_ij ≥ 0` is forward invariant, and
//! from outside it (`h < 0`) the pair is pushed back towards it. The boundary rows are the same
//! condition for `h = distance to the wall less D_s/2`, with rps's factor 0.4 on the gain.
//!
//! Choices, and how they differ from rps:
//! - `α` is cubic by default (`α(h) = h³`, `α_b(δ) = δ³`), as rps: the Robotarium's default gain
//!   100 is tuned for it, so a controller tried there behaves the same here. The cubic brakes
//!   early and gently (at 0.3 m apart with the defaults two robots may close at only 0.04 m/s)
//!   and, inside `D_s`, asks only for a slow separation. [`ClassK::Linear`] brakes late and hard.
//!   Like any such filter it can deadlock: robots crossing symmetrically may stop facing each
//!   other (the nominal controller has to break the symmetry).
//! - The speed limit is a constraint (rps only scales the nominal before the QP, and its QP may
//!   return faster velocities), so every output is `≤ s`, and the QP stays exact when
//!   constraints that the speed limit already implies are left out: a pair whose bound satisfies
//!   `γα(h) ≥ 4 s ‖p_i − p_j‖` (the most that `|2 (p_i−p_j)ᵀ(u_i−u_j)|` can be when `‖u‖ ≤ s`),
//!   a wall whose bound is `≥ s`. So the QP holds only nearby pairs and walls, and a robot with
//!   none of them keeps its (scaled) nominal exactly, without a solve. The cones are added
//!   lazily: the first QP is rps's, and only robots that come out faster than `s` get theirs
//!   before a re-solve (see `BarrierFilter::solve` for why); usually one solve suffices.
//! - Recovery is capped: in a state that is already unsafe, a pair is asked to separate at no
//!   more than `s/2` along its line and a robot to come back from a wall at no more than `s/2`
//!   per axis, where the formula would ask for more than the robots can do (and rps's QP would
//!   return speeds the wheels cannot follow). Safe states are untouched by the cap.
//!
//! If the solver fails (infeasible, e.g. a crowd pressed against a wall, or numerical trouble)
//! [`BarrierFilter::filter`] returns an error and the caller decides (the bridge stops the
//! robots). Everything is deterministic: same inputs, same outputs.

use clarabel::algebra::CscMatrix;
use clarabel::solver::{DefaultSettings, DefaultSolver, IPSolver, SolverStatus, SupportedConeT};

/// rps's factor on the gain for the arena-boundary constraints.
const BOUNDARY_GAIN_RATIO: f64 = 0.4;
/// The most a pair is asked to separate (relative speed along its line), or a robot to come back
/// from a wall (per axis), in an already unsafe state, as a fraction of `max_speed`.
const RECOVERY_FRACTION: f64 = 0.5;
/// Points closer than this have no direction to be pushed apart along.
const COINCIDENT: f64 = 1e-9;
/// A constraint is reported active when its slack is below this.
const ACTIVE_TOL: f64 = 1e-6;
/// A solution violating a constraint by more than this is rejected.
const VIOLATION_TOL: f64 = 1e-4;
/// A QP solution faster than `s·(1 + SPEED_TOL)` gets its speed cone; slower, it is clamped.
const SPEED_TOL: f64 = 1e-7;

/// The class-K function `α` in `ḣ ≥ −γ α(h)`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum ClassK {
    /// `α(h) = h³`, as the Robotarium (default).
    #[default]
    Cubic,
    /// `α(h) = h`. Brakes late and hard: the constraints are enforced only at the control
    /// rate, so keep `γ·dt` well below 1 (e.g. γ = 10 at 30 Hz; the default 100 lets robots
    /// overshoot `D_s` by about 5 mm per approach at 30 Hz).
    Linear,
}

impl ClassK {
    fn eval(self, h: f64) -> f64 {
        match self {
            ClassK::Cubic => h * h * h,
            ClassK::Linear => h,
        }
    }
}

/// Parameters of the filter. Distances in metres, speeds in m/s of the projection points.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BarrierParams {
    /// `γ`: how fast robots may approach each other and the walls (lower = slower).
    pub gain: f64,
    /// `D_s`, the least distance between two robots' points: the robot diameter plus the
    /// projection distance (0.12 + 0.05 for GRITSbots, as rps).
    pub safety_distance: f64,
    /// Speed limit `s` on every point velocity (Euclidean norm).
    pub max_speed: f64,
    /// Arena `(min, max)` corners; points are kept `D_s/2` inside. `None`: no walls.
    pub boundary: Option<([f64; 2], [f64; 2])>,
    /// The class-K function, for pairs and walls alike.
    pub class_k: ClassK,
}

impl Default for BarrierParams {
    fn default() -> Self {
        Self {
            gain: 100.0,
            safety_distance: 0.17,
            max_speed: 0.2,
            boundary: None,
            class_k: ClassK::Cubic,
        }
    }
}

impl BarrierParams {
    /// rps's arena, `[-1.6, 1.6] × [-1.0, 1.0]`, with the other defaults.
    pub fn robotarium() -> Self {
        Self {
            boundary: Some(([-1.6, -1.0], [1.6, 1.0])),
            ..Self::default()
        }
    }

    pub fn validate(&self) -> Result<(), BarrierError> {
        if !(self.gain.is_finite() && self.gain > 0.0) {
            return Err(BarrierError::BadParams("gain must be finite and > 0"));
        }
        if !(self.safety_distance.is_finite() && self.safety_distance >= 0.0) {
            return Err(BarrierError::BadParams(
                "safety_distance must be finite and >= 0",
            ));
        }
        if !(self.max_speed.is_finite() && self.max_speed > 0.0) {
            return Err(BarrierError::BadParams("max_speed must be finite and > 0"));
        }
        if let Some((lo, hi)) = self.boundary {
            let ok = (0..2).all(|a| lo[a].is_finite() && hi[a].is_finite() && lo[a] < hi[a]);
            if !ok {
                return Err(BarrierError::BadParams(
                    "boundary must be finite with min < max",
                ));
            }
        }
        Ok(())
    }
}

/// Why [`BarrierFilter::filter`] gave no velocities.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum BarrierError {
    #[error("bad barrier parameters: {0}")]
    BadParams(&'static str),
    #[error("{points} points but {nominal} nominal velocities")]
    LengthMismatch { points: usize, nominal: usize },
    #[error("robot {0}: point or nominal velocity is not finite")]
    NonFinite(usize),
    #[error("robots {0} and {1} are at the same point")]
    Coincident(usize, usize),
    #[error("no velocities satisfy the barrier constraints (solver: {0})")]
    Infeasible(String),
    #[error("QP solver failed: {0}")]
    Solver(String),
    #[error("QP solution violates a constraint by {0:e}")]
    Violation(f64),
}

/// Counters and the last call's figures.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct BarrierStats {
    /// Calls of [`BarrierFilter::filter`].
    pub calls: u64,
    /// QPs solved: one per call in which some constraint was in play, one more per round of
    /// speed limits added.
    pub solves: u64,
    /// Calls that returned an error.
    pub failures: u64,
    /// Solves accepted at the solver's reduced accuracy.
    pub almost_solved: u64,
    /// Last call: pair and wall constraints in the QP.
    pub constraints: usize,
    /// Last call: of those, the ones binding at the solution.
    pub active: usize,
    /// Last call: robots whose speed limit had to be a constraint of the QP.
    pub speed_limited: usize,
    /// Last call: largest `‖u_i − nominal_i‖`, speed scaling included.
    pub max_correction: f64,
    /// Last call: solver iterations, all its QPs (0 without a solve).
    pub iterations: u32,
}

/// One linear constraint `aᵀu_i − aᵀu_j ≤ b` (`j` absent for a wall).
#[derive(Clone, Copy, Debug)]
struct Row {
    i: usize,
    j: Option<usize>,
    a: [f64; 2],
    b: f64,
}

/// The filter: parameters, solver settings and buffers reused from call to call.
pub struct BarrierFilter {
    params: BarrierParams,
    settings: DefaultSettings<f64>,
    stats: BarrierStats,
    rows: Vec<Row>,
    scaled: Vec<[f64; 2]>,
    /// Robot → its index in the QP, `usize::MAX` when it is not in it.
    qp_index: Vec<usize>,
    qp_robots: Vec<usize>,
    /// Per QP robot: does it have its speed cone.
    limited: Vec<bool>,
    /// Points the filter does not steer (simulated robots near the bridged ones): position
    /// and velocity. Each robot keeps clear of them on its own.
    obstacles: Vec<([f64; 2], [f64; 2])>,
}

impl std::fmt::Debug for BarrierFilter {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("BarrierFilter")
            .field("params", &self.params)
            .field("stats", &self.stats)
            .finish_non_exhaustive()
    }
}

impl BarrierFilter {
    pub fn new(params: BarrierParams) -> Self {
        // Clarabel's tolerances (1e-8); no time limit, so that results do not depend on load.
        let settings = DefaultSettings::<f64> {
            verbose: false,
            max_iter: 100,
            ..DefaultSettings::default()
        };
        Self {
            params,
            settings,
            stats: BarrierStats::default(),
            rows: Vec::new(),
            scaled: Vec::new(),
            qp_index: Vec::new(),
            qp_robots: Vec::new(),
            limited: Vec::new(),
            obstacles: Vec::new(),
        }
    }

    pub fn params(&self) -> &BarrierParams {
        &self.params
    }

    pub fn set_params(&mut self, params: BarrierParams) {
        self.params = params;
    }

    pub fn stats(&self) -> BarrierStats {
        self.stats
    }

    /// The safe velocities closest to `nominal` for robots at `points` (same order, same
    /// length). See the module docs for the QP.
    /// Moving points to keep clear of in the next [`BarrierFilter::filter`] calls (position,
    /// velocity): for robot i and obstacle o, −2(pᵢ−p_o)ᵀ(uᵢ − v_o) ≤ γ α(h), the whole
    /// avoidance on robot i (the obstacle does not cooperate).
    pub fn set_obstacles(&mut self, obstacles: &[([f64; 2], [f64; 2])]) {
        self.obstacles.clear();
        self.obstacles.extend(
            obstacles
                .iter()
                .filter(|(p, v)| p.iter().chain(v).all(|x| x.is_finite())),
        );
    }

    pub fn filter(
        &mut self,
        points: &[[f64; 2]],
        nominal: &[[f64; 2]],
    ) -> Result<Vec<[f64; 2]>, BarrierError> {
        self.stats.calls += 1;
        self.stats.constraints = 0;
        self.stats.active = 0;
        self.stats.max_correction = 0.0;
        self.stats.iterations = 0;
        self.stats.speed_limited = 0;
        let out = self.filter_inner(points, nominal);
        match &out {
            Ok(u) => {
                self.stats.max_correction = u
                    .iter()
                    .zip(nominal)
                    .map(|(u, n)| (u[0] - n[0]).hypot(u[1] - n[1]))
                    .fold(0.0, f64::max);
            }
            Err(_) => self.stats.failures += 1,
        }
        out
    }

    fn filter_inner(
        &mut self,
        points: &[[f64; 2]],
        nominal: &[[f64; 2]],
    ) -> Result<Vec<[f64; 2]>, BarrierError> {
        self.params.validate()?;
        if points.len() != nominal.len() {
            return Err(BarrierError::LengthMismatch {
                points: points.len(),
                nominal: nominal.len(),
            });
        }
        let m = points.len();
        for i in 0..m {
            if !points[i].iter().chain(&nominal[i]).all(|v| v.is_finite()) {
                return Err(BarrierError::NonFinite(i));
            }
        }
        let s = self.params.max_speed;
        self.scaled.clear();
        self.scaled
            .extend(nominal.iter().map(|&u| clamp_speed(u, s)));
        self.build_rows(points)?;
        let mut out = self.scaled.clone();
        if self.rows.is_empty() {
            return Ok(out);
        }
        self.stats.constraints = self.rows.len();

        // The robots that appear in some row; the others keep their scaled nominal.
        self.qp_index.clear();
        self.qp_index.resize(m, usize::MAX);
        self.qp_robots.clear();
        for r in 0..self.rows.len() {
            let row = self.rows[r];
            for k in std::iter::once(row.i).chain(row.j) {
                if self.qp_index[k] == usize::MAX {
                    self.qp_index[k] = self.qp_robots.len();
                    self.qp_robots.push(k);
                }
            }
        }
        // Speed cones only for the robots that need one (see `solve`), added until none does.
        self.limited.clear();
        self.limited.resize(self.qp_robots.len(), false);
        let x = loop {
            let x = self.solve()?;
            let mut added = false;
            for q in 0..self.qp_robots.len() {
                if !self.limited[q] && x[2 * q].hypot(x[2 * q + 1]) > s * (1.0 + SPEED_TOL) {
                    self.limited[q] = true;
                    added = true;
                }
            }
            if !added {
                break x;
            }
        };
        self.stats.speed_limited = self.limited.iter().filter(|&&l| l).count();
        for (q, &k) in self.qp_robots.iter().enumerate() {
            // The limit holds to the solver's tolerance; make it exact.
            out[k] = clamp_speed([x[2 * q], x[2 * q + 1]], s);
        }

        let mut worst: f64 = 0.0;
        let mut active = 0;
        for row in &self.rows {
            let mut lhs = row.a[0] * out[row.i][0] + row.a[1] * out[row.i][1];
            if let Some(j) = row.j {
                lhs -= row.a[0] * out[j][0] + row.a[1] * out[j][1];
            }
            worst = worst.max(lhs - row.b);
            if row.b - lhs <= ACTIVE_TOL {
                active += 1;
            }
        }
        self.stats.active = active;
        if worst > VIOLATION_TOL {
            return Err(BarrierError::Violation(worst));
        }
        Ok(out)
    }

    /// The pair and wall constraints that the speed limit does not already imply.
    fn build_rows(&mut self, points: &[[f64; 2]]) -> Result<(), BarrierError> {
        let BarrierParams {
            gain,
            safety_distance: ds,
            max_speed: s,
            boundary,
            class_k,
        } = self.params;
        let cap = RECOVERY_FRACTION * s;
        self.rows.clear();
        let m = points.len();
        for i in 0..m {
            for j in i + 1..m {
                let e = [points[i][0] - points[j][0], points[i][1] - points[j][1]];
                let d2 = e[0] * e[0] + e[1] * e[1];
                let d = d2.sqrt();
                if d < COINCIDENT {
                    return Err(BarrierError::Coincident(i, j));
                }
                let b = gain * class_k.eval(d2 - ds * ds);
                // |2eᵀ(u_i − u_j)| ≤ 4 d s whenever both speeds are ≤ s.
                if b >= 4.0 * d * s {
                    continue;
                }
                // Separation rate along the line asked for is −b/(2d); cap it at `cap`.
                let b = b.max(-2.0 * d * cap);
                self.rows.push(Row {
                    i,
                    j: Some(j),
                    a: [-2.0 * e[0], -2.0 * e[1]],
                    b,
                });
            }
        }
        for i in 0..m {
            for &(po, vo) in &self.obstacles {
                let e = [points[i][0] - po[0], points[i][1] - po[1]];
                let d2 = e[0] * e[0] + e[1] * e[1];
                let d = d2.sqrt();
                if d < COINCIDENT {
                    continue; // no direction to escape in; the pair rows decide
                }
                // −2eᵀuᵢ ≤ γα(h) − 2eᵀv_o; |2eᵀuᵢ| ≤ 2 d s, so far obstacles drop out
                let b = gain * class_k.eval(d2 - ds * ds) - 2.0 * (e[0] * vo[0] + e[1] * vo[1]);
                if b >= 2.0 * d * s {
                    continue;
                }
                self.rows.push(Row {
                    i,
                    j: None,
                    a: [-2.0 * e[0], -2.0 * e[1]],
                    b: b.max(-2.0 * d * cap),
                });
            }
        }
        if let Some((lo, hi)) = boundary {
            let wall_gain = BOUNDARY_GAIN_RATIO * gain;
            for (i, p) in points.iter().enumerate() {
                for axis in 0..2 {
                    let mut a = [0.0; 2];
                    // Towards max: u_axis ≤ …; towards min: −u_axis ≤ ….
                    for (sign, room) in [
                        (1.0, hi[axis] - ds / 2.0 - p[axis]),
                        (-1.0, p[axis] - lo[axis] - ds / 2.0),
                    ] {
                        let b = wall_gain * class_k.eval(room);
                        if b >= s {
                            continue;
                        }
                        a[axis] = sign;
                        self.rows.push(Row {
                            i,
                            j: None,
                            a,
                            b: b.max(-cap),
                        });
                    }
                }
            }
        }
        Ok(())
    }

    /// Solves the QP over the robots in `qp_robots`, with speed cones for those `limited`; the
    /// solution, two entries per robot.
    ///
    /// A cone for every robot would be simpler, but a saturated nominal (speed exactly `s`, as
    /// controllers often send) then sits on its cone's boundary with a zero multiplier, where the
    /// interior-point method gets only to about 1e-4 of the answer. So the first QP is rps's
    /// (no cones) and a cone is added for each robot that comes out too fast, then re-solved.
    /// The result is the solution of the full problem: optimal for a relaxation and feasible
    /// for all cones, so also for the pair and wall constraints that the cones imply.
    fn solve(&mut self) -> Result<Vec<f64>, BarrierError> {
        let k = self.qp_robots.len();
        let n = 2 * k;
        let n_lin = self.rows.len();
        let n_cones = self.limited.iter().filter(|&&l| l).count();
        let n_rows = n_lin + 3 * n_cones;

        // P = 2I (upper triangle), q = −2û: the objective Σ‖u_i − û_i‖² less a constant.
        let p_mat = CscMatrix::new(n, n, (0..=n).collect(), (0..n).collect(), vec![2.0; n]);
        let mut q = Vec::with_capacity(n);
        for &r in &self.qp_robots {
            q.push(-2.0 * self.scaled[r][0]);
            q.push(-2.0 * self.scaled[r][1]);
        }

        // A u + slack = b. Linear rows: slack ≥ 0. Per robot, three rows whose slack is
        // (s, u_x, u_y) in the second-order cone, i.e. ‖u‖ ≤ s.
        let mut entries: Vec<(usize, usize, f64)> = Vec::with_capacity(4 * n_lin + n);
        let mut b = Vec::with_capacity(n_rows);
        for (r, row) in self.rows.iter().enumerate() {
            let ci = 2 * self.qp_index[row.i];
            for a in 0..2 {
                entries.push((r, ci + a, row.a[a]));
            }
            if let Some(j) = row.j {
                let cj = 2 * self.qp_index[j];
                for a in 0..2 {
                    entries.push((r, cj + a, -row.a[a]));
                }
            }
            b.push(row.b);
        }
        for (q_i, _) in self.limited.iter().enumerate().filter(|(_, l)| **l) {
            let r = b.len();
            b.extend([self.params.max_speed, 0.0, 0.0]);
            entries.push((r + 1, 2 * q_i, -1.0));
            entries.push((r + 2, 2 * q_i + 1, -1.0));
        }
        let a_mat = csc_from_row_ordered(n_rows, n, &entries);
        let mut cones = Vec::with_capacity(1 + n_cones);
        cones.push(SupportedConeT::NonnegativeConeT(n_lin));
        cones.extend(std::iter::repeat_n(
            SupportedConeT::SecondOrderConeT(3),
            n_cones,
        ));

        let mut solver = DefaultSolver::new(&p_mat, &q, &a_mat, &b, &cones, self.settings.clone())
            .map_err(|e| BarrierError::Solver(e.to_string()))?;
        solver.solve();
        self.stats.solves += 1;
        self.stats.iterations += solver.solution.iterations;
        let status = solver.solution.status;
        match status {
            SolverStatus::Solved => {}
            SolverStatus::AlmostSolved => self.stats.almost_solved += 1,
            SolverStatus::PrimalInfeasible | SolverStatus::AlmostPrimalInfeasible => {
                return Err(BarrierError::Infeasible(format!("{status:?}")));
            }
            _ => return Err(BarrierError::Solver(format!("{status:?}"))),
        }
        let x = std::mem::take(&mut solver.solution.x);
        if x.len() != n || !x.iter().all(|v| v.is_finite()) {
            return Err(BarrierError::Solver("non-finite solution".into()));
        }
        Ok(x)
    }
}

/// `u` scaled down to speed `s` if faster.
fn clamp_speed(u: [f64; 2], s: f64) -> [f64; 2] {
    let norm = u[0].hypot(u[1]);
    if norm <= s {
        return u;
    }
    let k = s / norm;
    let v = [u[0] * k, u[1] * k];
    if v[0].hypot(v[1]) <= s {
        v
    } else {
        // Rounding left it an ulp over.
        [v[0] * (1.0 - f64::EPSILON), v[1] * (1.0 - f64::EPSILON)]
    }
}

/// A CSC matrix from `(row, col, value)` entries given in increasing row order, no duplicates.
fn csc_from_row_ordered(m: usize, n: usize, entries: &[(usize, usize, f64)]) -> CscMatrix<f64> {
    let mut colptr = vec![0usize; n + 1];
    for &(_, c, v) in entries {
        if v != 0.0 {
            colptr[c + 1] += 1;
        }
    }
    for c in 0..n {
        colptr[c + 1] += colptr[c];
    }
    let nnz = colptr[n];
    let mut next = colptr.clone();
    let mut rowval = vec![0usize; nnz];
    let mut nzval = vec![0.0; nnz];
    for &(r, c, v) in entries {
        if v != 0.0 {
            rowval[next[c]] = r;
            nzval[next[c]] = v;
            next[c] += 1;
        }
    }
    CscMatrix::new(m, n, colptr, rowval, nzval)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn dist(a: [f64; 2], b: [f64; 2]) -> f64 {
        (a[0] - b[0]).hypot(a[1] - b[1])
    }

    fn norm(u: [f64; 2]) -> f64 {
        u[0].hypot(u[1])
    }

    /// `−2(p_i − p_j)ᵀ(u_i − u_j) − max(γα(h), −2‖p_i − p_j‖·s/2)`: ≤ 0 when the pair
    /// condition (with the recovery cap) holds.
    fn pair_violation(
        p: &BarrierParams,
        pi: [f64; 2],
        pj: [f64; 2],
        ui: [f64; 2],
        uj: [f64; 2],
    ) -> f64 {
        let e = [pi[0] - pj[0], pi[1] - pj[1]];
        let d2 = e[0] * e[0] + e[1] * e[1];
        let h = d2 - p.safety_distance * p.safety_distance;
        let bound =
            (p.gain * p.class_k.eval(h)).max(-2.0 * d2.sqrt() * RECOVERY_FRACTION * p.max_speed);
        -2.0 * (e[0] * (ui[0] - uj[0]) + e[1] * (ui[1] - uj[1])) - bound
    }

    #[test]
    fn barrier_keeps_clear_of_obstacles_that_do_not_cooperate() {
        let params = BarrierParams::default();
        let mut f = BarrierFilter::new(params);
        // a robot driving at a resting obstacle 0.24 m ahead brakes alone, and the pair
        // condition holds with the whole avoidance on it
        f.set_obstacles(&[([0.24, 0.0], [0.0, 0.0])]);
        let u = f.filter(&[[0.0, 0.0]], &[[0.2, 0.0]]).unwrap();
        assert!(pair_violation(&params, [0.0, 0.0], [0.24, 0.0], u[0], [0.0, 0.0]) <= 1e-7);
        assert!(u[0][0] < 0.2 - 1e-3, "not slowed: {u:?}");
        // an obstacle coming at it makes it back off; one leaving lets it follow at speed
        f.set_obstacles(&[([0.24, 0.0], [-0.1, 0.0])]);
        let toward = f.filter(&[[0.0, 0.0]], &[[0.2, 0.0]]).unwrap();
        assert!(toward[0][0] < u[0][0] - 1e-3, "{toward:?} vs {u:?}");
        f.set_obstacles(&[([0.24, 0.0], [0.2, 0.0])]);
        let away = f.filter(&[[0.0, 0.0]], &[[0.2, 0.0]]).unwrap();
        assert!((away[0][0] - 0.2).abs() < 1e-6, "{away:?}");
        // far obstacles cost nothing
        f.set_obstacles(&[([5.0, 5.0], [0.0, 0.0])]);
        assert_eq!(
            f.filter(&[[0.0, 0.0]], &[[0.2, 0.0]]).unwrap(),
            vec![[0.2, 0.0]]
        );
    }

    #[test]
    fn barrier_no_robots_is_empty() {
        let mut f = BarrierFilter::new(BarrierParams::default());
        assert_eq!(f.filter(&[], &[]).unwrap(), Vec::<[f64; 2]>::new());
        assert_eq!(f.stats().solves, 0);
    }

    #[test]
    fn barrier_head_on_closing_speed_reduced() {
        for class_k in [ClassK::Cubic, ClassK::Linear] {
            let params = BarrierParams {
                class_k,
                ..BarrierParams::default()
            };
            let mut f = BarrierFilter::new(params);
            // The cubic brakes early, the linear late: put them where each is braking.
            let x = match class_k {
                ClassK::Cubic => 0.12,
                ClassK::Linear => 0.0865,
            };
            let p = [[-x, 0.0], [x, 0.0]];
            let nom = [[0.2, 0.0], [-0.2, 0.0]];
            let u = f.filter(&p, &nom).unwrap();
            // Relative velocity along the line from 0 to 1 is ≥ −γα(h)/(2d), i.e. the
            // pair condition holds; and the closing speed is well below the nominal 0.4.
            assert!(
                pair_violation(&params, p[0], p[1], u[0], u[1]) <= 1e-7,
                "{class_k:?} {u:?}"
            );
            let closing = u[0][0] - u[1][0];
            let d = dist(p[0], p[1]);
            let h = d * d - params.safety_distance * params.safety_distance;
            let allowed = params.gain * class_k.eval(h) / (2.0 * d);
            assert!(
                closing <= allowed + 1e-7,
                "{class_k:?}: closing {closing} > {allowed}"
            );
            assert!(
                closing < 0.4 - 1e-3,
                "{class_k:?}: closing {closing} not reduced"
            );
            // Symmetric problem, symmetric answer; nothing sideways.
            assert!(
                (u[0][0] + u[1][0]).abs() < 1e-7 && u[0][1].abs() < 1e-7 && u[1][1].abs() < 1e-7
            );
            let st = f.stats();
            assert_eq!(
                (st.solves, st.constraints, st.active, st.failures),
                (1, 1, 1, 0)
            );
        }
    }

    #[test]
    fn barrier_far_robot_keeps_nominal_exactly() {
        let mut f = BarrierFilter::new(BarrierParams::robotarium());
        // Robots 0 and 1 meet head-on (so a QP is solved); robot 2 is far from them and from
        // the walls, robot 3 too, and its nominal is too fast: it gets exactly the scaled one.
        let p = [[-0.12, 0.0], [0.12, 0.0], [-1.0, 0.5], [0.8, -0.5]];
        let nom = [[0.2, 0.0], [-0.2, 0.0], [0.123, -0.0456], [0.3, 0.4]];
        let u = f.filter(&p, &nom).unwrap();
        assert_eq!(f.stats().solves, 1);
        assert_eq!(u[2], nom[2]);
        assert!(
            (u[3][0] - 0.12).abs() < 1e-12 && (u[3][1] - 0.16).abs() < 1e-12,
            "{:?}",
            u[3]
        );
        // Alone: no solve at all.
        let u = f.filter(&p[2..3], &nom[2..3]).unwrap();
        assert_eq!(u, vec![nom[2]]);
        assert_eq!(f.stats().solves, 1);

        // A robot near others but moving away from them keeps its nominal to the solver's
        // accuracy (it is in the QP, its constraint is slack).
        let p = [[0.0, 0.0], [0.2, 0.0]];
        let nom = [[-0.1, 0.05], [0.15, -0.02]];
        let u = f.filter(&p, &nom).unwrap();
        assert_eq!(f.stats().solves, 2);
        assert_eq!(f.stats().active, 0);
        for i in 0..2 {
            assert!(dist(u[i], nom[i]) < 1e-6, "{u:?}");
        }
    }

    #[test]
    fn barrier_inside_safety_distance_pushed_apart() {
        for class_k in [ClassK::Cubic, ClassK::Linear] {
            let params = BarrierParams {
                class_k,
                ..BarrierParams::default()
            };
            let mut f = BarrierFilter::new(params);
            let p = [[0.0, 0.0], [0.1, 0.03]];
            for nom in [
                [[0.0, 0.0], [0.0, 0.0]],
                [[0.2, 0.06], [-0.2, -0.06]],
                [[0.1, 0.0], [0.05, 0.0]],
            ] {
                let u = f.filter(&p, &nom).unwrap();
                // d/dt ‖p_0 − p_1‖² = 2(p_0 − p_1)ᵀ(u_0 − u_1) must be > 0.
                let e = [p[0][0] - p[1][0], p[0][1] - p[1][1]];
                let rate = 2.0 * (e[0] * (u[0][0] - u[1][0]) + e[1] * (u[0][1] - u[1][1]));
                assert!(rate > 0.0, "{class_k:?} {nom:?} → {u:?}");
                assert!(
                    pair_violation(&params, p[0], p[1], u[0], u[1]) <= 1e-7,
                    "{u:?}"
                );
            }
        }
    }

    #[test]
    fn barrier_wall_slows_outward_robot() {
        let params = BarrierParams::robotarium();
        let mut f = BarrierFilter::new(params);
        let margin = 1.6 - params.safety_distance / 2.0;
        // At the margin, commanded straight out: stopped along x, y untouched.
        let u = f.filter(&[[margin, 0.0]], &[[0.2, 0.0]]).unwrap();
        assert!(u[0][0] <= 1e-7 && u[0][1].abs() < 1e-7, "{u:?}");
        let u = f.filter(&[[margin, 0.0]], &[[0.16, 0.12]]).unwrap();
        assert!(u[0][0] <= 1e-7 && (u[0][1] - 0.12).abs() < 1e-6, "{u:?}");
        // 2 cm inside the margin: at most 0.4γ·0.02³.
        let u = f.filter(&[[margin - 0.02, 0.0]], &[[0.2, 0.0]]).unwrap();
        assert!(u[0][0] <= 0.4 * 100.0 * 0.02f64.powi(3) + 1e-7, "{u:?}");
        assert!(u[0][0] > 0.0);
        // Lower y wall likewise; moving inward is untouched.
        let u = f
            .filter(
                &[[0.0, -1.0 + params.safety_distance / 2.0]],
                &[[0.0, -0.2]],
            )
            .unwrap();
        assert!(u[0][1] >= -1e-7, "{u:?}");
        let u = f.filter(&[[margin, 0.0]], &[[-0.2, 0.0]]).unwrap();
        assert!(dist(u[0], [-0.2, 0.0]) < 1e-6, "{u:?}");
        // Outside the margin: sent back in, at no more than the recovery cap.
        let u = f.filter(&[[1.7, 0.0]], &[[0.0, 0.0]]).unwrap();
        assert!(u[0][0] < 0.0 && u[0][0] >= -0.1 - 1e-7, "{u:?}");
    }

    #[test]
    fn barrier_pushed_robot_gets_speed_limit() {
        // Robot 1 drives at robot 0, which crosses at full speed: sharing the correction, rps's
        // QP would push robot 0 to 0.22 m/s; here it stays at 0.2 and robot 1 brakes more.
        let params = BarrierParams::default();
        let mut f = BarrierFilter::new(params);
        let p = [[0.0, 0.0], [0.2, 0.0]];
        let nom = [[0.0, 0.2], [-0.2, 0.0]];
        let u = f.filter(&p, &nom).unwrap();
        let st = f.stats();
        assert_eq!(
            (st.solves, st.speed_limited, st.active),
            (2, 1, 1),
            "{st:?}"
        );
        assert!(norm(u[0]) <= params.max_speed && norm(u[1]) <= params.max_speed);
        assert!((norm(u[0]) - params.max_speed).abs() < 1e-6, "{u:?}");
        assert!(
            pair_violation(&params, p[0], p[1], u[0], u[1]) <= 1e-7,
            "{u:?}"
        );
        assert!(u[0][0] < 0.0 && u[1][0] > -0.1, "{u:?}");
        // Optimality: no feasible point on a fine grid around it does better.
        let cost = |u: &[[f64; 2]]| -> f64 { (0..2).map(|i| dist(u[i], nom[i]).powi(2)).sum() };
        let best = cost(&u);
        let step = 0.002;
        for a in -20..=20 {
            for b in -20..=20 {
                for c in -20..=20 {
                    let v0 = [u[0][0] + a as f64 * step, u[0][1] + b as f64 * step];
                    let v1 = [u[1][0] + c as f64 * step, u[1][1]];
                    let ok = norm(v0) <= params.max_speed
                        && norm(v1) <= params.max_speed
                        && pair_violation(&params, p[0], p[1], v0, v1) <= 0.0;
                    assert!(
                        !ok || cost(&[v0, v1]) >= best - 1e-9,
                        "{v0:?} {v1:?} beat {u:?}"
                    );
                }
            }
        }
    }

    #[test]
    fn barrier_outputs_within_speed_limit() {
        use rand::{Rng, SeedableRng};
        let params = BarrierParams::robotarium();
        let mut f = BarrierFilter::new(params);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        for _ in 0..20 {
            let m = 12;
            let p: Vec<[f64; 2]> = (0..m)
                .map(|_| [rng.random_range(-0.8..0.8), rng.random_range(-0.6..0.6)])
                .collect();
            let nom: Vec<[f64; 2]> = (0..m)
                .map(|_| [rng.random_range(-0.5..0.5), rng.random_range(-0.5..0.5)])
                .collect();
            let u = f.filter(&p, &nom).unwrap();
            for ui in &u {
                assert!(norm(*ui) <= params.max_speed, "{ui:?}");
            }
        }
        assert_eq!(f.stats().failures, 0);
    }

    #[test]
    fn barrier_rejects_bad_input() {
        let mut f = BarrierFilter::new(BarrierParams::default());
        assert!(matches!(
            f.filter(&[[0.0, 0.0]], &[]),
            Err(BarrierError::LengthMismatch {
                points: 1,
                nominal: 0
            })
        ));
        assert_eq!(
            f.filter(&[[0.0, 0.0], [0.0, f64::NAN]], &[[0.0; 2]; 2]),
            Err(BarrierError::NonFinite(1))
        );
        assert_eq!(
            f.filter(&[[0.0, 0.0], [1.0, 0.0], [0.0, 0.0]], &[[0.0; 2]; 3]),
            Err(BarrierError::Coincident(0, 2))
        );
        f.set_params(BarrierParams {
            max_speed: 0.0,
            ..BarrierParams::default()
        });
        assert!(matches!(
            f.filter(&[], &[]),
            Err(BarrierError::BadParams(_))
        ));
        assert_eq!(f.stats().failures, 4);
    }

    #[test]
    fn barrier_infeasible_is_an_error() {
        // An arena narrower than D_s: no velocity keeps the robot D_s/2 from both walls.
        let mut f = BarrierFilter::new(BarrierParams {
            boundary: Some(([0.0, 0.0], [0.1, 1.0])),
            ..BarrierParams::default()
        });
        let r = f.filter(&[[0.05, 0.5]], &[[0.0, 0.0]]);
        assert!(matches!(r, Err(BarrierError::Infeasible(_))), "{r:?}");
        assert_eq!((f.stats().solves, f.stats().failures), (1, 1));
    }

    /// Point robots heading to swapped goals, `p += u·dt`; the least distance between any two
    /// over the run.
    fn closed_loop(
        filter: Option<&mut BarrierFilter>,
        start: &[[f64; 2]],
        goal: &[[f64; 2]],
        steps: usize,
    ) -> (f64, Vec<[f64; 2]>) {
        let dt = 0.033;
        let mut f = filter;
        let mut p = start.to_vec();
        let mut min_d = f64::INFINITY;
        for _ in 0..steps {
            let nom: Vec<[f64; 2]> = p
                .iter()
                .zip(goal)
                .map(|(p, g)| clamp_speed([2.0 * (g[0] - p[0]), 2.0 * (g[1] - p[1])], 0.2))
                .collect();
            let u = match f.as_mut() {
                Some(f) => f.filter(&p, &nom).unwrap(),
                None => nom,
            };
            for (p, u) in p.iter_mut().zip(&u) {
                p[0] += u[0] * dt;
                p[1] += u[1] * dt;
            }
            for i in 0..p.len() {
                for j in i + 1..p.len() {
                    min_d = min_d.min(dist(p[i], p[j]));
                }
            }
        }
        (min_d, p)
    }

    #[test]
    fn barrier_closed_loop_keeps_robots_apart() {
        let ds = BarrierParams::default().safety_distance;
        let tol = 1e-3;
        // Two robots swapping almost head-on; three and four on a circle swapping
        // antipodally (slightly perturbed so the crossing is not perfectly symmetric).
        let cases: Vec<Vec<[f64; 2]>> = vec![
            vec![[-0.5, 0.0], [0.5, 0.01]],
            (0..3)
                .map(|k| {
                    let a = k as f64 * 2.0 * std::f64::consts::PI / 3.0 + 0.01 * k as f64;
                    [0.5 * a.cos(), 0.5 * a.sin()]
                })
                .collect(),
            (0..4)
                .map(|k| {
                    let a = k as f64 * std::f64::consts::FRAC_PI_2 + 0.02 * k as f64;
                    [0.5 * a.cos(), 0.5 * a.sin()]
                })
                .collect(),
        ];
        for class_k in [ClassK::Cubic, ClassK::Linear] {
            for start in &cases {
                let goal: Vec<[f64; 2]> = start.iter().map(|p| [-p[0], -p[1]]).collect();
                let (unfiltered, _) = closed_loop(None, start, &goal, 500);
                assert!(
                    unfiltered < ds / 2.0,
                    "without the filter they should collide: {unfiltered}"
                );
                let mut f = BarrierFilter::new(BarrierParams {
                    class_k,
                    // γ·dt = 0.33 for the linear one (see ClassK::Linear).
                    gain: if class_k == ClassK::Linear {
                        10.0
                    } else {
                        100.0
                    },
                    ..BarrierParams::robotarium()
                });
                let (filtered, end) = closed_loop(Some(&mut f), start, &goal, 500);
                assert!(
                    filtered >= ds - tol,
                    "{class_k:?} {} robots: min distance {filtered}",
                    start.len()
                );
                assert_eq!(f.stats().failures, 0);
                assert!(f.stats().solves > 0);
                if start.len() == 2 {
                    // Not perfectly head-on: they slide past each other and arrive.
                    for (e, g) in end.iter().zip(&goal) {
                        assert!(dist(*e, *g) < 0.02, "{class_k:?}: ended at {end:?}");
                    }
                }
            }
        }
    }

    /// One random case (8 robots near the arena's corner, some nominals over 0.2 m/s) solved by
    /// the Robotarium's own `create_single_integrator_barrier_certificate_with_boundary` with
    /// cvxopt's tolerances tightened to 1e-10 (as shipped, 1e-2, it is off by ~2e-3).
    #[test]
    fn barrier_matches_robotarium_reference() {
        const POINTS: [[f64; 2]; 8] = [
            [1.214770299190658, 0.8845351732404503],
            [0.9886581618225748, 0.883419409989405],
            [1.0917763429864487, 0.560345766118134],
            [1.4090370951995719, 0.5516574688670342],
            [1.2380001179189317, 0.316948854644487],
            [1.491419174103229, 0.7457458135757231],
            [1.0176642145251782, 0.3501548596785603],
            [0.9651415605750046, 0.689393366812483],
        ];
        const NOMINAL: [[f64; 2]; 8] = [
            [-0.0993271393493686, 0.09277735672947796],
            [-0.007587368781460361, -0.04848413172455282],
            [-0.14144260094764904, -0.20496968081364836],
            [-0.05521489639995619, 0.025464197324891222],
            [0.04316516075892857, -0.04754550324830963],
            [-0.012345453288744796, -0.013505145376211166],
            [0.023829177874251165, -0.059883831641897665],
            [-0.10403610315701978, 0.15991970348843648],
        ];
        const RPS: [[f64; 2]; 8] = [
            [-0.0456479649810184, 0.0011309831372252029],
            [-0.04322006803251677, 0.0012598554233694645],
            [-0.08990748903431436, -0.09743765715207861],
            [-0.05877609056604758, 0.017074189569263164],
            [0.043165160760738674, -0.04754550324975951],
            [-0.008784259245196904, -0.0051151376204256645],
            [0.00014425462528606445, -0.12705712148882278],
            [-0.12208257827467883, 0.01102547666260331],
        ];
        let mut f = BarrierFilter::new(BarrierParams::robotarium());
        let u = f.filter(&POINTS, &NOMINAL).unwrap();
        for i in 0..8 {
            assert!(
                dist(u[i], RPS[i]) < 1e-6,
                "robot {i}: {:?} vs rps {:?}",
                u[i],
                RPS[i]
            );
        }
        assert!(f.stats().active > 0);
    }

    #[test]
    fn barrier_is_deterministic() {
        let p = [[0.0, 0.0], [0.15, 0.05], [0.1, -0.12], [1.4, 0.9]];
        let nom = [[0.2, 0.0], [-0.1, 0.0], [0.0, 0.2], [0.2, 0.2]];
        let mut f = BarrierFilter::new(BarrierParams::robotarium());
        let a = f.filter(&p, &nom).unwrap();
        let b = BarrierFilter::new(BarrierParams::robotarium())
            .filter(&p, &nom)
            .unwrap();
        assert_eq!(a, b);
        assert_eq!(a, f.filter(&p, &nom).unwrap());
    }
}
