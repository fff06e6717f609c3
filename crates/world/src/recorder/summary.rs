//! `summary.json`: the run's figures, written last and whole ([`write_summary`]).

use super::write_err;
use crate::WorldError;
use crate::engine::Engine;
use crate::medium::Traffic;
use serde::Serialize;
use std::path::Path;

/// Write `summary.json` whole or not at all: to a temporary file, then renamed (a full disk
/// leaves no half-written summary for a reader to trip over).
pub fn write_summary(dir: &Path, summary: &impl Serialize) -> Result<(), WorldError> {
    let p = dir.join("summary.json");
    let tmp = dir.join(".summary.json.tmp");
    let text = serde_json::to_string_pretty(summary).expect("a summary always serialises");
    let written = std::fs::write(&tmp, text + "\n").and_then(|()| std::fs::rename(&tmp, &p));
    if written.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    written.map_err(write_err(&p))
}

#[derive(Clone, Debug, Serialize)]
pub struct FailedRobot {
    pub robot: u32,
    pub tick: u64,
}

/// `summary.json`.
#[derive(Clone, Debug, Serialize)]
pub struct Summary {
    pub name: String,
    pub controller: String,
    /// The controller kind's segregation measure, which `final_error` and the
    /// `segregation_error` column of `metrics.csv` hold (`radial_order`,
    /// `cross_pairs_within_range`).
    pub segregation_metric: String,
    pub mode: String,
    /// The format of the trajectory and metrics files: `csv` (`trajectory.csv`,
    /// `metrics.csv`) or `parquet` (`trajectory.parquet`, `metrics.parquet`).
    pub record_format: String,
    pub interrupted: bool,
    /// Segregated (segregation error 0) at the last tick run.
    pub segregated: bool,
    pub first_segregated_tick: Option<u64>,
    /// The tick from which the error stayed 0 to the end.
    pub settled_tick: Option<u64>,
    /// The segregation error at the last tick run.
    pub final_error: f64,
    /// The radial measure only: the Groß error of the last tick on the scale of the thesis's
    /// Figs. 5.17–5.18 (the author's script: ordered pairs over N²), `final_error` × (1 − Σ n_g²
    /// / N²). See `swarmseg_core::metrics::RadialError::thesis_scale`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub gross_error_thesis_scale: Option<f64>,
    pub final_uniformity_error: f64,
    pub min_distance: f64,
    /// Mean over ticks of the mean fraction of the other robots a robot received from.
    pub mean_information_fraction: f64,
    /// The same mean over ticks 0 ..= `first_segregated_tick` only: the information used until
    /// the swarm first segregated (absent when it never did). docs/results.md, Fig. 5.17.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub mean_information_until_segregated: Option<f64>,
    pub robots: usize,
    pub groups: usize,
    pub group_sizes: Vec<u32>,
    pub seed: u64,
    pub steps: u64,
    pub ticks_run: u64,
    pub dt: f64,
    pub wall_seconds: f64,
    pub ticks_per_second: f64,
    pub messages: Traffic,
    /// Communication rounds per tick (the estimators, Sec. 3.3) and the messages of those
    /// rounds, counted apart from the tick's `messages`; absent for controllers without rounds.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub rounds_per_tick: Option<u32>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub round_messages: Option<Traffic>,
    pub failed_robots: Vec<FailedRobot>,
    /// Pair-ticks closer than two robot radii, and the first such tick (curve controller).
    pub collisions: u64,
    pub first_collision_tick: Option<u64>,
    /// Curve controller: Santos et al. (2014) summed pairwise hull overlap (area in 2D, volume
    /// in 3D) and the same with every robot a disc/ball of its radius, at the last recorded tick.
    pub final_hull_overlap: Option<f64>,
    pub final_disc_overlap: Option<f64>,
    /// The tick at which a state stopped being finite (the run ended there).
    pub diverged_tick: Option<u64>,
    /// Ticks with a disconnected group communication graph, for controllers that assume it
    /// connected (the estimators, Sec. 5.1.2.2); absent for the others.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub disconnected_group_ticks: Option<u64>,
    /// The controller kind's `mean_<column>` metrics at the last tick run (e.g. the Sec. 3.2
    /// controller's `mean_qp_fallbacks`: cumulative fallbacks per robot, averaged); only the
    /// finite ones.
    #[serde(skip_serializing_if = "std::collections::BTreeMap::is_empty")]
    pub final_controller_metrics: std::collections::BTreeMap<String, f64>,
    /// What [`Scenario::warnings`](crate::Scenario::warnings) said of the scenario.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub warnings: Vec<String>,
    /// `[barrier]`: what the barrier certificate did; absent when it is off.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub barrier: Option<crate::engine::BarrierCounts>,
    /// Figures specific to the driver (the per-process figures of `swarmseg run`).
    #[serde(skip_serializing_if = "serde_json::Map::is_empty")]
    pub runtime: serde_json::Map<String, serde_json::Value>,
}

impl Summary {
    pub fn from_engine<M: Clone + Send + Sync>(
        engine: &Engine<M>,
        mode: &str,
        wall_seconds: f64,
        interrupted: bool,
    ) -> Self {
        let sc = engine.scenario();
        let p = engine.progress();
        let (final_error, final_uniformity) =
            p.last.map_or((f64::NAN, f64::NAN), |(e, u)| (e.value(), u));
        Summary {
            name: sc.name.clone(),
            controller: sc.controller.name().into(),
            segregation_metric: sc.controller.measure().name().into(),
            mode: mode.into(),
            record_format: sc.file.record.format.name().into(),
            interrupted,
            segregated: p.last.is_some_and(|(e, _)| e.segregated()),
            first_segregated_tick: p.first_segregated_tick,
            settled_tick: p.settled_tick,
            final_error,
            gross_error_thesis_scale: p.last.and_then(|(e, _)| e.gross_thesis_scale()),
            final_uniformity_error: final_uniformity,
            min_distance: p.min_distance,
            mean_information_fraction: if p.ticks_run == 0 {
                0.0
            } else {
                p.information_sum / p.ticks_run as f64
            },
            mean_information_until_segregated: p.mean_information_until_segregated(),
            robots: sc.groups.len(),
            groups: sc.group_sizes.len(),
            group_sizes: sc.group_sizes.clone(),
            seed: sc.seed,
            steps: sc.steps,
            ticks_run: p.ticks_run,
            dt: sc.dt,
            wall_seconds,
            ticks_per_second: if wall_seconds > 0.0 {
                p.ticks_run as f64 / wall_seconds
            } else {
                0.0
            },
            messages: engine.traffic(),
            rounds_per_tick: (engine.rounds() > 0).then(|| engine.rounds()),
            round_messages: engine.round_traffic(),
            failed_robots: engine
                .failed()
                .iter()
                .map(|&(robot, tick)| FailedRobot { robot, tick })
                .collect(),
            collisions: p.collisions,
            first_collision_tick: p.first_collision_tick,
            final_hull_overlap: p.last_overlap.and_then(|o| o.hull),
            final_disc_overlap: p.last_overlap.map(|o| o.discs),
            diverged_tick: p.diverged_tick,
            disconnected_group_ticks: p.disconnected_group_ticks,
            final_controller_metrics: match engine.last_metrics() {
                Some(m) => sc
                    .controller
                    .info()
                    .metric_columns
                    .iter()
                    .zip(m.extra)
                    // a column undefined at the last tick (NaN: e.g. the estimator's errors
                    // without telemetry) is left out rather than written as null
                    .filter(|(_, v)| v.is_finite())
                    .map(|(c, v)| (format!("mean_{c}"), v))
                    .collect(),
                None => Default::default(),
            },
            warnings: sc.warnings(),
            barrier: p.barrier,
            runtime: serde_json::Map::new(),
        }
    }
}
