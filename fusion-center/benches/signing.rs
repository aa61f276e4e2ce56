//! Cost of observation signatures: signing one observation payload (edge node) and verifying
//! it (fusion center, before decoding).

use criterion::{criterion_group, criterion_main, Criterion};
use nalgebra::Vector3;
use protocol::signing::{CameraKey, CameraSigner};
use protocol::wire::encode;
use std::hint::black_box;

mod fixture;

fn bench_signing(c: &mut Criterion) {
    let obs = fixture::observation(0, 1, fixture::T0, &Vector3::new(0.0, 0.0, -30.0));
    let payload = encode(&obs).expect("encodable");
    let signer = CameraSigner::from_seed(&[7; 32]);
    let key = CameraKey::from_hex(&signer.public_hex(), "bench").expect("key");
    let signed = signer.sign(payload.clone());
    c.bench_function("sign_observation", |b| {
        b.iter(|| black_box(signer.sign(black_box(payload.clone()))))
    });
    c.bench_function("verify_observation", |b| {
        b.iter(|| black_box(key.verify(black_box(&signed)).map(|body| body.len())))
    });
}

criterion_group!(benches, bench_signing);
criterion_main!(benches);
