//! The augmented UKF tracker (paper section 4, algorithm 1): one observation at a time, in
//! capture order, with per-camera gating, attitude-error, drag and tilt-bias states.

use crate::adapt::ManeuverAdaptation;
use crate::config::FilterConfig;
use crate::gate::{GateDecision, GateThresholds};
use crate::init::{InitialFix, Initialiser};
use crate::layout::{StateLayout, ACC, POS, TARGET_DIM, VEL};
use crate::motion::{propagate, transition};
use crate::observe::{components, fused_part, pitch_magnitude_mode};
use crate::update::{
    block_stats, gate_d2, gate_widening, kalman_update, log_likelihood, BlockContext, Masked,
};
use nalgebra::{DMatrix, DVector, Matrix3, Vector3};
use protocol::{CameraId, CaptureTime, Observation, TrackEstimate};

mod bank;
mod block;
mod cache;
mod mixture;
mod report;
mod share;
mod state;
pub use bank::{BankState, TargetModel};
pub use block::GateCost;
pub use report::{CameraCounters, StepError, StepOutcome, StepReport, TrackerCounters};
pub use state::{CameraState, TrackerState};

/// A state that cannot be given to a [`Tracker`] ([`Tracker::overwrite_state`],
/// [`Tracker::from_state`]).
#[derive(Debug, thiserror::Error)]
pub enum StateError {
    /// The state's own filter configuration is invalid.
    #[error(transparent)]
    Config(#[from] crate::config::InvalidConfig),
    /// Vector or matrix dimensions other than the layout's.
    #[error("state must have dimension {0}")]
    Dimension(usize),
    /// NaN or infinity in the state, covariance or random-walk rates.
    #[error("the state holds non-finite numbers")]
    NonFinite,
    /// More cameras than the configuration's `max_cameras`.
    #[error("{count} cameras, more than max_cameras = {max}")]
    TooManyCameras {
        /// Cameras in the state.
        count: usize,
        /// The configured limit.
        max: usize,
    },
    /// Maneuver-adaptation scales that are not finite and positive.
    #[error("the maneuver adaptation holds invalid numbers")]
    Adaptation,
    /// An IMM bank whose models or probabilities do not fit its configuration.
    #[error("the IMM bank's models or probabilities do not fit its configuration")]
    Imm,
    /// A model kind other than the configuration's (`process.model`).
    #[error("the state was written for another maneuver model than the configuration's")]
    Model,
    /// A camera id listed twice.
    #[error("camera `{0}` appears twice")]
    DuplicateCamera(CameraId),
    /// Dimensions that do not fit the number of cameras.
    #[error("state dimensions do not match {cameras} cameras ({states} states)")]
    Layout {
        /// Cameras in the state.
        cameras: usize,
        /// States their layout has.
        states: usize,
    },
}

/// `obs` may follow a filter at `last`: [`StepError::OutOfOrder`] when it is older.
pub(crate) fn in_capture_order(
    last: Option<CaptureTime>,
    obs: &Observation,
) -> Result<(), StepError> {
    match last {
        Some(t) if obs.t_capture < t => Err(StepError::OutOfOrder {
            t: obs.t_capture.ns(),
            filter_t: t.ns(),
        }),
        _ => Ok(()),
    }
}

#[derive(Debug, Clone)]
struct CameraSlot {
    id: CameraId,
    last_valid: Option<CaptureTime>,
    counters: CameraCounters,
    /// The nominal pose of its last observation (position, `world_from_cam` w-first).
    last_pose: Option<([f64; 3], [f64; 4])>,
    /// Its nominal pose has changed between observations: a gimbal or a vehicle camera.
    moving: bool,
    /// Consecutive frames whose best detection failed the hard gate (reset by an accepted
    /// one); see [`crate::config::GateConfig::lockout_frames`].
    rejection_streak: u32,
}

/// The augmented UKF. Cheap to clone, so callers can checkpoint it for roll-back and replay.
#[derive(Debug, Clone)]
pub struct Tracker {
    cfg: FilterConfig,
    layout: StateLayout,
    adaptation: ManeuverAdaptation,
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
    /// The last gate pass's block statistics ([`Tracker::gate_costs`]), for the update.
    block_cache: cache::BlockCache,
    /// The shared-camera IMM bank (`model = "imm_shared"`): `(x, P)` is its mixture.
    bank: Option<bank::TargetBank>,
}

impl Tracker {
    /// A tracker without cameras or track. Fails on an invalid configuration.
    pub fn new(cfg: FilterConfig) -> Result<Self, crate::config::InvalidConfig> {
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
        let bank = (cfg.process.model == crate::config::ManeuverModel::ImmShared)
            .then(|| bank::TargetBank::new(&cfg.process));
        Ok(Self {
            bank,
            thresholds: GateThresholds::new(&cfg.gate),
            adaptation: ManeuverAdaptation::default(),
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
            block_cache: cache::BlockCache::default(),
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
    /// Whether camera `c` (layout order) has been recognised as moving (gimbal, vehicle).
    pub fn camera_is_moving(&self, c: usize) -> Option<bool> {
        self.cameras.get(c).map(|s| s.moving)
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
    /// The maneuver adaptation's state (PSD scales).
    pub fn adaptation(&self) -> &ManeuverAdaptation {
        &self.adaptation
    }
    /// Estimated drag coefficient (1/s), if estimated.
    pub fn drag(&self) -> Option<f64> {
        self.layout.drag().map(|i| self.x[i])
    }
    /// Replaces the augmented state and covariance (restoring a snapshot, or tests that need a
    /// known state). Dimensions must match the current layout and values be finite.
    pub fn overwrite_state(&mut self, x: DVector<f64>, p: DMatrix<f64>) -> Result<(), StateError> {
        let n = self.layout.dim();
        if x.len() != n || p.nrows() != n || p.ncols() != n {
            return Err(StateError::Dimension(n));
        }
        // Over plain slices: nalgebra's element iterators cost more than the test itself (the
        // IMM overwrites every model before every observation: 4 % of its instructions).
        if x.as_slice()
            .iter()
            .chain(p.as_slice())
            .any(|v| !v.is_finite())
        {
            return Err(StateError::NonFinite);
        }
        self.x = x;
        // Exactly symmetric, as the update needs (a symmetric P is unchanged): each pair
        // becomes the mean of the two, in place.
        let mut p = p;
        let s = p.as_mut_slice();
        for b in 0..n {
            for a in 0..b {
                // (a, b) and (b, a) in column-major order.
                let mean = (s[a + b * n] + s[b + a * n]) * 0.5;
                s[a + b * n] = mean;
                s[b + a * n] = mean;
            }
        }
        self.p = p;
        self.reset_bank();
        Ok(())
    }

    /// The shared-camera bank's models all start again from `(x, P)` (after anything that
    /// replaced the state from outside the bank).
    pub(super) fn reset_bank(&mut self) {
        if let Some(bank) = &mut self.bank {
            bank.reset(&self.x, &self.p);
        }
    }

    /// The shared-camera bank's model probabilities (`model = "imm_shared"`), if it runs one.
    pub fn bank_probabilities(&self) -> Option<&[f64]> {
        self.bank.as_ref().map(|b| b.probabilities())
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
            self.attitude_rw(id.as_str(), false),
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
        if let Some(bank) = &mut self.bank {
            bank.grow(n);
        }
        self.cameras.push(CameraSlot {
            id: id.clone(),
            last_valid: None,
            counters: CameraCounters::default(),
            last_pose: None,
            moving: false,
            rejection_streak: 0,
        });
        Ok(c)
    }

    /// Attitude random walk (rad/√s) of a camera: its override, else the default of its kind.
    fn attitude_rw(&self, id: &str, moving: bool) -> f64 {
        let p = &self.cfg.process;
        let deg = match p.attitude_rw_per_camera.get(id) {
            Some(v) => *v,
            None if moving => p.attitude_rw_moving_deg_per_sqrt_s,
            None => p.attitude_rw_deg_per_sqrt_s,
        };
        deg.to_radians()
    }

    /// Notes camera `c`'s nominal pose; the first change marks it as moving and gives its
    /// attitude states the moving camera's random walk.
    fn note_pose(&mut self, c: usize, obs: &Observation) {
        let pose = (obs.cam_position, obs.world_from_cam);
        let slot = &self.cameras[c];
        if let Some((p0, q0)) = slot.last_pose {
            let moved = (0..3).any(|k| (p0[k] - pose.0[k]).abs() > 1e-3);
            // |⟨q0, q⟩| < cos(θ/2) for a rotation of more than θ ≈ 0.01°.
            let dot: f64 = (0..4).map(|k| q0[k] * pose.1[k]).sum();
            let turned = dot.abs() < (0.5 * 0.01f64.to_radians()).cos();
            if !slot.moving && (moved || turned) {
                let ra = self.attitude_rw(slot.id.as_str(), true);
                self.cameras[c].moving = true;
                let att = self.layout.attitude(c);
                for i in att..att + 3 {
                    self.rw_rate[i] = ra * ra;
                }
            }
        }
        self.cameras[c].last_pose = Some(pose);
    }

    /// Propagates the state to `t` (no-op before the first observation).
    pub fn predict_to(&mut self, t: CaptureTime) {
        if let Some(t0) = self.t {
            let dt = t.seconds_since(t0);
            if dt > 0.0 && self.bank.is_some() && self.target_valid {
                if let Some(bank) = &mut self.bank {
                    bank.predict(dt, &mut self.x, &mut self.p, &self.rw_rate);
                }
            } else if dt > 0.0 {
                let tr = transition(dt, self.adaptation.psd(&self.cfg.process));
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
    /// Detections of a class that is not fused (`fused_classes`) are left out first and
    /// counted (`other_class`); a reported detection index is the caller's.
    pub fn process(&mut self, obs: &Observation) -> Result<StepReport, StepError> {
        let Some(part) = fused_part(obs, &self.cfg.fused_classes) else {
            return self.process_fused(obs);
        };
        obs.validate()?;
        let mut report = self.process_fused(&part)?;
        self.cameras[report.camera].counters.other_class +=
            (obs.detections.len() - part.detections.len()) as u64;
        if let StepOutcome::Fused { detection, .. } = &mut report.outcome {
            let fused = &self.cfg.fused_classes;
            if let Some((i, _)) = obs
                .detections
                .iter()
                .enumerate()
                .filter(|(_, d)| fused.contains(&d.class))
                .nth(*detection)
            {
                *detection = i;
            }
        }
        Ok(report)
    }

    /// [`Tracker::process`] on an observation whose detections are all of fused classes.
    fn process_fused(&mut self, obs: &Observation) -> Result<StepReport, StepError> {
        obs.validate()?;
        in_capture_order(self.t, obs)?;
        let c = self.ensure_camera(&obs.camera)?;
        self.note_pose(c, obs);
        self.cameras[c].counters.observations += 1;
        let report = |outcome| StepReport {
            camera: c,
            outcome,
            innovation: Vec::new(),
            components: Vec::new(),
            log_likelihood: None,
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
            // The camera's attitude-error estimate survives a track loss: a new fix from its
            // corrected pose starts where the camera really looks (review item; the first round
            // used the nominal pose). The fix's covariance carries the full attitude prior, so
            // leaving out its cross-covariance with the (much better known) estimate is
            // conservative.
            let pose = obs
                .nominal_pose()
                .with_attitude_error(&self.attitude_error(c));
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
                    // A fix built from this detection already holds it: fusing it again would
                    // count one measurement twice (review item; the first round did).
                    if fix.includes_new {
                        self.cameras[c].last_valid = Some(obs.t_capture);
                        self.cameras[c].counters.accepted += 1;
                        return Ok(report(StepOutcome::Initialised));
                    }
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
                // Exactly symmetric, as the update needs (see `kalman_update`).
                self.p[(POS + k, POS + l)] = 0.5 * (fix.cov[(k, l)] + fix.cov[(l, k)]);
            }
            self.p[(VEL + k, VEL + k)] = self.cfg.init.sigma_velocity_mps.powi(2);
            self.p[(ACC + k, ACC + k)] = self.cfg.init.sigma_acceleration_mps2.powi(2);
        }
        self.t = Some(fix.t);
        self.adaptation.reset(fix.t);
        for cam in &mut self.cameras {
            cam.rejection_streak = 0;
        }
        self.target_valid = true;
        self.last_accepted = Some(fix.t);
        self.counters.initialisations += 1;
        self.reset_bank();
    }

    /// Position, velocity and acceleration `tau` seconds ahead of the current state, with the
    /// position covariance (CA model, state and covariance propagated together).
    pub fn predict_ahead(&self, tau: f64) -> (nalgebra::SVector<f64, 9>, Matrix3<f64>) {
        let psd = match &self.bank {
            Some(bank) => bank.mean_psd(),
            None => self.adaptation.psd(&self.cfg.process),
        };
        let tr = transition(tau.max(0.0), psd);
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
mod tests;
