//! The launcher's supervisor: spawns the world process, waits for its `READY`, spawns one
//! process per robot (and a bridge if asked), forwards an interrupt to the world, and reaps
//! every child. It signals only the pids of children it spawned, and a `Supervisor` dropped
//! on an error path kills and reaps whatever it still holds.

use crate::RuntimeError;
use crate::cli::{self, Interrupt, Mode};
use serde::Serialize;
use std::io::BufRead;
use std::os::unix::process::CommandExt;
use std::path::PathBuf;
use std::process::{Child, Command, ExitStatus, Stdio};
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc::Receiver;
use std::time::{Duration, Instant};
use swarmseg_ipc::registry::RunInfo;
use swarmseg_world::engine::BodyFate;

/// How often the supervisor looks at its children (robots and world never sleep-wait).
const POLL: Duration = Duration::from_millis(50);
/// Robots exit by themselves on Stop or when the world is gone (≤ 200 ms); after this grace
/// the supervisor kills them.
const GRACE: Duration = Duration::from_secs(3);
/// A bridge gets SIGTERM first (it stops its robots) and this long before SIGKILL.
const BRIDGE_GRACE: Duration = Duration::from_secs(2);

/// A child that follows its launcher: when the launcher dies (kill -9, the OOM killer), the
/// kernel sends the child `sig` (`PR_SET_PDEATHSIG`), and a child whose launcher died before it
/// could ask (between fork and prctl) exits at once. The world and the bridge take SIGTERM as
/// an interrupt: the world ends the run as interrupted, tells every robot to stop and removes
/// its shared memory; robots need no signal of their own, as they leave within 200 ms of
/// the world's Stop or death.
trait FollowLauncher {
    fn follow_launcher(&mut self, sig: libc::c_int) -> &mut Self;
}

impl FollowLauncher for Command {
    fn follow_launcher(&mut self, sig: libc::c_int) -> &mut Self {
        let launcher = std::process::id() as libc::pid_t;
        // SAFETY: the closure runs in the forked child before exec; prctl(2), getppid(2) and
        // _exit(2) are async-signal-safe and nothing here allocates or takes a lock.
        unsafe {
            self.pre_exec(move || {
                if libc::prctl(libc::PR_SET_PDEATHSIG, sig as libc::c_ulong, 0, 0, 0) != 0 {
                    return Err(std::io::Error::last_os_error());
                }
                if libc::getppid() != launcher {
                    libc::_exit(128 + sig);
                }
                Ok(())
            })
        }
    }
}

/// The world's part when its launcher died (the world was told by `PR_SET_PDEATHSIG` and
/// ended the run): nobody else will see the robots go or remove the run's last shared memory
/// (the node-counter segment) and registry entry, so the world waits up to `GRACE` for the
/// robot processes `pids` (they leave on the world's Stop) and does what the launcher would
/// have. Returns whether every robot was gone.
pub fn clean_up_for_dead_launcher(run_id: &str, pids: &[u32]) -> bool {
    let t = Instant::now();
    while pids.iter().any(|&p| p != 0 && swarmseg_ipc::pid_alive(p)) {
        if t.elapsed() > GRACE {
            return false;
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    let _ = swarmseg_ipc::services::clean_prefix(&RunInfo::prefix_for(run_id), true);
    if let Ok(info) = RunInfo::load(run_id) {
        info.remove();
    }
    true
}

/// Has the process that started this one died? (`launcher`: the parent pid read at start.)
pub fn launcher_died(launcher: u32) -> bool {
    // SAFETY: getppid has no preconditions.
    let now = unsafe { libc::getppid() } as u32;
    now != launcher
}

/// What to start.
#[derive(Clone, Debug)]
pub struct Launch {
    pub world_bin: PathBuf,
    pub robot_bin: PathBuf,
    /// Another robot program for some or all robots (`swarmseg run --robot-cmd`).
    pub robot_cmd: Option<RobotCmd>,
    pub mode: Mode,
    pub rate: f64,
    pub failed_body: BodyFate,
    /// The world's live view shows every K-th tick at most (`swarmseg-world --live-every`).
    pub live_every: u64,
    pub bridge: Option<BridgeSpawn>,
    /// Test hook: robot K publishes malformed payloads before it starts.
    pub malformed_from: Option<u32>,
    /// Robots on other hosts (`swarmseg run --hosts`): not spawned here; the uplink relays
    /// them (docs/multihost.md).
    pub uplink: Option<UplinkSpawn>,
}

/// `swarmseg-host uplink …`, started once the world is ready, reaped with the run.
#[derive(Clone, Debug)]
pub struct UplinkSpawn {
    pub bin: PathBuf,
    /// Its flags after `uplink --run ID`.
    pub args: Vec<String>,
    pub remote: Vec<u32>,
}

/// `swarmseg run --robot-cmd "python my_robot.py" [--robot-cmd-robots 0,3]`: the program and
/// its first arguments (`--run ID --robot K` follow), and which robots run it (None: all).
#[derive(Clone, Debug)]
pub struct RobotCmd {
    pub argv: Vec<String>,
    pub robots: Option<Vec<u32>>,
}

impl RobotCmd {
    fn runs(&self, robot: u32) -> bool {
        self.robots.as_ref().is_none_or(|r| r.contains(&robot))
    }
}

/// A bridge started with the run: `bin --run ID --config FILE --robots ids`.
#[derive(Clone, Debug)]
pub struct BridgeSpawn {
    pub bin: PathBuf,
    pub config: PathBuf,
    pub robots: Vec<u32>,
}

/// What the launcher adds to `summary.json` under `runtime`.
#[derive(Clone, Debug, Serialize)]
pub struct LauncherStats {
    pub run_id: String,
    /// From spawning the world to its `READY` (its services and the bell made): with
    /// `ready_seconds` (from `READY` to the last robot's hello) the run's whole start-up.
    pub world_start_seconds: f64,
    /// From the world's `READY` to the last child spawned.
    pub spawn_seconds: f64,
    pub robot_exit_codes: Vec<Option<i32>>,
    /// Robots still running after the grace period.
    pub robots_killed_by_launcher: u32,
}

impl LauncherStats {
    pub fn write_into(&self, map: &mut serde_json::Map<String, serde_json::Value>) {
        if let Ok(serde_json::Value::Object(m)) = serde_json::to_value(self) {
            map.extend(m);
        }
    }
}

/// The world's progress as its `T <tick> <alive>` lines tell it.
#[derive(Debug)]
struct WorldLines {
    tick: AtomicU64,
    alive: AtomicU64,
}

/// The children of one run.
pub struct Supervisor {
    world: Option<Child>,
    lines: Arc<WorldLines>,
    ready: Receiver<()>,
    robots: Vec<Option<Child>>,
    exit_codes: Vec<Option<i32>>,
    killed: u32,
    bridge: Option<Child>,
    uplink: Option<Child>,
    /// The interrupt went on to the world (once).
    forwarded: bool,
    interrupt: Interrupt,
}

/// How the run's children ended.
#[derive(Debug)]
pub struct Supervised {
    pub world_status: ExitStatus,
    pub stats: LauncherStats,
    /// The world's last `T <tick> <alive>` line: the ticks it had run and the robots alive
    /// then (what the launcher knows of a world that died without its summary).
    pub ticks_seen: u64,
    pub alive_seen: u64,
}

impl Supervisor {
    /// Run the whole swarm: world, robots, bridge; `progress(tick, alive)` hears the world's
    /// progress every poll. Records the world's pid in the registry entry.
    pub fn run(
        launch: &Launch,
        info: &mut RunInfo,
        interrupt: Interrupt,
        mut progress: impl FnMut(u64, u64),
    ) -> Result<Supervised, RuntimeError> {
        let t_world = Instant::now();
        let mut s = Self::spawn_world(launch, info, interrupt)?;
        s.await_world_ready()?;
        let world_start_seconds = t_world.elapsed().as_secs_f64();
        let t_spawn = Instant::now();
        if let Some(u) = &launch.uplink {
            s.spawn_uplink(u, info)?;
        }
        s.spawn_robots(launch, info)?;
        if let Some(b) = &launch.bridge {
            s.spawn_bridge(b, info)?;
        }
        let spawn_seconds = t_spawn.elapsed().as_secs_f64();
        let world_status = s.watch(&mut progress)?;
        s.reap()?;
        Ok(Supervised {
            world_status,
            ticks_seen: s.lines.tick.load(Ordering::Relaxed),
            alive_seen: s.lines.alive.load(Ordering::Relaxed),
            stats: LauncherStats {
                run_id: info.run_id.clone(),
                world_start_seconds,
                spawn_seconds,
                robot_exit_codes: std::mem::take(&mut s.exit_codes),
                robots_killed_by_launcher: s.killed,
            },
        })
    }

    /// The world, in its own process group, its stdout read by a thread.
    fn spawn_world(
        launch: &Launch,
        info: &mut RunInfo,
        interrupt: Interrupt,
    ) -> Result<Self, RuntimeError> {
        let mut world = Command::new(&launch.world_bin)
            .args(["--run", &info.run_id, "--mode", launch.mode.as_str()])
            .args(["--rate", &launch.rate.to_string()])
            .args(["--failed-body", cli::fate_str(launch.failed_body)])
            .args(["--live-every", &launch.live_every.max(1).to_string()])
            .stdout(Stdio::piped())
            .process_group(0)
            .follow_launcher(libc::SIGTERM)
            .spawn()
            .map_err(RuntimeError::io(format!(
                "spawning {}",
                launch.world_bin.display()
            )))?;
        let stdout = world.stdout.take();
        let n = info.robots as usize;
        let lines = Arc::new(WorldLines {
            tick: AtomicU64::new(0),
            alive: AtomicU64::new(n as u64),
        });
        let (ready_tx, ready) = std::sync::mpsc::channel();
        if let Some(stdout) = stdout {
            let lines = lines.clone();
            std::thread::spawn(move || read_world_lines(stdout, &lines, &ready_tx));
        }
        info.world_pid = Some(world.id());
        let s = Self {
            world: Some(world),
            lines,
            ready,
            robots: Vec::with_capacity(n),
            exit_codes: vec![None; n],
            killed: 0,
            bridge: None,
            uplink: None,
            forwarded: false,
            interrupt,
        };
        info.write()?;
        Ok(s)
    }

    fn world(&mut self) -> &mut Child {
        self.world.as_mut().expect("the world is reaped last")
    }

    /// Wait for the world's services (its `READY` line).
    fn await_world_ready(&mut self) -> Result<(), RuntimeError> {
        loop {
            if self.ready.recv_timeout(Duration::from_millis(100)).is_ok() {
                return Ok(());
            }
            if let Some(st) = self.try_wait_world()? {
                self.world = None;
                return Err(RuntimeError::Setup(format!(
                    "the world process exited before it was ready ({st})"
                )));
            }
            if self.interrupt.is_set() {
                return Err(RuntimeError::Setup(
                    "interrupted before the run started".into(),
                ));
            }
        }
    }

    fn try_wait_world(&mut self) -> Result<Option<ExitStatus>, RuntimeError> {
        self.world()
            .try_wait()
            .map_err(RuntimeError::io("waiting for the world process"))
    }

    /// One process per robot, each in its own process group (a terminal's Ctrl-C reaches
    /// only the launcher).
    fn spawn_robots(&mut self, launch: &Launch, info: &RunInfo) -> Result<(), RuntimeError> {
        for k in 0..info.robots {
            if launch
                .uplink
                .as_ref()
                .is_some_and(|u| u.remote.contains(&k))
            {
                self.robots.push(None);
                continue;
            }
            let custom = launch.robot_cmd.as_ref().filter(|c| c.runs(k));
            let program = match custom {
                Some(c) => std::ffi::OsString::from(&c.argv[0]),
                None => launch.robot_bin.clone().into_os_string(),
            };
            let mut cmd = Command::new(&program);
            if let Some(c) = custom {
                cmd.args(&c.argv[1..]);
            }
            cmd.args(["--run", &info.run_id, "--robot", &k.to_string()])
                .stdin(Stdio::null())
                .stdout(Stdio::null())
                .process_group(0);
            if launch.malformed_from == Some(k) {
                cmd.args(["--malformed", "3"]);
            }
            let child = cmd.spawn().map_err(RuntimeError::io(format!(
                "spawning {}",
                program.to_string_lossy()
            )))?;
            self.robots.push(Some(child));
        }
        Ok(())
    }

    fn spawn_bridge(&mut self, b: &BridgeSpawn, info: &RunInfo) -> Result<(), RuntimeError> {
        let ids: Vec<String> = b.robots.iter().map(u32::to_string).collect();
        let child = Command::new(&b.bin)
            .args(["--run", &info.run_id, "--config"])
            .arg(&b.config)
            .args(["--robots", &ids.join(",")])
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .process_group(0)
            .follow_launcher(libc::SIGTERM)
            .spawn()
            .map_err(RuntimeError::io(format!("spawning {}", b.bin.display())))?;
        self.bridge = Some(child);
        Ok(())
    }

    fn spawn_uplink(&mut self, u: &UplinkSpawn, info: &RunInfo) -> Result<(), RuntimeError> {
        let child = Command::new(&u.bin)
            .args(["uplink", "--run", &info.run_id])
            .args(&u.args)
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .process_group(0)
            .follow_launcher(libc::SIGTERM)
            .spawn()
            .map_err(RuntimeError::io(format!("spawning {}", u.bin.display())))?;
        self.uplink = Some(child);
        Ok(())
    }

    /// An uplink that failed (a host missing, refused, of another version) ends the run before
    /// tick 0, as a bridge that could not start does; it said why on stderr.
    fn poll_uplink(&mut self) -> Result<(), RuntimeError> {
        let Some(c) = &mut self.uplink else {
            return Ok(());
        };
        let Some(st) = c
            .try_wait()
            .map_err(RuntimeError::io("waiting for the uplink"))?
        else {
            return Ok(());
        };
        self.uplink = None;
        if !st.success() && !self.forwarded {
            crate::console::error(
                None,
                format_args!("swarmseg-host uplink exited ({st}); stopping the run"),
            );
            self.forward_interrupt();
        }
        Ok(())
    }

    /// Until the world exits: forward an interrupt, note robots that end, stop the run if its
    /// bridge could not start.
    fn watch(&mut self, progress: &mut impl FnMut(u64, u64)) -> Result<ExitStatus, RuntimeError> {
        loop {
            if let Some(st) = self.try_wait_world()? {
                return Ok(st);
            }
            if self.interrupt.is_set() {
                self.forward_interrupt();
            }
            self.poll_robots()?;
            self.poll_bridge()?;
            self.poll_uplink()?;
            progress(
                self.lines.tick.load(Ordering::Relaxed),
                self.lines.alive.load(Ordering::Relaxed),
            );
            std::thread::sleep(POLL);
        }
    }

    /// SIGINT to the world, once: it ends the run and writes what it has.
    fn forward_interrupt(&mut self) {
        if !self.forwarded {
            let pid = self.world().id();
            cli::signal(pid, libc::SIGINT);
            self.forwarded = true;
        }
    }

    /// Reap the robots that ended; returns how many still run.
    fn poll_robots(&mut self) -> Result<usize, RuntimeError> {
        let mut running = 0;
        for (k, slot) in self.robots.iter_mut().enumerate() {
            let Some(c) = slot else { continue };
            match c
                .try_wait()
                .map_err(RuntimeError::io("waiting for a robot"))?
            {
                Some(st) => {
                    self.exit_codes[k] = st.code();
                    *slot = None;
                }
                None => running += 1,
            }
        }
        Ok(running)
    }

    /// A bridge that could not start (bad config, no router) ends the run: the world would
    /// otherwise wait for its claim until bridge.claim_timeout. (A bridge that dies once the
    /// run is under way is the world's business: it fails that bridge's robots.)
    fn poll_bridge(&mut self) -> Result<(), RuntimeError> {
        let Some(c) = &mut self.bridge else {
            return Ok(());
        };
        let Some(st) = c
            .try_wait()
            .map_err(RuntimeError::io("waiting for the bridge"))?
        else {
            return Ok(());
        };
        self.bridge = None;
        if !st.success() && !self.forwarded && self.lines.tick.load(Ordering::Relaxed) == 0 {
            crate::console::error(
                None,
                format_args!("swarmseg-bridge exited ({st}); stopping the run"),
            );
            self.forward_interrupt();
        }
        Ok(())
    }

    /// After the world: give the robots and the bridge the grace period, then stop them.
    fn reap(&mut self) -> Result<(), RuntimeError> {
        self.world = None; // reaped by `watch`
        let grace = Instant::now() + GRACE;
        loop {
            let running = self.poll_robots()?;
            if let Some(c) = &mut self.bridge
                && c.try_wait()
                    .map_err(RuntimeError::io("waiting for the bridge"))?
                    .is_some()
            {
                self.bridge = None;
            }
            if let Some(c) = &mut self.uplink
                && c.try_wait()
                    .map_err(RuntimeError::io("waiting for the uplink"))?
                    .is_some()
            {
                self.uplink = None;
            }
            if running == 0 && self.bridge.is_none() && self.uplink.is_none() {
                return Ok(());
            }
            if Instant::now() > grace {
                self.stop_bridge();
                self.stop_uplink();
                return self.kill_robots();
            }
            std::thread::sleep(Duration::from_millis(20));
        }
    }

    fn stop_bridge(&mut self) {
        if let Some(c) = self.bridge.take() {
            terminate(c);
        }
    }

    fn stop_uplink(&mut self) {
        if let Some(c) = self.uplink.take() {
            terminate(c);
        }
    }

    fn kill_robots(&mut self) -> Result<(), RuntimeError> {
        for c in self.robots.iter().flatten() {
            cli::signal(c.id(), libc::SIGKILL);
            self.killed += 1;
        }
        for (k, slot) in self.robots.iter_mut().enumerate() {
            if let Some(mut c) = slot.take() {
                self.exit_codes[k] = c
                    .wait()
                    .map_err(RuntimeError::io("reaping a robot"))?
                    .code();
            }
        }
        Ok(())
    }
}

impl Drop for Supervisor {
    /// An error path: kill and reap every child still held (robots, bridge, then the world).
    fn drop(&mut self) {
        for c in self.robots.iter().flatten() {
            cli::signal(c.id(), libc::SIGKILL);
        }
        for mut c in self.robots.drain(..).flatten() {
            let _ = c.wait();
        }
        self.stop_bridge();
        self.stop_uplink();
        if let Some(mut w) = self.world.take() {
            cli::signal(w.id(), libc::SIGKILL);
            let _ = w.wait();
        }
    }
}

/// SIGTERM to a helper child (bridge, uplink), and SIGKILL if it is still there after
/// [`BRIDGE_GRACE`]; reaped.
fn terminate(mut c: Child) {
    cli::signal(c.id(), libc::SIGTERM);
    let t = Instant::now();
    while matches!(c.try_wait(), Ok(None)) && t.elapsed() < BRIDGE_GRACE {
        std::thread::sleep(Duration::from_millis(20));
    }
    if matches!(c.try_wait(), Ok(None)) {
        cli::signal(c.id(), libc::SIGKILL);
    }
    let _ = c.wait();
}

/// The world's stdout: `READY` once, then `T <tick> <alive>` lines.
fn read_world_lines(
    stdout: std::process::ChildStdout,
    lines: &WorldLines,
    ready: &std::sync::mpsc::Sender<()>,
) {
    for line in std::io::BufReader::new(stdout)
        .lines()
        .map_while(Result::ok)
    {
        if line == "READY" {
            let _ = ready.send(());
        } else if let Some(rest) = line.strip_prefix("T ") {
            let mut it = rest.split(' ');
            if let (Some(t), Some(al)) = (
                it.next().and_then(|x| x.parse().ok()),
                it.next().and_then(|x| x.parse().ok()),
            ) {
                lines.tick.store(t, Ordering::Relaxed);
                lines.alive.store(al, Ordering::Relaxed);
            }
        }
    }
}
