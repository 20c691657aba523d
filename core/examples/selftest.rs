//! Runs the cross-target self-test plan on the host and prints it: the NWM CEM configuration
//! (80 candidates × 3 rollouts × 8 steps, 4 MaskGIT steps) with the analytic world model.
//!
//! `cargo run --release -p plan8-core --example selftest`
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use plan8_core::maskgit::RolloutScratch;
use plan8_core::selftest;

fn main() {
    let mut planner = selftest::planner().expect("self-test configuration is valid");
    let mut model = selftest::model::<240>();
    let mut scratch = RolloutScratch::boxed();
    let t0 = std::time::Instant::now();
    let plan = match selftest::reference_plan(&mut planner, &mut model, &mut scratch) {
        Ok(p) => p,
        Err(e) => {
            eprintln!("self-test plan failed: {e:?}");
            std::process::exit(1);
        }
    };
    let dt = t0.elapsed();
    println!("self-test plan (analytic world model, NWM CEM configuration):");
    for (t, a) in plan.actions().iter().enumerate() {
        println!(
            "  step {t}: dx {:+.3} m  dy {:+.3} m  dyaw {:+.3} rad",
            a.dx_m, a.dy_m, a.dyaw_rad
        );
    }
    println!(
        "  latent L1 cost {:.4}, elites {:.4}..{:.4}",
        plan.cost, plan.elites.cost_min, plan.elites.cost_max
    );
    println!(
        "  {} batched world-model calls, {:.1} ms on this machine",
        plan.model_calls,
        dt.as_secs_f64() * 1e3
    );
    println!(
        "plan8-selftest fingerprint {:016x} cost {:08x}",
        selftest::fingerprint(&plan),
        plan.cost.to_bits()
    );
}
