//! `report.html` works in a real browser: headless Chromium opens it from disk (`file://`),
//! the replay draws every robot in its group's colour where it is, and moving the scrub bar
//! changes the frame shown; the Play button plays.
//!
//! The page moves its scrub bar (`<input type=range id=scrub>`, then an `input` event, the
//! same path a drag takes) to the frame named by the URL fragment `#frame=K` / `#frame=last`,
//! and mirrors its state into `<body data-frame data-scrub data-canvas data-origin data-scale>`.
//! So each check is one plain Chromium run: `--dump-dom` to read that state, `--screenshot` to
//! read the pixels. No driver, no network.
//!
//! The live page (`swarmseg run --live`) is checked the same way against a real-time run:
//! the page's test hook `?frames=N` closes its event stream after N frames, so a headless
//! Chromium with a virtual-time budget finishes once it has drawn them.
//!
//! Needs `/usr/bin/chromium` (Debian package `chromium`; `SWARMSEG_CHROMIUM` overrides the
//! path). Without it the test prints why and passes, unless `SWARMSEG_REQUIRE_BROWSER` is set
//! (CI sets it), in which case it fails.

mod common;
use std::io::Write as _;
use std::os::unix::process::CommandExt as _;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};
use swarmseg_viz::palette::group_rgb;

/// d of the default scenario.
const D: f64 = 2.4;
/// Every Chromium run is killed (by its pid) after this long; `SWARMSEG_BROWSER_TIMEOUT`
/// (seconds) overrides it.
fn watchdog() -> Duration {
    let secs = std::env::var("SWARMSEG_BROWSER_TIMEOUT")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(60);
    Duration::from_secs(secs)
}
const WINDOW: (u32, u32) = (1280, 900);

fn unique_dir(tag: &str) -> PathBuf {
    static COUNTER: std::sync::atomic::AtomicU32 = std::sync::atomic::AtomicU32::new(0);
    let k = COUNTER.fetch_add(1, std::sync::atomic::Ordering::SeqCst);
    let nanos = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.subsec_nanos());
    let d = PathBuf::from(env!("CARGO_TARGET_TMPDIR"))
        .join(format!("browser-{tag}-{}-{k}-{nanos}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

/// The Chromium binary, or None (after saying why) when the test is to be skipped.
fn chromium() -> Option<PathBuf> {
    let p = std::env::var_os("SWARMSEG_CHROMIUM")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from("/usr/bin/chromium"));
    if p.is_file() {
        return Some(p);
    }
    if std::env::var_os("SWARMSEG_REQUIRE_BROWSER").is_some() {
        panic!(
            "SWARMSEG_REQUIRE_BROWSER is set but {} does not exist \
             (install it with `apt-get install -y chromium`)",
            p.display()
        );
    }
    // Straight to stderr, past the test harness's capture, so the skip is always seen.
    let _ = writeln!(
        std::io::stderr(),
        "SKIPPED browser test: {} not found and SWARMSEG_REQUIRE_BROWSER is unset \
         (`apt-get install -y chromium` to run it)",
        p.display()
    );
    None
}

/// Kill the process group of our own Chromium child (its pid is the group id: it was started
/// with `process_group(0)`), so no renderer or zygote outlives it.
fn kill_group(pid: u32) {
    let _ = Command::new("kill")
        .args(["-KILL", "--", &format!("-{pid}")])
        .stderr(Stdio::null())
        .status();
}

/// Run Chromium headless on `url` with `extra` flags; stdout goes to `out`. Killed, with its
/// helper processes, after [`watchdog`].
fn run_chromium(bin: &Path, work: &Path, url: &str, extra: &[String], out: &Path) {
    static RUN: std::sync::atomic::AtomicU32 = std::sync::atomic::AtomicU32::new(0);
    let k = RUN.fetch_add(1, std::sync::atomic::Ordering::SeqCst);
    let profile = work.join(format!("profile-{k}"));
    std::fs::create_dir_all(&profile).expect("profile dir");
    let stdout = std::fs::File::create(out).expect("stdout file");
    let stderr_path = work.join(format!("chromium-{k}.stderr"));
    let stderr = std::fs::File::create(&stderr_path).expect("stderr file");
    let mut child = Command::new(bin)
        .args([
            "--headless",
            "--no-sandbox",
            "--disable-gpu",
            "--no-first-run",
            "--disable-background-networking",
            "--disable-component-update",
            "--disable-sync",
            "--hide-scrollbars",
            "--force-device-scale-factor=1",
            "--force-color-profile=srgb",
        ])
        .arg(format!("--user-data-dir={}", profile.display()))
        .arg(format!("--window-size={},{}", WINDOW.0, WINDOW.1))
        .args(extra)
        .arg(url)
        .stdin(Stdio::null())
        .stdout(stdout)
        .stderr(stderr)
        .process_group(0)
        .spawn()
        .expect("spawn chromium");
    let limit = watchdog();
    let deadline = Instant::now() + limit;
    let status = loop {
        if let Some(st) = child.try_wait().expect("wait chromium") {
            break st;
        }
        if Instant::now() > deadline {
            let pid = child.id();
            kill_group(pid);
            let _ = child.kill();
            let _ = child.wait();
            panic!("watchdog: chromium (pid {pid}) still running after {limit:?}; killed");
        }
        std::thread::sleep(Duration::from_millis(50));
    };
    // Helpers left behind by the browser (there should be none) go with it.
    kill_group(child.id());
    let err = std::fs::read_to_string(&stderr_path).unwrap_or_default();
    assert!(
        status.success(),
        "chromium failed ({status}) on {url}:\n{err}"
    );
}

/// The page state the report mirrors into `<body data-…>`.
#[derive(Debug)]
struct State {
    frame: usize,
    frames: usize,
    scrub: usize,
    /// Canvas drawing area in page pixels: x, y, width, height.
    canvas: [i64; 4],
    /// Page pixel of the reference point.
    origin: (f64, f64),
    /// Page pixels per metre.
    scale: f64,
}

fn attr<'a>(tag: &'a str, name: &str) -> &'a str {
    let key = format!("{name}=\"");
    let i = tag
        .find(&key)
        .unwrap_or_else(|| panic!("<body> has no {name}: {tag}"))
        + key.len();
    let j = tag[i..].find('"').expect("closing quote") + i;
    &tag[i..j]
}

fn dump_state(bin: &Path, work: &Path, url: &str) -> State {
    let out = work.join("dom.html");
    run_chromium(bin, work, url, &["--dump-dom".into()], &out);
    let dom = std::fs::read_to_string(&out).expect("read dom");
    let i = dom.find("<body").expect("dumped DOM has a <body>");
    let tag = &dom[i..i + dom[i..].find('>').expect("end of <body>")];
    let nums = |s: &str| -> Vec<f64> {
        s.split(',')
            .map(|v| v.parse().unwrap_or_else(|_| panic!("bad number in {s}")))
            .collect()
    };
    let c = nums(attr(tag, "data-canvas"));
    let o = nums(attr(tag, "data-origin"));
    State {
        frame: attr(tag, "data-frame").parse().expect("frame"),
        frames: attr(tag, "data-frames").parse().expect("frames"),
        scrub: attr(tag, "data-scrub").parse().expect("scrub"),
        canvas: [c[0] as i64, c[1] as i64, c[2] as i64, c[3] as i64],
        origin: (o[0], o[1]),
        scale: attr(tag, "data-scale").parse().expect("scale"),
    }
}

struct Shot {
    w: usize,
    h: usize,
    rgb: Vec<u8>,
}

fn screenshot(bin: &Path, work: &Path, url: &str, name: &str) -> Shot {
    let png_path = work.join(name);
    let log = work.join(format!("{name}.stdout"));
    run_chromium(
        bin,
        work,
        url,
        &[format!("--screenshot={}", png_path.display())],
        &log,
    );
    read_png(&png_path)
}

fn read_png(png_path: &Path) -> Shot {
    let f = std::io::BufReader::new(std::fs::File::open(png_path).expect("screenshot written"));
    let mut reader = png::Decoder::new(f).read_info().expect("png header");
    let mut buf = vec![0; reader.output_buffer_size().expect("png size")];
    let info = reader.next_frame(&mut buf).expect("png data");
    let ch = match info.color_type {
        png::ColorType::Rgb => 3,
        png::ColorType::Rgba => 4,
        c => panic!("unexpected screenshot colour type {c:?}"),
    };
    let (w, h) = (info.width as usize, info.height as usize);
    let mut rgb = Vec::with_capacity(w * h * 3);
    for px in buf[..w * h * ch].chunks_exact(ch) {
        rgb.extend_from_slice(&px[..3]);
    }
    Shot { w, h, rgb }
}

impl Shot {
    /// Pixels (x, y) inside `rect` within 2 of colour `c` in every channel.
    fn pixels_of(&self, c: (u8, u8, u8), rect: [i64; 4]) -> Vec<(i64, i64)> {
        let close = |a: u8, b: u8| (a as i16 - b as i16).abs() <= 2;
        let mut v = Vec::new();
        let [x0, y0, w, h] = rect;
        for y in y0.max(0)..(y0 + h).min(self.h as i64) {
            for x in x0.max(0)..(x0 + w).min(self.w as i64) {
                let i = (y as usize * self.w + x as usize) * 3;
                if close(self.rgb[i], c.0)
                    && close(self.rgb[i + 1], c.1)
                    && close(self.rgb[i + 2], c.2)
                {
                    v.push((x, y));
                }
            }
        }
        v
    }

    fn differing(&self, other: &Shot, rect: [i64; 4]) -> usize {
        let [x0, y0, w, h] = rect;
        let mut n = 0;
        for y in y0.max(0)..(y0 + h).min(self.h.min(other.h) as i64) {
            for x in x0.max(0)..(x0 + w).min(self.w.min(other.w) as i64) {
                let i = (y as usize * self.w + x as usize) * 3;
                let j = (y as usize * other.w + x as usize) * 3;
                if self.rgb[i..i + 3] != other.rgb[j..j + 3] {
                    n += 1;
                }
            }
        }
        n
    }
}

fn centroid(p: &[(i64, i64)]) -> (f64, f64) {
    let n = p.len().max(1) as f64;
    (
        p.iter().map(|q| q.0 as f64).sum::<f64>() / n,
        p.iter().map(|q| q.1 as f64).sum::<f64>() / n,
    )
}

#[test]
fn report_replays_in_chromium_and_the_scrub_bar_moves_the_frame() {
    let Some(bin) = chromium() else { return };
    let dir = unique_dir("report");
    common::small_run(&dir);
    let report = swarmseg_viz::write_report(&dir).expect("write_report");
    let work = dir.join("chromium");
    std::fs::create_dir_all(&work).expect("work dir");
    let url = format!("file://{}", report.display());

    // The scrub bar, moved by the fragment, decides the frame.
    let first = dump_state(&bin, &work, &format!("{url}#frame=0"));
    assert_eq!(first.frame, 0, "{first:?}");
    assert!(first.frames >= 100, "only {} frames embedded", first.frames);
    let mid = first.frames / 2;
    let middle = dump_state(&bin, &work, &format!("{url}#frame={mid}"));
    assert_eq!((middle.frame, middle.scrub), (mid, mid), "{middle:?}");
    let last = dump_state(&bin, &work, &format!("{url}#frame=last"));
    assert_eq!(last.frame, last.frames - 1, "{last:?}");
    assert_eq!(
        last.scrub, last.frame,
        "the scrub bar is not at the frame shown"
    );
    assert_eq!(first.canvas, last.canvas);
    let rect = last.canvas;
    assert!(
        rect[0] >= 0
            && rect[1] >= 0
            && rect[0] + rect[2] <= WINDOW.0 as i64
            && rect[1] + rect[3] <= WINDOW.1 as i64,
        "canvas {rect:?} is not inside the {WINDOW:?} window"
    );

    let shot0 = screenshot(&bin, &work, &format!("{url}#frame=0"), "frame-0.png");
    let shot1 = screenshot(&bin, &work, &format!("{url}#frame=last"), "frame-last.png");
    assert_eq!((shot1.w, shot1.h), (WINDOW.0 as usize, WINDOW.1 as usize));

    // Every group is drawn, in its colour, in both frames (5 robots of ~75 px each).
    for k in 0..3 {
        for (name, shot) in [("first", &shot0), ("last", &shot1)] {
            let n = shot.pixels_of(group_rgb(k), rect).len();
            assert!(
                n >= 5 * 40,
                "{name} frame: group {k} has {n} pixels of its colour on the canvas"
            );
        }
    }

    // At the last frame each group is on its circle (k+1)·d about the reference point.
    for k in 0..3 {
        let px = shot1.pixels_of(group_rgb(k), rect);
        let off: Vec<_> = px
            .iter()
            .filter(|(x, y)| {
                let rho = (*x as f64 - last.origin.0).hypot(*y as f64 - last.origin.1) / last.scale;
                (rho - (k as f64 + 1.0) * D).abs() > 0.4 * D
            })
            .collect();
        assert!(
            off.len() * 20 < px.len(),
            "group {k}: {} of {} pixels off the circle r = {}d",
            off.len(),
            px.len(),
            k + 1
        );
    }

    // Moving the scrub bar redrew the swarm: the pictures differ and the groups moved.
    let diff = shot0.differing(&shot1, rect);
    assert!(
        diff > 500,
        "frames 0 and last differ in only {diff} canvas pixels"
    );
    let moved = (0..3)
        .map(|k| {
            let (a, b) = (
                centroid(&shot0.pixels_of(group_rgb(k), rect)),
                centroid(&shot1.pixels_of(group_rgb(k), rect)),
            );
            (a.0 - b.0).hypot(a.1 - b.1)
        })
        .fold(0.0, f64::max);
    assert!(
        moved > 5.0,
        "no group moved between frame 0 and the last frame ({moved:.1} px)"
    );
    // The play button plays and pauses: a copy of the page clicks #play once loaded and,
    // 2 s of (virtual) time later, notes the frame reached, clicks again and notes the state.
    let html = std::fs::read_to_string(&report).expect("read report");
    let end = html.rfind("</body>").expect("report has </body>");
    let probe = r#"<script>
var playButton = document.getElementById("play");
playButton.click();
setTimeout(function () {
  var s = window.swarmseg;
  document.body.setAttribute("data-after", [s.frame, s.playing, playButton.textContent].join(","));
  playButton.click();
  document.body.setAttribute("data-paused", [s.playing, playButton.textContent].join(","));
}, 2000);
</script>"#;
    let played = dir.join("report-play.html");
    std::fs::write(&played, format!("{}{probe}{}", &html[..end], &html[end..])).expect("write");
    let out = work.join("play.html");
    run_chromium(
        &bin,
        &work,
        &format!("file://{}", played.display()),
        &["--dump-dom".into(), "--virtual-time-budget=5000".into()],
        &out,
    );
    let dom = std::fs::read_to_string(&out).expect("read dom");
    let i = dom.find("<body").expect("dumped DOM has a <body>");
    let tag = &dom[i..i + dom[i..].find('>').expect("end of <body>")];
    let after: Vec<&str> = attr(tag, "data-after").split(',').collect();
    let frame: usize = after[0].parse().expect("frame after play");
    // 1× plays the whole run in about 20 s, so 2 s is about a tenth of it.
    assert!(
        frame >= first.frames / 40 && frame < first.frames - 1,
        "Play did not advance the replay at 1× (frame {frame} of {} after 2 s)",
        first.frames
    );
    assert_eq!(&after[1..], ["true", "Pause"], "Play did not start playing");
    assert_eq!(
        attr(tag, "data-paused"),
        "false,Play",
        "a second click did not pause"
    );

    // Kept (with the screenshots and dumped DOMs) for inspection when an assertion fails.
    let _ = std::fs::remove_dir_all(&dir);
}

/// Kills (by pid, SIGINT then SIGKILL) the run a test started, if it is still running when the
/// test ends, and reaps it.
struct Reap(std::process::Child);

impl Drop for Reap {
    fn drop(&mut self) {
        if let Ok(None) = self.0.try_wait() {
            common::kill(self.0.id(), libc::SIGINT);
            let deadline = Instant::now() + Duration::from_secs(20);
            while Instant::now() < deadline {
                if let Ok(Some(_)) = self.0.try_wait() {
                    return;
                }
                std::thread::sleep(Duration::from_millis(50));
            }
            let _ = self.0.kill();
            let _ = self.0.wait();
        }
    }
}

/// The live page's `<body>` tag after `frames` frames (`query`: more of the URL's query).
fn live_body(bin: &Path, work: &Path, url: &str, frames: u32, query: &str) -> String {
    let out = work.join(format!("live-dom-{frames}{}.html", query.len()));
    run_chromium(
        bin,
        work,
        &format!("{url}?frames={frames}{query}"),
        &["--dump-dom".into(), "--virtual-time-budget=60000".into()],
        &out,
    );
    let dom = std::fs::read_to_string(&out).expect("read dom");
    let i = dom.find("<body").expect("dumped DOM has a <body>");
    dom[i..i + dom[i..].find('>').expect("end of <body>")].to_string()
}

/// The live page's state after `frames` frames: (tick, last value of the error plot, canvas).
fn live_state(bin: &Path, work: &Path, url: &str, frames: u32) -> (u64, f64, [i64; 4]) {
    let out = work.join(format!("live-dom-{frames}.html"));
    run_chromium(
        bin,
        work,
        &format!("{url}?frames={frames}"),
        &["--dump-dom".into(), "--virtual-time-budget=60000".into()],
        &out,
    );
    let dom = std::fs::read_to_string(&out).expect("read dom");
    let i = dom.find("<body").expect("dumped DOM has a <body>");
    let tag = &dom[i..i + dom[i..].find('>').expect("end of <body>")];
    let c: Vec<i64> = attr(tag, "data-canvas")
        .split(',')
        .map(|v| v.parse().expect("canvas number"))
        .collect();
    (
        attr(tag, "data-tick").parse().expect("tick"),
        attr(tag, "data-error").parse().expect("error"),
        [c[0], c[1], c[2], c[3]],
    )
}

/// A screenshot after `frames` frames (`query`: more of the page's URL query; `window`: a
/// `--window-size` other than [`WINDOW`]).
fn live_screenshot(
    bin: &Path,
    work: &Path,
    url: &str,
    frames: u32,
    query: &str,
    window: Option<(u32, u32)>,
) -> (Shot, PathBuf) {
    let png = work.join(format!("live-{frames}.png"));
    let mut extra = vec![
        format!("--screenshot={}", png.display()),
        "--virtual-time-budget=60000".into(),
    ];
    if let Some((w, h)) = window {
        extra.push(format!("--window-size={w},{h}")); // the last --window-size wins
    }
    run_chromium(
        bin,
        work,
        &format!("{url}?frames={frames}{query}"),
        &extra,
        &work.join(format!("live-{frames}.stdout")),
    );
    (read_png(&png), png)
}

/// `swarmseg run --mode realtime --live` serves a page that draws the swarm as it moves: two
/// loads some frames apart draw different pictures, every group in its colour, and the error
/// plot's last value is the run's `metrics.csv` value at the tick drawn. Makes the screenshot
/// of docs/visualization.md ("Live"), `docs/img/live.png` (written there with
/// `SWARMSEG_UPDATE_DOCS=1`).
#[test]
fn live_page_draws_a_realtime_run_as_it_moves_and_its_error_is_metrics_csv() {
    let Some(bin) = chromium() else { return };
    let dir = unique_dir("live");
    let work = dir.join("chromium");
    std::fs::create_dir_all(&work).expect("work dir");
    let runtime = dir.join("runtime");
    let out = dir.join("run");
    let run_id = format!("browser-live-{}", std::process::id());
    let mut c = Command::new(common::swarmseg());
    c.args([
        "run",
        "-q",
        "--mode",
        "realtime",
        "--steps",
        "6000",
        "--record-every",
        "1",
    ])
    .args(["--out", out.to_str().unwrap(), "--run-id", &run_id])
    .args(["--live-linger", "0", "--live", "0"])
    .env("SWARMSEG_RUNTIME_DIR", &runtime)
    .stdin(Stdio::null());
    let live = common::spawn_live(c, 120);
    let url = live.url.clone();
    let stdout = live.stdout;
    let stderr = live.stderr;
    let mut run = Reap(live.child);

    let (early, _) = live_screenshot(&bin, &work, &url, 3, "", None);
    let (tick, error, rect) = live_state(&bin, &work, &url, 10);
    let (later, _) = live_screenshot(&bin, &work, &url, 40, "", None);
    assert!(
        rect[0] >= 0 && rect[1] >= 0 && rect[0] + rect[2] <= WINDOW.0 as i64,
        "canvas {rect:?} outside the window"
    );
    let changed = early.differing(&later, rect);
    assert!(
        changed > 200,
        "the live picture did not change between two loads ({changed} pixels differ)"
    );
    for k in 0..3 {
        let n = later.pixels_of(group_rgb(k), rect).len();
        assert!(n > 50, "group {k} is not drawn in its colour ({n} pixels)");
    }
    // "Pause view" stops the picture, not the frames: paused after 5 of 25 frames, the page
    // still shows the 5th frame's tick while it has received later ones
    let body = live_body(&bin, &work, &url, 25, "&pause=5");
    let shown: u64 = attr(&body, "data-tick").parse().expect("tick");
    let received: u64 = attr(&body, "data-received").parse().expect("received");
    assert_eq!(attr(&body, "data-frames"), "25", "{body}");
    assert!(
        received > shown,
        "the paused view moved on, or no frame came after the pause (shown tick {shown}, \
         received tick {received})"
    );
    // the picture of the docs: the whole page, following robot 7
    let (_, docs_png) = live_screenshot(&bin, &work, &url, 90, "&follow=7", Some((1280, 1330)));
    // kept in the test's directory; with SWARMSEG_UPDATE_DOCS=1 it replaces the docs' copy
    // (not on every run: a test run should not leave the work tree changed)
    let docs_shot = read_png(&docs_png);
    assert!(
        docs_shot.pixels_of(group_rgb(0), rect).len() > 50,
        "the docs screenshot has no robots"
    );
    if std::env::var_os("SWARMSEG_UPDATE_DOCS").is_some() {
        let docs = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../docs/img/live.png");
        std::fs::copy(&docs_png, &docs).expect("copy the screenshot into docs/img");
    }

    // end the run (our child, by pid) and compare with what it recorded
    common::kill(run.0.id(), libc::SIGINT);
    let st = common::wait_with_watchdog(&mut run.0, 120);
    let (o, e) = (stdout.join().unwrap(), stderr.join().unwrap());
    assert!(
        st.code() == Some(130) || st.success(),
        "the run failed ({st}): {o}\n{e}"
    );
    let metrics = std::fs::read_to_string(out.join("metrics.csv")).expect("metrics.csv");
    let mut lines = metrics.lines();
    let header: Vec<&str> = lines.next().expect("header").split(',').collect();
    let col = header
        .iter()
        .position(|h| *h == "segregation_error")
        .expect("segregation_error column");
    let row = lines
        .map(|l| l.split(',').collect::<Vec<_>>())
        .find(|f| f[0] == tick.to_string())
        .unwrap_or_else(|| panic!("metrics.csv has no row of tick {tick}"));
    let recorded: f64 = row[col].parse().expect("a number");
    assert!(
        (recorded - error).abs() <= 1e-12 * recorded.abs().max(1.0),
        "the live error plot ends at {error} at tick {tick}, metrics.csv says {recorded}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}
