//! A parallel tick gives the same bits as a serial one (`swarmseg_world::parallel`): the same
//! scenario stepped with `Parallel::Off` and `Parallel::On`, compared tick by tick — every body
//! state, every tick's metrics — for each controller kind, with link faults, and with the
//! estimator's communication rounds.

use swarmseg_world::parallel::Parallel;
use swarmseg_world::scenario::ScenarioFile;
use swarmseg_world::sim::AnySim;

fn example(name: &str) -> ScenarioFile {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../examples")
        .join(name);
    ScenarioFile::load(&path).unwrap()
}

/// Step `f` for `ticks` ticks both ways and compare everything each tick.
fn same_bits(f: &ScenarioFile, ticks: u64) {
    let sc = f.validate().unwrap();
    let mut serial = AnySim::new(sc.clone());
    let mut parallel = AnySim::new(sc);
    serial.set_parallel(Parallel::Off);
    parallel.set_parallel(Parallel::On);
    for k in 0..ticks {
        let a = serial.step(None).unwrap();
        let b = parallel.step(None).unwrap();
        assert_eq!(
            format!("{a:?}"),
            format!("{b:?}"),
            "{}: metrics of tick {k}",
            f.name
        );
        for (i, (x, y)) in serial.states().iter().zip(parallel.states()).enumerate() {
            for (u, v) in [(x.position, y.position), (x.velocity, y.velocity)] {
                assert!(
                    u.iter()
                        .zip(v.iter())
                        .all(|(p, q)| p.to_bits() == q.to_bits()),
                    "{}: robot {i} at tick {k}: {u:?} vs {v:?}",
                    f.name
                );
            }
        }
        if serial.is_done() {
            break;
        }
    }
}

#[test]
fn radial_with_600_robots_is_bit_identical_in_parallel() {
    let mut f = example("radial-s2.toml");
    f.groups.sizes = vec![60; 10];
    same_bits(&f, 120);
}

#[test]
fn faults_and_rounds_and_3d_are_bit_identical_in_parallel() {
    let mut f = example("radial-s2-faults.toml");
    f.groups.sizes = vec![70; 8];
    same_bits(&f, 80);
    let mut f = example("estimator-fig-5-11.toml");
    f.steps = 30;
    same_bits(&f, 30);
    let f = example("curve-helicoid.toml");
    same_bits(&f, 150);
}

/// From `PARALLEL_ACT_FROM` (4,096) robots the bodies are integrated on the threads too: a
/// double integrator, the author's velocity commands and unicycles, 5,000 robots each.
#[test]
fn bodies_of_5000_robots_integrate_bit_identically_in_parallel() {
    for name in [
        "radial-s2.toml",
        "radial-robotarium-gamma8.toml",
        "radial-robotarium-unicycle.toml",
    ] {
        let mut f = example(name);
        f.groups.sizes = vec![500; 10];
        same_bits(&f, 12);
    }
}

/// A recorded run writes the same bytes in parallel, where a tick's CSV rows are formatted
/// in chunks on the threads: 2,400 robots (three chunks), every tick recorded, a robot of the
/// middle chunk without rows until it joins.
#[test]
fn recorded_files_are_the_same_bytes_in_parallel() {
    use swarmseg_world::recorder::{Recorder, claim_run_dir};
    let path =
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../examples/radial-s2.toml");
    let text = std::fs::read_to_string(&path).unwrap()
        + "\n[[faults.robot]]\ntick = 20\nrobot = 1500\nkind = \"join\"\n";
    let mut f = ScenarioFile::parse(&text, &path).unwrap();
    f.groups.sizes = vec![300; 8];
    f.steps = 40;
    f.record.every = 1;
    let files = |p: Parallel| -> Vec<String> {
        let dir = std::path::PathBuf::from(env!("CARGO_TARGET_TMPDIR"))
            .join(format!("parallel-rows-{p:?}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        claim_run_dir(&dir, false).unwrap();
        let sc = f.validate().unwrap();
        let mut rec = Recorder::for_scenario(&dir, &sc).unwrap();
        let mut sim = AnySim::new(sc);
        sim.set_parallel(p);
        while !sim.is_done() {
            sim.step(Some(&mut rec)).unwrap();
        }
        rec.finish(&sim.summary("sim", 0.0, false)).unwrap();
        let read = |name: &str| std::fs::read_to_string(dir.join(name)).unwrap();
        let out = vec![read("trajectory.csv"), read("metrics.csv")];
        std::fs::remove_dir_all(&dir).unwrap();
        out
    };
    let (serial, parallel) = (files(Parallel::Off), files(Parallel::On));
    let rows = serial[0].lines().count();
    assert_eq!(
        rows,
        1 + 40 * 2400 - 20,
        "one row per visible robot and tick"
    );
    assert!(
        serial == parallel,
        "trajectory.csv or metrics.csv differ in parallel"
    );
}
