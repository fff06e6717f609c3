//! Range lists from candidate lists with a skin (Verlet lists, as molecular dynamics keeps
//! them): the grid's pair search runs at R_com + skin only now and then, and each tick keeps
//! of every robot's candidates those within R_com. The same lists as a search at R_com every
//! tick, bit for bit, whatever the motion:
//!
//! - a pair within R_com now was within R_com + (the two robots' displacements since the
//!   search) then, so it is among the candidates while every alive robot has moved less than
//!   half the skin since the search (checked every tick, with a margin for rounding; the
//!   search runs again as soon as one has moved further, or the alive robots, their number,
//!   the radius or the dimension changed, or a displacement is not finite);
//! - the test of a candidate is the grid's own (‖q − p‖² as dx² + dy² + dz² ≤ R², symmetric
//!   in p and q), and filtering an ascending list leaves it ascending.
//!
//! A range-only, fault-free tick (the usual radial one) does not build the filtered lists: the
//! medium takes the candidates (`Verlet::lists_or_candidates`, `Verlet::candidates`) and tests each
//! candidate's distance (`within`) while it fills the inboxes, one pass instead of two
//! (session 12: −2.4 % instructions at 100 robots, `tests/medium.rs` checks the inboxes
//! against brute force).
//!
//! What it saves: at 10,000 robots the grid's rebuild, its half-stencil search and the
//! transpose that orders the lists were half of routing (docs/benchmarks.md, session 11); the
//! filter is one pass over each robot's candidates ((1 + skin)² ≈ 1.6 times its neighbours in
//! 2D), in id order, on the threads in a parallel tick.

use crate::grid::{Grid, NeighbourLists};
use swarmseg_core::Vec3;

/// The skin, as a fraction of the radius: candidates within R (1 + `SKIN`). Larger keeps the
/// candidates longer but makes more of them ((1 + s)² as many in 2D).
pub const SKIN: f64 = 0.25;

/// Of the half skin a robot may move before the search runs again, the part used: the rest
/// absorbs rounding in the displacement and distance arithmetic.
const MARGIN: f64 = 0.9;

/// Candidate lists and what they were searched on (see the module docs).
#[derive(Debug, Default)]
pub struct Verlet {
    grid: Grid,
    candidates: NeighbourLists,
    /// Positions and alive robots at the last search.
    anchor: Vec<Vec3>,
    alive: Vec<bool>,
    radius: f64,
    three_d: bool,
    valid: bool,
    /// Calls of [`Verlet::lists`] so far, and the call of the last search.
    calls: u64,
    searched_at: u64,
    /// Until this call, the lists come straight from a search at the radius (no candidates):
    /// set when candidates lasted a single tick (a robot that moves half the skin each tick,
    /// as the fast outer circles of a swarm of a thousand groups do), for `backoff` calls,
    /// doubled each time it happens again.
    direct_until: u64,
    backoff: u64,
    /// Searches with the skin run since the start (for the benchmarks and the tests).
    pub searches: u64,
}

/// The first and the longest stretch of calls without candidates ([`Verlet`]'s
/// `direct_until`).
const BACKOFF: (u64, u64) = (16, 1024);

impl Verlet {
    /// The range lists of `positions` (robots with `alive[i]` only) within `radius`: what
    /// [`Grid::neighbour_lists`] gives after a rebuild on them, into `out`. `parallel`: the
    /// search and the filter on rayon's threads (the same lists).
    pub fn lists(
        &mut self,
        positions: &[Vec3],
        alive: &[bool],
        radius: f64,
        three_d: bool,
        parallel: bool,
        out: &mut NeighbourLists,
    ) {
        if !self.lists_or_candidates(positions, alive, radius, three_d, parallel, out) {
            return;
        }
        let keep = within(positions, radius);
        let cand = &self.candidates;
        if parallel {
            out.filter_parallel(cand, keep);
        } else {
            out.filter(cand, keep);
        }
    }

    /// The first half of [`Verlet::lists`]: false when this call's lists come straight from a
    /// search at the radius (then they are in `out`), true when they are the
    /// [`Verlet::candidates`] kept by [`within`] (searched again first if they no longer hold
    /// every pair; `out` untouched). A caller may then filter the candidates itself (the
    /// medium does, while it fills the inboxes).
    pub(crate) fn lists_or_candidates(
        &mut self,
        positions: &[Vec3],
        alive: &[bool],
        radius: f64,
        three_d: bool,
        parallel: bool,
        out: &mut NeighbourLists,
    ) -> bool {
        self.calls += 1;
        let mut direct = self.calls < self.direct_until;
        if !direct && !self.still_valid(positions, alive, radius, three_d) {
            if self.valid && self.calls - self.searched_at <= 1 {
                // the candidates of the last tick's search are spent already: the search with
                // a skin does not pay here for a while
                self.backoff = (2 * self.backoff).clamp(BACKOFF.0, BACKOFF.1);
                self.direct_until = self.calls + self.backoff;
                self.valid = false;
                direct = true;
            } else {
                self.search(positions, alive, radius, three_d, parallel);
            }
        } else if !direct && self.calls - self.searched_at >= BACKOFF.0 {
            self.backoff = 0;
        }
        if direct {
            let grid = &mut self.grid;
            grid_lists(grid, positions, alive, radius, three_d, parallel, out);
        }
        !direct
    }

    /// The candidate lists of the last search (see [`Verlet::lists_or_candidates`]).
    pub(crate) fn candidates(&self) -> &NeighbourLists {
        &self.candidates
    }

    /// Whether the candidates still hold every pair within `radius` (see the module docs).
    fn still_valid(&self, positions: &[Vec3], alive: &[bool], radius: f64, three_d: bool) -> bool {
        if !self.valid
            || radius.to_bits() != self.radius.to_bits()
            || three_d != self.three_d
            || positions.len() != self.anchor.len()
            || alive != &self.alive[..]
        {
            return false;
        }
        let limit = MARGIN * SKIN * radius / 2.0;
        let limit2 = limit * limit;
        positions
            .iter()
            .zip(&self.anchor)
            .zip(alive)
            // NaN compares false: a position that is not finite searches again
            .all(|((p, a), &on)| !on || (p - a).norm_squared() <= limit2)
    }

    fn search(
        &mut self,
        positions: &[Vec3],
        alive: &[bool],
        radius: f64,
        three_d: bool,
        parallel: bool,
    ) {
        let wide = radius * (1.0 + SKIN);
        let (grid, candidates) = (&mut self.grid, &mut self.candidates);
        grid_lists(grid, positions, alive, wide, three_d, parallel, candidates);
        self.anchor.clear();
        self.anchor.extend_from_slice(positions);
        self.alive.clear();
        self.alive.extend_from_slice(alive);
        self.radius = radius;
        self.three_d = three_d;
        // a radius that is not finite (or a skin that rounds away) is searched every tick
        self.valid = wide.is_finite() && wide > radius;
        self.searched_at = self.calls;
        self.searches += 1;
    }
}

/// Whether candidate j is in robot i's list within `radius`: the grid's own test
/// ([`in_range`]).
#[inline]
pub(crate) fn within(positions: &[Vec3], radius: f64) -> impl Fn(usize, u32) -> bool + Sync + '_ {
    let r2 = radius * radius;
    move |i: usize, j: u32| in_range(positions[i], positions[j as usize], r2)
}

/// Whether q is within √r2 of p as the grid tests it: ‖q − p‖² as dx² + dy² + dz² ≤ r2
/// (symmetric in p and q).
#[inline(always)]
pub(crate) fn in_range(p: Vec3, q: Vec3, r2: f64) -> bool {
    let (dx, dy, dz) = (q.x - p.x, q.y - p.y, q.z - p.z);
    dx * dx + dy * dy + dz * dz <= r2
}

/// The lists within `radius` from `grid` rebuilt on `positions` (cells of `radius`): the
/// candidates at R_com × (1 + [`SKIN`]), or the lists themselves straight from the search.
fn grid_lists(
    grid: &mut Grid,
    positions: &[Vec3],
    alive: &[bool],
    radius: f64,
    three_d: bool,
    parallel: bool,
    out: &mut NeighbourLists,
) {
    if parallel {
        grid.rebuild_parallel(positions, alive, radius, three_d);
    } else {
        grid.rebuild(positions, alive, radius, three_d);
    }
    if parallel {
        grid.neighbour_lists_parallel(radius, out);
    } else {
        grid.neighbour_lists(radius, out);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    fn lists_of(l: &NeighbourLists, n: usize) -> Vec<Vec<u32>> {
        (0..n).map(|i| l.of(i).to_vec()).collect()
    }

    /// Every tick the lists equal a fresh search at the radius: slow drift (the candidates
    /// last), a robot that jumps (searched again), robots dying, a radius change, 2D and 3D,
    /// serially and on the threads; and the candidates do last across ticks of slow drift.
    #[test]
    fn verlet_lists_equal_a_fresh_search_every_tick() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(17);
        for (three_d, parallel) in [(false, false), (false, true), (true, false), (true, true)] {
            let n = 400;
            let mut p: Vec<Vec3> = (0..n)
                .map(|_| {
                    Vec3::new(
                        rng.random_range(-30.0..30.0),
                        rng.random_range(-30.0..30.0),
                        if three_d {
                            rng.random_range(-10.0..10.0)
                        } else {
                            0.0
                        },
                    )
                })
                .collect();
            let mut alive = vec![true; n];
            let mut v = Verlet::default();
            let (mut out, mut want) = (NeighbourLists::default(), NeighbourLists::default());
            let mut grid = Grid::default();
            let mut radius = 5.0;
            for tick in 0..200 {
                for q in &mut p {
                    q.x += rng.random_range(-0.05..0.05);
                    q.y += rng.random_range(-0.05..0.05);
                    if three_d {
                        q.z += rng.random_range(-0.05..0.05);
                    }
                }
                if tick % 37 == 3 {
                    p[7] = Vec3::new(rng.random_range(-30.0..30.0), 0.0, 0.0); // a jump
                }
                if tick % 50 == 10 {
                    alive[rng.random_range(0..n)] = false;
                }
                if tick == 120 {
                    radius = 4.0;
                }
                v.lists(&p, &alive, radius, three_d, parallel, &mut out);
                grid.rebuild(&p, &alive, radius, three_d);
                grid.neighbour_lists(radius, &mut want);
                assert_eq!(lists_of(&out, n), lists_of(&want, n), "tick {tick}");
            }
            // slow drift: the candidates last ~10 ticks here (a search each tick would be 200)
            assert!(v.searches < 60, "{} searches in 200 ticks", v.searches);
        }
    }

    /// A swarm where one robot moves half the skin every tick: the candidates last one tick,
    /// so the lists come straight from the search at the radius for a while (and are still
    /// right); robots that are not finite search every tick.
    #[test]
    fn fast_movers_and_non_finite_positions_give_the_fresh_lists() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let n = 200;
        let mut p: Vec<Vec3> = (0..n)
            .map(|_| {
                Vec3::new(
                    rng.random_range(-20.0..20.0),
                    rng.random_range(-20.0..20.0),
                    0.0,
                )
            })
            .collect();
        let alive = vec![true; n];
        let mut v = Verlet::default();
        let (mut out, mut want) = (NeighbourLists::default(), NeighbourLists::default());
        let mut grid = Grid::default();
        for tick in 0..100 {
            p[0].x += 1.0; // 1 m a tick, more than half of the 1.25 m skin
            if tick == 60 {
                p[5] = Vec3::new(f64::NAN, 0.0, 0.0);
            }
            v.lists(&p, &alive, 5.0, false, false, &mut out);
            grid.rebuild(&p, &alive, 5.0, false);
            grid.neighbour_lists(5.0, &mut want);
            assert_eq!(lists_of(&out, n), lists_of(&want, n), "tick {tick}");
        }
        assert!(
            v.searches < 20,
            "{} searches: the backoff did not hold",
            v.searches
        );
    }
}
