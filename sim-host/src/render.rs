//! The robot's camera: a first-person raycasting renderer.
//!
//! One ray per image column, cast in the floor plane; every landmark the ray meets before the
//! boundary wall is collected, and the column is painted back to front (sky and floor, wall,
//! then landmarks from far to near), so that near landmarks occlude far ones and a low crate
//! lets the camera see what stands behind it. Heights are projected with a pinhole model
//! (square pixels, horizon in the middle row, camera [`CAMERA_HEIGHT_M`] above the floor).
//! Depth is the perpendicular distance along the optical axis, so straight walls stay straight
//! (no fish-eye).
//!
//! Appearance: surfaces carry their [`Pattern`](crate::world::Pattern); sides of things are shaded by the angle to the
//! world's sun (so each face of a box, and each wall, has its own brightness); the floor is a
//! 0.5 m checkerboard whose tiles have a pseudo-random brightness, so that motion and position
//! are visible on it; the sky is a vertical gradient with a glow toward the sun; everything
//! fades toward the horizon colour with distance.
//!
//! The output is RGB u8, row-major height × width × 3, top row first, left column first.
//! Rendering allocates nothing after the first frame of a given world size.

use crate::error::{Result, SimError};
use crate::frame::Frame;
use crate::robot::CAMERA_HEIGHT_M;
use crate::world::Pose;
use crate::world::{Appearance, Rgb, Shape, WALL_HEIGHT_M, WORLD_SIZE_M, World, to_u8};

/// Distance in metres over which things fade to `1 - 1/e` of the way to the horizon colour.
pub const FOG_DISTANCE_M: f32 = 45.0;
/// Edge of the floor checkerboard tiles in metres.
pub const FLOOR_TILE_M: f32 = 0.5;

/// Camera intrinsics and mounting.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CameraConfig {
    /// Image width in pixels (8 to 1024).
    pub width: u32,
    /// Image height in pixels (8 to 1024).
    pub height: u32,
    /// Horizontal field of view in radians (0.1 to 3.0).
    pub hfov_rad: f32,
    /// Height of the optical centre above the floor in metres (0.05 to `WALL_HEIGHT_M`).
    pub height_m: f32,
}

impl Default for CameraConfig {
    /// 64 × 64 pixels, 90° horizontal field of view, mounted at [`CAMERA_HEIGHT_M`].
    fn default() -> Self {
        Self {
            width: 64,
            height: 64,
            hfov_rad: std::f32::consts::FRAC_PI_2,
            height_m: CAMERA_HEIGHT_M,
        }
    }
}

impl CameraConfig {
    /// The default camera at another resolution.
    pub fn with_resolution(width: u32, height: u32) -> Self {
        Self {
            width,
            height,
            ..Self::default()
        }
    }

    /// The default camera at the resolution an encoder takes: `image` is its (height, width)
    /// in pixels, `None` (an encoder that does not say) meaning 64 × 64.
    pub fn for_encoder_image(image: Option<(usize, usize)>) -> Result<Self> {
        let (h, w) = image.unwrap_or((64, 64));
        match (u32::try_from(w), u32::try_from(h)) {
            (Ok(width), Ok(height)) => Ok(Self::with_resolution(width, height)),
            // Beyond u32: report it saturated; `validate` refuses anything over 1024 anyway.
            _ => Err(SimError::InvalidResolution {
                width: u32::try_from(w).unwrap_or(u32::MAX),
                height: u32::try_from(h).unwrap_or(u32::MAX),
            }),
        }
    }

    /// Checks every field against its documented range.
    pub fn validate(&self) -> Result<()> {
        if !(8..=1024).contains(&self.width) || !(8..=1024).contains(&self.height) {
            return Err(SimError::InvalidResolution {
                width: self.width,
                height: self.height,
            });
        }
        if !(self.hfov_rad.is_finite() && (0.1..=3.0).contains(&self.hfov_rad)) {
            return Err(SimError::InvalidCamera {
                name: "horizontal field of view (rad)",
                expected: "[0.1, 3.0]",
                found: self.hfov_rad,
            });
        }
        if !(self.height_m.is_finite() && (0.05..=WALL_HEIGHT_M).contains(&self.height_m)) {
            return Err(SimError::InvalidCamera {
                name: "height above floor (m)",
                expected: "[0.05, 2.0]",
                found: self.height_m,
            });
        }
        Ok(())
    }

    /// Bytes of one frame (`width * height * 3`).
    pub fn frame_bytes(&self) -> usize {
        self.width as usize * self.height as usize * 3
    }
}

/// A landmark transformed for one frame.
#[derive(Clone, Copy, Debug)]
struct Prepared {
    /// Centre relative to the camera.
    qx: f32,
    qy: f32,
    kind: PreparedShape,
    height_m: f32,
    appearance: Appearance,
}

#[derive(Clone, Copy, Debug)]
enum PreparedShape {
    Cylinder {
        radius_m: f32,
        /// `|q|² - r²` (negative when the camera is inside).
        c: f32,
    },
    Box {
        /// Box axis (cos, sin of its yaw).
        ax: f32,
        ay: f32,
        hx: f32,
        hy: f32,
        /// Camera position in the box frame.
        px: f32,
        py: f32,
    },
}

/// One ray–surface intersection.
#[derive(Clone, Copy, Debug)]
struct Hit {
    /// Perpendicular depth.
    t: f32,
    /// Horizontal texture coordinate (metres along the surface).
    u: f32,
    /// Surface normal (unit, world frame).
    nx: f32,
    ny: f32,
    height_m: f32,
    appearance: Appearance,
}

/// The camera renderer. Create once per resolution and reuse: it keeps per-column and per-row
/// tables and scratch space.
#[derive(Clone, Debug)]
pub struct Renderer {
    config: CameraConfig,
    focal_px: f32,
    /// Per column: lateral offset of the ray at unit depth (positive to the right).
    column_offsets: Vec<f32>,
    /// Per row: vertical offset of the pixel centre at unit depth (positive downward).
    row_offsets: Vec<f32>,
    /// Per row: fog-free floor depth (rows below the horizon) — `height_m / row_offset`.
    floor_depth: Vec<f32>,
    prepared: Vec<Prepared>,
    hits: Vec<Hit>,
    /// Per row (this frame's world): sky colour, or floor fog multiplier and offset.
    row_colour: Vec<[f32; 3]>,
    row_fog_keep: Vec<f32>,
}

impl Renderer {
    /// A renderer for `config` (validated).
    pub fn new(config: CameraConfig) -> Result<Renderer> {
        config.validate()?;
        let (w, h) = (config.width as f32, config.height as f32);
        let focal_px = 0.5 * w / libm::tanf(0.5 * config.hfov_rad);
        let column_offsets = (0..config.width)
            .map(|c| (c as f32 + 0.5 - 0.5 * w) / focal_px)
            .collect();
        let row_offsets: Vec<f32> = (0..config.height)
            .map(|r| (r as f32 + 0.5 - 0.5 * h) / focal_px)
            .collect();
        let floor_depth = row_offsets
            .iter()
            .map(|&v| {
                if v > 0.0 {
                    config.height_m / v
                } else {
                    f32::INFINITY
                }
            })
            .collect();
        Ok(Renderer {
            config,
            focal_px,
            column_offsets,
            row_offsets,
            floor_depth,
            prepared: Vec::new(),
            hits: Vec::new(),
            row_colour: vec![[0.0; 3]; config.height as usize],
            row_fog_keep: vec![0.0; config.height as usize],
        })
    }

    /// The camera this renderer draws for.
    pub fn config(&self) -> &CameraConfig {
        &self.config
    }

    /// Renders the view from `pose` into a new frame.
    pub fn render(&mut self, world: &World, pose: Pose) -> Result<Frame> {
        let mut frame = Frame::black(self.config.width, self.config.height);
        self.render_into(world, pose, frame.as_bytes_mut())?;
        Ok(frame)
    }

    /// Renders the view from `pose` into `out`, which must hold exactly
    /// [`CameraConfig::frame_bytes`] bytes (HWC RGB). Any finite pose renders, even one outside
    /// the arena or inside a landmark (whose sides are then not drawn).
    pub fn render_into(&mut self, world: &World, pose: Pose, out: &mut [u8]) -> Result<()> {
        let expected = self.config.frame_bytes();
        if out.len() != expected {
            return Err(SimError::BufferSize {
                expected,
                found: out.len(),
            });
        }
        let pose = pose.check_finite()?;
        self.prepare(world, pose);

        let atmosphere = world.atmosphere();
        let (sun_x, sun_y) = (
            libm::cosf(atmosphere.sun_azimuth_rad),
            libm::sinf(atmosphere.sun_azimuth_rad),
        );
        let horizon = atmosphere.sky_horizon.to_f32();
        let floor_tiles = [atmosphere.floor[0].to_f32(), atmosphere.floor[1].to_f32()];
        let (fx, fy) = (libm::cosf(pose.yaw_rad), libm::sinf(pose.yaw_rad));
        // Right of the camera is forward rotated by -90°.
        let (rx, ry) = (fy, -fx);
        let width = self.config.width as usize;
        let height = self.config.height as usize;
        let cam_h = self.config.height_m;

        for col in 0..width {
            let s = self.column_offsets[col];
            let (dx, dy) = (fx + s * rx, fy + s * ry);
            let inv_len = 1.0 / (dx * dx + dy * dy).sqrt();

            // Boundary walls.
            let (t_wall, wall_u, side_index) = wall_hit(pose.x_m, pose.y_m, dx, dy);
            let wall_app = crate::world::Side::ALL[side_index].appearance();
            let (wnx, wny) = WALL_NORMALS[side_index];

            // Landmarks in front of the wall, far to near.
            self.hits.clear();
            for p in &self.prepared {
                if let Some(hit) = intersect(p, dx, dy)
                    && hit.t < t_wall
                {
                    self.hits.push(hit);
                }
            }
            self.hits.sort_unstable_by(|a, b| b.t.total_cmp(&a.t));

            // Sky above the wall, floor below it.
            let (wall_top, wall_bottom) = self.span_rows(t_wall, WALL_HEIGHT_M);
            let sun_dot = (dx * sun_x + dy * sun_y) * inv_len;
            let glow = sun_glow(sun_dot);
            for row in 0..wall_top {
                let c = self.row_colour[row];
                let fade = 1.0 - 0.5 * (row as f32 / (0.5 * height as f32));
                let g = glow * fade.max(0.5);
                put(
                    out,
                    (row * width + col) * 3,
                    [c[0] + g, c[1] + g * 0.9, c[2] + g * 0.6],
                );
            }
            for row in wall_bottom.max(wall_top)..height {
                let t = self.floor_depth[row];
                let (x, y) = (pose.x_m + t * dx, pose.y_m + t * dy);
                let (ix, iy) = (
                    libm::floorf(x / FLOOR_TILE_M) as i32,
                    libm::floorf(y / FLOOR_TILE_M) as i32,
                );
                let base = floor_tiles[((ix ^ iy) & 1) as usize];
                let k = tile_brightness(ix, iy) * self.row_fog_keep[row];
                let add = self.row_colour[row];
                put(
                    out,
                    (row * width + col) * 3,
                    [
                        base[0] * k + add[0],
                        base[1] * k + add[1],
                        base[2] * k + add[2],
                    ],
                );
            }

            let wall = Hit {
                t: t_wall,
                u: wall_u,
                nx: wnx,
                ny: wny,
                height_m: WALL_HEIGHT_M,
                appearance: wall_app,
            };
            self.draw_surface(out, col, &wall, sun_x, sun_y, horizon, cam_h);
            for i in 0..self.hits.len() {
                let hit = self.hits[i];
                self.draw_surface(out, col, &hit, sun_x, sun_y, horizon, cam_h);
            }
        }
        Ok(())
    }

    /// Transforms the landmarks into the camera's neighbourhood and fills the per-row colour
    /// tables for this world.
    fn prepare(&mut self, world: &World, pose: Pose) {
        self.prepared.clear();
        for l in world.landmarks() {
            let (qx, qy) = (l.x_m - pose.x_m, l.y_m - pose.y_m);
            let kind = match l.shape {
                Shape::Cylinder { radius_m } => PreparedShape::Cylinder {
                    radius_m,
                    c: qx * qx + qy * qy - radius_m * radius_m,
                },
                Shape::Box {
                    half_length_m,
                    half_width_m,
                    yaw_rad,
                } => {
                    let (ax, ay) = (libm::cosf(yaw_rad), libm::sinf(yaw_rad));
                    // Camera relative to the box centre, in the box frame.
                    PreparedShape::Box {
                        ax,
                        ay,
                        hx: half_length_m,
                        hy: half_width_m,
                        px: -(ax * qx + ay * qy),
                        py: -(-ay * qx + ax * qy),
                    }
                }
            };
            self.prepared.push(Prepared {
                qx,
                qy,
                kind,
                height_m: l.height_m,
                appearance: l.appearance,
            });
        }

        let atmosphere = world.atmosphere();
        let zenith = atmosphere.sky_zenith.to_f32();
        let horizon = atmosphere.sky_horizon.to_f32();
        let half = 0.5 * self.config.height as f32;
        for row in 0..self.config.height as usize {
            let v = self.row_offsets[row];
            if v <= 0.0 {
                // Sky: horizon colour at the middle row, zenith colour at the top.
                let g = (-v * self.focal_px / half).clamp(0.0, 1.0);
                self.row_colour[row] = lerp3(horizon, zenith, g);
                self.row_fog_keep[row] = 0.0;
            } else {
                let keep = fog_keep(self.floor_depth[row]);
                self.row_fog_keep[row] = keep;
                self.row_colour[row] = horizon.map(|c| c * (1.0 - keep));
            }
        }
    }

    /// Rows `[top, bottom)` covered by a surface from the floor to `height_m` at depth `t`.
    fn span_rows(&self, t: f32, height_m: f32) -> (usize, usize) {
        let half = 0.5 * self.config.height as f32;
        let v_top = (self.config.height_m - height_m) / t;
        let v_bottom = self.config.height_m / t;
        let top = libm::ceilf(v_top * self.focal_px + half - 0.5);
        let bottom = libm::floorf(v_bottom * self.focal_px + half - 0.5) + 1.0;
        let clamp = |v: f32| v.clamp(0.0, self.config.height as f32) as usize;
        (clamp(top), clamp(bottom))
    }

    /// Paints one vertical surface span of column `col`.
    #[allow(clippy::too_many_arguments)]
    fn draw_surface(
        &self,
        out: &mut [u8],
        col: usize,
        hit: &Hit,
        sun_x: f32,
        sun_y: f32,
        horizon: [f32; 3],
        cam_h: f32,
    ) {
        let (top, bottom) = self.span_rows(hit.t, hit.height_m);
        if top >= bottom {
            return;
        }
        let shade = 0.55 + 0.45 * (0.5 + 0.5 * (hit.nx * sun_x + hit.ny * sun_y));
        let keep = fog_keep(hit.t);
        let tone = |c: Rgb| {
            let f = c.to_f32();
            let k = shade * keep;
            [
                to_u8(f[0] * k + horizon[0] * (1.0 - keep)),
                to_u8(f[1] * k + horizon[1] * (1.0 - keep)),
                to_u8(f[2] * k + horizon[2] * (1.0 - keep)),
            ]
        };
        let colours = [tone(hit.appearance.primary), tone(hit.appearance.secondary)];
        let width = self.config.width as usize;
        let pattern = hit.appearance.pattern;
        if pattern.is_constant_in_z() {
            let c = colours[usize::from(pattern.is_secondary(hit.u, 0.0))];
            for row in top..bottom {
                let i = (row * width + col) * 3;
                out[i..i + 3].copy_from_slice(&c);
            }
        } else {
            for row in top..bottom {
                let z = cam_h - self.row_offsets[row] * hit.t;
                let c = colours[usize::from(pattern.is_secondary(hit.u, z))];
                let i = (row * width + col) * 3;
                out[i..i + 3].copy_from_slice(&c);
            }
        }
    }
}

/// Inward normals of the walls, in the order of [`crate::world::Side::ALL`].
const WALL_NORMALS: [(f32, f32); 4] = [(0.0, -1.0), (-1.0, 0.0), (0.0, 1.0), (1.0, 0.0)];

/// Depth, texture coordinate and side index of the boundary wall hit by a ray from (x, y).
fn wall_hit(x: f32, y: f32, dx: f32, dy: f32) -> (f32, f32, usize) {
    let s = WORLD_SIZE_M;
    let (tx, side_x) = if dx > 0.0 {
        ((s - x) / dx, 1)
    } else if dx < 0.0 {
        (-x / dx, 3)
    } else {
        (f32::INFINITY, 1)
    };
    let (ty, side_y) = if dy > 0.0 {
        ((s - y) / dy, 0)
    } else if dy < 0.0 {
        (-y / dy, 2)
    } else {
        (f32::INFINITY, 0)
    };
    let (t, side) = if tx < ty { (tx, side_x) } else { (ty, side_y) };
    // A camera outside the arena still gets a positive depth.
    let t = if t.is_finite() { t.max(1e-3) } else { 1e3 };
    let (hx, hy) = (x + t * dx, y + t * dy);
    let u = match side {
        0 => hx,
        1 => s - hy,
        2 => s - hx,
        _ => hy,
    };
    (t, u, side)
}

/// Intersects a column ray (direction `d`, unnormalised, depth = parameter) with a landmark.
#[inline]
fn intersect(p: &Prepared, dx: f32, dy: f32) -> Option<Hit> {
    const EPS: f32 = 1e-4;
    match p.kind {
        PreparedShape::Cylinder { radius_m, c } => {
            if c <= 0.0 {
                return None;
            }
            let a = dx * dx + dy * dy;
            let b = dx * p.qx + dy * p.qy;
            if b <= 0.0 {
                return None;
            }
            let disc = b * b - a * c;
            if disc < 0.0 {
                return None;
            }
            let t = (b - disc.sqrt()) / a;
            if t <= EPS {
                return None;
            }
            let nx = (t * dx - p.qx) / radius_m;
            let ny = (t * dy - p.qy) / radius_m;
            let u = if p.appearance.pattern.uses_u() {
                radius_m * (libm::atan2f(ny, nx) + std::f32::consts::PI)
            } else {
                0.0
            };
            Some(Hit {
                t,
                u,
                nx,
                ny,
                height_m: p.height_m,
                appearance: p.appearance,
            })
        }
        PreparedShape::Box {
            ax,
            ay,
            hx,
            hy,
            px,
            py,
        } => {
            // Ray direction in the box frame.
            let lx = ax * dx + ay * dy;
            let ly = -ay * dx + ax * dy;
            let (nx0, fx0) = slab(px, lx, hx)?;
            let (ny0, fy0) = slab(py, ly, hy)?;
            let enter = nx0.max(ny0);
            let exit = fx0.min(fy0);
            if enter > exit || enter <= EPS {
                return None;
            }
            let (nlx, nly, u) = if nx0 > ny0 {
                let sx = if lx > 0.0 { -1.0 } else { 1.0 };
                (sx, 0.0, py + enter * ly + hy)
            } else {
                let sy = if ly > 0.0 { -1.0 } else { 1.0 };
                (0.0, sy, px + enter * lx + hx)
            };
            Some(Hit {
                t: enter,
                u,
                nx: ax * nlx - ay * nly,
                ny: ay * nlx + ax * nly,
                height_m: p.height_m,
                appearance: p.appearance,
            })
        }
    }
}

/// Entry and exit parameters of a ray `p + t d` through the slab `|x| <= h`, or `None` if it
/// misses.
#[inline]
fn slab(p: f32, d: f32, h: f32) -> Option<(f32, f32)> {
    if d.abs() < 1e-12 {
        if p.abs() > h {
            None
        } else {
            Some((f32::NEG_INFINITY, f32::INFINITY))
        }
    } else {
        let inv = 1.0 / d;
        let t1 = (-h - p) * inv;
        let t2 = (h - p) * inv;
        Some((t1.min(t2), t1.max(t2)))
    }
}

/// Fraction of a surface's own colour that survives the distance fog at depth `t`.
#[inline]
fn fog_keep(t: f32) -> f32 {
    libm::expf(-t / FOG_DISTANCE_M)
}

/// Brightness added to the sky toward the sun (`dot` = cosine of the angle to it).
#[inline]
fn sun_glow(dot: f32) -> f32 {
    if dot <= 0.0 {
        return 0.0;
    }
    let d2 = dot * dot;
    let d4 = d2 * d2;
    70.0 * d4 * d4
}

/// Pseudo-random brightness factor of one floor tile, in `[0.85, 1.15)`.
#[inline]
fn tile_brightness(ix: i32, iy: i32) -> f32 {
    let h = (ix as u32)
        .wrapping_mul(0x9E37_79B1)
        .wrapping_add((iy as u32).wrapping_mul(0x85EB_CA77));
    let h = (h ^ (h >> 15)).wrapping_mul(0x2C1B_3C6D);
    let h = h ^ (h >> 12);
    0.85 + 0.3 * ((h & 0xFF) as f32 / 256.0)
}

fn lerp3(a: [f32; 3], b: [f32; 3], t: f32) -> [f32; 3] {
    [
        a[0] + (b[0] - a[0]) * t,
        a[1] + (b[1] - a[1]) * t,
        a[2] + (b[2] - a[2]) * t,
    ]
}

#[inline]
fn put(out: &mut [u8], i: usize, c: [f32; 3]) {
    out[i] = to_u8(c[0]);
    out[i + 1] = to_u8(c[1]);
    out[i + 2] = to_u8(c[2]);
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn resolutions_outside_the_supported_range_are_rejected() {
        assert!(matches!(
            Renderer::new(CameraConfig::with_resolution(4, 64)),
            Err(SimError::InvalidResolution { .. })
        ));
        let bad_fov = CameraConfig {
            hfov_rad: f32::NAN,
            ..CameraConfig::default()
        };
        assert!(Renderer::new(bad_fov).is_err());
    }

    #[test]
    fn rendering_into_a_wrong_sized_buffer_is_an_error() {
        let mut r = Renderer::new(CameraConfig::default()).unwrap();
        let w = World::generate(0);
        let mut buf = vec![0u8; 100];
        assert!(matches!(
            r.render_into(&w, Pose::new(10.0, 10.0, 0.0), &mut buf),
            Err(SimError::BufferSize { .. })
        ));
        assert!(matches!(
            r.render(&w, Pose::new(f32::NAN, 10.0, 0.0)),
            Err(SimError::NonFinitePose { .. })
        ));
    }

    #[test]
    fn a_camera_outside_the_arena_still_renders() {
        let mut r = Renderer::new(CameraConfig::default()).unwrap();
        let w = World::generate(0);
        assert!(r.render(&w, Pose::new(-5.0, 30.0, 1.0)).is_ok());
    }

    #[test]
    fn facing_north_from_the_middle_shows_the_red_north_wall_at_the_horizon() {
        let w = World::from_landmarks(0, vec![]).unwrap();
        let mut r = Renderer::new(CameraConfig::default()).unwrap();
        let f = r
            .render(&w, Pose::new(10.0, 10.0, std::f32::consts::FRAC_PI_2))
            .unwrap();
        // Count red-dominant pixels on the horizon row.
        let red = (0..64)
            .filter_map(|x| f.pixel(x, 32))
            .filter(|p| p[0] > p[1] + 30 && p[0] > p[2] + 30)
            .count();
        assert!(red > 20, "only {red} red pixels");
    }
}
