//! The live page of `swarmseg run --live` / `sim --live` / `watch`: the same drawing as
//! `report.html` (both include `scene.js`), fed by Server-Sent Events instead of embedded
//! data. [`LiveView`] turns the runtime's [`LiveFrame`]s into the JSON the page draws; the
//! HTTP side is the launcher's.

use crate::VizError;
use crate::data::{Robot, ScenarioInfo, estimated_discs, fit_circle_center, group_discs};
use crate::palette::{self, group_hex};
use crate::report::{SCENE_JS, discs_json, escape, fill, hex, q};
use serde_json::{Value, json};
use std::path::Path;
use swarmseg_world::live::{LiveFrame, TRAFFIC_NAMES};

const TEMPLATE: &str = include_str!("live.html");

/// Positions on the wire are integers in this many metres (0.1 mm).
const UNIT: f64 = 1e-4;

/// What the live page needs of a run that does not change while it runs.
#[derive(Clone, Debug)]
pub struct LiveView {
    info: ScenarioInfo,
    columns: Vec<String>,
    radius_column: Option<usize>,
    /// The estimator's `est_mu_x`, `est_mu_y`, `est_mu_z`, `est_sigma` columns.
    est_columns: Option<[usize; 4]>,
    bridged: Vec<u32>,
    robots: usize,
    groups: usize,
    lvl_unit: f64,
    title: String,
}

impl LiveView {
    /// The view of a run with scenario `scenario_toml` (its resolved `scenario.toml`, read
    /// from `path`), the controller's trajectory `columns` and the bridged robots.
    pub fn new(
        scenario_toml: &str,
        path: &Path,
        columns: &[&str],
        bridged: Vec<u32>,
        run_label: &str,
    ) -> Result<Self, VizError> {
        let info = ScenarioInfo::parse(scenario_toml, path)?;
        let robots = info.group_sizes.iter().map(|&s| s as usize).sum();
        let groups = info.group_sizes.len().max(1);
        let title = format!(
            "{} — {robots} robots, {groups} groups — {run_label}",
            info.name
        );
        Ok(Self {
            lvl_unit: info.d.unwrap_or(UNIT),
            radius_column: columns.iter().position(|c| *c == "radius"),
            est_columns: (|| {
                let at = |n: &str| columns.iter().position(|c| *c == n);
                Some([
                    at("est_mu_x")?,
                    at("est_mu_y")?,
                    at("est_mu_z")?,
                    at("est_sigma")?,
                ])
            })(),
            columns: columns.iter().map(|c| c.to_string()).collect(),
            bridged,
            robots,
            groups,
            title,
            info,
        })
    }

    /// The page (HTML with its script; it connects to `/events` of the server it came from).
    pub fn page(&self) -> String {
        fill(
            TEMPLATE,
            &[("TITLE", &escape(&self.title)), ("SCENE_JS", SCENE_JS)],
        )
    }

    /// The `meta` event: the fixed data `scene.js` draws with.
    pub fn meta(&self) -> Value {
        json!({
            "title": self.title,
            "name": self.info.name,
            "n": self.robots,
            "groups": vec![0u16; self.robots],
            "palette": (0..self.groups).map(group_hex).collect::<Vec<_>>(),
            "colors": { "circle": hex(palette::CIRCLE), "link": hex(palette::LINK) },
            "unit": UNIT,
            "lvl_unit": self.lvl_unit,
            "d": self.info.d,
            "comm": self.info.comm_radius,
            "ref": self.info.reference_point,
            "bridged": self.bridged,
            "discs": self.info.group_discs,
            "est": self.est_columns.is_some(),
            "columns": self.columns,
            "steps": self.info.steps,
            "traffic": TRAFFIC_NAMES,
        })
    }

    /// A `frame` event: frame `f` in the page's units, with its metrics.
    pub fn frame(&self, f: &LiveFrame) -> Value {
        let n = f.x.len();
        let ncols = self.columns.len();
        let radius = |i: usize| {
            self.radius_column
                .and_then(|c| f.columns.get(i * ncols + c).copied())
                .unwrap_or(f64::NAN)
        };
        let mut pos = Vec::with_capacity(2 * n);
        let mut robots = Vec::with_capacity(n);
        for i in 0..n {
            pos.push(q(UNIT, f.x[i]));
            pos.push(q(UNIT, f.y[i]));
            if f.x[i].is_finite() && f.y[i].is_finite() {
                robots.push(Robot {
                    id: i as u32,
                    group: f.groups[i],
                    x: f.x[i] as f32,
                    y: f.y[i] as f32,
                    z: f.z.get(i).copied().unwrap_or(0.0) as f32,
                    r: radius(i) as f32,
                    est: self.est_columns.and_then(|cols| {
                        let e = cols.map(|c| {
                            f.columns.get(i * ncols + c).copied().unwrap_or(f64::NAN) as f32
                        });
                        e.iter().all(|v| v.is_finite()).then_some(e)
                    }),
                });
            }
        }
        let lvl = self.radius_column.map(|_| {
            (0..n)
                .map(|i| {
                    let r = radius(i);
                    if r.is_finite() && r > 0.0 {
                        (r / self.lvl_unit).round() as i64
                    } else {
                        0
                    }
                })
                .collect::<Vec<_>>()
        });
        let center = match (self.info.reference_point, lvl.is_some()) {
            (Some(p), _) => Some(p),
            (None, true) => fit_circle_center(&robots),
            (None, false) => None,
        };
        let discs = self
            .info
            .group_discs
            .then(|| discs_json(&group_discs(&robots), UNIT));
        let est = self
            .est_columns
            .map(|_| discs_json(&estimated_discs(&robots), UNIT));
        let num = |v: f64| if v.is_finite() { json!(v) } else { Value::Null };
        let cols: Vec<Vec<Value>> = (0..n)
            .map(|i| {
                (0..ncols)
                    .map(|c| num(f.columns.get(i * ncols + c).copied().unwrap_or(f64::NAN)))
                    .collect()
            })
            .collect();
        json!({
            "tick": f.tick,
            "time": num(f.time),
            "pos": pos,
            "groups": f.groups,
            "alive": f.alive,
            "bridged": (0..n).filter(|&i| f.external.get(i) == Some(&true)).collect::<Vec<_>>(),
            "lvl": lvl,
            "center": center,
            "discs": discs,
            "est": est,
            "cols": cols,
            "inbox": f.inbox,
            "late": if f.late_per_robot.is_empty() { Value::Null } else { json!(f.late_per_robot) },
            "m": {
                "segregation_error": num(f.segregation_error),
                "information_fraction": num(f.information_fraction),
                "alive": f.alive_count,
                "traffic": f.traffic,
                "late_actions": f.late_actions,
            },
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn frame(n: usize) -> LiveFrame {
        LiveFrame {
            tick: 7,
            time: 0.14,
            x: (0..n)
                .map(|i| if i == 1 { f64::NAN } else { i as f64 })
                .collect(),
            y: vec![0.5; n],
            z: vec![0.0; n],
            groups: (0..n).map(|i| (i % 3) as u16).collect(),
            alive: vec![true; n],
            external: (0..n).map(|i| i == 3).collect(),
            columns: (0..n).map(|i| 2.4 * (1 + i % 3) as f64).collect(),
            inbox: vec![2; n],
            segregation_error: 0.25,
            information_fraction: 0.5,
            alive_count: n as u32,
            traffic: [15, 30, 1, 0, 0, 0, 0, 0],
            late_actions: None,
            late_per_robot: Vec::new(),
        }
    }

    #[test]
    fn a_frame_is_drawn_in_the_replays_units_with_its_metrics() {
        let toml = swarmseg_world::scenario::ScenarioFile::default_scenario().to_toml();
        let v = LiveView::new(
            &toml,
            Path::new("scenario.toml"),
            &["radius"],
            vec![3],
            "test",
        )
        .unwrap();
        let meta = v.meta();
        assert_eq!(meta["n"], 15);
        assert_eq!(meta["bridged"], json!([3]));
        let f = v.frame(&frame(15));
        // positions in units of 1e-4 m; a robot not shown is null
        assert_eq!(f["pos"][0], json!(0));
        assert_eq!(f["pos"][1], json!(5000));
        assert_eq!(f["pos"][2], Value::Null);
        assert_eq!(f["pos"][4], json!(20000));
        // circles: radii in units of d, about the reference point
        assert_eq!(f["lvl"][0], json!(1));
        assert_eq!(f["lvl"][2], json!(3));
        assert_eq!(f["center"], json!([0.0, 0.0]));
        assert_eq!(f["m"]["segregation_error"], json!(0.25));
        assert_eq!(f["m"]["traffic"][2], json!(1));
        assert_eq!(f["cols"][1][0], json!(4.8));
        assert_eq!(f["bridged"], json!([3]), "the engine's bridged bodies");
        assert!(
            v.page().contains("function SwarmsegScene"),
            "scene.js is inlined"
        );
        assert_eq!(meta["est"], json!(false));
        assert_eq!(f["est"], Value::Null);
    }

    #[test]
    fn an_estimator_frame_carries_each_robots_estimated_disc() {
        let text = include_str!("../../../examples/estimator-fig-5-11.toml");
        let cols = ["est_mu_x", "est_mu_y", "est_mu_z", "est_sigma"];
        let v = LiveView::new(text, Path::new("scenario.toml"), &cols, vec![], "test").unwrap();
        assert_eq!(v.meta()["est"], json!(true));
        let mut f = frame(4);
        f.x = vec![0.0; 4];
        f.groups = vec![0, 0, 1, 1];
        // robots 0, 1: μ̂ = (1, 2, 0), σ̂ = 0.5 → radius √(2·0.5) = 1 m; robot 2 has none yet
        f.columns = [
            [1.0, 2.0, 0.0, 0.5],
            [1.0, 2.0, 0.0, 0.5],
            [f64::NAN; 4],
            [3.0, 0.0, 0.0, 2.0],
        ]
        .concat();
        let j = v.frame(&f);
        let est = j["est"].as_array().expect("est");
        assert_eq!(est.len(), 3, "{est:?}");
        assert_eq!(est[0], json!([0, 10000, 20000, 10000]));
        assert_eq!(est[2], json!([1, 30000, 0, 20000]));
    }
}
