//! Pose of a mobile camera's carrier (`tiltfuse/<site>/pose/<camera>`): robot odometry plus
//! gimbal encoder angles at one instant. The edge node interpolates these to each frame's
//! capture time and composes `world_from_cam = world_from_body · body_from_gimbal ·
//! gimbal_from_cam`.

use serde::{Deserialize, Serialize};
use thiserror::Error;

/// One odometry + gimbal sample.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PoseSample {
    /// Time of the sample (ns since the Unix epoch, same clock as capture times).
    pub t_ns: i64,
    /// Body (robot) position in the world NED frame (m).
    pub position: [f64; 3],
    /// `world_from_body` unit quaternion `[w, x, y, z]` (body axes FRD).
    pub world_from_body: [f64; 4],
    /// Gimbal encoder angles: yaw, pitch (up positive), roll (rad), applied in that order
    /// (`body_from_gimbal = Rz(yaw)·Ry(−pitch)·Rx(roll)`, as `world_from_cam_from_ypr`).
    pub gimbal_ypr: [f64; 3],
}

/// Why a pose sample is unusable.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum PoseError {
    /// A field holds NaN or ±inf.
    #[error("pose field `{0}` is not finite")]
    NotFinite(&'static str),
    /// The quaternion's norm is not 1.
    #[error("world_from_body is not a unit quaternion (norm {0})")]
    NotUnit(f64),
    /// The time is not positive.
    #[error("pose time {0} ns is not positive")]
    BadTime(i64),
}

impl PoseSample {
    /// Checks finiteness, the unit quaternion and the time.
    pub fn validate(&self) -> Result<(), PoseError> {
        if self.t_ns <= 0 {
            return Err(PoseError::BadTime(self.t_ns));
        }
        if !self.position.iter().all(|x| x.is_finite()) {
            return Err(PoseError::NotFinite("position"));
        }
        if !self.gimbal_ypr.iter().all(|x| x.is_finite()) {
            return Err(PoseError::NotFinite("gimbal_ypr"));
        }
        if !self.world_from_body.iter().all(|x| x.is_finite()) {
            return Err(PoseError::NotFinite("world_from_body"));
        }
        let n = self
            .world_from_body
            .iter()
            .map(|x| x * x)
            .sum::<f64>()
            .sqrt();
        if (n - 1.0).abs() > 1e-3 {
            return Err(PoseError::NotUnit(n));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample() -> PoseSample {
        PoseSample {
            t_ns: 1_700_000_000_000_000_000,
            position: [1.0, 2.0, -0.8],
            world_from_body: [1.0, 0.0, 0.0, 0.0],
            gimbal_ypr: [0.1, 0.2, 0.0],
        }
    }

    #[test]
    fn validation_rejects_each_kind_of_bad_field() {
        assert!(sample().validate().is_ok());
        let mut s = sample();
        s.position[1] = f64::NAN;
        assert_eq!(s.validate(), Err(PoseError::NotFinite("position")));
        let mut s = sample();
        s.world_from_body = [2.0, 0.0, 0.0, 0.0];
        assert!(matches!(s.validate(), Err(PoseError::NotUnit(_))));
        let mut s = sample();
        s.t_ns = -5;
        assert_eq!(s.validate(), Err(PoseError::BadTime(-5)));
        let mut s = sample();
        s.gimbal_ypr[2] = f64::INFINITY;
        assert_eq!(s.validate(), Err(PoseError::NotFinite("gimbal_ypr")));
    }

    #[test]
    fn wire_round_trip() {
        let s = sample();
        let bytes = crate::wire::encode(&s).unwrap();
        assert_eq!(crate::wire::decode::<PoseSample>(&bytes).unwrap(), s);
    }
}
