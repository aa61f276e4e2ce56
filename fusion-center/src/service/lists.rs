//! The multi-target tracker's own thread in the live service: the filter thread hands it each
//! observation it admits (before the single track's update, so the two run side by side) and
//! goes on at once; this thread feeds them to the multi-target roll-back history, one
//! replay per burst ([`History::push_all`]: everything queued when it looks), and publishes
//! the track list, its CSV rows, its recording and its 3-D scene. So eight tracks' replays
//! never hold up the single track, and on a machine with a core to spare the list comes as
//! fast as the tracker can make it.

use super::fusion::{push_bounded, quantile};
use super::now_ns;
use super::output::{emit, publish, EncodeFailures};
use crate::history::History;
use crate::live::LiveView;
use crate::multi::{MultiTracker, MultiTrackerState};
use crate::record::{TOPIC_TRACKS, TOPIC_TRACK_SCENE};
use crate::recorder_thread::{Item, RecorderThread};
use anyhow::Context as _;
use protocol::files::{CsvWriter, EstimateRow};
use protocol::status::MultiStatus;
use protocol::Observation;
use std::collections::VecDeque;
use std::time::{Duration, Instant};

/// What the filter thread asks of the list thread.
enum Request {
    /// An admitted observation and the arrival of the sample that brought it (ns).
    Observation(i64, Observation),
    /// The multi-target part of the status.
    Status(flume::Sender<MultiStatus>),
    /// The tracker's state, for a snapshot.
    State(flume::Sender<MultiTrackerState>),
}

/// Where the list thread publishes.
pub(super) struct ListOutputs<'env> {
    /// `tiltfuse/<site>/tracks` (postcard).
    pub wire: &'env zenoh::pubsub::Publisher<'static>,
    /// Its JSON twin (`--json`).
    pub json: Option<&'env zenoh::pubsub::Publisher<'static>>,
    /// The recording.
    pub recorder: Option<&'env RecorderThread>,
    /// The live Foxglove view.
    pub live: Option<&'env LiveView>,
    /// `--tracks-out`.
    pub csv: Option<CsvWriter>,
}

/// The filter thread's handle of the list thread.
pub(super) struct Lists<'scope> {
    tx: flume::Sender<Request>,
    thread: std::thread::ScopedJoinHandle<'scope, anyhow::Result<MultiStatus>>,
}

impl<'scope> Lists<'scope> {
    /// Starts the thread around `history` (restored from the snapshot or new).
    pub(super) fn start<'env>(
        scope: &'scope std::thread::Scope<'scope, 'env>,
        history: History<MultiTracker>,
        out: ListOutputs<'env>,
    ) -> anyhow::Result<Self> {
        let (tx, rx) = flume::unbounded();
        let thread = std::thread::Builder::new()
            .name("lists".into())
            .spawn_scoped(scope, move || work(rx, history, out))
            .context("starting the list thread")?;
        Ok(Self { tx, thread })
    }

    /// Hands over an admitted observation. Fails when the thread has stopped (its error comes
    /// with [`Lists::finish`]).
    pub(super) fn send(&self, arrival_ns: i64, obs: Observation) -> anyhow::Result<()> {
        self.tx
            .send(Request::Observation(arrival_ns, obs))
            .map_err(|_| anyhow::anyhow!("the list thread stopped"))
    }

    /// The multi-target part of the status (after what was handed over so far); `None` when
    /// the thread has stopped.
    pub(super) fn status(&self) -> Option<MultiStatus> {
        let (tx, rx) = flume::bounded(1);
        self.tx.send(Request::Status(tx)).ok()?;
        rx.recv().ok()
    }

    /// The tracker's state for a snapshot; `None` when the thread has stopped.
    pub(super) fn state(&self) -> Option<MultiTrackerState> {
        let (tx, rx) = flume::bounded(1);
        self.tx.send(Request::State(tx)).ok()?;
        rx.recv().ok()
    }

    /// Lets the thread finish what it was given, closes the CSV and returns the final
    /// multi-target status (or the thread's error).
    pub(super) fn finish(self) -> anyhow::Result<MultiStatus> {
        drop(self.tx);
        match self.thread.join() {
            Ok(result) => result,
            Err(_) => anyhow::bail!("the list thread panicked"),
        }
    }
}

/// The list thread: waits for a request, takes everything queued behind it, applies the
/// observations in one go, publishes once, then answers the status and state requests.
fn work(
    rx: flume::Receiver<Request>,
    mut history: History<MultiTracker>,
    mut out: ListOutputs<'_>,
) -> anyhow::Result<MultiStatus> {
    let mut latency = ListLatency::default();
    let mut failures = EncodeFailures::default();
    let mut last_scene: Option<Instant> = None;
    while let Ok(first) = rx.recv() {
        let mut batch = Vec::new();
        let (mut oldest, mut newest) = (None::<i64>, 0i64);
        let mut requests = Vec::new();
        for request in std::iter::once(first).chain(rx.drain()) {
            match request {
                Request::Observation(arrival, obs) => {
                    oldest.get_or_insert(arrival);
                    newest = arrival;
                    batch.push(obs);
                }
                other => requests.push(other),
            }
        }
        if let Some(oldest) = oldest {
            // The published lists are what a client gets: the history keeps no final ones.
            history.push_all(batch);
            if let Some(list) = list_of(history.tracker()) {
                publish("tracks", &list, out.wire, out.json, &mut failures)?;
                latency.record(oldest);
                if let Some(w) = out.csv.as_mut() {
                    for t in &list.tracks {
                        w.write_estimate_track(t.id, &EstimateRow::from(&t.estimate))?;
                    }
                }
                let t = newest.max(0) as u64;
                if last_scene.is_none_or(|s| s.elapsed() >= Duration::from_millis(100)) {
                    last_scene = Some(Instant::now());
                    let scene = list.clone();
                    emit(out.recorder, out.live, TOPIC_TRACK_SCENE, || {
                        Item::TrackScene(t, scene)
                    })?;
                }
                emit(out.recorder, out.live, TOPIC_TRACKS, || {
                    Item::Tracks(t, list)
                })?;
            }
        }
        for request in requests {
            // A requester that gave up is no error.
            match request {
                Request::Status(tx) => {
                    let _ = tx.send(latency.status(&history));
                }
                Request::State(tx) => {
                    let _ = tx.send(history.tracker().to_state());
                }
                Request::Observation(..) => {}
            }
        }
    }
    if let Some(w) = out.csv {
        w.finish()?;
    }
    if failures.count > 0 {
        tracing::error!(
            count = failures.count,
            "track lists not published: they could not be encoded"
        );
    }
    Ok(latency.status(&history))
}

/// Arrival → track list published, and the lists published: the multi-target part of the
/// status, wherever the tracker runs (in [`Fusion`], or on the service's list thread).
#[derive(Debug, Default)]
pub(super) struct ListLatency {
    list_us: VecDeque<f64>,
    lists: u64,
}

impl ListLatency {
    /// A list was published; `arrival_ns` is the arrival of the oldest observation it is the
    /// first to include.
    pub(super) fn record(&mut self, arrival_ns: i64) {
        self.lists += 1;
        push_bounded(&mut self.list_us, (now_ns() - arrival_ns) as f64 * 1e-3);
    }

    /// The multi-target part of the status of the tracker in `history`.
    pub(super) fn status(&self, history: &History<MultiTracker>) -> protocol::status::MultiStatus {
        let m = history.tracker();
        let confirmed = m
            .tracks()
            .iter()
            .filter(|t| t.status() == crate::multi::TrackStatus::Confirmed)
            .count() as u32;
        protocol::status::MultiStatus {
            confirmed,
            tentative: m.tracks().len() as u32 - confirmed,
            counters: m.counters(),
            latency_p50_us: quantile(&self.list_us, 0.5),
            latency_p99_us: quantile(&self.list_us, 0.99),
            lists: self.lists,
            too_late: history.counters().too_late,
        }
    }
}

/// The confirmed tracks of `m` as published, once it has processed a frame.
pub(super) fn list_of(m: &MultiTracker) -> Option<protocol::TrackList> {
    Some(protocol::TrackList {
        t_ns: m.time()?.ns(),
        tracks: m
            .estimates()
            .into_iter()
            .map(|(id, estimate)| protocol::IdentifiedTrack { id, estimate })
            .collect(),
    })
}
