//! The watchdog every test that spawns a process puts on it (shared by the tests of several
//! packages: `#[path]`-included).

use std::process::{Child, ExitStatus};
use std::time::{Duration, Instant};

/// Wait for `child` at most `secs`; on timeout kill it (by its pid) and panic.
pub fn wait_with_watchdog(child: &mut Child, secs: u64) -> ExitStatus {
    let deadline = Instant::now() + Duration::from_secs(secs);
    loop {
        if let Some(st) = child.try_wait().unwrap() {
            return st;
        }
        if Instant::now() > deadline {
            let _ = child.kill();
            let _ = child.wait();
            panic!(
                "watchdog: child {} still running after {secs} s",
                child.id()
            );
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}
