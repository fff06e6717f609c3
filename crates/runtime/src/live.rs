//! The live view's frame policy, on the wall clock (never in the engine: the run's bits do
//! not depend on it). A frame is taken on every `every`-th tick, but never sooner than
//! [`MIN_GAP`] after the last one (at most ~30 frames per second), whichever is rarer; the
//! last tick of a run is always taken.

use std::time::{Duration, Instant};

/// Frames per second a viewer gets at most.
pub const MAX_FPS: u32 = 30;
/// The shortest wall-clock gap between two frames.
pub const MIN_GAP: Duration = Duration::from_nanos(1_000_000_000 / MAX_FPS as u64);

/// Decides which ticks are shown.
#[derive(Clone, Debug)]
pub struct FrameGate {
    every: u64,
    last: Option<Instant>,
}

impl FrameGate {
    /// Every `every`-th tick at most (0 is taken as 1).
    pub fn new(every: u64) -> Self {
        Self {
            every: every.max(1),
            last: None,
        }
    }

    /// Is tick `tick` shown? `final_tick`: the run's last tick, always shown.
    pub fn due(&mut self, tick: u64, final_tick: bool) -> bool {
        if !final_tick && tick % self.every != 0 {
            return false;
        }
        let now = Instant::now();
        if !final_tick && self.last.is_some_and(|l| now.duration_since(l) < MIN_GAP) {
            return false;
        }
        self.last = Some(now);
        true
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_kth_tick_at_most_and_the_last_always() {
        let mut g = FrameGate::new(5);
        assert!(g.due(0, false));
        assert!(!g.due(3, false), "not a multiple of 5");
        // tick 5 comes right after tick 0 on the wall clock: within the 30 fps gap
        assert!(!g.due(5, false));
        assert!(g.due(7, true), "the last tick is always shown");
        std::thread::sleep(MIN_GAP);
        assert!(g.due(10, false));
    }
}
