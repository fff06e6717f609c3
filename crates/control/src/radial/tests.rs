//! Tests of the radial controller (Alg. 4.2, eqs. 4.31–4.40): the heuristic and its memory,
//! the message layout and wire order, the angle law and the consensus.

use super::*;
use crate::contract::{Delivery, Inbox};
use rand::SeedableRng;
use swarmseg_core::dynamics::BodyState;
use swarmseg_core::{GroupId, RobotId};

fn params(scenario: RadialScenario) -> RadialParams {
    RadialParams {
        d: 2.4,
        gamma: 5.0,
        kp: 0.01,
        kd: 0.01,
        kbeta: 10.0,
        komega: 0.1,
        scenario,
        predict_neighbours: false,
        memory_rule: MemoryRule::Listing,
    }
}

/// One eigenmode of the stepped consensus, run for `ticks`: its largest |state|.
fn mode_peak(lambda: f64, gamma: f64, dt: f64, ticks: u32) -> f64 {
    let (mut z, mut v) = (1.0f64, 0.0f64);
    let mut peak: f64 = 1.0;
    for _ in 0..ticks {
        v -= dt * lambda * (z + gamma * v);
        z += dt * v;
        peak = peak.max(z.abs()).max(v.abs());
    }
    peak
}

#[test]
fn the_consensus_stability_limit_separates_decaying_from_growing_modes() {
    let p = params(RadialScenario::Reference { point: [0.0, 0.0] });
    for dt in [0.005, 0.02, 0.033, 0.1] {
        let lim = p.consensus_lambda_limit(dt);
        assert!(mode_peak(0.99 * lim, p.gamma, dt, 20_000) < 1e3, "dt {dt}");
        assert!(mode_peak(1.01 * lim, p.gamma, dt, 20_000) > 1e6, "dt {dt}");
    }
    // the thesis's dt = 0.02, γ = 5: λ < 19.96
    assert!((p.consensus_lambda_limit(0.02) - 4.0 / 0.2004).abs() < 1e-12);
}

#[test]
fn unstable_gains_at_the_step_are_warned_with_their_numbers() {
    use crate::registry::WarnCtx;
    let p = params(RadialScenario::Reference { point: [0.0, 0.0] });
    let ctx = |robots, lam| WarnCtx {
        dt: 0.02,
        robots,
        groups: 3,
        topology_lambda_max: lam,
        command_gain: None,
    };
    // λ_max(L + I) = k + 1 for k robots in range of one another: 19 of them reach 20
    assert!(p.warnings(&ctx(18, None)).is_empty());
    // the velocity-command step with g = 0.75 at γ = 8, dt = 0.033: λ < 8.820, k = 8
    let mut p8 = p;
    p8.gamma = 8.0;
    let vc = |robots| WarnCtx {
        dt: 0.033,
        robots,
        groups: 3,
        topology_lambda_max: None,
        command_gain: Some(0.75),
    };
    assert!(p8.warnings(&vc(7)).is_empty());
    let w = p8.warnings(&vc(8));
    assert!(
        w.len() == 1 && w[0].contains("8 or more") && w[0].contains("8.820"),
        "{w:?}"
    );
    let w = p.warnings(&ctx(20, None));
    assert_eq!(w.len(), 1);
    assert!(
        w[0].contains("controller.gamma = 5") && w[0].contains("19 or more"),
        "{w:?}"
    );
    let s1 = params(RadialScenario::Topology);
    assert!(
        s1.warnings(&ctx(100, Some(4.0))).is_empty(),
        "a ring is fine"
    );
    let w = s1.warnings(&ctx(100, Some(25.0)));
    assert!(w.len() == 1 && w[0].contains("λ_max(L) = 25.000"), "{w:?}");
    // 33 groups fit the memory (32 higher groups at most), 34 may not
    let groups = |g| WarnCtx {
        groups: g,
        ..ctx(10, None)
    };
    assert!(p.warnings(&groups(MEMORY_CAPACITY + 1)).is_empty());
    let w = p.warnings(&groups(MEMORY_CAPACITY + 2));
    assert!(
        w.len() == 1 && w[0].contains("34 groups") && w[0].contains("at most 32"),
        "{w:?}"
    );
}

fn robot(group: u16, level: u32, theta: f64) -> Radial {
    let mut r = Radial::new(
        params(RadialScenario::Reference { point: [0.0, 0.0] }),
        group,
        &mut rand_chacha::ChaCha8Rng::seed_from_u64(0),
    );
    r.level = level;
    r.theta = theta;
    r
}

fn msg(group: u16, level: u32) -> RadialMsg {
    RadialMsg {
        group,
        level,
        memory: Memory::default(),
        theta: 0.0,
        theta_dot: 0.0,
        z: [0.0; 2],
        z_dot: [0.0; 2],
        u_hat: [0.0; 2],
    }
}

#[test]
fn meeting_a_lower_group_moves_one_circle_outside_it() {
    let mut i = robot(2, 1, 0.0);
    i.memory.insert(5, 3);
    i.heuristic_step(&msg(0, 1)); // lines 6–11, r_j = r_i
    assert_eq!(i.level, 2);
    assert!(
        i.memory.is_empty(),
        "memory is reset when the radius changes"
    );
    i.heuristic_step(&msg(1, 3)); // r_j > r_i: r_i = r_j + d (prose), not r_i + d
    assert_eq!(i.level, 4);
    i.heuristic_step(&msg(1, 2)); // r_j < r_i: nothing
    assert_eq!(i.level, 4);
    i.heuristic_step(&msg(3, 9)); // higher group never pushes me
    assert_eq!(i.level, 4);
}

#[test]
fn same_group_propagates_the_larger_radius() {
    let mut i = robot(1, 1, 0.0);
    i.heuristic_step(&msg(1, 3));
    assert_eq!(i.level, 3);
    i.heuristic_step(&msg(1, 2)); // smaller: kept
    assert_eq!(i.level, 3);
    let mut lowest = robot(0, 1, 0.0);
    lowest.heuristic_step(&msg(0, 1));
    assert_eq!(
        lowest.level, 1,
        "the lowest group never leaves d (Theorem 3)"
    );
}

#[test]
fn memory_rule_frees_a_stuck_robot() {
    // A (group 0, circle 1) meets X (group 1, circle 2) and remembers it.
    let mut a = robot(0, 1, 0.0);
    a.heuristic_step(&msg(1, 2));
    assert_eq!(a.memory.entries().collect::<Vec<_>>(), [(1, 2)]);
    a.heuristic_step(&msg(2, 1)); // not outside: not stored
    assert_eq!(a.memory.entries().collect::<Vec<_>>(), [(1, 2)]);
    // Y (group 2) stuck on circle 2 with X, never meeting X, hears A's memory.
    let mut y = robot(2, 2, 0.0);
    let mut from_a = msg(0, 1);
    from_a.memory = a.memory;
    y.heuristic_step(&from_a);
    // lines 6–11 do not fire (A is inside Y); line 23: h_Y > h_X and r_Y ≤ r_X → r_X + d
    assert_eq!(y.level, 3);
    // a robot of the remembered group itself (or lower) is not pushed by it
    let mut x2 = robot(1, 2, 0.0);
    x2.heuristic_step(&from_a);
    assert_eq!(x2.level, 2);
}

#[test]
fn the_author_scripts_memory_rule_differs_where_the_listing_is_garbled() {
    let author = |group, level| {
        let mut r = robot(group, level, 0.0);
        r.params.memory_rule = MemoryRule::AuthorScript;
        r
    };
    // only the next circle out is remembered
    let mut a = author(0, 1);
    a.heuristic_step(&msg(1, 3));
    assert!(a.memory.is_empty());
    a.heuristic_step(&msg(1, 2));
    assert_eq!(a.memory.entries().collect::<Vec<_>>(), [(1, 2)]);
    // a same-group neighbour on my own circle empties the memory (the listing keeps it)
    let mut listing = robot(0, 1, 0.0);
    listing.heuristic_step(&msg(1, 2));
    listing.heuristic_step(&msg(0, 1));
    assert_eq!(listing.memory.entries().collect::<Vec<_>>(), [(1, 2)]);
    a.heuristic_step(&msg(0, 1));
    assert!(a.memory.is_empty());
    // a hit moves one circle out from my own radius, not from the remembered one
    let mut m = Memory::default();
    m.insert(1, 5);
    let mut from = msg(0, 1);
    from.memory = m;
    let mut y = author(2, 2);
    y.heuristic_step(&from);
    assert_eq!(y.level, 3);
    let mut y = robot(2, 2, 0.0);
    y.heuristic_step(&from);
    assert_eq!(y.level, 6, "the listing: r_k + d");
}

/// The heuristic as it was written before lines 23–26 became one maximum (listing rule):
/// every entry in turn.
fn heuristic_entry_by_entry(me: &mut Radial, j: &RadialMsg) {
    let hi = me.group;
    if hi > j.group && j.level >= me.level {
        me.memory.clear();
        me.level = j.level + 1;
    }
    if hi == j.group && j.level > me.level {
        me.memory.clear();
        me.level = j.level;
    }
    if j.group > hi && j.level > me.level {
        me.memory.insert(j.group, j.level);
    }
    for (hk, lk) in j.memory.entries() {
        if hi > hk && me.level <= lk {
            me.memory.clear();
            me.level = lk + 1;
        }
    }
}

#[test]
fn the_listings_memory_hits_as_one_maximum_equal_the_loop() {
    use rand::Rng;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(17);
    for _ in 0..20_000 {
        let mut me = robot(rng.random_range(0..6), rng.random_range(1..8), 0.0);
        me.memory
            .insert(rng.random_range(0..6), rng.random_range(1..8));
        let mut j = msg(rng.random_range(0..6), rng.random_range(1..8));
        for _ in 0..rng.random_range(0..6) {
            j.memory
                .insert(rng.random_range(0..6), rng.random_range(0..9));
        }
        let mut want = me.clone();
        heuristic_entry_by_entry(&mut want, &j);
        me.heuristic_step(&j);
        assert_eq!((me.level, me.memory), (want.level, want.memory));
    }
}

#[test]
fn a_message_serialises_with_the_fields_in_their_wire_order() {
    // the field order of the message before its repr(C) layout
    #[derive(Serialize)]
    struct Before {
        group: u16,
        level: u32,
        memory: Memory,
        theta: f64,
        theta_dot: f64,
        z: [f64; 2],
        z_dot: [f64; 2],
        u_hat: [f64; 2],
    }
    let mut m = msg(3, 7);
    m.memory.insert(4, 9);
    m.memory.insert(6, 8);
    m.theta = 1.25;
    m.theta_dot = -0.5;
    m.z = [1.0, 2.0];
    m.z_dot = [3.0, 4.0];
    m.u_hat = [5.0, 6.0];
    let b = Before {
        group: m.group,
        level: m.level,
        memory: m.memory,
        theta: m.theta,
        theta_dot: m.theta_dot,
        z: m.z,
        z_dot: m.z_dot,
        u_hat: m.u_hat,
    };
    let cfg = bincode::config::standard();
    assert_eq!(
        bincode::serde::encode_to_vec(m, cfg).unwrap(),
        bincode::serde::encode_to_vec(&b, cfg).unwrap()
    );
    let json = serde_json::to_string(&m).unwrap();
    assert_eq!(json, serde_json::to_string(&b).unwrap());
    assert_eq!(serde_json::from_str::<RadialMsg>(&json).unwrap(), m);
}

#[test]
fn memory_keeps_one_entry_per_group_and_serialises_compactly() {
    let mut m = Memory::default();
    assert!(m.insert(3, 2));
    assert!(m.insert(3, 5));
    assert!(m.insert(3, 4));
    assert_eq!(m.entries().collect::<Vec<_>>(), [(3, 5)]);
    let cfg = bincode::config::standard();
    let mut msg = msg(1, 1);
    msg.memory = m;
    let bytes = bincode::serde::encode_to_vec(msg, cfg).unwrap();
    let (back, _): (RadialMsg, usize) = bincode::serde::decode_from_slice(&bytes, cfg).unwrap();
    assert_eq!(back, msg);
    for g in 0..MEMORY_CAPACITY as u16 + 3 {
        m.insert(100 + g, 1);
    }
    assert_eq!(m.entries().len(), MEMORY_CAPACITY);
}

/// The lowest group kept beside the entries is the lowest of the entries, however the
/// memory was made (inserts, a clear, a full memory, a decoded message), and with it the
/// author's rule skips no scan that would have acted: random robots against the rule's
/// loop over every entry.
#[test]
fn the_lowest_group_beside_the_memory_is_kept_and_skips_only_idle_scans() {
    use rand::Rng;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(23);
    let cfg = bincode::config::standard();
    let lowest_by_scan = |m: &Memory| m.entries().map(|(g, _)| g).min();
    for _ in 0..20_000 {
        let mut m = Memory::default();
        for _ in 0..rng.random_range(0..40) {
            if rng.random_range(0..10) == 0 {
                m.clear();
            }
            m.insert(rng.random_range(0..40), rng.random_range(0..9));
        }
        let mut j = msg(rng.random_range(0..6), rng.random_range(1..8));
        j.memory = m;
        let bytes = bincode::serde::encode_to_vec(j, cfg).unwrap();
        let (back, _): (RadialMsg, usize) = bincode::serde::decode_from_slice(&bytes, cfg).unwrap();
        for mem in [&m, &back.memory] {
            for g in 0..42 {
                let want = lowest_by_scan(mem).is_some_and(|l| l < g);
                assert_eq!(mem.has_group_below(g), want, "{mem:?}, group {g}");
            }
        }
        // the author's rule, entry by entry, with no skip
        let mut me = robot(rng.random_range(0..6), rng.random_range(1..8), 0.0);
        me.params.memory_rule = MemoryRule::AuthorScript;
        let mut want = me.clone();
        let hi = want.group;
        if hi > j.group && j.level >= want.level {
            want.memory.clear();
            want.level = j.level + 1;
        }
        if hi == j.group && j.level >= want.level {
            want.memory.clear();
            want.level = j.level;
        }
        if j.group > hi && j.level == want.level + 1 {
            want.memory.insert(j.group, j.level);
        }
        for (hk, lk) in j.memory.entries() {
            if hi > hk && want.level <= lk {
                want.memory.clear();
                want.level += 1;
            }
        }
        me.heuristic_step(&j);
        assert_eq!((me.level, me.memory), (want.level, want.memory));
    }
}

#[test]
fn wrap_tau_is_rem_euclid_bit_for_bit() {
    use rand::Rng;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(9);
    let mut xs = vec![
        0.0,
        -0.0,
        TAU,
        -TAU,
        TAU - 1e-16,
        -1e-300,
        f64::NAN,
        f64::INFINITY,
        1e300,
    ];
    for _ in 0..20_000 {
        xs.push(rng.random_range(-20.0..20.0));
        xs.push(f64::from_bits(rng.random()));
    }
    for &x in &xs {
        assert_eq!(wrap_tau(x).to_bits(), x.rem_euclid(TAU).to_bits(), "x {x}");
    }
}

/// `Sides` (selects and one flag) gives the bits of the reading it replaced — an `Option`
/// per side, taken when empty or when `rel < left` / `rel > right` — on random angles
/// with repeats, a coincident one, NaN and infinities among them.
#[test]
fn sides_by_selects_equal_an_option_per_side() {
    use rand::Rng;
    fn reference(theta: f64, theta_dot: f64, ms: &[RadialMsg]) -> (f64, f64) {
        let mut left: Option<(f64, f64)> = None;
        let mut right: Option<(f64, f64)> = None;
        for m in ms {
            let rel = wrap_tau(m.theta - theta);
            if rel == 0.0 {
                continue;
            }
            if left.is_none_or(|(a, _)| rel < a) {
                left = Some((rel, m.theta_dot));
            }
            if right.is_none_or(|(a, _)| rel > a) {
                right = Some((rel, m.theta_dot));
            }
        }
        match (left, right) {
            (Some((l, ld)), Some((r, rd))) => ((l + r - TAU) / 2.0, (ld + rd) / 2.0 - theta_dot),
            _ => (0.0, 0.0),
        }
    }
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(17);
    let specials = [f64::NAN, f64::INFINITY, -f64::INFINITY, 0.0, TAU];
    for case in 0..20_000 {
        let theta = rng.random_range(0.0..TAU);
        let k = rng.random_range(0..8);
        let ms: Vec<RadialMsg> = (0..k)
            .map(|_| {
                let mut m = msg(0, 1);
                m.theta = match rng.random_range(0..10) {
                    0 => theta, // coincident: neither side
                    1 => specials[rng.random_range(0..specials.len())],
                    2 => (theta + 1.0) % TAU, // repeats across messages
                    _ => rng.random_range(0.0..TAU),
                };
                m.theta_dot = rng.random_range(-1.0..1.0);
                m
            })
            .collect();
        let mut sides = Sides::default();
        for m in &ms {
            sides.add(theta, m);
        }
        let (got, want) = (sides.error(0.25), reference(theta, 0.25, &ms));
        assert_eq!(
            (got.0.to_bits(), got.1.to_bits()),
            (want.0.to_bits(), want.1.to_bits()),
            "case {case}: θ {theta}, {:?}",
            ms.iter().map(|m| m.theta).collect::<Vec<_>>()
        );
    }
}

#[test]
fn neighbour_angle_error_is_eq_4_39() {
    let i = robot(0, 1, 1.0);
    let mut a = msg(0, 1);
    a.theta = 1.5; // 0.5 ahead
    let mut b = msg(0, 1);
    b.theta = 0.2; // 0.8 behind → θ̃ = 2π − 0.8
    let (bar, _) = i.neighbour_angle_error([a, b].iter());
    // ((0.5) + (2π − 0.8) − 2π)/2 = −0.15: move towards the midpoint of the gap
    assert!((bar - (-0.15)).abs() < 1e-12, "{bar}");
    let (bar, _) = i.neighbour_angle_error([a].iter()); // one neighbour: aim opposite
    assert!((bar - (0.5 - std::f64::consts::PI)).abs() < 1e-12);
    assert_eq!(i.neighbour_angle_error(std::iter::empty()), (0.0, 0.0));
}

#[test]
fn complete_law_matches_hand_computation() {
    // One robot alone, Scenario 2, at q = (1, 2), v = (0.5, 0), θ = 0, θ̇ = 0, r = d = 2.4.
    let mut i = robot(0, 1, 0.0);
    let p = i.params;
    let obs = Observation {
        tick: 0,
        time: 0.0,
        state: BodyState {
            position: Vec3::new(1.0, 2.0, 0.0),
            velocity: Vec3::new(0.5, 0.0, 0.0),
        },
        inbox: Inbox::empty(),
    };
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
    let mut ctx = StepCtx {
        tick: 0,
        time: 0.0,
        dt: 0.02,
        robot: RobotId(0),
        group: GroupId(0),
        rng: &mut rng,
    };
    let mut out = Action::default();
    i.step(&mut ctx, &obs, &mut out);
    // z = (1 + 2.4, 2), ż = (0.5, 0); û = −z − γż = (−3.4 − 2.5, −2)      (4.34)
    // ũ = k_β k_ω / r = 10·0.1/2.4                                          (4.37)
    // δ̈ = (−r(ũ·0 + 0), r(ũ·1 − 0)) = (0, 2.4ũ) = (0, 1);  u = û − δ̈      (4.40)
    let ut = p.kbeta * p.komega / 2.4;
    assert!((out.accel.x - (-5.9)).abs() < 1e-12, "{}", out.accel.x);
    assert!(
        (out.accel.y - (-2.0 - 2.4 * ut)).abs() < 1e-12,
        "{}",
        out.accel.y
    );
    assert_eq!(out.columns[0], 2.4);
    let sent = *out.outbox.get(Channel::Range).unwrap();
    assert_eq!(sent.z, [3.4, 2.0]);
    assert!(out.outbox.get(Channel::Topology).is_none());
    // θ̇ ← ũ dt (semi-implicit), θ ← θ̇ dt
    assert!((i.theta_dot - ut * 0.02).abs() < 1e-15);
    assert!((i.theta - ut * 0.02 * 0.02).abs() < 1e-15);
}

#[test]
fn consensus_term_sums_neighbours_eq_4_33() {
    let mut i = Radial::new(
        params(RadialScenario::Topology),
        0,
        &mut rand_chacha::ChaCha8Rng::seed_from_u64(0),
    );
    i.theta = 0.0;
    let mut n1 = msg(1, 1);
    n1.z = [1.0, 1.0];
    let mut n2 = msg(1, 1);
    n2.z = [-1.0, 3.0];
    n2.z_dot = [0.0, 1.0];
    let msgs = [n1, n2];
    let dels = [
        Delivery {
            from: RobotId(1),
            channel: Channel::Topology,
            index: 0,
        },
        Delivery {
            from: RobotId(2),
            channel: Channel::Topology,
            index: 1,
        },
    ];
    let obs = Observation {
        tick: 0,
        time: 0.0,
        state: BodyState {
            position: Vec3::new(-2.4, 0.0, 0.0),
            velocity: Vec3::zeros(),
        },
        inbox: Inbox {
            deliveries: &dels,
            messages: &msgs,
        },
    };
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
    let mut ctx = StepCtx {
        tick: 0,
        time: 0.0,
        dt: 0.02,
        robot: RobotId(0),
        group: GroupId(0),
        rng: &mut rng,
    };
    let mut out = Action::default();
    i.step(&mut ctx, &obs, &mut out);
    // z_i = 0, ż_i = 0: û = −[(0−1)+(0+1)] , −[(0−1) + (0−3) + γ(0−1)] = (0, 4 + 5)
    let ut = 10.0 * 0.1 / 2.4;
    assert!((out.accel.x - 0.0).abs() < 1e-12);
    assert!((out.accel.y - (9.0 - 2.4 * ut)).abs() < 1e-12);
    assert!(out.outbox.get(Channel::Topology).is_some());
}

#[test]
fn neighbour_prediction_advances_z_by_one_tick() {
    let mut p = params(RadialScenario::Topology);
    p.predict_neighbours = true;
    let mut i = Radial::new(p, 0, &mut rand_chacha::ChaCha8Rng::seed_from_u64(0));
    i.theta = 0.0;
    let mut n1 = msg(1, 1);
    n1.z = [1.0, 0.0];
    n1.z_dot = [2.0, 0.0];
    n1.u_hat = [10.0, 0.0];
    let msgs = [n1];
    let dels = [Delivery {
        from: RobotId(1),
        channel: Channel::Topology,
        index: 0,
    }];
    let obs = Observation {
        tick: 0,
        time: 0.0,
        state: BodyState {
            position: Vec3::new(-2.4, 0.0, 0.0),
            velocity: Vec3::zeros(),
        },
        inbox: Inbox {
            deliveries: &dels,
            messages: &msgs,
        },
    };
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
    let mut ctx = StepCtx {
        tick: 0,
        time: 0.0,
        dt: 0.1,
        robot: RobotId(0),
        group: GroupId(0),
        rng: &mut rng,
    };
    let mut out = Action::default();
    i.step(&mut ctx, &obs, &mut out);
    // ż_j ← 2 + 0.1·10 = 3, z_j ← 1 + 0.1·3 = 1.3; û_x = −[(0 − 1.3) + 5(0 − 3)] = 16.3
    assert!((out.accel.x - 16.3).abs() < 1e-12, "{}", out.accel.x);
}
