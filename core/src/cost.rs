//! The latent cost: how far a predicted token frame is from the goal's, without decoding pixels.
//!
//! CompACT's planning distance is `d(z_i, z_j) = ‖FSQ⁻¹(z_i) − FSQ⁻¹(z_j)‖`, taken on the
//! *normalised* codes (each dimension in `[−1, 1]`), so that an 8-level and a 5-level dimension
//! weigh the same per unit of code. Per frame the token distances are averaged. L1 is the
//! paper's choice and plan8's default; L2 (Euclidean over the code dimensions, then the mean over
//! tokens) is what the reference code uses.

use crate::exp::exp;
use crate::fsq::{Fsq, FsqError, MAX_DIMS};

/// Which norm the latent cost uses on normalised codes.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum LatentCost {
    /// Sum of absolute code differences per token (the paper's latent L1).
    #[default]
    L1,
    /// Euclidean distance between the code vectors of two tokens (the reference code).
    L2,
}

impl LatentCost {
    /// Distance between two decoded code vectors of equal length. Vectors of different lengths
    /// are refused with [`FsqError::LengthMismatch`] (`expected` is `a.len()`, `found` is
    /// `b.len()`); two empty vectors are at distance 0.
    pub fn code_distance(self, a: &[f32], b: &[f32]) -> Result<f32, FsqError> {
        if a.len() != b.len() {
            return Err(FsqError::LengthMismatch {
                expected: a.len(),
                found: b.len(),
            });
        }
        Ok(self.code_distance_same_len(a, b))
    }

    /// [`LatentCost::code_distance`] for slices the caller built with equal lengths (the hot
    /// path of the cost); unequal lengths would be truncated to the shorter one.
    fn code_distance_same_len(self, a: &[f32], b: &[f32]) -> f32 {
        match self {
            LatentCost::L1 => a.iter().zip(b).map(|(x, y)| libm::fabsf(x - y)).sum(),
            LatentCost::L2 => {
                let s: f32 = a.iter().zip(b).map(|(x, y)| (x - y) * (x - y)).sum();
                libm::sqrtf(s)
            }
        }
    }

    /// Distance between two tokens.
    pub fn token_distance(self, fsq: &Fsq, a: u16, b: u16) -> Result<f32, FsqError> {
        let (mut ca, mut cb) = ([0.0f32; MAX_DIMS], [0.0f32; MAX_DIMS]);
        let d = fsq.dims();
        fsq.code(a, &mut ca[..d])?;
        fsq.code(b, &mut cb[..d])?;
        Ok(self.code_distance_same_len(&ca[..d], &cb[..d]))
    }

    /// Mean token distance between two frames of equal length (at least one token).
    ///
    /// Frames of different lengths are refused with [`FsqError::LengthMismatch`] (`expected` is
    /// `a.len()`, `found` is `b.len()`), two empty frames with [`FsqError::EmptyFrame`].
    pub fn frame_distance(self, fsq: &Fsq, a: &[u16], b: &[u16]) -> Result<f32, FsqError> {
        if a.len() != b.len() {
            return Err(FsqError::LengthMismatch {
                expected: a.len(),
                found: b.len(),
            });
        }
        if a.is_empty() {
            return Err(FsqError::EmptyFrame);
        }
        let mut sum = 0.0f32;
        for (&x, &y) in a.iter().zip(b) {
            sum += self.token_distance(fsq, x, y)?;
        }
        Ok(sum / a.len() as f32)
    }
}

/// A goal frame decoded once, so that many predicted frames can be scored against it cheaply.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GoalCodes<const N: usize> {
    codes: [[f32; MAX_DIMS]; N],
    fsq: Fsq,
    cost: LatentCost,
}

impl<const N: usize> GoalCodes<N> {
    /// Decodes `goal` with `fsq`; an out-of-range goal token is an error, and so is a goal of
    /// no tokens (`N == 0`, [`FsqError::EmptyFrame`]: it has no mean token distance).
    pub fn new(fsq: &Fsq, cost: LatentCost, goal: &[u16; N]) -> Result<Self, FsqError> {
        if N == 0 {
            return Err(FsqError::EmptyFrame);
        }
        let mut codes = [[0.0f32; MAX_DIMS]; N];
        let d = fsq.dims();
        for (c, &t) in codes.iter_mut().zip(goal) {
            fsq.code(t, &mut c[..d])?;
        }
        Ok(Self {
            codes,
            fsq: *fsq,
            cost,
        })
    }

    /// The cost of a predicted frame: the mean over its tokens of the distance to the goal's.
    /// An out-of-range token is an error. (`N` is at least 1: [`GoalCodes::new`] refuses 0.)
    pub fn frame_cost(&self, frame: &[u16; N]) -> Result<f32, FsqError> {
        let d = self.fsq.dims();
        let mut sum = 0.0f32;
        let mut c = [0.0f32; MAX_DIMS];
        for (g, &t) in self.codes.iter().zip(frame) {
            self.fsq.code(t, &mut c[..d])?;
            sum += self.cost.code_distance_same_len(&g[..d], &c[..d]);
        }
        Ok(sum / N as f32)
    }

    /// The expected latent L1 cost of a frame the world model has not sampled yet: `logits`
    /// are its `N` tokens' logits from one call with every target masked (`W` per token: a
    /// factorized head's `Σ L_i`, or a joint head's one per codebook entry), each token's
    /// distribution is their softmax at temperature 1, and the result is the mean over tokens
    /// of `E[Σ_d |code_d − goal_d|]`. L1 is a sum over dimensions, so its expectation needs only
    /// each dimension's marginal: it is the average of [`GoalCodes::frame_cost`] over infinitely
    /// many frames drawn from those distributions, not one draw's cost. It is L1 whatever cost
    /// the goal was decoded for (the expectation of L2 is not a function of the marginals).
    /// A non-finite logit (NaN or ±∞) has probability 0, and a distribution with no finite
    /// logit counts as digit (or entry) 0, the sampler's pick when every logit is NaN or −∞
    /// (it would pick a +∞ logit, which a trained model does not output). A `W` that is
    /// neither head's width is refused with [`FsqError::LengthMismatch`] (`expected` the
    /// factorized width).
    pub fn expected_l1_cost<const W: usize>(
        &self,
        logits: &[[f32; W]; N],
    ) -> Result<f32, FsqError> {
        let factorized = self.fsq.factorized_width();
        let mut sum = 0.0f32;
        if W == factorized {
            for (g, token) in self.codes.iter().zip(logits) {
                let mut start = 0;
                for (dim, &level) in self.fsq.levels().iter().enumerate() {
                    let l = &token[start..start + usize::from(level)];
                    sum += expected_distance(l, |k| {
                        libm::fabsf(self.fsq.digit_code(dim, k as u8) - g[dim])
                    });
                    start += usize::from(level);
                }
            }
        } else if W == usize::from(self.fsq.codebook_size()) {
            let d = self.fsq.dims();
            for (g, token) in self.codes.iter().zip(logits) {
                sum += expected_distance(token, |k| {
                    let mut c = [0.0f32; MAX_DIMS];
                    // k < W, the codebook size: every entry decodes.
                    match self.fsq.code(k as u16, &mut c[..d]) {
                        Ok(()) => LatentCost::L1.code_distance_same_len(&g[..d], &c[..d]),
                        Err(_) => 0.0,
                    }
                });
            }
        } else {
            return Err(FsqError::LengthMismatch {
                expected: factorized,
                found: W,
            });
        }
        Ok(sum / N as f32)
    }

    /// Scores a batch of frames into `out` (same length as `frames`).
    pub fn frame_costs(&self, frames: &[[u16; N]], out: &mut [f32]) -> Result<(), FsqError> {
        if frames.len() != out.len() {
            return Err(FsqError::LengthMismatch {
                expected: frames.len(),
                found: out.len(),
            });
        }
        for (f, o) in frames.iter().zip(out.iter_mut()) {
            *o = self.frame_cost(f)?;
        }
        Ok(())
    }
}

/// `Σ_k p_k · dist(k)` for `p` the softmax of `logits` at temperature 1 (non-finite logits
/// weigh 0; with no finite logit, `dist(0)`).
fn expected_distance(logits: &[f32], dist: impl Fn(usize) -> f32) -> f32 {
    let max = logits
        .iter()
        .copied()
        .filter(|l| l.is_finite())
        .fold(f32::NEG_INFINITY, f32::max);
    if !max.is_finite() {
        return dist(0);
    }
    let (mut total, mut weighted) = (0.0f32, 0.0f32);
    for (k, &l) in logits.iter().enumerate() {
        if l.is_finite() {
            let e = exp(l - max);
            total += e;
            weighted += e * dist(k);
        }
    }
    weighted / total
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn token() -> impl Strategy<Value = u16> {
        0u16..64_000
    }

    #[test]
    fn l1_of_extreme_codes_is_the_sum_of_ranges() {
        let f = Fsq::default_levels();
        // 0 = all digits 0 (codes −1), 63999 = all top digits (0.75 ×3, 1.0 ×3).
        let d = LatentCost::L1.token_distance(&f, 0, 63_999).unwrap();
        assert_eq!(d, 3.0 * 1.75 + 3.0 * 2.0);
        let e = LatentCost::L2.token_distance(&f, 0, 63_999).unwrap();
        assert!((e - libm::sqrtf(3.0 * 1.75 * 1.75 + 3.0 * 4.0)).abs() < 1e-6);
    }

    #[test]
    fn l1_weighs_normalised_codes_not_raw_digits() {
        let f = Fsq::default_levels();
        // One step in dimension 0 (8 levels) is 0.25 of code; one step in dimension 3
        // (5 levels, basis 512) is 0.5.
        assert_eq!(LatentCost::L1.token_distance(&f, 0, 1).unwrap(), 0.25);
        assert_eq!(LatentCost::L1.token_distance(&f, 0, 512).unwrap(), 0.5);
    }

    #[test]
    fn out_of_range_tokens_are_errors() {
        let f = Fsq::default_levels();
        assert!(LatentCost::L1.token_distance(&f, 64_000, 0).is_err());
        assert!(GoalCodes::<2>::new(&f, LatentCost::L1, &[1, 64_000]).is_err());
        let g = GoalCodes::<2>::new(&f, LatentCost::L1, &[1, 2]).unwrap();
        assert!(g.frame_cost(&[u16::MAX, 0]).is_err());
        assert!(LatentCost::L1.frame_distance(&f, &[1], &[1, 2]).is_err());
    }

    #[test]
    fn code_distance_refuses_different_lengths_instead_of_truncating() {
        for cost in [LatentCost::L1, LatentCost::L2] {
            assert_eq!(
                cost.code_distance(&[0.0, 1.0, 0.5], &[0.0, 1.0]),
                Err(FsqError::LengthMismatch {
                    expected: 3,
                    found: 2
                })
            );
            assert_eq!(
                cost.code_distance(&[], &[1.0]),
                Err(FsqError::LengthMismatch {
                    expected: 0,
                    found: 1
                })
            );
            assert_eq!(cost.code_distance(&[], &[]), Ok(0.0));
        }
        assert_eq!(
            LatentCost::L1.code_distance(&[1.0, -1.0], &[0.5, 0.5]),
            Ok(2.0)
        );
        assert_eq!(
            LatentCost::L2.code_distance(&[3.0, 0.0], &[0.0, 4.0]),
            Ok(5.0)
        );
    }

    #[test]
    fn a_goal_of_no_tokens_is_refused_at_construction() {
        let f = Fsq::default_levels();
        for cost in [LatentCost::L1, LatentCost::L2] {
            assert_eq!(
                GoalCodes::<0>::new(&f, cost, &[]),
                Err(FsqError::EmptyFrame)
            );
        }
    }

    #[test]
    fn frame_distance_errors_report_the_true_lengths() {
        let f = Fsq::default_levels();
        let c = LatentCost::L1;
        assert_eq!(
            c.frame_distance(&f, &[1], &[1, 2]),
            Err(FsqError::LengthMismatch {
                expected: 1,
                found: 2
            })
        );
        // An empty `a` against a non-empty `b` used to report `expected: 1`.
        assert_eq!(
            c.frame_distance(&f, &[], &[1, 2, 3]),
            Err(FsqError::LengthMismatch {
                expected: 0,
                found: 3
            })
        );
        assert_eq!(
            c.frame_distance(&f, &[1, 2], &[]),
            Err(FsqError::LengthMismatch {
                expected: 2,
                found: 0
            })
        );
        assert_eq!(c.frame_distance(&f, &[], &[]), Err(FsqError::EmptyFrame));
        assert_eq!(
            c.frame_distance(&f, &[1, 64_000], &[1, 2]),
            Err(FsqError::IndexOutOfRange {
                index: 64_000,
                codebook_size: 64_000
            })
        );
    }

    #[test]
    fn frame_costs_reports_the_true_lengths_and_bad_tokens() {
        let f = Fsq::default_levels();
        let g = GoalCodes::<2>::new(&f, LatentCost::L1, &[1, 2]).unwrap();
        let mut out = [0.0f32; 3];
        assert_eq!(
            g.frame_costs(&[[1, 2], [2, 1]], &mut out),
            Err(FsqError::LengthMismatch {
                expected: 2,
                found: 3
            })
        );
        assert_eq!(
            g.frame_cost(&[1, 64_001]),
            Err(FsqError::IndexOutOfRange {
                index: 64_001,
                codebook_size: 64_000
            })
        );
        assert_eq!(
            GoalCodes::<2>::new(&f, LatentCost::L1, &[u16::MAX, 0]),
            Err(FsqError::IndexOutOfRange {
                index: u16::MAX,
                codebook_size: 64_000
            })
        );
    }

    /// Softmax of `l` at temperature 1, in f64 (the reference for the expected cost).
    fn softmax64(l: &[f32]) -> std::vec::Vec<f64> {
        let max = l.iter().copied().fold(f32::NEG_INFINITY, f32::max);
        let e: std::vec::Vec<f64> = l.iter().map(|&x| f64::from(x - max).exp()).collect();
        let total: f64 = e.iter().sum();
        e.iter().map(|x| x / total).collect()
    }

    /// Levels 3 and 4: a codebook of 12, small enough to enumerate.
    fn small() -> Fsq {
        Fsq::new(&[3, 4]).unwrap()
    }

    #[test]
    fn expected_cost_refuses_a_width_of_neither_head() {
        let f = Fsq::default_levels();
        let g = GoalCodes::<1>::new(&f, LatentCost::L1, &[5]).unwrap();
        assert_eq!(
            g.expected_l1_cost(&[[0.0f32; 5]]),
            Err(FsqError::LengthMismatch {
                expected: 39,
                found: 5
            })
        );
    }

    #[test]
    fn expected_cost_of_a_certain_frame_is_its_cost_and_non_finite_logits_weigh_nothing() {
        let f = small();
        let g = GoalCodes::<2>::new(&f, LatentCost::L1, &[7, 2]).unwrap();
        // Token 0 certain of digits (1, 3) = index 10, token 1 of digits (0, 0) = index 0; the
        // other logits are NaN or −∞ (no weight) or far below.
        let n = f32::NAN;
        let logits = [
            [n, 0.0, f32::NEG_INFINITY, n, -200.0, n, 0.0],
            [0.0, f32::NEG_INFINITY, n, 0.0, n, n, -300.0],
        ];
        // (Equal up to the order of the additions.)
        let close = |a: f32, b: f32| (a - b).abs() < 1e-6;
        let want = g.frame_cost(&[10, 0]).unwrap();
        assert!(close(g.expected_l1_cost(&logits).unwrap(), want));
        // No finite logit in a dimension: digit 0, as the sampler picks.
        let zero = g.frame_cost(&[0, 0]).unwrap();
        assert!(close(g.expected_l1_cost(&[[n; 7], [n; 7]]).unwrap(), zero));
        let none_joint = [[f32::NEG_INFINITY; 12], [n; 12]];
        assert!(close(g.expected_l1_cost(&none_joint).unwrap(), zero));
        assert!(zero > 0.0 && want > 0.0 && want != zero);
    }

    proptest! {
        #[test]
        fn code_distance_agrees_with_token_distance(a in token(), b in token()) {
            let f = Fsq::default_levels();
            let (mut ca, mut cb) = ([0.0f32; 6], [0.0f32; 6]);
            f.code(a, &mut ca).unwrap();
            f.code(b, &mut cb).unwrap();
            for cost in [LatentCost::L1, LatentCost::L2] {
                prop_assert_eq!(cost.code_distance(&ca, &cb), cost.token_distance(&f, a, b));
            }
        }

        #[test]
        fn token_distance_is_a_metric(a in token(), b in token(), c in token()) {
            let f = Fsq::default_levels();
            for cost in [LatentCost::L1, LatentCost::L2] {
                let ab = cost.token_distance(&f, a, b).unwrap();
                let ba = cost.token_distance(&f, b, a).unwrap();
                let ac = cost.token_distance(&f, a, c).unwrap();
                let cb = cost.token_distance(&f, c, b).unwrap();
                prop_assert!(ab >= 0.0);
                prop_assert_eq!(ab, ba);
                prop_assert_eq!(cost.token_distance(&f, a, a).unwrap(), 0.0);
                prop_assert_eq!(ab == 0.0, a == b);
                prop_assert!(ab <= ac + cb + 1e-5, "triangle inequality: {} > {} + {}", ab, ac, cb);
            }
        }

        #[test]
        fn goal_codes_agree_with_frame_distance(g in proptest::array::uniform8(token()), p in proptest::array::uniform8(token())) {
            let f = Fsq::default_levels();
            for cost in [LatentCost::L1, LatentCost::L2] {
                let goal = GoalCodes::new(&f, cost, &g).unwrap();
                let fast = goal.frame_cost(&p).unwrap();
                let slow = cost.frame_distance(&f, &g, &p).unwrap();
                prop_assert!((fast - slow).abs() <= 1e-6 * slow.max(1.0));
                let mut out = [0.0f32; 2];
                goal.frame_costs(&[p, g], &mut out).unwrap();
                prop_assert_eq!(out[0], fast);
                prop_assert_eq!(out[1], 0.0);
            }
        }

        #[test]
        fn expected_cost_is_the_mean_cost_over_every_frame(
            l in proptest::array::uniform2(proptest::array::uniform7(-4.0f32..4.0)),
            j in proptest::array::uniform2(proptest::array::uniform12(-4.0f32..4.0)),
            goal in proptest::array::uniform2(0u16..12),
        ) {
            let f = small();
            // Whatever cost the goal was decoded for, the expectation is of L1.
            for cost in [LatentCost::L1, LatentCost::L2] {
                let g = GoalCodes::<2>::new(&f, cost, &goal).unwrap();
                // Factorized head: a frame's probability is the product of its tokens' digits'.
                let mut want = 0.0f64;
                for (t, tl) in l.iter().enumerate() {
                    let (p0, p1) = (softmax64(&tl[..3]), softmax64(&tl[3..]));
                    for k in 0..12u16 {
                        let d = LatentCost::L1.token_distance(&f, k, goal[t]).unwrap();
                        want += p0[usize::from(k % 3)] * p1[usize::from(k / 3)] * f64::from(d);
                    }
                }
                let got = f64::from(g.expected_l1_cost(&l).unwrap());
                prop_assert!((got - want / 2.0).abs() < 1e-5, "{} vs {}", got, want / 2.0);
                // Joint head: one softmax over the codebook.
                let mut want = 0.0f64;
                for (t, tl) in j.iter().enumerate() {
                    let p = softmax64(tl);
                    for k in 0..12u16 {
                        let d = LatentCost::L1.token_distance(&f, k, goal[t]).unwrap();
                        want += p[usize::from(k)] * f64::from(d);
                    }
                }
                let got = f64::from(g.expected_l1_cost(&j).unwrap());
                prop_assert!((got - want / 2.0).abs() < 1e-5, "{} vs {}", got, want / 2.0);
            }
        }

        #[test]
        fn l2_never_exceeds_l1(a in token(), b in token()) {
            let f = Fsq::default_levels();
            prop_assert!(LatentCost::L2.token_distance(&f, a, b).unwrap() <= LatentCost::L1.token_distance(&f, a, b).unwrap() + 1e-6);
        }
    }
}
