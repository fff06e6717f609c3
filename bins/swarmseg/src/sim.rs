//! `swarmseg sim`: one scenario, one process.

use crate::common::{self, RunArgs};
use std::process::ExitCode;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;
use swarmseg_runtime::live::FrameGate;
use swarmseg_world::parallel::Parallel;
use swarmseg_world::recorder::Recorder;
use swarmseg_world::sim::AnySim;

#[derive(clap::Args, Debug)]
pub struct SimCmd {
    #[command(flatten)]
    pub common: RunArgs,
    /// Threads for a tick's per-robot work (sense → control, the range lists, the inboxes of a
    /// range-only tick, the radial error beside routing, the bodies, a recorded tick's CSV
    /// rows). Default: every core from
    /// 1,000 robots on, else 1 (on a 2-core machine two threads measured 1.34× one at 1,000
    /// robots and 1.54× at 10,000: docs/benchmarks.md, session 10). A run's bits never
    /// depend on it.
    #[arg(long, value_name = "N")]
    pub threads: Option<usize>,
}

/// From this many robots `swarmseg sim` without `--threads` uses every core.
pub const AUTO_THREADS_FROM: usize = 1000;

pub fn run(cmd: SimCmd) -> anyhow::Result<ExitCode> {
    let parallel = match cmd.threads {
        // decided below, once the swarm's size is known (rayon's default pool: every core)
        None => None,
        Some(1) => Some(Parallel::Off),
        Some(0) => {
            return Err(
                swarmseg_world::WorldError::invalid("--threads", 0, "must be at least 1").into(),
            );
        }
        Some(n) => {
            rayon::ThreadPoolBuilder::new()
                .num_threads(n)
                .build_global()
                .map_err(|e| anyhow::anyhow!("--threads {n}: {e}"))?;
            Some(Parallel::On)
        }
    };
    let a = cmd.common;
    let scenario = common::load_scenario(&a)?;
    // `groups`: one entry per robot
    let auto = scenario.groups.len() >= AUTO_THREADS_FROM && rayon::current_num_threads() > 1;
    let parallel = parallel.unwrap_or(if auto { Parallel::On } else { Parallel::Off });
    let dir = common::run_dir(&a, &scenario)?;
    // before the recorder: a port in use leaves nothing but the claimed, empty directory
    let live = crate::live::start("--live", &a.live, &scenario, &dir, "sim")?;
    let mut rec = Recorder::for_scenario(&dir, &scenario)?;
    let feed = live.as_ref().map(|l| l.feed());
    let mut gate = FrameGate::new(a.live.live_every);
    let steps = scenario.steps;
    let mut sim = AnySim::new(scenario);
    sim.set_parallel(parallel);
    let stop = Arc::new(AtomicBool::new(false));
    {
        let stop = stop.clone();
        let _ = ctrlc::set_handler(move || stop.store(true, Ordering::SeqCst));
    }
    let pb = common::progress_bar(steps, a.quiet);
    let t0 = Instant::now();
    let mut interrupted = false;
    while !sim.is_done() {
        if stop.load(Ordering::Relaxed) {
            interrupted = true;
            break;
        }
        sim.step(Some(&mut rec))?;
        let k = sim.tick();
        // the live view reads the engine after the tick and never waits (drops when behind)
        if let Some(feed) = &feed
            && gate.due(k - 1, sim.is_done())
            && let Some(f) = sim.live_frame()
        {
            if sim.is_done() {
                feed.offer_last(f);
            } else {
                feed.offer(f);
            }
        }
        if k % 500 == 0 {
            pb.set_position(k);
            if k % 20_000 == 0 {
                rec.flush()?; // an interrupted run keeps what it computed
            }
            if let Some(m) = sim.last_metrics() {
                pb.set_message(format!("error {:.3}", m.segregation.value()));
            }
        }
    }
    pb.finish_and_clear();
    let summary = sim.summary("sim", t0.elapsed().as_secs_f64(), interrupted);
    rec.finish(&summary)?;
    if let Some(l) = &live {
        l.ended(sim.tick().saturating_sub(1), interrupted);
    }
    common::print_summary(&dir, &summary);
    common::render(&dir, a.no_viz);
    if let Some(l) = live {
        l.report_ready();
        console_live_summary(&l);
        drop(feed);
        l.linger(a.live.live_linger, &|| stop.load(Ordering::Relaxed));
    }
    Ok(if interrupted {
        ExitCode::from(130)
    } else {
        ExitCode::SUCCESS
    })
}

fn console_live_summary(l: &crate::live::LiveServer) {
    swarmseg_runtime::console::line(format_args!("{}", l.summary()));
}
