//! One robot's side of the two-stage consensus estimator of Sec. 3.3.1 (Fig. 3.9): stage 1
//! averages the positions and velocities (consensus 1–4 in 2D, 1–6 in 3D), stage 2 the
//! auxiliary variables (3.58)–(3.60) built with the stage-1 result (consensus 5–7), each stage
//! run for `n_s` = ⌈T_max / consensus_step⌉ discrete steps of (3.56).
//!
//! The protocol is a state machine advanced once per *slot* (a communication round, or the
//! control step when there is a single round per tick, see [`crate::estimator`]). Every robot
//! runs the same schedule from tick 0, so the (epoch, stage, iteration) tags of the messages
//! agree between the robots of a group; a robot only combines values with the same tag.

use super::consensus::FixedTime;
use swarmseg_core::Vec3;

/// The consensus part of a message: the tag and the values of one stage.
#[derive(Clone, Copy, Debug, PartialEq, Default, serde::Serialize, serde::Deserialize)]
pub struct ConsensusPart {
    /// Restart count of the protocol.
    pub epoch: u32,
    /// 0: no consensus values; 1: (q, q̇) averages; 2: (3.58)–(3.60).
    pub stage: u8,
    /// Steps of the stage already taken by the values.
    pub iter: u32,
    /// Same-group neighbours the sender combined in its previous step (N̄ − 1 before any),
    /// for the Metropolis cap 1/(1 + max(deg_k, deg_l)) of an edge.
    pub deg: u32,
    /// Stage 1: q_x, q_y, [q_z,] q̇_x, q̇_y, [q̇_z]; stage 2: z̄_σ, z̄_σ̇, z̄_σ'.
    pub z: [f64; 6],
}

/// A converged estimate of the robot's own group's abstraction and the derivatives (3.51)
/// needs, with the tick of the snapshot it was computed from.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct Estimate {
    pub mu: Vec3,
    pub mu_dot: Vec3,
    pub sigma: f64,
    pub sigma_dot: f64,
    pub sigma_prime: f64,
    /// Tick at which the positions and velocities that were averaged were measured.
    pub tick: u64,
}

/// The protocol state of one robot.
#[derive(Clone, Debug)]
pub struct Protocol {
    pub gains: FixedTime,
    pub h: f64,
    /// Cap of one edge's step (fraction of the disagreement), None = literal Euler.
    pub limit: bool,
    /// N̄ − 1, the degree assumed before a step has counted the neighbours.
    pub max_deg: u32,
    prev_deg: u32,
    /// Steps per stage.
    pub n_s: u32,
    pub dims: u8,
    epoch: u32,
    stage: u8,
    iter: u32,
    /// Next slot starts a new epoch (snapshot and stage-1 values).
    pending: bool,
    /// Joined a group in the middle of an epoch: keeps the schedule, sends and uses nothing.
    muted: bool,
    z: [f64; 6],
    q0: Vec3,
    v0: Vec3,
    tick0: u64,
    mu1: Vec3,
    mu_dot1: Vec3,
    latched: Option<Estimate>,
    /// Neighbours combined in the last step, and its sum over the epoch so far.
    pub last_neighbours: u32,
    pub completed: u64,
}

impl Protocol {
    pub fn new(gains: FixedTime, h: f64, limit: bool, n_bound: u32, n_s: u32, dims: u8) -> Self {
        Self {
            gains,
            h,
            limit,
            max_deg: n_bound.max(2) - 1,
            prev_deg: n_bound.max(2) - 1,
            n_s: n_s.max(1),
            dims,
            epoch: 0,
            stage: 0,
            iter: 0,
            pending: true,
            muted: false,
            z: [0.0; 6],
            q0: Vec3::zeros(),
            v0: Vec3::zeros(),
            tick0: 0,
            mu1: Vec3::zeros(),
            mu_dot1: Vec3::zeros(),
            latched: None,
            last_neighbours: 0,
            completed: 0,
        }
    }

    /// Values in the current stage.
    fn width(&self) -> usize {
        if self.stage == 1 {
            2 * self.dims as usize
        } else {
            3
        }
    }

    /// The last converged estimate.
    pub fn estimate(&self) -> Option<Estimate> {
        self.latched
    }

    /// The robot changed group: forget the estimate, sit out the rest of the epoch.
    pub fn regroup(&mut self) {
        self.latched = None;
        if !self.pending {
            self.muted = true;
        }
    }

    fn part(&self) -> Option<ConsensusPart> {
        (!self.muted && self.stage != 0).then_some(ConsensusPart {
            epoch: self.epoch,
            stage: self.stage,
            iter: self.iter,
            deg: self.prev_deg,
            z: self.z,
        })
    }

    /// One slot. `state` is the robot's measured (q, q̇) now; `nbrs` the consensus parts its
    /// same-group neighbours sent in the previous slot; `can_update` is false when the previous
    /// slot's messages cannot have arrived (round 0 of a tick): then the robot only re-sends.
    /// Returns what to broadcast (None: nothing this slot).
    pub fn slot<'a>(
        &mut self,
        tick: u64,
        q: Vec3,
        v: Vec3,
        can_update: bool,
        nbrs: impl Iterator<Item = &'a ConsensusPart>,
    ) -> Option<ConsensusPart> {
        if self.pending {
            self.pending = false;
            self.muted = false;
            self.stage = 1;
            self.iter = 0;
            self.prev_deg = self.max_deg;
            self.q0 = q;
            self.v0 = v;
            self.tick0 = tick;
            let d = self.dims as usize;
            self.z = [0.0; 6];
            for a in 0..d {
                self.z[a] = q[a];
                self.z[d + a] = v[a];
            }
            return self.part();
        }
        if !can_update {
            return self.part();
        }
        // one explicit Euler step of (3.56), every value of the stage at once
        let w = self.width();
        let mut dz = [0.0; 6];
        let mut used = 0;
        if !self.muted {
            for p in nbrs {
                if p.epoch != self.epoch || p.stage != self.stage || p.iter != self.iter {
                    continue;
                }
                used += 1;
                let cap = self
                    .limit
                    .then(|| 1.0 / (1.0 + f64::from(self.prev_deg.max(p.deg))));
                for a in 0..w {
                    dz[a] += self.gains.edge_step(p.z[a] - self.z[a], self.h, cap);
                }
            }
            for a in 0..w {
                self.z[a] += dz[a];
            }
            self.last_neighbours = used;
            self.prev_deg = used;
        }
        self.iter += 1;
        if self.iter < self.n_s {
            return self.part();
        }
        let d = self.dims as usize;
        if self.stage == 1 {
            // consensus 1–4 (1–6) done: μ̂, μ̂̇; start consensus 5–7 on (3.58)–(3.60)
            let mut mu = Vec3::zeros();
            let mut mu_dot = Vec3::zeros();
            for a in 0..d {
                mu[a] = self.z[a];
                mu_dot[a] = self.z[d + a];
            }
            self.mu1 = mu;
            self.mu_dot1 = mu_dot;
            let e = self.q0 - mu;
            self.z = [0.0; 6];
            self.z[0] = e.norm_squared(); // (3.58)
            self.z[1] = 2.0 * e.dot(&self.v0); // (3.59)
            self.z[2] = (self.v0 - mu_dot).norm_squared(); // (3.60)
            self.stage = 2;
            self.iter = 0;
            self.prev_deg = self.max_deg;
            self.part()
        } else {
            if !self.muted {
                self.latched = Some(Estimate {
                    mu: self.mu1,
                    mu_dot: self.mu_dot1,
                    sigma: self.z[0],
                    sigma_dot: self.z[1],
                    sigma_prime: self.z[2],
                    tick: self.tick0,
                });
                self.completed += 1;
            }
            self.epoch = self.epoch.wrapping_add(1);
            self.stage = 0;
            self.iter = 0;
            self.pending = true;
            None
        }
    }
}
