//! Whether the in-process tick spreads its per-robot work over threads (issue 17, item 2).
//!
//! Two parts of a tick can run in parallel: sense → control (each robot reads shared state and
//! writes only its own brain and action) and the medium's range queries (each receiver's
//! neighbour list is read off the grid alone). Everything that writes shared state — building
//! inboxes in receiver order, link faults, metrics, integration — stays on one thread in
//! robot-id order, so a parallel tick gives the same bits as a serial one
//! (`tests/parallel.rs`).
//!
//! Off unless asked for (`swarmseg sim --threads N`): on the 2-core development machine it
//! measured slower at 1,000 robots (0.82×) and no faster at 10,000 (0.96–1.16×)
//! (`docs/benchmarks.md`, "Parallel tick"), so the default stays one thread.

/// Whether a `Sim` and its engine spread a tick's per-robot work over rayon's threads.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Parallel {
    /// One thread, robot-id order (the default).
    #[default]
    Off,
    /// Over rayon's threads, whatever the swarm's size.
    On,
}

impl Parallel {
    /// Does a tick of `n` robots use threads?
    pub fn applies(self, n: usize) -> bool {
        self == Parallel::On && n > 1 && rayon::current_num_threads() > 1
    }
}
