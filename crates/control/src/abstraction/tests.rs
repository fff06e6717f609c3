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
                a.outbox[Channel::Group.index()].take(),
                a.outbox[Channel::Global.index()].take(),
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
fn own_prediction_is_exact_and_first_tick_is_zero() {
    let params = AbstractionParams::new(2, 1.0, 0.02);
    let (pos, groups) = mixed(2, 3, 1.0, 2, 0.1, 1);
    let mut d = Driver::new(params, &pos, &groups, 0.02);
    d.step();
    assert!(d.actions.iter().all(|a| a.accel == Vec3::zeros()));
    for _ in 0..5 {
        d.step();
        for (i, c) in d.ctrls.iter().enumerate() {
            // the state the controller used for itself is the true state of that tick
            let m = c.last_sent.unwrap();
            assert_eq!(
                Vec3::from(m.q),
                d.states[i].position - d.states[i].velocity * 0.02
            );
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
