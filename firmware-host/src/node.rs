//! The planner node's protocol state machine.
//!
//! The node owns the world model, the CEM planner and its rollout buffers. The caller feeds it
//! the bytes that arrive on the link ([`PlannerNode::on_bytes`]), calls
//! [`PlannerNode::poll`] regularly for its timers, and tells it when the link went down; the
//! node writes its replies to any `embedded_io::Write`. Time comes from a [`Clock`] the caller
//! provides, so the same code runs on a board and on the host.
//!
//! Protocol (see `plan8_core::wire`):
//! 1. Handshake: the node sends `Hello` (role planner) until the camera's `Hello` arrives; a
//!    camera whose protocol version, token count, FSQ levels or tokenizer id differ is refused
//!    with a `Fault` naming the mismatch, and the node keeps waiting. A matching camera gets the
//!    node's `Hello` back and the node is ready.
//! 2. `Goal` sets the goal (and forgets the planner's warm start).
//! 3. Every `Observation` enters the history window; on every `plan_every`-th one the node
//!    answers with an `Action` tagged with the observation's sequence number: a plan (its first
//!    `reply_steps` actions), or a stop saying why (no goal yet, history still filling, planner
//!    error). An observation whose sequence number equals the previous one's is a
//!    retransmission (the camera lost the reply) or a duplicate on the link: it does not enter
//!    the history again, and the node resends its reply to it unchanged, without planning —
//!    unless the goal changed since that reply (the camera resent a lost `Goal`), in which case
//!    it answers anew from the same history. One whose sequence number is behind the last one's
//!    (a duplicate the link delayed) is dropped; a camera's `Hello` resets the numbering.
//! 4. Timers: `Heartbeat` every `heartbeat_every_ms`; when the newest observation is older than
//!    `stale_after_ms` the node sends one safe-stop `Action` (`StaleObservation`); the history
//!    is kept (the robot stands still while it waits, so its last frames still describe where
//!    it is) and the next fresh observation is planned for at once. When nothing at all was
//!    heard for `link_timeout_ms`, or the caller reports the link down, the node forgets the
//!    handshake and the history and greets again.

use core::borrow::BorrowMut;

use embedded_io::Write;
use plan8_core::cem::{CemConfig, CemConfigError, CemPlanner};
use plan8_core::maskgit::RolloutScratch;
use plan8_core::wire::{
    self, ActionReply, Fault, FaultCode, FrameDecoder, Goal, Heartbeat, Hello, MAX_FRAME_LEN,
    MAX_PLAN_STEPS, Message, Observation, PROTOCOL_VERSION, PlanStatus, Role, Tokens,
};
use plan8_core::{Fsq, HistoryWindow, TokenFrame, WorldModel};

/// The seed of the plan that answers observation `seq` (taken at `timestamp_ms`) for goal
/// `goal_id`: the same observation stream gives the same plans, on every target.
pub fn plan_seed(goal_id: u16, seq: u16, timestamp_ms: u32) -> u64 {
    (u64::from(goal_id) << 32) ^ u64::from(seq) ^ u64::from(timestamp_ms).rotate_left(16)
}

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
    /// Observations older than this trigger one safe stop.
    pub stale_after_ms: u32,
    /// Nothing heard for this long means the link is down.
    pub link_timeout_ms: u32,
    /// Period of the node's heartbeats once ready.
    pub heartbeat_every_ms: u32,
    /// Period of the node's `Hello` while waiting for the camera's.
    pub hello_every_ms: u32,
    /// Actions of each plan sent in the reply (1 to the horizon; 0 means the whole plan). A
    /// camera that executes one action per plan needs one; each more costs 12 bytes on the
    /// wire, and on a lossy link a longer frame is lost more often.
    pub reply_steps: u8,
}

impl NodeConfig {
    /// Defaults for a 4 Hz camera: plan on every observation, stale after 1 s, link down after
    /// 3 s of silence, heartbeat every 500 ms, greet every 500 ms, the whole plan in replies.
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

/// Counters of what the node saw and did.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct NodeStats {
    /// Frames that decoded to a message.
    pub frames_ok: u32,
    /// Frames rejected by COBS, CRC or postcard (corruption on the link).
    pub frames_rejected: u32,
    /// Messages refused with a fault (mismatched handshake, bad tokens, unexpected).
    pub faults_sent: u32,
    /// Observations accepted into the history.
    pub observations: u32,
    /// Plans made.
    pub plans: u32,
    /// Replies resent for a retransmitted or duplicated observation.
    pub replays: u32,
    /// Observations dropped because their sequence number was behind the last one's.
    pub old_observations: u32,
    /// Stop replies sent (any status other than `Planned`).
    pub stops: u32,
    /// Times the link was declared down (timeout or caller).
    pub link_downs: u32,
    /// Duration of the last plan in microseconds.
    pub last_plan_us: u64,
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
}

impl core::fmt::Display for NodeSetupError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            NodeSetupError::Cem(e) => write!(f, "CEM configuration refused: {e:?}"),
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
    last_obs: Option<(u16, u64)>,
    last_reply: Option<ActionReply>,
    stale_reported: bool,
    last_heard_us: u64,
    last_hello_us: Option<u64>,
    last_heartbeat_us: u64,
    obs_count: u32,
    stats: NodeStats,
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
            last_obs: None,
            last_reply: None,
            stale_reported: false,
            last_heard_us: now,
            last_hello_us: None,
            last_heartbeat_us: now,
            obs_count: 0,
            stats: NodeStats::default(),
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
        let mut levels = heapless::Vec::new();
        for &l in self.cfg.fsq.levels() {
            // At most MAX_DIMS levels, the capacity of the vector.
            let _ = levels.push(l);
        }
        Hello {
            protocol_version: PROTOCOL_VERSION,
            role: Role::Planner,
            token_count: N as u8,
            levels,
            tokenizer_id: self.cfg.tokenizer_id,
        }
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
        self.stats.faults_sent += 1;
        self.send(out, &Message::Fault(Fault { code, detail }))
    }

    fn stop<Wr: Write>(
        &mut self,
        out: &mut Wr,
        seq: u16,
        status: PlanStatus,
    ) -> Result<(), NodeError<Wr::Error>> {
        self.stats.stops += 1;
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

    /// The link went down (the caller saw an error or end of file): forget the handshake, the
    /// history and any partial frame.
    pub fn on_link_down(&mut self) {
        self.stats.link_downs += 1;
        self.state = LinkState::AwaitingHello;
        self.history.clear();
        self.decoder.reset();
        self.last_obs = None;
        self.last_reply = None;
        self.stale_reported = false;
        self.last_hello_us = None;
    }

    /// Feeds bytes received from the link; handles every complete frame among them.
    pub fn on_bytes<Wr: Write>(
        &mut self,
        bytes: &[u8],
        out: &mut Wr,
    ) -> Result<(), NodeError<Wr::Error>> {
        for &b in bytes {
            match self.decoder.feed(b) {
                None => {}
                Some(Err(_)) => self.stats.frames_rejected += 1,
                Some(Ok(msg)) => {
                    self.stats.frames_ok += 1;
                    self.last_heard_us = self.clock.now_us();
                    self.handle(msg, out)?;
                }
            }
        }
        Ok(())
    }

    fn handle<Wr: Write>(
        &mut self,
        msg: Message,
        out: &mut Wr,
    ) -> Result<(), NodeError<Wr::Error>> {
        match msg {
            Message::Hello(h) => self.on_hello(&h, out),
            Message::Goal(g) if self.state == LinkState::Ready => self.on_goal(g, out),
            Message::Observation(o) if self.state == LinkState::Ready => {
                self.on_observation(o, out)
            }
            Message::Goal(_) | Message::Observation(_) => self.fault(out, FaultCode::Unexpected, 0),
            Message::Heartbeat(_) => Ok(()),
            Message::Fault(_) => {
                // The camera refused us (e.g. it has another tokenizer): greet again later.
                self.state = LinkState::AwaitingHello;
                Ok(())
            }
            Message::Action(_) => self.fault(out, FaultCode::Unexpected, 1),
        }
    }

    fn on_hello<Wr: Write>(&mut self, h: &Hello, out: &mut Wr) -> Result<(), NodeError<Wr::Error>> {
        let mismatch = if h.role != Role::Camera {
            Some((FaultCode::Unexpected, 2))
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
            self.state = LinkState::AwaitingHello;
            return self.fault(out, code, detail);
        }
        let was_ready = self.state == LinkState::Ready;
        self.state = LinkState::Ready;
        // A camera that greets may have restarted its sequence numbers: forget the last one.
        self.last_obs = None;
        self.last_reply = None;
        if !was_ready {
            // A (re)connected camera starts a new stream: stale frames must not condition plans.
            self.history.clear();
            self.stale_reported = false;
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
        if let Some(frame) = self.tokens_of(&g.tokens, out)? {
            if self.goal.map(|(id, _)| id) != Some(g.goal_id) {
                self.planner.reset();
            }
            self.goal = Some((g.goal_id, frame));
        }
        Ok(())
    }

    fn on_observation<Wr: Write>(
        &mut self,
        o: Observation,
        out: &mut Wr,
    ) -> Result<(), NodeError<Wr::Error>> {
        let Some(frame) = self.tokens_of(&o.tokens, out)? else {
            return Ok(());
        };
        let now = self.clock.now_us();
        // Sequence numbers grow (wrapping): one behind the last is a duplicate that the link
        // delayed past a newer frame, and must not enter the history as a new frame.
        let behind = self
            .last_obs
            .is_some_and(|(seq, _)| (o.seq.wrapping_sub(seq) as i16) < 0);
        if behind {
            self.stats.old_observations += 1;
            return Ok(());
        }
        if self.last_obs.map(|(seq, _)| seq) == Some(o.seq) {
            // A retransmission or a duplicate: the frame is already in the history.
            self.last_obs = Some((o.seq, now));
            self.stale_reported = false;
            let goal_now = self.goal.map(|(id, _)| id);
            match self.last_reply.clone() {
                // The answer already made, for the goal the node has now, still holds: resend
                // it. (A NoGoal stop was made for no goal.)
                Some(r)
                    if r.answers_seq == o.seq
                        && (r.status != PlanStatus::NoGoal).then_some(r.goal_id) == goal_now =>
                {
                    self.stats.replays += 1;
                    return self.send(out, &Message::Action(r));
                }
                // A goal arrived or changed since (the camera resent a lost Goal): answer
                // anew below, from the same history.
                Some(r) if r.answers_seq == o.seq => {}
                // It was never answered (not a `plan_every` observation).
                _ => return Ok(()),
            }
        } else {
            self.history.push(frame.tokens);
            self.last_obs = Some((o.seq, now));
            self.stale_reported = false;
            self.stats.observations += 1;
            self.obs_count = self.obs_count.wrapping_add(1);
            if !self
                .obs_count
                .is_multiple_of(u32::from(self.cfg.plan_every.max(1)))
            {
                return Ok(());
            }
        }
        let Some((goal_id, goal)) = self.goal else {
            return self.stop(out, o.seq, PlanStatus::NoGoal);
        };
        if !self.history.is_full() {
            return self.stop(out, o.seq, PlanStatus::HistoryFilling);
        }
        let seed = plan_seed(goal_id, o.seq, o.timestamp_ms);
        let t0 = self.clock.now_us();
        let result = self.planner.plan(
            &mut self.model,
            &self.history,
            &goal,
            self.scratch.borrow_mut(),
            seed,
        );
        self.stats.last_plan_us = self.clock.now_us().saturating_sub(t0);
        match result {
            Ok(plan) => {
                self.stats.plans += 1;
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
                    answers_seq: o.seq,
                    goal_id,
                    status: PlanStatus::Planned,
                    cost: plan.cost,
                    actions,
                };
                self.reply(out, reply)
            }
            // The model failed (shapes and tokens were checked before): stop safely.
            Err(_) => self.stop(out, o.seq, PlanStatus::PlannerError),
        }
    }

    /// Runs the timers: greeting, heartbeat, stale observations and link timeout. Call it
    /// whenever no bytes arrived for a while (e.g. every 10–50 ms).
    pub fn poll<Wr: Write>(&mut self, out: &mut Wr) -> Result<(), NodeError<Wr::Error>> {
        let now = self.clock.now_us();
        let ms = |d: u32| u64::from(d) * 1000;
        if self.state == LinkState::Ready
            && now.saturating_sub(self.last_heard_us) > ms(self.cfg.link_timeout_ms)
        {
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
                let stale = self.last_obs.filter(|&(_, at)| {
                    self.goal.is_some()
                        && !self.stale_reported
                        && now.saturating_sub(at) > ms(self.cfg.stale_after_ms)
                });
                if let Some((seq, _)) = stale {
                    self.stale_reported = true;
                    self.stop(out, seq, PlanStatus::StaleObservation)?;
                }
            }
        }
        Ok(())
    }
}
