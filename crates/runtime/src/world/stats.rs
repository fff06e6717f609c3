//! The world's runtime figures, typed: serialized into `summary.json`'s `runtime` object
//! (beside the engine's own figures, which `Summary::from_engine` fills).

use super::bridges::Bridges;
use serde::Serialize;

/// What the world process adds to `summary.json` under `runtime`.
#[derive(Clone, Debug, Serialize)]
pub struct RuntimeStats {
    pub robot_processes: usize,
    /// From the world's services being up to every robot's hello.
    pub ready_seconds: f64,
    pub robot_timeout_seconds: f64,
    #[serde(flatten)]
    pub realtime: Option<RealtimeStats>,
    /// Robot-ticks that ended without the robot's action (its last one held).
    pub late_actions: u64,
    /// `late_actions` over robot-ticks run.
    pub late_fraction: f64,
    pub late_actions_per_robot: Vec<u64>,
    /// Samples the world refused (wrong run, bad header or length, undecodable, another
    /// process speaking for a robot), and how many for each reason that occurred.
    pub rejected_payloads: u64,
    pub rejected_by_reason: std::collections::BTreeMap<&'static str, u64>,
    #[serde(flatten)]
    pub bridges: Option<BridgeStats>,
    pub robot_pids: Vec<u32>,
    /// Live-view frames the world published, and those it dropped (no free sample).
    pub live_frames_published: u64,
    pub live_frames_dropped: u64,
    /// Hosts of a multi-host run that went away, and when (docs/multihost.md).
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub lost_hosts: Vec<LostHostStats>,
}

/// A robot host the uplink reported gone: its robots failed at `tick`.
#[derive(Clone, Debug, Serialize)]
pub struct LostHostStats {
    pub name: String,
    pub tick: u64,
    pub robots: Vec<u32>,
    pub reason: String,
}

/// How late actions arrived in real-time mode, in constant memory: bins 1 % wide on a log scale
/// from 1 µs to 10⁶ ms, and one bin for "on time" (≤ 1 µs). A quantile is read at its bin's
/// geometric centre, within 0.5 % of the exact order statistic. (The world used to keep every
/// lateness: 8 bytes per action, 7 MB a minute at 300 robots and 50 Hz, found by the soak of
/// issue 14.)
#[derive(Clone, Debug)]
pub struct LatenessHistogram {
    bins: Vec<u64>,
    count: u64,
}

impl LatenessHistogram {
    const LO_MS: f64 = 1e-3;
    const RATIO: f64 = 1.01;
    /// ⌈ln(10⁶ / 10⁻³) / ln 1.01⌉ bins above the first.
    const BINS: usize = 2084;

    pub fn new() -> Self {
        Self {
            bins: vec![0; Self::BINS + 1],
            count: 0,
        }
    }

    pub fn push(&mut self, ms: f64) {
        let k = if ms.is_nan() || ms <= Self::LO_MS {
            0
        } else {
            let k = 1.0 + ((ms / Self::LO_MS).ln() / Self::RATIO.ln()).floor();
            (k as usize).min(Self::BINS)
        };
        self.bins[k] += 1;
        self.count += 1;
    }

    /// The q-quantile (0 without samples), ranked as `metrics::percentile` ranks.
    pub fn quantile(&self, q: f64) -> f64 {
        if self.count == 0 {
            return 0.0;
        }
        let rank = ((self.count - 1) as f64 * q.clamp(0.0, 1.0)).round() as u64;
        let mut seen = 0;
        for (k, &c) in self.bins.iter().enumerate() {
            seen += c;
            if seen > rank {
                return if k == 0 {
                    0.0
                } else {
                    Self::LO_MS * Self::RATIO.powf(k as f64 - 0.5)
                };
            }
        }
        unreachable!("the ranks are below the count")
    }
}

impl Default for LatenessHistogram {
    fn default() -> Self {
        Self::new()
    }
}

/// Real-time mode only.
#[derive(Clone, Debug, Serialize)]
pub struct RealtimeStats {
    pub rate_hz: f64,
    /// How long after its tick's start an action arrived.
    pub lateness_ms_p50: f64,
    pub lateness_ms_p99: f64,
    /// How long after its tick's start the world had published every observation of the tick
    /// (its own serial part; a robot cannot answer before it has its observation).
    pub publish_ms_p50: f64,
    pub publish_ms_p99: f64,
    /// Ticks whose observations the world finished publishing only after the tick's deadline:
    /// every robot is late in such a tick, and not by its own doing.
    pub world_late_ticks: u64,
}

/// Only when a bridge took part (claimed, was lost, or stalled).
#[derive(Clone, Debug, Serialize)]
pub struct BridgeStats {
    /// Robots bridged at the end of the run; the `_per_robot` lists follow this order.
    pub bridged_robots: Vec<usize>,
    pub bridges: Vec<BridgeClaimStats>,
    pub bridge_reports_per_robot: Vec<u64>,
    pub bridge_stale_ticks_per_robot: Vec<u64>,
    pub bridge_out_of_order_reports: u64,
    pub bridge_stale_after_seconds: f64,
    pub bridge_late_ticks: u64,
    pub bridge_refused_claims: u64,
    pub bridges_lost: Vec<LostBridgeStats>,
    /// (robot, tick) of bridged robots that failed for want of reports.
    pub bridge_stalled_robots: Vec<(u32, u64)>,
    pub bridge_foreign_reports: u64,
}

#[derive(Clone, Debug, Serialize)]
pub struct BridgeClaimStats {
    pub name: String,
    pub pid: u32,
    pub robots: Vec<u32>,
}

#[derive(Clone, Debug, Serialize)]
pub struct LostBridgeStats {
    pub name: String,
    pub pid: u32,
    pub tick: u64,
}

impl BridgeStats {
    pub(crate) fn of(b: &Bridges) -> Option<Self> {
        if !b.ever() {
            return None;
        }
        let ids: Vec<usize> = (0..b.robots.len())
            .filter(|&i| b.get(i).is_some())
            .collect();
        let per = |f: &dyn Fn(&super::bridges::Bridged) -> u64| -> Vec<u64> {
            ids.iter().map(|&i| b.get(i).map_or(0, f)).collect()
        };
        Some(Self {
            bridges: b
                .claims
                .iter()
                .map(|c| BridgeClaimStats {
                    name: c.name.clone(),
                    pid: c.pid,
                    robots: c.robots.clone(),
                })
                .collect(),
            bridge_reports_per_robot: per(&|x| x.reports),
            bridge_stale_ticks_per_robot: per(&|x| x.stale_ticks),
            bridge_out_of_order_reports: per(&|x| x.out_of_order).iter().sum(),
            bridge_stale_after_seconds: b.stale_after,
            bridge_late_ticks: b.late_reports,
            bridge_refused_claims: b.refused_claims,
            bridges_lost: b
                .lost
                .iter()
                .map(|l| LostBridgeStats {
                    name: l.name.clone(),
                    pid: l.pid,
                    tick: l.tick,
                })
                .collect(),
            bridge_stalled_robots: b.stalled.clone(),
            bridge_foreign_reports: b.foreign_reports,
            bridged_robots: ids,
        })
    }
}

impl RuntimeStats {
    /// Add these figures to a `summary.json` `runtime` object.
    pub fn write_into(&self, map: &mut serde_json::Map<String, serde_json::Value>) {
        if let Ok(serde_json::Value::Object(m)) = serde_json::to_value(self) {
            map.extend(m);
        }
    }
}

#[cfg(test)]
mod lateness_tests {
    use super::LatenessHistogram;

    #[test]
    fn quantiles_of_the_histogram_are_within_half_a_percent_of_the_exact_ones() {
        let mut h = LatenessHistogram::new();
        let mut exact = Vec::new();
        // lateness from 0 to ~500 ms, skewed, plus exact zeros (on time)
        for i in 0..20_000u32 {
            let u = f64::from(i.wrapping_mul(2_654_435_761) % 10_007) / 10_007.0;
            let ms = if i % 5 == 0 { 0.0 } else { 500.0 * u * u * u };
            h.push(ms);
            exact.push(ms);
        }
        for q in [0.1, 0.5, 0.9, 0.99, 1.0] {
            let want = swarmseg_core::metrics::percentile(&mut exact, q);
            let got = h.quantile(q);
            if want <= 1e-3 {
                assert_eq!(got, 0.0, "q {q}");
            } else {
                assert!((got / want - 1.0).abs() < 0.005, "q {q}: {got} vs {want}");
            }
        }
        assert_eq!(LatenessHistogram::new().quantile(0.5), 0.0);
        let mut far = LatenessHistogram::new();
        far.push(1e12);
        assert!(
            far.quantile(0.5) > 9e5,
            "beyond the range lands in the last bin"
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn keys(s: &RuntimeStats) -> Vec<String> {
        let mut m = serde_json::Map::new();
        s.write_into(&mut m);
        m.keys().cloned().collect()
    }

    fn lockstep() -> RuntimeStats {
        RuntimeStats {
            robot_processes: 2,
            ready_seconds: 0.1,
            robot_timeout_seconds: 1.0,
            realtime: None,
            late_actions: 0,
            late_fraction: 0.0,
            late_actions_per_robot: vec![0, 0],
            rejected_payloads: 0,
            rejected_by_reason: Default::default(),
            bridges: None,
            robot_pids: vec![10, 11],
            live_frames_published: 0,
            live_frames_dropped: 0,
            lost_hosts: Vec::new(),
        }
    }

    // the keys summary.json had when they were written one string at a time
    #[test]
    fn the_summary_keys_are_those_of_the_string_keyed_map() {
        let mut want = vec![
            "late_actions",
            "late_actions_per_robot",
            "late_fraction",
            "live_frames_dropped",
            "live_frames_published",
            "ready_seconds",
            "rejected_by_reason",
            "rejected_payloads",
            "robot_pids",
            "robot_processes",
            "robot_timeout_seconds",
        ];
        assert_eq!(keys(&lockstep()), want);
        let mut s = lockstep();
        s.realtime = Some(RealtimeStats {
            rate_hz: 50.0,
            lateness_ms_p50: 1.0,
            lateness_ms_p99: 2.0,
            publish_ms_p50: 0.5,
            publish_ms_p99: 0.7,
            world_late_ticks: 0,
        });
        let mut b = Bridges::new(2, 0.25);
        b.claim(
            swarmseg_ipc::wire::BridgeClaim {
                protocol: swarmseg_ipc::wire::PROTOCOL_VERSION,
                pid: 7,
                name: "ros2".into(),
                robots: vec![1],
            },
            0,
        );
        s.bridges = BridgeStats::of(&b);
        want.extend([
            "rate_hz",
            "lateness_ms_p50",
            "lateness_ms_p99",
            "publish_ms_p50",
            "publish_ms_p99",
            "world_late_ticks",
            "bridged_robots",
            "bridges",
            "bridge_reports_per_robot",
            "bridge_stale_ticks_per_robot",
            "bridge_out_of_order_reports",
            "bridge_stale_after_seconds",
            "bridge_late_ticks",
            "bridge_refused_claims",
            "bridges_lost",
            "bridge_stalled_robots",
            "bridge_foreign_reports",
        ]);
        want.sort();
        assert_eq!(keys(&s), want);
        let mut m = serde_json::Map::new();
        s.write_into(&mut m);
        assert_eq!(m["bridged_robots"], serde_json::json!([1]));
        assert_eq!(
            m["bridges"],
            serde_json::json!([{"name": "ros2", "pid": 7, "robots": [1]}])
        );
    }

    #[test]
    fn a_run_without_bridges_has_no_bridge_keys() {
        assert!(BridgeStats::of(&Bridges::new(3, 0.25)).is_none());
    }
}
