//! The fused track the fusion center publishes after every update.

use serde::{Deserialize, Serialize};

/// Fused target state at `t`, its covariance, and the prediction `tau` seconds ahead.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrackEstimate {
    /// Time of the estimate (capture time of the last applied observation, ns).
    pub t_ns: i64,
    /// Target state `[p, v, a]` in world NED (m, m/s, m/s²).
    pub state: [f64; 9],
    /// Covariance of `state`, row-major 9×9.
    pub covariance: Vec<f64>,
    /// Time the prediction refers to (`t_ns + tau`).
    pub pred_t_ns: i64,
    /// Predicted position at `pred_t_ns` (m).
    pub pred_position: [f64; 3],
    /// Covariance of the predicted position, row-major 3×3.
    pub pred_covariance: [f64; 9],
}

/// One confirmed track of the multi-target tracker, with its ID (stable for the track's life,
/// never reused).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct IdentifiedTrack {
    /// Track ID.
    pub id: u32,
    /// Its estimate and prediction.
    pub estimate: TrackEstimate,
}

/// Every confirmed track of the multi-target tracker after one frame, on
/// `tiltfuse/<site>/tracks` (the fusion center with `[multi] enabled = true`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrackList {
    /// Capture time of the last applied observation (ns); every track is predicted to it.
    pub t_ns: i64,
    /// The confirmed tracks, in birth order (empty: no confirmed track).
    pub tracks: Vec<IdentifiedTrack>,
}
