//! A simulated serial link between the camera and the planner, with fault injection.
//!
//! Faults are rates in a spec such as `drop=0.01,flip=0.001,dup=0.01,garbage=0.01`:
//!
//! | key | unit | effect |
//! |---|---|---|
//! | `drop` | per byte | the byte is lost |
//! | `flip` | per byte | one random bit of the byte is inverted |
//! | `dup` | per frame | the frame is sent twice |
//! | `truncate` | per frame | the frame is cut at a random point; its tail, delimiter included, is lost |
//! | `garbage` | per frame | a burst of 1–64 random bytes is sent before the frame |
//!
//! Timing: a byte takes 10 bit times at `baud` (8N1), and every frame arrives `latency_ms`
//! plus a uniform jitter in `[0, jitter_ms)` after it was sent. Everything is drawn from a
//! seeded generator, so a run is reproducible.

use std::fmt;
use std::str::FromStr;

use crate::error::{Result, SimError};
use plan8_core::rng::SplitMix64;

/// Fault rates of a link (all in `[0, 1]`).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct LinkFaults {
    /// Probability that a byte is lost.
    pub drop: f32,
    /// Probability that a byte has one bit flipped.
    pub flip: f32,
    /// Probability that a frame is duplicated.
    pub dup: f32,
    /// Probability that a frame is truncated.
    pub truncate: f32,
    /// Probability that a garbage burst precedes a frame.
    pub garbage: f32,
}

impl LinkFaults {
    /// A link without faults.
    pub const NONE: LinkFaults = LinkFaults {
        drop: 0.0,
        flip: 0.0,
        dup: 0.0,
        truncate: 0.0,
        garbage: 0.0,
    };

    /// True when every rate is zero.
    pub fn is_clean(&self) -> bool {
        *self == Self::NONE
    }
}

impl FromStr for LinkFaults {
    type Err = SimError;

    /// Parses `key=rate,key=rate,…` (keys `drop`, `flip`, `dup`, `truncate`, `garbage`; the
    /// empty string and `none` mean no faults).
    fn from_str(spec: &str) -> Result<Self> {
        let bad = |reason: String| SimError::InvalidLinkSpec {
            spec: spec.to_string(),
            reason,
        };
        let mut f = LinkFaults::NONE;
        let trimmed = spec.trim();
        if trimmed.is_empty() || trimmed == "none" {
            return Ok(f);
        }
        for part in trimmed.split(',') {
            let (key, value) = part
                .split_once('=')
                .ok_or_else(|| bad(format!("`{part}` is not key=rate")))?;
            let rate: f32 = value.trim().parse().map_err(|_| {
                bad(format!(
                    "rate of `{}` must be a number, found `{value}`",
                    key.trim()
                ))
            })?;
            if !(0.0..=1.0).contains(&rate) {
                return Err(bad(format!(
                    "rate of `{}` must be in [0, 1], found {rate}",
                    key.trim()
                )));
            }
            let slot = match key.trim() {
                "drop" => &mut f.drop,
                "flip" => &mut f.flip,
                "dup" => &mut f.dup,
                "truncate" => &mut f.truncate,
                "garbage" => &mut f.garbage,
                other => {
                    return Err(bad(format!(
                        "unknown fault `{other}`; expected drop, flip, dup, truncate or garbage"
                    )));
                }
            };
            *slot = rate;
        }
        Ok(f)
    }
}

impl fmt::Display for LinkFaults {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if self.is_clean() {
            return f.write_str("none");
        }
        write!(
            f,
            "drop={},flip={},dup={},truncate={},garbage={}",
            self.drop, self.flip, self.dup, self.truncate, self.garbage
        )
    }
}

/// Speed, delay and faults of a simulated link.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LinkConfig {
    /// Line rate in bits per second (8N1: 10 bits per byte).
    pub baud: u32,
    /// Fixed delay per frame in milliseconds.
    pub latency_ms: f32,
    /// Extra uniform delay per frame in `[0, jitter_ms)`.
    pub jitter_ms: f32,
    /// Fault rates.
    pub faults: LinkFaults,
}

impl LinkConfig {
    /// A clean 115200-baud link with 2 ms latency and 1 ms jitter.
    pub const DEFAULT: LinkConfig = LinkConfig {
        baud: 115_200,
        latency_ms: 2.0,
        jitter_ms: 1.0,
        faults: LinkFaults::NONE,
    };
}

/// What a link did to the traffic it carried.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct LinkStats {
    /// Frames given to the link.
    pub frames: u64,
    /// Bytes given to the link.
    pub bytes_in: u64,
    /// Bytes delivered (garbage and duplicates included).
    pub bytes_out: u64,
    /// Bytes lost.
    pub dropped: u64,
    /// Bytes with a flipped bit.
    pub flipped: u64,
    /// Frames sent twice.
    pub duplicated: u64,
    /// Frames truncated.
    pub truncated: u64,
    /// Garbage bursts inserted.
    pub garbage_bursts: u64,
}

/// One direction of a simulated link.
#[derive(Clone, Debug)]
pub struct LinkSim {
    config: LinkConfig,
    rng: SplitMix64,
    stats: LinkStats,
}

impl LinkSim {
    /// A link direction seeded with `seed`.
    pub fn new(config: LinkConfig, seed: u64) -> Result<Self> {
        let non_negative = |v: f32| v.is_finite() && v >= 0.0;
        if config.baud == 0 || !non_negative(config.latency_ms) || !non_negative(config.jitter_ms) {
            return Err(SimError::InvalidLinkSpec {
                spec: format!("{config:?}"),
                reason: "baud must be positive and latency/jitter non-negative".into(),
            });
        }
        Ok(Self {
            config,
            rng: SplitMix64::for_stream(seed, 0x4c49_4e4b),
            stats: LinkStats::default(),
        })
    }

    /// The configuration.
    pub fn config(&self) -> &LinkConfig {
        &self.config
    }

    /// What happened so far.
    pub fn stats(&self) -> &LinkStats {
        &self.stats
    }

    /// Sends one frame (a complete wire frame, delimiter included) through the faults and
    /// appends what arrives at the other end to `out`.
    pub fn carry(&mut self, frame: &[u8], out: &mut Vec<u8>) {
        let f = self.config.faults;
        self.stats.frames += 1;
        self.stats.bytes_in += frame.len() as u64;
        let before = out.len();
        if self.rng.chance(f.garbage) {
            self.stats.garbage_bursts += 1;
            let n = 1 + self.rng.below(64) as usize;
            for _ in 0..n {
                out.push(self.rng.next_u64() as u8);
            }
        }
        let copies = if self.rng.chance(f.dup) {
            self.stats.duplicated += 1;
            2
        } else {
            1
        };
        for _ in 0..copies {
            let len = if frame.len() > 1 && self.rng.chance(f.truncate) {
                self.stats.truncated += 1;
                self.rng.below(frame.len() as u64 - 1) as usize
            } else {
                frame.len()
            };
            for &b in &frame[..len] {
                if self.rng.chance(f.drop) {
                    self.stats.dropped += 1;
                    continue;
                }
                let b = if self.rng.chance(f.flip) {
                    self.stats.flipped += 1;
                    b ^ (1 << self.rng.below(8))
                } else {
                    b
                };
                out.push(b);
            }
        }
        self.stats.bytes_out += (out.len() - before) as u64;
    }

    /// Seconds from the start of sending `bytes` bytes until the last arrives: serialisation
    /// at the baud rate plus latency and jitter.
    pub fn transit_s(&mut self, bytes: usize) -> f64 {
        let serial = bytes as f64 * 10.0 / f64::from(self.config.baud);
        let jitter = f64::from(
            self.rng
                .range_f32(0.0, self.config.jitter_ms.max(f32::MIN_POSITIVE)),
        );
        serial + f64::from(self.config.latency_ms) / 1e3 + jitter / 1e3
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fault_specs_parse_and_bad_ones_say_what_is_wrong() {
        let f: LinkFaults = "drop=0.01,flip=0.001".parse().unwrap();
        assert_eq!((f.drop, f.flip, f.dup), (0.01, 0.001, 0.0));
        assert!("none".parse::<LinkFaults>().unwrap().is_clean());
        assert!("".parse::<LinkFaults>().unwrap().is_clean());
        let e = "drop=2".parse::<LinkFaults>().unwrap_err().to_string();
        assert!(e.contains("must be in [0, 1]"), "{e}");
        let e = "lose=0.1".parse::<LinkFaults>().unwrap_err().to_string();
        assert!(e.contains("unknown fault `lose`"), "{e}");
        let e = "drop".parse::<LinkFaults>().unwrap_err().to_string();
        assert!(e.contains("not key=rate"), "{e}");
        let f: LinkFaults = "dup=0.5,truncate=0.25,garbage=1".parse().unwrap();
        assert_eq!(f.to_string().parse::<LinkFaults>().unwrap(), f);
    }

    #[test]
    fn a_clean_link_delivers_every_byte_unchanged() {
        let mut l = LinkSim::new(LinkConfig::DEFAULT, 1).unwrap();
        let mut out = Vec::new();
        l.carry(&[1, 2, 3, 0], &mut out);
        assert_eq!(out, vec![1, 2, 3, 0]);
        let t = l.transit_s(16);
        assert!((t - (160.0 / 115_200.0 + 0.002)).abs() < 0.0011, "{t}");
    }

    #[test]
    fn fault_rates_show_in_the_statistics() {
        let faults: LinkFaults = "drop=0.1,flip=0.1,dup=0.2,truncate=0.2,garbage=0.2"
            .parse()
            .unwrap();
        let mut l = LinkSim::new(
            LinkConfig {
                faults,
                ..LinkConfig::DEFAULT
            },
            3,
        )
        .unwrap();
        let frame = [7u8; 31].iter().copied().chain([0]).collect::<Vec<_>>();
        let mut out = Vec::new();
        for _ in 0..5000 {
            l.carry(&frame, &mut out);
        }
        let s = *l.stats();
        assert_eq!(s.frames, 5000);
        let near = |n: u64, p: f64, total: f64| (n as f64 / total - p).abs() < 0.03;
        assert!(near(s.duplicated, 0.2, 5000.0), "{s:?}");
        assert!(near(s.garbage_bursts, 0.2, 5000.0), "{s:?}");
        assert!(s.truncated > 900 && s.dropped > 0 && s.flipped > 0, "{s:?}");
        assert_eq!(s.bytes_out, out.len() as u64);
    }

    #[test]
    fn the_same_seed_corrupts_the_same_way() {
        let faults: LinkFaults = "drop=0.1,flip=0.1,garbage=0.3".parse().unwrap();
        let cfg = LinkConfig {
            faults,
            ..LinkConfig::DEFAULT
        };
        let (mut a, mut b) = (LinkSim::new(cfg, 9).unwrap(), LinkSim::new(cfg, 9).unwrap());
        let (mut oa, mut ob) = (Vec::new(), Vec::new());
        for i in 0..100u8 {
            a.carry(&[i, i, i, 0], &mut oa);
            b.carry(&[i, i, i, 0], &mut ob);
        }
        assert_eq!(oa, ob);
    }
}
