//! Settings of the multi-target tracker (`[multi]` in `fusion.toml`).

use crate::config::InvalidConfig;
use serde::{Deserialize, Serialize};

/// How a camera frame's detections are given to the tracks.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Association {
    /// Global nearest neighbour: the one assignment of least total `d² / γ_hard`.
    #[default]
    Gnn,
    /// Nearest-neighbour JPDA ([`jpda`]): each track takes the detection of the highest
    /// joint-event marginal probability; clusters of more than
    /// [`jpda::MAX_CLUSTER_TRACKS`] tracks fall back to GNN.
    JpdaNn,
    /// Full JPDA ([`jpda`]): the same marginal probabilities, and each track updates with the
    /// β-weighted mixture of its gated detections (the innovation's spread widens its
    /// covariance where the origin is uncertain); its support, births and class evidence follow
    /// the nearest-neighbour choice. Large clusters fall back to GNN. Close targets coalesce.
    Jpda,
    /// JPDA* ([`jpda`], Blom & Bloem 2000): the full JPDA over the joint events left when,
    /// of those that give the same tracks the same detections in another order, only the
    /// likeliest is kept, against coalescence (on `formation-3` it removed it).
    JpdaStar,
}

/// Track management of the multi-target tracker.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MultiConfig {
    /// The live service also runs the multi-target tracker and publishes its confirmed tracks
    /// on `tiltfuse/<site>/tracks` (`protocol::TrackList`); `fusion-center replay --multi` and
    /// `sim-net` run it whatever this says.
    pub enabled: bool,
    /// Hits (frames with a fused detection) among the last `confirm_window` frames that confirm
    /// a tentative track (M of M-of-N).
    pub confirm_hits: usize,
    /// Frames a tentative track is judged over (N of M-of-N); any camera's frame counts.
    pub confirm_window: usize,
    /// Distinct cameras that must each have given a tentative track
    /// [`CONFIRM_HITS_PER_CAMERA`] fused detections among its last `confirm_window` frames
    /// before it is confirmed (capped at the number of cameras seen).
    pub confirm_cameras: usize,
    /// The same for a track fused from bearings alone (no detection with range): two rays of
    /// different targets meet at a ghost point that those two cameras keep confirming, but a
    /// third camera's ray does not pass through it.
    pub confirm_cameras_bearing_only: usize,
    /// A tentative track without a hit for this long dies (s).
    pub tentative_timeout_s: f64,
    /// A confirmed track without a hit for this long dies (s). Shorter than the single
    /// filter's `init.lost_after_s`: a target that left must not coast on as a false track.
    pub confirmed_timeout_s: f64,
    /// Most tracks (tentative and confirmed) held; births beyond it are refused and counted.
    pub max_tracks: usize,
    /// A new track takes the anchor track's camera states (see the module text).
    pub share_camera_states: bool,
    /// `gnn` (the default), `jpda_nn`, `jpda` or `jpda_star`.
    pub association: Association,
    /// Two tracks whose position and velocity agree within the χ² (6 dof) gate of this
    /// probability, on their summed covariance, follow one target: after `merge_after_s` of
    /// that, the younger one dies (duplicates appear when a track drifted out of its target's
    /// gate and the target was born again).
    pub merge_probability: f64,
    /// How long two tracks must agree before the younger dies (s).
    pub merge_after_s: f64,
    /// How late (capture time behind the newest observation) an observation may arrive and
    /// still enter the multi-target tracks, in the live service (s). An insertion replays
    /// every frame after it for every track, so this bounds the list's latency: on the demo's
    /// links (2 % of messages 300–800 ms late) the default 0.5 s leaves about 1 % of the frames
    /// out of the multi-target timeline (counted, `multi.too_late` in the status) and cuts
    /// the replays' 99th percentile from 49 frames to 11. The single track keeps the
    /// service's `reorder_horizon_s`. Offline replays are capture-ordered and use every frame.
    pub reorder_horizon_s: f64,
    /// Each track runs the shared-camera IMM bank (`[filter.process] model = "imm_shared"`,
    /// three models of its target states) instead of the adaptive single filter: about 2.5
    /// times the cost per track and update (README, "Multi-target tracking").
    pub imm_per_track: bool,
}

impl Default for MultiConfig {
    fn default() -> Self {
        Self {
            enabled: false,
            confirm_hits: 12,
            confirm_window: 24,
            confirm_cameras: 2,
            confirm_cameras_bearing_only: 3,
            tentative_timeout_s: 0.5,
            confirmed_timeout_s: 1.0,
            max_tracks: 64,
            share_camera_states: true,
            association: Association::Gnn,
            merge_probability: 0.99,
            merge_after_s: 0.5,
            reorder_horizon_s: 0.5,
            imm_per_track: false,
        }
    }
}

impl MultiConfig {
    /// Checks the ranges: `1 ≤ confirm_hits ≤ confirm_window`, `confirm_cameras ≥ 1`,
    /// positive finite timeouts, `max_tracks ≥ 1`, a merge probability in (0, 1), a finite
    /// non-negative reorder horizon.
    pub fn validate(&self) -> Result<(), InvalidConfig> {
        let checks = [
            (
                "multi.confirm_hits",
                "in 1..=confirm_window",
                self.confirm_hits >= 1 && self.confirm_hits <= self.confirm_window,
            ),
            ("multi.confirm_cameras", ">= 1", self.confirm_cameras >= 1),
            (
                "multi.confirm_cameras_bearing_only",
                ">= 1",
                self.confirm_cameras_bearing_only >= 1,
            ),
            (
                "multi.tentative_timeout_s",
                "finite and > 0",
                self.tentative_timeout_s.is_finite() && self.tentative_timeout_s > 0.0,
            ),
            (
                "multi.confirmed_timeout_s",
                "finite and > 0",
                self.confirmed_timeout_s.is_finite() && self.confirmed_timeout_s > 0.0,
            ),
            ("multi.max_tracks", ">= 1", self.max_tracks >= 1),
            (
                "multi.merge_probability",
                "in (0, 1)",
                self.merge_probability > 0.0 && self.merge_probability < 1.0,
            ),
            (
                "multi.merge_after_s",
                "finite and >= 0",
                self.merge_after_s.is_finite() && self.merge_after_s >= 0.0,
            ),
            (
                "multi.reorder_horizon_s",
                "finite and >= 0",
                self.reorder_horizon_s.is_finite() && self.reorder_horizon_s >= 0.0,
            ),
            // JPDA's mixture update works on the combined track: a bank per track would start
            // again from it at every frame, a fixed filter at the mean PSD.
            (
                "multi.imm_per_track",
                "false unless association = \"gnn\"",
                !self.imm_per_track || self.association == Association::Gnn,
            ),
        ];
        match checks.iter().find(|c| !c.2) {
            Some((field, rule, _)) => Err(InvalidConfig::Range { field, rule }),
            None => Ok(()),
        }
    }
}
