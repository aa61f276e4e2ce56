//! The live fusion center: subscribes to every camera of a site over Zenoh, records each sample
//! before anything can lose it, validates, fuses through the roll-back history, publishes the
//! track after every update and a status once a second.

use crate::config::FusionConfig;
use crate::live::LiveView;
use crate::record::{
    TOPIC_GATE, TOPIC_OBS, TOPIC_OBS_REJECTED, TOPIC_SCENE, TOPIC_STATUS, TOPIC_TRACK,
};
use crate::recorder_thread::{verdict, Item};
use crate::snapshot::SnapshotWriter;
use protocol::files::{CsvWriter, EstimateRow, ObservationRecord};
use protocol::keys::{obs_subscription, status_key, track_key, tracks_key};
use protocol::status::FusionStatus;
use protocol::transport::ZenohArgs;
use std::path::PathBuf;
use std::sync::atomic::{AtomicU64, AtomicUsize, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};
use zenoh::qos::{CongestionControl, Priority};

/// How to run the service.
#[derive(Debug, Clone)]
pub struct ServiceOptions {
    /// The resolved `fusion.toml`.
    pub config: FusionConfig,
    /// Zenoh session settings.
    pub zenoh: ZenohArgs,
    /// Node name (status key).
    pub node: String,
    /// Track key; defaults to `tiltfuse/<site>/track`. When given, the multi-target list goes
    /// on `<track key>/tracks` instead of `tiltfuse/<site>/tracks`.
    pub track_key: Option<String>,
    /// MCAP recording.
    pub record: Option<PathBuf>,
    /// Rotate the recording at this boundary: `record` then names a numbered series of files
    /// (see [`crate::record::rotate`]).
    pub record_rotate: Option<crate::record::RotateAt>,
    /// Estimates CSV of every published track.
    pub estimates_out: Option<PathBuf>,
    /// Estimates CSV of the corrected track: the estimate after each observation once no late
    /// arrival can change it (capture order; equals a replay of the received observations).
    pub corrected_out: Option<PathBuf>,
    /// Observations CSV of every valid received observation, in arrival order.
    pub observations_out: Option<PathBuf>,
    /// Estimates CSV with a `track_id` column of every published multi-target track list
    /// (`[multi] enabled`): one row per confirmed track and list.
    pub tracks_out: Option<PathBuf>,
    /// JSON summary written at exit.
    pub summary_out: Option<PathBuf>,
    /// Observations captured more than this far in the future of the local clock are invalid (s).
    pub max_future_s: f64,
    /// Stop after this long (s).
    pub duration_s: Option<f64>,
    /// Stop once nothing arrived for this long, after the first sample (s); only the time
    /// spent waiting counts, not time the process was stopped.
    pub exit_when_idle_s: Option<f64>,
    /// Also publish the track and the status as JSON on `<track key>/json` and
    /// `<status key>/json` (encoding `application/json`).
    pub json: bool,
    /// Serve the live view in Foxglove (the recording's JSON channels over the Foxglove
    /// WebSocket protocol) on this address; see [`crate::live`].
    pub foxglove: Option<std::net::SocketAddr>,
}

/// Samples queued between Zenoh's receive threads and the receive task, and again between the
/// receive task and the filter thread.
const RECEIVE_QUEUE: usize = 65_536;

/// One received sample: arrival time (the fusion center's clock, on Zenoh's receive thread),
/// key, payload (recorded as is) and its stateless checks.
struct Received {
    arrival: i64,
    /// The same arrival on the monotonic clock (how long the sample waited).
    arrived: Instant,
    key: String,
    payload: Vec<u8>,
    prepared: Prepared,
}

/// Most consecutive updates whose track is not published while samples queue up.
const OUTPUT_COALESCE_MAX: usize = 64;
/// Longest time without a published track while samples queue up.
const OUTPUT_COALESCE_AGE: Duration = Duration::from_millis(10);

fn now_ns() -> i64 {
    protocol::CaptureTime::now().ns()
}

mod fusion;
mod idle;
mod io;
mod lists;
mod output;
mod restore;
pub use fusion::{Fusion, Intake, Prepared, RejectReason, Rejection, RestoreError, SampleOutcome};
use idle::IdleTime;
use io::{Control, Input, Notify};
use output::{emit, publish, EncodeFailures};
pub use restore::{config_from_recording, recorded_config, snapshot_from_recording};
use restore::{restore_snapshot, snapshot_failures};

/// Cameras beyond which the service suggests the single adaptive filter over the IMM bank.
const IMM_CAMERAS_HINT: usize = 16;

/// Runs the service until SIGINT, SIGTERM or SIGHUP, the configured duration or idleness.
/// Zenoh, the timers and the signals run on a tokio runtime ([`io`]); the filter runs on the
/// calling thread.
pub fn run(opts: ServiceOptions) -> anyhow::Result<FusionStatus> {
    use anyhow::Context;
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(io::IO_THREADS)
        .thread_name("fusion-io")
        .enable_all()
        .build()
        .context("starting the tokio runtime")?;
    let (control_tx, control) = flume::unbounded::<Control>();
    let (input_tx, input) = flume::bounded::<Input>(RECEIVE_QUEUE);
    let notify = Notify {
        control: control_tx,
        input: input_tx.clone(),
    };
    // First, so that a signal that comes while the service starts stops it once it runs.
    let signals = {
        let _inside = runtime.enter();
        protocol::pacing::StopSignals::install().context("installing the signal handlers")?
    };
    runtime.spawn(io::stop_on_signal(signals, notify.clone()));
    let site = opts.config.site.clone();
    let mut fusion = Fusion::new(&opts.config, &opts.node, opts.max_future_s)?;
    let snapshot_path = &opts.config.snapshot.path;
    let restored = restore_snapshot(&mut fusion, snapshot_path);
    let mut snapshots = (!snapshot_path.as_os_str().is_empty())
        .then(|| SnapshotWriter::start(snapshot_path.clone()))
        .transpose()?;
    // The recorded configuration, for the recording and the live view.
    let config = if opts.record.is_some() || opts.foxglove.is_some() {
        let mut config = recorded_config(&opts.node, opts.max_future_s, &opts.config)?;
        if let Some(snap) = &restored {
            config["restored_snapshot"] = serde_json::Value::String(snap.to_hex()?);
        }
        Some(config)
    } else {
        None
    };
    // Before Zenoh, so that an address in use fails the start at once.
    let live = match (opts.foxglove, config.as_ref()) {
        (Some(addr), Some(config)) => Some(LiveView::start(
            addr,
            &format!("tiltfuse fusion center {}", opts.node),
            config,
            now_ns().max(0) as u64,
            Some(runtime.handle()),
        )?),
        _ => None,
    };
    let session = runtime.block_on(opts.zenoh.open_async())?;
    let track_topic = opts.track_key.clone().unwrap_or_else(|| track_key(&site));
    let status_topic = status_key(&site, &opts.node);
    // Zenoh's receive threads stamp the arrival and queue the sample (a full queue sheds its
    // oldest, counted: they never wait); the intake thread checks it.
    let (raw_tx, raw) = flume::bounded(RECEIVE_QUEUE);
    let in_flight = Arc::new(AtomicUsize::new(0));
    let shed = Arc::new(AtomicU64::new(0));
    // Beside a track key of its own (a second fusion center on the same site), the list goes
    // under it too, so that the two do not publish on one key.
    let tracks_topic = opts
        .track_key
        .as_ref()
        .map_or_else(|| tracks_key(&site), |k| format!("{k}/tracks"));
    let multi_enabled = opts.config.multi.enabled;
    let max_queue_wait_s = opts.config.max_queue_wait_s;
    let (subscriber, track_pub, status_pub, json_pubs, tracks_pub) = runtime.block_on(async {
        let subscriber = session
            .declare_subscriber(obs_subscription(&site))
            .callback(io::stamp(
                (raw_tx, raw.clone()),
                in_flight.clone(),
                shed.clone(),
            ))
            .await
            .map_err(|e| anyhow::anyhow!("subscribing to {}: {e}", obs_subscription(&site)))?;
        let track = session
            .declare_publisher(track_topic.clone())
            .encoding(protocol::wire::Payload::Track.encoding())
            .congestion_control(CongestionControl::Drop)
            .priority(Priority::InteractiveHigh)
            .express(true)
            .await
            .map_err(|e| anyhow::anyhow!("declaring the track publisher: {e}"))?;
        let status = session
            .declare_publisher(status_topic.clone())
            .encoding(protocol::wire::Payload::FusionStatus.encoding())
            .congestion_control(CongestionControl::Drop)
            .priority(Priority::DataLow)
            .await
            .map_err(|e| anyhow::anyhow!("declaring the status publisher: {e}"))?;
        // The same values as JSON for clients that are not Rust (`--json`).
        let json = if opts.json {
            let mut declared = Vec::new();
            for (key, priority) in [
                (format!("{track_topic}/json"), Priority::InteractiveHigh),
                (format!("{status_topic}/json"), Priority::DataLow),
            ] {
                declared.push(
                    session
                        .declare_publisher(key.clone())
                        .encoding(zenoh::bytes::Encoding::APPLICATION_JSON)
                        .congestion_control(CongestionControl::Drop)
                        .priority(priority)
                        .await
                        .map_err(|e| anyhow::anyhow!("declaring the JSON publisher {key}: {e}"))?,
                );
            }
            let status = declared.pop().context("no JSON status publisher")?;
            let track = declared.pop().context("no JSON track publisher")?;
            Some((track, status))
        } else {
            None
        };
        // The multi-target tracker's track lists, when it runs.
        let tracks = match multi_enabled {
            true => {
                let wire = session
                    .declare_publisher(tracks_topic.clone())
                    .encoding(protocol::wire::Payload::TrackList.encoding())
                    .congestion_control(CongestionControl::Drop)
                    .priority(Priority::InteractiveHigh)
                    .express(true)
                    .await
                    .map_err(|e| anyhow::anyhow!("declaring the tracks publisher: {e}"))?;
                let json = match opts.json {
                    true => Some(
                        session
                            .declare_publisher(format!("{tracks_topic}/json"))
                            .encoding(zenoh::bytes::Encoding::APPLICATION_JSON)
                            .congestion_control(CongestionControl::Drop)
                            .priority(Priority::InteractiveHigh)
                            .await
                            .map_err(|e| {
                                anyhow::anyhow!("declaring the JSON tracks publisher: {e}")
                            })?,
                    ),
                    false => None,
                };
                Some((wire, json))
            }
            false => None,
        };
        anyhow::Ok((subscriber, track, status, json, tracks))
    })?;
    let recorder = match &opts.record {
        Some(p) => Some(
            crate::recorder_thread::RecorderThread::start_with(
                p,
                crate::record::ChunkPolicy::default(),
                opts.record_rotate,
            )
            .with_context(|| format!("recording to {}", p.display()))?,
        ),
        None => None,
    };
    if let (Some(r), Some(config)) = (recorder.as_ref(), config) {
        r.send(Item::Config(now_ns().max(0) as u64, config))?;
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
    let mut tracks_csv = opts
        .tracks_out
        .as_deref()
        .map(CsvWriter::estimate_tracks)
        .transpose()?;
    // The tasks: the checks, the timers.
    let intake = fusion.intake();
    let intake_thread = std::thread::Builder::new()
        .name("intake".into())
        .spawn(move || io::intake(raw, intake, input_tx))
        .context("starting the intake thread")?;
    runtime.spawn(io::every(Duration::from_secs(1), notify.clone(), |_| {
        Control::Status
    }));
    if snapshots.is_some() {
        runtime.spawn(io::every(
            Duration::from_secs_f64(opts.config.snapshot.every_s),
            notify.clone(),
            |_| Control::Snapshot,
        ));
    }
    if opts.exit_when_idle_s.is_some() {
        runtime.spawn(io::every(io::IDLE_TICK, notify.clone(), Control::IdleTick));
    }
    if let Some(d) = opts.duration_s {
        runtime.spawn(io::stop_after(
            Duration::from_secs_f64(d.max(0.0)),
            notify.clone(),
        ));
    }
    // Samples received but not yet taken by this thread (stamped, being checked or queued
    // here): their updates supersede the current one's track.
    let queued = || in_flight.load(Ordering::SeqCst) > 0;
    let filter = &opts.config.filter;
    tracing::info!(site = %site, node = %opts.node, model = ?filter.process.model, multi = multi_enabled, "fusion center running");
    if filter.process.model != crate::config::ManeuverModel::Adaptive
        && filter.max_cameras > IMM_CAMERAS_HINT
    {
        tracing::warn!(
            max_cameras = filter.max_cameras,
            "an IMM bank costs 2.5 (imm_shared) to 3.5 (imm) times the single filter per update \
             and more with every camera (imm_shared: the cube of the camera states, the \
             factor of their covariance); for more than {IMM_CAMERAS_HINT} cameras `[filter.process] model = \
             \"adaptive\"` is the cheaper choice"
        );
    }
    let mut rejected_logged = 0u64;
    let mut encode_failures = EncodeFailures::default();
    let mut idle = IdleTime::default();
    let mut last_idle_tick: Option<Instant> = None;
    let mut last_scene = Instant::now();
    let (mut deferred, mut last_publish) = (0usize, Instant::now());
    // Arrival of the oldest processed sample that no published track includes yet.
    let mut track_first = None::<i64>;
    // The multi-target tracker runs on a thread of its own (`lists`), fed each admitted sample.
    let multi_history = fusion.take_multi();
    let tracks_csv = tracks_csv.take();
    let (multi_status, multi_state) = std::thread::scope(|scope| -> anyhow::Result<_> {
        let mut lists = match (multi_history, tracks_pub.as_ref()) {
            (Some(history), Some((wire, json))) => Some(lists::Lists::start(
                scope,
                history,
                lists::ListOutputs {
                    wire,
                    json: json.as_ref(),
                    recorder: recorder.as_ref(),
                    live: live.as_ref(),
                    csv: tracks_csv,
                },
            )?),
            _ => None,
        };
        loop {
            // Control events first: a stop or a status is not held up by a backlog of samples.
            let received = match control.try_recv() {
                Err(_) => match input.recv() {
                    Ok(Input::Sample(r)) => r,
                    Ok(Input::Wake) => continue,
                    Ok(Input::Closed) | Err(_) => anyhow::bail!("subscriber closed"),
                },
                Ok(event) => match event {
                    Control::Stop(why) => {
                        tracing::info!("stopping ({why})");
                        break;
                    }
                    Control::IdleTick(t) => {
                        let elapsed = last_idle_tick
                            .map_or(Duration::ZERO, |t0| t.saturating_duration_since(t0));
                        last_idle_tick = Some(t);
                        idle.waited(elapsed, io::IDLE_TICK);
                        if let (Some(limit), Some(s)) = (opts.exit_when_idle_s, idle.seconds()) {
                            if s >= limit {
                                tracing::info!("stopping (nothing arrived for {s:.2} s)");
                                break;
                            }
                        }
                        continue;
                    }
                    Control::Snapshot => {
                        if let Some(w) = snapshots.as_mut() {
                            let mut snap = fusion.snapshot();
                            snap.multi = lists.as_ref().and_then(lists::Lists::state);
                            w.offer(&snap);
                        }
                        continue;
                    }
                    Control::Status => {
                        if let Some(r) = recorder.as_ref() {
                            // Input may pause: close the chunk so a killed process loses at most a second.
                            r.send(Item::Flush)?;
                        }
                        let mut status = fusion.status();
                        status.multi = lists.as_ref().and_then(lists::Lists::status);
                        status.snapshot_failures = snapshots.as_ref().map_or(0, snapshot_failures);
                        status.live_dropped = live.as_ref().map_or(0, LiveView::dropped);
                        status.shed = shed.load(Ordering::SeqCst);
                        if recorder.is_some()
                            || live.as_ref().is_some_and(|l| l.wants(TOPIC_STATUS))
                        {
                            let value = serde_json::to_value(&status)?;
                            let t = now_ns().max(0) as u64;
                            emit(recorder.as_ref(), live.as_ref(), TOPIC_STATUS, || {
                                Item::Status(t, value)
                            })?;
                        }
                        publish(
                            "status",
                            &status,
                            &status_pub,
                            json_pubs.as_ref().map(|j| &j.1),
                            &mut encode_failures,
                        )?;
                        continue;
                    }
                },
            };
            in_flight.fetch_sub(1, Ordering::SeqCst);
            let Received {
                arrival,
                arrived,
                key,
                payload,
                prepared,
            } = received;
            idle.sample();
            // Behind by more than `max_queue_wait_s`: what waited that long is shed, unprocessed
            // and unrecorded (a replay of the recording fuses what the live filter fused),
            // counted and logged, so that the live track stays that fresh. It still goes
            // through the publication below: a track deferred behind it is published.
            let stale = arrived.elapsed().as_secs_f64() > max_queue_wait_s;
            if stale {
                io::count_shed(&shed, &key, "waited longer than max_queue_wait_s");
            }
            // The raw payload first, before anything can lose it; the verdict after the checks
            // (the payload is decoded once, by the receive task, after its signature is verified).
            let live_verdict = live
                .as_ref()
                .is_some_and(|l| l.wants(TOPIC_OBS) || l.wants(TOPIC_OBS_REJECTED));
            let verdict_of = (recorder.is_some() || live_verdict)
                .then(|| (key.clone(), prepared.camera().to_string()));
            if let (Some(r), false) = (recorder.as_ref(), stale) {
                r.send(Item::Observation(arrival.max(0) as u64, key, payload))?;
            }
            // Samples queued behind this one: their updates supersede its track, so publish
            // only the newest (at least every OUTPUT_COALESCE_MAX updates or 10 ms).
            fusion.defer_track = queued()
                && deferred < OUTPUT_COALESCE_MAX
                && last_publish.elapsed() < OUTPUT_COALESCE_AGE;
            // The multi-target tracker gets an admitted observation first, on its own thread,
            // while this one updates the single track.
            let admitted = (!stale).then(|| fusion.admit(prepared, arrival));
            let (outcome, obs) = match admitted {
                None => (SampleOutcome::Shed, None),
                Some(Ok(obs)) => {
                    if let Some(l) = lists.as_ref() {
                        if l.send(arrival, obs.clone()).is_err() {
                            // The list thread stopped on an error: that error stops the service.
                            if let Some(l) = lists.take() {
                                l.finish()?;
                            }
                            anyhow::bail!("the list thread stopped");
                        }
                    }
                    (fusion.apply(&obs), Some(obs))
                }
                Some(Err(refused)) => (SampleOutcome::Invalid(refused), None),
            };
            if let Some((key, camera)) = verdict_of {
                let t = arrival.max(0) as u64;
                if let Some(item) = verdict(t, &key, &camera, &outcome, obs.as_ref()) {
                    let topic = match item {
                        Item::Rejected(..) => TOPIC_OBS_REJECTED,
                        _ => TOPIC_OBS,
                    };
                    emit(recorder.as_ref(), live.as_ref(), topic, || item)?;
                }
            }
            let gates = recorder.is_some() || live.is_some();
            if fusion.defer_track && outcome == SampleOutcome::Processed(None) {
                deferred += 1;
                track_first.get_or_insert(arrival);
                if let Some(g) = fusion.last_gate.take().filter(|_| gates) {
                    let t = arrival.max(0) as u64;
                    emit(recorder.as_ref(), live.as_ref(), TOPIC_GATE, || {
                        Item::Gate(t, g)
                    })?;
                }
            }
            let duplicate = outcome == SampleOutcome::Duplicate;
            let processed = matches!(outcome, SampleOutcome::Processed(_));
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
                && (!queued()
                    || deferred >= OUTPUT_COALESCE_MAX
                    || last_publish.elapsed() >= OUTPUT_COALESCE_AGE);
            if to_publish.is_none() && flush {
                // The queue drained (or a coalescing bound was reached) after deferred updates.
                to_publish = fusion.track();
            }
            if let Some(track) = to_publish {
                deferred = 0;
                last_publish = Instant::now();
                publish(
                    "track",
                    &track,
                    &track_pub,
                    json_pubs.as_ref().map(|j| &j.0),
                    &mut encode_failures,
                )?;
                if let Some(first) = track_first.take().or(processed.then_some(arrival)) {
                    fusion.record_latency(first, obs.as_ref().map(|o| o.t_capture.ns()));
                }
                if let (true, Some(o)) = (gates, obs.as_ref()) {
                    if let Some(g) = fusion.last_gate.take() {
                        let t = arrival.max(0) as u64;
                        emit(recorder.as_ref(), live.as_ref(), TOPIC_GATE, || {
                            Item::Gate(t, g)
                        })?;
                    }
                    if last_scene.elapsed() >= Duration::from_millis(100) {
                        last_scene = Instant::now();
                        let t = o.t_capture.ns().max(0) as u64;
                        let cameras = &fusion.camera_positions;
                        emit(recorder.as_ref(), live.as_ref(), TOPIC_SCENE, || {
                            Item::Scene(
                                t,
                                [track.state[0], track.state[1], track.state[2]],
                                track.pred_position,
                                cameras.iter().map(|(k, v)| (k.clone(), *v)).collect(),
                            )
                        })?;
                    }
                }
                if let Some(w) = estimates.as_mut() {
                    w.write_estimate(&EstimateRow::from(&track))?;
                }
                let t = arrival.max(0) as u64;
                emit(recorder.as_ref(), live.as_ref(), TOPIC_TRACK, || {
                    Item::Track(t, track)
                })?;
            }
            // Duplicates are left out: the CSV format cannot tell a repeated frame from the
            // rows of one frame (they are counted in the status).
            if let (Some(w), Some(o), false) = (observations.as_mut(), obs.as_ref(), duplicate) {
                w.write_observation(&ObservationRecord {
                    t_arrival_ns: arrival,
                    observation: o.clone(),
                })?;
            }
            // Taken whether or not they are written: the history keeps every final estimate
            // until taken (a 100-camera soak grew by 3 MB/s before this).
            let finalized = fusion.history.take_finalized();
            if let Some(w) = corrected.as_mut() {
                for t in finalized {
                    w.write_estimate(&EstimateRow::from(&t))?;
                }
            }
        }
        let state = lists.as_ref().and_then(lists::Lists::state);
        let status = lists.map(lists::Lists::finish).transpose()?;
        Ok((status, state))
    })?;
    // Stop receiving and close the session. The intake thread ends once the subscriber's
    // callback is gone; it holds nothing that needs finishing, so it is not waited for.
    drop(input);
    drop(subscriber);
    if let Err(e) = runtime.block_on(async { session.close().await }) {
        tracing::warn!("closing the Zenoh session: {e}");
    }
    drop(control);
    drop(intake_thread);
    let mut status = fusion.status();
    status.multi = multi_status;
    status.snapshot_failures = snapshots.as_ref().map_or(0, snapshot_failures);
    status.live_dropped = live.as_ref().map_or(0, LiveView::dropped);
    status.shed = shed.load(Ordering::SeqCst);
    if encode_failures.count > 0 {
        tracing::error!(
            count = encode_failures.count,
            "tracks or statuses not published: they could not be encoded"
        );
    }
    if let Some(w) = snapshots {
        if w.skipped > 0 {
            tracing::info!(
                skipped = w.skipped,
                "snapshots skipped while the disk was busy"
            );
        }
        if snapshot_failures(&w) > 0 {
            tracing::error!(
                not_offered = w.failed,
                write_failures = w.write_failures(),
                "snapshots that could not be written"
            );
        }
        let mut last = fusion.snapshot();
        last.multi = multi_state;
        if let Err(e) = w.finish(&last) {
            status.snapshot_failures += 1;
            tracing::error!("the final snapshot was not written: {e}");
        }
    }
    if let Some(mut w) = corrected {
        for t in fusion.history.take_all_estimates() {
            w.write_estimate(&EstimateRow::from(&t))?;
        }
        w.finish()?;
    }
    if let Some(r) = recorder {
        r.finish()?;
    }
    if let Some(l) = live {
        let s = l.finish();
        status.live_dropped = s.dropped;
        tracing::info!(
            sent = s.sent,
            dropped = s.dropped,
            encode_failures = s.encode_failures,
            "live view stopped"
        );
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
    // The live view's server runs on the runtime: it is stopped above, before the runtime.
    runtime.shutdown_timeout(Duration::from_secs(2));
    tracing::info!("fusion center stopped");
    Ok(status)
}
