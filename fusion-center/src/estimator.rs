//! The track estimator the service, the replay and the snapshot hold: the adaptive single
//! filter or the IMM bank, as `[filter.process] model` selects. One type, so that the
//! roll-back history, the snapshot and the per-camera status work the same for both.

use crate::config::{InvalidConfig, ManeuverModel};
use crate::filter::{
    CameraCounters, StateError, StepError, StepReport, Tracker, TrackerCounters, TrackerState,
};
use crate::imm::{ImmState, ImmTracker};
use crate::layout::StateLayout;
use crate::FilterConfig;
use nalgebra::{DVector, Vector3};
use protocol::{CameraId, CaptureTime, Observation, TrackEstimate};
use serde::{Deserialize, Serialize};

/// The adaptive single filter or the IMM bank.
// One per service (plus the history's checkpoints, whose covariances live on the heap
// either way): 300 bytes of difference are not worth a box on every step.
#[allow(clippy::large_enum_variant)]
#[derive(Debug, Clone)]
pub enum Estimator {
    /// One augmented UKF (`model = "adaptive"`), or one with the shared-camera bank of
    /// target models inside it (`model = "imm_shared"`, the default).
    Single(Tracker),
    /// A joint bank of whole UKFs (`model = "imm"`).
    Imm(ImmTracker),
}

/// An [`Estimator`] as plain data (the snapshot's tracker).
// One per snapshot: the single filter's state (with a shared-camera bank's models) is the
// larger, and boxing it would change nothing that matters.
#[allow(clippy::large_enum_variant)]
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum EstimatorState {
    /// The single filter's state.
    Single(TrackerState),
    /// The bank's state.
    Imm(ImmState),
}

impl EstimatorState {
    /// The configuration the state belongs to.
    pub fn config(&self) -> &FilterConfig {
        match self {
            Self::Single(s) => &s.config,
            Self::Imm(s) => &s.config,
        }
    }
}

impl EstimatorState {
    /// Whether the state holds a confirmed track (any model of a bank).
    pub fn has_track(&self) -> bool {
        match self {
            Self::Single(s) => s.target_valid,
            Self::Imm(s) => s.models.iter().any(|m| m.target_valid),
        }
    }
}

impl EstimatorState {
    /// Capture time of the state (a bank's models share it).
    pub fn time(&self) -> Option<CaptureTime> {
        match self {
            Self::Single(s) => s.t,
            Self::Imm(s) => s.models.first().and_then(|m| m.t),
        }
    }
}

impl From<Tracker> for Estimator {
    fn from(t: Tracker) -> Self {
        Self::Single(t)
    }
}

impl Estimator {
    /// The estimator `cfg.process.model` names.
    pub fn new(cfg: FilterConfig) -> Result<Self, InvalidConfig> {
        Ok(match cfg.process.model {
            ManeuverModel::Adaptive | ManeuverModel::ImmShared => Self::Single(Tracker::new(cfg)?),
            ManeuverModel::Imm => Self::Imm(ImmTracker::new(cfg)?),
        })
    }

    /// Processes one observation in capture-time order.
    pub fn process(&mut self, obs: &Observation) -> Result<StepReport, StepError> {
        match self {
            Self::Single(t) => t.process(obs),
            Self::Imm(b) => b.process(obs),
        }
    }

    /// The published track (the bank's is the mixture of its models).
    pub fn estimate(&self) -> Option<TrackEstimate> {
        match self {
            Self::Single(t) => t.estimate(),
            Self::Imm(b) => b.estimate(),
        }
    }

    /// The single filter, or the bank's most probable model: what is reported for the
    /// layout, the cameras and the gate counters.
    pub fn primary(&self) -> &Tracker {
        match self {
            Self::Single(t) => t,
            Self::Imm(b) => b.primary(),
        }
    }

    /// The configuration the estimator was built from.
    pub fn config(&self) -> &FilterConfig {
        match self {
            Self::Single(t) => t.config(),
            Self::Imm(b) => b.config(),
        }
    }

    /// Whether a confirmed track exists.
    pub fn has_track(&self) -> bool {
        match self {
            Self::Single(t) => t.has_track(),
            Self::Imm(b) => b.has_track(),
        }
    }

    /// Capture time of the state.
    pub fn time(&self) -> Option<CaptureTime> {
        self.primary().time()
    }

    /// The state of the single filter or of the bank's most probable model.
    pub fn state(&self) -> &DVector<f64> {
        self.primary().state()
    }

    /// The filters held: the single one, or the bank's models in `psd_factors` order.
    pub fn models(&self) -> &[Tracker] {
        match self {
            Self::Single(t) => std::slice::from_ref(t),
            Self::Imm(b) => b.models(),
        }
    }

    /// Number of filters held: 1, or the bank's model count (the history's checkpoint
    /// budget counts the covariances of all of them).
    pub fn model_count(&self) -> usize {
        self.models().len()
    }

    /// The number of models of a shared-camera bank inside the single filter, if it runs one.
    pub fn bank_models(&self) -> Option<usize> {
        match self {
            Self::Single(t) => t.bank_probabilities().map(<[f64]>::len),
            Self::Imm(_) => None,
        }
    }

    /// The state layout (cameras and their blocks).
    pub fn layout(&self) -> &StateLayout {
        self.primary().layout()
    }

    /// Layout slot of a camera, if it has one.
    pub fn camera_index(&self, id: &CameraId) -> Option<usize> {
        self.primary().camera_index(id)
    }

    /// Cameras in layout order.
    pub fn camera_ids(&self) -> Vec<CameraId> {
        self.primary().camera_ids()
    }

    /// Gate counters of camera slot `c`.
    pub fn camera_counters(&self, c: usize) -> Option<CameraCounters> {
        self.primary().camera_counters(c)
    }

    /// Filter-wide counters.
    pub fn counters(&self) -> TrackerCounters {
        self.primary().counters()
    }

    /// Attitude-error estimate of camera slot `c` (rad; the bank mixes its models').
    pub fn attitude_error(&self, c: usize) -> Vector3<f64> {
        match self {
            Self::Single(t) => t.attitude_error(c),
            Self::Imm(b) => b.attitude_error(c),
        }
    }

    /// Tilt-bias estimate of camera slot `c` (rad).
    pub fn tilt_bias(&self, c: usize) -> Option<[f64; 2]> {
        match self {
            Self::Single(t) => t.tilt_bias(c),
            Self::Imm(b) => b.tilt_bias(c),
        }
    }

    /// Drag estimate (1/s).
    pub fn drag(&self) -> Option<f64> {
        match self {
            Self::Single(t) => t.drag(),
            Self::Imm(b) => b.drag(),
        }
    }

    /// The estimator as plain data.
    pub fn to_state(&self) -> EstimatorState {
        match self {
            Self::Single(t) => EstimatorState::Single(t.to_state()),
            Self::Imm(b) => EstimatorState::Imm(b.to_state()),
        }
    }

    /// Restores an estimator; refuses a state whose kind is not its configuration's model.
    pub fn from_state(state: EstimatorState) -> Result<Self, StateError> {
        match (state.config().process.model, state) {
            (ManeuverModel::Adaptive | ManeuverModel::ImmShared, EstimatorState::Single(s)) => {
                Ok(Self::Single(Tracker::from_state(s)?))
            }
            (ManeuverModel::Imm, EstimatorState::Imm(s)) => {
                Ok(Self::Imm(ImmTracker::from_state(s)?))
            }
            _ => Err(StateError::Model),
        }
    }
}
