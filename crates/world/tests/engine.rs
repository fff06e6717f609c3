//! The engine driven by hand, the way a driver drives it: the robot-fault cursor of
//! `Engine::begin_tick` hands out each scheduled fault once, at its tick; a state that stops
//! being finite ends the run at that tick.

use swarmseg_core::Vec3;
use swarmseg_world::engine::Engine;
use swarmseg_world::faults::{RobotFault, RobotFaultFile, RobotFaultKind};
use swarmseg_world::scenario::ScenarioFile;

fn fault(tick: u64, robot: u32, kind: RobotFaultKind) -> RobotFaultFile {
    RobotFaultFile {
        tick,
        robot,
        kind,
        ticks: (kind == RobotFaultKind::Freeze).then_some(2),
        group: (kind == RobotFaultKind::Regroup).then_some(0),
        position: None,
    }
}

#[test]
fn begin_tick_hands_out_each_robot_fault_once_at_its_tick() {
    let mut f = ScenarioFile::default_scenario();
    f.steps = 8;
    // listed out of tick order: the scenario sorts them (tick, then robot)
    f.faults.robot = vec![
        fault(3, 4, RobotFaultKind::Regroup),
        fault(1, 2, RobotFaultKind::Freeze),
        fault(1, 0, RobotFaultKind::Crash),
        fault(5, 7, RobotFaultKind::Crash),
    ];
    let mut engine: Engine<()> = Engine::new(f.validate().unwrap());
    let mut seen = Vec::new();
    let mut frozen = Vec::new();
    while !engine.is_done() {
        let k = engine.tick();
        for &(r, f) in engine.begin_tick() {
            seen.push((k, r, f));
        }
        frozen.push(engine.frozen(2));
        assert_eq!(engine.active()[2], !engine.frozen(2));
        engine.finish_tick(None).unwrap();
    }
    assert_eq!(
        seen,
        vec![
            (1, 0, RobotFault::Crash),
            (1, 2, RobotFault::Freeze { ticks: 2 }),
            (3, 4, RobotFault::Regroup { group: 0 }),
            (5, 7, RobotFault::Crash),
        ]
    );
    // frozen for ticks 1 and 2, active again from tick 3
    assert_eq!(
        frozen,
        vec![false, true, true, false, false, false, false, false]
    );
    assert_eq!(engine.groups()[4], 0);
    assert!(!engine.alive()[0] && !engine.alive()[7]);
    assert_eq!(engine.failed(), &[(0, 1), (7, 5)]);
}

#[test]
fn a_state_that_stops_being_finite_ends_the_run_at_that_tick() {
    let mut f = ScenarioFile::default_scenario();
    f.steps = 100;
    let mut engine: Engine<()> = Engine::new(f.validate().unwrap());
    for _ in 0..3 {
        engine.begin_tick();
        engine.finish_tick(None).unwrap();
    }
    assert_eq!(engine.progress().diverged_tick, None);
    engine.begin_tick();
    engine.actions_mut()[5].accel = Vec3::new(f64::INFINITY, 0.0, 0.0);
    engine.finish_tick(None).unwrap();
    assert_eq!(engine.progress().diverged_tick, Some(3));
    assert!(engine.is_done(), "a diverged run stops");
    assert_eq!(
        engine.progress().last,
        None,
        "and is not reported segregated"
    );
    assert_eq!(engine.progress().settled_tick, None);
}

/// Issue 14's case: radial Scenario 2 with γ = 1e308 validates, and its positions grow huge
/// but stay finite. The run must end DIVERGED, not panic in the range grid.
#[test]
fn huge_but_finite_positions_end_the_run_diverged_not_in_a_panic() {
    let mut f = ScenarioFile::default_scenario();
    f.steps = 2_000;
    if let swarmseg_world::scenario::ControllerFile::Radial(r) = &mut f.controller {
        r.gamma = 1e308;
    }
    let mut sim = swarmseg_world::sim::AnySim::new(f.validate().unwrap());
    while !sim.is_done() {
        sim.step(None).unwrap();
    }
    let p = sim.progress();
    assert!(p.diverged_tick.is_some(), "γ = 1e308 must diverge");
    assert!(p.ticks_run < 2_000);
    let s = sim.summary("sim", 0.0, false);
    assert!(!s.segregated);
}

/// A body far beyond any arena (> `DIVERGED_BEYOND`) ends the run too, and the grid indexes
/// such positions without overflowing.
#[test]
fn a_body_beyond_the_divergence_bound_ends_the_run() {
    let mut f = ScenarioFile::default_scenario();
    f.steps = 100;
    let mut engine: Engine<()> = Engine::new(f.validate().unwrap());
    engine.begin_tick();
    let far = swarmseg_world::engine::DIVERGED_BEYOND * 10.0;
    engine.set_body(
        2,
        swarmseg_core::dynamics::BodyState {
            position: Vec3::new(far, -far, 0.0),
            velocity: Vec3::zeros(),
        },
    );
    engine.set_body(
        3,
        swarmseg_core::dynamics::BodyState {
            position: Vec3::new(-1e300, 1e300, 0.0),
            velocity: Vec3::zeros(),
        },
    );
    engine.finish_tick(None).unwrap();
    assert_eq!(engine.progress().diverged_tick, Some(0));
}
