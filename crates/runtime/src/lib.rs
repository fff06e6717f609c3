//! # swarmseg-runtime
//!
//! The process runtime of `swarmseg run`, as libraries rather than binaries:
//!
//! - [`world::WorldDriver`] drives the engine of `swarmseg-world` with the controllers reached
//!   over `swarmseg-ipc`: robot faults → processes, bridged bodies, observations out, actions
//!   in by a deadline, commands to bridges, their reports back; one named step each.
//! - [`supervisor::Supervisor`] is the launcher: it spawns the world, the robots and a bridge,
//!   watches them, forwards an interrupt, and reaps every child.
//! - [`cli`] and [`console`] are the conventions every binary shares: the `--mode` and
//!   `--failed-body` values, logging, the interrupt flag, signalling a pid we started, and the
//!   few lines a user reads on the console.
//!
//! Design decision: this crate sits above both `swarmseg-world` (which must stay free of
//! iceoryx2, so that `sim`, batch and the viz never link it) and `swarmseg-ipc` (which carries
//! bytes and does not know the engine). The binaries are left with argument parsing and
//! wiring, so that the driver and the supervisor can be tested without a process around them.
//! The price is one more crate in the graph; in exchange no binary holds logic a test cannot
//! reach.

pub mod cli;
pub mod console;
pub mod live;
pub mod supervisor;
pub mod world;

/// The one error type of the runtime.
#[derive(Debug, thiserror::Error)]
pub enum RuntimeError {
    #[error(transparent)]
    World(#[from] swarmseg_world::WorldError),
    #[error(transparent)]
    Ipc(#[from] swarmseg_ipc::IpcError),
    #[error("{what}: {source}")]
    Io {
        what: String,
        source: std::io::Error,
    },
    /// The run cannot start as set up (a registry that disagrees with the scenario, a bridge
    /// that never claimed its robots, a child that exited before it was ready).
    #[error("{0}")]
    Setup(String),
    #[error("interrupted")]
    Interrupted,
}

impl RuntimeError {
    pub(crate) fn io(what: impl Into<String>) -> impl FnOnce(std::io::Error) -> Self {
        let what = what.into();
        move |source| RuntimeError::Io { what, source }
    }
}
