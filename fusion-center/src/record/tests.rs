//! Tests of the parent module.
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
    assert_eq!(count(TOPIC_OBS_REJECTED), 1);
    assert_eq!(back.counts.len(), 9);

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
    assert_eq!(
        serde_json::from_value::<RejectedRecord>(messages[TOPIC_OBS_REJECTED][0].clone()).unwrap(),
        refused
    );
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
        51 + 50 + 10 + 10 + 10 + 2 + 1 + 2 + 1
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
