//! Radial segregation with virtual points (thesis Sec. 4.3, Alg. 4.2, eqs. 4.30–4.40).
//!
//! Robot i carries a virtual point z_i = q_i + δ_i, δ_i = r_i[cos θ_i, sin θ_i]. A consensus law
//! drives every z_i to one rendezvous point; the radius heuristic of Alg. 4.2 raises r_i in
//! steps of d until the groups sit on circles d, 2d, 3d … in hierarchy order; an angle law
//! spreads a group on its circle and makes every circle rotate at ω^d = k_ω / r_i.
//!
//! Radii are kept as integer levels λ_i (r_i = λ_i d): Alg. 4.2 only ever sets r_i to r_j,
//! r_j + d or r_k + d, so every radius is a multiple of d (proof of Theorem 3), and comparing
//! integers avoids float equality tests. See `docs/controllers.md` for the reading of the
//! garbled lines 18–25 of Alg. 4.2.

use crate::contract::{Action, Channel, Controller, Observation, StepCtx};
use crate::registry::{BuildCtx, ControllerKind, Invalid, KindInfo, Measure, Overlay, ScenarioCtx};
use serde::{Deserialize, Serialize};
use std::f64::consts::TAU;
use swarmseg_core::Vec3;

/// Which consensus law drives the virtual points (Sec. 4.3.4).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub enum RadialScenario {
    /// Scenario 1: eq. (4.33) over the fixed underlying topology.
    Topology,
    /// Scenario 2: eq. (4.34) with the reference point o as a fixed leader, neighbours by range
    /// (eq. 4.35).
    Reference { point: [f64; 2] },
}

/// Parameters of the radial controller, named as in thesis Sec. 5.2.2.1.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct RadialParams {
    /// d: radius step between group circles; must satisfy d < 0.5 R_com (eq. 4.36).
    pub d: f64,
    /// γ: velocity gain of the consensus (4.33)/(4.34).
    pub gamma: f64,
    /// k_p, k_d, k_β of the angle law (4.37).
    pub kp: f64,
    pub kd: f64,
    pub kbeta: f64,
    /// k_ω of the desired angular speed ω^d = k_ω / r_i (4.38).
    pub komega: f64,
    pub scenario: RadialScenario,
    /// Advance each neighbour's (z_j, ż_j) by one tick with its broadcast û_j before using it
    /// in the consensus (see `docs/controllers.md`, "Timing"). The thesis's law uses the
    /// neighbours' current states; a message is one tick old when it arrives.
    pub predict_neighbours: bool,
    /// Which reading of Alg. 4.2's memory lines 12–25 the heuristic follows.
    pub memory_rule: MemoryRule,
}

/// Two readings of the memory h_i^d of Alg. 4.2 (lines 12–25, garbled in our copy). Lines
/// 6–11 are the same in both.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum MemoryRule {
    /// The prose of Sec. 4.3.5 (the default): remember every robot of a higher group on an
    /// outer circle; a hit sets r_i = r_k + d (line 25).
    #[default]
    Listing,
    /// The author's Robotarium script (`radial_consensus_v104.m`, read for its rules only):
    /// remember a robot of a higher group only on the next circle out (r_j = r_i + d); a
    /// same-group neighbour at r_j ≥ r_i (not only r_j > r_i) empties the memory; a hit sets
    /// r_i = r_i + d.
    AuthorScript,
}

/// Most (group, level) pairs the memory h_i^d holds (see [`Memory`]).
pub const MEMORY_CAPACITY: usize = 32;

/// h_i^d of Alg. 4.2: what robot i has seen of robots of higher groups on outer circles, as
/// (group, level) pairs with at most one entry per group (the highest level seen). Fixed
/// capacity, so a message is plain data and costs no allocation. The groups and the levels are
/// kept in two arrays (196 bytes, not the 260 of (u16, u32) pairs with their padding): every
/// message carries a whole memory, copied and read by every receiver each tick.
///
/// Beside the entries, the lowest group among them (`u16::MAX` when empty), kept by every
/// way a memory is made (`insert`, `clear`, deserialising): lines 23–26 of Alg. 4.2 look in a
/// neighbour's memory only for groups below the receiver's, so a receiver whose group is at or
/// below that lowest one skips the scan (the usual case: a robot remembers only higher groups
/// than its own, and most neighbours share the receiver's group). It fills the byte of padding
/// after `len`: still 196 bytes, not on the wire.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[repr(C)]
pub struct Memory {
    len: u8,
    lowest: u16,
    groups: [u16; MEMORY_CAPACITY],
    levels: [u32; MEMORY_CAPACITY],
}

impl Default for Memory {
    fn default() -> Self {
        Self {
            len: 0,
            lowest: u16::MAX,
            groups: [0; MEMORY_CAPACITY],
            levels: [0; MEMORY_CAPACITY],
        }
    }
}

impl Memory {
    /// The (group, level) pairs, in insertion order.
    #[inline]
    pub fn entries(&self) -> impl ExactSizeIterator<Item = (u16, u32)> + '_ {
        let n = self.len as usize;
        self.groups[..n]
            .iter()
            .copied()
            .zip(self.levels[..n].iter().copied())
    }

    pub fn clear(&mut self) {
        self.len = 0;
        self.lowest = u16::MAX;
    }

    /// Whether some entry is of a group below `group` (the entries lines 23–26 of Alg. 4.2
    /// act on), from the lowest group kept beside them: no scan.
    #[inline]
    pub fn has_group_below(&self, group: u16) -> bool {
        self.lowest < group
    }

    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// h^d ← h^d ∪ {(h, λ)}, keeping the higher level when the group is already present.
    /// Returns false when the memory is full and the group is new (the pair is dropped).
    pub fn insert(&mut self, group: u16, level: u32) -> bool {
        let n = self.len as usize;
        if let Some(k) = self.groups[..n].iter().position(|&g| g == group) {
            self.levels[k] = self.levels[k].max(level);
            return true;
        }
        if n < MEMORY_CAPACITY {
            self.groups[n] = group;
            self.levels[n] = level;
            self.len += 1;
            self.lowest = self.lowest.min(group);
            true
        } else {
            false
        }
    }
}

impl Serialize for Memory {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        use serde::ser::SerializeSeq;
        let mut seq = s.serialize_seq(Some(self.len as usize))?;
        for e in self.entries() {
            seq.serialize_element(&e)?;
        }
        seq.end()
    }
}

impl<'de> Deserialize<'de> for Memory {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct V;
        impl<'de> serde::de::Visitor<'de> for V {
            type Value = Memory;
            fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                write!(f, "at most {MEMORY_CAPACITY} (group, level) pairs")
            }
            fn visit_seq<A: serde::de::SeqAccess<'de>>(
                self,
                mut seq: A,
            ) -> Result<Memory, A::Error> {
                let mut m = Memory::default();
                while let Some(e) = seq.next_element::<(u16, u32)>()? {
                    if m.len as usize == MEMORY_CAPACITY {
                        return Err(serde::de::Error::invalid_length(MEMORY_CAPACITY + 1, &self));
                    }
                    m.groups[m.len as usize] = e.0;
                    m.levels[m.len as usize] = e.1;
                    m.len += 1;
                    m.lowest = m.lowest.min(e.0);
                }
                Ok(m)
            }
        }
        d.deserialize_seq(V)
    }
}

/// What a radial robot broadcasts each tick (Alg. 4.2 line 3, plus the consensus state).
///
/// Laid out for the receivers (`repr(C)`, 272 bytes): the level and the group every
/// heuristic step reads first, the angles and the consensus state, then the memory (its length
/// first). Serialised as [`RadialMsgWire`], the fields in the order they have always had on the
/// wire (group, level, memory, θ, θ̇, z, ż, û).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(from = "RadialMsgWire", into = "RadialMsgWire")]
#[repr(C)]
pub struct RadialMsg {
    /// λ_i, with r_i = λ_i d
    pub level: u32,
    /// h_i
    pub group: u16,
    /// θ_i, θ̇_i (for the neighbour angles of eq. 4.39)
    pub theta: f64,
    pub theta_dot: f64,
    /// z_i, ż_i (for the consensus 4.33/4.34)
    pub z: [f64; 2],
    pub z_dot: [f64; 2],
    /// û_i of this tick (lets receivers advance z_i, ż_i by one tick)
    pub u_hat: [f64; 2],
    /// h_i^d
    pub memory: Memory,
}

/// [`RadialMsg`] in its serialised field order.
#[derive(Clone, Copy, Serialize, Deserialize)]
#[serde(rename = "RadialMsg")]
struct RadialMsgWire {
    group: u16,
    level: u32,
    memory: Memory,
    theta: f64,
    theta_dot: f64,
    z: [f64; 2],
    z_dot: [f64; 2],
    u_hat: [f64; 2],
}

impl From<RadialMsgWire> for RadialMsg {
    fn from(w: RadialMsgWire) -> Self {
        let RadialMsgWire {
            group,
            level,
            memory,
            theta,
            theta_dot,
            z,
            z_dot,
            u_hat,
        } = w;
        Self {
            level,
            group,
            theta,
            theta_dot,
            z,
            z_dot,
            u_hat,
            memory,
        }
    }
}

impl From<RadialMsg> for RadialMsgWire {
    fn from(m: RadialMsg) -> Self {
        let RadialMsg {
            level,
            group,
            theta,
            theta_dot,
            z,
            z_dot,
            u_hat,
            memory,
        } = m;
        Self {
            group,
            level,
            memory,
            theta,
            theta_dot,
            z,
            z_dot,
            u_hat,
        }
    }
}

/// One robot's radial controller state.
#[derive(Clone, Debug)]
pub struct Radial {
    pub params: RadialParams,
    group: u16,
    /// λ_i
    level: u32,
    /// h_i^d
    memory: Memory,
    /// θ_i, θ̇_i
    theta: f64,
    theta_dot: f64,
}

impl Radial {
    /// Alg. 4.2 line 1: h_i^d = ∅, r_i = d, and a random initial angle θ_i ∈ [0, 2π) drawn from
    /// the robot's own stream (Sec. 4.3.3).
    pub fn new(params: RadialParams, group: u16, rng: &mut impl rand::Rng) -> Self {
        Self {
            params,
            group,
            level: 1,
            memory: Memory::default(),
            theta: rng.random::<f64>() * TAU,
            theta_dot: 0.0,
        }
    }

    /// r_i
    pub fn radius(&self) -> f64 {
        f64::from(self.level) * self.params.d
    }

    pub fn level(&self) -> u32 {
        self.level
    }

    pub fn memory(&self) -> &Memory {
        &self.memory
    }

    pub fn theta(&self) -> f64 {
        self.theta
    }

    /// Alg. 4.2 lines 4–27 for one neighbour j in range, in the listing's order.
    #[inline]
    pub fn heuristic_step(&mut self, j: &RadialMsg) {
        let hi = self.group;
        // lines 6–11: j is of a lower group and not inside me → move one circle outside j
        if hi > j.group && j.level >= self.level {
            self.memory.clear();
            self.level = j.level + 1;
        }
        let author = self.params.memory_rule == MemoryRule::AuthorScript;
        // lines 12–17: same group, j is further out → adopt j's radius
        if hi == j.group && (j.level > self.level || (author && j.level == self.level)) {
            self.memory.clear();
            self.level = j.level;
        }
        // lines 18–22: j is of a higher group on an outer circle → remember (h_j, r_j)
        let outer = if author {
            j.level == self.level + 1
        } else {
            j.level > self.level
        };
        if j.group > hi && outer {
            self.memory.insert(j.group, j.level);
        }
        // lines 23–26: j remembers a robot k of a group lower than mine at or beyond my radius
        // (only entries of a group below mine can act: none, and the scan is skipped)
        if !j.memory.has_group_below(hi) {
            return;
        }
        if author {
            for (hk, lk) in j.memory.entries() {
                if hi > hk && self.level <= lk {
                    self.memory.clear();
                    self.level += 1;
                }
            }
        } else {
            // The listing's r_i = r_k + d, entry by entry, ends at (the highest such λ_k) + 1
            // if that λ_k ≥ λ_i, and leaves λ_i alone otherwise: a hit only raises λ_i, to
            // λ_k + 1 ≤ max + 1, and the entry of the highest λ_k is a hit unless λ_i is
            // already max + 1. So one branch-free maximum gives the same level and the same
            // memory (emptied iff some entry hits).
            let mut top = -1i64;
            for (hk, lk) in j.memory.entries() {
                let cand = if hi > hk { i64::from(lk) } else { -1 };
                top = top.max(cand);
            }
            if top >= i64::from(self.level) {
                self.memory.clear();
                self.level = top as u32 + 1;
            }
        }
    }

    /// θ̄_i and its rate from the same-group neighbours in range (eq. 4.39). Returns (0, 0)
    /// without such a neighbour.
    #[cfg(test)]
    fn neighbour_angle_error<'a>(
        &self,
        same_group: impl Iterator<Item = &'a RadialMsg>,
    ) -> (f64, f64) {
        let mut sides = Sides::default();
        for m in same_group {
            sides.add(self.theta, m);
        }
        sides.error(self.theta_dot)
    }
}

/// `x.rem_euclid(TAU)` bit for bit, without the `fmod` call when |x| < 2π (the usual case: an
/// angle in [0, 2π] plus one tick's turn, or the difference of two such angles), where
/// `x % TAU` is x exactly.
#[inline]
fn wrap_tau(x: f64) -> f64 {
    let r = if x.abs() < TAU { x } else { x % TAU };
    if r < 0.0 { r + TAU } else { r }
}

/// The nearest same-group neighbours on either side (eq. 4.39), gathered one message at a time:
/// θ̃_j = θ_j − θ_i wrapped into [0, 2π); Left = min θ̃, Right = max θ̃.
///
/// Both sides are set by the first neighbour taken, so one flag says whether there are any;
/// each side is then kept by a select, not a jump (whether a neighbour is the nearest so far
/// is a coin toss the branch predictor loses). The same values as an `Option` per side
/// updated when `rel < left` / `rel > right`, NaN included (a NaN angle is taken first, or
/// never after).
#[derive(Default)]
struct Sides {
    any: bool,
    left: (f64, f64),
    right: (f64, f64),
}

impl Sides {
    #[inline]
    fn add(&mut self, theta: f64, m: &RadialMsg) {
        let rel = wrap_tau(m.theta - theta);
        if rel == 0.0 {
            return; // coincident angle: neither left nor right
        }
        let first = !self.any;
        let new = (rel, m.theta_dot);
        self.left = if first | (rel < self.left.0) {
            new
        } else {
            self.left
        };
        self.right = if first | (rel > self.right.0) {
            new
        } else {
            self.right
        };
        self.any = true;
    }

    /// θ̄_i and its rate; (0, 0) without a neighbour on both sides.
    fn error(self, theta_dot: f64) -> (f64, f64) {
        if !self.any {
            return (0.0, 0.0);
        }
        let ((l, l_dot), (r, r_dot)) = (self.left, self.right);
        let bar = (l + r - TAU) / 2.0; // (4.39)
        let bar_dot = (l_dot + r_dot) / 2.0 - theta_dot;
        (bar, bar_dot)
    }
}

impl Controller for Radial {
    type Msg = RadialMsg;
    const COLUMNS: &'static [&'static str] = &["radius"];

    fn step(
        &mut self,
        ctx: &mut StepCtx<'_>,
        obs: &Observation<'_, RadialMsg>,
        out: &mut Action<RadialMsg>,
    ) {
        let p = self.params;
        // Alg. 4.2 lines 4–27: radius heuristics over the robots in range, and in the same
        // pass the same-group neighbours' angles of (4.39) (the heuristic changes neither the
        // group nor θ_i, so one pass sees what two would).
        let mut sides = Sides::default();
        for (_, m) in obs.inbox.on(Channel::Range) {
            self.heuristic_step(m);
            if m.group == self.group {
                sides.add(self.theta, m);
            }
        }
        let r = self.radius();

        // Angle control (4.37)–(4.39).
        let (bar, bar_dot) = sides.error(self.theta_dot);
        let omega_d = p.komega / r; // (4.38)
        let u_theta = p.kp * bar + p.kd * bar_dot + p.kbeta * (omega_d - self.theta_dot); // (4.37)

        // Virtual point z_i = q_i + δ_i and its velocity (Sec. 4.3.3).
        let (s, c) = self.theta.sin_cos();
        let q = obs.state.position;
        let v = obs.state.velocity;
        let z = [q.x + r * c, q.y + r * s];
        let z_dot = [v.x - r * self.theta_dot * s, v.y + r * self.theta_dot * c];

        // Consensus on the virtual points: û_i, (4.33) or (4.34).
        let mut u_hat = [0.0; 2];
        let (channel, leader) = match p.scenario {
            RadialScenario::Topology => (Channel::Topology, None),
            RadialScenario::Reference { point } => (Channel::Range, Some(point)),
        };
        if let Some(o) = leader {
            // −(z_i − o) − γ ż_i: the reference point as a fixed leader (4.34)
            for k in 0..2 {
                u_hat[k] -= (z[k] - o[k]) + p.gamma * z_dot[k];
            }
        }
        for (_, m) in obs.inbox.on(channel) {
            // −Σ a_ij [(z_i − z_j) + γ(ż_i − ż_j)], a_ij = 1 for a delivered neighbour
            for k in 0..2 {
                let (zj, zdj) = if p.predict_neighbours {
                    // the neighbour's state now: one semi-implicit Euler step of z̈_j = û_j
                    let zd = m.z_dot[k] + ctx.dt * m.u_hat[k];
                    (m.z[k] + ctx.dt * zd, zd)
                } else {
                    (m.z[k], m.z_dot[k])
                };
                u_hat[k] -= (z[k] - zj) + p.gamma * (z_dot[k] - zdj);
            }
        }

        // Complete law (4.40): u_i = û_i − δ̈_i with δ̈_i of (4.31) and θ̈_i = ũ_i.
        let td2 = self.theta_dot * self.theta_dot;
        let delta_dd = [-r * (u_theta * s + td2 * c), r * (u_theta * c - td2 * s)];
        out.accel = Vec3::new(u_hat[0] - delta_dd[0], u_hat[1] - delta_dd[1], 0.0);
        out.columns[0] = r;
        out.virtual_point = Some(Vec3::new(z[0], z[1], 0.0));

        let msg = RadialMsg {
            group: self.group,
            level: self.level,
            memory: self.memory,
            theta: self.theta,
            theta_dot: self.theta_dot,
            z,
            z_dot,
            u_hat,
        };
        if matches!(p.scenario, RadialScenario::Topology) {
            out.broadcast_on(&[Channel::Range, Channel::Topology], msg);
        } else {
            out.broadcast(Channel::Range, msg);
        }

        // θ̈_i = ũ_i, integrated like the body (semi-implicit Euler over the tick).
        self.theta_dot += u_theta * ctx.dt;
        self.theta = wrap_tau(self.theta + self.theta_dot * ctx.dt);
    }

    /// A robot that changes group starts over as a new member would (Alg. 4.2 line 1):
    /// r_i = d, h_i^d = ∅. Radii never decrease under Alg. 4.2, so keeping the old radius could
    /// leave a robot that moved to a lower group outside its circle for ever.
    fn regroup(&mut self, group: swarmseg_core::GroupId) {
        self.group = group.0;
        self.level = 1;
        self.memory.clear();
    }
}

#[cfg(test)]
mod tests;

/// `[controller] kind = "radial"`: thesis Sec. 4.3. `scenario = 1` (fixed topology, eq. 4.33)
/// or `2` (reference point, eq. 4.34).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RadialFile {
    pub scenario: u8,
    pub d: f64,
    pub gamma: f64,
    pub kp: f64,
    pub kd: f64,
    pub komega: f64,
    pub kbeta: f64,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub reference_point: Option<[f64; 2]>,
    /// Advance neighbours' virtual points by one tick before the consensus (default true;
    /// `docs/controllers.md`, "Timing").
    #[serde(default = "yes")]
    pub predict_neighbours: bool,
    /// `"listing"` (default) or `"author_script"`: see [`MemoryRule`].
    #[serde(default, skip_serializing_if = "is_listing")]
    pub memory_rule: MemoryRule,
}

fn is_listing(r: &MemoryRule) -> bool {
    *r == MemoryRule::Listing
}

fn yes() -> bool {
    true
}

impl RadialParams {
    /// The largest eigenvalue λ of the consensus matrix for which the stepped virtual-point
    /// consensus (4.33)/(4.34) at step `dt` is stable. Each eigenmode (λ of L, or of L + I with
    /// the reference point as a fixed leader) follows z̈ = −λ(z + γż); one semi-implicit Euler
    /// tick, v' = v − dt·λ(z + γv), z' = z + dt·v', has trace 2 − dtγλ − dt²λ and determinant
    /// 1 − dtγλ, and Jury's test gives stability iff dtγλ < 2 and 2dtγλ + dt²λ < 4. The second
    /// binds: λ < 4 / (2dtγ + dt²). (With `predict_neighbours` off, neighbours are one tick
    /// old and the margin is smaller.)
    pub fn consensus_lambda_limit(&self, dt: f64) -> f64 {
        4.0 / (2.0 * dt * self.gamma + dt * dt)
    }

    /// Warnings: the gains unstable at the scenario's step ([`RadialParams::stability_warnings`]),
    /// and more groups than the memory h_i^d can hold: a robot of the lowest group may meet
    /// every higher group on outer circles, G − 1 of them, and from the 33rd on their pairs
    /// are dropped ([`MEMORY_CAPACITY`]), which Alg. 4.2 (an unbounded set) never does.
    pub fn warnings(&self, ctx: &crate::registry::WarnCtx) -> Vec<String> {
        let mut w = self.stability_warnings(ctx);
        if ctx.groups > MEMORY_CAPACITY + 1 {
            w.push(format!(
                "{} groups: a radial robot's memory h_i^d holds at most {MEMORY_CAPACITY} \
                 (group, level) pairs, so a robot that has seen more than {MEMORY_CAPACITY} \
                 higher groups on outer circles drops the pairs beyond (Alg. 4.2 keeps them \
                 all), and the run may part from the algorithm's from then on; up to {} groups \
                 it never fills (docs/controllers.md, \"Memory representation\")",
                ctx.groups,
                MEMORY_CAPACITY + 1
            ));
        }
        w
    }

    /// A warning when the gains are unstable at the scenario's step: for Scenario 1 from the
    /// fixed topology's λ_max(L), for Scenario 2 from the worst case of the range graph, every
    /// robot within R_com of every other (λ_max(L + I) = N + 1).
    fn stability_warnings(&self, ctx: &crate::registry::WarnCtx) -> Vec<String> {
        let (limit, rule) = match ctx.command_gain {
            None => {
                let limit = self.consensus_lambda_limit(ctx.dt);
                let rule = format!(
                    "the stepped consensus is stable only while λ_max < 4/(2·dt·γ + dt²) = \
                     {limit:.3} (docs/controllers.md, \"Stability of the stepped consensus\"); \
                     lower dt or controller.gamma"
                );
                (limit, rule)
            }
            Some(g) => {
                // the velocity-command step (docs/controllers.md, "The velocity-command step")
                let dt = ctx.dt;
                let limit = 2.0 * (1.0 + g) / (g * (2.0 * dt * self.gamma + dt * dt));
                let rule = format!(
                    "the velocity-command step with physics.command_gain g = {g} is stable only \
                     while λ_max < 2(1 + g)/(g·(2·dt·γ + dt²)) = {limit:.3} (docs/controllers.md, \
                     \"The velocity-command step\"); beyond it the speed cap bounds a chatter; \
                     lower dt or controller.gamma"
                );
                (limit, rule)
            }
        };
        match self.scenario {
            RadialScenario::Topology => match ctx.topology_lambda_max {
                Some(lam) if lam >= limit => vec![format!(
                    "controller.gamma = {} with dt = {}: the consensus (4.33) over the fixed \
                     topology is unstable: λ_max(L) = {lam:.3}; {rule}",
                    self.gamma, ctx.dt
                )],
                _ => Vec::new(),
            },
            RadialScenario::Reference { .. } => {
                // k robots all within range of one another give λ_max(L + I) = k + 1
                let k = (limit - 1.0).ceil().max(1.0) as usize;
                if ctx.robots >= k {
                    vec![format!(
                        "controller.gamma = {} with dt = {}: the consensus (4.34) may become \
                         unstable once {k} or more of the {} robots are within comm_radius of \
                         one another (λ_max(L + I) = k + 1); {rule}",
                        self.gamma, ctx.dt, ctx.robots
                    )]
                } else {
                    Vec::new()
                }
            }
        }
    }
}

impl RadialFile {
    /// Positive gains, d < 0.5 R_com (eq. 4.36), and a scenario number with its reference point.
    pub fn validate(&self, ctx: &ScenarioCtx<'_>) -> Result<RadialParams, Invalid> {
        for (name, v) in [
            ("gamma", self.gamma),
            ("kp", self.kp),
            ("kd", self.kd),
            ("komega", self.komega),
            ("kbeta", self.kbeta),
            ("d", self.d),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(Invalid::new(
                    format!("controller.{name}"),
                    v,
                    "must be > 0 (thesis Sec. 4.3: positive gains)",
                ));
            }
        }
        if self.d >= 0.5 * ctx.comm_radius {
            return Err(Invalid::new(
                "controller.d",
                self.d,
                format!(
                    "must be < 0.5·comm_radius = {} (thesis eq. 4.36)",
                    0.5 * ctx.comm_radius
                ),
            ));
        }
        let scenario = match (self.scenario, self.reference_point) {
            (1, None) => RadialScenario::Topology,
            (1, Some(p)) => {
                return Err(Invalid::new(
                    "controller.reference_point",
                    format!("{p:?}"),
                    "is only used by scenario = 2 (Scenario 1 has no reference point, Sec. 4.3.4.1)",
                ));
            }
            (2, p) => RadialScenario::Reference {
                point: p.unwrap_or([0.0, 0.0]),
            },
            (s, _) => {
                return Err(Invalid::new(
                    "controller.scenario",
                    s,
                    "must be 1 (fixed topology) or 2 (reference point)",
                ));
            }
        };
        Ok(RadialParams {
            d: self.d,
            gamma: self.gamma,
            kp: self.kp,
            kd: self.kd,
            komega: self.komega,
            kbeta: self.kbeta,
            scenario,
            predict_neighbours: self.predict_neighbours,
            memory_rule: self.memory_rule,
        })
    }
}

impl RadialParams {
    /// The registry's view of a radial swarm: Groß et al. radial order around the reference
    /// point (Scenario 2) or the rendezvous point of the virtual points (Scenario 1).
    pub fn info(&self) -> KindInfo {
        let point = match self.scenario {
            RadialScenario::Reference { point } => Some(point),
            RadialScenario::Topology => None,
        };
        KindInfo {
            name: Radial::NAME,
            columns: Radial::COLUMNS,
            measure: Measure::RadialOrder {
                reference: point.map(|p| Vec3::new(p[0], p[1], 0.0)),
            },
            dims: 2,
            needs_topology: point.is_none(),
            overlay: Overlay::Circles {
                d: self.d,
                centre: point,
            },
            metric_columns: &[],
            rounds_per_tick: 0,
            needs_connected_groups: false,
        }
    }
}

impl ControllerKind for Radial {
    const NAME: &'static str = "radial";
    type Spec = RadialParams;
    fn build(spec: &RadialParams, ctx: BuildCtx<'_>) -> Self {
        Radial::new(*spec, ctx.group.0, ctx.rng)
    }
}
