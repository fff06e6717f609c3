//! Tests of the abstraction controller, with a small all-to-all driver: one-tick message delay,
//! Group and Global channels in (channel, sender id) order, and the engine's integrator.

use super::*;
use crate::contract::{Delivery, Inbox};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// N controllers stepped like the engine does, without the engine.
struct Driver {
    ctrls: Vec<AbstractionController>,
    states: Vec<BodyState>,
    groups: Vec<GroupId>,
    integ: Integrator,
    tick: u64,
    /// Last tick's broadcasts, by robot: (Group, Global).
    sent: Vec<(Option<AbstractionMsg>, Option<AbstractionMsg>)>,
    actions: Vec<Action<AbstractionMsg>>,
    rng: ChaCha8Rng,
    /// Smallest distance between two robots seen so far.
    min_dist: f64,
    messages: Vec<AbstractionMsg>,
    deliveries: Vec<Delivery>,
}

impl Driver {
    fn new(params: AbstractionParams, positions: &[Vec3], groups: &[GroupId], dt: f64) -> Self {
        let m = groups.iter().map(|g| g.index() + 1).max().unwrap_or(0);
        let mut sizes = vec![0u32; m];
        for g in groups {
            sizes[g.index()] += 1;
        }
        let ctrls = (0..positions.len())
            .map(|i| AbstractionController::new(params, RobotId(i as u32), groups[i], &sizes))
            .collect();
        let states = positions
            .iter()
            .map(|&position| BodyState {
                position,
                velocity: Vec3::zeros(),
            })
            .collect();
        let mut d = Self {
            ctrls,
            states,
            groups: groups.to_vec(),
            integ: Integrator {
                dt,
                substeps: params.substeps,
                max_speed: params.max_speed,
            },
            tick: 0,
            sent: vec![(None, None); positions.len()],
            actions: (0..positions.len()).map(|_| Action::default()).collect(),
            rng: ChaCha8Rng::seed_from_u64(7),
            min_dist: f64::INFINITY,
            messages: Vec::new(),
            deliveries: Vec::new(),
        };
        d.track();
        d
    }

    fn track(&mut self) {
        for a in 0..self.states.len() {
            for b in a + 1..self.states.len() {
                let dist = (self.states[a].position - self.states[b].position).norm();
                self.min_dist = self.min_dist.min(dist);
            }
        }
    }

    fn step(&mut self) {
        let n = self.states.len();
        self.messages.clear();
        let mut slot = vec![(u32::MAX, u32::MAX); n];
        for j in 0..n {
            if let Some(m) = self.sent[j].0 {
                slot[j].0 = self.messages.len() as u32;
                self.messages.push(m);
            }
            if let Some(m) = self.sent[j].1 {
                slot[j].1 = self.messages.len() as u32;
                self.messages.push(m);
            }
        }
        for i in 0..n {
            self.deliveries.clear();
            for j in 0..n {
                if j != i && self.groups[j] == self.groups[i] && slot[j].0 != u32::MAX {
                    self.deliveries.push(Delivery {
                        from: RobotId(j as u32),
                        channel: Channel::Group,
                        index: slot[j].0,
                    });
                }
            }
            for j in 0..n {
                if j != i && slot[j].1 != u32::MAX {
                    self.deliveries.push(Delivery {
                        from: RobotId(j as u32),
                        channel: Channel::Global,
                        index: slot[j].1,
                    });
                }
            }
            let obs = Observation {
                tick: self.tick,
                time: self.tick as f64 * self.integ.dt,
                state: self.states[i],
                inbox: Inbox {
                    deliveries: &self.deliveries,
                    messages: &self.messages,
                },
            };
            let mut ctx = StepCtx {
                tick: self.tick,
                time: obs.time,
                dt: self.integ.dt,
                robot: RobotId(i as u32),
                group: self.groups[i],
                rng: &mut self.rng,
            };
            self.actions[i].clear();
            self.ctrls[i].step(&mut ctx, &obs, &mut self.actions[i]);
        }
        for i in 0..n {
            let a = &mut self.actions[i];
            assert!(a.accel.iter().all(|x| x.is_finite()), "non-finite accel");
            self.sent[i] = (
                a.outbox.take(Channel::Group),
                a.outbox.take(Channel::Global),
            );
            let u = a.accel;
            self.integ.step(&mut self.states[i], &u);
        }
        self.tick += 1;
        self.track();
    }

    fn positions(&self) -> Vec<Vec3> {
        self.states.iter().map(|s| s.position).collect()
    }

    fn intersection(&self, dims: u8) -> f64 {
        let alive = vec![true; self.states.len()];
        disc_intersection(&self.positions(), &self.groups, &alive, dims)
    }

    fn fallbacks(&self) -> u64 {
        self.ctrls.iter().map(|c| c.stats().fallbacks()).sum()
    }

    fn solves(&self) -> u64 {
        self.ctrls.iter().map(|c| c.stats().qp_solves).sum()
    }

    fn nonfinite(&self) -> u64 {
        self.ctrls.iter().map(|c| c.stats().nonfinite).sum()
    }
}

/// `m` groups of `n` robots, uniform in a box of side `side` (cube in 3D), group of robot i =
/// i mod m (well mixed), redrawn when two robots start closer than `min_gap`.
fn mixed(
    m: usize,
    n: usize,
    side: f64,
    dims: u8,
    min_gap: f64,
    seed: u64,
) -> (Vec<Vec3>, Vec<GroupId>) {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut pos: Vec<Vec3> = Vec::with_capacity(m * n);
    while pos.len() < m * n {
        let mut q = Vec3::zeros();
        for k in 0..dims as usize {
            q[k] = (rng.random::<f64>() - 0.5) * side;
        }
        if pos.iter().all(|p| (p - q).norm() >= min_gap) {
            pos.push(q);
        }
    }
    let groups = (0..m * n).map(|i| GroupId((i % m) as u16)).collect();
    (pos, groups)
}

/// One group's S_k for all its members, from the same code the controller runs.
fn group_inputs(params: AbstractionParams, q: &[Vec3], v: &[Vec3]) -> (Vec<Vec3>, GroupState, f64) {
    let n = q.len();
    let mut c = AbstractionController::new(params, RobotId(0), GroupId(0), &[n as u32]);
    for j in 0..n {
        c.table[j] = Some(AbstractionMsg {
            tick: 0,
            group: 0,
            q: q[j].into(),
            v: v[j].into(),
            u: [0.0; 3],
        });
    }
    // predict with dt → 0 leaves the states as given (u = 0, age 1: q += dt·v)
    c.predict(1, 0.0);
    c.segregation();
    let st = c.acc[0].state;
    let sdes = params.sigma_des_for(n as u32);
    let u_sigma = -params.k1 * st.sigma_dot + params.k2 * (sdes - st.sigma);
    ((0..n).map(|j| c.s[j]).collect(), st, u_sigma)
}

fn phi(q: &[Vec3]) -> (Vec3, f64) {
    let n = q.len() as f64;
    let mu = q.iter().sum::<Vec3>() / n;
    let sigma = q.iter().map(|p| (p - mu).norm_squared()).sum::<f64>() / n;
    (mu, sigma)
}

/// φ̈ along q(t) = q + t v + ½t² u at t = 0, by central differences.
fn phi_ddot(q: &[Vec3], v: &[Vec3], u: &[Vec3], h: f64) -> (Vec3, f64) {
    let at = |t: f64| -> Vec<Vec3> {
        (0..q.len())
            .map(|k| q[k] + v[k] * t + u[k] * (0.5 * t * t))
            .collect()
    };
    let (mp, sp) = phi(&at(h));
    let (m0, s0) = phi(&at(0.0));
    let (mm, sm) = phi(&at(-h));
    (
        (mp - 2.0 * m0 + mm) / (h * h),
        (sp - 2.0 * s0 + sm) / (h * h),
    )
}

#[test]
fn phi_ddot_equals_u_tilde() {
    for dims in [2u8, 3] {
        let params = AbstractionParams::new(dims, 1.0, 0.02);
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let mut rnd = || {
            let mut x = Vec3::zeros();
            for k in 0..dims as usize {
                x[k] = rng.random::<f64>() - 0.5;
            }
            x
        };
        let q: Vec<Vec3> = (0..5).map(|_| rnd()).collect();
        let v: Vec<Vec3> = (0..5).map(|_| rnd()).collect();
        let (s, st, u_sigma) = group_inputs(params, &q, &v);
        // alone: U^μ = F = 0, so φ̈ should be (0, U^σ)                              (3.26)
        let (mu_dd, sigma_dd) = phi_ddot(&q, &v, &s, 1e-4);
        assert!(mu_dd.norm() < 1e-6, "{mu_dd:?}");
        assert!(
            (sigma_dd - u_sigma).abs() < 1e-5 * (1.0 + u_sigma.abs()),
            "{dims}D: σ̈ = {sigma_dd}, U^σ = {u_sigma}"
        );
        // the printed (3.32), factor (q − μ)/σ, doubles the bracket and misses (3.26)
        let w = -2.0 * st.sigma_prime + u_sigma;
        let printed: Vec<Vec3> = q.iter().map(|p| (p - st.mu) * (w / st.sigma)).collect();
        let (_, sigma_dd_printed) = phi_ddot(&q, &v, &printed, 1e-4);
        assert!(
            (sigma_dd_printed - (2.0 * u_sigma - 2.0 * st.sigma_prime)).abs() < 1e-4,
            "{sigma_dd_printed}"
        );
        assert!((sigma_dd_printed - u_sigma).abs() > 0.1);
        // σ̇ (3.31) and σ' (3.22) are the derivatives they claim to be
        let (_, sp) = phi(&q
            .iter()
            .zip(&v)
            .map(|(a, b)| a + b * 1e-6)
            .collect::<Vec<_>>());
        let (_, sm) = phi(&q
            .iter()
            .zip(&v)
            .map(|(a, b)| a - b * 1e-6)
            .collect::<Vec<_>>());
        assert!(((sp - sm) / 2e-6 - st.sigma_dot).abs() < 1e-6);
    }
}

#[test]
fn phi_ddot_equals_u_tilde_with_a_neighbour_group() {
    // two groups: U^μ_0 = F_0 of (3.16) from group 1's abstraction
    let params = AbstractionParams::new(2, 1.0, 0.02);
    let (pos, groups) = mixed(2, 4, 1.0, 2, 0.05, 11);
    let mut c = AbstractionController::new(params, RobotId(0), GroupId(0), &[4, 4]);
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let vel: Vec<Vec3> = (0..8)
        .map(|_| Vec3::new(rng.random::<f64>() - 0.5, rng.random::<f64>() - 0.5, 0.0))
        .collect();
    for j in 0..8 {
        c.table[j] = Some(AbstractionMsg {
            tick: 0,
            group: groups[j].0,
            q: pos[j].into(),
            v: vel[j].into(),
            u: [0.0; 3],
        });
    }
    c.predict(1, 0.0);
    c.segregation();
    let members: Vec<usize> = (0..8).filter(|&j| groups[j].0 == 0).collect();
    let q: Vec<Vec3> = members.iter().map(|&j| pos[j]).collect();
    let v: Vec<Vec3> = members.iter().map(|&j| vel[j]).collect();
    let s: Vec<Vec3> = members.iter().map(|&j| c.s[j]).collect();
    let (mu_dd, _) = phi_ddot(&q, &v, &s, 1e-4);
    let f = c.force[0];
    assert!(f.norm() > 1e-3, "a neighbour within r pushes: {f:?}");
    assert!((mu_dd - f).norm() < 1e-6, "{mu_dd:?} vs {f:?}");
    assert_eq!(c.nbrs[0], 1);
}

#[test]
fn prediction_is_exact_and_first_tick_is_zero() {
    // Fault-free: every robot's view of every robot at tick k (the tick-(k−1) broadcast
    // advanced with the engine's integrator) is the true state, bit for bit, itself included.
    let mut p = AbstractionParams::new(2, 1.0, 0.02);
    for (substeps, max_speed) in [(1, None), (4, Some(0.3))] {
        p.substeps = substeps;
        p.max_speed = max_speed;
        let (pos, groups) = mixed(2, 3, 1.0, 2, 0.1, 1);
        let mut d = Driver::new(p, &pos, &groups, 0.02);
        d.step();
        assert!(d.actions.iter().all(|a| a.accel == Vec3::zeros()));
        for _ in 0..40 {
            let before = d.states.clone();
            d.step();
            for c in &d.ctrls {
                for j in 0..6 {
                    assert_eq!(c.q[j], before[j].position);
                    assert_eq!(c.v[j], before[j].velocity);
                }
            }
        }
    }
}

#[test]
fn segregates_4x5_in_2d_without_collisions() {
    // d = 1, R_b = 0.02 (δ = 0.04), 20 robots uniform in a 2 × 2 box (min start gap 3R_b).
    let params = AbstractionParams::new(2, 1.0, 0.02);
    let (pos, groups) = mixed(4, 5, 2.0, 2, 0.06, 42);
    let mut d = Driver::new(params, &pos, &groups, 0.02);
    let i0 = d.intersection(2);
    assert!(i0 > 0.5, "starts mixed: {i0}");
    let mut done = None;
    for t in 0..6000 {
        d.step();
        if t % 50 == 0 && d.intersection(2) == 0.0 {
            done = Some(d.tick);
            break;
        }
    }
    eprintln!(
        "4x5 2D: segregated at tick {done:?}, min dist {:.4}, QPs {}, fallbacks {}",
        d.min_dist,
        d.solves(),
        d.fallbacks()
    );
    assert!(done.is_some(), "not segregated: {}", d.intersection(2));
    assert!(
        d.min_dist >= 2.0 * params.robot_radius,
        "collision: {}",
        d.min_dist
    );
    assert_eq!(d.nonfinite(), 0);
}

/// Outcome of one driver run (read through `Debug` in the measurements).
#[derive(Debug)]
#[allow(dead_code)]
struct Run {
    /// Tick from which the intersection stayed zero to the end of the run.
    segregated_at: Option<u64>,
    ticks: u64,
    min_dist: f64,
    solves: u64,
    fallbacks: u64,
    nonfinite: u64,
    final_intersection: f64,
    /// Smallest σ_j/σ_j^des seen (overshoot towards the singular σ = 0).
    min_sigma_ratio: f64,
    /// At the end, over the groups: smallest and largest distance from a centre to its
    /// nearest other centre (d for an α-lattice; beyond r a group has left every neighbour).
    nearest_centre: (f64, f64),
    /// At the end, mean |B_i| over the robots (Fig. 5.3).
    mean_neighbours: f64,
}

/// `m`×`n` robots mixed in a box of side `side` (seed), run at dt = 0.02 up to `ticks`, or until
/// the intersection has stayed zero for 500 ticks (checked every 10 ticks).
fn run(params: AbstractionParams, m: usize, n: usize, side: f64, seed: u64, ticks: u64) -> Run {
    run_hold(params, m, n, side, seed, ticks, 500)
}

/// [`run`], stopping `hold` ticks after segregation.
fn run_hold(
    params: AbstractionParams,
    m: usize,
    n: usize,
    side: f64,
    seed: u64,
    ticks: u64,
    hold: u64,
) -> Run {
    let dims = params.dims;
    let (pos, groups) = mixed(m, n, side, dims, 3.0 * params.robot_radius, seed);
    let mut d = Driver::new(params, &pos, &groups, 0.02);
    let mut segregated_at = None;
    let mut min_sigma_ratio = f64::INFINITY;
    let alive = vec![true; pos.len()];
    while d.tick < ticks {
        d.step();
        if d.tick % 10 == 0 {
            for s in abstractions(&d.positions(), &groups, &alive, dims)
                .iter()
                .flatten()
            {
                min_sigma_ratio = min_sigma_ratio.min(s.sigma / params.sigma_des_for(s.count));
            }
            if d.intersection(dims) == 0.0 {
                segregated_at.get_or_insert(d.tick);
            } else {
                segregated_at = None;
            }
            if segregated_at.is_some_and(|t| d.tick >= t + hold) {
                break;
            }
        }
    }
    let ab: Vec<GroupState> = abstractions(&d.positions(), &groups, &alive, dims)
        .into_iter()
        .flatten()
        .collect();
    let mut nearest_centre = (f64::INFINITY, 0.0f64);
    for a in &ab {
        let near = ab
            .iter()
            .filter(|b| *b != a)
            .map(|b| (a.mu - b.mu).norm())
            .fold(f64::INFINITY, f64::min);
        nearest_centre = (nearest_centre.0.min(near), nearest_centre.1.max(near));
    }
    let mean_neighbours = d.actions.iter().map(|a| a.columns[0]).sum::<f64>() / pos.len() as f64;
    Run {
        nearest_centre,
        mean_neighbours,
        segregated_at,
        ticks: d.tick,
        min_dist: d.min_dist,
        solves: d.solves(),
        fallbacks: d.fallbacks(),
        nonfinite: d.nonfinite(),
        final_intersection: d.intersection(dims),
        min_sigma_ratio,
    }
}

/// The measurements quoted in the module docs and the report:
/// `cargo test -p swarmseg-control measure_ -- --ignored --nocapture`.
#[test]
#[ignore]
fn measure_dissipation_rules() {
    for mode in [
        Dissipation::Predicted,
        Dissipation::Literal,
        Dissipation::Off,
    ] {
        let mut p = AbstractionParams::new(2, 1.0, 0.02);
        p.dissipation = mode;
        let mut collided = 0;
        let mut seg = 0;
        let mut fallbacks = 0;
        let runs = 20;
        for seed in 0..runs {
            let r = run(p, 4, 5, 2.0, seed, 10_000);
            eprintln!("{mode:?} seed {seed}: {r:?}");
            collided += u32::from(r.min_dist < 2.0 * p.robot_radius);
            seg += u32::from(r.segregated_at.is_some());
            fallbacks += r.fallbacks;
        }
        eprintln!(
            "== {mode:?}: {collided}/{runs} runs with a collision, {seg}/{runs} segregated, \
             {fallbacks} QP fallbacks"
        );
    }
}

#[test]
#[ignore]
fn measure_gain_sets() {
    for (k1, k2, ticks) in [(3.0, 1.0, 10_000), (3.0, 5.0, 10_000), (25.0, 0.05, 20_000)] {
        let mut p = AbstractionParams::new(2, 1.0, 0.02);
        p.k1 = k1;
        p.k2 = k2;
        for (m, seed) in [(4, 0), (4, 1), (8, 0)] {
            let side = if m == 4 { 2.0 } else { 3.0 };
            let r = run(p, m, 5, side, seed, ticks);
            eprintln!("k1 {k1} k2 {k2} {m}x5 seed {seed}: {r:?}");
        }
    }
}

#[test]
fn segregates_5x5_in_3d() {
    // d = 1, R_b = 0.02, 25 robots uniform in a cube of side 2.
    let p = AbstractionParams::new(3, 1.0, 0.02);
    let r = run(p, 5, 5, 2.0, 3, 4000);
    eprintln!("5x5 3D: {r:?}");
    assert!(r.segregated_at.is_some(), "{r:?}");
    assert!(r.min_dist >= 2.0 * p.robot_radius, "{r:?}");
    assert_eq!(r.nonfinite, 0);
}

#[test]
fn predicted_recheck_avoids_the_collisions_of_the_literal_rule() {
    // seed 7 of `measure_dissipation_rules`: the literal rule lets two robots touch
    let mut p = AbstractionParams::new(2, 1.0, 0.02);
    let predicted = run(p, 4, 5, 2.0, 7, 3000);
    p.dissipation = Dissipation::Literal;
    let literal = run(p, 4, 5, 2.0, 7, 3000);
    eprintln!("predicted {predicted:?}\nliteral {literal:?}");
    assert!(predicted.min_dist >= 0.04, "{predicted:?}");
    assert!(literal.min_dist < 0.04, "{literal:?}");
    assert!(predicted.segregated_at.is_some() && literal.segregated_at.is_some());
}

#[test]
fn every_robot_of_a_component_gets_the_same_qp_answer() {
    let p = AbstractionParams::new(2, 1.0, 0.02);
    let (pos, groups) = mixed(4, 5, 2.0, 2, 0.06, 1);
    let mut d = Driver::new(p, &pos, &groups, 0.02);
    let mut compared = 0;
    let mut multi_group = 0;
    for _ in 0..400 {
        d.step();
        let tick = d.tick - 1;
        // (component groups, solution) of every robot that solved a QP this tick
        let mut seen: Vec<(Vec<u16>, Vec<u64>, usize)> = Vec::new();
        for (i, c) in d.ctrls.iter().enumerate() {
            let Some((t, comp, x)) = c.last_qp() else {
                continue;
            };
            if t != tick {
                continue;
            }
            assert!(comp.contains(&groups[i].0));
            let bits: Vec<u64> = x.iter().map(|v| v.to_bits()).collect();
            match seen.iter().find(|(g, _, _)| g.as_slice() == comp) {
                Some((_, b, j)) => {
                    assert_eq!(b, &bits, "robots {j} and {i} disagree at tick {tick}");
                    compared += 1;
                    multi_group += usize::from(comp.len() > 1);
                }
                None => seen.push((comp.to_vec(), bits, i)),
            }
        }
    }
    eprintln!("{compared} agreeing pairs of QP answers, {multi_group} over several groups");
    assert!(compared > 100 && multi_group > 10);
}

/// 6 robots alternating between 2 groups on a regular hexagon of circumradius 0.5: both
/// triangles have their centroid exactly at the origin (group 1 = −group 0, coordinates whose
/// sums are exact in floating point), a critical point of V (Sec. 5.1.1.1.1).
fn hexagon(perturb: f64) -> (Vec<Vec3>, Vec<GroupId>) {
    let (c, s) = (0.25, 0.5 * 3f64.sqrt() / 2.0);
    let a = [
        Vec3::new(0.5, 0.0, 0.0),
        Vec3::new(-c, s, 0.0),
        Vec3::new(-c, -s, 0.0),
    ];
    let mut pos = Vec::new();
    let mut groups = Vec::new();
    for k in 0..3 {
        pos.push(a[k]);
        groups.push(GroupId(0));
        pos.push(-a[k]);
        groups.push(GroupId(1));
    }
    pos[0].y += perturb;
    (pos, groups)
}

#[test]
fn hexagon_is_a_critical_point_broken_by_a_tiny_perturbation() {
    let p = AbstractionParams::new(2, 1.0, 0.02);
    for (perturb, segregates) in [(0.0, false), (1e-6, true)] {
        let (pos, groups) = hexagon(perturb);
        let mut d = Driver::new(p, &pos, &groups, 0.02);
        for _ in 0..2500 {
            d.step();
        }
        let alive = [true; 6];
        let ab = abstractions(&d.positions(), &groups, &alive, 2);
        let (a, b) = (ab[0].unwrap(), ab[1].unwrap());
        let sep = (a.mu - b.mu).norm();
        let inter = d.intersection(2);
        eprintln!(
            "perturb {perturb}: |μ0 − μ1| = {sep:e}, intersection {inter}, σ {} {}",
            a.sigma, b.sigma
        );
        // either way each spread converges to σ_des and nobody collides
        assert!((a.sigma / p.sigma_des_for(3) - 1.0).abs() < 1e-3);
        assert!(d.min_dist >= 2.0 * p.robot_radius);
        if segregates {
            // Segregated. The pair does not settle at d: from coincident centres the repulsion
            // releases ψ_α(0) ≈ 1.12, the well below the cut-off r is only ψ_α(r_α) ≈ 0.16 deep,
            // and nothing damps μ̇ beyond r, so the two groups leave each other for good.
            assert_eq!(inter, 0.0);
            assert!(sep > a.radius() + b.radius(), "{sep}");
        } else {
            assert_eq!(sep, 0.0, "exact symmetry is kept");
            assert!(inter > 0.1);
        }
    }
}

#[test]
fn validation_names_field_value_and_constraint() {
    let sizes = [5, 5, 5, 5];
    let ok = AbstractionFile::new(1.0, 0.02);
    let p = validate(&ok, 1.0, &sizes, 0.02).unwrap();
    assert_eq!(p, AbstractionParams::new(2, 1.0, 0.02));
    let expect =
        |f: AbstractionFile, sizes: &[u32], dt: f64, field: &str, value: &str, needle: &str| {
            let e = validate(&f, 1.0, sizes, dt).unwrap_err();
            assert_eq!(e.field, field, "{e}");
            assert_eq!(e.value, value, "{e}");
            assert!(e.constraint.contains(needle), "{e}");
        };
    let with = |edit: &dyn Fn(&mut AbstractionFile)| {
        let mut f = ok.clone();
        edit(&mut f);
        f
    };
    expect(
        with(&|f| f.sigma_des = Some(0.0)),
        &sizes,
        0.02,
        "controller.sigma_des",
        "0",
        "> 0",
    );
    expect(
        with(&|f| f.sigma_des = Some(-1.0)),
        &sizes,
        0.02,
        "controller.sigma_des",
        "-1",
        "> 0",
    );
    expect(
        with(&|f| f.sigma_des = Some(0.06)),
        &sizes,
        0.02,
        "controller.sigma_des",
        "0.06",
        "3.29",
    );
    expect(
        with(&|f| f.d = 0.0),
        &sizes,
        0.02,
        "controller.d",
        "0",
        "> 0",
    );
    expect(
        with(&|f| f.d = f64::NAN),
        &sizes,
        0.02,
        "controller.d",
        "NaN",
        "finite",
    );
    expect(
        with(&|f| f.r = Some(1.0)),
        &sizes,
        0.02,
        "controller.r",
        "1",
        "> d",
    );
    expect(
        with(&|f| f.c = f64::INFINITY),
        &sizes,
        0.02,
        "controller.c",
        "inf",
        "finite",
    );
    expect(
        with(&|f| f.h = 1.0),
        &sizes,
        0.02,
        "controller.h",
        "1",
        "(0, 1)",
    );
    expect(
        with(&|f| f.k1 = 0.0),
        &sizes,
        0.02,
        "controller.k1",
        "0",
        "> 0",
    );
    expect(
        with(&|f| f.k1 = 150.0),
        &sizes,
        0.02,
        "controller.k1",
        "150",
        "unstable",
    );
    expect(
        with(&|f| f.k2 = 1e4),
        &sizes,
        0.02,
        "controller.k2",
        "10000",
        "unstable",
    );
    expect(ok.clone(), &sizes, 0.6, "dt", "0.6", "consensus");
    expect(ok.clone(), &sizes, 0.0, "dt", "0", "> 0");
    expect(
        with(&|f| f.robot_radius = 0.03),
        &sizes,
        0.02,
        "controller.robot_radius",
        "0.03",
        "gap",
    );
    expect(
        with(&|f| f.robot_radius = -0.01),
        &sizes,
        0.02,
        "controller.robot_radius",
        "-0.01",
        "≥ 0",
    );
    expect(
        with(&|f| f.dims = 4),
        &sizes,
        0.02,
        "controller.dims",
        "4",
        "2 or 3",
    );
    expect(
        ok.clone(),
        &[5, 1],
        0.02,
        "group_sizes",
        "group 1: 1",
        "singular",
    );
    expect(
        with(&|f| f.dissipation_gain = 2.0),
        &sizes,
        0.02,
        "controller.dissipation_gain",
        "2",
        "[0, 1]",
    );
    // σ_des too small for the bodies: 5 robots of radius 0.02 need σ ≥ 2·4/5·0.02² = 6.4e-4
    expect(
        with(&|f| f.sigma_des = Some(5e-4)),
        &sizes,
        0.02,
        "controller.robot_radius",
        "0.02",
        "2(N−1)R_b²/N",
    );
    // the file format: defaults, and unknown fields refused
    let f: AbstractionFile = serde_json::from_str(r#"{"d": 1.0, "robot_radius": 0.02}"#).unwrap();
    assert_eq!(f, ok);
    let f: AbstractionFile =
        serde_json::from_str(r#"{"d": 2.0, "robot_radius": 0.02, "dims": 3, "k1": 25, "k2": 0.05, "dissipation": "literal"}"#)
            .unwrap();
    let p = validate(&f, 1.0, &sizes, 0.02).unwrap();
    assert_eq!(
        (p.dims, p.k1, p.k2, p.dissipation),
        (3, 25.0, 0.05, Dissipation::Literal)
    );
    assert!((p.r - 2.8).abs() < 1e-12 && p.delta == 0.04);
    assert!(
        serde_json::from_str::<AbstractionFile>(r#"{"d": 1.0, "robot_radius": 0.02, "sigma": 1}"#)
            .is_err()
    );
}

#[test]
fn bad_messages_regroup_and_the_columns() {
    let p = AbstractionParams::new(2, 1.0, 0.02);
    let (pos, groups) = mixed(2, 3, 1.0, 2, 0.1, 2);
    let mut d = Driver::new(p, &pos, &groups, 0.02);
    for _ in 0..3 {
        d.step();
    }
    // a non-finite broadcast is ignored and counted; the receiver stays finite
    d.sent[1].1.as_mut().unwrap().q[0] = f64::NAN;
    d.sent[1].0.as_mut().unwrap().q[0] = f64::NAN;
    d.step();
    assert!(d.ctrls[0].stats().bad_messages >= 1);
    assert_eq!(AbstractionController::COLUMNS.len(), 4);
    let cols = d.actions[0].columns;
    assert_eq!(cols[0], 1.0, "one neighbour group in B_i at this spread");
    assert!(cols[2] > 0.0, "σ above σ_des at the start");
    // regroup: robot 0 moves to group 1; one tick later everyone counts it there
    d.ctrls[0].regroup(GroupId(1));
    d.groups[0] = GroupId(1);
    d.step();
    d.step();
    for c in &d.ctrls {
        assert_eq!(c.group_state(1).unwrap().count, 4);
        assert_eq!(c.group_state(0).unwrap().count, 2);
    }
    // messages survive the wire format
    let m = d.sent[2].1.unwrap();
    let cfg = bincode::config::standard();
    let bytes = bincode::serde::encode_to_vec(m, cfg).unwrap();
    let (back, _): (AbstractionMsg, usize) =
        bincode::serde::decode_from_slice(&bytes, cfg).unwrap();
    assert_eq!(back, m);
}

#[test]
fn non_finite_inputs_give_a_safe_acceleration() {
    let p = AbstractionParams::new(2, 1.0, 0.02);
    let mut c = AbstractionController::new(p, RobotId(0), GroupId(0), &[2]);
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let mut out = Action::default();
    let obs = |tick, x: f64| Observation {
        tick,
        time: 0.0,
        state: BodyState {
            position: Vec3::new(x, 0.0, 0.0),
            velocity: Vec3::new(1.0, 0.0, 0.0),
        },
        inbox: Inbox::empty(),
    };
    let mut ctx = StepCtx {
        tick: 0,
        time: 0.0,
        dt: 0.02,
        robot: RobotId(0),
        group: GroupId(0),
        rng: &mut rng,
    };
    c.step(&mut ctx, &obs(0, f64::NAN), &mut out);
    assert!(out.accel.iter().all(|x| x.is_finite()));
    // its own NaN broadcast is not a valid record: next tick's control is NaN → safe −v
    c.step(&mut ctx, &obs(1, f64::NAN), &mut out);
    assert_eq!(out.accel, Vec3::new(-1.0, 0.0, 0.0));
    assert!(c.stats().nonfinite >= 1);
}

#[test]
#[ignore]
fn measure_lattice_after_segregation() {
    let p = AbstractionParams::new(2, 1.0, 0.02);
    for (m, side, seed) in [(4, 2.0, 0), (4, 2.0, 1), (8, 3.0, 0), (8, 3.0, 1)] {
        let r = run_hold(p, m, 5, side, seed, 10_000, 10_000);
        eprintln!("{m}x5 seed {seed} (200 s): {r:?}");
    }
}

#[test]
fn collision_qp_and_dissipation_leave_phi_ddot_alone() {
    // Every robot's full acceleration (S + N û of the QP, or S + dissipation) applied to its
    // group gives φ̈_j = ũ_j: the avoidance acts in the null space of Dφ_j only (3.35).
    let p = AbstractionParams::new(2, 1.0, 0.02);
    let (pos, groups) = mixed(4, 5, 2.0, 2, 0.06, 1);
    let mut d = Driver::new(p, &pos, &groups, 0.02);
    let mut checked_qp = 0;
    for _ in 0..300 {
        let before: Vec<BodyState> = d.states.clone();
        let solves = d.solves();
        d.step();
        if d.tick < 2 {
            continue;
        }
        let qp_now = d.solves() > solves;
        let c = &d.ctrls[0];
        for g in 0..4u16 {
            let members: Vec<usize> = (0..20).filter(|&j| groups[j].0 == g).collect();
            let q: Vec<Vec3> = members.iter().map(|&j| before[j].position).collect();
            let v: Vec<Vec3> = members.iter().map(|&j| before[j].velocity).collect();
            let u: Vec<Vec3> = members.iter().map(|&j| d.actions[j].accel).collect();
            let (mu_dd, sigma_dd) = phi_ddot(&q, &v, &u, 1e-4);
            let st = c.group_state(g).unwrap();
            let u_sigma = -p.k1 * st.sigma_dot + p.k2 * (p.sigma_des_for(5) - st.sigma);
            let f = c.force[g as usize];
            assert!(
                (mu_dd - f).norm() < 1e-5 * (1.0 + f.norm()),
                "tick {}: {mu_dd:?} vs {f:?}",
                d.tick
            );
            assert!(
                (sigma_dd - u_sigma).abs() < 1e-5 * (1.0 + u_sigma.abs()),
                "tick {} group {g}: σ̈ {sigma_dd} vs U^σ {u_sigma}",
                d.tick
            );
        }
        checked_qp += usize::from(qp_now);
    }
    assert!(checked_qp > 20, "{checked_qp}");
}

#[test]
fn gram_of_d_phi_is_diagonal_with_det_4_sigma_over_n_pow() {
    // (3.25) prints 2σ/N³; the Gram matrix of (3.20) is diag(1/N, …, 4σ/N): det 4σ/N³ (2D),
    // 4σ/N⁴ (3D).
    for dims in [2usize, 3] {
        let q = [
            Vec3::new(0.3, -0.1, 0.2),
            Vec3::new(-0.4, 0.5, 0.1),
            Vec3::new(0.2, 0.7, -0.3),
            Vec3::new(0.9, 0.0, 0.4),
        ];
        let q: Vec<Vec3> = q.iter().map(|p| flatten(*p, dims as u8)).collect();
        let n = q.len();
        let (mu, sigma) = phi(&q);
        let rows = dims + 1;
        let mut dphi = vec![vec![0.0; dims * n]; rows];
        for k in 0..n {
            for a in 0..dims {
                dphi[a][dims * k + a] = 1.0 / n as f64;
                dphi[dims][dims * k + a] = 2.0 / n as f64 * (q[k][a] - mu[a]);
            }
        }
        let mut gram = vec![vec![0.0; rows]; rows];
        for a in 0..rows {
            for b in 0..rows {
                gram[a][b] = (0..dims * n).map(|c| dphi[a][c] * dphi[b][c]).sum();
            }
        }
        let nf = n as f64;
        for a in 0..rows {
            for b in 0..rows {
                let want = match (a == b, a == dims) {
                    (false, _) => 0.0,
                    (true, false) => 1.0 / nf,
                    (true, true) => 4.0 * sigma / nf,
                };
                assert!((gram[a][b] - want).abs() < 1e-14, "{dims}D G[{a}][{b}]");
            }
        }
        let det: f64 = (0..rows).map(|a| gram[a][a]).product();
        assert!((det - 4.0 * sigma / nf.powi(dims as i32 + 1)).abs() < 1e-15);
    }
}

#[test]
#[ignore]
fn measure_sizes() {
    let p2 = AbstractionParams::new(2, 1.0, 0.02);
    let p3 = AbstractionParams::new(3, 1.0, 0.02);
    for seed in 0..5 {
        eprintln!("3D 5x5 seed {seed}: {:?}", run(p3, 5, 5, 2.0, seed, 10_000));
    }
    for seed in 0..5 {
        eprintln!("2D 8x5 seed {seed}: {:?}", run(p2, 8, 5, 3.0, seed, 10_000));
    }
    eprintln!("2D 12x5 seed 0: {:?}", run(p2, 12, 5, 3.5, 0, 10_000));
}

/// The eight centres where 8×5 seed 2 of `measure_sizes` ends (6 decimals): groups 0 and 2,
/// and 1 and 4, share a site.
const MERGED_8: [[f64; 2]; 8] = [
    [-0.346497, -0.595156],
    [0.209443, 0.236067],
    [-0.346497, -0.595156],
    [1.207272, 0.170221],
    [0.209443, 0.236067],
    [0.651333, -0.661002],
    [-0.788387, 0.301913],
    [-1.344326, -0.529310],
];

/// The offsets of the two shared sites of [`MERGED_8`] after 8,000 ticks of the abstraction
/// level alone (μ̈ = F of 3.16, semi-implicit Euler at dt = 0.02), starting from a 1e-3
/// offset along `dir` (groups 2 and 4 pushed away from 0 and 1).
fn merged_offsets(epsilon: f64, dir: [f64; 2]) -> (f64, f64) {
    let mut p = AbstractionParams::new(2, 1.0, 0.02);
    p.epsilon = epsilon;
    let l = p.lattice();
    let mut mu: Vec<Vec3> = MERGED_8
        .iter()
        .map(|m| Vec3::new(m[0], m[1], 0.0))
        .collect();
    mu[2] += Vec3::new(dir[0], dir[1], 0.0);
    mu[4] -= Vec3::new(dir[0], dir[1], 0.0);
    let mut md = [Vec3::zeros(); 8];
    let mut f = [Vec3::zeros(); 8];
    for _ in 0..8000 {
        for i in 0..8 {
            f[i] = Vec3::zeros();
            for j in 0..8 {
                if i != j
                    && let Some(x) = l.pair_force(&mu[i], &md[i], &mu[j], &md[j])
                {
                    f[i] += x;
                }
            }
        }
        for i in 0..8 {
            md[i] += f[i] * 0.02;
            mu[i] += md[i] * 0.02;
        }
    }
    ((mu[0] - mu[2]).norm(), (mu[1] - mu[4]).norm())
}

#[test]
fn two_groups_sharing_a_lattice_site_can_be_a_stable_minimum() {
    // With ε = 0.1 (Olfati-Saber's, our former default) two groups on one site repel each
    // other at |γ_α(0)| ≈ 4.39 per unit offset while each bond to a site around pulls back at
    // ≈ 7.03 (dF/dz at z = d): with enough bonds the shared site is a stable local minimum of
    // V(μ), not the saddle Theorem 1 (ii) excludes — a 1e-3 offset in any direction decays.
    // This left 8×5 seed 2 and 12×5 seed 0 of `measure_sizes` unsegregated. The default
    // ε = 0.5 (the author's) makes such ends rarer in `batch fig-5-1` (12 × 5: 9/10 segregated
    // instead of 2/10) but does not remove them: this configuration is a minimum for it too.
    let eps = [0.1, AbstractionParams::new(2, 1.0, 0.02).epsilon];
    assert_eq!(eps[1], 0.5);
    for epsilon in eps {
        for dir in [[1e-3, 0.0], [0.0, 1e-3], [-7e-4, 7e-4]] {
            let (o02, o14) = merged_offsets(epsilon, dir);
            assert!(
                o02 < 1e-6 && o14 < 1e-6,
                "ε {epsilon}, {dir:?}: offsets {o02:e} {o14:e}"
            );
        }
    }
}

/// Seed 2 of the 12 × 5 repro (uniform in a 3.46 m box, engine's generator): (x, y, group).
/// Robots 23 (group 4) and others start closer than 2R_b. Before the safeguard on the
/// Torricelli rows (floored gap 1 % of the band → v₀²/0.0008) group 4's QP inputs grew to
/// 2.6e4 m/s² at tick 212 and the state left f64 at tick 341.
#[allow(clippy::excessive_precision)] // the engine's exact f64s
const DIVERGED_12X5: [[f64; 3]; 60] = [
    [-2.18391194824111956e-1, 2.16797244390899646e-1, 0.0],
    [-2.72968743529077518e-1, -1.18136405203654227e0, 0.0],
    [-1.29846449176426226e0, -1.07877560601376166e0, 0.0],
    [-1.34275612137339939e0, -8.03065503872013586e-2, 0.0],
    [6.96521076938540817e-1, 1.25269816183876403e0, 0.0],
    [-4.96476222852854976e-1, -1.19010937840975872e0, 1.0],
    [-1.31330641768856449e0, 1.66347145634226701e-1, 1.0],
    [-6.21662402781741674e-1, -1.42512242769515796e0, 1.0],
    [4.23053926739761943e-1, 2.54137175911867130e-1, 1.0],
    [-4.75034783294031371e-1, -4.79060449746742112e-1, 1.0],
    [-2.83656710302301107e-1, -9.89479349519407081e-1, 2.0],
    [1.59826638134784393e0, -1.54807251287163417e0, 2.0],
    [-1.43677715458572663e-1, -4.89453205905459043e-2, 2.0],
    [3.60058296223304541e-2, 1.06991428480965456e0, 2.0],
    [2.97615683346549753e-1, 1.16997554036817486e0, 2.0],
    [2.43575026895263669e-1, 6.73230854530038725e-1, 3.0],
    [-1.79801156041132781e-2, 1.21532630632333105e0, 3.0],
    [8.63091129516364353e-1, -8.86837308180051132e-1, 3.0],
    [-8.97400761208050346e-1, -1.31175199023753675e0, 3.0],
    [-1.09269648218503868e0, 2.63001545280931559e-1, 3.0],
    [-1.61383844765533246e0, -8.29662975270410996e-2, 4.0],
    [1.78437881157621714e-1, -3.09301584356309833e-1, 4.0],
    [-1.11132346489138589e0, 1.13854065451568398e0, 4.0],
    [-1.68602286851612115e0, 1.38412979741510367e0, 4.0],
    [-1.67913913840006535e0, 1.32282183230805050e0, 4.0],
    [-5.20911728251993722e-1, 1.50201735353978116e0, 5.0],
    [-1.03334442041624675e0, 5.94810328353956086e-1, 5.0],
    [-1.37551732232239043e0, -5.82115036541316355e-1, 5.0],
    [7.86644602015230676e-1, -1.64006718442611277e0, 5.0],
    [1.24006124580570032e0, -1.24657939861058553e-1, 5.0],
    [-1.29472052693226747e0, -1.21463073580608416e0, 6.0],
    [2.99485894289435839e-1, 4.35714098512351988e-3, 6.0],
    [1.49781630139906841e0, -2.39285779997441495e-1, 6.0],
    [1.16665645614775904e0, 1.61574977103466400e0, 6.0],
    [-2.40464745604746177e-1, 4.93042519045548966e-1, 6.0],
    [-1.43038287856032120e0, -1.63385342369975328e0, 7.0],
    [1.50294571349870920e0, -3.55775804812692220e-1, 7.0],
    [4.24653838404065453e-3, -2.39025452882507539e-1, 7.0],
    [7.31493884281195106e-1, 3.79910297665549068e-1, 7.0],
    [1.72044957015054378e0, 7.87040134453644846e-2, 7.0],
    [-1.59854979494948979e0, 6.39157460299248914e-2, 8.0],
    [-6.67077982028848826e-1, 1.34250747391601544e0, 8.0],
    [1.37440747306249311e0, 5.72646687364193996e-1, 8.0],
    [1.15370749576960052e0, 5.33467912306122338e-1, 8.0],
    [6.56305994975652229e-2, -2.87366131163860672e-1, 8.0],
    [1.36609857035425297e0, 4.94424205670058070e-1, 9.0],
    [-1.54555152328173095e0, -9.62325241788743568e-1, 9.0],
    [-1.55789560101553093e-1, -1.66253253831468695e0, 9.0],
    [3.53389346171324670e-1, -1.46613654348873257e0, 9.0],
    [5.07245199813679326e-1, 1.35384579133490002e-1, 9.0],
    [8.14095780213344389e-1, 1.17718646003737448e0, 10.0],
    [-4.27892703947983621e-1, -1.23142870646928637e0, 10.0],
    [7.75368586884069400e-1, 1.18434681807344222e0, 10.0],
    [-5.13854289112891882e-1, 1.64465719922489262e-1, 10.0],
    [1.03017256843977556e-1, -1.46808532293367988e0, 10.0],
    [9.78449126036679440e-1, -1.53566535150805761e-1, 11.0],
    [-1.31264745478030420e0, -6.87184469913918017e-1, 11.0],
    [1.43994526692350111e0, -1.39852209841674879e0, 11.0],
    [1.64327665814760437e0, 1.53136107354712148e0, 11.0],
    [1.09087091279727066e0, -1.69266886093834223e0, 11.0],
];

#[test]
fn twelve_groups_starting_in_contact_do_not_diverge() {
    let p = AbstractionParams::new(2, 1.0, 0.02);
    let pos: Vec<Vec3> = DIVERGED_12X5
        .iter()
        .map(|r| Vec3::new(r[0], r[1], 0.0))
        .collect();
    let groups: Vec<GroupId> = DIVERGED_12X5.iter().map(|r| GroupId(r[2] as u16)).collect();
    let mut d = Driver::new(p, &pos, &groups, 0.02);
    let mut vmax = 0.0f64;
    let mut umax = 0.0f64;
    while d.tick < 1000 {
        d.step();
        for (s, a) in d.states.iter().zip(&d.actions) {
            assert!(s.position.iter().chain(&s.velocity).all(|x| x.is_finite()));
            vmax = vmax.max(s.velocity.norm());
            umax = umax.max(a.accel.norm());
        }
    }
    eprintln!(
        "12x5 contact start: vmax {vmax:.3}, umax {umax:.3}, fallbacks {}",
        d.fallbacks()
    );
    assert_eq!(d.nonfinite(), 0);
    assert!(vmax < 20.0 && umax < 1e3, "vmax {vmax}, umax {umax}");
}
