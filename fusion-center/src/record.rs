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
//! * **Viewing.** Decoded observations, tracks, gate decisions, status and harness impairment
//!   events go on JSON channels with real JSON Schemas, and a `foxglove.SceneUpdate` channel
//!   draws the target, its prediction and the cameras, so Foxglove opens the file directly.
//!
//! Crash safety: chunks are closed (and the file buffer flushed) at least every
//! [`ChunkPolicy::max_age`] (1 s by default) or every [`ChunkPolicy::target_bytes`] (64 KiB by
//! default) of messages, whichever comes first; see [`Recorder::flush_chunk`]. A process killed
//! with SIGKILL therefore loses at most the open chunk, and [`read_recording`] returns
//! everything up to the last complete chunk of such a file with [`Recording::truncated`] set.
//!
//! Times: `log_time` (and `publish_time`, which is set equal to it) is the arrival time in
//! nanoseconds since the Unix epoch, as passed by the caller.

use mcap::records::MessageHeader;
use mcap::sans_io::LinearReaderOptions;
use mcap::{McapError, WriteOptions, Writer};
use protocol::wire::{decode_track, encode, SCHEMA_VERSION};
use protocol::{Observation, TrackEstimate};
use serde::{Deserialize, Serialize};
use serde_json::{json, Value};
use std::borrow::Cow;
use std::collections::{BTreeMap, HashMap};
use std::fs::File;
use std::io::{BufReader, BufWriter, Read};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

/// Raw observation payloads, exactly as received (one channel per key expression).
pub const TOPIC_OBS_RAW: &str = "/tiltfuse/obs_raw";
/// Decoded observations as JSON, for viewing.
pub const TOPIC_OBS: &str = "/tiltfuse/obs";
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

/// Why recording or reading a recording failed. Every message names the file.
#[derive(Debug, thiserror::Error)]
pub enum RecordError {
    /// Creating, writing, flushing or reading the file failed.
    #[error("{}: {source}", path.display())]
    Io {
        /// The recording file.
        path: PathBuf,
        /// The underlying error.
        source: std::io::Error,
    },
    /// The MCAP library reported an error (the message starts with the file path).
    #[error("{0}")]
    Mcap(String),
    /// The file does not start with the MCAP magic.
    #[error("{}: not an MCAP file", path.display())]
    NotMcap {
        /// The file.
        path: PathBuf,
    },
    /// A value could not be encoded as JSON.
    #[error("{}: encoding {topic} as JSON: {source}", path.display())]
    Json {
        /// The recording file.
        path: PathBuf,
        /// Topic the value was meant for.
        topic: &'static str,
        /// The underlying error.
        source: serde_json::Error,
    },
    /// A recorded message could not be decoded (e.g. a recording from another schema version).
    #[error("{}: message on {topic} at log time {log_time_ns} ns: {reason}", path.display())]
    Decode {
        /// The recording file.
        path: PathBuf,
        /// Topic of the message.
        topic: String,
        /// Its log time.
        log_time_ns: u64,
        /// What is wrong with it.
        reason: String,
    },
}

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
    /// 64 KiB or 1 s: at ~100 observations/s a SIGKILL loses at most about a second of data,
    /// while chunks stay large enough for zstd to compress well.
    fn default() -> Self {
        Self {
            target_bytes: 64 * 1024,
            max_age: Duration::from_secs(1),
        }
    }
}

/// Channel ids of the fixed channels.
#[derive(Debug, Clone, Copy)]
struct Channels {
    obs: u16,
    track: u16,
    track_raw: u16,
    status: u16,
    gate: u16,
    impairment: u16,
    scene: u16,
}

/// Writes an MCAP file with zstd chunks and JSON-schema channels (Foxglove opens it).
///
/// Chunks are closed by the recorder itself according to its [`ChunkPolicy`] (the MCAP writer's
/// own size-based closing is off), so that every closed chunk is also flushed to the file.
/// Dropping a recorder without [`Recorder::finish`] does not panic: the MCAP writer then
/// finishes the file on a best-effort basis and ignores errors.
pub struct Recorder {
    path: PathBuf,
    writer: Writer<BufWriter<File>>,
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

/// Removes `null` object members recursively (array elements are kept so indices stay put).
/// Absent optional fields are then omitted instead of `null`, which keeps the JSON Schemas
/// simple (`"type": "object"` rather than a type union).
fn strip_null_members(value: &mut Value) {
    match value {
        Value::Object(map) => {
            map.retain(|_, v| !v.is_null());
            map.values_mut().for_each(strip_null_members);
        }
        Value::Array(items) => items.iter_mut().for_each(strip_null_members),
        _ => {}
    }
}

/// Wraps a value that is not a JSON object as `{"value": …}`, because the status and
/// impairment schemas (and Foxglove's topic tree) describe objects.
fn as_object(value: &Value) -> Cow<'_, Value> {
    if value.is_object() {
        Cow::Borrowed(value)
    } else {
        Cow::Owned(json!({ "value": value }))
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
        let mut writer = options
            .create(BufWriter::new(file))
            .map_err(|e| mcap_error(path, e))?;
        let channels = add_fixed_channels(&mut writer).map_err(|e| mcap_error(path, e))?;
        // Close the chunk holding the schema and channel records and push it to the file.
        writer.flush().map_err(|e| mcap_error(path, e))?;
        Ok(Self {
            path: path.to_path_buf(),
            writer,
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

    /// The raw payload exactly as received (recorded before any decoding or filtering), on
    /// channel [`TOPIC_OBS_RAW`] (message encoding [`RAW_ENCODING`], no schema), with the key
    /// expression it came on stored in the channel metadata ([`META_KEY`]; one channel per key)
    /// so that it can be read back. `log_time_ns` is the arrival time (ns since the epoch).
    /// Also, if `decoded` is `Some`, the observation as JSON on [`TOPIC_OBS`] for viewing.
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
            let data = self.json_bytes(TOPIC_OBS, obs)?;
            self.write(self.channels.obs, log_time_ns, &data)?;
        }
        Ok(())
    }

    /// A published track as JSON on [`TOPIC_TRACK`], and its wire bytes
    /// (`protocol::wire::encode`) on [`TOPIC_TRACK_RAW`] so replays can compare exactly.
    /// Non-finite numbers appear as `null` in the JSON (JSON cannot hold them); the raw
    /// channel keeps them exactly.
    pub fn track(&mut self, log_time_ns: u64, track: &TrackEstimate) -> Result<(), RecordError> {
        let data = self.json_bytes(TOPIC_TRACK, track)?;
        self.write(self.channels.track, log_time_ns, &data)?;
        let raw = encode(track);
        self.write(self.channels.track_raw, log_time_ns, &raw)
    }

    /// Periodic status (any JSON value; a non-object is recorded as `{"value": …}`) on
    /// [`TOPIC_STATUS`].
    pub fn status(&mut self, log_time_ns: u64, status: &Value) -> Result<(), RecordError> {
        let data = self.json_bytes(TOPIC_STATUS, as_object(status).as_ref())?;
        self.write(self.channels.status, log_time_ns, &data)
    }

    /// Gate decision on [`TOPIC_GATE`].
    pub fn gate(&mut self, log_time_ns: u64, g: &GateRecord) -> Result<(), RecordError> {
        let data = self.json_bytes(TOPIC_GATE, g)?;
        self.write(self.channels.gate, log_time_ns, &data)
    }

    /// An injected network impairment event (any JSON; a non-object is recorded as
    /// `{"value": …}`) on [`TOPIC_IMPAIRMENT`] (used by the harness).
    pub fn impairment(&mut self, log_time_ns: u64, event: &Value) -> Result<(), RecordError> {
        let data = self.json_bytes(TOPIC_IMPAIRMENT, as_object(event).as_ref())?;
        self.write(self.channels.impairment, log_time_ns, &data)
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
        let update = scene_update(log_time_ns, target, prediction, cameras);
        let data = self.json_bytes(TOPIC_SCENE, &update)?;
        self.write(self.channels.scene, log_time_ns, &data)
    }

    /// Closes the open chunk (if any), writes it out and flushes the file buffer to the OS, so
    /// everything recorded so far survives the process being killed. Called automatically per
    /// the [`ChunkPolicy`]; call it from a periodic tick too if messages can stop arriving for
    /// long (the policy is only checked when a message is written).
    pub fn flush_chunk(&mut self) -> Result<(), RecordError> {
        self.open_chunk_bytes = 0;
        self.open_chunk_since = None;
        self.writer.flush().map_err(|e| mcap_error(&self.path, e))
    }

    /// Finishes the file (last chunk, summary, footer), flushes it and syncs it to disk.
    /// Dropping without finish must not panic (it does not; see [`Recorder`]).
    pub fn finish(mut self) -> Result<(), RecordError> {
        self.writer
            .finish()
            .map_err(|e| mcap_error(&self.path, e))?;
        let buffered = self.writer.into_inner();
        let file = buffered
            .into_inner()
            .map_err(|e| io_error(&self.path, e.into_error()))?;
        file.sync_all().map_err(|e| io_error(&self.path, e))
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

    /// Serialises `value` as JSON, absent optional members omitted.
    fn json_bytes<T: Serialize + ?Sized>(
        &self,
        topic: &'static str,
        value: &T,
    ) -> Result<Vec<u8>, RecordError> {
        let json_error = |source| RecordError::Json {
            path: self.path.clone(),
            topic,
            source,
        };
        let mut value = serde_json::to_value(value).map_err(json_error)?;
        strip_null_members(&mut value);
        serde_json::to_vec(&value).map_err(json_error)
    }
}

/// Where a raw observation goes.
enum RawChannel {
    /// The key's own channel: the payload as is.
    PerKey(u16),
    /// The shared overflow channel: key and payload in a [`KEYED_RAW_ENCODING`] envelope.
    Overflow(u16),
}

/// Builds a [`KEYED_RAW_ENCODING`] message.
fn keyed_envelope(path: &Path, key: &str, raw: &[u8]) -> Result<Vec<u8>, RecordError> {
    let len = u32::try_from(key.len()).map_err(|_| {
        RecordError::Mcap(format!(
            "{}: key expression of {} bytes is too long to record",
            path.display(),
            key.len()
        ))
    })?;
    let mut data = Vec::with_capacity(4 + key.len() + raw.len());
    data.extend_from_slice(&len.to_le_bytes());
    data.extend_from_slice(key.as_bytes());
    data.extend_from_slice(raw);
    Ok(data)
}

/// Splits a [`KEYED_RAW_ENCODING`] message into key and payload.
fn split_keyed_envelope(data: &[u8]) -> Option<(String, Vec<u8>)> {
    let (len, rest) = data.split_first_chunk::<4>()?;
    let len = usize::try_from(u32::from_le_bytes(*len)).ok()?;
    if rest.len() < len {
        return None;
    }
    let (key, raw) = rest.split_at(len);
    let key = std::str::from_utf8(key).ok()?;
    Some((key.to_string(), raw.to_vec()))
}

/// Adds every schema and fixed channel; the per-key raw-observation channels come later.
fn add_fixed_channels(writer: &mut Writer<BufWriter<File>>) -> Result<Channels, McapError> {
    let none = BTreeMap::new();
    let mut json_channel = |topic: &str, schema_name: &str, schema: Value| {
        let data = schema.to_string();
        let schema_id = writer.add_schema(schema_name, "jsonschema", data.as_bytes())?;
        writer.add_channel(schema_id, topic, "json", &none)
    };
    let obs = json_channel(TOPIC_OBS, "tiltfuse.Observation", observation_schema())?;
    let track = json_channel(TOPIC_TRACK, "tiltfuse.TrackEstimate", track_schema())?;
    let status = json_channel(TOPIC_STATUS, "tiltfuse.Status", status_schema())?;
    let gate = json_channel(TOPIC_GATE, "tiltfuse.GateRecord", gate_schema())?;
    let impairment = json_channel(TOPIC_IMPAIRMENT, "tiltfuse.Impairment", impairment_schema())?;
    let scene = json_channel(TOPIC_SCENE, "foxglove.SceneUpdate", scene_update_schema())?;
    let raw_meta = BTreeMap::from([("schema_version".to_string(), SCHEMA_VERSION.to_string())]);
    let track_raw = writer.add_channel(0, TOPIC_TRACK_RAW, RAW_ENCODING, &raw_meta)?;
    Ok(Channels {
        obs,
        track,
        track_raw,
        status,
        gate,
        impairment,
        scene,
    })
}

// ---------------------------------------------------------------------------------------------
// JSON Schemas
// ---------------------------------------------------------------------------------------------

const JSON_SCHEMA_DIALECT: &str = "https://json-schema.org/draft/2020-12/schema";

fn number(description: &str) -> Value {
    json!({ "type": "number", "description": description })
}

fn integer(description: &str) -> Value {
    json!({ "type": "integer", "description": description })
}

fn string(description: &str) -> Value {
    json!({ "type": "string", "description": description })
}

fn number_array(len: usize, description: &str) -> Value {
    json!({
        "type": "array",
        "items": { "type": "number" },
        "minItems": len,
        "maxItems": len,
        "description": description,
    })
}

fn measured(description: &str) -> Value {
    json!({
        "type": "object",
        "description": description,
        "properties": {
            "value": number("The measurement (SI units, rad or m)"),
            "sigma": number("Its one-sigma standard deviation (same unit, > 0)"),
        },
        "required": ["value", "sigma"],
    })
}

fn observation_schema() -> Value {
    json!({
        "$schema": JSON_SCHEMA_DIALECT,
        "title": "tiltfuse.Observation",
        "description":
            "Everything one camera reports about one processed frame (decoded and validated)",
        "type": "object",
        "properties": {
            "camera": string("Camera that produced it"),
            "seq": { "type": "integer", "minimum": 0, "description": "Per-camera sequence number" },
            "t_capture": integer("Capture time of the frame (ns since the Unix epoch)"),
            "cam_position": number_array(3, "Nominal camera centre at capture time (world NED, m)"),
            "world_from_cam":
                number_array(4, "Nominal world_from_cam unit quaternion [w, x, y, z]"),
            "detections": {
                "type": "array",
                "description": "Detections in this frame (possibly none)",
                "items": {
                    "type": "object",
                    "properties": {
                        "az": measured("Azimuth in the camera frame (rad)"),
                        "el": measured("Elevation in the camera frame (rad)"),
                        "range": measured("Range (m); absent when not measured"),
                        "roll": measured("Image roll (rad, pi-periodic); absent when not measured"),
                        "pitch": measured("Image pitch (rad); absent when not measured"),
                        "confidence": {
                            "type": "number",
                            "minimum": 0,
                            "maximum": 1,
                            "description": "Detector confidence",
                        },
                    },
                    "required": ["az", "el", "confidence"],
                },
            },
        },
        "required": ["camera", "seq", "t_capture", "cam_position", "world_from_cam", "detections"],
    })
}

fn track_schema() -> Value {
    json!({
        "$schema": JSON_SCHEMA_DIALECT,
        "title": "tiltfuse.TrackEstimate",
        "description": concat!(
            "Fused target state, its covariance and the prediction tau ahead ",
            "(non-finite numbers appear as null)",
        ),
        "type": "object",
        "properties": {
            "t_ns": integer(
                "Time of the estimate: capture time of the last applied observation (ns)",
            ),
            "state": number_array(9, "Target state [p, v, a] in world NED (m, m/s, m/s^2)"),
            "covariance": number_array(81, "Covariance of state, row-major 9x9"),
            "pred_t_ns": integer("Time the prediction refers to (t_ns + tau, ns)"),
            "pred_position": number_array(3, "Predicted position at pred_t_ns (world NED, m)"),
            "pred_covariance":
                number_array(9, "Covariance of the predicted position, row-major 3x3"),
        },
        "required": [
            "t_ns", "state", "covariance", "pred_t_ns", "pred_position", "pred_covariance",
        ],
    })
}

fn status_schema() -> Value {
    json!({
        "$schema": JSON_SCHEMA_DIALECT,
        "title": "tiltfuse.Status",
        "description": concat!(
            "Periodic fusion-center status; free-form object ",
            "(a non-object status is wrapped as {\"value\": ...})",
        ),
        "type": "object",
        "properties": {
            "value": { "description": "The status, when it was not an object" },
        },
        "additionalProperties": true,
    })
}

fn gate_schema() -> Value {
    json!({
        "$schema": JSON_SCHEMA_DIALECT,
        "title": "tiltfuse.GateRecord",
        "description": "A gate decision on one observation",
        "type": "object",
        "properties": {
            "camera": string("Camera whose observation was gated"),
            "seq": {
                "type": "integer",
                "minimum": 0,
                "description": "Its per-camera sequence number",
            },
            "t_capture_ns": integer("Its capture time (ns since the Unix epoch)"),
            "outcome": string("The decision"),
            "d2": {
                "type": "number",
                "minimum": 0,
                "description": concat!(
                    "Mahalanobis distance^2 of the innovation; ",
                    "absent when none was computed",
                ),
            },
        },
        "required": ["camera", "seq", "t_capture_ns", "outcome"],
    })
}

fn impairment_schema() -> Value {
    json!({
        "$schema": JSON_SCHEMA_DIALECT,
        "title": "tiltfuse.Impairment",
        "description": concat!(
            "A network impairment the harness injected; free-form object ",
            "(a non-object event is wrapped as {\"value\": ...})",
        ),
        "type": "object",
        "properties": {
            "value": { "description": "The event, when it was not an object" },
        },
        "additionalProperties": true,
    })
}

fn time_schema(title: &str, description: &str) -> Value {
    let sec = if title == "time" {
        json!({ "type": "integer", "minimum": 0 })
    } else {
        json!({ "type": "integer" })
    };
    json!({
        "type": "object",
        "title": title,
        "description": description,
        "properties": {
            "sec": sec,
            "nsec": { "type": "integer", "minimum": 0, "maximum": 999_999_999 },
        },
    })
}

fn vector3_schema(description: &str) -> Value {
    json!({
        "title": "foxglove.Vector3",
        "description": description,
        "type": "object",
        "properties": {
            "x": number("x coordinate length"),
            "y": number("y coordinate length"),
            "z": number("z coordinate length"),
        },
        "required": ["x", "y", "z"],
    })
}

fn color_schema(description: &str) -> Value {
    json!({
        "title": "foxglove.Color",
        "description": description,
        "type": "object",
        "properties": {
            "r": number("Red value between 0 and 1"),
            "g": number("Green value between 0 and 1"),
            "b": number("Blue value between 0 and 1"),
            "a": number("Alpha value between 0 and 1"),
        },
        "required": ["r", "g", "b", "a"],
    })
}

fn pose_schema(description: &str) -> Value {
    json!({
        "title": "foxglove.Pose",
        "description": description,
        "type": "object",
        "properties": {
            "position": vector3_schema("Point denoting position in 3D space"),
            "orientation": {
                "title": "foxglove.Quaternion",
                "description": "Quaternion denoting orientation in 3D space",
                "type": "object",
                "properties": {
                    "x": number("x value"),
                    "y": number("y value"),
                    "z": number("z value"),
                    "w": number("w value"),
                },
                "required": ["x", "y", "z", "w"],
            },
        },
        "required": ["position", "orientation"],
    })
}

fn primitive_schema(title: &str, description: &str, shape: &str) -> Value {
    json!({
        "title": title,
        "description": description,
        "type": "object",
        "properties": {
            "pose": pose_schema(&format!(
                "Position of the center of the {shape} and orientation of the {shape}"
            )),
            "size": vector3_schema(&format!("Size of the {shape} along each axis")),
            "color": color_schema(&format!("Color of the {shape}")),
        },
        "required": ["pose", "size", "color"],
    })
}

fn unused_array(description: &str) -> Value {
    json!({
        "type": "array",
        "description": format!("{description} (always empty in tiltfuse recordings)"),
    })
}

/// The subset of Foxglove's `foxglove.SceneUpdate` JSON Schema this recorder uses (field names
/// and nesting as in foxglove-sdk `schemas/jsonschema/SceneUpdate.json`).
fn scene_update_schema() -> Value {
    json!({
        "$schema": JSON_SCHEMA_DIALECT,
        "title": "foxglove.SceneUpdate",
        "description": "An update to the entities displayed in a 3D scene",
        "type": "object",
        "properties": {
            "deletions": {
                "type": "array",
                "description": "Scene entities to delete",
                "items": {
                    "title": "foxglove.SceneEntityDeletion",
                    "description": "Command to remove previously published entities",
                    "type": "object",
                    "properties": {
                        "timestamp": time_schema("time", concat!(
                            "Timestamp of the deletion. Only matching entities earlier than ",
                            "this timestamp will be deleted.",
                        )),
                        "type": {
                            "title": "foxglove.SceneEntityDeletionType",
                            "description": "Type of deletion action to perform",
                            "oneOf": [
                                {
                                    "title": "MATCHING_ID",
                                    "const": 0,
                                    "description": concat!(
                                        "Delete the existing entity on the same topic ",
                                        "that has the provided `id`",
                                    ),
                                },
                                {
                                    "title": "ALL",
                                    "const": 1,
                                    "description":
                                        "Delete all existing entities on the same topic",
                                },
                            ],
                        },
                        "id": string("Identifier which must match if `type` is `MATCHING_ID`."),
                    },
                    "required": ["timestamp", "type", "id"],
                },
            },
            "entities": {
                "type": "array",
                "description": "Scene entities to add or replace",
                "items": {
                    "title": "foxglove.SceneEntity",
                    "description": concat!(
                        "A visual element in a 3D scene. An entity may be composed of ",
                        "multiple primitives which all share the same frame of reference.",
                    ),
                    "type": "object",
                    "properties": {
                        "timestamp": time_schema("time", "Timestamp of the entity"),
                        "frame_id": string("Frame of reference"),
                        "id": string(concat!(
                            "Identifier for the entity. A entity will replace any prior ",
                            "entity on the same topic with the same `id`.",
                        )),
                        "lifetime": time_schema("duration", concat!(
                            "Length of time (relative to `timestamp`) after which the entity ",
                            "should be automatically removed. Zero value indicates the entity ",
                            "should remain visible until it is replaced or deleted.",
                        )),
                        "frame_locked": {
                            "type": "boolean",
                            "description": concat!(
                                "Whether the entity should keep its location in the fixed ",
                                "frame (false) or follow the frame specified in `frame_id` ",
                                "as it moves relative to the fixed frame (true)",
                            ),
                        },
                        "metadata": {
                            "type": "array",
                            "description": concat!(
                                "Additional user-provided metadata associated with the ",
                                "entity. Keys must be unique.",
                            ),
                            "items": {
                                "title": "foxglove.KeyValuePair",
                                "description": "A key with its associated value",
                                "type": "object",
                                "properties": { "key": string("Key"), "value": string("Value") },
                                "required": ["key", "value"],
                            },
                        },
                        "arrows": unused_array("Arrow primitives"),
                        "cubes": {
                            "type": "array",
                            "description": "Cube primitives",
                            "items": primitive_schema(
                                "foxglove.CubePrimitive",
                                "A primitive representing a cube or rectangular prism",
                                "cube",
                            ),
                        },
                        "spheres": {
                            "type": "array",
                            "description": "Sphere primitives",
                            "items": primitive_schema(
                                "foxglove.SpherePrimitive",
                                "A primitive representing a sphere or ellipsoid",
                                "sphere",
                            ),
                        },
                        "cylinders": unused_array("Cylinder primitives"),
                        "lines": unused_array("Line primitives"),
                        "triangles": unused_array("Triangle list primitives"),
                        "texts": unused_array("Text primitives"),
                        "models": unused_array("Model primitives"),
                    },
                    "required": [
                        "timestamp", "frame_id", "id", "lifetime", "frame_locked", "metadata",
                        "arrows", "cubes", "spheres", "cylinders", "lines", "triangles",
                        "texts", "models",
                    ],
                },
            },
        },
        "required": ["deletions", "entities"],
    })
}

// ---------------------------------------------------------------------------------------------
// Scene messages
// ---------------------------------------------------------------------------------------------

fn foxglove_time(ns: u64) -> Value {
    json!({ "sec": ns / 1_000_000_000, "nsec": ns % 1_000_000_000 })
}

/// A sphere or cube primitive at `p` with identity orientation.
fn primitive(p: [f64; 3], size: f64, rgba: [f64; 4]) -> Value {
    json!({
        "pose": {
            "position": { "x": p[0], "y": p[1], "z": p[2] },
            "orientation": { "x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0 },
        },
        "size": { "x": size, "y": size, "z": size },
        "color": { "r": rgba[0], "g": rgba[1], "b": rgba[2], "a": rgba[3] },
    })
}

fn entity(
    timestamp: &Value,
    id: &str,
    spheres: Vec<Value>,
    cubes: Vec<Value>,
    metadata: Vec<Value>,
) -> Value {
    json!({
        "timestamp": timestamp,
        "frame_id": SCENE_FRAME,
        "id": id,
        "lifetime": { "sec": 0, "nsec": 0 },
        "frame_locked": false,
        "metadata": metadata,
        "arrows": [],
        "cubes": cubes,
        "spheres": spheres,
        "cylinders": [],
        "lines": [],
        "triangles": [],
        "texts": [],
        "models": [],
    })
}

fn scene_update(
    log_time_ns: u64,
    target: [f64; 3],
    prediction: [f64; 3],
    cameras: &[(String, [f64; 3])],
) -> Value {
    const RED: [f64; 4] = [1.0, 0.0, 0.0, 1.0];
    const ORANGE_HALF: [f64; 4] = [1.0, 0.55, 0.0, 0.5];
    const BLUE: [f64; 4] = [0.2, 0.4, 1.0, 1.0];
    let ts = foxglove_time(log_time_ns);
    let finite = |p: &[f64; 3]| p.iter().all(|c| c.is_finite());
    let mut entities = Vec::new();
    let mut deletions = Vec::new();
    let mut add = |id: String, p: &[f64; 3], make: &dyn Fn(&Value, &str) -> Value| {
        if finite(p) {
            entities.push(make(&ts, &id));
        } else {
            deletions.push(json!({ "timestamp": ts, "type": 0, "id": id }));
        }
    };
    add("target".to_string(), &target, &|ts, id| {
        entity(
            ts,
            id,
            vec![primitive(target, TARGET_SPHERE_M, RED)],
            vec![],
            vec![],
        )
    });
    add("prediction".to_string(), &prediction, &|ts, id| {
        entity(
            ts,
            id,
            vec![primitive(prediction, PREDICTION_SPHERE_M, ORANGE_HALF)],
            vec![],
            vec![],
        )
    });
    for (name, position) in cameras {
        add(format!("camera/{name}"), position, &|ts, id| {
            entity(
                ts,
                id,
                vec![],
                vec![primitive(*position, CAMERA_CUBE_M, BLUE)],
                vec![json!({ "key": "camera", "value": name })],
            )
        });
    }
    json!({ "deletions": deletions, "entities": entities })
}

// ---------------------------------------------------------------------------------------------
// Reading
// ---------------------------------------------------------------------------------------------

/// What a recording holds, read back in file order (= arrival order).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Recording {
    /// (log_time_ns, key expression, raw payload) of every received observation sample.
    pub observations: Vec<(u64, String, Vec<u8>)>,
    /// Recorded tracks, decoded from `/tiltfuse/track_raw`.
    pub tracks: Vec<(u64, TrackEstimate)>,
    /// Number of messages per topic.
    pub counts: BTreeMap<String, u64>,
    /// True when the file ended early (no footer, e.g. after kill -9); what was read up to the
    /// last complete chunk is kept.
    pub truncated: bool,
    /// Why reading stopped before the end of a well-formed file (the MCAP reader's error),
    /// when `truncated` is set.
    pub stop_reason: Option<String>,
}

/// Whether a reader error means "the file stops here" (truncated or damaged tail) rather than
/// a failure to read the file at all.
fn is_io_failure(err: &McapError) -> bool {
    matches!(err, McapError::Io(e) if e.kind() != std::io::ErrorKind::UnexpectedEof)
}

/// Reads a recording; a file cut off mid-way (process killed) yields everything up to the last
/// complete chunk with `truncated = true`, never a panic. A file that does not start with the
/// MCAP magic is [`RecordError::NotMcap`]; a file shorter than the magic but matching it so far
/// is an empty, truncated recording. Each chunk's CRC is checked before any of its messages is
/// used, and anything after the first damaged or incomplete record is ignored (and reported
/// through `truncated` and `stop_reason`).
pub fn read_recording(path: &Path) -> Result<Recording, RecordError> {
    let file = File::open(path).map_err(|e| io_error(path, e))?;
    let mut source = BufReader::new(file);
    let mut head = Vec::with_capacity(mcap::MAGIC.len());
    (&mut source)
        .take(mcap::MAGIC.len() as u64)
        .read_to_end(&mut head)
        .map_err(|e| io_error(path, e))?;
    let mut recording = Recording::default();
    if head.as_slice() != mcap::MAGIC {
        if mcap::MAGIC.starts_with(&head) {
            recording.truncated = true;
            recording.stop_reason = Some("file ends inside the MCAP magic".to_string());
            return Ok(recording);
        }
        return Err(RecordError::NotMcap {
            path: path.to_path_buf(),
        });
    }
    let options = LinearReaderOptions::default()
        .with_prevalidate_chunk_crcs(true)
        .with_record_length_limit(READ_RECORD_LIMIT);
    let reader = mcap::io::MessageReader::new_with_options(head.as_slice().chain(source), options);
    for item in reader {
        let message = match item {
            Ok(message) => message,
            Err(err) if is_io_failure(&err) => return Err(mcap_error(path, err)),
            Err(err) => {
                recording.truncated = true;
                recording.stop_reason = Some(err.to_string());
                break;
            }
        };
        let topic = message.channel.topic.as_str();
        *recording.counts.entry(topic.to_string()).or_insert(0) += 1;
        let decode_error = |reason: String| RecordError::Decode {
            path: path.to_path_buf(),
            topic: topic.to_string(),
            log_time_ns: message.log_time,
            reason,
        };
        match topic {
            TOPIC_OBS_RAW => {
                let channel = &message.channel;
                if channel.message_encoding == KEYED_RAW_ENCODING {
                    let (key, raw) = split_keyed_envelope(&message.data)
                        .ok_or_else(|| decode_error("malformed keyed envelope".to_string()))?;
                    recording.observations.push((message.log_time, key, raw));
                } else {
                    let key = channel.metadata.get(META_KEY).cloned().ok_or_else(|| {
                        decode_error(format!(
                            "channel {} has no `{META_KEY}` metadata",
                            channel.id
                        ))
                    })?;
                    recording
                        .observations
                        .push((message.log_time, key, message.data.to_vec()));
                }
            }
            TOPIC_TRACK_RAW => {
                let track = decode_track(&message.data).map_err(|e| decode_error(e.to_string()))?;
                recording.tracks.push((message.log_time, track));
            }
            _ => {}
        }
    }
    Ok(recording)
}

#[cfg(test)]
mod tests {
    use super::*;
    use protocol::wire::decode_observation;
    use protocol::{CameraId, CaptureTime, Detection, Measured, Seq};
    use std::sync::atomic::{AtomicU64, Ordering};

    /// A fresh path under the system temp dir, removed on drop.
    struct TempPath(PathBuf);

    impl TempPath {
        fn new(name: &str) -> Self {
            static COUNTER: AtomicU64 = AtomicU64::new(0);
            let n = COUNTER.fetch_add(1, Ordering::Relaxed);
            let file = format!("tiltfuse-record-{}-{n}-{name}", std::process::id());
            Self(std::env::temp_dir().join(file))
        }
    }

    impl Drop for TempPath {
        fn drop(&mut self) {
            let _ = std::fs::remove_file(&self.0);
        }
    }

    const T0: u64 = 1_700_000_000_000_000_000;

    fn observation(camera: &str, seq: u64) -> Observation {
        Observation {
            camera: CameraId::new(camera),
            seq: Seq(seq),
            t_capture: CaptureTime(T0 as i64 + seq as i64 * 10_000_000),
            cam_position: [1.0, 2.0, -1.5],
            world_from_cam: [1.0, 0.0, 0.0, 0.0],
            detections: vec![Detection {
                az: Measured::new(0.1 + seq as f64 * 1e-4, 0.001),
                el: Measured::new(-0.05, 0.001),
                range: Some(Measured::new(80.0, 2.0)),
                roll: None,
                pitch: Some(Measured::new(0.1, 0.03)),
                confidence: 0.9,
            }],
        }
    }

    fn track(i: u64) -> TrackEstimate {
        let x = i as f64;
        TrackEstimate {
            t_ns: T0 as i64 + i as i64,
            state: [x, 2.0, -30.0, 1.0, 0.5, 0.0, 0.0, 0.0, 0.1],
            covariance: (0..81).map(|k| k as f64 * 1e-3 + x).collect(),
            pred_t_ns: T0 as i64 + i as i64 + 200_000_000,
            pred_position: [x + 0.2, 2.1, -30.0],
            pred_covariance: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, f64::NAN],
        }
    }

    fn tracks_bitwise_equal(a: &TrackEstimate, b: &TrackEstimate) -> bool {
        encode(a) == encode(b)
    }

    #[test]
    fn round_trip_of_every_channel() {
        let tmp = TempPath::new("round-trip.mcap");
        let mut rec = Recorder::create(&tmp.0).unwrap();
        let mut written_obs = Vec::new();
        let mut written_tracks = Vec::new();
        for i in 0..50u64 {
            let camera = if i % 2 == 0 { "cam1" } else { "cam2" };
            let key = format!("tiltfuse/obs/{camera}");
            let obs = observation(camera, i);
            let raw = encode(&obs);
            rec.observation(T0 + i * 1000, &key, &raw, Some(&obs))
                .unwrap();
            written_obs.push((T0 + i * 1000, key, raw));
            if i % 5 == 0 {
                let t = track(i);
                rec.track(T0 + i * 1000 + 1, &t).unwrap();
                written_tracks.push((T0 + i * 1000 + 1, t));
                let g = GateRecord {
                    camera: camera.to_string(),
                    seq: i,
                    t_capture_ns: T0 as i64,
                    outcome: "accepted".to_string(),
                    d2: (i % 10 == 0).then_some(1.5),
                };
                rec.gate(T0 + i * 1000 + 2, &g).unwrap();
            }
        }
        // A payload that does not decode is still recorded exactly, without a decoded twin.
        let garbage = vec![0xff, 0x00, 0x13];
        rec.observation(T0 + 99_000, "tiltfuse/obs/cam9", &garbage, None)
            .unwrap();
        written_obs.push((T0 + 99_000, "tiltfuse/obs/cam9".to_string(), garbage));
        rec.status(T0 + 100_000, &json!({ "applied": 50, "rejected": 0 }))
            .unwrap();
        rec.status(T0 + 100_001, &json!(42)).unwrap();
        rec.impairment(T0 + 100_002, &json!({ "kind": "drop", "camera": "cam1" }))
            .unwrap();
        let cams = vec![
            ("cam1".to_string(), [0.0, 0.0, -2.0]),
            ("cam2".to_string(), [50.0, 0.0, -2.0]),
        ];
        rec.scene(T0 + 100_003, [10.0, 5.0, -30.0], [10.5, 5.0, -30.0], &cams)
            .unwrap();
        rec.scene(T0 + 100_004, [f64::NAN, 0.0, 0.0], [1.0, 1.0, 1.0], &cams)
            .unwrap();
        rec.finish().unwrap();

        let back = read_recording(&tmp.0).unwrap();
        assert!(!back.truncated, "{:?}", back.stop_reason);
        assert_eq!(back.observations, written_obs);
        assert_eq!(back.tracks.len(), written_tracks.len());
        for ((ta, a), (tb, b)) in back.tracks.iter().zip(&written_tracks) {
            assert_eq!(ta, tb);
            assert!(tracks_bitwise_equal(a, b));
        }
        for (_, _, raw) in &back.observations[..50] {
            decode_observation(raw).unwrap();
        }
        let count = |topic: &str| back.counts.get(topic).copied().unwrap_or(0);
        assert_eq!(count(TOPIC_OBS_RAW), 51);
        assert_eq!(count(TOPIC_OBS), 50);
        assert_eq!(count(TOPIC_TRACK), 10);
        assert_eq!(count(TOPIC_TRACK_RAW), 10);
        assert_eq!(count(TOPIC_GATE), 10);
        assert_eq!(count(TOPIC_STATUS), 2);
        assert_eq!(count(TOPIC_IMPAIRMENT), 1);
        assert_eq!(count(TOPIC_SCENE), 2);
        assert_eq!(back.counts.len(), 8);

        // The JSON channels carry what their schemas describe.
        let bytes = std::fs::read(&tmp.0).unwrap();
        let mut schemas = BTreeMap::new();
        let mut messages: BTreeMap<String, Vec<Value>> = BTreeMap::new();
        for m in mcap::MessageStream::new(&bytes).unwrap() {
            let m = m.unwrap();
            if m.channel.message_encoding != "json" {
                continue;
            }
            let schema = m.channel.schema.as_ref().unwrap();
            assert_eq!(schema.encoding, "jsonschema");
            let schema: Value = serde_json::from_slice(&schema.data).unwrap();
            assert_eq!(schema["type"], "object");
            assert!(schema["properties"].is_object());
            schemas.insert(m.channel.topic.clone(), schema);
            let value: Value = serde_json::from_slice(&m.data).unwrap();
            messages
                .entry(m.channel.topic.clone())
                .or_default()
                .push(value);
        }
        assert_eq!(schemas[TOPIC_SCENE]["title"], "foxglove.SceneUpdate");
        let scene = &messages[TOPIC_SCENE][0];
        let entities = scene["entities"].as_array().unwrap();
        assert_eq!(entities.len(), 4);
        assert_eq!(entities[0]["id"], "target");
        assert_eq!(entities[0]["frame_id"], "world");
        assert_eq!(entities[0]["spheres"][0]["color"]["r"], 1.0);
        assert_eq!(entities[0]["spheres"][0]["pose"]["position"]["z"], -30.0);
        assert_eq!(entities[1]["spheres"][0]["color"]["a"], 0.5);
        assert_eq!(entities[2]["id"], "camera/cam1");
        assert_eq!(entities[3]["cubes"][0]["pose"]["position"]["x"], 50.0);
        assert_eq!(entities[0]["timestamp"]["sec"], T0 / 1_000_000_000);
        let second = &messages[TOPIC_SCENE][1];
        assert_eq!(second["entities"].as_array().unwrap().len(), 3);
        assert_eq!(second["deletions"][0]["id"], "target");
        // Absent options are omitted, present ones kept.
        let obs0 = &messages[TOPIC_OBS][0];
        assert_eq!(obs0["camera"], "cam1");
        assert!(obs0["detections"][0].get("roll").is_none());
        assert_eq!(obs0["detections"][0]["range"]["value"], 80.0);
        let gates = &messages[TOPIC_GATE];
        assert_eq!(gates[0]["d2"], 1.5);
        assert!(gates[1].get("d2").is_none());
        let g: GateRecord = serde_json::from_value(gates[1].clone()).unwrap();
        assert_eq!(g.d2, None);
        assert_eq!(messages[TOPIC_STATUS][1], json!({ "value": 42 }));
        assert_eq!(messages[TOPIC_TRACK][0]["pred_covariance"][8], Value::Null);

        // And the file has a proper summary (Foxglove seeks through it).
        let summary = mcap::Summary::read(&bytes).unwrap().unwrap();
        assert_eq!(
            summary.stats.unwrap().message_count,
            51 + 50 + 10 + 10 + 10 + 2 + 1 + 2
        );
        assert!(summary
            .chunk_indexes
            .iter()
            .all(|c| c.compression == "zstd"));
    }

    #[test]
    fn truncated_file_yields_a_prefix() {
        let full = TempPath::new("full.mcap");
        let cut = TempPath::new("cut.mcap");
        let mut rec = Recorder::create(&full.0).unwrap();
        let mut written = Vec::new();
        for i in 0..2000u64 {
            let obs = observation("cam1", i);
            let raw = encode(&obs);
            rec.observation(T0 + i * 10_000_000, "tiltfuse/obs/cam1", &raw, Some(&obs))
                .unwrap();
            written.push((T0 + i * 10_000_000, "tiltfuse/obs/cam1".to_string(), raw));
            if i % 100 == 99 {
                rec.flush_chunk().unwrap();
            }
        }
        rec.finish().unwrap();
        let bytes = std::fs::read(&full.0).unwrap();
        std::fs::write(&cut.0, &bytes[..bytes.len() * 6 / 10]).unwrap();

        let back = read_recording(&cut.0).unwrap();
        assert!(back.truncated);
        assert!(back.stop_reason.is_some());
        let n = back.observations.len();
        assert!(n > 0 && n < written.len(), "{n} observations");
        assert_eq!(back.observations[..], written[..n]);
        assert_eq!(back.counts[TOPIC_OBS_RAW], n as u64);

        // Every cut point reads without panicking and yields a prefix.
        for len in (0..bytes.len()).step_by(997) {
            std::fs::write(&cut.0, &bytes[..len]).unwrap();
            let back = read_recording(&cut.0).unwrap();
            assert!(back.truncated, "cut at {len}");
            let n = back.observations.len();
            assert_eq!(back.observations[..], written[..n], "cut at {len}");
        }
    }

    #[test]
    fn completed_chunks_reach_the_file_while_recording() {
        let tmp = TempPath::new("live.mcap");
        let policy = ChunkPolicy {
            target_bytes: 64 * 1024,
            max_age: Duration::ZERO,
        };
        let mut rec = Recorder::create_with(&tmp.0, policy).unwrap();
        let empty = read_recording(&tmp.0).unwrap();
        assert!(empty.truncated);
        assert!(empty.observations.is_empty());
        let raw = encode(&observation("cam1", 1));
        rec.observation(T0, "tiltfuse/obs/cam1", &raw, None)
            .unwrap();
        rec.track(T0 + 1, &track(1)).unwrap();
        // The recorder is still open (as if killed now): both messages are on disk.
        let live = read_recording(&tmp.0).unwrap();
        assert!(live.truncated);
        assert_eq!(
            live.observations,
            vec![(T0, "tiltfuse/obs/cam1".to_string(), raw)]
        );
        assert_eq!(live.tracks.len(), 1);
        // Dropping without finish does not panic and still leaves a readable file.
        drop(rec);
        let after = read_recording(&tmp.0).unwrap();
        assert_eq!(after.observations.len(), 1);
    }

    #[test]
    fn many_keys_overflow_into_the_keyed_channel() {
        let tmp = TempPath::new("keys.mcap");
        let mut rec = Recorder::create(&tmp.0).unwrap();
        let mut written = Vec::new();
        for i in 0..(MAX_KEY_CHANNELS as u64 + 5) {
            let key = format!("tiltfuse/obs/c{i}");
            let raw = vec![1, i as u8, (i >> 8) as u8];
            rec.observation(T0 + i, &key, &raw, None).unwrap();
            written.push((T0 + i, key, raw));
        }
        rec.observation(T0 + 10_000, "tiltfuse/obs/c3", &[7], None)
            .unwrap();
        written.push((T0 + 10_000, "tiltfuse/obs/c3".to_string(), vec![7]));
        rec.finish().unwrap();
        let back = read_recording(&tmp.0).unwrap();
        assert!(!back.truncated);
        assert_eq!(back.observations, written);
    }

    #[test]
    fn non_mcap_files_are_errors() {
        let tmp = TempPath::new("not.mcap");
        std::fs::write(&tmp.0, b"time,camera,seq\n1,cam1,2\n").unwrap();
        let err = read_recording(&tmp.0).unwrap_err();
        assert!(matches!(err, RecordError::NotMcap { .. }), "{err}");
        assert!(err.to_string().contains("not.mcap"), "{err}");
        // Right magic, garbage after it: whatever reads cleanly, flagged as damaged.
        let mut bytes = mcap::MAGIC.to_vec();
        bytes.extend_from_slice(&[0x55; 300]);
        std::fs::write(&tmp.0, &bytes).unwrap();
        let back = read_recording(&tmp.0).unwrap();
        assert!(back.truncated);
        assert!(back.observations.is_empty());
        let missing = read_recording(Path::new("/nonexistent/dir/x.mcap")).unwrap_err();
        assert!(matches!(missing, RecordError::Io { .. }));
        assert!(missing.to_string().contains("/nonexistent/dir/x.mcap"));
        let unwritable = Recorder::create(Path::new("/nonexistent/dir/y.mcap")).unwrap_err();
        assert!(unwritable.to_string().contains("y.mcap"), "{unwritable}");
    }
}
