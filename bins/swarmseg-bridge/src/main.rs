//! `swarmseg-bridge --run ID --config bridge.toml [--robots 3,7]`: owns the bodies of some
//! robots of a running swarm and drives them as ROS 2 robots over Zenoh (docs/bridge.md). The
//! loop is `swarmseg_bridge::driver::Bridge`; this file parses the flags and checks them
//! before anything starts.
//!
//! With `backend = "mavlink"` in the config the robots are MAVLink vehicles over UDP instead
//! (docs/mavlink.md); the flags are the same.
//!
//! Signals: SIGUSR1 latches the e-stop, SIGUSR2 re-arms it (so does the Zenoh key
//! `swarmseg/<node_name>/estop` with payload `stop` / `arm`); SIGINT / SIGTERM stop the robots
//! and exit.

use anyhow::Context;
use clap::Parser;
use std::path::PathBuf;
use std::process::ExitCode;
use swarmseg_bridge::config::{Backend, BridgeConfig};
use swarmseg_bridge::driver::{self, Bridge, BridgeSetup, Exit};
use swarmseg_bridge::mavlink::driver::{MavBridge, MavSetup};
use swarmseg_runtime::cli::{self, Interrupt};
use swarmseg_runtime::console;

#[derive(Parser, Debug)]
#[command(
    version,
    about = "Drive some robots of a swarmseg run as ROS 2 robots over Zenoh, or as MAVLink vehicles over UDP"
)]
struct Args {
    /// The run to attach to (`swarmseg run` prints its id; `--run-id` chooses it).
    #[arg(long)]
    run: String,
    /// The bridge's TOML file (router, topics, body, safety; docs/bridge.md), or with
    /// `backend = "mavlink"` its vehicles (docs/mavlink.md).
    #[arg(long)]
    config: PathBuf,
    /// Robot ids to claim, e.g. 3,7 (default: the [[robot]] entries of the config).
    #[arg(long, value_delimiter = ',')]
    robots: Option<Vec<u32>>,
    /// A name for this bridge in logs and the run directory (default: the backend, "ros2" or
    /// "mavlink").
    #[arg(long)]
    name: Option<String>,
    /// Where to write the counters at exit (default: <run dir>/bridge-<name>.json).
    #[arg(long)]
    stats: Option<PathBuf>,
}

fn main() -> ExitCode {
    cli::init();
    match run(Args::parse()) {
        Ok(c) => c,
        Err(e) => {
            console::error(Some("swarmseg-bridge"), format_args!("{e:#}"));
            // bad input (config, robot ids, run id) is 2, as for swarmseg; a failure while
            // running is 1
            ExitCode::from(if e.is::<BadInput>() { 2 } else { 1 })
        }
    }
}

/// An error in what the user gave: nothing was started.
#[derive(Debug, thiserror::Error)]
#[error("{0}")]
struct BadInput(String);

fn run(a: Args) -> anyhow::Result<ExitCode> {
    let cfg = BridgeConfig::load(&a.config).map_err(|e| BadInput(e.to_string()))?;
    if cfg.backend == Backend::Mavlink {
        return run_mavlink(a, cfg);
    }
    let name = a.name.unwrap_or_else(|| "ros2".into());
    let specs = cfg.resolve(a.robots.as_deref()).map_err(BadInput)?;
    let ids: Vec<u32> = specs.iter().map(|s| s.id).collect();
    // the run and the ids first: a typo should not wait for a Zenoh session
    let info = swarmseg_ipc::registry::RunInfo::load(&a.run)
        .map_err(|e| BadInput(format!("--run {}: {e}", a.run)))?;
    swarmseg_ipc::bridge::check_claim(&info, &ids)
        .map_err(|e| BadInput(format!("--robots: {e}")))?;
    let quit = Interrupt::install().context("installing the signal handler")?;
    driver::install_operator_signals();
    let mut bridge = Bridge::open(BridgeSetup {
        run: a.run,
        name,
        cfg,
        specs,
        stats: a.stats,
        quit,
    })?;
    // the launcher and the tests wait for this line
    console::line(format_args!(
        "READY {}",
        ids.iter().map(u32::to_string).collect::<Vec<_>>().join(",")
    ));
    // every way out of the loop (an error too) goes through the final stop
    let outcome = bridge.run();
    let exit = *outcome.as_ref().unwrap_or(&Exit::Error);
    bridge.shutdown(exit)?;
    outcome?;
    Ok(if exit == Exit::WorldGone {
        ExitCode::from(3)
    } else {
        ExitCode::SUCCESS
    })
}

/// `backend = "mavlink"`: the same checks, then the vehicles' start-up (heartbeat, position,
/// mode, arming) before the claim; READY once the world can have the robots.
fn run_mavlink(a: Args, cfg: BridgeConfig) -> anyhow::Result<ExitCode> {
    let vehicles = cfg
        .resolve_vehicles(a.robots.as_deref())
        .map_err(BadInput)?;
    let ids: Vec<u32> = vehicles.iter().map(|v| v.id).collect();
    let info = swarmseg_ipc::registry::RunInfo::load(&a.run)
        .map_err(|e| BadInput(format!("--run {}: {e}", a.run)))?;
    swarmseg_ipc::bridge::check_claim(&info, &ids)
        .map_err(|e| BadInput(format!("--robots: {e}")))?;
    let quit = Interrupt::install().context("installing the signal handler")?;
    driver::install_operator_signals(); // SIGUSR1 / SIGUSR2: one e-stop for both backends
    let mut bridge = MavBridge::open(MavSetup {
        run: a.run,
        name: a.name.unwrap_or_else(|| "mavlink".into()),
        cfg,
        vehicles,
        stats: a.stats,
        quit,
    })?;
    console::line(format_args!(
        "READY {}",
        ids.iter().map(u32::to_string).collect::<Vec<_>>().join(",")
    ));
    let outcome = bridge.run();
    let exit = *outcome.as_ref().unwrap_or(&Exit::Error);
    bridge.shutdown(exit)?;
    outcome?;
    Ok(if exit == Exit::WorldGone {
        ExitCode::from(3)
    } else {
        ExitCode::SUCCESS
    })
}
