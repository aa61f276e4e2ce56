//! From a tracked trajectory and the attitude log to per-frame labels (paper section 3,
//! steps 3–4): capture time of each frame, attitudes interpolated to it, the weak image tilt at
//! the tracked pixel's line of sight, its value relative to the first valid frame, and the
//! adaptive oriented box with its YOLO-OBB line. No I/O: the pipeline feeds it.

use super::boxes::{adaptive_obb, relative, weak_tilt, yolo_obb_line};
use super::config::{BoxSettings, BoxTilt};
use super::imu::{from_roll_pitch_yaw_deg, AttitudeLog, ImuError};
use super::track::TrackedFrame;
use crate::camera::CameraGeometry;
use crate::obb::Obb;
use nalgebra::UnitQuaternion;
use protocol::geometry::{los_from_bearing, CameraModel, FovModel};
use protocol::tilt::ImageTilt;

/// Capture time of frame `k` of a video whose frame 0 is at `t0_ns` (ns).
pub fn frame_time_ns(t0_ns: i64, fps: f64, k: u64) -> i64 {
    t0_ns.saturating_add((k as f64 * 1e9 / fps).round() as i64)
}

/// The label of one tracked frame.
#[derive(Debug, Clone, PartialEq)]
pub struct FrameLabel {
    /// Frame index in the video.
    pub frame: u64,
    /// Capture time (ns).
    pub t_ns: i64,
    /// Detected or interpolated.
    pub interpolated: bool,
    /// Tracked centre u (px).
    pub u: f64,
    /// Tracked centre v (px).
    pub v: f64,
    /// Tracked blob area (px²).
    pub area: f64,
    /// Line of sight of the centre: azimuth (rad).
    pub az: f64,
    /// Line of sight of the centre: elevation (rad).
    pub el: f64,
    /// Absolute weak image tilt.
    pub absolute: ImageTilt,
    /// Roll relative to the first valid frame (rad, π-periodic).
    pub roll_rel: f64,
    /// Pitch relative to the first valid frame (rad).
    pub pitch_rel: f64,
    /// The adaptive oriented box.
    pub obb: Obb,
    /// Its YOLO-OBB label line.
    pub yolo_line: String,
}

/// Fixed inputs of the labeling of one recording.
pub struct WeakLabeler<'a> {
    /// The attitude log.
    pub log: &'a AttitudeLog,
    /// The camera's pixel geometry.
    pub geometry: &'a CameraGeometry,
    /// Whether a logged field of view replaces the model's (linear FOV models only).
    pub fov_model: Option<FovModel>,
    /// `gimbal_from_cam`.
    pub gimbal_from_cam: UnitQuaternion<f64>,
    /// Box constants.
    pub boxes: &'a BoxSettings,
    /// Frame 0's capture time (ns).
    pub t0_ns: i64,
    /// Frame rate (Hz).
    pub fps: f64,
    /// Image size (px).
    pub size: (u32, u32),
}

/// `gimbal_from_cam` from the config's roll, pitch, yaw (deg).
pub fn gimbal_from_cam(rpy_deg: [f64; 3]) -> UnitQuaternion<f64> {
    from_roll_pitch_yaw_deg(rpy_deg[0], rpy_deg[1], rpy_deg[2])
}

impl WeakLabeler<'_> {
    /// Bearing of a pixel at a frame, with the logged FOV when there is one.
    fn bearing(&self, u: f64, v: f64, fov_deg: Option<(f64, f64)>) -> (f64, f64) {
        match (self.fov_model, fov_deg) {
            (Some(m), Some((fx, fy))) => FovModel {
                fov_x_rad: fx.to_radians(),
                fov_y_rad: fy.to_radians(),
                ..m
            }
            .bearing_from_pixel(u, v),
            _ => self.geometry.bearing(u, v),
        }
    }

    /// The camera geometry with a logged field of view, where it replaces the model's.
    fn zoomed(&self, fov_deg: Option<(f64, f64)>) -> Option<CameraGeometry> {
        let (m, (fx, fy)) = (self.fov_model?, fov_deg?);
        Some(CameraGeometry::fov(
            FovModel {
                fov_x_rad: fx.to_radians(),
                fov_y_rad: fy.to_radians(),
                ..m
            },
            self.size,
        ))
    }

    /// Labels the tracked frames (frame `first_frame + i` is `tracked[i]`); missing frames get
    /// `None`. Relative labels count from the first frame with a position.
    pub fn label(
        &self,
        tracked: &[TrackedFrame],
        first_frame: u64,
    ) -> Result<Vec<Option<FrameLabel>>, ImuError> {
        let mut first: Option<ImageTilt> = None;
        let mut out = Vec::with_capacity(tracked.len());
        for (i, tf) in tracked.iter().enumerate() {
            let Some((u, v, area)) = tf.position() else {
                out.push(None);
                continue;
            };
            let frame = first_frame + i as u64;
            let t_ns = frame_time_ns(self.t0_ns, self.fps, frame);
            let att = self.log.at(t_ns)?;
            let world_from_cam = att.world_from_gimbal * self.gimbal_from_cam;
            let (az, el) = self.bearing(u, v, att.fov_deg);
            let absolute = weak_tilt(
                &world_from_cam,
                &att.world_from_uav,
                &los_from_bearing(az, el),
            );
            let reference = *first.get_or_insert(absolute);
            let (roll_rel, pitch_rel) = relative(&absolute, &reference);
            let (roll_box, pitch_box) = match self.boxes.tilt {
                BoxTilt::Relative => (roll_rel, pitch_rel),
                BoxTilt::Absolute => (absolute.roll, absolute.pitch),
            };
            let zoomed = self.zoomed(att.fov_deg);
            let obb = adaptive_obb(
                zoomed.as_ref().unwrap_or(self.geometry),
                u,
                v,
                area,
                roll_box,
                pitch_box,
                self.boxes.k_w,
                self.boxes.k_h,
            );
            out.push(Some(FrameLabel {
                frame,
                t_ns,
                interpolated: matches!(tf, TrackedFrame::Interpolated { .. }),
                u,
                v,
                area,
                az,
                el,
                absolute,
                roll_rel,
                pitch_rel,
                yolo_line: yolo_obb_line(&obb, self.size.0, self.size.1),
                obb,
            }));
        }
        Ok(out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::CameraModelConfig;
    use nalgebra::Vector3;
    use protocol::geometry::world_from_cam_from_ypr;
    use protocol::tilt::image_tilt;

    fn log_file(name: &str, rows: &[String]) -> std::path::PathBuf {
        let dir = std::env::temp_dir().join(format!("tiltfuse-weak-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join(name);
        let mut text = String::from(
            "t_ns,gimbal_qw,gimbal_qx,gimbal_qy,gimbal_qz,uav_qw,uav_qx,uav_qy,uav_qz\n",
        );
        for r in rows {
            text += r;
            text.push('\n');
        }
        std::fs::write(&p, text).unwrap();
        p
    }

    #[test]
    fn frame_times_follow_the_rate_from_frame_zero() {
        assert_eq!(frame_time_ns(1_000, 30.0, 0), 1_000);
        assert_eq!(frame_time_ns(1_000, 30.0, 3), 1_000 + 100_000_000);
        assert_eq!(frame_time_ns(i64::MAX - 5, 30.0, 9), i64::MAX);
    }

    /// A hand-worked frame: a camera looking north and level, the UAV rolled 20° right (about
    /// its north-pointing nose) straight ahead on the optical axis. Its up axis leans east,
    /// which the camera sees as a rotation of the image: roll 20°, pitch 0 (the line of sight
    /// is horizontal). A second frame with the UAV level gives relative roll −20°.
    #[test]
    fn a_rolled_uav_on_the_axis_is_labeled_with_its_roll() {
        let cam = world_from_cam_from_ypr(0.0, 0.0, 0.0);
        let rolled = UnitQuaternion::from_euler_angles(20f64.to_radians(), 0.0, 0.0);
        let row = |t: i64, q: &UnitQuaternion<f64>| {
            format!(
                "{t},{},{},{},{},{},{},{},{}",
                cam.w, cam.i, cam.j, cam.k, q.w, q.i, q.j, q.k
            )
        };
        let level = UnitQuaternion::identity();
        let log = AttitudeLog::read_generic(&log_file(
            "rolled.csv",
            &[
                row(0, &rolled),
                row(100_000_000, &rolled),
                row(200_000_000, &level),
                row(300_000_000, &level),
            ],
        ))
        .unwrap();
        let geometry = CameraGeometry::from_config(&CameraModelConfig::Fov {
            fov_x_deg: 40.0,
            fov_y_deg: 22.5,
            width: 640,
            height: 360,
        })
        .unwrap();
        let boxes = BoxSettings::default();
        let labeler = WeakLabeler {
            log: &log,
            geometry: &geometry,
            fov_model: None,
            gimbal_from_cam: UnitQuaternion::identity(),
            boxes: &boxes,
            t0_ns: 0,
            fps: 10.0,
            size: (640, 360),
        };
        let tracked = [
            TrackedFrame::Detected {
                u: 320.0,
                v: 180.0,
                area: 100.0,
            },
            TrackedFrame::Missing,
            TrackedFrame::Interpolated {
                u: 320.0,
                v: 180.0,
                area: 100.0,
            },
        ];
        let labels = labeler.label(&tracked, 0).unwrap();
        let a = labels[0].as_ref().unwrap();
        assert!((a.absolute.roll.to_degrees() - 20.0).abs() < 1e-9, "{a:?}");
        assert!(a.absolute.pitch.abs() < 1e-9);
        assert!(labels[1].is_none());
        let c = labels[2].as_ref().unwrap();
        assert!(c.interpolated && c.frame == 2 && c.t_ns == 200_000_000);
        assert!((c.roll_rel.to_degrees() + 20.0).abs() < 1e-9, "{c:?}");
        // Relative labels turn the box: frame 0's box is axis-aligned, 30×10 px (to 0.01 px:
        // the FOV-linear map is not the gnomonic plane, 30 px · (1.9°)²/3 ≈ 0.003 px).
        assert!(
            a.obb.angle.abs() < 1e-6 && (a.obb.w - 30.0).abs() < 1e-2,
            "{:?}",
            a.obb
        );
        // Independent check of the weak tilt at an off-axis pixel.
        let (az, el) = geometry.bearing(500.0, 60.0);
        let los = los_from_bearing(az, el);
        let n_cam = cam.inverse() * (rolled * Vector3::new(0.0, 0.0, -1.0));
        let expected = image_tilt(&n_cam, &los);
        let tracked = [TrackedFrame::Detected {
            u: 500.0,
            v: 60.0,
            area: 50.0,
        }];
        let l = labeler.label(&tracked, 0).unwrap()[0].clone().unwrap();
        assert!((l.absolute.roll - expected.roll).abs() < 1e-12);
        assert!((l.absolute.pitch - expected.pitch).abs() < 1e-12);
    }
}
