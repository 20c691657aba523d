//! Token frames: the N FSQ tokens of one camera image, and the sliding history of them.
//!
//! A frame of 8 tokens is 128 bits: 16 bytes, each token a little-endian `u16`. On the wire a
//! frame is always exactly `2·N` raw bytes (not postcard varints, which would make an 8-token
//! frame 8 to 24 bytes long).

use core::fmt;
use core::marker::PhantomData;

use serde::de::{self, SeqAccess, Visitor};
use serde::ser::SerializeTuple;
use serde::{Deserialize, Deserializer, Serialize, Serializer};

use crate::fsq::{Fsq, FsqError};

/// The N tokens of one observation.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct TokenFrame<const N: usize> {
    /// Token indices, each below the codebook size of the tokenizer that made them.
    pub tokens: [u16; N],
}

/// An 8-token (128-bit) frame, plan8's default.
pub type TokenFrame8 = TokenFrame<8>;
/// A 16-token (256-bit) frame.
pub type TokenFrame16 = TokenFrame<16>;

impl<const N: usize> Default for TokenFrame<N> {
    fn default() -> Self {
        Self { tokens: [0; N] }
    }
}

impl<const N: usize> TokenFrame<N> {
    /// Size of the frame in bytes (`2·N`).
    pub const BYTES: usize = 2 * N;

    /// Wraps token indices.
    pub const fn new(tokens: [u16; N]) -> Self {
        Self { tokens }
    }

    /// Writes the little-endian bytes of the frame into `out` (length `2·N`).
    pub fn write_le(&self, out: &mut [u8]) -> Result<(), FsqError> {
        if out.len() != Self::BYTES {
            return Err(FsqError::LengthMismatch {
                expected: Self::BYTES,
                found: out.len(),
            });
        }
        for (chunk, t) in out.chunks_exact_mut(2).zip(&self.tokens) {
            chunk.copy_from_slice(&t.to_le_bytes());
        }
        Ok(())
    }

    /// Reads a frame from `2·N` little-endian bytes.
    pub fn read_le(bytes: &[u8]) -> Result<Self, FsqError> {
        if bytes.len() != Self::BYTES {
            return Err(FsqError::LengthMismatch {
                expected: Self::BYTES,
                found: bytes.len(),
            });
        }
        let mut tokens = [0u16; N];
        for (t, chunk) in tokens.iter_mut().zip(bytes.chunks_exact(2)) {
            *t = u16::from_le_bytes([chunk[0], chunk[1]]);
        }
        Ok(Self { tokens })
    }

    /// Checks every token against the codebook of `fsq`.
    pub fn validate(&self, fsq: &Fsq) -> Result<(), FsqError> {
        self.tokens.iter().try_for_each(|&t| fsq.check(t))
    }
}

impl<const N: usize> Serialize for TokenFrame<N> {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        let mut t = s.serialize_tuple(2 * N)?;
        for tok in &self.tokens {
            for b in tok.to_le_bytes() {
                t.serialize_element(&b)?;
            }
        }
        t.end()
    }
}

impl<'de, const N: usize> Deserialize<'de> for TokenFrame<N> {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct FrameVisitor<const N: usize>(PhantomData<[u16; N]>);
        impl<'de, const N: usize> Visitor<'de> for FrameVisitor<N> {
            type Value = TokenFrame<N>;
            fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
                write!(f, "{} little-endian token bytes", 2 * N)
            }
            fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<Self::Value, A::Error> {
                let mut tokens = [0u16; N];
                for (i, t) in tokens.iter_mut().enumerate() {
                    let lo: u8 = seq
                        .next_element()?
                        .ok_or_else(|| de::Error::invalid_length(2 * i, &self))?;
                    let hi: u8 = seq
                        .next_element()?
                        .ok_or_else(|| de::Error::invalid_length(2 * i + 1, &self))?;
                    *t = u16::from_le_bytes([lo, hi]);
                }
                Ok(TokenFrame { tokens })
            }
        }
        d.deserialize_tuple(2 * N, FrameVisitor::<N>(PhantomData))
    }
}

impl<const N: usize> postcard::experimental::max_size::MaxSize for TokenFrame<N> {
    const POSTCARD_MAX_SIZE: usize = 2 * N;
}

/// The last `TAU` frames, oldest first: the world model's history window.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct HistoryWindow<const N: usize, const TAU: usize> {
    frames: [[u16; N]; TAU],
    len: usize,
}

impl<const N: usize, const TAU: usize> Default for HistoryWindow<N, TAU> {
    fn default() -> Self {
        Self {
            frames: [[0; N]; TAU],
            len: 0,
        }
    }
}

impl<const N: usize, const TAU: usize> HistoryWindow<N, TAU> {
    /// An empty window.
    pub fn new() -> Self {
        Self::default()
    }

    /// A full window whose every slot holds `frame` (a start with no past, e.g. a robot that
    /// has stood still).
    pub fn filled_with(frame: [u16; N]) -> Self {
        Self {
            frames: [frame; TAU],
            len: TAU,
        }
    }

    /// Appends the newest frame, dropping the oldest once the window is full.
    pub fn push(&mut self, frame: [u16; N]) {
        if self.len < TAU {
            self.frames[self.len] = frame;
            self.len += 1;
        } else if TAU > 0 {
            self.frames.copy_within(1.., 0);
            self.frames[TAU - 1] = frame;
        }
    }

    /// Number of frames held (at most `TAU`).
    pub fn len(&self) -> usize {
        self.len
    }

    /// True when no frame has been pushed.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// True when the window holds `TAU` frames and can condition the world model.
    pub fn is_full(&self) -> bool {
        self.len == TAU
    }

    /// The frames held, oldest first.
    pub fn frames(&self) -> &[[u16; N]] {
        &self.frames[..self.len]
    }

    /// The newest frame, if any.
    pub fn latest(&self) -> Option<&[u16; N]> {
        self.frames[..self.len].last()
    }

    /// Forgets every frame (e.g. after a link outage).
    pub fn clear(&mut self) {
        self.len = 0;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn eight_token_frame_is_128_bits_little_endian() {
        let f = TokenFrame8::new([0x0102, 0, 0, 0, 0, 0, 0, 0xfffe]);
        let mut b = [0u8; 16];
        f.write_le(&mut b).unwrap();
        assert_eq!(TokenFrame8::BYTES, 16);
        assert_eq!(&b[..2], &[0x02, 0x01]);
        assert_eq!(&b[14..], &[0xfe, 0xff]);
        let bytes = postcard::to_slice(&f, &mut [0u8; 32]).unwrap().len();
        assert_eq!(bytes, 16, "postcard must not varint-encode a frame");
    }

    #[test]
    fn wrong_lengths_and_tokens_are_errors() {
        assert!(TokenFrame8::read_le(&[0; 15]).is_err());
        assert!(TokenFrame8::new([0; 8]).write_le(&mut [0u8; 17]).is_err());
        let bad = TokenFrame8::new([64_000, 0, 0, 0, 0, 0, 0, 0]);
        assert!(bad.validate(&Fsq::default_levels()).is_err());
    }

    #[test]
    fn history_window_slides_oldest_out() {
        let mut h = HistoryWindow::<1, 3>::new();
        assert!(h.is_empty() && h.latest().is_none());
        for i in 0..5u16 {
            h.push([i]);
        }
        assert!(h.is_full());
        assert_eq!(h.frames(), &[[2], [3], [4]]);
        assert_eq!(h.latest(), Some(&[4]));
        h.clear();
        assert_eq!(h.len(), 0);
    }

    proptest! {
        #[test]
        fn frame_bytes_roundtrip(tokens in proptest::array::uniform16(any::<u16>())) {
            let f = TokenFrame16::new(tokens);
            let mut b = [0u8; 32];
            f.write_le(&mut b).unwrap();
            prop_assert_eq!(TokenFrame16::read_le(&b).unwrap(), f);
            let mut buf = [0u8; 64];
            let ser = postcard::to_slice(&f, &mut buf).unwrap();
            prop_assert_eq!(&ser[..], &b[..]);
            prop_assert_eq!(postcard::from_bytes::<TokenFrame16>(&b).unwrap(), f);
        }
    }
}
