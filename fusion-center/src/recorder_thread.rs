//! The MCAP recorder on its own thread: JSON encoding and chunk compression never delay a
//! published track. Items are queued in arrival order (a full queue blocks: the recording must
//! not lose what was received) and written by the thread. With a [`RotateAt`] the thread writes
//! a numbered series of files (see [`crate::record::rotate`]).

use crate::record::{
    ChunkPolicy, GateRecord, RecordError, RejectedRecord, RotateAt, RotatingRecorder,
};
use crate::service::SampleOutcome;
use protocol::{Observation, TrackEstimate, TrackList};
use std::path::Path;
use std::sync::mpsc::{sync_channel, SyncSender};
use std::thread::JoinHandle;

/// Queue length between the service loop and the recorder thread.
const QUEUE: usize = 100_000;

/// One thing to record (the live view, [`crate::live`], takes the same items).
#[derive(Debug, Clone)]
pub enum Item {
    /// A received sample: log time, key expression, raw payload (recorded as is, before any
    /// check; not decoded here).
    Observation(u64, String, Vec<u8>),
    /// The fusion center accepted this observation (signature checked, decoded once).
    Accepted(u64, Observation),
    /// The fusion center refused a sample.
    Rejected(u64, RejectedRecord),
    /// A published track.
    Track(u64, TrackEstimate),
    /// A status (JSON).
    Status(u64, serde_json::Value),
    /// A gate decision.
    Gate(u64, GateRecord),
    /// A 3-D scene update: target, prediction, cameras.
    Scene(u64, [f64; 3], [f64; 3], Vec<(String, [f64; 3])>),
    /// A published multi-target track list (recorded as JSON on
    /// [`crate::record::TOPIC_TRACKS`]).
    Tracks(u64, TrackList),
    /// A 3-D scene update of a multi-target track list, drawn on
    /// [`crate::record::TOPIC_TRACK_SCENE`] (see [`crate::record::Recorder::track_scene`]).
    TrackScene(u64, TrackList),
    /// The resolved configuration (JSON), recorded once at start.
    Config(u64, serde_json::Value),
    /// Close the current chunk.
    Flush,
}

/// Handle of the recorder thread.
pub struct RecorderThread {
    tx: Option<SyncSender<Item>>,
    handle: Option<JoinHandle<Result<(), RecordError>>>,
}

impl RecorderThread {
    /// Creates the file (errors here are immediate) and starts the thread.
    pub fn start(path: &Path) -> Result<Self, RecordError> {
        Self::start_with(path, ChunkPolicy::default(), None)
    }

    /// Like [`RecorderThread::start`] with an explicit chunk policy and, with `rotate`, a
    /// rotated recording: `path` names the series (`fusion.mcap` → `fusion-0000.mcap`, …; see
    /// [`crate::record::part_path`]) and the first file is created now.
    pub fn start_with(
        path: &Path,
        policy: ChunkPolicy,
        rotate: Option<RotateAt>,
    ) -> Result<Self, RecordError> {
        let mut rec = RotatingRecorder::create(path, policy, rotate)?;
        let (tx, rx) = sync_channel::<Item>(QUEUE);
        let handle = std::thread::Builder::new()
            .name("mcap-recorder".into())
            .spawn(move || {
                for item in rx {
                    match item {
                        Item::Observation(t, key, raw) => rec.observation(t, &key, &raw, None)?,
                        Item::Accepted(t, obs) => rec.accepted(t, &obs)?,
                        Item::Rejected(t, r) => rec.rejected(t, &r)?,
                        Item::Track(t, track) => rec.track(t, &track)?,
                        Item::Status(t, v) => rec.status(t, &v)?,
                        Item::Gate(t, g) => rec.gate(t, &g)?,
                        Item::Scene(t, target, pred, cams) => rec.scene(t, target, pred, &cams)?,
                        Item::Tracks(t, list) => rec.tracks(t, &list)?,
                        Item::TrackScene(t, list) => rec.track_scene(t, &list)?,
                        Item::Config(t, v) => rec.config(t, &v)?,
                        Item::Flush => rec.flush_chunk()?,
                    }
                }
                rec.finish().map(drop)
            })
            .map_err(|e| RecordError::Mcap(format!("starting the recorder thread: {e}")))?;
        Ok(Self {
            tx: Some(tx),
            handle: Some(handle),
        })
    }

    /// Queues an item; fails when the thread stopped on an error (see [`RecorderThread::finish`]).
    pub fn send(&self, item: Item) -> Result<(), RecordError> {
        match &self.tx {
            Some(tx) => tx
                .send(item)
                .map_err(|_| RecordError::Mcap("the recorder thread stopped".into())),
            None => Ok(()),
        }
    }

    /// Queues the fusion center's verdict on a sample whose raw payload was queued as
    /// [`Item::Observation`] (see [`verdict`]).
    pub fn outcome(
        &self,
        log_time_ns: u64,
        key: &str,
        camera: &str,
        outcome: &SampleOutcome,
        obs: Option<&Observation>,
    ) -> Result<(), RecordError> {
        match verdict(log_time_ns, key, camera, outcome, obs) {
            Some(item) => self.send(item),
            None => Ok(()),
        }
    }

    /// Writes everything queued, finishes the file and returns the thread's first error.
    pub fn finish(mut self) -> Result<(), RecordError> {
        self.tx = None;
        match self.handle.take().map(JoinHandle::join) {
            Some(Ok(result)) => result,
            Some(Err(_)) => Err(RecordError::Mcap("the recorder thread panicked".into())),
            None => Ok(()),
        }
    }
}

/// The fusion center's verdict on a sample as an item: the observation it accepted (`obs`, the
/// outcome's decoded value) for the readable channel, or the refusal with its reason; `None`
/// for a sample that was neither (a duplicate, say). `camera` is the counter row.
pub fn verdict(
    log_time_ns: u64,
    key: &str,
    camera: &str,
    outcome: &SampleOutcome,
    obs: Option<&Observation>,
) -> Option<Item> {
    match (outcome, obs) {
        (SampleOutcome::Invalid(r), _) => Some(Item::Rejected(
            log_time_ns,
            RejectedRecord {
                key: key.to_string(),
                camera: camera.to_string(),
                reason: r.reason.name().to_string(),
                message: r.message.clone(),
            },
        )),
        (_, Some(o)) => Some(Item::Accepted(log_time_ns, o.clone())),
        (_, None) => None,
    }
}
