//! Property tests of the payload decoders (issue 14): every body of `wire.rs` and every
//! controller's broadcast message, decoded from random bytes and from valid encodings that were
//! truncated, extended or had bytes flipped. A decoder answers Ok or an error, never a panic,
//! and whatever it accepts encodes again to bytes that decode to the same value.

#[path = "../../../tests/common/fuzz_cases.rs"]
mod fuzz_cases;
use proptest::prelude::*;
use serde::Serialize;
use serde::de::DeserializeOwned;
use swarmseg_control::{abstraction, curve, estimator, radial};
use swarmseg_ipc::wire::{
    self, ActionWire, BridgeClaim, BridgeCommand, BridgeEntry, BridgeReport, DeliveryWire, Hello,
    ObservationWire,
};

/// Decode `bytes` as `T`; if accepted, the value must survive an encode/decode round trip.
fn decodes_cleanly<T: Serialize + DeserializeOwned>(bytes: &[u8]) -> Result<(), TestCaseError> {
    if let Ok(v) = wire::decode::<T>(bytes) {
        let mut again = Vec::new();
        wire::encode(&v, &mut again);
        let back = wire::decode::<T>(&again);
        prop_assert!(
            back.is_ok(),
            "re-encoded value did not decode: {:?}",
            back.err()
        );
        let mut twice = Vec::new();
        wire::encode(&back.unwrap(), &mut twice);
        prop_assert_eq!(again, twice);
    }
    Ok(())
}

/// Every body type the transport decodes.
fn all_decoders(bytes: &[u8]) -> Result<(), TestCaseError> {
    decodes_cleanly::<Hello>(bytes)?;
    decodes_cleanly::<ObservationWire>(bytes)?;
    decodes_cleanly::<ActionWire>(bytes)?;
    decodes_cleanly::<BridgeClaim>(bytes)?;
    decodes_cleanly::<BridgeReport>(bytes)?;
    decodes_cleanly::<BridgeCommand>(bytes)?;
    decodes_cleanly::<radial::RadialMsg>(bytes)?;
    decodes_cleanly::<curve::CurveMsg>(bytes)?;
    decodes_cleanly::<abstraction::AbstractionMsg>(bytes)?;
    decodes_cleanly::<estimator::EstimatorMsg>(bytes)?;
    Ok(())
}

fn f() -> impl Strategy<Value = f64> {
    prop_oneof![any::<f64>(), -10.0..10.0f64, Just(f64::NAN)]
}

fn v3() -> impl Strategy<Value = [f64; 3]> {
    [f(), f(), f()]
}

fn observation() -> impl Strategy<Value = ObservationWire> {
    (
        f(),
        any::<u16>(),
        v3(),
        v3(),
        prop::collection::vec(
            (any::<u32>(), any::<u8>(), any::<u32>()).prop_map(|(from, channel, index)| {
                DeliveryWire {
                    from,
                    channel,
                    index,
                }
            }),
            0..6,
        ),
        prop::collection::vec(prop::collection::vec(any::<u8>(), 0..40), 0..6),
    )
        .prop_map(
            |(time, group, position, velocity, deliveries, messages)| ObservationWire {
                time,
                group,
                position,
                velocity,
                deliveries,
                messages,
            },
        )
}

fn action() -> impl Strategy<Value = ActionWire> {
    (
        v3(),
        [f(), f(), f(), f()],
        prop::option::of(v3()),
        prop::collection::vec(
            prop::option::of(prop::collection::vec(any::<u8>(), 0..40)),
            swarmseg_control::Channel::COUNT,
        ),
        any::<u64>(),
    )
        .prop_map(|(accel, columns, virtual_point, outbox, sent_ns)| {
            let mut o: [Option<Vec<u8>>; swarmseg_control::Channel::COUNT] = Default::default();
            for (slot, v) in o.iter_mut().zip(outbox) {
                *slot = v;
            }
            let mut c = [0.0; swarmseg_control::MAX_COLUMNS];
            for (slot, v) in c.iter_mut().zip(columns) {
                *slot = v;
            }
            ActionWire {
                accel,
                columns: c,
                virtual_point,
                outbox: o,
                sent_ns,
            }
        })
}

fn command() -> impl Strategy<Value = BridgeCommand> {
    (
        f(),
        f(),
        any::<i64>(),
        prop::collection::vec((any::<u32>(), any::<u32>(), v3(), v3(), v3(), f()), 0..4),
        prop::collection::vec([f(), f(), f(), f()], 0..4),
    )
        .prop_map(
            |(time, dt, sent_unix_ns, robots, neighbours)| BridgeCommand {
                time,
                dt,
                sent_unix_ns,
                robots: robots
                    .into_iter()
                    .map(
                        |(robot, owner, accel, position, velocity, action_age_s)| BridgeEntry {
                            robot,
                            owner,
                            accel,
                            position,
                            velocity,
                            action_age_s,
                        },
                    )
                    .collect(),
                neighbours,
            },
        )
}

/// A valid encoding of one of the bodies.
fn valid_bytes() -> impl Strategy<Value = Vec<u8>> {
    let enc = |v: &dyn erased::Enc| v.bytes();
    prop_oneof![
        observation().prop_map(move |o| enc(&o)),
        action().prop_map(move |a| enc(&a)),
        command().prop_map(move |c| enc(&c)),
        (
            any::<u32>(),
            any::<u32>(),
            prop::collection::vec(any::<u32>(), 0..5),
            ".{0,8}"
        )
            .prop_map(move |(pid, protocol, robots, name)| enc(&BridgeClaim {
                pid,
                protocol,
                robots,
                name
            })),
        (any::<u32>(), any::<u64>(), any::<i64>(), v3(), v3(), f()).prop_map(
            move |(bridge_pid, seq, stamp_ns, position, velocity, heading)| enc(&BridgeReport {
                bridge_pid,
                seq,
                stamp_ns,
                position,
                velocity,
                heading
            })
        ),
        (any::<u32>(), any::<u32>()).prop_map(move |(pid, protocol)| enc(&Hello { pid, protocol })),
    ]
}

mod erased {
    /// Encode any body through one closure type.
    pub trait Enc {
        fn bytes(&self) -> Vec<u8>;
    }
    impl<T: serde::Serialize> Enc for T {
        fn bytes(&self) -> Vec<u8> {
            let mut b = Vec::new();
            swarmseg_ipc::wire::encode(self, &mut b);
            b
        }
    }
}

#[derive(Debug, Clone)]
enum Damage {
    Truncate(prop::sample::Index),
    Flip(prop::sample::Index, u8),
    Insert(prop::sample::Index, Vec<u8>),
    Append(Vec<u8>),
    /// A huge length claim (bincode's 8-byte varint marker) spliced in.
    HugeLength(prop::sample::Index),
}

fn damage() -> impl Strategy<Value = Damage> {
    prop_oneof![
        any::<prop::sample::Index>().prop_map(Damage::Truncate),
        (any::<prop::sample::Index>(), 1..=255u8).prop_map(|(i, x)| Damage::Flip(i, x)),
        (
            any::<prop::sample::Index>(),
            prop::collection::vec(any::<u8>(), 1..8)
        )
            .prop_map(|(i, b)| Damage::Insert(i, b)),
        prop::collection::vec(any::<u8>(), 1..8).prop_map(Damage::Append),
        any::<prop::sample::Index>().prop_map(Damage::HugeLength),
    ]
}

fn apply(mut b: Vec<u8>, d: &Damage) -> Vec<u8> {
    if b.is_empty() {
        return b;
    }
    match d {
        Damage::Truncate(i) => b.truncate(i.index(b.len())),
        Damage::Flip(i, x) => {
            let k = i.index(b.len());
            b[k] ^= x;
        }
        Damage::Insert(i, bytes) => {
            let k = i.index(b.len());
            b.splice(k..k, bytes.iter().copied());
        }
        Damage::Append(bytes) => b.extend(bytes),
        Damage::HugeLength(i) => {
            let k = i.index(b.len());
            b.splice(k..k, [0xfd, 0xff, 0xff, 0xff, 0xff, 0xff, 0xff, 0xff, 0x0f]);
        }
    }
    b
}

proptest! {
    #![proptest_config(fuzz_cases::config(4000))]

    #[test]
    fn random_bytes_never_panic_a_decoder(bytes in prop::collection::vec(any::<u8>(), 0..300)) {
        all_decoders(&bytes)?;
    }

    #[test]
    fn damaged_valid_payloads_never_panic_a_decoder(
        bytes in valid_bytes(),
        d in prop::collection::vec(damage(), 1..4),
    ) {
        let damaged = d.iter().fold(bytes, apply);
        all_decoders(&damaged)?;
    }

    #[test]
    fn a_truncated_or_extended_body_is_always_refused(
        o in observation(),
        a in action(),
        cut in any::<prop::sample::Index>(),
        extra in 0u8..=255,
    ) {
        let mut b = Vec::new();
        wire::encode(&o, &mut b);
        prop_assert!(wire::decode::<ObservationWire>(&b[..cut.index(b.len())]).is_err());
        b.push(extra);
        prop_assert!(wire::decode::<ObservationWire>(&b).is_err());
        wire::encode(&a, &mut b);
        prop_assert!(wire::decode::<ActionWire>(&b[..cut.index(b.len())]).is_err());
        b.push(extra);
        prop_assert!(wire::decode::<ActionWire>(&b).is_err());
    }
}
