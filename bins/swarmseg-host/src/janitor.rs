//! The daemon's janitor: a child that outlives it. The daemon writes `+PID START` for every
//! robot process it spawns and `-PID` for every one it reaped; when the daemon's end of the
//! pipe closes (it exited, or was killed), the janitor gives the remaining robots the grace
//! period (they leave by themselves within 200 ms of their world's death), kills those still
//! there — only a process with the recorded pid *and* start time, so a reused pid is never
//! hit — and removes the shared memory of every dead run in the daemon's registry.

use std::collections::HashMap;
use std::io::BufRead;
use std::time::{Duration, Instant};

#[derive(clap::Args, Debug)]
pub struct JanitorArgs {
    /// The daemon it serves (for logs and `ps`).
    #[arg(long)]
    pub daemon_pid: u32,
}

const GRACE: Duration = Duration::from_secs(3);

/// Field 22 of /proc/PID/stat: the process's start time in clock ticks since boot.
pub fn start_time(pid: u32) -> Option<u64> {
    let s = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    let (_, rest) = s.rsplit_once(')')?;
    // rest starts at field 3 (state): field 22 is the 20th after it
    rest.split_whitespace().nth(19)?.parse().ok()
}

fn same_process_alive(pid: u32, start: u64) -> bool {
    swarmseg_ipc::pid_alive(pid) && start_time(pid) == Some(start)
}

pub fn run(a: JanitorArgs) -> anyhow::Result<()> {
    // the terminal's Ctrl-C is the daemon's business: the janitor ends with the pipe
    // SAFETY: setting a signal disposition to SIG_IGN has no preconditions.
    unsafe {
        libc::signal(libc::SIGINT, libc::SIG_IGN);
        libc::signal(libc::SIGTERM, libc::SIG_IGN);
    }
    let mut pids: HashMap<u32, u64> = HashMap::new();
    for line in std::io::stdin().lock().lines().map_while(Result::ok) {
        let mut it = line[1.min(line.len())..].split_whitespace();
        let pid = it.next().and_then(|p| p.parse::<u32>().ok());
        match (line.chars().next(), pid) {
            (Some('+'), Some(p)) => {
                if let Some(t) = it.next().and_then(|t| t.parse().ok()) {
                    pids.insert(p, t);
                }
            }
            (Some('-'), Some(p)) => {
                pids.remove(&p);
            }
            _ => {}
        }
    }
    let t = Instant::now();
    while pids.iter().any(|(&p, &s)| same_process_alive(p, s)) && t.elapsed() < GRACE {
        std::thread::sleep(Duration::from_millis(20));
    }
    for (&p, &s) in &pids {
        if same_process_alive(p, s) {
            swarmseg_runtime::cli::signal(p, libc::SIGKILL);
        }
    }
    let t = Instant::now();
    while pids.iter().any(|(&p, &s)| same_process_alive(p, s)) && t.elapsed() < GRACE {
        std::thread::sleep(Duration::from_millis(20));
    }
    // the scratch of every dead run of this host (its scenario), then its shared memory
    let dir = swarmseg_ipc::registry::runtime_dir();
    let runs = dir.join("runs");
    if let Ok(rd) = std::fs::read_dir(&dir) {
        for e in rd.flatten() {
            let p = e.path();
            let Ok(text) = std::fs::read_to_string(&p) else {
                continue;
            };
            if let Ok(info) = serde_json::from_str::<swarmseg_ipc::registry::RunInfo>(&text)
                && !info.is_live()
                && info.run_dir.starts_with(&runs)
            {
                let _ = std::fs::remove_dir_all(&info.run_dir);
            }
        }
    }
    let report = swarmseg_ipc::registry::clean()?;
    if !report.dead_runs.is_empty() {
        tracing::info!(
            "janitor of daemon {}: removed runs {:?} ({} files)",
            a.daemon_pid,
            report.dead_runs,
            report.files_removed
        );
    }
    Ok(())
}
