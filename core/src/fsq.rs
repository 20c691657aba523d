//! Finite scalar quantization (FSQ), bit-compatible with vector-quantize-pytorch's `FSQ`.
//!
//! A token is a point of a small integer lattice: each of up to [`MAX_DIMS`] dimensions takes
//! one of `L_i` levels. The encoder's continuous latent `z` is bounded with
//! `tanh(z + shift) · half_l − offset`, rounded half-to-even (as `torch.round`), and the digits
//! are packed into one index with the radix basis `[1, L_0, L_0·L_1, …]` (first dimension least
//! significant). The default levels `[8, 8, 8, 5, 5, 5]` give a codebook of 64,000, so a token
//! fits a `u16`.
//!
//! Parity: the formulas are evaluated in `f32` in the same order as the reference, with `libm`'s
//! `tanhf`/`atanhf`. Indices and codes match the reference exactly for every input whose bounded
//! value is not within a few ulps of a rounding boundary (`k + 0.5`); on such a knife edge two
//! correct `tanh` implementations may round differently (see `scripts/fsq/make_vectors.py` and
//! `core/tests/fsq_parity.rs`, which test 12,000 vectors, a third of them within 1e-5 of a
//! boundary).

use core::fmt;

/// Most dimensions an [`Fsq`] may have.
pub const MAX_DIMS: usize = 8;

/// The ε of the reference `bound`: levels are stretched by `1 + ε` so that the extremes are
/// reachable.
const BOUND_EPS: f32 = 1e-3;

/// Why an FSQ configuration, a latent, an index, a digit vector or a frame was refused.
///
/// Every variant reports the true values involved: a length error gives the length the call
/// needed and the length of the slice that did not have it.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum FsqError {
    /// The level list was empty or had more than [`MAX_DIMS`] entries.
    BadDimensionCount {
        /// Number of levels given.
        found: usize,
    },
    /// A level was below 2 (one level carries no information; the reference refuses 2 without
    /// its symmetry-preserving mode, and so do we).
    BadLevel {
        /// Dimension whose level is wrong.
        dim: usize,
        /// The level found there.
        found: u8,
    },
    /// The product of the levels does not fit a `u16` token (at most 65,535 codes, as the mask
    /// token takes the id equal to the codebook size).
    CodebookTooLarge {
        /// Product of the levels.
        found: u32,
    },
    /// A token index was not below the codebook size.
    IndexOutOfRange {
        /// The index found.
        index: u16,
        /// The codebook size it must stay below.
        codebook_size: u16,
    },
    /// A slice had the wrong length.
    LengthMismatch {
        /// Expected length.
        expected: usize,
        /// Length found.
        found: usize,
    },
    /// A latent value was NaN or infinite. The reference would turn NaN into an arbitrary
    /// token and ±∞ into an extreme one; plan8 refuses both, so that a broken encoder output
    /// never reaches the planner as a valid token.
    NonFiniteLatent {
        /// Position of the first non-finite value in the latent slice passed to the call
        /// (for a batch, the position in the flat `tokens × dims` slice: token
        /// `index / dims`, dimension `index % dims`).
        index: usize,
    },
    /// A digit of a digit vector was not below the level of its dimension.
    DigitOutOfRange {
        /// Dimension of the digit.
        dim: usize,
        /// The digit found.
        digit: u8,
        /// The level of that dimension: digits must be below it.
        level: u8,
    },
    /// A frame had no tokens, so it has no mean token distance (a 0-token goal, or two empty
    /// frames).
    EmptyFrame,
}

impl fmt::Display for FsqError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            FsqError::BadDimensionCount { found } => {
                write!(f, "FSQ needs 1 to {MAX_DIMS} levels, found {found}")
            }
            FsqError::BadLevel { dim, found } => {
                write!(
                    f,
                    "FSQ level of dimension {dim} must be at least 3, found {found}"
                )
            }
            FsqError::CodebookTooLarge { found } => {
                write!(
                    f,
                    "FSQ codebook must have at most 65535 codes to fit u16 tokens, found {found}"
                )
            }
            FsqError::IndexOutOfRange {
                index,
                codebook_size,
            } => {
                write!(
                    f,
                    "token index {index} is out of range: the codebook has {codebook_size} codes"
                )
            }
            FsqError::LengthMismatch { expected, found } => {
                write!(f, "expected a slice of length {expected}, found {found}")
            }
            FsqError::NonFiniteLatent { index } => {
                write!(f, "latent value at position {index} is NaN or infinite")
            }
            FsqError::DigitOutOfRange { dim, digit, level } => {
                write!(
                    f,
                    "digit {digit} of dimension {dim} is out of range: the level is {level}"
                )
            }
            FsqError::EmptyFrame => write!(f, "a frame must have at least one token"),
        }
    }
}

#[cfg(feature = "std")]
impl std::error::Error for FsqError {}

/// A finite scalar quantizer: levels, radix basis and the per-dimension constants of the
/// reference `bound`, computed once.
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct Fsq {
    dims: usize,
    levels: [u8; MAX_DIMS],
    basis: [u16; MAX_DIMS],
    codebook_size: u16,
    half_l: [f32; MAX_DIMS],
    offset: [f32; MAX_DIMS],
    shift: [f32; MAX_DIMS],
    half_width: [u8; MAX_DIMS],
}

/// The default FSQ levels of CompACT and plan8: a codebook of 64,000.
pub const DEFAULT_LEVELS: [u8; 6] = [8, 8, 8, 5, 5, 5];

impl Fsq {
    /// The default quantizer, levels [`DEFAULT_LEVELS`].
    pub fn default_levels() -> Self {
        // DEFAULT_LEVELS passes `validate` (unit-tested), so no check is needed here.
        Self::build(&DEFAULT_LEVELS)
    }

    /// Builds a quantizer for `levels` (1 to [`MAX_DIMS`] dimensions, each level ≥ 3, product
    /// ≤ 65,535).
    pub fn new(levels: &[u8]) -> Result<Self, FsqError> {
        Self::validate(levels)?;
        Ok(Self::build(levels))
    }

    /// Checks a level list without building anything.
    pub fn validate(levels: &[u8]) -> Result<(), FsqError> {
        let dims = levels.len();
        if dims == 0 || dims > MAX_DIMS {
            return Err(FsqError::BadDimensionCount { found: dims });
        }
        let mut product: u32 = 1;
        for (dim, &l) in levels.iter().enumerate() {
            if l < 3 {
                return Err(FsqError::BadLevel { dim, found: l });
            }
            product *= u32::from(l);
            if product > u32::from(u16::MAX) {
                return Err(FsqError::CodebookTooLarge { found: product });
            }
        }
        Ok(())
    }

    /// Computes basis and bound constants of a validated level list.
    fn build(levels: &[u8]) -> Self {
        let mut out = Fsq {
            dims: levels.len(),
            levels: [0; MAX_DIMS],
            basis: [0; MAX_DIMS],
            codebook_size: 0,
            half_l: [0.0; MAX_DIMS],
            offset: [0.0; MAX_DIMS],
            shift: [0.0; MAX_DIMS],
            half_width: [0; MAX_DIMS],
        };
        let mut product: u32 = 1;
        for (dim, &l) in levels.iter().enumerate() {
            out.basis[dim] = product as u16;
            product *= u32::from(l);
            out.levels[dim] = l;
            // Reference: half_l = (levels - 1) * (1 + eps) / 2, in float32.
            let half_l = (f32::from(l) - 1.0) * (1.0 + BOUND_EPS) / 2.0;
            let offset = if l % 2 == 0 { 0.5 } else { 0.0 };
            out.half_l[dim] = half_l;
            out.offset[dim] = offset;
            out.shift[dim] = libm::atanhf(offset / half_l);
            out.half_width[dim] = l / 2;
        }
        out.codebook_size = product as u16;
        out
    }

    /// Number of dimensions (6 for the default levels).
    pub fn dims(&self) -> usize {
        self.dims
    }

    /// The levels, one per dimension.
    pub fn levels(&self) -> &[u8] {
        &self.levels[..self.dims]
    }

    /// The radix basis `[1, L_0, L_0·L_1, …]`.
    pub fn basis(&self) -> &[u16] {
        &self.basis[..self.dims]
    }

    /// Number of codes (64,000 for the default levels). The mask token of the world model uses
    /// this value as its id.
    pub fn codebook_size(&self) -> u16 {
        self.codebook_size
    }

    /// Sum of the levels: the width of a factorized head (39 for the default levels).
    pub fn factorized_width(&self) -> usize {
        self.levels().iter().map(|&l| usize::from(l)).sum()
    }

    /// Bounded, rounded level of one dimension: an integer in `[−⌊L/2⌋, ⌈L/2⌉ − 1]` for
    /// finite `z` (the public paths refuse non-finite latents before calling this).
    fn quantize_dim(&self, dim: usize, z: f32) -> i32 {
        let bounded = libm::tanhf(z + self.shift[dim]) * self.half_l[dim] - self.offset[dim];
        // Finite `z` gives a finite `bounded`, well inside `i32`; the cast cannot misbehave
        // (and would saturate, NaN to 0, if it were ever reached with a non-finite value).
        round_half_even(bounded) as i32
    }

    /// Token index of one latent vector whose length was checked and whose values are finite.
    fn index_of_finite(&self, z: &[f32]) -> u16 {
        let mut index: u32 = 0;
        for (dim, &zd) in z.iter().enumerate() {
            let q = self.quantize_dim(dim, zd);
            let digit = (q + i32::from(self.half_width[dim])) as u32;
            index += digit * u32::from(self.basis[dim]);
        }
        index as u16
    }

    /// Quantizes one latent vector (length [`Fsq::dims`]) to its token index. A NaN or
    /// infinite value is refused with [`FsqError::NonFiniteLatent`] (its position in `z`).
    pub fn quantize(&self, z: &[f32]) -> Result<u16, FsqError> {
        if z.len() != self.dims {
            return Err(FsqError::LengthMismatch {
                expected: self.dims,
                found: z.len(),
            });
        }
        check_finite(z)?;
        Ok(self.index_of_finite(z))
    }

    /// Quantizes `latents` (`tokens × dims`, row-major) into `indices` (`tokens`).
    ///
    /// A NaN or infinite latent is refused with [`FsqError::NonFiniteLatent`] (its position in
    /// `latents`); all of `latents` is checked before anything is written, so on any error
    /// `indices` is left untouched.
    pub fn quantize_batch(&self, latents: &[f32], indices: &mut [u16]) -> Result<(), FsqError> {
        if indices.len().checked_mul(self.dims) != Some(latents.len()) {
            return Err(FsqError::LengthMismatch {
                expected: indices.len().saturating_mul(self.dims),
                found: latents.len(),
            });
        }
        check_finite(latents)?;
        for (z, out) in latents.chunks_exact(self.dims).zip(indices.iter_mut()) {
            *out = self.index_of_finite(z);
        }
        Ok(())
    }

    /// Checks that `index` is a valid code.
    pub fn check(&self, index: u16) -> Result<(), FsqError> {
        if index < self.codebook_size {
            Ok(())
        } else {
            Err(FsqError::IndexOutOfRange {
                index,
                codebook_size: self.codebook_size,
            })
        }
    }

    /// The digits of `index` (`(index / basis_i) mod L_i`), one per dimension; unused
    /// dimensions are 0.
    pub fn digits(&self, index: u16) -> Result<[u8; MAX_DIMS], FsqError> {
        self.check(index)?;
        let mut d = [0u8; MAX_DIMS];
        for (dim, slot) in d.iter_mut().enumerate().take(self.dims) {
            *slot = ((index / self.basis[dim]) % u16::from(self.levels[dim])) as u8;
        }
        Ok(d)
    }

    /// The token index of a digit vector (length [`Fsq::dims`]); a digit not below the level
    /// of its dimension is refused with [`FsqError::DigitOutOfRange`].
    pub fn index_from_digits(&self, digits: &[u8]) -> Result<u16, FsqError> {
        if digits.len() != self.dims {
            return Err(FsqError::LengthMismatch {
                expected: self.dims,
                found: digits.len(),
            });
        }
        let mut index: u32 = 0;
        for (dim, &d) in digits.iter().enumerate() {
            if d >= self.levels[dim] {
                return Err(FsqError::DigitOutOfRange {
                    dim,
                    digit: d,
                    level: self.levels[dim],
                });
            }
            index += u32::from(d) * u32::from(self.basis[dim]);
        }
        Ok(index as u16)
    }

    /// The normalised code of one digit of dimension `dim`: `(digit − ⌊L/2⌋) / ⌊L/2⌋`.
    /// `dim` and `digit` must be in range (internal use).
    pub(crate) fn digit_code(&self, dim: usize, digit: u8) -> f32 {
        let hw = f32::from(self.half_width[dim]);
        (f32::from(digit) - hw) / hw
    }

    /// Writes the normalised code of `index` (values in `[−1, 1]`) into `code`
    /// (length [`Fsq::dims`]).
    pub fn code(&self, index: u16, code: &mut [f32]) -> Result<(), FsqError> {
        if code.len() != self.dims {
            return Err(FsqError::LengthMismatch {
                expected: self.dims,
                found: code.len(),
            });
        }
        let digits = self.digits(index)?;
        for (dim, c) in code.iter_mut().enumerate() {
            *c = self.digit_code(dim, digits[dim]);
        }
        Ok(())
    }

    /// Decodes `indices` into `codes` (`indices.len() × dims`, row-major). Stops at the first
    /// out-of-range index with an error (the codes of the tokens before it are written).
    pub fn code_batch(&self, indices: &[u16], codes: &mut [f32]) -> Result<(), FsqError> {
        if indices.len().checked_mul(self.dims) != Some(codes.len()) {
            return Err(FsqError::LengthMismatch {
                expected: indices.len().saturating_mul(self.dims),
                found: codes.len(),
            });
        }
        for (&i, c) in indices.iter().zip(codes.chunks_exact_mut(self.dims)) {
            self.code(i, c)?;
        }
        Ok(())
    }

    /// The normalised code that `z` quantizes to (the reference's `quantize`), into `code`.
    ///
    /// Both slices must have length [`Fsq::dims`] (`z` is checked first, then `code`). A NaN or
    /// infinite value of `z` is refused with [`FsqError::NonFiniteLatent`]; on any error `code`
    /// is left untouched.
    pub fn quantize_to_code(&self, z: &[f32], code: &mut [f32]) -> Result<(), FsqError> {
        if z.len() != self.dims {
            return Err(FsqError::LengthMismatch {
                expected: self.dims,
                found: z.len(),
            });
        }
        if code.len() != self.dims {
            return Err(FsqError::LengthMismatch {
                expected: self.dims,
                found: code.len(),
            });
        }
        check_finite(z)?;
        for (dim, (&zd, c)) in z.iter().zip(code.iter_mut()).enumerate() {
            *c = self.quantize_dim(dim, zd) as f32 / f32::from(self.half_width[dim]);
        }
        Ok(())
    }
}

/// Refuses the first NaN or infinite value of `z`, with its position.
fn check_finite(z: &[f32]) -> Result<(), FsqError> {
    match z.iter().position(|x| !x.is_finite()) {
        Some(index) => Err(FsqError::NonFiniteLatent { index }),
        None => Ok(()),
    }
}

/// Rounds to the nearest integer, ties to even (`torch.round`, IEEE roundTiesToEven), for
/// finite `x` of magnitude below 2^23.
pub fn round_half_even(x: f32) -> f32 {
    let r = libm::roundf(x); // ties away from zero
    if libm::fabsf(x - libm::truncf(x)) == 0.5 {
        // A tie: pick the even neighbour.
        let half = r / 2.0;
        if libm::truncf(half) != half {
            return r - libm::copysignf(1.0, x);
        }
    }
    r
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn default_levels_are_valid() {
        assert_eq!(Fsq::validate(&DEFAULT_LEVELS), Ok(()));
        assert_eq!(Fsq::new(&DEFAULT_LEVELS).unwrap(), Fsq::default_levels());
    }

    #[test]
    fn default_levels_have_codebook_64000_and_reference_basis() {
        let f = Fsq::default_levels();
        assert_eq!(f.codebook_size(), 64_000);
        assert_eq!(f.basis(), &[1, 8, 64, 512, 2560, 12800]);
        assert_eq!(f.factorized_width(), 39);
    }

    #[test]
    fn codes_take_the_reference_values() {
        let f = Fsq::default_levels();
        let mut c = [0.0f32; 6];
        f.code(0, &mut c).unwrap();
        assert_eq!(c, [-1.0; 6]);
        f.code(63_999, &mut c).unwrap();
        assert_eq!(c, [0.75, 0.75, 0.75, 1.0, 1.0, 1.0]);
    }

    #[test]
    fn round_half_even_matches_ieee_ties_to_even() {
        for (x, want) in [
            (0.5, 0.0),
            (1.5, 2.0),
            (2.5, 2.0),
            (-0.5, -0.0),
            (-1.5, -2.0),
            (-2.5, -2.0),
            (2.4999, 2.0),
            (3.7, 4.0),
        ] {
            assert_eq!(round_half_even(x), want, "round({x})");
        }
    }

    #[test]
    fn bad_level_lists_are_refused_with_clear_errors() {
        assert_eq!(Fsq::new(&[]), Err(FsqError::BadDimensionCount { found: 0 }));
        assert_eq!(
            Fsq::new(&[8; 9]),
            Err(FsqError::BadDimensionCount { found: 9 })
        );
        assert_eq!(
            Fsq::new(&[8, 2]),
            Err(FsqError::BadLevel { dim: 1, found: 2 })
        );
        assert_eq!(
            Fsq::new(&[255, 255, 2]).unwrap_err(),
            FsqError::BadLevel { dim: 2, found: 2 }
        );
        assert_eq!(
            Fsq::new(&[64, 64, 64]),
            Err(FsqError::CodebookTooLarge { found: 262_144 })
        );
    }

    #[test]
    fn out_of_range_index_is_an_error_not_a_panic() {
        let f = Fsq::default_levels();
        let mut c = [0.0f32; 6];
        assert_eq!(
            f.code(64_000, &mut c),
            Err(FsqError::IndexOutOfRange {
                index: 64_000,
                codebook_size: 64_000
            })
        );
        assert!(f.digits(u16::MAX).is_err());
    }

    #[test]
    fn nan_and_infinite_latents_are_refused_with_their_position() {
        let f = Fsq::default_levels();
        // All NaN used to quantize to the valid token 32036 (every digit at ⌊L/2⌋).
        assert_eq!(
            f.quantize(&[f32::NAN; 6]),
            Err(FsqError::NonFiniteLatent { index: 0 })
        );
        assert_eq!(
            f.quantize(&[0.0, 1e30, -1e30, f32::INFINITY, f32::NAN, 0.0]),
            Err(FsqError::NonFiniteLatent { index: 3 })
        );
        assert_eq!(
            f.quantize(&[0.0, 0.0, 0.0, 0.0, 0.0, f32::NEG_INFINITY]),
            Err(FsqError::NonFiniteLatent { index: 5 })
        );
        // Huge finite latents are fine: they saturate to the extreme levels.
        assert_eq!(f.quantize(&[1e30; 6]), Ok(63_999));
        assert_eq!(f.quantize(&[-1e30; 6]), Ok(0));
        assert_eq!(f.quantize(&[f32::MAX; 6]), Ok(63_999));
        assert_eq!(f.quantize(&[f32::MIN; 6]), Ok(0));
    }

    #[test]
    fn non_finite_latents_in_a_batch_report_their_flat_position_and_write_nothing() {
        let f = Fsq::default_levels();
        let mut latents = [0.25f32; 18];
        latents[13] = f32::NAN; // token 2, dimension 1
        latents[16] = f32::INFINITY;
        let mut out = [7u16; 3];
        assert_eq!(
            f.quantize_batch(&latents, &mut out),
            Err(FsqError::NonFiniteLatent { index: 13 })
        );
        assert_eq!(out, [7; 3]);
        latents[13] = 0.25;
        assert_eq!(
            f.quantize_batch(&latents, &mut out),
            Err(FsqError::NonFiniteLatent { index: 16 })
        );
        assert_eq!(out, [7; 3]);
        latents[16] = 0.25;
        f.quantize_batch(&latents, &mut out).unwrap();
        let single = f.quantize(&[0.25; 6]).unwrap();
        assert_eq!(out, [single; 3]);
    }

    #[test]
    fn non_finite_latents_are_refused_by_quantize_to_code_which_writes_nothing() {
        let f = Fsq::default_levels();
        let mut code = [9.0f32; 6];
        for (pos, bad) in [(0, f32::NAN), (2, f32::INFINITY), (5, f32::NEG_INFINITY)] {
            let mut z = [0.1f32; 6];
            z[pos] = bad;
            assert_eq!(
                f.quantize_to_code(&z, &mut code),
                Err(FsqError::NonFiniteLatent { index: pos })
            );
            assert_eq!(code, [9.0; 6]);
        }
        assert_eq!(
            f.quantize_to_code(&[-f32::NAN; 6], &mut code),
            Err(FsqError::NonFiniteLatent { index: 0 })
        );
    }

    #[test]
    fn length_errors_report_the_true_expected_and_found_lengths() {
        let f = Fsq::default_levels();
        let (mut code6, mut code2, mut code9) = ([0.0f32; 6], [0.0f32; 2], [0.0f32; 9]);
        // quantize_to_code: `z` is checked first, then `code`; each reports its own length.
        assert_eq!(
            f.quantize_to_code(&[0.0; 4], &mut code6),
            Err(FsqError::LengthMismatch {
                expected: 6,
                found: 4
            })
        );
        assert_eq!(
            f.quantize_to_code(&[0.0; 6], &mut code2),
            Err(FsqError::LengthMismatch {
                expected: 6,
                found: 2
            })
        );
        assert_eq!(
            f.quantize_to_code(&[0.0; 6], &mut code9),
            Err(FsqError::LengthMismatch {
                expected: 6,
                found: 9
            })
        );
        // Both wrong: the latent's length is reported (it used to report min(9, 2) = 2).
        assert_eq!(
            f.quantize_to_code(&[0.0; 9], &mut code2),
            Err(FsqError::LengthMismatch {
                expected: 6,
                found: 9
            })
        );
        // A wrong length is reported before a non-finite value.
        assert_eq!(
            f.quantize_to_code(&[f32::NAN; 5], &mut code6),
            Err(FsqError::LengthMismatch {
                expected: 6,
                found: 5
            })
        );
        assert_eq!(
            f.quantize(&[0.0; 7]),
            Err(FsqError::LengthMismatch {
                expected: 6,
                found: 7
            })
        );
        let mut idx = [0u16; 2];
        assert_eq!(
            f.quantize_batch(&[0.0; 13], &mut idx),
            Err(FsqError::LengthMismatch {
                expected: 12,
                found: 13
            })
        );
        assert_eq!(
            f.index_from_digits(&[0; 5]),
            Err(FsqError::LengthMismatch {
                expected: 6,
                found: 5
            })
        );
        assert_eq!(
            f.code(0, &mut code2),
            Err(FsqError::LengthMismatch {
                expected: 6,
                found: 2
            })
        );
        let mut codes = [0.0f32; 11];
        assert_eq!(
            f.code_batch(&[0, 1], &mut codes),
            Err(FsqError::LengthMismatch {
                expected: 12,
                found: 11
            })
        );
    }

    #[test]
    fn out_of_range_digit_is_its_own_error_with_dim_digit_and_level() {
        let f = Fsq::default_levels();
        assert_eq!(
            f.index_from_digits(&[0, 0, 0, 5, 0, 0]),
            Err(FsqError::DigitOutOfRange {
                dim: 3,
                digit: 5,
                level: 5
            })
        );
        assert_eq!(
            f.index_from_digits(&[8, 0, 0, 0, 0, 0]),
            Err(FsqError::DigitOutOfRange {
                dim: 0,
                digit: 8,
                level: 8
            })
        );
        assert_eq!(
            f.index_from_digits(&[7, 7, 7, 4, 4, 255]),
            Err(FsqError::DigitOutOfRange {
                dim: 5,
                digit: 255,
                level: 5
            })
        );
        assert_eq!(f.index_from_digits(&[7, 7, 7, 4, 4, 4]), Ok(63_999));
    }

    #[test]
    fn new_errors_have_a_display() {
        assert_eq!(
            FsqError::NonFiniteLatent { index: 3 }.to_string(),
            "latent value at position 3 is NaN or infinite"
        );
        assert_eq!(
            FsqError::DigitOutOfRange {
                dim: 3,
                digit: 5,
                level: 5
            }
            .to_string(),
            "digit 5 of dimension 3 is out of range: the level is 5"
        );
        assert_eq!(
            FsqError::EmptyFrame.to_string(),
            "a frame must have at least one token"
        );
    }

    /// Any finite `f32`: normal, subnormal or zero, of either sign.
    fn finite_f32() -> impl Strategy<Value = f32> {
        use proptest::num::f32::{NEGATIVE, NORMAL, POSITIVE, SUBNORMAL, ZERO};
        POSITIVE | NEGATIVE | NORMAL | SUBNORMAL | ZERO
    }

    proptest! {
        #[test]
        fn finite_latents_quantize_exactly_as_before(z in proptest::collection::vec(prop_oneof![-8.0f32..8.0, finite_f32()], 6)) {
            // The quantizer before non-finite latents were refused, written out: every finite
            // latent keeps its index bit for bit.
            let f = Fsq::default_levels();
            let mut want: u32 = 0;
            for (dim, &zd) in z.iter().enumerate() {
                let bounded = libm::tanhf(zd + f.shift[dim]) * f.half_l[dim] - f.offset[dim];
                let q = round_half_even(bounded) as i32;
                want += (q + i32::from(f.half_width[dim])) as u32 * u32::from(f.basis[dim]);
            }
            prop_assert_eq!(f.quantize(&z), Ok(want as u16));
        }
    }

    fn levels_strategy() -> impl Strategy<Value = Vec<u8>> {
        proptest::collection::vec(3u8..=12, 1..=4)
    }

    proptest! {
        #[test]
        fn index_digits_roundtrip(levels in levels_strategy(), seed in any::<u32>()) {
            let f = Fsq::new(&levels).unwrap();
            let index = (seed % u32::from(f.codebook_size())) as u16;
            let d = f.digits(index).unwrap();
            prop_assert_eq!(f.index_from_digits(&d[..f.dims()]).unwrap(), index);
        }

        #[test]
        fn quantize_then_code_is_the_reference_quantize(z in proptest::collection::vec(-6.0f32..6.0, 6)) {
            let f = Fsq::default_levels();
            let i = f.quantize(&z).unwrap();
            let mut via_index = [0.0f32; 6];
            let mut direct = [0.0f32; 6];
            f.code(i, &mut via_index).unwrap();
            f.quantize_to_code(&z, &mut direct).unwrap();
            prop_assert_eq!(via_index, direct);
        }

        #[test]
        fn codes_are_in_unit_range_and_monotone_in_z(a in -6.0f32..6.0, b in -6.0f32..6.0) {
            let f = Fsq::new(&[8]).unwrap();
            let (lo, hi) = if a < b { (a, b) } else { (b, a) };
            let (mut cl, mut ch) = ([0.0f32], [0.0f32]);
            f.quantize_to_code(&[lo], &mut cl).unwrap();
            f.quantize_to_code(&[hi], &mut ch).unwrap();
            prop_assert!(cl[0] <= ch[0]);
            prop_assert!((-1.0..=1.0).contains(&cl[0]));
        }
    }
}
