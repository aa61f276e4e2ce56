//! Periodic status of a fusion center (`tiltfuse/<site>/status/<node>`, once a second).

use serde::{Deserialize, Serialize};

/// Counters of one camera at the fusion center. The accounting identity holds per camera:
/// `received = fused + gated + too_late + duplicate + invalid` (soft-gated ones are in `fused`).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct CameraStatus {
    /// Camera id (`?` for samples whose key names no valid camera).
    pub camera: String,
    /// Samples received on the camera's key.
    pub received: u64,
    /// Observations in the filter's timeline (fused, soft-fused, empty frames, track start).
    pub fused: u64,
    /// Of `fused`, soft-gated (inflated covariance).
    pub soft: u64,
    /// Rejected by the hard gate.
    pub gated: u64,
    /// Older than the roll-back horizon.
    pub too_late: u64,
    /// Already received.
    pub duplicate: u64,
    /// Undecodable, invalid, spoofed key, absurd time, or refused by the filter.
    pub invalid: u64,
    /// `invalid` by reason (`malformed`, `version`, `invalid_value`, `camera_mismatch`,
    /// `unknown_camera`, `future_time`, `filter_refused`).
    pub rejected: std::collections::BTreeMap<String, u64>,
    /// Capture time of the newest observation (ns).
    pub last_capture_ns: i64,
    /// Estimated attitude error (roll, pitch, yaw; deg).
    pub attitude_error_deg: [f64; 3],
    /// Detections left out of the camera's frames because their class is not fused (birds;
    /// `[filter] fused_classes`). Their frames are counted as usual.
    #[serde(default)]
    pub other_class: u64,
}

/// Counters of a fusion center's multi-target track manager (`[multi] enabled`) over its
/// capture-ordered timeline (a roll-back recounts the frames it replays once).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct MultiCounters {
    /// Camera frames processed.
    pub frames: u64,
    /// Detections of fused classes seen.
    pub detections: u64,
    /// Detections fused into a track.
    pub fused: u64,
    /// Detections inside no track's gate, offered to the birth pool.
    pub birth_offers: u64,
    /// Tentative tracks started.
    pub births: u64,
    /// Births refused because `max_tracks` tracks were held.
    pub births_refused: u64,
    /// Tentative tracks confirmed.
    pub confirmations: u64,
    /// Tentative tracks that died unconfirmed.
    pub tentative_deaths: u64,
    /// Confirmed tracks that died.
    pub confirmed_deaths: u64,
    /// Tracks that died as duplicates of an older track (also counted as deaths).
    pub merged: u64,
    /// Association stages decided by nearest-neighbour JPDA (`association = "jpda_nn"`).
    pub jpda_stages: u64,
    /// Stages `jpda_nn` left to GNN because a cluster was too large to enumerate.
    pub jpda_fallbacks: u64,
}

/// The multi-target tracker's part of a fusion center's status (`[multi] enabled`).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct MultiStatus {
    /// Confirmed tracks held now (the ones the track list carries).
    pub confirmed: u32,
    /// Tentative tracks held now.
    pub tentative: u32,
    /// The track manager's counters.
    pub counters: MultiCounters,
    /// Arrival → track list published, median (µs): from the arrival of the oldest observation
    /// the list is the first to include.
    pub latency_p50_us: f64,
    /// Arrival → track list published, 99th percentile (µs).
    pub latency_p99_us: f64,
    /// Track lists published.
    pub lists: u64,
    /// Observations that arrived later than `[multi] reorder_horizon_s` behind the newest
    /// and were left out of the multi-target tracks (the single track may still hold them).
    pub too_late: u64,
}

/// Status of a fusion center.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct FusionStatus {
    /// Node name.
    pub node: String,
    /// Wall-clock time of the status (ns).
    pub t_ns: i64,
    /// Whether a confirmed track exists.
    pub has_track: bool,
    /// Per-camera counters.
    pub cameras: Vec<CameraStatus>,
    /// Roll-backs performed for late observations.
    pub rollbacks: u64,
    /// Observations re-applied by roll-backs.
    pub replayed: u64,
    /// Arrival → track published, median (µs): from the arrival of the oldest observation
    /// the published track is the first to include (an update coalesced behind later ones
    /// counts from its own arrival).
    pub latency_p50_us: f64,
    /// Arrival → track published, 99th percentile (µs).
    pub latency_p99_us: f64,
    /// Capture → track published (includes the network), median (ms).
    pub age_p50_ms: f64,
    /// Capture → track published, 99th percentile (ms).
    pub age_p99_ms: f64,
    /// Snapshots that could not be written (not encodable, writer gone, or the disk's error;
    /// each logged). A restart would continue from an older snapshot.
    #[serde(default)]
    pub snapshot_failures: u64,
    /// Items the live Foxglove view dropped because its queue was full (a viewer never holds
    /// up the filter; what it misses is counted here).
    #[serde(default)]
    pub live_dropped: u64,
    /// Received samples shed unprocessed because the fusion center fell behind (schema v6):
    /// the oldest waiting when the receive queue was full, and any that waited longer than
    /// `max_queue_wait_s` for the filter. Shedding keeps Zenoh's receive path from blocking
    /// (which would hold up the senders and, with blocking publishers, close their sessions)
    /// and bounds how stale the fused input gets. A shed sample is in no camera's counters:
    /// on the wire = received + shed, summed over the cameras.
    #[serde(default)]
    pub shed: u64,
    /// The multi-target tracker's state and counters, when it runs (schema v5).
    #[serde(default)]
    pub multi: Option<MultiStatus>,
}

/// Status of an edge node (`tiltfuse/<site>/status/edge-<camera>`, once a second).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct EdgeStatus {
    /// Camera id.
    pub camera: String,
    /// Wall-clock time of the status (ns).
    pub t_ns: i64,
    /// Frames grabbed from the source.
    pub frames_grabbed: u64,
    /// Frames processed (detector run, observation published).
    pub frames_processed: u64,
    /// Frames dropped because detection was slower than the camera.
    pub frames_dropped: u64,
    /// Frames skipped for want of a camera pose at their capture time.
    pub frames_without_pose: u64,
    /// Frames the source failed to deliver (read errors, truncated file).
    pub read_errors: u64,
    /// Pose samples rejected (undecodable or invalid).
    pub poses_rejected: u64,
    /// Detections published.
    pub detections: u64,
    /// Processed frames per second over the last period.
    pub fps: f64,
    /// Mean detector time per frame over the last period (ms).
    pub detect_ms: f64,
    /// Whether the source is still delivering frames.
    pub source_alive: bool,
    /// The last source or detector error, if any.
    pub last_error: Option<String>,
    /// Frames given a pose extrapolated past the newest pose sample (within
    /// `extrinsics.extrapolate_max_s`).
    pub frames_pose_extrapolated: u64,
    /// Frames dropped because the pose stream lagged their capture time by more than
    /// `extrinsics.extrapolate_max_s` (also counted in `frames_without_pose`).
    pub frames_pose_stale: u64,
    /// Frames detected on a crop around the track's prediction (closed-loop ROI).
    #[serde(default)]
    pub frames_roi: u64,
    /// With the ROI on: frames scanned whole, by reason (`periodic`, `no_track`, `stale`,
    /// `uncertain`, `outside`, `small_frame`; `verify`: a check of the track after crops that
    /// found nothing; `refuted`: while a check has found the target away from the track).
    #[serde(default)]
    pub full_scans: std::collections::BTreeMap<String, u64>,
    /// Times a full scan found the target away from the track's crop (the track taken for
    /// wrong; frames are scanned whole until one finds it in the crop again).
    #[serde(default)]
    pub roi_refutations: u64,
    /// Detections published, by class (`uav`, `bird`, `unknown`): what a drone/bird model
    /// sees, before the fusion center leaves the classes it does not fuse out.
    #[serde(default)]
    pub detections_by_class: std::collections::BTreeMap<String, u64>,
}
