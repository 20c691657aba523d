//! Procedural worlds: a walled square arena with landmarks, generated from a `u64` seed.
//!
//! Frame conventions used throughout the crate: `x` points east, `y` north, both in metres, with
//! the arena spanning `[0, WORLD_SIZE_M]` on both axes; yaw is counter-clockwise from `+x`
//! (east) in radians. The four boundary walls look different from each other (colour and
//! pattern) so that a camera can tell the directions apart; landmarks are boxes and cylinders
//! of varied size, height, colour and texture, and some come in look-alike pairs ("twins") so
//! that different places can look the same.
//!
//! Seeds below [`crate::HELD_OUT_SEED_START`] are for training and development; seeds at or
//! above it are held out for the final evaluation. Generation treats all seeds alike.
//!
//! The module follows what a world is made of: [`geometry`] (the frame, poses, footprints,
//! free-space queries), [`appearance`] (colours and patterns) and [`generate`] (everything
//! drawn from the seed).

use serde::Serialize;

pub mod appearance;
pub mod generate;
pub mod geometry;

pub(crate) use appearance::to_u8;
pub use appearance::{Appearance, Atmosphere, Pattern, Rgb};
pub use generate::MIN_LANDMARK_GAP_M;
pub use geometry::{
    Pose, Shape, Side, WALL_HEIGHT_M, WORLD_SIZE_M, distance_to_landmark_m, wrap_angle_rad,
};

/// What a landmark is, which decides its size range.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize)]
pub enum LandmarkKind {
    /// A low box (0.5–1.2 m) that the camera can see over.
    Crate,
    /// A large tall box (1.6–2.8 m).
    Block,
    /// A long thin wall segment that hides what is behind it.
    Panel,
    /// A squat cylinder.
    Drum,
    /// A thin tall cylinder, taller than the boundary walls.
    Pillar,
}

impl LandmarkKind {
    /// Lower-case name, as printed by the CLI.
    pub fn name(self) -> &'static str {
        match self {
            LandmarkKind::Crate => "crate",
            LandmarkKind::Block => "block",
            LandmarkKind::Panel => "panel",
            LandmarkKind::Drum => "drum",
            LandmarkKind::Pillar => "pillar",
        }
    }
}

/// One landmark: a prism standing on the floor.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Landmark {
    /// What it is.
    pub kind: LandmarkKind,
    /// Centre, x in metres.
    pub x_m: f32,
    /// Centre, y in metres.
    pub y_m: f32,
    /// Footprint.
    pub shape: Shape,
    /// Height above the floor in metres.
    pub height_m: f32,
    /// Colours and pattern of its sides.
    pub appearance: Appearance,
    /// True when this landmark copies kind, size and look of an earlier one.
    pub twin_of: Option<usize>,
}

/// A generated (or hand-made) world. Immutable once built.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct World {
    seed: u64,
    landmarks: Vec<Landmark>,
    atmosphere: Atmosphere,
}

impl World {
    /// The seed this world was made from.
    pub fn seed(&self) -> u64 {
        self.seed
    }

    /// The landmarks, in generation order.
    pub fn landmarks(&self) -> &[Landmark] {
        &self.landmarks
    }

    /// Floor and sky colours and the sun direction.
    pub fn atmosphere(&self) -> &Atmosphere {
        &self.atmosphere
    }

    /// The four walls and their looks, in the order of [`Side::ALL`].
    pub fn walls(&self) -> [(Side, Appearance); 4] {
        Side::ALL.map(|s| (s, s.appearance()))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::error::SimError;

    #[test]
    fn generated_landmarks_keep_the_minimum_gap_to_each_other_and_the_walls() {
        for seed in 0..50 {
            let w = World::generate(seed);
            let ls = w.landmarks();
            assert!(ls.len() >= 8, "seed {seed}: only {} landmarks", ls.len());
            for (i, a) in ls.iter().enumerate() {
                let ra = a.shape.bounding_radius_m();
                assert!(a.x_m - ra >= MIN_LANDMARK_GAP_M - 1e-4);
                assert!(a.y_m + ra <= WORLD_SIZE_M - MIN_LANDMARK_GAP_M + 1e-4);
                for b in &ls[i + 1..] {
                    let d = ((a.x_m - b.x_m).powi(2) + (a.y_m - b.y_m).powi(2)).sqrt();
                    assert!(d >= ra + b.shape.bounding_radius_m() + MIN_LANDMARK_GAP_M - 1e-4);
                }
            }
        }
    }

    #[test]
    fn generated_worlds_use_every_kind_and_contain_twins() {
        let mut kinds = std::collections::HashSet::new();
        let mut twins = 0;
        for seed in 0..30 {
            for l in World::generate(seed).landmarks() {
                kinds.insert(l.kind);
                twins += usize::from(l.twin_of.is_some());
            }
        }
        assert_eq!(kinds.len(), 5);
        assert!(twins > 20);
    }

    #[test]
    fn box_distance_is_zero_on_the_surface_and_negative_inside() {
        let l = Landmark {
            kind: LandmarkKind::Crate,
            x_m: 5.0,
            y_m: 5.0,
            shape: Shape::Box {
                half_length_m: 1.0,
                half_width_m: 0.5,
                yaw_rad: std::f32::consts::FRAC_PI_2,
            },
            height_m: 1.0,
            appearance: Side::North.appearance(),
            twin_of: None,
        };
        // Rotated by 90°: the long axis points north.
        assert!(distance_to_landmark_m(&l, 5.0, 6.0).abs() < 1e-5);
        assert!(distance_to_landmark_m(&l, 5.5, 5.0).abs() < 1e-5);
        assert!(distance_to_landmark_m(&l, 5.0, 5.0) < 0.0);
        assert!((distance_to_landmark_m(&l, 7.5, 5.0) - 2.0).abs() < 1e-5);
    }

    #[test]
    fn hand_made_landmark_outside_the_arena_is_rejected() {
        let mut l = World::generate(1).landmarks()[0];
        l.x_m = -1.0;
        assert!(matches!(
            World::from_landmarks(1, vec![l]),
            Err(SimError::InvalidLandmark { index: 0, .. })
        ));
    }

    #[test]
    fn non_finite_positions_are_never_free() {
        let w = World::generate(3);
        assert!(!w.is_disk_free(f32::NAN, 5.0, 0.2));
        assert!(!w.is_disk_free(5.0, f32::INFINITY, 0.2));
    }
}
