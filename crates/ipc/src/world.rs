//! The world side: one publisher per robot observation service, the action subscriber, the
//! per-robot `wake` notifiers and the `done` listener.

use crate::registry::RunInfo;
use crate::services::{self, EVENT_STOP, EVENT_TICK, Event, PubSub};
use crate::wire::{
    self, ActionWire, BridgeClaim, BridgeCommand, BridgeReport, Header, Hello, Kind, ObservationRef,
};
use crate::{IpcError, ice};
use iceoryx2::port::listener::{Listener, ListenerWaitError};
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
}

pub struct WorldLink {
    obs_pubs: Vec<Publisher<ipc::Service, [u8], Header>>,
    act_sub: Subscriber<ipc::Service, [u8], Header>,
    wake_notifiers: Vec<Notifier<ipc::Service>>,
    done_listener: Listener<ipc::Service>,
    bridge_pub: Publisher<ipc::Service, [u8], Header>,
    bridge_wake: Notifier<ipc::Service>,
    _services: (Vec<PubSub>, PubSub, Vec<Event>, Event, PubSub, Event),
    _node: Node<ipc::Service>,
    tag: u64,
    robots: u32,
    seq: u64,
    buf: Vec<u8>,
    /// Samples rejected: wrong run, bad header, bad length, undecodable body.
    pub rejected: u64,
    /// Robots whose hello did not decode or named another protocol version.
    bad_hellos: Vec<u32>,
    /// Bridge claims that arrived while waiting for the robots' hellos.
    pub early_claims: Vec<BridgeClaim>,
}

impl WorldLink {
    pub fn create(info: &RunInfo) -> Result<Self, IpcError> {
        let n = info.robots as usize;
        let cfg = services::config(&info.prefix)?;
        let node = ice!(
            NodeBuilder::new()
                .name(&ice!(NodeName::new("swarmseg-world"), "node name")?)
                .config(&cfg)
                .signal_handling_mode(SignalHandlingMode::Disabled)
                .create::<ipc::Service>(),
            "world node"
        )?;
        let mut obs_services = Vec::with_capacity(n);
        let mut obs_pubs = Vec::with_capacity(n);
        for i in 0..n {
            let s = services::observation_service(&node, i)?;
            obs_pubs.push(ice!(
                s.publisher_builder()
                    .initial_max_slice_len(4096)
                    .allocation_strategy(AllocationStrategy::PowerOfTwo)
                    .max_loaned_samples(2)
                    .create(),
                "observation publisher"
            )?);
            obs_services.push(s);
        }
        let actions = services::action_service(&node, n)?;
        let act_sub = ice!(
            actions
                .subscriber_builder()
                .buffer_size(4 * n + 16)
                .create(),
            "action subscriber"
        )?;
        let mut wake_services = Vec::with_capacity(n);
        let mut wake_notifiers = Vec::with_capacity(n);
        for i in 0..n {
            let w = services::wake_service(&node, i)?;
            wake_notifiers.push(ice!(w.notifier_builder().create(), "wake notifier")?);
            wake_services.push(w);
        }
        let done = services::done_service(&node, n)?;
        let done_listener = ice!(done.listener_builder().create(), "done listener")?;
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
        Ok(Self {
            obs_pubs,
            act_sub,
            wake_notifiers,
            done_listener,
            bridge_pub,
            bridge_wake,
            _services: (obs_services, actions, wake_services, done, bridge, bw),
            _node: node,
            tag: wire::run_tag(&info.run_id),
            robots: info.robots,
            seq: 0,
            buf: Vec::new(),
            rejected: 0,
            bad_hellos: Vec::new(),
            early_claims: Vec::new(),
        })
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
        self.wake(robot, EVENT_TICK)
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
        self.wake(robot, EVENT_TICK)
    }

    fn send(&mut self, robot: u32, tick: u64, round: u32, kind: Kind) -> Result<(), IpcError> {
        let p = &self.obs_pubs[robot as usize];
        let body = if matches!(kind, Kind::Observation | Kind::RoundObservation) {
            &self.buf[..]
        } else {
            &[][..]
        };
        let mut s = ice!(p.loan_slice_uninit(body.len()), "loan observation")?;
        *s.user_header_mut() = Header {
            run: self.tag,
            tick,
            seq: self.seq,
            robot,
            kind: kind as u32,
            body_len: body.len() as u32,
            round,
        };
        self.seq += 1;
        ice!(s.write_from_slice(body).send(), "send observation")?;
        Ok(())
    }

    fn wake(&self, robot: u32, event: usize) -> Result<(), IpcError> {
        ice!(
            self.wake_notifiers[robot as usize].notify_with_custom_event_id(EventId::new(event)),
            "wake robot"
        )?;
        Ok(())
    }

    /// Tell every robot and every bridge to exit (a Stop sample and a Stop event).
    pub fn stop_all(&mut self, tick: u64) -> Result<(), IpcError> {
        for r in 0..self.robots {
            let _ = self.send(r, tick, 0, Kind::Stop);
            let _ = self.wake(r, EVENT_STOP);
        }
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
            run: self.tag,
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

    /// Block until a robot notifies (or `timeout`); true if something arrived.
    pub fn wait(&self, timeout: Duration) -> Result<bool, IpcError> {
        let mut any = false;
        match self.done_listener.timed_wait(|_| any = true, timeout) {
            // a signal (Ctrl-C) cut the wait short: the caller checks its flag
            Ok(_) | Err(ListenerWaitError::InterruptSignal) => Ok(any),
            Err(e) => Err(IpcError::Iceoryx {
                what: "wait for robots",
                detail: format!("{e:?}"),
            }),
        }
    }

    /// Drain the action service: valid samples go to `f`, invalid ones are counted.
    pub fn receive(&mut self, mut f: impl FnMut(Incoming)) -> Result<(), IpcError> {
        loop {
            let sample = match self.act_sub.receive() {
                Ok(Some(s)) => s,
                Ok(None) => return Ok(()),
                Err(e) => {
                    return Err(IpcError::Iceoryx {
                        what: "receive action",
                        detail: format!("{e:?}"),
                    });
                }
            };
            let h = *sample.user_header();
            let body: &[u8] = sample.payload();
            if h.run != self.tag || h.robot >= self.robots || h.body_len as usize != body.len() {
                self.rejected += 1;
                continue;
            }
            match Kind::from_u32(h.kind) {
                Some(Kind::Hello) => match wire::decode::<Hello>(body) {
                    Ok(hello) if hello.protocol == wire::PROTOCOL_VERSION => f(Incoming::Hello {
                        robot: h.robot,
                        pid: hello.pid,
                    }),
                    _ => {
                        self.rejected += 1;
                        self.bad_hellos.push(h.robot);
                    }
                },
                Some(Kind::Action) => match wire::decode::<ActionWire>(body) {
                    Ok(a) if a.accel.iter().all(|x| x.is_finite()) => f(Incoming::Action {
                        robot: h.robot,
                        tick: h.tick,
                        action: a,
                    }),
                    _ => self.rejected += 1,
                },
                Some(Kind::RoundAction) => match wire::decode::<ActionWire>(body) {
                    Ok(a) => f(Incoming::RoundAction {
                        robot: h.robot,
                        tick: h.tick,
                        round: h.round,
                        action: a,
                    }),
                    _ => self.rejected += 1,
                },
                Some(Kind::BridgeClaim) => match wire::decode::<BridgeClaim>(body) {
                    Ok(c)
                        if c.protocol == wire::PROTOCOL_VERSION
                            && c.robots.iter().all(|&r| r < self.robots) =>
                    {
                        f(Incoming::BridgeClaim(c))
                    }
                    _ => self.rejected += 1,
                },
                Some(Kind::BridgeReport) => match wire::decode::<BridgeReport>(body) {
                    Ok(r) if r.position.iter().chain(&r.velocity).all(|x| x.is_finite()) => {
                        f(Incoming::BridgeReport {
                            robot: h.robot,
                            tick: h.tick,
                            report: r,
                        })
                    }
                    _ => self.rejected += 1,
                },
                _ => self.rejected += 1,
            }
        }
    }

    /// Wait until every robot said hello, then connect the observation publishers.
    /// Returns the robots' pids. `interrupted` is polled between waits.
    pub fn wait_ready(
        &mut self,
        timeout: Duration,
        interrupted: &dyn Fn() -> bool,
    ) -> Result<Vec<u32>, IpcError> {
        let n = self.robots as usize;
        let mut pids = vec![0u32; n];
        let mut ready = 0;
        let t0 = Instant::now();
        while ready < n {
            if interrupted() {
                return Err(IpcError::Interrupted);
            }
            if t0.elapsed() > timeout {
                return Err(IpcError::Timeout {
                    what: format!("{} of {n} robots to connect", n - ready),
                    seconds: timeout.as_secs_f64(),
                });
            }
            self.wait(Duration::from_millis(50))?;
            let mut claims = Vec::new();
            self.receive(|inc| match inc {
                Incoming::Hello { robot, pid } if pids[robot as usize] == 0 => {
                    pids[robot as usize] = pid;
                    ready += 1;
                }
                Incoming::BridgeClaim(c) => claims.push(c),
                _ => {}
            })?;
            self.early_claims.extend(claims);
            if let Some(&r) = self.bad_hellos.first() {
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
        Ok(pids)
    }
}
