//! `swarmseg sweep SCENARIO --loss … --delay … --runs N [--set key=v1,v2]`: the same scenario
//! over a grid of fault settings (or of any scenario key), in-process on all cores.

use crate::shard::{self, Shard};
use crate::table::{Layout, Record};
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use swarmseg_world::scenario::ScenarioFile;
use swarmseg_world::sim::AnySim;
use swarmseg_world::{Scenario, WorldError};

#[derive(clap::Args, Debug)]
pub struct SweepArgs {
    /// Scenario TOML file (default: the embedded default).
    pub scenario: Option<PathBuf>,
    /// Bernoulli loss probabilities on every channel, e.g. 0,0.1,0.3,0.5.
    #[arg(long, value_delimiter = ',')]
    pub loss: Vec<f64>,
    /// Fixed extra delays in ticks, e.g. 0,2,5,10.
    #[arg(long, value_delimiter = ',')]
    pub delay: Vec<u32>,
    /// Any scenario key over a list of values: --set faults.duplicate=0,0.1 (repeatable).
    #[arg(long = "set")]
    pub set: Vec<String>,
    /// Runs per cell; run r uses seed + r.
    #[arg(long, default_value_t = 10)]
    pub runs: u64,
    #[arg(long)]
    pub steps: Option<u64>,
    #[arg(long)]
    pub seed: Option<u64>,
    #[arg(long)]
    pub out: Option<PathBuf>,
    #[arg(long)]
    pub force: bool,
    /// Run only shard I of N: the runs whose index k (from 0, in sweep.csv's order) has
    /// k mod N = I − 1; join the N shard directories with `swarmseg merge` (docs/cluster.md).
    #[arg(long, value_name = "I/N", value_parser = Shard::parse)]
    pub shard: Option<Shard>,
    #[arg(long, short)]
    pub quiet: bool,
}

/// One axis of the grid: a dotted key and its values (as TOML values).
struct Axis {
    key: String,
    values: Vec<toml::Value>,
}

fn parse_value(s: &str) -> toml::Value {
    let s = s.trim();
    if let Ok(i) = s.parse::<i64>() {
        return toml::Value::Integer(i);
    }
    if let Ok(f) = s.parse::<f64>() {
        return toml::Value::Float(f);
    }
    if let Ok(b) = s.parse::<bool>() {
        return toml::Value::Boolean(b);
    }
    toml::Value::String(s.to_string())
}

fn set_key(root: &mut toml::Value, key: &str, v: toml::Value) -> Result<(), WorldError> {
    let mut cur = root;
    let parts: Vec<&str> = key.split('.').collect();
    for (k, p) in parts.iter().enumerate() {
        let table = cur.as_table_mut().ok_or_else(|| {
            WorldError::invalid(
                format!("--set {key}"),
                p,
                "names a key inside a value that is not a table",
            )
        })?;
        if k + 1 == parts.len() {
            table.insert(p.to_string(), v);
            return Ok(());
        }
        cur = table
            .entry(p.to_string())
            .or_insert_with(|| toml::Value::Table(toml::map::Map::new()));
    }
    Ok(())
}

/// The outcome of one run of one cell.
struct Out {
    cell: usize,
    run: u64,
    seed: u64,
    segregated: bool,
    first: Option<u64>,
    settled: Option<u64>,
    final_error: f64,
    dropped: u64,
    delivered: u64,
    /// The communication rounds' messages lost (loss, partition, overflow), for kinds with
    /// rounds (the estimators).
    round_dropped: Option<u64>,
    /// Ticks with a disconnected group graph, for kinds that assume it connected.
    disconnected: Option<u64>,
    /// Mean over ticks of the kind's `mean_mu_error` column (the estimators: ‖μ̂ − μ‖), over
    /// the ticks where it is finite.
    mu_error: Option<f64>,
}

pub fn run(a: SweepArgs) -> anyhow::Result<ExitCode> {
    let (text, path) = read_scenario(&a)?;
    let base_file = ScenarioFile::parse(&text, &path)?; // syntax and types, with line and column
    let mut base: toml::Value =
        toml::Value::try_from(&base_file).expect("a scenario is a TOML value");
    if let Some(s) = a.steps {
        set_key(&mut base, "steps", toml::Value::Integer(s as i64))?;
    }
    let seed0 = a.seed.unwrap_or(base_file.seed);
    if a.runs == 0 {
        return Err(WorldError::invalid("--runs", 0, "must be at least 1").into());
    }
    let axes = axes(&a)?;
    let cells = grid(&axes);
    let jobs = jobs(&base, &axes, &cells, a.runs, seed0, &path)?;
    let total = jobs.len();
    let stem = format!("sweep-{}", base_file.name);
    let dir = crate::common::claim_table_dir(a.out.as_deref(), &stem, "sweep.csv", a.force)?;
    let t0 = std::time::Instant::now();
    let outs = crate::table::par_map(
        shard::select(jobs, a.shard),
        a.quiet,
        "runs",
        |(k, (cell, run, sc))| (k, simulate(cell, run, sc)),
    );
    let keys: Vec<&str> = axes.iter().map(|a| a.key.as_str()).collect();
    let layout = Layout {
        csv: "sweep.csv".into(),
        header: header(&keys),
        series: Vec::new(),
    };
    let records: Vec<(usize, Record)> = outs.iter().map(|(k, o)| (*k, record(&cells, o))).collect();
    if let Some(s) = a.shard {
        let table = shard::Table {
            table: "sweep".into(),
            stem,
            args: shard_args(&a, &base_file.name, &base, seed0),
            runs: total,
            layout,
        };
        shard::write(&dir, s, &table, &records, t0.elapsed().as_secs_f64())?;
        return Ok(ExitCode::SUCCESS);
    }
    let recs: Vec<Record> = records.into_iter().map(|(_, r)| r).collect();
    crate::table::write_table(&dir, &layout, &recs)?;
    let outs: Vec<Out> = outs.into_iter().map(|(_, o)| o).collect();
    print_table(&keys, &cells, &outs);
    println!("table: {}", dir.join("sweep.csv").display());
    crate::table::draw("sweep", &dir);
    Ok(ExitCode::SUCCESS)
}

/// What identifies this sweep for `merge`: the scenario (its name and a hash of its content
/// with `--steps` applied, not its path: shards may run on machines with other paths), then
/// every flag that changes a result.
fn shard_args(
    a: &SweepArgs,
    name: &str,
    base: &toml::Value,
    seed0: u64,
) -> std::collections::BTreeMap<String, String> {
    let scenario = toml::to_string(base).unwrap_or_else(|_| format!("{base:?}"));
    [
        (
            "scenario",
            format!("{name} (content {})", shard::fingerprint(&scenario)),
        ),
        ("--loss", format!("{:?}", a.loss)),
        ("--delay", format!("{:?}", a.delay)),
        ("--set", format!("{:?}", a.set)),
        ("--runs", a.runs.to_string()),
        ("--seed", seed0.to_string()),
        (
            "--steps",
            a.steps.map_or("(scenario's)".into(), |s| s.to_string()),
        ),
    ]
    .into_iter()
    .map(|(k, v)| (k.to_string(), v))
    .collect()
}

/// The scenario's text and path (the embedded default without one).
fn read_scenario(a: &SweepArgs) -> Result<(String, PathBuf), WorldError> {
    Ok(match &a.scenario {
        Some(p) => (
            std::fs::read_to_string(p).map_err(|e| WorldError::ReadScenario {
                path: p.clone(),
                source: e,
            })?,
            p.clone(),
        ),
        None => (
            swarmseg_world::scenario::DEFAULT_SCENARIO.to_string(),
            PathBuf::from("<embedded default>"),
        ),
    })
}

/// The axes of the grid: `--loss`, `--delay`, then each `--set`, in that order.
fn axes(a: &SweepArgs) -> Result<Vec<Axis>, WorldError> {
    let mut axes = Vec::new();
    if !a.loss.is_empty() {
        axes.push(Axis {
            key: "loss".into(),
            values: a.loss.iter().map(|&p| toml::Value::Float(p)).collect(),
        });
    }
    if !a.delay.is_empty() {
        axes.push(Axis {
            key: "delay".into(),
            values: a
                .delay
                .iter()
                .map(|&d| toml::Value::Integer(i64::from(d)))
                .collect(),
        });
    }
    for s in &a.set {
        let (k, vs) = s
            .split_once('=')
            .ok_or_else(|| WorldError::invalid("--set", s, "must look like key=v1,v2"))?;
        axes.push(Axis {
            key: k.trim().to_string(),
            values: vs.split(',').map(parse_value).collect(),
        });
    }
    Ok(axes)
}

/// The grid: every combination of the axes' values.
fn grid(axes: &[Axis]) -> Vec<Vec<toml::Value>> {
    let mut cells: Vec<Vec<toml::Value>> = vec![vec![]];
    for ax in axes {
        cells = cells
            .into_iter()
            .flat_map(|c| {
                ax.values
                    .iter()
                    .map(move |v| [c.clone(), vec![v.clone()]].concat())
            })
            .collect();
    }
    cells
}

/// Set one axis's value in the scenario document (`loss` and `delay` as fault models).
fn apply_axis(doc: &mut toml::Value, key: &str, v: &toml::Value) -> Result<(), WorldError> {
    match key {
        "loss" => {
            let p = v.as_float().unwrap_or(0.0);
            if p > 0.0 {
                let mut t = toml::map::Map::new();
                t.insert("model".into(), "bernoulli".into());
                t.insert("p".into(), toml::Value::Float(p));
                set_key(doc, "faults.loss", toml::Value::Table(t))?;
            }
        }
        "delay" => {
            let d = v.as_integer().unwrap_or(0);
            if d > 0 {
                let mut t = toml::map::Map::new();
                t.insert("model".into(), "fixed".into());
                t.insert("ticks".into(), toml::Value::Integer(d));
                set_key(doc, "faults.delay", toml::Value::Table(t))?;
            }
        }
        k => set_key(doc, k, v.clone())?,
    }
    Ok(())
}

/// The validated scenario of every (cell, run): run r uses seed0 + r.
fn jobs(
    base: &toml::Value,
    axes: &[Axis],
    cells: &[Vec<toml::Value>],
    runs: u64,
    seed0: u64,
    path: &Path,
) -> Result<Vec<(usize, u64, Scenario)>, WorldError> {
    let mut jobs = Vec::new();
    for (ci, cell) in cells.iter().enumerate() {
        let mut doc = base.clone();
        for (ax, v) in axes.iter().zip(cell) {
            apply_axis(&mut doc, &ax.key, v)?;
        }
        for r in 0..runs {
            let mut f: ScenarioFile = doc.clone().try_into().map_err(|e: toml::de::Error| {
                WorldError::invalid(
                    "--set",
                    format!("{cell:?}"),
                    format!("does not make a valid scenario: {e}"),
                )
            })?;
            f.seed = seed0 + r;
            let sc = f.validate().map_err(|e| e.in_file(path))?;
            jobs.push((ci, r, sc));
        }
    }
    Ok(jobs)
}

/// Run one scenario to its end.
fn simulate(cell: usize, run: u64, sc: Scenario) -> Out {
    let seed = sc.seed;
    let mu_column = sc
        .controller
        .info()
        .metric_columns
        .iter()
        .position(|c| *c == "mu_error");
    let mut sim = AnySim::new(sc);
    let (mut mu_sum, mut mu_ticks) = (0.0, 0u64);
    while !sim.is_done() {
        let m = sim.step(None).expect("no recorder, no I/O");
        if let Some(k) = mu_column
            && m.extra[k].is_finite()
        {
            mu_sum += m.extra[k];
            mu_ticks += 1;
        }
    }
    let p = sim.progress();
    let t = sim.traffic();
    let s = sim.summary("sweep", 0.0, false);
    Out {
        cell,
        run,
        seed,
        segregated: p.last.is_some_and(|(e, _)| e.segregated()),
        first: p.first_segregated_tick,
        settled: p.settled_tick,
        final_error: p.last.map_or(f64::NAN, |(e, _)| e.value()),
        dropped: t.dropped_loss + t.dropped_partition + t.dropped_overflow,
        delivered: t.delivered,
        round_dropped: s
            .round_messages
            .map(|r| r.dropped_loss + r.dropped_partition + r.dropped_overflow),
        disconnected: p.disconnected_group_ticks,
        mu_error: (mu_ticks > 0).then(|| mu_sum / mu_ticks as f64),
    }
}

/// The header of `sweep.csv`: the axes' keys, then one run's outcome.
fn header(keys: &[&str]) -> String {
    format!(
        "{}{}run,seed,segregated,first_segregated_tick,settled_tick,final_error,messages_dropped,messages_delivered,round_messages_dropped,disconnected_group_ticks,mean_mu_error",
        keys.join(","),
        if keys.is_empty() { "" } else { "," }
    )
}

/// One run's line of `sweep.csv`: its cell's axis values, then its outcome.
fn record(cells: &[Vec<toml::Value>], o: &Out) -> Record {
    let opt = crate::table::opt;
    let vals: Vec<String> = cells[o.cell].iter().map(|v| v.to_string()).collect();
    Record {
        line: format!(
            "{}{}{},{},{},{},{},{},{},{},{},{},{}",
            vals.join(","),
            if vals.is_empty() { "" } else { "," },
            o.run,
            o.seed,
            o.segregated,
            opt(o.first),
            opt(o.settled),
            o.final_error,
            o.dropped,
            o.delivered,
            opt(o.round_dropped),
            opt(o.disconnected),
            o.mu_error.map_or(String::new(), |e| e.to_string())
        ),
        key: String::new(),
        series: Vec::new(),
    }
}

/// Print the console table: one line per cell.
fn print_table(keys: &[&str], cells: &[Vec<toml::Value>], outs: &[Out]) {
    println!(
        "{:<32} {:>10} {:>22} {:>17} {:>12}",
        keys.join(" "),
        "segregated",
        "median first seg. tick",
        "mean final error",
        "dropped/run"
    );
    for (ci, cell) in cells.iter().enumerate() {
        let sel: Vec<&Out> = outs.iter().filter(|o| o.cell == ci).collect();
        let seg = sel.iter().filter(|o| o.segregated).count();
        let med = crate::table::median(sel.iter().filter_map(|o| o.first).collect());
        let err = sel.iter().map(|o| o.final_error).sum::<f64>() / sel.len() as f64;
        let dropped = sel.iter().map(|o| o.dropped).sum::<u64>() / sel.len() as u64;
        let label: Vec<String> = cell.iter().map(|v| v.to_string()).collect();
        println!(
            "{:<32} {:>7}/{:<2} {:>22} {:>17.4} {:>12}",
            label.join(" "),
            seg,
            sel.len(),
            med,
            err,
            dropped
        );
    }
}
