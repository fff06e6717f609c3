//! The Sec. 3.2 controller's robot experiments as simulations (thesis Sec. 5.1.1.2): Fig. 5.4,
//! groups recomposed twice after segregation, re-segregate each time without collision;
//! Figs. 5.5 and 5.6, position errors, still segregate; the `batch fig-5-1` starts that used to
//! collide no longer do; the estimator's round messages are counted in the summary.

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
    // Measured: no pair closer than 2 R_b = 0.04 m (min distance 0.0492 m, docs/results.md);
    // before the discrete-time collision rows, 6 pair-ticks touched after the first regroup
    assert_eq!(
        p.collisions, 0,
        "first at tick {:?}",
        p.first_collision_tick
    );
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

/// `batch fig-5-1`'s start for `groups` × 5 robots in 2D: the 4 × 5 example's box grown to the
/// same density, no pair closer than 3 R_b, `ticks` ticks.
fn fig_5_1_start(groups: usize, seed: u64, ticks: u64) -> ScenarioFile {
    let mut f = example("abstraction-4x5.toml");
    f.groups.sizes = vec![5; groups];
    f.seed = seed;
    f.steps = ticks;
    let half = (groups as f64 * 5.0 / 20.0).sqrt();
    f.initial = swarmseg_world::scenario::InitialFile::Uniform {
        min: [-half; 2],
        max: [half; 2],
        min_separation: Some(0.06),
    };
    f
}

#[test]
fn the_fig_5_1_starts_that_collided_do_not() {
    // 4 × 5 seed 1: a pair at zero relative speed (not imminent by (3.37)) was driven into
    // contact at tick 116; 8 × 5 seed 1005: a group held in the QP gathered internal velocity
    // and its members met at 3.8 m/s from tick 67 (docs/controllers.md, "Our readings")
    for (groups, seed) in [(4, 1), (8, 1005)] {
        let (sim, _) = run(&fig_5_1_start(groups, seed, 400));
        let p = sim.progress();
        assert_eq!(p.diverged_tick, None, "{groups}x5 seed {seed}");
        assert_eq!(
            p.collisions, 0,
            "{groups}x5 seed {seed}: first at tick {:?}",
            p.first_collision_tick
        );
    }
}

#[test]
fn the_summary_counts_the_estimators_round_messages_apart() {
    // Fig. 5.11: 6 robots all within R_com = 2.5 m of each other (a 1.5 m box) for the first
    // ticks, K = 137 rounds per tick. Round k's broadcasts reach round k + 1's inboxes, so a
    // tick routes K − 1 rounds: 6 × 136 broadcasts, each heard by the 5 others.
    let mut f = example("estimator-fig-5-11.toml");
    f.steps = 10;
    let (sim, _) = run(&f);
    let s = sim.summary("sim", 0.0, false);
    assert_eq!(s.rounds_per_tick, Some(137));
    let r = s.round_messages.expect("round messages");
    assert_eq!(r.sent, 6 * 136 * 10);
    assert_eq!(r.delivered, 5 * r.sent);
    assert_eq!(r.dropped_loss + r.dropped_range, 0);
    // the tick's own messages are counted apart (a broadcast on Group and Global each tick)
    assert!(s.messages.sent > 0 && s.messages.sent < r.sent / 10);
    // a kind without rounds has neither
    let (sim, _) = run(&{
        let mut g = example("abstraction-4x5.toml");
        g.steps = 2;
        g
    });
    let s = sim.summary("sim", 0.0, false);
    assert_eq!(
        (s.rounds_per_tick, s.round_messages.is_none()),
        (None, true)
    );
}
