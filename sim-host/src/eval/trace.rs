//! Per-tick traces of closed-loop episodes, for finding where lost episodes go wrong: at every
//! pose the robot stood at, where the goal truly lay from it, where the goal locator put it
//! from that pose's view, and how far the view's tokens were from the goal's.
//!
//! A trace is computed after an episode from the poses it executed: each pose is rendered and
//! encoded again, as the camera did, and the locator (when given) reads that view and the
//! goal's, as the planner node does at a plan (its newest observation is that view). Nothing
//! in the episode changes; `plan8-sim eval --trace FILE` writes one JSON line per tick, with
//! the view's and the goal's tokens.

use std::io::Write;
use std::path::Path;

use plan8_core::LatentCost;
use plan8_onnx::{Encoder, OnnxGoalLocator};
use serde::Serialize;

use crate::camera::{EpisodeOutcome, FrameTokenizer};
use crate::error::{Result, SimError};
use crate::render::Renderer;
use crate::world::{Pose, World};

/// One tick of an episode: the robot at `pose`, before the tick's action.
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct TickRecord {
    /// World seed.
    pub world_seed: u64,
    /// Episode index within the world.
    pub index: u32,
    /// Steps executed before this pose (0: the start).
    pub step: u32,
    /// The robot's pose in the world, `[x m, y m, yaw rad]`.
    pub pose: [f32; 3],
    /// The goal's pose in the robot frame of `pose`, `[x m ahead, y m left, yaw rad]`.
    pub goal: [f32; 3],
    /// Where the goal locator put the goal from this pose's view, in the same frame; `None`
    /// without a locator.
    pub located: Option<[f32; 3]>,
    /// The latent cost of this pose's view against the goal's (the scan's and planner's cost).
    pub cost: f32,
    /// The action executed from this pose (`[dx m, dy m, dyaw rad]` in its robot frame, from the
    /// executed poses; a collision shortens it); `None` at the episode's last pose.
    pub moved: Option<[f32; 3]>,
    /// Whether the episode reached its goal.
    pub success: bool,
    /// This pose's view's tokens, as the camera sent them (with `goal_tokens` and `goal`, a
    /// goal locator's training row from the planner's own episodes).
    pub tokens: Vec<u16>,
    /// The goal's tokens.
    pub goal_tokens: Vec<u16>,
}

/// What a trace reads views with.
pub struct Tracer {
    renderer: Renderer,
    encoder: Encoder,
    locator: Option<OnnxGoalLocator>,
    cost: LatentCost,
    tokens: Vec<u16>,
    goal: Vec<u16>,
}

impl Tracer {
    /// A tracer rendering with `renderer`, encoding with `encoder`, locating with `locator` and
    /// scoring views with `cost`.
    pub fn new(
        renderer: Renderer,
        encoder: Encoder,
        locator: Option<OnnxGoalLocator>,
        cost: LatentCost,
    ) -> Self {
        Self {
            renderer,
            encoder,
            locator,
            cost,
            tokens: Vec::new(),
            goal: Vec::new(),
        }
    }

    /// The ticks of `out`, an episode in `world`.
    pub fn episode(&mut self, world: &World, out: &EpisodeOutcome) -> Result<Vec<TickRecord>> {
        let goal = out.spec.goal;
        self.encode(world, goal)?;
        self.goal = std::mem::take(&mut self.tokens);
        let mut ticks = Vec::with_capacity(out.executed.len());
        for (step, &pose) in out.executed.iter().enumerate() {
            self.encode(world, pose)?;
            let fsq = self.encoder.fsq();
            let cost = self
                .cost
                .frame_distance(&fsq, &self.tokens, &self.goal)
                .map_err(SimError::from)?;
            let located = self
                .locator
                .as_ref()
                .and_then(|l| l.locate(&self.tokens, &self.goal))
                .map(|a| [a.dx_m, a.dy_m, a.dyaw_rad]);
            let moved = out
                .executed
                .get(step + 1)
                .map(|next| next.relative_to(pose).to_array());
            ticks.push(TickRecord {
                world_seed: out.spec.world_seed,
                index: out.spec.index,
                step: u32::try_from(step).unwrap_or(u32::MAX),
                pose: pose.to_array(),
                goal: goal.relative_to(pose).to_array(),
                located,
                cost,
                moved,
                success: out.success,
                tokens: self.tokens.clone(),
                goal_tokens: self.goal.clone(),
            });
        }
        Ok(ticks)
    }

    fn encode(&mut self, world: &World, pose: Pose) -> Result<()> {
        let frame = self.renderer.render(world, pose)?;
        self.encoder.tokenize(&frame.into_bytes(), &mut self.tokens)
    }
}

/// Writes `ticks` to `out` (the file at `path`), one JSON object a line.
pub fn write_lines(out: &mut impl Write, path: &Path, ticks: &[TickRecord]) -> Result<()> {
    for t in ticks {
        serde_json::to_writer(&mut *out, t).map_err(|source| SimError::Json {
            path: path.to_path_buf(),
            source,
        })?;
        out.write_all(b"\n").map_err(|e| SimError::io(path, e))?;
    }
    Ok(())
}
