//! Scenarios: a TOML file parsed once into validated types.
//!
//! [`ScenarioFile`] mirrors the TOML (every field has a default, unknown keys are errors);
//! [`ScenarioFile::validate`] turns it into a [`Scenario`] or a [`WorldError::Invalid`] that
//! names the field, the value and the constraint. The resolved `ScenarioFile` (defaults filled
//! in, seed included) is what a run directory stores as `scenario.toml`, so rerunning it
//! reproduces the run.

use crate::WorldError;
use crate::faults::{Faults, FaultsFile, RobotFault};
use rand::Rng;
use rand_distr::{Distribution, Normal};
use serde::{Deserialize, Serialize};
use std::path::Path;
use swarmseg_control::registry::ScenarioCtx;
pub use swarmseg_control::registry::{ControllerFile, ControllerSpec, Overlay};
use swarmseg_core::dynamics::{BodyState, Integrator, VelocityCommand};
use swarmseg_core::graph::Graph;
use swarmseg_core::rng::{Purpose, robot_rng, scenario_rng};
use swarmseg_core::{GroupId, Vec3};

/// The scenario `swarmseg sim` and `swarmseg run` use when given none: radial segregation,
/// Scenario 2, 3 groups × 5 robots, the parameters of thesis Sec. 5.2.2.1.
pub const DEFAULT_SCENARIO: &str = include_str!("../../../examples/radial-s2.toml");

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ScenarioFile {
    #[serde(default = "default_name")]
    pub name: String,
    #[serde(default)]
    pub seed: u64,
    #[serde(default = "default_steps")]
    pub steps: u64,
    /// Integration step, seconds.
    #[serde(default = "default_dt")]
    pub dt: f64,
    /// R_com (the thesis's c), metres.
    pub comm_radius: f64,
    pub groups: GroupsFile,
    #[serde(default)]
    pub initial: InitialFile,
    #[serde(default)]
    pub physics: PhysicsFile,
    pub controller: ControllerFile,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub topology: Option<TopologyFile>,
    #[serde(default)]
    pub record: RecordFile,
    #[serde(default, skip_serializing_if = "FaultsFile::is_empty")]
    pub faults: FaultsFile,
    /// Robots whose bodies a bridge process owns (docs/bridge.md).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub bridge: Option<BridgeFile>,
    /// The barrier certificate between every pair of robots, simulated and bridged alike
    /// (docs/bridge.md, "Mutual avoidance"). Absent: off.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub barrier: Option<BarrierFile>,
}

/// `[barrier]`: each tick, before the bodies move, the engine replaces every alive robot's
/// command by the barrier certificate's (`swarmseg_core::barrier`, the QP the bridge runs)
/// over all robots' points at once: the nominal point velocity v + u·dt becomes the safe one
/// closest to it, and u the acceleration that reaches it. 2D only.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BarrierFile {
    /// `false` keeps the table but turns the certificate off.
    #[serde(default = "default_true")]
    pub enabled: bool,
    /// D_s, the least distance between two robots' points (the bodies' controlled points), m.
    #[serde(default = "default_barrier_distance")]
    pub safety_distance: f64,
    /// γ of ḣ ≥ −γ h³.
    #[serde(default = "default_barrier_gain")]
    pub gain: f64,
    /// Speed limit of every filtered point velocity, m/s. Default: for unicycle bodies the
    /// fastest point speed the wheels allow in every direction (the circle inscribed in the
    /// wheel-limit set, 0.138 m/s for the GRITSbot: faster, a sideways command is scaled down
    /// and the certificate no longer holds); for double integrators `physics.max_speed`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub max_speed: Option<f64>,
    /// Walls: the points stay D_s/2 inside this box (both or neither).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub arena_min: Option<[f64; 2]>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub arena_max: Option<[f64; 2]>,
}

fn default_true() -> bool {
    true
}
fn default_barrier_distance() -> f64 {
    0.22
}
fn default_barrier_gain() -> f64 {
    100.0
}

/// `[bridge]`: the robots a bridge (`swarmseg-bridge`) drives; the world waits for its claim
/// before the first tick and takes these robots' states from its reports.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BridgeFile {
    pub robots: Vec<u32>,
    /// A report older than this (seconds, by the world's clock) counts as stale.
    #[serde(default = "default_stale_after")]
    pub stale_after: f64,
    /// Seconds the world waits for the bridge's claim and for the first pose of every listed
    /// robot (tick 0 records the measured poses) before it gives up.
    #[serde(default = "default_claim_timeout")]
    pub claim_timeout: f64,
}

fn default_stale_after() -> f64 {
    0.25
}
fn default_claim_timeout() -> f64 {
    60.0
}

fn default_name() -> String {
    "scenario".into()
}
fn default_steps() -> u64 {
    10_000
}
fn default_dt() -> f64 {
    0.02
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GroupsFile {
    /// Robots per group, lowest group first (hierarchy order of eq. 4.2).
    pub sizes: Vec<u32>,
}

/// Initial positions; velocities start at zero (thesis Sec. 5.2.2.1).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, tag = "distribution", rename_all = "snake_case")]
pub enum InitialFile {
    /// Each coordinate ~ N(mean, std²), independently per robot.
    Normal {
        mean: [f64; 2],
        std: f64,
        /// See [`InitialFile::min_separation`].
        #[serde(default, skip_serializing_if = "Option::is_none")]
        min_separation: Option<f64>,
    },
    /// Each coordinate uniform in [min, max).
    Uniform {
        min: [f64; 2],
        max: [f64; 2],
        /// See [`InitialFile::min_separation`].
        #[serde(default, skip_serializing_if = "Option::is_none")]
        min_separation: Option<f64>,
    },
    /// Explicit positions, one per robot, in robot-id order.
    Explicit { positions: Vec<[f64; 2]> },
}

impl Default for InitialFile {
    fn default() -> Self {
        InitialFile::Normal {
            mean: [0.0, 0.0],
            std: 5.0,
            min_separation: None,
        }
    }
}

/// Integration sub-steps per tick at most (`physics.substeps`).
pub const MAX_SUBSTEPS: u32 = 1000;

/// Redraws per robot before `initial.min_separation` is reported unreachable.
pub const PLACEMENT_ATTEMPTS: u32 = 100_000;
/// Redraws over all robots before `initial.min_separation` is reported unreachable (a region
/// that nearly holds the swarm would otherwise cost up to N · PLACEMENT_ATTEMPTS draws).
pub const PLACEMENT_ATTEMPTS_TOTAL: u64 = 10 * PLACEMENT_ATTEMPTS as u64;

impl InitialFile {
    /// `min_separation` (m) of a random distribution: robot i (in id order) is redrawn, from
    /// its own `Placement` stream, while it is closer than this to a robot placed before it
    /// (in 3D, z included). Without it two robots may start in contact: the curve law's
    /// potential (4.8) is 0 below c_in, and its collision-free argument (4.24)–(4.29) assumes
    /// every pair starts beyond c_in. The first draw of every robot is the same as without
    /// the option, so only the robots that were too close move.
    pub fn min_separation(&self) -> Option<f64> {
        match self {
            InitialFile::Normal { min_separation, .. }
            | InitialFile::Uniform { min_separation, .. } => *min_separation,
            InitialFile::Explicit { .. } => None,
        }
    }
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PhysicsFile {
    #[serde(default = "one")]
    pub substeps: u32,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub max_speed: Option<f64>,
    /// The body every simulated robot has: the double integrator of eq. (4.1) (default), or a
    /// differential-drive unicycle driven through the feedback linearization of App. A.1.2.
    #[serde(default, skip_serializing_if = "BodyKind::is_default")]
    pub body: BodyKind,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub unicycle: Option<UnicycleFile>,
    /// How a double-integrator body turns the acceleration (4.40) into motion:
    /// `semi_implicit_euler` (default, [`Integrator`]) or `velocity_command`, the author's
    /// Robotarium discretisation ([`VelocityCommand`]).
    #[serde(default, skip_serializing_if = "IntegratorKind::is_default")]
    pub integrator: IntegratorKind,
    /// g of `velocity_command`: the fraction of the command the robot executes and reports
    /// (the script's single-integrator-to-unicycle gain, 0.75); default 1.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub command_gain: Option<f64>,
}

#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum IntegratorKind {
    #[default]
    SemiImplicitEuler,
    VelocityCommand,
}

impl IntegratorKind {
    fn is_default(&self) -> bool {
        *self == IntegratorKind::SemiImplicitEuler
    }
}

#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum BodyKind {
    #[default]
    DoubleIntegrator,
    Unicycle,
}

impl BodyKind {
    fn is_default(&self) -> bool {
        *self == BodyKind::DoubleIntegrator
    }
}

/// `[physics.unicycle]`: the differential-drive body (App. A.1.2); defaults are the
/// Robotarium's GRITSbot X (wheel radius 0.016 m, base 0.105 m, 0.2 m/s).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct UnicycleFile {
    /// `velocity`: the robot takes (v, ω) (the Robotarium's input); `acceleration`: (a, Υ)
    /// of eq. (A.12).
    #[serde(default = "default_uni_mode")]
    pub mode: swarmseg_core::unicycle::UnicycleMode,
    /// d_a of eq. (A.8), metres: the controlled point ahead of the axle.
    #[serde(default = "default_projection")]
    pub projection_distance: f64,
    #[serde(default = "default_wheel_radius")]
    pub wheel_radius: f64,
    #[serde(default = "default_axle")]
    pub axle_length: f64,
    /// rad/s per wheel (0.2 m/s / 0.016 m = 12.5 on the GRITSbot X).
    #[serde(default = "default_wheel_speed")]
    pub max_wheel_speed: f64,
}

fn default_uni_mode() -> swarmseg_core::unicycle::UnicycleMode {
    swarmseg_core::unicycle::UnicycleMode::Velocity
}
fn default_projection() -> f64 {
    0.05
}
fn default_wheel_radius() -> f64 {
    swarmseg_core::unicycle::UnicycleLimits::robotarium().wheel_radius
}
fn default_axle() -> f64 {
    swarmseg_core::unicycle::UnicycleLimits::robotarium().axle_length
}
fn default_wheel_speed() -> f64 {
    swarmseg_core::unicycle::UnicycleLimits::robotarium().max_wheel_speed
}

impl Default for UnicycleFile {
    fn default() -> Self {
        Self {
            mode: default_uni_mode(),
            projection_distance: default_projection(),
            wheel_radius: default_wheel_radius(),
            axle_length: default_axle(),
            max_wheel_speed: default_wheel_speed(),
        }
    }
}

/// A validated unicycle body.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct UnicycleBody {
    pub mode: swarmseg_core::unicycle::UnicycleMode,
    pub projection_distance: f64,
    pub limits: swarmseg_core::unicycle::UnicycleLimits,
}

fn one() -> u32 {
    1
}

impl Default for PhysicsFile {
    fn default() -> Self {
        Self {
            substeps: 1,
            max_speed: None,
            body: BodyKind::DoubleIntegrator,
            unicycle: None,
            integrator: IntegratorKind::SemiImplicitEuler,
            command_gain: None,
        }
    }
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, tag = "kind", rename_all = "snake_case")]
pub enum TopologyFile {
    /// A random connected graph from the scenario seed: a random tree plus each other pair with
    /// probability `extra_edge_p`.
    Random {
        #[serde(default)]
        extra_edge_p: f64,
    },
    /// The ring 0–1–…–(N−1)–0.
    Ring,
    /// Explicit undirected edges.
    Edges { edges: Vec<[u32; 2]> },
}

#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RecordFile {
    /// Write every K-th tick to `trajectory.csv` and `metrics.csv` (the last tick always).
    /// 0 = choose ([`default_record_every`]): about 2,000 ticks, fewer for a swarm of more than
    /// 1,000 robots.
    #[serde(default)]
    pub every: u64,
    /// The files' format: `csv` (the default) or `parquet` (`trajectory.parquet` and
    /// `metrics.parquet` instead of the CSVs; `--format`). Left out of the resolved
    /// `scenario.toml` when it is csv, so that files written before it stay the same.
    #[serde(default, skip_serializing_if = "RecordFormat::is_csv")]
    pub format: RecordFormat,
}

/// Ticks a default recording writes ([`default_record_every`]), the swarm's size allowing.
pub const DEFAULT_RECORDED_TICKS: u64 = 2_000;
/// Trajectory rows a default recording stays within (~107 bytes a row in `trajectory.csv`:
/// ~210 MB): 2,000 ticks of up to 1,000 robots.
pub const DEFAULT_RECORDED_ROWS: u64 = 2_000_000;

/// `record.every` when the scenario leaves it 0: every tick up to 2,000 steps, then every
/// `steps / 2,000`-th, so that about [`DEFAULT_RECORDED_TICKS`] ticks are written; a swarm of
/// more than 1,000 robots gets fewer ticks (at least 20), so that the trajectory stays
/// within about [`DEFAULT_RECORDED_ROWS`] rows: 10,000 robots for 20,000 steps, every 100th
/// tick (200 ticks, 2 M rows) instead of every 10th (20 M rows, 2 GB of CSV, the run's
/// largest cost). The uniformity error, the least distance and the pictures come from the
/// recorded ticks, so they see fewer of them; `record.every` / `--record-every` choose.
pub fn default_record_every(steps: u64, robots: usize) -> u64 {
    let ticks = (DEFAULT_RECORDED_ROWS / (robots as u64).max(1)).clamp(20, DEFAULT_RECORDED_TICKS);
    (steps / ticks).max(1)
}

/// The format of a run directory's trajectory and metrics tables.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum RecordFormat {
    /// `trajectory.csv`, `metrics.csv`.
    #[default]
    Csv,
    /// `trajectory.parquet`, `metrics.parquet` (`swarmseg_world::columnar`).
    Parquet,
}

impl RecordFormat {
    /// The names the command line and the scenario file accept.
    pub const NAMES: [&'static str; 2] = ["csv", "parquet"];

    pub fn is_csv(&self) -> bool {
        *self == RecordFormat::Csv
    }

    pub fn name(self) -> &'static str {
        match self {
            RecordFormat::Csv => "csv",
            RecordFormat::Parquet => "parquet",
        }
    }

    /// The trajectory and metrics file names.
    pub fn files(self) -> [&'static str; 2] {
        match self {
            RecordFormat::Csv => ["trajectory.csv", "metrics.csv"],
            RecordFormat::Parquet => ["trajectory.parquet", "metrics.parquet"],
        }
    }
}

impl std::str::FromStr for RecordFormat {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "csv" => Ok(RecordFormat::Csv),
            "parquet" => Ok(RecordFormat::Parquet),
            _ => Err(format!("must be one of {}", Self::NAMES.join(", "))),
        }
    }
}

/// A validated scenario.
#[derive(Clone, Debug)]
pub struct Scenario {
    /// The resolved file (defaults filled in), as written to `scenario.toml`.
    pub file: ScenarioFile,
    pub name: String,
    pub seed: u64,
    pub steps: u64,
    pub dt: f64,
    pub comm_radius: f64,
    /// Group of each robot, robot-id order; robots are numbered group by group.
    pub groups: Vec<GroupId>,
    pub group_sizes: Vec<u32>,
    pub initial: Vec<BodyState>,
    pub integrator: Integrator,
    pub controller: ControllerSpec,
    pub topology: Option<Graph>,
    pub record_every: u64,
    /// 2 or 3.
    pub dims: u8,
    pub faults: Faults,
    /// Validated `[bridge]` (robot ids distinct and in range).
    pub bridge: Option<BridgeFile>,
    /// Some: every simulated body is a unicycle (App. A.1.2); None: the double integrator.
    pub unicycle: Option<UnicycleBody>,
    /// Some: the double integrator is stepped as a velocity command (`[physics] integrator =
    /// "velocity_command"`) instead of by `integrator`.
    pub velocity_command: Option<VelocityCommand>,
    /// Some: the barrier certificate between all robots (`[barrier]`, enabled).
    pub barrier: Option<swarmseg_core::barrier::BarrierParams>,
}

impl Scenario {
    /// Warnings about this valid scenario (gains likely unstable at its step, …), each with
    /// its fields and numbers; the command line prints them and `summary.json` keeps them.
    pub fn warnings(&self) -> Vec<String> {
        self.controller
            .warnings(&swarmseg_control::registry::WarnCtx {
                dt: self.dt,
                robots: self.groups.len(),
                groups: self.group_sizes.len(),
                topology_lambda_max: self.topology.as_ref().map(Graph::laplacian_lambda_max),
                command_gain: self.velocity_command.map(|c| c.gain),
            })
    }
}

/// A scenario file whose every constraint holds, before its seeded draws
/// ([`ScenarioFile::build`]).
#[derive(Clone, Debug)]
pub struct Checked {
    pub n: usize,
    pub controller: ControllerSpec,
    pub integrator: Integrator,
    pub unicycle: Option<UnicycleBody>,
    pub velocity_command: Option<VelocityCommand>,
    pub faults: Faults,
    pub bridge: Option<BridgeFile>,
    pub barrier: Option<swarmseg_core::barrier::BarrierParams>,
}

impl ScenarioFile {
    /// Parse TOML text; `path` names the file in errors.
    pub fn parse(text: &str, path: &Path) -> Result<Self, WorldError> {
        toml::from_str(text).map_err(|e| WorldError::ParseScenario {
            path: path.to_path_buf(),
            message: e.to_string(),
        })
    }

    pub fn load(path: &Path) -> Result<Self, WorldError> {
        let text = std::fs::read_to_string(path).map_err(|e| WorldError::ReadScenario {
            path: path.to_path_buf(),
            source: e,
        })?;
        Self::parse(&text, path)
    }

    pub fn default_scenario() -> Self {
        Self::parse(DEFAULT_SCENARIO, Path::new("<embedded default>"))
            .expect("the embedded default parses")
    }

    pub fn to_toml(&self) -> String {
        toml::to_string_pretty(self).expect("a scenario always serialises")
    }

    /// Check every constraint and build the validated scenario: [`ScenarioFile::check`], then
    /// the seeded draws of [`ScenarioFile::build`].
    pub fn validate(&self) -> Result<Scenario, WorldError> {
        self.build(self.check()?)
    }

    /// Every constraint, section by section, without drawing anything random.
    pub fn check(&self) -> Result<Checked, WorldError> {
        let n = self.check_groups()?;
        let controller = self
            .controller
            .validate(&ScenarioCtx {
                comm_radius: self.comm_radius,
                group_sizes: &self.groups.sizes,
                dt: self.dt,
                integrator: Integrator {
                    dt: self.dt,
                    substeps: self.physics.substeps.max(1),
                    max_speed: self.physics.max_speed,
                },
            })
            .map_err(WorldError::from)?;
        let dims = controller.info().dims;
        let (integrator, unicycle) = self.check_physics(dims)?;
        let velocity_command = self.check_velocity_command()?;
        self.check_initial(n)?;
        let faults = self.faults.validate(n, self.groups.sizes.len())?;
        let bridge = self.check_bridge(n)?;
        let barrier = self.check_barrier(dims, unicycle.as_ref())?;
        Ok(Checked {
            n,
            controller,
            integrator,
            unicycle,
            velocity_command,
            faults,
            bridge,
            barrier,
        })
    }

    /// The seeded draws of a checked scenario: the topology (if the file asks for a random one)
    /// and the initial states.
    pub fn build(&self, c: Checked) -> Result<Scenario, WorldError> {
        let n = c.n;
        let info = c.controller.info();
        let dims = info.dims;
        let topology = self.topology_graph(n, info.needs_topology, info.name)?;
        let mut initial = self.initial_states(n)?;
        if dims == 3 {
            // z from its own stream: normal with the same σ, or uniform over the y range
            for (i, st) in initial.iter_mut().enumerate() {
                let mut rng = robot_rng(self.seed, i as u32, Purpose::Scenario);
                st.position.z = match &self.initial {
                    InitialFile::Normal { std, .. } => Normal::new(0.0, *std)
                        .map(|d| d.sample(&mut rng))
                        .unwrap_or(0.0),
                    InitialFile::Uniform { min, max, .. } => rng.random_range(min[1]..max[1]),
                    InitialFile::Explicit { .. } => 0.0,
                };
            }
        }
        if let Some(sep) = self.initial.min_separation() {
            self.separate(&mut initial, sep, dims)?;
        }
        for &(_, r, f) in &c.faults.robots {
            if let RobotFault::Join { position: Some(p) } = f {
                initial[r as usize].position = Vec3::new(p[0], p[1], 0.0);
            }
        }
        let record_every = if self.record.every == 0 {
            default_record_every(self.steps, n)
        } else {
            self.record.every
        };
        let groups: Vec<GroupId> = self
            .groups
            .sizes
            .iter()
            .enumerate()
            .flat_map(|(g, &s)| std::iter::repeat_n(GroupId(g as u16), s as usize))
            .collect();
        Ok(Scenario {
            file: self.clone(),
            name: self.name.clone(),
            seed: self.seed,
            steps: self.steps,
            dt: self.dt,
            comm_radius: self.comm_radius,
            group_sizes: self.groups.sizes.clone(),
            groups,
            initial,
            integrator: c.integrator,
            controller: c.controller,
            topology,
            record_every,
            dims,
            faults: c.faults,
            bridge: c.bridge,
            velocity_command: c.velocity_command,
            unicycle: c.unicycle,
            barrier: c.barrier,
        })
    }

    /// dt, steps, R_com and the group sizes; returns the number of robots.
    fn check_groups(&self) -> Result<usize, WorldError> {
        if !(self.dt.is_finite() && self.dt > 0.0) {
            return Err(WorldError::invalid(
                "dt",
                self.dt,
                "must be a positive number of seconds",
            ));
        }
        if self.steps == 0 {
            return Err(WorldError::invalid(
                "steps",
                self.steps,
                "must be at least 1",
            ));
        }
        if !(self.comm_radius.is_finite() && self.comm_radius > 0.0) {
            return Err(WorldError::invalid(
                "comm_radius",
                self.comm_radius,
                "must be > 0",
            ));
        }
        if self.groups.sizes.is_empty() {
            return Err(WorldError::invalid(
                "groups.sizes",
                "[]",
                "must name at least one group (zero robots)",
            ));
        }
        if self.groups.sizes.len() > u16::MAX as usize {
            return Err(WorldError::invalid(
                "groups.sizes",
                self.groups.sizes.len(),
                "must have at most 65535 groups",
            ));
        }
        for (k, &n) in self.groups.sizes.iter().enumerate() {
            if n == 0 {
                return Err(WorldError::invalid(
                    format!("groups.sizes[{k}]"),
                    0,
                    "must be at least 1 robot per group",
                ));
            }
        }
        let n: u64 = self.groups.sizes.iter().map(|&s| u64::from(s)).sum();
        if n > 1_000_000 {
            return Err(WorldError::invalid(
                "groups.sizes",
                n,
                "must total at most 1,000,000 robots",
            ));
        }
        Ok(n as usize)
    }

    /// `[physics]`: substeps, speed limit and the body (unicycle needs 2D, App. A.1.2).
    fn check_physics(&self, dims: u8) -> Result<(Integrator, Option<UnicycleBody>), WorldError> {
        if !(1..=MAX_SUBSTEPS).contains(&self.physics.substeps) {
            // (a fuzzing run found u32::MAX substeps: a tick that never ends)
            return Err(WorldError::invalid(
                "physics.substeps",
                self.physics.substeps,
                format!("must be from 1 to {MAX_SUBSTEPS} integration steps per tick"),
            ));
        }
        if let Some(v) = self.physics.max_speed
            && !(v.is_finite() && v > 0.0)
        {
            return Err(WorldError::invalid(
                "physics.max_speed",
                v,
                "must be > 0 m/s",
            ));
        }
        let unicycle = match (self.physics.body, self.physics.unicycle) {
            (BodyKind::DoubleIntegrator, Some(_)) => {
                return Err(WorldError::invalid(
                    "physics.unicycle",
                    "{...}",
                    "is only read with physics.body = \"unicycle\"",
                ));
            }
            (BodyKind::DoubleIntegrator, None) => None,
            (BodyKind::Unicycle, u) => {
                let u = u.unwrap_or_default();
                if let Some(v) = self.physics.max_speed {
                    return Err(WorldError::invalid(
                        "physics.max_speed",
                        v,
                        "is not used by a unicycle body: its speed limit is the wheels' \
                         (physics.unicycle.max_wheel_speed · wheel_radius)",
                    ));
                }
                if self.physics.substeps != 1 {
                    return Err(WorldError::invalid(
                        "physics.substeps",
                        self.physics.substeps,
                        "must be 1 with a unicycle body (its pose is integrated exactly along arcs)",
                    ));
                }
                if dims != 2 {
                    return Err(WorldError::invalid(
                        "physics.body",
                        "\"unicycle\"",
                        "needs a planar (2D) scenario",
                    ));
                }
                for (name, v) in [
                    ("projection_distance", u.projection_distance),
                    ("wheel_radius", u.wheel_radius),
                    ("axle_length", u.axle_length),
                    ("max_wheel_speed", u.max_wheel_speed),
                ] {
                    if !(v.is_finite() && v > 0.0) {
                        return Err(WorldError::invalid(
                            format!("physics.unicycle.{name}"),
                            v,
                            "must be > 0 (App. A.1.2 needs d_a > 0: det A = d_a)",
                        ));
                    }
                }
                Some(UnicycleBody {
                    mode: u.mode,
                    projection_distance: u.projection_distance,
                    limits: swarmseg_core::unicycle::UnicycleLimits {
                        wheel_radius: u.wheel_radius,
                        axle_length: u.axle_length,
                        max_wheel_speed: u.max_wheel_speed,
                    },
                })
            }
        };
        let integrator = Integrator {
            dt: self.dt,
            substeps: self.physics.substeps,
            max_speed: self.physics.max_speed,
        };
        Ok((integrator, unicycle))
    }

    /// `[physics] integrator` and `command_gain`: the velocity command needs the double
    /// integrator, one substep (the command is held over the tick) and g in (0, 1].
    fn check_velocity_command(&self) -> Result<Option<VelocityCommand>, WorldError> {
        let ph = &self.physics;
        if ph.integrator == IntegratorKind::SemiImplicitEuler {
            if let Some(g) = ph.command_gain {
                return Err(WorldError::invalid(
                    "physics.command_gain",
                    g,
                    "is only read with physics.integrator = \"velocity_command\"",
                ));
            }
            return Ok(None);
        }
        if ph.body != BodyKind::DoubleIntegrator {
            return Err(WorldError::invalid(
                "physics.integrator",
                "\"velocity_command\"",
                "needs physics.body = \"double_integrator\" (a unicycle takes velocities \
                 through physics.unicycle.mode)",
            ));
        }
        if ph.substeps != 1 {
            return Err(WorldError::invalid(
                "physics.substeps",
                ph.substeps,
                "must be 1 with physics.integrator = \"velocity_command\" (one command per tick)",
            ));
        }
        let gain = ph.command_gain.unwrap_or(1.0);
        if !(gain.is_finite() && gain > 0.0 && gain <= 1.0) {
            return Err(WorldError::invalid(
                "physics.command_gain",
                gain,
                "must be in (0, 1]",
            ));
        }
        Ok(Some(VelocityCommand {
            dt: self.dt,
            max_speed: ph.max_speed,
            gain,
        }))
    }

    /// `[bridge]`: distinct robot ids in range, positive timeouts.
    fn check_bridge(&self, n: usize) -> Result<Option<BridgeFile>, WorldError> {
        let bridge = match &self.bridge {
            None => None,
            Some(b) => {
                let mut seen = std::collections::BTreeSet::new();
                for (k, &r) in b.robots.iter().enumerate() {
                    if r as usize >= n {
                        return Err(WorldError::invalid(
                            format!("bridge.robots[{k}]"),
                            r,
                            format!("must be a robot id below {n} (the scenario has {n} robots)"),
                        ));
                    }
                    if !seen.insert(r) {
                        return Err(WorldError::invalid(
                            format!("bridge.robots[{k}]"),
                            r,
                            "must not repeat a robot id",
                        ));
                    }
                }
                if b.robots.is_empty() {
                    return Err(WorldError::invalid(
                        "bridge.robots",
                        "[]",
                        "must name at least one robot (or leave out [bridge])",
                    ));
                }
                for (name, v) in [
                    ("stale_after", b.stale_after),
                    ("claim_timeout", b.claim_timeout),
                ] {
                    if !(v.is_finite() && v > 0.0) {
                        return Err(WorldError::invalid(
                            format!("bridge.{name}"),
                            v,
                            "must be > 0 s",
                        ));
                    }
                }
                Some(b.clone())
            }
        };
        Ok(bridge)
    }

    /// `[barrier]`: 2D, positive distance, gain and speed, an arena given by both corners.
    fn check_barrier(
        &self,
        dims: u8,
        unicycle: Option<&UnicycleBody>,
    ) -> Result<Option<swarmseg_core::barrier::BarrierParams>, WorldError> {
        let Some(b) = self.barrier.as_ref().filter(|b| b.enabled) else {
            return Ok(None);
        };
        if dims != 2 {
            return Err(WorldError::invalid(
                "barrier",
                format!("dims = {dims}"),
                "works in the plane only: leave out [barrier] for a 3D controller",
            ));
        }
        let max_speed = match (b.max_speed, unicycle, self.physics.max_speed) {
            (Some(s), ..) => s,
            (None, Some(u), _) => {
                // |v| + |ω| L/2 ≤ r φ̇_max, ω = v_⊥/d: a diamond in the point's velocity plane
                // with half-axes a (ahead) and b (sideways); its inscribed circle
                let a = u.limits.wheel_radius * u.limits.max_wheel_speed;
                let b = a * u.projection_distance / (0.5 * u.limits.axle_length);
                a * b / a.hypot(b)
            }
            (None, None, Some(s)) => s,
            (None, None, None) => {
                return Err(WorldError::invalid(
                    "barrier.max_speed",
                    "missing",
                    "is needed for a double-integrator body without physics.max_speed",
                ));
            }
        };
        for (name, v) in [
            ("safety_distance", b.safety_distance),
            ("gain", b.gain),
            ("max_speed", max_speed),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(WorldError::invalid(
                    format!("barrier.{name}"),
                    v,
                    "must be > 0",
                ));
            }
        }
        let boundary = match (b.arena_min, b.arena_max) {
            (None, None) => None,
            (Some(lo), Some(hi)) if (0..2).all(|k| lo[k].is_finite() && lo[k] < hi[k]) => {
                Some((lo, hi))
            }
            (Some(_), Some(hi)) => {
                return Err(WorldError::invalid(
                    "barrier.arena_max",
                    format!("{hi:?}"),
                    "must be above barrier.arena_min in x and y",
                ));
            }
            (lo, _) => {
                return Err(WorldError::invalid(
                    "barrier.arena_min",
                    format!("{lo:?}"),
                    "arena_min and arena_max go together",
                ));
            }
        };
        Ok(Some(swarmseg_core::barrier::BarrierParams {
            gain: b.gain,
            safety_distance: b.safety_distance,
            max_speed,
            boundary,
            ..Default::default()
        }))
    }

    /// The fixed underlying topology, drawn from the scenario seed when it is random; an error
    /// when the controller needs one and the file has none, or when it is not connected.
    pub fn topology_graph(
        &self,
        n: usize,
        needs_topology: bool,
        controller: &str,
    ) -> Result<Option<Graph>, WorldError> {
        let topology = match (&self.topology, needs_topology) {
            (None, true) => {
                return Err(WorldError::invalid(
                    "topology",
                    "missing",
                    format!(
                        "is required by the {} controller (it runs over a fixed topology: radial scenario 1, eq. 4.33; curve, eqs. 4.3–4.7)",
                        controller
                    ),
                ));
            }
            (None, false) => None,
            (Some(t), _) => {
                let g = match t {
                    TopologyFile::Random { extra_edge_p } => {
                        if !(0.0..=1.0).contains(extra_edge_p) {
                            return Err(WorldError::invalid(
                                "topology.extra_edge_p",
                                extra_edge_p,
                                "must be a probability in [0, 1]",
                            ));
                        }
                        Graph::random_connected(n, *extra_edge_p, &mut scenario_rng(self.seed, 1))
                    }
                    TopologyFile::Ring => Graph::ring(n),
                    TopologyFile::Edges { edges } => {
                        let e: Vec<(u32, u32)> = edges.iter().map(|[a, b]| (*a, *b)).collect();
                        Graph::from_edges(n, &e).map_err(|e| {
                            WorldError::invalid(
                                "topology.edges",
                                format!("[{}, {}]", e.a, e.b),
                                format!("is invalid: {} ({} robots)", e.why, n),
                            )
                        })?
                    }
                };
                if n > 1 && !g.is_connected() {
                    return Err(WorldError::invalid(
                        "topology",
                        format!("{} components", g.components()),
                        "must be connected (thesis Secs. 4.2.2, 4.3.4.1)",
                    ));
                }
                Some(g)
            }
        };
        Ok(topology)
    }

    /// `[initial]`: σ ≥ 0, min < max, one explicit position per robot.
    fn check_initial(&self, n: usize) -> Result<(), WorldError> {
        if let Some(sep) = self.initial.min_separation()
            && !(sep.is_finite() && sep >= 0.0)
        {
            return Err(WorldError::invalid(
                "initial.min_separation",
                sep,
                "must be a distance ≥ 0 (m)",
            ));
        }
        match &self.initial {
            InitialFile::Normal { std, mean, .. } => {
                if !(std.is_finite() && *std >= 0.0) {
                    return Err(WorldError::invalid("initial.std", std, "must be ≥ 0"));
                }
                for k in 0..2 {
                    if !mean[k].is_finite() {
                        return Err(WorldError::invalid(
                            format!("initial.mean[{k}]"),
                            mean[k],
                            "must be finite",
                        ));
                    }
                }
            }
            InitialFile::Uniform { min, max, .. } => {
                for k in 0..2 {
                    if !(max[k] - min[k]).is_finite() {
                        return Err(WorldError::invalid(
                            format!("initial.max[{k}] − initial.min[{k}]"),
                            max[k] - min[k],
                            "must be finite (both bounds finite, their distance too)",
                        ));
                    }
                    if !(min[k] < max[k]) {
                        return Err(WorldError::invalid(
                            format!("initial.min[{k}]"),
                            min[k],
                            format!("must be < initial.max[{k}] = {}", max[k]),
                        ));
                    }
                }
            }
            InitialFile::Explicit { positions } => {
                if let Some(i) = positions
                    .iter()
                    .position(|p| !p.iter().all(|v| v.is_finite()))
                {
                    return Err(WorldError::invalid(
                        format!("initial.positions[{i}]"),
                        format!("{:?}", positions[i]),
                        "must be finite",
                    ));
                }
                if positions.len() != n {
                    return Err(WorldError::invalid(
                        "initial.positions",
                        format!("{} positions", positions.len()),
                        format!("must give one position per robot ({n})"),
                    ));
                }
            }
        }
        Ok(())
    }

    /// [`InitialFile::min_separation`]: redraw robot i from its `Placement` stream (x, y by the
    /// distribution, z in 3D as the first draw does) while it is within `sep` of a robot j < i.
    fn separate(&self, initial: &mut [BodyState], sep: f64, dims: u8) -> Result<(), WorldError> {
        if !(sep > 0.0) {
            return Ok(()); // nothing is closer than 0
        }
        let draw = |rng: &mut rand_chacha::ChaCha8Rng| -> Vec3 {
            let (x, y, z_range) = match &self.initial {
                InitialFile::Normal { mean, std, .. } => {
                    let normal = Normal::new(0.0, *std).expect("checked: std ≥ 0");
                    let x = mean[0] + normal.sample(rng);
                    let y = mean[1] + normal.sample(rng);
                    (x, y, None)
                }
                InitialFile::Uniform { min, max, .. } => (
                    rng.random_range(min[0]..max[0]),
                    rng.random_range(min[1]..max[1]),
                    Some((min[1], max[1])),
                ),
                InitialFile::Explicit { .. } => unreachable!("no min_separation"),
            };
            let z = if dims == 3 {
                match (z_range, &self.initial) {
                    (Some((lo, hi)), _) => rng.random_range(lo..hi),
                    (None, InitialFile::Normal { std, .. }) => {
                        Normal::new(0.0, *std).map(|d| d.sample(rng)).unwrap_or(0.0)
                    }
                    _ => 0.0,
                }
            } else {
                0.0
            };
            Vec3::new(x, y, z)
        };
        // the robots placed so far, hashed by cells of side `sep`: a robot closer than `sep`
        // is in one of the 3×3(×3) cells around, so a check costs O(1), not O(i) (the
        // scenario property test found 10⁶ robots with a separation taking O(N²))
        let cell = |p: &Vec3| {
            let c = |x| crate::grid::cell_coord(x, sep);
            (c(p.x), c(p.y), c(p.z))
        };
        let mut cells: std::collections::HashMap<(i64, i64, i64), Vec<u32>> =
            std::collections::HashMap::new();
        let clear =
            |p: &Vec3,
             initial: &[BodyState],
             cells: &std::collections::HashMap<(i64, i64, i64), Vec<u32>>| {
                let (cx, cy, cz) = cell(p);
                let dz = if dims == 3 { -1..=1 } else { 0..=0 };
                dz.clone().all(|z| {
                    (-1..=1).all(|y| {
                        (-1..=1).all(|x| {
                            cells.get(&(cx + x, cy + y, cz + z)).is_none_or(|js| {
                                js.iter()
                                    .all(|&j| (initial[j as usize].position - p).norm() >= sep)
                            })
                        })
                    })
                })
            };
        if let Some(first) = initial.first() {
            cells.entry(cell(&first.position)).or_default().push(0);
        }
        let mut total = 0u64;
        for i in 1..initial.len() {
            let here = initial[i].position;
            if clear(&here, initial, &cells) {
                cells.entry(cell(&here)).or_default().push(i as u32);
                continue;
            }
            let mut rng = robot_rng(self.seed, i as u32, Purpose::Placement);
            let mut attempts = 0;
            loop {
                let p = draw(&mut rng);
                if clear(&p, initial, &cells) {
                    initial[i].position = p;
                    cells.entry(cell(&p)).or_default().push(i as u32);
                    break;
                }
                attempts += 1;
                total += 1;
                if total == PLACEMENT_ATTEMPTS_TOTAL {
                    return Err(WorldError::invalid(
                        "initial.min_separation",
                        sep,
                        format!(
                            "placing robots 0..={i} at least {sep} m apart took \
                             {PLACEMENT_ATTEMPTS_TOTAL} redraws: enlarge the initial region or \
                             lower it"
                        ),
                    ));
                }
                if attempts == PLACEMENT_ATTEMPTS {
                    return Err(WorldError::invalid(
                        "initial.min_separation",
                        sep,
                        format!(
                            "could not place robot {i} at least {sep} m from robots 0..{i} in \
                             {PLACEMENT_ATTEMPTS} draws: enlarge the initial region or lower it"
                        ),
                    ));
                }
            }
        }
        Ok(())
    }

    /// The initial states of a checked `[initial]`, from each robot's `Initial` stream.
    fn initial_states(&self, n: usize) -> Result<Vec<BodyState>, WorldError> {
        let mut out = Vec::with_capacity(n);
        match &self.initial {
            InitialFile::Normal { mean, std, .. } => {
                let normal = Normal::new(0.0, *std)
                    .map_err(|e| WorldError::invalid("initial.std", std, e.to_string()))?;
                for i in 0..n {
                    let mut rng = robot_rng(self.seed, i as u32, Purpose::Initial);
                    let p = Vec3::new(
                        mean[0] + normal.sample(&mut rng),
                        mean[1] + normal.sample(&mut rng),
                        0.0,
                    );
                    out.push(BodyState {
                        position: p,
                        velocity: Vec3::zeros(),
                    });
                }
            }
            InitialFile::Uniform { min, max, .. } => {
                for i in 0..n {
                    let mut rng = robot_rng(self.seed, i as u32, Purpose::Initial);
                    let p = Vec3::new(
                        rng.random_range(min[0]..max[0]),
                        rng.random_range(min[1]..max[1]),
                        0.0,
                    );
                    out.push(BodyState {
                        position: p,
                        velocity: Vec3::zeros(),
                    });
                }
            }
            InitialFile::Explicit { positions } => {
                for p in positions {
                    out.push(BodyState {
                        position: Vec3::new(p[0], p[1], 0.0),
                        velocity: Vec3::zeros(),
                    });
                }
            }
        }
        Ok(out)
    }
}

/// Parse a `--groups 5,5,5` argument.
pub fn parse_groups(arg: &str) -> Result<Vec<u32>, WorldError> {
    let mut sizes = Vec::new();
    for (k, part) in arg.split(',').enumerate() {
        let part = part.trim();
        let n: u32 = part.parse().map_err(|_| {
            WorldError::invalid(
                format!("--groups[{k}]"),
                format!("{part:?}"),
                "must be a whole number of robots",
            )
        })?;
        if n == 0 {
            return Err(WorldError::invalid(
                format!("--groups[{k}]"),
                0,
                "must be at least 1 robot per group",
            ));
        }
        sizes.push(n);
    }
    Ok(sizes)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn substeps_are_bounded() {
        let mut f = ScenarioFile::default_scenario();
        f.physics.substeps = u32::MAX;
        let e = f.validate().unwrap_err().to_string();
        assert!(e.contains("physics.substeps") && e.contains("1000"), "{e}");
        f.physics.substeps = 1000;
        assert!(f.validate().is_ok());
    }

    /// `record.every = 0`: every tick up to 2,000 steps, then about 2,000 ticks, and a swarm
    /// of more than 1,000 robots within about 2 M rows (at least 20 ticks); an explicit
    /// `every` is kept whatever the swarm.
    #[test]
    fn the_default_recording_stays_within_its_rows() {
        for (steps, robots, every) in [
            (1_500, 15, 1),
            (20_000, 15, 10),
            (50_000, 100, 25),
            (20_000, 1_000, 10),
            (20_000, 1_001, 10),
            (20_000, 10_000, 100),
            (300, 10_000, 1),
            (20_000, 100_000, 1_000),
            (20_000, 10_000_000, 1_000),
        ] {
            assert_eq!(
                default_record_every(steps, robots),
                every,
                "{steps} steps, {robots} robots"
            );
        }
        let mut f = ScenarioFile::default_scenario();
        f.groups.sizes = vec![10; 1_000];
        f.steps = 20_000;
        assert_eq!(f.validate().unwrap().record_every, 100);
        f.record.every = 7;
        assert_eq!(f.validate().unwrap().record_every, 7);
        f.groups.sizes = vec![5; 3];
        f.record.every = 0;
        assert_eq!(f.validate().unwrap().record_every, 10);
    }

    /// The hashed placement keeps the definition: every pair at least `min_separation` apart
    /// (checked pair by pair), and a region too small for the swarm is an error.
    #[test]
    fn min_separation_holds_for_every_pair_of_a_dense_swarm() {
        let mut f = ScenarioFile::default_scenario();
        f.groups.sizes = vec![700, 700, 700];
        f.initial = InitialFile::Uniform {
            min: [-10.0, -10.0],
            max: [10.0, 10.0],
            min_separation: Some(0.25),
        };
        let p: Vec<Vec3> = f
            .validate()
            .unwrap()
            .initial
            .iter()
            .map(|s| s.position)
            .collect();
        let mut closest = f64::INFINITY;
        for a in 0..p.len() {
            for b in a + 1..p.len() {
                closest = closest.min((p[a] - p[b]).norm());
            }
        }
        assert!(closest >= 0.25, "closest pair {closest}");
        let mut f = ScenarioFile::default_scenario();
        f.groups.sizes = vec![5000];
        f.initial = InitialFile::Uniform {
            min: [0.0, 0.0],
            max: [1.0, 1.0],
            min_separation: Some(0.1),
        };
        let e = f.validate().unwrap_err().to_string();
        assert!(e.contains("initial.min_separation"), "{e}");
    }

    fn base() -> ScenarioFile {
        ScenarioFile::default_scenario()
    }

    fn err_text(f: &ScenarioFile) -> String {
        f.validate().unwrap_err().to_string()
    }

    #[test]
    fn default_scenario_is_valid_and_round_trips() {
        let s = base().validate().unwrap();
        assert_eq!(s.groups.len(), 15);
        let again = ScenarioFile::parse(&s.file.to_toml(), Path::new("x")).unwrap();
        assert_eq!(again, s.file);
    }

    #[test]
    fn eq_4_36_is_enforced_with_field_value_and_constraint() {
        let mut f = base();
        if let ControllerFile::Radial(r) = &mut f.controller {
            r.d = 2.6;
        }
        let e = err_text(&f);
        assert!(
            e.contains("controller.d = 2.6") && e.contains("4.36") && e.contains("2.5"),
            "{e}"
        );
    }

    #[test]
    fn bad_values_name_their_field() {
        let mut f = base();
        if let ControllerFile::Radial(r) = &mut f.controller {
            r.gamma = 0.0;
        }
        assert!(err_text(&f).contains("controller.gamma = 0"));
        let mut f = base();
        f.groups.sizes = vec![3, 0];
        assert!(err_text(&f).contains("groups.sizes[1] = 0"));
        let mut f = base();
        f.groups.sizes.clear();
        assert!(err_text(&f).contains("groups.sizes"));
        assert!(
            parse_groups("5,0,5")
                .unwrap_err()
                .to_string()
                .contains("--groups[1] = 0")
        );
        assert!(parse_groups("5,x").is_err());
        assert_eq!(parse_groups("5, 4,3").unwrap(), vec![5, 4, 3]);
    }

    #[test]
    fn disconnected_topology_is_rejected() {
        let mut f = base();
        f.groups.sizes = vec![2, 2];
        if let ControllerFile::Radial(r) = &mut f.controller {
            r.scenario = 1;
            r.reference_point = None;
        }
        assert!(err_text(&f).contains("topology = missing"));
        f.topology = Some(TopologyFile::Edges {
            edges: vec![[0, 1], [2, 3]],
        });
        let e = err_text(&f);
        assert!(e.contains("2 components") && e.contains("connected"), "{e}");
        f.topology = Some(TopologyFile::Edges {
            edges: vec![[0, 1], [1, 2], [2, 3]],
        });
        assert!(f.validate().is_ok());
    }

    #[test]
    fn malformed_toml_names_line_and_column() {
        let e = ScenarioFile::parse("seed = 1\ncomm_radius = \"five\"\n", Path::new("bad.toml"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("bad.toml") && e.contains("line 2"), "{e}");
        let e = ScenarioFile::parse("seed = 1\nbogus = 3\n", Path::new("bad.toml"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("bogus"), "{e}");
    }

    #[test]
    fn initial_positions_follow_the_seed() {
        let a = base().validate().unwrap();
        let mut f = base();
        f.seed += 1;
        let b = f.validate().unwrap();
        assert_ne!(a.initial[0].position, b.initial[0].position);
        assert_eq!(a.initial, base().validate().unwrap().initial);
    }

    #[test]
    fn bridge_and_unicycle_tables_are_checked_field_by_field() {
        let err = |extra: &str| {
            let text = format!("{}\n{extra}", base().to_toml());
            ScenarioFile::parse(&text, Path::new("x.toml"))
                .and_then(|f| f.validate())
                .unwrap_err()
                .to_string()
        };
        let n = base().validate().unwrap().groups.len();
        let e = err(&format!("[bridge]\nrobots = [1, {n}]\n"));
        assert!(e.contains(&format!("bridge.robots[1] = {n}")), "{e}");
        let e = err("[bridge]\nrobots = [2, 2]\n");
        assert!(e.contains("must not repeat"), "{e}");
        let e = err("[bridge]\nrobots = [0]\nstale_after = 0\n");
        assert!(e.contains("bridge.stale_after"), "{e}");
        let mut f = base();
        f.physics.body = BodyKind::Unicycle;
        f.physics.unicycle = Some(UnicycleFile {
            projection_distance: 0.0,
            ..UnicycleFile::default()
        });
        let e = f.validate().unwrap_err().to_string();
        assert!(
            e.contains("physics.unicycle.projection_distance = 0"),
            "{e}"
        );
        let mut f = base();
        f.physics.body = BodyKind::Unicycle;
        f.physics.max_speed = Some(0.2);
        let e = f.validate().unwrap_err().to_string();
        assert!(e.contains("physics.max_speed"), "{e}");
        let mut f = base();
        f.physics.unicycle = Some(UnicycleFile::default());
        let e = f.validate().unwrap_err().to_string();
        assert!(e.contains("physics.unicycle"), "{e}");
        let mut f = base();
        f.physics.body = BodyKind::Unicycle;
        let sc = f.validate().unwrap();
        assert_eq!(sc.unicycle.unwrap().limits.max_wheel_speed, 12.5);
    }
}
