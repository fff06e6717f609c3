//! `fig-5-1-overlap.png`: the mean disc/ball intersection (3.10) per iteration of
//! `swarmseg batch fig-5-1`, one line per size; 2D sizes (area, m²) on the left, 3D sizes
//! (volume, m³) on the right.

use crate::data::Table;
use crate::draw::rgb;
use crate::error::draw_err;
use crate::metrics_plot::decimate;
use crate::palette::group_rgb;
use crate::{VizError, font};
use plotters::coord::Shift;
use plotters::prelude::*;
use std::path::{Path, PathBuf};

/// Pixel size of `fig-5-1-overlap.png`.
pub const FIG_5_1_SIZE: (u32, u32) = (1300, 600);

/// Most points drawn per line.
const MAX_POINTS: usize = 3000;

fn panel<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    table: &Table,
    prefix: &str,
    caption: &str,
    y_desc: &str,
    colour0: usize,
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    let ticks = table.col("tick").unwrap_or(&[]);
    let max_t = ticks
        .iter()
        .copied()
        .filter(|t| t.is_finite())
        .fold(0.0, f64::max)
        .max(1.0);
    let cols: Vec<(&String, &Vec<f64>)> = table
        .columns
        .iter()
        .zip(&table.data)
        .filter(|(c, _)| c.starts_with(prefix))
        .collect();
    let y_hi = cols
        .iter()
        .flat_map(|(_, d)| d.iter().copied())
        .filter(|v| v.is_finite())
        .fold(0.0, f64::max)
        .max(1e-6)
        * 1.08;
    let mut chart = ChartBuilder::on(area)
        .margin(14)
        .margin_right(24)
        .caption(caption, font(18))
        .x_label_area_size(44)
        .y_label_area_size(70)
        .build_cartesian_2d(0.0..max_t, 0.0..y_hi)?;
    chart
        .configure_mesh()
        .bold_line_style(RGBColor(228, 228, 228))
        .light_line_style(TRANSPARENT)
        .label_style(font(13))
        .axis_desc_style(font(15))
        .x_desc("iteration (tick)")
        .x_label_formatter(&|v| format!("{v:.0}"))
        .y_desc(y_desc)
        .draw()?;
    for (k, (c, ys)) in cols.into_iter().enumerate() {
        let color = rgb(group_rgb(colour0 + k));
        let label = c.trim_start_matches(prefix).replace('x', " × ");
        chart
            .draw_series(LineSeries::new(
                decimate(ticks, ys, MAX_POINTS),
                color.stroke_width(2),
            ))?
            .label(format!("{label} robots"))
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

/// Write `fig-5-1-overlap.png` into `batch_dir` from its `fig-5-1-series.csv`.
pub(crate) fn render_fig_5_1(batch_dir: &Path) -> Result<PathBuf, VizError> {
    let csv = batch_dir.join("fig-5-1-series.csv");
    if !csv.is_file() {
        return Err(VizError::Missing {
            path: csv,
            dir: batch_dir.to_path_buf(),
        });
    }
    let table = Table::read(&csv, &["tick"], None)?;
    let (w, h) = FIG_5_1_SIZE;
    let png = batch_dir.join("fig-5-1-overlap.png");
    let mut buf = vec![255u8; (w * h * 3) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
        root.fill(&WHITE).map_err(draw_err(&png))?;
        let (l, r) = root.split_horizontally(w / 2);
        panel(
            &l,
            &table,
            "2d-",
            "Mean disc intersection (3.10), 2D (cf. thesis Fig. 5.1)",
            "mean summed disc intersection (m²)",
            0,
        )
        .map_err(draw_err(&png))?;
        panel(
            &r,
            &table,
            "3d-",
            "Mean ball intersection (3.10), 3D (cf. thesis Fig. 5.2)",
            "mean summed ball intersection (m³)",
            3,
        )
        .map_err(draw_err(&png))?;
        root.present().map_err(draw_err(&png))?;
    }
    crate::write_png(&png, &buf, w, h)?;
    Ok(png)
}
