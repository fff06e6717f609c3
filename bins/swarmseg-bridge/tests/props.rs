//! Property tests of what the bridge reads from outside (issue 14): the CDR decoders of the ROS 2
//! messages, rmw_zenoh's attachment, the MAVLink datagram decoder, and the TOML config. Random bytes and damaged valid
//! encodings must decode to a value or an error, never a panic or a huge allocation; a config
//! with one field changed to an arbitrary value loads or says what is wrong.

#[path = "../../../tests/common/fuzz_cases.rs"]
mod fuzz_cases;
#[path = "../../../tests/common/toml_mutate.rs"]
mod toml_mutate;

use proptest::prelude::*;
use swarmseg_bridge::config::BridgeConfig;
use swarmseg_bridge::mavlink::link::decode_datagram;
use swarmseg_bridge::ros2::{self, Attachment, Measured, MsgType};
use toml_mutate::{edit, mutate};

/// The largest single allocation this test binary asked for (a decoder that trusts a length
/// field asks for gigabytes).
struct Largest;
static LARGEST: std::sync::atomic::AtomicUsize = std::sync::atomic::AtomicUsize::new(0);

// SAFETY: forwards to the system allocator; only records the requested size.
unsafe impl std::alloc::GlobalAlloc for Largest {
    unsafe fn alloc(&self, l: std::alloc::Layout) -> *mut u8 {
        LARGEST.fetch_max(l.size(), std::sync::atomic::Ordering::Relaxed);
        unsafe { std::alloc::System.alloc(l) }
    }
    unsafe fn dealloc(&self, p: *mut u8, l: std::alloc::Layout) {
        unsafe { std::alloc::System.dealloc(p, l) }
    }
}

#[global_allocator]
static ALLOC: Largest = Largest;

/// Regression (found by the property tests below): a frame id whose length field claims
/// ~4 GB made the `cdr` crate allocate it before noticing the payload is 40 bytes long.
#[test]
fn a_huge_string_length_is_refused_without_allocating_it() {
    let mut b = ros2::encode_command(MsgType::TwistStamped, 0.1, 0.2, 5, "map");
    // encapsulation (4) + stamp (8): the frame id's length field
    b[12..16].copy_from_slice(&0xffff_fff0u32.to_le_bytes());
    LARGEST.store(0, std::sync::atomic::Ordering::Relaxed);
    assert!(ros2::decode_command(MsgType::TwistStamped, &b).is_err());
    let largest = LARGEST.load(std::sync::atomic::Ordering::Relaxed);
    assert!(largest < 1 << 20, "the decoder asked for {largest} bytes");
}

const TYPES: [MsgType; 4] = [
    MsgType::Twist,
    MsgType::TwistStamped,
    MsgType::Odometry,
    MsgType::PoseStamped,
];

fn decode_everything(bytes: &[u8]) {
    for ty in TYPES {
        let _ = ros2::decode_measured(ty, bytes);
        let _ = ros2::decode_command(ty, bytes);
    }
    let _ = Attachment::decode(bytes);
}

fn valid() -> impl Strategy<Value = Vec<u8>> {
    (
        any::<bool>(),
        any::<f64>(),
        any::<f64>(),
        any::<i64>(),
        "[a-z/_]{0,12}",
    )
        .prop_map(|(measured, a, b, stamp, frame)| {
            if measured {
                let m = Measured {
                    stamp_ns: stamp,
                    x: a,
                    y: b,
                    theta: a - b,
                    twist: Some((b, a)),
                };
                ros2::encode_measured(MsgType::Odometry, &m, &frame, "base_link")
            } else {
                ros2::encode_command(MsgType::TwistStamped, a, b, stamp, &frame)
            }
        })
}

fn config_seed() -> toml::Table {
    let path = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../examples/bridge-ros2.toml"
    );
    let text = std::fs::read_to_string(path).unwrap();
    BridgeConfig::parse(&text, path).expect("the example config loads");
    text.parse().unwrap()
}

proptest! {
    #![proptest_config(fuzz_cases::config(3000))]

    #[test]
    fn random_bytes_never_panic_a_ros_decoder(
        head in prop::sample::select(vec![vec![], vec![0u8, 1, 0, 0], vec![0u8, 0, 0, 0]]),
        tail in prop::collection::vec(any::<u8>(), 0..200),
    ) {
        let mut b = head;
        b.extend(tail);
        decode_everything(&b);
    }

    #[test]
    fn damaged_ros_messages_never_panic_a_decoder(
        bytes in valid(),
        at in any::<prop::sample::Index>(),
        flip in 1..=255u8,
        cut in any::<prop::sample::Index>(),
        huge in any::<bool>(),
    ) {
        let mut b = bytes;
        let k = at.index(b.len());
        if huge {
            // a string or sequence length near u32::MAX, where the frame id's length sits
            b.splice(k..k, [0xf0, 0xff, 0xff, 0xff]);
        } else {
            b[k] ^= flip;
        }
        decode_everything(&b);
        b.truncate(cut.index(b.len()));
        decode_everything(&b);
    }

    #[test]
    fn a_config_with_one_field_changed_loads_or_says_what_is_wrong(
        at in any::<prop::sample::Index>(),
        e in edit(),
    ) {
        let text = mutate(&config_seed(), at, e);
        if let Err(err) = BridgeConfig::parse(&text, "fuzz.toml") {
            prop_assert!(err.to_string().len() > 10, "{err}");
        }
    }
}

/// A MAVLink 2 LOCAL_POSITION_NED frame, as a vehicle sends it.
fn mav_position(system: u8, x: f32, t: u32) -> Vec<u8> {
    use mavlink::dialects::common::{LOCAL_POSITION_NED_DATA, MavMessage};
    let mut b = Vec::new();
    let h = mavlink::MavHeader {
        system_id: u32::from(system),
        component_id: 1,
        sequence: 0,
    };
    let m = MavMessage::LOCAL_POSITION_NED(LOCAL_POSITION_NED_DATA {
        time_boot_ms: t,
        x,
        ..LOCAL_POSITION_NED_DATA::DEFAULT
    });
    mavlink::write_v2_msg(&mut b, h, &m).unwrap();
    b
}

fn mav_config_seed() -> toml::Table {
    let path = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../examples/bridge-mavlink.toml"
    );
    let text = std::fs::read_to_string(path).unwrap();
    BridgeConfig::parse(&text, path).expect("the example config loads");
    text.parse().unwrap()
}

proptest! {
    #![proptest_config(fuzz_cases::config(3000))]

    #[test]
    fn an_intact_mavlink_frame_decodes_to_itself(system in 1..=254u8, x in any::<f32>(), t in any::<u32>()) {
        let mut got = Vec::new();
        let (n, bad) = decode_datagram(&mav_position(system, x, t), |h, m| got.push((h, m)));
        prop_assert_eq!((n, bad), (1, 0));
        prop_assert_eq!(got[0].0.system_id, u32::from(system));
        match &got[0].1 {
            mavlink::dialects::common::MavMessage::LOCAL_POSITION_NED(p) => {
                prop_assert_eq!(p.time_boot_ms, t);
                prop_assert!(p.x.to_bits() == x.to_bits());
            }
            other => prop_assert!(false, "{other:?}"),
        }
    }

    #[test]
    fn random_and_damaged_mavlink_datagrams_never_panic_the_decoder(
        tail in prop::collection::vec(any::<u8>(), 0..300),
        x in any::<f32>(),
        at in any::<prop::sample::Index>(),
        flip in 1..=255u8,
        cut in any::<prop::sample::Index>(),
    ) {
        LARGEST.store(0, std::sync::atomic::Ordering::Relaxed);
        let _ = decode_datagram(&tail, |_, _| {});
        let mut b = mav_position(7, x, 3);
        let k = at.index(b.len());
        b[k] ^= flip;
        // a damaged byte breaks the CRC (or the header): that frame is not taken
        let (n, _) = decode_datagram(&b, |_, _| {});
        prop_assert_eq!(n, 0, "a damaged frame (byte {}) was taken", k);
        b.truncate(cut.index(b.len()));
        let _ = decode_datagram(&b, |_, _| {});
        let largest = LARGEST.load(std::sync::atomic::Ordering::Relaxed);
        prop_assert!(largest < 1 << 20, "the decoder asked for {largest} bytes");
    }

    #[test]
    fn a_mavlink_config_with_one_field_changed_loads_or_says_what_is_wrong(
        at in any::<prop::sample::Index>(),
        e in edit(),
    ) {
        let text = mutate(&mav_config_seed(), at, e);
        if let Err(err) = BridgeConfig::parse(&text, "fuzz.toml") {
            prop_assert!(err.to_string().len() > 10, "{err}");
        }
    }
}
