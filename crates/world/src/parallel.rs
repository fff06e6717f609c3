//! When the in-process tick spreads its per-robot work over threads (issue 17, item 2).
//!
//! Two parts of a tick are parallel above [`MIN_ROBOTS`] robots: sense → control (each robot
//! reads shared state and writes only its own brain and action) and the medium's range queries
//! (each receiver's neighbour list is read off the grid alone). Everything that writes shared
//! state — building inboxes in receiver order, link faults, metrics, integration — stays on one
//! thread in robot-id order, so a parallel tick gives the same bits as a serial one
//! (`tests/parallel.rs`). Below the threshold the overhead of handing out work costs more than it
//! saves (measured: `docs/benchmarks.md`, "Parallel tick").

/// The smallest swarm for which [`Parallel::Auto`] uses threads.
pub const MIN_ROBOTS: usize = 512;

/// Whether a `Sim` and its engine spread a tick's per-robot work over rayon's threads.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Parallel {
    /// Threads when the swarm has at least [`MIN_ROBOTS`] robots and rayon has more than one.
    #[default]
    Auto,
    /// Always one thread, robot-id order.
    Off,
    /// Threads whatever the size (tests).
    On,
}

impl Parallel {
    /// Does a tick of `n` robots use threads?
    pub fn applies(self, n: usize) -> bool {
        match self {
            Parallel::Off => false,
            Parallel::On => true,
            Parallel::Auto => n >= MIN_ROBOTS && rayon::current_num_threads() > 1,
        }
    }
}
