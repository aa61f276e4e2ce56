//! Simulated cameras: poses (fixed, tracking gimbal, mobile), visibility, noisy detections of
//! the target with image-domain tilt, Markov dropouts and false detections (paper section 5.2).

use crate::markov::EpisodeChain;
use crate::scenario::{CameraConfig, Pointing, Scenario};
use crate::trajectory;
use crate::truth::{Kinematics, TruthSeries};
use nalgebra::{UnitQuaternion, Vector3};
use protocol::angle::wrap_half_pi;
use protocol::files::{ObservationRecord, TruthSample};
use protocol::geometry::{
    bearing_range, los_from_bearing, world_from_cam_from_ypr, CameraModel, CameraPose, FovModel,
};
use protocol::observation::quaternion_to_wxyz;
use protocol::tilt::{image_tilt, thrust_direction};
use protocol::{CameraId, CaptureTime, Detection, Measured, Observation, Seq};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use std::collections::HashMap;

/// Counts of what the simulated cameras produced.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct SimStats {
    /// Frames processed by all cameras.
    pub frames: u64,
    /// Frames in which the target was inside the field of view.
    pub visible: u64,
    /// True detections emitted.
    pub true_detections: u64,
    /// False detections emitted.
    pub false_detections: u64,
}

/// The truth of one camera, for scoring the attitude-error estimates.
#[derive(Debug, Clone, PartialEq)]
pub struct CameraTruth {
    /// Camera id.
    pub id: String,
    /// True attitude error (roll, pitch, yaw; rad).
    pub attitude_error: Vector3<f64>,
    /// Camera position at the start (m).
    pub position: Vector3<f64>,
}

/// Everything a simulation produced.
#[derive(Debug, Clone)]
pub struct SimOutput {
    /// Truth at the scenario's truth rate (what `truth.csv` holds and scoring uses).
    pub truth: TruthSeries,
    /// Observations in arrival order.
    pub records: Vec<ObservationRecord>,
    /// For each observation `(camera, t_capture_ns)`, which detections are false.
    pub false_flags: HashMap<(String, i64), Vec<bool>>,
    /// Per-camera truth.
    pub cameras: Vec<CameraTruth>,
    /// Counts.
    pub stats: SimStats,
}

fn gauss(rng: &mut impl Rng) -> f64 {
    rng.sample(StandardNormal)
}

/// Derives an independent seed for stream `k` of a scenario seed (SplitMix64 step).
pub fn derive_seed(seed: u64, k: u64) -> u64 {
    let mut z = seed
        ^ k.wrapping_mul(0x9E37_79B9_7F4A_7C15)
            .wrapping_add(0xD1B5_4A32_D192_ED03);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// Position of a camera at `t` seconds after the start (looping its path at constant speed).
pub(crate) fn camera_position(cam: &CameraConfig, t: f64) -> Vector3<f64> {
    let start = Vector3::from(cam.position);
    if cam.path.is_empty() {
        return start;
    }
    let mut pts: Vec<Vector3<f64>> = vec![start];
    pts.extend(cam.path.iter().map(|p| Vector3::from(*p)));
    pts.push(start);
    let lengths: Vec<f64> = pts.windows(2).map(|w| (w[1] - w[0]).norm()).collect();
    let total: f64 = lengths.iter().sum();
    if total <= 0.0 {
        return start;
    }
    let mut s = (cam.path_speed_mps * t).rem_euclid(total);
    for (i, len) in lengths.iter().enumerate() {
        if s <= *len && *len > 0.0 {
            return pts[i] + (pts[i + 1] - pts[i]) * (s / len);
        }
        s -= len;
    }
    start
}

fn look_at(from: &Vector3<f64>, to: &Vector3<f64>, roll: f64) -> UnitQuaternion<f64> {
    let d = to - from;
    world_from_cam_from_ypr(d.y.atan2(d.x), (-d.z).atan2(d.x.hypot(d.y)), roll)
}

/// A false detection's image state during one episode.
#[derive(Debug, Clone, Copy)]
struct Distractor {
    u: f64,
    v: f64,
    range: f64,
    roll: f64,
    pitch: f64,
}

/// A camera's frames over the scenario: `(k, t_rel, t_ns)` with `t_rel = phase + k/fps` up
/// to the duration (shared by the simulation and `render`, whose frames must coincide).
pub(crate) fn frame_times<'a>(
    sc: &'a Scenario,
    cam: &'a CameraConfig,
) -> impl Iterator<Item = (u64, f64, i64)> + 'a {
    let dt = 1.0 / cam.frame_rate_hz;
    (0u64..)
        .map(move |k| (k, cam.phase_s + k as f64 * dt))
        .take_while(move |(_, t_rel)| *t_rel <= sc.duration_s)
        .map(move |(k, t_rel)| {
            (
                k,
                t_rel,
                CaptureTime(sc.start_time_ns).plus_seconds(t_rel).ns(),
            )
        })
}

/// A camera's nominal pose frame by frame: its position on its path and its pointing, with
/// the tracking gimbal's first-order lag state (shared by the simulation and `render`).
pub(crate) struct NominalPoses<'a> {
    cam: &'a CameraConfig,
    aim: Option<Vector3<f64>>,
}

impl<'a> NominalPoses<'a> {
    /// A camera whose gimbal has not aimed yet.
    pub(crate) fn new(cam: &'a CameraConfig) -> Self {
        Self { cam, aim: None }
    }

    /// The pose at `t_rel` s after the start, `dt` after the previous call, the target at
    /// `target`.
    pub(crate) fn next(&mut self, t_rel: f64, dt: f64, target: &Vector3<f64>) -> CameraPose {
        let position = camera_position(self.cam, t_rel);
        let roll = self.cam.roll_deg.to_radians();
        let q = match self.cam.pointing {
            Pointing::Fixed => world_from_cam_from_ypr(
                self.cam.yaw_deg.to_radians(),
                self.cam.pitch_deg.to_radians(),
                roll,
            ),
            Pointing::Track => {
                let decay = (-dt / self.cam.gimbal_lag_s).exp();
                let aim = match self.aim {
                    Some(a) => target + (a - target) * decay,
                    None => *target,
                };
                self.aim = Some(aim);
                look_at(&position, &aim, roll)
            }
        };
        CameraPose::new(position, q)
    }
}

struct CameraSim<'a> {
    sc: &'a Scenario,
    cam: &'a CameraConfig,
    model: FovModel,
    att_err: Vector3<f64>,
    rng: ChaCha8Rng,
    loss: EpisodeChain,
    false_chain: EpisodeChain,
    distractor: Option<Distractor>,
    poses: NominalPoses<'a>,
}

impl<'a> CameraSim<'a> {
    fn new(sc: &'a Scenario, index: usize) -> Self {
        let cam = &sc.cameras[index];
        let det = cam.detection.as_ref().unwrap_or(&sc.detection);
        Self {
            sc,
            cam,
            model: FovModel {
                width_px: cam.width_px,
                height_px: cam.height_px,
                fov_x_rad: cam.fov_x_deg.to_radians(),
                fov_y_rad: cam.fov_y_deg.to_radians(),
            },
            att_err: Vector3::from(cam.attitude_error_deg.map(f64::to_radians)),
            rng: ChaCha8Rng::seed_from_u64(derive_seed(sc.seed, 100 + index as u64)),
            loss: EpisodeChain::new(1.0 - det.true_probability, det.mean_loss_frames),
            false_chain: EpisodeChain::new(det.false_probability, det.mean_false_frames),
            distractor: None,
            poses: NominalPoses::new(cam),
        }
    }

    fn nominal_pose(&mut self, t_rel: f64, dt: f64, target: &Vector3<f64>) -> CameraPose {
        self.poses.next(t_rel, dt, target)
    }

    fn measure(
        &mut self,
        az: f64,
        el: f64,
        range: f64,
        roll: f64,
        pitch: f64,
    ) -> Option<Detection> {
        let n = &self.sc.noise;
        let (u, v) = self.model.pixel_from_bearing(az, el)?;
        let (u, v) = (
            u + n.pixel_sigma * gauss(&mut self.rng),
            v + n.pixel_sigma * gauss(&mut self.rng),
        );
        let (az_m, el_m) = self.model.bearing_from_pixel(u, v);
        let (rx, ry) = self.model.rad_per_px();
        let range_frac = n.range_sigma_percent / 100.0;
        let range_m = (range * (1.0 + range_frac * gauss(&mut self.rng))).max(0.1);
        let (sr, sp) = (
            n.roll_sigma_deg.to_radians(),
            n.pitch_sigma_deg.to_radians(),
        );
        let limit = std::f64::consts::FRAC_PI_2 - 1e-6;
        // Roll's noise is drawn before pitch's (the seeded streams depend on the order).
        let roll_m = Measured::new(wrap_half_pi(roll + sr * gauss(&mut self.rng)), sr);
        let pitch_m = Measured::new((pitch + sp * gauss(&mut self.rng)).clamp(-limit, limit), sp);
        Some(Detection {
            az: Measured::new(az_m, n.pixel_sigma * rx),
            el: Measured::new(el_m.clamp(-limit, limit), n.pixel_sigma * ry),
            range: self
                .cam
                .range
                .then(|| Measured::new(range_m, range_frac * range_m)),
            roll: Some(roll_m),
            pitch: self.cam.pitch_sign_known.then_some(pitch_m),
            // A detector that cannot tell the pitch's sign reports its magnitude only.
            pitch_abs: (!self.cam.pitch_sign_known).then(|| Measured::new(pitch_m.value.abs(), sp)),
            confidence: 0.9,
            class: protocol::ObjectClass::Uav,
        })
    }

    fn draw_distractor(
        &mut self,
        target_bearing: Option<(f64, f64)>,
        target_range: f64,
    ) -> Option<Distractor> {
        let (w, h) = self.model.image_size();
        for _ in 0..50 {
            let u = self.rng.random_range(0.0..w);
            let v = self.rng.random_range(0.0..h);
            if self.far_from_target(u, v, target_bearing) {
                return Some(Distractor {
                    u,
                    v,
                    range: target_range * self.rng.random_range(0.5..1.5),
                    roll: wrap_half_pi(20f64.to_radians() * gauss(&mut self.rng)),
                    pitch: 10f64.to_radians() * gauss(&mut self.rng),
                });
            }
        }
        None
    }

    fn far_from_target(&self, u: f64, v: f64, target_bearing: Option<(f64, f64)>) -> bool {
        let Some((taz, tel)) = target_bearing else {
            return true;
        };
        let (az, el) = self.model.bearing_from_pixel(u, v);
        let sep = los_from_bearing(az, el).angle(&los_from_bearing(taz, tel));
        let det = self.cam.detection.as_ref().unwrap_or(&self.sc.detection);
        sep >= det.min_false_separation_deg.to_radians()
    }

    /// One frame: the observation and which of its detections are false.
    fn frame(
        &mut self,
        k: u64,
        t_rel: f64,
        dt: f64,
        truth: &Kinematics,
        stats: &mut SimStats,
    ) -> (Observation, Vec<bool>) {
        let nominal = self.nominal_pose(t_rel, dt, &truth.p);
        let pose = nominal.with_attitude_error(&self.att_err);
        let p_cam = pose.cam_from_world(&truth.p);
        let b = bearing_range(&p_cam);
        let pixel = self.model.pixel_from_bearing(b.az, b.el);
        let visible = p_cam.x > 1.0 && pixel.is_some_and(|(u, v)| self.model.in_image(u, v));
        stats.frames += 1;
        stats.visible += u64::from(visible);
        let lost = self.loss.step(&mut self.rng);
        let was_false = self.false_chain.in_episode();
        let is_false = self.false_chain.step(&mut self.rng);
        let mut detections: Vec<(Detection, bool)> = Vec::new();
        if visible && !lost {
            let n_cam = pose.dir_cam_from_world(&thrust_direction(
                &truth.a,
                &truth.v,
                self.sc.tilt_truth.drag_per_s,
            ));
            let tilt = image_tilt(&n_cam, &p_cam);
            let bias = self.cam.tilt_bias_deg.map(f64::to_radians);
            if let Some(d) = self.measure(
                b.az,
                b.el,
                b.range,
                tilt.roll + bias[0],
                tilt.pitch + bias[1],
            ) {
                detections.push((d, false));
            }
        }
        let target_bearing = visible.then_some((b.az, b.el));
        if is_false {
            if !was_false || self.distractor.is_none() {
                self.distractor = self.draw_distractor(target_bearing, b.range.max(10.0));
            }
            if let Some(mut d) = self.distractor {
                let (w, h) = self.model.image_size();
                d.u = (d.u + 2.0 * gauss(&mut self.rng)).clamp(0.0, w - 1.0);
                d.v = (d.v + 2.0 * gauss(&mut self.rng)).clamp(0.0, h - 1.0);
                self.distractor = Some(d);
                if self.far_from_target(d.u, d.v, target_bearing) {
                    let (az, el) = self.model.bearing_from_pixel(d.u, d.v);
                    if let Some(mut det) = self.measure(az, el, d.range, d.roll, d.pitch) {
                        det.confidence = 0.6;
                        detections.push((det, true));
                    }
                }
            }
        } else {
            self.distractor = None;
        }
        if detections.len() == 2 && self.rng.random::<bool>() {
            detections.swap(0, 1);
        }
        for (_, f) in &detections {
            if *f {
                stats.false_detections += 1;
            } else {
                stats.true_detections += 1;
            }
        }
        let t_capture = CaptureTime(self.sc.start_time_ns).plus_seconds(t_rel);
        let flags = detections.iter().map(|(_, f)| *f).collect();
        let obs = Observation {
            camera: CameraId::new(self.cam.id.clone()),
            seq: Seq(k),
            t_capture,
            cam_position: nominal.position.into(),
            world_from_cam: quaternion_to_wxyz(&nominal.world_from_cam),
            detections: detections.into_iter().map(|(d, _)| d).collect(),
        };
        (obs, flags)
    }
}

/// Decimates a fine truth series to `rate_hz`.
pub(crate) fn decimate(
    fine: &TruthSeries,
    t0_ns: i64,
    duration_s: f64,
    rate_hz: f64,
) -> TruthSeries {
    let n = (duration_s * rate_hz).floor() as i64;
    let samples: Vec<TruthSample> = (0..=n)
        .filter_map(|k| {
            let t_ns = t0_ns + (k as f64 * 1e9 / rate_hz).round() as i64;
            fine.at(t_ns).map(|kin| TruthSample {
                t_ns,
                p: kin.p.into(),
                v: kin.v.into(),
                a: kin.a.into(),
            })
        })
        .collect();
    TruthSeries::new(samples)
}

/// Runs a scenario's cameras over its trajectory. `progress` is called with the number of
/// frames done after each camera second.
pub fn simulate(sc: &Scenario, mut progress: impl FnMut(u64)) -> SimOutput {
    let mut rng = ChaCha8Rng::seed_from_u64(derive_seed(sc.seed, 1));
    let fine = trajectory::generate(&sc.trajectory, sc.start_time_ns, sc.duration_s, &mut rng);
    let mut stats = SimStats::default();
    let mut all: Vec<(i64, usize, ObservationRecord)> = Vec::new();
    let mut false_flags = HashMap::new();
    let mut cameras = Vec::new();
    let mut done = 0u64;
    for (i, cam) in sc.cameras.iter().enumerate() {
        let mut sim = CameraSim::new(sc, i);
        cameras.push(CameraTruth {
            id: cam.id.clone(),
            attitude_error: sim.att_err,
            position: camera_position(cam, 0.0),
        });
        let dt = 1.0 / cam.frame_rate_hz;
        for (k, t_rel, t_ns) in frame_times(sc, cam) {
            let Some(kin) = fine.at(t_ns) else { break };
            let (obs, flags) = sim.frame(k, t_rel, dt, &kin, &mut stats);
            false_flags.insert((cam.id.clone(), t_ns), flags);
            let t_arrival_ns = obs.t_capture.plus_seconds(sc.latency_s).ns();
            all.push((
                t_arrival_ns,
                i,
                ObservationRecord {
                    t_arrival_ns,
                    observation: obs,
                },
            ));
            done += 1;
            if done.is_multiple_of(1000) {
                progress(done);
            }
        }
    }
    progress(done);
    all.sort_by_key(|(t, i, r)| (*t, *i, r.observation.seq));
    SimOutput {
        truth: decimate(&fine, sc.start_time_ns, sc.duration_s, sc.truth_rate_hz),
        records: all.into_iter().map(|(_, _, r)| r).collect(),
        false_flags,
        cameras,
        stats,
    }
}
