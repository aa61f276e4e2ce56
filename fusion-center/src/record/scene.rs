//! The `foxglove.SceneUpdate` channels: the JSON Schema of the subset of Foxglove's scene
//! messages this recorder writes, and the messages themselves (the single target with its
//! prediction and the cameras on [`TOPIC_SCENE`], the multi-target track list on
//! [`TOPIC_TRACK_SCENE`]).

use super::*;

// Scene schema
// ---------------------------------------------------------------------------------------------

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

/// `foxglove.TextPrimitive` (field names as in foxglove-sdk `schemas/jsonschema/TextPrimitive.json`).
pub(super) fn text_primitive_schema() -> Value {
    let boolean = |description: &str| json!({ "type": "boolean", "description": description });
    json!({
        "title": "foxglove.TextPrimitive",
        "description": "A primitive representing a text label",
        "type": "object",
        "properties": {
            "pose": pose_schema(concat!(
                "Position of the center of the text box and orientation of the text ",
                "(identity: the text lies in the xy-plane and runs from -x to +x)",
            )),
            "billboard": boolean(concat!(
                "Whether the text always faces the camera (true) or follows ",
                "`pose.orientation` (false)",
            )),
            "font_size": number("Font size (height of one line of text)"),
            "scale_invariant": boolean(concat!(
                "Whether `font_size` is in screen pixels (true) or in world units, ",
                "scaling with the distance from the camera (false)",
            )),
            "color": color_schema("Color of the text"),
            "text": string("Text"),
        },
        "required": ["pose", "billboard", "font_size", "scale_invariant", "color", "text"],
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
                        "texts": {
                            "type": "array",
                            "description": "Text primitives",
                            "items": text_primitive_schema(),
                        },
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

/// A billboard text label centred at `p`, `font_px` screen pixels high.
pub(super) fn text_primitive(p: [f64; 3], font_px: f64, rgba: [f64; 4], text: &str) -> Value {
    json!({
        "pose": {
            "position": { "x": p[0], "y": p[1], "z": p[2] },
            "orientation": { "x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0 },
        },
        "billboard": true,
        "font_size": font_px,
        "scale_invariant": true,
        "color": { "r": rgba[0], "g": rgba[1], "b": rgba[2], "a": rgba[3] },
        "text": text,
    })
}

/// A scene entity in [`SCENE_FRAME`] that stays until replaced or deleted.
pub(super) fn entity(
    timestamp: &Value,
    id: &str,
    spheres: Vec<Value>,
    cubes: Vec<Value>,
    texts: Vec<Value>,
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
        "texts": texts,
        "models": [],
    })
}

/// Whether every coordinate of `p` is finite.
fn finite(p: &[f64; 3]) -> bool {
    p.iter().all(|c| c.is_finite())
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
                vec![],
                vec![json!({ "key": "camera", "value": name })],
            )
        });
    }
    json!({ "deletions": deletions, "entities": entities })
}

/// Colours of the tracks on [`TOPIC_TRACK_SCENE`], picked by track ID (`id % 8`), so a track
/// keeps its colour for its whole life (none is the single target's red or orange, nor the
/// cameras' blue).
pub(super) const TRACK_PALETTE: [[f64; 3]; 8] = [
    [0.1, 0.8, 0.2],
    [0.9, 0.2, 0.8],
    [0.0, 0.8, 0.9],
    [0.95, 0.85, 0.1],
    [0.55, 0.3, 0.95],
    [0.6, 0.95, 0.3],
    [1.0, 0.5, 0.6],
    [0.2, 0.6, 0.5],
];
/// How far (m) a track's label sits above its position: up in world NED is −z.
const TRACK_LABEL_ABOVE_M: f64 = TARGET_SPHERE_M;
/// Height of a track's label (screen pixels).
const TRACK_LABEL_PX: f64 = 14.0;

/// The scene of a multi-target track list; see [`Recorder::track_scene`].
pub(super) fn track_scene_update(log_time_ns: u64, list: &TrackList) -> Value {
    let ts = foxglove_time(log_time_ns);
    let entities: Vec<Value> = list
        .tracks
        .iter()
        .filter_map(|track| {
            let (id, e) = (track.id, &track.estimate);
            let p = [e.state[0], e.state[1], e.state[2]];
            if !finite(&p) {
                return None;
            }
            let [r, g, b] = TRACK_PALETTE[id as usize % TRACK_PALETTE.len()];
            let mut spheres = vec![primitive(p, TARGET_SPHERE_M, [r, g, b, 1.0])];
            if finite(&e.pred_position) {
                let half = [r, g, b, 0.5];
                spheres.push(primitive(e.pred_position, PREDICTION_SPHERE_M, half));
            }
            let above = [p[0], p[1], p[2] - TRACK_LABEL_ABOVE_M];
            let label = text_primitive(above, TRACK_LABEL_PX, [r, g, b, 1.0], &format!("#{id}"));
            let metadata = json!({ "key": "track_id", "value": id.to_string() });
            let name = format!("track/{id}");
            Some(entity(
                &ts,
                &name,
                spheres,
                vec![],
                vec![label],
                vec![metadata],
            ))
        })
        .collect();
    // Delete everything drawn before, so that tracks that ended (or lost their position) go.
    let deletions = [json!({ "timestamp": ts, "type": 1, "id": "" })];
    json!({ "deletions": deletions, "entities": entities })
}
