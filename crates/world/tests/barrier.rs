//! `[barrier]`: the barrier certificate between every pair of robots, run by the engine
//! (docs/bridge.md, "Mutual avoidance"). Off, the GRITSbot swarm of
//! `examples/radial-robotarium-unicycle.toml` drives its points within millimetres of each
//! other; on, no pair comes closer than D_s (or than it started); the table's errors name the
//! field.

use swarmseg_world::recorder::Recorder;
use swarmseg_world::scenario::{BarrierFile, ScenarioFile};
use swarmseg_world::sim::AnySim;

fn example() -> ScenarioFile {
    let p = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../examples/radial-robotarium-unicycle.toml");
    let mut f = ScenarioFile::load(&p).unwrap();
    f.steps = 1200;
    f.record.every = 1;
    f
}

fn barrier() -> BarrierFile {
    BarrierFile {
        enabled: true,
        safety_distance: 0.22,
        gain: 100.0,
        max_speed: None,
        arena_min: Some([-1.6, -1.0]),
        arena_max: Some([1.6, 1.0]),
    }
}

/// Run `f` to its end with a recorder in a directory of its own: the summary and the
/// smallest distance at tick 0.
fn run(f: &ScenarioFile, tag: &str) -> (serde_json::Value, f64, String) {
    let dir = std::path::PathBuf::from(env!("CARGO_TARGET_TMPDIR"))
        .join(format!("barrier-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let sc = f.validate().unwrap();
    let mut rec = Recorder::for_scenario(&dir, &sc).unwrap();
    let mut sim = AnySim::new(sc);
    while !sim.is_done() {
        sim.step(Some(&mut rec)).unwrap();
    }
    let summary = sim.summary("sim", 0.0, false);
    rec.finish(&summary).unwrap();
    let metrics = std::fs::read_to_string(dir.join("metrics.csv")).unwrap();
    let start: f64 = metrics
        .lines()
        .nth(1)
        .unwrap()
        .split(',')
        .nth(6)
        .unwrap()
        .parse()
        .unwrap();
    let traj = std::fs::read_to_string(dir.join("trajectory.csv")).unwrap();
    let _ = std::fs::remove_dir_all(&dir);
    (serde_json::to_value(&summary).unwrap(), start, traj)
}

#[test]
fn the_barrier_keeps_every_pair_apart_and_a_disabled_table_changes_nothing() {
    let off = example();
    let (s_off, start, traj_off) = run(&off, "off");
    assert!(s_off.get("barrier").is_none(), "{s_off}");
    let d_off = s_off["min_distance"].as_f64().unwrap();
    assert!(
        d_off < 0.05,
        "without the barrier the points came no closer than {d_off}"
    );

    let mut on = off.clone();
    on.barrier = Some(barrier());
    let (s_on, start_on, _) = run(&on, "on");
    assert_eq!(start, start_on);
    let d_on = s_on["min_distance"].as_f64().unwrap();
    // never closer than D_s, or than the closest pair at the start (the certificate only
    // keeps the safe set, it does not teleport robots out of an unsafe start)
    let floor = start.min(0.22) - 1e-3;
    assert!(
        d_on >= floor,
        "with the barrier two points came within {d_on} m (start {start}, D_s 0.22)"
    );
    let b = &s_on["barrier"];
    assert_eq!(b["ticks"], 1200, "{b}");
    assert_eq!(b["failures"], 0, "{b}");
    assert!(b["corrected"].as_u64().unwrap() > 0, "{b}");

    // `enabled = false` is the same run as no table, to the bit
    let mut disabled = off.clone();
    disabled.barrier = Some(BarrierFile {
        enabled: false,
        ..barrier()
    });
    let (s_dis, _, traj_dis) = run(&disabled, "disabled");
    assert!(
        traj_dis == traj_off,
        "a disabled [barrier] changed the trajectory"
    );
    assert!(s_dis.get("barrier").is_none());
}

#[test]
fn the_barrier_is_deterministic() {
    let mut f = example();
    f.steps = 400;
    f.barrier = Some(barrier());
    let (_, _, a) = run(&f, "det-a");
    let (_, _, b) = run(&f, "det-b");
    assert!(
        a == b,
        "two runs of the same scenario with [barrier] differ"
    );
}

#[test]
fn bad_barrier_tables_name_field_value_and_constraint() {
    let err = |b: BarrierFile| {
        let mut f = example();
        f.barrier = Some(b);
        f.validate().unwrap_err().to_string()
    };
    let e = err(BarrierFile {
        safety_distance: -0.1,
        ..barrier()
    });
    assert!(
        e.contains("barrier.safety_distance") && e.contains("-0.1") && e.contains("> 0"),
        "{e}"
    );
    let e = err(BarrierFile {
        arena_max: None,
        ..barrier()
    });
    assert!(
        e.contains("barrier.arena_min") && e.contains("together"),
        "{e}"
    );
    let e = err(BarrierFile {
        arena_max: Some([-2.0, 1.0]),
        ..barrier()
    });
    assert!(
        e.contains("barrier.arena_max") && e.contains("above"),
        "{e}"
    );
    // a double integrator has no wheel limits to take the speed limit from
    let p = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../examples/radial-s2.toml");
    let mut f = ScenarioFile::load(&p).unwrap();
    f.barrier = Some(barrier());
    let e = f.validate().unwrap_err().to_string();
    assert!(
        e.contains("barrier.max_speed") && e.contains("physics.max_speed"),
        "{e}"
    );
    // 3D controllers are refused
    let p =
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../examples/curve-helicoid.toml");
    let mut f = ScenarioFile::load(&p).unwrap();
    f.barrier = Some(BarrierFile {
        max_speed: Some(1.0),
        ..barrier()
    });
    let e = f.validate().unwrap_err().to_string();
    assert!(e.contains("barrier") && e.contains("plane"), "{e}");
    // the table's unknown fields are refused by the parser
    let text = format!(
        "{}\n[barrier]\nsafety_distanse = 0.2\n",
        example().to_toml()
    );
    assert!(ScenarioFile::parse(&text, std::path::Path::new("x.toml")).is_err());
}

#[test]
fn the_wheel_limited_speed_is_the_default_speed_limit() {
    // GRITSbot: r φ̇ = 0.2 m/s ahead, 0.2·d/(L/2) = 0.1905 m/s sideways: inscribed 0.138
    let mut f = example();
    f.barrier = Some(barrier());
    let sc = f.validate().unwrap();
    let s = sc.barrier.unwrap().max_speed;
    let (a, b) = (0.016 * 12.5, 0.016 * 12.5 * 0.05 / 0.0525);
    assert!((s - a * b / f64::hypot(a, b)).abs() < 1e-12, "{s}");
    assert!(s > 0.13 && s < 0.2, "{s}");
}
