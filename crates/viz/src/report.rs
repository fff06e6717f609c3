//! `report.html`: one self-contained page (no network; all script, style and data inline).
//!
//! The trajectory is embedded as JSON: positions are integers in units of `unit`, a power of
//! ten at most 1/1000 of the scene's extent (so about 1e-3 relative precision), frames
//! decimated to [`FramePlan::html`](crate::data::FramePlan::html) (at most 2,000 frames and
//! about a million robot-positions, which keeps the file well under 20 MB).

use crate::VizError;
use crate::data::{Frame, Run, estimated_discs, group_discs, spread};
use crate::draw::{SceneOpts, scene_bounds};
use crate::metrics_plot::metrics_svg;
use crate::palette::{self, group_hex};
use serde_json::{Value, json};
use std::path::PathBuf;

const TEMPLATE: &str = include_str!("report.html");
/// The drawing of one frame, shared with the live page (`crate::live`).
pub(crate) const SCENE_JS: &str = include_str!("scene.js");

/// Metrics shown in the replay's readout, in this order (those the file has), followed by
/// any later `dropped*`, `delayed` and `duplicated` columns.
const READOUT: [&str; 7] = [
    "segregation_error",
    "uniformity_error",
    "min_distance",
    "information_fraction",
    "alive",
    "sent",
    "delivered",
];
/// Most metric rows embedded for the readout.
const MAX_METRIC_ROWS: usize = 2000;

pub(crate) fn escape(s: &str) -> String {
    let mut o = String::with_capacity(s.len());
    for c in s.chars() {
        match c {
            '&' => o.push_str("&amp;"),
            '<' => o.push_str("&lt;"),
            '>' => o.push_str("&gt;"),
            '"' => o.push_str("&quot;"),
            '\'' => o.push_str("&#39;"),
            c => o.push(c),
        }
    }
    o
}

/// Substitute `{{KEY}}` markers of the template (markers inside values are left alone).
pub(crate) fn fill(template: &str, values: &[(&str, &str)]) -> String {
    let mut out =
        String::with_capacity(template.len() + values.iter().map(|v| v.1.len()).sum::<usize>());
    let mut rest = template;
    while let Some(i) = rest.find("{{") {
        out.push_str(&rest[..i]);
        let after = &rest[i + 2..];
        match after.find("}}").and_then(|j| {
            let key = &after[..j];
            values.iter().find(|v| v.0 == key).map(|v| (j, v.1))
        }) {
            Some((j, v)) => {
                out.push_str(v);
                rest = &after[j + 2..];
            }
            None => {
                out.push_str("{{");
                rest = after;
            }
        }
    }
    out.push_str(rest);
    out
}

/// Round to 4 significant digits (NaN and infinities become null).
fn sig4(v: f64) -> Value {
    if !v.is_finite() {
        return Value::Null;
    }
    if v == v.trunc() && v.abs() < 1e15 {
        return json!(v as i64);
    }
    format!("{v:.3e}")
        .parse::<f64>()
        .map_or(Value::Null, |r| json!(r))
}

fn flatten(prefix: &str, v: &Value, out: &mut Vec<(String, String)>) {
    match v {
        Value::Object(m) => {
            for (k, v) in m {
                let key = if prefix.is_empty() {
                    k.clone()
                } else {
                    format!("{prefix}.{k}")
                };
                flatten(&key, v, out);
            }
        }
        Value::String(s) => out.push((prefix.to_string(), s.clone())),
        Value::Null => out.push((prefix.to_string(), "–".into())),
        other => out.push((prefix.to_string(), other.to_string())),
    }
}

fn summary_table(run: &Run) -> String {
    let Some(summary) = &run.summary else {
        return "<p>No <code>summary.json</code>: the run did not finish writing it.</p>".into();
    };
    let mut rows = Vec::new();
    flatten("", summary, &mut rows);
    let mut html = String::from("<table id=\"summary\">\n");
    for (k, v) in rows {
        html.push_str(&format!(
            "<tr><th>{}</th><td>{}</td></tr>\n",
            escape(&k),
            escape(&v)
        ));
    }
    html.push_str("</table>");
    html
}

fn legend(run: &Run) -> String {
    let last = run.frame(run.plan.last);
    let mut counts = vec![0usize; run.trajectory.group_count.max(1)];
    for r in &last.robots {
        if let Some(c) = counts.get_mut(r.group as usize) {
            *c += 1;
        }
    }
    // the controller draws target circles (radial segregation): label each group's radius
    let radial = run.scenario.d.is_some();
    let mut html = String::new();
    for (k, n) in counts.iter().enumerate() {
        let r = match (radial, k) {
            (false, _) => String::new(),
            (true, 0) => ", r = d".into(),
            (true, k) => format!(", r = {}d", k + 1),
        };
        html.push_str(&format!(
            "<div><span class=\"sw\" style=\"background:{}\"></span>group {} ({n} robots{r})</div>\n",
            group_hex(k),
            k + 1
        ));
    }
    if run.trajectory.has_radius {
        html.push_str("<div><span class=\"dash\"></span>virtual circles r = λd</div>\n");
    }
    if run.scenario.group_discs {
        html.push_str(
            "<div><span class=\"ring\"></span>group disc C<sub>φj</sub>: centre μ<sub>j</sub>, \
             radius √(N<sub>j</sub> σ<sub>j</sub>) (Sec. 3.2, eq. 3.7)</div>\n",
        );
    }
    if run.trajectory.has_estimates {
        html.push_str(
            "<div><span class=\"ring\" style=\"opacity:0.4\"></span>each robot's estimated disc: \
             centre μ̂, radius √(N<sub>j</sub> σ̂) (Sec. 3.3, toggle)</div>\n",
        );
    }
    if run.scenario.reference_point.is_some() {
        html.push_str("<div><span style=\"font-weight:bold;width:12px;text-align:center\">+</span>reference point o</div>\n");
    }
    html
}

/// The embedded data of the replay.
fn data(run: &Run, cursor: &crate::metrics_plot::MetricsLayout) -> Value {
    let t = &run.trajectory;
    let frames: Vec<_> = run.plan.html.iter().map(|&i| run.frame(i)).collect();
    let n = t.robot_count;
    let opts = SceneOpts {
        circles: t.has_radius,
        links: false,
        highlight: None,
        topology: false,
        marker: 0,
        circle_labels: false,
        discs: run.scenario.group_discs,
    };
    let bounds = scene_bounds(run, &frames, &opts);
    let extent = (bounds[1] - bounds[0]).max(bounds[3] - bounds[2]).max(1e-9);
    let unit = 10f64.powf((extent * 1e-3).log10().floor());
    let groups = first_groups(&frames, n);
    let lvl_unit = run.scenario.d.unwrap_or(unit);
    let FrameSeries {
        pos,
        lvl,
        centers,
        discs,
        est,
    } = frame_series(run, &frames, unit, lvl_unit);
    let (metrics, names) = metrics_data(run);
    json!({
        "name": run.scenario.name,
        "n": n,
        "groups": groups,
        "palette": (0..t.group_count.max(1)).map(group_hex).collect::<Vec<_>>(),
        "colors": {
            "circle": hex(palette::CIRCLE),
            "link": hex(palette::LINK),
        },
        "unit": unit,
        "d": run.scenario.d,
        "comm": run.scenario.comm_radius,
        "ref": run.scenario.reference_point,
        "bridged": run.bridged(),
        "bounds": bounds,
        "ticks": frames.iter().map(|f| f.tick).collect::<Vec<_>>(),
        "times": frames.iter().map(|f| micro(f.time)).collect::<Vec<_>>(),
        "pos": pos,
        "lvl": if t.has_radius { Value::Array(lvl) } else { Value::Null },
        "lvl_unit": lvl_unit,
        "center": if centers.is_empty() { Value::Null } else { Value::Array(centers) },
        "discs": if run.scenario.group_discs { Value::Array(discs) } else { Value::Null },
        "est": if t.has_estimates { Value::Array(est) } else { Value::Null },
        "metrics": metrics,
        "metric_names": names,
        "cursor": {
            "width": cursor.size.0,
            "x0": cursor.x_px.0,
            "x1": cursor.x_px.1,
            "y0": cursor.y_px.0,
            "y1": cursor.y_px.1,
            "t0": cursor.ticks.0,
            "t1": cursor.ticks.1,
        },
    })
}

/// `v` in multiples of `unit`, rounded; `null` when not finite.
pub(crate) fn q(unit: f64, v: f64) -> Value {
    if v.is_finite() {
        json!((v / unit).round() as i64)
    } else {
        Value::Null
    }
}

/// Each robot's group, as first seen in `frames`.
fn first_groups(frames: &[&Frame], n: usize) -> Vec<u16> {
    let mut groups = vec![0u16; n];
    let mut seen = vec![false; n];
    for f in frames {
        for r in &f.robots {
            let i = r.id as usize;
            if !seen[i] {
                seen[i] = true;
                groups[i] = r.group;
            }
        }
    }
    groups
}

/// The per-frame series of the replay.
struct FrameSeries {
    pos: Vec<Value>,
    lvl: Vec<Value>,
    centers: Vec<Value>,
    discs: Vec<Value>,
    est: Vec<Value>,
}

/// Positions, levels, circle centres and group discs of every frame, lengths in `unit`.
fn frame_series(run: &Run, frames: &[&Frame], unit: f64, lvl_unit: f64) -> FrameSeries {
    let t = &run.trajectory;
    let n = t.robot_count;
    let mut pos = Vec::with_capacity(frames.len());
    let mut lvl = Vec::with_capacity(frames.len());
    let mut centers = Vec::with_capacity(frames.len());
    let mut discs = Vec::with_capacity(frames.len());
    let mut est = Vec::with_capacity(frames.len());
    for f in frames {
        let mut p = vec![Value::Null; 2 * n];
        let mut l = vec![0i64; n];
        for r in &f.robots {
            let i = r.id as usize;
            p[2 * i] = q(unit, r.x as f64);
            p[2 * i + 1] = q(unit, r.y as f64);
            if r.r.is_finite() && r.r > 0.0 {
                l[i] = (r.r as f64 / lvl_unit).round() as i64;
            }
        }
        pos.push(Value::Array(p));
        if run.scenario.group_discs {
            // [group, μx, μy, √(N σ)], lengths in `unit`
            discs.push(Value::Array(discs_json(&group_discs(&f.robots), unit)));
        }
        if t.has_estimates {
            // each robot's estimated disc [group, μ̂x, μ̂y, √(N σ̂)], lengths in `unit`
            est.push(Value::Array(discs_json(&estimated_discs(&f.robots), unit)));
        }
        lvl.push(json!(l));
        if run.scenario.reference_point.is_none() && t.has_radius {
            centers.push(match run.circle_center(f) {
                Some(c) => json!([q(unit, c[0]), q(unit, c[1])]),
                None => Value::Null,
            });
        }
    }
    FrameSeries {
        pos,
        lvl,
        centers,
        discs,
        est,
    }
}

/// Discs as the pages draw them: `[group, μx, μy, radius]`, lengths in `unit`.
pub(crate) fn discs_json(discs: &[crate::data::Disc], unit: f64) -> Vec<Value> {
    discs
        .iter()
        .map(|d| {
            json!([
                d.group,
                q(unit, d.centre[0]),
                q(unit, d.centre[1]),
                q(unit, d.radius)
            ])
        })
        .collect()
}

/// The metrics' sampled columns (tick, the readout, the later drop counters) and their names.
fn metrics_data(run: &Run) -> (serde_json::Map<String, Value>, Vec<&str>) {
    let m = &run.metrics;
    let rows = spread(m.rows(), MAX_METRIC_ROWS);
    let mut metrics = serde_json::Map::new();
    let mut names = Vec::new();
    let ticks = m.col("tick").unwrap_or(&[]);
    metrics.insert(
        "tick".into(),
        Value::Array(rows.iter().map(|&i| sig_or_int(ticks[i])).collect()),
    );
    let later = m
        .columns
        .iter()
        .filter(|c| c.starts_with("dropped") || *c == "delayed" || *c == "duplicated");
    for name in READOUT.iter().copied().chain(later.map(String::as_str)) {
        if let Some(col) = m.col(name) {
            metrics.insert(
                name.into(),
                Value::Array(rows.iter().map(|&i| sig4(col[i])).collect()),
            );
            names.push(name);
        }
    }
    (metrics, names)
}

fn sig_or_int(v: f64) -> Value {
    if v.is_finite() && v == v.trunc() {
        json!(v as i64)
    } else {
        sig4(v)
    }
}

/// Times to the microsecond (a recorded time is a multiple of dt).
fn micro(t: f64) -> Value {
    if t.is_finite() {
        json!((t * 1e6).round() / 1e6)
    } else {
        Value::Null
    }
}

pub(crate) fn hex(c: (u8, u8, u8)) -> String {
    format!("#{:02x}{:02x}{:02x}", c.0, c.1, c.2)
}

/// Render `report.html` of the run.
pub(crate) fn write(run: &Run) -> Result<PathBuf, VizError> {
    let path = run.dir.join("report.html");
    let (svg, layout) = metrics_svg(run)?;
    // Drop the XML prolog, if any, to inline the SVG.
    let svg = match svg.find("<svg") {
        Some(i) => &svg[i..],
        None => &svg[..],
    };
    let data = data(run, &layout).to_string().replace('<', "\\u003c");
    let t = &run.trajectory;
    let title = format!(
        "{} — {} robots, {} groups, ticks {}–{}",
        run.scenario.name,
        t.robot_count,
        t.group_count,
        t.first().tick,
        t.last().tick
    );
    let note = format!(
        "Replay of {} of the {} recorded ticks. Drag the bar below the picture, or open this \
         file with #frame=K or #frame=last. Positions are rounded to ~1/1000 of the scene.",
        run.plan.html.len(),
        t.total_frames()
    );
    let html = fill(
        TEMPLATE,
        &[
            ("TITLE", &escape(&title)),
            ("LEGEND", &legend(run)),
            ("NOTE", &escape(&note)),
            ("METRICS_SVG", svg),
            ("SUMMARY", &summary_table(run)),
            ("SCENARIO", &escape(&run.scenario_text)),
            ("DATA", &data),
            ("SCENE_JS", SCENE_JS),
        ],
    );
    std::fs::write(&path, html).map_err(VizError::io(&path))?;
    Ok(path)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fill_leaves_markers_in_values_alone() {
        let out = fill("a {{X}} b {{Y}} {{Z}}", &[("X", "{{Y}}"), ("Y", "y")]);
        assert_eq!(out, "a {{Y}} b y {{Z}}");
    }

    #[test]
    fn sig4_rounds() {
        assert_eq!(sig4(0.123456), json!(0.1235));
        assert_eq!(sig4(15.0), json!(15));
        assert_eq!(sig4(f64::NAN), Value::Null);
    }
}
