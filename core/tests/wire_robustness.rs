//! The frame decoder under corruption: random bytes, bit flips, truncated frames and garbage
//! bursts never panic it, never make it accept a corrupt frame, and every intact frame that
//! starts after an intact delimiter is recovered.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use plan8_core::wire::{self, FrameDecoder, MAX_FRAME_LEN, Message, Observation, Tokens};
use plan8_core::{Rng, TokenFrame};
use proptest::prelude::*;

fn observation(i: u16) -> Message {
    let mut t = [0u16; 8];
    for (k, v) in t.iter_mut().enumerate() {
        *v = i.wrapping_mul(31).wrapping_add(k as u16 * 7919) % 64_000;
    }
    Message::Observation(Observation {
        seq: i,
        timestamp_ms: u32::from(i) * 250,
        tokens: Tokens::T8(TokenFrame::new(t)),
    })
}

/// Encodes `count` observations; returns the stream and each frame's byte range.
fn stream(count: u16) -> (Vec<u8>, Vec<std::ops::Range<usize>>) {
    let mut out = Vec::new();
    let mut ranges = Vec::new();
    for i in 0..count {
        let mut buf = [0u8; MAX_FRAME_LEN];
        let f = wire::encode(&observation(i), &mut buf).unwrap();
        ranges.push(out.len()..out.len() + f.len());
        out.extend_from_slice(f);
    }
    (out, ranges)
}

fn decode_all(bytes: &[u8]) -> (Vec<Message>, usize) {
    let mut dec = FrameDecoder::<MAX_FRAME_LEN>::new();
    let (mut ok, mut errors) = (Vec::new(), 0);
    for &b in bytes {
        match dec.feed(b) {
            Some(Ok(m)) => ok.push(m),
            Some(Err(_)) => errors += 1,
            None => {}
        }
    }
    (ok, errors)
}

fn seq_of(m: &Message) -> u16 {
    match m {
        Message::Observation(o) => o.seq,
        other => panic!("unexpected message {other:?}"),
    }
}

/// Checks the contract on a corrupted stream: accepted messages are exactly sent ones, in order,
/// and include every frame whose bytes and preceding delimiter survived.
fn check_contract(sent: u16, survivors: &[bool], received: &[Message]) {
    let seqs: Vec<u16> = received.iter().map(seq_of).collect();
    for (m, &s) in received.iter().zip(&seqs) {
        assert!(s < sent, "accepted a message that was never sent: {m:?}");
        assert_eq!(*m, observation(s), "accepted a corrupt frame");
    }
    assert!(
        seqs.windows(2).all(|w| w[0] < w[1]),
        "out of order or duplicated: {seqs:?}"
    );
    for (i, &alive) in survivors.iter().enumerate() {
        if alive {
            assert!(
                seqs.contains(&(i as u16)),
                "intact frame {i} was not recovered"
            );
        }
    }
}

#[test]
fn a_megabyte_of_random_bytes_yields_no_message() {
    let mut rng = Rng::new(2026);
    let bytes: Vec<u8> = (0..1 << 20).map(|_| rng.next_u32() as u8).collect();
    let (ok, errors) = decode_all(&bytes);
    assert!(ok.is_empty(), "random bytes decoded as {ok:?}");
    assert!(
        errors > 1000,
        "every delimited chunk is reported ({errors})"
    );
}

#[test]
fn bit_flips_never_yield_a_corrupt_frame_and_untouched_frames_survive() {
    let (mut bytes, ranges) = stream(5000);
    let mut rng = Rng::new(7);
    let mut hit = vec![false; bytes.len()];
    for _ in 0..3000 {
        let i = rng.below(bytes.len() as u32) as usize;
        bytes[i] ^= 1 << rng.below(8);
        hit[i] = true;
    }
    let survivors: Vec<bool> = ranges
        .iter()
        .enumerate()
        .map(|(k, r)| !hit[r.clone()].iter().any(|&h| h) && (k == 0 || !hit[ranges[k - 1].end - 1]))
        .collect();
    let (ok, _) = decode_all(&bytes);
    check_contract(5000, &survivors, &ok);
    assert!(
        ok.len() > 2000,
        "most frames survive 3000 flips in 5000 frames ({})",
        ok.len()
    );
}

#[test]
fn truncated_frames_are_rejected_and_the_next_delimited_frame_decodes() {
    let (bytes, ranges) = stream(2000);
    let mut rng = Rng::new(11);
    let mut out = Vec::new();
    let mut survivors = vec![true; ranges.len()];
    let mut prev_delim_ok = true;
    for (k, r) in ranges.iter().enumerate() {
        let frame = &bytes[r.clone()];
        match rng.below(4) {
            // Cut short, delimiter lost: merges with the next frame, which is lost too.
            0 => {
                out.extend_from_slice(&frame[..rng.below(frame.len() as u32 - 1) as usize]);
                survivors[k] = false;
                prev_delim_ok = false;
                continue;
            }
            // Cut short, delimiter kept (the sender aborted the frame).
            1 => {
                out.extend_from_slice(&frame[..rng.below(frame.len() as u32 - 1) as usize]);
                out.push(0);
                survivors[k] = false;
            }
            _ => {
                out.extend_from_slice(frame);
                survivors[k] = prev_delim_ok;
            }
        }
        prev_delim_ok = true;
    }
    let (ok, errors) = decode_all(&out);
    check_contract(2000, &survivors, &ok);
    assert!(errors > 0);
}

#[test]
fn garbage_bursts_between_frames_only_cost_the_frame_they_touch() {
    let (bytes, ranges) = stream(2000);
    let mut rng = Rng::new(13);
    let mut out = Vec::new();
    let mut survivors = vec![true; ranges.len()];
    for (k, r) in ranges.iter().enumerate() {
        if rng.below(10) == 0 {
            let n = 1 + rng.below(80) as usize;
            let burst: Vec<u8> = (0..n).map(|_| rng.next_u32() as u8).collect();
            // The burst's bytes after its last zero (all of it, if it has none) merge into
            // this frame and spoil it; a burst that ends in a zero is a chunk of its own.
            survivors[k] = burst.last() == Some(&0);
            out.extend_from_slice(&burst);
        }
        out.extend_from_slice(&bytes[r.clone()]);
    }
    let (ok, _) = decode_all(&out);
    check_contract(2000, &survivors, &ok);
}

#[test]
fn duplicated_frames_decode_twice_and_identically() {
    let (bytes, ranges) = stream(3);
    let mut out = bytes.clone();
    out.extend_from_slice(&bytes[ranges[1].clone()]);
    let (ok, errors) = decode_all(&out);
    assert_eq!(errors, 0);
    assert_eq!(
        ok,
        vec![
            observation(0),
            observation(1),
            observation(2),
            observation(1)
        ]
    );
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 2000, ..ProptestConfig::default() })]

    #[test]
    fn arbitrary_bytes_never_panic_the_decoder(bytes in proptest::collection::vec(any::<u8>(), 0..600)) {
        let mut dec = FrameDecoder::<MAX_FRAME_LEN>::new();
        for b in bytes {
            if let Some(Ok(m)) = dec.feed(b) {
                // Astronomically unlikely (CRC-32C); if it happens it must be a valid message.
                let mut buf = [0u8; MAX_FRAME_LEN];
                prop_assert!(wire::encode(&m, &mut buf).is_ok());
            }
        }
    }

    #[test]
    fn any_single_bit_flip_in_a_frame_is_detected(seq in any::<u16>(), bit in 0usize..(31 * 8)) {
        let mut buf = [0u8; MAX_FRAME_LEN];
        let frame = wire::encode(&observation(seq), &mut buf).unwrap().to_vec();
        let body_bits = (frame.len() - 1) * 8;
        let bit = bit % body_bits;
        let mut bad = frame.clone();
        bad[bit / 8] ^= 1 << (bit % 8);
        let (ok, _) = decode_all(&bad);
        prop_assert!(ok.is_empty(), "a flipped bit was accepted");
    }
}
