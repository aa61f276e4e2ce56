//! Reading a recording back: every raw observation sample with its key, the recorded tracks,
//! multi-target track lists and configuration, per-topic counts, and how far a truncated file could be read.

use super::*;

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

/// The numeric arrays of a track estimate in the JSON of [`TOPIC_TRACKS`], where a
/// non-finite number was written as `null`.
const ESTIMATE_ARRAYS: [&str; 4] = ["state", "covariance", "pred_position", "pred_covariance"];

/// Decodes a [`TOPIC_TRACKS`] message. JSON has no NaN or infinity, so the list was recorded
/// with `null` for those; they come back as NaN (an infinity's sign is lost).
fn track_list_from_json(data: &[u8]) -> serde_json::Result<TrackList> {
    let mut value: Value = serde_json::from_slice(data)?;
    // (track index, array, element index) of every null, read as 0 first, then set to NaN.
    let mut nulls = Vec::new();
    if let Some(tracks) = value.get_mut("tracks").and_then(Value::as_array_mut) {
        for (i, track) in tracks.iter_mut().enumerate() {
            for (a, name) in ESTIMATE_ARRAYS.iter().enumerate() {
                let pointer = format!("/estimate/{name}");
                let Some(xs) = track.pointer_mut(&pointer).and_then(Value::as_array_mut) else {
                    continue;
                };
                for (j, x) in xs.iter_mut().enumerate().filter(|(_, x)| x.is_null()) {
                    *x = json!(0.0);
                    nulls.push((i, a, j));
                }
            }
        }
    }
    let mut list: TrackList = serde_json::from_value(value)?;
    for (i, a, j) in nulls {
        let e = &mut list.tracks[i].estimate;
        let xs: &mut [f64] = match a {
            0 => &mut e.state,
            1 => &mut e.covariance,
            2 => &mut e.pred_position,
            _ => &mut e.pred_covariance,
        };
        xs[j] = f64::NAN;
    }
    Ok(list)
}

/// What a recording holds, read back in file order (= arrival order).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Recording {
    /// (log_time_ns, key expression, raw payload) of every received observation sample.
    pub observations: Vec<(u64, String, Vec<u8>)>,
    /// Recorded tracks, decoded from `/tiltfuse/track_raw`.
    pub tracks: Vec<(u64, TrackEstimate)>,
    /// Recorded multi-target track lists, decoded from [`TOPIC_TRACKS`] (JSON: a number that
    /// was not finite comes back as NaN).
    pub track_lists: Vec<(u64, TrackList)>,
    /// The recording process's configuration from [`TOPIC_CONFIG`] (the first one), if any.
    pub config: Option<Value>,
    /// Number of messages per topic.
    pub counts: BTreeMap<String, u64>,
    /// True when the file ended early (no footer, e.g. after kill -9); what was read up to the
    /// last complete chunk is kept.
    pub truncated: bool,
    /// Why reading stopped before the end of a well-formed file (the MCAP reader's error),
    /// when `truncated` is set.
    pub stop_reason: Option<String>,
    /// For a file of a rotated recording, which part it is (its [`TOPIC_PART`] message); for
    /// a set read by [`read_recording_set`], the first part's. `None` for an unrotated file.
    pub part: Option<PartInfo>,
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
            TOPIC_CONFIG if recording.config.is_none() => {
                let value: Value = serde_json::from_slice(&message.data)
                    .map_err(|e| decode_error(e.to_string()))?;
                recording.config = Some(value);
            }
            TOPIC_TRACK_RAW => {
                let track = decode_track(&message.data).map_err(|e| decode_error(e.to_string()))?;
                recording.tracks.push((message.log_time, track));
            }
            TOPIC_TRACKS => {
                let list =
                    track_list_from_json(&message.data).map_err(|e| decode_error(e.to_string()))?;
                recording.track_lists.push((message.log_time, list));
            }
            TOPIC_PART if recording.part.is_none() => {
                let info: PartInfo = serde_json::from_slice(&message.data)
                    .map_err(|e| decode_error(e.to_string()))?;
                recording.part = Some(info);
            }
            _ => {}
        }
    }
    Ok(recording)
}
