//! Filter configuration (`fusion.toml`'s `[filter]` table). Every field has a named default, so
//! an empty table is a complete, working configuration.

use protocol::ObjectClass;
use serde::{Deserialize, Serialize};

/// Everything that tunes the augmented UKF.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FilterConfig {
    /// Prediction horizon τ (s) of the published prediction.
    pub tau_s: f64,
    /// Use the image roll/pitch observations. `false` is the paper's baseline.
    pub use_tilt: bool,
    /// Estimate a linear rotor-drag coefficient `k_d` (1/s) in the tilt model.
    pub drag_state: bool,
    /// Estimate a per-camera image roll/pitch bias (detector bias, "relative to first frame"
    /// labels).
    pub tilt_bias_states: bool,
    /// Process noise.
    pub process: ProcessNoiseConfig,
    /// Initialisation and track loss.
    pub init: InitConfig,
    /// Mahalanobis gating.
    pub gate: GateConfig,
    /// Unscented transform scaling.
    pub ukf: UkfConfig,
    /// Most cameras (attitude-error blocks) the filter accepts; further cameras are rejected.
    pub max_cameras: usize,
    /// The detection classes that are fused (`uav`, `bird`, `unknown`). Detections of any
    /// other class are left out of the frame before association, and counted per camera
    /// (`other_class`): a drone/bird detector's birds never start or steer the track. The
    /// default fuses `uav` and `unknown` (background subtraction does not classify).
    pub fused_classes: Vec<ObjectClass>,
}

impl Default for FilterConfig {
    fn default() -> Self {
        Self {
            tau_s: 0.5,
            use_tilt: true,
            drag_state: true,
            tilt_bias_states: true,
            process: ProcessNoiseConfig::default(),
            init: InitConfig::default(),
            gate: GateConfig::default(),
            ukf: UkfConfig::default(),
            max_cameras: 16,
            fused_classes: vec![ObjectClass::Uav, ObjectClass::Unknown],
        }
    }
}

impl FilterConfig {
    /// The paper's baseline: the same filter with tilt observations disabled.
    pub fn baseline(mut self) -> Self {
        self.use_tilt = false;
        self
    }

    /// Checks ranges that would make the filter meaningless; names the offending field.
    pub fn validate(&self) -> Result<(), InvalidConfig> {
        let positive = [
            ("tau_s", self.tau_s >= 0.0 && self.tau_s < 60.0),
            ("process.jerk_psd", self.process.jerk_psd > 0.0),
            (
                "process.jerk_psd_vertical",
                self.process.jerk_psd_vertical > 0.0,
            ),
            (
                "process.adaptive.window_s",
                self.process.adaptive.window_s > 0.0,
            ),
            (
                "process.adaptive.min_scale",
                self.process.adaptive.min_scale > 0.0 && self.process.adaptive.min_scale <= 1.0,
            ),
            (
                "process.adaptive.rise_speedup",
                self.process.adaptive.rise_speedup >= 1.0
                    && self.process.adaptive.rise_speedup <= 100.0,
            ),
            (
                "process.adaptive.max_scale",
                self.process.adaptive.max_scale >= 1.0 && self.process.adaptive.max_scale < 1e6,
            ),
            (
                "process.attitude_rw_deg_per_sqrt_s",
                self.process.attitude_rw_deg_per_sqrt_s >= 0.0,
            ),
            (
                "process.attitude_rw_moving_deg_per_sqrt_s",
                self.process.attitude_rw_moving_deg_per_sqrt_s >= 0.0,
            ),
            (
                "process.attitude_rw_per_camera",
                self.process
                    .attitude_rw_per_camera
                    .values()
                    .all(|v| *v >= 0.0 && v.is_finite()),
            ),
            (
                "process.bias_rw_deg_per_sqrt_s",
                self.process.bias_rw_deg_per_sqrt_s >= 0.0,
            ),
            (
                "process.drag_rw_per_sqrt_s",
                self.process.drag_rw_per_sqrt_s >= 0.0,
            ),
            (
                "init.sigma_velocity_mps",
                self.init.sigma_velocity_mps > 0.0,
            ),
            (
                "init.sigma_acceleration_mps2",
                self.init.sigma_acceleration_mps2 > 0.0,
            ),
            (
                "init.sigma_attitude_deg",
                self.init.sigma_attitude_deg > 0.0,
            ),
            (
                "init.sigma_tilt_bias_deg",
                self.init.sigma_tilt_bias_deg > 0.0,
            ),
            ("init.sigma_drag_per_s", self.init.sigma_drag_per_s > 0.0),
            ("init.lost_after_s", self.init.lost_after_s > 0.0),
            ("init.confirm_window_s", self.init.confirm_window_s > 0.0),
            (
                "gate.soft_probability",
                (0.0..1.0).contains(&self.gate.soft_probability),
            ),
            (
                "gate.hard_probability",
                self.gate.hard_probability > self.gate.soft_probability
                    && self.gate.hard_probability < 1.0,
            ),
            ("gate.soft_inflation", self.gate.soft_inflation >= 1.0),
            ("gate.s_r", self.gate.s_r > 0.0),
            ("gate.epsilon_r", self.gate.epsilon_r >= 0.0),
            ("gate.kappa", self.gate.kappa >= 0.0),
            ("gate.widen_cap_s", self.gate.widen_cap_s >= 0.0),
            ("ukf.alpha", self.ukf.alpha > 0.0),
            ("max_cameras", self.max_cameras >= 1),
            ("fused_classes", !self.fused_classes.is_empty()),
        ];
        for (name, ok) in positive {
            if !ok {
                return Err(InvalidConfig::Filter(name));
            }
        }
        self.process.imm.validate()?;
        Ok(())
    }
}

/// Process noise of the motion and augmented states.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ProcessNoiseConfig {
    /// Power spectral density of the white jerk driving each horizontal axis (m²/s⁵); the
    /// nominal value that the maneuver adaptation scales.
    pub jerk_psd: f64,
    /// The same for the vertical axis (m²/s⁵): rotorcraft climb and descend far more gently
    /// than they turn.
    pub jerk_psd_vertical: f64,
    /// How the filter follows the flight's maneuvers: `adaptive` (one filter whose PSDs
    /// follow the corrections it makes, [`AdaptiveConfig`]), `imm_shared` (the default: an
    /// IMM bank of fixed-PSD target models sharing the camera states, [`ImmConfig`]) or `imm`
    /// (the joint bank: one whole filter per level).
    pub model: ManeuverModel,
    /// Maneuver adaptation of the jerk PSDs (`model = "adaptive"`).
    pub adaptive: AdaptiveConfig,
    /// The model banks' levels (`model = "imm_shared"` or `"imm"`).
    pub imm: ImmConfig,
    /// Random walk of each attitude-error angle of a fixed camera (deg/√s).
    pub attitude_rw_deg_per_sqrt_s: f64,
    /// The same for a moving camera (deg/√s): a gimbal or a camera on a vehicle, recognised
    /// by a nominal pose that changes between its observations. Gimbal encoders, mount
    /// flex and odometry drift make its attitude error wander far more than a fixed mount's.
    pub attitude_rw_moving_deg_per_sqrt_s: f64,
    /// Per-camera override of the attitude random walk (deg/√s), by camera id; wins over
    /// the fixed/moving default.
    pub attitude_rw_per_camera: std::collections::BTreeMap<String, f64>,
    /// Random walk of each tilt bias (deg/√s).
    pub bias_rw_deg_per_sqrt_s: f64,
    /// Random walk of the drag coefficient (1/s/√s).
    pub drag_rw_per_sqrt_s: f64,
}

impl Default for ProcessNoiseConfig {
    fn default() -> Self {
        Self {
            jerk_psd: 5.0,
            jerk_psd_vertical: 1.0,
            model: ManeuverModel::default(),
            adaptive: AdaptiveConfig::default(),
            imm: ImmConfig::default(),
            attitude_rw_deg_per_sqrt_s: 0.0005,
            attitude_rw_moving_deg_per_sqrt_s: 0.002,
            attitude_rw_per_camera: Default::default(),
            bias_rw_deg_per_sqrt_s: 0.01,
            drag_rw_per_sqrt_s: 0.001,
        }
    }
}

/// The estimator that carries the track's maneuvers ([`ProcessNoiseConfig::model`]).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ManeuverModel {
    /// One augmented UKF with covariance-matching PSD adaptation (`crate::adapt`): one
    /// filter's cost, the choice for many cameras (the 100-camera soak runs it).
    Adaptive,
    /// The joint IMM bank (`crate::imm`): one whole augmented UKF per model, camera states
    /// included, mixed before every observation; about 3.5 times the single filter's cost
    /// per update. The default until 2026-12-24.
    Imm,
    /// The IMM over the target states with the camera states shared by the models
    /// (`crate::filter::bank`), the default: as accurate as the joint bank on the scenario
    /// suite and the default scenario, at about two single filters' cost per update (one
    /// sigma-point set per observation, one regression of the target on the camera states);
    /// worse where one camera alone holds a close target for seconds (README, the rendered
    /// pinhole chain). Its cost grows faster with cameras than the single filter's (the
    /// factor of the camera states' covariance, cubic in their number, and the regression on
    /// them, quadratic): for many cameras `adaptive` is the cheaper choice.
    #[default]
    ImmShared,
}

impl ManeuverModel {
    /// The name `fusion.toml` spells it with.
    pub fn name(self) -> &'static str {
        match self {
            Self::Adaptive => "adaptive",
            Self::Imm => "imm",
            Self::ImmShared => "imm_shared",
        }
    }
}

/// The IMM banks' levels (Blom & Bar-Shalom): one model per white-jerk level, mixed before
/// every observation and weighted by its innovation likelihood, the adaptation off — three
/// target models sharing the camera states (`imm_shared`) or three whole augmented UKFs
/// (`imm`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ImmConfig {
    /// Factors applied to the horizontal jerk PSD (`jerk_psd`), one per model, quiet first.
    pub psd_factors: Vec<f64>,
    /// Factors applied to the vertical jerk PSD (`jerk_psd_vertical`), one per model, in the
    /// same order; an empty list uses `psd_factors`. The vertical acceleration is not seen
    /// by the tilt, so its levels span a range of their own.
    pub vertical_factors: Vec<f64>,
    /// Mean time a model stays in force (s).
    pub sojourn_s: f64,
    /// The probability that a roll or pitch the tilt gate left out of the fusion is an
    /// outlier (a near-square box's wrong roll) rather than a maneuver one of the models did
    /// not expect. The shared-camera bank (`imm_shared`) weighs each model with the
    /// likelihood of all the detection's components, as a mixture: with this probability
    /// such a tilt is uniform over its range (π; a magnitude-only pitch π/2) and only the
    /// fused components count, so a
    /// gross outlier cannot move the model probabilities while a maneuver's tilt still
    /// does. 0 weighs every component as Gaussian. (The joint bank, `imm`, weighs all
    /// components as Gaussian.)
    pub tilt_outlier_probability: f64,
}

impl Default for ImmConfig {
    /// Three levels: horizontal 0.5, 3 and 12 m²/s⁵ and vertical 0.2, 1 and 4 m²/s⁵ with
    /// the default PSDs (5 and 1), spanning the scenario suite's oracles; a 4 s sojourn; a
    /// 0.1 % chance that a gated-out tilt is an outlier (1 % cost the two-camera flight 4 % of
    /// its mean error: its maneuvers' tilts are often gated out).
    fn default() -> Self {
        Self {
            psd_factors: vec![0.1, 0.6, 2.4],
            vertical_factors: vec![0.2, 1.0, 4.0],
            sojourn_s: 4.0,
            tilt_outlier_probability: 0.001,
        }
    }
}

impl ImmConfig {
    /// The (horizontal, vertical) PSD factors of each model.
    pub fn factors(&self) -> Vec<(f64, f64)> {
        if self.vertical_factors.is_empty() {
            self.psd_factors.iter().map(|f| (*f, *f)).collect()
        } else {
            self.psd_factors
                .iter()
                .copied()
                .zip(self.vertical_factors.iter().copied())
                .collect()
        }
    }

    /// Checks the bank: at least one model, finite positive factors, one vertical factor per
    /// model (or none), a finite positive sojourn.
    pub fn validate(&self) -> Result<(), InvalidConfig> {
        let factor_ok = |f: &f64| f.is_finite() && *f > 0.0;
        if self.psd_factors.is_empty() || !self.psd_factors.iter().all(factor_ok) {
            return Err(InvalidConfig::Range {
                field: "process.imm.psd_factors",
                rule: "at least one factor, each finite and positive",
            });
        }
        if !(self.vertical_factors.is_empty()
            || (self.vertical_factors.len() == self.psd_factors.len()
                && self.vertical_factors.iter().all(factor_ok)))
        {
            return Err(InvalidConfig::Range {
                field: "process.imm.vertical_factors",
                rule: "empty, or one finite positive factor per psd_factors entry",
            });
        }
        if !(self.sojourn_s.is_finite() && self.sojourn_s > 0.0) {
            return Err(InvalidConfig::Range {
                field: "process.imm.sojourn_s",
                rule: "finite and positive",
            });
        }
        if !(0.0..1.0).contains(&self.tilt_outlier_probability) {
            return Err(InvalidConfig::Range {
                field: "process.imm.tilt_outlier_probability",
                rule: "at least 0 and below 1",
            });
        }
        Ok(())
    }
}

/// Maneuver adaptation: the filter scales its horizontal and vertical jerk PSDs so that the
/// corrections it makes to the acceleration match the size it predicts for them
/// (covariance matching, a Sage–Husa/Mehra-style estimator on the acceleration states). A
/// maneuver the model did not expect makes the corrections too large and the PSD grows; a
/// steady flight makes them small and it shrinks, so the filter is quiet in cruise and quick
/// in turns without a per-flight tuning.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct AdaptiveConfig {
    /// Adapt the jerk PSDs. `false` keeps them at their configured values.
    pub enabled: bool,
    /// Time constant of the running correction energies and of the scale's response (s).
    pub window_s: f64,
    /// Smallest scale of the configured PSD.
    pub min_scale: f64,
    /// Largest scale of the configured PSD.
    pub max_scale: f64,
    /// How many times faster the scale rises than it falls: a maneuver must not be lagged
    /// through, a quiet spell may be trusted slowly.
    pub rise_speedup: f64,
    /// Adapt the vertical PSD from the vertical corrections alone. `false` (default) scales
    /// both PSDs by one factor from the pooled corrections: the vertical acceleration is
    /// weakly observed (tilt sees the thrust's direction, not its magnitude), and on its own
    /// its scale wandered to the clamp on the suite.
    pub separate_vertical: bool,
}

impl Default for AdaptiveConfig {
    fn default() -> Self {
        Self {
            enabled: true,
            window_s: 2.0,
            min_scale: 0.3,
            max_scale: 20.0,
            rise_speedup: 10.0,
            separate_vertical: false,
        }
    }
}

/// Initial covariance, track confirmation and loss.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct InitConfig {
    /// Initial velocity standard deviation per axis (m/s); the initial velocity is zero.
    pub sigma_velocity_mps: f64,
    /// Initial acceleration standard deviation per axis (m/s²); the initial acceleration is zero.
    pub sigma_acceleration_mps2: f64,
    /// Prior standard deviation of each camera attitude-error angle (deg).
    pub sigma_attitude_deg: f64,
    /// Prior standard deviation of each tilt bias (deg).
    pub sigma_tilt_bias_deg: f64,
    /// Initial drag coefficient (1/s).
    pub drag_initial_per_s: f64,
    /// Prior standard deviation of the drag coefficient (1/s).
    pub sigma_drag_per_s: f64,
    /// A candidate from one detection must be confirmed by another within this time (s).
    pub confirm_window_s: f64,
    /// Require the confirming detection to come from a different camera once two cameras
    /// have reported (protects the start against a persistent false detection).
    pub require_second_camera: bool,
    /// Largest target speed assumed while confirming a candidate (m/s).
    pub max_speed_mps: f64,
    /// Without an accepted update for this long (s), the track is dropped and re-initialised;
    /// camera attitude, bias and drag states are kept.
    pub lost_after_s: f64,
}

impl Default for InitConfig {
    fn default() -> Self {
        Self {
            sigma_velocity_mps: 8.0,
            sigma_acceleration_mps2: 4.0,
            sigma_attitude_deg: 2.0,
            sigma_tilt_bias_deg: 4.0,
            drag_initial_per_s: 0.0,
            sigma_drag_per_s: 0.3,
            confirm_window_s: 1.0,
            require_second_camera: true,
            max_speed_mps: 30.0,
            lost_after_s: 3.0,
        }
    }
}

/// Mahalanobis gating of the geometric sub-block (paper section 4.5, with defect 4 fixed).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct GateConfig {
    /// χ² probability of the soft threshold γ_soft.
    pub soft_probability: f64,
    /// χ² probability of the hard threshold γ_hard.
    pub hard_probability: f64,
    /// Factor on the measurement covariance (geometric and tilt) of a soft-gated block.
    pub soft_inflation: f64,
    /// Scale `s_R` on the measurement covariance inside `R_eff`.
    pub s_r: f64,
    /// Regulariser `ε_R` added to the diagonal of `R_eff`.
    pub epsilon_r: f64,
    /// Gain κ of the time-since-last-valid position widening (paper eq. Ppos). The time is
    /// that since the track's last accepted update from any camera, not since this camera's:
    /// `R_eff` already holds the filter's predicted covariance (defect 4), and one camera's gap
    /// while the others keep the track says nothing about the target — unless the camera is
    /// locked out (`lockout_frames`).
    pub kappa: f64,
    /// The time since the camera's last valid detection is capped at this value (s) in eq. Ppos.
    pub widen_cap_s: f64,
    /// A camera whose best detection failed the hard gate on this many consecutive frames
    /// while other cameras kept the track is *locked out*: the filter, not the camera, is then
    /// the likely culprit (a maneuver only this camera's geometry sees, or its drifted
    /// attitude), so its gate widens with the time since its own last accepted update, as in
    /// the paper's eq. Ppos. A camera that merely saw nothing keeps the track's time. 0 turns
    /// it off. 8 frames, not 3: with 3, persistent false boxes of the real detector in the
    /// rendered pinhole chain (`tests/tests/edge.rs`) got through (tilt E_cum 13.3 → 15.7 m·s),
    /// while the suite's lock-outs last 15–20 frames.
    pub lockout_frames: u32,
}

impl Default for GateConfig {
    fn default() -> Self {
        Self {
            soft_probability: 0.99,
            hard_probability: 0.999,
            soft_inflation: 10.0,
            s_r: 1.0,
            epsilon_r: 1e-12,
            kappa: 1.0,
            widen_cap_s: 0.5,
            lockout_frames: 8,
        }
    }
}

/// Scaled unscented transform parameters (α, β, κ).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct UkfConfig {
    /// Spread α of the sigma points.
    pub alpha: f64,
    /// Prior-distribution parameter β (2 is optimal for Gaussians).
    pub beta: f64,
    /// Secondary scaling κ.
    pub kappa: f64,
}

impl Default for UkfConfig {
    fn default() -> Self {
        Self {
            alpha: 0.5,
            beta: 2.0,
            kappa: 0.0,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn empty_toml_is_the_default_and_valid() {
        let cfg: FilterConfig = toml::from_str("").unwrap();
        assert_eq!(cfg, FilterConfig::default());
        cfg.validate().unwrap();
    }

    #[test]
    fn unknown_field_is_rejected() {
        let err = toml::from_str::<FilterConfig>("tua_s = 0.4").unwrap_err();
        assert!(err.to_string().contains("tua_s"), "{err}");
    }

    /// Issue 13: `config` validates the signing keys exactly as `run` parses them.
    #[test]
    fn signing_keys_are_part_of_validation() {
        let bad = format!("[signing.public_keys]\ncam1 = \"a{}a\"\n", "é".repeat(31));
        let cfg: FusionConfig = toml::from_str(&bad).unwrap();
        let err = cfg.validate().unwrap_err().to_string();
        assert!(
            err.contains("signing.public_keys.cam1") && err.contains("not a hex digit"),
            "{err}"
        );
        #[cfg(feature = "service")]
        {
            let refused = crate::service::Fusion::new(&cfg, "n", 1.0)
                .err()
                .map(|e| e.to_string());
            assert_eq!(
                refused,
                Some(err),
                "the fusion center refuses it with the same message"
            );
        }
        let signer = protocol::signing::CameraSigner::from_seed(&[3; 32]);
        let ok = format!(
            "[signing.public_keys]\ncam1 = \"{}\"\n",
            signer.public_hex()
        );
        toml::from_str::<FusionConfig>(&ok)
            .unwrap()
            .validate()
            .unwrap();
    }

    /// `max_queue_wait_s`: positive, `inf` for no limit; zero, negative and NaN are refused
    /// by name.
    #[test]
    fn the_queue_wait_limit_is_positive_or_infinite() {
        let parse = |v: &str| toml::from_str::<FusionConfig>(&format!("max_queue_wait_s = {v}"));
        for ok in ["0.2", "inf"] {
            parse(ok).unwrap().validate().unwrap();
        }
        for bad in ["0.0", "-1.0", "nan"] {
            let err = parse(bad).unwrap().validate().unwrap_err().to_string();
            assert!(err.contains("max_queue_wait_s"), "{bad}: {err}");
        }
    }

    #[test]
    fn out_of_range_is_named() {
        let cfg: FilterConfig = toml::from_str("[gate]\nhard_probability = 0.5").unwrap();
        let err = cfg.validate().unwrap_err();
        assert!(matches!(
            err,
            InvalidConfig::Filter("gate.hard_probability")
        ));
        assert_eq!(
            err.to_string(),
            "filter config: `gate.hard_probability` is out of range"
        );
    }
}

/// The whole `fusion.toml` of a fusion-center process.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FusionConfig {
    /// Site name (Zenoh key segment).
    pub site: String,
    /// Capture-time horizon of the reorder buffer (s): older observations are dropped, counted.
    pub reorder_horizon_s: f64,
    /// Longest a received sample may wait for the filter (s): one that waited longer is shed
    /// unprocessed, counted (the status's `shed`) and logged. It bounds how stale the fused
    /// input, and so the live track, can get when the fusion center falls behind; `inf` keeps
    /// everything (then only a full receive queue sheds).
    pub max_queue_wait_s: f64,
    /// Cameras allowed to feed the filter; empty: any valid camera id (up to
    /// `filter.max_cameras`). Observations of other cameras are rejected and counted.
    pub cameras: Vec<String>,
    /// Observation signatures (`protocol::signing`).
    pub signing: SigningConfig,
    /// Camera clock-step detection.
    pub clock: crate::clock::ClockConfig,
    /// Periodic state snapshot, restored at start.
    pub snapshot: SnapshotConfig,
    /// The filter.
    pub filter: FilterConfig,
    /// Track management of the multi-target tracker (`fusion-center replay --multi`); each
    /// of its tracks runs `filter`.
    pub multi: crate::multi::MultiConfig,
}

/// Where and how often the fusion center saves its state, so that a restarted process carries
/// on with the track instead of initialising again.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SnapshotConfig {
    /// Snapshot file (written atomically; restored at start when it exists and fits this
    /// configuration). Empty: no snapshots.
    pub path: std::path::PathBuf,
    /// Seconds between snapshots.
    pub every_s: f64,
}

impl Default for SnapshotConfig {
    fn default() -> Self {
        Self {
            path: std::path::PathBuf::new(),
            every_s: 1.0,
        }
    }
}

/// Which cameras must sign their observations, with what keys.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SigningConfig {
    /// Public key (64 hex digits, `fusion-center keygen`) of each camera that signs; its
    /// observations must carry a valid signature.
    pub public_keys: std::collections::BTreeMap<String, String>,
    /// Also refuse unsigned observations of cameras without a key here.
    pub require_all: bool,
    /// A signed observation whose sequence number is this far behind the camera's newest and
    /// whose capture time is not newer is a replay (a restarted camera starts its sequence
    /// again, but with newer capture times).
    pub replay_window: u64,
}

impl SigningConfig {
    /// The parsed public keys (`signing.public_keys.<camera>` names a bad entry). The fusion
    /// center uses these; [`FusionConfig::validate`] runs the same parse so that `config`
    /// refuses what `run` would.
    pub fn keys(
        &self,
    ) -> Result<std::collections::BTreeMap<String, protocol::signing::CameraKey>, InvalidConfig>
    {
        self.public_keys
            .iter()
            .map(|(camera, hex)| {
                protocol::signing::CameraKey::from_hex(
                    hex,
                    &format!("signing.public_keys.{camera}"),
                )
                .map(|key| (camera.clone(), key))
                .map_err(InvalidConfig::Key)
            })
            .collect()
    }
}

impl Default for SigningConfig {
    fn default() -> Self {
        Self {
            public_keys: Default::default(),
            require_all: false,
            replay_window: 1024,
        }
    }
}

impl Default for FusionConfig {
    fn default() -> Self {
        Self {
            site: "default".to_string(),
            reorder_horizon_s: 2.0,
            max_queue_wait_s: 2.0,
            cameras: Vec::new(),
            signing: SigningConfig::default(),
            clock: crate::clock::ClockConfig::default(),
            snapshot: SnapshotConfig::default(),
            filter: FilterConfig::default(),
            multi: crate::multi::MultiConfig::default(),
        }
    }
}

/// A configuration value that cannot be used; the message names the field.
#[derive(Debug, thiserror::Error)]
pub enum InvalidConfig {
    /// A `[filter]` field out of its range.
    #[error("filter config: `{0}` is out of range")]
    Filter(&'static str),
    /// Another field out of its range.
    #[error("`{field}` must be {rule}")]
    Range {
        /// The field, e.g. `clock.step_s`.
        field: &'static str,
        /// The range it must be in.
        rule: &'static str,
    },
    /// A signing key that cannot be used (the entry and the problem are named).
    #[error(transparent)]
    Key(protocol::signing::KeyError),
}

/// A configuration file that could not be used.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// Unreadable file.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: std::path::PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// Not valid TOML or not matching the schema (the message names line and field).
    #[error("{path}: {message}")]
    Parse {
        /// The file.
        path: std::path::PathBuf,
        /// Parser message.
        message: String,
    },
    /// A value is out of range, or a signing key is unusable.
    #[error("{path}: {source}")]
    Invalid {
        /// The file.
        path: std::path::PathBuf,
        /// What is wrong.
        source: InvalidConfig,
    },
}

impl FusionConfig {
    /// Checks everything [`FusionConfig::load`] checks: ranges, the site name and that every
    /// signing key parses (exactly as the fusion center parses them at start).
    pub fn validate(&self) -> Result<(), InvalidConfig> {
        self.filter.validate()?;
        self.multi.validate()?;
        self.clock.validate()?;
        if !(self.snapshot.every_s.is_finite() && self.snapshot.every_s > 0.0) {
            return Err(InvalidConfig::Range {
                field: "snapshot.every_s",
                rule: "> 0",
            });
        }
        if !(self.reorder_horizon_s >= 0.0 && self.reorder_horizon_s <= 60.0) {
            return Err(InvalidConfig::Range {
                field: "reorder_horizon_s",
                rule: "in [0, 60]",
            });
        }
        if self.max_queue_wait_s.is_nan() || self.max_queue_wait_s <= 0.0 {
            return Err(InvalidConfig::Range {
                field: "max_queue_wait_s",
                rule: "> 0 (inf: no limit)",
            });
        }
        if !protocol::observation::is_valid_camera_id(&self.site) {
            return Err(InvalidConfig::Range {
                field: "site",
                rule: "1..=64 characters of [A-Za-z0-9_-]",
            });
        }
        self.signing.keys()?;
        Ok(())
    }

    /// Reads and validates a `fusion.toml` ([`FusionConfig::validate`]).
    pub fn load(path: &std::path::Path) -> Result<Self, ConfigError> {
        let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        let cfg: FusionConfig = toml::from_str(&text).map_err(|e| ConfigError::Parse {
            path: path.to_path_buf(),
            message: e.to_string(),
        })?;
        cfg.validate().map_err(|source| ConfigError::Invalid {
            path: path.to_path_buf(),
            source,
        })?;
        Ok(cfg)
    }
}
