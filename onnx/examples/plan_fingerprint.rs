//! One NWM plan on a world model with fixed inputs and seed, printed with a fingerprint of its
//! actions, so that two targets (x86_64 and aarch64 under qemu-user, in scripts/test.sh) can be
//! compared: the same fingerprint means the same plan, bit for bit.
//!
//! `cargo run --release -p plan8-onnx --example plan_fingerprint -- WORLD_MODEL.onnx [SEED] [CANDIDATES] [RUNTIME]`
//!
//! RUNTIME is `auto` (default), `tract` or `native`. Targets are compared on tract: its
//! kernels gave the same bits on x86_64 and aarch64. The native runtime's logits round
//! differently per instruction set (fused multiply-adds with AVX2 and on aarch64, not in
//! x86_64's baseline copy); it was not run on aarch64.
//!
//! The history and goal are random valid tokens from a fixed PRNG seed (as in
//! `plan_latency`); one lane, so that nothing but the target can change the result. The NWM
//! configuration has 80 candidates; fewer (e.g. 8, so 24 rollouts per world-model call) keep
//! a run under qemu-user short: one full plan takes about 7 minutes there.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

mod common;

use plan8_core::profile::{HostScratch, NwmPlanner};
use std::time::Instant;

use plan8_core::CemConfig;
use plan8_onnx::{LoadOptions, Runtime};

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let Some(path) = args.get(1) else {
        eprintln!(
            "usage: plan_fingerprint WORLD_MODEL.onnx [SEED] [CANDIDATES] [auto|tract|native]"
        );
        std::process::exit(2);
    };
    let seed: u64 = args.get(2).and_then(|s| s.parse().ok()).unwrap_or(7);
    let candidates: usize = args.get(3).and_then(|s| s.parse().ok()).unwrap_or(80);
    let runtime: Runtime = args
        .get(4)
        .map_or(Ok(Runtime::Auto), |s| s.parse())
        .unwrap_or_else(|e| {
            eprintln!("{e}");
            std::process::exit(2);
        });
    let cem = CemConfig {
        population: candidates,
        elites: candidates.clamp(1, 5),
        ..CemConfig::nwm(8)
    };
    let options = LoadOptions {
        lanes: 1,
        batch: Some(candidates * cem.rollouts),
        runtime,
        ..Default::default()
    };
    let mut wm = common::load_or_exit(path, options);
    let fsq = wm.info().fsq;
    let (history, goal) = common::random_inputs(&fsq);
    let mut planner = NwmPlanner::new(cem, fsq).unwrap_or_else(|e| {
        eprintln!("{candidates} candidates: {e:?}");
        std::process::exit(2);
    });
    let mut scratch = HostScratch::<8>::boxed();
    let t = Instant::now();
    let plan = planner
        .plan(&mut wm, &history, &goal, &mut scratch, seed)
        .unwrap();
    let ms = t.elapsed().as_secs_f64() * 1e3;
    // FNV-1a over the bits of every action component.
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for a in plan.actions() {
        for v in a.to_array() {
            for b in v.to_bits().to_le_bytes() {
                h = (h ^ u64::from(b)).wrapping_mul(0x0100_0000_01b3);
            }
        }
    }
    let first = plan.actions()[0];
    println!(
        "plan8-plan fingerprint {h:016x} cost {:08x} ({:.6}); first action ({:.4}, {:.4}, {:.4}); {candidates} candidates, {} calls in {ms:.0} ms on {}",
        plan.cost.to_bits(),
        plan.cost,
        first.dx_m,
        first.dy_m,
        first.dyaw_rad,
        plan.model_calls,
        wm.runtime().name()
    );
}
