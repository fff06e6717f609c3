//! The fault model: what the medium does to messages, what the engine does to robots.
//!
//! Thesis Secs. 3.3.2 and 6.1.1.1 name lost packets and delays as future work; this module is
//! how swarmseg measures them. Every random decision is a counter-based draw
//! ([`LinkDraw`]) of (seed, tick, sender, receiver, channel), so the in-process `sim` and a
//! lockstep multi-process `run` suffer exactly the same faults.
//!
//! Scenario syntax (all optional):
//!
//! ```toml
//! [faults]
//! channels = ["range", "topology"]      # which channels the link faults hit (default: all)
//! duplicate = 0.01                      # probability that a delivered message arrives twice
//! queue = 64                            # messages in flight per directed link; more are dropped
//! [faults.loss]                         # model = "bernoulli" (p) or "gilbert_elliott"
//! model = "gilbert_elliott"             # (p_good_bad, p_bad_good, loss_good, loss_bad)
//! p_good_bad = 0.05
//! p_bad_good = 0.3
//! loss_good = 0.0
//! loss_bad = 0.8
//! edge = 0.2                            # extra loss p_edge·(d/R_com)^exponent (optional)
//! exponent = 2.0
//! [faults.delay]                        # ticks: "fixed" (ticks), "uniform" (min, max),
//! model = "exponential"                 # "exponential" (mean, min)
//! mean = 3.0
//! min = 0
//! [faults.noise]
//! position_std = 0.25                   # Gaussian noise on a robot's own measured position, m
//! [[faults.partition]]                  # from tick a to tick b (exclusive), then it heals
//! from = 1000
//! to = 3000
//! half_plane = { normal = [1.0, 0.0], offset = 0.0 }   # or robots = [0, 1, 2], or isolate = 7
//! [[faults.robot]]
//! tick = 500
//! robot = 3
//! kind = "crash"                        # or "freeze" (ticks = T), "join" (position = [x, y]),
//!                                       # "regroup" (group = g)
//! ```

use crate::WorldError;
use serde::{Deserialize, Serialize};
use swarmseg_control::Channel;
use swarmseg_core::Vec3;
use swarmseg_core::rng::LinkDraw;

#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FaultsFile {
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub channels: Option<Vec<Channel>>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub loss: Option<LossFile>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub delay: Option<DelayFile>,
    #[serde(default)]
    pub duplicate: f64,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub queue: Option<u32>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub noise: Option<NoiseFile>,
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub partition: Vec<PartitionFile>,
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub robot: Vec<RobotFaultFile>,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, tag = "model", rename_all = "snake_case")]
pub enum LossFile {
    Bernoulli {
        p: f64,
        #[serde(default)]
        edge: f64,
        #[serde(default = "two")]
        exponent: f64,
    },
    GilbertElliott {
        p_good_bad: f64,
        p_bad_good: f64,
        #[serde(default)]
        loss_good: f64,
        #[serde(default = "one_f")]
        loss_bad: f64,
        #[serde(default)]
        edge: f64,
        #[serde(default = "two")]
        exponent: f64,
    },
}

fn two() -> f64 {
    2.0
}
fn one_f() -> f64 {
    1.0
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, tag = "model", rename_all = "snake_case")]
pub enum DelayFile {
    Fixed {
        ticks: u32,
    },
    Uniform {
        min: u32,
        max: u32,
    },
    Exponential {
        mean: f64,
        #[serde(default)]
        min: u32,
    },
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NoiseFile {
    pub position_std: f64,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PartitionFile {
    pub from: u64,
    pub to: u64,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub half_plane: Option<HalfPlane>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub robots: Option<Vec<u32>>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub isolate: Option<u32>,
}

#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HalfPlane {
    pub normal: [f64; 2],
    #[serde(default)]
    pub offset: f64,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RobotFaultFile {
    pub tick: u64,
    pub robot: u32,
    pub kind: RobotFaultKind,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub ticks: Option<u64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub group: Option<u16>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub position: Option<[f64; 2]>,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RobotFaultKind {
    Crash,
    Freeze,
    Join,
    Regroup,
}

/// Validated link-loss model.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Loss {
    Bernoulli {
        p: f64,
    },
    GilbertElliott {
        p_gb: f64,
        p_bg: f64,
        loss_good: f64,
        loss_bad: f64,
    },
}

#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Delay {
    Fixed(u32),
    Uniform(u32, u32),
    Exponential { mean: f64, min: u32 },
}

#[derive(Clone, Debug, PartialEq)]
pub enum Split {
    HalfPlane { normal: [f64; 2], offset: f64 },
    Set(Vec<bool>),
}

#[derive(Clone, Debug, PartialEq)]
pub struct Partition {
    pub from: u64,
    pub to: u64,
    pub split: Split,
}

#[derive(Clone, Copy, Debug, PartialEq)]
pub enum RobotFault {
    Crash,
    Freeze { ticks: u64 },
    Join { position: Option<[f64; 2]> },
    Regroup { group: u16 },
}

/// The validated `[faults]` table.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Faults {
    /// Channels the link faults apply to.
    pub channels: [bool; Channel::COUNT],
    pub loss: Option<Loss>,
    /// Distance-dependent extra loss p_edge·(d/R)^e.
    pub edge: (f64, f64),
    pub delay: Option<Delay>,
    pub duplicate: f64,
    pub queue: Option<u32>,
    pub position_std: f64,
    pub partitions: Vec<Partition>,
    /// (tick, robot, fault), sorted by tick then robot.
    pub robots: Vec<(u64, u32, RobotFault)>,
}

/// Stream words used per link draw (k of [`LinkDraw::uniform`]).
pub mod draw {
    pub const LOSS: u64 = 0;
    pub const STATE: u64 = 1;
    pub const EDGE: u64 = 2;
    pub const DELAY: u64 = 3;
    pub const DUPLICATE: u64 = 4;
    pub const DUP_DELAY: u64 = 5;
    pub const NOISE_X: u64 = 6;
    pub const NOISE_Y: u64 = 7;
}

/// A channel number used for robot-own draws (noise), distinct from every real channel.
pub const OWN_CHANNEL: u8 = 200;

fn prob(field: &str, v: f64) -> Result<f64, WorldError> {
    if v.is_finite() && (0.0..=1.0).contains(&v) {
        Ok(v)
    } else {
        Err(WorldError::invalid(
            field,
            v,
            "must be a probability in [0, 1]",
        ))
    }
}

/// The distance-dependent extra loss of [`Faults::edge`]: (p_edge, exponent).
type Edge = (f64, f64);

impl FaultsFile {
    pub fn is_empty(&self) -> bool {
        self == &FaultsFile::default()
    }

    pub fn validate(&self, n: usize, groups: usize) -> Result<Faults, WorldError> {
        let mut f = Faults {
            channels: self.channels(),
            edge: (0.0, 2.0),
            ..Faults::default()
        };
        if let Some((loss, edge)) = self.loss()? {
            f.loss = Some(loss);
            f.edge = edge;
        }
        if !(f.edge.1.is_finite() && f.edge.1 > 0.0) {
            return Err(WorldError::invalid(
                "faults.loss.exponent",
                f.edge.1,
                "must be > 0",
            ));
        }
        f.delay = self.delay()?;
        f.duplicate = prob("faults.duplicate", self.duplicate)?;
        f.queue = self.queue()?;
        if let Some(std) = self.noise()? {
            f.position_std = std;
        }
        for (k, p) in self.partition.iter().enumerate() {
            f.partitions.push(partition(k, p, n)?);
        }
        for (k, r) in self.robot.iter().enumerate() {
            f.robots
                .push((r.tick, r.robot, robot_fault(k, r, n, groups)?));
        }
        f.robots.sort_by_key(|(t, r, _)| (*t, *r));
        Ok(f)
    }

    /// The channels subject to faults: all of them unless `channels` lists some.
    fn channels(&self) -> [bool; Channel::COUNT] {
        let Some(chs) = &self.channels else {
            return [true; Channel::COUNT];
        };
        let mut on = [false; Channel::COUNT];
        for ch in chs {
            on[ch.index()] = true;
        }
        on
    }

    /// The loss model and its (edge, exponent), if `loss` is given; probabilities checked.
    fn loss(&self) -> Result<Option<(Loss, Edge)>, WorldError> {
        Ok(match &self.loss {
            None => None,
            Some(LossFile::Bernoulli { p, edge, exponent }) => Some((
                Loss::Bernoulli {
                    p: prob("faults.loss.p", *p)?,
                },
                (prob("faults.loss.edge", *edge)?, *exponent),
            )),
            Some(LossFile::GilbertElliott {
                p_good_bad,
                p_bad_good,
                loss_good,
                loss_bad,
                edge,
                exponent,
            }) => Some((
                Loss::GilbertElliott {
                    p_gb: prob("faults.loss.p_good_bad", *p_good_bad)?,
                    p_bg: prob("faults.loss.p_bad_good", *p_bad_good)?,
                    loss_good: prob("faults.loss.loss_good", *loss_good)?,
                    loss_bad: prob("faults.loss.loss_bad", *loss_bad)?,
                },
                (prob("faults.loss.edge", *edge)?, *exponent),
            )),
        })
    }

    /// The delay model, if `delay` is given; its bounds and mean checked.
    fn delay(&self) -> Result<Option<Delay>, WorldError> {
        Ok(match &self.delay {
            None => None,
            Some(DelayFile::Fixed { ticks }) => Some(Delay::Fixed(*ticks)),
            Some(DelayFile::Uniform { min, max }) => {
                if min > max {
                    return Err(WorldError::invalid(
                        "faults.delay.min",
                        min,
                        format!("must be ≤ faults.delay.max = {max}"),
                    ));
                }
                Some(Delay::Uniform(*min, *max))
            }
            Some(DelayFile::Exponential { mean, min }) => {
                if !(mean.is_finite() && *mean > 0.0) {
                    return Err(WorldError::invalid(
                        "faults.delay.mean",
                        mean,
                        "must be > 0 ticks",
                    ));
                }
                Some(Delay::Exponential {
                    mean: *mean,
                    min: *min,
                })
            }
        })
    }

    /// The per-link queue bound, if `queue` is given (at least 1).
    fn queue(&self) -> Result<Option<u32>, WorldError> {
        match self.queue {
            Some(0) => Err(WorldError::invalid(
                "faults.queue",
                0,
                "must be at least 1 message per link",
            )),
            q => Ok(q),
        }
    }

    /// The position noise's standard deviation, if `noise` is given (finite, ≥ 0).
    fn noise(&self) -> Result<Option<f64>, WorldError> {
        let Some(nz) = &self.noise else {
            return Ok(None);
        };
        if !(nz.position_std.is_finite() && nz.position_std >= 0.0) {
            return Err(WorldError::invalid(
                "faults.noise.position_std",
                nz.position_std,
                "must be ≥ 0 m",
            ));
        }
        Ok(Some(nz.position_std))
    }
}

/// Check that robot `r`, named by `field`, is one of the `n` robots.
fn robot_ok(field: String, r: u32, n: usize) -> Result<(), WorldError> {
    if (r as usize) < n {
        Ok(())
    } else {
        Err(WorldError::invalid(
            field,
            r,
            format!("must name a robot that exists (0..{n})"),
        ))
    }
}

/// The `k`-th partition: its window and exactly one split, checked against the `n` robots.
fn partition(k: usize, p: &PartitionFile, n: usize) -> Result<Partition, WorldError> {
    if p.from >= p.to {
        return Err(WorldError::invalid(
            format!("faults.partition[{k}].from"),
            p.from,
            format!("must be < to = {}", p.to),
        ));
    }
    let given = [
        p.half_plane.is_some(),
        p.robots.is_some(),
        p.isolate.is_some(),
    ]
    .iter()
    .filter(|x| **x)
    .count();
    if given != 1 {
        return Err(WorldError::invalid(
            format!("faults.partition[{k}]"),
            format!("{given} splits"),
            "must give exactly one of half_plane, robots, isolate",
        ));
    }
    let split = if let Some(h) = p.half_plane {
        if h.normal[0] == 0.0 && h.normal[1] == 0.0 {
            return Err(WorldError::invalid(
                format!("faults.partition[{k}].half_plane.normal"),
                "[0, 0]",
                "must be non-zero",
            ));
        }
        Split::HalfPlane {
            normal: h.normal,
            offset: h.offset,
        }
    } else {
        let set: Vec<u32> = p
            .robots
            .clone()
            .unwrap_or_else(|| vec![p.isolate.unwrap_or(0)]);
        let mut side = vec![false; n];
        for &r in &set {
            robot_ok(format!("faults.partition[{k}].robots"), r, n)?;
            side[r as usize] = true;
        }
        Split::Set(side)
    };
    Ok(Partition {
        from: p.from,
        to: p.to,
        split,
    })
}

/// The `k`-th robot fault, its robot, ticks and group checked (`n` robots, `groups` groups).
fn robot_fault(
    k: usize,
    r: &RobotFaultFile,
    n: usize,
    groups: usize,
) -> Result<RobotFault, WorldError> {
    robot_ok(format!("faults.robot[{k}].robot"), r.robot, n)?;
    Ok(match r.kind {
        RobotFaultKind::Crash => RobotFault::Crash,
        RobotFaultKind::Freeze => {
            let t = r.ticks.ok_or_else(|| {
                WorldError::invalid(
                    format!("faults.robot[{k}].ticks"),
                    "missing",
                    "is required by kind = \"freeze\"",
                )
            })?;
            if t == 0 {
                return Err(WorldError::invalid(
                    format!("faults.robot[{k}].ticks"),
                    0,
                    "must be at least 1",
                ));
            }
            RobotFault::Freeze { ticks: t }
        }
        RobotFaultKind::Join => RobotFault::Join {
            position: r.position,
        },
        RobotFaultKind::Regroup => {
            let g = r.group.ok_or_else(|| {
                WorldError::invalid(
                    format!("faults.robot[{k}].group"),
                    "missing",
                    "is required by kind = \"regroup\"",
                )
            })?;
            if g as usize >= groups {
                return Err(WorldError::invalid(
                    format!("faults.robot[{k}].group"),
                    g,
                    format!("must name a group that exists (0..{groups})"),
                ));
            }
            RobotFault::Regroup { group: g }
        }
    })
}

impl Faults {
    /// Are any link faults configured (loss, delay, duplication, queue, partition)?
    pub fn any_link_fault(&self) -> bool {
        self.loss.is_some()
            || self.edge.0 > 0.0
            || self.delay.is_some()
            || self.duplicate > 0.0
            || self.queue.is_some()
            || !self.partitions.is_empty()
    }

    /// Is the link sender → receiver cut by a partition at tick `tick`?
    pub fn partitioned(&self, tick: u64, a: usize, b: usize, pa: &Vec3, pb: &Vec3) -> bool {
        self.partitions.iter().any(|p| {
            if tick < p.from || tick >= p.to {
                return false;
            }
            match &p.split {
                Split::HalfPlane { normal, offset } => {
                    let side = |q: &Vec3| normal[0] * q.x + normal[1] * q.y >= *offset;
                    side(pa) != side(pb)
                }
                Split::Set(s) => s[a] != s[b],
            }
        })
    }

    /// Delay in ticks beyond the medium's one-tick latency, from uniform draw `u`.
    pub fn delay_ticks(&self, u: f64) -> u32 {
        match self.delay {
            None => 0,
            Some(Delay::Fixed(t)) => t,
            Some(Delay::Uniform(a, b)) => {
                // the span in u64: max − min + 1 overflows u32 for max = u32::MAX (found by
                // the scenario property test)
                let span = u64::from(b - a);
                a + ((u * (span + 1) as f64) as u64).min(span) as u32
            }
            Some(Delay::Exponential { mean, min }) => {
                // inverse CDF of Exp(mean), rounded down to whole ticks
                let x = -mean * (1.0 - u).ln();
                min.saturating_add(x.min(f64::from(u32::MAX / 2)) as u32)
            }
        }
    }

    /// Loss probability on a link with distance d (R = comm radius), given the Gilbert–Elliott
    /// state `bad` of the link.
    pub fn loss_probability(&self, d: f64, r: f64, bad: bool) -> f64 {
        let base = match self.loss {
            None => 0.0,
            Some(Loss::Bernoulli { p }) => p,
            Some(Loss::GilbertElliott {
                loss_good,
                loss_bad,
                ..
            }) => {
                if bad {
                    loss_bad
                } else {
                    loss_good
                }
            }
        };
        let edge = if self.edge.0 > 0.0 && r > 0.0 {
            self.edge.0 * (d / r).min(1.0).powf(self.edge.1)
        } else {
            0.0
        };
        1.0 - (1.0 - base) * (1.0 - edge)
    }

    /// Advance a Gilbert–Elliott link state by one transmission, from draw `u`.
    pub fn next_state(&self, bad: bool, u: f64) -> bool {
        match self.loss {
            Some(Loss::GilbertElliott { p_gb, p_bg, .. }) => {
                if bad {
                    u >= p_bg
                } else {
                    u < p_gb
                }
            }
            _ => false,
        }
    }
}

/// Gaussian noise N(0, std²) on robot i's own position at tick k (Box–Muller on two link
/// draws of the robot with itself on [`OWN_CHANNEL`]).
pub fn position_noise(seed: u64, tick: u64, robot: u32, std: f64) -> (f64, f64) {
    let d = LinkDraw::new(seed, tick, robot, robot, OWN_CHANNEL);
    let u1 = 1.0 - d.uniform(draw::NOISE_X); // (0, 1]
    let u2 = d.uniform(draw::NOISE_Y);
    let r = (-2.0 * u1.ln()).sqrt() * std;
    let a = std::f64::consts::TAU * u2;
    (r * a.cos(), r * a.sin())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn faults(toml_text: &str) -> Result<Faults, WorldError> {
        let f: FaultsFile = toml::from_str(toml_text).unwrap();
        f.validate(10, 3)
    }

    #[test]
    fn bad_settings_name_the_field() {
        let e = faults("[loss]\nmodel = \"bernoulli\"\np = 1.5\n")
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("faults.loss.p = 1.5") && e.contains("[0, 1]"),
            "{e}"
        );
        let e = faults("[delay]\nmodel = \"uniform\"\nmin = 5\nmax = 2\n")
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("faults.delay.min = 5") && e.contains("max = 2"),
            "{e}"
        );
        let e = faults("[[robot]]\ntick = 3\nrobot = 10\nkind = \"crash\"\n")
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("faults.robot[0].robot = 10") && e.contains("0..10"),
            "{e}"
        );
        let e = faults("[[robot]]\ntick = 3\nrobot = 1\nkind = \"regroup\"\ngroup = 3\n")
            .unwrap_err()
            .to_string();
        assert!(e.contains("group = 3"), "{e}");
        let e = faults("duplicate = -0.1\n").unwrap_err().to_string();
        assert!(e.contains("faults.duplicate"), "{e}");
        let e = faults("[[partition]]\nfrom = 5\nto = 5\nisolate = 1\n")
            .unwrap_err()
            .to_string();
        assert!(e.contains("faults.partition[0].from"), "{e}");
    }

    /// Found by the scenario property test: `max = u32::MAX` overflowed the span.
    #[test]
    fn a_uniform_delay_up_to_u32_max_does_not_overflow() {
        let f = Faults {
            delay: Some(Delay::Uniform(0, u32::MAX)),
            ..Faults::default()
        };
        assert_eq!(f.delay_ticks(0.0), 0);
        assert_eq!(f.delay_ticks(0.999_999_999_999), u32::MAX);
        let g = Faults {
            delay: Some(Delay::Uniform(u32::MAX, u32::MAX)),
            ..Faults::default()
        };
        assert_eq!(g.delay_ticks(0.5), u32::MAX);
    }

    #[test]
    fn delay_distributions_have_the_right_statistics() {
        let n = 100_000;
        let draws: Vec<f64> = (0..n)
            .map(|t| LinkDraw::new(3, t, 1, 2, 0).uniform(draw::DELAY))
            .collect();
        let f = Faults {
            delay: Some(Delay::Uniform(2, 5)),
            ..Faults::default()
        };
        let mut hist = [0u32; 8];
        for &u in &draws {
            hist[f.delay_ticks(u) as usize] += 1;
        }
        for (t, &h) in hist.iter().enumerate() {
            let want = if (2..=5).contains(&t) { 0.25 } else { 0.0 };
            assert!(
                (f64::from(h) / n as f64 - want).abs() < 0.01,
                "P(delay = {t}) = {}",
                h
            );
        }
        // exponential: floor(Exp(mean)) has mean 1/(e^{1/mean} − 1)
        let f = Faults {
            delay: Some(Delay::Exponential { mean: 3.0, min: 1 }),
            ..Faults::default()
        };
        let mean: f64 = draws
            .iter()
            .map(|&u| f64::from(f.delay_ticks(u)))
            .sum::<f64>()
            / n as f64;
        let want = 1.0 + 1.0 / ((1.0f64 / 3.0).exp() - 1.0);
        assert!((mean - want).abs() < 0.05, "mean {mean}, want {want}");
    }

    #[test]
    fn gilbert_elliott_bursts_have_geometric_length() {
        let f = Faults {
            loss: Some(Loss::GilbertElliott {
                p_gb: 0.05,
                p_bg: 0.25,
                loss_good: 0.0,
                loss_bad: 1.0,
            }),
            ..Faults::default()
        };
        let mut bad = false;
        let mut bursts = Vec::new();
        let mut run = 0u32;
        let mut bad_ticks = 0u32;
        let n = 200_000;
        for t in 0..n {
            bad = f.next_state(bad, LinkDraw::new(9, t, 0, 1, 0).uniform(draw::STATE));
            if bad {
                run += 1;
                bad_ticks += 1;
            } else if run > 0 {
                bursts.push(run);
                run = 0;
            }
        }
        let mean_burst = bursts.iter().map(|&b| f64::from(b)).sum::<f64>() / bursts.len() as f64;
        assert!(
            (mean_burst - 4.0).abs() < 0.15,
            "mean burst {mean_burst} (1/p_bg = 4)"
        );
        // stationary P(bad) = p_gb / (p_gb + p_bg) = 1/6
        let frac = f64::from(bad_ticks) / n as f64;
        assert!((frac - 1.0 / 6.0).abs() < 0.01, "{frac}");
    }

    #[test]
    fn partitions_split_and_heal() {
        let f = faults("[[partition]]\nfrom = 10\nto = 20\nhalf_plane = { normal = [1.0, 0.0] }\n")
            .unwrap();
        let (l, r) = (Vec3::new(-1.0, 0.0, 0.0), Vec3::new(1.0, 0.0, 0.0));
        assert!(!f.partitioned(9, 0, 1, &l, &r));
        assert!(f.partitioned(10, 0, 1, &l, &r));
        assert!(!f.partitioned(10, 0, 1, &r, &r));
        assert!(!f.partitioned(20, 0, 1, &l, &r), "healed at `to`");
        let f = faults("[[partition]]\nfrom = 0\nto = 5\nisolate = 4\n").unwrap();
        assert!(f.partitioned(1, 4, 2, &l, &l));
        assert!(!f.partitioned(1, 3, 2, &l, &l));
    }

    #[test]
    fn noise_is_gaussian_with_the_given_std() {
        let n = 50_000u64;
        let xs: Vec<f64> = (0..n).map(|t| position_noise(1, t, 3, 0.5).0).collect();
        let mean = xs.iter().sum::<f64>() / n as f64;
        let var = xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n as f64;
        assert!(
            mean.abs() < 0.01 && (var.sqrt() - 0.5).abs() < 0.01,
            "mean {mean} std {}",
            var.sqrt()
        );
    }
}
