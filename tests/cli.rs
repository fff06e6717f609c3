//! Bad input gets a clear error, exit code 2, and loses nothing.

mod common;
use common::*;

fn sim(args: &[&str]) -> (i32, String, String) {
    let rt = unique_dir("rt-cli");
    let (st, out, err) = run_ok(cmd(&rt, args), 60);
    (st.code().unwrap_or(-1), out, err)
}

#[test]
fn malformed_scenario_names_file_line_and_column_and_writes_nothing() {
    let dir = unique_dir("cli-bad");
    let f = dir.join("bad.toml");
    std::fs::write(&f, "name = \"x\"\ncomm_radius = [1,\n").unwrap();
    let out = dir.join("out");
    let (code, _, err) = sim(&["sim", f.to_str().unwrap(), "--out", out.to_str().unwrap()]);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("bad.toml") && err.contains("line"), "{err}");
    assert!(
        !out.exists(),
        "a failed parse must not create the run directory"
    );
    let (code, _, err) = sim(&["sim", dir.join("missing.toml").to_str().unwrap()]);
    assert_eq!(code, 2);
    assert!(err.contains("missing.toml"), "{err}");
}

#[test]
fn constraint_violations_name_field_value_and_constraint() {
    let dir = unique_dir("cli-d");
    let text = swarmseg_world::scenario::DEFAULT_SCENARIO.replace("d = 2.4", "d = 2.6");
    let f = dir.join("d.toml");
    std::fs::write(&f, text).unwrap();
    let (code, _, err) = sim(&[
        "sim",
        f.to_str().unwrap(),
        "--out",
        dir.join("o").to_str().unwrap(),
    ]);
    assert_eq!(code, 2);
    assert!(
        err.contains("controller.d = 2.6") && err.contains("4.36"),
        "{err}"
    );
    assert!(!dir.join("o").exists());
    let (code, _, err) = sim(&["sim", "--groups", "5,0,5"]);
    assert_eq!(code, 2);
    assert!(err.contains("--groups[1] = 0"), "{err}");
    let (code, _, err) = sim(&["run", "--groups", "3,x"]);
    assert_eq!(code, 2);
    assert!(err.contains("--groups[1]"), "{err}");
    let (code, _, err) = sim(&["sim", "--steps", "0"]);
    assert_eq!(code, 2);
    assert!(err.contains("steps = 0"), "{err}");
}

#[test]
fn an_existing_run_is_never_overwritten_without_force() {
    let dir = unique_dir("cli-out");
    let out = dir.join("run");
    let (code, _, err) = sim(&["sim", "-q", "--steps", "50", "--out", out.to_str().unwrap()]);
    assert_eq!(code, 0, "{err}");
    let before = std::fs::read(out.join("trajectory.csv")).unwrap();
    let (code, _, err) = sim(&[
        "sim",
        "-q",
        "--steps",
        "60",
        "--seed",
        "9",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert_eq!(code, 2);
    assert!(
        err.contains("already holds a run") && err.contains("--force"),
        "{err}"
    );
    assert_eq!(std::fs::read(out.join("trajectory.csv")).unwrap(), before);
    let (code, _, _) = sim(&["run", "-q", "--steps", "60", "--out", out.to_str().unwrap()]);
    assert_eq!(code, 2);
    assert_eq!(std::fs::read(out.join("trajectory.csv")).unwrap(), before);
    let (code, _, _) = sim(&[
        "sim",
        "-q",
        "--steps",
        "60",
        "--seed",
        "9",
        "--out",
        out.to_str().unwrap(),
        "--force",
    ]);
    assert_eq!(code, 0);
    assert_ne!(std::fs::read(out.join("trajectory.csv")).unwrap(), before);
}

#[test]
fn sim_writes_the_run_directory_the_blueprint_names() {
    let dir = unique_dir("cli-dir");
    let out = dir.join("run");
    let (code, stdout, err) = sim(&[
        "sim",
        "-q",
        "--steps",
        "1050",
        "--record-every",
        "100",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert_eq!(code, 0, "{err}");
    assert!(stdout.contains("segregated"), "{stdout}");
    let traj = std::fs::read_to_string(out.join("trajectory.csv")).unwrap();
    let mut lines = traj.lines();
    assert_eq!(
        lines.next().unwrap(),
        "tick,time,robot,group,x,y,z,vx,vy,vz,radius"
    );
    let ticks: std::collections::BTreeSet<u64> = lines
        .map(|l| l.split(',').next().unwrap().parse().unwrap())
        .collect();
    // every 100th tick, and the last tick (1049) always
    let mut want: Vec<u64> = (0..=10).map(|k| k * 100).collect();
    want.push(1049);
    assert_eq!(ticks.into_iter().collect::<Vec<_>>(), want);
    let s = summary(&out);
    for key in [
        "segregated",
        "first_segregated_tick",
        "final_error",
        "robots",
        "groups",
        "seed",
        "steps",
        "wall_seconds",
    ] {
        assert!(s.get(key).is_some(), "summary.json lacks {key}");
    }
    assert_eq!(s["robots"], 15);
    // the resolved scenario reproduces the run
    let again = dir.join("again");
    let (code, _, _) = sim(&[
        "sim",
        out.join("scenario.toml").to_str().unwrap(),
        "-q",
        "--out",
        again.to_str().unwrap(),
    ]);
    assert_eq!(code, 0);
    assert_eq!(
        std::fs::read(again.join("trajectory.csv")).unwrap(),
        traj.as_bytes()
    );
}

#[test]
fn batch_fig_5_1_writes_one_row_per_run_and_the_overlap_series() {
    let dir = unique_dir("cli-fig51");
    let out = dir.join("t");
    let (code, stdout, err) = sim(&[
        "batch",
        "fig-5-1",
        "-q",
        "--runs",
        "1",
        "--steps",
        "6",
        "--series-every",
        "2",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert_eq!(code, 0, "{err}");
    assert!(stdout.contains("3d-20x7"), "{stdout}");
    let csv = std::fs::read_to_string(out.join("batch.csv")).unwrap();
    let mut lines = csv.lines();
    assert_eq!(
        lines.next().unwrap(),
        "size,dims,groups,per_group,seed,box_side,initial_min_distance,segregated,\
         first_segregated_tick,settled_tick,collisions,first_collision_tick,min_distance,\
         qp_fallbacks_sum,qp_fallbacks_max,mean_n_neighbour_groups,final_disc_intersection,\
         diverged_tick,wall_seconds"
    );
    let rows: Vec<&str> = lines.collect();
    assert_eq!(rows.len(), 5, "one run for each of the five sizes: {csv}");
    // 2D starts are redrawn at least 3 R_b = 0.06 apart
    for r in rows.iter().filter(|r| r.starts_with("2d-")) {
        let init: f64 = r.split(',').nth(6).unwrap().parse().unwrap();
        assert!(init >= 0.06, "{r}");
    }
    let series = std::fs::read_to_string(out.join("fig-5-1-series.csv")).unwrap();
    let mut s = series.lines();
    assert_eq!(
        s.next().unwrap(),
        "tick,2d-4x5,2d-8x5,2d-12x5,3d-5x5,3d-20x7"
    );
    assert_eq!(s.count(), 3, "ticks 0, 2, 4: {series}");
    assert!(out.join("fig-5-1-overlap.png").is_file(), "{stdout}");
    let (code, _, err) = sim(&[
        "batch",
        "fig-5-1",
        "--runs",
        "0",
        "--out",
        dir.join("z").to_str().unwrap(),
    ]);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("--runs"), "{err}");
}

#[test]
fn batch_fig_5_18_takes_the_initial_spread_and_the_memory_rule() {
    let dir = unique_dir("cli-fig518");
    let out = dir.join("t");
    let (code, stdout, err) = sim(&[
        "batch",
        "fig-5-18",
        "-q",
        "--steps",
        "3",
        "--series-every",
        "1",
        "--initial-std",
        "2.5",
        "--memory-rule",
        "author-script",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert_eq!(code, 0, "{err}");
    assert!(stdout.contains("/90 segregated"), "{stdout}");
    let csv = std::fs::read_to_string(out.join("batch.csv")).unwrap();
    let mut lines = csv.lines();
    assert_eq!(
        lines.next().unwrap(),
        "groups,per_group,seed,segregated,first_segregated_tick,settled_tick,final_error,\
         final_error_thesis_scale,information_fraction,information_until_segregated,wall_seconds"
    );
    assert_eq!(lines.count(), 90, "{csv}");
    let (code, _, err) = sim(&[
        "batch",
        "fig-5-18",
        "--initial-std=-1",
        "--out",
        dir.join("z").to_str().unwrap(),
    ]);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("initial.std") && err.contains("-1"), "{err}");
    assert!(!dir.join("z").exists(), "nothing written for bad input");
}

/// `--live` on a port already taken, or with something that is not a port, is bad input:
/// exit 2, naming the flag, the value and why, before any tick runs.
#[test]
fn live_on_a_taken_port_or_a_bad_port_is_refused_with_the_flag() {
    let taken = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let port = taken.local_addr().unwrap().port().to_string();
    let out = std::path::PathBuf::from(env!("CARGO_TARGET_TMPDIR"))
        .join(format!("cli-live-taken-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&out);
    let (code, _, err) = sim(&[
        "sim",
        "--steps",
        "10",
        "-q",
        "--no-viz",
        "--force",
        "--out",
        out.to_str().unwrap(),
        "--live",
        &port,
    ]);
    assert_eq!(code, 2, "{err}");
    assert!(
        err.contains("--live") && err.contains(&port) && err.contains("cannot listen"),
        "{err}"
    );
    assert!(
        !out.join("summary.json").exists(),
        "the run went on without its live view"
    );
    let (code, _, err) = sim(&["sim", "--steps", "10", "--live", "http"]);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("--live takes a port number"), "{err}");
    drop(taken);
}

/// `swarmseg ARGS… --out DIR` must succeed; returns its stdout.
fn must(args: &[&str], out: &std::path::Path) -> String {
    let mut all: Vec<&str> = args.to_vec();
    all.extend(["--out", out.to_str().unwrap()]);
    let (code, stdout, err) = sim(&all);
    assert_eq!(code, 0, "swarmseg {all:?}: {err}");
    stdout
}

/// The files of `dir` by name, with their bytes.
fn files(dir: &std::path::Path) -> std::collections::BTreeMap<String, Vec<u8>> {
    std::fs::read_dir(dir)
        .unwrap()
        .map(|e| {
            let e = e.unwrap();
            (
                e.file_name().to_string_lossy().into_owned(),
                std::fs::read(e.path()).unwrap(),
            )
        })
        .collect()
}

/// `text` (a CSV) without its last column, which must be named `col`.
fn without_last_column(text: &str, col: &str) -> String {
    let header = text.lines().next().unwrap();
    assert!(header.ends_with(&format!(",{col}")), "{header}");
    text.lines()
        .map(|l| l.rsplit_once(',').unwrap().0)
        .collect::<Vec<_>>()
        .join("\n")
}

/// Runs `args` unsharded, then as shards 1/3, 2/3, 3/3 (given to merge out of order), and
/// checks that merge writes the same files with the same bytes, but for `batch.csv`'s
/// wall-clock column `wall_seconds` (each run's own measurement), compared without it.
fn assert_merged_shards_equal_the_unsharded_run(tag: &str, args: &[&str], csv: &str) {
    let dir = unique_dir(tag);
    // the same directory name: the sweep heatmap's title is its directory's name
    let (full, merged) = (dir.join("full/t"), dir.join("merged/t"));
    must(args, &full);
    let shard_dirs: Vec<std::path::PathBuf> =
        (1..=3).map(|i| dir.join(format!("shard{i}"))).collect();
    for (i, d) in shard_dirs.iter().enumerate() {
        let s = format!("{}/3", i + 1);
        let mut a = args.to_vec();
        a.extend(["--shard", &s]);
        let stdout = must(&a, d);
        assert!(stdout.contains(&format!("shard {s}")), "{stdout}");
        assert!(d.join("shard.json").is_file());
    }
    let order = [&shard_dirs[2], &shard_dirs[0], &shard_dirs[1]];
    let mut m: Vec<&str> = vec!["merge"];
    m.extend(order.iter().map(|d| d.to_str().unwrap()));
    must(&m, &merged);
    let (want, got) = (files(&full), files(&merged));
    assert_eq!(
        want.keys().collect::<Vec<_>>(),
        got.keys().collect::<Vec<_>>(),
        "the merged directory holds other files than the unsharded one"
    );
    assert!(want.keys().any(|k| k.ends_with(".png")), "{want:?}");
    for (name, bytes) in &want {
        if name == csv && csv == "batch.csv" {
            let (w, g) = (
                String::from_utf8(bytes.clone()).unwrap(),
                String::from_utf8(got[name].clone()).unwrap(),
            );
            assert_eq!(
                without_last_column(&w, "wall_seconds"),
                without_last_column(&g, "wall_seconds"),
                "{name} differs beyond wall_seconds"
            );
        } else {
            assert!(bytes == &got[name], "{name} differs after merge");
        }
    }
}

#[test]
fn batch_shards_merged_equal_the_unsharded_tables_but_for_wall_seconds() {
    assert_merged_shards_equal_the_unsharded_run(
        "cli-shard51",
        &[
            "batch",
            "fig-5-1",
            "-q",
            "--runs",
            "2",
            "--steps",
            "6",
            "--series-every",
            "2",
        ],
        "batch.csv",
    );
    // two series files and two figures
    assert_merged_shards_equal_the_unsharded_run(
        "cli-shard518",
        &[
            "batch",
            "fig-5-18",
            "-q",
            "--steps",
            "4",
            "--series-every",
            "1",
        ],
        "batch.csv",
    );
}

#[test]
fn sweep_shards_merged_equal_the_unsharded_sweep_byte_for_byte() {
    assert_merged_shards_equal_the_unsharded_run(
        "cli-shardsweep",
        &[
            "sweep", "-q", "--loss", "0,0.3", "--delay", "0,2", "--runs", "2", "--steps", "150",
        ],
        "sweep.csv",
    );
}

#[test]
fn merge_refuses_missing_duplicate_and_mismatched_shards_and_an_existing_out() {
    let dir = unique_dir("cli-merge");
    let sweep = |shard: &str, seed: &str, out: &str| {
        must(
            &[
                "sweep", "-q", "--loss", "0,0.5", "--runs", "2", "--steps", "60", "--seed", seed,
                "--shard", shard,
            ],
            &dir.join(out),
        )
    };
    sweep("1/3", "1", "a1");
    sweep("2/3", "1", "a2");
    sweep("3/3", "1", "a3");
    sweep("3/3", "2", "b3");
    let p = |s: &str| dir.join(s).to_str().unwrap().to_string();
    let merge = |dirs: &[&str], out: &str, extra: &[&str]| {
        let mut a: Vec<String> = vec!["merge".into()];
        a.extend(dirs.iter().map(|d| p(d)));
        a.extend(["--out".into(), p(out)]);
        a.extend(extra.iter().map(|s| s.to_string()));
        let a: Vec<&str> = a.iter().map(String::as_str).collect();
        sim(&a)
    };
    let (code, _, err) = merge(&["a1", "a3"], "m", &[]);
    assert_eq!(code, 2, "{err}");
    assert!(
        err.contains("shard 2/3") && err.contains("missing"),
        "{err}"
    );
    let (code, _, err) = merge(&["a1", "a2", "b3"], "m", &[]);
    assert_eq!(code, 2, "{err}");
    assert!(
        err.contains("--seed is 1 vs 2") && err.contains("b3"),
        "{err}"
    );
    let (code, _, err) = merge(&["a1", "a2", "a2", "a3"], "m", &[]);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("shard 2/3 is given twice"), "{err}");
    let (code, _, err) = merge(&["a1", "a2", "a3", "a1"], "m", &[]);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("given twice"), "{err}");
    // a batch shard never joins a sweep's
    must(
        &[
            "batch", "fig-5-1", "-q", "--runs", "1", "--steps", "2", "--shard", "2/3",
        ],
        &dir.join("c2"),
    );
    let (code, _, err) = merge(&["a1", "c2", "a3"], "m", &[]);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("the table is sweep vs fig-5-1"), "{err}");
    assert!(!dir.join("m").exists(), "a refused merge writes nothing");
    // a directory that is no shard
    let (code, _, err) = merge(&["a1", "a2", "nothing"], "m", &[]);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("not a shard directory"), "{err}");
    // an existing table is kept without --force
    let (code, _, err) = merge(&["a1", "a2", "a3"], "m", &[]);
    assert_eq!(code, 0, "{err}");
    std::fs::write(dir.join("m/sweep.csv"), "mine").unwrap();
    let (code, _, err) = merge(&["a1", "a2", "a3"], "m", &[]);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("--force"), "{err}");
    assert_eq!(
        std::fs::read_to_string(dir.join("m/sweep.csv")).unwrap(),
        "mine"
    );
    let (code, _, err) = merge(&["a1", "a2", "a3"], "m", &["--force"]);
    assert_eq!(code, 0, "{err}");
    assert_ne!(
        std::fs::read_to_string(dir.join("m/sweep.csv")).unwrap(),
        "mine"
    );
    let (code, _, err) = merge(&["a1", "a2", "a3"], "a2", &["--force"]);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("one of the shard directories"), "{err}");
}

#[test]
fn a_bad_shard_names_the_flag_the_value_and_the_constraint() {
    for (value, why) in [
        ("0/3", "I must be in 1..=N"),
        ("4/3", "I must be in 1..=N"),
        ("1/0", "N must be at least 1"),
        ("2", "I/N"),
    ] {
        for cmd in ["batch", "sweep"] {
            let mut a = vec![cmd];
            if cmd == "batch" {
                a.push("fig-5-1");
            }
            a.extend(["--shard", value, "--steps", "2"]);
            let (code, _, err) = sim(&a);
            assert_ne!(code, 0, "{a:?}");
            assert!(
                err.contains("--shard") && err.contains(value) && err.contains(why),
                "{a:?}: {err}"
            );
        }
    }
}

#[test]
fn a_complete_table_forced_over_a_shard_is_no_shard_any_more() {
    let dir = unique_dir("cli-shardforce");
    let out = dir.join("t");
    let args = ["batch", "fig-5-1", "-q", "--runs", "1", "--steps", "2"];
    let mut sharded = args.to_vec();
    sharded.extend(["--shard", "1/2"]);
    must(&sharded, &out);
    assert!(out.join("shard.json").is_file());
    let mut forced = args.to_vec();
    forced.push("--force");
    must(&forced, &out);
    assert!(
        !out.join("shard.json").exists(),
        "a stale shard.json stayed"
    );
    assert_eq!(
        std::fs::read_to_string(out.join("batch.csv"))
            .unwrap()
            .lines()
            .count(),
        6
    );
}
