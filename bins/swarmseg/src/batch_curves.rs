//! `swarmseg batch fig-5-14`: the thesis's 150 curve simulations (Sec. 5.2.1.1, Fig. 5.14): 50
//! per curve A, B, C, each with a number of groups and of robots per group drawn from 1–10
//! (seeded), on all cores.

use crate::batch::BatchArgs;
use rand::Rng;
use rayon::prelude::*;
use std::io::Write;
use std::process::ExitCode;
use std::time::Instant;
use swarmseg_core::cluster::cluster_overlap;
use swarmseg_core::rng::scenario_rng;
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
    let base = ScenarioFile::parse(
        include_str!("../../../examples/curve-a.toml"),
        std::path::Path::new("curve-a.toml"),
    )?;
    let steps = a.steps.unwrap_or(20_000);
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
            let seed = a.seed + 1000 * k as u64 + r;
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
    let dir = crate::common::claim_table_dir(
        a.out.as_deref(),
        &format!("fig-5-14-seed{}", a.seed),
        "batch.csv",
        a.force,
    )?;
    let pb = crate::common::progress_bar(cells.len() as u64, a.quiet);
    pb.set_message("simulations");
    let every = a.series_every;
    let t0 = Instant::now();
    let rows: Vec<Row> = cells
        .into_par_iter()
        .map(|(curve, sc)| {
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
                let q: Vec<swarmseg_core::Vec3> =
                    sim.engine.states().iter().map(|s| s.position).collect();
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
            pb.inc(1);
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
        })
        .collect();
    pb.finish_and_clear();
    let opt = |v: Option<u64>| v.map_or(String::new(), |t| t.to_string());
    let mut csv = std::fs::File::create(dir.join("batch.csv"))?;
    writeln!(
        csv,
        "curve,groups,per_group,seed,segregated,first_segregated_tick,settled_tick,collisions,first_collision_tick,final_hull_overlap,final_error,wall_seconds"
    )?;
    for r in &rows {
        writeln!(
            csv,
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
        )?;
    }
    let mut series = std::fs::File::create(dir.join("fig-5-14-series.csv"))?;
    writeln!(series, "tick,a,b,c")?;
    let len = rows.iter().map(|r| r.series.len()).min().unwrap_or(0);
    for k in 0..len {
        write!(series, "{}", k as u64 * every)?;
        for c in ["a", "b", "c"] {
            let sel: Vec<f64> = rows
                .iter()
                .filter(|r| r.curve == c)
                .map(|r| r.series[k])
                .collect();
            write!(series, ",{}", sel.iter().sum::<f64>() / sel.len() as f64)?;
        }
        writeln!(series)?;
    }
    println!("curve  segregated  without collision  median first tick  mean final hull overlap");
    for c in ["a", "b", "c"] {
        let sel: Vec<&Row> = rows.iter().filter(|r| r.curve == c).collect();
        let seg = sel.iter().filter(|r| r.segregated).count();
        let clean = sel
            .iter()
            .filter(|r| r.segregated && r.collisions == 0)
            .count();
        let mut firsts: Vec<u64> = sel.iter().filter_map(|r| r.first).collect();
        firsts.sort_unstable();
        let med = firsts
            .get(firsts.len() / 2)
            .map_or("-".into(), |t| t.to_string());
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
            opt(r.first_collision)
        );
    }
    match swarmseg_viz::render_fig_5_14(&dir) {
        Ok(p) => println!("figure: {}", p.display()),
        Err(e) => {
            eprintln!("warning: the table is complete, but Fig. 5.14 could not be drawn: {e}")
        }
    }
    println!("tables: {}", dir.display());
    Ok(ExitCode::SUCCESS)
}
