//! `swarmseg watch RUN_ID`: the live view of a `swarmseg run` started without `--live` (or a
//! second server for one started with it). It finds the run in the registry, reads its
//! resolved scenario from the run directory and subscribes to the world's `swarmseg/live`
//! service, for as long as the run is alive.

use crate::live::{self, LiveArgs};
use anyhow::Context as _;
use std::process::ExitCode;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};
use swarmseg_ipc::registry::RunInfo;
use swarmseg_runtime::cli::Interrupt;
use swarmseg_runtime::console;
use swarmseg_world::WorldError;
use swarmseg_world::scenario::ScenarioFile;

#[derive(clap::Args, Debug)]
pub struct WatchArgs {
    /// The run id (`swarmseg run` prints it; `--run-id` chooses it).
    pub run_id: String,
    /// Port of the page (default 8765; 0: any free port, printed).
    #[arg(long, default_value_t = live::DEFAULT_PORT)]
    pub port: u16,
    /// Address to listen on (default 127.0.0.1; anything else exposes the run).
    #[arg(long, value_name = "ADDR")]
    pub bind: Option<std::net::IpAddr>,
    /// After the run, keep serving while a browser is connected, this many seconds at most.
    #[arg(long, value_name = "SECONDS", default_value_t = 60.0)]
    pub linger: f64,
}

pub fn run(a: WatchArgs) -> anyhow::Result<ExitCode> {
    if !(a.linger.is_finite() && a.linger >= 0.0) {
        return Err(WorldError::invalid("--linger", a.linger, "must be ≥ 0 s").into());
    }
    let info = RunInfo::load(&a.run_id).map_err(|e| {
        WorldError::invalid(
            "RUN_ID",
            &a.run_id,
            format!("must be the id of a running `swarmseg run` ({e})"),
        )
    })?;
    if !info.is_live() {
        return Err(WorldError::invalid(
            "RUN_ID",
            &a.run_id,
            "names a run that is no longer running (its registry entry is stale: swarmseg clean)",
        )
        .into());
    }
    let path = info.run_dir.join("scenario.toml");
    let scenario = ScenarioFile::load(&path)?
        .validate()
        .map_err(|e| e.in_file(&path))?;
    let args = LiveArgs {
        live: Some(a.port),
        live_bind: a.bind,
        live_every: 1,
        live_linger: a.linger,
    };
    let server = live::start(
        "--port",
        &args,
        &scenario,
        &info.run_dir,
        &format!("run {}", a.run_id),
    )?
    .context("the live view did not start")?;
    let interrupt = Interrupt::install().unwrap_or_default();
    let stop = Arc::new(AtomicBool::new(false));
    let relay = live::relay(info.clone(), server.feed(), stop.clone(), "swarmseg-watch");
    while info.is_live() && !interrupt.is_set() {
        std::thread::sleep(Duration::from_millis(100));
    }
    stop.store(true, Ordering::Relaxed);
    let _ = relay.join();
    if interrupt.is_set() {
        console::line(format_args!("{}", server.summary()));
        return Ok(ExitCode::from(130));
    }
    let summary = std::fs::read_to_string(info.run_dir.join("summary.json"))
        .ok()
        .and_then(|t| serde_json::from_str::<serde_json::Value>(&t).ok());
    let ticks = summary
        .as_ref()
        .and_then(|s| s["ticks_run"].as_u64())
        .unwrap_or(0);
    let interrupted = summary
        .as_ref()
        .and_then(|s| s["interrupted"].as_bool())
        .unwrap_or(false);
    server.ended(ticks.saturating_sub(1), interrupted);
    console::line(format_args!("run {} ended", a.run_id));
    // the launcher draws report.html after the run: wait for it a little
    let t = Instant::now();
    while !info.run_dir.join("report.html").is_file()
        && t.elapsed() < Duration::from_secs(30)
        && !interrupt.is_set()
    {
        std::thread::sleep(Duration::from_millis(200));
    }
    server.report_ready();
    console::line(format_args!("{}", server.summary()));
    server.linger(a.linger, &|| interrupt.is_set());
    Ok(ExitCode::SUCCESS)
}
