//! Camera geometry (paper section 2.2): world↔camera transforms, bearing/range of a point, and
//! the two supported camera models (the paper's linear field-of-view map and a pinhole).
//!
//! Frames follow DESIGN.md: world NED, camera FRD (x optical axis, y image right, z image down).

use crate::angle::fast_atan2;
use nalgebra::{Rotation3, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

/// Pose of a camera in the world: position of its centre and the rotation `world_from_cam`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CameraPose {
    /// Camera centre in world coordinates (m, NED).
    pub position: Vector3<f64>,
    /// Rotation mapping camera-frame coordinates to world coordinates.
    pub world_from_cam: UnitQuaternion<f64>,
}

impl CameraPose {
    /// Makes a pose from position and rotation.
    pub fn new(position: Vector3<f64>, world_from_cam: UnitQuaternion<f64>) -> Self {
        Self {
            position,
            world_from_cam,
        }
    }

    /// Paper eq. (pc): `p_cam = world_from_camᵀ (p_world − c_world)`.
    pub fn cam_from_world(&self, p_world: &Vector3<f64>) -> Vector3<f64> {
        self.world_from_cam
            .inverse_transform_vector(&(p_world - self.position))
    }

    /// Rotates a world-frame direction into the camera frame.
    pub fn dir_cam_from_world(&self, d_world: &Vector3<f64>) -> Vector3<f64> {
        self.world_from_cam.inverse_transform_vector(d_world)
    }

    /// Maps a camera-frame point to the world.
    pub fn world_from_cam_point(&self, p_cam: &Vector3<f64>) -> Vector3<f64> {
        self.position + self.world_from_cam.transform_vector(p_cam)
    }

    /// This pose with a small attitude error applied in the camera frame:
    /// `world_from_cam_true = world_from_cam · R_err(roll, pitch, yaw)`.
    /// The fusion center estimates `(roll, pitch, yaw)` as the per-camera attitude-error states.
    pub fn with_attitude_error(&self, err: &Vector3<f64>) -> CameraPose {
        CameraPose {
            position: self.position,
            world_from_cam: self.world_from_cam * attitude_error_rotation(err),
        }
    }
}

/// Rotation of a camera attitude error given as roll (about the optical axis x), pitch (about y)
/// and yaw (about z) in radians, composed `Rz(yaw)·Ry(pitch)·Rx(roll)`.
pub fn attitude_error_rotation(err: &Vector3<f64>) -> UnitQuaternion<f64> {
    UnitQuaternion::from_euler_angles(err.x, err.y, err.z)
}

/// Builds `world_from_cam` from the camera's optical-axis yaw (from north, towards east),
/// pitch (positive up) and roll about the optical axis, all in radians. A camera with all zeros
/// looks north with its image right pointing east and its image bottom pointing down.
pub fn world_from_cam_from_ypr(yaw: f64, pitch_up: f64, roll: f64) -> UnitQuaternion<f64> {
    // NED body convention: Rz(yaw)·Ry(pitch)·Rx(roll), where positive pitch about +y (east)
    // raises the nose for FRD axes.
    UnitQuaternion::from_rotation_matrix(&Rotation3::from_euler_angles(roll, pitch_up, yaw))
}

/// Bearing and range of a point seen from a camera (paper eq. az_el_range).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BearingRange {
    /// Azimuth `atan2(y_c, x_c)`, positive to the image right (rad).
    pub az: f64,
    /// Elevation `atan2(z_c, hypot(x_c, y_c))`, positive below the optical axis (rad).
    pub el: f64,
    /// Distance `|p_cam|` (m).
    pub range: f64,
}

/// Paper eq. (az_el_range) for a camera-frame point.
pub fn bearing_range(p_cam: &Vector3<f64>) -> BearingRange {
    BearingRange {
        az: fast_atan2(p_cam.y, p_cam.x),
        el: fast_atan2(p_cam.z, (p_cam.x * p_cam.x + p_cam.y * p_cam.y).sqrt()),
        range: p_cam.norm(),
    }
}

/// Paper eq. (los): unit line of sight in the camera frame for a bearing.
pub fn los_from_bearing(az: f64, el: f64) -> Vector3<f64> {
    let (sa, ca) = az.sin_cos();
    let (se, ce) = el.sin_cos();
    Vector3::new(ce * ca, ce * sa, se)
}

/// A camera model converts between image pixels and bearings (az, el).
pub trait CameraModel {
    /// Pixel `(u, v)` of a bearing; `None` when the bearing cannot be imaged (behind the camera).
    fn pixel_from_bearing(&self, az: f64, el: f64) -> Option<(f64, f64)>;
    /// Bearing `(az, el)` of a pixel.
    fn bearing_from_pixel(&self, u: f64, v: f64) -> (f64, f64);
    /// Image size in pixels `(width, height)`.
    fn image_size(&self) -> (f64, f64);
    /// Whether a pixel lies inside the image.
    fn in_image(&self, u: f64, v: f64) -> bool {
        let (w, h) = self.image_size();
        (0.0..w).contains(&u) && (0.0..h).contains(&v)
    }
}

/// The paper's linear field-of-view map (eq. uv_fov): `u = W/2 + az/Θx·W`, `v = H/2 + el/Θy·H`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FovModel {
    /// Image width W (px).
    pub width_px: f64,
    /// Image height H (px).
    pub height_px: f64,
    /// Horizontal field of view Θx (rad).
    pub fov_x_rad: f64,
    /// Vertical field of view Θy (rad).
    pub fov_y_rad: f64,
}

impl FovModel {
    /// Angle subtended by one pixel horizontally and vertically (rad/px).
    pub fn rad_per_px(&self) -> (f64, f64) {
        (
            self.fov_x_rad / self.width_px,
            self.fov_y_rad / self.height_px,
        )
    }
}

impl CameraModel for FovModel {
    fn pixel_from_bearing(&self, az: f64, el: f64) -> Option<(f64, f64)> {
        if az.abs() >= std::f64::consts::FRAC_PI_2 {
            return None;
        }
        Some((
            self.width_px / 2.0 + az / self.fov_x_rad * self.width_px,
            self.height_px / 2.0 + el / self.fov_y_rad * self.height_px,
        ))
    }
    fn bearing_from_pixel(&self, u: f64, v: f64) -> (f64, f64) {
        (
            (u - self.width_px / 2.0) / self.width_px * self.fov_x_rad,
            (v - self.height_px / 2.0) / self.height_px * self.fov_y_rad,
        )
    }
    fn image_size(&self) -> (f64, f64) {
        (self.width_px, self.height_px)
    }
}

/// An undistorted pinhole camera: `u = cx + fx·y_c/x_c`, `v = cy + fy·z_c/x_c` (FRD axes).
/// Lens distortion is removed by the edge node before this model is applied.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PinholeModel {
    /// Focal length along u (px).
    pub fx: f64,
    /// Focal length along v (px).
    pub fy: f64,
    /// Principal point u (px).
    pub cx: f64,
    /// Principal point v (px).
    pub cy: f64,
    /// Image width (px).
    pub width_px: f64,
    /// Image height (px).
    pub height_px: f64,
}

impl CameraModel for PinholeModel {
    fn pixel_from_bearing(&self, az: f64, el: f64) -> Option<(f64, f64)> {
        let l = los_from_bearing(az, el);
        if l.x <= 1e-9 {
            return None;
        }
        Some((self.cx + self.fx * l.y / l.x, self.cy + self.fy * l.z / l.x))
    }
    fn bearing_from_pixel(&self, u: f64, v: f64) -> (f64, f64) {
        let ray = Vector3::new(1.0, (u - self.cx) / self.fx, (v - self.cy) / self.fy);
        let b = bearing_range(&ray);
        (b.az, b.el)
    }
    fn image_size(&self) -> (f64, f64) {
        (self.width_px, self.height_px)
    }
}

/// Brown–Conrady distortion `[k1, k2, p1, p2, k3]` of a pinhole camera (OpenCV's convention).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Distortion {
    /// Focal lengths and principal point (px).
    pub fx: f64,
    /// Focal length along v (px).
    pub fy: f64,
    /// Principal point u (px).
    pub cx: f64,
    /// Principal point v (px).
    pub cy: f64,
    /// `[k1, k2, p1, p2, k3]`.
    pub k: [f64; 5],
}

impl Distortion {
    /// Distorted pixel of an ideal normalised point `(x, y)` (forward model).
    pub fn distort_normalised(&self, x: f64, y: f64) -> (f64, f64) {
        let [k1, k2, p1, p2, k3] = self.k;
        let r2 = x * x + y * y;
        let radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3));
        let xd = x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x);
        let yd = y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y;
        (self.cx + self.fx * xd, self.cy + self.fy * yd)
    }

    /// The ideal (undistorted) pixel of a distorted one, by the fixed-point iteration OpenCV's
    /// `undistortPoints` uses (converges for the moderate distortion of real lenses).
    pub fn undistort_pixel(&self, u: f64, v: f64) -> (f64, f64) {
        let [k1, k2, p1, p2, k3] = self.k;
        let (xd, yd) = ((u - self.cx) / self.fx, (v - self.cy) / self.fy);
        let (mut x, mut y) = (xd, yd);
        for _ in 0..20 {
            let r2 = x * x + y * y;
            let radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3));
            let dx = 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x);
            let dy = p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y;
            let (nx, ny) = ((xd - dx) / radial, (yd - dy) / radial);
            let converged = (nx - x).abs() < 1e-12 && (ny - y).abs() < 1e-12;
            (x, y) = (nx, ny);
            if converged {
                break;
            }
        }
        (self.cx + self.fx * x, self.cy + self.fy * y)
    }
}

/// A camera's lens: pixels to camera-frame directions and back, distortion included. The edge
/// node turns detections into bearings with it and `sim-net render` images the drone through it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Lens {
    /// The paper's linear field-of-view map.
    Fov(FovModel),
    /// A pinhole with optional Brown–Conrady distortion.
    Pinhole {
        /// The ideal pinhole.
        model: PinholeModel,
        /// Its distortion; `None` for an ideal lens.
        distortion: Option<Distortion>,
    },
}

impl Lens {
    /// A pinhole lens with distortion `k` (`[k1, k2, p1, p2, k3]`; all zeros: none).
    pub fn pinhole(model: PinholeModel, k: [f64; 5]) -> Self {
        let distortion = k.iter().any(|x| *x != 0.0).then_some(Distortion {
            fx: model.fx,
            fy: model.fy,
            cx: model.cx,
            cy: model.cy,
            k,
        });
        Lens::Pinhole { model, distortion }
    }

    /// Bearing `(az, el)` of a (distorted) image pixel: the lens inverse.
    pub fn bearing(&self, u: f64, v: f64) -> (f64, f64) {
        match self {
            Lens::Fov(m) => m.bearing_from_pixel(u, v),
            Lens::Pinhole { model, distortion } => {
                let (u, v) = match distortion {
                    Some(d) => d.undistort_pixel(u, v),
                    None => (u, v),
                };
                model.bearing_from_pixel(u, v)
            }
        }
    }

    /// Unit line of sight (camera FRD) of a (distorted) image pixel.
    pub fn ray(&self, u: f64, v: f64) -> Vector3<f64> {
        let (az, el) = self.bearing(u, v);
        los_from_bearing(az, el)
    }

    /// The (distorted) pixel a camera-frame direction images to: the lens forward model;
    /// `None` behind the camera or for a non-finite direction.
    pub fn pixel(&self, dir_cam: &Vector3<f64>) -> Option<(f64, f64)> {
        if !(dir_cam.iter().all(|x| x.is_finite()) && dir_cam.x > 0.0) {
            return None;
        }
        let b = bearing_range(dir_cam);
        match self {
            Lens::Fov(m) => m.pixel_from_bearing(b.az, b.el),
            Lens::Pinhole { model, distortion } => {
                let (u, v) = model.pixel_from_bearing(b.az, b.el)?;
                Some(match distortion {
                    Some(d) => d.distort_normalised((u - d.cx) / d.fx, (v - d.cy) / d.fy),
                    None => (u, v),
                })
            }
        }
    }

    /// Pixels per radian at the image centre, the mean of the two axes.
    pub fn px_per_rad(&self) -> f64 {
        match self {
            Lens::Fov(m) => {
                let (rx, ry) = m.rad_per_px();
                2.0 / (rx + ry)
            }
            Lens::Pinhole { model, .. } => 0.5 * (model.fx + model.fy),
        }
    }

    /// Radians per pixel along u and v at the image centre.
    pub fn rad_per_px(&self) -> (f64, f64) {
        match self {
            Lens::Fov(m) => m.rad_per_px(),
            Lens::Pinhole { model, .. } => (1.0 / model.fx, 1.0 / model.fy),
        }
    }

    /// Whether a pixel lies inside the image.
    pub fn in_image(&self, u: f64, v: f64) -> bool {
        match self {
            Lens::Fov(m) => m.in_image(u, v),
            Lens::Pinhole { model, .. } => model.in_image(u, v),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::FRAC_PI_2;

    fn close(a: f64, b: f64, tol: f64) -> bool {
        (a - b).abs() <= tol
    }

    #[test]
    fn level_camera_looking_north_sees_east_point_to_the_right() {
        let pose = CameraPose::new(Vector3::zeros(), world_from_cam_from_ypr(0.0, 0.0, 0.0));
        // 100 m north, 10 m east, 5 m up (z = -5 in NED).
        let p_cam = pose.cam_from_world(&Vector3::new(100.0, 10.0, -5.0));
        assert!(close(p_cam.x, 100.0, 1e-12) && close(p_cam.y, 10.0, 1e-12));
        let b = bearing_range(&p_cam);
        assert!(close(b.az, (10.0f64).atan2(100.0), 1e-12));
        assert!(b.el < 0.0, "above the axis is negative elevation");
        assert!(close(
            b.range,
            (100.0f64 * 100.0 + 100.0 + 25.0).sqrt(),
            1e-12
        ));
    }

    #[test]
    fn yaw_east_camera_maps_east_to_optical_axis() {
        let pose = CameraPose::new(
            Vector3::new(1.0, 2.0, 3.0),
            world_from_cam_from_ypr(FRAC_PI_2, 0.0, 0.0),
        );
        let p_cam = pose.cam_from_world(&Vector3::new(1.0, 52.0, 3.0));
        assert!(
            close(p_cam.x, 50.0, 1e-9) && close(p_cam.y, 0.0, 1e-9) && close(p_cam.z, 0.0, 1e-9)
        );
        // Round trip.
        let back = pose.world_from_cam_point(&p_cam);
        assert!((back - Vector3::new(1.0, 52.0, 3.0)).norm() < 1e-9);
    }

    #[test]
    fn pitched_up_camera_centres_a_point_above() {
        let pose = CameraPose::new(Vector3::zeros(), world_from_cam_from_ypr(0.0, 0.5, 0.0));
        let p = Vector3::new(0.5f64.cos(), 0.0, -(0.5f64.sin())) * 80.0;
        let b = bearing_range(&pose.cam_from_world(&p));
        assert!(close(b.az, 0.0, 1e-9) && close(b.el, 0.0, 1e-9), "{b:?}");
    }

    #[test]
    fn los_matches_bearing_of_point() {
        let p = Vector3::new(30.0, -7.0, 4.0);
        let b = bearing_range(&p);
        assert!((los_from_bearing(b.az, b.el) * b.range - p).norm() < 1e-9);
    }

    #[test]
    fn fov_model_hand_case_and_inverse() {
        let m = FovModel {
            width_px: 1920.0,
            height_px: 1080.0,
            fov_x_rad: 1.0,
            fov_y_rad: 0.5625,
        };
        let (u, v) = m.pixel_from_bearing(0.25, -0.1).unwrap();
        assert!(close(u, 960.0 + 480.0, 1e-9) && close(v, 540.0 - 0.1 / 0.5625 * 1080.0, 1e-9));
        let (az, el) = m.bearing_from_pixel(u, v);
        assert!(close(az, 0.25, 1e-12) && close(el, -0.1, 1e-12));
    }

    #[test]
    fn pinhole_round_trip() {
        let m = PinholeModel {
            fx: 1000.0,
            fy: 1000.0,
            cx: 960.0,
            cy: 540.0,
            width_px: 1920.0,
            height_px: 1080.0,
        };
        let (u, v) = m.pixel_from_bearing(0.2, 0.1).unwrap();
        let (az, el) = m.bearing_from_pixel(u, v);
        assert!(close(az, 0.2, 1e-12) && close(el, 0.1, 1e-12));
        // A point 1 m right at 1000 m depth is fx/1000 px right of the centre.
        let b = bearing_range(&Vector3::new(1000.0, 1.0, 0.0));
        let (u, _) = m.pixel_from_bearing(b.az, b.el).unwrap();
        assert!(close(u, 961.0, 1e-9));
    }
}
