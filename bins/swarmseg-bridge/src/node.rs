//! A ROS 2 node over Zenoh (rmw_zenoh's conventions, see [`crate::ros2`]): one session, a
//! node liveliness token, and for every publisher or subscription its own token, so that
//! `ros2 node list` / `ros2 topic info` on the ROS 2 side see this process as a node.
//!
//! Only zenoh's synchronous API is used (`Wait`): no async runtime of ours.

use crate::config::ZenohFile;
use crate::ros2::{self, Attachment, MsgType};
use anyhow::{Context, anyhow};
use zenoh::Wait;
use zenoh::handlers::FifoChannelHandler;
use zenoh::liveliness::LivelinessToken;
use zenoh::pubsub::{Publisher, Subscriber};
use zenoh::sample::Sample;

pub struct RosNode {
    pub session: zenoh::Session,
    tokens: Vec<LivelinessToken>,
    pub domain: u32,
    pub namespace: String,
    pub name: String,
    pub zid: String,
    nid: u32,
    next_eid: u32,
}

/// Wall-clock time in ns since the Unix epoch (stamps and attachments; never in the engine).
pub fn now_ns() -> i64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_nanos() as i64)
        .unwrap_or(0)
}

/// The zenoh config of a bridge or emulator: swarmseg's one set-up (`swarmseg_net::config`:
/// the file's endpoints, scouting off, so a session opens at once on loopback).
pub fn zenoh_config(z: &ZenohFile) -> anyhow::Result<zenoh::Config> {
    swarmseg_net::config(&swarmseg_net::Endpoints {
        mode: z.mode.clone(),
        connect: z.connect.clone(),
        listen: z.listen.clone(),
        lease_ms: None,
    })
}

impl RosNode {
    pub fn open(z: &ZenohFile) -> anyhow::Result<Self> {
        let session = zenoh::open(zenoh_config(z)?)
            .wait()
            .map_err(|e| anyhow!("opening a zenoh session to {:?}: {e}", z.connect))?;
        let zid = session.zid().to_string();
        let mut node = Self {
            session,
            tokens: Vec::new(),
            domain: z.domain_id,
            namespace: z.namespace.clone(),
            name: z.node_name.clone(),
            zid,
            nid: 0,
            next_eid: 1,
        };
        let key = ros2::node_token(
            node.domain,
            &node.zid,
            node.nid,
            &node.namespace,
            &node.name,
        );
        node.token(&key)?;
        Ok(node)
    }

    fn token(&mut self, key: &str) -> anyhow::Result<()> {
        let t = self
            .session
            .liveliness()
            .declare_token(key.to_string())
            .wait()
            .map_err(|e| anyhow!("liveliness token {key}: {e}"))?;
        self.tokens.push(t);
        Ok(())
    }

    fn endpoint(&mut self, kind: &str, topic: &str, ty: MsgType) -> anyhow::Result<String> {
        let eid = self.next_eid;
        self.next_eid += 1;
        let key = ros2::endpoint_token(
            self.domain,
            &self.zid,
            self.nid,
            eid,
            kind,
            &self.namespace,
            &self.name,
            topic,
            ty,
        );
        self.token(&key)?;
        Ok(key)
    }

    /// A publisher of `ty` on `topic` (fully qualified).
    pub fn publisher(&mut self, topic: &str, ty: MsgType) -> anyhow::Result<RosPublisher> {
        let token = self.endpoint("MP", topic, ty)?;
        let key = ros2::topic_key(self.domain, topic, ty);
        let publisher = self
            .session
            .declare_publisher(key.clone())
            .encoding(zenoh::bytes::Encoding::APPLICATION_CDR)
            .express(true)
            .wait()
            .map_err(|e| anyhow!("publisher {key}: {e}"))?;
        // the GID: a stable 16-byte id of this endpoint (rmw_zenoh hashes its token too)
        let words: Vec<u64> = token.bytes().map(u64::from).collect();
        let h1 = swarmseg_core::rng::hash_words(&words);
        let h2 = swarmseg_core::rng::mix64(h1 ^ 0x9e37_79b9_7f4a_7c15);
        let mut gid = [0u8; 16];
        gid[..8].copy_from_slice(&h1.to_le_bytes());
        gid[8..].copy_from_slice(&h2.to_le_bytes());
        Ok(RosPublisher {
            publisher,
            seq: 0,
            gid,
            key,
        })
    }

    /// A subscription to `ty` on `topic`: samples queue in a FIFO the caller drains.
    pub fn subscriber(
        &mut self,
        topic: &str,
        ty: MsgType,
    ) -> anyhow::Result<Subscriber<FifoChannelHandler<Sample>>> {
        self.endpoint("MS", topic, ty)?;
        let key = ros2::subscription_key(self.domain, topic, ty);
        self.session
            .declare_subscriber(key.clone())
            .wait()
            .map_err(|e| anyhow!("subscriber {key}: {e}"))
    }

    /// A subscription whose samples are stamped with the wall clock (ns) the moment zenoh hands
    /// them over, in zenoh's own thread: arrival times that do not depend on how often the
    /// caller drains the channel (latency measurements).
    pub fn subscriber_stamped(
        &mut self,
        topic: &str,
        ty: MsgType,
    ) -> anyhow::Result<StampedSubscriber> {
        self.endpoint("MS", topic, ty)?;
        let key = ros2::subscription_key(self.domain, topic, ty);
        let (tx, rx) = std::sync::mpsc::channel();
        let sub = self
            .session
            .declare_subscriber(key.clone())
            .callback(move |s: Sample| {
                let _ = tx.send((now_ns(), s));
            })
            .wait()
            .map_err(|e| anyhow!("subscriber {key}: {e}"))?;
        Ok(StampedSubscriber { _sub: sub, rx })
    }

    pub fn close(self) -> anyhow::Result<()> {
        drop(self.tokens);
        self.session
            .close()
            .wait()
            .map_err(|e| anyhow!("closing the zenoh session: {e}"))
            .context("zenoh")
    }
}

/// Samples with their arrival time (ns since the Unix epoch).
pub struct StampedSubscriber {
    _sub: Subscriber<()>,
    pub rx: std::sync::mpsc::Receiver<(i64, Sample)>,
}

impl StampedSubscriber {
    pub fn try_recv(&self) -> Option<(i64, Sample)> {
        self.rx.try_recv().ok()
    }
}

pub struct RosPublisher {
    publisher: Publisher<'static>,
    seq: i64,
    gid: [u8; 16],
    pub key: String,
}

impl RosPublisher {
    /// Publish one CDR payload with its rmw_zenoh attachment.
    pub fn put(&mut self, payload: Vec<u8>) -> anyhow::Result<()> {
        self.seq += 1;
        let att = Attachment {
            seq: self.seq,
            stamp_ns: now_ns(),
            gid: self.gid,
        };
        self.publisher
            .put(payload)
            .attachment(att.encode().to_vec())
            .wait()
            .map_err(|e| anyhow!("put on {}: {e}", self.key))
    }
}

/// The payload and the decoded attachment (if it had a valid one) of a received sample.
pub fn split_sample(s: &Sample) -> (Vec<u8>, Option<Attachment>) {
    let payload = s.payload().to_bytes().into_owned();
    let att = s
        .attachment()
        .and_then(|a| Attachment::decode(&a.to_bytes()));
    (payload, att)
}

/// The type segment of a received key (`<domain>/<topic...>/<type>/<hash>`): a subscription
/// on `.../<type>/*` only matches the right type, but a hash of another ROS release may differ.
pub fn key_type_hash(key: &str) -> Option<&str> {
    key.rsplit('/').next()
}
