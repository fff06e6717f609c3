//! The run's doorbell: the wake-ups of a tick as futex words in one shared-memory file, beside
//! the iceoryx2 services that carry the samples (docs/protocol.md, "Wake-ups").
//!
//! Up to protocol 6 every wake-up was an iceoryx2 event: the world notified robot i's
//! `wake/<i>` event after publishing its observation and each robot notified the shared
//! `done` event after publishing its action — two unix-datagram `sendto`s, two `recvfrom`s and
//! two scheduler hand-offs per robot and tick, 7.7–8.7 µs per robot at N = 100 before any
//! work was done (docs/benchmarks.md, "The floor of a lockstep tick"). The bell keeps the
//! hand-offs and drops the sockets:
//!
//! - **world → robot i**: the world bumps robot i's word and issues one `FUTEX_WAKE` on it,
//!   right after publishing robot i's observation (so robot i starts while the world still
//!   publishes the others'); robot i sleeps in `FUTEX_WAIT` on its word.
//! - **robots → world**: every answer (action, hello, bridge report, uplink batch) bumps the
//!   `rung` word; the world sleeps in `FUTEX_WAIT` on `rung`. It is woken only when it sleeps
//!   (`waiting`), and in lockstep only by the *last* robot a tick waits for: the world sets
//!   the countdown `remaining` to the number of observations it published, each robot's answer
//!   takes one off, the one that takes it to zero wakes the world. In real time the countdown
//!   is off and every answer wakes a sleeping world (it times the answers as they come).
//!
//! Why not a futex word inside an iceoryx2 segment: a subscriber maps its publisher's data
//! segment read-only, and the countdown is written by every robot; iceoryx2 0.10 has no
//! segment that N processes map read-write. The file lives in `/dev/shm` under the run's
//! iceoryx2 prefix (`<prefix>bell`), mode 0600, so `swarmseg clean` and the world's own clean
//! up remove it with the run's other files.
//!
//! A process that can open the file (only the run's user can) can make the world or a robot
//! wake early or late — never read or forge a sample: the samples and their checks
//! (docs/protocol.md, "Trust") are unchanged.

use crate::IpcError;
use std::path::PathBuf;
use std::sync::atomic::{AtomicI32, AtomicU32, AtomicU64, Ordering};
use std::time::Duration;

/// The first 8 bytes of a bell file: its layout, so a robot of another build refuses it.
const MAGIC: u64 = u64::from_le_bytes(*b"sgbell01");
/// The countdown while the world is still publishing: no robot's answer can take it to zero.
const HOLD: i32 = i32::MAX / 2;
/// Bytes of the header and of each robot's word (one cache line each: the world writes word
/// i while robot i reads it, and the robots write `rung` and `remaining`).
const LINE: usize = 64;

#[repr(C)]
struct Head {
    magic: AtomicU64,
    robots: AtomicU32,
    /// Set by `stop_all`: every robot exits at its next wake-up.
    stop: AtomicU32,
    /// Bumped by everything that answers the world.
    rung: AtomicU32,
    /// The world is (about to be) asleep on `rung`.
    waiting: AtomicU32,
    /// Answers the world still waits for in this tick or round (lockstep).
    remaining: AtomicI32,
}

const _: () = assert!(std::mem::size_of::<Head>() <= LINE);

/// How long [`Bell::open`] waits for a bell that is not there yet.
pub const OPEN_PATIENCE: Duration = Duration::from_secs(10);

enum Opening {
    /// Not there, or not finished: try again.
    NotYet(IpcError),
    Failed(IpcError),
}

/// A mapping of a run's bell file.
pub struct Bell {
    base: *mut u8,
    len: usize,
    robots: u32,
    /// The file, when this process created it (it unlinks it on drop).
    owned: Option<PathBuf>,
    /// The last `rung` the world side saw (its waits are relative to it).
    seen: AtomicU32,
}

// SAFETY: the mapping is shared memory accessed only through atomics; the pointer stays
// valid until `drop` unmaps it.
unsafe impl Send for Bell {}
// SAFETY: as above: every access is an atomic operation.
unsafe impl Sync for Bell {}

impl std::fmt::Debug for Bell {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Bell")
            .field("robots", &self.robots)
            .field("owned", &self.owned)
            .finish()
    }
}

/// Where run `prefix`'s bell lives.
pub fn path(prefix: &str) -> PathBuf {
    PathBuf::from(format!("/dev/shm/{prefix}bell"))
}

fn os_error(what: &str, path: &std::path::Path) -> IpcError {
    IpcError::Iceoryx {
        what: "bell",
        detail: format!(
            "{what} {}: {}",
            path.display(),
            std::io::Error::last_os_error()
        ),
    }
}

impl Bell {
    /// Create run `prefix`'s bell for `robots` robots (the world, or a host's gateway). An
    /// existing file is an error: another run of this prefix is alive or was not cleaned.
    pub fn create(prefix: &str, robots: u32) -> Result<Self, IpcError> {
        let path = path(prefix);
        let len = LINE * (1 + robots as usize);
        let c = std::ffi::CString::new(path.as_os_str().as_encoded_bytes())
            .map_err(|_| os_error("a NUL in the path", &path))?;
        // SAFETY: plain open/ftruncate of a new file; the descriptor is closed below.
        let fd = unsafe {
            libc::open(
                c.as_ptr(),
                libc::O_RDWR | libc::O_CREAT | libc::O_EXCL | libc::O_CLOEXEC,
                0o600,
            )
        };
        if fd < 0 {
            return Err(os_error("create", &path));
        }
        // SAFETY: fd is ours and open for writing.
        if unsafe { libc::ftruncate(fd, len as libc::off_t) } != 0 {
            let e = os_error("size", &path);
            // SAFETY: fd is ours; the file is ours to remove.
            unsafe { libc::close(fd) };
            let _ = std::fs::remove_file(&path);
            return Err(e);
        }
        let bell = Self::map(fd, len, &path, robots, Some(path.clone()));
        let bell = match bell {
            Ok(b) => b,
            Err(e) => {
                let _ = std::fs::remove_file(&path);
                return Err(e);
            }
        };
        let h = bell.head();
        h.robots.store(robots, Ordering::Relaxed);
        // the magic last: a robot that sees it sees the rest
        h.magic.store(MAGIC, Ordering::Release);
        Ok(bell)
    }

    /// Open run `prefix`'s bell (a robot, bridge, tool or the uplink), made for `robots`. A
    /// bell that is not there yet, or is being made, is waited for up to [`OPEN_PATIENCE`]:
    /// a bridge may attach while the world still starts.
    pub fn open(prefix: &str, robots: u32) -> Result<Self, IpcError> {
        let t0 = std::time::Instant::now();
        loop {
            match Self::try_open(prefix, robots) {
                Err(Opening::NotYet(_)) if t0.elapsed() < OPEN_PATIENCE => {
                    std::thread::sleep(Duration::from_millis(10));
                }
                Err(Opening::NotYet(e) | Opening::Failed(e)) => return Err(e),
                Ok(b) => return Ok(b),
            }
        }
    }

    fn try_open(prefix: &str, robots: u32) -> Result<Self, Opening> {
        let path = path(prefix);
        let c = std::ffi::CString::new(path.as_os_str().as_encoded_bytes())
            .map_err(|_| Opening::Failed(os_error("a NUL in the path", &path)))?;
        // SAFETY: plain open of an existing file; closed by `map`.
        let fd = unsafe { libc::open(c.as_ptr(), libc::O_RDWR | libc::O_CLOEXEC) };
        if fd < 0 {
            let e = os_error("open", &path);
            return Err(
                if std::io::Error::last_os_error().raw_os_error() == Some(libc::ENOENT) {
                    Opening::NotYet(e)
                } else {
                    Opening::Failed(e)
                },
            );
        }
        let len = LINE * (1 + robots as usize);
        // SAFETY: fstat into a zeroed struct of the right type.
        let size = unsafe {
            let mut st: libc::stat = std::mem::zeroed();
            if libc::fstat(fd, &mut st) != 0 {
                let e = os_error("stat", &path);
                libc::close(fd);
                return Err(Opening::Failed(e));
            }
            st.st_size as usize
        };
        if size != len {
            // SAFETY: fd is ours.
            unsafe { libc::close(fd) };
            let e = IpcError::Malformed(format!(
                "{} holds {size} bytes, a bell of {robots} robots {len}: another build or run",
                path.display()
            ));
            // size 0: the world made the file and has not sized it yet
            return Err(if size == 0 {
                Opening::NotYet(e)
            } else {
                Opening::Failed(e)
            });
        }
        let bell = Self::map(fd, len, &path, robots, None).map_err(Opening::Failed)?;
        let h = bell.head();
        match h.magic.load(Ordering::Acquire) {
            0 => Err(Opening::NotYet(IpcError::Malformed(format!(
                "{} was never finished by its world",
                path.display()
            )))),
            MAGIC if h.robots.load(Ordering::Relaxed) == robots => Ok(bell),
            _ => Err(Opening::Failed(IpcError::Malformed(format!(
                "{} is not a bell of this build for {robots} robots",
                path.display()
            )))),
        }
    }

    fn map(
        fd: libc::c_int,
        len: usize,
        path: &std::path::Path,
        robots: u32,
        owned: Option<PathBuf>,
    ) -> Result<Self, IpcError> {
        // SAFETY: a shared read-write mapping of `len` bytes of a file of that size; fd is
        // closed right after (the mapping keeps the file).
        let p = unsafe {
            let p = libc::mmap(
                std::ptr::null_mut(),
                len,
                libc::PROT_READ | libc::PROT_WRITE,
                libc::MAP_SHARED,
                fd,
                0,
            );
            libc::close(fd);
            p
        };
        if p == libc::MAP_FAILED {
            return Err(os_error("map", path));
        }
        Ok(Self {
            base: p.cast(),
            len,
            robots,
            owned,
            seen: AtomicU32::new(0),
        })
    }

    fn head(&self) -> &Head {
        // SAFETY: the mapping starts with a `Head` (page-aligned, zero-initialised by
        // ftruncate: every field is an atomic integer, valid at zero).
        unsafe { &*(self.base as *const Head) }
    }

    fn word(&self, robot: u32) -> &AtomicU32 {
        assert!(robot < self.robots, "robot {robot} of {}", self.robots);
        // SAFETY: line `1 + robot` lies inside the mapping (len = LINE · (1 + robots)) and
        // is 64-byte aligned.
        unsafe { &*(self.base.add(LINE * (1 + robot as usize)) as *const AtomicU32) }
    }

    // ---- the world's side -------------------------------------------------------------

    /// Before publishing a tick's (or round's) observations: in lockstep (`countdown`) no
    /// answer may wake the world until [`Bell::publishing_done`] says how many to wait for;
    /// otherwise every answer wakes a sleeping world.
    pub fn publishing(&self, countdown: bool) {
        let h = self.head();
        h.remaining
            .store(if countdown { HOLD } else { 0 }, Ordering::SeqCst);
    }

    /// After publishing `sent` observations (lockstep): the last of their robots to answer
    /// wakes the world.
    pub fn publishing_done(&self, sent: u32) {
        let h = self.head();
        if h.remaining.load(Ordering::Relaxed) >= HOLD / 2 {
            h.remaining
                .fetch_sub(HOLD - sent.min(HOLD as u32) as i32, Ordering::SeqCst);
        }
    }

    /// Answers still expected in this tick or round (lockstep; 0 when all came, or when the
    /// countdown is off).
    pub fn outstanding(&self) -> u32 {
        self.head().remaining.load(Ordering::SeqCst).max(0) as u32
    }

    /// Wake robot `robot` (its observation, or a stop, is published).
    pub fn wake(&self, robot: u32) {
        let w = self.word(robot);
        w.fetch_add(1, Ordering::Release);
        futex_wake(w);
    }

    /// Every robot exits at its next wake-up; wake them all.
    pub fn stop_all(&self) {
        self.head().stop.store(1, Ordering::SeqCst);
        for r in 0..self.robots {
            self.wake(r);
        }
    }

    /// Sleep until something answered since the last call (or `timeout`, at most 100 ms);
    /// true if something did. Returns at once when something already had. A signal ends
    /// the sleep early (the caller checks its flags).
    pub fn wait(&self, timeout: Duration) -> bool {
        let h = self.head();
        let seen = self.seen.load(Ordering::Relaxed);
        let now = h.rung.load(Ordering::SeqCst);
        if now != seen {
            self.seen.store(now, Ordering::Relaxed);
            return true;
        }
        if timeout.is_zero() {
            return false;
        }
        h.waiting.store(1, Ordering::SeqCst);
        // an answer between the load above and this store saw `waiting` at 0 and did not
        // wake: it moved `rung`, so FUTEX_WAIT returns at once
        futex_wait(&h.rung, seen, timeout.min(Duration::from_millis(100)));
        h.waiting.store(0, Ordering::SeqCst);
        let now = h.rung.load(Ordering::SeqCst);
        self.seen.store(now, Ordering::Relaxed);
        now != seen
    }

    // ---- the answering side -------------------------------------------------------------

    /// A robot's answer to its observation is published: take one off the countdown and
    /// wake the world if it was the last (or the countdown is off) and the world sleeps.
    pub fn answered(&self) {
        let h = self.head();
        h.rung.fetch_add(1, Ordering::SeqCst);
        let before = h.remaining.fetch_sub(1, Ordering::SeqCst);
        if before <= 1 {
            if before < -(1 << 24) {
                // the countdown is off and nobody resets it: keep it far from wrapping
                h.remaining.store(0, Ordering::SeqCst);
            }
            if h.waiting.load(Ordering::SeqCst) != 0 {
                futex_wake(&h.rung);
            }
        }
    }

    /// Anything else for the world is published (a hello, a bridge's report or claim, an
    /// uplink batch, a tool's sample): wake the world if it sleeps.
    pub fn ring(&self) {
        let h = self.head();
        h.rung.fetch_add(1, Ordering::SeqCst);
        if h.waiting.load(Ordering::SeqCst) != 0 {
            futex_wake(&h.rung);
        }
    }

    // ---- a robot's side ---------------------------------------------------------------------

    /// Robot `robot`'s word now: pass it to [`Bell::sleep`] as what was already seen.
    pub fn robot_word(&self, robot: u32) -> u32 {
        self.word(robot).load(Ordering::Acquire)
    }

    /// Robot `robot` sleeps until its word moves past `seen` (or `timeout`); returns (the
    /// word now, whether it moved, whether the world said stop).
    pub fn sleep(&self, robot: u32, seen: u32, timeout: Duration) -> (u32, bool, bool) {
        let w = self.word(robot);
        let mut now = w.load(Ordering::Acquire);
        if now == seen {
            futex_wait(w, seen, timeout);
            now = w.load(Ordering::Acquire);
        }
        let stop = self.head().stop.load(Ordering::Acquire) != 0;
        (now, now != seen, stop)
    }
}

impl Drop for Bell {
    fn drop(&mut self) {
        // SAFETY: unmapping our own mapping once; nothing refers to it after drop.
        unsafe {
            libc::munmap(self.base.cast(), self.len);
        }
        if let Some(p) = &self.owned {
            let _ = std::fs::remove_file(p);
        }
    }
}

/// FUTEX_WAIT on `word` while it holds `expected`, for at most `timeout`. Not the private
/// variant: the word is shared between processes. (Public for the floor bench's one-word
/// path.)
pub fn futex_wait(word: &AtomicU32, expected: u32, timeout: Duration) {
    let ts = libc::timespec {
        tv_sec: timeout.as_secs() as libc::time_t,
        tv_nsec: timeout.subsec_nanos() as libc::c_long,
    };
    // SAFETY: `word` is a valid, aligned u32 of a shared mapping that outlives the call;
    // FUTEX_WAIT only reads it. Its outcome (woken, timed out, value changed, interrupted)
    // is read off the word by the caller.
    unsafe {
        libc::syscall(
            libc::SYS_futex,
            word.as_ptr(),
            libc::FUTEX_WAIT,
            expected,
            &ts as *const libc::timespec,
        );
    }
}

/// FUTEX_WAKE every sleeper on `word`.
pub fn futex_wake(word: &AtomicU32) {
    // SAFETY: as in `futex_wait`; FUTEX_WAKE does not touch the word's value.
    unsafe {
        libc::syscall(libc::SYS_futex, word.as_ptr(), libc::FUTEX_WAKE, i32::MAX);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::time::Instant;

    fn prefix(tag: &str) -> String {
        format!("bt{}_{tag}_", std::process::id())
    }

    #[test]
    fn a_robot_sleeps_until_the_world_wakes_it_and_sees_stop() {
        let p = prefix("wake");
        let world = Bell::create(&p, 3).unwrap();
        let robot = Bell::open(&p, 3).unwrap();
        let seen = robot.robot_word(2);
        let t = std::thread::spawn(move || {
            let (w, moved, stop) = robot.sleep(2, seen, Duration::from_secs(10));
            assert!(moved && !stop);
            let (_, moved, stop) = robot.sleep(2, w, Duration::from_secs(10));
            (moved, stop)
        });
        std::thread::sleep(Duration::from_millis(20));
        world.wake(2);
        std::thread::sleep(Duration::from_millis(20));
        world.stop_all();
        assert_eq!(t.join().unwrap(), (true, true));
    }

    #[test]
    fn in_lockstep_only_the_last_answer_wakes_the_world() {
        let p = prefix("count");
        let world = Bell::create(&p, 4).unwrap();
        let robots = Bell::open(&p, 4).unwrap();
        world.publishing(true);
        robots.answered(); // an answer while the world still publishes
        world.publishing_done(3);
        assert!(world.wait(Duration::ZERO), "the early answer moved rung");
        assert_eq!(world.head().remaining.load(Ordering::SeqCst), 2);
        let t = std::thread::spawn(move || {
            std::thread::sleep(Duration::from_millis(30));
            robots.answered();
            std::thread::sleep(Duration::from_millis(30));
            robots.answered(); // the last: wakes the world
            robots
        });
        // one sleep, through the first of the two answers, until the last one
        assert!(world.wait(Duration::from_secs(5)));
        assert_eq!(world.head().remaining.load(Ordering::SeqCst), 0);
        drop(t.join().unwrap());
    }

    #[test]
    fn a_ring_wakes_a_sleeping_world_and_a_quiet_bell_times_out() {
        let p = prefix("ring");
        let world = Bell::create(&p, 1).unwrap();
        let other = Bell::open(&p, 1).unwrap();
        let t0 = Instant::now();
        assert!(!world.wait(Duration::from_millis(20)));
        assert!(t0.elapsed() >= Duration::from_millis(15));
        let t = std::thread::spawn(move || {
            std::thread::sleep(Duration::from_millis(20));
            other.ring();
        });
        assert!(world.wait(Duration::from_secs(5)));
        t.join().unwrap();
    }

    #[test]
    fn the_file_is_the_creators_refused_twice_and_removed_on_drop() {
        let p = prefix("file");
        let world = Bell::create(&p, 2).unwrap();
        assert!(Bell::create(&p, 2).is_err(), "a second world of the prefix");
        let e = Bell::open(&p, 5).unwrap_err().to_string();
        assert!(e.contains("5 robots"), "{e}");
        use std::os::unix::fs::PermissionsExt;
        let mode = std::fs::metadata(path(&p)).unwrap().permissions().mode();
        assert_eq!(mode & 0o777, 0o600);
        drop(world);
        assert!(!path(&p).exists());
        assert!(matches!(Bell::try_open(&p, 2), Err(Opening::NotYet(_))));
    }
}
