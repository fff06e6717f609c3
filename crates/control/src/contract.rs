//! The `Controller` trait and the types it exchanges with the engine (ARCHITECTURE.md,
//! "Controllers"). One tick of a robot: `step(ctx, observation) -> action`.

use rand_chacha::ChaCha8Rng;
use serde::{Serialize, de::DeserializeOwned};
use swarmseg_core::dynamics::BodyState;
use swarmseg_core::{GroupId, RobotId, Vec3};

/// How a broadcast travels. The world's medium decides who receives it.
#[derive(
    Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash, serde::Serialize, serde::Deserialize,
)]
#[serde(rename_all = "snake_case")]
#[repr(u8)]
pub enum Channel {
    /// Every robot within R_com of the sender at send time (thesis Sec. 4.1.1; a_ij of eq. 4.35).
    Range = 0,
    /// The sender's neighbours in the fixed underlying topology (Secs. 4.2.2, 4.3.4.1).
    Topology = 1,
    /// Every robot of the sender's group (Ch. 3 controllers).
    Group = 2,
    /// Every robot (Ch. 3 controllers filter it themselves).
    Global = 3,
}

impl Channel {
    pub const ALL: [Channel; 4] = [
        Channel::Range,
        Channel::Topology,
        Channel::Group,
        Channel::Global,
    ];
    pub const COUNT: usize = 4;

    pub fn index(self) -> usize {
        self as usize
    }

    pub fn from_index(i: u8) -> Option<Self> {
        Self::ALL.get(i as usize).copied()
    }

    pub fn name(self) -> &'static str {
        match self {
            Channel::Range => "range",
            Channel::Topology => "topology",
            Channel::Group => "group",
            Channel::Global => "global",
        }
    }
}

/// One message in a robot's inbox: who sent it, on which channel, and where its body is.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct Delivery {
    pub from: RobotId,
    pub channel: Channel,
    /// Index into [`Inbox::messages`].
    pub index: u32,
}

/// A robot's inbox at one tick: deliveries in (channel, sender) order, and the message bodies
/// they point at.
#[derive(Debug)]
pub struct Inbox<'a, M> {
    pub deliveries: &'a [Delivery],
    pub messages: &'a [M],
}

impl<'a, M> Clone for Inbox<'a, M> {
    fn clone(&self) -> Self {
        *self
    }
}
impl<'a, M> Copy for Inbox<'a, M> {}

impl<'a, M> Inbox<'a, M> {
    pub fn empty() -> Self {
        Self {
            deliveries: &[],
            messages: &[],
        }
    }

    /// All deliveries with their message.
    pub fn iter(&self) -> impl Iterator<Item = (Delivery, &'a M)> + 'a {
        let msgs = self.messages;
        self.deliveries
            .iter()
            .map(move |d| (*d, &msgs[d.index as usize]))
    }

    /// Deliveries of one channel, in sender order.
    pub fn on(&self, channel: Channel) -> impl Iterator<Item = (RobotId, &'a M)> + 'a {
        let msgs = self.messages;
        self.deliveries
            .iter()
            .filter(move |d| d.channel == channel)
            .map(move |d| (d.from, &msgs[d.index as usize]))
    }

    pub fn len(&self) -> usize {
        self.deliveries.len()
    }

    pub fn is_empty(&self) -> bool {
        self.deliveries.is_empty()
    }
}

/// What a robot senses at the start of tick k (ARCHITECTURE.md, tick step 1).
#[derive(Debug)]
pub struct Observation<'a, M> {
    pub tick: u64,
    pub time: f64,
    /// Its own measured position and velocity.
    pub state: BodyState,
    pub inbox: Inbox<'a, M>,
}

/// Everything a controller may use besides its own state and the observation.
#[derive(Debug)]
pub struct StepCtx<'a> {
    pub tick: u64,
    pub time: f64,
    pub dt: f64,
    pub robot: RobotId,
    pub group: GroupId,
    /// This robot's controller stream, from (seed, robot id).
    pub rng: &'a mut ChaCha8Rng,
}

/// Most per-robot columns a controller may add to `trajectory.csv`.
pub const MAX_COLUMNS: usize = 8;

/// A controller's output for one tick. The engine keeps one per robot and clears it before each
/// step, so a controller that broadcasts fixed-size messages allocates nothing per tick.
#[derive(Clone, Debug)]
pub struct Action<M> {
    /// Commanded acceleration u_i (eq. 4.1); z = 0 in 2D.
    pub accel: Vec3,
    /// At most one broadcast per channel per tick, indexed by [`Channel::index`].
    pub outbox: [Option<M>; Channel::COUNT],
    /// Values of the controller's trajectory columns ([`Controller::COLUMNS`]).
    pub columns: [f64; MAX_COLUMNS],
    /// The point the controller steers towards, when it has one (radial: its virtual point
    /// z_i). Metrics use the mean of these as the rendezvous centre of Scenario 1.
    pub virtual_point: Option<Vec3>,
}

impl<M> Default for Action<M> {
    fn default() -> Self {
        Self {
            accel: Vec3::zeros(),
            outbox: [None, None, None, None],
            columns: [0.0; MAX_COLUMNS],
            virtual_point: None,
        }
    }
}

impl<M> Action<M> {
    pub fn clear(&mut self) {
        self.accel = Vec3::zeros();
        for slot in &mut self.outbox {
            *slot = None;
        }
        self.columns = [0.0; MAX_COLUMNS];
        self.virtual_point = None;
    }

    /// Broadcast `msg` on `channel` this tick (replaces an earlier broadcast on it).
    pub fn broadcast(&mut self, channel: Channel, msg: M) {
        self.outbox[channel.index()] = Some(msg);
    }
}

/// A robot's controller (ARCHITECTURE.md, "Controllers").
///
/// Deviation from the blueprint: `ctx` is `&mut` because it lends the robot's RNG.
pub trait Controller: Send {
    /// What this controller broadcasts.
    type Msg: Serialize + DeserializeOwned + Clone + Send + Sync + std::fmt::Debug + 'static;
    /// Names of the extra columns it adds to `trajectory.csv` (≤ [`MAX_COLUMNS`]).
    const COLUMNS: &'static [&'static str];

    fn step(
        &mut self,
        ctx: &mut StepCtx<'_>,
        obs: &Observation<'_, Self::Msg>,
        out: &mut Action<Self::Msg>,
    );

    /// The robot now belongs to `group` (a regroup fault, as in thesis Fig. 5.4). The default
    /// does nothing.
    fn regroup(&mut self, _group: GroupId) {}

    /// Communication rounds within a tick (thesis Sec. 3.3: the consensus estimators exchange
    /// messages between two control steps without the bodies moving). Before `step` of tick k,
    /// the engine calls `round` for r = 0 … K−1, K = the kind's rounds per tick (0 for every
    /// controller but the estimator). `obs.inbox` holds the messages broadcast in round r − 1
    /// of this tick (empty at r = 0); what the robot puts in `out.outbox` is routed, through
    /// the fault medium, to round r + 1 (the last round's messages are dropped). `out.accel`,
    /// `out.columns` and `out.virtual_point` are ignored. The tick's own inbox (the `step`
    /// broadcasts of tick k − 1) is kept aside and given to `step` as usual.
    fn round(
        &mut self,
        _ctx: &mut StepCtx<'_>,
        _round: u32,
        _obs: &Observation<'_, Self::Msg>,
        _out: &mut Action<Self::Msg>,
    ) {
    }
}

/// One robot's controller with its identity and RNG stream: what both the in-process `Sim` and
/// a robot process step, so that they build [`StepCtx`] the same way.
#[derive(Debug)]
pub struct RobotBrain<C> {
    pub controller: C,
    pub rng: ChaCha8Rng,
    pub robot: RobotId,
    pub group: GroupId,
}

impl<C: Controller> RobotBrain<C> {
    /// Move the robot to another group.
    pub fn regroup(&mut self, group: GroupId) {
        self.group = group;
        self.controller.regroup(group);
    }

    /// One communication round ([`Controller::round`]): clear `out`, call the controller.
    pub fn round(
        &mut self,
        dt: f64,
        round: u32,
        obs: &Observation<'_, C::Msg>,
        out: &mut Action<C::Msg>,
    ) {
        out.clear();
        let (controller, mut ctx) = self.split(dt, obs);
        controller.round(&mut ctx, round, obs, out);
    }

    /// The controller and the ctx of this observation, borrowed apart.
    fn split(&mut self, dt: f64, obs: &Observation<'_, C::Msg>) -> (&mut C, StepCtx<'_>) {
        let ctx = StepCtx {
            tick: obs.tick,
            time: obs.time,
            dt,
            robot: self.robot,
            group: self.group,
            rng: &mut self.rng,
        };
        (&mut self.controller, ctx)
    }

    /// One control step: clear `out`, build the ctx from the observation, call the controller.
    pub fn step(&mut self, dt: f64, obs: &Observation<'_, C::Msg>, out: &mut Action<C::Msg>) {
        out.clear();
        let (controller, mut ctx) = self.split(dt, obs);
        controller.step(&mut ctx, obs, out);
    }
}
