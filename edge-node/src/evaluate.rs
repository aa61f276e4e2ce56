//! Detection quality against a rendered camera's truth (`sim-net render`): detection rate of
//! visible drones, centre error (px), image-roll error and pitch-magnitude error — the edge
//! node's acceptance numbers, computed from its own observations file.

use crate::camera::CameraGeometry;
use crate::config::CameraModelConfig;
use anyhow::Context as _;
use protocol::angle::wrap_half_pi;
use protocol::files::read_observations;
use protocol::geometry::los_from_bearing;
use serde::Deserialize;
use std::fmt::Write as _;
use std::path::Path;

/// The part of `<ID>-camera.json` the evaluation needs.
#[derive(Debug, Clone, Deserialize)]
pub struct RenderedCamera {
    /// Camera id.
    pub camera: String,
    /// Image width (px).
    pub width: u32,
    /// Image height (px).
    pub height: u32,
    /// Frame rate.
    pub fps: f64,
    /// Capture time of frame 0 (ns).
    pub t0_ns: i64,
    /// Camera model.
    pub model: RenderedModel,
    /// Nominal camera centre (m).
    pub position: [f64; 3],
    /// Nominal `world_from_cam` `[w, x, y, z]`.
    pub world_from_cam_wxyz: [f64; 4],
    /// Drone span (m).
    pub span_m: f64,
}

/// The rendered camera's lens.
#[derive(Debug, Clone, Deserialize)]
#[serde(rename_all = "snake_case", deny_unknown_fields)]
pub enum RenderedModel {
    /// Linear FOV model.
    Fov(RenderedFov),
    /// Pinhole with OpenCV's distortion.
    Pinhole(RenderedPinhole),
}

/// A rendered pinhole lens (px).
#[derive(Debug, Clone, Deserialize)]
pub struct RenderedPinhole {
    /// Focal length along u.
    pub fx: f64,
    /// Focal length along v.
    pub fy: f64,
    /// Principal point u.
    pub cx: f64,
    /// Principal point v.
    pub cy: f64,
    /// `[k1, k2, p1, p2, k3]`.
    pub distortion: [f64; 5],
}

/// Field of view (deg).
#[derive(Debug, Clone, Deserialize)]
pub struct RenderedFov {
    /// Horizontal (deg).
    pub fov_x_deg: f64,
    /// Vertical (deg).
    pub fov_y_deg: f64,
}

impl RenderedCamera {
    /// Reads `<ID>-camera.json`.
    pub fn load(path: &Path) -> anyhow::Result<Self> {
        let text =
            std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
        serde_json::from_str(&text).with_context(|| format!("parsing {}", path.display()))
    }

    /// The edge node's camera model of the rendered images.
    pub fn model_config(&self) -> CameraModelConfig {
        match &self.model {
            RenderedModel::Fov(f) => CameraModelConfig::Fov {
                fov_x_deg: f.fov_x_deg,
                fov_y_deg: f.fov_y_deg,
                width: self.width,
                height: self.height,
            },
            RenderedModel::Pinhole(p) => CameraModelConfig::Pinhole {
                fx: p.fx,
                fy: p.fy,
                cx: p.cx,
                cy: p.cy,
                width: self.width,
                height: self.height,
                distortion: p.distortion.to_vec(),
            },
        }
    }
}

impl RenderedCamera {
    /// An edge-node configuration (TOML) for this rendered camera: its video file `video`, its
    /// lens, nominal pose and start time, and the detector section `detector_toml` (a
    /// `[detector]` table). The tests and `scripts/edge-eval.sh` (through `edge-node
    /// render-config`) run the edge node on renders with it.
    pub fn edge_config(&self, video: &Path, detector_toml: &str) -> anyhow::Result<String> {
        let model = toml::to_string(&self.model_config()).context("serialising the lens")?;
        let json = |v: &[f64]| serde_json::to_string(v).unwrap_or_default();
        Ok(format!(
            "camera = {camera:?}\n[source]\nkind = \"file\"\npath = {video:?}\nstart_ns = {t0}\nfps = {fps}\n[model]\n{model}[extrinsics]\nkind = \"fixed\"\nposition = {pos}\nworld_from_cam_wxyz = {q}\n{detector_toml}",
            camera = self.camera,
            video = video.display().to_string(),
            t0 = self.t0_ns,
            fps = self.fps,
            pos = json(&self.position),
            q = json(&self.world_from_cam_wxyz),
        ))
    }
}

/// One frame of `<ID>-truth.csv`.
#[derive(Debug, Clone, Copy)]
struct FrameTruth {
    t_ns: i64,
    visible: bool,
    cx: f64,
    cy: f64,
    span_px: f64,
    roll: f64,
    pitch_abs: f64,
}

fn read_frame_truth(path: &Path) -> anyhow::Result<Vec<FrameTruth>> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap_or("").split(',').collect();
    let col = |name: &str| {
        header
            .iter()
            .position(|h| *h == name)
            .with_context(|| format!("{}: no column `{name}`", path.display()))
    };
    let (t, vis, cx, cy, span, roll, pabs) = (
        col("t_ns")?,
        col("visible")?,
        col("cx")?,
        col("cy")?,
        col("span_px")?,
        col("roll_rad")?,
        col("pitch_abs_rad")?,
    );
    let mut out = Vec::new();
    for (i, line) in lines.enumerate() {
        let f: Vec<&str> = line.split(',').collect();
        let num = |k: usize| {
            f.get(k)
                .and_then(|s| s.parse::<f64>().ok())
                .unwrap_or(f64::NAN)
        };
        let t_ns = f
            .get(t)
            .and_then(|s| s.parse::<i64>().ok())
            .with_context(|| format!("{}: line {}: bad t_ns", path.display(), i + 2))?;
        out.push(FrameTruth {
            t_ns,
            visible: f.get(vis).is_some_and(|s| *s == "1"),
            cx: num(cx),
            cy: num(cy),
            span_px: num(span),
            roll: num(roll),
            pitch_abs: num(pabs),
        });
    }
    Ok(out)
}

/// The evaluation's numbers.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct DetectionQuality {
    /// Visible frames with span ≥ the minimum.
    pub visible: usize,
    /// Of those, frames with a detection within the match radius.
    pub detected: usize,
    /// Median centre error of matched detections (px).
    pub centre_error_px: f64,
    /// Median |image-roll error| (deg, modulo 180°).
    pub roll_error_deg: f64,
    /// Median |pitch-magnitude error| (deg).
    pub pitch_abs_error_deg: f64,
    /// Detections not matching a visible drone (false alarms), over all frames.
    pub false_alarms: usize,
}

impl DetectionQuality {
    /// Detection rate of visible drones.
    pub fn rate(&self) -> f64 {
        self.detected as f64 / self.visible.max(1) as f64
    }
}

fn median(mut v: Vec<f64>) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// Compares an edge node's observations of one rendered camera with the render's truth;
/// drones spanning fewer than `min_span_px` are not counted as visible.
pub fn evaluate(
    camera_json: &Path,
    frame_truth: &Path,
    observations: &Path,
    min_span_px: f64,
) -> anyhow::Result<DetectionQuality> {
    let cam = RenderedCamera::load(camera_json)?;
    let model = CameraGeometry::from_config(&cam.model_config())
        .with_context(|| format!("the camera model of {}", camera_json.display()))?;
    let truth = read_frame_truth(frame_truth)?;
    let obs = read_observations(observations)?;
    let by_time: std::collections::HashMap<i64, &protocol::Observation> = obs
        .iter()
        .map(|r| (r.observation.t_capture.ns() / 1_000_000, &r.observation))
        .collect();
    let mut q = DetectionQuality::default();
    let (mut centre, mut roll, mut pitch) = (Vec::new(), Vec::new(), Vec::new());
    for f in &truth {
        let Some(o) = by_time.get(&(f.t_ns / 1_000_000)) else {
            continue;
        };
        let pixels: Vec<(f64, f64, &protocol::Detection)> = o
            .detections
            .iter()
            .filter_map(|d| {
                model
                    .pixel(&los_from_bearing(d.az.value, d.el.value))
                    .map(|(u, v)| (u, v, d))
            })
            .collect();
        let radius = (0.5 * f.span_px).max(4.0);
        let best = f.visible.then(|| {
            pixels
                .iter()
                .map(|(u, v, d)| ((u - f.cx).hypot(v - f.cy), *d))
                .filter(|(e, _)| *e <= radius)
                .min_by(|a, b| a.0.total_cmp(&b.0))
        });
        let matched = usize::from(matches!(best, Some(Some(_))));
        q.false_alarms += pixels.len() - matched;
        if !(f.visible && f.span_px >= min_span_px) {
            continue;
        }
        q.visible += 1;
        if let Some(Some((e, d))) = best {
            q.detected += 1;
            centre.push(e);
            if let Some(r) = d.roll {
                roll.push(wrap_half_pi(r.value - f.roll).abs().to_degrees());
            }
            if let Some(p) = d.pitch_abs {
                pitch.push((p.value - f.pitch_abs).abs().to_degrees());
            }
        }
    }
    q.centre_error_px = median(centre);
    q.roll_error_deg = median(roll);
    q.pitch_abs_error_deg = median(pitch);
    Ok(q)
}

/// A one-paragraph report.
pub fn format_quality(camera: &str, q: &DetectionQuality, min_span_px: f64) -> String {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "{camera}: detected {}/{} visible drones (span >= {min_span_px} px) = {:.1} %; median centre error {:.2} px, roll error {:.2} deg, pitch-magnitude error {:.2} deg; {} false alarms",
        q.detected,
        q.visible,
        100.0 * q.rate(),
        q.centre_error_px,
        q.roll_error_deg,
        q.pitch_abs_error_deg,
        q.false_alarms
    );
    s
}
