//! The world side: one publisher per robot observation service, the action subscriber, and
//! the run's [`Bell`] (the wake-ups of every tick, created here).

use crate::bell::Bell;
use crate::registry::RunInfo;
use crate::services::{self, EVENT_STOP, EVENT_TICK, Event, PubSub};
use crate::wire::{
    self, ActionWire, Batch, BridgeClaim, BridgeCommand, BridgeReport, Frame, Header, Hello, Kind,
    ObservationRef, RobotsLost,
};
use crate::{IpcError, ice};
use iceoryx2::identifiers::UniquePublisherId;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::port::update_connections::UpdateConnections;
use iceoryx2::prelude::*;
use std::time::{Duration, Instant};

/// What arrived on the action service.
#[derive(Debug)]
pub enum Incoming {
    Hello {
        robot: u32,
        pid: u32,
    },
    Action {
        robot: u32,
        tick: u64,
        action: ActionWire,
    },
    /// A bridge takes over some bodies.
    BridgeClaim(BridgeClaim),
    /// A bridged robot's measured state; `tick` is the last command tick the bridge had.
    BridgeReport {
        robot: u32,
        tick: u64,
        report: BridgeReport,
    },
    /// A robot's broadcasts of communication round `round` of `tick`.
    RoundAction {
        robot: u32,
        tick: u64,
        round: u32,
        action: ActionWire,
    },
    /// The uplink says a host is gone: its robots fail (docs/multihost.md).
    RobotsLost(RobotsLost),
}

/// Why the world refused a sample of the action service (`rejected_by_reason` in
/// `summary.json`; docs/protocol.md, "What the world refuses").
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Reject {
    /// The header's run tag is another run's.
    WrongRun,
    /// A robot id the run does not have (or a bridge claim naming one).
    UnknownRobot,
    /// `Header::body_len` differs from the payload's length.
    BadLength,
    /// A kind the world does not take.
    UnknownKind,
    /// The body does not decode as its kind's type.
    Undecodable,
    /// A hello or bridge claim of another protocol version.
    WrongProtocol,
    /// An acceleration or a reported state that is not finite.
    NonFinite,
    /// An action (or hello) for robot i from another publisher than the one robot i said hello
    /// from: another process speaking for robot i.
    ForeignPublisher,
}

impl Reject {
    pub const ALL: [Reject; 8] = [
        Reject::WrongRun,
        Reject::UnknownRobot,
        Reject::BadLength,
        Reject::UnknownKind,
        Reject::Undecodable,
        Reject::WrongProtocol,
        Reject::NonFinite,
        Reject::ForeignPublisher,
    ];

    pub fn name(self) -> &'static str {
        match self {
            Reject::WrongRun => "wrong_run",
            Reject::UnknownRobot => "unknown_robot",
            Reject::BadLength => "bad_length",
            Reject::UnknownKind => "unknown_kind",
            Reject::Undecodable => "undecodable",
            Reject::WrongProtocol => "wrong_protocol",
            Reject::NonFinite => "non_finite",
            Reject::ForeignPublisher => "foreign_publisher",
        }
    }
}

/// Refused samples counted by [`Reject`] reason.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Rejections([u64; Reject::ALL.len()]);

impl Rejections {
    pub fn add(&mut self, why: Reject) {
        self.0[why as usize] += 1;
    }

    pub fn get(&self, why: Reject) -> u64 {
        self.0[why as usize]
    }

    pub fn total(&self) -> u64 {
        self.0.iter().sum()
    }

    /// (reason, count) for every reason that occurred.
    pub fn nonzero(&self) -> impl Iterator<Item = (&'static str, u64)> + '_ {
        Reject::ALL
            .iter()
            .map(|&r| (r.name(), self.get(r)))
            .filter(|&(_, c)| c > 0)
    }
}

/// What the world checks a sample of the action service against.
struct Gate {
    tag: u64,
    robots: u32,
    /// The publisher each robot said hello from: its actions are taken from it alone.
    owners: Vec<Option<UniquePublisherId>>,
    /// Robots whose hello did not decode or named another protocol version.
    bad_hellos: Vec<u32>,
}

impl Gate {
    /// One sample of the action service: to `f`, or the reason it is refused.
    fn accept(
        &mut self,
        h: &Header,
        body: &[u8],
        from: UniquePublisherId,
        f: &mut impl FnMut(Incoming),
    ) -> Result<(), Reject> {
        if h.run != self.tag {
            return Err(Reject::WrongRun);
        }
        if h.robot >= self.robots {
            return Err(Reject::UnknownRobot);
        }
        if h.body_len as usize != body.len() {
            return Err(Reject::BadLength);
        }
        let owner = &mut self.owners[h.robot as usize];
        let owned = *owner == Some(from);
        match Kind::from_u32(h.kind).ok_or(Reject::UnknownKind)? {
            Kind::Hello => {
                let hello = wire::decode::<Hello>(body).map_err(|_| Reject::Undecodable);
                match hello {
                    Ok(hello) if hello.protocol == wire::PROTOCOL_VERSION => {
                        match owner {
                            None => *owner = Some(from),
                            Some(_) if owned => {}
                            Some(_) => return Err(Reject::ForeignPublisher),
                        }
                        f(Incoming::Hello {
                            robot: h.robot,
                            pid: hello.pid,
                        });
                    }
                    Ok(_) if owner.is_some() => return Err(Reject::WrongProtocol),
                    other => {
                        // before the run: a robot binary of another version (an error that
                        // ends the start-up, see `wait_ready`)
                        self.bad_hellos.push(h.robot);
                        return Err(other.map_or(Reject::Undecodable, |_| Reject::WrongProtocol));
                    }
                }
            }
            Kind::Action | Kind::RoundAction if !owned => return Err(Reject::ForeignPublisher),
            Kind::Action => {
                let a = wire::decode::<ActionWire>(body).map_err(|_| Reject::Undecodable)?;
                if !a.accel.iter().all(|x| x.is_finite()) {
                    return Err(Reject::NonFinite);
                }
                f(Incoming::Action {
                    robot: h.robot,
                    tick: h.tick,
                    action: a,
                });
            }
            Kind::RoundAction => {
                let a = wire::decode::<ActionWire>(body).map_err(|_| Reject::Undecodable)?;
                f(Incoming::RoundAction {
                    robot: h.robot,
                    tick: h.tick,
                    round: h.round,
                    action: a,
                });
            }
            Kind::BridgeClaim => {
                let c = wire::decode::<BridgeClaim>(body).map_err(|_| Reject::Undecodable)?;
                if c.protocol != wire::PROTOCOL_VERSION {
                    return Err(Reject::WrongProtocol);
                }
                if !c.robots.iter().all(|&r| r < self.robots) {
                    return Err(Reject::UnknownRobot);
                }
                f(Incoming::BridgeClaim(c));
            }
            Kind::BridgeReport => {
                let r = wire::decode::<BridgeReport>(body).map_err(|_| Reject::Undecodable)?;
                if !r.position.iter().chain(&r.velocity).all(|x| x.is_finite()) {
                    return Err(Reject::NonFinite);
                }
                f(Incoming::BridgeReport {
                    robot: h.robot,
                    tick: h.tick,
                    report: r,
                });
            }
            Kind::RobotsLost => {
                let l = wire::decode::<RobotsLost>(body).map_err(|_| Reject::Undecodable)?;
                if !l.robots.iter().all(|&r| r < self.robots) {
                    return Err(Reject::UnknownRobot);
                }
                // only the publisher every one of these robots said hello from
                if !l
                    .robots
                    .iter()
                    .all(|&r| self.owners[r as usize] == Some(from))
                {
                    return Err(Reject::ForeignPublisher);
                }
                f(Incoming::RobotsLost(l));
            }
            Kind::Observation
            | Kind::Stop
            | Kind::BridgeCommand
            | Kind::RoundObservation
            | Kind::LiveFrame => {
                return Err(Reject::UnknownKind);
            }
        }
        Ok(())
    }
}

pub struct WorldLink {
    obs_pubs: Vec<Publisher<ipc::Service, [u8], Header>>,
    /// One per action service (`swarmseg/act/<s>`, [`services::ACTION_SHARD`] robots each).
    act_subs: Vec<Subscriber<ipc::Service, [u8], Header>>,
    /// The bridges' and the uplink's samples (`swarmseg/act-bulk`).
    bulk_sub: Subscriber<ipc::Service, [u8], Header>,
    bell: Bell,
    /// Observations published to local robots since [`WorldLink::begin_observations`].
    sent_local: u32,
    bridge_pub: Publisher<ipc::Service, [u8], Header>,
    bridge_wake: Notifier<ipc::Service>,
    _services: (Vec<PubSub>, Vec<PubSub>, PubSub, PubSub, Event),
    _node: Node<ipc::Service>,
    seq: u64,
    buf: Vec<u8>,
    /// Samples refused, by reason.
    pub rejected: Rejections,

    gate: Gate,
    /// Bridge claims that arrived while waiting for the robots' hellos.
    pub early_claims: Vec<BridgeClaim>,
    /// Robots on other hosts (`RunInfo::remote_robots`): their samples go into `batch`, and
    /// the uplink carries the batch (one sample per tick or round) to their hosts.
    remote: Vec<bool>,
    #[allow(clippy::type_complexity)]
    uplink: Option<(
        Publisher<ipc::Service, [u8], Header>,
        Notifier<ipc::Service>,
        (PubSub, Event),
    )>,
    batch: Batch,
    /// Hosts the uplink reported gone (any drain of the action service may find one; the
    /// driver takes them at its next step).
    pub lost: Vec<RobotsLost>,
}

impl WorldLink {
    pub fn create(info: &RunInfo) -> Result<Self, IpcError> {
        let n = info.robots as usize;
        let node = services::node(&info.prefix, "swarmseg-world")?;
        let mut obs_services = Vec::with_capacity(n);
        let mut obs_pubs = Vec::with_capacity(n);
        for i in 0..n {
            let s = services::observation_service(&node, i)?;
            obs_pubs.push(services::observation_publisher(&s)?);
            obs_services.push(s);
        }
        let (actions, act_subs) = services::action_subscribers(&node, n)?;
        let bulk = services::bulk_service(&node, n)?;
        let bulk_sub = services::bulk_subscriber(&bulk, n)?;
        let bell = Bell::create(&info.prefix, info.robots)?;
        let bridge = services::bridge_service(&node)?;
        let bridge_pub = ice!(
            bridge
                .publisher_builder()
                .initial_max_slice_len(1024)
                .allocation_strategy(AllocationStrategy::PowerOfTwo)
                .max_loaned_samples(2)
                .create(),
            "bridge publisher"
        )?;
        let bw = services::bridge_wake_service(&node)?;
        let bridge_wake = ice!(bw.notifier_builder().create(), "bridge wake notifier")?;
        let mut remote = vec![false; n];
        for &r in &info.remote_robots {
            if let Some(x) = remote.get_mut(r as usize) {
                *x = true;
            }
        }
        let uplink = if info.remote_robots.is_empty() {
            None
        } else {
            let (s, e) = (
                services::uplink_service(&node)?,
                services::uplink_wake_service(&node)?,
            );
            let p = ice!(
                s.publisher_builder()
                    .initial_max_slice_len(4096)
                    .allocation_strategy(AllocationStrategy::PowerOfTwo)
                    .max_loaned_samples(2)
                    .create(),
                "uplink publisher"
            )?;
            let w = ice!(e.notifier_builder().create(), "uplink wake notifier")?;
            Some((p, w, (s, e)))
        };
        services::restrict_to_owner(&info.prefix);
        Ok(Self {
            obs_pubs,
            act_subs,
            bulk_sub,
            bell,
            sent_local: 0,
            bridge_pub,
            bridge_wake,
            _services: (obs_services, actions, bulk, bridge, bw),
            _node: node,
            seq: 0,
            buf: Vec::new(),
            rejected: Rejections::default(),
            gate: Gate {
                tag: wire::run_tag(&info.run_id),
                robots: info.robots,
                owners: vec![None; n],
                bad_hellos: Vec::new(),
            },
            early_claims: Vec::new(),
            remote,
            uplink,
            batch: Vec::new(),
            lost: Vec::new(),
        })
    }

    /// The live-view publisher of this run, on the world's node.
    pub fn live_publisher(&self, info: &RunInfo) -> Result<crate::live::LivePublisher, IpcError> {
        let p = crate::live::LivePublisher::create(&self._node, info)?;
        services::restrict_to_owner(&info.prefix);
        Ok(p)
    }

    /// Publish robot i's observation of `tick`.
    pub fn send_observation(
        &mut self,
        robot: u32,
        tick: u64,
        obs: &ObservationRef<'_>,
    ) -> Result<(), IpcError> {
        wire::encode(obs, &mut self.buf);
        self.send(robot, tick, 0, Kind::Observation)?;
        self.wake(robot);
        Ok(())
    }

    /// Publish robot i's observation of communication round `round` of `tick`.
    pub fn send_round_observation(
        &mut self,
        robot: u32,
        tick: u64,
        round: u32,
        obs: &ObservationRef<'_>,
    ) -> Result<(), IpcError> {
        wire::encode(obs, &mut self.buf);
        self.send(robot, tick, round, Kind::RoundObservation)?;
        self.wake(robot);
        Ok(())
    }

    /// Before a tick's (or round's) observations are published: no robot's answer wakes the
    /// world until [`WorldLink::end_observations`].
    pub fn begin_observations(&mut self) {
        self.sent_local = 0;
        self.bell.publishing(true);
    }

    /// After they are: the last of the local robots it woke wakes the world (in both modes:
    /// in real time the world times each action by its stamp, not by when it drains it).
    pub fn end_observations(&mut self) {
        self.bell.publishing_done(self.sent_local);
    }

    fn send(&mut self, robot: u32, tick: u64, round: u32, kind: Kind) -> Result<(), IpcError> {
        let p = &self.obs_pubs[robot as usize];
        let body = if matches!(kind, Kind::Observation | Kind::RoundObservation) {
            &self.buf[..]
        } else {
            &[][..]
        };
        let header = Header {
            run: self.gate.tag,
            tick,
            seq: self.seq,
            robot,
            kind: kind as u32,
            body_len: body.len() as u32,
            round,
        };
        self.seq += 1;
        if matches!(kind, Kind::Observation | Kind::RoundObservation)
            && !self.remote[robot as usize]
        {
            self.sent_local += 1;
        }
        if self.remote[robot as usize] {
            self.batch.push(Frame {
                header,
                body: body.to_vec(),
            });
            return Ok(());
        }
        let mut s = ice!(p.loan_slice_uninit(body.len()), "loan observation")?;
        *s.user_header_mut() = header;
        ice!(s.write_from_slice(body).send(), "send observation")?;
        Ok(())
    }

    /// Hand the samples of the robots on other hosts to the uplink: one sample holding them
    /// all, and one wake-up. Called after each tick's (or round's) observations and by
    /// [`WorldLink::stop_all`]; nothing happens when no robot is remote.
    pub fn flush_remote(&mut self) -> Result<(), IpcError> {
        let Some((p, w, _)) = &self.uplink else {
            return Ok(());
        };
        if self.batch.is_empty() {
            return Ok(());
        }
        wire::encode(&self.batch, &mut self.buf);
        self.batch.clear();
        let mut s = ice!(p.loan_slice_uninit(self.buf.len()), "loan uplink batch")?;
        *s.user_header_mut() = Header {
            run: self.gate.tag,
            tick: 0,
            seq: self.seq,
            robot: 0,
            kind: Kind::Observation as u32,
            body_len: self.buf.len() as u32,
            round: 0,
        };
        self.seq += 1;
        ice!(s.write_from_slice(&self.buf).send(), "send uplink batch")?;
        ice!(
            w.notify_with_custom_event_id(EventId::new(EVENT_TICK)),
            "wake uplink"
        )?;
        Ok(())
    }

    fn wake(&self, robot: u32) {
        if !self.remote[robot as usize] {
            self.bell.wake(robot);
        }
    }

    /// Tell every robot and every bridge to exit (a Stop sample, the bell's stop flag and a
    /// wake-up; the bridges' Stop event).
    pub fn stop_all(&mut self, tick: u64) -> Result<(), IpcError> {
        for r in 0..self.gate.robots {
            let _ = self.send(r, tick, 0, Kind::Stop);
        }
        self.bell.stop_all();
        let _ = self.flush_remote();
        self.buf.clear();
        let _ = self.publish_bridge(tick, Kind::Stop);
        Ok(())
    }

    /// Forward tick `tick`'s commands of the bridged robots to the bridges.
    pub fn send_bridge(&mut self, tick: u64, cmd: &BridgeCommand) -> Result<(), IpcError> {
        wire::encode(cmd, &mut self.buf);
        self.publish_bridge(tick, Kind::BridgeCommand)
    }

    fn publish_bridge(&mut self, tick: u64, kind: Kind) -> Result<(), IpcError> {
        ice!(
            self.bridge_pub.update_connections(),
            "connect bridge publisher"
        )?;
        let body = &self.buf[..];
        let mut s = ice!(self.bridge_pub.loan_slice_uninit(body.len()), "loan bridge")?;
        *s.user_header_mut() = Header {
            run: self.gate.tag,
            tick,
            seq: self.seq,
            robot: 0,
            kind: kind as u32,
            body_len: body.len() as u32,
            round: 0,
        };
        self.seq += 1;
        ice!(s.write_from_slice(body).send(), "send bridge")?;
        let id = if kind == Kind::Stop {
            EVENT_STOP
        } else {
            EVENT_TICK
        };
        ice!(
            self.bridge_wake
                .notify_with_custom_event_id(EventId::new(id)),
            "wake bridge"
        )?;
        Ok(())
    }

    /// Block until something answered on the bell (or `timeout`, at most 100 ms); true if
    /// something did. In lockstep a tick's robots wake the world once, with the last answer.
    pub fn wait(&self, timeout: Duration) -> Result<bool, IpcError> {
        Ok(self.bell.wait(timeout))
    }

    /// Drain the action services (the robots', shard by shard, then the bulk one): valid
    /// samples go to `f`, invalid ones are counted.
    pub fn receive(&mut self, mut f: impl FnMut(Incoming)) -> Result<(), IpcError> {
        for sub in self.act_subs.iter().chain([&self.bulk_sub]) {
            while let Some(sample) = ice!(sub.receive(), "receive action")? {
                let h = *sample.user_header();
                let body: &[u8] = sample.payload();
                let from = sample.header().publisher_id();
                let lost = &mut self.lost;
                // a lost host is kept here, whichever drain finds it (bridges', rounds', ticks')
                let mut route = |inc: Incoming| match inc {
                    Incoming::RobotsLost(l) => lost.push(l),
                    other => f(other),
                };
                if let Err(why) = self.gate.accept(&h, body, from, &mut route) {
                    self.rejected.add(why);
                }
            }
        }
        Ok(())
    }

    /// Wait until every robot said hello, then connect the observation publishers.
    /// Returns the robots' pids. `interrupted` is polled between waits.
    pub fn wait_ready(
        &mut self,
        timeout: Duration,
        interrupted: &dyn Fn() -> bool,
    ) -> Result<Vec<u32>, IpcError> {
        let n = self.gate.robots as usize;
        let mut pids = vec![0u32; n];
        // a bitmap, not pids[i] == 0: robots on other hosts say hello with pid 0
        let mut said = vec![false; n];
        let mut ready = 0;
        let t0 = Instant::now();
        while ready < n {
            if interrupted() {
                return Err(IpcError::Interrupted);
            }
            if t0.elapsed() > timeout {
                // a robot binary of another protocol may open services this world never
                // made (protocol 8 split `swarmseg/act` into shards) and say hello unheard
                let hint = if ready == 0 {
                    " (none said hello: if the robot binary is from another swarmseg build, \
                     rebuild every binary from one commit)"
                } else {
                    ""
                };
                return Err(IpcError::Timeout {
                    what: format!("{} of {n} robots to connect{hint}", n - ready),
                    seconds: timeout.as_secs_f64(),
                });
            }
            self.wait(Duration::from_millis(50))?;
            let mut claims = Vec::new();
            self.receive(|inc| match inc {
                Incoming::Hello { robot, pid } if !said[robot as usize] => {
                    said[robot as usize] = true;
                    pids[robot as usize] = pid;
                    ready += 1;
                }
                Incoming::BridgeClaim(c) => claims.push(c),
                _ => {}
            })?;
            self.early_claims.extend(claims);
            if let Some(&r) = self.gate.bad_hellos.first() {
                return Err(IpcError::Malformed(format!(
                    "robot {r} said hello in another protocol than this world's (version {}): \
                     rebuild the robot binary from this swarmseg",
                    wire::PROTOCOL_VERSION
                )));
            }
        }
        for p in &self.obs_pubs {
            ice!(p.update_connections(), "connect observation publisher")?;
        }
        if let Some((p, _, _)) = &self.uplink {
            ice!(p.update_connections(), "connect uplink publisher")?;
        }
        Ok(pids)
    }
}
