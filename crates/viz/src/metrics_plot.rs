//! Line plots: `metrics.png` (and the report's inline SVG of it), and `fig-5-18.png`.

use crate::data::{Run, Table};
use crate::draw::rgb;
use crate::error::draw_err;
use crate::palette::group_rgb;
use crate::{VizError, font};
use plotters::coord::Shift;
use plotters::coord::ranged1d::{AsRangedCoord, Ranged, ValueFormatter};
use plotters::element::DashedPathElement;
use plotters::prelude::*;
use std::path::{Path, PathBuf};

/// Pixel size of `metrics.png` (and of the report's metric plot).
pub const METRICS_SIZE: (u32, u32) = (1100, 960);
/// Pixel size of `fig-5-18.png`.
pub const FIG_5_18_SIZE: (u32, u32) = (1000, 650);

/// Most points drawn per line (min/max per bucket keeps spikes visible).
const MAX_POINTS: usize = 3000;

/// Line colours of the metric plots (ColorBrewer Dark2 and black).
const SERIES: [(u8, u8, u8); 8] = [
    (0, 0, 0),
    (0xd9, 0x5f, 0x02),
    (0x75, 0x70, 0xb3),
    (0x1b, 0x9e, 0x77),
    (0xe7, 0x29, 0x8a),
    (0x66, 0xa6, 0x1e),
    (0xe6, 0xab, 0x02),
    (0xa6, 0x76, 0x1d),
];

/// Where the tick axis of the metric plot lies, for the report's cursor.
#[derive(Clone, Copy, Debug)]
pub(crate) struct MetricsLayout {
    pub size: (u32, u32),
    /// Pixel columns of the first and last tick.
    pub x_px: (i32, i32),
    /// Pixel rows spanned by the panels' plot areas (top of the first, bottom of the last).
    pub y_px: (i32, i32),
    pub ticks: (f64, f64),
}

/// Finite points of (x, y), thinned to at most `max` points by keeping each bucket's lowest
/// and highest value.
pub(crate) fn decimate(xs: &[f64], ys: &[f64], max: usize) -> Vec<(f64, f64)> {
    let pts: Vec<(f64, f64)> = xs
        .iter()
        .zip(ys)
        .filter(|(x, y)| x.is_finite() && y.is_finite())
        .map(|(x, y)| (*x, *y))
        .collect();
    if pts.len() <= max || max < 4 {
        return pts;
    }
    let bucket = pts.len().div_ceil(max / 2);
    let mut out = Vec::with_capacity(max);
    for chunk in pts.chunks(bucket) {
        let lo = chunk.iter().min_by(|a, b| a.1.total_cmp(&b.1));
        let hi = chunk.iter().max_by(|a, b| a.1.total_cmp(&b.1));
        if let (Some(&lo), Some(&hi)) = (lo, hi) {
            if lo.0 <= hi.0 {
                out.push(lo);
                out.push(hi);
            } else {
                out.push(hi);
                out.push(lo);
            }
        }
    }
    out.dedup();
    out
}

struct Series<'a> {
    label: String,
    ys: &'a [f64],
    dashed: bool,
}

struct Panel<'a> {
    title: &'a str,
    y_desc: &'a str,
    series: Vec<Series<'a>>,
    from_zero: bool,
    y_max: Option<f64>,
}

fn panels(t: &Table) -> Vec<Panel<'_>> {
    let s = |name: &str, label: &str, dashed: bool| {
        t.col(name).map(|ys| Series {
            label: label.to_string(),
            ys,
            dashed,
        })
    };
    let mut messages: Vec<Series> = [s("sent", "sent", false), s("delivered", "delivered", false)]
        .into_iter()
        .flatten()
        .collect();
    // Later columns about messages (dropped_range, dropped_loss, …, delayed, duplicated):
    // drawn dashed when they are ever non-zero.
    for c in &t.columns {
        let l = c.to_ascii_lowercase();
        let about_messages =
            l.contains("drop") || l.starts_with("lost") || l == "delayed" || l == "duplicated";
        let nonzero = t
            .col(c)
            .is_some_and(|v| v.iter().any(|x| x.is_finite() && *x != 0.0));
        if about_messages && nonzero {
            messages.extend(s(c, &c.replace('_', " "), true));
        }
    }
    vec![
        Panel {
            title: "segregation error",
            y_desc: "error",
            series: [
                s(
                    "segregation_error",
                    "segregation error (the controller's measure)",
                    false,
                ),
                s("uniformity_error", "uniformity error (Wilson et al.)", true),
            ]
            .into_iter()
            .flatten()
            .collect(),
            from_zero: true,
            y_max: None,
        },
        Panel {
            title: "minimum inter-robot distance",
            y_desc: "distance (m)",
            series: s("min_distance", "min ‖q_i − q_j‖", false)
                .into_iter()
                .collect(),
            from_zero: true,
            y_max: None,
        },
        Panel {
            title: "information fraction",
            y_desc: "fraction",
            series: s(
                "information_fraction",
                "mean fraction of robots heard from",
                false,
            )
            .into_iter()
            .collect(),
            from_zero: true,
            y_max: Some(1.0),
        },
        Panel {
            title: "messages per recorded tick",
            y_desc: "messages",
            series: messages,
            from_zero: true,
            y_max: None,
        },
    ]
}

fn y_range(series: &[Series], from_zero: bool, y_max: Option<f64>) -> (f64, f64) {
    let vals = series
        .iter()
        .flat_map(|s| s.ys.iter().copied())
        .filter(|v| v.is_finite());
    let (mut lo, mut hi) = vals.fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| {
        (lo.min(v), hi.max(v))
    });
    if !lo.is_finite() {
        (lo, hi) = (0.0, 1.0);
    }
    if from_zero {
        lo = lo.min(0.0);
    }
    if let Some(m) = y_max {
        hi = hi.max(m);
    }
    if hi - lo < 1e-12 {
        hi = lo + 1.0;
    }
    (lo, hi + 0.05 * (hi - lo))
}

fn draw_metrics<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    run: &Run,
) -> Result<MetricsLayout, DrawingAreaErrorKind<DB::ErrorType>> {
    root.fill(&WHITE)?;
    let t = &run.metrics;
    let ticks = t.col("tick").unwrap_or(&[]);
    let (mut t0, mut t1) = ticks
        .iter()
        .filter(|v| v.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| {
            (a.min(*v), b.max(*v))
        });
    if !t0.is_finite() {
        (t0, t1) = (0.0, 1.0);
    }
    if t1 <= t0 {
        t1 = t0 + 1.0;
    }
    let (title, rest) = root.split_vertically(36);
    title.draw(&Text::new(
        format!("{} — metrics per recorded tick", run.scenario.name),
        (16, 10),
        font(19),
    ))?;
    let mut layout = MetricsLayout {
        size: root.dim_in_pixel(),
        x_px: (0, 0),
        y_px: (0, 0),
        ticks: (t0, t1),
    };
    let ps = panels(t);
    let n = ps.len();
    for (k, (area, panel)) in rest.split_evenly((n, 1)).iter().zip(ps).enumerate() {
        let (lo, hi) = y_range(&panel.series, panel.from_zero, panel.y_max);
        let mut chart = ChartBuilder::on(area)
            .margin(6)
            .margin_right(24)
            .caption(panel.title, font(16))
            .x_label_area_size(34)
            .y_label_area_size(72)
            .build_cartesian_2d(t0..t1, lo..hi)?;
        chart
            .configure_mesh()
            .bold_line_style(RGBColor(230, 230, 230))
            .light_line_style(TRANSPARENT)
            .label_style(font(12))
            .axis_desc_style(font(13))
            .x_desc("tick")
            .x_label_formatter(&|v| format!("{v:.0}"))
            .y_desc(panel.y_desc)
            .x_labels(10)
            .y_labels(5)
            .draw()?;
        let (xr, yr) = chart.plotting_area().get_pixel_range();
        layout.x_px = (xr.start, xr.end);
        if k == 0 {
            layout.y_px.0 = yr.start;
        }
        layout.y_px.1 = yr.end;
        if panel.series.is_empty() {
            chart.draw_series(std::iter::once(Text::new(
                "not recorded",
                (t0 + 0.02 * (t1 - t0), lo + 0.5 * (hi - lo)),
                font(14),
            )))?;
            continue;
        }
        for (i, s) in panel.series.iter().enumerate() {
            let c = rgb(SERIES[i % SERIES.len()]);
            let pts = decimate(ticks, s.ys, MAX_POINTS);
            let style = c.stroke_width(if s.dashed { 1 } else { 2 });
            let drawn = if s.dashed {
                chart.draw_series(std::iter::once(DashedPathElement::new(pts, 6, 4, style)))?
            } else {
                chart.draw_series(LineSeries::new(pts, style))?
            };
            drawn.label(s.label.clone()).legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 22, y)], c.stroke_width(2))
            });
        }
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperRight)
            .background_style(WHITE.mix(0.85))
            .border_style(RGBColor(160, 160, 160))
            .label_font(font(13))
            .draw()?;
    }
    Ok(layout)
}

/// Write `metrics.png`.
pub(crate) fn render_metrics(run: &Run) -> Result<PathBuf, VizError> {
    let (w, h) = METRICS_SIZE;
    let png = run.dir.join("metrics.png");
    let mut buf = vec![255u8; (w * h * 3) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
        draw_metrics(&root, run).map_err(draw_err(&png))?;
        root.present().map_err(draw_err(&png))?;
    }
    crate::write_png(&png, &buf, w, h)?;
    Ok(png)
}

/// The metric plot as SVG text, and where its tick axis lies.
pub(crate) fn metrics_svg(run: &Run) -> Result<(String, MetricsLayout), VizError> {
    let mut s = String::new();
    let path = run.dir.join("report.html");
    let layout = {
        let root = SVGBackend::with_string(&mut s, METRICS_SIZE).into_drawing_area();
        let l = draw_metrics(&root, run).map_err(draw_err(&path))?;
        root.present().map_err(draw_err(&path))?;
        l
    };
    Ok((s, layout))
}

fn fig_label(col: &str) -> String {
    match col.strip_prefix('m').and_then(|k| k.parse::<u32>().ok()) {
        Some(k) => format!("M = {k} groups"),
        None if col.len() == 1 => format!("curve {}", col.to_uppercase()),
        None => col.to_string(),
    }
}

/// What differs between the series figures (Fig. 5.18: radial error per group count; Fig. 5.14:
/// hull overlap per curve).
struct SeriesFig {
    csv: &'static str,
    png: &'static str,
    caption: &'static str,
    y_desc: &'static str,
}

const FIG_5_18: SeriesFig = SeriesFig {
    csv: "fig-5-18-series.csv",
    png: "fig-5-18.png",
    caption: "Mean segregation error per iteration, Scenario 2 (cf. thesis Fig. 5.18)",
    y_desc: "mean segregation error",
};

const FIG_5_18_THESIS_SCALE: SeriesFig = SeriesFig {
    csv: "fig-5-18-series-thesis-scale.csv",
    png: "fig-5-18-thesis-scale.png",
    caption: "Mean segregation error, thesis scale (ordered pairs / N²; cf. Fig. 5.18)",
    y_desc: "mean segregation error (× (1 − 1/M))",
};

const FIG_5_14: SeriesFig = SeriesFig {
    csv: "fig-5-14-series.csv",
    png: "fig-5-14.png",
    caption: "Mean hull overlap per iteration, curves A, B, C (cf. thesis Fig. 5.14)",
    y_desc: "mean summed hull overlap (m²)",
};

fn draw_fig<DB: DrawingBackend, X>(
    root: &DrawingArea<DB, Shift>,
    table: &Table,
    x_spec: X,
    log_x: bool,
    y_hi: f64,
    fig: &SeriesFig,
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>>
where
    X: AsRangedCoord<Value = f64>,
    X::CoordDescType: Ranged<ValueType = f64> + ValueFormatter<f64>,
{
    root.fill(&WHITE)?;
    let ticks = table.col("tick").unwrap_or(&[]);
    let caption = fig.caption;
    let mut chart = ChartBuilder::on(root)
        .margin(14)
        .margin_right(28)
        .caption(caption, font(19))
        .x_label_area_size(44)
        .y_label_area_size(70)
        .build_cartesian_2d(x_spec, 0.0..y_hi)?;
    chart
        .configure_mesh()
        .bold_line_style(RGBColor(228, 228, 228))
        .light_line_style(TRANSPARENT)
        .label_style(font(13))
        .axis_desc_style(font(15))
        .x_desc(if log_x {
            "iteration (tick, log scale; tick 0 omitted)"
        } else {
            "iteration (tick)"
        })
        .x_label_formatter(&|v| format!("{v:.0}"))
        .y_desc(fig.y_desc)
        .draw()?;
    let mut k = 0;
    for (c, ys) in table.columns.iter().zip(&table.data) {
        if c == "tick" {
            continue;
        }
        let color = rgb(group_rgb(k));
        k += 1;
        let pts: Vec<(f64, f64)> = decimate(ticks, ys, MAX_POINTS)
            .into_iter()
            .filter(|(x, _)| !log_x || *x > 0.0)
            .collect();
        chart
            .draw_series(LineSeries::new(pts, color.stroke_width(2)))?
            .label(fig_label(c))
            .legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 22, y)], color.stroke_width(3))
            });
    }
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperRight)
        .background_style(WHITE.mix(0.9))
        .border_style(RGBColor(160, 160, 160))
        .label_font(font(14))
        .draw()
}

/// Write `fig-5-18.png` into `batch_dir`.
pub(crate) fn render_fig_5_18(batch_dir: &Path) -> Result<PathBuf, VizError> {
    render_series(batch_dir, &FIG_5_18)
}

/// Write `fig-5-18-thesis-scale.png` into `batch_dir`.
pub(crate) fn render_fig_5_18_thesis_scale(batch_dir: &Path) -> Result<PathBuf, VizError> {
    render_series(batch_dir, &FIG_5_18_THESIS_SCALE)
}

/// Write `fig-5-14.png` (mean hull overlap per curve) into `batch_dir`.
pub(crate) fn render_fig_5_14(batch_dir: &Path) -> Result<PathBuf, VizError> {
    render_series(batch_dir, &FIG_5_14)
}

fn render_series(batch_dir: &Path, fig: &SeriesFig) -> Result<PathBuf, VizError> {
    let csv = batch_dir.join(fig.csv);
    if !csv.is_file() {
        return Err(VizError::Missing {
            path: csv,
            dir: batch_dir.to_path_buf(),
        });
    }
    let table = Table::read(&csv, &["tick"], None)?;
    if table.columns.len() < 2 {
        return Err(VizError::Empty {
            path: csv,
            what: "no series columns besides `tick`".into(),
        });
    }
    let ticks = table.col("tick").unwrap_or(&[]);
    let max_t = ticks
        .iter()
        .copied()
        .filter(|t| t.is_finite())
        .fold(0.0, f64::max);
    let min_pos = ticks
        .iter()
        .copied()
        .filter(|t| t.is_finite() && *t > 0.0)
        .fold(f64::INFINITY, f64::min);
    // A log axis shows the fast early drop and the long tail at once; it needs two decades.
    let log_x = min_pos.is_finite() && max_t / min_pos >= 100.0;
    let y_hi = table
        .data
        .iter()
        .zip(&table.columns)
        .filter(|(_, c)| *c != "tick")
        .flat_map(|(d, _)| d.iter().copied())
        .filter(|v| v.is_finite())
        .fold(0.0, f64::max)
        .max(1e-6)
        * 1.08;
    let (w, h) = FIG_5_18_SIZE;
    let png = batch_dir.join(fig.png);
    let mut buf = vec![255u8; (w * h * 3) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
        let r = if log_x {
            draw_fig(&root, &table, (min_pos..max_t).log_scale(), true, y_hi, fig)
        } else {
            draw_fig(&root, &table, 0.0..max_t.max(1.0), false, y_hi, fig)
        };
        r.map_err(draw_err(&png))?;
        root.present().map_err(draw_err(&png))?;
    }
    crate::write_png(&png, &buf, w, h)?;
    Ok(png)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn decimate_keeps_extremes() {
        let xs: Vec<f64> = (0..10_000).map(f64::from).collect();
        let mut ys = vec![0.0; 10_000];
        ys[5_123] = 9.0;
        ys[7] = f64::NAN;
        let d = decimate(&xs, &ys, 100);
        assert!(d.len() <= 100);
        assert!(d.iter().any(|p| p.1 == 9.0));
        assert!(d.windows(2).all(|w| w[0].0 <= w[1].0));
    }
}
