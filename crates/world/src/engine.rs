//! The tick, in one place (ARCHITECTURE.md, "The tick"):
//!
//! 1. **sense**: [`Engine::observation`] gives robot i its measured state and its inbox.
//! 2. **control**: the driver fills `actions[i]` (in-process controllers, or replies over IPC).
//! 3. **route**: [`Engine::finish_tick`] routes the broadcasts on the tick-k positions.
//! 4. **measure**: the controller kind's segregation [`Measure`], the collisions, the
//!    information fraction.
//! 5. **record**: metrics, and the trajectory row of tick k (the state the robots sensed and
//!    the columns of the actions they chose), when k is a recorded tick.
//! 6. **act**: every alive, simulated body advances one tick under its action ([`Bodies`]).
//!
//! `finish_tick` is those four calls; each stage is a method below.
//!
//! Recording before acting is the same data as the blueprint's "act, then record" of the
//! previous state; it keeps row k = (what robot i sensed at k, what it decided at k).

use crate::faults::RobotFault;
use crate::medium::{Medium, Traffic};
use crate::recorder::Recorder;
use crate::scenario::Scenario;
use swarmseg_control::{Action, Measure, Observation};
use swarmseg_core::Vec3;
use swarmseg_core::dynamics::BodyState;
use swarmseg_core::metrics::{self, RadialError, Scratch};
use swarmseg_core::unicycle::UnicycleState;

use crate::bodies::PARALLEL_ACT_FROM;
pub use crate::bodies::{Bodies, DIVERGED_BEYOND, initial_heading};

/// What happens to the body of a failed robot.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum BodyFate {
    /// The body stays where it is, at rest, and is still written to the trajectory.
    Stop,
    /// The body leaves the arena: no more trajectory rows.
    Remove,
}

/// The segregation error of one tick under the controller kind's [`Measure`]: a value (0 =
/// segregated) and the pairs it counts (cross-group pairs in the wrong order, or within
/// range, out of all cross-group pairs).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct SegregationError {
    pub wrong_pairs: u64,
    pub cross_pairs: u64,
    value: f64,
    /// The radial measure's Groß error on the thesis's scale ([`Self::gross_thesis_scale`]).
    thesis_scale: Option<f64>,
}

impl SegregationError {
    /// From a pair count: the value is wrong / cross.
    pub fn from_pairs(e: RadialError) -> Self {
        Self {
            wrong_pairs: e.wrong_pairs,
            cross_pairs: e.cross_pairs,
            value: e.value(),
            thesis_scale: None,
        }
    }

    /// The Groß error (Sec. 5.2.2): the value is wrong / cross, and the thesis-scale value of
    /// [`RadialError::thesis_scale`] is kept beside it.
    pub fn gross(e: RadialError) -> Self {
        Self {
            thesis_scale: Some(e.thesis_scale()),
            ..Self::from_pairs(e)
        }
    }

    /// The Groß error on the scale of the author's script (ordered pairs over N²), for the
    /// radial measure; `None` for the other measures.
    pub fn gross_thesis_scale(&self) -> Option<f64> {
        self.thesis_scale
    }

    /// The headline number written as `segregation_error` (0 = segregated).
    pub fn value(&self) -> f64 {
        self.value
    }

    pub fn segregated(&self) -> bool {
        self.wrong_pairs == 0
    }
}

/// Metrics of one tick.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TickMetrics {
    pub tick: u64,
    pub time: f64,
    /// The controller kind's segregation measure.
    pub segregation: SegregationError,
    /// Mean fraction of the other robots each robot received from at this tick.
    pub information_fraction: f64,
    pub traffic: Traffic,
    pub alive: u32,
    /// Pairs of robots closer than two robot radii (cluster controllers; 0 otherwise).
    pub collisions: u32,
    /// Means over the alive robots of the controller columns its kind names in
    /// `KindInfo::metric_columns` (`mean_<name>` in `metrics.csv`); unused slots are 0.
    pub extra: [f64; swarmseg_control::MAX_COLUMNS],
}

/// Segregation bookkeeping over a run.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Progress {
    /// First tick at which the segregation error was 0.
    pub first_segregated_tick: Option<u64>,
    /// The tick from which the error has stayed 0 (None while it is not 0).
    pub settled_tick: Option<u64>,
    pub ticks_run: u64,
    pub information_sum: f64,
    /// The part of `information_sum` over ticks 0 ..= `first_segregated_tick` (all ticks run
    /// while the swarm has not yet segregated): the information used *to reach* segregation.
    pub information_sum_to_segregation: f64,
    /// Smallest inter-robot distance over the recorded ticks.
    pub min_distance: f64,
    /// The last tick's segregation error and the last computed uniformity error.
    pub last: Option<(SegregationError, f64)>,
    /// Pair-ticks closer than two robot radii, and the first tick with one (cluster controllers).
    pub collisions: u64,
    pub first_collision_tick: Option<u64>,
    /// Santos et al. (2014) hull overlap and its disc-inflated variant at the last recorded tick.
    pub last_overlap: Option<swarmseg_core::cluster::ClusterOverlap>,
    /// The tick at which a body's state stopped being finite (the controller or the
    /// integration blew up); the run ends there and counts as not segregated.
    pub diverged_tick: Option<u64>,
    /// Ticks at which some group's communication graph (its alive robots within R_com) was
    /// not connected, for controller kinds that assume it is (Sec. 5.1.2.2); None for others.
    pub disconnected_group_ticks: Option<u64>,
    /// The barrier certificate's counts (`[barrier]`); None when it is off.
    pub barrier: Option<BarrierCounts>,
}

/// What the barrier certificate did over a run (`summary.json` → `barrier`).
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize)]
pub struct BarrierCounts {
    /// Ticks filtered.
    pub ticks: u64,
    /// Robot-ticks whose command the certificate changed (by more than 1e-9 m/s).
    pub corrected: u64,
    /// Ticks at which the QP failed: every robot was stopped (commanded to zero velocity).
    pub failures: u64,
}

impl Progress {
    /// The mean information fraction over ticks 0 ..= `first_segregated_tick` (None while the
    /// swarm has not segregated).
    pub fn mean_information_until_segregated(&self) -> Option<f64> {
        self.first_segregated_tick
            .map(|t| self.information_sum_to_segregation / (t + 1) as f64)
    }
}

/// Per-robot life-cycle flags, indexed by robot id.
#[derive(Clone, Debug)]
struct Roster {
    /// In the run: sends, receives, counts in the metrics (not failed, joined).
    alive: Vec<bool>,
    /// Alive and not frozen at the current tick: it senses and acts.
    active: Vec<bool>,
    /// Written to the trajectory (alive, or failed with a body that stays).
    visible: Vec<bool>,
    /// Frozen until this tick.
    frozen_until: Vec<u64>,
    /// The body is owned by a bridge (a real robot): not integrated; the driver sets its state
    /// from the bridge's reports ([`Engine::set_body`]).
    external: Vec<bool>,
}

pub struct Engine<M> {
    scenario: Scenario,
    tick: u64,
    states: Vec<BodyState>,
    positions: Vec<Vec3>,
    groups: Vec<u16>,
    /// The same groups as `GroupId`s, for the controller crate's measures (kept in step with
    /// `groups` on a regroup).
    group_ids: Vec<swarmseg_core::GroupId>,
    roster: Roster,
    bodies: Bodies,
    measure: Measure,
    /// Indices into the controller's columns of the metric columns its kind asks for.
    metric_columns: Vec<usize>,
    /// Check each group's communication graph every tick (the kind assumes it connected).
    check_connected_groups: bool,
    failed: Vec<(u32, u64)>,
    actions: Vec<Action<M>>,
    medium: Medium<M>,
    /// Communication rounds within a tick (the kind's `rounds_per_tick`; 0 = none), their own
    /// medium (same channels and faults, its own link draws and a clock that counts rounds)
    /// and their outboxes.
    rounds: u32,
    round_medium: Option<Medium<M>>,
    round_actions: Vec<Action<M>>,
    round_clock: u64,
    scratch: Scratch,
    progress: Progress,
    last_metrics: Option<TickMetrics>,
    fault_cursor: usize,
    events: Vec<(u32, RobotFault)>,
    cand: Vec<u32>,
    group_counts: Vec<u64>,
    /// Whether an in-process driver spreads the tick's per-robot work over threads.
    parallel: crate::parallel::Parallel,
    /// `[barrier]`: the certificate, and the tick it last filtered (once per tick).
    barrier: Option<swarmseg_core::barrier::BarrierFilter>,
    barrier_tick: Option<u64>,
}

impl<M: Clone + Send + Sync> Engine<M> {
    pub fn new(scenario: Scenario) -> Self {
        let n = scenario.groups.len();
        let groups: Vec<u16> = scenario.groups.iter().map(|g| g.0).collect();
        let info = scenario.controller.info();
        let medium = Medium::new(
            n,
            scenario.comm_radius,
            scenario.dims == 3,
            scenario.topology.clone(),
            groups.clone(),
            scenario.faults.clone(),
            scenario.seed,
        );
        let rounds = info.rounds_per_tick;
        let round_medium = (rounds > 0).then(|| {
            Medium::new(
                n,
                scenario.comm_radius,
                scenario.dims == 3,
                scenario.topology.clone(),
                groups.clone(),
                scenario.faults.clone(),
                // the rounds' link draws are a stream of their own
                swarmseg_core::rng::hash_words(&[scenario.seed, 0x726f_756e_6473]),
            )
        });
        let mut states = scenario.initial.clone();
        let bodies = Bodies::new(&scenario, &mut states);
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
            group_ids: scenario.groups.clone(),
            groups,
            roster: Roster {
                active: alive.clone(),
                visible: alive.clone(),
                alive,
                frozen_until: vec![0; n],
                external: vec![false; n],
            },
            bodies,
            measure: info.measure,
            check_connected_groups: info.needs_connected_groups,
            metric_columns: {
                info.metric_columns
                    .iter()
                    .map(|m| {
                        info.columns
                            .iter()
                            .position(|c| c == m)
                            .expect("a metric column is one of the controller's columns")
                    })
                    .collect()
            },
            fault_cursor: 0,
            events: Vec::new(),
            cand: Vec::new(),
            group_counts: Vec::new(),
            failed: Vec::new(),
            actions: (0..n).map(|_| Action::default()).collect(),
            medium,
            rounds,
            round_medium,
            round_actions: if rounds > 0 {
                (0..n).map(|_| Action::default()).collect()
            } else {
                Vec::new()
            },
            round_clock: 0,
            scratch: Scratch::default(),
            parallel: crate::parallel::Parallel::Off,
            progress: Progress {
                min_distance: f64::INFINITY,
                disconnected_group_ticks: info.needs_connected_groups.then_some(0),
                barrier: scenario.barrier.map(|_| BarrierCounts::default()),
                ..Progress::default()
            },
            barrier: scenario
                .barrier
                .map(swarmseg_core::barrier::BarrierFilter::new),
            barrier_tick: None,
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
        &self.roster.alive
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

    /// What the communication rounds' medium carried (None without rounds).
    pub fn round_traffic(&self) -> Option<Traffic> {
        self.round_medium.as_ref().map(|m| m.total)
    }

    /// Whether the tick spreads its per-robot work over threads ([`crate::parallel`]).
    pub fn parallel(&self) -> crate::parallel::Parallel {
        self.parallel
    }

    /// Choose [`crate::parallel::Parallel`] for the driver's control step and the media's range
    /// queries. The bits of a run do not depend on it.
    pub fn set_parallel(&mut self, p: crate::parallel::Parallel) {
        self.parallel = p;
        self.medium.parallel = p;
        if let Some(m) = self.round_medium.as_mut() {
            m.parallel = p;
        }
    }

    /// Step 1, sense: robot i's observation at the current tick.
    pub fn observation(&self, i: usize) -> Observation<'_, M> {
        self.senses().observation(i)
    }

    fn senses(&self) -> Senses<'_, M> {
        Senses::of(
            self.tick,
            self.scenario.dt,
            &self.states,
            &self.medium,
            &self.scenario.faults,
            self.scenario.seed,
        )
    }

    /// Hand robot i's body to (or take it back from) a bridge: an external body is not
    /// integrated in step 5; its state is whatever [`Engine::set_body`] last gave it.
    pub fn set_external(&mut self, i: usize, external: bool) {
        self.roster.external[i] = external;
    }

    pub fn external(&self) -> &[bool] {
        &self.roster.external
    }

    /// Robots whose bodies are drawn and recorded (alive, or failed with a body that stays).
    pub fn visible(&self) -> &[bool] {
        &self.roster.visible
    }

    /// The actions of the last tick (read-only: a viewer reads the controllers' columns).
    pub fn actions(&self) -> &[Action<M>] {
        &self.actions
    }

    /// Unicycle bodies (empty for double integrators).
    pub fn unicycles(&self) -> &[UnicycleState] {
        self.bodies.unicycles()
    }

    /// Set robot i's measured state (a bridged robot's latest report), before sensing.
    pub fn set_body(&mut self, i: usize, state: BodyState) {
        self.states[i] = state;
        self.positions[i] = state.position;
    }

    /// Robots that sense and act at the current tick (alive and not frozen).
    pub fn active(&self) -> &[bool] {
        &self.roster.active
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
                RobotFault::Freeze { ticks } => self.roster.frozen_until[i] = k + ticks,
                RobotFault::Join { .. } => {
                    if !self.failed.iter().any(|(fr, _)| *fr == r) {
                        self.roster.alive[i] = true;
                        self.roster.visible[i] = true;
                    }
                }
                RobotFault::Regroup { group } => {
                    self.groups[i] = group;
                    self.group_ids[i] = swarmseg_core::GroupId(group);
                    self.medium.set_group(i, group);
                }
            }
            self.events.push((r, f));
        }
        for i in 0..self.roster.active.len() {
            self.roster.active[i] = self.roster.alive[i] && k >= self.roster.frozen_until[i];
        }
        &self.events
    }

    /// Was robot i frozen at the current tick (it holds its last action)?
    pub fn frozen(&self, i: usize) -> bool {
        self.roster.alive[i] && self.tick < self.roster.frozen_until[i]
    }

    /// Steps 1–2 for a driver that calls controllers in-process: the observations (read-only)
    /// and the actions to fill, borrowed together.
    pub fn sense_and_actions(&mut self) -> (Senses<'_, M>, &mut [Action<M>], &[bool]) {
        let senses = Senses::of(
            self.tick,
            self.scenario.dt,
            &self.states,
            &self.medium,
            &self.scenario.faults,
            self.scenario.seed,
        );
        (senses, &mut self.actions, &self.roster.active)
    }

    /// Communication rounds per tick (0 for controllers without rounds).
    pub fn rounds(&self) -> u32 {
        self.rounds
    }

    /// Round `round` of the current tick, for an in-process driver: each active robot's
    /// observation with the inbox of round `round − 1` (empty at round 0), and the round's
    /// outboxes to fill. Call [`Engine::route_round`] after every round but the last.
    pub fn round_senses(&mut self, round: u32) -> (Senses<'_, M>, &mut [Action<M>], &[bool]) {
        let senses = Self::round_view(
            self.tick,
            &self.scenario,
            &self.states,
            self.round_medium.as_ref(),
            round,
        );
        (senses, &mut self.round_actions, &self.roster.active)
    }

    /// The sense view of round `round`: the rounds' medium, an empty inbox at round 0.
    fn round_view<'a>(
        tick: u64,
        scenario: &'a Scenario,
        states: &'a [BodyState],
        medium: Option<&'a Medium<M>>,
        round: u32,
    ) -> Senses<'a, M> {
        let medium = medium.expect("communication rounds asked of a controller without rounds");
        Senses {
            empty_inbox: round == 0,
            ..Senses::of(
                tick,
                scenario.dt,
                states,
                medium,
                &scenario.faults,
                scenario.seed,
            )
        }
    }

    /// The round outboxes to fill (a driver that receives them over IPC).
    pub fn round_actions_mut(&mut self) -> &mut [Action<M>] {
        &mut self.round_actions
    }

    /// Route the round's broadcasts (same channels and link faults as the tick's, on the
    /// tick's positions; a delay counts rounds) into the next round's inboxes.
    pub fn route_round(&mut self) {
        let clock = self.round_clock;
        self.round_clock += 1;
        if let Some(m) = self.round_medium.as_mut() {
            m.route(
                clock,
                &self.positions,
                &self.roster.alive,
                &mut self.round_actions,
            );
        }
    }

    /// Robot i's observation in round `round` (an IPC driver).
    pub fn round_observation(&self, i: usize, round: u32) -> Observation<'_, M> {
        Self::round_view(
            self.tick,
            &self.scenario,
            &self.states,
            self.round_medium.as_ref(),
            round,
        )
        .observation(i)
    }

    /// The actions to fill (a driver that receives them over IPC).
    pub fn actions_mut(&mut self) -> &mut [Action<M>] {
        &mut self.actions
    }

    /// Mark robot i failed at the current tick: it stops sending, receiving and counting in the
    /// metrics; its body stops or leaves, by `fate`.
    pub fn fail(&mut self, i: usize, fate: BodyFate) {
        if !self.roster.alive[i] {
            return;
        }
        self.roster.alive[i] = false;
        self.roster.active[i] = false;
        self.states[i].velocity = Vec3::zeros();
        self.bodies.halt(i);
        self.actions[i].clear();
        if let Some(a) = self.round_actions.get_mut(i) {
            a.clear();
        }
        self.roster.visible[i] = fate == BodyFate::Stop;
        self.failed.push((i as u32, self.tick));
    }

    /// Step 2½ (`[barrier]` only): the barrier certificate over every alive robot at once,
    /// simulated and bridged alike, from the tick-k points and velocities. Robot i's nominal
    /// point velocity v_i + u_i·dt becomes the safe velocity w_i closest to it (the QP of
    /// `swarmseg_core::barrier`), and u_i becomes (w_i − v_i)/dt, the command that reaches it;
    /// a robot whose body stays after it failed is an obstacle at rest. If the QP fails, every
    /// robot is commanded to stop (as the bridge does). Once per tick: [`Engine::finish_tick`]
    /// calls it, and a driver that forwards commands to bridges calls it before that.
    pub fn apply_barrier(&mut self) {
        if self.barrier_tick == Some(self.tick) {
            return;
        }
        self.barrier_tick = Some(self.tick);
        let Some(bf) = self.barrier.as_mut() else {
            return;
        };
        let dt = self.scenario.dt;
        let idx: Vec<usize> = (0..self.states.len())
            .filter(|&i| self.roster.alive[i])
            .collect();
        if idx.is_empty() {
            return;
        }
        let xy = |v: &Vec3| [v.x, v.y];
        let points: Vec<[f64; 2]> = idx.iter().map(|&i| xy(&self.states[i].position)).collect();
        let nominal: Vec<[f64; 2]> = idx
            .iter()
            .map(|&i| xy(&(self.states[i].velocity + self.actions[i].accel * dt)))
            .collect();
        let obstacles: Vec<([f64; 2], [f64; 2])> = (0..self.states.len())
            .filter(|&i| !self.roster.alive[i] && self.roster.visible[i])
            .map(|i| (xy(&self.states[i].position), [0.0, 0.0]))
            .collect();
        bf.set_obstacles(&obstacles);
        let counts = self.progress.barrier.get_or_insert_default();
        counts.ticks += 1;
        match bf.filter(&points, &nominal) {
            Ok(safe) => {
                for (j, &i) in idx.iter().enumerate() {
                    if (safe[j][0] - nominal[j][0]).hypot(safe[j][1] - nominal[j][1]) > 1e-9 {
                        counts.corrected += 1;
                    }
                    let v = self.states[i].velocity;
                    let a = &mut self.actions[i].accel;
                    a.x = (safe[j][0] - v.x) / dt;
                    a.y = (safe[j][1] - v.y) / dt;
                }
            }
            Err(e) => {
                counts.failures += 1;
                tracing::warn!(
                    "tick {}: barrier certificate failed ({e}): all robots stop",
                    self.tick
                );
                for &i in &idx {
                    self.actions[i].accel = -self.states[i].velocity / dt;
                }
            }
        }
    }

    /// Steps 3–6: route, measure, record, act. Advances the tick.
    pub fn finish_tick(
        &mut self,
        recorder: Option<&mut Recorder>,
    ) -> Result<TickMetrics, crate::WorldError> {
        self.apply_barrier();
        let gross = self.route_and_measure_order();
        let m = self.measure(gross);
        self.record(recorder, &m)?;
        self.act();
        self.tick += 1;
        self.last_metrics = Some(m);
        Ok(m)
    }

    /// Step 3: the medium routes the broadcasts on the tick-k positions.
    fn route(&mut self) {
        self.medium.route(
            self.tick,
            &self.positions,
            &self.roster.alive,
            &mut self.actions,
        );
    }

    /// Step 3, and in a parallel tick the radial order of step 4 beside it: the Groß error
    /// reads only the tick-k positions, groups and virtual points, none of which routing
    /// changes, so the two run as a `rayon::join` (the error's sort and count were ~7 % of a
    /// 10,000-robot tick, on one thread while the other waited). The same numbers either way.
    fn route_and_measure_order(&mut self) -> Option<metrics::RadialError> {
        let n = self.positions.len();
        match self.measure {
            Measure::RadialOrder { reference } if self.parallel.applies(n) => {
                let centre = self.centre(reference);
                let (medium, actions, scratch) =
                    (&mut self.medium, &mut self.actions, &mut self.scratch);
                let (positions, groups, alive, tick) =
                    (&self.positions, &self.groups, &self.roster.alive, self.tick);
                let ((), e) = rayon::join(
                    || medium.route(tick, positions, alive, actions),
                    || metrics::radial_error(positions, groups, alive, &centre, scratch),
                );
                Some(e)
            }
            _ => {
                self.route();
                None
            }
        }
    }

    /// Step 4: the segregation measure, collisions and information of tick k, and the
    /// run's bookkeeping of them. `gross`: the radial error when the tick measured it beside
    /// routing ([`Engine::route_and_measure_order`]).
    fn measure(&mut self, gross: Option<metrics::RadialError>) -> TickMetrics {
        let k = self.tick;
        let (segregation, collisions) = match self.measure {
            Measure::CrossPairsWithinRange { robot_radius } => {
                let (e, c) = self.cluster_pairs(robot_radius);
                (SegregationError::from_pairs(e), c)
            }
            Measure::RadialOrder { reference } => {
                let e = match gross {
                    Some(e) => e,
                    None => {
                        let centre = self.centre(reference);
                        metrics::radial_error(
                            &self.positions,
                            &self.groups,
                            &self.roster.alive,
                            &centre,
                            &mut self.scratch,
                        )
                    }
                };
                (SegregationError::gross(e), 0)
            }
            Measure::DiscIntersection { dims, robot_radius } => {
                let (_, c) = self.cluster_pairs(robot_radius);
                (self.disc_intersection(dims), c)
            }
        };
        let mut extra = [0.0; swarmseg_control::MAX_COLUMNS];
        if !self.metric_columns.is_empty() {
            let mut n = 0usize;
            for (a, alive) in self.actions.iter().zip(&self.roster.alive) {
                if *alive {
                    n += 1;
                    for (slot, &c) in extra.iter_mut().zip(&self.metric_columns) {
                        *slot += a.columns[c];
                    }
                }
            }
            for v in &mut extra[..self.metric_columns.len()] {
                *v /= n.max(1) as f64;
            }
        }
        let info = metrics::information_fraction(self.medium.heard(), &self.roster.alive);
        let m = TickMetrics {
            tick: k,
            time: self.time(),
            segregation,
            information_fraction: info,
            traffic: self.medium.last,
            alive: self.roster.alive.iter().filter(|a| **a).count() as u32,
            collisions,
            extra,
        };
        let disconnected = self.check_connected_groups && {
            swarmseg_control::estimator::group_graph_connected(
                &self.positions,
                &self.group_ids,
                &self.roster.alive,
                self.scenario.comm_radius,
            )
            .iter()
            .any(|c| !c)
        };
        let p = &mut self.progress;
        if disconnected && let Some(t) = p.disconnected_group_ticks.as_mut() {
            *t += 1;
        }
        if collisions > 0 {
            p.collisions += u64::from(collisions);
            p.first_collision_tick.get_or_insert(k);
        }
        p.ticks_run = k + 1;
        p.information_sum += info;
        if p.first_segregated_tick.is_none() {
            p.information_sum_to_segregation += info;
        }
        if segregation.segregated() {
            p.first_segregated_tick.get_or_insert(k);
            p.settled_tick.get_or_insert(k);
        } else {
            p.settled_tick = None;
        }
        m
    }

    /// Step 5: on a recorded tick (and the last), the uniformity error, the minimum distance,
    /// the hull overlap, and the trajectory and metrics rows.
    fn record(
        &mut self,
        recorder: Option<&mut Recorder>,
        m: &TickMetrics,
    ) -> Result<(), crate::WorldError> {
        let k = self.tick;
        let last_tick = k + 1 == self.scenario.steps;
        let recorded = k % self.scenario.record_every == 0 || last_tick;
        let mut uniformity = f64::NAN;
        if recorded || recorder.is_none() && last_tick {
            let reference = match self.measure {
                Measure::RadialOrder { reference } => reference,
                Measure::CrossPairsWithinRange { .. } | Measure::DiscIntersection { .. } => None,
            };
            let centre = self.centre(reference);
            uniformity = metrics::uniformity_error(
                &self.positions,
                &self.groups,
                &self.roster.alive,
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
                &self.roster.visible,
                &self.actions,
                self.parallel.applies(self.states.len()),
            )?;
            // the Santos et al. hull overlap of cluster segregation along curves
            let hull_radius = match self.measure {
                Measure::CrossPairsWithinRange { robot_radius } => Some(robot_radius),
                _ => None,
            };
            let overlap = hull_radius.map(|rb| {
                swarmseg_core::cluster::cluster_overlap(
                    &self.positions,
                    &self.groups,
                    &self.roster.alive,
                    self.scenario.dims,
                    rb,
                )
            });
            if overlap.is_some() {
                self.progress.last_overlap = overlap;
            }
            rec.metrics_row(m, uniformity, dmin, overlap)?;
        }
        let keep = self.progress.last.map_or(f64::NAN, |l| l.1);
        self.progress.last = Some((
            m.segregation,
            if uniformity.is_nan() {
                keep
            } else {
                uniformity
            },
        ));
        Ok(())
    }

    /// Step 6: every alive simulated body advances one tick; a state that stops being finite
    /// ends the run (DIVERGED).
    fn act(&mut self) {
        let n = self.states.len();
        let (alive, external) = (&self.roster.alive, &self.roster.external);
        let bad = if self.parallel.applies(n) && n >= PARALLEL_ACT_FROM {
            self.bodies.step_parallel(
                |i| alive[i] && !external[i],
                &mut self.states,
                &mut self.positions,
                &self.actions,
            )
        } else {
            self.bodies.step_serial(
                |i| alive[i] && !external[i],
                &mut self.states,
                &mut self.positions,
                &self.actions,
            )
        };
        if bad {
            // a run whose numbers blew up proves nothing: stop it and say so
            self.progress.diverged_tick = Some(self.tick);
            self.progress.settled_tick = None;
            self.progress.last = None;
        }
    }

    /// The centre radial order is measured from: the reference point (radial Scenario 2), else
    /// the mean of the alive robots' virtual points (the rendezvous point), else their centroid.
    fn centre(&self, reference: Option<Vec3>) -> Vec3 {
        if let Some(c) = reference {
            return c;
        }
        let mut sum = Vec3::zeros();
        let mut n = 0usize;
        for (a, alive) in self.actions.iter().zip(&self.roster.alive) {
            if let (Some(z), true) = (a.virtual_point, *alive) {
                sum += z;
                n += 1;
            }
        }
        if n == 0 {
            for (s, alive) in self.states.iter().zip(&self.roster.alive) {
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
        self.medium.ensure_grid(&self.positions, &self.roster.alive);
        let mut cand = std::mem::take(&mut self.cand);
        let mut sizes = std::mem::take(&mut self.group_counts);
        sizes.clear();
        sizes.resize(self.scenario.group_sizes.len(), 0);
        for i in 0..self.positions.len() {
            if !self.roster.alive[i] {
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
                robots: n,
            },
            collisions,
        )
    }

    /// Abstraction segregation (Sec. 3.2): the summed pairwise intersection of the groups'
    /// discs/balls (3.7, 3.10); the pairs are group pairs, wrong when their discs intersect.
    fn disc_intersection(&self, dims: u8) -> SegregationError {
        let d = swarmseg_control::abstraction::disc_intersection_pairs(
            &self.positions,
            &self.group_ids,
            &self.roster.alive,
            dims,
        );
        SegregationError {
            wrong_pairs: d.intersecting_pairs,
            cross_pairs: d.pairs,
            value: d.total,
            thesis_scale: None,
        }
    }

    /// Smallest distance between two alive robots: from the medium's range lists (or its
    /// grid) when some pair is within R_com, else by brute force.
    fn min_distance(&mut self) -> f64 {
        let best = self
            .medium
            .least_distance(&self.positions, &self.roster.alive);
        if best.is_finite() {
            best
        } else {
            metrics::min_distance(&self.positions, &self.roster.alive)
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
    /// Round 0 of a tick: nothing has been sent in this tick's rounds yet.
    empty_inbox: bool,
}

impl<'a, M: Clone> Senses<'a, M> {
    fn of(
        tick: u64,
        dt: f64,
        states: &'a [BodyState],
        medium: &'a Medium<M>,
        faults: &crate::faults::Faults,
        seed: u64,
    ) -> Self {
        Senses {
            tick,
            time: tick as f64 * dt,
            states,
            medium,
            seed,
            noise: faults.position_std,
            empty_inbox: false,
        }
    }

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
            inbox: if self.empty_inbox {
                swarmseg_control::Inbox::empty()
            } else {
                self.medium.inbox(i)
            },
        }
    }
    /// Ask the CPU to fetch the first cache line of every message in robot i's inbox, so that
    /// they arrive while the robots before it are stepped (a receiver's neighbours' messages
    /// lie anywhere in the arena: at thousands of robots the first read of each was a cache
    /// miss, a quarter of the radial controller's time). A hint only: no effect on any value.
    #[inline]
    pub fn prefetch(&self, i: usize) {
        if self.empty_inbox || i >= self.states.len() {
            return;
        }
        let inbox = self.medium.inbox(i);
        for d in inbox.deliveries {
            if let Some(m) = inbox.messages.get(d.index as usize) {
                prefetch_line(m);
            }
        }
    }

    pub fn tick(&self) -> u64 {
        self.tick
    }
    pub fn time(&self) -> f64 {
        self.time
    }
}

/// A hint to bring the cache line holding `*x` towards the core (no effect on values).
#[inline(always)]
pub(crate) fn prefetch_line<T>(x: &T) {
    #[cfg(target_arch = "x86_64")]
    // SAFETY: a prefetch never faults and reads nothing the program sees; SSE is part of the
    // x86_64 baseline.
    unsafe {
        core::arch::x86_64::_mm_prefetch::<{ core::arch::x86_64::_MM_HINT_T0 }>(
            (x as *const T).cast::<i8>(),
        );
    }
    #[cfg(not(target_arch = "x86_64"))]
    let _ = x;
}
