//! Newtypes for values that must never be mixed: camera ids, capture times and sequence numbers.

use serde::{Deserialize, Serialize};
use std::fmt;

/// Identifier of one camera (edge node), unique within a site, e.g. `cam1`.
#[derive(Debug, Clone, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(transparent)]
pub struct CameraId(pub String);

impl CameraId {
    /// Makes an id from anything string-like.
    pub fn new(id: impl Into<String>) -> Self {
        Self(id.into())
    }
    /// The id as text.
    pub fn as_str(&self) -> &str {
        &self.0
    }
}

impl fmt::Display for CameraId {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.0)
    }
}

/// Capture time of a frame: integer nanoseconds since the Unix epoch (UTC), from the camera
/// host's disciplined clock. Ordering and filtering use this time only.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(transparent)]
pub struct CaptureTime(pub i64);

impl CaptureTime {
    /// This host's clock now (0 before the epoch, saturating far after it): the capture time
    /// of a live frame and the arrival time at a receiver.
    pub fn now() -> CaptureTime {
        let ns = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| d.as_nanos().min(i64::MAX as u128) as i64);
        CaptureTime(ns)
    }
    /// Nanoseconds since the epoch.
    pub fn ns(self) -> i64 {
        self.0
    }
    /// Signed seconds from `earlier` to `self`, for the math boundary.
    pub fn seconds_since(self, earlier: CaptureTime) -> f64 {
        (self.0 as i128 - earlier.0 as i128) as f64 * 1e-9
    }
    /// This time shifted by `dt` seconds (saturating at the i64 limits).
    pub fn plus_seconds(self, dt: f64) -> CaptureTime {
        // Shift in integer nanoseconds: an epoch time in f64 loses ~100 ns of precision.
        let dt_ns = (dt * 1e9).round().clamp(i64::MIN as f64, i64::MAX as f64) as i64;
        CaptureTime(self.0.saturating_add(dt_ns))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn plus_seconds_is_exact_at_epoch_scale() {
        let t = CaptureTime(1_800_000_000_000_000_001);
        assert_eq!(t.plus_seconds(0.5).ns(), 1_800_000_000_500_000_001);
        assert_eq!(t.plus_seconds(-1e-9).ns(), 1_800_000_000_000_000_000);
        assert_eq!(CaptureTime(i64::MAX).plus_seconds(1.0).ns(), i64::MAX);
        assert!((t.plus_seconds(0.25).seconds_since(t) - 0.25).abs() < 1e-12);
    }
}

/// Per-camera sequence number of an observation; receivers use it to count loss and duplicates.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(transparent)]
pub struct Seq(pub u64);
