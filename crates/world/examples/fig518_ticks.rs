//! The cells of `swarmseg batch fig-5-18` (radial Scenario 2 from examples/radial-s2.toml,
//! 2–10 groups × 1–10 robots, seed 1 + 100·M + n), run one after another on one thread, for
//! quick A/B timing of the engine without building the `swarmseg` binary:
//!
//!     cargo run --release -p swarmseg-world --example fig518_ticks -- STEPS [N_MAX]
//!
//! Records every 25th tick as the 50,000-step batch does (it decides when the uniformity
//! error is computed). Prints the wall time, the robot-steps per second and a checksum of every tick's segregation
//! error and information fraction (equal checksums: the same bits).

use std::time::Instant;
use swarmseg_world::scenario::ScenarioFile;
use swarmseg_world::sim::AnySim;

fn main() {
    let mut args = std::env::args().skip(1);
    let steps: u64 = args.next().map_or(10_000, |s| s.parse().expect("STEPS"));
    let n_max: u32 = args.next().map_or(100, |s| s.parse().expect("N_MAX"));
    let base = ScenarioFile::parse(
        include_str!("../../../examples/radial-s2.toml"),
        std::path::Path::new("radial-s2.toml"),
    )
    .expect("radial-s2.toml");
    let (mut sum, mut robot_steps) = (0u64, 0u64);
    let t = Instant::now();
    for m in 2..=10u32 {
        for n in 1..=10u32 {
            if m * n > n_max {
                continue;
            }
            let mut f = base.clone();
            f.groups.sizes = vec![n; m as usize];
            f.steps = steps;
            f.record.every = 25; // what the batch's 50,000 steps give (steps / 2,000)
            f.seed = 1 + 100 * u64::from(m) + u64::from(n);
            let mut sim = AnySim::new(f.validate().expect("scenario"));
            while !sim.is_done() {
                let k = sim.step(None).expect("step");
                sum = sum
                    .rotate_left(7)
                    .wrapping_add(k.segregation.value().to_bits())
                    .wrapping_add(k.information_fraction.to_bits());
            }
            robot_steps += steps * u64::from(m * n);
        }
    }
    let s = t.elapsed().as_secs_f64();
    println!(
        "{s:.3} s, {:.3} M robot-steps/s, checksum {sum:016x}",
        robot_steps as f64 / s / 1e6
    );
}
