//! The fixed-time consensus protocol (3.56) of Zhang & Jia (2015) as the thesis uses it, its
//! convergence-time bound (3.57), the discrete step the robots run, and the connectivity check
//! of the groups' communication graphs (Sec. 5.1.2.2).
//!
//! Everything here is a pure function of its arguments.

use swarmseg_core::{GroupId, Vec3};

/// sig(x)^a = |x|^a sign(x), the signed power of (3.56) (for odd positive integers m, r the
/// printed (x)^{m/r} is this function: the real odd root keeps the sign).
#[inline]
pub fn sig_pow(x: f64, a: f64) -> f64 {
    if x == 0.0 {
        0.0
    } else {
        x.abs().powf(a).copysign(x)
    }
}

/// The gains and exponents of (3.56):
/// ū_k = α Σ_l a_lk sig(z̄_l − z̄_k)^{m/n} + β Σ_l a_lk sig(z̄_l − z̄_k)^{p/q},
/// α, β > 0, m, n, p, q odd positive integers, m > n, p < q.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FixedTime {
    pub alpha: f64,
    pub beta: f64,
    pub m: u32,
    pub n: u32,
    pub p: u32,
    pub q: u32,
}

impl Default for FixedTime {
    /// α = β = 5, m/n = 5/3, p/q = 1/3 (the thesis gives no values; these are symmetric,
    /// m/n = 2 − p/q, so that (3.57) applies).
    fn default() -> Self {
        Self {
            alpha: 5.0,
            beta: 5.0,
            m: 5,
            n: 3,
            p: 1,
            q: 3,
        }
    }
}

impl FixedTime {
    /// m/n > 1: the exponent that dominates far from consensus.
    pub fn fast_exponent(&self) -> f64 {
        f64::from(self.m) / f64::from(self.n)
    }

    /// p/q < 1: the exponent that dominates near consensus.
    pub fn slow_exponent(&self) -> f64 {
        f64::from(self.p) / f64::from(self.q)
    }

    /// m/n + p/q = 2 exactly: the case in which (3.57) is the bound (see [`Self::t_max`]).
    pub fn is_symmetric(&self) -> bool {
        u64::from(self.m) * u64::from(self.q) + u64::from(self.p) * u64::from(self.n)
            == 2 * u64::from(self.n) * u64::from(self.q)
    }

    /// The flow of one edge: α sig(δ)^{m/n} + β sig(δ)^{p/q}, δ = z̄_l − z̄_k.
    #[inline]
    pub fn phi(&self, delta: f64) -> f64 {
        self.alpha * sig_pow(delta, self.fast_exponent())
            + self.beta * sig_pow(delta, self.slow_exponent())
    }

    /// An upper bound on the settling time of (3.56) over any connected undirected graph
    /// with 0/1 weights on at most `n_bound` nodes whose algebraic connectivity is at least
    /// `lambda2`.
    ///
    /// Derivation (V = ½‖δ‖², δ = z̄ − mean, E ≤ N(N−1)/2 edges):
    /// V̇ = −α Σ_edges |e|^{1+m/n} − β Σ_edges |e|^{1+p/q}, and with Σ e² = δᵀLδ ≥ 2λ₂V,
    /// V̇ ≤ −a V^{(1+m/n)/2} − b V^{(1+p/q)/2}, a = α E^{(1−m/n)/2} (2λ₂)^{(1+m/n)/2},
    /// b = β (2λ₂)^{(1+p/q)/2}.
    /// * Symmetric exponents (m/n = 2 − p/q, γ = (q−p)/(2q)): V̇ ≤ −aV^{1+γ} − bV^{1−γ}
    ///   settles before π/(2γ√(ab)) = π q E^{γ/2} / (2λ₂(q−p)√(αβ)) ≤
    ///   π q N^{(q−p)/(2q)} / (2λ₂(q−p)√(αβ)), which is (3.57).
    /// * Otherwise: before 2/(a(m/n − 1)) + 2/(b(1 − p/q)).
    pub fn t_max(&self, n_bound: u32, lambda2: f64) -> f64 {
        let n = f64::from(n_bound.max(2));
        let (mu, nu) = (self.fast_exponent(), self.slow_exponent());
        if self.is_symmetric() {
            let (p, q) = (f64::from(self.p), f64::from(self.q));
            std::f64::consts::PI * q * n.powf((q - p) / (2.0 * q))
                / (2.0 * lambda2 * (q - p) * (self.alpha * self.beta).sqrt())
        } else {
            let e = n * (n - 1.0) / 2.0;
            let a = self.alpha * e.powf((1.0 - mu) / 2.0) * (2.0 * lambda2).powf((1.0 + mu) / 2.0);
            let b = self.beta * (2.0 * lambda2).powf((1.0 + nu) / 2.0);
            2.0 / (a * (mu - 1.0)) + 2.0 / (b * (1.0 - nu))
        }
    }

    /// What one edge moves z̄_k in one discrete step of length `h` (explicit Euler of (3.56)),
    /// δ = z̄_l − z̄_k. With `limit = Some(w)` the move is capped at w|δ| (see
    /// [`crate::estimator`], "Discretisation"); the cap is odd in δ, so the two ends of an
    /// edge move by exactly opposite amounts and the sum over the group is kept.
    #[inline]
    pub fn edge_step(&self, delta: f64, h: f64, limit: Option<f64>) -> f64 {
        let f = h * self.phi(delta);
        match limit {
            Some(w) => {
                let cap = w * delta.abs();
                f.clamp(-cap, cap)
            }
            None => f,
        }
    }
}

/// Fiedler's lower bound on the algebraic connectivity of a connected graph on `n` nodes:
/// λ₂ ≥ 2(1 − cos(π/n)), with equality for the path (the least connected connected graph).
pub fn fiedler_lower_bound(n: u32) -> f64 {
    let n = f64::from(n.max(2));
    2.0 * (1.0 - (std::f64::consts::PI / n).cos())
}

/// Whether each group's communication graph (edges: alive members within `comm_radius` of
/// each other, the `Range` channel's ‖q_i − q_j‖ ≤ R_com) is connected, by group id up to the
/// largest group id of an alive robot. A group with at most one alive robot counts as
/// connected. The assumption of Secs. 3.3.1 and 5.1.2.2; the engine may check it every tick.
pub fn group_graph_connected(
    positions: &[Vec3],
    groups: &[GroupId],
    alive: &[bool],
    comm_radius: f64,
) -> Vec<bool> {
    let n = positions.len().min(groups.len()).min(alive.len());
    let m = (0..n)
        .filter(|&i| alive[i])
        .map(|i| groups[i].index() + 1)
        .max()
        .unwrap_or(0);
    let r2 = comm_radius * comm_radius;
    let mut parent: Vec<usize> = (0..n).collect();
    fn find(p: &mut [usize], mut i: usize) -> usize {
        while p[i] != i {
            p[i] = p[p[i]];
            i = p[i];
        }
        i
    }
    for a in 0..n {
        if !alive[a] {
            continue;
        }
        for b in a + 1..n {
            if alive[b]
                && groups[a] == groups[b]
                && (positions[a] - positions[b]).norm_squared() <= r2
            {
                let (ra, rb) = (find(&mut parent, a), find(&mut parent, b));
                if ra != rb {
                    parent[ra.max(rb)] = ra.min(rb);
                }
            }
        }
    }
    let mut root: Vec<Option<usize>> = vec![None; m];
    let mut ok = vec![true; m];
    for i in (0..n).filter(|&i| alive[i]) {
        let g = groups[i].index();
        let r = find(&mut parent, i);
        match root[g] {
            None => root[g] = Some(r),
            Some(r0) if r0 != r => ok[g] = false,
            _ => {}
        }
    }
    ok
}

#[cfg(test)]
mod tests {
    use super::*;
    use swarmseg_core::graph::Graph;

    #[test]
    fn signed_power_keeps_the_sign() {
        assert_eq!(sig_pow(0.0, 1.0 / 3.0), 0.0);
        assert!((sig_pow(8.0, 1.0 / 3.0) - 2.0).abs() < 1e-15);
        assert!((sig_pow(-8.0, 1.0 / 3.0) + 2.0).abs() < 1e-15);
        assert!((sig_pow(-2.0, 5.0 / 3.0) + 2f64.powf(5.0 / 3.0)).abs() < 1e-15);
        assert_eq!(sig_pow(-3.0, 1.0), -3.0);
        // odd in x, bit for bit (the two ends of an edge move by opposite amounts)
        for x in [1e-9, 0.37, 2.5, 1e6] {
            assert_eq!(sig_pow(-x, 0.6), -sig_pow(x, 0.6));
            let f = FixedTime::default();
            assert_eq!(
                f.edge_step(-x, 0.01, Some(0.25)),
                -f.edge_step(x, 0.01, Some(0.25))
            );
        }
    }

    #[test]
    fn t_max_is_3_57_for_symmetric_exponents() {
        let f = FixedTime::default();
        assert!(f.is_symmetric());
        // π q N^{(q−p)/2q} / (2 λ₂ (q−p) √(αβ)), N = 3, λ₂ = 1: 3π·3^{1/3}/(2·2·5)
        let want = 3.0 * std::f64::consts::PI * 3f64.powf(1.0 / 3.0) / 20.0;
        assert!((f.t_max(3, 1.0) - want).abs() < 1e-12);
        let g = FixedTime {
            m: 7,
            n: 5,
            p: 1,
            q: 3,
            ..f
        };
        assert!(!g.is_symmetric());
        assert!(g.t_max(5, 0.5).is_finite() && g.t_max(5, 0.5) > 0.0);
        assert!((fiedler_lower_bound(3) - 1.0).abs() < 1e-12);
    }

    /// Run (3.56) with step h on `g` from z: literal Euler (`cap` false) or with the
    /// Metropolis cap 1/(1 + max(deg_k, deg_l)) the robots use.
    fn run(g: &Graph, f: &FixedTime, z: &mut [f64], h: f64, cap: bool, steps: usize) {
        let n = z.len();
        let mut dz = vec![0.0; n];
        for _ in 0..steps {
            for k in 0..n {
                let dk = g.neighbors(k).len();
                dz[k] = g
                    .neighbors(k)
                    .iter()
                    .map(|&l| {
                        let dl = g.neighbors(l as usize).len();
                        let w = cap.then(|| 1.0 / (1.0 + dk.max(dl) as f64));
                        f.edge_step(z[l as usize] - z[k], h, w)
                    })
                    .sum();
            }
            for k in 0..n {
                z[k] += dz[k];
            }
        }
    }

    fn spread(z: &[f64], mean: f64) -> f64 {
        z.iter().map(|x| (x - mean).abs()).fold(0.0, f64::max)
    }

    fn graphs() -> Vec<(&'static str, Graph)> {
        let path = |n: usize| {
            Graph::from_edges(
                n,
                &(0..n as u32 - 1).map(|i| (i, i + 1)).collect::<Vec<_>>(),
            )
            .unwrap()
        };
        let complete = |n: usize| {
            let mut e = Vec::new();
            for a in 0..n as u32 {
                for b in a + 1..n as u32 {
                    e.push((a, b));
                }
            }
            Graph::from_edges(n, &e).unwrap()
        };
        let star = |n: usize| {
            Graph::from_edges(n, &(1..n as u32).map(|i| (0, i)).collect::<Vec<_>>()).unwrap()
        };
        vec![
            ("path3", path(3)),
            ("path6", path(6)),
            ("ring8", Graph::ring(8)),
            ("star5", star(5)),
            ("complete4", complete(4)),
        ]
    }

    /// The continuous protocol (fine Euler step) settles before the bound (3.57) computed with
    /// the graph's own λ₂ and size, from small and from very large initial disagreements (the
    /// bound does not depend on them); and the bound with Fiedler's λ₂ covers it too.
    #[test]
    fn the_bound_3_57_holds_on_a_few_graphs() {
        let f = FixedTime::default();
        for (name, g) in graphs() {
            let n = g.len();
            let lam = g.algebraic_connectivity();
            let t_bound = f.t_max(n as u32, lam);
            assert!(t_bound <= f.t_max(n as u32, fiedler_lower_bound(n as u32)) + 1e-12);
            for scale in [1.0, 1e3] {
                let mut z: Vec<f64> = (0..n).map(|k| scale * ((k * 7 % n) as f64 - 1.3)).collect();
                let mean = z.iter().sum::<f64>() / n as f64;
                let h = 1e-4;
                let steps = (t_bound / h).ceil() as usize;
                // the fast term at the largest disagreement must be stable for the fine step
                run(&g, &f, &mut z, h, true, steps);
                let e = spread(&z, mean);
                assert!(
                    e < 1e-4 * scale.max(1.0).sqrt(),
                    "{name} scale {scale}: {e} after {t_bound}"
                );
                let m2 = z.iter().sum::<f64>() / n as f64;
                assert!((m2 - mean).abs() < 1e-9 * scale, "{name}: mean moved");
            }
        }
    }

    /// The discrete protocol the robots run (step 0.01, Metropolis cap) reaches the average to
    /// to 1e-7 (from disagreements of tens) in ⌈T_max/h⌉ steps on connected graphs; the literal Euler step
    /// chatters at about (hβ)^{1/(1−p/q)}.
    #[test]
    fn discrete_protocol_converges_to_the_average_within_t_max() {
        let f = FixedTime::default();
        let h = 0.01;
        for (name, g) in graphs() {
            let n = g.len() as u32;
            let steps = (f.t_max(n, fiedler_lower_bound(n)) / h).ceil() as usize;
            let mut z: Vec<f64> = (0..n).map(|k| 10.0 * ((k * 5 % n) as f64 - 0.7)).collect();
            let mean = z.iter().sum::<f64>() / f64::from(n);
            run(&g, &f, &mut z, h, true, steps);
            let e = spread(&z, mean);
            eprintln!("{name}: residual {e:.3e} after {steps} steps");
            assert!(e < 1e-7, "{name}: {e} after {steps} steps");
        }
        let (_, g) = &graphs()[0];
        let mut z = vec![0.0, 1.0, 2.0];
        run(g, &f, &mut z, h, false, 2000);
        let e = spread(&z, 1.0);
        assert!(e > 1e-4 && e < 0.1, "literal Euler chatter {e}");
    }

    #[test]
    fn group_graphs_connected_per_group() {
        let p = |x: f64, y: f64| Vec3::new(x, y, 0.0);
        let pos = [
            p(0.0, 0.0),
            p(1.0, 0.0),
            p(2.0, 0.0),
            p(10.0, 0.0),
            p(0.5, 0.0),
            p(20.0, 0.0),
        ];
        let g = [0, 0, 0, 1, 1, 2].map(GroupId);
        let mut alive = [true; 6];
        assert_eq!(
            group_graph_connected(&pos, &g, &alive, 1.0),
            vec![true, false, true]
        );
        // robot 1 gone: group 0 splits
        alive[1] = false;
        assert_eq!(
            group_graph_connected(&pos, &g, &alive, 1.0),
            vec![false, false, true]
        );
        assert_eq!(
            group_graph_connected(&pos, &g, &alive, 10.0),
            vec![true, true, true]
        );
    }
}
