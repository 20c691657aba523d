//! Core benchmarks: FSQ decode + latent L1 cost throughput, wire frame encode/decode, and the
//! CEM planner's own overhead per plan (NWM configuration: MaskGIT sampling, CEM and cost) with a
//! world model that does no work, on logits that are all 0 (as before session 17) and on logits
//! spread as a trained model's are.
//!
//! Run: `cargo bench -p plan8-core --bench core` (add `-- --quick` for a short run).
#![allow(missing_docs, clippy::unwrap_used, clippy::expect_used, clippy::panic)]

#[path = "../tests/support/mod.rs"]
mod support;

use plan8_core::profile::{HostScratch, NwmPlanner};
use std::hint::black_box;
use support::FixedLogits;

use criterion::{BatchSize, Criterion, Throughput, criterion_group, criterion_main};
use plan8_core::wire::{self, FrameDecoder, MAX_FRAME_LEN, Message, Observation, Tokens};
use plan8_core::{CemConfig, Fsq, GoalCodes, HistoryWindow, LatentCost, Rng, TokenFrame};

fn fsq_and_cost(c: &mut Criterion) {
    let fsq = Fsq::default_levels();
    let mut rng = Rng::new(1);
    let frames: Vec<[u16; 8]> = (0..1024)
        .map(|_| core::array::from_fn(|_| rng.below(64_000) as u16))
        .collect();
    let goal = GoalCodes::new(&fsq, LatentCost::L1, &frames[0]).unwrap();
    let mut out = vec![0.0f32; frames.len()];
    let mut g = c.benchmark_group("latent_cost");
    g.throughput(Throughput::Elements(frames.len() as u64));
    g.bench_function("l1_8_token_frames_x1024", |b| {
        b.iter(|| goal.frame_costs(black_box(&frames), &mut out).unwrap())
    });
    let latents: Vec<f32> = (0..1024 * 6).map(|_| rng.gaussian()).collect();
    let mut idx = vec![0u16; 1024];
    g.bench_function("fsq_quantize_tokens_x1024", |b| {
        b.iter(|| fsq.quantize_batch(black_box(&latents), &mut idx).unwrap())
    });
    g.finish();
}

fn wire_frames(c: &mut Criterion) {
    let msg = Message::Observation(Observation {
        seq: 4242,
        timestamp_ms: 1_234_567,
        tokens: Tokens::T8(TokenFrame::new([63_999, 1, 2, 3, 40_000, 5, 6, 7])),
    });
    let mut buf = [0u8; MAX_FRAME_LEN];
    let frame = wire::encode(&msg, &mut buf).unwrap().to_vec();
    let mut g = c.benchmark_group("wire");
    g.throughput(Throughput::Elements(1));
    g.bench_function("encode_observation8", |b| {
        let mut out = [0u8; MAX_FRAME_LEN];
        b.iter(|| wire::encode(black_box(&msg), &mut out).unwrap().len())
    });
    g.bench_function("decode_observation8_streaming", |b| {
        let mut dec = FrameDecoder::<MAX_FRAME_LEN>::new();
        b.iter(|| dec.feed_slice(black_box(&frame)).1.unwrap().unwrap())
    });
    g.finish();
}

fn cem_overhead(c: &mut Criterion) {
    let fsq = Fsq::default_levels();
    let mut planner = NwmPlanner::new(CemConfig::nwm(8), fsq).unwrap();
    let mut scratch = HostScratch::<8>::boxed();
    let history = HistoryWindow::filled_with([1000; 8]);
    let goal = TokenFrame::new([2000; 8]);
    // Logits spread over [-5, 5) in a pattern of 997 values (a prime, so that rows and FSQ
    // dimensions see different ones), as a trained model's are; with all logits 0 every
    // softmax weight is e^0, the exponential's fastest case in libm, not a plan's.
    let spread: Vec<f32> = (0..997u32)
        .map(|i| (i * 7919 % 1000) as f32 / 100.0 - 5.0)
        .collect();
    let mut g = c.benchmark_group("cem");
    g.sample_size(20);
    for (name, logits) in [
        ("plan_overhead_nwm_8tok_excluding_world_model", Vec::new()),
        (
            "plan_overhead_nwm_8tok_spread_logits_excluding_world_model",
            spread,
        ),
    ] {
        let mut model = FixedLogits(logits);
        g.bench_function(name, |b| {
            let mut seed = 0;
            b.iter_batched(
                || {
                    seed += 1;
                    seed
                },
                |s| {
                    planner
                        .plan(&mut model, &history, &goal, &mut scratch, s)
                        .unwrap()
                },
                BatchSize::SmallInput,
            )
        });
    }
    g.finish();
}

criterion_group!(benches, fsq_and_cost, wire_frames, cem_overhead);
criterion_main!(benches);
