//! Whether the in-process tick spreads its per-robot work over threads (issue 17, item 2).
//!
//! These parts of a tick can run in parallel: sense → control (each robot reads shared state
//! and writes only its own brain and action), the medium's range lists (the half stencil's
//! pair search, in chunks of grid buckets) and, when a tick has only range broadcasts and no
//! link faults, the inboxes (chunks of receivers, joined in receiver order). Beside routing
//! as a whole, on the other thread, the radial Groß error of the tick (it reads only
//! positions, groups and virtual points, which routing does not touch). From 4,096 robots the
//! bodies' integration too (chunks of robots; each body reads only its own state and action).
//! On a recorded tick, the CSV trajectory rows (chunks of robots, written in order).
//! Everything else — the lists' transpose, inboxes with faults or other channels, the other
//! metrics — stays on one thread in robot-id order, so a parallel tick gives the same bits as
//! a serial one (`tests/parallel.rs`).
//!
//! Off unless the driver turns it on: `swarmseg sim` does from 1,000 robots on (or with
//! `--threads N`, N ≥ 2), where on the 2-core development machine two threads measured 1.34×
//! one at 1,000 robots and 1.54× at 10,000 (`docs/benchmarks.md`, session 10); `batch` runs
//! its simulations side by side instead, one thread each.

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
