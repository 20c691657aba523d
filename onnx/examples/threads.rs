//! Lanes against tract-linalg's `multithread-mm`: which way of using the cores plans faster.
//! Times whole NWM plans (80 × 3 × 8 × 4 MaskGIT steps, rollouts batched 240) in four modes,
//! alternating round by round in one process so that the machine's drift hits every mode:
//!
//! - `1 lane`: one tract state, single-threaded matrix products (the baseline);
//! - `N lanes`: the batch split over N tract states on N threads (the shipped path);
//! - `1 lane + mm N`: one state, matrix products on an N-thread rayon pool;
//! - `N lanes + mm N`: both at once.
//!
//! `cargo run --release -p plan8-onnx --features multithread-mm --example threads -- WORLD_MODEL.onnx [ROUNDS] [PLANS_PER_ROUND] [N]`
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

mod common;

use plan8_core::profile::{HostScratch, NwmPlanner};
use std::time::Instant;

use plan8_core::CemConfig;
use plan8_onnx::LoadOptions;
use tract_linalg::multithread::{Executor, set_default_executor};

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let Some(path) = args.get(1) else {
        eprintln!("usage: threads WORLD_MODEL.onnx [ROUNDS] [PLANS_PER_ROUND] [N]");
        std::process::exit(2);
    };
    let arg = |i: usize, d: usize| args.get(i).and_then(|s| s.parse().ok()).unwrap_or(d);
    let (rounds, per_round, n) = (arg(2, 4), arg(3, 3), arg(4, plan8_onnx::default_lanes()));
    let load = |lanes| {
        common::load_or_exit(
            path,
            LoadOptions {
                lanes,
                batch: Some(240),
                ..Default::default()
            },
        )
    };
    let mut one = load(1);
    let mut many = load(n);
    let fsq = one.info().fsq;
    let (history, goal) = common::random_inputs(&fsq);
    let mut planner = NwmPlanner::new(CemConfig::nwm(8), fsq).unwrap();
    let mut scratch = HostScratch::<8>::boxed();
    let pool = Executor::multithread(n);
    let names = [
        "1 lane".to_string(),
        format!("{n} lanes"),
        format!("1 lane + mm {n}"),
        format!("{n} lanes + mm {n}"),
    ];
    let mut times: Vec<Vec<f64>> = vec![Vec::new(); names.len()];
    let mut seed = 0u64;
    for round in 0..=rounds {
        for (mode, t) in times.iter_mut().enumerate() {
            set_default_executor(if mode >= 2 {
                pool.clone()
            } else {
                Executor::SingleThread
            });
            let wm = if mode % 2 == 0 { &mut one } else { &mut many };
            for _ in 0..per_round {
                seed += 1;
                let t0 = Instant::now();
                planner
                    .plan(wm, &history, &goal, &mut scratch, seed)
                    .unwrap();
                // Round 0 warms every mode up and is not counted.
                if round > 0 {
                    t.push(t0.elapsed().as_secs_f64() * 1e3);
                }
            }
        }
        if round > 0 {
            eprintln!("round {round}/{rounds} done");
        }
    }
    set_default_executor(Executor::SingleThread);
    let median = |v: &mut Vec<f64>| {
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    };
    let medians: Vec<f64> = times.iter_mut().map(median).collect();
    println!(
        "{:<18} {:>14} {:>16}",
        "mode",
        "plan median",
        format!("vs {n} lanes")
    );
    for (name, m) in names.iter().zip(&medians) {
        println!("{name:<18} {:>11.1} ms {:>15.2}x", m, m / medians[1]);
    }
    println!(
        "{} plans per mode over {rounds} rounds, alternating; ratio > 1 is slower than {n} lanes",
        rounds * per_round
    );
}
