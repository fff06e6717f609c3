//! The recorder's writer thread: a write error reaches the caller, and dropping a recorder
//! mid-run leaves complete rows.

use swarmseg_world::recorder::{Recorder, claim_run_dir};
use swarmseg_world::scenario::ScenarioFile;
use swarmseg_world::sim::AnySim;

fn scenario() -> ScenarioFile {
    let p = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../examples/radial-s2.toml");
    let mut f = ScenarioFile::load(&p).unwrap();
    f.groups.sizes = vec![20; 5];
    f.steps = 400;
    f.record.every = 1;
    f
}

fn fresh_dir(tag: &str) -> std::path::PathBuf {
    let dir = std::path::PathBuf::from(env!("CARGO_TARGET_TMPDIR"))
        .join(format!("recorder-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    claim_run_dir(&dir, false).unwrap();
    dir
}

/// `trajectory.csv` on a full device (a link to /dev/full): the error, naming the file, comes
/// back from the recorder within the run, not later and not never.
#[test]
fn a_full_disk_is_an_error_of_the_run() {
    let dir = fresh_dir("full");
    let traj = dir.join("trajectory.csv");
    std::os::unix::fs::symlink("/dev/full", &traj).unwrap();
    let sc = scenario().validate().unwrap();
    let mut rec = Recorder::for_scenario(&dir, &sc).unwrap();
    let mut sim = AnySim::new(sc);
    let mut failed = None;
    while !sim.is_done() {
        if let Err(e) = sim.step(Some(&mut rec)) {
            failed = Some(e);
            break;
        }
    }
    let e = match failed {
        Some(e) => e,
        None => rec.flush().expect_err("writes to /dev/full succeeded"),
    };
    let text = e.to_string();
    assert!(text.contains("trajectory.csv"), "{text}");
    assert!(text.contains("No space left"), "{text}");
    std::fs::remove_dir_all(&dir).unwrap();
}

/// A recorder dropped without `finish` (an error elsewhere, a panic that unwinds) writes every
/// row it was handed: as many complete trajectory rows as robots × recorded ticks.
#[test]
fn a_dropped_recorder_leaves_every_row_it_was_handed() {
    let dir = fresh_dir("drop");
    let sc = scenario().validate().unwrap();
    let mut rec = Recorder::for_scenario(&dir, &sc).unwrap();
    let mut sim = AnySim::new(sc);
    for _ in 0..150 {
        sim.step(Some(&mut rec)).unwrap();
    }
    drop(rec);
    let text = std::fs::read_to_string(dir.join("trajectory.csv")).unwrap();
    assert!(text.ends_with('\n'));
    assert_eq!(text.lines().count(), 1 + 150 * 100);
    let metrics = std::fs::read_to_string(dir.join("metrics.csv")).unwrap();
    assert_eq!(metrics.lines().count(), 1 + 150);
    std::fs::remove_dir_all(&dir).unwrap();
}
