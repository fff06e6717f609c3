//! The collision-avoidance minimisation (3.46)/(3.47), solved with clarabel.
//!
//! The caller writes the constraints (3.44)/(3.45) as linear rows `a·x ≥ rhs` over the stacked
//! null-space inputs x = (û_s)_{s ∈ Ω_p}, and gives a reference input x₀ (zero for (3.46) as
//! printed; the dissipating input of Algorithm 3.1 for the default dissipation, see the
//! controller's module docs); this module solves
//!
//! ```text
//! hard:  min ‖x − x₀‖²                 s.t.  a_r·x ≥ rhs_r               (3.46)
//! soft:  min ‖x − x₀‖² + W Σ_r ξ_r     s.t.  a_r·x + ξ_r ≥ rhs_r,  ξ_r ≥ 0
//! ```
//!
//! The soft version is always feasible; with an exact (linear) penalty W larger than the
//! hard problem's multipliers it returns the hard solution whenever one exists, and otherwise
//! the input that violates the Torricelli constraints least (weighted by W). It is only tried
//! after the hard problem fails.

use clarabel::algebra::CscMatrix;
use clarabel::solver::{DefaultSettings, DefaultSolver, IPSolver, SolverStatus, SupportedConeT};

/// Dense constraint rows `a·x ≥ rhs`, row-major, reused from solve to solve.
#[derive(Clone, Debug, Default)]
pub(crate) struct Rows {
    pub n: usize,
    pub a: Vec<f64>,
    pub rhs: Vec<f64>,
}

impl Rows {
    pub fn reset(&mut self, n: usize) {
        self.n = n;
        self.a.clear();
        self.rhs.clear();
    }

    /// Append a zero row; returns its coefficients to fill in.
    pub fn push(&mut self, rhs: f64) -> &mut [f64] {
        let start = self.a.len();
        self.a.resize(start + self.n, 0.0);
        self.rhs.push(rhs);
        &mut self.a[start..]
    }

    pub fn len(&self) -> usize {
        self.rhs.len()
    }
}

/// How a QP ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum QpOutcome {
    /// The hard problem (3.46) was solved.
    Hard,
    /// The hard problem failed; the soft-constraint version was solved.
    Soft,
    /// Both failed: the null-space input is zero this tick.
    Failed,
}

fn settings() -> DefaultSettings<f64> {
    // No time limit, so that the answer never depends on the machine's load: every robot of a
    // component must get the same answer from the same data.
    DefaultSettings::<f64> {
        verbose: false,
        max_iter: 200,
        ..DefaultSettings::default()
    }
}

/// Column-compressed matrix from a dense row-major block, skipping zeros.
fn csc_from_dense(m: usize, n: usize, a: impl Fn(usize, usize) -> f64) -> CscMatrix<f64> {
    let mut colptr = Vec::with_capacity(n + 1);
    let mut rowval = Vec::new();
    let mut nzval = Vec::new();
    colptr.push(0);
    for c in 0..n {
        for r in 0..m {
            let v = a(r, c);
            if v != 0.0 {
                rowval.push(r);
                nzval.push(v);
            }
        }
        colptr.push(rowval.len());
    }
    CscMatrix::new(m, n, colptr, rowval, nzval)
}

fn run(
    p: &CscMatrix<f64>,
    q: &[f64],
    a: &CscMatrix<f64>,
    b: &[f64],
    cones: &[SupportedConeT<f64>],
    n_out: usize,
    x: &mut Vec<f64>,
) -> bool {
    let Ok(mut solver) = DefaultSolver::new(p, q, a, b, cones, settings()) else {
        return false;
    };
    solver.solve();
    match solver.solution.status {
        SolverStatus::Solved | SolverStatus::AlmostSolved => {}
        _ => return false,
    }
    let sol = &solver.solution.x;
    if sol.len() < n_out || !sol[..n_out].iter().all(|v| v.is_finite()) {
        return false;
    }
    x.clear();
    x.extend_from_slice(&sol[..n_out]);
    true
}

/// Solve `rows` as the hard QP, then as the soft one if that fails, with the reference input
/// `x0` (`rows.n` values). `x` receives the solution (zeros when both fail).
pub(crate) fn solve(rows: &Rows, x0: &[f64], slack_penalty: f64, x: &mut Vec<f64>) -> QpOutcome {
    let n = rows.n;
    let m = rows.len();
    debug_assert_eq!(x0.len(), n);
    x.clear();
    if !rows
        .a
        .iter()
        .chain(&rows.rhs)
        .chain(x0)
        .all(|v| v.is_finite())
    {
        x.resize(n, 0.0);
        return QpOutcome::Failed;
    }
    if m == 0 {
        x.extend_from_slice(x0);
        return QpOutcome::Hard;
    }
    // Clarabel's form: min ½xᵀPx + qᵀx, Ax + s = b, s ∈ K. ‖x − x₀‖² → P = 2I, q = −2x₀
    // (up to a constant); a·x ≥ rhs → (−a)x + s = −rhs, s ≥ 0.
    let p = CscMatrix::new(n, n, (0..=n).collect(), (0..n).collect(), vec![2.0; n]);
    let q: Vec<f64> = x0.iter().map(|v| -2.0 * v).collect();
    let a = csc_from_dense(m, n, |r, c| -rows.a[r * n + c]);
    let b: Vec<f64> = rows.rhs.iter().map(|v| -v).collect();
    let cones = [SupportedConeT::NonnegativeConeT(m)];
    if run(&p, &q, &a, &b, &cones, n, x) {
        return QpOutcome::Hard;
    }

    // Soft version: variables (x, ξ), ξ ∈ R^m. P = diag(2I_n, 0), q = (0, W·1).
    // Rows 0..m: (−a)x − ξ + s = −rhs; rows m..2m: −ξ + s = 0.
    let nn = n + m;
    let p = CscMatrix::new(
        nn,
        nn,
        (0..=nn).map(|c| c.min(n)).collect(),
        (0..n).collect(),
        vec![2.0; n],
    );
    let mut q: Vec<f64> = x0.iter().map(|v| -2.0 * v).collect();
    q.resize(nn, 0.0);
    for v in &mut q[n..] {
        *v = slack_penalty;
    }
    let a = csc_from_dense(2 * m, nn, |r, c| {
        if c < n {
            if r < m { -rows.a[r * n + c] } else { 0.0 }
        } else if r % m == c - n {
            -1.0
        } else {
            0.0
        }
    });
    let mut b: Vec<f64> = rows.rhs.iter().map(|v| -v).collect();
    b.resize(2 * m, 0.0);
    let cones = [SupportedConeT::NonnegativeConeT(2 * m)];
    if run(&p, &q, &a, &b, &cones, n, x) {
        return QpOutcome::Soft;
    }
    x.clear();
    x.resize(n, 0.0);
    QpOutcome::Failed
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hard_qp_projects_onto_a_halfspace() {
        // min ‖x‖² s.t. x0 + x1 ≥ 2 → x = (1, 1)
        let mut rows = Rows::default();
        rows.reset(2);
        rows.push(2.0).copy_from_slice(&[1.0, 1.0]);
        let mut x = Vec::new();
        assert_eq!(solve(&rows, &[0.0; 2], 1e6, &mut x), QpOutcome::Hard);
        assert!(
            (x[0] - 1.0).abs() < 1e-6 && (x[1] - 1.0).abs() < 1e-6,
            "{x:?}"
        );
    }

    #[test]
    fn infeasible_qp_falls_back_to_slack() {
        // x0 ≥ 1 and −x0 ≥ 1: infeasible. Soft: minimise x0² + W(ξ1 + ξ2) → x0 = 0, ξ = 1, 1.
        let mut rows = Rows::default();
        rows.reset(1);
        rows.push(1.0)[0] = 1.0;
        rows.push(1.0)[0] = -1.0;
        let mut x = Vec::new();
        assert_eq!(solve(&rows, &[0.0], 1e3, &mut x), QpOutcome::Soft);
        assert!(x[0].abs() < 1e-6, "{x:?}");
        // a row with no coefficient and a positive right-hand side is infeasible too
        rows.reset(2);
        rows.push(0.5);
        assert_eq!(solve(&rows, &[0.0; 2], 1e3, &mut x), QpOutcome::Soft);
        assert_eq!(x.len(), 2);
        rows.reset(2);
        rows.push(f64::NAN);
        assert_eq!(solve(&rows, &[0.0; 2], 1e3, &mut x), QpOutcome::Failed);
        assert_eq!(x, vec![0.0, 0.0]);
    }

    #[test]
    fn the_reference_is_kept_where_no_row_binds() {
        // min ‖x − (3, −1)‖² s.t. x0 ≥ 1: x0 = 3 is feasible, so x = x₀
        let mut rows = Rows::default();
        rows.reset(2);
        rows.push(1.0)[0] = 1.0;
        let mut x = Vec::new();
        assert_eq!(solve(&rows, &[3.0, -1.0], 1e6, &mut x), QpOutcome::Hard);
        assert!(
            (x[0] - 3.0).abs() < 1e-6 && (x[1] + 1.0).abs() < 1e-6,
            "{x:?}"
        );
        // x0 ≥ 5 binds: x = (5, −1)
        rows.reset(2);
        rows.push(5.0)[0] = 1.0;
        assert_eq!(solve(&rows, &[3.0, -1.0], 1e6, &mut x), QpOutcome::Hard);
        assert!(
            (x[0] - 5.0).abs() < 1e-6 && (x[1] + 1.0).abs() < 1e-6,
            "{x:?}"
        );
        // no rows: the reference itself
        rows.reset(2);
        assert_eq!(solve(&rows, &[3.0, -1.0], 1e6, &mut x), QpOutcome::Hard);
        assert_eq!(x, vec![3.0, -1.0]);
    }
}
