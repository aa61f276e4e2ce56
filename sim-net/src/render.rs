//! `sim-net render`: what one camera of a scenario sees, as an MJPG video plus its truth, for
//! the camera-side detector (edge-node) tests.
//!
//! The geometry is `simulate()`'s (same trajectory, frame times and poses; the target is
//! projected through the TRUE pose, nominal plus the scenario's attitude error, through the
//! camera's lens at the render size: the paper's linear FOV model, or a pinhole with OpenCV's
//! distortion (`lens = { kind = "pinhole", distortion = [...] }` in the scenario camera)). The
//! picture is a seeded sky with clouds, bird distractors, the drone silhouette of the labeling
//! model drawn in the line-of-sight plane and imaged through the lens's local map, and pixel
//! noise.
//!
//! Files written to the output folder for camera `ID`:
//! - `ID.avi`: MJPG video (OpenCV's built-in encoder), one frame per camera frame;
//! - `ID-truth.csv`: [`FRAME_TRUTH_HEADER`], one row per frame;
//! - `ID-camera.json`: size, rate, time of frame 0, lens (`model.fov` or `model.pinhole`),
//!   NOMINAL pose, drone span;
//! - `ID-pose.csv`: [`POSE_HEADER`], the nominal pose of every frame;
//! - `truth.csv`: the scenario's target truth as `sim-net run` writes it;
//! - `ID-imu.csv` and `Msg_ID.csv`: the gimbal and UAV attitude logs of the flight, in the
//!   generic and the authors' layouts (see [`imu`]), for `edge-node label`.
//!
//! Truth columns: `visible` is 1 when the target is in front (more than 1 m along the optical
//! axis, as in `simulate()`), its centre is inside the image and it is not occluded; `cx, cy`
//! is the lens's image of its direction in the true camera frame (pixel `(i, j)` is centred at
//! `(i, j)`, OpenCV's convention), empty only when it cannot be imaged;
//! `span_px = span_m · px_per_rad / range` (centre px, `Lens::px_per_rad`); `roll_rad` is the box angle in the
//! line-of-sight plane (the image roll modulo π, in `[-π/2, π/2)`: what the edge node measures,
//! not the pixel angle off axis); `pitch_rad` is the signed image pitch and `pitch_abs_rad` its
//! magnitude (what the box shows). The scenario's detector tilt bias is not applied.

mod draw;
pub mod imu;
mod plan;
mod scene;
#[cfg(test)]
mod tests;

pub use draw::{draw_drone, Canvas, DroneShape, NoiseRng};
pub use plan::{pixel_from_plane, plan_camera, render_lens, CameraPlan, FrameTruth, Occlusion};
pub use scene::{Scene, NOISE_SIGMA};

use crate::run::bar;
use crate::scenario::Scenario;
use crate::simulate::derive_seed;
use opencv::core::Size;
use opencv::prelude::*;
use opencv::videoio::{VideoWriter, CAP_OPENCV_MJPEG};
use protocol::files::{CsvWriter, FileError};
use protocol::observation::quaternion_to_wxyz;
use serde::Serialize;
use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::PathBuf;
use std::time::Instant;
use thiserror::Error;

/// Header of `<ID>-truth.csv`.
pub const FRAME_TRUTH_HEADER: &str = "frame,t_ns,visible,cx,cy,span_px,roll_rad,pitch_rad,pitch_abs_rad,range_m,az_rad,el_rad,occluded";

/// Header of `<ID>-pose.csv`.
pub const POSE_HEADER: &str = "t_ns,x,y,z,qw,qx,qy,qz";

/// What to render.
#[derive(Debug, Clone)]
pub struct RenderOptions {
    /// Camera id in the scenario.
    pub camera: String,
    /// Output folder (created).
    pub out: PathBuf,
    /// Image width (px).
    pub width: u32,
    /// Image height (px).
    pub height: u32,
    /// Physical span of the drone (m), the long side of its box.
    pub span_m: f64,
    /// Capture-time windows in which the drone is hidden.
    pub occlusions: Vec<Occlusion>,
    /// Show a progress bar on stderr.
    pub show_progress: bool,
}

/// What a render produced.
#[derive(Debug, Clone, PartialEq)]
pub struct RenderReport {
    /// Camera id.
    pub camera: String,
    /// Frames written.
    pub frames: u64,
    /// Frames with the drone visible.
    pub visible: u64,
    /// Frames inside an occlusion window.
    pub occluded: u64,
    /// Spans (px) of the visible frames, sorted.
    pub spans_px: Vec<f64>,
    /// Wall time of the rendering (s).
    pub elapsed_s: f64,
    /// Files written.
    pub files: Vec<PathBuf>,
}

/// A render that could not complete.
#[derive(Debug, Error)]
pub enum RenderError {
    /// The camera is not in the scenario.
    #[error("camera `{camera}` is not in the scenario (it has: {known})")]
    UnknownCamera {
        /// Requested id.
        camera: String,
        /// Ids the scenario has.
        known: String,
    },
    /// An option is out of range.
    #[error("{0}")]
    Invalid(String),
    /// Creating or writing a file failed.
    #[error("{path}: {source}")]
    Io {
        /// File or folder.
        path: PathBuf,
        /// Cause.
        source: std::io::Error,
    },
    /// Writing the truth CSV failed.
    #[error(transparent)]
    File(#[from] FileError),
    /// An OpenCV call failed.
    #[error("OpenCV, {context}: {source}")]
    OpenCv {
        /// What was being done.
        context: String,
        /// Cause.
        source: opencv::Error,
    },
    /// The video writer did not open.
    #[error("{path}: OpenCV could not open an MJPG video writer there (is the folder writable, and does this OpenCV build have its MJPEG AVI writer?)")]
    WriterNotOpened {
        /// Video file.
        path: PathBuf,
    },
}

fn cv<T>(r: opencv::Result<T>, context: &str) -> Result<T, RenderError> {
    r.map_err(|source| RenderError::OpenCv {
        context: context.to_string(),
        source,
    })
}

/// Seed of camera `index`'s appearance (sky, clouds, birds, drone grey, noise), a stream of the
/// scenario seed that `simulate()` does not use.
pub fn scene_seed(sc: &Scenario, index: usize) -> u64 {
    derive_seed(sc.seed, 900 + index as u64)
}

/// The drone's image in a frame, when it is drawn.
pub fn drone_shape(f: &FrameTruth) -> Option<DroneShape> {
    let (cx, cy) = f.pixel?;
    f.drawn().then_some(DroneShape {
        cx,
        cy,
        span_px: f.span_px,
        roll: f.box_angle(),
        pitch_abs: f.pitch.abs(),
        pixel_from_plane: f.pixel_from_plane,
    })
}

/// Index of camera `id` in the scenario.
pub fn camera_index(sc: &Scenario, id: &str) -> Result<usize, RenderError> {
    sc.cameras
        .iter()
        .position(|c| c.id == id)
        .ok_or_else(|| RenderError::UnknownCamera {
            camera: id.to_string(),
            known: sc
                .cameras
                .iter()
                .map(|c| c.id.as_str())
                .collect::<Vec<_>>()
                .join(", "),
        })
}

#[derive(Serialize)]
struct FovJson {
    fov_x_deg: f64,
    fov_y_deg: f64,
}

#[derive(Serialize)]
struct PinholeJson {
    fx: f64,
    fy: f64,
    cx: f64,
    cy: f64,
    distortion: [f64; 5],
}

#[derive(Serialize)]
#[serde(rename_all = "snake_case")]
enum ModelJson {
    Fov(FovJson),
    Pinhole(PinholeJson),
}

impl ModelJson {
    fn of(lens: &protocol::geometry::Lens, cam: &crate::scenario::CameraConfig) -> Self {
        match lens {
            protocol::geometry::Lens::Fov(_) => ModelJson::Fov(FovJson {
                fov_x_deg: cam.fov_x_deg,
                fov_y_deg: cam.fov_y_deg,
            }),
            protocol::geometry::Lens::Pinhole { model, distortion } => {
                ModelJson::Pinhole(PinholeJson {
                    fx: model.fx,
                    fy: model.fy,
                    cx: model.cx,
                    cy: model.cy,
                    distortion: distortion.map_or([0.0; 5], |d| d.k),
                })
            }
        }
    }
}

/// `<ID>-camera.json`: what an edge node needs to turn pixels into observations.
#[derive(Serialize)]
struct CameraJson<'a> {
    camera: &'a str,
    width: u32,
    height: u32,
    fps: f64,
    t0_ns: i64,
    model: ModelJson,
    position: [f64; 3],
    world_from_cam_wxyz: [f64; 4],
    span_m: f64,
}

fn opt(v: Option<f64>) -> String {
    v.map(|x| x.to_string()).unwrap_or_default()
}

/// One row of `<ID>-truth.csv` (without the newline).
pub fn frame_truth_row(f: &FrameTruth) -> String {
    format!(
        "{},{},{},{},{},{},{},{},{},{},{},{},{}",
        f.frame,
        f.t_ns,
        u8::from(f.visible),
        opt(f.pixel.map(|p| p.0)),
        opt(f.pixel.map(|p| p.1)),
        opt(f.span_px.is_finite().then_some(f.span_px)),
        f.box_angle(),
        f.pitch,
        f.pitch.abs(),
        f.range,
        f.az,
        f.el,
        u8::from(f.occluded)
    )
}

struct TextFile {
    path: PathBuf,
    out: BufWriter<File>,
}

impl TextFile {
    fn create(path: PathBuf) -> Result<Self, RenderError> {
        let file = File::create(&path).map_err(|source| RenderError::Io {
            path: path.clone(),
            source,
        })?;
        Ok(Self {
            path,
            out: BufWriter::new(file),
        })
    }
    fn line(&mut self, s: &str) -> Result<(), RenderError> {
        writeln!(self.out, "{s}").map_err(|source| RenderError::Io {
            path: self.path.clone(),
            source,
        })
    }
    fn finish(mut self) -> Result<PathBuf, RenderError> {
        self.out.flush().map_err(|source| RenderError::Io {
            path: self.path.clone(),
            source,
        })?;
        Ok(self.path)
    }
}

/// Writes `<ID>-imu.csv` and `Msg_<ID>.csv`.
fn write_attitude_logs(
    dir: &std::path::Path,
    camera: &str,
    samples: &[imu::ImuSample],
    t0_ns: i64,
    fov_deg: (f64, f64),
    seed: u64,
) -> Result<Vec<PathBuf>, RenderError> {
    use rand::SeedableRng;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let mut generic = TextFile::create(dir.join(format!("{camera}-imu.csv")))?;
    generic.line(imu::GENERIC_HEADER)?;
    let mut authors = TextFile::create(dir.join(format!("Msg_{camera}.csv")))?;
    authors.line(imu::AUTHORS_HEADER)?;
    let mut prev = None;
    for s in samples {
        let s = imu::with_noise(s, &mut rng);
        generic.line(&imu::generic_row(&s, fov_deg))?;
        authors.line(&imu::authors_row(&s, prev.as_ref(), t0_ns))?;
        prev = Some(s);
    }
    Ok(vec![generic.finish()?, authors.finish()?])
}

fn check_options(opts: &RenderOptions) -> Result<(), RenderError> {
    let size_ok = |x: u32| (16..=8192).contains(&x);
    if !(size_ok(opts.width) && size_ok(opts.height)) {
        return Err(RenderError::Invalid(format!(
            "--width/--height {}x{}: each must be 16..=8192",
            opts.width, opts.height
        )));
    }
    if !(opts.span_m.is_finite() && opts.span_m > 0.0) {
        return Err(RenderError::Invalid(format!(
            "--span-m {}: must be positive",
            opts.span_m
        )));
    }
    Ok(())
}

/// Renders one camera of `sc` into `opts.out` (see the module documentation for the files).
pub fn render(sc: &Scenario, opts: &RenderOptions) -> Result<RenderReport, RenderError> {
    check_options(opts)?;
    let index = camera_index(sc, &opts.camera)?;
    let cam = &sc.cameras[index];
    let plan = plan_camera(
        sc,
        index,
        opts.width,
        opts.height,
        opts.span_m,
        &opts.occlusions,
    );
    let (rx, ry) = plan.lens.rad_per_px();
    if (rx / ry - 1.0).abs() > 0.01 {
        tracing::warn!(
            "camera {}: pixels are not square at {}x{} (fov {}°x{}°); span_px uses their mean scale",
            cam.id,
            opts.width,
            opts.height,
            cam.fov_x_deg,
            cam.fov_y_deg
        );
    }
    let first = plan.frames.first().ok_or_else(|| {
        RenderError::Invalid(format!(
            "camera {} has no frame within the scenario duration",
            cam.id
        ))
    })?;
    let dir = &opts.out;
    std::fs::create_dir_all(dir).map_err(|source| RenderError::Io {
        path: dir.clone(),
        source,
    })?;
    let mut files = Vec::new();

    let json = CameraJson {
        camera: &cam.id,
        width: opts.width,
        height: opts.height,
        fps: plan.fps,
        t0_ns: first.t_ns,
        model: ModelJson::of(&plan.lens, cam),
        position: first.nominal.position.into(),
        world_from_cam_wxyz: quaternion_to_wxyz(&first.nominal.world_from_cam),
        span_m: opts.span_m,
    };
    let json_path = dir.join(format!("{}-camera.json", cam.id));
    let text = serde_json::to_string_pretty(&json).map_err(|e| RenderError::Io {
        path: json_path.clone(),
        source: std::io::Error::other(e),
    })?;
    std::fs::write(&json_path, text + "\n").map_err(|source| RenderError::Io {
        path: json_path.clone(),
        source,
    })?;
    files.push(json_path);

    files.extend(write_attitude_logs(
        dir,
        &cam.id,
        &plan.imu,
        first.t_ns,
        (cam.fov_x_deg, cam.fov_y_deg),
        derive_seed(sc.seed, 950 + index as u64),
    )?);

    let truth_path = dir.join("truth.csv");
    let mut w = CsvWriter::truth(&truth_path)?;
    for s in plan.truth.samples() {
        w.write_truth(s)?;
    }
    w.finish()?;
    files.push(truth_path);

    let video_path = dir.join(format!("{}.avi", cam.id));
    let fourcc = cv(VideoWriter::fourcc('M', 'J', 'P', 'G'), "MJPG fourcc")?;
    let size = Size::new(opts.width as i32, opts.height as i32);
    let mut writer = cv(
        VideoWriter::new_with_backend(&video_path, CAP_OPENCV_MJPEG, fourcc, plan.fps, size, true),
        "creating the video writer",
    )?;
    if !cv(writer.is_opened(), "checking the video writer")? {
        return Err(RenderError::WriterNotOpened { path: video_path });
    }
    let mut truth = TextFile::create(dir.join(format!("{}-truth.csv", cam.id)))?;
    truth.line(FRAME_TRUTH_HEADER)?;
    let mut poses = TextFile::create(dir.join(format!("{}-pose.csv", cam.id)))?;
    poses.line(POSE_HEADER)?;

    let scene = cv(
        Scene::new(
            opts.width as usize,
            opts.height as usize,
            scene_seed(sc, index),
        ),
        "drawing the sky",
    )?;
    let started = Instant::now();
    let pb = bar(plan.frames.len() as u64, opts.show_progress, "render");
    for f in &plan.frames {
        let shape = drone_shape(f);
        let mat = cv(
            scene.frame(f.frame, f.t_rel, shape.as_ref()),
            "drawing a frame",
        )?;
        cv(writer.write(&mat), "writing a frame")?;
        truth.line(&frame_truth_row(f))?;
        let p = f.nominal.position;
        let q = quaternion_to_wxyz(&f.nominal.world_from_cam);
        poses.line(&format!(
            "{},{},{},{},{},{},{},{}",
            f.t_ns, p.x, p.y, p.z, q[0], q[1], q[2], q[3]
        ))?;
        pb.inc(1);
    }
    pb.finish_and_clear();
    cv(writer.release(), "closing the video")?;
    let elapsed_s = started.elapsed().as_secs_f64();
    files.push(video_path);
    files.push(truth.finish()?);
    files.push(poses.finish()?);

    let mut spans_px: Vec<f64> = plan
        .frames
        .iter()
        .filter(|f| f.visible)
        .map(|f| f.span_px)
        .collect();
    spans_px.sort_by(f64::total_cmp);
    Ok(RenderReport {
        camera: cam.id.clone(),
        frames: plan.frames.len() as u64,
        visible: plan.frames.iter().filter(|f| f.visible).count() as u64,
        occluded: plan.frames.iter().filter(|f| f.occluded).count() as u64,
        spans_px,
        elapsed_s,
        files,
    })
}

/// Quantile `q` (0–1) of sorted values (nearest rank); `NaN` when empty.
pub fn quantile(sorted: &[f64], q: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    let i = ((sorted.len() - 1) as f64 * q.clamp(0.0, 1.0)).round() as usize;
    sorted[i]
}

/// A few lines summarising a render: visibility, span distribution, speed, files.
pub fn format_report(r: &RenderReport) -> String {
    let frac = |n: u64| {
        if r.frames == 0 {
            0.0
        } else {
            100.0 * n as f64 / r.frames as f64
        }
    };
    let in_band = r
        .spans_px
        .iter()
        .filter(|s| (16.0..=40.0).contains(*s))
        .count();
    let band = if r.spans_px.is_empty() {
        0.0
    } else {
        100.0 * in_band as f64 / r.spans_px.len() as f64
    };
    let s = &r.spans_px;
    let mut out = format!(
        "camera {}: {} frames, visible {} ({:.1}%), occluded {}\n",
        r.camera,
        r.frames,
        r.visible,
        frac(r.visible),
        r.occluded
    );
    out += &format!(
        "span px (visible): min {:.1} p5 {:.1} p50 {:.1} p95 {:.1} max {:.1}; {:.1}% in 16..40\n",
        quantile(s, 0.0),
        quantile(s, 0.05),
        quantile(s, 0.5),
        quantile(s, 0.95),
        quantile(s, 1.0),
        band
    );
    out += &format!(
        "rendered in {:.1} s ({:.0} frames/s)\n",
        r.elapsed_s,
        r.frames as f64 / r.elapsed_s.max(1e-9)
    );
    for f in &r.files {
        out += &format!("wrote {}\n", f.display());
    }
    out
}
