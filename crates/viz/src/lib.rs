//! # swarmseg-viz
//!
//! Pictures of a run directory (`swarmseg sim` / `swarmseg run`) and of the Fig. 5.18 batch.
//! See `docs/visualization.md` for what each picture shows.
//!
//! - [`render_run`]: `snapshot.png` + `snapshot.svg` (final tick, to scale, legend, virtual
//!   circles, R_com links, as in thesis Fig. 5.17), `strip.png` (initial → middle → final),
//!   `metrics.png` (error, min distance, information, messages vs tick), `animation.gif`, and
//!   `report.html` (one self-contained page with a canvas replay).
//! - [`write_report`]: `report.html` only.
//! - [`render_fig_5_18`]: `fig-5-18.png` from `swarmseg batch fig-5-18` output.
//! - [`render_sweep`]: `sweep.png`, a heatmap of the segregation rate over loss × delay (or
//!   the first two axes) from `swarmseg sweep` output.
//!
//! Drawing uses plotters' pure-Rust bitmap and SVG backends; text is set in an embedded
//! subset of DejaVu Sans (`assets/`, Bitstream Vera licence), so nothing depends on the
//! fonts or libraries of the machine.

mod anim;
pub mod data;
mod draw;
mod error;
mod fig_5_1;
pub mod live;
mod metrics_plot;
pub mod palette;
mod report;
mod sweep_plot;

pub use anim::GIF_SIZE;
pub use data::Run;
pub use draw::{SNAPSHOT_SIZE, STRIP_SIZE, SnapshotLayout};
pub use error::VizError;
pub use fig_5_1::FIG_5_1_SIZE;
pub use metrics_plot::{FIG_5_18_SIZE, METRICS_SIZE};
pub use sweep_plot::{SWEEP_SIZE, SweepLayout};

use plotters::style::{FontStyle, IntoFont, RGBColor, TextStyle};
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

/// DejaVu Sans, cut down to Latin-1, Greek, and a few symbols (see `assets/README.md`).
static FONT: &[u8] = include_bytes!("../assets/DejaVuSans-subset.ttf");

fn ensure_font() -> Result<(), VizError> {
    static OK: OnceLock<bool> = OnceLock::new();
    let ok = *OK.get_or_init(|| {
        plotters::style::register_font("sans-serif", FontStyle::Normal, FONT).is_ok()
    });
    if ok { Ok(()) } else { Err(VizError::Font) }
}

/// Black text of `px` pixels in the embedded font.
pub(crate) fn font(px: u32) -> TextStyle<'static> {
    TextStyle::from(("sans-serif", f64::from(px)).into_font()).color(&RGBColor(0, 0, 0))
}

/// Encode an RGB8 buffer as PNG.
pub(crate) fn write_png(path: &Path, rgb: &[u8], w: u32, h: u32) -> Result<(), VizError> {
    let enc_err = |e: png::EncodingError| VizError::Encode {
        path: path.to_path_buf(),
        message: e.to_string(),
    };
    let file = std::fs::File::create(path).map_err(VizError::io(path))?;
    let mut enc = png::Encoder::new(std::io::BufWriter::new(file), w, h);
    enc.set_color(png::ColorType::Rgb);
    enc.set_depth(png::BitDepth::Eight);
    let mut writer = enc.write_header().map_err(enc_err)?;
    writer.write_image_data(rgb).map_err(enc_err)?;
    writer.finish().map_err(enc_err)
}

/// Render every picture of the run in `dir` into `dir`: `snapshot.png`, `snapshot.svg`,
/// `strip.png`, `metrics.png`, `animation.gif` and `report.html`. Returns the files written.
pub fn render_run(dir: &Path) -> Result<Vec<PathBuf>, VizError> {
    ensure_font()?;
    let run = Run::load(dir)?;
    let mut out = draw::render_snapshot(&run)?;
    out.push(draw::render_strip(&run)?);
    out.push(metrics_plot::render_metrics(&run)?);
    out.push(anim::render_gif(&run)?);
    out.push(report::write(&run)?);
    Ok(out)
}

/// Write only `report.html` of the run in `dir`.
pub fn write_report(dir: &Path) -> Result<PathBuf, VizError> {
    ensure_font()?;
    let run = Run::load(dir)?;
    report::write(&run)
}

/// Write `fig-5-18.png` into `batch_dir` from its `fig-5-18-series.csv`: the mean segregation
/// error per iteration for each group count, like thesis Fig. 5.18.
pub fn render_fig_5_18(batch_dir: &Path) -> Result<PathBuf, VizError> {
    ensure_font()?;
    metrics_plot::render_fig_5_18(batch_dir)
}

/// Write `fig-5-18-thesis-scale.png` into `batch_dir` from its
/// `fig-5-18-series-thesis-scale.csv`: Fig. 5.18 with the Groß error on the scale of the
/// author's script (ordered pairs over N², i.e. ours × (1 − 1/M) for M equal groups), to lay
/// beside the thesis's figure.
pub fn render_fig_5_18_thesis_scale(batch_dir: &Path) -> Result<PathBuf, VizError> {
    ensure_font()?;
    metrics_plot::render_fig_5_18_thesis_scale(batch_dir)
}

/// Write `fig-5-14.png` into `batch_dir` from its `fig-5-14-series.csv`: the mean summed hull
/// overlap per iteration for curves A, B, C, like thesis Fig. 5.14.
pub fn render_fig_5_14(batch_dir: &Path) -> Result<PathBuf, VizError> {
    ensure_font()?;
    metrics_plot::render_fig_5_14(batch_dir)
}

/// Write `fig-5-1-overlap.png` into `batch_dir` from its `fig-5-1-series.csv` (written by
/// `swarmseg batch fig-5-1`): the mean disc (2D) and ball (3D) intersection (3.10) per
/// iteration, one line per size, 2D and 3D in two panels.
pub fn render_fig_5_1(batch_dir: &Path) -> Result<PathBuf, VizError> {
    ensure_font()?;
    fig_5_1::render_fig_5_1(batch_dir)
}

/// Write `sweep.png` into `sweep_dir` from its `sweep.csv` (written by `swarmseg sweep`): a
/// heatmap of the segregation rate (the fraction of runs with `segregated = true`) per cell
/// of loss (x) × delay (y), or of the sweep's first two axes; one row for a one-axis sweep;
/// further axes are pooled (averaged), as the title says. Each cell prints its rate and run
/// count; a colour bar gives the scale. The title is the directory's name.
pub fn render_sweep(sweep_dir: &Path) -> Result<PathBuf, VizError> {
    ensure_font()?;
    sweep_plot::render_sweep(sweep_dir)
}

/// Where the cells of the `sweep.png` that [`render_sweep`] writes for `sweep_dir` are, and
/// the axis values they stand for.
pub fn sweep_layout(sweep_dir: &Path) -> Result<SweepLayout, VizError> {
    sweep_plot::sweep_layout(sweep_dir)
}

/// Where the world lands in the `snapshot.png` that [`render_run`] writes for `dir`: the plot
/// rectangle and the metres it spans (equal scales in x and y).
pub fn snapshot_layout(dir: &Path) -> Result<SnapshotLayout, VizError> {
    let run = Run::load(dir)?;
    draw::snapshot_layout(&run)
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::fmt::Write as _;

    fn tmp(name: &str) -> PathBuf {
        let d =
            std::env::temp_dir().join(format!("swarmseg-viz-lib-{}-{name}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    /// A synthetic run: `n` robots in `groups` groups rotating on circles (k+1)·d, `frames`
    /// recorded ticks.
    fn synthetic(dir: &Path, n: usize, groups: usize, frames: usize, radius: bool) {
        let d = 2.4;
        let sizes = vec![(n / groups).to_string(); groups].join(", ");
        std::fs::write(
            dir.join("scenario.toml"),
            format!(
                "name = \"synthetic\"\nseed = 3\nsteps = {frames}\ndt = 0.02\ncomm_radius = 5.0\n\
                 [groups]\nsizes = [{sizes}]\n[controller]\nkind = \"radial\"\nscenario = 2\n\
                 d = {d}\ngamma = 5.0\nkp = 0.01\nkd = 0.01\nkomega = 0.1\nkbeta = 10.0\n\
                 reference_point = [0.0, 0.0]\n"
            ),
        )
        .unwrap();
        let mut t = String::from("tick,time,robot,group,x,y,z,vx,vy,vz");
        t.push_str(if radius { ",radius\n" } else { "\n" });
        let mut m = data::METRICS_COLUMNS.join(",");
        m.push_str(",dropped\n");
        for f in 0..frames {
            let time = f as f64 * 0.02;
            for i in 0..n {
                let g = i * groups / n;
                let r = (g + 1) as f64 * d * (1.0 + 2.0 / (1.0 + f as f64 * 0.05));
                let a = i as f64 * 2.399 + time * 0.1;
                let _ = write!(
                    t,
                    "{f},{time},{i},{g},{:.4},{:.4},0,0,0,0",
                    r * a.cos(),
                    r * a.sin()
                );
                if radius {
                    let _ = write!(t, ",{}", (g + 1) as f64 * d);
                }
                t.push('\n');
            }
            let e = 1.0 / (1.0 + f as f64);
            let _ = writeln!(
                m,
                "{f},{time},{e},1,2,0.3,0.5,0.2,{n},{},{n},{}",
                3 * n,
                f % 7
            );
        }
        std::fs::write(dir.join("trajectory.csv"), t).unwrap();
        std::fs::write(dir.join("metrics.csv"), m).unwrap();
    }

    /// 100 robots and more frames than the report embeds: the decimated outputs stay small.
    /// (100 robots × 50,000 ticks embeds the same 2,000 frames as this.)
    #[test]
    fn a_long_100_robot_run_stays_small() {
        let dir = tmp("long");
        synthetic(&dir, 100, 10, 3000, true);
        let files = render_run(&dir).unwrap();
        assert_eq!(files.len(), 6);
        let html = std::fs::read_to_string(dir.join("report.html")).unwrap();
        assert!(html.len() < 20 << 20, "report.html is {} bytes", html.len());
        let i = html.find("\"ticks\":[").unwrap();
        let ticks = &html[i + 9..i + 9 + html[i + 9..].find(']').unwrap()];
        assert_eq!(ticks.split(',').count(), data::MAX_HTML_FRAMES);
        let gif = std::fs::metadata(dir.join("animation.gif")).unwrap().len();
        assert!(gif < 8 << 20, "animation.gif is {gif} bytes");
        let mut frames = 0;
        let mut dec = gif::DecodeOptions::new()
            .read_info(std::fs::File::open(dir.join("animation.gif")).unwrap())
            .unwrap();
        assert_eq!(
            (dec.width(), dec.height()),
            (anim::GIF_SIZE.0 as u16, anim::GIF_SIZE.1 as u16)
        );
        while dec.read_next_frame().unwrap().is_some() {
            frames += 1;
        }
        assert_eq!(frames, data::MAX_GIF_FRAMES);
        std::fs::remove_dir_all(&dir).unwrap();
    }

    /// Every frame of `animation.gif`, composed as a viewer composes it (each frame's
    /// rectangle over the last, transparent pixels left), is the scene drawn again with every
    /// pixel mapped by a full scan of the palette: the quantizer's shortcuts (the last colour,
    /// the rows unchanged since the last frame) change nothing.
    #[test]
    fn the_gif_frames_are_the_scenes_mapped_pixel_by_pixel() {
        let dir = tmp("gif");
        synthetic(&dir, 40, 4, 30, true);
        render_run(&dir).unwrap();
        let run = data::Run::load(&dir).unwrap();
        let (w, h) = (anim::GIF_SIZE.0 as usize, anim::GIF_SIZE.1 as usize);
        let mut opts = gif::DecodeOptions::new();
        opts.set_color_output(gif::ColorOutput::Indexed);
        let mut dec = opts
            .read_info(std::fs::File::open(dir.join("animation.gif")).unwrap())
            .unwrap();
        let mut canvas = vec![0u8; w * h];
        let mut n = 0;
        while let Some(f) = dec.read_next_frame().unwrap() {
            let (left, top, fw) = (f.left as usize, f.top as usize, f.width as usize);
            for (k, &c) in f.buffer.iter().enumerate() {
                if Some(c) != f.transparent {
                    canvas[(top + k / fw) * w + left + k % fw] = c;
                }
            }
            assert!(canvas == anim::frame_by_scan(&run, n), "frame {n}");
            n += 1;
        }
        assert_eq!(n, run.plan.gif.len());
        assert!(n > 10, "{n} frames");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    /// No summary.json (an unfinished run) and no controller columns: still drawn.
    #[test]
    fn an_unfinished_run_without_radius_draws() {
        let dir = tmp("bare");
        synthetic(&dir, 6, 2, 5, false);
        render_run(&dir).unwrap();
        let html = std::fs::read_to_string(dir.join("report.html")).unwrap();
        assert!(html.contains("No <code>summary.json</code>"));
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
