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

use serde::Serialize;

use crate::error::{Result, SimError};
use crate::rng::SplitMix64;
use crate::robot::Pose;

/// Side length of the square arena in metres.
pub const WORLD_SIZE_M: f32 = 20.0;
/// Height of the boundary walls in metres.
pub const WALL_HEIGHT_M: f32 = 2.0;
/// Smallest gap kept between two landmarks (and between a landmark and a wall), in metres:
/// wide enough for the robot ([`crate::robot::ROBOT_RADIUS_M`]) to drive through.
pub const MIN_LANDMARK_GAP_M: f32 = 0.8;

/// An sRGB colour.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize)]
pub struct Rgb(pub [u8; 3]);

impl Rgb {
    /// The colour as floats in `[0, 255]`.
    pub fn to_f32(self) -> [f32; 3] {
        [
            f32::from(self.0[0]),
            f32::from(self.0[1]),
            f32::from(self.0[2]),
        ]
    }

    /// The colour scaled by `k` (clamped to the u8 range).
    pub fn scaled(self, k: f32) -> Rgb {
        let c = self.to_f32();
        Rgb([to_u8(c[0] * k), to_u8(c[1] * k), to_u8(c[2] * k)])
    }
}

/// Rounds and clamps a float to `u8`.
pub(crate) fn to_u8(v: f32) -> u8 {
    // `as` saturates and maps NaN to 0.
    (v + 0.5) as u8
}

/// How a surface alternates between its primary and secondary colour. Coordinates are `u`
/// (metres along the surface, horizontally) and `z` (metres above the floor).
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub enum Pattern {
    /// Primary colour everywhere.
    Solid,
    /// Horizontal stripes of the given period (half primary, half secondary).
    HorizontalStripes {
        /// Stripe period in metres.
        period_m: f32,
    },
    /// Vertical stripes of the given period.
    VerticalStripes {
        /// Stripe period in metres.
        period_m: f32,
    },
    /// A checkerboard with square cells of the given size.
    Checker {
        /// Cell size in metres.
        cell_m: f32,
    },
    /// One horizontal band of secondary colour.
    Band {
        /// Lower edge of the band above the floor, in metres.
        bottom_m: f32,
        /// Upper edge of the band above the floor, in metres.
        top_m: f32,
    },
}

impl Pattern {
    /// True where the surface shows its secondary colour.
    #[inline]
    pub fn is_secondary(&self, u_m: f32, z_m: f32) -> bool {
        match *self {
            Pattern::Solid => false,
            Pattern::HorizontalStripes { period_m } => parity(z_m / period_m),
            Pattern::VerticalStripes { period_m } => parity(u_m / period_m),
            Pattern::Checker { cell_m } => parity(u_m / cell_m) ^ parity(z_m / cell_m),
            Pattern::Band { bottom_m, top_m } => z_m >= bottom_m && z_m < top_m,
        }
    }

    /// True when the pattern depends on the horizontal coordinate `u`.
    pub fn uses_u(&self) -> bool {
        matches!(
            self,
            Pattern::VerticalStripes { .. } | Pattern::Checker { .. }
        )
    }

    /// True when the pattern does not change with height (so a whole column has one colour).
    pub fn is_constant_in_z(&self) -> bool {
        matches!(self, Pattern::Solid | Pattern::VerticalStripes { .. })
    }
}

/// Odd/even of `floor(v)`.
#[inline]
fn parity(v: f32) -> bool {
    (libm::floorf(v) as i32) & 1 == 1
}

/// The look of a surface: two colours and a pattern.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Appearance {
    /// Main colour.
    pub primary: Rgb,
    /// Colour of the pattern's marks.
    pub secondary: Rgb,
    /// How the two colours alternate.
    pub pattern: Pattern,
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

    /// The look of this wall. It is the same in every world, so that the camera's notion of
    /// north is shared across worlds: north red with white vertical stripes, east blue with
    /// horizontal stripes, south yellow checker, west green with a white band.
    pub fn appearance(self) -> Appearance {
        match self {
            Side::North => Appearance {
                primary: Rgb([190, 45, 40]),
                secondary: Rgb([235, 225, 215]),
                pattern: Pattern::VerticalStripes { period_m: 1.25 },
            },
            Side::East => Appearance {
                primary: Rgb([40, 70, 180]),
                secondary: Rgb([140, 175, 235]),
                pattern: Pattern::HorizontalStripes { period_m: 0.5 },
            },
            Side::South => Appearance {
                primary: Rgb([220, 185, 50]),
                secondary: Rgb([90, 70, 30]),
                pattern: Pattern::Checker { cell_m: 0.5 },
            },
            Side::West => Appearance {
                primary: Rgb([50, 150, 70]),
                secondary: Rgb([235, 240, 230]),
                pattern: Pattern::Band {
                    bottom_m: 0.6,
                    top_m: 1.1,
                },
            },
        }
    }
}

/// Colours of the floor and the sky of one world.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Atmosphere {
    /// The two tile colours of the 1 m floor checkerboard.
    pub floor: [Rgb; 2],
    /// Sky colour straight up.
    pub sky_zenith: Rgb,
    /// Sky colour at the horizon (also the colour distant things fade to).
    pub sky_horizon: Rgb,
    /// Azimuth of the sun glow in the sky and of the light that shades the sides of things,
    /// counter-clockwise from east, in radians.
    pub sun_azimuth_rad: f32,
}

/// A generated (or hand-made) world. Immutable once built.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct World {
    seed: u64,
    landmarks: Vec<Landmark>,
    atmosphere: Atmosphere,
}

/// Saturated, mutually distinct landmark colours.
const PALETTE: [Rgb; 12] = [
    Rgb([220, 60, 60]),
    Rgb([240, 140, 40]),
    Rgb([240, 220, 60]),
    Rgb([120, 200, 60]),
    Rgb([40, 170, 110]),
    Rgb([50, 190, 200]),
    Rgb([60, 110, 220]),
    Rgb([130, 80, 210]),
    Rgb([210, 80, 190]),
    Rgb([245, 245, 240]),
    Rgb([40, 40, 45]),
    Rgb([150, 100, 60]),
];

/// Sub-streams of a world's seed.
const STREAM_LANDMARKS: u64 = 1;
const STREAM_ATMOSPHERE: u64 = 2;
const STREAM_SPAWN: u64 = 3;

/// Landmark count range (inclusive) of generated worlds.
const MIN_LANDMARKS: u64 = 12;
const MAX_LANDMARKS: u64 = 20;
/// Placement attempts per landmark before it is dropped.
const PLACEMENT_ATTEMPTS: u32 = 200;
/// Probability that a landmark copies an earlier one's kind, size and look.
const TWIN_PROBABILITY: f32 = 0.25;

impl World {
    /// Generates the world of `seed`. The same seed always gives the same world, on every
    /// machine: 12 to 20 landmarks (fewer only if placement fails, which is rare) with at least
    /// [`MIN_LANDMARK_GAP_M`] between any two and between any landmark and the walls.
    pub fn generate(seed: u64) -> World {
        let mut rng = SplitMix64::for_stream(seed, STREAM_LANDMARKS);
        let target = MIN_LANDMARKS + rng.below(MAX_LANDMARKS - MIN_LANDMARKS + 1);
        let mut landmarks: Vec<Landmark> = Vec::with_capacity(target as usize);
        for _ in 0..target {
            let template = if !landmarks.is_empty() && rng.chance(TWIN_PROBABILITY) {
                let i = rng.below(landmarks.len() as u64) as usize;
                let mut t = landmarks[i];
                // A twin keeps size and look but not the orientation of a box.
                if let Shape::Box { yaw_rad, .. } = &mut t.shape {
                    *yaw_rad = random_yaw(&mut rng);
                }
                t.twin_of = Some(t.twin_of.unwrap_or(i));
                t
            } else {
                random_landmark(&mut rng)
            };
            if let Some(l) = place(&mut rng, template, &landmarks) {
                landmarks.push(l);
            }
        }
        World {
            seed,
            landmarks,
            atmosphere: random_atmosphere(seed),
        }
    }

    /// Builds a world from hand-made landmarks (for tests and experiments) with the atmosphere
    /// of `seed`. Landmarks must be finite, of positive size, and have their centre inside the
    /// arena; overlap is allowed.
    pub fn from_landmarks(seed: u64, landmarks: Vec<Landmark>) -> Result<World> {
        for (index, l) in landmarks.iter().enumerate() {
            let bad = |reason: &str| SimError::InvalidLandmark {
                index,
                reason: reason.to_string(),
            };
            let dims_ok = match l.shape {
                Shape::Box {
                    half_length_m,
                    half_width_m,
                    yaw_rad,
                } => {
                    half_length_m.is_finite()
                        && half_width_m.is_finite()
                        && yaw_rad.is_finite()
                        && half_length_m > 0.0
                        && half_width_m > 0.0
                }
                Shape::Cylinder { radius_m } => radius_m.is_finite() && radius_m > 0.0,
            };
            if !dims_ok {
                return Err(bad("sizes must be finite and positive"));
            }
            if !(l.height_m.is_finite() && l.height_m > 0.0) {
                return Err(bad("height must be finite and positive"));
            }
            if !(l.x_m > 0.0 && l.x_m < WORLD_SIZE_M && l.y_m > 0.0 && l.y_m < WORLD_SIZE_M) {
                return Err(bad("centre must lie inside the arena (0, 20) m"));
            }
        }
        Ok(World {
            seed,
            landmarks,
            atmosphere: random_atmosphere(seed),
        })
    }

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

    /// A free pose for a robot of `radius_m` (plus `margin_m` of extra clearance) drawn from
    /// `rng`, with a uniformly random heading.
    pub fn sample_free_pose(
        &self,
        rng: &mut SplitMix64,
        radius_m: f32,
        margin_m: f32,
    ) -> Result<Pose> {
        const ATTEMPTS: u32 = 10_000;
        let r = radius_m + margin_m.max(0.0);
        for _ in 0..ATTEMPTS {
            let x = rng.range_f32(r, WORLD_SIZE_M - r);
            let y = rng.range_f32(r, WORLD_SIZE_M - r);
            let yaw = random_yaw(rng);
            if self.is_disk_free(x, y, r) {
                return Ok(Pose::new(x, y, yaw));
            }
        }
        Err(SimError::NoFreePose {
            radius_m: r,
            attempts: ATTEMPTS,
        })
    }

    /// The world's default spawn pose: a deterministic free pose with at least 0.5 m of
    /// clearance around a robot of `radius_m`.
    pub fn spawn_pose(&self, radius_m: f32) -> Result<Pose> {
        let mut rng = SplitMix64::for_stream(self.seed, STREAM_SPAWN);
        self.sample_free_pose(&mut rng, radius_m, 0.5)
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

fn random_yaw(rng: &mut SplitMix64) -> f32 {
    rng.range_f32(-std::f32::consts::PI, std::f32::consts::PI)
}

fn random_appearance(rng: &mut SplitMix64) -> Appearance {
    let p = rng.below(PALETTE.len() as u64) as usize;
    // Secondary: another palette colour at least 3 steps away, so the pattern shows.
    let s = (p + 3 + rng.below(PALETTE.len() as u64 - 5) as usize) % PALETTE.len();
    let pattern = match rng.below(5) {
        0 => Pattern::Solid,
        1 => Pattern::HorizontalStripes {
            period_m: rng.range_f32(0.2, 0.5),
        },
        2 => Pattern::VerticalStripes {
            period_m: rng.range_f32(0.2, 0.5),
        },
        3 => Pattern::Checker {
            cell_m: rng.range_f32(0.2, 0.4),
        },
        _ => {
            let bottom_m = rng.range_f32(0.1, 0.5);
            Pattern::Band {
                bottom_m,
                top_m: bottom_m + rng.range_f32(0.15, 0.35),
            }
        }
    };
    Appearance {
        primary: PALETTE[p],
        secondary: PALETTE[s],
        pattern,
    }
}

fn random_landmark(rng: &mut SplitMix64) -> Landmark {
    let roll = rng.below(100);
    let (kind, shape, height_m) = if roll < 28 {
        (
            LandmarkKind::Crate,
            Shape::Box {
                half_length_m: rng.range_f32(0.3, 0.8),
                half_width_m: rng.range_f32(0.3, 0.8),
                yaw_rad: random_yaw(rng),
            },
            rng.range_f32(0.5, 1.2),
        )
    } else if roll < 43 {
        (
            LandmarkKind::Block,
            Shape::Box {
                half_length_m: rng.range_f32(0.5, 1.2),
                half_width_m: rng.range_f32(0.4, 1.0),
                yaw_rad: random_yaw(rng),
            },
            rng.range_f32(1.6, 2.8),
        )
    } else if roll < 55 {
        (
            LandmarkKind::Panel,
            Shape::Box {
                half_length_m: rng.range_f32(1.0, 2.0),
                half_width_m: rng.range_f32(0.08, 0.15),
                yaw_rad: random_yaw(rng),
            },
            rng.range_f32(1.2, 2.2),
        )
    } else if roll < 80 {
        (
            LandmarkKind::Drum,
            Shape::Cylinder {
                radius_m: rng.range_f32(0.3, 0.7),
            },
            rng.range_f32(0.6, 1.4),
        )
    } else {
        (
            LandmarkKind::Pillar,
            Shape::Cylinder {
                radius_m: rng.range_f32(0.12, 0.25),
            },
            rng.range_f32(2.5, 3.5),
        )
    };
    Landmark {
        kind,
        x_m: 0.0,
        y_m: 0.0,
        shape,
        height_m,
        appearance: random_appearance(rng),
        twin_of: None,
    }
}

/// Finds a position for `template` that keeps [`MIN_LANDMARK_GAP_M`] to every placed landmark
/// (bounding circles) and to the walls, or `None` after [`PLACEMENT_ATTEMPTS`] tries.
fn place(rng: &mut SplitMix64, template: Landmark, placed: &[Landmark]) -> Option<Landmark> {
    let r = template.shape.bounding_radius_m();
    let margin = r + MIN_LANDMARK_GAP_M;
    for _ in 0..PLACEMENT_ATTEMPTS {
        let x = rng.range_f32(margin, WORLD_SIZE_M - margin);
        let y = rng.range_f32(margin, WORLD_SIZE_M - margin);
        let clear = placed.iter().all(|o| {
            let min = r + o.shape.bounding_radius_m() + MIN_LANDMARK_GAP_M;
            let (dx, dy) = (x - o.x_m, y - o.y_m);
            dx * dx + dy * dy >= min * min
        });
        if clear {
            return Some(Landmark {
                x_m: x,
                y_m: y,
                ..template
            });
        }
    }
    None
}

fn random_atmosphere(seed: u64) -> Atmosphere {
    let mut rng = SplitMix64::for_stream(seed, STREAM_ATMOSPHERE);
    // A neutral grey-brown floor with a slight per-world tint, unlike any wall colour.
    let grey = rng.range_f32(95.0, 125.0);
    let base = [
        grey + rng.range_f32(0.0, 12.0),
        grey + rng.range_f32(-4.0, 6.0),
        grey + rng.range_f32(-12.0, 0.0),
    ];
    let light = Rgb(base.map(|c| to_u8(c * 1.3)));
    let dark = Rgb(base.map(to_u8));
    let zenith = Rgb([
        to_u8(rng.range_f32(40.0, 80.0)),
        to_u8(rng.range_f32(90.0, 130.0)),
        to_u8(rng.range_f32(170.0, 220.0)),
    ]);
    let horizon = Rgb([
        to_u8(rng.range_f32(185.0, 215.0)),
        to_u8(rng.range_f32(200.0, 225.0)),
        to_u8(rng.range_f32(220.0, 240.0)),
    ]);
    Atmosphere {
        floor: [light, dark],
        sky_zenith: zenith,
        sky_horizon: horizon,
        sun_azimuth_rad: random_yaw(&mut rng),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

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
