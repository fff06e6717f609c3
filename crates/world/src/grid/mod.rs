//! A spatial hash grid for range queries (ARCHITECTURE.md: "the world finds neighbours with a
//! spatial grid, not O(N²)"), in the spirit of ARGoS's range-and-bearing medium.
//!
//! Cells are cubes of side R_com. Cell coordinates are hashed into a table of 2^k buckets
//! (2^k ≥ 2N), filled by a counting sort, so memory is O(N) however far robots wander and a
//! rebuild allocates nothing once the buffers have grown. The "hash" wraps the cells onto a
//! torus of 2^k buckets shaped like the swarm's box (the low bits of each cell coordinate side
//! by side, `wrap_cell`), so neighbouring cells are neighbouring buckets: since session 9,
//! when a mixing hash made every cell of a query a cache miss (cachegrind of 10,000 spread-out
//! robots: the range lists' D1 read misses 14.1 M → 2.2 M). A query visits the 3×3 (2D) or
//! 3×3×3 (3D) cells around the receiver; two cells that share a bucket are visited once, and
//! every candidate is checked against the exact distance, so collisions cost time, never
//! correctness.
//!
//! When the occupied cells fit in a dense box of at most 4N + 64 cells (the usual case: a swarm
//! is compact), the grid indexes that box directly instead of hashing: the three cells of a row
//! are then adjacent buckets, so a 2D query is three contiguous scans, with no hashing and no
//! de-duplication. Robots far apart fall back to hashing.

use swarmseg_core::Vec3;

mod lists;
pub use lists::{ALL_PAIRS_UP_TO, NeighbourLists};

#[derive(Debug, Default, Clone)]
pub struct Grid {
    cell: f64,
    three_d: bool,
    bucket_of: Vec<u32>,
    start: Vec<u32>,
    ids: Vec<u32>,
    /// Positions in bucket order, next to `ids` (contiguous scans in `within`).
    pts: Vec<Vec3>,
    /// Cells in bucket order, next to `ids` (a hashed bucket may mix cells: the half stencil of
    /// [`Grid::neighbour_lists`] keeps only the cell it asked for).
    bcells: Vec<[i64; 3]>,
    cursor: Vec<u32>,
    /// Each robot's cell (the cell coordinates of `rebuild`, zeros for a robot left out).
    cells: Vec<[i64; 3]>,
    /// Hashed mode: bits of the bucket torus per axis ([`wrap_cell`]).
    bits: [u32; 3],
    /// Dense mode: origin cell and extent of the box, in cells.
    dense: Option<Dense>,
}

#[derive(Debug, Clone, Copy)]
struct Dense {
    x0: i64,
    y0: i64,
    z0: i64,
    w: i64,
    h: i64,
    d: i64,
}

impl Dense {
    #[inline]
    fn bucket(&self, cx: i64, cy: i64, cz: i64) -> u32 {
        ((cx - self.x0) + self.w * ((cy - self.y0) + self.h * (cz - self.z0))) as u32
    }
}

/// Cell coordinates are clamped to ±2^60, so that a neighbour cell (±1) and a box extent
/// never overflow however small the cell or far the robot (a clamped robot shares the edge
/// cell with others; the exact distance check keeps the answer right). Clamping is monotone
/// and never separates two points closer than a cell, so no neighbour is lost. NaN maps to 0.
const CELL_LIMIT: f64 = (1u64 << 60) as f64;

/// ⌊x / cell⌋, clamped. Bit for bit `(x / cell).floor().clamp(..) as i64`, without the libm
/// call in the usual case: below 2^52 in magnitude a truncating cast is exact, and stepping
/// down one where it rounded up gives the floor (NaN and huge values take the `floor` path).
#[inline]
pub(crate) fn cell_coord(x: f64, cell: f64) -> i64 {
    let v = x / cell;
    if v.abs() < 4_503_599_627_370_496.0 {
        let t = v as i64;
        t - i64::from((t as f64) > v)
    } else {
        v.floor().clamp(-CELL_LIMIT, CELL_LIMIT) as i64
    }
}

/// The bucket of a cell in a hashed grid: the cell coordinates wrapped onto a torus of
/// 2^bx × 2^by (× 2^bz) buckets, low bits of each coordinate side by side — so cells next to
/// each other are buckets next to each other (a query's cells are near in memory), and cells
/// a whole period apart share a bucket (told apart by the cell kept beside each robot).
#[inline]
fn wrap_cell(cx: i64, cy: i64, cz: i64, bits: [u32; 3]) -> u32 {
    let [bx, by, bz] = bits;
    let x = (cx as u64) & ((1u64 << bx) - 1);
    let y = (cy as u64) & ((1u64 << by) - 1);
    let z = (cz as u64) & ((1u64 << bz) - 1);
    (x | (y << bx) | (z << (bx + by))) as u32
}

/// Bits of the torus per axis for 2^k buckets over a box of w × h × d cells: its shape
/// followed as far as 2^k allows, at least 4 buckets along x and y (so that a query's three
/// cells of a row never wrap onto one another) when 2^k ≥ 16.
fn wrap_bits(k: u32, w: i64, h: i64, d: i64, three_d: bool) -> [u32; 3] {
    let lg = |v: i64| (v.max(1) as f64).log2();
    if three_d {
        let bz = ((k as f64 + 2.0 * lg(d) - lg(w) - lg(h)) / 3.0)
            .round()
            .clamp(0.0, k.saturating_sub(4) as f64) as u32;
        let rest = k - bz;
        let bx = ((rest as f64 + lg(w) - lg(h)) / 2.0)
            .round()
            .clamp(2.0, rest.saturating_sub(2).max(2) as f64) as u32;
        [bx.min(rest), rest - bx.min(rest), bz]
    } else {
        let bx = ((k as f64 + lg(w) - lg(h)) / 2.0)
            .round()
            .clamp(2.0, k.saturating_sub(2).max(2) as f64) as u32;
        [bx.min(k), k - bx.min(k), 0]
    }
}

impl Grid {
    /// Index `positions`; `include[i] = false` leaves robot i out of every query result.
    pub fn rebuild(&mut self, positions: &[Vec3], include: &[bool], cell: f64, three_d: bool) {
        self.build(positions, include, cell, three_d, false);
    }

    /// [`Grid::rebuild`] on rayon's threads: the cells and buckets in chunks of robots, the
    /// counting sort's count and fill in ranges of buckets (each range's robots land in one
    /// contiguous run of the index, ascending ids within a bucket as one thread leaves them).
    /// The same grid, field for field (tested).
    pub fn rebuild_parallel(
        &mut self,
        positions: &[Vec3],
        include: &[bool],
        cell: f64,
        three_d: bool,
    ) {
        self.build(positions, include, cell, three_d, true);
    }

    fn build(
        &mut self,
        positions: &[Vec3],
        include: &[bool],
        cell: f64,
        three_d: bool,
        parallel: bool,
    ) {
        use rayon::prelude::*;
        let n = positions.len();
        self.cell = cell;
        self.three_d = three_d;
        // each robot's cell, and the occupied box in cells
        let span = |cells: &mut [[i64; 3]], pos: &[Vec3], inc: &[bool]| {
            let (mut lo, mut hi) = ([i64::MAX; 3], [i64::MIN; 3]);
            for ((c, p), &on) in cells.iter_mut().zip(pos).zip(inc) {
                if on {
                    *c = [
                        cell_coord(p.x, cell),
                        cell_coord(p.y, cell),
                        if three_d { cell_coord(p.z, cell) } else { 0 },
                    ];
                    for k in 0..3 {
                        lo[k] = lo[k].min(c[k]);
                        hi[k] = hi[k].max(c[k]);
                    }
                } else {
                    *c = [0; 3];
                }
            }
            (lo, hi)
        };
        self.cells.clear();
        self.cells.resize(n, [0; 3]);
        let (lo, hi) = if parallel {
            let widest = |(la, ha): ([i64; 3], [i64; 3]), (lb, hb): ([i64; 3], [i64; 3])| {
                (
                    std::array::from_fn(|k| la[k].min(lb[k])),
                    std::array::from_fn(|k| ha[k].max(hb[k])),
                )
            };
            self.cells
                .par_chunks_mut(ROBOT_CHUNK)
                .zip(positions.par_chunks(ROBOT_CHUNK))
                .zip(include.par_chunks(ROBOT_CHUNK))
                .map(|((c, p), inc)| span(c, p, inc))
                .reduce(|| ([i64::MAX; 3], [i64::MIN; 3]), widest)
        } else {
            span(&mut self.cells, positions, include)
        };
        let extent = |k: usize| {
            if hi[k] >= lo[k] {
                // cell coordinates saturate for huge positions: never overflow the extent
                hi[k]
                    .checked_sub(lo[k])
                    .map_or(i64::MAX, |e| e.saturating_add(1))
            } else {
                1
            }
        };
        let (w, h, d) = (extent(0), extent(1), extent(2));
        let dense_cells = w.saturating_mul(h).saturating_mul(d);
        self.dense = if dense_cells <= 4 * n as i64 + 64 {
            Some(Dense {
                x0: lo[0].min(hi[0]),
                y0: lo[1].min(hi[1]),
                z0: lo[2].min(hi[2]),
                w,
                h,
                d,
            })
        } else {
            None
        };
        let buckets = match self.dense {
            Some(_) => dense_cells as usize,
            None => (2 * n).max(16).next_power_of_two(),
        };
        if self.dense.is_none() {
            self.bits = wrap_bits(buckets.trailing_zeros(), w, h, d, three_d);
        }
        let (dense, bits) = (self.dense, self.bits);
        let bucket = move |c: &[i64; 3], on: bool| {
            if !on {
                return u32::MAX;
            }
            let [cx, cy, cz] = *c;
            match &dense {
                Some(g) => g.bucket(cx, cy, cz),
                None => wrap_cell(cx, cy, cz, bits),
            }
        };
        let Grid {
            bucket_of,
            start,
            ids,
            pts,
            bcells,
            cursor,
            cells,
            ..
        } = self;
        bucket_of.clear();
        bucket_of.resize(n, 0);
        start.clear();
        start.resize(buckets + 1, 0);
        // ranges of buckets, one a thread
        let range = buckets.div_ceil(rayon::current_num_threads().max(1)).max(1);
        if parallel {
            bucket_of
                .par_chunks_mut(ROBOT_CHUNK)
                .zip(cells.par_chunks(ROBOT_CHUNK))
                .zip(include.par_chunks(ROBOT_CHUNK))
                .for_each(|((bs, cs), inc)| {
                    for ((b, c), &on) in bs.iter_mut().zip(cs).zip(inc) {
                        *b = bucket(c, on);
                    }
                });
            let bucket_of = &*bucket_of;
            start[1..]
                .par_chunks_mut(range)
                .enumerate()
                .for_each(|(t, counts)| count_range(bucket_of, t * range, counts));
        } else {
            for ((b, c), &on) in bucket_of.iter_mut().zip(cells.iter()).zip(include) {
                *b = bucket(c, on);
            }
            count_range(bucket_of, 0, &mut start[1..]);
        }
        prefix_sums(start);
        let total = start[buckets] as usize;
        ids.clear();
        ids.resize(total, 0);
        pts.clear();
        pts.resize(total, Vec3::zeros());
        bcells.clear();
        bcells.resize(total, [0; 3]);
        cursor.clear();
        cursor.extend_from_slice(&start[..buckets]);
        // stable fill: ids within a bucket stay in ascending order. `first`: the range's first
        // bucket, `at0`: where its run of the index starts
        let fill = |first: usize,
                    at0: u32,
                    cursor: &mut [u32],
                    ids: &mut [u32],
                    pts: &mut [Vec3],
                    bcells: &mut [[i64; 3]]| {
            for (i, &b) in bucket_of.iter().enumerate() {
                if let Some(c) = cursor.get_mut((b as usize).wrapping_sub(first)) {
                    let at = (*c - at0) as usize;
                    ids[at] = i as u32;
                    pts[at] = positions[i];
                    bcells[at] = cells[i];
                    *c += 1;
                }
            }
        };
        if !parallel {
            fill(0, 0, cursor, ids, pts, bcells);
            return;
        }
        let mut runs = Vec::new();
        let (mut ids, mut pts, mut bcells, mut cursor) =
            (&mut ids[..], &mut pts[..], &mut bcells[..], &mut cursor[..]);
        for first in (0..buckets).step_by(range) {
            let last = (first + range).min(buckets);
            let len = (start[last] - start[first]) as usize;
            let (i, rest) = std::mem::take(&mut ids).split_at_mut(len);
            ids = rest;
            let (p, rest) = std::mem::take(&mut pts).split_at_mut(len);
            pts = rest;
            let (c, rest) = std::mem::take(&mut bcells).split_at_mut(len);
            bcells = rest;
            let (k, rest) = std::mem::take(&mut cursor).split_at_mut(last - first);
            cursor = rest;
            runs.push((first, start[first], k, i, p, c));
        }
        runs.into_par_iter()
            .for_each(|(first, at0, k, i, p, c)| fill(first, at0, k, i, p, c));
    }

    /// Push every indexed robot j ≠ `me` with ‖p_j − p‖ ≤ `radius` (radius ≤ cell) into `out`,
    /// in ascending id order.
    pub fn within(&self, positions: &[Vec3], me: usize, radius: f64, out: &mut Vec<u32>) {
        out.clear();
        let p = positions[me];
        let r2 = radius * radius;
        let (cx, cy) = (cell_coord(p.x, self.cell), cell_coord(p.y, self.cell));
        let cz = if self.three_d {
            cell_coord(p.z, self.cell)
        } else {
            0
        };
        if let Some(g) = self.dense {
            // rows of three adjacent cells, clipped to the box: one contiguous scan per row
            let (xa, xb) = ((cx - 1).max(g.x0), (cx + 1).min(g.x0 + g.w - 1));
            for z in (cz - 1).max(g.z0)..=(cz + 1).min(g.z0 + g.d - 1) {
                for y in (cy - 1).max(g.y0)..=(cy + 1).min(g.y0 + g.h - 1) {
                    if xa > xb {
                        continue;
                    }
                    let s = self.start[g.bucket(xa, y, z) as usize] as usize;
                    let e = self.start[g.bucket(xb, y, z) as usize + 1] as usize;
                    for (&j, q) in self.ids[s..e].iter().zip(&self.pts[s..e]) {
                        let (dx, dy, dz) = (q.x - p.x, q.y - p.y, q.z - p.z);
                        if dx * dx + dy * dy + dz * dz <= r2 && j as usize != me {
                            out.push(j);
                        }
                    }
                }
            }
            out.sort_unstable();
            return;
        }
        let zr = if self.three_d { -1..=1 } else { 0..=0 };
        let mut seen = [u32::MAX; 27];
        let mut n_seen = 0;
        for dz in zr {
            for dy in -1..=1 {
                for dx in -1..=1 {
                    let b = wrap_cell(cx + dx, cy + dy, cz + dz, self.bits);
                    if seen[..n_seen].contains(&b) {
                        continue;
                    }
                    seen[n_seen] = b;
                    n_seen += 1;
                    let (s, e) = (
                        self.start[b as usize] as usize,
                        self.start[b as usize + 1] as usize,
                    );
                    for (&j, q) in self.ids[s..e].iter().zip(&self.pts[s..e]) {
                        let (dx, dy, dz) = (q.x - p.x, q.y - p.y, q.z - p.z);
                        if dx * dx + dy * dy + dz * dz <= r2 && j as usize != me {
                            out.push(j);
                        }
                    }
                }
            }
        }
        out.sort_unstable();
    }
}

/// A range of buckets' robot counts (into `counts`, its buckets' entries from `first` on),
/// from every robot's bucket.
fn count_range(bucket_of: &[u32], first: usize, counts: &mut [u32]) {
    for &b in bucket_of {
        // u32::MAX (left out) falls outside every range
        if let Some(c) = counts.get_mut((b as usize).wrapping_sub(first)) {
            *c += 1;
        }
    }
}

/// Robots per task of [`Grid::rebuild_parallel`]'s passes over the robots.
const ROBOT_CHUNK: usize = 2048;

/// Counts into starts: each entry becomes the sum of itself and those before it, the sum
/// carried in a register (`v[k + 1] += v[k]` waits for each store to come back: ~9 % of a
/// 10,000-robot [`Grid::rebuild`]).
#[inline]
fn prefix_sums(v: &mut [u32]) {
    let mut sum = 0u32;
    for x in v {
        sum += *x;
        *x = sum;
    }
}

impl Grid {
    /// Every indexed robot's neighbours within `radius` (≤ the cell) on the positions of the
    /// last [`Grid::rebuild`], into `out`: robot i's list equals [`Grid::within`]'s for i; a
    /// robot left out of the index gets an empty list. Each pair is found once, by a half
    /// stencil, and the distance test is symmetric bit for bit ((a − b)² = (b − a)²); the lists
    /// are then put in ascending order by two counting passes (scatter by robot, then
    /// transpose), with no comparison sort. In a dense 2D grid the half stencil is two
    /// contiguous scans per robot (the rest of its own cell and the next cell of its row, then
    /// the three cells of the next row); otherwise (hashed, or 3D) it is the rest of the robot's
    /// bucket and the buckets of the 4 (2D) or 13 (3D) cells ahead of its own, keeping only
    /// the robots of the cell asked for (a hashed bucket may mix cells).
    pub fn neighbour_lists(&self, radius: f64, out: &mut NeighbourLists) {
        let n = self.bucket_of.len();
        out.pairs.clear();
        let buckets = self.start.len().saturating_sub(1);
        self.pairs_of(radius, 0..buckets, &mut out.pairs);
        out.transpose(n);
    }

    /// [`Grid::neighbour_lists`] with the pair search spread over rayon's threads, in chunks
    /// of buckets (each chunk's pairs in a buffer of its own, then joined in chunk order):
    /// the same pairs, so the same lists, since the transpose orders every list whatever the
    /// order of the pairs.
    pub fn neighbour_lists_parallel(&self, radius: f64, out: &mut NeighbourLists) {
        use rayon::prelude::*;
        let n = self.bucket_of.len();
        out.pairs.clear();
        let buckets = self.start.len().saturating_sub(1);
        let tasks = (4 * rayon::current_num_threads()).max(1);
        let chunk = buckets.div_ceil(tasks).max(64);
        out.chunk_pairs
            .resize_with(buckets.div_ceil(chunk), Vec::new);
        out.chunk_pairs
            .par_iter_mut()
            .enumerate()
            .for_each(|(c, pairs)| {
                pairs.clear();
                self.pairs_of(radius, c * chunk..((c + 1) * chunk).min(buckets), pairs);
            });
        for p in &out.chunk_pairs {
            out.pairs.extend_from_slice(p);
        }
        out.transpose(n);
    }

    /// The least distance ‖p_j − p_i‖ between two indexed robots within `radius` (≤ the
    /// cell) of each other on `positions` (those of the last [`Grid::rebuild`]), or infinity
    /// when no two are: each pair once, by the half stencil of [`Grid::neighbour_lists`]
    /// (`pairs` is scratch). The value a scan of every robot's [`Grid::within`] gives: the same
    /// pairs, and ‖p_j − p_i‖ = ‖p_i − p_j‖ bit for bit.
    pub fn least_pair_distance(
        &self,
        positions: &[Vec3],
        radius: f64,
        pairs: &mut Vec<(u32, u32)>,
    ) -> f64 {
        pairs.clear();
        self.pairs_of(radius, 0..self.start.len().saturating_sub(1), pairs);
        pairs.iter().fold(f64::INFINITY, |best, &(a, b)| {
            best.min((positions[b as usize] - positions[a as usize]).norm())
        })
    }

    /// The pairs whose first robot (in the half stencil's sense) lies in `buckets`.
    fn pairs_of(&self, radius: f64, buckets: std::ops::Range<usize>, pairs: &mut Vec<(u32, u32)>) {
        match self.dense {
            Some(g) if !self.three_d => self.dense_2d_pairs(g, radius, buckets, pairs),
            None if !self.three_d => self.hashed_2d_pairs(radius, buckets, pairs),
            _ => self.stencil_pairs(radius, buckets, pairs),
        }
    }

    /// The pairs within `radius` of a hashed 2D grid, each once: [`Grid::stencil_pairs`]'s
    /// half stencil as two contiguous runs where the torus does not wrap between the cells —
    /// the robots after a in its bucket and the whole next bucket (cells x and x + 1 of row
    /// y), then the three buckets of cells x − 1 … x + 1 of row y + 1 — each robot kept only if
    /// its cell is one of those asked for (a bucket also holds cells a period away, which
    /// never match: a period is ≥ 4 cells). Where the row wraps on the torus, the cells one by
    /// one as `stencil_pairs` does. The same pairs: the transpose orders them anyway. A
    /// 10,000-robot swarm spread over far more cells than 4N (hashed) spent 16 % of its
    /// two-thread tick here (session 12).
    fn hashed_2d_pairs(
        &self,
        radius: f64,
        buckets: std::ops::Range<usize>,
        pairs: &mut Vec<(u32, u32)>,
    ) {
        let r2 = radius * radius;
        let [bx, _, _] = self.bits;
        let mx = (1i64 << bx) - 1;
        let start = &self.start[..];
        let bucket = |x: i64, y: i64| wrap_cell(x, y, 0, self.bits) as usize;
        // the robots at `run` (bucket order) whose cell is in row y at x0 ..= x0 + span
        #[inline(always)]
        fn scan(
            (p, i, r2): (Vec3, u32, f64),
            grid: (&[u32], &[Vec3], &[[i64; 3]]),
            run: std::ops::Range<usize>,
            (x0, y, span): (i64, i64, u64),
            pairs: &mut Vec<(u32, u32)>,
        ) {
            let (ids, pts, cells) = (&grid.0[run.clone()], &grid.1[run.clone()], &grid.2[run]);
            for ((&j, q), c) in ids.iter().zip(pts).zip(cells) {
                let (dx, dy, dz) = (q.x - p.x, q.y - p.y, q.z - p.z);
                if c[1] == y
                    && (c[0].wrapping_sub(x0) as u64) <= span
                    && dx * dx + dy * dy + dz * dz <= r2
                {
                    pairs.push((i, j));
                }
            }
        }
        let grid = (&self.ids[..], &self.pts[..], &self.bcells[..]);
        let cells = |b: usize| start[b] as usize..start[b + 1] as usize;
        for b in buckets {
            for a in cells(b) {
                let me = (self.pts[a], self.ids[a], r2);
                let [x, y, _] = self.bcells[a];
                let xb = x & mx;
                // row y: the rest of a's cell, then cell x + 1
                if xb != mx {
                    let run = a + 1..cells(bucket(x + 1, y)).end;
                    scan(me, grid, run, (x, y, 1), pairs);
                } else {
                    scan(me, grid, a + 1..cells(b).end, (x, y, 0), pairs);
                    scan(me, grid, cells(bucket(x + 1, y)), (x + 1, y, 0), pairs);
                }
                // row y + 1: cells x − 1 ..= x + 1
                if xb != 0 && xb != mx {
                    let run = cells(bucket(x - 1, y + 1)).start..cells(bucket(x + 1, y + 1)).end;
                    scan(me, grid, run, (x - 1, y + 1, 2), pairs);
                } else {
                    for dx in -1..=1 {
                        let run = cells(bucket(x + dx, y + 1));
                        scan(me, grid, run, (x + dx, y + 1, 0), pairs);
                    }
                }
            }
        }
    }

    /// The pairs within `radius` of a hashed or 3D grid, each once: robot a (in bucket order)
    /// against the robots after it in its bucket that share its cell, then against the robots
    /// of each cell ahead of its own (the offsets lexicographically after (0, 0, 0) in (z, y,
    /// x)), looked up by bucket and kept only if they are in that cell. Two cells sharing a
    /// bucket are each asked for, and each keeps only its own robots: no pair twice.
    fn stencil_pairs(
        &self,
        radius: f64,
        buckets: std::ops::Range<usize>,
        pairs: &mut Vec<(u32, u32)>,
    ) {
        const AHEAD_2D: [[i64; 3]; 4] = [[1, 0, 0], [-1, 1, 0], [0, 1, 0], [1, 1, 0]];
        let mut ahead_3d = [[0i64; 3]; 13];
        let mut k = 0;
        for dz in -1..=1i64 {
            for dy in -1..=1i64 {
                for dx in -1..=1i64 {
                    if (dz, dy, dx) > (0, 0, 0) {
                        ahead_3d[k] = [dx, dy, dz];
                        k += 1;
                    }
                }
            }
        }
        let ahead: &[[i64; 3]] = if self.three_d { &ahead_3d } else { &AHEAD_2D };
        let r2 = radius * radius;
        let (start, ids, pts, bcells) = (
            &self.start[..],
            &self.ids[..],
            &self.pts[..],
            &self.bcells[..],
        );
        let bucket = |c: [i64; 3]| -> Option<usize> {
            match &self.dense {
                Some(g) => {
                    let inside = (0..3).all(|k| {
                        let (o, e) = [(g.x0, g.w), (g.y0, g.h), (g.z0, g.d)][k];
                        c[k] >= o && c[k] - o < e
                    });
                    inside.then(|| g.bucket(c[0], c[1], c[2]) as usize)
                }
                None => Some(wrap_cell(c[0], c[1], c[2], self.bits) as usize),
            }
        };
        #[inline(always)]
        fn scan(
            p: Vec3,
            i: u32,
            cell: [i64; 3],
            r2: f64,
            run: (&[u32], &[Vec3], &[[i64; 3]]),
            pairs: &mut Vec<(u32, u32)>,
        ) {
            for ((&j, q), c) in run.0.iter().zip(run.1).zip(run.2) {
                let (dx, dy, dz) = (q.x - p.x, q.y - p.y, q.z - p.z);
                if *c == cell && dx * dx + dy * dy + dz * dz <= r2 {
                    pairs.push((i, j));
                }
            }
        }
        for b in buckets {
            let (s, e) = (start[b] as usize, start[b + 1] as usize);
            for a in s..e {
                let (p, i, c) = (pts[a], ids[a], bcells[a]);
                let run = (&ids[a + 1..e], &pts[a + 1..e], &bcells[a + 1..e]);
                scan(p, i, c, r2, run, pairs);
                for off in ahead {
                    // a clamped cell (±2^60) plus one stays far inside i64
                    let c2 = [c[0] + off[0], c[1] + off[1], c[2] + off[2]];
                    if let Some(b2) = bucket(c2) {
                        let (s2, e2) = (start[b2] as usize, start[b2 + 1] as usize);
                        let run = (&ids[s2..e2], &pts[s2..e2], &bcells[s2..e2]);
                        scan(p, i, c2, r2, run, pairs);
                    }
                }
            }
        }
    }

    /// The pairs within `radius` of a dense 2D grid, each once (see [`Grid::neighbour_lists`]).
    fn dense_2d_pairs(
        &self,
        g: Dense,
        radius: f64,
        buckets: std::ops::Range<usize>,
        pairs: &mut Vec<(u32, u32)>,
    ) {
        let r2 = radius * radius;
        let (w, h) = (g.w as usize, g.h as usize);
        let (start, ids, pts) = (&self.start[..], &self.ids[..], &self.pts[..]);
        // one contiguous run of candidates for the robot at p
        #[inline(always)]
        fn scan(p: Vec3, i: u32, r2: f64, ids: &[u32], pts: &[Vec3], pairs: &mut Vec<(u32, u32)>) {
            for (&j, q) in ids.iter().zip(pts) {
                let (dx, dy, dz) = (q.x - p.x, q.y - p.y, q.z - p.z);
                if dx * dx + dy * dy + dz * dz <= r2 {
                    pairs.push((i, j));
                }
            }
        }
        for b in buckets {
            let (x, y) = (b % w, b / w);
            {
                let (s, e) = (start[b] as usize, start[b + 1] as usize);
                if s == e {
                    continue;
                }
                // own cell after a, then the next cell of the row: one contiguous run
                let end1 = if x + 1 < w { start[b + 2] as usize } else { e };
                // the next row, cells x − 1 … x + 1 (clipped)
                let (s2, e2) = if y + 1 < h {
                    let (xa, xb) = (x.saturating_sub(1), (x + 1).min(w - 1));
                    (
                        start[xa + w * (y + 1)] as usize,
                        start[xb + w * (y + 1) + 1] as usize,
                    )
                } else {
                    (0, 0)
                };
                let (row_ids, row_pts) = (&ids[s2..e2], &pts[s2..e2]);
                for a in s..e {
                    let (p, i) = (pts[a], ids[a]);
                    scan(p, i, r2, &ids[a + 1..end1], &pts[a + 1..end1], pairs);
                    scan(p, i, r2, row_ids, row_pts, pairs);
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    /// A cell of 1e-308 (comm_radius so small), or robots at ±1e300: cell coordinates out of
    /// any integer range. Found by the scenario property test (crates/world/tests).
    #[test]
    fn a_tiny_cell_or_a_far_robot_neither_overflows_nor_loses_a_neighbour() {
        let pts = [
            Vec3::new(0.0, 0.0, 0.0),
            Vec3::new(1.0, 0.0, 0.0),
            Vec3::new(1e300, -1e300, 0.0),
            Vec3::new(1e300, -1e300, 0.0),
            Vec3::new(f64::MAX, 0.0, 0.0),
        ];
        let include = [true; 5];
        let mut g = Grid::default();
        let mut out = Vec::new();
        for (cell, three_d) in [(1e-308, false), (1e-308, true), (1.5, false), (1.5, true)] {
            g.rebuild(&pts, &include, cell, three_d);
            g.within(&pts, 2, cell, &mut out);
            assert_eq!(out, vec![3], "cell {cell}");
            g.within(&pts, 0, cell, &mut out);
            let want: Vec<u32> = if cell >= 1.0 { vec![1] } else { vec![] };
            assert_eq!(out, want, "cell {cell}");
            // the half stencil over clamped cells: the same lists
            let mut lists = NeighbourLists::default();
            g.neighbour_lists(cell, &mut lists);
            for i in 0..pts.len() {
                g.within(&pts, i, cell, &mut out);
                assert_eq!(lists.of(i), &out[..], "cell {cell}, robot {i}");
            }
        }
    }

    #[test]
    fn cell_coord_is_floor_bit_for_bit() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        let mut xs = vec![
            0.0,
            -0.0,
            1.0,
            -1.0,
            0.5,
            -0.5,
            -1e-300,
            4_503_599_627_370_495.5,
            -4_503_599_627_370_495.5,
            4_503_599_627_370_496.0,
            -4_503_599_627_370_497.0,
            1e19,
            -1e19,
            f64::MAX,
            f64::MIN,
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::NAN,
        ];
        for _ in 0..10_000 {
            xs.push(rng.random_range(-1e3..1e3));
            xs.push(f64::from_bits(rng.random()));
        }
        for &x in &xs {
            for cell in [1.0, 2.4, 5.0, 1e-308, 0.3] {
                let want = (x / cell).floor().clamp(-CELL_LIMIT, CELL_LIMIT) as i64;
                assert_eq!(cell_coord(x, cell), want, "x {x}, cell {cell}");
            }
        }
    }

    /// `n` robots uniform in the cube [−spread, spread]³ (the square, z = 0, in 2D).
    pub(super) fn scattered(rng: &mut impl Rng, n: usize, spread: f64, three_d: bool) -> Vec<Vec3> {
        (0..n)
            .map(|_| {
                let z = if three_d {
                    rng.random_range(-spread..spread)
                } else {
                    0.0
                };
                Vec3::new(
                    rng.random_range(-spread..spread),
                    rng.random_range(-spread..spread),
                    z,
                )
            })
            .collect()
    }

    /// The parallel rebuild gives the serial one's grid, field for field: more robots than one
    /// task's chunk, dense and hashed, 2D and 3D, robots left out, on pools of 2, 3 and 5
    /// threads (uneven ranges of buckets, one range without robots).
    #[test]
    fn the_parallel_rebuild_is_the_serial_one() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(17);
        let mut serial = Grid::default();
        let mut twin = Grid::default();
        for threads in [2, 3, 5] {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap();
            for three_d in [false, true] {
                for n in [0, 1, 7, 2049, 5000] {
                    let spread = rng.random_range(5.0..200.0);
                    let mut pos = scattered(&mut rng, n, spread, three_d);
                    if n > 0 && rng.random_bool(0.5) {
                        pos[n / 2] = Vec3::new(1e6, -1e6, 0.0); // hashed
                    }
                    let include: Vec<bool> = (0..n).map(|_| rng.random_bool(0.9)).collect();
                    serial.rebuild(&pos, &include, 5.0, three_d);
                    pool.install(|| twin.rebuild_parallel(&pos, &include, 5.0, three_d));
                    let what = format!("{threads} threads, 3D {three_d}, {n} robots");
                    assert_eq!(format!("{twin:?}"), format!("{serial:?}"), "{what}");
                }
            }
        }
    }

    #[test]
    fn grid_matches_brute_force() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let mut grid = Grid::default();
        let mut twin = Grid::default();
        let mut out = Vec::new();
        let mut lists = NeighbourLists::default();
        for three_d in [false, true] {
            for _ in 0..60 {
                let n = if rng.random_bool(0.5) {
                    rng.random_range(1..=ALL_PAIRS_UP_TO)
                } else {
                    rng.random_range(1..200)
                };
                let spread = rng.random_range(1.0..50.0);
                let pos = scattered(&mut rng, n, spread, three_d);
                let mut pos = pos;
                if rng.random_bool(0.3) {
                    // a lattice of R_com / 2: ties, pairs exactly R_com apart
                    for p in &mut pos {
                        *p = (*p / 2.5).map(f64::round) * 2.5;
                    }
                }
                if rng.random_bool(0.5) {
                    // a far outlier forces the hashed mode
                    pos[0] = Vec3::new(1e6, -1e6, if three_d { 1e6 } else { 0.0 });
                }
                let include: Vec<bool> = (0..n).map(|_| rng.random_bool(0.9)).collect();
                let r = 5.0;
                grid.rebuild(&pos, &include, r, three_d);
                // the parallel rebuild: the same grid, field for field (after the same history:
                // a dense grid keeps the last hashed one's torus bits)
                twin.rebuild_parallel(&pos, &include, r, three_d);
                assert_eq!(format!("{twin:?}"), format!("{grid:?}"), "parallel rebuild");
                grid.neighbour_lists(r, &mut lists);
                let mut par = NeighbourLists::default();
                grid.neighbour_lists_parallel(r, &mut par);
                assert_eq!(
                    (&par.start, &par.ids),
                    (&lists.start, &lists.ids),
                    "parallel"
                );
                if n <= ALL_PAIRS_UP_TO {
                    let mut pairs = NeighbourLists::default();
                    pairs.all_pairs(&pos, &include, r);
                    assert_eq!(pairs.start, lists.start);
                    assert_eq!(pairs.ids, lists.ids);
                }
                for i in 0..n {
                    if include[i] {
                        grid.within(&pos, i, r, &mut out);
                        assert_eq!(lists.of(i), &out[..], "robot {i}");
                    } else {
                        assert!(lists.of(i).is_empty());
                    }
                    grid.within(&pos, i, r, &mut out);
                    let brute: Vec<u32> = (0..n)
                        .filter(|&j| j != i && include[j] && (pos[j] - pos[i]).norm() <= r)
                        .map(|j| j as u32)
                        .collect();
                    assert_eq!(out, brute);
                }
            }
        }
    }
}
