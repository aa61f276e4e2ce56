//! The recording's viewing channels (JSON with a JSON Schema each) and their messages, shared
//! by the MCAP recorder and the live Foxglove view (`crate::live`), so that a recording opened
//! in Foxglove and a live connection show the same topics, schemas and messages.

use super::*;
use std::borrow::Cow;

/// One JSON channel: topic, schema name and JSON Schema (schema encoding `jsonschema`,
/// message encoding `json`).
#[derive(Debug, Clone)]
pub struct JsonChannel {
    /// Topic, e.g. [`TOPIC_TRACK`].
    pub topic: &'static str,
    /// Schema name, e.g. `tiltfuse.TrackEstimate` or `foxglove.SceneUpdate`.
    pub schema_name: &'static str,
    /// The JSON Schema.
    pub schema: Value,
}

/// Schema encoding of every [`JsonChannel`].
pub const SCHEMA_ENCODING: &str = "jsonschema";
/// Message encoding of every [`JsonChannel`].
pub const MESSAGE_ENCODING: &str = "json";

/// Every JSON channel a recording starts with, in the order the recorder adds them (the raw
/// channels, [`TOPIC_OBS_RAW`] and [`TOPIC_TRACK_RAW`], and [`TOPIC_PART`] are not JSON).
pub fn json_channels() -> Vec<JsonChannel> {
    let c = |topic, schema_name, schema| JsonChannel {
        topic,
        schema_name,
        schema,
    };
    vec![
        c(TOPIC_OBS, "tiltfuse.Observation", observation_schema()),
        c(
            TOPIC_OBS_REJECTED,
            "tiltfuse.RejectedSample",
            rejected_schema(),
        ),
        c(TOPIC_TRACK, "tiltfuse.TrackEstimate", track_schema()),
        c(TOPIC_TRACKS, "tiltfuse.TrackList", track_list_schema()),
        c(TOPIC_STATUS, "tiltfuse.Status", status_schema()),
        c(TOPIC_GATE, "tiltfuse.GateRecord", gate_schema()),
        c(TOPIC_IMPAIRMENT, "tiltfuse.Impairment", impairment_schema()),
        c(TOPIC_SCENE, "foxglove.SceneUpdate", scene_update_schema()),
        c(
            TOPIC_TRACK_SCENE,
            "foxglove.SceneUpdate",
            scene_update_schema(),
        ),
        c(TOPIC_CONFIG, "tiltfuse.Config", config_schema()),
    ]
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

/// Serialises `value` as JSON, absent optional members omitted; non-finite numbers become
/// `null`.
fn stripped<T: Serialize + ?Sized>(value: &T) -> serde_json::Result<Vec<u8>> {
    let mut value = serde_json::to_value(value)?;
    strip_null_members(&mut value);
    serde_json::to_vec(&value)
}

/// An accepted observation on [`TOPIC_OBS`].
pub fn observation_json(obs: &Observation) -> serde_json::Result<Vec<u8>> {
    stripped(obs)
}

/// A refused sample on [`TOPIC_OBS_REJECTED`].
pub fn rejected_json(r: &RejectedRecord) -> serde_json::Result<Vec<u8>> {
    serde_json::to_vec(r)
}

/// A published track on [`TOPIC_TRACK`] (non-finite numbers as `null`).
pub fn track_json(track: &TrackEstimate) -> serde_json::Result<Vec<u8>> {
    serde_json::to_vec(track)
}

/// A multi-target track list on [`TOPIC_TRACKS`] (non-finite numbers as `null`).
pub fn tracks_json(list: &TrackList) -> serde_json::Result<Vec<u8>> {
    serde_json::to_vec(list)
}

/// A status on [`TOPIC_STATUS`] (a non-object as `{"value": …}`).
pub fn status_json(status: &Value) -> serde_json::Result<Vec<u8>> {
    stripped(as_object(status).as_ref())
}

/// A gate decision on [`TOPIC_GATE`].
pub fn gate_json(g: &GateRecord) -> serde_json::Result<Vec<u8>> {
    serde_json::to_vec(g)
}

/// An impairment event on [`TOPIC_IMPAIRMENT`] (a non-object as `{"value": …}`).
pub fn impairment_json(event: &Value) -> serde_json::Result<Vec<u8>> {
    stripped(as_object(event).as_ref())
}

/// The resolved configuration on [`TOPIC_CONFIG`] (a non-object as `{"value": …}`).
pub fn config_json(config: &Value) -> serde_json::Result<Vec<u8>> {
    stripped(as_object(config).as_ref())
}

/// A `foxglove.SceneUpdate` on [`TOPIC_SCENE`]; see [`Recorder::scene`].
pub fn scene_json(
    log_time_ns: u64,
    target: [f64; 3],
    prediction: [f64; 3],
    cameras: &[(String, [f64; 3])],
) -> serde_json::Result<Vec<u8>> {
    stripped(&scene_update(log_time_ns, target, prediction, cameras))
}

/// A `foxglove.SceneUpdate` of a multi-target track list on [`TOPIC_TRACK_SCENE`]; see
/// [`Recorder::track_scene`].
pub fn track_scene_json(log_time_ns: u64, list: &TrackList) -> serde_json::Result<Vec<u8>> {
    serde_json::to_vec(&track_scene_update(log_time_ns, list))
}
