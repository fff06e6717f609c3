//! The `[controller]` table of a scenario file for the abstraction controller, and its
//! validation into [`AbstractionParams`].

use super::{AbstractionParams, Dissipation, SigmaDes};
use serde::{Deserialize, Serialize};

/// The abstraction controller's parameters as written in a scenario file. Every field but `d`
/// and `robot_radius` has a default (Sec. 5.1.1's potential; gains k1 = 3, k2 = 1).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AbstractionFile {
    /// 2 or 3.
    #[serde(default = "d_dims")]
    pub dims: u8,
    /// Lattice distance d.
    pub d: f64,
    /// Potential cut-off r; default 1.4 d (Sec. 5.1.1).
    #[serde(default)]
    pub r: Option<f64>,
    #[serde(default = "d_h")]
    pub h: f64,
    #[serde(default = "d_c")]
    pub c: f64,
    /// ε of the σ-norm (3.11).
    #[serde(default = "d_eps")]
    pub epsilon: f64,
    /// A fixed σ_des for every group; when absent, σ_j^des = sigma_des_fraction · d²/(4N_j).
    #[serde(default)]
    pub sigma_des: Option<f64>,
    #[serde(default = "d_fraction")]
    pub sigma_des_fraction: f64,
    /// k1, k2 of (3.30). Sec. 5.1.1 uses 25 and 0.05 (very slow spread, see the module docs).
    #[serde(default = "d_k1")]
    pub k1: f64,
    #[serde(default = "d_k2")]
    pub k2: f64,
    /// R_b.
    pub robot_radius: f64,
    /// δ of (3.36); default 2 R_b.
    #[serde(default)]
    pub delta: Option<f64>,
    #[serde(default = "d_dissipation")]
    pub dissipation: Dissipation,
    #[serde(default = "d_one")]
    pub dissipation_gain: f64,
    #[serde(default = "d_penalty")]
    pub slack_penalty: f64,
    #[serde(default = "d_age")]
    pub max_message_age: u32,
}

fn d_dims() -> u8 {
    2
}
fn d_h() -> f64 {
    0.3
}
fn d_c() -> f64 {
    10.0
}
/// The thesis gives no ε; 0.5 is the author's Robotarium script's (`seg_v70.m` of
/// `swarms_segregation_abstraction`), docs/controllers.md.
fn d_eps() -> f64 {
    0.5
}
fn d_fraction() -> f64 {
    0.9
}
fn d_k1() -> f64 {
    3.0
}
fn d_k2() -> f64 {
    1.0
}
fn d_dissipation() -> Dissipation {
    Dissipation::Predicted
}
fn d_one() -> f64 {
    1.0
}
fn d_penalty() -> f64 {
    1e6
}
fn d_age() -> u32 {
    3
}

impl AbstractionFile {
    /// The defaults with the two required values.
    pub fn new(d: f64, robot_radius: f64) -> Self {
        Self {
            dims: d_dims(),
            d,
            r: None,
            h: d_h(),
            c: d_c(),
            epsilon: d_eps(),
            sigma_des: None,
            sigma_des_fraction: d_fraction(),
            k1: d_k1(),
            k2: d_k2(),
            robot_radius,
            delta: None,
            dissipation: d_dissipation(),
            dissipation_gain: d_one(),
            slack_penalty: d_penalty(),
            max_message_age: d_age(),
        }
    }
}

pub use crate::registry::Invalid;

fn bad(field: &str, value: impl std::fmt::Display, constraint: impl Into<String>) -> Invalid {
    Invalid::new(field, value, constraint)
}

fn finite_pos(field: &str, v: f64) -> Result<(), Invalid> {
    if !v.is_finite() {
        return Err(bad(field, v, "must be finite"));
    }
    if v <= 0.0 {
        return Err(bad(field, v, "must be > 0"));
    }
    Ok(())
}

/// Check `file` against the swarm (`group_sizes`, one entry per group) and the tick `dt`.
///
/// Refused (field, constraint):
/// * non-finite values anywhere; `dt` ≤ 0;
/// * `controller.dims` ∉ {2, 3};
/// * `controller.d` ≤ 0; `controller.r` ≤ d (the cut-off must exceed the lattice distance,
///   Lemma 1 asks d < r < √3 d); `controller.h` ∉ (0, 1); `controller.c`, `controller.epsilon`
///   ≤ 0;
/// * `controller.sigma_des` ≤ 0 or ≥ d²/(4N_j) for some group (3.29);
///   `controller.sigma_des_fraction` ∉ (0, 1);
/// * `controller.k1`, `controller.k2` ≤ 0 (Theorem 1 (iv): s² + k1 s + k2 Hurwitz);
/// * unstable at dt: the tick map of σ̈ = −k1 σ̇ − k2(σ − σ_des) under the engine's
///   semi-implicit Euler, v' = v + dt(−k1 v − k2 x), x' = x + dt v', has det = 1 − k1 dt and
///   trace = 2 − k1 dt − k2 dt²; by Jury's test it is stable iff k1 dt < 2 and
///   2 k1 dt + k2 dt² < 4 (field `controller.k1`, resp. `controller.k2`);
/// * `dt`: the velocity consensus of (3.16) is a Laplacian over at most M groups with weights
///   ≤ 1, largest eigenvalue ≤ M; stepping it explicitly needs dt · M < 2;
/// * `controller.robot_radius` < 0, or too large for the discs at σ_des: (a) N_j robots at
///   pairwise distance ≥ 2R_b have σ_j ≥ 2(N_j − 1)R_b²/N_j, so σ_j^des must be at least that;
///   (b) two neighbouring discs at lattice distance d leave a gap d − R_i − R_j
///   (R_j = √(N_j σ_j^des)), which must exceed 2R_b for the bodies of robots on the rims to
///   stay apart (with σ_des = 0.9 d²/(4N) the gap is ≈ 0.051 d, so R_b < 0.0257 d);
/// * `controller.delta` < 0; `controller.dissipation_gain` ∉ [0, 1];
///   `controller.slack_penalty` ≤ 0; `controller.max_message_age` = 0;
/// * `group_sizes`: empty, or a group of fewer than 2 robots (σ_j ≡ 0 makes Dφ_j Dφ_jᵀ
///   singular, 3.25).
///
/// `comm_radius` is accepted for uniformity with the other controllers and not used: this
/// controller talks on the range-free `Group` and `Global` channels.
pub fn validate(
    file: &AbstractionFile,
    comm_radius: f64,
    group_sizes: &[u32],
    dt: f64,
) -> Result<AbstractionParams, Invalid> {
    let _ = comm_radius;
    let f = file;
    check_dt_dims_groups(f, group_sizes, dt)?;
    let r = check_potential(f)?;
    let sigma_des = check_sigma_des(f, group_sizes)?;
    check_gains(f, group_sizes, dt)?;
    let (rb, delta) = check_radius_delta(f)?;
    let p = AbstractionParams {
        dims: f.dims,
        d: f.d,
        r,
        h: f.h,
        c: f.c,
        epsilon: f.epsilon,
        sigma_des,
        k1: f.k1,
        k2: f.k2,
        robot_radius: rb,
        delta,
        dissipation: f.dissipation,
        dissipation_gain: f.dissipation_gain,
        slack_penalty: f.slack_penalty,
        max_message_age: f.max_message_age,
        substeps: 1,
        max_speed: None,
    };
    check_radius_fits(&p, f.d, group_sizes)?;
    check_rest(f)?;
    Ok(p)
}

/// `dt` finite and > 0, `dims` ∈ {2, 3}, at least one group and ≥ 2 robots in each.
fn check_dt_dims_groups(f: &AbstractionFile, group_sizes: &[u32], dt: f64) -> Result<(), Invalid> {
    if !dt.is_finite() || dt <= 0.0 {
        return Err(bad("dt", dt, "must be finite and > 0"));
    }
    if f.dims != 2 && f.dims != 3 {
        return Err(bad("controller.dims", f.dims, "must be 2 or 3"));
    }
    if group_sizes.is_empty() {
        return Err(bad("group_sizes", "[]", "needs at least one group"));
    }
    if let Some((j, &n)) = group_sizes.iter().enumerate().find(|(_, n)| **n < 2) {
        return Err(bad(
            "group_sizes",
            format!("group {j}: {n}"),
            "every group needs ≥ 2 robots (σ_j ≡ 0 makes Dφ_j Dφ_jᵀ singular, eq. 3.25)",
        ));
    }
    Ok(())
}

/// The potential's d, r, h, c and ε; returns r (default 1.4 d).
fn check_potential(f: &AbstractionFile) -> Result<f64, Invalid> {
    finite_pos("controller.d", f.d)?;
    let r = f.r.unwrap_or(1.4 * f.d);
    if !r.is_finite() {
        return Err(bad("controller.r", r, "must be finite"));
    }
    if r <= f.d {
        return Err(bad(
            "controller.r",
            r,
            format!(
                "must be > d = {} (cut-off beyond the lattice distance; Lemma 1: d < r < √3 d)",
                f.d
            ),
        ));
    }
    if !f.h.is_finite() || f.h <= 0.0 || f.h >= 1.0 {
        return Err(bad(
            "controller.h",
            f.h,
            "must be in (0, 1) (bump function, eq. 3.15)",
        ));
    }
    finite_pos("controller.c", f.c)?;
    finite_pos("controller.epsilon", f.epsilon)?;
    Ok(r)
}

/// σ_des below d²/(4N_j) for the largest group (3.29), or a fraction in (0, 1).
fn check_sigma_des(f: &AbstractionFile, group_sizes: &[u32]) -> Result<SigmaDes, Invalid> {
    let n_max = *group_sizes.iter().max().unwrap_or(&2);
    Ok(match f.sigma_des {
        Some(s) => {
            finite_pos("controller.sigma_des", s)?;
            let bound = f.d * f.d / (4.0 * f64::from(n_max));
            if s >= bound {
                return Err(bad(
                    "controller.sigma_des",
                    s,
                    format!(
                        "must be < d²/(4 N_j) = {bound} for the largest group (N_j = {n_max}), eq. 3.29"
                    ),
                ));
            }
            SigmaDes::Fixed(s)
        }
        None => {
            let fr = f.sigma_des_fraction;
            if !fr.is_finite() || fr <= 0.0 || fr >= 1.0 {
                return Err(bad(
                    "controller.sigma_des_fraction",
                    fr,
                    "must be in (0, 1) (σ_des = fraction·d²/(4N_j) < d²/(4N_j), eq. 3.29)",
                ));
            }
            SigmaDes::Fraction(fr)
        }
    })
}

/// k1, k2 > 0, the σ loop stable at dt (Jury), and the velocity consensus stable (dt·M < 2).
fn check_gains(f: &AbstractionFile, group_sizes: &[u32], dt: f64) -> Result<(), Invalid> {
    finite_pos("controller.k1", f.k1)?;
    finite_pos("controller.k2", f.k2)?;
    if f.k1 * dt >= 2.0 {
        return Err(bad(
            "controller.k1",
            f.k1,
            format!(
                "k1·dt = {} must be < 2 (σ loop of eq. 3.30 unstable at dt = {dt})",
                f.k1 * dt
            ),
        ));
    }
    if 2.0 * f.k1 * dt + f.k2 * dt * dt >= 4.0 {
        return Err(bad(
            "controller.k2",
            f.k2,
            format!("2·k1·dt + k2·dt² must be < 4 (σ loop of eq. 3.30 unstable at dt = {dt})"),
        ));
    }
    let m = group_sizes.len() as f64;
    if dt * m >= 2.0 {
        return Err(bad(
            "dt",
            dt,
            format!(
                "dt·M = {} must be < 2 (velocity consensus of eq. 3.16 over M = {m} groups)",
                dt * m
            ),
        ));
    }
    Ok(())
}

/// R_b and δ finite and ≥ 0; returns (R_b, δ) with δ defaulting to 2 R_b.
fn check_radius_delta(f: &AbstractionFile) -> Result<(f64, f64), Invalid> {
    let rb = f.robot_radius;
    if !rb.is_finite() || rb < 0.0 {
        return Err(bad("controller.robot_radius", rb, "must be finite and ≥ 0"));
    }
    let delta = f.delta.unwrap_or(2.0 * rb);
    if !delta.is_finite() || delta < 0.0 {
        return Err(bad("controller.delta", delta, "must be finite and ≥ 0"));
    }
    Ok((rb, delta))
}

/// R_b small enough that (a) each group fits at σ_des and (b) neighbouring discs keep a gap.
fn check_radius_fits(p: &AbstractionParams, d: f64, group_sizes: &[u32]) -> Result<(), Invalid> {
    let rb = p.robot_radius;
    // (a) the robots of each group fit at σ_des
    for (j, &n) in group_sizes.iter().enumerate() {
        let sd = p.sigma_des_for(n);
        let need = 2.0 * f64::from(n - 1) / f64::from(n) * rb * rb;
        if sd < need {
            return Err(bad(
                "controller.robot_radius",
                rb,
                format!(
                    "group {j}: {n} robots of radius R_b cannot have σ = σ_des = {sd} \
                     (needs σ_des ≥ 2(N−1)R_b²/N = {need})"
                ),
            ));
        }
    }
    // (b) the gap between the two largest discs at σ_des, at lattice distance d
    let mut radii: Vec<f64> = group_sizes
        .iter()
        .map(|&n| (f64::from(n) * p.sigma_des_for(n)).sqrt())
        .collect();
    radii.sort_by(|a, b| b.total_cmp(a));
    let gap = d - radii[0] - radii.get(1).copied().unwrap_or(0.0);
    if group_sizes.len() > 1 && 2.0 * rb >= gap {
        return Err(bad(
            "controller.robot_radius",
            rb,
            format!(
                "2·R_b must be < the gap d − R_i − R_j = {gap} between neighbouring discs at \
                 σ_des (R_j = √(N_j σ_j^des)), or robots of two groups can touch at the lattice"
            ),
        ));
    }
    Ok(())
}

/// The dissipation gain in [0, 1], the slack penalty > 0 and a message age ≥ 1.
fn check_rest(f: &AbstractionFile) -> Result<(), Invalid> {
    if !f.dissipation_gain.is_finite() || !(0.0..=1.0).contains(&f.dissipation_gain) {
        return Err(bad(
            "controller.dissipation_gain",
            f.dissipation_gain,
            "must be in [0, 1] (fraction of the one-step dissipation, eq. 3.50)",
        ));
    }
    finite_pos("controller.slack_penalty", f.slack_penalty)?;
    if f.max_message_age == 0 {
        return Err(bad("controller.max_message_age", 0, "must be ≥ 1 tick"));
    }
    Ok(())
}

impl AbstractionFile {
    /// The registry's entry point: [`validate`], then the engine's integrator (sub-steps and
    /// speed limit) so that every robot predicts the broadcasts exactly.
    pub fn validate(
        &self,
        ctx: &crate::registry::ScenarioCtx<'_>,
    ) -> Result<AbstractionParams, Invalid> {
        Ok(validate(self, ctx.comm_radius, ctx.group_sizes, ctx.dt)?
            .with_integrator(&ctx.integrator))
    }
}
