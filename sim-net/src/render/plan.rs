//! Per-frame geometry of one rendered camera: capture times, nominal and true poses, where the
//! target projects, how large it is and how it is tilted. Everything here follows
//! `simulate()` exactly (same trajectory stream, same frame times, same poses); only the image
//! size is the render's.

use super::imu::{imu_samples, ImuSample};
use crate::scenario::{LensConfig, Scenario};
use crate::simulate::{decimate, derive_seed, frame_times, NominalPoses};
use crate::trajectory;
use crate::truth::TruthSeries;
use nalgebra::{Matrix2, Vector3};
use protocol::angle::wrap_half_pi;
use protocol::geometry::{bearing_range, CameraPose, FovModel, Lens, PinholeModel};
use protocol::tilt::{image_tilt, los_basis, thrust_direction};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// A capture-time window, relative to the scenario start, in which the target is hidden.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Occlusion {
    /// Start of the window (s after the scenario start, inclusive).
    pub start_s: f64,
    /// End of the window (s after the scenario start, exclusive).
    pub end_s: f64,
}

impl Occlusion {
    /// Whether a capture time `t_rel` (s after the scenario start) lies in the window.
    pub fn contains(&self, t_rel: f64) -> bool {
        (self.start_s..self.end_s).contains(&t_rel)
    }
}

impl std::str::FromStr for Occlusion {
    type Err = String;

    /// Parses `START_S:END_S`, e.g. `12.0:14.0`.
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let (a, b) = s
            .split_once(':')
            .ok_or_else(|| format!("`{s}`: expected START_S:END_S, e.g. 12.0:14.0"))?;
        let parse = |x: &str| {
            x.trim()
                .parse::<f64>()
                .map_err(|e| format!("`{s}`: `{x}` is not a number ({e})"))
        };
        let (start_s, end_s) = (parse(a)?, parse(b)?);
        if !(start_s.is_finite() && end_s.is_finite() && start_s < end_s) {
            return Err(format!("`{s}`: need finite START_S < END_S"));
        }
        Ok(Self { start_s, end_s })
    }
}

/// The geometric truth of one frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FrameTruth {
    /// Frame index (the camera's sequence number in `simulate()`).
    pub frame: u64,
    /// Capture time (ns since the epoch).
    pub t_ns: i64,
    /// Capture time relative to the scenario start (s).
    pub t_rel: f64,
    /// Nominal camera pose (what observations carry; no attitude error).
    pub nominal: CameraPose,
    /// True camera pose (nominal with the scenario's attitude error), used for projecting.
    pub true_pose: CameraPose,
    /// Target in the true camera frame (m).
    pub p_cam: Vector3<f64>,
    /// Azimuth of the target in the true camera frame (rad).
    pub az: f64,
    /// Elevation of the target in the true camera frame (rad).
    pub el: f64,
    /// Range to the target (m).
    pub range: f64,
    /// Projected centre `(u, v)` (px); `None` when the bearing cannot be imaged.
    pub pixel: Option<(f64, f64)>,
    /// Apparent span of the target (px at the image centre's scale: the span in the
    /// line-of-sight plane).
    pub span_px: f64,
    /// The lens's local map at the target, from line-of-sight-plane offsets (centre px; x along
    /// `e_r`, y along `−e_u`) to image pixels: the identity on the axis of a square-pixel lens.
    /// The drone is drawn through it, so its pixel box is what this lens would image.
    pub pixel_from_plane: Matrix2<f64>,
    /// Image roll of the thrust (rad, `[-π, π)`; the box angle in the line-of-sight plane is
    /// this modulo π; in pixels it is turned by `pixel_from_plane`).
    pub roll: f64,
    /// Image pitch of the thrust (rad, signed).
    pub pitch: f64,
    /// In front of the camera (more than 1 m along the optical axis, as `simulate()` requires).
    pub in_front: bool,
    /// Inside an `--occlude` window.
    pub occluded: bool,
    /// In front, centre inside the image and not occluded.
    pub visible: bool,
}

impl FrameTruth {
    /// The box angle in the line-of-sight plane: the image roll modulo π, in `[-π/2, π/2)`.
    pub fn box_angle(&self) -> f64 {
        wrap_half_pi(self.roll)
    }

    /// Whether the drone is drawn in this frame (it may be drawn partly outside the image).
    pub fn drawn(&self) -> bool {
        self.in_front && !self.occluded && self.pixel.is_some() && self.span_px.is_finite()
    }
}

/// Everything needed to render one camera.
#[derive(Debug, Clone)]
pub struct CameraPlan {
    /// Index of the camera in the scenario.
    pub index: usize,
    /// The render's lens (the scenario camera's over the render size).
    pub lens: Lens,
    /// Frame rate (Hz).
    pub fps: f64,
    /// Per-frame truth, in capture order.
    pub frames: Vec<FrameTruth>,
    /// The scenario's target truth at its truth rate (as `sim-net run` writes `truth.csv`).
    pub truth: TruthSeries,
    /// The gimbal and UAV attitude logs of the flight (see `render::imu`).
    pub imu: Vec<ImuSample>,
}

/// The lens scenario camera `cam` is rendered through at `width`×`height`: its FOV-linear map,
/// or a pinhole with square pixels whose focal length gives `fov_x_deg` across the width
/// (principal point at the image centre) and the camera's distortion.
pub fn render_lens(cam: &crate::scenario::CameraConfig, width: u32, height: u32) -> Lens {
    let (w, h) = (f64::from(width), f64::from(height));
    match &cam.lens {
        LensConfig::Fov => Lens::Fov(FovModel {
            width_px: w,
            height_px: h,
            fov_x_rad: cam.fov_x_deg.to_radians(),
            fov_y_rad: cam.fov_y_deg.to_radians(),
        }),
        LensConfig::Pinhole { distortion } => {
            let f = 0.5 * w / (0.5 * cam.fov_x_deg.to_radians()).tan();
            let model = PinholeModel {
                fx: f,
                fy: f,
                cx: 0.5 * w,
                cy: 0.5 * h,
                width_px: w,
                height_px: h,
            };
            Lens::pinhole(model, *distortion)
        }
    }
}

/// The lens's local map from line-of-sight-plane offsets at `p_cam` (centre px; x along `e_r`,
/// y along `−e_u`) to pixels, by central differences of [`Lens::pixel`]; `None` where the
/// neighbourhood does not image.
pub fn pixel_from_plane(lens: &Lens, p_cam: &Vector3<f64>) -> Option<Matrix2<f64>> {
    let basis = los_basis(p_cam);
    let eps = 1e-4;
    let scale = eps * lens.px_per_rad();
    let column = |dir: Vector3<f64>| -> Option<(f64, f64)> {
        let (u1, v1) = lens.pixel(&(basis.l + dir * eps))?;
        let (u0, v0) = lens.pixel(&(basis.l - dir * eps))?;
        Some(((u1 - u0) / (2.0 * scale), (v1 - v0) / (2.0 * scale)))
    };
    let (a, b) = column(basis.e_r)?;
    let (c, d) = column(-basis.e_u)?;
    let m = Matrix2::new(a, c, b, d);
    m.iter().all(|x| x.is_finite()).then_some(m)
}

/// Computes the per-frame truth of camera `index` of `sc` imaged at `width`×`height` pixels.
pub fn plan_camera(
    sc: &Scenario,
    index: usize,
    width: u32,
    height: u32,
    span_m: f64,
    occlusions: &[Occlusion],
) -> CameraPlan {
    let cam = &sc.cameras[index];
    let lens = render_lens(cam, width, height);
    let scale = lens.px_per_rad();
    // The trajectory stream and its use are those of `simulate()`.
    let mut rng = ChaCha8Rng::seed_from_u64(derive_seed(sc.seed, 1));
    let fine = trajectory::generate(&sc.trajectory, sc.start_time_ns, sc.duration_s, &mut rng);
    let att_err = Vector3::from(cam.attitude_error_deg.map(f64::to_radians));
    let mut poses = NominalPoses::new(cam);
    let dt = 1.0 / cam.frame_rate_hz;
    let mut frames = Vec::new();
    for (k, t_rel, t_ns) in frame_times(sc, cam) {
        let Some(kin) = fine.at(t_ns) else { break };
        let nominal = poses.next(t_rel, dt, &kin.p);
        let true_pose = nominal.with_attitude_error(&att_err);
        let p_cam = true_pose.cam_from_world(&kin.p);
        let b = bearing_range(&p_cam);
        let in_front = p_cam.x > 1.0;
        let pixel = in_front.then(|| lens.pixel(&p_cam)).flatten();
        let pixel_from_plane = in_front
            .then(|| pixel_from_plane(&lens, &p_cam))
            .flatten()
            .unwrap_or_else(Matrix2::identity);
        let n_cam = true_pose.dir_cam_from_world(&thrust_direction(
            &kin.a,
            &kin.v,
            sc.tilt_truth.drag_per_s,
        ));
        let tilt = image_tilt(&n_cam, &p_cam);
        let occluded = occlusions.iter().any(|o| o.contains(t_rel));
        let visible = in_front && !occluded && pixel.is_some_and(|(u, v)| lens.in_image(u, v));
        frames.push(FrameTruth {
            frame: k,
            t_ns,
            t_rel,
            nominal,
            true_pose,
            p_cam,
            az: b.az,
            el: b.el,
            range: b.range,
            pixel,
            span_px: span_m * scale / b.range,
            pixel_from_plane,
            roll: tilt.roll,
            pitch: tilt.pitch,
            in_front,
            occluded,
            visible,
        });
    }
    CameraPlan {
        index,
        lens,
        fps: cam.frame_rate_hz,
        imu: imu_samples(&frames, &fine, sc.tilt_truth.drag_per_s),
        frames,
        truth: decimate(&fine, sc.start_time_ns, sc.duration_s, sc.truth_rate_hz),
    }
}
