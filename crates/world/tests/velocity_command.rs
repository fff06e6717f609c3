//! `[physics] integrator = "velocity_command"`: the author's Robotarium discretisation of
//! (4.40) (docs/controllers.md, "The velocity-command step"), and the thesis's γ = 8 at the
//! Robotarium's dt = 0.033 s (Fig. 5.19, examples/radial-robotarium-gamma8.toml).

use swarmseg_world::scenario::{BodyKind, ControllerFile, IntegratorKind, ScenarioFile};
use swarmseg_world::sim::Sim;

type R = swarmseg_control::radial::Radial;

fn example(name: &str) -> ScenarioFile {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../examples")
        .join(name);
    ScenarioFile::load(&path).unwrap()
}

fn error_of(f: &ScenarioFile) -> String {
    f.validate().expect_err("must be refused").to_string()
}

#[test]
fn gamma_8_at_the_robotarium_step_stays_finite_capped_and_segregates() {
    let f = example("radial-robotarium-gamma8.toml");
    let mut sim = Sim::<R>::new(f.validate().unwrap());
    // the robot executes and reads back g·sat(v + dt·u, v_max) = at most 0.75 · 0.15 m/s
    let mut fastest: f64 = 0.0;
    while !sim.engine.is_done() {
        sim.step(None).unwrap();
        for s in sim.engine.states() {
            fastest = fastest.max(s.velocity.norm());
        }
    }
    let p = sim.engine.progress();
    assert_eq!(p.diverged_tick, None);
    assert!(fastest <= 0.75 * 0.15 * (1.0 + 1e-12), "speed {fastest}");
    assert!(fastest > 0.5 * 0.75 * 0.15, "the cap is reached: {fastest}");
    let first = p.first_segregated_tick.expect("segregates at some tick");
    // seed 1 reaches radial order at tick 1,310 (43 s); docs/results.md, Fig. 5.19
    assert!(
        first < 3030,
        "first segregated at tick {first}, after 100 s"
    );
}

#[test]
fn neighbour_prediction_with_the_uncapped_u_hat_still_diverges() {
    // why the example turns `predict_neighbours` off: the prediction advances each neighbour
    // with its broadcast û_j, which no speed cap bounds, and û grows through the neighbours
    let mut f = example("radial-robotarium-gamma8.toml");
    if let ControllerFile::Radial(r) = &mut f.controller {
        r.predict_neighbours = true;
    }
    let mut sim = Sim::<R>::new(f.validate().unwrap());
    while !sim.engine.is_done() {
        sim.step(None).unwrap();
    }
    assert!(sim.engine.progress().diverged_tick.is_some());
}

#[test]
fn unit_gain_gives_the_bits_of_semi_implicit_euler() {
    let mut a = example("radial-robotarium-gamma8.toml");
    a.steps = 600;
    a.physics.command_gain = None; // g = 1
    let mut b = a.clone();
    b.physics.integrator = IntegratorKind::SemiImplicitEuler;
    let run = |f: &ScenarioFile| {
        let mut sim = Sim::<R>::new(f.validate().unwrap());
        while !sim.engine.is_done() {
            sim.step(None).unwrap();
        }
        sim.engine.states().to_vec()
    };
    let (sa, sb) = (run(&a), run(&b));
    assert_eq!(sa, sb);
    // and g = 0.75 is a different motion
    a.physics.command_gain = Some(0.75);
    assert_ne!(run(&a), sb);
}

#[test]
fn bad_velocity_command_fields_are_refused_with_field_value_and_constraint() {
    let base = example("radial-robotarium-gamma8.toml");
    for g in [0.0, -0.5, 1.5, f64::NAN] {
        let mut f = base.clone();
        f.physics.command_gain = Some(g);
        let e = error_of(&f);
        assert!(
            e.contains("physics.command_gain") && e.contains("(0, 1]"),
            "{g}: {e}"
        );
    }
    let mut f = base.clone();
    f.physics.integrator = IntegratorKind::SemiImplicitEuler;
    let e = error_of(&f);
    assert!(
        e.contains("physics.command_gain") && e.contains("velocity_command"),
        "{e}"
    );
    let mut f = base.clone();
    f.physics.substeps = 4;
    let e = error_of(&f);
    assert!(e.contains("physics.substeps") && e.contains('4'), "{e}");
    let mut f = base.clone();
    f.physics.max_speed = None;
    f.physics.body = BodyKind::Unicycle;
    let e = error_of(&f);
    assert!(e.contains("physics.integrator"), "{e}");
    // the names in a file: an unknown integrator is a parse error naming the variants
    let text = std::fs::read_to_string(
        std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../../examples/radial-robotarium-gamma8.toml"),
    )
    .unwrap()
    .replace("\"velocity_command\"", "\"velocity\"");
    let e = ScenarioFile::parse(&text, std::path::Path::new("x.toml"))
        .unwrap_err()
        .to_string();
    assert!(e.contains("velocity_command"), "{e}");
}
