//! `swarmseg sim`: one scenario, one process.

use crate::common::{self, RunArgs};
use std::process::ExitCode;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;
use swarmseg_world::recorder::Recorder;
use swarmseg_world::sim::AnySim;

pub fn run(a: RunArgs) -> anyhow::Result<ExitCode> {
    let scenario = common::load_scenario(&a)?;
    let dir = common::run_dir(&a, &scenario)?;
    let mut rec = Recorder::for_scenario(&dir, &scenario)?;
    let steps = scenario.steps;
    let mut sim = AnySim::new(scenario);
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
    common::print_summary(&dir, &summary);
    common::render(&dir, a.no_viz);
    Ok(if interrupted {
        ExitCode::from(130)
    } else {
        ExitCode::SUCCESS
    })
}
