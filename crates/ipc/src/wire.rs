//! Payload layout. Every sample is a `#[repr(C)]` [`Header`] (iceoryx2 user header) followed by
//! a bincode-encoded body in a `[u8]` slice. No heap type ever sits in shared memory: the body
//! is copied in and decoded out.

use iceoryx2::prelude::ZeroCopySend;
use serde::{Deserialize, Serialize};

/// What a sample is.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[repr(u32)]
pub enum Kind {
    /// robot → world: "I am connected", body = [`Hello`].
    Hello = 1,
    /// world → robot: the observation of one tick, body = [`ObservationWire`].
    Observation = 2,
    /// robot → world: the action of one tick, body = [`ActionWire`].
    Action = 3,
    /// world → robot (and → bridge): the run is over, exit.
    Stop = 4,
    /// bridge → world: "these robots' bodies are mine", body = [`BridgeClaim`].
    BridgeClaim = 5,
    /// bridge → world: a measured state of one bridged robot, body = [`BridgeReport`].
    BridgeReport = 6,
    /// world → bridge: the actions of tick k for the bridged robots, body = [`BridgeCommand`].
    BridgeCommand = 7,
    /// world → robot: communication round `Header::round` of tick k (the messages of the
    /// previous round), body = [`ObservationWire`].
    RoundObservation = 8,
    /// robot → world: the broadcasts of one round, body = [`ActionWire`] (only its outbox
    /// counts).
    RoundAction = 9,
    /// world → watchers (`swarmseg/live`): a snapshot for the live view, body = the
    /// runtime's `LiveFrame`.
    LiveFrame = 10,
    /// uplink → world: the robots of a host that is gone (its daemon died or its link was
    /// lost), body = [`RobotsLost`]; taken only from the publisher those robots said hello
    /// from (docs/multihost.md).
    RobotsLost = 11,
}

impl Kind {
    pub fn from_u32(v: u32) -> Option<Self> {
        Some(match v {
            1 => Kind::Hello,
            2 => Kind::Observation,
            3 => Kind::Action,
            4 => Kind::Stop,
            5 => Kind::BridgeClaim,
            6 => Kind::BridgeReport,
            7 => Kind::BridgeCommand,
            8 => Kind::RoundObservation,
            9 => Kind::RoundAction,
            10 => Kind::LiveFrame,
            11 => Kind::RobotsLost,
            _ => return None,
        })
    }
}

/// The fixed header of every sample.
#[derive(Debug, Default, Clone, Copy, PartialEq, Eq, ZeroCopySend, Serialize, Deserialize)]
#[type_name("SwarmsegHeaderV1")]
#[repr(C)]
pub struct Header {
    /// Hash of the run id: a sample from another run is rejected.
    pub run: u64,
    pub tick: u64,
    /// Sender's sequence number (per publisher, from 0).
    pub seq: u64,
    pub robot: u32,
    pub kind: u32,
    /// Length of the body in bytes; must equal the slice length.
    pub body_len: u32,
    /// The communication round within the tick of a round sample (Kind 8, 9); 0 otherwise.
    pub round: u32,
}

pub fn bincode_config() -> bincode::config::Configuration {
    bincode::config::standard()
}

/// Version of the tick protocol (services, bodies). A robot binary built from another version
/// is refused at hello, with an error that says so, instead of half-working.
pub const PROTOCOL_VERSION: u32 = 8;

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Hello {
    pub pid: u32,
    pub protocol: u32,
}

/// One inbox entry on the wire: sender, channel, index into `messages`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct DeliveryWire {
    pub from: u32,
    pub channel: u8,
    pub index: u32,
}

/// What the world sends robot i at tick k.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ObservationWire {
    pub time: f64,
    /// The robot's current group (it changes on a regroup fault).
    pub group: u16,
    pub position: [f64; 3],
    pub velocity: [f64; 3],
    pub deliveries: Vec<DeliveryWire>,
    /// Bodies of the messages, each the sender's own bincode encoding of its controller message.
    pub messages: Vec<Vec<u8>>,
}

/// The world's borrowed view of an [`ObservationWire`]: it encodes to the same bytes (a byte
/// slice and a `Vec<u8>` are both a length and the bytes in bincode), without copying every
/// message into a fresh vector first.
#[derive(Clone, Debug, Serialize)]
pub struct ObservationRef<'a> {
    pub time: f64,
    pub group: u16,
    pub position: [f64; 3],
    pub velocity: [f64; 3],
    pub deliveries: &'a [DeliveryWire],
    pub messages: &'a [&'a [u8]],
}

/// A robot's view of an [`ObservationWire`] inside the sample: the message bodies are borrowed
/// slices, not one fresh vector each, decoded as bytes rather than element by element. Same
/// bytes on the wire (bincode writes a `Vec<u8>` and a byte slice alike).
#[derive(Clone, Debug, Deserialize)]
pub struct ObservationView<'a> {
    pub time: f64,
    pub group: u16,
    pub position: [f64; 3],
    pub velocity: [f64; 3],
    pub deliveries: Vec<DeliveryWire>,
    #[serde(borrow)]
    pub messages: Vec<&'a [u8]>,
}

/// A robot's borrowed [`ActionWire`]: the outbox bodies from the robot's reused buffers, each
/// written as one byte slice. Encodes to the same bytes as the owned one.
#[derive(Clone, Debug, Serialize)]
pub struct ActionRef<'a> {
    pub accel: [f64; 3],
    pub columns: [f64; swarmseg_control::MAX_COLUMNS],
    pub virtual_point: Option<[f64; 3]>,
    pub outbox: [Option<Bytes<'a>>; swarmseg_control::Channel::COUNT],
    pub sent_ns: u64,
}

/// A byte slice that serde writes as bytes (`serialize_bytes`), not as a sequence of u8.
#[derive(Clone, Copy, Debug)]
pub struct Bytes<'a>(pub &'a [u8]);

impl Serialize for Bytes<'_> {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_bytes(self.0)
    }
}

/// What robot i returns for tick k.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ActionWire {
    pub accel: [f64; 3],
    pub columns: [f64; swarmseg_control::MAX_COLUMNS],
    pub virtual_point: Option<[f64; 3]>,
    /// At most one encoded broadcast per channel (read as bytes, not element by element: the
    /// same encoding, see [`outbox_bytes`]).
    #[serde(with = "outbox_bytes")]
    pub outbox: [Option<Vec<u8>>; swarmseg_control::Channel::COUNT],
    /// When the robot published it, by the machine's monotonic clock
    /// ([`crate::monotonic_ns`]; 0: not stamped). The world times a local robot's real-time
    /// actions by it; a remote robot's clock is another machine's, so not those.
    pub sent_ns: u64,
}

/// The outbox of an [`ActionWire`] as serde bytes. bincode writes a `Vec<u8>` as a sequence
/// (a length, then each byte) and a byte string as a length then the bytes: the same bytes,
/// but the sequence is visited one element at a time, ~1 µs per 340-byte message when decoded.
pub mod outbox_bytes {
    use super::Bytes;
    use serde::de::{self, Deserializer, SeqAccess, Visitor};
    use serde::ser::{SerializeTuple, Serializer};
    use swarmseg_control::Channel;

    type Outbox = [Option<Vec<u8>>; Channel::COUNT];

    pub fn serialize<S: Serializer>(v: &Outbox, s: S) -> Result<S::Ok, S::Error> {
        let mut t = s.serialize_tuple(Channel::COUNT)?;
        for slot in v {
            t.serialize_element(&slot.as_deref().map(Bytes))?;
        }
        t.end()
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Outbox, D::Error> {
        struct Slots;
        impl<'de> Visitor<'de> for Slots {
            type Value = Outbox;
            fn expecting(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
                write!(f, "{} optional byte strings", Channel::COUNT)
            }
            fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<Outbox, A::Error> {
                let mut out: Outbox = Default::default();
                for (i, slot) in out.iter_mut().enumerate() {
                    *slot = seq
                        .next_element::<Option<ByteBuf>>()?
                        .ok_or_else(|| de::Error::invalid_length(i, &self))?
                        .map(|b| b.0);
                }
                Ok(out)
            }
        }
        d.deserialize_tuple(Channel::COUNT, Slots)
    }

    /// An owned byte string read with `deserialize_byte_buf`.
    struct ByteBuf(Vec<u8>);

    impl<'de> serde::Deserialize<'de> for ByteBuf {
        fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
            struct V;
            impl<'de> Visitor<'de> for V {
                type Value = ByteBuf;
                fn expecting(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
                    f.write_str("a byte string")
                }
                fn visit_bytes<E: de::Error>(self, v: &[u8]) -> Result<ByteBuf, E> {
                    Ok(ByteBuf(v.to_vec()))
                }
                fn visit_byte_buf<E: de::Error>(self, v: Vec<u8>) -> Result<ByteBuf, E> {
                    Ok(ByteBuf(v))
                }
                fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<ByteBuf, A::Error> {
                    let mut v = Vec::with_capacity(seq.size_hint().unwrap_or(0).min(1 << 16));
                    while let Some(b) = seq.next_element()? {
                        v.push(b);
                    }
                    Ok(ByteBuf(v))
                }
            }
            d.deserialize_byte_buf(V)
        }
    }
}

/// A bridge takes over the bodies of `robots` (docs/bridge.md): from now on the world takes
/// their state from the bridge's reports and forwards their actions to it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct BridgeClaim {
    pub pid: u32,
    pub protocol: u32,
    pub robots: Vec<u32>,
    /// A name for logs and the run directory (e.g. "ros2").
    pub name: String,
}

/// One measured state of a bridged robot. `Header::tick` is the last command tick the bridge
/// had forwarded when the measurement arrived (lockstep waits for tick k's); `Header::robot`
/// names the robot.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct BridgeReport {
    /// The reporting bridge's pid: the world takes reports only from the robot's owner.
    pub bridge_pid: u32,
    /// The bridge's sequence number for this robot (strictly increasing).
    pub seq: u64,
    /// When the measurement was taken, by the robot's clock, nanoseconds.
    pub stamp_ns: i64,
    /// The controlled point (the projection point of a unicycle, App. A.1.2) and its velocity.
    pub position: [f64; 3],
    pub velocity: [f64; 3],
    /// Heading of the body, radians (NaN when the robot has none).
    pub heading: f64,
}

/// What the world forwards to the bridges at tick k (`Header::tick`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct BridgeCommand {
    pub time: f64,
    pub dt: f64,
    /// The world's wall clock when it published this command (ns since the Unix epoch): the
    /// start of the action → `cmd_vel` latency the bridge measures.
    pub sent_unix_ns: i64,
    pub robots: Vec<BridgeEntry>,
    /// The other (simulated, or another bridge's) alive robots within R_com of a bridged
    /// robot: [x, y, vx, vy] of their controlled points, for the bridge's barrier certificate.
    pub neighbours: Vec<[f64; 4]>,
}

#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct BridgeEntry {
    pub robot: u32,
    /// The pid of the bridge that owns this robot: any other bridge ignores the entry (and a
    /// bridge that never sees its pid knows its claim was refused).
    pub owner: u32,
    /// The controller's double-integrator command u (eq. A.13: the acceleration of the point).
    pub accel: [f64; 3],
    /// The state the controller was given at this tick.
    pub position: [f64; 3],
    pub velocity: [f64; 3],
    /// Wall-clock seconds since this robot's controller last delivered an action (frozen or
    /// silent controllers age). Past the bridge's watchdog the robot is stopped, as for a
    /// silent world.
    pub action_age_s: f64,
}

/// The robots of a host that is gone fail at the tick this arrives (uplink → world).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RobotsLost {
    /// The host's name (`swarmseg host --name`).
    pub host: String,
    pub robots: Vec<u32>,
    /// The whole host is gone (its token went), not one robot process on it.
    pub whole_host: bool,
    /// Why, for the log and `summary.json` (e.g. "liveliness token gone").
    pub reason: String,
}

/// One sample as it crosses a host boundary (docs/multihost.md): the header and body of an
/// iceoryx2 sample, unchanged. A [`Batch`] is what one zenoh message carries.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Frame {
    pub header: Header,
    pub body: Vec<u8>,
}

/// The samples of one tick (or round) between the world and the robots of one host.
pub type Batch = Vec<Frame>;

pub fn encode<T: Serialize>(v: &T, buf: &mut Vec<u8>) {
    buf.clear();
    bincode::serde::encode_into_std_write(v, buf, bincode_config())
        .expect("encoding into a Vec cannot fail");
}

/// Decode a whole body (64 MiB at most; trailing bytes are an error).
pub fn decode<T: for<'de> Deserialize<'de>>(bytes: &[u8]) -> Result<T, crate::IpcError> {
    decode_borrowed(bytes)
}

/// [`decode`] for types that may borrow from `bytes` ([`ObservationView`]).
pub fn decode_borrowed<'a, T: Deserialize<'a>>(bytes: &'a [u8]) -> Result<T, crate::IpcError> {
    let (v, used): (T, usize) = bincode::serde::borrow_decode_from_slice(
        bytes,
        bincode_config().with_limit::<{ 64 << 20 }>(),
    )
    .map_err(|e| crate::IpcError::Malformed(e.to_string()))?;
    if used != bytes.len() {
        return Err(crate::IpcError::Malformed(format!(
            "{} trailing bytes",
            bytes.len() - used
        )));
    }
    Ok(v)
}

/// The 64-bit tag of a run id, as carried in [`Header::run`].
pub fn run_tag(run_id: &str) -> u64 {
    let words: Vec<u64> = run_id.bytes().map(u64::from).collect();
    swarmseg_core::rng::hash_words(&words)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bodies_round_trip_and_garbage_is_an_error() {
        let a = ActionWire {
            accel: [1.5, -2.0, 0.0],
            columns: [2.4, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
            virtual_point: Some([0.1, 0.2, 0.0]),
            outbox: [Some(vec![1, 2, 3]), None, None, None],
            sent_ns: 17,
        };
        let mut buf = Vec::new();
        encode(&a, &mut buf);
        assert_eq!(decode::<ActionWire>(&buf).unwrap(), a);
        assert!(
            decode::<ActionWire>(&buf[..buf.len() - 1]).is_err(),
            "truncated"
        );
        let mut longer = buf.clone();
        longer.push(0);
        assert!(decode::<ActionWire>(&longer).is_err(), "trailing bytes");
        assert!(decode::<ObservationWire>(&[0xff; 9]).is_err());
    }

    #[test]
    fn the_borrowed_observation_encodes_like_the_owned_one() {
        let owned = ObservationWire {
            time: 0.5,
            group: 2,
            position: [1.0, 2.0, 0.0],
            velocity: [0.0, -1.0, 0.0],
            deliveries: vec![
                DeliveryWire {
                    from: 3,
                    channel: 0,
                    index: 0,
                },
                DeliveryWire {
                    from: 4,
                    channel: 1,
                    index: 1,
                },
            ],
            messages: vec![vec![9, 8, 7], (0..=255).collect()],
        };
        let msgs: Vec<&[u8]> = owned.messages.iter().map(Vec::as_slice).collect();
        let borrowed = ObservationRef {
            time: owned.time,
            group: owned.group,
            position: owned.position,
            velocity: owned.velocity,
            deliveries: &owned.deliveries,
            messages: &msgs,
        };
        let (mut a, mut b) = (Vec::new(), Vec::new());
        encode(&owned, &mut a);
        encode(&borrowed, &mut b);
        assert_eq!(a, b);
        assert_eq!(decode::<ObservationWire>(&b).unwrap(), owned);
        let view: ObservationView<'_> = decode_borrowed(&b).unwrap();
        assert_eq!(view.messages, msgs);
        assert_eq!(view.deliveries, owned.deliveries);
        assert_eq!((view.time, view.group), (owned.time, owned.group));
        assert!(decode_borrowed::<ObservationView<'_>>(&b[..b.len() - 1]).is_err());
    }

    #[test]
    fn the_borrowed_action_encodes_like_the_owned_one() {
        let owned = ActionWire {
            accel: [1.5, -2.0, 0.0],
            columns: [2.4, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0],
            virtual_point: None,
            outbox: [Some((0..=255).collect()), None, Some(vec![]), Some(vec![7])],
            sent_ns: u64::MAX - 3,
        };
        let borrowed = ActionRef {
            accel: owned.accel,
            columns: owned.columns,
            virtual_point: owned.virtual_point,
            outbox: std::array::from_fn(|c| owned.outbox[c].as_deref().map(Bytes)),
            sent_ns: owned.sent_ns,
        };
        // the derived encoding, the outbox as sequences of u8 (protocol 6's, with the stamp)
        #[derive(Serialize)]
        struct SeqAction {
            accel: [f64; 3],
            columns: [f64; swarmseg_control::MAX_COLUMNS],
            virtual_point: Option<[f64; 3]>,
            outbox: [Option<Vec<u8>>; swarmseg_control::Channel::COUNT],
            sent_ns: u64,
        }
        let seq = SeqAction {
            accel: owned.accel,
            columns: owned.columns,
            virtual_point: owned.virtual_point,
            outbox: owned.outbox.clone(),
            sent_ns: owned.sent_ns,
        };
        let (mut a, mut b, mut c) = (Vec::new(), Vec::new(), Vec::new());
        encode(&owned, &mut a);
        encode(&borrowed, &mut b);
        encode(&seq, &mut c);
        assert_eq!(a, b);
        assert_eq!(a, c);
        assert_eq!(decode::<ActionWire>(&c).unwrap(), owned);
    }

    #[test]
    fn run_tags_differ_between_runs_and_header_is_plain_data() {
        assert_ne!(run_tag("a1b2"), run_tag("a1b3"));
        assert_eq!(run_tag("a1b2"), run_tag("a1b2"));
        assert_eq!(std::mem::size_of::<Header>(), 40);
        assert_eq!(Kind::from_u32(3), Some(Kind::Action));
        assert_eq!(Kind::from_u32(77), None);
    }
}
