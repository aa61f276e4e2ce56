//! `label.toml`: one recording to label — the video, its attitude log, the camera model, where
//! the target starts, and the pipeline's constants (the authors' released values by default).
//! Relative paths are relative to the TOML file's folder. Unknown keys are errors.

use super::track::TrackParams;
use crate::config::{CameraModelConfig, ConfigError, MotionConfig};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// A recording to label.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LabelConfig {
    /// The video (any file OpenCV opens).
    pub video: PathBuf,
    /// Capture time of frame 0 on the attitude log's clock (ns).
    #[serde(default)]
    pub t0_ns: i64,
    /// Frame rate (Hz); default: what the video reports.
    #[serde(default)]
    pub fps: Option<f64>,
    /// First frame to label (0-based; earlier frames only train the background model).
    #[serde(default)]
    pub start_frame: u64,
    /// One past the last frame to label; default: the end of the video.
    #[serde(default)]
    pub end_frame: Option<u64>,
    /// The gimbal + UAV attitude log.
    pub attitude: AttitudeSource,
    /// How pixels map to lines of sight.
    pub model: CameraModelConfig,
    /// Camera-gimbal calibration: the camera's attitude in the gimbal frame as roll, pitch,
    /// yaw (deg, ZYX); zero when the camera frame is the gimbal frame (x along the optical
    /// axis).
    #[serde(default)]
    pub gimbal_from_cam_rpy_deg: [f64; 3],
    /// Where the target starts.
    pub init: InitSettings,
    /// Trajectory association.
    #[serde(default)]
    pub track: TrackSettings,
    /// Motion candidates (the edge node's detector).
    #[serde(default)]
    pub motion: MotionConfig,
    /// Candidates whose centres are closer than this fraction of `min(W, H)` are merged.
    #[serde(default = "default_merge")]
    pub merge_distance_fraction: f64,
    /// Adaptive boxes.
    #[serde(default)]
    pub boxes: BoxSettings,
    /// Dataset split.
    #[serde(default)]
    pub split: SplitSettings,
    /// What is written.
    pub output: OutputSettings,
}

/// The attitude log and its layout.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "format", rename_all = "snake_case", deny_unknown_fields)]
pub enum AttitudeSource {
    /// The generic CSV (`t_ns`, gimbal roll/pitch/yaw or quaternion, UAV quaternion, optional
    /// FOV), on the same clock as `t0_ns`.
    Generic {
        /// The CSV.
        path: PathBuf,
    },
    /// The authors' recorder layout (`Msg_*.csv`, `time_s` from the start of the video).
    Authors {
        /// The CSV.
        path: PathBuf,
        /// Their UAV IMU reports x and y swapped.
        #[serde(default)]
        swap_uav_xy: bool,
    },
}

/// The target's first position.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct InitSettings {
    /// Pixel `[u, v]` of the target at `start_frame`; without it the largest moving blob of the
    /// first frame that has one is taken.
    #[serde(default)]
    pub pixel: Option<[f64; 2]>,
}

/// Trajectory association (see `label::track`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TrackSettings {
    /// Search radius around the last position (px).
    pub radius_px: f64,
    /// Radius growth per missed frame (px).
    pub growth_px_per_frame: f64,
    /// Largest search radius (px).
    pub max_radius_px: f64,
    /// Longest gap filled by interpolation (frames); longer gaps stay unlabeled.
    pub max_gap_frames: usize,
}

impl Default for TrackSettings {
    fn default() -> Self {
        let p = TrackParams::default();
        Self {
            radius_px: p.radius,
            growth_px_per_frame: p.growth_per_frame,
            max_radius_px: p.max_radius,
            max_gap_frames: p.max_gap,
        }
    }
}

impl TrackSettings {
    /// As the association's parameters.
    pub fn params(&self) -> TrackParams {
        TrackParams {
            radius: self.radius_px,
            growth_per_frame: self.growth_px_per_frame,
            max_radius: self.max_radius_px,
            max_gap: self.max_gap_frames,
        }
    }
}

/// Which tilt turns and stretches the box.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum BoxTilt {
    /// Relative to the first valid frame (the paper; removes an installation bias).
    Relative,
    /// The absolute image tilt (when the camera-gimbal calibration is trusted).
    Absolute,
}

/// Adaptive OBB constants: `W = k_w·√A`, `H = k_h·√A·(1 + |sin η_pitch|)`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct BoxSettings {
    /// Width factor.
    pub k_w: f64,
    /// Height factor.
    pub k_h: f64,
    /// Relative (paper) or absolute tilt.
    pub tilt: BoxTilt,
}

impl Default for BoxSettings {
    fn default() -> Self {
        Self {
            k_w: 3.0,
            k_h: 1.0,
            tilt: BoxTilt::Relative,
        }
    }
}

/// Fractions of labeled frames per split (they must sum to 1), and the shuffle seed.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SplitSettings {
    /// Training fraction.
    pub train: f64,
    /// Validation fraction.
    pub val: f64,
    /// Test fraction.
    pub test: f64,
    /// Seed of the frame shuffle.
    pub seed: u64,
}

impl Default for SplitSettings {
    fn default() -> Self {
        Self {
            train: 0.7,
            val: 0.2,
            test: 0.1,
            seed: 0,
        }
    }
}

/// Image format of the dataset.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ImageFormat {
    /// JPEG, quality 95.
    Jpg,
    /// PNG (lossless, larger).
    Png,
}

/// Output folder and extras.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OutputSettings {
    /// The dataset folder; it must not exist yet (written under a temporary name, renamed at
    /// the end).
    pub dir: PathBuf,
    /// Image format.
    #[serde(default = "default_format")]
    pub image_format: ImageFormat,
    /// Also write `contact_sheet.png` (a grid of labeled crops).
    #[serde(default = "default_true")]
    pub contact_sheet: bool,
    /// Also write `preview.avi` with the boxes drawn.
    #[serde(default)]
    pub preview: bool,
    /// Keep every n-th labeled frame in the dataset (neighbouring frames are near copies).
    #[serde(default = "default_one")]
    pub every_nth: u64,
}

fn default_merge() -> f64 {
    0.05
}
fn default_format() -> ImageFormat {
    ImageFormat::Jpg
}
fn default_true() -> bool {
    true
}
fn default_one() -> u64 {
    1
}

impl LabelConfig {
    /// Reads and checks a recording's TOML; relative paths become relative to its folder.
    pub fn load(path: &Path) -> Result<Self, ConfigError> {
        let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        let mut cfg: LabelConfig = toml::from_str(&text).map_err(|source| ConfigError::Parse {
            path: path.to_path_buf(),
            source,
        })?;
        let base = path.parent().unwrap_or(Path::new("."));
        cfg.resolve_paths(base);
        cfg.validate().map_err(|message| ConfigError::Invalid {
            message,
            path: path.to_path_buf(),
        })?;
        Ok(cfg)
    }

    fn resolve_paths(&mut self, base: &Path) {
        let fix = |p: &mut PathBuf| {
            if p.is_relative() {
                *p = base.join(&*p);
            }
        };
        fix(&mut self.video);
        fix(&mut self.output.dir);
        match &mut self.attitude {
            AttitudeSource::Generic { path } | AttitudeSource::Authors { path, .. } => fix(path),
        }
        if let CameraModelConfig::Calibration { file } | CameraModelConfig::CameraInfo { file } =
            &mut self.model
        {
            fix(file);
        }
    }

    /// Range checks the type system cannot express.
    pub fn validate(&self) -> Result<(), String> {
        let positive = |name: &str, v: f64| {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(format!("{name} must be positive, got {v}"))
            }
        };
        if let Some(fps) = self.fps {
            positive("fps", fps)?;
        }
        if let Some(end) = self.end_frame {
            if end <= self.start_frame {
                return Err(format!(
                    "end_frame {end} must be after start_frame {}",
                    self.start_frame
                ));
            }
        }
        if self.gimbal_from_cam_rpy_deg.iter().any(|v| !v.is_finite()) {
            return Err("gimbal_from_cam_rpy_deg must be finite".into());
        }
        if let Some([u, v]) = self.init.pixel {
            if !(u.is_finite() && v.is_finite()) {
                return Err("init.pixel must be finite".into());
            }
        }
        let t = &self.track;
        positive("track.radius_px", t.radius_px)?;
        positive("track.max_radius_px", t.max_radius_px)?;
        if !(t.growth_px_per_frame.is_finite() && t.growth_px_per_frame >= 0.0) {
            return Err("track.growth_px_per_frame must be ≥ 0".into());
        }
        if t.max_radius_px < t.radius_px {
            return Err("track.max_radius_px must be ≥ track.radius_px".into());
        }
        if !(0.0..1.0).contains(&self.merge_distance_fraction) {
            return Err("merge_distance_fraction must be in [0, 1)".into());
        }
        positive("boxes.k_w", self.boxes.k_w)?;
        positive("boxes.k_h", self.boxes.k_h)?;
        let s = &self.split;
        if [s.train, s.val, s.test]
            .iter()
            .any(|f| !(f.is_finite() && *f >= 0.0))
            || (s.train + s.val + s.test - 1.0).abs() > 1e-6
        {
            return Err(format!(
                "split fractions must be ≥ 0 and sum to 1, got {} + {} + {}",
                s.train, s.val, s.test
            ));
        }
        if self.output.every_nth == 0 {
            return Err("output.every_nth must be ≥ 1".into());
        }
        Ok(())
    }
}
