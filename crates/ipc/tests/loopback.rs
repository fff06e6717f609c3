//! A world link and two robot links in one process: hellos, three ticks of observations with
//! an inbox, actions back, and a stop. The robots run the library's own `run_robot` loop on
//! threads; the test plays the world. A unique run id and its own registry directory keep it
//! apart from every other run, a watchdog bounds every wait, and the run's shared memory is
//! removed at the end (by a guard: also when an assertion fails).

use serde::{Deserialize, Serialize};
use std::sync::mpsc;
use std::time::{Duration, Instant};
use swarmseg_control::{Action, Channel, Controller, Observation, RobotBrain, StepCtx};
use swarmseg_core::rng::{Purpose, robot_rng};
use swarmseg_core::{GroupId, RobotId};
use swarmseg_ipc::registry::RunInfo;
use swarmseg_ipc::robot::{RobotLink, RobotStats, run_robot};
use swarmseg_ipc::wire::{self, DeliveryWire, ObservationRef};
use swarmseg_ipc::world::{Incoming, WorldLink};

const ROBOTS: u32 = 2;
const TICKS: u64 = 3;
const WATCHDOG: Duration = Duration::from_secs(20);

#[derive(Clone, Debug, Serialize, Deserialize)]
struct Stamp(u32);

/// accel = (2 x, the sum of the stamps heard, 0); broadcasts `1000 robot + tick`.
struct Echo;

impl Controller for Echo {
    type Msg = Stamp;
    const COLUMNS: &'static [&'static str] = &[];

    fn step(
        &mut self,
        ctx: &mut StepCtx<'_>,
        obs: &Observation<'_, Stamp>,
        out: &mut Action<Stamp>,
    ) {
        let heard: u32 = obs.inbox.on(Channel::Range).map(|(_, m)| m.0).sum();
        out.accel = swarmseg_core::Vec3::new(2.0 * obs.state.position.x, f64::from(heard), 0.0);
        out.broadcast(Channel::Range, Stamp(1000 * ctx.robot.0 + obs.tick as u32));
    }
}

fn robot(run_id: String, k: u32, done: mpsc::Sender<(u32, Result<RobotStats, String>)>) {
    std::thread::spawn(move || {
        let r = RobotLink::connect(&run_id, k).and_then(|mut link| {
            let mut brain = RobotBrain {
                controller: Echo,
                rng: robot_rng(0, k, Purpose::Controller),
                robot: RobotId(k),
                group: GroupId(0),
            };
            run_robot(&mut link, &mut brain, 0.02)
        });
        let _ = done.send((k, r.map_err(|e| e.to_string())));
    });
}

/// The world's side of tick `k`: robot i is at x = i + k and hears the other robot's
/// broadcast of tick k − 1.
fn publish(world: &mut WorldLink, k: u64, last: &[Option<Vec<u8>>]) {
    // the bell's countdown, as the world driver holds it: the last answer wakes the world
    world.begin_observations();
    for i in 0..ROBOTS {
        let other = (1 - i) as usize;
        let (deliveries, messages): (Vec<DeliveryWire>, Vec<&[u8]>) = match &last[other] {
            Some(m) => (
                vec![DeliveryWire {
                    from: other as u32,
                    channel: Channel::Range as u8,
                    index: 0,
                }],
                vec![m.as_slice()],
            ),
            None => (Vec::new(), Vec::new()),
        };
        let obs = ObservationRef {
            time: k as f64 * 0.02,
            group: 0,
            position: [f64::from(i) + k as f64, 0.0, 0.0],
            velocity: [0.0; 3],
            deliveries: &deliveries,
            messages: &messages,
        };
        world.send_observation(i, k, &obs).unwrap();
    }
    world.end_observations();
}

/// Every robot's action of tick `k`, checked against what `Echo` computes.
fn collect(world: &mut WorldLink, k: u64, last: &mut [Option<Vec<u8>>]) {
    let deadline = Instant::now() + WATCHDOG;
    let mut got = [false; ROBOTS as usize];
    while !got.iter().all(|g| *g) {
        let now = Instant::now();
        assert!(
            now < deadline,
            "watchdog: actions of tick {k} did not arrive"
        );
        world.wait(deadline - now).unwrap();
        world
            .receive(|inc| {
                let Incoming::Action {
                    robot,
                    tick,
                    action,
                } = inc
                else {
                    return;
                };
                assert_eq!(tick, k);
                let i = robot as usize;
                let heard = if k == 0 {
                    0
                } else {
                    1000 * (1 - robot) + (k as u32 - 1)
                };
                assert_eq!(
                    action.accel,
                    [2.0 * (f64::from(robot) + k as f64), f64::from(heard), 0.0]
                );
                let out = action.outbox[Channel::Range.index()]
                    .clone()
                    .expect("a broadcast");
                assert_eq!(
                    wire::decode::<Stamp>(&out).unwrap().0,
                    1000 * robot + k as u32
                );
                last[i] = Some(out);
                got[i] = true;
            })
            .unwrap();
    }
}

/// The run's shared memory, registry entry and directory removed however the test ends (after
/// a failed assertion the robots' threads may still hold their nodes, so their files are
/// removed by name).
struct Cleanup(RunInfo);

impl Drop for Cleanup {
    fn drop(&mut self) {
        let _ = swarmseg_ipc::services::clean_prefix(&self.0.prefix, true);
        swarmseg_ipc::services::remove_files_with_prefix(&self.0.prefix);
        self.0.remove();
        let _ = std::fs::remove_dir_all(&self.0.run_dir);
    }
}

#[test]
fn a_world_and_two_robots_exchange_ticks_in_one_process() {
    let nanos = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .unwrap()
        .as_nanos();
    let run_id = format!("loop{}x{:x}", std::process::id(), nanos & 0xff_ffff);
    let dir = std::path::PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join(&run_id);
    std::fs::create_dir_all(&dir).unwrap();
    // SAFETY: the only test of this binary sets it before any other thread starts.
    unsafe { std::env::set_var("SWARMSEG_RUNTIME_DIR", dir.join("registry")) };
    let info = RunInfo {
        prefix: RunInfo::prefix_for(&run_id),
        run_id: run_id.clone(),
        run_dir: dir.clone(),
        robots: ROBOTS,
        launcher_pid: std::process::id(),
        world_pid: Some(std::process::id()),
        robot_timeout: 1.0,
        remote_robots: Vec::new(),
    };
    info.write().unwrap();
    // declared before the world, so dropped after it: a failed assertion leaves nothing either
    let _cleanup = Cleanup(info.clone());
    let mut world = WorldLink::create(&info).unwrap();
    let (tx, rx) = mpsc::channel();
    for k in 0..ROBOTS {
        robot(run_id.clone(), k, tx.clone());
    }
    let pids = world.wait_ready(WATCHDOG, &|| false).unwrap();
    assert_eq!(pids, vec![std::process::id(); ROBOTS as usize]);
    let mut last = vec![None; ROBOTS as usize];
    for k in 0..TICKS {
        publish(&mut world, k, &last);
        collect(&mut world, k, &mut last);
    }
    world.stop_all(TICKS).unwrap();
    for _ in 0..ROBOTS {
        let (k, r) = rx
            .recv_timeout(WATCHDOG)
            .expect("watchdog: a robot did not stop");
        let stats = r.unwrap_or_else(|e| panic!("robot {k}: {e}"));
        assert_eq!((stats.ticks, stats.rejected), (TICKS, 0), "robot {k}");
    }
    assert_eq!(world.rejected.total(), 0);
    // nobody will notify any more: waits shorter than a microsecond (a zero socket timeout to
    // iceoryx2, i.e. "forever") and longer ones must all return. A watchdog aborts the test
    // binary rather than let it hang (the soak of issue 14 caught the world blocked for good).
    // An answer of the last tick that the world collected without waiting for it is still
    // news to the bell (`rung` moved after the world's last wait): read it once, so that what
    // follows asks only about rings after every robot stopped (none). Without this, a run
    // where the last answer came after the world's last wait failed with "0 ns" (CI, session
    // 15, under load).
    let _ = world.wait(Duration::ZERO).unwrap();
    let returned = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    let flag = returned.clone();
    std::thread::spawn(move || {
        std::thread::sleep(WATCHDOG);
        if !flag.load(std::sync::atomic::Ordering::SeqCst) {
            eprintln!("watchdog: WorldLink::wait did not return");
            std::process::abort();
        }
    });
    for t in [0, 1, 500, 999, 1_000, 1_500_000, 250_000_000] {
        assert!(!world.wait(Duration::from_nanos(t)).unwrap(), "{t} ns");
    }
    returned.store(true, std::sync::atomic::Ordering::SeqCst);
    drop(world);
    // what a run that ended well leaves: nothing once its dead nodes are cleaned (the guard
    // then removes the registry entry and the directory)
    let _ = swarmseg_ipc::services::clean_prefix(&info.prefix, true);
    let left = swarmseg_ipc::services::files_with_prefix(&info.prefix);
    assert!(left.is_empty(), "shared memory left behind: {left:?}");
}
