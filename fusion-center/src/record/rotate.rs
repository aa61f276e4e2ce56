//! Rotated recordings: one long recording as a numbered series of MCAP files.
//!
//! The MCAP writer keeps an index entry per chunk (with a message-index offset per channel in
//! it) in memory until the file is finished, for the file's summary; at 100 cameras that grew
//! by ~3.5 MiB/min. A [`RotatingRecorder`] finishes its file (summary, footer, sync) once the
//! file has been open for a set time or reached a set size ([`RotateAt`]), drops the writer
//! with its indexes, and only then opens the next file, so the indexes held are at most one
//! file's.
//!
//! Naming ([`part_path`]): `--record fusion.mcap` writes `fusion-0000.mcap`, `fusion-0001.mcap`,
//! … (the number before the extension, zero-padded to 4 digits and wider past 9999). Without
//! rotation the file is the `--record` path itself, as before.
//!
//! Every file is a complete MCAP that is readable on its own: the header, all schemas and
//! fixed channels, then a [`TOPIC_PART`] message ([`PartInfo`]: which recording, which part,
//! how many messages came before it) and, from the second file on, a copy of the
//! configuration recorded on [`TOPIC_CONFIG`] (with the snapshot the fusion center started
//! from, if any), so `fusion-center replay --mcap` accepts any one file.
//!
//! No message is lost or doubled at a boundary: every message goes to exactly one file, in
//! order. A new file starts only before a raw observation, a status or an explicit chunk flush
//! — where the service loop is between two samples — so a sample's verdict, gate decision,
//! scene and track stay in the file of its raw payload.
//!
//! [`read_recording_set`] reads several files as one recording. It orders them by the part
//! number recorded in each (not by the order given, nor by file name, which sorts wrongly past
//! part 9999), and refuses — naming the files — a set that mixes recordings, repeats a part,
//! lacks a part in between, or has a part before the last that ends early or holds fewer
//! messages than the next part says came before it. A set may start after part 0 (the
//! earlier files were deleted); the [`Recording::part`] of the result says where it starts.

use super::{
    read_recording, ChunkPolicy, FileSummary, GateRecord, RecordError, Recorder, Recording,
    RejectedRecord, TOPIC_CONFIG, TOPIC_PART,
};
use protocol::{Observation, TrackEstimate, TrackList};
use serde::{Deserialize, Serialize};
use serde_json::{json, Value};
use std::path::{Path, PathBuf};
use std::str::FromStr;
use std::time::{Duration, Instant};

/// When a rotating recording finishes its file and starts the next one.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RotateAt {
    /// Once the file has been open this long (the recorder's clock, by default the monotonic
    /// wall clock; see [`RotatingRecorder::with_clock`]).
    Every(Duration),
    /// Once this many bytes have been written to the file. The size is checked between
    /// samples, on what is already written, so the finished file is larger by at most about
    /// one chunk (≤ [`ChunkPolicy::target_bytes`] before compression) plus its summary (which
    /// repeats the schemas, about 19 KB, and holds one index entry per chunk). Every file
    /// holds at least one sample, however small the size.
    Size(u64),
}

/// The accepted forms of a [`RotateAt`], for error messages and help texts.
pub const ROTATE_FORMS: &str = "a time (`30s`, `10m`, `1h`: seconds, minutes, hours) or a size \
     (`500MB`, `256MiB`, `1GiB`: units B, KB, MB, GB, KiB, MiB, GiB), a whole number above 0";

/// A `--record-rotate` value that is not one of the [`ROTATE_FORMS`].
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("`{input}` is not a rotation boundary: give {ROTATE_FORMS}")]
pub struct ParseRotateError {
    /// The value given.
    pub input: String,
}

impl FromStr for RotateAt {
    type Err = ParseRotateError;

    /// Parses `30s`, `10m`, `1h` (time; lower-case units) or `500MB`, `256MiB`, `1GiB`, `4096B`
    /// (size; units in any case). The number is a whole number above 0; spaces around it and
    /// between number and unit are allowed.
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let error = || ParseRotateError {
            input: s.to_string(),
        };
        let text = s.trim();
        let digits = text
            .find(|c: char| !c.is_ascii_digit())
            .unwrap_or(text.len());
        let (number, unit) = text.split_at(digits);
        let n: u64 = number.parse().map_err(|_| error())?;
        if n == 0 {
            return Err(error());
        }
        let unit = unit.trim();
        let seconds = match unit {
            "s" => Some(1),
            "m" => Some(60),
            "h" => Some(3600),
            _ => None,
        };
        if let Some(factor) = seconds {
            let secs = n.checked_mul(factor).ok_or_else(error)?;
            return Ok(Self::Every(Duration::from_secs(secs)));
        }
        let factor: u64 = match unit.to_ascii_lowercase().as_str() {
            "b" => 1,
            "kb" => 1000,
            "mb" => 1000 * 1000,
            "gb" => 1000 * 1000 * 1000,
            "kib" => 1 << 10,
            "mib" => 1 << 20,
            "gib" => 1 << 30,
            _ => return Err(error()),
        };
        n.checked_mul(factor).map(Self::Size).ok_or_else(error)
    }
}

impl std::fmt::Display for RotateAt {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Every(d) => write!(f, "{}s", d.as_secs()),
            Self::Size(b) => write!(f, "{b}B"),
        }
    }
}

/// Which file of a rotated recording a file is: the first message of each such file, on
/// [`TOPIC_PART`] (JSON).
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct PartInfo {
    /// Identifies the recording (start time and process id of the recorder): the same in every
    /// file of one recording.
    pub recording: String,
    /// Position of this file in the recording, from 0.
    pub index: u32,
    /// Messages recorded in the earlier files, not counting their part messages and
    /// configuration copies: lets a reader see that nothing between two files is missing.
    pub messages_before: u64,
    /// The file's first [`TOPIC_CONFIG`] message repeats the configuration recorded in an
    /// earlier file (so this file replays on its own); a reader of the whole set skips it.
    pub config_copy: bool,
    /// File name of the previous part (absent in part 0).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub previous: Option<String>,
}

/// JSON Schema of [`PartInfo`].
pub(super) fn part_schema() -> Value {
    json!({
        "title": "tiltfuse.Part",
        "type": "object",
        "properties": {
            "recording": { "type": "string" },
            "index": { "type": "integer", "minimum": 0 },
            "messages_before": { "type": "integer", "minimum": 0 },
            "config_copy": { "type": "boolean" },
            "previous": { "type": "string" }
        },
        "required": ["recording", "index", "messages_before", "config_copy"]
    })
}

/// The file of part `index` of a rotated recording recorded to `base`: the number, 4 digits
/// at least, goes between the file stem and the extension (`fusion.mcap`, 3 →
/// `fusion-0003.mcap`; `rec`, 12 → `rec-0012`).
pub fn part_path(base: &Path, index: u32) -> PathBuf {
    let stem = base
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default();
    let name = match base.extension() {
        Some(ext) => format!("{stem}-{index:04}.{}", ext.to_string_lossy()),
        None => format!("{stem}-{index:04}"),
    };
    base.with_file_name(name)
}

/// Wall time (ns since the Unix epoch) for the part messages; 0 before the epoch.
fn wall_ns() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| u64::try_from(d.as_nanos()).unwrap_or(u64::MAX))
}

/// A [`Recorder`] that, with a [`RotateAt`], writes a numbered series of files (see the
/// [module](self) documentation); without one it writes the one file at the given path, like
/// [`Recorder`]. Its recording methods are [`Recorder`]'s.
pub struct RotatingRecorder {
    base: PathBuf,
    policy: ChunkPolicy,
    rotate: Option<RotateAt>,
    /// The open file; `None` only after a failed rotation.
    file: Option<Recorder>,
    /// Messages of the open file that are not recorded data (part message, configuration copy).
    header_messages: u64,
    /// When the open file was opened (by `clock`).
    opened: Instant,
    clock: Box<dyn Fn() -> Instant + Send>,
    recording: String,
    index: u32,
    /// Recorded messages (without part messages and configuration copies) in finished files.
    messages_before: u64,
    /// The last configuration recorded, with its log time, repeated at the start of each file.
    config: Option<(u64, Value)>,
    /// Log time of the last message written, for the next part message.
    last_log_time: Option<u64>,
    /// The last finished file and what it held.
    last_finished: Option<(PathBuf, FileSummary)>,
}

impl std::fmt::Debug for RotatingRecorder {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("RotatingRecorder")
            .field("base", &self.base)
            .field("rotate", &self.rotate)
            .field("index", &self.index)
            .field("file", &self.file)
            .finish_non_exhaustive()
    }
}

impl RotatingRecorder {
    /// Starts recording to `base` (no rotation) or to its part files (see [`part_path`]),
    /// creating (truncating) the first file now, so errors such as an unwritable folder are
    /// immediate. Files of an earlier recording with the same names beyond the ones written
    /// are left alone; [`read_recording_set`] tells them apart by their recording id.
    pub fn create(
        base: &Path,
        policy: ChunkPolicy,
        rotate: Option<RotateAt>,
    ) -> Result<Self, RecordError> {
        let recording = format!("{:016x}-{}", wall_ns(), std::process::id());
        let mut rec = Self {
            base: base.to_path_buf(),
            policy,
            rotate,
            file: None,
            header_messages: 0,
            opened: Instant::now(),
            clock: Box::new(Instant::now),
            recording,
            index: 0,
            messages_before: 0,
            config: None,
            last_log_time: None,
            last_finished: None,
        };
        rec.open()?;
        Ok(rec)
    }

    /// Uses `clock` instead of [`Instant::now`] for [`RotateAt::Every`] (tests); the open
    /// file's age counts from the clock's current reading.
    pub fn with_clock(mut self, clock: Box<dyn Fn() -> Instant + Send>) -> Self {
        self.opened = clock();
        self.clock = clock;
        self
    }

    /// The file being written.
    pub fn path(&self) -> &Path {
        self.file.as_ref().map_or(&self.base, Recorder::path)
    }

    /// Index of the file being written (0 without rotation).
    pub fn part_index(&self) -> u32 {
        self.index
    }

    /// Chunk indexes the MCAP writer of the open file holds in memory (see
    /// [`Recorder::chunks`]); back to one or two after each rotation.
    pub fn chunks(&self) -> u32 {
        self.file.as_ref().map_or(0, Recorder::chunks)
    }

    /// The last finished file (before the open one) and what it held, once one rotation
    /// happened.
    pub fn last_finished(&self) -> Option<(&Path, FileSummary)> {
        self.last_finished.as_ref().map(|(p, s)| (p.as_path(), *s))
    }

    /// Opens file `self.index` and writes its part message and configuration copy.
    fn open(&mut self) -> Result<(), RecordError> {
        if self.rotate.is_none() {
            self.file = Some(Recorder::create_with(&self.base, self.policy)?);
            return Ok(());
        }
        let path = part_path(&self.base, self.index);
        let mut file = Recorder::create_with(&path, self.policy)?;
        let previous = self.index.checked_sub(1).map(|i| {
            part_path(&self.base, i)
                .file_name()
                .map(|n| n.to_string_lossy().into_owned())
                .unwrap_or_default()
        });
        let info = PartInfo {
            recording: self.recording.clone(),
            index: self.index,
            messages_before: self.messages_before,
            config_copy: self.config.is_some(),
            previous,
        };
        file.part(self.last_log_time.unwrap_or_else(wall_ns), &info)?;
        self.header_messages = 1;
        if let Some((t, config)) = &self.config {
            file.config(*t, config)?;
            self.header_messages += 1;
        }
        file.flush_chunk()?;
        self.opened = (self.clock)();
        self.file = Some(file);
        Ok(())
    }

    /// Finishes the open file and opens the next one if the [`RotateAt`] boundary is reached
    /// and the file holds at least one recorded message. Called by [`Self::observation`],
    /// [`Self::status`] and [`Self::flush_chunk`] before they write.
    pub fn rotate_if_due(&mut self) -> Result<(), RecordError> {
        let (Some(rotate), Some(file)) = (self.rotate, self.file.as_ref()) else {
            return Ok(());
        };
        if file.messages() <= self.header_messages {
            return Ok(());
        }
        let due = match rotate {
            RotateAt::Every(period) => {
                (self.clock)().saturating_duration_since(self.opened) >= period
            }
            RotateAt::Size(bytes) => file.bytes_written() >= bytes,
        };
        if due {
            self.rotate_now()?;
        }
        Ok(())
    }

    /// Finishes the open file (summary, footer, sync; its writer and indexes are dropped) and
    /// then opens the next one, whatever the boundary. Without rotation this does nothing.
    pub fn rotate_now(&mut self) -> Result<(), RecordError> {
        if self.rotate.is_none() {
            return Ok(());
        }
        let file = self.file.take().ok_or_else(|| stopped(&self.base))?;
        let recorded = file.messages().saturating_sub(self.header_messages);
        let path = file.path().to_path_buf();
        let summary = file.finish()?;
        tracing::info!(
            path = %path.display(),
            messages = summary.messages,
            chunks = summary.chunks,
            bytes = summary.bytes,
            "recording file finished; starting the next"
        );
        self.last_finished = Some((path, summary));
        self.messages_before += recorded;
        self.index = self
            .index
            .checked_add(1)
            .ok_or_else(|| RecordError::Parts {
                path: self.base.clone(),
                reason: "too many recording files".to_string(),
            })?;
        self.open()
    }

    /// The open file, noting `log_time_ns` as the last time written.
    fn file(&mut self, log_time_ns: u64) -> Result<&mut Recorder, RecordError> {
        self.last_log_time = Some(log_time_ns);
        self.file.as_mut().ok_or_else(|| stopped(&self.base))
    }

    /// [`Recorder::observation`], after [`Self::rotate_if_due`].
    pub fn observation(
        &mut self,
        log_time_ns: u64,
        key: &str,
        raw: &[u8],
        decoded: Option<&Observation>,
    ) -> Result<(), RecordError> {
        self.rotate_if_due()?;
        self.file(log_time_ns)?
            .observation(log_time_ns, key, raw, decoded)
    }

    /// [`Recorder::accepted`].
    pub fn accepted(&mut self, log_time_ns: u64, obs: &Observation) -> Result<(), RecordError> {
        self.file(log_time_ns)?.accepted(log_time_ns, obs)
    }

    /// [`Recorder::rejected`].
    pub fn rejected(&mut self, log_time_ns: u64, r: &RejectedRecord) -> Result<(), RecordError> {
        self.file(log_time_ns)?.rejected(log_time_ns, r)
    }

    /// [`Recorder::track`].
    pub fn track(&mut self, log_time_ns: u64, track: &TrackEstimate) -> Result<(), RecordError> {
        self.file(log_time_ns)?.track(log_time_ns, track)
    }

    /// [`Recorder::tracks`].
    pub fn tracks(&mut self, log_time_ns: u64, list: &TrackList) -> Result<(), RecordError> {
        self.file(log_time_ns)?.tracks(log_time_ns, list)
    }

    /// [`Recorder::track_scene`].
    pub fn track_scene(&mut self, log_time_ns: u64, list: &TrackList) -> Result<(), RecordError> {
        self.file(log_time_ns)?.track_scene(log_time_ns, list)
    }

    /// [`Recorder::status`], after [`Self::rotate_if_due`].
    pub fn status(&mut self, log_time_ns: u64, status: &Value) -> Result<(), RecordError> {
        self.rotate_if_due()?;
        self.file(log_time_ns)?.status(log_time_ns, status)
    }

    /// [`Recorder::gate`].
    pub fn gate(&mut self, log_time_ns: u64, g: &GateRecord) -> Result<(), RecordError> {
        self.file(log_time_ns)?.gate(log_time_ns, g)
    }

    /// [`Recorder::impairment`].
    pub fn impairment(&mut self, log_time_ns: u64, event: &Value) -> Result<(), RecordError> {
        self.file(log_time_ns)?.impairment(log_time_ns, event)
    }

    /// [`Recorder::config`]; the configuration is also kept and repeated at the start of every
    /// later file.
    pub fn config(&mut self, log_time_ns: u64, config: &Value) -> Result<(), RecordError> {
        self.config = Some((log_time_ns, config.clone()));
        self.file(log_time_ns)?.config(log_time_ns, config)
    }

    /// [`Recorder::scene`].
    pub fn scene(
        &mut self,
        log_time_ns: u64,
        target: [f64; 3],
        prediction: [f64; 3],
        cameras: &[(String, [f64; 3])],
    ) -> Result<(), RecordError> {
        self.file(log_time_ns)?
            .scene(log_time_ns, target, prediction, cameras)
    }

    /// [`Self::rotate_if_due`], then [`Recorder::flush_chunk`]: a periodic tick also rotates a
    /// recording whose input stopped.
    pub fn flush_chunk(&mut self) -> Result<(), RecordError> {
        self.rotate_if_due()?;
        self.file
            .as_mut()
            .ok_or_else(|| stopped(&self.base))?
            .flush_chunk()
    }

    /// Finishes the open file ([`Recorder::finish`]).
    pub fn finish(mut self) -> Result<FileSummary, RecordError> {
        self.file
            .take()
            .ok_or_else(|| stopped(&self.base))?
            .finish()
    }
}

/// The error of a write after a failed rotation.
fn stopped(base: &Path) -> RecordError {
    RecordError::Parts {
        path: base.to_path_buf(),
        reason: "the recording stopped after an earlier error".to_string(),
    }
}

/// A file of a set, read.
struct Part {
    path: PathBuf,
    info: PartInfo,
    recording: Recording,
}

impl Part {
    /// Messages of recorded data in the file (not its part message nor configuration copy).
    fn recorded(&self) -> u64 {
        let all: u64 = self.recording.counts.values().sum();
        all.saturating_sub(1 + u64::from(self.info.config_copy))
    }
}

/// Reads the files of a rotated recording (in any order) as one [`Recording`], in recorded
/// order; see the [module](self) documentation for the checks. One file without a part
/// message (an unrotated recording) is read as [`read_recording`] reads it. The result is what
/// an unrotated recording of the same messages would read as: part messages and
/// configuration copies are left out of [`Recording::counts`], the configuration is the first
/// file's, and [`Recording::truncated`] is the last file's (only the last may end early).
pub fn read_recording_set(paths: &[PathBuf]) -> Result<Recording, RecordError> {
    let Some(first) = paths.first() else {
        return Err(RecordError::Parts {
            path: PathBuf::new(),
            reason: "no recording file given".to_string(),
        });
    };
    let mut parts = Vec::with_capacity(paths.len());
    for path in paths {
        let recording = read_recording(path)?;
        let Some(info) = recording.part.clone() else {
            if paths.len() == 1 {
                return Ok(recording);
            }
            return Err(RecordError::Parts {
                path: path.clone(),
                reason: format!(
                    "not a file of a rotated recording (no {TOPIC_PART} message{}); \
                     replay it on its own",
                    if recording.truncated {
                        ", and it ends early"
                    } else {
                        ""
                    }
                ),
            });
        };
        parts.push(Part {
            path: path.clone(),
            info,
            recording,
        });
    }
    parts.sort_by_key(|p| p.info.index);
    let name = |p: &Part| p.path.display().to_string();
    for pair in parts.windows(2) {
        let (a, b) = (&pair[0], &pair[1]);
        let error = |reason: String| RecordError::Parts {
            path: b.path.clone(),
            reason,
        };
        if b.info.recording != a.info.recording {
            return Err(error(format!(
                "belongs to another recording ({}) than {} ({})",
                b.info.recording,
                name(a),
                a.info.recording
            )));
        }
        if b.info.index == a.info.index {
            return Err(error(format!(
                "is part {} of the recording, and so is {}",
                b.info.index,
                name(a)
            )));
        }
        if b.info.index != a.info.index + 1 {
            let missing = if b.info.index == a.info.index + 2 {
                format!("part {} is", a.info.index + 1)
            } else {
                format!("parts {} to {} are", a.info.index + 1, b.info.index - 1)
            };
            return Err(error(format!(
                "is part {}, and {} missing after {} (part {})",
                b.info.index,
                missing,
                name(a),
                a.info.index
            )));
        }
        if a.recording.truncated {
            return Err(RecordError::Parts {
                path: a.path.clone(),
                reason: format!(
                    "ends early ({}), but part {} follows it",
                    a.recording.stop_reason.as_deref().unwrap_or("no footer"),
                    b.info.index
                ),
            });
        }
        let expected = a.info.messages_before + a.recorded();
        if b.info.messages_before != expected {
            return Err(error(format!(
                "says {} messages came before it, but the parts up to {} hold {expected}",
                b.info.messages_before,
                name(a)
            )));
        }
    }
    let mut parts = parts.into_iter();
    let Some(head) = parts.next() else {
        return Err(RecordError::Parts {
            path: first.clone(),
            reason: "no recording file given".to_string(),
        });
    };
    let mut merged = head.recording;
    strip_part_messages(&mut merged, &head.info);
    for part in parts {
        let mut rec = part.recording;
        strip_part_messages(&mut rec, &part.info);
        merged.observations.append(&mut rec.observations);
        merged.tracks.append(&mut rec.tracks);
        merged.track_lists.append(&mut rec.track_lists);
        if merged.config.is_none() {
            merged.config = rec.config;
        }
        for (topic, n) in rec.counts {
            *merged.counts.entry(topic).or_insert(0) += n;
        }
        merged.truncated = rec.truncated;
        merged.stop_reason = rec.stop_reason;
    }
    merged.counts.retain(|_, n| *n > 0);
    Ok(merged)
}

/// Leaves the part message and the configuration copy out of a part's counts.
fn strip_part_messages(rec: &mut Recording, info: &PartInfo) {
    rec.counts.remove(TOPIC_PART);
    if info.config_copy {
        if let Some(n) = rec.counts.get_mut(TOPIC_CONFIG) {
            *n = n.saturating_sub(1);
        }
    }
}

#[cfg(test)]
mod tests;
