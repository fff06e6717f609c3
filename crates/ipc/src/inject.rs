//! What any process of the machine's user can do to a running run: open one of its action
//! services (shard 0, whose spare publishers are for tools) and publish samples with any
//! header. The robustness tests play the rogue process with it (tests/runtime.rs); see
//! docs/protocol.md, "Trust", for what the world refuses and what it cannot.

use crate::bell::Bell;
use crate::registry::RunInfo;
use crate::services::{self, PubSub};
use crate::wire::{self, Header};
use crate::{IpcError, ice};
use iceoryx2::port::publisher::Publisher;
use iceoryx2::prelude::*;

/// A publisher on a run's action service, outside the run's own processes.
pub struct Injector {
    publisher: Publisher<ipc::Service, [u8], Header>,
    bell: Bell,
    node: Node<ipc::Service>,
    _services: PubSub,
    /// The run's tag and size, as the registry tells any local process.
    pub tag: u64,
    pub robots: u32,
}

impl Injector {
    /// Open the run that `info` (its registry entry, readable by any local process) names.
    pub fn open(info: &RunInfo) -> Result<Self, IpcError> {
        let node = services::node(&info.prefix, "swarmseg-injector")?;
        // shard 0 has spare publishers for tools; the world drains every shard alike
        let actions = services::action_service(&node, 0)?;
        let publisher = services::action_publisher(&actions, 1024)?;
        let bell = Bell::open(&info.prefix, info.robots)?;
        Ok(Self {
            publisher,
            bell,
            node,
            _services: actions,
            tag: wire::run_tag(&info.run_id),
            robots: info.robots,
        })
    }

    /// Publish `body` under `header` as given (its `body_len` may lie) and wake the world.
    pub fn send(&mut self, header: Header, body: &[u8]) -> Result<(), IpcError> {
        let mut s = ice!(self.publisher.loan_slice_uninit(body.len()), "loan")?;
        *s.user_header_mut() = header;
        ice!(s.write_from_slice(body).send(), "send")?;
        self.bell.ring();
        Ok(())
    }

    /// Try to become robot `i`'s observation publisher (the world's own role): refused by
    /// iceoryx2, as the service allows one publisher.
    pub fn try_publish_observations(&self, i: usize) -> Result<(), IpcError> {
        let s = services::observation_service(&self.node, i)?;
        ice!(s.publisher_builder().create(), "observation publisher").map(drop)
    }
}
