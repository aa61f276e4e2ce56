//! One camera-block update (predict + gate + UKF update, 5-dim observation) of a 3-camera
//! filter with drag and tilt-bias states (25 states), the same for the plain 18-state filter,
//! through a 3-model IMM bank, and in a 100-camera filter.

use criterion::{criterion_group, criterion_main, BatchSize, Criterion};
use fusion_center::config::ManeuverModel;
use fusion_center::FilterConfig;
use nalgebra::Vector3;
use protocol::geometry::{world_from_cam_from_ypr, CameraPose};
use std::hint::black_box;

mod fixture;
use fixture::{bench_step, imm_warmed_up, observation, warmed_up};

/// The single filter (`model = "adaptive"`) of the default configuration.
fn single() -> FilterConfig {
    let mut cfg = FilterConfig::default();
    cfg.process.model = ManeuverModel::Adaptive;
    cfg
}

fn bench_update(c: &mut Criterion) {
    for (name, cfg) in [
        ("update_3cam_25_states", single()),
        (
            "update_3cam_18_states",
            FilterConfig {
                drag_state: false,
                tilt_bias_states: false,
                ..single()
            },
        ),
    ] {
        let (tracker, t) = warmed_up(cfg);
        let obs = observation(0, 1000, t, &Vector3::new(9.0, 0.0, -30.0));
        bench_step(c, name, &tracker, BatchSize::SmallInput, |tr| {
            tr.process(black_box(&obs)).ok()
        });
    }
}

/// The same 25-state update through the joint IMM bank (`model = "imm"`: three whole
/// filters, mixing and the likelihood weights included).
fn bench_update_imm(c: &mut Criterion) {
    let mut cfg = FilterConfig::default();
    cfg.process.model = ManeuverModel::Imm;
    let (bank, t) = imm_warmed_up(cfg);
    let obs = observation(0, 1000, t, &Vector3::new(9.0, 0.0, -30.0));
    bench_step(
        c,
        "update_3cam_25_states_imm3",
        &bank,
        BatchSize::SmallInput,
        |tr| tr.process(black_box(&obs)).ok(),
    );
}

/// The same update through the default estimator, the shared-camera bank (`model =
/// "imm_shared"`): three models of the target states, one sigma-point set, the camera states
/// shared.
fn bench_update_imm_shared(c: &mut Criterion) {
    let (tracker, t) = warmed_up(FilterConfig::default());
    let obs = observation(0, 1000, t, &Vector3::new(9.0, 0.0, -30.0));
    bench_step(
        c,
        "update_3cam_25_states_imm3_shared",
        &tracker,
        BatchSize::SmallInput,
        |tr| tr.process(black_box(&obs)).ok(),
    );
}

/// The same update in a filter of 100 cameras (510 states, as in `sim-net soak`): the dense
/// covariance update dominates.
fn bench_update_100_cameras(c: &mut Criterion) {
    let cfg = FilterConfig {
        max_cameras: 100,
        ..single()
    };
    let (mut tracker, mut t) = warmed_up(cfg);
    let p = Vector3::new(9.0, 0.0, -30.0);
    for k in 3..100u64 {
        let mut o = observation((k % 3) as usize, 1000 + k, t, &p);
        o.camera = protocol::CameraId::new(format!("extra{k}"));
        tracker.process(&o).expect("valid observation");
        t += 1_000_000;
    }
    assert_eq!(tracker.state().len(), 510);
    let obs = observation(0, 2000, t + 10_000_000, &p);
    bench_step(
        c,
        "update_100cam_510_states",
        &tracker,
        BatchSize::LargeInput,
        |tr| tr.process(black_box(&obs)).ok(),
    );
}

fn bench_observation_model(c: &mut Criterion) {
    use fusion_center::observe::{predict_block, BlockState};
    let pose = CameraPose::new(
        Vector3::new(-100.0, 0.0, -1.0),
        world_from_cam_from_ypr(0.1, 0.3, 0.0),
    );
    let s = BlockState {
        p: Vector3::new(10.0, 5.0, -30.0),
        v: Vector3::new(3.0, -2.0, 0.5),
        a: Vector3::new(1.0, 0.5, -0.2),
        attitude_error: Vector3::new(0.01, -0.01, 0.02),
        k_d: 0.1,
        bias: [0.01, 0.02],
    };
    c.bench_function("predict_block", |b| {
        b.iter(|| predict_block(black_box(&pose), black_box(&s), true))
    });
}

criterion_group!(
    benches,
    bench_update,
    bench_update_imm,
    bench_update_imm_shared,
    bench_update_100_cameras,
    bench_observation_model
);
criterion_main!(benches);
