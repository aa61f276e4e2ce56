//! Unit tests of the tracker that need its private parts.
use super::*;
use crate::observe::{predict_block, BlockState};
use protocol::geometry::{world_from_cam_from_ypr, CameraPose};
use protocol::CameraId;

fn ranged_observation(
    camera: &str,
    seq: u64,
    t_ns: i64,
    pose: &CameraPose,
    p: &Vector3<f64>,
) -> Observation {
    let b = protocol::geometry::bearing_range(&pose.cam_from_world(p));
    let q = pose.world_from_cam;
    Observation {
        camera: CameraId::new(camera),
        seq: protocol::Seq(seq),
        t_capture: CaptureTime(t_ns),
        cam_position: pose.position.into(),
        world_from_cam: [q.w, q.i, q.j, q.k],
        detections: vec![protocol::Detection {
            az: protocol::Measured::new(b.az, 1e-3),
            el: protocol::Measured::new(b.el, 1e-3),
            range: Some(protocol::Measured::new(b.range, 2.0)),
            roll: None,
            pitch: None,
            pitch_abs: None,
            confidence: 1.0,
            class: protocol::ObjectClass::Uav,
        }],
    }
}

/// Review item: the confirming detection's range point is the initial fix, so the track
/// starts with exactly that point's covariance; fusing the detection again (the first
/// round's behaviour) halved it.
#[test]
fn the_detection_that_starts_a_track_is_fused_once() {
    let target = Vector3::new(80.0, 20.0, -30.0);
    let cam_a = CameraPose::new(Vector3::zeros(), world_from_cam_from_ypr(0.25, 0.3, 0.0));
    let cam_b = CameraPose::new(
        Vector3::new(0.0, 100.0, 0.0),
        world_from_cam_from_ypr(-0.6, 0.3, 0.0),
    );
    let cfg = FilterConfig::default();
    let mut tr = Tracker::new(cfg.clone()).unwrap();
    let t0 = 1_000_000_000;
    let a = ranged_observation("a", 0, t0, &cam_a, &target);
    let b = ranged_observation("b", 0, t0 + 10_000_000, &cam_b, &target);
    assert_eq!(tr.process(&a).unwrap().outcome, StepOutcome::Initialising);
    assert_eq!(tr.process(&b).unwrap().outcome, StepOutcome::Initialised);
    let sa = cfg.init.sigma_attitude_deg.to_radians().powi(2);
    let bb = protocol::geometry::bearing_range(&cam_b.cam_from_world(&target));
    let (_, cov) = crate::init::point_from_detection(
        &cam_b,
        bb.az,
        bb.el,
        bb.range,
        [1e-6 + sa, 1e-6 + sa, 4.0],
    );
    for k in 0..3 {
        let got = tr.covariance()[(k, k)];
        assert!(
            (got - cov[(k, k)]).abs() < 1e-9 * cov[(k, k)].max(1.0),
            "P[{k},{k}] = {got}, the fix has {}",
            cov[(k, k)]
        );
    }
}

#[test]
fn position_jacobian_matches_analytic_bearing_derivatives() {
    // Camera at the origin looking north: az = atan2(y, x), el = atan2(z, hypot(x, y)).
    let pose = CameraPose::new(Vector3::zeros(), world_from_cam_from_ypr(0.0, 0.0, 0.0));
    let (x, y, z) = (80.0, 15.0, -20.0);
    let mean = BlockState {
        p: Vector3::new(x, y, z),
        v: Vector3::zeros(),
        a: Vector3::zeros(),
        attitude_error: Vector3::zeros(),
        k_d: 0.0,
        bias: [0.0; 2],
    };
    let j = crate::update::position_jacobian(&pose, &mean);
    let rho2 = x * x + y * y;
    let rho = rho2.sqrt();
    let r2 = rho2 + z * z;
    let r = r2.sqrt();
    #[rustfmt::skip]
    let expected = [
        [-y / rho2,               x / rho2,               0.0],
        [-x * z / (r2 * rho),     -y * z / (r2 * rho),    rho / r2],
        [x / r,                   y / r,                  z / r],
    ];
    for (i, row) in expected.iter().enumerate() {
        for (k, e) in row.iter().enumerate() {
            assert!(
                (j[(i, k)] - e).abs() < 1e-12,
                "J[{i},{k}] = {} vs {e}",
                j[(i, k)]
            );
        }
    }
}

#[test]
fn position_jacobian_matches_central_differences_with_attitude_error() {
    let pose = CameraPose::new(
        Vector3::new(5.0, -3.0, -1.0),
        world_from_cam_from_ypr(0.7, 0.3, 0.05),
    );
    let mean = BlockState {
        p: Vector3::new(60.0, 50.0, -25.0),
        v: Vector3::zeros(),
        a: Vector3::zeros(),
        attitude_error: Vector3::new(0.01, -0.02, 0.015),
        k_d: 0.0,
        bias: [0.0; 2],
    };
    let j = crate::update::position_jacobian(&pose, &mean);
    for k in 0..3 {
        let (mut plus, mut minus) = (mean, mean);
        plus.p[k] += 1e-4;
        minus.p[k] -= 1e-4;
        let (zp, zm) = (
            predict_block(&pose, &plus, false),
            predict_block(&pose, &minus, false),
        );
        for i in 0..3 {
            let fd = (zp[i] - zm[i]) / 2e-4;
            assert!(
                (j[(i, k)] - fd).abs() < 1e-7 * (1.0 + fd.abs()),
                "J[{i},{k}]"
            );
        }
    }
}
