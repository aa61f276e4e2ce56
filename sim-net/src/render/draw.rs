//! Drawing primitives: a floating-point BGR canvas with 4×4-supersampled fills, the drone
//! silhouette, and the pixel-noise generator. The scenery around the drone is in `scene.rs`.
//!
//! Pixel convention: pixel `(i, j)` (column, row) has its centre at `(u, v) = (i, j)`, as
//! OpenCV's contour, moment and `min_area_rect` functions report positions.

use nalgebra::{Matrix2, Vector2};
use opencv::core::{Mat, CV_8UC3};
use opencv::prelude::*;
use rand::Rng;

/// Supersampling factor per axis for anti-aliased edges.
const SS: usize = 4;

/// A BGR image in floating point (0–255), drawn into and then quantised to an 8-bit `Mat`.
#[derive(Debug, Clone, PartialEq)]
pub struct Canvas {
    width: usize,
    height: usize,
    data: Vec<f32>,
}

impl Canvas {
    /// A canvas filled with one BGR colour.
    pub fn new(width: usize, height: usize, bgr: [f32; 3]) -> Self {
        let mut data = Vec::with_capacity(width * height * 3);
        for _ in 0..width * height {
            data.extend_from_slice(&bgr);
        }
        Self {
            width,
            height,
            data,
        }
    }

    /// Width (px).
    pub fn width(&self) -> usize {
        self.width
    }

    /// Height (px).
    pub fn height(&self) -> usize {
        self.height
    }

    /// Sets every pixel of row `y` to `bgr`.
    pub(super) fn fill_row(&mut self, y: usize, bgr: [f32; 3]) {
        let row = &mut self.data[y * self.width * 3..(y + 1) * self.width * 3];
        for px in row.chunks_exact_mut(3) {
            px.copy_from_slice(&bgr);
        }
    }

    /// BGR value of a pixel.
    pub fn pixel(&self, x: usize, y: usize) -> [f32; 3] {
        let i = (y * self.width + x) * 3;
        [self.data[i], self.data[i + 1], self.data[i + 2]]
    }

    /// Moves pixel `(x, y)` towards `bgr` by `alpha` (0–1).
    pub(super) fn blend(&mut self, x: usize, y: usize, alpha: f32, bgr: [f32; 3]) {
        let i = (y * self.width + x) * 3;
        for (d, c) in self.data[i..i + 3].iter_mut().zip(bgr) {
            *d += (c - *d) * alpha;
        }
    }

    /// Paints `bgr` over the region where `inside(u, v)` holds, weighting each pixel by the
    /// fraction of its 4×4 sub-samples inside (anti-aliasing). `bbox` = `(u0, v0, u1, v1)` in
    /// pixel coordinates bounds the region; it is clipped to the image.
    pub fn fill(
        &mut self,
        bbox: (f64, f64, f64, f64),
        bgr: [f32; 3],
        opacity: f32,
        inside: impl Fn(f64, f64) -> bool,
    ) {
        let (w, h) = (self.width as f64, self.height as f64);
        let (u0, v0, u1, v1) = bbox;
        if !(u0.is_finite() && v0.is_finite() && u1.is_finite() && v1.is_finite()) {
            return;
        }
        let x0 = (u0.floor() - 1.0).max(0.0);
        let y0 = (v0.floor() - 1.0).max(0.0);
        let x1 = (u1.ceil() + 1.0).min(w - 1.0);
        let y1 = (v1.ceil() + 1.0).min(h - 1.0);
        if x0 > x1 || y0 > y1 {
            return;
        }
        let step = 1.0 / SS as f64;
        let offsets: Vec<f64> = (0..SS).map(|k| (k as f64 + 0.5) * step - 0.5).collect();
        for y in y0 as usize..=y1 as usize {
            for x in x0 as usize..=x1 as usize {
                let mut n = 0usize;
                for oy in &offsets {
                    for ox in &offsets {
                        n += usize::from(inside(x as f64 + ox, y as f64 + oy));
                    }
                }
                if n > 0 {
                    self.blend(x, y, opacity * n as f32 / (SS * SS) as f32, bgr);
                }
            }
        }
    }

    /// Quantises to an 8-bit 3-channel `Mat` (rounded, clamped to 0–255).
    pub fn to_mat(&self) -> opencv::Result<Mat> {
        self.quantise(|d| d)
    }

    /// Quantises to an 8-bit `Mat` after adding independent Gaussian noise of `sigma` to every
    /// sample (one pass: the noise is the bulk of a frame's cost).
    pub fn to_mat_with_noise(&self, sigma: f32, rng: &mut impl Rng) -> opencv::Result<Mat> {
        let table = normal_table();
        let mut bits = 0u64;
        let mut left = 0;
        self.quantise(|d| {
            if left == 0 {
                bits = rng.next_u64();
                left = 4;
            }
            let z = table[(bits & 0xFFFF) as usize];
            bits >>= 16;
            left -= 1;
            d + sigma * z
        })
    }

    fn quantise(&self, mut value: impl FnMut(f32) -> f32) -> opencv::Result<Mat> {
        let mut m = Mat::new_rows_cols_with_default(
            self.height as i32,
            self.width as i32,
            CV_8UC3,
            opencv::core::Scalar::all(0.0),
        )?;
        for (o, d) in m.data_bytes_mut()?.iter_mut().zip(&self.data) {
            // Round half up; the clamp keeps the cast in range.
            *o = (value(*d).clamp(0.0, 255.0) + 0.5) as u8;
        }
        Ok(m)
    }
}

/// Standard-normal quantiles at `(i + 0.5) / 65536`: a uniform 16-bit index into this table
/// is an independent N(0, 1) sample discretised to 65536 levels (far finer than the 8-bit
/// output), at a fraction of the cost of sampling the normal directly.
fn normal_table() -> &'static [f32] {
    static TABLE: std::sync::OnceLock<Vec<f32>> = std::sync::OnceLock::new();
    TABLE.get_or_init(|| {
        let n = 1usize << 16;
        (0..n)
            .map(|i| {
                let p = (i as f64 + 0.5) / n as f64;
                (-std::f64::consts::SQRT_2 * statrs::function::erf::erfc_inv(2.0 * p)) as f32
            })
            .collect()
    })
}

/// SplitMix64: a small, fast generator for the per-frame pixel noise (plenty for sensor
/// noise, and several times faster than ChaCha over the ~700 000 samples of a 640×360 frame).
#[derive(Debug, Clone)]
pub struct NoiseRng(u64);

impl NoiseRng {
    /// A generator from a seed.
    pub fn new(seed: u64) -> Self {
        Self(seed)
    }
}

impl rand::RngCore for NoiseRng {
    fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
    fn next_u32(&mut self) -> u32 {
        (self.next_u64() >> 32) as u32
    }
    fn fill_bytes(&mut self, dst: &mut [u8]) {
        for chunk in dst.chunks_mut(8) {
            let v = self.next_u64().to_le_bytes();
            chunk.copy_from_slice(&v[..chunk.len()]);
        }
    }
}

/// The drone's image: an oriented silhouette of two rotor discs, an arm bar and a body whose
/// tight oriented box in the line-of-sight plane is `long_side() × short_side()` at angle
/// `roll` (the labeling model `k_w = 3, k_h = 1`), imaged through the lens's local map
/// `pixel_from_plane` (the identity for the FOV-linear lens's axis; [`DroneShape::flat`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DroneShape {
    /// Centre u (px).
    pub cx: f64,
    /// Centre v (px).
    pub cy: f64,
    /// Span: the long side W (px).
    pub span_px: f64,
    /// Angle of the long axis from +u towards +v (rad; clockwise on screen; π-periodic).
    pub roll: f64,
    /// Image pitch magnitude (rad).
    pub pitch_abs: f64,
    /// The lens's local map from line-of-sight-plane offsets (centre px) to pixels.
    pub pixel_from_plane: Matrix2<f64>,
}

impl DroneShape {
    /// A shape drawn without lens effects (`pixel_from_plane` the identity).
    pub fn flat(cx: f64, cy: f64, span_px: f64, roll: f64, pitch_abs: f64) -> Self {
        Self {
            cx,
            cy,
            span_px,
            roll,
            pitch_abs,
            pixel_from_plane: Matrix2::identity(),
        }
    }

    /// Long side W = span.
    pub fn long_side(&self) -> f64 {
        self.span_px
    }

    /// Short side H = W·(1 + |sin q|)/3.
    pub fn short_side(&self) -> f64 {
        self.span_px * (1.0 + self.pitch_abs.sin().abs()) / 3.0
    }

    /// Whether image point `(u, v)` lies inside the silhouette.
    pub fn contains(&self, u: f64, v: f64) -> bool {
        let plane_from_pixel = self
            .pixel_from_plane
            .try_inverse()
            .unwrap_or_else(Matrix2::identity);
        self.contains_with(&plane_from_pixel, u, v)
    }

    /// [`DroneShape::contains`] with the map's inverse computed once.
    fn contains_with(&self, plane_from_pixel: &Matrix2<f64>, u: f64, v: f64) -> bool {
        let (w, h) = (self.long_side(), self.short_side());
        let (s, c) = self.roll.sin_cos();
        let d = plane_from_pixel * Vector2::new(u - self.cx, v - self.cy);
        let (du, dv) = (d.x, d.y);
        let a = du * c + dv * s;
        let b = -du * s + dv * c;
        let in_ellipse = |a0: f64, ra: f64, rb: f64| {
            let (x, y) = ((a - a0) / ra, b / rb);
            x * x + y * y <= 1.0
        };
        let arm_half = (0.08 * h).max(0.5);
        in_ellipse(0.36 * w, 0.14 * w, 0.5 * h)
            || in_ellipse(-0.36 * w, 0.14 * w, 0.5 * h)
            || (a.abs() <= 0.36 * w && b.abs() <= arm_half)
            || in_ellipse(0.0, 0.16 * w, 0.40 * h)
    }

    /// Axis-aligned bounds `(u0, v0, u1, v1)` of the imaged oriented box.
    pub fn bounds(&self) -> (f64, f64, f64, f64) {
        let (hw, hh) = (self.long_side() / 2.0, self.short_side().max(1.0) / 2.0);
        let (s, c) = self.roll.sin_cos();
        let a = self.pixel_from_plane * Vector2::new(c * hw, s * hw);
        let b = self.pixel_from_plane * Vector2::new(-s * hh, c * hh);
        let eu = a.x.abs() + b.x.abs();
        let ev = a.y.abs() + b.y.abs();
        (self.cx - eu, self.cy - ev, self.cx + eu, self.cy + ev)
    }
}

/// Draws the drone silhouette in grey level `grey` (the same for B, G and R), anti-aliased.
pub fn draw_drone(canvas: &mut Canvas, shape: &DroneShape, grey: f32) {
    let plane_from_pixel = shape
        .pixel_from_plane
        .try_inverse()
        .unwrap_or_else(Matrix2::identity);
    canvas.fill(shape.bounds(), [grey; 3], 1.0, |u, v| {
        shape.contains_with(&plane_from_pixel, u, v)
    });
}
