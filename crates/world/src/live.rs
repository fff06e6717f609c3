//! What a live viewer gets of a running swarm: one [`LiveFrame`] per shown tick, read off the
//! engine after [`Engine::finish_tick`] without changing it (the run's bits are the same with
//! or without a viewer). How often frames are taken is the caller's business (a wall-clock
//! gate in the runtime layer; nothing here reads a clock).

use crate::engine::Engine;
use serde::{Deserialize, Serialize};

/// One shown tick: the bodies after the tick's step, and the tick's metrics.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct LiveFrame {
    /// The tick whose metrics these are (its `metrics.csv` row has the same values).
    pub tick: u64,
    pub time: f64,
    /// Positions after the tick's step; NaN for a robot whose body is not shown (not yet
    /// joined, or removed after it failed).
    pub x: Vec<f64>,
    pub y: Vec<f64>,
    pub z: Vec<f64>,
    pub groups: Vec<u16>,
    pub alive: Vec<bool>,
    /// Bodies owned by a bridge (real robots), as the engine has them now.
    pub external: Vec<bool>,
    /// The controller's trajectory columns (`KindInfo::columns`), robot-major.
    pub columns: Vec<f64>,
    /// Messages waiting in each robot's inbox for its next observation.
    pub inbox: Vec<u32>,
    /// The tick's segregation error, information fraction and traffic, as in `metrics.csv`.
    pub segregation_error: f64,
    pub information_fraction: f64,
    pub alive_count: u32,
    /// sent, delivered, dropped_range, dropped_loss, dropped_partition, dropped_overflow,
    /// delayed, duplicated (the `metrics.csv` columns of the same names).
    pub traffic: [u64; 8],
    /// Real-time runs: late actions so far (all robots) and per robot. Empty otherwise.
    pub late_actions: Option<u64>,
    pub late_per_robot: Vec<u64>,
}

/// The names of [`LiveFrame::traffic`], in order.
pub const TRAFFIC_NAMES: [&str; 8] = [
    "sent",
    "delivered",
    "dropped_range",
    "dropped_loss",
    "dropped_partition",
    "dropped_overflow",
    "delayed",
    "duplicated",
];

impl LiveFrame {
    /// The frame of the tick the engine just finished (None before the first tick).
    pub fn of_engine<M: Clone + Send + Sync>(engine: &Engine<M>) -> Option<Self> {
        let m = engine.last_metrics()?;
        let n = engine.len();
        let ncols = engine.scenario().controller.info().columns.len();
        let visible = engine.visible();
        let mut x = Vec::with_capacity(n);
        let mut y = Vec::with_capacity(n);
        let mut z = Vec::with_capacity(n);
        let mut columns = Vec::with_capacity(n * ncols);
        let mut inbox = Vec::with_capacity(n);
        for (i, s) in engine.states().iter().enumerate() {
            let shown = visible[i];
            x.push(if shown { s.position.x } else { f64::NAN });
            y.push(if shown { s.position.y } else { f64::NAN });
            z.push(if shown { s.position.z } else { f64::NAN });
            columns.extend_from_slice(&engine.actions()[i].columns[..ncols]);
            inbox.push(engine.observation(i).inbox.len() as u32);
        }
        let t = &m.traffic;
        Some(LiveFrame {
            tick: m.tick,
            time: m.time,
            x,
            y,
            z,
            groups: engine.groups().to_vec(),
            alive: engine.alive().to_vec(),
            external: engine.external().to_vec(),
            columns,
            inbox,
            segregation_error: m.segregation.value(),
            information_fraction: m.information_fraction,
            alive_count: m.alive,
            traffic: [
                t.sent,
                t.delivered,
                t.dropped_range,
                t.dropped_loss,
                t.dropped_partition,
                t.dropped_overflow,
                t.delayed,
                t.duplicated,
            ],
            late_actions: None,
            late_per_robot: Vec::new(),
        })
    }
}
