//! The swarm as seen from above: `snapshot.png`/`.svg` and `strip.png`, and the scene drawing
//! the GIF shares. Everything is drawn to scale (one metre is as many pixels in x as in y).

use crate::data::{Frame, Run, estimated_discs, group_discs};
use crate::error::draw_err;
use crate::palette::{self, group_rgb};
use crate::{VizError, font};
use plotters::coord::Shift;
use plotters::coord::types::RangedCoordf64;
use plotters::element::DashedPathElement;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

pub(crate) type Chart<'a, DB> = ChartContext<'a, DB, Cartesian2d<RangedCoordf64, RangedCoordf64>>;

/// Pixel size of `snapshot.png` (and the SVG's view box).
pub const SNAPSHOT_SIZE: (u32, u32) = (1100, 900);
/// Pixel size of `strip.png`.
pub const STRIP_SIZE: (u32, u32) = (1600, 600);

const SNAPSHOT_TITLE_H: u32 = 44;
const SNAPSHOT_LEGEND_W: u32 = 260;
const STRIP_TITLE_H: u32 = 40;
const STRIP_LEGEND_W: u32 = 220;

pub(crate) fn rgb(c: (u8, u8, u8)) -> RGBColor {
    RGBColor(c.0, c.1, c.2)
}

/// Where the world lands in the plot of `snapshot.png`: a linear map from metres to pixels,
/// the same in x and y.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SnapshotLayout {
    /// Image size in pixels.
    pub size: (u32, u32),
    /// Plot rectangle in pixels: x0, y0 (top left), x1, y1 (bottom right, exclusive).
    pub plot: [i32; 4],
    /// World range shown: x_min, x_max, y_min, y_max (metres).
    pub world: [f64; 4],
}

impl SnapshotLayout {
    /// Pixels per metre (equal in x and y).
    pub fn scale(&self) -> f64 {
        f64::from(self.plot[2] - self.plot[0]) / (self.world[1] - self.world[0])
    }

    /// Pixels per metre along y (equals [`Self::scale`] up to rounding).
    pub fn scale_y(&self) -> f64 {
        f64::from(self.plot[3] - self.plot[1]) / (self.world[3] - self.world[2])
    }

    /// The pixel (column, row) of world point (x, y).
    pub fn to_pixel(&self, x: f64, y: f64) -> (f64, f64) {
        let [x0, y0, x1, y1] = self.plot.map(f64::from);
        let [wx0, wx1, wy0, wy1] = self.world;
        (
            x0 + (x - wx0) / (wx1 - wx0) * (x1 - x0),
            y1 - (y - wy0) / (wy1 - wy0) * (y1 - y0),
        )
    }
}

/// What to draw besides the robots.
#[derive(Clone, Copy, Debug)]
pub(crate) struct SceneOpts {
    /// Dashed virtual circles r = λ·d (from the radius column) about the circle centre.
    pub circles: bool,
    /// A line between every pair of robots within R_com (thesis Fig. 5.17, last panel).
    pub links: bool,
    /// One robot whose R_com circle and links are drawn dark.
    pub highlight: Option<u32>,
    /// The fixed underlying topology of Scenario 1 (thesis Fig. 5.17, middle panel).
    pub topology: bool,
    /// Robot marker radius, pixels.
    pub marker: u32,
    /// Label circles with λd.
    pub circle_labels: bool,
    /// Each group's abstraction disc C_φj (Sec. 3.2, eq. 3.7), outlined in its colour.
    pub discs: bool,
}

/// Most robots for which all pairwise links are drawn.
const MAX_LINK_ROBOTS: usize = 400;

fn finite(r: &crate::data::Robot) -> bool {
    r.x.is_finite() && r.y.is_finite()
}

/// World bounds [x0, x1, y0, y1] of the frames, including what the scene draws around them.
pub(crate) fn scene_bounds(run: &Run, frames: &[&Frame], opts: &SceneOpts) -> [f64; 4] {
    let mut b = [
        f64::INFINITY,
        f64::NEG_INFINITY,
        f64::INFINITY,
        f64::NEG_INFINITY,
    ];
    let mut add = |x: f64, y: f64, pad: f64| {
        if x.is_finite() && y.is_finite() {
            b[0] = b[0].min(x - pad);
            b[1] = b[1].max(x + pad);
            b[2] = b[2].min(y - pad);
            b[3] = b[3].max(y + pad);
        }
    };
    for f in frames {
        for r in f.robots.iter().filter(|r| finite(r)) {
            add(r.x as f64, r.y as f64, 0.0);
        }
        if let Some(c) = run.scenario.reference_point {
            add(c[0], c[1], 0.0);
        }
        if opts.circles
            && let Some(c) = run.circle_center(f)
        {
            let rmax = run.circle_radii(f).last().copied().unwrap_or(0.0);
            add(c[0], c[1], rmax);
        }
        if let (Some(h), Some(rc)) = (opts.highlight, run.scenario.comm_radius)
            && let Some(r) = f.robots.iter().find(|r| r.id == h && finite(r))
        {
            add(r.x as f64, r.y as f64, rc);
        }
        if opts.discs {
            for d in group_discs(&f.robots) {
                add(d.centre[0], d.centre[1], d.radius);
            }
        }
    }
    if !b[0].is_finite() {
        return [-1.0, 1.0, -1.0, 1.0];
    }
    let span = (b[1] - b[0]).max(b[3] - b[2]).max(1.0);
    let pad = 0.05 * span;
    [b[0] - pad, b[1] + pad, b[2] - pad, b[3] + pad]
}

/// Widen the smaller side of `b` so that a `pw × ph` pixel plot has equal scales.
fn equal_axes(b: [f64; 4], pw: i32, ph: i32) -> [f64; 4] {
    let (w, h) = (b[1] - b[0], b[3] - b[2]);
    let (pw, ph) = (f64::from(pw.max(1)), f64::from(ph.max(1)));
    let s = (pw / w).min(ph / h);
    let (nw, nh) = (pw / s, ph / s);
    let (cx, cy) = ((b[0] + b[1]) / 2.0, (b[2] + b[3]) / 2.0);
    [cx - nw / 2.0, cx + nw / 2.0, cy - nh / 2.0, cy + nh / 2.0]
}

/// A chart on `area` showing at least `bounds`, with equal x and y scales.
pub(crate) fn equal_chart<'a, DB: DrawingBackend>(
    area: &'a DrawingArea<DB, Shift>,
    bounds: [f64; 4],
    margin: u32,
    labels: Option<(u32, u32)>,
) -> Result<Chart<'a, DB>, DrawingAreaErrorKind<DB::ErrorType>> {
    let mut builder = ChartBuilder::on(area);
    builder.margin(margin);
    if let Some((xl, yl)) = labels {
        builder.x_label_area_size(xl).y_label_area_size(yl);
    }
    let probe = builder.build_cartesian_2d(0.0..1.0, 0.0..1.0)?;
    let (xr, yr) = probe.plotting_area().get_pixel_range();
    let w = equal_axes(bounds, xr.end - xr.start, yr.end - yr.start);
    builder.build_cartesian_2d(w[0]..w[1], w[2]..w[3])
}

fn layout_of<DB: DrawingBackend>(chart: &Chart<'_, DB>, size: (u32, u32)) -> SnapshotLayout {
    let (xr, yr) = chart.plotting_area().get_pixel_range();
    let (x, y) = (chart.x_range(), chart.y_range());
    SnapshotLayout {
        size,
        plot: [xr.start, yr.start, xr.end, yr.end],
        world: [x.start, x.end, y.start, y.end],
    }
}

pub(crate) fn mesh<DB: DrawingBackend>(
    chart: &mut Chart<'_, DB>,
    size: u32,
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    chart
        .configure_mesh()
        .bold_line_style(RGBColor(235, 235, 235))
        .light_line_style(TRANSPARENT)
        .label_style(font(size))
        .axis_desc_style(font(size))
        .x_desc("x (m)")
        .y_desc("y (m)")
        .draw()
}

fn circle_points(c: [f64; 2], r: f64) -> Vec<(f64, f64)> {
    let n = 240;
    (0..=n)
        .map(|i| {
            let a = std::f64::consts::TAU * i as f64 / n as f64;
            (c[0] + r * a.cos(), c[1] + r * a.sin())
        })
        .collect()
}

/// Draw one frame of the swarm on `chart`.
pub(crate) fn draw_scene<DB: DrawingBackend>(
    chart: &mut Chart<'_, DB>,
    run: &Run,
    frame: &Frame,
    opts: &SceneOpts,
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    let robots: Vec<_> = frame.robots.iter().filter(|r| finite(r)).collect();
    if opts.topology && !run.scenario.topology.is_empty() {
        draw_topology(chart, run, &robots)?;
    }
    let rc = run.scenario.comm_radius;
    if opts.links
        && let Some(rc) = rc
        && robots.len() <= MAX_LINK_ROBOTS
    {
        draw_links(chart, &robots, rc)?;
    }
    if opts.circles
        && let Some(c) = run.circle_center(frame)
    {
        draw_circles(chart, run, frame, opts, c)?;
    }
    if opts.discs {
        draw_discs(chart, frame)?;
    }
    if let (Some(h), Some(rc)) = (opts.highlight, rc)
        && let Some(me) = robots.iter().find(|r| r.id == h)
    {
        draw_highlight(chart, &robots, me, rc)?;
    }
    if let Some(p) = run.scenario.reference_point {
        draw_reference(chart, opts, p)?;
    }
    draw_robots(chart, run, opts, &robots)
}

/// A robot's position on the chart.
fn pos(r: &crate::data::Robot) -> (f64, f64) {
    (r.x as f64, r.y as f64)
}

/// The fixed topology's edges between the robots in the frame.
fn draw_topology<DB: DrawingBackend>(
    chart: &mut Chart<'_, DB>,
    run: &Run,
    robots: &[&crate::data::Robot],
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    let by_id: std::collections::HashMap<u32, (f64, f64)> =
        robots.iter().map(|r| (r.id, pos(r))).collect();
    chart.draw_series(run.scenario.topology.iter().filter_map(|(a, b)| {
        let (pa, pb) = (by_id.get(a)?, by_id.get(b)?);
        Some(PathElement::new(
            vec![*pa, *pb],
            rgb(palette::TOPOLOGY).stroke_width(1),
        ))
    }))?;
    Ok(())
}

/// A line between every pair of robots within `rc`.
fn draw_links<DB: DrawingBackend>(
    chart: &mut Chart<'_, DB>,
    robots: &[&crate::data::Robot],
    rc: f64,
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    let mut links = Vec::new();
    for (i, a) in robots.iter().enumerate() {
        for b in &robots[i + 1..] {
            let (dx, dy) = (a.x as f64 - b.x as f64, a.y as f64 - b.y as f64);
            if dx * dx + dy * dy <= rc * rc {
                links.push((pos(a), pos(b)));
            }
        }
    }
    chart.draw_series(
        links
            .iter()
            .map(|(a, b)| PathElement::new(vec![*a, *b], rgb(palette::LINK).stroke_width(1))),
    )?;
    Ok(())
}

/// The virtual circles about `c`, with their labels if asked for.
fn draw_circles<DB: DrawingBackend>(
    chart: &mut Chart<'_, DB>,
    run: &Run,
    frame: &Frame,
    opts: &SceneOpts,
    c: [f64; 2],
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    for r in run.circle_radii(frame) {
        chart.draw_series(std::iter::once(DashedPathElement::new(
            circle_points(c, r),
            7,
            5,
            rgb(palette::CIRCLE).stroke_width(2),
        )))?;
        if opts.circle_labels {
            let label = match run.scenario.d {
                Some(d) => match (r / d).round() as i64 {
                    1 => "d".to_string(),
                    k => format!("{k}d"),
                },
                None => format!("r = {r:.2}"),
            };
            // Just outside the circle, up and to the right.
            let a = std::f64::consts::FRAC_PI_4;
            chart.draw_series(std::iter::once(Text::new(
                label,
                (c[0] + r * a.cos(), c[1] + r * a.sin()),
                font(15)
                    .color(&rgb(palette::CIRCLE))
                    .pos(Pos::new(HPos::Left, VPos::Bottom)),
            )))?;
        }
    }
    Ok(())
}

/// Each group's disc C_φ, and under it (the Sec. 3.3 estimator) each robot's estimated disc,
/// faint and dashed.
fn draw_discs<DB: DrawingBackend>(
    chart: &mut Chart<'_, DB>,
    frame: &Frame,
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    chart.draw_series(estimated_discs(&frame.robots).iter().map(|d| {
        DashedPathElement::new(
            circle_points([d.centre[0], d.centre[1]], d.radius),
            4,
            3,
            rgb(group_rgb(d.group as usize)).mix(0.35).stroke_width(1),
        )
    }))?;
    // the projection on x–y of the ball in 3D: the same circle
    chart.draw_series(group_discs(&frame.robots).iter().map(|d| {
        PathElement::new(
            circle_points([d.centre[0], d.centre[1]], d.radius),
            rgb(group_rgb(d.group as usize)).stroke_width(2),
        )
    }))?;
    Ok(())
}

/// The highlighted robot's R_com circle and its lines to the robots within it.
fn draw_highlight<DB: DrawingBackend>(
    chart: &mut Chart<'_, DB>,
    robots: &[&crate::data::Robot],
    me: &crate::data::Robot,
    rc: f64,
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    let style = rgb(palette::HIGHLIGHT).stroke_width(2);
    chart.draw_series(std::iter::once(DashedPathElement::new(
        circle_points([me.x as f64, me.y as f64], rc),
        2,
        4,
        style,
    )))?;
    chart.draw_series(
        robots
            .iter()
            .filter(|o| {
                let (dx, dy) = (o.x as f64 - me.x as f64, o.y as f64 - me.y as f64);
                o.id != me.id && dx * dx + dy * dy <= rc * rc
            })
            .map(|o| PathElement::new(vec![pos(me), pos(o)], style)),
    )?;
    Ok(())
}

/// The reference point, a black cross.
fn draw_reference<DB: DrawingBackend>(
    chart: &mut Chart<'_, DB>,
    opts: &SceneOpts,
    p: [f64; 2],
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    let s = opts.marker as i32 + 3;
    let ink = BLACK.stroke_width(2);
    chart.draw_series(std::iter::once(
        EmptyElement::at((p[0], p[1]))
            + PathElement::new(vec![(-s, 0), (s, 0)], ink)
            + PathElement::new(vec![(0, -s), (0, s)], ink),
    ))?;
    Ok(())
}

/// The robots, with a black ring around those with a real (bridged) body.
fn draw_robots<DB: DrawingBackend>(
    chart: &mut Chart<'_, DB>,
    run: &Run,
    opts: &SceneOpts,
    robots: &[&crate::data::Robot],
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    chart.draw_series(robots.iter().map(|r| {
        Circle::new(
            pos(r),
            opts.marker,
            rgb(group_rgb(r.group as usize)).filled(),
        )
    }))?;
    // robots with a real (bridged) body: a black ring
    let bridged = run.bridged();
    chart.draw_series(
        robots
            .iter()
            .filter(|r| bridged.contains(&r.id))
            .map(|r| Circle::new(pos(r), opts.marker + 3, BLACK.stroke_width(2))),
    )?;
    Ok(())
}

/// Robot counts per group in `frame`.
fn group_counts(run: &Run, frame: &Frame) -> Vec<usize> {
    let mut n = vec![0usize; run.trajectory.group_count.max(1)];
    for r in &frame.robots {
        if let Some(c) = n.get_mut(r.group as usize) {
            *c += 1;
        }
    }
    n
}

/// The legend column: group swatches, then what the scenery means.
pub(crate) fn draw_legend<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    run: &Run,
    frame: &Frame,
    opts: &SceneOpts,
    text_px: u32,
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    let (w, h) = area.dim_in_pixel();
    let counts = group_counts(run, frame);
    let discs = if opts.discs {
        group_discs(&frame.robots)
    } else {
        Vec::new()
    };
    let scenery = legend_scenery(run, opts);
    let rows = counts.len() + 1 + scenery.iter().filter(|s| **s).count();
    let row = ((h as i32 - 24) / rows.max(1) as i32).clamp(8, text_px as i32 + 10);
    let text_px = text_px.min(row as u32 - 2).max(8);
    let grid = LegendGrid {
        x: 14,
        row,
        text_px,
    };
    let mut y = 16 + row / 2;
    y = draw_legend_groups(area, run, opts, &counts, &discs, &grid, y)?;
    y += row / 2;
    draw_legend_scenery(area, run, opts, &scenery, &grid, y)?;
    let _ = w;
    Ok(())
}

/// Where the legend's entries go: their left edge, the row height and the text size.
#[derive(Clone, Copy)]
struct LegendGrid {
    x: i32,
    row: i32,
    text_px: u32,
}

/// Which scenery entries the legend shows: circles, links, highlight, topology, reference
/// point, bridged robots, discs.
fn legend_scenery(run: &Run, opts: &SceneOpts) -> [bool; 7] {
    [
        opts.circles && run.trajectory.has_radius,
        opts.links && run.scenario.comm_radius.is_some(),
        opts.highlight.is_some() && run.scenario.comm_radius.is_some(),
        opts.topology && !run.scenario.topology.is_empty(),
        run.scenario.reference_point.is_some(),
        !run.bridged().is_empty(),
        opts.discs,
    ]
}

/// One swatch and label per group from row `y` down; returns the row after the last.
fn draw_legend_groups<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    run: &Run,
    opts: &SceneOpts,
    counts: &[usize],
    discs: &[crate::data::Disc],
    grid: &LegendGrid,
    mut y: i32,
) -> Result<i32, DrawingAreaErrorKind<DB::ErrorType>> {
    let LegendGrid { x, row, text_px } = *grid;
    let style = font(text_px);
    for (k, n) in counts.iter().enumerate() {
        area.draw(&Circle::new(
            (x + 8, y),
            (row / 3).clamp(3, 7) as u32,
            rgb(group_rgb(k)).filled(),
        ))?;
        // radial segregation: the group's target circle; abstraction: its disc's radius
        let radius = match (run.scenario.d, opts.discs) {
            (Some(_), _) => match k {
                0 => ", r = d".to_string(),
                k => format!(", r = {}d", k + 1),
            },
            (None, true) => discs
                .iter()
                .find(|d| d.group as usize == k)
                .map(|d| format!(", disc {:.2} m", d.radius))
                .unwrap_or_default(),
            (None, false) => String::new(),
        };
        area.draw(&Text::new(
            format!("group {} ({n}){radius}", k + 1),
            (x + 24, y - text_px as i32 / 2),
            style.clone(),
        ))?;
        y += row;
    }
    Ok(y)
}

/// The scenery's entries (those `scenery` switches on) from row `y` down.
fn draw_legend_scenery<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    run: &Run,
    opts: &SceneOpts,
    scenery: &[bool; 7],
    grid: &LegendGrid,
    mut y: i32,
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    let LegendGrid { x, row, text_px } = *grid;
    let style = font(text_px);
    let entry = |y: i32, label: &str| {
        Text::new(
            label.to_string(),
            (x + 40, y - text_px as i32 / 2),
            style.clone(),
        )
    };
    if scenery[0] {
        area.draw(&DashedPathElement::new(
            vec![(x, y), (x + 32, y)],
            7,
            5,
            rgb(palette::CIRCLE).stroke_width(2),
        ))?;
        area.draw(&entry(y, "virtual circles r = λd"))?;
        y += row;
    }
    if scenery[1] {
        area.draw(&PathElement::new(
            vec![(x, y), (x + 32, y)],
            rgb(palette::LINK).stroke_width(2),
        ))?;
        area.draw(&entry(y, "pairs within R_com"))?;
        y += row;
    }
    if scenery[2] {
        area.draw(&DashedPathElement::new(
            vec![(x, y), (x + 32, y)],
            2,
            4,
            rgb(palette::HIGHLIGHT).stroke_width(2),
        ))?;
        let label = format!(
            "R_com = {} m of robot {}",
            run.scenario.comm_radius.unwrap_or(0.0),
            opts.highlight.unwrap_or(0)
        );
        area.draw(&entry(y, &label))?;
        y += row;
    }
    if scenery[3] {
        area.draw(&PathElement::new(
            vec![(x, y), (x + 32, y)],
            rgb(palette::TOPOLOGY).stroke_width(1),
        ))?;
        area.draw(&entry(y, "fixed topology"))?;
        y += row;
    }
    if scenery[4] {
        let ink = BLACK.stroke_width(2);
        area.draw(&PathElement::new(vec![(x + 8, y), (x + 24, y)], ink))?;
        area.draw(&PathElement::new(
            vec![(x + 16, y - 8), (x + 16, y + 8)],
            ink,
        ))?;
        area.draw(&entry(y, "reference point o"))?;
        y += row;
    }
    if scenery[5] {
        area.draw(&Circle::new((x + 16, y), 7, BLACK.stroke_width(2)))?;
        area.draw(&entry(y, "bridged robot (real body)"))?;
        y += row;
    }
    if scenery[6] {
        area.draw(&Circle::new(
            (x + 16, y),
            (row / 2 - 1).clamp(4, 10) as u32,
            rgb(group_rgb(0)).stroke_width(2),
        ))?;
        area.draw(&entry(y, "disc C_φ, r = (Nσ)^½"))?;
    }
    Ok(())
}

/// The robot whose R_com is drawn: robot 0 when it is in the frame.
pub(crate) fn highlight_robot(frame: &Frame) -> Option<u32> {
    frame
        .robots
        .iter()
        .filter(|r| finite(r))
        .map(|r| r.id)
        .min()
}

fn snapshot_opts(run: &Run, frame: &Frame) -> SceneOpts {
    SceneOpts {
        circles: run.trajectory.has_radius,
        links: true,
        highlight: highlight_robot(frame),
        topology: false,
        marker: 7,
        circle_labels: true,
        discs: run.scenario.group_discs,
    }
}

fn status_line(run: &Run, frame: &Frame) -> String {
    let err = run.metrics.col("tick").and_then(|ticks| {
        let i = ticks.iter().rposition(|t| *t <= frame.tick as f64)?;
        run.metrics.col("segregation_error").map(|e| e[i])
    });
    match err {
        Some(e) => format!(
            "tick {}, t = {:.2} s, segregation error {e:.4}",
            frame.tick, frame.time
        ),
        None => format!("tick {}, t = {:.2} s", frame.tick, frame.time),
    }
}

/// Draw the final-tick snapshot on `root`.
fn draw_snapshot<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    run: &Run,
) -> Result<SnapshotLayout, DrawingAreaErrorKind<DB::ErrorType>> {
    root.fill(&WHITE)?;
    let frame = run.frame(run.plan.last);
    let opts = snapshot_opts(run, frame);
    let (title, rest) = root.split_vertically(SNAPSHOT_TITLE_H);
    let (w, _) = rest.dim_in_pixel();
    let (plot, legend) = rest.split_horizontally(w - SNAPSHOT_LEGEND_W);
    title.draw(&Text::new(
        format!(
            "{} — final state, {}",
            run.scenario.name,
            status_line(run, frame)
        ),
        (16, 12),
        font(20),
    ))?;
    let bounds = scene_bounds(run, &[frame], &opts);
    let mut chart = equal_chart(&plot, bounds, 12, Some((40, 56)))?;
    mesh(&mut chart, 14)?;
    draw_scene(&mut chart, run, frame, &opts)?;
    draw_legend(&legend, run, frame, &opts, 15)?;
    Ok(layout_of(&chart, root.dim_in_pixel()))
}

/// Where the world lands in `snapshot.png` of this run (for checking the picture).
pub fn snapshot_layout(run: &Run) -> Result<SnapshotLayout, VizError> {
    let (w, h) = SNAPSHOT_SIZE;
    let frame = run.frame(run.plan.last);
    let opts = snapshot_opts(run, frame);
    // Lay the chart out on a throwaway buffer exactly as `draw_snapshot` does.
    let mut buf = vec![0u8; (w * h * 3) as usize];
    let p = run.dir.join("snapshot.png");
    let root = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
    let (_, rest) = root.split_vertically(SNAPSHOT_TITLE_H);
    let (rw, _) = rest.dim_in_pixel();
    let (plot, _) = rest.split_horizontally(rw - SNAPSHOT_LEGEND_W);
    let bounds = scene_bounds(run, &[frame], &opts);
    let chart = equal_chart(&plot, bounds, 12, Some((40, 56))).map_err(draw_err(&p))?;
    Ok(layout_of(&chart, (w, h)))
}

/// Write `snapshot.png` and `snapshot.svg`.
pub(crate) fn render_snapshot(run: &Run) -> Result<Vec<std::path::PathBuf>, VizError> {
    let (w, h) = SNAPSHOT_SIZE;
    let png = run.dir.join("snapshot.png");
    let mut buf = vec![255u8; (w * h * 3) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
        draw_snapshot(&root, run).map_err(draw_err(&png))?;
        root.present().map_err(draw_err(&png))?;
    }
    crate::write_png(&png, &buf, w, h)?;
    let svg = run.dir.join("snapshot.svg");
    {
        let root = SVGBackend::new(&svg, (w, h)).into_drawing_area();
        draw_snapshot(&root, run).map_err(draw_err(&svg))?;
        root.present().map_err(draw_err(&svg))?;
    }
    Ok(vec![png, svg])
}

fn draw_strip<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    run: &Run,
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    root.fill(&WHITE)?;
    let plan = &run.plan;
    let frames = [
        ("initial", run.frame(plan.first)),
        ("middle", run.frame(plan.middle)),
        ("final", run.frame(plan.last)),
    ];
    let (title, rest) = root.split_vertically(STRIP_TITLE_H);
    let (w, _) = rest.dim_in_pixel();
    let (panels, legend) = rest.split_horizontally(w - STRIP_LEGEND_W);
    // the thesis figure the strip is laid out like: Fig. 5.1 for abstraction runs (their
    // discs), Fig. 5.17 for the radial ones
    let cf = if run.scenario.group_discs {
        " (cf. thesis Fig. 5.1)"
    } else if run.scenario.d.is_some() {
        " (cf. thesis Fig. 5.17)"
    } else {
        ""
    };
    title.draw(&Text::new(
        format!(
            "{} — initial, middle and final recorded ticks{cf}",
            run.scenario.name
        ),
        (16, 10),
        font(19),
    ))?;
    let last = frames[2].1;
    let final_opts = SceneOpts {
        circles: run.trajectory.has_radius,
        links: true,
        highlight: None,
        topology: false,
        marker: 5,
        circle_labels: false,
        discs: run.scenario.group_discs,
    };
    for (area, (label, frame)) in panels.split_evenly((1, 3)).iter().zip(frames) {
        let opts = match label {
            "initial" => SceneOpts {
                circles: false,
                links: false,
                topology: false,
                ..final_opts
            },
            // Thesis Fig. 5.17 shows the fixed topology here; without one, the circles.
            "middle" => SceneOpts {
                circles: final_opts.circles && run.scenario.topology.is_empty(),
                links: false,
                topology: true,
                ..final_opts
            },
            _ => final_opts,
        };
        let (head, body) = area.split_vertically(28);
        head.draw(&Text::new(
            format!("{label}: tick {}, t = {:.2} s", frame.tick, frame.time),
            (60, 6),
            font(16),
        ))?;
        // Each panel at its own scale (the initial spread is often far wider).
        let bounds = scene_bounds(run, &[frame], &opts);
        let mut chart = equal_chart(&body, bounds, 8, Some((34, 44)))?;
        mesh(&mut chart, 12)?;
        draw_scene(&mut chart, run, frame, &opts)?;
    }
    let legend_opts = SceneOpts {
        topology: true,
        ..final_opts
    };
    draw_legend(&legend, run, last, &legend_opts, 14)
}

/// Write `strip.png`.
pub(crate) fn render_strip(run: &Run) -> Result<std::path::PathBuf, VizError> {
    let (w, h) = STRIP_SIZE;
    let png = run.dir.join("strip.png");
    let mut buf = vec![255u8; (w * h * 3) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
        draw_strip(&root, run).map_err(draw_err(&png))?;
        root.present().map_err(draw_err(&png))?;
    }
    crate::write_png(&png, &buf, w, h)?;
    Ok(png)
}
