//! Cluster segregation along curves (thesis Sec. 4.2) in the engine, on fixed seeds.

use swarmseg_world::scenario::ScenarioFile;
use swarmseg_world::sim::Sim;

fn example(name: &str) -> ScenarioFile {
    let p = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../examples")
        .join(name);
    ScenarioFile::load(&p).unwrap()
}

fn run(f: &ScenarioFile) -> Sim<swarmseg_control::curve::CurveController> {
    let mut sim = Sim::<swarmseg_control::curve::CurveController>::new(f.validate().unwrap());
    while !sim.engine.is_done() {
        sim.step(None).unwrap();
    }
    sim
}

#[test]
fn the_fig_5_16_experiment_segregates_without_a_collision() {
    let sim = run(&example("curve-robotarium.toml"));
    let p = sim.engine.progress();
    let (err, _) = p.last.unwrap();
    assert!(
        err.segregated(),
        "{} cross-group pairs still within c",
        err.wrong_pairs
    );
    assert_eq!(
        p.collisions, 0,
        "first collision at tick {:?}",
        p.first_collision_tick
    );
}

#[test]
fn curve_a_four_groups_of_four_segregate_with_r_equal_to_the_rank() {
    let sim = run(&example("curve-a.toml"));
    let (err, _) = sim.engine.progress().last.unwrap();
    assert!(err.segregated());
    for b in &sim.brains {
        assert_eq!(
            b.controller.rank(),
            u32::from(b.group.0),
            "robot {}",
            b.robot
        );
    }
    // groups are ordered along s(d) = [d, 0]: each group's mean x beyond the previous one's
    let mean_x = |g: u16| {
        let xs: Vec<f64> = sim
            .engine
            .states()
            .iter()
            .zip(sim.engine.groups())
            .filter(|(_, gg)| **gg == g)
            .map(|(s, _)| s.position.x)
            .collect();
        xs.iter().sum::<f64>() / xs.len() as f64
    };
    for g in 1..4 {
        assert!(
            mean_x(g) > mean_x(g - 1),
            "group {g} not beyond group {}",
            g - 1
        );
    }
}

#[test]
fn bad_curve_settings_name_field_and_constraint() {
    let base = std::fs::read_to_string(
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../examples/curve-a.toml"),
    )
    .unwrap();
    let err = |from: &str, to: &str| {
        let text = base.replace(from, to);
        assert_ne!(text, base, "{from} not in the example");
        ScenarioFile::parse(&text, std::path::Path::new("x.toml"))
            .unwrap()
            .validate()
            .unwrap_err()
            .to_string()
    };
    let e = ScenarioFile::parse(
        &base.replace("curve = \"a\"", "curve = \"zigzag\""),
        std::path::Path::new("x.toml"),
    )
    .unwrap_err()
    .to_string();
    assert!(
        e.contains("controller.curve") && e.contains("zigzag"),
        "{e}"
    );
    let e = err("c_in = 0.11", "c_in = 0.2");
    assert!(
        e.contains("controller.c_in = 0.2") && e.contains("c_out"),
        "{e}"
    );
    let e = err("c_out = 0.15", "c_out = 0.35");
    assert!(
        e.contains("controller.c_out = 0.35") && e.contains("comm_radius"),
        "{e}"
    );
    let e = err("delta_b = 0.0003", "delta_b = -0.1");
    assert!(e.contains("controller.delta_b = -0.1"), "{e}");
    let e = err(
        "[topology]\nkind = \"ring\"",
        "[topology]\nkind = \"edges\"\nedges = [[0, 1]]",
    );
    assert!(e.contains("connected"), "{e}");
}

/// The smallest distance between two of the positions.
fn min_pair_distance(states: &[swarmseg_core::dynamics::BodyState]) -> f64 {
    let mut m = f64::INFINITY;
    for i in 0..states.len() {
        for j in 0..i {
            m = m.min((states[i].position - states[j].position).norm());
        }
    }
    m
}

/// Thesis Fig. 5.15 (Sec. 5.2.1.1: "there were no collisions"): the 3D line and helicoid
/// examples, seeds 1–10 each, for their full 20,000 ticks, segregate and never have two
/// robots closer than 2 R_b. (20 runs, on two threads: ≈ 1 s each in release.)
#[test]
fn the_fig_5_15_examples_segregate_without_a_collision_over_ten_seeds() {
    let cases: Vec<(&str, u64)> = ["curve-line3.toml", "curve-helicoid.toml"]
        .into_iter()
        .flat_map(|ex| (1..=10).map(move |s| (ex, s)))
        .collect();
    let results: Vec<(&str, u64, bool, u64, Option<u64>)> = std::thread::scope(|scope| {
        let halves: Vec<_> = cases
            .chunks(cases.len().div_ceil(2))
            .map(|chunk| {
                scope.spawn(move || {
                    chunk
                        .iter()
                        .map(|&(ex, seed)| {
                            let mut f = example(ex);
                            f.seed = seed;
                            let sim = run(&f);
                            let p = sim.engine.progress();
                            let seg = p.last.is_some_and(|(e, _)| e.segregated());
                            (ex, seed, seg, p.collisions, p.first_collision_tick)
                        })
                        .collect::<Vec<_>>()
                })
            })
            .collect();
        halves.into_iter().flat_map(|h| h.join().unwrap()).collect()
    });
    assert_eq!(results.len(), 20);
    for (ex, seed, seg, collisions, first) in results {
        assert!(seg, "{ex} seed {seed}: not segregated at the last tick");
        assert_eq!(
            collisions, 0,
            "{ex} seed {seed}: {collisions} collision pair-ticks, first at tick {first:?}"
        );
    }
}

/// Why the 3D examples used to collide: without `initial.min_separation`, seed 1 draws robots
/// 12 and 18 0.046 m apart, in contact (< 2 R_b = 0.11 m) at tick 0 and below c_in, where
/// the potential (4.8) is 0. With it, only robots that were too close are redrawn.
#[test]
fn min_separation_removes_the_initial_contact_and_moves_only_the_robots_too_close() {
    let with = example("curve-line3.toml");
    let mut without = with.clone();
    if let swarmseg_world::scenario::InitialFile::Uniform { min_separation, .. } =
        &mut without.initial
    {
        assert_eq!(*min_separation, Some(0.11));
        *min_separation = None;
    } else {
        panic!("curve-line3 draws uniformly");
    }
    let a = without.validate().unwrap();
    let b = with.validate().unwrap();
    assert!(min_pair_distance(&a.initial) < 0.11);
    assert!(min_pair_distance(&b.initial) >= 0.11);
    let moved: Vec<usize> = (0..a.initial.len())
        .filter(|&i| a.initial[i] != b.initial[i])
        .collect();
    assert_eq!(
        moved,
        vec![18],
        "only the later robot of the pair is redrawn"
    );
    // the old start collides at tick 0
    let mut sim = Sim::<swarmseg_control::curve::CurveController>::new(a);
    sim.step(None).unwrap();
    assert_eq!(sim.engine.progress().first_collision_tick, Some(0));
}

#[test]
fn bad_min_separation_names_field_value_and_constraint() {
    let base = std::fs::read_to_string(
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../examples/curve-line3.toml"),
    )
    .unwrap();
    let err = |to: &str| {
        let text = base.replace("min_separation = 0.11", to);
        assert_ne!(text, base);
        ScenarioFile::parse(&text, std::path::Path::new("x.toml"))
            .unwrap()
            .validate()
            .unwrap_err()
            .to_string()
    };
    let e = err("min_separation = -0.1");
    assert!(
        e.contains("initial.min_separation = -0.1") && e.contains("≥ 0"),
        "{e}"
    );
    // 20 robots at least 2 m apart do not fit in a 2.8 × 1.6 × 1.6 m box
    let e = err("min_separation = 2.0");
    assert!(
        e.contains("initial.min_separation = 2") && e.contains("could not place robot"),
        "{e}"
    );
}
