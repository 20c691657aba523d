//! Arbitrary messages into the planner node's state machine. The input is cut into pieces
//! (a length byte, then that many bytes); each piece is framed as the link would carry it,
//! with a valid CRC and COBS, so that it passes the frame checks and reaches postcard and the
//! protocol: Hellos with any versions, token counts, levels and ids, goals and observations
//! with any tokens, sequence numbers and times, in any order. Between pieces the clock moves
//! (by the piece's first byte, in units of 50 ms) and the timers run. When the input's first
//! byte is odd, a matching Hello and a Goal go first, so that the fuzzer starts in the ready
//! state and reaches observations and plans at once; when its second bit is set, the node scans
//! in place for far goals (`plan8_core::scan`, a low trigger so that most goals start a scan).
//! The node must never panic and never fail to write its replies; every reply it writes must
//! decode.
#![no_main]

use std::cell::Cell;
use std::rc::Rc;

use libfuzzer_sys::fuzz_target;
use plan8_core::analytic::AnalyticWorldModel;
use plan8_core::scan::ScanConfig;
use plan8_core::wire::{FRAME_CRC, FrameDecoder, Goal, MAX_FRAME_LEN, Message, Tokens, encode};
use plan8_core::{CemConfig, Fsq, TokenFrame};
use plan8_firmware_host::NodeConfig;
use plan8_tests::camera::camera_hello;
use plan8_tests::ManualClock;
use plan8_tests::profiles::{TinyNode, tiny_node};

const TOKENIZER: u64 = 0x0123_4567_89ab_cdef;

type Node = TinyNode<AnalyticWorldModel<8, 4, 12>, ManualClock>;

fuzz_target!(|data: &[u8]| {
    let fsq = Fsq::default_levels();
    let time = Rc::new(Cell::new(0u64));
    let cem = CemConfig {
        population: 4,
        elites: 2,
        rollouts: 3,
        horizon: 2,
        ..CemConfig::closed_loop(8)
    };
    let mut cfg = NodeConfig::new(fsq, TOKENIZER);
    if data.first().is_some_and(|b| b & 2 == 2) {
        cfg.scan = Some(ScanConfig {
            trigger_cost: 0.5,
            ..ScanConfig::closed_loop()
        });
    }
    let mut node: Node = tiny_node(cfg, cem, &time);
    let mut out = Vec::new();
    node.start(&mut out).expect("writes to a Vec");
    if data.first().is_some_and(|b| b & 1 == 1) {
        let hello = camera_hello(8, TOKENIZER);
        let goal = Message::Goal(Goal {
            goal_id: 1,
            tokens: Tokens::T8(TokenFrame::new([7; 8])),
        });
        for m in [hello, goal] {
            let mut buf = [0u8; MAX_FRAME_LEN];
            let f = encode(&m, &mut buf).expect("fits");
            node.on_bytes(f, &mut out).expect("writes to a Vec");
        }
    }
    let mut rest = data;
    let mut raw = Vec::new();
    // A piece is at most 255 bytes, plus 4 of CRC.
    let mut framed = vec![0u8; cobs::max_encoding_length(255 + 4) + 1];
    while let Some((&len, tail)) = rest.split_first() {
        let n = usize::from(len).min(tail.len());
        let (piece, tail) = tail.split_at(n);
        rest = tail;
        raw.clear();
        raw.extend_from_slice(piece);
        raw.extend_from_slice(&FRAME_CRC.checksum(piece).to_le_bytes());
        let k = cobs::encode(&raw, &mut framed);
        framed[k] = 0;
        node.on_bytes(&framed[..=k], &mut out)
            .expect("writes to a Vec");
        let dt = u64::from(piece.first().copied().unwrap_or(0)) * 50_000;
        time.set(time.get() + dt);
        node.poll(&mut out).expect("writes to a Vec");
    }
    let mut d = FrameDecoder::<MAX_FRAME_LEN>::new();
    for &b in &out {
        if let Some(r) = d.feed(b) {
            r.expect("every reply the node writes decodes");
        }
    }
});
