//! The robot side, as a library: [`RobotLink`] connects robot K of a run; [`run_robot`] loops
//! on observations until the world says stop (or dies), calling any [`Controller`]. A user's
//! own robot binary is `RobotLink::connect` + their controller + `run_robot`
//! (`examples/custom-robot`).

use crate::registry::RunInfo;
use crate::services::{self, EVENT_ACTION, EVENT_HELLO, EVENT_STOP, Event, PubSub};
use crate::wire::{self, ActionWire, Header, Hello, Kind, ObservationWire};
use crate::{IpcError, ice};
use iceoryx2::port::listener::{Listener, ListenerWaitError};
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use std::time::Duration;
use swarmseg_control::{Action, Channel, Controller, Delivery, Inbox, Observation, RobotBrain};
use swarmseg_core::dynamics::BodyState;
use swarmseg_core::{RobotId, Vec3};

/// How often a waiting robot checks that the world process is still alive.
pub const WORLD_CHECK: Duration = Duration::from_millis(200);

pub struct RobotLink {
    pub info: RunInfo,
    pub robot: u32,
    obs_sub: Subscriber<ipc::Service, [u8], Header>,
    act_pub: Publisher<ipc::Service, [u8], Header>,
    tick_listener: Listener<ipc::Service>,
    done_notifier: Notifier<ipc::Service>,
    _services: (PubSub, PubSub, Event, Event),
    _node: Node<ipc::Service>,
    tag: u64,
    seq: u64,
    buf: Vec<u8>,
}

/// How a robot loop ended, with its counters.
#[derive(Debug, Default, Clone)]
pub struct RobotStats {
    pub ticks: u64,
    pub rejected: u64,
}

impl RobotLink {
    /// Connect robot `robot` of run `run_id` (found in the run registry) and say hello.
    pub fn connect(run_id: &str, robot: u32) -> Result<Self, IpcError> {
        let info = RunInfo::load(run_id)?;
        if robot >= info.robots {
            return Err(IpcError::Malformed(format!(
                "robot {robot} does not exist: the run has {} robots (ids 0..{})",
                info.robots, info.robots
            )));
        }
        let n = info.robots as usize;
        let node = services::node(&info.prefix, &format!("swarmseg-robot-{robot}"))?;
        let obs = services::observation_service(&node, robot as usize)?;
        let obs_sub = ice!(
            obs.subscriber_builder().buffer_size(4).create(),
            "observation subscriber"
        )?;
        let actions = services::action_service(&node, n)?;
        let act_pub = services::action_publisher(&actions, 1024)?;
        let wake = services::wake_service(&node, robot as usize)?;
        let tick_listener = ice!(wake.listener_builder().create(), "wake listener")?;
        let done = services::done_service(&node, n)?;
        let done_notifier = ice!(done.notifier_builder().create(), "done notifier")?;
        let mut link = Self {
            tag: wire::run_tag(&info.run_id),
            info,
            robot,
            obs_sub,
            act_pub,
            tick_listener,
            done_notifier,
            _services: (obs, actions, wake, done),
            _node: node,
            seq: 0,
            buf: Vec::new(),
        };
        wire::encode(
            &Hello {
                pid: std::process::id(),
                protocol: wire::PROTOCOL_VERSION,
            },
            &mut link.buf,
        );
        link.publish(u64::MAX, 0, Kind::Hello)?;
        ice!(
            link.done_notifier
                .notify_with_custom_event_id(EventId::new(EVENT_HELLO)),
            "notify hello"
        )?;
        Ok(link)
    }

    fn publish(&mut self, tick: u64, round: u32, kind: Kind) -> Result<(), IpcError> {
        let mut s = ice!(
            self.act_pub.loan_slice_uninit(self.buf.len()),
            "loan action"
        )?;
        *s.user_header_mut() = Header {
            run: self.tag,
            tick,
            seq: self.seq,
            robot: self.robot,
            kind: kind as u32,
            body_len: self.buf.len() as u32,
            round,
        };
        self.seq += 1;
        ice!(s.write_from_slice(&self.buf).send(), "send action")?;
        Ok(())
    }

    /// Publish raw bytes as if they were an action of `tick` (for robustness tests: the world
    /// must reject what does not decode).
    pub fn publish_raw(
        &mut self,
        tick: u64,
        kind: u32,
        body: &[u8],
        claimed_len: u32,
    ) -> Result<(), IpcError> {
        let mut s = ice!(self.act_pub.loan_slice_uninit(body.len()), "loan raw")?;
        *s.user_header_mut() = Header {
            run: self.tag,
            tick,
            seq: self.seq,
            robot: self.robot,
            kind,
            body_len: claimed_len,
            round: 0,
        };
        self.seq += 1;
        ice!(s.write_from_slice(body).send(), "send raw")?;
        ice!(
            self.done_notifier
                .notify_with_custom_event_id(EventId::new(EVENT_ACTION)),
            "notify"
        )?;
        Ok(())
    }
}

/// Run `brain` on the observations of `link` until the world sends Stop or disappears.
pub fn run_robot<C: Controller>(
    link: &mut RobotLink,
    brain: &mut RobotBrain<C>,
    dt: f64,
) -> Result<RobotStats, IpcError> {
    let mut stats = RobotStats::default();
    let mut messages: Vec<C::Msg> = Vec::new();
    let mut deliveries: Vec<Delivery> = Vec::new();
    let mut action: Action<C::Msg> = Action::default();
    let world_pid = link.info.world_pid;
    loop {
        let (woke, stop) = wait_for_tick(link)?;
        loop {
            let (h, round, obs) = match receive(link, &mut stats)? {
                Received::Empty => break,
                Received::Stop => return Ok(stats),
                Received::Rejected => continue,
                Received::Observation { header, round, obs } => (header, round, obs),
            };
            if obs.group != brain.group.0 {
                brain.regroup(swarmseg_core::GroupId(obs.group));
            }
            decode_inbox::<C::Msg>(&obs, &mut messages, &mut deliveries, &mut stats);
            let observation = Observation {
                tick: h.tick,
                time: obs.time,
                state: BodyState {
                    position: Vec3::from(obs.position),
                    velocity: Vec3::from(obs.velocity),
                },
                inbox: Inbox {
                    deliveries: &deliveries,
                    messages: &messages,
                },
            };
            match round {
                None => brain.step(dt, &observation, &mut action),
                Some(r) => brain.round(dt, r, &observation, &mut action),
            }
            publish_action(link, &mut action, h.tick, round)?;
            if round.is_none() {
                stats.ticks += 1;
            }
        }
        if stop {
            return Ok(stats);
        }
        if !woke
            && let Some(pid) = world_pid
            && !crate::pid_alive(pid)
        {
            return Err(IpcError::WorldGone(pid));
        }
    }
}

/// Wait up to [`WORLD_CHECK`] for the world's wake-up: (woken at all, told to stop).
fn wait_for_tick(link: &RobotLink) -> Result<(bool, bool), IpcError> {
    let mut stop = false;
    let mut woke = false;
    match link.tick_listener.timed_wait(
        |e| {
            woke = true;
            stop |= e.id == EventId::new(EVENT_STOP);
        },
        WORLD_CHECK,
    ) {
        Ok(_) | Err(ListenerWaitError::InterruptSignal) => {}
        Err(e) => {
            return Err(IpcError::Iceoryx {
                what: "wait for tick",
                detail: format!("{e:?}"),
            });
        }
    }
    Ok((woke, stop))
}

/// What one [`receive`] found.
enum Received {
    /// No sample waiting.
    Empty,
    /// The world says stop.
    Stop,
    /// A sample that was not for this robot or did not decode (counted in `rejected`).
    Rejected,
    /// An observation of a tick (`round` None) or of a message round.
    Observation {
        header: Header,
        round: Option<u32>,
        obs: ObservationWire,
    },
}

/// Take the next observation sample, check its header and kind, and decode it.
fn receive(link: &mut RobotLink, stats: &mut RobotStats) -> Result<Received, IpcError> {
    let sample = match link.obs_sub.receive() {
        Ok(Some(s)) => s,
        Ok(None) => return Ok(Received::Empty),
        Err(e) => {
            return Err(IpcError::Iceoryx {
                what: "receive observation",
                detail: format!("{e:?}"),
            });
        }
    };
    let h = *sample.user_header();
    let body: &[u8] = sample.payload();
    if h.run != link.tag || h.robot != link.robot || h.body_len as usize != body.len() {
        stats.rejected += 1;
        return Ok(Received::Rejected);
    }
    let round = match Kind::from_u32(h.kind) {
        Some(Kind::Stop) => return Ok(Received::Stop),
        Some(Kind::Observation) => None,
        Some(Kind::RoundObservation) => Some(h.round),
        _ => {
            stats.rejected += 1;
            return Ok(Received::Rejected);
        }
    };
    let Ok(obs) = wire::decode::<ObservationWire>(body) else {
        stats.rejected += 1;
        return Ok(Received::Rejected);
    };
    Ok(Received::Observation {
        header: h,
        round,
        obs,
    })
}

/// Decode the observation's deliveries into the reused inbox buffers (rejecting bad ones).
fn decode_inbox<M: serde::de::DeserializeOwned>(
    obs: &ObservationWire,
    messages: &mut Vec<M>,
    deliveries: &mut Vec<Delivery>,
    stats: &mut RobotStats,
) {
    messages.clear();
    deliveries.clear();
    for d in &obs.deliveries {
        let (Some(ch), Some(bytes)) = (
            Channel::from_index(d.channel),
            obs.messages.get(d.index as usize),
        ) else {
            stats.rejected += 1;
            continue;
        };
        match wire::decode::<M>(bytes) {
            Ok(m) => {
                deliveries.push(Delivery {
                    from: RobotId(d.from),
                    channel: ch,
                    index: messages.len() as u32,
                });
                messages.push(m);
            }
            Err(_) => stats.rejected += 1,
        }
    }
}

/// Encode `action` (taking its outbox) and publish it as the answer to `tick` / `round`.
fn publish_action<M: serde::Serialize>(
    link: &mut RobotLink,
    action: &mut Action<M>,
    tick: u64,
    round: Option<u32>,
) -> Result<(), IpcError> {
    let mut outbox: [Option<Vec<u8>>; Channel::COUNT] = [None, None, None, None];
    for (c, slot) in action.outbox.iter_mut().enumerate() {
        if let Some(m) = slot.take() {
            let mut b = Vec::new();
            wire::encode(&m, &mut b);
            outbox[c] = Some(b);
        }
    }
    let a = ActionWire {
        accel: action.accel.into(),
        columns: action.columns,
        virtual_point: action.virtual_point.map(Into::into),
        outbox,
    };
    wire::encode(&a, &mut link.buf);
    match round {
        None => link.publish(tick, 0, Kind::Action)?,
        Some(r) => link.publish(tick, r, Kind::RoundAction)?,
    }
    ice!(
        link.done_notifier
            .notify_with_custom_event_id(EventId::new(EVENT_ACTION)),
        "notify action"
    )?;
    Ok(())
}
