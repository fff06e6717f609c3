//! The engine's scaling curve in one process (issue 17, target 2): radial Scenario 2
//! (examples/radial-s2.toml) in groups of 10, the initial spread scaled with √N so that the
//! density stays that of 15 robots at σ = 5 m (σ = 5·√(N/15) m, as in docs/benchmarks.md,
//! "Parallel tick"), no recorder, one thread:
//!
//!     cargo run --release -p swarmseg-world --example scaling -- [N …]
//!
//! For each N: a short warm-up, then ticks until ~`ROBOT_STEPS` robot-steps (at least 5
//! ticks). Prints ticks/s, robot-steps/s, the mean number of messages each robot received per
//! tick (k, range neighbours) and the time per robot-step and per delivered message, so a cost
//! O(N·k) shows as a flat ns/(robot-step·(1 + k)) column, and the inverse of the median tick's
//! time (less moved than the mean by a moment of stolen CPU: `COLUMN=8
//! scripts/compare-scaling.sh` compares it). `scripts/bench-scaling.sh` runs it.
//! `THREADS=2` runs the parallel tick on two threads (the same bits).
//!
//! `WHOLE=STEPS` times a whole run instead, from tick 0, without warm-up: every 1,000 ticks
//! the ticks/s of the last 1,000 and their k, then the run's mean (how the dense start and
//! the spread-out rest of a run differ; docs/benchmarks.md, session 15).

use std::time::Instant;
use swarmseg_world::scenario::{InitialFile, ScenarioFile};
use swarmseg_world::sim::Sim;

fn main() {
    let ns: Vec<u64> = {
        let v: Vec<u64> = std::env::args()
            .skip(1)
            .map(|s| s.parse().expect("N"))
            .collect();
        if v.is_empty() {
            vec![100, 300, 1_000, 3_000, 10_000, 30_000, 100_000]
        } else {
            v
        }
    };
    // THREADS=N: the parallel tick (`swarmseg sim --threads N`) on N rayon threads
    let parallel = match std::env::var("THREADS") {
        Ok(t) => {
            let t: usize = t.parse().expect("THREADS");
            rayon::ThreadPoolBuilder::new()
                .num_threads(t)
                .build_global()
                .expect("rayon pool");
            t > 1
        }
        Err(_) => false,
    };
    let robot_steps: u64 = std::env::var("ROBOT_STEPS")
        .ok()
        .map_or(10_000_000, |s| s.parse().expect("ROBOT_STEPS"));
    let whole: Option<u64> = std::env::var("WHOLE")
        .ok()
        .map(|s| s.parse().expect("WHOLE"));
    let base = ScenarioFile::parse(
        include_str!("../../../examples/radial-s2.toml"),
        std::path::Path::new("radial-s2.toml"),
    )
    .expect("radial-s2.toml");
    if whole.is_none() {
        println!(
            "{:>8} {:>7} {:>10} {:>13} {:>8} {:>12} {:>16} {:>10}",
            "N",
            "ticks",
            "ticks/s",
            "robot-steps/s",
            "k",
            "ns/robot-st",
            "ns/(r-st·(1+k))",
            "1/median"
        );
    }
    for n in ns {
        let groups = (n / 10).max(1) as usize;
        let mut f = base.clone();
        f.groups.sizes = vec![10; groups];
        f.steps = u64::MAX;
        if let InitialFile::Normal { std, .. } = &mut f.initial {
            *std = 5.0 * (n as f64 / 15.0).sqrt();
        }
        let mut sim = Sim::<swarmseg_control::radial::Radial>::new(f.validate().expect("scenario"));
        if parallel {
            sim.engine
                .set_parallel(swarmseg_world::parallel::Parallel::On);
        }
        if let Some(steps) = whole {
            whole_run(&mut sim, n, steps);
            continue;
        }
        let warm = (robot_steps / n / 10).clamp(2, 1_000);
        for _ in 0..warm {
            sim.step(None).expect("step");
        }
        let ticks = (robot_steps / n).max(5);
        let (mut sent, mut delivered) = (0u64, 0u64);
        let mut each = Vec::with_capacity(ticks as usize);
        let t = Instant::now();
        for _ in 0..ticks {
            let a = Instant::now();
            let m = sim.step(None).expect("step");
            each.push(a.elapsed().as_secs_f64());
            sent += m.traffic.sent;
            delivered += m.traffic.delivered;
        }
        let s = t.elapsed().as_secs_f64();
        each.sort_by(f64::total_cmp);
        let p50 = each[each.len() / 2];
        let k = delivered as f64 / sent.max(1) as f64;
        let per = s / (ticks * n) as f64 * 1e9;
        println!(
            "{n:>8} {ticks:>7} {:>10.1} {:>13.3e} {k:>8.2} {per:>12.1} {:>16.2} {:>10.1}",
            ticks as f64 / s,
            (ticks * n) as f64 / s,
            per / (1.0 + k),
            1.0 / p50
        );
    }
}

/// `WHOLE=STEPS`: ticks 0 … STEPS − 1 of `sim`, reported every 1,000 ticks and as a whole.
fn whole_run(sim: &mut Sim<swarmseg_control::radial::Radial>, n: u64, steps: u64) {
    println!("{:>8} {:>9} {:>10} {:>8}", "N", "to tick", "ticks/s", "k");
    let all = Instant::now();
    let mut t = Instant::now();
    let (mut sent, mut delivered, mut since) = (0u64, 0u64, 0u64);
    for tick in 1..=steps {
        let m = sim.step(None).expect("step");
        sent += m.traffic.sent;
        delivered += m.traffic.delivered;
        since += 1;
        if tick % 1_000 == 0 || tick == steps {
            let k = delivered as f64 / sent.max(1) as f64;
            let rate = since as f64 / t.elapsed().as_secs_f64();
            println!("{n:>8} {tick:>9} {rate:>10.1} {k:>8.2}");
            (sent, delivered, since, t) = (0, 0, 0, Instant::now());
        }
    }
    let s = all.elapsed().as_secs_f64();
    println!(
        "{n:>8} {:>9} {:>10.1} (the whole run: {s:.1} s)",
        "all",
        steps as f64 / s
    );
}
