//! The Sec. 3.2 controller's robot experiments as simulations (thesis Sec. 5.1.1.2): Fig. 5.4,
//! groups recomposed twice after segregation, re-segregate each time without collision;
//! Figs. 5.5 and 5.6, position errors, still segregate.

use swarmseg_world::scenario::ScenarioFile;
use swarmseg_world::sim::AnySim;

fn example(name: &str) -> ScenarioFile {
    let p = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../examples")
        .join(name);
    ScenarioFile::load(&p).unwrap()
}

/// Run `f` to its end; the segregation state at every tick.
fn run(f: &ScenarioFile) -> (AnySim, Vec<bool>) {
    let mut sim = AnySim::new(f.validate().unwrap());
    let mut seg = Vec::new();
    while !sim.is_done() {
        seg.push(sim.step(None).unwrap().segregation.segregated());
    }
    (sim, seg)
}

#[test]
fn fig_5_4_regroups_twice_and_segregates_again_each_time() {
    let f = example("abstraction-regroup-fig-5-4.toml");
    let (sim, seg) = run(&f);
    // segregated before each recomposition (ticks 1,500 and 3,000), not right after it, and
    // again before the next one / the end
    assert!(seg[1499], "not segregated before the first regroup");
    assert!(!seg[1501], "the first regroup should break segregation");
    assert!(seg[2999], "not segregated again before the second regroup");
    assert!(!seg[3001], "the second regroup should break segregation");
    assert!(*seg.last().unwrap(), "not segregated again at the end");
    let p = sim.progress();
    assert_eq!(p.diverged_tick, None);
    // Measured: 6 pair-ticks touch (at most 0.25 mm inside 2 R_b = 0.04 m) just after the
    // first recomposition, none before it (docs/results.md). Hold that: no contact before
    // the first regroup, and only a few pair-ticks after it.
    if let Some(t) = p.first_collision_tick {
        assert!(t >= 1500, "a collision before any regroup, at tick {t}");
    }
    assert!(p.collisions <= 20, "{} collision pair-ticks", p.collisions);
}

#[test]
fn figs_5_5_and_5_6_segregate_with_position_errors() {
    for name in [
        "abstraction-noise-fig-5-5.toml",
        "abstraction-noise-fig-5-6.toml",
    ] {
        let f = example(name);
        let (sim, seg) = run(&f);
        assert!(*seg.last().unwrap(), "{name}: not segregated at the end");
        assert_eq!(sim.progress().diverged_tick, None, "{name}");
    }
}
