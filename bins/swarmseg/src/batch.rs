//! `swarmseg batch fig-5-18`: the thesis's 90-simulation table of radial Scenario 2
//! (Sec. 5.2.2.1, Fig. 5.18): 2–10 groups × 1–10 robots per group, 50,000 steps, dt 0.02, on
//! all cores. `fig-5-14` (curves) is in `batch_curves.rs`, `fig-5-1` (abstraction) in
//! `batch_abstraction.rs`.

use crate::shard::{self, Shard};
use crate::table::{self, Layout, Record};
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;
use swarmseg_control::radial::MemoryRule;
use swarmseg_world::Scenario;
use swarmseg_world::scenario::{ControllerFile, InitialFile, ScenarioFile};
use swarmseg_world::sim::AnySim;

#[derive(clap::Args, Debug)]
pub struct BatchArgs {
    /// Which table: fig-5-18 (radial, 90 runs), fig-5-14 (curves, 150 runs), fig-5-1
    /// (abstraction, 4×5, 8×5, 12×5 in 2D and 5×5, 20×7 in 3D, `--runs` seeds each) or
    /// fig-5-13 (information: estimator against abstraction, 5, 10, 15 × 10, `--runs` seeds).
    pub table: String,
    /// Output directory (default: runs/<table>-seed<seed>-<n>).
    #[arg(long)]
    pub out: Option<PathBuf>,
    #[arg(long)]
    pub force: bool,
    /// Base seed; simulation (M groups, n per group) uses seed + 100·M + n.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Override the steps of each run (fig-5-18: the thesis's 50,000; fig-5-14: 20,000;
    /// fig-5-1: 1,200; fig-5-13: at most 3,000, each run stops when it segregates).
    #[arg(long)]
    pub steps: Option<u64>,
    /// fig-5-1 and fig-5-13 only: seeds per size (default 10 and 5).
    #[arg(long)]
    pub runs: Option<usize>,
    /// Keep one value of the error series every K ticks in the series CSV.
    #[arg(long, default_value_t = 50)]
    pub series_every: u64,
    /// fig-5-18 only: the literal consensus of (4.34), without advancing the neighbours'
    /// virtual points by one tick (`predict_neighbours = false`, docs/controllers.md).
    #[arg(long)]
    pub no_predict: bool,
    /// fig-5-18 only: the standard deviation (m) of the normal initial distribution, per
    /// coordinate (default: examples/radial-s2.toml's 5 m; the thesis gives none).
    #[arg(long, value_name = "METRES")]
    pub initial_std: Option<f64>,
    /// fig-5-18 only: `listing` (default) or `author-script`, the reading of Alg. 4.2's memory
    /// lines (docs/controllers.md, "The memory rule").
    #[arg(long, value_enum, default_value_t = MemoryRuleArg::Listing)]
    pub memory_rule: MemoryRuleArg,
    /// Run only shard I of N: the runs whose index k (from 0, in the CSV's order) has
    /// k mod N = I − 1; join the N shard directories with `swarmseg merge` (docs/cluster.md).
    #[arg(long, value_name = "I/N", value_parser = Shard::parse)]
    pub shard: Option<Shard>,
    #[arg(long, short)]
    pub quiet: bool,
}

impl BatchArgs {
    /// What identifies this batch for `merge`: the table, its default directory's stem, every
    /// flag that changes a result, its number of runs and its files.
    pub fn shard_table(&self, stem: &str, runs: usize, layout: &Layout) -> shard::Table {
        let opt = |v: Option<String>| v.unwrap_or_else(|| "(default)".into());
        let args = [
            ("--seed", self.seed.to_string()),
            ("--steps", opt(self.steps.map(|s| s.to_string()))),
            ("--runs", opt(self.runs.map(|s| s.to_string()))),
            ("--series-every", self.series_every.to_string()),
            ("--no-predict", self.no_predict.to_string()),
            (
                "--initial-std",
                opt(self.initial_std.map(|s| format!("{s:?}"))),
            ),
            ("--memory-rule", format!("{:?}", self.memory_rule)),
        ];
        shard::Table {
            table: self.table.clone(),
            stem: stem.into(),
            args: args.into_iter().map(|(k, v)| (k.to_string(), v)).collect(),
            runs,
            layout: layout.clone(),
        }
    }

    /// Write the table's files into `dir`, or, with `--shard`, this shard's part and
    /// `shard.json`. Returns whether the table is complete (and can be printed and drawn).
    pub fn write(
        &self,
        dir: &std::path::Path,
        stem: &str,
        runs: usize,
        layout: &Layout,
        rows: &[(usize, Record)],
        wall: f64,
    ) -> anyhow::Result<bool> {
        if let Some(s) = self.shard {
            shard::write(dir, s, &self.shard_table(stem, runs, layout), rows, wall)?;
            return Ok(false);
        }
        let recs: Vec<Record> = rows.iter().map(|(_, r)| r.clone()).collect();
        table::write_table(dir, layout, &recs)?;
        Ok(true)
    }
}

#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum MemoryRuleArg {
    Listing,
    AuthorScript,
}

struct Row {
    groups: u32,
    per_group: u32,
    seed: u64,
    segregated: bool,
    first: Option<u64>,
    settled: Option<u64>,
    final_error: f64,
    /// The Groß error on the author's scale (ordered pairs over N²).
    final_thesis: f64,
    info: f64,
    /// The mean information fraction over the ticks up to the first segregated one.
    info_until: Option<f64>,
    wall: f64,
    series: Vec<f64>,
    series_thesis: Vec<f64>,
}

pub fn run(a: BatchArgs) -> anyhow::Result<ExitCode> {
    if a.series_every == 0 {
        return Err(
            swarmseg_world::WorldError::invalid("--series-every", 0, "must be at least 1").into(),
        );
    }
    if a.table == "fig-5-14" {
        return crate::batch_curves::run(&a);
    }
    if a.table == "fig-5-1" {
        return crate::batch_abstraction::run(&a);
    }
    if a.table == "fig-5-13" {
        return crate::batch_info::run(&a);
    }
    if a.table != "fig-5-18" {
        return Err(swarmseg_world::WorldError::invalid(
            "TABLE",
            &a.table,
            "must be fig-5-18, fig-5-14, fig-5-1 or fig-5-13",
        )
        .into());
    }
    let steps = a.steps.unwrap_or(50_000);
    let rule = match a.memory_rule {
        MemoryRuleArg::Listing => MemoryRule::Listing,
        MemoryRuleArg::AuthorScript => MemoryRule::AuthorScript,
    };
    let cells = cells(a.seed, steps, a.no_predict, a.initial_std, rule)?;
    let total = cells.len();
    let stem = format!("fig-5-18-seed{}", a.seed);
    let dir = crate::common::claim_table_dir(a.out.as_deref(), &stem, "batch.csv", a.force)?;
    let t0 = Instant::now();
    let every = a.series_every;
    let rows = table::par_map(
        shard::select(cells, a.shard),
        a.quiet,
        "simulations",
        |(k, sc)| (k, simulate(sc, steps, every)),
    );
    let wall = t0.elapsed().as_secs_f64();
    let records: Vec<(usize, Record)> = rows.iter().map(|(k, r)| (*k, record(r))).collect();
    if !a.write(&dir, &stem, total, &layout(every), &records, wall)? {
        return Ok(ExitCode::SUCCESS);
    }
    let rows: Vec<Row> = rows.into_iter().map(|(_, r)| r).collect();
    print_table(&rows, wall);
    table::draw("fig-5-18", &dir);
    println!("tables: {}", dir.display());
    Ok(ExitCode::SUCCESS)
}

/// The files of the table: `batch.csv` and Fig. 5.18's mean error per iteration for each
/// group count (mean over the 10 group sizes), on our scale and on the author's (to lay
/// beside the thesis's figure).
fn layout(every: u64) -> Layout {
    let columns = Layout::columns((2..=10u32).map(|m| (format!("m{m}"), m)));
    let series = |file: &str| table::SeriesFile {
        file: file.into(),
        columns: columns.clone(),
        every,
    };
    Layout {
        csv: "batch.csv".into(),
        header: "groups,per_group,seed,segregated,first_segregated_tick,settled_tick,final_error,final_error_thesis_scale,information_fraction,information_until_segregated,wall_seconds".into(),
        series: vec![
            series("fig-5-18-series.csv"),
            series("fig-5-18-series-thesis-scale.csv"),
        ],
    }
}

/// The 90 validated scenarios: radial Scenario 2 with 2–10 groups × 1–10 robots per group.
fn cells(
    seed: u64,
    steps: u64,
    no_predict: bool,
    initial_std: Option<f64>,
    memory_rule: MemoryRule,
) -> anyhow::Result<Vec<Scenario>> {
    let base = ScenarioFile::parse(
        include_str!("../../../examples/radial-s2.toml"),
        std::path::Path::new("radial-s2.toml"),
    )?;
    let mut cells = Vec::new();
    for m in 2..=10u32 {
        for n in 1..=10u32 {
            let mut f = base.clone();
            f.name = format!("fig-5-18-m{m}-n{n}");
            f.groups.sizes = vec![n; m as usize];
            f.steps = steps;
            f.seed = seed + 100 * u64::from(m) + u64::from(n);
            if let ControllerFile::Radial(r) = &mut f.controller {
                r.predict_neighbours &= !no_predict;
                r.memory_rule = memory_rule;
            }
            if let (Some(s), InitialFile::Normal { std, .. }) = (initial_std, &mut f.initial) {
                *std = s; // validated with the scenario: a bad value names `initial.std`
            }
            cells.push(f.validate()?);
        }
    }
    Ok(cells)
}

/// Run one scenario to its end, keeping the error every `every` ticks.
fn simulate(sc: Scenario, steps: u64, every: u64) -> Row {
    let t = Instant::now();
    let groups = sc.group_sizes.len() as u32;
    let per_group = sc.group_sizes[0];
    let seed = sc.seed;
    let mut sim = AnySim::new(sc);
    let mut series = Vec::with_capacity((steps / every + 1) as usize);
    let mut series_thesis = Vec::with_capacity((steps / every + 1) as usize);
    let thesis = |e: &swarmseg_world::engine::SegregationError| {
        e.gross_thesis_scale()
            .expect("fig-5-18 runs the radial measure")
    };
    while !sim.is_done() {
        let m = sim.step(None).expect("no recorder, no I/O error");
        if m.tick % every == 0 {
            series.push(m.segregation.value());
            series_thesis.push(thesis(&m.segregation));
        }
    }
    let p = sim.progress();
    Row {
        groups,
        per_group,
        seed,
        segregated: p.last.is_some_and(|(e, _)| e.segregated()),
        first: p.first_segregated_tick,
        settled: p.settled_tick,
        final_error: p.last.map_or(f64::NAN, |(e, _)| e.value()),
        final_thesis: p.last.map_or(f64::NAN, |(e, _)| thesis(&e)),
        info: p.information_sum / p.ticks_run.max(1) as f64,
        info_until: p.mean_information_until_segregated(),
        wall: t.elapsed().as_secs_f64(),
        series,
        series_thesis,
    }
}

/// The run as the table's files need it: its line of `batch.csv`, keyed by its group count.
fn record(r: &Row) -> Record {
    let opt = table::opt;
    Record {
        line: format!(
            "{},{},{},{},{},{},{},{},{},{},{:.3}",
            r.groups,
            r.per_group,
            r.seed,
            r.segregated,
            opt(r.first),
            opt(r.settled),
            r.final_error,
            r.final_thesis,
            r.info,
            r.info_until.map_or(String::new(), |v| v.to_string()),
            r.wall
        ),
        key: r.groups.to_string(),
        series: vec![r.series.clone(), r.series_thesis.clone()],
    }
}

/// Print the console table (one line per group count), the total and the failures.
fn print_table(rows: &[Row], wall: f64) {
    println!(
        "groups  segregated  median first tick  max settled tick  mean final error  (thesis scale)  mean info %"
    );
    for m in 2..=10 {
        let sel: Vec<&Row> = rows.iter().filter(|r| r.groups == m).collect();
        let seg = sel.iter().filter(|r| r.segregated).count();
        let med = table::median(sel.iter().filter_map(|r| r.first).collect());
        let settled = sel
            .iter()
            .filter_map(|r| r.settled)
            .max()
            .map_or("-".into(), |t| t.to_string());
        let err = sel.iter().map(|r| r.final_error).sum::<f64>() / sel.len() as f64;
        let thesis = sel.iter().map(|r| r.final_thesis).sum::<f64>() / sel.len() as f64;
        let info = 100.0 * sel.iter().map(|r| r.info).sum::<f64>() / sel.len() as f64;
        println!(
            "{m:>6}  {seg:>7}/{:<2}  {med:>17}  {settled:>16}  {err:>16.4}  {thesis:>14.4}  {info:>11.1}",
            sel.len()
        );
    }
    let total = rows.iter().filter(|r| r.segregated).count();
    println!(
        "{total}/{} segregated at the last tick; {:.1} s wall on {} threads",
        rows.len(),
        wall,
        rayon::current_num_threads()
    );
    for r in rows.iter().filter(|r| !r.segregated) {
        println!(
            "  not segregated: {} groups × {} robots, seed {}, final error {:.4} (thesis scale {:.4})",
            r.groups, r.per_group, r.seed, r.final_error, r.final_thesis
        );
    }
}
