//! The launcher's live view (`run --live`, `sim --live`, `watch`): a small HTTP server
//! (tiny_http) on its own threads that serves the live page and streams the frames to every
//! browser as Server-Sent Events.
//!
//! The data path never waits for a browser: the tick loop (sim) or the relay of the world's
//! `swarmseg/live` service (run, watch) offers each frame to a bounded channel and drops it
//! (counted) when the channel is full; a hub thread turns frames into events and offers each to
//! every browser's own bounded queue, dropping it (counted, per browser) for a browser that
//! does not keep up. A browser that never reads costs its queue and the socket's buffers, no
//! more, and nothing else waits for it.

use anyhow::Context as _;
use serde_json::json;
use std::io::Write as _;
use std::net::{IpAddr, SocketAddr};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicU64, AtomicUsize, Ordering};
use std::sync::mpsc::{Receiver, RecvTimeoutError, SyncSender, TrySendError, sync_channel};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};
use swarmseg_ipc::live::LiveSubscriber;
use swarmseg_ipc::registry::RunInfo;
use swarmseg_runtime::console;
use swarmseg_viz::live::LiveView;
use swarmseg_world::WorldError;
use swarmseg_world::live::LiveFrame;

/// The port `--live` without a value listens on.
pub const DEFAULT_PORT: u16 = 8765;
/// Frames waiting between the data path and the hub.
const FEED_QUEUE: usize = 4;
/// Events waiting for one browser.
const CLIENT_QUEUE: usize = 8;
/// Metric points kept for browsers that connect late (every other one is dropped when full).
const HISTORY: usize = 4000;
/// Requests served at once (an event stream counts only while it starts); more get 503.
const MAX_REQUESTS: usize = 64;
/// Browsers streaming at once; more are refused (503).
const MAX_CLIENTS: usize = 32;

/// The `--live` flags of `sim` and `run` (and `watch`'s own).
#[derive(clap::Args, Debug, Clone)]
pub struct LiveArgs {
    /// Serve a live view of the run at http://127.0.0.1:PORT/ (PORT defaults to 8765; 0 picks
    /// a free port, printed at start). Give the port, or put --live after the scenario file.
    #[arg(long, value_name = "PORT", num_args = 0..=1, default_missing_value = "8765",
          value_parser = port_parser)]
    pub live: Option<u16>,
    /// Address the live view listens on (default 127.0.0.1). Anything else exposes the run's
    /// positions and report to whoever can reach that address, without authentication.
    #[arg(long, value_name = "ADDR", requires = "live")]
    pub live_bind: Option<IpAddr>,
    /// Live view: a frame on every K-th tick at most (and at most ~30 frames a second).
    #[arg(long, value_name = "K", default_value_t = 1,
          value_parser = clap::value_parser!(u64).range(1..))]
    pub live_every: u64,
    /// After the run, keep serving the page (and its report.html) this many seconds while a
    /// browser is still connected (Ctrl-C leaves at once).
    #[arg(long, value_name = "SECONDS", default_value_t = 60.0)]
    pub live_linger: f64,
}

fn port_parser(s: &str) -> Result<u16, String> {
    s.parse::<u16>().map_err(|_| {
        format!(
            "--live takes a port number 0–65535 (0: any free port), not {s:?}; \
             write --live=PORT, or put --live after the scenario file"
        )
    })
}

impl LiveArgs {
    /// The address to listen on, when `--live` was given.
    pub fn addr(&self) -> Result<Option<SocketAddr>, WorldError> {
        let Some(port) = self.live else {
            return Ok(None);
        };
        if !(self.live_linger.is_finite() && self.live_linger >= 0.0) {
            return Err(WorldError::invalid(
                "--live-linger",
                self.live_linger,
                "must be ≥ 0 s",
            ));
        }
        let ip = self.live_bind.unwrap_or(IpAddr::from([127, 0, 0, 1]));
        Ok(Some(SocketAddr::new(ip, port)))
    }
}

/// Counters of the live view (also served at `/stats`).
#[derive(Default)]
struct Counters {
    /// Frames the data path offered, and those dropped because the hub was behind.
    offered: AtomicU64,
    dropped_feed: AtomicU64,
    /// Events queued for browsers, and those dropped for a browser that was behind.
    queued: AtomicU64,
    dropped_clients: AtomicU64,
    /// Browsers streaming now, and ever.
    connected: AtomicUsize,
    clients_total: AtomicU64,
    /// Most events ever waiting in one browser's queue (≤ its bound).
    max_queued: AtomicUsize,
}

struct Client {
    tx: SyncSender<Arc<str>>,
    /// Events in its queue (approximate: the writer decrements after each write).
    depth: Arc<AtomicUsize>,
}

struct Shared {
    page: String,
    meta_event: String,
    run_dir: PathBuf,
    clients: Mutex<Vec<Client>>,
    /// The newest frame event, for a browser that connects between frames.
    latest: Mutex<Option<Arc<str>>>,
    /// Every frame's tick and metrics so far (thinned to at most [`HISTORY`]), so that a
    /// browser that connects late plots the run from its start.
    history: Mutex<Vec<serde_json::Value>>,
    /// The `end` and `report` events once sent, for browsers that connect later.
    closing: Mutex<Vec<Arc<str>>>,
    counters: Counters,
}

/// Where the data path hands frames to the live view: never blocks.
#[derive(Clone)]
pub struct LiveFeed {
    tx: SyncSender<HubMsg>,
    shared: Arc<Shared>,
}

/// What the hub hears: frames (dropped when it is behind) and the closing events (`end`,
/// `report`: waited for, so that they come after the last frame and are never lost).
enum HubMsg {
    Frame(Box<LiveFrame>),
    Closing(Arc<str>),
}

impl LiveFeed {
    /// The run's last frame: waits for room (the hub always drains), so the final state is
    /// never the frame dropped.
    pub fn offer_last(&self, frame: LiveFrame) {
        self.shared.counters.offered.fetch_add(1, Ordering::Relaxed);
        if self.tx.send(HubMsg::Frame(Box::new(frame))).is_err() {
            self.shared
                .counters
                .dropped_feed
                .fetch_add(1, Ordering::Relaxed);
        }
    }

    /// Offer one frame; dropped (and counted) when the hub is behind.
    pub fn offer(&self, frame: LiveFrame) {
        let c = &self.shared.counters;
        c.offered.fetch_add(1, Ordering::Relaxed);
        match self.tx.try_send(HubMsg::Frame(Box::new(frame))) {
            Ok(()) => {}
            Err(TrySendError::Full(_)) | Err(TrySendError::Disconnected(_)) => {
                c.dropped_feed.fetch_add(1, Ordering::Relaxed);
            }
        }
    }
}

/// The running server: its threads end when it is dropped.
pub struct LiveServer {
    server: Arc<tiny_http::Server>,
    shared: Arc<Shared>,
    feed: Option<LiveFeed>,
    accept: Option<JoinHandle<()>>,
    hub: Option<JoinHandle<()>>,
    pub url: String,
}

fn sse(event: &str, data: &str) -> Arc<str> {
    Arc::from(format!("event: {event}\ndata: {data}\n\n"))
}

impl LiveServer {
    /// Listen on `addr` (given by the flag `flag`) and serve `view` of the run in `run_dir`.
    pub fn start(
        addr: SocketAddr,
        flag: &str,
        view: &LiveView,
        run_dir: &Path,
    ) -> anyhow::Result<Self> {
        let server = tiny_http::Server::http(addr).map_err(|e| {
            WorldError::invalid(
                flag,
                addr.port(),
                format!(
                    "cannot listen on {addr}: {e} (is the port in use? pick another with \
                     {flag} PORT, or {flag} 0 for any free one)"
                ),
            )
        })?;
        let bound = server
            .server_addr()
            .to_ip()
            .context("the live server has no IP address")?;
        let url = format!("http://{bound}/");
        let server = Arc::new(server);
        let shared = Arc::new(Shared {
            page: view.page(),
            meta_event: sse("meta", &view.meta().to_string()).to_string(),
            run_dir: run_dir.to_path_buf(),
            clients: Mutex::new(Vec::new()),
            latest: Mutex::new(None),
            history: Mutex::new(Vec::new()),
            closing: Mutex::new(Vec::new()),
            counters: Counters::default(),
        });
        let (tx, rx) = sync_channel::<HubMsg>(FEED_QUEUE);
        let hub = {
            let shared = shared.clone();
            let view = view.clone();
            std::thread::Builder::new()
                .name("live-hub".into())
                .spawn(move || hub(rx, &view, &shared))?
        };
        let accept = {
            let server = server.clone();
            let shared = shared.clone();
            std::thread::Builder::new()
                .name("live-http".into())
                .spawn(move || {
                    // each request on its own thread: a browser slow to take the page or the
                    // report holds up no one else (at most MAX_REQUESTS at once)
                    let busy = Arc::new(AtomicUsize::new(0));
                    for req in server.incoming_requests() {
                        if busy.load(Ordering::Relaxed) >= MAX_REQUESTS {
                            let _ = req.respond(
                                tiny_http::Response::from_string("busy").with_status_code(503),
                            );
                            continue;
                        }
                        busy.fetch_add(1, Ordering::Relaxed);
                        let (sh, b) = (shared.clone(), busy.clone());
                        let spawned = std::thread::Builder::new()
                            .name("live-request".into())
                            .spawn(move || {
                                serve(req, &sh);
                                b.fetch_sub(1, Ordering::Relaxed);
                            });
                        if spawned.is_err() {
                            busy.fetch_sub(1, Ordering::Relaxed);
                        }
                    }
                })?
        };
        Ok(Self {
            server,
            feed: Some(LiveFeed {
                tx,
                shared: shared.clone(),
            }),
            shared,
            accept: Some(accept),
            hub: Some(hub),
            url,
        })
    }

    pub fn feed(&self) -> LiveFeed {
        self.feed
            .clone()
            .expect("the feed lives as long as the server")
    }

    /// A closing event, after every frame offered before it.
    fn broadcast(&self, event: Arc<str>) {
        if let Some(f) = &self.feed {
            let _ = f.tx.send(HubMsg::Closing(event));
        }
    }

    /// The run ended at `tick`: every browser is told.
    pub fn ended(&self, tick: u64, interrupted: bool) {
        self.broadcast(sse(
            "end",
            &json!({ "tick": tick, "interrupted": interrupted }).to_string(),
        ));
    }

    /// `report.html` exists: browsers get a link to it.
    pub fn report_ready(&self) {
        if self.shared.run_dir.join("report.html").is_file() {
            self.broadcast(sse("report", &json!({ "href": "report.html" }).to_string()));
        }
    }

    /// Summary line of the counters.
    pub fn summary(&self) -> String {
        let c = &self.shared.counters;
        format!(
            "live view: {} frames offered, {} dropped before the server (it was behind), {} \
             dropped for browsers that were behind (largest browser queue {} of {CLIENT_QUEUE}); \
             {} browser connection(s)",
            c.offered.load(Ordering::Relaxed),
            c.dropped_feed.load(Ordering::Relaxed),
            c.dropped_clients.load(Ordering::Relaxed),
            c.max_queued.load(Ordering::Relaxed),
            c.clients_total.load(Ordering::Relaxed),
        )
    }

    /// Keep serving up to `seconds` while a browser is connected (or until `stop`).
    pub fn linger(&self, seconds: f64, stop: &dyn Fn() -> bool) {
        let until = Instant::now() + Duration::from_secs_f64(seconds);
        let mut said = false;
        while Instant::now() < until
            && !stop()
            && self.shared.counters.connected.load(Ordering::Relaxed) > 0
        {
            if !said {
                console::note(format_args!(
                    "live view: a browser is still watching; serving {} for up to {seconds:.0} s \
                     (Ctrl-C to leave now)",
                    self.url
                ));
                said = true;
            }
            std::thread::sleep(Duration::from_millis(100));
        }
    }
}

impl Drop for LiveServer {
    fn drop(&mut self) {
        self.feed = None; // the hub ends when every feed is gone
        self.server.unblock();
        if let Some(a) = self.accept.take() {
            let _ = a.join();
        }
        if let Some(h) = self.hub.take() {
            // feeds cloned into a relay are dropped before the server by its owner
            let _ = h.join();
        }
        // browsers' writers end once they have written what is queued (the `end` and `report`
        // events) and their queues' senders are gone; a browser that does not read is not
        // waited for more than a second
        self.shared
            .clients
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .clear();
        let t = Instant::now();
        while self.shared.counters.connected.load(Ordering::Relaxed) > 0
            && t.elapsed() < Duration::from_secs(1)
        {
            std::thread::sleep(Duration::from_millis(10));
        }
    }
}

/// Frames → events → every browser's queue.
fn hub(rx: Receiver<HubMsg>, view: &LiveView, shared: &Shared) {
    while let Ok(msg) = rx.recv() {
        let f = match msg {
            HubMsg::Frame(f) => f,
            HubMsg::Closing(event) => {
                let mut clients = shared.clients.lock().unwrap_or_else(|p| p.into_inner());
                shared
                    .closing
                    .lock()
                    .unwrap_or_else(|p| p.into_inner())
                    .push(event.clone());
                send_to(shared, &mut clients, &event);
                continue;
            }
        };
        let frame = view.frame(&f);
        let event = sse("frame", &frame.to_string());
        // under the clients' lock: a browser registering now gets this frame exactly once
        let mut clients = shared.clients.lock().unwrap_or_else(|p| p.into_inner());
        *shared.latest.lock().unwrap_or_else(|p| p.into_inner()) = Some(event.clone());
        {
            let mut h = shared.history.lock().unwrap_or_else(|p| p.into_inner());
            if h.len() >= HISTORY {
                let last = h.pop();
                let mut k = 0;
                h.retain(|_| {
                    k += 1;
                    k % 2 == 1
                });
                h.extend(last);
            }
            h.push(json!({ "tick": frame["tick"], "m": frame["m"] }));
        }
        send_to(shared, &mut clients, &event);
    }
}

fn send_to(shared: &Shared, clients: &mut Vec<Client>, event: &Arc<str>) {
    let c = &shared.counters;
    clients.retain(|cl| {
        // counted before the send, so that the writer's decrement always comes after
        let d = cl.depth.fetch_add(1, Ordering::Relaxed).saturating_add(1);
        match cl.tx.try_send(event.clone()) {
            Ok(()) => {
                c.max_queued.fetch_max(d, Ordering::Relaxed);
                c.queued.fetch_add(1, Ordering::Relaxed);
                true
            }
            Err(e) => {
                cl.depth.fetch_sub(1, Ordering::Relaxed);
                match e {
                    TrySendError::Full(_) => {
                        c.dropped_clients.fetch_add(1, Ordering::Relaxed);
                        true
                    }
                    TrySendError::Disconnected(_) => false,
                }
            }
        }
    });
}

fn header(name: &str, value: &str) -> tiny_http::Header {
    tiny_http::Header::from_bytes(name.as_bytes(), value.as_bytes()).expect("a valid header")
}

fn serve(req: tiny_http::Request, shared: &Arc<Shared>) {
    use tiny_http::{Method, Response};
    if *req.method() != Method::Get && *req.method() != Method::Head {
        let _ = req.respond(Response::from_string("only GET").with_status_code(405));
        return;
    }
    let path = req.url().split('?').next().unwrap_or("/").to_string();
    match path.as_str() {
        "/" | "/index.html" => {
            let _ = req.respond(
                Response::from_string(shared.page.clone())
                    .with_header(header("Content-Type", "text/html; charset=utf-8"))
                    .with_header(header("Cache-Control", "no-store")),
            );
        }
        "/events" => stream(req, shared),
        "/stats" => {
            let c = &shared.counters;
            let body = json!({
                "frames_offered": c.offered.load(Ordering::Relaxed),
                "frames_dropped_feed": c.dropped_feed.load(Ordering::Relaxed),
                "events_queued": c.queued.load(Ordering::Relaxed),
                "events_dropped_clients": c.dropped_clients.load(Ordering::Relaxed),
                "clients_connected": c.connected.load(Ordering::Relaxed),
                "clients_total": c.clients_total.load(Ordering::Relaxed),
                "client_queue_bound": CLIENT_QUEUE,
                "max_client_queue": c.max_queued.load(Ordering::Relaxed),
            });
            let _ = req.respond(
                Response::from_string(body.to_string())
                    .with_header(header("Content-Type", "application/json")),
            );
        }
        "/report.html" => match std::fs::read(shared.run_dir.join("report.html")) {
            Ok(bytes) => {
                let _ = req.respond(
                    Response::from_data(bytes)
                        .with_header(header("Content-Type", "text/html; charset=utf-8")),
                );
            }
            Err(_) => {
                let _ = req.respond(
                    Response::from_string("report.html is not written yet (the run is going on)")
                        .with_status_code(404),
                );
            }
        },
        _ => {
            let _ = req.respond(Response::from_string("not found").with_status_code(404));
        }
    }
}

/// One browser's event stream, on its own thread: the response head (status line and three
/// headers; tiny_http parsed the request), then every event of its queue, flushed one by one.
fn stream(req: tiny_http::Request, shared: &Arc<Shared>) {
    let c = &shared.counters;
    if c.connected.load(Ordering::Relaxed) >= MAX_CLIENTS {
        let _ = req.respond(
            tiny_http::Response::from_string("too many live viewers").with_status_code(503),
        );
        return;
    }
    let (tx, rx) = sync_channel::<Arc<str>>(CLIENT_QUEUE);
    let depth = Arc::new(AtomicUsize::new(0));
    let mut first: Vec<Arc<str>> = Vec::new();
    {
        // registered under the lock, so no event falls between `latest` and the queue
        let mut clients = shared.clients.lock().unwrap_or_else(|p| p.into_inner());
        let history = shared.history.lock().unwrap_or_else(|p| p.into_inner());
        if !history.is_empty() {
            first.push(sse(
                "history",
                &serde_json::Value::from(history.clone()).to_string(),
            ));
        }
        drop(history);
        first.extend(
            shared
                .latest
                .lock()
                .unwrap_or_else(|p| p.into_inner())
                .iter()
                .cloned(),
        );
        first.extend(
            shared
                .closing
                .lock()
                .unwrap_or_else(|p| p.into_inner())
                .iter()
                .cloned(),
        );
        clients.push(Client {
            tx,
            depth: depth.clone(),
        });
    }
    c.connected.fetch_add(1, Ordering::Relaxed);
    c.clients_total.fetch_add(1, Ordering::Relaxed);
    let shared = shared.clone();
    let spawned = std::thread::Builder::new()
        .name("live-client".into())
        .spawn(move || {
            let mut w = req.into_writer();
            let head = "HTTP/1.1 200 OK\r\nContent-Type: text/event-stream\r\n\
                        Cache-Control: no-store\r\nConnection: close\r\n\r\n";
            let ok = w.write_all(head.as_bytes()).is_ok()
                && w.write_all(shared.meta_event.as_bytes()).is_ok()
                && first.iter().all(|e| w.write_all(e.as_bytes()).is_ok())
                && w.flush().is_ok();
            if ok {
                loop {
                    // a comment line every second when idle: a closed browser shows up as a
                    // failed write, and `connected` counts only the browsers still there
                    let e: Arc<str> = match rx.recv_timeout(Duration::from_secs(1)) {
                        Ok(e) => {
                            depth.fetch_sub(1, Ordering::Relaxed);
                            e
                        }
                        Err(RecvTimeoutError::Timeout) => Arc::from(": ping\n\n"),
                        Err(RecvTimeoutError::Disconnected) => break,
                    };
                    if w.write_all(e.as_bytes()).is_err() || w.flush().is_err() {
                        break;
                    }
                }
            }
            shared.counters.connected.fetch_sub(1, Ordering::Relaxed);
        });
    if spawned.is_err() {
        c.connected.fetch_sub(1, Ordering::Relaxed);
    }
}

/// `run` and `watch`: frames from the world's `swarmseg/live` service into `feed`, on a
/// thread, until `stop`; it drops its iceoryx2 node before it returns (join it before the
/// run's shared memory is removed).
pub fn relay(info: RunInfo, feed: LiveFeed, stop: Arc<AtomicBool>, who: &str) -> JoinHandle<()> {
    let who = who.to_string();
    std::thread::spawn(move || {
        let mut sub = None;
        let mut last_try: Option<Instant> = None;
        loop {
            let stopping = stop.load(Ordering::Relaxed);
            // only a live run is opened: a node made after the run's shared memory was removed
            // would leave files behind
            if sub.is_none()
                && !stopping
                && last_try.is_none_or(|t| t.elapsed() > Duration::from_millis(50))
                && info.is_live()
            {
                last_try = Some(Instant::now());
                match LiveSubscriber::open(&info, &who) {
                    Ok(s) => sub = Some(s),
                    Err(e) => tracing::debug!("live subscriber not open yet: {e}"),
                }
            }
            if let Some(s) = sub.as_mut() {
                match s.receive::<LiveFrame>() {
                    Ok(frames) => frames.into_iter().for_each(|f| feed.offer(f)),
                    Err(e) => {
                        tracing::warn!("live view: {e}");
                        sub = None;
                    }
                }
            }
            if stopping {
                return;
            }
            std::thread::sleep(Duration::from_millis(10));
        }
    })
}

/// The view of a scenario (its resolved TOML, its controller's columns, its `[bridge]` robots
/// until the first frame says which bodies a bridge owns).
pub fn view_of(
    scenario: &swarmseg_world::Scenario,
    dir: &Path,
    label: &str,
) -> anyhow::Result<LiveView> {
    let bridged = scenario
        .bridge
        .as_ref()
        .map(|b| b.robots.clone())
        .unwrap_or_default();
    Ok(LiveView::new(
        &scenario.file.to_toml(),
        &dir.join("scenario.toml"),
        scenario.controller.info().columns,
        bridged,
        label,
    )?)
}

/// Start the live view when `--live` was given; prints its address. `flag`: the flag that
/// gave the port, for errors.
pub fn start(
    flag: &str,
    args: &LiveArgs,
    scenario: &swarmseg_world::Scenario,
    dir: &Path,
    label: &str,
) -> anyhow::Result<Option<LiveServer>> {
    let Some(addr) = args.addr()? else {
        return Ok(None);
    };
    let server = LiveServer::start(addr, flag, &view_of(scenario, dir, label)?, dir)?;
    if !addr.ip().is_loopback() {
        console::note(format_args!(
            "warning: the live view listens on {}, not on loopback: every robot's position \
             and the run's report are open to anyone who can reach it, without authentication",
            server.url
        ));
    }
    console::note(format_args!("live view: {}", server.url));
    Ok(Some(server))
}
