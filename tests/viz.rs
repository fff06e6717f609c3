//! The pictures of a run directory show what the run did (`swarmseg-viz`).
//!
//! A small radial run (the default Scenario 2, 3 groups × 5 robots, 1,500 ticks) is made with
//! the world library, rendered, and the pictures are checked by their pixels: each robot is
//! drawn in its group's colour where it is, each group lies on its circle (k+1)·d about the
//! reference point, the plot is to scale, and the legend is there.

mod common;
use std::path::{Path, PathBuf};
use swarmseg_viz::palette::group_rgb;

/// d of the default scenario (thesis Sec. 5.2.2.1: 0.5·c − ε, c = 5, ε = 0.1).
const D: f64 = 2.4;

fn unique_dir(tag: &str) -> PathBuf {
    static COUNTER: std::sync::atomic::AtomicU32 = std::sync::atomic::AtomicU32::new(0);
    let k = COUNTER.fetch_add(1, std::sync::atomic::Ordering::SeqCst);
    let nanos = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.subsec_nanos());
    let d = PathBuf::from(env!("CARGO_TARGET_TMPDIR"))
        .join(format!("viz-{tag}-{}-{k}-{nanos}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

struct Image {
    w: usize,
    h: usize,
    rgb: Vec<u8>,
}

impl Image {
    fn open(p: &Path) -> Image {
        let f = std::io::BufReader::new(std::fs::File::open(p).expect("open png"));
        let mut reader = png::Decoder::new(f).read_info().expect("png header");
        let mut buf = vec![0; reader.output_buffer_size().expect("png size")];
        let info = reader.next_frame(&mut buf).expect("png data");
        assert_eq!(info.bit_depth, png::BitDepth::Eight);
        let ch = match info.color_type {
            png::ColorType::Rgb => 3,
            png::ColorType::Rgba => 4,
            c => panic!("unexpected colour type {c:?}"),
        };
        let (w, h) = (info.width as usize, info.height as usize);
        let mut rgb = Vec::with_capacity(w * h * 3);
        for px in buf[..w * h * ch].chunks_exact(ch) {
            rgb.extend_from_slice(&px[..3]);
        }
        Image { w, h, rgb }
    }

    fn px(&self, x: usize, y: usize) -> (u8, u8, u8) {
        let i = (y * self.w + x) * 3;
        (self.rgb[i], self.rgb[i + 1], self.rgb[i + 2])
    }

    /// Pixels of exactly colour `c` in the box [x0, x1) × [y0, y1).
    fn count(&self, c: (u8, u8, u8), x0: i64, y0: i64, x1: i64, y1: i64) -> usize {
        let mut n = 0;
        for y in y0.max(0)..y1.min(self.h as i64) {
            for x in x0.max(0)..x1.min(self.w as i64) {
                if self.px(x as usize, y as usize) == c {
                    n += 1;
                }
            }
        }
        n
    }
}

#[test]
fn snapshot_shows_each_group_on_its_circle_to_scale_with_a_legend() {
    let dir = unique_dir("snapshot");
    let robots = common::small_run(&dir);
    let files = swarmseg_viz::render_run(&dir).expect("render_run");
    for name in [
        "snapshot.png",
        "snapshot.svg",
        "strip.png",
        "metrics.png",
        "animation.gif",
        "report.html",
    ] {
        let p = dir.join(name);
        assert!(files.contains(&p), "render_run did not report {name}");
        let len = std::fs::metadata(&p).map(|m| m.len()).unwrap_or(0);
        assert!(
            len > 1000,
            "{name} is missing or nearly empty ({len} bytes)"
        );
    }

    let img = Image::open(&dir.join("snapshot.png"));
    let (w, h) = swarmseg_viz::SNAPSHOT_SIZE;
    assert_eq!((img.w, img.h), (w as usize, h as usize), "snapshot size");
    let layout = swarmseg_viz::snapshot_layout(&dir).expect("layout");
    let (sx, sy) = (layout.scale(), layout.scale_y());
    assert!(
        (sx - sy).abs() / sx < 0.01,
        "axes are not to scale: {sx} px/m in x, {sy} px/m in y"
    );

    // Every robot is drawn in its group's colour at its final position.
    for (i, &(g, x, y)) in robots.iter().enumerate() {
        let (px, py) = layout.to_pixel(x, y);
        let (px, py) = (px.round() as i64, py.round() as i64);
        let n = img.count(group_rgb(g as usize), px - 3, py - 3, px + 4, py + 4);
        assert!(
            n >= 12,
            "robot {i} (group {g}) at ({x:.2}, {y:.2}) → pixel ({px}, {py}): only {n} pixels of its colour"
        );
    }

    // Group k's colour lies on the circle (k+1)·d about the reference point (0, 0).
    let (ox, oy) = layout.to_pixel(0.0, 0.0);
    let [x0, y0, x1, y1] = layout.plot;
    let groups = 3;
    for k in 0..groups {
        let c = group_rgb(k);
        let (mut near, mut far) = (0usize, 0usize);
        for y in y0.max(0)..y1 {
            for x in x0.max(0)..x1 {
                if img.px(x as usize, y as usize) != c {
                    continue;
                }
                let rho = ((x as f64 - ox).hypot(y as f64 - oy)) / sx;
                if (rho - (k as f64 + 1.0) * D).abs() < 0.4 * D {
                    near += 1;
                } else {
                    far += 1;
                }
            }
        }
        assert!(
            near >= 5 * 60,
            "group {k}: only {near} pixels near r = {}d",
            k + 1
        );
        assert!(
            far * 20 < near,
            "group {k}: {far} of {} pixels off its circle r = {}d",
            near + far,
            k + 1
        );
    }

    // A legend right of the plot shows every group's colour.
    for k in 0..groups {
        let n = img.count(group_rgb(k), x1 as i64 + 1, 0, img.w as i64, img.h as i64);
        assert!(n >= 30, "no legend swatch for group {k} ({n} pixels)");
    }
    // Kept for inspection when an assertion fails.
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn report_is_self_contained_and_holds_the_trajectory() {
    let dir = unique_dir("report");
    let robots = common::small_run(&dir);
    let p = swarmseg_viz::write_report(&dir).expect("write_report");
    assert_eq!(p, dir.join("report.html"));
    let html = std::fs::read_to_string(&p).expect("read report");
    assert!(html.len() < 20 << 20, "report is {} bytes", html.len());
    for needle in [
        "<canvas",
        "id=\"play\"",
        "id=\"scrub\"",
        "id=\"speed\"",
        "window.swarmseg",
        "<svg",
        "<pre id=\"scenario\">",
        "id=\"summary\"",
    ] {
        assert!(html.contains(needle), "report has no {needle}");
    }
    for banned in [
        "<script src",
        "<link",
        "src=\"http",
        "href=\"http",
        "@import",
        "url(http",
    ] {
        assert!(
            !html.contains(banned),
            "report loads something from outside: {banned}"
        );
    }
    let data = embedded_data(&html);
    let ticks = data["ticks"].as_array().expect("ticks");
    let pos = data["pos"].as_array().expect("pos");
    assert_eq!(ticks.len(), pos.len());
    assert_eq!(ticks.last().and_then(|t| t.as_u64()), Some(1499));
    // The last frame's positions are the final positions, to ~1e-3 of the scene.
    let unit = data["unit"].as_f64().expect("unit");
    let b: Vec<f64> = data["bounds"]
        .as_array()
        .expect("bounds")
        .iter()
        .filter_map(|v| v.as_f64())
        .collect();
    let extent = (b[1] - b[0]).max(b[3] - b[2]);
    let last = pos.last().and_then(|p| p.as_array()).expect("last frame");
    for (i, &(g, x, y)) in robots.iter().enumerate() {
        let qx = last[2 * i].as_f64().expect("x") * unit;
        let qy = last[2 * i + 1].as_f64().expect("y") * unit;
        assert!(
            (qx - x).abs() <= 1e-3 * extent && (qy - y).abs() <= 1e-3 * extent,
            "robot {i}: embedded ({qx}, {qy}) vs ({x}, {y})"
        );
        assert_eq!(data["groups"][i].as_u64(), Some(g as u64));
    }
    let palette = data["palette"].as_array().expect("palette");
    for (k, c) in palette.iter().enumerate() {
        let (r, g, b) = group_rgb(k);
        assert_eq!(c.as_str(), Some(format!("#{r:02x}{g:02x}{b:02x}").as_str()));
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_bad_trajectory_line_is_an_error_naming_file_and_line() {
    let dir = unique_dir("badcsv");
    common::small_run(&dir);
    let tp = dir.join("trajectory.csv");
    let text = std::fs::read_to_string(&tp).expect("read");
    let mut lines: Vec<String> = text.lines().map(str::to_string).collect();
    // Line 7 of the file (1-based; line 1 is the header): spoil its x.
    let mut fields: Vec<String> = lines[6].split(',').map(str::to_string).collect();
    fields[4] = "1.2.3".into();
    lines[6] = fields.join(",");
    std::fs::write(&tp, lines.join("\n") + "\n").expect("write");
    let e = swarmseg_viz::render_run(&dir).expect_err("a bad CSV must be an error");
    let msg = e.to_string();
    assert!(msg.contains("trajectory.csv:7"), "{msg}");
    assert!(msg.contains("`x`") && msg.contains("1.2.3"), "{msg}");
    assert!(
        !dir.join("snapshot.png").exists(),
        "nothing is drawn from a bad file"
    );

    // A missing file is named too.
    std::fs::remove_file(dir.join("metrics.csv")).expect("rm");
    std::fs::write(&tp, text).expect("restore");
    let msg = swarmseg_viz::write_report(&dir)
        .expect_err("no metrics")
        .to_string();
    assert!(msg.contains("metrics.csv"), "{msg}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn fig_5_18_draws_one_line_per_group_count() {
    let dir = unique_dir("fig");
    std::fs::create_dir_all(&dir).expect("mkdir");
    let mut csv = String::from("tick,m2,m3,m4\n");
    for t in (0..=20_000).step_by(50) {
        let e = |m: f64| 0.5 * (-(t as f64) / (300.0 * m)).exp();
        csv.push_str(&format!("{t},{},{},{}\n", e(2.0), e(3.0), e(4.0)));
    }
    std::fs::write(dir.join("fig-5-18-series.csv"), csv).expect("write");
    let p = swarmseg_viz::render_fig_5_18(&dir).expect("render fig");
    assert_eq!(p, dir.join("fig-5-18.png"));
    let img = Image::open(&p);
    let (w, h) = swarmseg_viz::FIG_5_18_SIZE;
    assert_eq!((img.w, img.h), (w as usize, h as usize));
    for k in 0..3 {
        let n = img.count(group_rgb(k), 0, 0, img.w as i64, img.h as i64);
        assert!(n > 300, "line {k} has only {n} pixels");
    }
    assert_eq!(
        img.count(group_rgb(3), 0, 0, img.w as i64, img.h as i64),
        0,
        "a fourth line was drawn for three series"
    );

    std::fs::write(dir.join("fig-5-18-series.csv"), "tick,m2\n0,0.5\n50,oops\n").expect("write");
    let msg = swarmseg_viz::render_fig_5_18(&dir)
        .expect_err("bad")
        .to_string();
    assert!(msg.contains("fig-5-18-series.csv:3"), "{msg}");
    let _ = std::fs::remove_dir_all(&dir);
}

/// A hand-made `sweep.csv` over loss × delay with known rates: (loss 0, delay 0) 100 %,
/// (0.5, 5) 0 %, the other two 50 %. Each cell shows its rate's colour at its centre, in the
/// place the layout gives (loss increasing to the right, delay upwards), with text in it.
#[test]
fn sweep_heatmap_colours_each_cell_by_its_segregation_rate() {
    use swarmseg_viz::palette::rate_rgb;
    let dir = unique_dir("sweep");
    std::fs::create_dir_all(&dir).expect("mkdir");
    let mut csv = String::from(
        "loss,delay,run,seed,segregated,first_segregated_tick,settled_tick,final_error,\
         messages_dropped,messages_delivered\n",
    );
    // Written as `swarmseg sweep` does, but with the higher loss first: order must not matter.
    for (loss, delay, segs) in [
        ("0.5", "0", [true, false]),
        ("0.5", "5", [false, false]),
        ("0.0", "0", [true, true]),
        ("0.0", "5", [false, true]),
    ] {
        for (r, seg) in segs.iter().enumerate() {
            let first = if *seg { "480" } else { "" };
            let err = if *seg { "0" } else { "0.25" };
            csv.push_str(&format!(
                "{loss},{delay},{r},{},{seg},{first},{first},{err},10,100\n",
                r + 1
            ));
        }
    }
    std::fs::write(dir.join("sweep.csv"), csv).expect("write");
    let p = swarmseg_viz::render_sweep(&dir).expect("render_sweep");
    assert_eq!(p, dir.join("sweep.png"));
    let img = Image::open(&p);
    let (w, h) = swarmseg_viz::SWEEP_SIZE;
    assert_eq!((img.w, img.h), (w as usize, h as usize), "sweep.png size");

    let layout = swarmseg_viz::sweep_layout(&dir).expect("layout");
    assert_eq!(layout.size, swarmseg_viz::SWEEP_SIZE);
    assert_eq!(layout.x_key.as_deref(), Some("loss"));
    assert_eq!(layout.y_key.as_deref(), Some("delay"));
    assert_eq!(layout.x_values, ["0.0", "0.5"]);
    assert_eq!(layout.y_values, ["0", "5"]);
    // (ix, iy) = (loss index, delay index); the rate each cell must show.
    let cells = [((0, 0), 1.0), ((1, 1), 0.0), ((1, 0), 0.5), ((0, 1), 0.5)];
    let at = |ix: usize, iy: usize| {
        let (x, y) = layout.cell_center(ix, iy);
        img.px(x as usize, y as usize)
    };
    let full = at(0, 0);
    let none = at(1, 1);
    assert_ne!(full, none, "the 100 % and 0 % cells look the same");
    for ((ix, iy), rate) in cells {
        assert_eq!(
            at(ix, iy),
            rate_rgb(rate),
            "centre of cell loss={}, delay={} is not the colour of {rate}",
            layout.x_values[ix],
            layout.y_values[iy]
        );
        // The cell is mostly its colour (the layout is where the drawing is), and text
        // (the rate and the run count) is printed in it.
        let [x0, y0, x1, y1] = layout.cell(ix, iy);
        let (x0, y0, x1, y1) = (x0 as i64, y0 as i64, x1 as i64, y1 as i64);
        let area = ((x1 - x0) * (y1 - y0)) as usize;
        let fill = img.count(rate_rgb(rate), x0, y0, x1, y1);
        assert!(
            fill > area * 4 / 5 && fill < area,
            "cell ({ix}, {iy}): {fill} of {area} pixels in its colour"
        );
        let ink = swarmseg_viz::palette::ink_on(rate_rgb(rate));
        let text = img.count(ink, x0, y0, x1, y1);
        assert!(text > 100, "cell ({ix}, {iy}): no text ({text} ink pixels)");
    }
    // Loss grows to the right, delay upwards.
    let (c00, c11) = (layout.cell_center(0, 0), layout.cell_center(1, 1));
    assert!(c00.0 < c11.0 && c00.1 > c11.1, "{c00:?} vs {c11:?}");
    // Within the 2 × 2 grid, the image itself has the 100 % colour bottom left and the 0 %
    // colour top right (independent of the layout's arithmetic).
    let [gx0, gy0, gx1, gy1] = layout.grid;
    let (qx, qy) = ((gx1 - gx0) / 4, (gy1 - gy0) / 4);
    assert_eq!(
        img.px((gx0 + qx) as usize, (gy1 - qy) as usize),
        rate_rgb(1.0)
    );
    assert_eq!(
        img.px((gx1 - qx) as usize, (gy0 + qy) as usize),
        rate_rgb(0.0)
    );

    // A spoiled line is reported with the file and line, and nothing is drawn.
    std::fs::remove_file(&p).expect("rm png");
    let text = std::fs::read_to_string(dir.join("sweep.csv")).expect("read");
    let spoiled = text.replacen("0.0,5,0,1,false", "0.0,5,0,1,flase", 1);
    assert_ne!(spoiled, text);
    std::fs::write(dir.join("sweep.csv"), spoiled).expect("write");
    let msg = swarmseg_viz::render_sweep(&dir)
        .expect_err("a bad sweep.csv must be an error")
        .to_string();
    assert!(
        msg.contains("sweep.csv:8:") && msg.contains("flase"),
        "{msg}"
    );
    assert!(!p.exists(), "nothing is drawn from a bad file");
    let _ = std::fs::remove_dir_all(&dir);
}

/// The JSON a `report.html` embeds for its replay.
fn embedded_data(html: &str) -> serde_json::Value {
    let tag = "<script type=\"application/json\" id=\"swarmseg-data\">";
    let start = html.find(tag).expect("embedded data") + tag.len();
    let end = start + html[start..].find("</script>").expect("end of data");
    serde_json::from_str(&html[start..end]).expect("JSON")
}

/// The abstraction disc C_φj of each group (thesis Sec. 3.2, eqs. 3.3–3.5, 3.7), computed
/// here from the last frame of `trajectory.csv`: (group, μx, μy, √(N_j σ_j)).
fn discs_of_last_frame(dir: &Path) -> Vec<(usize, f64, f64, f64)> {
    let text = std::fs::read_to_string(dir.join("trajectory.csv")).expect("trajectory");
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().expect("header").split(',').collect();
    let col = |n: &str| header.iter().position(|h| *h == n).expect(n);
    let (ct, cg, cx, cy, cz) = (col("tick"), col("group"), col("x"), col("y"), col("z"));
    let rows: Vec<Vec<f64>> = lines
        .map(|l| l.split(',').map(|v| v.parse().expect("number")).collect())
        .collect();
    let last_tick = rows.last().expect("rows")[ct];
    let last: Vec<&Vec<f64>> = rows.iter().filter(|r| r[ct] == last_tick).collect();
    let groups = last.iter().map(|r| r[cg] as usize + 1).max().unwrap_or(0);
    (0..groups)
        .map(|g| {
            let mine: Vec<_> = last.iter().filter(|r| r[cg] as usize == g).collect();
            let n = mine.len() as f64;
            let mu = [cx, cy, cz].map(|c| mine.iter().map(|r| r[c]).sum::<f64>() / n);
            let sigma = mine
                .iter()
                .map(|r| {
                    (0..3)
                        .map(|i| (r[[cx, cy, cz][i]] - mu[i]).powi(2))
                        .sum::<f64>()
                })
                .sum::<f64>()
                / n;
            (g, mu[0], mu[1], (n * sigma).sqrt())
        })
        .collect()
}

/// `swarmseg sim examples/NAME --steps STEPS` into a fresh run directory (with its own
/// runtime directory, both named after `tag`), under the test watchdog.
fn sim_example(name: &str, steps: u64, tag: &str) -> (PathBuf, PathBuf) {
    let dir = unique_dir(tag);
    let runtime = common::unique_dir(&format!("{tag}-runtime"));
    let scenario = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../examples")
        .join(name);
    let c = common::cmd(
        &runtime,
        &[
            "sim",
            scenario.to_str().expect("utf-8"),
            "--steps",
            &steps.to_string(),
            "--out",
            dir.to_str().expect("utf-8 dir"),
            "-q",
        ],
    );
    let (st, _, err) = common::run_ok(c, 300);
    assert!(st.success(), "swarmseg sim {name} failed: {err}");
    (dir, runtime)
}

/// `swarmseg sim examples/abstraction-4x5.toml` draws each group's abstraction disc: the
/// report embeds one disc per group per frame (the last frame's matching the formula on the
/// recorded positions), and the snapshot has each group's colour along its disc's outline
/// away from every robot.
#[test]
fn abstraction_run_draws_each_groups_disc() {
    let (dir, runtime) = sim_example("abstraction-4x5.toml", 300, "discs");
    let expected = discs_of_last_frame(&dir);
    assert_eq!(expected.len(), 4, "4 groups");

    // report.html: `discs` per frame, [group, μx, μy, radius] in units of `unit`.
    let html = std::fs::read_to_string(dir.join("report.html")).expect("report");
    let data = embedded_data(&html);
    assert!(
        html.contains("id=\"discs\" checked"),
        "no discs toggle, on by default"
    );
    let unit = data["unit"].as_f64().expect("unit");
    let discs = data["discs"].as_array().expect("discs array");
    assert_eq!(discs.len(), data["ticks"].as_array().expect("ticks").len());
    for f in discs {
        assert_eq!(f.as_array().expect("frame discs").len(), 4, "{f}");
    }
    let last = discs.last().and_then(|f| f.as_array()).expect("last frame");
    for (d, &(g, x, y, r)) in last.iter().zip(&expected) {
        let v: Vec<f64> = (0..4).map(|i| d[i].as_f64().expect("number")).collect();
        assert_eq!(v[0] as usize, g);
        assert!(r > 0.05, "group {g}: a degenerate disc ({r} m)");
        for (got, want, what) in [
            (v[1] * unit, x, "μx"),
            (v[2] * unit, y, "μy"),
            (v[3] * unit, r, "radius"),
        ] {
            assert!(
                (got - want).abs() <= unit,
                "group {g}: {what} {got} embedded vs {want} from the trajectory"
            );
        }
    }

    // snapshot.png: each group's colour on its disc's outline, sampled away from robots.
    let img = Image::open(&dir.join("snapshot.png"));
    let layout = swarmseg_viz::snapshot_layout(&dir).expect("layout");
    let text = std::fs::read_to_string(dir.join("trajectory.csv")).expect("trajectory");
    let robots: Vec<(f64, f64)> = {
        let rows: Vec<Vec<&str>> = text
            .lines()
            .skip(1)
            .map(|l| l.split(',').collect())
            .collect();
        let last_tick = rows.last().expect("rows")[0];
        rows.iter()
            .filter(|r| r[0] == last_tick)
            .map(|r| layout.to_pixel(r[4].parse().expect("x"), r[5].parse().expect("y")))
            .collect()
    };
    for &(g, x, y, r) in &expected {
        let (mut sampled, mut hit) = (0, 0);
        for i in 0..360 {
            let a = (i as f64).to_radians();
            let (px, py) = layout.to_pixel(x + r * a.cos(), y + r * a.sin());
            if robots
                .iter()
                .any(|&(rx, ry)| (rx - px).hypot(ry - py) < 14.0)
            {
                continue;
            }
            sampled += 1;
            let (px, py) = (px.round() as i64, py.round() as i64);
            if img.count(group_rgb(g), px - 2, py - 2, px + 3, py + 3) > 0 {
                hit += 1;
            }
        }
        assert!(
            sampled > 180,
            "group {g}: only {sampled} samples away from robots"
        );
        assert!(
            hit * 10 >= sampled * 9,
            "group {g}: its colour on only {hit} of {sampled} points of its disc outline"
        );
    }
    let _ = std::fs::remove_dir_all(&dir);
    let _ = std::fs::remove_dir_all(&runtime);
}

/// `swarmseg sim examples/estimator-fig-5-11.toml` (Sec. 3.3, the consensus converged every
/// tick) draws each robot's estimated disc: the report embeds one per robot per frame once
/// the robots have estimates, with a toggle, and at the last frame each robot's disc is its
/// group's true disc (computed here from the recorded positions) to the report's precision.
#[test]
fn estimator_run_draws_each_robots_estimated_disc() {
    let (dir, runtime) = sim_example("estimator-fig-5-11.toml", 60, "est-discs");
    let truth = discs_of_last_frame(&dir);
    assert_eq!(truth.len(), 2, "2 groups");
    let html = std::fs::read_to_string(dir.join("report.html")).expect("report");
    assert!(
        html.contains("id=\"est\" checked"),
        "no estimated-disc toggle"
    );
    let data = embedded_data(&html);
    let unit = data["unit"].as_f64().expect("unit");
    let est = data["est"].as_array().expect("est array");
    assert_eq!(est.len(), data["ticks"].as_array().expect("ticks").len());
    let last = est.last().and_then(|f| f.as_array()).expect("last frame");
    assert_eq!(last.len(), 6, "one estimated disc per robot: {last:?}");
    for d in last {
        let v: Vec<f64> = (0..4).map(|i| d[i].as_f64().expect("number")).collect();
        let (_, x, y, r) = truth[v[0] as usize];
        for (got, want, what) in [
            (v[1] * unit, x, "μ̂x"),
            (v[2] * unit, y, "μ̂y"),
            (v[3] * unit, r, "radius"),
        ] {
            assert!(
                (got - want).abs() <= unit,
                "group {}: estimated {what} {got} vs the true {want}",
                v[0]
            );
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
    let _ = std::fs::remove_dir_all(&runtime);
}
