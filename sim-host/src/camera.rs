//! The camera node: owns the simulated world and robot, renders, tokenizes, talks to the
//! planner in 128-bit token frames over a (possibly faulty) link, and applies the actions it
//! receives. It runs closed-loop MPC episodes: execute the first action of each plan, then
//! replan on the next observation.
//!
//! The protocol (handshake, goal resends, retransmissions, heartbeats, re-greeting) is
//! `plan8_core::camera::CameraSession`, the same state machine a camera board runs; this module
//! is its shell: it renders and tokenizes, moves the session's messages over a
//! [`CameraLink`] (fault injection, pacing, corruption accounting) and feeds it the time of the
//! link's clock.

use std::collections::HashSet;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use plan8_core::camera::{CameraConfig, CameraEvent, CameraSession};
use plan8_core::scan::{Scan, ScanConfig, ScanStep};
use plan8_core::wire::{
    self, ActionReply, FrameDecoder, MAX_FRAME_LEN, Message, PlanStatus, Tokens,
};
use plan8_core::{Action, ActionBounds, Fsq, LatentCost, TokenFrame};
use plan8_firmware_host::link::{Incoming, Link};
use plan8_firmware_host::node::plan_seed;

use crate::episode::EpisodeSpec;
use crate::episode::{closed_loop_success, position_error_m, yaw_error_rad};
use crate::error::{Result, SimError};
use crate::eval::oracle_locator::PoseTap;
use crate::link::LinkSim;
use crate::render::Renderer;
use crate::robot::Robot;
use crate::world::Pose;
use crate::world::World;

/// Turns one RGB frame into tokens.
pub trait FrameTokenizer {
    /// Tokens per frame.
    fn tokens(&self) -> usize;
    /// The FSQ of the tokens.
    fn fsq(&self) -> Fsq;
    /// Identifies the tokenizer (the handshake carries it).
    fn tokenizer_id(&self) -> u64;
    /// Tokenizes `rgb` (H×W×3) into `out` (cleared first).
    fn tokenize(&mut self, rgb: &[u8], out: &mut Vec<u16>) -> Result<()>;
}

impl FrameTokenizer for plan8_onnx::Encoder {
    fn tokens(&self) -> usize {
        self.info().tokens
    }
    fn fsq(&self) -> Fsq {
        self.info().fsq
    }
    fn tokenizer_id(&self) -> u64 {
        self.info().tokenizer_id
    }
    fn tokenize(&mut self, rgb: &[u8], out: &mut Vec<u16>) -> Result<()> {
        out.clear();
        out.resize(self.info().tokens, 0);
        self.encode(rgb, 1, out).map_err(SimError::from)
    }
}

/// Frames the planner wrote, before any fault: the oracle that tells a corrupt frame the camera
/// accepted from a good one (available when both ends run in one process).
pub type FrameOracle = Arc<Mutex<HashSet<Vec<u8>>>>;

/// What crossed the link, seen from the camera.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct CameraStats {
    /// Frames the camera sent.
    pub frames_sent: u64,
    /// Observation frames sent.
    pub observations_sent: u64,
    /// Bytes of observation frames sent (before faults).
    pub observation_bytes: u64,
    /// Longest observation frame, bytes on the wire.
    pub max_observation_frame_bytes: usize,
    /// Frames from the planner that the camera decoded.
    pub frames_received: u64,
    /// Frames from the planner that failed COBS, CRC or decoding.
    pub frames_rejected: u64,
    /// Frames that reached the planner corrupted and were rejected there (mirrored decoder).
    pub frames_rejected_by_planner: u64,
    /// Accepted frames that differ from every frame actually sent (both directions; the
    /// camera→planner direction is always checked, the other when an oracle is given).
    pub corrupt_frames_accepted: u64,
    /// Waits for a reply that ran out.
    pub reply_timeouts: u64,
    /// Observations sent again because their reply was late or planned for another goal
    /// (counted in `observations_sent` too).
    pub observation_retries: u64,
    /// Goals sent again because the planner had none or planned for an older one (its Goal
    /// frame was lost).
    pub goal_resends: u64,
}

/// The byte stream between a camera and its planner, and the clock the camera's timers run on.
///
/// [`OsTransport`] is a real link (pipe, pty, serial port) on the wall clock; an evaluation in
/// lockstep (`crate::eval::lockstep`) drives the planner node in the caller's thread on a simulated
/// clock that only moves while the camera waits, so results do not depend on the machine's load.
pub trait CameraTransport {
    /// Writes `bytes` to the planner.
    fn write(&mut self, bytes: &[u8]) -> Result<()>;
    /// Bytes from the planner, waiting up to `timeout` for them; `None` when nothing came.
    fn read(&mut self, timeout: Duration) -> Result<Option<Vec<u8>>>;
    /// Milliseconds on this transport's clock (monotonic, from an arbitrary origin).
    fn now_ms(&self) -> u64;
}

/// A real link on the wall clock.
pub struct OsTransport {
    link: Link,
    started: Instant,
}

impl OsTransport {
    /// Wraps `link`; its clock reads 0 now.
    pub fn new(link: Link) -> Self {
        Self {
            link,
            started: Instant::now(),
        }
    }
}

impl CameraTransport for OsTransport {
    fn write(&mut self, bytes: &[u8]) -> Result<()> {
        self.link
            .writer
            .write_all(bytes)
            .map_err(|e| SimError::link_io("write to the planner", e))?;
        self.link
            .writer
            .flush()
            .map_err(|e| SimError::link_io("flush to the planner", e))
    }

    fn read(&mut self, timeout: Duration) -> Result<Option<Vec<u8>>> {
        match self.link.rx_recv(timeout) {
            None => Ok(None),
            Some(Incoming::Down(why)) => Err(SimError::Link(format!(
                "link to the planner is down: {why}"
            ))),
            Some(Incoming::Bytes(raw)) => Ok(Some(raw)),
        }
    }

    fn now_ms(&self) -> u64 {
        self.started.elapsed().as_millis() as u64
    }
}

/// The camera end of a link: encodes, injects faults, paces at the baud rate, and decodes.
pub struct CameraLink {
    transport: Box<dyn CameraTransport>,
    to_planner: Option<LinkSim>,
    from_planner: Option<LinkSim>,
    pace: bool,
    decoder: FrameDecoder<MAX_FRAME_LEN>,
    mirror: FrameDecoder<MAX_FRAME_LEN>,
    sent: HashSet<Vec<u8>>,
    oracle: Option<FrameOracle>,
    inbox: std::collections::VecDeque<Message>,
    stats: CameraStats,
}

impl CameraLink {
    /// Wraps `link`; faults in each direction are applied here, at the camera, so the link
    /// itself can be a clean pipe or pty. With `pace`, sends sleep for the bytes' transit time.
    pub fn new(
        link: Link,
        to_planner: Option<LinkSim>,
        from_planner: Option<LinkSim>,
        pace: bool,
        oracle: Option<FrameOracle>,
    ) -> Self {
        Self::with_transport(
            Box::new(OsTransport::new(link)),
            to_planner,
            from_planner,
            pace,
            oracle,
        )
    }

    /// As [`CameraLink::new`], over any transport (e.g. a lockstep planner).
    pub fn with_transport(
        transport: Box<dyn CameraTransport>,
        to_planner: Option<LinkSim>,
        from_planner: Option<LinkSim>,
        pace: bool,
        oracle: Option<FrameOracle>,
    ) -> Self {
        Self {
            transport,
            to_planner,
            from_planner,
            pace,
            decoder: FrameDecoder::new(),
            mirror: FrameDecoder::new(),
            sent: HashSet::new(),
            oracle,
            inbox: Default::default(),
            stats: CameraStats::default(),
        }
    }

    /// What crossed the link so far. Retries, goal resends and reply timeouts are the
    /// protocol's, counted by the camera's session: read them from `Camera::stats`.
    pub fn stats(&self) -> &CameraStats {
        &self.stats
    }

    /// What the simulated link did in each direction (camera→planner, planner→camera).
    pub fn link_stats(
        &self,
    ) -> (
        Option<crate::link::LinkStats>,
        Option<crate::link::LinkStats>,
    ) {
        (
            self.to_planner.as_ref().map(|l| *l.stats()),
            self.from_planner.as_ref().map(|l| *l.stats()),
        )
    }

    /// Sends one message.
    pub fn send(&mut self, msg: &Message) -> Result<()> {
        let mut buf = [0u8; MAX_FRAME_LEN];
        let frame = wire::encode(msg, &mut buf)
            .map_err(SimError::from)?
            .to_vec();
        self.stats.frames_sent += 1;
        if let Message::Observation(_) = msg {
            self.stats.observations_sent += 1;
            self.stats.observation_bytes += frame.len() as u64;
            self.stats.max_observation_frame_bytes =
                self.stats.max_observation_frame_bytes.max(frame.len());
        }
        self.sent.insert(frame.clone());
        let bytes = match &mut self.to_planner {
            Some(sim) => {
                let mut out = Vec::with_capacity(frame.len() + 8);
                sim.carry(&frame, &mut out);
                if self.pace {
                    std::thread::sleep(Duration::from_secs_f64(sim.transit_s(out.len())));
                }
                out
            }
            None => frame,
        };
        // Decode what the planner will see, to count corruption it accepts or rejects.
        for &b in &bytes {
            match self.mirror.feed(b) {
                Some(Ok(m)) if !self.is_sent(&m) => self.stats.corrupt_frames_accepted += 1,
                Some(Ok(_)) | None => {}
                Some(Err(_)) => self.stats.frames_rejected_by_planner += 1,
            }
        }
        self.transport.write(&bytes)
    }

    /// Milliseconds on the transport's clock.
    pub fn now_ms(&self) -> u64 {
        self.transport.now_ms()
    }

    fn is_sent(&self, m: &Message) -> bool {
        let mut buf = [0u8; MAX_FRAME_LEN];
        wire::encode(m, &mut buf).is_ok_and(|f| self.sent.contains(&*f))
    }

    /// The next message from the planner, waiting up to `timeout`.
    pub fn recv(&mut self, timeout: Duration) -> Result<Option<Message>> {
        let deadline = self.now_ms() + timeout.as_millis() as u64;
        loop {
            if let Some(m) = self.inbox.pop_front() {
                return Ok(Some(m));
            }
            let left = deadline.saturating_sub(self.now_ms());
            if left == 0 {
                return Ok(None);
            }
            match self.transport.read(Duration::from_millis(left))? {
                None => return Ok(None),
                Some(raw) => {
                    let bytes = match &mut self.from_planner {
                        Some(sim) => {
                            let mut out = Vec::with_capacity(raw.len() + 8);
                            sim.carry(&raw, &mut out);
                            out
                        }
                        None => raw,
                    };
                    for &b in &bytes {
                        match self.decoder.feed(b) {
                            Some(Ok(m)) => {
                                self.stats.frames_received += 1;
                                if let Some(o) = &self.oracle {
                                    let mut buf = [0u8; MAX_FRAME_LEN];
                                    let known = wire::encode(&m, &mut buf).is_ok_and(|f| {
                                        o.lock().is_ok_and(|set| set.contains(&f.to_vec()))
                                    });
                                    if !known {
                                        self.stats.corrupt_frames_accepted += 1;
                                    }
                                }
                                self.inbox.push_back(m);
                            }
                            Some(Err(_)) => self.stats.frames_rejected += 1,
                            None => {}
                        }
                    }
                }
            }
        }
    }
}

/// Options of the closed loop.
#[derive(Clone, Copy, Debug)]
pub struct LoopOptions {
    /// How long to wait for the planner's answer to one observation before a safe stop.
    pub reply_timeout: Duration,
    /// Within that wait, send the same observation again (same sequence number) when no reply
    /// came for this long: the frame or its reply was lost on the link. The planner answers a
    /// retransmission with the reply it already made, without planning again. The robot
    /// stands still while it waits, so the observation still describes where it is.
    pub retry_after: Duration,
    /// Actions of each plan executed before replanning (1 = MPC).
    pub execute: usize,
    /// How long to keep greeting before giving up on the handshake.
    pub handshake_timeout: Duration,
    /// A planner in this process ([`Camera::run_episode_local`]) scans in place first when a
    /// goal's first view is far from it, as the planner node does with this configuration
    /// ([`plan8_core::scan`]); `None`: no scan. The planner node over the link takes its scan
    /// from its own configuration.
    pub scan: Option<ScanConfig>,
    /// The latent cost by which that scan judges the camera's views against the goal's (the
    /// planner's).
    pub scan_cost: LatentCost,
}

impl Default for LoopOptions {
    fn default() -> Self {
        Self {
            reply_timeout: Duration::from_secs(5),
            retry_after: Duration::from_millis(600),
            execute: 1,
            handshake_timeout: Duration::from_secs(30),
            scan: None,
            scan_cost: LatentCost::L1,
        }
    }
}

/// The result of one closed-loop episode.
#[derive(Clone, Debug)]
pub struct EpisodeOutcome {
    /// The task.
    pub spec: EpisodeSpec,
    /// Final pose within 0.5 m and 0.35 rad of the goal.
    pub success: bool,
    /// Where the robot ended.
    pub final_pose: Pose,
    /// Distance from the goal at the end, metres.
    pub position_error_m: f32,
    /// Heading error at the end, radians.
    pub yaw_error_rad: f32,
    /// Steps taken (each 0.25 s, a stop included).
    pub steps: u32,
    /// Every pose, start first.
    pub executed: Vec<Pose>,
    /// Observation-to-action times of planned replies, milliseconds.
    pub reply_ms: Vec<f64>,
    /// Replies that asked for a stop or never came.
    pub stops: u32,
}

/// The camera: world, robot, renderer, tokenizer and link.
pub struct Camera<T: FrameTokenizer> {
    world: World,
    renderer: Renderer,
    tokenizer: T,
    link: CameraLink,
    opts: LoopOptions,
    session: CameraSession,
    ticks: u32,
    goal_id: u16,
    /// Whether an observation has been numbered since the last handshake (the planner then
    /// drops one numbered behind it), so that sequence numbers may only move forward.
    numbered: bool,
    tokens: Vec<u16>,
    /// The last rendered frame (RGB), for pictures.
    pub last_frame: Vec<u8>,
    /// Where observation and goal poses are published for an oracle locator; `None`: nowhere.
    pose_tap: Option<PoseTap>,
}

/// Control ticks reserved per episode by [`Camera::start_episode_at`] (an episode of goals `K`
/// steps away takes at most 3 + 3 K ticks).
pub const PAIRED_EPISODE_TICKS: u32 = 1024;
/// Sequence numbers reserved per episode by [`Camera::start_episode_at`] (resends reuse theirs).
pub const PAIRED_EPISODE_SEQS: u16 = 1024;

/// The paired index of episode `episode` of world `world_seed` when every world has
/// `episodes_per_world` (for [`Camera::start_episode_at`]): a function of the world and the
/// episode alone, consecutive over consecutive worlds, so that a world's episodes get the same
/// plan seeds in every run that holds them.
pub fn paired_episode_index(world_seed: u64, episodes_per_world: u32, episode: u32) -> u32 {
    (world_seed as u32)
        .wrapping_mul(episodes_per_world)
        .wrapping_add(episode)
}

impl<T: FrameTokenizer> Camera<T> {
    /// Moves the tick counter, the observation sequence number and the goal id to the base
    /// of episode `index` ([`PAIRED_EPISODE_TICKS`] and [`PAIRED_EPISODE_SEQS`] per episode;
    /// the episode's goal id is `index + 1`), so that the plan seeds of the episode that
    /// follows depend on its index alone, not on how many ticks or episodes came before it:
    /// two runs that part in one episode (a stop on a faulty link, an earlier success) stay
    /// paired in the ones after it, and an evaluation that numbers episodes by their world
    /// ([`paired_episode_index`]) plans a world's episodes alike whichever worlds it ran
    /// first. Sequence numbers wrap every 64 episodes; the goal id in every seed keeps those
    /// apart. Before the session's first observation the sequence number is set outright (a
    /// handshake resets the planner's numbering); after it, it only moves forward (the planner
    /// drops an observation older than its newest): should the last episode have used more
    /// than its share, the base moves on by whole shares, and that episode's successors are
    /// no longer paired.
    pub fn start_episode_at(&mut self, index: u32) {
        self.ticks = index.wrapping_mul(PAIRED_EPISODE_TICKS);
        // Each episode takes the next goal id first (`index + 1`), unless that is the goal id
        // now: the planner would take the goal for the one it holds.
        let before = index as u16;
        if before.wrapping_add(1) != self.goal_id {
            self.goal_id = before;
        }
        let mut seq = (index as u16).wrapping_mul(PAIRED_EPISODE_SEQS);
        let now = self.session.seq();
        while self.numbered && (seq.wrapping_sub(now) as i16) < 0 {
            seq = seq.wrapping_add(PAIRED_EPISODE_SEQS);
        }
        self.session.skip_seq(seq.wrapping_sub(now));
    }

    /// A camera over `link`.
    pub fn new(
        world: World,
        renderer: Renderer,
        tokenizer: T,
        link: CameraLink,
        opts: LoopOptions,
    ) -> Self {
        let ms = |d: Duration| u32::try_from(d.as_millis()).unwrap_or(u32::MAX);
        let mut cfg = CameraConfig::new(
            tokenizer.fsq(),
            u8::try_from(tokenizer.tokens()).unwrap_or(u8::MAX),
            tokenizer.tokenizer_id(),
        );
        cfg.reply_timeout_ms = ms(opts.reply_timeout);
        cfg.retry_after_ms = ms(opts.retry_after);
        cfg.handshake_timeout_ms = ms(opts.handshake_timeout);
        Self {
            world,
            renderer,
            tokenizer,
            link,
            opts,
            session: CameraSession::new(cfg),
            ticks: 0,
            goal_id: 0,
            numbered: false,
            tokens: Vec::new(),
            last_frame: Vec::new(),
            pose_tap: None,
        }
    }

    /// Publishes every observation's pose and every episode's goal pose into `tap` from now
    /// on, for a planner that locates the goal from them
    /// ([`crate::eval::oracle_locator::OracleLocated`]).
    pub fn set_pose_tap(&mut self, tap: PoseTap) {
        self.pose_tap = Some(tap);
    }

    /// Link counters, with the protocol's (retries, goal resends, reply timeouts).
    pub fn stats(&self) -> CameraStats {
        let c = self.session.counters();
        CameraStats {
            reply_timeouts: u64::from(c.reply_timeouts),
            observation_retries: u64::from(c.observation_retries),
            goal_resends: u64::from(c.goal_resends),
            ..*self.link.stats()
        }
    }

    /// Moves the camera (and its robot) to another world.
    pub fn set_world(&mut self, world: World) {
        self.world = world;
    }

    /// The world.
    pub fn world(&self) -> &World {
        &self.world
    }

    /// The link.
    pub fn link(&self) -> &CameraLink {
        &self.link
    }

    /// Writes what the session queued.
    fn transmit(&mut self) -> Result<()> {
        while let Some(m) = self.session.poll_transmit() {
            self.link.send(&m)?;
        }
        Ok(())
    }

    /// Moves the session's messages over the link and feeds it what comes back and the
    /// link's time, until it reports an event.
    fn next_event(&mut self) -> Result<CameraEvent> {
        loop {
            self.transmit()?;
            if let Some(e) = self.session.poll_event() {
                return Ok(e);
            }
            let at = self.session.poll_timeout().ok_or_else(|| {
                SimError::Link("the camera session is idle: nothing to wait for".into())
            })?;
            let now = self.link.now_ms();
            if now >= at {
                self.session.handle_timeout(now).map_err(SimError::from)?;
                continue;
            }
            match self.link.recv(Duration::from_millis(at - now))? {
                Some(m) => self.session.handle_message(m, self.link.now_ms()),
                None => self.session.handle_timeout(self.link.now_ms()),
            }
            .map_err(SimError::from)?;
        }
    }

    /// Waits for the end of a greeting: Ok once the planner answered, an error naming the
    /// refusal or the timeout.
    fn greeted(&mut self) -> Result<()> {
        loop {
            match self.next_event()? {
                CameraEvent::Connected => return Ok(()),
                CameraEvent::Refused(f) => {
                    return Err(SimError::Link(format!(
                        "the planner refused the handshake: {:?} (detail {})",
                        f.code, f.detail
                    )));
                }
                CameraEvent::HandshakeTimedOut => {
                    return Err(SimError::Link(format!(
                        "no handshake with the planner within {:?}",
                        self.opts.handshake_timeout
                    )));
                }
                _ => {}
            }
        }
    }

    /// Greets the planner until it greets back; a refusal is an error naming its reason.
    pub fn handshake(&mut self) -> Result<()> {
        self.numbered = false;
        self.session
            .greet(self.link.now_ms())
            .map_err(SimError::from)?;
        self.greeted()
    }

    fn tokens_of(&mut self, pose: Pose) -> Result<Tokens> {
        let frame = self.renderer.render(&self.world, pose)?;
        self.last_frame = frame.into_bytes();
        self.tokenizer
            .tokenize(&self.last_frame, &mut self.tokens)?;
        match self.tokens.len() {
            8 => Ok(Tokens::T8(TokenFrame::new(
                self.tokens[..]
                    .try_into()
                    .map_err(|_| SimError::Model("8 tokens".into()))?,
            ))),
            16 => Ok(Tokens::T16(TokenFrame::new(
                self.tokens[..]
                    .try_into()
                    .map_err(|_| SimError::Model("16 tokens".into()))?,
            ))),
            n => Err(SimError::Model(format!(
                "the tokenizer made {n} tokens per frame; the wire carries 8 or 16"
            ))),
        }
    }

    /// Sends one observation of `pose` and waits for the reply that answers it; on a refusal
    /// or a lost goal, greets and sends the goal again (the session does).
    fn observe(&mut self, pose: Pose) -> Result<(Option<ActionReply>, f64)> {
        let tokens = self.tokens_of(pose)?;
        if let Some(tap) = &self.pose_tap {
            tap.set_robot(pose);
            tap.set_robot_view(&self.last_frame);
        }
        // The simulated camera's clock: one control tick of 250 ms per observation, so that
        // the planner's seeds (which mix in the timestamp) repeat from run to run and match
        // between a clean and a faulty link.
        self.ticks = self.ticks.wrapping_add(1);
        let ts = self.ticks.wrapping_mul(250);
        self.numbered = true;
        // Latency is wall time; the protocol's timers run on the link's clock (simulated in
        // lockstep evaluations).
        let sent_at = Instant::now();
        let elapsed = |t: Instant| t.elapsed().as_secs_f64() * 1e3;
        self.session
            .observe(tokens, ts, self.link.now_ms())
            .map_err(SimError::from)?;
        loop {
            match self.next_event()? {
                CameraEvent::Reply(a) => return Ok((Some(a), elapsed(sent_at))),
                CameraEvent::ReplyTimedOut { .. } => return Ok((None, elapsed(sent_at))),
                // The planner lost our handshake (e.g. our Hello was corrupted, or it timed
                // the link out) and refused the observation: the session greets again and
                // resends the goal; the caller observes anew.
                CameraEvent::SessionLost { .. } => {
                    self.greeted()?;
                    return Ok((None, elapsed(sent_at)));
                }
                _ => {}
            }
        }
    }

    /// Runs one closed-loop episode with the planner at the other end of the link; `on_step`
    /// sees every step (for progress output).
    pub fn run_episode(
        &mut self,
        spec: EpisodeSpec,
        on_step: impl FnMut(u32, Pose, Option<&ActionReply>),
    ) -> Result<EpisodeOutcome> {
        let robot = Robot::new(&self.world, spec.start)?;
        // The robot has stood still for the history window: observations without steps,
        // before the goal is given, so that the planner's answers to them (which the robot
        // does not carry out) belong to the goal before. A planner that scans in place for
        // the new goal (`plan8_core::scan`) counts only the turns the robot makes.
        for _ in 0..3 {
            self.observe(robot.pose())?;
        }
        self.goal_id = self.goal_id.wrapping_add(1);
        let goal_tokens = self.tokens_of(spec.goal)?;
        if let Some(tap) = &self.pose_tap {
            tap.set_goal(spec.goal);
            tap.set_goal_view(&self.last_frame);
        }
        self.session
            .set_goal(self.goal_id, goal_tokens)
            .map_err(SimError::from)?;
        self.transmit()?;
        let execute = self.opts.execute.max(1);
        self.episode_loop(spec, robot, on_step, |cam, pose| {
            let (reply, ms) = cam.observe(pose)?;
            let planned = match &reply {
                Some(a) if a.status == PlanStatus::Planned && !a.actions.is_empty() => {
                    Some(a.actions.iter().take(execute).copied().collect())
                }
                _ => None,
            };
            Ok((planned, ms, reply))
        })
    }

    /// Runs one closed-loop episode with a planner in this process instead of the link (e.g.
    /// one on oracle dynamics): each control tick, `planner` plans from the true pose and its
    /// first `execute` actions are carried out. Sequence numbers, tick timestamps and goal ids
    /// advance as in [`Camera::run_episode`], so the plan seeds of a tick are the same. With a
    /// scan in the options, the camera's own tokens drive it as the planner node's do: a tick
    /// it turns is not planned, and the planner restarts its history where it ends.
    pub fn run_episode_local(
        &mut self,
        spec: EpisodeSpec,
        planner: &mut dyn LocalPlanner,
        on_step: impl FnMut(u32, Pose, Option<&ActionReply>),
    ) -> Result<EpisodeOutcome> {
        self.goal_id = self.goal_id.wrapping_add(1);
        planner.set_goal(&self.world, spec.goal)?;
        let mut scan = match self.opts.scan {
            Some(c) => Some((Scan::new(c), self.tokens_of(spec.goal)?)),
            None => None,
        };
        let robot = Robot::new(&self.world, spec.start)?;
        // The history observations of `run_episode`.
        self.numbered = true;
        self.session.skip_seq(3);
        self.ticks = self.ticks.wrapping_add(3);
        let execute = self.opts.execute.max(1);
        self.episode_loop(spec, robot, on_step, |cam, pose| {
            cam.session.skip_seq(1);
            cam.ticks = cam.ticks.wrapping_add(1);
            let seed = plan_seed(cam.goal_id, cam.session.seq(), cam.ticks.wrapping_mul(250));
            let t = Instant::now();
            // Once the scan is done, its steps say plan whatever the cost: no frame to encode.
            if let Some((scan, goal)) = scan.as_mut().filter(|(s, _)| !s.is_done()) {
                let now = cam.tokens_of(pose)?;
                let cost = cam
                    .opts
                    .scan_cost
                    .frame_distance(&cam.tokenizer.fsq(), now.as_slice(), goal.as_slice())
                    .map_err(SimError::from)?;
                let at_start = scan.is_at_start();
                let remember = scan.config().remember_goal;
                let locate = || {
                    planner
                        .locate_goal(now.as_slice(), goal.as_slice())
                        .map(|l| l.dyaw_rad)
                };
                match scan.step_located(cost, locate) {
                    ScanStep::Turn(turn) => {
                        let turn = ActionBounds::ROBOT.clamp(Action::new(0.0, 0.0, turn));
                        if remember {
                            planner.scan_turned(now.as_slice(), goal.as_slice(), at_start, turn);
                        }
                        let ms = t.elapsed().as_secs_f64() * 1e3;
                        return Ok((Some(vec![turn]), ms, None));
                    }
                    ScanStep::Plan {
                        restart_history: true,
                    } => planner.restart_history(&cam.world, pose)?,
                    ScanStep::Plan { .. } => {}
                }
            }
            let actions = planner.plan(&cam.world, pose, seed)?;
            let ms = t.elapsed().as_secs_f64() * 1e3;
            Ok((Some(actions.into_iter().take(execute).collect()), ms, None))
        })
    }

    /// The episode loop shared by both planners: `decide` gives the actions to carry out at a
    /// pose (`None`: stop for a tick), the decision's latency and the reply it came from.
    fn episode_loop(
        &mut self,
        spec: EpisodeSpec,
        mut robot: Robot,
        mut on_step: impl FnMut(u32, Pose, Option<&ActionReply>),
        mut decide: impl FnMut(&mut Self, Pose) -> Result<Decision>,
    ) -> Result<EpisodeOutcome> {
        let mut executed = vec![robot.pose()];
        let (mut reply_ms, mut stops, mut steps) = (Vec::new(), 0u32, 0u32);
        while steps < spec.step_budget() && !closed_loop_success(robot.pose(), spec.goal) {
            let (planned, ms, reply) = decide(self, robot.pose())?;
            let planned: Vec<Action> = match planned {
                Some(p) if !p.is_empty() => {
                    reply_ms.push(ms);
                    p
                }
                _ => {
                    stops += 1;
                    vec![Action::STOP]
                }
            };
            for a in planned {
                robot.step(&self.world, a);
                steps += 1;
                executed.push(robot.pose());
                if closed_loop_success(robot.pose(), spec.goal) || steps >= spec.step_budget() {
                    break;
                }
            }
            on_step(steps, robot.pose(), reply.as_ref());
        }
        let final_pose = robot.pose();
        Ok(EpisodeOutcome {
            spec,
            success: closed_loop_success(final_pose, spec.goal),
            final_pose,
            position_error_m: position_error_m(final_pose, spec.goal),
            yaw_error_rad: yaw_error_rad(final_pose, spec.goal),
            steps,
            executed,
            reply_ms,
            stops,
        })
    }
}

/// What one control tick decided: actions to execute (`None`: stop), the decision's latency in
/// milliseconds, and the planner's reply when it came over the link.
type Decision = (Option<Vec<Action>>, f64, Option<ActionReply>);

/// A planner that runs beside the camera and sees the true world (for evaluation).
pub trait LocalPlanner {
    /// A new episode's goal pose in `world`; forgets any warm start.
    fn set_goal(&mut self, world: &World, goal: Pose) -> Result<()>;
    /// The actions to take from `pose`, planned with `seed`.
    fn plan(&mut self, world: &World, pose: Pose, seed: u64) -> Result<Vec<Action>>;
    /// A scan in place ended at `pose` ([`plan8_core::scan`]): forget the frames of the turn,
    /// as the planner node restarts its history from the frame the scan ended on. Nothing to
    /// do for a planner without a history (the default).
    fn restart_history(&mut self, _world: &World, _pose: Pose) -> Result<()> {
        Ok(())
    }
    /// The scan turned the robot in place by `turn` at the view `now` (the scan's first turn
    /// when `first`): a planner that remembers the goal through a scan, as the planner node
    /// does ([`plan8_core::memory`]), carries it. Nothing to do for the others (the default).
    fn scan_turned(&mut self, _now: &[u16], _goal: &[u16], _first: bool, _turn: Action) {}
    /// Where the planner's goal locator puts the goal from the frame `now`
    /// ([`plan8_core::WorldModel::locate_goal`]), for the scan's located-heading trigger;
    /// `None` (the default) for a planner without one, whose scan the cost alone starts.
    fn locate_goal(&self, _now: &[u16], _goal: &[u16]) -> Option<Action> {
        None
    }
    /// Called once after the last episode: writes what the planner recorded, if anything.
    fn finish(&mut self) -> Result<()> {
        Ok(())
    }
    /// The ranking audit's rows, for a planner that audits its world model's ranking
    /// ([`crate::eval::ranking`]); `None` for the others.
    fn ranking(&self) -> Option<&[crate::eval::ranking::IterationAudit]> {
        None
    }
}
