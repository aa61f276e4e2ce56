//! Roll-back and replay: any arrival order within the horizon gives exactly the estimates of
//! the capture-ordered run, nested late arrivals included; late and duplicate observations are
//! counted.

use fusion_center::history::{History, Ingest};
use fusion_center::{FilterConfig, Tracker};
use nalgebra::Vector3;
use protocol::geometry::{bearing_range, world_from_cam_from_ypr, CameraPose};
use protocol::observation::quaternion_to_wxyz;
use protocol::tilt::{image_tilt, thrust_direction};
use protocol::{CameraId, CaptureTime, Detection, Measured, Observation, Seq};
use rand::{Rng, SeedableRng};

const T0: i64 = 1_800_000_000_000_000_000;

/// Three cameras at 30 Hz (phase-shifted) watching a target on a circle, with noise, a few
/// empty frames and a distractor now and then.
fn observations(n_frames: u64, seed: u64) -> Vec<Observation> {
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

fn sorted_run(obs: &[Observation]) -> Tracker {
    let mut sorted: Vec<&Observation> = obs.iter().collect();
    sorted.sort_by_key(|o| (o.t_capture, o.camera.clone(), o.seq));
    let mut tr = Tracker::new(FilterConfig::default()).unwrap();
    for o in sorted {
        let _ = tr.process(o);
    }
    tr
}

fn assert_same(a: &Tracker, b: &Tracker, what: &str) {
    assert_eq!(a.time(), b.time(), "{what}: time");
    assert_eq!(a.state().len(), b.state().len(), "{what}: dimension");
    let dx = (a.state() - b.state()).abs().max();
    let dp = (a.covariance() - b.covariance()).abs().max();
    assert!(
        dx <= 1e-9 && dp <= 1e-9,
        "{what}: state differs by {dx}, covariance by {dp}"
    );
}

/// Arrival order: capture time plus a random delay; `late` of the messages get 0.3–0.8 s more.
fn arrival_order(
    obs: &[Observation],
    rng: &mut impl Rng,
    max_delay: f64,
    late: f64,
) -> Vec<Observation> {
    let mut timed: Vec<(i64, usize)> = obs
        .iter()
        .enumerate()
        .map(|(i, o)| {
            let mut d = rng.random_range(0.0..max_delay);
            if rng.random::<f64>() < late {
                d += rng.random_range(0.3..0.8);
            }
            (o.t_capture.ns() + (d * 1e9) as i64, i)
        })
        .collect();
    timed.sort();
    timed.into_iter().map(|(_, i)| obs[i].clone()).collect()
}

#[test]
fn random_shuffles_within_the_horizon_equal_the_sorted_run() {
    let obs = observations(150, 1);
    for seed in 0..6u64 {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(100 + seed);
        let arrival = arrival_order(&obs, &mut rng, 0.2, 0.1);
        let mut h = History::new(
            Tracker::new(FilterConfig::default()).unwrap(),
            2.0,
            1 + seed as usize * 3,
        );
        let mut pushed = Vec::new();
        for (i, o) in arrival.into_iter().enumerate() {
            pushed.push(o.clone());
            let r = h.push(o);
            assert!(
                !matches!(r, Ingest::TooLate | Ingest::Duplicate),
                "push {i}: {r:?}"
            );
            // Every prefix of the arrival order: the tracker equals the sorted run of what
            // arrived so far (late arrivals nested inside earlier roll-backs included).
            if i % 97 == 0 {
                assert_same(
                    h.tracker(),
                    &sorted_run(&pushed),
                    &format!("seed {seed}, after {i} arrivals"),
                );
            }
        }
        assert_same(
            h.tracker(),
            &sorted_run(&obs),
            &format!("seed {seed}, final"),
        );
        assert!(h.counters().rollbacks > 10, "the shuffle caused roll-backs");
        let b = h.buckets();
        assert_eq!(b.iter().sum::<u64>(), obs.len() as u64, "accounting");
    }
}

#[test]
fn late_beyond_the_horizon_and_duplicates_are_counted() {
    let obs = observations(120, 2);
    let mut h = History::new(Tracker::new(FilterConfig::default()).unwrap(), 1.0, 10);
    let (late, rest): (Vec<_>, Vec<_>) =
        obs.iter().cloned().enumerate().partition(|(i, _)| *i == 30);
    for (_, o) in &rest {
        assert!(matches!(h.push(o.clone()), Ingest::Applied(_)));
    }
    assert_eq!(h.push(late[0].1.clone()), Ingest::TooLate);
    assert_eq!(h.push(rest[rest.len() - 1].1.clone()), Ingest::Duplicate);
    assert_eq!(h.push(rest[rest.len() - 10].1.clone()), Ingest::Duplicate);
    let c = h.counters();
    assert_eq!((c.too_late, c.duplicates), (1, 2));
    assert_eq!(h.buckets().iter().sum::<u64>(), rest.len() as u64);
    // The window stays bounded: about 1 s of observations (90/s) and a few checkpoints.
    assert!(
        h.len() < 130 && h.checkpoints() < 15,
        "{} entries, {} checkpoints",
        h.len(),
        h.checkpoints()
    );
}
