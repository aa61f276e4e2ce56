//! Behaviour of the augmented UKF on hand-made observations: the update against an
//! independent EKF computation, gating (defect 4), detection choice, track loss, bad input.

use fusion_center::observe::{predict_block, BlockState, Component};
use fusion_center::{FilterConfig, GateDecision, StepError, StepOutcome, Tracker};
use nalgebra::{DMatrix, DVector, Vector3};
use protocol::angle::{wrap_half_pi, wrap_pi};
use protocol::geometry::{bearing_range, world_from_cam_from_ypr, CameraPose};
use protocol::observation::quaternion_to_wxyz;
use protocol::tilt::{image_tilt, thrust_direction};
use protocol::{CameraId, CaptureTime, Detection, Measured, Observation, Seq};
use rand::{Rng, SeedableRng};

const T0: i64 = 1_800_000_000_000_000_000;
const SIG: [f64; 5] = [1e-3, 1e-3, 1.0, 0.03, 0.03];

fn cameras() -> Vec<CameraPose> {
    let target = Vector3::new(0.0, 0.0, -30.0);
    [
        Vector3::new(-100.0, 0.0, -1.0),
        Vector3::new(0.0, -100.0, -1.0),
        Vector3::new(80.0, 60.0, -1.0),
    ]
    .into_iter()
    .map(|c| {
        let d: Vector3<f64> = target - c;
        CameraPose::new(
            c,
            world_from_cam_from_ypr(d.y.atan2(d.x), (-d.z).atan2(d.x.hypot(d.y)), 0.0),
        )
    })
    .collect()
}

fn detection(pose: &CameraPose, p: &Vector3<f64>, a: &Vector3<f64>) -> Detection {
    let p_cam = pose.cam_from_world(p);
    let b = bearing_range(&p_cam);
    let tilt = image_tilt(
        &pose.dir_cam_from_world(&thrust_direction(a, &Vector3::zeros(), 0.0)),
        &p_cam,
    );
    Detection {
        az: Measured::new(b.az, SIG[0]),
        el: Measured::new(b.el, SIG[1]),
        range: Some(Measured::new(b.range, SIG[2])),
        roll: Some(Measured::new(wrap_half_pi(tilt.roll), SIG[3])),
        pitch: Some(Measured::new(tilt.pitch, SIG[4])),
        pitch_abs: None,
        confidence: 1.0,
    }
}

fn observation(cam: usize, seq: u64, t_ns: i64, detections: Vec<Detection>) -> Observation {
    let pose = cameras()[cam];
    Observation {
        camera: CameraId::new(format!("cam{cam}")),
        seq: Seq(seq),
        t_capture: CaptureTime(t_ns),
        cam_position: pose.position.into(),
        world_from_cam: quaternion_to_wxyz(&pose.world_from_cam),
        detections,
    }
}

/// A tracker with a confirmed track of a target hovering at `p` (cameras 0 and 1 seen).
fn started(cfg: FilterConfig, p: &Vector3<f64>) -> Tracker {
    let mut tr = Tracker::new(cfg).unwrap();
    let cams = cameras();
    let a = Vector3::zeros();
    tr.process(&observation(0, 0, T0, vec![detection(&cams[0], p, &a)]))
        .unwrap();
    let r = tr
        .process(&observation(
            1,
            0,
            T0 + 10_000_000,
            vec![detection(&cams[1], p, &a)],
        ))
        .unwrap();
    assert_eq!(r.outcome, StepOutcome::Initialised);
    tr
}

#[test]
fn ukf_update_matches_an_ekf_in_the_linear_regime() {
    let p_true = Vector3::new(3.0, -2.0, -28.0);
    let mut tr = started(FilterConfig::default(), &p_true);
    let n = tr.layout().dim();
    let t = tr.time().unwrap().ns();
    // A known state near the truth and a small, correlated covariance.
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
    let mut x = tr.state().clone();
    for i in 0..n {
        x[i] += 1e-3 * rng.random_range(-1.0..1.0);
    }
    x[6] = 1.0; // acceleration north, so the tilt is informative
                // σ ≈ 3e-4: the UKF agrees with the EKF to first order; the gap shrinks in proportion to σ
                // (measured: 13 % at σ ≈ 3e-2, 1.3 % at 3e-3, 0.03 % at 3e-4), as a nonlinearity should.
    let scale = 1e-4;
    let l = DMatrix::from_fn(n, n, |_, _| rng.random_range(-1.0..1.0) * scale);
    let p = &l * l.transpose() + DMatrix::identity(n, n) * scale * scale;
    tr.overwrite_state(x.clone(), p.clone()).unwrap();

    let cam = 1;
    let pose = cameras()[cam];
    let idx = tr.layout().block_indices(cam);
    let (has_drag, has_bias) = (tr.layout().drag().is_some(), tr.layout().has_bias());
    let h = |x: &DVector<f64>| {
        let s: Vec<f64> = idx.iter().map(|&i| x[i]).collect();
        predict_block(&pose, &BlockState::from_slice(&s, has_drag, has_bias), true)
    };
    let z_hat = h(&x);
    let offset = [2e-4, -1e-4, 0.3, 0.005, -0.004];
    let z: Vec<f64> = (0..5).map(|k| z_hat[k] + offset[k]).collect();
    // Independent computation: EKF with a central-difference Jacobian.
    let mut hj = DMatrix::zeros(5, n);
    for i in 0..n {
        let (mut xp, mut xm) = (x.clone(), x.clone());
        xp[i] += 1e-6;
        xm[i] -= 1e-6;
        let (zp, zm) = (h(&xp), h(&xm));
        for k in 0..5 {
            let d = zp[k] - zm[k];
            let d = if k == 0 {
                wrap_pi(d)
            } else if k == 3 {
                wrap_half_pi(d)
            } else {
                d
            };
            hj[(k, i)] = d / 2e-6;
        }
    }
    let r = DMatrix::from_diagonal(&DVector::from_iterator(5, SIG.iter().map(|s| s * s)));
    let s = &hj * &p * hj.transpose() + r;
    let k = &p * hj.transpose() * s.clone().try_inverse().unwrap();
    let nu = DVector::from_column_slice(&offset);
    let x_ekf = &x + &k * &nu;
    let p_ekf = &p - &k * &s * k.transpose();

    let det = Detection {
        az: Measured::new(z[0], SIG[0]),
        el: Measured::new(z[1], SIG[1]),
        range: Some(Measured::new(z[2], SIG[2])),
        roll: Some(Measured::new(z[3], SIG[3])),
        pitch: Some(Measured::new(z[4], SIG[4])),
        pitch_abs: None,
        confidence: 1.0,
    };
    let rep = tr.process(&observation(cam, 9, t, vec![det])).unwrap();
    assert!(
        matches!(
            rep.outcome,
            StepOutcome::Fused {
                decision: GateDecision::Accept,
                ..
            }
        ),
        "{rep:?}"
    );
    let dx = (tr.state() - &x_ekf).abs().max();
    let step = (&x_ekf - &x).abs().max();
    assert!(
        dx < 1e-3 * step.max(1e-9) + 1e-9,
        "state differs from EKF by {dx} (step {step})"
    );
    let dp = (tr.covariance() - &p_ekf).abs().max();
    assert!(
        dp < 1e-3 * p.abs().max(),
        "covariance differs from EKF by {dp}"
    );
}

#[test]
fn gate_widens_with_the_filters_own_covariance_defect4() {
    // Track a hovering target, coast 2.5 s without detections, then see it 4 m away. The paper's
    // R_eff (s_R·R + J·P_pos·Jᵀ with v = a = 0) would reject it forever; ours accepts it.
    let p0 = Vector3::new(0.0, 0.0, -30.0);
    let mut tr = started(FilterConfig::default(), &p0);
    let cams = cameras();
    let mut t = T0 + 10_000_000;
    for k in 1..=75 {
        t += 33_333_333;
        tr.process(&observation(2, k, t, vec![])).unwrap();
    }
    let p1 = p0 + Vector3::new(4.0, 0.0, 0.0);
    let rep = tr
        .process(&observation(
            0,
            1,
            t + 1_000_000,
            vec![detection(&cams[0], &p1, &Vector3::zeros())],
        ))
        .unwrap();
    assert!(matches!(rep.outcome, StepOutcome::Fused { .. }), "{rep:?}");
    let paper_d2: f64 = rep
        .innovation
        .iter()
        .zip(SIG)
        .take(3)
        .map(|(nu, s)| (nu / s).powi(2))
        .sum();
    assert!(
        paper_d2 > 16.27,
        "the paper's gate would have rejected it: d² = {paper_d2}"
    );
}

#[test]
fn nearest_detection_is_chosen_and_a_far_one_alone_is_rejected() {
    let p = Vector3::new(1.0, 1.0, -30.0);
    let cams = cameras();
    let a = Vector3::zeros();
    let ghost = p + Vector3::new(0.0, 25.0, 5.0);
    for order in [0, 1] {
        let mut tr = started(FilterConfig::default(), &p);
        let t = T0 + 50_000_000;
        let mut dets = vec![detection(&cams[2], &p, &a), detection(&cams[2], &ghost, &a)];
        if order == 1 {
            dets.reverse();
        }
        let rep = tr.process(&observation(2, 1, t, dets)).unwrap();
        match rep.outcome {
            StepOutcome::Fused { detection, .. } => assert_eq!(detection, order),
            other => panic!("{other:?}"),
        }
        let rep = tr
            .process(&observation(
                2,
                2,
                t + 33_000_000,
                vec![detection(&cams[2], &ghost, &a)],
            ))
            .unwrap();
        assert!(
            matches!(rep.outcome, StepOutcome::Rejected { .. }),
            "{rep:?}"
        );
        assert_eq!(tr.camera_counters(2).unwrap().rejected, 1);
    }
}

#[test]
fn a_pitch_magnitude_is_compared_with_the_predicted_magnitude() {
    let p = Vector3::new(1.0, 1.0, -30.0);
    let cams = cameras();
    let mut tr = started(FilterConfig::default(), &p);
    let mut d = detection(&cams[2], &p, &Vector3::zeros());
    let signed = d.pitch.take().unwrap();
    // A level target above the camera reads a clearly negative pitch: taking the magnitude
    // matters.
    assert!(signed.value < -0.1, "{}", signed.value);
    d.pitch_abs = Some(Measured::new(signed.value.abs(), signed.sigma));
    let rep = tr
        .process(&observation(2, 1, T0 + 50_000_000, vec![d]))
        .unwrap();
    let k = rep
        .components
        .iter()
        .position(|c| *c == Component::PitchAbs)
        .expect("the magnitude is fused");
    assert!(
        rep.innovation[k].abs() < 0.02,
        "innovation {} against |pitch| {}",
        rep.innovation[k],
        signed.value.abs()
    );
}

#[test]
fn baseline_ignores_tilt_components() {
    let p = Vector3::new(1.0, 1.0, -30.0);
    let cams = cameras();
    for (cfg, with_tilt) in [
        (FilterConfig::default(), true),
        (FilterConfig::default().baseline(), false),
    ] {
        let mut tr = started(cfg, &p);
        let rep = tr
            .process(&observation(
                2,
                1,
                T0 + 50_000_000,
                vec![detection(&cams[2], &p, &Vector3::zeros())],
            ))
            .unwrap();
        assert_eq!(rep.components.len(), if with_tilt { 5 } else { 3 });
    }
}

#[test]
fn track_is_dropped_after_lost_after_s_and_restarted_keeping_camera_states() {
    let p = Vector3::new(1.0, 1.0, -30.0);
    let mut tr = started(FilterConfig::default(), &p);
    let att = tr.attitude_error(0);
    let t = T0 + 3_500_000_000;
    let cams = cameras();
    let rep = tr
        .process(&observation(
            0,
            5,
            t,
            vec![detection(&cams[0], &p, &Vector3::zeros())],
        ))
        .unwrap();
    assert_eq!(rep.outcome, StepOutcome::Initialising);
    assert!(!tr.has_track());
    assert_eq!(tr.counters().track_losses, 1);
    assert_eq!(
        tr.attitude_error(0),
        att,
        "camera states survive a track loss"
    );
    let rep = tr
        .process(&observation(
            1,
            5,
            t + 10_000_000,
            vec![detection(&cams[1], &p, &Vector3::zeros())],
        ))
        .unwrap();
    assert_eq!(rep.outcome, StepOutcome::Initialised);
    assert_eq!(tr.counters().initialisations, 2);
}

#[test]
fn bad_input_is_refused_without_touching_the_state() {
    let p = Vector3::new(1.0, 1.0, -30.0);
    let cams = cameras();
    let mut tr = started(FilterConfig::default(), &p);
    let (x, pm) = (tr.state().clone(), tr.covariance().clone());
    let mut d = detection(&cams[2], &p, &Vector3::zeros());
    d.az.value = f64::NAN;
    let e = tr
        .process(&observation(2, 1, T0 + 50_000_000, vec![d]))
        .unwrap_err();
    assert!(matches!(e, StepError::Invalid(_)), "{e}");
    let e = tr.process(&observation(2, 1, T0 - 1, vec![])).unwrap_err();
    assert!(matches!(e, StepError::OutOfOrder { .. }), "{e}");
    assert_eq!(tr.state(), &x);
    assert_eq!(tr.covariance(), &pm);

    let cfg = FilterConfig {
        max_cameras: 2,
        ..FilterConfig::default()
    };
    let mut tr = started(cfg, &p);
    let e = tr
        .process(&observation(2, 1, T0 + 50_000_000, vec![]))
        .unwrap_err();
    assert!(matches!(e, StepError::TooManyCameras(_)), "{e}");
}

#[test]
fn prediction_ahead_follows_constant_acceleration() {
    let p = Vector3::new(1.0, 1.0, -30.0);
    let mut tr = started(FilterConfig::default(), &p);
    let mut x = tr.state().clone();
    for (i, v) in [2.0, 0.0, 0.0, 0.0, -1.0, 0.0].into_iter().enumerate() {
        x[3 + i] = v; // v = (2, 0, 0), a = (0, -1, 0)
    }
    tr.overwrite_state(x.clone(), tr.covariance().clone())
        .unwrap();
    let est = tr.estimate().unwrap();
    assert_eq!(est.pred_t_ns - est.t_ns, 500_000_000);
    assert!((est.pred_position[0] - (x[0] + 1.0)).abs() < 1e-12);
    assert!((est.pred_position[1] - (x[1] - 0.125)).abs() < 1e-12);
    let (_, cov) = tr.predict_ahead(0.5);
    assert!(
        cov[(0, 0)] > tr.covariance()[(0, 0)],
        "prediction is less certain"
    );
}
