//! The scenery of a rendered camera: a seeded sky gradient, soft clouds drifting slowly, bird
//! distractors, the drone and per-frame pixel noise.
//!
//! Pixel convention: pixel `(i, j)` (column, row) has its centre at `(u, v) = (i, j)`, as
//! OpenCV's contour, moment and `min_area_rect` functions report positions.

use super::draw::{draw_drone, Canvas, DroneShape, NoiseRng};
use opencv::core::{Mat, Size, BORDER_REPLICATE};
use opencv::prelude::*;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::f64::consts::TAU;

/// Distance from `p` to the segment `a`–`b`.
fn segment_distance(p: (f64, f64), a: (f64, f64), b: (f64, f64)) -> f64 {
    let (dx, dy) = (b.0 - a.0, b.1 - a.1);
    let len2 = dx * dx + dy * dy;
    let t = if len2 > 0.0 {
        (((p.0 - a.0) * dx + (p.1 - a.1) * dy) / len2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    (p.0 - a.0 - t * dx).hypot(p.1 - a.1 - t * dy)
}

/// How a bird looks.
#[derive(Debug, Clone, Copy, PartialEq)]
enum BirdKind {
    /// Two strokes from an apex, opening upwards, with flapping wings.
    Vee {
        /// Stroke length (px).
        length: f64,
        /// Stroke thickness (px).
        thickness: f64,
        /// Flapping frequency (Hz).
        flap_hz: f64,
        /// Mean wing angle above the horizontal (rad).
        angle: f64,
        /// Flapping amplitude (rad).
        amplitude: f64,
        /// Tilt of the whole V (rad).
        tilt: f64,
    },
    /// A small dark ellipse along the direction of motion.
    Blob {
        /// Semi-major axis (px).
        a: f64,
        /// Semi-minor axis (px).
        b: f64,
    },
}

/// A distractor moving smoothly across the image, re-entering on the far side.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Bird {
    kind: BirdKind,
    start: (f64, f64),
    velocity: (f64, f64),
    /// Sideways wobble: amplitude (px), angular rate (rad/s), phase (rad).
    wobble: (f64, f64, f64),
    phase: f64,
    grey: f32,
}

const BIRD_MARGIN: f64 = 16.0;

fn wrap_coord(x: f64, size: f64) -> f64 {
    (x + BIRD_MARGIN).rem_euclid(size + 2.0 * BIRD_MARGIN) - BIRD_MARGIN
}

impl Bird {
    fn random(rng: &mut impl Rng, w: f64, h: f64) -> Self {
        let heading = rng.random_range(0.0..TAU);
        let speed = rng.random_range(10.0..=60.0);
        let kind = if rng.random_bool(0.5) {
            BirdKind::Vee {
                length: rng.random_range(3.0..=12.0),
                thickness: rng.random_range(1.0..=1.8),
                flap_hz: rng.random_range(2.0..=6.0),
                angle: rng.random_range(15f64..=35.0).to_radians(),
                amplitude: rng.random_range(10f64..=25.0).to_radians(),
                tilt: rng.random_range(-15f64..=15.0).to_radians(),
            }
        } else {
            let a = rng.random_range(1.0..=5.0);
            BirdKind::Blob {
                a,
                b: a * rng.random_range(0.4..=0.8),
            }
        };
        Self {
            kind,
            start: (rng.random_range(0.0..w), rng.random_range(0.0..h)),
            velocity: (speed * heading.cos(), speed * heading.sin()),
            wobble: (
                rng.random_range(1.0..=6.0),
                rng.random_range(0.3..=1.2),
                rng.random_range(0.0..TAU),
            ),
            phase: rng.random_range(0.0..TAU),
            grey: rng.random_range(20.0..=90.0),
        }
    }

    fn position(&self, t: f64, w: f64, h: f64) -> (f64, f64) {
        let (vx, vy) = self.velocity;
        let speed = vx.hypot(vy);
        let (nx, ny) = (-vy / speed, vx / speed);
        let (amp, rate, ph) = self.wobble;
        let side = amp * (rate * t + ph).sin();
        (
            wrap_coord(self.start.0 + vx * t + nx * side, w),
            wrap_coord(self.start.1 + vy * t + ny * side, h),
        )
    }

    fn draw(&self, canvas: &mut Canvas, t: f64) {
        let (w, h) = (canvas.width() as f64, canvas.height() as f64);
        let (x, y) = self.position(t, w, h);
        let colour = [self.grey; 3];
        match self.kind {
            BirdKind::Vee {
                length,
                thickness,
                flap_hz,
                angle,
                amplitude,
                tilt,
            } => {
                let wing = angle + amplitude * (TAU * flap_hz * t + self.phase).sin();
                // Screen v grows downwards: a raised wing tip has a smaller v.
                let tip = |dir: f64| {
                    let (du, dv) = (dir * length * wing.cos(), -length * wing.sin());
                    let (s, c) = tilt.sin_cos();
                    (x + du * c - dv * s, y + du * s + dv * c)
                };
                let (l, r) = (tip(-1.0), tip(1.0));
                let half = thickness / 2.0;
                let bbox = (
                    l.0.min(r.0).min(x) - half,
                    l.1.min(r.1).min(y) - half,
                    l.0.max(r.0).max(x) + half,
                    l.1.max(r.1).max(y) + half,
                );
                canvas.fill(bbox, colour, 1.0, |u, v| {
                    segment_distance((u, v), (x, y), l) <= half
                        || segment_distance((u, v), (x, y), r) <= half
                });
            }
            BirdKind::Blob { a, b } => {
                let heading = self.velocity.1.atan2(self.velocity.0);
                let (s, c) = heading.sin_cos();
                canvas.fill((x - a, y - a, x + a, y + a), colour, 1.0, |u, v| {
                    let (du, dv) = (u - x, v - y);
                    let (p, q) = ((du * c + dv * s) / a, (-du * s + dv * c) / b);
                    p * p + q * q <= 1.0
                });
            }
        }
    }
}

/// A soft cloud: a blurred alpha sprite drifting horizontally, re-entering on the far side.
#[derive(Debug, Clone, PartialEq)]
struct Cloud {
    /// Alpha (0–1) of the sprite, row-major, `sw × sh`.
    alpha: Vec<f32>,
    sw: usize,
    sh: usize,
    /// Left edge at t = 0 (px) and top edge (px).
    x0: f64,
    top: i64,
    /// Drift (px/s).
    speed: f64,
    colour: [f32; 3],
}

impl Cloud {
    fn random(rng: &mut impl Rng, w: f64, h: f64) -> opencv::Result<Self> {
        let ra = w * rng.random_range(0.10..=0.30);
        let rb = ra * rng.random_range(0.25..=0.5);
        let angle = rng.random_range(-12f64..=12.0).to_radians();
        let opacity = rng.random_range(0.2..=0.6) as f32;
        let sigma = 0.4 * rb;
        let margin = (3.0 * sigma).ceil();
        let sw = (2.0 * (ra + margin)).ceil() as usize;
        let sh = (2.0 * (ra * angle.sin().abs() + rb + margin)).ceil() as usize;
        let (cx, cy) = (sw as f64 / 2.0, sh as f64 / 2.0);
        let (s, c) = angle.sin_cos();
        let mut mask = vec![0f32; sw * sh];
        for y in 0..sh {
            for x in 0..sw {
                let (du, dv) = (x as f64 - cx, y as f64 - cy);
                let (p, q) = ((du * c + dv * s) / ra, (-du * s + dv * c) / rb);
                if p * p + q * q <= 1.0 {
                    mask[y * sw + x] = opacity;
                }
            }
        }
        let src = Mat::new_rows_cols_with_data(sh as i32, sw as i32, &mask)?;
        let mut blurred = Mat::default();
        opencv::imgproc::gaussian_blur(
            &src,
            &mut blurred,
            Size::new(0, 0),
            sigma,
            sigma,
            BORDER_REPLICATE,
        )?;
        let alpha = blurred.data_typed::<f32>()?.to_vec();
        let white = rng.random_range(238.0..=252.0);
        Ok(Self {
            alpha,
            sw,
            sh,
            x0: rng.random_range(-(sw as f64)..w),
            top: (rng.random_range(-0.2..=0.7) * h) as i64 - sh as i64 / 2,
            speed: rng.random_range(2.0..=8.0) * if rng.random_bool(0.5) { 1.0 } else { -1.0 },
            colour: [white, white - rng.random_range(0.0..=4.0), white - 6.0],
        })
    }

    fn draw(&self, canvas: &mut Canvas, t: f64) {
        let (w, h) = (canvas.width() as i64, canvas.height() as i64);
        let period = (w + self.sw as i64) as f64;
        let left = (self.x0 + self.speed * t + self.sw as f64).rem_euclid(period) - self.sw as f64;
        // Sub-pixel drift: sprite column j lands at left + j; interpolate between the two
        // nearest sprite columns.
        let base = left.floor();
        let f = (left - base) as f32;
        let base = base as i64;
        for sy in 0..self.sh as i64 {
            let y = self.top + sy;
            if y < 0 || y >= h {
                continue;
            }
            let row = &self.alpha[sy as usize * self.sw..(sy as usize + 1) * self.sw];
            for j in 0..=self.sw as i64 {
                let x = base + j;
                if x < 0 || x >= w {
                    continue;
                }
                let at = |k: i64| {
                    if (0..self.sw as i64).contains(&k) {
                        row[k as usize]
                    } else {
                        0.0
                    }
                };
                let a = (1.0 - f) * at(j) + f * at(j - 1);
                if a > 0.0 {
                    canvas.blend(x as usize, y as usize, a, self.colour);
                }
            }
        }
    }
}

/// One camera run's fixed appearance: sky colours, clouds, birds, the drone's grey level and
/// the noise stream. Identical inputs give identical frames.
#[derive(Debug, Clone)]
pub struct Scene {
    sky: Canvas,
    clouds: Vec<Cloud>,
    birds: Vec<Bird>,
    /// Grey level of the drone (25–80).
    pub drone_grey: f32,
    noise_seed: u64,
}

/// Standard deviation of the per-frame pixel noise (grey levels).
pub const NOISE_SIGMA: f32 = 2.0;

impl Scene {
    /// Draws a scene of `width`×`height` from `seed`.
    pub fn new(width: usize, height: usize, seed: u64) -> opencv::Result<Self> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let top = [
            rng.random_range(170.0..=230.0),
            rng.random_range(120.0..=190.0),
            rng.random_range(70.0..=140.0),
        ];
        let bottom = [
            rng.random_range(200.0..=250.0),
            rng.random_range(180.0..=235.0),
            rng.random_range(150.0..=220.0),
        ];
        let mut sky = Canvas::new(width, height, [0.0; 3]);
        for y in 0..height {
            let s = if height > 1 {
                y as f32 / (height - 1) as f32
            } else {
                0.0
            };
            let c: [f32; 3] = std::array::from_fn(|k| top[k] + (bottom[k] - top[k]) * s);
            sky.fill_row(y, c);
        }
        let (w, h) = (width as f64, height as f64);
        let n_clouds = rng.random_range(0..=3);
        let clouds = (0..n_clouds)
            .map(|_| Cloud::random(&mut rng, w, h))
            .collect::<opencv::Result<Vec<_>>>()?;
        let n_birds = rng.random_range(2..=4);
        let birds = (0..n_birds).map(|_| Bird::random(&mut rng, w, h)).collect();
        let drone_grey = f32::from(rng.random_range(25u8..=80));
        Ok(Self {
            sky,
            clouds,
            birds,
            drone_grey,
            noise_seed: rng.random(),
        })
    }

    /// The noise-free picture at `t` seconds after the scenario start, with the drone where
    /// given.
    pub fn canvas(&self, t: f64, drone: Option<&DroneShape>) -> Canvas {
        let mut c = self.sky.clone();
        for cloud in &self.clouds {
            cloud.draw(&mut c, t);
        }
        for bird in &self.birds {
            bird.draw(&mut c, t);
        }
        if let Some(d) = drone {
            draw_drone(&mut c, d, self.drone_grey);
        }
        c
    }

    /// Frame `k` at `t` seconds after the scenario start: the picture plus frame `k`'s own
    /// noise stream, quantised to 8-bit BGR.
    pub fn frame(&self, k: u64, t: f64, drone: Option<&DroneShape>) -> opencv::Result<Mat> {
        let mut rng = NoiseRng::new(crate::simulate::derive_seed(self.noise_seed, k));
        self.canvas(t, drone)
            .to_mat_with_noise(NOISE_SIGMA, &mut rng)
    }

    /// Number of bird distractors.
    pub fn bird_count(&self) -> usize {
        self.birds.len()
    }

    /// Number of clouds.
    pub fn cloud_count(&self) -> usize {
        self.clouds.len()
    }
}
