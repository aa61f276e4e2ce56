//! Tests of the parent module.
use super::*;
use protocol::wire::decode_observation;
use protocol::{CameraId, CaptureTime, Detection, IdentifiedTrack, Measured, Seq};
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
            pitch_abs: None,
            confidence: 0.9,
            class: protocol::ObjectClass::Uav,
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

/// A multi-target list of the tracks `ids`, track `id` at north = 10 * id + step.
fn track_list(ids: &[u32], step: u64) -> TrackList {
    let tracks = ids
        .iter()
        .map(|&id| {
            let mut estimate = track(step);
            estimate.state[0] = f64::from(id) * 10.0 + step as f64;
            estimate.pred_position[0] = estimate.state[0] + 0.5;
            IdentifiedTrack { id, estimate }
        })
        .collect();
    TrackList {
        t_ns: T0 as i64 + step as i64,
        tracks,
    }
}

/// Checks `value` against the parts of JSON Schema the recording's schemas use: `type`,
/// `required`, `properties` (members not listed are errors unless `additionalProperties` is
/// true), `items`, `minItems`/`maxItems`, `minimum`/`maximum` and a `oneOf` of `const`s.
/// With `nulls`, `null` passes for a number (the tiltfuse schemas say non-finite numbers
/// appear as `null`); Foxglove's scene schema gets none.
fn conforms(value: &Value, schema: &Value, at: &str, nulls: bool) -> Result<(), String> {
    if let Some(t) = schema.get("type").and_then(Value::as_str) {
        let ok = match t {
            "object" => value.is_object(),
            "array" => value.is_array(),
            "number" => value.is_number() || (nulls && value.is_null()),
            "integer" => value.is_i64() || value.is_u64(),
            "string" => value.is_string(),
            "boolean" => value.is_boolean(),
            _ => false,
        };
        if !ok {
            return Err(format!("{at}: {value} is not of type {t}"));
        }
    }
    if let Some(options) = schema.get("oneOf").and_then(Value::as_array) {
        if !options.iter().any(|o| o.get("const") == Some(value)) {
            return Err(format!("{at}: {value} is none of {options:?}"));
        }
    }
    for r in schema["required"].as_array().into_iter().flatten() {
        let r = r.as_str().unwrap();
        if value.get(r).is_none() {
            return Err(format!("{at}: required `{r}` missing"));
        }
    }
    if let (Some(props), Some(members)) = (schema["properties"].as_object(), value.as_object()) {
        for (k, v) in members {
            match props.get(k) {
                Some(s) => conforms(v, s, &format!("{at}.{k}"), nulls)?,
                None if schema["additionalProperties"] == true => {}
                None => return Err(format!("{at}: `{k}` is not in the schema")),
            }
        }
    }
    if let Some(xs) = value.as_array() {
        let n = xs.len() as u64;
        if schema["minItems"].as_u64().is_some_and(|m| n < m)
            || schema["maxItems"].as_u64().is_some_and(|m| n > m)
        {
            return Err(format!("{at}: {n} items"));
        }
        if let Some(items) = schema.get("items") {
            for (i, x) in xs.iter().enumerate() {
                conforms(x, items, &format!("{at}[{i}]"), nulls)?;
            }
        }
    }
    if let Some(x) = value.as_f64() {
        if schema["minimum"].as_f64().is_some_and(|m| x < m)
            || schema["maximum"].as_f64().is_some_and(|m| x > m)
        {
            return Err(format!("{at}: {x} out of range"));
        }
    }
    Ok(())
}

fn tracks_bitwise_equal(a: &TrackEstimate, b: &TrackEstimate) -> bool {
    encode(a).unwrap() == encode(b).unwrap()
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
        let raw = encode(&obs).unwrap();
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
    let refused = RejectedRecord {
        key: "tiltfuse/obs/cam9".into(),
        camera: "?".into(),
        reason: "malformed".into(),
        message: "tiltfuse/obs/cam9: malformed payload".into(),
    };
    rec.rejected(T0 + 99_000, &refused).unwrap();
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
    // Tracks 3 and 9, then 9 alone (3 ended).
    let lists = [
        (T0 + 100_005, track_list(&[3, 9], 0)),
        (T0 + 100_006, track_list(&[9], 1)),
    ];
    for (t, list) in &lists {
        rec.tracks(*t, list).unwrap();
        rec.track_scene(*t, list).unwrap();
    }
    rec.finish().unwrap();

    let back = read_recording(&tmp.0).unwrap();
    assert!(!back.truncated, "{:?}", back.stop_reason);
    assert_eq!(back.observations, written_obs);
    assert_eq!(back.tracks.len(), written_tracks.len());
    for ((ta, a), (tb, b)) in back.tracks.iter().zip(&written_tracks) {
        assert_eq!(ta, tb);
        assert!(tracks_bitwise_equal(a, b));
    }
    assert_eq!(back.track_lists.len(), 2);
    for ((ta, a), (tb, b)) in back.track_lists.iter().zip(&lists) {
        assert_eq!(ta, tb);
        assert_eq!(a.t_ns, b.t_ns);
        let ids = |l: &TrackList| l.tracks.iter().map(|t| t.id).collect::<Vec<_>>();
        assert_eq!(ids(a), ids(b));
        for (x, y) in a.tracks.iter().zip(&b.tracks) {
            assert_eq!(x.estimate.state[..3], y.estimate.state[..3]);
            // Every number (JSON decimals: to the last bit or so), the NaN (recorded as
            // null) included.
            let numbers = |e: &TrackEstimate| {
                let mut all = e.state.to_vec();
                all.extend(&e.covariance);
                all.extend(e.pred_position);
                all.extend(e.pred_covariance);
                all
            };
            for (u, v) in numbers(&x.estimate).into_iter().zip(numbers(&y.estimate)) {
                assert!(u == v || (u.is_nan() && v.is_nan()) || (u - v).abs() <= 1e-12 * v.abs());
            }
            assert_eq!(x.estimate.t_ns, y.estimate.t_ns);
            assert_eq!(x.estimate.pred_t_ns, y.estimate.pred_t_ns);
        }
    }
    assert_eq!(back.track_lists[1].1.tracks[0].estimate.state[0], 91.0);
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
    assert_eq!(count(TOPIC_OBS_REJECTED), 1);
    assert_eq!(count(TOPIC_TRACKS), 2);
    assert_eq!(count(TOPIC_TRACK_SCENE), 2);
    assert_eq!(back.counts.len(), 11);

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
        schemas.insert(m.channel.topic.clone(), schema.clone());
        let value: Value = serde_json::from_slice(&m.data).unwrap();
        let scene = schema["title"] == "foxglove.SceneUpdate";
        let topic = &m.channel.topic;
        conforms(&value, &schema, topic, !scene).unwrap_or_else(|e| panic!("{e}: {value}"));
        messages
            .entry(m.channel.topic.clone())
            .or_default()
            .push(value);
    }
    assert_eq!(schemas[TOPIC_SCENE]["title"], "foxglove.SceneUpdate");
    assert_eq!(schemas[TOPIC_TRACK_SCENE]["title"], "foxglove.SceneUpdate");
    assert_eq!(schemas[TOPIC_TRACKS]["title"], "tiltfuse.TrackList");
    assert_eq!(messages[TOPIC_TRACKS][0]["tracks"][1]["id"], 9);
    assert_eq!(
        messages[TOPIC_TRACKS][0]["tracks"][1]["estimate"]["state"][0],
        90.0
    );
    assert_eq!(
        messages[TOPIC_TRACKS][0]["tracks"][0]["estimate"]["pred_covariance"][8],
        Value::Null
    );
    let later = &messages[TOPIC_TRACK_SCENE][1];
    assert_eq!(later["deletions"][0]["type"], 1);
    assert_eq!(later["entities"].as_array().unwrap().len(), 1);
    assert_eq!(later["entities"][0]["id"], "track/9");
    assert_eq!(
        serde_json::from_value::<RejectedRecord>(messages[TOPIC_OBS_REJECTED][0].clone()).unwrap(),
        refused
    );
    let scene = &messages[TOPIC_SCENE][0];
    let entities = scene["entities"].as_array().unwrap();
    assert_eq!(entities.len(), 4);
    assert!(entities.iter().all(|e| e["texts"] == json!([])));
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
        51 + 50 + 10 + 10 + 10 + 2 + 1 + 2 + 1 + 2 + 2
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
        let raw = encode(&obs).unwrap();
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
    let raw = encode(&observation("cam1", 1)).unwrap();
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

#[test]
fn the_configuration_is_readable_from_a_recording_killed_right_after_start() {
    let tmp = TempPath::new("config.mcap");
    let mut cfg = crate::config::FusionConfig::default();
    cfg.filter.use_tilt = false;
    cfg.filter.tau_s = 0.7;
    let value = crate::service::recorded_config("baseline", 3.5, &cfg).unwrap();
    let mut rec = Recorder::create(&tmp.0).unwrap();
    rec.config(T0, &value).unwrap();
    // Still open, as if killed now: the configuration's chunk is already on disk.
    let read = read_recording(&tmp.0).unwrap();
    let (back, max_future_s) =
        crate::service::config_from_recording(read.config.as_ref().unwrap()).unwrap();
    assert_eq!(back, cfg);
    assert_eq!(max_future_s, 3.5);
    drop(rec);
    // A configuration from another version is an error, not silently the defaults.
    let mut bad = value.clone();
    bad["fusion"]["filter"]["no_such_setting"] = serde_json::json!(1);
    assert!(crate::service::config_from_recording(&bad).is_err());
}

#[test]
fn the_track_scene_draws_every_live_track_and_deletes_the_rest() {
    let mut list = track_list(&[3, 9, 5], 0);
    list.tracks[2].estimate.state[1] = f64::NAN; // no position: left out
    let t = T0 + 123;
    let scene: Value = serde_json::from_slice(&track_scene_json(t, &list).unwrap()).unwrap();
    let ts = json!({ "sec": T0 / 1_000_000_000, "nsec": 123 });
    assert_eq!(
        scene["deletions"],
        json!([{ "timestamp": ts, "type": 1, "id": "" }])
    );
    let entities = scene["entities"].as_array().unwrap();
    let ids: Vec<_> = entities.iter().map(|e| e["id"].as_str().unwrap()).collect();
    assert_eq!(ids, ["track/3", "track/9"]);
    for (e, track) in entities.iter().zip(&list.tracks) {
        let id = track.id;
        let p = &track.estimate.state;
        assert_eq!(e["frame_id"], SCENE_FRAME);
        assert_eq!(e["timestamp"], ts);
        assert_eq!(
            e["metadata"],
            json!([{ "key": "track_id", "value": id.to_string() }])
        );
        let spheres = e["spheres"].as_array().unwrap();
        assert_eq!(spheres.len(), 2);
        let at = |v: &Value| {
            [0, 1, 2].map(|k| v["pose"]["position"][["x", "y", "z"][k]].as_f64().unwrap())
        };
        assert_eq!(at(&spheres[0]), [p[0], p[1], p[2]]);
        assert_eq!(spheres[0]["size"]["x"], TARGET_SPHERE_M);
        assert_eq!(spheres[0]["color"]["a"], 1.0);
        assert_eq!(at(&spheres[1]), track.estimate.pred_position);
        assert_eq!(spheres[1]["size"]["x"], PREDICTION_SPHERE_M);
        assert_eq!(spheres[1]["color"]["a"], 0.5);
        // The colour is the ID's, the same for the position and the prediction.
        let [r, g, b] = TRACK_PALETTE[id as usize % TRACK_PALETTE.len()];
        for s in spheres {
            assert_eq!(
                [&s["color"]["r"], &s["color"]["g"], &s["color"]["b"]],
                [r, g, b]
            );
        }
        let texts = e["texts"].as_array().unwrap();
        assert_eq!(texts.len(), 1);
        assert_eq!(texts[0]["text"], format!("#{id}"));
        let label = at(&texts[0]);
        assert!(
            label[2] < p[2],
            "label above (NED: −z) the track: {label:?}"
        );
        assert_eq!([label[0], label[1]], [p[0], p[1]]);
        assert!(e["cubes"].as_array().unwrap().is_empty());
    }
    assert_ne!(
        entities[0]["spheres"][0]["color"],
        entities[1]["spheres"][0]["color"]
    );
    // A track keeps its colour in a later list, whatever else is in it.
    let later: Value =
        serde_json::from_slice(&track_scene_json(t + 1, &track_list(&[9], 1)).unwrap()).unwrap();
    assert_eq!(
        later["entities"][0]["spheres"][0]["color"],
        entities[1]["spheres"][0]["color"]
    );
    // A non-finite prediction only loses its sphere; an empty list only deletes.
    let mut list = track_list(&[9], 2);
    list.tracks[0].estimate.pred_position[2] = f64::INFINITY;
    let scene: Value = serde_json::from_slice(&track_scene_json(t, &list).unwrap()).unwrap();
    assert_eq!(scene["entities"][0]["spheres"].as_array().unwrap().len(), 1);
    let empty = TrackList {
        t_ns: 0,
        tracks: vec![],
    };
    let scene: Value = serde_json::from_slice(&track_scene_json(t, &empty).unwrap()).unwrap();
    assert_eq!(scene["entities"], json!([]));
    assert_eq!(scene["deletions"].as_array().unwrap().len(), 1);
}

#[test]
fn scene_messages_conform_to_the_scene_schema() {
    let schema = scene_update_schema();
    let entity_schema = &schema["properties"]["entities"]["items"];
    let text = &entity_schema["properties"]["texts"]["items"];
    assert_eq!(text["title"], "foxglove.TextPrimitive");
    assert_eq!(
        text["required"],
        json!([
            "pose",
            "billboard",
            "font_size",
            "scale_invariant",
            "color",
            "text"
        ])
    );
    let cams = vec![("cam1".to_string(), [0.0, 0.0, -2.0])];
    let mut list = track_list(&[3, 9, 12], 0);
    list.tracks[1].estimate.state[2] = f64::NAN;
    let scenes = [
        scene_update(T0, [1.0, 2.0, -30.0], [1.5, 2.0, -30.0], &cams),
        scene_update(T0, [f64::NAN, 2.0, -30.0], [1.5, 2.0, f64::INFINITY], &cams),
        track_scene_update(T0, &list),
        track_scene_update(T0, &track_list(&[], 0)),
    ];
    for scene in &scenes {
        conforms(scene, &schema, "scene", false).unwrap_or_else(|e| panic!("{e}: {scene}"));
        for e in scene["entities"].as_array().unwrap() {
            conforms(e, entity_schema, "entity", false).unwrap_or_else(|err| panic!("{err}: {e}"));
        }
    }
    assert_eq!(scenes[2]["entities"].as_array().unwrap().len(), 2);
    // The check has teeth: an entity without a required member, or a text without its
    // string, does not conform.
    let mut e = scenes[2]["entities"][0].clone();
    e.as_object_mut().unwrap().remove("lifetime");
    assert!(conforms(&e, entity_schema, "entity", false).is_err());
    let mut e = scenes[2]["entities"][0].clone();
    e["texts"][0].as_object_mut().unwrap().remove("text");
    assert!(conforms(&e, entity_schema, "entity", false).is_err());
    let mut e = scenes[2]["entities"][0].clone();
    e["texts"][0]["billboard"] = json!(1);
    assert!(conforms(&e, entity_schema, "entity", false).is_err());
}
