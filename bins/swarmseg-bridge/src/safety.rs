//! What stands between a controller and a motor (docs/bridge.md, "Guarantees"): a command
//! watchdog, a pose filter that drops stale and out-of-order reports, an arena boundary and a
//! latching e-stop. Pure logic on times given in seconds, so every rule is unit-tested.

/// Zero velocity when no fresh command came for longer than `timeout` seconds (ROS 2's
/// diff_drive_controller does the same with its `cmd_vel_timeout`, 0.5 s there; 0.25 s here).
#[derive(Clone, Copy, Debug)]
pub struct Watchdog {
    pub timeout: f64,
    last: Option<f64>,
    tripped: bool,
    pub trips: u64,
}

impl Watchdog {
    pub fn new(timeout: f64) -> Self {
        Self {
            timeout,
            last: None,
            tripped: false,
            trips: 0,
        }
    }
    /// A fresh command arrived at `now`.
    pub fn feed(&mut self, now: f64) {
        self.last = Some(now);
        self.tripped = false;
    }
    /// Is the robot allowed to move at `now`? The first `false` after a `true` counts a trip.
    pub fn ok(&mut self, now: f64) -> bool {
        let ok = self.last.is_some_and(|t| now - t <= self.timeout);
        if !ok && !self.tripped && self.last.is_some() {
            self.tripped = true;
            self.trips += 1;
        }
        ok
    }
    pub fn tripped(&self) -> bool {
        self.tripped
    }
}

/// Why a pose report was dropped.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PoseVerdict {
    Accept,
    /// Older than `max_age` by the bridge's clock (source timestamps of the attachment).
    Stale,
    /// Its sequence number or stamp does not move forward.
    OutOfOrder,
}

/// Drops reports that do not move forward in sequence and stamp, or that are too old.
#[derive(Clone, Copy, Debug, Default)]
pub struct PoseFilter {
    /// Seconds; 0 turns the age check off (robots whose clocks are not synchronised).
    pub max_age: f64,
    last_seq: Option<i64>,
    last_stamp: Option<i64>,
    pub stale: u64,
    pub out_of_order: u64,
}

impl PoseFilter {
    pub fn new(max_age: f64) -> Self {
        Self {
            max_age,
            ..Self::default()
        }
    }

    /// Forget the stream's position (a new publisher starts its own sequence); keep the counts.
    pub fn restart(&mut self) {
        self.last_seq = None;
        self.last_stamp = None;
    }

    /// `seq`, `sent_ns` from the sample's attachment (None: it had none), `stamp_ns` from the
    /// message header, `now_ns` by the bridge's wall clock.
    pub fn check(
        &mut self,
        seq: Option<i64>,
        sent_ns: Option<i64>,
        stamp_ns: i64,
        now_ns: i64,
    ) -> PoseVerdict {
        let backwards = seq.zip(self.last_seq).is_some_and(|(s, l)| s <= l)
            || self.last_stamp.is_some_and(|l| stamp_ns < l);
        if backwards {
            self.out_of_order += 1;
            return PoseVerdict::OutOfOrder;
        }
        if self.max_age > 0.0
            && let Some(t) = sent_ns
            && (now_ns - t) as f64 * 1e-9 > self.max_age
        {
            self.stale += 1;
            return PoseVerdict::Stale;
        }
        if seq.is_some() {
            self.last_seq = seq;
        }
        self.last_stamp = Some(stamp_ns);
        PoseVerdict::Accept
    }
}

/// An axis-aligned box the controlled point must stay in. Outside, only commands that bring the
/// point back in pass (its velocity points into the box); everything else becomes a stop.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Arena {
    pub min: [f64; 2],
    pub max: [f64; 2],
}

impl Arena {
    pub fn contains(&self, p: [f64; 2]) -> bool {
        (0..2).all(|k| p[k] >= self.min[k] && p[k] <= self.max[k])
    }

    /// May a robot whose controlled point is at `p` move it with velocity `v`?
    pub fn allows(&self, p: [f64; 2], v: [f64; 2]) -> bool {
        (0..2).all(|k| {
            let below = p[k] < self.min[k] && v[k] < 0.0;
            let above = p[k] > self.max[k] && v[k] > 0.0;
            !(below || above)
        })
    }
}

/// Latches to "stopped" on [`EStop::trip`] and stays there until [`EStop::arm`].
#[derive(Clone, Copy, Debug, Default)]
pub struct EStop {
    latched: bool,
    pub trips: u64,
}

impl EStop {
    pub fn trip(&mut self) {
        if !self.latched {
            self.trips += 1;
        }
        self.latched = true;
    }
    pub fn arm(&mut self) {
        self.latched = false;
    }
    pub fn latched(&self) -> bool {
        self.latched
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn watchdog_trips_after_its_timeout_and_counts_once() {
        let mut w = Watchdog::new(0.25);
        assert!(!w.ok(0.0), "no command yet: no motion");
        assert_eq!(w.trips, 0, "never fed: nothing to trip");
        w.feed(1.0);
        assert!(w.ok(1.2));
        assert!(w.ok(1.25));
        assert!(!w.ok(1.2501));
        assert!(!w.ok(2.0));
        assert_eq!(w.trips, 1);
        w.feed(2.1);
        assert!(w.ok(2.2));
        assert!(!w.ok(3.0));
        assert_eq!(w.trips, 2);
    }

    #[test]
    fn pose_filter_drops_old_and_reordered_reports() {
        let s = 1_000_000_000i64;
        let mut f = PoseFilter::new(0.5);
        assert_eq!(
            f.check(Some(1), Some(10 * s), 100, 10 * s),
            PoseVerdict::Accept
        );
        assert_eq!(
            f.check(Some(1), Some(10 * s), 101, 10 * s),
            PoseVerdict::OutOfOrder
        );
        assert_eq!(
            f.check(Some(2), Some(10 * s), 99, 10 * s),
            PoseVerdict::OutOfOrder
        );
        assert_eq!(
            f.check(Some(3), Some(10 * s), 102, 11 * s),
            PoseVerdict::Stale
        );
        assert_eq!(
            f.check(Some(4), Some(11 * s), 103, 11 * s),
            PoseVerdict::Accept
        );
        assert_eq!(f.check(None, None, 104, 99 * s), PoseVerdict::Accept);
        assert_eq!((f.stale, f.out_of_order), (1, 2));
        let mut off = PoseFilter::new(0.0);
        assert_eq!(off.check(Some(1), Some(0), 0, 99 * s), PoseVerdict::Accept);
    }

    #[test]
    fn arena_lets_a_robot_back_in_but_not_further_out() {
        let a = Arena {
            min: [-1.0, -1.0],
            max: [1.0, 1.0],
        };
        assert!(a.contains([0.0, 1.0]));
        assert!(!a.contains([1.1, 0.0]));
        assert!(a.allows([0.0, 0.0], [5.0, 5.0]));
        assert!(!a.allows([1.1, 0.0], [0.1, 0.0]));
        assert!(a.allows([1.1, 0.0], [-0.1, 0.3]));
        assert!(!a.allows([0.0, -1.2], [0.0, -0.01]));
    }

    #[test]
    fn estop_latches_until_armed() {
        let mut e = EStop::default();
        assert!(!e.latched());
        e.trip();
        e.trip();
        assert!(e.latched());
        assert_eq!(e.trips, 1);
        e.arm();
        assert!(!e.latched());
    }
}
