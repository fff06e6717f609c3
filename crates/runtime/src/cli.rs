//! The command-line conventions of every swarmseg binary, defined once: the `--mode` and
//! `--failed-body` values, the logging set-up (`RUST_LOG`), the interrupt flag, and the one
//! way to signal a process. A binary calls [`init`] first and [`Interrupt::install`] once.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use swarmseg_world::engine::BodyFate;

/// How the world paces its ticks.
#[derive(clap::ValueEnum, Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Mode {
    /// Every tick waits for all robots (bit-identical to `swarmseg sim`).
    #[default]
    Lockstep,
    /// The world ticks on the wall clock; a late action applies at the next tick.
    Realtime,
}

impl Mode {
    /// The value on the command line and in `summary.json`.
    pub fn as_str(self) -> &'static str {
        match self {
            Mode::Lockstep => "lockstep",
            Mode::Realtime => "realtime",
        }
    }
}

impl std::fmt::Display for Mode {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

/// The value of the engine's [`BodyFate`] on the command line.
pub fn fate_str(fate: BodyFate) -> &'static str {
    match fate {
        BodyFate::Stop => "stop",
        BodyFate::Remove => "remove",
    }
}

/// `--failed-body stop|remove`, parsed straight into the engine's [`BodyFate`]
/// (`#[arg(long, value_parser = cli::fate_parser(), default_value = "stop")]`).
pub fn fate_parser() -> impl clap::builder::TypedValueParser<Value = BodyFate> {
    use clap::builder::TypedValueParser as _;
    clap::builder::PossibleValuesParser::new(["stop", "remove"]).map(|s| match s.as_str() {
        "remove" => BodyFate::Remove,
        _ => BodyFate::Stop,
    })
}

/// The log filter without `RUST_LOG`: warnings, and the runtime's own notices (a bridge
/// took robots over).
pub const DEFAULT_LOG: &str = "warn,swarmseg_runtime=info";

/// Logging for a binary: `tracing` to stderr, level from `RUST_LOG` (default [`DEFAULT_LOG`]),
/// iceoryx2's own console logging lowered to errors.
pub fn init() {
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new(DEFAULT_LOG));
    let _ = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .try_init();
    swarmseg_ipc::quiet_logs();
}

/// Set by Ctrl-C (SIGINT), SIGTERM or SIGHUP; loops poll it between waits.
#[derive(Clone, Debug, Default)]
pub struct Interrupt(Arc<AtomicBool>);

impl Interrupt {
    /// A flag nobody but [`Interrupt::set`] raises (tests, library callers).
    pub fn new() -> Self {
        Self::default()
    }

    /// The process's flag, raised by the termination signals. Once per process.
    pub fn install() -> Result<Self, ctrlc::Error> {
        let flag = Self::new();
        let f = flag.clone();
        ctrlc::set_handler(move || f.set())?;
        Ok(flag)
    }

    pub fn set(&self) {
        self.0.store(true, Ordering::SeqCst);
    }

    pub fn is_set(&self) -> bool {
        self.0.load(Ordering::Relaxed)
    }
}

/// Send `sig` to `pid`: a child this process spawned and has not reaped, or a robot of this
/// run that announced its pid in its hello. Never anything found by name; pid 0 (unknown) is
/// never signalled.
pub fn signal(pid: u32, sig: libc::c_int) {
    if pid == 0 {
        return;
    }
    // SAFETY: kill(2) on a pid we own (see above); no memory is involved.
    unsafe {
        libc::kill(pid as libc::pid_t, sig);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;

    #[derive(Parser, Debug)]
    struct Args {
        #[arg(long, value_enum, default_value_t = Mode::Lockstep)]
        mode: Mode,
        #[arg(long, value_parser = fate_parser(), default_value = "stop")]
        failed_body: BodyFate,
    }

    #[test]
    fn mode_and_fate_parse_and_print_back() {
        let a = Args::try_parse_from(["x"]).unwrap();
        assert_eq!((a.mode, a.failed_body), (Mode::Lockstep, BodyFate::Stop));
        let a =
            Args::try_parse_from(["x", "--mode", "realtime", "--failed-body", "remove"]).unwrap();
        assert_eq!((a.mode, a.failed_body), (Mode::Realtime, BodyFate::Remove));
        assert_eq!(a.mode.as_str(), "realtime");
        assert_eq!(fate_str(a.failed_body), "remove");
        let e = Args::try_parse_from(["x", "--failed-body", "explode"]).unwrap_err();
        assert!(e.to_string().contains("stop, remove"), "{e}");
    }

    #[test]
    fn an_interrupt_flag_is_shared_by_its_clones() {
        let a = Interrupt::new();
        let b = a.clone();
        assert!(!b.is_set());
        a.set();
        assert!(b.is_set());
    }
}
