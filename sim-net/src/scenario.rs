//! Scenario files (TOML): trajectory, cameras, noise, truth tilt model, detection chains,
//! filter settings and the variants to compare. Unknown fields are errors.

pub use crate::targets::ExtraTarget;
use fusion_center::FilterConfig;
use serde::{Deserialize, Serialize};
use std::path::Path;
use thiserror::Error;

/// A complete simulation scenario.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scenario {
    /// Name printed in the table.
    pub name: String,
    /// Simulated duration (s).
    #[serde(default = "default_duration")]
    pub duration_s: f64,
    /// Master seed; every random stream derives from it.
    #[serde(default)]
    pub seed: u64,
    /// Capture time of the start (ns since the epoch).
    #[serde(default = "default_start")]
    pub start_time_ns: i64,
    /// Rate of the truth file (Hz, ≥ 100).
    #[serde(default = "default_truth_rate")]
    pub truth_rate_hz: f64,
    /// Scoring starts this long after the start (s).
    #[serde(default = "default_warmup")]
    pub warmup_s: f64,
    /// Fixed latency from capture to arrival written to the observations file (s).
    #[serde(default = "default_latency")]
    pub latency_s: f64,
    /// Target motion.
    #[serde(default)]
    pub trajectory: TrajectoryConfig,
    /// Measurement noise.
    #[serde(default)]
    pub noise: NoiseConfig,
    /// How the truth tilt is generated.
    #[serde(default)]
    pub tilt_truth: TiltTruthConfig,
    /// Detection chains applied to every camera unless the camera overrides them.
    #[serde(default)]
    pub detection: DetectionConfig,
    /// Filter settings shared by all variants.
    #[serde(default)]
    pub filter: FilterConfig,
    /// Filter variants to compare; the first is the reference for reductions.
    #[serde(default = "default_variants", rename = "variant")]
    pub variants: Vec<Variant>,
    /// The cameras.
    #[serde(rename = "camera")]
    pub cameras: Vec<CameraConfig>,
    /// More targets (`[[target]]` tables; ids 1, 2, … in order) besides the main one
    /// (`trajectory`, id 0); none by default, and then the simulation is what it was before.
    #[serde(default, rename = "target", skip_serializing_if = "Vec::is_empty")]
    pub extra_targets: Vec<ExtraTarget>,
    /// Track management of the multi-target tracker, run on scenarios with extra targets.
    #[serde(default)]
    pub multi: fusion_center::multi::MultiConfig,
}

fn default_duration() -> f64 {
    300.0
}
fn default_start() -> i64 {
    1_767_225_600_000_000_000
}
fn default_truth_rate() -> f64 {
    200.0
}
fn default_warmup() -> f64 {
    10.0
}
fn default_latency() -> f64 {
    0.02
}
fn default_variants() -> Vec<Variant> {
    vec![
        Variant {
            name: "baseline".into(),
            tilt: false,
            drag_state: None,
            tilt_bias_states: None,
        },
        Variant {
            name: "tilt".into(),
            tilt: true,
            drag_state: None,
            tilt_bias_states: None,
        },
    ]
}

/// One filter variant: the scenario's filter with these switches.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Variant {
    /// Name (column header, file suffix).
    pub name: String,
    /// Use the tilt observations.
    pub tilt: bool,
    /// Override of the drag-state switch.
    #[serde(default)]
    pub drag_state: Option<bool>,
    /// Override of the tilt-bias-state switch.
    #[serde(default)]
    pub tilt_bias_states: Option<bool>,
}

impl Variant {
    /// The filter configuration of this variant.
    pub fn filter(&self, base: &FilterConfig) -> FilterConfig {
        let mut cfg = base.clone();
        cfg.use_tilt = self.tilt;
        if let Some(d) = self.drag_state {
            cfg.drag_state = d;
        }
        if let Some(b) = self.tilt_bias_states {
            cfg.tilt_bias_states = b;
        }
        cfg
    }
}

/// Aggressive rotorcraft motion: piecewise commanded velocities reached with bounded
/// acceleration through a first-order attitude loop, inside a geofence.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TrajectoryConfig {
    /// Start position (NED, m).
    pub start: [f64; 3],
    /// Centre of the geofence box (NED, m).
    pub geofence_center: [f64; 3],
    /// Half extents of the geofence box (m).
    pub geofence_half_extent: [f64; 3],
    /// Largest commanded horizontal speed (m/s).
    pub max_speed_mps: f64,
    /// Largest commanded vertical speed (m/s).
    pub max_vertical_speed_mps: f64,
    /// Largest horizontal acceleration (m/s²).
    pub max_accel_mps2: f64,
    /// Largest vertical acceleration (m/s²).
    pub max_vertical_accel_mps2: f64,
    /// Shortest segment of constant command (s).
    pub segment_min_s: f64,
    /// Longest segment of constant command (s).
    pub segment_max_s: f64,
    /// Gain of the velocity loop (1/s).
    pub velocity_gain_per_s: f64,
    /// Time constant of the attitude (acceleration) loop (s).
    pub attitude_time_constant_s: f64,
}

impl Default for TrajectoryConfig {
    fn default() -> Self {
        Self {
            start: [0.0, 0.0, -40.0],
            geofence_center: [0.0, 0.0, -40.0],
            geofence_half_extent: [60.0, 60.0, 15.0],
            max_speed_mps: 12.0,
            max_vertical_speed_mps: 3.0,
            max_accel_mps2: 6.0,
            max_vertical_accel_mps2: 2.0,
            segment_min_s: 1.5,
            segment_max_s: 4.0,
            velocity_gain_per_s: 1.5,
            attitude_time_constant_s: 0.25,
        }
    }
}

impl TrajectoryConfig {
    /// Checks the values the trajectory generator cannot work with (the main target's and
    /// every extra target's); `names` are the error messages for the segment lengths, the
    /// attitude time constant and the geofence, in that order.
    pub(crate) fn validate(&self, names: [&'static str; 3]) -> Result<(), InvalidScenario> {
        let checks = [
            self.segment_min_s > 0.0 && self.segment_max_s >= self.segment_min_s,
            self.attitude_time_constant_s > 0.0,
            self.geofence_half_extent.iter().all(|h| *h > 0.0),
        ];
        match checks.iter().zip(names).find(|(ok, _)| !**ok) {
            Some((_, what)) => Err(InvalidScenario::OutOfRange(what)),
            None => Ok(()),
        }
    }
}

/// Measurement noise of every camera.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct NoiseConfig {
    /// Pixel noise of the detected centre (px, 1σ, each axis).
    pub pixel_sigma: f64,
    /// Range noise (% of range, 1σ).
    pub range_sigma_percent: f64,
    /// Image roll noise (deg, 1σ).
    pub roll_sigma_deg: f64,
    /// Image pitch noise (deg, 1σ).
    pub pitch_sigma_deg: f64,
}

impl Default for NoiseConfig {
    fn default() -> Self {
        Self {
            pixel_sigma: 1.5,
            range_sigma_percent: 2.0,
            roll_sigma_deg: 2.0,
            pitch_sigma_deg: 2.0,
        }
    }
}

/// How the true image tilt is generated.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TiltTruthConfig {
    /// Linear rotor drag of the truth (1/s); 0 is the paper's ideal case.
    pub drag_per_s: f64,
}

impl Default for TiltTruthConfig {
    fn default() -> Self {
        Self { drag_per_s: 0.0 }
    }
}

/// Two-state Markov chains of true and false detections, parameterised as in the paper.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DetectionConfig {
    /// Steady-state probability that the visible target is detected.
    pub true_probability: f64,
    /// Mean duration of a target-loss episode (frames).
    pub mean_loss_frames: f64,
    /// Steady-state probability that a false detection is present.
    pub false_probability: f64,
    /// Mean duration of a false-detection episode (frames).
    pub mean_false_frames: f64,
    /// Smallest angular distance of a distractor from the target in the image (deg): closer
    /// than this, a distractor is the target's own image region and no gate can tell.
    pub min_false_separation_deg: f64,
}

impl Default for DetectionConfig {
    fn default() -> Self {
        Self {
            true_probability: 0.98,
            mean_loss_frames: 30.0,
            false_probability: 0.02,
            mean_false_frames: 30.0,
            min_false_separation_deg: 5.0,
        }
    }
}

/// Where a camera points.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Pointing {
    /// Fixed nominal attitude.
    Fixed,
    /// A gimbal that tracks the target with a first-order lag.
    Track,
}

/// One simulated camera.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CameraConfig {
    /// Camera id.
    pub id: String,
    /// Position (NED, m); the start of the path for a mobile camera.
    pub position: [f64; 3],
    /// Path of a mobile camera (NED waypoints, looped, after `position`).
    #[serde(default)]
    pub path: Vec<[f64; 3]>,
    /// Speed along the path (m/s).
    #[serde(default = "default_path_speed")]
    pub path_speed_mps: f64,
    /// Fixed attitude or target tracking.
    #[serde(default = "default_pointing")]
    pub pointing: Pointing,
    /// Optical-axis yaw from north towards east (deg), for fixed pointing.
    #[serde(default)]
    pub yaw_deg: f64,
    /// Optical-axis pitch, positive up (deg), for fixed pointing.
    #[serde(default)]
    pub pitch_deg: f64,
    /// Roll about the optical axis (deg).
    #[serde(default)]
    pub roll_deg: f64,
    /// Gimbal tracking lag (s), for tracking pointing.
    #[serde(default = "default_gimbal_lag")]
    pub gimbal_lag_s: f64,
    /// Horizontal field of view (deg).
    #[serde(default = "default_fov_x")]
    pub fov_x_deg: f64,
    /// Vertical field of view (deg).
    #[serde(default = "default_fov_y")]
    pub fov_y_deg: f64,
    /// Image width (px).
    #[serde(default = "default_width")]
    pub width_px: f64,
    /// Image height (px).
    #[serde(default = "default_height")]
    pub height_px: f64,
    /// Frame rate (Hz).
    #[serde(default = "default_fps")]
    pub frame_rate_hz: f64,
    /// Phase of the first frame after the start (s).
    #[serde(default)]
    pub phase_s: f64,
    /// True attitude error of the camera (roll, pitch, yaw; deg), estimated by the filter.
    #[serde(default)]
    pub attitude_error_deg: [f64; 3],
    /// Detector tilt bias of the camera (roll, pitch; deg).
    #[serde(default)]
    pub tilt_bias_deg: [f64; 2],
    /// Whether the detector knows the sign of the image pitch; without it the camera reports
    /// the pitch magnitude only (an oriented box's aspect ratio gives |pitch|).
    #[serde(default = "default_true")]
    pub pitch_sign_known: bool,
    /// Whether the camera measures range.
    #[serde(default = "default_true")]
    pub range: bool,
    /// Per-camera override of the detection chains.
    #[serde(default)]
    pub detection: Option<DetectionConfig>,
    /// The lens `sim-net render` images this camera through. Observations are bearings and do
    /// not depend on it.
    #[serde(default)]
    pub lens: LensConfig,
}

/// A rendered camera's lens.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum LensConfig {
    /// The paper's linear field-of-view map (eq. uv_fov) over `fov_x_deg` × `fov_y_deg`.
    #[default]
    Fov,
    /// A pinhole with square pixels whose focal length gives `fov_x_deg` across the rendered
    /// width (`fx = fy = (W/2)/tan(fov_x/2)`, principal point at the image centre;
    /// `fov_y_deg` is then implied), with OpenCV's Brown–Conrady distortion.
    Pinhole {
        /// `[k1, k2, p1, p2, k3]` (OpenCV's order); zeros for an ideal lens.
        #[serde(default)]
        distortion: [f64; 5],
    },
}

fn default_path_speed() -> f64 {
    1.0
}
fn default_pointing() -> Pointing {
    Pointing::Fixed
}
fn default_gimbal_lag() -> f64 {
    0.3
}
fn default_fov_x() -> f64 {
    60.0
}
fn default_fov_y() -> f64 {
    33.75
}
fn default_width() -> f64 {
    1920.0
}
fn default_height() -> f64 {
    1080.0
}
fn default_fps() -> f64 {
    30.0
}
fn default_true() -> bool {
    true
}

/// A scenario file that cannot be used.
#[derive(Debug, Error)]
pub enum ScenarioError {
    /// Unreadable file.
    #[error("{path}: {source}")]
    Io {
        /// File.
        path: String,
        /// Cause.
        source: std::io::Error,
    },
    /// Invalid TOML or schema mismatch.
    #[error("{path}: {message}")]
    Parse {
        /// File.
        path: String,
        /// Parser message (names line and field).
        message: String,
    },
    /// A value is out of range.
    #[error("{path}: {source}")]
    Invalid {
        /// File.
        path: String,
        /// What is wrong.
        source: InvalidScenario,
    },
}

/// A scenario value the simulator cannot work with ([`Scenario::validate`]).
#[derive(Debug, Error)]
pub enum InvalidScenario {
    /// A field out of its range (the field, and for some the rule, is named).
    #[error("`{0}` is out of range")]
    OutOfRange(&'static str),
    /// The scenario's `[filter]` table.
    #[error(transparent)]
    Filter(#[from] fusion_center::InvalidConfig),
}

impl Scenario {
    /// Reads and validates a scenario file.
    pub fn load(path: &Path) -> Result<Self, ScenarioError> {
        let p = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|source| ScenarioError::Io {
            path: p.clone(),
            source,
        })?;
        Self::parse(&text).map_err(|e| match e {
            ScenarioError::Parse { message, .. } => ScenarioError::Parse { path: p, message },
            ScenarioError::Invalid { source, .. } => ScenarioError::Invalid { path: p, source },
            other => other,
        })
    }

    /// Parses and validates scenario text.
    pub fn parse(text: &str) -> Result<Self, ScenarioError> {
        let s: Scenario = toml::from_str(text).map_err(|e| ScenarioError::Parse {
            path: String::new(),
            message: e.to_string(),
        })?;
        s.validate().map_err(|source| ScenarioError::Invalid {
            path: String::new(),
            source,
        })?;
        Ok(s)
    }

    /// Checks values the simulator cannot work with.
    pub fn validate(&self) -> Result<(), InvalidScenario> {
        let check = |ok: bool, what: &'static str| {
            if ok {
                Ok(())
            } else {
                Err(InvalidScenario::OutOfRange(what))
            }
        };
        check(
            self.duration_s > 0.0 && self.duration_s <= 86_400.0,
            "duration_s",
        )?;
        check(
            self.truth_rate_hz >= 100.0 && self.truth_rate_hz <= 10_000.0,
            "truth_rate_hz",
        )?;
        check(self.warmup_s >= 0.0, "warmup_s")?;
        check(self.latency_s >= 0.0, "latency_s")?;
        check(self.start_time_ns > 0, "start_time_ns")?;
        check(!self.cameras.is_empty(), "camera (at least one)")?;
        check(!self.variants.is_empty(), "variant (at least one)")?;
        self.trajectory.validate([
            "trajectory.segment_*_s",
            "trajectory.attitude_time_constant_s",
            "trajectory.geofence_half_extent",
        ])?;
        let n = &self.noise;
        check(
            n.pixel_sigma > 0.0 && n.range_sigma_percent > 0.0,
            "noise.pixel_sigma/range_sigma_percent",
        )?;
        check(
            n.roll_sigma_deg > 0.0 && n.pitch_sigma_deg > 0.0,
            "noise.*_sigma_deg",
        )?;
        check(self.tilt_truth.drag_per_s >= 0.0, "tilt_truth.drag_per_s")?;
        self.filter.validate()?;
        crate::targets::validate_targets(self)?;
        let mut ids = std::collections::BTreeSet::new();
        for c in &self.cameras {
            check(
                protocol::observation::is_valid_camera_id(&c.id),
                "camera.id",
            )?;
            check(ids.insert(c.id.clone()), "camera.id (duplicate)")?;
            check(
                c.frame_rate_hz > 0.0 && c.frame_rate_hz <= 1000.0,
                "camera.frame_rate_hz",
            )?;
            check(c.fov_x_deg > 0.0 && c.fov_x_deg < 170.0, "camera.fov_x_deg")?;
            check(c.fov_y_deg > 0.0 && c.fov_y_deg < 170.0, "camera.fov_y_deg")?;
            if let LensConfig::Pinhole { distortion } = &c.lens {
                check(
                    c.fov_x_deg < 150.0
                        && distortion.iter().all(|k| k.is_finite() && k.abs() < 10.0),
                    "camera.lens (pinhole: fov_x_deg < 150, finite |k| < 10)",
                )?;
            }
            check(
                c.width_px >= 16.0 && c.height_px >= 16.0,
                "camera.width_px/height_px",
            )?;
            check(c.gimbal_lag_s > 0.0, "camera.gimbal_lag_s")?;
            check(
                c.path.is_empty() || c.path_speed_mps > 0.0,
                "camera.path_speed_mps",
            )?;
            let d = c.detection.as_ref().unwrap_or(&self.detection);
            check(
                (0.0..1.0).contains(&d.false_probability),
                "detection.false_probability",
            )?;
            check(
                d.true_probability > 0.0 && d.true_probability <= 1.0,
                "detection.true_probability",
            )?;
            check(
                d.mean_loss_frames >= 1.0 && d.mean_false_frames >= 1.0,
                "detection.mean_*_frames",
            )?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn committed_scenarios_parse() {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("scenarios");
        let mut n = 0;
        for entry in std::fs::read_dir(dir).unwrap() {
            let path = entry.unwrap().path();
            if path.extension().is_some_and(|e| e == "toml") {
                Scenario::load(&path).unwrap_or_else(|e| panic!("{e}"));
                n += 1;
            }
        }
        assert!(n >= 2);
    }

    #[test]
    fn unknown_field_and_bad_value_are_named() {
        let err = Scenario::parse(
            "name = \"x\"\nduraton_s = 3\n[[camera]]\nid = \"a\"\nposition = [0,0,0]\n",
        )
        .unwrap_err()
        .to_string();
        assert!(err.contains("duraton_s"), "{err}");
        let err = Scenario::parse(
            "name = \"x\"\nduration_s = -3\n[[camera]]\nid = \"a\"\nposition = [0,0,0]\n",
        )
        .unwrap_err()
        .to_string();
        assert!(err.contains("duration_s"), "{err}");
    }
}
