//! The two small seedable PRNGs of plan8, bit-identical on every target.
//!
//! - [`Rng`]: xoshiro128++ (32-bit state words, so it is as fast on a Cortex-M4 as on x86),
//!   seeded through SplitMix64, for the planner's sampling. Floats are made from the top 24
//!   bits; the Gaussian uses Box–Muller with `libm`, whose software `logf`/`sinf`/`cosf`/`sqrtf`
//!   give the same bits everywhere.
//! - [`SplitMix64`] (Steele, Lea, Flood 2014): seeding, stream derivation, and the simulator's
//!   procedural content (worlds, trajectories, evaluation splits, link faults).
//!
//! We keep our own generators instead of `rand`: a plan, a world or a dataset must reproduce
//! from its seed across crate upgrades, and `rand`'s algorithms and `rand_distr`'s samplers do
//! not promise stable output between versions.

/// xoshiro128++ state.
///
/// `Copy` so that fixed arrays of per-rollout streams can be built in `const` context; copying a
/// stream duplicates its future output, so pass it by `&mut`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Rng {
    s: [u32; 4],
}

/// SplitMix64's increment (the golden ratio in 64-bit fixed point).
const GOLDEN_GAMMA: u64 = 0x9E37_79B9_7F4A_7C15;

/// The SplitMix64 output function: a strong 64-bit mixer.
pub fn mix64(mut z: u64) -> u64 {
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// SplitMix64 pseudo-random number generator: tiny, passes BigCrush, good enough for seeding
/// and procedural content.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct SplitMix64 {
    state: u64,
}

impl SplitMix64 {
    /// A generator whose stream is fully determined by `seed`.
    pub const fn new(seed: u64) -> Self {
        Self { state: seed }
    }

    /// A generator for one named sub-stream of `seed` (e.g. "the landmarks of world 7" or
    /// "trajectory 3 of world 7"), statistically independent of other `stream` values.
    pub fn for_stream(seed: u64, stream: u64) -> Self {
        Self::new(mix64(seed ^ mix64(stream.wrapping_add(GOLDEN_GAMMA))))
    }

    /// The next 64 random bits.
    pub fn next_u64(&mut self) -> u64 {
        self.state = self.state.wrapping_add(GOLDEN_GAMMA);
        mix64(self.state)
    }

    /// A uniform `f32` in `[0, 1)` (24 random bits, exactly representable).
    pub fn unit_f32(&mut self) -> f32 {
        (self.next_u64() >> 40) as f32 * (1.0 / (1u64 << 24) as f32)
    }

    /// A uniform `f32` in `[lo, hi)`; returns `lo` when `hi <= lo`.
    pub fn range_f32(&mut self, lo: f32, hi: f32) -> f32 {
        if hi <= lo {
            return lo;
        }
        let v = lo + (hi - lo) * self.unit_f32();
        // Rounding can land exactly on `hi`; keep the interval half-open.
        if v >= hi { lo } else { v }
    }

    /// A uniform integer in `[0, n)`; returns 0 when `n == 0`. Unbiased (Lemire's method with
    /// rejection).
    pub fn below(&mut self, n: u64) -> u64 {
        if n == 0 {
            return 0;
        }
        let threshold = n.wrapping_neg() % n;
        loop {
            let m = u128::from(self.next_u64()) * u128::from(n);
            if (m as u64) >= threshold {
                return (m >> 64) as u64;
            }
        }
    }

    /// True with probability `p` (clamped to `[0, 1]`).
    pub fn chance(&mut self, p: f32) -> bool {
        self.unit_f32() < p
    }

    /// A uniformly chosen element of `items`, or `None` when it is empty.
    pub fn pick<'a, T>(&mut self, items: &'a [T]) -> Option<&'a T> {
        items.get(self.below(items.len() as u64) as usize)
    }
}

impl Rng {
    /// The all-zero state, for buffers that are seeded before use: it yields only zeros (it is
    /// xoshiro's fixed point), and being all zero it lets such buffers live in `.bss` rather
    /// than take flash for an initialiser.
    pub const UNSEEDED: Rng = Rng { s: [0; 4] };

    /// A generator seeded from `seed` (any value, 0 included).
    pub fn new(seed: u64) -> Self {
        let mut sm = SplitMix64::new(seed);
        let a = sm.next_u64();
        let b = sm.next_u64();
        let mut s = [a as u32, (a >> 32) as u32, b as u32, (b >> 32) as u32];
        if s == [0; 4] {
            s[0] = 1; // the all-zero state is a fixed point
        }
        Self { s }
    }

    /// A generator with the raw xoshiro128++ state `s` (an all-zero `s` becomes `[1, 0, 0, 0]`).
    pub fn from_state(s: [u32; 4]) -> Self {
        if s == [0; 4] {
            Self { s: [1, 0, 0, 0] }
        } else {
            Self { s }
        }
    }

    /// Next 32 random bits.
    pub fn next_u32(&mut self) -> u32 {
        let s = &mut self.s;
        let result = s[0].wrapping_add(s[3]).rotate_left(7).wrapping_add(s[0]);
        let t = s[1] << 9;
        s[2] ^= s[0];
        s[3] ^= s[1];
        s[1] ^= s[2];
        s[0] ^= s[3];
        s[2] ^= t;
        s[3] = s[3].rotate_left(11);
        result
    }

    /// Uniform in `[0, 1)`, with 24 bits of resolution.
    pub fn uniform(&mut self) -> f32 {
        (self.next_u32() >> 8) as f32 * (1.0 / 16_777_216.0)
    }

    /// Uniform in `(0, 1)`: never 0, so its logarithm is finite.
    pub fn uniform_open(&mut self) -> f32 {
        ((self.next_u32() >> 8) as f32 + 0.5) * (1.0 / 16_777_216.0)
    }

    /// Uniform integer in `[0, n)` (Lemire's multiply-shift; `n` = 0 gives 0).
    pub fn below(&mut self, n: u32) -> u32 {
        ((u64::from(self.next_u32()) * u64::from(n)) >> 32) as u32
    }

    /// A standard normal sample (Box–Muller, one of the pair).
    pub fn gaussian(&mut self) -> f32 {
        let u1 = self.uniform_open();
        let u2 = self.uniform();
        libm::sqrtf(-2.0 * libm::logf(u1)) * libm::cosf(core::f32::consts::TAU * u2)
    }

    /// A standard Gumbel sample, `−ln(−ln u)`; it takes exactly one [`Rng::next_u32`] from the
    /// stream (MaskGIT's last step relies on that to skip one without computing it).
    pub fn gumbel(&mut self) -> f32 {
        -libm::logf(-libm::logf(self.uniform_open()))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn splitmix_matches_reference_output_for_seed_zero() {
        // Reference values of SplitMix64 seeded with 0 (Vigna's splitmix64.c).
        let mut r = SplitMix64::new(0);
        assert_eq!(r.next_u64(), 0xE220_A839_7B1D_CDAF);
        assert_eq!(r.next_u64(), 0x6E78_9E6A_A1B9_65F4);
        assert_eq!(r.next_u64(), 0x06C4_5D18_8009_454F);
    }

    #[test]
    fn splitmix_unit_and_range_stay_in_their_half_open_intervals() {
        let mut r = SplitMix64::new(42);
        for _ in 0..10_000 {
            let u = r.unit_f32();
            assert!((0.0..1.0).contains(&u));
            let v = r.range_f32(-2.0, 3.0);
            assert!((-2.0..3.0).contains(&v));
            assert!(r.below(7) < 7);
        }
        assert_eq!(r.below(0), 0);
        assert_eq!(r.range_f32(1.0, 1.0), 1.0);
        assert_eq!(r.pick::<u8>(&[]), None);
    }

    #[test]
    fn different_streams_of_one_seed_differ() {
        let a = SplitMix64::for_stream(5, 0).next_u64();
        let b = SplitMix64::for_stream(5, 1).next_u64();
        assert_ne!(a, b);
    }

    #[test]
    fn same_seed_same_stream_and_reference_values() {
        let mut a = Rng::new(42);
        let mut b = Rng::new(42);
        for _ in 0..100 {
            assert_eq!(a.next_u32(), b.next_u32());
        }
        // Pinned values: a change here changes every plan of every seed.
        let mut r = Rng::new(0);
        let first: [u32; 3] = [r.next_u32(), r.next_u32(), r.next_u32()];
        assert_eq!(first, REFERENCE_SEED0);
    }

    const REFERENCE_SEED0: [u32; 3] = [1_179_900_579, 1_938_959_192, 3_089_844_957];

    #[test]
    fn xoshiro128plusplus_matches_the_published_reference_stream() {
        // Reference outputs for state [1, 2, 3, 4] (the authors' C code, also rand_xoshiro's test).
        let mut r = Rng::from_state([1, 2, 3, 4]);
        let got: [u32; 5] = core::array::from_fn(|_| r.next_u32());
        assert_eq!(
            got,
            [641, 1_573_767, 3_222_811_527, 3_517_856_514, 836_907_274]
        );
    }

    #[test]
    fn uniform_stays_in_range_and_has_the_right_mean() {
        let mut r = Rng::new(7);
        let n = 100_000;
        let mut sum = 0.0f64;
        for _ in 0..n {
            let u = r.uniform();
            let o = r.uniform_open();
            assert!((0.0..1.0).contains(&u));
            assert!(o > 0.0 && o < 1.0);
            sum += f64::from(u);
        }
        assert!((sum / f64::from(n) - 0.5).abs() < 0.005);
    }

    #[test]
    fn gaussian_has_unit_moments() {
        let mut r = Rng::new(11);
        let n = 200_000;
        let (mut s1, mut s2) = (0.0f64, 0.0f64);
        for _ in 0..n {
            let g = f64::from(r.gaussian());
            s1 += g;
            s2 += g * g;
        }
        let mean = s1 / f64::from(n);
        let var = s2 / f64::from(n) - mean * mean;
        assert!(mean.abs() < 0.01, "mean {mean}");
        assert!((var - 1.0).abs() < 0.02, "var {var}");
    }

    #[test]
    fn gumbel_has_euler_mascheroni_mean() {
        let mut r = Rng::new(3);
        let n = 200_000;
        let mean: f64 = (0..n).map(|_| f64::from(r.gumbel())).sum::<f64>() / f64::from(n);
        assert!((mean - 0.577_215_66).abs() < 0.01, "mean {mean}");
    }

    proptest::proptest! {
        #[test]
        fn any_seed_gives_in_range_draws(seed in proptest::num::u64::ANY, n in 1u32..=u32::MAX) {
            let mut r = Rng::new(seed);
            for _ in 0..64 {
                proptest::prop_assert!(r.below(n) < n);
                let u = r.uniform();
                proptest::prop_assert!((0.0..1.0).contains(&u));
                proptest::prop_assert!(r.gaussian().is_finite());
                proptest::prop_assert!(r.gumbel().is_finite());
            }
        }
    }

    #[test]
    fn gumbel_takes_one_u32_from_the_stream() {
        let (mut a, mut b) = (Rng::new(11), Rng::new(11));
        for _ in 0..100 {
            let _ = a.gumbel();
            let _ = b.next_u32();
            assert_eq!(a.next_u32(), b.next_u32());
        }
    }

    #[test]
    fn below_is_in_range() {
        let mut r = Rng::new(5);
        let mut seen = [false; 7];
        for _ in 0..1000 {
            let v = r.below(7);
            assert!(v < 7);
            seen[v as usize] = true;
        }
        assert!(seen.iter().all(|&s| s));
        assert_eq!(r.below(0), 0);
    }
}
