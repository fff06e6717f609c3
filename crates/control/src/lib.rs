//! # swarmseg-control
//!
//! The controller contract and the thesis's controllers. A controller is a pure state machine:
//! it sees its own measured state and an inbox of messages, and returns an acceleration plus the
//! messages it broadcasts. Time, tick and its seeded RNG arrive through [`StepCtx`]; nothing here
//! reads a clock, a file or a global.
//!
//! Design decision: the inbox is a slice of [`Delivery`] records that index into a slice of
//! messages, instead of a list of owned messages per receiver. The in-process engine can then
//! hand every receiver a view of one shared message arena (no copy, no allocation per tick),
//! and a robot process can build the same view from the bytes it received. Both present the
//! deliveries in the same order (channel, then sender id), so floating-point sums agree bit for
//! bit between `swarmseg sim` and `swarmseg run`.

pub mod abstraction;
pub mod contract;
pub mod curve;
pub mod estimator;
pub mod radial;
pub mod registry;

pub use contract::{
    Action, Channel, ChannelMask, Controller, Delivery, Inbox, MAX_COLUMNS, Observation, Outbox,
    RobotBrain, StepCtx,
};
pub use registry::{
    ControllerFile, ControllerKind, ControllerSpec, Invalid, KindInfo, KindVisitor, Measure,
    Overlay, WarnCtx,
};
