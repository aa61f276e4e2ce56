//! Independent geometry check of the edge node's tilt (issue 11, item 6): the labeler's weak
//! tilt labels (`label::boxes::weak_tilt`, `label::weak::WeakLabeler`) and the detector-side
//! roll of an oriented box (`measure::Measurer`), against a second implementation written in
//! this file from first principles. It shares no code with `protocol::tilt` or with
//! `protocol::geometry`'s transforms, bearings and lens models (nor with the edge node's own
//! `camera::Distortion`): attitudes are built from the world directions of the camera axes and
//! from the shared reference's elementary rotations (`protocol/tests/reference`), targets are projected to pixels through this file's
//! FOV-linear map and through OpenCV's documented pinhole + Brown–Conrady forward model
//! (`projectPoints`' formula, written out here: `calib3d` is not among the workspace's OpenCV
//! modules), and the image roll/pitch are taken in the plane ⟂ line of sight against the
//! camera's up (−z) projected onto it and `right = l × up` (DESIGN.md's definition;
//! `protocol/tests/independent_geometry.rs` checks that construction against projected
//! airframe pixels). The oriented box of an imaged rotor disc is the rectangle of the ellipse
//! OpenCV's `fitEllipse` fits to its rim pixels.
//!
//! Found: the labels are exact everywhere (to 1e-9 rad, through the distorted pinhole to 1e-7
//! rad). The detector's roll was the raw pixel angle of the box (`measure.rs` passed the box
//! angle through), equal to the line-of-sight roll on the optical axis (square pixels) and on
//! the FOV-linear horizon row only, several degrees off elsewhere; it is now measured in the
//! line-of-sight plane (`los_box`) and equals the line-of-sight roll everywhere in the image
//! within 0.5° (the last two tests).

use edge_node::camera::CameraGeometry;
use edge_node::config::{CameraModelConfig, MeasurementConfig, RangeConfig, TiltSettings};
use edge_node::label::boxes::weak_tilt;
use edge_node::label::config::BoxSettings;
use edge_node::label::imu::AttitudeLog;
use edge_node::label::track::TrackedFrame;
use edge_node::label::weak::WeakLabeler;
use edge_node::measure::Measurer;
use edge_node::obb::{canonical, Obb};
use nalgebra::{Matrix2, Matrix3, Rotation3, UnitQuaternion, Vector2};
use opencv::core::{Point2f, Vector};
use std::f64::consts::PI;

#[path = "../../protocol/tests/reference/mod.rs"]
mod reference;
use reference::{az_el, los_basis, los_tilt, ray, rot_x, rot_y, rot_z, wrap_half, V3};

type V2 = Vector2<f64>;

// ---------------------------------------------------------------------------------------------
// The independent implementation.
// ---------------------------------------------------------------------------------------------

fn deg(x: f64) -> f64 {
    x.to_radians()
}

/// `world_from_uav` of a UAV (body FRD) with heading `yaw`, nose-up `pitch` and right-wing-down
/// `roll` (deg): `Rz(yaw)·Ry(pitch)·Rx(roll)`.
fn world_from_uav(roll: f64, pitch: f64, yaw: f64) -> Matrix3<f64> {
    rot_z(deg(yaw)) * rot_y(deg(pitch)) * rot_x(deg(roll))
}

/// `reference::world_from_cam` in degrees.
fn world_from_cam(yaw: f64, pitch_up: f64, roll: f64) -> Matrix3<f64> {
    reference::world_from_cam(deg(yaw), deg(pitch_up), deg(roll))
}

fn quat(m: &Matrix3<f64>) -> UnitQuaternion<f64> {
    UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(*m))
}

/// A camera-frame thrust of line-of-sight roll `roll` and pitch `pitch` along `l`.
fn thrust_with_los_tilt(l: &V3, roll: f64, pitch: f64) -> V3 {
    let (right, up) = los_basis(l);
    (right * roll.sin() + up * roll.cos()) * pitch.cos() - l * pitch.sin()
}

fn axis_diff_deg(a: f64, b: f64) -> f64 {
    wrap_half(a - b).to_degrees()
}

/// The lenses: the FOV-linear map and OpenCV's pinhole with Brown–Conrady distortion.
#[derive(Clone, Debug)]
enum Lens {
    Fov {
        width: u32,
        height: u32,
        fov_x_deg: f64,
        fov_y_deg: f64,
    },
    Opencv {
        fx: f64,
        fy: f64,
        cx: f64,
        cy: f64,
        width: u32,
        height: u32,
        k: [f64; 5],
    },
}

impl Lens {
    fn fov() -> Self {
        Lens::Fov {
            width: 1280,
            height: 720,
            fov_x_deg: 60.0,
            fov_y_deg: 33.75,
        }
    }
    /// A calibrated-looking lens: focal lengths 700 and `fy` px, principal point off the
    /// image centre, moderate barrel distortion with a little decentring.
    fn opencv(fy: f64) -> Self {
        Lens::Opencv {
            fx: 700.0,
            fy,
            cx: 641.5,
            cy: 358.0,
            width: 1280,
            height: 720,
            k: [-0.12, 0.03, 0.0005, -0.0003, 0.0],
        }
    }
    fn config(&self) -> CameraModelConfig {
        match self.clone() {
            Lens::Fov {
                width,
                height,
                fov_x_deg,
                fov_y_deg,
            } => CameraModelConfig::Fov {
                fov_x_deg,
                fov_y_deg,
                width,
                height,
            },
            Lens::Opencv {
                fx,
                fy,
                cx,
                cy,
                width,
                height,
                k,
            } => CameraModelConfig::Pinhole {
                fx,
                fy,
                cx,
                cy,
                width,
                height,
                distortion: k.to_vec(),
            },
        }
    }
    /// Pixel of a camera-frame (FRD) point.
    fn project(&self, p: &V3) -> V2 {
        match *self {
            Lens::Fov {
                width,
                height,
                fov_x_deg,
                fov_y_deg,
            } => {
                let (az, el) = az_el(p);
                let (w, h) = (f64::from(width), f64::from(height));
                V2::new(
                    w / 2.0 + az / deg(fov_x_deg) * w,
                    h / 2.0 + el / deg(fov_y_deg) * h,
                )
            }
            Lens::Opencv {
                fx, fy, cx, cy, k, ..
            } => {
                // OpenCV's camera frame is x right, y down, z forward: (y, z, x) of FRD.
                assert!(p.x > 0.0);
                let (x, y) = (p.y / p.x, p.z / p.x);
                let [k1, k2, p1, p2, k3] = k;
                let r2 = x * x + y * y;
                let radial = 1.0 + k1 * r2 + k2 * r2 * r2 + k3 * r2 * r2 * r2;
                let xd = x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x);
                let yd = y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y;
                V2::new(fx * xd + cx, fy * yd + cy)
            }
        }
    }
}

/// Rim points of a rotor disc of radius `radius` centred at `centre` ⟂ `n` (camera frame).
fn rim(centre: &V3, n: &V3, radius: f64) -> Vec<V3> {
    let a = n.cross(&V3::x()).normalize();
    let b = n.cross(&a);
    (0..360)
        .map(|k| {
            let t = 2.0 * PI * f64::from(k) / 360.0;
            centre + (a * t.cos() + b * t.sin()) * radius
        })
        .collect()
}

/// Long-axis angle (from +u towards +v) of a pixel point set from its second moments.
fn moment_axis(pts: &[V2]) -> f64 {
    let mean = pts.iter().sum::<V2>() / pts.len() as f64;
    let c = pts
        .iter()
        .map(|p| (p - mean) * (p - mean).transpose())
        .sum::<Matrix2<f64>>();
    0.5 * (2.0 * c[(0, 1)]).atan2(c[(0, 0)] - c[(1, 1)])
}

/// The oriented box of an imaged disc: the rectangle of the ellipse OpenCV's `fitEllipse`
/// fits to its rim pixels (sides = the ellipse's axes), canonicalised as the detectors'
/// boxes are. (`minAreaRect` of the same ellipse is the same rectangle in the limit; on a
/// sampled rim it snaps to a hull edge, up to (minor/major)·half the sampling step off.)
fn ellipse_box(pts: &[V2], score: f32) -> Obb {
    let v: Vector<Point2f> = pts
        .iter()
        .map(|p| Point2f::new(p.x as f32, p.y as f32))
        .collect();
    let r = opencv::imgproc::fit_ellipse(&v).unwrap();
    let (cx, cy, w, h, angle) = canonical(
        r.center.x,
        r.center.y,
        r.size.width,
        r.size.height,
        r.angle.to_radians(),
    );
    Obb {
        cx,
        cy,
        w,
        h,
        angle,
        score,
        class: 0,
    }
}

// ---------------------------------------------------------------------------------------------
// Tests.
// ---------------------------------------------------------------------------------------------

/// `weak_tilt` is the independent image tilt of the UAV's up axis for level, rolled (10–30°)
/// and steep (40–70°) cameras, banked and pitched UAVs, on and off axis.
#[test]
fn weak_tilt_matches_an_independent_computation() {
    let cameras = [
        (0.0, 0.0, 0.0),
        (30.0, 15.0, 20.0),
        (-75.0, 45.0, -25.0),
        (150.0, 70.0, 10.0),
        (200.0, 55.0, 30.0),
    ];
    let uavs = [
        (0.0, 0.0, 0.0),
        (20.0, 0.0, 0.0),
        (0.0, 15.0, 40.0),
        (-25.0, 10.0, -120.0),
        (12.0, -18.0, 75.0),
    ];
    let bearings = [
        (0.0, 0.0),
        (20.0, 11.0),
        (30.0, 17.0),
        (-45.0, 28.0),
        (15.0, -22.0),
    ];
    let mut n = 0;
    for &(cy, cp, cr) in &cameras {
        let wfc = world_from_cam(cy, cp, cr);
        for &(ur, up, uy) in &uavs {
            let wfu = world_from_uav(ur, up, uy);
            // The body's up axis (−z of FRD) in the world, then in the camera.
            let n_cam = wfc.transpose() * (wfu * V3::new(0.0, 0.0, -1.0));
            for &(az, el) in &bearings {
                let l = ray(deg(az), deg(el));
                let (roll, pitch) = los_tilt(&n_cam, &l);
                let t = weak_tilt(&quat(&wfc), &quat(&wfu), &l);
                assert!(
                    (t.roll - roll).abs() < 1e-9 && (t.pitch - pitch).abs() < 1e-9,
                    "camera {cy}/{cp}/{cr}, uav {ur}/{up}/{uy}, at {az}/{el}: {t:?} vs {roll}, {pitch}"
                );
                n += 1;
            }
        }
    }
    assert_eq!(n, 125);
    // Hand case: a level camera looking north at a UAV ahead banked 20° right (about its
    // north-pointing nose): its up axis leans east, the image right: roll +20°.
    let t = weak_tilt(
        &quat(&world_from_cam(0.0, 0.0, 0.0)),
        &quat(&world_from_uav(20.0, 0.0, 0.0)),
        &V3::x(),
    );
    assert!((t.roll.to_degrees() - 20.0).abs() < 1e-9 && t.pitch.abs() < 1e-9);
}

/// The whole labeler from pixels: a gimbal log and a UAV log, the target's pixel from this
/// file's projection (FOV-linear, and OpenCV's distorted pinhole), and the labels' bearing,
/// absolute tilt and first-frame-relative tilt equal the independent values at the true line
/// of sight.
#[test]
fn weak_labeler_matches_an_independent_computation_from_pixels() {
    // Per frame: camera attitude (yaw, pitch up, roll), UAV attitude (roll, pitch, yaw),
    // target bearing in the camera (az, el) (deg).
    let frames = [
        ((10.0, 5.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0)),
        ((10.0, 45.0, 20.0), (15.0, -5.0, 30.0), (20.0, 11.0)),
        ((-40.0, 60.0, -25.0), (-20.0, 10.0, 100.0), (-25.0, -14.0)),
        ((80.0, 30.0, 15.0), (8.0, 22.0, -60.0), (28.0, -15.0)),
        ((170.0, 70.0, 30.0), (-12.0, -15.0, 10.0), (-15.0, 13.0)),
    ];
    let dir = std::env::temp_dir().join(format!("tiltfuse-indep-geom-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let log_path = dir.join("imu.csv");
    let mut text =
        String::from("t_ns,gimbal_qw,gimbal_qx,gimbal_qy,gimbal_qz,uav_qw,uav_qx,uav_qy,uav_qz\n");
    for (k, (c, u, _)) in frames.iter().enumerate() {
        let qc = quat(&world_from_cam(c.0, c.1, c.2));
        let qu = quat(&world_from_uav(u.0, u.1, u.2));
        text += &format!(
            "{},{},{},{},{},{},{},{},{}\n",
            k as i64 * 100_000_000,
            qc.w,
            qc.i,
            qc.j,
            qc.k,
            qu.w,
            qu.i,
            qu.j,
            qu.k
        );
    }
    std::fs::write(&log_path, text).unwrap();
    let log = AttitudeLog::read_generic(&log_path).unwrap();
    let boxes = BoxSettings::default();
    for (lens, tol) in [(Lens::fov(), 1e-9), (Lens::opencv(702.0), 1e-7)] {
        let geometry = CameraGeometry::from_config(&lens.config()).unwrap();
        let labeler = WeakLabeler {
            log: &log,
            geometry: &geometry,
            fov_model: None,
            gimbal_from_cam: UnitQuaternion::identity(),
            boxes: &boxes,
            t0_ns: 0,
            fps: 10.0,
            size: (1280, 720),
        };
        let tracked: Vec<TrackedFrame> = frames
            .iter()
            .map(|(_, _, (az, el))| {
                let q = lens.project(&(ray(deg(*az), deg(*el)) * 60.0));
                TrackedFrame::Detected {
                    u: q.x,
                    v: q.y,
                    area: 40.0,
                }
            })
            .collect();
        let labels = labeler.label(&tracked, 0).unwrap();
        let mut first: Option<(f64, f64)> = None;
        for ((c, u, (az, el)), label) in frames.iter().zip(&labels) {
            let label = label.as_ref().unwrap();
            let what = format!("{lens:?}, camera {c:?}, uav {u:?}, at {az}/{el}");
            assert!(
                (label.az - deg(*az)).abs() < tol && (label.el - deg(*el)).abs() < tol,
                "{what}: bearing {} {}",
                label.az.to_degrees(),
                label.el.to_degrees()
            );
            let wfc = world_from_cam(c.0, c.1, c.2);
            let n_cam = wfc.transpose() * (world_from_uav(u.0, u.1, u.2) * V3::new(0.0, 0.0, -1.0));
            let (roll, pitch) = los_tilt(&n_cam, &ray(deg(*az), deg(*el)));
            assert!(
                (label.absolute.roll - roll).abs() < tol * 10.0
                    && (label.absolute.pitch - pitch).abs() < tol * 10.0,
                "{what}: {:?} vs {roll}, {pitch}",
                label.absolute
            );
            let (r0, p0) = *first.get_or_insert((roll, pitch));
            assert!(
                wrap_half(label.roll_rel - (roll - r0)).abs() < tol * 20.0,
                "{what}"
            );
            assert!(
                (label.pitch_rel - (pitch - p0)).abs() < tol * 20.0,
                "{what}"
            );
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// One imaged rotor disc (radius 0.4 m, 25 m away, line-of-sight roll `roll` and pitch
/// `pitch`) through `lens`, boxed by [`ellipse_box`] and measured by the edge node: returns the
/// edge's roll, the raw pixel angle of the disc's long axis (second moments of its projected
/// rim, this file's own measurement) and the edge's bearing error (rad).
fn edge_measurement(lens: &Lens, az: f64, el: f64, roll: f64, pitch: f64) -> (f64, f64, f64) {
    let l = ray(deg(az), deg(el));
    let n = thrust_with_los_tilt(&l, deg(roll), deg(pitch));
    let (r, q) = los_tilt(&n, &(l * 25.0));
    assert!((r - deg(roll)).abs() < 1e-12 && (q - deg(pitch)).abs() < 1e-12);
    let pts: Vec<V2> = rim(&(l * 25.0), &n, 0.4)
        .iter()
        .map(|p| lens.project(p))
        .collect();
    let measurer = Measurer::new(
        CameraGeometry::from_config(&lens.config()).unwrap(),
        &TiltSettings::default(),
        &RangeConfig::None,
        &MeasurementConfig::default(),
    );
    let d = measurer
        .detection(&ellipse_box(&pts, 0.9), protocol::ObjectClass::Uav)
        .unwrap();
    let bearing_err = (d.az.value - deg(az))
        .abs()
        .max((d.el.value - deg(el)).abs());
    (d.roll.unwrap().value, moment_axis(&pts), bearing_err)
}

/// Where the image is a similarity of the line-of-sight plane (the optical axis of both
/// lenses, the FOV-linear horizon row) the edge node's box roll is the line-of-sight roll.
#[test]
fn edge_box_roll_is_the_los_roll_on_axis_and_on_the_fov_horizon_row() {
    for roll in [-35.0, -10.0, 0.0, 20.0, 50.0] {
        for pitch in [-25.0, 15.0, 30.0] {
            for (lens, az) in [
                (Lens::fov(), 0.0),
                (Lens::opencv(700.0), 0.0),
                (Lens::fov(), 22.0),
            ] {
                let (edge, _, bearing_err) = edge_measurement(&lens, az, 0.0, roll, pitch);
                assert!(
                    axis_diff_deg(edge, deg(roll)).abs() < 0.02,
                    "{lens:?} at az {az}, roll {roll}, pitch {pitch}: edge {:.3}°",
                    edge.to_degrees()
                );
                assert!(bearing_err < 2e-4, "{lens:?}: bearing off by {bearing_err}");
            }
        }
    }
}

/// Off axis the raw pixel angle of the imaged disc is several degrees from the line-of-sight
/// roll (this file's own measurement, second moments of the projected rim): through the
/// distorted pinhole +2.97° at az 20°/el 11° and +6.88° at 30°/17° for a disc of roll 0 and
/// pitch 10° (the edge-on limit is `atan(tan el · sin az)` = 3.80° and 8.69°), −5.27° at
/// −25°/14° for roll 20°, pitch −15°; with fx ≠ fy (700/702 px) even on the axis, −0.11° at roll
/// −35°; through the FOV-linear map −0.90° at az 15°/el 15° for roll 30° and +1.07° at
/// −20°/−14° for roll −40°. The edge node measures in the line-of-sight plane (DESIGN.md;
/// `los_box`), so its roll is the line-of-sight roll there to 0.05° (before that change it was
/// the raw pixel angle: these are the errors it had).
#[test]
fn edge_box_roll_off_axis_is_the_los_roll_not_the_raw_pixel_angle() {
    let cases = [
        (Lens::opencv(700.0), 20.0, 11.0, 0.0, 10.0),
        (Lens::opencv(700.0), 30.0, 17.0, 0.0, 10.0),
        (Lens::opencv(700.0), -25.0, 14.0, 20.0, -15.0),
        (Lens::opencv(702.0), 0.0, 0.0, -35.0, -25.0),
        (Lens::fov(), 15.0, 15.0, 30.0, 10.0),
        (Lens::fov(), -20.0, -14.0, -40.0, 20.0),
    ];
    let expected_raw = [2.971, 6.882, -5.269, -0.110, -0.905, 1.072];
    let mut table = Vec::new();
    for ((lens, az, el, roll, pitch), want_raw) in cases.into_iter().zip(expected_raw) {
        let (edge, pixel, bearing_err) = edge_measurement(&lens, az, el, roll, pitch);
        let raw = axis_diff_deg(pixel, deg(roll));
        assert!(
            (raw - want_raw).abs() < 0.02,
            "{lens:?} at {az}/{el}: raw pixel angle off by {raw:.3}° vs {want_raw}°"
        );
        let off = axis_diff_deg(edge, deg(roll));
        assert!(
            off.abs() < 0.05,
            "{lens:?} at {az}/{el}, roll {roll}, pitch {pitch}: edge roll off by {off:.3}°"
        );
        assert!(bearing_err < 2e-4, "{lens:?}: bearing off by {bearing_err}");
        table.push(((az, el, roll, pitch), raw, off));
    }
    println!("(az, el, roll, pitch), raw pixel − LOS, edge − LOS (deg): {table:.3?}");
}

/// Issue 12's acceptance: across the whole image of the wide (85° × 54°) distorted pinhole,
/// corners included, and of the FOV-linear lens, for rolls from −80° to 80° and pitches up to
/// 40°, the edge's roll equals the line-of-sight roll within 0.5° (the raw pixel angle is off
/// by up to ~9° at the pinhole's corners).
#[test]
fn edge_box_roll_is_the_los_roll_at_the_image_corners() {
    let mut worst_edge: f64 = 0.0;
    let mut worst_raw: f64 = 0.0;
    let mut n = 0;
    for lens in [Lens::opencv(700.0), Lens::opencv(702.0), Lens::fov()] {
        let (w, h) = (1280.0, 720.0);
        for az in [-40.0, -25.0, 0.0, 25.0, 40.0] {
            for el in [-24.0, -12.0, 0.0, 12.0, 24.0] {
                let px = lens.project(&ray(deg(az), deg(el)));
                if !(30.0..w - 30.0).contains(&px.x) || !(30.0..h - 30.0).contains(&px.y) {
                    continue;
                }
                for roll in [-80.0, -45.0, -10.0, 0.0, 30.0, 60.0, 80.0] {
                    for pitch in [-40.0, -10.0, 5.0, 25.0] {
                        let (edge, pixel, bearing_err) =
                            edge_measurement(&lens, az, el, roll, pitch);
                        let off = axis_diff_deg(edge, deg(roll));
                        worst_edge = worst_edge.max(off.abs());
                        worst_raw = worst_raw.max(axis_diff_deg(pixel, deg(roll)).abs());
                        assert!(
                            off.abs() < 0.5,
                            "{lens:?} at {az}/{el} (pixel {px:?}), roll {roll}, pitch {pitch}: \
                             edge roll off by {off:.3}°"
                        );
                        // The fitted ellipse's centre is not the image of the disc's centre
                        // (perspective and distortion of a 30 px disc): 0.03° at the corners.
                        assert!(bearing_err < 5e-4, "{lens:?}: bearing off by {bearing_err}");
                        n += 1;
                    }
                }
            }
        }
    }
    println!(
        "{n} cases: edge − LOS at most {worst_edge:.3}°, raw pixel − LOS up to {worst_raw:.2}°"
    );
    assert!(n > 500, "the grid reaches the corners: {n} cases");
    assert!(
        worst_raw > 5.0,
        "the cases are ones where the lens matters: {worst_raw}"
    );
}
