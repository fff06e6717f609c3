//! Scenario semantics under generated inputs (issue 14): valid scenarios drawn across the
//! allowed ranges (every controller kind, 1–20 robots per group, gains over four decades, dt
//! from 1e-4 to 0.1, every fault model) run a few hundred ticks of `sim`. Each ends segregated,
//! not segregated, or DIVERGED at a named tick: never a panic, and never a non-finite figure in
//! the summary of a run that did not diverge.

#[path = "../../../tests/common/fuzz_cases.rs"]
mod fuzz_cases;

use proptest::prelude::*;
use std::fmt::Write;
use std::path::Path;
use swarmseg_world::scenario::ScenarioFile;
use swarmseg_world::sim::AnySim;

/// Log-uniform over [lo, hi].
fn decades(lo: f64, hi: f64) -> impl Strategy<Value = f64> {
    (lo.log10()..hi.log10()).prop_map(|e| 10f64.powf(e))
}

#[derive(Debug, Clone)]
struct Draw {
    kind: u8,
    sizes: Vec<u32>,
    dt: f64,
    gains: [f64; 4],
    spread: f64,
    faults: Faults,
    seed: u64,
}

#[derive(Debug, Clone)]
struct Faults {
    loss: Option<(bool, f64, f64)>,
    delay: Option<u64>,
    duplicate: f64,
    noise: f64,
    partition: bool,
    robot: Vec<(u8, u32, u64)>,
}

fn faults() -> impl Strategy<Value = Faults> {
    (
        prop::option::of((any::<bool>(), 0.0..1.0f64, 0.0..1.0f64)),
        prop::option::of(0..6u64),
        prop_oneof![Just(0.0), 0.0..0.5f64],
        prop_oneof![Just(0.0), decades(1e-4, 1.0)],
        any::<bool>(),
        prop::collection::vec((0..4u8, any::<u32>(), 0..300u64), 0..4),
    )
        .prop_map(|(loss, delay, duplicate, noise, partition, robot)| Faults {
            loss,
            delay,
            duplicate,
            noise,
            partition,
            robot,
        })
}

fn draw() -> impl Strategy<Value = Draw> {
    (
        0..6u8,
        prop::collection::vec(1..=20u32, 1..=4),
        decades(1e-4, 0.1),
        [
            decades(1e-2, 1e2),
            decades(1e-2, 1e2),
            decades(1e-2, 1e2),
            decades(1e-2, 1e2),
        ],
        decades(0.1, 20.0),
        faults(),
        any::<u64>(),
    )
        .prop_map(|(kind, sizes, dt, gains, spread, faults, seed)| Draw {
            kind,
            sizes,
            dt,
            gains,
            spread,
            faults,
            seed,
        })
}

fn toml_of(d: &Draw) -> String {
    let n: u32 = d.sizes.iter().sum();
    let [g0, g1, g2, g3] = d.gains;
    let mut t = format!(
        "name = \"generated\"\nseed = {}\nsteps = 300\ndt = {}\ncomm_radius = {}\n\
         [groups]\nsizes = {:?}\n[initial]\ndistribution = \"normal\"\nmean = [0.0, 0.0]\n\
         std = {}\n",
        d.seed % 1_000_000,
        d.dt,
        2.0 * d.spread,
        d.sizes,
        d.spread
    );
    let controller = match d.kind {
        0 => format!(
            "kind = \"radial\"\nscenario = 2\nd = {}\ngamma = {g0}\nkp = {g1}\nkd = {g2}\n\
             komega = {g3}\nkbeta = 10.0\n",
            0.4 * d.spread
        ),
        1 => format!(
            "kind = \"radial\"\nscenario = 1\nd = {}\ngamma = {g0}\nkp = {g1}\nkd = {g2}\n\
             komega = {g3}\nkbeta = 10.0\n",
            0.4 * d.spread
        ),
        2 | 3 => {
            let r = 0.01 * d.spread;
            format!(
                "kind = \"curve\"\ncurve = \"{}\"\ngamma = {g0}\nrobot_radius = {r}\n\
                 c_out = {}\nc_in = {}\ndelta_b = {}\ndelta_w = {}\n",
                ["a", "b", "c", "line3", "helicoid"][(d.seed % 5) as usize],
                3.0 * r,
                2.2 * r,
                1e-3 * g1,
                1e-3 * g2
            )
        }
        4 => format!(
            "kind = \"abstraction\"\nd = {}\nrobot_radius = {}\nk1 = {g0}\nk2 = {g1}\n",
            0.5 * d.spread,
            0.01 * d.spread
        ),
        // K rounds from 1 (the zero-order hold, which diverges) to 40: the fixed-time bound's
        // own K runs to thousands of rounds per tick, too slow for a property test
        _ => format!(
            "kind = \"estimator\"\nrobot_radius = {}\nrounds_per_tick = {}\ntelemetry = {}\n",
            0.01 * d.spread,
            1 + d.seed % 40,
            d.seed % 2 == 0
        ),
    };
    t.push_str("[controller]\n");
    t.push_str(&controller);
    if d.kind == 1 || d.kind == 2 || d.kind == 3 {
        t.push_str("[topology]\nkind = \"ring\"\n");
    }
    let f = &d.faults;
    t.push_str("[record]\nevery = 7\n[faults]\n");
    let _ = writeln!(t, "duplicate = {}", f.duplicate);
    if let Some((ge, a, b)) = f.loss {
        if ge {
            let _ = writeln!(
                t,
                "[faults.loss]\nmodel = \"gilbert_elliott\"\np_good_bad = {a}\np_bad_good = {b}\n\
                 loss_good = {}\nloss_bad = {}",
                a * b,
                b
            );
        } else {
            let _ = writeln!(t, "[faults.loss]\nmodel = \"bernoulli\"\np = {a}");
        }
    }
    if let Some(max) = f.delay {
        let _ = writeln!(
            t,
            "[faults.delay]\nmodel = \"uniform\"\nmin = 0\nmax = {max}"
        );
    }
    if f.noise > 0.0 {
        let _ = writeln!(t, "[faults.noise]\nposition_std = {}", f.noise);
    }
    if f.partition {
        t.push_str(
            "[[faults.partition]]\nfrom = 50\nto = 150\n\
             half_plane = { normal = [1.0, 0.0], offset = 0.0 }\n",
        );
    }
    let groups = d.sizes.len() as u32;
    for &(k, robot, tick) in &f.robot {
        let robot = robot % n;
        let _ = match k {
            0 => writeln!(
                t,
                "[[faults.robot]]\ntick = {tick}\nrobot = {robot}\nkind = \"crash\""
            ),
            1 => writeln!(
                t,
                "[[faults.robot]]\ntick = {tick}\nrobot = {robot}\nkind = \"freeze\"\nticks = 40"
            ),
            2 => writeln!(
                t,
                "[[faults.robot]]\ntick = {tick}\nrobot = {robot}\nkind = \"regroup\"\ngroup = {}",
                (robot + 1) % groups
            ),
            _ => writeln!(
                t,
                "[[faults.robot]]\ntick = {tick}\nrobot = {robot}\nkind = \"join\""
            ),
        };
    }
    t
}

proptest! {
    #![proptest_config(fuzz_cases::config(64))]

    #[test]
    fn a_valid_scenario_ends_segregated_not_segregated_or_diverged(d in draw()) {
        let text = toml_of(&d);
        let file = ScenarioFile::parse(&text, Path::new("generated.toml"))
            .unwrap_or_else(|e| panic!("the generator wrote a file that does not parse: {e}\n{text}"));
        // gains the validator refuses (an unstable step, discs that cannot fit) are fine:
        // they are the validator's answer, tested elsewhere
        let Ok(sc) = file.validate() else { return Ok(()) };
        let mut sim = AnySim::new(sc);
        while !sim.is_done() {
            if sim.step(None).is_err() {
                break;
            }
        }
        let s = sim.summary("sim", 0.0, false);
        prop_assert!(s.ticks_run > 0);
        if let Some(t) = s.diverged_tick {
            prop_assert!(!s.segregated, "a diverged run reported segregated");
            prop_assert!(t <= s.ticks_run);
        } else {
            let figures = [
                ("final_error", s.final_error),
                ("final_uniformity_error", s.final_uniformity_error),
                ("mean_information_fraction", s.mean_information_fraction),
            ];
            for (name, v) in figures {
                prop_assert!(v.is_finite(), "{name} = {v} in\n{text}");
            }
            prop_assert!(!s.min_distance.is_nan(), "min_distance NaN in\n{text}");
            for (k, v) in &s.final_controller_metrics {
                prop_assert!(v.is_finite(), "{k} = {v} in\n{text}");
            }
        }
    }
}
