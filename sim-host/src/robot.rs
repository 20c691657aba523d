//! The simulated holonomic robot: a disk that moves by [`Action`]s of one 0.25 s step each and
//! stops at obstacles.
//!
//! Motion model of one step: the action is clamped to [`ActionBounds::ROBOT`] (a NaN component
//! counts as 0, i.e. no motion on that axis), the translation `(dx_m, dy_m)` is taken in the
//! robot frame at the start of the step (forward, left) and followed along a straight line, and
//! the heading turns by `dyaw_rad`. The straight line is walked in sub-steps of at most
//! [`MAX_SUBSTEP_M`]; at the first sub-step whose disk would overlap a landmark or leave the
//! walls, the robot stops at the last free point on the line (refined by bisection to about a
//! millimetre). The rotation is always applied in full: a disk cannot collide by turning. Since
//! every sub-step is shorter than the robot's diameter and every accepted position is checked,
//! the robot cannot tunnel through an obstacle and never ends a step in collision.

use plan8_core::{Action, ActionBounds};

use crate::error::{Result, SimError};
use crate::world::{Pose, World, wrap_angle_rad};

/// Duration of one control step in seconds.
pub const STEP_DT_S: f32 = 0.25;
/// Radius of the robot's circular footprint in metres.
pub const ROBOT_RADIUS_M: f32 = 0.2;
/// Height of the camera above the floor in metres.
pub const CAMERA_HEIGHT_M: f32 = 0.5;
/// Longest straight sub-step of the collision test, in metres.
pub const MAX_SUBSTEP_M: f32 = 0.02;
/// Bisection rounds used to find the contact point after a blocked sub-step
/// (`MAX_SUBSTEP_M / 2^5` ≈ 0.6 mm).
const CONTACT_BISECTIONS: u32 = 5;

/// What happened during one [`Robot::step`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StepOutcome {
    /// The action after sanitising (NaN → 0) and clamping to the bounds: what was commanded.
    pub commanded: Action,
    /// True when an obstacle stopped the translation before its end.
    pub collided: bool,
    /// Fraction of the commanded translation that was travelled, in `[0, 1]`.
    pub travelled_fraction: f32,
}

/// The robot: a pose, a footprint radius and action bounds.
///
/// The robot does not own its world; pass the same [`World`] to every [`Robot::step`] as to
/// [`Robot::new`]. (Stepped in a world where its current pose is not free, it does not move.)
#[derive(Clone, Debug, PartialEq)]
pub struct Robot {
    pose: Pose,
    radius_m: f32,
    bounds: ActionBounds,
}

impl Robot {
    /// Places a robot of radius [`ROBOT_RADIUS_M`] with bounds [`ActionBounds::ROBOT`] at
    /// `pose`, which must be finite and free in `world`.
    pub fn new(world: &World, pose: Pose) -> Result<Robot> {
        Self::with_radius(world, pose, ROBOT_RADIUS_M)
    }

    /// Like [`Robot::new`] with another footprint radius (finite, `>= 0`).
    pub fn with_radius(world: &World, pose: Pose, radius_m: f32) -> Result<Robot> {
        let pose = pose.check_finite()?;
        if !(radius_m.is_finite() && radius_m >= 0.0) {
            return Err(SimError::InvalidConfig(format!(
                "robot radius must be finite and >= 0, got {radius_m}"
            )));
        }
        if !world.is_disk_free(pose.x_m, pose.y_m, radius_m) {
            return Err(SimError::PoseNotFree {
                x_m: pose.x_m,
                y_m: pose.y_m,
                radius_m,
            });
        }
        Ok(Robot {
            pose: Pose {
                yaw_rad: wrap_angle_rad(pose.yaw_rad),
                ..pose
            },
            radius_m,
            bounds: ActionBounds::ROBOT,
        })
    }

    /// The current pose.
    pub fn pose(&self) -> Pose {
        self.pose
    }

    /// The footprint radius in metres.
    pub fn radius_m(&self) -> f32 {
        self.radius_m
    }

    /// The bounds every action is clamped to.
    pub fn bounds(&self) -> ActionBounds {
        self.bounds
    }

    /// Sanitises an action as [`Robot::step`] does: NaN components become 0, then every
    /// component is clamped into the bounds (infinities go to the bound).
    pub fn sanitize(&self, action: Action) -> Action {
        let z = |v: f32| if v.is_nan() { 0.0 } else { v };
        self.bounds.clamp(Action::new(
            z(action.dx_m),
            z(action.dy_m),
            z(action.dyaw_rad),
        ))
    }

    /// Executes one 0.25 s step (see the module documentation for the motion model).
    pub fn step(&mut self, world: &World, action: Action) -> StepOutcome {
        let commanded = self.sanitize(action);
        let start = self.pose;
        let target = start.moved_by(commanded);
        let (dx, dy) = (target.x_m - start.x_m, target.y_m - start.y_m);
        let length = (dx * dx + dy * dy).sqrt();
        let n = ((length / MAX_SUBSTEP_M).ceil() as u32).max(1);
        let at = |f: f32| (start.x_m + f * dx, start.y_m + f * dy);
        let free = |f: f32| {
            let (x, y) = at(f);
            world.is_disk_free(x, y, self.radius_m)
        };

        let mut reached = 1.0;
        let mut collided = false;
        if length > 0.0 {
            let mut last_free = 0.0_f32;
            for i in 1..=n {
                let f = i as f32 / n as f32;
                if free(f) {
                    last_free = f;
                } else {
                    collided = true;
                    let (mut lo, mut hi) = (last_free, f);
                    for _ in 0..CONTACT_BISECTIONS {
                        let mid = 0.5 * (lo + hi);
                        if free(mid) {
                            lo = mid;
                        } else {
                            hi = mid;
                        }
                    }
                    last_free = lo;
                    break;
                }
            }
            reached = last_free;
        }

        // `at(0)` is the start itself; every other accepted point was tested free.
        let (x, y) = if reached >= 1.0 {
            (target.x_m, target.y_m)
        } else {
            at(reached)
        };
        self.pose = Pose {
            x_m: x,
            y_m: y,
            yaw_rad: target.yaw_rad,
        };
        StepOutcome {
            commanded,
            collided,
            travelled_fraction: reached,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::world::{Landmark, LandmarkKind, Shape, Side};
    use std::f32::consts::{FRAC_PI_2, PI};

    fn one_drum_world() -> World {
        let drum = Landmark {
            kind: LandmarkKind::Drum,
            x_m: 10.0,
            y_m: 10.0,
            shape: Shape::Cylinder { radius_m: 0.5 },
            height_m: 1.0,
            appearance: Side::East.appearance(),
            twin_of: None,
        };
        World::from_landmarks(0, vec![drum]).unwrap()
    }

    #[test]
    fn free_motion_follows_the_action_in_the_robot_frame() {
        let w = one_drum_world();
        let mut r = Robot::new(&w, Pose::new(3.0, 3.0, FRAC_PI_2)).unwrap();
        let o = r.step(&w, Action::new(0.4, 0.1, 0.2));
        assert!(!o.collided);
        let p = r.pose();
        // Facing north: forward is +y, left is -x.
        assert!((p.x_m - 2.9).abs() < 1e-5 && (p.y_m - 3.4).abs() < 1e-5);
        assert!((p.yaw_rad - (FRAC_PI_2 + 0.2)).abs() < 1e-5);
    }

    #[test]
    fn robot_stops_at_a_drum_within_a_millimetre_of_contact() {
        let w = one_drum_world();
        // 0.6 m west of the drum's surface, driving east into it.
        let mut r = Robot::new(&w, Pose::new(8.9, 10.0, 0.0)).unwrap();
        let mut hit = false;
        for _ in 0..5 {
            hit |= r.step(&w, Action::new(0.5, 0.0, 0.0)).collided;
        }
        assert!(hit);
        let gap = (10.0 - r.pose().x_m) - 0.5 - ROBOT_RADIUS_M;
        assert!((0.0..0.002).contains(&gap), "gap {gap}");
    }

    #[test]
    fn robot_cannot_leave_through_the_west_wall() {
        let w = one_drum_world();
        let mut r = Robot::new(&w, Pose::new(0.5, 5.0, PI)).unwrap();
        for _ in 0..10 {
            r.step(&w, Action::new(0.5, 0.0, 0.0));
        }
        assert!(r.pose().x_m >= ROBOT_RADIUS_M);
        assert!(r.pose().x_m < ROBOT_RADIUS_M + 0.002);
    }

    #[test]
    fn out_of_bounds_and_nan_actions_are_clamped_and_zeroed() {
        let w = one_drum_world();
        let r = Robot::new(&w, Pose::new(3.0, 3.0, 0.0)).unwrap();
        let a = r.sanitize(Action::new(9.0, f32::NAN, f32::NEG_INFINITY));
        assert_eq!(a, Action::new(0.5, 0.0, -0.5));
    }

    #[test]
    fn placing_a_robot_inside_a_landmark_is_an_error() {
        let w = one_drum_world();
        assert!(matches!(
            Robot::new(&w, Pose::new(10.0, 10.4, 0.0)),
            Err(SimError::PoseNotFree { .. })
        ));
        assert!(matches!(
            Robot::new(&w, Pose::new(f32::NAN, 1.0, 0.0)),
            Err(SimError::NonFinitePose { .. })
        ));
    }

    #[test]
    fn relative_and_world_poses_are_inverse() {
        let o = Pose::new(4.0, -2.0, 2.5);
        let p = Pose::new(1.0, 7.0, -0.3);
        let q = p.relative_to(o).in_world_from(o);
        assert!((q.x_m - p.x_m).abs() < 1e-5 && (q.y_m - p.y_m).abs() < 1e-5);
        assert!(wrap_angle_rad(q.yaw_rad - p.yaw_rad).abs() < 1e-5);
    }

    #[test]
    fn wrapped_angles_lie_in_minus_pi_to_pi() {
        for a in [-10.0_f32, -PI, -3.0, 0.0, 3.0, PI, 7.0, 100.0] {
            let w = wrap_angle_rad(a);
            assert!(w > -PI - 1e-6 && w <= PI + 1e-6, "{a} -> {w}");
        }
    }
}
