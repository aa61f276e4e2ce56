//! One track of the multi-target tracker: its ID, status, filter and support history.

use crate::filter::Tracker;
use protocol::CaptureTime;
use serde::{Deserialize, Serialize};
use std::collections::{BTreeMap, VecDeque};

/// Fused detections a camera must have given a tentative track, among its last
/// `confirm_window` frames, to count towards `confirm_cameras` (review item: one detection of
/// a second camera, paired at birth with a false detection that one camera kept seeing, met
/// the rule; a real target gives each camera that sees it about a third of the frames).
pub const CONFIRM_HITS_PER_CAMERA: usize = 2;

/// Where a track is in its life.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum TrackStatus {
    /// Born, not yet confirmed: not published.
    Tentative,
    /// Confirmed: published with its ID until it dies.
    Confirmed,
}

/// One track: its ID, status, filter and support history.
#[derive(Debug, Clone)]
pub struct Track {
    pub(super) id: u32,
    pub(super) status: TrackStatus,
    pub(super) tracker: Tracker,
    /// What each of the last `confirm_window` frames gave, newest last.
    pub(super) recent: VecDeque<Support>,
    /// Some detection fused into it (its birth's included) had a range.
    pub(super) ranged: bool,
    pub(super) last_hit: CaptureTime,
}

impl Track {
    /// Track ID: unique over the tracker's life, never reused.
    pub fn id(&self) -> u32 {
        self.id
    }
    /// Tentative or confirmed.
    pub fn status(&self) -> TrackStatus {
        self.status
    }
    /// The track's filter (its target and camera states).
    pub fn tracker(&self) -> &Tracker {
        &self.tracker
    }
    /// Capture time of its last fused detection.
    pub fn last_hit(&self) -> CaptureTime {
        self.last_hit
    }

    pub(super) fn record(&mut self, support: Support, window: usize) {
        self.recent.push_back(support);
        while self.recent.len() > window {
            self.recent.pop_front();
        }
    }
    pub(super) fn hits(&self) -> usize {
        self.recent
            .iter()
            .filter(|h| matches!(h, Support::Fused(_)))
            .count()
    }
    /// Distinct cameras with at least `min_hits` fused detections among the recent frames.
    pub(super) fn cameras_fused(&self, min_hits: usize) -> usize {
        let mut per: BTreeMap<usize, usize> = BTreeMap::new();
        for h in &self.recent {
            if let Support::Fused(c) = h {
                *per.entry(*c).or_default() += 1;
            }
        }
        per.values().filter(|n| **n >= min_hits).count()
    }
    /// More of its recent detections are of a class that is not fused (birds) than of a
    /// fused one: the object is not a UAV.
    pub(super) fn other_class(&self) -> bool {
        let other = self
            .recent
            .iter()
            .filter(|h| **h == Support::OtherClass)
            .count();
        other > self.hits()
    }
}

/// What one frame gave a track.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub(super) enum Support {
    /// A detection of a fused class from this camera (multi-tracker index), fused.
    Fused(usize),
    /// A detection of a class that is not fused (a bird) was associated: not fused, but it
    /// says what the object is.
    OtherClass,
    /// Nothing associated, or the update failed.
    Miss,
}
