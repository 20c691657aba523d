//! The CEM planner end to end, with the analytic world model standing in for a network.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use plan8_core::analytic::AnalyticWorldModel;
use plan8_core::cem::{CemConfig, CemPlanner, Parametrisation, PlanError, Rollout, ScoredFrames};
use plan8_core::maskgit::{MaskGitConfig, RolloutScratch};
use plan8_core::profile::{HostScratch, NwmPlanner};
use plan8_core::selftest;
use plan8_core::{Action, Fsq, HeadKind, HistoryWindow, TokenFrame, WorldModel};

type Model<const B: usize> = AnalyticWorldModel<8, 4, B>;

fn start() -> [u16; 8] {
    selftest::start_frame(&Fsq::default_levels())
}

/// Goal frame reached by the greedy analytic rollout of a straight line `(ux, uy, phi)`.
fn line_goal<const B: usize>(model: &Model<B>, ux: f32, uy: f32, phi: f32) -> TokenFrame<8> {
    let mut f = start();
    for t in 0..8 {
        let yaw = if t == 7 { phi } else { 0.0 };
        f = model.step_greedy(&f, Action::new(ux / 8.0, uy / 8.0, yaw));
    }
    TokenFrame::new(f)
}

/// MaskGIT without sampling noise or history masking: every rollout of a candidate is alike.
fn greedy_unmasked() -> MaskGitConfig {
    MaskGitConfig {
        temperature: 0.0,
        gumbel_scale: 0.0,
        history_mask_ratio: 0.0,
        ..MaskGitConfig::paper(8)
    }
}

#[test]
fn straight_line_plan_finds_a_goal_reached_by_a_straight_line() {
    // Four CEM iterations (the paper uses one) so that the search converges and the planned
    // line can be compared with the one that made the goal.
    let fsq = Fsq::default_levels();
    let mut model: Model<240> = AnalyticWorldModel::new(fsq, HeadKind::Factorized, 4.0);
    let goal = line_goal(&model, 2.0, 0.6, 0.2);
    let history = HistoryWindow::filled_with(start());
    let mut scratch = HostScratch::<8>::boxed();
    let cfg = CemConfig {
        iterations: 4,
        ..CemConfig::nwm(8)
    };
    let mut planner = NwmPlanner::new(cfg, fsq).unwrap();
    let plan = planner
        .plan(&mut model, &history, &goal, &mut scratch, 7)
        .unwrap();

    // The cost of standing still, for comparison.
    let still = plan8_core::LatentCost::L1
        .frame_distance(&fsq, &start(), &goal.tokens)
        .unwrap();
    assert!(
        plan.cost < 0.1 * still,
        "plan cost {} vs standing still {}",
        plan.cost,
        still
    );
    let total: f32 = plan.actions().iter().map(|a| a.dx_m).sum();
    assert!(
        (total - 2.0).abs() < 0.6,
        "planned forward {total} m, goal 2.0 m"
    );
    // Sideways motion is not checked: in the analytic model 0.075 m per step moves no digit by
    // half a level, so the greedy goal does not depend on it and any sideways value is optimal.
    assert_eq!(
        plan.model_calls,
        4 * 8 * 4,
        "one batched predict call per MaskGIT step and iteration"
    );
    assert!(
        plan.elites.cost_min <= plan.elites.cost_mean
            && plan.elites.cost_mean <= plan.elites.cost_max
    );
    assert_eq!(plan.elites.cost_min, plan.cost);
    for a in plan.actions() {
        assert!(CemConfig::nwm(8).bounds.contains(*a), "{a:?} out of bounds");
    }
}

#[test]
fn plan_does_not_depend_on_the_rollout_batch_size() {
    let fsq = Fsq::default_levels();
    let history = HistoryWindow::filled_with(start());
    let mut big: Model<240> = AnalyticWorldModel::new(fsq, HeadKind::Factorized, 4.0);
    let mut small: Model<7> = AnalyticWorldModel::new(fsq, HeadKind::Factorized, 4.0);
    let goal = line_goal(&big, 1.0, -0.5, -0.3);
    let mut s_big = HostScratch::<8>::boxed();
    let mut s_small = RolloutScratch::<8, 4, 7, 39>::boxed();
    let mut p1 = NwmPlanner::new(CemConfig::nwm(8), fsq).unwrap();
    let mut p2 = NwmPlanner::new(CemConfig::nwm(8), fsq).unwrap();
    let a = p1.plan(&mut big, &history, &goal, &mut s_big, 99).unwrap();
    let b = p2
        .plan(&mut small, &history, &goal, &mut s_small, 99)
        .unwrap();
    assert_eq!(a.actions, b.actions);
    assert_eq!(selftest::fingerprint(&a), selftest::fingerprint(&b));
    assert_eq!(b.model_calls, 240usize.div_ceil(7) as u32 * 8 * 4);
}

#[test]
fn same_seed_gives_the_same_plan_and_another_seed_another() {
    let fsq = Fsq::default_levels();
    let mut model: Model<240> = AnalyticWorldModel::new(fsq, HeadKind::Factorized, 4.0);
    let goal = line_goal(&model, 1.5, 0.0, 0.0);
    let history = HistoryWindow::filled_with(start());
    let mut scratch = HostScratch::<8>::boxed();
    let mut planner = NwmPlanner::new(CemConfig::nwm(8), fsq).unwrap();
    let a = planner
        .plan(&mut model, &history, &goal, &mut scratch, 1)
        .unwrap();
    let b = planner
        .plan(&mut model, &history, &goal, &mut scratch, 1)
        .unwrap();
    let c = planner
        .plan(&mut model, &history, &goal, &mut scratch, 2)
        .unwrap();
    assert_eq!(a, b);
    assert_ne!(selftest::fingerprint(&a), selftest::fingerprint(&c));
}

#[test]
fn per_step_plan_with_warm_start_improves_on_a_cold_start_over_replans() {
    let fsq = Fsq::default_levels();
    let mut model: Model<240> = AnalyticWorldModel::new(fsq, HeadKind::Factorized, 4.0);
    let cfg = CemConfig {
        parametrisation: Parametrisation::PerStep { warm_start: true },
        init_mean: Action::new(0.2, 0.0, 0.0),
        init_std: Action::new(0.2, 0.1, 0.1),
        iterations: 3,
        ..CemConfig::nwm(8)
    };
    let goal = line_goal(&model, 2.4, 0.0, 0.0);
    let history = HistoryWindow::filled_with(start());
    let mut scratch = HostScratch::<8>::boxed();
    let mut planner = NwmPlanner::new(cfg, fsq).unwrap();
    let first = planner
        .plan(&mut model, &history, &goal, &mut scratch, 5)
        .unwrap();
    assert_eq!(first.elites.params, 8);
    // Warm start: the next plan starts from the refitted mean shifted by one step.
    let warm = planner
        .plan(&mut model, &history, &goal, &mut scratch, 6)
        .unwrap();
    planner.reset();
    let cold = planner
        .plan(&mut model, &history, &goal, &mut scratch, 6)
        .unwrap();
    assert_ne!(
        warm.actions, cold.actions,
        "the warm start must change the search"
    );
    assert!(
        warm.cost <= first.cost + 0.05,
        "warm {} first {}",
        warm.cost,
        first.cost
    );
    for a in first.actions() {
        assert!(cfg.bounds.contains(*a));
    }
}

#[test]
fn joint_head_greedy_rollout_matches_the_factorized_head() {
    let fsq = Fsq::default_levels();
    let cfg = CemConfig {
        population: 4,
        elites: 2,
        rollouts: 1,
        horizon: 2,
        maskgit: greedy_unmasked(),
        ..CemConfig::nwm(8)
    };
    let history = HistoryWindow::filled_with(start());
    let mut fact: Model<2> = AnalyticWorldModel::new(fsq, HeadKind::Factorized, 4.0);
    let mut joint: Model<2> = AnalyticWorldModel::new(fsq, HeadKind::Joint, 4.0);
    let goal = line_goal(&fact, 0.5, 0.1, 0.0);
    let mut sf = RolloutScratch::<8, 4, 2, 39>::boxed();
    let mut sj = RolloutScratch::<8, 4, 2, 64_000>::boxed();
    let mut p1 = CemPlanner::<4, 2>::new(cfg, fsq).unwrap();
    let mut p2 = CemPlanner::<4, 2>::new(cfg, fsq).unwrap();
    let a = p1.plan(&mut fact, &history, &goal, &mut sf, 3).unwrap();
    let b = p2.plan(&mut joint, &history, &goal, &mut sj, 3).unwrap();
    assert_eq!(a.actions, b.actions);
    assert_eq!(a.cost, b.cost);
}

#[test]
fn closest_scored_frames_score_each_rollouts_frame_nearest_the_goal() {
    let fsq = Fsq::default_levels();
    let mut model: Model<240> = AnalyticWorldModel::new(fsq, HeadKind::Factorized, 4.0);
    // The goal lies 2 steps along a line; every candidate is that line (no spread), so its
    // rollout passes the goal early and moves on past it.
    let step = Action::new(0.25, 0.075, 0.0);
    let goal = TokenFrame::new(model.step_greedy(&model.step_greedy(&start(), step), step));
    let history = HistoryWindow::filled_with(start());
    let mut scratch = HostScratch::<8>::boxed();
    let line = |horizon: usize, scored_frames| CemConfig {
        rollouts: 1,
        horizon,
        init_mean: Action::new(0.25 * horizon as f32, 0.075 * horizon as f32, 0.0),
        init_std: Action::new(0.0, 0.0, 0.0),
        scored_frames,
        maskgit: greedy_unmasked(),
        ..CemConfig::nwm(8)
    };
    let mut plan = |cfg| {
        NwmPlanner::new(cfg, fsq)
            .unwrap()
            .plan(&mut model, &history, &goal, &mut scratch, 7)
            .unwrap()
    };
    // The paper's score of a horizon of k steps is the line's k-th frame's.
    let by_step: Vec<f32> = (1..=8)
        .map(|k| plan(line(k, ScoredFrames::Final)).cost)
        .collect();
    let closest = plan(line(8, ScoredFrames::Closest));
    assert!(closest.actions().iter().all(|a| *a == step));
    let nearest = by_step.iter().copied().fold(f32::INFINITY, f32::min);
    assert_eq!(closest.cost, nearest, "frame costs {by_step:?}");
    assert!(nearest < by_step[7], "frame costs {by_step:?}");
}

#[test]
fn expected_scored_frames_score_the_last_steps_distribution_in_one_call() {
    let fsq = Fsq::default_levels();
    // A soft well, so that the last frame's distribution is spread over several digits.
    let mut model: Model<240> = AnalyticWorldModel::new(fsq, HeadKind::Factorized, 0.5);
    // The arc's step, computed as the planner does (the whole arc over 3 steps); no digit's
    // target falls half-way between two digits (where the greedy pick and the rounding of
    // `step_greedy` would part).
    let step = Action::new(0.63 / 3.0, 0.27 / 3.0, 0.21 / 3.0);
    let goal = TokenFrame::new(model.step_greedy(&start(), Action::new(0.3, 0.2, 0.1)));
    let history = HistoryWindow::filled_with(start());
    let mut scratch = HostScratch::<8>::boxed();
    // Every candidate is the same arc of 3 steps, one rollout each, decoded greedily.
    let arc = |scored_frames| CemConfig {
        rollouts: 1,
        horizon: 3,
        parametrisation: Parametrisation::Arc,
        init_mean: Action::new(0.63, 0.27, 0.21),
        init_std: Action::new(0.0, 0.0, 0.0),
        scored_frames,
        maskgit: greedy_unmasked(),
        ..CemConfig::nwm(8)
    };
    let expected = NwmPlanner::new(arc(ScoredFrames::Expected), fsq)
        .unwrap()
        .plan(&mut model, &history, &goal, &mut scratch, 7)
        .unwrap();
    // Two MaskGIT steps of 4 calls, then one all-masked call for the last frame.
    assert_eq!(expected.model_calls, 2 * 4 + 1);
    assert_eq!(arc(ScoredFrames::Expected).sample_calls(), 80 * 9);

    // The same by hand: two greedy steps, then the third frame's logits.
    let f1 = model.step_greedy(&start(), step);
    let f2 = model.step_greedy(&f1, step);
    let window = [start(), start(), f1, f2];
    let mut logits = [[0.0f32; 39]; 8];
    model.set_context(window.as_flattened(), &[step]).unwrap();
    model
        .predict(&[fsq.codebook_size(); 8], logits.as_flattened_mut())
        .unwrap();
    let codes = plan8_core::GoalCodes::new(&fsq, plan8_core::LatentCost::L1, &goal.tokens).unwrap();
    assert_eq!(expected.cost, codes.expected_l1_cost(&logits).unwrap());

    // Not the sampled (here: greedy) frame's cost.
    let sampled = NwmPlanner::new(arc(ScoredFrames::Final), fsq)
        .unwrap()
        .plan(&mut model, &history, &goal, &mut scratch, 7)
        .unwrap();
    assert_eq!(sampled.model_calls, 3 * 4);
    let f3 = model.step_greedy(&f2, step);
    assert_eq!(sampled.cost, codes.frame_cost(&f3).unwrap());
    assert_ne!(expected.cost, sampled.cost);
}

#[test]
fn a_jump_rollout_predicts_the_composed_displacement_in_one_step() {
    let fsq = Fsq::default_levels();
    let mut model: Model<240> = AnalyticWorldModel::new(fsq, HeadKind::Factorized, 4.0);
    let history = HistoryWindow::filled_with(start());
    let mut scratch = HostScratch::<8>::boxed();
    // Every candidate is the same arc of 3 steps that turns, one greedy rollout each.
    let arc = |rollout| CemConfig {
        rollouts: 1,
        horizon: 3,
        parametrisation: Parametrisation::Arc,
        init_mean: Action::new(0.63, 0.27, 0.9),
        init_std: Action::new(0.0, 0.0, 0.0),
        rollout,
        maskgit: greedy_unmasked(),
        ..CemConfig::nwm(8)
    };
    let step = Action::new(0.63 / 3.0, 0.27 / 3.0, 0.9 / 3.0);
    let jump = step.then(step).then(step);
    // The turn bends the path: the composed displacement is not three times the step.
    assert!((jump.dy_m - 3.0 * step.dy_m).abs() > 0.05, "{jump:?}");
    let goal = TokenFrame::new(model.step_greedy(&start(), jump));
    let plan = NwmPlanner::new(arc(Rollout::Jump), fsq)
        .unwrap()
        .plan(&mut model, &history, &goal, &mut scratch, 7)
        .unwrap();
    // One MaskGIT step of 4 calls, from the observed history, with the whole displacement.
    assert_eq!(plan.model_calls, 4);
    assert_eq!(arc(Rollout::Jump).sample_calls(), 80 * 4);
    let codes = plan8_core::GoalCodes::new(&fsq, plan8_core::LatentCost::L1, &goal.tokens).unwrap();
    assert_eq!(plan.cost, codes.frame_cost(&goal.tokens).unwrap());
    // The executed actions are still the arc's steps, not the jump.
    assert_eq!(plan.actions()[0], step);

    // Step by step, the same candidate makes 3 × 4 calls and ends elsewhere: the analytic
    // model adds each step's action to its digits, blind to the turn in between.
    let steps = NwmPlanner::new(arc(Rollout::Steps), fsq)
        .unwrap()
        .plan(&mut model, &history, &goal, &mut scratch, 7)
        .unwrap();
    assert_eq!(steps.model_calls, 3 * 4);
    assert_ne!(steps.cost, plan.cost);
}

#[test]
fn expected_scored_frames_refuse_the_l2_cost() {
    let cfg = CemConfig {
        scored_frames: ScoredFrames::Expected,
        cost: plan8_core::LatentCost::L2,
        ..CemConfig::closed_loop(8)
    };
    assert_eq!(
        NwmPlanner::new(cfg, Fsq::default_levels()).err(),
        Some(plan8_core::cem::CemConfigError::ExpectedNeedsL1)
    );
}

#[test]
fn bad_inputs_are_errors_not_panics() {
    let fsq = Fsq::default_levels();
    let mut model: Model<8> = AnalyticWorldModel::new(fsq, HeadKind::Factorized, 4.0);
    let mut scratch = RolloutScratch::<8, 4, 8, 39>::boxed();
    let mut planner = NwmPlanner::new(CemConfig::nwm(8), fsq).unwrap();
    let goal = TokenFrame::new(start());

    let mut partial = HistoryWindow::<8, 4>::new();
    partial.push(start());
    assert_eq!(
        planner
            .plan(&mut model, &partial, &goal, &mut scratch, 0)
            .unwrap_err(),
        PlanError::HistoryNotFull { have: 1, need: 4 }
    );
    let full = HistoryWindow::filled_with(start());
    let bad_goal = TokenFrame::new([64_000; 8]);
    assert!(matches!(
        planner.plan(&mut model, &full, &bad_goal, &mut scratch, 0),
        Err(PlanError::Token(_))
    ));
    let bad_hist = HistoryWindow::filled_with([65_535; 8]);
    assert!(matches!(
        planner.plan(&mut model, &bad_hist, &goal, &mut scratch, 0),
        Err(PlanError::Token(_))
    ));

    // A model with another history length than the planner's buffers.
    let mut other: AnalyticWorldModel<8, 3, 8> =
        AnalyticWorldModel::new(fsq, HeadKind::Factorized, 4.0);
    assert_eq!(
        planner
            .plan(&mut other, &full, &goal, &mut scratch, 0)
            .unwrap_err(),
        PlanError::ShapeMismatch {
            expected: 4,
            found: 3
        }
    );
    // A joint-head model with factorized-sized logits.
    let mut joint: Model<8> = AnalyticWorldModel::new(fsq, HeadKind::Joint, 4.0);
    assert_eq!(
        planner
            .plan(&mut joint, &full, &goal, &mut scratch, 0)
            .unwrap_err(),
        PlanError::ShapeMismatch {
            expected: 39,
            found: 64_000
        }
    );
}

/// The plan that x86_64, aarch64 (qemu-user) and the Cortex-M4 firmware (qemu-system-arm) must
/// all reproduce. `scripts/cross-check.sh` compares the printed lines.
#[test]
fn selftest_plan_fingerprint() {
    let mut planner = selftest::planner().unwrap();
    let mut model = selftest::model::<240>();
    let mut scratch = RolloutScratch::boxed();
    let plan = selftest::reference_plan(&mut planner, &mut model, &mut scratch).unwrap();
    println!(
        "plan8-selftest fingerprint {:016x} cost {:08x}",
        selftest::fingerprint(&plan),
        plan.cost.to_bits()
    );
    // Pinned: a change here means plans changed on every target; update it deliberately.
    assert_eq!(
        selftest::fingerprint(&plan),
        selftest::EXPECTED_FINGERPRINT,
        "got {:016x}",
        selftest::fingerprint(&plan)
    );
}

proptest::proptest! {
    #![proptest_config(proptest::prelude::ProptestConfig { cases: 24, ..Default::default() })]

    #[test]
    fn any_seed_and_initial_gaussian_give_a_bounded_finite_plan(
        seed in proptest::num::u64::ANY,
        mx in -10.0f32..10.0, my in -10.0f32..10.0, myaw in -3.0f32..3.0,
        sx in 0.0f32..5.0, sy in 0.0f32..5.0, syaw in 0.0f32..2.0,
        per_step in proptest::bool::ANY,
    ) {
        let fsq = Fsq::default_levels();
        let cfg = CemConfig {
            population: 16,
            rollouts: 2,
            parametrisation: if per_step { Parametrisation::PerStep { warm_start: true } } else { Parametrisation::StraightLine },
            init_mean: Action::new(mx, my, myaw),
            init_std: Action::new(sx, sy, syaw),
            ..CemConfig::nwm(8)
        };
        let mut model: Model<32> = AnalyticWorldModel::new(fsq, HeadKind::Factorized, 4.0);
        let goal = line_goal(&model, 1.0, 0.2, 0.1);
        let history = HistoryWindow::filled_with(start());
        let mut scratch = RolloutScratch::<8, 4, 32, 39>::boxed();
        let mut planner = CemPlanner::<16, 8>::new(cfg, fsq).unwrap();
        for k in 0..2 {
            let plan = planner.plan(&mut model, &history, &goal, &mut scratch, seed.wrapping_add(k)).unwrap();
            proptest::prop_assert!(plan.cost.is_finite() && plan.cost >= 0.0);
            proptest::prop_assert!(plan.elites.cost_min <= plan.elites.cost_max);
            for a in plan.actions() {
                proptest::prop_assert!(cfg.bounds.contains(*a), "{:?}", a);
            }
        }
    }
}

#[test]
fn an_observed_plan_shows_every_iteration_and_plans_as_plan() {
    let fsq = Fsq::default_levels();
    let mut model: Model<240> = AnalyticWorldModel::new(fsq, HeadKind::Factorized, 4.0);
    let goal = line_goal(&model, 1.5, 0.3, 0.2);
    let history = HistoryWindow::filled_with(start());
    let mut scratch = HostScratch::<8>::boxed();
    let cfg = CemConfig {
        iterations: 3,
        ..CemConfig::nwm(8)
    };
    let plain = NwmPlanner::new(cfg, fsq)
        .unwrap()
        .plan(&mut model, &history, &goal, &mut scratch, 11)
        .unwrap();
    let mut seen = Vec::new();
    let observed = NwmPlanner::new(cfg, fsq)
        .unwrap()
        .plan_observed(&mut model, &history, &goal, &mut scratch, 11, |it| {
            assert_eq!((it.len(), it.horizon()), (80, 8));
            assert!(it.actions(it.len()).is_none());
            seen.push((it.index(), it.costs().to_vec(), it.actions(0).unwrap()));
        })
        .unwrap();
    assert_eq!(plain, observed);
    assert_eq!(seen.iter().map(|s| s.0).collect::<Vec<_>>(), vec![0, 1, 2]);
    // The plan is the last iteration's cheapest candidate.
    let last = &seen[2].1;
    let cheapest = last.iter().copied().fold(f32::INFINITY, f32::min);
    assert_eq!(observed.cost, cheapest);
    // A straight line: the last step carries the turn, the others none.
    let a = seen[0].2;
    assert!(a[..7].iter().all(|s| s.dyaw_rad == 0.0));
}

/// The analytic model, declared goal-conditioned (or not), recording every history row it is
/// given: what a goal-conditioned ONNX model would be shown.
struct GoalSlotSpy {
    inner: Model<240>,
    goal_in_history: bool,
    rows: Vec<[[u16; 8]; 4]>,
}

impl WorldModel for GoalSlotSpy {
    type Error = <Model<240> as WorldModel>::Error;
    fn tokens(&self) -> usize {
        self.inner.tokens()
    }
    fn history_len(&self) -> usize {
        self.inner.history_len()
    }
    fn head(&self) -> HeadKind {
        self.inner.head()
    }
    fn goal_in_history(&self) -> bool {
        self.goal_in_history
    }
    fn set_context(&mut self, history: &[u16], actions: &[Action]) -> Result<(), Self::Error> {
        for row in history.chunks_exact(32) {
            let mut r = [[0; 8]; 4];
            for (f, frame) in r.iter_mut().zip(row.chunks_exact(8)) {
                f.copy_from_slice(frame);
            }
            self.rows.push(r);
        }
        self.inner.set_context(history, actions)
    }
    fn predict(&mut self, targets: &[u16], logits: &mut [f32]) -> Result<(), Self::Error> {
        self.inner.predict(targets, logits)
    }
}

#[test]
fn a_goal_conditioned_model_sees_the_goal_in_the_oldest_slot_of_every_row() {
    let fsq = Fsq::default_levels();
    let analytic: Model<240> = AnalyticWorldModel::new(fsq, HeadKind::Factorized, 4.0);
    let goal = line_goal(&analytic, 1.0, 0.2, 0.1);
    // Four different observed frames, so that a slot shows where each came from.
    let mut history = HistoryWindow::<8, 4>::new();
    let mut frame = start();
    let mut observed = Vec::new();
    for _ in 0..4 {
        frame = analytic.step_greedy(&frame, Action::new(0.2, 0.0, 0.0));
        history.push(frame);
        observed.push(frame);
    }
    assert!(observed.iter().all(|f| *f != goal.tokens));
    let cfg = CemConfig {
        population: 8,
        elites: 2,
        rollouts: 1,
        horizon: 3,
        rollout: Rollout::Steps,
        maskgit: greedy_unmasked(),
        ..CemConfig::nwm(8)
    };
    let mut scratch = HostScratch::<8>::boxed();
    let mut plans = Vec::new();
    for goal_in_history in [false, true] {
        let mut spy = GoalSlotSpy {
            inner: AnalyticWorldModel::new(fsq, HeadKind::Factorized, 4.0),
            goal_in_history,
            rows: Vec::new(),
        };
        let plan = NwmPlanner::new(cfg, fsq)
            .unwrap()
            .plan(&mut spy, &history, &goal, &mut scratch, 3)
            .unwrap();
        // 3 steps × 4 MaskGIT calls, each setting the context of the 8 candidates' rows.
        assert_eq!(spy.rows.len(), 3 * 4 * 8);
        for (k, row) in spy.rows.iter().enumerate() {
            let step = k / (4 * 8);
            if goal_in_history {
                // The goal stays in slot 0 while the predicted frames slide through 1..4.
                assert_eq!(row[0], goal.tokens, "row {k}");
                assert_eq!(row[1..4 - step], observed[1 + step..], "row {k}");
            } else {
                assert_eq!(row[..4 - step], observed[step..], "row {k}");
            }
        }
        plans.push(plan);
    }
    // The analytic model reads only the newest frame: the plans agree.
    assert_eq!(plans[0].actions(), plans[1].actions());
}

/// The analytic model with a goal locator that always answers `located` (or has none).
struct Located {
    inner: Model<240>,
    located: Option<Action>,
    asked: std::cell::Cell<usize>,
}

impl WorldModel for Located {
    type Error = <Model<240> as WorldModel>::Error;
    fn tokens(&self) -> usize {
        self.inner.tokens()
    }
    fn history_len(&self) -> usize {
        self.inner.history_len()
    }
    fn head(&self) -> HeadKind {
        self.inner.head()
    }
    fn locate_goal(&self, now: &[u16], _goal: &[u16]) -> Option<Action> {
        assert_eq!(now, start(), "the locator reads the newest observed frame");
        self.asked.set(self.asked.get() + 1);
        self.located
    }
    fn set_context(&mut self, history: &[u16], actions: &[Action]) -> Result<(), Self::Error> {
        self.inner.set_context(history, actions)
    }
    fn predict(&mut self, targets: &[u16], logits: &mut [f32]) -> Result<(), Self::Error> {
        self.inner.predict(targets, logits)
    }
}

#[test]
fn a_goal_prior_centres_the_first_candidates_on_the_arc_towards_the_located_goal() {
    use plan8_core::locate::best_towards;
    let fsq = Fsq::default_levels();
    let history = HistoryWindow::filled_with(start());
    let goal = TokenFrame::new(start());
    let mut scratch = HostScratch::<8>::boxed();
    let spread = Action::new(0.01, 0.01, 0.01);
    let cfg = CemConfig {
        population: 16,
        elites: 2,
        rollouts: 1,
        goal_prior: Some(spread),
        ..CemConfig::closed_loop(8)
    };
    // A goal behind and to the left: the arc turns left at the bounds.
    let located = Action::new(-0.5, 1.0, 2.5);
    let mut first = |model: &mut Located, cfg: CemConfig| {
        let mut out = Vec::new();
        NwmPlanner::new(cfg, fsq)
            .unwrap()
            .plan_observed(model, &history, &goal, &mut scratch, 5, |it| {
                out = (0..it.len()).map(|j| it.actions(j).unwrap()).collect();
            })
            .unwrap();
        out
    };
    let mut model = Located {
        inner: AnalyticWorldModel::new(fsq, HeadKind::Factorized, 4.0),
        located: Some(located),
        asked: Default::default(),
    };
    let with_prior = first(&mut model, cfg);
    assert_eq!(model.asked.get(), 1, "one question per plan");
    // The arc's parameters over its 2 steps are twice each step's action.
    let bounds = plan8_core::ActionBounds {
        min: Action::new(-0.5, -0.5, -1.0),
        max: Action::new(1.0, 0.5, 1.0),
    };
    let arc = |p: Action| {
        let s = Action::new(p.dx_m / 2.0, p.dy_m / 2.0, p.dyaw_rad / 2.0);
        s.then(s)
    };
    let centre = best_towards(located, bounds, arc);
    assert_eq!(centre.dyaw_rad, 1.0, "turn left as far as the bounds allow");
    for a in &with_prior {
        let p = Action::new(2.0 * a[0].dx_m, 2.0 * a[0].dy_m, 2.0 * a[0].dyaw_rad);
        for (x, c) in p.to_array().iter().zip(centre.to_array()) {
            assert!(
                (x - c).abs() < 0.1,
                "candidate {p:?} is not near {centre:?}"
            );
        }
    }
    // Without a locator, without the prior, or with the goal located beyond the prior's
    // distance (1.12 m away here), the search keeps its own wide Gaussian.
    for (located, prior, max_distance_m) in [
        (None, Some(spread), f32::INFINITY),
        (Some(located), None, f32::INFINITY),
        (Some(located), Some(spread), 1.1),
    ] {
        let mut model = Located {
            inner: AnalyticWorldModel::new(fsq, HeadKind::Factorized, 4.0),
            located,
            asked: Default::default(),
        };
        let wide = first(
            &mut model,
            CemConfig {
                goal_prior: prior,
                goal_prior_max_distance_m: max_distance_m,
                ..cfg
            },
        );
        let yaws: Vec<f32> = wide.iter().map(|a| a[0].dyaw_rad).collect();
        let lo = yaws.iter().copied().fold(f32::INFINITY, f32::min);
        let hi = yaws.iter().copied().fold(f32::NEG_INFINITY, f32::max);
        assert!(hi - lo > 0.3, "turns {lo}..{hi} are not the wide search's");
        assert_eq!(model.asked.get(), usize::from(prior.is_some()));
    }
}

#[test]
fn a_negative_or_non_finite_goal_prior_is_refused() {
    let fsq = Fsq::default_levels();
    for bad in [Action::new(-0.1, 0.1, 0.1), Action::new(0.1, f32::NAN, 0.1)] {
        let cfg = CemConfig {
            goal_prior: Some(bad),
            ..CemConfig::closed_loop(8)
        };
        assert!(NwmPlanner::new(cfg, fsq).is_err());
    }
    let cfg = CemConfig {
        goal_prior_max_distance_m: f32::NAN,
        ..CemConfig::closed_loop(8)
    };
    assert!(NwmPlanner::new(cfg, fsq).is_err());
}
