//! Oriented boxes from a raw YOLO-OBB tensor: decoding, ProbIoU, rotated NMS, mapping
//! back to the frame and corner extraction.
//!
//! Conventions checked against ultralytics:
//! * tensor layout `(1, 4 + nc + 1, anchors)`: `cx, cy, w, h` in input pixels, `nc`
//!   sigmoid class scores, then the angle, `(sigmoid − 0.25)·π ∈ [−π/4, 3π/4)`
//!   (`ultralytics/nn/modules/head.py`, `OBB.forward`);
//! * [`probiou`] transcribes `batch_probiou` / `_get_covariance_matrix`
//!   (`ultralytics/utils/metrics.py`), evaluated in f64;
//! * [`corners`] has the point order of `xywhr2xyxyxyxy` (`ultralytics/utils/ops.py`).
//!
//! Deliberate differences (see the crate docs): angles are wrapped to [−π/2, π/2) where
//! `regularize_rboxes` uses [0, π); the score test is `≥` where ultralytics uses `>`;
//! NMS is greedy where ultralytics' `nms_rotated` is "fast NMS".

use std::f32::consts::{FRAC_PI_2, PI};

use crate::error::DecodeError;
use crate::letterbox::Letterbox;

/// An oriented box: centre, long side `w` ≥ short side `h`, angle of the long side in [−π/2, π/2)
/// measured from +x towards +y (image coordinates, y down: clockwise on screen).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Obb {
    /// Centre x (pixels of whatever image the box lives in).
    pub cx: f32,
    /// Centre y (pixels, y down).
    pub cy: f32,
    /// Long side length.
    pub w: f32,
    /// Short side length.
    pub h: f32,
    /// Direction of the long side, radians in [−π/2, π/2), +x towards +y.
    pub angle: f32,
    /// Best class score (already sigmoid-ed by the model).
    pub score: f32,
    /// Index of the best class.
    pub class: usize,
}

/// Wraps an angle into [−π/2, π/2) (the direction of an undirected axis is π-periodic).
fn wrap_half_turn(angle: f32) -> f32 {
    let mut a = angle - PI * ((angle + FRAC_PI_2) / PI).floor();
    // Float noise can leave `a` a hair outside the interval; one correction suffices.
    if a >= FRAC_PI_2 {
        a -= PI;
    }
    if a < -FRAC_PI_2 {
        a += PI;
    }
    a
}

/// Puts a rotated rectangle in canonical form so that equal boxes compare equal:
/// w<h → swap, angle += π/2; wrap angle to [−π/2, π/2).
///
/// Returns `(cx, cy, w, h, angle)`; the rectangle covered is unchanged. A square
/// (`w == h`) is not swapped (ultralytics' `regularize_rboxes` swaps on `w <= h`; for
/// a square both describe the same rectangle).
pub fn canonical(cx: f32, cy: f32, w: f32, h: f32, angle: f32) -> (f32, f32, f32, f32, f32) {
    if w < h {
        (cx, cy, h, w, wrap_half_turn(angle + FRAC_PI_2))
    } else {
        (cx, cy, w, h, wrap_half_turn(angle))
    }
}

/// Result of [`decode`]: the boxes above threshold plus counts of what was thrown away,
/// so a misbehaving model (NaNs after a bad export, zero-size boxes) is visible in logs.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Decoded {
    /// Canonical boxes in model-input pixels, in anchor order (not sorted, not NMS-ed).
    pub boxes: Vec<Obb>,
    /// Anchors with any non-finite value (box, any class score or angle), whatever their score.
    pub skipped_non_finite: usize,
    /// Anchors that passed the score threshold but had `w ≤ 0` or `h ≤ 0`.
    pub skipped_degenerate: usize,
}

/// Decodes a raw YOLO-OBB output tensor laid out (1, 4 + num_classes + 1, anchors), channel-major
/// (row c holds channel c for every anchor): cx, cy, w, h (input px), class scores (sigmoid already
/// applied by the model), angle (rad, model range [−π/4, 3π/4)). Keeps boxes whose best class score
/// ≥ score_threshold; skips boxes with non-finite values or w,h ≤ 0 (count them).
///
/// The best class is the first maximum (argmax). Kept boxes are [`canonical`].
pub fn decode(
    output: &[f32],
    channels: usize,
    anchors: usize,
    num_classes: usize,
    score_threshold: f32,
) -> Result<Decoded, DecodeError> {
    if anchors == 0 {
        return Err(DecodeError::ZeroSize { what: "anchors" });
    }
    if num_classes == 0 {
        return Err(DecodeError::ZeroSize {
            what: "num_classes",
        });
    }
    let expected_channels = num_classes.checked_add(5).ok_or(DecodeError::Overflow {
        what: "channel count",
    })?;
    if channels != expected_channels {
        return Err(DecodeError::ChannelMismatch {
            channels,
            num_classes,
            expected: expected_channels,
        });
    }
    let expected_len = channels.checked_mul(anchors).ok_or(DecodeError::Overflow {
        what: "tensor length",
    })?;
    if output.len() != expected_len {
        return Err(DecodeError::TensorLength {
            expected: expected_len,
            actual: output.len(),
        });
    }

    // Channel rows; the length check above makes every `next()` succeed.
    let missing = DecodeError::TensorLength {
        expected: expected_len,
        actual: output.len(),
    };
    let mut rows = output.chunks_exact(anchors);
    let mut next_row = || rows.next().ok_or_else(|| missing.clone());
    let (cx, cy, w, h) = (next_row()?, next_row()?, next_row()?, next_row()?);
    let class_rows: Vec<&[f32]> = (0..num_classes)
        .map(|_| next_row())
        .collect::<Result<_, _>>()?;
    let angle = next_row()?;

    // Pass 1, row by row (contiguous reads): best class per anchor, and whether any
    // value of the anchor is non-finite.
    let mut best = vec![f32::NEG_INFINITY; anchors];
    let mut best_class = vec![0usize; anchors];
    let mut bad = vec![false; anchors];
    for (class, row) in class_rows.iter().enumerate() {
        for ((&v, (b, bc)), bad) in row
            .iter()
            .zip(best.iter_mut().zip(best_class.iter_mut()))
            .zip(bad.iter_mut())
        {
            if !v.is_finite() {
                *bad = true;
            } else if v > *b {
                *b = v;
                *bc = class;
            }
        }
    }
    for row in [cx, cy, w, h, angle] {
        for (&v, bad) in row.iter().zip(bad.iter_mut()) {
            *bad |= !v.is_finite();
        }
    }

    // Pass 2, anchor by anchor: threshold, degenerate check, canonical form.
    let mut decoded = Decoded::default();
    let per_anchor = cx
        .iter()
        .zip(cy)
        .zip(w.iter().zip(h))
        .zip(angle)
        .zip(best.iter().zip(&best_class).zip(&bad));
    for ((((&x, &y), (&bw, &bh)), &a), ((&score, &class), &is_bad)) in per_anchor {
        if is_bad {
            decoded.skipped_non_finite += 1;
            continue;
        }
        // A NaN threshold keeps nothing rather than everything.
        if score < score_threshold || score_threshold.is_nan() {
            continue;
        }
        if bw <= 0.0 || bh <= 0.0 {
            decoded.skipped_degenerate += 1;
            continue;
        }
        let (cx, cy, w, h, angle) = canonical(x, y, bw, bh, a);
        decoded.boxes.push(Obb {
            cx,
            cy,
            w,
            h,
            angle,
            score,
            class,
        });
    }
    Ok(decoded)
}

/// The Gaussian ultralytics fits to a box (`_get_covariance_matrix`), in f64, plus the
/// centre; precomputed once per box for NMS.
#[derive(Debug, Clone, Copy)]
struct Gauss {
    x: f64,
    y: f64,
    a: f64,
    b: f64,
    c: f64,
    /// `max(a·b − c², 0)`, the clamped determinant.
    det: f64,
}

impl Gauss {
    fn of(o: &Obb) -> Self {
        let va = f64::from(o.w).powi(2) / 12.0;
        let vb = f64::from(o.h).powi(2) / 12.0;
        let (sin, cos) = f64::from(o.angle).sin_cos();
        let (cos2, sin2) = (cos * cos, sin * sin);
        let a = va * cos2 + vb * sin2;
        let b = va * sin2 + vb * cos2;
        let c = (va - vb) * cos * sin;
        Self {
            x: f64::from(o.cx),
            y: f64::from(o.cy),
            a,
            b,
            c,
            det: (a * b - c * c).max(0.0),
        }
    }

    /// `1 − Hellinger distance` between the two Gaussians (`batch_probiou`).
    fn probiou(&self, o: &Self) -> f64 {
        const EPS: f64 = 1e-7;
        let (sa, sb, sc) = (self.a + o.a, self.b + o.b, self.c + o.c);
        let (dx, dy) = (self.x - o.x, self.y - o.y);
        let det_sum = sa * sb - sc * sc;
        let t1 = (sa * dy * dy + sb * dx * dx) / (det_sum + EPS) * 0.25;
        // ultralytics: (c1 + c2) · (x2 − x1) · (y1 − y2), i.e. −sc·dx·dy with dx = x1 − x2.
        let t2 = (sc * -dx * dy) / (det_sum + EPS) * 0.5;
        // det_sum ≥ 0 mathematically; the clamp keeps the log finite under rounding.
        let t3 = (det_sum.max(0.0) / (4.0 * (self.det * o.det).sqrt() + EPS) + EPS).ln() * 0.5;
        let bd = t1 + t2 + t3;
        if bd.is_nan() {
            return f64::NAN;
        }
        let bd = bd.clamp(EPS, 100.0);
        let hd = (1.0 - (-bd).exp() + EPS).sqrt();
        1.0 - hd
    }
}

/// Probabilistic IoU of two oriented boxes (ultralytics `batch_probiou`: Gaussian with covariance from w²/12, h²/12 rotated; Bhattacharyya distance clamped to [eps, 100]; 1 − Hellinger distance).
///
/// Evaluated in f64 (ultralytics runs it in float32). Identical boxes give ≈ 0.99955
/// rather than 1, and far-apart boxes ≈ −5e-8 rather than 0, both because of the
/// `eps = 1e-7` terms, as in ultralytics. Invariant under angle + π and under
/// (w, h, angle) → (h, w, angle + π/2). NaN if an input is NaN.
pub fn probiou(a: &Obb, b: &Obb) -> f32 {
    Gauss::of(a).probiou(&Gauss::of(b)) as f32
}

/// Class-aware greedy NMS by descending score with `probiou` > iou_threshold suppressing, at most max_detections kept.
///
/// Returned in descending score order (ties keep input order). Boxes with a NaN score
/// are dropped. Only boxes of the same class suppress each other. Greedy: a suppressed
/// box suppresses nothing (ultralytics' fast NMS lets it; see the crate docs).
pub fn nms_rotated(boxes: Vec<Obb>, iou_threshold: f32, max_detections: usize) -> Vec<Obb> {
    let mut boxes: Vec<Obb> = boxes.into_iter().filter(|b| !b.score.is_nan()).collect();
    boxes.sort_by(|a, b| b.score.total_cmp(&a.score));
    let mut kept: Vec<(Obb, Gauss)> = Vec::with_capacity(max_detections.min(boxes.len()));
    for candidate in boxes {
        if kept.len() >= max_detections {
            break;
        }
        let g = Gauss::of(&candidate);
        let suppressed = kept
            .iter()
            .any(|(k, kg)| k.class == candidate.class && kg.probiou(&g) as f32 > iou_threshold);
        if !suppressed {
            kept.push((candidate, g));
        }
    }
    kept.into_iter().map(|(b, _)| b).collect()
}

/// Maps a box from model-input pixels back to frame pixels (centre through `Letterbox::to_source`, sides divided by scale; angle unchanged).
///
/// The angle is unchanged because the letterbox scales both axes by the same factor.
/// No clipping to the frame is done (ultralytics clips; a drone half out of view keeps
/// its true extent here).
pub fn to_source(b: &Obb, lb: &Letterbox) -> Obb {
    let (cx, cy) = lb.to_source(b.cx, b.cy);
    Obb {
        cx,
        cy,
        w: b.w / lb.scale,
        h: b.h / lb.scale,
        ..*b
    }
}

/// The four corners (for drawing and for YOLO-OBB labels), in order around the box.
///
/// Same order as ultralytics' `xywhr2xyxyxyxy`: with `u = (w/2)(cos θ, sin θ)` along the
/// long side and `v = (h/2)(−sin θ, cos θ)` along the short side, the corners are
/// `c + u + v`, `c + u − v`, `c − u − v`, `c − u + v`.
pub fn corners(b: &Obb) -> [(f32, f32); 4] {
    let (sin, cos) = b.angle.sin_cos();
    let (ux, uy) = (0.5 * b.w * cos, 0.5 * b.w * sin);
    let (vx, vy) = (-0.5 * b.h * sin, 0.5 * b.h * cos);
    [
        (b.cx + ux + vx, b.cy + uy + vy),
        (b.cx + ux - vx, b.cy + uy - vy),
        (b.cx - ux - vx, b.cy - uy - vy),
        (b.cx - ux + vx, b.cy - uy + vy),
    ]
}

#[cfg(test)]
#[path = "obb_tests.rs"]
mod tests;
