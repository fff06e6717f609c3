//! The live-view service `swarmseg/live`: the world publishes a snapshot of the swarm every
//! few ticks (at most ~30 a second of wall time, decided by its caller); the launcher of a
//! `--live` run and any `swarmseg watch` subscribe. Nothing here ever blocks the publisher: a
//! frame that finds no free sample is dropped and counted, and a subscriber that does not keep
//! up loses its oldest frames (iceoryx2's safe overflow), never the world's time.

use crate::registry::RunInfo;
use crate::services::{self, PubSub};
use crate::wire::{self, Header, Kind};
use crate::{IpcError, ice};
use iceoryx2::port::update_connections::UpdateConnections;
use iceoryx2::prelude::*;
use serde::{Deserialize, Serialize};

/// Subscribers of one run's live service at most (the launcher and a few `swarmseg watch`).
pub const MAX_WATCHERS: usize = 8;

/// The live service of a run (same settings from the world and from every watcher). The
/// world creates it (`create`); a watcher only opens it, so that a watcher of a run that has
/// ended leaves nothing behind in shared memory.
pub fn live_service(node: &Node<ipc::Service>, create: bool) -> Result<PubSub, IpcError> {
    let b = node
        .service_builder(&ice!(ServiceName::new("swarmseg/live"), "service name")?)
        .publish_subscribe::<[u8]>()
        .user_header::<Header>()
        .max_publishers(1)
        .max_subscribers(MAX_WATCHERS)
        .max_nodes(MAX_WATCHERS + 1)
        .subscriber_max_buffer_size(4)
        .subscriber_max_borrowed_samples(1)
        .history_size(1)
        .enable_safe_overflow(true);
    if create {
        ice!(b.open_or_create(), "live service")
    } else {
        ice!(b.open(), "open live service")
    }
}

/// The world's side: publish frames, drop (and count) the ones that cannot go at once.
pub struct LivePublisher {
    publisher: iceoryx2::port::publisher::Publisher<ipc::Service, [u8], Header>,
    _service: PubSub,
    tag: u64,
    seq: u64,
    buf: Vec<u8>,
    /// Frames published.
    pub sent: u64,
    /// Frames dropped because no sample was free (every one loaned or held by a watcher).
    pub dropped: u64,
}

impl LivePublisher {
    /// On the world's node of run `info`.
    pub fn create(node: &Node<ipc::Service>, info: &RunInfo) -> Result<Self, IpcError> {
        let service = live_service(node, true)?;
        let publisher = ice!(
            service
                .publisher_builder()
                .initial_max_slice_len(16 * 1024)
                .allocation_strategy(AllocationStrategy::PowerOfTwo)
                .max_loaned_samples(1)
                .create(),
            "live publisher"
        )?;
        Ok(Self {
            publisher,
            _service: service,
            tag: wire::run_tag(&info.run_id),
            seq: 0,
            buf: Vec::new(),
            sent: 0,
            dropped: 0,
        })
    }

    /// Publish one frame of `tick`; never waits. A failure drops the frame (counted).
    pub fn publish<T: Serialize>(&mut self, tick: u64, frame: &T) {
        wire::encode(frame, &mut self.buf);
        if self.try_publish(tick).is_ok() {
            self.sent += 1;
        } else {
            self.dropped += 1;
        }
    }

    fn try_publish(&mut self, tick: u64) -> Result<(), IpcError> {
        ice!(
            self.publisher.update_connections(),
            "connect live publisher"
        )?;
        let body = &self.buf[..];
        let mut s = ice!(self.publisher.loan_slice_uninit(body.len()), "loan live")?;
        *s.user_header_mut() = Header {
            run: self.tag,
            tick,
            seq: self.seq,
            robot: 0,
            kind: Kind::LiveFrame as u32,
            body_len: body.len() as u32,
            round: 0,
        };
        self.seq += 1;
        ice!(s.write_from_slice(body).send(), "send live")?;
        Ok(())
    }
}

/// A watcher's side: the frames of one run.
pub struct LiveSubscriber {
    subscriber: iceoryx2::port::subscriber::Subscriber<ipc::Service, [u8], Header>,
    _service: PubSub,
    _node: Node<ipc::Service>,
    tag: u64,
    /// Samples refused (another run's tag, a wrong kind or length, an undecodable body).
    pub rejected: u64,
}

impl LiveSubscriber {
    /// Subscribe to run `info`'s live service (created by whichever side comes first).
    pub fn open(info: &RunInfo, who: &str) -> Result<Self, IpcError> {
        let node = services::node(&info.prefix, who)?;
        let service = live_service(&node, false)?;
        let subscriber = ice!(
            service.subscriber_builder().buffer_size(4).create(),
            "live subscriber"
        )?;
        services::restrict_to_owner(&info.prefix);
        Ok(Self {
            subscriber,
            _service: service,
            _node: node,
            tag: wire::run_tag(&info.run_id),
            rejected: 0,
        })
    }

    /// Every frame that arrived since the last call, oldest first (decoded into `T`).
    pub fn receive<T: for<'de> Deserialize<'de>>(&mut self) -> Result<Vec<T>, IpcError> {
        let mut out = Vec::new();
        loop {
            let sample = match self.subscriber.receive() {
                Ok(Some(s)) => s,
                Ok(None) => return Ok(out),
                Err(e) => {
                    return Err(IpcError::Iceoryx {
                        what: "receive live frame",
                        detail: format!("{e:?}"),
                    });
                }
            };
            let h = *sample.user_header();
            let body: &[u8] = sample.payload();
            if h.run != self.tag
                || h.kind != Kind::LiveFrame as u32
                || h.body_len as usize != body.len()
            {
                self.rejected += 1;
                continue;
            }
            match wire::decode(body) {
                Ok(v) => out.push(v),
                Err(_) => self.rejected += 1,
            }
        }
    }
}
