//! `swarmseg batch fig-5-14`: the thesis's 150 curve simulations (Sec. 5.2.1.1, Fig. 5.14): 50
//! per curve A, B, C, each with a number of groups and of robots per group drawn from 1–10
//! (seeded), on all cores.

use crate::batch::BatchArgs;
use crate::shard;
use crate::table::{self, Layout, Record};
use rand::Rng;
use std::process::ExitCode;
use std::time::Instant;
use swarmseg_core::cluster::cluster_overlap;
use swarmseg_core::rng::scenario_rng;
use swarmseg_world::Scenario;
use swarmseg_world::scenario::ControllerFile;
use swarmseg_world::scenario::{InitialFile, ScenarioFile};
use swarmseg_world::sim::Sim;

struct Row {
    curve: &'static str,
    groups: usize,
    per_group: u32,
    seed: u64,
    segregated: bool,
    first: Option<u64>,
    settled: Option<u64>,
    collisions: u64,
    first_collision: Option<u64>,
    final_hull: f64,
    final_error: f64,
    wall: f64,
    series: Vec<f64>,
}

/// Initial positions: uniform in a square of half-side 0.25·√N m, at least 0.25 m apart
/// (rejection sampling from the seed), so that no run starts in a collision.
fn spread(n: usize, seed: u64) -> Vec<[f64; 2]> {
    let mut rng = scenario_rng(seed, 14);
    let half = 0.25 * (n as f64).sqrt();
    let mut out: Vec<[f64; 2]> = Vec::with_capacity(n);
    while out.len() < n {
        let p = [rng.random_range(-half..half), rng.random_range(-half..half)];
        if out.iter().all(|q| (q[0] - p[0]).hypot(q[1] - p[1]) >= 0.25) {
            out.push(p);
        }
    }
    out
}

pub fn run(a: &BatchArgs) -> anyhow::Result<ExitCode> {
    let steps = a.steps.unwrap_or(20_000);
    let cells = cells(a.seed, steps)?;
    let total = cells.len();
    let stem = format!("fig-5-14-seed{}", a.seed);
    let dir = crate::common::claim_table_dir(a.out.as_deref(), &stem, "batch.csv", a.force)?;
    let every = a.series_every;
    let t0 = Instant::now();
    let rows = table::par_map(
        shard::select(cells, a.shard),
        a.quiet,
        "simulations",
        |(k, (curve, sc))| (k, simulate(curve, sc, every)),
    );
    let records: Vec<(usize, Record)> = rows.iter().map(|(k, r)| (*k, record(r))).collect();
    let wall = t0.elapsed().as_secs_f64();
    if !a.write(&dir, &stem, total, &layout(every), &records, wall)? {
        return Ok(ExitCode::SUCCESS);
    }
    let rows: Vec<Row> = rows.into_iter().map(|(_, r)| r).collect();
    print_table(&rows, t0);
    table::draw("fig-5-14", &dir);
    println!("tables: {}", dir.display());
    Ok(ExitCode::SUCCESS)
}

/// The files of the table: `batch.csv` and the mean hull overlap per curve.
fn layout(every: u64) -> Layout {
    Layout {
        csv: "batch.csv".into(),
        header: "curve,groups,per_group,seed,segregated,first_segregated_tick,settled_tick,collisions,first_collision_tick,final_hull_overlap,final_error,wall_seconds".into(),
        series: vec![table::SeriesFile {
            file: "fig-5-14-series.csv".into(),
            columns: Layout::columns(CURVES.iter().map(|&c| (c.to_string(), c))),
            every,
        }],
    }
}

/// The curves of the table, in column order.
const CURVES: [&str; 3] = ["a", "b", "c"];

/// The 150 validated scenarios (50 per curve), each with its curve's label.
fn cells(seed0: u64, steps: u64) -> anyhow::Result<Vec<(&'static str, Scenario)>> {
    let base = ScenarioFile::parse(
        include_str!("../../../examples/curve-a.toml"),
        std::path::Path::new("curve-a.toml"),
    )?;
    let mut cells = Vec::new();
    use swarmseg_core::curves::CurveKind;
    for (k, (curve, kind)) in [
        ("a", CurveKind::A),
        ("b", CurveKind::B),
        ("c", CurveKind::C),
    ]
    .into_iter()
    .enumerate()
    {
        for r in 0..50u64 {
            let seed = seed0 + 1000 * k as u64 + r;
            let mut rng = scenario_rng(seed, 5);
            let groups = rng.random_range(1..=10usize);
            let per = rng.random_range(1..=10u32);
            let mut f = base.clone();
            f.name = format!("fig-5-14-{curve}-{r}");
            f.seed = seed;
            f.steps = steps;
            f.groups.sizes = vec![per; groups];
            f.initial = InitialFile::Explicit {
                positions: spread(groups * per as usize, seed),
            };
            if let ControllerFile::Curve(c) = &mut f.controller {
                c.curve = kind;
            }
            cells.push((curve, f.validate()?));
        }
    }
    Ok(cells)
}

/// Run one curve scenario to its end, keeping the hull overlap every `every` ticks.
fn simulate(curve: &'static str, sc: Scenario, every: u64) -> Row {
    let t = Instant::now();
    let (groups, per_group, seed) = (sc.group_sizes.len(), sc.group_sizes[0], sc.seed);
    let dims = sc.dims;
    let rb = sc
        .controller
        .measure()
        .robot_radius()
        .expect("fig-5-14 runs curve scenarios, which count collisions");
    let mut sim = Sim::<swarmseg_control::curve::CurveController>::new(sc);
    let mut series = Vec::new();
    // Santos et al. (2014): summed pairwise hull overlap, as in Fig. 5.14
    let overlap = |sim: &Sim<_>| {
        let q: Vec<swarmseg_core::Vec3> = sim.engine.states().iter().map(|s| s.position).collect();
        cluster_overlap(&q, sim.engine.groups(), sim.engine.alive(), dims, rb)
    };
    while !sim.engine.is_done() {
        let tick = sim.engine.tick();
        if tick % every == 0 {
            let o = overlap(&sim);
            series.push(o.hull.unwrap_or(f64::NAN));
        }
        sim.step(None).expect("no recorder, no I/O");
    }
    let o = overlap(&sim);
    let p = *sim.engine.progress();
    Row {
        curve,
        groups,
        per_group,
        seed,
        segregated: p.last.is_some_and(|(e, _)| e.segregated()),
        first: p.first_segregated_tick,
        settled: p.settled_tick,
        collisions: p.collisions,
        first_collision: p.first_collision_tick,
        final_hull: o.hull.unwrap_or(f64::NAN),
        final_error: p.last.map_or(f64::NAN, |(e, _)| e.value()),
        wall: t.elapsed().as_secs_f64(),
        series,
    }
}

/// The run as the table's files need it: its line of `batch.csv`, keyed by its curve.
fn record(r: &Row) -> Record {
    let opt = table::opt;
    Record {
        line: format!(
            "{},{},{},{},{},{},{},{},{},{},{},{:.3}",
            r.curve,
            r.groups,
            r.per_group,
            r.seed,
            r.segregated,
            opt(r.first),
            opt(r.settled),
            r.collisions,
            opt(r.first_collision),
            r.final_hull,
            r.final_error,
            r.wall
        ),
        key: r.curve.to_string(),
        series: vec![r.series.clone()],
    }
}

/// Print the console table (one line per curve), the wall time and the failures.
fn print_table(rows: &[Row], t0: Instant) {
    println!("curve  segregated  without collision  median first tick  mean final hull overlap");
    for c in CURVES {
        let sel: Vec<&Row> = rows.iter().filter(|r| r.curve == c).collect();
        let seg = sel.iter().filter(|r| r.segregated).count();
        let clean = sel
            .iter()
            .filter(|r| r.segregated && r.collisions == 0)
            .count();
        let med = table::median(sel.iter().filter_map(|r| r.first).collect());
        let hull = sel.iter().map(|r| r.final_hull).sum::<f64>() / sel.len() as f64;
        println!(
            "{c:>5}  {seg:>7}/{:<2}  {clean:>14}/{:<2}  {med:>17}  {hull:>23.5}",
            sel.len(),
            sel.len()
        );
    }
    println!(
        "{:.1} s wall on {} threads",
        t0.elapsed().as_secs_f64(),
        rayon::current_num_threads()
    );
    for r in rows.iter().filter(|r| !r.segregated || r.collisions > 0) {
        println!(
            "  curve {} {} groups × {} robots, seed {}: segregated {}, {} collision pair-ticks (first at {})",
            r.curve,
            r.groups,
            r.per_group,
            r.seed,
            r.segregated,
            r.collisions,
            table::opt(r.first_collision)
        );
    }
}
