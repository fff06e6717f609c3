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
