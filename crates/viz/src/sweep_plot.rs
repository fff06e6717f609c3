//! `sweep.png`: the segregation rate of a `swarmseg sweep` directory as a heatmap over its
//! first two axes (loss × delay by default), from `sweep.csv`.
//!
//! `sweep.csv` has one row per run: the values of the sweep's axes (the columns before
//! `run`), then `run,seed,segregated,…`. A cell's rate is the fraction of its runs with
//! `segregated = true`. Axes beyond the first two are pooled: a cell holds every run with its
//! x and y values, whatever the other axes' values (the mean of the per-combination rates
//! when every combination has as many runs, as `swarmseg sweep` writes them).

use crate::data::{Lines, column, parse_field, split_exact};
use crate::draw::rgb;
use crate::error::draw_err;
use crate::palette::{self, ink_on, rate_rgb};
use crate::{VizError, font};
use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::FontTransform;
use plotters::style::text_anchor::{HPos, Pos, VPos};
use std::path::{Path, PathBuf};

/// Pixel size of `sweep.png`.
pub const SWEEP_SIZE: (u32, u32) = (1000, 700);

/// Margins of the heatmap inside `sweep.png`: title band, left (y labels), right (colour
/// bar), bottom (x labels).
const TOP: i32 = 86;
const LEFT: i32 = 140;
const RIGHT: i32 = 160;
const BOTTOM: i32 = 84;

/// Cells with no runs (a grid point missing from the file).
const NO_RUNS: (u8, u8, u8) = (0xe4, 0xe4, 0xe4);

/// Where the cells of `sweep.png` are.
///
/// Column `ix` is the `ix`-th value of the x axis (left to right), row `iy` the `iy`-th value
/// of the y axis counted from the **bottom** (values increase upwards, as on a plot axis).
/// Numeric axis values are in increasing order, others in order of first appearance.
#[derive(Clone, Debug, PartialEq)]
pub struct SweepLayout {
    /// Image size in pixels.
    pub size: (u32, u32),
    /// Heatmap rectangle in pixels: x0, y0 (top left), x1, y1 (bottom right, exclusive).
    pub grid: [i32; 4],
    /// The x axis key (`None` when the sweep has no axes) and its values as labelled.
    pub x_key: Option<String>,
    pub x_values: Vec<String>,
    /// The y axis key (`None` for a one-axis sweep: one row) and its values as labelled.
    pub y_key: Option<String>,
    pub y_values: Vec<String>,
}

impl SweepLayout {
    fn new(x_key: Option<String>, xs: Vec<String>, y_key: Option<String>, ys: Vec<String>) -> Self {
        let (w, h) = SWEEP_SIZE;
        let (x0, x1) = (LEFT, w as i32 - RIGHT);
        let (mut y0, mut y1) = (TOP, h as i32 - BOTTOM);
        if y_key.is_none() {
            // One row: not stretched to the full height, but centred in it.
            let cell_w = (x1 - x0) / xs.len().max(1) as i32;
            let row = (cell_w * 4 / 5).clamp(220, y1 - y0);
            y0 += (y1 - y0 - row) / 2;
            y1 = y0 + row;
        }
        SweepLayout {
            size: SWEEP_SIZE,
            grid: [x0, y0, x1, y1],
            x_key,
            x_values: xs,
            y_key,
            y_values: ys,
        }
    }

    pub fn columns(&self) -> usize {
        self.x_values.len().max(1)
    }

    pub fn rows(&self) -> usize {
        self.y_values.len().max(1)
    }

    /// Pixel rectangle of cell (`ix`, `iy`): x0, y0, x1, y1 (exclusive).
    pub fn cell(&self, ix: usize, iy: usize) -> [i32; 4] {
        let [x0, y0, x1, y1] = self.grid;
        let (nx, ny) = (self.columns() as i64, self.rows() as i64);
        let at = |a: i32, b: i32, k: i64, n: i64| a + ((i64::from(b - a) * k) / n) as i32;
        let top_row = ny - 1 - iy as i64;
        [
            at(x0, x1, ix as i64, nx),
            at(y0, y1, top_row, ny),
            at(x0, x1, ix as i64 + 1, nx),
            at(y0, y1, top_row + 1, ny),
        ]
    }

    /// Centre pixel of cell (`ix`, `iy`). The rate's text is set above it and the run count
    /// below it, so this pixel shows the cell's colour ([`palette::rate_rgb`]).
    pub fn cell_center(&self, ix: usize, iy: usize) -> (i32, i32) {
        let [x0, y0, x1, y1] = self.cell(ix, iy);
        ((x0 + x1) / 2, (y0 + y1) / 2)
    }
}

/// `sweep.csv`, parsed: the axes and, per run, the index of its value on each axis.
#[derive(Clone, Debug)]
pub(crate) struct SweepTable {
    /// Axis keys in header order (the columns before `run`).
    pub axes: Vec<String>,
    /// Per axis, its distinct values (as written), numeric ones in increasing order.
    pub values: Vec<Vec<String>>,
    /// Per run: the value index on each axis, and whether it ended segregated.
    pub runs: Vec<(Vec<usize>, bool)>,
}

impl SweepTable {
    pub(crate) fn read(path: &Path) -> Result<Self, VizError> {
        let mut lines = Lines::open(path)?;
        let header = lines.header()?;
        let c_run = column(&header, "run", path)?;
        let c_seg = column(&header, "segregated", path)?;
        let axes: Vec<String> = header[..c_run].to_vec();
        if let Some(i) = axes.iter().position(String::is_empty) {
            return Err(VizError::csv(
                path,
                1,
                format!("axis column {} has an empty name", i + 1),
            ));
        }
        let n = header.len();
        let mut raw: Vec<(Vec<String>, bool)> = Vec::new();
        while let Some((line_no, l)) = lines.next_line()? {
            let mut fields = Vec::with_capacity(n);
            split_exact(l, n, &mut fields, path, line_no)?;
            let _run: u64 = parse_field(&fields, c_run, "run", "a run number", path, line_no)?;
            let seg = match fields[c_seg] {
                "true" => true,
                "false" => false,
                other => {
                    return Err(VizError::csv(
                        path,
                        line_no,
                        format!("column `segregated`: `{other}` is not `true` or `false`"),
                    ));
                }
            };
            raw.push((fields[..c_run].iter().map(|s| s.to_string()).collect(), seg));
        }
        if raw.is_empty() {
            return Err(VizError::Empty {
                path: path.to_path_buf(),
                what: "a header but no runs".into(),
            });
        }
        let values: Vec<Vec<String>> = (0..axes.len())
            .map(|a| ordered_values(raw.iter().map(|(v, _)| v[a].as_str())))
            .collect();
        let runs = raw
            .into_iter()
            .map(|(v, seg)| {
                let idx = v
                    .iter()
                    .zip(&values)
                    .map(|(s, vals)| vals.iter().position(|x| x == s).unwrap_or(0))
                    .collect();
                (idx, seg)
            })
            .collect();
        Ok(SweepTable { axes, values, runs })
    }

    /// Segregated and total runs per cell of the first two axes, `[iy][ix]`; the other axes
    /// are pooled.
    pub(crate) fn counts(&self) -> Vec<Vec<(usize, usize)>> {
        let nx = self.values.first().map_or(1, Vec::len);
        let ny = self.values.get(1).map_or(1, Vec::len);
        let mut c = vec![vec![(0, 0); nx]; ny];
        for (idx, seg) in &self.runs {
            let ix = idx.first().copied().unwrap_or(0);
            let iy = idx.get(1).copied().unwrap_or(0);
            let cell = &mut c[iy][ix];
            cell.0 += usize::from(*seg);
            cell.1 += 1;
        }
        c
    }

    fn layout(&self) -> SweepLayout {
        let labels = |a: usize| -> Vec<String> {
            self.values
                .get(a)
                .map_or_else(Vec::new, |v| v.iter().map(|s| label(s)).collect())
        };
        SweepLayout::new(
            self.axes.first().cloned(),
            labels(0),
            self.axes.get(1).cloned(),
            labels(1),
        )
    }
}

/// Distinct values in increasing numeric order when all are numbers, else in order of
/// first appearance.
fn ordered_values<'a>(vals: impl Iterator<Item = &'a str>) -> Vec<String> {
    let mut out: Vec<String> = Vec::new();
    for v in vals {
        if !out.iter().any(|o| o == v) {
            out.push(v.to_string());
        }
    }
    let nums: Option<Vec<f64>> = out.iter().map(|s| s.parse::<f64>().ok()).collect();
    if let Some(nums) = nums {
        let mut pairs: Vec<(f64, String)> = nums.into_iter().zip(out).collect();
        pairs.sort_by(|a, b| a.0.total_cmp(&b.0));
        out = pairs.into_iter().map(|(_, s)| s).collect();
    }
    out
}

/// An axis value as labelled: TOML strings lose their quotes.
fn label(v: &str) -> String {
    let v = v
        .strip_prefix('"')
        .and_then(|s| s.strip_suffix('"'))
        .unwrap_or(v);
    if v.is_empty() {
        "(empty)".into()
    } else {
        v.to_string()
    }
}

/// The axis description under/beside the heatmap.
fn axis_desc(key: &str) -> String {
    match key {
        "loss" => "loss — Bernoulli message-loss probability".into(),
        "delay" => "delay — fixed extra message delay (ticks)".into(),
        k => k.to_string(),
    }
}

/// `k` of `n` as a percentage: whole percents, but never 0 % or 100 % unless exactly so.
fn percent(k: usize, n: usize) -> String {
    let p = 100.0 * k as f64 / n as f64;
    let whole = p.round();
    if (whole == 0.0 && k > 0) || (whole == 100.0 && k < n) {
        format!("{p:.1} %")
    } else {
        format!("{whole:.0} %")
    }
}

/// Text in the embedded font and colour `c`, at most `px` high and `max_w` wide (shrunk to
/// fit, not below 8 px).
fn fitted<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    text: &str,
    px: u32,
    max_w: i32,
    c: (u8, u8, u8),
) -> TextStyle<'static> {
    let mut px = px.max(8);
    loop {
        let mut style = font(px);
        style.color = rgb(c).to_backend_color();
        let w = area
            .estimate_text_size(text, &style)
            .map_or(0, |s| s.0 as i32);
        if w <= max_w || px <= 8 {
            return style;
        }
        px = (px * 9 / 10).min(px - 1).max(8);
    }
}

struct Texts {
    title: String,
    subtitle: String,
}

fn texts(t: &SweepTable, dir_name: &str, counts: &[Vec<(usize, usize)>]) -> Texts {
    let over = match t.axes.len() {
        0 => String::new(),
        1 => format!(" over {}", t.axes[0]),
        _ => format!(" over {} × {}", t.axes[0], t.axes[1]),
    };
    let others = t.axes.get(2..).unwrap_or(&[]);
    let mut title = format!("{dir_name} — segregation rate{over}");
    if !others.is_empty() {
        title.push_str(&format!(", averaged over {}", others.join(", ")));
    }
    let sizes: Vec<usize> = counts
        .iter()
        .flatten()
        .map(|c| c.1)
        .filter(|&n| n > 0)
        .collect();
    let (lo, hi) = (
        sizes.iter().copied().min().unwrap_or(0),
        sizes.iter().copied().max().unwrap_or(0),
    );
    let per_cell = if lo == hi {
        format!("{lo} run{} per cell", if lo == 1 { "" } else { "s" })
    } else {
        format!("{lo}–{hi} runs per cell")
    };
    let mut subtitle =
        format!("Fraction of runs that ended segregated (segregated = true); {per_cell}");
    if !others.is_empty() {
        let vals: Vec<String> = others
            .iter()
            .zip(&t.values[2..])
            .map(|(k, v)| {
                let v: Vec<String> = v.iter().map(|s| label(s)).collect();
                format!("{k} = {}", v.join(", "))
            })
            .collect();
        subtitle.push_str(&format!("; pooled over {}", vals.join("; ")));
    }
    subtitle.push('.');
    Texts { title, subtitle }
}

fn draw<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    layout: &SweepLayout,
    counts: &[Vec<(usize, usize)>],
    texts: &Texts,
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    root.fill(&WHITE)?;
    draw_titles(root, layout, texts)?;
    // Cells, 1 px inset so neighbours are parted by a 2 px white line.
    for iy in 0..layout.rows() {
        for ix in 0..layout.columns() {
            draw_cell(root, layout, counts, ix, iy)?;
        }
    }
    draw_x_axis(root, layout)?;
    draw_y_axis(root, layout)?;
    draw_colour_bar(root, layout, counts)
}

/// The title and the subtitle at the top.
fn draw_titles<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    layout: &SweepLayout,
    texts: &Texts,
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    let (w, _) = layout.size;
    let w = w as i32;
    let ink = palette::INK;
    let dark = (0x40, 0x40, 0x40);
    root.draw(&Text::new(
        texts.title.clone(),
        (18, 14),
        fitted(root, &texts.title, 21, w - 36, ink),
    ))?;
    root.draw(&Text::new(
        texts.subtitle.clone(),
        (18, 48),
        fitted(root, &texts.subtitle, 14, w - 36, dark),
    ))?;
    Ok(())
}

/// One cell: its rate's colour, the rate above the centre and the count below.
fn draw_cell<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    layout: &SweepLayout,
    counts: &[Vec<(usize, usize)>],
    ix: usize,
    iy: usize,
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    let dark = (0x40, 0x40, 0x40);
    let [x0, y0, x1, y1] = layout.cell(ix, iy);
    let (k, n) = counts[iy][ix];
    let bg = if n == 0 {
        NO_RUNS
    } else {
        rate_rgb(k as f64 / n as f64)
    };
    root.draw(&Rectangle::new(
        [(x0 + 1, y0 + 1), (x1 - 2, y1 - 2)],
        rgb(bg).filled(),
    ))?;
    let (cw, ch) = (x1 - x0, y1 - y0);
    let (cx, cy) = layout.cell_center(ix, iy);
    let fg = if n == 0 { dark } else { ink_on(bg) };
    // The rate above the centre, the count below, the centre pixel left clear.
    let big = (f64::from(ch) * 0.26).min(f64::from(cw) * 0.22).min(34.0) as u32;
    if big < 8 {
        return Ok(());
    }
    let small = (big * 11 / 20).max(10);
    let gap = (big as i32 / 4).max(6);
    let with_count = n > 0 && ch >= big as i32 + small as i32 + gap + 10;
    let main = if n == 0 {
        "no runs".to_string()
    } else {
        percent(k, n)
    };
    let style = fitted(root, &main, big, cw - 10, fg);
    let anchor_y = if with_count { cy - gap / 2 } else { cy - 3 };
    root.draw(&Text::new(
        main,
        (cx, anchor_y),
        style.pos(Pos::new(HPos::Center, VPos::Bottom)),
    ))?;
    if with_count {
        let s = format!("{k}/{n} runs");
        let style = fitted(root, &s, small, cw - 10, fg);
        root.draw(&Text::new(
            s,
            (cx, cy + gap / 2 + 1),
            style.pos(Pos::new(HPos::Center, VPos::Top)),
        ))?;
    }
    Ok(())
}

/// The x axis: one label under each column, then the description.
fn draw_x_axis<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    layout: &SweepLayout,
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    let [gx0, _, gx1, gy1] = layout.grid;
    let ink = palette::INK;
    for (ix, v) in layout.x_values.iter().enumerate() {
        let [x0, _, x1, _] = layout.cell(ix, 0);
        let style = fitted(root, v, 15, x1 - x0 - 6, ink);
        root.draw(&Text::new(
            v.clone(),
            ((x0 + x1) / 2, gy1 + 8),
            style.pos(Pos::new(HPos::Center, VPos::Top)),
        ))?;
    }
    let x_desc = layout
        .x_key
        .as_deref()
        .map_or_else(|| "all runs (the sweep has no axes)".to_string(), axis_desc);
    root.draw(&Text::new(
        x_desc.clone(),
        ((gx0 + gx1) / 2, gy1 + 40),
        fitted(root, &x_desc, 16, gx1 - gx0, ink).pos(Pos::new(HPos::Center, VPos::Top)),
    ))?;

    Ok(())
}

/// The y axis: one label beside each row, then the description, turned upright.
fn draw_y_axis<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    layout: &SweepLayout,
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    let [_, gy0, _, gy1] = layout.grid;
    let ink = palette::INK;
    for (iy, v) in layout.y_values.iter().enumerate() {
        let [x0, y0, _, y1] = layout.cell(0, iy);
        let style = fitted(root, v, 15, LEFT - 52, ink);
        root.draw(&Text::new(
            v.clone(),
            (x0 - 10, (y0 + y1) / 2),
            style.pos(Pos::new(HPos::Right, VPos::Center)),
        ))?;
    }
    if let Some(k) = &layout.y_key {
        let d = axis_desc(k);
        let style = fitted(root, &d, 16, gy1 - gy0, ink)
            .transform(FontTransform::Rotate270)
            .pos(Pos::new(HPos::Center, VPos::Top));
        root.draw(&Text::new(d, (18, (gy0 + gy1) / 2), style))?;
    }

    Ok(())
}

/// The colour bar: 0 % at the bottom, 100 % at the top, ticks every 25 %; "no runs" if any.
fn draw_colour_bar<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    layout: &SweepLayout,
    counts: &[Vec<(usize, usize)>],
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    let (w, _) = layout.size;
    let w = w as i32;
    let [_, gy0, gx1, gy1] = layout.grid;
    let ink = palette::INK;
    let (bx0, bx1) = (gx1 + 34, gx1 + 62);
    let (by0, by1) = (gy0 + 1, gy1 - 2);
    let span = f64::from(by1 - by0);
    for y in by0..=by1 {
        let r = f64::from(by1 - y) / span;
        root.draw(&PathElement::new(
            vec![(bx0, y), (bx1, y)],
            rgb(rate_rgb(r)).stroke_width(1),
        ))?;
    }
    root.draw(&Rectangle::new(
        [(bx0 - 1, by0 - 1), (bx1 + 1, by1 + 1)],
        rgb(ink).stroke_width(1),
    ))?;
    for q in 0..=4 {
        let y = by1 - (span * f64::from(q) / 4.0).round() as i32;
        root.draw(&PathElement::new(
            vec![(bx1 + 1, y), (bx1 + 7, y)],
            rgb(ink).stroke_width(1),
        ))?;
        root.draw(&Text::new(
            format!("{} %", q * 25),
            (bx1 + 11, y),
            font(14).pos(Pos::new(HPos::Left, VPos::Center)),
        ))?;
    }
    let bar_desc = "segregation rate";
    root.draw(&Text::new(
        bar_desc,
        (w - 22, (by0 + by1) / 2),
        font(16)
            .transform(FontTransform::Rotate90)
            .pos(Pos::new(HPos::Center, VPos::Top)),
    ))?;
    if counts.iter().flatten().any(|c| c.1 == 0) {
        root.draw(&Rectangle::new(
            [(bx0, gy1 + 14), (bx1, gy1 + 30)],
            rgb(NO_RUNS).filled(),
        ))?;
        root.draw(&Text::new(
            "no runs",
            (bx1 + 11, gy1 + 22),
            font(14).pos(Pos::new(HPos::Left, VPos::Center)),
        ))?;
    }
    Ok(())
}

/// The directory's name for the title (its last component, also for `.` and `dir/`).
fn dir_name(dir: &Path) -> String {
    std::fs::canonicalize(dir)
        .ok()
        .as_deref()
        .unwrap_or(dir)
        .file_name()
        .map_or_else(
            || dir.display().to_string(),
            |n| n.to_string_lossy().into_owned(),
        )
}

fn read(sweep_dir: &Path) -> Result<SweepTable, VizError> {
    let csv = sweep_dir.join("sweep.csv");
    if !csv.is_file() {
        return Err(VizError::Missing {
            path: csv,
            dir: sweep_dir.to_path_buf(),
        });
    }
    SweepTable::read(&csv)
}

/// Where the cells of the `sweep.png` that [`render_sweep`] writes for `sweep_dir` are.
pub(crate) fn sweep_layout(sweep_dir: &Path) -> Result<SweepLayout, VizError> {
    Ok(read(sweep_dir)?.layout())
}

/// Write `sweep.png` into `sweep_dir` from its `sweep.csv`.
pub(crate) fn render_sweep(sweep_dir: &Path) -> Result<PathBuf, VizError> {
    let table = read(sweep_dir)?;
    let layout = table.layout();
    let counts = table.counts();
    let texts = texts(&table, &dir_name(sweep_dir), &counts);
    let (w, h) = layout.size;
    let png = sweep_dir.join("sweep.png");
    let mut buf = vec![255u8; (w * h * 3) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
        draw(&root, &layout, &counts, &texts).map_err(draw_err(&png))?;
        root.present().map_err(draw_err(&png))?;
    }
    crate::write_png(&png, &buf, w, h)?;
    Ok(png)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tmp(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!(
            "swarmseg-viz-sweep-{}-{name}-{:?}",
            std::process::id(),
            std::thread::current().id()
        ));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    const TAIL: &str = "run,seed,segregated,first_segregated_tick,settled_tick,final_error,\
                        messages_dropped,messages_delivered";

    #[test]
    fn a_malformed_line_names_file_and_line() {
        let d = tmp("bad");
        let p = d.join("sweep.csv");
        let good = "0.0,0,0,1,true,506,506,0,0,249660\n0.0,0,1,2,false,,,0.4,0,1\n";
        // Line 4: `segregated` is neither true nor false.
        std::fs::write(
            &p,
            format!("loss,delay,{TAIL}\n{good}0.3,0,0,1,maybe,,,0.4,0,1\n"),
        )
        .unwrap();
        let msg = SweepTable::read(&p).unwrap_err().to_string();
        assert!(msg.contains("sweep.csv:4:"), "{msg}");
        assert!(
            msg.contains("`segregated`") && msg.contains("maybe"),
            "{msg}"
        );
        // Line 3: a field short.
        std::fs::write(
            &p,
            format!("loss,delay,{TAIL}\n0.0,0,0,1,true,506,506,0,0,1\n0.3,0,1,true,,,0,0,1\n"),
        )
        .unwrap();
        let msg = SweepTable::read(&p).unwrap_err().to_string();
        assert!(
            msg.contains("sweep.csv:3:") && msg.contains("found 9"),
            "{msg}"
        );
        // Line 2: `run` is not a number.
        std::fs::write(&p, format!("loss,{TAIL}\n0.0,x,1,true,1,1,0,0,1\n")).unwrap();
        let msg = crate::render_sweep(&d).unwrap_err().to_string();
        assert!(
            msg.contains("sweep.csv:2:") && msg.contains("`run`"),
            "{msg}"
        );
        // Line 1: no `segregated` column.
        std::fs::write(&p, "loss,run,seed\n0.0,0,1\n").unwrap();
        let msg = SweepTable::read(&p).unwrap_err().to_string();
        assert!(
            msg.contains("sweep.csv:1:") && msg.contains("`segregated`"),
            "{msg}"
        );
        // No rows, and no file.
        std::fs::write(&p, format!("loss,{TAIL}\n")).unwrap();
        let msg = SweepTable::read(&p).unwrap_err().to_string();
        assert!(
            msg.contains("sweep.csv") && msg.contains("no runs"),
            "{msg}"
        );
        std::fs::remove_file(&p).unwrap();
        let msg = crate::render_sweep(&d).unwrap_err().to_string();
        assert!(
            msg.contains("sweep.csv: missing") && msg.contains("swarmseg sweep"),
            "{msg}"
        );
        assert!(!d.join("sweep.png").exists());
        std::fs::remove_dir_all(&d).unwrap();
    }

    #[test]
    fn rates_pool_extra_axes_and_sort_numbers() {
        let d = tmp("pool");
        let p = d.join("sweep.csv");
        let mut s = format!("loss,delay,faults.duplicate,{TAIL}\n");
        // loss written out of order; faults.duplicate pooled.
        for (loss, delay, dup, seg) in [
            ("0.5", "10", "0.0", true),
            ("0.5", "10", "0.1", false),
            ("0.0", "10", "0.0", true),
            ("0.0", "10", "0.1", true),
            ("0.5", "2", "0.0", false),
            ("0.5", "2", "0.1", false),
            ("0.0", "2", "0.0", true),
            ("0.0", "2", "0.1", false),
        ] {
            s.push_str(&format!("{loss},{delay},{dup},0,1,{seg},,,0,0,0\n"));
        }
        std::fs::write(&p, s).unwrap();
        let t = SweepTable::read(&p).unwrap();
        assert_eq!(t.axes, ["loss", "delay", "faults.duplicate"]);
        assert_eq!(t.values[0], ["0.0", "0.5"]);
        assert_eq!(t.values[1], ["2", "10"], "numeric, not lexical, order");
        let c = t.counts();
        assert_eq!(c, vec![vec![(1, 2), (0, 2)], vec![(2, 2), (1, 2)]]);
        let tx = texts(&t, "sw", &c);
        assert!(
            tx.title.contains("loss × delay")
                && tx.title.contains("averaged over faults.duplicate"),
            "{}",
            tx.title
        );
        assert!(tx.subtitle.contains("2 runs per cell"), "{}", tx.subtitle);
        crate::render_sweep(&d).unwrap();
        std::fs::remove_dir_all(&d).unwrap();
    }

    #[test]
    fn one_axis_is_one_row_and_strings_keep_their_order() {
        let d = tmp("one");
        let p = d.join("sweep.csv");
        std::fs::write(
            &p,
            format!(
                "controller.kind,{TAIL}\n\"radial\",0,1,true,,,0,0,0\n\"other\",0,1,false,,,0,0,0\n"
            ),
        )
        .unwrap();
        let l = sweep_layout(&d).unwrap();
        assert_eq!((l.columns(), l.rows()), (2, 1));
        assert_eq!(l.x_values, ["radial", "other"]);
        assert_eq!(l.y_key, None);
        assert_eq!(l.cell(0, 0)[1], l.grid[1]);
        assert_eq!(l.cell(1, 0)[2], l.grid[2]);
        crate::render_sweep(&d).unwrap();
        std::fs::remove_dir_all(&d).unwrap();
    }

    #[test]
    fn percents_are_never_rounded_to_all_or_nothing() {
        assert_eq!(percent(3, 3), "100 %");
        assert_eq!(percent(0, 3), "0 %");
        assert_eq!(percent(1, 3), "33 %");
        assert_eq!(percent(199, 200), "99.5 %");
        assert_eq!(percent(1, 300), "0.3 %");
    }
}
