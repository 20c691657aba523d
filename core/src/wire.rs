//! The serial wire protocol between the camera node and the planner node.
//!
//! Every message is one [`Message`], serialised with postcard, followed by a CRC-32 (Castagnoli,
//! little endian) of those bytes, COBS-encoded and terminated by a single `0x00`. A frame
//! therefore never contains `0x00` except as its delimiter, and a receiver that joins a stream
//! at any point, or loses bytes, resynchronises at the next delimiter.
//!
//! Sizes are known at compile time: [`MAX_FRAME_LEN`] bounds every frame, and an Observation of
//! 8 tokens takes at most [`MAX_OBSERVATION8_FRAME_LEN`] = 32 bytes on the wire (16 of them the
//! 128-bit token frame).
//!
//! Resynchronisation: [`FrameDecoder`] drops whatever it holds at each `0x00`. Bytes of garbage,
//! or a truncated frame whose delimiter was lost, merge with the frame that follows them; that
//! merged frame fails its CRC and is reported, and the first frame that starts after a delimiter
//! and arrives intact is decoded. A sender that wants to protect the frame after a known fault
//! (e.g. a write timeout) may emit an extra `0x00` first; empty frames are ignored.

use core::fmt;

use crc::{CRC_32_ISCSI, Crc};
use postcard::experimental::max_size::MaxSize;
use serde::{Deserialize, Serialize};

use crate::action::Action;
use crate::frame::TokenFrame;
use crate::fsq::{Fsq, FsqError, MAX_DIMS};

/// Version of this protocol; peers with different versions refuse each other in the handshake.
///
/// Version 2 added [`Message::StatsRequest`] and [`Message::Stats`]. The byte layout of every
/// message is written down, with test vectors, in `docs/wire.md`; a test regenerates those
/// vectors from this module, so a change of layout that keeps the version fails the tests.
pub const PROTOCOL_VERSION: u16 = 2;

/// Most planned actions an [`ActionReply`] carries.
pub const MAX_PLAN_STEPS: usize = 16;

/// The CRC used on every frame: CRC-32C (Castagnoli), which detects all burst errors up to 32
/// bits and has a larger Hamming distance than CRC-32 at these frame lengths.
pub const FRAME_CRC: Crc<u32> = Crc::<u32>::new(&CRC_32_ISCSI);

/// Bytes of CRC after the postcard payload.
const CRC_BYTES: usize = 4;

/// The token payload of an observation or a goal: 8 or 16 tokens, sent as raw little-endian
/// bytes.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, MaxSize)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum Tokens {
    /// An 8-token, 128-bit frame.
    T8(TokenFrame<8>),
    /// A 16-token, 256-bit frame.
    T16(TokenFrame<16>),
}

impl Tokens {
    /// Number of tokens (8 or 16).
    pub fn len(&self) -> usize {
        match self {
            Tokens::T8(_) => 8,
            Tokens::T16(_) => 16,
        }
    }

    /// Never true: a token payload always holds 8 or 16 tokens.
    pub fn is_empty(&self) -> bool {
        false
    }

    /// The token indices.
    pub fn as_slice(&self) -> &[u16] {
        match self {
            Tokens::T8(f) => &f.tokens,
            Tokens::T16(f) => &f.tokens,
        }
    }

    /// The frame as `TokenFrame<N>` when it holds exactly `N` tokens.
    pub fn to_frame<const N: usize>(&self) -> Option<TokenFrame<N>> {
        let s = self.as_slice();
        let tokens: [u16; N] = s.try_into().ok()?;
        Some(TokenFrame { tokens })
    }

    /// Checks every token against the codebook of `fsq`.
    pub fn validate(&self, fsq: &Fsq) -> Result<(), FsqError> {
        self.as_slice().iter().try_for_each(|&t| fsq.check(t))
    }
}

/// Which end of the link a node is.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, MaxSize)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum Role {
    /// Owns the camera and the tokenizer; sends observations and goals, applies actions.
    Camera,
    /// Owns the world model; answers observations with planned actions.
    Planner,
}

/// The handshake: both ends send one at start-up and after a reconnect, and refuse a peer whose
/// protocol, token count, FSQ levels or tokenizer differ from their own.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize, MaxSize)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct Hello {
    /// [`PROTOCOL_VERSION`] of the sender.
    pub protocol_version: u16,
    /// Which end the sender is.
    pub role: Role,
    /// Tokens per frame (8 or 16).
    pub token_count: u8,
    /// FSQ levels of the tokenizer.
    pub levels: heapless::Vec<u8, MAX_DIMS>,
    /// Hash that identifies the tokenizer; encoder and world model must agree on it.
    pub tokenizer_id: u64,
}

impl Hello {
    /// The `Hello` of this protocol version for a node of `role` whose tokenizer makes
    /// `token_count` tokens of `fsq`'s levels and has id `tokenizer_id`.
    pub fn new(role: Role, token_count: u8, fsq: &Fsq, tokenizer_id: u64) -> Self {
        let mut levels = heapless::Vec::new();
        for &l in fsq.levels() {
            // At most MAX_DIMS levels, the capacity of the vector.
            let _ = levels.push(l);
        }
        Self {
            protocol_version: PROTOCOL_VERSION,
            role,
            token_count,
            levels,
            tokenizer_id,
        }
    }
}

/// One camera observation, tokenized on the camera node.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, MaxSize)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct Observation {
    /// Sequence number, incremented per observation, wrapping at 2^16.
    pub seq: u16,
    /// Capture time on the camera's clock in milliseconds, wrapping at 2^32 (49.7 days).
    pub timestamp_ms: u32,
    /// The tokens of the image.
    pub tokens: Tokens,
}

/// The goal image's tokens.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, MaxSize)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct Goal {
    /// Identifies the goal, so that replies can say which goal they plan for.
    pub goal_id: u16,
    /// The tokens of the goal image.
    pub tokens: Tokens,
}

/// What an [`ActionReply`] means.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, MaxSize)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum PlanStatus {
    /// A plan for the current goal; execute its first action(s).
    Planned,
    /// Stop: no goal has been set.
    NoGoal,
    /// Stop: the history window is not yet full.
    HistoryFilling,
    /// Stop: the newest observation is older than the planner's deadline.
    StaleObservation,
    /// Stop: the planner failed (its world model returned an error).
    PlannerError,
}

impl PlanStatus {
    /// True for every status that asks the robot to stand still.
    pub fn is_stop(self) -> bool {
        self != PlanStatus::Planned
    }
}

/// The planner's answer to one observation.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, MaxSize)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct ActionReply {
    /// Sequence number of the observation this answers.
    pub answers_seq: u16,
    /// The goal the plan is for.
    pub goal_id: u16,
    /// What the reply means; every status but `Planned` carries no actions.
    pub status: PlanStatus,
    /// Latent cost of the chosen plan (0 when stopping).
    pub cost: f32,
    /// The planned actions, first to execute first.
    pub actions: heapless::Vec<Action, MAX_PLAN_STEPS>,
}

/// Keeps a link alive when there is nothing else to say.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, MaxSize)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct Heartbeat {
    /// Sender's uptime in milliseconds (wrapping).
    pub uptime_ms: u32,
}

/// Why a node refused its peer or a message.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, MaxSize)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum FaultCode {
    /// The protocol versions differ.
    ProtocolVersion,
    /// The token counts differ.
    TokenCount,
    /// The FSQ levels differ.
    Levels,
    /// The tokenizer ids differ.
    TokenizerId,
    /// A frame held a token outside the codebook.
    TokenOutOfRange,
    /// A message arrived that the state machine cannot take now (e.g. an observation before
    /// the handshake).
    Unexpected,
}

/// A refusal, with a code and a 32-bit detail (e.g. the peer's token count).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, MaxSize)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct Fault {
    /// What went wrong.
    pub code: FaultCode,
    /// Code-specific detail: the value that was refused.
    pub detail: u32,
}

/// A node's counters since it started, sent as [`Message::Stats`] in answer to a
/// [`Message::StatsRequest`]. Every counter wraps at 2^32.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize, MaxSize)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct NodeStats {
    /// Frames that decoded to a message (each keeps the link up).
    pub frames_ok: u32,
    /// Frames whose CRC did not match (corruption on the link).
    pub crc_failures: u32,
    /// Frames that failed COBS, overflowed the decoder, or passed their CRC but were no message
    /// of this protocol.
    pub decode_failures: u32,
    /// Faults sent (mismatched handshake, bad tokens, unexpected messages, dropped sessions).
    pub faults_sent: u32,
    /// Observations accepted into the history.
    pub observations: u32,
    /// Observations that a newer one superseded before their answer was made: never planned,
    /// never answered.
    pub superseded: u32,
    /// Plans made (including late ones).
    pub plans: u32,
    /// Plans whose observation grew older than the staleness bound while they ran: made, but
    /// sent as a `StaleObservation` stop instead of `Planned`.
    pub late_plans: u32,
    /// `StaleObservation` stops sent (late plans included).
    pub stale_stops: u32,
    /// Replies resent for a retransmitted or duplicated observation.
    pub replays: u32,
    /// Observations dropped because their sequence number was behind the newest one's.
    pub old_observations: u32,
    /// Stop replies sent (any status other than `Planned`).
    pub stops: u32,
    /// Times the link was declared down, by the link timeout or by the caller.
    pub link_downs: u32,
    /// Of those, the times no valid frame arrived within the link timeout.
    pub link_timeouts: u32,
    /// Sessions dropped by the camera's `Fault` or a mismatched `Hello` while ready.
    pub session_drops: u32,
    /// Goals accepted (and echoed back).
    pub goals: u32,
    /// Duration of the last plan in microseconds.
    pub last_plan_us: u32,
}

impl NodeStats {
    /// Frames rejected for any reason (CRC and decode failures).
    pub fn frames_rejected(&self) -> u32 {
        self.crc_failures.wrapping_add(self.decode_failures)
    }

    /// Counts a frame the decoder rejected with `e`.
    pub fn count_rejected(&mut self, e: WireError) {
        match e {
            WireError::Crc => self.crc_failures = self.crc_failures.wrapping_add(1),
            _ => self.decode_failures = self.decode_failures.wrapping_add(1),
        }
    }
}

/// Every message of the protocol.
///
/// Postcard writes the variant's index (below, from 0) as a varint before its fields, so new
/// variants are only ever appended.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, MaxSize)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum Message {
    /// Handshake.
    Hello(Hello),
    /// A tokenized camera image.
    Observation(Observation),
    /// The goal image's tokens.
    Goal(Goal),
    /// A plan, or a stop.
    Action(ActionReply),
    /// Link keep-alive.
    Heartbeat(Heartbeat),
    /// A refusal.
    Fault(Fault),
    /// Asks the peer for its counters; answered with [`Message::Stats`] in any state (also
    /// before the handshake, so a refused camera can read why).
    StatsRequest,
    /// The sender's counters.
    Stats(NodeStats),
}

/// Longest postcard payload of any message, before CRC and COBS.
pub const MAX_PAYLOAD_LEN: usize = Message::POSTCARD_MAX_SIZE;

/// Longest frame on the wire: payload, CRC, COBS overhead and the `0x00` delimiter.
pub const MAX_FRAME_LEN: usize = cobs::max_encoding_length(MAX_PAYLOAD_LEN + CRC_BYTES) + 1;

/// Longest Observation frame carrying 8 tokens: message tag, seq, timestamp, token tag and 16
/// token bytes, then CRC, COBS overhead and delimiter.
pub const MAX_OBSERVATION8_FRAME_LEN: usize = cobs::max_encoding_length(
    1 + u16::POSTCARD_MAX_SIZE + u32::POSTCARD_MAX_SIZE + 1 + 16 + CRC_BYTES,
) + 1;

const _: () = assert!(
    MAX_OBSERVATION8_FRAME_LEN <= 32,
    "an 8-token observation must fit 32 bytes on the wire"
);

/// What went wrong while encoding or decoding a frame.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum WireError {
    /// The output buffer was smaller than the frame.
    BufferTooSmall,
    /// A frame grew past the decoder's capacity before its delimiter; bytes up to the next
    /// delimiter were dropped.
    Overflow,
    /// The bytes between two delimiters were not valid COBS.
    Cobs,
    /// The CRC did not match: the frame was corrupted.
    Crc,
    /// The CRC matched but the payload is not a message of this protocol, or has trailing bytes.
    Malformed,
}

impl fmt::Display for WireError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            WireError::BufferTooSmall => "output buffer too small for the frame",
            WireError::Overflow => {
                "frame longer than the decoder's capacity (dropped up to the next delimiter)"
            }
            WireError::Cobs => "frame is not valid COBS",
            WireError::Crc => "frame failed its CRC check",
            WireError::Malformed => "frame passed its CRC but is not a valid message",
        })
    }
}

#[cfg(feature = "std")]
impl std::error::Error for WireError {}

/// Encodes `msg` as one frame (`COBS(postcard ‖ CRC) ‖ 0x00`) into `buf`; returns the frame.
pub fn encode<'a>(msg: &Message, buf: &'a mut [u8]) -> Result<&'a mut [u8], WireError> {
    use postcard::ser_flavors::{Cobs, Slice, crc::CrcModifier};
    let cobs = Cobs::try_new(Slice::new(buf)).map_err(|_| WireError::BufferTooSmall)?;
    postcard::serialize_with_flavor(msg, CrcModifier::new(cobs, FRAME_CRC.digest()))
        .map_err(|_| WireError::BufferTooSmall)
}

/// Decodes one COBS-encoded frame held in `frame` (without its delimiter), in place.
pub fn decode_in_place(frame: &mut [u8]) -> Result<Message, WireError> {
    let n = cobs::decode_in_place(frame).map_err(|_| WireError::Cobs)?;
    let raw = &frame[..n];
    if n < CRC_BYTES {
        return Err(WireError::Crc);
    }
    let (payload, crc) = raw.split_at(n - CRC_BYTES);
    if FRAME_CRC.checksum(payload).to_le_bytes() != crc {
        return Err(WireError::Crc);
    }
    match postcard::take_from_bytes::<Message>(payload) {
        Ok((msg, [])) => Ok(msg),
        _ => Err(WireError::Malformed),
    }
}

/// Streaming frame decoder with a fixed buffer of `CAP` bytes (use [`MAX_FRAME_LEN`]).
///
/// Feed it bytes as they arrive; it returns a message or an error at each delimiter and drops
/// whatever it holds there, so no corruption outlives the next `0x00`.
#[derive(Clone, Debug)]
pub struct FrameDecoder<const CAP: usize = MAX_FRAME_LEN> {
    buf: [u8; CAP],
    len: usize,
    overflowed: bool,
}

impl<const CAP: usize> Default for FrameDecoder<CAP> {
    fn default() -> Self {
        Self {
            buf: [0; CAP],
            len: 0,
            overflowed: false,
        }
    }
}

impl<const CAP: usize> FrameDecoder<CAP> {
    /// An empty decoder.
    pub fn new() -> Self {
        Self::default()
    }

    /// Takes one byte; returns `Some` at the end of a non-empty frame.
    pub fn feed(&mut self, byte: u8) -> Option<Result<Message, WireError>> {
        if byte != 0 {
            if self.len < CAP {
                self.buf[self.len] = byte;
                self.len += 1;
            } else {
                self.overflowed = true;
            }
            return None;
        }
        let len = core::mem::take(&mut self.len);
        if core::mem::take(&mut self.overflowed) {
            return Some(Err(WireError::Overflow));
        }
        if len == 0 {
            return None;
        }
        Some(decode_in_place(&mut self.buf[..len]))
    }

    /// Feeds bytes until one frame ends; returns the bytes consumed and that frame's result
    /// (`None` when `bytes` ran out first).
    pub fn feed_slice(&mut self, bytes: &[u8]) -> (usize, Option<Result<Message, WireError>>) {
        for (i, &b) in bytes.iter().enumerate() {
            if let Some(r) = self.feed(b) {
                return (i + 1, Some(r));
            }
        }
        (bytes.len(), None)
    }

    /// Bytes buffered towards the next frame.
    pub fn pending(&self) -> usize {
        self.len
    }

    /// Drops any partial frame (e.g. after the link was re-opened).
    pub fn reset(&mut self) {
        self.len = 0;
        self.overflowed = false;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn obs(seq: u16, ts: u32, t: u16) -> Message {
        Message::Observation(Observation {
            seq,
            timestamp_ms: ts,
            tokens: Tokens::T8(TokenFrame::new([t; 8])),
        })
    }

    #[test]
    fn worst_case_observation_of_8_tokens_is_32_bytes_on_the_wire() {
        let m = obs(u16::MAX, u32::MAX, 0xffff);
        let mut buf = [0u8; MAX_FRAME_LEN];
        let n = encode(&m, &mut buf).unwrap().len();
        assert!(n <= MAX_OBSERVATION8_FRAME_LEN, "{n}");
        assert_eq!(MAX_OBSERVATION8_FRAME_LEN, 32);
    }

    #[test]
    fn frame_holds_no_zero_but_its_delimiter() {
        let mut buf = [0u8; MAX_FRAME_LEN];
        let f = encode(&obs(0, 0, 0), &mut buf).unwrap();
        let (last, body) = f.split_last().unwrap();
        assert_eq!(*last, 0);
        assert!(body.iter().all(|&b| b != 0));
    }

    #[test]
    fn every_message_kind_roundtrips() {
        let mut levels = heapless::Vec::new();
        levels.extend_from_slice(&[8, 8, 8, 5, 5, 5]).unwrap();
        let mut actions = heapless::Vec::new();
        for _ in 0..MAX_PLAN_STEPS {
            actions.push(Action::new(0.5, -0.25, 0.125)).unwrap();
        }
        let msgs = [
            Message::Hello(Hello {
                protocol_version: PROTOCOL_VERSION,
                role: Role::Camera,
                token_count: 8,
                levels,
                tokenizer_id: u64::MAX,
            }),
            obs(7, 123_456, 63_999),
            Message::Goal(Goal {
                goal_id: 3,
                tokens: Tokens::T16(TokenFrame::new([5; 16])),
            }),
            Message::Action(ActionReply {
                answers_seq: 7,
                goal_id: 3,
                status: PlanStatus::Planned,
                cost: 0.25,
                actions,
            }),
            Message::Heartbeat(Heartbeat { uptime_ms: 99 }),
            Message::Fault(Fault {
                code: FaultCode::TokenizerId,
                detail: 42,
            }),
            Message::StatsRequest,
            Message::Stats(NodeStats {
                frames_ok: u32::MAX,
                last_plan_us: 123_456,
                ..NodeStats::default()
            }),
        ];
        let mut dec = FrameDecoder::<MAX_FRAME_LEN>::new();
        for m in msgs {
            let mut buf = [0u8; MAX_FRAME_LEN];
            let f = encode(&m, &mut buf).unwrap();
            assert!(f.len() <= MAX_FRAME_LEN);
            let (used, got) = dec.feed_slice(f);
            assert_eq!(used, f.len());
            assert_eq!(got, Some(Ok(m)));
        }
    }

    #[test]
    fn small_output_buffer_is_an_error() {
        assert_eq!(
            encode(&obs(1, 1, 1), &mut [0u8; 8]).unwrap_err(),
            WireError::BufferTooSmall
        );
    }

    #[test]
    fn overlong_frame_is_reported_once_and_the_next_frame_decodes() {
        let mut dec = FrameDecoder::<16>::new();
        for _ in 0..100 {
            assert_eq!(dec.feed(0x55), None);
        }
        assert_eq!(dec.feed(0), Some(Err(WireError::Overflow)));
        let mut buf = [0u8; 64];
        let f = encode(&Message::Heartbeat(Heartbeat { uptime_ms: 5 }), &mut buf).unwrap();
        assert_eq!(
            dec.feed_slice(f).1,
            Some(Ok(Message::Heartbeat(Heartbeat { uptime_ms: 5 })))
        );
    }

    #[test]
    fn repeated_delimiters_are_ignored() {
        let mut dec = FrameDecoder::<MAX_FRAME_LEN>::new();
        assert_eq!(dec.feed_slice(&[0, 0, 0]), (3, None));
    }
}
