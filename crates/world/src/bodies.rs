//! The robots' bodies (step 6 of the tick, `crate::engine`): the double integrator of eq.
//! (4.1), the author's velocity commands, or differential-drive unicycles (App. A.1.2), each
//! stepped one tick under its action, serially or in chunks over rayon's threads.

use crate::scenario::Scenario;
use swarmseg_control::Action;
use swarmseg_core::Vec3;
use swarmseg_core::dynamics::{BodyState, Integrator};
use swarmseg_core::unicycle::{self, UnicycleState};

/// The initial heading of unicycle robot i: uniform in [-π, π), drawn from (seed, i), so that a
/// scenario's seed fixes it as it fixes the positions.
pub fn initial_heading(seed: u64, robot: u32) -> f64 {
    let w = swarmseg_core::rng::hash_words(&[seed, u64::from(robot), 0x756e_6963_7963_6c65]);
    ((w >> 11) as f64 / (1u64 << 53) as f64) * std::f64::consts::TAU - std::f64::consts::PI
}

/// A body farther than this from the origin (metres, any coordinate) has diverged: no
/// scenario of the thesis spans more than kilometres, and the range grid cannot index it.
pub const DIVERGED_BEYOND: f64 = 1e9;

/// From this many robots a parallel tick integrates the bodies on rayon's threads too (below,
/// a chunk of bodies is less work than handing it over).
pub(crate) const PARALLEL_ACT_FROM: usize = 4096;

/// The bodies of the simulated robots, decided once in [`Engine::new`](crate::engine::Engine::new) from `[physics]`.
/// A bridged (external) robot's body is not stepped whatever the kind.
#[derive(Clone, Debug)]
pub enum Bodies {
    /// The double integrator of eq. (4.1): the state is the body.
    DoubleIntegrator(Integrator),
    /// The double integrator driven by velocity commands, the author's Robotarium
    /// discretisation (`[physics] integrator = "velocity_command"`).
    VelocityCommand(swarmseg_core::dynamics::VelocityCommand),
    /// Differential-drive robots (App. A.1.2): each [`UnicycleState`] is the pose; the
    /// engine's `BodyState` is the controlled point at d_a ahead of the axle and its velocity.
    Unicycle {
        body: crate::scenario::UnicycleBody,
        dt: f64,
        poses: Vec<UnicycleState>,
    },
}

impl Bodies {
    /// The bodies of `scenario`; unicycles start at rest, headings from (seed, robot), with
    /// their controlled point where the scenario put the robot (velocities are set to zero).
    pub(crate) fn new(scenario: &Scenario, states: &mut [BodyState]) -> Self {
        let Some(body) = scenario.unicycle else {
            return match scenario.velocity_command {
                Some(cmd) => Bodies::VelocityCommand(cmd),
                None => Bodies::DoubleIntegrator(scenario.integrator),
            };
        };
        let d = body.projection_distance;
        let poses = states
            .iter_mut()
            .enumerate()
            .map(|(i, s)| {
                let th = initial_heading(scenario.seed, i as u32);
                s.velocity = Vec3::zeros();
                UnicycleState::at_rest(s.position.x - d * th.cos(), s.position.y - d * th.sin(), th)
            })
            .collect();
        Bodies::Unicycle {
            body,
            dt: scenario.dt,
            poses,
        }
    }

    /// Every moving body (`moves(i)`: alive and simulated) one tick, in id order on this
    /// thread, with each robot's position copied out and the divergence test: one chunk of
    /// [`Bodies::step_parallel`], the kind of body matched once for the swarm. (Matched per
    /// robot, the step was a call, and the test read the state back as 16-byte loads of what
    /// the call had just stored 8 bytes at a time, which the processor cannot forward: ~10 %
    /// of `swarmseg batch fig-5-18`'s samples, in the loads after the call.)
    pub(crate) fn step_serial(
        &mut self,
        moves: impl Fn(usize) -> bool,
        states: &mut [BodyState],
        positions: &mut [Vec3],
        actions: &[Action<impl Send + Sync>],
    ) -> bool {
        let accel = |k: usize| &actions[k].accel;
        match self {
            Bodies::Unicycle { body, dt, poses } => {
                let advance =
                    |k: usize, s: &mut BodyState| drive(body, *dt, &mut poses[k], s, accel(k));
                step_chunk(0, states, positions, &moves, advance)
            }
            Bodies::DoubleIntegrator(integ) => {
                step_chunk(0, states, positions, &moves, |k, s| integ.step(s, accel(k)))
            }
            Bodies::VelocityCommand(cmd) => {
                step_chunk(0, states, positions, &moves, |k, s| cmd.step(s, accel(k)))
            }
        }
    }

    /// Every moving body (`moves(i)`: alive and simulated) one tick on rayon's threads, in
    /// chunks of robots (each body depends only on its own state and action: the same numbers
    /// as the loop of `Engine::act`); true if any state stopped being finite.
    pub(crate) fn step_parallel(
        &mut self,
        moves: impl Fn(usize) -> bool + Sync,
        states: &mut [BodyState],
        positions: &mut [Vec3],
        actions: &[Action<impl Send + Sync>],
    ) -> bool {
        use rayon::prelude::*;
        const CHUNK: usize = 1024;
        let accel = |c: usize, k: usize| &actions[c * CHUNK + k].accel;
        let bodies = states
            .par_chunks_mut(CHUNK)
            .zip(positions.par_chunks_mut(CHUNK))
            .enumerate();
        match self {
            Bodies::Unicycle { body, dt, poses } => bodies
                .zip(poses.par_chunks_mut(CHUNK))
                .map(|((c, (st, pos)), poses)| {
                    let advance = |k: usize, s: &mut BodyState| {
                        drive(body, *dt, &mut poses[k], s, accel(c, k))
                    };
                    step_chunk(c * CHUNK, st, pos, &moves, advance)
                })
                .reduce(|| false, |a, b| a || b),
            Bodies::DoubleIntegrator(integ) => bodies
                .map(|(c, (st, pos))| {
                    step_chunk(c * CHUNK, st, pos, &moves, |k, s| {
                        integ.step(s, accel(c, k))
                    })
                })
                .reduce(|| false, |a, b| a || b),
            Bodies::VelocityCommand(cmd) => bodies
                .map(|(c, (st, pos))| {
                    step_chunk(c * CHUNK, st, pos, &moves, |k, s| cmd.step(s, accel(c, k)))
                })
                .reduce(|| false, |a, b| a || b),
        }
    }

    /// Body i stops where it is.
    pub(crate) fn halt(&mut self, i: usize) {
        if let Bodies::Unicycle { poses, .. } = self {
            poses[i].v = 0.0;
            poses[i].omega = 0.0;
        }
    }

    pub(crate) fn unicycles(&self) -> &[UnicycleState] {
        match self {
            Bodies::Unicycle { poses, .. } => poses,
            Bodies::DoubleIntegrator(_) | Bodies::VelocityCommand(_) => &[],
        }
    }
}

/// One chunk of [`Bodies::step_parallel`], its first robot `base`: `advance(k, state)` steps
/// the chunk's k-th body if it moves; true if a stepped state diverged.
fn step_chunk(
    base: usize,
    states: &mut [BodyState],
    positions: &mut [Vec3],
    moves: &impl Fn(usize) -> bool,
    mut advance: impl FnMut(usize, &mut BodyState),
) -> bool {
    let mut bad = false;
    for (k, (st, p)) in states.iter_mut().zip(positions).enumerate() {
        if moves(base + k) {
            advance(k, st);
            *p = st.position;
            bad |= diverged(st);
        }
    }
    bad
}

/// A unicycle's pose one tick on under the controlled point's acceleration `u`, and the
/// controlled point's state from it.
fn drive(
    body: &crate::scenario::UnicycleBody,
    dt: f64,
    pose: &mut UnicycleState,
    state: &mut BodyState,
    u: &Vec3,
) {
    let d = body.projection_distance;
    *pose = unicycle::drive(pose, d, u, body.mode, &body.limits, dt);
    let (p, v) = pose.projection(d);
    *state = BodyState {
        position: p,
        velocity: v,
    };
}

/// A state that ends the run: one sum per body, so any NaN or infinity makes it non-finite
/// (bridged bodies come from reports the link already checked), or a position past
/// [`DIVERGED_BEYOND`]. The sums in nalgebra's order ((x + y) + z), the bound tested per
/// coordinate: for a finite position, what `amax() > DIVERGED_BEYOND` says, without its
/// generic fold (~40 instructions a robot and tick).
#[inline]
pub(crate) fn diverged(st: &BodyState) -> bool {
    let (p, v) = (&st.position, &st.velocity);
    let sum = (p.x + p.y + p.z) + (v.x + v.y + v.z);
    !sum.is_finite()
        || p.x.abs() > DIVERGED_BEYOND
        || p.y.abs() > DIVERGED_BEYOND
        || p.z.abs() > DIVERGED_BEYOND
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    /// [`diverged`] says what nalgebra's sums and `amax` said, on finite, huge, overflowing,
    /// infinite and NaN coordinates.
    #[test]
    fn diverged_equals_the_sums_and_amax() {
        let by_nalgebra = |st: &BodyState| {
            !(st.position.sum() + st.velocity.sum()).is_finite()
                || st.position.amax() > DIVERGED_BEYOND
        };
        let special = [
            0.0,
            -0.0,
            1.0,
            -3.5,
            DIVERGED_BEYOND,
            -DIVERGED_BEYOND,
            DIVERGED_BEYOND * (1.0 + f64::EPSILON),
            -2e9,
            1e308,
            -1e308,
            f64::MAX,
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::NAN,
        ];
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        for _ in 0..200_000 {
            let mut c = [0.0; 6];
            for x in &mut c {
                *x = if rng.random_bool(0.5) {
                    special[rng.random_range(0..special.len())]
                } else {
                    rng.random_range(-2e9..2e9)
                };
            }
            let st = BodyState {
                position: Vec3::new(c[0], c[1], c[2]),
                velocity: Vec3::new(c[3], c[4], c[5]),
            };
            assert_eq!(diverged(&st), by_nalgebra(&st), "{st:?}");
        }
    }
}
