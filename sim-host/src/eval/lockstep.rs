//! Lockstep evaluation: the planner node runs in the camera's thread on a simulated clock, so
//! the outcome of an evaluation does not depend on how loaded the machine is.
//!
//! The camera writes its frames straight into the node ([`PlannerNode::on_bytes`]); the node's
//! replies are kept until the camera reads them. Simulated time stands still while the node
//! plans and moves only while the camera waits for bytes that are not there: then the clock
//! advances in steps of [`POLL_STEP_MS`] and the node's timers run ([`PlannerNode::poll`]) at
//! each step, as `serve` runs them on a quiet link. A frame lost on the simulated link is
//! therefore resent after the camera's retry time in simulated milliseconds, whatever the plan
//! took in wall time. The wall time of every plan is still measured and reported.

use std::borrow::BorrowMut;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use embedded_io_adapters::std::FromStd;
use plan8_core::WorldModel;
use plan8_core::maskgit::RolloutScratch;
use plan8_firmware_host::{Clock, PlannerNode};

use crate::camera::{CameraTransport, FrameOracle};
use crate::error::{Result, SimError};

/// Simulated milliseconds between two runs of the node's timers while the camera waits.
pub const POLL_STEP_MS: u64 = 10;

/// A clock that moves only when told to, shared by the camera's transport and the node.
#[derive(Clone, Debug, Default)]
pub struct SimClock(Arc<AtomicU64>);

impl SimClock {
    /// A clock at 0.
    pub fn new() -> Self {
        Self::default()
    }

    /// Microseconds since the start.
    pub fn micros(&self) -> u64 {
        self.0.load(Ordering::Relaxed)
    }

    /// Moves the clock forward by `us` microseconds.
    pub fn advance(&self, us: u64) {
        self.0.fetch_add(us, Ordering::Relaxed);
    }
}

impl Clock for SimClock {
    fn now_us(&mut self) -> u64 {
        self.micros()
    }
}

/// What the lockstep transport needs of a planner node (object-safe, so that one transport
/// type serves every node profile).
pub trait LockstepNode {
    /// Feeds the camera's bytes; replies are appended to `out`.
    fn feed(&mut self, bytes: &[u8], out: &mut Vec<u8>) -> Result<()>;
    /// Runs the node's timers; anything sent is appended to `out`.
    fn tick(&mut self, out: &mut Vec<u8>) -> Result<()>;
    /// Greets the camera (the node's first frame on a new link).
    fn greet(&mut self, out: &mut Vec<u8>) -> Result<()>;
    /// Plans made so far.
    fn plans(&self) -> u32;
}

fn node_err(e: impl std::fmt::Debug) -> SimError {
    SimError::Link(format!("the lockstep planner node failed: {e:?}"))
}

impl<
    M,
    S,
    const N: usize,
    const TAU: usize,
    const B: usize,
    const W: usize,
    const POP: usize,
    const H: usize,
> LockstepNode for PlannerNode<M, S, SimClock, N, TAU, B, W, POP, H>
where
    M: WorldModel,
    S: BorrowMut<RolloutScratch<N, TAU, B, W>>,
{
    fn feed(&mut self, bytes: &[u8], out: &mut Vec<u8>) -> Result<()> {
        self.on_bytes(bytes, &mut FromStd::new(out))
            .map_err(node_err)
    }
    fn tick(&mut self, out: &mut Vec<u8>) -> Result<()> {
        self.poll(&mut FromStd::new(out)).map_err(node_err)
    }
    fn greet(&mut self, out: &mut Vec<u8>) -> Result<()> {
        self.start(&mut FromStd::new(out)).map_err(node_err)
    }
    fn plans(&self) -> u32 {
        self.stats().plans
    }
}

/// Wall-clock milliseconds of every plan the node made, shared with the caller.
pub type PlanTimes = Arc<Mutex<Vec<f64>>>;

/// The camera's transport to a node that runs in the camera's thread on a [`SimClock`].
pub struct LockstepTransport {
    node: Box<dyn LockstepNode>,
    clock: SimClock,
    pending: Vec<u8>,
    partial: Vec<u8>,
    sent_frames: Option<FrameOracle>,
    plan_ms: PlanTimes,
}

impl LockstepTransport {
    /// Connects to `node`, whose clock must be `clock`, and lets it greet. Frames the node
    /// writes are recorded in `sent_frames` (to tell a corrupt frame the camera accepted from
    /// a good one); plan times go to `plan_ms`.
    pub fn new(
        node: Box<dyn LockstepNode>,
        clock: SimClock,
        sent_frames: Option<FrameOracle>,
        plan_ms: PlanTimes,
    ) -> Result<Self> {
        let mut t = Self {
            node,
            clock,
            pending: Vec::new(),
            partial: Vec::new(),
            sent_frames,
            plan_ms,
        };
        let mut out = Vec::new();
        t.node.greet(&mut out)?;
        t.take_output(out);
        Ok(t)
    }

    /// Records the frames in `out` and queues its bytes for the camera.
    fn take_output(&mut self, out: Vec<u8>) {
        if let Some(oracle) = &self.sent_frames {
            for &b in &out {
                self.partial.push(b);
                if b == 0 {
                    let frame = std::mem::take(&mut self.partial);
                    if let Ok(mut set) = oracle.lock() {
                        set.insert(frame);
                    }
                }
            }
        }
        self.pending.extend_from_slice(&out);
    }
}

impl CameraTransport for LockstepTransport {
    fn write(&mut self, bytes: &[u8]) -> Result<()> {
        let plans = self.node.plans();
        let t = Instant::now();
        let mut out = Vec::new();
        self.node.feed(bytes, &mut out)?;
        if self.node.plans() != plans {
            let ms = t.elapsed().as_secs_f64() * 1e3;
            if let Ok(mut v) = self.plan_ms.lock() {
                v.push(ms);
            }
        }
        self.take_output(out);
        Ok(())
    }

    fn read(&mut self, timeout: Duration) -> Result<Option<Vec<u8>>> {
        let mut waited = 0;
        let limit = timeout.as_millis() as u64;
        while self.pending.is_empty() && waited < limit {
            let step = POLL_STEP_MS.min(limit - waited);
            self.clock.advance(step * 1000);
            waited += step;
            let mut out = Vec::new();
            self.node.tick(&mut out)?;
            self.take_output(out);
        }
        if self.pending.is_empty() {
            Ok(None)
        } else {
            Ok(Some(std::mem::take(&mut self.pending)))
        }
    }

    fn now_ms(&self) -> u64 {
        self.clock.micros() / 1000
    }
}

/// A transport with no planner behind it, for cameras whose planner runs in-process
/// ([`crate::camera::Camera::run_episode_local`]): writes are discarded, reads find nothing,
/// and its simulated clock advances by the time waited.
#[derive(Debug, Default)]
pub struct Unconnected {
    clock_ms: u64,
}

impl CameraTransport for Unconnected {
    fn write(&mut self, _bytes: &[u8]) -> Result<()> {
        Ok(())
    }
    fn read(&mut self, timeout: Duration) -> Result<Option<Vec<u8>>> {
        self.clock_ms += timeout.as_millis() as u64;
        Ok(None)
    }
    fn now_ms(&self) -> u64 {
        self.clock_ms
    }
}
