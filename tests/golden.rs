//! Behaviour must not change under refactoring: every scenario in `examples/` is run with
//! `swarmseg sim` at a fixed seed for a few thousand ticks, and the sha256 of its
//! `trajectory.csv` and `metrics.csv` (over a fixed list of columns, so that added columns do
//! not count) and the key fields of `summary.json` are compared with `tests/golden/expected.tsv`.
//!
//! The expected file was written by this test (`SWARMSEG_GOLDEN_WRITE=1`) at commit a0d044f,
//! before the controller-registry refactoring (issue 11); the summary column was recomputed
//! from the text of the same a0d044f run directories when the summary hash moved from
//! re-parsed JSON values to the written text. Renamed columns are mapped back to their old
//! names by [`RENAMED`], so the hashes stay those of the old files. Scenarios added later
//! (the abstraction examples) were recorded when they were added; the Chapter 3 lines were
//! re-recorded when those controllers' behaviour changed on purpose (the discrete-time collision
//! rows and ε = 0.5: abstraction and estimator lines only, every radial and curve line unchanged),
//! and the estimator's trajectory hash once more when it gained the `est_*` columns (its metrics
//! and summary hashes unchanged).

use sha2::{Digest, Sha256};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Command;

mod common;

/// Ticks per scenario, the seed, and how often a tick is recorded.
const STEPS: u64 = 3000;
const SEED: u64 = 11;
const RECORD_EVERY: u64 = 7;

/// (new name, old name): columns renamed since the expected file was written.
const RENAMED: &[(&str, &str)] = &[("segregation_error", "radial_error")];

/// The columns the hashes cover (old names), as they were when the expected file was written.
const METRICS_COLUMNS: &[&str] = &[
    "tick",
    "time",
    "radial_error",
    "wrong_pairs",
    "cross_pairs",
    "uniformity_error",
    "min_distance",
    "information_fraction",
    "sent",
    "delivered",
    "alive",
    "dropped_range",
    "dropped_loss",
    "dropped_partition",
    "dropped_overflow",
    "delayed",
    "duplicated",
    "collisions",
    "hull_overlap",
    "disc_overlap",
];

/// `summary.json` fields compared as text (old names).
const SUMMARY_FIELDS: &[&str] = &[
    "segregated",
    "first_segregated_tick",
    "settled_tick",
    "final_error",
    "final_uniformity_error",
    "min_distance",
    "mean_information_fraction",
    "ticks_run",
    "messages",
    "failed_robots",
    "collisions",
    "first_collision_tick",
    "final_hull_overlap",
    "final_disc_overlap",
    "diverged_tick",
];

fn old_name(name: &str) -> &str {
    RENAMED
        .iter()
        .find(|(new, _)| *new == name)
        .map_or(name, |(_, old)| old)
}

/// sha256 of the CSV restricted to `columns` (all columns when None), in that order.
fn csv_hash(path: &Path, columns: Option<&[&str]>) -> String {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let mut lines = text.lines();
    let header: Vec<&str> = lines
        .next()
        .expect("a header")
        .split(',')
        .map(old_name)
        .collect();
    let pick: Vec<usize> = match columns {
        None => (0..header.len()).collect(),
        Some(cols) => {
            cols.iter()
                .map(|c| {
                    header.iter().position(|h| h == c).unwrap_or_else(|| {
                        panic!("{}: no column {c} in {header:?}", path.display())
                    })
                })
                .collect()
        }
    };
    let mut h = Sha256::new();
    let row = |fields: &[&str]| {
        pick.iter()
            .map(|&k| fields[k])
            .collect::<Vec<_>>()
            .join(",")
    };
    h.update(row(&header).as_bytes());
    h.update(b"\n");
    for line in lines {
        let fields: Vec<&str> = line.split(',').collect();
        h.update(row(&fields).as_bytes());
        h.update(b"\n");
    }
    format!("{:x}", h.finalize())
}

/// sha256 of the `SUMMARY_FIELDS` entries of `summary.json` as text (the pretty-printed
/// value of each top-level key), so that a float is compared as written, not as re-parsed
/// (serde_json's float parsing depends on features other crates may switch on).
fn summary_hash(path: &Path) -> String {
    let text = std::fs::read_to_string(path).unwrap();
    let mut fields: BTreeMap<String, String> = BTreeMap::new();
    let mut current: Option<String> = None;
    for line in text.lines() {
        if let Some(rest) = line.strip_prefix("  \"")
            && let Some((key, value)) = rest.split_once("\": ")
        {
            let key = old_name(key).to_string();
            fields.insert(key.clone(), value.trim_end_matches(',').to_string());
            current = Some(key);
        } else if (line.starts_with("    ") || line.starts_with("  ]") || line.starts_with("  }"))
            && let Some(k) = &current
        {
            let v = fields.get_mut(k).unwrap();
            v.push_str(line.trim().trim_end_matches(','));
        }
    }
    let mut h = Sha256::new();
    for f in SUMMARY_FIELDS {
        let val = fields
            .get(*f)
            .unwrap_or_else(|| panic!("{}: no field {f}", path.display()));
        h.update(format!("{f}={val}\n").as_bytes());
    }
    format!("{:x}", h.finalize())
}

fn scenarios() -> Vec<PathBuf> {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../examples");
    let mut out: Vec<PathBuf> = std::fs::read_dir(&root)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "toml"))
        // a bridge configuration, not a scenario
        .filter(|p| {
            !p.file_name()
                .unwrap()
                .to_string_lossy()
                .starts_with("bridge-")
        })
        .collect();
    out.sort();
    out
}

fn expected_path() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../tests/golden/expected.tsv")
}

/// One line of the expected file: scenario, trajectory hash, metrics hash, summary hash.
fn run_one(scenario: &Path, out: &Path) -> String {
    let mut c = Command::new(common::swarmseg());
    c.args(["sim", "-q", "--no-viz"])
        .arg(scenario)
        .args(["--seed", &SEED.to_string()])
        .args(["--steps", &STEPS.to_string()])
        .args(["--record-every", &RECORD_EVERY.to_string()])
        .arg("--out")
        .arg(out);
    let (status, _, err) = common::run_ok(c, 600);
    assert!(
        status.success(),
        "{}: swarmseg sim failed: {err}",
        scenario.display()
    );
    format!(
        "{}\t{}\t{}\t{}",
        scenario.file_name().unwrap().to_string_lossy(),
        csv_hash(&out.join("trajectory.csv"), None),
        csv_hash(&out.join("metrics.csv"), Some(METRICS_COLUMNS)),
        summary_hash(&out.join("summary.json")),
    )
}

#[test]
fn every_example_gives_the_recorded_bits() {
    let tmp = common::unique_dir("golden");
    let lines: Vec<String> = scenarios()
        .iter()
        .map(|s| {
            let name = s.file_stem().unwrap().to_string_lossy().into_owned();
            run_one(s, &tmp.join(name))
        })
        .collect();
    let got = lines.join("\n") + "\n";
    if std::env::var_os("SWARMSEG_GOLDEN_WRITE").is_some() {
        std::fs::write(expected_path(), &got).unwrap();
        return;
    }
    let want = std::fs::read_to_string(expected_path()).expect("tests/golden/expected.tsv");
    let want: BTreeMap<&str, &str> = want
        .lines()
        .map(|l| (l.split('\t').next().unwrap(), l))
        .collect();
    let mut wrong = Vec::new();
    for l in got.lines() {
        let name = l.split('\t').next().unwrap();
        match want.get(name) {
            Some(w) if *w == l => {}
            Some(w) => wrong.push(format!("changed:\n  want {w}\n  got  {l}")),
            None => wrong.push(format!(
                "new scenario (add it with SWARMSEG_GOLDEN_WRITE=1): {l}"
            )),
        }
    }
    assert!(wrong.is_empty(), "{}", wrong.join("\n"));
}
