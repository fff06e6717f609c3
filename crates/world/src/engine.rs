//! The tick, in one place (ARCHITECTURE.md, "The tick"):
//!
//! 1. **sense**: [`Engine::observation`] gives robot i its measured state and its inbox.
//! 2. **control**: the driver fills `actions[i]` (in-process controllers, or replies over IPC).
//! 3. **medium**: [`Engine::finish_tick`] routes the broadcasts on the tick-k positions.
//! 4. **record**: metrics, and the trajectory row of tick k (the state the robots sensed and
//!    the columns of the actions they chose), when k is a recorded tick.
//! 5. **act**: the double integrator advances every alive body by one tick under its action.
//!
//! Recording before acting is the same data as the blueprint's "act, then record" of the
//! previous state; it keeps row k = (what robot i sensed at k, what it decided at k).

use crate::faults::RobotFault;
use crate::medium::{Medium, Traffic};
use crate::recorder::Recorder;
use crate::scenario::Scenario;
use swarmseg_control::{Action, Observation};
use swarmseg_core::Vec3;
use swarmseg_core::dynamics::BodyState;
use swarmseg_core::metrics::{self, RadialError, Scratch};
use swarmseg_core::unicycle::{self, UnicycleState};

/// The initial heading of unicycle robot i: uniform in [-π, π), drawn from (seed, i), so that a
/// scenario's seed fixes it as it fixes the positions.
pub fn initial_heading(seed: u64, robot: u32) -> f64 {
    let w = swarmseg_core::rng::hash_words(&[seed, u64::from(robot), 0x756e_6963_7963_6c65]);
    ((w >> 11) as f64 / (1u64 << 53) as f64) * std::f64::consts::TAU - std::f64::consts::PI
}

/// What happens to the body of a failed robot.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum BodyFate {
    /// The body stays where it is, at rest, and is still written to the trajectory.
    Stop,
    /// The body leaves the arena: no more trajectory rows.
    Remove,
}

/// Metrics of one tick.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TickMetrics {
    pub tick: u64,
    pub time: f64,
    pub radial: RadialError,
    /// Mean fraction of the other robots each robot received from at this tick.
    pub information_fraction: f64,
    pub traffic: Traffic,
    pub alive: u32,
    /// Pairs of robots closer than two robot radii (cluster controllers; 0 otherwise).
    pub collisions: u32,
}

/// Segregation bookkeeping over a run.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Progress {
    /// First tick at which the radial error was 0.
    pub first_segregated_tick: Option<u64>,
    /// The tick from which the error has stayed 0 (None while it is not 0).
    pub settled_tick: Option<u64>,
    pub ticks_run: u64,
    pub information_sum: f64,
    /// Smallest inter-robot distance over the recorded ticks.
    pub min_distance: f64,
    pub last: Option<(RadialError, f64)>,
    /// Pair-ticks closer than two robot radii, and the first tick with one (cluster controllers).
    pub collisions: u64,
    pub first_collision_tick: Option<u64>,
    /// Santos et al. (2014) hull overlap and its disc-inflated variant at the last recorded tick.
    pub last_overlap: Option<swarmseg_core::cluster::ClusterOverlap>,
    /// The tick at which a body's state stopped being finite (the controller or the
    /// integration blew up); the run ends there and counts as not segregated.
    pub diverged_tick: Option<u64>,
}

pub struct Engine<M> {
    scenario: Scenario,
    tick: u64,
    states: Vec<BodyState>,
    positions: Vec<Vec3>,
    groups: Vec<u16>,
    alive: Vec<bool>,
    visible: Vec<bool>,
    failed: Vec<(u32, u64)>,
    actions: Vec<Action<M>>,
    medium: Medium<M>,
    scratch: Scratch,
    reference: Option<Vec3>,
    progress: Progress,
    last_metrics: Option<TickMetrics>,
    /// Robot i is alive and not frozen at the current tick: it senses and acts.
    active: Vec<bool>,
    frozen_until: Vec<u64>,
    fault_cursor: usize,
    events: Vec<(u32, RobotFault)>,
    cand: Vec<u32>,
    group_counts: Vec<u64>,
    /// Robot i's body is owned by a bridge (a real robot): the engine does not integrate it;
    /// the driver sets its state from the bridge's reports ([`Engine::set_body`]).
    external: Vec<bool>,
    /// Unicycle bodies (App. A.1.2) when the scenario asks for them; `states` then hold the
    /// controlled point (the projection at d_a) and its velocity.
    unicycles: Vec<UnicycleState>,
}

impl<M: Clone> Engine<M> {
    pub fn new(scenario: Scenario) -> Self {
        let n = scenario.groups.len();
        let groups: Vec<u16> = scenario.groups.iter().map(|g| g.0).collect();
        let medium = Medium::new(
            n,
            scenario.comm_radius,
            scenario.dims == 3,
            scenario.topology.clone(),
            groups.clone(),
            scenario.faults.clone(),
            scenario.seed,
        );
        let mut states = scenario.initial.clone();
        // a unicycle starts at rest with its controlled point where the scenario put the robot
        let unicycles: Vec<UnicycleState> = match scenario.unicycle {
            None => Vec::new(),
            Some(u) => states
                .iter_mut()
                .enumerate()
                .map(|(i, s)| {
                    let th = initial_heading(scenario.seed, i as u32);
                    let d = u.projection_distance;
                    s.velocity = Vec3::zeros();
                    UnicycleState::at_rest(
                        s.position.x - d * th.cos(),
                        s.position.y - d * th.sin(),
                        th,
                    )
                })
                .collect(),
        };
        let reference = scenario.controller.reference_point();
        // robots that join later are dormant until their tick: no body, no messages
        let mut alive = vec![true; n];
        for &(_, r, f) in &scenario.faults.robots {
            if matches!(f, RobotFault::Join { .. }) {
                alive[r as usize] = false;
            }
        }
        Self {
            tick: 0,
            positions: states.iter().map(|s| s.position).collect(),
            states,
            groups,
            active: alive.clone(),
            visible: alive.clone(),
            alive,
            frozen_until: vec![0; n],
            fault_cursor: 0,
            events: Vec::new(),
            cand: Vec::new(),
            group_counts: Vec::new(),
            external: vec![false; n],
            unicycles,
            failed: Vec::new(),
            actions: (0..n).map(|_| Action::default()).collect(),
            medium,
            scratch: Scratch::default(),
            reference,
            progress: Progress {
                min_distance: f64::INFINITY,
                ..Progress::default()
            },
            last_metrics: None,
            scenario,
        }
    }

    pub fn scenario(&self) -> &Scenario {
        &self.scenario
    }
    pub fn tick(&self) -> u64 {
        self.tick
    }
    pub fn time(&self) -> f64 {
        self.tick as f64 * self.scenario.dt
    }
    pub fn len(&self) -> usize {
        self.states.len()
    }
    pub fn is_empty(&self) -> bool {
        self.states.is_empty()
    }
    pub fn is_done(&self) -> bool {
        self.tick >= self.scenario.steps || self.progress.diverged_tick.is_some()
    }
    pub fn states(&self) -> &[BodyState] {
        &self.states
    }
    pub fn alive(&self) -> &[bool] {
        &self.alive
    }
    pub fn groups(&self) -> &[u16] {
        &self.groups
    }
    pub fn progress(&self) -> &Progress {
        &self.progress
    }
    pub fn last_metrics(&self) -> Option<&TickMetrics> {
        self.last_metrics.as_ref()
    }
    pub fn failed(&self) -> &[(u32, u64)] {
        &self.failed
    }
    pub fn traffic(&self) -> Traffic {
        self.medium.total
    }

    /// Step 1, sense: robot i's observation at the current tick.
    pub fn observation(&self, i: usize) -> Observation<'_, M> {
        self.senses().observation(i)
    }

    fn senses(&self) -> Senses<'_, M> {
        Senses {
            tick: self.tick,
            time: self.time(),
            states: &self.states,
            medium: &self.medium,
            seed: self.scenario.seed,
            noise: self.scenario.faults.position_std,
        }
    }

    /// Hand robot i's body to (or take it back from) a bridge: an external body is not
    /// integrated in step 5; its state is whatever [`Engine::set_body`] last gave it.
    pub fn set_external(&mut self, i: usize, external: bool) {
        self.external[i] = external;
    }

    pub fn external(&self) -> &[bool] {
        &self.external
    }

    /// Unicycle bodies (empty for double integrators).
    pub fn unicycles(&self) -> &[UnicycleState] {
        &self.unicycles
    }

    /// Set robot i's measured state (a bridged robot's latest report), before sensing.
    pub fn set_body(&mut self, i: usize, state: BodyState) {
        self.states[i] = state;
        self.positions[i] = state.position;
    }

    /// Robots that sense and act at the current tick (alive and not frozen).
    pub fn active(&self) -> &[bool] {
        &self.active
    }

    /// Apply the robot faults scheduled for the current tick (crash, freeze, join, regroup) and
    /// return them, so the driver can do its part (a robot process to kill or stop, a
    /// controller to regroup). Call once per tick, before sensing.
    pub fn begin_tick(&mut self) -> &[(u32, RobotFault)] {
        let k = self.tick;
        self.events.clear();
        while let Some(&(t, r, f)) = self.scenario.faults.robots.get(self.fault_cursor) {
            if t > k {
                break;
            }
            self.fault_cursor += 1;
            let i = r as usize;
            match f {
                RobotFault::Crash => self.fail(i, BodyFate::Stop),
                RobotFault::Freeze { ticks } => self.frozen_until[i] = k + ticks,
                RobotFault::Join { .. } => {
                    if !self.failed.iter().any(|(fr, _)| *fr == r) {
                        self.alive[i] = true;
                        self.visible[i] = true;
                    }
                }
                RobotFault::Regroup { group } => {
                    self.groups[i] = group;
                    self.medium.set_group(i, group);
                }
            }
            self.events.push((r, f));
        }
        for i in 0..self.active.len() {
            self.active[i] = self.alive[i] && k >= self.frozen_until[i];
        }
        &self.events
    }

    /// Was robot i frozen at the current tick (it holds its last action)?
    pub fn frozen(&self, i: usize) -> bool {
        self.alive[i] && self.tick < self.frozen_until[i]
    }

    /// Steps 1–2 for a driver that calls controllers in-process: the observations (read-only)
    /// and the actions to fill, borrowed together.
    pub fn sense_and_actions(&mut self) -> (Senses<'_, M>, &mut [Action<M>], &[bool]) {
        let senses = Senses {
            tick: self.tick,
            time: self.time(),
            states: &self.states,
            medium: &self.medium,
            seed: self.scenario.seed,
            noise: self.scenario.faults.position_std,
        };
        (senses, &mut self.actions, &self.active)
    }

    /// The actions to fill (a driver that receives them over IPC).
    pub fn actions_mut(&mut self) -> &mut [Action<M>] {
        &mut self.actions
    }

    /// Mark robot i failed at the current tick: it stops sending, receiving and counting in the
    /// metrics; its body stops or leaves, by `fate`.
    pub fn fail(&mut self, i: usize, fate: BodyFate) {
        if !self.alive[i] {
            return;
        }
        self.alive[i] = false;
        self.active[i] = false;
        self.states[i].velocity = Vec3::zeros();
        if let Some(u) = self.unicycles.get_mut(i) {
            u.v = 0.0;
            u.omega = 0.0;
        }
        self.actions[i].clear();
        self.visible[i] = fate == BodyFate::Stop;
        self.failed.push((i as u32, self.tick));
    }

    /// Steps 3–5: medium, record, act. Advances the tick.
    pub fn finish_tick(
        &mut self,
        recorder: Option<&mut Recorder>,
    ) -> Result<TickMetrics, crate::WorldError> {
        let k = self.tick;
        // 3. medium
        self.medium
            .route(k, &self.positions, &self.alive, &mut self.actions);
        // 4. metrics and record
        let centre = self.centre();
        let (radial, collisions) = match self.scenario.controller {
            crate::scenario::ControllerSpec::Curve { robot_radius, .. } => {
                self.cluster_pairs(robot_radius)
            }
            _ => (
                metrics::radial_error(
                    &self.positions,
                    &self.groups,
                    &self.alive,
                    &centre,
                    &mut self.scratch,
                ),
                0,
            ),
        };
        if collisions > 0 {
            self.progress.collisions += u64::from(collisions);
            self.progress.first_collision_tick.get_or_insert(k);
        }
        let alive_n = self.alive.iter().filter(|a| **a).count() as u32;
        let info = metrics::information_fraction(self.medium.heard(), &self.alive);
        let m = TickMetrics {
            tick: k,
            time: self.time(),
            radial,
            information_fraction: info,
            traffic: self.medium.last,
            alive: alive_n,
            collisions,
        };
        let p = &mut self.progress;
        p.ticks_run = k + 1;
        p.information_sum += info;
        if radial.segregated() {
            p.first_segregated_tick.get_or_insert(k);
            p.settled_tick.get_or_insert(k);
        } else {
            p.settled_tick = None;
        }
        let last_tick = k + 1 == self.scenario.steps;
        let recorded = k % self.scenario.record_every == 0 || last_tick;
        let mut uniformity = f64::NAN;
        if recorded || recorder.is_none() && last_tick {
            uniformity = metrics::uniformity_error(
                &self.positions,
                &self.groups,
                &self.alive,
                &centre,
                self.scenario.group_sizes.len(),
                &mut self.scratch,
            );
        }
        if let Some(rec) = recorder
            && recorded
        {
            let dmin = self.min_distance();
            self.progress.min_distance = self.progress.min_distance.min(dmin);
            rec.trajectory_rows(
                k,
                self.time(),
                &self.states,
                &self.groups,
                &self.visible,
                &self.actions,
            )?;
            let overlap = match self.scenario.controller {
                crate::scenario::ControllerSpec::Curve { robot_radius, .. } => {
                    Some(swarmseg_core::cluster::cluster_overlap(
                        &self.positions,
                        &self.groups,
                        &self.alive,
                        self.scenario.dims,
                        robot_radius,
                    ))
                }
                _ => None,
            };
            if overlap.is_some() {
                self.progress.last_overlap = overlap;
            }
            rec.metrics_row(&m, uniformity, dmin, overlap)?;
        }
        self.progress.last = Some((
            radial,
            if uniformity.is_nan() {
                self.progress.last.map_or(f64::NAN, |l| l.1)
            } else {
                uniformity
            },
        ));
        // 5. act
        let integ = self.scenario.integrator;
        let uni = self.scenario.unicycle;
        let mut diverged = false;
        for i in 0..self.states.len() {
            if self.alive[i] && !self.external[i] {
                match uni {
                    None => integ.step(&mut self.states[i], &self.actions[i].accel),
                    Some(b) => {
                        let d = b.projection_distance;
                        let u = &mut self.unicycles[i];
                        *u = unicycle::drive(
                            u,
                            d,
                            &self.actions[i].accel,
                            b.mode,
                            &b.limits,
                            integ.dt,
                        );
                        let (p, v) = u.projection(d);
                        self.states[i] = BodyState {
                            position: p,
                            velocity: v,
                        };
                    }
                }
                self.positions[i] = self.states[i].position;
                // one sum per body: any NaN or infinity makes it non-finite (bridged bodies
                // come from reports the link already checked)
                let st = &self.states[i];
                diverged |= !(st.position.sum() + st.velocity.sum()).is_finite();
            }
        }
        if diverged {
            // a run whose numbers blew up proves nothing: stop it and say so
            self.progress.diverged_tick = Some(k);
            self.progress.settled_tick = None;
            self.progress.last = None;
        }
        self.tick += 1;
        self.last_metrics = Some(m);
        Ok(m)
    }

    /// The centre radial order is measured from: the reference point (radial Scenario 2), else
    /// the mean of the alive robots' virtual points (the rendezvous point), else their centroid.
    fn centre(&self) -> Vec3 {
        if let Some(c) = self.reference {
            return c;
        }
        let mut sum = Vec3::zeros();
        let mut n = 0usize;
        for (a, alive) in self.actions.iter().zip(&self.alive) {
            if let (Some(z), true) = (a.virtual_point, *alive) {
                sum += z;
                n += 1;
            }
        }
        if n == 0 {
            for (s, alive) in self.states.iter().zip(&self.alive) {
                if *alive {
                    sum += s.position;
                    n += 1;
                }
            }
        }
        if n == 0 {
            Vec3::zeros()
        } else {
            sum / n as f64
        }
    }

    /// Cluster segregation (Sec. 4.2): the cross-group pairs closer than R_com (groups still
    /// "see" each other; 0 = segregated, the goal of Alg. 4.1), as a fraction of all cross-group
    /// pairs, and the pairs closer than two robot radii (collisions). Uses the medium's grid.
    fn cluster_pairs(&mut self, robot_radius: f64) -> (RadialError, u32) {
        let mut wrong = 0u64;
        let mut collisions = 0u32;
        let r2 = (2.0 * robot_radius) * (2.0 * robot_radius);
        let mut cand = std::mem::take(&mut self.cand);
        let mut sizes = std::mem::take(&mut self.group_counts);
        sizes.clear();
        sizes.resize(self.scenario.group_sizes.len(), 0);
        for i in 0..self.positions.len() {
            if !self.alive[i] {
                continue;
            }
            sizes[self.groups[i] as usize] += 1;
            self.medium
                .grid()
                .within(&self.positions, i, self.scenario.comm_radius, &mut cand);
            for &j in &cand {
                let j = j as usize;
                if j > i {
                    if self.groups[j] != self.groups[i] {
                        wrong += 1;
                    }
                    if (self.positions[j] - self.positions[i]).norm_squared() < r2 {
                        collisions += 1;
                    }
                }
            }
        }
        self.cand = cand;
        let n: u64 = sizes.iter().sum();
        let cross = (n * n - sizes.iter().map(|s| s * s).sum::<u64>()) / 2;
        self.group_counts = sizes;
        (
            RadialError {
                wrong_pairs: wrong,
                cross_pairs: cross,
            },
            collisions,
        )
    }

    /// Smallest distance between two alive robots: from the grid when some pair is within
    /// R_com, else by brute force.
    fn min_distance(&mut self) -> f64 {
        let mut best = f64::INFINITY;
        let mut cand = Vec::new();
        for i in 0..self.positions.len() {
            if !self.alive[i] {
                continue;
            }
            self.medium
                .grid()
                .within(&self.positions, i, self.scenario.comm_radius, &mut cand);
            for &j in &cand {
                best = best.min((self.positions[j as usize] - self.positions[i]).norm());
            }
        }
        if best.is_finite() {
            best
        } else {
            metrics::min_distance(&self.positions, &self.alive)
        }
    }
}

/// Read-only view of the sense step, lent alongside the mutable actions.
pub struct Senses<'a, M> {
    tick: u64,
    time: f64,
    states: &'a [BodyState],
    medium: &'a Medium<M>,
    seed: u64,
    noise: f64,
}

impl<'a, M: Clone> Senses<'a, M> {
    /// Robot i's observation; with `faults.noise`, its measured position carries Gaussian
    /// noise drawn from (seed, tick, i).
    pub fn observation(&self, i: usize) -> Observation<'a, M> {
        let mut state = self.states[i];
        if self.noise > 0.0 {
            let (dx, dy) =
                crate::faults::position_noise(self.seed, self.tick, i as u32, self.noise);
            state.position.x += dx;
            state.position.y += dy;
        }
        Observation {
            tick: self.tick,
            time: self.time,
            state,
            inbox: self.medium.inbox(i),
        }
    }
    pub fn tick(&self) -> u64 {
        self.tick
    }
    pub fn time(&self) -> f64 {
        self.time
    }
}
