//! The controller registry: the one place that lists the controller kinds.
//!
//! A controller kind is a [`Controller`] that also implements [`ControllerKind`]: it declares
//! its `[controller]` scenario section (a `File` type, validated into a `Spec`), how to build
//! one robot's controller from the spec, and its segregation [`Measure`] (what the engine
//! reports each tick as `segregation_error`). The registry below adds one variant to
//! [`ControllerFile`] and [`ControllerSpec`] per kind and one arm to the three `match`es in
//! this file; nothing outside this file (and the controllers and tests) matches on a kind.
//!
//! Code that needs the concrete controller type (the in-process `Sim`, the robot process)
//! passes a [`KindVisitor`] to [`ControllerSpec::visit`], which calls it back with the type.
//!
//! Adding a controller: write `src/<name>.rs` with the controller, its `File` and `Spec` and
//! the `ControllerKind` impl; add one variant to each enum below and one arm to each `match`.

use crate::Controller;
use crate::abstraction::{AbstractionController, AbstractionFile, AbstractionParams};
use crate::curve::{CurveController, CurveFile, CurveSpec};
use crate::estimator::{EstimatorController, EstimatorFile, EstimatorParams};
use crate::radial::{Radial, RadialFile, RadialParams};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use swarmseg_core::{GroupId, RobotId, Vec3};

/// A scenario value that breaks a constraint: the field, the value and the constraint, as
/// every validation error in swarmseg names them.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("{field} = {value} {constraint}")]
pub struct Invalid {
    pub field: String,
    pub value: String,
    pub constraint: String,
}

impl Invalid {
    pub fn new(
        field: impl Into<String>,
        value: impl std::fmt::Display,
        constraint: impl Into<String>,
    ) -> Self {
        Self {
            field: field.into(),
            value: value.to_string(),
            constraint: constraint.into(),
        }
    }
}

/// What validation of a `[controller]` section may look at besides the section itself.
#[derive(Clone, Copy, Debug)]
pub struct ScenarioCtx<'a> {
    /// R_com, metres.
    pub comm_radius: f64,
    /// Robots per group, lowest group first.
    pub group_sizes: &'a [u32],
    /// Integration step, seconds.
    pub dt: f64,
    /// The engine's double integrator (dt, sub-steps, speed limit).
    pub integrator: swarmseg_core::dynamics::Integrator,
}

/// What [`ControllerSpec::warnings`] may look at: the validated scenario's numbers.
#[derive(Clone, Copy, Debug)]
pub struct WarnCtx {
    pub dt: f64,
    pub robots: usize,
    /// Groups of the scenario (`[groups] sizes`, empty ones included).
    pub groups: usize,
    /// λ_max of the fixed topology's Laplacian, when the scenario has a topology.
    pub topology_lambda_max: Option<f64>,
    /// Some(g): the bodies are stepped as velocity commands with gain g (`[physics] integrator
    /// = "velocity_command"`); None: semi-implicit Euler.
    pub command_gain: Option<f64>,
}

/// What building one robot's controller may look at.
#[derive(Debug)]
pub struct BuildCtx<'a> {
    pub robot: RobotId,
    pub group: GroupId,
    pub group_sizes: &'a [u32],
    /// The robot's controller stream (seed, robot id), as in [`crate::StepCtx::rng`].
    pub rng: &'a mut ChaCha8Rng,
}

/// The segregation measure a controller kind is judged by: the per-tick headline error of a
/// run (`segregation_error` in `metrics.csv` and `summary.json`). The engine computes it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Measure {
    /// Groß et al. radial order: the fraction of cross-group pairs in the wrong radial order
    /// around `reference` (radial Scenario 2) or, without one, around the mean of the robots'
    /// virtual points (their rendezvous point). 0 = radially segregated.
    RadialOrder { reference: Option<Vec3> },
    /// Cluster segregation along curves (Alg. 4.1's goal): the fraction of cross-group pairs
    /// closer than R_com (groups still "see" each other). 0 = segregated. Also counts pairs
    /// closer than two robot radii (collisions) and, on recorded ticks, the Santos et al. hull
    /// overlap with discs of `robot_radius`.
    CrossPairsWithinRange { robot_radius: f64 },
    /// Abstraction-based segregation (Sec. 3.2): the summed pairwise intersection (area in
    /// 2D, volume in 3D) of the groups' discs/balls C_φj of (3.7), eq. (3.10) read pairwise.
    /// The pairs it counts are group pairs whose discs intersect. 0 = segregated.
    /// Also counts pairs closer than two robot radii (collisions).
    DiscIntersection { dims: u8, robot_radius: f64 },
}

impl Measure {
    /// The name written to `summary.json` as `segregation_metric`.
    pub fn name(&self) -> &'static str {
        match self {
            Measure::RadialOrder { .. } => "radial_order",
            Measure::CrossPairsWithinRange { .. } => "cross_pairs_within_range",
            Measure::DiscIntersection { .. } => "disc_intersection",
        }
    }

    /// One line for a reader: what the number is.
    pub fn description(&self) -> &'static str {
        match self {
            Measure::RadialOrder { .. } => {
                "Gross et al. radial order: fraction of cross-group pairs in the wrong radial order"
            }
            Measure::CrossPairsWithinRange { .. } => {
                "fraction of cross-group pairs within R_com (Alg. 4.1)"
            }
            Measure::DiscIntersection { .. } => {
                "summed pairwise intersection of the groups' discs/balls (eqs. 3.7, 3.10)"
            }
        }
    }

    /// The robot radius collisions are counted with, when the measure counts them.
    pub fn robot_radius(&self) -> Option<f64> {
        match self {
            Measure::CrossPairsWithinRange { robot_radius }
            | Measure::DiscIntersection { robot_radius, .. } => Some(*robot_radius),
            Measure::RadialOrder { .. } => None,
        }
    }
}

/// What the pictures draw besides the robots, decided by the controller kind.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Overlay {
    /// Nothing.
    None,
    /// The radial target circles d, 2d, 3d … around `centre` (None: around the robots'
    /// centroid, radial Scenario 1).
    Circles { d: f64, centre: Option<[f64; 2]> },
    /// Each group's abstraction disc C_φj (3.7): centre μ_j, radius √(N_j σ_j), from the
    /// recorded positions (in 3D the projected ball).
    GroupDiscs,
}

/// A controller kind: a [`Controller`] with its scenario section, its build step and its
/// segregation measure.
pub trait ControllerKind: Controller + Sized + 'static {
    /// `kind = "<NAME>"` in a scenario's `[controller]` table.
    const NAME: &'static str;
    /// The validated parameters every robot of the swarm shares.
    type Spec: Clone + Copy + std::fmt::Debug + PartialEq + Send + Sync + 'static;

    /// Robot `ctx.robot`'s controller.
    fn build(spec: &Self::Spec, ctx: BuildCtx<'_>) -> Self;
}

/// `[controller]` as written in a scenario: one variant per controller kind, chosen by `kind`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum ControllerFile {
    /// Thesis Sec. 4.3 (radial segregation, Alg. 4.2).
    Radial(RadialFile),
    /// Thesis Sec. 4.2 (cluster segregation along a curve, Alg. 4.1).
    Curve(CurveFile),
    /// Thesis Sec. 3.2 (abstraction-based segregation with null-space collision avoidance).
    Abstraction(AbstractionFile),
    /// Thesis Sec. 3.3 (segregation with fixed-time consensus estimators).
    Estimator(EstimatorFile),
}

/// A validated `[controller]`: the spec of the kind every robot runs.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum ControllerSpec {
    Radial(RadialParams),
    Curve(CurveSpec),
    Abstraction(AbstractionParams),
    Estimator(EstimatorParams),
}

/// Called back by [`ControllerSpec::visit`] with the concrete controller type.
pub trait KindVisitor {
    type Output;
    fn visit<K: ControllerKind>(self, spec: &K::Spec) -> Self::Output;
}

/// What the engine and the scenario need to know about a kind, without its type.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct KindInfo {
    pub name: &'static str,
    /// Trajectory columns the controller adds.
    pub columns: &'static [&'static str],
    pub measure: Measure,
    /// 2 or 3.
    pub dims: u8,
    /// The controller reads the `Topology` channel: the scenario must give a connected graph.
    pub needs_topology: bool,
    pub overlay: Overlay,
    /// Controller columns (of [`Self::columns`]) whose mean over the alive robots the engine
    /// writes to `metrics.csv` as `mean_<name>`.
    pub metric_columns: &'static [&'static str],
    /// Communication rounds per tick ([`crate::Controller::round`]); 0 for every kind but
    /// the estimator.
    pub rounds_per_tick: u32,
    /// The controller assumes each group's communication graph (robots within R_com) stays
    /// connected (Sec. 5.1.2.2): the engine checks it every tick and counts the ticks when it
    /// does not hold.
    pub needs_connected_groups: bool,
}

impl ControllerFile {
    /// Validate the section into its spec (errors name `controller.<field>`).
    pub fn validate(&self, ctx: &ScenarioCtx<'_>) -> Result<ControllerSpec, Invalid> {
        Ok(match self {
            ControllerFile::Radial(f) => ControllerSpec::Radial(f.validate(ctx)?),
            ControllerFile::Curve(f) => ControllerSpec::Curve(f.validate(ctx)?),
            ControllerFile::Abstraction(f) => ControllerSpec::Abstraction(f.validate(ctx)?),
            ControllerFile::Estimator(f) => ControllerSpec::Estimator(f.validate(ctx)?),
        })
    }
}

impl ControllerSpec {
    /// Call `v` back with this spec's controller type.
    pub fn visit<V: KindVisitor>(&self, v: V) -> V::Output {
        match self {
            ControllerSpec::Radial(s) => v.visit::<Radial>(s),
            ControllerSpec::Curve(s) => v.visit::<CurveController>(s),
            ControllerSpec::Abstraction(s) => v.visit::<AbstractionController>(s),
            ControllerSpec::Estimator(s) => v.visit::<EstimatorController>(s),
        }
    }

    /// Warnings about a valid scenario that is likely to misbehave (e.g. gains unstable at its
    /// step); each names the fields, the numbers and the rule. Empty for most scenarios.
    pub fn warnings(&self, ctx: &WarnCtx) -> Vec<String> {
        match self {
            ControllerSpec::Radial(p) => p.warnings(ctx),
            // the others refuse unstable gains outright at validation (docs/controllers.md)
            ControllerSpec::Curve(_) | ControllerSpec::Abstraction(_) => Vec::new(),
            ControllerSpec::Estimator(_) => Vec::new(),
        }
    }

    /// The kind's name, columns, measure and needs.
    pub fn info(&self) -> KindInfo {
        match self {
            ControllerSpec::Radial(p) => p.info(),
            ControllerSpec::Curve(s) => s.info(),
            ControllerSpec::Abstraction(s) => s.info(),
            ControllerSpec::Estimator(s) => s.info(),
        }
    }

    pub fn name(&self) -> &'static str {
        self.info().name
    }

    pub fn columns(&self) -> &'static [&'static str] {
        self.info().columns
    }

    pub fn measure(&self) -> Measure {
        self.info().measure
    }
}

/// Every registered kind's name, for messages and docs.
pub const KINDS: &[&str] = &[
    Radial::NAME,
    CurveController::NAME,
    AbstractionController::NAME,
    EstimatorController::NAME,
];

#[cfg(test)]
mod tests {
    use super::*;

    /// A do-nothing controller registered only here: it shows what a kind has to provide.
    #[derive(Debug)]
    struct Idle;

    impl Controller for Idle {
        type Msg = ();
        const COLUMNS: &'static [&'static str] = &["idle"];
        fn step(
            &mut self,
            _ctx: &mut crate::StepCtx<'_>,
            _obs: &crate::Observation<'_, ()>,
            out: &mut crate::Action<()>,
        ) {
            out.columns[0] = 1.0;
        }
    }

    impl ControllerKind for Idle {
        const NAME: &'static str = "idle";
        type Spec = ();
        fn build(_spec: &(), _ctx: BuildCtx<'_>) -> Self {
            Idle
        }
    }

    struct Name;
    impl KindVisitor for Name {
        type Output = (&'static str, &'static [&'static str]);
        fn visit<K: ControllerKind>(self, _spec: &K::Spec) -> Self::Output {
            (K::NAME, K::COLUMNS)
        }
    }

    #[test]
    fn a_visitor_sees_the_concrete_kind() {
        assert_eq!(Name.visit::<Idle>(&()), ("idle", &["idle"][..]));
        let spec = ControllerSpec::Radial(crate::radial::RadialParams {
            d: 1.0,
            gamma: 1.0,
            kp: 1.0,
            kd: 1.0,
            kbeta: 1.0,
            komega: 1.0,
            scenario: crate::radial::RadialScenario::Topology,
            predict_neighbours: true,
            memory_rule: crate::radial::MemoryRule::Listing,
        });
        assert_eq!(spec.visit(Name), (Radial::NAME, Radial::COLUMNS));
        assert_eq!(spec.info().name, "radial");
    }

    #[test]
    fn the_section_is_tagged_by_kind_and_refuses_unknown_fields() {
        let f: ControllerFile = toml::from_str(
            "kind = \"radial\"\nscenario = 2\nd = 1.0\ngamma = 1.0\nkp = 1.0\nkd = 1.0\n\
             komega = 1.0\nkbeta = 1.0\n",
        )
        .unwrap();
        assert!(matches!(f, ControllerFile::Radial(_)));
        let e = toml::from_str::<ControllerFile>("kind = \"radial\"\nbogus = 1\n").unwrap_err();
        assert!(e.to_string().contains("bogus"), "{e}");
        let e = toml::from_str::<ControllerFile>("kind = \"circle\"\n").unwrap_err();
        assert!(e.to_string().contains("circle"), "{e}");
    }
}
