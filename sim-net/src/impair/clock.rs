//! Clock steps of a virtual camera (what netem cannot do).

use serde::{Deserialize, Serialize};

/// A step of the camera's clock (an NTP step, a reset real-time clock): from `start_s` on, for
/// `duration_s` (for ever when absent), its capture times are `step_ms` off.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ClockStep {
    /// When the clock steps, seconds since the run start.
    pub start_s: f64,
    /// How long it stays stepped, seconds; absent: for the rest of the run.
    pub duration_s: Option<f64>,
    /// The step, ms (positive: the camera's clock jumps ahead).
    pub step_ms: f64,
}

impl ClockStep {
    /// The step at true time `t_s` (0 outside the window), seconds.
    pub fn at(&self, t_s: f64) -> f64 {
        let end = self.duration_s.map_or(f64::INFINITY, |d| self.start_s + d);
        if t_s >= self.start_s && t_s < end {
            self.step_ms * 1e-3
        } else {
            0.0
        }
    }
}
