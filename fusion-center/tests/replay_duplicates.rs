//! Network files with repeated deliveries (issue 11): a message that arrives again — an empty
//! frame or a frame with detections, right after itself or later among other messages, with
//! another arrival time — is counted and dropped, by the CSV replay and by the MCAP replay
//! (the service logic), and the estimates equal those of the file without the repeats, bit for
//! bit.

use fusion_center::config::FusionConfig;
use fusion_center::record::{read_recording, Recorder};
use fusion_center::replay::{replay, ReplayOptions, ReplayOutput};
use fusion_center::service::{Fusion, SampleOutcome};
use fusion_center::FilterConfig;
use protocol::files::{read_observations, write_observations, ObservationRecord};
use protocol::TrackEstimate;
use std::path::{Path, PathBuf};

mod common;
use common::observations;

fn tmp(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("tiltfuse-dup-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir.join(name)
}

/// The clean stream in arrival order (40–60 ms network delay) and the same stream with four
/// repeated deliveries; returns both and the number of repeats.
fn streams() -> (Vec<ObservationRecord>, Vec<ObservationRecord>, u64) {
    let mut clean: Vec<ObservationRecord> = observations(150, 7)
        .into_iter()
        .enumerate()
        .map(|(i, o)| ObservationRecord {
            t_arrival_ns: o.t_capture.ns() + 40_000_000 + (i as i64 * 7_919_003) % 20_000_000,
            observation: o,
        })
        .collect();
    clean.sort_by_key(|r| r.t_arrival_ns);
    let from = clean.len() / 3;
    let find = |f: &dyn Fn(&ObservationRecord) -> bool, skip: usize| {
        clean
            .iter()
            .skip(skip)
            .position(f)
            .map(|i| i + skip)
            .unwrap()
    };
    let empty = find(&|r| r.observation.detections.is_empty(), from);
    let empty2 = find(&|r| r.observation.detections.is_empty(), empty + 1);
    let several = find(&|r| r.observation.detections.len() >= 2, from);
    let again = |i: usize, dt_ns: i64| ObservationRecord {
        t_arrival_ns: clean[i].t_arrival_ns + dt_ns,
        ..clean[i].clone()
    };
    let repeats = vec![
        again(empty, 250_000_000),
        again(empty2, 1),
        again(several, 90_000_000),
        again(several, 300_000_000),
    ];
    let n = repeats.len() as u64;
    let mut dup = clean.clone();
    dup.extend(repeats);
    // Stable: the copy 1 ns later lands right after its original, the others among other
    // messages.
    dup.sort_by_key(|r| r.t_arrival_ns);
    let pos = |r: &ObservationRecord| dup.iter().position(|d| d == r).unwrap();
    let (e2, later) = (pos(&again(empty2, 0)), pos(&again(empty2, 1)));
    assert_eq!(later, e2 + 1, "the empty frame's copy follows it directly");
    for (i, dt) in [(empty, 250_000_000), (several, 90_000_000)] {
        assert!(pos(&again(i, dt)) > pos(&clean[i]) + 3, "not consecutive");
    }
    (clean, dup, n)
}

fn row_bits(out: &ReplayOutput) -> Vec<Vec<u64>> {
    out.steps
        .iter()
        .map(|s| {
            let r = &s.row;
            let mut v: Vec<u64> = [r.p, r.v, r.a, r.pred_p, r.sigma_p]
                .iter()
                .flatten()
                .map(|x| x.to_bits())
                .collect();
            v.extend([r.t_ns as u64, r.pred_t_ns as u64]);
            v.extend(s.pos_cov.iter().map(|x| x.to_bits()));
            v
        })
        .collect()
}

fn replay_csv(path: &Path, records: &[ObservationRecord]) -> ReplayOutput {
    write_observations(path, records).unwrap();
    let read = read_observations(path).unwrap();
    assert_eq!(read.len(), records.len(), "one message per delivery");
    replay(
        read.iter().map(|r| &r.observation),
        &FilterConfig::default(),
        ReplayOptions::default(),
    )
    .unwrap()
}

#[test]
fn csv_replay_counts_and_drops_repeated_deliveries() {
    let (clean, dup, n) = streams();
    let a = replay_csv(&tmp("clean.csv"), &clean);
    let b = replay_csv(&tmp("dup.csv"), &dup);
    assert!(a.steps.len() > 300, "{} estimates", a.steps.len());
    assert_eq!((a.duplicates, a.too_late), (0, 0));
    assert_eq!((b.duplicates, b.too_late), (n, 0));
    assert!(row_bits(&a) == row_bits(&b), "estimates differ");
    assert_eq!(a.steps, b.steps);
    assert_eq!(a.camera_counters, b.camera_counters);
}

/// What `fusion-center replay --mcap` does with a recording: every sample through the service
/// logic; the published tracks and the duplicates counted.
fn replay_mcap(path: &Path, records: &[ObservationRecord]) -> (Vec<TrackEstimate>, u64) {
    let mut rec = Recorder::create(path).unwrap();
    for r in records {
        let key = protocol::keys::obs_key("default", r.observation.camera.as_str());
        let raw = protocol::wire::encode(&r.observation).unwrap();
        rec.observation(r.t_arrival_ns as u64, &key, &raw, None)
            .unwrap();
    }
    rec.finish().unwrap();
    let recording = read_recording(path).unwrap();
    assert_eq!(recording.observations.len(), records.len());
    let mut fusion = Fusion::new(&FusionConfig::default(), "replay", 5.0).unwrap();
    let mut tracks = Vec::new();
    for (t, key, raw) in &recording.observations {
        match fusion.handle(key, raw, *t as i64).0 {
            SampleOutcome::Processed(Some(track)) => tracks.push(track),
            SampleOutcome::Processed(None) | SampleOutcome::Duplicate => {}
            other => panic!("{other:?}"),
        }
    }
    let duplicates = fusion.status().cameras.iter().map(|c| c.duplicate).sum();
    (tracks, duplicates)
}

#[test]
fn mcap_replay_counts_and_drops_the_same_repeats() {
    let (clean, dup, n) = streams();
    let (a, da) = replay_mcap(&tmp("clean.mcap"), &clean);
    let (b, db) = replay_mcap(&tmp("dup.mcap"), &dup);
    assert!(a.len() > 300, "{} tracks", a.len());
    assert_eq!((da, db), (0, n));
    let bytes = |t: &[TrackEstimate]| {
        t.iter()
            .map(|x| protocol::wire::encode(x).unwrap())
            .collect::<Vec<_>>()
    };
    assert!(bytes(&a) == bytes(&b), "tracks differ");
}
