//! The multi-target tracker's state for the fusion center's snapshot: every track (ID, status,
//! filter, support history), the cameras, the next ID, the counters and the merge timers. The
//! birth pool is not kept: a restarted tracker forms its pending births anew from the next
//! frames (a birth in progress is delayed by about one frame pair, no confirmed track is lost).

use super::track::{Support, Track, TrackStatus};
use super::{MultiCounters, MultiTracker};
use crate::filter::{StateError, Tracker, TrackerState};
use protocol::{CameraId, CaptureTime};
use serde::{Deserialize, Serialize};
use std::collections::{BTreeMap, BTreeSet, VecDeque};

/// What a restarted multi-target tracker continues from ([`MultiTracker::to_state`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MultiTrackerState {
    tracks: Vec<TrackState>,
    camera_ids: Vec<CameraId>,
    next_id: u32,
    t_ns: Option<i64>,
    counters: MultiCounters,
    /// `(older, younger, since_ns)` of the pairs of tracks that agree.
    agreeing: Vec<(u32, u32, i64)>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
struct TrackState {
    id: u32,
    confirmed: bool,
    tracker: TrackerState,
    recent: Vec<Support>,
    ranged: bool,
    last_hit_ns: i64,
}

/// Why a [`MultiTrackerState`] was not restored.
#[derive(Debug, thiserror::Error)]
pub enum MultiStateError {
    /// A track's filter state does not fit.
    #[error("track {id}: {source}")]
    Track {
        /// The track's ID.
        id: u32,
        /// Why its filter state was refused.
        source: StateError,
    },
    /// A track was written with another `[filter]` configuration than this tracker's.
    #[error("track {0} was written with another [filter] configuration")]
    OtherConfig(u32),
    /// Two tracks share an ID, or an ID is not below the next one to be given.
    #[error("track IDs repeat or reach the next ID")]
    Ids,
}

impl MultiTrackerState {
    /// Number of tracks (tentative and confirmed) held.
    pub fn tracks(&self) -> usize {
        self.tracks.len()
    }

    /// IDs of the confirmed tracks, in birth order.
    pub fn confirmed_ids(&self) -> Vec<u32> {
        self.tracks
            .iter()
            .filter(|t| t.confirmed)
            .map(|t| t.id)
            .collect()
    }
}

impl MultiTracker {
    /// The state a restarted tracker continues from (the birth pool left out).
    pub fn to_state(&self) -> MultiTrackerState {
        MultiTrackerState {
            tracks: self
                .tracks
                .iter()
                .map(|t| TrackState {
                    id: t.id,
                    confirmed: t.status == TrackStatus::Confirmed,
                    tracker: t.tracker.to_state(),
                    recent: t.recent.iter().copied().collect(),
                    ranged: t.ranged,
                    last_hit_ns: t.last_hit.ns(),
                })
                .collect(),
            camera_ids: self.camera_ids.clone(),
            next_id: self.next_id,
            t_ns: self.t.map(CaptureTime::ns),
            counters: self.counters,
            agreeing: self
                .agreeing
                .iter()
                .map(|(&(a, b), t)| (a, b, t.ns()))
                .collect(),
        }
    }

    /// This tracker (its configuration) continuing from `state`: its tracks replace the
    /// current ones, the birth pool starts empty.
    pub fn restored(&self, state: MultiTrackerState) -> Result<Self, MultiStateError> {
        let mut ids = BTreeSet::new();
        let mut tracks = Vec::with_capacity(state.tracks.len());
        for t in state.tracks {
            if !ids.insert(t.id) || t.id >= state.next_id {
                return Err(MultiStateError::Ids);
            }
            if &t.tracker.config != self.blank.config() {
                return Err(MultiStateError::OtherConfig(t.id));
            }
            let tracker = Tracker::from_state(t.tracker)
                .map_err(|source| MultiStateError::Track { id: t.id, source })?;
            tracks.push(Track {
                id: t.id,
                status: match t.confirmed {
                    true => TrackStatus::Confirmed,
                    false => TrackStatus::Tentative,
                },
                tracker,
                recent: t.recent.into_iter().collect::<VecDeque<_>>(),
                ranged: t.ranged,
                last_hit: CaptureTime(t.last_hit_ns),
            });
        }
        let mut restored = self.clone();
        restored.tracks = tracks;
        restored.births = Default::default();
        restored.camera_ids = state.camera_ids;
        restored.next_id = state.next_id;
        restored.t = state.t_ns.map(CaptureTime);
        restored.counters = state.counters;
        restored.agreeing = state
            .agreeing
            .into_iter()
            .map(|(a, b, t)| ((a, b), CaptureTime(t)))
            .collect::<BTreeMap<_, _>>();
        Ok(restored)
    }
}
