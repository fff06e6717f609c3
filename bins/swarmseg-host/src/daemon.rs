//! `swarmseg host --name NAME`: the daemon of one robot machine (docs/multihost.md).
//!
//! It holds a Zenoh liveliness token `swarmseg/hosts/NAME/PROTOCOL/CORES` and a queryable
//! `swarmseg/host/NAME/spawn`. A run's uplink asks there for some robots; the daemon answers
//! with their pids (or a refusal that says why), spawns them on this machine under a run
//! registry and iceoryx2 prefix of its own, and serves the run in a thread: the world's batch
//! of each tick fanned out to the robots' observation services, their actions gathered into
//! one batch back. One run at a time; a second request while busy is refused.

use crate::janitor::start_time;
use crate::proto::{SpawnReply, SpawnRequest, ZenohArgs};
use anyhow::{Context, anyhow, bail};
use std::collections::BTreeSet;
use std::io::Write;
use std::os::unix::process::CommandExt;
use std::path::PathBuf;
use std::process::{Child, ChildStdin, Command, Stdio};
use std::sync::mpsc::{self, Receiver, RecvTimeoutError, Sender};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use swarmseg_ipc::registry::RunInfo;
use swarmseg_ipc::remote::{GatewayDown, GatewayUp};
use swarmseg_ipc::wire::{self, Batch, Frame, Header, Kind, RobotsLost};
use swarmseg_net::keys;
use swarmseg_net::zenoh::Wait;
use swarmseg_net::zenoh::sample::SampleKind;
use swarmseg_runtime::cli::{self, Interrupt};
use swarmseg_runtime::console;

#[derive(clap::Args, Debug)]
pub struct DaemonArgs {
    /// This host's name in `swarmseg run --hosts NAME…` (letters, digits, '-', '_').
    #[arg(long)]
    pub name: String,
    #[command(flatten)]
    pub zenoh: ZenohArgs,
    /// The robot binary to spawn (default: swarmseg-robot next to this binary).
    #[arg(long)]
    pub robot_bin: Option<PathBuf>,
    /// Registry and scratch directory of this host's runs (default:
    /// $SWARMSEG_RUNTIME_DIR/host-NAME, i.e. /tmp/swarmseg-UID/host-NAME).
    #[arg(long)]
    pub runtime_dir: Option<PathBuf>,
}

/// Robots get this long after Stop (they leave within 200 ms) before they are killed.
const GRACE: Duration = Duration::from_secs(3);

/// The janitor's pipe: `+PID START` / `-PID` lines (see `janitor.rs`).
#[derive(Clone)]
struct JanitorPipe(Arc<Mutex<ChildStdin>>);

impl JanitorPipe {
    fn add(&self, pid: u32) {
        if let (Some(t), Ok(mut w)) = (start_time(pid), self.0.lock()) {
            let _ = writeln!(w, "+{pid} {t}");
        }
    }
    fn remove(&self, pid: u32) {
        if let Ok(mut w) = self.0.lock() {
            let _ = writeln!(w, "-{pid}");
        }
    }
}

pub fn run(a: DaemonArgs) -> anyhow::Result<()> {
    swarmseg_net::check_host_name(&a.name).map_err(|e| anyhow!("--name: {e}"))?;
    let rt_dir = a
        .runtime_dir
        .clone()
        .unwrap_or_else(|| swarmseg_ipc::registry::runtime_dir().join(format!("host-{}", a.name)));
    std::fs::create_dir_all(&rt_dir).with_context(|| format!("creating {}", rt_dir.display()))?;
    // SAFETY: no other thread exists yet (zenoh and ctrlc start theirs below); the robots and
    // the janitor inherit it and find this host's registry through it.
    unsafe { std::env::set_var("SWARMSEG_RUNTIME_DIR", &rt_dir) };
    let robot_bin = match &a.robot_bin {
        Some(p) => p.clone(),
        None => {
            let exe = std::env::current_exe().context("locating swarmseg-host")?;
            exe.with_file_name("swarmseg-robot")
        }
    };
    if !robot_bin.exists() {
        bail!(
            "the robot binary {} does not exist (build it: cargo build --release -p swarmseg; \
             or pass --robot-bin)",
            robot_bin.display()
        );
    }
    let interrupt = Interrupt::install().context("installing the signal handler")?;
    let mut janitor = Command::new(std::env::current_exe()?)
        .args(["janitor", "--daemon-pid", &std::process::id().to_string()])
        .stdin(Stdio::piped())
        .stdout(Stdio::null())
        .process_group(0)
        .spawn()
        .context("starting the janitor")?;
    let pipe = JanitorPipe(Arc::new(Mutex::new(
        janitor.stdin.take().context("janitor stdin")?,
    )));
    let endpoints = a.zenoh.endpoints()?;
    let session = swarmseg_net::open(&endpoints)?;
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    let _token = session
        .liveliness()
        .declare_token(keys::host_token(&a.name, wire::PROTOCOL_VERSION, cores))
        .wait()
        .map_err(|e| anyhow!("declaring this host's liveliness token: {e}"))?;
    let spawns = session
        .declare_queryable(keys::spawn(&a.name))
        .wait()
        .map_err(|e| anyhow!("declaring the spawn queryable: {e}"))?;
    console::note(format_args!(
        "host {} ready (protocol {}, {cores} cores; zenoh {} connect {:?} listen {:?}; pid {})",
        a.name,
        wire::PROTOCOL_VERSION,
        endpoints.mode,
        endpoints.connect,
        endpoints.listen,
        std::process::id()
    ));
    println!("READY");
    let _ = std::io::stdout().flush();
    let busy: Arc<Mutex<Option<String>>> = Arc::new(Mutex::new(None));
    let mut serving: Option<std::thread::JoinHandle<()>> = None;
    while !interrupt.is_set() {
        let q = match spawns.recv_timeout(Duration::from_millis(100)) {
            Ok(Some(q)) => q,
            Ok(None) => continue,
            Err(e) => bail!("the spawn queryable closed: {e}"),
        };
        // the version first: a request of another version may not parse as this one's
        let bytes = q.payload().map(|p| p.to_bytes().into_owned());
        let protocol = bytes
            .as_deref()
            .and_then(|b| serde_json::from_slice::<serde_json::Value>(b).ok())
            .and_then(|v| v.get("protocol").and_then(|p| p.as_u64()));
        if let Some(p) = protocol
            && p != u64::from(wire::PROTOCOL_VERSION)
        {
            let msg = format!(
                "host {} speaks swarmseg protocol {}, the run {p}: run the same swarmseg on \
                 every machine",
                a.name,
                wire::PROTOCOL_VERSION
            );
            console::error(None, &msg);
            let _ = q.reply_err(msg).wait();
            continue;
        }
        let req: Result<SpawnRequest, String> = bytes
            .ok_or_else(|| "a spawn request without a payload".to_string())
            .and_then(|b| serde_json::from_slice(&b).map_err(|e| format!("spawn request: {e}")));
        let req = match req {
            Ok(r) => r,
            Err(e) => {
                let _ = q.reply_err(e).wait();
                continue;
            }
        };
        if req.protocol != wire::PROTOCOL_VERSION {
            let msg = format!(
                "host {} speaks swarmseg protocol {}, the run {}: run the same swarmseg on \
                 every machine",
                a.name,
                wire::PROTOCOL_VERSION,
                req.protocol
            );
            console::error(None, &msg);
            let _ = q.reply_err(msg).wait();
            continue;
        }
        if let Some(run) = busy.lock().map_err(|_| anyhow!("lock"))?.clone() {
            let msg = format!(
                "host {} is busy with run {run}: refused run {} (a host serves one run at a \
                 time)",
                a.name, req.run_id
            );
            console::note(&msg);
            let _ = q.reply_err(msg).wait();
            continue;
        }
        if let Some(h) = serving.take() {
            let _ = h.join();
        }
        *busy.lock().map_err(|_| anyhow!("lock"))? = Some(req.run_id.clone());
        let ctx = RunCtx {
            session: session.clone(),
            host: a.name.clone(),
            robot_bin: robot_bin.clone(),
            rt_dir: rt_dir.clone(),
            janitor: pipe.clone(),
            interrupt: interrupt.clone(),
            cores,
        };
        let busy2 = busy.clone();
        serving = Some(std::thread::spawn(move || {
            let run_id = req.run_id.clone();
            if let Err(e) = serve_run(&ctx, req, q) {
                console::error(None, format_args!("host {}: run {run_id}: {e:#}", ctx.host));
            }
            if let Ok(mut b) = busy2.lock() {
                *b = None;
            }
        }));
    }
    if let Some(h) = serving.take() {
        let _ = h.join();
    }
    drop(pipe);
    let _ = janitor.wait();
    Ok(())
}

struct RunCtx {
    session: swarmseg_net::zenoh::Session,
    host: String,
    robot_bin: PathBuf,
    rt_dir: PathBuf,
    janitor: JanitorPipe,
    interrupt: Interrupt,
    cores: usize,
}

/// What the down thread forwarded: the robots whose answers the up side now waits for.
enum Sent {
    Tick { key: Key, robots: BTreeSet<u32> },
    Stop,
}

fn stop_batch(tag: u64, robots: &[u32]) -> Batch {
    robots
        .iter()
        .map(|&r| Frame {
            header: own_header(tag, r, Kind::Stop, 0),
            body: Vec::new(),
        })
        .collect()
}

/// One run on this host, start to clean-up.
fn serve_run(
    ctx: &RunCtx,
    req: SpawnRequest,
    query: swarmseg_net::zenoh::query::Query,
) -> anyhow::Result<()> {
    let prefix = RunInfo::host_prefix(&ctx.host, &req.run_id);
    let run_dir = ctx.rt_dir.join("runs").join(&req.run_id);
    let setup = || -> anyhow::Result<RunInfo> {
        std::fs::create_dir_all(&run_dir)?;
        std::fs::write(run_dir.join("scenario.toml"), &req.scenario_toml)?;
        let me = std::process::id();
        let info = RunInfo {
            run_id: req.run_id.clone(),
            prefix: prefix.clone(),
            run_dir: run_dir.clone(),
            robots: req.n_robots,
            launcher_pid: me,
            world_pid: Some(me),
            robot_timeout: req.robot_timeout,
            remote_robots: Vec::new(),
        };
        info.write()?;
        Ok(info)
    };
    let info = match setup() {
        Ok(i) => i,
        Err(e) => {
            let _ = query.reply_err(format!("host {}: {e:#}", ctx.host)).wait();
            return Err(e);
        }
    };
    let result = serve_with(ctx, &req, &info, query);
    // clean-up whatever happened: this run's shared memory, registry entry and scratch
    let _ = swarmseg_ipc::services::clean_prefix(&prefix, true);
    info.remove();
    let _ = std::fs::remove_dir_all(&run_dir);
    result
}

fn serve_with(
    ctx: &RunCtx,
    req: &SpawnRequest,
    info: &RunInfo,
    query: swarmseg_net::zenoh::query::Query,
) -> anyhow::Result<()> {
    let tag = wire::run_tag(&req.run_id);
    let lockstep = req.mode == "lockstep";
    // the world's batches, from zenoh's thread to the down thread
    let (down_tx, down_rx) = mpsc::channel::<Vec<u8>>();
    let tx = down_tx.clone();
    let down_sub = ctx
        .session
        .declare_subscriber(keys::down(&req.run_id, &ctx.host))
        .callback(move |s| {
            let _ = tx.send(s.payload().to_bytes().into_owned());
        })
        .wait()
        .map_err(|e| anyhow!("subscribing to the world's batches: {e}"))?;
    let up_pub = ctx
        .session
        .declare_publisher(keys::up(&req.run_id, &ctx.host))
        .congestion_control(swarmseg_net::congestion(lockstep))
        .wait()
        .map_err(|e| anyhow!("declaring the host's publisher: {e}"))?;
    // the uplink's token: when it goes (or never shows), the run is over for this host
    let (uplink_tx, uplink_rx) = mpsc::channel::<bool>();
    let _uplink_watch = ctx
        .session
        .liveliness()
        .declare_subscriber(keys::uplink(&req.run_id))
        .history(true)
        .callback(move |s| {
            let _ = uplink_tx.send(s.kind() == SampleKind::Put);
        })
        .wait()
        .map_err(|e| anyhow!("watching the uplink: {e}"))?;

    let (sent_tx, sent_rx) = mpsc::channel::<Sent>();
    let (ready_tx, ready_rx) = mpsc::channel::<Result<(), String>>();
    let down_info = info.clone();
    let robots = req.robots.clone();
    let down = std::thread::spawn(move || {
        down_thread(&down_info, &robots, &down_rx, &sent_tx, &ready_tx);
    });
    let ready = match ready_rx.recv() {
        Ok(r) => r,
        Err(_) => Err("the gateway thread ended before it was ready".to_string()),
    };
    if let Err(e) = ready {
        let _ = query.reply_err(format!("host {}: {e}", ctx.host)).wait();
        drop(down_sub);
        drop(down_tx);
        let _ = down.join();
        bail!("{e}");
    }
    let mut robots = Robots {
        ctx,
        children: Vec::new(),
    };
    let mut query = Some(query);
    let result = (|| -> anyhow::Result<()> {
        let mut up = GatewayUp::create(info)?;
        for &r in &req.robots {
            let child = Command::new(&ctx.robot_bin)
                .args(["--run", &req.run_id, "--robot", &r.to_string()])
                .stdin(Stdio::null())
                .stdout(Stdio::null())
                .process_group(0)
                .spawn()
                .with_context(|| format!("spawning {}", ctx.robot_bin.display()))?;
            ctx.janitor.add(child.id());
            robots.children.push((r, child));
        }
        let reply = SpawnReply {
            pids: robots.children.iter().map(|(r, c)| (*r, c.id())).collect(),
            cores: ctx.cores,
        };
        let q = query.take().expect("answered once");
        q.reply(q.key_expr().clone(), serde_json::to_vec(&reply)?)
            .wait()
            .map_err(|e| anyhow!("answering the spawn request: {e}"))?;
        // the final reply goes when the query does: the uplink's request ends here
        drop(q);
        console::note(format_args!(
            "host {}: run {} — robots {:?} spawned",
            ctx.host, req.run_id, req.robots
        ));
        relay(
            ctx,
            req,
            &mut up,
            &mut robots,
            &up_pub,
            &sent_rx,
            &uplink_rx,
            &down_tx,
        )
    })();
    if let Err(e) = &result {
        // not answered yet: say why
        if let Some(q) = query.take() {
            let _ = q.reply_err(format!("host {}: {e:#}", ctx.host)).wait();
        }
        let _ = down_tx.send(encode_batch(&stop_batch(tag, &req.robots)));
    }
    robots.reap();
    drop(down_sub);
    drop(down_tx);
    let _ = down.join();
    console::note(format_args!(
        "host {}: run {} over, robots reaped",
        ctx.host, req.run_id
    ));
    result
}

/// This run's robot processes: reaped on every path out (a guard, so an error cannot leave
/// one running: their "world", the daemon, would still be alive).
struct Robots<'a> {
    ctx: &'a RunCtx,
    children: Vec<(u32, Child)>,
}

impl Robots<'_> {
    /// Kill what still runs, reap everything, tell the janitor.
    fn reap(&mut self) {
        for (_, c) in self.children.iter_mut() {
            if matches!(c.try_wait(), Ok(None)) {
                cli::signal(c.id(), libc::SIGKILL);
            }
        }
        for (_, mut c) in self.children.drain(..) {
            let _ = c.wait();
            self.ctx.janitor.remove(c.id());
        }
    }
}

impl Drop for Robots<'_> {
    fn drop(&mut self) {
        self.reap();
    }
}

/// What one answer answers: (tick, round, is a communication round).
type Key = (u64, u32, bool);

fn key_of(h: &Header) -> Option<Key> {
    match Kind::from_u32(h.kind)? {
        Kind::Observation | Kind::Action => Some((h.tick, 0, false)),
        Kind::RoundObservation | Kind::RoundAction => Some((h.tick, h.round, true)),
        _ => None,
    }
}

/// The up side of a run: the robots' answers gathered into one batch per tick (or round),
/// sent when every robot that got an observation of it has answered (or, in lockstep, after
/// the robot timeout; in real time after a short window, so one slow robot does not hold the
/// others' answers past the world's deadline).
#[allow(clippy::too_many_arguments)]
fn relay(
    ctx: &RunCtx,
    req: &SpawnRequest,
    up: &mut GatewayUp,
    robots: &mut Robots<'_>,
    up_pub: &swarmseg_net::zenoh::pubsub::Publisher<'_>,
    sent_rx: &Receiver<Sent>,
    uplink_rx: &Receiver<bool>,
    down_tx: &Sender<Vec<u8>>,
) -> anyhow::Result<()> {
    let tag = wire::run_tag(&req.run_id);
    let put = |b: &Batch| -> anyhow::Result<()> {
        up_pub
            .put(encode_batch(b))
            .wait()
            .map_err(|e| anyhow!("sending a batch to the world: {e}"))
    };
    let flush_wait = if req.mode == "lockstep" {
        Duration::from_secs_f64(req.robot_timeout)
    } else {
        Duration::from_secs_f64(1.0 / req.rate / 4.0).min(Duration::from_millis(5))
    };
    let started = Instant::now();
    let mut uplink_seen = false;
    let mut hellos: Batch = Vec::new();
    let mut said_hello: BTreeSet<u32> = BTreeSet::new();
    let mut hellos_sent = false;
    let mut frames: Batch = Vec::new();
    let mut out: Batch = Vec::new();
    let mut current: Option<Key> = None;
    let mut pending: BTreeSet<u32> = BTreeSet::new();
    let mut flush_at = Instant::now() + flush_wait;
    let mut stopping: Option<Instant> = None;
    let mut reported_dead: BTreeSet<u32> = BTreeSet::new();
    let mut last_child_check = Instant::now();
    loop {
        // the answers first, then what went down: every observation's record was sent before
        // the observation, so the records of everything answered here are in by now
        up.receive(|f| frames.push(f))?;
        while let Ok(s) = sent_rx.try_recv() {
            match s {
                Sent::Tick { key, robots } => {
                    if !out.is_empty() {
                        put(&out)?;
                        out.clear();
                    }
                    current = Some(key);
                    pending = robots;
                    flush_at = Instant::now() + flush_wait;
                }
                Sent::Stop => {
                    stopping.get_or_insert_with(Instant::now);
                }
            }
        }
        for f in frames.drain(..) {
            if f.header.kind == Kind::Hello as u32 {
                if said_hello.insert(f.header.robot) {
                    hellos.push(f);
                }
                continue;
            }
            if key_of(&f.header).is_some() && key_of(&f.header) == current {
                pending.remove(&f.header.robot);
            }
            out.push(f);
        }
        let mut gone = ctx.interrupt.is_set();
        while let Ok(up_now) = uplink_rx.try_recv() {
            uplink_seen |= up_now;
            gone |= !up_now;
        }
        // an uplink that never showed (it died before this host watched) ends the run too
        gone |= !uplink_seen && started.elapsed() > Duration::from_secs(10);
        if stopping.is_none() && gone {
            let _ = down_tx.send(encode_batch(&stop_batch(tag, &req.robots)));
            stopping = Some(Instant::now());
        }
        if !hellos_sent && said_hello.len() == req.robots.len() {
            put(&hellos)?;
            hellos_sent = true;
        }
        if !out.is_empty() && (pending.is_empty() || Instant::now() >= flush_at) {
            put(&out)?;
            out.clear();
        }
        if last_child_check.elapsed() > Duration::from_millis(50) {
            last_child_check = Instant::now();
            let mut dead = Vec::new();
            for (r, c) in robots.children.iter_mut() {
                if let Ok(Some(st)) = c.try_wait()
                    && stopping.is_none()
                    && reported_dead.insert(*r)
                {
                    dead.push((*r, st));
                }
            }
            for (r, st) in dead {
                // a robot that died mid-run fails at the world as a local one does
                let lost = RobotsLost {
                    host: ctx.host.clone(),
                    robots: vec![r],
                    whole_host: false,
                    reason: format!("robot process exited ({st})"),
                };
                let mut body = Vec::new();
                wire::encode(&lost, &mut body);
                put(&vec![Frame {
                    header: own_header(tag, r, Kind::RobotsLost, body.len()),
                    body,
                }])?;
            }
            if let Some(t) = stopping {
                let mut running = 0;
                for (_, c) in robots.children.iter_mut() {
                    if matches!(c.try_wait(), Ok(None)) {
                        running += 1;
                    }
                }
                if running == 0 || t.elapsed() > GRACE {
                    break;
                }
            }
        }
        let wait = if out.is_empty() {
            Duration::from_millis(20)
        } else {
            flush_at
                .saturating_duration_since(Instant::now())
                .min(Duration::from_millis(20))
        };
        up.wait(wait)?;
    }
    if !out.is_empty() {
        let _ = put(&out);
    }
    Ok(())
}

/// The header of a sample this host makes itself (a Stop for its robots, a lost robot).
fn own_header(tag: u64, robot: u32, kind: Kind, body_len: usize) -> Header {
    Header {
        run: tag,
        tick: u64::MAX,
        seq: 0,
        robot,
        kind: kind as u32,
        body_len: body_len as u32,
        round: 0,
    }
}

fn encode_batch(b: &Batch) -> Vec<u8> {
    let mut buf = Vec::new();
    wire::encode(b, &mut buf);
    buf
}

/// The down thread: the world's batches to the robots, each robot's observation on its own
/// service with its wake-up; `sent` hears which robots now owe an answer.
fn down_thread(
    info: &RunInfo,
    robots: &[u32],
    rx: &Receiver<Vec<u8>>,
    sent: &Sender<Sent>,
    ready: &Sender<Result<(), String>>,
) {
    let mut link = match GatewayDown::create(info, robots) {
        Ok(l) => l,
        Err(e) => {
            let _ = ready.send(Err(e.to_string()));
            return;
        }
    };
    let _ = ready.send(Ok(()));
    loop {
        let bytes = match rx.recv_timeout(Duration::from_millis(100)) {
            Ok(b) => b,
            Err(RecvTimeoutError::Timeout) => continue,
            Err(RecvTimeoutError::Disconnected) => return,
        };
        let batch = match wire::decode::<Batch>(&bytes) {
            Ok(b) => b,
            Err(e) => {
                tracing::warn!("an undecodable batch from the world: {e}");
                continue;
            }
        };
        let stop = batch.iter().any(|f| f.header.kind == Kind::Stop as u32);
        let key = batch.iter().find_map(|f| key_of(&f.header));
        let owed: BTreeSet<u32> = batch
            .iter()
            .filter(|f| key_of(&f.header).is_some())
            .map(|f| f.header.robot)
            .collect();
        let _ = match (stop, key) {
            (true, _) => sent.send(Sent::Stop),
            (false, Some(key)) => sent.send(Sent::Tick { key, robots: owed }),
            (false, None) => Ok(()),
        };
        if let Err(e) = link.update_connections().and_then(|_| link.forward(&batch)) {
            tracing::warn!("forwarding to the robots: {e}");
        }
        if stop {
            // keep the ports until the robots have read their Stop
            std::thread::sleep(Duration::from_millis(300));
            return;
        }
    }
}
