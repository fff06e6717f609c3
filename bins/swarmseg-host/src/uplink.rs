//! `swarmseg-host uplink`: the world's side of a multi-host run (docs/multihost.md). Started by
//! `swarmseg run --hosts` once the world is `READY`:
//!
//! 1. waits for every named host's liveliness token (refusing one of another protocol);
//! 2. asks each host for its robots (`swarmseg/host/NAME/spawn`);
//! 3. relays: each batch the world publishes on `swarmseg/uplink` is split by host and put on
//!    `swarmseg/run/RUN/host/NAME/down`; what a host puts on `…/up` is published on the
//!    world's action service (the hosts' hellos as the uplink's own, pid 0);
//! 4. when a host's token goes (its daemon died, or its link's lease ran out), tells the world
//!    its robots are lost; a host that comes back is refused for this run;
//! 5. at the end writes `hosts.json` in the run directory: which robot ran where, and the
//!    per-host round trips.

use crate::proto::{SpawnReply, SpawnRequest, ZenohArgs};
use anyhow::{Context, anyhow, bail};
use serde::Serialize;
use std::collections::{BTreeMap, HashMap};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::mpsc::{self, RecvTimeoutError};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use swarmseg_ipc::registry::RunInfo;
use swarmseg_ipc::remote::{UplinkDown, UplinkUp};
use swarmseg_ipc::wire::{self, Batch, Kind, RobotsLost};
use swarmseg_net::keys;
use swarmseg_net::zenoh::Wait;
use swarmseg_net::zenoh::sample::SampleKind;
use swarmseg_runtime::cli::Interrupt;
use swarmseg_runtime::console;
use swarmseg_runtime::world::LatenessHistogram;

#[derive(clap::Args, Debug)]
pub struct UplinkArgs {
    #[arg(long)]
    pub run: String,
    /// NAME=ID,ID,… : the robots host NAME runs (repeat per host).
    #[arg(long, required = true)]
    pub assign: Vec<String>,
    #[arg(long, default_value = "lockstep")]
    pub mode: String,
    #[arg(long, default_value_t = 50.0)]
    pub rate: f64,
    /// Seconds to wait for every host's token.
    #[arg(long, default_value_t = 15.0)]
    pub hosts_timeout: f64,
    #[command(flatten)]
    pub zenoh: ZenohArgs,
}

/// One host of the run, as `hosts.json` shows it.
#[derive(Debug, Serialize)]
struct HostRecord {
    name: String,
    robots: Vec<u32>,
    /// (robot, pid on that host).
    pids: Vec<(u32, u32)>,
    cores: usize,
    batches_down: u64,
    batches_up: u64,
    /// From a batch put down to the first answer of the same tick (round) coming up, ms.
    round_trip_ms_p50: f64,
    round_trip_ms_p99: f64,
    round_trips: u64,
    /// Why the host was lost, if it was.
    lost: Option<String>,
    /// The host's token came back after it was lost: refused for this run.
    refused_rejoin: bool,
    /// Its robots' hellos went to the world.
    #[serde(skip)]
    ready: bool,
}

fn parse_assign(items: &[String]) -> anyhow::Result<Vec<(String, Vec<u32>)>> {
    let mut out = Vec::new();
    for it in items {
        let (name, ids) = it
            .split_once('=')
            .ok_or_else(|| anyhow!("--assign {it:?}: must be NAME=ID,ID,…"))?;
        swarmseg_net::check_host_name(name).map_err(|e| anyhow!("--assign: {e}"))?;
        let ids = ids
            .split(',')
            .filter(|s| !s.is_empty())
            .map(|s| {
                s.parse::<u32>()
                    .map_err(|_| anyhow!("--assign {it:?}: {s:?} is not a robot id"))
            })
            .collect::<anyhow::Result<Vec<u32>>>()?;
        out.push((name.to_string(), ids));
    }
    Ok(out)
}

/// When the batch of (host, tick, round) went down: the start of its round trip.
type SentAt = Arc<Mutex<HashMap<(usize, u64, u32), Instant>>>;

enum Ev {
    Up(usize, Vec<u8>),
    HostUp(String, u32),
    HostDown(String),
}

pub fn run(a: UplinkArgs) -> anyhow::Result<()> {
    let interrupt = Interrupt::install().context("installing the signal handler")?;
    let hosts = parse_assign(&a.assign)?;
    let info = RunInfo::load(&a.run)?;
    let scenario_toml = std::fs::read_to_string(info.run_dir.join("scenario.toml"))
        .with_context(|| format!("reading {}", info.run_dir.join("scenario.toml").display()))?;
    let mut robot_host: HashMap<u32, usize> = HashMap::new();
    for (h, (_, ids)) in hosts.iter().enumerate() {
        for &r in ids {
            robot_host.insert(r, h);
        }
    }
    let session = swarmseg_net::open(&a.zenoh.endpoints()?)?;
    let _token = session
        .liveliness()
        .declare_token(keys::uplink(&a.run))
        .wait()
        .map_err(|e| anyhow!("declaring the uplink's token: {e}"))?;
    let (ev_tx, ev_rx) = mpsc::channel::<Ev>();
    let tx = ev_tx.clone();
    let _hosts_watch = session
        .liveliness()
        .declare_subscriber(keys::HOSTS)
        .history(true)
        .callback(move |s| {
            if let Some((name, proto, _)) = keys::parse_host_token(s.key_expr().as_str()) {
                let _ = tx.send(match s.kind() {
                    SampleKind::Put => Ev::HostUp(name, proto),
                    SampleKind::Delete => Ev::HostDown(name),
                });
            }
        })
        .wait()
        .map_err(|e| anyhow!("watching the hosts' tokens: {e}"))?;

    // 1. every host's token, of this protocol
    let t0 = Instant::now();
    let mut seen: BTreeMap<String, u32> = BTreeMap::new();
    let mut early_down: Vec<String> = Vec::new();
    while hosts.iter().any(|(n, _)| !seen.contains_key(n)) {
        if interrupt.is_set() {
            bail!("interrupted while waiting for the hosts");
        }
        if t0.elapsed().as_secs_f64() > a.hosts_timeout {
            let missing: Vec<&str> = hosts
                .iter()
                .map(|(n, _)| n.as_str())
                .filter(|n| !seen.contains_key(*n))
                .collect();
            bail!(
                "hosts {missing:?} did not announce themselves within --hosts-timeout = {} s \
                 (seen: {:?}); is `swarmseg host --name NAME` running there, and can this \
                 machine reach it (--zenoh-connect / --zenoh-listen)?",
                a.hosts_timeout,
                seen.keys().collect::<Vec<_>>()
            );
        }
        match ev_rx.recv_timeout(Duration::from_millis(100)) {
            Ok(Ev::HostUp(n, p)) => {
                seen.insert(n, p);
            }
            Ok(Ev::HostDown(n)) => {
                seen.remove(&n);
                early_down.push(n);
            }
            Ok(Ev::Up(..)) | Err(RecvTimeoutError::Timeout) => {}
            Err(RecvTimeoutError::Disconnected) => bail!("the zenoh session closed"),
        }
    }
    for (n, _) in &hosts {
        let p = seen[n];
        if p != wire::PROTOCOL_VERSION {
            bail!(
                "host {n} speaks swarmseg protocol {p}, this run {}: run the same swarmseg on \
                 every machine",
                wire::PROTOCOL_VERSION
            );
        }
    }

    // the world's batches are read from before any robot says hello
    let sent_at: SentAt = Default::default();
    let stop_seen = Arc::new(AtomicBool::new(false));
    let downs: Arc<Vec<AtomicU64>> = Arc::new(hosts.iter().map(|_| AtomicU64::new(0)).collect());
    let mut publishers = Vec::new();
    for (n, _) in &hosts {
        publishers.push(
            session
                .declare_publisher(keys::down(&a.run, n))
                .congestion_control(swarmseg_net::congestion(a.mode == "lockstep"))
                .wait()
                .map_err(|e| anyhow!("declaring the publisher to host {n}: {e}"))?,
        );
    }
    let mut up_subs = Vec::new();
    for (h, (n, _)) in hosts.iter().enumerate() {
        let tx = ev_tx.clone();
        up_subs.push(
            session
                .declare_subscriber(keys::up(&a.run, n))
                .callback(move |s| {
                    let _ = tx.send(Ev::Up(h, s.payload().to_bytes().into_owned()));
                })
                .wait()
                .map_err(|e| anyhow!("subscribing to host {n}: {e}"))?,
        );
    }
    let (ready_tx, ready_rx) = mpsc::channel::<Result<(), String>>();
    let down_thread = {
        let info = info.clone();
        let (sent_at, stop_seen, downs, interrupt) = (
            sent_at.clone(),
            stop_seen.clone(),
            downs.clone(),
            interrupt.clone(),
        );
        let robot_host = robot_host.clone();
        let n_hosts = hosts.len();
        std::thread::spawn(move || -> anyhow::Result<()> {
            let mut link = match UplinkDown::connect(&info) {
                Ok(l) => {
                    let _ = ready_tx.send(Ok(()));
                    l
                }
                Err(e) => {
                    let _ = ready_tx.send(Err(e.to_string()));
                    return Ok(());
                }
            };
            let mut per_host: Vec<Batch> = vec![Vec::new(); n_hosts];
            let mut buf = Vec::new();
            while !interrupt.is_set() && !stop_seen.load(Ordering::Relaxed) {
                link.wait(Duration::from_millis(100))?;
                let mut batches = Vec::new();
                link.receive(|b| batches.push(b))?;
                for b in batches {
                    for f in b {
                        if f.header.kind == Kind::Stop as u32 {
                            stop_seen.store(true, Ordering::Relaxed);
                        }
                        if let Some(&h) = robot_host.get(&f.header.robot) {
                            per_host[h].push(f);
                        }
                    }
                    for (h, batch) in per_host.iter_mut().enumerate() {
                        if batch.is_empty() {
                            continue;
                        }
                        let (tick, round) = (batch[0].header.tick, batch[0].header.round);
                        wire::encode(&*batch, &mut buf);
                        batch.clear();
                        if let Ok(mut m) = sent_at.lock() {
                            if m.len() > 100_000 {
                                m.clear();
                            }
                            m.insert((h, tick, round), Instant::now());
                        }
                        if let Err(e) = publishers[h].put(buf.clone()).wait() {
                            tracing::warn!("putting a batch to host {h}: {e}");
                        }
                        downs[h].fetch_add(1, Ordering::Relaxed);
                    }
                }
            }
            Ok(())
        })
    };
    match ready_rx.recv() {
        Ok(Ok(())) => {}
        Ok(Err(e)) => bail!("opening the world's uplink service: {e}"),
        Err(_) => bail!("the uplink's down thread ended before it was ready"),
    }

    // 2. each host takes its robots
    let mut records: Vec<HostRecord> = Vec::new();
    for (n, ids) in &hosts {
        let req = SpawnRequest {
            protocol: wire::PROTOCOL_VERSION,
            run_id: a.run.clone(),
            host: n.clone(),
            robots: ids.clone(),
            n_robots: info.robots,
            scenario_toml: scenario_toml.clone(),
            robot_timeout: info.robot_timeout,
            mode: a.mode.clone(),
            rate: a.rate,
        };
        let asked = Instant::now();
        let replies = session
            .get(keys::spawn(n))
            .payload(serde_json::to_vec(&req)?)
            .timeout(Duration::from_secs(20))
            .wait()
            .map_err(|e| anyhow!("asking host {n} for robots: {e}"))?;
        // every answer, until the query ends: two daemons of one name would both answer
        let (mut taken, mut refused) = (Vec::new(), Vec::new());
        while let Ok(reply) = replies.recv() {
            match reply.into_result() {
                Ok(s) => taken.push(s),
                Err(e) => {
                    refused.push(String::from_utf8_lossy(&e.payload().to_bytes()).into_owned())
                }
            }
        }
        if taken.len() > 1 {
            bail!(
                "{} daemons answer to the host name {n}: give each machine its own --name",
                taken.len()
            );
        }
        let Some(sample) = taken.pop() else {
            match refused.first() {
                Some(why) => bail!("host {n} refused the run: {why}"),
                None if asked.elapsed() < Duration::from_secs(19) => bail!(
                    "host {n} has a token but no spawn queryable answered (is it a swarmseg \
                     host daemon of this version?)"
                ),
                None => bail!("host {n} did not answer the spawn request within 20 s"),
            }
        };
        let r: SpawnReply = serde_json::from_slice(&sample.payload().to_bytes())
            .with_context(|| format!("host {n}'s spawn reply"))?;
        console::note(format_args!(
            "host {n}: robots {ids:?} (pids {:?})",
            r.pids.iter().map(|p| p.1).collect::<Vec<_>>()
        ));
        records.push(HostRecord {
            name: n.clone(),
            robots: ids.clone(),
            pids: r.pids,
            cores: r.cores,
            batches_down: 0,
            batches_up: 0,
            round_trip_ms_p50: f64::NAN,
            round_trip_ms_p99: f64::NAN,
            round_trips: 0,
            lost: None,
            refused_rejoin: false,
            ready: false,
        });
    }
    for n in early_down {
        tracing::debug!("host {n} went before the run started");
    }
    println!("READY");

    // 3. relay the hosts' answers to the world; 4. watch the hosts
    let mut up = UplinkUp::connect(&info)?;
    let mut rtt: Vec<LatenessHistogram> = hosts.iter().map(|_| LatenessHistogram::new()).collect();
    let mut stop_at: Option<Instant> = None;
    loop {
        if interrupt.is_set() {
            break;
        }
        if stop_seen.load(Ordering::Relaxed) {
            let t = *stop_at.get_or_insert_with(Instant::now);
            if t.elapsed() > Duration::from_millis(500) {
                break;
            }
        }
        if info.world_pid.is_some_and(|p| !swarmseg_ipc::pid_alive(p)) {
            if !stop_seen.load(Ordering::Relaxed) {
                tracing::warn!("the world is gone: the uplink stops");
            }
            break;
        }
        let ev = match ev_rx.recv_timeout(Duration::from_millis(100)) {
            Ok(e) => e,
            Err(RecvTimeoutError::Timeout) => continue,
            Err(RecvTimeoutError::Disconnected) => break,
        };
        match ev {
            Ev::Up(h, bytes) => {
                if records[h].lost.is_some() {
                    continue;
                }
                records[h].batches_up += 1;
                let mut batch = match wire::decode::<Batch>(&bytes) {
                    Ok(b) => b,
                    Err(e) => {
                        tracing::warn!("an undecodable batch from host {}: {e}", records[h].name);
                        continue;
                    }
                };
                // a host speaks only for its own robots
                batch.retain(|f| robot_host.get(&f.header.robot) == Some(&h));
                records[h].ready |= batch.iter().any(|f| f.header.kind == Kind::Hello as u32);
                // one round trip per (tick, round) answered in this batch
                let mut keys: Vec<(u64, u32)> = batch
                    .iter()
                    .filter(|f| {
                        f.header.kind == Kind::Action as u32
                            || f.header.kind == Kind::RoundAction as u32
                    })
                    .map(|f| (f.header.tick, f.header.round))
                    .collect();
                keys.dedup();
                if let Ok(mut m) = sent_at.lock() {
                    for (tick, round) in keys {
                        if let Some(t) = m.remove(&(h, tick, round)) {
                            rtt[h].push(t.elapsed().as_secs_f64() * 1e3);
                            records[h].round_trips += 1;
                        }
                    }
                }
                up.forward(&batch)?;
            }
            Ev::HostDown(n) => {
                let Some(h) = records.iter().position(|r| r.name == n) else {
                    continue;
                };
                if records[h].lost.is_some() || stop_seen.load(Ordering::Relaxed) {
                    continue;
                }
                if !records[h].ready {
                    // the world has no hello of its robots to fail: the run cannot start
                    bail!("host {n} went before its robots were ready; the run cannot start");
                }
                let reason =
                    "its liveliness token went (the daemon exited, or its link's lease ran out)";
                console::error(
                    None,
                    format_args!("host {n} is gone: {reason}; its robots fail"),
                );
                records[h].lost = Some(reason.to_string());
                up.robots_lost(&RobotsLost {
                    host: n.clone(),
                    robots: records[h].robots.clone(),
                    whole_host: true,
                    reason: reason.to_string(),
                })?;
            }
            Ev::HostUp(n, _) => {
                if let Some(r) = records.iter_mut().find(|r| r.name == n)
                    && r.lost.is_some()
                    && !r.refused_rejoin
                {
                    console::note(format_args!(
                        "host {n} is back, refused: this run is under way and its robots \
                         failed when it was lost (start a new run to use it)"
                    ));
                    r.refused_rejoin = true;
                }
            }
        }
    }
    stop_seen.store(true, Ordering::Relaxed);
    let _ = down_thread.join();
    for (h, r) in records.iter_mut().enumerate() {
        r.batches_down = downs[h].load(Ordering::Relaxed);
        if r.round_trips > 0 {
            r.round_trip_ms_p50 = rtt[h].quantile(0.5);
            r.round_trip_ms_p99 = rtt[h].quantile(0.99);
        }
    }
    let path = info.run_dir.join("hosts.json");
    let json = serde_json::json!({ "hosts": records });
    std::fs::write(&path, serde_json::to_string_pretty(&json)? + "\n")
        .with_context(|| format!("writing {}", path.display()))?;
    Ok(())
}
