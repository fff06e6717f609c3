//! Where a small swarm's tick goes, in two parts (issue 17: how much of targets 1 and 3 any
//! change outside the controller could still buy; docs/benchmarks.md, session 16):
//!
//! - **controllers**: every robot's `RobotBrain::step` (Alg. 4.2's heuristic over the inbox,
//!   the angle law, `sin_cos`, the consensus over the inbox, the broadcast), with the engine's
//!   `begin_tick` and the observations they read;
//! - **engine**: `Engine::finish_tick` — routing (the range lists, the inboxes, the message
//!   arena), the measures (the Groß error, the information fraction) and the bodies' step.
//!
//! The loop is `sim::step_brains`'s serial one written out with a clock between the two parts
//! (a tick of radial Scenario 2 has no communication rounds); a twin `Sim` stepped the usual
//! way must end on the same bits, or the example panics.
//!
//!     cargo run --release -p swarmseg-world --example phases            # the criterion bench's N = 100
//!     cargo run --release -p swarmseg-world --example phases -- bench N # … of N robots in groups of 10
//!     cargo run --release -p swarmseg-world --example phases -- fig518 STEPS   # batch fig-5-18's cells
//!
//! `bench N`: the setup of `benches/engine_step.rs` (the default scenario, groups of 10, σ
//! scaled with √N, 5,000 ticks of warm-up), then 30 blocks of 2,000 ticks; prints the two
//! parts of the 5 fastest blocks (the machine is noisy; the fastest blocks are the least
//! disturbed) and the engine's share. `fig518 STEPS`: the 90 cells of `swarmseg batch fig-5-18`
//! (`examples/radial-s2.toml`, 2–10 groups × 1–10 robots, seed 1 + 100·M + n, every 25th tick
//! recorded), STEPS ticks each, the two parts summed over all cells.
//!
//! If the engine's part cost nothing, a tick would cost the controllers' part alone: the
//! printed "ceiling" is that speed-up over today, an upper bound on what any change of routing,
//! measuring and stepping can give without touching the controller.

use std::time::{Duration, Instant};
use swarmseg_control::radial::Radial;
use swarmseg_world::scenario::{InitialFile, ScenarioFile};
use swarmseg_world::sim::Sim;

/// Step `sim` one tick as `Sim::step` does, serially; returns (controllers, engine) times.
fn timed_tick(sim: &mut Sim<Radial>) -> (Duration, Duration) {
    let dt = sim.engine.scenario().dt;
    let t0 = Instant::now();
    let _ = sim.engine.begin_tick();
    assert_eq!(
        sim.engine.rounds(),
        0,
        "a scenario with communication rounds"
    );
    let (senses, actions, alive) = sim.engine.sense_and_actions();
    for (i, (brain, out)) in sim.brains.iter_mut().zip(actions.iter_mut()).enumerate() {
        if alive[i] {
            brain.step(dt, &senses.observation(i), out);
        }
    }
    let t1 = Instant::now();
    sim.engine.finish_tick(None).expect("tick");
    (t1 - t0, t1.elapsed())
}

/// The same bits as the usual step: both sims' bodies bit-equal.
fn check_twin(timed: &Sim<Radial>, twin: &Sim<Radial>) {
    let same = timed
        .engine
        .states()
        .iter()
        .zip(twin.engine.states())
        .all(|(a, b)| {
            a.position
                .iter()
                .zip(&b.position)
                .all(|(x, y)| x.to_bits() == y.to_bits())
                && a.velocity
                    .iter()
                    .zip(&b.velocity)
                    .all(|(x, y)| x.to_bits() == y.to_bits())
        });
    assert!(same, "the timed loop left the bits of Sim::step");
}

fn report(label: &str, controllers: Duration, engine: Duration, robot_steps: u64) {
    let (c, e) = (controllers.as_secs_f64(), engine.as_secs_f64());
    println!(
        "{label}: controllers {:.1} ns, engine {:.1} ns a robot-step; engine {:.1} % of the \
         tick; ceiling without the engine {:.2}×",
        c / robot_steps as f64 * 1e9,
        e / robot_steps as f64 * 1e9,
        100.0 * e / (c + e),
        (c + e) / c
    );
}

fn bench(n: u32) {
    let mut f = ScenarioFile::default_scenario();
    f.groups.sizes = vec![10; (n / 10).max(1) as usize];
    f.steps = u64::MAX;
    let robots: u32 = f.groups.sizes.iter().sum();
    if let InitialFile::Normal { std, .. } = &mut f.initial {
        *std = 5.0 * (f64::from(robots) / 15.0).sqrt();
    }
    let scenario = f.validate().expect("scenario");
    let mut sim = Sim::<Radial>::new(scenario.clone());
    let mut twin = Sim::<Radial>::new(scenario);
    for _ in 0..5_000 {
        sim.step(None).expect("tick");
        twin.step(None).expect("tick");
    }
    const BLOCK: u64 = 2_000;
    let mut blocks = Vec::new();
    for _ in 0..30 {
        let (mut c, mut e) = (Duration::ZERO, Duration::ZERO);
        for _ in 0..BLOCK {
            let (a, b) = timed_tick(&mut sim);
            c += a;
            e += b;
        }
        blocks.push((c, e));
    }
    for _ in 0..30 * BLOCK {
        twin.step(None).expect("tick");
    }
    check_twin(&sim, &twin);
    blocks.sort_by_key(|(c, e)| *c + *e);
    for (k, &(c, e)) in blocks[..5].iter().enumerate() {
        report(
            &format!("N = {robots}, block {}", k + 1),
            c,
            e,
            BLOCK * u64::from(robots),
        );
    }
}

fn fig518(steps: u64) {
    let base = ScenarioFile::parse(
        include_str!("../../../examples/radial-s2.toml"),
        std::path::Path::new("radial-s2.toml"),
    )
    .expect("radial-s2.toml");
    let (mut c, mut e, mut robot_steps) = (Duration::ZERO, Duration::ZERO, 0u64);
    for m in 2..=10u32 {
        for n in 1..=10u32 {
            let mut f = base.clone();
            f.groups.sizes = vec![n; m as usize];
            f.steps = steps;
            f.record.every = 25; // as fig518_ticks: the batch's 50,000 steps / 2,000
            f.seed = 1 + 100 * u64::from(m) + u64::from(n);
            let scenario = f.validate().expect("scenario");
            let mut sim = Sim::<Radial>::new(scenario.clone());
            while !sim.engine.is_done() {
                let (a, b) = timed_tick(&mut sim);
                c += a;
                e += b;
            }
            if m == 2 && n == 1 {
                let mut twin = Sim::<Radial>::new(scenario);
                while !twin.engine.is_done() {
                    twin.step(None).expect("tick");
                }
                check_twin(&sim, &twin);
            }
            robot_steps += steps * u64::from(m * n);
        }
    }
    report(
        &format!("fig-5-18's 90 cells, {steps} ticks each"),
        c,
        e,
        robot_steps,
    );
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    match args.first().map(String::as_str) {
        None => bench(100),
        Some("bench") => bench(args.get(1).map_or(100, |s| s.parse().expect("N"))),
        Some("fig518") => fig518(args.get(1).map_or(3_000, |s| s.parse().expect("STEPS"))),
        Some(other) => panic!("unknown mode {other:?}: bench [N] or fig518 [STEPS]"),
    }
}
