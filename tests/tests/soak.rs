//! Soak: 10,000 observation frames through a faulty simulated link into the planner node, with
//! a counting allocator. After a warm-up of 1,000 frames the heap must stay flat: the bytes
//! alive and the peak at frame 10,000 are those at frame 1,000. The node plans on every 25th
//! observation with the analytic world model (the node, its decoder, the CEM planner and the
//! MaskGIT sampler are what is soaked; tract's own memory is measured by the demo's RSS).
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]
#![allow(unsafe_code)]

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::rc::Rc;
use std::sync::atomic::{AtomicIsize, Ordering};

use plan8_core::analytic::AnalyticWorldModel;
use plan8_core::wire::{
    self, FrameDecoder, Goal, Heartbeat, MAX_FRAME_LEN, Message, Observation, PlanStatus, Tokens,
};
use plan8_core::{CemConfig, Fsq, TokenFrame};
use plan8_firmware_host::{LinkState, NodeConfig};
use plan8_sim_host::link::{LinkConfig, LinkSim};
use plan8_tests::ManualClock;
use plan8_tests::camera::camera_hello;
use plan8_tests::profiles::{TestNode, test_node};

/// Counts the bytes alive on the heap and their peak, for allocations made on the thread that
/// runs the soak only: the test harness's own thread allocates too (its "running for over 60
/// seconds" notice on a slow machine), and that is not the planner's heap.
struct Counting;

static LIVE: AtomicIsize = AtomicIsize::new(0);
static PEAK: AtomicIsize = AtomicIsize::new(0);

thread_local! {
    /// Whether this thread's allocations are counted (set by the soak's thread).
    static COUNTED: Cell<bool> = const { Cell::new(false) };
}

fn counted() -> bool {
    COUNTED.try_with(Cell::get).unwrap_or(false)
}

// SAFETY: every call forwards to the system allocator with the caller's layout; the counters
// are plain atomics and the flag a const-initialised thread-local that never allocates.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        // SAFETY: forwarded unchanged.
        let p = unsafe { System.alloc(layout) };
        if !p.is_null() && counted() {
            let size = layout.size() as isize;
            let now = LIVE.fetch_add(size, Ordering::SeqCst) + size;
            PEAK.fetch_max(now, Ordering::SeqCst);
        }
        p
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: forwarded unchanged.
        unsafe { System.dealloc(ptr, layout) };
        if counted() {
            LIVE.fetch_sub(layout.size() as isize, Ordering::SeqCst);
        }
    }
}

#[global_allocator]
static ALLOC: Counting = Counting;

const TOKENIZER: u64 = 0x50a6_0000_0000_0001;

type Node = TestNode<AnalyticWorldModel<8, 4, 48>, ManualClock>;

fn encode(m: &Message, buf: &mut [u8; MAX_FRAME_LEN]) -> usize {
    wire::encode(m, buf).unwrap().len()
}

/// A valid frame that changes with `i`.
fn tokens(i: u32) -> [u16; 8] {
    core::array::from_fn(|k| ((i * 7919 + k as u32 * 4099) % 64_000) as u16)
}

#[test]
fn ten_thousand_frames_over_a_faulty_link_keep_the_planner_heap_flat() {
    COUNTED.with(|c| c.set(true));
    let fsq = Fsq::default_levels();
    let time = Rc::new(Cell::new(1_000_000u64));
    let mut cfg = NodeConfig::new(fsq, TOKENIZER);
    cfg.plan_every = 25;
    let cem = CemConfig {
        population: 16,
        ..CemConfig::closed_loop(8)
    };
    let mut node: Node = test_node(cfg, cem, &time);
    let faults = "drop=0.0005,flip=0.0005,dup=0.02,truncate=0.01,garbage=0.01"
        .parse()
        .unwrap();
    let mut link = LinkSim::new(
        LinkConfig {
            faults,
            ..LinkConfig::DEFAULT
        },
        7,
    )
    .unwrap();
    // Buffers of the test harness, sized once so that they never grow.
    let mut frame = [0u8; MAX_FRAME_LEN];
    let mut wire_bytes: Vec<u8> = Vec::with_capacity(64 * 1024);
    let mut out: Vec<u8> = Vec::with_capacity(64 * 1024);
    let mut replies = FrameDecoder::<MAX_FRAME_LEN>::new();
    let (mut planned, mut stops, mut rejected_replies) = (0u32, 0u32, 0u32);

    let mut send = |m: &Message,
                    node: &mut Node,
                    link: &mut LinkSim,
                    wire_bytes: &mut Vec<u8>,
                    out: &mut Vec<u8>| {
        let n = encode(m, &mut frame);
        wire_bytes.clear();
        link.carry(&frame[..n], wire_bytes);
        node.on_bytes(wire_bytes, out).unwrap();
    };
    let hello = camera_hello(8, TOKENIZER);
    let goal = Message::Goal(Goal {
        goal_id: 1,
        tokens: Tokens::T8(TokenFrame::new(tokens(0))),
    });

    let mut at_warmup = None;
    for i in 1..=10_000u32 {
        // A camera that greets and sets the goal again whenever the node is not ready (a
        // corrupted Hello, or a link timeout) and on a period, as the real camera does after a
        // refusal.
        if node.state() != LinkState::Ready || i % 200 == 1 {
            send(&hello, &mut node, &mut link, &mut wire_bytes, &mut out);
            send(&goal, &mut node, &mut link, &mut wire_bytes, &mut out);
        }
        let obs = Message::Observation(Observation {
            seq: i as u16,
            timestamp_ms: i * 250,
            tokens: Tokens::T8(TokenFrame::new(tokens(i))),
        });
        send(&obs, &mut node, &mut link, &mut wire_bytes, &mut out);
        if i % 4 == 0 {
            let hb = Message::Heartbeat(Heartbeat { uptime_ms: i * 250 });
            send(&hb, &mut node, &mut link, &mut wire_bytes, &mut out);
        }
        time.set(time.get() + 250_000);
        node.poll(&mut out).unwrap();
        for &b in &out {
            match replies.feed(b) {
                Some(Ok(Message::Action(a))) if a.status == PlanStatus::Planned => planned += 1,
                Some(Ok(Message::Action(_))) => stops += 1,
                Some(Err(_)) => rejected_replies += 1,
                _ => {}
            }
        }
        out.clear();
        if i == 1_000 {
            at_warmup = Some((LIVE.load(Ordering::SeqCst), PEAK.load(Ordering::SeqCst)));
        }
    }
    let (live_1k, peak_1k) = at_warmup.unwrap();
    let (live_10k, peak_10k) = (LIVE.load(Ordering::SeqCst), PEAK.load(Ordering::SeqCst));
    let s = node.stats();
    eprintln!(
        "soak: heap live {live_1k} -> {live_10k} B, peak {peak_1k} -> {peak_10k} B; node {s:?}; \
         {planned} plans and {stops} stops received; link {:?}",
        link.stats()
    );
    assert_eq!(rejected_replies, 0, "the node's own replies are intact");
    assert!(
        s.observations >= 9_000,
        "most observations got through: {s:?}"
    );
    assert!(s.frames_rejected() > 0, "the faults showed: {s:?}");
    assert!(planned >= 300, "the node went on planning: {planned} plans");
    assert_eq!(
        live_10k, live_1k,
        "heap bytes alive grew between frame 1,000 and frame 10,000"
    );
    assert_eq!(
        peak_10k, peak_1k,
        "the heap's peak grew between frame 1,000 and frame 10,000"
    );
}
