//! The CEM's configuration: the candidate parametrisations (with their command-line names),
//! the paper's and plan8's presets, and the checks a configuration must pass before a planner
//! takes it.

use crate::action::{Action, ActionBounds};
use crate::cost::LatentCost;
use crate::maskgit::MaskGitConfig;

/// How a candidate is turned into an action sequence.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum Parametrisation {
    /// `(u_x, u_y, φ)`: straight translation spread evenly, rotation at the last step.
    StraightLine,
    /// `(u_x, u_y, φ)`: translation and rotation both spread evenly over the steps.
    Arc,
    /// One action per step.
    PerStep {
        /// Start the next plan's mean from this plan's elite mean shifted by one step.
        warm_start: bool,
    },
}

impl Parametrisation {
    /// Every parametrisation, in the order of [`Parametrisation::name`]'s list.
    pub const ALL: [Parametrisation; 4] = [
        Parametrisation::StraightLine,
        Parametrisation::Arc,
        Parametrisation::PerStep { warm_start: false },
        Parametrisation::PerStep { warm_start: true },
    ];

    /// The command-line name: `straight`, `arc`, `per-step` or `per-step-warm`.
    pub const fn name(self) -> &'static str {
        match self {
            Parametrisation::StraightLine => "straight",
            Parametrisation::Arc => "arc",
            Parametrisation::PerStep { warm_start: false } => "per-step",
            Parametrisation::PerStep { warm_start: true } => "per-step-warm",
        }
    }
}

/// Which predicted frames of a rollout are scored against the goal.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum ScoredFrames {
    /// The last frame of the horizon (the paper's protocol).
    Final,
    /// The frame of the horizon closest to the goal: the lowest cost over every predicted
    /// frame, so that a candidate passing the goal before the horizon's end scores there.
    Closest,
    /// The last frame of the horizon, scored by its expected latent L1 cost under the world
    /// model's distribution instead of by one sampled frame: the last step makes one call with
    /// every target masked in place of MaskGIT's `S`, and each token's per-dimension softmax is
    /// scored against the goal ([`GoalCodes::expected_l1_cost`](crate::cost::GoalCodes::expected_l1_cost)).
    /// L1 only: a configuration with [`LatentCost::L2`] is refused.
    Expected,
}

impl ScoredFrames {
    /// The command-line name: `final` or `closest`.
    pub const fn name(self) -> &'static str {
        match self {
            ScoredFrames::Final => "final",
            ScoredFrames::Closest => "closest",
            ScoredFrames::Expected => "expected",
        }
    }
}

/// A name that is not `final`, `closest` or `expected`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct UnknownScoredFrames;

impl core::fmt::Display for UnknownScoredFrames {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str("unknown scored frames; expected final, closest or expected")
    }
}

#[cfg(feature = "std")]
impl std::error::Error for UnknownScoredFrames {}

impl core::str::FromStr for ScoredFrames {
    type Err = UnknownScoredFrames;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        [
            ScoredFrames::Final,
            ScoredFrames::Closest,
            ScoredFrames::Expected,
        ]
        .into_iter()
        .find(|f| f.name() == s)
        .ok_or(UnknownScoredFrames)
    }
}

/// A name that is not one of [`Parametrisation::name`]'s.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct UnknownParametrisation;

impl core::fmt::Display for UnknownParametrisation {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str("unknown parametrisation; expected straight, arc, per-step or per-step-warm")
    }
}

#[cfg(feature = "std")]
impl std::error::Error for UnknownParametrisation {}

impl core::str::FromStr for Parametrisation {
    type Err = UnknownParametrisation;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Self::ALL
            .into_iter()
            .find(|p| p.name() == s)
            .ok_or(UnknownParametrisation)
    }
}

/// How a candidate's rollout predicts the frame it is scored on.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum Rollout {
    /// One world-model step per action, each predicted frame sliding into the history (the
    /// paper's autoregressive rollout: `horizon × S` sample-calls per rollout).
    Steps,
    /// One prediction per rollout: the candidate's `horizon` actions composed into one
    /// displacement ([`Action::then`]) and the frame that far ahead predicted from the
    /// observed history (`S` sample-calls). For world models trained on such jumps (their
    /// file's `plan8.jump_steps`, at least the horizon); a one-step model gives nonsense here.
    Jump,
}

impl Rollout {
    /// The command-line name: `steps` or `jump`.
    pub const fn name(self) -> &'static str {
        match self {
            Rollout::Steps => "steps",
            Rollout::Jump => "jump",
        }
    }
}

/// A name that is not `steps` or `jump`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct UnknownRollout;

impl core::fmt::Display for UnknownRollout {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str("unknown rollout; expected steps or jump")
    }
}

#[cfg(feature = "std")]
impl std::error::Error for UnknownRollout {}

impl core::str::FromStr for Rollout {
    type Err = UnknownRollout;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        [Rollout::Steps, Rollout::Jump]
            .into_iter()
            .find(|r| r.name() == s)
            .ok_or(UnknownRollout)
    }
}

/// Parameters of a plan.
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct CemConfig {
    /// Candidates per iteration (80).
    pub population: usize,
    /// Candidates kept to refit the Gaussian (5).
    pub elites: usize,
    /// CEM iterations (1).
    pub iterations: usize,
    /// Stochastic rollouts per candidate whose costs are averaged (3).
    pub rollouts: usize,
    /// Steps per plan, 0.25 s each (8).
    pub horizon: usize,
    /// Candidate parametrisation.
    pub parametrisation: Parametrisation,
    /// Initial mean: of `(u_x, u_y, φ)` for a straight line (metres over the whole plan,
    /// radians), of every step's action for per-step plans.
    pub init_mean: Action,
    /// Initial standard deviation, same units as `init_mean`.
    pub init_std: Action,
    /// Floor under the refitted standard deviation.
    pub min_std: Action,
    /// Limits of one step's action; candidates are clamped so that every step obeys them.
    pub bounds: ActionBounds,
    /// Latent cost between a predicted frame and the goal.
    pub cost: LatentCost,
    /// Which predicted frames the cost scores: the final one (the paper's), the closest, or the
    /// final one's expected cost.
    pub scored_frames: ScoredFrames,
    /// How a rollout predicts its scored frame: step by step (the paper's) or in one jump.
    pub rollout: Rollout,
    /// MaskGIT sampler of every world-model step.
    pub maskgit: MaskGitConfig,
    /// Closed-loop MPC warm start: each plan starts from the previous plan's refitted
    /// Gaussian, shifted by one step (per-step plans; a straight line or an arc keeps its
    /// parameters, which describe every step alike), so that iterations accumulate across
    /// ticks. [`CemPlanner::reset`](super::CemPlanner::reset) forgets it. `PerStep { warm_start: true }` warm-starts
    /// its mean whatever this says.
    pub warm_start: bool,
    /// Floor under a warm-started standard deviation, as a fraction of `init_std` (0..=1):
    /// 1 keeps the initial spread and warm-starts only the mean; smaller values let the
    /// search narrow across ticks.
    pub warm_std_floor: f32,
    /// Centre a plan's first Gaussian on where the world model's goal locator says the goal is
    /// ([`WorldModel::locate_goal`](crate::world_model::WorldModel::locate_goal)), with this
    /// standard deviation (the parameters' units), instead of `init_mean` / `init_std`: the mean
    /// is the candidate whose end pose is closest to the located goal
    /// ([`crate::locate::best_towards`]). Straight-line and arc parametrisations only; a plan
    /// warm-started from the previous one, or a model without a locator, keeps `init_*`.
    /// `None`: no prior (the paper's search).
    pub goal_prior: Option<Action>,
    /// The goal prior applies only while the locator puts the goal at most this far away
    /// (metres; its errors grow with the distance); farther, the plan keeps `init_*`.
    /// Infinity: always.
    pub goal_prior_max_distance_m: f32,
}

impl CemConfig {
    /// The NWM/CompACT protocol for frames of `tokens` tokens: population 80, top-5, one
    /// iteration, 3 rollouts per candidate, horizon 8, straight line, latent L1, and the
    /// paper's MaskGIT steps. The initial Gaussian covers the robot's reach over 2 s:
    /// mean (1 m, 0, 0), std (1.5 m, 1 m, 0.3 rad).
    pub const fn nwm(tokens: usize) -> Self {
        Self {
            population: 80,
            elites: 5,
            iterations: 1,
            rollouts: 3,
            horizon: 8,
            parametrisation: Parametrisation::StraightLine,
            init_mean: Action::new(1.0, 0.0, 0.0),
            init_std: Action::new(1.5, 1.0, 0.3),
            min_std: Action::new(0.01, 0.01, 0.01),
            bounds: ActionBounds::ROBOT,
            cost: LatentCost::L1,
            scored_frames: ScoredFrames::Final,
            rollout: Rollout::Steps,
            maskgit: MaskGitConfig::paper(tokens),
            warm_start: false,
            warm_std_floor: 1.0,
            goal_prior: None,
            goal_prior_max_distance_m: f32::INFINITY,
        }
    }

    /// World-model calls one plan makes: `iterations × population × rollouts × horizon × S`
    /// sample-calls, issued in batches (with [`ScoredFrames::Expected`], the last step's `S`
    /// is 1; with [`Rollout::Jump`], the horizon counts as one step).
    pub fn sample_calls(&self) -> usize {
        let steps = usize::from(self.maskgit.steps);
        let horizon = match self.rollout {
            Rollout::Steps => self.horizon,
            Rollout::Jump => self.horizon.min(1),
        };
        let per_rollout = match self.scored_frames {
            ScoredFrames::Expected => horizon.saturating_sub(1) * steps + 1,
            ScoredFrames::Final | ScoredFrames::Closest => horizon * steps,
        };
        self.iterations * self.population * self.rollouts * per_rollout
    }

    /// plan8's closed-loop MPC configuration: [`CemConfig::nwm`] with the [`Parametrisation::Arc`]
    /// parametrisation, so that the executed first step of every plan turns, a rotation
    /// spread of 1.5 rad over the plan (mean (1 m, 0, 0), std (1.5 m, 1 m, 1.5 rad)), a
    /// horizon of 2 steps (0.5 s) instead of 8, and [`Rollout::Jump`]: each rollout predicts
    /// its final frame in one step from the arc's whole displacement, `S` sample-calls instead
    /// of `horizon × S`. The jump needs a world model trained for jumps; hosts that load a
    /// model choose with its metadata (`plan8_onnx::ModelInfo::rollout_for`) and fall back to
    /// [`Rollout::Steps`] for a one-step model. The short horizon is what measured best in
    /// closed loop (docs/results.md: horizons 1 to 8 on the same episodes); the plan's whole
    /// spread now falls on 2 steps, so most candidates move at the robot's bounds.
    ///
    /// With a world model that carries a goal locator ([`WorldModel::locate_goal`](crate::world_model::WorldModel::locate_goal)),
    /// the goal prior is on ([`CemConfig::goal_prior`], spread 0.001 in every component, at any
    /// located distance): every candidate is then, within a millimetre, the arc that ends
    /// closest to where the locator puts the goal, so the locator chooses the plan and the world
    /// model's ranking changes nothing measurable. Wider spreads, which let the world model
    /// choose among the candidates near that arc, measured worse (docs/results.md, session 29).
    /// A model without a locator plans as before.
    pub const fn closed_loop(tokens: usize) -> Self {
        let mut c = Self::nwm(tokens);
        c.parametrisation = Parametrisation::Arc;
        c.init_std = Action::new(1.5, 1.0, 1.5);
        c.horizon = 2;
        c.rollout = Rollout::Jump;
        c.goal_prior = Some(Action::new(0.001, 0.001, 0.001));
        c
    }

    /// Number of Gaussian parameter vectors: 1 for a straight line or an arc, `horizon` per step.
    pub(crate) fn params_len(&self) -> usize {
        match self.parametrisation {
            Parametrisation::StraightLine | Parametrisation::Arc => 1,
            Parametrisation::PerStep { .. } => self.horizon,
        }
    }
}

/// Why a configuration was refused.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum CemConfigError {
    /// `population` was 0 or above the planner's capacity `POP`.
    Population {
        /// Requested population.
        found: usize,
        /// Capacity.
        capacity: usize,
    },
    /// `elites` was 0 or above the population.
    Elites {
        /// Requested elites.
        found: usize,
        /// Population.
        population: usize,
    },
    /// `horizon` was 0 or above the planner's capacity `H`.
    Horizon {
        /// Requested horizon.
        found: usize,
        /// Capacity.
        capacity: usize,
    },
    /// `iterations`, `rollouts` or MaskGIT `steps` was 0.
    ZeroCount,
    /// A mean, deviation or bound was not finite, a deviation was negative, or a bound's
    /// minimum exceeded its maximum.
    BadDistribution,
    /// More than 65,535 rollouts per iteration.
    TooManyRollouts,
    /// [`ScoredFrames::Expected`] with a cost other than [`LatentCost::L1`].
    ExpectedNeedsL1,
}

impl core::fmt::Display for CemConfigError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            CemConfigError::Population { found, capacity } => write!(
                f,
                "population {found}: must be 1 to the planner's capacity {capacity}"
            ),
            CemConfigError::Elites { found, population } => write!(
                f,
                "elites {found}: must be 1 to the population {population}"
            ),
            CemConfigError::Horizon { found, capacity } => write!(
                f,
                "horizon {found}: must be 1 to the planner's capacity {capacity}"
            ),
            CemConfigError::ZeroCount => {
                f.write_str("iterations, rollouts and MaskGIT steps must be at least 1")
            }
            CemConfigError::BadDistribution => f.write_str(
                "the initial mean, spread or action bounds are not finite, a spread is negative, \
                 or a bound's minimum exceeds its maximum",
            ),
            CemConfigError::TooManyRollouts => {
                f.write_str("more than 65,535 rollouts per iteration")
            }
            CemConfigError::ExpectedNeedsL1 => {
                f.write_str("the expected-cost scoring is defined for the latent L1 cost only")
            }
        }
    }
}

#[cfg(feature = "std")]
impl std::error::Error for CemConfigError {}

/// Checks `c` against the planner's capacities (`pop_cap` candidates, `h_cap` steps).
pub(crate) fn validate(c: &CemConfig, pop_cap: usize, h_cap: usize) -> Result<(), CemConfigError> {
    if c.population == 0 || c.population > pop_cap {
        return Err(CemConfigError::Population {
            found: c.population,
            capacity: pop_cap,
        });
    }
    if c.elites == 0 || c.elites > c.population {
        return Err(CemConfigError::Elites {
            found: c.elites,
            population: c.population,
        });
    }
    if c.horizon == 0 || c.horizon > h_cap {
        return Err(CemConfigError::Horizon {
            found: c.horizon,
            capacity: h_cap,
        });
    }
    if c.iterations == 0 || c.rollouts == 0 || c.maskgit.steps == 0 {
        return Err(CemConfigError::ZeroCount);
    }
    if c.population * c.rollouts > usize::from(u16::MAX) {
        return Err(CemConfigError::TooManyRollouts);
    }
    if c.scored_frames == ScoredFrames::Expected && c.cost != LatentCost::L1 {
        return Err(CemConfigError::ExpectedNeedsL1);
    }
    let finite = |a: Action| a.is_finite();
    let nonneg = |a: Action| a.dx_m >= 0.0 && a.dy_m >= 0.0 && a.dyaw_rad >= 0.0;
    let ordered = |b: ActionBounds| {
        b.min.dx_m <= b.max.dx_m && b.min.dy_m <= b.max.dy_m && b.min.dyaw_rad <= b.max.dyaw_rad
    };
    let ok = finite(c.init_mean)
        && finite(c.init_std)
        && finite(c.min_std)
        && nonneg(c.init_std)
        && nonneg(c.min_std)
        && finite(c.bounds.min)
        && finite(c.bounds.max)
        && ordered(c.bounds)
        && (0.0..=1.0).contains(&c.warm_std_floor)
        && c.goal_prior.is_none_or(|p| finite(p) && nonneg(p))
        && !c.goal_prior_max_distance_m.is_nan()
        && c.maskgit.temperature.is_finite()
        && c.maskgit.gumbel_scale.is_finite()
        && (0.0..=1.0).contains(&c.maskgit.history_mask_ratio);
    if ok {
        Ok(())
    } else {
        Err(CemConfigError::BadDistribution)
    }
}
