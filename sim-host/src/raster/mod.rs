//! A small raster library for the pictures: an RGB canvas with disks, rings, convex polygons,
//! styled polylines, a 5 × 7 bitmap font and blitting of camera frames. It knows nothing of
//! worlds or maps ([`crate::view`] draws those with it).

mod font;

use crate::frame::Frame;
use crate::world::Rgb;

/// How a trajectory is drawn.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LineStyle {
    /// Line colour.
    pub colour: Rgb,
    /// Line width in pixels.
    pub width_px: f32,
    /// Dash and gap length in pixels; `None` for a solid line.
    pub dash_px: Option<(f32, f32)>,
    /// Radius of a dot drawn at every pose; 0 for none.
    pub dot_px: f32,
}

/// A simple RGB canvas with the drawing operations the pictures need.
pub(crate) struct Canvas {
    /// The picture drawn so far.
    pub(crate) frame: Frame,
}

impl Canvas {
    /// A canvas of `width` × `height` filled with `background`.
    pub(crate) fn new(width: u32, height: u32, background: Rgb) -> Canvas {
        let mut frame = Frame::black(width, height);
        for px in frame.as_bytes_mut().chunks_exact_mut(3) {
            px.copy_from_slice(&background.0);
        }
        Canvas { frame }
    }

    pub(crate) fn set(&mut self, x: i32, y: i32, c: Rgb) {
        let (w, h) = (self.frame.width() as i32, self.frame.height() as i32);
        if x >= 0 && y >= 0 && x < w && y < h {
            let i = (y as usize * w as usize + x as usize) * 3;
            self.frame.as_bytes_mut()[i..i + 3].copy_from_slice(&c.0);
        }
    }

    pub(crate) fn fill_rect(&mut self, x0: i32, y0: i32, x1: i32, y1: i32, c: Rgb) {
        for y in y0..y1 {
            for x in x0..x1 {
                self.set(x, y, c);
            }
        }
    }

    pub(crate) fn fill_disk(&mut self, cx: f32, cy: f32, r: f32, c: Rgb) {
        let (x0, x1) = ((cx - r).floor() as i32, (cx + r).ceil() as i32);
        let (y0, y1) = ((cy - r).floor() as i32, (cy + r).ceil() as i32);
        for y in y0..=y1 {
            for x in x0..=x1 {
                let (dx, dy) = (x as f32 + 0.5 - cx, y as f32 + 0.5 - cy);
                if dx * dx + dy * dy <= r * r {
                    self.set(x, y, c);
                }
            }
        }
    }

    pub(crate) fn ring(&mut self, cx: f32, cy: f32, r: f32, width: f32, c: Rgb) {
        let outer = r + 0.5 * width;
        let inner = (r - 0.5 * width).max(0.0);
        let (x0, x1) = ((cx - outer).floor() as i32, (cx + outer).ceil() as i32);
        let (y0, y1) = ((cy - outer).floor() as i32, (cy + outer).ceil() as i32);
        for y in y0..=y1 {
            for x in x0..=x1 {
                let (dx, dy) = (x as f32 + 0.5 - cx, y as f32 + 0.5 - cy);
                let d2 = dx * dx + dy * dy;
                if d2 <= outer * outer && d2 >= inner * inner {
                    self.set(x, y, c);
                }
            }
        }
    }

    /// Fills a convex polygon given in either winding order.
    pub(crate) fn fill_convex(&mut self, pts: &[(f32, f32)], c: Rgb) {
        if pts.len() < 3 {
            return;
        }
        let (mut x0, mut x1, mut y0, mut y1) = (f32::MAX, f32::MIN, f32::MAX, f32::MIN);
        for &(x, y) in pts {
            x0 = x0.min(x);
            x1 = x1.max(x);
            y0 = y0.min(y);
            y1 = y1.max(y);
        }
        let area: f32 = (0..pts.len())
            .map(|i| {
                let (a, b) = (pts[i], pts[(i + 1) % pts.len()]);
                a.0 * b.1 - b.0 * a.1
            })
            .sum();
        let sign = if area >= 0.0 { 1.0 } else { -1.0 };
        for y in y0.floor() as i32..=y1.ceil() as i32 {
            for x in x0.floor() as i32..=x1.ceil() as i32 {
                let (px, py) = (x as f32 + 0.5, y as f32 + 0.5);
                let inside = (0..pts.len()).all(|i| {
                    let (a, b) = (pts[i], pts[(i + 1) % pts.len()]);
                    sign * ((b.0 - a.0) * (py - a.1) - (b.1 - a.1) * (px - a.0)) >= 0.0
                });
                if inside {
                    self.set(x, y, c);
                }
            }
        }
    }

    /// A polyline with a style; dashes continue across vertices.
    pub(crate) fn polyline(&mut self, pts: &[(f32, f32)], style: &LineStyle) {
        let r = 0.5 * style.width_px;
        let mut along = 0.0_f32;
        for seg in pts.windows(2) {
            let (a, b) = (seg[0], seg[1]);
            let len = ((b.0 - a.0).powi(2) + (b.1 - a.1).powi(2)).sqrt();
            let n = (len / 0.5).ceil().max(1.0) as i32;
            for i in 0..=n {
                let f = i as f32 / n as f32;
                let on = match style.dash_px {
                    None => true,
                    Some((dash, gap)) => (along + f * len) % (dash + gap) < dash,
                };
                if on {
                    self.fill_disk(
                        a.0 + f * (b.0 - a.0),
                        a.1 + f * (b.1 - a.1),
                        r,
                        style.colour,
                    );
                }
            }
            along += len;
        }
        if style.dot_px > 0.0 {
            for &(x, y) in pts {
                self.fill_disk(x, y, style.dot_px, style.colour);
            }
        }
    }

    pub(crate) fn line(&mut self, a: (f32, f32), b: (f32, f32), width: f32, c: Rgb) {
        let style = LineStyle {
            colour: c,
            width_px: width,
            dash_px: None,
            dot_px: 0.0,
        };
        self.polyline(&[a, b], &style);
    }

    /// Text with its top-left corner at (x, y), each font pixel `scale` pixels wide.
    pub(crate) fn text(&mut self, x: i32, y: i32, s: &str, scale: i32, c: Rgb) {
        for (i, ch) in s.chars().enumerate() {
            let rows = font::glyph(ch);
            let gx = x + i as i32 * font::ADVANCE as i32 * scale;
            for (ry, bits) in rows.iter().enumerate() {
                for rx in 0..5 {
                    if bits & (0x10 >> rx) != 0 {
                        self.fill_rect(
                            gx + rx * scale,
                            y + ry as i32 * scale,
                            gx + (rx + 1) * scale,
                            y + (ry as i32 + 1) * scale,
                            c,
                        );
                    }
                }
            }
        }
    }

    pub(crate) fn blit(&mut self, x: i32, y: i32, img: &Frame) {
        for iy in 0..img.height() {
            for ix in 0..img.width() {
                if let Some(p) = img.pixel(ix, iy) {
                    self.set(x + ix as i32, y + iy as i32, Rgb(p));
                }
            }
        }
    }
}

/// Width in pixels of `s` drawn at `scale`.
pub(crate) fn text_width(s: &str, scale: i32) -> i32 {
    s.chars().count() as i32 * font::ADVANCE as i32 * scale
}

/// `c` moved towards white by `k` (0 keeps it, 1 is white).
pub(crate) fn lighten(c: Rgb, k: f32) -> Rgb {
    let f = c.to_f32();
    Rgb(f.map(|v| crate::world::to_u8(v + (255.0 - v) * k)))
}
