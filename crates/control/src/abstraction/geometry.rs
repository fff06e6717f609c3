//! Abstractions of groups (thesis Sec. 3.1.1, eqs. 3.3–3.9), their disc/ball intersection
//! (3.10), and the α-lattice potential of Olfati-Saber (2006) that moves the abstraction
//! centres (Sec. 3.1.3, eqs. 3.11–3.17).
//!
//! Everything here is a pure function of its arguments; the controller and the engine's
//! per-tick metrics share it.

use swarmseg_core::{GroupId, Vec3};

/// The abstraction φ_j = (μ_j, σ_j) of one group (3.6) and the derivatives the controller
/// needs (3.19–3.22, 3.31), from the positions and velocities of its members.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct GroupState {
    /// N_j: members counted.
    pub count: u32,
    /// μ_j (3.3): centroid.
    pub mu: Vec3,
    /// μ̇_j: mean velocity.
    pub mu_dot: Vec3,
    /// σ_j (3.5): mean squared distance to μ_j.
    pub sigma: f64,
    /// σ̇_j (3.31) = (2/N_j) Σ (q_k − μ_j)·q̇_k.
    pub sigma_dot: f64,
    /// σ'_j (3.22) = (1/N_j) Σ ‖q̇_k − μ̇_j‖².
    pub sigma_prime: f64,
}

impl GroupState {
    /// Radius of the disc/ball C_φj = B(μ_j, √(N_j σ_j)) of (3.7).
    pub fn radius(&self) -> f64 {
        (f64::from(self.count) * self.sigma.max(0.0)).sqrt()
    }
}

/// Zero the components a `dims`-dimensional world does not have (z in 2D).
#[inline]
pub(crate) fn flatten(v: Vec3, dims: u8) -> Vec3 {
    if dims == 2 {
        Vec3::new(v.x, v.y, 0.0)
    } else {
        v
    }
}

/// Accumulates one group's [`GroupState`] in two passes over its members, in the caller's order
/// (the controller and the metric both go in robot id order, so their sums agree bit for bit).
#[derive(Clone, Copy, Debug, Default)]
pub(crate) struct GroupAccumulator {
    pub count: u32,
    sum_q: Vec3,
    sum_v: Vec3,
    sq: f64,
    cross: f64,
    vsq: f64,
    pub state: GroupState,
}

impl GroupAccumulator {
    /// Pass 1: sums of positions and velocities.
    #[inline]
    pub fn add_first(&mut self, q: Vec3, v: Vec3) {
        self.count += 1;
        self.sum_q += q;
        self.sum_v += v;
    }

    /// Between the passes: μ_j and μ̇_j (3.3).
    pub fn finish_first(&mut self) {
        if self.count > 0 {
            let n = f64::from(self.count);
            self.state.count = self.count;
            self.state.mu = self.sum_q / n;
            self.state.mu_dot = self.sum_v / n;
        }
    }

    /// Pass 2: the centred second moments.
    #[inline]
    pub fn add_second(&mut self, q: Vec3, v: Vec3) {
        let e = q - self.state.mu;
        let w = v - self.state.mu_dot;
        self.sq += e.norm_squared();
        self.cross += e.dot(&v);
        self.vsq += w.norm_squared();
    }

    /// σ_j (3.5), σ̇_j (3.31), σ'_j (3.22).
    pub fn finish_second(&mut self) {
        if self.count > 0 {
            let n = f64::from(self.count);
            self.state.sigma = self.sq / n;
            self.state.sigma_dot = 2.0 * self.cross / n;
            self.state.sigma_prime = self.vsq / n;
        }
    }
}

/// The abstraction of every group that has at least one alive robot, indexed by group id
/// (`result[g]` is `None` for an empty group). Positions only: velocities are taken as zero, so
/// only `count`, `mu` and `sigma` are meaningful.
pub fn abstractions(
    positions: &[Vec3],
    groups: &[GroupId],
    alive: &[bool],
    dims: u8,
) -> Vec<Option<GroupState>> {
    let n = positions.len().min(groups.len()).min(alive.len());
    let m = (0..n)
        .filter(|&i| alive[i])
        .map(|i| groups[i].index() + 1)
        .max()
        .unwrap_or(0);
    let mut acc = vec![GroupAccumulator::default(); m];
    for i in (0..n).filter(|&i| alive[i]) {
        acc[groups[i].index()].add_first(flatten(positions[i], dims), Vec3::zeros());
    }
    for a in &mut acc {
        a.finish_first();
    }
    for i in (0..n).filter(|&i| alive[i]) {
        acc[groups[i].index()].add_second(flatten(positions[i], dims), Vec3::zeros());
    }
    acc.iter_mut()
        .map(|a| {
            a.finish_second();
            (a.count > 0).then_some(a.state)
        })
        .collect()
}

/// Area of the intersection of two discs of radii `r1`, `r2` whose centres are `dist` apart.
pub fn disc_intersection_area(r1: f64, r2: f64, dist: f64) -> f64 {
    use std::f64::consts::PI;
    let (r1, r2) = (r1.max(0.0), r2.max(0.0));
    if dist >= r1 + r2 {
        return 0.0;
    }
    if dist <= (r1 - r2).abs() {
        let r = r1.min(r2);
        return PI * r * r;
    }
    let a1 = ((dist * dist + r1 * r1 - r2 * r2) / (2.0 * dist * r1)).clamp(-1.0, 1.0);
    let a2 = ((dist * dist + r2 * r2 - r1 * r1) / (2.0 * dist * r2)).clamp(-1.0, 1.0);
    let k = (-dist + r1 + r2) * (dist + r1 - r2) * (dist - r1 + r2) * (dist + r1 + r2);
    r1 * r1 * a1.acos() + r2 * r2 * a2.acos() - 0.5 * k.max(0.0).sqrt()
}

/// Volume of the intersection of two balls of radii `r1`, `r2` whose centres are `dist` apart.
pub fn ball_intersection_volume(r1: f64, r2: f64, dist: f64) -> f64 {
    use std::f64::consts::PI;
    let (r1, r2) = (r1.max(0.0), r2.max(0.0));
    if dist >= r1 + r2 {
        return 0.0;
    }
    if dist <= (r1 - r2).abs() {
        let r = r1.min(r2);
        return 4.0 / 3.0 * PI * r * r * r;
    }
    let s = r1 + r2 - dist;
    PI * s * s * (dist * dist + 2.0 * dist * (r1 + r2) - 3.0 * (r1 - r2) * (r1 - r2))
        / (12.0 * dist)
}

/// The segregation measure of (3.10), read pairwise: Σ_{i<j} |C_φi ∩ C_φj|, the summed area
/// (2D) or volume (3D) of the pairwise intersections of the groups' discs/balls (3.7). Zero
/// means segregated. Groups with no alive robot are skipped.
///
/// Reading: (3.10) prints ⋂_j C_φj = ∅, which taken literally is already true when any three
/// discs fail to share a common point. The prose ("robots of the same type stay together while
/// separated from robots of other types") and the "intersection area" of Fig. 5.7 mean every
/// pair of discs is disjoint, which is what this measures.
pub fn disc_intersection(positions: &[Vec3], groups: &[GroupId], alive: &[bool], dims: u8) -> f64 {
    disc_intersection_pairs(positions, groups, alive, dims).total
}

/// [`disc_intersection`] with its pair counts: the summed intersection, the group pairs whose
/// discs/balls intersect, and all group pairs (groups with an alive robot).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct DiscIntersection {
    pub total: f64,
    pub intersecting_pairs: u64,
    pub pairs: u64,
}

/// The pairwise disc/ball intersections of (3.7)/(3.10), summed and counted.
pub fn disc_intersection_pairs(
    positions: &[Vec3],
    groups: &[GroupId],
    alive: &[bool],
    dims: u8,
) -> DiscIntersection {
    let abs = abstractions(positions, groups, alive, dims);
    let present: Vec<&GroupState> = abs.iter().flatten().collect();
    let mut out = DiscIntersection::default();
    for a in 0..present.len() {
        for b in a + 1..present.len() {
            let (ga, gb) = (present[a], present[b]);
            let dist = (ga.mu - gb.mu).norm();
            let v = if dims == 3 {
                ball_intersection_volume(ga.radius(), gb.radius(), dist)
            } else {
                disc_intersection_area(ga.radius(), gb.radius(), dist)
            };
            out.pairs += 1;
            if v > 0.0 {
                out.intersecting_pairs += 1;
                out.total += v;
            }
        }
    }
    out
}

/// σ-norm (3.11): ‖z‖_σ = (√(1 + ε‖z‖²) − 1)/ε.
#[inline]
pub fn sigma_norm(z: &Vec3, eps: f64) -> f64 {
    ((1.0 + eps * z.norm_squared()).sqrt() - 1.0) / eps
}

/// σ-norm of a scalar distance (for d_α = ‖d‖_σ and r_α = ‖r‖_σ).
#[inline]
pub fn sigma_norm_scalar(s: f64, eps: f64) -> f64 {
    ((1.0 + eps * s * s).sqrt() - 1.0) / eps
}

/// Bump function ρ_h(z) (3.15): 1 on [0, h), a half cosine down to 0 on [h, 1], 0 beyond.
#[inline]
pub fn bump(z: f64, h: f64) -> f64 {
    if (0.0..h).contains(&z) {
        1.0
    } else if (h..=1.0).contains(&z) {
        0.5 * (1.0 + (std::f64::consts::PI * (z - h) / (1.0 - h)).cos())
    } else {
        0.0
    }
}

/// The pairwise force profile γ_α(s) (3.14) = ρ_h(s/r_α) · c(s − d_α)/√(1 + (s − d_α)²),
/// s a σ-norm distance. Positive (attraction) beyond d_α, negative (repulsion) inside.
#[inline]
pub fn gamma_alpha(s: f64, d_alpha: f64, r_alpha: f64, h: f64, c: f64) -> f64 {
    let z = s - d_alpha;
    bump(s / r_alpha, h) * c * z / (1.0 + z * z).sqrt()
}

/// The lattice constants of one parameter set: d_α = ‖d‖_σ and r_α = ‖r‖_σ.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Lattice {
    pub d_alpha: f64,
    pub r_alpha: f64,
    /// Euclidean cut-off r (neighbourhood B_i: ‖μ_i − μ_j‖ < r ⇔ ‖μ_i − μ_j‖_σ < r_α).
    pub r: f64,
    pub h: f64,
    pub c: f64,
    pub eps: f64,
}

impl Lattice {
    pub fn new(d: f64, r: f64, h: f64, c: f64, eps: f64) -> Self {
        Self {
            d_alpha: sigma_norm_scalar(d, eps),
            r_alpha: sigma_norm_scalar(r, eps),
            r,
            h,
            c,
            eps,
        }
    }

    /// One neighbour's contribution to F_i of (3.16): γ_α(‖μ_j − μ_i‖_σ) n_ij (3.17) plus the
    /// velocity consensus ρ_h(‖μ_j − μ_i‖_σ / r_α)(μ̇_j − μ̇_i). `None` when j is outside the
    /// cut-off (j ∉ B_i).
    #[inline]
    pub fn pair_force(
        &self,
        mu_i: &Vec3,
        mu_dot_i: &Vec3,
        mu_j: &Vec3,
        mu_dot_j: &Vec3,
    ) -> Option<Vec3> {
        let z = mu_j - mu_i;
        if z.norm() >= self.r {
            return None;
        }
        let s = sigma_norm(&z, self.eps);
        let n_ij = z / (1.0 + self.eps * z.norm_squared()).sqrt(); // (3.17)
        let grad = gamma_alpha(s, self.d_alpha, self.r_alpha, self.h, self.c) * n_ij;
        let consensus = bump(s / self.r_alpha, self.h) * (mu_dot_j - mu_dot_i);
        Some(grad + consensus)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::PI;

    #[test]
    fn intersection_formulas_match_limits() {
        assert_eq!(disc_intersection_area(1.0, 1.0, 2.0), 0.0);
        assert!((disc_intersection_area(1.0, 0.5, 0.2) - PI * 0.25).abs() < 1e-12);
        // two unit discs at distance 1: 2π/3 − √3/2
        let lens = 2.0 * PI / 3.0 - 3f64.sqrt() / 2.0;
        assert!((disc_intersection_area(1.0, 1.0, 1.0) - lens).abs() < 1e-12);
        // two unit balls at distance 1: 5π/12
        assert!((ball_intersection_volume(1.0, 1.0, 1.0) - 5.0 * PI / 12.0).abs() < 1e-12);
        assert!((ball_intersection_volume(1.0, 1.0, 1e-9) - 4.0 / 3.0 * PI).abs() < 1e-6);
        assert_eq!(ball_intersection_volume(1.0, 2.0, 3.0), 0.0);
    }

    #[test]
    fn abstraction_of_a_square_and_the_metric() {
        // 4 robots on the unit square: μ = (0.5, 0.5), σ = 0.5, disc radius √2
        let p = [
            Vec3::new(0.0, 0.0, 0.0),
            Vec3::new(1.0, 0.0, 0.0),
            Vec3::new(1.0, 1.0, 0.0),
            Vec3::new(0.0, 1.0, 0.0),
        ];
        let g = [GroupId(0); 4];
        let a = abstractions(&p, &g, &[true; 4], 2);
        let s = a[0].unwrap();
        assert_eq!(s.mu, Vec3::new(0.5, 0.5, 0.0));
        assert!((s.sigma - 0.5).abs() < 1e-15);
        assert!((s.radius() - 2f64.sqrt()).abs() < 1e-15);
        // a second group far away does not intersect; a dead robot does not count
        let mut p2 = p.to_vec();
        p2.extend(p.iter().map(|q| q + Vec3::new(10.0, 0.0, 0.0)));
        p2.push(Vec3::new(0.5, 0.5, 0.0));
        let mut g2 = vec![GroupId(0); 4];
        g2.extend([GroupId(1); 5]);
        let mut alive = vec![true; 9];
        assert!(disc_intersection(&p2, &g2, &alive, 2) > 0.0);
        alive[8] = false;
        assert_eq!(disc_intersection(&p2, &g2, &alive, 2), 0.0);
    }

    #[test]
    fn potential_profile_is_olfati_saber() {
        let l = Lattice::new(1.0, 1.4, 0.3, 10.0, 0.1);
        assert!((gamma_alpha(l.d_alpha, l.d_alpha, l.r_alpha, l.h, l.c)).abs() < 1e-15);
        assert!(gamma_alpha(0.5 * l.d_alpha, l.d_alpha, l.r_alpha, l.h, l.c) < 0.0);
        assert!(gamma_alpha(1.1 * l.d_alpha, l.d_alpha, l.r_alpha, l.h, l.c) > 0.0);
        assert_eq!(gamma_alpha(l.r_alpha, l.d_alpha, l.r_alpha, l.h, l.c), 0.0);
        assert_eq!(bump(0.0, 0.3), 1.0);
        assert!((bump(0.65, 0.3) - 0.5).abs() < 1e-15);
        assert_eq!(bump(1.2, 0.3), 0.0);
        let z = Vec3::new(1.5, 0.0, 0.0);
        assert!(
            l.pair_force(&Vec3::zeros(), &Vec3::zeros(), &z, &Vec3::zeros())
                .is_none()
        );
        // the gradient term is −∇_μi of ψ_α(‖μ_j − μ_i‖_σ): check by central differences
        let mu_j = Vec3::new(0.7, 0.3, 0.0);
        let psi = |mu_i: Vec3| -> f64 {
            // ψ_α(s) = ∫_{d_α}^{s} γ_α: Simpson's rule with many panels
            let s = sigma_norm(&(mu_j - mu_i), l.eps);
            let n = 2000;
            let h = (s - l.d_alpha) / n as f64;
            let f = |x: f64| gamma_alpha(x, l.d_alpha, l.r_alpha, l.h, l.c);
            let mut acc = f(l.d_alpha) + f(s);
            for k in 1..n {
                acc += f(l.d_alpha + k as f64 * h) * if k % 2 == 1 { 4.0 } else { 2.0 };
            }
            acc * h / 3.0
        };
        let mu_i = Vec3::new(0.1, -0.2, 0.0);
        let f = l
            .pair_force(&mu_i, &Vec3::zeros(), &mu_j, &Vec3::zeros())
            .unwrap();
        let e = 1e-5;
        for k in 0..2 {
            let mut a = mu_i;
            let mut b = mu_i;
            a[k] += e;
            b[k] -= e;
            let grad = (psi(a) - psi(b)) / (2.0 * e);
            assert!((f[k] + grad).abs() < 1e-6, "{k}: {} vs {}", f[k], -grad);
        }
    }
}
