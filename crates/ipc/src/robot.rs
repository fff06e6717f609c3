//! The robot side, as a library: [`RobotLink`] connects robot K of a run; [`run_robot`] loops
//! on observations until the world says stop (or dies), calling any [`Controller`]. A user's
//! own robot binary is `RobotLink::connect` + their controller + `run_robot`
//! (`examples/custom-robot`).

use crate::bell::Bell;
use crate::registry::RunInfo;
use crate::services::{self, PubSub};
use crate::wire::{self, ActionRef, Bytes, Header, Hello, Kind, ObservationView};
use crate::{IpcError, ice};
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
    bell: Bell,
    /// This robot's bell word as last seen (a move means: an observation, or stop).
    seen: u32,
    _services: (PubSub, PubSub),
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

/// A service of the run that this robot cannot open with its own settings (queue sizes, types)
/// was made by a world of another swarmseg build: say so, since the hello that would have told
/// the versions apart never goes out (a protocol-6 robot met protocol 7's action queue this
/// way, with iceoryx2's bare `DoesNotSupportRequestedMinBufferSize`).
pub(crate) fn built_elsewhere(e: IpcError) -> IpcError {
    match e {
        IpcError::Iceoryx { what, detail }
            if detail.contains("DoesNotSupport") || detail.contains("Incompatible") =>
        {
            IpcError::Iceoryx {
                what,
                detail: format!(
                    "{detail}: the run's service was made with other settings than this robot \
                     binary's (protocol {}); the world is likely from another swarmseg build: \
                     rebuild every binary from one commit",
                    wire::PROTOCOL_VERSION
                ),
            }
        }
        e => e,
    }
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
        let node = services::node(&info.prefix, &format!("swarmseg-robot-{robot}"))?;
        let obs = services::observation_service(&node, robot as usize).map_err(built_elsewhere)?;
        let obs_sub = ice!(
            obs.subscriber_builder().buffer_size(4).create(),
            "observation subscriber"
        )?;
        let actions = services::action_service(&node, services::action_shard_of(robot))
            .map_err(built_elsewhere)?;
        let act_pub = services::action_publisher(&actions, 1024)?;
        let bell = Bell::open(&info.prefix, info.robots)?;
        let seen = bell.robot_word(robot);
        let mut link = Self {
            tag: wire::run_tag(&info.run_id),
            info,
            robot,
            obs_sub,
            act_pub,
            bell,
            seen,
            _services: (obs, actions),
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
        link.bell.ring();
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
        self.bell.ring();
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
    let mut outbox: [Vec<u8>; Channel::COUNT] = Default::default();
    let world_pid = link.info.world_pid;
    loop {
        let (published, stop) = wait_for_tick(link);
        let woke = published > 0;
        // one wake-up per sample the world published: take that many, without a last
        // receive that finds the queue empty (a lost or late one ends the loop early)
        for _ in 0..published {
            let sample = match link.obs_sub.receive() {
                Ok(Some(s)) => s,
                Ok(None) => break,
                Err(e) => {
                    return Err(IpcError::Iceoryx {
                        what: "receive observation",
                        detail: format!("{e:?}"),
                    });
                }
            };
            let h = *sample.user_header();
            let (round, obs) = match check(link, &h, sample.payload()) {
                Received::Stop => return Ok(stats),
                Received::Rejected => {
                    stats.rejected += 1;
                    continue;
                }
                Received::Observation { round, obs } => (round, obs),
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
            // the sample goes back to the world before the answer is published
            drop(sample);
            publish_action(link, &mut action, &mut outbox, h.tick, round)?;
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

/// Wait up to [`WORLD_CHECK`] for the world's wake-up: (how many samples the world published
/// since the last wake-up, told to stop).
fn wait_for_tick(link: &mut RobotLink) -> (u32, bool) {
    let (now, _, stop) = link.bell.sleep(link.robot, link.seen, WORLD_CHECK);
    let published = now.wrapping_sub(link.seen);
    link.seen = now;
    (published, stop)
}

/// What one observation sample is.
enum Received<'a> {
    /// The world says stop.
    Stop,
    /// A sample that was not for this robot or did not decode (counted in `rejected`).
    Rejected,
    /// An observation of a tick (`round` None) or of a message round, its message bodies
    /// still in the sample.
    Observation {
        round: Option<u32>,
        obs: ObservationView<'a>,
    },
}

/// Check an observation sample's header and kind, and decode its body.
fn check<'a>(link: &RobotLink, h: &Header, body: &'a [u8]) -> Received<'a> {
    if h.run != link.tag || h.robot != link.robot || h.body_len as usize != body.len() {
        return Received::Rejected;
    }
    let round = match Kind::from_u32(h.kind) {
        Some(Kind::Stop) => return Received::Stop,
        Some(Kind::Observation) => None,
        Some(Kind::RoundObservation) => Some(h.round),
        _ => return Received::Rejected,
    };
    match wire::decode_borrowed::<ObservationView<'_>>(body) {
        Ok(obs) => Received::Observation { round, obs },
        Err(_) => Received::Rejected,
    }
}

/// Decode the observation's deliveries into the reused inbox buffers (rejecting bad ones).
fn decode_inbox<M: serde::de::DeserializeOwned>(
    obs: &ObservationView<'_>,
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

/// Encode `action` (taking its outbox; the bodies into the reused `bodies`) and publish it as
/// the answer to `tick` / `round`.
fn publish_action<M: serde::Serialize>(
    link: &mut RobotLink,
    action: &mut Action<M>,
    bodies: &mut [Vec<u8>; Channel::COUNT],
    tick: u64,
    round: Option<u32>,
) -> Result<(), IpcError> {
    // each distinct body encoded once, into the buffer of its first channel; every channel it
    // goes out on points at those bytes (the wire still carries one body per channel)
    let mut from = [None; Channel::COUNT];
    for (on, m) in action.outbox.bodies() {
        let first = on.trailing_zeros() as usize;
        wire::encode(m, &mut bodies[first]);
        for (c, f) in from.iter_mut().enumerate() {
            if on & (1 << c) != 0 {
                *f = Some(first);
            }
        }
    }
    action.outbox.clear();
    let a = ActionRef {
        accel: action.accel.into(),
        columns: action.columns,
        virtual_point: action.virtual_point.map(Into::into),
        outbox: std::array::from_fn(|c| from[c].map(|f| Bytes(&bodies[f]))),
        sent_ns: crate::monotonic_ns(),
    };
    wire::encode(&a, &mut link.buf);
    match round {
        None => link.publish(tick, 0, Kind::Action)?,
        Some(r) => link.publish(tick, r, Kind::RoundAction)?,
    }
    link.bell.answered();
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A world of another build made `swarmseg/act/0` with a smaller queue than this robot asks
    /// for: the error says to rebuild, not only iceoryx2's variant name.
    #[test]
    fn a_service_of_another_build_is_named_as_such() {
        let prefix = format!("sgt{}x", std::process::id());
        let node = services::node(&prefix, "other-build-world").expect("node");
        let _old = node
            .service_builder(&"swarmseg/act/0".try_into().expect("name"))
            .publish_subscribe::<[u8]>()
            .user_header::<crate::wire::Header>()
            .max_publishers(8)
            .max_subscribers(1)
            .subscriber_max_buffer_size(2)
            .subscriber_max_borrowed_samples(2)
            .history_size(0)
            .create()
            .expect("the other build's service");
        let robot = services::node(&prefix, "this-build-robot").expect("node");
        let e = services::action_service(&robot, 0)
            .map(|_| ())
            .map_err(built_elsewhere)
            .expect_err("queue 16 > 2");
        let text = e.to_string();
        assert!(text.contains("DoesNotSupport"), "{text}");
        assert!(
            text.contains("rebuild every binary from one commit"),
            "{text}"
        );
        drop(robot);
        drop(_old);
        drop(node);
        crate::services::remove_files_with_prefix(&prefix);
    }
}
