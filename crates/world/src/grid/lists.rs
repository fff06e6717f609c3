//! Every robot's range neighbours at once: [`NeighbourLists`], filled by the grid's half
//! stencil ([`Grid::neighbour_lists`]) and put in ascending order by a transpose, or, for at
//! most [`ALL_PAIRS_UP_TO`] robots, by testing every pair without a grid
//! ([`NeighbourLists::all_pairs`]); and a list of candidates filtered by distance into the
//! lists of a tick ([`NeighbourLists::filter`], for `crate::verlet`).

#[cfg(doc)]
use super::Grid;
use super::prefix_sums;
use swarmseg_core::Vec3;

/// What [`NeighbourLists::all_pairs`] tests: the robots' coordinates side by side, which
/// robots are included (bit j for robot j), the squared radius, and whether every robot is
/// in the plane z = 0 (then z is left out).
struct PairTest<'a> {
    xs: &'a [f64],
    ys: &'a [f64],
    zs: &'a [f64],
    inc: u64,
    r2: f64,
    flat: bool,
}

/// [`NeighbourLists::all_pairs`]'s rows: bit j of `bits[i]` set iff robots i ≠ j are both
/// included and within √r2. On a processor with AVX2 the same code compiled for it (four
/// robots a step instead of two; the same IEEE operations, so the same bits).
fn pair_rows(t: &PairTest, bits: &mut [u64]) {
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx2") {
        #[target_feature(enable = "avx2")]
        unsafe fn avx2(t: &PairTest, bits: &mut [u64]) {
            pair_rows_any(t, bits)
        }
        // SAFETY: the processor has AVX2 (checked just above)
        unsafe { avx2(t, bits) };
        return;
    }
    pair_rows_any(t, bits)
}

#[inline(always)]
fn pair_rows_any(t: &PairTest, bits: &mut [u64]) {
    let (xs, ys, zs, r2) = (t.xs, t.ys, t.zs, t.r2);
    for i in 0..xs.len() {
        if t.inc >> i & 1 == 0 {
            continue;
        }
        let (px, py, pz) = (xs[i], ys[i], zs[i]);
        let mut row = 0u64;
        if t.flat {
            for (j, (&x, &y)) in xs.iter().zip(ys).enumerate() {
                let (dx, dy) = (x - px, y - py);
                row |= u64::from(dx * dx + dy * dy <= r2) << j;
            }
        } else {
            for (j, ((&x, &y), &z)) in xs.iter().zip(ys).zip(zs).enumerate() {
                let (dx, dy, dz) = (x - px, y - py, z - pz);
                row |= u64::from(dx * dx + dy * dy + dz * dz <= r2) << j;
            }
        }
        bits[i] = row & t.inc & !(1u64 << i);
    }
}

/// Every robot's range neighbours at once ([`Grid::neighbour_lists`]): robot i's list is what
/// [`Grid::within`] gives for i (ascending ids). The buffers keep their capacity.
#[derive(Debug, Default, Clone)]
pub struct NeighbourLists {
    /// start[i]..start[i + 1] is robot i's slice of `ids`.
    pub(super) start: Vec<u32>,
    pub(super) ids: Vec<u32>,
    /// Scratch: the pairs found, each once, and the lists before the transpose that sorts them.
    pub(super) pairs: Vec<(u32, u32)>,
    unsorted: Vec<u32>,
    cursor: Vec<u32>,
    /// Scratch of [`NeighbourLists::all_pairs`]: one bit row of `words` words per robot.
    bits: Vec<u64>,
    /// Scratch of [`Grid::neighbour_lists_parallel`]: each chunk's pairs.
    pub(super) chunk_pairs: Vec<Vec<(u32, u32)>>,
    /// Scratch of [`NeighbourLists::filter_parallel`]: each chunk's lists and where each
    /// robot's ends in them.
    chunk_lists: Vec<(Vec<u32>, Vec<u32>)>,
}

/// Up to this many robots, [`NeighbourLists::all_pairs`] (every pair tested once, no grid)
/// beats rebuilding the grid and its half stencil: the fixed cost of the grid (the box of
/// cells, its prefix sums, the pair scratch and the transpose) dominates a small swarm's tick.
/// 64 (one `u64` row per robot) measured better than 40 (the grid from 41 robots) and than 128
/// (`u128` rows) on the cells of `swarmseg batch fig-5-18` (2–100 robots, `fig518_ticks`,
/// docs/benchmarks.md, session 8).
pub const ALL_PAIRS_UP_TO: usize = 64;

impl NeighbourLists {
    /// Robot i's neighbours, ascending ids.
    #[inline]
    pub fn of(&self, i: usize) -> &[u32] {
        &self.ids[self.start[i] as usize..self.start[i + 1] as usize]
    }

    /// The lists [`Grid::neighbour_lists`] gives after a [`Grid::rebuild`] on (`positions`,
    /// `include`) with a cell ≥ `radius`, without a grid, for at most [`ALL_PAIRS_UP_TO`] = 64
    /// robots: each robot's 64-bit row from a test against every robot, the grid's test bit
    /// for bit (‖q − p‖² as dx² + dy² + dz² ≤ r², symmetric in p and q, so both rows of a
    /// pair agree); each row, read from its lowest bit, is the ascending list. Branch-free and
    /// store-free in the pair loop (a hit is a bit, not a jump: the hits of a small swarm are a
    /// coin toss), which the compiler runs two robots at a time, four with AVX2
    /// (`pair_rows`): twice the tests of a half-matrix walk that wrote the other robot's
    /// row each time, and less time (the `fig518_ticks` cells, medians of 7: 1.97 → 1.89 s
    /// two at a time, then 2.06 → 1.93 s with AVX2; session 14).
    pub fn all_pairs(&mut self, positions: &[Vec3], include: &[bool], radius: f64) {
        self.all_pair_rows(positions, include, radius);
        self.lists_from_rows();
    }

    /// The first half of [`NeighbourLists::all_pairs`]: only the rows ([`NeighbourLists::rows`]),
    /// the lists left as they were until [`NeighbourLists::lists_from_rows`]. A range-only
    /// tick of a small swarm fills its inboxes from the rows (the medium), and the lists are
    /// made only if something asks for them.
    pub(crate) fn all_pair_rows(&mut self, positions: &[Vec3], include: &[bool], radius: f64) {
        let n = positions.len();
        assert!(n <= ALL_PAIRS_UP_TO, "all_pairs of {n} robots");
        let r2 = radius * radius;
        let mut inc = 0u64;
        for (j, &b) in include.iter().enumerate() {
            inc |= u64::from(b) << j;
        }
        // coordinates side by side; each row from every other robot (each pair twice, the
        // test symmetric bit for bit), a hit a bit and no store in the loop
        let (mut xs, mut ys, mut zs) = (
            [0.0; ALL_PAIRS_UP_TO],
            [0.0; ALL_PAIRS_UP_TO],
            [0.0; ALL_PAIRS_UP_TO],
        );
        for (k, p) in positions.iter().enumerate() {
            (xs[k], ys[k], zs[k]) = (p.x, p.y, p.z);
        }
        let (xs, ys, zs) = (&xs[..n], &ys[..n], &zs[..n]);
        // all in the plane z = 0: dz² = 0 and d² + 0 = d² (d² ≥ 0 or NaN), so the test
        // without z is the same test
        let flat = zs.iter().all(|&z| z == 0.0);
        self.bits.clear();
        self.bits.resize(n, 0);
        let bits = &mut self.bits[..];
        let test = PairTest {
            xs,
            ys,
            zs,
            inc,
            r2,
            flat,
        };
        pair_rows(&test, bits);
    }

    /// Bit j of `rows()[i]` set iff j is in robot i's list, from the last
    /// [`NeighbourLists::all_pair_rows`].
    pub(crate) fn rows(&self) -> &[u64] {
        &self.bits
    }

    /// The lists from the rows of the last [`NeighbourLists::all_pair_rows`]: each row read
    /// from its lowest bit, the ascending list.
    pub(crate) fn lists_from_rows(&mut self) {
        self.start.clear();
        self.start.push(0);
        self.ids.clear();
        for &row in self.bits.iter() {
            let mut b = row;
            while b != 0 {
                self.ids.push(b.trailing_zeros());
                b &= b - 1;
            }
            self.start.push(self.ids.len() as u32);
        }
    }
}

impl NeighbourLists {
    /// Robot i's list: the entries j of `from`'s list of i with `keep(i, j)`, in its order.
    pub(crate) fn filter(&mut self, from: &NeighbourLists, keep: impl Fn(usize, u32) -> bool) {
        self.ids.clear();
        self.start.clear();
        self.start.push(0);
        let n = from.start.len().saturating_sub(1);
        from.kept(0..n, &keep, &mut self.ids, &mut self.start);
    }

    /// [`NeighbourLists::filter`] in chunks of robots on rayon's threads, joined in robot
    /// order: the same lists.
    pub(crate) fn filter_parallel(
        &mut self,
        from: &NeighbourLists,
        keep: impl Fn(usize, u32) -> bool + Sync,
    ) {
        use rayon::prelude::*;
        let n = from.start.len().saturating_sub(1);
        let chunk = n.div_ceil(4 * rayon::current_num_threads()).max(256);
        self.chunk_lists
            .resize_with(n.div_ceil(chunk), Default::default);
        self.chunk_lists
            .par_iter_mut()
            .enumerate()
            .for_each(|(k, (ids, ends))| {
                ids.clear();
                ends.clear();
                from.kept(k * chunk..((k + 1) * chunk).min(n), &keep, ids, ends);
            });
        self.ids.clear();
        self.start.clear();
        self.start.push(0);
        for (ids, ends) in &self.chunk_lists {
            let at = self.ids.len() as u32;
            self.ids.extend_from_slice(ids);
            self.start.extend(ends.iter().map(|e| at + e));
        }
    }

    /// For each robot i of `robots`, the entries j of its list with `keep(i, j)` appended to
    /// `ids`, then `ids.len()` to `ends` (a plain loop: `extend` over a `filter` measured 3 %
    /// more instructions per tick at 100 robots).
    #[inline]
    fn kept(
        &self,
        robots: std::ops::Range<usize>,
        keep: &impl Fn(usize, u32) -> bool,
        ids: &mut Vec<u32>,
        ends: &mut Vec<u32>,
    ) {
        for i in robots {
            for &j in self.of(i) {
                if keep(i, j) {
                    ids.push(j);
                }
            }
            ends.push(ids.len() as u32);
        }
    }

    /// The lists of `n` robots from `pairs` (each pair once, any order), ascending.
    pub(super) fn transpose(&mut self, n: usize) {
        let out = self;
        out.start.clear();
        out.start.resize(n + 1, 0);
        out.ids.clear();
        let pairs = &out.pairs;
        // counts per robot, then each pair into both lists (unsorted), then the transpose:
        // walking senders s in ascending order and appending s to each of its neighbours'
        // lists leaves every list ascending
        let start = &mut out.start[..];
        for &(a, b) in pairs.iter() {
            start[a as usize + 1] += 1;
            start[b as usize + 1] += 1;
        }
        prefix_sums(start);
        let total = start[n] as usize;
        out.unsorted.clear();
        out.unsorted.resize(total, 0);
        out.cursor.clear();
        out.cursor.extend_from_slice(&start[..n]);
        let (unsorted, cursor) = (&mut out.unsorted[..], &mut out.cursor[..]);
        for &(a, b) in pairs.iter() {
            let ca = &mut cursor[a as usize];
            unsorted[*ca as usize] = b;
            *ca += 1;
            let cb = &mut cursor[b as usize];
            unsorted[*cb as usize] = a;
            *cb += 1;
        }
        out.ids.resize(total, 0);
        cursor.copy_from_slice(&start[..n]);
        let list = &mut out.ids[..];
        for s in 0..n {
            for &r in &unsorted[start[s] as usize..start[s + 1] as usize] {
                let c = &mut cursor[r as usize];
                list[*c as usize] = s as u32;
                *c += 1;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::grid::tests::scattered;
    use rand::{Rng, SeedableRng};

    /// all_pairs' rows as compiled for AVX2 (where the processor has it) and as compiled for
    /// the baseline: the same bits, on positions with ties exactly R_com apart, far and
    /// non-finite ones, in 2D and 3D.
    #[test]
    fn pair_rows_are_the_same_bits_however_compiled() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(23);
        for round in 0..400 {
            let n = rng.random_range(1..=ALL_PAIRS_UP_TO);
            let three_d = round % 2 == 1;
            let spread = rng.random_range(1.0..20.0);
            let mut pos = scattered(&mut rng, n, spread, three_d);
            if round % 3 == 0 {
                for p in &mut pos {
                    *p = (*p / 2.5).map(f64::round) * 2.5; // pairs exactly 5 apart
                }
            }
            if round % 7 == 0 {
                pos[0].x = f64::NAN;
                pos[n - 1] = Vec3::new(1e300, -1e300, 0.0);
            }
            let xs: Vec<f64> = pos.iter().map(|p| p.x).collect();
            let ys: Vec<f64> = pos.iter().map(|p| p.y).collect();
            let zs: Vec<f64> = pos.iter().map(|p| p.z).collect();
            let include: Vec<bool> = (0..n).map(|_| rng.random_bool(0.9)).collect();
            let inc = include
                .iter()
                .enumerate()
                .fold(0u64, |m, (j, &b)| m | (u64::from(b) << j));
            let test = PairTest {
                xs: &xs,
                ys: &ys,
                zs: &zs,
                inc,
                r2: 25.0,
                flat: !three_d,
            };
            let (mut a, mut b) = (vec![0u64; n], vec![0u64; n]);
            pair_rows(&test, &mut a);
            pair_rows_any(&test, &mut b);
            assert_eq!(a, b, "round {round}");
        }
    }
}
