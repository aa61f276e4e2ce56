//! The simulated 3-camera scenes of the multi-target tracker's tests: cameras ~100 m out at
//! 30 Hz each (staggered), seeded noise, optional camera attitude errors.

use super::super::*;
use protocol::geometry::{bearing_range, world_from_cam_from_ypr, CameraPose};
use protocol::{Detection, Measured, ObjectClass, Seq};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

pub(super) const T0: i64 = 1_800_000_000_000_000_000;
/// Spacing of the frames of all cameras together: three cameras at 30 Hz, staggered.
pub(super) const FRAME_NS: i64 = 11_111_111;
pub(super) const SIGMA_ANGLE: f64 = 1e-3;
pub(super) const SIGMA_RANGE: f64 = 2.0;
pub(super) const UAV: ObjectClass = ObjectClass::Uav;

pub(super) type Scene = Vec<(Vector3<f64>, ObjectClass)>;

/// Nominal pose of camera `cam` (0..3), ~100 m out, looking at a point 30 m up in the middle.
pub(super) fn nominal_pose(cam: usize) -> CameraPose {
    let c: Vector3<f64> = [
        Vector3::new(-100.0, 0.0, -1.0),
        Vector3::new(0.0, -100.0, -1.0),
        Vector3::new(80.0, 60.0, -1.0),
    ][cam];
    let d = Vector3::new(0.0, 0.0, -30.0) - c;
    let (yaw, pitch) = (d.y.atan2(d.x), (-d.z).atan2(d.x.hypot(d.y)));
    CameraPose::new(c, world_from_cam_from_ypr(yaw, pitch, 0.0))
}

/// Frame `k` is camera `k % 3`'s, at `t_of(k)` s after `T0`: the cameras report in turn.
pub(super) fn cam_of(k: usize) -> usize {
    k % 3
}
pub(super) fn t_of(k: usize) -> f64 {
    k as f64 * FRAME_NS as f64 * 1e-9
}
pub(super) fn frames_for(seconds: f64) -> usize {
    (seconds * 1e9 / FRAME_NS as f64).round() as usize
}

/// Simulated detections with seeded noise, from cameras whose true attitude differs from the
/// nominal pose the observation carries by `attitude[cam]`.
pub(super) struct Sim {
    with_range: bool,
    pub(super) attitude: [Vector3<f64>; 3],
    rng: ChaCha8Rng,
}

impl Sim {
    pub(super) fn new(with_range: bool, seed: u64) -> Self {
        let (attitude, rng) = ([Vector3::zeros(); 3], ChaCha8Rng::seed_from_u64(seed));
        Self {
            with_range,
            attitude,
            rng,
        }
    }

    /// Frame `k` with one detection per `(point, class)`, in that order.
    pub(super) fn frame(&mut self, k: usize, scene: &[(Vector3<f64>, ObjectClass)]) -> Observation {
        let cam = cam_of(k);
        let nominal = nominal_pose(cam);
        let truth = nominal.with_attitude_error(&self.attitude[cam]);
        let angle = Normal::new(0.0, SIGMA_ANGLE).unwrap();
        let range = Normal::new(0.0, SIGMA_RANGE).unwrap();
        let mut detections = Vec::new();
        for (p, class) in scene {
            let b = bearing_range(&truth.cam_from_world(p));
            let (az, el) = (angle.sample(&mut self.rng), angle.sample(&mut self.rng));
            let r = b.range + range.sample(&mut self.rng);
            detections.push(Detection {
                az: Measured::new(b.az + az, SIGMA_ANGLE),
                el: Measured::new(b.el + el, SIGMA_ANGLE),
                range: self.with_range.then(|| Measured::new(r, SIGMA_RANGE)),
                roll: None,
                pitch: None,
                pitch_abs: None,
                confidence: 0.9,
                class: *class,
            });
        }
        let q = nominal.world_from_cam;
        Observation {
            camera: CameraId::new(format!("cam{cam}")),
            seq: Seq((k / 3) as u64),
            t_capture: CaptureTime(T0 + k as i64 * FRAME_NS),
            cam_position: nominal.position.into(),
            world_from_cam: [q.w, q.i, q.j, q.k],
            detections,
        }
    }

    /// `frames` frames; `scene(k, t)` is what frame `k` (at `t` s) sees.
    pub(super) fn run(
        &mut self,
        frames: usize,
        mut scene: impl FnMut(usize, f64) -> Scene,
    ) -> Vec<Observation> {
        (0..frames)
            .map(|k| self.frame(k, &scene(k, t_of(k))))
            .collect()
    }
}

pub(super) fn uavs(points: &[Vector3<f64>]) -> Scene {
    points.iter().map(|p| (*p, UAV)).collect()
}

pub(super) fn multi(m: MultiConfig) -> MultiTracker {
    MultiTracker::new(FilterConfig::default(), m).expect("valid config")
}

pub(super) fn pos(tr: &Tracker) -> Vector3<f64> {
    Vector3::new(tr.state()[0], tr.state()[1], tr.state()[2])
}

/// `(ID, position)` of every published (confirmed) track.
pub(super) fn confirmed(mt: &MultiTracker) -> Vec<(u32, Vector3<f64>)> {
    let p = |e: &TrackEstimate| Vector3::new(e.state[0], e.state[1], e.state[2]);
    mt.estimates().iter().map(|(id, e)| (*id, p(e))).collect()
}

/// The confirmed track nearest `p`: `(ID, distance)`.
pub(super) fn nearest(mt: &MultiTracker, p: &Vector3<f64>) -> Option<(u32, f64)> {
    let d = confirmed(mt)
        .into_iter()
        .map(|(id, q)| (id, (q - p).norm()));
    d.min_by(|a, b| a.1.total_cmp(&b.1))
}

/// Two targets 40 m apart, flying in opposite directions at 2 m/s, at `t` s.
pub(super) fn separated(t: f64) -> [Vector3<f64>; 2] {
    [
        Vector3::new(-20.0, -10.0 + 2.0 * t, -30.0),
        Vector3::new(20.0, 10.0 - 2.0 * t, -30.0),
    ]
}

pub(super) fn separated_observations() -> Vec<Observation> {
    Sim::new(true, 2).run(frames_for(10.0), |_, t| uavs(&separated(t)))
}
