//! MaskGIT sampling of the next token frame, for a batch of rollouts in fixed memory.
//!
//! All `N` target tokens start masked. At step `s = 0..S−1`, with `r = (s+1)/S`, the world model
//! predicts every token; each still-masked token is sampled at temperature `t·(1 − r)` (so the
//! last step takes the argmax) and scored by its log-probability plus Gumbel noise of scale
//! `g·(1 − r)`; tokens known before the step score `+∞`. The most confident are kept and the rest
//! re-masked so that the number still masked follows the schedule — cosine `⌊N·cos(π/2·r)⌋`
//! (paper) or linear `⌊N·(1 − r)⌋` (reference code). Each step unmasks at least one token and
//! the last unmasks all.
//!
//! History masking (discrete diffusion forcing at inference): before the model sees the history,
//! `⌊ρ·N⌋` random tokens of every history frame are replaced by the mask id (ρ = 0.2 in the
//! paper), redrawn per world-model call or per rollout step ([`HistoryMaskRedraw`]).
//!
//! Each rollout has its own PRNG stream, so a rollout's samples do not depend on which batch or
//! thread it ran in.

use crate::action::Action;
use crate::exp::{EXP_MIN, exp, exp_in_place};
use crate::fsq::Fsq;
use crate::rng::Rng;
use crate::world_model::{HeadKind, WorldModel};

/// How many tokens stay masked after each MaskGIT step.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum MaskSchedule {
    /// `⌊N·cos(π/2·r)⌋`, the paper's schedule.
    #[default]
    Cosine,
    /// `⌊N·(1 − r)⌋`, the reference code's schedule.
    Linear,
}

/// When the random history mask is redrawn.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum HistoryMaskRedraw {
    /// Before every world-model call (DESIGN.md's protocol); the context is set each call.
    #[default]
    PerCall,
    /// Once per rollout step; the context is set once and reused by every MaskGIT step, which
    /// lets a model cache the encoded history.
    PerStep,
}

/// Parameters of the MaskGIT sampler.
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct MaskGitConfig {
    /// Sampling steps `S` (4 for 8 tokens, 8 for 16 in the paper).
    pub steps: u8,
    /// Masking schedule.
    pub schedule: MaskSchedule,
    /// Sampling temperature `t` at `r = 0`, annealed linearly to 0 at the last step.
    pub temperature: f32,
    /// Scale `g` of the Gumbel noise added to confidences, annealed like the temperature.
    pub gumbel_scale: f32,
    /// Fraction ρ of each history frame's tokens masked at inference.
    pub history_mask_ratio: f32,
    /// When the history mask is redrawn.
    pub history_mask_redraw: HistoryMaskRedraw,
}

impl MaskGitConfig {
    /// The paper's sampler for `tokens` tokens per frame: 4 steps for 8 tokens, 8 for 16,
    /// cosine schedule, temperature 1, Gumbel scale 1, 20 % history masking per call.
    pub const fn paper(tokens: usize) -> Self {
        Self {
            steps: if tokens > 8 { 8 } else { 4 },
            schedule: MaskSchedule::Cosine,
            temperature: 1.0,
            gumbel_scale: 1.0,
            history_mask_ratio: 0.2,
            history_mask_redraw: HistoryMaskRedraw::PerCall,
        }
    }

    /// Tokens left masked after step `step` (0-based) of a frame of `n` tokens when
    /// `masked_before` were masked going into it.
    pub fn masked_after(&self, step: u8, n: usize, masked_before: usize) -> usize {
        if step.saturating_add(1) >= self.steps {
            return 0;
        }
        let r = f32::from(step + 1) / f32::from(self.steps);
        let sched = match self.schedule {
            MaskSchedule::Cosine => {
                libm::floorf(n as f32 * libm::cosf(core::f32::consts::FRAC_PI_2 * r))
            }
            MaskSchedule::Linear => libm::floorf(n as f32 * (1.0 - r)),
        };
        let sched = if sched > 0.0 { sched as usize } else { 0 };
        sched.min(masked_before.saturating_sub(1))
    }

    /// History tokens masked per frame: `⌊ρ·n⌋`, at most `n`.
    pub fn history_masked_per_frame(&self, n: usize) -> usize {
        let k = libm::floorf(self.history_mask_ratio * n as f32);
        if k > 0.0 { (k as usize).min(n) } else { 0 }
    }
}

/// Buffers for one batch of `B` rollouts of frames with `N` tokens, a history of `TAU` frames
/// and `W` logits per token: everything the sampler and the planner touch per world-model call.
/// Construct it once (it is `const`, so it can live in a `static` on a microcontroller).
pub struct RolloutScratch<const N: usize, const TAU: usize, const B: usize, const W: usize> {
    /// History window of each rollout, oldest frame first.
    pub history: [[[u16; N]; TAU]; B],
    /// The action each rollout takes from its newest history frame.
    pub actions: [Action; B],
    /// Per-rollout PRNG streams.
    pub rngs: [Rng; B],
    /// The sampled next frame of each rollout (the sampler's output).
    pub targets: [[u16; N]; B],
    /// History as the model sees it, after history masking.
    pub masked_history: [[[u16; N]; TAU]; B],
    /// Logits written by the world model.
    pub logits: [[[f32; W]; N]; B],
}

impl<const N: usize, const TAU: usize, const B: usize, const W: usize>
    RolloutScratch<N, TAU, B, W>
{
    /// Zeroed buffers (all bits zero, so a `static` of them lands in `.bss`); the PRNG streams
    /// are [`Rng::UNSEEDED`] until the planner seeds them.
    pub const fn new() -> Self {
        Self {
            history: [[[0; N]; TAU]; B],
            actions: [Action::STOP; B],
            rngs: [Rng::UNSEEDED; B],
            targets: [[0; N]; B],
            masked_history: [[[0; N]; TAU]; B],
            logits: [[[0.0; W]; N]; B],
        }
    }

    /// Bytes these buffers occupy.
    pub const fn footprint_bytes() -> usize {
        core::mem::size_of::<Self>()
    }

    /// Zeroed buffers on the heap, built in place (a joint-head scratch is megabytes, more than
    /// a thread's stack can hold while `new()` builds it).
    #[cfg(feature = "std")]
    pub fn boxed() -> std::boxed::Box<Self> {
        let zeroed = std::boxed::Box::<Self>::new_zeroed();
        // SAFETY: every field is an array of integers, floats or `Rng` (four `u32`s), for all
        // of which the all-zero bit pattern is a valid value; all zero is exactly `new()`.
        #[allow(unsafe_code)]
        unsafe {
            zeroed.assume_init()
        }
    }
}

impl<const N: usize, const TAU: usize, const B: usize, const W: usize> Default
    for RolloutScratch<N, TAU, B, W>
{
    fn default() -> Self {
        Self::new()
    }
}

/// Why sampling failed.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum SampleError<E> {
    /// The world model returned an error.
    Model(E),
    /// The model's shape or head does not fit the buffers or the quantizer.
    ShapeMismatch {
        /// What the sampler needed (tokens, history length or logits per token).
        expected: usize,
        /// What the model or buffer offered.
        found: usize,
    },
}

impl<E: core::fmt::Display> core::fmt::Display for SampleError<E> {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            SampleError::Model(e) => write!(f, "the world model failed: {e}"),
            SampleError::ShapeMismatch { expected, found } => write!(
                f,
                "the world model does not fit the sampler: {expected} needed, {found} found"
            ),
        }
    }
}

#[cfg(feature = "std")]
impl<E: core::fmt::Debug + core::fmt::Display> std::error::Error for SampleError<E> {}

/// MaskGIT sampler: a configuration bound to a quantizer.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MaskGitSampler {
    config: MaskGitConfig,
    fsq: Fsq,
}

impl MaskGitSampler {
    /// A sampler for tokens of `fsq`.
    pub fn new(config: MaskGitConfig, fsq: Fsq) -> Self {
        Self { config, fsq }
    }

    /// The configuration.
    pub fn config(&self) -> &MaskGitConfig {
        &self.config
    }

    /// The mask id (the codebook size).
    pub fn mask_id(&self) -> u16 {
        self.fsq.codebook_size()
    }

    /// Checks that `model` fits frames of `N` tokens, `TAU` history frames and `W` logits.
    pub fn check_model<M: WorldModel, const N: usize, const TAU: usize, const W: usize>(
        &self,
        model: &M,
    ) -> Result<(), SampleError<M::Error>> {
        let checks = [
            (N, model.tokens()),
            (TAU, model.history_len()),
            (W, model.head().width(&self.fsq)),
        ];
        for (expected, found) in checks {
            if expected != found {
                return Err(SampleError::ShapeMismatch { expected, found });
            }
        }
        // A goal in the oldest slot leaves at least one slot for the observed frames.
        if model.goal_in_history() && TAU < 2 {
            return Err(SampleError::ShapeMismatch {
                expected: 2,
                found: TAU,
            });
        }
        Ok(())
    }

    /// Samples the next frame of the first `b` rollouts of `s` (history, actions, rngs) into
    /// `s.targets`. Returns the number of world-model calls made (`S`).
    pub fn sample<
        M: WorldModel,
        const N: usize,
        const TAU: usize,
        const B: usize,
        const W: usize,
    >(
        &self,
        model: &mut M,
        s: &mut RolloutScratch<N, TAU, B, W>,
        b: usize,
    ) -> Result<u32, SampleError<M::Error>> {
        self.begin(model, s, b)?;
        let steps = self.config.steps.max(1);
        let mut masked_now = N;
        for step in 0..steps {
            let redraw = step == 0 || self.config.history_mask_redraw == HistoryMaskRedraw::PerCall;
            if redraw {
                self.set_masked_context(model, s, b)?;
            }
            model
                .predict_masked(
                    s.targets[..b].as_flattened(),
                    s.logits[..b].as_flattened_mut().as_flattened_mut(),
                )
                .map_err(SampleError::Model)?;
            let r = f32::from(step + 1) / f32::from(steps);
            let temperature = self.config.temperature * (1.0 - r);
            let noise = self.config.gumbel_scale * (1.0 - r);
            let keep_masked = self.config.masked_after(step, N, masked_now);
            // Every rollout samples from its own logits with its own random stream: the model
            // may run chunks of them on its threads.
            let mut rows: heapless::Vec<Row<'_, N, W>, B> = heapless::Vec::new();
            for ((target, logits), rng) in s.targets[..b]
                .iter_mut()
                .zip(&s.logits[..b])
                .zip(&mut s.rngs[..b])
            {
                // b ≤ B was checked above.
                let _ = rows.push(Row {
                    target,
                    logits,
                    rng,
                });
            }
            model.for_each_chunk(&mut rows, &|chunk: &mut [Row<'_, N, W>]| {
                for r in chunk {
                    self.unmask_one(r.target, r.logits, r.rng, temperature, noise, keep_masked);
                }
            });
            masked_now = keep_masked;
        }
        Ok(u32::from(steps))
    }

    /// Writes into `s.logits` the logits of every token of the next frame of the first `b`
    /// rollouts of `s` (history, actions, rngs), every target masked: the first call that
    /// [`MaskGitSampler::sample`] makes (the same history masking and random draws), and
    /// nothing sampled. `s.targets` are left all masked. Returns the world-model calls made (1).
    pub fn marginals<
        M: WorldModel,
        const N: usize,
        const TAU: usize,
        const B: usize,
        const W: usize,
    >(
        &self,
        model: &mut M,
        s: &mut RolloutScratch<N, TAU, B, W>,
        b: usize,
    ) -> Result<u32, SampleError<M::Error>> {
        self.begin(model, s, b)?;
        self.set_masked_context(model, s, b)?;
        model
            .predict(
                s.targets[..b].as_flattened(),
                s.logits[..b].as_flattened_mut().as_flattened_mut(),
            )
            .map_err(SampleError::Model)?;
        Ok(1)
    }

    /// Checks `b` and the model's shapes, and masks every target of the first `b` rollouts.
    fn begin<M: WorldModel, const N: usize, const TAU: usize, const B: usize, const W: usize>(
        &self,
        model: &M,
        s: &mut RolloutScratch<N, TAU, B, W>,
        b: usize,
    ) -> Result<(), SampleError<M::Error>> {
        if b > B {
            return Err(SampleError::ShapeMismatch {
                expected: B,
                found: b,
            });
        }
        self.check_model::<M, N, TAU, W>(model)?;
        let mask = self.mask_id();
        for t in &mut s.targets[..b] {
            *t = [mask; N];
        }
        Ok(())
    }

    /// Draws the history masks of the first `b` rollouts and sets the model's context to the
    /// masked histories and the actions.
    fn set_masked_context<
        M: WorldModel,
        const N: usize,
        const TAU: usize,
        const B: usize,
        const W: usize,
    >(
        &self,
        model: &mut M,
        s: &mut RolloutScratch<N, TAU, B, W>,
        b: usize,
    ) -> Result<(), SampleError<M::Error>> {
        self.mask_history(s, b);
        model
            .set_context(
                s.masked_history[..b].as_flattened().as_flattened(),
                &s.actions[..b],
            )
            .map_err(SampleError::Model)
    }

    /// Copies each rollout's history into `masked_history` with `⌊ρ·N⌋` random tokens per
    /// frame set to the mask id.
    fn mask_history<const N: usize, const TAU: usize, const B: usize, const W: usize>(
        &self,
        s: &mut RolloutScratch<N, TAU, B, W>,
        b: usize,
    ) {
        let k = self.config.history_masked_per_frame(N);
        let mask = self.mask_id();
        for i in 0..b {
            s.masked_history[i] = s.history[i];
            if k == 0 {
                continue;
            }
            for frame in &mut s.masked_history[i] {
                // Partial Fisher–Yates: the first k entries of `pos` are a uniform k-subset.
                let mut pos = [0u8; N];
                for (j, p) in pos.iter_mut().enumerate() {
                    *p = j as u8;
                }
                for j in 0..k {
                    let pick = j + s.rngs[i].below((N - j) as u32) as usize;
                    pos.swap(j, pick);
                    frame[usize::from(pos[j])] = mask;
                }
            }
        }
    }

    /// One MaskGIT step for one rollout: sample every masked token, then re-mask the
    /// `keep_masked` least confident of them.
    fn unmask_one<const N: usize, const W: usize>(
        &self,
        target: &mut [u16; N],
        logits: &[[f32; W]; N],
        rng: &mut Rng,
        temperature: f32,
        noise: f32,
        keep_masked: usize,
    ) {
        let mask = self.mask_id();
        if keep_masked == 0 {
            // Nothing is re-masked, so no confidence is needed: the tokens alone, from the
            // same random draws (the Gumbel noise's one `u32` is still taken from the stream,
            // so every later draw of the rollout stays where it was).
            for n in 0..N {
                if target[n] == mask {
                    target[n] = self.sample_token(&logits[n], rng, temperature, false).0;
                    let _ = rng.next_u32();
                }
            }
            return;
        }
        let mut conf = [f32::INFINITY; N];
        let mut was_masked = [false; N];
        for n in 0..N {
            if target[n] != mask {
                continue;
            }
            was_masked[n] = true;
            let (token, logp) = self.sample_token(&logits[n], rng, temperature, true);
            target[n] = token;
            conf[n] = logp + noise * rng.gumbel();
        }
        // Order the just-sampled positions by (confidence, position): a total order, so every
        // correct sort gives the same result on every target and toolchain.
        let mut order = [0u8; N];
        let mut m = 0;
        for n in 0..N {
            if was_masked[n] {
                order[m] = n as u8;
                m += 1;
            }
        }
        order[..m].sort_unstable_by(|&a, &b| {
            conf[usize::from(a)]
                .total_cmp(&conf[usize::from(b)])
                .then(a.cmp(&b))
        });
        for &n in &order[..keep_masked.min(m)] {
            target[usize::from(n)] = mask;
        }
    }

    /// Samples one token from its logits; returns the token and, when `want_logp`, its
    /// log-probability under the tempered distribution (temperature 1 when sampling greedily;
    /// without `want_logp` a finite placeholder, see [`categorical`]). The random draws are the
    /// same either way.
    fn sample_token<const W: usize>(
        &self,
        logits: &[f32; W],
        rng: &mut Rng,
        temperature: f32,
        want_logp: bool,
    ) -> (u16, f32) {
        let greedy = temperature <= 0.0;
        let t = if greedy { 1.0 } else { temperature };
        if HeadKind::Factorized.width(&self.fsq) == W {
            let mut index: u32 = 0;
            let mut logp = 0.0f32;
            let mut start = 0;
            for (&l, &basis) in self.fsq.levels().iter().zip(self.fsq.basis()) {
                let l = usize::from(l);
                let (digit, lp) = categorical(&logits[start..start + l], rng, t, greedy, want_logp);
                index += digit as u32 * u32::from(basis);
                logp += lp;
                start += l;
            }
            (index as u16, logp)
        } else {
            // Joint head: W is the codebook size (checked by `check_model`).
            let (k, lp) = categorical(&logits[..], rng, t, greedy, want_logp);
            (k as u16, lp)
        }
    }
}

/// One rollout's share of a MaskGIT step: its targets, its logits and its random stream.
struct Row<'a, const N: usize, const W: usize> {
    target: &'a mut [u16; N],
    logits: &'a [[f32; W]; N],
    rng: &'a mut Rng,
}

/// Longest distribution whose exponentials `categorical` keeps between its two passes.
const EXP_CACHE: usize = 16;
/// Exponentials `categorical` computes at once: 8 covers a factorized head's 8- and 5-level
/// dimensions in one block.
const EXP_BLOCK: usize = 8;

/// Samples (or, when `greedy`, takes the argmax of) a categorical distribution given by
/// `logits / t`; returns the index and its log-probability (0 instead unless `want_logp`: a
/// greedy pick then needs no exponential). NaN logits have probability 0; if no logit is
/// finite the result is index 0 with log-probability −∞ (with or without `want_logp`). Draws
/// one uniform unless greedy.
fn categorical(
    logits: &[f32],
    rng: &mut Rng,
    t: f32,
    greedy: bool,
    want_logp: bool,
) -> (usize, f32) {
    let mut max = f32::NEG_INFINITY;
    let mut argmax = 0;
    for (k, &l) in logits.iter().enumerate() {
        if l > max {
            max = l;
            argmax = k;
        }
    }
    if !max.is_finite() {
        if !greedy {
            let _ = rng.uniform();
        }
        return (argmax, f32::NEG_INFINITY);
    }
    if greedy && !want_logp {
        return (argmax, 0.0);
    }
    let inv_t = 1.0 / t;
    // The exponentials of a short distribution (a factorized head's dimension: at most
    // EXP_CACHE levels) are computed in blocks of EXP_BLOCK (`crate::exp`: the compiler
    // vectorises them), and kept for the draw instead of computed twice. Non-finite logits get
    // no weight: they are skipped in both passes.
    let mut blocks = [[EXP_MIN; EXP_BLOCK]; EXP_CACHE / EXP_BLOCK];
    let cached = logits.len() <= EXP_CACHE;
    let mut total = 0.0f32;
    if cached {
        for (c, &l) in blocks.as_flattened_mut().iter_mut().zip(logits) {
            *c = (l - max) * inv_t;
        }
        for block in &mut blocks[..logits.len().div_ceil(EXP_BLOCK)] {
            exp_in_place(block);
        }
        for (&e, &l) in blocks.as_flattened().iter().zip(logits) {
            if l.is_finite() {
                total += e;
            }
        }
    } else {
        for &l in logits {
            if l.is_finite() {
                total += exp((l - max) * inv_t);
            }
        }
    }
    let cache = blocks.as_flattened();
    let pick = if greedy {
        argmax
    } else {
        let u = rng.uniform() * total;
        let mut acc = 0.0f32;
        let mut pick = argmax;
        for (k, &l) in logits.iter().enumerate() {
            if l.is_finite() {
                acc += if cached {
                    cache[k]
                } else {
                    exp((l - max) * inv_t)
                };
                if u < acc {
                    pick = k;
                    break;
                }
            }
        }
        pick
    };
    if !want_logp {
        return (pick, 0.0);
    }
    let logp = (logits[pick] - max) * inv_t - libm::logf(total);
    (pick, logp)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cosine_schedule_for_8_tokens_and_4_steps_unmasks_1_2_2_3() {
        let c = MaskGitConfig::paper(8);
        let mut masked = 8;
        let mut left = [0usize; 4];
        for s in 0..4u8 {
            masked = c.masked_after(s, 8, masked);
            left[s as usize] = masked;
        }
        assert_eq!(left, [7, 5, 3, 0]);
    }

    #[test]
    fn linear_schedule_matches_reference_formula() {
        let c = MaskGitConfig {
            schedule: MaskSchedule::Linear,
            ..MaskGitConfig::paper(8)
        };
        assert_eq!(c.masked_after(0, 8, 8), 6);
        assert_eq!(c.masked_after(1, 8, 6), 4);
        assert_eq!(c.masked_after(2, 8, 4), 2);
        assert_eq!(c.masked_after(3, 8, 2), 0);
    }

    #[test]
    fn every_step_unmasks_at_least_one_token() {
        for steps in 1..=20u8 {
            for schedule in [MaskSchedule::Cosine, MaskSchedule::Linear] {
                let c = MaskGitConfig {
                    steps,
                    schedule,
                    ..MaskGitConfig::paper(8)
                };
                let mut masked = 8;
                for s in 0..steps {
                    let next = c.masked_after(s, 8, masked);
                    assert!(
                        next < masked || masked == 0,
                        "steps {steps} step {s}: {masked} -> {next}"
                    );
                    masked = next;
                }
                assert_eq!(masked, 0);
            }
        }
    }

    #[test]
    fn history_masks_floor_of_ratio_times_n() {
        let c = MaskGitConfig::paper(8);
        assert_eq!(c.history_masked_per_frame(8), 1);
        assert_eq!(c.history_masked_per_frame(16), 3);
        let none = MaskGitConfig {
            history_mask_ratio: 0.0,
            ..c
        };
        assert_eq!(none.history_masked_per_frame(16), 0);
    }

    #[test]
    fn categorical_greedy_takes_argmax_and_survives_nan() {
        let mut r = Rng::new(1);
        assert_eq!(categorical(&[0.0, 3.0, 1.0], &mut r, 1.0, true, true).0, 1);
        assert_eq!(
            categorical(&[f32::NAN, 2.0, f32::NAN], &mut r, 1.0, false, true).0,
            1
        );
        let (k, lp) = categorical(&[f32::NAN, f32::NAN], &mut r, 1.0, false, true);
        assert_eq!((k, lp), (0, f32::NEG_INFINITY));
    }

    #[test]
    fn categorical_sampling_follows_softmax() {
        let mut r = Rng::new(9);
        let logits = [0.0f32, libm::logf(3.0)]; // p = [0.25, 0.75]
        let n = 40_000;
        let ones = (0..n)
            .filter(|_| categorical(&logits, &mut r, 1.0, false, true).0 == 1)
            .count();
        let p = ones as f64 / f64::from(n);
        assert!((p - 0.75).abs() < 0.01, "p = {p}");
        let (_, lp) = categorical(&logits, &mut r, 1.0, true, true);
        assert!((lp - libm::logf(0.75)).abs() < 1e-6);
    }

    #[test]
    fn skipping_the_log_probability_changes_neither_picks_nor_draws() {
        let logits = [0.3f32, -1.0, 2.5, 2.4, f32::NAN, 0.0, -7.0, 1.0];
        for greedy in [true, false] {
            for seed in 0..200 {
                let (mut a, mut b) = (Rng::new(seed), Rng::new(seed));
                let with = categorical(&logits, &mut a, 0.7, greedy, true);
                let without = categorical(&logits, &mut b, 0.7, greedy, false);
                assert_eq!(with.0, without.0, "greedy {greedy}, seed {seed}");
                assert!(with.1.is_finite() && with.1 < 0.0);
                assert_eq!(without.1, 0.0);
                assert_eq!(a.next_u32(), b.next_u32(), "the streams parted");
            }
        }
    }

    #[test]
    fn the_last_step_shortcut_picks_what_the_full_step_picks() {
        let fsq = Fsq::default_levels();
        let sampler = MaskGitSampler::new(MaskGitConfig::paper(8), fsq);
        let width = HeadKind::Factorized.width(&fsq);
        assert_eq!(width, 39);
        let mut lr = Rng::new(5);
        let mut logits = [[0.0f32; 39]; 8];
        for row in logits.iter_mut() {
            for v in row.iter_mut() {
                *v = lr.uniform() * 8.0 - 4.0;
            }
        }
        let mask = sampler.mask_id();
        for (temperature, noise) in [(0.0, 0.0), (0.4, 0.4)] {
            for seed in 0..50 {
                let start = [mask, 7, mask, mask, 100, mask, mask, mask];
                let (mut short, mut full) = (start, start);
                let (mut a, mut b) = (Rng::new(seed), Rng::new(seed));
                // keep_masked 0 takes the shortcut; the full path is the same loop with the
                // confidences computed (what the step did before the shortcut).
                sampler.unmask_one(&mut short, &logits, &mut a, temperature, noise, 0);
                for n in 0..8 {
                    if full[n] == mask {
                        full[n] = sampler
                            .sample_token(&logits[n], &mut b, temperature, true)
                            .0;
                        let _ = b.gumbel();
                    }
                }
                assert_eq!(short, full, "temperature {temperature}, seed {seed}");
                assert!(short.iter().all(|&t| t != mask));
                assert_eq!(a.next_u32(), b.next_u32(), "the streams parted");
            }
        }
    }
}
