//! Segregation and safety metrics, each a pure function of one configuration.
//!
//! - [`radial_error`]: Groß et al. (2009), as used in thesis Sec. 5.2.2: over all unordered pairs
//!   of robots of different groups, the fraction that are *not* in segregated order, i.e. where
//!   the robot of the lower group is not strictly nearer the centre. 0 = radially segregated,
//!   1 = every cross-group pair reversed. Normalised by the number of cross-group pairs
//!   (Σ_{a<b} n_a n_b), so it spans 0..1 for any group sizes. O(N log N) with a Fenwick tree.
//!   [`RadialError::thesis_scale`] is the same count on the author's scale (ordered pairs over
//!   N²): ours × (1 − Σ n_g² / N²).
//! - [`uniformity_error`]: how far each group is from equal spacing on its circle (after the
//!   uniformity notion of Wilson et al. 2004, which the thesis plots but does not define). For a
//!   group of n ≥ 2 robots with sorted polar angles and gaps g_1..g_n (Σ g = 2π):
//!   U = Σ_k |g_k − 2π/n| / (2(2π − 2π/n)); U = 0 for equal spacing, 1 when all robots share one
//!   angle. The swarm value is the robot-weighted mean over groups with n ≥ 2.
//! - [`min_distance`]: the smallest distance between two robots.

use crate::Vec3;
use std::f64::consts::TAU;

/// Result of the radial (Groß) error: counts and the normalised value.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RadialError {
    /// Cross-group pairs not in segregated order.
    pub wrong_pairs: u64,
    /// All cross-group pairs.
    pub cross_pairs: u64,
    /// The robots counted (N).
    pub robots: u64,
}

impl RadialError {
    /// wrong / cross, in 0..1 (0 when there are no cross-group pairs).
    pub fn value(&self) -> f64 {
        if self.cross_pairs == 0 {
            0.0
        } else {
            self.wrong_pairs as f64 / self.cross_pairs as f64
        }
    }

    pub fn segregated(&self) -> bool {
        self.wrong_pairs == 0
    }

    /// The error on the scale of the thesis's Figs. 5.17–5.18, as the author's script computes
    /// it (`radial_consensus_v104.m` of eferreirafilho/swarm_segregation_cdc2019, read for its
    /// definition): every *ordered* pair (i, j) of robots of different groups that is out of
    /// order counts once, and the count is divided by N², the number of all ordered pairs,
    /// self-pairs included. An unordered wrong pair is counted twice, so this is
    /// 2·wrong / N² = [`value`](Self::value) × 2·cross / N² = value × (1 − Σ n_g² / N²):
    /// half of ours for two equal groups, (1 − 1/M) of ours for M equal groups, and it never
    /// reaches 1. 0 when there are no robots.
    pub fn thesis_scale(&self) -> f64 {
        if self.robots == 0 {
            0.0
        } else {
            2.0 * self.wrong_pairs as f64 / (self.robots as f64 * self.robots as f64)
        }
    }
}

/// Reusable buffers so that the per-tick metrics allocate nothing in the steady state.
#[derive(Default, Debug, Clone)]
pub struct Scratch {
    order: Vec<Keyed>,
    /// The robots in the order of the last sorted [`radial_error`] (the alive ones by distance,
    /// then the others): where the next sort starts, nearly in order already.
    perm: Vec<u32>,
    /// The groups of `perm`'s alive robots at that sort, and its good-pair count if its
    /// distances were strictly increasing (no tie, no NaN).
    perm_groups: Vec<u16>,
    last_good: Option<u64>,
    fenwick: Vec<u64>,
    angles: Vec<f64>,
    /// [`uniformity_error`]'s start of each group in `angles`, and its cursors.
    group_start: Vec<u32>,
    group_cursor: Vec<u32>,
    /// Robots per group, when there are too many groups for the stack's array.
    sizes: Vec<u64>,
}

/// Groß radial error of robots at `positions` with groups `groups` around `centre`.
/// `alive` selects the robots that count (failed robots are left out).
pub fn radial_error(
    positions: &[Vec3],
    groups: &[u16],
    alive: &[bool],
    centre: &Vec3,
    scratch: &mut Scratch,
) -> RadialError {
    // Each group's nearest and farthest squared distance (groups < 64), for the segregated
    // shortcut below: ‖·‖ is the square root of ‖·‖² (nalgebra's `norm`), and the square root
    // is monotone, so the root of the least square is the least distance, bit for bit.
    let mut near = [f64::INFINITY; 64];
    let mut far = [f64::NEG_INFINITY; 64];
    let mut no_nan = true;
    let mut max_g = 0u16;
    let mut per_group = [0u64; 64];
    let mut n = 0u64;
    for i in 0..positions.len() {
        if alive[i] {
            let (d2, g) = ((positions[i] - centre).norm_squared(), groups[i]);
            max_g = max_g.max(g);
            n += 1;
            if let Some(k) = per_group.get_mut(g as usize) {
                *k += 1;
                // (NaN compares false both ways: it is caught by `no_nan`)
                if d2 < near[g as usize] {
                    near[g as usize] = d2;
                }
                if d2 > far[g as usize] {
                    far[g as usize] = d2;
                }
            }
            no_nan &= !d2.is_nan();
        }
    }
    let m = max_g as usize + 1;
    // Segregated (every cross pair good, so wrong = 0) iff each group's nearest robot is
    // strictly farther than the farthest robot of every lower group: then the sorted walk
    // below would count every cross pair as good. O(N), no sort and one square root per
    // group; most ticks of a run that has segregated take it. Anything else (a NaN, a tie, 64
    // groups or more, an unsegregated swarm) takes the count below.
    if no_nan && m <= 64 {
        let sq: u64 = per_group[..m].iter().map(|c| c * c).sum();
        let mut lower_far = f64::NEG_INFINITY;
        let mut ordered = true;
        for g in 0..m {
            if per_group[g] == 0 {
                continue;
            }
            if !(lower_far < near[g].sqrt()) {
                ordered = false;
                break;
            }
            lower_far = lower_far.max(far[g].sqrt());
        }
        if ordered {
            // the next sort starts from an older order: its count does not carry over
            scratch.last_good = None;
            return RadialError {
                wrong_pairs: 0,
                cross_pairs: (n * n - sq) / 2,
                robots: n,
            };
        }
    }
    // the tick's robots gathered in the last sorted tick's order (any permutation gives the
    // same sorted keys, so this only makes the sort fast: robots move little between ticks)
    let Scratch {
        order,
        perm,
        perm_groups,
        last_good,
        fenwick: fw,
        sizes,
        ..
    } = scratch;
    // the good-pair count of the last sort holds for `perm` only if nothing but the distances
    // changed since: the same robots alive, in the same groups
    let warm = last_good.take();
    if perm.len() != positions.len() {
        perm.clear();
        perm.extend(0..positions.len() as u32);
        perm_groups.clear();
    }
    let mut same_robots = warm.is_some();
    order.clear();
    for (k, &i) in perm.iter().enumerate() {
        let i = i as usize;
        let was = k < perm_groups.len();
        if alive[i] != was || (was && groups[i] != perm_groups[k]) {
            same_robots = false;
        }
        if alive[i] {
            let d = (positions[i] - centre).norm();
            order.push(Keyed {
                d,
                g: groups[i],
                i: i as u32,
            });
        }
    }
    // cross pairs = (n² − Σ n_g²) / 2
    let counts: &[u64] = if m <= 64 {
        &per_group[..m]
    } else {
        sizes.clear();
        sizes.resize(m, 0);
        for k in order.iter() {
            sizes[k.g as usize] += 1;
        }
        sizes
    };
    let sq: u64 = counts.iter().map(|c| c * c).sum();
    let cross = (n * n - sq) / 2;

    let swaps = sort_nearly_sorted(order);
    let strict = order.windows(2).all(|w| w[0].d < w[1].d);
    let good = match (warm, swaps) {
        // no ties now or at the last sort: a pair's order, and so whether it is good, changed
        // only where the insertion sort swapped it
        (Some(good), Some(delta)) if same_robots && strict => {
            let good = good.checked_add_signed(delta).expect("a count of pairs");
            debug_assert_eq!(good, good_pairs(order, fw, m));
            good
        }
        _ => good_pairs(order, fw, m),
    };
    perm.clear();
    perm.extend(order.iter().map(|k| k.i));
    perm.extend((0..positions.len() as u32).filter(|&i| !alive[i as usize]));
    perm_groups.clear();
    perm_groups.extend(order.iter().map(|k| k.g));
    *last_good = strict.then_some(good);
    RadialError {
        wrong_pairs: cross - good,
        cross_pairs: cross,
        robots: n,
    }
}

/// A robot's distance from the centre, its group and its id, as [`radial_error`] sorts them.
#[derive(Clone, Copy, Debug)]
struct Keyed {
    d: f64,
    g: u16,
    i: u32,
}

/// Sort by distance (`total_cmp`), fast when `v` is nearly in order: an insertion sort while
/// it has moved fewer than 8 elements a robot, the library's sort of the rest after that.
/// Keys that compare equal are bitwise equal, so every order this can leave is the one sorted
/// key sequence that [`radial_error`]'s walk reads (its blocks of equal distance are counted
/// together): the same numbers as any other sort.
///
/// Returns, when the insertion sort did it all, how the good pairs (lower group strictly
/// nearer) changed if `v` was in strict order of the distances it had before: each pair the
/// sort swaps (once, as insertion sorts do) was good iff the one now behind was of the lower
/// group, and is good now iff the one in front is.
fn sort_nearly_sorted(v: &mut [Keyed]) -> Option<i64> {
    let budget = 8 * v.len() + 64;
    let mut moved = 0;
    let mut delta = 0i64;
    for k in 1..v.len() {
        let x = v[k];
        if x.d.total_cmp(&v[k - 1].d).is_ge() {
            continue;
        }
        let mut j = k;
        while j > 0 && x.d.total_cmp(&v[j - 1].d).is_lt() {
            let y = v[j - 1];
            delta += i64::from(x.g < y.g) - i64::from(y.g < x.g);
            v[j] = y;
            j -= 1;
        }
        v[j] = x;
        moved += k - j;
        if moved > budget {
            v.sort_unstable_by(|a, b| a.d.total_cmp(&b.d));
            return None;
        }
    }
    Some(delta)
}

/// Good pairs of `order` (sorted by distance; groups below `m`): a lower-group robot strictly
/// nearer. Walks outward; for each block of equal distance, counts the earlier (strictly
/// nearer) robots of a lower group, then inserts the block (a Fenwick tree over groups).
fn good_pairs(order: &[Keyed], fw: &mut Vec<u64>, m: usize) -> u64 {
    fw.clear();
    fw.resize(m + 1, 0);
    let mut good = 0u64;
    let mut s = 0;
    while s < order.len() {
        let mut e = s + 1;
        while e < order.len() && order[e].d == order[s].d {
            e += 1;
        }
        for k in &order[s..e] {
            good += prefix(fw, k.g as usize); // robots with group < g seen so far
        }
        for k in &order[s..e] {
            add(fw, k.g as usize + 1);
        }
        s = e;
    }
    good
}

/// Σ of Fenwick entries for groups 0..k (exclusive).
fn prefix(fw: &[u64], k: usize) -> u64 {
    let mut i = k;
    let mut s = 0;
    while i > 0 {
        s += fw[i];
        i &= i - 1;
    }
    s
}

fn add(fw: &mut [u64], mut i: usize) {
    while i < fw.len() {
        fw[i] += 1;
        i += i & i.wrapping_neg();
    }
}

/// Uniformity error of each group on its circle around `centre` (see the module docs), the
/// robot-weighted mean over groups with at least two alive robots; 0 if there is none.
pub fn uniformity_error(
    positions: &[Vec3],
    groups: &[u16],
    alive: &[bool],
    centre: &Vec3,
    n_groups: usize,
    scratch: &mut Scratch,
) -> f64 {
    // each group's polar angles, robots in id order, by one counting pass over the swarm
    // (not one pass per group: a swarm of 10,000 robots in 1,000 groups spent a third of a
    // recorded tick there, session 13)
    let (start, cursor) = (&mut scratch.group_start, &mut scratch.group_cursor);
    start.clear();
    start.resize(n_groups + 1, 0);
    let counted = |i: usize| alive[i] && (groups[i] as usize) < n_groups;
    for i in 0..positions.len() {
        if counted(i) {
            start[groups[i] as usize + 1] += 1;
        }
    }
    for g in 0..n_groups {
        start[g + 1] += start[g];
    }
    let all = &mut scratch.angles;
    all.clear();
    all.resize(start[n_groups] as usize, 0.0);
    cursor.clear();
    cursor.extend_from_slice(&start[..n_groups]);
    for i in 0..positions.len() {
        if counted(i) {
            let d = positions[i] - centre;
            let c = &mut cursor[groups[i] as usize];
            all[*c as usize] = d.y.atan2(d.x);
            *c += 1;
        }
    }
    // the groups' runs of `all`, in group order
    let mut rest = &mut all[..];
    let groups = (0..n_groups).map(|g| {
        let (run, tail) =
            std::mem::take(&mut rest).split_at_mut((start[g + 1] - start[g]) as usize);
        rest = tail;
        run
    });
    weighted_uniformity(groups)
}

/// The robot-weighted mean of [`circle_uniformity`] over the groups' angle lists with at
/// least two angles; 0 if there is none.
fn weighted_uniformity<'a>(groups: impl Iterator<Item = &'a mut [f64]>) -> f64 {
    let mut weighted = 0.0;
    let mut weight = 0usize;
    for angles in groups {
        let n = angles.len();
        if n < 2 {
            continue;
        }
        weighted += circle_uniformity(angles) * n as f64;
        weight += n;
    }
    if weight == 0 {
        0.0
    } else {
        weighted / weight as f64
    }
}

/// U of one group from its polar angles (n ≥ 2; sorted in place): the module docs' formula.
fn circle_uniformity(angles: &mut [f64]) -> f64 {
    let n = angles.len();
    angles.sort_unstable_by(f64::total_cmp);
    let ideal = TAU / n as f64;
    let mut sum = 0.0;
    for k in 0..n {
        let gap = if k + 1 < n {
            angles[k + 1] - angles[k]
        } else {
            angles[0] + TAU - angles[k]
        };
        sum += (gap - ideal).abs();
    }
    sum / (2.0 * (TAU - ideal))
}

/// The q-quantile (0 ≤ q ≤ 1) of `v` by nearest rank, sorting `v` in place; 0 when empty.
/// Used for the latency and lateness figures of the runtime and the bridge.
pub fn percentile(v: &mut [f64], q: f64) -> f64 {
    if v.is_empty() {
        return 0.0;
    }
    v.sort_by(f64::total_cmp);
    v[((v.len() - 1) as f64 * q.clamp(0.0, 1.0)).round() as usize]
}

/// Smallest distance between two alive robots, by brute force (O(N²)); `f64::INFINITY` with
/// fewer than two robots. The engine uses its spatial grid instead where it can.
pub fn min_distance(positions: &[Vec3], alive: &[bool]) -> f64 {
    let mut best = f64::INFINITY;
    for i in 0..positions.len() {
        if !alive[i] {
            continue;
        }
        for j in (i + 1)..positions.len() {
            if alive[j] {
                best = best.min((positions[i] - positions[j]).norm_squared());
            }
        }
    }
    best.sqrt()
}

/// Mean fraction of the other robots that each robot received information from.
/// `heard[i]` is the number of distinct senders robot i received from; `alive` robots count.
pub fn information_fraction(heard: &[u32], alive: &[bool]) -> f64 {
    let n_alive = alive.iter().filter(|a| **a).count();
    if n_alive < 2 {
        return 0.0;
    }
    let total: f64 = heard
        .iter()
        .zip(alive)
        .filter(|(_, a)| **a)
        .map(|(h, _)| f64::from(*h) / (n_alive - 1) as f64)
        .sum();
    total / n_alive as f64
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ring_layout(
        groups: &[usize],
        radius_of: impl Fn(usize) -> f64,
        phase: f64,
    ) -> (Vec<Vec3>, Vec<u16>) {
        let mut p = Vec::new();
        let mut g = Vec::new();
        for (k, &n) in groups.iter().enumerate() {
            for j in 0..n {
                let a = phase + TAU * j as f64 / n as f64;
                let r = radius_of(k);
                p.push(Vec3::new(r * a.cos(), r * a.sin(), 0.0));
                g.push(k as u16);
            }
        }
        (p, g)
    }

    /// The Groß error's (wrong, cross) pairs by brute force: every ordered pair of alive
    /// robots with g_i < g_j, wrong when i is not strictly nearer the centre.
    fn brute_radial(p: &[Vec3], g: &[u16], alive: &[bool], c: &Vec3) -> (u64, u64) {
        let (mut wrong, mut cross) = (0, 0);
        for i in 0..p.len() {
            for j in 0..p.len() {
                if alive[i] && alive[j] && g[i] < g[j] {
                    cross += 1;
                    if (p[i] - c).norm() >= (p[j] - c).norm() {
                        wrong += 1;
                    }
                }
            }
        }
        (wrong, cross)
    }

    /// `n` points uniform in the square [−h, h]² of the plane z = 0.
    fn plane_points(rng: &mut impl rand::Rng, n: usize, h: f64) -> Vec<Vec3> {
        (0..n)
            .map(|_| Vec3::new(rng.random_range(-h..h), rng.random_range(-h..h), 0.0))
            .collect()
    }

    #[test]
    fn perfect_rings_score_zero_and_reversed_rings_one() {
        let sizes = [5, 5, 5];
        let (p, g) = ring_layout(&sizes, |k| 2.4 * (k + 1) as f64, 0.3);
        let alive = vec![true; p.len()];
        let mut s = Scratch::default();
        let e = radial_error(&p, &g, &alive, &Vec3::zeros(), &mut s);
        assert_eq!(e.cross_pairs, 75);
        assert_eq!(e.wrong_pairs, 0);
        assert!(e.segregated());
        let (p, g) = ring_layout(&sizes, |k| 2.4 * (3 - k) as f64, 0.3);
        let e = radial_error(&p, &g, &alive, &Vec3::zeros(), &mut s);
        assert_eq!(e.value(), 1.0);
        // uniform spacing on each ring
        assert!(uniformity_error(&p, &g, &alive, &Vec3::zeros(), 3, &mut s) < 1e-12);
    }

    #[test]
    fn radial_error_hand_case_and_ties() {
        // group 0 at 1 and 3, group 1 at 2: pairs (0@1,1@2) good, (0@3,1@2) wrong
        let p = vec![
            Vec3::new(1.0, 0.0, 0.0),
            Vec3::new(3.0, 0.0, 0.0),
            Vec3::new(0.0, 2.0, 0.0),
        ];
        let g = vec![0, 0, 1];
        let alive = vec![true; 3];
        let mut s = Scratch::default();
        let e = radial_error(&p, &g, &alive, &Vec3::zeros(), &mut s);
        assert_eq!((e.wrong_pairs, e.cross_pairs), (1, 2));
        // a tie is not segregated order
        let p = vec![Vec3::new(1.0, 0.0, 0.0), Vec3::new(0.0, 1.0, 0.0)];
        let e = radial_error(&p, &[0, 1], &[true, true], &Vec3::zeros(), &mut s);
        assert_eq!(e.wrong_pairs, 1);
        // dead robots do not count
        let p = vec![
            Vec3::new(1.0, 0.0, 0.0),
            Vec3::new(3.0, 0.0, 0.0),
            Vec3::new(0.0, 2.0, 0.0),
        ];
        let e = radial_error(&p, &[0, 0, 1], &[true, false, true], &Vec3::zeros(), &mut s);
        assert_eq!((e.wrong_pairs, e.cross_pairs), (0, 1));
    }

    #[test]
    fn radial_error_matches_brute_force_and_is_translation_invariant() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        let mut s = Scratch::default();
        for _ in 0..50 {
            let n = rng.random_range(2..40);
            let p = plane_points(&mut rng, n, 5.0);
            let g: Vec<u16> = (0..n).map(|_| rng.random_range(0..5)).collect();
            let alive = vec![true; n];
            let c = Vec3::new(0.5, -0.2, 0.0);
            let mut wrong = 0;
            let mut cross = 0;
            for i in 0..n {
                for j in 0..n {
                    if g[i] < g[j] {
                        cross += 1;
                        if (p[i] - c).norm() >= (p[j] - c).norm() {
                            wrong += 1;
                        }
                    }
                }
            }
            let e = radial_error(&p, &g, &alive, &c, &mut s);
            assert_eq!((e.wrong_pairs, e.cross_pairs), (wrong, cross));
            let t = Vec3::new(100.0, -40.0, 0.0);
            let moved: Vec<Vec3> = p.iter().map(|x| x + t).collect();
            let e2 = radial_error(&moved, &g, &alive, &(c + t), &mut s);
            assert_eq!(e.wrong_pairs, e2.wrong_pairs);
        }
    }

    /// The O(N) shortcut for a segregated swarm gives the count's answer: rings in group order
    /// with touching bands (ties at a boundary), a robot out of its band, gaps in the group
    /// numbers, dead robots, and more than 64 groups (no shortcut).
    #[test]
    fn radial_error_of_near_segregated_rings_matches_brute_force() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
        let mut s = Scratch::default();
        let mut segregated = 0;
        for round in 0..400 {
            let n = rng.random_range(1..60);
            let groups = if round % 10 == 0 { 70 } else { 6 };
            let g: Vec<u16> = (0..n)
                .map(|_| rng.random_range(0..groups) * if round % 3 == 0 { 2 } else { 1 })
                .collect();
            let p: Vec<Vec3> = g
                .iter()
                .map(|&h| {
                    // band [h, h + 1] in radius; the band's edges exactly now and then
                    let r = match rng.random_range(0..10) {
                        0 => f64::from(h),
                        1 => f64::from(h) + 1.0,
                        2 if round % 4 == 0 => rng.random_range(0.0..8.0),
                        _ => f64::from(h) + rng.random_range(0.01..0.99),
                    };
                    let a: f64 = rng.random_range(0.0..TAU);
                    Vec3::new(r * a.cos(), r * a.sin(), 0.0)
                })
                .collect();
            let alive: Vec<bool> = (0..n).map(|_| rng.random_bool(0.9)).collect();
            let c = Vec3::zeros();
            let (wrong, cross) = brute_radial(&p, &g, &alive, &c);
            let e = radial_error(&p, &g, &alive, &c, &mut s);
            assert_eq!(
                (e.wrong_pairs, e.cross_pairs),
                (wrong, cross),
                "round {round}"
            );
            segregated += usize::from(wrong == 0 && cross > 0);
        }
        assert!(segregated > 50, "{segregated} segregated cases");
    }

    /// A drifting swarm measured tick after tick with one [`Scratch`] (the sort starts from the
    /// last tick's order and the good pairs carry over where nothing but the distances
    /// changed) gives brute force's count on every tick: small moves, big shuffles (the
    /// insertion sort gives up), exact ties, regroups, deaths and revivals, and a swarm that
    /// changes size; with few and with more than 64 groups.
    #[test]
    fn radial_error_of_a_drifting_swarm_matches_brute_force_tick_after_tick() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(21);
        let mut s = Scratch::default();
        let mut carried = 0;
        for (round, groups) in [(0, 7u16), (1, 90), (2, 7), (3, 90)] {
            let n = 120 + 30 * round;
            let mut p = plane_points(&mut rng, n, 20.0);
            let mut g: Vec<u16> = (0..n).map(|_| rng.random_range(0..groups)).collect();
            let mut alive = vec![true; n];
            let c = Vec3::zeros();
            for tick in 0..150 {
                for x in &mut p {
                    x.x += rng.random_range(-0.3..0.3);
                    x.y += rng.random_range(-0.3..0.3);
                }
                match rng.random_range(0..40) {
                    0 => p = plane_points(&mut rng, n, 20.0),
                    1 => {
                        let (i, j) = (rng.random_range(0..n), rng.random_range(0..n));
                        // the same distance from the centre, mirrored: a tie
                        p[j] = -p[i];
                    }
                    2 => g[rng.random_range(0..n)] = rng.random_range(0..groups),
                    3 => {
                        let i = rng.random_range(0..n);
                        alive[i] = !alive[i];
                    }
                    _ => {}
                }
                let (wrong, cross) = brute_radial(&p, &g, &alive, &c);
                carried += usize::from(s.last_good.is_some());
                let e = radial_error(&p, &g, &alive, &c, &mut s);
                assert_eq!(
                    (e.wrong_pairs, e.cross_pairs),
                    (wrong, cross),
                    "round {round} tick {tick}"
                );
                let fresh = radial_error(&p, &g, &alive, &c, &mut Scratch::default());
                assert_eq!(e, fresh, "round {round} tick {tick}");
            }
        }
        // most ticks start from a count that may carry over
        assert!(carried > 400, "{carried} of 600 ticks");
    }

    /// The author's count (`radial_consensus_v104.m`), restated: every ordered pair (i, j)
    /// with h_i < h_j and ‖q_i‖ ≥ ‖q_j‖, or h_i > h_j and ‖q_i‖ ≤ ‖q_j‖, counts once; the sum
    /// is divided by N². Checked against `thesis_scale` and the factor 1 − Σ n_g² / N².
    #[test]
    fn thesis_scale_is_the_ordered_pair_count_over_n_squared() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(9);
        let mut s = Scratch::default();
        for _ in 0..50 {
            let n = rng.random_range(2..30);
            let p: Vec<Vec3> = (0..n)
                .map(|_| {
                    Vec3::new(
                        rng.random_range(-3.0..3.0),
                        rng.random_range(-3.0..3.0),
                        0.0,
                    )
                })
                .collect();
            let g: Vec<u16> = (0..n).map(|_| rng.random_range(0..4)).collect();
            let r = |i: usize| p[i].norm();
            let mut ordered = 0u64;
            for i in 0..n {
                for j in 0..n {
                    if (g[i] < g[j] && r(i) >= r(j)) || (g[i] > g[j] && r(i) <= r(j)) {
                        ordered += 1;
                    }
                }
            }
            let e = radial_error(&p, &g, &vec![true; n], &Vec3::zeros(), &mut s);
            let n2 = (n * n) as f64;
            assert!((e.thesis_scale() - ordered as f64 / n2).abs() < 1e-15);
            let sq: f64 = (0..4)
                .map(|k| g.iter().filter(|&&x| x == k).count() as f64)
                .map(|c| c * c)
                .sum();
            assert!((e.thesis_scale() - e.value() * (1.0 - sq / n2)).abs() < 1e-12);
        }
        // two equal groups, fully reversed: ours 1, the thesis's scale 1/2
        let (p, g) = ring_layout(&[4, 4], |k| 2.0 - k as f64, 0.0);
        let e = radial_error(&p, &g, &[true; 8], &Vec3::zeros(), &mut s);
        assert_eq!((e.value(), e.thesis_scale()), (1.0, 0.5));
    }

    #[test]
    fn uniformity_is_one_when_bunched() {
        let p = vec![Vec3::new(1.0, 0.0, 0.0); 4];
        let g = vec![0; 4];
        let mut s = Scratch::default();
        let u = uniformity_error(&p, &g, &[true; 4], &Vec3::zeros(), 1, &mut s);
        assert!((u - 1.0).abs() < 1e-12, "{u}");
    }

    #[test]
    fn min_distance_and_information() {
        let p = vec![
            Vec3::new(0.0, 0.0, 0.0),
            Vec3::new(3.0, 4.0, 0.0),
            Vec3::new(0.0, 1.0, 0.0),
        ];
        assert!((min_distance(&p, &[true; 3]) - 1.0).abs() < 1e-15);
        assert!((min_distance(&p, &[true, true, false]) - 5.0).abs() < 1e-15);
        // robot 0 heard both others, robot 1 one, robot 2 none: mean(1, .5, 0) = .5
        assert!((information_fraction(&[2, 1, 0], &[true; 3]) - 0.5).abs() < 1e-15);
    }

    #[test]
    fn percentile_by_nearest_rank() {
        let mut v = vec![5.0, 1.0, 4.0, 2.0, 3.0];
        assert_eq!(percentile(&mut v, 0.5), 3.0);
        assert_eq!(percentile(&mut v, 0.99), 5.0);
        assert_eq!(percentile(&mut v, 0.0), 1.0);
        assert_eq!(percentile(&mut [], 0.5), 0.0);
    }

    /// The uniformity error from one counting pass equals, bit for bit, a pass over the swarm
    /// per group (its former grouping): dead robots, groups past `n_groups`, empty and
    /// one-robot groups, many groups.
    #[test]
    fn uniformity_error_equals_a_pass_per_group() {
        use rand::{Rng, SeedableRng};
        // each group collected by its own pass over the swarm, as before the counting pass
        fn per_group(p: &[Vec3], g: &[u16], alive: &[bool], c: &Vec3, groups: usize) -> f64 {
            let mut lists: Vec<Vec<f64>> = (0..groups)
                .map(|h| {
                    (0..p.len())
                        .filter(|&i| alive[i] && g[i] as usize == h)
                        .map(|i| (p[i] - c).y.atan2((p[i] - c).x))
                        .collect()
                })
                .collect();
            weighted_uniformity(lists.iter_mut().map(|a| &mut a[..]))
        }
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(31);
        let mut s = Scratch::default();
        for round in 0..200 {
            let n = rng.random_range(0..600);
            let groups = [1, 3, 40, 300][round % 4];
            let g: Vec<u16> = (0..n)
                .map(|_| rng.random_range(0..groups as u16 + 2))
                .collect();
            let p = plane_points(&mut rng, n, 9.0);
            let alive: Vec<bool> = (0..n).map(|_| rng.random_bool(0.9)).collect();
            let c = Vec3::new(0.3, -0.1, 0.0);
            let want = per_group(&p, &g, &alive, &c, groups);
            let got = uniformity_error(&p, &g, &alive, &c, groups, &mut s);
            assert_eq!(got.to_bits(), want.to_bits(), "round {round}");
        }
    }
}
