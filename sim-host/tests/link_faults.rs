//! Observation frames through the simulated link at high fault rates: the frame decoder never
//! accepts a corrupt frame, and on a clean link it accepts every one.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use plan8_core::TokenFrame;
use plan8_core::wire::{self, FrameDecoder, MAX_FRAME_LEN, Message, Observation, Tokens};
use plan8_sim_host::link::{LinkConfig, LinkFaults, LinkSim};

fn observation(i: u16) -> Message {
    let t = core::array::from_fn(|k| (u32::from(i) * 131 + k as u32 * 977) as u16 % 64_000);
    Message::Observation(Observation {
        seq: i,
        timestamp_ms: u32::from(i) * 250,
        tokens: Tokens::T8(TokenFrame::new(t)),
    })
}

/// Returns (accepted, corrupt accepted, rejected).
fn run(spec: &str, frames: u16, seed: u64) -> (usize, usize, usize) {
    let faults: LinkFaults = spec.parse().unwrap();
    let mut link = LinkSim::new(
        LinkConfig {
            faults,
            ..LinkConfig::DEFAULT
        },
        seed,
    )
    .unwrap();
    let mut wire_bytes = Vec::new();
    for i in 0..frames {
        let mut buf = [0u8; MAX_FRAME_LEN];
        link.carry(
            wire::encode(&observation(i), &mut buf).unwrap(),
            &mut wire_bytes,
        );
    }
    let mut dec = FrameDecoder::<MAX_FRAME_LEN>::new();
    let (mut ok, mut corrupt, mut rejected) = (0, 0, 0);
    for b in wire_bytes {
        match dec.feed(b) {
            Some(Ok(m)) => {
                let seq = match &m {
                    Message::Observation(o) => o.seq,
                    _ => u16::MAX,
                };
                if seq < frames && m == observation(seq) {
                    ok += 1;
                } else {
                    corrupt += 1;
                }
            }
            Some(Err(_)) => rejected += 1,
            None => {}
        }
    }
    (ok, corrupt, rejected)
}

#[test]
fn clean_link_delivers_all_10000_frames() {
    assert_eq!(run("none", 10_000, 1), (10_000, 0, 0));
}

#[test]
fn every_fault_kind_at_high_rates_never_yields_a_corrupt_frame() {
    for spec in [
        "drop=0.05",
        "flip=0.05",
        "truncate=0.3",
        "garbage=0.3",
        "drop=0.02,flip=0.02,dup=0.1,truncate=0.1,garbage=0.1",
    ] {
        let (ok, corrupt, rejected) = run(spec, 10_000, 7);
        assert_eq!(corrupt, 0, "{spec}: accepted {corrupt} corrupt frames");
        assert!(rejected > 0, "{spec}: faults must be seen");
        assert!(
            ok > 2_000,
            "{spec}: the decoder resynchronises ({ok} good frames)"
        );
    }
    // Duplicates are intact frames: all accepted, none corrupt.
    let (ok, corrupt, rejected) = run("dup=0.3", 10_000, 7);
    assert_eq!((corrupt, rejected), (0, 0));
    assert!(ok > 12_500, "duplicates arrive as valid frames ({ok})");
}
