//! The host loop that runs a planner node on a [`Link`]: feed it what arrives, run its timers
//! when the link is quiet, and reconnect when the link drops. Used by `plan8-planner` and by
//! in-process evaluations.

use std::borrow::BorrowMut;
use std::time::{Duration, Instant};

use embedded_io_adapters::std::FromStd;
use plan8_core::WorldModel;
use plan8_core::maskgit::RolloutScratch;

use crate::link::{Incoming, Link};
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
>(
    node: &mut PlannerNode<M, S, C, N, TAU, B, W, POP, H>,
    mut open: impl FnMut() -> Result<Link, String>,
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
    'connect: while !past_deadline() {
        let mut link = match open() {
            Ok(l) => l,
            Err(e) => {
                log::warn!("{e}; retrying in 500 ms");
                std::thread::sleep(Duration::from_millis(500));
                continue;
            }
        };
        log::info!("link open; greeting the camera");
        let Link { writer, inbox } = &mut link;
        let mut out = FromStd::new(writer);
        if let Err(e) = node.start(&mut out) {
            log::warn!("cannot write to the link: {e:?}");
        }
        while !past_deadline() {
            let r = match inbox.recv(Duration::from_millis(10)) {
                Some(Incoming::Bytes(b)) => node.on_bytes(&b, &mut out),
                Some(Incoming::Down(why)) => {
                    log::warn!("link down ({why}); safe stop");
                    node.on_link_down();
                    if opts.reconnect {
                        continue 'connect;
                    }
                    break 'connect;
                }
                None => node.poll(&mut out),
            };
            if let Err(e) = r {
                log::warn!("link write failed ({e:?})");
                node.on_link_down();
                if opts.reconnect {
                    continue 'connect;
                }
                break 'connect;
            }
            let s = node.stats();
            if s.plans != last_plans {
                last_plans = s.plans;
                log::debug!("plan {} in {:.1} ms", s.plans, s.last_plan_us as f64 / 1e3);
                on_plan(s);
            }
        }
    }
    *node.stats()
}
