//! The cross-entropy-method planner of NWM and CompACT, in fixed memory.
//!
//! A plan searches action sequences of `horizon` steps: it samples `population` candidates from
//! a diagonal Gaussian, rolls each out `rollouts` times through the world model with MaskGIT
//! (sliding the history window by the predicted frame after every step), scores the final frame
//! of each rollout against the goal with the latent cost (or, with [`ScoredFrames::Closest`],
//! the lowest cost over the rollout's frames; with [`ScoredFrames::Expected`], the final
//! frame's expected cost under the model's distribution, from one all-masked call in place of
//! the last step's sampling), averages the costs per candidate, keeps
//! the `elites` cheapest, refits the Gaussian to them and repeats for `iterations`. It returns
//! the cheapest candidate of the last iteration (Algorithm 1 of the paper's supplement), the
//! elites' statistics and the number of world-model calls.
//!
//! Two parametrisations:
//! - [`Parametrisation::StraightLine`] (the paper's protocol): a candidate is `(u_x, u_y, φ)`;
//!   its actions are `(u_x/H, u_y/H, 0)` for the first `H − 1` steps and `(u_x/H, u_y/H, φ)` at
//!   the last, in the robot frame at the start of the plan.
//! - [`Parametrisation::Arc`] (plan8's closed-loop choice): the same `(u_x, u_y, φ)`, but every
//!   step is `(u_x/H, u_y/H, φ/H)`, a constant-curvature arc. A closed loop executes only the
//!   first step of each plan; with the straight line that step never turns, with the arc it
//!   carries its share of the rotation.
//! - [`Parametrisation::PerStep`]: an `H × 3` Gaussian, one action per step, optionally warm
//!   started from the previous plan's elite mean shifted by one step (closed-loop MPC).
//!
//! Two rollouts ([`Rollout`]): [`Rollout::Steps`], the paper's, feeds the world model one action
//! per step and slides each predicted frame into the history (`horizon × S` sample-calls per
//! rollout); [`Rollout::Jump`] (plan8's closed-loop default, for world models trained on jumps)
//! composes the candidate's `horizon` actions into one displacement ([`Action::then`]) and
//! predicts the final frame from the observed history in one MaskGIT pass (`S` sample-calls).
//!
//! Capacities are const generics (`POP` candidates, `H` steps); rollout buffers are a
//! [`RolloutScratch`] the caller owns, processed `B` rollouts at a time. Each rollout draws from
//! its own PRNG stream derived from the plan seed and its index, so the plan does not depend on
//! `B`. Nothing allocates.
//!
//! [`config`] holds what a plan is asked to do ([`CemConfig`], [`Parametrisation`]); this
//! module the loop that does it.

pub mod config;

pub use config::{
    CemConfig, CemConfigError, Parametrisation, Rollout, ScoredFrames, UnknownParametrisation,
    UnknownRollout, UnknownScoredFrames,
};

use crate::action::{Action, ActionBounds};
use crate::cost::GoalCodes;
use crate::frame::{HistoryWindow, TokenFrame};
use crate::fsq::{Fsq, FsqError};
use crate::maskgit::{MaskGitSampler, RolloutScratch, SampleError};
use crate::rng::{Rng, SplitMix64};
use crate::world_model::WorldModel;
use config::validate;

/// Why a plan failed.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum PlanError<E> {
    /// The world model failed.
    Model(E),
    /// The world model's tokens, history length or head do not fit the planner's buffers.
    ShapeMismatch {
        /// What the planner's types need.
        expected: usize,
        /// What the model offers.
        found: usize,
    },
    /// The history window is not full yet.
    HistoryNotFull {
        /// Frames held.
        have: usize,
        /// Frames needed.
        need: usize,
    },
    /// A history or goal token is outside the codebook.
    Token(FsqError),
}

impl<E: core::fmt::Display> core::fmt::Display for PlanError<E> {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            PlanError::Model(e) => write!(f, "the world model failed: {e}"),
            PlanError::ShapeMismatch { expected, found } => write!(
                f,
                "the world model does not fit the planner: {expected} needed, {found} found"
            ),
            PlanError::HistoryNotFull { have, need } => {
                write!(f, "the history holds {have} frames; a plan needs {need}")
            }
            PlanError::Token(e) => write!(f, "a history or goal token was refused: {e}"),
        }
    }
}

#[cfg(feature = "std")]
impl<E: core::fmt::Debug + core::fmt::Display> std::error::Error for PlanError<E> {}

impl<E> From<SampleError<E>> for PlanError<E> {
    fn from(e: SampleError<E>) -> Self {
        match e {
            SampleError::Model(e) => PlanError::Model(e),
            SampleError::ShapeMismatch { expected, found } => {
                PlanError::ShapeMismatch { expected, found }
            }
        }
    }
}

/// Mean, spread and costs of the elites of the last iteration.
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct EliteStats<const H: usize> {
    /// Refitted mean; entries `..params` are meaningful (1 for a straight line: `(u_x, u_y, φ)`).
    pub mean: [Action; H],
    /// Refitted standard deviation (after the `min_std` floor), same layout.
    pub std: [Action; H],
    /// Parameter vectors in `mean`/`std`.
    pub params: usize,
    /// Lowest elite cost (the returned plan's).
    pub cost_min: f32,
    /// Mean elite cost.
    pub cost_mean: f32,
    /// Highest elite cost.
    pub cost_max: f32,
}

/// The result of one trajectory optimisation.
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct Plan<const H: usize> {
    /// The planned actions; the first `steps` are meaningful.
    pub actions: [Action; H],
    /// Steps planned (the configured horizon).
    pub steps: usize,
    /// Average latent cost of the chosen candidate's rollouts.
    pub cost: f32,
    /// Statistics of the elites.
    pub elites: EliteStats<H>,
    /// World-model `predict` calls made (each on a batch of rollouts).
    pub model_calls: u32,
}

impl<const H: usize> Plan<H> {
    /// The meaningful actions.
    pub fn actions(&self) -> &[Action] {
        &self.actions[..self.steps]
    }
}

/// One iteration's candidates and their costs, as [`CemPlanner::plan_observed`] shows them
/// before ranking.
pub struct Iteration<'a, const POP: usize, const H: usize> {
    planner: &'a CemPlanner<POP, H>,
    index: usize,
}

impl<const POP: usize, const H: usize> Iteration<'_, POP, H> {
    /// The iteration's index in the plan, from 0.
    pub fn index(&self) -> usize {
        self.index
    }

    /// Candidates in the iteration (the configured population).
    pub fn len(&self) -> usize {
        self.planner.config.population
    }

    /// Whether the iteration has no candidates (never, for a valid configuration).
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Steps of each candidate (the configured horizon).
    pub fn horizon(&self) -> usize {
        self.planner.config.horizon
    }

    /// Candidate `j`'s actions (the first [`Iteration::horizon`] are meaningful); `None`
    /// past the population.
    pub fn actions(&self, j: usize) -> Option<[Action; H]> {
        (j < self.len()).then(|| self.planner.candidate_actions(j))
    }

    /// Every candidate's cost (the mean over its rollouts), in candidate order.
    pub fn costs(&self) -> &[f32] {
        &self.planner.costs[..self.len()]
    }
}

/// A CEM planner with room for `POP` candidates of `H` steps.
pub struct CemPlanner<const POP: usize, const H: usize> {
    config: CemConfig,
    fsq: Fsq,
    sampler: MaskGitSampler,
    params: [[Action; H]; POP],
    costs: [f32; POP],
    order: [u16; POP],
    warm: Option<([Action; H], [Action; H])>,
}

impl<const POP: usize, const H: usize> CemPlanner<POP, H> {
    /// A planner for tokens of `fsq`; refuses configurations that do not fit `POP` and `H`.
    pub fn new(config: CemConfig, fsq: Fsq) -> Result<Self, CemConfigError> {
        validate(&config, POP, H)?;
        Ok(Self {
            config,
            fsq,
            sampler: MaskGitSampler::new(config.maskgit, fsq),
            params: [[Action::STOP; H]; POP],
            costs: [0.0; POP],
            order: [0; POP],
            warm: None,
        })
    }

    /// The configuration.
    pub fn config(&self) -> &CemConfig {
        &self.config
    }

    /// Forgets the warm start (e.g. after a new goal).
    pub fn reset(&mut self) {
        self.warm = None;
    }

    /// Bytes of planner state (candidates, costs, order), excluding rollout buffers.
    pub const fn footprint_bytes() -> usize {
        core::mem::size_of::<Self>()
    }

    /// Candidate `j`'s actions: the first `horizon` from its parameters, the rest `STOP`.
    fn candidate_actions(&self, j: usize) -> [Action; H] {
        let mut out = [Action::STOP; H];
        for (t, a) in out.iter_mut().enumerate().take(self.config.horizon) {
            *a = self.action_at(&self.params[j], t);
        }
        out
    }

    /// The action of step `t` of candidate parameters `p`.
    fn action_at(&self, p: &[Action; H], t: usize) -> Action {
        match self.config.parametrisation {
            Parametrisation::StraightLine => {
                let h = self.config.horizon as f32;
                let yaw = if t + 1 == self.config.horizon {
                    p[0].dyaw_rad
                } else {
                    0.0
                };
                Action::new(p[0].dx_m / h, p[0].dy_m / h, yaw)
            }
            Parametrisation::Arc => {
                let h = self.config.horizon as f32;
                Action::new(p[0].dx_m / h, p[0].dy_m / h, p[0].dyaw_rad / h)
            }
            Parametrisation::PerStep { .. } => p[t],
        }
    }

    /// Bounds of one parameter vector: per step, or the whole plan's for a straight line.
    fn param_bounds(&self) -> ActionBounds {
        let b = self.config.bounds;
        match self.config.parametrisation {
            Parametrisation::StraightLine => {
                let h = self.config.horizon as f32;
                ActionBounds {
                    min: Action::new(b.min.dx_m * h, b.min.dy_m * h, b.min.dyaw_rad),
                    max: Action::new(b.max.dx_m * h, b.max.dy_m * h, b.max.dyaw_rad),
                }
            }
            Parametrisation::Arc => {
                let h = self.config.horizon as f32;
                ActionBounds {
                    min: Action::new(b.min.dx_m * h, b.min.dy_m * h, b.min.dyaw_rad * h),
                    max: Action::new(b.max.dx_m * h, b.max.dy_m * h, b.max.dyaw_rad * h),
                }
            }
            Parametrisation::PerStep { .. } => b,
        }
    }

    /// Plans from `history` (must be full) towards `goal`, using `scratch` for rollouts in
    /// batches of `B`. The same inputs and `seed` give the same plan on every target. For a
    /// goal-conditioned model ([`WorldModel::goal_in_history`]) the goal's tokens take the place
    /// of the oldest history frame.
    pub fn plan<M, const N: usize, const TAU: usize, const B: usize, const W: usize>(
        &mut self,
        model: &mut M,
        history: &HistoryWindow<N, TAU>,
        goal: &TokenFrame<N>,
        scratch: &mut RolloutScratch<N, TAU, B, W>,
        seed: u64,
    ) -> Result<Plan<H>, PlanError<M::Error>>
    where
        M: WorldModel,
    {
        self.plan_observed(model, history, goal, scratch, seed, |_| {})
    }

    /// As [`CemPlanner::plan`], and `observe` sees every iteration's candidates with their
    /// world-model costs before they are ranked (for evaluation: how well the model's costs
    /// rank the candidates against their true outcomes). The observer cannot change the plan:
    /// the same inputs give the same plan as [`CemPlanner::plan`].
    pub fn plan_observed<M, const N: usize, const TAU: usize, const B: usize, const W: usize>(
        &mut self,
        model: &mut M,
        history: &HistoryWindow<N, TAU>,
        goal: &TokenFrame<N>,
        scratch: &mut RolloutScratch<N, TAU, B, W>,
        seed: u64,
        observe: impl FnMut(&Iteration<'_, POP, H>),
    ) -> Result<Plan<H>, PlanError<M::Error>>
    where
        M: WorldModel,
    {
        self.plan_observed_towards(model, history, goal, scratch, seed, None, observe)
    }

    /// As [`CemPlanner::plan_observed`], with the goal prior ([`CemConfig::goal_prior`])
    /// centred on the arc towards `located` when it is given (the goal's pose in the robot
    /// frame of the newest history frame) instead of where the model's locator puts the goal:
    /// how the planner node plans from a goal it remembers ([`crate::memory`]). Without a goal
    /// prior in the configuration, or with a warm start, `located` changes nothing; `None`
    /// plans as [`CemPlanner::plan_observed`].
    #[allow(clippy::too_many_arguments)]
    pub fn plan_observed_towards<
        M,
        const N: usize,
        const TAU: usize,
        const B: usize,
        const W: usize,
    >(
        &mut self,
        model: &mut M,
        history: &HistoryWindow<N, TAU>,
        goal: &TokenFrame<N>,
        scratch: &mut RolloutScratch<N, TAU, B, W>,
        seed: u64,
        located: Option<Action>,
        mut observe: impl FnMut(&Iteration<'_, POP, H>),
    ) -> Result<Plan<H>, PlanError<M::Error>>
    where
        M: WorldModel,
    {
        if B == 0 {
            return Err(PlanError::ShapeMismatch {
                expected: 1,
                found: 0,
            });
        }
        self.sampler.check_model::<M, N, TAU, W>(model)?;
        if !history.is_full() {
            return Err(PlanError::HistoryNotFull {
                have: history.len(),
                need: TAU,
            });
        }
        for f in history.frames() {
            TokenFrame::new(*f)
                .validate(&self.fsq)
                .map_err(PlanError::Token)?;
        }
        let goal_codes =
            GoalCodes::new(&self.fsq, self.config.cost, &goal.tokens).map_err(PlanError::Token)?;
        // A goal-conditioned model reads the goal in the oldest history slot (see
        // `WorldModel::goal_in_history`); `check_model` made sure there are two slots or more.
        let goal_in_history = model.goal_in_history();
        let cfg = self.config;
        let plen = cfg.params_len();
        let bounds = self.param_bounds();
        let (mut mean, mut std) = self.initial_gaussian();
        if let Some(prior_std) = cfg.goal_prior {
            // A warm start or a per-step plan takes no prior: no need to locate.
            let takes_prior = self.warm.is_none() && cfg.params_len() == 1;
            let located = located.filter(|_| takes_prior).or_else(|| {
                let now = history.latest().filter(|_| takes_prior)?;
                model.locate_goal(now, &goal.tokens)
            });
            if let Some(located) = located {
                self.apply_goal_prior(located, prior_std, &mut mean, &mut std);
            }
        }
        let mut rng = Rng::new(seed);
        let mut calls: u32 = 0;
        let pop = cfg.population;
        let rollouts_total = pop * cfg.rollouts;
        let expected = cfg.scored_frames == ScoredFrames::Expected;

        for it in 0..cfg.iterations {
            self.sample_candidates(&mut rng, &mean, &std, plen, bounds);
            let mut start = 0;
            while start < rollouts_total {
                let b = B.min(rollouts_total - start);
                for i in 0..b {
                    let g = start + i;
                    for (slot, f) in scratch.history[i].iter_mut().zip(history.frames()) {
                        *slot = *f;
                    }
                    if goal_in_history {
                        scratch.history[i][0] = goal.tokens;
                    }
                    scratch.rngs[i] = Rng::new(stream_seed(seed, it, g));
                }
                // Lowest cost so far of each row's frames (`ScoredFrames::Closest`).
                let mut closest = [f32::INFINITY; B];
                // A jump makes one prediction, conditioned on the whole sequence's displacement.
                let steps = match cfg.rollout {
                    Rollout::Steps => cfg.horizon,
                    Rollout::Jump => 1,
                };
                for t in 0..steps {
                    for i in 0..b {
                        let j = (start + i) / cfg.rollouts;
                        // A candidate's rollouts are consecutive rows: its action is made once.
                        scratch.actions[i] = if i > 0 && (start + i - 1) / cfg.rollouts == j {
                            scratch.actions[i - 1]
                        } else {
                            match cfg.rollout {
                                Rollout::Steps => self.action_at(&self.params[j], t),
                                Rollout::Jump => (0..cfg.horizon).fold(Action::STOP, |acc, u| {
                                    acc.then(self.action_at(&self.params[j], u))
                                }),
                            }
                        };
                    }
                    if expected && t + 1 == steps {
                        // The last frame is scored by its distribution: no sample, no slide.
                        calls += self.sampler.marginals(model, scratch, b)?;
                        break;
                    }
                    calls += self.sampler.sample(model, scratch, b)?;
                    // The goal slot (slot 0 of a goal-conditioned model) stays put.
                    let keep = usize::from(goal_in_history);
                    for i in 0..b {
                        let h = &mut scratch.history[i];
                        h.copy_within(keep + 1.., keep);
                        h[TAU - 1] = scratch.targets[i];
                    }
                    if cfg.scored_frames == ScoredFrames::Closest {
                        for (best, frame) in closest.iter_mut().zip(&scratch.targets[..b]) {
                            let c = goal_codes.frame_cost(frame).map_err(PlanError::Token)?;
                            *best = best.min(c);
                        }
                    }
                }
                for i in 0..b {
                    let j = (start + i) / cfg.rollouts;
                    let c = match cfg.scored_frames {
                        ScoredFrames::Final => goal_codes
                            .frame_cost(&scratch.targets[i])
                            .map_err(PlanError::Token)?,
                        ScoredFrames::Closest => closest[i],
                        ScoredFrames::Expected => goal_codes
                            .expected_l1_cost(&scratch.logits[i])
                            .map_err(PlanError::Token)?,
                    };
                    self.costs[j] += c / cfg.rollouts as f32;
                }
                start += b;
            }
            observe(&Iteration {
                planner: self,
                index: it,
            });
            self.rank_and_refit(&mut mean, &mut std, plen);
        }
        Ok(self.finish(&mean, &std, plen, calls))
    }

    /// Plans with a caller-supplied cost of each candidate's whole action sequence in place of
    /// world-model rollouts: the same sampling, elite refit and choice as [`CemPlanner::plan`]
    /// (so the same `seed` draws the same first-iteration candidates), but `cost` is called
    /// once per candidate with its `horizon` actions and taken as exact (`rollouts` is not
    /// used). This is how evaluation builds planners that replace only the world model: an
    /// oracle that simulates and encodes each candidate's final frame, or one that scores the
    /// true final pose. The returned plan has `model_calls` 0; an error from `cost` ends the
    /// plan and is returned as it is.
    pub fn plan_with_cost<E>(
        &mut self,
        seed: u64,
        mut cost: impl FnMut(&[Action]) -> Result<f32, E>,
    ) -> Result<Plan<H>, E> {
        self.plan_with_batch_cost(seed, |candidates, horizon, costs| {
            for (c, acts) in costs.iter_mut().zip(candidates) {
                *c = cost(&acts[..horizon])?;
            }
            Ok(())
        })
    }

    /// As [`CemPlanner::plan_with_cost`], but `cost` scores a whole iteration at once: it gets
    /// every candidate's actions (the first `horizon` of each are meaningful) and writes one
    /// cost per candidate, so that an oracle can batch its encoder calls. The same `seed`
    /// gives the same plan as [`CemPlanner::plan_with_cost`] for the same costs.
    pub fn plan_with_batch_cost<E>(
        &mut self,
        seed: u64,
        mut cost: impl FnMut(&[[Action; H]], usize, &mut [f32]) -> Result<(), E>,
    ) -> Result<Plan<H>, E> {
        let cfg = self.config;
        let plen = cfg.params_len();
        let bounds = self.param_bounds();
        let (mut mean, mut std) = self.initial_gaussian();
        let mut rng = Rng::new(seed);
        let mut actions = [[Action::STOP; H]; POP];
        let pop = cfg.population;
        for _ in 0..cfg.iterations {
            self.sample_candidates(&mut rng, &mean, &std, plen, bounds);
            for (j, acts) in actions.iter_mut().enumerate().take(pop) {
                *acts = self.candidate_actions(j);
            }
            cost(&actions[..pop], cfg.horizon, &mut self.costs[..pop])?;
            self.rank_and_refit(&mut mean, &mut std, plen);
        }
        Ok(self.finish(&mean, &std, plen, 0))
    }

    /// Centres `mean` on the candidate that ends closest to `located` (the goal's pose in the
    /// robot frame), with spread `prior_std` (see [`CemConfig::goal_prior`]); leaves a warm
    /// start, a per-step parametrisation and a goal located farther than
    /// [`CemConfig::goal_prior_max_distance_m`] alone.
    fn apply_goal_prior(
        &self,
        located: Action,
        prior_std: Action,
        mean: &mut [Action; H],
        std: &mut [Action; H],
    ) {
        if self.warm.is_some() || self.config.params_len() != 1 {
            return;
        }
        if !located.is_finite()
            || libm::hypotf(located.dx_m, located.dy_m) > self.config.goal_prior_max_distance_m
        {
            return;
        }
        let end_of = |p: Action| {
            let mut params = [Action::STOP; H];
            params[0] = p;
            (0..self.config.horizon)
                .fold(Action::STOP, |acc, t| acc.then(self.action_at(&params, t)))
        };
        mean[0] = crate::locate::best_towards(located, self.param_bounds(), end_of);
        std[0] = prior_std;
    }

    /// The Gaussian of the first iteration: the configured one, or the warm start.
    fn initial_gaussian(&self) -> ([Action; H], [Action; H]) {
        let cfg = &self.config;
        let mut mean = [cfg.init_mean; H];
        let mut std = [cfg.init_std; H];
        let mean_only = matches!(
            cfg.parametrisation,
            Parametrisation::PerStep { warm_start: true }
        ) && !cfg.warm_start;
        if let Some((m, s)) = self.warm {
            mean = m;
            if !mean_only {
                let floor = cfg.init_std.to_array().map(|x| x * cfg.warm_std_floor);
                for (d, w) in std.iter_mut().zip(s) {
                    let w = w.to_array();
                    *d = Action::from_array([0, 1, 2].map(|c| w[c].max(floor[c])));
                }
            }
        }
        (mean, std)
    }

    /// Draws the population's parameters from `(mean, std)`, clamped to `bounds`, and zeroes
    /// their costs.
    fn sample_candidates(
        &mut self,
        rng: &mut Rng,
        mean: &[Action; H],
        std: &[Action; H],
        plen: usize,
        bounds: ActionBounds,
    ) {
        for j in 0..self.config.population {
            for k in 0..plen {
                let m = mean[k].to_array();
                let s = std[k].to_array();
                let mut a = [0.0f32; 3];
                for c in 0..3 {
                    a[c] = m[c] + s[c] * rng.gaussian();
                }
                self.params[j][k] = bounds.clamp(Action::from_array(a));
            }
            self.costs[j] = 0.0;
        }
    }

    /// Ranks the candidates by cost and refits `(mean, std)` to the elites.
    fn rank_and_refit(&mut self, mean: &mut [Action; H], std: &mut [Action; H], plen: usize) {
        let cfg = self.config;
        let pop = cfg.population;
        // Rank by (cost, index): a total order, identical on every target and toolchain.
        for (j, o) in self.order[..pop].iter_mut().enumerate() {
            *o = j as u16;
        }
        let costs = &self.costs;
        self.order[..pop].sort_unstable_by(|&a, &b| {
            costs[usize::from(a)]
                .total_cmp(&costs[usize::from(b)])
                .then(a.cmp(&b))
        });
        let k_el = cfg.elites as f32;
        for k in 0..plen {
            let mut mu = [0.0f32; 3];
            for &e in &self.order[..cfg.elites] {
                let p = self.params[usize::from(e)][k].to_array();
                for c in 0..3 {
                    mu[c] += p[c] / k_el;
                }
            }
            let mut var = [0.0f32; 3];
            for &e in &self.order[..cfg.elites] {
                let p = self.params[usize::from(e)][k].to_array();
                for c in 0..3 {
                    var[c] += (p[c] - mu[c]) * (p[c] - mu[c]) / k_el;
                }
            }
            let floor = cfg.min_std.to_array();
            let mut sd = [0.0f32; 3];
            for c in 0..3 {
                sd[c] = libm::sqrtf(var[c]).max(floor[c]);
            }
            mean[k] = Action::from_array(mu);
            std[k] = Action::from_array(sd);
        }
    }

    /// The cheapest candidate of the last iteration as a plan, with the elites' statistics;
    /// keeps the warm start for the next plan.
    fn finish(
        &mut self,
        mean: &[Action; H],
        std: &[Action; H],
        plen: usize,
        calls: u32,
    ) -> Plan<H> {
        let cfg = self.config;
        let best = usize::from(self.order[0]);
        let actions = self.candidate_actions(best);
        let elite_costs = self.order[..cfg.elites]
            .iter()
            .map(|&e| self.costs[usize::from(e)]);
        let (mut cmin, mut cmax, mut csum) = (f32::INFINITY, f32::NEG_INFINITY, 0.0f32);
        for c in elite_costs {
            cmin = cmin.min(c);
            cmax = cmax.max(c);
            csum += c;
        }
        let per_step_warm = matches!(
            cfg.parametrisation,
            Parametrisation::PerStep { warm_start: true }
        );
        if cfg.warm_start || per_step_warm {
            let (mut m, mut s) = (*mean, *std);
            if let Parametrisation::PerStep { .. } = cfg.parametrisation {
                m.copy_within(1..cfg.horizon, 0);
                s.copy_within(1..cfg.horizon, 0);
                m[cfg.horizon - 1] = mean[cfg.horizon - 1];
                s[cfg.horizon - 1] = std[cfg.horizon - 1];
            }
            self.warm = Some((m, s));
        }
        Plan {
            actions,
            steps: cfg.horizon,
            cost: self.costs[best],
            elites: EliteStats {
                mean: *mean,
                std: *std,
                params: plen,
                cost_min: cmin,
                cost_mean: csum / cfg.elites as f32,
                cost_max: cmax,
            },
            model_calls: calls,
        }
    }
}

/// Seed of rollout `g` of iteration `it` of a plan seeded with `seed`.
fn stream_seed(seed: u64, it: usize, g: usize) -> u64 {
    let x = seed ^ ((it as u64) << 48) ^ (g as u64).wrapping_mul(0xD1B5_4A32_D192_ED03);
    SplitMix64::new(x).next_u64()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nwm_defaults_are_the_papers() {
        let c = CemConfig::nwm(8);
        assert_eq!(
            (c.population, c.elites, c.iterations, c.rollouts, c.horizon),
            (80, 5, 1, 3, 8)
        );
        assert_eq!(c.maskgit.steps, 4);
        assert_eq!(CemConfig::nwm(16).maskgit.steps, 8);
        assert_eq!(c.sample_calls(), 7_680);
    }

    #[test]
    fn configurations_that_do_not_fit_are_refused() {
        let f = Fsq::default_levels();
        let c = CemConfig::nwm(8);
        assert!(matches!(
            CemPlanner::<40, 8>::new(c, f),
            Err(CemConfigError::Population {
                found: 80,
                capacity: 40
            })
        ));
        assert!(matches!(
            CemPlanner::<80, 4>::new(c, f),
            Err(CemConfigError::Horizon {
                found: 8,
                capacity: 4
            })
        ));
        let bad = CemConfig { elites: 0, ..c };
        assert!(matches!(
            CemPlanner::<80, 8>::new(bad, f),
            Err(CemConfigError::Elites { .. })
        ));
        let bad = CemConfig {
            init_std: Action::new(-1.0, 0.0, 0.0),
            ..c
        };
        assert!(matches!(
            CemPlanner::<80, 8>::new(bad, f),
            Err(CemConfigError::BadDistribution)
        ));
        let bad = CemConfig { rollouts: 0, ..c };
        assert!(matches!(
            CemPlanner::<80, 8>::new(bad, f),
            Err(CemConfigError::ZeroCount)
        ));
    }

    #[test]
    fn straight_line_spreads_translation_and_turns_at_the_last_step() {
        let f = Fsq::default_levels();
        let p = CemPlanner::<80, 8>::new(CemConfig::nwm(8), f).unwrap();
        let mut params = [Action::STOP; 8];
        params[0] = Action::new(2.0, -0.8, 0.4);
        for t in 0..7 {
            assert_eq!(p.action_at(&params, t), Action::new(0.25, -0.1, 0.0));
        }
        assert_eq!(p.action_at(&params, 7), Action::new(0.25, -0.1, 0.4));
    }

    #[test]
    fn arc_spreads_translation_and_rotation_over_every_step() {
        let f = Fsq::default_levels();
        let eight = CemConfig {
            horizon: 8,
            ..CemConfig::closed_loop(8)
        };
        let p = CemPlanner::<80, 8>::new(eight, f).unwrap();
        let mut params = [Action::STOP; 8];
        params[0] = Action::new(2.0, -0.8, 1.6);
        for t in 0..8 {
            assert_eq!(p.action_at(&params, t), Action::new(0.25, -0.1, 0.2));
        }
        // The whole plan may turn up to H times one step's limit.
        let b = p.param_bounds();
        assert_eq!(b.max.dyaw_rad, 8.0 * ActionBounds::ROBOT.max.dyaw_rad);
        assert_eq!(b.min.dyaw_rad, 8.0 * ActionBounds::ROBOT.min.dyaw_rad);
    }

    #[test]
    fn parametrisation_names_round_trip() {
        for p in Parametrisation::ALL {
            assert_eq!(p.name().parse::<Parametrisation>(), Ok(p));
        }
        assert_eq!(
            "curve".parse::<Parametrisation>(),
            Err(UnknownParametrisation)
        );
    }

    #[test]
    fn rollout_names_round_trip_and_the_closed_loop_jumps_two_steps() {
        for r in [Rollout::Steps, Rollout::Jump] {
            assert_eq!(r.name().parse::<Rollout>(), Ok(r));
        }
        assert_eq!("leap".parse::<Rollout>(), Err(UnknownRollout));
        assert_eq!(CemConfig::nwm(8).rollout, Rollout::Steps);
        let c = CemConfig::closed_loop(8);
        assert_eq!((c.rollout, c.horizon), (Rollout::Jump, 2));
        // One MaskGIT pass per rollout: 80 × 3 × 4 sample-calls, against the paper's 80 × 3 × 8 × 4.
        assert_eq!(c.sample_calls(), 80 * 3 * 4);
        assert_eq!(CemConfig::nwm(8).sample_calls(), 80 * 3 * 8 * 4);
    }

    #[test]
    fn scored_frames_names_round_trip() {
        for f in [ScoredFrames::Final, ScoredFrames::Closest] {
            assert_eq!(f.name().parse::<ScoredFrames>(), Ok(f));
        }
        assert_eq!("last".parse::<ScoredFrames>(), Err(UnknownScoredFrames));
        assert_eq!(CemConfig::nwm(8).scored_frames, ScoredFrames::Final);
        assert_eq!(CemConfig::closed_loop(8).scored_frames, ScoredFrames::Final);
    }

    #[test]
    fn plan_with_cost_minimises_the_callers_cost_and_passes_its_error_on() {
        let mut c = CemConfig::nwm(8);
        c.iterations = 3;
        let mut p = CemPlanner::<80, 8>::new(c, Fsq::default_levels()).unwrap();
        // Distance of the plan's total translation (start frame) from (1.5 m, -0.5 m).
        let dist = |acts: &[Action]| {
            let (x, y) = acts
                .iter()
                .fold((0.0f32, 0.0f32), |(x, y), a| (x + a.dx_m, y + a.dy_m));
            libm::sqrtf((x - 1.5) * (x - 1.5) + (y + 0.5) * (y + 0.5))
        };
        let plan = p.plan_with_cost(7, |a| Ok::<f32, ()>(dist(a))).unwrap();
        assert_eq!(plan.model_calls, 0);
        assert_eq!(plan.actions().len(), 8);
        assert_eq!(plan.cost, dist(plan.actions()));
        assert!(plan.cost < 0.1, "cost {}", plan.cost);
        // The initial mean (1 m, 0) is 0.71 m away: the search did the work.
        assert!(dist(&[Action::new(1.0, 0.0, 0.0)]) > 0.7);
        assert_eq!(p.plan_with_cost(7, |a| Ok::<f32, ()>(dist(a))), Ok(plan));
        let mut calls = 0;
        let failed = p.plan_with_cost(7, |_| {
            calls += 1;
            if calls == 10 {
                Err("simulator failed")
            } else {
                Ok(0.0)
            }
        });
        assert_eq!(failed, Err("simulator failed"));
        assert_eq!(calls, 10);
    }
}
