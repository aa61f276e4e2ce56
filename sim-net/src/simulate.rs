//! Simulated cameras: poses (fixed, tracking gimbal, mobile), visibility, noisy detections of
//! the target with image-domain tilt, Markov dropouts and false detections (paper section 5.2);
//! extra targets (`[[target]]`) are detected with the same model from streams of their own
//! (birds with a random tilt and a drawn class: [`targets::TargetKind::Bird`]).

use crate::markov::EpisodeChain;
use crate::scenario::{CameraConfig, Pointing, Scenario};
use crate::targets;
use crate::trajectory;
use crate::truth::{Kinematics, TruthSeries};
use nalgebra::{UnitQuaternion, Vector3};
use protocol::angle::wrap_half_pi;
use protocol::files::{ObservationRecord, TruthSample};
use protocol::geometry::{
    bearing_range, los_from_bearing, world_from_cam_from_ypr, BearingRange, CameraModel,
    CameraPose, FovModel,
};
use protocol::observation::quaternion_to_wxyz;
use protocol::tilt::{image_tilt, thrust_direction};
use protocol::{CameraId, CaptureTime, Detection, Measured, Observation, Seq};
use rand::seq::SliceRandom;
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
    /// True detections emitted (of every target).
    pub true_detections: u64,
    /// False detections emitted (birds' included).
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
    /// Truth of the extra targets `(id, series)` at the same rate, ids 1, 2, … in scenario
    /// order, each only while the target is in the scene (empty without `[[target]]`).
    pub extra_truth: Vec<(u32, TruthSeries)>,
    /// Observations in arrival order.
    pub records: Vec<ObservationRecord>,
    /// For each observation `(camera, t_capture_ns)`, which detections are false (a bird's
    /// are).
    pub false_flags: HashMap<(String, i64), Vec<bool>>,
    /// For each observation `(camera, t_capture_ns)`, the target each detection is of (0 the
    /// main target, 1, 2, … the extra targets, birds included; `None` a false detection): for
    /// scoring and testing multi-target trackers.
    pub detection_targets: HashMap<(String, i64), Vec<Option<u32>>>,
    /// Ids of the extra targets that are birds, in order (empty without birds).
    pub birds: Vec<u32>,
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

/// What a camera sees of one target in one frame.
struct Sight {
    /// Target position in the (true) camera frame.
    p_cam: Vector3<f64>,
    /// Its bearing and range.
    b: BearingRange,
    /// In front of the camera and inside the image.
    visible: bool,
}

/// A camera's detector: its image model, noise and tilt truth, shared by every target it
/// detects (the main one and the extra ones), drawing from the random stream it is given.
struct Sensor<'a> {
    sc: &'a Scenario,
    cam: &'a CameraConfig,
    model: FovModel,
}

impl Sensor<'_> {
    /// Where the target at `p` lies for the camera at `pose`.
    fn sight(&self, pose: &CameraPose, p: &Vector3<f64>) -> Sight {
        let p_cam = pose.cam_from_world(p);
        let b = bearing_range(&p_cam);
        let pixel = self.model.pixel_from_bearing(b.az, b.el);
        let visible = p_cam.x > 1.0 && pixel.is_some_and(|(u, v)| self.model.in_image(u, v));
        Sight { p_cam, b, visible }
    }

    /// A noisy detection of a visible target: its bearing, range and image tilt (with the
    /// camera's detector bias).
    fn detect(
        &self,
        rng: &mut impl Rng,
        pose: &CameraPose,
        sight: &Sight,
        truth: &Kinematics,
    ) -> Option<Detection> {
        let n_cam = pose.dir_cam_from_world(&thrust_direction(
            &truth.a,
            &truth.v,
            self.sc.tilt_truth.drag_per_s,
        ));
        let tilt = image_tilt(&n_cam, &sight.p_cam);
        let bias = self.cam.tilt_bias_deg.map(f64::to_radians);
        let b = &sight.b;
        self.measure(
            rng,
            b.az,
            b.el,
            b.range,
            tilt.roll + bias[0],
            tilt.pitch + bias[1],
        )
    }

    fn measure(
        &self,
        rng: &mut impl Rng,
        az: f64,
        el: f64,
        range: f64,
        roll: f64,
        pitch: f64,
    ) -> Option<Detection> {
        let n = &self.sc.noise;
        let (u, v) = self.model.pixel_from_bearing(az, el)?;
        let (u, v) = (
            u + n.pixel_sigma * gauss(rng),
            v + n.pixel_sigma * gauss(rng),
        );
        let (az_m, el_m) = self.model.bearing_from_pixel(u, v);
        let (rx, ry) = self.model.rad_per_px();
        let range_frac = n.range_sigma_percent / 100.0;
        let range_m = (range * (1.0 + range_frac * gauss(rng))).max(0.1);
        let (sr, sp) = (
            n.roll_sigma_deg.to_radians(),
            n.pitch_sigma_deg.to_radians(),
        );
        let limit = std::f64::consts::FRAC_PI_2 - 1e-6;
        // Roll's noise is drawn before pitch's (the seeded streams depend on the order).
        let roll_m = Measured::new(wrap_half_pi(roll + sr * gauss(rng)), sr);
        let pitch_m = Measured::new((pitch + sp * gauss(rng)).clamp(-limit, limit), sp);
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

    fn far_from_target(&self, u: f64, v: f64, target_bearing: Option<(f64, f64)>) -> bool {
        let Some((taz, tel)) = target_bearing else {
            return true;
        };
        let (az, el) = self.model.bearing_from_pixel(u, v);
        let sep = los_from_bearing(az, el).angle(&los_from_bearing(taz, tel));
        let det = self.cam.detection.as_ref().unwrap_or(&self.sc.detection);
        sep >= det.min_false_separation_deg.to_radians()
    }
}

/// One camera's detection of one extra target: its own random stream and loss chain.
struct ExtraChannel {
    rng: ChaCha8Rng,
    loss: EpisodeChain,
    /// A bird's `bird_confusion`; `None` for a UAV.
    bird: Option<f64>,
}

struct CameraSim<'a> {
    sensor: Sensor<'a>,
    att_err: Vector3<f64>,
    rng: ChaCha8Rng,
    loss: EpisodeChain,
    false_chain: EpisodeChain,
    distractor: Option<Distractor>,
    poses: NominalPoses<'a>,
    /// One per extra target, in target order.
    extra: Vec<ExtraChannel>,
    /// Shuffles a frame's detections; only with extra targets.
    shuffle: Option<ChaCha8Rng>,
}

impl<'a> CameraSim<'a> {
    fn new(sc: &'a Scenario, index: usize) -> Self {
        let cam = &sc.cameras[index];
        let det = cam.detection.as_ref().unwrap_or(&sc.detection);
        let extra = sc
            .extra_targets
            .iter()
            .zip(1u32..)
            .map(|(t, id)| ExtraChannel {
                rng: ChaCha8Rng::seed_from_u64(derive_seed(
                    targets::target_seed(sc.seed, id, t),
                    targets::CAMERA_STREAM_BASE + index as u64,
                )),
                loss: EpisodeChain::new(1.0 - det.true_probability, det.mean_loss_frames),
                bird: (t.kind == targets::TargetKind::Bird).then_some(t.bird_confusion),
            })
            .collect();
        let shuffle = (!sc.extra_targets.is_empty()).then(|| {
            ChaCha8Rng::seed_from_u64(derive_seed(
                sc.seed,
                targets::SHUFFLE_STREAM_BASE + index as u64,
            ))
        });
        Self {
            sensor: Sensor {
                sc,
                cam,
                model: FovModel {
                    width_px: cam.width_px,
                    height_px: cam.height_px,
                    fov_x_rad: cam.fov_x_deg.to_radians(),
                    fov_y_rad: cam.fov_y_deg.to_radians(),
                },
            },
            att_err: Vector3::from(cam.attitude_error_deg.map(f64::to_radians)),
            rng: ChaCha8Rng::seed_from_u64(derive_seed(sc.seed, 100 + index as u64)),
            loss: EpisodeChain::new(1.0 - det.true_probability, det.mean_loss_frames),
            false_chain: EpisodeChain::new(det.false_probability, det.mean_false_frames),
            distractor: None,
            poses: NominalPoses::new(cam),
            extra,
            shuffle,
        }
    }

    fn nominal_pose(&mut self, t_rel: f64, dt: f64, target: &Vector3<f64>) -> CameraPose {
        self.poses.next(t_rel, dt, target)
    }

    fn draw_distractor(
        &mut self,
        target_bearing: Option<(f64, f64)>,
        target_range: f64,
    ) -> Option<Distractor> {
        let (w, h) = self.sensor.model.image_size();
        for _ in 0..50 {
            let u = self.rng.random_range(0.0..w);
            let v = self.rng.random_range(0.0..h);
            if self.sensor.far_from_target(u, v, target_bearing) {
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

    /// One frame: the observation and, for each of its detections, the target it is of
    /// (`None` for a false one). `extras` holds the extra targets' kinematics, `None` where
    /// one is not in the scene.
    fn frame(
        &mut self,
        k: u64,
        t_rel: f64,
        dt: f64,
        truth: &Kinematics,
        extras: &[Option<Kinematics>],
        stats: &mut SimStats,
    ) -> (Observation, Vec<Option<u32>>) {
        let nominal = self.nominal_pose(t_rel, dt, &truth.p);
        let pose = nominal.with_attitude_error(&self.att_err);
        let sight = self.sensor.sight(&pose, &truth.p);
        let (visible, b) = (sight.visible, sight.b);
        stats.frames += 1;
        stats.visible += u64::from(visible);
        let lost = self.loss.step(&mut self.rng);
        let was_false = self.false_chain.in_episode();
        let is_false = self.false_chain.step(&mut self.rng);
        let mut detections: Vec<(Detection, Option<u32>)> = Vec::new();
        if visible && !lost {
            if let Some(d) = self.sensor.detect(&mut self.rng, &pose, &sight, truth) {
                detections.push((d, Some(0)));
            }
        }
        let target_bearing = visible.then_some((b.az, b.el));
        if is_false {
            if !was_false || self.distractor.is_none() {
                self.distractor = self.draw_distractor(target_bearing, b.range.max(10.0));
            }
            if let Some(mut d) = self.distractor {
                let (w, h) = self.sensor.model.image_size();
                d.u = (d.u + 2.0 * gauss(&mut self.rng)).clamp(0.0, w - 1.0);
                d.v = (d.v + 2.0 * gauss(&mut self.rng)).clamp(0.0, h - 1.0);
                self.distractor = Some(d);
                if self.sensor.far_from_target(d.u, d.v, target_bearing) {
                    let (az, el) = self.sensor.model.bearing_from_pixel(d.u, d.v);
                    if let Some(mut det) =
                        self.sensor
                            .measure(&mut self.rng, az, el, d.range, d.roll, d.pitch)
                    {
                        det.confidence = 0.6;
                        detections.push((det, None));
                    }
                }
            }
        } else {
            self.distractor = None;
        }
        if detections.len() == 2 && self.rng.random::<bool>() {
            detections.swap(0, 1);
        }
        for ((ch, kin), id) in self.extra.iter_mut().zip(extras).zip(1u32..) {
            // The loss chain runs every frame, as the main target's does.
            let lost = ch.loss.step(&mut ch.rng);
            let Some(kin) = kin else { continue };
            let sight = self.sensor.sight(&pose, &kin.p);
            if !sight.visible || lost {
                continue;
            }
            let d = match ch.bird {
                None => self.sensor.detect(&mut ch.rng, &pose, &sight, kin),
                Some(confusion) => {
                    let ((roll, pitch), b) = (targets::bird_tilt(&mut ch.rng), &sight.b);
                    let d = self
                        .sensor
                        .measure(&mut ch.rng, b.az, b.el, b.range, roll, pitch);
                    d.map(|d| Detection {
                        class: targets::bird_class(&mut ch.rng, confusion),
                        ..d
                    })
                }
            };
            if let Some(d) = d {
                detections.push((d, Some(id)));
            }
        }
        if let Some(rng) = self.shuffle.as_mut() {
            detections.shuffle(rng);
        }
        for (_, f) in &detections {
            if f.is_none_or(|id| targets::is_bird(self.sensor.sc, id)) {
                stats.false_detections += 1;
            } else {
                stats.true_detections += 1;
            }
        }
        let t_capture = CaptureTime(self.sensor.sc.start_time_ns).plus_seconds(t_rel);
        let labels = detections.iter().map(|(_, f)| *f).collect();
        let obs = Observation {
            camera: CameraId::new(self.sensor.cam.id.clone()),
            seq: Seq(k),
            t_capture,
            cam_position: nominal.position.into(),
            world_from_cam: quaternion_to_wxyz(&nominal.world_from_cam),
            detections: detections.into_iter().map(|(d, _)| d).collect(),
        };
        (obs, labels)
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
    let extra_fine: Vec<TruthSeries> = sc
        .extra_targets
        .iter()
        .zip(1u32..)
        .map(|(t, id)| targets::fine_truth(sc, id, t))
        .collect();
    let mut stats = SimStats::default();
    let mut all: Vec<(i64, usize, ObservationRecord)> = Vec::new();
    let mut false_flags = HashMap::new();
    let mut detection_targets = HashMap::new();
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
            let extras: Vec<Option<Kinematics>> = extra_fine.iter().map(|f| f.at(t_ns)).collect();
            let (obs, labels) = sim.frame(k, t_rel, dt, &kin, &extras, &mut stats);
            let flags = labels
                .iter()
                .map(|l| l.is_none_or(|id| targets::is_bird(sc, id)))
                .collect();
            false_flags.insert((cam.id.clone(), t_ns), flags);
            detection_targets.insert((cam.id.clone(), t_ns), labels);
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
    let truth_at_rate =
        |f: &TruthSeries| decimate(f, sc.start_time_ns, sc.duration_s, sc.truth_rate_hz);
    SimOutput {
        truth: truth_at_rate(&fine),
        extra_truth: extra_fine
            .iter()
            .zip(1u32..)
            .map(|(f, id)| (id, truth_at_rate(f)))
            .collect(),
        records: all.into_iter().map(|(_, _, r)| r).collect(),
        false_flags,
        detection_targets,
        birds: (1u32..)
            .take(sc.extra_targets.len())
            .filter(|id| targets::is_bird(sc, *id))
            .collect(),
        cameras,
        stats,
    }
}
