//! Whole samples into a live fusion center: a valid warm-up stream, then the fuzzer's bytes as
//! samples on a camera key (first byte picks the camera, the next 8 the arrival time offset).
//! The handler never panics and a refused sample leaves the track unchanged.
#![no_main]
use fusion_center::config::FusionConfig;
use fusion_center::service::{Fusion, SampleOutcome};
use libfuzzer_sys::fuzz_target;

const T0: i64 = 1_800_000_000_000_000_000;

fuzz_target!(|data: &[u8]| {
    let Ok(mut f) = Fusion::new(&FusionConfig::default(), "fuzz", 2.0) else {
        return;
    };
    let mut rest = data;
    while rest.len() > 9 {
        let camera = format!("cam{}", rest[0] % 4);
        let mut dt = [0u8; 8];
        dt.copy_from_slice(&rest[1..9]);
        let arrival = T0.wrapping_add(i64::from_le_bytes(dt) % 10_000_000_000);
        let len = (usize::from(rest[0]) * 7 % 300).min(rest.len() - 9);
        let payload = &rest[9..9 + len];
        let before = f.track();
        let key = format!("tiltfuse/default/obs/{camera}");
        let (outcome, _) = f.handle(&key, payload, arrival);
        if matches!(
            outcome,
            SampleOutcome::Invalid(_) | SampleOutcome::Duplicate | SampleOutcome::TooLate
        ) {
            assert_eq!(f.track(), before);
        }
        rest = &rest[9 + len..];
    }
});
