//! The recording's channels: the per-key raw-observation channels and their keyed envelope,
//! and the fixed schema and JSON channels every file starts with.

use super::*;

/// Where a raw observation goes.
pub(super) enum RawChannel {
    /// The key's own channel: the payload as is.
    PerKey(u16),
    /// The shared overflow channel: key and payload in a [`KEYED_RAW_ENCODING`] envelope.
    Overflow(u16),
}

/// Builds a [`KEYED_RAW_ENCODING`] message.
pub(super) fn keyed_envelope(path: &Path, key: &str, raw: &[u8]) -> Result<Vec<u8>, RecordError> {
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

/// Adds every schema and fixed channel; the per-key raw-observation channels come later.
pub(super) fn add_fixed_channels(writer: &mut Writer<CountingFile>) -> Result<Channels, McapError> {
    let none = BTreeMap::new();
    let mut ids = HashMap::new();
    for c in json_channels() {
        let data = c.schema.to_string();
        let schema_id = writer.add_schema(c.schema_name, SCHEMA_ENCODING, data.as_bytes())?;
        let id = writer.add_channel(schema_id, c.topic, MESSAGE_ENCODING, &none)?;
        ids.insert(c.topic, id);
    }
    let id = |topic: &str| ids[topic];
    let (obs, obs_rejected, track) = (id(TOPIC_OBS), id(TOPIC_OBS_REJECTED), id(TOPIC_TRACK));
    let (status, gate, impairment) = (id(TOPIC_STATUS), id(TOPIC_GATE), id(TOPIC_IMPAIRMENT));
    let (scene, config) = (id(TOPIC_SCENE), id(TOPIC_CONFIG));
    let (tracks, track_scene) = (id(TOPIC_TRACKS), id(TOPIC_TRACK_SCENE));
    let raw_meta = BTreeMap::from([("schema_version".to_string(), SCHEMA_VERSION.to_string())]);
    let track_raw = writer.add_channel(0, TOPIC_TRACK_RAW, RAW_ENCODING, &raw_meta)?;
    Ok(Channels {
        obs,
        obs_rejected,
        track,
        track_raw,
        status,
        gate,
        impairment,
        scene,
        config,
        tracks,
        track_scene,
    })
}
