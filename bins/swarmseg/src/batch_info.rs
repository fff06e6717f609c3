//! `swarmseg batch fig-5-13`: the information each robot uses, the Sec. 3.3 estimator against
//! the Sec. 3.2 abstraction controller on the same initial conditions (thesis Fig. 5.13,
//! Sec. 5.1.2.2: 29.32 %, 34.58 % and 33.95 % less for 50, 100 and 150 robots).
//!
//! Sizes of Fig. 5.12: 5, 10 and 15 groups × 10 robots, R_b = 0.5 m, communication radius
//! R = 35, 70 and 105 m, d = 0.8 R (5.1), the rest of Sec. 5.1.2 (the estimator's defaults,
//! `examples/estimator-fig-5-11.toml`). The thesis does not say how its robots start; here
//! every robot is uniform in the square of side 0.6 R centred on 0 (the proportion of
//! Fig. 5.11's 1.5 m box to its 2.5 m radius), no pair closer than 3 R_b. The Sec. 3.2 run
//! takes the same scenario file with the abstraction controller of
//! `examples/abstraction-4x5.toml` (its gains k1 = 3, k2 = 1 and collision QP; d, R_b as
//! above), so both start from the same positions. Like the thesis, a run stops at its first
//! tick without disc intersection (or at `--steps`).
//!
//! The information a robot uses at a tick, counted in robots whose state it needs:
//! * Sec. 3.2 ("the position and velocity of all robots of its own group and of all the
//!   robots of neighboring abstractions", Sec. 5.1.1.1): N_j − 1 + Σ_{g ∈ B_i} N_g; with every
//!   group of 10 robots that is 9 + 10 |B_i| (|B_i| = the kind's `n_neighbour_groups`).
//! * Sec. 3.3: the same-group robots it combines in the consensus (`consensus_neighbours`)
//!   plus one robot per neighbouring group it hears (3.52), `n_neighbour_groups`.
//!
//! A second count, in groups, is the thesis's own unit for Fig. 5.3 ("the average number of
//! groups in neighborhood B_i [...] that is, the average amount of information needed",
//! Sec. 5.1.1.1): |B_i| for Sec. 3.2, the neighbouring groups heard |B_j^k| (3.52) for
//! Sec. 3.3.
//!
//! Each run's value is the mean over its robots and ticks up to its first segregated tick;
//! the reduction of a seed is 1 − estimator / abstraction, in each unit.

use crate::batch::BatchArgs;
use crate::shard;
use crate::table::{self, Layout, Record};
use std::path::Path;
use std::process::ExitCode;
use std::time::Instant;
use swarmseg_world::Scenario;
use swarmseg_world::scenario::{ControllerFile, InitialFile, ScenarioFile};
use swarmseg_world::sim::AnySim;

/// (label, groups, communication radius in m) of Fig. 5.12 (a), (b), (c).
const SIZES: [(&str, usize, f64); 3] =
    [("5x10", 5, 35.0), ("10x10", 10, 70.0), ("15x10", 15, 105.0)];
const PER_GROUP: u32 = 10;
const ROBOT_RADIUS: f64 = 0.5;
/// The thesis's reductions (Sec. 5.1.2.2), by size.
const THESIS: [f64; 3] = [29.32, 34.58, 33.95];
const DEFAULT_RUNS: usize = 5;
/// Steps when `--steps` is not given (dt = 0.01 s); 5 × 10 segregates near tick 400.
const DEFAULT_STEPS: u64 = 3000;

#[derive(Clone, Copy, PartialEq, Eq)]
enum Kind {
    Estimator,
    Abstraction,
}

impl Kind {
    fn name(self) -> &'static str {
        match self {
            Kind::Estimator => "estimator",
            Kind::Abstraction => "abstraction",
        }
    }
}

struct Row {
    size: &'static str,
    groups: usize,
    comm_radius: f64,
    seed: u64,
    kind: Kind,
    first: Option<u64>,
    ticks: u64,
    /// Robots whose state a robot uses, per robot-tick.
    info: f64,
    /// Neighbouring groups, per robot-tick.
    info_groups: f64,
    medium_info: f64,
    disconnected: Option<u64>,
    collisions: u64,
    diverged: Option<u64>,
    wall: f64,
}

pub fn run(a: &BatchArgs) -> anyhow::Result<ExitCode> {
    let runs = a.runs.unwrap_or(DEFAULT_RUNS);
    let steps = a.steps.unwrap_or(DEFAULT_STEPS);
    let cells = cells(a.seed, runs, steps)?;
    let total = cells.len();
    let stem = format!("fig-5-13-seed{}", a.seed);
    let dir = crate::common::claim_table_dir(a.out.as_deref(), &stem, "batch.csv", a.force)?;
    let t0 = Instant::now();
    let rows = table::par_map(
        shard::select(cells, a.shard),
        a.quiet,
        "simulations",
        |(k, (size, kind, sc))| (k, simulate(size, kind, sc)),
    );
    let wall = t0.elapsed().as_secs_f64();
    let records: Vec<(usize, Record)> = rows.iter().map(|(k, r)| (*k, record(r))).collect();
    if !a.write(&dir, &stem, total, &layout(), &records, wall)? {
        return Ok(ExitCode::SUCCESS);
    }
    let rows: Vec<Row> = rows.into_iter().map(|(_, r)| r).collect();
    print_table(&rows, steps, wall);
    println!("tables: {}", dir.display());
    Ok(ExitCode::SUCCESS)
}

/// The files of the table: `batch.csv` only.
fn layout() -> Layout {
    Layout {
        csv: "batch.csv".into(),
        header: "size,groups,per_group,comm_radius,seed,controller,first_segregated_tick,ticks_run,mean_information,mean_neighbour_groups,mean_information_fraction,disconnected_group_ticks,collisions,diverged_tick,wall_seconds".into(),
        series: Vec::new(),
    }
}

/// The validated scenarios: for each size and seed, the estimator's and the abstraction's.
fn cells(
    seed0: u64,
    runs: usize,
    steps: u64,
) -> anyhow::Result<Vec<(&'static str, Kind, Scenario)>> {
    if runs == 0 {
        return Err(swarmseg_world::WorldError::invalid("--runs", 0, "must be at least 1").into());
    }
    let est = ScenarioFile::parse(
        include_str!("../../../examples/estimator-fig-5-11.toml"),
        Path::new("estimator-fig-5-11.toml"),
    )?;
    let abs = ScenarioFile::parse(
        include_str!("../../../examples/abstraction-4x5.toml"),
        Path::new("abstraction-4x5.toml"),
    )?;
    let ControllerFile::Abstraction(abs) = abs.controller else {
        anyhow::bail!("examples/abstraction-4x5.toml must use the abstraction controller");
    };
    let mut cells = Vec::new();
    for (k, &(label, groups, radius)) in SIZES.iter().enumerate() {
        for r in 0..runs as u64 {
            let mut f = est.clone();
            let ControllerFile::Estimator(e) = &mut f.controller else {
                anyhow::bail!("examples/estimator-fig-5-11.toml must use the estimator");
            };
            e.robot_radius = ROBOT_RADIUS;
            e.d = None; // 0.8 R (5.1)
            f.name = format!("fig-5-13-{label}-{r}");
            f.seed = seed0 + 1000 * k as u64 + r;
            f.steps = steps;
            f.comm_radius = radius;
            f.groups.sizes = vec![PER_GROUP; groups];
            f.initial = InitialFile::Uniform {
                min: [-0.3 * radius; 2],
                max: [0.3 * radius; 2],
                min_separation: Some(3.0 * ROBOT_RADIUS),
            };
            let mut g = f.clone();
            let mut c = abs.clone();
            c.d = 0.8 * radius;
            c.robot_radius = ROBOT_RADIUS;
            c.delta = None; // 2 R_b
            g.controller = ControllerFile::Abstraction(c);
            cells.push((label, Kind::Estimator, f.validate()?));
            cells.push((label, Kind::Abstraction, g.validate()?));
        }
    }
    Ok(cells)
}

/// Run one scenario until its first segregated tick or its end, summing the information.
fn simulate(size: &'static str, kind: Kind, sc: Scenario) -> Row {
    let t = Instant::now();
    let (groups, comm_radius, seed) = (sc.group_sizes.len(), sc.comm_radius, sc.seed);
    let mut sim = AnySim::new(sc);
    let (mut info, mut groups_sum, mut medium, mut ticks) = (0.0, 0.0, 0.0, 0u64);
    let mut first = None;
    while !sim.is_done() {
        let Ok(m) = sim.step(None) else { break };
        ticks += 1;
        medium += m.information_fraction;
        // n_neighbour_groups: column 3 of the estimator, column 0 of the abstraction
        let nbr_groups = match kind {
            Kind::Estimator => m.extra[3],
            Kind::Abstraction => m.extra[0],
        };
        groups_sum += nbr_groups;
        info += match kind {
            // consensus_neighbours (column 2) + one robot per neighbouring group
            Kind::Estimator => m.extra[2] + nbr_groups,
            // N_j − 1 + 10 |B_i|, every group of PER_GROUP robots
            Kind::Abstraction => f64::from(PER_GROUP - 1) + f64::from(PER_GROUP) * nbr_groups,
        };
        if m.segregation.segregated() {
            first = Some(m.tick);
            break;
        }
    }
    let p = sim.progress();
    let n = ticks.max(1) as f64;
    Row {
        size,
        groups,
        comm_radius,
        seed,
        kind,
        first,
        ticks,
        info: info / n,
        info_groups: groups_sum / n,
        medium_info: medium / n,
        disconnected: p.disconnected_group_ticks,
        collisions: p.collisions,
        diverged: p.diverged_tick,
        wall: t.elapsed().as_secs_f64(),
    }
}

/// The run as the table's file needs it: its line of `batch.csv`.
fn record(r: &Row) -> Record {
    let opt = table::opt;
    Record {
        line: format!(
            "{},{},{},{},{},{},{},{},{},{},{},{},{},{},{:.3}",
            r.size,
            r.groups,
            PER_GROUP,
            r.comm_radius,
            r.seed,
            r.kind.name(),
            opt(r.first),
            r.ticks,
            r.info,
            r.info_groups,
            r.medium_info,
            opt(r.disconnected),
            r.collisions,
            opt(r.diverged),
            r.wall
        ),
        key: r.size.to_string(),
        series: Vec::new(),
    }
}

/// The per-seed reductions 1 − estimator/abstraction (%) of `size` in the measure `of`, over
/// the seeds where both runs segregated.
fn reductions(rows: &[Row], size: &str, of: impl Fn(&Row) -> f64) -> Vec<f64> {
    let find = |kind: Kind, seed: u64| {
        rows.iter()
            .find(|r| r.size == size && r.kind == kind && r.seed == seed)
    };
    rows.iter()
        .filter(|r| r.size == size && r.kind == Kind::Estimator)
        .filter_map(|e| {
            let a = find(Kind::Abstraction, e.seed)?;
            (e.first.is_some() && a.first.is_some()).then(|| 100.0 * (1.0 - of(e) / of(a)))
        })
        .collect()
}

/// Print the console table (one line per size) and the unusual runs.
fn print_table(rows: &[Row], steps: u64, wall: f64) {
    println!(
        "size    robots  R_com  segregated est/abs  median tick est/abs  robots used est/abs  reduction %   groups est/abs  reduction %  (thesis %)"
    );
    for (k, &(label, groups, radius)) in SIZES.iter().enumerate() {
        let sel = |kind: Kind| -> Vec<&Row> {
            rows.iter()
                .filter(|r| r.size == label && r.kind == kind)
                .collect()
        };
        let (e, a) = (sel(Kind::Estimator), sel(Kind::Abstraction));
        let seg = |v: &[&Row]| v.iter().filter(|r| r.first.is_some()).count();
        let med = |v: &[&Row]| table::median(v.iter().filter_map(|r| r.first).collect());
        let mean = |v: &[&Row], of: fn(&Row) -> f64| {
            v.iter().map(|r| of(r)).sum::<f64>() / v.len().max(1) as f64
        };
        let (rm, rsd) = mean_sd(&reductions(rows, label, |r| r.info));
        let red_g = reductions(rows, label, |r| r.info_groups);
        let (gm, gsd) = mean_sd(&red_g);
        println!(
            "{label:<6}  {:>6}  {radius:>5}  {:>9}/{}  {:>12}/{:<6}  {:>9.2}/{:<9.2}  {:>5.1} ± {:<4.1}  {:>6.2}/{:<6.2}  {:>5.1} ± {:<4.1}  ({:.2}, {} seeds)",
            groups * PER_GROUP as usize,
            format!("{}/{}", seg(&e), e.len()),
            seg(&a),
            med(&e),
            med(&a),
            mean(&e, |r| r.info),
            mean(&a, |r| r.info),
            rm,
            rsd,
            mean(&e, |r| r.info_groups),
            mean(&a, |r| r.info_groups),
            gm,
            gsd,
            THESIS[k],
            red_g.len()
        );
    }
    println!(
        "{} simulations ({steps} steps at most, each stops at its first segregated tick); {wall:.1} s wall on {} threads",
        rows.len(),
        rayon::current_num_threads()
    );
    for r in rows
        .iter()
        .filter(|r| r.first.is_none() || r.diverged.is_some() || r.disconnected.unwrap_or(0) > 0)
    {
        println!(
            "  {} {} seed {}: {}{}{}",
            r.size,
            r.kind.name(),
            r.seed,
            r.first
                .map_or(format!("not segregated in {} ticks", r.ticks), |t| format!(
                    "segregated at tick {t}"
                )),
            r.disconnected
                .map_or(String::new(), |d| format!(", {d} disconnected ticks")),
            r.diverged
                .map_or(String::new(), |t| format!(", diverged at tick {t}"))
        );
    }
}

/// Mean and sample standard deviation (NaN for an empty slice; 0 spread for one value).
fn mean_sd(v: &[f64]) -> (f64, f64) {
    if v.is_empty() {
        return (f64::NAN, f64::NAN);
    }
    let n = v.len() as f64;
    let m = v.iter().sum::<f64>() / n;
    let var = if v.len() > 1 {
        v.iter().map(|x| (x - m) * (x - m)).sum::<f64>() / (n - 1.0)
    } else {
        0.0
    };
    (m, var.sqrt())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_two_runs_of_a_seed_start_from_the_same_positions() {
        let cells = cells(7, 1, 10).unwrap();
        assert_eq!(cells.len(), 2 * SIZES.len());
        for pair in cells.chunks(2) {
            let (e, a) = (&pair[0].2, &pair[1].2);
            assert_eq!(e.controller.name(), "estimator");
            assert_eq!(a.controller.name(), "abstraction");
            assert_eq!(e.seed, a.seed);
            assert_eq!(e.initial, a.initial);
            assert_eq!(e.comm_radius, a.comm_radius);
            assert_eq!(e.dt, a.dt);
        }
    }

    #[test]
    fn mean_and_spread() {
        let (m, sd) = mean_sd(&[1.0, 2.0, 3.0]);
        assert_eq!(m, 2.0);
        assert!((sd - 1.0).abs() < 1e-12);
        assert!(mean_sd(&[]).0.is_nan());
    }
}
