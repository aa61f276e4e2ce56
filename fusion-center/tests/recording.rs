//! The recording's readable channels (issue 13, item 2): with signing on, the decoded
//! observations on `/tiltfuse/obs` are the accepted ones (they were missing: the recorder
//! decoded the payload with its signature still on), and a refused sample goes to
//! `/tiltfuse/obs_rejected` with its reason instead of being shown as a valid observation.

mod common;

use common::observations;
use fusion_center::config::FusionConfig;
use fusion_center::record::{read_recording, TOPIC_OBS, TOPIC_OBS_RAW, TOPIC_OBS_REJECTED};
use fusion_center::recorder_thread::{Item, RecorderThread};
use fusion_center::service::Fusion;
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
/// stateless checks, the fusion center, then its verdict to the recorder.
fn record(
    recorder: &RecorderThread,
    fusion: &mut Fusion,
    t: u64,
    arrival: i64,
    key: String,
    payload: Vec<u8>,
) {
    recorder
        .send(Item::Observation(t, key.clone(), payload.clone()))
        .unwrap();
    let prepared = fusion.intake().prepare(&key, &payload);
    let camera = prepared.camera().to_string();
    let (outcome, obs) = fusion.handle_prepared(prepared, arrival);
    recorder
        .outcome(t, &key, &camera, &outcome, obs.as_ref())
        .unwrap();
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
