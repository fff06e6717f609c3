//! What the uplink and a host say to each other besides the tick batches (docs/protocol.md,
//! "Across hosts"): the spawn request (the hello of a run) and its reply, as JSON.

use serde::{Deserialize, Serialize};
use swarmseg_net::Endpoints;

/// The uplink asks host `host` to run `robots` of run `run_id`.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct SpawnRequest {
    /// The uplink's `swarmseg_ipc::wire::PROTOCOL_VERSION`: a host of another version refuses.
    pub protocol: u32,
    pub run_id: String,
    pub host: String,
    pub robots: Vec<u32>,
    /// Robots in the whole run (ids are the run's).
    pub n_robots: u32,
    /// The run's resolved scenario, as the world read it.
    pub scenario_toml: String,
    pub robot_timeout: f64,
    /// "lockstep" or "realtime", and the tick rate of real time.
    pub mode: String,
    pub rate: f64,
}

/// A host took the run: its robot processes' pids (on that host), by robot.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct SpawnReply {
    pub pids: Vec<(u32, u32)>,
    pub cores: usize,
}

/// The zenoh flags every `swarmseg-host` subcommand takes (zenohd's pair, plus the mode and
/// the lease).
#[derive(clap::Args, Clone, Debug)]
pub struct ZenohArgs {
    /// peer (default) or client (through a router).
    #[arg(long, default_value = "peer")]
    pub zenoh_mode: String,
    /// Endpoints to connect to, e.g. tcp/10.0.0.2:7447 (repeat or comma-separate).
    #[arg(long, value_delimiter = ',')]
    pub connect: Vec<String>,
    /// Endpoints to listen on, e.g. tcp/0.0.0.0:7447.
    #[arg(long, value_delimiter = ',')]
    pub listen: Vec<String>,
    /// Milliseconds of silence after which a link (and a host on it) is declared gone.
    #[arg(long, default_value_t = 5000)]
    pub lease_ms: u64,
}

impl ZenohArgs {
    pub fn endpoints(&self) -> anyhow::Result<Endpoints> {
        if self.lease_ms == 0 {
            anyhow::bail!("--lease-ms = 0: must be > 0 ms");
        }
        if !matches!(self.zenoh_mode.as_str(), "peer" | "client") {
            anyhow::bail!(
                "--zenoh-mode {:?}: must be \"peer\" or \"client\"",
                self.zenoh_mode
            );
        }
        Ok(Endpoints {
            mode: self.zenoh_mode.clone(),
            connect: self.connect.clone(),
            listen: self.listen.clone(),
            lease_ms: Some(self.lease_ms),
        })
    }
}
