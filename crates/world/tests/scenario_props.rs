//! Property tests of the scenario loader and validator (issue 14): every example of
//! `examples/` with one field replaced by an arbitrary TOML value, deleted, or a key added. The
//! loader and the validator must answer with a scenario or an error that names what is wrong;
//! a scenario that validates must then run a few ticks without a panic. proptest catches a
//! panic as a failure and shrinks it to the smallest input that panics.

#[path = "../../../tests/common/fuzz_cases.rs"]
mod fuzz_cases;
#[path = "../../../tests/common/toml_mutate.rs"]
mod toml_mutate;

use proptest::prelude::*;
use std::path::{Path, PathBuf};
use swarmseg_world::scenario::ScenarioFile;
use swarmseg_world::sim::AnySim;
use toml_mutate::{edit, mutate};

fn examples() -> &'static [(PathBuf, toml::Table)] {
    static EXAMPLES: std::sync::OnceLock<Vec<(PathBuf, toml::Table)>> = std::sync::OnceLock::new();
    EXAMPLES.get_or_init(load_examples)
}

fn load_examples() -> Vec<(PathBuf, toml::Table)> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../examples");
    let mut out: Vec<(PathBuf, toml::Table)> = std::fs::read_dir(&dir)
        .unwrap()
        .flatten()
        .map(|e| e.path())
        .filter(|p| p.extension().is_some_and(|x| x == "toml"))
        .filter_map(|p| {
            let text = std::fs::read_to_string(&p).unwrap();
            // bridge configs and other TOML files that are not scenarios are skipped
            ScenarioFile::parse(&text, &p).ok()?;
            Some((p, text.parse::<toml::Table>().unwrap()))
        })
        .collect();
    out.sort_by(|a, b| a.0.cmp(&b.0));
    assert!(out.len() >= 10, "the examples are the seeds: {}", out.len());
    out
}

/// Run a validated scenario a few ticks, when it is small enough to do so in a test.
fn run_a_little(f: &ScenarioFile) {
    let Ok(sc) = f.validate() else { return };
    let rounds = sc.controller.info().rounds_per_tick;
    if sc.groups.len() > 300 || rounds > 200 {
        return;
    }
    let mut sim = AnySim::new(sc);
    for _ in 0..5 {
        if sim.is_done() {
            break;
        }
        if sim.step(None).is_err() {
            break;
        }
    }
}

proptest! {
    #![proptest_config(fuzz_cases::config(1500))]

    #[test]
    fn one_mutated_field_gives_a_scenario_or_a_clear_error(
        which in any::<prop::sample::Index>(),
        at in any::<prop::sample::Index>(),
        e in edit(),
    ) {
        let ex = examples();
        let (path, table) = &ex[which.index(ex.len())];
        let text = mutate(table, at, e);
        match ScenarioFile::parse(&text, path) {
            Err(err) => prop_assert!(!err.to_string().trim().is_empty()),
            Ok(f) => {
                if let Err(err) = f.validate() {
                    let msg = err.to_string();
                    prop_assert!(msg.len() > 10, "an error that says nothing: {msg:?}");
                }
                run_a_little(&f);
            }
        }
    }

    /// Arbitrary text, most of it not TOML at all.
    #[test]
    fn arbitrary_text_is_an_error_not_a_panic(text in "\\PC{0,200}") {
        if let Ok(f) = ScenarioFile::parse(&text, Path::new("fuzz.toml")) {
            let _ = f.validate();
        }
    }
}
