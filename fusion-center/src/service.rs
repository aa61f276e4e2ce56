//! The live fusion center: subscribes to every camera of a site over Zenoh, records each sample
//! before anything can lose it, validates, fuses through the roll-back history, publishes the
//! track after every update and a status once a second.

use crate::config::FusionConfig;
use crate::filter::{StepOutcome, Tracker};
use crate::history::{History, Ingest};
use crate::recorder_thread::Item;
use crate::GateDecision;
use anyhow::Context as _;
use protocol::files::{CsvWriter, EstimateRow, ObservationRecord};
use protocol::keys::{camera_of_obs_key, obs_subscription, status_key, track_key};
use protocol::status::{CameraStatus, FusionStatus};
use protocol::transport::ZenohArgs;
use protocol::wire::{decode_observation, encode};
use protocol::CameraId;
use std::collections::BTreeMap;
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};
use zenoh::qos::{CongestionControl, Priority};
use zenoh::Wait;

/// Checkpoint spacing of the roll-back history (observations).
const CHECKPOINT_EVERY: usize = 8;
/// Most latency samples kept for the quantiles.
const LATENCY_SAMPLES: usize = 20_000;

/// How to run the service.
#[derive(Debug, Clone)]
pub struct ServiceOptions {
    /// The resolved `fusion.toml`.
    pub config: FusionConfig,
    /// Zenoh session settings.
    pub zenoh: ZenohArgs,
    /// Node name (status key).
    pub node: String,
    /// Track key; defaults to `tiltfuse/<site>/track`.
    pub track_key: Option<String>,
    /// MCAP recording.
    pub record: Option<PathBuf>,
    /// Estimates CSV of every published track.
    pub estimates_out: Option<PathBuf>,
    /// Estimates CSV of the corrected track: the estimate after each observation once no late
    /// arrival can change it (capture order; equals a replay of the received observations).
    pub corrected_out: Option<PathBuf>,
    /// Observations CSV of every valid received observation, in arrival order.
    pub observations_out: Option<PathBuf>,
    /// JSON summary written at exit.
    pub summary_out: Option<PathBuf>,
    /// Observations captured more than this far in the future of the local clock are invalid (s).
    pub max_future_s: f64,
    /// Stop after this long (s).
    pub duration_s: Option<f64>,
    /// Stop once nothing arrived for this long, after the first sample (s).
    pub exit_when_idle_s: Option<f64>,
}

/// Most consecutive updates whose track is not published while samples queue up.
const OUTPUT_COALESCE_MAX: usize = 64;
/// Longest time without a published track while samples queue up.
const OUTPUT_COALESCE_AGE: Duration = Duration::from_millis(10);

fn now_ns() -> i64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos().min(i64::MAX as u128) as i64)
}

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

struct Latency {
    processing_us: Vec<f64>,
    age_ms: Vec<f64>,
}

fn quantile(v: &[f64], q: f64) -> f64 {
    if v.is_empty() {
        return 0.0;
    }
    let mut s = v.to_vec();
    s.sort_by(f64::total_cmp);
    s[((q * s.len() as f64).ceil() as usize).clamp(1, s.len()) - 1]
}

fn push_bounded(v: &mut Vec<f64>, x: f64) {
    if v.len() >= LATENCY_SAMPLES {
        v.remove(0);
    }
    v.push(x);
}

/// The service's state outside Zenoh, so that it can be driven by tests directly.
pub struct Fusion {
    site: String,
    node: String,
    max_future_ns: i64,
    cameras: Vec<String>,
    keys: BTreeMap<String, protocol::signing::CameraKey>,
    require_signatures: bool,
    replay_window: u64,
    /// Newest sequence number and capture time of each signing camera.
    signed_high: BTreeMap<String, (u64, i64)>,
    history: History,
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

/// What one received sample led to.
#[derive(Debug, Clone, PartialEq)]
pub enum SampleOutcome {
    /// Refused before the filter (the reason is in the message).
    Invalid(String),
    /// Dropped as a duplicate.
    Duplicate,
    /// Dropped as older than the horizon.
    TooLate,
    /// Went through the filter; the track to publish, if one exists.
    Processed(Option<protocol::TrackEstimate>),
}

impl Fusion {
    /// A fusion center for a configuration.
    pub fn new(cfg: &FusionConfig, node: &str, max_future_s: f64) -> Result<Self, String> {
        let tracker = Tracker::new(cfg.filter.clone())?;
        let mut keys = BTreeMap::new();
        for (camera, hex) in &cfg.signing.public_keys {
            let key = protocol::signing::CameraKey::from_hex(
                hex,
                &format!("signing.public_keys.{camera}"),
            )
            .map_err(|e| e.to_string())?;
            keys.insert(camera.clone(), key);
        }
        Ok(Self {
            keys,
            require_signatures: cfg.signing.require_all,
            replay_window: cfg.signing.replay_window,
            signed_high: BTreeMap::new(),
            site: cfg.site.clone(),
            node: node.to_string(),
            max_future_ns: (max_future_s * 1e9) as i64,
            cameras: cfg.cameras.clone(),
            history: History::new(tracker, cfg.reorder_horizon_s, CHECKPOINT_EVERY),
            counters: BTreeMap::new(),
            latency: Latency {
                processing_us: Vec::new(),
                age_ms: Vec::new(),
            },
            last_gate: None,
            camera_positions: BTreeMap::new(),
            defer_track: false,
        })
    }

    /// The tracker after everything received so far.
    pub fn tracker(&self) -> &Tracker {
        self.history.tracker()
    }

    /// Handles one received sample (key expression, payload, arrival time).
    pub fn handle(
        &mut self,
        key: &str,
        payload: &[u8],
        arrival_ns: i64,
    ) -> (SampleOutcome, Option<protocol::Observation>) {
        let named = camera_of_obs_key(&self.site, key);
        let known =
            named.is_some_and(|id| self.cameras.is_empty() || self.cameras.iter().any(|c| c == id));
        // Unlisted cameras share one counter row: a flood of invented ids must not grow the
        // status without bound.
        let camera = match named {
            Some(id) if known => id.to_string(),
            _ => "?".to_string(),
        };
        let c = self.counters.entry(camera.clone()).or_default();
        c.received += 1;
        if !known {
            c.reject(RejectReason::UnknownCamera);
            return (
                SampleOutcome::Invalid(format!("{key}: not the key of a configured camera")),
                None,
            );
        }
        let camera_key = self.keys.get(&camera);
        let body = match camera_key.map(|k| k.verify(payload)) {
            Some(Ok(body)) => body,
            Some(Err(e)) => {
                c.reject(match e {
                    protocol::signing::SignatureError::Unsigned => RejectReason::Unsigned,
                    protocol::signing::SignatureError::Forged => RejectReason::Forged,
                });
                return (SampleOutcome::Invalid(format!("{key}: {e}")), None);
            }
            None if self.require_signatures => {
                c.reject(RejectReason::Unsigned);
                return (
                    SampleOutcome::Invalid(format!("{key}: unsigned, and every camera must sign")),
                    None,
                );
            }
            None => payload,
        };
        let signed = camera_key.is_some();
        let obs = match decode_observation(body) {
            Ok(o) => o,
            Err(e) => {
                c.reject(RejectReason::of(&e));
                return (SampleOutcome::Invalid(format!("{key}: {e}")), None);
            }
        };
        if obs.camera.as_str() != camera {
            c.reject(RejectReason::CameraMismatch);
            return (
                SampleOutcome::Invalid(format!("{key}: observation names camera `{}`", obs.camera)),
                None,
            );
        }
        if obs.t_capture.ns() > arrival_ns.saturating_add(self.max_future_ns) {
            c.reject(RejectReason::FutureTime);
            return (
                SampleOutcome::Invalid(format!(
                    "{key}: capture time {} ns is in the future",
                    obs.t_capture.ns()
                )),
                None,
            );
        }
        if signed {
            let (seq, t) = (obs.seq.0, obs.t_capture.ns());
            let high = self.signed_high.entry(camera.clone()).or_insert((seq, t));
            if seq.saturating_add(self.replay_window) <= high.0 && t <= high.1 {
                c.reject(RejectReason::Replayed);
                return (
                    SampleOutcome::Invalid(format!(
                        "{key}: replayed observation (seq {seq}, newest {})",
                        high.0
                    )),
                    None,
                );
            }
            *high = (high.0.max(seq), high.1.max(t));
        }
        c.last_capture_ns = c.last_capture_ns.max(obs.t_capture.ns());
        let ingest = self.history.push(obs.clone());
        let outcome = match &ingest {
            Ingest::Duplicate => {
                c.duplicate += 1;
                SampleOutcome::Duplicate
            }
            Ingest::TooLate => {
                c.too_late += 1;
                SampleOutcome::TooLate
            }
            Ingest::Applied(r) | Ingest::Replayed { result: r, .. } => {
                if let Ok(rep) = r {
                    if let StepOutcome::Fused {
                        decision: GateDecision::Soft,
                        ..
                    } = rep.outcome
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
        };
        (outcome, Some(obs))
    }

    /// The current track (state, covariance, τ-ahead prediction), if one exists.
    pub fn track(&self) -> Option<protocol::TrackEstimate> {
        self.history.tracker().estimate()
    }

    /// Records the latency of a published track.
    pub fn record_latency(&mut self, arrival_ns: i64, capture_ns: i64) {
        let t = now_ns();
        push_bounded(
            &mut self.latency.processing_us,
            (t - arrival_ns) as f64 * 1e-3,
        );
        push_bounded(&mut self.latency.age_ms, (t - capture_ns) as f64 * 1e-6);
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
                let att = tracker
                    .camera_index(&CameraId::new(id.clone()))
                    .map(|i| tracker.attitude_error(i).map(f64::to_degrees))
                    .map_or([0.0; 3], |v| [v.x, v.y, v.z]);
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
        }
    }
}

/// Runs the service until `stop` is set (SIGINT/SIGTERM) or the duration has passed.
pub fn run(opts: ServiceOptions, stop: Arc<AtomicBool>) -> anyhow::Result<FusionStatus> {
    use anyhow::Context;
    let site = opts.config.site.clone();
    let mut fusion =
        Fusion::new(&opts.config, &opts.node, opts.max_future_s).map_err(anyhow::Error::msg)?;
    let session = opts.zenoh.open()?;
    let subscriber = session
        .declare_subscriber(obs_subscription(&site))
        .with(zenoh::handlers::FifoChannel::new(65_536))
        .wait()
        .map_err(|e| anyhow::anyhow!("subscribing to {}: {e}", obs_subscription(&site)))?;
    let track_pub = session
        .declare_publisher(opts.track_key.clone().unwrap_or_else(|| track_key(&site)))
        .congestion_control(CongestionControl::Drop)
        .priority(Priority::InteractiveHigh)
        .express(true)
        .wait()
        .map_err(|e| anyhow::anyhow!("declaring the track publisher: {e}"))?;
    let status_pub = session
        .declare_publisher(status_key(&site, &opts.node))
        .congestion_control(CongestionControl::Drop)
        .priority(Priority::DataLow)
        .wait()
        .map_err(|e| anyhow::anyhow!("declaring the status publisher: {e}"))?;
    let recorder = match &opts.record {
        Some(p) => Some(
            crate::recorder_thread::RecorderThread::start(p)
                .with_context(|| format!("recording to {}", p.display()))?,
        ),
        None => None,
    };
    if let Some(r) = recorder.as_ref() {
        r.send(Item::Config(
            now_ns().max(0) as u64,
            recorded_config(&opts.node, opts.max_future_s, &opts.config)?,
        ))?;
    }
    let mut estimates = opts
        .estimates_out
        .as_deref()
        .map(CsvWriter::estimates)
        .transpose()?;
    let mut corrected = opts
        .corrected_out
        .as_deref()
        .map(CsvWriter::estimates)
        .transpose()?;
    let mut observations = opts
        .observations_out
        .as_deref()
        .map(CsvWriter::observations)
        .transpose()?;
    tracing::info!(site = %site, node = %opts.node, "fusion center running");
    let started = Instant::now();
    let mut last_status = Instant::now();
    let mut rejected_logged = 0u64;
    let mut last_sample: Option<Instant> = None;
    let mut last_scene = Instant::now();
    let (mut deferred, mut last_publish) = (0usize, Instant::now());
    while !stop.load(Ordering::Relaxed) {
        if opts
            .duration_s
            .is_some_and(|d| started.elapsed().as_secs_f64() >= d)
        {
            break;
        }
        if let (Some(idle), Some(last)) = (opts.exit_when_idle_s, last_sample) {
            if last.elapsed().as_secs_f64() >= idle {
                break;
            }
        }
        let sample = subscriber
            .recv_timeout(Duration::from_millis(50))
            .map_err(|e| anyhow::anyhow!("subscriber closed: {e}"))?;
        if let Some(sample) = sample {
            last_sample = Some(Instant::now());
            let arrival = now_ns();
            let key = sample.key_expr().as_str().to_string();
            let payload = sample.payload().to_bytes();
            if let Some(r) = recorder.as_ref() {
                r.send(Item::Observation(
                    arrival.max(0) as u64,
                    key.clone(),
                    payload.to_vec(),
                ))?;
            }
            // Samples queued behind this one: their updates supersede its track, so publish
            // only the newest (at least every OUTPUT_COALESCE_MAX updates or 10 ms).
            fusion.defer_track = !subscriber.is_empty()
                && deferred < OUTPUT_COALESCE_MAX
                && last_publish.elapsed() < OUTPUT_COALESCE_AGE;
            let (outcome, obs) = fusion.handle(&key, &payload, arrival);
            if fusion.defer_track && outcome == SampleOutcome::Processed(None) {
                deferred += 1;
                if let (Some(r), Some(g)) = (recorder.as_ref(), fusion.last_gate.take()) {
                    r.send(Item::Gate(arrival.max(0) as u64, g))?;
                }
            }
            let duplicate = outcome == SampleOutcome::Duplicate;
            let mut to_publish = None;
            match outcome {
                SampleOutcome::Invalid(msg) => {
                    rejected_logged += 1;
                    if rejected_logged <= 10 || rejected_logged.is_power_of_two() {
                        tracing::warn!(count = rejected_logged, "rejected sample: {msg}");
                    }
                }
                SampleOutcome::Processed(Some(track)) => to_publish = Some(track),
                _ => {}
            }
            let flush = deferred > 0
                && (subscriber.is_empty()
                    || deferred >= OUTPUT_COALESCE_MAX
                    || last_publish.elapsed() >= OUTPUT_COALESCE_AGE);
            if to_publish.is_none() && flush {
                // The queue drained (or a coalescing bound was reached) after deferred updates.
                to_publish = fusion.track();
            }
            if let Some(track) = to_publish {
                deferred = 0;
                last_publish = Instant::now();
                track_pub
                    .put(encode(&track))
                    .wait()
                    .map_err(|e| anyhow::anyhow!("publishing the track: {e}"))?;
                if let Some(o) = obs.as_ref() {
                    fusion.record_latency(arrival, o.t_capture.ns());
                }
                if let (Some(r), Some(o)) = (recorder.as_ref(), obs.as_ref()) {
                    if let Some(g) = fusion.last_gate.take() {
                        r.send(Item::Gate(arrival.max(0) as u64, g))?;
                    }
                    if last_scene.elapsed() >= Duration::from_millis(100) {
                        last_scene = Instant::now();
                        let cams: Vec<(String, [f64; 3])> = fusion
                            .camera_positions
                            .iter()
                            .map(|(k, v)| (k.clone(), *v))
                            .collect();
                        r.send(Item::Scene(
                            o.t_capture.ns().max(0) as u64,
                            [track.state[0], track.state[1], track.state[2]],
                            track.pred_position,
                            cams,
                        ))?;
                    }
                }
                if let Some(w) = estimates.as_mut() {
                    w.write_estimate(&EstimateRow::from(&track))?;
                }
                if let Some(r) = recorder.as_ref() {
                    r.send(Item::Track(arrival.max(0) as u64, track))?;
                }
            }
            // Duplicates are left out: the CSV format cannot tell a repeated frame from the
            // rows of one frame (they are counted in the status).
            if let (Some(w), Some(o), false) = (observations.as_mut(), obs.as_ref(), duplicate) {
                w.write_observation(&ObservationRecord {
                    t_arrival_ns: arrival,
                    observation: o.clone(),
                })?;
            }
            if let Some(w) = corrected.as_mut() {
                for t in fusion.history.take_finalized() {
                    w.write_estimate(&EstimateRow::from(&t))?;
                }
            }
        }
        if last_status.elapsed() >= Duration::from_secs(1) {
            last_status = Instant::now();
            if let Some(r) = recorder.as_ref() {
                // Input may pause: close the chunk so a killed process loses at most a second.
                r.send(Item::Flush)?;
            }
            let status = fusion.status();
            status_pub
                .put(encode(&status))
                .wait()
                .map_err(|e| anyhow::anyhow!("publishing the status: {e}"))?;
            if let Some(r) = recorder.as_ref() {
                r.send(Item::Status(
                    now_ns().max(0) as u64,
                    serde_json::to_value(&status)?,
                ))?;
            }
        }
    }
    let status = fusion.status();
    if let Some(mut w) = corrected {
        for t in fusion.history.take_all_estimates() {
            w.write_estimate(&EstimateRow::from(&t))?;
        }
        w.finish()?;
    }
    if let Some(r) = recorder {
        r.finish()?;
    }
    if let Some(w) = estimates {
        w.finish()?;
    }
    if let Some(w) = observations {
        w.finish()?;
    }
    if let Some(p) = &opts.summary_out {
        std::fs::write(p, serde_json::to_string_pretty(&status)?)
            .with_context(|| format!("writing {}", p.display()))?;
    }
    tracing::info!("fusion center stopped");
    Ok(status)
}

/// The configuration a recording carries on `/tiltfuse/config`: everything a replay needs to
/// re-run the same logic (see [`config_from_recording`]).
pub fn recorded_config(
    node: &str,
    max_future_s: f64,
    config: &FusionConfig,
) -> anyhow::Result<serde_json::Value> {
    Ok(serde_json::json!({
        "node": node,
        "max_future_s": max_future_s,
        "fusion": serde_json::to_value(config).context("encoding the configuration")?,
    }))
}

/// The fusion configuration and future-time limit recorded by [`recorded_config`].
pub fn config_from_recording(value: &serde_json::Value) -> anyhow::Result<(FusionConfig, f64)> {
    let fusion = value
        .get("fusion")
        .context("the recorded configuration has no `fusion` member")?;
    let config: FusionConfig = serde_json::from_value(fusion.clone())
        .context("the recorded configuration does not parse as this version's fusion.toml")?;
    let max_future_s = value
        .get("max_future_s")
        .and_then(serde_json::Value::as_f64)
        .context("the recorded configuration has no `max_future_s`")?;
    Ok((config, max_future_s))
}
