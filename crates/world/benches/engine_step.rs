//! Engine step of radial Scenario 2 (and of the curve controller on curve A) (sense → control → medium → act, metrics on, recorder
//! off), at N = 100 and N = 1,000 robots. Throughput is reported in robot-steps.
//!
//!     cargo bench -p swarmseg-world --bench engine_step

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use swarmseg_world::scenario::ScenarioFile;
use swarmseg_world::sim::Sim;

fn sim(groups: usize, per_group: u32, warmup: u64) -> Sim<swarmseg_control::radial::Radial> {
    let mut f = ScenarioFile::default_scenario();
    f.groups.sizes = vec![per_group; groups];
    f.steps = u64::MAX;
    if let swarmseg_world::scenario::InitialFile::Normal { std, .. } = &mut f.initial {
        *std = 5.0 * (groups as f64 * per_group as f64 / 15.0).sqrt();
    }
    let mut s = Sim::<swarmseg_control::radial::Radial>::new(f.validate().unwrap());
    for _ in 0..warmup {
        s.step(None).unwrap();
    }
    s
}

fn bench(c: &mut Criterion) {
    let mut g = c.benchmark_group("radial_s2_step");
    for (groups, per) in [(10usize, 10u32), (10, 100)] {
        let n = groups as u64 * u64::from(per);
        // warm up into the segregating regime, so the bench measures the steady state; built
        // on the first call only, so a bench left out by the filter costs nothing (and a
        // profile of one bench is that bench's)
        let mut s = None;
        g.throughput(Throughput::Elements(n));
        g.bench_function(format!("N={n}"), |b| {
            let s = s.get_or_insert_with(|| sim(groups, per, 5_000));
            b.iter(|| s.step(None).unwrap())
        });
    }
    g.finish();
    // the curve controller (Sec. 4.2) next to it: curve A, 10 groups × 10, Robotarium scale
    let mut g = c.benchmark_group("curve_a_step");
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../../examples/curve-a.toml");
    let mut f = ScenarioFile::load(std::path::Path::new(path)).unwrap();
    f.groups.sizes = vec![10; 10];
    f.steps = u64::MAX;
    if let swarmseg_world::scenario::InitialFile::Uniform { min, max, .. } = &mut f.initial {
        *min = [-2.5, -2.5];
        *max = [2.5, 2.5];
    }
    let scenario = f.validate().unwrap();
    let mut s = None;
    g.throughput(Throughput::Elements(100));
    g.bench_function("N=100", |b| {
        let s = s.get_or_insert_with(|| {
            let mut s = Sim::<swarmseg_control::curve::CurveController>::new(scenario.clone());
            for _ in 0..5_000 {
                s.step(None).unwrap();
            }
            s
        });
        b.iter(|| s.step(None).unwrap())
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
