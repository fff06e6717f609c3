//! The medium (ARCHITECTURE.md, tick step 3): who receives each broadcast, and when.
//!
//! A message broadcast at tick k is routed on the senders' tick-k positions and is in its
//! receivers' inboxes at tick k + 1 (a robot senses before it acts, so one tick is the smallest
//! possible latency). Channels: `Range` (‖q_i − q_j‖ ≤ R_com, eq. 4.35, found from the
//! candidate lists of [`crate::verlet`], which the [`Grid`] refreshes, or for at most
//! [`ALL_PAIRS_UP_TO`] robots from a test of every pair into a row of bits per robot),
//! `Topology` (the scenario's fixed graph), `Group` and `Global`.
//!
//! Each receiver's deliveries are ordered by channel, then sender id, then send tick. Message
//! bodies are moved (not copied) out of the senders' actions into one arena that every inbox
//! indexes, once per body whatever the number of channels it goes out on; the arena and the
//! delivery lists keep their capacity from tick to tick, so routing without faults allocates
//! nothing in the steady state.
//!
//! With a `[faults]` table ([`Faults`]) every directed link (sender, receiver, channel) may
//! lose (Bernoulli, Gilbert–Elliott, distance-dependent), delay (fixed, uniform, exponential:
//! reordering follows), duplicate, or overflow its bounded queue, and partitions cut links.
//! Every decision is a [`LinkDraw`] of (seed, tick, sender, receiver, channel), so the outcome
//! does not depend on who evaluates it or in which order.

use crate::faults::{Faults, draw};
use crate::grid::{ALL_PAIRS_UP_TO, Grid, NeighbourLists};
use std::collections::{BTreeMap, HashMap};
use swarmseg_control::{Action, Channel, Delivery, Inbox};
use swarmseg_core::graph::Graph;
use swarmseg_core::rng::LinkDraw;
use swarmseg_core::{RobotId, Vec3};

const NO_MSG: u32 = u32::MAX;

/// Message counts of one tick, or of a whole run.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize)]
pub struct Traffic {
    /// Broadcasts made.
    pub sent: u64,
    /// Copies placed in an inbox.
    pub delivered: u64,
    /// Range broadcasts that did not reach an alive robot because it was out of range.
    pub dropped_range: u64,
    pub dropped_loss: u64,
    pub dropped_partition: u64,
    pub dropped_overflow: u64,
    /// Copies held back by a delay of at least one extra tick.
    pub delayed: u64,
    /// Extra copies made by duplication.
    pub duplicated: u64,
}

impl std::ops::AddAssign for Traffic {
    fn add_assign(&mut self, o: Self) {
        self.sent += o.sent;
        self.delivered += o.delivered;
        self.dropped_range += o.dropped_range;
        self.dropped_loss += o.dropped_loss;
        self.dropped_partition += o.dropped_partition;
        self.dropped_overflow += o.dropped_overflow;
        self.delayed += o.delayed;
        self.duplicated += o.duplicated;
    }
}

/// A copy in flight, due at `due`.
#[derive(Debug, Clone)]
struct Pending<M> {
    receiver: u32,
    sender: u32,
    channel: Channel,
    sent_at: u64,
    msg: M,
}

fn link_key(s: u32, r: u32, c: Channel) -> u64 {
    (u64::from(s) << 34) | (u64::from(r) << 2) | c as u64
}

#[derive(Debug)]
pub struct Medium<M> {
    comm_radius: f64,
    three_d: bool,
    topology: Option<Graph>,
    groups: Vec<u16>,
    grid: Grid,
    /// Whether `grid` indexes the positions of the last routed tick (a small swarm's tick
    /// skips the rebuild: [`Medium::ensure_grid`] does it when someone asks).
    grid_fresh: bool,
    /// What the last routed tick left of its range lists: the lists themselves, the Verlet
    /// candidates they are filtered from, or neither ([`Medium::least_distance`]).
    range_left: RangeLeft,
    messages: Vec<M>,
    deliveries: Vec<Delivery>,
    offsets: Vec<u32>,
    slot: Vec<[u32; Channel::COUNT]>,
    heard: Vec<u32>,
    stamp: Vec<u64>,
    generation: u64,
    /// Range neighbour lists of the tick ([`NeighbourLists::all_pairs`] or `verlet`'s); after
    /// a tick whose inboxes came from the pair rows (`RangeLeft::Rows`), those of an earlier
    /// tick until [`Medium::least_distance`] makes them from the rows.
    lists: NeighbourLists,
    /// Candidate lists within R_com plus a skin, from which the range lists are filtered.
    verlet: crate::verlet::Verlet,
    faults: Faults,
    seed: u64,
    pending: BTreeMap<u64, Vec<Pending<M>>>,
    in_flight: HashMap<u64, u32>,
    link_bad: HashMap<u64, bool>,
    segment: Vec<(u8, u32, u64, u32)>,
    /// Pairs of [`Medium::least_distance`]'s grid search.
    pair_scratch: Vec<(u32, u32)>,
    /// Scratch of the parallel receiver loop, one per chunk of receivers.
    range_chunks: Vec<RangeChunk>,
    /// Whether the range queries run in parallel ([`crate::parallel`]).
    pub parallel: crate::parallel::Parallel,
    /// Traffic of the last routed tick.
    pub last: Traffic,
    /// Traffic since the start.
    pub total: Traffic,
}

impl<M: Clone> Medium<M> {
    pub fn new(
        n: usize,
        comm_radius: f64,
        three_d: bool,
        topology: Option<Graph>,
        groups: Vec<u16>,
        faults: Faults,
        seed: u64,
    ) -> Self {
        Self {
            comm_radius,
            three_d,
            topology,
            groups,
            grid: Grid::default(),
            grid_fresh: false,
            range_left: RangeLeft::Neither,
            messages: Vec::new(),
            deliveries: Vec::new(),
            offsets: vec![0; n + 1],
            slot: vec![[NO_MSG; Channel::COUNT]; n],
            heard: vec![0; n],
            stamp: vec![0; n],
            generation: 0,
            lists: NeighbourLists::default(),
            verlet: crate::verlet::Verlet::default(),
            faults,
            seed,
            pending: BTreeMap::new(),
            in_flight: HashMap::new(),
            link_bad: HashMap::new(),
            segment: Vec::new(),
            pair_scratch: Vec::new(),
            range_chunks: Vec::new(),
            parallel: crate::parallel::Parallel::Off,
            last: Traffic::default(),
            total: Traffic::default(),
        }
    }

    /// The inbox of robot `i` for the current tick.
    pub fn inbox(&self, i: usize) -> Inbox<'_, M> {
        let (s, e) = (self.offsets[i] as usize, self.offsets[i + 1] as usize);
        Inbox {
            deliveries: &self.deliveries[s..e],
            messages: &self.messages,
        }
    }

    /// Number of distinct robots each robot received from in its current inbox.
    pub fn heard(&self) -> &[u32] {
        &self.heard
    }

    /// The spatial index of the last routed tick; call [`Medium::ensure_grid`] after
    /// [`Medium::route`] first (a small swarm's route does not build it).
    pub fn grid(&self) -> &Grid {
        debug_assert!(self.grid_fresh, "Medium::grid before ensure_grid");
        &self.grid
    }

    /// Build the spatial index on the last routed tick's `positions` and `alive` (the same
    /// slices [`Medium::route`] was given), unless the route already did.
    pub fn ensure_grid(&mut self, positions: &[Vec3], alive: &[bool]) {
        if !self.grid_fresh {
            self.grid
                .rebuild(positions, alive, self.comm_radius, self.three_d);
            self.grid_fresh = true;
        }
    }

    /// The least distance between two alive robots within R_com of each other on the last
    /// routed tick's `positions` and `alive` (the slices [`Medium::route`] was given), or
    /// infinity when no two are: from that tick's range lists (or the candidates they were
    /// filtered from) when it made them, else from the grid. The same value every way: the
    /// same pairs, and ‖p_j − p_i‖ = ‖p_i − p_j‖ bit for bit.
    pub fn least_distance(&mut self, positions: &[Vec3], alive: &[bool]) -> f64 {
        let r = self.comm_radius;
        let least = |lists: &NeighbourLists, keep: &dyn Fn(usize, u32) -> bool| {
            let mut best = f64::INFINITY;
            for i in 0..positions.len() {
                for &j in lists.of(i) {
                    if j as usize > i && keep(i, j) {
                        best = best.min((positions[j as usize] - positions[i]).norm());
                    }
                }
            }
            best
        };
        match self.range_left {
            RangeLeft::Lists => least(&self.lists, &|_, _| true),
            RangeLeft::Rows => {
                self.lists.lists_from_rows();
                self.range_left = RangeLeft::Lists;
                least(&self.lists, &|_, _| true)
            }
            RangeLeft::Candidates => least(
                self.verlet.candidates(),
                &crate::verlet::within(positions, r),
            ),
            RangeLeft::Neither => {
                self.ensure_grid(positions, alive);
                self.grid
                    .least_pair_distance(positions, r, &mut self.pair_scratch)
            }
        }
    }

    pub fn set_group(&mut self, i: usize, g: u16) {
        self.groups[i] = g;
    }

    /// Route the tick-`tick` broadcasts in `actions` (taking them out of the outboxes) on the
    /// tick-k `positions`; they become the inboxes of tick k + 1. Robots with `alive[i] = false`
    /// neither send nor receive.
    ///
    /// A numeric kernel kept whole (~130 lines): it is the engine's hot loop, and a split into
    /// `#[inline]` helpers over a borrowed context (commit ce5bb9b) measured 25–30 % slower per tick (radial
    /// Scenario 2, N = 100 and 1,000, `cargo bench --bench engine_step`, A/B/A in one session:
    /// 36.4 → 27.4 → 34.1 µs at N = 100).
    pub fn route(
        &mut self,
        tick: u64,
        positions: &[Vec3],
        alive: &[bool],
        actions: &mut [Action<M>],
    ) {
        let n = positions.len();
        self.messages.clear();
        self.deliveries.clear();
        let mut t = Traffic::default();
        let mut used = [false; Channel::COUNT];
        let mut range_senders = 0u64;
        for i in 0..n {
            let slots = &mut self.slot[i];
            *slots = [NO_MSG; Channel::COUNT];
            let outbox = &mut actions[i].outbox;
            // most robots of a tick that broadcasts little send nothing: one test each
            if outbox.is_empty() {
                continue;
            }
            if !alive[i] {
                outbox.clear();
                continue;
            }
            // one copy in the arena for every channel the body goes out on
            outbox.drain_into(&mut self.messages, |on, idx| {
                for c in 0..Channel::COUNT {
                    if on & (1 << c) != 0 {
                        slots[c] = idx;
                        t.sent += 1;
                        used[c] = true;
                    }
                }
                if on & (1 << Channel::Range.index()) != 0 {
                    range_senders += 1;
                }
            });
        }
        let faulty = self.faults.any_link_fault();
        // only range broadcasts, delivered as they are: nothing else can reach an inbox
        let range_only =
            !faulty && (0..Channel::COUNT).all(|c| used[c] == (c == Channel::Range.index()));
        let mut due = if faulty {
            self.pending.remove(&(tick + 1)).unwrap_or_default()
        } else {
            Vec::new()
        };
        due.sort_by_key(|p| p.receiver);
        let mut due_at = 0;
        // the range queries of every receiver, ahead of the loop and spread over threads (the
        // lists are what the loop below would compute, in the same order)
        let ahead = used[Channel::Range.index()] && self.parallel.applies(n);
        let mut lists = std::mem::take(&mut self.lists);
        self.grid_fresh = false;
        // a range-only tick whose lists would be the candidates filtered by distance takes
        // the candidates as they are, and the inboxes test the distance (one pass, no lists)
        let mut from_candidates = false;
        // a range-only tick of a small swarm fills the inboxes from the pair rows, and makes
        // the lists only if asked for them ([`Medium::least_distance`])
        let from_rows = range_only && n <= ALL_PAIRS_UP_TO;
        if used[Channel::Range.index()] {
            // every receiver's list at once (the same lists every way): a small swarm tests
            // each pair once without a grid, a larger one filters candidate lists that the
            // grid's half-stencil search refreshes now and then (on the threads in a parallel
            // tick)
            let (r, three_d) = (self.comm_radius, self.three_d);
            if from_rows {
                lists.all_pair_rows(positions, alive, r);
            } else if n <= ALL_PAIRS_UP_TO {
                lists.all_pairs(positions, alive, r);
            } else if range_only {
                from_candidates = self
                    .verlet
                    .lists_or_candidates(positions, alive, r, three_d, ahead, &mut lists);
            } else {
                self.verlet
                    .lists(positions, alive, r, three_d, ahead, &mut lists);
            }
        }
        self.range_left = if !used[Channel::Range.index()] {
            RangeLeft::Neither
        } else if from_rows {
            RangeLeft::Rows
        } else if from_candidates {
            RangeLeft::Candidates
        } else {
            RangeLeft::Lists
        };
        self.offsets[0] = 0;
        if range_only {
            // a receiver's inbox is its list filtered by who sent (and, from the candidates,
            // by distance), on the threads in chunks of receivers in a parallel tick
            self.generation += n as u64;
            let parallel = ahead && n > ALL_PAIRS_UP_TO;
            let inboxes = RangeInboxes {
                deliveries: &mut self.deliveries,
                heard: &mut self.heard,
                offsets: &mut self.offsets,
                chunks: &mut self.range_chunks,
            };
            let slot = &self.slot;
            if from_rows {
                inboxes.fill_rows(slot, alive, range_senders, lists.rows(), &mut t);
            } else if from_candidates {
                // receiver i's position and R² read once, not per candidate (through
                // `keep(i, j)` they were read again after every delivery pushed)
                let r2 = self.comm_radius * self.comm_radius;
                let keep = |i: usize| {
                    let p = positions[i];
                    move |j: u32| crate::verlet::in_range(p, positions[j as usize], r2)
                };
                let cand = self.verlet.candidates();
                inboxes.fill(slot, alive, range_senders, cand, keep, parallel, &mut t);
            } else {
                let keep = |_: usize| |_: u32| true;
                inboxes.fill(slot, alive, range_senders, &lists, keep, parallel, &mut t);
            }
        } else {
            for i in 0..n {
                self.generation += 1;
                let mut heard = 0;
                self.segment.clear();
                if alive[i] {
                    for ch in Channel::ALL {
                        let c = ch.index();
                        if !used[c] {
                            continue; // nobody broadcast on this channel this tick
                        }
                        match ch {
                            Channel::Range => {
                                let list: &[u32] = lists.of(i);
                                let mut reached = 0;
                                if faulty {
                                    for &j in list {
                                        if self.slot[j as usize][c] != NO_MSG {
                                            reached += 1;
                                            self.offer(
                                                tick, i, j as usize, ch, positions, faulty, &mut t,
                                            );
                                        }
                                    }
                                } else {
                                    // no link faults: straight into the inbox (Range is the first
                                    // channel, so the later channels' segment follows it, as the
                                    // sorted-segment path would order them; nothing is due)
                                    for &j in list {
                                        let idx = self.slot[j as usize][c];
                                        if idx != NO_MSG {
                                            reached += 1;
                                            self.deliveries.push(Delivery {
                                                from: RobotId(j),
                                                channel: ch,
                                                index: idx,
                                            });
                                            if self.stamp[j as usize] != self.generation {
                                                self.stamp[j as usize] = self.generation;
                                                heard += 1;
                                            }
                                        }
                                    }
                                }
                                let own = u64::from(self.slot[i][c] != NO_MSG);
                                t.dropped_range += range_senders - own - reached;
                            }
                            Channel::Topology => {
                                if let Some(g) = self.topology.take() {
                                    for &j in g.neighbors(i) {
                                        if alive[j as usize] && self.slot[j as usize][c] != NO_MSG {
                                            self.offer(
                                                tick, i, j as usize, ch, positions, faulty, &mut t,
                                            );
                                        }
                                    }
                                    self.topology = Some(g);
                                }
                            }
                            Channel::Group | Channel::Global => {
                                for j in 0..n {
                                    let same =
                                        ch == Channel::Global || self.groups[j] == self.groups[i];
                                    if j != i && alive[j] && same && self.slot[j][c] != NO_MSG {
                                        self.offer(tick, i, j, ch, positions, faulty, &mut t);
                                    }
                                }
                            }
                        }
                    }
                }
                // copies delayed from earlier ticks that are due now
                while due_at < due.len() && (due[due_at].receiver as usize) < i {
                    due_at += 1; // receiver died meanwhile: the copy is lost
                }
                while due_at < due.len() && due[due_at].receiver as usize == i {
                    let p = &due[due_at];
                    let key = link_key(p.sender, p.receiver, p.channel);
                    if let Some(c) = self.in_flight.get_mut(&key) {
                        *c = c.saturating_sub(1);
                    }
                    if alive[i] {
                        self.segment.push((
                            p.channel as u8,
                            p.sender,
                            p.sent_at,
                            self.messages.len() as u32,
                        ));
                        self.messages.push(p.msg.clone());
                    }
                    due_at += 1;
                }
                if faulty {
                    self.segment.sort_unstable();
                }
                for k in 0..self.segment.len() {
                    let (c, j, _, idx) = self.segment[k];
                    let ch = Channel::from_index(c).expect("valid channel");
                    self.deliveries.push(Delivery {
                        from: RobotId(j),
                        channel: ch,
                        index: idx,
                    });
                    if self.stamp[j as usize] != self.generation {
                        self.stamp[j as usize] = self.generation;
                        heard += 1;
                    }
                }
                self.heard[i] = heard;
                self.offsets[i + 1] = self.deliveries.len() as u32;
            }
        }
        self.lists = lists;
        t.delivered = self.deliveries.len() as u64;
        self.last = t;
        self.total += t;
    }

    /// Offer j's broadcast on `ch` to i: deliver it now, hold it for later, or drop it.
    #[inline]
    fn offer(
        &mut self,
        tick: u64,
        i: usize,
        j: usize,
        ch: Channel,
        positions: &[Vec3],
        faulty: bool,
        t: &mut Traffic,
    ) {
        let idx = self.slot[j][ch.index()];
        if !faulty || !self.faults.channels[ch.index()] {
            self.segment.push((ch as u8, j as u32, tick, idx));
            return;
        }
        let f = &self.faults;
        if f.partitioned(tick, j, i, &positions[j], &positions[i]) {
            t.dropped_partition += 1;
            return;
        }
        let d = LinkDraw::new(self.seed, tick, j as u32, i as u32, ch as u8);
        let key = link_key(j as u32, i as u32, ch);
        let bad = if matches!(f.loss, Some(crate::faults::Loss::GilbertElliott { .. })) {
            let s = self.link_bad.entry(key).or_insert(false);
            *s = f.next_state(*s, d.uniform(draw::STATE));
            *s
        } else {
            false
        };
        let dist = (positions[j] - positions[i]).norm();
        if d.uniform(draw::LOSS) < f.loss_probability(dist, self.comm_radius, bad) {
            t.dropped_loss += 1;
            return;
        }
        let copies: &[(u64, bool)] =
            if f.duplicate > 0.0 && d.uniform(draw::DUPLICATE) < f.duplicate {
                &[(draw::DELAY, false), (draw::DUP_DELAY, true)]
            } else {
                &[(draw::DELAY, false)]
            };
        for &(k, dup) in copies {
            let delay = f.delay_ticks(d.uniform(k));
            if let Some(q) = f.queue {
                let inflight = self.in_flight.get(&key).copied().unwrap_or(0);
                if delay > 0 && inflight >= q {
                    t.dropped_overflow += 1;
                    continue;
                }
            }
            if dup {
                t.duplicated += 1;
            }
            if delay == 0 {
                self.segment.push((ch as u8, j as u32, tick, idx));
            } else {
                t.delayed += 1;
                *self.in_flight.entry(key).or_insert(0) += 1;
                let p = Pending {
                    receiver: i as u32,
                    sender: j as u32,
                    channel: ch,
                    sent_at: tick,
                    msg: self.messages[idx as usize].clone(),
                };
                self.pending
                    .entry(tick + 1 + u64::from(delay))
                    .or_default()
                    .push(p);
            }
        }
    }
}

/// What a routed tick left of its range lists ([`Medium::least_distance`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum RangeLeft {
    /// The lists within R_com, in `Medium::lists`.
    Lists,
    /// Their rows only ([`NeighbourLists::all_pair_rows`]): the lists are made from them
    /// when asked for.
    Rows,
    /// The Verlet candidates, a superset to filter by distance.
    Candidates,
    /// No range lists (nobody broadcast on `Range`).
    Neither,
}

/// One chunk's part of the parallel receiver loop ([`Medium::route`]).
#[derive(Debug, Default)]
struct RangeChunk {
    deliveries: Vec<Delivery>,
    counts: Vec<u32>,
    dropped: u64,
}

/// The inboxes of a range-only, fault-free tick, being filled ([`RangeInboxes::fill`]).
struct RangeInboxes<'a> {
    deliveries: &'a mut Vec<Delivery>,
    heard: &'a mut [u32],
    offsets: &'a mut [u32],
    chunks: &'a mut Vec<RangeChunk>,
}

impl RangeInboxes<'_> {
    /// [`RangeInboxes::fill`] from the pair rows of a swarm of at most [`ALL_PAIRS_UP_TO`]
    /// robots (bit j of `rows[i]` for j in i's list): each row masked by who sent on `Range`
    /// and read from its lowest bit, so the same deliveries in the same order, without the
    /// lists between (and without a test per neighbour).
    fn fill_rows(
        self,
        slot: &[[u32; Channel::COUNT]],
        alive: &[bool],
        range_senders: u64,
        rows: &[u64],
        t: &mut Traffic,
    ) {
        const C: usize = Channel::Range.index();
        let mut sent = 0u64;
        for (j, s) in slot.iter().enumerate() {
            sent |= u64::from(s[C] != NO_MSG) << j;
        }
        self.serially(rows.len(), t, |i, out| {
            if !alive[i] {
                return (0, 0);
            }
            let mut heard = rows[i] & sent;
            let reached = heard.count_ones();
            while heard != 0 {
                let j = heard.trailing_zeros();
                heard &= heard - 1;
                out.push(Delivery {
                    from: RobotId(j),
                    channel: Channel::Range,
                    index: slot[j as usize][C],
                });
            }
            let own = u64::from(slot[i][C] != NO_MSG);
            (reached, range_senders - own - u64::from(reached))
        });
    }

    /// Receivers 0..n in order, each one's deliveries appended by `receive(i, deliveries)`,
    /// which says how many robots it heard and how many range senders it missed.
    #[inline]
    fn serially(
        self,
        n: usize,
        t: &mut Traffic,
        mut receive: impl FnMut(usize, &mut Vec<Delivery>) -> (u32, u64),
    ) {
        for i in 0..n {
            let (heard, dropped) = receive(i, self.deliveries);
            self.heard[i] = heard;
            self.offsets[i + 1] = self.deliveries.len() as u32;
            t.dropped_range += dropped;
        }
    }

    /// Receiver i's inbox: the senders j of its list (ascending) with `keep(i)(j)` that
    /// broadcast on `Range` (`slot`), each a distinct robot heard (no stamps), and the
    /// range senders it missed counted as dropped. `parallel`: chunks of consecutive
    /// receivers on rayon's threads, each into a buffer of its own, joined in receiver order
    /// (the same inboxes).
    #[allow(clippy::too_many_arguments)]
    fn fill<F: Fn(u32) -> bool>(
        self,
        slot: &[[u32; Channel::COUNT]],
        alive: &[bool],
        range_senders: u64,
        lists: &NeighbourLists,
        keep: impl Fn(usize) -> F + Sync,
        parallel: bool,
        t: &mut Traffic,
    ) {
        let n = alive.len();
        const C: usize = Channel::Range.index();
        // one receiver's deliveries into `out`: (heard, dropped)
        let receive = |i: usize, out: &mut Vec<Delivery>| -> (u32, u64) {
            if !alive[i] {
                return (0, 0);
            }
            let mut reached = 0u32;
            let keep = keep(i);
            for &j in lists.of(i) {
                let idx = slot[j as usize][C];
                if idx != NO_MSG && keep(j) {
                    reached += 1;
                    out.push(Delivery {
                        from: RobotId(j),
                        channel: Channel::Range,
                        index: idx,
                    });
                }
            }
            let own = u64::from(slot[i][C] != NO_MSG);
            (reached, range_senders - own - u64::from(reached))
        };
        if !parallel {
            self.serially(n, t, receive);
            return;
        }
        use rayon::prelude::*;
        let chunk = n.div_ceil(4 * rayon::current_num_threads()).max(256);
        self.chunks
            .resize_with(n.div_ceil(chunk), RangeChunk::default);
        self.chunks.par_iter_mut().enumerate().for_each(|(k, buf)| {
            buf.deliveries.clear();
            buf.counts.clear();
            buf.dropped = 0;
            for i in k * chunk..((k + 1) * chunk).min(n) {
                let (heard, dropped) = receive(i, &mut buf.deliveries);
                buf.counts.push(heard);
                buf.dropped += dropped;
            }
        });
        for (k, buf) in self.chunks.iter().enumerate() {
            self.deliveries.extend_from_slice(&buf.deliveries);
            for (o, &count) in buf.counts.iter().enumerate() {
                let i = k * chunk + o;
                self.heard[i] = count;
                self.offsets[i + 1] = self.offsets[i] + count;
            }
            t.dropped_range += buf.dropped;
        }
    }
}
