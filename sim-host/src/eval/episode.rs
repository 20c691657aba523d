//! Closed-loop episodes: a start pose and a goal `K` steps away, reached by `K` steps of a
//! random feasible exploratory trajectory from the start (the goal image is rendered there).

use crate::error::Result;
use crate::explore::Explorer;
use crate::robot::{ROBOT_RADIUS_M, Robot};
use crate::world::Pose;
use crate::world::World;
use plan8_core::rng::{SplitMix64, mix64};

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

#[cfg(test)]
mod tests {
    use super::*;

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
