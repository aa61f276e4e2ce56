//! JSON schemas of the recording's channels and the `foxglove.SceneUpdate` messages.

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
/// `tiltfuse/<site>/tracks/json`; not a recorded channel yet.
#[cfg(test)]
fn track_list_schema() -> Value {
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

pub(super) fn time_schema(title: &str, description: &str) -> Value {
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

pub(super) fn vector3_schema(description: &str) -> Value {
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

pub(super) fn color_schema(description: &str) -> Value {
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

pub(super) fn pose_schema(description: &str) -> Value {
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

pub(super) fn primitive_schema(title: &str, description: &str, shape: &str) -> Value {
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

pub(super) fn unused_array(description: &str) -> Value {
    json!({
        "type": "array",
        "description": format!("{description} (always empty in tiltfuse recordings)"),
    })
}

/// The subset of Foxglove's `foxglove.SceneUpdate` JSON Schema this recorder uses (field names
/// and nesting as in foxglove-sdk `schemas/jsonschema/SceneUpdate.json`).
pub(super) fn scene_update_schema() -> Value {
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

pub(super) fn foxglove_time(ns: u64) -> Value {
    json!({ "sec": ns / 1_000_000_000, "nsec": ns % 1_000_000_000 })
}

/// A sphere or cube primitive at `p` with identity orientation.
pub(super) fn primitive(p: [f64; 3], size: f64, rgba: [f64; 4]) -> Value {
    json!({
        "pose": {
            "position": { "x": p[0], "y": p[1], "z": p[2] },
            "orientation": { "x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0 },
        },
        "size": { "x": size, "y": size, "z": size },
        "color": { "r": rgba[0], "g": rgba[1], "b": rgba[2], "a": rgba[3] },
    })
}

pub(super) fn entity(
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

pub(super) fn scene_update(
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
