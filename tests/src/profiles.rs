//! The planner-node capacity profiles of the tests, named once instead of spelled as
//! `PlannerNode<M, S, C, 8, 4, 48, 39, 16, 8>` in every file. All are 8-token frames of the
//! default FSQ levels (39 factorized logits per token), 4 history frames and 8 plan steps.

use std::cell::Cell;
use std::rc::Rc;

use plan8_core::analytic::AnalyticWorldModel;
use plan8_core::maskgit::RolloutScratch;
use plan8_core::{CemConfig, Fsq, HeadKind, WorldModel};
use plan8_firmware_host::{NodeConfig, PlannerNode};

use crate::ManualClock;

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

/// The analytic world model of the default FSQ levels (factorized head, 4 history frames) with
/// room for `B` rollouts per call: what the node tests plan with when no model is under test.
pub fn analytic<const B: usize>(fsq: Fsq) -> AnalyticWorldModel<8, 4, B> {
    AnalyticWorldModel::new(fsq, HeadKind::Factorized, 4.0)
}

/// A node of 8-token frames with room for `B` rollouts per call and `POP` candidates, planning
/// with `model` on a [`ManualClock`] that reads `time`: the profiles below are this with their
/// sizes.
pub fn manual_node<M: WorldModel, const B: usize, const POP: usize>(
    cfg: NodeConfig,
    cem: CemConfig,
    model: M,
    time: &Rc<Cell<u64>>,
) -> PlannerNode<M, Box<RolloutScratch<8, 4, B, 39>>, ManualClock, 8, 4, B, 39, POP, 8> {
    PlannerNode::new(
        cfg,
        cem,
        model,
        RolloutScratch::boxed(),
        ManualClock(time.clone()),
    )
    .unwrap()
}

/// A [`TestNode`] planning with `model` on a [`ManualClock`] that reads `time`.
pub fn test_node_with<M: WorldModel>(
    cfg: NodeConfig,
    cem: CemConfig,
    model: M,
    time: &Rc<Cell<u64>>,
) -> TestNode<M, ManualClock> {
    manual_node(cfg, cem, model, time)
}

/// A [`TestNode`] planning with [`analytic`] on a [`ManualClock`] that reads `time`.
pub fn test_node(
    cfg: NodeConfig,
    cem: CemConfig,
    time: &Rc<Cell<u64>>,
) -> TestNode<AnalyticWorldModel<8, 4, TEST_BATCH>, ManualClock> {
    let model = analytic(cfg.fsq);
    manual_node(cfg, cem, model, time)
}

/// A [`TinyNode`] planning with [`analytic`] on a [`ManualClock`] that reads `time`.
pub fn tiny_node(
    cfg: NodeConfig,
    cem: CemConfig,
    time: &Rc<Cell<u64>>,
) -> TinyNode<AnalyticWorldModel<8, 4, TINY_BATCH>, ManualClock> {
    let model = analytic(cfg.fsq);
    manual_node(cfg, cem, model, time)
}
