//! The augmented UKF tracker (paper section 4, algorithm 1): one observation at a time, in
//! capture order, with per-camera gating, attitude-error, drag and tilt-bias states.

use crate::config::FilterConfig;
use crate::gate::{GateDecision, GateThresholds};
use crate::init::{InitialFix, Initialiser};
use crate::layout::{StateLayout, ACC, POS, TARGET_DIM, VEL};
use crate::motion::{propagate, MotionModel};
use crate::observe::{components, pitch_magnitude_mode, Component, ComponentMeasurement};
use crate::update::{block_stats, gate_d2, kalman_update, BlockContext, Masked};
use nalgebra::{DMatrix, DVector, Matrix3, Vector3};
use protocol::{CameraId, CaptureTime, Observation, TrackEstimate, ValidationError};
use thiserror::Error;

mod state;
pub use state::{CameraState, TrackerState};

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
}

/// Filter-wide counters.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct TrackerCounters {
    /// Tracks started.
    pub initialisations: u64,
    /// Tracks dropped after `lost_after_s` without an accepted update.
    pub track_losses: u64,
    /// Factorisations that needed jitter or eigenvalue clamping.
    pub repaired_factorisations: u64,
}

#[derive(Debug, Clone)]
struct CameraSlot {
    id: CameraId,
    last_valid: Option<CaptureTime>,
    counters: CameraCounters,
}

/// The augmented UKF. Cheap to clone, so callers can checkpoint it for roll-back and replay.
#[derive(Debug, Clone)]
pub struct Tracker {
    cfg: FilterConfig,
    layout: StateLayout,
    motion: MotionModel,
    thresholds: GateThresholds,
    x: DVector<f64>,
    p: DMatrix<f64>,
    rw_rate: DVector<f64>,
    cameras: Vec<CameraSlot>,
    t: Option<CaptureTime>,
    target_valid: bool,
    last_accepted: Option<CaptureTime>,
    initialiser: Initialiser,
    counters: TrackerCounters,
}

impl Tracker {
    /// A tracker without cameras or track. Fails on an invalid configuration.
    pub fn new(cfg: FilterConfig) -> Result<Self, String> {
        cfg.validate()?;
        let layout = StateLayout::new(cfg.drag_state, cfg.tilt_bias_states);
        let n = layout.dim();
        let mut x = DVector::zeros(n);
        let mut p = DMatrix::zeros(n, n);
        let mut rw_rate = DVector::zeros(n);
        if let Some(d) = layout.drag() {
            x[d] = cfg.init.drag_initial_per_s;
            p[(d, d)] = cfg.init.sigma_drag_per_s.powi(2);
            rw_rate[d] = cfg.process.drag_rw_per_sqrt_s.powi(2);
        }
        for i in 0..TARGET_DIM {
            p[(i, i)] = 1.0;
        }
        Ok(Self {
            thresholds: GateThresholds::new(&cfg.gate),
            motion: MotionModel {
                jerk_psd: cfg.process.jerk_psd,
            },
            cfg,
            layout,
            x,
            p,
            rw_rate,
            cameras: Vec::new(),
            t: None,
            target_valid: false,
            last_accepted: None,
            initialiser: Initialiser::default(),
            counters: TrackerCounters::default(),
        })
    }

    /// The configuration in use.
    pub fn config(&self) -> &FilterConfig {
        &self.cfg
    }
    /// Whether a confirmed track exists.
    pub fn has_track(&self) -> bool {
        self.target_valid
    }
    /// Time of the current state.
    pub fn time(&self) -> Option<CaptureTime> {
        self.t
    }
    /// The full augmented state.
    pub fn state(&self) -> &DVector<f64> {
        &self.x
    }
    /// The full augmented covariance.
    pub fn covariance(&self) -> &DMatrix<f64> {
        &self.p
    }
    /// The state layout.
    pub fn layout(&self) -> &StateLayout {
        &self.layout
    }
    /// Camera ids in layout order.
    pub fn camera_ids(&self) -> Vec<CameraId> {
        self.cameras.iter().map(|c| c.id.clone()).collect()
    }
    /// Counters of camera `c` (layout order).
    pub fn camera_counters(&self, c: usize) -> Option<CameraCounters> {
        self.cameras.get(c).map(|s| s.counters)
    }
    /// Filter-wide counters.
    pub fn counters(&self) -> TrackerCounters {
        self.counters
    }
    /// Estimated attitude error (roll, pitch, yaw; rad) of camera `c`.
    pub fn attitude_error(&self, c: usize) -> Vector3<f64> {
        let i = self.layout.attitude(c);
        Vector3::new(self.x[i], self.x[i + 1], self.x[i + 2])
    }
    /// Estimated tilt bias (roll, pitch; rad) of camera `c`, if estimated.
    pub fn tilt_bias(&self, c: usize) -> Option<[f64; 2]> {
        self.layout.bias(c).map(|i| [self.x[i], self.x[i + 1]])
    }
    /// Estimated drag coefficient (1/s), if estimated.
    pub fn drag(&self) -> Option<f64> {
        self.layout.drag().map(|i| self.x[i])
    }
    /// Replaces the augmented state and covariance (restoring a snapshot, or tests that need a
    /// known state). Dimensions must match the current layout and values be finite.
    pub fn overwrite_state(&mut self, x: DVector<f64>, p: DMatrix<f64>) -> Result<(), String> {
        let n = self.layout.dim();
        if x.len() != n || p.nrows() != n || p.ncols() != n {
            return Err(format!("state must have dimension {n}"));
        }
        if x.iter().chain(p.iter()).any(|v| !v.is_finite()) {
            return Err("state must be finite".into());
        }
        self.x = x;
        self.p = p;
        Ok(())
    }

    /// Index of a camera, if it has reported.
    pub fn camera_index(&self, id: &CameraId) -> Option<usize> {
        self.cameras.iter().position(|c| &c.id == id)
    }

    fn ensure_camera(&mut self, id: &CameraId) -> Result<usize, StepError> {
        if let Some(i) = self.camera_index(id) {
            return Ok(i);
        }
        if self.cameras.len() >= self.cfg.max_cameras {
            return Err(StepError::TooManyCameras(id.clone()));
        }
        let c = self.layout.push_camera();
        let n = self.layout.dim();
        let old = self.x.len();
        self.x = self.x.clone().resize_vertically(n, 0.0);
        self.p = self.p.clone().resize(n, n, 0.0);
        self.rw_rate = self.rw_rate.clone().resize_vertically(n, 0.0);
        let att = self.layout.attitude(c);
        let (sa, ra) = (
            self.cfg.init.sigma_attitude_deg.to_radians(),
            self.cfg.process.attitude_rw_deg_per_sqrt_s.to_radians(),
        );
        for i in att..att + 3 {
            self.p[(i, i)] = sa * sa;
            self.rw_rate[i] = ra * ra;
        }
        if let Some(b) = self.layout.bias(c) {
            let (sb, rb) = (
                self.cfg.init.sigma_tilt_bias_deg.to_radians(),
                self.cfg.process.bias_rw_deg_per_sqrt_s.to_radians(),
            );
            for i in b..b + 2 {
                self.p[(i, i)] = sb * sb;
                self.rw_rate[i] = rb * rb;
            }
        }
        debug_assert_eq!(old + self.layout.camera_block_dim(), n);
        self.cameras.push(CameraSlot {
            id: id.clone(),
            last_valid: None,
            counters: CameraCounters::default(),
        });
        Ok(c)
    }

    /// Propagates the state to `t` (no-op before the first observation).
    pub fn predict_to(&mut self, t: CaptureTime) {
        if let Some(t0) = self.t {
            let dt = t.seconds_since(t0);
            if dt > 0.0 {
                let tr = self.motion.for_dt(dt);
                propagate(
                    &mut self.x,
                    &mut self.p,
                    &tr,
                    &self.layout,
                    &self.rw_rate,
                    dt,
                );
            }
        }
        self.t = Some(t);
    }

    /// Processes one observation in capture order: validation, prediction, gating, update.
    pub fn process(&mut self, obs: &Observation) -> Result<StepReport, StepError> {
        obs.validate()?;
        if let Some(t) = self.t {
            if obs.t_capture < t {
                return Err(StepError::OutOfOrder {
                    t: obs.t_capture.ns(),
                    filter_t: t.ns(),
                });
            }
        }
        let c = self.ensure_camera(&obs.camera)?;
        self.cameras[c].counters.observations += 1;
        let report = |outcome| StepReport {
            camera: c,
            outcome,
            innovation: Vec::new(),
            components: Vec::new(),
        };
        if self.target_valid {
            let lost = self
                .last_accepted
                .is_none_or(|la| obs.t_capture.seconds_since(la) > self.cfg.init.lost_after_s);
            if lost {
                self.target_valid = false;
                self.counters.track_losses += 1;
                self.initialiser.clear();
            }
        }
        if !self.target_valid {
            if obs.detections.is_empty() {
                self.cameras[c].counters.empty += 1;
                return Ok(report(StepOutcome::NoDetection));
            }
            let pose = obs.nominal_pose();
            let seen = self.cameras.len();
            let fix = self.initialiser.offer(
                &self.cfg.init,
                c,
                seen,
                obs.t_capture,
                &pose,
                &obs.detections,
            );
            return match fix {
                Some(fix) => {
                    self.start_track(&fix);
                    let mut r = self.update(c, obs);
                    if matches!(
                        r.outcome,
                        StepOutcome::Fused { .. } | StepOutcome::Rejected { .. }
                    ) {
                        r.outcome = StepOutcome::Initialised;
                    }
                    Ok(r)
                }
                None => {
                    self.cameras[c].counters.initialising += 1;
                    Ok(report(StepOutcome::Initialising))
                }
            };
        }
        self.predict_to(obs.t_capture);
        if obs.detections.is_empty() {
            self.cameras[c].counters.empty += 1;
            return Ok(report(StepOutcome::NoDetection));
        }
        Ok(self.update(c, obs))
    }

    fn start_track(&mut self, fix: &InitialFix) {
        let n = self.layout.dim();
        for i in 0..TARGET_DIM {
            self.x[i] = 0.0;
            for j in 0..n {
                self.p[(i, j)] = 0.0;
                self.p[(j, i)] = 0.0;
            }
        }
        for k in 0..3 {
            self.x[POS + k] = fix.p[k];
            for l in 0..3 {
                self.p[(POS + k, POS + l)] = fix.cov[(k, l)];
            }
            self.p[(VEL + k, VEL + k)] = self.cfg.init.sigma_velocity_mps.powi(2);
            self.p[(ACC + k, ACC + k)] = self.cfg.init.sigma_acceleration_mps2.powi(2);
        }
        self.t = Some(fix.t);
        self.target_valid = true;
        self.last_accepted = Some(fix.t);
        self.counters.initialisations += 1;
    }

    fn update(&mut self, c: usize, obs: &Observation) -> StepReport {
        match self.layout.block_indices(c).len() {
            12 => self.update_block::<12>(c, obs),
            13 => self.update_block::<13>(c, obs),
            14 => self.update_block::<14>(c, obs),
            15 => self.update_block::<15>(c, obs),
            _ => {
                self.cameras[c].counters.numeric_failures += 1;
                StepReport {
                    camera: c,
                    outcome: StepOutcome::NumericFailure,
                    innovation: Vec::new(),
                    components: Vec::new(),
                }
            }
        }
    }

    /// Gating and update of camera `c`'s block (`NS` block states): predict the observation
    /// once, gate every detection's geometric sub-block, fuse the one with the smallest `d²`.
    fn update_block<const NS: usize>(&mut self, c: usize, obs: &Observation) -> StepReport {
        let pose = obs.nominal_pose();
        let use_tilt = self.cfg.use_tilt;
        let with_tilt = use_tilt
            && obs
                .detections
                .iter()
                .any(|d| d.roll.is_some() || d.pitch.is_some() || d.pitch_abs.is_some());
        let pitch_abs = with_tilt && pitch_magnitude_mode(&obs.detections);
        let mut report = StepReport {
            camera: c,
            outcome: StepOutcome::NumericFailure,
            innovation: Vec::new(),
            components: Vec::new(),
        };
        let ctx = BlockContext {
            pose: &pose,
            with_tilt,
            has_drag: self.layout.drag().is_some(),
            has_bias: self.layout.has_bias(),
            pitch_abs,
            ukf: &self.cfg.ukf,
        };
        let stats = self
            .layout
            .block_indices(c)
            .try_into()
            .ok()
            .and_then(|idx: [usize; NS]| block_stats::<NS>(&self.x, &self.p, idx, &ctx));
        let Some(stats) = stats else {
            self.cameras[c].counters.numeric_failures += 1;
            return report;
        };
        if stats.repaired {
            self.counters.repaired_factorisations += 1;
        }
        // Paper eq. (Ppos): widening by the time since this camera's last valid detection.
        let widen_dt = self.cameras[c]
            .last_valid
            .map_or(self.cfg.gate.widen_cap_s, |t| {
                obs.t_capture.seconds_since(t)
            })
            .clamp(0.0, self.cfg.gate.widen_cap_s);
        let candidates: Vec<(Vec<ComponentMeasurement>, Masked)> = obs
            .detections
            .iter()
            .map(|d| {
                let comps = components(d, use_tilt, pitch_abs);
                let masked = Masked::new(&comps);
                (comps, masked)
            })
            .collect();
        let (best, d2) = candidates
            .iter()
            .enumerate()
            .map(|(k, (_, m))| (k, gate_d2(&stats, m, &self.cfg.gate, widen_dt, &pose)))
            .fold(
                (0, f64::INFINITY),
                |acc, (k, d2)| if d2 < acc.1 { (k, d2) } else { acc },
            );
        let (comps, masked) = &candidates[best];
        let decision = self.thresholds.decide(d2, masked.geometric_dof());
        if decision == GateDecision::Reject {
            self.cameras[c].counters.rejected += 1;
            report.outcome = StepOutcome::Rejected { d2 };
            return report;
        }
        let inflation = if decision == GateDecision::Soft {
            self.cfg.gate.soft_inflation
        } else {
            1.0
        };
        let Some(nu) = kalman_update(&mut self.x, &mut self.p, &stats, masked, inflation) else {
            self.cameras[c].counters.numeric_failures += 1;
            return report;
        };
        report.innovation = comps.iter().map(|m| nu[m.component.slot()]).collect();
        report.components = comps.iter().map(|m| m.component).collect();
        let counters = &mut self.cameras[c].counters;
        match decision {
            GateDecision::Soft => counters.soft += 1,
            _ => counters.accepted += 1,
        }
        self.cameras[c].last_valid = Some(obs.t_capture);
        self.last_accepted = Some(obs.t_capture);
        report.outcome = StepOutcome::Fused {
            detection: best,
            d2,
            decision,
        };
        report
    }

    /// Position, velocity and acceleration `tau` seconds ahead of the current state, with the
    /// position covariance (CA model, state and covariance propagated together).
    pub fn predict_ahead(&self, tau: f64) -> (nalgebra::SVector<f64, 9>, Matrix3<f64>) {
        let tr = self.motion.for_dt(tau.max(0.0));
        let x9 = tr.f * self.x.fixed_rows::<TARGET_DIM>(0);
        let p9 = self.p.fixed_view::<TARGET_DIM, TARGET_DIM>(0, 0);
        let pp = tr.f * p9 * tr.f.transpose() + tr.q;
        (x9, pp.fixed_view::<3, 3>(0, 0).into_owned())
    }

    /// The published track: state, covariance and the τ-ahead prediction.
    pub fn estimate(&self) -> Option<TrackEstimate> {
        let t = self.t?;
        if !self.target_valid {
            return None;
        }
        let tau = self.cfg.tau_s;
        let (pred, pred_cov) = self.predict_ahead(tau);
        let mut state = [0.0; 9];
        state.copy_from_slice(&self.x.as_slice()[..9]);
        let covariance = (0..81).map(|k| self.p[(k / 9, k % 9)]).collect();
        let mut pc = [0.0; 9];
        for k in 0..9 {
            pc[k] = pred_cov[(k / 3, k % 3)];
        }
        Some(TrackEstimate {
            t_ns: t.ns(),
            state,
            covariance,
            pred_t_ns: t.plus_seconds(tau).ns(),
            pred_position: [pred[0], pred[1], pred[2]],
            pred_covariance: pc,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::observe::{predict_block, BlockState};
    use protocol::geometry::{world_from_cam_from_ypr, CameraPose};

    #[test]
    fn position_jacobian_matches_analytic_bearing_derivatives() {
        // Camera at the origin looking north: az = atan2(y, x), el = atan2(z, hypot(x, y)).
        let pose = CameraPose::new(Vector3::zeros(), world_from_cam_from_ypr(0.0, 0.0, 0.0));
        let (x, y, z) = (80.0, 15.0, -20.0);
        let mean = BlockState {
            p: Vector3::new(x, y, z),
            v: Vector3::zeros(),
            a: Vector3::zeros(),
            attitude_error: Vector3::zeros(),
            k_d: 0.0,
            bias: [0.0; 2],
        };
        let j = crate::update::position_jacobian(&pose, &mean);
        let rho2 = x * x + y * y;
        let rho = rho2.sqrt();
        let r2 = rho2 + z * z;
        let r = r2.sqrt();
        #[rustfmt::skip]
        let expected = [
            [-y / rho2,               x / rho2,               0.0],
            [-x * z / (r2 * rho),     -y * z / (r2 * rho),    rho / r2],
            [x / r,                   y / r,                  z / r],
        ];
        for (i, row) in expected.iter().enumerate() {
            for (k, e) in row.iter().enumerate() {
                assert!(
                    (j[(i, k)] - e).abs() < 1e-12,
                    "J[{i},{k}] = {} vs {e}",
                    j[(i, k)]
                );
            }
        }
    }

    #[test]
    fn position_jacobian_matches_central_differences_with_attitude_error() {
        let pose = CameraPose::new(
            Vector3::new(5.0, -3.0, -1.0),
            world_from_cam_from_ypr(0.7, 0.3, 0.05),
        );
        let mean = BlockState {
            p: Vector3::new(60.0, 50.0, -25.0),
            v: Vector3::zeros(),
            a: Vector3::zeros(),
            attitude_error: Vector3::new(0.01, -0.02, 0.015),
            k_d: 0.0,
            bias: [0.0; 2],
        };
        let j = crate::update::position_jacobian(&pose, &mean);
        for k in 0..3 {
            let (mut plus, mut minus) = (mean, mean);
            plus.p[k] += 1e-4;
            minus.p[k] -= 1e-4;
            let (zp, zm) = (
                predict_block(&pose, &plus, false),
                predict_block(&pose, &minus, false),
            );
            for i in 0..3 {
                let fd = (zp[i] - zm[i]) / 2e-4;
                assert!(
                    (j[(i, k)] - fd).abs() < 1e-7 * (1.0 + fd.abs()),
                    "J[{i},{k}]"
                );
            }
        }
    }
}
