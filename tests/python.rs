//! The swarmseg Python package end to end: its pytest checks (tests/python/) against the native
//! module this package builds (`lib_native.so`, staged as `swarmseg/_native.abi3.so` next to a
//! copy of python/swarmseg) and the workspace's `swarmseg` binary.
//!
//! Python comes from `scripts/py-env.sh` (a pinned venv; `SWARMSEG_PEER_PYTHON` overrides).
//! Without it the test prints why and passes, unless `SWARMSEG_REQUIRE_PYTHON` is set (CI sets
//! it), in which case it fails. pytest runs under a watchdog and in its own process group; the
//! runs it starts use run ids of this process only, and no shared memory of theirs may remain.

#[path = "support/venv.rs"]
mod venv;
use std::os::unix::process::CommandExt as _;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

/// target/<profile>/, where the cdylib and the workspace's binaries are.
fn profile_dir() -> PathBuf {
    let exe = std::env::current_exe().unwrap();
    // target/<profile>/deps/python-<hash>
    exe.parent().and_then(Path::parent).unwrap().to_path_buf()
}

fn built(name: &str) -> PathBuf {
    let p = profile_dir().join(name);
    assert!(
        p.exists(),
        "{} missing: build the workspace (cargo test --workspace builds it)",
        p.display()
    );
    p
}

/// The cdylib this package's build made for this test: `cargo test` leaves the fresh one in
/// deps/ (only `cargo build` copies it up to target/<profile>/).
fn native_module() -> PathBuf {
    let fresh = profile_dir().join("deps/lib_native.so");
    if fresh.exists() {
        fresh
    } else {
        built("lib_native.so")
    }
}

/// The venv's python, or None (skip) when it cannot be set up here.
fn python() -> Option<PathBuf> {
    venv::venv_python("SWARMSEG_REQUIRE_PYTHON", "python test: no Python venv")
}

/// python/swarmseg with the freshly built native module, in a directory of this test run.
fn stage_package() -> PathBuf {
    let stage =
        PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join(format!("py-{}", std::process::id()));
    let pkg = stage.join("swarmseg");
    let _ = std::fs::remove_dir_all(&stage);
    std::fs::create_dir_all(&pkg).unwrap();
    for e in std::fs::read_dir(repo().join("python/swarmseg")).unwrap() {
        let p = e.unwrap().path();
        if p.extension().is_some_and(|x| x == "py") {
            std::fs::copy(&p, pkg.join(p.file_name().unwrap())).unwrap();
        }
    }
    std::fs::copy(native_module(), pkg.join("_native.abi3.so")).unwrap();
    stage
}

#[test]
fn python_package_checks() {
    let Some(py) = python() else { return };
    let stage = stage_package();
    let swarmseg = built("swarmseg");
    let run_prefix = format!("pyt{}", std::process::id());
    let work = stage.join("work");
    std::fs::create_dir_all(&work).unwrap();
    let mut child = Command::new(&py)
        .args(["-m", "pytest", "-q", "-p", "no:cacheprovider", "--rootdir"])
        .arg(repo().join("tests/python"))
        .arg(repo().join("tests/python"))
        .env("PYTHONPATH", &stage)
        .env("PYTHONDONTWRITEBYTECODE", "1")
        .env("SWARMSEG_BIN", &swarmseg)
        .env("SWARMSEG_TEST_PYTHON", &py)
        .env("SWARMSEG_TEST_RUN_PREFIX", &run_prefix)
        .env("SWARMSEG_TEST_WORK", &work)
        .env("SWARMSEG_REPO", repo())
        .env("MPLBACKEND", "Agg")
        .current_dir(&work)
        .stdin(Stdio::null())
        .process_group(0)
        .spawn()
        .expect("spawning pytest");
    // watchdog: the whole suite runs in well under a minute here
    let limit = Duration::from_secs(300);
    let t0 = Instant::now();
    let status = loop {
        if let Some(st) = child.try_wait().unwrap() {
            break st;
        }
        if t0.elapsed() > limit {
            // SAFETY: kill(2) on the process group we created
            unsafe { libc::kill(-(child.id() as i32), libc::SIGKILL) };
            let _ = child.wait();
            panic!("watchdog: pytest still running after {limit:?}");
        }
        std::thread::sleep(Duration::from_millis(50));
    };
    // whatever happened, no run of this test may leave shared memory behind
    let left = swarmseg_ipc::services::files_with_prefix(&format!("ss_{run_prefix}"));
    assert!(status.success(), "pytest failed: {status}");
    assert!(
        left.is_empty(),
        "shared memory left by the Python runs: {left:?}"
    );
    let _ = std::fs::remove_dir_all(&stage);
}
