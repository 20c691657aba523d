//! Smooth random exploration, the behaviour that records training trajectories (like the
//! RECON dataset's random exploration): cruising with slowly drifting curvature, turns on the
//! spot, stops, sideways drifts and short reversals, with a look-ahead that turns away before
//! obstacles. Commands are low-pass filtered so that consecutive actions are correlated.

use plan8_core::{Action, ActionBounds};

use crate::rng::SplitMix64;
use crate::robot::{Pose, ROBOT_RADIUS_M};
use crate::world::World;

/// What the explorer is currently doing.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Mode {
    /// Driving forward with a gently changing turn rate.
    Cruise,
    /// Turning (nearly) on the spot.
    Turn,
    /// Standing still.
    Stop,
    /// Drifting sideways while creeping forward.
    Strafe,
    /// Backing up.
    Reverse,
}

/// A seeded random exploration policy.
#[derive(Clone, Debug)]
pub struct Explorer {
    rng: SplitMix64,
    mode: Mode,
    steps_left: u32,
    /// Target command of the current mode.
    target: Action,
    /// Last (filtered) command.
    last: Action,
    /// Turn rate of the current cruise, in radians per step.
    curvature: f32,
}

/// Weight of the new target in the low-pass filter of commands.
const SMOOTHING: f32 = 0.45;
/// Extra clearance the look-ahead wants around the robot, in metres.
const LOOKAHEAD_MARGIN_M: f32 = 0.15;

impl Explorer {
    /// An explorer whose choices are fully determined by `seed`.
    pub fn new(seed: u64) -> Explorer {
        let mut e = Explorer {
            rng: SplitMix64::new(seed),
            mode: Mode::Stop,
            steps_left: 0,
            target: Action::STOP,
            last: Action::STOP,
            curvature: 0.0,
        };
        e.enter(Mode::Cruise);
        e
    }

    /// The current mode.
    pub fn mode(&self) -> Mode {
        self.mode
    }

    /// The next action for a robot at `pose` in `world`, inside [`ActionBounds::ROBOT`].
    pub fn next_action(&mut self, world: &World, pose: Pose) -> Action {
        if self.steps_left == 0 {
            let next = self.pick_mode();
            self.enter(next);
        }
        self.steps_left = self.steps_left.saturating_sub(1);

        if self.mode == Mode::Cruise {
            // Drift of the curvature, and a gentle pull away from things close ahead.
            // The curvature is a mean-reverting random walk, so cruising is mostly straight.
            let drift = self.rng.range_f32(-0.03, 0.03);
            self.curvature = (0.9 * self.curvature + drift).clamp(-0.12, 0.12);
            let ahead = pose.moved_by(Action::new(1.2, 0.0, 0.0));
            let pull = if world.clearance_m(ahead.x_m, ahead.y_m) < 1.0 {
                0.2 * self.open_side(world, pose)
            } else {
                0.0
            };
            self.target.dyaw_rad = self.curvature + pull;
        }

        let mut a = self.filtered(self.target);
        // Look ahead two steps of the same command; turn away if that would hit something.
        let ahead = pose.moved_by(a).moved_by(a);
        let r = ROBOT_RADIUS_M + LOOKAHEAD_MARGIN_M;
        if a.dx_m.abs() + a.dy_m.abs() > 1e-3 && !world.is_disk_free(ahead.x_m, ahead.y_m, r) {
            // Keep turning the way we already turn, so that a head-on wall cannot make the
            // explorer dither between left and right.
            let sign = if self.mode == Mode::Turn && self.target.dyaw_rad != 0.0 {
                self.target.dyaw_rad.signum()
            } else {
                self.open_side(world, pose)
            };
            self.enter(Mode::Turn);
            self.steps_left = self.steps_left.max(3);
            self.target = Action::new(0.0, 0.0, sign * self.rng.range_f32(0.3, 0.5));
            a = Action::new(0.0, 0.0, self.target.dyaw_rad);
            self.last = a;
        }
        ActionBounds::ROBOT.clamp(a)
    }

    /// +1 when there is more room to the left of `pose` than to its right, else -1 (ties go to
    /// the side the explorer last turned to).
    fn open_side(&self, world: &World, pose: Pose) -> f32 {
        let room = |angle: f32| {
            [0.6_f32, 1.2, 2.0]
                .iter()
                .map(|&d| {
                    let p = pose.moved_by(Action::new(d, 0.0, 0.0).rotated(angle));
                    world.clearance_m(p.x_m, p.y_m).min(d)
                })
                .sum::<f32>()
        };
        let left = room(0.7) + room(1.4);
        let right = room(-0.7) + room(-1.4);
        if left > right || (left == right && self.last.dyaw_rad >= 0.0) {
            1.0
        } else {
            -1.0
        }
    }

    fn filtered(&mut self, target: Action) -> Action {
        if self.mode == Mode::Stop {
            // Brake hard, then stand exactly still.
            let brake = |v: f32| if v.abs() < 0.05 { 0.0 } else { 0.3 * v };
            let a = Action::new(
                brake(self.last.dx_m),
                brake(self.last.dy_m),
                brake(self.last.dyaw_rad),
            );
            self.last = a;
            return a;
        }
        let mix = |old: f32, new: f32| old + SMOOTHING * (new - old);
        let noise = self.rng.range_f32(-0.02, 0.02);
        let a = Action::new(
            mix(self.last.dx_m, target.dx_m) + noise,
            mix(self.last.dy_m, target.dy_m),
            mix(self.last.dyaw_rad, target.dyaw_rad),
        );
        let a = ActionBounds::ROBOT.clamp(a);
        self.last = a;
        a
    }

    fn pick_mode(&mut self) -> Mode {
        match self.rng.below(100) {
            0..55 => Mode::Cruise,
            55..75 => Mode::Turn,
            75..85 => Mode::Stop,
            85..95 => Mode::Strafe,
            _ => Mode::Reverse,
        }
    }

    fn enter(&mut self, mode: Mode) {
        let rng = &mut self.rng;
        let sign = if rng.chance(0.5) { 1.0 } else { -1.0 };
        let (steps, target) = match mode {
            Mode::Cruise => {
                self.curvature = rng.range_f32(-0.08, 0.08);
                (
                    8 + rng.below(20) as u32,
                    Action::new(rng.range_f32(0.2, 0.45), 0.0, self.curvature),
                )
            }
            Mode::Turn => (
                2 + rng.below(6) as u32,
                Action::new(
                    rng.range_f32(0.0, 0.1),
                    0.0,
                    sign * rng.range_f32(0.25, 0.5),
                ),
            ),
            Mode::Stop => (2 + rng.below(5) as u32, Action::STOP),
            Mode::Strafe => (
                3 + rng.below(5) as u32,
                Action::new(
                    rng.range_f32(0.0, 0.15),
                    sign * rng.range_f32(0.08, 0.2),
                    0.0,
                ),
            ),
            Mode::Reverse => (
                2 + rng.below(3) as u32,
                Action::new(-rng.range_f32(0.1, 0.2), 0.0, 0.0),
            ),
        };
        self.mode = mode;
        self.steps_left = steps;
        self.target = target;
    }
}

/// Small helper: an action whose translation is turned by `angle_rad` (used for probing).
trait Rotated {
    fn rotated(self, angle_rad: f32) -> Action;
}

impl Rotated for Action {
    fn rotated(self, angle_rad: f32) -> Action {
        let (s, c) = (libm::sinf(angle_rad), libm::cosf(angle_rad));
        Action::new(
            c * self.dx_m - s * self.dy_m,
            s * self.dx_m + c * self.dy_m,
            self.dyaw_rad,
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::robot::Robot;

    #[test]
    fn exploration_moves_turns_stops_and_rarely_collides() {
        let world = World::generate(11);
        let mut robot = Robot::new(&world, world.spawn_pose(ROBOT_RADIUS_M).unwrap()).unwrap();
        let mut explorer = Explorer::new(5);
        let (mut collisions, mut stops, mut turns, mut path) = (0, 0, 0, 0.0);
        for _ in 0..2000 {
            let before = robot.pose();
            let a = explorer.next_action(&world, before);
            assert!(ActionBounds::ROBOT.contains(a));
            collisions += usize::from(robot.step(&world, a).collided);
            stops += usize::from(a.dx_m.abs() < 0.03 && a.dyaw_rad.abs() < 0.03);
            turns += usize::from(a.dyaw_rad.abs() > 0.25);
            let p = robot.pose();
            path += ((p.x_m - before.x_m).powi(2) + (p.y_m - before.y_m).powi(2)).sqrt();
        }
        assert!(path > 200.0, "path {path}");
        assert!(stops > 50 && turns > 100, "stops {stops} turns {turns}");
        assert!(collisions < 100, "{collisions} collisions");
    }
}
