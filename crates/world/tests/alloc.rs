//! The engine allocates nothing per tick in the steady state (issue: "no allocation per tick").
//! A counting global allocator watches 1,000 ticks of radial Scenario 2 after a warm-up.

use std::alloc::{GlobalAlloc, Layout, System};

struct Counting;

thread_local! {
    // per thread, so that tests running in parallel do not count each other's allocations
    static ALLOCS: std::cell::Cell<u64> = const { std::cell::Cell::new(0) };
}

fn count() {
    let _ = ALLOCS.try_with(|c| c.set(c.get() + 1));
}

fn allocs() -> u64 {
    ALLOCS.with(|c| c.get())
}

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        count();
        // SAFETY: forwarded to the system allocator with the caller's layout.
        unsafe { System.alloc(l) }
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        // SAFETY: p was allocated by System with layout l.
        unsafe { System.dealloc(p, l) }
    }
    unsafe fn realloc(&self, p: *mut u8, l: Layout, n: usize) -> *mut u8 {
        count();
        // SAFETY: forwarded to the system allocator.
        unsafe { System.realloc(p, l, n) }
    }
}

#[global_allocator]
static A: Counting = Counting;

/// Allocations during 1,000 ticks of `step`, after 3,000 ticks of warm-up.
fn steady_allocations(mut step: impl FnMut()) -> u64 {
    for _ in 0..3_000 {
        step();
    }
    let before = allocs();
    for _ in 0..1_000 {
        step();
    }
    allocs() - before
}

/// The default (radial) scenario with groups of `sizes`, long enough for the warm-up.
fn radial(sizes: Vec<u32>) -> swarmseg_world::sim::Sim<swarmseg_control::radial::Radial> {
    let mut f = swarmseg_world::scenario::ScenarioFile::default_scenario();
    f.groups.sizes = sizes;
    f.steps = 10_000;
    swarmseg_world::sim::Sim::new(f.validate().unwrap())
}

#[test]
fn steady_state_ticks_allocate_nothing() {
    let mut sim = radial(vec![10; 5]);
    let during = steady_allocations(|| {
        sim.step(None).unwrap();
    });
    assert_eq!(
        during, 0,
        "{during} allocations in 1,000 steady-state ticks"
    );
}

#[test]
fn steady_state_curve_ticks_allocate_nothing() {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../examples/curve-a.toml");
    let mut f = swarmseg_world::scenario::ScenarioFile::load(&path).unwrap();
    f.steps = 10_000;
    let mut sim = swarmseg_world::sim::Sim::<swarmseg_control::curve::CurveController>::new(
        f.validate().unwrap(),
    );
    let during = steady_allocations(|| {
        sim.step(None).unwrap();
    });
    assert_eq!(
        during, 0,
        "{during} allocations in 1,000 steady-state ticks"
    );
}

/// 80 groups (more than the Groß error's stack array of 64 counts): its unsegregated ticks
/// count the groups in a reused buffer, not a fresh vector each tick.
#[test]
fn steady_state_ticks_of_many_groups_allocate_nothing() {
    let mut sim = radial(vec![2; 80]);
    let mut unsegregated = 0;
    let during = steady_allocations(|| {
        let m = sim.step(None).unwrap();
        unsegregated += u32::from(!m.segregation.segregated());
    });
    assert!(unsegregated > 0, "the test needs unsegregated ticks");
    assert_eq!(
        during, 0,
        "{during} allocations in 1,000 steady-state ticks"
    );
}
