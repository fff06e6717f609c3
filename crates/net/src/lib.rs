//! # swarmseg-net
//!
//! The one place a Zenoh session of swarmseg is configured and the one key scheme
//! (docs/protocol.md, "Across hosts"). The hardware bridge (ROS 2 over rmw_zenoh) and the
//! multi-host gateway (`swarmseg-host`) both open their sessions here.
//!
//! Only zenoh's synchronous API is used (`Wait`): no async runtime of ours.

pub use zenoh;

use anyhow::anyhow;
use serde::{Deserialize, Serialize};
use zenoh::Wait;

/// How a process joins a Zenoh network: the mode and the endpoint lists of zenohd's
/// `--connect` / `--listen`, plus the link lease (how long a silent peer lives).
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Endpoints {
    /// "peer", "client" (through a router) or "router".
    pub mode: String,
    pub connect: Vec<String>,
    pub listen: Vec<String>,
    /// Milliseconds without traffic after which a link is declared dead (zenoh's
    /// `transport/link/tx/lease`; zenoh's default 10,000). A process that exits closes its
    /// sockets and is seen gone at once; the lease only bounds a partition.
    pub lease_ms: Option<u64>,
}

impl Endpoints {
    pub fn peer(connect: Vec<String>, listen: Vec<String>) -> Self {
        Self {
            mode: "peer".into(),
            connect,
            listen,
            lease_ms: None,
        }
    }
}

/// The zenoh config of `e`: its endpoints and mode; multicast scouting and gossip off (peers
/// meet only through the endpoints they are given, so two runs on one network do not
/// discover each other and a session opens without a scouting delay).
pub fn config(e: &Endpoints) -> anyhow::Result<zenoh::Config> {
    if !matches!(e.mode.as_str(), "peer" | "client" | "router") {
        return Err(anyhow!(
            "zenoh mode {:?}: must be \"peer\", \"client\" or \"router\"",
            e.mode
        ));
    }
    let mut c = zenoh::Config::default();
    let set = |c: &mut zenoh::Config, k: &str, v: String| {
        c.insert_json5(k, &v)
            .map_err(|err| anyhow!("zenoh config {k} = {v}: {err}"))
    };
    set(&mut c, "mode", serde_json::to_string(&e.mode)?)?;
    set(
        &mut c,
        "connect/endpoints",
        serde_json::to_string(&e.connect)?,
    )?;
    set(
        &mut c,
        "listen/endpoints",
        serde_json::to_string(&e.listen)?,
    )?;
    set(&mut c, "scouting/multicast/enabled", "false".into())?;
    set(&mut c, "scouting/gossip/enabled", "false".into())?;
    set(&mut c, "scouting/delay", "0".into())?;
    if let Some(ms) = e.lease_ms {
        set(&mut c, "transport/link/tx/lease", ms.to_string())?;
    }
    Ok(c)
}

/// How a run's batches treat a full send queue: lockstep blocks (a lost batch would stall the
/// tick and change the bits); real time drops (a late action is late either way, and a blocked
/// put would hold every other host's batch too).
pub fn congestion(lockstep: bool) -> zenoh::qos::CongestionControl {
    if lockstep {
        zenoh::qos::CongestionControl::Block
    } else {
        zenoh::qos::CongestionControl::Drop
    }
}

/// Open a session on `e`.
pub fn open(e: &Endpoints) -> anyhow::Result<zenoh::Session> {
    zenoh::open(config(e)?).wait().map_err(|err| {
        anyhow!(
            "opening a zenoh session (mode {}, connect {:?}, listen {:?}): {err}",
            e.mode,
            e.connect,
            e.listen
        )
    })
}

/// The key scheme of multi-host runs (docs/protocol.md, "Across hosts").
pub mod keys {
    /// Every host's liveliness token: `swarmseg/hosts/<name>/<protocol>/<cores>`.
    pub const HOSTS: &str = "swarmseg/hosts/**";

    pub fn host_token(name: &str, protocol: u32, cores: usize) -> String {
        format!("swarmseg/hosts/{name}/{protocol}/{cores}")
    }

    /// A host token's (name, protocol, cores), or None for a key of another shape.
    pub fn parse_host_token(key: &str) -> Option<(String, u32, usize)> {
        let rest = key.strip_prefix("swarmseg/hosts/")?;
        let mut it = rest.split('/');
        let (name, p, c) = (it.next()?, it.next()?, it.next()?);
        if it.next().is_some() {
            return None;
        }
        Some((name.to_string(), p.parse().ok()?, c.parse().ok()?))
    }

    /// The host's queryable that takes a run's robots (the hello of a run).
    pub fn spawn(host: &str) -> String {
        format!("swarmseg/host/{host}/spawn")
    }

    /// World → host: the batches of run `run` for host `host`.
    pub fn down(run: &str, host: &str) -> String {
        format!("swarmseg/run/{run}/host/{host}/down")
    }

    /// Host → world.
    pub fn up(run: &str, host: &str) -> String {
        format!("swarmseg/run/{run}/host/{host}/up")
    }

    /// The uplink's liveliness token while run `run` lives (a host stops its robots when it
    /// goes).
    pub fn uplink(run: &str) -> String {
        format!("swarmseg/run/{run}/uplink")
    }
}

pub use swarmseg_ipc::registry::check_host_name;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn host_tokens_round_trip_and_other_keys_are_not_hosts() {
        let k = keys::host_token("lab-2", 6, 16);
        assert_eq!(keys::parse_host_token(&k), Some(("lab-2".into(), 6, 16)));
        assert_eq!(keys::parse_host_token("swarmseg/hosts/a/6"), None);
        assert_eq!(keys::parse_host_token("swarmseg/hosts/a/x/2"), None);
        assert_eq!(keys::parse_host_token("swarmseg/host/a/spawn"), None);
    }

    #[test]
    fn bad_modes_and_host_names_are_refused_with_the_value() {
        let mut e = Endpoints::peer(vec![], vec![]);
        e.mode = "mesh".into();
        let err = config(&e).unwrap_err().to_string();
        assert!(err.contains("\"mesh\""), "{err}");
        assert!(check_host_name("a/b").unwrap_err().contains("a/b"));
        assert!(check_host_name("").is_err());
        assert!(check_host_name("node_7-b").is_ok());
    }

    #[test]
    fn the_lease_reaches_the_config() {
        let mut e = Endpoints::peer(vec!["tcp/10.0.0.1:7447".into()], vec![]);
        e.lease_ms = Some(3000);
        let c = config(&e).unwrap();
        assert_eq!(c.get_json("transport/link/tx/lease").unwrap(), "3000");
    }
}
