//! `swarmseg-world --run ID [--mode lockstep|realtime] [--rate HZ] [--failed-body stop|remove]`:
//! the world process of a `swarmseg run`. It drives the same `Engine` as `swarmseg sim`, with
//! the controllers reached over iceoryx2 (see `docs/protocol.md`); the driver is
//! `swarmseg_runtime::world`. Started by the launcher; prints `READY` once its services exist,
//! then `T <tick> <alive>` progress lines on stdout.

use anyhow::Context;
use clap::Parser;
use std::io::Write;
use std::process::ExitCode;
use swarmseg_runtime::RuntimeError;
use swarmseg_runtime::cli::{self, Interrupt, Mode};
use swarmseg_runtime::console;
use swarmseg_runtime::world::{Status, WorldOptions, WorldStart};
use swarmseg_world::engine::BodyFate;

#[derive(Parser, Debug)]
struct Args {
    #[arg(long)]
    run: String,
    #[arg(long, value_enum, default_value_t = Mode::Lockstep)]
    mode: Mode,
    /// Ticks per second of wall-clock time (real time mode).
    #[arg(long, default_value_t = 50.0)]
    rate: f64,
    /// What happens to a failed robot's body.
    #[arg(long, value_parser = cli::fate_parser(), default_value = "stop")]
    failed_body: BodyFate,
    /// Live view: publish a frame on every K-th tick at most (and at most ~30 a second).
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u64).range(1..))]
    live_every: u64,
}

fn main() -> ExitCode {
    cli::init();
    match run(Args::parse()) {
        Ok(c) => c,
        Err(e) => {
            console::error(Some("swarmseg-world"), format_args!("{e:#}"));
            ExitCode::from(1)
        }
    }
}

fn run(a: Args) -> anyhow::Result<ExitCode> {
    // SAFETY: getppid has no preconditions.
    let launcher = unsafe { libc::getppid() } as u32;
    let interrupt = Interrupt::install().context("installing the signal handler")?;
    let opts = WorldOptions {
        mode: a.mode,
        rate: a.rate,
        failed_body: a.failed_body,
        live_every: a.live_every,
    };
    let start = WorldStart::create(&a.run, opts, interrupt)?;
    let mut out = std::io::stdout().lock();
    writeln!(out, "READY")?;
    out.flush()?;
    let mut driver = match start.connect() {
        Ok(d) => d,
        Err(RuntimeError::Interrupted) => return Ok(ExitCode::from(130)),
        Err(e) => return Err(e.into()),
    };
    let mut progress = |s: Status| {
        let _ = writeln!(out, "T {} {}", s.tick, s.alive);
        let _ = out.flush();
    };
    if let Err(e) = driver.run(&mut progress) {
        driver.abort();
        return Err(e.into());
    }
    let end = driver.finish()?;
    progress(end.status);
    if swarmseg_runtime::supervisor::launcher_died(launcher) {
        swarmseg_runtime::supervisor::clean_up_for_dead_launcher(&a.run, end.robot_pids());
    }
    Ok(if end.interrupted {
        ExitCode::from(130)
    } else {
        ExitCode::SUCCESS
    })
}
