//! `swarmseg`: the command line. Parses arguments once into validated types and calls the
//! libraries; `anyhow` lives here only. Exit codes: 0 success, 1 runtime failure, 2 bad input
//! (a scenario or argument that breaks a constraint, or an `--out` that already holds a run),
//! 130 interrupted.

mod batch;
mod batch_abstraction;
mod batch_curves;
mod batch_info;
mod common;
mod hosts;
mod live;
mod run;
mod shard;
mod sim;
mod sweep;
mod table;
mod watch;

use clap::{Parser, Subcommand};
use std::process::ExitCode;
use swarmseg_runtime::console;

#[derive(Parser, Debug)]
#[command(
    name = "swarmseg",
    version,
    about = "Segregating robot swarms: the controllers of Ferreira Filho & Pimenta's thesis in a multi-process runtime"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Run one scenario in this process (fast, bit-identical to a lockstep `run`).
    Sim(sim::SimCmd),
    /// Spawn the world and one OS process per robot, talking over iceoryx2 shared memory.
    Run(Box<run::RunCmd>),
    /// Run a table of the thesis's experiments on all cores.
    Batch(batch::BatchArgs),
    /// Run one scenario over a grid of fault settings (or of any key) on all cores.
    Sweep(sweep::SweepArgs),
    /// Join the shards of a `batch … --shard I/N` or `sweep … --shard I/N` into the files of
    /// the unsharded run (docs/cluster.md).
    Merge(shard::MergeArgs),
    /// Draw the pictures and report.html of run directories again (or the figure of a
    /// `batch fig-5-18`, `fig-5-14` or `fig-5-1` directory, or the heatmap of a `sweep`
    /// directory).
    Report {
        /// Run directories (or batch directories).
        #[arg(required = true)]
        dirs: Vec<std::path::PathBuf>,
    },
    /// Remove the shared memory of dead runs (never of a live one).
    Clean,
    /// Serve the live view of a running `swarmseg run` (started with or without --live).
    Watch(watch::WatchArgs),
    /// Serve this machine's robots to runs on other machines (`swarmseg run --hosts`): runs
    /// `swarmseg-host daemon` with these flags (see `swarmseg-host daemon --help`,
    /// docs/multihost.md).
    #[command(disable_help_flag = true)]
    Host {
        #[arg(trailing_var_arg = true, allow_hyphen_values = true)]
        args: Vec<String>,
    },
}

fn main() -> ExitCode {
    // behave like a Unix tool when piped into `head`: die quietly on a closed pipe
    // SAFETY: resetting a signal disposition at start-up, before any thread exists.
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
    swarmseg_runtime::cli::init();
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Sim(a) => sim::run(a),
        Command::Run(a) => run::run(*a),
        Command::Batch(a) => batch::run(a),
        Command::Sweep(a) => sweep::run(a),
        Command::Merge(a) => shard::run(a),
        Command::Report { dirs } => report(&dirs),
        Command::Clean => clean(),
        Command::Watch(a) => watch::run(a),
        Command::Host { args } => host(&args),
    };
    match result {
        Ok(code) => code,
        Err(e) => {
            console::error(None, format_args!("{e:#}"));
            common::exit_code_for(&e)
        }
    }
}

fn clean() -> anyhow::Result<ExitCode> {
    let r = swarmseg_ipc::registry::clean()?;
    console::line(format_args!(
        "removed {} dead run(s) ({} files); left {} live run(s) alone",
        r.dead_runs.len(),
        r.files_removed,
        r.live_runs.len()
    ));
    for id in &r.dead_runs {
        console::line(format_args!("  cleaned {id}"));
    }
    Ok(ExitCode::SUCCESS)
}

fn report(dirs: &[std::path::PathBuf]) -> anyhow::Result<ExitCode> {
    for d in dirs {
        let files = if d.join("fig-5-18-series.csv").exists() {
            vec![swarmseg_viz::render_fig_5_18(d)?]
        } else if d.join("fig-5-14-series.csv").exists() {
            vec![swarmseg_viz::render_fig_5_14(d)?]
        } else if d.join("fig-5-1-series.csv").exists() {
            vec![swarmseg_viz::render_fig_5_1(d)?]
        } else if d.join("sweep.csv").exists() {
            vec![swarmseg_viz::render_sweep(d)?]
        } else {
            swarmseg_viz::render_run(d)?
        };
        for f in files {
            console::line(format_args!("{}", f.display()));
        }
    }
    Ok(ExitCode::SUCCESS)
}

/// `swarmseg host …` is `swarmseg-host daemon …` (the zenoh-linked binary of package
/// swarmseg-host, next to this one): exec'd, so signals and the exit code are the daemon's.
fn host(args: &[String]) -> anyhow::Result<ExitCode> {
    use std::os::unix::process::CommandExt;
    let exe = std::env::current_exe()?;
    let bin = exe.with_file_name("swarmseg-host");
    if !bin.exists() {
        anyhow::bail!(
            "{} not found next to {}; it is in package swarmseg-host: cargo build --release -p swarmseg-host",
            bin.display(),
            exe.display()
        );
    }
    let err = std::process::Command::new(&bin)
        .arg("daemon")
        .args(args)
        .exec();
    Err(anyhow::anyhow!("running {}: {err}", bin.display()))
}
