//! Scenario tests on fixed seeds: the radial controller segregates (thesis Sec. 5.2.2), and
//! `sim` is deterministic.

use swarmseg_world::scenario::{ScenarioFile, TopologyFile};
use swarmseg_world::sim::Sim;

fn example(name: &str) -> ScenarioFile {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../examples")
        .join(name);
    ScenarioFile::load(&path).unwrap()
}

fn run_to_end(f: &ScenarioFile) -> Sim<swarmseg_control::radial::Radial> {
    let mut sim = Sim::<swarmseg_control::radial::Radial>::new(f.validate().unwrap());
    while !sim.engine.is_done() {
        sim.step(None).unwrap();
    }
    sim
}

#[test]
fn scenario_2_three_groups_of_five_segregates_on_rings_d_2d_3d() {
    let mut f = example("radial-s2.toml");
    f.steps = 15_000;
    let sim = run_to_end(&f);
    let p = sim.engine.progress();
    let (err, _) = p.last.unwrap();
    assert!(err.segregated(), "final Groß error {}", err.value());
    assert!(p.first_segregated_tick.is_some());
    // every robot within 5 % of its group's circle, (g + 1)·d around the reference point
    let d = 2.4;
    for (s, g) in sim.engine.states().iter().zip(sim.engine.groups()) {
        let rho = s.position.xy().norm();
        let want = d * f64::from(g + 1);
        assert!(
            (rho - want).abs() < 0.05 * want,
            "group {g}: distance {rho}, circle {want}"
        );
    }
}

#[test]
fn scenario_1_24_robots_8_groups_segregates_and_reports_information() {
    let f = example("radial-s1-24.toml");
    assert!(matches!(f.topology, Some(TopologyFile::Random { .. })));
    let sim = run_to_end(&f);
    let p = sim.engine.progress();
    let (err, _) = p.last.unwrap();
    assert!(err.segregated(), "final Groß error {}", err.value());
    let info = p.information_sum / p.ticks_run as f64;
    // thesis Fig. 5.17a: robots needed information of 10.43 % of the swarm on average
    eprintln!(
        "information fraction {:.2} % (thesis: 10.43 %)",
        100.0 * info
    );
    assert!(info > 0.0 && info < 0.5, "{info}");
}

#[test]
fn same_seed_gives_identical_bits_and_another_seed_does_not() {
    let mut f = example("radial-s2.toml");
    f.steps = 2_000;
    let a = run_to_end(&f);
    let b = run_to_end(&f);
    let bits = |s: &Sim<_>| -> Vec<u64> {
        s.engine
            .states()
            .iter()
            .flat_map(|b| {
                [
                    b.position.x.to_bits(),
                    b.position.y.to_bits(),
                    b.velocity.x.to_bits(),
                ]
            })
            .collect()
    };
    assert_eq!(bits(&a), bits(&b));
    f.seed += 1;
    let c = run_to_end(&f);
    assert_ne!(bits(&a), bits(&c));
}

#[test]
fn a_run_that_blows_up_is_reported_diverged_not_segregated() {
    // the thesis's γ = 8 at the Robotarium's dt = 0.033 s: the stepped consensus (4.34) is
    // unstable with this many neighbours in range (docs/results.md, Fig. 5.19)
    let mut f = example("radial-robotarium.toml");
    if let swarmseg_world::scenario::ControllerFile::Radial(r) = &mut f.controller {
        r.gamma = 8.0;
    }
    let sim = run_to_end(&f);
    let p = sim.engine.progress();
    let k = p.diverged_tick.expect("γ = 8 at dt = 0.033 diverges");
    assert!(k < f.steps, "the run stops at the divergence");
    assert_eq!(sim.engine.tick(), k + 1);
    let s = swarmseg_world::recorder::Summary::from_engine(&sim.engine, "sim", 0.0, false);
    assert!(!s.segregated);
    assert_eq!(s.diverged_tick, Some(k));
    // with the example's γ = 4 the same swarm segregates and stays finite
    let sim = run_to_end(&example("radial-robotarium.toml"));
    let p = sim.engine.progress();
    assert_eq!(p.diverged_tick, None);
    assert!(p.last.unwrap().0.segregated());
}

#[test]
fn unicycle_bodies_segregate_and_respect_the_wheel_limit() {
    let f = example("radial-robotarium-unicycle.toml");
    let mut sim = Sim::<swarmseg_control::radial::Radial>::new(f.validate().unwrap());
    let lim = swarmseg_core::unicycle::UnicycleLimits::robotarium();
    let mut worst: f64 = 0.0;
    while !sim.engine.is_done() {
        sim.step(None).unwrap();
        for u in sim.engine.unicycles() {
            let w = swarmseg_core::unicycle::to_wheels(u.v, u.omega, &lim);
            worst = worst.max(w.left.abs()).max(w.right.abs());
        }
    }
    assert!(
        worst <= lim.max_wheel_speed * (1.0 + 1e-9),
        "wheel speed {worst} over the limit"
    );
    assert!(
        worst > 0.5 * lim.max_wheel_speed,
        "the limit was never approached: {worst}"
    );
    let p = sim.engine.progress();
    assert!(
        p.last.unwrap().0.segregated(),
        "unicycle swarm not segregated"
    );
    assert_eq!(p.diverged_tick, None);
    // the controlled point is d_a ahead of each body's centre
    for (u, s) in sim.engine.unicycles().iter().zip(sim.engine.states()) {
        let (p, _) = u.projection(0.05);
        assert!((p - s.position).norm() < 1e-12);
    }
}

/// `summary.json` carries the Groß error twice for a radial run: `final_error` (wrong /
/// cross-group pairs) and `gross_error_thesis_scale` (the author's ordered pairs over N²), which
/// differ by the factor 1 − Σ n_g² / N²; a curve run (another measure) has no thesis-scale value.
#[test]
fn the_summary_reports_the_gross_error_on_both_scales() {
    let mut f = example("radial-s2.toml");
    f.groups.sizes = vec![2, 3, 4];
    f.steps = 40; // still mixed: the error is not 0
    let sim = run_to_end(&f);
    let s = swarmseg_world::recorder::Summary::from_engine(&sim.engine, "sim", 0.0, false);
    assert!(s.final_error > 0.0, "{}", s.final_error);
    let factor = 1.0 - (4.0 + 9.0 + 16.0) / 81.0;
    let thesis = s.gross_error_thesis_scale.expect("radial measure");
    assert!(
        (thesis - s.final_error * factor).abs() < 1e-12,
        "{thesis} vs {} × {factor}",
        s.final_error
    );
    let curve = example("curve-a.toml");
    let mut c = Sim::<swarmseg_control::curve::CurveController>::new(curve.validate().unwrap());
    c.step(None).unwrap();
    let s = swarmseg_world::recorder::Summary::from_engine(&c.engine, "sim", 0.0, false);
    assert_eq!(s.gross_error_thesis_scale, None);
}

/// `mean_information_until_segregated` is the mean of the per-tick information fraction over
/// ticks 0 ..= first_segregated_tick (the dense start weighs more than in the whole-run mean),
/// and is absent while the swarm has not segregated.
#[test]
fn information_until_segregation_averages_the_ticks_before_it() {
    let mut f = example("radial-s2.toml");
    f.steps = 1_500;
    let mut sim = Sim::<swarmseg_control::radial::Radial>::new(f.validate().unwrap());
    let mut per_tick = Vec::new();
    while !sim.engine.is_done() {
        per_tick.push(sim.step(None).unwrap().information_fraction);
    }
    let s = swarmseg_world::recorder::Summary::from_engine(&sim.engine, "sim", 0.0, false);
    let first = s
        .first_segregated_tick
        .expect("radial-s2 segregates by tick 1,500") as usize;
    assert!(first > 0 && first + 1 < per_tick.len(), "{first}");
    let want = per_tick[..=first].iter().sum::<f64>() / (first + 1) as f64;
    let got = s.mean_information_until_segregated.expect("segregated");
    assert!((got - want).abs() < 1e-12, "{got} vs {want}");
    assert!(
        (got - s.mean_information_fraction).abs() > 1e-3,
        "differs from the whole-run mean: {got} vs {}",
        s.mean_information_fraction
    );
    let mut f = example("radial-s2.toml");
    f.steps = 40;
    let sim = run_to_end(&f);
    let s = swarmseg_world::recorder::Summary::from_engine(&sim.engine, "sim", 0.0, false);
    assert_eq!(s.first_segregated_tick, None);
    assert_eq!(s.mean_information_until_segregated, None);
}
