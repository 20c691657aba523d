//! `e^x` in a form the compiler turns into vector code on every target, and that gives the
//! same bits on every target: the exponential of MaskGIT's softmax weights (`maskgit`) and of
//! the native world model's attention, GELU and SiLU (`plan8-onnx`).
//!
//! Why not `libm::expf`: it is a call per value. The sampler computes about 1.5 million softmax
//! weights per closed-loop plan (39 logits of each masked token, 20 masked tokens of a frame in
//! its three sampled steps, 240 rollouts, 8 frames), and `libm`'s calls were 9.7 % of a plan's
//! CPU time (`perf record` of `plan8-sim bench-plan --inputs`, session 17); in the native world
//! model they had been 14 % of a call. A bit-exact vector copy of `libm`'s algorithm was tried
//! in session 15 and was 1.6× slower than its scalar calls (`docs/performance.md`); this is
//! another algorithm, within 1 ulp of `e^x` (a test sweeps the domain against `f64`), whose
//! results differ from `libm`'s in the last bit of some values.
//!
//! It uses only IEEE-754 additions, multiplications and bit operations: no fused multiply-add
//! (so the AVX2 + FMA copies of `plan8-onnx` compute the same bits as the baseline ones) and
//! no subnormal result (so a target's flush-to-zero mode changes nothing); the plan
//! fingerprints compare x86_64, aarch64 and a Cortex-M4F bit for bit.
//!
//! The method: Cody–Waite argument reduction `x = k·ln 2 + r`, `|r| ≤ ln 2 / 2`, with `k`
//! rounded by the 1.5·2²³ shift; Cephes' `expf` polynomial for `e^r` (degree 7); `2^k` built in
//! the exponent bits.

/// The smallest argument: lower ones are raised to it. `e^-86` is 4.5e-38, a normal number,
/// and negligible beside a softmax's largest weight, which is 1.
pub const EXP_MIN: f32 = -86.0;
/// The largest argument: higher ones are lowered to it (`e^88` is 1.7e38; `f32::MAX` is 3.4e38).
pub const EXP_MAX: f32 = 88.0;

const LOG2_E: f32 = core::f32::consts::LOG2_E;
/// ln 2 in 9 significant bits (0.693359375 exactly), so that `k · LN2_HI` is exact for
/// |k| < 2¹⁵.
const LN2_HI: f32 = 0.693_359_4;
/// ln 2 − `LN2_HI`.
const LN2_LO: f32 = -2.121_944_4e-4;
/// 1.5·2²³: adding it rounds a float of magnitude below 2²² to an integer, held in the low
/// bits of the sum's mantissa.
const SHIFT: f32 = 12_582_912.0;
/// Cephes' `expf` polynomial: `e^r ≈ 1 + r + r²·(P0 + r·(P1 + … + r·P5))` on |r| ≤ ln 2 / 2.
const P: [f32; 6] = [
    5e-1,
    1.666_666_6e-1,
    4.166_579_6e-2,
    8.333_452e-3,
    1.398_199_9e-3,
    1.987_569_1e-4,
];

/// `e^x` for `EXP_MIN ≤ x ≤ EXP_MAX`, within 1 ulp of the exact value. Other arguments are
/// clamped into that range first (NaN and −∞ to `EXP_MIN`, so they give 4.5e-38, not 0: a
/// softmax that must give a non-finite logit no weight skips it, as the sampler does). No
/// branch and no select, so that loops over it vectorise (a select made the compiler branch
/// around the polynomial, lane by lane).
#[inline(always)]
pub fn exp(x: f32) -> f32 {
    // Not `clamp`, which passes NaN through: `max` returns its other operand for NaN.
    #[allow(clippy::manual_clamp)]
    let x = x.max(EXP_MIN).min(EXP_MAX);
    let t = x * LOG2_E + SHIFT;
    let k = t - SHIFT;
    let r = (x - k * LN2_HI) - k * LN2_LO;
    let p = P[5];
    let p = p * r + P[4];
    let p = p * r + P[3];
    let p = p * r + P[2];
    let p = p * r + P[1];
    let p = p * r + P[0];
    let e = p * (r * r) + r + 1.0;
    // k ∈ [−124, 127] is `t`'s bit pattern minus SHIFT's; 2^k through the exponent bits
    // (integer arithmetic on the bits, unlike a saturating float-to-int `as`, vectorises).
    let ki = t.to_bits().wrapping_sub(SHIFT.to_bits()) as i32;
    let scale = f32::from_bits((ki.wrapping_add(127) as u32) << 23);
    e * scale
}

/// [`exp`] of every element of `xs`, in place; written for the compiler to run several lanes
/// at once.
#[inline(always)]
pub fn exp_in_place<const K: usize>(xs: &mut [f32; K]) {
    for x in xs.iter_mut() {
        *x = exp(*x);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Distance in units in the last place of `e^x` (in f32), against the exact value in f64.
    fn ulps(x: f32) -> f64 {
        let exact = libm::exp(f64::from(x));
        let got = f64::from(exp(x));
        let ulp = f64::from(f32::from_bits((exact as f32).to_bits() + 1) - exact as f32);
        (got - exact).abs() / ulp
    }

    #[test]
    fn within_one_ulp_across_the_domain() {
        // Every 61st float of [EXP_MIN, 0] and of [0, EXP_MAX] (about 36 million), and
        // arguments near the ends of the reduction's range.
        let mut worst = (0.0f64, 0.0f32);
        let mut check = |x: f32| {
            let u = ulps(x);
            if u > worst.0 {
                worst = (u, x);
            }
        };
        for (from, to) in [(-0.0f32, EXP_MIN), (0.0f32, EXP_MAX)] {
            let mut bits = from.to_bits();
            while bits <= to.to_bits() {
                check(f32::from_bits(bits));
                bits += 61;
            }
        }
        for x in [
            0.0,
            -0.0,
            EXP_MIN,
            EXP_MAX,
            -1e-30,
            1e-30,
            -0.346_573_6,
            0.346_573_6,
            -1.0,
        ] {
            check(x);
        }
        println!("largest error {:.3} ulp at x = {:e}", worst.0, worst.1);
        assert!(worst.0 <= 1.0, "{} ulp at x = {:e}", worst.0, worst.1);
    }

    #[test]
    fn arguments_outside_the_domain_are_clamped_into_it() {
        let smallest = exp(EXP_MIN);
        assert!(smallest.is_normal() && smallest > 0.0, "{smallest:e}");
        assert!((f64::from(smallest) / libm::exp(-86.0) - 1.0).abs() < 1e-6);
        for x in [f32::NEG_INFINITY, f32::NAN, -86.000_01, -1e30, f32::MIN] {
            assert_eq!(exp(x).to_bits(), smallest.to_bits(), "x = {x}");
        }
        let largest = exp(EXP_MAX);
        assert!(largest.is_finite() && largest > 1e38, "{largest:e}");
        for x in [f32::INFINITY, 88.000_01, 1e30, f32::MAX] {
            assert_eq!(exp(x).to_bits(), largest.to_bits(), "x = {x}");
        }
        assert_eq!(exp(0.0), 1.0);
        assert_eq!(exp(-0.0), 1.0);
    }

    #[test]
    fn in_place_matches_the_scalar_form_bit_for_bit() {
        let mut xs = [0.0f32; 16];
        for (i, x) in xs.iter_mut().enumerate() {
            *x = -(i as f32) * 5.7 - 0.013 * i as f32;
        }
        let want: [u32; 16] = core::array::from_fn(|i| exp(xs[i]).to_bits());
        exp_in_place(&mut xs);
        assert_eq!(xs.map(f32::to_bits), want);
    }

    #[test]
    fn monotone_on_a_fine_grid() {
        // A softmax's weights keep the logits' order.
        let mut prev = 0.0f32;
        let mut x = EXP_MIN;
        while x <= EXP_MAX {
            let e = exp(x);
            assert!(e >= prev, "e^{x} = {e} < {prev}");
            prev = e;
            x += 1e-3;
        }
    }
}
