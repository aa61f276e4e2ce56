//! The multi-target tracker over a stream of observations in arrival order, through the same
//! reorder buffer as the single-target [`crate::replay::replay`].

use super::{MultiConfig, MultiCounters, MultiTracker};
use crate::filter::StepError;
use crate::reorder::ReorderBuffer;
use crate::replay::ReplayOptions;
use crate::FilterConfig;
use protocol::files::{EstimateRow, TrackRow};
use protocol::{CameraId, Observation};
use std::collections::BTreeMap;

/// One track's life, as the replay saw it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct TrackLife {
    /// Track ID.
    pub id: u32,
    /// Capture time of its birth (ns).
    pub born_ns: i64,
    /// Capture time of its confirmation (ns), if confirmed.
    pub confirmed_ns: Option<i64>,
    /// Capture time of the frame at which it died (ns); `None` if alive at the end.
    pub died_ns: Option<i64>,
}

/// The reported attitude-error estimate of every camera after one frame
/// ([`MultiTracker::attitude_error`]).
#[derive(Debug, Clone, PartialEq)]
pub struct AttitudeRecord {
    /// Frame time (ns).
    pub t_ns: i64,
    /// Per camera in [`MultiReplayOutput::camera_ids`] order (rad); `None` where no confirmed
    /// track knows the camera.
    pub attitude: Vec<Option<[f64; 3]>>,
}

/// Everything a multi-target replay produced.
#[derive(Debug, Clone)]
pub struct MultiReplayOutput {
    /// After every frame, one row per confirmed track (all at the frame's time).
    pub rows: Vec<TrackRow>,
    /// The camera estimates after every frame with a confirmed track.
    pub attitude: Vec<AttitudeRecord>,
    /// Every track that was born, by ID order.
    pub lives: Vec<TrackLife>,
    /// Cameras in the order they first reported.
    pub camera_ids: Vec<CameraId>,
    /// The track manager's counters.
    pub counters: MultiCounters,
    /// Observations dropped by the reorder buffer as too late.
    pub too_late: u64,
    /// Repeated deliveries dropped.
    pub duplicates: u64,
    /// Observations refused, with the reason.
    pub refused: Vec<(CameraId, StepError)>,
}

/// Replays observations given in arrival order through a reorder buffer and the multi-target
/// tracker.
pub fn replay_multi<'a>(
    observations: impl IntoIterator<Item = &'a Observation>,
    cfg: &FilterConfig,
    multi: &MultiConfig,
    opts: ReplayOptions,
) -> Result<MultiReplayOutput, crate::config::InvalidConfig> {
    let mut tracker = MultiTracker::new(cfg.clone(), multi.clone())?;
    let mut buffer = ReorderBuffer::new(opts.reorder_horizon_s);
    let mut out = MultiReplayOutput {
        rows: Vec::new(),
        attitude: Vec::new(),
        lives: Vec::new(),
        camera_ids: Vec::new(),
        counters: MultiCounters::default(),
        too_late: 0,
        duplicates: 0,
        refused: Vec::new(),
    };
    let mut lives: BTreeMap<u32, TrackLife> = BTreeMap::new();
    buffer.replay_in_capture_order(observations, |obs| {
        let t_ns = obs.t_capture.ns();
        match tracker.process(&obs) {
            Ok(step) => {
                for id in &step.born {
                    lives.insert(
                        *id,
                        TrackLife {
                            id: *id,
                            born_ns: t_ns,
                            confirmed_ns: None,
                            died_ns: None,
                        },
                    );
                }
                for id in &step.confirmed {
                    if let Some(l) = lives.get_mut(id) {
                        l.confirmed_ns = Some(t_ns);
                    }
                }
                for id in &step.died {
                    if let Some(l) = lives.get_mut(id) {
                        l.died_ns = Some(t_ns);
                    }
                }
                for (id, est) in tracker.estimates() {
                    out.rows.push(TrackRow {
                        track_id: Some(id),
                        row: EstimateRow::from(&est),
                    });
                }
                if tracker.anchor().is_some() {
                    out.attitude.push(AttitudeRecord {
                        t_ns,
                        attitude: tracker
                            .camera_ids()
                            .iter()
                            .map(|id| tracker.attitude_error(id).map(Into::into))
                            .collect(),
                    });
                }
            }
            Err(e) => out.refused.push((obs.camera.clone(), e)),
        }
    });
    out.too_late = buffer.too_late();
    out.duplicates = buffer.duplicates();
    out.camera_ids = tracker.camera_ids().to_vec();
    out.counters = tracker.counters();
    out.lives = lives.into_values().collect();
    Ok(out)
}
