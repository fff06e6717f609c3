//! The world's view of its bridges (docs/bridge.md): who owns which body, the latest report of
//! each, and the bookkeeping that ends up in `summary.json`.

use std::time::{Duration, Instant};
use swarmseg_ipc::IpcError;
use swarmseg_ipc::wire::{BridgeClaim, BridgeReport};
use swarmseg_ipc::world::{Incoming, WorldLink};

/// A robot whose body a bridge owns.
#[derive(Debug, Default)]
pub(crate) struct Bridged {
    /// The latest report and when it arrived.
    pub last: Option<(Instant, BridgeReport)>,
    pub applied_seq: u64,
    /// Header tick of the latest report (the last command tick the bridge had forwarded).
    pub latest_tick: u64,
    pub reports: u64,
    pub out_of_order: u64,
    /// Ticks at which the latest report was older than `bridge.stale_after`.
    pub stale_ticks: u64,
    /// The pid of the bridge that owns the robot.
    pub owner: u32,
    /// When the robot's controller last delivered an action (any tick).
    pub last_action: Option<Instant>,
    /// Consecutive lockstep ticks that ended without this robot's report.
    pub late_streak: u32,
}

/// A bridge whose process died or stalled.
#[derive(Debug, Clone)]
pub(crate) struct LostBridge {
    pub name: String,
    pub pid: u32,
    pub tick: u64,
}

/// Every bridge of the run.
#[derive(Debug, Default)]
pub(crate) struct Bridges {
    pub robots: Vec<Option<Bridged>>,
    pub claims: Vec<BridgeClaim>,
    pub refused_claims: u64,
    pub stale_after: f64,
    /// Lockstep ticks that ended without a fresh report of every bridged robot.
    pub late_reports: u64,
    pub lost: Vec<LostBridge>,
    /// Reports from a bridge that does not own the robot.
    pub foreign_reports: u64,
    /// Bridged robots failed because lockstep waited for them 3 ticks running: (robot, tick).
    pub stalled: Vec<(u32, u64)>,
    last_check: Option<Instant>,
}

impl Bridges {
    pub fn new(robots: usize, stale_after: f64) -> Self {
        Self {
            robots: (0..robots).map(|_| None).collect(),
            stale_after,
            ..Self::default()
        }
    }

    pub fn any(&self) -> bool {
        self.robots.iter().any(Option::is_some)
    }

    /// Did anything bridge-related happen in this run (then the summary has a bridge part)?
    pub fn ever(&self) -> bool {
        self.any() || !self.claims.is_empty() || !self.lost.is_empty() || !self.stalled.is_empty()
    }

    pub fn get(&self, robot: usize) -> Option<&Bridged> {
        self.robots[robot].as_ref()
    }

    pub fn claim(&mut self, c: BridgeClaim, k: u64) {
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
        tracing::info!(
            "bridge {:?} (pid {}) owns robots {:?} from tick {k}",
            c.name,
            c.pid,
            c.robots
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

    pub fn report(&mut self, robot: u32, tick: u64, r: BridgeReport) {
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

    /// The controller of robot `i` delivered an action (the bridge learns its age).
    pub fn action_arrived(&mut self, i: usize) {
        if let Some(b) = self.robots[i].as_mut() {
            b.last_action = Some(Instant::now());
        }
    }

    /// Bridges whose process is gone: their robots are released and returned so the caller
    /// can fail them (a body nobody measures any more is not part of the swarm). Checked at
    /// most every 100 ms unless `now`.
    pub fn reap(&mut self, k: u64, now: bool) -> Vec<u32> {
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
            if self.lost.iter().any(|l| l.pid == c.pid) || swarmseg_ipc::pid_alive(c.pid) {
                continue;
            }
            tracing::warn!(
                "bridge {:?} (pid {}) is gone at tick {k}: robots {:?} fail",
                c.name,
                c.pid,
                c.robots
            );
            out.extend(&c.robots);
            self.lost.push(LostBridge {
                name: c.name.clone(),
                pid: c.pid,
                tick: k,
            });
        }
        for &r in &out {
            self.robots[r as usize] = None;
        }
        out
    }

    /// Bridged robots still waited for after command `k` went out, alive per `alive`.
    pub fn waiting(&self, k: u64, alive: &[bool]) -> bool {
        self.robots
            .iter()
            .enumerate()
            .any(|(i, b)| b.as_ref().is_some_and(|b| b.latest_tick < k) && alive[i])
    }

    /// Robots that missed their report of tick `k` three lockstep ticks running: released and
    /// returned, to fail like the robots of a dead bridge.
    pub fn stalled(&mut self, k: u64, alive: &[bool]) -> Vec<usize> {
        let mut out = Vec::new();
        for (i, slot) in self.robots.iter_mut().enumerate() {
            let stalled = match slot.as_mut() {
                Some(b) if b.latest_tick < k && alive[i] => {
                    b.late_streak += 1;
                    b.late_streak >= 3
                }
                _ => false,
            };
            if stalled {
                tracing::warn!("no report of bridged robot {i} for 3 ticks: it fails");
                self.stalled.push((i as u32, k));
                *slot = None;
                out.push(i);
            }
        }
        out
    }

    /// Every bridged robot answered in time: their late streaks end.
    pub fn all_reported(&mut self) {
        for b in self.robots.iter_mut().flatten() {
            b.late_streak = 0;
        }
    }

    /// Take what bridges sent (claims take effect at tick `k`); robots' samples are not
    /// expected here and are dropped.
    pub fn drain(&mut self, link: &mut WorldLink, k: u64) -> Result<(), IpcError> {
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

    /// The robots of `ids` that are claimed but have no report yet.
    pub fn unmeasured(&self, ids: &[u32]) -> Vec<u32> {
        ids.iter()
            .copied()
            .filter(|&r| {
                self.robots[r as usize]
                    .as_ref()
                    .is_some_and(|b| b.last.is_none())
            })
            .collect()
    }

    pub fn covers(&self, ids: &[u32]) -> bool {
        ids.iter().all(|&r| self.robots[r as usize].is_some())
    }
}
