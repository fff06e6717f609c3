//! The in-process driver: every controller is called directly, in robot-id order.
//!
//! [`Sim<K>`] is typed by the controller kind; [`AnySim`] is the one a scenario names, built
//! through the registry ([`ControllerSpec::visit`](swarmseg_control::ControllerSpec::visit))
//! without naming any kind here.

use crate::WorldError;
use crate::engine::{Engine, Progress, TickMetrics};
use crate::medium::Traffic;
use crate::recorder::{Recorder, Summary};
use crate::scenario::Scenario;
use swarmseg_control::registry::BuildCtx;
use swarmseg_control::{Controller, ControllerKind, KindVisitor, RobotBrain};
use swarmseg_core::RobotId;
use swarmseg_core::rng::{Purpose, robot_rng};

/// Robot `i`'s brain for a scenario whose controller is `K`: its controller built from the
/// spec, and its own stream (seed, i). The robot process builds it the same way.
pub fn brain<K: ControllerKind>(scenario: &Scenario, spec: &K::Spec, i: usize) -> RobotBrain<K> {
    let mut rng = robot_rng(scenario.seed, i as u32, Purpose::Controller);
    let group = scenario.groups[i];
    let controller = K::build(
        spec,
        BuildCtx {
            robot: RobotId(i as u32),
            group,
            group_sizes: &scenario.group_sizes,
            rng: &mut rng,
        },
    );
    RobotBrain {
        controller,
        rng,
        robot: RobotId(i as u32),
        group,
    }
}

pub struct Sim<K: ControllerKind> {
    pub engine: Engine<K::Msg>,
    pub brains: Vec<RobotBrain<K>>,
}

impl<K: ControllerKind> Sim<K> {
    /// The `Sim` of a scenario whose controller is `K` (panics for another kind: use
    /// [`AnySim`] when the scenario decides).
    pub fn new(scenario: Scenario) -> Self {
        typed::<K>(scenario)
    }

    /// One brain per robot and the engine, for a scenario whose controller is `K`.
    pub fn with_spec(scenario: Scenario, spec: &K::Spec) -> Self {
        let brains = (0..scenario.groups.len())
            .map(|i| brain::<K>(&scenario, spec, i))
            .collect();
        Sim {
            engine: Engine::new(scenario),
            brains,
        }
    }

    /// One tick: sense and control every alive robot in id order, then route, measure, record,
    /// act ([`step_brains`]).
    pub fn step(&mut self, recorder: Option<&mut Recorder>) -> Result<TickMetrics, WorldError> {
        step_brains(&mut self.engine, &mut self.brains, recorder)
    }
}

/// One tick of `engine` with one brain per robot, of any [`Controller`] (not only a registered
/// kind: the Python package steps controllers written in Python through it): regroup faults,
/// the communication rounds, every alive robot's step (in id order, or spread over threads as
/// [`Engine::parallel`] says: the same bits), then route, measure, record, act.
pub fn step_brains<C: Controller>(
    engine: &mut Engine<C::Msg>,
    brains: &mut [RobotBrain<C>],
    recorder: Option<&mut Recorder>,
) -> Result<TickMetrics, WorldError> {
    let dt = engine.scenario().dt;
    for &(r, f) in engine.begin_tick() {
        if let crate::faults::RobotFault::Regroup { group } = f {
            brains[r as usize].regroup(swarmseg_core::GroupId(group));
        }
    }
    let rounds = engine.rounds();
    let parallel = engine.parallel().applies(brains.len());
    for r in 0..rounds {
        let (senses, outs, active) = engine.round_senses(r);
        each_robot(
            parallel,
            brains,
            outs,
            |_| {},
            |i, brain, out| {
                if active[i] {
                    brain.round(dt, r, &senses.observation(i), out);
                }
            },
        );
        if r + 1 < rounds {
            engine.route_round();
        }
    }
    let (senses, actions, alive) = engine.sense_and_actions();
    let inbox_ahead = |i: usize| senses.prefetch(i);
    each_robot(parallel, brains, actions, inbox_ahead, |i, brain, out| {
        if alive[i] {
            brain.step(dt, &senses.observation(i), out);
        }
    });
    engine.finish_tick(recorder)
}

/// How many robots ahead [`each_robot`] asks for the brain, action and inbox it will read.
const PREFETCH_AHEAD: usize = 2;
/// From how many robots on it asks: below, the messages (272 bytes each for the radial
/// controller) stay in the caches and the hint only costs (0.97× at 100 robots, 1.25× at
/// 10,000: `scripts/bench-scaling.sh`, docs/benchmarks.md).
const PREFETCH_FROM: usize = 1024;

/// Every cache line of `*x`, asked for ahead of its use (a hint: no effect on values).
#[inline(always)]
fn prefetch_all<T>(x: &T) {
    let p = (x as *const T).cast::<u8>();
    let mut off = 0;
    while off < std::mem::size_of::<T>() {
        // SAFETY: `off` stays inside `*x`, a live object
        crate::engine::prefetch_line(unsafe { &*p.add(off) });
        off += 64;
    }
}

/// Call `f(i, brain_i, action_i)` for every robot: in id order on this thread, or spread over
/// rayon's threads in chunks (of [`PARALLEL_CHUNK`] from [`PREFETCH_FROM`] robots on, else
/// 64), each chunk in id order. Each call reads only shared state and writes only robot i's
/// brain and action, so both ways give the same bits (tested: `tests/parallel.rs`). From
/// [`PREFETCH_FROM`] robots on, robot i + [`PREFETCH_AHEAD`]'s brain and action are fetched
/// while robot i steps (within its chunk), and `ahead(i + PREFETCH_AHEAD)` may fetch what else
/// it will read.
fn each_robot<B: Send, A: Send>(
    parallel: bool,
    brains: &mut [B],
    actions: &mut [A],
    ahead: impl Fn(usize) + Sync,
    f: impl Fn(usize, &mut B, &mut A) + Sync,
) {
    use rayon::prelude::*;
    let prefetch = brains.len() >= PREFETCH_FROM;
    if parallel {
        // tasks long enough for the prefetch to run ahead, and finer below its size (1,000
        // robots: 0.95x with tasks of 256)
        let chunk = if prefetch { PARALLEL_CHUNK } else { 64 };
        brains
            .par_chunks_mut(chunk)
            .zip(actions.par_chunks_mut(chunk))
            .enumerate()
            .for_each(|(c, (b, a))| in_order(c * chunk, b, a, prefetch, &ahead, &f));
    } else {
        in_order(0, brains, actions, prefetch, &ahead, &f);
    }
}

/// Robots per task of a parallel [`each_robot`]: enough for the prefetch to run ahead.
const PARALLEL_CHUNK: usize = 256;

/// [`each_robot`] over one run of robots whose first id is `base`, in id order.
fn in_order<B, A>(
    base: usize,
    brains: &mut [B],
    actions: &mut [A],
    prefetch: bool,
    ahead: &impl Fn(usize),
    f: &impl Fn(usize, &mut B, &mut A),
) {
    for i in 0..brains.len() {
        let j = i + PREFETCH_AHEAD;
        if prefetch && j < brains.len() {
            prefetch_all(&brains[j]);
            prefetch_all(&actions[j]);
            ahead(base + j);
        }
        f(base + i, &mut brains[i], &mut actions[i]);
    }
}

/// What a driver needs of a `Sim` whatever its controller kind.
pub trait SimDriver: Send {
    fn step(&mut self, recorder: Option<&mut Recorder>) -> Result<TickMetrics, WorldError>;
    fn is_done(&self) -> bool;
    fn tick(&self) -> u64;
    fn last_metrics(&self) -> Option<TickMetrics>;
    fn progress(&self) -> Progress;
    fn traffic(&self) -> Traffic;
    fn summary(&self, mode: &str, wall: f64, interrupted: bool) -> Summary;
    /// What a live viewer is shown of the tick just run (reads the engine, changes nothing).
    fn live_frame(&self) -> Option<crate::live::LiveFrame>;
    /// The bodies now (after the last tick run), robot-id order.
    fn states(&self) -> &[swarmseg_core::dynamics::BodyState];
    /// Each robot's group now (regroup faults change it).
    fn groups(&self) -> &[u16];
    /// Which robots are alive now.
    fn alive(&self) -> &[bool];
    /// Simulated time now, seconds.
    fn time(&self) -> f64;
    /// Spread the per-robot work of a tick over threads, or not ([`crate::parallel`]); the
    /// bits do not change.
    fn set_parallel(&mut self, p: crate::parallel::Parallel);
}

impl<K: ControllerKind> SimDriver for Sim<K> {
    fn step(&mut self, recorder: Option<&mut Recorder>) -> Result<TickMetrics, WorldError> {
        Sim::step(self, recorder)
    }
    fn is_done(&self) -> bool {
        self.engine.is_done()
    }
    fn tick(&self) -> u64 {
        self.engine.tick()
    }
    fn last_metrics(&self) -> Option<TickMetrics> {
        self.engine.last_metrics().copied()
    }
    fn progress(&self) -> Progress {
        *self.engine.progress()
    }
    fn traffic(&self) -> Traffic {
        self.engine.traffic()
    }
    fn summary(&self, mode: &str, wall: f64, interrupted: bool) -> Summary {
        Summary::from_engine(&self.engine, mode, wall, interrupted)
    }
    fn live_frame(&self) -> Option<crate::live::LiveFrame> {
        crate::live::LiveFrame::of_engine(&self.engine)
    }
    fn states(&self) -> &[swarmseg_core::dynamics::BodyState] {
        self.engine.states()
    }
    fn groups(&self) -> &[u16] {
        self.engine.groups()
    }
    fn alive(&self) -> &[bool] {
        self.engine.alive()
    }
    fn time(&self) -> f64 {
        self.engine.time()
    }
    fn set_parallel(&mut self, p: crate::parallel::Parallel) {
        self.engine.set_parallel(p);
    }
}

/// A `Sim` of whichever controller the scenario names.
pub struct AnySim(Box<dyn SimDriver>);

struct MakeSim(Scenario);

impl KindVisitor for MakeSim {
    type Output = Box<dyn SimDriver>;
    fn visit<K: ControllerKind>(self, spec: &K::Spec) -> Self::Output {
        Box::new(Sim::<K>::with_spec(self.0, spec))
    }
}

impl AnySim {
    pub fn new(scenario: Scenario) -> Self {
        let spec = scenario.controller;
        AnySim(spec.visit(MakeSim(scenario)))
    }
}

impl std::ops::Deref for AnySim {
    type Target = dyn SimDriver;
    fn deref(&self) -> &Self::Target {
        &*self.0
    }
}

impl std::ops::DerefMut for AnySim {
    fn deref_mut(&mut self) -> &mut Self::Target {
        &mut *self.0
    }
}

/// A typed `Sim` for callers that know the kind (tests, benches): the spec comes from the
/// scenario; panics if the scenario names another kind.
pub fn typed<K: ControllerKind>(scenario: Scenario) -> Sim<K> {
    struct Typed<K>(Scenario, std::marker::PhantomData<K>);
    impl<K: ControllerKind> KindVisitor for Typed<K> {
        type Output = Sim<K>;
        fn visit<J: ControllerKind>(self, spec: &J::Spec) -> Sim<K> {
            let spec: &dyn std::any::Any = spec;
            let spec = spec.downcast_ref::<K::Spec>().unwrap_or_else(|| {
                panic!(
                    "a {} scenario asked for a {} sim",
                    self.0.controller.name(),
                    K::NAME
                )
            });
            Sim::with_spec(self.0, spec)
        }
    }
    let spec = scenario.controller;
    spec.visit(Typed::<K>(scenario, std::marker::PhantomData))
}
