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

    pub const fn index(self) -> usize {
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
    /// This tick's broadcasts: at most one per channel.
    pub outbox: Outbox<M>,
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
            outbox: Outbox::default(),
            columns: [0.0; MAX_COLUMNS],
            virtual_point: None,
        }
    }
}

impl<M> Action<M> {
    pub fn clear(&mut self) {
        self.accel = Vec3::zeros();
        self.outbox.clear();
        self.columns = [0.0; MAX_COLUMNS];
        self.virtual_point = None;
    }

    /// Broadcast `msg` on `channel` this tick (replaces an earlier broadcast on it).
    #[inline]
    pub fn broadcast(&mut self, channel: Channel, msg: M) {
        self.outbox.broadcast(channel, msg);
    }

    /// Broadcast one `msg` on every channel of `channels` this tick (replaces earlier
    /// broadcasts on them). The same as [`Action::broadcast`] on each, but the body is stored,
    /// routed and copied once.
    #[inline]
    pub fn broadcast_on(&mut self, channels: &[Channel], msg: M) {
        self.outbox.broadcast_on(channels, msg);
    }
}

/// The channels of one body in an [`Outbox`], a bit per [`Channel::index`].
pub type ChannelMask = u8;

fn bit(c: Channel) -> ChannelMask {
    1 << c.index()
}

/// A robot's broadcasts of one tick: at most one body per channel, each distinct body stored
/// once with the channels it goes out on. The newest body lives inline (most controllers send
/// one body, on one channel or several); older ones, for a controller that sends different
/// bodies on different channels, move to a vector that keeps its capacity across ticks. One body
/// inline instead of one slot per channel keeps an [`Action`] small (for the radial
/// controller's 272-byte message, 432 bytes instead of 1,240): the engine steps and routes
/// thousands of them a tick, and the bytes are what cost at that size.
#[derive(Clone, Debug)]
pub struct Outbox<M> {
    /// The channels `first` goes out on (0: none, and `first` is `None`).
    first_on: ChannelMask,
    /// The newest body.
    first: Option<M>,
    /// Older bodies and their channels, every mask non-empty and disjoint from the others and
    /// from `first_on`.
    rest: Vec<(ChannelMask, M)>,
}

impl<M> Default for Outbox<M> {
    fn default() -> Self {
        Self {
            first_on: 0,
            first: None,
            rest: Vec::new(),
        }
    }
}

impl<M> Outbox<M> {
    /// Nothing broadcast (keeps the capacity of the further bodies' vector).
    #[inline]
    pub fn clear(&mut self) {
        self.first_on = 0;
        self.first = None;
        self.rest.clear();
    }

    #[inline]
    pub fn is_empty(&self) -> bool {
        self.first_on == 0 && self.rest.is_empty()
    }

    /// Broadcast `msg` on `channel` (replaces an earlier broadcast on it).
    #[inline]
    pub fn broadcast(&mut self, channel: Channel, msg: M) {
        self.put(bit(channel), msg);
    }

    /// Broadcast one `msg` on every channel of `channels` (replaces earlier broadcasts on them);
    /// nothing when `channels` is empty.
    #[inline]
    pub fn broadcast_on(&mut self, channels: &[Channel], msg: M) {
        let mask = channels.iter().fold(0, |m, &c| m | bit(c));
        if mask != 0 {
            self.put(mask, msg);
        }
    }

    #[inline]
    fn put(&mut self, mask: ChannelMask, msg: M) {
        if self.first_on & !mask != 0 || !self.rest.is_empty() {
            self.make_room(mask);
        }
        // one unconditional store, so that the caller's body is built in place
        self.first_on = mask;
        self.first = Some(msg);
    }

    /// Free the inline slot for a body on `mask`: the channels of `mask` off every body, and
    /// the first body, if it still goes out on other channels, moved to the further bodies.
    #[cold]
    #[inline(never)]
    fn make_room(&mut self, mask: ChannelMask) {
        self.withdraw(mask);
        if self.first_on != 0
            && let Some(b) = self.first.take()
        {
            self.rest.push((self.first_on, b));
        }
        self.first_on = 0;
    }

    /// Take the channels of `mask` off every body; a body left on no channel is dropped.
    #[inline]
    fn withdraw(&mut self, mask: ChannelMask) {
        if self.first_on & mask != 0 {
            self.first_on &= !mask;
            if self.first_on == 0 {
                self.first = None;
            }
        }
        if !self.rest.is_empty() {
            for (m, _) in &mut self.rest {
                *m &= !mask;
            }
            self.rest.retain(|(m, _)| *m != 0);
        }
    }

    /// The body broadcast on `channel`, if any.
    pub fn get(&self, channel: Channel) -> Option<&M> {
        self.bodies()
            .find(|(m, _)| m & bit(channel) != 0)
            .map(|(_, b)| b)
    }

    /// Each distinct body with its channels: the newest, then the older ones oldest first.
    pub fn bodies(&self) -> impl Iterator<Item = (ChannelMask, &M)> {
        self.first
            .as_ref()
            .map(|b| (self.first_on, b))
            .into_iter()
            .chain(self.rest.iter().map(|(m, b)| (*m, b)))
    }

    /// Empty the outbox into `arena`: each distinct body moved to its end, in the order of
    /// [`Outbox::bodies`], then `f(channels, its index in arena)` (the further bodies' vector
    /// keeps its capacity). What a medium does with a tick's broadcasts: the body moves once,
    /// straight into place (through a closure that takes the body it took one more copy).
    #[inline]
    pub fn drain_into(&mut self, arena: &mut Vec<M>, mut f: impl FnMut(ChannelMask, u32)) {
        let on = std::mem::take(&mut self.first_on);
        if let Some(b) = self.first.take() {
            let idx = arena.len() as u32;
            arena.push(b);
            f(on, idx);
        }
        for (m, b) in self.rest.drain(..) {
            let idx = arena.len() as u32;
            arena.push(b);
            f(m, idx);
        }
    }
}

impl<M: Clone> Outbox<M> {
    /// Take the body broadcast on `channel` off it (a clone when the body goes out on other
    /// channels too, which keep it).
    pub fn take(&mut self, channel: Channel) -> Option<M> {
        let b = self.get(channel).cloned();
        self.withdraw(bit(channel));
        b
    }

    /// This outbox made one body per channel (`None`: nothing on it), bodies equal to an
    /// earlier channel's stored once, reusing its storage.
    pub fn set_channels(&mut self, per_channel: [Option<M>; Channel::COUNT])
    where
        M: PartialEq,
    {
        self.clear();
        for (c, body) in per_channel.into_iter().enumerate() {
            let Some(body) = body else { continue };
            let m = 1 << c;
            if self.first_on != 0 && self.first.as_ref() == Some(&body) {
                self.first_on |= m;
            } else if let Some(e) = self.rest.iter_mut().find(|(_, b)| *b == body) {
                e.0 |= m;
            } else if self.first_on == 0 {
                self.first_on = m;
                self.first = Some(body);
            } else {
                self.rest.push((m, body));
            }
        }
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

#[cfg(test)]
mod tests {
    use super::*;

    fn on(o: &Outbox<u32>) -> Vec<(ChannelMask, u32)> {
        o.bodies().map(|(m, b)| (m, *b)).collect()
    }

    #[test]
    fn an_outbox_keeps_one_body_per_channel_and_each_body_once() {
        let mut o = Outbox::default();
        assert!(o.is_empty());
        o.broadcast_on(&[Channel::Range, Channel::Topology], 7);
        assert_eq!(on(&o), [(0b0011, 7)]);
        // a second body on a channel of the first takes that channel over
        o.broadcast(Channel::Topology, 8);
        assert_eq!(on(&o), [(0b0010, 8), (0b0001, 7)]);
        assert_eq!(o.get(Channel::Range), Some(&7));
        assert_eq!(o.get(Channel::Topology), Some(&8));
        assert_eq!(o.get(Channel::Group), None);
        // replacing a body's last channel drops it; the newest body is the inline one
        o.broadcast(Channel::Range, 9);
        assert_eq!(on(&o), [(0b0001, 9), (0b0010, 8)]);
        o.broadcast_on(&[Channel::Topology, Channel::Range, Channel::Global], 10);
        assert_eq!(on(&o), [(0b1011, 10)]);
        o.broadcast_on(&[], 11);
        assert_eq!(on(&o), [(0b1011, 10)]);
        // take: a clone while other channels keep the body
        assert_eq!(o.take(Channel::Topology), Some(10));
        assert_eq!(on(&o), [(0b1001, 10)]);
        assert_eq!(o.take(Channel::Topology), None);
        assert_eq!(o.take(Channel::Range), Some(10));
        assert_eq!(o.take(Channel::Global), Some(10));
        assert!(o.is_empty());
    }

    #[test]
    fn an_outbox_drains_in_broadcast_order_and_keeps_its_capacity() {
        let mut o = Outbox::default();
        o.broadcast(Channel::Range, 1u32);
        o.broadcast(Channel::Group, 2);
        o.broadcast(Channel::Global, 3);
        let cap = o.rest.capacity();
        let (mut arena, mut got) = (vec![0u32], Vec::new());
        o.drain_into(&mut arena, |m, idx| got.push((m, idx)));
        let got: Vec<_> = got
            .iter()
            .map(|&(m, idx)| (m, arena[idx as usize]))
            .collect();
        assert_eq!(got, [(0b1000, 3), (0b0001, 1), (0b0100, 2)]);
        assert_eq!(arena, [0, 3, 1, 2]);
        assert!(o.is_empty());
        assert_eq!(o.rest.capacity(), cap);
        assert!(cap >= 2);
    }

    #[test]
    fn per_channel_bodies_that_are_equal_are_stored_once() {
        let mut o = Outbox::default();
        o.set_channels([Some(5u32), Some(5), None, Some(6)]);
        assert_eq!(on(&o), [(0b0011, 5), (0b1000, 6)]);
        o.set_channels([None, Some(6), Some(5), Some(6)]);
        assert_eq!(on(&o), [(0b1010, 6), (0b0100, 5)]);
        o.set_channels([None; Channel::COUNT]);
        assert!(o.is_empty());
    }

    #[test]
    fn an_action_holds_one_body_inline_not_one_per_channel() {
        // the size the engine steps and routes for every robot each tick (432 bytes for the
        // radial controller's 272-byte message; 1,240 with a slot per channel)
        type Big = [u64; 34];
        let one = std::mem::size_of::<Option<Big>>();
        assert!(std::mem::size_of::<Action<Big>>() < 2 * one);
    }
}
