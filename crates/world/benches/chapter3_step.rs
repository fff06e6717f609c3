//! One tick of the Chapter 3 controllers in `sim` (sense → control → route → measure → act,
//! recorder off): the Sec. 3.2 abstraction controller at 12 × 5 (2D) and 20 × 7 (3D), each
//! warmed up 300 ticks into the mixed phase where the collision QPs are busiest, and the
//! Sec. 3.3 estimator at 10 × 10 with K communication rounds per tick.
//!
//!     cargo bench -p swarmseg-world --bench chapter3_step

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use swarmseg_world::scenario::{ControllerFile, InitialFile, ScenarioFile};
use swarmseg_world::sim::AnySim;

fn example(name: &str) -> ScenarioFile {
    let p = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../examples")
        .join(name);
    ScenarioFile::load(&p).unwrap()
}

/// `groups` × `per` robots of `name`, the box grown to keep the example's density.
fn scaled(name: &str, groups: usize, per: u32, base_n: f64, dims: f64) -> ScenarioFile {
    let mut f = example(name);
    f.groups.sizes = vec![per; groups];
    f.steps = u64::MAX;
    let side = 2.0 * ((groups as f64 * f64::from(per)) / base_n).powf(1.0 / dims);
    f.initial = InitialFile::Uniform {
        min: [-side / 2.0; 2],
        max: [side / 2.0; 2],
        min_separation: None,
    };
    f
}

fn warm(f: &ScenarioFile, ticks: u64) -> AnySim {
    let mut s = AnySim::new(f.validate().unwrap());
    for _ in 0..ticks {
        s.step(None).unwrap();
    }
    s
}

fn bench(c: &mut Criterion) {
    let mut g = c.benchmark_group("abstraction_step");
    g.sample_size(20);
    for (label, f) in [
        ("2D 12x5", scaled("abstraction-4x5.toml", 12, 5, 20.0, 2.0)),
        (
            "3D 20x7",
            scaled("abstraction-3d-5x5.toml", 20, 7, 25.0, 3.0),
        ),
    ] {
        let n: u32 = f.groups.sizes.iter().sum();
        let mut s = warm(&f, 300);
        g.throughput(Throughput::Elements(u64::from(n)));
        g.bench_function(label, |b| b.iter(|| s.step(None).unwrap()));
    }
    g.finish();
    let mut g = c.benchmark_group("estimator_step");
    g.sample_size(10);
    for k in [10u32, 137] {
        let mut f = example("estimator-fig-5-11.toml");
        f.groups.sizes = vec![10; 10];
        f.steps = u64::MAX;
        f.comm_radius = 2.5;
        f.initial = InitialFile::Uniform {
            min: [-3.0, -3.0],
            max: [3.0, 3.0],
            min_separation: None,
        };
        if let ControllerFile::Estimator(e) = &mut f.controller {
            e.rounds_per_tick = Some(k);
            // K below the converged default (1 + 2⌈T_max/h⌉) is the zero-order hold of
            // Sec. 3.3.1: the bench measures the cost of K rounds, not convergence
            e.group_size_bound = Some(10);
        }
        let Ok(sc) = f.validate() else {
            eprintln!("estimator 10x10 with K = {k}: refused by validation, skipped");
            continue;
        };
        let mut s = AnySim::new(sc);
        for _ in 0..20 {
            s.step(None).unwrap();
        }
        g.throughput(Throughput::Elements(100));
        g.bench_function(format!("10x10 K={k}"), |b| b.iter(|| s.step(None).unwrap()));
    }
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
