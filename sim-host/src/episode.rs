//! Closed-loop episodes, the task the camera and planner are given: a start pose and a goal `K`
//! steps away, reached by `K` steps of a random feasible exploratory trajectory from the start
//! (the goal image is rendered there), and when an episode counts as reached.

use crate::error::Result;
use crate::explore::Explorer;
use crate::robot::{ROBOT_RADIUS_M, Robot};
use crate::world::{Pose, World, wrap_angle_rad};
use plan8_core::rng::{SplitMix64, mix64};

/// Position tolerance of closed-loop success, in metres.
pub const SUCCESS_POSITION_M: f32 = 0.5;
/// Heading tolerance of closed-loop success, in radians.
pub const SUCCESS_YAW_RAD: f32 = 0.35;

/// Stream of episode starts and goals, apart from the dataset's trajectory streams.
const STREAM_EPISODE: u64 = 0x6570_6973;

/// One episode's task.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct EpisodeSpec {
    /// World seed.
    pub world_seed: u64,
    /// Episode index within the world.
    pub index: u32,
    /// Where the robot starts.
    pub start: Pose,
    /// The pose to reach (and where the goal image is taken).
    pub goal: Pose,
    /// Exploration steps from start to goal (`K`); the episode may take `3·K` steps.
    pub goal_steps: u32,
}

impl EpisodeSpec {
    /// Episode `index` of `world` with a goal `goal_steps` steps away. Deterministic.
    pub fn new(world: &World, index: u32, goal_steps: u32) -> Result<Self> {
        let mut rng =
            SplitMix64::for_stream(world.seed(), STREAM_EPISODE ^ mix64(u64::from(index)));
        let start = world.sample_free_pose(&mut rng, ROBOT_RADIUS_M, 0.3)?;
        let mut robot = Robot::new(world, start)?;
        let mut explorer = Explorer::new(rng.next_u64());
        for _ in 0..goal_steps {
            let a = explorer.next_action(world, robot.pose());
            robot.step(world, a);
        }
        Ok(Self {
            world_seed: world.seed(),
            index,
            start,
            goal: robot.pose(),
            goal_steps,
        })
    }

    /// Steps the episode may take before it counts as failed (`3·K`).
    pub fn step_budget(&self) -> u32 {
        3 * self.goal_steps
    }
}

/// Distance between the positions of two poses, metres.
pub fn position_error_m(a: Pose, b: Pose) -> f32 {
    let (dx, dy) = (a.x_m - b.x_m, a.y_m - b.y_m);
    (dx * dx + dy * dy).sqrt()
}

/// Absolute heading difference in `[0, π]`.
pub fn yaw_error_rad(a: Pose, b: Pose) -> f32 {
    wrap_angle_rad(a.yaw_rad - b.yaw_rad).abs()
}

/// Closed-loop success: `final_pose` within [`SUCCESS_POSITION_M`] and [`SUCCESS_YAW_RAD`]
/// (inclusive) of `goal`. Non-finite poses never succeed.
pub fn closed_loop_success(final_pose: Pose, goal: Pose) -> bool {
    if !(final_pose.is_finite() && goal.is_finite()) {
        return false;
    }
    position_error_m(final_pose, goal) <= SUCCESS_POSITION_M
        && yaw_error_rad(final_pose, goal) <= SUCCESS_YAW_RAD
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn success_needs_both_position_and_heading_and_wraps_angles() {
        use std::f32::consts::PI;
        let goal = Pose::new(5.0, 5.0, PI - 0.1);
        assert!(closed_loop_success(Pose::new(5.3, 5.3, -PI + 0.1), goal));
        assert!(!closed_loop_success(Pose::new(5.4, 5.4, PI - 0.1), goal));
        assert!(!closed_loop_success(Pose::new(5.0, 5.0, 0.0), goal));
        assert!(!closed_loop_success(Pose::new(f32::NAN, 5.0, 0.0), goal));
    }

    #[test]
    fn episodes_are_deterministic_and_the_goal_is_reachable_and_away() {
        let w = World::generate(17);
        let a = EpisodeSpec::new(&w, 3, 8).unwrap();
        assert_eq!(a, EpisodeSpec::new(&w, 3, 8).unwrap());
        assert_ne!(a, EpisodeSpec::new(&w, 4, 8).unwrap());
        assert!(w.is_disk_free(a.goal.x_m, a.goal.y_m, ROBOT_RADIUS_M));
        assert_eq!(a.step_budget(), 24);
    }
}
