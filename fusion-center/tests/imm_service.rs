//! The IMM bank in the service (`[filter.process] model = "imm"`): out-of-order arrivals,
//! the snapshot a restarted process continues from, and the status, as for the single filter.

use fusion_center::config::{FusionConfig, ManeuverModel};
use fusion_center::estimator::EstimatorState;
use fusion_center::service::{Fusion, SampleOutcome};
use fusion_center::snapshot::Snapshot;
use protocol::TrackEstimate;
use std::path::Path;

mod common;
use common::observations;

fn imm_config() -> FusionConfig {
    let mut cfg = FusionConfig::default();
    cfg.filter.process.model = ManeuverModel::Imm;
    cfg
}

/// `(arrival ns, key, payload)` in arrival order: 40–90 ms of network delay, so that
/// messages of different cameras overtake each other and the history rolls back.
fn samples() -> Vec<(i64, String, Vec<u8>)> {
    let mut s: Vec<(i64, String, Vec<u8>)> = observations(120, 3)
        .into_iter()
        .enumerate()
        .map(|(i, o)| {
            let arrival = o.t_capture.ns() + 40_000_000 + (i as i64 * 7_919_003) % 50_000_000;
            let key = protocol::keys::obs_key("default", o.camera.as_str());
            (arrival, key, protocol::wire::encode(&o).unwrap())
        })
        .collect();
    s.sort_by_key(|x| x.0);
    s
}

fn feed(fusion: &mut Fusion, samples: &[(i64, String, Vec<u8>)]) -> Vec<TrackEstimate> {
    let mut tracks = Vec::new();
    for (t, key, raw) in samples {
        match fusion.handle(key, raw, *t).0 {
            SampleOutcome::Processed(Some(track)) => tracks.push(track),
            SampleOutcome::Processed(None) => {}
            other => panic!("{other:?}"),
        }
    }
    tracks
}

#[test]
fn an_imm_fusion_center_tracks_rolls_back_and_continues_from_its_snapshot() {
    let all = samples();
    let (first, second) = all.split_at(all.len() / 2);
    let mut fusion = Fusion::new(&imm_config(), "imm", 5.0).unwrap();
    let tracks = feed(&mut fusion, first);
    assert!(tracks.len() > 100, "{} tracks", tracks.len());
    let status = fusion.status();
    assert!(status.has_track);
    assert!(status.rollbacks > 0, "the arrivals were out of order");
    assert_eq!(status.cameras.len(), 3);
    // The snapshot holds the whole bank and survives its file encoding.
    let snap = fusion.snapshot();
    let EstimatorState::Imm(bank) = &snap.tracker else {
        panic!("an IMM fusion center wrote a single-filter snapshot")
    };
    assert_eq!(bank.models.len(), 3);
    assert!((bank.mu.iter().sum::<f64>() - 1.0).abs() < 1e-9);
    let snap = Snapshot::decode(&snap.encode().unwrap(), Path::new("snap")).unwrap();
    // A restarted process continues from it exactly as the one that wrote it.
    let mut restarted = Fusion::new(&imm_config(), "imm", 5.0).unwrap();
    restarted.restore(snap.clone()).unwrap();
    let bits = |t: &[TrackEstimate]| {
        t.iter()
            .map(|x| protocol::wire::encode(x).unwrap())
            .collect::<Vec<_>>()
    };
    // The first arrivals of the second half may be older than the snapshot's state (too
    // late for the restarted process, a roll-back for the other): compare from there on.
    let snap_t = snap.tracker.time().unwrap().ns();
    let fresh: Vec<_> = second
        .iter()
        .skip_while(|(_, _, raw)| {
            protocol::wire::decode_observation(raw)
                .map(|o| o.t_capture.ns() <= snap_t)
                .unwrap_or(false)
        })
        .cloned()
        .collect();
    assert!(fresh.len() > 100);
    let (a, b) = (feed(&mut fusion, &fresh), feed(&mut restarted, &fresh));
    assert!(a.len() > 100);
    assert!(bits(&a) == bits(&b), "the restarted bank's tracks differ");
    // The single filter refuses the bank's snapshot (another configuration).
    let mut single_cfg = FusionConfig::default();
    single_cfg.filter.process.model = ManeuverModel::Adaptive;
    let mut single = Fusion::new(&single_cfg, "single", 5.0).unwrap();
    assert!(single.restore(snap).is_err());
}
