//! # swarmseg-ipc
//!
//! The only crate that names iceoryx2. It carries observations from the world process to each
//! robot process and actions back, over shared memory.
//!
//! Design decision: one observation service *per robot* (1 publisher, 1 subscriber) with its own
//! `wake` event, one shared action service (N publishers, 1 subscriber) with one `done` event
//! (N notifiers, 1 listener). A shared
//! observation service would hand every robot all N observations per tick (N² deliveries);
//! per-robot action services would make the world wait on N listeners. Every service is sized
//! from the scenario (the iceoryx2 defaults of 2 publishers, 8 subscribers and 20 nodes cannot
//! hold a swarm), and every name lives under the run's own prefix, so parallel runs and
//! parallel tests never meet. See `docs/protocol.md`.

pub mod bell;
pub mod bridge;
pub mod inject;
pub mod live;
pub mod registry;
pub mod remote;
pub mod robot;
pub mod services;
pub mod wire;
pub mod world;

/// The one error type of the transport.
#[derive(Debug, thiserror::Error)]
pub enum IpcError {
    #[error("iceoryx2 {what}: {detail}")]
    Iceoryx { what: &'static str, detail: String },
    #[error("run registry {path}: {detail}")]
    Registry {
        path: std::path::PathBuf,
        detail: String,
    },
    #[error("timed out after {seconds:.1} s waiting for {what}")]
    Timeout { what: String, seconds: f64 },
    #[error("the world process (pid {0}) is gone")]
    WorldGone(u32),
    #[error("interrupted")]
    Interrupted,
    #[error("malformed payload: {0}")]
    Malformed(String),
}

/// Map any iceoryx2 error into [`IpcError::Iceoryx`].
macro_rules! ice {
    ($e:expr, $what:expr) => {
        $e.map_err(|e| $crate::IpcError::Iceoryx {
            what: $what,
            detail: format!("{e:?}"),
        })
    };
}
pub(crate) use ice;

/// This machine's monotonic clock (CLOCK_MONOTONIC, the clock of `std::time::Instant`), in
/// nanoseconds: one clock for every process of the machine, so a robot's stamp and the world's
/// deadline compare.
pub fn monotonic_ns() -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: clock_gettime writes the timespec we own; CLOCK_MONOTONIC always exists.
    unsafe {
        libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts);
    }
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

/// Which of many processes have ended, asked of the kernel with one `poll` over pidfds
/// (Linux ≥ 5.3) instead of reading `/proc/<pid>/stat` process by process.
///
/// The world asks it, each tick, about every robot whose action is missing: in real time
/// under load that is hundreds of robots a tick, and three syscalls and the kernel's
/// formatting of a stat line each cost the world ~1.5 ms of a 20 ms tick at 500 robots
/// (`perf record -a` of `swarmseg run --mode realtime`, docs/benchmarks.md), which made it
/// later still. A pidfd is opened when the watch is made, so it keeps naming that process
/// even if the pid is reused later; a zombie counts as ended (its pidfd is readable), a
/// stopped process as alive. Where a pidfd cannot be had (an old kernel, no file
/// descriptors left) that process is asked through [`pid_alive`].
#[derive(Debug)]
pub struct ProcessWatch {
    /// pid (0: not watched, never ended) and its pidfd (-1: ask /proc), per index.
    procs: Vec<(u32, i32)>,
    /// Indices known to have ended (sticky).
    ended: Vec<bool>,
    /// Scratch of [`ProcessWatch::poll`]: the indices asked by pidfd, and their pollfds.
    asked: Vec<usize>,
    fds: Vec<libc::pollfd>,
}

impl ProcessWatch {
    /// Watch `pids` (0 = nobody: such an index never ends).
    pub fn new(pids: &[u32]) -> Self {
        let mut ended = vec![false; pids.len()];
        let procs = pids
            .iter()
            .enumerate()
            .map(|(i, &pid)| {
                if pid == 0 {
                    return (0, -1);
                }
                // SAFETY: pidfd_open takes a pid and flags and returns a new fd or -1.
                let fd = unsafe { libc::syscall(libc::SYS_pidfd_open, pid as libc::pid_t, 0) };
                if fd >= 0 {
                    (pid, fd as i32)
                } else {
                    if std::io::Error::last_os_error().raw_os_error() == Some(libc::ESRCH) {
                        ended[i] = true;
                    }
                    (pid, -1)
                }
            })
            .collect();
        Self {
            procs,
            ended,
            asked: Vec::new(),
            fds: Vec::new(),
        }
    }

    /// Has the process of index `i` ended? (Known from an earlier [`ProcessWatch::poll`].)
    pub fn ended(&self, i: usize) -> bool {
        self.ended[i]
    }

    /// Ask about the processes of `indices` at once (one `poll`, no waiting); afterwards
    /// [`ProcessWatch::ended`] answers for them.
    pub fn poll(&mut self, indices: impl IntoIterator<Item = usize>) {
        self.asked.clear();
        self.fds.clear();
        for i in indices {
            let (pid, fd) = self.procs[i];
            if pid == 0 || self.ended[i] {
                continue;
            }
            if fd < 0 {
                self.ended[i] = !pid_alive(pid);
                continue;
            }
            self.asked.push(i);
            self.fds.push(libc::pollfd {
                fd,
                events: libc::POLLIN,
                revents: 0,
            });
        }
        if self.fds.is_empty() {
            return;
        }
        // SAFETY: `fds` is a live array of `fds.len()` pollfds; timeout 0 never blocks.
        let r = unsafe { libc::poll(self.fds.as_mut_ptr(), self.fds.len() as libc::nfds_t, 0) };
        for (&i, pfd) in self.asked.iter().zip(&self.fds) {
            if r < 0 {
                // poll itself failed (EINTR, ENOMEM): ask /proc as before
                self.ended[i] = !pid_alive(self.procs[i].0);
            } else if pfd.revents & (libc::POLLIN | libc::POLLHUP | libc::POLLERR) != 0 {
                self.ended[i] = true;
            }
        }
    }
}

impl Drop for ProcessWatch {
    fn drop(&mut self) {
        for &(_, fd) in &self.procs {
            if fd >= 0 {
                // SAFETY: the fd was opened by this watch and is closed once.
                unsafe { libc::close(fd) };
            }
        }
    }
}

/// Is process `pid` alive (and not a zombie)?
pub fn pid_alive(pid: u32) -> bool {
    match std::fs::read_to_string(format!("/proc/{pid}/stat")) {
        Ok(s) => {
            // the state is the field after the ")" that closes the command name
            let state = s
                .rsplit_once(')')
                .and_then(|(_, rest)| rest.trim_start().chars().next());
            !matches!(state, Some('Z') | Some('X') | None)
        }
        Err(_) => false,
    }
}

/// Lower iceoryx2's own console logging to errors (it logs at Info by default).
pub fn quiet_logs() {
    iceoryx2::prelude::set_log_level(iceoryx2::prelude::LogLevel::Error);
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::process::Command;

    /// A child: running, stopped (alive), killed but not reaped (a zombie: ended), and a pid
    /// of nobody; asked at once, as the world asks about its late robots.
    #[test]
    fn process_watch_tells_ended_from_stopped_and_running() {
        let mut a = Command::new("sleep").arg("30").spawn().expect("sleep");
        let mut b = Command::new("sleep").arg("30").spawn().expect("sleep");
        let (pa, pb) = (a.id(), b.id());
        let mut w = ProcessWatch::new(&[pa, pb, 0]);
        w.poll([0, 1, 2]);
        assert!(!w.ended(0) && !w.ended(1) && !w.ended(2));
        // SAFETY: signals to our own children, by pid
        unsafe {
            libc::kill(pa as libc::pid_t, libc::SIGSTOP);
            libc::kill(pb as libc::pid_t, libc::SIGKILL);
        }
        // the zombie's pidfd turns readable once the kernel has ended it
        let t = std::time::Instant::now();
        while !w.ended(1) && t.elapsed() < std::time::Duration::from_secs(10) {
            w.poll([0, 1, 2]);
            std::thread::sleep(std::time::Duration::from_millis(5));
        }
        assert!(w.ended(1), "a killed, unreaped child has ended");
        assert!(!w.ended(0), "a stopped child is alive");
        assert!(!w.ended(2), "index without a pid never ends");
        assert!(!pid_alive(pb), "/proc agrees");
        // SAFETY: as above
        unsafe { libc::kill(pa as libc::pid_t, libc::SIGKILL) };
        a.wait().expect("reap a");
        b.wait().expect("reap b");
        // a pid that has already gone when the watch is made
        let mut w2 = ProcessWatch::new(&[pa]);
        w2.poll([0]);
        assert!(w2.ended(0));
    }
}
