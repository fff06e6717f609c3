//! The pinned Python venv of the tests that drive Python peers or the Python package
//! (`scripts/py-env.sh`; `SWARMSEG_PEER_PYTHON` overrides): included by `tests/bridge_support`
//! and `tests/python.rs`. The including package sits two levels below the repository.

use std::io::Write as _;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

/// The venv's python, or None (skip, saying `skipped` and why) when it cannot be set up here;
/// with the environment variable `require` set, a failure panics instead (CI sets it).
pub fn venv_python(require: &str, skipped: &str) -> Option<PathBuf> {
    if let Some(p) = std::env::var_os("SWARMSEG_PEER_PYTHON") {
        return Some(PathBuf::from(p));
    }
    let repo = Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
    let out = Command::new("bash")
        .arg(repo.join("scripts/py-env.sh"))
        .current_dir(&repo)
        .stdin(Stdio::null())
        .output();
    let found = match &out {
        Ok(o) if o.status.success() => String::from_utf8_lossy(&o.stdout)
            .lines()
            .last()
            .map(|l| PathBuf::from(l.trim()))
            .filter(|p| p.exists()),
        _ => None,
    };
    if found.is_none() {
        let why = match &out {
            Ok(o) => String::from_utf8_lossy(&o.stderr).into_owned(),
            Err(e) => e.to_string(),
        };
        if std::env::var_os(require).is_some() {
            panic!("{require} is set but scripts/py-env.sh failed: {why}");
        }
        let _ = writeln!(std::io::stderr(), "SKIPPED {skipped} ({why})");
    }
    found
}
