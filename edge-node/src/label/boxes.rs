//! Weak tilt labels and adaptive oriented boxes (paper section 3, steps 3–4): the UAV's up
//! normal carried into the camera frame gives the image-domain roll/pitch at the tracked
//! pixel's line of sight (DESIGN.md's image tilt); the box is `W = k_w·√A`,
//! `H = k_h·√A·(1 + |sin η̃_pitch|)`, turned by the relative roll in the line-of-sight plane
//! and taken through the lens into pixels (`los_box::pixel_box`: the box a detector trained on
//! it reports is the one the edge reads back to the same roll), written as a YOLO-OBB label.

use crate::camera::CameraGeometry;
use crate::los_box::{pixel_box, PlaneBox};
use crate::obb::{corners, Obb};
use nalgebra::{UnitQuaternion, Vector3};
use protocol::angle::wrap_half_pi;
use protocol::tilt::{image_tilt, ImageTilt};

/// Image tilt of the UAV at one frame: `n_cam = cam_from_world · world_from_uav · n_uav0`
/// with `n_uav0` the body's up (`[0, 0, −1]` in FRD), at the line of sight `los_cam` of the
/// tracked pixel (camera FRD).
pub fn weak_tilt(
    world_from_cam: &UnitQuaternion<f64>,
    world_from_uav: &UnitQuaternion<f64>,
    los_cam: &Vector3<f64>,
) -> ImageTilt {
    let n_world = world_from_uav * Vector3::new(0.0, 0.0, -1.0);
    let n_cam = world_from_cam.inverse() * n_world;
    image_tilt(&n_cam, los_cam)
}

/// A label's tilt relative to the first valid frame's (paper eq. of the relative labels):
/// roll π-periodic, pitch plain difference.
pub fn relative(tilt: &ImageTilt, first: &ImageTilt) -> (f64, f64) {
    (
        wrap_half_pi(tilt.roll - first.roll),
        tilt.pitch - first.pitch,
    )
}

/// The adaptive oriented box of a tracked blob of area `area` at `(u, v)`: in the
/// line-of-sight plane of `(u, v)` its angle is the (relative) image roll — in this project's
/// convention (angle from +u towards +v, clockwise on screen, as the roll; the paper writes the
/// rotation as `−η̃_roll` in its y-up drawing convention, the same rotation) — and it is taken
/// through `camera`'s lens into pixels. Where the plane box does not image (a box reaching
/// behind the camera) the box is the pixel-angle one.
#[allow(clippy::too_many_arguments)]
pub fn adaptive_obb(
    camera: &CameraGeometry,
    u: f64,
    v: f64,
    area: f64,
    roll: f64,
    pitch: f64,
    k_w: f64,
    k_h: f64,
) -> Obb {
    let side = area.max(0.0).sqrt();
    let (w, h) = (k_w * side, k_h * side * (1.0 + pitch.sin().abs()));
    let plane = PlaneBox {
        w,
        h,
        angle: wrap_half_pi(roll),
    };
    if let Some(b) = pixel_box(camera, u, v, &plane) {
        return b;
    }
    let (cx, cy, w, h, angle) = crate::obb::canonical(
        u as f32,
        v as f32,
        w as f32,
        h as f32,
        wrap_half_pi(roll) as f32,
    );
    Obb {
        cx,
        cy,
        w,
        h,
        angle,
        score: 1.0,
        class: 0,
    }
}

/// One YOLO-OBB label line: `0 x1 y1 x2 y2 x3 y3 x4 y4`, corners normalised by the image
/// size and clamped to `[0, 1]`.
pub fn yolo_obb_line(b: &Obb, width: u32, height: u32) -> String {
    let (w, h) = (width.max(1) as f32, height.max(1) as f32);
    let mut s = format!("{}", b.class);
    for (x, y) in corners(b) {
        s.push_str(&format!(
            " {:.6} {:.6}",
            (x / w).clamp(0.0, 1.0),
            (y / h).clamp(0.0, 1.0)
        ));
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::CameraModelConfig;
    use crate::los_box::plane_box;
    use crate::obb_tilt::{tilt_from_obb, TiltConfig};
    use protocol::geometry::world_from_cam_from_ypr;

    fn camera() -> CameraGeometry {
        CameraGeometry::from_config(&CameraModelConfig::Fov {
            fov_x_deg: 40.0,
            fov_y_deg: 22.5,
            width: 640,
            height: 360,
        })
        .unwrap()
    }

    #[test]
    fn a_uav_rolled_right_seen_from_behind_reads_a_positive_image_roll() {
        // Camera looking north at a UAV straight ahead; the UAV banks 20° right (its up
        // normal leans east = image right).
        let cam = world_from_cam_from_ypr(0.0, 0.0, 0.0);
        let uav = UnitQuaternion::from_euler_angles(20f64.to_radians(), 0.0, 0.0);
        let t = weak_tilt(&cam, &uav, &Vector3::x());
        assert!((t.roll.to_degrees() - 20.0).abs() < 1e-9, "{t:?}");
        assert!(t.pitch.abs() < 1e-9);
        // Pitching the nose up tilts the normal away from the camera: pitch magnitude 15°.
        let pitched = UnitQuaternion::from_euler_angles(0.0, 15f64.to_radians(), 0.0);
        let t = weak_tilt(&cam, &pitched, &Vector3::x());
        assert!((t.pitch.abs().to_degrees() - 15.0).abs() < 1e-9, "{t:?}");
    }

    #[test]
    fn labels_round_trip_through_the_edge_nodes_box_conventions() {
        let cfg = TiltConfig::default();
        for roll_deg in [-70.0f64, -20.0, 0.0, 12.0, 45.0, 80.0] {
            for pitch_deg in [0.0f64, 10.0, 30.0, 50.0] {
                let (roll, pitch) = (roll_deg.to_radians(), pitch_deg.to_radians());
                let cam = camera();
                // Off axis (az 12.5°, el −8.4°): the pixel box is turned by the lens, the
                // edge's line-of-sight reading undoes it.
                let b = adaptive_obb(&cam, 520.0, 45.0, 64.0, roll, pitch, cfg.k_w, cfg.k_h);
                // The label read back as the edge node would (its own w, h, angle, measured
                // in the line-of-sight plane).
                let p = plane_box(&cam, &b).unwrap();
                let back = tilt_from_obb(p.w, p.h, p.angle, 1.0, &cfg);
                let r = back.roll.unwrap().value;
                assert!(
                    wrap_half_pi(r - roll).abs() < 1e-4,
                    "{roll_deg}/{pitch_deg}: {r}"
                );
                let q = back.pitch_abs.unwrap().value;
                assert!((q - pitch).abs() < 1e-3, "{roll_deg}/{pitch_deg}: {q}");
            }
        }
        let line = yolo_obb_line(
            &adaptive_obb(&camera(), 320.0, 180.0, 64.0, 0.0, 0.0, 3.0, 1.0),
            640,
            360,
        );
        // 24 × 8 px box at the centre: x from 308 to 332, y from 176 to 184.
        let v: Vec<f64> = line
            .split(' ')
            .skip(1)
            .map(|x| x.parse().unwrap())
            .collect();
        assert_eq!(line.split(' ').next(), Some("0"));
        let xs: Vec<f64> = v.iter().step_by(2).map(|x| x * 640.0).collect();
        let ys: Vec<f64> = v.iter().skip(1).step_by(2).map(|y| y * 360.0).collect();
        let (xmin, xmax) = (
            xs.iter().cloned().fold(f64::MAX, f64::min),
            xs.iter().cloned().fold(f64::MIN, f64::max),
        );
        let (ymin, ymax) = (
            ys.iter().cloned().fold(f64::MAX, f64::min),
            ys.iter().cloned().fold(f64::MIN, f64::max),
        );
        assert!(
            (xmin - 308.0).abs() < 1e-3 && (xmax - 332.0).abs() < 1e-3,
            "{line}"
        );
        assert!(
            (ymin - 176.0).abs() < 1e-3 && (ymax - 184.0).abs() < 1e-3,
            "{line}"
        );
    }

    #[test]
    fn relative_labels_subtract_the_first_frame() {
        let first = ImageTilt {
            roll: 1.5,
            pitch: -0.2,
        };
        let now = ImageTilt {
            roll: -1.5,
            pitch: 0.1,
        };
        let (r, p) = relative(&now, &first);
        assert!((r - (std::f64::consts::PI - 3.0)).abs() < 1e-12, "{r}");
        assert!((p - 0.3).abs() < 1e-12);
    }
}
