//! The recording's readable channels (issue 13, item 2): with signing on, the decoded
//! observations on `/tiltfuse/obs` are the accepted ones (they were missing: the recorder
//! decoded the payload with its signature still on), and a refused sample goes to
//! `/tiltfuse/obs_rejected` with its reason instead of being shown as a valid observation.

mod common;

use common::observations;
use fusion_center::config::FusionConfig;
use fusion_center::record::{read_recording, TOPIC_OBS, TOPIC_OBS_RAW, TOPIC_OBS_REJECTED};
use fusion_center::recorder_thread::{Item, RecorderThread};
use fusion_center::service::{Fusion, SampleOutcome};
use protocol::keys::obs_key;
use protocol::signing::CameraSigner;
use protocol::wire::encode;

#[test]
fn signed_samples_are_readable_and_refused_ones_are_recorded_as_refused() {
    let valid = observations(10, 3);
    let signers: std::collections::BTreeMap<String, CameraSigner> = (0..3u8)
        .map(|i| (format!("cam{i}"), CameraSigner::from_seed(&[i + 1; 32])))
        .collect();
    let mut cfg = FusionConfig {
        cameras: signers.keys().cloned().collect(),
        ..FusionConfig::default()
    };
    cfg.signing.public_keys = signers
        .iter()
        .map(|(c, s)| (c.clone(), s.public_hex()))
        .collect();
    let mut fusion = Fusion::new(&cfg, "fusion", 2.0).unwrap();
    let dir = std::env::temp_dir().join(format!("tf-rec-signed-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("fusion.mcap");
    let recorder = RecorderThread::start(&path).unwrap();
    let mut samples: Vec<(i64, String, Vec<u8>)> = valid
        .iter()
        .map(|o| {
            let payload = signers[o.camera.as_str()].sign(encode(o).unwrap());
            let key = obs_key("default", o.camera.as_str());
            (o.t_capture.ns() + 40_000_000, key, payload)
        })
        .collect();
    // An unsigned forgery of cam1, after the valid stream.
    let last = valid.last().unwrap();
    let mut forged = last.clone();
    forged.camera = protocol::CameraId::new("cam1");
    forged.seq = protocol::Seq(99_999);
    let arrival = last.t_capture.ns() + 50_000_000;
    samples.push((
        arrival,
        obs_key("default", "cam1"),
        encode(&forged).unwrap(),
    ));
    for (arrival, key, payload) in samples {
        let t = arrival as u64;
        record(&recorder, &mut fusion, t, arrival, key, payload);
    }
    recorder.finish().unwrap();
    let rec = read_recording(&path).unwrap();
    let count = |topic: &str| rec.counts.get(topic).copied().unwrap_or(0);
    assert_eq!(
        count(TOPIC_OBS_RAW),
        valid.len() as u64 + 1,
        "{:?}",
        rec.counts
    );
    assert_eq!(
        count(TOPIC_OBS),
        valid.len() as u64,
        "every accepted signed observation is readable, the forgery is not: {:?}",
        rec.counts
    );
    assert_eq!(count(TOPIC_OBS_REJECTED), 1, "{:?}", rec.counts);
    // What the readable channels say.
    let messages = read_json(&path);
    let shown: Vec<(String, u64)> = messages[TOPIC_OBS]
        .iter()
        .map(|v| {
            (
                v["camera"].as_str().unwrap().to_string(),
                v["seq"].as_u64().unwrap(),
            )
        })
        .collect();
    let want: Vec<(String, u64)> = valid
        .iter()
        .map(|o| (o.camera.as_str().to_string(), o.seq.0))
        .collect();
    assert_eq!(shown, want);
    let refused = &messages[TOPIC_OBS_REJECTED][0];
    assert_eq!(refused["camera"], "cam1");
    assert_eq!(refused["reason"], "unsigned");
    assert_eq!(refused["key"], obs_key("default", "cam1"));
    assert!(
        refused["message"].as_str().unwrap().contains("unsigned"),
        "{refused}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// What the service loop does with one sample: the raw payload to the recorder, the intake's
/// stateless checks, the fusion center, then its verdict to the recorder; the outcome.
fn record(
    recorder: &RecorderThread,
    fusion: &mut Fusion,
    t: u64,
    arrival: i64,
    key: String,
    payload: Vec<u8>,
) -> SampleOutcome {
    recorder
        .send(Item::Observation(t, key.clone(), payload.clone()))
        .unwrap();
    let prepared = fusion.intake().prepare(&key, &payload);
    let camera = prepared.camera().to_string();
    let (outcome, obs) = fusion.handle_prepared(prepared, arrival);
    recorder
        .outcome(t, &key, &camera, &outcome, obs.as_ref())
        .unwrap();
    outcome
}

/// The JSON messages of a recording, by topic.
fn read_json(path: &std::path::Path) -> std::collections::BTreeMap<String, Vec<serde_json::Value>> {
    let bytes = std::fs::read(path).unwrap();
    let mut out = std::collections::BTreeMap::<String, Vec<serde_json::Value>>::new();
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        let m = m.unwrap();
        if m.channel.message_encoding == "json" {
            out.entry(m.channel.topic.clone())
                .or_default()
                .push(serde_json::from_slice(&m.data).unwrap());
        }
    }
    out
}

/// Issue 13, defect 4: a recording rotated at a small size is a series of complete files;
/// every sample is in exactly one of them, in order; each replays on its own; and `replay
/// --mcap` over the set, given in any order, reproduces the recorded tracks exactly.
#[test]
fn a_rotated_recording_replays_as_one_and_each_file_alone() {
    use fusion_center::record::{part_path, ChunkPolicy, RotateAt, TOPIC_PART};
    use fusion_center::service::recorded_config;
    let valid = observations(150, 7);
    let cfg = FusionConfig::default();
    let mut fusion = Fusion::new(&cfg, "fusion", 5.0).unwrap();
    let dir = std::env::temp_dir().join(format!("tf-rec-rotate-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let base = dir.join("fusion.mcap");
    let policy = ChunkPolicy {
        target_bytes: 8 * 1024,
        max_age: std::time::Duration::from_secs(3600),
    };
    let recorder =
        RecorderThread::start_with(&base, policy, Some(RotateAt::Size(64 * 1024))).unwrap();
    let t0 = valid[0].t_capture.ns() as u64;
    let config = recorded_config("fusion", 5.0, &cfg).unwrap();
    recorder.send(Item::Config(t0, config)).unwrap();
    let mut sent = Vec::new();
    let mut published = 0;
    for (i, o) in valid.iter().enumerate() {
        let arrival = o.t_capture.ns() + 40_000_000;
        let (t, key, payload) = (
            arrival as u64,
            obs_key("default", o.camera.as_str()),
            encode(o).unwrap(),
        );
        sent.push(payload.clone());
        if let SampleOutcome::Processed(Some(track)) =
            record(&recorder, &mut fusion, t, arrival, key, payload)
        {
            recorder.send(Item::Track(t, track)).unwrap();
            published += 1;
        }
        if i % 40 == 39 {
            recorder
                .send(Item::Status(t, serde_json::json!({ "i": i })))
                .unwrap();
            recorder.send(Item::Flush).unwrap();
        }
    }
    recorder.finish().unwrap();
    assert!(published > 300, "{published} tracks");
    let files: Vec<_> = (0..)
        .map(|i| part_path(&base, i))
        .take_while(|p| p.exists())
        .collect();
    assert!(files.len() >= 3, "{files:?}");
    assert!(!base.exists());

    // Each file alone is complete and carries the configuration; together they hold every
    // sample once, in order.
    let mut union = Vec::new();
    for (i, f) in files.iter().enumerate() {
        let alone = read_recording(f).unwrap();
        assert!(!alone.truncated, "{}: {:?}", f.display(), alone.stop_reason);
        assert_eq!(alone.part.as_ref().unwrap().index as usize, i);
        assert_eq!(alone.counts[TOPIC_PART], 1);
        assert!(alone.config.is_some(), "{}", f.display());
        union.extend(alone.observations.into_iter().map(|(_, _, raw)| raw));
    }
    assert_eq!(union.len(), sent.len());
    assert!(union == sent, "samples lost, doubled or reordered");

    // The set, out of order and in both argument forms, replays exactly.
    let est = dir.join("est.csv");
    let mut shuffled = files.clone();
    shuffled.rotate_left(1);
    let (head, tail) = shuffled.split_at(2);
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_fusion-center"))
        .args(["replay", "--out"])
        .arg(&est)
        .arg("--mcap")
        .args(head)
        .arg("--mcap")
        .args(tail)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stdout}\n{stderr}");
    assert!(
        stdout.contains(&format!("recorded {published}: reproduced exactly")),
        "{stdout}"
    );
    assert!(
        stdout.contains(&format!("replayed {} samples", sent.len())),
        "{stdout}"
    );

    // One later file on its own replays (from a fresh fusion center, not compared).
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_fusion-center"))
        .args(["replay", "--out"])
        .arg(&est)
        .arg("--mcap")
        .arg(&files[1])
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{stdout}");
    assert!(stdout.contains("not compared"), "{stdout}");

    // A set with a file missing in between is refused, naming the gap.
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_fusion-center"))
        .args(["replay", "--out"])
        .arg(&est)
        .arg("--mcap")
        .arg(&files[0])
        .arg(&files[2])
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert!(stderr.contains("part 1 is missing"), "{stderr}");
    let _ = std::fs::remove_dir_all(&dir);
}

/// The recording's and the live view's `/tiltfuse/gate` channel: every fused detection leaves
/// its gate decision with `d²` for the service loop to record (the channel stayed empty: the
/// decision was never set).
#[test]
fn every_gated_detection_leaves_its_gate_record() {
    let obs = observations(100, 3);
    let cfg = FusionConfig {
        cameras: (0..3).map(|i| format!("cam{i}")).collect(),
        ..FusionConfig::default()
    };
    let mut fusion = Fusion::new(&cfg, "fusion", 2.0).unwrap();
    // Observations of the running track leave a record; those of the start-up do not.
    let (mut gated, mut missing) = (Vec::new(), 0);
    for o in &obs {
        let key = obs_key("default", o.camera.as_str());
        let prepared = fusion.intake().prepare(&key, &encode(o).unwrap());
        let (outcome, _) = fusion.handle_prepared(prepared, o.t_capture.ns() + 40_000_000);
        assert!(matches!(outcome, SampleOutcome::Processed(_)));
        match fusion.last_gate.take() {
            Some(g) => {
                assert_eq!(
                    (g.camera.as_str(), g.seq, g.t_capture_ns),
                    (o.camera.as_str(), o.seq.0, o.t_capture.ns())
                );
                gated.push(g);
            }
            None if !gated.is_empty() => missing += 1,
            None => {}
        }
    }
    let fused: u64 = fusion.status().cameras.iter().map(|c| c.fused).sum();
    let accepted = gated
        .iter()
        .filter(|g| g.outcome == "accepted" || g.outcome == "soft")
        .count() as u64;
    eprintln!(
        "{} gate records, {accepted} accepted, {fused} fused, {missing} without one after the first",
        gated.len()
    );
    // The fused counter also counts the frames that started the track.
    assert!(
        accepted + 20 >= fused && accepted > 250,
        "{accepted} of {fused}"
    );
    assert!(gated.iter().all(|g| g.d2.is_some_and(|d| d >= 0.0)));
}
