//! `swarmseg batch fig-5-1`: the abstraction controller (Sec. 3.2) over the group counts of
//! thesis Figs. 5.1–5.3 (Sec. 5.1.1): 4×5, 8×5, 12×5 robots in 2D and 5×5, 20×7 in 3D, ten
//! seeds each (`--runs`), on all cores.
//!
//! Base scenarios: `examples/abstraction-4x5.toml` (2D) and `examples/abstraction-3d-5x5.toml`
//! (3D), with the groups changed. The initial box grows with the number of robots N so that the
//! density stays that of the base example: side L = 2·(N / N_base)^(1/dims), N_base = 20 (2D)
//! or 25 (3D), centred on the origin (in 3D z is drawn over the y range). The scenario's own
//! uniform draw with `[initial] min_separation = 3 R_b`: no pair starts in contact, where the
//! collision constraints (3.36)–(3.37) could not act before the first tick.

use crate::batch::BatchArgs;
use crate::shard;
use crate::table::{self, Layout, Record};
use std::process::ExitCode;
use std::time::Instant;
use swarmseg_control::abstraction::AbstractionController;
use swarmseg_world::Scenario;
use swarmseg_world::scenario::{ControllerFile, InitialFile, ScenarioFile};
use swarmseg_world::sim::Sim;

/// The sizes of the table: (label, dims, groups, robots per group).
const SIZES: [(&str, u8, usize, u32); 5] = [
    ("2d-4x5", 2, 4, 5),
    ("2d-8x5", 2, 8, 5),
    ("2d-12x5", 2, 12, 5),
    ("3d-5x5", 3, 5, 5),
    ("3d-20x7", 3, 20, 7),
];

/// Seeds per size when `--runs` is not given.
const DEFAULT_RUNS: usize = 10;
/// Steps when `--steps` is not given (dt = 0.02 s: 24 s). The 4×5 and 3D 5×5 runs reach zero
/// overlap at ticks ≈ 600–750; the larger sizes need more, but the whole batch is kept near
/// three minutes on two shared cores (2000 steps took 5 min).
const DEFAULT_STEPS: u64 = 1200;
/// A robot this far from the origin (m; the initial boxes are < 4 m wide) ends its run as
/// diverged.
const BLOWN_UP: f64 = 1e4;

struct Row {
    size: &'static str,
    dims: u8,
    groups: usize,
    per_group: u32,
    seed: u64,
    box_side: f64,
    initial_min: f64,
    segregated: bool,
    first: Option<u64>,
    settled: Option<u64>,
    collisions: u64,
    first_collision: Option<u64>,
    min_distance: f64,
    fallbacks_sum: u64,
    fallbacks_max: u64,
    mean_nbrs: f64,
    final_overlap: f64,
    diverged: Option<u64>,
    wall: f64,
    series: Vec<f64>,
}

/// Side of the initial box (square or cube, centred on 0) for `n` robots in `dims`
/// dimensions: the density of the base example (20 robots in 2 × 2; 25 in 2 × 2 × 2).
fn box_side(n: usize, dims: u8) -> f64 {
    let base = if dims == 3 { 25.0 } else { 20.0 };
    2.0 * (n as f64 / base).powf(1.0 / f64::from(dims))
}

/// The least distance between two live robots of `sim`.
fn min_distance<K: swarmseg_control::ControllerKind>(sim: &Sim<K>) -> f64 {
    let q: Vec<swarmseg_core::Vec3> = sim.engine.states().iter().map(|s| s.position).collect();
    swarmseg_core::metrics::min_distance(&q, sim.engine.alive())
}

pub fn run(a: &BatchArgs) -> anyhow::Result<ExitCode> {
    let runs = a.runs.unwrap_or(DEFAULT_RUNS);
    let steps = a.steps.unwrap_or(DEFAULT_STEPS);
    let cells = cells(a.seed, runs, steps)?;
    let total = cells.len();
    let stem = format!("fig-5-1-seed{}", a.seed);
    let dir = crate::common::claim_table_dir(a.out.as_deref(), &stem, "batch.csv", a.force)?;
    let every = a.series_every;
    let t0 = Instant::now();
    let rows = table::par_map(
        shard::select(cells, a.shard),
        a.quiet,
        "simulations",
        |(k, (size, box_side, sc))| (k, simulate(size, box_side, sc, steps, every)),
    );
    let wall = t0.elapsed().as_secs_f64();
    let records: Vec<(usize, Record)> = rows.iter().map(|(k, r)| (*k, record(r))).collect();
    if !a.write(&dir, &stem, total, &layout(every), &records, wall)? {
        return Ok(ExitCode::SUCCESS);
    }
    let rows: Vec<Row> = rows.into_iter().map(|(_, r)| r).collect();
    print_table(&rows, steps, wall);
    table::draw("fig-5-1", &dir);
    println!("tables: {}", dir.display());
    Ok(ExitCode::SUCCESS)
}

/// The files of the table: `batch.csv` and the mean disc (2D, m²) or ball (3D, m³)
/// intersection per kept tick, per size.
fn layout(every: u64) -> Layout {
    Layout {
        csv: "batch.csv".into(),
        header: "size,dims,groups,per_group,seed,box_side,initial_min_distance,segregated,first_segregated_tick,settled_tick,collisions,first_collision_tick,min_distance,qp_fallbacks_sum,qp_fallbacks_max,mean_n_neighbour_groups,final_disc_intersection,diverged_tick,wall_seconds".into(),
        series: vec![table::SeriesFile {
            file: "fig-5-1-series.csv".into(),
            columns: Layout::columns(SIZES.iter().map(|&(label, ..)| (label.to_string(), label))),
            every,
        }],
    }
}

/// The validated scenarios: `runs` seeds of each size, each with its size's label and box side.
fn cells(
    seed0: u64,
    runs: usize,
    steps: u64,
) -> anyhow::Result<Vec<(&'static str, f64, Scenario)>> {
    let base2 = ScenarioFile::parse(
        include_str!("../../../examples/abstraction-4x5.toml"),
        std::path::Path::new("abstraction-4x5.toml"),
    )?;
    let base3 = ScenarioFile::parse(
        include_str!("../../../examples/abstraction-3d-5x5.toml"),
        std::path::Path::new("abstraction-3d-5x5.toml"),
    )?;
    if runs == 0 {
        return Err(swarmseg_world::WorldError::invalid("--runs", 0, "must be at least 1").into());
    }
    let mut cells = Vec::new();
    for (k, &(label, dims, groups, per)) in SIZES.iter().enumerate() {
        for r in 0..runs as u64 {
            let seed = seed0 + 1000 * k as u64 + r;
            let mut f = if dims == 3 {
                base3.clone()
            } else {
                base2.clone()
            };
            let ControllerFile::Abstraction(c) = &f.controller else {
                anyhow::bail!("the fig-5-1 base scenarios must use the abstraction controller");
            };
            assert_eq!(c.dims, dims, "base example of {label}");
            let rb = c.robot_radius;
            f.name = format!("fig-5-1-{label}-{r}");
            f.seed = seed;
            f.steps = steps;
            f.groups.sizes = vec![per; groups];
            let n = groups * per as usize;
            let side = box_side(n, dims);
            f.initial = InitialFile::Uniform {
                min: [-0.5 * side; 2],
                max: [0.5 * side; 2],
                min_separation: Some(3.0 * rb),
            };
            cells.push((label, side, f.validate()?));
        }
    }
    Ok(cells)
}

/// Run one scenario to its end (or until it blows up), keeping the overlap every `every` ticks.
fn simulate(size: &'static str, box_side: f64, sc: Scenario, steps: u64, every: u64) -> Row {
    let t = Instant::now();
    let (groups, per_group, seed, dims) =
        (sc.group_sizes.len(), sc.group_sizes[0], sc.seed, sc.dims);
    let mut sim = Sim::<AbstractionController>::new(sc);
    let initial_min = min_distance(&sim);
    let mut dmin = initial_min;
    let mut series = Vec::with_capacity((steps / every + 1) as usize);
    let (mut nbr_sum, mut ticks) = (0.0, 0u64);
    let mut blown_up = None;
    while !sim.engine.is_done() {
        let m = sim.step(None).expect("no recorder, no I/O");
        // |B_i|: `mean_n_neighbour_groups`, the first metric column of the kind
        nbr_sum += m.extra[0];
        ticks += 1;
        if m.tick % every == 0 {
            series.push(m.segregation.value());
        }
        dmin = dmin.min(min_distance(&sim));
        // a run whose accelerations blew up (finite but huge positions) would overflow
        // the engine's spatial grid at the next tick: stop it and call it diverged
        if sim
            .engine
            .states()
            .iter()
            .any(|s| !(s.position.norm() < BLOWN_UP))
        {
            blown_up.get_or_insert(m.tick);
            break;
        }
    }
    let p = *sim.engine.progress();
    let fb: Vec<u64> = sim
        .brains
        .iter()
        .map(|b| b.controller.stats().fallbacks())
        .collect();
    Row {
        size,
        dims,
        groups,
        per_group,
        seed,
        box_side,
        initial_min,
        segregated: p.last.is_some_and(|(e, _)| e.segregated()),
        first: p.first_segregated_tick,
        settled: p.settled_tick,
        collisions: p.collisions,
        first_collision: p.first_collision_tick,
        min_distance: dmin,
        fallbacks_sum: fb.iter().sum(),
        fallbacks_max: fb.iter().copied().max().unwrap_or(0),
        mean_nbrs: nbr_sum / ticks.max(1) as f64,
        final_overlap: p.last.map_or(f64::NAN, |(e, _)| e.value()),
        diverged: p.diverged_tick.or(blown_up),
        wall: t.elapsed().as_secs_f64(),
        series,
    }
}

/// The run as the table's files need it: its line of `batch.csv`, keyed by its size.
fn record(r: &Row) -> Record {
    let opt = table::opt;
    Record {
        line: format!(
            "{},{},{},{},{},{:.4},{},{},{},{},{},{},{},{},{},{},{},{},{:.3}",
            r.size,
            r.dims,
            r.groups,
            r.per_group,
            r.seed,
            r.box_side,
            r.initial_min,
            r.segregated,
            opt(r.first),
            opt(r.settled),
            r.collisions,
            opt(r.first_collision),
            r.min_distance,
            r.fallbacks_sum,
            r.fallbacks_max,
            r.mean_nbrs,
            r.final_overlap,
            opt(r.diverged),
            r.wall
        ),
        key: r.size.to_string(),
        series: vec![r.series.clone()],
    }
}

/// Print the console table (one line per size), the total and the unusual runs.
fn print_table(rows: &[Row], steps: u64, wall: f64) {
    println!(
        "size      robots  segregated  median first tick  with collision  min distance  init min  fallbacks (sum/max)  mean |B_i|  mean wall s"
    );
    for (label, ..) in SIZES {
        print_size_line(label, rows);
    }
    let total = rows.iter().filter(|r| r.segregated).count();
    println!(
        "{total}/{} segregated at the last tick ({steps} steps); {wall:.1} s wall on {} threads",
        rows.len(),
        rayon::current_num_threads()
    );
    for r in rows
        .iter()
        .filter(|r| !r.segregated || r.collisions > 0 || r.diverged.is_some())
    {
        println!(
            "  {} seed {}: segregated {}, final intersection {:.3e}, {} collision pair-ticks{}, min distance {:.4}{}",
            r.size,
            r.seed,
            r.segregated,
            r.final_overlap,
            r.collisions,
            r.first_collision
                .map_or(String::new(), |t| format!(" (first at tick {t})")),
            r.min_distance,
            r.diverged
                .map_or(String::new(), |t| format!(", diverged at tick {t}"))
        );
    }
}

/// Print the console table's line of one size.
fn print_size_line(label: &str, rows: &[Row]) {
    let sel: Vec<&Row> = rows.iter().filter(|r| r.size == label).collect();
    let n = sel.len();
    let robots = sel[0].groups * sel[0].per_group as usize;
    let seg = sel.iter().filter(|r| r.segregated).count();
    let med = table::median(sel.iter().filter_map(|r| r.first).collect());
    let hit = sel.iter().filter(|r| r.collisions > 0).count();
    let dmin = sel
        .iter()
        .map(|r| r.min_distance)
        .fold(f64::INFINITY, f64::min);
    let imin = sel
        .iter()
        .map(|r| r.initial_min)
        .fold(f64::INFINITY, f64::min);
    let fsum: u64 = sel.iter().map(|r| r.fallbacks_sum).sum();
    let fmax = sel.iter().map(|r| r.fallbacks_max).max().unwrap_or(0);
    let nbrs = sel.iter().map(|r| r.mean_nbrs).sum::<f64>() / n as f64;
    let w = sel.iter().map(|r| r.wall).sum::<f64>() / n as f64;
    println!(
        "{label:<8}  {robots:>6}  {seg:>7}/{n:<2}  {med:>17}  {hit:>11}/{n:<2}  {dmin:>12.4}  {imin:>8.4}  {:>19}  {nbrs:>10.2}  {w:>11.1}",
        format!("{fsum}/{fmax}")
    );
}
