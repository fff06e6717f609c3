//! `animation.gif`: the run from above, at most [`MAX_GIF_FRAMES`](crate::data::MAX_GIF_FRAMES)
//! frames.
//!
//! Frames are drawn with the same scene code as the snapshot and mapped onto one fixed global
//! palette (white, greys, and each group colour blended with white at four strengths), so the
//! group colours come out exact. Each frame after the first stores only the rectangle that
//! changed, with unchanged pixels transparent, which keeps the file small.

use crate::data::{Frame, Run};
use crate::draw::{SceneOpts, draw_scene, equal_chart, rgb, scene_bounds};
use crate::error::draw_err;
use crate::palette::{self, group_rgb};
use crate::{VizError, font};
use plotters::prelude::*;
use std::borrow::Cow;
use std::collections::HashMap;
use std::path::PathBuf;

/// Pixel size of `animation.gif`.
pub const GIF_SIZE: (u32, u32) = (560, 600);
const TITLE_H: u32 = 40;
const LEGEND_H: u32 = 30;
/// Index of the transparent colour.
const CLEAR: u8 = 255;

struct Quantizer {
    palette: Vec<(u8, u8, u8)>,
    cache: HashMap<(u8, u8, u8), u8>,
    /// The last colour asked for and its index: a frame is mostly runs of one colour (the
    /// background), and hashing every pixel of 200 frames was 60 % of a 100-robot `sim`
    /// (session 13).
    last: ((u8, u8, u8), u8),
}

impl Quantizer {
    fn new(groups: usize) -> Self {
        let mut palette = vec![palette::BACKGROUND, palette::INK];
        for i in 1..16u16 {
            let v = (i * 255 / 16) as u8;
            palette.push((v, v, v));
        }
        for extra in [
            palette::CIRCLE,
            palette::LINK,
            palette::HIGHLIGHT,
            palette::TOPOLOGY,
        ] {
            palette.push(extra);
        }
        // Full group colours first (all of them that fit), then blends for edges.
        let room = CLEAR as usize - palette.len();
        let full = groups.min(room);
        palette.extend((0..full).map(group_rgb));
        'blend: for t in [0.75, 0.5, 0.25] {
            for k in 0..full {
                if palette.len() >= CLEAR as usize {
                    break 'blend;
                }
                let (r, g, b) = group_rgb(k);
                let m = |c: u8| (c as f64 * t + 255.0 * (1.0 - t)).round() as u8;
                palette.push((m(r), m(g), m(b)));
            }
        }
        let mut q = Self {
            palette,
            cache: HashMap::new(),
            last: ((0, 0, 0), 0),
        };
        q.last = (palette::BACKGROUND, q.nearest(palette::BACKGROUND));
        q
    }

    /// The palette index of colour `c`: the nearest palette colour (the first of equals).
    #[inline]
    fn index(&mut self, c: (u8, u8, u8)) -> u8 {
        if c == self.last.0 {
            return self.last.1;
        }
        self.index_slow(c)
    }

    #[cold]
    fn index_slow(&mut self, c: (u8, u8, u8)) -> u8 {
        let i = match self.cache.get(&c) {
            Some(&i) => i,
            None => {
                let i = self.nearest(c);
                self.cache.insert(c, i);
                i
            }
        };
        self.last = (c, i);
        i
    }

    fn nearest(&self, c: (u8, u8, u8)) -> u8 {
        let d = |p: &(u8, u8, u8)| {
            let (dr, dg, db) = (
                p.0 as i32 - c.0 as i32,
                p.1 as i32 - c.1 as i32,
                p.2 as i32 - c.2 as i32,
            );
            dr * dr + dg * dg + db * db
        };
        (0..self.palette.len())
            .min_by_key(|&i| d(&self.palette[i]))
            .unwrap_or(0) as u8
    }

    fn global_palette(&self) -> Vec<u8> {
        let mut p: Vec<u8> = self.palette.iter().flat_map(|c| [c.0, c.1, c.2]).collect();
        p.resize(256 * 3, 255);
        p
    }
}

/// The animation's frames and how each is drawn.
struct Scenes<'a> {
    run: &'a Run,
    frames: Vec<&'a Frame>,
    opts: SceneOpts,
    bounds: [f64; 4],
}

impl<'a> Scenes<'a> {
    fn new(run: &'a Run) -> Self {
        let frames: Vec<_> = run.plan.gif.iter().map(|&i| run.frame(i)).collect();
        let opts = SceneOpts {
            circles: run.trajectory.has_radius,
            links: false,
            highlight: None,
            topology: false,
            marker: 4,
            circle_labels: false,
            discs: run.scenario.group_discs,
        };
        let bounds = scene_bounds(run, &frames, &opts);
        Self {
            run,
            frames,
            opts,
            bounds,
        }
    }

    /// Frame `n` drawn into `rgb` (GIF_SIZE, RGB bytes); `path` names the file in an error.
    fn draw(&self, n: usize, rgb: &mut [u8], path: &std::path::Path) -> Result<(), VizError> {
        rgb.fill(255);
        let root = BitMapBackend::with_buffer(rgb, GIF_SIZE).into_drawing_area();
        draw_frame(&root, self.run, self.frames[n], &self.opts, self.bounds).map_err(draw_err(path))
    }
}

/// Write `animation.gif`.
pub(crate) fn render_gif(run: &Run) -> Result<PathBuf, VizError> {
    let path = run.dir.join("animation.gif");
    let (w, h) = GIF_SIZE;
    let scenes = Scenes::new(run);
    let frames = &scenes.frames;
    let groups = run.trajectory.group_count.max(1);
    let mut q = Quantizer::new(groups);
    let enc_err = |e: gif::EncodingError| VizError::Encode {
        path: path.clone(),
        message: e.to_string(),
    };
    let file = std::fs::File::create(&path).map_err(VizError::io(&path))?;
    let mut enc = gif::Encoder::new(
        std::io::BufWriter::new(file),
        w as u16,
        h as u16,
        &q.global_palette(),
    )
    .map_err(enc_err)?;
    enc.set_repeat(gif::Repeat::Infinite).map_err(enc_err)?;
    // About 12 s for the whole run, then a 2 s hold on the last frame.
    let delay = (1200 / frames.len().max(1)).clamp(4, 50) as u16;
    let mut rgb_buf = vec![255u8; (w * h * 3) as usize];
    // the last frame's pixels, to quantize only the rows that changed
    let mut prev_rgb = vec![0u8; rgb_buf.len()];
    let mut prev: Option<Vec<u8>> = None;
    let mut idx = vec![0u8; (w * h) as usize];
    for n in 0..frames.len() {
        scenes.draw(n, &mut rgb_buf, &path)?;
        let row = 3 * w as usize;
        let rows = rgb_buf.chunks_exact(row).zip(prev_rgb.chunks_exact(row));
        for (k, (now, before)) in rows.enumerate() {
            // a row the same as in the last frame keeps its indices (the first frame has none)
            if n > 0 && now == before {
                continue;
            }
            let out = &mut idx[k * w as usize..(k + 1) * w as usize];
            for (px, i) in now.chunks_exact(3).zip(out.iter_mut()) {
                *i = q.index((px[0], px[1], px[2]));
            }
        }
        prev_rgb.copy_from_slice(&rgb_buf);
        let delay = if n + 1 == frames.len() { 200 } else { delay };
        let gif_frame = gif_frame(prev.as_deref(), &idx, delay);
        enc.write_frame(&gif_frame).map_err(enc_err)?;
        match &mut prev {
            Some(p) => p.copy_from_slice(&idx),
            None => prev = Some(idx.clone()),
        }
    }
    enc.into_inner().map_err(enc_err)?;
    Ok(path)
}

/// One frame of the animation on `root`: the title line, the scene and the group swatches.
fn draw_frame<DB: DrawingBackend>(
    root: &DrawingArea<DB, plotters::coord::Shift>,
    run: &Run,
    frame: &Frame,
    opts: &SceneOpts,
    bounds: [f64; 4],
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    let (_, h) = GIF_SIZE;
    root.fill(&WHITE)?;
    let (title, rest) = root.split_vertically(TITLE_H);
    let (plot, legend) = rest.split_vertically(h - TITLE_H - LEGEND_H);
    title.draw(&Text::new(frame_title(run, frame), (12, 12), font(16)))?;
    let mut chart = equal_chart(&plot, bounds, 8, None)?;
    draw_scene(&mut chart, run, frame, opts)?;
    draw_swatches(&legend, run.trajectory.group_count.max(1))?;
    root.present()
}

/// The title line: scenario, tick, time, and the segregation error at that tick if logged.
fn frame_title(run: &Run, frame: &Frame) -> String {
    let err = run.metrics.col("tick").and_then(|t| {
        let i = t.iter().rposition(|v| *v <= frame.tick as f64)?;
        run.metrics.col("segregation_error").map(|e| e[i])
    });
    let mut text = format!(
        "{}  tick {}  t = {:.1} s",
        run.scenario.name, frame.tick, frame.time
    );
    if let Some(e) = err {
        text.push_str(&format!("  error {e:.3}"));
    }
    text
}

/// One row of group swatches, labelled as far as they fit.
fn draw_swatches<DB: DrawingBackend>(
    legend: &DrawingArea<DB, plotters::coord::Shift>,
    groups: usize,
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    let (w, _) = GIF_SIZE;
    let per = ((w as i32 - 20) / groups as i32).clamp(14, 70);
    for k in 0..groups {
        let x = 12 + k as i32 * per;
        if x + 12 > w as i32 {
            break;
        }
        legend.draw(&Circle::new((x + 5, 14), 5, rgb(group_rgb(k)).filled()))?;
        let label = if per >= 70 {
            format!("group {}", k + 1)
        } else {
            format!("{}", k + 1)
        };
        if per >= 30 {
            legend.draw(&Text::new(label, (x + 14, 6), font(13)))?;
        }
    }
    Ok(())
}

/// The GIF frame for `idx`: the whole picture first, then only what changed since `prev`.
fn gif_frame<'a>(prev: Option<&[u8]>, idx: &'a [u8], delay: u16) -> gif::Frame<'a> {
    let (w, h) = GIF_SIZE;
    match prev {
        None => gif::Frame {
            width: w as u16,
            height: h as u16,
            buffer: Cow::Borrowed(idx),
            delay,
            dispose: gif::DisposalMethod::Keep,
            ..gif::Frame::default()
        },
        Some(p) => delta_frame(p, idx, w as usize, h as usize, delay),
    }
}

/// The changed rectangle of `cur` against `prev`, unchanged pixels transparent.
fn delta_frame(prev: &[u8], cur: &[u8], w: usize, h: usize, delay: u16) -> gif::Frame<'static> {
    let (mut x0, mut y0, mut x1, mut y1) = (w, h, 0usize, 0usize);
    for y in 0..h {
        let row = y * w;
        for x in 0..w {
            if prev[row + x] != cur[row + x] {
                x0 = x0.min(x);
                x1 = x1.max(x + 1);
                y0 = y0.min(y);
                y1 = y1.max(y + 1);
            }
        }
    }
    if x1 == 0 {
        (x0, y0, x1, y1) = (0, 0, 1, 1);
    }
    let (fw, fh) = (x1 - x0, y1 - y0);
    let mut buf = Vec::with_capacity(fw * fh);
    for y in y0..y1 {
        for x in x0..x1 {
            let i = y * w + x;
            buf.push(if prev[i] == cur[i] { CLEAR } else { cur[i] });
        }
    }
    gif::Frame {
        left: x0 as u16,
        top: y0 as u16,
        width: fw as u16,
        height: fh as u16,
        buffer: Cow::Owned(buf),
        transparent: Some(CLEAR),
        delay,
        dispose: gif::DisposalMethod::Keep,
        ..gif::Frame::default()
    }
}

/// Frame `n` of the animation drawn again and every pixel mapped by a full scan of the
/// palette: what a viewer of `animation.gif` must see (for the tests).
#[cfg(test)]
pub(crate) fn frame_by_scan(run: &Run, n: usize) -> Vec<u8> {
    let (w, h) = GIF_SIZE;
    let q = Quantizer::new(run.trajectory.group_count.max(1));
    let mut rgb_buf = vec![255u8; (w * h * 3) as usize];
    Scenes::new(run)
        .draw(n, &mut rgb_buf, &run.dir.join("animation.gif"))
        .unwrap();
    rgb_buf
        .chunks_exact(3)
        .map(|px| q.nearest((px[0], px[1], px[2])))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The remembered last colour and the cache give the index a full scan of the palette
    /// gives, for runs of one colour and colours that change every pixel.
    #[test]
    fn quantizer_index_is_the_nearest_palette_colour() {
        let mut q = Quantizer::new(7);
        let mut state = 12345u32;
        let mut next = || {
            state = state.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
            (state >> 8) as u8
        };
        let mut c = palette::BACKGROUND;
        for k in 0..20_000 {
            if k % 3 != 0 {
                c = (next(), next(), next());
            }
            assert_eq!(q.index(c), q.nearest(c), "colour {c:?}");
        }
        assert_eq!(q.index(palette::BACKGROUND), q.nearest(palette::BACKGROUND));
    }
}
