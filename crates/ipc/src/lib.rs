//! # swarmseg-ipc
//!
//! The only crate that names iceoryx2. It carries observations from the world process to each
//! robot process and actions back, over shared memory.
//!
//! Design decision: one observation service *per robot* (1 publisher, 1 subscriber) with its own
//! `wake` event, one shared action service (N publishers, 1 subscriber) with one `done` event
//! (N notifiers, 1 listener). A shared
//! observation service would hand every robot all N observations per tick (N² deliveries);
//! per-robot action services would make the world wait on N listeners. Every service is sized
//! from the scenario (the iceoryx2 defaults of 2 publishers, 8 subscribers and 20 nodes cannot
//! hold a swarm), and every name lives under the run's own prefix, so parallel runs and
//! parallel tests never meet. See `docs/protocol.md`.

pub mod bell;
pub mod bridge;
pub mod inject;
pub mod live;
pub mod registry;
pub mod remote;
pub mod robot;
pub mod services;
pub mod wire;
pub mod world;

/// The one error type of the transport.
#[derive(Debug, thiserror::Error)]
pub enum IpcError {
    #[error("iceoryx2 {what}: {detail}")]
    Iceoryx { what: &'static str, detail: String },
    #[error("run registry {path}: {detail}")]
    Registry {
        path: std::path::PathBuf,
        detail: String,
    },
    #[error("timed out after {seconds:.1} s waiting for {what}")]
    Timeout { what: String, seconds: f64 },
    #[error("the world process (pid {0}) is gone")]
    WorldGone(u32),
    #[error("interrupted")]
    Interrupted,
    #[error("malformed payload: {0}")]
    Malformed(String),
}

/// Map any iceoryx2 error into [`IpcError::Iceoryx`].
macro_rules! ice {
    ($e:expr, $what:expr) => {
        $e.map_err(|e| $crate::IpcError::Iceoryx {
            what: $what,
            detail: format!("{e:?}"),
        })
    };
}
pub(crate) use ice;

/// This machine's monotonic clock (CLOCK_MONOTONIC, the clock of `std::time::Instant`), in
/// nanoseconds: one clock for every process of the machine, so a robot's stamp and the world's
/// deadline compare.
pub fn monotonic_ns() -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: clock_gettime writes the timespec we own; CLOCK_MONOTONIC always exists.
    unsafe {
        libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts);
    }
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

/// Is process `pid` alive (and not a zombie)?
pub fn pid_alive(pid: u32) -> bool {
    match std::fs::read_to_string(format!("/proc/{pid}/stat")) {
        Ok(s) => {
            // the state is the field after the ")" that closes the command name
            let state = s
                .rsplit_once(')')
                .and_then(|(_, rest)| rest.trim_start().chars().next());
            !matches!(state, Some('Z') | Some('X') | None)
        }
        Err(_) => false,
    }
}

/// Lower iceoryx2's own console logging to errors (it logs at Info by default).
pub fn quiet_logs() {
    iceoryx2::prelude::set_log_level(iceoryx2::prelude::LogLevel::Error);
}
