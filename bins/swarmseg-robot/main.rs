//! `swarmseg-robot --run ID --robot K`: one robot process. It runs the controller the run's
//! scenario names and loops on observations until the world says stop; if the world process
//! disappears it exits by itself (within `WORLD_CHECK`, 200 ms).

use clap::Parser;
use std::process::ExitCode;
use swarmseg_control::{ControllerKind, KindVisitor};
use swarmseg_ipc::registry::RunInfo;
use swarmseg_ipc::robot::{RobotLink, run_robot};
use swarmseg_world::Scenario;
use swarmseg_world::scenario::ScenarioFile;
use swarmseg_world::sim::brain;

#[derive(Parser, Debug)]
struct Args {
    #[arg(long)]
    run: String,
    #[arg(long)]
    robot: u32,
    /// Test hook: before behaving, publish this many malformed payloads on the action service.
    #[arg(long, default_value_t = 0, hide = true)]
    malformed: u32,
}

fn main() -> ExitCode {
    swarmseg_runtime::cli::init();
    let a = Args::parse();
    match run(&a) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            swarmseg_runtime::console::error(
                Some(&format!("swarmseg-robot {}", a.robot)),
                format_args!("{e:#}"),
            );
            ExitCode::from(
                if matches!(e.downcast_ref(), Some(swarmseg_ipc::IpcError::WorldGone(_))) {
                    3
                } else {
                    1
                },
            )
        }
    }
}

fn run(a: &Args) -> anyhow::Result<()> {
    let info = RunInfo::load(&a.run)?;
    let path = info.run_dir.join("scenario.toml");
    let scenario = ScenarioFile::load(&path)?.validate()?;
    anyhow::ensure!(
        (a.robot as usize) < scenario.groups.len(),
        "robot {} does not exist: the scenario has {} robots",
        a.robot,
        scenario.groups.len()
    );
    let mut link = RobotLink::connect(&a.run, a.robot)?;
    for k in 0..a.malformed {
        // wrong length claim, garbage body, unknown kind
        link.publish_raw(0, 3, &[0xff; 7], 99)?;
        link.publish_raw(0, 3, &[0xde, 0xad, 0xbe, 0xef, k as u8], 5)?;
        link.publish_raw(0, 77, &[], 0)?;
    }
    let spec = scenario.controller;
    spec.visit(RunRobot {
        link: &mut link,
        scenario: &scenario,
        robot: a.robot as usize,
    })
}

/// Runs robot `robot`'s brain of whichever kind the scenario names (the registry calls back).
struct RunRobot<'a> {
    link: &'a mut RobotLink,
    scenario: &'a Scenario,
    robot: usize,
}

impl KindVisitor for RunRobot<'_> {
    type Output = anyhow::Result<()>;
    fn visit<K: ControllerKind>(self, spec: &K::Spec) -> anyhow::Result<()> {
        let mut b = brain::<K>(self.scenario, spec, self.robot);
        run_robot(self.link, &mut b, self.scenario.dt)?;
        Ok(())
    }
}
