//! The fusion center's state outside Zenoh: one received sample at a time through signature,
//! decoding, validation, the clock-step monitor and the roll-back history to the track, with
//! every refusal counted by reason. No I/O, so a replay of a recording runs the same code.

use super::lists::{list_of, ListLatency};
use super::now_ns;
use crate::clock::{ClockConfig, ClockMonitor, ClockVerdict};
use crate::config::{FusionConfig, InvalidConfig};
use crate::estimator::Estimator;
use crate::filter::{StateError, StepOutcome};
use crate::history::{History, Ingest};
use crate::multi::MultiTracker;
use crate::snapshot::Snapshot;
use crate::GateDecision;
use protocol::keys::camera_of_obs_key;
use protocol::status::{CameraStatus, FusionStatus};
use protocol::wire::decode_observation;
use protocol::CameraId;
use std::collections::{BTreeMap, VecDeque};
use std::sync::Arc;

/// Checkpoint spacing of the roll-back history (observations): a checkpoint before every one,
/// so a late arrival replays only what came after it (the demo's replayed observations fell
/// from 16 598 to 10 328 against a spacing of 8; the memory budget widens it when the window
/// outgrows it, see [`History`]).
const CHECKPOINT_EVERY: usize = 1;
/// Most latency samples kept for the quantiles.
const LATENCY_SAMPLES: usize = 20_000;

#[derive(Default)]
struct Counters {
    received: u64,
    duplicate: u64,
    too_late: u64,
    invalid_pre: u64,
    rejected: BTreeMap<String, u64>,
    soft: u64,
    last_capture_ns: i64,
}

/// Why a sample was refused before the filter (the keys of `CameraStatus::rejected`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RejectReason {
    /// Empty, truncated, trailing bytes, or not a valid encoding.
    Malformed,
    /// A schema version this build does not read.
    Version,
    /// Decoded, but a field is out of range (NaN, ∞, bad sigma, too many detections, …).
    InvalidValue,
    /// The payload names another camera than its key.
    CameraMismatch,
    /// A camera not in the configured list, or a key that names no camera.
    UnknownCamera,
    /// Captured further in the future than the clock tolerance.
    FutureTime,
    /// No signature from a camera that must sign.
    Unsigned,
    /// A signature that does not verify.
    Forged,
    /// A validly signed observation seen before (sequence far behind, capture time not newer).
    Replayed,
    /// Stamped by a camera clock that stepped (quarantined, see [`crate::clock`]).
    ClockStep,
}

impl RejectReason {
    /// The counter name.
    pub fn name(self) -> &'static str {
        match self {
            RejectReason::Malformed => "malformed",
            RejectReason::Version => "version",
            RejectReason::InvalidValue => "invalid_value",
            RejectReason::CameraMismatch => "camera_mismatch",
            RejectReason::UnknownCamera => "unknown_camera",
            RejectReason::FutureTime => "future_time",
            RejectReason::Unsigned => "unsigned",
            RejectReason::Forged => "forged",
            RejectReason::Replayed => "replayed",
            RejectReason::ClockStep => "clock_step",
        }
    }

    fn of(e: &protocol::wire::DecodeError) -> Self {
        match e {
            protocol::wire::DecodeError::UnknownVersion(_) => RejectReason::Version,
            protocol::wire::DecodeError::Invalid(_) => RejectReason::InvalidValue,
            _ => RejectReason::Malformed,
        }
    }
}

impl Counters {
    fn reject(&mut self, reason: RejectReason) {
        self.invalid_pre += 1;
        *self.rejected.entry(reason.name().to_string()).or_default() += 1;
    }
}

/// The newest [`LATENCY_SAMPLES`] latencies (a ring: dropping the oldest of a `Vec` moved
/// 160 kB per published track once it was full).
struct Latency {
    processing_us: VecDeque<f64>,
    age_ms: VecDeque<f64>,
    lists: ListLatency,
}

/// Nearest-rank quantile ([`protocol::stats::quantile`]) of unsorted values; 0 when empty.
pub(super) fn quantile(v: &VecDeque<f64>, q: f64) -> f64 {
    let mut s: Vec<f64> = v.iter().copied().collect();
    s.sort_by(f64::total_cmp);
    protocol::stats::quantile(&s, q).unwrap_or(0.0)
}

pub(super) fn push_bounded(v: &mut VecDeque<f64>, x: f64) {
    if v.len() >= LATENCY_SAMPLES {
        v.pop_front();
    }
    v.push_back(x);
}

/// A received sample after the checks that need no state of the fusion center: the camera
/// named by the key, its signature, decoding, and the camera named in the payload.
#[derive(Debug, Clone)]
pub struct Prepared {
    key: String,
    /// The counter row: the camera id, or `?` for keys of no configured camera.
    camera: String,
    /// The observation and whether it was signed, or why it was refused (with a message).
    result: Result<(protocol::Observation, bool), (RejectReason, String)>,
}

impl Prepared {
    /// The camera's counter row: its id, or `?` for a key of no configured camera.
    pub fn camera(&self) -> &str {
        &self.camera
    }
}

/// The stateless part of the intake: which cameras are allowed, their keys. Shared with the
/// receive threads, which run signature verification and decoding in parallel with the
/// filter thread.
#[derive(Debug)]
pub struct Intake {
    site: String,
    cameras: Vec<String>,
    keys: BTreeMap<String, protocol::signing::CameraKey>,
    require_signatures: bool,
}

impl Intake {
    /// Checks and decodes one sample (key expression, payload).
    pub fn prepare(&self, key: &str, payload: &[u8]) -> Prepared {
        let named = camera_of_obs_key(&self.site, key);
        let known =
            named.is_some_and(|id| self.cameras.is_empty() || self.cameras.iter().any(|c| c == id));
        // Unlisted cameras share one counter row: a flood of invented ids must not grow the
        // status without bound.
        let camera = match named {
            Some(id) if known => id.to_string(),
            _ => "?".to_string(),
        };
        let result = self.check(key, &camera, known, payload);
        Prepared {
            key: key.to_string(),
            camera,
            result,
        }
    }

    fn check(
        &self,
        key: &str,
        camera: &str,
        known: bool,
        payload: &[u8],
    ) -> Result<(protocol::Observation, bool), (RejectReason, String)> {
        if !known {
            return Err((
                RejectReason::UnknownCamera,
                format!("{key}: not the key of a configured camera"),
            ));
        }
        let camera_key = self.keys.get(camera);
        let body = match camera_key.map(|k| k.verify(payload)) {
            Some(Ok(body)) => body,
            Some(Err(e)) => {
                let reason = match e {
                    protocol::signing::SignatureError::Unsigned => RejectReason::Unsigned,
                    protocol::signing::SignatureError::Forged => RejectReason::Forged,
                };
                return Err((reason, format!("{key}: {e}")));
            }
            None if self.require_signatures => {
                return Err((
                    RejectReason::Unsigned,
                    format!("{key}: unsigned, and every camera must sign"),
                ));
            }
            None => payload,
        };
        let obs =
            decode_observation(body).map_err(|e| (RejectReason::of(&e), format!("{key}: {e}")))?;
        if obs.camera.as_str() != camera {
            return Err((
                RejectReason::CameraMismatch,
                format!("{key}: observation names camera `{}`", obs.camera),
            ));
        }
        Ok((obs, camera_key.is_some()))
    }
}

/// The service's state outside Zenoh, so that it can be driven by tests directly.
pub struct Fusion {
    site: String,
    node: String,
    max_future_ns: i64,
    intake: Arc<Intake>,
    replay_window: u64,
    /// Newest sequence number and capture time of each signing camera.
    signed_high: BTreeMap<String, (u64, i64)>,
    clock: ClockConfig,
    clocks: BTreeMap<String, ClockMonitor>,
    pub(super) history: History,
    /// The multi-target tracker beside the single-target filter (`[multi] enabled`), with its
    /// own roll-back history over the same observations.
    pub(super) multi: Option<History<MultiTracker>>,
    counters: BTreeMap<String, Counters>,
    latency: Latency,
    /// Gate decision of the last processed observation, for the recording.
    pub last_gate: Option<crate::record::GateRecord>,
    /// Latest nominal position of every camera, for the 3-D scene.
    pub camera_positions: BTreeMap<String, [f64; 3]>,
    /// When set, [`Fusion::handle`] does not compute the track (it returns
    /// `Processed(None)`); the caller asks [`Fusion::track`] when it publishes. The service
    /// sets it while samples are queued behind the current one (see [`run`]).
    pub defer_track: bool,
}

/// Why a snapshot was not restored ([`Fusion::restore`]).
#[derive(Debug, thiserror::Error)]
pub enum RestoreError {
    /// Written by the fusion center of another site.
    #[error("written for site `{0}`")]
    OtherSite(String),
    /// Written with a `[filter]` configuration other than this one.
    #[error("written with another [filter] configuration")]
    OtherConfig,
    /// The tracker state in it does not fit its own configuration.
    #[error("its tracker state does not fit: {0}")]
    State(#[from] StateError),
    /// Its multi-target tracks do not fit this tracker.
    #[error("its multi-target tracks do not fit: {0}")]
    Multi(#[from] crate::multi::MultiStateError),
}

/// Why one sample was refused: the counter it went to and a message naming the key.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Rejection {
    /// The reason (its [`RejectReason::name`] is the status counter).
    pub reason: RejectReason,
    /// What was wrong, starting with the key expression.
    pub message: String,
}

impl std::fmt::Display for Rejection {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.message)
    }
}

/// What one received sample led to.
#[derive(Debug, Clone, PartialEq)]
pub enum SampleOutcome {
    /// Refused before the filter, with the reason.
    Invalid(Rejection),
    /// Dropped as a duplicate.
    Duplicate,
    /// Dropped as older than the horizon.
    TooLate,
    /// Went through the filter; the track to publish, if one exists.
    Processed(Option<protocol::TrackEstimate>),
    /// Waited longer than `max_queue_wait_s` for the filter, and shed unprocessed (the
    /// service's status counts it in `shed`, no camera's row does).
    Shed,
}

impl Fusion {
    /// A fusion center for a configuration.
    /// Fails on what [`FusionConfig::validate`] refuses in the filter or the signing keys
    /// (the keys are parsed by the same [`crate::config::SigningConfig::keys`]).
    pub fn new(cfg: &FusionConfig, node: &str, max_future_s: f64) -> Result<Self, InvalidConfig> {
        let tracker = Estimator::new(cfg.filter.clone())?;
        let keys = cfg.signing.keys()?;
        Ok(Self {
            intake: Arc::new(Intake {
                site: cfg.site.clone(),
                cameras: cfg.cameras.clone(),
                keys,
                require_signatures: cfg.signing.require_all,
            }),
            replay_window: cfg.signing.replay_window,
            signed_high: BTreeMap::new(),
            clock: cfg.clock.clone(),
            clocks: BTreeMap::new(),
            site: cfg.site.clone(),
            node: node.to_string(),
            max_future_ns: (max_future_s * 1e9) as i64,
            history: History::new(tracker, cfg.reorder_horizon_s, CHECKPOINT_EVERY),
            multi: match cfg.multi.enabled {
                true => Some(
                    History::around(
                        MultiTracker::new(cfg.filter.clone(), cfg.multi.clone())?,
                        cfg.multi.reorder_horizon_s,
                        // A checkpoint at every frame: a late arrival then replays only the frames
                        // after it, each worth up to eight tracks' updates.
                        1,
                    )
                    .without_estimates(),
                ),
                false => None,
            },
            counters: BTreeMap::new(),
            latency: Latency {
                processing_us: VecDeque::new(),
                age_ms: VecDeque::new(),
                lists: ListLatency::default(),
            },
            last_gate: None,
            camera_positions: BTreeMap::new(),
            defer_track: false,
        })
    }

    /// The tracker after everything received so far.
    pub fn tracker(&self) -> &Estimator {
        self.history.tracker()
    }

    /// The stateless checks, shareable with the receive threads ([`Intake::prepare`]).
    pub fn intake(&self) -> Arc<Intake> {
        self.intake.clone()
    }

    /// Handles one received sample (key expression, payload, arrival time).
    pub fn handle(
        &mut self,
        key: &str,
        payload: &[u8],
        arrival_ns: i64,
    ) -> (SampleOutcome, Option<protocol::Observation>) {
        let prepared = self.intake.prepare(key, payload);
        self.handle_prepared(prepared, arrival_ns)
    }

    /// [`Fusion::handle`] for a sample whose stateless checks already ran
    /// ([`Intake::prepare`], on a receive thread): counting, time checks, the replay guard, the
    /// clock monitor and the filter, in arrival order.
    pub fn handle_prepared(
        &mut self,
        prepared: Prepared,
        arrival_ns: i64,
    ) -> (SampleOutcome, Option<protocol::Observation>) {
        match self.admit(prepared, arrival_ns) {
            Ok(obs) => (self.apply(&obs), Some(obs)),
            Err(refused) => (SampleOutcome::Invalid(refused), None),
        }
    }

    /// The first half of [`Fusion::handle_prepared`]: counting, time checks, the replay guard
    /// and the clock monitor. An admitted observation is for the trackers ([`Fusion::apply`],
    /// and the multi-target tracker where it runs elsewhere: [`Fusion::take_multi`]); a refused
    /// one comes back as its reason, counted.
    pub fn admit(
        &mut self,
        prepared: Prepared,
        arrival_ns: i64,
    ) -> Result<protocol::Observation, Rejection> {
        let Prepared {
            key,
            camera,
            result,
        } = prepared;
        let c = self.counters.entry(camera.clone()).or_default();
        c.received += 1;
        let (obs, signed) = match result {
            Ok(ok) => ok,
            Err((reason, message)) => {
                c.reject(reason);
                return Err(Rejection { reason, message });
            }
        };
        if obs.t_capture.ns() > arrival_ns.saturating_add(self.max_future_ns) {
            c.reject(RejectReason::FutureTime);
            return Err(Rejection {
                reason: RejectReason::FutureTime,
                message: format!(
                    "{key}: capture time {} ns is in the future",
                    obs.t_capture.ns()
                ),
            });
        }
        if signed {
            let (seq, t) = (obs.seq.0, obs.t_capture.ns());
            let high = self.signed_high.entry(camera.clone()).or_insert((seq, t));
            if seq.saturating_add(self.replay_window) <= high.0 && t <= high.1 {
                c.reject(RejectReason::Replayed);
                return Err(Rejection {
                    reason: RejectReason::Replayed,
                    message: format!("{key}: replayed observation (seq {seq}, newest {})", high.0),
                });
            }
            *high = (high.0.max(seq), high.1.max(t));
        }
        let monitor = self.clocks.entry(camera.clone()).or_default();
        match monitor.check(&self.clock, obs.seq.0, obs.t_capture.ns(), arrival_ns) {
            ClockVerdict::Trusted => {}
            ClockVerdict::Quarantined { step_s, new } => {
                if new {
                    tracing::warn!(
                        camera = %camera,
                        step_s,
                        "camera clock stepped; quarantining its observations"
                    );
                }
                c.reject(RejectReason::ClockStep);
                return Err(Rejection {
                    reason: RejectReason::ClockStep,
                    message: format!(
                        "{key}: capture time on a clock that stepped by {step_s:.3} s"
                    ),
                });
            }
            ClockVerdict::Reanchored { step_s } => tracing::warn!(
                camera = %camera,
                step_s,
                "camera stayed on its stepped clock; trusting its new time"
            ),
        }
        c.last_capture_ns = c.last_capture_ns.max(obs.t_capture.ns());
        Ok(obs)
    }

    /// The second half of [`Fusion::handle_prepared`]: an admitted observation ([`Fusion::admit`])
    /// to the single-target history and, where it runs here, the multi-target one. Its
    /// camera's counters are the row `admit` made; an observation that did not come through
    /// `admit` is applied but not counted.
    pub fn apply(&mut self, obs: &protocol::Observation) -> SampleOutcome {
        let ingest = self.history.push(obs.clone());
        if let Some(m) = self.multi.as_mut() {
            let _ = m.push(obs.clone());
        }
        let mut c = self.counters.get_mut(obs.camera.as_str());
        match &ingest {
            Ingest::Duplicate => {
                if let Some(c) = c {
                    c.duplicate += 1;
                }
                SampleOutcome::Duplicate
            }
            Ingest::TooLate => {
                if let Some(c) = c {
                    c.too_late += 1;
                }
                SampleOutcome::TooLate
            }
            Ingest::Applied(r) | Ingest::Replayed { result: r, .. } => {
                if let Ok(rep) = r {
                    self.last_gate = gate_record(obs, &rep.outcome);
                    if let (
                        StepOutcome::Fused {
                            decision: GateDecision::Soft,
                            ..
                        },
                        Some(c),
                    ) = (rep.outcome, c.as_mut())
                    {
                        c.soft += 1;
                    }
                }
                if self.defer_track {
                    SampleOutcome::Processed(None)
                } else {
                    SampleOutcome::Processed(self.track())
                }
            }
        }
    }

    /// The state a restarted fusion center continues from.
    pub fn snapshot(&self) -> Snapshot {
        Snapshot {
            site: self.site.clone(),
            written_ns: now_ns(),
            tracker: self.history.tracker().to_state(),
            signed_high: self.signed_high.clone(),
            multi: self.multi.as_ref().map(|m| m.tracker().to_state()),
        }
    }

    /// Continues from `snap`: its tracker replaces the current one (observations older than its
    /// time count as too late) and its replay guard is kept. Refused, with the reason, when it
    /// was written for another site or another filter configuration.
    pub fn restore(&mut self, snap: Snapshot) -> Result<(), RestoreError> {
        if snap.site != self.site {
            return Err(RestoreError::OtherSite(snap.site));
        }
        if snap.tracker.config() != self.history.tracker().config() {
            return Err(RestoreError::OtherConfig);
        }
        let tracker = Estimator::from_state(snap.tracker)?;
        // The multi-target tracks (checked before anything is replaced); a snapshot without
        // them, or a tracker that is off, starts the multi-target tracks anew.
        let multi = match (self.multi.as_ref(), snap.multi) {
            (Some(m), Some(state)) => Some(m.tracker().restored(state)?),
            _ => None,
        };
        self.history.restart_from(tracker);
        if let (Some(h), Some(m)) = (self.multi.as_mut(), multi) {
            h.restart_with(m);
        }
        self.signed_high = snap.signed_high;
        Ok(())
    }

    /// The current track (state, covariance, τ-ahead prediction), if one exists.
    pub fn track(&self) -> Option<protocol::TrackEstimate> {
        self.history.tracker().estimate()
    }

    /// The multi-target tracker's confirmed tracks, when it runs (`[multi] enabled`) and has
    /// processed a frame.
    pub fn tracks(&self) -> Option<protocol::TrackList> {
        list_of(self.multi.as_ref()?.tracker())
    }

    /// The multi-target tracker, when it runs.
    pub fn multi_tracker(&self) -> Option<&MultiTracker> {
        self.multi.as_ref().map(|m| m.tracker())
    }

    /// Records the latency of a published track list: `arrival_ns` is the arrival of the
    /// oldest observation the list is the first to include.
    pub fn record_list_latency(&mut self, arrival_ns: i64) {
        self.latency.lists.record(arrival_ns);
    }

    /// The multi-target tracker's roll-back history, to run on a thread of its own (the
    /// service's list thread, fed what [`Fusion::admit`] admits): [`Fusion::tracks`] and the
    /// status's `multi` are `None` here from now on.
    pub fn take_multi(&mut self) -> Option<History<MultiTracker>> {
        self.multi.take()
    }

    /// The multi-target tracker's part of the status, when it runs here.
    fn multi_status(&self) -> Option<protocol::status::MultiStatus> {
        Some(self.latency.lists.status(self.multi.as_ref()?))
    }

    /// Records the latency of a published track: `arrival_ns` is the arrival of the oldest
    /// observation the track is the first to include, `capture_ns` the capture time of the
    /// sample that released it (when it was an observation).
    pub fn record_latency(&mut self, arrival_ns: i64, capture_ns: Option<i64>) {
        let t = now_ns();
        push_bounded(
            &mut self.latency.processing_us,
            (t - arrival_ns) as f64 * 1e-3,
        );
        if let Some(c) = capture_ns {
            push_bounded(&mut self.latency.age_ms, (t - c) as f64 * 1e-6);
        }
    }

    /// The current status.
    pub fn status(&self) -> FusionStatus {
        let tracker = self.history.tracker();
        let buckets = self.history.buckets_by_camera();
        let hc = self.history.counters();
        let cameras = self
            .counters
            .iter()
            .map(|(id, c)| {
                let b = buckets
                    .get(&CameraId::new(id.clone()))
                    .copied()
                    .unwrap_or([0; 3]);
                let index = tracker.camera_index(&CameraId::new(id.clone()));
                let att = index
                    .map(|i| tracker.attitude_error(i).map(f64::to_degrees))
                    .map_or([0.0; 3], |v| [v.x, v.y, v.z]);
                let other_class = index
                    .and_then(|i| tracker.camera_counters(i))
                    .map_or(0, |c| c.other_class);
                CameraStatus {
                    camera: id.clone(),
                    received: c.received,
                    fused: b[0],
                    soft: c.soft,
                    gated: b[1],
                    too_late: c.too_late,
                    duplicate: c.duplicate,
                    invalid: c.invalid_pre + b[2],
                    rejected: {
                        let mut r = c.rejected.clone();
                        if b[2] > 0 {
                            r.insert("filter_refused".to_string(), b[2]);
                        }
                        r
                    },
                    last_capture_ns: c.last_capture_ns,
                    attitude_error_deg: att,
                    other_class,
                }
            })
            .collect();
        FusionStatus {
            node: self.node.clone(),
            t_ns: now_ns(),
            has_track: tracker.has_track(),
            cameras,
            rollbacks: hc.rollbacks,
            replayed: hc.replayed,
            latency_p50_us: quantile(&self.latency.processing_us, 0.5),
            latency_p99_us: quantile(&self.latency.processing_us, 0.99),
            age_p50_ms: quantile(&self.latency.age_ms, 0.5),
            age_p99_ms: quantile(&self.latency.age_ms, 0.99),
            // The service loop fills these in: it owns the snapshot writer, the live view and
            // the receive queue.
            snapshot_failures: 0,
            live_dropped: 0,
            shed: 0,
            multi: self.multi_status(),
        }
    }
}

/// The gate decision of a processed observation, as the recording's `/tiltfuse/gate` shows it:
/// each gated detection (fused, fused softly, or rejected by the hard gate) with its `d²`;
/// `None` for frames without a gated detection (no detection, initialisation, numeric failure).
fn gate_record(
    obs: &protocol::Observation,
    outcome: &StepOutcome,
) -> Option<crate::record::GateRecord> {
    let (decision, d2) = match *outcome {
        StepOutcome::Fused {
            d2,
            decision: GateDecision::Accept,
            ..
        } => ("accepted", d2),
        StepOutcome::Fused {
            d2,
            decision: GateDecision::Soft,
            ..
        } => ("soft", d2),
        StepOutcome::Fused {
            d2,
            decision: GateDecision::Reject,
            ..
        }
        | StepOutcome::Rejected { d2 } => ("rejected", d2),
        StepOutcome::NoDetection
        | StepOutcome::Initialising
        | StepOutcome::Initialised
        | StepOutcome::NumericFailure => return None,
    };
    Some(crate::record::GateRecord {
        camera: obs.camera.as_str().to_string(),
        seq: obs.seq.0,
        t_capture_ns: obs.t_capture.ns(),
        outcome: decision.to_string(),
        d2: Some(d2).filter(|d| d.is_finite()),
    })
}
