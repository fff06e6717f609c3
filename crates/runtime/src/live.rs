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

    /// Is tick `tick` shown now? `final_tick`: the run's last tick, always shown.
    pub fn due(&mut self, tick: u64, final_tick: bool) -> bool {
        self.due_at(tick, final_tick, Instant::now())
    }

    /// [`FrameGate::due`] at wall-clock instant `now`.
    pub fn due_at(&mut self, tick: u64, final_tick: bool, now: Instant) -> bool {
        if !final_tick && tick % self.every != 0 {
            return false;
        }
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
        let t0 = Instant::now();
        let ms = |m: u64| t0 + Duration::from_millis(m);
        let mut g = FrameGate::new(5);
        assert!(g.due_at(0, false, ms(0)));
        assert!(!g.due_at(3, false, ms(100)), "not a multiple of 5");
        assert!(
            !g.due_at(5, false, ms(10)),
            "within 1/30 s of the last frame"
        );
        assert!(g.due_at(10, false, ms(40)), "a multiple of 5, 40 ms later");
        assert!(g.due_at(11, true, ms(41)), "the last tick is always shown");
        // a fast run: every 5th tick comes 1 ms apart, so the clock decides
        let mut g = FrameGate::new(5);
        let shown = (0..1000u64).filter(|&k| g.due_at(k, false, ms(k))).count();
        assert_eq!(
            shown, 29,
            "0, 35, 70, … ms: one frame per 35 ms (the first multiple of 5 ≥ 33.3 ms)"
        );
    }
}
