//! The planner-node capacity profiles of the tests, named once instead of spelled as
//! `PlannerNode<M, S, C, 8, 4, 48, 39, 16, 8>` in every file. All are 8-token frames of the
//! default FSQ levels (39 factorized logits per token), 4 history frames and 8 plan steps.

use plan8_core::maskgit::RolloutScratch;
use plan8_firmware_host::PlannerNode;

/// Rollouts per world-model call in the [`TestNode`] profile.
pub const TEST_BATCH: usize = 48;
/// Candidates the [`TestNode`] profile holds.
pub const TEST_POPULATION: usize = 16;
/// Rollouts per world-model call in the [`TinyNode`] profile.
pub const TINY_BATCH: usize = 12;
/// Candidates the [`TinyNode`] profile holds.
pub const TINY_POPULATION: usize = 4;

/// The rollout scratch of the [`TestNode`] profile.
pub type TestScratch = Box<RolloutScratch<8, 4, TEST_BATCH, 39>>;
/// The rollout scratch of the [`TinyNode`] profile.
pub type TinyScratch = Box<RolloutScratch<8, 4, TINY_BATCH, 39>>;

/// Node tests and soak: 16 candidates, batches of 48 rollouts.
pub type TestNode<M, C> = PlannerNode<M, TestScratch, C, 8, 4, TEST_BATCH, 39, TEST_POPULATION, 8>;

/// Fuzzing and logging: 4 candidates, batches of 12 rollouts, so that a plan costs little.
pub type TinyNode<M, C> = PlannerNode<M, TinyScratch, C, 8, 4, TINY_BATCH, 39, TINY_POPULATION, 8>;
