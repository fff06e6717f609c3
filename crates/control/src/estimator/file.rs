//! The `[controller]` table of a scenario for the estimator controller, and its validation.

use super::{EstimatorParams, FixedTime, fiedler_lower_bound};
use crate::abstraction::SigmaDes;
use crate::registry::{Invalid, ScenarioCtx};
use serde::{Deserialize, Serialize};

/// The estimator controller's parameters as written in a scenario file. Only `robot_radius`
/// is required; `d` defaults to 0.8 R_com and `r` to 1.4 d (Sec. 5.1.2, see the module docs).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EstimatorFile {
    #[serde(default = "d_dims")]
    pub dims: u8,
    #[serde(default)]
    pub d: Option<f64>,
    #[serde(default)]
    pub r: Option<f64>,
    #[serde(default = "d_h")]
    pub h: f64,
    #[serde(default = "d_c")]
    pub c: f64,
    #[serde(default = "d_eps")]
    pub epsilon: f64,
    #[serde(default)]
    pub sigma_des: Option<f64>,
    #[serde(default = "d_fraction")]
    pub sigma_des_fraction: f64,
    /// Sec. 5.1.2: k1 = 3, k2 = 5.
    #[serde(default = "d_k1")]
    pub k1: f64,
    #[serde(default = "d_k2")]
    pub k2: f64,
    pub robot_radius: f64,
    /// (3.56): α, β and the exponents m/n, p/q.
    #[serde(default = "d_alpha")]
    pub alpha: f64,
    #[serde(default = "d_alpha")]
    pub beta: f64,
    #[serde(default = "d_m")]
    pub m: u32,
    #[serde(default = "d_n")]
    pub n: u32,
    #[serde(default = "d_p")]
    pub p: u32,
    #[serde(default = "d_n")]
    pub q: u32,
    /// h of the discrete protocol; thesis 0.01.
    #[serde(default = "d_step")]
    pub consensus_step: f64,
    /// N̄_j; default the largest group.
    #[serde(default)]
    pub group_size_bound: Option<u32>,
    /// Lower bound on λ₂; default Fiedler's 2(1 − cos(π/N̄_j)).
    #[serde(default)]
    pub lambda2: Option<f64>,
    /// Per stage; default (3.57).
    #[serde(default)]
    pub t_max: Option<f64>,
    /// K; default 1 + 2⌈T_max/consensus_step⌉.
    #[serde(default)]
    pub rounds_per_tick: Option<u32>,
    #[serde(default = "d_true")]
    pub limiter: bool,
    #[serde(default)]
    pub oracle: bool,
    #[serde(default = "d_true")]
    pub telemetry: bool,
    #[serde(default)]
    pub extrapolate: bool,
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
    super::DEFAULT_K2
}
fn d_alpha() -> f64 {
    FixedTime::default().alpha
}
fn d_m() -> u32 {
    FixedTime::default().m
}
fn d_n() -> u32 {
    FixedTime::default().n
}
fn d_p() -> u32 {
    FixedTime::default().p
}
fn d_step() -> f64 {
    0.01
}
fn d_true() -> bool {
    true
}
fn d_age() -> u32 {
    3
}

impl EstimatorFile {
    /// The defaults with the one required value.
    pub fn new(robot_radius: f64) -> Self {
        Self {
            dims: d_dims(),
            d: None,
            r: None,
            h: d_h(),
            c: d_c(),
            epsilon: d_eps(),
            sigma_des: None,
            sigma_des_fraction: d_fraction(),
            k1: d_k1(),
            k2: d_k2(),
            robot_radius,
            alpha: d_alpha(),
            beta: d_alpha(),
            m: d_m(),
            n: d_n(),
            p: d_p(),
            q: d_n(),
            consensus_step: d_step(),
            group_size_bound: None,
            lambda2: None,
            t_max: None,
            rounds_per_tick: None,
            limiter: true,
            oracle: false,
            telemetry: true,
            extrapolate: false,
            max_message_age: d_age(),
        }
    }
}

fn bad(field: &str, value: impl std::fmt::Display, constraint: impl Into<String>) -> Invalid {
    Invalid::new(field, value, constraint)
}

fn finite_pos(field: &str, v: f64) -> Result<(), Invalid> {
    if !v.is_finite() || v <= 0.0 {
        return Err(bad(field, v, "must be finite and > 0"));
    }
    Ok(())
}

fn odd(field: &str, v: u32) -> Result<(), Invalid> {
    if v == 0 || v % 2 == 0 {
        return Err(bad(field, v, "must be an odd positive integer (eq. 3.56)"));
    }
    Ok(())
}

/// Most protocol steps per stage accepted (a tick would take millions of rounds).
pub const MAX_STEPS_PER_STAGE: u32 = 1_000_000;

impl EstimatorFile {
    /// Check the section against the swarm.
    ///
    /// Refused (field, constraint): non-finite or non-positive d, r ≤ d, h ∉ (0, 1), c, ε,
    /// k1, k2 ≤ 0; σ_des ≥ d²/(4N_j) (3.29) or fraction ∉ (0, 1); `robot_radius` < 0;
    /// `dims` ∉ {2, 3}; a group of fewer than 2 robots (σ ≡ 0); α, β ≤ 0; m, n, p, q not odd
    /// positive, m ≤ n or p ≥ q (3.56); `consensus_step` ≤ 0; `group_size_bound` below the
    /// largest group; `lambda2` ∉ (0, N̄_j]; `t_max` below the bound (3.57) for these gains,
    /// N̄_j and λ₂; ⌈T_max/step⌉ > [`MAX_STEPS_PER_STAGE`]; `rounds_per_tick` = 0;
    /// `max_message_age` = 0.
    pub fn validate(&self, ctx: &ScenarioCtx<'_>) -> Result<EstimatorParams, Invalid> {
        let f = self;
        let sizes = ctx.group_sizes;
        f.check_dims_groups(sizes)?;
        let (d, r) = f.check_potential(ctx.comm_radius)?;
        let n_max = *sizes.iter().max().unwrap_or(&2);
        let sigma_des = f.check_sigma_des(d, n_max)?;
        f.check_robot_radius()?;
        let gains = f.check_consensus_gains()?;
        let (n_bound, lambda2, t_max) = f.check_stage(&gains, n_max)?;
        let (n_s, k) = f.check_rounds_and_age(t_max)?;
        Ok(EstimatorParams {
            dims: f.dims,
            d,
            r,
            h: f.h,
            c: f.c,
            epsilon: f.epsilon,
            sigma_des,
            k1: f.k1,
            k2: f.k2,
            robot_radius: f.robot_radius,
            consensus: gains,
            consensus_step: f.consensus_step,
            group_size_bound: n_bound,
            lambda2,
            t_max,
            steps_per_stage: n_s,
            rounds_per_tick: k,
            limiter: f.limiter,
            oracle: f.oracle,
            telemetry: f.telemetry,
            extrapolate: f.extrapolate,
            max_message_age: f.max_message_age,
            substeps: ctx.integrator.substeps,
            max_speed: ctx.integrator.max_speed,
        })
    }

    /// `dims` ∈ {2, 3}, at least one group and ≥ 2 robots in each.
    fn check_dims_groups(&self, sizes: &[u32]) -> Result<(), Invalid> {
        let f = self;
        if f.dims != 2 && f.dims != 3 {
            return Err(bad("controller.dims", f.dims, "must be 2 or 3"));
        }
        if sizes.is_empty() {
            return Err(bad("group_sizes", "[]", "needs at least one group"));
        }
        if let Some((j, &n)) = sizes.iter().enumerate().find(|(_, n)| **n < 2) {
            return Err(bad(
                "group_sizes",
                format!("group {j}: {n}"),
                "every group needs ≥ 2 robots (σ_j ≡ 0 makes eq. 3.51 singular)",
            ));
        }
        Ok(())
    }

    /// The potential's d, r, h, c, ε and the gains k1, k2; returns (d, r) with their defaults.
    fn check_potential(&self, comm_radius: f64) -> Result<(f64, f64), Invalid> {
        let f = self;
        let d = f.d.unwrap_or(0.8 * comm_radius);
        finite_pos("controller.d", d)?;
        let r = f.r.unwrap_or(1.4 * d);
        if !r.is_finite() || r <= d {
            return Err(bad(
                "controller.r",
                r,
                format!("must be finite and > d = {d}"),
            ));
        }
        if !f.h.is_finite() || f.h <= 0.0 || f.h >= 1.0 {
            return Err(bad("controller.h", f.h, "must be in (0, 1) (eq. 3.15)"));
        }
        finite_pos("controller.c", f.c)?;
        finite_pos("controller.epsilon", f.epsilon)?;
        finite_pos("controller.k1", f.k1)?;
        finite_pos("controller.k2", f.k2)?;
        Ok((d, r))
    }

    /// σ_des below d²/(4N_j) for the largest group (3.29), or a fraction in (0, 1).
    fn check_sigma_des(&self, d: f64, n_max: u32) -> Result<SigmaDes, Invalid> {
        let f = self;
        Ok(match f.sigma_des {
            Some(s) => {
                finite_pos("controller.sigma_des", s)?;
                let bound = d * d / (4.0 * f64::from(n_max));
                if s >= bound {
                    return Err(bad(
                        "controller.sigma_des",
                        s,
                        format!("must be < d²/(4 N_j) = {bound} for the largest group, eq. 3.29"),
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
                        "must be in (0, 1) (eq. 3.29)",
                    ));
                }
                SigmaDes::Fraction(fr)
            }
        })
    }

    /// `robot_radius` finite and ≥ 0.
    fn check_robot_radius(&self) -> Result<(), Invalid> {
        if !self.robot_radius.is_finite() || self.robot_radius < 0.0 {
            return Err(bad(
                "controller.robot_radius",
                self.robot_radius,
                "must be finite and ≥ 0",
            ));
        }
        Ok(())
    }

    /// α, β > 0, m, n, p, q odd positive with m > n and p < q (3.56); returns the gains.
    fn check_consensus_gains(&self) -> Result<FixedTime, Invalid> {
        let f = self;
        finite_pos("controller.alpha", f.alpha)?;
        finite_pos("controller.beta", f.beta)?;
        for (name, v) in [("m", f.m), ("n", f.n), ("p", f.p), ("q", f.q)] {
            odd(&format!("controller.{name}"), v)?;
        }
        if f.m <= f.n {
            return Err(bad(
                "controller.m",
                f.m,
                format!("must be > n = {} (m/n > 1, eq. 3.56)", f.n),
            ));
        }
        if f.p >= f.q {
            return Err(bad(
                "controller.p",
                f.p,
                format!("must be < q = {} (p/q < 1, eq. 3.56)", f.q),
            ));
        }
        Ok(FixedTime {
            alpha: f.alpha,
            beta: f.beta,
            m: f.m,
            n: f.n,
            p: f.p,
            q: f.q,
        })
    }

    /// The step, N̄_j, λ₂ and T_max (3.57) with its step count; returns (N̄_j, λ₂, T_max).
    fn check_stage(&self, gains: &FixedTime, n_max: u32) -> Result<(u32, f64, f64), Invalid> {
        let f = self;
        finite_pos("controller.consensus_step", f.consensus_step)?;
        let n_bound = f.group_size_bound.unwrap_or(n_max);
        if n_bound < n_max {
            return Err(bad(
                "controller.group_size_bound",
                n_bound,
                format!("must be ≥ the largest group's size {n_max} (an upper bound on N_j)"),
            ));
        }
        let lambda2 = f.lambda2.unwrap_or_else(|| fiedler_lower_bound(n_bound));
        if !lambda2.is_finite() || lambda2 <= 0.0 || lambda2 > f64::from(n_bound) {
            return Err(bad(
                "controller.lambda2",
                lambda2,
                format!(
                    "must be in (0, N̄_j = {n_bound}] (a lower bound on λ₂ of a connected graph)"
                ),
            ));
        }
        let need = gains.t_max(n_bound, lambda2);
        let t_max = f.t_max.unwrap_or(need);
        if !t_max.is_finite() || t_max < need * (1.0 - 1e-12) {
            return Err(bad(
                "controller.t_max",
                t_max,
                format!(
                    "must be ≥ {need} (eq. 3.57 with N̄_j = {n_bound}, λ₂ ≥ {lambda2}, \
                     α = {}, β = {}, p/q = {}/{})",
                    f.alpha, f.beta, f.p, f.q
                ),
            ));
        }
        let steps = (t_max / f.consensus_step).ceil();
        if steps > f64::from(MAX_STEPS_PER_STAGE) {
            return Err(bad(
                "controller.t_max",
                t_max,
                format!(
                    "needs {steps} steps of {} per stage, more than {MAX_STEPS_PER_STAGE}",
                    f.consensus_step
                ),
            ));
        }
        Ok((n_bound, lambda2, t_max))
    }

    /// Rounds per tick ≥ 1 and a message age ≥ 1; returns (steps per stage, rounds per tick).
    fn check_rounds_and_age(&self, t_max: f64) -> Result<(u32, u32), Invalid> {
        let f = self;
        let (n_s, k_default) = EstimatorParams::default_rounds(t_max, f.consensus_step);
        let k = f.rounds_per_tick.unwrap_or(k_default);
        if k == 0 {
            return Err(bad(
                "controller.rounds_per_tick",
                0,
                "must be ≥ 1 (1: the consensus rides on the step broadcasts)",
            ));
        }
        if f.max_message_age == 0 {
            return Err(bad("controller.max_message_age", 0, "must be ≥ 1 tick"));
        }
        Ok((n_s, k))
    }
}
