//! The camera side of a node test: the test tokenizer id, and builders and codecs of the
//! camera's messages.

use plan8_core::TokenFrame;
use plan8_core::wire::{
    self, FrameDecoder, Goal, Hello, MAX_FRAME_LEN, Message, Observation, PROTOCOL_VERSION, Role,
    Tokens,
};

/// The tokenizer id both ends agree on.
pub const TOKENIZER: u64 = 0x1234_5678_9abc_def0;

/// `m` as one frame on the wire.
///
/// # Panics
/// If `m` does not fit a frame (no message of the protocol is that long).
pub fn frame(m: &Message) -> Vec<u8> {
    let mut buf = [0u8; MAX_FRAME_LEN];
    wire::encode(m, &mut buf).unwrap().to_vec()
}

/// Every message in `bytes`.
///
/// # Panics
/// If a frame does not decode: the node must only write valid frames.
pub fn decode(bytes: &[u8]) -> Vec<Message> {
    let mut d = FrameDecoder::<MAX_FRAME_LEN>::new();
    bytes
        .iter()
        .filter_map(|&b| d.feed(b))
        .map(|r| r.unwrap())
        .collect()
}

/// The camera's Hello for `tokens` tokens of the default FSQ and tokenizer `id`.
///
/// # Panics
/// Never: the 6 default levels fit the Hello.
pub fn camera_hello(tokens: u8, id: u64) -> Message {
    let mut levels = heapless::Vec::new();
    levels.extend_from_slice(&[8, 8, 8, 5, 5, 5]).unwrap();
    Message::Hello(Hello {
        protocol_version: PROTOCOL_VERSION,
        role: Role::Camera,
        token_count: tokens,
        levels,
        tokenizer_id: id,
    })
}

/// Observation `seq` of `tokens`, stamped at the 250 ms tick `seq`.
pub fn obs(seq: u16, tokens: [u16; 8]) -> Message {
    Message::Observation(Observation {
        seq,
        timestamp_ms: u32::from(seq) * 250,
        tokens: Tokens::T8(TokenFrame::new(tokens)),
    })
}

/// Goal `id` of `tokens`.
pub fn goal(id: u16, tokens: [u16; 8]) -> Message {
    Message::Goal(Goal {
        goal_id: id,
        tokens: Tokens::T8(TokenFrame::new(tokens)),
    })
}
