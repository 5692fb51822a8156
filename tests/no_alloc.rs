//! The simulator's inner loop allocates nothing: after warm-up, stepping an environment (world,
//! sensor, intrusion bookkeeping) and the ORCA robot policy performs zero heap allocations.
//! Its own test binary, because it installs a counting global allocator.

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicUsize, Ordering};

use bnbrl::config::{Config, Scenario};
use bnbrl::eval::runner::EpisodeRunner;
use bnbrl::policy;

struct Counting;

static ALLOCATIONS: AtomicUsize = AtomicUsize::new(0);

thread_local! {
    /// Only the measured thread counts: the test harness's own threads allocate whenever they
    /// like (on a loaded machine, during the measurement).
    static COUNTING: std::cell::Cell<bool> = const { std::cell::Cell::new(false) };
}

fn count() {
    if COUNTING.with(|c| c.get()) {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
    }
}

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        count();
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        count();
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

#[test]
fn stepping_episodes_allocates_nothing_after_warm_up() {
    let config = Config::default();
    let mut runner = EpisodeRunner::new(&config, Scenario::Blink, false);
    let mut orca = policy::build(&config).unwrap();
    // Warm-up: buffers grow to the crowd size once.
    for seed in 0..3 {
        runner.run(orca.as_mut(), 0, seed);
    }
    let mut steps = 0;
    COUNTING.with(|c| c.set(true));
    for seed in 3..13 {
        let result = runner.run(orca.as_mut(), 0, seed);
        steps += result.steps;
    }
    COUNTING.with(|c| c.set(false));
    let allocations = ALLOCATIONS.load(Ordering::Relaxed);
    assert!(steps > 100, "the episodes were too short to mean anything");
    assert_eq!(allocations, 0, "{allocations} allocations in {steps} steps");
}

#[test]
fn shielded_episodes_allocate_nothing_after_warm_up() {
    let mut config = Config::default();
    config.shield.enabled = true;
    let mut runner = EpisodeRunner::new(&config, Scenario::Blink, false);
    let mut orca = policy::build(&config).unwrap();
    for seed in 0..3 {
        runner.run(orca.as_mut(), 0, seed);
    }
    let (mut steps, mut shielded) = (0, 0);
    COUNTING.with(|c| c.set(true));
    for seed in 3..13 {
        let result = runner.run(orca.as_mut(), 0, seed);
        steps += result.steps;
        shielded += result.shield.map_or(0, |t| t.changed_steps);
    }
    COUNTING.with(|c| c.set(false));
    let allocations = ALLOCATIONS.load(Ordering::Relaxed);
    assert!(
        steps > 100 && shielded > 0,
        "{steps} steps, {shielded} shielded"
    );
    assert_eq!(allocations, 0, "{allocations} allocations in {steps} steps");
}

#[test]
fn stress_scenarios_allocate_nothing_after_warm_up() {
    let config = Config::default();
    // The crowd scenario is a larger world: warm-up grows its buffers like any other.
    for scenario in [
        Scenario::Crowd,
        Scenario::Fast,
        Scenario::Reactive,
        Scenario::Noisy,
        Scenario::Occlusion,
    ] {
        let mut runner = EpisodeRunner::new(&config, scenario, false);
        let mut orca = policy::build(&scenario.apply(&config)).unwrap();
        for seed in 0..3 {
            runner.run(orca.as_mut(), 0, seed);
        }
        let mut steps = 0;
        let before = ALLOCATIONS.load(Ordering::Relaxed);
        COUNTING.with(|c| c.set(true));
        for seed in 3..8 {
            steps += runner.run(orca.as_mut(), 0, seed).steps;
        }
        COUNTING.with(|c| c.set(false));
        let allocations = ALLOCATIONS.load(Ordering::Relaxed) - before;
        assert!(steps > 50, "{scenario:?}: only {steps} steps");
        assert_eq!(
            allocations, 0,
            "{scenario:?}: {allocations} allocations in {steps} steps"
        );
    }
}
