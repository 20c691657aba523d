//! Procedural generation: the landmarks, atmosphere and spawn pose of a world from its seed.

use plan8_core::rng::SplitMix64;

use super::appearance::{Appearance, Atmosphere, PALETTE, Pattern, Rgb, to_u8};
use super::geometry::{Pose, Shape, WORLD_SIZE_M};
use super::{Landmark, LandmarkKind, World};
use crate::error::{Result, SimError};

/// Smallest gap kept between two landmarks (and between a landmark and a wall), in metres:
/// wide enough for the robot ([`crate::robot::ROBOT_RADIUS_M`]) to drive through.
pub const MIN_LANDMARK_GAP_M: f32 = 0.8;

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
