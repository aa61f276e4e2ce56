//! Observations shared by the fusion-center integration tests.

#![allow(dead_code)] // each test crate uses a part

use nalgebra::Vector3;
use protocol::geometry::{bearing_range, world_from_cam_from_ypr, CameraPose};
use protocol::observation::quaternion_to_wxyz;
use protocol::tilt::{image_tilt, thrust_direction};
use protocol::{CameraId, CaptureTime, Detection, Measured, Observation, Seq};
use rand::{Rng, SeedableRng};

/// Capture time of the first frame (ns).
pub const T0: i64 = 1_800_000_000_000_000_000;

/// Three cameras at 30 Hz (phase-shifted) watching a target on a circle, with noise, a few
/// empty frames and a distractor now and then.
pub fn observations(n_frames: u64, seed: u64) -> Vec<Observation> {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let centre = Vector3::new(0.0, 0.0, -30.0);
    let cams: Vec<CameraPose> = [
        Vector3::new(-100.0, 0.0, -1.0),
        Vector3::new(0.0, -100.0, -1.0),
        Vector3::new(80.0, 60.0, -1.0),
    ]
    .into_iter()
    .map(|c| {
        let d: Vector3<f64> = centre - c;
        CameraPose::new(
            c,
            world_from_cam_from_ypr(d.y.atan2(d.x), (-d.z).atan2(d.x.hypot(d.y)), 0.0),
        )
    })
    .collect();
    let mut out = Vec::new();
    for k in 0..n_frames {
        for (c, pose) in cams.iter().enumerate() {
            let t_ns = T0 + k as i64 * 33_333_333 + c as i64 * 11_000_000;
            let t = (t_ns - T0) as f64 * 1e-9;
            let w = 0.4;
            let p = Vector3::new(20.0 * (w * t).cos(), 20.0 * (w * t).sin(), -30.0);
            let a = Vector3::new(
                -20.0 * w * w * (w * t).cos(),
                -20.0 * w * w * (w * t).sin(),
                0.0,
            );
            let mut detections = Vec::new();
            if rng.random::<f64>() > 0.05 {
                let p_cam = pose.cam_from_world(&p);
                let b = bearing_range(&p_cam);
                let tilt = image_tilt(
                    &pose.dir_cam_from_world(&thrust_direction(&a, &Vector3::zeros(), 0.0)),
                    &p_cam,
                );
                let g = |rng: &mut rand_chacha::ChaCha8Rng, s: f64| s * rng.random_range(-1.7..1.7);
                detections.push(Detection {
                    az: Measured::new(b.az + g(&mut rng, 1e-3), 1e-3),
                    el: Measured::new(b.el + g(&mut rng, 1e-3), 1e-3),
                    range: Some(Measured::new(b.range + g(&mut rng, 1.0), 1.0)),
                    roll: Some(Measured::new(
                        protocol::angle::wrap_half_pi(tilt.roll + g(&mut rng, 0.03)),
                        0.03,
                    )),
                    pitch: Some(Measured::new(tilt.pitch + g(&mut rng, 0.03), 0.03)),
                    pitch_abs: None,
                    confidence: 0.9,
                    class: protocol::ObjectClass::Uav,
                });
            }
            if rng.random::<f64>() < 0.03 {
                detections.push(Detection {
                    az: Measured::new(0.2, 1e-3),
                    el: Measured::new(-0.1, 1e-3),
                    range: Some(Measured::new(60.0, 1.0)),
                    roll: None,
                    pitch: None,
                    pitch_abs: None,
                    confidence: 0.5,
                    class: protocol::ObjectClass::Uav,
                });
            }
            out.push(Observation {
                camera: CameraId::new(format!("cam{c}")),
                seq: Seq(k),
                t_capture: CaptureTime(t_ns),
                cam_position: pose.position.into(),
                world_from_cam: quaternion_to_wxyz(&pose.world_from_cam),
                detections,
            });
        }
    }
    out
}
