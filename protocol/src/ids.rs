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
        let shifted = self.0 as f64 + dt * 1e9;
        CaptureTime(shifted.clamp(i64::MIN as f64, i64::MAX as f64).round() as i64)
    }
}

/// Per-camera sequence number of an observation; receivers use it to count loss and duplicates.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(transparent)]
pub struct Seq(pub u64);
