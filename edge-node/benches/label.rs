//! Per-frame cost of the labeling pipeline (`edge-node label`) at 1920×1080: pass 1's motion
//! detector (MOG2 + morphology + contours) with candidate merging on a frame with a moving
//! drone-sized blob, and pass 2's JPEG encoding of a dataset image (decode is the video
//! codec's and is measured by the `frame` bench at 640×360). The whole-run figure comes from
//! `edge-node label` itself, which prints frames per second.

use criterion::{criterion_group, criterion_main, Criterion};
use edge_node::config::MotionConfig;
use edge_node::label::track::{merge_close, Candidate};
use edge_node::motion::MotionDetector;
use opencv::core::{Mat, Point, Scalar, Size, Vector, CV_8UC3};
use opencv::imgcodecs;
use opencv::imgproc;
use std::hint::black_box;

const W: i32 = 1920;
const H: i32 = 1080;

/// A sky with a dark 60×20 px ellipse at frame `k`'s position (moving 6 px per frame).
fn frame(k: i32) -> Mat {
    let mut m =
        Mat::new_rows_cols_with_default(H, W, CV_8UC3, Scalar::new(225.0, 200.0, 170.0, 0.0))
            .expect("frame");
    imgproc::ellipse(
        &mut m,
        Point::new(400 + 6 * (k % 200), 500),
        Size::new(30, 10),
        15.0,
        0.0,
        360.0,
        Scalar::all(50.0),
        -1,
        imgproc::LINE_AA,
        0,
    )
    .expect("draw");
    m
}

fn bench_label(c: &mut Criterion) {
    let frames: Vec<Mat> = (0..32).map(frame).collect();
    let mut motion = MotionDetector::new(&MotionConfig::default()).expect("MOG2");
    for f in &frames {
        motion.detect(f).expect("warm-up");
    }
    let mut k = 0usize;
    c.bench_function("label_pass1_motion_1080p", |b| {
        b.iter(|| {
            k = (k + 1) % frames.len();
            let blobs = motion.detect(&frames[k]).expect("detect");
            let cands: Vec<Candidate> = blobs.iter().map(Candidate::from).collect();
            black_box(merge_close(&cands, 0.05 * 1080.0))
        })
    });
    let params: Vector<i32> = Vector::from_slice(&[imgcodecs::IMWRITE_JPEG_QUALITY, 95]);
    c.bench_function("label_pass2_jpeg_1080p", |b| {
        b.iter(|| {
            let mut buf = Vector::<u8>::new();
            imgcodecs::imencode(".jpg", &frames[3], &mut buf, &params).expect("encode");
            black_box(buf.len())
        })
    });
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(20);
    targets = bench_label
}
criterion_main!(benches);
