//! A small analytic world model: a stand-in for a trained network in tests, benchmarks and the
//! cross-target self-test, and a template for implementing [`WorldModel`].
//!
//! Its "physics": every FSQ digit of the next frame moves from the same digit of the newest
//! history frame by a fixed gain times one action component (which component and which gain
//! depend on the token and dimension), clamped to the level range. The logits are a sharp
//! quadratic well around that value, so sampling is stochastic but concentrated, and a planner
//! that works must recover the action that produced a goal frame.

use crate::action::Action;
use crate::fsq::{Fsq, MAX_DIMS};
use crate::world_model::{HeadKind, WorldModel};

/// Gains (digits per metre or radian) cycled over (token, dimension).
const GAINS: [f32; 4] = [2.0, -1.5, 1.0, 3.0];

/// Errors of the analytic model: only shape errors.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum AnalyticError {
    /// A slice had the wrong length, or the batch exceeded `B`.
    Shape {
        /// Expected length.
        expected: usize,
        /// Length found.
        found: usize,
    },
}

impl core::fmt::Display for AnalyticError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            AnalyticError::Shape { expected, found } => {
                write!(f, "wrong length: {expected} expected, {found} found")
            }
        }
    }
}

#[cfg(feature = "std")]
impl std::error::Error for AnalyticError {}

/// The analytic model for frames of `N` tokens, `TAU` history frames and batches up to `B`.
pub struct AnalyticWorldModel<const N: usize, const TAU: usize, const B: usize> {
    fsq: Fsq,
    head: HeadKind,
    sharpness: f32,
    batch: usize,
    /// Per rollout and token: the digits the next frame moves from.
    base: [[[u8; MAX_DIMS]; N]; B],
    actions: [Action; B],
}

impl<const N: usize, const TAU: usize, const B: usize> AnalyticWorldModel<N, TAU, B> {
    /// A model over `fsq` with the given head and well sharpness (logit = −sharpness·Δ²).
    pub const fn new(fsq: Fsq, head: HeadKind, sharpness: f32) -> Self {
        Self {
            fsq,
            head,
            sharpness,
            batch: 0,
            base: [[[0; MAX_DIMS]; N]; B],
            actions: [Action::STOP; B],
        }
    }

    /// The expected (continuous) digit of dimension `d` of token `n` after `action` from `digit`.
    fn target_digit(&self, n: usize, d: usize, digit: u8, action: Action) -> f32 {
        let comp = action.to_array()[(n + d) % 3];
        let gain = GAINS[(n * 7 + d) % GAINS.len()];
        let top = f32::from(self.fsq.levels()[d] - 1);
        (f32::from(digit) + gain * comp).clamp(0.0, top)
    }

    /// The most likely next frame from `frame` under `action` (what a greedy rollout predicts).
    pub fn step_greedy(&self, frame: &[u16; N], action: Action) -> [u16; N] {
        let mut out = [0u16; N];
        for (n, (o, &t)) in out.iter_mut().zip(frame).enumerate() {
            let digits = self.fsq.digits(t).unwrap_or([0; MAX_DIMS]);
            let mut next = [0u8; MAX_DIMS];
            for d in 0..self.fsq.dims() {
                next[d] =
                    crate::fsq::round_half_even(self.target_digit(n, d, digits[d], action)) as u8;
            }
            *o = self
                .fsq
                .index_from_digits(&next[..self.fsq.dims()])
                .unwrap_or(0);
        }
        out
    }
}

impl<const N: usize, const TAU: usize, const B: usize> WorldModel
    for AnalyticWorldModel<N, TAU, B>
{
    type Error = AnalyticError;

    fn tokens(&self) -> usize {
        N
    }

    fn history_len(&self) -> usize {
        TAU
    }

    fn head(&self) -> HeadKind {
        self.head
    }

    fn set_context(&mut self, history: &[u16], actions: &[Action]) -> Result<(), AnalyticError> {
        let b = actions.len();
        if b > B || history.len() != b * TAU * N {
            return Err(AnalyticError::Shape {
                expected: b.min(B) * TAU * N,
                found: history.len(),
            });
        }
        let mask = self.fsq.codebook_size();
        for (i, h) in history.chunks_exact(TAU * N).enumerate() {
            for n in 0..N {
                // Newest unmasked history token at this position; mid-levels if all are masked.
                let newest = (0..TAU).rev().map(|f| h[f * N + n]).find(|&t| t != mask);
                self.base[i][n] = match newest.and_then(|t| self.fsq.digits(t).ok()) {
                    Some(d) => d,
                    None => {
                        let mut d = [0u8; MAX_DIMS];
                        for (slot, &l) in d.iter_mut().zip(self.fsq.levels()) {
                            *slot = l / 2;
                        }
                        d
                    }
                };
            }
            self.actions[i] = actions[i];
        }
        self.batch = b;
        Ok(())
    }

    fn predict(&mut self, targets: &[u16], logits: &mut [f32]) -> Result<(), AnalyticError> {
        let w = self.head.width(&self.fsq);
        let b = self.batch;
        if targets.len() != b * N {
            return Err(AnalyticError::Shape {
                expected: b * N,
                found: targets.len(),
            });
        }
        if logits.len() != b * N * w {
            return Err(AnalyticError::Shape {
                expected: b * N * w,
                found: logits.len(),
            });
        }
        let dims = self.fsq.dims();
        for i in 0..b {
            for n in 0..N {
                let out = &mut logits[(i * N + n) * w..(i * N + n + 1) * w];
                // Per-dimension quadratic wells.
                let mut wells = [[0.0f32; 16]; MAX_DIMS];
                for d in 0..dims {
                    let v = self.target_digit(n, d, self.base[i][n][d], self.actions[i]);
                    for k in 0..usize::from(self.fsq.levels()[d]).min(16) {
                        let dk = k as f32 - v;
                        wells[d][k] = -self.sharpness * dk * dk;
                    }
                }
                match self.head {
                    HeadKind::Factorized => {
                        let mut o = 0;
                        for d in 0..dims {
                            let l = usize::from(self.fsq.levels()[d]);
                            out[o..o + l].copy_from_slice(&wells[d][..l]);
                            o += l;
                        }
                    }
                    HeadKind::Joint => {
                        for (idx, slot) in out.iter_mut().enumerate() {
                            let mut s = 0.0f32;
                            for d in 0..dims {
                                let digit = (idx / usize::from(self.fsq.basis()[d]))
                                    % usize::from(self.fsq.levels()[d]);
                                s += wells[d][digit.min(15)];
                            }
                            *slot = s;
                        }
                    }
                }
            }
        }
        Ok(())
    }
}
