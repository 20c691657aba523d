//! The host loop that runs a planner node on a [`Link`]: feed it what arrives, with the time it
//! arrived, answer the newest observation, run its timers, and reconnect when the link drops.
//! Used by `plan8-planner` and by in-process evaluations.
//!
//! A relay thread takes every chunk from the link's inbox as it arrives and stamps it with the
//! time of arrival, so that time spent waiting while the node plans counts towards an
//! observation's age. After each plan (or quiet wait) the loop hands the node every chunk
//! that is waiting, oldest first, each with its arrival time ([`PlannerNode::on_bytes_at`]),
//! and only then lets it answer ([`PlannerNode::plan_pending`]): a burst of observations costs
//! one plan, on the newest of them, and the reply to the newest observation comes at most one
//! plan after the plan that was running when it arrived (within one plan time of its arrival
//! when the node was idle). Then it runs the node's timers ([`PlannerNode::poll`]) — after
//! every batch and after every 10 ms without bytes, so that a stream of bytes that decode to
//! nothing cannot hold them off. Liveness is the node's: only frames that decode to a message
//! keep the link up, and after `link_timeout_ms` without one the node declares it down and
//! greets again. The loop reopens the link only when the link itself reports an error or end of
//! file (or a write fails).

use std::borrow::BorrowMut;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{self, Receiver, RecvTimeoutError, TryRecvError};
use std::time::{Duration, Instant};

use embedded_io_adapters::std::FromStd;
use plan8_core::WorldModel;
use plan8_core::maskgit::RolloutScratch;

use crate::link::{Inbox, Incoming, Link};
use crate::node::{Clock, NodeStats, PlannerNode};

/// The host's monotonic clock (`std::time::Instant`), counted from its creation.
#[derive(Clone, Copy, Debug)]
pub struct StdClock(Instant);

impl StdClock {
    /// A clock that reads 0 now.
    pub fn new() -> Self {
        Self(Instant::now())
    }
}

impl Default for StdClock {
    fn default() -> Self {
        Self::new()
    }
}

impl Clock for StdClock {
    fn now_us(&mut self) -> u64 {
        self.0.elapsed().as_micros() as u64
    }
}

/// When `serve` returns.
#[derive(Clone, Copy, Debug, Default)]
pub struct ServeOptions {
    /// Return at this instant (None: never by time).
    pub deadline: Option<Instant>,
    /// Reopen the link after it drops (otherwise return).
    pub reconnect: bool,
}

/// Moves `inbox` to a thread that stamps every arrival with its `Instant` until `stop` is set,
/// the receiver is dropped, or the link reports it is down.
fn relay(
    inbox: Inbox,
    stop: Arc<AtomicBool>,
) -> (Receiver<(Instant, Incoming)>, std::thread::JoinHandle<()>) {
    let (tx, rx) = mpsc::channel();
    let handle = std::thread::spawn(move || {
        while !stop.load(Ordering::Relaxed) {
            let Some(incoming) = inbox.recv(Duration::from_millis(10)) else {
                continue;
            };
            let down = matches!(incoming, Incoming::Down(_));
            if tx.send((Instant::now(), incoming)).is_err() || down {
                return;
            }
        }
    });
    (rx, handle)
}

/// Why the connection loop stopped.
enum Ended {
    /// The link went down or a write failed: the node was told; reconnect if asked.
    Dropped,
    /// The deadline passed.
    Deadline,
}

/// Runs `node` on links made by `open` until the deadline, or until the link drops when
/// `reconnect` is off, calling `on_plan` after every plan. Returns the node's counters.
pub fn serve<
    M,
    S,
    C,
    const N: usize,
    const TAU: usize,
    const B: usize,
    const W: usize,
    const POP: usize,
    const H: usize,
    E: std::fmt::Display,
>(
    node: &mut PlannerNode<M, S, C, N, TAU, B, W, POP, H>,
    mut open: impl FnMut() -> Result<Link, E>,
    opts: ServeOptions,
    mut on_plan: impl FnMut(&NodeStats),
) -> NodeStats
where
    M: WorldModel,
    M::Error: std::fmt::Display,
    S: BorrowMut<RolloutScratch<N, TAU, B, W>>,
    C: Clock,
{
    let past_deadline = || opts.deadline.is_some_and(|d| Instant::now() > d);
    let mut last_plans = node.stats().plans;
    while !past_deadline() {
        let link = match open() {
            Ok(l) => l,
            Err(e) => {
                plan8_core::log_warn!("{e}; retrying in 500 ms");
                std::thread::sleep(Duration::from_millis(500));
                continue;
            }
        };
        plan8_core::log_info!("link open; greeting the camera");
        let Link { writer, inbox } = link;
        let mut writer = writer;
        let mut out = FromStd::new(&mut writer);
        let stop = Arc::new(AtomicBool::new(false));
        let (rx, relay_thread) = relay(inbox, stop.clone());
        let ended = run_link(
            node,
            &mut out,
            &rx,
            past_deadline,
            &mut last_plans,
            &mut on_plan,
        );
        stop.store(true, Ordering::Relaxed);
        drop(rx);
        let _ = relay_thread.join();
        match ended {
            Ended::Dropped if opts.reconnect => {
                // A link that drops at once (stdin at its end, a pty nobody holds) must not
                // spin: wait a little before opening it again.
                std::thread::sleep(RECONNECT_PAUSE);
                continue;
            }
            Ended::Dropped | Ended::Deadline => break,
        }
    }
    *node.stats()
}

/// Pause between a dropped link and the next attempt to open it.
const RECONNECT_PAUSE: Duration = Duration::from_millis(200);

/// One connection: feed, answer, poll, until the link drops or the deadline passes.
fn run_link<
    M,
    S,
    C,
    Wr,
    const N: usize,
    const TAU: usize,
    const B: usize,
    const W: usize,
    const POP: usize,
    const H: usize,
>(
    node: &mut PlannerNode<M, S, C, N, TAU, B, W, POP, H>,
    out: &mut Wr,
    rx: &Receiver<(Instant, Incoming)>,
    past_deadline: impl Fn() -> bool,
    last_plans: &mut u32,
    on_plan: &mut impl FnMut(&NodeStats),
) -> Ended
where
    M: WorldModel,
    S: BorrowMut<RolloutScratch<N, TAU, B, W>>,
    C: Clock,
    Wr: embedded_io::Write,
    Wr::Error: std::fmt::Debug,
{
    if let Err(e) = node.start(out) {
        plan8_core::log_warn!("cannot write to the link: {e}");
    }
    let link_down = |node: &mut PlannerNode<M, S, C, N, TAU, B, W, POP, H>, why: &str| {
        plan8_core::log_warn!("link down ({why}); safe stop");
        node.on_link_down();
        Ended::Dropped
    };
    while !past_deadline() {
        let mut next = match rx.recv_timeout(Duration::from_millis(10)) {
            Ok(first) => Some(first),
            Err(RecvTimeoutError::Timeout) => None,
            Err(RecvTimeoutError::Disconnected) => return link_down(node, "reader stopped"),
        };
        // Everything that waits goes to the node, with its arrival time, before any plan.
        while let Some((at, incoming)) = next.take() {
            match incoming {
                Incoming::Bytes(b) => {
                    let arrived_us = node
                        .now_us()
                        .saturating_sub(at.elapsed().as_micros() as u64);
                    if let Err(e) = node.on_bytes_at(&b, arrived_us, out) {
                        plan8_core::log_warn!("{e}");
                        return link_down(node, "write failed");
                    }
                }
                Incoming::Down(why) => return link_down(node, &why),
            }
            next = match rx.try_recv() {
                Ok(more) => Some(more),
                Err(TryRecvError::Empty) => None,
                Err(TryRecvError::Disconnected) => return link_down(node, "reader stopped"),
            };
        }
        if let Err(e) = node.plan_pending(out).and_then(|()| node.poll(out)) {
            plan8_core::log_warn!("{e}");
            return link_down(node, "write failed");
        }
        let s = node.stats();
        if s.plans != *last_plans {
            *last_plans = s.plans;
            plan8_core::log_debug!(
                "plan {} in {:.1} ms",
                s.plans,
                f64::from(s.last_plan_us) / 1e3
            );
            on_plan(s);
        }
    }
    Ended::Deadline
}
