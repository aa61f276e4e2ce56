//! `cam1.toml`: everything one edge node needs — who it is, where frames come from, how
//! pixels become bearings, where the camera is, how targets are detected, and how the
//! measurements' uncertainties are set. Unknown keys are errors.

use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};
use thiserror::Error;

/// Why a config file could not be used.
#[derive(Debug, Error)]
pub enum ConfigError {
    /// The file could not be read.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The underlying error.
        source: std::io::Error,
    },
    /// The TOML does not parse or does not match the schema.
    #[error("{}: {source}", path.display())]
    Parse {
        /// The file.
        path: PathBuf,
        /// The parser's message (names the key and line).
        source: toml::de::Error,
    },
    /// A value is out of its valid range (label configs).
    #[error("{}: {message}", path.display())]
    Invalid {
        /// What is wrong.
        message: String,
        /// The file.
        path: PathBuf,
    },
    /// An edge-node config value is out of its valid range.
    #[error("{}: {source}", path.display())]
    Range {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        source: InvalidEdgeConfig,
    },
}

/// The whole edge-node configuration.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EdgeConfig {
    /// Camera id: the last segment of `tiltfuse/<site>/obs/<camera>`.
    pub camera: String,
    /// Site (key segment).
    #[serde(default = "default_site")]
    pub site: String,
    /// Where frames come from.
    pub source: SourceConfig,
    /// How a live frame's capture time is taken (latency correction).
    #[serde(default)]
    pub capture: CaptureConfig,
    /// How pixels map to bearings.
    pub model: CameraModelConfig,
    /// Where the camera is and where it looks.
    pub extrinsics: ExtrinsicsConfig,
    /// How targets are found in a frame.
    pub detector: DetectorConfig,
    /// Detect on a crop around the fusion center's predicted track (closed-loop ROI); absent:
    /// every frame is scanned whole.
    #[serde(default)]
    pub roi: Option<crate::roi::RoiConfig>,
    /// Tilt extraction from the oriented box.
    #[serde(default)]
    pub tilt: TiltSettings,
    /// Range measurement, if any.
    #[serde(default)]
    pub range: RangeConfig,
    /// Uncertainty of the bearing measurement.
    #[serde(default)]
    pub measurement: MeasurementConfig,
    /// Zenoh settings (the command line's flags override them).
    #[serde(default)]
    pub zenoh: ZenohSettings,
    /// Sign every observation with this camera's Ed25519 key (`NAME.key` from `fusion-center
    /// keygen`); the fusion center lists the public key under `signing.public_keys`.
    #[serde(default)]
    pub signing_key: Option<PathBuf>,
}

fn default_site() -> String {
    "default".into()
}

/// Capture-time settings.
///
/// Convention: a frame's capture time is the **middle of its exposure** (for a rolling
/// shutter, the middle of the exposure of the middle row), in ns since the Unix epoch on the
/// host's disciplined clock. A live source's raw timestamp (the V4L2 driver's buffer time when
/// it is a plausible clock, else the host clock when `read()` returned) comes after that
/// instant; `latency_s` is the measured delay from mid-exposure to that raw timestamp and is
/// subtracted from it. Recorded sources (files, image sequences) are not corrected: their
/// times come from the container or `start_ns + k/fps`, which already name the capture times.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields, default)]
pub struct CaptureConfig {
    /// Delay from mid-exposure to the live source's raw timestamp (s), subtracted from it;
    /// `0 <= latency_s < 5`. Measure it by filming a clock (see the README).
    pub latency_s: f64,
}

/// Largest `capture.latency_s` accepted (s): more than that is a unit mistake, not a camera.
pub const MAX_LATENCY_S: f64 = 5.0;

/// Largest `extrinsics.extrapolate_max_s` accepted (s).
pub const MAX_POSE_EXTRAPOLATION_S: f64 = 1.0;

/// Where a video file's frame times come from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum FileTimestamps {
    /// The container's timestamps (`CAP_PROP_POS_MSEC` after each read) when the backend
    /// gives usable ones (finite, increasing, not all zero), else `start_ns + k/fps`; the
    /// choice is logged.
    #[default]
    Auto,
    /// Always `start_ns + k/fps` (a file whose timestamps are known to be wrong).
    FrameRate,
}

/// A frame source, opened through OpenCV's `VideoCapture`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum SourceConfig {
    /// A video file. Frame k's capture time is `start_ns` plus the container's timestamp of
    /// frame k relative to frame 0 (`timestamps = "auto"`, when the backend gives usable
    /// ones), else `start_ns + k / fps` (`start_ns` defaults to the host clock when the file
    /// is opened).
    File {
        /// Video file.
        path: PathBuf,
        /// Capture time of the first frame (ns since the Unix epoch).
        #[serde(default)]
        start_ns: Option<i64>,
        /// Frame rate for `start_ns + k/fps`, if the file's own is wrong or missing (used
        /// only when the container timestamps are not).
        #[serde(default)]
        fps: Option<f64>,
        /// Container timestamps when usable (`auto`) or always `start_ns + k/fps`
        /// (`frame_rate`).
        #[serde(default)]
        timestamps: FileTimestamps,
    },
    /// A V4L2 device (`/dev/video<index>`); capture time from the driver's buffer timestamp
    /// when it is a plausible clock, else the host clock when the frame was read, minus
    /// `capture.latency_s` either way.
    Device {
        /// Device index.
        index: i32,
        /// Requested width (px).
        #[serde(default)]
        width: Option<u32>,
        /// Requested height (px).
        #[serde(default)]
        height: Option<u32>,
        /// Requested frame rate.
        #[serde(default)]
        fps: Option<f64>,
    },
    /// A network stream (RTSP/HTTP URL); capture time is the host clock when the frame was
    /// read minus `capture.latency_s` (the stream's own timestamps are positions since the
    /// stream started, not a clock).
    Url {
        /// Stream URL.
        url: String,
    },
    /// An image sequence, e.g. `frames/%06d.png`; capture times as for a file.
    Images {
        /// printf-style pattern of the files.
        pattern: String,
        /// Frame rate of the sequence.
        fps: f64,
        /// Capture time of the first image (ns since the Unix epoch).
        #[serde(default)]
        start_ns: Option<i64>,
    },
}

impl SourceConfig {
    /// Whether frames come from storage (processed one by one, none dropped) rather than a
    /// live camera (newest frame wins when detection is slower than the camera).
    pub fn is_recorded(&self) -> bool {
        matches!(
            self,
            SourceConfig::File { .. } | SourceConfig::Images { .. }
        )
    }
}

/// Camera model: the paper's linear FOV map, or a calibrated pinhole with distortion.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum CameraModelConfig {
    /// `u = W/2 + az/Θx·W`, `v = H/2 + el/Θy·H`.
    Fov {
        /// Horizontal field of view (deg).
        fov_x_deg: f64,
        /// Vertical field of view (deg).
        fov_y_deg: f64,
        /// Image width (px).
        width: u32,
        /// Image height (px).
        height: u32,
    },
    /// An OpenCV calibration file (`camera_matrix`, `distortion_coefficients`,
    /// `image_width`, `image_height`), as written by OpenCV's calibration tools.
    Calibration {
        /// YAML/XML file read with `cv::FileStorage`.
        file: PathBuf,
    },
    /// A ROS `camera_info` YAML file as written by ROS `camera_calibration` (`image_width`,
    /// `image_height`, `camera_matrix`, `distortion_model` `plumb_bob` or
    /// `rational_polynomial` with k4..k6 zero, `distortion_coefficients`,
    /// `rectification_matrix`, `projection_matrix`); frames are used unrectified, so only
    /// the camera matrix and the distortion are used.
    CameraInfo {
        /// The YAML file.
        file: PathBuf,
    },
    /// Pinhole intrinsics given inline, with Brown–Conrady distortion `[k1, k2, p1, p2, k3]`.
    Pinhole {
        /// Focal length along u (px).
        fx: f64,
        /// Focal length along v (px).
        fy: f64,
        /// Principal point u (px).
        cx: f64,
        /// Principal point v (px).
        cy: f64,
        /// Image width (px).
        width: u32,
        /// Image height (px).
        height: u32,
        /// Distortion `[k1, k2, p1, p2, k3]` (missing entries are 0).
        #[serde(default)]
        distortion: Vec<f64>,
    },
}

impl CameraModelConfig {
    /// The paper's linear FOV map, when this is that model.
    pub fn fov_model(&self) -> Option<protocol::geometry::FovModel> {
        match *self {
            CameraModelConfig::Fov {
                fov_x_deg,
                fov_y_deg,
                width,
                height,
            } => Some(protocol::geometry::FovModel {
                width_px: f64::from(width),
                height_px: f64::from(height),
                fov_x_rad: fov_x_deg.to_radians(),
                fov_y_rad: fov_y_deg.to_radians(),
            }),
            _ => None,
        }
    }
}

/// Where the camera is.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum ExtrinsicsConfig {
    /// A fixed camera: position (world NED, m) and attitude. The attitude is either
    /// `world_from_cam_wxyz`, or yaw (from north, clockwise), pitch (up positive) and roll of
    /// the optical axis, in degrees.
    Fixed {
        /// Camera centre (m).
        position: [f64; 3],
        /// `world_from_cam` quaternion `[w, x, y, z]`.
        #[serde(default)]
        world_from_cam_wxyz: Option<[f64; 4]>,
        /// Yaw of the optical axis (deg).
        #[serde(default)]
        yaw_deg: f64,
        /// Pitch of the optical axis, up positive (deg).
        #[serde(default)]
        pitch_deg: f64,
        /// Roll about the optical axis (deg).
        #[serde(default)]
        roll_deg: f64,
    },
    /// A moving camera whose `world_from_cam` pose per time is in a CSV file
    /// (`t_ns,x,y,z,qw,qx,qy,qz`, e.g. from `sim-net render` or a recorded run).
    PoseFile {
        /// The pose log.
        file: PathBuf,
    },
    /// A mobile camera: robot odometry + gimbal encoder angles arrive as
    /// `protocol::pose::PoseSample` on `tiltfuse/<site>/pose/<camera>`; the pose at each
    /// frame is interpolated to its capture time.
    Mobile {
        /// `gimbal_from_cam` mounting rotation as yaw/pitch/roll (deg); zero when the camera
        /// looks along the gimbal's x axis.
        #[serde(default)]
        mount_ypr_deg: [f64; 3],
        /// Poses older than this behind the newest are forgotten (s).
        #[serde(default = "default_pose_history")]
        history_s: f64,
        /// A frame whose time is further than this from every pose sample has no pose and is
        /// skipped (counted) (s).
        #[serde(default = "default_pose_max_gap")]
        max_gap_s: f64,
        /// A frame newer than the newest pose sample gets a pose extrapolated from the last
        /// two samples up to this far (s); a frame further ahead is dropped and counted as
        /// `pose_stale` (in `frames_without_pose` of the status). `0 <= x < 1`.
        #[serde(default = "default_pose_extrapolate_max")]
        extrapolate_max_s: f64,
    },
}

fn default_pose_history() -> f64 {
    5.0
}
fn default_pose_max_gap() -> f64 {
    0.2
}
fn default_pose_extrapolate_max() -> f64 {
    0.1
}

/// The detector.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum DetectorConfig {
    /// A YOLO-OBB ONNX model run by ONNX Runtime.
    Yolo {
        /// The `.onnx` file.
        model: PathBuf,
        /// ONNX Runtime library (`libonnxruntime.so`); default: `$ORT_DYLIB_PATH`.
        #[serde(default)]
        onnxruntime: Option<PathBuf>,
        /// Keep boxes whose class score is at least this.
        #[serde(default = "default_score")]
        score_threshold: f32,
        /// Rotated NMS threshold (ProbIoU).
        #[serde(default = "default_iou")]
        iou_threshold: f32,
        /// Most detections per frame.
        #[serde(default = "default_max_det")]
        max_detections: usize,
        /// Inference threads.
        #[serde(default = "default_threads")]
        threads: usize,
    },
    /// The paper's motion detector (MOG2 background subtraction), no model needed.
    Motion(MotionConfig),
}

/// 0.6: on the rendered test scenes the committed model keeps ≥ 96 % of the drones and drops
/// nearly every bird; at 0.5 the false alarms next to the target were enough to capture the
/// baseline filter's track.
fn default_score() -> f32 {
    0.6
}
fn default_iou() -> f32 {
    0.5
}
fn default_max_det() -> usize {
    8
}
fn default_threads() -> usize {
    1
}

/// Motion detector parameters (paper section 3, step 1; the authors' values).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MotionConfig {
    /// MOG2 history (frames).
    #[serde(default = "default_history")]
    pub history: i32,
    /// MOG2 variance threshold.
    #[serde(default = "default_var_threshold")]
    pub var_threshold: f64,
    /// Binary threshold of the foreground mask.
    #[serde(default = "default_fg_threshold")]
    pub fg_threshold: f64,
    /// Morphological opening iterations (3×3 ellipse).
    #[serde(default = "default_two")]
    pub open_iterations: i32,
    /// Dilation iterations (3×3 ellipse).
    #[serde(default = "default_two")]
    pub dilate_iterations: i32,
    /// Smallest blob area (px²).
    #[serde(default = "default_min_area")]
    pub min_area: f64,
    /// Largest blob area as a fraction of the image.
    #[serde(default = "default_max_area_fraction")]
    pub max_area_fraction: f64,
    /// Frames at the start used only to learn the background (MOG2 marks the whole first
    /// frame as foreground).
    #[serde(default = "default_warmup")]
    pub warmup_frames: u32,
    /// Most blobs reported per frame (largest first).
    #[serde(default = "default_max_det")]
    pub max_detections: usize,
}

impl Default for MotionConfig {
    fn default() -> Self {
        Self {
            history: default_history(),
            var_threshold: default_var_threshold(),
            fg_threshold: default_fg_threshold(),
            open_iterations: 2,
            dilate_iterations: 2,
            min_area: default_min_area(),
            max_area_fraction: default_max_area_fraction(),
            warmup_frames: default_warmup(),
            max_detections: default_max_det(),
        }
    }
}

fn default_history() -> i32 {
    500
}
fn default_var_threshold() -> f64 {
    10.0
}
fn default_fg_threshold() -> f64 {
    127.0
}
fn default_two() -> i32 {
    2
}
fn default_min_area() -> f64 {
    20.0
}
fn default_max_area_fraction() -> f64 {
    0.01
}
fn default_warmup() -> u32 {
    5
}

/// Tilt extraction (see `obb_tilt`): the box model and its uncertainties.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TiltSettings {
    /// Report image roll and pitch magnitude at all.
    pub enabled: bool,
    /// `k_w` of `H/W = (k_h/k_w)(1 + |sin η_pitch|)`.
    pub k_w: f64,
    /// `k_h` of the box model.
    pub k_h: f64,
    /// Base σ of the roll (deg).
    pub sigma_roll_deg: f64,
    /// Base σ of the pitch magnitude (deg).
    pub sigma_pitch_abs_deg: f64,
    /// σ of a box corner (px).
    pub sigma_px: f64,
    /// σ of a box side as a fraction of the box's long side (added to `sigma_px`).
    pub sigma_rel: f64,
    /// Elongation `1 − h/w` below which roll is not reported.
    pub min_elongation: f64,
}

impl Default for TiltSettings {
    fn default() -> Self {
        Self {
            enabled: true,
            k_w: 3.0,
            k_h: 1.0,
            sigma_roll_deg: 3.0,
            sigma_pitch_abs_deg: 4.0,
            sigma_px: 0.7,
            sigma_rel: 0.02,
            min_elongation: 0.05,
        }
    }
}

/// How range is measured.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum RangeConfig {
    /// No range.
    #[default]
    None,
    /// From the known target span and the box's long side: `range = span_m / (w·rad_per_px)`.
    Span {
        /// Rotor-to-rotor span of the target (m).
        span_m: f64,
        /// Relative σ of the range (e.g. 0.1 = 10 %).
        #[serde(default = "default_range_sigma")]
        sigma_fraction: f64,
    },
}

fn default_range_sigma() -> f64 {
    0.15
}

/// Bearing uncertainty.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MeasurementConfig {
    /// σ of the box centre (px) for a confident, large detection.
    pub sigma_px: f64,
    /// Box size (px) below which the centre σ grows as `reference/size`.
    pub reference_size_px: f64,
}

impl Default for MeasurementConfig {
    fn default() -> Self {
        Self {
            sigma_px: 1.5,
            reference_size_px: 16.0,
        }
    }
}

/// Zenoh settings in the config file; the command line's flags win.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields, default)]
pub struct ZenohSettings {
    /// A zenoh JSON5 configuration file.
    pub config: Option<PathBuf>,
    /// Endpoints to connect to.
    pub connect: Vec<String>,
    /// Endpoints to listen on.
    pub listen: Vec<String>,
}

#[path = "config_validate.rs"]
mod validate;
pub use validate::InvalidEdgeConfig;

#[cfg(test)]
#[path = "config_tests.rs"]
mod tests;
