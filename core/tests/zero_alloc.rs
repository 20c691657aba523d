//! A whole plan (NWM configuration, analytic world model) performs zero heap allocations:
//! a counting global allocator sees no allocation between the start and the end of `plan`.
//!
//! Only the planning thread's allocations count: the flag that switches counting on is
//! thread-local. With a process-wide flag, one run on a loaded machine counted 4 allocations
//! during the plans that idle runs never showed; libtest's other threads, which allocate on
//! their own schedule, are the likely source.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]
#![allow(unsafe_code)]

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::sync::atomic::{AtomicUsize, Ordering};

use plan8_core::maskgit::RolloutScratch;
use plan8_core::selftest;

struct Counting;

thread_local! {
    // const-initialised, no destructor: reading it never allocates.
    static COUNTING: Cell<bool> = const { Cell::new(false) };
}
static ALLOCS: AtomicUsize = AtomicUsize::new(0);

/// Whether this thread is counting (false while its thread-locals are being torn down).
fn counting() -> bool {
    COUNTING.try_with(Cell::get).unwrap_or(false)
}

fn set_counting(on: bool) {
    COUNTING.with(|c| c.set(on));
}

// SAFETY: forwards every call to the system allocator unchanged; only counts.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        if counting() {
            ALLOCS.fetch_add(1, Ordering::SeqCst);
        }
        // SAFETY: same contract as the caller's.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: same contract as the caller's.
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        if counting() {
            ALLOCS.fetch_add(1, Ordering::SeqCst);
        }
        // SAFETY: same contract as the caller's.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

// One test in this file, so that nothing else runs on the counting thread.
#[test]
fn a_whole_plan_allocates_nothing() {
    // Guard the guard: an allocation while counting is seen.
    set_counting(true);
    let v = std::hint::black_box(vec![1u8; 64]);
    set_counting(false);
    drop(v);
    assert!(
        ALLOCS.swap(0, Ordering::SeqCst) > 0,
        "the counting allocator must see a Vec"
    );

    // Everything the plan needs is created up front, as a board would at start-up.
    let mut planner = selftest::planner().unwrap();
    let mut model = selftest::model::<240>();
    let mut scratch = RolloutScratch::boxed();
    // Two plans: nothing is lazily allocated on the first call either.
    set_counting(true);
    let first = selftest::reference_plan(&mut planner, &mut model, &mut scratch);
    let second = selftest::reference_plan(&mut planner, &mut model, &mut scratch);
    set_counting(false);
    let n = ALLOCS.load(Ordering::SeqCst);
    let (first, second) = (first.unwrap(), second.unwrap());
    assert_eq!(first, second);
    assert_eq!(first.model_calls, 32);
    assert_eq!(n, 0, "two plans made {n} heap allocations");
}
