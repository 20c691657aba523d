//! Arbitrary bytes from the link into the streaming frame decoder. It must never panic, never
//! hold more than its buffer, and every message it accepts must survive a round trip: encoded
//! again, it decodes to a message that encodes to the same bytes (bytes, not `==`: a float
//! field may hold a NaN). The same bytes through `decode_in_place` (one frame without its
//! delimiter) must not panic either, nor the same bytes taken as a payload and framed with a
//! valid CRC (which reaches postcard, where random frames stop at the CRC).
#![no_main]

use libfuzzer_sys::fuzz_target;
use plan8_core::wire::{FRAME_CRC, FrameDecoder, MAX_FRAME_LEN, Message, decode_in_place, encode};

/// An accepted message encodes, and the encoding decodes to a message with the same bytes.
fn round_trip(msg: &Message) {
    let mut buf = [0u8; MAX_FRAME_LEN];
    let frame = encode(msg, &mut buf).expect("an accepted message fits a frame");
    let first = frame.to_vec();
    let n = first.len();
    let again = decode_in_place(&mut buf[..n - 1]).expect("re-encoded frame decodes");
    let mut buf2 = [0u8; MAX_FRAME_LEN];
    let second = encode(&again, &mut buf2).expect("fits");
    assert_eq!(&first[..], &second[..]);
}

fuzz_target!(|data: &[u8]| {
    let mut decoder = FrameDecoder::<MAX_FRAME_LEN>::new();
    let mut rest = data;
    while !rest.is_empty() {
        let (used, result) = decoder.feed_slice(rest);
        assert!(used >= 1 && used <= rest.len());
        assert!(decoder.pending() <= MAX_FRAME_LEN);
        rest = &rest[used..];
        if let Some(Ok(msg)) = result {
            round_trip(&msg);
        }
    }
    let mut copy = data.to_vec();
    let _ = decode_in_place(&mut copy);
    let mut raw = data.to_vec();
    raw.extend_from_slice(&FRAME_CRC.checksum(data).to_le_bytes());
    let mut framed = vec![0u8; cobs::max_encoding_length(raw.len()) + 1];
    let k = cobs::encode(&raw, &mut framed);
    if let (_, Some(Ok(msg))) = decoder.feed_slice(&[0]) {
        round_trip(&msg);
    }
    let mut d = FrameDecoder::<MAX_FRAME_LEN>::new();
    if let (_, Some(Ok(msg))) = d.feed_slice(&framed[..k]) {
        round_trip(&msg);
    }
    if let Some(Ok(msg)) = d.feed(0) {
        round_trip(&msg);
    }
});
