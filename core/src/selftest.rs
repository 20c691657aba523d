//! The cross-target self-test: one fixed plan with the analytic world model and the NWM
//! configuration, whose [`fingerprint`] must be the same on x86_64, aarch64 and a
//! Cortex-M4. The host test, the aarch64 test under qemu-user and the Cortex-M4 firmware under
//! qemu-system-arm all print it.

use crate::action::Action;
use crate::analytic::{AnalyticError, AnalyticWorldModel};
use crate::cem::{CemConfig, CemPlanner, Plan, PlanError};
use crate::frame::{HistoryWindow, TokenFrame};
use crate::fsq::Fsq;
use crate::maskgit::RolloutScratch;
use crate::world_model::HeadKind;

/// Tokens per frame of the self-test.
pub const TOKENS: usize = 8;
/// History frames of the self-test.
pub const HISTORY: usize = 4;
/// Logits per token of the self-test (factorized head, default levels).
pub const WIDTH: usize = 39;
/// Seed of the self-test plan.
pub const SEED: u64 = 0x0123_4567_89ab_cdef;

/// The self-test's start frame: mid-level digits, varied per token.
pub fn start_frame(fsq: &Fsq) -> [u16; TOKENS] {
    let mut f = [0u16; TOKENS];
    for (n, t) in f.iter_mut().enumerate() {
        let digits = [3 + (n % 2) as u8, 4, 3, 2, 2 + (n % 2) as u8, 2];
        *t = fsq.index_from_digits(&digits).unwrap_or(0);
    }
    f
}

/// The action sequence whose greedy rollout defines the self-test's goal.
pub const GOAL_ACTION: Action = Action::new(0.3, 0.1, 0.05);

/// Runs the self-test plan with rollouts in batches of `B`, using the caller's buffers.
pub fn reference_plan<const B: usize>(
    planner: &mut CemPlanner<80, 8>,
    model: &mut AnalyticWorldModel<TOKENS, HISTORY, B>,
    scratch: &mut RolloutScratch<TOKENS, HISTORY, B, WIDTH>,
) -> Result<Plan<8>, PlanError<AnalyticError>> {
    let fsq = Fsq::default_levels();
    let start = start_frame(&fsq);
    let history = HistoryWindow::<TOKENS, HISTORY>::filled_with(start);
    let mut goal = start;
    for _ in 0..8 {
        goal = model.step_greedy(&goal, GOAL_ACTION);
    }
    planner.plan(model, &history, &TokenFrame::new(goal), scratch, SEED)
}

/// A planner with the self-test's configuration (NWM defaults for 8 tokens).
pub fn planner() -> Result<CemPlanner<80, 8>, crate::cem::CemConfigError> {
    CemPlanner::new(CemConfig::nwm(TOKENS), Fsq::default_levels())
}

/// The self-test's world model.
pub fn model<const B: usize>() -> AnalyticWorldModel<TOKENS, HISTORY, B> {
    AnalyticWorldModel::new(Fsq::default_levels(), HeadKind::Factorized, 4.0)
}

/// The fingerprint of the self-test plan on every target (pinned by the host test).
pub const EXPECTED_FINGERPRINT: u64 = 0x0ae8_de36_d757_f1a7;

/// A 64-bit FNV-1a hash of the plan's actions, cost and elite statistics (their f32 bits):
/// equal on two targets exactly when the plans are bit-identical.
pub fn fingerprint<const H: usize>(plan: &Plan<H>) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    let mut eat = |x: f32| {
        for b in x.to_bits().to_le_bytes() {
            h ^= u64::from(b);
            h = h.wrapping_mul(0x0000_0100_0000_01b3);
        }
    };
    for a in plan.actions() {
        a.to_array().into_iter().for_each(&mut eat);
    }
    eat(plan.cost);
    for k in 0..plan.elites.params {
        plan.elites.mean[k]
            .to_array()
            .into_iter()
            .for_each(&mut eat);
        plan.elites.std[k].to_array().into_iter().for_each(&mut eat);
    }
    eat(plan.elites.cost_mean);
    eat(plan.elites.cost_max);
    h
}
