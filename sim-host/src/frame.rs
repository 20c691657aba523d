//! RGB images: camera frames and pictures, and their PNG encoding.

use std::io::BufWriter;
use std::path::Path;

use crate::error::{Result, SimError};

/// An 8-bit RGB image stored row-major, height × width × 3 ("HWC"), top row first.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Frame {
    width: u32,
    height: u32,
    rgb: Vec<u8>,
}

impl Frame {
    /// A black image.
    pub fn black(width: u32, height: u32) -> Frame {
        Frame {
            width,
            height,
            rgb: vec![0; width as usize * height as usize * 3],
        }
    }

    /// Wraps existing HWC bytes; `rgb.len()` must be `width * height * 3`.
    pub fn from_rgb(width: u32, height: u32, rgb: Vec<u8>) -> Result<Frame> {
        let expected = width as usize * height as usize * 3;
        if rgb.len() != expected {
            return Err(SimError::BufferSize {
                expected,
                found: rgb.len(),
            });
        }
        Ok(Frame { width, height, rgb })
    }

    /// Width in pixels.
    pub fn width(&self) -> u32 {
        self.width
    }

    /// Height in pixels.
    pub fn height(&self) -> u32 {
        self.height
    }

    /// The HWC bytes.
    pub fn as_bytes(&self) -> &[u8] {
        &self.rgb
    }

    /// The HWC bytes, mutable.
    pub fn as_bytes_mut(&mut self) -> &mut [u8] {
        &mut self.rgb
    }

    /// Consumes the frame into its HWC bytes.
    pub fn into_bytes(self) -> Vec<u8> {
        self.rgb
    }

    /// The colour at column `x`, row `y`, or `None` outside the image.
    pub fn pixel(&self, x: u32, y: u32) -> Option<[u8; 3]> {
        if x >= self.width || y >= self.height {
            return None;
        }
        let i = (y as usize * self.width as usize + x as usize) * 3;
        Some([self.rgb[i], self.rgb[i + 1], self.rgb[i + 2]])
    }

    /// Mean absolute difference per channel value between two frames of the same size, in
    /// `[0, 255]`.
    pub fn mean_abs_diff(&self, other: &Frame) -> Result<f64> {
        if (self.width, self.height) != (other.width, other.height) {
            return Err(SimError::ShapeMismatch {
                what: "frame size",
                expected: format!("{}x{}", self.width, self.height),
                found: format!("{}x{}", other.width, other.height),
            });
        }
        if self.rgb.is_empty() {
            return Ok(0.0);
        }
        let sum: u64 = self
            .rgb
            .iter()
            .zip(&other.rgb)
            .map(|(&a, &b)| u64::from(a.abs_diff(b)))
            .sum();
        Ok(sum as f64 / self.rgb.len() as f64)
    }

    /// The image enlarged `factor` times with nearest-neighbour sampling (factor 0 counts as 1).
    pub fn upscaled(&self, factor: u32) -> Frame {
        let k = factor.max(1);
        let (w, h) = (self.width * k, self.height * k);
        let mut out = Frame::black(w, h);
        for y in 0..h {
            for x in 0..w {
                let src = ((y / k) as usize * self.width as usize + (x / k) as usize) * 3;
                let dst = (y as usize * w as usize + x as usize) * 3;
                out.rgb[dst..dst + 3].copy_from_slice(&self.rgb[src..src + 3]);
            }
        }
        out
    }

    /// Writes the image as an 8-bit RGB PNG.
    pub fn write_png(&self, path: &Path) -> Result<()> {
        let file = std::fs::File::create(path).map_err(|e| SimError::io(path, e))?;
        let mut encoder = png::Encoder::new(BufWriter::new(file), self.width, self.height);
        encoder.set_color(png::ColorType::Rgb);
        encoder.set_depth(png::BitDepth::Eight);
        let png_err = |source| SimError::Png {
            path: path.to_path_buf(),
            source,
        };
        let mut writer = encoder.write_header().map_err(png_err)?;
        writer.write_image_data(&self.rgb).map_err(png_err)?;
        writer.finish().map_err(png_err)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frames_of_different_sizes_cannot_be_compared() {
        let a = Frame::black(4, 4);
        let b = Frame::black(4, 5);
        assert!(matches!(
            a.mean_abs_diff(&b),
            Err(SimError::ShapeMismatch { .. })
        ));
    }

    #[test]
    fn wrong_buffer_length_is_rejected() {
        assert!(matches!(
            Frame::from_rgb(2, 2, vec![0; 11]),
            Err(SimError::BufferSize {
                expected: 12,
                found: 11
            })
        ));
    }

    #[test]
    fn upscaling_repeats_pixels() {
        let f = Frame::from_rgb(2, 1, vec![1, 2, 3, 4, 5, 6]).unwrap();
        let u = f.upscaled(2);
        assert_eq!((u.width(), u.height()), (4, 2));
        assert_eq!(u.pixel(1, 1), Some([1, 2, 3]));
        assert_eq!(u.pixel(2, 0), Some([4, 5, 6]));
    }
}
