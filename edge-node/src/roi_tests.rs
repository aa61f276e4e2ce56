use super::*;
use crate::letterbox::Letterbox;
use crate::obb::to_source;
use nalgebra::UnitQuaternion;
use protocol::geometry::FovModel;

fn cfg() -> RoiConfig {
    RoiConfig {
        model: PathBuf::from("roi.onnx"),
        full_scan_every: 10,
        max_track_age_s: 0.5,
        miss_limit: 3,
        gate_sigma: 3.0,
        maneuver_accel_mps2: 6.0,
        box_margin_px: 24.0,
    }
}

/// A 1920×1080 camera with a 60°×33.75° linear field of view at the origin looking north
/// (FRD camera = NED world): 32 px per degree on both axes.
fn camera() -> (CameraGeometry, CameraPose) {
    let m = FovModel {
        width_px: 1920.0,
        height_px: 1080.0,
        fov_x_rad: 60f64.to_radians(),
        fov_y_rad: 33.75f64.to_radians(),
    };
    (
        CameraGeometry::fov(m, (1920, 1080)),
        CameraPose::new(Vector3::zeros(), UnitQuaternion::identity()),
    )
}

fn track(p: [f64; 3], sigma: f64) -> EstimateRow {
    EstimateRow {
        t_ns: 1_000_000_000,
        p,
        v: [0.0; 3],
        a: [0.0; 3],
        pred_t_ns: 1_500_000_000,
        pred_p: p,
        sigma_p: [sigma; 3],
    }
}

#[test]
fn a_box_found_in_a_crop_maps_back_to_frame_pixels_exactly() {
    // A crop of the ROI model's size is letterboxed at scale 1 with no padding, so the model's
    // box is the crop's box; moving it by the crop's corner gives the frame's.
    let lb = Letterbox::new(320, 320, 320, 320).expect("letterbox");
    assert_eq!((lb.scale, lb.pad_left, lb.pad_top), (1.0, 0, 0));
    let model_box = Obb {
        cx: 161.25,
        cy: 40.5,
        w: 12.0,
        h: 5.5,
        angle: 0.3,
        score: 0.8,
        class: 0,
    };
    let b = to_frame(&to_source(&model_box, &lb), 1234, 567);
    assert_eq!((b.cx, b.cy), (1395.25, 607.5));
    assert_eq!((b.w, b.h, b.angle, b.score), (12.0, 5.5, 0.3, 0.8));
}

#[test]
fn prediction_is_constant_acceleration_and_the_disc_grows_with_the_gap() {
    let mut t = track([100.0, 0.0, -10.0], 0.5);
    t.v = [2.0, -1.0, 0.0];
    t.a = [0.0, 4.0, 0.0];
    // 0.25 s later: p + v dt + a dt²/2 = (100.5, -0.25 + 0.125, -10).
    let (p, r) = predict(&t, t.t_ns + 250_000_000, &cfg());
    assert!(
        (p - Vector3::new(100.5, -0.125, -10.0)).norm() < 1e-12,
        "{p}"
    );
    // 3 σ + ½ · 6 m/s² · (0.25 s)² = 1.5 + 0.1875.
    assert!((r - 1.6875).abs() < 1e-12, "{r}");
}

#[test]
fn the_crop_is_centred_on_the_projected_prediction_and_clamped_to_the_frame() {
    let (cam, pose) = camera();
    let mut planner = RoiPlanner::new(cfg(), (320, 320));
    planner.record(&Scan::Full(FullReason::NoTrack), &[]);
    // 10° right and 5° up of the axis, 100 m ahead: pixel (959.5 + 320, 539.5 − 160).
    let (az, el) = (10f64.to_radians(), 5f64.to_radians());
    let p = [100.0, 100.0 * az.tan(), -100.0 * el.tan() / az.cos()];
    let t = track(p, 0.3);
    let scan = planner.plan(t.t_ns, Some(&t), &pose, &cam);
    let Scan::Crop { x0, y0, predicted } = scan else {
        panic!("expected a crop, got {scan:?}");
    };
    let (u, v) = cam.pixel(&Vector3::from(p)).expect("in front");
    assert_eq!(predicted, (u, v));
    assert!(
        (u - 1279.5).abs() < 0.6 && (v - 379.5).abs() < 2.0,
        "({u}, {v})"
    );
    assert_eq!(
        (x0, y0),
        ((u - 160.0).round() as i32, (v - 160.0).round() as i32)
    );
    // Near the corner the crop stays inside the frame.
    let corner = [
        100.0,
        100.0 * 29f64.to_radians().tan(),
        100.0 * 16f64.to_radians().tan(),
    ];
    let t = track(corner, 0.3);
    match planner.plan(t.t_ns, Some(&t), &pose, &cam) {
        Scan::Crop { x0, y0, .. } => assert_eq!((x0, y0), (1600, 760)),
        other => panic!("expected a crop, got {other:?}"),
    }
}

#[test]
fn missing_stale_uncertain_and_outside_tracks_scan_the_whole_frame() {
    let (cam, pose) = camera();
    let mut planner = RoiPlanner::new(cfg(), (320, 320));
    planner.record(&Scan::Full(FullReason::NoTrack), &[]);
    let good = track([100.0, 0.0, 0.0], 0.3);
    let t = good.t_ns;
    assert!(matches!(
        planner.plan(t, Some(&good), &pose, &cam),
        Scan::Crop { .. }
    ));
    let full = |scan| match scan {
        Scan::Full(r) => r,
        other => panic!("expected a full scan, got {other:?}"),
    };
    assert_eq!(
        full(planner.plan(t, None, &pose, &cam)),
        FullReason::NoTrack
    );
    assert_eq!(
        full(planner.plan(t + 600_000_000, Some(&good), &pose, &cam)),
        FullReason::Stale
    );
    // 3 σ of 1 m at 100 m is 1.72° = 55 px, + the 24 px margin = 79 px: the disc fits a 320
    // crop; 3 σ of 3 m (165 + 24 px) does not.
    assert!(matches!(
        planner.plan(t, Some(&track([100.0, 0.0, 0.0], 1.0)), &pose, &cam),
        Scan::Crop { .. }
    ));
    assert_eq!(
        full(planner.plan(t, Some(&track([100.0, 0.0, 0.0], 3.0)), &pose, &cam)),
        FullReason::Uncertain
    );
    assert_eq!(
        full(planner.plan(t, Some(&track([-100.0, 0.0, 0.0], 0.3)), &pose, &cam)),
        FullReason::Outside
    );
    assert_eq!(
        full(planner.plan(t, Some(&track([100.0, 100.0, 0.0], 0.3)), &pose, &cam)),
        FullReason::Outside
    );
    // A frame no larger than the crop is always scanned whole.
    let small = CameraGeometry::fov(
        FovModel {
            width_px: 320.0,
            height_px: 320.0,
            fov_x_rad: 0.5,
            fov_y_rad: 0.5,
        },
        (320, 320),
    );
    assert_eq!(
        full(planner.plan(t, Some(&good), &pose, &small)),
        FullReason::SmallFrame
    );
}

fn far_box() -> Obb {
    Obb {
        cx: 100.0,
        cy: 100.0,
        w: 12.0,
        h: 4.0,
        angle: 0.0,
        score: 0.9,
        class: 0,
    }
}

/// The kinds of scan planned over `frames` frames, each recorded with what `found` returns.
fn scans(
    planner: &mut RoiPlanner,
    frames: usize,
    found: impl Fn(&Scan) -> Vec<Obb>,
) -> Vec<&'static str> {
    let (cam, pose) = camera();
    let good = track([100.0, 0.0, 0.0], 0.3);
    (0..frames)
        .map(|_| {
            let scan = planner.plan(good.t_ns, Some(&good), &pose, &cam);
            planner.record(&scan, &found(&scan));
            match scan {
                Scan::Crop { .. } => "crop",
                Scan::Verify { refuted: false, .. } => "verify",
                Scan::Verify { refuted: true, .. } => "refuted",
                Scan::Full(r) => r.key(),
            }
        })
        .collect()
}

fn pattern(parts: &[(&'static str, usize)]) -> Vec<&'static str> {
    parts
        .iter()
        .flat_map(|&(kind, n)| std::iter::repeat_n(kind, n))
        .collect()
}

#[test]
fn a_track_a_full_scan_finds_the_target_away_from_is_checked_until_it_fits_again() {
    // The crops never find anything; for the first ten frames the full scans find the target
    // at (100, 100), far from the track's crop around the image centre (a wrong track), then
    // nothing (the target gone).
    let mut planner = RoiPlanner::new(cfg(), (320, 320));
    let frame = std::cell::Cell::new(0);
    let kinds = scans(&mut planner, 22, |scan| {
        frame.set(frame.get() + 1);
        match scan {
            Scan::Crop { .. } => Vec::new(),
            _ if frame.get() <= 10 => vec![far_box()],
            _ => Vec::new(),
        }
    });
    let expected = pattern(&[
        ("periodic", 1),
        ("crop", 3),
        ("verify", 1),
        // Refuted while the full scans find the target elsewhere, and for three empty ones.
        ("refuted", 8),
        ("crop", 3),
        ("verify", 1),
        ("crop", 3),
        ("verify", 1),
        ("crop", 1),
    ]);
    assert_eq!(kinds, expected);
    assert_eq!((planner.refutations, planner.crops), (1, 10));
    assert_eq!(planner.full.get("verify"), Some(&3));
    assert_eq!(planner.full.get("refuted"), Some(&8));
    // A refuted track that a full scan finds the target in the crop of is used again.
    let mut planner = RoiPlanner::new(cfg(), (320, 320));
    let frame = std::cell::Cell::new(0);
    let centre = Obb {
        cx: 960.0,
        cy: 540.0,
        ..far_box()
    };
    let kinds = scans(&mut planner, 9, |scan| {
        frame.set(frame.get() + 1);
        match scan {
            Scan::Crop { .. } => Vec::new(),
            _ if frame.get() == 7 => vec![centre],
            _ => vec![far_box()],
        }
    });
    assert_eq!(
        kinds,
        pattern(&[
            ("periodic", 1),
            ("crop", 3),
            ("verify", 1),
            ("refuted", 2),
            ("crop", 2)
        ])
    );
}

#[test]
fn a_track_is_kept_when_the_check_finds_nothing_or_finds_the_target_in_its_crop() {
    // Nothing found anywhere (the target too small or hidden just now): the track stands and
    // crops go on, with a check after every three empty ones.
    let mut planner = RoiPlanner::new(cfg(), (320, 320));
    let kinds = scans(&mut planner, 13, |_| Vec::new());
    let expected = pattern(&[
        ("periodic", 1),
        ("crop", 3),
        ("verify", 1),
        ("crop", 3),
        ("verify", 1),
        ("crop", 3),
        ("verify", 1),
    ]);
    assert_eq!(kinds, expected);
    assert_eq!(planner.refutations, 0);
    // The check finds the target inside the track's crop (the image centre): confirmed.
    let centre = Obb {
        cx: 960.0,
        cy: 540.0,
        ..far_box()
    };
    let mut planner = RoiPlanner::new(cfg(), (320, 320));
    let kinds = scans(&mut planner, 9, |scan| match scan {
        Scan::Verify { .. } => vec![centre],
        _ => Vec::new(),
    });
    assert_eq!(
        kinds,
        pattern(&[
            ("periodic", 1),
            ("crop", 3),
            ("verify", 1),
            ("crop", 3),
            ("verify", 1)
        ])
    );
    assert_eq!(planner.refutations, 0);
    // Crops that find the target keep it: nine crops between periodic scans.
    let mut planner = RoiPlanner::new(cfg(), (320, 320));
    let kinds = scans(&mut planner, 20, |_| vec![centre]);
    assert_eq!(
        kinds,
        pattern(&[("periodic", 1), ("crop", 9), ("periodic", 1), ("crop", 9)])
    );
    assert_eq!((planner.crops, planner.refutations), (18, 0));
}

#[test]
fn a_file_feed_knows_a_row_only_after_the_loop_delay() {
    let rows = (0..5)
        .map(|k| EstimateRow {
            t_ns: k * 100_000_000,
            ..track([k as f64, 0.0, 0.0], 0.1)
        })
        .rev()
        .collect();
    let feed = TrackFeed::from_rows(rows, 0.15);
    assert_eq!(feed.at(100_000_000), None);
    assert_eq!(feed.at(150_000_000).map(|r| r.t_ns), Some(0));
    assert_eq!(feed.at(349_999_999).map(|r| r.t_ns), Some(100_000_000));
    assert_eq!(feed.at(10_000_000_000).map(|r| r.t_ns), Some(400_000_000));
    let mut live = TrackFeed::default();
    assert_eq!(live.at(0), None);
    live.push(track([1.0, 0.0, 0.0], 0.1));
    let mut older = track([2.0, 0.0, 0.0], 0.1);
    older.t_ns -= 1;
    live.push(older);
    assert_eq!(live.at(0).map(|r| r.p[0]), Some(1.0));
}

#[test]
fn out_of_range_settings_are_named() {
    assert_eq!(cfg().invalid(), None);
    let bad = RoiConfig {
        miss_limit: 0,
        ..cfg()
    };
    assert_eq!(bad.invalid().map(|b| b.0), Some("roi.miss_limit"));
    let bad = RoiConfig {
        max_track_age_s: f64::NAN,
        ..cfg()
    };
    assert_eq!(bad.invalid().map(|b| b.0), Some("roi.max_track_age_s"));
}
