//! Hostile input (issue 6, step 3): random bytes, truncated payloads, wrong versions, NaN/∞ in
//! any field, timestamps at the i64 limits and far in the past or future, spoofed and unknown
//! cameras, huge detection lists — interleaved with a real stream, through the fusion center's
//! sample handler. It never panics, no bad sample reaches the filter (the track is bit-for-bit
//! that of the clean stream), and every one is counted, by reason.

mod common;

use common::{observations, T0};
use fusion_center::config::FusionConfig;
use fusion_center::service::{Fusion, SampleOutcome};
use proptest::prelude::*;
use protocol::keys::obs_key;
use protocol::observation::MAX_DETECTIONS;
use protocol::wire::{decode_observation, encode, SCHEMA_VERSION};
use protocol::{Detection, Measured, Observation, Seq};

const FRAMES: u64 = 40;
const ARRIVAL_DELAY_NS: i64 = 40_000_000;

/// One hostile sample, built from the valid observation it is inserted after.
#[derive(Debug, Clone)]
enum Hostile {
    RandomBytes(Vec<u8>),
    Truncated(usize),
    WrongVersion(u8),
    NonFinite(usize, f64),
    CaptureTime(i64),
    OtherCamera,
    UnknownKey(usize),
    HugeDetections(usize),
}

fn hostile() -> impl Strategy<Value = Hostile> {
    let non_finite = prop_oneof![Just(f64::NAN), Just(f64::INFINITY), Just(f64::NEG_INFINITY)];
    let times = prop_oneof![
        Just(i64::MIN),
        Just(-1i64),
        Just(0i64),
        Just(i64::MAX),
        Just(T0 - 86_400_000_000_000),
        Just(T0 + 86_400_000_000_000),
    ];
    prop_oneof![
        proptest::collection::vec(any::<u8>(), 0..200).prop_map(Hostile::RandomBytes),
        (0usize..200).prop_map(Hostile::Truncated),
        any::<u8>()
            .prop_filter("another version", |v| *v != SCHEMA_VERSION)
            .prop_map(Hostile::WrongVersion),
        (0usize..14, non_finite).prop_map(|(f, v)| Hostile::NonFinite(f, v)),
        times.prop_map(Hostile::CaptureTime),
        Just(Hostile::OtherCamera),
        (0usize..4).prop_map(Hostile::UnknownKey),
        ((MAX_DETECTIONS + 1)..2000).prop_map(Hostile::HugeDetections),
    ]
}

/// A detection on the optical axis with bearing only.
fn bare_detection() -> Detection {
    Detection {
        az: Measured::new(0.0, 1e-3),
        el: Measured::new(0.0, 1e-3),
        range: None,
        roll: None,
        pitch: None,
        pitch_abs: None,
        confidence: 0.9,
        class: protocol::ObjectClass::Uav,
    }
}

/// Sets field `f` of a copy of `o` to `v`.
fn poison(o: &Observation, f: usize, v: f64) -> Observation {
    let mut o = o.clone();
    if o.detections.is_empty() {
        o.detections.push(bare_detection());
    }
    let d = &mut o.detections[0];
    match f {
        0 => d.az.value = v,
        1 => d.az.sigma = v,
        2 => d.el.value = v,
        3 => d.el.sigma = v,
        4 => d.range = Some(Measured::new(v, 1.0)),
        5 => d.roll = Some(Measured::new(v, 0.03)),
        6 => d.pitch = Some(Measured::new(0.1, v)),
        7 => d.pitch_abs = Some(Measured::new(v, 0.05)),
        8 => d.confidence = v,
        9 => o.cam_position[0] = v,
        10 => o.cam_position[2] = v,
        11 => o.world_from_cam[0] = v,
        12 => o.world_from_cam[3] = v,
        _ => d.range = Some(Measured::new(50.0, v)),
    }
    o
}

/// The key and payload of a hostile sample (`None` when it would be a valid observation).
fn sample(h: &Hostile, after: &Observation, seq: u64) -> Option<(String, Vec<u8>)> {
    let key = |o: &Observation| obs_key("default", o.camera.as_str());
    let fresh = |o: &Observation| {
        let mut o = o.clone();
        o.seq = Seq(seq);
        o
    };
    let out = match h {
        Hostile::RandomBytes(b) => (key(after), b.clone()),
        Hostile::Truncated(cut) => {
            let bytes = encode(&fresh(after)).unwrap();
            (key(after), bytes[..(*cut).min(bytes.len() - 1)].to_vec())
        }
        Hostile::WrongVersion(v) => {
            let mut bytes = encode(&fresh(after)).unwrap();
            bytes[0] = *v;
            (key(after), bytes)
        }
        Hostile::NonFinite(f, v) => (key(after), encode(&poison(&fresh(after), *f, *v)).unwrap()),
        Hostile::CaptureTime(t) => {
            let mut o = fresh(after);
            o.t_capture = protocol::CaptureTime(*t);
            (key(after), encode(&o).unwrap())
        }
        Hostile::OtherCamera => {
            let o = fresh(after);
            let other = if o.camera.as_str() == "cam0" {
                "cam1"
            } else {
                "cam0"
            };
            (obs_key("default", other), encode(&o).unwrap())
        }
        Hostile::UnknownKey(k) => {
            let mut o = fresh(after);
            let key = match k {
                0 => {
                    o.camera = protocol::CameraId::new("ghost");
                    obs_key("default", "ghost")
                }
                1 => "tiltfuse/default/track".to_string(),
                2 => "tiltfuse/other-site/obs/cam0".to_string(),
                _ => "tiltfuse/default/obs/cam0/extra".to_string(),
            };
            (key, encode(&o).unwrap())
        }
        Hostile::HugeDetections(n) => {
            let mut o = fresh(after);
            let d = o.detections.first().cloned().unwrap_or_else(bare_detection);
            o.detections = vec![d; *n];
            (key(after), encode(&o).unwrap())
        }
    };
    // A random byte string could, in principle, be a valid observation: that is not hostile.
    let valid_elsewhere =
        decode_observation(&out.1).is_ok() && matches!(h, Hostile::RandomBytes(_));
    (!valid_elsewhere).then_some(out)
}

fn config() -> FusionConfig {
    FusionConfig {
        cameras: vec!["cam0".into(), "cam1".into(), "cam2".into()],
        ..FusionConfig::default()
    }
}

fn feed(f: &mut Fusion, o: &Observation) -> SampleOutcome {
    let arrival = o.t_capture.ns() + ARRIVAL_DELAY_NS;
    f.handle(
        &obs_key("default", o.camera.as_str()),
        &encode(o).unwrap(),
        arrival,
    )
    .0
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(48))]

    #[test]
    fn hostile_samples_are_counted_and_never_reach_the_filter(
        attacks in proptest::collection::vec((1usize..(3 * FRAMES as usize), hostile()), 1..30)
    ) {
        let valid = observations(FRAMES, 5);
        let mut clean = Fusion::new(&config(), "fusion", 2.0).unwrap();
        for o in &valid {
            feed(&mut clean, o);
        }
        let mut attacked = Fusion::new(&config(), "fusion", 2.0).unwrap();
        let mut injected = 0u64;
        for (i, o) in valid.iter().enumerate() {
            feed(&mut attacked, o);
            for (k, (_, h)) in attacks.iter().enumerate().filter(|(_, (at, _))| *at == i) {
                let Some((key, bytes)) = sample(h, o, 1_000_000_000 + k as u64) else { continue };
                let arrival = o.t_capture.ns() + ARRIVAL_DELAY_NS;
                let (outcome, _) = attacked.handle(&key, &bytes, arrival);
                prop_assert!(
                    matches!(outcome, SampleOutcome::Invalid(_) | SampleOutcome::TooLate),
                    "{h:?} on {key} was {outcome:?}"
                );
                injected += 1;
            }
        }
        // Bit-for-bit the clean stream's track.
        prop_assert_eq!(attacked.track(), clean.track());
        // Every hostile sample is counted as refused (by reason) or too late.
        let (a, c) = (attacked.status(), clean.status());
        let refused = |s: &protocol::status::FusionStatus| {
            s.cameras.iter().map(|c| c.invalid + c.too_late).sum::<u64>()
        };
        prop_assert_eq!(refused(&a) - refused(&c), injected);
        for cam in &a.cameras {
            prop_assert_eq!(
                cam.received,
                cam.fused + cam.gated + cam.too_late + cam.duplicate + cam.invalid,
                "accounting of {}", cam.camera
            );
            prop_assert_eq!(cam.rejected.values().sum::<u64>(), cam.invalid);
        }
    }
}

/// Each kind of refusal is counted under its own reason.
#[test]
fn rejections_are_counted_by_reason() {
    let valid = observations(3, 1);
    let o = &valid[0];
    let mut f = Fusion::new(&config(), "fusion", 2.0).unwrap();
    feed(&mut f, o);
    let cases = [
        (Hostile::RandomBytes(vec![]), "malformed"),
        (Hostile::WrongVersion(SCHEMA_VERSION + 1), "version"),
        (Hostile::NonFinite(0, f64::NAN), "invalid_value"),
        (Hostile::HugeDetections(500), "invalid_value"),
        (Hostile::CaptureTime(0), "invalid_value"),
        (Hostile::CaptureTime(i64::MAX), "future_time"),
        (Hostile::OtherCamera, "camera_mismatch"),
        (Hostile::UnknownKey(0), "unknown_camera"),
    ];
    for (k, (h, _)) in cases.iter().enumerate() {
        let (key, bytes) = sample(h, o, 100 + k as u64).unwrap();
        let (outcome, _) = f.handle(&key, &bytes, o.t_capture.ns() + ARRIVAL_DELAY_NS);
        assert!(
            matches!(outcome, SampleOutcome::Invalid(_)),
            "{h:?}: {outcome:?}"
        );
    }
    let status = f.status();
    let mut counts = std::collections::BTreeMap::<String, u64>::new();
    for c in &status.cameras {
        for (r, n) in &c.rejected {
            *counts.entry(r.clone()).or_default() += n;
        }
    }
    for (_, reason) in &cases {
        assert!(
            counts.contains_key(*reason),
            "{reason} not counted: {counts:?}"
        );
    }
    assert_eq!(counts["invalid_value"], 3);
    // Unknown cameras share one row, whatever id they invent.
    assert!(status.cameras.iter().any(|c| c.camera == "?"));
    assert!(!status.cameras.iter().any(|c| c.camera == "ghost"));
}

/// Signed cameras: valid signatures fuse exactly as the unsigned stream does; unsigned, forged,
/// tampered and replayed observations are refused and counted; a restarted camera (sequence
/// from 0 again, newer capture times) is accepted.
#[test]
fn signed_observations_verify_and_forgeries_and_replays_are_refused() {
    use protocol::signing::CameraSigner;
    let valid = observations(20, 2);
    let signers: std::collections::BTreeMap<String, CameraSigner> = (0..3u8)
        .map(|i| (format!("cam{i}"), CameraSigner::from_seed(&[i + 1; 32])))
        .collect();
    let mut cfg = config();
    cfg.signing.public_keys = signers
        .iter()
        .map(|(c, s)| (c.clone(), s.public_hex()))
        .collect();
    cfg.signing.replay_window = 8;
    let mut signed = Fusion::new(&cfg, "fusion", 2.0).unwrap();
    let mut plain = Fusion::new(&config(), "fusion", 2.0).unwrap();
    for o in &valid {
        feed(&mut plain, o);
        let bytes = signers[o.camera.as_str()].sign(encode(o).unwrap());
        let arrival = o.t_capture.ns() + ARRIVAL_DELAY_NS;
        let (out, _) = signed.handle(&obs_key("default", o.camera.as_str()), &bytes, arrival);
        assert!(matches!(out, SampleOutcome::Processed(_)), "{out:?}");
    }
    assert_eq!(signed.track(), plain.track());

    let cam0: Vec<&Observation> = valid
        .iter()
        .filter(|o| o.camera.as_str() == "cam0")
        .collect();
    let newest = cam0[cam0.len() - 1];
    let arrival = newest.t_capture.ns() + ARRIVAL_DELAY_NS;
    let key = obs_key("default", "cam0");
    let mut fresh = newest.clone();
    fresh.seq = Seq(10_000);
    fresh.t_capture = newest.t_capture.plus_seconds(0.01);
    let mut tampered = signers["cam0"].sign(encode(&fresh).unwrap());
    tampered[5] ^= 0x40;
    let attempts = [
        encode(&fresh).unwrap(),                        // unsigned
        signers["cam1"].sign(encode(&fresh).unwrap()),  // another camera's key
        tampered,                                       // altered after signing
        signers["cam0"].sign(encode(cam0[0]).unwrap()), // an old capture, re-sent
    ];
    for bytes in &attempts {
        let (out, _) = signed.handle(&key, bytes, arrival);
        assert!(matches!(out, SampleOutcome::Invalid(_)), "{out:?}");
    }
    let status = signed.status();
    let c = status.cameras.iter().find(|c| c.camera == "cam0").unwrap();
    assert_eq!(c.rejected.get("unsigned"), Some(&1), "{:?}", c.rejected);
    assert_eq!(c.rejected.get("forged"), Some(&2), "{:?}", c.rejected);
    assert_eq!(c.rejected.get("replayed"), Some(&1), "{:?}", c.rejected);
    assert_eq!(
        signed.track(),
        plain.track(),
        "nothing refused reached the filter"
    );
    // The camera restarts: sequence 0 again, but a newer capture time.
    let mut restarted = fresh.clone();
    restarted.seq = Seq(0);
    let (out, _) = signed.handle(
        &key,
        &signers["cam0"].sign(encode(&restarted).unwrap()),
        arrival,
    );
    assert!(matches!(out, SampleOutcome::Processed(_)), "{out:?}");
}
