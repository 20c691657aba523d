//! Closed-loop planners on oracle dynamics, for the decomposition of `plan8-sim eval`.
//!
//! The same CEM as the planner node (same configuration, same seed at the same tick, so the
//! same first-iteration candidates), but each candidate's actions are simulated in the true
//! world from the true pose (collisions included) instead of rolled out through the world
//! model, and its final state is scored against the goal by one of three costs:
//!
//! - [`CostKind::Tokens`]: the final frame is rendered and encoded, and its tokens are scored
//!   with the configured latent cost against the goal frame's tokens (what the world model
//!   would have to predict, made exact);
//! - [`CostKind::Pixels`]: mean absolute difference of the rendered final frame and the goal
//!   frame (raw RGB, 0–255);
//! - [`CostKind::Pose`]: the true final pose's distance to the goal pose,
//!   `‖Δposition‖ + 0.5 m/rad · |Δyaw|` (the best this search can do);
//! - [`CostKind::Learned`]: the final frame's tokens, as for the token cost, scored by a
//!   learned embedding's L1 distance to the goal's ([`crate::eval::learned_cost`]).
//!
//! With model dynamics and the token cost (the deployed planner) the rows of the
//! decomposition tell whether a miss comes from the world model, the tokens or the search.

use std::path::Path;
use std::str::FromStr;

use plan8_core::profile::{WIDE_POPULATION, WidePlanner};
use plan8_core::{Action, CemConfig, Fsq, GoalCodes, TokenFrame};
use plan8_onnx::Encoder;
use serde::Serialize;

use crate::camera::LocalPlanner;
use crate::episode::{position_error_m, yaw_error_rad};
use crate::error::{Result, SimError};
use crate::eval::candidates::CandidateLog;
use crate::eval::learned_cost::LearnedCost;
use crate::frame::Frame;
use crate::render::Renderer;
use crate::robot::Robot;
use crate::world::Pose;
use crate::world::World;

/// Metres of position error that one radian of heading error counts as in the pose cost.
pub const POSE_COST_M_PER_RAD: f32 = 0.5;

/// What predicts a candidate's outcome.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Dynamics {
    /// The world model, over the link (the deployed planner).
    Model,
    /// The simulator itself: each candidate is executed in the true world.
    Oracle,
}

/// How a candidate's final state is scored against the goal.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum CostKind {
    /// Latent cost of the final frame's tokens against the goal's tokens.
    Tokens,
    /// Mean absolute RGB difference of the final frame and the goal frame.
    Pixels,
    /// Distance of the final pose to the goal pose.
    Pose,
    /// A learned embedding's L1 distance between the final frame's tokens and the goal's.
    Learned,
}

impl Dynamics {
    /// The command-line name.
    pub const fn name(self) -> &'static str {
        match self {
            Dynamics::Model => "model",
            Dynamics::Oracle => "oracle",
        }
    }
}

impl CostKind {
    /// The command-line name.
    pub const fn name(self) -> &'static str {
        match self {
            CostKind::Tokens => "tokens",
            CostKind::Pixels => "pixels",
            CostKind::Pose => "pose",
            CostKind::Learned => "learned",
        }
    }
}

impl FromStr for Dynamics {
    type Err = String;
    fn from_str(s: &str) -> std::result::Result<Self, String> {
        match s {
            "model" => Ok(Dynamics::Model),
            "oracle" => Ok(Dynamics::Oracle),
            _ => Err(format!("dynamics `{s}`: expected model or oracle")),
        }
    }
}

impl FromStr for CostKind {
    type Err = String;
    fn from_str(s: &str) -> std::result::Result<Self, String> {
        match s {
            "tokens" => Ok(CostKind::Tokens),
            "pixels" => Ok(CostKind::Pixels),
            "pose" => Ok(CostKind::Pose),
            "learned" => Ok(CostKind::Learned),
            _ => Err(format!(
                "cost `{s}`: expected tokens, pixels, pose or learned"
            )),
        }
    }
}

/// The goal as each cost sees it.
enum GoalView<const N: usize> {
    None,
    Frame(Frame),
    Codes(GoalCodes<N>),
    Embedding(Vec<f32>),
}

/// The pose cost of ending at `end` for `goal`: `‖Δposition‖ + 0.5 m/rad · |Δyaw|`.
pub(crate) fn pose_cost(end: Pose, goal: Pose) -> f32 {
    position_error_m(end, goal) + POSE_COST_M_PER_RAD * yaw_error_rad(end, goal)
}

/// The error of a learned-cost scorer built without its cost file.
fn no_learned_cost() -> SimError {
    SimError::InvalidConfig("the learned cost needs its cost file (--cost-model)".into())
}

/// Executes each candidate's first `horizon` actions in the true world from `pose` (collisions
/// included) and writes where each ends into `ends` (cleared first).
pub(crate) fn execute<A: AsRef<[Action]>>(
    world: &World,
    pose: Pose,
    candidates: impl IntoIterator<Item = A>,
    horizon: usize,
    ends: &mut Vec<Pose>,
) -> Result<()> {
    ends.clear();
    for acts in candidates {
        let mut robot = Robot::new(world, pose)?;
        for a in acts.as_ref().iter().take(horizon) {
            robot.step(world, *a);
        }
        ends.push(robot.pose());
    }
    Ok(())
}

/// The exact tokens of the frames seen at a batch of poses: rendered, then encoded in one
/// encoder call (the token and learned costs of oracle dynamics, and the ranking audit's).
pub(crate) struct EndTokens {
    /// Renders the frames.
    pub(crate) renderer: Renderer,
    /// Encodes them.
    pub(crate) encoder: Encoder,
    /// The last batch's frames, poses × frame bytes.
    frames: Vec<u8>,
    /// Their tokens, poses × tokens per frame.
    tokens: Vec<u16>,
}

impl EndTokens {
    /// Renders with `renderer` and encodes with `encoder`.
    pub(crate) fn new(renderer: Renderer, encoder: Encoder) -> Self {
        Self {
            renderer,
            encoder,
            frames: Vec::new(),
            tokens: Vec::new(),
        }
    }

    /// The tokens of the frames seen at `ends`, `N` per pose in their order.
    pub(crate) fn encode<const N: usize>(
        &mut self,
        world: &World,
        ends: &[Pose],
    ) -> Result<&[u16]> {
        let fb = self.renderer.config().frame_bytes();
        self.frames.resize(ends.len() * fb, 0);
        for (&end, frame) in ends.iter().zip(self.frames.chunks_exact_mut(fb)) {
            self.renderer.render_into(world, end, frame)?;
        }
        self.tokens.resize(ends.len() * N, 0);
        self.encoder
            .encode(&self.frames, ends.len(), &mut self.tokens)
            .map_err(SimError::from)?;
        Ok(&self.tokens)
    }
}

/// The latent cost against `codes` of each frame of `tokens` (`N` per frame), into `costs`.
pub(crate) fn token_costs<const N: usize>(
    codes: &GoalCodes<N>,
    tokens: &[u16],
    costs: &mut [f32],
) -> Result<()> {
    for (c, t) in costs.iter_mut().zip(tokens.chunks_exact(N)) {
        let mut frame = [0u16; N];
        frame.copy_from_slice(t);
        *c = codes.frame_cost(&frame).map_err(SimError::from)?;
    }
    Ok(())
}

/// Scores final poses against the goal.
struct Scorer<const N: usize> {
    kind: CostKind,
    latent: plan8_core::LatentCost,
    /// The renderer and encoder, and a whole iteration's final frames and their tokens.
    end: EndTokens,
    fsq: Fsq,
    goal: Pose,
    view: GoalView<N>,
    frame: Vec<u8>,
    /// The learned cost (`CostKind::Learned` only) and one frame's embedding.
    learned: Option<LearnedCost>,
    embedding: Vec<f32>,
    /// The goal frame's tokens (token and learned costs).
    goal_tokens: Vec<u16>,
    /// Every plan's comparisons, when they are recorded (token cost).
    record: Option<CandidateLog>,
    /// Scratch: the candidates' pose distances, for the record.
    distances: Vec<f32>,
}

impl<const N: usize> Scorer<N> {
    /// The tokens of the frame in `self.frame`.
    fn encode_frame(&mut self) -> Result<[u16; N]> {
        let mut t = [0u16; N];
        self.end
            .encoder
            .encode(&self.frame, 1, &mut t)
            .map_err(SimError::from)?;
        Ok(t)
    }

    fn set_goal(&mut self, world: &World, goal: Pose) -> Result<()> {
        self.goal = goal;
        self.view = match self.kind {
            CostKind::Pose => GoalView::None,
            CostKind::Pixels => GoalView::Frame(self.end.renderer.render(world, goal)?),
            CostKind::Tokens => {
                self.end
                    .renderer
                    .render_into(world, goal, &mut self.frame)?;
                let tokens = TokenFrame::new(self.encode_frame()?);
                self.goal_tokens = tokens.tokens.to_vec();
                GoalView::Codes(
                    GoalCodes::new(&self.fsq, self.latent, &tokens.tokens)
                        .map_err(SimError::from)?,
                )
            }
            CostKind::Learned => {
                self.end
                    .renderer
                    .render_into(world, goal, &mut self.frame)?;
                let tokens = self.encode_frame()?;
                let learned = self.learned.as_mut().ok_or_else(no_learned_cost)?;
                let mut e = vec![0.0; learned.dim()];
                learned.embed(&tokens, &mut e).map_err(SimError::Model)?;
                GoalView::Embedding(e)
            }
        };
        Ok(())
    }

    /// The costs of ending at `ends`, into `costs`; the token cost encodes them all in one
    /// encoder call.
    fn costs_of(&mut self, world: &World, ends: &[Pose], costs: &mut [f32]) -> Result<()> {
        let no_goal = || SimError::InvalidConfig("the oracle planner has no goal".into());
        match self.kind {
            CostKind::Pose => {
                for (c, &end) in costs.iter_mut().zip(ends) {
                    *c = pose_cost(end, self.goal);
                }
            }
            CostKind::Pixels => {
                let GoalView::Frame(goal) = &self.view else {
                    return Err(no_goal());
                };
                for (c, &end) in costs.iter_mut().zip(ends) {
                    *c = self.end.renderer.render(world, end)?.mean_abs_diff(goal)? as f32;
                }
            }
            CostKind::Tokens | CostKind::Learned => {
                let tokens = self.end.encode::<N>(world, ends)?;
                match (&self.view, self.learned.as_mut()) {
                    (GoalView::Codes(codes), _) => {
                        token_costs(codes, tokens, costs)?;
                        if let Some(log) = self.record.as_mut() {
                            self.distances.clear();
                            self.distances
                                .extend(ends.iter().map(|&end| pose_cost(end, self.goal)));
                            log.push(&self.goal_tokens, tokens, &self.distances)?;
                        }
                    }
                    (GoalView::Embedding(goal), Some(learned)) => {
                        self.embedding.resize(goal.len(), 0.0);
                        for (c, t) in costs.iter_mut().zip(tokens.chunks_exact(N)) {
                            learned
                                .embed(t, &mut self.embedding)
                                .map_err(SimError::Model)?;
                            *c = LearnedCost::distance(&self.embedding, goal);
                        }
                    }
                    _ => return Err(no_goal()),
                }
            }
        }
        Ok(())
    }
}

/// A CEM planner on oracle dynamics with `N`-token frames (see the module docs).
pub struct OraclePlanner<const N: usize> {
    cem: WidePlanner,
    scorer: Scorer<N>,
}

impl<const N: usize> OraclePlanner<N> {
    /// A planner with `cem` scoring by `kind`; `encoder` makes the tokens of the token and
    /// learned costs (of frames rendered by `renderer`) and must make `N` tokens per frame;
    /// `learned` is the learned cost's file (read only for `CostKind::Learned`, which needs
    /// it).
    pub fn new(
        cem: CemConfig,
        kind: CostKind,
        renderer: Renderer,
        encoder: Encoder,
        learned: Option<&Path>,
    ) -> Result<Self> {
        let info = encoder.info().clone();
        if info.tokens != N {
            return Err(SimError::Model(format!(
                "the encoder makes {} tokens per frame, the oracle planner was built for {N}",
                info.tokens
            )));
        }
        let planner = WidePlanner::new(cem, info.fsq)?;
        let learned = match (kind, learned) {
            (CostKind::Learned, Some(path)) => {
                Some(LearnedCost::load(path, info.tokenizer_id, N, info.fsq)?)
            }
            (CostKind::Learned, None) => return Err(no_learned_cost()),
            _ => None,
        };
        Ok(Self {
            cem: planner,
            scorer: Scorer {
                kind,
                latent: cem.cost,
                frame: vec![0; renderer.config().frame_bytes()],
                end: EndTokens::new(renderer, encoder),
                fsq: info.fsq,
                goal: Pose::new(0.0, 0.0, 0.0),
                view: GoalView::None,
                learned,
                embedding: Vec::new(),
                goal_tokens: Vec::new(),
                record: None,
                distances: Vec::new(),
            },
        })
    }

    /// Records every plan's comparisons (goal tokens, candidates' end tokens and pose
    /// distances) into `dir` when the evaluation finishes; token cost only.
    pub fn record_candidates(&mut self, dir: &Path) -> Result<()> {
        if self.scorer.kind != CostKind::Tokens {
            return Err(SimError::InvalidConfig(format!(
                "candidates are recorded with the token cost, not the {} cost",
                self.scorer.kind.name()
            )));
        }
        self.scorer.record = Some(CandidateLog::new(dir, N));
        Ok(())
    }
}

impl<const N: usize> LocalPlanner for OraclePlanner<N> {
    fn set_goal(&mut self, world: &World, goal: Pose) -> Result<()> {
        self.cem.reset();
        self.scorer.set_goal(world, goal)
    }

    fn restart_history(&mut self, _world: &World, _pose: Pose) -> Result<()> {
        // No history on oracle dynamics; the warm start is forgotten, as the node forgets it.
        self.cem.reset();
        Ok(())
    }

    fn finish(&mut self) -> Result<()> {
        match &self.scorer.record {
            Some(log) => log.write(),
            None => Ok(()),
        }
    }

    fn plan(&mut self, world: &World, pose: Pose, seed: u64) -> Result<Vec<Action>> {
        let scorer = &mut self.scorer;
        let mut ends = Vec::with_capacity(WIDE_POPULATION);
        let plan = self
            .cem
            .plan_with_batch_cost(seed, |candidates, horizon, costs| {
                execute(world, pose, candidates, horizon, &mut ends)?;
                scorer.costs_of(world, &ends, costs)
            })?;
        Ok(plan.actions().to_vec())
    }
}
