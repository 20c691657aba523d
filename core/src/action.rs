//! Robot actions and their bounds.
//!
//! An [`Action`] is one 0.25 s control step of a holonomic robot, expressed in the robot's own
//! frame at the start of the step: `dx_m` forward, `dy_m` to the left, `dyaw_rad`
//! counter-clockwise. This is the unit that the world model is conditioned on, that the planner
//! searches over and that the camera process applies to the simulated robot.

use serde::{Deserialize, Serialize};

/// One control step in the robot frame (metres, metres, radians).
#[derive(
    Clone,
    Copy,
    Debug,
    Default,
    PartialEq,
    Serialize,
    Deserialize,
    postcard::experimental::max_size::MaxSize,
)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct Action {
    /// Forward translation in metres.
    pub dx_m: f32,
    /// Leftward translation in metres.
    pub dy_m: f32,
    /// Counter-clockwise rotation in radians.
    pub dyaw_rad: f32,
}

impl Action {
    /// The action that does nothing (used for safe stops).
    pub const STOP: Action = Action {
        dx_m: 0.0,
        dy_m: 0.0,
        dyaw_rad: 0.0,
    };

    /// Creates an action from its three components.
    pub const fn new(dx_m: f32, dy_m: f32, dyaw_rad: f32) -> Self {
        Self {
            dx_m,
            dy_m,
            dyaw_rad,
        }
    }

    /// The components as an array `[dx_m, dy_m, dyaw_rad]`.
    pub const fn to_array(self) -> [f32; 3] {
        [self.dx_m, self.dy_m, self.dyaw_rad]
    }

    /// Builds an action from `[dx_m, dy_m, dyaw_rad]`.
    pub const fn from_array(a: [f32; 3]) -> Self {
        Self {
            dx_m: a[0],
            dy_m: a[1],
            dyaw_rad: a[2],
        }
    }

    /// True when every component is finite (no NaN or infinity).
    pub fn is_finite(self) -> bool {
        self.dx_m.is_finite() && self.dy_m.is_finite() && self.dyaw_rad.is_finite()
    }

    /// The displacement of `self` followed by `next`, as one action in the frame where `self`
    /// starts: `next`'s translation is taken in the heading `self` ends at, then both turns are
    /// added (the simulated robot's motion model without obstacles; the heading is not
    /// wrapped, so eight turns of 0.5 rad compose to 4 rad). This is the action a jump world
    /// model ([`Rollout::Jump`](crate::cem::Rollout::Jump)) is conditioned on.
    pub fn then(self, next: Action) -> Action {
        let (s, c) = (libm::sinf(self.dyaw_rad), libm::cosf(self.dyaw_rad));
        Action {
            dx_m: self.dx_m + c * next.dx_m - s * next.dy_m,
            dy_m: self.dy_m + s * next.dx_m + c * next.dy_m,
            dyaw_rad: self.dyaw_rad + next.dyaw_rad,
        }
    }
}

/// Per-step limits of an action, inclusive on both ends.
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct ActionBounds {
    /// Smallest allowed value of each component.
    pub min: Action,
    /// Largest allowed value of each component.
    pub max: Action,
}

impl ActionBounds {
    /// plan8's robot: up to 0.5 m forward (0.25 m backward), 0.25 m sideways and 0.5 rad of
    /// rotation per 0.25 s step.
    pub const ROBOT: ActionBounds = ActionBounds {
        min: Action::new(-0.25, -0.25, -0.5),
        max: Action::new(0.5, 0.25, 0.5),
    };

    /// Clamps every component into the bounds. A NaN component becomes the lower bound, so the
    /// result is always finite when the bounds are.
    pub fn clamp(&self, a: Action) -> Action {
        Action {
            dx_m: clamp_f32(a.dx_m, self.min.dx_m, self.max.dx_m),
            dy_m: clamp_f32(a.dy_m, self.min.dy_m, self.max.dy_m),
            dyaw_rad: clamp_f32(a.dyaw_rad, self.min.dyaw_rad, self.max.dyaw_rad),
        }
    }

    /// True when `a` lies inside the bounds.
    pub fn contains(&self, a: Action) -> bool {
        a.is_finite()
            && (self.min.dx_m..=self.max.dx_m).contains(&a.dx_m)
            && (self.min.dy_m..=self.max.dy_m).contains(&a.dy_m)
            && (self.min.dyaw_rad..=self.max.dyaw_rad).contains(&a.dyaw_rad)
    }
}

/// `clamp` that maps NaN to `lo` instead of propagating it.
pub(crate) fn clamp_f32(v: f32, lo: f32, hi: f32) -> f32 {
    if v.is_nan() { lo } else { v.max(lo).min(hi) }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    proptest! {
        #[test]
        fn clamped_action_is_always_inside_bounds(dx in proptest::num::f32::ANY, dy in proptest::num::f32::ANY, dr in proptest::num::f32::ANY) {
            let b = ActionBounds::ROBOT;
            prop_assert!(b.contains(b.clamp(Action::new(dx, dy, dr))));
        }
    }

    #[test]
    fn then_composes_as_the_robot_moves() {
        // A quarter turn, then a step forward: the step goes along the new heading (left).
        let quarter = Action::new(0.0, 0.0, core::f32::consts::FRAC_PI_2);
        let c = quarter.then(Action::new(0.5, 0.0, 0.0));
        assert!(c.dx_m.abs() < 1e-6 && (c.dy_m - 0.5).abs() < 1e-6, "{c:?}");
        assert_eq!(c.dyaw_rad, core::f32::consts::FRAC_PI_2);
        // STOP is neutral on both sides, and turns add up without wrapping.
        let a = Action::new(0.3, -0.1, 0.4);
        assert_eq!(Action::STOP.then(a), a);
        assert_eq!(a.then(Action::STOP), a);
        let eight = (0..8).fold(Action::STOP, |acc, _| acc.then(Action::new(0.0, 0.0, 0.5)));
        assert!((eight.dyaw_rad - 4.0).abs() < 1e-6);
    }

    #[test]
    fn action_inside_bounds_is_unchanged_by_clamp() {
        let a = Action::new(0.3, -0.1, 0.2);
        assert_eq!(ActionBounds::ROBOT.clamp(a), a);
    }
}
