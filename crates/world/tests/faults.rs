//! The fault medium and robot faults in the in-process engine: each fault does what it says,
//! on a fixed seed, and the same faults give the same bits twice.

use swarmseg_world::recorder::{Recorder, Summary, claim_run_dir};
use swarmseg_world::scenario::ScenarioFile;
use swarmseg_world::sim::Sim;

fn example() -> ScenarioFile {
    let p = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../examples/radial-s2-faults.toml");
    ScenarioFile::load(&p).unwrap()
}

struct Rows {
    rows: Vec<Vec<f64>>,
    metrics: Vec<Vec<f64>>,
    summary: serde_json::Value,
}

fn run(f: &ScenarioFile, tag: &str) -> Rows {
    let dir = std::path::PathBuf::from(env!("CARGO_TARGET_TMPDIR"))
        .join(format!("faults-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    claim_run_dir(&dir, false).unwrap();
    let sc = f.validate().unwrap();
    let mut rec = Recorder::create(&dir, &sc.file.to_toml(), sc.controller.columns()).unwrap();
    let mut sim = Sim::<swarmseg_control::radial::Radial>::new(sc);
    while !sim.engine.is_done() {
        sim.step(Some(&mut rec)).unwrap();
    }
    rec.finish(&Summary::from_engine(&sim.engine, "sim", 0.0, false))
        .unwrap();
    let parse = |name: &str| -> Vec<Vec<f64>> {
        std::fs::read_to_string(dir.join(name))
            .unwrap()
            .lines()
            .skip(1)
            .map(|l| {
                l.split(',')
                    .map(|x| x.parse().unwrap_or(f64::NAN))
                    .collect()
            })
            .collect()
    };
    let summary =
        serde_json::from_str(&std::fs::read_to_string(dir.join("summary.json")).unwrap()).unwrap();
    Rows {
        rows: parse("trajectory.csv"),
        metrics: parse("metrics.csv"),
        summary,
    }
}

// trajectory columns: tick,time,robot,group,x,y,z,vx,vy,vz,radius
fn robot_rows(r: &Rows, robot: usize) -> Vec<&Vec<f64>> {
    r.rows
        .iter()
        .filter(|row| row[2] as usize == robot)
        .collect()
}

#[test]
fn faults_are_deterministic_and_every_fault_acts() {
    let f = example();
    let a = run(&f, "a");
    let b = run(&f, "b");
    let bits = |r: &Rows| {
        r.rows
            .iter()
            .flatten()
            .map(|x| x.to_bits())
            .collect::<Vec<_>>()
    };
    assert_eq!(bits(&a), bits(&b), "same faults, same seed, different bits");

    // crash at tick 800: robot 3 is failed and stops moving
    let failed = a.summary["failed_robots"].as_array().unwrap();
    assert_eq!(failed.len(), 1);
    assert_eq!(
        (failed[0]["robot"].as_u64(), failed[0]["tick"].as_u64()),
        (Some(3), Some(800))
    );
    let r3: Vec<_> = robot_rows(&a, 3)
        .into_iter()
        .filter(|r| r[0] >= 810.0)
        .collect();
    assert!(
        r3.iter()
            .all(|r| r[4] == r3[0][4] && r[5] == r3[0][5] && r[7] == 0.0),
        "a crashed body stops"
    );

    // freeze 1200..1350: robot 7 keeps its last command (zero-order hold): its radius column
    // stays, and its acceleration is constant, so second differences of x are equal
    let r7: Vec<_> = robot_rows(&a, 7)
        .into_iter()
        .filter(|r| (1200.0..1350.0).contains(&r[0]))
        .collect();
    assert!(r7.iter().all(|r| r[10] == r7[0][10]));
    let ax: Vec<f64> = r7.windows(2).map(|w| w[1][7] - w[0][7]).collect();
    assert!(
        ax.windows(2).all(|w| (w[1] - w[0]).abs() < 1e-9),
        "frozen controller: constant acceleration"
    );

    // join at tick 2000: robot 14 is absent before, present after at (8, 8)
    let r14 = robot_rows(&a, 14);
    assert!(r14.iter().all(|r| r[0] >= 2000.0));
    assert_eq!((r14[0][0], r14[0][4], r14[0][5]), (2000.0, 8.0, 8.0));

    // regroup at tick 2500: robot 6 moves from group 1 to group 2, and ends on ring 3
    let r6 = robot_rows(&a, 6);
    assert!(r6.iter().all(|r| if r[0] < 2500.0 {
        r[3] == 1.0
    } else {
        r[3] == 2.0
    }));
    assert!(
        (r6.last().unwrap()[10] - 7.2).abs() < 1e-9,
        "regrouped robot's radius {}",
        r6.last().unwrap()[10]
    );

    // metrics columns: ...,sent,delivered,alive,dropped_range,dropped_loss,dropped_partition,...
    let part: Vec<(f64, f64)> = a.metrics.iter().map(|m| (m[0], m[13])).collect();
    assert!(
        part.iter()
            .filter(|(t, _)| (1000.0..1500.0).contains(t))
            .any(|(_, d)| *d > 0.0),
        "the partition cuts links"
    );
    assert!(
        part.iter()
            .filter(|(t, _)| !(1000.0..1500.0).contains(t))
            .all(|(_, d)| *d == 0.0),
        "and heals"
    );
    let m = &a.summary["messages"];
    for k in ["dropped_loss", "delayed", "duplicated", "dropped_range"] {
        assert!(m[k].as_u64().unwrap() > 0, "{k} = {}", m[k]);
    }
    // despite all this, the survivors segregate
    assert_eq!(a.summary["segregated"], true, "{}", a.summary);
}

#[test]
fn bernoulli_loss_drops_the_configured_fraction() {
    let mut f = ScenarioFile::default_scenario();
    f.steps = 3000;
    f.faults = toml::from_str("[loss]\nmodel = \"bernoulli\"\np = 0.3\n").unwrap();
    let sc = f.validate().unwrap();
    let mut sim = Sim::<swarmseg_control::radial::Radial>::new(sc);
    while !sim.engine.is_done() {
        sim.step(None).unwrap();
    }
    let t = sim.engine.traffic();
    let rate = t.dropped_loss as f64 / (t.dropped_loss + t.delivered) as f64;
    assert!((rate - 0.3).abs() < 0.01, "loss rate {rate}");
}

#[test]
fn a_fixed_delay_holds_every_copy_for_its_ticks() {
    let mut f = ScenarioFile::default_scenario();
    f.steps = 500;
    f.faults = toml::from_str("[delay]\nmodel = \"fixed\"\nticks = 4\n").unwrap();
    let mut sim = Sim::<swarmseg_control::radial::Radial>::new(f.validate().unwrap());
    let mut delivered_first = None;
    while !sim.engine.is_done() {
        let m = sim.step(None).unwrap();
        if delivered_first.is_none() && m.traffic.delivered > 0 {
            delivered_first = Some(m.tick);
        }
    }
    // every copy waits 4 extra ticks: routed at tick 0, first delivered when routing tick 4
    assert_eq!(delivered_first, Some(4));
}
