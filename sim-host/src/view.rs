//! Pictures for people: a top-down map of a world with trajectories, a legend, and a strip of
//! camera frames, as one RGB image (write it with [`Frame::write_png`]).
//!
//! Map conventions: north is up, east is right; 1 m grid lines, darker every 5 m; each wall in
//! its own colour with a compass letter outside it; landmarks filled with their primary colour,
//! with an inner patch of their secondary colour when they are patterned, and a dark outline.
//! Trajectories: ground truth solid black, planned dashed orange, executed solid blue with a
//! dot per pose; start a green disk, goal a red ring with a cross; the poses of the strip's
//! frames are numbered arrows.

use crate::error::Result;
use crate::frame::Frame;
use crate::raster::{Canvas, LineStyle, lighten, text_width};
use crate::world::Pose;
use crate::world::{Landmark, Pattern, Rgb, Shape, Side, WORLD_SIZE_M, World};

/// Map scale in pixels per metre.
pub const PX_PER_M: f32 = 24.0;
/// Margin around the arena on the map, in pixels.
const MARGIN: i32 = 30;
/// Width of the legend panel right of the map, in pixels.
const LEGEND_W: i32 = 260;
/// Gap between strip frames, in pixels.
const GAP: i32 = 12;

/// Ground truth: solid black.
pub const GROUND_TRUTH_STYLE: LineStyle = LineStyle {
    colour: Rgb([20, 20, 20]),
    width_px: 3.0,
    dash_px: None,
    dot_px: 0.0,
};
/// Planned: dashed orange.
pub const PLANNED_STYLE: LineStyle = LineStyle {
    colour: Rgb([255, 120, 0]),
    width_px: 3.0,
    dash_px: Some((9.0, 6.0)),
    dot_px: 0.0,
};
/// Executed: solid blue with a dot per pose.
pub const EXECUTED_STYLE: LineStyle = LineStyle {
    colour: Rgb([0, 110, 255]),
    width_px: 2.0,
    dash_px: None,
    dot_px: 2.5,
};

/// What to draw on the map.
#[derive(Clone, Debug, Default)]
pub struct MapLayers<'a> {
    /// Ground-truth trajectory (e.g. the dataset's poses).
    pub ground_truth: Option<&'a [Pose]>,
    /// A planner's expected trajectory.
    pub planned: Option<&'a [Pose]>,
    /// The trajectory actually executed in closed loop.
    pub executed: Option<&'a [Pose]>,
    /// Start pose (drawn as a green disk); defaults to the first ground-truth pose.
    pub start: Option<Pose>,
    /// Goal pose (drawn as a red ring with a cross).
    pub goal: Option<Pose>,
    /// Title printed above the legend.
    pub title: Option<String>,
    /// More episodes drawn in the same style (e.g. a demo's earlier episodes), each numbered
    /// at its start.
    pub episodes: &'a [EpisodeTrack<'a>],
}

/// One closed-loop episode on the map: its executed path, start and goal.
#[derive(Clone, Copy, Debug)]
pub struct EpisodeTrack<'a> {
    /// The executed poses.
    pub executed: &'a [Pose],
    /// Start pose.
    pub start: Pose,
    /// Goal pose.
    pub goal: Pose,
}

/// One camera frame of the strip, with the pose it was taken from (marked on the map).
#[derive(Clone, Copy, Debug)]
pub struct StripFrame<'a> {
    /// The image.
    pub frame: &'a Frame,
    /// Where it was taken; numbered on the map when given.
    pub pose: Option<Pose>,
}

/// Pixel position of a world point on the map.
fn to_px(x_m: f32, y_m: f32) -> (f32, f32) {
    (
        MARGIN as f32 + x_m * PX_PER_M,
        MARGIN as f32 + (WORLD_SIZE_M - y_m) * PX_PER_M,
    )
}

fn map_size_px() -> i32 {
    2 * MARGIN + (WORLD_SIZE_M * PX_PER_M) as i32
}

fn draw_arena(cv: &mut Canvas, world: &World) {
    let size = (WORLD_SIZE_M * PX_PER_M) as i32;
    let floor = lighten(world.atmosphere().floor[0], 0.75);
    cv.fill_rect(MARGIN, MARGIN, MARGIN + size, MARGIN + size, floor);
    // Grid: every metre, darker every 5 m.
    for i in 1..WORLD_SIZE_M as i32 {
        let c = if i % 5 == 0 {
            Rgb([170, 170, 165])
        } else {
            Rgb([210, 210, 205])
        };
        let p = MARGIN + (i as f32 * PX_PER_M) as i32;
        cv.fill_rect(p, MARGIN, p + 1, MARGIN + size, c);
        cv.fill_rect(MARGIN, p, MARGIN + size, p + 1, c);
    }
    // Walls as strips just outside the arena, patterned like the real ones along their length.
    let t = 8;
    for (side, app) in world.walls() {
        let (x0, y0, x1, y1) = match side {
            Side::North => (MARGIN - t, MARGIN - t, MARGIN + size + t, MARGIN),
            Side::South => (
                MARGIN - t,
                MARGIN + size,
                MARGIN + size + t,
                MARGIN + size + t,
            ),
            Side::West => (MARGIN - t, MARGIN, MARGIN, MARGIN + size),
            Side::East => (MARGIN + size, MARGIN, MARGIN + size + t, MARGIN + size),
        };
        cv.fill_rect(x0, y0, x1, y1, app.primary);
        let horizontal = matches!(side, Side::North | Side::South);
        match app.pattern {
            Pattern::VerticalStripes { period_m } | Pattern::Checker { cell_m: period_m } => {
                let step = period_m * PX_PER_M;
                let len = if horizontal { x1 - x0 } else { y1 - y0 };
                let mut k = 0;
                while (k as f32 * step) < len as f32 {
                    if k % 2 == 1 {
                        let a = (k as f32 * step) as i32;
                        let b = ((k + 1) as f32 * step) as i32;
                        if horizontal {
                            let ty = if matches!(app.pattern, Pattern::Checker { .. }) {
                                y0 + t / 2
                            } else {
                                y0
                            };
                            cv.fill_rect(x0 + a, ty, (x0 + b).min(x1), y1, app.secondary);
                        } else {
                            cv.fill_rect(x0, y0 + a, x1, (y0 + b).min(y1), app.secondary);
                        }
                    }
                    k += 1;
                }
            }
            Pattern::HorizontalStripes { .. } | Pattern::Band { .. } => {
                if horizontal {
                    cv.fill_rect(x0, y0 + t / 2 - 1, x1, y0 + t / 2 + 1, app.secondary);
                } else {
                    cv.fill_rect(x0 + t / 2 - 1, y0, x0 + t / 2 + 1, y1, app.secondary);
                }
            }
            Pattern::Solid => {}
        }
        let (letter, lx, ly) = match side {
            Side::North => ("N", MARGIN + size / 2 - 5, MARGIN - t - 16),
            Side::South => ("S", MARGIN + size / 2 - 5, MARGIN + size + t + 3),
            Side::West => ("W", MARGIN - t - 13, MARGIN + size / 2 - 7),
            Side::East => ("E", MARGIN + size + t + 3, MARGIN + size / 2 - 7),
        };
        cv.text(lx, ly, letter, 2, Rgb([40, 40, 40]));
    }
}

fn box_corners(
    l: &Landmark,
    half_length_m: f32,
    half_width_m: f32,
    yaw_rad: f32,
) -> Vec<(f32, f32)> {
    let (s, c) = (libm::sinf(yaw_rad), libm::cosf(yaw_rad));
    [(1.0, 1.0), (-1.0, 1.0), (-1.0, -1.0), (1.0, -1.0)]
        .iter()
        .map(|&(a, b)| {
            let (lx, ly) = (a * half_length_m, b * half_width_m);
            to_px(l.x_m + c * lx - s * ly, l.y_m + s * lx + c * ly)
        })
        .collect()
}

fn draw_landmarks(cv: &mut Canvas, world: &World) {
    let outline = Rgb([30, 30, 30]);
    for l in world.landmarks() {
        let patterned = l.appearance.pattern != Pattern::Solid;
        match l.shape {
            Shape::Box {
                half_length_m,
                half_width_m,
                yaw_rad,
            } => {
                let outer = box_corners(
                    l,
                    half_length_m + 1.2 / PX_PER_M,
                    half_width_m + 1.2 / PX_PER_M,
                    yaw_rad,
                );
                cv.fill_convex(&outer, outline);
                cv.fill_convex(
                    &box_corners(l, half_length_m, half_width_m, yaw_rad),
                    l.appearance.primary,
                );
                if patterned {
                    let inner = box_corners(l, 0.5 * half_length_m, 0.5 * half_width_m, yaw_rad);
                    cv.fill_convex(&inner, l.appearance.secondary);
                }
            }
            Shape::Cylinder { radius_m } => {
                let (x, y) = to_px(l.x_m, l.y_m);
                let r = radius_m * PX_PER_M;
                cv.fill_disk(x, y, r + 1.2, outline);
                cv.fill_disk(x, y, r, l.appearance.primary);
                if patterned {
                    cv.fill_disk(x, y, 0.5 * r, l.appearance.secondary);
                }
            }
        }
    }
}

fn pose_px(poses: &[Pose]) -> Vec<(f32, f32)> {
    poses.iter().map(|p| to_px(p.x_m, p.y_m)).collect()
}

fn draw_arrow(cv: &mut Canvas, p: Pose, c: Rgb) {
    let (x, y) = to_px(p.x_m, p.y_m);
    // Screen y grows downward.
    let (dx, dy) = (libm::cosf(p.yaw_rad), -libm::sinf(p.yaw_rad));
    let (nx, ny) = (-dy, dx);
    let tip = (x + 13.0 * dx, y + 13.0 * dy);
    let l = (x - 4.0 * dx + 6.0 * nx, y - 4.0 * dy + 6.0 * ny);
    let r = (x - 4.0 * dx - 6.0 * nx, y - 4.0 * dy - 6.0 * ny);
    cv.fill_convex(&[tip, l, r], c);
}

/// Draws the top-down map of `world` with `layers` (no legend, no frames).
pub fn draw_map(world: &World, layers: &MapLayers<'_>) -> Frame {
    let size = map_size_px() as u32;
    let mut cv = Canvas::new(size, size, Rgb([250, 250, 248]));
    draw_map_on(&mut cv, world, layers, &[]);
    cv.frame
}

fn draw_map_on(cv: &mut Canvas, world: &World, layers: &MapLayers<'_>, strip: &[StripFrame<'_>]) {
    draw_arena(cv, world);
    draw_landmarks(cv, world);
    if let Some(gt) = layers.ground_truth {
        cv.polyline(&pose_px(gt), &GROUND_TRUTH_STYLE);
    }
    if let Some(ex) = layers.executed {
        cv.polyline(&pose_px(ex), &EXECUTED_STYLE);
    }
    if let Some(pl) = layers.planned {
        cv.polyline(&pose_px(pl), &PLANNED_STYLE);
    }
    for (i, s) in strip.iter().enumerate() {
        if let Some(p) = s.pose {
            draw_arrow(cv, p, Rgb([120, 0, 160]));
            let (x, y) = to_px(p.x_m, p.y_m);
            let label = format!("{}", i + 1);
            cv.fill_rect(
                x as i32 + 6,
                y as i32 + 4,
                x as i32 + 8 + text_width(&label, 2),
                y as i32 + 21,
                Rgb([255, 255, 255]),
            );
            cv.text(x as i32 + 7, y as i32 + 6, &label, 2, Rgb([120, 0, 160]));
        }
    }
    for (i, e) in layers.episodes.iter().enumerate() {
        cv.polyline(&pose_px(e.executed), &EXECUTED_STYLE);
        draw_start(cv, e.start);
        draw_goal(cv, e.goal);
        let (x, y) = to_px(e.start.x_m, e.start.y_m);
        cv.text(
            x as i32 - 4,
            y as i32 + 10,
            &format!("E{}", i + 1),
            1,
            Rgb([20, 20, 20]),
        );
    }
    let start = layers
        .start
        .or_else(|| layers.ground_truth.and_then(|g| g.first().copied()));
    if let Some(s) = start {
        draw_start(cv, s);
    }
    if let Some(g) = layers.goal {
        draw_goal(cv, g);
    }
}

/// A start pose: a green disk.
fn draw_start(cv: &mut Canvas, s: Pose) {
    let (x, y) = to_px(s.x_m, s.y_m);
    cv.fill_disk(x, y, 7.0, Rgb([20, 20, 20]));
    cv.fill_disk(x, y, 5.5, Rgb([40, 200, 60]));
}

/// A goal pose: a red ring with a cross.
fn draw_goal(cv: &mut Canvas, g: Pose) {
    let (x, y) = to_px(g.x_m, g.y_m);
    cv.ring(x, y, 8.0, 3.0, Rgb([220, 0, 0]));
    cv.line(
        (x - 5.0, y - 5.0),
        (x + 5.0, y + 5.0),
        2.0,
        Rgb([220, 0, 0]),
    );
    cv.line(
        (x - 5.0, y + 5.0),
        (x + 5.0, y - 5.0),
        2.0,
        Rgb([220, 0, 0]),
    );
}

fn draw_legend(cv: &mut Canvas, world: &World, layers: &MapLayers<'_>, has_strip: bool) {
    let x = map_size_px() + 10;
    let mut y = MARGIN;
    let ink = Rgb([30, 30, 30]);
    let title = layers
        .title
        .clone()
        .unwrap_or_else(|| format!("WORLD {}", world.seed()));
    // Large letters when the title fits the panel, small ones otherwise.
    let scale = if text_width(&title, 2) <= LEGEND_W - 20 {
        2
    } else {
        1
    };
    cv.text(x, y, &title, scale, ink);
    y += 12 * scale;
    cv.text(
        x,
        y,
        &format!("{} LANDMARKS, 20 X 20 M", world.landmarks().len()),
        1,
        ink,
    );
    y += 12;
    cv.text(x, y, "GRID 1 M, DARK LINES EVERY 5 M", 1, ink);
    y += 24;
    let entry = |cv: &mut Canvas, y: &mut i32, label: &str, draw: &dyn Fn(&mut Canvas, i32)| {
        draw(cv, *y + 7);
        cv.text(x + 50, *y + 1, label, 2, ink);
        *y += 24;
    };
    if layers.ground_truth.is_some() {
        entry(cv, &mut y, "GROUND TRUTH", &|cv, cy| {
            cv.polyline(
                &[(x as f32, cy as f32), (x as f32 + 40.0, cy as f32)],
                &GROUND_TRUTH_STYLE,
            )
        });
    }
    if layers.planned.is_some() {
        entry(cv, &mut y, "PLANNED", &|cv, cy| {
            cv.polyline(
                &[(x as f32, cy as f32), (x as f32 + 40.0, cy as f32)],
                &PLANNED_STYLE,
            )
        });
    }
    if layers.executed.is_some() {
        entry(cv, &mut y, "EXECUTED", &|cv, cy| {
            cv.polyline(
                &[
                    (x as f32, cy as f32),
                    (x as f32 + 20.0, cy as f32),
                    (x as f32 + 40.0, cy as f32),
                ],
                &EXECUTED_STYLE,
            )
        });
    }
    if layers.start.is_some() || layers.ground_truth.is_some() {
        entry(cv, &mut y, "START", &|cv, cy| {
            cv.fill_disk(x as f32 + 20.0, cy as f32, 7.0, Rgb([20, 20, 20]));
            cv.fill_disk(x as f32 + 20.0, cy as f32, 5.5, Rgb([40, 200, 60]));
        });
    }
    if layers.goal.is_some() {
        entry(cv, &mut y, "GOAL", &|cv, cy| {
            cv.ring(x as f32 + 20.0, cy as f32, 8.0, 3.0, Rgb([220, 0, 0]));
        });
    }
    if has_strip {
        entry(cv, &mut y, "CAMERA POSE", &|cv, cy| {
            draw_arrow_px(cv, x as f32 + 14.0, cy as f32, Rgb([120, 0, 160]));
        });
    }
    y += 8;
    cv.text(x, y, "WALLS:", 2, ink);
    y += 22;
    for (side, app) in world.walls() {
        cv.fill_rect(x, y, x + 40, y + 14, app.primary);
        cv.fill_rect(x + 20, y, x + 40, y + 14, app.secondary);
        cv.text(x + 50, y + 1, side.name(), 2, ink);
        y += 22;
    }
}

fn draw_arrow_px(cv: &mut Canvas, x: f32, y: f32, c: Rgb) {
    cv.fill_convex(&[(x + 13.0, y), (x - 4.0, y - 6.0), (x - 4.0, y + 6.0)], c);
}

/// Draws the full picture: map with `layers`, legend to its right, and below them the
/// `strip` of camera frames (enlarged to at least 128 px wide, numbered like their poses on the
/// map).
pub fn draw_view(world: &World, layers: &MapLayers<'_>, strip: &[StripFrame<'_>]) -> Result<Frame> {
    let width = map_size_px() + LEGEND_W;
    let scale = strip
        .first()
        .map_or(1, |s| (128 / s.frame.width().max(1)).max(1));
    let (fw, fh) = strip.first().map_or((0, 0), |s| {
        (
            (s.frame.width() * scale) as i32,
            (s.frame.height() * scale) as i32,
        )
    });
    let per_row = if fw > 0 {
        ((width - GAP) / (fw + GAP)).max(1)
    } else {
        1
    };
    let rows = (strip.len() as i32 + per_row - 1) / per_row;
    let label_h = 20;
    let strip_h = if strip.is_empty() {
        0
    } else {
        rows * (fh + label_h + GAP) + GAP
    };
    let height = map_size_px() + strip_h;
    let mut cv = Canvas::new(width as u32, height as u32, Rgb([250, 250, 248]));
    draw_map_on(&mut cv, world, layers, strip);
    draw_legend(&mut cv, world, layers, !strip.is_empty());
    for (i, s) in strip.iter().enumerate() {
        let (r, c) = (i as i32 / per_row, i as i32 % per_row);
        let x = GAP + c * (fw + GAP);
        let y = map_size_px() + GAP + r * (fh + label_h + GAP);
        cv.text(x, y, &format!("{}", i + 1), 2, Rgb([120, 0, 160]));
        let big = s.frame.upscaled(scale);
        if (big.width() as i32, big.height() as i32) == (fw, fh) {
            cv.blit(x, y + label_h, &big);
        } else {
            return Err(crate::error::SimError::ShapeMismatch {
                what: "strip frame size",
                expected: format!("{}x{}", fw / scale as i32, fh / scale as i32),
                found: format!("{}x{}", s.frame.width(), s.frame.height()),
            });
        }
    }
    Ok(cv.frame)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn map_has_the_documented_size_and_shows_landmark_colours() {
        let w = World::generate(4);
        let img = draw_map(&w, &MapLayers::default());
        assert_eq!(img.width() as i32, map_size_px());
        let l = w.landmarks()[0];
        let (x, y) = to_px(l.x_m, l.y_m);
        let c = img.pixel(x as u32, y as u32).unwrap();
        let expected = if l.appearance.pattern == Pattern::Solid {
            l.appearance.primary
        } else {
            l.appearance.secondary
        };
        assert_eq!(c, expected.0);
    }

    #[test]
    fn every_episode_is_drawn_with_its_start_and_goal() {
        let w = World::generate(4);
        let path = [Pose::new(3.0, 3.0, 0.0), Pose::new(4.0, 3.0, 0.0)];
        let episodes = [EpisodeTrack {
            executed: &path,
            start: Pose::new(3.0, 3.0, 0.0),
            goal: Pose::new(15.0, 15.0, 0.0),
        }];
        let plain = draw_map(&w, &MapLayers::default());
        let img = draw_map(
            &w,
            &MapLayers {
                episodes: &episodes,
                ..MapLayers::default()
            },
        );
        let (sx, sy) = to_px(3.0, 3.0);
        assert_eq!(img.pixel(sx as u32, sy as u32).unwrap(), [40, 200, 60]);
        // The goal ring's right edge, 8 px right of the goal.
        let (gx, gy) = to_px(15.0, 15.0);
        assert_eq!(img.pixel(gx as u32 + 8, gy as u32).unwrap(), [220, 0, 0]);
        assert_ne!(plain.pixel(gx as u32 + 8, gy as u32).unwrap(), [220, 0, 0]);
    }

    #[test]
    fn strip_frames_of_different_sizes_are_an_error() {
        let w = World::generate(4);
        let a = Frame::black(64, 64);
        let b = Frame::black(32, 32);
        let strip = [
            StripFrame {
                frame: &a,
                pose: None,
            },
            StripFrame {
                frame: &b,
                pose: None,
            },
        ];
        assert!(draw_view(&w, &MapLayers::default(), &strip).is_err());
    }
}
