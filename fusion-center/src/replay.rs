//! Runs the tracker over a stream of observations in arrival order: the one code path used by
//! `fusion-center replay`, by the simulator and by the tests. Repeated deliveries of a message
//! are dropped and counted as the live service does (see [`crate::reorder`]).

use crate::estimator::Estimator;
use crate::filter::{CameraCounters, StepError, StepOutcome, TrackerCounters};
use crate::motion::MotionModel;
use crate::reorder::ReorderBuffer;
use crate::selfcheck::SelfConsistency;
use crate::FilterConfig;
use protocol::files::EstimateRow;
use protocol::{CameraId, Observation};

/// Options of a replay.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ReplayOptions {
    /// Capture-time horizon of the reorder buffer (s).
    pub reorder_horizon_s: f64,
    /// Also compute the self-consistency metric.
    pub self_consistency: bool,
}

impl Default for ReplayOptions {
    fn default() -> Self {
        Self {
            reorder_horizon_s: 2.0,
            self_consistency: false,
        }
    }
}

/// The filter's output after one processed observation.
#[derive(Debug, Clone, PartialEq)]
pub struct StepRecord {
    /// The estimates-file row.
    pub row: EstimateRow,
    /// Position covariance, row-major 3×3.
    pub pos_cov: [f64; 9],
    /// Camera index (into [`ReplayOutput::camera_ids`]) of the observation.
    pub camera: usize,
    /// What the observation did.
    pub outcome: StepOutcome,
    /// Estimated attitude error (roll, pitch, yaw; rad) of every camera known at this step.
    pub attitude: Vec<[f64; 3]>,
}

/// Everything a replay produced.
#[derive(Debug, Clone)]
pub struct ReplayOutput {
    /// One record per processed observation while a track exists.
    pub steps: Vec<StepRecord>,
    /// Cameras in filter layout order.
    pub camera_ids: Vec<CameraId>,
    /// Per-camera counters, same order.
    pub camera_counters: Vec<CameraCounters>,
    /// Filter-wide counters.
    pub tracker_counters: TrackerCounters,
    /// Observations dropped by the reorder buffer as too late.
    pub too_late: u64,
    /// Repeated deliveries of an observation already received, dropped.
    pub duplicates: u64,
    /// Observations refused by the filter, with the reason.
    pub refused: Vec<(CameraId, StepError)>,
    /// Final drag estimate.
    pub drag: Option<f64>,
    /// Final tilt biases per camera.
    pub tilt_bias: Vec<Option<[f64; 2]>>,
    /// The self-consistency metric, if requested.
    pub self_consistency: Option<SelfConsistency>,
}

fn step_record(tracker: &Estimator, camera: usize, outcome: StepOutcome) -> Option<StepRecord> {
    let est = tracker.estimate()?;
    let c = &est.covariance;
    let mut pos_cov = [0.0; 9];
    for i in 0..3 {
        for j in 0..3 {
            pos_cov[3 * i + j] = c[9 * i + j];
        }
    }
    Some(StepRecord {
        row: EstimateRow::from(&est),
        pos_cov,
        camera,
        outcome,
        attitude: (0..tracker.layout().n_cameras())
            .map(|k| tracker.attitude_error(k).into())
            .collect(),
    })
}

/// Replays observations given in arrival order through a reorder buffer and the tracker;
/// duplicates and too-late ones are dropped and counted.
pub fn replay<'a>(
    observations: impl IntoIterator<Item = &'a Observation>,
    cfg: &FilterConfig,
    opts: ReplayOptions,
) -> Result<ReplayOutput, crate::config::InvalidConfig> {
    let mut tracker = Estimator::new(cfg.clone())?;
    let motion = MotionModel {
        jerk_psd: cfg.process.jerk_psd,
    };
    let mut buffer = ReorderBuffer::new(opts.reorder_horizon_s);
    let mut out = ReplayOutput {
        steps: Vec::new(),
        camera_ids: Vec::new(),
        camera_counters: Vec::new(),
        tracker_counters: TrackerCounters::default(),
        too_late: 0,
        duplicates: 0,
        refused: Vec::new(),
        drag: None,
        tilt_bias: Vec::new(),
        self_consistency: opts
            .self_consistency
            .then(|| SelfConsistency::new(cfg.tau_s)),
    };
    let run = |obs: Observation, out: &mut ReplayOutput, tracker: &mut Estimator| {
        if let (Some(sc), Some(c)) = (
            out.self_consistency.as_mut(),
            tracker.camera_index(&obs.camera),
        ) {
            if tracker.has_track() {
                let part = crate::observe::fused_part(&obs, &tracker.config().fused_classes);
                sc.evaluate(part.as_ref().unwrap_or(&obs), c, tracker.layout(), &motion);
            }
        }
        match tracker.process(&obs) {
            Ok(report) => {
                if let Some(rec) = step_record(tracker, report.camera, report.outcome) {
                    out.steps.push(rec);
                    if let (Some(sc), Some(t)) = (out.self_consistency.as_mut(), tracker.time()) {
                        sc.record_state(t, tracker.state());
                    }
                }
            }
            Err(e) => out.refused.push((obs.camera.clone(), e)),
        }
    };
    buffer.replay_in_capture_order(observations, |ready| run(ready, &mut out, &mut tracker));
    out.too_late = buffer.too_late();
    out.duplicates = buffer.duplicates();
    out.camera_ids = tracker.camera_ids();
    out.camera_counters = (0..out.camera_ids.len())
        .filter_map(|c| tracker.camera_counters(c))
        .collect();
    out.tracker_counters = tracker.counters();
    out.drag = tracker.drag();
    out.tilt_bias = (0..out.camera_ids.len())
        .map(|c| tracker.tilt_bias(c))
        .collect();
    Ok(out)
}
