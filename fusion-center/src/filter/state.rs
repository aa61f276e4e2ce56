//! The tracker's whole estimate as plain data, for the fusion center's periodic snapshot: what
//! a restarted process needs to carry on tracking instead of initialising again.

use super::{CameraCounters, CameraSlot, StateError, Tracker, TrackerCounters};
use crate::adapt::ManeuverAdaptation;
use crate::config::FilterConfig;
use crate::layout::StateLayout;
use nalgebra::{DMatrix, DVector};
use protocol::{CameraId, CaptureTime};
use serde::{Deserialize, Serialize};

/// One camera's slot in a [`TrackerState`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CameraState {
    /// Camera id (layout order is the order of [`TrackerState::cameras`]).
    pub id: CameraId,
    /// Capture time of its last accepted update.
    pub last_valid: Option<CaptureTime>,
    /// Its counters.
    pub counters: CameraCounters,
    /// Nominal pose of its last observation.
    pub last_pose: Option<([f64; 3], [f64; 4])>,
    /// Recognised as a moving camera.
    pub moving: bool,
    /// Consecutive hard rejections of its best detection.
    pub rejection_streak: u32,
}

/// Everything a [`Tracker`] estimates, as plain data. Pending initialisation candidates are
/// left out: without a track, a restarted filter simply collects new ones.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrackerState {
    /// The filter configuration the state belongs to.
    pub config: FilterConfig,
    /// Camera slots in layout order.
    pub cameras: Vec<CameraState>,
    /// Augmented state.
    pub x: Vec<f64>,
    /// Augmented covariance, column-major.
    pub p: Vec<f64>,
    /// Random-walk rate of every state.
    pub rw_rate: Vec<f64>,
    /// Time of the state.
    pub t: Option<CaptureTime>,
    /// Whether a confirmed track exists.
    pub target_valid: bool,
    /// Capture time of the last accepted update of any camera.
    pub last_accepted: Option<CaptureTime>,
    /// Filter-wide counters.
    pub counters: TrackerCounters,
    /// The maneuver adaptation's state.
    pub adaptation: ManeuverAdaptation,
    /// The shared-camera IMM bank's models (`model = "imm_shared"`; snapshot format 6).
    pub bank: Option<super::BankState>,
}

impl Tracker {
    /// The tracker's estimate as plain data ([`Tracker::from_state`] restores it).
    pub fn to_state(&self) -> TrackerState {
        TrackerState {
            config: self.cfg.clone(),
            cameras: self
                .cameras
                .iter()
                .map(|c| CameraState {
                    id: c.id.clone(),
                    last_valid: c.last_valid,
                    counters: c.counters,
                    last_pose: c.last_pose,
                    moving: c.moving,
                    rejection_streak: c.rejection_streak,
                })
                .collect(),
            x: self.x.as_slice().to_vec(),
            p: self.p.as_slice().to_vec(),
            rw_rate: self.rw_rate.as_slice().to_vec(),
            t: self.t,
            target_valid: self.target_valid,
            last_accepted: self.last_accepted,
            counters: self.counters,
            adaptation: self.adaptation,
            bank: self.bank.as_ref().map(super::bank::TargetBank::to_state),
        }
    }

    /// A tracker continuing from `state`. Fails when the state does not fit its own
    /// configuration (dimensions, too many cameras, duplicate ids) or holds non-finite numbers.
    pub fn from_state(state: TrackerState) -> Result<Self, StateError> {
        let mut tracker = Tracker::new(state.config)?;
        if state.cameras.len() > tracker.cfg.max_cameras {
            return Err(StateError::TooManyCameras {
                count: state.cameras.len(),
                max: tracker.cfg.max_cameras,
            });
        }
        let mut layout = StateLayout::new(tracker.cfg.drag_state, tracker.cfg.tilt_bias_states);
        for (i, c) in state.cameras.iter().enumerate() {
            if state.cameras[..i].iter().any(|o| o.id == c.id) {
                return Err(StateError::DuplicateCamera(c.id.clone()));
            }
            layout.push_camera();
        }
        let n = layout.dim();
        if state.x.len() != n || state.p.len() != n * n || state.rw_rate.len() != n {
            return Err(StateError::Layout {
                cameras: state.cameras.len(),
                states: n,
            });
        }
        if state
            .x
            .iter()
            .chain(&state.p)
            .chain(&state.rw_rate)
            .any(|v| !v.is_finite())
        {
            return Err(StateError::NonFinite);
        }
        tracker.layout = layout;
        tracker.x = DVector::from_vec(state.x);
        tracker.p = DMatrix::from_vec(n, n, state.p);
        tracker.rw_rate = DVector::from_vec(state.rw_rate);
        tracker.cameras = state
            .cameras
            .into_iter()
            .map(|c| CameraSlot {
                id: c.id,
                last_valid: c.last_valid,
                counters: c.counters,
                last_pose: c.last_pose,
                moving: c.moving,
                rejection_streak: c.rejection_streak,
            })
            .collect();
        tracker.t = state.t;
        tracker.target_valid = state.target_valid;
        tracker.last_accepted = state.last_accepted;
        tracker.counters = state.counters;
        let a = state.adaptation;
        if a.scale
            .iter()
            .chain(&a.made)
            .chain(&a.predicted)
            .any(|v| !v.is_finite() || *v < 0.0)
        {
            return Err(StateError::Adaptation);
        }
        tracker.adaptation = a;
        match (&mut tracker.bank, state.bank) {
            (None, None) => {}
            (Some(bank), Some(b)) => {
                bank.restore(b, n).ok_or(StateError::Imm)?;
                // A track without models (a state written before any) starts them from it.
                if tracker.target_valid && !bank.has_models() {
                    bank.reset(&tracker.x, &tracker.p);
                }
            }
            _ => return Err(StateError::Model),
        }
        Ok(tracker)
    }
}
