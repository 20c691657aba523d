//! Capacity profiles: the fixed sizes planners are built with, named once.
//!
//! A planner's memory is fixed at compile time by const generics: `N` tokens per frame, `TAU`
//! history frames, `B` rollouts per world-model call, `W` logits per token, `POP` candidates and
//! `H` plan steps ([`CemPlanner`], [`RolloutScratch`]). Stable Rust cannot derive one const
//! parameter from another type's constant, so the profiles are the constants and aliases below,
//! and callers name a profile instead of spelling `8, 4, 240, 39, 80, 8`.
//!
//! | profile | tokens | history | batch | width | candidates | steps |
//! |---|---|---|---|---|---|---|
//! | [`NwmPlanner`] + [`HostScratch`] | 8 or 16 | 4 | 240 | 39 | 80 | 8 |
//! | [`WidePlanner`] + [`HostScratch`] | 8 or 16 | 4 | 240 | 39 | 320 | 8 |
//! | `plan8-planner`, joint head | 8 / 16 | 4 | [`JOINT_BATCH_8`] / [`JOINT_BATCH_16`] | 64,000 | 80 | 8 |
//!
//! The Cortex-M4 self-test and the tests keep their own, smaller batches.

use crate::cem::CemPlanner;
use crate::maskgit::RolloutScratch;

/// History frames of every profile (the paper's τ = 4).
pub const HISTORY: usize = 4;
/// Logits per token of the factorized head with the default FSQ levels (8 + 8 + 8 + 5 + 5 + 5).
pub const FACTORIZED_WIDTH: usize = 39;
/// Rollouts per world-model call on a host: the NWM configuration's 80 candidates × 3
/// rollouts, one call per MaskGIT step.
pub const HOST_BATCH: usize = 240;
/// Logits per token of the joint head with the default FSQ levels (8 · 8 · 8 · 5 · 5 · 5).
pub const JOINT_WIDTH: usize = 64_000;
/// Rollouts per world-model call of an 8-token joint-head planner: small, since every rollout
/// holds 8 × 64,000 logits.
pub const JOINT_BATCH_8: usize = 8;
/// Rollouts per world-model call of a 16-token joint-head planner.
pub const JOINT_BATCH_16: usize = 4;
/// Steps a plan has room for: the NWM protocol's horizon.
pub const HORIZON: usize = 8;
/// Candidates of the NWM protocol.
pub const NWM_POPULATION: usize = 80;
/// Candidates a search experiment may ask for (`--population` up to this).
pub const WIDE_POPULATION: usize = 320;

/// A planner with room for the NWM configuration (80 candidates of 8 steps).
pub type NwmPlanner = CemPlanner<NWM_POPULATION, HORIZON>;
/// A planner with room for wider searches (up to 320 candidates of 8 steps).
pub type WidePlanner = CemPlanner<WIDE_POPULATION, HORIZON>;
/// The rollout buffers of a host planner for `N`-token frames with a factorized head.
pub type HostScratch<const N: usize> = RolloutScratch<N, HISTORY, HOST_BATCH, FACTORIZED_WIDTH>;
