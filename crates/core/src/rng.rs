//! Seeded random streams. Every random number in a run derives from the scenario's one seed:
//!
//! - [`robot_rng`]: a ChaCha8 stream per (seed, robot, purpose) for a controller's own draws and
//!   for initial conditions. ChaCha8 is portable: the same seed gives the same numbers on every
//!   platform and in every process.
//! - [`LinkDraw`]: a counter-based draw per (seed, tick, sender, receiver, channel, k). It keeps no
//!   state, so the outcome of a link does not depend on the order in which links are visited or
//!   on which process evaluates it. This is what makes faults reproducible between the
//!   in-process `sim` and a multi-process `run`.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// What a robot stream is used for; each purpose gets an independent stream.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[repr(u64)]
pub enum Purpose {
    /// Initial position and velocity of the body.
    Initial = 1,
    /// The controller's own draws (initial angles, random offsets …).
    Controller = 2,
    /// Scenario generation (topology, group sizes in batch tables).
    Scenario = 3,
    /// Redraws of an initial position that fell closer than `initial.min_separation` to an
    /// earlier robot's (the first draw stays on `Initial`, so scenarios without a minimum
    /// separation keep their positions).
    Placement = 4,
}

/// SplitMix64 finaliser: a bijective 64-bit mixer (Steele, Lea & Flood 2014).
#[inline]
pub fn mix64(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// Hash a sequence of words into one, order-sensitively.
#[inline]
pub fn hash_words(words: &[u64]) -> u64 {
    let mut h = 0x243F_6A88_85A3_08D3_u64; // π, an arbitrary non-zero start
    for &w in words {
        h = mix64(h ^ w);
    }
    h
}

/// The ChaCha8 stream of one robot for one purpose.
pub fn robot_rng(seed: u64, robot: u32, purpose: Purpose) -> ChaCha8Rng {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(hash_words(&[purpose as u64, u64::from(robot)]));
    rng
}

/// A stream for swarm-wide draws (topology, batch tables) that belong to no robot.
pub fn scenario_rng(seed: u64, tag: u64) -> ChaCha8Rng {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(hash_words(&[Purpose::Scenario as u64, tag, u64::MAX]));
    rng
}

/// Counter-based draws for one directed link at one tick on one channel.
#[derive(Clone, Copy, Debug)]
pub struct LinkDraw {
    key: u64,
}

impl LinkDraw {
    pub fn new(seed: u64, tick: u64, sender: u32, receiver: u32, channel: u8) -> Self {
        Self {
            key: hash_words(&[
                seed,
                tick,
                u64::from(sender),
                u64::from(receiver),
                u64::from(channel),
            ]),
        }
    }

    /// The k-th 64-bit word of this link's stream.
    #[inline]
    pub fn word(&self, k: u64) -> u64 {
        mix64(self.key ^ mix64(k))
    }

    /// The k-th uniform draw in [0, 1), with 53 random bits.
    #[inline]
    pub fn uniform(&self, k: u64) -> f64 {
        (self.word(k) >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::Rng;

    #[test]
    fn robot_streams_are_reproducible_and_distinct() {
        let a: Vec<u64> = robot_rng(7, 3, Purpose::Controller)
            .random_iter()
            .take(4)
            .collect();
        let b: Vec<u64> = robot_rng(7, 3, Purpose::Controller)
            .random_iter()
            .take(4)
            .collect();
        let c: Vec<u64> = robot_rng(7, 4, Purpose::Controller)
            .random_iter()
            .take(4)
            .collect();
        let d: Vec<u64> = robot_rng(7, 3, Purpose::Initial)
            .random_iter()
            .take(4)
            .collect();
        assert_eq!(a, b);
        assert_ne!(a, c);
        assert_ne!(a, d);
    }

    #[test]
    fn link_draws_are_uniform_and_order_free() {
        let n = 200_000u64;
        let mut sum = 0.0;
        let mut below = 0u64;
        for t in 0..n {
            let u = LinkDraw::new(1, t, 2, 3, 0).uniform(0);
            assert!((0.0..1.0).contains(&u));
            sum += u;
            if u < 0.1 {
                below += 1;
            }
        }
        let mean = sum / n as f64;
        assert!((mean - 0.5).abs() < 0.005, "mean {mean}");
        let frac = below as f64 / n as f64;
        assert!((frac - 0.1).abs() < 0.003, "P(u<0.1) = {frac}");
        // the same tuple gives the same draw whenever it is evaluated
        assert_eq!(
            LinkDraw::new(9, 5, 1, 2, 1).word(3),
            LinkDraw::new(9, 5, 1, 2, 1).word(3)
        );
        assert_ne!(
            LinkDraw::new(9, 5, 1, 2, 1).word(3),
            LinkDraw::new(9, 5, 2, 1, 1).word(3)
        );
    }
}
