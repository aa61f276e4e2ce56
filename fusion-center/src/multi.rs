//! Several targets at once (issue 15): a track manager over one [`Tracker`] per track, with
//! global-nearest-neighbour association of each camera frame's detections, births from two
//! cameras that agree, M-of-N confirmation and deaths of unsupported tracks.
//!
//! Per camera frame, in capture order:
//! 1. tracks without support for too long die (tentative after `tentative_timeout_s`, confirmed
//!    after the filter's `init.lost_after_s`; a tentative track also dies once its last
//!    `confirm_window` frames cannot hold `confirm_hits` hits);
//! 2. every track is predicted to the frame and each detection's gate statistic `d²` is read
//!    with the single-target filter's own gate ([`Tracker::gate_costs`]);
//! 3. confirmed tracks take detections first, then tentative ones take what is left: each
//!    stage is one assignment ([`crate::assign`]) with cost `d² / γ_hard(dof)`, pairs outside
//!    the hard gate forbidden and "no detection" at cost 1 (the hard gate itself). Giving
//!    confirmed tracks the first choice is what starves a ghost: a bearing-only intersection of
//!    two real targets' rays gets only the detections the real tracks left;
//! 4. each assigned track fuses its detection with the single-target update;
//! 5. detections inside no track's hard gate go to the birth pool ([`Initialiser::offer_all`]):
//!    a detection that agrees with a pending one of another camera starts a tentative track;
//! 6. a tentative track is confirmed with `confirm_hits` hits among its last `confirm_window`
//!    frames from at least `confirm_cameras` distinct cameras (`confirm_cameras_bearing_only`
//!    for a track that never had a range: a ghost intersection of two rays is confirmed by
//!    its two cameras frame after frame, but by no third one).
//!
//! **Camera states.** Every track carries the camera attitude-error, tilt-bias and drag states
//! of the single-target filter. A new track takes them from the oldest confirmed track (the
//! *anchor*) instead of the prior ([`Tracker::take_camera_states`]), so it starts with what the
//! site knows of its cameras; afterwards each track refines its own copy, so a later track
//! holds the anchor's knowledge at its birth plus its own data since. The camera estimate the
//! tracker reports is, per camera, that of the confirmed track that knows it best (smallest
//! attitude covariance). A joint filter over all tracks and cameras was not chosen: its cost
//! grows with the square of the tracks, and the 8-target frame budget is 100 µs.

use crate::assign::assign;
use crate::config::{FilterConfig, InvalidConfig};
use crate::filter::{GateCost, StepError, StepOutcome, Tracker};
use crate::gate::{GateDecision, GateThresholds};
use crate::init::Initialiser;
use nalgebra::{DMatrix, Vector3};
use protocol::{CameraId, CaptureTime, Detection, Observation, TrackEstimate};
use std::collections::{BTreeMap, BTreeSet, VecDeque};

mod config;
pub mod jpda;
pub mod replay;
mod state;
mod track;

pub use config::{Association, MultiConfig};
pub use protocol::status::MultiCounters;
pub use state::{MultiStateError, MultiTrackerState};
use track::Support;
pub use track::{Track, TrackStatus, CONFIRM_HITS_PER_CAMERA};

/// What one camera frame did.
#[derive(Debug, Clone, PartialEq)]
pub struct MultiStep {
    /// The camera's index in [`MultiTracker::camera_ids`].
    pub camera: usize,
    /// `(track ID, detection index in the observation)` of every fused detection.
    pub fused: Vec<(u32, usize)>,
    /// IDs of the tracks born at this frame.
    pub born: Vec<u32>,
    /// IDs of the tracks confirmed at this frame.
    pub confirmed: Vec<u32>,
    /// IDs of the tracks that died at this frame.
    pub died: Vec<u32>,
}

/// The multi-target tracker: every track's filter, the birth pool and the counters.
#[derive(Debug, Clone)]
pub struct MultiTracker {
    cfg: FilterConfig,
    multi: MultiConfig,
    /// A filter without track or cameras: each birth starts from a copy.
    blank: Tracker,
    thresholds: GateThresholds,
    tracks: Vec<Track>,
    births: Initialiser,
    camera_ids: Vec<CameraId>,
    next_id: u32,
    t: Option<CaptureTime>,
    counters: MultiCounters,
    /// χ²₆ threshold of `merge_probability`.
    merge_gate: f64,
    /// Pairs of track IDs (older, younger) that agree, since when.
    agreeing: BTreeMap<(u32, u32), CaptureTime>,
}

impl MultiTracker {
    /// A tracker without tracks. Each track's filter is `cfg`'s as the adaptive single filter,
    /// or with `multi.imm_per_track` the shared-camera IMM bank (about 2.5 filters' cost per
    /// track); fails on an invalid configuration.
    pub fn new(cfg: FilterConfig, multi: MultiConfig) -> Result<Self, InvalidConfig> {
        cfg.validate()?;
        multi.validate()?;
        let mut cfg = cfg;
        cfg.process.model = if multi.imm_per_track {
            crate::config::ManeuverModel::ImmShared
        } else {
            crate::config::ManeuverModel::Adaptive
        };
        let merge_gate = chi2_quantile(6.0, multi.merge_probability);
        Ok(Self {
            blank: Tracker::new(cfg.clone())?,
            thresholds: GateThresholds::new(&cfg.gate),
            cfg,
            multi,
            tracks: Vec::new(),
            births: Initialiser::default(),
            camera_ids: Vec::new(),
            next_id: 1,
            t: None,
            counters: MultiCounters::default(),
            merge_gate,
            agreeing: BTreeMap::new(),
        })
    }

    /// Every track, tentative and confirmed, in birth order.
    pub fn tracks(&self) -> &[Track] {
        &self.tracks
    }

    /// Cameras in the order they first reported.
    pub fn camera_ids(&self) -> &[CameraId] {
        &self.camera_ids
    }

    /// The counters.
    pub fn counters(&self) -> MultiCounters {
        self.counters
    }

    /// Time of the last processed frame.
    pub fn time(&self) -> Option<CaptureTime> {
        self.t
    }

    /// The oldest confirmed track: its camera states are the ones a new track takes.
    pub fn anchor(&self) -> Option<&Track> {
        self.tracks
            .iter()
            .find(|t| t.status == TrackStatus::Confirmed)
    }

    /// The attitude-error estimate of a camera (rad): that of the confirmed track that knows
    /// it best (the smallest attitude covariance trace), if any does.
    pub fn attitude_error(&self, camera: &CameraId) -> Option<Vector3<f64>> {
        self.tracks
            .iter()
            .filter(|t| t.status == TrackStatus::Confirmed)
            .filter_map(|t| {
                let c = t.tracker.camera_index(camera)?;
                let i = t.tracker.layout().attitude(c);
                let p = t.tracker.covariance();
                let trace = p[(i, i)] + p[(i + 1, i + 1)] + p[(i + 2, i + 2)];
                Some((trace, t.tracker.attitude_error(c)))
            })
            .min_by(|a, b| a.0.total_cmp(&b.0))
            .map(|(_, e)| e)
    }

    /// The published tracks: `(ID, estimate)` of every confirmed track, at the last frame's
    /// time (every track is predicted to each frame).
    pub fn estimates(&self) -> Vec<(u32, TrackEstimate)> {
        self.tracks
            .iter()
            .filter(|t| t.status == TrackStatus::Confirmed)
            .filter_map(|t| Some((t.id, t.tracker.estimate()?)))
            .collect()
    }

    /// Processes one camera frame in capture order (see the module text). Detections of
    /// classes outside `fused_classes` are left out first.
    pub fn process(&mut self, obs: &Observation) -> Result<MultiStep, StepError> {
        obs.validate()?;
        crate::filter::in_capture_order(self.t, obs)?;
        let camera = match self.camera_ids.iter().position(|c| c == &obs.camera) {
            Some(c) => c,
            None if self.camera_ids.len() >= self.cfg.max_cameras => {
                return Err(StepError::TooManyCameras(obs.camera.clone()))
            }
            None => {
                self.camera_ids.push(obs.camera.clone());
                self.camera_ids.len() - 1
            }
        };
        let t = obs.t_capture;
        self.t = Some(t);
        self.counters.frames += 1;
        self.counters.detections += obs.detections.len() as u64;
        let mut step = MultiStep {
            camera,
            fused: Vec::new(),
            born: Vec::new(),
            confirmed: Vec::new(),
            died: Vec::new(),
        };
        self.bury(t, &mut step);

        let costs: Vec<Vec<GateCost>> = self
            .tracks
            .iter_mut()
            .map(|tr| tr.tracker.gate_costs(obs))
            .collect();
        let n_det = obs.detections.len();
        let mut taken = vec![false; n_det];
        let mut assigned: Vec<Option<usize>> = vec![None; self.tracks.len()];
        // Full JPDA: each track's gated detections with their β, and β₀.
        let mut mixtures: Vec<Option<Mixture>> = vec![None; self.tracks.len()];
        for status in [TrackStatus::Confirmed, TrackStatus::Tentative] {
            let rows: Vec<usize> = (0..self.tracks.len())
                .filter(|&k| self.tracks[k].status == status)
                .collect();
            let (pairs, weights) = self.associate(&rows, &costs, &taken);
            for tw in weights {
                mixtures[tw.track] = Some((tw.detections, tw.beta0));
            }
            for (k, j) in pairs {
                assigned[k] = Some(j);
                taken[j] = true;
            }
        }
        for (k, j) in assigned.iter().enumerate() {
            let fused_class = |j: usize| self.cfg.fused_classes.contains(&obs.detections[j].class);
            // The full JPDA update where the stage gave weights (a track the nearest-neighbour
            // choice left out is updated too, with β₀ above every β; its support is a miss).
            let mixture = mixtures[k].take().and_then(|(w, beta0)| {
                // Detections of other classes are not the target: their β goes to β₀.
                let (kept, other): (Vec<_>, Vec<_>) =
                    w.into_iter().partition(|&(j, _)| fused_class(j));
                let beta0 = beta0 + other.iter().map(|(_, b)| b).sum::<f64>();
                (!kept.is_empty() && kept.iter().any(|(_, b)| *b > 0.0)).then_some((kept, beta0))
            });
            let support = match (j, mixture) {
                (Some(j), _) if !fused_class(*j) => Support::OtherClass,
                (j, Some((w, beta0))) => {
                    let fused = self.tracks[k]
                        .tracker
                        .process_mixture(obs, &w, beta0)
                        .is_ok_and(|r| matches!(r.outcome, StepOutcome::Fused { .. }));
                    match (fused, j) {
                        (true, Some(j)) => {
                            step.fused.push((self.tracks[k].id, *j));
                            Support::Fused(camera)
                        }
                        _ => Support::Miss,
                    }
                }
                (Some(j), None) => {
                    let single = with_one(obs, &obs.detections[*j]);
                    let fused = self.tracks[k]
                        .tracker
                        .process(&single)
                        .is_ok_and(|r| matches!(r.outcome, StepOutcome::Fused { .. }));
                    if fused {
                        step.fused.push((self.tracks[k].id, *j));
                        Support::Fused(camera)
                    } else {
                        Support::Miss
                    }
                }
                (None, None) => Support::Miss,
            };
            let window = self.multi.confirm_window;
            let track = &mut self.tracks[k];
            track.record(support, window);
            if matches!(support, Support::Fused(_)) {
                track.last_hit = t;
                if let Some(j) = j {
                    track.ranged |= obs.detections[*j].range.is_some();
                }
            }
        }
        self.counters.fused += step.fused.len() as u64;

        let gated = |j: usize| {
            costs
                .iter()
                .any(|c| c.get(j).is_some_and(|g| g.decision != GateDecision::Reject))
        };
        let fused_class = |j: usize| self.cfg.fused_classes.contains(&obs.detections[j].class);
        let free: Vec<usize> = (0..n_det)
            .filter(|&j| !taken[j] && !gated(j) && fused_class(j))
            .collect();
        if !free.is_empty() {
            self.give_birth(obs, camera, &free, &mut step)?;
        }
        self.confirm(&mut step);
        self.merge(t, &mut step);
        Ok(step)
    }

    /// Kills the younger of two tracks that have agreed for `merge_after_s`.
    fn merge(&mut self, t: CaptureTime, step: &mut MultiStep) {
        let states: Vec<(u32, TrackStatus, Option<TrackEstimate>)> = self
            .tracks
            .iter()
            .map(|tr| (tr.id, tr.status, tr.tracker.estimate()))
            .collect();
        let mut agreeing = BTreeMap::new();
        let mut dead: BTreeSet<u32> = BTreeSet::new();
        for (a, (id_a, st_a, est_a)) in states.iter().enumerate() {
            for (id_b, st_b, est_b) in &states[a + 1..] {
                let (Some(ea), Some(eb)) = (est_a, est_b) else {
                    continue;
                };
                if *st_a != TrackStatus::Confirmed && *st_b != TrackStatus::Confirmed {
                    continue;
                }
                if !agree(ea, eb, self.merge_gate) {
                    continue;
                }
                // Tracks are in birth order: `a` is the older one.
                let key = (*id_a, *id_b);
                let since = self.agreeing.get(&key).copied().unwrap_or(t);
                agreeing.insert(key, since);
                if t.seconds_since(since) >= self.multi.merge_after_s && !dead.contains(id_a) {
                    dead.insert(*id_b);
                }
            }
        }
        self.agreeing = agreeing;
        if dead.is_empty() {
            return;
        }
        let counters = &mut self.counters;
        self.tracks.retain(|tr| {
            if !dead.contains(&tr.id) {
                return true;
            }
            counters.merged += 1;
            match tr.status {
                TrackStatus::Confirmed => counters.confirmed_deaths += 1,
                TrackStatus::Tentative => counters.tentative_deaths += 1,
            }
            step.died.push(tr.id);
            false
        });
    }

    /// Deaths before association: unsupported tracks and tentative ones that can no longer
    /// be confirmed.
    fn bury(&mut self, t: CaptureTime, step: &mut MultiStep) {
        let (lost, timeout) = (
            self.multi.confirmed_timeout_s,
            self.multi.tentative_timeout_s,
        );
        let (m, n) = (self.multi.confirm_hits, self.multi.confirm_window);
        let counters = &mut self.counters;
        self.tracks.retain(|tr| {
            let gap = t.seconds_since(tr.last_hit);
            let alive = match tr.status {
                TrackStatus::Confirmed => {
                    gap <= lost && tr.tracker.has_track() && !tr.other_class()
                }
                TrackStatus::Tentative => {
                    let hopeless = tr.recent.len() >= n && tr.hits() < m;
                    gap <= timeout && !hopeless && tr.tracker.has_track() && !tr.other_class()
                }
            };
            if !alive {
                step.died.push(tr.id);
                match tr.status {
                    TrackStatus::Confirmed => counters.confirmed_deaths += 1,
                    TrackStatus::Tentative => counters.tentative_deaths += 1,
                }
            }
            alive
        });
    }

    /// One assignment stage: `rows` (track indices) against the detections not yet `taken`;
    /// returns `(track index, detection index)` pairs and, for the full JPDA, each track's
    /// weights (none otherwise).
    fn associate(
        &mut self,
        rows: &[usize],
        costs: &[Vec<GateCost>],
        taken: &[bool],
    ) -> (Vec<(usize, usize)>, Vec<jpda::TrackWeights>) {
        let cols: Vec<usize> = (0..taken.len()).filter(|&j| !taken[j]).collect();
        if rows.is_empty() || cols.is_empty() {
            return (Vec::new(), Vec::new());
        }
        let association = self.multi.association;
        if association != Association::Gnn {
            let star = association == Association::JpdaStar;
            if let Some(stage) = jpda::jpda(rows, costs, taken, &self.thresholds, star) {
                self.counters.jpda_stages += 1;
                let weights = match association {
                    Association::Jpda | Association::JpdaStar => stage.weights,
                    _ => Vec::new(),
                };
                return (stage.pairs, weights);
            }
            self.counters.jpda_fallbacks += 1;
        }
        let (r, c) = (rows.len(), cols.len());
        // Columns: the free detections, then one "no detection" column per track.
        let mut m = DMatrix::from_element(r, c + r, f64::INFINITY);
        for (a, &k) in rows.iter().enumerate() {
            for (b, &j) in cols.iter().enumerate() {
                if let Some(g) = costs[k].get(j) {
                    if g.decision != GateDecision::Reject {
                        let (_, hard) = self.thresholds.for_dof(g.dof);
                        m[(a, b)] = g.d2 / hard;
                    }
                }
            }
            m[(a, c + a)] = 1.0;
        }
        // The dummy columns make every matrix feasible, and costs are ≤ 1: the solver cannot
        // fail here; a failure would leave the frame unassociated rather than stop the tracker.
        let Ok(sol) = assign(&m) else {
            return (Vec::new(), Vec::new());
        };
        let pairs = sol
            .row_to_col
            .iter()
            .enumerate()
            .filter_map(|(a, b)| b.filter(|&b| b < c).map(|b| (rows[a], cols[b])))
            .collect();
        (pairs, Vec::new())
    }

    /// Offers the free detections to the birth pool and starts a tentative track for each
    /// birth.
    fn give_birth(
        &mut self,
        obs: &Observation,
        camera: usize,
        free: &[usize],
        step: &mut MultiStep,
    ) -> Result<(), StepError> {
        self.counters.birth_offers += free.len() as u64;
        let mut pose = obs.nominal_pose();
        if let Some(err) = self.attitude_error(&obs.camera) {
            pose = pose.with_attitude_error(&err);
        }
        let detections: Vec<_> = free.iter().map(|&j| obs.detections[j].clone()).collect();
        let births =
            self.births
                .offer_all(&self.cfg.init, camera, obs.t_capture, &pose, &detections);
        for b in births {
            if self.tracks.len() >= self.multi.max_tracks {
                self.counters.births_refused += 1;
                continue;
            }
            let mut tracker = self.blank.clone();
            if self.multi.share_camera_states {
                if let Some(anchor) = self.anchor() {
                    tracker.take_camera_states(&anchor.tracker)?;
                }
            }
            let single = with_one(obs, &detections[b.detection]);
            tracker.start_from_fix(&b.fix, &single)?;
            let id = self.next_id;
            self.next_id = self.next_id.wrapping_add(1).max(1);
            let mut recent = VecDeque::with_capacity(self.multi.confirm_window);
            recent.push_back(Support::Fused(camera));
            self.tracks.push(Track {
                id,
                status: TrackStatus::Tentative,
                tracker,
                recent,
                ranged: b.ranged,
                last_hit: obs.t_capture,
            });
            self.counters.births += 1;
            step.born.push(id);
        }
        Ok(())
    }

    /// M-of-N confirmation of the tentative tracks.
    fn confirm(&mut self, step: &mut MultiStep) {
        let seen = self.camera_ids.len();
        for tr in &mut self.tracks {
            let need = if tr.ranged {
                self.multi.confirm_cameras
            } else {
                self.multi.confirm_cameras_bearing_only
            };
            if tr.status == TrackStatus::Tentative
                && tr.hits() >= self.multi.confirm_hits
                && !tr.other_class()
                && tr.cameras_fused(CONFIRM_HITS_PER_CAMERA) >= need.min(seen).max(1)
            {
                tr.status = TrackStatus::Confirmed;
                self.counters.confirmations += 1;
                step.confirmed.push(tr.id);
            }
        }
    }
}

/// A track's full-JPDA weights in one frame: `[(detection, β)]` and β₀.
type Mixture = (Vec<(usize, f64)>, f64);

/// `obs`'s frame with `detection` as its only detection, without copying the frame's other
/// detections first (a track's update, and a birth, take one detection of the frame).
fn with_one(obs: &Observation, detection: &Detection) -> Observation {
    Observation {
        camera: obs.camera.clone(),
        seq: obs.seq,
        t_capture: obs.t_capture,
        cam_position: obs.cam_position,
        world_from_cam: obs.world_from_cam,
        detections: vec![detection.clone()],
    }
}

/// Position and velocity of two estimates agree within `gate` (χ²₆ of their difference on the
/// summed covariance).
fn agree(a: &TrackEstimate, b: &TrackEstimate, gate: f64) -> bool {
    let d = nalgebra::Vector6::from_fn(|i, _| a.state[i] - b.state[i]);
    let s = nalgebra::Matrix6::from_fn(|i, j| a.covariance[9 * i + j] + b.covariance[9 * i + j]);
    match s.cholesky() {
        Some(ch) => {
            let d2 = d.dot(&ch.solve(&d));
            d2.is_finite() && d2 <= gate
        }
        None => false,
    }
}

/// The χ² quantile of `dof` degrees of freedom at probability `p` (the gate's own rule).
fn chi2_quantile(dof: f64, p: f64) -> f64 {
    use statrs::distribution::{ChiSquared, ContinuousCDF};
    ChiSquared::new(dof).map_or(f64::INFINITY, |c| c.inverse_cdf(p))
}

#[cfg(test)]
mod tests;
