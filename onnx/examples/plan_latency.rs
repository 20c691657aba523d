//! Times whole plans with a world model on tract: the NWM CEM configuration (80 candidates ×
//! 3 rollouts × 8 steps × 4 MaskGIT steps) with rollouts batched 240 at a time, from a history
//! and goal made of random valid tokens. Prints the median and p95 of several plans.
//!
//! `cargo run --release -p plan8-onnx --example plan_latency -- WORLD_MODEL.onnx [PLANS] [LANES]`
//!
//! LANES defaults to one per core (at most 4). Each lane gets a plan optimised for its chunk of
//! the 240-row batch; set `PLAN8_ANY_BATCH=1` to time the symbolic-batch plan instead. For the
//! whole picture with real camera frames use `plan8-sim bench-plan`.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

mod common;

use plan8_core::profile::{HostScratch, NwmPlanner};
use std::time::Instant;

use plan8_core::CemConfig;

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let Some(path) = args.get(1) else {
        eprintln!("usage: plan_latency WORLD_MODEL.onnx [PLANS] [LANES]");
        std::process::exit(2);
    };
    let plans: usize = args.get(2).and_then(|s| s.parse().ok()).unwrap_or(5);
    let lanes: usize = args
        .get(3)
        .and_then(|s| s.parse().ok())
        .unwrap_or_else(plan8_onnx::default_lanes);
    let t0 = Instant::now();
    let mut wm = common::load_or_exit(
        path,
        plan8_onnx::LoadOptions {
            lanes,
            batch: std::env::var_os("PLAN8_ANY_BATCH").is_none().then_some(240),
            ..Default::default()
        },
    );
    println!(
        "loaded {path} in {:.0} ms, {} lane(s): {:?}",
        t0.elapsed().as_secs_f64() * 1e3,
        wm.lanes(),
        wm.info()
    );
    let fsq = wm.info().fsq;
    let (history, goal) = common::random_inputs(&fsq);
    let mut planner = NwmPlanner::new(CemConfig::nwm(8), fsq).unwrap();
    let mut scratch = HostScratch::<8>::boxed();
    let mut times = Vec::new();
    for k in 0..plans {
        let t = Instant::now();
        let plan = planner
            .plan(&mut wm, &history, &goal, &mut scratch, k as u64)
            .unwrap();
        times.push(t.elapsed().as_secs_f64() * 1e3);
        println!(
            "plan {k}: {:.1} ms, cost {:.4}, {} calls",
            times[k], plan.cost, plan.model_calls
        );
    }
    times.sort_by(f64::total_cmp);
    let p = |q: f64| times[((times.len() - 1) as f64 * q).round() as usize];
    println!(
        "median {:.1} ms, p95 {:.1} ms over {plans} plans",
        p(0.5),
        p(0.95)
    );
}
