//! The world process as a library: [`WorldStart`] creates the run's services and waits for the
//! robots and bridges; [`WorldDriver`] then drives the engine one tick at a time, the same
//! `Engine` calls as the in-process `Sim`, with the controllers reached over iceoryx2
//! (docs/protocol.md). One tick is a list of named steps (see [`WorldDriver::tick`]).

mod bridges;
mod stats;

pub use stats::{
    BridgeClaimStats, BridgeStats, LatenessHistogram, LostBridgeStats, LostHostStats,
    RealtimeStats, RuntimeStats,
};

use crate::RuntimeError;
use crate::cli::{self, Interrupt, Mode};
use bridges::Bridges;
use std::time::{Duration, Instant};
use swarmseg_control::Action;
use swarmseg_core::Vec3;
use swarmseg_core::dynamics::BodyState;
use swarmseg_ipc::IpcError;
use swarmseg_ipc::live::LivePublisher;
use swarmseg_ipc::registry::RunInfo;
use swarmseg_ipc::wire::{ActionWire, BridgeCommand, BridgeEntry, DeliveryWire, ObservationRef};
use swarmseg_ipc::world::{Incoming, WorldLink};
use swarmseg_world::Scenario;
use swarmseg_world::engine::{BodyFate, Engine};
use swarmseg_world::faults::RobotFault;
use swarmseg_world::recorder::{Recorder, Summary};
use swarmseg_world::scenario::ScenarioFile;

/// Messages as the world routes them: each robot's own bincode, never decoded here.
type Raw = Vec<u8>;

/// How often the driver reports its progress and flushes the recorder.
const PROGRESS_EVERY: Duration = Duration::from_millis(100);

/// How the world runs (the `swarmseg-world` flags).
#[derive(Clone, Copy, Debug)]
pub struct WorldOptions {
    pub mode: Mode,
    /// Ticks per second of wall-clock time (real-time mode).
    pub rate: f64,
    /// What happens to the body of a robot whose process died.
    pub failed_body: BodyFate,
    /// Live view: a frame on every `live_every`-th tick at most (and at most ~30 a second).
    pub live_every: u64,
}

/// Where a run stands: the tick about to run and how many robots are alive.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Status {
    pub tick: u64,
    pub alive: usize,
}

/// How the run ended.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Finished {
    pids: Vec<u32>,
    pub status: Status,
    pub interrupted: bool,
}

impl Finished {
    /// The robot processes' pids (from their hellos).
    pub fn robot_pids(&self) -> &[u32] {
        &self.pids
    }
}

/// The run's services exist (robots may connect); nothing has ticked yet.
pub struct WorldStart {
    info: RunInfo,
    scenario: Scenario,
    link: WorldLink,
    opts: WorldOptions,
    interrupt: Interrupt,
}

impl WorldStart {
    /// Read run `run_id` from the registry, its resolved scenario from the run directory, and
    /// create its services.
    pub fn create(
        run_id: &str,
        opts: WorldOptions,
        interrupt: Interrupt,
    ) -> Result<Self, RuntimeError> {
        let info = RunInfo::load(run_id)?;
        let path = info.run_dir.join("scenario.toml");
        let scenario = ScenarioFile::load(&path)?
            .validate()
            .map_err(|e| e.in_file(&path))?;
        let n = scenario.groups.len();
        if n != info.robots as usize {
            return Err(RuntimeError::Setup(format!(
                "run.json says {} robots, the scenario {n}",
                info.robots
            )));
        }
        let link = WorldLink::create(&info)?;
        Ok(Self {
            info,
            scenario,
            link,
            opts,
            interrupt,
        })
    }

    /// Wait for every robot's hello and for the bridges the scenario names, then open the
    /// recorder. [`RuntimeError::Interrupted`] if the interrupt came first.
    pub fn connect(mut self) -> Result<WorldDriver, RuntimeError> {
        let n = self.scenario.groups.len();
        let t_ready = Instant::now();
        let ready_timeout = Duration::from_secs_f64(30.0 + 0.1 * n as f64);
        let interrupt = self.interrupt.clone();
        let pids = match self.link.wait_ready(ready_timeout, &|| interrupt.is_set()) {
            Ok(p) => p,
            Err(IpcError::Interrupted) => return Err(RuntimeError::Interrupted),
            Err(e) => return Err(e.into()),
        };
        let ready_seconds = t_ready.elapsed().as_secs_f64();
        let stale_after = self
            .scenario
            .bridge
            .as_ref()
            .map_or(0.25, |b| b.stale_after);
        let mut bridges = Bridges::new(n, stale_after);
        for c in std::mem::take(&mut self.link.early_claims) {
            bridges.claim(c, 0);
        }
        self.await_scenario_bridges(&mut bridges)?;
        let rec = Recorder::for_scenario(&self.info.run_dir, &self.scenario)?;
        // the live view is optional: a run whose viewer service cannot be made still runs
        let live = match self.link.live_publisher(&self.info) {
            Ok(p) => Some(p),
            Err(e) => {
                tracing::warn!("no live view for this run: {e}");
                None
            }
        };
        Ok(WorldDriver {
            live,
            live_gate: crate::live::FrameGate::new(self.opts.live_every),
            timeout: Duration::from_secs_f64(self.info.robot_timeout),
            period: Duration::from_secs_f64(1.0 / self.opts.rate),
            engine: Engine::new(self.scenario),
            link: self.link,
            rec,
            bridges,
            opts: self.opts,
            robot_timeout: self.info.robot_timeout,
            watch: swarmseg_ipc::ProcessWatch::new(&pids),
            pids,
            got: vec![false; n],
            active: Vec::with_capacity(n),
            late: vec![0; n],
            lateness_ms: LatenessHistogram::new(),
            publish_ms: LatenessHistogram::new(),
            world_late_ticks: 0,
            thaw: Vec::new(),
            deliveries: Vec::new(),
            lost_hosts: Vec::new(),
            remote: {
                let mut r = vec![false; n];
                for &i in &self.info.remote_robots {
                    if let Some(x) = r.get_mut(i as usize) {
                        *x = true;
                    }
                }
                r
            },
            t0: Instant::now(),
            t0_ns: swarmseg_ipc::monotonic_ns(),
            ready_seconds,
            interrupt: self.interrupt,
            interrupted: false,
        })
    }

    /// The scenario names bridged robots: their bridge must be there before tick 0, and must
    /// have reported each robot's pose (tick 0 records the measured pose, not the scenario's
    /// start), both within `bridge.claim_timeout` of this call.
    fn await_scenario_bridges(&mut self, bridges: &mut Bridges) -> Result<(), RuntimeError> {
        let Some(b) = &self.scenario.bridge else {
            return Ok(());
        };
        let t = Instant::now();
        loop {
            let claimed = bridges.covers(&b.robots);
            let unmeasured = bridges.unmeasured(&b.robots);
            if claimed && unmeasured.is_empty() {
                return Ok(());
            }
            if self.interrupt.is_set() {
                return Err(RuntimeError::Interrupted);
            }
            if t.elapsed().as_secs_f64() >= b.claim_timeout {
                return Err(RuntimeError::Setup(if !claimed {
                    format!(
                        "no bridge claimed robots {:?} within bridge.claim_timeout = {} s \
                         (start swarmseg-bridge --run {} or pass --bridge to swarmseg run)",
                        b.robots, b.claim_timeout, self.info.run_id
                    )
                } else {
                    format!(
                        "the bridge claimed robots {:?} but reported no pose of robots {:?} \
                         within bridge.claim_timeout = {} s (tick 0 needs every bridged \
                         robot's measured pose: is each robot publishing on its pose topic?)",
                        b.robots, unmeasured, b.claim_timeout
                    )
                }));
            }
            self.link.wait(Duration::from_millis(50))?;
            bridges.drain(&mut self.link, 0)?;
        }
    }
}

/// The world process's tick loop over an [`Engine`] of opaque messages.
pub struct WorldDriver {
    engine: Engine<Raw>,
    /// The live view's publisher (`swarmseg/live`) and which ticks it shows.
    live: Option<LivePublisher>,
    live_gate: crate::live::FrameGate,
    link: WorldLink,
    rec: Recorder,
    bridges: Bridges,
    opts: WorldOptions,
    robot_timeout: f64,
    /// Each robot's pid, from its hello (0: unknown, never signalled).
    pids: Vec<u32>,
    /// The robot processes, watched by pidfd (is a robot without its action gone?).
    watch: swarmseg_ipc::ProcessWatch,
    /// Lockstep: how long a tick waits for the actions, and then for the bridges' reports.
    timeout: Duration,
    /// Real time: one tick of wall clock.
    period: Duration,
    /// Robot i's action of this tick arrived (or it is not expected: robot i is not active).
    got: Vec<bool>,
    active: Vec<bool>,
    late: Vec<u64>,
    lateness_ms: LatenessHistogram,
    /// Real time: when, after its tick's start, each tick's observations were all out.
    publish_ms: LatenessHistogram,
    /// Real time: ticks whose observations were all out only after the tick's deadline.
    world_late_ticks: u64,
    /// Frozen robot processes to continue: (tick, pid).
    thaw: Vec<(u64, u32)>,
    deliveries: Vec<DeliveryWire>,
    /// Hosts the uplink reported gone, and the tick their robots failed.
    lost_hosts: Vec<LostHostStats>,
    /// Robots on other hosts (their action stamps are of another machine's clock).
    remote: Vec<bool>,
    t0: Instant,
    /// `t0` on the machine's monotonic clock, ns (the robots' action stamps).
    t0_ns: u64,
    ready_seconds: f64,
    interrupt: Interrupt,
    interrupted: bool,
}

impl WorldDriver {
    pub fn status(&self) -> Status {
        Status {
            tick: self.engine.tick(),
            alive: self.engine.alive().iter().filter(|x| **x).count(),
        }
    }

    pub fn engine(&self) -> &Engine<Raw> {
        &self.engine
    }

    /// Tick until the scenario ends or the interrupt comes; `progress` hears the status every
    /// 100 ms, when the rows so far are also flushed to disk (a run killed now leaves them).
    pub fn run(&mut self, mut progress: impl FnMut(Status)) -> Result<(), RuntimeError> {
        let mut last_report = Instant::now();
        while !self.engine.is_done() {
            if self.interrupt.is_set() {
                self.interrupted = true;
                break;
            }
            self.tick()?;
            if last_report.elapsed() > PROGRESS_EVERY {
                progress(self.status());
                self.rec.flush()?;
                last_report = Instant::now();
            }
        }
        Ok(())
    }

    /// One tick, in the engine's order (docs/architecture.md, "The tick").
    pub fn tick(&mut self) -> Result<(), RuntimeError> {
        let k = self.engine.tick();
        let tick_start = Instant::now();
        self.apply_robot_faults(k);
        self.fail_lost_hosts(k);
        self.fail_lost_bridges(k, false);
        self.sync_bridged_bodies();
        let deadline = self.deadline(k, tick_start);
        // 0. communication rounds within the tick (controllers with rounds_per_tick > 0)
        self.exchange_rounds(k, deadline)?;
        // 1. sense
        self.publish_observations(k, None)?;
        if self.opts.mode == Mode::Realtime {
            let now = Instant::now();
            let due = self.t0 + self.period * (k as u32);
            self.publish_ms
                .push(now.saturating_duration_since(due).as_secs_f64() * 1e3);
            if now >= deadline {
                self.world_late_ticks += 1;
            }
        }
        // 2. control happens in the robot processes
        self.collect_actions(k, deadline)?;
        self.fail_lost_hosts(k);
        self.settle_missing_actions(k);
        // the barrier certificate (if any) before the bridged robots' commands leave: the
        // bridges drive their bodies with the same QP's answer as the simulated ones get
        self.engine.apply_barrier();
        self.command_bridges(k)?;
        // 3–5. medium, record, act
        self.engine.finish_tick(Some(&mut self.rec))?;
        if self.opts.mode == Mode::Lockstep && self.bridges.any() {
            self.await_bridge_reports(k)?;
        }
        self.publish_live(k);
        Ok(())
    }

    /// 6. The live view gets tick `k` if its gate says so (reads the engine; never waits).
    fn publish_live(&mut self, k: u64) {
        let Some(live) = self.live.as_mut() else {
            return;
        };
        if !self.live_gate.due(k, self.engine.is_done()) {
            return;
        }
        let Some(mut frame) = swarmseg_world::live::LiveFrame::of_engine(&self.engine) else {
            return;
        };
        if self.opts.mode == Mode::Realtime {
            frame.late_actions = Some(self.late.iter().sum());
            frame.late_per_robot = self.late.clone();
        }
        live.publish(k, &frame);
    }

    /// The engine applies the robot faults of tick `k`; the processes follow: a crashed robot
    /// is killed, a frozen one stopped until its thaw tick.
    fn apply_robot_faults(&mut self, k: u64) {
        for &(r, f) in self.engine.begin_tick() {
            let pid = self.pids[r as usize];
            match f {
                RobotFault::Crash => cli::signal(pid, libc::SIGKILL),
                RobotFault::Freeze { ticks } => {
                    cli::signal(pid, libc::SIGSTOP);
                    self.thaw.push((k + ticks, pid));
                }
                RobotFault::Join { .. } | RobotFault::Regroup { .. } => {}
            }
        }
        self.thaw.retain(|&(t, pid)| {
            if t <= k {
                cli::signal(pid, libc::SIGCONT);
                false
            } else {
                true
            }
        });
    }

    /// The robots of a host the uplink reported gone fail at tick `k`, their bodies by
    /// `--failed-body` (docs/multihost.md).
    fn fail_lost_hosts(&mut self, k: u64) {
        for l in std::mem::take(&mut self.link.lost) {
            let robots: Vec<u32> = l
                .robots
                .iter()
                .copied()
                .filter(|&r| self.engine.alive()[r as usize])
                .collect();
            for &r in &robots {
                self.engine.fail(r as usize, self.opts.failed_body);
                self.got[r as usize] = true;
            }
            if !l.whole_host {
                tracing::warn!(
                    "robot {:?} on host {:?} died at tick {k} ({})",
                    l.robots,
                    l.host,
                    l.reason
                );
                continue;
            }
            tracing::warn!(
                "host {:?} is gone at tick {k} ({}): robots {:?} fail",
                l.host,
                l.reason,
                robots
            );
            self.lost_hosts.push(LostHostStats {
                name: l.host,
                tick: k,
                robots,
                reason: l.reason,
            });
        }
    }

    /// A lost host's robots answer nothing: stop waiting for them (they fail at the next
    /// [`WorldDriver::fail_lost_hosts`]).
    fn mark_lost_answered(&mut self) {
        for l in &self.link.lost {
            for &r in &l.robots {
                self.got[r as usize] = true;
            }
        }
    }

    /// A dead bridge's robots fail (their bodies stop where they were last measured).
    fn fail_lost_bridges(&mut self, k: u64, now: bool) {
        for r in self.bridges.reap(k, now) {
            self.engine.fail(r as usize, BodyFate::Stop);
        }
    }

    /// Bridged bodies take their state from their bridge's latest report.
    fn sync_bridged_bodies(&mut self) {
        let stale_after = self.bridges.stale_after;
        for (i, slot) in self.bridges.robots.iter_mut().enumerate() {
            let Some(b) = slot.as_mut() else {
                continue;
            };
            self.engine.set_external(i, true);
            let Some((at, r)) = &b.last else {
                b.stale_ticks += 1;
                continue;
            };
            if r.seq > b.applied_seq {
                b.applied_seq = r.seq;
                self.engine.set_body(
                    i,
                    BodyState {
                        position: Vec3::from(r.position),
                        velocity: Vec3::from(r.velocity),
                    },
                );
            }
            if at.elapsed().as_secs_f64() > stale_after {
                b.stale_ticks += 1;
            }
        }
    }

    /// Communication rounds within tick `k` (the estimators' consensus, thesis Sec. 3.3): in
    /// round r every active robot gets the messages of round r − 1 and answers with its round
    /// broadcasts, which the engine routes (through the fault medium) into round r + 1. The
    /// rounds share the tick's deadline; a robot whose round answer is missing sends nothing
    /// in that round.
    fn exchange_rounds(&mut self, k: u64, deadline: Instant) -> Result<(), RuntimeError> {
        let rounds = self.engine.rounds();
        for r in 0..rounds {
            self.publish_observations(k, Some(r))?;
            loop {
                self.mark_lost_answered();
                let pending = self.got.iter().any(|g| !g);
                let now = Instant::now();
                if !pending || now >= deadline {
                    break;
                }
                self.link.wait(deadline - now)?;
                self.receive_actions(k, Some(r))?;
            }
            if r + 1 < rounds {
                self.engine.route_round();
            }
        }
        Ok(())
    }

    /// One observation per active robot (of the tick, or of communication round `round`); an
    /// inactive robot's answer is not expected.
    fn publish_observations(&mut self, k: u64, round: Option<u32>) -> Result<(), RuntimeError> {
        let mut bodies: Vec<&[u8]> = Vec::new();
        self.link.begin_observations();
        for i in 0..self.got.len() {
            let active = self.engine.active()[i];
            self.got[i] = !active;
            if !active {
                continue;
            }
            let obs = match round {
                None => self.engine.observation(i),
                Some(r) => self.engine.round_observation(i, r),
            };
            self.deliveries.clear();
            bodies.clear();
            for (d, m) in obs.inbox.iter() {
                self.deliveries.push(DeliveryWire {
                    from: d.from.0,
                    channel: d.channel as u8,
                    index: bodies.len() as u32,
                });
                bodies.push(m.as_slice());
            }
            let wire = ObservationRef {
                time: obs.time,
                group: self.engine.groups()[i],
                position: obs.state.position.into(),
                velocity: obs.state.velocity.into(),
                deliveries: &self.deliveries,
                messages: &bodies,
            };
            match round {
                None => self.link.send_observation(i as u32, k, &wire)?,
                Some(r) => self.link.send_round_observation(i as u32, k, r, &wire)?,
            }
        }
        self.link.end_observations();
        self.link.flush_remote()?;
        Ok(())
    }

    /// Lockstep: the robot timeout after the tick began; real time: the end of tick `k` on
    /// the wall clock.
    fn deadline(&self, k: u64, tick_start: Instant) -> Instant {
        match self.opts.mode {
            Mode::Lockstep => tick_start + self.timeout,
            Mode::Realtime => self.t0 + self.period * (k as u32 + 1),
        }
    }

    /// Take actions (and bridge traffic) until every action of tick `k` is in (lockstep) or
    /// the deadline passes.
    fn collect_actions(&mut self, k: u64, deadline: Instant) -> Result<(), RuntimeError> {
        loop {
            self.mark_lost_answered();
            let pending = self.got.iter().any(|g| !g);
            if self.opts.mode == Mode::Lockstep && !pending {
                return Ok(());
            }
            let now = Instant::now();
            if now >= deadline {
                return Ok(());
            }
            self.link.wait(deadline - now)?;
            self.receive_actions(k, None)?;
        }
    }

    /// Drain the action service once: actions of tick ≤ `k` fill their slot (a late one holds
    /// over to this tick), bridge reports and claims go to the bridges (claims from `k + 1`).
    ///
    /// During communication round `r` of tick `k` (`round = Some(r)`), that round's answers
    /// fill the round outboxes and mark `got`; tick actions and bridge traffic are handled
    /// the same way in both cases.
    fn receive_actions(&mut self, k: u64, round: Option<u32>) -> Result<(), RuntimeError> {
        self.active.clear();
        self.active.extend_from_slice(self.engine.active());
        let Self {
            engine,
            link,
            bridges,
            got,
            active,
            lateness_ms,
            opts,
            t0,
            t0_ns,
            period,
            remote: link_remote,
            ..
        } = self;
        let mut claims = Vec::new();
        link.receive(|inc| match inc {
            Incoming::BridgeClaim(c) => claims.push(c),
            Incoming::BridgeReport {
                robot,
                tick,
                report,
            } => bridges.report(robot, tick, report),
            Incoming::Hello { .. } | Incoming::RobotsLost(_) => {}
            Incoming::RoundAction {
                robot,
                tick,
                round: r,
                action,
            } => {
                let i = robot as usize;
                if tick == k && round == Some(r) && !got[i] {
                    got[i] = true;
                    engine.round_actions_mut()[i]
                        .outbox
                        .set_channels(action.outbox);
                }
            }
            Incoming::Action {
                robot,
                tick,
                action,
            } => {
                let i = robot as usize;
                if tick > k {
                    return;
                }
                if opts.mode == Mode::Realtime {
                    // a local robot's stamp says when it published; the world may drain it
                    // later (it sleeps until the last answer or the deadline)
                    let due = *t0 + *period * (tick as u32);
                    let due_ns = *t0_ns + (period.as_nanos() as u64) * tick;
                    let ms = if action.sent_ns > 0 && !link_remote[i] {
                        action.sent_ns.saturating_sub(due_ns) as f64 * 1e-6
                    } else {
                        Instant::now().saturating_duration_since(due).as_secs_f64() * 1e3
                    };
                    lateness_ms.push(ms);
                }
                if tick == k && round.is_none() {
                    got[i] = true;
                }
                bridges.action_arrived(i);
                if active[i] {
                    apply(&mut engine.actions_mut()[i], action);
                }
            }
        })?;
        for c in claims {
            bridges.claim(c, k + 1);
        }
        Ok(())
    }

    /// A robot without its action of tick `k` failed if its process is gone (its body by
    /// `--failed-body`); otherwise it is late, and its last action holds (zero-order hold).
    fn settle_missing_actions(&mut self, k: u64) {
        // one poll over the pidfds of every robot without its action (not /proc, robot by
        // robot); a robot without a local pid (0) never ends
        let got = &self.got;
        self.watch.poll((0..got.len()).filter(|&i| !got[i]));
        for i in 0..self.got.len() {
            if self.got[i] {
                continue;
            }
            let pid = self.pids[i];
            if self.watch.ended(i) {
                tracing::warn!("robot {i} (pid {pid}) died at tick {k}");
                self.engine.fail(i, self.opts.failed_body);
            } else {
                self.late[i] += 1;
            }
        }
    }

    /// The bridged robots' actions of tick `k` go to their bridges, with the swarm around
    /// them (for a bridge's barrier certificate).
    fn command_bridges(&mut self, k: u64) -> Result<(), RuntimeError> {
        if !self.bridges.any() {
            return Ok(());
        }
        let mut entries = Vec::new();
        for i in 0..self.got.len() {
            let Some(b) = self.bridges.get(i) else {
                continue;
            };
            if !self.engine.alive()[i] {
                continue;
            }
            let st = self.engine.states()[i];
            entries.push(BridgeEntry {
                robot: i as u32,
                accel: self.engine.actions_mut()[i].accel.into(),
                position: st.position.into(),
                velocity: st.velocity.into(),
                owner: b.owner,
                action_age_s: b
                    .last_action
                    .map_or(f64::INFINITY, |t| t.elapsed().as_secs_f64()),
            });
        }
        let neighbours = self.bridge_neighbours(&entries);
        let sent_unix_ns = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map(|d| d.as_nanos() as i64)
            .unwrap_or(0);
        let command = BridgeCommand {
            time: self.engine.time(),
            dt: self.engine.scenario().dt,
            sent_unix_ns,
            robots: entries,
            neighbours,
        };
        self.link.send_bridge(k, &command)?;
        Ok(())
    }

    /// The alive simulated robots within R_com of a bridged one: [x, y, vx, vy] each.
    fn bridge_neighbours(&self, entries: &[BridgeEntry]) -> Vec<[f64; 4]> {
        let rc = self.engine.scenario().comm_radius;
        let rc2 = rc * rc;
        let st = self.engine.states();
        (0..st.len())
            .filter(|&j| self.engine.alive()[j] && self.bridges.get(j).is_none())
            .filter(|&j| {
                entries
                    .iter()
                    .any(|e| (st[j].position - st[e.robot as usize].position).norm_squared() <= rc2)
            })
            .map(|j| {
                let (p, v) = (st[j].position, st[j].velocity);
                [p.x, p.y, v.x, v.y]
            })
            .collect()
    }

    /// Lockstep: a bridge answers like a robot, with a report made after command `k`. Waits
    /// up to the robot timeout; a bridge that is gone, or a robot silent three ticks running,
    /// fails.
    fn await_bridge_reports(&mut self, k: u64) -> Result<(), RuntimeError> {
        let deadline = Instant::now() + self.timeout;
        loop {
            if !self.bridges.waiting(k, self.engine.alive()) {
                self.bridges.all_reported();
                return Ok(());
            }
            let now = Instant::now();
            if now >= deadline || self.interrupt.is_set() {
                self.bridges.late_reports += 1;
                self.fail_lost_bridges(k, true);
                for i in self.bridges.stalled(k, self.engine.alive()) {
                    self.engine.fail(i, BodyFate::Stop);
                }
                return Ok(());
            }
            self.link.wait(deadline - now)?;
            self.bridges.drain(&mut self.link, k + 1)?;
        }
    }

    /// End the run: continue frozen robots, tell every process to stop, write
    /// `summary.json` with the runtime figures.
    /// After an error that ends the run (a full disk, a lost service): tell the robots and the
    /// bridges to stop, and try to keep the summary, marked interrupted, beside what the CSVs
    /// already hold (with a full disk that may fail too: the caller reports the first error).
    pub fn abort(mut self) {
        let _ = self.link.stop_all(self.engine.tick());
        self.interrupted = true;
        let wall = self.t0.elapsed().as_secs_f64();
        let mut summary = Summary::from_engine(&self.engine, self.opts.mode.as_str(), wall, true);
        self.stats().write_into(&mut summary.runtime);
        let _ = self.rec.flush();
        let _ = swarmseg_world::recorder::write_summary(self.rec.dir(), &summary);
    }

    pub fn finish(mut self) -> Result<Finished, RuntimeError> {
        let wall = self.t0.elapsed().as_secs_f64();
        for &(_, pid) in &self.thaw {
            cli::signal(pid, libc::SIGCONT);
        }
        self.link.stop_all(self.engine.tick())?;
        let mut summary = Summary::from_engine(
            &self.engine,
            self.opts.mode.as_str(),
            wall,
            self.interrupted,
        );
        self.stats().write_into(&mut summary.runtime);
        let status = self.status();
        self.rec.finish(&summary)?;
        Ok(Finished {
            pids: self.pids.clone(),
            status,
            interrupted: self.interrupted,
        })
    }

    /// The figures `summary.json` gets under `runtime`.
    pub fn stats(&mut self) -> RuntimeStats {
        let n = self.late.len();
        let late_total: u64 = self.late.iter().sum();
        let ticks = self.engine.progress().ticks_run.max(1) as f64;
        let realtime = (self.opts.mode == Mode::Realtime).then(|| RealtimeStats {
            rate_hz: self.opts.rate,
            lateness_ms_p50: self.lateness_ms.quantile(0.5),
            lateness_ms_p99: self.lateness_ms.quantile(0.99),
            publish_ms_p50: self.publish_ms.quantile(0.5),
            publish_ms_p99: self.publish_ms.quantile(0.99),
            world_late_ticks: self.world_late_ticks,
        });
        RuntimeStats {
            robot_processes: n,
            ready_seconds: self.ready_seconds,
            robot_timeout_seconds: self.robot_timeout,
            realtime,
            late_actions: late_total,
            late_fraction: late_total as f64 / (ticks * n as f64),
            late_actions_per_robot: self.late.clone(),
            rejected_payloads: self.link.rejected.total(),
            rejected_by_reason: self.link.rejected.nonzero().collect(),
            bridges: BridgeStats::of(&self.bridges),
            robot_pids: self.pids.clone(),
            live_frames_published: self.live.as_ref().map_or(0, |l| l.sent),
            live_frames_dropped: self.live.as_ref().map_or(0, |l| l.dropped),
            lost_hosts: self.lost_hosts.clone(),
        }
    }
}

/// An action off the wire into the engine's slot of the robot.
fn apply(slot: &mut Action<Raw>, a: ActionWire) {
    slot.accel = a.accel.into();
    slot.columns = a.columns;
    slot.virtual_point = a.virtual_point.map(Into::into);
    slot.outbox.set_channels(a.outbox);
}
