//! `swarmseg run --hosts`: which robot runs on which host, the uplink to start, and the
//! hosts' figures in `summary.json` (docs/multihost.md).

use crate::run::RunCmd;
use std::path::Path;
use swarmseg_runtime::supervisor::UplinkSpawn;
use swarmseg_world::{Scenario, WorldError};

/// `--hosts NAME[:N],…` against the scenario's `n` robots: (host, its robot ids), in order.
pub fn assign_hosts(hosts: &[String], n: usize) -> Result<Vec<(String, Vec<u32>)>, WorldError> {
    let mut named: Vec<(String, Option<usize>)> = Vec::new();
    for h in hosts {
        let (name, count) = match h.split_once(':') {
            None => (h.as_str(), None),
            Some((name, c)) => match c.parse::<usize>() {
                Ok(c) if c > 0 => (name, Some(c)),
                _ => {
                    return Err(WorldError::invalid(
                        "--hosts",
                        h,
                        "a count after ':' must be a whole number of robots > 0",
                    ));
                }
            },
        };
        if let Err(why) = swarmseg_ipc::registry::check_host_name(name) {
            return Err(WorldError::invalid("--hosts", h, why));
        }
        if named.iter().any(|(m, _)| m == name) {
            return Err(WorldError::invalid("--hosts", h, "names a host twice"));
        }
        named.push((name.to_string(), count));
    }
    let counted = named.iter().filter(|(_, c)| c.is_some()).count();
    if counted != 0 && counted != named.len() {
        return Err(WorldError::invalid(
            "--hosts",
            hosts.join(","),
            "give a count to every host or to none",
        ));
    }
    let mut out: Vec<(String, Vec<u32>)> =
        named.iter().map(|(n, _)| (n.clone(), Vec::new())).collect();
    if counted == 0 {
        if named.len() > n {
            return Err(WorldError::invalid(
                "--hosts",
                hosts.join(","),
                format!(
                    "names {} hosts for {n} robots: each host needs at least one",
                    named.len()
                ),
            ));
        }
        for r in 0..n {
            out[r % named.len()].1.push(r as u32);
        }
    } else {
        let total: usize = named.iter().filter_map(|(_, c)| *c).sum();
        if total > n {
            return Err(WorldError::invalid(
                "--hosts",
                hosts.join(","),
                format!("asks for {total} robots; the scenario has {n}"),
            ));
        }
        let mut next = 0u32;
        for (k, (_, c)) in named.iter().enumerate() {
            for _ in 0..c.unwrap_or(0) {
                out[k].1.push(next);
                next += 1;
            }
        }
    }
    Ok(out)
}

/// The uplink of a run with `--hosts` (None without), its flags checked against the scenario.
pub fn uplink_plan(a: &RunCmd, scenario: &Scenario) -> anyhow::Result<Option<UplinkSpawn>> {
    if a.hosts.is_empty() {
        return Ok(None);
    }
    if !(a.hosts_timeout.is_finite() && a.hosts_timeout > 0.0) {
        return Err(
            WorldError::invalid("--hosts-timeout", a.hosts_timeout, "must be > 0 s").into(),
        );
    }
    if a.zenoh_connect.is_empty() && a.zenoh_listen.is_empty() {
        return Err(WorldError::invalid(
            "--hosts",
            a.hosts.join(","),
            "needs --zenoh-connect (the hosts' --listen endpoints) or --zenoh-listen (for \
             hosts that --connect here): peers are not discovered by multicast",
        )
        .into());
    }
    if a.lease_ms == 0 {
        return Err(WorldError::invalid("--lease-ms", 0, "must be > 0 ms").into());
    }
    if !matches!(a.zenoh_mode.as_str(), "peer" | "client") {
        return Err(
            WorldError::invalid("--zenoh-mode", &a.zenoh_mode, "must be peer or client").into(),
        );
    }
    let plan = assign_hosts(&a.hosts, scenario.groups.len())?;
    let is_remote = |k: u32| plan.iter().any(|(_, ids)| ids.contains(&k));
    // what this machine would spawn cannot run on another: say so rather than ignore it
    if let Some(k) = a.malformed_from.filter(|&k| is_remote(k)) {
        return Err(WorldError::invalid(
            "--malformed-from",
            k,
            "must be a robot of this machine, not one of --hosts",
        )
        .into());
    }
    if a.robot_cmd.is_some() {
        let runs = |k: u32| a.robot_cmd_robots.as_ref().is_none_or(|r| r.contains(&k));
        if let Some(k) = (0..scenario.groups.len() as u32).find(|&k| runs(k) && is_remote(k)) {
            return Err(WorldError::invalid(
                "--robot-cmd",
                a.robot_cmd.as_deref().unwrap_or(""),
                format!(
                    "would run robot {k}, which --hosts puts on another machine (a host \
                     runs swarmseg-robot or its own --robot-bin; use --robot-cmd-robots)"
                ),
            )
            .into());
        }
    }
    if let Some(p) = &a.robot_bin
        && (0..scenario.groups.len() as u32).all(is_remote)
    {
        return Err(WorldError::invalid(
            "--robot-bin",
            p.display(),
            "applies to this machine's robots, and --hosts puts every robot elsewhere \
             (give it to the hosts: swarmseg host --robot-bin)",
        )
        .into());
    }
    let mut args = vec![
        "--mode".to_string(),
        a.mode.as_str().to_string(),
        "--rate".to_string(),
        a.rate.to_string(),
        "--hosts-timeout".to_string(),
        a.hosts_timeout.to_string(),
    ];
    let mut remote = Vec::new();
    for (name, ids) in &plan {
        let ids_s: Vec<String> = ids.iter().map(u32::to_string).collect();
        args.push("--assign".into());
        args.push(format!("{name}={}", ids_s.join(",")));
        remote.extend_from_slice(ids);
    }
    for e in &a.zenoh_connect {
        args.push(format!("--connect={e}"));
    }
    for e in &a.zenoh_listen {
        args.push(format!("--listen={e}"));
    }
    args.push(format!("--zenoh-mode={}", a.zenoh_mode));
    args.push(format!("--lease-ms={}", a.lease_ms));
    remote.sort_unstable();
    Ok(Some(UplinkSpawn {
        bin: crate::run::sibling_built("swarmseg-host", "swarmseg-host")?,
        args,
        remote,
    }))
}

/// A multi-host run: the uplink's `hosts.json` (which robot ran where, round trips) with each
/// host's late actions added from the world's `late_actions_per_robot`.
pub fn hosts_section(
    dir: &Path,
    rt: &serde_json::Map<String, serde_json::Value>,
) -> Option<serde_json::Value> {
    let text = std::fs::read_to_string(dir.join("hosts.json")).ok()?;
    let mut v: serde_json::Value = serde_json::from_str(&text).ok()?;
    let late: Vec<u64> = rt
        .get("late_actions_per_robot")?
        .as_array()?
        .iter()
        .map(|x| x.as_u64().unwrap_or(0))
        .collect();
    let hosts = v.get_mut("hosts")?.as_array_mut()?;
    for h in hosts.iter_mut() {
        let robots: Vec<usize> = h["robots"]
            .as_array()
            .map(|a| {
                a.iter()
                    .filter_map(|x| x.as_u64())
                    .map(|x| x as usize)
                    .collect()
            })
            .unwrap_or_default();
        let sum: u64 = robots.iter().filter_map(|&r| late.get(r)).sum();
        h["late_actions"] = sum.into();
    }
    Some(serde_json::Value::Array(hosts.clone()))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn s(v: &[&str]) -> Vec<String> {
        v.iter().map(|x| x.to_string()).collect()
    }

    #[test]
    fn hosts_get_robots_by_count_in_id_order_or_round_robin() {
        let by_count = assign_hosts(&s(&["a:2", "b:3"]), 7).unwrap();
        assert_eq!(
            by_count,
            [("a".into(), vec![0, 1]), ("b".into(), vec![2, 3, 4])]
        );
        let rr = assign_hosts(&s(&["a", "b"]), 5).unwrap();
        assert_eq!(rr, [("a".into(), vec![0, 2, 4]), ("b".into(), vec![1, 3])]);
    }

    #[test]
    fn bad_host_lists_name_the_value_and_the_constraint() {
        let err = |v: &[&str], n| assign_hosts(&s(v), n).unwrap_err().to_string();
        assert!(err(&["a:0"], 5).contains("a:0"));
        assert!(err(&["a:3", "b"], 5).contains("every host or to none"));
        assert!(err(&["a:4", "b:4"], 5).contains("asks for 8 robots"));
        assert!(err(&["a", "a"], 5).contains("twice"));
        assert!(err(&["a", "b", "c"], 2).contains("at least one"));
        assert!(err(&["a/b"], 2).contains("letters, digits"));
    }
}
