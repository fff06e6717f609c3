//! `Medium::route` on hand-made layouts: who hears whom, in which order, what is counted as
//! dropped, and what delay and a bounded queue do to a link.

use swarmseg_control::{Action, Channel};
use swarmseg_core::Vec3;
use swarmseg_world::faults::{Delay, Faults};
use swarmseg_world::medium::Medium;

const R: f64 = 2.0;

fn medium(n: usize, faults: Faults) -> Medium<u32> {
    Medium::new(n, R, false, None, vec![0; n], faults, 7)
}

fn at(xs: &[f64]) -> Vec<Vec3> {
    xs.iter().map(|&x| Vec3::new(x, 0.0, 0.0)).collect()
}

/// Robot i broadcasts `100 * i + channel` on each channel of `on`.
fn broadcasts(n: usize, on: &[Channel], from: &[usize]) -> Vec<Action<u32>> {
    let mut a: Vec<Action<u32>> = (0..n).map(|_| Action::default()).collect();
    for &i in from {
        for &c in on {
            a[i].broadcast(c, 100 * i as u32 + c.index() as u32);
        }
    }
    a
}

/// `n` robots uniform in the square [0, side]².
fn square(rng: &mut impl rand::Rng, n: usize, side: f64) -> Vec<Vec3> {
    (0..n)
        .map(|_| {
            Vec3::new(
                rng.random_range(0.0..side),
                rng.random_range(0.0..side),
                0.0,
            )
        })
        .collect()
}

/// Every robot moved by up to 3 cm along x and y.
fn drift(rng: &mut impl rand::Rng, pos: &mut [Vec3]) {
    for p in pos {
        p.x += rng.random_range(-0.03..0.03);
        p.y += rng.random_range(-0.03..0.03);
    }
}

/// (channel, sender, message) of robot i's inbox, in inbox order.
fn inbox(m: &Medium<u32>, i: usize) -> Vec<(Channel, u32, u32)> {
    m.inbox(i)
        .iter()
        .map(|(d, msg)| (d.channel, d.from.0, *msg))
        .collect()
}

#[test]
fn deliveries_are_ordered_by_channel_then_sender() {
    // senders placed out of id order around robot 0, all within range of each other
    let pos = at(&[0.0, 1.5, -1.0, 0.5, -0.2]);
    let n = pos.len();
    let mut m = medium(n, Faults::default());
    let mut a = broadcasts(n, &[Channel::Global, Channel::Range], &[4, 2, 3, 1]);
    m.route(0, &pos, &[true; 5], &mut a);
    let got = inbox(&m, 0);
    let mut want = Vec::new();
    for c in [Channel::Range, Channel::Global] {
        for j in 1..5u32 {
            want.push((c, j, 100 * j + c.index() as u32));
        }
    }
    assert_eq!(got, want);
    assert_eq!(m.heard()[0], 4);
    // the outboxes were emptied: a message is routed once
    assert!(a.iter().all(|x| x.outbox.is_empty()));
}

#[test]
fn dropped_range_counts_each_alive_sender_out_of_reach() {
    // 0 and 1 in range of each other; 2 far away; 3 dead (never counted)
    let pos = at(&[0.0, 1.0, 10.0, 0.5]);
    let alive = [true, true, true, false];
    let mut m = medium(4, Faults::default());
    let mut a = broadcasts(4, &[Channel::Range], &[0, 1, 2, 3]);
    m.route(0, &pos, &alive, &mut a);
    // receiver 0 misses 2, receiver 1 misses 2, receiver 2 misses 0 and 1
    assert_eq!(m.last.sent, 3);
    assert_eq!(m.last.delivered, 2);
    assert_eq!(m.last.dropped_range, 4);
    assert_eq!(inbox(&m, 0), vec![(Channel::Range, 1, 100)]);
    assert!(inbox(&m, 2).is_empty());
    assert!(inbox(&m, 3).is_empty(), "a dead robot receives nothing");
}

fn delayed(ticks: u32, queue: Option<u32>) -> Faults {
    Faults {
        channels: [true; Channel::COUNT],
        delay: Some(Delay::Fixed(ticks)),
        queue,
        ..Faults::default()
    }
}

fn silence() -> Vec<Action<u32>> {
    broadcasts(2, &[], &[])
}

#[test]
fn a_fixed_delay_holds_a_copy_for_exactly_its_ticks() {
    let pos = at(&[0.0, 1.0]);
    let alive = [true; 2];
    let mut m = medium(2, delayed(2, None));
    m.route(0, &pos, &alive, &mut broadcasts(2, &[Channel::Range], &[1]));
    assert_eq!(m.last.delayed, 1);
    assert!(inbox(&m, 0).is_empty(), "tick 1: still in flight");
    m.route(1, &pos, &alive, &mut silence());
    assert!(inbox(&m, 0).is_empty(), "tick 2: still in flight");
    m.route(2, &pos, &alive, &mut silence());
    assert_eq!(
        inbox(&m, 0),
        vec![(Channel::Range, 1, 100)],
        "tick 3: delivered"
    );
    m.route(3, &pos, &alive, &mut silence());
    assert!(inbox(&m, 0).is_empty(), "delivered once");
    assert_eq!(m.total.delivered, 1);
}

#[test]
fn a_full_queue_drops_what_would_wait_behind_it() {
    let pos = at(&[0.0, 1.0]);
    let alive = [true; 2];
    let mut m = medium(2, delayed(3, Some(1)));
    let mut delivered_at = Vec::new();
    for k in 0..8 {
        // robot 1 sends every tick for three ticks, then falls silent
        let from: &[usize] = if k < 3 { &[1] } else { &[] };
        m.route(k, &pos, &alive, &mut broadcasts(2, &[Channel::Range], from));
        if !inbox(&m, 0).is_empty() {
            delivered_at.push(k + 1);
        }
    }
    // one copy in flight per link at a time: the copies of ticks 1 and 2 overflow
    assert_eq!(m.total.delayed, 1);
    assert_eq!(m.total.dropped_overflow, 2);
    assert_eq!(delivered_at, vec![4]);
    // the queue frees up on delivery: the link carries again
    m.route(8, &pos, &alive, &mut broadcasts(2, &[Channel::Range], &[1]));
    assert_eq!(m.last.delayed, 1);
    assert_eq!(m.last.dropped_overflow, 0);
}

/// A range-only swarm of 300 robots (range lists from candidate lists, so the inboxes filter
/// the candidates by distance as they fill) or of 50 (the inboxes straight from the pair
/// rows) that drifts, jumps, falls silent and dies: every tick each inbox is the brute-force
/// set of alive senders within R (the grid's test, dx² + dy² + dz² ≤ R²) in sender order,
/// with the heard and dropped counts, one thread and on rayon's threads.
#[test]
fn range_inboxes_of_a_drifting_swarm_equal_brute_force() {
    use rand::{Rng, SeedableRng};
    use swarmseg_world::parallel::Parallel;
    for (n, side, parallel) in [
        (300, 30.0, Parallel::Off),
        (300, 30.0, Parallel::On),
        (50, 12.0, Parallel::Off),
    ] {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
        let mut pos = square(&mut rng, n, side);
        let mut alive = vec![true; n];
        let mut m = medium(n, Faults::default());
        m.parallel = parallel;
        for tick in 0..120u64 {
            drift(&mut rng, &mut pos);
            if tick % 25 == 7 {
                let x = rng.random_range(0.0..side);
                pos[rng.random_range(0..n)] = Vec3::new(x, side / 2.0, 0.0);
            }
            if tick % 40 == 20 {
                alive[rng.random_range(0..n)] = false;
            }
            let from: Vec<usize> = (0..n).filter(|_| rng.random_bool(0.9)).collect();
            let mut a = broadcasts(n, &[Channel::Range], &from);
            m.route(tick, &pos, &alive, &mut a);
            let (mut dropped, mut delivered) = (0u64, 0u64);
            let senders = from.iter().filter(|&&j| alive[j]).count() as u64;
            for i in 0..n {
                let mut want = Vec::new();
                if alive[i] {
                    for &j in &from {
                        let (p, q) = (pos[i], pos[j]);
                        let (dx, dy, dz) = (q.x - p.x, q.y - p.y, q.z - p.z);
                        if j != i && alive[j] && dx * dx + dy * dy + dz * dz <= R * R {
                            want.push((Channel::Range, j as u32, 100 * j as u32));
                        }
                    }
                    let own = u64::from(from.contains(&i));
                    dropped += senders - own - want.len() as u64;
                }
                assert_eq!(
                    inbox(&m, i),
                    want,
                    "{n}, {parallel:?}, tick {tick}, robot {i}"
                );
                assert_eq!(m.heard()[i] as usize, want.len());
                delivered += want.len() as u64;
            }
            assert_eq!(
                (m.last.delivered, m.last.dropped_range),
                (delivered, dropped)
            );
        }
    }
}

/// `least_distance` after a route is the brute-force least distance of the alive pairs
/// within R, whatever the tick left: range-only ticks (the candidates), ticks with another
/// channel too (the lists), ticks without range broadcasts (the grid), a small swarm (all
/// pairs), serially and on the threads; and infinity with no pair in range.
#[test]
fn least_distance_equals_brute_force_whatever_the_tick_left() {
    use rand::{Rng, SeedableRng};
    use swarmseg_world::parallel::Parallel;
    for (n, parallel) in [
        (300, Parallel::Off),
        (300, Parallel::On),
        (40, Parallel::Off),
    ] {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(13);
        let mut pos = square(&mut rng, n, if n > 64 { 30.0 } else { 12.0 });
        let mut alive = vec![true; n];
        let mut m = medium(n, Faults::default());
        m.parallel = parallel;
        for tick in 0..90u64 {
            drift(&mut rng, &mut pos);
            if tick % 20 == 5 {
                alive[rng.random_range(0..n)] = false;
            }
            let on: &[Channel] = match tick % 3 {
                0 => &[Channel::Range],
                1 => &[Channel::Range, Channel::Global],
                _ => &[Channel::Global],
            };
            let from: Vec<usize> = (0..n).filter(|_| rng.random_bool(0.8)).collect();
            m.route(tick, &pos, &alive, &mut broadcasts(n, on, &from));
            let mut want = f64::INFINITY;
            for i in 0..n {
                for j in i + 1..n {
                    let d = pos[j] - pos[i];
                    if alive[i] && alive[j] && d.x * d.x + d.y * d.y + d.z * d.z <= R * R {
                        want = want.min(d.norm());
                    }
                }
            }
            let got = m.least_distance(&pos, &alive);
            assert_eq!(
                got.to_bits(),
                want.to_bits(),
                "{n} robots, {parallel:?}, tick {tick}"
            );
        }
    }
    let pos = at(&[0.0, 5.0, 10.0]);
    let mut m = medium(3, Faults::default());
    m.route(
        0,
        &pos,
        &[true; 3],
        &mut broadcasts(3, &[Channel::Range], &[0, 1, 2]),
    );
    assert_eq!(m.least_distance(&pos, &[true; 3]), f64::INFINITY);
}
