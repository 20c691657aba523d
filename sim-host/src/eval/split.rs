//! The NWM open-loop evaluation split: (history, start, goal) samples drawn from held-out
//! trajectories, and the scoring of a planned trajectory against the ground truth.
//!
//! A sample of a trajectory with poses `p_0 … p_{T-1}` picks a start index `s` and takes
//! - the **history**: the `history_frames` (τ = 4) frames `s-τ+1 ..= s`, the start frame being
//!   the most recent one (the world model's context ends at the current observation);
//! - the **goal**: frame and pose `s + H`, H = `horizon_steps` = 8 steps (2 s);
//! - the **ground truth**: poses `s ..= s + H` (H + 1 poses) and the H actions between them.
//!
//! A planner returns the H poses it expects to reach after the start, p̂_1 … p̂_H (world frame;
//! see [`crate::Pose::in_world_from`] for plans made in the start frame). ATE is taken over
//! those H poses against `p_{s+1} … p_{s+H}`; RPE over the H one-step displacements of
//! `start, p̂_1 … p̂_H` against the ground truth's (both sequences share the start pose).
//!
//! Which trajectories are "held out" is the caller's choice of world seeds (e.g.
//! [`crate::DEV_SEEDS`] during development); this module treats every seed alike.

use plan8_core::Action;
use serde::{Deserialize, Serialize};
use std::path::Path;

use crate::dataset::{read_manifest, read_trajectory_motion};
use crate::episode::closed_loop_success;
use crate::error::{Result, SimError};
use crate::eval::stats::{ate_m, positions, rpe_m};
use crate::world::Pose;
use plan8_core::rng::{SplitMix64, mix64};

/// How samples are drawn.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct EvalSplitConfig {
    /// Frames of history τ, ending at the start frame (NWM: 4).
    pub history_frames: usize,
    /// Steps from start to goal H (NWM: 8 steps of 0.25 s).
    pub horizon_steps: usize,
    /// Samples drawn per trajectory (fewer when the trajectory is short).
    pub samples_per_trajectory: usize,
    /// Seed of the sampler (which start indices are picked).
    pub sampler_seed: u64,
}

impl Default for EvalSplitConfig {
    /// τ = 4, H = 8, 4 samples per trajectory, sampler seed 0.
    fn default() -> Self {
        Self {
            history_frames: 4,
            horizon_steps: 8,
            samples_per_trajectory: 4,
            sampler_seed: 0,
        }
    }
}

/// The poses and actions of one trajectory, as input to [`sample_split`].
#[derive(Clone, Copy, Debug)]
pub struct TrajectoryMotion<'a> {
    /// Trajectory identifier (as in the dataset manifest).
    pub id: &'a str,
    /// Seed of its world.
    pub world_seed: u64,
    /// `T` poses.
    pub poses: &'a [Pose],
    /// `T - 1` actions.
    pub actions: &'a [Action],
}

/// One open-loop evaluation sample.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EvalSample {
    /// Trajectory identifier.
    pub trajectory_id: String,
    /// Seed of the world (to render or re-simulate it).
    pub world_seed: u64,
    /// Frame indices of the history, oldest first, ending with `start_index`.
    pub history_indices: Vec<usize>,
    /// Index of the start frame and pose.
    pub start_index: usize,
    /// Index of the goal frame and pose (`start_index + horizon`).
    pub goal_index: usize,
    /// Ground-truth poses `start ..= goal` (H + 1, world frame).
    pub ground_truth: Vec<Pose>,
    /// Ground-truth actions between them (H).
    pub ground_truth_actions: Vec<Action>,
}

/// Open-loop errors of one planned trajectory.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct OpenLoopErrors {
    /// Absolute trajectory error in metres.
    pub ate_m: f64,
    /// Relative pose error in metres.
    pub rpe_m: f64,
}

impl EvalSample {
    /// The start pose.
    pub fn start_pose(&self) -> Option<Pose> {
        self.ground_truth.first().copied()
    }

    /// The goal pose.
    pub fn goal_pose(&self) -> Option<Pose> {
        self.ground_truth.last().copied()
    }

    /// Horizon H (number of steps from start to goal).
    pub fn horizon(&self) -> usize {
        self.ground_truth.len().saturating_sub(1)
    }

    /// The ground truth expressed in the start frame (the first pose is the origin).
    pub fn ground_truth_in_start_frame(&self) -> Vec<Pose> {
        let Some(origin) = self.start_pose() else {
            return Vec::new();
        };
        self.ground_truth
            .iter()
            .map(|p| p.relative_to(origin))
            .collect()
    }

    /// Scores a plan: `planned` holds the H poses after the start, in the world frame.
    pub fn evaluate_open_loop(&self, planned: &[Pose]) -> Result<OpenLoopErrors> {
        let Some(start) = self.start_pose() else {
            return Err(SimError::TooFewPoses {
                metric: "open-loop evaluation (ground truth)",
                needed: 2,
                found: 0,
            });
        };
        if planned.len() != self.horizon() {
            return Err(SimError::ShapeMismatch {
                what: "planned trajectory",
                expected: format!("{} poses after the start", self.horizon()),
                found: format!("{} poses", planned.len()),
            });
        }
        let truth = positions(&self.ground_truth);
        let mut estimate = positions(&[start]);
        estimate.extend(positions(planned));
        Ok(OpenLoopErrors {
            ate_m: ate_m(&estimate[1..], &truth[1..])?,
            rpe_m: rpe_m(&estimate, &truth)?,
        })
    }

    /// Closed-loop success of an executed run that ended at `final_pose`.
    pub fn is_success(&self, final_pose: Pose) -> bool {
        self.goal_pose()
            .is_some_and(|g| closed_loop_success(final_pose, g))
    }
}

/// A whole split, as stored in JSON.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EvalSplit {
    /// How it was drawn.
    pub config: EvalSplitConfig,
    /// The samples, in trajectory order then start order.
    pub samples: Vec<EvalSample>,
}

fn fnv1a(s: &str) -> u64 {
    s.bytes().fold(0xcbf2_9ce4_8422_2325, |h, b| {
        (h ^ u64::from(b)).wrapping_mul(0x0100_0000_01b3)
    })
}

/// Draws the samples of `config` from `trajectories`. Deterministic: the picks of a trajectory
/// depend only on the sampler seed and the trajectory's id and world seed.
pub fn sample_split(
    trajectories: &[TrajectoryMotion<'_>],
    config: &EvalSplitConfig,
) -> Result<EvalSplit> {
    if config.history_frames == 0 || config.horizon_steps == 0 {
        return Err(SimError::InvalidConfig(format!(
            "history frames and horizon must be at least 1, got {} and {}",
            config.history_frames, config.horizon_steps
        )));
    }
    let (tau, h) = (config.history_frames, config.horizon_steps);
    let mut samples = Vec::new();
    for traj in trajectories {
        let t = traj.poses.len();
        if traj.actions.len() + 1 != t {
            return Err(SimError::ShapeMismatch {
                what: "trajectory actions",
                expected: format!("{} (one fewer than poses)", t.saturating_sub(1)),
                found: format!("{}", traj.actions.len()),
            });
        }
        if t < tau + h {
            continue;
        }
        // Valid starts: tau-1 ..= t-1-h.
        let mut starts: Vec<usize> = (tau - 1..t - h).collect();
        let k = config.samples_per_trajectory.min(starts.len());
        let mut rng =
            SplitMix64::for_stream(config.sampler_seed, fnv1a(traj.id) ^ mix64(traj.world_seed));
        for i in 0..k {
            let j = i + rng.below((starts.len() - i) as u64) as usize;
            starts.swap(i, j);
        }
        let mut picked = starts[..k].to_vec();
        picked.sort_unstable();
        for s in picked {
            samples.push(EvalSample {
                trajectory_id: traj.id.to_string(),
                world_seed: traj.world_seed,
                history_indices: (s + 1 - tau..=s).collect(),
                start_index: s,
                goal_index: s + h,
                ground_truth: traj.poses[s..=s + h].to_vec(),
                ground_truth_actions: traj.actions[s..s + h].to_vec(),
            });
        }
    }
    Ok(EvalSplit {
        config: *config,
        samples,
    })
}

/// Draws a split from every trajectory of the dataset in `dir` (reads poses and actions only).
pub fn split_from_dataset(dir: &Path, config: &EvalSplitConfig) -> Result<EvalSplit> {
    let manifest = read_manifest(dir)?;
    let mut motions = Vec::with_capacity(manifest.trajectories.len());
    for entry in &manifest.trajectories {
        motions.push((entry, read_trajectory_motion(dir, entry)?));
    }
    let views: Vec<TrajectoryMotion<'_>> = motions
        .iter()
        .map(|(e, (poses, actions))| TrajectoryMotion {
            id: &e.id,
            world_seed: e.world_seed,
            poses,
            actions,
        })
        .collect();
    sample_split(&views, config)
}

impl EvalSplit {
    /// Writes the split as pretty JSON.
    pub fn write_json(&self, path: &Path) -> Result<()> {
        let mut text = serde_json::to_string_pretty(self).map_err(|source| SimError::Json {
            path: path.to_path_buf(),
            source,
        })?;
        text.push('\n');
        std::fs::write(path, text).map_err(|e| SimError::io(path, e))
    }

    /// Reads a split written by [`EvalSplit::write_json`].
    pub fn read_json(path: &Path) -> Result<EvalSplit> {
        let text = std::fs::read_to_string(path).map_err(|e| SimError::io(path, e))?;
        serde_json::from_str(&text).map_err(|source| SimError::Json {
            path: path.to_path_buf(),
            source,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn straight_line(n: usize) -> (Vec<Pose>, Vec<Action>) {
        let poses = (0..n)
            .map(|i| Pose::new(i as f32 * 0.25, 1.0, 0.0))
            .collect();
        let actions = vec![Action::new(0.25, 0.0, 0.0); n - 1];
        (poses, actions)
    }

    #[test]
    fn samples_have_four_history_frames_ending_at_start_and_goal_eight_steps_later() {
        let (poses, actions) = straight_line(40);
        let motion = [TrajectoryMotion {
            id: "a",
            world_seed: 3,
            poses: &poses,
            actions: &actions,
        }];
        let split = sample_split(&motion, &EvalSplitConfig::default()).unwrap();
        assert_eq!(split.samples.len(), 4);
        for s in &split.samples {
            assert_eq!(s.history_indices.len(), 4);
            assert_eq!(*s.history_indices.last().unwrap(), s.start_index);
            assert!(s.start_index >= 3 && s.goal_index <= 39);
            assert_eq!(s.goal_index, s.start_index + 8);
            assert_eq!(s.ground_truth.len(), 9);
            assert_eq!(s.ground_truth_actions.len(), 8);
        }
    }

    #[test]
    fn trajectories_shorter_than_history_plus_horizon_give_no_samples() {
        let (poses, actions) = straight_line(11);
        let motion = [TrajectoryMotion {
            id: "short",
            world_seed: 0,
            poses: &poses,
            actions: &actions,
        }];
        let split = sample_split(&motion, &EvalSplitConfig::default()).unwrap();
        assert!(split.samples.is_empty());
    }

    #[test]
    fn planning_the_ground_truth_scores_zero_and_a_shifted_plan_does_not() {
        let (poses, actions) = straight_line(20);
        let motion = [TrajectoryMotion {
            id: "a",
            world_seed: 0,
            poses: &poses,
            actions: &actions,
        }];
        let split = sample_split(&motion, &EvalSplitConfig::default()).unwrap();
        let s = &split.samples[0];
        let perfect = s.evaluate_open_loop(&s.ground_truth[1..]).unwrap();
        assert_eq!(perfect.ate_m, 0.0);
        assert_eq!(perfect.rpe_m, 0.0);
        let shifted: Vec<Pose> = s.ground_truth[1..]
            .iter()
            .map(|p| Pose::new(p.x_m, p.y_m + 1.0, p.yaw_rad))
            .collect();
        let e = s.evaluate_open_loop(&shifted).unwrap();
        assert!((e.ate_m - 1.0).abs() < 1e-6);
        // Only the first displacement (start -> p1) differs, by 1 m, among 8.
        assert!((e.rpe_m - (1.0f64 / 8.0).sqrt()).abs() < 1e-6);
        assert!(s.evaluate_open_loop(&shifted[1..]).is_err());
        assert!(s.is_success(s.goal_pose().unwrap()));
    }
}
