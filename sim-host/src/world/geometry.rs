//! Where things are: the arena's frame and size, poses, landmark footprints, walls, and the
//! free-space queries the robot's collision test and the samplers use.

use plan8_core::Action;
use serde::{Deserialize, Serialize};

use super::{Landmark, World};
use crate::error::{Result, SimError};

/// Side length of the square arena in metres.
pub const WORLD_SIZE_M: f32 = 20.0;
/// Height of the boundary walls in metres.
pub const WALL_HEIGHT_M: f32 = 2.0;

/// A planar pose in the world frame: position in metres, heading counter-clockwise from east.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Pose {
    /// East coordinate in metres.
    pub x_m: f32,
    /// North coordinate in metres.
    pub y_m: f32,
    /// Heading in radians, counter-clockwise from east; kept in `(-π, π]` by the robot.
    pub yaw_rad: f32,
}

impl Pose {
    /// A pose from its components.
    pub const fn new(x_m: f32, y_m: f32, yaw_rad: f32) -> Self {
        Self { x_m, y_m, yaw_rad }
    }

    /// True when every component is finite.
    pub fn is_finite(&self) -> bool {
        self.x_m.is_finite() && self.y_m.is_finite() && self.yaw_rad.is_finite()
    }

    /// `Ok(self)` when finite, else [`SimError::NonFinitePose`].
    pub fn check_finite(self) -> Result<Self> {
        if self.is_finite() {
            Ok(self)
        } else {
            Err(SimError::NonFinitePose {
                x_m: self.x_m,
                y_m: self.y_m,
                yaw_rad: self.yaw_rad,
            })
        }
    }

    /// `[x_m, y_m, yaw_rad]`.
    pub fn to_array(self) -> [f32; 3] {
        [self.x_m, self.y_m, self.yaw_rad]
    }

    /// The pose reached by applying `action` without obstacles: translation in this pose's
    /// frame, then rotation, heading wrapped to `(-π, π]`.
    pub fn moved_by(self, action: Action) -> Pose {
        let (s, c) = (libm::sinf(self.yaw_rad), libm::cosf(self.yaw_rad));
        Pose {
            x_m: self.x_m + c * action.dx_m - s * action.dy_m,
            y_m: self.y_m + s * action.dx_m + c * action.dy_m,
            yaw_rad: wrap_angle_rad(self.yaw_rad + action.dyaw_rad),
        }
    }

    /// This pose expressed in the frame of `origin` (x forward, y left of `origin`).
    pub fn relative_to(self, origin: Pose) -> Pose {
        let (s, c) = (libm::sinf(origin.yaw_rad), libm::cosf(origin.yaw_rad));
        let (dx, dy) = (self.x_m - origin.x_m, self.y_m - origin.y_m);
        Pose {
            x_m: c * dx + s * dy,
            y_m: -s * dx + c * dy,
            yaw_rad: wrap_angle_rad(self.yaw_rad - origin.yaw_rad),
        }
    }

    /// Inverse of [`Pose::relative_to`]: a pose given in the frame of `origin`, in the world.
    pub fn in_world_from(self, origin: Pose) -> Pose {
        let (s, c) = (libm::sinf(origin.yaw_rad), libm::cosf(origin.yaw_rad));
        Pose {
            x_m: origin.x_m + c * self.x_m - s * self.y_m,
            y_m: origin.y_m + s * self.x_m + c * self.y_m,
            yaw_rad: wrap_angle_rad(origin.yaw_rad + self.yaw_rad),
        }
    }
}

/// Wraps an angle to `(-π, π]`. Non-finite input is returned unchanged.
pub fn wrap_angle_rad(a: f32) -> f32 {
    use std::f32::consts::PI;
    if !a.is_finite() {
        return a;
    }
    let mut w = libm::remainderf(a, 2.0 * PI);
    if w <= -PI {
        w += 2.0 * PI;
    }
    w
}

/// The geometry of a landmark's footprint (landmarks are vertical prisms standing on the floor).
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub enum Shape {
    /// A rectangle rotated by `yaw_rad` around its centre.
    Box {
        /// Half of the extent along the box's own x axis, in metres.
        half_length_m: f32,
        /// Half of the extent along the box's own y axis, in metres.
        half_width_m: f32,
        /// Rotation of the box's x axis from world east, counter-clockwise, in radians.
        yaw_rad: f32,
    },
    /// A circle.
    Cylinder {
        /// Radius in metres.
        radius_m: f32,
    },
}

impl Shape {
    /// Radius of the smallest circle around the centre that contains the footprint.
    pub fn bounding_radius_m(&self) -> f32 {
        match *self {
            Shape::Box {
                half_length_m,
                half_width_m,
                ..
            } => (half_length_m * half_length_m + half_width_m * half_width_m).sqrt(),
            Shape::Cylinder { radius_m } => radius_m,
        }
    }
}

/// One of the four boundary walls.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize)]
pub enum Side {
    /// The wall at `y = WORLD_SIZE_M`.
    North,
    /// The wall at `x = WORLD_SIZE_M`.
    East,
    /// The wall at `y = 0`.
    South,
    /// The wall at `x = 0`.
    West,
}

impl Side {
    /// All four sides, in the order of [`World::walls`].
    pub const ALL: [Side; 4] = [Side::North, Side::East, Side::South, Side::West];

    /// Lower-case name.
    pub fn name(self) -> &'static str {
        match self {
            Side::North => "north",
            Side::East => "east",
            Side::South => "south",
            Side::West => "west",
        }
    }
}

impl World {
    /// True when a disk of `radius_m` centred at (`x_m`, `y_m`) lies inside the walls and
    /// overlaps no landmark (touching counts as free). Non-finite input is never free.
    pub fn is_disk_free(&self, x_m: f32, y_m: f32, radius_m: f32) -> bool {
        if !(x_m.is_finite() && y_m.is_finite() && radius_m.is_finite()) {
            return false;
        }
        let inside = x_m >= radius_m
            && x_m <= WORLD_SIZE_M - radius_m
            && y_m >= radius_m
            && y_m <= WORLD_SIZE_M - radius_m;
        inside
            && self
                .landmarks
                .iter()
                .all(|l| distance_to_landmark_m(l, x_m, y_m) >= radius_m)
    }

    /// Distance from (`x_m`, `y_m`) to the nearest landmark surface or wall, in metres
    /// (negative inside a landmark or beyond a wall).
    pub fn clearance_m(&self, x_m: f32, y_m: f32) -> f32 {
        let walls = x_m.min(WORLD_SIZE_M - x_m).min(y_m).min(WORLD_SIZE_M - y_m);
        self.landmarks
            .iter()
            .map(|l| distance_to_landmark_m(l, x_m, y_m))
            .fold(walls, f32::min)
    }
}

/// Signed distance from a point to a landmark's footprint (negative inside).
pub fn distance_to_landmark_m(l: &Landmark, x_m: f32, y_m: f32) -> f32 {
    let dx = x_m - l.x_m;
    let dy = y_m - l.y_m;
    match l.shape {
        Shape::Cylinder { radius_m } => (dx * dx + dy * dy).sqrt() - radius_m,
        Shape::Box {
            half_length_m,
            half_width_m,
            yaw_rad,
        } => {
            let (s, c) = (libm::sinf(yaw_rad), libm::cosf(yaw_rad));
            // Into the box frame.
            let lx = c * dx + s * dy;
            let ly = -s * dx + c * dy;
            let qx = lx.abs() - half_length_m;
            let qy = ly.abs() - half_width_m;
            let ox = qx.max(0.0);
            let oy = qy.max(0.0);
            (ox * ox + oy * oy).sqrt() + qx.max(qy).min(0.0)
        }
    }
}
