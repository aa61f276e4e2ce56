//! What the tracker reports: per-camera and filter-wide counters, the outcome of one
//! observation, and why an observation was refused.

use crate::gate::GateDecision;
use crate::observe::Component;
use protocol::{CameraId, ValidationError};
use thiserror::Error;

/// Counters of one camera, as exposed in status and the results table.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct CameraCounters {
    /// Observations processed (frames).
    pub observations: u64,
    /// Frames with no detection.
    pub empty: u64,
    /// Blocks accepted normally.
    pub accepted: u64,
    /// Blocks accepted with inflated covariance.
    pub soft: u64,
    /// Blocks rejected by the hard gate.
    pub rejected: u64,
    /// Frames with detections seen before the track was confirmed.
    pub initialising: u64,
    /// Updates refused because the numerics produced non-finite values.
    pub numeric_failures: u64,
    /// Tilt components (roll or pitch) left out of an accepted update because their own
    /// innovation failed the hard gate (a near-square box read 60–90° off, a wrong pitch sign).
    pub tilt_rejected: u64,
    /// Detections left out because their class is not among `fused_classes` (birds).
    #[serde(default)]
    pub other_class: u64,
}

/// Why an observation was not processed at all.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum StepError {
    /// The observation failed validation.
    #[error("invalid observation: {0}")]
    Invalid(#[from] ValidationError),
    /// Its capture time is before the filter's time (the caller must reorder or roll back).
    #[error("observation at {t} ns is older than the filter time {filter_t} ns")]
    OutOfOrder {
        /// Observation time.
        t: i64,
        /// Filter time.
        filter_t: i64,
    },
    /// A new camera arrived when the configured maximum is already reached.
    #[error("camera `{0}` exceeds the configured maximum number of cameras")]
    TooManyCameras(CameraId),
    /// A mixture update ([`crate::filter::Tracker::process_mixture`]) named no detection, or
    /// one the frame does not have.
    #[error("the mixture update names no detection of the frame")]
    NoWeights,
}

/// What one observation did to the filter.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum StepOutcome {
    /// The frame had no detection; the state was propagated only.
    NoDetection,
    /// The track is not confirmed yet; the detections became candidates.
    Initialising,
    /// This observation confirmed a candidate and started the track.
    Initialised,
    /// A detection was fused.
    Fused {
        /// Index of the detection used.
        detection: usize,
        /// Gate statistic `d²` of its geometric sub-block.
        d2: f64,
        /// Accept or soft.
        decision: GateDecision,
    },
    /// The best detection failed the hard gate.
    Rejected {
        /// Its gate statistic.
        d2: f64,
    },
    /// The update produced non-finite numbers and was discarded.
    NumericFailure,
}

/// Diagnostics of one processed observation.
#[derive(Debug, Clone, PartialEq)]
pub struct StepReport {
    /// Camera index in the layout.
    pub camera: usize,
    /// What happened.
    pub outcome: StepOutcome,
    /// Innovation of the fused detection (components in [`StepReport::components`] order).
    pub innovation: Vec<f64>,
    /// Components of the fused detection.
    pub components: Vec<Component>,
    /// Log-likelihood `ln N(ν; 0, S)` of the chosen detection's innovation under the filter's
    /// prediction, all its components (tilt included, before their own gate), without the
    /// gate's widening or soft inflation; set for fused and hard-rejected detections. It
    /// weighs the models of an interacting-multiple-model bank ([`crate::imm`]).
    pub log_likelihood: Option<f64>,
}

impl StepReport {
    /// Camera `camera`'s report before its block is updated: a numeric failure until the
    /// update says otherwise, nothing fused.
    pub(crate) fn failed(camera: usize) -> Self {
        Self {
            camera,
            outcome: StepOutcome::NumericFailure,
            innovation: Vec::new(),
            components: Vec::new(),
            log_likelihood: None,
        }
    }

    /// Records the fused components of `comps` (those `present`) and their innovations `nu`.
    pub(crate) fn set_fused(
        &mut self,
        comps: &[crate::observe::ComponentMeasurement],
        present: &[bool; 5],
        nu: &nalgebra::Vector5<f64>,
    ) {
        let fused = comps.iter().filter(|m| present[m.component.slot()]);
        self.innovation = fused.clone().map(|m| nu[m.component.slot()]).collect();
        self.components = fused.map(|m| m.component).collect();
    }
}

/// Filter-wide counters.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct TrackerCounters {
    /// Tracks started.
    pub initialisations: u64,
    /// Tracks dropped after `lost_after_s` without an accepted update.
    pub track_losses: u64,
    /// Factorisations that needed jitter or eigenvalue clamping, and shared-camera bank
    /// updates that could not be factorised and fell back to the combined track's update.
    pub repaired_factorisations: u64,
}
