//! JSON schemas of the recording's channels (the scene schema is in `scene.rs`).

use super::*;

// JSON Schemas
// ---------------------------------------------------------------------------------------------

pub(super) const JSON_SCHEMA_DIALECT: &str = "https://json-schema.org/draft/2020-12/schema";

pub(super) fn number(description: &str) -> Value {
    json!({ "type": "number", "description": description })
}

pub(super) fn integer(description: &str) -> Value {
    json!({ "type": "integer", "description": description })
}

pub(super) fn string(description: &str) -> Value {
    json!({ "type": "string", "description": description })
}

pub(super) fn number_array(len: usize, description: &str) -> Value {
    json!({
        "type": "array",
        "items": { "type": "number" },
        "minItems": len,
        "maxItems": len,
        "description": description,
    })
}

pub(super) fn measured(description: &str) -> Value {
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

pub(super) fn observation_schema() -> Value {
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
                        "pitch_abs": measured("Magnitude of the image pitch (rad) from a detector that cannot tell its sign; absent when not measured"),
                        "confidence": {
                            "type": "number",
                            "minimum": 0,
                            "maximum": 1,
                            "description": "Detector confidence",
                        },
                        "class": {
                            "type": "string",
                            "enum": ["uav", "bird", "unknown"],
                            "description": "What the detector says it is; the fusion center fuses only its [filter] fused_classes",
                        },
                    },
                    "required": ["az", "el", "confidence", "class"],
                },
            },
        },
        "required": ["camera", "seq", "t_capture", "cam_position", "world_from_cam", "detections"],
    })
}

pub(super) fn track_schema() -> Value {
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

/// The multi-target tracker's list (`protocol::TrackList`): every confirmed track with its ID
/// and its estimate as in [`track_schema`]. Published for clients of the JSON topic
/// `tiltfuse/<site>/tracks/json`, and the schema of the recorded channel [`TOPIC_TRACKS`].
pub(super) fn track_list_schema() -> Value {
    let mut estimate = track_schema();
    if let Some(o) = estimate.as_object_mut() {
        o.remove("$schema");
    }
    json!({
        "$schema": JSON_SCHEMA_DIALECT,
        "title": "tiltfuse.TrackList",
        "description": concat!(
            "Every confirmed track of the multi-target tracker after one frame, ",
            "in birth order (non-finite numbers appear as null)",
        ),
        "type": "object",
        "properties": {
            "t_ns": integer("Capture time of the last applied observation (ns)"),
            "tracks": {
                "type": "array",
                "items": {
                    "type": "object",
                    "properties": {
                        "id": integer("Track ID: stable for the track's life, never reused"),
                        "estimate": estimate,
                    },
                    "required": ["id", "estimate"],
                },
            },
        },
        "required": ["t_ns", "tracks"],
    })
}

pub(super) fn status_schema() -> Value {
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

pub(super) fn rejected_schema() -> Value {
    json!({
        "$schema": JSON_SCHEMA_DIALECT,
        "title": "tiltfuse.RejectedSample",
        "description": "A received sample the fusion center refused, and why",
        "type": "object",
        "properties": {
            "key": string("Key expression it arrived on"),
            "camera": string("Camera named by the key (`?` for none configured)"),
            "reason": string("The status counter it went to, e.g. `unsigned`, `forged`"),
            "message": string("What was wrong"),
        },
        "required": ["key", "camera", "reason", "message"],
    })
}

pub(super) fn gate_schema() -> Value {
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

pub(super) fn impairment_schema() -> Value {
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

pub(super) fn config_schema() -> Value {
    json!({
        "$schema": JSON_SCHEMA_DIALECT,
        "title": "tiltfuse.Config",
        "description": "The recording process's resolved configuration, written once at start",
        "type": "object",
        "properties": {
            "node": { "type": "string", "description": "Node name of the fusion center" },
            "max_future_s": { "type": "number", "description": "Capture times further ahead of arrival are rejected (s)" },
            "fusion": { "type": "object", "description": "The resolved fusion.toml (FusionConfig)" },
        },
        "additionalProperties": true,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::collections::BTreeSet;

    /// The schemas published in the repository (`protocol/schemas/`) for clients of the JSON
    /// topics and of recordings: file name and schema.
    fn published_schemas() -> Vec<(&'static str, Value)> {
        vec![
            ("observation.json", observation_schema()),
            ("track.json", track_schema()),
            ("tracks.json", track_list_schema()),
            ("status.json", status_schema()),
        ]
    }

    fn keys(v: &Value) -> BTreeSet<String> {
        v.as_object()
            .map(|o| o.keys().cloned().collect())
            .unwrap_or_default()
    }

    /// `protocol/schemas/*.json` are these schemas (regenerate with
    /// `TILTFUSE_WRITE_SCHEMAS=1 cargo test -p fusion-center published_schemas`).
    #[test]
    fn published_schemas_are_the_recorded_ones() {
        let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../protocol/schemas");
        for (name, schema) in published_schemas() {
            let path = dir.join(name);
            if std::env::var_os("TILTFUSE_WRITE_SCHEMAS").is_some() {
                let text = serde_json::to_string_pretty(&schema).unwrap() + "\n";
                std::fs::write(&path, text).unwrap();
            }
            let committed: Value =
                serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
            assert_eq!(committed, schema, "{} is stale", path.display());
        }
    }

    /// The schemas describe what serde makes of the Rust types: a track's JSON has exactly the
    /// schema's properties; an observation's top-level keys are its properties and every key
    /// of a detection is one of the item properties, the required ones always present.
    #[test]
    fn schemas_match_the_rust_types() {
        let track = protocol::TrackEstimate {
            t_ns: 1,
            state: [0.0; 9],
            covariance: vec![0.0; 81],
            pred_t_ns: 2,
            pred_position: [0.0; 3],
            pred_covariance: [0.0; 9],
        };
        let schema = track_schema();
        let json = serde_json::to_value(&track).unwrap();
        assert_eq!(keys(&json), keys(&schema["properties"]));
        let obs = protocol::Observation {
            camera: protocol::CameraId::new("cam1"),
            seq: protocol::Seq(3),
            t_capture: protocol::CaptureTime(5),
            cam_position: [0.0; 3],
            world_from_cam: [1.0, 0.0, 0.0, 0.0],
            detections: vec![protocol::Detection {
                az: protocol::Measured::new(0.1, 1e-3),
                el: protocol::Measured::new(0.1, 1e-3),
                range: Some(protocol::Measured::new(100.0, 1.0)),
                roll: Some(protocol::Measured::new(0.1, 0.03)),
                pitch: None,
                pitch_abs: Some(protocol::Measured::new(0.1, 0.03)),
                confidence: 0.9,
                class: protocol::ObjectClass::Uav,
            }],
        };
        let list = protocol::TrackList {
            t_ns: 1,
            tracks: vec![protocol::IdentifiedTrack {
                id: 7,
                estimate: track.clone(),
            }],
        };
        let schema = track_list_schema();
        let json = serde_json::to_value(&list).unwrap();
        assert_eq!(keys(&json), keys(&schema["properties"]));
        let item = &schema["properties"]["tracks"]["items"];
        assert_eq!(keys(&json["tracks"][0]), keys(&item["properties"]));
        assert_eq!(
            keys(&json["tracks"][0]["estimate"]),
            keys(&item["properties"]["estimate"]["properties"])
        );
        let schema = observation_schema();
        let json = serde_json::to_value(&obs).unwrap();
        assert_eq!(keys(&json), keys(&schema["properties"]));
        let item = &schema["properties"]["detections"]["items"];
        let det = &json["detections"][0];
        let present = keys(det);
        assert!(present.is_subset(&keys(&item["properties"])), "{present:?}");
        for r in item["required"].as_array().unwrap() {
            assert!(present.contains(r.as_str().unwrap()), "{r}");
        }
        assert_eq!(
            keys(&det["az"]),
            keys(&item["properties"]["az"]["properties"])
        );
    }
}
