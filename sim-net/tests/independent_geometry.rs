//! Independent geometry check of the simulator and the renderer (issue 11, item 6).
//!
//! The simulator's roll/pitch observations (`simulate`), the renderer's per-frame truth
//! (`render::plan_camera`) and the drawn drone (`render::draw_drone`) are compared, frame by
//! frame, with a second implementation written in this file from first principles. It shares
//! no code with `protocol::tilt` or `protocol::geometry`: camera attitudes come from the
//! observation's quaternion through this file's own quaternion-to-matrix formula (and, for
//! fixed cameras, from the world directions of the camera axes), the camera's attitude error
//! is applied with the shared reference's elementary rotations (`protocol/tests/reference`), the thrust is
//! `normalize(a + k_d·v − g·down)` from the truth file's acceleration and velocity, and the
//! image roll/pitch are taken in the plane ⟂ line of sight against the camera's up (−z)
//! projected onto that plane and `right = l × up` (DESIGN.md's definition, built
//! geometrically; `protocol/tests/independent_geometry.rs` checks that construction against
//! projected airframe pixels).
//!
//! Measurement noise is set to 1e-9 of every unit, detections to always-on with no false
//! ones, so each observation must equal the independent value to 1e-8 rad.

use nalgebra::Matrix3;
use sim_net::render::{draw_drone, plan_camera, Canvas, DroneShape};
use sim_net::scenario::Scenario;
use sim_net::simulate::simulate;

#[path = "../../protocol/tests/reference/mod.rs"]
mod reference;
use reference::{az_el, los_tilt, rot_x, rot_y, rot_z, world_from_cam, wrap_half, V3};

const G: f64 = 9.80665;
const DRAG: f64 = 0.25;

/// Camera ids with their configured roll about the optical axis (deg), tilt bias (roll,
/// pitch; deg) and attitude error (roll, pitch, yaw; deg); see [`SCENARIO`].
const CAMERAS: [(&str, f64, [f64; 2], [f64; 3]); 4] = [
    ("rolled", 20.0, [0.0, 0.0], [0.0, 0.0, 0.0]),
    ("steep", -15.0, [1.5, -2.0], [0.0, 0.0, 0.0]),
    ("gimbal", 25.0, [0.0, 0.0], [1.5, -2.0, 3.0]),
    ("unsigned", 10.0, [0.0, 0.0], [-0.7, 0.4, -1.1]),
];

/// Four cameras around the default flight volume (25–55 m up): a fixed camera rolled 20°, a
/// fixed camera pitched up 60° with a wide lens and a tilt bias, a rolled tracking gimbal with
/// an attitude error close under the target (elevations 40–70°), and a camera that reports
/// only |pitch|.
const SCENARIO: &str = r#"
name = "independent-geometry"
duration_s = 20.0
seed = 11
truth_rate_hz = 200.0

[noise]
pixel_sigma = 1e-9
range_sigma_percent = 1e-9
roll_sigma_deg = 1e-9
pitch_sigma_deg = 1e-9

[tilt_truth]
drag_per_s = 0.25

[detection]
true_probability = 1.0
mean_loss_frames = 30.0
false_probability = 0.0
mean_false_frames = 30.0

[[camera]]
id = "rolled"
position = [-150.0, 10.0, -2.0]
yaw_deg = 0.0
pitch_deg = 14.0
roll_deg = 20.0
fov_x_deg = 70.0
fov_y_deg = 39.375
frame_rate_hz = 10.0

[[camera]]
id = "steep"
position = [-25.0, -5.0, -1.0]
yaw_deg = 15.0
pitch_deg = 60.0
roll_deg = -15.0
fov_x_deg = 110.0
fov_y_deg = 80.0
frame_rate_hz = 10.0
tilt_bias_deg = [1.5, -2.0]

[[camera]]
id = "gimbal"
position = [-20.0, 15.0, -1.0]
pointing = "track"
gimbal_lag_s = 0.4
roll_deg = 25.0
fov_x_deg = 60.0
fov_y_deg = 33.75
frame_rate_hz = 10.0
attitude_error_deg = [1.5, -2.0, 3.0]

[[camera]]
id = "unsigned"
position = [40.0, -130.0, -3.0]
yaw_deg = 105.0
pitch_deg = 12.0
roll_deg = 10.0
fov_x_deg = 80.0
fov_y_deg = 45.0
frame_rate_hz = 10.0
phase_s = 0.05
pitch_sign_known = false
attitude_error_deg = [-0.7, 0.4, -1.1]
"#;

// ---------------------------------------------------------------------------------------------
// The independent implementation.
// ---------------------------------------------------------------------------------------------

/// Rotation matrix of a unit quaternion `[w, x, y, z]` (the Hamilton convention, active).
fn matrix_of_wxyz(q: [f64; 4]) -> Matrix3<f64> {
    let [w, x, y, z] = q;
    #[rustfmt::skip]
    let m = Matrix3::new(
        1.0 - 2.0 * (y * y + z * z), 2.0 * (x * y - w * z),       2.0 * (x * z + w * y),
        2.0 * (x * y + w * z),       1.0 - 2.0 * (x * x + z * z), 2.0 * (y * z - w * x),
        2.0 * (x * z - w * y),       2.0 * (y * z + w * x),       1.0 - 2.0 * (x * x + y * y),
    );
    m
}

/// A camera attitude error (roll about the optical axis, pitch about image right, yaw about
/// image down; rad), applied in the camera frame: `world_from_cam_true = world_from_cam ·
/// Rz(yaw)·Ry(pitch)·Rx(roll)` (geometry.rs documents this composition).
fn attitude_error(err_deg: [f64; 3]) -> Matrix3<f64> {
    let [r, p, y] = err_deg.map(f64::to_radians);
    rot_z(y) * rot_y(p) * rot_x(r)
}

fn thrust(a: [f64; 3], v: [f64; 3]) -> V3 {
    (V3::from(a) + V3::from(v) * DRAG - V3::new(0.0, 0.0, G)).normalize()
}

/// π-periodic difference in [−π/2, π/2).
fn axis_diff(a: f64, b: f64) -> f64 {
    wrap_half(a - b)
}

fn scenario() -> Scenario {
    let sc = Scenario::parse(SCENARIO).unwrap();
    for (c, (id, roll, bias, err)) in sc.cameras.iter().zip(CAMERAS) {
        assert_eq!(c.id, id);
        assert_eq!(
            (c.roll_deg, c.tilt_bias_deg, c.attitude_error_deg),
            (roll, bias, err)
        );
    }
    assert_eq!(sc.tilt_truth.drag_per_s, DRAG);
    sc
}

// ---------------------------------------------------------------------------------------------
// Tests.
// ---------------------------------------------------------------------------------------------

/// Every true detection's azimuth, elevation, range, roll (mod π, with the camera's roll bias)
/// and pitch (or |pitch|, with the pitch bias) equals the independent computation from the
/// truth file and the observation's nominal pose with the camera's attitude error; the
/// nominal poses of fixed cameras and the roll of the tracking gimbal are the configured ones.
#[test]
fn simulated_observations_match_an_independent_computation() {
    let sc = scenario();
    let sim = simulate(&sc, |_| {});
    let truth = sim.truth.samples();
    let mut checked = [0usize; 4];
    let mut elevations = Vec::new();
    let (mut max_roll_err, mut max_pitch_err) = (0f64, 0f64);
    for rec in &sim.records {
        let obs = &rec.observation;
        let ci = CAMERAS
            .iter()
            .position(|c| c.0 == obs.camera.as_str())
            .unwrap();
        let cfg = &sc.cameras[ci];
        let (_, cam_roll, bias, err) = CAMERAS[ci];
        let nominal = matrix_of_wxyz(obs.world_from_cam);
        let centre = V3::from(obs.cam_position);
        assert_eq!(obs.cam_position, cfg.position);
        // The nominal attitude: configured for fixed cameras; for the gimbal, aimed somewhere
        // with the configured roll about its optical axis.
        let f = nominal.column(0).into_owned();
        let expected = if ci == 2 {
            world_from_cam(f.y.atan2(f.x), (-f.z).asin(), cam_roll.to_radians())
        } else {
            world_from_cam(
                cfg.yaw_deg.to_radians(),
                cfg.pitch_deg.to_radians(),
                cam_roll.to_radians(),
            )
        };
        assert!(
            (nominal - expected).abs().max() < 1e-9,
            "{}: nominal pose {nominal} vs {expected}",
            cfg.id
        );
        let world_from_cam_true = nominal * attitude_error(err);
        let t_ns = obs.t_capture.ns();
        let k = truth
            .binary_search_by_key(&t_ns, |s| s.t_ns)
            .unwrap_or_else(|_| panic!("no truth sample at a frame time {t_ns}"));
        let s = &truth[k];
        let p_cam = world_from_cam_true.transpose() * (V3::from(s.p) - centre);
        let n_cam = world_from_cam_true.transpose() * thrust(s.a, s.v);
        let (az, el) = az_el(&p_cam);
        let (roll, pitch) = los_tilt(&n_cam, &p_cam);
        let (roll, pitch) = (roll + bias[0].to_radians(), pitch + bias[1].to_radians());
        assert!(obs.detections.len() <= 1, "no false detections configured");
        let Some(d) = obs.detections.first() else {
            // Only a target outside the image goes undetected (detection probability 1).
            let (hx, hy) = (
                cfg.fov_x_deg.to_radians() / 2.0,
                cfg.fov_y_deg.to_radians() / 2.0,
            );
            assert!(
                p_cam.x <= 1.0 || az.abs() >= hx * 0.999 || el.abs() >= hy * 0.999,
                "{}: target in view but not detected at {t_ns}",
                cfg.id
            );
            continue;
        };
        let tol = 1e-8;
        assert!(
            (d.az.value - az).abs() < tol,
            "{}: az {} vs {az}",
            cfg.id,
            d.az.value
        );
        assert!(
            (d.el.value - el).abs() < tol,
            "{}: el {} vs {el}",
            cfg.id,
            d.el.value
        );
        let range = d.range.unwrap().value;
        assert!((range - p_cam.norm()).abs() < 1e-6 * range);
        let r = d.roll.unwrap().value;
        max_roll_err = max_roll_err.max(axis_diff(r, roll).abs());
        assert!(
            axis_diff(r, roll).abs() < tol,
            "{}: roll {} vs {} (deg)",
            cfg.id,
            r.to_degrees(),
            roll.to_degrees()
        );
        let q = if cfg.pitch_sign_known {
            assert!(d.pitch_abs.is_none());
            let q = d.pitch.unwrap().value;
            max_pitch_err = max_pitch_err.max((q - pitch).abs());
            assert!((q - pitch).abs() < tol, "{}: pitch {q} vs {pitch}", cfg.id);
            q
        } else {
            assert!(d.pitch.is_none());
            let q = d.pitch_abs.unwrap().value;
            max_pitch_err = max_pitch_err.max((q - pitch.abs()).abs());
            assert!(
                (q - pitch.abs()).abs() < tol,
                "{}: |pitch| {q} vs {pitch}",
                cfg.id
            );
            q
        };
        assert!(q.is_finite());
        checked[ci] += 1;
        // Elevation of the line of sight above the world horizon.
        let los_world = (V3::from(s.p) - centre).normalize();
        elevations.push((ci, (-los_world.z).asin().to_degrees()));
    }
    println!(
        "checked detections per camera {checked:?}; max roll error {max_roll_err:.2e} rad, pitch {max_pitch_err:.2e} rad"
    );
    for (ci, n) in checked.iter().enumerate() {
        assert!(
            *n >= 50,
            "camera {}: only {n} detections checked",
            CAMERAS[ci].0
        );
    }
    // The gimbal close under the target sees it at high elevations.
    let high = elevations
        .iter()
        .filter(|(ci, e)| *ci == 2 && (40.0..=75.0).contains(e))
        .count();
    assert!(
        high >= 100,
        "only {high} gimbal detections at 40–75° elevation"
    );
}

/// The renderer's per-frame truth (`plan_camera`) is the independent computation too: the
/// target in the true camera frame, its FOV-linear pixel, roll and pitch; and the drone it
/// draws is oriented at that roll (clockwise positive on screen, read back from the drawn
/// pixels' second moments).
#[test]
fn render_plan_and_drawn_drone_match_an_independent_computation() {
    let sc = scenario();
    let (width, height) = (640u32, 360u32);
    let mut drawn = 0;
    for (ci, cfg) in sc.cameras.iter().enumerate() {
        let plan = plan_camera(&sc, ci, width, height, 1.0, &[]);
        let truth = plan.truth.samples();
        let (_, _, _, err) = CAMERAS[ci];
        let mut checked = 0;
        for (i, fr) in plan.frames.iter().enumerate() {
            let nominal = matrix_of_wxyz([
                fr.nominal.world_from_cam.w,
                fr.nominal.world_from_cam.i,
                fr.nominal.world_from_cam.j,
                fr.nominal.world_from_cam.k,
            ]);
            let true_wfc = nominal * attitude_error(err);
            let Ok(k) = truth.binary_search_by_key(&fr.t_ns, |s| s.t_ns) else {
                panic!("no truth sample at a frame time");
            };
            let s = &truth[k];
            let p_cam = true_wfc.transpose() * (V3::from(s.p) - fr.nominal.position);
            assert!(
                (fr.p_cam - p_cam).norm() < 1e-9 * p_cam.norm(),
                "{}",
                cfg.id
            );
            let (az, el) = az_el(&p_cam);
            let (roll, pitch) = los_tilt(&(true_wfc.transpose() * thrust(s.a, s.v)), &p_cam);
            assert!((fr.roll - roll).abs() < 1e-9, "{}: roll", cfg.id);
            assert!((fr.pitch - pitch).abs() < 1e-9, "{}: pitch", cfg.id);
            if let Some((u, v)) = fr.pixel {
                let (w, h) = (f64::from(width), f64::from(height));
                let u_fov = w / 2.0 + az / cfg.fov_x_deg.to_radians() * w;
                let v_fov = h / 2.0 + el / cfg.fov_y_deg.to_radians() * h;
                assert!((u - u_fov).abs() < 1e-6 && (v - v_fov).abs() < 1e-6);
            }
            checked += usize::from(fr.visible);
            // Draw every 25th frame's drone large at the image centre and read its axis back.
            if i % 25 == 0 {
                let mut canvas = Canvas::new(width as usize, height as usize, [0.0; 3]);
                let shape = DroneShape::flat(320.0, 180.0, 120.0, fr.box_angle(), fr.pitch.abs());
                draw_drone(&mut canvas, &shape, 255.0);
                let angle = drawn_axis(&canvas);
                assert!(
                    axis_diff(angle, roll).abs() < 0.2f64.to_radians(),
                    "{} frame {i}: drawn at {:.2}°, roll {:.2}°",
                    cfg.id,
                    angle.to_degrees(),
                    roll.to_degrees()
                );
                drawn += 1;
            }
        }
        assert!(checked >= 50, "{}: {checked} visible frames", cfg.id);
    }
    assert!(drawn >= 30);
}

/// Long-axis angle of a drawn image from its intensity-weighted second moments, from +u
/// towards +v (clockwise on screen).
fn drawn_axis(canvas: &Canvas) -> f64 {
    let (mut m0, mut mu, mut mv) = (0.0, 0.0, 0.0);
    let (mut muu, mut mvv, mut muv) = (0.0, 0.0, 0.0);
    for y in 0..canvas.height() {
        for x in 0..canvas.width() {
            let w = f64::from(canvas.pixel(x, y)[0]);
            if w > 0.0 {
                let (u, v) = (x as f64, y as f64);
                m0 += w;
                mu += w * u;
                mv += w * v;
                muu += w * u * u;
                mvv += w * v * v;
                muv += w * u * v;
            }
        }
    }
    let (cu, cv) = (mu / m0, mv / m0);
    let (a, b, d) = (muu / m0 - cu * cu, muv / m0 - cu * cv, mvv / m0 - cv * cv);
    0.5 * (2.0 * b).atan2(a - d)
}
