//! How a world looks: colours, surface patterns, the walls' fixed looks, floor and sky.

use serde::Serialize;

use super::Side;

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

impl Side {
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

/// Saturated, mutually distinct landmark colours.
pub(super) const PALETTE: [Rgb; 12] = [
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
