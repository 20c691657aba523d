//! One world-model call in tract and in the native runtime, side by side: the same inputs
//! (a batch of rollout rows, one context and MaskGIT-like predicts on it), rounds
//! alternating between the two, medians printed, and the largest logit difference. Then the
//! native runtime's `predict` against its `predict_masked` on one MaskGIT frame's targets
//! (8, 7, 5 and 3 of 8 tokens masked in every row, as the 4-step cosine schedule has them),
//! alternating in the same way.
//!
//! `cargo run --release -p plan8-onnx --example native_vs_tract -- WORLD_MODEL.onnx [BATCH] [ROUNDS] [LANES]`
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use std::path::Path;
use std::time::Instant;

use plan8_core::{Action, WorldModel};
use plan8_onnx::{LoadOptions, NativeWorldModel, OnnxWorldModel, Runtime};

fn median(v: &mut [f64]) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// One context and 4 predicts on `frames` (a MaskGIT frame), with `predict_masked` when
/// `masked`; returns ms per predict-with-context.
fn schedule<M: WorldModel>(
    m: &mut M,
    history: &[u16],
    actions: &[Action],
    frames: &[Vec<u16>],
    logits: &mut [f32],
    masked: bool,
) -> f64 {
    let t = Instant::now();
    m.set_context(history, actions).map_err(|_| ()).unwrap();
    for targets in frames {
        if masked {
            m.predict_masked(targets, logits).map_err(|_| ()).unwrap();
        } else {
            m.predict(targets, logits).map_err(|_| ()).unwrap();
        }
    }
    t.elapsed().as_secs_f64() * 1e3 / frames.len() as f64
}

/// One context and 4 predicts (a MaskGIT frame of 8 tokens); returns ms per predict-with-context.
fn frame<M: WorldModel>(
    m: &mut M,
    history: &[u16],
    actions: &[Action],
    targets: &[u16],
    logits: &mut [f32],
) -> f64 {
    let t = Instant::now();
    m.set_context(history, actions).map_err(|_| ()).unwrap();
    for _ in 0..4 {
        m.predict(targets, logits).map_err(|_| ()).unwrap();
    }
    t.elapsed().as_secs_f64() * 1e3 / 4.0
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let Some(path) = args.get(1) else {
        eprintln!("usage: native_vs_tract WORLD_MODEL.onnx [BATCH] [ROUNDS] [LANES]");
        std::process::exit(2);
    };
    let batch: usize = args.get(2).and_then(|s| s.parse().ok()).unwrap_or(240);
    let rounds: usize = args.get(3).and_then(|s| s.parse().ok()).unwrap_or(5);
    let lanes: usize = args.get(4).and_then(|s| s.parse().ok()).unwrap_or(2);
    let options = LoadOptions {
        lanes,
        batch: Some(batch),
        ..Default::default()
    };
    let t = Instant::now();
    let on_tract = LoadOptions {
        runtime: Runtime::Tract,
        ..options
    };
    let mut tract = OnnxWorldModel::load_with(Path::new(path), on_tract).unwrap();
    println!("tract loaded in {:.0} ms", t.elapsed().as_secs_f64() * 1e3);
    let t = Instant::now();
    let mut native = NativeWorldModel::load_with(Path::new(path), options).unwrap();
    println!(
        "native loaded (with its parity check) in {:.0} ms",
        t.elapsed().as_secs_f64() * 1e3
    );
    let (n, tau) = (tract.tokens(), tract.history_len());
    let width = tract
        .info()
        .fsq
        .levels()
        .iter()
        .map(|&l| usize::from(l))
        .sum::<usize>();
    let mut s = 12345u64;
    let mut rnd = |m: u64| {
        s = s
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (s >> 33) % m
    };
    let history: Vec<u16> = (0..batch * tau * n).map(|_| rnd(64_000) as u16).collect();
    let targets: Vec<u16> = (0..batch * n)
        .map(|_| {
            if rnd(2) == 0 {
                64_000
            } else {
                rnd(64_000) as u16
            }
        })
        .collect();
    let actions: Vec<Action> = (0..batch)
        .map(|_| {
            Action::new(
                rnd(100) as f32 / 50.0 - 1.0,
                rnd(100) as f32 / 100.0 - 0.5,
                rnd(100) as f32 / 100.0 - 0.5,
            )
        })
        .collect();
    let mut a = vec![0.0; batch * n * width];
    let mut b = vec![0.0; batch * n * width];
    frame(&mut tract, &history, &actions, &targets, &mut a);
    frame(&mut native, &history, &actions, &targets, &mut b);
    let diff = a
        .iter()
        .zip(&b)
        .fold(0.0f32, |m, (x, y)| m.max((x - y).abs()));
    let scale = a.iter().fold(0.0f32, |m, x| m.max(x.abs()));
    println!("largest logit difference {diff:.3e} (largest logit {scale:.2})");
    let (mut ta, mut tb) = (Vec::new(), Vec::new());
    for _ in 0..rounds {
        // NATIVE_ONLY=1 leaves tract out of the rounds (for a profiler).
        for _ in 0..if std::env::var_os("NATIVE_ONLY").is_some() {
            0
        } else {
            3
        } {
            ta.push(frame(&mut tract, &history, &actions, &targets, &mut a));
        }
        for _ in 0..3 {
            tb.push(frame(&mut native, &history, &actions, &targets, &mut b));
        }
    }
    if ta.is_empty() {
        ta.push(f64::NAN);
    }
    let (ma, mb) = (median(&mut ta), median(&mut tb));
    println!(
        "{batch} rows, {lanes} lanes, per call (context amortised over 4 calls): tract {ma:.2} ms, native {mb:.2} ms ({:.2}x faster)",
        ma / mb
    );
    if n != 8 {
        return;
    }
    // The 4-step schedule's masked tokens per row: 8, 7, 5, 3 (a row's first k positions).
    let frames: Vec<Vec<u16>> = [8, 7, 5, 3]
        .iter()
        .map(|&k| {
            (0..batch * n)
                .map(|i| {
                    if i % n < k {
                        64_000
                    } else {
                        rnd(64_000) as u16
                    }
                })
                .collect()
        })
        .collect();
    let (mut tf, mut tm) = (Vec::new(), Vec::new());
    for _ in 0..rounds {
        for _ in 0..3 {
            tf.push(schedule(
                &mut native,
                &history,
                &actions,
                &frames,
                &mut b,
                false,
            ));
            tm.push(schedule(
                &mut native,
                &history,
                &actions,
                &frames,
                &mut b,
                true,
            ));
        }
    }
    let (mf, mm) = (median(&mut tf), median(&mut tm));
    println!(
        "native, one MaskGIT frame (8, 7, 5, 3 masked per row), per call: predict {mf:.2} ms, predict_masked {mm:.2} ms ({:.2}x faster)",
        mf / mm
    );
}
