//! The planner node's protocol state machine.
//!
//! The node owns the world model, the CEM planner and its rollout buffers. The caller feeds it
//! the bytes that arrive on the link, calls [`PlannerNode::poll`] regularly for its timers, and
//! tells it when the link went down; the node writes its replies to any `embedded_io::Write`.
//! Time comes from a [`Clock`] the caller provides, so the same code runs on a board and on the
//! host.
//!
//! Feeding bytes: [`PlannerNode::on_bytes`] handles the bytes as arriving now and then answers
//! the newest observation among them (planning at most once per call).
//! [`PlannerNode::on_bytes_at`] takes the clock reading at which the bytes arrived and answers
//! everything but observations; the answer to the newest observation is made by the next
//! [`PlannerNode::plan_pending`] (or [`PlannerNode::poll`], or [`PlannerNode::on_bytes`]). A
//! caller whose bytes queue up while the node plans (the host's `serve`) hands every waiting
//! chunk to `on_bytes_at` with its arrival time and then calls `plan_pending` once, so that a
//! burst costs one plan, on its newest observation.
//!
//! Protocol (see [`crate::wire`]):
//! 1. Handshake: the node sends `Hello` (role planner) until the camera's `Hello` arrives; a
//!    camera whose role, protocol version, token count, FSQ levels or tokenizer id differ is
//!    refused with a `Fault` naming the mismatch, and the node keeps waiting. A matching camera
//!    gets the node's `Hello` back and the node is ready. A mismatched `Hello` while ready is
//!    refused the same way, and then the session is dropped (below).
//! 2. `Goal` sets the goal (and forgets the planner's warm start when its id changes) and is
//!    acknowledged by echoing it back unchanged (the planner sends no `Goal` otherwise). A goal
//!    whose tokens are refused gets a `Fault` (`TokenCount` or `TokenOutOfRange`) and the node
//!    keeps the goal it had. Before the handshake a goal is refused with
//!    `Fault { Unexpected, detail: 0 }`.
//! 3. Every `Observation` enters the history window, in the order of arrival. The node answers
//!    the newest observation it holds, with an `Action` tagged with its sequence number: a plan
//!    (its first `reply_steps` actions), or a stop saying why (no goal yet, history still
//!    filling, observation stale, planner error). An observation that a newer one supersedes
//!    before its answer is made is never planned and gets no reply of its own (the reply to
//!    the newer one answers for it; the wire has no status that says "superseded"); it is
//!    counted in [`NodeStats::superseded`]. With `plan_every` = k the node owes an answer to
//!    every k-th observation, or to the newest one that superseded such an observation before
//!    its answer; the others only enter the history.
//!
//!    With a scan configured ([`NodeConfig::scan`], [`crate::scan`]), a goal's first
//!    observation that is far from the goal (by its latent cost, or by the heading the world
//!    model's goal locator gives, [`WorldModel::locate_goal`]) starts one: until it ends, each
//!    observation owed an answer gets `Planned` with one in-place turn (the plan's cost field
//!    carries the observation's cost against the goal) instead of a plan, and when it ends the
//!    history restarts from the frame it ended on. With the scan's goal memory on
//!    ([`crate::scan::ScanConfig::remember_goal`]) the node remembers where the locator put the
//!    goal at its first observation ([`crate::memory`]): when a scan starts, or else, with a
//!    goal prior to read it ([`crate::CemConfig::goal_prior`]), at the goal's first plan. The
//!    memory turns with every turn of the scan and moves with the first action of every plan
//!    answered `Planned` (the robot is assumed to carry out that action, as a camera doing
//!    model-predictive control does), and the plans head for the remembered position with the
//!    newest view's located heading until the robot stands within
//!    [`crate::memory::REACHED_M`] of it; then each view's reading decides. A new goal id
//!    restarts the scan and empties the memory.
//!
//!    An observation whose sequence number equals the newest one's is a retransmission (the
//!    camera lost the reply) or a duplicate on the link: it does not enter the history again,
//!    its age counts anew from this arrival (the camera stood still while it waited), and the
//!    node resends its reply unchanged, without planning — unless the goal changed since that
//!    reply (the camera resent a lost `Goal`), or its last word on it was a stale stop, in
//!    which case it answers anew from the same history. One whose sequence number is behind the
//!    newest one's (a duplicate the link delayed) is dropped without a reply; a camera's `Hello`
//!    resets the numbering. Before the handshake an observation is refused with
//!    `Fault { Unexpected, detail: 0 }`.
//! 4. Staleness: an observation's age counts from its arrival. One already older than
//!    `stale_after_ms` when its plan would start is not planned, and one that grew older than
//!    that while it was planned is not sent as `Planned`: either way the node sends the stop
//!    `StaleObservation` for it instead. An observation answered `Planned` is never followed by
//!    a stale stop for the same sequence number. When an observation that was not answered
//!    `Planned` (e.g. one that `plan_every` skips, or one answered with another stop) grows
//!    older than `stale_after_ms` with a goal set, [`PlannerNode::poll`] sends one
//!    `StaleObservation` stop for it; the history is kept (the robot stands still while it
//!    waits, so its last frames still describe where it is) and the next fresh observation is
//!    planned for at once. A stale stop is not the answer to the observation: it is not
//!    replayed, and a retransmission of that observation is answered anew.
//! 5. Liveness: a frame that decodes to a message — any message, including one the node
//!    refuses — keeps the link up. Bytes that decode to nothing (garbage, empty frames, frames
//!    that fail COBS, CRC or postcard) do not: when no valid frame arrived for more than
//!    `link_timeout_ms` while ready, [`PlannerNode::poll`] declares the link down. Then, or
//!    when the caller reports the link down ([`PlannerNode::on_link_down`]), the node forgets
//!    the handshake and the history and greets again. `Heartbeat` every `heartbeat_every_ms`
//!    once ready.
//! 6. Refusals and dropped sessions are answered before the node acts on them: every refused
//!    `Hello`, `Goal` or `Observation` gets a `Fault` (codes above; an `Action` from the camera
//!    gets `Fault { Unexpected, detail: 1 }`, a `Hello` with the planner's role
//!    `Fault { Unexpected, detail: 2 }`). A camera's `Fault` while ready drops the session:
//!    the node answers `Fault { Unexpected, detail: 3 }` ([`FAULT_SESSION_DROPPED`]) and then
//!    forgets the handshake and the history and greets again. A camera's `Fault` while the node
//!    is still greeting gets no reply of its own (the node's next `Hello` is its answer, and
//!    two peers cannot answer each other's faults forever).

use core::borrow::BorrowMut;

use crate::cem::{CemConfig, CemConfigError, CemPlanner};
use crate::frame::{HistoryWindow, TokenFrame};
use crate::fsq::Fsq;
use crate::maskgit::RolloutScratch;
use crate::memory::GoalMemory;
use crate::scan::{Scan, ScanConfig, ScanStep};
use crate::wire::{
    self, ActionReply, Fault, FaultCode, FrameDecoder, Goal, Heartbeat, Hello, MAX_FRAME_LEN,
    MAX_PLAN_STEPS, Message, Observation, PROTOCOL_VERSION, PlanStatus, Role, Tokens,
};
use crate::world_model::WorldModel;
use embedded_io::Write;

/// The seed of the plan that answers observation `seq` (taken at `timestamp_ms`) for goal
/// `goal_id`: the same observation stream gives the same plans, on every target.
pub fn plan_seed(goal_id: u16, seq: u16, timestamp_ms: u32) -> u64 {
    (u64::from(goal_id) << 32) ^ u64::from(seq) ^ u64::from(timestamp_ms).rotate_left(16)
}

/// `Fault { Unexpected, detail }` for a `Goal` or an `Observation` before the handshake.
pub const FAULT_NOT_READY: u32 = 0;
/// `Fault { Unexpected, detail }` for an `Action` from the camera (only the planner sends them).
pub const FAULT_ACTION_FROM_CAMERA: u32 = 1;
/// `Fault { Unexpected, detail }` for a `Hello` whose role is not the camera's.
pub const FAULT_WRONG_ROLE: u32 = 2;
/// `Fault { Unexpected, detail }` answering a camera's `Fault` while ready: the node dropped
/// the session and greets again.
pub const FAULT_SESSION_DROPPED: u32 = 3;

/// A monotonic clock the caller provides.
pub trait Clock {
    /// Microseconds since an arbitrary start; must not go backwards.
    fn now_us(&mut self) -> u64;
}

/// Timers and identity of a planner node.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct NodeConfig {
    /// FSQ of the tokenizer whose tokens the node accepts.
    pub fsq: Fsq,
    /// Tokenizer id the camera must announce (the world model's `plan8.tokenizer_id`).
    pub tokenizer_id: u64,
    /// Plan on every k-th observation (1 = every observation).
    pub plan_every: u16,
    /// Staleness bound, counted from an observation's arrival: one older than this when its
    /// plan starts or ends is answered with the stop `StaleObservation` instead of a plan, and
    /// one not answered `Planned` that grows older than this gets one such stop from `poll`.
    pub stale_after_ms: u32,
    /// No valid frame (one that decodes to a message) for longer than this means the link is
    /// down; bytes that decode to nothing do not count.
    pub link_timeout_ms: u32,
    /// Period of the node's heartbeats once ready.
    pub heartbeat_every_ms: u32,
    /// Period of the node's `Hello` while waiting for the camera's.
    pub hello_every_ms: u32,
    /// Actions of each plan sent in the reply (1 to the horizon; 0 means the whole plan). A
    /// camera that executes one action per plan needs one; each more costs 12 bytes on the
    /// wire, and on a lossy link a longer frame is lost more often.
    pub reply_steps: u8,
    /// Scan in place before planning when a goal's first observation is far from it
    /// ([`crate::scan`]); `None`: always plan. While it scans, each observation is answered
    /// `Planned` with one in-place turn and the observation's cost against the goal.
    pub scan: Option<ScanConfig>,
}

impl NodeConfig {
    /// Defaults for a 4 Hz camera: plan on every observation, stale after 1 s, link down after
    /// 3 s without a valid frame, heartbeat every 500 ms, greet every 500 ms, the whole plan in
    /// replies, no scan.
    pub fn new(fsq: Fsq, tokenizer_id: u64) -> Self {
        Self {
            fsq,
            tokenizer_id,
            plan_every: 1,
            stale_after_ms: 1000,
            link_timeout_ms: 3000,
            heartbeat_every_ms: 500,
            hello_every_ms: 500,
            reply_steps: 0,
            scan: None,
        }
    }
}

/// Where the handshake stands.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum LinkState {
    /// Greeting; observations and goals are refused.
    AwaitingHello,
    /// Handshake done; observations are planned for.
    Ready,
}

/// Counters of what the node saw and did (the wire's [`Message::Stats`] payload).
pub use crate::wire::NodeStats;

/// Adds one to a counter, wrapping at 2^32.
fn bump(counter: &mut u32) {
    *counter = counter.wrapping_add(1);
}

/// Why a node could not be built.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum NodeSetupError {
    /// The CEM configuration does not fit the node's capacities.
    Cem(CemConfigError),
    /// The world model's tokens, history or head do not match the node's types or FSQ.
    ModelShape {
        /// Which property: "tokens", "history" or "logits per token".
        what: &'static str,
        /// What the node's types need.
        expected: usize,
        /// What the model has.
        found: usize,
    },
    /// The horizon exceeds what an `Action` message carries.
    HorizonTooLong {
        /// Configured horizon.
        found: usize,
    },
    /// The scan's configuration cannot scan ([`ScanConfig::is_valid`]).
    InvalidScan,
}

impl core::fmt::Display for NodeSetupError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            NodeSetupError::Cem(e) => write!(f, "CEM configuration refused: {e}"),
            NodeSetupError::ModelShape {
                what,
                expected,
                found,
            } => {
                write!(
                    f,
                    "world model {what}: the node needs {expected}, the model has {found}"
                )
            }
            NodeSetupError::HorizonTooLong { found } => {
                write!(
                    f,
                    "horizon {found} is longer than an Action message carries ({MAX_PLAN_STEPS})"
                )
            }
            NodeSetupError::InvalidScan => write!(
                f,
                "scan refused: its costs and step must be finite and the step must turn by \
                 more than 0 and less than half a turn"
            ),
        }
    }
}

/// A write to the link failed.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum NodeError<E> {
    /// The link's writer returned an error.
    Link(E),
    /// A message did not fit the frame buffer (a bug: every message fits `MAX_FRAME_LEN`).
    Encode(wire::WireError),
}

impl<E: core::fmt::Debug> core::fmt::Display for NodeError<E> {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            NodeError::Link(e) => write!(f, "writing to the link failed: {e:?}"),
            NodeError::Encode(e) => write!(f, "a reply did not fit its frame: {e}"),
        }
    }
}

#[cfg(feature = "std")]
impl<E: core::fmt::Debug> std::error::Error for NodeError<E> {}

#[cfg(feature = "std")]
impl std::error::Error for NodeSetupError {}

/// The newest observation the node holds.
#[derive(Clone, Copy, Debug)]
struct Newest {
    seq: u16,
    timestamp_ms: u32,
    /// Clock reading at its arrival (its last retransmission's, for a retransmitted one).
    arrived_us: u64,
    /// The node owes it an answer (a `plan_every`-th observation, or newer than one that was
    /// superseded before its answer).
    due: bool,
    /// Its answer is still to be made by `plan_pending`.
    pending: bool,
    /// The stale timer runs for it: until it is answered `Planned` or its stale stop is sent.
    stale_armed: bool,
}

/// The planner node for frames of `N` tokens, `TAU` history frames, rollouts in batches of `B`
/// with `W` logits per token, `POP` candidates and `H` plan steps.
pub struct PlannerNode<
    M,
    S,
    C,
    const N: usize,
    const TAU: usize,
    const B: usize,
    const W: usize,
    const POP: usize,
    const H: usize,
> where
    M: WorldModel,
    S: BorrowMut<RolloutScratch<N, TAU, B, W>>,
    C: Clock,
{
    cfg: NodeConfig,
    model: M,
    scratch: S,
    clock: C,
    planner: CemPlanner<POP, H>,
    decoder: FrameDecoder<MAX_FRAME_LEN>,
    state: LinkState,
    history: HistoryWindow<N, TAU>,
    goal: Option<(u16, TokenFrame<N>)>,
    newest: Option<Newest>,
    last_reply: Option<ActionReply>,
    last_heard_us: u64,
    last_hello_us: Option<u64>,
    last_heartbeat_us: u64,
    obs_count: u32,
    stats: NodeStats,
    scan: Option<Scan>,
    /// The goal as the locator read it at the goal's first observation (before a scan, or at
    /// the first plan), carried through the scan and the plans ([`crate::memory`]); empty
    /// without a scan configuration that remembers.
    memory: GoalMemory,
}

impl<
    M,
    S,
    C,
    const N: usize,
    const TAU: usize,
    const B: usize,
    const W: usize,
    const POP: usize,
    const H: usize,
> PlannerNode<M, S, C, N, TAU, B, W, POP, H>
where
    M: WorldModel,
    S: BorrowMut<RolloutScratch<N, TAU, B, W>>,
    C: Clock,
{
    /// Builds a node; checks the CEM configuration and the model's shape against the node's
    /// types and FSQ.
    pub fn new(
        cfg: NodeConfig,
        cem: CemConfig,
        model: M,
        scratch: S,
        mut clock: C,
    ) -> Result<Self, NodeSetupError> {
        let checks = [
            ("tokens", N, model.tokens()),
            ("history", TAU, model.history_len()),
            ("logits per token", W, model.head().width(&cfg.fsq)),
        ];
        for (what, expected, found) in checks {
            if expected != found {
                return Err(NodeSetupError::ModelShape {
                    what,
                    expected,
                    found,
                });
            }
        }
        if cem.horizon > MAX_PLAN_STEPS {
            return Err(NodeSetupError::HorizonTooLong { found: cem.horizon });
        }
        if cfg.scan.is_some_and(|c| !c.is_valid()) {
            return Err(NodeSetupError::InvalidScan);
        }
        let planner = CemPlanner::new(cem, cfg.fsq).map_err(NodeSetupError::Cem)?;
        let now = clock.now_us();
        Ok(Self {
            cfg,
            model,
            scratch,
            clock,
            planner,
            decoder: FrameDecoder::new(),
            state: LinkState::AwaitingHello,
            history: HistoryWindow::new(),
            goal: None,
            newest: None,
            last_reply: None,
            last_heard_us: now,
            last_hello_us: None,
            last_heartbeat_us: now,
            obs_count: 0,
            stats: NodeStats::default(),
            scan: cfg.scan.map(Scan::new),
            memory: GoalMemory::new(),
        })
    }

    /// The handshake state.
    pub fn state(&self) -> LinkState {
        self.state
    }

    /// Counters.
    pub fn stats(&self) -> &NodeStats {
        &self.stats
    }

    /// Frames in the history window.
    pub fn history_len(&self) -> usize {
        self.history.len()
    }

    /// The world model (e.g. to read its own statistics).
    pub fn model(&self) -> &M {
        &self.model
    }

    /// The `Hello` this node sends.
    pub fn hello(&self) -> Hello {
        Hello::new(Role::Planner, N as u8, &self.cfg.fsq, self.cfg.tokenizer_id)
    }

    fn send<Wr: Write>(&mut self, out: &mut Wr, msg: &Message) -> Result<(), NodeError<Wr::Error>> {
        let mut buf = [0u8; MAX_FRAME_LEN];
        let frame = wire::encode(msg, &mut buf).map_err(NodeError::Encode)?;
        out.write_all(frame).map_err(NodeError::Link)?;
        out.flush().map_err(NodeError::Link)
    }

    fn fault<Wr: Write>(
        &mut self,
        out: &mut Wr,
        code: FaultCode,
        detail: u32,
    ) -> Result<(), NodeError<Wr::Error>> {
        bump(&mut self.stats.faults_sent);
        crate::log_info!("fault sent: {:?} detail {}", code, detail);
        self.send(out, &Message::Fault(Fault { code, detail }))
    }

    fn stop<Wr: Write>(
        &mut self,
        out: &mut Wr,
        seq: u16,
        status: PlanStatus,
    ) -> Result<(), NodeError<Wr::Error>> {
        bump(&mut self.stats.stops);
        let goal_id = self.goal.map_or(0, |g| g.0);
        let reply = ActionReply {
            answers_seq: seq,
            goal_id,
            status,
            cost: 0.0,
            actions: heapless::Vec::new(),
        };
        if status == PlanStatus::StaleObservation {
            // Not the answer to that observation: a retransmission of it still gets the plan.
            return self.send(out, &Message::Action(reply));
        }
        self.reply(out, reply)
    }

    /// Sends `reply` and keeps it for a retransmitted observation.
    fn reply<Wr: Write>(
        &mut self,
        out: &mut Wr,
        reply: ActionReply,
    ) -> Result<(), NodeError<Wr::Error>> {
        let msg = Message::Action(reply);
        self.send(out, &msg)?;
        if let Message::Action(r) = msg {
            self.last_reply = Some(r);
        }
        Ok(())
    }

    /// Sends the first `Hello`; call once when the link is up.
    pub fn start<Wr: Write>(&mut self, out: &mut Wr) -> Result<(), NodeError<Wr::Error>> {
        let now = self.clock.now_us();
        self.last_hello_us = Some(now);
        self.last_heard_us = now;
        let hello = Message::Hello(self.hello());
        self.send(out, &hello)
    }

    /// The node's clock now (the time base of [`PlannerNode::on_bytes_at`]).
    pub fn now_us(&mut self) -> u64 {
        self.clock.now_us()
    }

    /// The sequence number of the observation whose answer is still to be made, if any (after
    /// [`PlannerNode::on_bytes_at`]; [`PlannerNode::plan_pending`] makes it).
    pub fn pending_seq(&self) -> Option<u16> {
        self.newest.filter(|n| n.pending).map(|n| n.seq)
    }

    /// Forgets the session: the handshake, the history, the newest observation and its reply;
    /// the next `poll` greets.
    fn forget_session(&mut self) {
        self.state = LinkState::AwaitingHello;
        self.history.clear();
        self.newest = None;
        self.last_reply = None;
        self.last_hello_us = None;
    }

    /// The link went down (the caller saw an error or end of file): forget the handshake, the
    /// history and any partial frame.
    pub fn on_link_down(&mut self) {
        bump(&mut self.stats.link_downs);
        self.forget_session();
        self.decoder.reset();
    }

    /// Feeds bytes received from the link now: handles every complete frame among them, then
    /// answers the newest observation they held (at most one plan per call; the observations
    /// before it in the same bytes only enter the history).
    pub fn on_bytes<Wr: Write>(
        &mut self,
        bytes: &[u8],
        out: &mut Wr,
    ) -> Result<(), NodeError<Wr::Error>> {
        let now = self.clock.now_us();
        self.on_bytes_at(bytes, now, out)?;
        self.plan_pending(out)
    }

    /// Feeds bytes that arrived at `arrived_us` (a reading of the node's clock, see
    /// [`PlannerNode::now_us`]; later than now counts as now): handles every complete frame
    /// among them and answers everything but observations at once. Observations enter the
    /// history; the newest one is kept for [`PlannerNode::plan_pending`], its age counted from
    /// `arrived_us`, and any older one still waiting for its answer is superseded. Hand every
    /// chunk that is waiting to this, oldest first, before calling `plan_pending`.
    pub fn on_bytes_at<Wr: Write>(
        &mut self,
        bytes: &[u8],
        arrived_us: u64,
        out: &mut Wr,
    ) -> Result<(), NodeError<Wr::Error>> {
        let arrived_us = arrived_us.min(self.clock.now_us());
        for &b in bytes {
            match self.decoder.feed(b) {
                None => {}
                Some(Err(e)) => {
                    self.stats.count_rejected(e);
                    crate::log_debug!("frame rejected: {:?}", e);
                }
                Some(Ok(msg)) => {
                    // Only a valid frame keeps the link up.
                    bump(&mut self.stats.frames_ok);
                    self.last_heard_us = self.last_heard_us.max(arrived_us);
                    self.handle(msg, arrived_us, out)?;
                }
            }
        }
        Ok(())
    }

    fn handle<Wr: Write>(
        &mut self,
        msg: Message,
        arrived_us: u64,
        out: &mut Wr,
    ) -> Result<(), NodeError<Wr::Error>> {
        match msg {
            Message::Hello(h) => self.on_hello(&h, out),
            Message::Goal(g) if self.state == LinkState::Ready => self.on_goal(g, out),
            Message::Observation(o) if self.state == LinkState::Ready => {
                self.on_observation(o, arrived_us, out)
            }
            Message::Goal(_) | Message::Observation(_) => {
                self.fault(out, FaultCode::Unexpected, FAULT_NOT_READY)
            }
            Message::Heartbeat(_) | Message::Stats(_) => Ok(()),
            Message::StatsRequest => {
                let stats = self.stats;
                self.send(out, &Message::Stats(stats))
            }
            Message::Fault(_) if self.state == LinkState::Ready => {
                // The camera refused us (e.g. it has another tokenizer): say that the session
                // is dropped, then greet again.
                self.fault(out, FaultCode::Unexpected, FAULT_SESSION_DROPPED)?;
                bump(&mut self.stats.session_drops);
                crate::log_warn!("the camera sent a fault: session dropped, greeting again");
                self.forget_session();
                Ok(())
            }
            // Still greeting: the next Hello answers it.
            Message::Fault(_) => Ok(()),
            Message::Action(_) => self.fault(out, FaultCode::Unexpected, FAULT_ACTION_FROM_CAMERA),
        }
    }

    fn on_hello<Wr: Write>(&mut self, h: &Hello, out: &mut Wr) -> Result<(), NodeError<Wr::Error>> {
        let mismatch = if h.role != Role::Camera {
            Some((FaultCode::Unexpected, FAULT_WRONG_ROLE))
        } else if h.protocol_version != PROTOCOL_VERSION {
            Some((FaultCode::ProtocolVersion, u32::from(h.protocol_version)))
        } else if usize::from(h.token_count) != N {
            Some((FaultCode::TokenCount, u32::from(h.token_count)))
        } else if h.levels.as_slice() != self.cfg.fsq.levels() {
            Some((FaultCode::Levels, h.levels.len() as u32))
        } else if h.tokenizer_id != self.cfg.tokenizer_id {
            Some((FaultCode::TokenizerId, h.tokenizer_id as u32))
        } else {
            None
        };
        if let Some((code, detail)) = mismatch {
            // The refusal goes out before the node acts on it.
            self.fault(out, code, detail)?;
            if self.state == LinkState::Ready {
                bump(&mut self.stats.session_drops);
                crate::log_warn!("mismatched Hello while ready: session dropped");
                self.forget_session();
            }
            return Ok(());
        }
        let was_ready = self.state == LinkState::Ready;
        if !was_ready {
            crate::log_info!("camera greeted: handshake done");
        }
        self.state = LinkState::Ready;
        // A camera that greets may have restarted its sequence numbers: forget the last one.
        self.newest = None;
        self.last_reply = None;
        if !was_ready {
            // A (re)connected camera starts a new stream: stale frames must not condition plans.
            self.history.clear();
        }
        let hello = Message::Hello(self.hello());
        self.send(out, &hello)
    }

    fn tokens_of<Wr: Write>(
        &mut self,
        t: &Tokens,
        out: &mut Wr,
    ) -> Result<Option<TokenFrame<N>>, NodeError<Wr::Error>> {
        let Some(frame) = t.to_frame::<N>() else {
            self.fault(out, FaultCode::TokenCount, t.len() as u32)?;
            return Ok(None);
        };
        if let Some(&bad) = frame
            .tokens
            .iter()
            .find(|&&x| self.cfg.fsq.check(x).is_err())
        {
            self.fault(out, FaultCode::TokenOutOfRange, u32::from(bad))?;
            return Ok(None);
        }
        Ok(Some(frame))
    }

    fn on_goal<Wr: Write>(&mut self, g: Goal, out: &mut Wr) -> Result<(), NodeError<Wr::Error>> {
        let Some(frame) = self.tokens_of(&g.tokens, out)? else {
            // Refused with a fault; the goal the node had stays.
            return Ok(());
        };
        if self.goal.map(|(id, _)| id) != Some(g.goal_id) {
            crate::log_info!("goal {} set", g.goal_id);
            self.planner.reset();
            if let Some(scan) = self.scan.as_mut() {
                scan.reset();
            }
            self.memory.reset();
        }
        self.goal = Some((g.goal_id, frame));
        bump(&mut self.stats.goals);
        // The acknowledgement: the accepted goal, echoed back.
        self.send(out, &Message::Goal(g))
    }

    fn on_observation<Wr: Write>(
        &mut self,
        o: Observation,
        arrived_us: u64,
        out: &mut Wr,
    ) -> Result<(), NodeError<Wr::Error>> {
        let Some(frame) = self.tokens_of(&o.tokens, out)? else {
            return Ok(());
        };
        // Sequence numbers grow (wrapping): one behind the newest is a duplicate that the link
        // delayed past a newer frame, and must not enter the history as a new frame.
        let behind = self
            .newest
            .is_some_and(|n| (o.seq.wrapping_sub(n.seq) as i16) < 0);
        if behind {
            bump(&mut self.stats.old_observations);
            return Ok(());
        }
        if let Some(n) = self.newest.as_mut().filter(|n| n.seq == o.seq) {
            // A retransmission or a duplicate: the frame is already in the history. The camera
            // stood still while it waited: its age counts from now.
            n.arrived_us = n.arrived_us.max(arrived_us);
            n.stale_armed = true;
            if n.pending || !n.due {
                // Its answer is still to be made, or it is not owed one.
                return Ok(());
            }
            let goal_now = self.goal.map(|(id, _)| id);
            match self.last_reply.clone() {
                // The answer already made, for the goal the node has now, still holds: resend
                // it. (A NoGoal stop was made for no goal.)
                Some(r)
                    if r.answers_seq == o.seq
                        && (r.status != PlanStatus::NoGoal).then_some(r.goal_id) == goal_now =>
                {
                    bump(&mut self.stats.replays);
                    n.stale_armed = r.status != PlanStatus::Planned;
                    return self.send(out, &Message::Action(r));
                }
                // A goal arrived or changed since (the camera resent a lost Goal), or the last
                // word on it was a stale stop: answer anew, from the same history.
                _ => n.pending = true,
            }
            return Ok(());
        }
        self.history.push(frame.tokens);
        bump(&mut self.stats.observations);
        self.obs_count = self.obs_count.wrapping_add(1);
        // A newer observation supersedes one whose answer is still to be made: it inherits the
        // answer owed, and the older one is never planned.
        let inherited = self.newest.is_some_and(|n| n.pending);
        if inherited {
            bump(&mut self.stats.superseded);
        }
        let due = inherited
            || self
                .obs_count
                .is_multiple_of(u32::from(self.cfg.plan_every.max(1)));
        self.newest = Some(Newest {
            seq: o.seq,
            timestamp_ms: o.timestamp_ms,
            arrived_us,
            due,
            pending: due,
            stale_armed: true,
        });
        Ok(())
    }

    /// Whether an observation that arrived at `arrived_us` is older than the staleness bound
    /// at `now`.
    fn is_stale(&self, arrived_us: u64, now: u64) -> bool {
        now.saturating_sub(arrived_us) > u64::from(self.cfg.stale_after_ms) * 1000
    }

    /// Sends the stale stop for the newest observation and stops its stale timer.
    fn stale_stop<Wr: Write>(
        &mut self,
        out: &mut Wr,
        seq: u16,
    ) -> Result<(), NodeError<Wr::Error>> {
        bump(&mut self.stats.stale_stops);
        crate::log_debug!("observation {} stale: safe stop", seq);
        if let Some(n) = self.newest.as_mut() {
            n.stale_armed = false;
        }
        self.stop(out, seq, PlanStatus::StaleObservation)
    }

    /// Answers the newest observation if its answer is still to be made (after
    /// [`PlannerNode::on_bytes_at`]): a stop when there is no goal or the history is still
    /// filling, the stale stop when it is already older than `stale_after_ms`, else a plan —
    /// sent as `Planned` only if the observation is still fresh when the plan is done, and as
    /// the stale stop otherwise. Makes at most one plan.
    pub fn plan_pending<Wr: Write>(&mut self, out: &mut Wr) -> Result<(), NodeError<Wr::Error>> {
        let Some(n) = self.newest.as_mut().filter(|n| n.pending) else {
            return Ok(());
        };
        n.pending = false;
        let n = *n;
        let Some((goal_id, goal)) = self.goal else {
            return self.stop(out, n.seq, PlanStatus::NoGoal);
        };
        if !self.history.is_full() {
            return self.stop(out, n.seq, PlanStatus::HistoryFilling);
        }
        let t0 = self.clock.now_us();
        if self.is_stale(n.arrived_us, t0) {
            return self.stale_stop(out, n.seq);
        }
        if let Some(turn) = self.scan_step(&goal) {
            return self.turn_in_place(out, n.seq, goal_id, turn);
        }
        let seed = plan_seed(goal_id, n.seq, n.timestamp_ms);
        // Towards the remembered goal, with the newest view's heading; the goal's first plan
        // remembers where the locator puts it, unless a scan did first (only the goal prior
        // reads the memory).
        let remember = self.planner.config().goal_prior.is_some()
            && self.scan.as_ref().is_some_and(|s| s.config().remember_goal);
        let (memory, model) = (&mut self.memory, &self.model);
        let remembered = self
            .history
            .latest()
            .and_then(|now| memory.plan_goal(remember, || model.locate_goal(now, &goal.tokens)));
        let result = self.planner.plan_observed_towards(
            &mut self.model,
            &self.history,
            &goal,
            self.scratch.borrow_mut(),
            seed,
            remembered,
            |_| {},
        );
        let t1 = self.clock.now_us();
        self.stats.last_plan_us = u32::try_from(t1.saturating_sub(t0)).unwrap_or(u32::MAX);
        match result {
            Ok(plan) => {
                bump(&mut self.stats.plans);
                if self.is_stale(n.arrived_us, t1) {
                    // Too late to act on: the robot must not execute it.
                    bump(&mut self.stats.late_plans);
                    return self.stale_stop(out, n.seq);
                }
                let mut actions = heapless::Vec::new();
                let steps = match usize::from(self.cfg.reply_steps) {
                    0 => usize::MAX,
                    k => k,
                };
                for a in plan.actions().iter().take(steps) {
                    // The horizon was checked against MAX_PLAN_STEPS at construction.
                    let _ = actions.push(*a);
                }
                let reply = ActionReply {
                    answers_seq: n.seq,
                    goal_id,
                    status: PlanStatus::Planned,
                    cost: plan.cost,
                    actions,
                };
                // Answered Planned while fresh: no stale stop may follow for it.
                if let Some(n) = self.newest.as_mut() {
                    n.stale_armed = false;
                }
                // The robot carries out the plan's first action (model-predictive control).
                if let Some(first) = plan.actions().first() {
                    self.memory.moved(*first);
                }
                self.reply(out, reply)
            }
            // The model failed (shapes and tokens were checked before): stop safely.
            Err(_) => self.stop(out, n.seq, PlanStatus::PlannerError),
        }
    }

    /// Asks the scan, if there is one, what to do at the newest frame: `Some(turn)` (the
    /// in-place turn within the planner's action bounds, and the frame's cost) to turn instead
    /// of planning; `None` to plan, after restarting the history from the newest frame when the
    /// scan has just ended.
    fn scan_step(&mut self, goal: &TokenFrame<N>) -> Option<(crate::action::Action, f32)> {
        let scan = self.scan.as_mut()?;
        if scan.is_done() {
            return None;
        }
        let newest = *self.history.latest()?;
        // Both frames' tokens were checked against the FSQ on arrival.
        let cost = self
            .planner
            .config()
            .cost
            .frame_distance(&self.cfg.fsq, &newest, &goal.tokens)
            .unwrap_or(f32::NAN);
        let model = &self.model;
        let at_start = scan.is_at_start() && scan.config().remember_goal;
        let mut first = None;
        let locate = || {
            first = model.locate_goal(&newest, &goal.tokens);
            first.map(|l| l.dyaw_rad)
        };
        match scan.step_located(cost, locate) {
            ScanStep::Turn(turn) => {
                let turn = (self.planner.config().bounds)
                    .clamp(crate::action::Action::new(0.0, 0.0, turn));
                // A scan starts: remember where the locator puts the goal before it.
                let reading = || first.or_else(|| model.locate_goal(&newest, &goal.tokens));
                self.memory.scan_turned(at_start, reading, turn);
                Some((turn, cost))
            }
            ScanStep::Plan { restart_history } => {
                if restart_history {
                    crate::log_info!("scan ended: planning from cost {}", cost);
                    self.history = HistoryWindow::filled_with(newest);
                    self.planner.reset();
                }
                None
            }
        }
    }

    /// Answers observation `seq` with one in-place turn of the scan (`action`, and the
    /// observation's cost against the goal).
    fn turn_in_place<Wr: Write>(
        &mut self,
        out: &mut Wr,
        seq: u16,
        goal_id: u16,
        (action, cost): (crate::action::Action, f32),
    ) -> Result<(), NodeError<Wr::Error>> {
        let mut actions = heapless::Vec::new();
        let _ = actions.push(action);
        let reply = ActionReply {
            answers_seq: seq,
            goal_id,
            status: PlanStatus::Planned,
            cost,
            actions,
        };
        if let Some(n) = self.newest.as_mut() {
            n.stale_armed = false;
        }
        self.reply(out, reply)
    }

    /// Makes the answer still to be made ([`PlannerNode::plan_pending`]), then runs the timers:
    /// greeting, heartbeat, the stale stop for an observation not answered `Planned`, and the
    /// link timeout (no valid frame for more than `link_timeout_ms`). Call it whenever no bytes
    /// arrived for a while (e.g. every 10–50 ms), and at least that often while they do.
    pub fn poll<Wr: Write>(&mut self, out: &mut Wr) -> Result<(), NodeError<Wr::Error>> {
        self.plan_pending(out)?;
        let now = self.clock.now_us();
        let ms = |d: u32| u64::from(d) * 1000;
        if self.state == LinkState::Ready
            && now.saturating_sub(self.last_heard_us) > ms(self.cfg.link_timeout_ms)
        {
            bump(&mut self.stats.link_timeouts);
            crate::log_warn!(
                "no valid frame for {} ms: link down, greeting again",
                self.cfg.link_timeout_ms
            );
            self.on_link_down();
        }
        match self.state {
            LinkState::AwaitingHello => {
                let due = self
                    .last_hello_us
                    .is_none_or(|t| now.saturating_sub(t) >= ms(self.cfg.hello_every_ms));
                if due {
                    self.last_hello_us = Some(now);
                    let hello = Message::Hello(self.hello());
                    self.send(out, &hello)?;
                }
            }
            LinkState::Ready => {
                if now.saturating_sub(self.last_heartbeat_us) >= ms(self.cfg.heartbeat_every_ms) {
                    self.last_heartbeat_us = now;
                    let hb = Message::Heartbeat(Heartbeat {
                        uptime_ms: (now / 1000) as u32,
                    });
                    self.send(out, &hb)?;
                }
                let stale = self.newest.filter(|n| {
                    self.goal.is_some() && n.stale_armed && self.is_stale(n.arrived_us, now)
                });
                if let Some(n) = stale {
                    self.stale_stop(out, n.seq)?;
                }
            }
        }
        Ok(())
    }
}
