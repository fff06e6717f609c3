//! # swarmseg-world
//!
//! The engine. It owns the tick (sense → control → route → measure → record → act; recording
//! before acting is explained in [`engine`]) in one place, [`engine::Engine`], and is driven
//! two ways: by the in-process [`sim::Sim`], which calls controllers directly, and by the world
//! process of `swarmseg run` (its driver is `swarmseg_runtime::world`), which reaches
//! controllers over IPC. Both drivers call the same `Engine` methods, so they cannot drift
//! apart; `tests/runtime.rs` (the `…equals_sim…` tests) holds them to identical bits.
//!
//! Design decision: the engine is generic over the message type `M`. `Sim` instantiates it with
//! the controller's own message (no serialisation on the hot path); the world process
//! instantiates it with opaque bytes, which it routes without decoding. The medium treats
//! messages as values it moves, never inspects.

pub mod bodies;
pub mod columnar;
pub mod engine;
pub mod error;
pub mod faults;
pub mod grid;
pub mod live;
pub mod medium;
pub mod parallel;
pub mod recorder;
pub mod scenario;
pub mod sim;
pub mod verlet;

pub use error::WorldError;
pub use scenario::Scenario;
