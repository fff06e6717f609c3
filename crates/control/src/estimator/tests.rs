//! Tests of the estimator controller, with a small driver: K communication rounds per tick on
//! `Range` (every robot within R_com, all groups), then the step with the tick's inbox (the
//! step broadcasts of tick k−1: `Range` within R_com at send time, `Group` to the own group),
//! robots stepped in id order, the engine's integrator.

use super::*;
use crate::abstraction::disc_intersection;
use crate::contract::{Delivery, Inbox};
use crate::registry::ScenarioCtx;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

struct Driver {
    ctrls: Vec<EstimatorController>,
    states: Vec<BodyState>,
    groups: Vec<GroupId>,
    integ: Integrator,
    comm: f64,
    tick: u64,
    rounds: u32,
    /// Last step's broadcasts (Range, Group) and the sender's position then.
    sent: Vec<(Option<EstimatorMsg>, Option<EstimatorMsg>, Vec3)>,
    actions: Vec<Action<EstimatorMsg>>,
    rng: ChaCha8Rng,
    min_dist: f64,
    /// Largest |μ̂ − μ| and |σ̂ − σ| column seen after the first tick with an estimate.
    max_mu_err: f64,
    max_sigma_err: f64,
    disconnected_ticks: u64,
    messages: Vec<EstimatorMsg>,
    deliveries: Vec<Delivery>,
}

impl Driver {
    fn new(
        params: EstimatorParams,
        positions: &[Vec3],
        groups: &[GroupId],
        comm: f64,
        dt: f64,
    ) -> Self {
        let m = groups.iter().map(|g| g.index() + 1).max().unwrap_or(0);
        let mut sizes = vec![0u32; m];
        for g in groups {
            sizes[g.index()] += 1;
        }
        let n = positions.len();
        Self {
            ctrls: (0..n)
                .map(|i| EstimatorController::new(params, RobotId(i as u32), groups[i], &sizes))
                .collect(),
            states: positions
                .iter()
                .map(|&position| BodyState {
                    position,
                    velocity: Vec3::zeros(),
                })
                .collect(),
            groups: groups.to_vec(),
            integ: Integrator {
                dt,
                substeps: params.substeps,
                max_speed: params.max_speed,
            },
            comm,
            tick: 0,
            rounds: params.rounds_per_tick,
            sent: vec![(None, None, Vec3::zeros()); n],
            actions: (0..n).map(|_| Action::default()).collect(),
            rng: ChaCha8Rng::seed_from_u64(7),
            min_dist: f64::INFINITY,
            max_mu_err: 0.0,
            max_sigma_err: 0.0,
            disconnected_ticks: 0,
            messages: Vec::new(),
            deliveries: Vec::new(),
        }
    }

    fn positions(&self) -> Vec<Vec3> {
        self.states.iter().map(|s| s.position).collect()
    }

    fn in_range(&self, a: Vec3, b: Vec3) -> bool {
        (a - b).norm_squared() <= self.comm * self.comm
    }

    fn step(&mut self) {
        let n = self.states.len();
        let alive = vec![true; n];
        if group_graph_connected(&self.positions(), &self.groups, &alive, self.comm)
            .iter()
            .any(|c| !c)
        {
            self.disconnected_ticks += 1;
        }
        // rounds
        let mut prev: Vec<Option<EstimatorMsg>> = vec![None; n];
        for r in 0..self.rounds {
            self.messages.clear();
            let mut slot = vec![u32::MAX; n];
            for j in 0..n {
                if let Some(m) = prev[j] {
                    slot[j] = self.messages.len() as u32;
                    self.messages.push(m);
                }
            }
            for i in 0..n {
                self.deliveries.clear();
                for j in 0..n {
                    if j != i
                        && slot[j] != u32::MAX
                        && self.in_range(self.states[i].position, self.states[j].position)
                    {
                        self.deliveries.push(Delivery {
                            from: RobotId(j as u32),
                            channel: Channel::Range,
                            index: slot[j],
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
                self.ctrls[i].round(&mut ctx, r, &obs, &mut self.actions[i]);
            }
            for i in 0..n {
                prev[i] = self.actions[i].outbox.take(Channel::Range);
            }
        }
        // step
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
                if j != i && slot[j].0 != u32::MAX && self.in_range(self.sent[i].2, self.sent[j].2)
                {
                    self.deliveries.push(Delivery {
                        from: RobotId(j as u32),
                        channel: Channel::Range,
                        index: slot[j].0,
                    });
                }
            }
            for j in 0..n {
                if j != i && self.groups[j] == self.groups[i] && slot[j].1 != u32::MAX {
                    self.deliveries.push(Delivery {
                        from: RobotId(j as u32),
                        channel: Channel::Group,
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
            if a.columns[0].is_finite() {
                self.max_mu_err = self.max_mu_err.max(a.columns[0]);
                self.max_sigma_err = self.max_sigma_err.max(a.columns[1]);
            }
            self.sent[i] = (
                a.outbox.take(Channel::Range),
                a.outbox.take(Channel::Group),
                self.states[i].position,
            );
            let u = a.accel;
            self.integ.step(&mut self.states[i], &u);
        }
        self.tick += 1;
        for a in 0..n {
            for b in a + 1..n {
                self.min_dist = self
                    .min_dist
                    .min((self.states[a].position - self.states[b].position).norm());
            }
        }
    }

    fn intersection(&self, dims: u8) -> f64 {
        let alive = vec![true; self.states.len()];
        disc_intersection(&self.positions(), &self.groups, &alive, dims)
    }
}

/// `m` groups of `n` robots uniform in a box of side `side`, group = id mod m, at least
/// `min_gap` apart.
fn mixed(m: usize, n: usize, side: f64, min_gap: f64, seed: u64) -> (Vec<Vec3>, Vec<GroupId>) {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut pos: Vec<Vec3> = Vec::new();
    while pos.len() < m * n {
        let q = Vec3::new(
            (rng.random::<f64>() - 0.5) * side,
            (rng.random::<f64>() - 0.5) * side,
            0.0,
        );
        if pos.iter().all(|p| (p - q).norm() >= min_gap) {
            pos.push(q);
        }
    }
    (pos, (0..m * n).map(|i| GroupId((i % m) as u16)).collect())
}

fn ctx<'a>(comm: f64, sizes: &'a [u32], dt: f64) -> ScenarioCtx<'a> {
    ScenarioCtx {
        comm_radius: comm,
        group_sizes: sizes,
        dt,
        integrator: Integrator {
            dt,
            substeps: 1,
            max_speed: None,
        },
    }
}

/// Fig. 5.11: R_com = 2.5 m, R_b = 0.1 m, d = 2 m (= 0.8 R_com), 2 groups of 3.
fn fig_5_11(f: impl FnOnce(&mut EstimatorFile)) -> EstimatorParams {
    let mut file = EstimatorFile::new(0.1);
    f(&mut file);
    file.validate(&ctx(2.5, &[3, 3], 0.01)).unwrap()
}

struct Outcome {
    segregated_at: Option<u64>,
    final_positions: Vec<Vec3>,
    driver: Driver,
}

fn run(
    params: EstimatorParams,
    m: usize,
    n: usize,
    side: f64,
    comm: f64,
    seed: u64,
    ticks: u64,
) -> Outcome {
    let (pos, groups) = mixed(m, n, side, 3.0 * params.robot_radius, seed);
    let mut d = Driver::new(params, &pos, &groups, comm, 0.01);
    let mut segregated_at = None;
    for _ in 0..ticks {
        d.step();
        if d.intersection(2) == 0.0 {
            segregated_at.get_or_insert(d.tick);
        } else {
            segregated_at = None;
        }
    }
    Outcome {
        segregated_at,
        final_positions: d.positions(),
        driver: d,
    }
}

#[test]
fn defaults_of_fig_5_11() {
    let p = fig_5_11(|_| {});
    assert_eq!((p.d, p.r), (2.0, 1.4 * 2.0));
    assert_eq!(p.group_size_bound, 3);
    assert!((p.lambda2 - 1.0).abs() < 1e-12);
    assert!((p.t_max - p.consensus.t_max(3, 1.0)).abs() < 1e-15);
    assert_eq!(p.steps_per_stage, (p.t_max / 0.01).ceil() as u32);
    assert_eq!(p.rounds_per_tick, 1 + 2 * p.steps_per_stage);
    assert_eq!(p.info().rounds_per_tick, p.rounds_per_tick);
    // the 4 diagnostics and the estimate (μ̂, σ̂); only the diagnostics are swarm means
    assert_eq!(p.info().columns.len(), 8);
    assert_eq!(
        p.info().metric_columns,
        [
            "mu_error",
            "sigma_error",
            "consensus_neighbours",
            "n_neighbour_groups"
        ]
    );
}

/// With K = 1 + 2n_s every tick's estimate is the abstraction of that tick to ≤ 1e-6, and
/// the run follows the oracle run closely; both segregate (Fig. 5.11).
#[test]
fn large_k_matches_the_oracle_and_segregates_2x3() {
    let ticks = 300;
    let est = run(fig_5_11(|_| {}), 2, 3, 1.5, 2.5, 1, ticks);
    let ora = run(fig_5_11(|f| f.oracle = true), 2, 3, 1.5, 2.5, 1, ticks);
    eprintln!(
        "estimator: segregated at {:?}, max |mu err| {:.2e}, |sigma err| {:.2e}, disconnected ticks {}; oracle: {:?}",
        est.segregated_at,
        est.driver.max_mu_err,
        est.driver.max_sigma_err,
        est.driver.disconnected_ticks,
        ora.segregated_at
    );
    let gap = est
        .final_positions
        .iter()
        .zip(&ora.final_positions)
        .map(|(a, b)| (a - b).norm())
        .fold(0.0, f64::max);
    eprintln!("max position gap to the oracle run after {ticks} ticks: {gap:.2e}");
    assert!(est.driver.max_mu_err < 1e-6 && est.driver.max_sigma_err < 1e-6);
    assert!(gap < 1e-3, "{gap}");
    assert!(est.segregated_at.is_some() && ora.segregated_at.is_some());
}

/// Zero-order hold: fewer rounds per tick than one epoch needs; the protocol state is kept
/// across ticks and the estimate latched once per epoch.
fn zoh_case(k: u32, extrapolate: bool, k2: f64, ticks: u64, seed: u64) -> Outcome {
    let p = fig_5_11(|f| {
        f.rounds_per_tick = Some(k);
        f.extrapolate = extrapolate;
        f.k2 = k2;
    });
    run(p, 2, 3, 1.5, 2.5, seed, ticks)
}

#[test]
fn zero_order_hold_k1_and_k10_2x3() {
    for (k, ex) in [(1, false), (10, false), (10, true)] {
        let o = zoh_case(k, ex, DEFAULT_K2, 3000, 1);
        let est = o.driver.ctrls[0].stats().estimates;
        eprintln!(
            "K = {k}, extrapolate {ex}: segregated at {:?}, estimates latched {est}, max |mu err| {:.2e}, |sigma err| {:.2e}, disconnected ticks {}, min dist {:.3}",
            o.segregated_at,
            o.driver.max_mu_err,
            o.driver.max_sigma_err,
            o.driver.disconnected_ticks,
            o.driver.min_dist
        );
        // an epoch is 1 + 2 n_s slots: K = 1 takes one slot per tick, K ≥ 2 takes K − 1
        let p = o.driver.ctrls[0].params;
        let per_tick = if k == 1 { 1 } else { k - 1 };
        let slots = 3000 * u64::from(per_tick);
        assert!(
            est >= slots / u64::from(p.slots_per_epoch() + 1) - 1,
            "{est}"
        );
        if k == 10 {
            // estimates 14 ticks old at most: still segregates (without collision avoidance)
            assert!(o.segregated_at.is_some());
        }
        // K = 1 (one protocol step per tick, estimates up to 137 ticks = 1.37 s old) does not
        // segregate: the held estimates drift from the group and the inputs grow without
        // bound (measured: errors 1e11, graphs disconnected most of the run).
    }
}

#[test]
fn validation_names_field_value_and_constraint() {
    let c = ctx(2.5, &[3, 3], 0.01);
    let err = |f: &dyn Fn(&mut EstimatorFile)| {
        let mut file = EstimatorFile::new(0.1);
        f(&mut file);
        file.validate(&c).unwrap_err()
    };
    let e = err(&|f| f.rounds_per_tick = Some(0));
    assert_eq!(
        (e.field.as_str(), e.value.as_str()),
        ("controller.rounds_per_tick", "0")
    );
    let e = err(&|f| f.t_max = Some(0.1));
    assert_eq!(e.field, "controller.t_max");
    assert!(e.constraint.contains("3.57"), "{e}");
    let e = err(&|f| f.group_size_bound = Some(2));
    assert_eq!(
        (e.field.as_str(), e.value.as_str()),
        ("controller.group_size_bound", "2")
    );
    assert!(e.constraint.contains('3'), "{e}");
    let e = err(&|f| f.m = 4);
    assert_eq!((e.field.as_str(), e.value.as_str()), ("controller.m", "4"));
    let e = err(&|f| f.p = 5);
    assert_eq!(e.field, "controller.p");
    let e = err(&|f| f.lambda2 = Some(4.0));
    assert_eq!(e.field, "controller.lambda2");
    let e = err(&|f| f.consensus_step = 0.0);
    assert_eq!(e.field, "controller.consensus_step");
    let e = err(&|f| f.r = Some(1.0));
    assert_eq!(e.field, "controller.r");
    let e = err(&|f| f.sigma_des = Some(1.0));
    assert_eq!(e.field, "controller.sigma_des");
    let e = EstimatorFile::new(0.1)
        .validate(&ctx(2.5, &[3, 1], 0.01))
        .unwrap_err();
    assert_eq!(e.field, "group_sizes");
    // a longer T_max and a larger bound are fine; K follows T_max
    let mut f = EstimatorFile::new(0.1);
    f.t_max = Some(3.0);
    f.group_size_bound = Some(5);
    let p = f.validate(&c).unwrap();
    assert_eq!(p.steps_per_stage, 300);
    assert_eq!(p.rounds_per_tick, 601);
    assert!(p.t_max >= p.consensus.t_max(5, fiedler_lower_bound(5)));
    // the section is tagged by kind in a scenario
    let f: crate::ControllerFile =
        toml::from_str("kind = \"estimator\"\nrobot_radius = 0.1\noracle = true\n").unwrap();
    let spec = f.validate(&c).unwrap();
    assert_eq!(spec.name(), "estimator");
    assert_eq!(
        spec.info().rounds_per_tick,
        fig_5_11(|_| {}).rounds_per_tick
    );
}

/// `cargo test --release -p swarmseg-control measure_estimator -- --ignored --nocapture`
#[test]
#[ignore]
fn measure_estimator_gains_2x3() {
    for k2 in [5.0, 1.0] {
        for seed in 0..5 {
            let p = fig_5_11(|f| f.k2 = k2);
            let o = run(p, 2, 3, 1.5, 2.5, seed, 2000);
            eprintln!(
                "k2 = {k2} seed {seed}: segregated at {:?}, min dist {:.3}, disconnected ticks {}, nonfinite {}",
                o.segregated_at,
                o.driver.min_dist,
                o.driver.disconnected_ticks,
                o.driver
                    .ctrls
                    .iter()
                    .map(|c| c.stats().nonfinite)
                    .sum::<u64>()
            );
        }
    }
}

/// Fig. 5.12 (a): 5 groups of 10, R_b = 0.5 m, R_com = 35 m, d = 0.8 R_com = 28 m.
#[test]
#[ignore]
fn measure_estimator_5x10() {
    let sizes = [10u32; 5];
    for (oracle, k) in [(true, Some(1)), (false, None)] {
        for seed in 0..1 {
            let mut f = EstimatorFile::new(0.5);
            f.oracle = oracle;
            f.rounds_per_tick = k;
            let p = f.validate(&ctx(35.0, &sizes, 0.01)).unwrap();
            let t0 = std::time::Instant::now();
            let o = run(p, 5, 10, 60.0, 35.0, seed, 3000);
            eprintln!(
                "5x10 oracle {oracle} K = {} seed {seed}: segregated at {:?}, max |mu err| {:.2e}, |sigma err| {:.2e}, disconnected ticks {}, min dist {:.3}, {:.1} s",
                p.rounds_per_tick,
                o.segregated_at,
                o.driver.max_mu_err,
                o.driver.max_sigma_err,
                o.driver.disconnected_ticks,
                o.driver.min_dist,
                t0.elapsed().as_secs_f64()
            );
        }
    }
}
