//! The multi-target tracker in the service (`[multi] enabled = true`): beside the single
//! track, the confirmed tracks of two targets with stable IDs, out of order as in order, and
//! off by default.

use fusion_center::config::FusionConfig;
use fusion_center::service::{Fusion, SampleOutcome};
use nalgebra::Vector3;
use protocol::geometry::bearing_range;
use protocol::{Detection, Measured, ObjectClass, Observation};

mod common;
use common::observations;

/// A second target hovering 10 m from the circle's centre, seen by every camera in every
/// frame (exact bearing and range): the frames of `observations` with one more detection.
fn two_targets() -> Vec<Observation> {
    let hover = Vector3::new(8.0, -6.0, -26.0);
    observations(150, 4)
        .into_iter()
        .map(|mut o| {
            let b = bearing_range(&o.nominal_pose().cam_from_world(&hover));
            o.detections.push(Detection {
                az: Measured::new(b.az, 1e-3),
                el: Measured::new(b.el, 1e-3),
                range: Some(Measured::new(b.range, 1.0)),
                roll: None,
                pitch: None,
                pitch_abs: None,
                confidence: 0.9,
                class: ObjectClass::Uav,
            });
            o
        })
        .collect()
}

/// `(arrival ns, key, payload)`: 40–90 ms of delay, so that cameras overtake each other.
fn samples(obs: &[Observation]) -> Vec<(i64, String, Vec<u8>)> {
    let mut s: Vec<_> = obs
        .iter()
        .enumerate()
        .map(|(i, o)| {
            let arrival = o.t_capture.ns() + 40_000_000 + (i as i64 * 7_919_003) % 50_000_000;
            let key = protocol::keys::obs_key("default", o.camera.as_str());
            (arrival, key, protocol::wire::encode(o).unwrap())
        })
        .collect();
    s.sort_by_key(|x| x.0);
    s
}

/// [`samples`] in capture order.
fn capture_ordered(obs: &[Observation]) -> Vec<(i64, String, Vec<u8>)> {
    let mut s = samples(obs);
    s.sort_by_key(|(_, _, raw)| {
        protocol::wire::decode_observation(raw)
            .unwrap()
            .t_capture
            .ns()
    });
    s
}

fn multi_config() -> FusionConfig {
    let mut cfg = FusionConfig::default();
    cfg.multi.enabled = true;
    cfg
}

/// Two targets give two confirmed tracks whose IDs do not change once both are confirmed; the
/// list is the same whether the samples arrive in capture order or overtake each other (the
/// multi-target tracker rolls back with the single filter); the single track is still there.
#[test]
fn the_service_publishes_every_confirmed_track_with_its_id() {
    let obs = two_targets();
    let run = |samples: &[(i64, String, Vec<u8>)]| {
        let mut fusion = Fusion::new(&multi_config(), "multi", 5.0).unwrap();
        let mut ids_seen = Vec::new();
        for (t, key, raw) in samples {
            let (outcome, _) = fusion.handle(key, raw, *t);
            assert!(
                matches!(outcome, SampleOutcome::Processed(_)),
                "{outcome:?}"
            );
            let list = fusion.tracks().expect("the multi-target tracker runs");
            if list.tracks.len() == 2 {
                ids_seen.push(list.tracks.iter().map(|t| t.id).collect::<Vec<_>>());
            }
        }
        assert!(
            fusion.track().is_some(),
            "the single track is still published"
        );
        // The status's multi-target part (schema v5) counts the same tracks.
        let multi = fusion.status().multi.expect("the multi-target status");
        assert_eq!((multi.confirmed, multi.tentative), (2, 0), "{multi:?}");
        assert_eq!(multi.counters, fusion.multi_tracker().unwrap().counters());
        assert_eq!(multi.counters.frames, samples.len() as u64);
        assert!(multi.counters.confirmations >= 2, "{multi:?}");
        (fusion.tracks().unwrap(), ids_seen)
    };
    let in_order = capture_ordered(&obs);
    let (list, ids) = run(&in_order);
    assert_eq!(list.tracks.len(), 2, "{list:?}");
    assert!(ids.len() > 300, "two tracks at {} frames", ids.len());
    assert!(ids.windows(2).all(|w| w[0] == w[1]), "IDs changed");
    let hover = Vector3::new(8.0, -6.0, -26.0);
    assert!(list.tracks.iter().any(|t| {
        let p = Vector3::from(t.estimate.state[..3].try_into().unwrap_or([0.0; 3]));
        (p - hover).norm() < 1.0
    }));
    let (shuffled, _) = run(&samples(&obs));
    assert_eq!(shuffled, list, "out of order differs from in order");
    // Taken to a thread of its own (as the service runs it) and fed in bursts: the same tracks.
    let mut forwarding = Fusion::new(&multi_config(), "multi", 5.0).unwrap();
    let mut taken = forwarding
        .take_multi()
        .expect("the multi-target tracker runs");
    let mut pending = Vec::new();
    for (k, (t, key, raw)) in samples(&obs).iter().enumerate() {
        let prepared = forwarding.intake().prepare(key, raw);
        if let Ok(o) = forwarding.admit(prepared, *t) {
            forwarding.apply(&o);
            pending.push(o);
        }
        if k % 5 == 4 {
            taken.push_all(std::mem::take(&mut pending));
        }
    }
    assert!(forwarding.tracks().is_none(), "the tracker is elsewhere");
    taken.push_all(pending);
    let estimates: Vec<_> = list
        .tracks
        .iter()
        .map(|t| (t.id, t.estimate.clone()))
        .collect();
    assert_eq!(taken.tracker().estimates(), estimates);
    // The wire form decodes back.
    let bytes = protocol::wire::encode(&list).unwrap();
    assert_eq!(protocol::wire::decode_track_list(&bytes).unwrap(), list);
}

/// Off by default: no list, no multi-target tracker.
#[test]
fn the_multi_target_tracker_is_off_by_default() {
    let fusion = Fusion::new(&FusionConfig::default(), "single", 5.0).unwrap();
    assert!(fusion.tracks().is_none() && fusion.multi_tracker().is_none());
    assert_eq!(fusion.status().multi, None);
}

/// A restarted fusion center continues the multi-target tracks from its snapshot: the same IDs
/// and, once the restart's frames are through, the tracks of an uninterrupted run (the birth
/// pool is not kept, so the two may differ only by tentative tracks). A snapshot without
/// multi-target tracks, or a fusion center with the tracker off, starts them anew.
#[test]
fn the_snapshot_carries_the_multi_target_tracks() {
    let obs = two_targets();
    let in_order = capture_ordered(&obs);
    let mut whole = Fusion::new(&multi_config(), "multi", 5.0).unwrap();
    for (t, key, raw) in &in_order {
        whole.handle(key, raw, *t);
    }
    let half = in_order.len() / 2;
    let mut first = Fusion::new(&multi_config(), "multi", 5.0).unwrap();
    for (t, key, raw) in &in_order[..half] {
        first.handle(key, raw, *t);
    }
    let before = first.tracks().unwrap();
    assert_eq!(before.tracks.len(), 2, "{before:?}");
    let snap = first.snapshot();
    let bytes = snap.encode().unwrap();
    let snap =
        fusion_center::snapshot::Snapshot::decode(&bytes, std::path::Path::new("s")).unwrap();
    assert_eq!(snap.multi.as_ref().map(|m| m.tracks()), Some(2));
    let mut second = Fusion::new(&multi_config(), "multi", 5.0).unwrap();
    second.restore(snap.clone()).unwrap();
    assert_eq!(second.tracks().unwrap(), before, "restored as written");
    for (t, key, raw) in &in_order[half..] {
        second.handle(key, raw, *t);
    }
    let (a, b) = (second.tracks().unwrap(), whole.tracks().unwrap());
    let ids = |l: &protocol::TrackList| l.tracks.iter().map(|t| t.id).collect::<Vec<_>>();
    assert_eq!(ids(&a), ids(&b));
    assert_eq!(ids(&a), ids(&before), "the restart kept the IDs");
    for (x, y) in a.tracks.iter().zip(&b.tracks) {
        let d = (0..3)
            .map(|k| (x.estimate.state[k] - y.estimate.state[k]).powi(2))
            .sum::<f64>()
            .sqrt();
        assert!(d < 0.05, "track {}: {d} m from the uninterrupted run", x.id);
    }
    // Off: the multi-target part is ignored; a single-target snapshot: tracks begin anew.
    let mut off = Fusion::new(&FusionConfig::default(), "single", 5.0).unwrap();
    off.restore(snap.clone()).unwrap();
    assert!(off.tracks().is_none());
    let mut fresh = Fusion::new(&multi_config(), "multi", 5.0).unwrap();
    fresh.restore(off.snapshot()).unwrap();
    assert!(fresh.tracks().is_none_or(|l| l.tracks.is_empty()));
}
