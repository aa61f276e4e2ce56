//! Loading an edge-node config and the range checks the type system cannot express.

use super::*;

/// An edge-node config value out of its valid range ([`EdgeConfig::validate`]); the message
/// names the field and the value.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum InvalidEdgeConfig {
    /// A camera id or site that cannot be a Zenoh key segment.
    #[error("{what} `{value}` is not a valid key segment")]
    KeySegment {
        /// `camera id` or `site`.
        what: &'static str,
        /// The value.
        value: String,
    },
    /// A value that must be finite and positive.
    #[error("{field} must be positive, got {value}")]
    NotPositive {
        /// The field.
        field: &'static str,
        /// The value.
        value: f64,
    },
    /// A value that must be finite and non-negative.
    #[error("{field} must be finite and >= 0, got {value}")]
    Negative {
        /// The field.
        field: &'static str,
        /// The value.
        value: f64,
    },
    /// More than five distortion coefficients.
    #[error("model.distortion has at most 5 coefficients")]
    Distortion,
    /// A value outside its allowed interval `[min, max)`.
    #[error("{field} must be finite and in [{min}, {max}), got {value}")]
    OutOfRange {
        /// The field.
        field: &'static str,
        /// The value.
        value: f64,
        /// Smallest allowed value.
        min: f64,
        /// Values from this one up are rejected.
        max: f64,
    },
    /// A fixed attitude that is not a unit quaternion.
    #[error("extrinsics.world_from_cam_wxyz must be a unit quaternion (norm {0})")]
    NotUnit(f64),
    /// A `[roi]` value out of range.
    #[error("{field} must be {must}, got {value}")]
    Roi {
        /// The field.
        field: &'static str,
        /// The value.
        value: f64,
        /// What it must be.
        must: &'static str,
    },
    /// `[roi]` with a detector that does not take crops.
    #[error(
        "[roi] needs the yolo detector (the motion detector models the whole frame's background)"
    )]
    RoiNeedsYolo,
}

impl EdgeConfig {
    /// Reads and checks a config file.
    pub fn load(path: &Path) -> Result<Self, ConfigError> {
        let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        let cfg: EdgeConfig = toml::from_str(&text).map_err(|source| ConfigError::Parse {
            path: path.to_path_buf(),
            source,
        })?;
        cfg.validate().map_err(|source| ConfigError::Range {
            path: path.to_path_buf(),
            source,
        })?;
        Ok(cfg)
    }

    /// Range checks the type system cannot express.
    pub fn validate(&self) -> Result<(), InvalidEdgeConfig> {
        if !protocol::observation::is_valid_camera_id(&self.camera) {
            return Err(InvalidEdgeConfig::KeySegment {
                what: "camera id",
                value: self.camera.clone(),
            });
        }
        if !protocol::observation::is_valid_camera_id(&self.site) {
            return Err(InvalidEdgeConfig::KeySegment {
                what: "site",
                value: self.site.clone(),
            });
        }
        let positive = |field: &'static str, value: f64| {
            if value.is_finite() && value > 0.0 {
                Ok(())
            } else {
                Err(InvalidEdgeConfig::NotPositive { field, value })
            }
        };
        match &self.model {
            CameraModelConfig::Fov {
                fov_x_deg,
                fov_y_deg,
                width,
                height,
            } => {
                positive("model.fov_x_deg", *fov_x_deg)?;
                positive("model.fov_y_deg", *fov_y_deg)?;
                positive("model.width", f64::from(*width))?;
                positive("model.height", f64::from(*height))?;
            }
            CameraModelConfig::Pinhole {
                fx,
                fy,
                width,
                height,
                distortion,
                ..
            } => {
                positive("model.fx", *fx)?;
                positive("model.fy", *fy)?;
                positive("model.width", f64::from(*width))?;
                positive("model.height", f64::from(*height))?;
                if distortion.len() > 5 {
                    return Err(InvalidEdgeConfig::Distortion);
                }
            }
            CameraModelConfig::Calibration { .. } | CameraModelConfig::CameraInfo { .. } => {}
        }
        match &self.source {
            SourceConfig::Images { fps, .. } => positive("source.fps", *fps)?,
            SourceConfig::File { fps: Some(f), .. } => positive("source.fps", *f)?,
            _ => {}
        }
        let within = |field: &'static str, value: f64, max: f64| {
            if value.is_finite() && (0.0..max).contains(&value) {
                Ok(())
            } else {
                Err(InvalidEdgeConfig::OutOfRange {
                    field,
                    value,
                    min: 0.0,
                    max,
                })
            }
        };
        within("capture.latency_s", self.capture.latency_s, MAX_LATENCY_S)?;
        match &self.extrinsics {
            ExtrinsicsConfig::Fixed {
                world_from_cam_wxyz: Some(q),
                ..
            } => {
                let n = q.iter().map(|x| x * x).sum::<f64>().sqrt();
                if (n - 1.0).abs() > 1e-6 {
                    return Err(InvalidEdgeConfig::NotUnit(n));
                }
            }
            ExtrinsicsConfig::Mobile {
                history_s,
                max_gap_s,
                extrapolate_max_s,
                ..
            } => {
                positive("extrinsics.history_s", *history_s)?;
                positive("extrinsics.max_gap_s", *max_gap_s)?;
                within(
                    "extrinsics.extrapolate_max_s",
                    *extrapolate_max_s,
                    MAX_POSE_EXTRAPOLATION_S,
                )?;
            }
            _ => {}
        }
        if let RangeConfig::Span {
            span_m,
            sigma_fraction,
        } = &self.range
        {
            positive("range.span_m", *span_m)?;
            positive("range.sigma_fraction", *sigma_fraction)?;
        }
        positive("measurement.sigma_px", self.measurement.sigma_px)?;
        positive("tilt.k_w", self.tilt.k_w)?;
        positive("tilt.k_h", self.tilt.k_h)?;
        positive("tilt.sigma_roll_deg", self.tilt.sigma_roll_deg)?;
        positive("tilt.sigma_pitch_abs_deg", self.tilt.sigma_pitch_abs_deg)?;
        positive("tilt.sigma_px", self.tilt.sigma_px)?;
        if !(self.tilt.sigma_rel.is_finite() && self.tilt.sigma_rel >= 0.0) {
            return Err(InvalidEdgeConfig::Negative {
                field: "tilt.sigma_rel",
                value: self.tilt.sigma_rel,
            });
        }
        if let DetectorConfig::Motion(m) = &self.detector {
            positive("detector.min_area", m.min_area)?;
            positive("detector.max_area_fraction", m.max_area_fraction)?;
        }
        if let Some(roi) = &self.roi {
            if let Some((field, value, must)) = roi.invalid() {
                return Err(InvalidEdgeConfig::Roi { field, value, must });
            }
            if !matches!(self.detector, DetectorConfig::Yolo { .. }) {
                return Err(InvalidEdgeConfig::RoiNeedsYolo);
            }
        }
        Ok(())
    }
}
