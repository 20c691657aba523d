//! The camera's end of the wire protocol: a state machine without I/O, beside the planner
//! node's (`plan8-firmware-host`).
//!
//! [`CameraSession`] greets the planner, keeps the goal, sends observations and waits for the
//! reply that answers each, with the retransmissions, goal resends, heartbeats and re-greeting
//! of `docs/wire.md`. It never reads a clock or touches a port: the caller passes the time into
//! every call, feeds it what arrived ([`CameraSession::handle_bytes`], or
//! [`CameraSession::handle_message`] for a caller that decodes itself), calls
//! [`CameraSession::handle_timeout`] when a wait ended with nothing, writes what
//! [`CameraSession::poll_transmit`] hands out, and reads outcomes from
//! [`CameraSession::poll_event`]. [`CameraSession::poll_timeout`] says how long the caller may
//! wait for bytes before it calls `handle_timeout`.
//!
//! Timers, as the simulated camera has always run them:
//! - greeting: a `Hello` every `hello_every_ms` until the planner's `Hello`, for at most
//!   `handshake_timeout_ms`;
//! - waiting for a reply: the wait is cut in slices of at most `quiet_ms`, each ending at the
//!   next retransmission or the reply deadline at the latest; a slice in which no message came
//!   ends with a `Heartbeat` (unless the retransmission is due), the observation is sent again
//!   every `retry_after_ms` without a reply, and the wait gives up after `reply_timeout_ms`.
//!
//! Replies: the reply to the observation in flight ends the wait, except a `StaleObservation`
//! stop (the planner's safe stop while the camera still waits: it keeps retrying) and a plan
//! for another goal than the camera's (its `Goal` was lost: the goal is sent again and the
//! observation retried at once). A `NoGoal` stop ends the wait and sends the goal again. A
//! `Fault Unexpected` during the wait means the planner lost the session: the wait is given up
//! ([`CameraEvent::SessionLost`]), the session greets again and resends the goal once the
//! planner answers.

use heapless::Deque;

use crate::fsq::Fsq;
use crate::wire::{
    ActionReply, Fault, FaultCode, FrameDecoder, Goal, Heartbeat, Hello, MAX_FRAME_LEN, Message,
    Observation, PlanStatus, Role, Tokens,
};

/// Timers and identity of a camera.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CameraConfig {
    /// FSQ levels of the camera's tokenizer (announced in `Hello`; tokens are checked against
    /// them before they are sent).
    pub fsq: Fsq,
    /// Tokens per frame (8 or 16).
    pub token_count: u8,
    /// The tokenizer's id (the model card's `plan8.tokenizer_id`).
    pub tokenizer_id: u64,
    /// Period of the `Hello` while greeting.
    pub hello_every_ms: u32,
    /// Greeting gives up after this long.
    pub handshake_timeout_ms: u32,
    /// An observation without a reply is sent again after this long.
    pub retry_after_ms: u32,
    /// The wait for a reply gives up after this long.
    pub reply_timeout_ms: u32,
    /// Longest wait slice; one without a message ends with a `Heartbeat`.
    pub quiet_ms: u32,
}

impl CameraConfig {
    /// The simulated camera's timers: greet every 500 ms for up to 30 s, resend an observation
    /// after 600 ms, give up on a reply after 5 s, a heartbeat after each quiet 500 ms.
    pub fn new(fsq: Fsq, token_count: u8, tokenizer_id: u64) -> Self {
        Self {
            fsq,
            token_count,
            tokenizer_id,
            hello_every_ms: 500,
            handshake_timeout_ms: 30_000,
            retry_after_ms: 600,
            reply_timeout_ms: 5_000,
            quiet_ms: 500,
        }
    }
}

/// What the session tells its caller.
// A reply is ~200 bytes and the others a few: without alloc there is nothing to box it in, and
// events wait in a fixed queue of four.
#[allow(clippy::large_enum_variant)]
#[derive(Clone, Debug, PartialEq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum CameraEvent {
    /// The planner answered the `Hello`: the session is up.
    Connected,
    /// The planner refused the `Hello` (its fault names the mismatch); the session is idle.
    Refused(Fault),
    /// No handshake within `handshake_timeout_ms`; the session is idle.
    HandshakeTimedOut,
    /// The reply that answers the observation in flight: a plan or a stop.
    Reply(ActionReply),
    /// No reply to observation `seq` within `reply_timeout_ms`.
    ReplyTimedOut {
        /// The observation given up.
        seq: u16,
    },
    /// The planner lost the session while observation `seq` waited (it sent
    /// `Fault Unexpected`): the wait is given up and the session greets again.
    SessionLost {
        /// The observation given up.
        seq: u16,
    },
}

/// Where the session stands.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum CameraState {
    /// Not greeting, no session (before [`CameraSession::greet`], or after a refusal or a
    /// handshake timeout).
    Idle,
    /// Sending `Hello` until the planner answers.
    Greeting,
    /// The session is up.
    Ready,
}

/// Why the session refused a call.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum CameraError {
    /// Tokens of another count than the configured one.
    TokenCount {
        /// The configured count.
        expected: usize,
        /// The count given.
        found: usize,
    },
    /// A token outside the codebook.
    TokenOutOfRange {
        /// The token.
        token: u16,
    },
    /// An observation while the session is not ready, or while another one waits.
    Busy,
    /// More messages are queued than the outbox holds: the caller did not drain
    /// [`CameraSession::poll_transmit`].
    OutboxFull,
}

impl core::fmt::Display for CameraError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            CameraError::TokenCount { expected, found } => {
                write!(
                    f,
                    "{found} tokens per frame; the camera's tokenizer makes {expected}"
                )
            }
            CameraError::TokenOutOfRange { token } => {
                write!(f, "token {token} is outside the tokenizer's codebook")
            }
            CameraError::Busy => {
                f.write_str("the session is not ready, or an observation is still waiting")
            }
            CameraError::OutboxFull => f.write_str("outgoing messages were not taken"),
        }
    }
}

#[cfg(feature = "std")]
impl std::error::Error for CameraError {}

/// What the camera's end counted.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct CameraCounters {
    /// Observations sent (first transmissions).
    pub observations: u32,
    /// Observations sent again because their reply was late or planned for another goal.
    pub observation_retries: u32,
    /// Goals sent again because the planner had none or planned for an older one.
    pub goal_resends: u32,
    /// Waits for a reply that ran out.
    pub reply_timeouts: u32,
    /// Greetings started after the planner lost the session.
    pub rehandshakes: u32,
    /// Frames given to [`CameraSession::handle_bytes`] that failed COBS, CRC or postcard.
    pub frames_rejected: u32,
}

/// The observation in flight.
#[derive(Clone, Copy, Debug)]
struct Waiting {
    obs: Observation,
    deadline_ms: u64,
    retry_at_ms: u64,
    /// End of the current wait slice.
    slice_end_ms: u64,
}

/// Messages the session may queue between two drains of its outbox.
const OUTBOX: usize = 4;

/// The camera's protocol state machine (see the module documentation).
pub struct CameraSession {
    cfg: CameraConfig,
    state: CameraState,
    decoder: FrameDecoder<MAX_FRAME_LEN>,
    outbox: Deque<Message, OUTBOX>,
    events: Deque<CameraEvent, OUTBOX>,
    goal: Option<Goal>,
    /// Send the goal once the planner answers the next `Hello`.
    goal_after_hello: bool,
    seq: u16,
    waiting: Option<Waiting>,
    next_hello_ms: u64,
    handshake_deadline_ms: u64,
    counters: CameraCounters,
}

impl CameraSession {
    /// An idle session.
    pub fn new(cfg: CameraConfig) -> Self {
        Self {
            cfg,
            state: CameraState::Idle,
            decoder: FrameDecoder::new(),
            outbox: Deque::new(),
            events: Deque::new(),
            goal: None,
            goal_after_hello: false,
            seq: 0,
            waiting: None,
            next_hello_ms: 0,
            handshake_deadline_ms: 0,
            counters: CameraCounters::default(),
        }
    }

    /// The configuration.
    pub fn config(&self) -> &CameraConfig {
        &self.cfg
    }

    /// Where the session stands.
    pub fn state(&self) -> CameraState {
        self.state
    }

    /// Counters so far.
    pub fn counters(&self) -> &CameraCounters {
        &self.counters
    }

    /// The sequence number of the last observation sent.
    pub fn seq(&self) -> u16 {
        self.seq
    }

    /// The goal the session keeps (and resends).
    pub fn goal(&self) -> Option<&Goal> {
        self.goal.as_ref()
    }

    /// Whether an observation waits for its reply.
    pub fn is_waiting(&self) -> bool {
        self.waiting.is_some()
    }

    /// The `Hello` this camera sends.
    pub fn hello(&self) -> Hello {
        Hello::new(
            Role::Camera,
            self.cfg.token_count,
            &self.cfg.fsq,
            self.cfg.tokenizer_id,
        )
    }

    fn queue(&mut self, msg: Message) -> Result<(), CameraError> {
        self.outbox
            .push_back(msg)
            .map_err(|_| CameraError::OutboxFull)
    }

    fn event(&mut self, e: CameraEvent) {
        // The caller drains events after every call; if it does not, the oldest stay.
        let _ = self.events.push_back(e);
    }

    /// The next message to write to the link, if any. Drain it after every call.
    pub fn poll_transmit(&mut self) -> Option<Message> {
        self.outbox.pop_front()
    }

    /// The next outcome, if any. Drain it after every call.
    pub fn poll_event(&mut self) -> Option<CameraEvent> {
        self.events.pop_front()
    }

    /// When the caller must call [`CameraSession::handle_timeout`] if nothing arrives: the next
    /// `Hello` while greeting, the end of the wait slice while an observation waits.
    pub fn poll_timeout(&self) -> Option<u64> {
        match (self.state, &self.waiting) {
            (CameraState::Greeting, _) => Some(self.next_hello_ms),
            (CameraState::Ready, Some(w)) => Some(w.slice_end_ms),
            _ => None,
        }
    }

    /// Starts greeting at `now_ms` (also to greet again).
    pub fn greet(&mut self, now_ms: u64) -> Result<(), CameraError> {
        self.state = CameraState::Greeting;
        self.handshake_deadline_ms = now_ms + u64::from(self.cfg.handshake_timeout_ms);
        self.send_hello(now_ms)
    }

    fn send_hello(&mut self, now_ms: u64) -> Result<(), CameraError> {
        self.next_hello_ms = now_ms + u64::from(self.cfg.hello_every_ms);
        let hello = Message::Hello(self.hello());
        self.queue(hello)
    }

    fn check(&self, tokens: &Tokens) -> Result<(), CameraError> {
        let expected = usize::from(self.cfg.token_count);
        if tokens.len() != expected {
            return Err(CameraError::TokenCount {
                expected,
                found: tokens.len(),
            });
        }
        match tokens
            .as_slice()
            .iter()
            .find(|&&t| self.cfg.fsq.check(t).is_err())
        {
            Some(&token) => Err(CameraError::TokenOutOfRange { token }),
            None => Ok(()),
        }
    }

    /// Sets the goal (kept, and sent again whenever the planner lacks it) and sends it.
    pub fn set_goal(&mut self, goal_id: u16, tokens: Tokens) -> Result<(), CameraError> {
        self.check(&tokens)?;
        let goal = Goal { goal_id, tokens };
        self.goal = Some(goal);
        self.queue(Message::Goal(goal))
    }

    /// Sends the next observation (sequence number one past the last) taken at `timestamp_ms`,
    /// and waits for its reply from `now_ms`; returns its sequence number.
    pub fn observe(
        &mut self,
        tokens: Tokens,
        timestamp_ms: u32,
        now_ms: u64,
    ) -> Result<u16, CameraError> {
        self.check(&tokens)?;
        if self.state != CameraState::Ready || self.waiting.is_some() {
            return Err(CameraError::Busy);
        }
        self.seq = self.seq.wrapping_add(1);
        let obs = Observation {
            seq: self.seq,
            timestamp_ms,
            tokens,
        };
        self.queue(Message::Observation(obs))?;
        self.counters.observations = self.counters.observations.wrapping_add(1);
        let mut w = Waiting {
            obs,
            deadline_ms: now_ms + u64::from(self.cfg.reply_timeout_ms),
            retry_at_ms: now_ms + u64::from(self.cfg.retry_after_ms.max(1)),
            slice_end_ms: now_ms,
        };
        self.new_slice(&mut w, now_ms);
        self.waiting = Some(w);
        Ok(self.seq)
    }

    /// Skips `n` sequence numbers (a caller that planned some ticks without the link keeps the
    /// numbering of the ticks).
    pub fn skip_seq(&mut self, n: u16) {
        self.seq = self.seq.wrapping_add(n);
    }

    fn new_slice(&self, w: &mut Waiting, now_ms: u64) {
        let left = w.deadline_ms.saturating_sub(now_ms);
        let to_retry = w.retry_at_ms.saturating_sub(now_ms);
        w.slice_end_ms = now_ms + left.min(u64::from(self.cfg.quiet_ms)).min(to_retry);
    }

    /// The top of the wait: give up at the deadline, resend when the retry is due, then start
    /// the next slice.
    fn continue_wait(&mut self, now_ms: u64) -> Result<(), CameraError> {
        let Some(mut w) = self.waiting else {
            return Ok(());
        };
        if now_ms >= w.deadline_ms {
            self.waiting = None;
            self.counters.reply_timeouts = self.counters.reply_timeouts.wrapping_add(1);
            self.event(CameraEvent::ReplyTimedOut { seq: w.obs.seq });
            return Ok(());
        }
        if now_ms >= w.retry_at_ms {
            self.counters.observation_retries = self.counters.observation_retries.wrapping_add(1);
            self.queue(Message::Observation(w.obs))?;
            w.retry_at_ms = now_ms + u64::from(self.cfg.retry_after_ms.max(1));
        }
        self.new_slice(&mut w, now_ms);
        self.waiting = Some(w);
        Ok(())
    }

    /// Runs the timers at `now_ms`; call it when a wait of [`CameraSession::poll_timeout`]
    /// ended with no message (earlier calls do nothing).
    pub fn handle_timeout(&mut self, now_ms: u64) -> Result<(), CameraError> {
        match self.state {
            CameraState::Greeting if now_ms >= self.next_hello_ms => {
                if now_ms >= self.handshake_deadline_ms {
                    self.state = CameraState::Idle;
                    self.event(CameraEvent::HandshakeTimedOut);
                    return Ok(());
                }
                self.send_hello(now_ms)
            }
            CameraState::Ready => {
                let Some(w) = self.waiting else {
                    return Ok(());
                };
                if now_ms < w.slice_end_ms {
                    return Ok(());
                }
                // A slice without a message: keep the link up, unless the resend is due.
                if now_ms < w.retry_at_ms {
                    self.queue(Message::Heartbeat(Heartbeat {
                        uptime_ms: now_ms as u32,
                    }))?;
                }
                self.continue_wait(now_ms)
            }
            _ => Ok(()),
        }
    }

    /// Feeds bytes from the link: every complete frame is decoded (rejected ones are counted)
    /// and handled as by [`CameraSession::handle_message`].
    pub fn handle_bytes(&mut self, bytes: &[u8], now_ms: u64) -> Result<(), CameraError> {
        for &b in bytes {
            match self.decoder.feed(b) {
                None => {}
                Some(Err(_)) => {
                    self.counters.frames_rejected = self.counters.frames_rejected.wrapping_add(1);
                }
                Some(Ok(msg)) => self.handle_message(msg, now_ms)?,
            }
        }
        Ok(())
    }

    /// Handles one message from the planner that arrived at `now_ms`.
    pub fn handle_message(&mut self, msg: Message, now_ms: u64) -> Result<(), CameraError> {
        match self.state {
            CameraState::Idle => Ok(()),
            CameraState::Greeting => match msg {
                Message::Hello(h) if h.role == Role::Planner => {
                    self.state = CameraState::Ready;
                    self.event(CameraEvent::Connected);
                    if core::mem::take(&mut self.goal_after_hello)
                        && let Some(g) = self.goal
                    {
                        self.queue(Message::Goal(g))?;
                    }
                    Ok(())
                }
                Message::Fault(f) if f.code != FaultCode::Unexpected => {
                    self.state = CameraState::Idle;
                    self.event(CameraEvent::Refused(f));
                    Ok(())
                }
                _ => Ok(()),
            },
            CameraState::Ready => {
                let Some(mut w) = self.waiting else {
                    return Ok(());
                };
                match msg {
                    Message::Action(a) if a.answers_seq == w.obs.seq => {
                        let goal_id = self.goal.map(|g| g.goal_id);
                        if a.status != PlanStatus::NoGoal
                            && goal_id.is_some_and(|id| id != a.goal_id)
                        {
                            // A plan for another goal: ours was lost. Send it again and retry
                            // the observation at once; that plan must not be executed.
                            self.resend_goal()?;
                            w.retry_at_ms = now_ms;
                            self.waiting = Some(w);
                        } else if a.status == PlanStatus::StaleObservation {
                            // The planner's safe stop while we wait: keep at it.
                        } else {
                            if a.status == PlanStatus::NoGoal {
                                self.resend_goal()?;
                            }
                            self.waiting = None;
                            self.event(CameraEvent::Reply(a));
                            return Ok(());
                        }
                    }
                    Message::Fault(f) if f.code == FaultCode::Unexpected => {
                        // The planner lost our session: give the observation up, greet again
                        // and resend the goal once it answers.
                        self.waiting = None;
                        self.counters.rehandshakes = self.counters.rehandshakes.wrapping_add(1);
                        self.event(CameraEvent::SessionLost { seq: w.obs.seq });
                        self.goal_after_hello = self.goal.is_some();
                        return self.greet(now_ms);
                    }
                    _ => {}
                }
                self.continue_wait(now_ms)
            }
        }
    }

    fn resend_goal(&mut self) -> Result<(), CameraError> {
        if let Some(g) = self.goal {
            self.counters.goal_resends = self.counters.goal_resends.wrapping_add(1);
            self.queue(Message::Goal(g))?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::frame::TokenFrame;

    const ID: u64 = 0x1234;

    fn session() -> CameraSession {
        CameraSession::new(CameraConfig::new(Fsq::default_levels(), 8, ID))
    }

    fn t8(t: u16) -> Tokens {
        Tokens::T8(TokenFrame::new([t; 8]))
    }

    fn drain(s: &mut CameraSession) -> std::vec::Vec<Message> {
        core::iter::from_fn(|| s.poll_transmit()).collect()
    }

    fn planner_hello() -> Message {
        let mut h = session().hello();
        h.role = Role::Planner;
        Message::Hello(h)
    }

    fn ready() -> CameraSession {
        let mut s = session();
        s.greet(0).unwrap();
        assert!(matches!(&drain(&mut s)[..], [Message::Hello(h)] if h.role == Role::Camera));
        s.handle_message(planner_hello(), 10).unwrap();
        assert_eq!(s.poll_event(), Some(CameraEvent::Connected));
        s.set_goal(7, t8(3)).unwrap();
        drain(&mut s);
        s
    }

    fn reply(seq: u16, goal_id: u16, status: PlanStatus) -> Message {
        Message::Action(ActionReply {
            answers_seq: seq,
            goal_id,
            status,
            cost: 0.0,
            actions: heapless::Vec::new(),
        })
    }

    #[test]
    fn greets_every_500_ms_until_answered_and_gives_up_after_the_timeout() {
        let mut s = session();
        s.greet(0).unwrap();
        assert_eq!(drain(&mut s).len(), 1);
        assert_eq!(s.poll_timeout(), Some(500));
        s.handle_timeout(499).unwrap();
        assert!(drain(&mut s).is_empty(), "not due yet");
        s.handle_timeout(500).unwrap();
        assert_eq!(drain(&mut s).len(), 1);
        for t in (1000..30_000).step_by(500) {
            s.handle_timeout(t).unwrap();
            assert_eq!(drain(&mut s).len(), 1);
        }
        s.handle_timeout(30_000).unwrap();
        assert_eq!(s.poll_event(), Some(CameraEvent::HandshakeTimedOut));
        assert_eq!(s.state(), CameraState::Idle);
    }

    #[test]
    fn a_refused_hello_is_reported_with_its_fault() {
        let mut s = session();
        s.greet(0).unwrap();
        let f = Fault {
            code: FaultCode::TokenizerId,
            detail: 9,
        };
        s.handle_message(Message::Fault(f), 5).unwrap();
        assert_eq!(s.poll_event(), Some(CameraEvent::Refused(f)));
        assert_eq!(s.state(), CameraState::Idle);
    }

    #[test]
    fn a_quiet_wait_sends_heartbeats_retries_every_600_ms_and_times_out_after_5_s() {
        let mut s = ready();
        assert_eq!(s.observe(t8(1), 250, 0).unwrap(), 1);
        assert_eq!(drain(&mut s).len(), 1);
        let mut sent = std::vec::Vec::new();
        while let Some(t) = s.poll_timeout() {
            s.handle_timeout(t).unwrap();
            for m in drain(&mut s) {
                sent.push((t, matches!(m, Message::Heartbeat(_))));
            }
            if s.poll_event().is_some() {
                break;
            }
        }
        let heartbeats: std::vec::Vec<u64> =
            sent.iter().filter(|(_, hb)| *hb).map(|(t, _)| *t).collect();
        let retries: std::vec::Vec<u64> = sent
            .iter()
            .filter(|(_, hb)| !*hb)
            .map(|(t, _)| *t)
            .collect();
        assert_eq!(retries, [600, 1200, 1800, 2400, 3000, 3600, 4200, 4800]);
        assert_eq!(
            heartbeats,
            [500, 1100, 1700, 2300, 2900, 3500, 4100, 4700, 5000]
        );
        assert_eq!(s.counters().reply_timeouts, 1);
        assert_eq!(s.counters().observation_retries, 8);
    }

    #[test]
    fn the_reply_ends_the_wait_and_a_stale_stop_does_not() {
        let mut s = ready();
        s.observe(t8(1), 250, 0).unwrap();
        drain(&mut s);
        s.handle_message(reply(1, 7, PlanStatus::StaleObservation), 100)
            .unwrap();
        assert_eq!(s.poll_event(), None);
        assert!(s.is_waiting());
        s.handle_message(reply(0, 7, PlanStatus::Planned), 150)
            .unwrap();
        assert_eq!(s.poll_event(), None, "an answer to another observation");
        s.handle_message(reply(1, 7, PlanStatus::Planned), 200)
            .unwrap();
        assert!(matches!(s.poll_event(), Some(CameraEvent::Reply(a)) if a.answers_seq == 1));
        assert!(!s.is_waiting());
        assert_eq!(s.observe(t8(1), 500, 300).unwrap(), 2);
    }

    #[test]
    fn a_lost_goal_is_sent_again() {
        let mut s = ready();
        s.observe(t8(1), 250, 0).unwrap();
        drain(&mut s);
        // Planned for another goal: resend the goal, retry at once, do not report it.
        s.handle_message(reply(1, 6, PlanStatus::Planned), 100)
            .unwrap();
        assert_eq!(s.poll_event(), None);
        let out = drain(&mut s);
        assert!(
            matches!(&out[..], [Message::Goal(g), Message::Observation(o)] if g.goal_id == 7 && o.seq == 1)
        );
        // NoGoal: the reply ends the wait, and the goal goes out again.
        s.handle_message(reply(1, 0, PlanStatus::NoGoal), 150)
            .unwrap();
        assert!(matches!(s.poll_event(), Some(CameraEvent::Reply(_))));
        assert!(matches!(&drain(&mut s)[..], [Message::Goal(_)]));
        assert_eq!(s.counters().goal_resends, 2);
    }

    #[test]
    fn a_lost_session_greets_again_and_resends_the_goal_after_the_answer() {
        let mut s = ready();
        s.observe(t8(1), 250, 0).unwrap();
        drain(&mut s);
        let f = Fault {
            code: FaultCode::Unexpected,
            detail: 0,
        };
        s.handle_message(Message::Fault(f), 100).unwrap();
        assert_eq!(s.poll_event(), Some(CameraEvent::SessionLost { seq: 1 }));
        assert!(matches!(&drain(&mut s)[..], [Message::Hello(_)]));
        s.handle_message(planner_hello(), 120).unwrap();
        assert_eq!(s.poll_event(), Some(CameraEvent::Connected));
        assert!(matches!(&drain(&mut s)[..], [Message::Goal(g)] if g.goal_id == 7));
    }

    #[test]
    fn bad_tokens_and_busy_sessions_are_refused() {
        let mut s = ready();
        assert_eq!(
            s.observe(Tokens::T16(TokenFrame::new([0; 16])), 0, 0),
            Err(CameraError::TokenCount {
                expected: 8,
                found: 16
            })
        );
        assert_eq!(
            s.set_goal(1, t8(64_000)),
            Err(CameraError::TokenOutOfRange { token: 64_000 })
        );
        s.observe(t8(1), 0, 0).unwrap();
        assert_eq!(s.observe(t8(1), 0, 0), Err(CameraError::Busy));
        assert_eq!(session().observe(t8(1), 0, 0), Err(CameraError::Busy));
    }

    #[test]
    fn bytes_are_decoded_and_corrupt_frames_counted() {
        let mut s = session();
        s.greet(0).unwrap();
        drain(&mut s);
        let mut buf = [0u8; MAX_FRAME_LEN];
        let hello = crate::wire::encode(&planner_hello(), &mut buf)
            .unwrap()
            .to_vec();
        let mut flipped = hello.clone();
        flipped[4] ^= 0x01;
        let mut bytes = std::vec![0x13, 0x37, 0x00];
        bytes.extend(flipped);
        bytes.extend(hello);
        s.handle_bytes(&bytes, 10).unwrap();
        assert_eq!(s.counters().frames_rejected, 2);
        assert_eq!(s.poll_event(), Some(CameraEvent::Connected));
    }
}
