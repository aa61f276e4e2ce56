//! MCAP recording of everything the fusion center receives and decides, and reading it back.
//!
//! A recording is one [MCAP](https://mcap.dev) file with zstd-compressed chunks. It serves two
//! purposes:
//!
//! * **Exact replay.** Every observation sample goes on [`TOPIC_OBS_RAW`] byte for byte as it
//!   arrived, before any decoding or validation, together with the key expression it came on.
//!   Every published track goes on [`TOPIC_TRACK_RAW`] in its wire encoding. A replay feeds the
//!   raw samples back in file order (= arrival order) and compares its tracks with the recorded
//!   ones bit for bit.
//! * **Viewing.** Accepted observations (as the fusion center decoded them, after signature
//!   verification), refused samples with their reason ([`TOPIC_OBS_REJECTED`]), tracks, gate
//!   decisions, status and harness impairment events go on JSON channels with real JSON
//!   Schemas, and a `foxglove.SceneUpdate` channel draws the target, its prediction and the
//!   cameras, so Foxglove opens the file directly. The multi-target track list goes on
//!   [`TOPIC_TRACKS`] (JSON) and is drawn on [`TOPIC_TRACK_SCENE`].
//!
//! Crash safety: chunks are closed (and the file buffer flushed) at least every
//! [`ChunkPolicy::max_age`] (1 s by default) or every [`ChunkPolicy::target_bytes`] (256 KiB by
//! default) of messages, whichever comes first; see [`Recorder::flush_chunk`]. A process killed
//! with SIGKILL therefore loses at most the open chunk, and [`read_recording`] returns
//! everything up to the last complete chunk of such a file with [`Recording::truncated`] set.
//!
//! Times: `log_time` (and `publish_time`, which is set equal to it) is the arrival time in
//! nanoseconds since the Unix epoch, as passed by the caller.
//!
//! Rotation: a long recording can be split into a numbered series of files, each complete and
//! readable on its own, so that the MCAP writer's in-memory indexes (kept for each file's
//! summary) stay bounded; see [`rotate`] ([`RotatingRecorder`], [`read_recording_set`]).

use mcap::records::MessageHeader;
use mcap::sans_io::LinearReaderOptions;
use mcap::{McapError, WriteOptions, Writer};
use protocol::wire::{decode_track, encode, SCHEMA_VERSION};
use protocol::{Observation, TrackEstimate, TrackList};
use serde::{Deserialize, Serialize};
use serde_json::{json, Value};
use std::collections::{BTreeMap, HashMap};
use std::fs::File;
use std::io::{BufReader, BufWriter, Read, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

pub mod rotate;
pub use rotate::{
    part_path, read_recording_set, ParseRotateError, PartInfo, RotateAt, RotatingRecorder,
};

/// Raw observation payloads, exactly as received (one channel per key expression).
pub const TOPIC_OBS_RAW: &str = "/tiltfuse/obs_raw";
/// Decoded observations as JSON, for viewing: the accepted ones (signature verified, decoded
/// and validated once, by the fusion center's intake).
pub const TOPIC_OBS: &str = "/tiltfuse/obs";
/// Samples the fusion center refused, with the reason ([`RejectedRecord`], JSON).
pub const TOPIC_OBS_REJECTED: &str = "/tiltfuse/obs_rejected";
/// Published tracks as JSON, for viewing.
pub const TOPIC_TRACK: &str = "/tiltfuse/track";
/// Published tracks in their wire encoding, for exact replay comparison.
pub const TOPIC_TRACK_RAW: &str = "/tiltfuse/track_raw";
/// Periodic status as JSON.
pub const TOPIC_STATUS: &str = "/tiltfuse/status";
/// Gate decisions as JSON.
pub const TOPIC_GATE: &str = "/tiltfuse/gate";
/// Injected network impairment events (harness) as JSON.
pub const TOPIC_IMPAIRMENT: &str = "/tiltfuse/impairment";
/// `foxglove.SceneUpdate` messages (JSON) drawing target, prediction and cameras.
pub const TOPIC_SCENE: &str = "/tiltfuse/scene";
/// The multi-target tracker's published track lists as JSON (`tiltfuse.TrackList`).
pub const TOPIC_TRACKS: &str = "/tiltfuse/tracks";
/// `foxglove.SceneUpdate` messages (JSON) drawing every track of the multi-target list.
pub const TOPIC_TRACK_SCENE: &str = "/tiltfuse/scene/tracks";
/// The recording process's resolved configuration (JSON, written first), so a replay needs
/// no separate config file.
pub const TOPIC_CONFIG: &str = "/tiltfuse/config";
/// Which file of a rotated recording this is ([`PartInfo`], JSON): the first message of every
/// file a [`RotatingRecorder`] writes with rotation on; absent from unrotated recordings.
pub const TOPIC_PART: &str = "/tiltfuse/part";

/// Message encoding of the raw channels: `protocol::wire` payloads (version byte + postcard).
pub const RAW_ENCODING: &str = "tiltfuse-postcard";
/// Message encoding of the overflow raw-observation channel used once [`MAX_KEY_CHANNELS`]
/// distinct key expressions have been seen: a little-endian `u32` key length, the key's UTF-8
/// bytes, then the raw payload. Keeps hostile senders from exhausting MCAP's channel ids while
/// still recording every sample with its key.
pub const KEYED_RAW_ENCODING: &str = "tiltfuse-keyed-postcard";
/// Channel metadata entry holding the key expression of a raw-observation channel.
pub const META_KEY: &str = "key";
/// Most key expressions that get a channel of their own on [`TOPIC_OBS_RAW`].
pub const MAX_KEY_CHANNELS: usize = 1024;
/// Frame id of every scene entity.
pub const SCENE_FRAME: &str = "world";
/// Diameter (m) of the target sphere in the scene.
pub const TARGET_SPHERE_M: f64 = 2.0;
/// Diameter (m) of the prediction sphere in the scene.
pub const PREDICTION_SPHERE_M: f64 = 2.0;
/// Edge length (m) of a camera cube in the scene.
pub const CAMERA_CUBE_M: f64 = 1.5;

/// Largest record (or chunk) the reader accepts, so a damaged or hostile file cannot make it
/// allocate without bound. Chunks written here are about [`ChunkPolicy::target_bytes`].
const READ_RECORD_LIMIT: usize = 256 * 1024 * 1024;
/// Bytes a message record adds to its payload inside a chunk (opcode, length, header).
const MESSAGE_RECORD_OVERHEAD: u64 = 1 + 8 + 2 + 4 + 8 + 8;

/// A gate decision as recorded.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GateRecord {
    /// Camera whose observation was gated.
    pub camera: String,
    /// Its per-camera sequence number.
    pub seq: u64,
    /// Its capture time (ns since the Unix epoch).
    pub t_capture_ns: i64,
    /// The decision, e.g. `"accepted"` or `"rejected"`.
    pub outcome: String,
    /// Mahalanobis distance² of the innovation, when one was computed (omitted from the JSON
    /// when absent).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub d2: Option<f64>,
}

/// A refused sample as recorded on [`TOPIC_OBS_REJECTED`].
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct RejectedRecord {
    /// Key expression it arrived on.
    pub key: String,
    /// Camera named by the key (`?` for a key of no configured camera).
    pub camera: String,
    /// The status counter it went to (`RejectReason::name`), e.g. `unsigned`.
    pub reason: String,
    /// What was wrong.
    pub message: String,
}

/// When the recorder closes the open chunk. A closed chunk is written out and the file buffer
/// flushed, so it survives the process being killed; the open chunk does not.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ChunkPolicy {
    /// Close the chunk once its messages (uncompressed, with record overhead) reach this size.
    pub target_bytes: u64,
    /// Close the chunk when a message is written this long (wall clock) after the chunk's
    /// first message.
    pub max_age: Duration,
}

impl Default for ChunkPolicy {
    /// 256 KiB or 1 s: at ~100 observations/s (≈ 170 KiB/s of messages) a SIGKILL loses at
    /// most about a second of data; under load, chunks stay large enough that per-chunk
    /// compression set-up does not dominate.
    fn default() -> Self {
        Self {
            target_bytes: 256 * 1024,
            max_age: Duration::from_secs(1),
        }
    }
}

/// What one finished recording file holds, from the MCAP writer's own summary.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct FileSummary {
    /// Messages in the file.
    pub messages: u64,
    /// Chunks in the file: the number of chunk indexes the writer kept in memory until the
    /// file was finished (with one message index per channel in each).
    pub chunks: u32,
    /// Size of the finished file (bytes).
    pub bytes: u64,
}

/// The file under the MCAP writer: a buffered file that counts the bytes handed to it, so the
/// recorder knows the file's size without asking the OS.
struct CountingFile {
    inner: BufWriter<File>,
    written: Arc<AtomicU64>,
}

impl Write for CountingFile {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        let n = self.inner.write(buf)?;
        self.written.fetch_add(n as u64, Ordering::Relaxed);
        Ok(n)
    }

    fn flush(&mut self) -> std::io::Result<()> {
        self.inner.flush()
    }
}

impl Seek for CountingFile {
    fn seek(&mut self, pos: SeekFrom) -> std::io::Result<u64> {
        self.inner.seek(pos)
    }
}

/// Channel ids of the fixed channels.
#[derive(Debug, Clone, Copy)]
struct Channels {
    obs: u16,
    obs_rejected: u16,
    track: u16,
    track_raw: u16,
    status: u16,
    gate: u16,
    impairment: u16,
    scene: u16,
    config: u16,
    tracks: u16,
    track_scene: u16,
}

/// Writes an MCAP file with zstd chunks and JSON-schema channels (Foxglove opens it).
///
/// Chunks are closed by the recorder itself according to its [`ChunkPolicy`] (the MCAP writer's
/// own size-based closing is off), so that every closed chunk is also flushed to the file.
/// Dropping a recorder without [`Recorder::finish`] does not panic: the MCAP writer then
/// finishes the file on a best-effort basis and ignores errors.
pub struct Recorder {
    path: PathBuf,
    writer: Writer<CountingFile>,
    /// Bytes handed to the file so far (closed chunks and the records before them).
    written: Arc<AtomicU64>,
    /// Chunks closed so far (each one a chunk index the writer keeps until the file ends).
    chunks: u32,
    /// Messages written so far.
    messages: u64,
    /// The [`TOPIC_PART`] channel, once added.
    part_channel: Option<u16>,
    channels: Channels,
    /// Raw-observation channel per key expression.
    raw_channels: HashMap<String, u16>,
    /// The [`KEYED_RAW_ENCODING`] channel, once needed.
    overflow_channel: Option<u16>,
    /// Next MCAP sequence number per channel.
    sequences: HashMap<u16, u32>,
    policy: ChunkPolicy,
    /// Approximate uncompressed bytes of messages in the open chunk.
    open_chunk_bytes: u64,
    /// Wall-clock time of the open chunk's first message.
    open_chunk_since: Option<Instant>,
}

impl std::fmt::Debug for Recorder {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Recorder")
            .field("path", &self.path)
            .field("policy", &self.policy)
            .field("raw_channels", &self.raw_channels.len())
            .finish_non_exhaustive()
    }
}

fn io_error(path: &Path, source: std::io::Error) -> RecordError {
    RecordError::Io {
        path: path.to_path_buf(),
        source,
    }
}

fn mcap_error(path: &Path, err: McapError) -> RecordError {
    match err {
        McapError::Io(source) => io_error(path, source),
        other => RecordError::Mcap(format!("{}: {other}", path.display())),
    }
}

impl Recorder {
    /// Creates (truncating) the file at `path` with the default [`ChunkPolicy`], and writes the
    /// header, all schemas and the fixed channels, flushed so that even an immediately killed
    /// process leaves a readable file.
    pub fn create(path: &Path) -> Result<Self, RecordError> {
        Self::create_with(path, ChunkPolicy::default())
    }

    /// Like [`Recorder::create`] with an explicit chunk policy (tests, or recorders that favour
    /// compression over crash loss).
    pub fn create_with(path: &Path, policy: ChunkPolicy) -> Result<Self, RecordError> {
        let file = File::create(path).map_err(|e| io_error(path, e))?;
        let options = WriteOptions::new()
            .compression(Some(mcap::Compression::Zstd))
            // zstd level 1: most of the payload is f64 bits that no level compresses much,
            // and the default level's matcher was the recorder's main cost at high rates.
            .compression_level(1)
            // The recorder closes chunks itself so that it can flush the file each time.
            .chunk_size(None)
            // Buffer each chunk in memory and write it out whole when it closes: the file then
            // only ever holds complete chunks (plus, after a kill mid-write, a torn tail),
            // never a chunk whose header still has placeholder lengths.
            .disable_seeking(true)
            // Single-threaded zstd: a chunk is small, and the fusion center should not grow a
            // pool of compression threads competing with the filter.
            .compression_threads(0)
            .library(concat!(
                "tiltfuse-fusion-center/",
                env!("CARGO_PKG_VERSION")
            ));
        let written = Arc::new(AtomicU64::new(0));
        let file = CountingFile {
            inner: BufWriter::new(file),
            written: written.clone(),
        };
        let mut writer = options.create(file).map_err(|e| mcap_error(path, e))?;
        let channels = add_fixed_channels(&mut writer).map_err(|e| mcap_error(path, e))?;
        // Close the chunk holding the schema and channel records and push it to the file.
        writer.flush().map_err(|e| mcap_error(path, e))?;
        Ok(Self {
            path: path.to_path_buf(),
            writer,
            written,
            chunks: 1,
            messages: 0,
            part_channel: None,
            channels,
            raw_channels: HashMap::new(),
            overflow_channel: None,
            sequences: HashMap::new(),
            policy,
            open_chunk_bytes: 0,
            open_chunk_since: None,
        })
    }

    /// The file being written.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Bytes written to the file so far: everything up to the last closed chunk (the open
    /// chunk is in memory until it closes).
    pub fn bytes_written(&self) -> u64 {
        self.written.load(Ordering::Relaxed)
    }

    /// Chunks closed so far in this file, the one holding the schemas and channels included:
    /// the number of chunk indexes the MCAP writer holds in memory for the file's summary
    /// until [`Recorder::finish`].
    pub fn chunks(&self) -> u32 {
        self.chunks
    }

    /// Messages written to this file so far.
    pub fn messages(&self) -> u64 {
        self.messages
    }

    /// Which part of a rotated recording this file is, on [`TOPIC_PART`] (its channel is
    /// added on first use). Written by [`RotatingRecorder`] as the file's first message.
    pub fn part(&mut self, log_time_ns: u64, info: &PartInfo) -> Result<(), RecordError> {
        let id = match self.part_channel {
            Some(id) => id,
            None => {
                let schema = rotate::part_schema().to_string();
                let schema_id = self
                    .writer
                    .add_schema("tiltfuse.Part", "jsonschema", schema.as_bytes())
                    .map_err(|e| mcap_error(&self.path, e))?;
                let id = self
                    .writer
                    .add_channel(schema_id, TOPIC_PART, "json", &BTreeMap::new())
                    .map_err(|e| mcap_error(&self.path, e))?;
                self.part_channel = Some(id);
                id
            }
        };
        let data = self.json_bytes_direct(TOPIC_PART, info)?;
        self.write(id, log_time_ns, &data)
    }

    /// The raw payload exactly as received (recorded before any decoding or filtering), on
    /// channel [`TOPIC_OBS_RAW`] (message encoding [`RAW_ENCODING`], no schema), with the key
    /// expression it came on stored in the channel metadata ([`META_KEY`]; one channel per key)
    /// so that it can be read back. `log_time_ns` is the arrival time (ns since the epoch).
    /// Also, if `decoded` is `Some`, the observation as JSON on [`TOPIC_OBS`] for viewing
    /// (see [`Recorder::accepted`]; the fusion center records its verdict separately).
    pub fn observation(
        &mut self,
        log_time_ns: u64,
        key: &str,
        raw: &[u8],
        decoded: Option<&Observation>,
    ) -> Result<(), RecordError> {
        match self.raw_channel(key)? {
            RawChannel::PerKey(id) => self.write(id, log_time_ns, raw)?,
            RawChannel::Overflow(id) => {
                let data = keyed_envelope(&self.path, key, raw)?;
                self.write(id, log_time_ns, &data)?;
            }
        }
        if let Some(obs) = decoded {
            self.accepted(log_time_ns, obs)?;
        }
        Ok(())
    }

    /// An observation the fusion center accepted (as it decoded it, after its signature was
    /// verified) as JSON on [`TOPIC_OBS`].
    pub fn accepted(&mut self, log_time_ns: u64, obs: &Observation) -> Result<(), RecordError> {
        let data = observation_json(obs).map_err(|e| self.json_error(TOPIC_OBS, e))?;
        self.write(self.channels.obs, log_time_ns, &data)
    }

    /// A refused sample and why, as JSON on [`TOPIC_OBS_REJECTED`].
    pub fn rejected(&mut self, log_time_ns: u64, r: &RejectedRecord) -> Result<(), RecordError> {
        let data = rejected_json(r).map_err(|e| self.json_error(TOPIC_OBS_REJECTED, e))?;
        self.write(self.channels.obs_rejected, log_time_ns, &data)
    }

    /// A published track as JSON on [`TOPIC_TRACK`], and its wire bytes
    /// (`protocol::wire::encode`) on [`TOPIC_TRACK_RAW`] so replays can compare exactly.
    /// Non-finite numbers appear as `null` in the JSON (JSON cannot hold them); the raw
    /// channel keeps them exactly.
    pub fn track(&mut self, log_time_ns: u64, track: &TrackEstimate) -> Result<(), RecordError> {
        let data = track_json(track).map_err(|e| self.json_error(TOPIC_TRACK, e))?;
        self.write(self.channels.track, log_time_ns, &data)?;
        let raw = encode(track).map_err(|source| RecordError::Encode {
            path: self.path.clone(),
            topic: TOPIC_TRACK_RAW,
            source,
        })?;
        self.write(self.channels.track_raw, log_time_ns, &raw)
    }

    /// Periodic status (any JSON value; a non-object is recorded as `{"value": …}`) on
    /// [`TOPIC_STATUS`].
    pub fn status(&mut self, log_time_ns: u64, status: &Value) -> Result<(), RecordError> {
        let data = status_json(status).map_err(|e| self.json_error(TOPIC_STATUS, e))?;
        self.write(self.channels.status, log_time_ns, &data)
    }

    /// Gate decision on [`TOPIC_GATE`].
    pub fn gate(&mut self, log_time_ns: u64, g: &GateRecord) -> Result<(), RecordError> {
        let data = gate_json(g).map_err(|e| self.json_error(TOPIC_GATE, e))?;
        self.write(self.channels.gate, log_time_ns, &data)
    }

    /// An injected network impairment event (any JSON; a non-object is recorded as
    /// `{"value": …}`) on [`TOPIC_IMPAIRMENT`] (used by the harness).
    pub fn impairment(&mut self, log_time_ns: u64, event: &Value) -> Result<(), RecordError> {
        let data = impairment_json(event).map_err(|e| self.json_error(TOPIC_IMPAIRMENT, e))?;
        self.write(self.channels.impairment, log_time_ns, &data)
    }

    /// The resolved configuration of the recording process (any JSON object) on
    /// [`TOPIC_CONFIG`], with its chunk closed at once so even a process killed right after
    /// start leaves it readable.
    pub fn config(&mut self, log_time_ns: u64, config: &Value) -> Result<(), RecordError> {
        let data = config_json(config).map_err(|e| self.json_error(TOPIC_CONFIG, e))?;
        self.write(self.channels.config, log_time_ns, &data)?;
        self.flush_chunk()
    }

    /// A `foxglove.SceneUpdate` (JSON encoding, schema `foxglove.SceneUpdate`) on
    /// [`TOPIC_SCENE`], frame id [`SCENE_FRAME`]: entity `target` with a red sphere, entity
    /// `prediction` with an orange semi-transparent sphere, and one entity `camera/<name>`
    /// with a blue cube per camera. Entities replace the previous ones with the same id. A
    /// point with a non-finite coordinate is not drawn; its entity is deleted instead, so a
    /// stale marker does not linger.
    pub fn scene(
        &mut self,
        log_time_ns: u64,
        target: [f64; 3],
        prediction: [f64; 3],
        cameras: &[(String, [f64; 3])],
    ) -> Result<(), RecordError> {
        let data = scene_json(log_time_ns, target, prediction, cameras)
            .map_err(|e| self.json_error(TOPIC_SCENE, e))?;
        self.write(self.channels.scene, log_time_ns, &data)
    }

    /// The multi-target tracker's list as published, as JSON on [`TOPIC_TRACKS`] (schema
    /// `tiltfuse.TrackList`; non-finite numbers appear as `null`, as in [`Recorder::track`]).
    pub fn tracks(&mut self, log_time_ns: u64, list: &TrackList) -> Result<(), RecordError> {
        let data = tracks_json(list).map_err(|e| self.json_error(TOPIC_TRACKS, e))?;
        self.write(self.channels.tracks, log_time_ns, &data)
    }

    /// A `foxglove.SceneUpdate` of the multi-target list on [`TOPIC_TRACK_SCENE`], frame id
    /// [`SCENE_FRAME`]: first a deletion of every earlier entity (so ended tracks vanish), then
    /// per track an entity `track/<id>` with a sphere at its position and a semi-transparent
    /// one at its prediction (both in a colour fixed by the ID), a label `#<id>` above it, and
    /// metadata `track_id`. A track with a non-finite position is left out (a non-finite
    /// prediction only loses its sphere).
    pub fn track_scene(&mut self, log_time_ns: u64, list: &TrackList) -> Result<(), RecordError> {
        let data = track_scene_json(log_time_ns, list)
            .map_err(|e| self.json_error(TOPIC_TRACK_SCENE, e))?;
        self.write(self.channels.track_scene, log_time_ns, &data)
    }

    /// Closes the open chunk (if any), writes it out and flushes the file buffer to the OS, so
    /// everything recorded so far survives the process being killed. Called automatically per
    /// the [`ChunkPolicy`]; call it from a periodic tick too if messages can stop arriving for
    /// long (the policy is only checked when a message is written).
    pub fn flush_chunk(&mut self) -> Result<(), RecordError> {
        if self.open_chunk_since.is_some() {
            self.chunks = self.chunks.saturating_add(1);
        }
        self.open_chunk_bytes = 0;
        self.open_chunk_since = None;
        self.writer.flush().map_err(|e| mcap_error(&self.path, e))
    }

    /// Finishes the file (last chunk, summary, footer), flushes it and syncs it to disk, and
    /// says what it holds. The writer, and with it every index it kept, is dropped here.
    /// Dropping without finish must not panic (it does not; see [`Recorder`]).
    pub fn finish(mut self) -> Result<FileSummary, RecordError> {
        let summary = self
            .writer
            .finish()
            .map_err(|e| mcap_error(&self.path, e))?;
        let counting = self.writer.into_inner();
        let file = counting
            .inner
            .into_inner()
            .map_err(|e| io_error(&self.path, e.into_error()))?;
        file.sync_all().map_err(|e| io_error(&self.path, e))?;
        let stats = summary.stats.unwrap_or_default();
        Ok(FileSummary {
            messages: stats.message_count,
            chunks: stats.chunk_count,
            bytes: self.written.load(Ordering::Relaxed),
        })
    }

    /// Writes one message and applies the chunk policy.
    fn write(&mut self, channel_id: u16, log_time_ns: u64, data: &[u8]) -> Result<(), RecordError> {
        let next = self.sequences.entry(channel_id).or_insert(0);
        let sequence = *next;
        *next = next.wrapping_add(1);
        let header = MessageHeader {
            channel_id,
            sequence,
            log_time: log_time_ns,
            publish_time: log_time_ns,
        };
        self.writer
            .write_to_known_channel(&header, data)
            .map_err(|e| mcap_error(&self.path, e))?;
        self.messages += 1;
        self.open_chunk_bytes = self
            .open_chunk_bytes
            .saturating_add(data.len() as u64 + MESSAGE_RECORD_OVERHEAD);
        let since = *self.open_chunk_since.get_or_insert_with(Instant::now);
        if self.open_chunk_bytes >= self.policy.target_bytes
            || since.elapsed() >= self.policy.max_age
        {
            self.flush_chunk()?;
        }
        Ok(())
    }

    /// The raw-observation channel for `key`, adding it on first use.
    fn raw_channel(&mut self, key: &str) -> Result<RawChannel, RecordError> {
        if let Some(&id) = self.raw_channels.get(key) {
            return Ok(RawChannel::PerKey(id));
        }
        if self.raw_channels.len() < MAX_KEY_CHANNELS {
            let metadata = BTreeMap::from([
                (META_KEY.to_string(), key.to_string()),
                ("schema_version".to_string(), SCHEMA_VERSION.to_string()),
            ]);
            let id = self
                .writer
                .add_channel(0, TOPIC_OBS_RAW, RAW_ENCODING, &metadata)
                .map_err(|e| mcap_error(&self.path, e))?;
            self.raw_channels.insert(key.to_string(), id);
            return Ok(RawChannel::PerKey(id));
        }
        if let Some(id) = self.overflow_channel {
            return Ok(RawChannel::Overflow(id));
        }
        let metadata = BTreeMap::from([("schema_version".to_string(), SCHEMA_VERSION.to_string())]);
        let id = self
            .writer
            .add_channel(0, TOPIC_OBS_RAW, KEYED_RAW_ENCODING, &metadata)
            .map_err(|e| mcap_error(&self.path, e))?;
        self.overflow_channel = Some(id);
        Ok(RawChannel::Overflow(id))
    }

    /// Serialises a value that has no optional members (or skips them itself) as JSON in one
    /// pass; non-finite numbers become `null`.
    fn json_bytes_direct<T: Serialize + ?Sized>(
        &self,
        topic: &'static str,
        value: &T,
    ) -> Result<Vec<u8>, RecordError> {
        serde_json::to_vec(value).map_err(|source| RecordError::Json {
            path: self.path.clone(),
            topic,
            source,
        })
    }

    /// A JSON encoding error of a message for `topic`.
    fn json_error(&self, topic: &'static str, source: serde_json::Error) -> RecordError {
        RecordError::Json {
            path: self.path.clone(),
            topic,
            source,
        }
    }
}

mod channels;
use channels::*;
mod error;
pub use error::RecordError;

// ---------------------------------------------------------------------------------------------
mod schema;
use schema::*;
mod scene;
use scene::*;

pub mod view;
use view::*;
pub use view::{json_channels, JsonChannel};

mod read;
pub use read::{read_recording, Recording};

#[cfg(test)]
mod tests;
