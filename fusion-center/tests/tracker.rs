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
    moving_detection(pose, p, &Vector3::zeros(), a, 0.0)
}

/// A detection of a target with velocity `v`, acceleration `a` and rotor drag `k_d`.
fn moving_detection(
    pose: &CameraPose,
    p: &Vector3<f64>,
    v: &Vector3<f64>,
    a: &Vector3<f64>,
    k_d: f64,
) -> Detection {
    let p_cam = pose.cam_from_world(p);
    let b = bearing_range(&p_cam);
    let tilt = image_tilt(
        &pose.dir_cam_from_world(&thrust_direction(a, v, k_d)),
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
        class: protocol::ObjectClass::Uav,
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
        class: protocol::ObjectClass::Uav,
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
    // Half a second of hovering seen by cameras 0 and 1 pins the acceleration down (a fresh
    // track's σ_a = 4 m/s² spreads the predicted |pitch| over ±20°).
    for k in 1..=15u64 {
        for (cam, pose) in cams.iter().enumerate().take(2) {
            let t = T0 + 10_000_000 + (k * 33_000_000) as i64 + cam as i64 * 5_000_000;
            tr.process(&observation(
                cam,
                k,
                t,
                vec![detection(pose, &p, &Vector3::zeros())],
            ))
            .unwrap();
        }
    }
    let mut d = detection(&cams[2], &p, &Vector3::zeros());
    let signed = d.pitch.take().unwrap();
    // A level target above the camera reads a clearly negative pitch: taking the magnitude
    // matters.
    assert!(signed.value < -0.1, "{}", signed.value);
    d.pitch_abs = Some(Measured::new(signed.value.abs(), signed.sigma));
    let rep = tr
        .process(&observation(2, 1, T0 + 600_000_000, vec![d]))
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

/// Review item: a roll read 80° off (a near-square box's axis taken for the other one) was
/// fused at its nominal σ. Now the tilt components are gated on their own: the bearing and
/// range are fused, the roll is left out and counted.
#[test]
fn an_outlier_roll_is_gated_out_while_the_bearing_is_fused() {
    let p = Vector3::new(1.0, 1.0, -30.0);
    let cams = cameras();
    let mut tr = started(FilterConfig::default(), &p);
    let mut d = detection(&cams[2], &p, &Vector3::zeros());
    let roll = d.roll.as_mut().unwrap();
    roll.value = wrap_half_pi(roll.value + 80f64.to_radians());
    let rep = tr
        .process(&observation(2, 1, T0 + 50_000_000, vec![d]))
        .unwrap();
    assert!(matches!(rep.outcome, StepOutcome::Fused { .. }), "{rep:?}");
    assert_eq!(
        rep.components,
        vec![
            Component::Az,
            Component::El,
            Component::Range,
            Component::Pitch
        ]
    );
    assert_eq!(tr.camera_counters(2).unwrap().tilt_rejected, 1);
    // A roll 2σ off is still fused.
    let mut d = detection(&cams[2], &p, &Vector3::zeros());
    d.roll.as_mut().unwrap().value += 2.0 * SIG[3];
    let rep = tr
        .process(&observation(2, 2, T0 + 80_000_000, vec![d]))
        .unwrap();
    assert!(rep.components.contains(&Component::Roll));
    assert_eq!(tr.camera_counters(2).unwrap().tilt_rejected, 1);
}

/// Review item: rotor drag is dissipative. Tilts that lean the thrust against the velocity
/// (what a negative drag would predict) must not drive `k_d` below zero.
#[test]
fn the_drag_estimate_never_goes_negative() {
    let cams = cameras();
    let mut tr = Tracker::new(FilterConfig::default()).unwrap();
    let v = Vector3::new(8.0, 3.0, 0.0);
    let p0 = Vector3::new(-20.0, 0.0, -30.0);
    let mut min_drag = f64::INFINITY;
    for k in 0..600u64 {
        let cam = (k % 3) as usize;
        let t = k as f64 * 0.011;
        let p = p0 + v * t;
        // Thrust of a "negative drag" −0.4/s: leaning backwards at constant velocity.
        let d = moving_detection(&cams[cam], &p, &v, &Vector3::zeros(), -0.4);
        tr.process(&observation(cam, k, T0 + (t * 1e9) as i64, vec![d]))
            .unwrap();
        if let Some(kd) = tr.drag() {
            if tr.has_track() {
                min_drag = min_drag.min(kd);
            }
        }
    }
    assert!(tr.has_track());
    assert!(min_drag >= 0.0, "k_d reached {min_drag}");
}

/// Review item: after a track loss the new fix comes from the cameras' corrected poses (their
/// attitude-error estimates survive the loss), not from the nominal ones, which put it
/// range × attitude error away from the target.
#[test]
fn a_restarted_track_starts_from_the_corrected_camera_poses() {
    let p = Vector3::new(1.0, 1.0, -30.0);
    let mut tr = started(FilterConfig::default(), &p);
    let errors = [Vector3::new(0.0, 0.8, -1.0), Vector3::new(0.5, -0.9, 1.2)]
        .map(|e: Vector3<f64>| e.map(f64::to_radians));
    let mut x = tr.state().clone();
    let mut cov = tr.covariance().clone();
    for (cam, e) in errors.iter().enumerate() {
        let i = tr.layout().attitude(cam);
        for k in 0..3 {
            x[i + k] = e[k];
            cov[(i + k, i + k)] = 1e-10;
        }
    }
    tr.overwrite_state(x, cov).unwrap();
    // Lost (no update for longer than lost_after_s), then seen again through the true poses.
    let cams = cameras();
    let t = T0 + 3_500_000_000;
    for (k, cam) in [0usize, 1].into_iter().enumerate() {
        let true_pose = cams[cam].with_attitude_error(&errors[cam]);
        tr.process(&observation(
            cam,
            5,
            t + k as i64 * 10_000_000,
            vec![detection(&true_pose, &p, &Vector3::zeros())],
        ))
        .unwrap();
    }
    assert!(tr.has_track());
    assert_eq!(tr.counters().initialisations, 2);
    let start = Vector3::new(tr.state()[0], tr.state()[1], tr.state()[2]);
    assert!(
        (start - p).norm() < 0.05,
        "the new fix is {:.3} m from the target",
        (start - p).norm()
    );
}

/// Review item: the paper's time-since-last-valid widening (eq. Ppos) adds position growth
/// that the filter's own predicted covariance, inside R_eff since defect 4, already holds. The
/// widening now runs on the time since the track's last accepted update: a detection 4 m off
/// (along a 10 m/s flight, where κ·|v|·Δt = 5 m) from a camera that saw nothing for 0.5 s while
/// the others kept the track is rejected; after 0.5 s in which no camera confirmed the track,
/// the same detection is accepted (re-acquisition of a target the model may have lost).
#[test]
fn a_detection_4m_off_after_a_camera_gap_is_rejected_after_a_track_gap_accepted() {
    let cams = cameras();
    for (others_report, rejected) in [(true, true), (false, false)] {
        let mut tr = Tracker::new(FilterConfig::default()).unwrap();
        let v = Vector3::new(10.0, 0.0, 0.0);
        let p0 = Vector3::new(-20.0, 0.0, -30.0);
        let at = |t: f64| p0 + v * t;
        let mut seq = 0;
        let mut t = 0.0;
        // 3 s of all three cameras, then 0.5 s of cameras 0 and 1 only (or of none).
        while t < 3.5 {
            for (cam, pose) in cams.iter().enumerate() {
                if t > 3.0 && (cam == 2 || !others_report) {
                    continue;
                }
                let tc = t + cam as f64 * 0.003;
                tr.process(&observation(
                    cam,
                    seq,
                    T0 + (tc * 1e9) as i64,
                    vec![detection(pose, &at(tc), &Vector3::zeros())],
                ))
                .unwrap();
            }
            seq += 1;
            t += 1.0 / 30.0;
        }
        let tc = t + 0.006;
        let off = at(tc) + Vector3::new(4.0, 0.0, 0.0);
        let d = detection(&cams[2], &off, &Vector3::zeros());
        let rep = tr
            .process(&observation(2, seq, T0 + (tc * 1e9) as i64, vec![d]))
            .unwrap();
        assert_eq!(
            matches!(rep.outcome, StepOutcome::Rejected { .. }),
            rejected,
            "others report {others_report}: {:?}",
            rep.outcome
        );
    }
}

/// Lock-out: a camera whose best detection fails the hard gate on `lockout_frames`
/// consecutive frames while the other cameras keep the track widens its gate with its own
/// time since its last accepted update (paper eq. Ppos), so it is heard again within the
/// widening cap. (With two cameras a maneuver along the ranging camera's line of sight is seen
/// by the other one alone; its bearings were rejected for 1.5 s at a time in the suite's
/// two-camera flight.) Turned off (`lockout_frames = 0`), every frame is rejected.
#[test]
fn a_camera_rejected_frame_after_frame_is_heard_again_after_the_lockout() {
    let cams = cameras();
    let default = FilterConfig::default().gate.lockout_frames;
    assert!(default > 0);
    for lockout in [default, 0] {
        let mut cfg = FilterConfig::default();
        cfg.gate.lockout_frames = lockout;
        let mut tr = Tracker::new(cfg).unwrap();
        let v = Vector3::new(10.0, 0.0, 0.0);
        let p0 = Vector3::new(-20.0, 0.0, -30.0);
        let at = |t: f64| p0 + v * t;
        let mut seq = 0;
        let mut t = 0.0;
        let mut cam2: Vec<bool> = Vec::new();
        // 3 s of all three cameras; then 0.6 s in which camera 2 sees the target 4 m off.
        while t < 3.6 {
            for (cam, pose) in cams.iter().enumerate() {
                let tc = t + cam as f64 * 0.003;
                let mut seen = at(tc);
                if cam == 2 && t > 3.0 {
                    seen += Vector3::new(4.0, 0.0, 0.0);
                }
                let rep = tr
                    .process(&observation(
                        cam,
                        seq,
                        T0 + (tc * 1e9) as i64,
                        vec![detection(pose, &seen, &Vector3::zeros())],
                    ))
                    .unwrap();
                if cam == 2 && t > 3.0 {
                    cam2.push(matches!(rep.outcome, StepOutcome::Fused { .. }));
                }
            }
            seq += 1;
            t += 1.0 / 30.0;
        }
        assert!(cam2.len() >= 17, "{}", cam2.len());
        let streak = default as usize;
        assert!(
            cam2[..streak].iter().all(|fused| !fused),
            "lockout {lockout}: {cam2:?}"
        );
        assert_eq!(
            cam2.iter().any(|fused| *fused),
            lockout > 0,
            "lockout {lockout}: {cam2:?}"
        );
    }
}

/// Review item: a camera whose nominal pose changes (gimbal, vehicle) gets the moving
/// camera's attitude random walk; a fixed one keeps the small default.
#[test]
fn a_moving_camera_gets_its_own_attitude_random_walk() {
    let p = Vector3::new(1.0, 1.0, -30.0);
    let cfg = FilterConfig::default();
    let mut tr = started(cfg.clone(), &p);
    let cams = cameras();
    // Camera 2 reports twice with a pose turned by 1°.
    for (k, yaw) in [0.0f64, 1.0].into_iter().enumerate() {
        let mut obs = observation(
            2,
            k as u64,
            T0 + 20_000_000 + k as i64 * 30_000_000,
            vec![detection(&cams[2], &p, &Vector3::zeros())],
        );
        let q = cams[2].world_from_cam
            * nalgebra::UnitQuaternion::from_euler_angles(0.0, 0.0, yaw.to_radians());
        obs.world_from_cam = quaternion_to_wxyz(&q);
        // Keep the detection consistent with the turned pose.
        obs.detections = vec![detection(
            &CameraPose::new(cams[2].position, q),
            &p,
            &Vector3::zeros(),
        )];
        tr.process(&obs).unwrap();
    }
    assert_eq!(tr.camera_is_moving(0), Some(false));
    assert_eq!(tr.camera_is_moving(2), Some(true));
    let before = tr.covariance().clone();
    let t = tr.time().unwrap();
    tr.predict_to(t.plus_seconds(100.0));
    let growth = |cam: usize| {
        let i = tr.layout().attitude(cam);
        tr.covariance()[(i, i)] - before[(i, i)]
    };
    let expect = |deg: f64| deg.to_radians().powi(2) * 100.0;
    let (fixed, moving) = (growth(0), growth(2));
    assert!((fixed - expect(cfg.process.attitude_rw_deg_per_sqrt_s)).abs() < 1e-12);
    assert!(
        (moving - expect(cfg.process.attitude_rw_moving_deg_per_sqrt_s)).abs() < 1e-12,
        "{moving}"
    );
}

/// Sets the target state to a hover at `p` and the camera states to zero, all with a 1e-4
/// standard deviation.
fn pin(tr: &mut Tracker, p: &Vector3<f64>) {
    let n = tr.layout().dim();
    let mut x = tr.state().clone();
    for k in 0..n {
        x[k] = if k < 3 { p[k] } else { 0.0 };
    }
    if let Some(d) = tr.layout().drag() {
        x[d] = 0.0;
    }
    tr.overwrite_state(x, DMatrix::identity(n, n) * 1e-8)
        .unwrap();
}

/// Review item: a magnitude-only detector reads `|pitch + n|`, whose mean for a level target
/// (pitch 0) is `σ·√(2/π)`, not 0. The filter predicts that folded mean, so the average reading
/// gives no innovation; predicting `|pitch|` pulled every such update towards a tilt.
#[test]
fn a_magnitude_near_zero_is_predicted_as_the_folded_mean() {
    // Level with camera 0 (z = −1): its image pitch of a hovering target is 0.
    let p = Vector3::new(0.0, 5.0, -1.0);
    let cams = cameras();
    let mut cfg = FilterConfig::default();
    cfg.process.adaptive.enabled = false;
    let mut tr = started(cfg, &p);
    for k in 1..=30u64 {
        for (cam, pose) in cams.iter().enumerate() {
            let t = T0 + 10_000_000 + (k * 33_000_000) as i64 + cam as i64 * 5_000_000;
            tr.process(&observation(
                cam,
                k,
                t,
                vec![detection(pose, &p, &Vector3::zeros())],
            ))
            .unwrap();
        }
    }
    // Pin the state down (hovering at p, every state known to 1e-4), so that the prediction's
    // own spread does not fold into the predicted magnitude.
    pin(&mut tr, &p);
    let mut d = detection(&cams[0], &p, &Vector3::zeros());
    let signed = d.pitch.take().unwrap();
    assert!(signed.value.abs() < 1e-9, "{}", signed.value);
    let mean_reading = SIG[4] * (2.0 / std::f64::consts::PI).sqrt();
    d.pitch_abs = Some(Measured::new(mean_reading, SIG[4]));
    let rep = tr
        .process(&observation(
            0,
            31,
            tr.time().unwrap().ns() + 1_000_000,
            vec![d],
        ))
        .unwrap();
    let k = rep
        .components
        .iter()
        .position(|c| *c == Component::PitchAbs)
        .expect("the magnitude is fused");
    assert!(
        rep.innovation[k].abs() < 0.25 * SIG[4],
        "innovation {} of a reading {mean_reading}",
        rep.innovation[k]
    );
}

/// Review item: with two detections in one frame, one with range (3 dof) and one without
/// (2 dof), the smaller d² is not the more plausible one. The filter compares the χ² tail
/// probabilities: a ranged detection at d² ≈ 5.4 (p ≈ 0.86) beats a bare one at d² = 4.6
/// (p ≈ 0.90), which a plain d² comparison would pick.
#[test]
fn detections_with_different_dof_are_compared_by_probability() {
    let p = Vector3::new(1.0, 1.0, -30.0);
    let cams = cameras();
    let mut tr = started(FilterConfig::default(), &p);
    pin(&mut tr, &p);
    // Camera 1 is known (its attitude pinned too) and the prediction spans 1 ms.
    let t = tr.time().unwrap().ns() + 1_000_000;
    let d2_of = |d: Detection| {
        let mut probe = tr.clone();
        match probe
            .process(&observation(2, 1, t, vec![d]))
            .unwrap()
            .outcome
        {
            StepOutcome::Fused { d2, .. } => d2,
            other => panic!("{other:?}"),
        }
    };
    // Offsets across the line of sight, scaled to the wanted d² (d² is quadratic in them).
    let with_offset = |k: f64, ranged: bool| {
        let mut d = detection(&cams[1], &p, &Vector3::zeros());
        d.az.value += k * SIG[0];
        if !ranged {
            d.range = None;
            d.el.value -= k * SIG[1];
        }
        d
    };
    // The ranged detection as it is (its range innovation makes d² ≈ 5.4, p ≈ 0.86); the bare
    // one pushed across the line of sight until d² = 4.6 (p ≈ 0.90), found by a scan and a
    // bisection (d² is not exactly quadratic in the offset: the prediction error adds a
    // constant innovation).
    let ranged = with_offset(0.0, true);
    let d2_ranged = d2_of(ranged.clone());
    assert!(d2_ranged > 4.9 && d2_ranged < 6.0, "{d2_ranged}");
    let target = 4.6;
    let (mut lo, mut hi) = (0.0, 0.0);
    while d2_of(with_offset(hi, false)) < target {
        lo = hi;
        hi += 0.5;
        assert!(hi < 500.0);
    }
    for _ in 0..50 {
        let mid = 0.5 * (lo + hi);
        if d2_of(with_offset(mid, false)) < target {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    let bare = with_offset(0.5 * (lo + hi), false);
    let d2_bare = d2_of(bare.clone());
    assert!((d2_bare - target).abs() < 0.01, "{d2_bare}");
    let cdf = |d2: f64, dof: f64| {
        statrs::distribution::ContinuousCDF::cdf(
            &statrs::distribution::ChiSquared::new(dof).unwrap(),
            d2,
        )
    };
    assert!(d2_bare < d2_ranged && cdf(d2_bare, 2.0) > cdf(d2_ranged, 3.0));
    let mut tr = tr.clone();
    let rep = tr
        .process(&observation(2, 1, t, vec![bare, ranged]))
        .unwrap();
    match rep.outcome {
        StepOutcome::Fused { detection, .. } => assert_eq!(detection, 1, "the ranged one"),
        other => panic!("{other:?}"),
    }
}

/// The update downdates the whole covariance and relies on receiving it exactly symmetric
/// (no mirror copy): after a track start and a second of a maneuvering flight through three
/// cameras, P equals its transpose bit for bit.
#[test]
fn the_covariance_stays_exactly_symmetric() {
    let mut tr = Tracker::new(FilterConfig::default()).unwrap();
    let cams = cameras();
    let mut fused = 0;
    for k in 0..90u64 {
        let t = k as f64 / 90.0;
        let p = Vector3::new(3.0 + 8.0 * t, -2.0 + 2.0 * t * t, -28.0);
        let v = Vector3::new(8.0, 4.0 * t, 0.0);
        let a = Vector3::new(0.0, 4.0, 0.0);
        let cam = (k % 3) as usize;
        let d = moving_detection(&cams[cam], &p, &v, &a, 0.0);
        let r = tr
            .process(&observation(cam, k, T0 + (k as i64) * 11_111_111, vec![d]))
            .unwrap();
        fused += usize::from(matches!(r.outcome, StepOutcome::Fused { .. }));
    }
    assert!(fused > 80, "{fused} of 90 fused");
    let p = tr.covariance();
    assert_eq!(p, &p.transpose());
}

fn as_class(mut d: Detection, class: protocol::ObjectClass) -> Detection {
    d.class = class;
    d
}

/// Birds never start or steer the track, unless `fused_classes` names them: the same frames
/// with the class fused do start one, and a bird next to the drone in a frame leaves the
/// update exactly as the drone alone does (its index is reported in the caller's list).
#[test]
fn birds_are_left_out_unless_their_class_is_fused() {
    use protocol::ObjectClass::{Bird, Uav, Unknown};
    let cams = cameras();
    let a = Vector3::zeros();
    let bird = Vector3::new(-5.0, 8.0, -25.0);
    let birds_only = |cam: usize, seq: u64, t: i64| {
        observation(
            cam,
            seq,
            t,
            vec![as_class(detection(&cams[cam], &bird, &a), Bird)],
        )
    };
    let mut tr = Tracker::new(FilterConfig::default()).unwrap();
    for (k, cam) in [0, 1, 0, 1].into_iter().enumerate() {
        let t = T0 + k as i64 * 10_000_000;
        let r = tr.process(&birds_only(cam, k as u64, t)).unwrap();
        assert_eq!(r.outcome, StepOutcome::NoDetection, "frame {k}");
    }
    assert!(!tr.has_track());
    assert_eq!(tr.camera_counters(0).unwrap().other_class, 2);
    assert_eq!(tr.camera_counters(0).unwrap().empty, 2);
    let mut with_birds = Tracker::new(FilterConfig {
        fused_classes: vec![Uav, Bird, Unknown],
        ..FilterConfig::default()
    })
    .unwrap();
    with_birds.process(&birds_only(0, 0, T0)).unwrap();
    let r = with_birds
        .process(&birds_only(1, 0, T0 + 10_000_000))
        .unwrap();
    assert_eq!(r.outcome, StepOutcome::Initialised);

    // The bird sits where the track predicts the drone, the drone itself a little off: with
    // birds fused, the bird would be the nearer detection and the one fused.
    let p = Vector3::new(1.0, 1.0, -30.0);
    let near_bird = p;
    let t = T0 + 50_000_000;
    let drone = detection(&cams[2], &(p + Vector3::new(0.3, -0.2, 0.1)), &a);
    let (mut alone, mut mixed) = (
        started(FilterConfig::default(), &p),
        started(FilterConfig::default(), &p),
    );
    let ra = alone
        .process(&observation(2, 1, t, vec![drone.clone()]))
        .unwrap();
    let rm = mixed
        .process(&observation(
            2,
            1,
            t,
            vec![as_class(detection(&cams[2], &near_bird, &a), Bird), drone],
        ))
        .unwrap();
    assert!(
        matches!(ra.outcome, StepOutcome::Fused { detection: 0, .. }),
        "{ra:?}"
    );
    assert!(
        matches!(rm.outcome, StepOutcome::Fused { detection: 1, .. }),
        "{rm:?}"
    );
    assert_eq!(alone.state(), mixed.state());
    assert_eq!(alone.covariance(), mixed.covariance());
    assert_eq!(mixed.camera_counters(2).unwrap().other_class, 1);
    assert_eq!(alone.camera_counters(2).unwrap().other_class, 0);
}
