//! # swarmseg-core
//!
//! The pure layer of swarmseg: vectors, the double-integrator model of thesis eq. (4.1),
//! seeded random streams, communication graphs and the segregation metrics. Nothing in this
//! crate touches a file, a clock, a thread or a socket, so that everything a controller or the
//! engine computes is a function of the scenario and its seed.
//!
//! Design decision: all positions are `Vector3<f64>`, with `z = 0` in 2D. One type keeps the
//! engine, the recorder and the wire format dimension-agnostic; the price is one unused float per
//! vector in 2D, which measured nothing in the benchmarks.

pub mod barrier;
pub mod cluster;
pub mod curves;
pub mod dynamics;
pub mod graph;
pub mod ids;
pub mod metrics;
pub mod rng;
pub mod unicycle;

pub use ids::{GroupId, RobotId};

/// A position, velocity or acceleration. 2D quantities keep `z = 0`.
pub type Vec3 = nalgebra::Vector3<f64>;
