//! The run registry: one `run.json` per live run under `$SWARMSEG_RUNTIME_DIR` (default
//! `/tmp/swarmseg-<uid>`), written by the launcher. A robot process finds its run by id there;
//! `swarmseg clean` finds dead runs there and removes their shared memory, and never touches a
//! run whose launcher or world is alive.

use crate::IpcError;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RunInfo {
    pub run_id: String,
    /// iceoryx2 prefix of every file and service of the run.
    pub prefix: String,
    /// The run directory (holds `scenario.toml`).
    pub run_dir: PathBuf,
    pub robots: u32,
    pub launcher_pid: u32,
    pub world_pid: Option<u32>,
    /// Seconds the world waits for a robot's action before it checks the robot (lockstep).
    pub robot_timeout: f64,
    /// Robots that run on other hosts (`swarmseg run --hosts`): the world hands their
    /// samples to the uplink instead of publishing them (docs/multihost.md).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub remote_robots: Vec<u32>,
}

pub fn runtime_dir() -> PathBuf {
    if let Some(d) = std::env::var_os("SWARMSEG_RUNTIME_DIR") {
        return PathBuf::from(d);
    }
    // SAFETY: getuid has no preconditions.
    let uid = unsafe { libc::getuid() };
    std::env::temp_dir().join(format!("swarmseg-{uid}"))
}

pub fn entry_path(run_id: &str) -> PathBuf {
    runtime_dir().join(format!("{run_id}.json"))
}

/// Is `name` usable as a host name of a multi-host run (letters, digits, `-`, `_`; one
/// Zenoh key chunk, part of a file prefix)?
pub fn check_host_name(name: &str) -> Result<(), String> {
    if name.is_empty()
        || name.len() > 64
        || !name
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_')
    {
        return Err(format!(
            "host name {name:?}: must be 1–64 letters, digits, '-' or '_'"
        ));
    }
    Ok(())
}

impl RunInfo {
    pub fn prefix_for(run_id: &str) -> String {
        format!("ss_{run_id}_")
    }

    /// The iceoryx2 prefix of run `run_id`'s robots on host `host` (docs/multihost.md): the
    /// host name's length first, so two (host, run) pairs never give one prefix.
    pub fn host_prefix(host: &str, run_id: &str) -> String {
        format!("sh{}_{host}_{run_id}_", host.len())
    }

    pub fn write(&self) -> Result<(), IpcError> {
        let dir = runtime_dir();
        let err = |e: std::io::Error| IpcError::Registry {
            path: dir.clone(),
            detail: e.to_string(),
        };
        std::fs::create_dir_all(&dir).map_err(err)?;
        let p = entry_path(&self.run_id);
        let tmp = p.with_extension("tmp");
        std::fs::write(
            &tmp,
            serde_json::to_string_pretty(self).expect("serialisable"),
        )
        .map_err(err)?;
        std::fs::rename(&tmp, &p).map_err(err)
    }

    pub fn load(run_id: &str) -> Result<Self, IpcError> {
        let p = entry_path(run_id);
        let text = std::fs::read_to_string(&p).map_err(|e| IpcError::Registry {
            path: p.clone(),
            detail: format!("{e} (is run {run_id:?} live?)"),
        })?;
        serde_json::from_str(&text).map_err(|e| IpcError::Registry {
            path: p,
            detail: e.to_string(),
        })
    }

    pub fn remove(&self) {
        let _ = std::fs::remove_file(entry_path(&self.run_id));
    }

    /// Is any process of this run still alive?
    pub fn is_live(&self) -> bool {
        crate::pid_alive(self.launcher_pid) || self.world_pid.is_some_and(crate::pid_alive)
    }
}

/// What `clean` did.
#[derive(Debug, Default)]
pub struct CleanReport {
    pub dead_runs: Vec<String>,
    pub live_runs: Vec<String>,
    pub files_removed: usize,
}

/// Remove the resources of every registered run whose processes are all gone.
pub fn clean() -> Result<CleanReport, IpcError> {
    let mut report = CleanReport::default();
    let dir = runtime_dir();
    let Ok(rd) = std::fs::read_dir(&dir) else {
        return Ok(report);
    };
    for e in rd.flatten() {
        let p = e.path();
        if p.extension().and_then(|x| x.to_str()) != Some("json") {
            continue;
        }
        let Some(info) = read(&p) else { continue };
        if info.is_live() {
            report.live_runs.push(info.run_id);
            continue;
        }
        report.files_removed += crate::services::clean_prefix(&info.prefix, true)?;
        info.remove();
        report.dead_runs.push(info.run_id);
    }
    Ok(report)
}

fn read(p: &Path) -> Option<RunInfo> {
    serde_json::from_str(&std::fs::read_to_string(p).ok()?).ok()
}
