//! Lane threads that live as long as their model: each parks between jobs, and the caller
//! waits for its lane's share spinning.
//!
//! Why not a scoped thread per call, as before session 23 (measured; `docs/performance.md`,
//! sessions 19, 22 and 23): a plan hands work to the other lane about a hundred times. In a
//! process that loads only the world model (the planner board's, and `bench-plan --inputs`),
//! a scoped thread per call made most processes plan 1.7× slower than the rest (NWM
//! configuration, 2-vCPU AMD EPYC: medians 103–108 ms in four of five processes, 63 in the
//! fifth); with these threads all five planned in 60–62 ms, and as fast as the scoped threads
//! where those were fast. A lane thread that spins before it parks was slower (session 22:
//! 1.4× for a 5 ms spin, no faster for 50 µs; today, 64–70 ms against 60–62 for parking at
//! once), presumably because the spinning vCPU is taken from the one doing the work; a rayon
//! pool woke no faster (session 19).
//!
//! The jobs borrow the caller's data: [`LanePool::join`] does not return (nor unwind) before
//! the lane thread has finished the job, which is what makes handing it a borrowed closure
//! sound.

use std::panic::{AssertUnwindSafe, catch_unwind};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex, PoisonError};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// How long the caller spins for its lane's share before it yields its time slice between
/// checks. The shares of one call take about the same time, so the wait is short.
const CALLER_SPIN: Duration = Duration::from_millis(5);

/// A job's closure with its lifetime erased; only [`LanePool::join`] makes one, and it waits
/// for the job to finish before the closure can go out of scope.
struct Job(*mut (dyn FnMut() + Send + 'static));

// SAFETY: the closure behind the pointer is `Send`; the pointer is only dereferenced by the
// lane thread while `LanePool::join` keeps the closure alive and untouched.
#[allow(unsafe_code)]
unsafe impl Send for Job {}

/// What the caller and one lane thread share.
#[derive(Default)]
struct Shared {
    /// Jobs posted so far (the sequence number of the newest).
    posted: AtomicU64,
    /// Jobs finished so far.
    done: AtomicU64,
    /// The newest posted job, until the lane thread takes it.
    job: Mutex<Option<Job>>,
    /// Whether the newest finished job panicked.
    panicked: AtomicBool,
    /// Set while the lane thread sleeps (or is about to).
    sleeping: AtomicBool,
    /// Asks the lane thread to end.
    stop: AtomicBool,
}

/// One lane thread.
struct Lane {
    shared: Arc<Shared>,
    thread: Option<JoinHandle<()>>,
}

/// `count` lane threads besides the caller's.
pub(crate) struct LanePool {
    lanes: Vec<Lane>,
}

impl LanePool {
    /// Starts up to `count` lane threads; fewer where the OS refuses a thread (their share of
    /// the work then runs on the caller's thread).
    pub(crate) fn new(count: usize) -> Self {
        let mut lanes = Vec::with_capacity(count);
        for i in 0..count {
            let shared = Arc::new(Shared::default());
            let theirs = Arc::clone(&shared);
            let spawned = std::thread::Builder::new()
                .name(format!("plan8-lane-{}", i + 1))
                .spawn(move || lane_loop(&theirs));
            match spawned {
                Ok(thread) => lanes.push(Lane {
                    shared,
                    thread: Some(thread),
                }),
                Err(_) => break,
            }
        }
        Self { lanes }
    }

    /// Runs `job` on every item, item 0 on lane thread 0, item 1 on lane thread 1 and so on,
    /// the last item (and any beyond the lane threads) on the caller's thread; returns when
    /// all have run, `false` if one panicked on a lane thread.
    pub(crate) fn for_each<T: Send>(&self, items: &mut [T], job: &(dyn Fn(&mut T) + Sync)) -> bool {
        self.for_each_from(0, items, job)
    }

    fn for_each_from<T: Send>(
        &self,
        lane: usize,
        items: &mut [T],
        job: &(dyn Fn(&mut T) + Sync),
    ) -> bool {
        match items {
            [] => true,
            [head, rest @ ..] if !rest.is_empty() && lane < self.lanes.len() => {
                let mut theirs = || job(head);
                let mut rest_ok = true;
                let ok = self.join(lane, &mut theirs, || {
                    rest_ok = self.for_each_from(lane + 1, rest, job);
                });
                ok && rest_ok
            }
            _ => {
                items.iter_mut().for_each(job);
                true
            }
        }
    }

    /// Splits `rows` into one chunk per thread (the lane threads and the caller's; the last
    /// chunk may be shorter) and runs `work` on each, like [`LanePool::for_each`]; `false` if
    /// one panicked on a lane thread.
    pub(crate) fn for_each_chunk<R: Send>(
        &self,
        rows: &mut [R],
        work: &(dyn Fn(&mut [R]) + Sync),
    ) -> bool {
        let threads = (self.lanes.len() + 1).min(rows.len()).max(1);
        self.chunks_from(0, rows, rows.len().div_ceil(threads).max(1), work)
    }

    fn chunks_from<R: Send>(
        &self,
        lane: usize,
        rows: &mut [R],
        per: usize,
        work: &(dyn Fn(&mut [R]) + Sync),
    ) -> bool {
        if rows.len() <= per || lane >= self.lanes.len() {
            work(rows);
            return true;
        }
        let (head, rest) = rows.split_at_mut(per);
        let mut theirs = || work(head);
        let mut rest_ok = true;
        let ok = self.join(lane, &mut theirs, || {
            rest_ok = self.chunks_from(lane + 1, rest, per, work);
        });
        ok && rest_ok
    }

    /// Runs `theirs` once on lane thread `lane` and `mine` on this thread; returns when both
    /// have run, `false` if `theirs` panicked. `lane` must index a lane thread.
    fn join(&self, lane: usize, theirs: &mut (dyn FnMut() + Send), mine: impl FnOnce()) -> bool {
        let shared = &self.lanes[lane].shared;
        let ptr: *mut (dyn FnMut() + Send + '_) = theirs;
        // SAFETY: only the lifetime changes (same fat pointer). The pointer is used by the lane
        // thread alone, and only until it bumps `done` past `seq`; `Wait` below blocks (on
        // return and on unwinding) until then, so `theirs` outlives every use, and this thread
        // does not touch `theirs` meanwhile.
        #[allow(unsafe_code)]
        let ptr: *mut (dyn FnMut() + Send + 'static) = unsafe { std::mem::transmute(ptr) };
        *shared.job.lock().unwrap_or_else(PoisonError::into_inner) = Some(Job(ptr));
        let seq = shared.posted.fetch_add(1, Ordering::SeqCst) + 1;
        if shared.sleeping.load(Ordering::SeqCst)
            && let Some(t) = &self.lanes[lane].thread
        {
            t.thread().unpark();
        }
        let wait = Wait { shared, seq };
        mine();
        drop(wait);
        !shared.panicked.load(Ordering::Acquire)
    }
}

/// Blocks, when dropped, until the lane thread has finished job `seq`.
struct Wait<'a> {
    shared: &'a Shared,
    seq: u64,
}

impl Drop for Wait<'_> {
    fn drop(&mut self) {
        let start = Instant::now();
        let mut spins = 0u32;
        while self.shared.done.load(Ordering::Acquire) < self.seq {
            spins = spins.wrapping_add(1);
            if spins.is_multiple_of(64) && start.elapsed() > CALLER_SPIN {
                std::thread::yield_now();
            } else {
                std::hint::spin_loop();
            }
        }
    }
}

impl Drop for LanePool {
    fn drop(&mut self) {
        for lane in &self.lanes {
            lane.shared.stop.store(true, Ordering::SeqCst);
            if let Some(t) = &lane.thread {
                t.thread().unpark();
            }
        }
        for lane in &mut self.lanes {
            if let Some(t) = lane.thread.take() {
                let _ = t.join();
            }
        }
    }
}

/// A lane thread's life: park until a job is posted, run it, say it is done.
fn lane_loop(shared: &Shared) {
    let mut seen = 0u64;
    loop {
        loop {
            if shared.stop.load(Ordering::SeqCst) {
                return;
            }
            if shared.posted.load(Ordering::Acquire) > seen {
                break;
            }
            // Sleep; a caller that posts after this store sees it and unparks us, one that
            // posted before is seen by the load below (both SeqCst). A spurious wake-up only
            // goes round the loop again.
            shared.sleeping.store(true, Ordering::SeqCst);
            if shared.posted.load(Ordering::SeqCst) == seen && !shared.stop.load(Ordering::SeqCst) {
                std::thread::park();
            }
            shared.sleeping.store(false, Ordering::SeqCst);
        }
        seen = shared.posted.load(Ordering::Acquire);
        let job = shared
            .job
            .lock()
            .unwrap_or_else(PoisonError::into_inner)
            .take();
        let mut panicked = false;
        if let Some(Job(ptr)) = job {
            // SAFETY: `LanePool::join` keeps the closure alive and untouched until `done`
            // reaches its sequence number, which happens only below, after this call.
            #[allow(unsafe_code)]
            let run = || unsafe { (*ptr)() };
            panicked = catch_unwind(AssertUnwindSafe(run)).is_err();
        }
        shared.panicked.store(panicked, Ordering::Release);
        shared.done.store(seen, Ordering::Release);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_item_runs_once_on_as_many_threads_as_there_are() {
        for threads in [0, 1, 3] {
            let pool = LanePool::new(threads);
            for len in [0, 1, 2, 5] {
                let mut items: Vec<(usize, u32, Option<std::thread::ThreadId>)> =
                    (0..len).map(|i| (i, 0, None)).collect();
                let ok = pool.for_each(&mut items, &|t| {
                    t.1 += 1;
                    t.2 = Some(std::thread::current().id());
                });
                assert!(ok);
                assert!(
                    items.iter().all(|t| t.1 == 1),
                    "{threads} threads, {len} items"
                );
                let mut ids: Vec<_> = items.iter().filter_map(|t| t.2).collect();
                ids.sort_unstable_by_key(|id| format!("{id:?}"));
                ids.dedup();
                assert_eq!(
                    ids.len(),
                    len.min(threads + 1),
                    "{threads} threads, {len} items"
                );
            }
        }
    }

    #[test]
    fn chunks_cover_the_rows_in_order() {
        for threads in [0, 2] {
            let pool = LanePool::new(threads);
            for len in [0, 1, 2, 7, 9, 10] {
                let mut rows: Vec<u32> = (0..len).collect();
                let chunks = std::sync::Mutex::new(Vec::new());
                assert!(pool.for_each_chunk(&mut rows, &|c| {
                    chunks.lock().unwrap().push(c.len());
                    c.iter_mut().for_each(|v| *v *= 2);
                }));
                assert_eq!(rows, (0..len).map(|v| v * 2).collect::<Vec<_>>());
                let mut chunks = chunks.into_inner().unwrap();
                chunks.sort_unstable();
                let most = len.div_ceil((threads as u32 + 1).min(len).max(1)) as usize;
                assert!(
                    chunks.len() <= threads + 1,
                    "{threads} threads, {len} rows: {chunks:?}"
                );
                assert!(chunks.iter().all(|&c| c <= most.max(1)), "{chunks:?}");
            }
        }
    }

    #[test]
    fn a_panic_on_a_lane_thread_is_reported_and_the_pool_goes_on() {
        let pool = LanePool::new(1);
        let mut items = [0u32, 0];
        let ok = pool.for_each(&mut items, &|v| {
            if std::thread::current().name() == Some("plan8-lane-1") {
                panic!("lane");
            }
            *v = 1;
        });
        assert!(!ok);
        assert_eq!(items[1], 1);
        let ok = pool.for_each(&mut items, &|v| *v = 2);
        assert!(ok);
        assert_eq!(items, [2, 2]);
    }

    #[test]
    fn a_sleeping_lane_thread_wakes_for_the_next_job() {
        let pool = LanePool::new(1);
        let mut items = [0u32, 0];
        for round in 1..=3 {
            std::thread::sleep(Duration::from_millis(10));
            assert!(pool.for_each(&mut items, &|v| *v += 1));
            assert_eq!(items, [round, round]);
        }
    }
}
