//! One camera frame of the multi-target tracker with eight confirmed tracks: the gate costs of
//! eight detections against eight tracks, the two-stage assignment and eight updates (issue 15
//! asks ≤ 100 µs), with range and tilt as the edge sends them.

use criterion::{criterion_group, criterion_main, BatchSize, Criterion};
use fusion_center::multi::{Association, MultiConfig, MultiTracker, TrackStatus};
use fusion_center::FilterConfig;
use nalgebra::Vector3;
use protocol::Observation;
use std::hint::black_box;

mod fixture;
use fixture::{bench_step, observation, T0};

const TARGETS: usize = 8;

/// Target `i` at time step `k`: a 4 × 2 grid 15 m apart, all flying north at 3 m/s.
fn target(i: usize, k: u64) -> Vector3<f64> {
    Vector3::new(
        -22.5 + 15.0 * (i % 4) as f64 + 0.033 * k as f64,
        -7.5 + 15.0 * (i / 4) as f64,
        -30.0,
    )
}

/// Camera `cam`'s frame at step `k` with one detection per target.
fn frame(cam: usize, k: u64, t: i64) -> Observation {
    let mut obs = observation(cam, k, t, &target(0, k));
    for i in 1..TARGETS {
        let o = observation(cam, k, t, &target(i, k));
        obs.detections.extend(o.detections);
    }
    obs
}

/// Eight confirmed tracks after 270 frames under `association`, and the next frame.
fn warmed_up(association: Association) -> (MultiTracker, Observation) {
    // Each track is the single adaptive filter whatever `process.model` says.
    let multi = MultiConfig {
        association,
        ..MultiConfig::default()
    };
    let mut tracker = MultiTracker::new(FilterConfig::default(), multi).expect("valid config");
    let mut t = T0;
    let mut k = 0u64;
    for _ in 0..270 {
        tracker
            .process(&frame((k % 3) as usize, k, t))
            .expect("valid observation");
        t += 11_111_111;
        k += 1;
    }
    let confirmed = tracker
        .tracks()
        .iter()
        .filter(|tr| tr.status() == TrackStatus::Confirmed)
        .count();
    assert_eq!(
        confirmed, TARGETS,
        "the fixture must hold eight confirmed tracks"
    );
    (tracker, frame((k % 3) as usize, k, t))
}

/// One frame of eight targets: gate costs, association and the eight updates, with GNN (the
/// default) and with JPDA* (mixture updates).
fn bench_multi(c: &mut Criterion) {
    for (name, association) in [
        ("multi_frame_8_targets_3cam", Association::Gnn),
        (
            "multi_frame_8_targets_3cam_jpda_star",
            Association::JpdaStar,
        ),
    ] {
        let (tracker, obs) = warmed_up(association);
        bench_step(c, name, &tracker, BatchSize::SmallInput, |tr| {
            tr.process(black_box(&obs)).ok()
        });
    }
}

criterion_group!(benches, bench_multi);
criterion_main!(benches);
