//! `swarmseg-world --run ID [--mode lockstep|realtime] [--rate HZ]`: the world process of a
//! `swarmseg run`. It drives the same `Engine` as `swarmseg sim`, with the controllers reached
//! over iceoryx2 (see `docs/protocol.md`). Started by the launcher; prints `READY` once its
//! services exist, then `T <tick> <alive>` progress lines on stdout.

use anyhow::Context;
use clap::Parser;
use std::io::Write;
use std::process::ExitCode;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};
use swarmseg_control::Action;
use swarmseg_core::Vec3;
use swarmseg_core::dynamics::BodyState;
use swarmseg_ipc::registry::RunInfo;
use swarmseg_ipc::wire::{
    BridgeClaim, BridgeCommand, BridgeEntry, BridgeReport, DeliveryWire, ObservationRef,
};
use swarmseg_ipc::world::{Incoming, WorldLink};
use swarmseg_world::engine::{BodyFate, Engine};
use swarmseg_world::faults::RobotFault;
use swarmseg_world::recorder::{Recorder, Summary};
use swarmseg_world::scenario::ScenarioFile;

#[derive(Parser, Debug)]
struct Args {
    #[arg(long)]
    run: String,
    #[arg(long, value_enum, default_value_t = Mode::Lockstep)]
    mode: Mode,
    /// Ticks per second of wall-clock time (real time mode).
    #[arg(long, default_value_t = 50.0)]
    rate: f64,
    /// What happens to a failed robot's body.
    #[arg(long, value_enum, default_value_t = Fate::Stop)]
    failed_body: Fate,
}

#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq)]
enum Mode {
    Lockstep,
    Realtime,
}

#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq)]
enum Fate {
    Stop,
    Remove,
}

type Raw = Vec<u8>;

/// A robot whose body a bridge owns (docs/bridge.md).
#[derive(Debug, Default)]
struct Bridged {
    /// The latest report and when it arrived.
    last: Option<(Instant, BridgeReport)>,
    applied_seq: u64,
    /// Header tick of the latest report (the last command tick the bridge had forwarded).
    latest_tick: u64,
    reports: u64,
    out_of_order: u64,
    /// Ticks at which the latest report was older than `bridge.stale_after`.
    stale_ticks: u64,
    /// The pid of the bridge that owns the robot.
    owner: u32,
    /// When the robot's controller last delivered an action (any tick).
    last_action: Option<Instant>,
    /// Consecutive lockstep ticks that ended without this robot's report.
    late_streak: u32,
}

/// The world's view of its bridges.
#[derive(Debug, Default)]
struct Bridges {
    robots: Vec<Option<Bridged>>,
    claims: Vec<BridgeClaim>,
    refused_claims: u64,
    stale_after: f64,
    /// Lockstep ticks that ended without a fresh report of every bridged robot.
    late_reports: u64,
    /// Bridges whose process died or stalled: (name, pid, tick).
    lost: Vec<(String, u32, u64)>,
    /// Reports from a bridge that does not own the robot.
    foreign_reports: u64,
    /// Bridged robots failed because lockstep waited for them 3 ticks running: (robot, tick).
    stalled: Vec<(u32, u64)>,
    last_check: Option<Instant>,
}

impl Bridges {
    fn any(&self) -> bool {
        self.robots.iter().any(Option::is_some)
    }

    fn claim(&mut self, c: BridgeClaim, k: u64) {
        let owner = |r: u32| self.robots[r as usize].as_ref().map(|b| b.owner);
        if c.robots.iter().all(|&r| owner(r) == Some(c.pid)) {
            return; // a bridge repeats its claim until it sees it accepted
        }
        if c.robots.iter().any(|&r| owner(r).is_some()) {
            tracing::warn!(
                "bridge {} (pid {}) claims robots already bridged: refused",
                c.name,
                c.pid
            );
            self.refused_claims += 1;
            return;
        }
        eprintln!(
            "swarmseg-world: bridge {:?} (pid {}) owns robots {:?} from tick {k}",
            c.name, c.pid, c.robots
        );
        for &r in &c.robots {
            self.robots[r as usize] = Some(Bridged {
                owner: c.pid,
                last_action: Some(Instant::now()),
                ..Bridged::default()
            });
        }
        self.claims.push(c);
    }

    fn report(&mut self, robot: u32, tick: u64, r: BridgeReport) {
        let Some(b) = self.robots.get_mut(robot as usize).and_then(Option::as_mut) else {
            return; // a report for a robot nobody claimed: ignored
        };
        if r.bridge_pid != b.owner {
            self.foreign_reports += 1; // not this robot's bridge
            return;
        }
        if b.last.as_ref().is_some_and(|(_, l)| r.seq <= l.seq) {
            b.out_of_order += 1;
            return;
        }
        b.reports += 1;
        b.latest_tick = b.latest_tick.max(tick);
        b.last = Some((Instant::now(), r));
    }

    /// Bridges whose process is gone: their robots are released and returned so the caller
    /// can fail them (a body nobody measures any more is not part of the swarm). Checked at
    /// most every 100 ms unless `now`.
    fn reap(&mut self, k: u64, now: bool) -> Vec<u32> {
        if !now
            && self
                .last_check
                .is_some_and(|t| t.elapsed() < Duration::from_millis(100))
        {
            return Vec::new();
        }
        self.last_check = Some(Instant::now());
        let mut out = Vec::new();
        for c in &self.claims {
            if self.lost.iter().any(|l| l.1 == c.pid) || swarmseg_ipc::pid_alive(c.pid) {
                continue;
            }
            eprintln!(
                "swarmseg-world: bridge {:?} (pid {}) is gone at tick {k}: robots {:?} fail",
                c.name, c.pid, c.robots
            );
            out.extend(&c.robots);
            self.lost.push((c.name.clone(), c.pid, k));
        }
        for &r in &out {
            self.robots[r as usize] = None;
        }
        out
    }

    /// Take what bridges sent (claims take effect at tick `k`); robots' samples are not
    /// expected here and are dropped.
    fn drain(&mut self, link: &mut WorldLink, k: u64) -> Result<(), swarmseg_ipc::IpcError> {
        let mut claims = Vec::new();
        link.receive(|inc| match inc {
            Incoming::BridgeClaim(c) => claims.push(c),
            Incoming::BridgeReport {
                robot,
                tick,
                report,
            } => self.report(robot, tick, report),
            _ => {}
        })?;
        for c in claims {
            self.claim(c, k);
        }
        Ok(())
    }

    fn covers(&self, ids: &[u32]) -> bool {
        ids.iter().all(|&r| self.robots[r as usize].is_some())
    }
}

fn main() -> ExitCode {
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env().unwrap_or_else(|_| "warn".into()),
        )
        .with_writer(std::io::stderr)
        .init();
    swarmseg_ipc::quiet_logs();
    match run(Args::parse()) {
        Ok(c) => c,
        Err(e) => {
            eprintln!("swarmseg-world: error: {e:#}");
            ExitCode::from(1)
        }
    }
}

fn run(a: Args) -> anyhow::Result<ExitCode> {
    let info = RunInfo::load(&a.run)?;
    let sc_path = info.run_dir.join("scenario.toml");
    let scenario = ScenarioFile::load(&sc_path)?
        .validate()
        .map_err(|e| e.in_file(&sc_path))?;
    let n = scenario.groups.len();
    anyhow::ensure!(
        n == info.robots as usize,
        "run.json says {} robots, the scenario {}",
        info.robots,
        n
    );
    let interrupted = Arc::new(AtomicBool::new(false));
    {
        let f = interrupted.clone();
        ctrlc::set_handler(move || f.store(true, Ordering::SeqCst))
            .context("installing the signal handler")?;
    }
    let mut link = WorldLink::create(&info)?;
    let mut out = std::io::stdout().lock();
    writeln!(out, "READY")?;
    out.flush()?;

    let t_ready = Instant::now();
    let ready_timeout = Duration::from_secs_f64(30.0 + 0.1 * n as f64);
    let pids = match link.wait_ready(ready_timeout, &|| interrupted.load(Ordering::Relaxed)) {
        Ok(p) => p,
        Err(swarmseg_ipc::IpcError::Interrupted) => return Ok(ExitCode::from(130)),
        Err(e) => return Err(e.into()),
    };
    let ready_seconds = t_ready.elapsed().as_secs_f64();

    let mut bridges = Bridges {
        robots: (0..n).map(|_| None).collect(),
        stale_after: scenario.bridge.as_ref().map_or(0.25, |b| b.stale_after),
        ..Bridges::default()
    };
    for c in std::mem::take(&mut link.early_claims) {
        bridges.claim(c, 0);
    }
    if let Some(b) = &scenario.bridge {
        // the scenario names bridged robots: their bridge must be there before tick 0
        let t = Instant::now();
        while !bridges.covers(&b.robots) {
            if interrupted.load(Ordering::Relaxed) {
                return Ok(ExitCode::from(130));
            }
            anyhow::ensure!(
                t.elapsed().as_secs_f64() < b.claim_timeout,
                "no bridge claimed robots {:?} within bridge.claim_timeout = {} s \
                 (start swarmseg-bridge --run {} or pass --bridge to swarmseg run)",
                b.robots,
                b.claim_timeout,
                info.run_id
            );
            link.wait(Duration::from_millis(50))?;
            bridges.drain(&mut link, 0)?;
        }
    }
    let mut rec = Recorder::for_scenario(&info.run_dir, &scenario)?;
    let fate = if a.failed_body == Fate::Stop {
        BodyFate::Stop
    } else {
        BodyFate::Remove
    };
    let dt = scenario.dt;
    let mut engine: Engine<Raw> = Engine::new(scenario);
    let timeout = Duration::from_secs_f64(info.robot_timeout);
    let period = Duration::from_secs_f64(1.0 / a.rate);
    let mut late = vec![0u64; n];
    let mut lateness_ms: Vec<f64> = Vec::new();
    let mut got = vec![false; n];
    let mut thaw: Vec<(u64, u32)> = Vec::new();
    let mut deliveries: Vec<DeliveryWire> = Vec::new();
    let t0 = Instant::now();
    let mut last_report = Instant::now();
    let mut was_interrupted = false;
    while !engine.is_done() {
        if interrupted.load(Ordering::Relaxed) {
            was_interrupted = true;
            break;
        }
        let k = engine.tick();
        let tick_start = Instant::now();
        // robot faults of this tick: the engine applies them; the processes follow
        let events: Vec<_> = engine.begin_tick().to_vec();
        for (r, f) in events {
            let pid = pids[r as usize];
            match f {
                RobotFault::Crash => signal(pid, libc::SIGKILL),
                RobotFault::Freeze { ticks } => {
                    signal(pid, libc::SIGSTOP);
                    thaw.push((k + ticks, pid));
                }
                RobotFault::Join { .. } | RobotFault::Regroup { .. } => {}
            }
        }
        thaw.retain(|&(t, pid)| {
            if t <= k {
                signal(pid, libc::SIGCONT);
                false
            } else {
                true
            }
        });
        // a dead bridge's robots fail (their bodies stop where they were last measured)
        for r in bridges.reap(k, false) {
            engine.fail(r as usize, BodyFate::Stop);
        }
        // bridged bodies: the world takes their state from the bridge's latest report
        for i in 0..n {
            let Some(b) = bridges.robots[i].as_mut() else {
                continue;
            };
            engine.set_external(i, true);
            match &b.last {
                Some((at, r)) => {
                    if r.seq > b.applied_seq {
                        b.applied_seq = r.seq;
                        engine.set_body(
                            i,
                            BodyState {
                                position: Vec3::from(r.position),
                                velocity: Vec3::from(r.velocity),
                            },
                        );
                    }
                    if at.elapsed().as_secs_f64() > bridges.stale_after {
                        b.stale_ticks += 1;
                    }
                }
                None => b.stale_ticks += 1,
            }
        }
        // 1. sense: one observation per alive robot
        let mut bodies: Vec<&[u8]> = Vec::new();
        for i in 0..n {
            got[i] = !engine.active()[i];
            if engine.active()[i] {
                let obs = engine.observation(i);
                deliveries.clear();
                bodies.clear();
                for (d, m) in obs.inbox.iter() {
                    deliveries.push(DeliveryWire {
                        from: d.from.0,
                        channel: d.channel as u8,
                        index: bodies.len() as u32,
                    });
                    bodies.push(m.as_slice());
                }
                let wire = ObservationRef {
                    time: obs.time,
                    group: engine.groups()[i],
                    position: obs.state.position.into(),
                    velocity: obs.state.velocity.into(),
                    deliveries: &deliveries,
                    messages: &bodies,
                };
                link.send_observation(i as u32, k, &wire)?;
            }
        }
        // 2. control happens in the robot processes; collect their actions
        let deadline = match a.mode {
            Mode::Lockstep => tick_start + timeout,
            Mode::Realtime => t0 + period * (k as u32 + 1),
        };
        loop {
            let pending = got.iter().any(|g| !g);
            if a.mode == Mode::Lockstep && !pending {
                break;
            }
            let now = Instant::now();
            if now >= deadline {
                break;
            }
            link.wait(deadline - now)?;
            let active: Vec<bool> = engine.active().to_vec();
            let actions = engine.actions_mut();
            let mut claims = Vec::new();
            link.receive(|inc| match inc {
                Incoming::BridgeClaim(c) => claims.push(c),
                Incoming::BridgeReport {
                    robot,
                    tick,
                    report,
                } => bridges.report(robot, tick, report),
                Incoming::Hello { .. } => {}
                Incoming::Action {
                    robot,
                    tick,
                    action,
                } => {
                    let i = robot as usize;
                    if tick > k {
                        return;
                    }
                    if a.mode == Mode::Realtime {
                        let due = t0 + period * (tick as u32);
                        lateness_ms.push(
                            Instant::now().saturating_duration_since(due).as_secs_f64() * 1e3,
                        );
                    }
                    if tick == k {
                        got[i] = true;
                    }
                    if let Some(b) = bridges.robots[i].as_mut() {
                        b.last_action = Some(Instant::now());
                    }
                    if active[i] {
                        apply(&mut actions[i], action);
                    }
                }
            })?;
            for c in claims {
                bridges.claim(c, k + 1);
            }
        }
        for i in 0..n {
            if !got[i] {
                if pids[i] != 0 && !swarmseg_ipc::pid_alive(pids[i]) {
                    tracing::warn!("robot {i} (pid {}) died at tick {k}", pids[i]);
                    engine.fail(i, fate);
                } else {
                    late[i] += 1; // zero-order hold: its last action stays
                }
            }
        }
        // the bridged robots' actions go to their bridge
        if bridges.any() {
            let mut entries = Vec::new();
            for i in 0..n {
                if let Some(b) = bridges.robots[i].as_ref()
                    && engine.alive()[i]
                {
                    let st = engine.states()[i];
                    entries.push(BridgeEntry {
                        robot: i as u32,
                        accel: engine.actions_mut()[i].accel.into(),
                        position: st.position.into(),
                        velocity: st.velocity.into(),
                        owner: b.owner,
                        action_age_s: b
                            .last_action
                            .map_or(f64::INFINITY, |t| t.elapsed().as_secs_f64()),
                    });
                }
            }
            // the swarm around the bridged robots, for the bridge's barrier certificate
            let rc2 = engine.scenario().comm_radius * engine.scenario().comm_radius;
            let st = engine.states();
            let neighbours: Vec<[f64; 4]> = (0..n)
                .filter(|&j| engine.alive()[j] && bridges.robots[j].is_none())
                .filter(|&j| {
                    entries.iter().any(|e| {
                        (st[j].position - st[e.robot as usize].position).norm_squared() <= rc2
                    })
                })
                .map(|j| {
                    let (p, v) = (st[j].position, st[j].velocity);
                    [p.x, p.y, v.x, v.y]
                })
                .collect();
            let sent_unix_ns = std::time::SystemTime::now()
                .duration_since(std::time::UNIX_EPOCH)
                .map(|d| d.as_nanos() as i64)
                .unwrap_or(0);
            link.send_bridge(
                k,
                &BridgeCommand {
                    time: engine.time(),
                    dt,
                    sent_unix_ns,
                    robots: entries,
                    neighbours,
                },
            )?;
        }
        // 3–5. medium, record, act
        engine.finish_tick(Some(&mut rec))?;
        // lockstep: the bridge answers like a robot, with a report made after command k
        if a.mode == Mode::Lockstep && bridges.any() {
            let deadline = Instant::now() + timeout;
            loop {
                let waiting = bridges.robots.iter().enumerate().any(|(i, b)| {
                    b.as_ref().is_some_and(|b| b.latest_tick < k) && engine.alive()[i]
                });
                if !waiting {
                    for b in bridges.robots.iter_mut().flatten() {
                        b.late_streak = 0;
                    }
                    break;
                }
                let now = Instant::now();
                if now >= deadline || interrupted.load(Ordering::Relaxed) {
                    bridges.late_reports += 1;
                    for r in bridges.reap(k, true) {
                        engine.fail(r as usize, BodyFate::Stop);
                    }
                    // alive but silent three ticks running (a stopped bridge, a robot whose
                    // poses stopped): stop waiting for it, it fails like a dead one
                    for i in 0..n {
                        let stalled = match bridges.robots[i].as_mut() {
                            Some(b) if b.latest_tick < k && engine.alive()[i] => {
                                b.late_streak += 1;
                                b.late_streak >= 3
                            }
                            _ => false,
                        };
                        if stalled {
                            eprintln!(
                                "swarmseg-world: no report of bridged robot {i} for 3 ticks: it fails"
                            );
                            bridges.stalled.push((i as u32, k));
                            bridges.robots[i] = None;
                            engine.fail(i, BodyFate::Stop);
                        }
                    }
                    break;
                }
                link.wait(deadline - now)?;
                bridges.drain(&mut link, k + 1)?;
            }
        }
        if last_report.elapsed() > Duration::from_millis(100) {
            let alive = engine.alive().iter().filter(|x| **x).count();
            let _ = writeln!(out, "T {} {alive}", engine.tick());
            let _ = out.flush();
            // a run killed now still leaves the rows up to the last 100 ms on disk
            rec.flush()?;
            last_report = Instant::now();
        }
    }
    let wall = t0.elapsed().as_secs_f64();
    for &(_, pid) in &thaw {
        signal(pid, libc::SIGCONT);
    }
    link.stop_all(engine.tick())?;
    let mode = if a.mode == Mode::Lockstep {
        "lockstep"
    } else {
        "realtime"
    };
    let mut summary = Summary::from_engine(&engine, mode, wall, was_interrupted);
    let late_total: u64 = late.iter().sum();
    let rt = &mut summary.runtime;
    rt.insert("robot_processes".into(), n.into());
    rt.insert("ready_seconds".into(), ready_seconds.into());
    rt.insert("robot_timeout_seconds".into(), info.robot_timeout.into());
    if a.mode == Mode::Realtime {
        rt.insert("rate_hz".into(), a.rate.into());
        rt.insert(
            "lateness_ms_p50".into(),
            swarmseg_core::metrics::percentile(&mut lateness_ms, 0.5).into(),
        );
        rt.insert(
            "lateness_ms_p99".into(),
            swarmseg_core::metrics::percentile(&mut lateness_ms, 0.99).into(),
        );
    }
    rt.insert("late_actions".into(), late_total.into());
    rt.insert(
        "late_fraction".into(),
        (late_total as f64 / (engine.progress().ticks_run.max(1) as f64 * n as f64)).into(),
    );
    rt.insert(
        "late_actions_per_robot".into(),
        serde_json::to_value(&late)?,
    );
    rt.insert("rejected_payloads".into(), link.rejected.into());
    if bridges.any()
        || !bridges.claims.is_empty()
        || !bridges.lost.is_empty()
        || !bridges.stalled.is_empty()
    {
        let ids: Vec<usize> = (0..n).filter(|&i| bridges.robots[i].is_some()).collect();
        let per = |f: &dyn Fn(&Bridged) -> u64| -> Vec<u64> {
            ids.iter()
                .map(|&i| bridges.robots[i].as_ref().map_or(0, f))
                .collect()
        };
        rt.insert("bridged_robots".into(), serde_json::to_value(&ids)?);
        rt.insert(
            "bridges".into(),
            serde_json::to_value(
                bridges
                    .claims
                    .iter()
                    .map(|c| serde_json::json!({"name": c.name, "pid": c.pid, "robots": c.robots}))
                    .collect::<Vec<_>>(),
            )?,
        );
        rt.insert(
            "bridge_reports_per_robot".into(),
            serde_json::to_value(per(&|b| b.reports))?,
        );
        rt.insert(
            "bridge_stale_ticks_per_robot".into(),
            serde_json::to_value(per(&|b| b.stale_ticks))?,
        );
        rt.insert(
            "bridge_out_of_order_reports".into(),
            per(&|b| b.out_of_order).iter().sum::<u64>().into(),
        );
        rt.insert(
            "bridge_stale_after_seconds".into(),
            bridges.stale_after.into(),
        );
        rt.insert("bridge_late_ticks".into(), bridges.late_reports.into());
        rt.insert(
            "bridge_refused_claims".into(),
            bridges.refused_claims.into(),
        );
        let lost: Vec<serde_json::Value> = bridges
            .lost
            .iter()
            .map(|(name, pid, tick)| serde_json::json!({"name": name, "pid": pid, "tick": tick}))
            .collect();
        rt.insert("bridges_lost".into(), lost.into());
        rt.insert(
            "bridge_stalled_robots".into(),
            serde_json::to_value(&bridges.stalled)?,
        );
        rt.insert(
            "bridge_foreign_reports".into(),
            bridges.foreign_reports.into(),
        );
    }
    rt.insert("robot_pids".into(), serde_json::to_value(&pids)?);
    rec.finish(&summary)?;
    let _ = dt;
    let _ = writeln!(
        out,
        "T {} {}",
        engine.tick(),
        engine.alive().iter().filter(|x| **x).count()
    );
    Ok(if was_interrupted {
        ExitCode::from(130)
    } else {
        ExitCode::SUCCESS
    })
}

/// Signal a robot process of this run (its pid came from its own hello).
fn signal(pid: u32, sig: i32) {
    if pid != 0 {
        // SAFETY: kill(2) on a pid the robot reported; no memory is involved.
        unsafe {
            libc::kill(pid as i32, sig);
        }
    }
}

fn apply(slot: &mut Action<Raw>, a: swarmseg_ipc::wire::ActionWire) {
    slot.accel = a.accel.into();
    slot.columns = a.columns;
    slot.virtual_point = a.virtual_point.map(Into::into);
    slot.outbox = a.outbox;
}
