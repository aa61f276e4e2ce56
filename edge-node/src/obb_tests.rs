//! Tests of decoding, ProbIoU, NMS, mapping back and corners, on hand-made tensors.

use super::*;
use std::f32::consts::{FRAC_PI_2, FRAC_PI_4, PI};

/// One anchor of a hand-made tensor: (cx, cy, w, h, class scores, angle).
struct Anchor<'a>(f32, f32, f32, f32, &'a [f32], f32);

/// Lays anchors out channel-major, as the exported model does: row c = channel c.
fn tensor(anchors: &[Anchor<'_>], num_classes: usize) -> Vec<f32> {
    let n = anchors.len();
    let channels = 4 + num_classes + 1;
    let mut t = vec![0.0; channels * n];
    for (i, a) in anchors.iter().enumerate() {
        assert_eq!(a.4.len(), num_classes);
        let values = [a.0, a.1, a.2, a.3]
            .into_iter()
            .chain(a.4.iter().copied())
            .chain([a.5]);
        for (c, v) in values.enumerate() {
            t[c * n + i] = v;
        }
    }
    t
}

fn decode_all(anchors: &[Anchor<'_>], nc: usize, thr: f32) -> Result<Decoded, DecodeError> {
    decode(&tensor(anchors, nc), 4 + nc + 1, anchors.len(), nc, thr)
}

fn in_range(angle: f32) -> bool {
    (-FRAC_PI_2..FRAC_PI_2).contains(&angle)
}

fn obb(cx: f32, cy: f32, w: f32, h: f32, angle: f32) -> Obb {
    Obb {
        cx,
        cy,
        w,
        h,
        angle,
        score: 0.9,
        class: 0,
    }
}

#[test]
fn decode_swaps_tall_box_and_turns_angle_by_quarter() -> Result<(), DecodeError> {
    let d = decode_all(&[Anchor(100.0, 50.0, 10.0, 30.0, &[0.9], 0.3)], 1, 0.25)?;
    assert_eq!(d.boxes.len(), 1);
    let b = d.boxes[0];
    assert_eq!((b.cx, b.cy, b.w, b.h), (100.0, 50.0, 30.0, 10.0));
    // 0.3 + π/2 ≈ 1.87 is outside [−π/2, π/2): wraps to 0.3 − π/2.
    assert!((b.angle - (0.3 - FRAC_PI_2)).abs() < 1e-6, "{}", b.angle);
    assert!(in_range(b.angle));
    assert_eq!((b.score, b.class), (0.9, 0));
    Ok(())
}

#[test]
fn decode_wraps_model_angle_range_edges() -> Result<(), DecodeError> {
    let eps = 1e-3;
    let anchors = [
        Anchor(0.0, 0.0, 30.0, 10.0, &[0.9], 3.0 * FRAC_PI_4 - eps),
        Anchor(0.0, 0.0, 30.0, 10.0, &[0.9], -FRAC_PI_4),
        Anchor(0.0, 0.0, 10.0, 30.0, &[0.9], -FRAC_PI_4),
        Anchor(0.0, 0.0, 10.0, 30.0, &[0.9], 3.0 * FRAC_PI_4 - eps),
        Anchor(0.0, 0.0, 30.0, 10.0, &[0.9], FRAC_PI_2),
    ];
    let d = decode_all(&anchors, 1, 0.25)?;
    let got: Vec<f32> = d.boxes.iter().map(|b| b.angle).collect();
    let want = [
        -FRAC_PI_4 - eps,
        -FRAC_PI_4,
        FRAC_PI_4,
        FRAC_PI_4 - eps,
        -FRAC_PI_2,
    ];
    for (g, w) in got.iter().zip(want) {
        assert!((g - w).abs() < 1e-5, "got {got:?}, want {want:?}");
        assert!(in_range(*g));
    }
    Ok(())
}

#[test]
fn canonical_keeps_the_rectangle_and_its_invariants() {
    for i in -40..=40 {
        let angle = i as f32 * 0.1; // −4 .. 4 rad, beyond the model range on purpose
        for &(w, h) in &[(30.0, 10.0), (10.0, 30.0), (20.0, 20.0)] {
            let (cx, cy, cw, ch, ca) = canonical(5.0, -3.0, w, h, angle);
            assert!(
                cw >= ch && in_range(ca),
                "{w}x{h}@{angle} -> {cw}x{ch}@{ca}"
            );
            assert_eq!((cx, cy), (5.0, -3.0));
            // Same rectangle: every original corner is a canonical corner.
            let orig = corners(&obb(cx, cy, w, h, angle));
            let canon = corners(&obb(cx, cy, cw, ch, ca));
            for p in orig {
                let near = canon
                    .iter()
                    .any(|q| (p.0 - q.0).abs() < 1e-4 && (p.1 - q.1).abs() < 1e-4);
                assert!(near, "corner {p:?} of {w}x{h}@{angle} not in {canon:?}");
            }
        }
    }
}

#[test]
fn decode_applies_score_threshold_and_best_class() -> Result<(), DecodeError> {
    let anchors = [
        Anchor(10.0, 10.0, 20.0, 5.0, &[0.1, 0.3, 0.2], 0.0),
        Anchor(20.0, 20.0, 20.0, 5.0, &[0.2, 0.1, 0.7], 0.1),
        Anchor(30.0, 30.0, 20.0, 5.0, &[0.5, 0.4, 0.0], 0.2), // exactly at threshold: kept
        Anchor(40.0, 40.0, 20.0, 5.0, &[0.49, 0.0, 0.0], 0.3),
    ];
    let d = decode_all(&anchors, 3, 0.5)?;
    let kept: Vec<(f32, usize, f32)> = d.boxes.iter().map(|b| (b.cx, b.class, b.score)).collect();
    assert_eq!(kept, vec![(20.0, 2, 0.7), (30.0, 0, 0.5)]);
    assert_eq!((d.skipped_non_finite, d.skipped_degenerate), (0, 0));
    Ok(())
}

#[test]
fn decode_skips_and_counts_non_finite_and_degenerate() -> Result<(), DecodeError> {
    let anchors = [
        Anchor(f32::NAN, 10.0, 20.0, 5.0, &[0.9], 0.0),
        Anchor(10.0, 10.0, 20.0, 5.0, &[f32::INFINITY], 0.0),
        Anchor(10.0, 10.0, 20.0, 5.0, &[0.9], f32::NAN),
        Anchor(10.0, 10.0, 20.0, f32::NEG_INFINITY, &[0.01], 0.0), // counted even below thr
        Anchor(10.0, 10.0, 0.0, 5.0, &[0.9], 0.0),
        Anchor(10.0, 10.0, 20.0, -1.0, &[0.9], 0.0),
        Anchor(10.0, 10.0, 0.0, 0.0, &[0.01], 0.0), // degenerate below thr: not counted
        Anchor(77.0, 10.0, 20.0, 5.0, &[0.9], 0.0),
    ];
    let d = decode_all(&anchors, 1, 0.25)?;
    assert_eq!(d.skipped_non_finite, 4);
    assert_eq!(d.skipped_degenerate, 2);
    assert_eq!(d.boxes.len(), 1);
    assert_eq!(d.boxes[0].cx, 77.0);
    Ok(())
}

#[test]
fn decode_rejects_wrong_sizes() {
    let t = tensor(&[Anchor(0.0, 0.0, 2.0, 1.0, &[0.9, 0.1], 0.0)], 2);
    assert_eq!(decode(&t, 7, 1, 2, 0.5).map(|d| d.boxes.len()), Ok(1));
    assert!(matches!(
        decode(&t[..6], 7, 1, 2, 0.5),
        Err(DecodeError::TensorLength {
            expected: 7,
            actual: 6
        })
    ));
    assert!(matches!(
        decode(&t, 7, 2, 2, 0.5),
        Err(DecodeError::TensorLength {
            expected: 14,
            actual: 7
        })
    ));
    assert!(matches!(
        decode(&t, 7, 1, 3, 0.5),
        Err(DecodeError::ChannelMismatch {
            channels: 7,
            num_classes: 3,
            expected: 8
        })
    ));
    assert!(matches!(
        decode(&t, 7, 0, 2, 0.5),
        Err(DecodeError::ZeroSize { .. })
    ));
    assert!(matches!(
        decode(&t, 5, 1, 0, 0.5),
        Err(DecodeError::ZeroSize { .. })
    ));
    assert!(matches!(
        decode(&[], usize::MAX, 2, usize::MAX - 5, 0.5),
        Err(DecodeError::Overflow { .. })
    ));
}

/// Direct f64 transcription of ultralytics' `_get_covariance_matrix` + `batch_probiou`
/// for one pair, written independently of the library code.
fn reference_probiou(b1: [f64; 5], b2: [f64; 5]) -> f64 {
    let eps = 1e-7;
    let cov = |b: [f64; 5]| {
        let (a, bb, c) = (b[2].powi(2) / 12.0, b[3].powi(2) / 12.0, b[4]);
        let (cos, sin) = (c.cos(), c.sin());
        let (cos2, sin2) = (cos.powi(2), sin.powi(2));
        (
            a * cos2 + bb * sin2,
            a * sin2 + bb * cos2,
            (a - bb) * cos * sin,
        )
    };
    let (x1, y1, x2, y2) = (b1[0], b1[1], b2[0], b2[1]);
    let (a1, b1_, c1) = cov(b1);
    let (a2, b2_, c2) = cov(b2);
    let t1 = (((a1 + a2) * (y1 - y2).powi(2) + (b1_ + b2_) * (x1 - x2).powi(2))
        / ((a1 + a2) * (b1_ + b2_) - (c1 + c2).powi(2) + eps))
        * 0.25;
    let t2 = (((c1 + c2) * (x2 - x1) * (y1 - y2))
        / ((a1 + a2) * (b1_ + b2_) - (c1 + c2).powi(2) + eps))
        * 0.5;
    let t3 = (((a1 + a2) * (b1_ + b2_) - (c1 + c2).powi(2))
        / (4.0 * ((a1 * b1_ - c1.powi(2)).max(0.0) * (a2 * b2_ - c2.powi(2)).max(0.0)).sqrt()
            + eps)
        + eps)
        .ln()
        * 0.5;
    let bd = (t1 + t2 + t3).clamp(eps, 100.0);
    let hd = (1.0 - (-bd).exp() + eps).sqrt();
    1.0 - hd
}

fn as_f64(b: &Obb) -> [f64; 5] {
    [b.cx, b.cy, b.w, b.h, b.angle].map(f64::from)
}

#[test]
fn probiou_identical_disjoint_symmetric_and_periodic() {
    let a = obb(100.0, 100.0, 40.0, 12.0, 0.4);
    assert!(probiou(&a, &a) > 0.999, "{}", probiou(&a, &a));
    let far = obb(400.0, 100.0, 40.0, 12.0, 0.4);
    assert!(probiou(&a, &far).abs() < 1e-3, "{}", probiou(&a, &far));
    let others = [
        obb(105.0, 98.0, 30.0, 15.0, -0.7),
        obb(110.0, 104.0, 40.0, 12.0, 1.2),
        obb(100.0, 100.0, 12.0, 40.0, 0.4),
        far,
    ];
    for b in &others {
        assert!((probiou(&a, b) - probiou(b, &a)).abs() < 1e-6);
    }
    let turned = Obb {
        angle: a.angle + PI,
        ..a
    };
    assert!((probiou(&a, &turned) - probiou(&a, &a)).abs() < 1e-6);
    let swapped = Obb {
        w: a.h,
        h: a.w,
        angle: a.angle + FRAC_PI_2,
        ..a
    };
    assert!(probiou(&a, &swapped) > 0.999);
    // w/h swapped without turning is a different (crossing) box.
    let crossed = Obb {
        w: a.h,
        h: a.w,
        ..a
    };
    assert!(probiou(&a, &crossed) < 0.6);
}

#[test]
fn probiou_matches_ultralytics_formula() {
    let boxes = [
        obb(100.0, 100.0, 40.0, 12.0, 0.4),
        obb(105.0, 98.0, 30.0, 15.0, -0.7),
        obb(110.0, 104.0, 40.0, 12.0, 1.2),
        obb(100.0, 100.0, 12.0, 40.0, 0.4),
        obb(130.0, 90.0, 25.0, 25.0, 0.0),
        obb(300.0, 90.0, 25.0, 5.0, -1.5),
    ];
    for a in &boxes {
        for b in &boxes {
            let want = reference_probiou(as_f64(a), as_f64(b));
            let got = f64::from(probiou(a, b));
            assert!((got - want).abs() < 1e-6, "{a:?} {b:?}: {got} vs {want}");
        }
    }
}

#[test]
fn probiou_closed_form_for_shifted_axis_aligned_boxes() {
    // Same 10×4 box shifted by 5 px along its long side: c = 0, t2 = 0, t3 ≈ 0 and
    // t1 = dx²·2b / (4·2a·2b) = dx² / (8a) with a = w²/12, so bd = 1.5·dx²/w² = 0.375.
    let a = obb(0.0, 0.0, 10.0, 4.0, 0.0);
    let b = obb(5.0, 0.0, 10.0, 4.0, 0.0);
    let want = 1.0 - (1.0 - (-0.375_f64).exp()).sqrt(); // ≈ 0.4408
    assert!(
        (f64::from(probiou(&a, &b)) - want).abs() < 1e-4,
        "{}",
        probiou(&a, &b)
    );
}

#[test]
fn nms_keeps_best_of_duplicates_and_the_separate_box() {
    let mk = |cx: f32, score: f32| Obb {
        score,
        ..obb(cx, 50.0, 40.0, 12.0, 0.2)
    };
    let boxes = vec![
        mk(100.5, 0.8),
        mk(100.0, 0.95),
        mk(99.5, 0.85),
        mk(300.0, 0.5),
    ];
    let kept = nms_rotated(boxes, 0.45, 300);
    assert_eq!(kept.len(), 2);
    assert_eq!((kept[0].cx, kept[0].score), (100.0, 0.95));
    assert_eq!((kept[1].cx, kept[1].score), (300.0, 0.5));
}

#[test]
fn nms_is_class_aware() {
    let a = obb(100.0, 50.0, 40.0, 12.0, 0.2);
    let b = Obb {
        class: 1,
        score: 0.7,
        ..a
    };
    let c = Obb { score: 0.6, ..a };
    let kept = nms_rotated(vec![a, b, c], 0.45, 300);
    let classes: Vec<usize> = kept.iter().map(|k| k.class).collect();
    assert_eq!(classes, vec![0, 1]);
}

#[test]
fn nms_respects_max_detections_and_score_order() {
    let boxes: Vec<Obb> = (0..10)
        .map(|i| Obb {
            score: 0.1 * i as f32,
            ..obb(100.0 * i as f32, 0.0, 20.0, 8.0, 0.0)
        })
        .collect();
    let kept = nms_rotated(boxes.clone(), 0.45, 3);
    let scores: Vec<f32> = kept.iter().map(|k| k.score).collect();
    assert_eq!(scores, [9, 8, 7].map(|i| 0.1 * i as f32));
    assert!(nms_rotated(boxes, 0.45, 0).is_empty());
    assert!(nms_rotated(Vec::new(), 0.45, 10).is_empty());
}

#[test]
fn nms_suppresses_strictly_above_threshold() {
    let a = obb(0.0, 0.0, 10.0, 4.0, 0.0);
    let b = Obb {
        score: 0.5,
        ..obb(5.0, 0.0, 10.0, 4.0, 0.0)
    };
    let iou = probiou(&a, &b);
    assert_eq!(
        nms_rotated(vec![a, b], iou, 10).len(),
        2,
        "iou == thr keeps"
    );
    assert_eq!(nms_rotated(vec![a, b], iou - 1e-4, 10).len(), 1);
}

#[test]
fn to_source_maps_centre_and_scales_sides() -> Result<(), DecodeError> {
    let lb = Letterbox::new(1920, 1080, 640, 640)?; // scale 1/3, pad_top 140
    let b = Obb {
        score: 0.8,
        class: 2,
        ..obb(320.0, 320.0, 30.0, 9.0, 0.5)
    };
    let s = to_source(&b, &lb);
    assert!(
        (s.cx - 960.0).abs() < 1e-3 && (s.cy - 540.0).abs() < 1e-3,
        "{s:?}"
    );
    assert!((s.w - 90.0).abs() < 1e-3 && (s.h - 27.0).abs() < 1e-3);
    assert_eq!((s.angle, s.score, s.class), (0.5, 0.8, 2));
    Ok(())
}

#[test]
fn corners_follow_ultralytics_order_around_the_box() {
    let b = obb(10.0, 20.0, 8.0, 4.0, 0.0);
    assert_eq!(
        corners(&b),
        [(14.0, 22.0), (14.0, 18.0), (6.0, 18.0), (6.0, 22.0)]
    );
    let r = obb(10.0, 20.0, 8.0, 4.0, 0.6);
    let c = corners(&r);
    let dist = |p: (f32, f32), q: (f32, f32)| (p.0 - q.0).hypot(p.1 - q.1);
    // Consecutive corners are joined by the sides h, w, h, w; diagonals are equal.
    let sides = [
        dist(c[0], c[1]),
        dist(c[1], c[2]),
        dist(c[2], c[3]),
        dist(c[3], c[0]),
    ];
    for (s, want) in sides.iter().zip([4.0, 8.0, 4.0, 8.0]) {
        assert!((s - want).abs() < 1e-4, "{sides:?}");
    }
    assert!((dist(c[0], c[2]) - dist(c[1], c[3])).abs() < 1e-4);
    let mean = c
        .iter()
        .fold((0.0, 0.0), |m, p| (m.0 + p.0 / 4.0, m.1 + p.1 / 4.0));
    assert!((mean.0 - 10.0).abs() < 1e-4 && (mean.1 - 20.0).abs() < 1e-4);
    // The long side c[1] → c[2] points along −(cos θ, sin θ).
    let (dx, dy) = (c[2].0 - c[1].0, c[2].1 - c[1].1);
    assert!((dy.atan2(dx) - (0.6 - PI)).abs() < 1e-4);
}

#[test]
fn wrapped_angles_stay_in_range_next_to_the_edges() {
    // Every f32 within 64 ulps of the odd multiples of π/2 (where the floor-based wrap
    // can round onto the excluded end) and of the model range ends.
    let centres = [
        -3.0 * FRAC_PI_2,
        -FRAC_PI_2,
        FRAC_PI_2,
        3.0 * FRAC_PI_2,
        -FRAC_PI_4,
        3.0 * FRAC_PI_4,
    ];
    for c in centres {
        for d in -64i32..=64 {
            let a = f32::from_bits(c.to_bits().wrapping_add_signed(d));
            for (w, h) in [(3.0, 1.0), (1.0, 3.0)] {
                let (_, _, _, _, out) = canonical(0.0, 0.0, w, h, a);
                assert!(in_range(out), "{a} ({w}x{h}) -> {out}");
            }
        }
    }
}

#[test]
fn decode_with_nan_threshold_keeps_nothing() -> Result<(), DecodeError> {
    let d = decode_all(&[Anchor(1.0, 1.0, 4.0, 2.0, &[0.9], 0.0)], 1, f32::NAN)?;
    assert!(d.boxes.is_empty());
    Ok(())
}
