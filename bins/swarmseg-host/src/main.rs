//! `swarmseg-host`: a swarm across machines (docs/multihost.md).
//!
//! - `swarmseg-host daemon --name NAME` (what `swarmseg host` runs): one per robot machine.
//!   It announces itself on Zenoh and, when a run asks, spawns that machine's robot processes
//!   and stands in front of them as their world: one batch per tick from the world fanned out
//!   over iceoryx2, their actions gathered into one batch back.
//! - `swarmseg-host uplink --run ID --assign NAME=IDS …`: started by `swarmseg run --hosts`
//!   beside the world; it carries the remote robots' samples between the world's iceoryx2
//!   services and the hosts, and tells the world when a host is gone.
//! - `swarmseg-host janitor`: started by the daemon; when the daemon dies (even by kill -9) it
//!   stops the robot processes the daemon started and removes their shared memory.

mod daemon;
mod janitor;
mod proto;
mod uplink;

use clap::{Parser, Subcommand};
use std::process::ExitCode;

#[derive(Parser, Debug)]
#[command(name = "swarmseg-host", version, about)]
struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Subcommand, Debug)]
enum Cmd {
    /// Serve this machine's robots to runs that ask for them (`swarmseg host`).
    Daemon(daemon::DaemonArgs),
    /// Relay a run's remote robots between the world and their hosts (started by
    /// `swarmseg run --hosts`).
    Uplink(uplink::UplinkArgs),
    /// Clean up after a daemon that died (started by the daemon; reads its stdin).
    #[command(hide = true)]
    Janitor(janitor::JanitorArgs),
}

fn main() -> ExitCode {
    if std::env::var_os("RUST_LOG").is_none() {
        // zenoh warns at every start that gossip is off (we turn it off: peers meet only
        // through their endpoints); its errors still show
        // SAFETY: no other thread exists yet.
        unsafe {
            std::env::set_var(
                "RUST_LOG",
                format!("{},zenoh=error", swarmseg_runtime::cli::DEFAULT_LOG),
            )
        };
    }
    swarmseg_runtime::cli::init();
    let cli = Cli::parse();
    let (who, r) = match cli.cmd {
        Cmd::Daemon(a) => ("swarmseg host", daemon::run(a)),
        Cmd::Uplink(a) => ("swarmseg-host uplink", uplink::run(a)),
        Cmd::Janitor(a) => ("swarmseg-host janitor", janitor::run(a)),
    };
    match r {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            swarmseg_runtime::console::error(Some(who), format_args!("{e:#}"));
            ExitCode::FAILURE
        }
    }
}
