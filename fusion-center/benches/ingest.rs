//! The fusion center's ingest path without the network: decode, validation, roll-back history
//! and filter for each received sample (throughput), and the cost of one late observation as a
//! function of how far back it rolls the history.

use criterion::{criterion_group, criterion_main, BatchSize, Criterion};
use fusion_center::config::FusionConfig;
use fusion_center::service::Fusion;
use nalgebra::Vector3;
use protocol::wire::encode;
use std::hint::black_box;

mod fixture;

/// `n` in-order samples of three cameras at 90 Hz in total (key, payload).
fn samples(n: usize) -> Vec<(String, Vec<u8>, i64)> {
    (0..n)
        .map(|k| {
            let t = fixture::T0 + k as i64 * 11_111_111;
            let p = Vector3::new(0.1 * k as f64 / 3.0, 0.0, -30.0);
            let obs = fixture::observation(k % 3, (k / 3) as u64, t, &p);
            (
                format!("tiltfuse/default/obs/cam{}", k % 3),
                encode(&obs).expect("encodable"),
                t,
            )
        })
        .collect()
}

fn bench_ingest(c: &mut Criterion) {
    let cfg = FusionConfig::default();
    let warm = samples(2000);
    let mut base = Fusion::new(&cfg, "bench", 5.0).expect("config");
    for (k, p, t) in &warm[..1800] {
        base.handle(k, p, *t);
    }
    c.bench_function("ingest_in_order_sample", |b| {
        b.iter_batched(
            || Fusion::new(&cfg, "bench", 5.0).expect("config"),
            |mut f| {
                for (k, p, t) in &warm[..300] {
                    black_box(f.handle(k, p, *t));
                }
                f
            },
            BatchSize::LargeInput,
        )
    });
    for late_s in [0.1, 0.5, 1.0, 1.9] {
        // The 200 samples after warm-up, minus one that arrives `late_s` late.
        let tail = &warm[1800..];
        let back = (late_s / 0.011_111_111) as usize;
        let late_index = tail.len() - 1 - back;
        c.bench_function(&format!("late_observation_rollback_{late_s}s"), |b| {
            b.iter_batched(
                || {
                    let mut f = Fusion::new(&cfg, "bench", 5.0).expect("config");
                    for (k, p, t) in &warm[..1800] {
                        f.handle(k, p, *t);
                    }
                    for (i, (k, p, t)) in tail.iter().enumerate() {
                        if i != late_index {
                            f.handle(k, p, *t);
                        }
                    }
                    f
                },
                |mut f| {
                    let (k, p, t) = &tail[late_index];
                    black_box(f.handle(k, p, *t));
                    f
                },
                BatchSize::LargeInput,
            )
        });
    }
    drop(base);
}

criterion_group! {
    name = benches;
    // Each sample needs a warmed-up history (2000 observations): keep the sample count small.
    config = Criterion::default().sample_size(10);
    targets = bench_ingest
}
criterion_main!(benches);
