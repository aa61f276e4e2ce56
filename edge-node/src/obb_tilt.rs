//! Image-domain tilt of a drone from its oriented box (f64).
//!
//! Labeling model (the paper's): a drone's box has long side `W` and short side `H` with
//!
//! ```text
//! H / W = (k_h / k_w) · (1 + |sin η_pitch|)          (defaults k_w = 3, k_h = 1)
//! ```
//!
//! rotated by the image roll `η_roll` (clockwise positive on screen, π-periodic). So the
//! box's *orientation* carries roll and its *aspect ratio* carries the pitch magnitude
//! (the sign of pitch is not observable from a box).
//!
//! **Use the OBB's own `w` and `h`, never the axis-aligned extents.** The axis-aligned
//! box of a rotated rectangle is fatter than the rectangle, so its aspect ratio mixes
//! roll into pitch: with the default model, a level drone (`η_pitch = 0`, `H/W = 1/3`)
//! rolled 20° has axis-aligned extents `1.054 W × 0.655 W` (ratio 0.622), which reads as
//! ≈ 59.9° of pitch, while its oriented box reads exactly 0. (The test
//! `axis_aligned_extents_leak_roll_into_pitch` computes this.)

use std::f64::consts::{FRAC_PI_2, PI};

/// Tuning of [`tilt_from_obb`]: the box model and the noise model.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TiltConfig {
    /// Width coefficient `k_w` of the box model `H/W = (k_h/k_w)(1 + |sin q|)`.
    pub k_w: f64,
    /// Height coefficient `k_h` of the box model.
    pub k_h: f64,
    /// Base (floor) σ of the roll angle, radians: model and labeling error.
    pub sigma_roll: f64,
    /// Base (floor) σ of the pitch magnitude, radians.
    pub sigma_pitch_abs: f64,
    /// σ of one corner's localisation, pixels; drives the size-dependent terms.
    pub sigma_px: f64,
    /// σ of a box side relative to the box's long side (a detector's sides err by a few per
    /// cent of the object's size, not by a fixed number of pixels): combined with `sigma_px`
    /// as the corner σ `hypot(σ_px, σ_rel·w)`.
    pub sigma_rel: f64,
    /// Elongation `1 − h/w` below which roll is undefined (a square has no long axis).
    pub min_elongation: f64,
}

impl Default for TiltConfig {
    /// k_w 3, k_h 1, σ_roll 3°, σ_|pitch| 4°, σ_px 0.7 px, σ_rel 0.02, min elongation 0.05.
    fn default() -> Self {
        Self {
            k_w: 3.0,
            k_h: 1.0,
            sigma_roll: 3f64.to_radians(),
            sigma_pitch_abs: 4f64.to_radians(),
            sigma_px: 0.7,
            sigma_rel: 0.02,
            min_elongation: 0.05,
        }
    }
}

/// A measured quantity with its 1-σ uncertainty (same unit: radians here).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Measured {
    /// The estimate.
    pub value: f64,
    /// Its standard deviation.
    pub sigma: f64,
}

/// Tilt read off one oriented box; `None` where the box cannot tell.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ObbTilt {
    /// Image roll in [−π/2, π/2); `None` for a near-square box or a non-finite angle.
    pub roll: Option<Measured>,
    /// Pitch magnitude `|η_pitch|` in [0, π/2]; `None` only for non-finite or non-positive sizes.
    pub pitch_abs: Option<Measured>,
}

/// How far (in units of `|sin q|`) a box may be flatter than the model's flattest box
/// (`H/W = k_h/k_w`) before [`flatter_than_model`] calls it out of the model.
pub const PITCH_RATIO_TOLERANCE: f64 = 0.15;

/// Wraps an angle into [−π/2, π/2) (roll is π-periodic).
fn wrap_half_turn(angle: f64) -> f64 {
    let mut a = angle - PI * ((angle + FRAC_PI_2) / PI).floor();
    if a >= FRAC_PI_2 {
        a -= PI;
    }
    if a < -FRAC_PI_2 {
        a += PI;
    }
    a
}

/// `(k_w/k_h)·(h/w) − 1`: the model's `|sin q|` before clamping to [0, 1].
fn raw_sin_pitch(w: f64, h: f64, cfg: &TiltConfig) -> f64 {
    cfg.k_w / cfg.k_h * (h / w) - 1.0
}

/// True when a box is flatter than the box model allows even at zero pitch
/// (`(k_w/k_h)·h/w − 1 < −PITCH_RATIO_TOLERANCE`): [`tilt_from_obb`] still returns a
/// pitch of 0 for it, and this lets a caller flag the detection (wrong class, truncated
/// box, or a model whose `k_w/k_h` does not fit the airframe).
pub fn flatter_than_model(w: f64, h: f64, cfg: &TiltConfig) -> bool {
    let (w, h) = (w.max(h), w.min(h));
    raw_sin_pitch(w, h, cfg) < -PITCH_RATIO_TOLERANCE
}

/// True when a box is squarer than the box model allows even at 90° of pitch
/// (`(k_w/k_h)·h/w − 1 > 1 + PITCH_RATIO_TOLERANCE`, e.g. a 100×95 px box for the default
/// model): a top view of another airframe, a bird, or a box that is mostly background.
pub fn squarer_than_model(w: f64, h: f64, cfg: &TiltConfig) -> bool {
    let (w, h) = (w.max(h), w.min(h));
    raw_sin_pitch(w, h, cfg) > 1.0 + PITCH_RATIO_TOLERANCE
}

/// True when the box's aspect ratio is outside the box model by more than the tolerance on
/// either side ([`flatter_than_model`] or [`squarer_than_model`]): its pitch magnitude is not
/// reported, since any value read off it would be the clamp's, not the drone's.
pub fn out_of_model(w: f64, h: f64, cfg: &TiltConfig) -> bool {
    flatter_than_model(w, h, cfg) || squarer_than_model(w, h, cfg)
}

/// w ≥ h expected (canonical); confidence in \[0,1\].
///
/// Reads roll and pitch magnitude off a box of sides `w ≥ h` (any pixels) and angle
/// `angle` (radians, long side from +x towards +y). A box with `w < h` is canonicalised
/// first (sides swapped, angle + π/2). Rules:
///
/// * **corner noise** `σ_c = hypot(σ_px, σ_rel·w)`.
/// * **roll** = `angle` wrapped to [−π/2, π/2). With elongation `e = 1 − h/w`, roll is
///   `None` if `e < min_elongation` (a square box has no long axis). Otherwise
///   `σ = √(σ_roll² + geom²) / √c`, where `geom = σ_c·√2 / (w·e)` is the direction
///   noise of the long axis from corner noise (worse for small and for squarish boxes: a
///   100×95 px box gets ≈ 35°) and `c = clamp(confidence, 0.1, 1)`.
/// * **pitch magnitude**: `ρ = h/w`, `s = (k_w/k_h)·ρ − 1`, `value = asin(clamp(s, 0, 1))`.
///   `σ_ρ = ρ·√((σ_c/h)² + (σ_c/w)²)`, `σ_s = hypot((k_w/k_h)·σ_ρ, s − clamp(s))` (a ratio
///   past the model's edge is model error too), and `σ_q` is half the width of the interval
///   `clamp(s) ± σ_s` (clamped to [0, 1]) mapped through `asin` — `σ_s/cos q` inside,
///   growing like `√σ_s` at 90° where `asin` is steep, instead of a floored slope — at least
///   `σ_s/2`; `σ = √(σ_|pitch|² + σ_q²) / √c`. A box outside the model by more than
///   [`PITCH_RATIO_TOLERANCE`] ([`out_of_model`]) gives `None`; within the tolerance it
///   reads 0 or π/2. `None` also for non-finite or non-positive sizes.
///
/// Feed the OBB's own sides, never axis-aligned extents (see the module docs).
pub fn tilt_from_obb(w: f64, h: f64, angle: f64, confidence: f64, cfg: &TiltConfig) -> ObbTilt {
    let sizes_ok = w.is_finite() && h.is_finite() && w > 0.0 && h > 0.0;
    if !sizes_ok {
        return ObbTilt {
            roll: None,
            pitch_abs: None,
        };
    }
    let (w, h, angle) = if w < h {
        (h, w, angle + FRAC_PI_2)
    } else {
        (w, h, angle)
    };
    // A NaN confidence counts as the floor 0.1.
    let conf = if confidence.is_nan() {
        0.1
    } else {
        confidence.clamp(0.1, 1.0)
    };
    let conf_factor = conf.sqrt();

    let sigma_c = cfg.sigma_px.hypot(cfg.sigma_rel * w);
    let elongation = 1.0 - h / w;
    let roll = if angle.is_finite() && elongation >= cfg.min_elongation {
        let geom = sigma_c * std::f64::consts::SQRT_2 / (w * elongation);
        Some(Measured {
            value: wrap_half_turn(angle),
            sigma: cfg.sigma_roll.hypot(geom) / conf_factor,
        })
    } else {
        None
    };

    let rho = h / w;
    let raw = raw_sin_pitch(w, h, cfg);
    let pitch_abs = (!out_of_model(w, h, cfg)).then(|| {
        let clamped = raw.clamp(0.0, 1.0);
        let q = clamped.asin();
        let sigma_rho = rho * (sigma_c / h).hypot(sigma_c / w);
        // A ratio past the model's edge (within the tolerance) is model error too.
        let sigma_s = (cfg.k_w / cfg.k_h * sigma_rho).hypot(raw - clamped);
        let lo = (clamped - sigma_s).clamp(0.0, 1.0).asin();
        let hi = (clamped + sigma_s).clamp(0.0, 1.0).asin();
        let sigma_q = (0.5 * (hi - lo)).max(0.5 * sigma_s);
        Measured {
            value: q,
            sigma: cfg.sigma_pitch_abs.hypot(sigma_q) / conf_factor,
        }
    });

    ObbTilt { roll, pitch_abs }
}

/// The forward box model, so tests (and simulators) can round-trip: a drone at `(cx, cy)`
/// whose long side spans `span` px, with image roll `roll` and pitch `pitch_abs` (rad).
///
/// Returns `(cx, cy, W, H, angle)` with `W = span`,
/// `H = span·(k_h/k_w)·(1 + |sin pitch_abs|)` and `angle = roll` wrapped to [−π/2, π/2).
/// (The paper sizes `W = k_w·√A` from the drone's apparent area `A`; here the span is
/// given directly.) If a configuration makes `H > W`, the result is canonicalised
/// (sides swapped, angle + π/2) so it is a valid input to [`tilt_from_obb`].
pub fn obb_from_tilt(
    cx: f64,
    cy: f64,
    span: f64,
    roll: f64,
    pitch_abs: f64,
    cfg: &TiltConfig,
) -> (f64, f64, f64, f64, f64) {
    let w = span;
    let h = span * (cfg.k_h / cfg.k_w) * (1.0 + pitch_abs.sin().abs());
    if h > w {
        (cx, cy, h, w, wrap_half_turn(roll + FRAC_PI_2))
    } else {
        (cx, cy, w, h, wrap_half_turn(roll))
    }
}

#[cfg(test)]
#[path = "obb_tilt_tests.rs"]
mod tests;
