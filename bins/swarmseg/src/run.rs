//! `swarmseg run`: the launcher. Spawns the world process and one process per robot, shows a
//! progress bar, forwards Ctrl-C to the world, reaps every child, and removes the run's shared
//! memory. It only ever signals processes it started, by pid.

use crate::common::{self, RunArgs};
use anyhow::Context;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use swarmseg_ipc::registry::RunInfo;
use swarmseg_runtime::cli::{self, Interrupt, Mode};
use swarmseg_runtime::console;
use swarmseg_runtime::supervisor::{BridgeSpawn, Launch, RobotCmd, Supervised, Supervisor};
use swarmseg_world::engine::BodyFate;
use swarmseg_world::{Scenario, WorldError};

#[derive(clap::Args, Debug)]
pub struct RunCmd {
    #[command(flatten)]
    pub common: RunArgs,
    /// lockstep: every tick waits for all robots (bit-identical to `sim`); realtime: the world
    /// ticks at --rate on the wall clock and late actions hold (zero-order hold).
    #[arg(long, value_enum, default_value_t = Mode::Lockstep)]
    pub mode: Mode,
    /// Ticks per second in real-time mode.
    #[arg(long, default_value_t = 50.0)]
    pub rate: f64,
    /// Seconds the world waits for a robot's action before it checks whether the robot died.
    #[arg(long, default_value_t = 1.0)]
    pub robot_timeout: f64,
    /// What happens to the body of a robot whose process died.
    #[arg(long, value_parser = cli::fate_parser(), default_value = "stop")]
    pub failed_body: BodyFate,
    /// Robot binary to spawn instead of swarmseg-robot (your own controller, built on the
    /// swarmseg-ipc robot API); it is called with --run ID --robot K.
    #[arg(long, conflicts_with = "robot_cmd")]
    pub robot_bin: Option<PathBuf>,
    /// Robot program with its first arguments, split on whitespace (no shell quoting), e.g.
    /// "python my_robot.py" for a controller written in Python (docs/python.md); it is called
    /// with --run ID --robot K appended.
    #[arg(long)]
    pub robot_cmd: Option<String>,
    /// The robots --robot-cmd runs (default: all); the others run swarmseg-robot (a mixed
    /// swarm).
    #[arg(long, value_delimiter = ',', requires = "robot_cmd")]
    pub robot_cmd_robots: Option<Vec<u32>>,
    /// Choose the run id (letters, digits, '-' and '_'; default: a fresh random one), e.g. to
    /// attach `swarmseg-bridge --run ID` from another terminal.
    #[arg(long)]
    pub run_id: Option<String>,
    /// Start `swarmseg-bridge --run ID --config FILE` with the run (reaped with it); it claims
    /// the scenario's [bridge] robots, or those of --bridge-robots.
    #[arg(long)]
    pub bridge: Option<PathBuf>,
    /// Robot ids the --bridge process claims (default: the scenario's [bridge] robots).
    #[arg(long, value_delimiter = ',')]
    pub bridge_robots: Option<Vec<u32>>,
    /// Test hook: robot K publishes malformed payloads before it starts.
    #[arg(long, hide = true)]
    pub malformed_from: Option<u32>,
    /// Run robots on other machines: NAME[:N],NAME[:N],… of `swarmseg host --name NAME`
    /// daemons (docs/multihost.md). With counts, robots go to the hosts in id order (those
    /// left over stay on this machine); without, round-robin over every robot.
    #[arg(long, value_delimiter = ',')]
    pub hosts: Vec<String>,
    /// Zenoh endpoints to connect to (the hosts' --listen, or a router), e.g.
    /// tcp/10.0.0.2:7447.
    #[arg(long, value_delimiter = ',', requires = "hosts")]
    pub zenoh_connect: Vec<String>,
    /// Zenoh endpoints this machine listens on (for hosts that --connect here).
    #[arg(long, value_delimiter = ',', requires = "hosts")]
    pub zenoh_listen: Vec<String>,
    /// Seconds to wait for every host of --hosts to announce itself.
    #[arg(long, default_value_t = 15.0, requires = "hosts")]
    pub hosts_timeout: f64,
    /// peer (default) or client (through a zenohd router at --zenoh-connect).
    #[arg(long, default_value = "peer", requires = "hosts")]
    pub zenoh_mode: String,
    /// Milliseconds of silence after which a host's link is declared gone (its robots fail).
    #[arg(long, default_value_t = 5000, requires = "hosts")]
    pub lease_ms: u64,
}

fn sibling(name: &str) -> anyhow::Result<PathBuf> {
    let exe = std::env::current_exe().context("locating the swarmseg binary")?;
    let p = exe
        .parent()
        .map(|d| d.join(name))
        .context("the swarmseg binary has no directory")?;
    anyhow::ensure!(
        p.exists(),
        "{} not found next to {} (build the whole package: cargo build -p swarmseg)",
        p.display(),
        exe.display()
    );
    Ok(p)
}

/// A binary of another package of this workspace, next to this one.
pub(crate) fn sibling_built(name: &str, package: &str) -> anyhow::Result<PathBuf> {
    sibling(name).map_err(|e| {
        anyhow::anyhow!("{e:#}; it is in package {package}: cargo build --release -p {package}")
    })
}

fn new_run_id() -> String {
    let nanos = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_nanos())
        .unwrap_or(0);
    let h = swarmseg_core::rng::hash_words(&[
        u64::from(std::process::id()),
        nanos as u64,
        (nanos >> 64) as u64,
    ]);
    format!("{:010x}", h & 0xff_ffff_ffff)
}

/// Raise the soft RLIMIT_NOFILE to the hard limit: the world holds ~5 descriptors per robot.
fn raise_fd_limit() {
    // SAFETY: getrlimit/setrlimit with a valid pointer to a local struct.
    unsafe {
        let mut r = libc::rlimit {
            rlim_cur: 0,
            rlim_max: 0,
        };
        if libc::getrlimit(libc::RLIMIT_NOFILE, &mut r) == 0 && r.rlim_cur < r.rlim_max {
            r.rlim_cur = r.rlim_max;
            libc::setrlimit(libc::RLIMIT_NOFILE, &r);
        }
    }
}

pub fn run(a: RunCmd) -> anyhow::Result<ExitCode> {
    let scenario = common::load_scenario(&a.common)?;
    check_flags(&a)?;
    let launch = launch_plan(&a, &scenario)?;
    let dir = common::run_dir(&a.common, &scenario)?;
    let run_id = claim_run_id(a.run_id.as_deref())?;
    // before anything is written: a port in use leaves only the claimed, empty directory
    let live = crate::live::start(
        "--live",
        &a.common.live,
        &scenario,
        &dir,
        &format!("run {run_id}"),
    )?;
    std::fs::write(dir.join("scenario.toml"), scenario.file.to_toml())
        .with_context(|| common::context_dir(&dir))?;
    let dir = dir.canonicalize()?;
    raise_fd_limit();
    if !a.common.quiet {
        console::note(format_args!("run id: {run_id}"));
    }
    let mut info = RunInfo {
        prefix: RunInfo::prefix_for(&run_id),
        run_id,
        run_dir: dir.clone(),
        robots: scenario.groups.len() as u32,
        launcher_pid: std::process::id(),
        world_pid: None,
        robot_timeout: a.robot_timeout,
        remote_robots: launch
            .uplink
            .as_ref()
            .map_or_else(Vec::new, |u| u.remote.clone()),
    };
    info.write()?;
    // the world publishes frames on the run's `swarmseg/live` service; a thread relays them
    let relay_stop = Arc::new(AtomicBool::new(false));
    let relay = live
        .as_ref()
        .map(|l| crate::live::relay(info.clone(), l.feed(), relay_stop.clone(), "swarmseg-live"));
    // a second handler cannot be installed (a library caller has one): then nothing forwards
    let interrupt = Interrupt::install().unwrap_or_default();
    let pb = common::progress_bar(scenario.steps, a.common.quiet);
    let mut last_tick = 0;
    let result = Supervisor::run(&launch, &mut info, interrupt.clone(), |tick, alive| {
        last_tick = tick;
        pb.set_position(tick);
        pb.set_message(format!("{alive} robots alive"));
    });
    pb.finish_and_clear();
    // the relay's iceoryx2 node goes before the run's shared memory
    relay_stop.store(true, Ordering::Relaxed);
    if let Some(r) = relay {
        let _ = r.join();
    }
    // every child is reaped by now: remove what the run left in shared memory
    let _ = swarmseg_ipc::services::clean_prefix(&info.prefix, true);
    info.remove();
    let done = result?;
    if !dir.join("summary.json").is_file() {
        let s = world_lost_summary(&dir, &scenario, a.mode, &done)?;
        console::error(
            None,
            format_args!(
                "the world process ended ({}) without writing its summary, after {} ticks; \
                 wrote a minimal summary.json marked world_lost (the trajectory and metrics \
                 up to its end are in {})",
                done.world_status,
                s["ticks_run"],
                dir.display()
            ),
        );
        if let Some(l) = &live {
            l.ended(done.ticks_seen.saturating_sub(1), true);
        }
        return Ok(ExitCode::from(1));
    }
    let summary = add_launcher_stats(&dir, &done)?;
    let interrupted_run = summary["interrupted"].as_bool().unwrap_or(false);
    if let Some(l) = &live {
        let ticks = summary["ticks_run"].as_u64().unwrap_or(last_tick);
        l.ended(ticks.saturating_sub(1), interrupted_run);
    }
    print_run_summary(&dir, &summary);
    common::render(&dir, a.common.no_viz);
    if let Some(l) = live {
        l.report_ready();
        console::line(format_args!("{}", l.summary()));
        l.linger(a.common.live.live_linger, &|| interrupt.is_set());
    }
    Ok(if interrupted_run {
        ExitCode::from(130)
    } else if done.world_status.success() {
        ExitCode::SUCCESS
    } else {
        ExitCode::from(1)
    })
}

/// The flags no scenario checks: positive rates and timeouts, a well-formed run id.
fn check_flags(a: &RunCmd) -> Result<(), WorldError> {
    if !(a.rate.is_finite() && a.rate > 0.0) {
        return Err(WorldError::invalid("--rate", a.rate, "must be > 0 Hz"));
    }
    if !(a.robot_timeout.is_finite() && a.robot_timeout > 0.0) {
        return Err(WorldError::invalid(
            "--robot-timeout",
            a.robot_timeout,
            "must be > 0 s",
        ));
    }
    if let Some(id) = &a.run_id
        && (id.is_empty()
            || id.len() > 40
            || !id
                .chars()
                .all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_'))
    {
        return Err(WorldError::invalid(
            "--run-id",
            id,
            "must be 1–40 letters, digits, '-' or '_'",
        ));
    }
    Ok(())
}

/// The binaries to start and their flags; a `--bridge` needs its file and robots to claim.
fn launch_plan(a: &RunCmd, scenario: &Scenario) -> anyhow::Result<Launch> {
    let bridge = match &a.bridge {
        None => None,
        Some(cfg) => {
            if !cfg.is_file() {
                return Err(WorldError::invalid(
                    "--bridge",
                    cfg.display(),
                    "must be an existing file (the bridge's TOML, docs/bridge.md)",
                )
                .into());
            }
            let robots = a
                .bridge_robots
                .clone()
                .or_else(|| scenario.bridge.as_ref().map(|b| b.robots.clone()));
            let Some(robots) = robots else {
                return Err(WorldError::invalid(
                    "--bridge",
                    cfg.display(),
                    "needs robots to claim: a [bridge] robots = [...] table in the scenario or --bridge-robots",
                )
                .into());
            };
            Some(BridgeSpawn {
                bin: sibling_built("swarmseg-bridge", "swarmseg-bridge")?,
                config: cfg.clone(),
                robots,
            })
        }
    };
    let world_bin = sibling("swarmseg-world")?;
    let robot_bin = match &a.robot_bin {
        Some(p) => p.clone(),
        None => sibling("swarmseg-robot")?,
    };
    let robot_cmd = match &a.robot_cmd {
        None => None,
        Some(c) => {
            let argv: Vec<String> = c.split_whitespace().map(str::to_string).collect();
            if argv.is_empty() {
                return Err(
                    WorldError::invalid("--robot-cmd", "\"\"", "must name a program").into(),
                );
            }
            let n = scenario.groups.len();
            if let Some(&k) = a
                .robot_cmd_robots
                .iter()
                .flatten()
                .find(|&&k| k as usize >= n)
            {
                return Err(WorldError::invalid(
                    "--robot-cmd-robots",
                    k,
                    format!("must be robot ids below {n} (the scenario's robots)"),
                )
                .into());
            }
            Some(RobotCmd {
                argv,
                robots: a.robot_cmd_robots.clone(),
            })
        }
    };
    let uplink = crate::hosts::uplink_plan(a, scenario)?;
    Ok(Launch {
        world_bin,
        robot_bin,
        robot_cmd,
        mode: a.mode,
        rate: a.rate,
        failed_body: a.failed_body,
        live_every: a.common.live.live_every,
        bridge,
        malformed_from: a.malformed_from,
        uplink,
    })
}

/// `--run-id` (refused while a run with that id lives; a dead one's shared memory is removed)
/// or a fresh id.
fn claim_run_id(chosen: Option<&str>) -> anyhow::Result<String> {
    let Some(id) = chosen else {
        return Ok(new_run_id());
    };
    if RunInfo::load(id).is_ok_and(|i| i.is_live()) {
        return Err(WorldError::invalid(
            "--run-id",
            id,
            "is taken: a run with this id is still running",
        )
        .into());
    }
    // a chosen id may have been used by a run that was killed: its shared memory would make
    // this one's services fail to open; no live process has it (checked above)
    let _ = swarmseg_ipc::services::clean_prefix(&RunInfo::prefix_for(id), true);
    Ok(id.to_string())
}

/// The world wrote `summary.json`; the launcher adds its own figures to `runtime`.
fn add_launcher_stats(dir: &Path, done: &Supervised) -> anyhow::Result<serde_json::Value> {
    let path = dir.join("summary.json");
    let Ok(text) = std::fs::read_to_string(&path) else {
        anyhow::bail!(
            "the world process ended ({}) without writing {}",
            done.world_status,
            path.display()
        );
    };
    let mut summary: serde_json::Value = serde_json::from_str(&text).map_err(|e| {
        anyhow::anyhow!(
            "the world process ended ({}) with an unreadable {}: {e}",
            done.world_status,
            path.display()
        )
    })?;
    if let Some(rt) = summary.get_mut("runtime").and_then(|v| v.as_object_mut()) {
        done.stats.write_into(rt);
        if let Some(hosts) = crate::hosts::hosts_section(dir, rt) {
            rt.insert("hosts".into(), hosts);
        }
    }
    swarmseg_world::recorder::write_summary(dir, &summary)?;
    Ok(summary)
}

/// The world died without its summary (`kill -9`, a crash): write what the launcher knows,
/// marked `world_lost`, so that the run directory stays readable. `ticks_run` is what the
/// world's progress lines said (they come every 100 ms: a few ticks more may be in the CSVs);
/// `last_recorded_tick` is the last row of `metrics.csv`, if any.
fn world_lost_summary(
    dir: &Path,
    scenario: &Scenario,
    mode: Mode,
    done: &Supervised,
) -> anyhow::Result<serde_json::Value> {
    // a parquet metrics file has no footer yet (the world wrote it at the end): unreadable
    let last_recorded = std::fs::read_to_string(dir.join("metrics.csv"))
        .ok()
        .and_then(|t| {
            t.lines()
                .skip(1)
                .filter_map(|l| l.split(',').next()?.parse::<u64>().ok())
                .last()
        });
    let mut runtime = serde_json::Map::new();
    done.stats.write_into(&mut runtime);
    let summary = serde_json::json!({
        "world_lost": true,
        "world_exit": done.world_status.to_string(),
        "name": scenario.name,
        "seed": scenario.seed,
        "robots": scenario.groups.len(),
        "groups": scenario.group_sizes.len(),
        "steps": scenario.steps,
        "dt": scenario.dt,
        "mode": mode.as_str(),
        "record_format": scenario.file.record.format.name(),
        "ticks_run": done.ticks_seen,
        "alive_at_last_report": done.alive_seen,
        "last_recorded_tick": last_recorded,
        "segregated": null,
        "interrupted": false,
        "runtime": runtime,
    });
    if let Err(e) = swarmseg_world::recorder::write_summary(dir, &summary) {
        anyhow::bail!(
            "the world process ended ({}) without writing {}, and the launcher's minimal one \
             failed too: {e}",
            done.world_status,
            dir.join("summary.json").display()
        );
    }
    Ok(summary)
}

fn print_run_summary(dir: &Path, s: &serde_json::Value) {
    let first = s["first_segregated_tick"]
        .as_u64()
        .map_or("never".into(), |t| format!("tick {t}"));
    console::line(format_args!(
        "{} robot processes, {} groups, {} ticks ({}), seed {}: {}; final error {:.4}; first segregated {first}; {:.0} ticks/s; {} late actions; {} failed",
        s["robots"],
        s["groups"],
        s["ticks_run"],
        s["mode"].as_str().unwrap_or("?"),
        s["seed"],
        if s["segregated"].as_bool() == Some(true) {
            "segregated"
        } else {
            "NOT segregated"
        },
        s["final_error"].as_f64().unwrap_or(f64::NAN),
        s["ticks_per_second"].as_f64().unwrap_or(0.0),
        s["runtime"]["late_actions"],
        s["failed_robots"].as_array().map_or(0, |v| v.len()),
    ));
    if s["interrupted"].as_bool() == Some(true) {
        console::line(format_args!(
            "interrupted: the run directory holds the ticks run so far"
        ));
    }
    if let Some(t) = s["diverged_tick"].as_u64() {
        console::line(format_args!(
            "DIVERGED at tick {t}: a robot's state stopped being finite"
        ));
    }
    console::line(format_args!("run directory: {}", dir.display()));
}
