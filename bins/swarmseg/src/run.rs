//! `swarmseg run`: the launcher. Spawns the world process and one process per robot, shows a
//! progress bar, forwards Ctrl-C to the world, reaps every child, and removes the run's shared
//! memory. It only ever signals processes it started, by pid.

use crate::common::{self, RunArgs};
use anyhow::Context;
use std::io::BufRead;
use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitCode, Stdio};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::{Duration, Instant};
use swarmseg_ipc::registry::RunInfo;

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
    #[arg(long, value_enum, default_value_t = Fate::Stop)]
    pub failed_body: Fate,
    /// Robot binary to spawn instead of swarmseg-robot (your own controller, built on the
    /// swarmseg-ipc robot API); it is called with --run ID --robot K.
    #[arg(long)]
    pub robot_bin: Option<PathBuf>,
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
}

#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq)]
pub enum Mode {
    Lockstep,
    Realtime,
}

#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq)]
pub enum Fate {
    Stop,
    Remove,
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
fn sibling_built(name: &str, package: &str) -> anyhow::Result<PathBuf> {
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

fn signal(child: &Child, sig: i32) {
    // SAFETY: kill on the pid of a child we spawned and have not reaped yet.
    unsafe {
        libc::kill(child.id() as i32, sig);
    }
}

pub fn run(a: RunCmd) -> anyhow::Result<ExitCode> {
    let scenario = common::load_scenario(&a.common)?;
    if !(a.rate.is_finite() && a.rate > 0.0) {
        return Err(swarmseg_world::WorldError::invalid("--rate", a.rate, "must be > 0 Hz").into());
    }
    if !(a.robot_timeout.is_finite() && a.robot_timeout > 0.0) {
        return Err(swarmseg_world::WorldError::invalid(
            "--robot-timeout",
            a.robot_timeout,
            "must be > 0 s",
        )
        .into());
    }
    if let Some(id) = &a.run_id
        && (id.is_empty()
            || id.len() > 40
            || !id
                .chars()
                .all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_'))
    {
        return Err(swarmseg_world::WorldError::invalid(
            "--run-id",
            id,
            "must be 1–40 letters, digits, '-' or '_'",
        )
        .into());
    }
    let bridge_bin = match &a.bridge {
        None => None,
        Some(cfg) => {
            if !cfg.is_file() {
                return Err(swarmseg_world::WorldError::invalid(
                    "--bridge",
                    cfg.display(),
                    "must be an existing file (the bridge's TOML, docs/bridge.md)",
                )
                .into());
            }
            if a.bridge_robots.is_none() && scenario.bridge.is_none() {
                return Err(swarmseg_world::WorldError::invalid(
                    "--bridge",
                    cfg.display(),
                    "needs robots to claim: a [bridge] robots = [...] table in the scenario or --bridge-robots",
                )
                .into());
            }
            Some(sibling_built("swarmseg-bridge", "swarmseg-bridge")?)
        }
    };
    let world_bin = sibling("swarmseg-world")?;
    let robot_bin = match &a.robot_bin {
        Some(p) => p.clone(),
        None => sibling("swarmseg-robot")?,
    };
    let dir = common::run_dir(&a.common, &scenario)?;
    std::fs::write(dir.join("scenario.toml"), scenario.file.to_toml())
        .with_context(|| common::context_dir(&dir))?;
    let dir = dir.canonicalize()?;
    raise_fd_limit();
    let n = scenario.groups.len();
    let run_id = a.run_id.clone().unwrap_or_else(new_run_id);
    if RunInfo::load(&run_id).is_ok_and(|i| i.is_live()) {
        return Err(swarmseg_world::WorldError::invalid(
            "--run-id",
            &run_id,
            "is taken: a run with this id is still running",
        )
        .into());
    }
    if a.run_id.is_some() {
        // a chosen id may have been used by a run that was killed: its shared memory would
        // make this one's services fail to open; no live process has it (checked above)
        let _ = swarmseg_ipc::services::clean_prefix(&RunInfo::prefix_for(&run_id), true);
    }
    if !a.common.quiet {
        eprintln!("run id: {run_id}");
    }
    let mut info = RunInfo {
        prefix: RunInfo::prefix_for(&run_id),
        run_id: run_id.clone(),
        run_dir: dir.clone(),
        robots: n as u32,
        launcher_pid: std::process::id(),
        world_pid: None,
        robot_timeout: a.robot_timeout,
    };
    info.write()?;
    let interrupted = Arc::new(AtomicBool::new(false));
    {
        let f = interrupted.clone();
        let _ = ctrlc::set_handler(move || f.store(true, Ordering::SeqCst));
    }
    let bridge_robots: Option<Vec<u32>> = a
        .bridge_robots
        .clone()
        .or_else(|| scenario.bridge.as_ref().map(|b| b.robots.clone()));
    let bridge = bridge_bin.map(|bin| BridgeSpawn {
        bin,
        config: a.bridge.clone().expect("bridge_bin implies --bridge"),
        robots: bridge_robots.unwrap_or_default(),
    });
    let result = supervise(
        &a,
        &mut info,
        &world_bin,
        &robot_bin,
        bridge.as_ref(),
        &interrupted,
        scenario.steps,
    );
    // every child is reaped by now: remove what the run left in shared memory
    let _ = swarmseg_ipc::services::clean_prefix(&info.prefix, true);
    info.remove();
    let (world_status, robots_report) = result?;
    let summary_path = dir.join("summary.json");
    let mut summary: serde_json::Value = match std::fs::read_to_string(&summary_path) {
        Ok(t) => serde_json::from_str(&t)?,
        Err(_) => {
            anyhow::bail!(
                "the world process ended ({world_status}) without writing {}",
                summary_path.display()
            );
        }
    };
    if let Some(rt) = summary.get_mut("runtime").and_then(|v| v.as_object_mut()) {
        rt.insert("run_id".into(), run_id.into());
        rt.insert("spawn_seconds".into(), robots_report.spawn_seconds.into());
        rt.insert(
            "robot_exit_codes".into(),
            serde_json::to_value(&robots_report.exit_codes)?,
        );
        rt.insert(
            "robots_killed_by_launcher".into(),
            robots_report.killed.into(),
        );
    }
    std::fs::write(
        &summary_path,
        serde_json::to_string_pretty(&summary)? + "\n",
    )?;
    print_run_summary(&dir, &summary);
    common::render(&dir, a.common.no_viz);
    let interrupted_run = summary["interrupted"].as_bool().unwrap_or(false);
    Ok(if interrupted_run {
        ExitCode::from(130)
    } else if world_status.success() {
        ExitCode::SUCCESS
    } else {
        ExitCode::from(1)
    })
}

struct BridgeSpawn {
    bin: PathBuf,
    config: PathBuf,
    robots: Vec<u32>,
}

struct RobotsReport {
    spawn_seconds: f64,
    exit_codes: Vec<Option<i32>>,
    killed: u32,
}

fn supervise(
    a: &RunCmd,
    info: &mut RunInfo,
    world_bin: &Path,
    robot_bin: &Path,
    bridge: Option<&BridgeSpawn>,
    interrupted: &AtomicBool,
    steps: u64,
) -> anyhow::Result<(std::process::ExitStatus, RobotsReport)> {
    let n = info.robots as usize;
    let mode = if a.mode == Mode::Lockstep {
        "lockstep"
    } else {
        "realtime"
    };
    let fate = if a.failed_body == Fate::Stop {
        "stop"
    } else {
        "remove"
    };
    let mut world = Command::new(world_bin)
        .args([
            "--run",
            &info.run_id,
            "--mode",
            mode,
            "--rate",
            &a.rate.to_string(),
            "--failed-body",
            fate,
        ])
        .stdout(Stdio::piped())
        .process_group(0)
        .spawn()
        .with_context(|| format!("spawning {}", world_bin.display()))?;
    info.world_pid = Some(world.id());
    info.write()?;
    let stdout = world.stdout.take().context("world stdout")?;
    let tick = Arc::new(AtomicU64::new(0));
    let alive = Arc::new(AtomicU64::new(n as u64));
    let (ready_tx, ready_rx) = std::sync::mpsc::channel();
    {
        let (tick, alive) = (tick.clone(), alive.clone());
        std::thread::spawn(move || {
            for line in std::io::BufReader::new(stdout)
                .lines()
                .map_while(Result::ok)
            {
                if line == "READY" {
                    let _ = ready_tx.send(());
                } else if let Some(rest) = line.strip_prefix("T ") {
                    let mut it = rest.split(' ');
                    if let (Some(t), Some(al)) = (
                        it.next().and_then(|x| x.parse().ok()),
                        it.next().and_then(|x| x.parse().ok()),
                    ) {
                        tick.store(t, Ordering::Relaxed);
                        alive.store(al, Ordering::Relaxed);
                    }
                }
            }
        });
    }
    let mut robots: Vec<Option<Child>> = Vec::with_capacity(n);
    let mut exit_codes = vec![None; n];
    let mut killed = 0;
    let t_spawn = Instant::now();
    // wait for the world's services, then start the swarm
    loop {
        if ready_rx.recv_timeout(Duration::from_millis(100)).is_ok() {
            break;
        }
        if let Some(st) = world.try_wait()? {
            anyhow::bail!("the world process exited before it was ready ({st})");
        }
        if interrupted.load(Ordering::Relaxed) {
            signal(&world, libc::SIGKILL);
            let _ = world.wait();
            anyhow::bail!("interrupted before the run started");
        }
    }
    for k in 0..n {
        let mut cmd = Command::new(robot_bin);
        cmd.args(["--run", &info.run_id, "--robot", &k.to_string()])
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .process_group(0);
        if a.malformed_from == Some(k as u32) {
            cmd.args(["--malformed", "3"]);
        }
        match cmd.spawn() {
            Ok(c) => robots.push(Some(c)),
            Err(e) => {
                for c in robots.iter().flatten() {
                    signal(c, libc::SIGKILL);
                }
                for c in robots.iter_mut().flatten() {
                    let _ = c.wait();
                }
                signal(&world, libc::SIGKILL);
                let _ = world.wait();
                return Err(e).with_context(|| format!("spawning {}", robot_bin.display()));
            }
        }
    }
    let mut bridge_child: Option<Child> = None;
    if let Some(b) = bridge {
        let ids: Vec<String> = b.robots.iter().map(u32::to_string).collect();
        match Command::new(&b.bin)
            .args(["--run", &info.run_id, "--config"])
            .arg(&b.config)
            .args(["--robots", &ids.join(",")])
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .process_group(0)
            .spawn()
        {
            Ok(c) => bridge_child = Some(c),
            Err(e) => {
                for c in robots.iter().flatten() {
                    signal(c, libc::SIGKILL);
                }
                for c in robots.iter_mut().flatten() {
                    let _ = c.wait();
                }
                signal(&world, libc::SIGKILL);
                let _ = world.wait();
                return Err(e).with_context(|| format!("spawning {}", b.bin.display()));
            }
        }
    }
    let spawn_seconds = t_spawn.elapsed().as_secs_f64();
    let pb = common::progress_bar(steps, a.common.quiet);
    let mut forwarded = false;
    let world_status = loop {
        if let Some(st) = world.try_wait()? {
            break st;
        }
        if interrupted.load(Ordering::Relaxed) && !forwarded {
            signal(&world, libc::SIGINT);
            forwarded = true;
        }
        for (k, slot) in robots.iter_mut().enumerate() {
            if let Some(c) = slot
                && let Some(st) = c.try_wait()?
            {
                exit_codes[k] = st.code();
                *slot = None;
            }
        }
        // a bridge that could not start (bad config, no router) ends the run: the world
        // would otherwise wait for its claim until bridge.claim_timeout. (A bridge that dies
        // once the run is under way is the world's business: it fails that bridge's robots.)
        if let Some(c) = &mut bridge_child
            && let Some(st) = c.try_wait()?
        {
            bridge_child = None;
            if !st.success() && !forwarded && tick.load(Ordering::Relaxed) == 0 {
                eprintln!("error: swarmseg-bridge exited ({st}); stopping the run");
                signal(&world, libc::SIGINT);
                forwarded = true;
            }
        }
        pb.set_position(tick.load(Ordering::Relaxed));
        pb.set_message(format!("{} robots alive", alive.load(Ordering::Relaxed)));
        std::thread::sleep(Duration::from_millis(50)); // the launcher polls its children; robots and world never sleep-wait
    };
    pb.finish_and_clear();
    // robots exit by themselves on Stop or when the world is gone (≤ 200 ms); then reap
    let grace = Instant::now() + Duration::from_secs(3);
    loop {
        let mut running = 0;
        for (k, slot) in robots.iter_mut().enumerate() {
            if let Some(c) = slot {
                match c.try_wait()? {
                    Some(st) => {
                        exit_codes[k] = st.code();
                        *slot = None;
                    }
                    None => running += 1,
                }
            }
        }
        if let Some(c) = &mut bridge_child
            && c.try_wait()?.is_some()
        {
            bridge_child = None;
        }
        if running == 0 && bridge_child.is_none() {
            break;
        }
        if Instant::now() > grace {
            // the bridge gets SIGTERM first: it stops its robots before it exits
            if let Some(mut c) = bridge_child.take() {
                signal(&c, libc::SIGTERM);
                let t = Instant::now();
                while c.try_wait()?.is_none() && t.elapsed() < Duration::from_secs(2) {
                    std::thread::sleep(Duration::from_millis(20));
                }
                if c.try_wait()?.is_none() {
                    signal(&c, libc::SIGKILL);
                }
                let _ = c.wait();
            }
            for c in robots.iter().flatten() {
                signal(c, libc::SIGKILL);
                killed += 1;
            }
            for (k, slot) in robots.iter_mut().enumerate() {
                if let Some(mut c) = slot.take() {
                    exit_codes[k] = c.wait()?.code();
                }
            }
            break;
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    Ok((
        world_status,
        RobotsReport {
            spawn_seconds,
            exit_codes,
            killed,
        },
    ))
}

fn print_run_summary(dir: &Path, s: &serde_json::Value) {
    let first = s["first_segregated_tick"]
        .as_u64()
        .map_or("never".into(), |t| format!("tick {t}"));
    println!(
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
    );
    if s["interrupted"].as_bool() == Some(true) {
        println!("interrupted: the run directory holds the ticks run so far");
    }
    if let Some(t) = s["diverged_tick"].as_u64() {
        println!("DIVERGED at tick {t}: a robot's state stopped being finite");
    }
    println!("run directory: {}", dir.display());
}
