//! The bridge side: a process that owns some robots' bodies (a real robot, a hardware
//! emulator). It claims robot ids, receives their commands of every tick from the world and
//! reports their measured states back (docs/bridge.md, docs/protocol.md).
//!
//! Reports and claims travel on the run's bulk action service (`swarmseg/act-bulk`: a queue
//! deep enough for a report of every robot a bridge owns) and wake the world through the
//! run's bell; commands come on the
//! `swarmseg/bridge` service with its own wake event.

use crate::bell::Bell;
use crate::registry::RunInfo;
use crate::services::{self, EVENT_STOP, Event, PubSub};
use crate::wire::{self, BridgeClaim, BridgeCommand, BridgeReport, Header, Kind};
use crate::{IpcError, ice};
use iceoryx2::port::listener::{Listener, ListenerWaitError};
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use std::time::Duration;

/// What the world sent a bridge.
#[derive(Debug, Clone, PartialEq)]
pub enum FromWorld {
    Command { tick: u64, command: BridgeCommand },
    Stop { tick: u64 },
}

/// Can a bridge claim `robots` in this run? (They exist and are distinct.) A readable reason
/// if not.
pub fn check_claim(info: &RunInfo, robots: &[u32]) -> Result<(), String> {
    let mut seen = std::collections::BTreeSet::new();
    for &r in robots {
        if r >= info.robots {
            return Err(format!(
                "robot {r} does not exist (run {} has robots 0..{})",
                info.run_id, info.robots
            ));
        }
        if !seen.insert(r) {
            return Err(format!("robot {r} is listed twice"));
        }
    }
    Ok(())
}

pub struct BridgeLink {
    pub info: RunInfo,
    pub robots: Vec<u32>,
    cmd_sub: Subscriber<ipc::Service, [u8], Header>,
    cmd_listener: Listener<ipc::Service>,
    rep_pub: Publisher<ipc::Service, [u8], Header>,
    bell: Bell,
    _services: (PubSub, Event, PubSub),
    _node: Node<ipc::Service>,
    tag: u64,
    seq: u64,
    buf: Vec<u8>,
    claim: Vec<u8>,
    /// Samples from the world that did not decode (or came from another run).
    pub rejected: u64,
}

impl BridgeLink {
    /// Attach to run `run_id` and claim `robots` (ids must exist and be distinct).
    pub fn connect(run_id: &str, robots: &[u32], name: &str) -> Result<Self, IpcError> {
        let info = RunInfo::load(run_id)?;
        check_claim(&info, robots).map_err(IpcError::Malformed)?;
        let n = info.robots as usize;
        let node = services::node(&info.prefix, &format!("swarmseg-bridge-{name}"))?;
        let cmds = services::bridge_service(&node)?;
        let cmd_sub = ice!(
            cmds.subscriber_builder().buffer_size(8).create(),
            "bridge subscriber"
        )?;
        let wake = services::bridge_wake_service(&node)?;
        let cmd_listener = ice!(wake.listener_builder().create(), "bridge wake listener")?;
        let actions = services::bulk_service(&node, n)?;
        let rep_pub = services::action_publisher(&actions, 256)?;
        let bell = Bell::open(&info.prefix, info.robots)?;
        let mut link = Self {
            tag: wire::run_tag(&info.run_id),
            info,
            robots: robots.to_vec(),
            cmd_sub,
            cmd_listener,
            rep_pub,
            bell,
            _services: (cmds, wake, actions),
            _node: node,
            seq: 0,
            buf: Vec::new(),
            claim: Vec::new(),
            rejected: 0,
        };
        wire::encode(
            &BridgeClaim {
                pid: std::process::id(),
                protocol: wire::PROTOCOL_VERSION,
                robots: robots.to_vec(),
                name: name.to_string(),
            },
            &mut link.buf,
        );
        link.claim = link.buf.clone();
        link.reclaim()?;
        Ok(link)
    }

    /// Send the claim (again): a world that was not listening yet, or whose queue overflowed,
    /// gets it now. The world ignores a repeated claim of robots the bridge already owns.
    pub fn reclaim(&mut self) -> Result<(), IpcError> {
        self.buf.clone_from(&self.claim);
        let first = self.robots.first().copied().unwrap_or(0);
        self.publish(first, u64::MAX, Kind::BridgeClaim)
    }

    fn publish(&mut self, robot: u32, tick: u64, kind: Kind) -> Result<(), IpcError> {
        let mut s = ice!(
            self.rep_pub.loan_slice_uninit(self.buf.len()),
            "loan report"
        )?;
        *s.user_header_mut() = Header {
            run: self.tag,
            tick,
            seq: self.seq,
            robot,
            kind: kind as u32,
            body_len: self.buf.len() as u32,
            round: 0,
        };
        self.seq += 1;
        ice!(s.write_from_slice(&self.buf).send(), "send report")?;
        self.bell.ring();
        Ok(())
    }

    /// Report robot `robot`'s measured state; `tick` is the last command tick forwarded.
    pub fn report(&mut self, robot: u32, tick: u64, r: &BridgeReport) -> Result<(), IpcError> {
        wire::encode(r, &mut self.buf);
        self.publish(robot, tick, Kind::BridgeReport)
    }

    /// Wait up to `timeout` for the world, then drain what it sent.
    pub fn poll(&mut self, timeout: Duration, out: &mut Vec<FromWorld>) -> Result<(), IpcError> {
        match self.cmd_listener.timed_wait(
            |e| {
                let _ = e.id == EventId::new(EVENT_STOP);
            },
            // a zero timeval means "forever" to the socket under iceoryx2 (see WorldLink::wait)
            timeout.max(Duration::from_micros(1)),
        ) {
            Ok(_) | Err(ListenerWaitError::InterruptSignal) => {}
            Err(e) => {
                return Err(IpcError::Iceoryx {
                    what: "wait for world",
                    detail: format!("{e:?}"),
                });
            }
        }
        loop {
            let sample = match self.cmd_sub.receive() {
                Ok(Some(s)) => s,
                Ok(None) => return Ok(()),
                Err(e) => {
                    return Err(IpcError::Iceoryx {
                        what: "receive command",
                        detail: format!("{e:?}"),
                    });
                }
            };
            let h = *sample.user_header();
            let body: &[u8] = sample.payload();
            if h.run != self.tag || h.body_len as usize != body.len() {
                self.rejected += 1;
                continue;
            }
            match Kind::from_u32(h.kind) {
                Some(Kind::Stop) => out.push(FromWorld::Stop { tick: h.tick }),
                Some(Kind::BridgeCommand) => match wire::decode::<BridgeCommand>(body) {
                    Ok(command) => out.push(FromWorld::Command {
                        tick: h.tick,
                        command,
                    }),
                    Err(_) => self.rejected += 1,
                },
                _ => self.rejected += 1,
            }
        }
    }

    /// Is the world process still there?
    pub fn world_alive(&self) -> bool {
        self.info.world_pid.is_none_or(crate::pid_alive)
    }
}
