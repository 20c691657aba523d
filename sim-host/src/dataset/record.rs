//! Recording: exploration trajectories (frames, poses, actions) of one world, in memory.

use plan8_core::Action;
use plan8_core::rng::{SplitMix64, mix64};

use crate::error::{Result, SimError};
use crate::explore::{Explorer, ModeMix};
use crate::render::Renderer;
use crate::robot::{ROBOT_RADIUS_M, Robot};
use crate::world::{Pose, World};

/// Sub-stream of a world seed for trajectory start poses and explorers.
const STREAM_TRAJECTORY: u64 = 0x7472_616a;
/// Sub-stream of a world seed for the explorers of goal views.
const STREAM_GOAL_VIEW: u64 = 0x676f_616c;
/// Sub-stream of a world seed for the poses of near views.
const STREAM_NEAR_VIEW: u64 = 0x6e65_6172;
/// Near views turn at most this far from their goal view's heading (radians, either way): in the
/// closed-loop episodes that came within 1 m of the goal and missed it, the robot's heading was a
/// median 0.2 rad and a 75th percentile 0.67 rad from the goal's (docs/results.md, "Session 34").
pub const NEAR_VIEW_YAW_RAD: f32 = 0.8;
/// Draws of a free pose before a near view falls back to its goal view's own pose.
const NEAR_VIEW_TRIES: u32 = 16;

/// One recorded trajectory in memory.
#[derive(Clone, Debug, PartialEq)]
pub struct Trajectory {
    /// Seed of the world.
    pub world_seed: u64,
    /// Index among that world's trajectories.
    pub index: u32,
    /// Frame width in pixels.
    pub width: u32,
    /// Frame height in pixels.
    pub height: u32,
    /// `T` frames, HWC RGB, concatenated.
    pub frames: Vec<u8>,
    /// `T` poses.
    pub poses: Vec<Pose>,
    /// `T - 1` actions.
    pub actions: Vec<Action>,
    /// Steps in which an obstacle stopped the robot.
    pub collisions: u32,
}

impl Trajectory {
    /// The identifier and folder name of trajectory `index` of world `world_seed`.
    pub fn id_for(world_seed: u64, index: u32) -> String {
        format!("w{world_seed:07}_t{index:03}")
    }

    /// This trajectory's identifier.
    pub fn id(&self) -> String {
        Self::id_for(self.world_seed, self.index)
    }

    /// Number of frames `T`.
    pub fn len(&self) -> usize {
        self.poses.len()
    }

    /// True when there are no frames.
    pub fn is_empty(&self) -> bool {
        self.poses.is_empty()
    }

    /// Frame `i` as HWC bytes, or `None` past the end.
    pub fn frame(&self, i: usize) -> Option<&[u8]> {
        let n = self.width as usize * self.height as usize * 3;
        self.frames.get(i * n..(i + 1) * n)
    }
}

/// The motion of one exploration trajectory, without frames.
#[derive(Clone, Debug, PartialEq)]
pub struct Motion {
    /// `T` poses.
    pub poses: Vec<Pose>,
    /// `T - 1` commanded actions.
    pub actions: Vec<Action>,
    /// Steps in which an obstacle stopped the robot.
    pub collisions: u32,
}

/// Simulates exploration trajectory `index` of `world` (whose seed names the random streams):
/// a random free start, then `frames - 1` exploration steps. Cheap: nothing is rendered.
pub fn record_motion(world: &World, index: u32, frames: u32) -> Result<Motion> {
    record_motion_with(world, index, frames, ModeMix::default())
}

/// [`record_motion`] with an explorer that picks its modes by `mix`.
pub fn record_motion_with(world: &World, index: u32, frames: u32, mix: ModeMix) -> Result<Motion> {
    if frames < 2 {
        return Err(SimError::InvalidConfig(format!(
            "frames per trajectory must be at least 2, got {frames}"
        )));
    }
    let stream = STREAM_TRAJECTORY ^ mix64(u64::from(index));
    let mut rng = SplitMix64::for_stream(world.seed(), stream);
    let start = world.sample_free_pose(&mut rng, ROBOT_RADIUS_M, 0.3)?;
    let mut robot = Robot::new(world, start)?;
    let mut explorer = Explorer::with_mix(rng.next_u64(), mix);
    let t = frames as usize;
    let mut motion = Motion {
        poses: Vec::with_capacity(t),
        actions: Vec::with_capacity(t - 1),
        collisions: 0,
    };
    motion.poses.push(robot.pose());
    for _ in 1..t {
        let a = explorer.next_action(world, robot.pose());
        let outcome = robot.step(world, a);
        motion.collisions += u32::from(outcome.collided);
        motion.actions.push(outcome.commanded);
        motion.poses.push(robot.pose());
    }
    Ok(motion)
}

/// Records trajectory `index` of `world`: [`record_motion`], then a frame rendered at every
/// pose.
pub fn record_trajectory(
    world: &World,
    renderer: &mut Renderer,
    index: u32,
    frames: u32,
) -> Result<Trajectory> {
    record_trajectory_with(world, renderer, index, frames, ModeMix::default())
}

/// [`record_trajectory`] with an explorer that picks its modes by `mix`.
pub fn record_trajectory_with(
    world: &World,
    renderer: &mut Renderer,
    index: u32,
    frames: u32,
    mix: ModeMix,
) -> Result<Trajectory> {
    let motion = record_motion_with(world, index, frames, mix)?;
    let cam = *renderer.config();
    let frame_bytes = cam.frame_bytes();
    let mut pixels = vec![0; frame_bytes * motion.poses.len()];
    for (pose, out) in motion
        .poses
        .iter()
        .zip(pixels.chunks_exact_mut(frame_bytes))
    {
        renderer.render_into(world, *pose, out)?;
    }
    Ok(Trajectory {
        world_seed: world.seed(),
        index,
        width: cam.width,
        height: cam.height,
        frames: pixels,
        poses: motion.poses,
        actions: motion.actions,
        collisions: motion.collisions,
    })
}

/// The goal views of one trajectory: from each of its poses, an explorer of its own (the
/// closed-loop episodes' kind, with the default mode mix) drives `1..=max_steps` steps (drawn
/// uniformly) and the camera image there is rendered. Nothing in a view depends on the
/// trajectory after that pose, so a world model given a view beside the history learns what a
/// goal image can tell about the scene, not where the recorded trajectory went.
#[derive(Clone, Debug, PartialEq)]
pub struct GoalViews {
    /// `T` frames, HWC RGB, concatenated.
    pub frames: Vec<u8>,
    /// `T` poses, where each view was taken.
    pub poses: Vec<Pose>,
    /// `T` step counts: how far each view's explorer drove.
    pub steps: Vec<u32>,
}

/// Records the [`GoalViews`] of `traj` (recorded in `world`), each at most `max_steps` steps
/// away. Deterministic in the world seed, the trajectory index and the pose index.
pub fn record_goal_views(
    world: &World,
    renderer: &mut Renderer,
    traj: &Trajectory,
    max_steps: u32,
) -> Result<GoalViews> {
    if max_steps == 0 {
        return Err(SimError::InvalidConfig(
            "goal views need at least 1 step, got 0".to_string(),
        ));
    }
    let frame_bytes = renderer.config().frame_bytes();
    let t = traj.poses.len();
    let mut views = GoalViews {
        frames: vec![0; frame_bytes * t],
        poses: Vec::with_capacity(t),
        steps: Vec::with_capacity(t),
    };
    for ((i, &from), out) in traj
        .poses
        .iter()
        .enumerate()
        .zip(views.frames.chunks_exact_mut(frame_bytes))
    {
        let stream = STREAM_GOAL_VIEW ^ mix64(u64::from(traj.index)) ^ mix64(!(i as u64));
        let mut rng = SplitMix64::for_stream(world.seed(), stream);
        let steps = 1 + (rng.next_u64() % u64::from(max_steps)) as u32;
        let mut robot = Robot::new(world, from)?;
        let mut explorer = Explorer::new(rng.next_u64());
        for _ in 0..steps {
            let a = explorer.next_action(world, robot.pose());
            robot.step(world, a);
        }
        renderer.render_into(world, robot.pose(), out)?;
        views.poses.push(robot.pose());
        views.steps.push(steps);
    }
    Ok(views)
}

/// Views near each goal view: for goal view `i`, the camera image at a pose drawn uniformly in
/// the disk of `radius_m` around the goal view's position, turned uniformly up to
/// [`NEAR_VIEW_YAW_RAD`] either way from its heading, where the robot fits (after
/// `NEAR_VIEW_TRIES` draws that do not, the goal view's own pose). A goal locator trained on
/// (near view, goal view) pairs learns where a goal close beside the robot lies, which
/// explorer pairs seldom show.
#[derive(Clone, Debug, PartialEq)]
pub struct NearViews {
    /// `T` frames, HWC RGB, concatenated.
    pub frames: Vec<u8>,
    /// `T` poses, where each view was taken.
    pub poses: Vec<Pose>,
}

/// The near views' radius must be finite and in `0..=5` metres (0: none).
pub(super) fn check_near_view_radius(radius_m: f32) -> Result<()> {
    if radius_m.is_finite() && (0.0..=5.0).contains(&radius_m) {
        Ok(())
    } else {
        Err(SimError::InvalidConfig(format!(
            "near view radius must be in 0..=5 m, got {radius_m}"
        )))
    }
}

/// Records the [`NearViews`] of trajectory `traj_index`'s goal views `goals` (recorded in
/// `world`) within `radius_m` (finite, in `0..=5`). Deterministic in the world seed, the
/// trajectory index and the pose index.
pub fn record_near_views(
    world: &World,
    renderer: &mut Renderer,
    traj_index: u32,
    goals: &GoalViews,
    radius_m: f32,
) -> Result<NearViews> {
    check_near_view_radius(radius_m)?;
    let frame_bytes = renderer.config().frame_bytes();
    let t = goals.poses.len();
    let mut views = NearViews {
        frames: vec![0; frame_bytes * t],
        poses: Vec::with_capacity(t),
    };
    for ((i, &goal), out) in goals
        .poses
        .iter()
        .enumerate()
        .zip(views.frames.chunks_exact_mut(frame_bytes))
    {
        let stream = STREAM_NEAR_VIEW ^ mix64(u64::from(traj_index)) ^ mix64(!(i as u64));
        let mut rng = SplitMix64::for_stream(world.seed(), stream);
        let pose = (0..NEAR_VIEW_TRIES)
            .map(|_| {
                let r = radius_m * libm::sqrtf(rng.unit_f32());
                let bearing = rng.range_f32(0.0, core::f32::consts::TAU);
                let turn = rng.range_f32(-NEAR_VIEW_YAW_RAD, NEAR_VIEW_YAW_RAD);
                Pose {
                    x_m: goal.x_m + r * libm::cosf(bearing),
                    y_m: goal.y_m + r * libm::sinf(bearing),
                    yaw_rad: goal.yaw_rad + turn,
                }
            })
            .find_map(|p| Robot::new(world, p).ok())
            .map_or(goal, |robot| robot.pose());
        renderer.render_into(world, pose, out)?;
        views.poses.push(pose);
    }
    Ok(views)
}
