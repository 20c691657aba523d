//! The MaskGIT sampler against a spy world model that records what it is shown.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use plan8_core::maskgit::{
    HistoryMaskRedraw, MaskGitConfig, MaskGitSampler, MaskSchedule, RolloutScratch,
};
use plan8_core::{Action, Fsq, HeadKind, Rng, WorldModel};

mod support;

use support::FixedLogits;

const MASK: u16 = 64_000;

/// Records masked counts and always prefers digit `k` = token position % level.
#[derive(Default)]
struct Spy {
    contexts: usize,
    predicts: usize,
    masked_targets_seen: Vec<usize>,
    masked_history_per_frame: Vec<usize>,
}

impl WorldModel for Spy {
    type Error = ();
    fn tokens(&self) -> usize {
        8
    }
    fn history_len(&self) -> usize {
        4
    }
    fn head(&self) -> HeadKind {
        HeadKind::Factorized
    }
    fn set_context(&mut self, history: &[u16], actions: &[Action]) -> Result<(), ()> {
        assert_eq!(history.len(), actions.len() * 4 * 8);
        self.contexts += 1;
        for frame in history.chunks(8) {
            self.masked_history_per_frame
                .push(frame.iter().filter(|&&t| t == MASK).count());
        }
        Ok(())
    }
    fn predict(&mut self, targets: &[u16], logits: &mut [f32]) -> Result<(), ()> {
        self.predicts += 1;
        self.masked_targets_seen
            .push(targets.iter().filter(|&&t| t == MASK).count());
        let levels = [8usize, 8, 8, 5, 5, 5];
        for (tok, l) in logits.chunks_mut(39).enumerate() {
            let mut o = 0;
            for &lv in &levels {
                for k in 0..lv {
                    l[o + k] = if k == (tok % 8) % lv { 10.0 } else { 0.0 };
                }
                o += lv;
            }
        }
        Ok(())
    }
}

fn scratch(b: usize) -> Box<RolloutScratch<8, 4, 4, 39>> {
    let mut s = RolloutScratch::<8, 4, 4, 39>::boxed();
    for i in 0..b {
        s.history[i] = [[7; 8]; 4];
        s.rngs[i] = Rng::new(i as u64);
    }
    s
}

#[test]
fn cosine_schedule_shows_the_model_8_7_5_3_masked_tokens_and_ends_fully_unmasked() {
    let sampler = MaskGitSampler::new(MaskGitConfig::paper(8), Fsq::default_levels());
    let mut spy = Spy::default();
    let mut s = scratch(1);
    let calls = sampler.sample(&mut spy, &mut s, 1).unwrap();
    assert_eq!(calls, 4);
    assert_eq!(spy.masked_targets_seen, vec![8, 7, 5, 3]);
    assert!(s.targets[0].iter().all(|&t| t < MASK));
}

#[test]
fn linear_schedule_shows_the_model_8_6_4_2_masked_tokens() {
    let cfg = MaskGitConfig {
        schedule: MaskSchedule::Linear,
        ..MaskGitConfig::paper(8)
    };
    let sampler = MaskGitSampler::new(cfg, Fsq::default_levels());
    let mut spy = Spy::default();
    let mut s = scratch(2);
    sampler.sample(&mut spy, &mut s, 2).unwrap();
    assert_eq!(spy.masked_targets_seen, vec![16, 12, 8, 4]);
}

#[test]
fn history_masking_hides_floor_of_20_percent_per_frame_and_is_redrawn_per_call() {
    let sampler = MaskGitSampler::new(MaskGitConfig::paper(8), Fsq::default_levels());
    let mut spy = Spy::default();
    let mut s = scratch(3);
    sampler.sample(&mut spy, &mut s, 3).unwrap();
    assert_eq!(
        spy.contexts, 4,
        "per-call redraw sets the context before every predict"
    );
    assert!(spy.masked_history_per_frame.iter().all(|&m| m == 1));
    assert_eq!(
        s.history[0], [[7; 8]; 4],
        "the caller's history is never modified"
    );

    let per_step = MaskGitConfig {
        history_mask_redraw: HistoryMaskRedraw::PerStep,
        ..MaskGitConfig::paper(8)
    };
    let sampler = MaskGitSampler::new(per_step, Fsq::default_levels());
    let mut spy = Spy::default();
    sampler.sample(&mut spy, &mut s, 3).unwrap();
    assert_eq!((spy.contexts, spy.predicts), (1, 4));
}

#[test]
fn confident_model_is_followed_and_rollout_streams_are_independent_of_batch_position() {
    let sampler = MaskGitSampler::new(MaskGitConfig::paper(8), Fsq::default_levels());
    let fsq = Fsq::default_levels();
    let mut s = scratch(4);
    sampler.sample(&mut Spy::default(), &mut s, 4).unwrap();
    for (n, &t) in s.targets[0].iter().enumerate() {
        let d = fsq.digits(t).unwrap();
        // logit 10 vs 0: the preferred digit has probability > 0.999 per dimension.
        assert_eq!(d[0] as usize, n % 8, "token {n}");
    }
    // Rollout 2 alone (same stream seed) samples what it sampled inside the batch of 4.
    let mut alone = scratch(0);
    alone.history[0] = s.history[2];
    alone.rngs[0] = Rng::new(2);
    sampler.sample(&mut Spy::default(), &mut alone, 1).unwrap();
    assert_eq!(alone.targets[0], s.targets[2]);
}

#[test]
fn model_errors_and_oversized_batches_are_reported() {
    struct Failing;
    impl WorldModel for Failing {
        type Error = &'static str;
        fn tokens(&self) -> usize {
            8
        }
        fn history_len(&self) -> usize {
            4
        }
        fn head(&self) -> HeadKind {
            HeadKind::Factorized
        }
        fn set_context(&mut self, _: &[u16], _: &[Action]) -> Result<(), &'static str> {
            Ok(())
        }
        fn predict(&mut self, _: &[u16], _: &mut [f32]) -> Result<(), &'static str> {
            Err("engine failed")
        }
    }
    let sampler = MaskGitSampler::new(MaskGitConfig::paper(8), Fsq::default_levels());
    let mut s = scratch(1);
    assert_eq!(
        sampler.sample(&mut Failing, &mut s, 1),
        Err(plan8_core::maskgit::SampleError::Model("engine failed"))
    );
    assert!(matches!(
        sampler.sample(&mut Failing, &mut s, 5),
        Err(plan8_core::maskgit::SampleError::ShapeMismatch {
            expected: 4,
            found: 5
        })
    ));
}

fn logit() -> impl proptest::strategy::Strategy<Value = f32> {
    use proptest::prelude::*;
    prop_oneof![
        8 => -50.0f32..50.0,
        1 => Just(f32::NAN),
        1 => Just(f32::INFINITY),
        1 => Just(f32::NEG_INFINITY),
        1 => Just(f32::MAX),
    ]
}

proptest::proptest! {
    #[test]
    fn any_logits_and_schedule_give_valid_tokens_and_s_calls(
        logits in proptest::collection::vec(logit(), 1..200),
        steps in 1u8..12,
        linear in proptest::bool::ANY,
        temperature in 0.0f32..3.0,
        seed in proptest::num::u64::ANY,
    ) {
        let schedule = if linear { MaskSchedule::Linear } else { MaskSchedule::Cosine };
        let cfg = MaskGitConfig { steps, schedule, temperature, ..MaskGitConfig::paper(8) };
        let sampler = MaskGitSampler::new(cfg, Fsq::default_levels());
        let mut s = scratch(4);
        for i in 0..4 {
            s.rngs[i] = Rng::new(seed ^ i as u64);
        }
        let calls = sampler.sample(&mut FixedLogits(logits), &mut s, 4).unwrap();
        proptest::prop_assert_eq!(calls, u32::from(steps));
        for t in &s.targets {
            proptest::prop_assert!(t.iter().all(|&x| x < MASK), "{:?}", t);
        }
    }
}
