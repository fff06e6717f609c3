//! The two iceoryx2 ends of a run that spans hosts (docs/multihost.md). Neither knows the
//! network: the `swarmseg-host` binary carries their [`Batch`]es over Zenoh.
//!
//! - [`UplinkDown`] and [`UplinkUp`] sit beside the world: the first takes the world's
//!   batches of remote robots' samples (the `swarmseg/uplink` service), the second publishes
//!   what the hosts send back on the action service, as one more publisher that said hello
//!   for every remote robot.
//! - [`GatewayDown`] and [`GatewayUp`] sit on a robot host, in front of that host's robot
//!   processes: to them they are the world (their observation services, the action service,
//!   the bell), so a robot binary cannot tell that its world is elsewhere.
//!
//! Each half has its own iceoryx2 node, made in the thread that uses it.

use crate::bell::Bell;
use crate::registry::RunInfo;
use crate::services::{self, Event, PubSub};
use crate::wire::{self, Batch, Frame, Header, Hello, Kind, RobotsLost};
use crate::{IpcError, ice};
use iceoryx2::port::listener::Listener;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::port::update_connections::UpdateConnections;
use iceoryx2::prelude::*;
use std::collections::HashMap;
use std::time::Duration;

fn timed_wait(l: &Listener<ipc::Service>, timeout: Duration) -> Result<bool, IpcError> {
    services::timed_wait(l, timeout, "wait")
}

fn publish(
    p: &Publisher<ipc::Service, [u8], Header>,
    header: Header,
    body: &[u8],
) -> Result<(), IpcError> {
    let mut s = ice!(p.loan_slice_uninit(body.len()), "loan sample")?;
    *s.user_header_mut() = header;
    ice!(s.write_from_slice(body).send(), "send sample")?;
    Ok(())
}

/// The world's side of a multi-host run, towards the hosts: the world's batches. (Its own
/// thread and node: iceoryx2 ports stay in the thread that made them.)
pub struct UplinkDown {
    batch_sub: Subscriber<ipc::Service, [u8], Header>,
    wake: Listener<ipc::Service>,
    _services: (PubSub, Event),
    _node: Node<ipc::Service>,
    tag: u64,
}

impl UplinkDown {
    /// Open run `info`'s uplink service (the world creates it before its `READY`).
    pub fn connect(info: &RunInfo) -> Result<Self, IpcError> {
        let node = services::node(&info.prefix, "swarmseg-uplink-down")?;
        let batches = services::uplink_service(&node)?;
        let batch_sub = ice!(
            batches.subscriber_builder().buffer_size(16).create(),
            "uplink subscriber"
        )?;
        let wake_s = services::uplink_wake_service(&node)?;
        let wake = ice!(wake_s.listener_builder().create(), "uplink listener")?;
        Ok(Self {
            batch_sub,
            wake,
            _services: (batches, wake_s),
            _node: node,
            tag: wire::run_tag(&info.run_id),
        })
    }

    /// Block until the world published a batch (or `timeout`, at most 100 ms).
    pub fn wait(&self, timeout: Duration) -> Result<bool, IpcError> {
        timed_wait(&self.wake, timeout)
    }

    /// Every batch the world published since the last call, in order.
    pub fn receive(&mut self, mut f: impl FnMut(Batch)) -> Result<(), IpcError> {
        loop {
            let Some(s) = ice!(self.batch_sub.receive(), "receive uplink batch")? else {
                return Ok(());
            };
            if s.user_header().run != self.tag {
                continue;
            }
            match wire::decode::<Batch>(s.payload()) {
                Ok(b) => f(b),
                Err(e) => tracing::warn!("an undecodable uplink batch: {e}"),
            }
        }
    }
}

/// The world's side of a multi-host run, towards the world: the hosts' samples on the action
/// service, from one publisher that said hello for every remote robot.
pub struct UplinkUp {
    act_pub: Publisher<ipc::Service, [u8], Header>,
    bell: Bell,
    _services: PubSub,
    _node: Node<ipc::Service>,
    tag: u64,
    seq: u64,
    buf: Vec<u8>,
}

impl UplinkUp {
    pub fn connect(info: &RunInfo) -> Result<Self, IpcError> {
        let n = info.robots as usize;
        let node = services::node(&info.prefix, "swarmseg-uplink-up")?;
        let actions = services::bulk_service(&node, n)?;
        let act_pub = services::action_publisher(&actions, 4096)?;
        let bell = Bell::open(&info.prefix, info.robots)?;
        Ok(Self {
            act_pub,
            bell,
            _services: actions,
            _node: node,
            tag: wire::run_tag(&info.run_id),
            seq: 0,
            buf: Vec::new(),
        })
    }

    /// A host's samples to the world (actions, round actions), unchanged, then one ring.
    /// Hellos are replaced by the uplink's own (pid 0: the world never signals a remote pid).
    pub fn forward(&mut self, frames: &[Frame]) -> Result<(), IpcError> {
        for f in frames {
            if f.header.run != self.tag {
                continue;
            }
            if f.header.kind == Kind::Hello as u32 {
                self.hello(f.header.robot)?;
                continue;
            }
            let mut h = f.header;
            h.seq = self.seq;
            self.seq += 1;
            publish(&self.act_pub, h, &f.body)?;
        }
        self.notify()
    }

    /// Say hello for remote robot `robot` (pid 0: unknown to the world, never signalled).
    pub fn hello(&mut self, robot: u32) -> Result<(), IpcError> {
        wire::encode(
            &Hello {
                pid: 0,
                protocol: wire::PROTOCOL_VERSION,
            },
            &mut self.buf,
        );
        self.send_own(robot, Kind::Hello)
    }

    /// Tell the world that `lost.robots` are gone with their host.
    pub fn robots_lost(&mut self, lost: &RobotsLost) -> Result<(), IpcError> {
        wire::encode(lost, &mut self.buf);
        let robot = lost.robots.first().copied().unwrap_or(0);
        self.send_own(robot, Kind::RobotsLost)?;
        self.notify()
    }

    fn send_own(&mut self, robot: u32, kind: Kind) -> Result<(), IpcError> {
        let h = Header {
            run: self.tag,
            tick: u64::MAX,
            seq: self.seq,
            robot,
            kind: kind as u32,
            body_len: self.buf.len() as u32,
            round: 0,
        };
        self.seq += 1;
        publish(&self.act_pub, h, &self.buf)
    }

    pub fn notify(&self) -> Result<(), IpcError> {
        self.bell.ring();
        Ok(())
    }
}

/// A robot host's side of a multi-host run, towards its robots: the world's observations, as
/// the robots see them (their observation services and the host's bell, made here).
pub struct GatewayDown {
    obs_pubs: HashMap<u32, Publisher<ipc::Service, [u8], Header>>,
    bell: Bell,
    _services: Vec<PubSub>,
    _node: Node<ipc::Service>,
    tag: u64,
}

impl GatewayDown {
    /// Create the services robots `robots` of run `info` read (on this host's prefix).
    pub fn create(info: &RunInfo, robots: &[u32]) -> Result<Self, IpcError> {
        let node = services::node(&info.prefix, "swarmseg-gateway-down")?;
        let mut obs_s = Vec::new();
        let mut obs_pubs = HashMap::new();
        for &r in robots {
            let s = services::observation_service(&node, r as usize)?;
            obs_pubs.insert(r, services::observation_publisher(&s)?);
            obs_s.push(s);
        }
        let bell = Bell::create(&info.prefix, info.robots)?;
        services::restrict_to_owner(&info.prefix);
        Ok(Self {
            obs_pubs,
            bell,
            _services: obs_s,
            _node: node,
            tag: wire::run_tag(&info.run_id),
        })
    }

    /// Connect the observation publishers to the robots that have subscribed since.
    pub fn update_connections(&self) -> Result<(), IpcError> {
        for p in self.obs_pubs.values() {
            ice!(p.update_connections(), "connect observation publisher")?;
        }
        Ok(())
    }

    /// The world's samples to this host's robots: each to its robot, with its wake-up. A
    /// frame for a robot not on this host is skipped (counted in the return value).
    pub fn forward(&mut self, frames: &[Frame]) -> Result<usize, IpcError> {
        let mut skipped = 0;
        // every answer wakes the gateway (it gathers them into one batch itself)
        self.bell.publishing(false);
        for f in frames {
            let r = f.header.robot;
            let Some(p) = self.obs_pubs.get(&r) else {
                skipped += 1;
                continue;
            };
            if f.header.run != self.tag {
                skipped += 1;
                continue;
            }
            publish(p, f.header, &f.body)?;
            self.bell.wake(r);
        }
        Ok(skipped)
    }
}

/// A robot host's side of a multi-host run, towards the world: its robots' samples.
pub struct GatewayUp {
    /// One per action service, as the world's.
    act_subs: Vec<Subscriber<ipc::Service, [u8], Header>>,
    bell: Bell,
    _services: Vec<PubSub>,
    _node: Node<ipc::Service>,
    tag: u64,
}

impl GatewayUp {
    pub fn create(info: &RunInfo) -> Result<Self, IpcError> {
        let n = info.robots as usize;
        let node = services::node(&info.prefix, "swarmseg-gateway-up")?;
        let (actions, act_subs) = services::action_subscribers(&node, n)?;
        // made by this host's `GatewayDown`, which is created first
        let bell = Bell::open(&info.prefix, info.robots)?;
        services::restrict_to_owner(&info.prefix);
        Ok(Self {
            act_subs,
            bell,
            _services: actions,
            _node: node,
            tag: wire::run_tag(&info.run_id),
        })
    }

    /// Block until a robot answered (or `timeout`, at most 100 ms).
    pub fn wait(&self, timeout: Duration) -> Result<bool, IpcError> {
        Ok(self.bell.wait(timeout))
    }

    /// Drain the action services: every sample of this run, unchanged.
    pub fn receive(&mut self, mut f: impl FnMut(Frame)) -> Result<(), IpcError> {
        for sub in &self.act_subs {
            while let Some(s) = ice!(sub.receive(), "receive action")? {
                let h = *s.user_header();
                if h.run != self.tag || h.body_len as usize != s.payload().len() {
                    continue;
                }
                f(Frame {
                    header: h,
                    body: s.payload().to_vec(),
                });
            }
        }
        Ok(())
    }
}
