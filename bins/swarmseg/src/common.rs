//! What `sim` and `run` share: the scenario flags, scenario loading, and the run directory.

use anyhow::Context;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use swarmseg_runtime::console;
use swarmseg_world::scenario::{RecordFormat, ScenarioFile, parse_groups};
use swarmseg_world::{Scenario, WorldError};

#[derive(clap::Args, Debug, Clone)]
pub struct RunArgs {
    /// Scenario TOML file; without it, the embedded default (radial Scenario 2, 3 groups × 5).
    pub scenario: Option<PathBuf>,
    /// Override the scenario's seed.
    #[arg(long)]
    pub seed: Option<u64>,
    /// Override the group sizes, lowest group first, e.g. 5,5,5.
    #[arg(long)]
    pub groups: Option<String>,
    /// Override the number of ticks.
    #[arg(long)]
    pub steps: Option<u64>,
    /// Run directory (default: runs/<name>-seed<seed>-<n>, never an existing one).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Overwrite --out if it already holds a run.
    #[arg(long)]
    pub force: bool,
    /// Write every K-th tick to trajectory.csv and metrics.csv (the last tick always);
    /// default: the scenario's [record] every, or about 2,000 ticks (fewer past 1,000 robots,
    /// so that trajectory.csv stays within about 2 M rows).
    #[arg(long)]
    pub record_every: Option<u64>,
    /// Format of the trajectory and metrics files: csv (trajectory.csv, metrics.csv) or
    /// parquet (trajectory.parquet, metrics.parquet instead); default: the scenario's
    /// [record] format, csv.
    #[arg(long, value_enum, value_name = "FORMAT")]
    pub format: Option<FormatArg>,
    /// No progress bar.
    #[arg(long, short)]
    pub quiet: bool,
    /// Do not draw the pictures and report.html at the end.
    #[arg(long)]
    pub no_viz: bool,
    #[command(flatten)]
    pub live: crate::live::LiveArgs,
}

/// `--format`.
#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum FormatArg {
    Csv,
    Parquet,
}

impl From<FormatArg> for RecordFormat {
    fn from(f: FormatArg) -> Self {
        match f {
            FormatArg::Csv => RecordFormat::Csv,
            FormatArg::Parquet => RecordFormat::Parquet,
        }
    }
}

/// Draw the pictures and `report.html` of a finished run directory; a failure to draw is
/// reported but does not undo the run.
pub fn render(dir: &Path, skip: bool) {
    if skip {
        return;
    }
    match swarmseg_viz::render_run(dir) {
        Ok(files) => {
            let names: Vec<String> = files
                .iter()
                .filter_map(|f| f.file_name().map(|n| n.to_string_lossy().into_owned()))
                .collect();
            console::line(format_args!("pictures: {}", names.join(", ")));
        }
        Err(e) => console::note(format_args!(
            "warning: the run is complete, but its pictures could not be drawn: {e}"
        )),
    }
}

/// Load (or take the default), apply the flags, validate.
pub fn load_scenario(a: &RunArgs) -> anyhow::Result<Scenario> {
    let mut file = match &a.scenario {
        Some(p) => ScenarioFile::load(p)?,
        None => ScenarioFile::default_scenario(),
    };
    if let Some(s) = a.seed {
        file.seed = s;
    }
    if let Some(g) = &a.groups {
        file.groups.sizes = parse_groups(g)?;
    }
    if let Some(s) = a.steps {
        file.steps = s;
    }
    if let Some(k) = a.record_every {
        if k == 0 {
            return Err(WorldError::invalid("--record-every", 0, "must be at least 1").into());
        }
        file.record.every = k;
    }
    if let Some(f) = a.format {
        file.record.format = f.into();
    }
    let scenario = file.validate().map_err(|e| match &a.scenario {
        Some(p) => e.in_file(p),
        None => e,
    })?;
    for w in scenario.warnings() {
        console::note(format_args!("warning: {w}"));
    }
    Ok(scenario)
}

/// The run directory: `--out`, or a fresh `runs/<name>-seed<seed>-<n>`.
pub fn run_dir(a: &RunArgs, scenario: &Scenario) -> anyhow::Result<PathBuf> {
    let dir = a
        .out
        .clone()
        .unwrap_or_else(|| fresh_dir(&format!("{}-seed{}", scenario.name, scenario.seed)));
    swarmseg_world::recorder::claim_run_dir(&dir, a.force)?;
    Ok(dir)
}

/// `runs/<stem>-<k>` for the smallest k that does not exist yet: a default output directory
/// never lands on an earlier run.
pub fn fresh_dir(stem: &str) -> PathBuf {
    let mut k = 1;
    loop {
        let d = Path::new("runs").join(format!("{stem}-{k}"));
        if !d.exists() {
            return d;
        }
        k += 1;
    }
}

/// The output directory of a table command (`batch`, `sweep`): `out`, or a fresh
/// `runs/<stem>-<k>`; refused if it already holds `marker` (the table's CSV) unless `force`.
pub fn claim_table_dir(
    out: Option<&Path>,
    stem: &str,
    marker: &str,
    force: bool,
) -> anyhow::Result<PathBuf> {
    let dir = out
        .map(Path::to_path_buf)
        .unwrap_or_else(|| fresh_dir(stem));
    if dir.join(marker).exists() && !force {
        return Err(WorldError::RunExists(dir).into());
    }
    std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
    Ok(dir)
}

/// Exit code 2 for bad input, 1 for everything else.
pub fn exit_code_for(e: &anyhow::Error) -> ExitCode {
    let world = e.downcast_ref::<WorldError>().or_else(|| {
        match e.downcast_ref::<swarmseg_runtime::RuntimeError>() {
            Some(swarmseg_runtime::RuntimeError::World(w)) => Some(w),
            _ => None,
        }
    });
    match world {
        Some(
            WorldError::ReadScenario { .. }
            | WorldError::ParseScenario { .. }
            | WorldError::Invalid { .. }
            | WorldError::RunExists(_),
        ) => ExitCode::from(2),
        _ if e.is::<crate::shard::MergeError>() => ExitCode::from(2),
        _ => match e.downcast_ref::<swarmseg_viz::VizError>() {
            Some(
                swarmseg_viz::VizError::Missing { .. }
                | swarmseg_viz::VizError::Csv { .. }
                | swarmseg_viz::VizError::Parquet { .. }
                | swarmseg_viz::VizError::Scenario { .. }
                | swarmseg_viz::VizError::Json { .. }
                | swarmseg_viz::VizError::Empty { .. },
            ) => ExitCode::from(2),
            _ => ExitCode::from(1),
        },
    }
}

pub fn progress_bar(steps: u64, quiet: bool) -> indicatif::ProgressBar {
    if quiet {
        return indicatif::ProgressBar::hidden();
    }
    let pb = indicatif::ProgressBar::new(steps);
    pb.set_style(
        indicatif::ProgressStyle::with_template(
            "{spinner} [{elapsed_precise}] {bar:40} {pos}/{len} ticks {per_sec} {msg}",
        )
        .expect("valid template"),
    );
    pb
}

pub fn print_summary(dir: &Path, s: &swarmseg_world::recorder::Summary) {
    let seg = match (s.segregated, s.first_segregated_tick) {
        (true, Some(t)) => format!(
            "segregated (first at tick {t}, stays from tick {})",
            s.settled_tick.unwrap_or(t)
        ),
        (false, Some(t)) => format!("NOT segregated at the end (was at tick {t})"),
        _ => "NOT segregated".into(),
    };
    // a measure that counts collisions (cluster segregation, the abstraction discs) reports
    // them; radial order its uniformity
    let shape = if matches!(
        s.segregation_metric.as_str(),
        "cross_pairs_within_range" | "disc_intersection"
    ) {
        format!("{} collision pair-ticks", s.collisions)
    } else {
        format!("uniformity {:.3}", s.final_uniformity_error)
    };
    // the radial measure also on the scale of the thesis's Figs. 5.17–5.18 (docs/results.md)
    let thesis = s
        .gross_error_thesis_scale
        .map_or(String::new(), |t| format!(" (thesis scale {t:.4})"));
    console::line(format_args!(
        "{} robots in {} groups, {} ticks, seed {}: {seg}; final {} {:.4}{thesis}, {shape}, info {:.1} %, {:.1} s ({:.0} ticks/s)",
        s.robots,
        s.groups,
        s.ticks_run,
        s.seed,
        s.segregation_metric,
        s.final_error,
        100.0 * s.mean_information_fraction,
        s.wall_seconds,
        s.ticks_per_second
    ));
    if let Some(t) = s.diverged_tick {
        console::line(format_args!(
            "DIVERGED at tick {t}: a robot's state stopped being finite (gains too high for dt? see docs/results.md)"
        ));
    }
    if let Some(f) = s.final_controller_metrics.get("mean_qp_fallbacks") {
        console::line(format_args!(
            "collision-QP fallbacks (soft or failed solves), summed over the robots: {:.0}",
            f * s.robots as f64
        ));
    }
    if let (Some(k), Some(m)) = (s.rounds_per_tick, &s.round_messages) {
        console::line(format_args!(
            "{k} communication rounds per tick: {} round messages sent, {} delivered, {} lost, {} delayed",
            m.sent, m.delivered, m.dropped_loss, m.delayed
        ));
    }
    if let Some(t) = s.disconnected_group_ticks
        && t > 0
    {
        console::line(format_args!(
            "{t} of {} ticks had a group whose communication graph was not connected (the estimators assume it is, Sec. 5.1.2.2)",
            s.ticks_run
        ));
    }
    console::line(format_args!("run directory: {}", dir.display()));
}

pub fn context_dir(dir: &Path) -> String {
    format!("writing the run directory {}", dir.display())
}

#[allow(dead_code)]
pub fn with_ctx<T>(r: Result<T, WorldError>, dir: &Path) -> anyhow::Result<T> {
    r.with_context(|| context_dir(dir))
}
