//! `--format parquet`: `trajectory.parquet` and `metrics.parquet` hold exactly the values of
//! the CSVs, a lockstep `run` writes the same bytes as `sim`, `swarmseg report` draws a
//! parquet run as it draws the CSV one, and a bad `--format` is refused by name.

mod common;
use common::*;
use std::path::{Path, PathBuf};
use swarmseg_world::columnar::{ROW_GROUP_ROWS, TableReader};

fn example(name: &str) -> String {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../examples")
        .join(name)
        .to_str()
        .unwrap()
        .to_string()
}

fn sim(rt: &Path, out: &Path, args: &[&str]) {
    let mut a = vec!["sim", "-q", "--no-viz", "--out", out.to_str().unwrap()];
    a.extend_from_slice(args);
    let (st, stdout, err) = run_ok(cmd(rt, &a), 300);
    assert!(st.success(), "sim {args:?} failed: {stdout}\n{err}");
}

/// A CSV as its header and columns of f64 (the CSV's floats are shortest round-trip: the
/// parsed value is the written one, bit for bit).
fn read_csv(path: &Path) -> (Vec<String>, Vec<Vec<f64>>) {
    let text = std::fs::read_to_string(path).unwrap();
    let mut lines = text.lines();
    let header: Vec<String> = lines
        .next()
        .unwrap()
        .split(',')
        .map(str::to_string)
        .collect();
    let mut cols = vec![Vec::new(); header.len()];
    for l in lines {
        let fields: Vec<&str> = l.split(',').collect();
        assert_eq!(fields.len(), header.len(), "{}: {l}", path.display());
        for (c, f) in fields.iter().enumerate() {
            cols[c].push(f.parse::<f64>().unwrap());
        }
    }
    (header, cols)
}

fn read_parquet(path: &Path) -> (Vec<String>, Vec<Vec<f64>>, usize) {
    let r = TableReader::open(path).unwrap();
    let cols = (0..r.columns().len())
        .map(|c| {
            (0..r.row_groups())
                .flat_map(|g| r.read_f64(g, c).unwrap())
                .collect()
        })
        .collect();
    (r.columns().to_vec(), cols, r.row_groups())
}

/// Equal as values: the same bits, or both NaN (the CSV spells every NaN `NaN`).
fn same(a: f64, b: f64) -> bool {
    a.to_bits() == b.to_bits() || (a.is_nan() && b.is_nan())
}

fn assert_same_table(csv: &Path, parquet: &Path) -> usize {
    let (ch, cc) = read_csv(csv);
    let (ph, pc, groups) = read_parquet(parquet);
    assert_eq!(
        ch,
        ph,
        "{} and {}: columns",
        csv.display(),
        parquet.display()
    );
    assert!(!cc[0].is_empty(), "{}: no rows", csv.display());
    for (c, name) in ch.iter().enumerate() {
        assert_eq!(cc[c].len(), pc[c].len(), "column {name}: rows");
        if let Some(r) = (0..cc[c].len()).find(|&r| !same(cc[c][r], pc[c][r])) {
            panic!(
                "{}: column {name}, row {r}: csv {} parquet {}",
                parquet.display(),
                cc[c][r],
                pc[c][r]
            );
        }
    }
    groups
}

/// `sim --format parquet` and `sim` of the same scenario: equal values in every cell of both
/// tables. The default scenario (the controller's `radius` column, two row groups), the
/// Sec. 3.2 controller (its `mean_*` metric columns) and radial Scenario 2 under faults
/// (robots whose rows go missing).
#[test]
fn sim_format_parquet_holds_the_values_of_the_csvs() {
    let rt = unique_dir("pq-rt");
    let faults = example("radial-s2-faults.toml");
    let abstraction = example("abstraction-4x5.toml");
    // 15 robots × 4400 ticks: more rows than one row group
    let cases: [(&str, Vec<&str>, usize); 3] = [
        ("default", vec!["--steps", "4400", "--record-every", "1"], 2),
        ("abstraction", vec![&abstraction, "--steps", "150"], 1),
        ("faults", vec![&faults, "--steps", "3000"], 1),
    ];
    const { assert!(15 * 4400 > ROW_GROUP_ROWS) };
    for (name, args, row_groups) in cases {
        let csv = unique_dir(&format!("pq-csv-{name}"));
        let pq = unique_dir(&format!("pq-pq-{name}"));
        sim(&rt, &csv, &args);
        let mut a = args.clone();
        a.extend(["--format", "parquet"]);
        sim(&rt, &pq, &a);
        assert!(!pq.join("trajectory.csv").exists() && !pq.join("metrics.csv").exists());
        let g = assert_same_table(&csv.join("trajectory.csv"), &pq.join("trajectory.parquet"));
        assert_eq!(g, row_groups, "{name}: row groups of trajectory.parquet");
        assert_same_table(&csv.join("metrics.csv"), &pq.join("metrics.parquet"));
        assert_eq!(summary(&pq)["record_format"], "parquet");
        assert_eq!(summary(&csv)["record_format"], "csv");
        let toml = std::fs::read_to_string(pq.join("scenario.toml")).unwrap();
        assert!(toml.contains("format = \"parquet\""), "{toml}");
        if name == "faults" {
            // the crashed robot 3 has no rows after tick 800
            let t = TableReader::open(&pq.join("trajectory.parquet")).unwrap();
            assert!(t.rows() < 15 * 301, "{} rows", t.rows());
        }
        if name == "abstraction" {
            let (h, _, _) = read_parquet(&pq.join("metrics.parquet"));
            assert!(h.ends_with(&[
                "mean_n_neighbour_groups".into(),
                "mean_sigma_error".into(),
                "mean_qp_fallbacks".into()
            ]));
        }
    }
}

/// Lockstep `swarmseg run --format parquet` (a process per robot) writes the bytes of `sim
/// --format parquet`: both parquet files, across a row-group boundary.
#[test]
fn lockstep_run_format_parquet_equals_sim_byte_for_byte() {
    let rt = unique_dir("pq-run-rt");
    let out = unique_dir("pq-run");
    let sim_out = unique_dir("pq-run-sim");
    let args = [
        "--steps",
        "4400",
        "--seed",
        "5",
        "--record-every",
        "1",
        "--format",
        "parquet",
    ];
    let mut a = vec!["run", "-q", "--no-viz", "--out", out.to_str().unwrap()];
    a.extend_from_slice(&args);
    let (st, stdout, err) = run_ok(cmd(&rt, &a), 300);
    assert!(st.success(), "run failed: {stdout}\n{err}");
    sim(&rt, &sim_out, &args);
    for f in ["trajectory.parquet", "metrics.parquet"] {
        let run = std::fs::read(out.join(f)).unwrap();
        let sim = std::fs::read(sim_out.join(f)).unwrap();
        assert!(run == sim, "{f} of run and sim differ");
    }
    assert!(!out.join("trajectory.csv").exists());
    let t = TableReader::open(&out.join("trajectory.parquet")).unwrap();
    assert_eq!((t.rows(), t.row_groups()), (15 * 4400, 2));
    let s = summary(&out);
    assert_eq!(s["mode"], "lockstep");
    assert_eq!(s["record_format"], "parquet");
}

fn report(rt: &Path, dir: &Path) {
    let (st, stdout, err) = run_ok(cmd(rt, &["report", dir.to_str().unwrap()]), 300);
    assert!(st.success(), "report {}: {stdout}\n{err}", dir.display());
}

/// `swarmseg report` of a parquet run draws what it draws of the CSV run of the same
/// scenario: the same pictures, byte for byte. The default scenario (the `radius` column: the
/// circles) and the Sec. 3.3 estimator (the `est_*` columns: the estimated discs).
#[test]
fn report_of_a_parquet_run_draws_the_pictures_of_the_csv_run() {
    let rt = unique_dir("pq-report-rt");
    let estimator = example("estimator-fig-5-11.toml");
    for (name, args) in [
        ("default", vec!["--steps", "600"]),
        ("estimator", vec![&estimator[..], "--steps", "300"]),
    ] {
        let csv = unique_dir(&format!("pq-report-csv-{name}"));
        let pq = unique_dir(&format!("pq-report-pq-{name}"));
        sim(&rt, &csv, &args);
        sim(&rt, &pq, &[&args[..], &["--format", "parquet"]].concat());
        report(&rt, &csv);
        report(&rt, &pq);
        for f in [
            "snapshot.svg",
            "snapshot.png",
            "strip.png",
            "metrics.png",
            "animation.gif",
        ] {
            let a = std::fs::read(csv.join(f)).unwrap();
            let b = std::fs::read(pq.join(f)).unwrap();
            assert!(a == b, "{name}: {f} of the csv and the parquet run differ");
        }
        assert!(pq.join("report.html").is_file());
    }
}

/// A parquet file cut short (a world killed before its end leaves no footer) is a clear
/// error naming the file, exit code 2.
#[test]
fn report_of_a_truncated_parquet_run_names_the_file() {
    let rt = unique_dir("pq-trunc-rt");
    let pq = unique_dir("pq-trunc");
    sim(&rt, &pq, &["--steps", "50", "--format", "parquet"]);
    let t = pq.join("trajectory.parquet");
    let bytes = std::fs::read(&t).unwrap();
    std::fs::write(&t, &bytes[..bytes.len() - 64]).unwrap();
    let (st, _, err) = run_ok(cmd(&rt, &["report", pq.to_str().unwrap()]), 60);
    assert_eq!(st.code(), Some(2), "{err}");
    assert!(
        err.contains("trajectory.parquet") && err.contains("footer"),
        "{err}"
    );
}

/// `--format xyz` names the flag, the value and the allowed values, and nothing runs; a
/// scenario file's `[record] format = "xyz"` likewise.
#[test]
fn a_bad_format_is_refused_naming_the_flag_value_and_choices() {
    let rt = unique_dir("pq-bad-rt");
    for sub in ["sim", "run"] {
        let out = unique_dir("pq-bad");
        let o = out.join("r");
        let (st, _, err) = run_ok(
            cmd(
                &rt,
                &[sub, "-q", "--format", "xyz", "--out", o.to_str().unwrap()],
            ),
            60,
        );
        assert_eq!(st.code(), Some(2), "{sub}: {err}");
        for w in ["--format", "xyz", "csv", "parquet"] {
            assert!(err.contains(w), "{sub}: `{w}` not in: {err}");
        }
        assert!(!o.exists(), "{sub}: a run directory was made");
    }
    let dir = unique_dir("pq-bad-file");
    let sc = dir.join("bad.toml");
    let text = std::fs::read_to_string(example("radial-s2.toml")).unwrap();
    assert!(!text.contains("[record]"));
    std::fs::write(&sc, format!("{text}\n[record]\nformat = \"xyz\"\n")).unwrap();
    let o: PathBuf = dir.join("r");
    let (st, _, err) = run_ok(
        cmd(
            &rt,
            &[
                "sim",
                "-q",
                sc.to_str().unwrap(),
                "--out",
                o.to_str().unwrap(),
            ],
        ),
        60,
    );
    assert_eq!(st.code(), Some(2), "{err}");
    for w in ["format", "xyz", "csv", "parquet"] {
        assert!(err.contains(w), "`{w}` not in: {err}");
    }
}

/// `--force` over a run of the other format leaves only the new format's files; without it a
/// parquet run is not overwritten.
#[test]
fn force_replaces_a_run_of_the_other_format() {
    let rt = unique_dir("pq-force-rt");
    let d = unique_dir("pq-force").join("r");
    sim(&rt, &d, &["--steps", "30", "--format", "parquet"]);
    let o = d.to_str().unwrap();
    let (st, _, err) = run_ok(cmd(&rt, &["sim", "-q", "--steps", "30", "--out", o]), 60);
    assert_eq!(st.code(), Some(2), "{err}");
    assert!(err.contains("already holds a run"), "{err}");
    sim(&rt, &d, &["--steps", "30", "--force"]);
    assert!(d.join("trajectory.csv").is_file() && d.join("metrics.csv").is_file());
    assert!(!d.join("trajectory.parquet").exists() && !d.join("metrics.parquet").exists());
}

/// Ctrl-C to a `run --format parquet`: the world closes both files (their footers written),
/// the directory reads back and draws.
#[test]
fn sigint_to_a_parquet_run_leaves_readable_files() {
    let rt = unique_dir("pq-int-rt");
    let out = unique_dir("pq-int");
    let mut child = cmd(
        &rt,
        &[
            "run",
            "-q",
            "--no-viz",
            "--out",
            out.to_str().unwrap(),
            "--steps",
            "1000000",
            "--record-every",
            "20",
            "--format",
            "parquet",
        ],
    )
    .stdout(std::process::Stdio::null())
    .stderr(std::process::Stdio::null())
    .spawn()
    .unwrap();
    // the world opens the recorder once every robot is connected: then let it tick a while
    let deadline = std::time::Instant::now() + std::time::Duration::from_secs(60);
    while !out.join("metrics.parquet").exists() {
        assert!(
            std::time::Instant::now() < deadline,
            "the run never started"
        );
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    std::thread::sleep(std::time::Duration::from_millis(1500));
    kill(child.id(), libc::SIGINT);
    let st = wait_with_watchdog(&mut child, 30);
    assert_eq!(st.code(), Some(130));
    let s = summary(&out);
    assert_eq!(
        (&s["interrupted"], &s["record_format"]),
        (&true.into(), &"parquet".into())
    );
    let t = TableReader::open(&out.join("trajectory.parquet")).unwrap();
    let m = TableReader::open(&out.join("metrics.parquet")).unwrap();
    assert!(m.rows() > 1, "{} metrics rows", m.rows());
    assert_eq!(t.rows(), 15 * m.rows());
    report(&rt, &out);
}
