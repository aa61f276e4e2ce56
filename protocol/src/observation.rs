//! The observation an edge node publishes for one processed frame, and its validation.

use crate::geometry::CameraPose;
use crate::ids::{CameraId, CaptureTime, Seq};
use nalgebra::{Quaternion, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};
use thiserror::Error;

/// Most detections one observation may carry; more is treated as hostile input.
pub const MAX_DETECTIONS: usize = 64;

/// A measured value with its one-sigma standard deviation, in SI units.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Measured {
    /// The measurement.
    pub value: f64,
    /// Its standard deviation (same unit, > 0).
    pub sigma: f64,
}

impl Measured {
    /// Makes a measurement.
    pub fn new(value: f64, sigma: f64) -> Self {
        Self { value, sigma }
    }
}

/// What a detector says a detection is. The fusion center fuses only the classes its
/// `[filter] fused_classes` names (by default `uav` and `unknown`), so a drone/bird model's
/// birds never steer the track.
#[derive(
    Debug, Clone, Copy, Default, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize,
)]
#[serde(rename_all = "snake_case")]
pub enum ObjectClass {
    /// A rotorcraft or other UAV: the target.
    Uav,
    /// A bird: a look-alike that must not be fused.
    Bird,
    /// A detector that does not classify (background subtraction), or a model class that is
    /// neither of the above.
    #[default]
    Unknown,
}

impl ObjectClass {
    /// The class a detector's class name stands for: `drone`, `uav`, `quadcopter`,
    /// `multirotor`, `hexacopter` or `rotorcraft` (any case, also inside a longer name such as
    /// `fixed_wing_uav`) are [`ObjectClass::Uav`], a name with `bird` is [`ObjectClass::Bird`],
    /// anything else [`ObjectClass::Unknown`].
    pub fn from_name(name: &str) -> ObjectClass {
        let n = name.to_ascii_lowercase();
        const UAV: [&str; 6] = [
            "drone",
            "uav",
            "quadcopter",
            "multirotor",
            "hexacopter",
            "rotorcraft",
        ];
        if n.contains("bird") {
            ObjectClass::Bird
        } else if UAV.iter().any(|u| n.contains(u)) {
            ObjectClass::Uav
        } else {
            ObjectClass::Unknown
        }
    }

    /// The class's name on the wire's JSON and in CSV files (`uav`, `bird`, `unknown`).
    pub fn as_str(self) -> &'static str {
        match self {
            ObjectClass::Uav => "uav",
            ObjectClass::Bird => "bird",
            ObjectClass::Unknown => "unknown",
        }
    }

    /// The class a name from [`ObjectClass::as_str`] stands for.
    pub fn parse(name: &str) -> Option<ObjectClass> {
        [ObjectClass::Uav, ObjectClass::Bird, ObjectClass::Unknown]
            .into_iter()
            .find(|c| c.as_str() == name)
    }
}

/// One detection of a candidate target in a frame: its bearing, and optionally its range and
/// image-domain tilt (paper eq. z_block, with bearings in radians instead of pixels).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Detection {
    /// Azimuth in the camera frame (rad).
    pub az: Measured,
    /// Elevation in the camera frame (rad).
    pub el: Measured,
    /// Range (m), when the camera measures it.
    pub range: Option<Measured>,
    /// Image roll (rad, π-periodic), when the detector gives it.
    pub roll: Option<Measured>,
    /// Image pitch (rad), when the detector gives it with its sign.
    pub pitch: Option<Measured>,
    /// Magnitude of the image pitch `|pitch|` (rad, in `[0, π/2]`), when the detector knows
    /// it without the sign (an oriented box's aspect ratio does). Ignored when `pitch` is set.
    pub pitch_abs: Option<Measured>,
    /// Detector confidence in `[0, 1]`.
    pub confidence: f64,
    /// What the detector says it is (schema v4).
    pub class: ObjectClass,
}

/// Everything one camera reports about one processed frame. An empty detection list means
/// "looked and saw nothing", which differs from a lost message.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Observation {
    /// Camera that produced it.
    pub camera: CameraId,
    /// Per-camera sequence number.
    pub seq: Seq,
    /// Capture time of the frame.
    pub t_capture: CaptureTime,
    /// Nominal camera centre at capture time (world NED, m).
    pub cam_position: [f64; 3],
    /// Nominal `world_from_cam` unit quaternion at capture time, `[w, x, y, z]`.
    pub world_from_cam: [f64; 4],
    /// Detections in this frame (possibly none).
    pub detections: Vec<Detection>,
}

/// Why an observation was rejected by validation.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum ValidationError {
    /// A field holds NaN or ±inf.
    #[error("field `{field}` is not finite")]
    NotFinite {
        /// Name of the field.
        field: &'static str,
    },
    /// A standard deviation is zero, negative or not finite.
    #[error("sigma of `{field}` must be positive and finite, got {sigma}")]
    BadSigma {
        /// Name of the measured field.
        field: &'static str,
        /// The offending value.
        sigma: f64,
    },
    /// The camera quaternion is not of unit length.
    #[error("camera quaternion has norm {norm}, expected 1")]
    NonUnitQuaternion {
        /// Its norm.
        norm: f64,
    },
    /// A value lies outside its physical range.
    #[error("field `{field}` = {value} is outside its valid range")]
    OutOfRange {
        /// Name of the field.
        field: &'static str,
        /// The offending value.
        value: f64,
    },
    /// The camera id is empty or too long.
    #[error("camera id must be 1..=64 characters of [A-Za-z0-9_-]")]
    BadCameraId,
    /// The capture time is not positive.
    #[error("capture time {0} ns is not after the Unix epoch")]
    BadCaptureTime(i64),
    /// Too many detections in one frame.
    #[error("{0} detections in one observation (limit {MAX_DETECTIONS})")]
    TooManyDetections(usize),
}

/// Tolerance on the norm of a camera quaternion (files print a finite number of digits).
pub const QUATERNION_NORM_TOLERANCE: f64 = 1e-4;

fn check_finite(field: &'static str, v: f64) -> Result<(), ValidationError> {
    if v.is_finite() {
        Ok(())
    } else {
        Err(ValidationError::NotFinite { field })
    }
}

fn check_measured(
    field: &'static str,
    m: &Measured,
    range: std::ops::RangeInclusive<f64>,
) -> Result<(), ValidationError> {
    check_finite(field, m.value)?;
    if !(m.sigma.is_finite() && m.sigma > 0.0) {
        return Err(ValidationError::BadSigma {
            field,
            sigma: m.sigma,
        });
    }
    if !range.contains(&m.value) {
        return Err(ValidationError::OutOfRange {
            field,
            value: m.value,
        });
    }
    Ok(())
}

/// Whether a camera id is acceptable: 1..=64 characters of `[A-Za-z0-9_-]` (it becomes a Zenoh
/// key segment and a CSV field).
pub fn is_valid_camera_id(id: &str) -> bool {
    (1..=64).contains(&id.len())
        && id
            .bytes()
            .all(|b| b.is_ascii_alphanumeric() || b == b'_' || b == b'-')
}

impl Detection {
    /// Checks every field for finiteness, positive sigmas and physical ranges.
    pub fn validate(&self) -> Result<(), ValidationError> {
        use std::f64::consts::{FRAC_PI_2, PI};
        check_measured("az", &self.az, -PI..=PI)?;
        check_measured("el", &self.el, -FRAC_PI_2..=FRAC_PI_2)?;
        if let Some(r) = &self.range {
            check_measured("range", r, 0.0..=1.0e6)?;
        }
        if let Some(r) = &self.roll {
            check_measured("roll", r, -PI..=PI)?;
        }
        if let Some(p) = &self.pitch {
            check_measured("pitch", p, -FRAC_PI_2..=FRAC_PI_2)?;
        }
        if let Some(p) = &self.pitch_abs {
            check_measured("pitch_abs", p, 0.0..=FRAC_PI_2)?;
        }
        check_finite("confidence", self.confidence)?;
        if !(0.0..=1.0).contains(&self.confidence) {
            return Err(ValidationError::OutOfRange {
                field: "confidence",
                value: self.confidence,
            });
        }
        Ok(())
    }
}

impl Observation {
    /// Checks the whole observation; a valid one can be fed to the filter without further checks.
    pub fn validate(&self) -> Result<(), ValidationError> {
        if !is_valid_camera_id(self.camera.as_str()) {
            return Err(ValidationError::BadCameraId);
        }
        if self.t_capture.ns() <= 0 {
            return Err(ValidationError::BadCaptureTime(self.t_capture.ns()));
        }
        for (i, c) in self.cam_position.iter().enumerate() {
            check_finite(["cam_x", "cam_y", "cam_z"][i], *c)?;
        }
        for (i, q) in self.world_from_cam.iter().enumerate() {
            check_finite(["cam_qw", "cam_qx", "cam_qy", "cam_qz"][i], *q)?;
        }
        let norm = self
            .world_from_cam
            .iter()
            .map(|q| q * q)
            .sum::<f64>()
            .sqrt();
        if (norm - 1.0).abs() > QUATERNION_NORM_TOLERANCE {
            return Err(ValidationError::NonUnitQuaternion { norm });
        }
        if self.detections.len() > MAX_DETECTIONS {
            return Err(ValidationError::TooManyDetections(self.detections.len()));
        }
        self.detections.iter().try_for_each(Detection::validate)
    }

    /// The nominal camera pose carried by the observation (quaternion renormalised).
    pub fn nominal_pose(&self) -> CameraPose {
        let [w, x, y, z] = self.world_from_cam;
        CameraPose::new(
            Vector3::from(self.cam_position),
            UnitQuaternion::from_quaternion(Quaternion::new(w, x, y, z)),
        )
    }
}

/// Converts a rotation to the `[w, x, y, z]` layout used on the wire.
pub fn quaternion_to_wxyz(q: &UnitQuaternion<f64>) -> [f64; 4] {
    [q.w, q.i, q.j, q.k]
}

#[cfg(test)]
mod tests {
    use super::*;

    pub(crate) fn sample() -> Observation {
        Observation {
            camera: CameraId::new("cam1"),
            seq: Seq(7),
            t_capture: CaptureTime(1_700_000_000_000_000_000),
            cam_position: [1.0, 2.0, -1.5],
            world_from_cam: [1.0, 0.0, 0.0, 0.0],
            detections: vec![Detection {
                az: Measured::new(0.1, 0.001),
                el: Measured::new(-0.05, 0.001),
                range: Some(Measured::new(80.0, 2.0)),
                roll: Some(Measured::new(0.2, 0.03)),
                pitch: None,
                pitch_abs: None,
                confidence: 0.9,
                class: ObjectClass::Uav,
            }],
        }
    }

    #[test]
    fn valid_sample_passes() {
        sample().validate().unwrap();
    }

    #[test]
    fn nan_negative_sigma_and_bad_quaternion_are_rejected() {
        let mut o = sample();
        o.detections[0].az.value = f64::NAN;
        assert_eq!(
            o.validate(),
            Err(ValidationError::NotFinite { field: "az" })
        );
        let mut o = sample();
        o.detections[0].range = Some(Measured::new(80.0, -1.0));
        assert!(matches!(
            o.validate(),
            Err(ValidationError::BadSigma { field: "range", .. })
        ));
        let mut o = sample();
        o.world_from_cam = [1.0, 0.1, 0.0, 0.0];
        assert!(matches!(
            o.validate(),
            Err(ValidationError::NonUnitQuaternion { .. })
        ));
        let mut o = sample();
        o.cam_position[2] = f64::INFINITY;
        assert_eq!(
            o.validate(),
            Err(ValidationError::NotFinite { field: "cam_z" })
        );
        let mut o = sample();
        o.camera = CameraId::new("cam/1");
        assert_eq!(o.validate(), Err(ValidationError::BadCameraId));
        let mut o = sample();
        o.t_capture = CaptureTime(-5);
        assert_eq!(o.validate(), Err(ValidationError::BadCaptureTime(-5)));
    }
}
