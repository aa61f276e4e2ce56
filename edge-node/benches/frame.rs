//! Per-frame time split of the edge node at the committed model's input size (one thread):
//! capture (decode one frame of an MJPG video), pre-process (resize + letterbox + tensor),
//! inference, post-process (decode + rotated NMS + mapping back), measure + encode (the
//! observation's bytes). Needs the ONNX Runtime library (`eval "$(scripts/setup.sh)"`).

use criterion::{criterion_group, criterion_main, Criterion};
use edge_node::camera::CameraGeometry;
use edge_node::config::{CameraModelConfig, MeasurementConfig, RangeConfig, TiltSettings};
use edge_node::letterbox::Letterbox;
use edge_node::measure::Measurer;
use edge_node::obb::{decode, nms_rotated, to_source, Obb};
use edge_node::yolo::YoloDetector;
use opencv::core::{Mat, Point, Scalar, Size, CV_8UC3};
use opencv::prelude::*;
use opencv::{imgproc, videoio};
use std::hint::black_box;
use std::path::Path;

fn frame() -> Mat {
    let mut m =
        Mat::new_rows_cols_with_default(360, 640, CV_8UC3, Scalar::new(225.0, 200.0, 170.0, 0.0))
            .expect("frame");
    imgproc::ellipse(
        &mut m,
        Point::new(300, 170),
        Size::new(12, 4),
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

fn bench_frame(c: &mut Criterion) {
    let model = Path::new(env!("CARGO_MANIFEST_DIR")).join("../models/drone-obb-640.onnx");
    let f = frame();
    // Capture: decode MJPG frames from a short file written here.
    let video = std::env::temp_dir().join(format!("tiltfuse-bench-{}.avi", std::process::id()));
    {
        let fourcc = videoio::VideoWriter::fourcc('M', 'J', 'P', 'G').expect("fourcc");
        let mut w = videoio::VideoWriter::new(
            video.display().to_string().as_str(),
            fourcc,
            30.0,
            Size::new(640, 360),
            true,
        )
        .expect("writer");
        for _ in 0..60 {
            w.write(&f).expect("write");
        }
        w.release().expect("release");
    }
    let mut cap =
        videoio::VideoCapture::from_file(video.display().to_string().as_str(), videoio::CAP_ANY)
            .expect("capture");
    let mut grabbed = Mat::default();
    c.bench_function("capture_mjpg_640x360", |b| {
        b.iter(|| {
            if !cap.read(&mut grabbed).unwrap_or(false) {
                cap.set(videoio::CAP_PROP_POS_FRAMES, 0.0).expect("rewind");
                cap.read(&mut grabbed).expect("read");
            }
            black_box(&grabbed);
        })
    });
    let _ = std::fs::remove_file(&video);
    // Pre-process alone.
    let lb = Letterbox::new(640, 360, 640, 640).expect("letterbox");
    let mut resized = Mat::default();
    let mut input = vec![0f32; lb.chw_len()];
    c.bench_function("preprocess_640", |b| {
        b.iter(|| {
            imgproc::resize(
                &f,
                &mut resized,
                Size::new(lb.resized_w as i32, lb.resized_h as i32),
                0.0,
                0.0,
                imgproc::INTER_LINEAR,
            )
            .expect("resize");
            let stride = resized.mat_step().first().copied().unwrap_or(0);
            lb.fill_chw(resized.data_bytes().expect("bytes"), stride, &mut input)
                .expect("fill");
            black_box(&input);
        })
    });
    // Inference + post-process through the detector (its own stage timer splits them).
    match YoloDetector::new(&model, None, 1, 0.6, 0.5, 8) {
        Ok(mut det) => {
            c.bench_function("detect_640_total", |b| {
                b.iter(|| black_box(det.detect(&f).expect("detect")))
            });
            let t = det.times;
            println!(
                "last frame: preprocess {:.2} ms, inference {:.2} ms, postprocess {:.2} ms",
                t.preprocess_ms, t.inference_ms, t.postprocess_ms
            );
        }
        Err(e) => eprintln!("skipping inference ({e:#}); run `eval \"$(scripts/setup.sh)\"`"),
    }
    // Post-process alone on a synthetic output with 8400 anchors, 2 % above threshold.
    let anchors = 8400;
    let mut out = vec![0f32; 6 * anchors];
    for a in 0..anchors {
        out[a] = (a % 640) as f32;
        out[anchors + a] = (a / 640 * 40) as f32;
        out[2 * anchors + a] = 24.0;
        out[3 * anchors + a] = 9.0;
        out[4 * anchors + a] = if a % 50 == 0 { 0.9 } else { 0.01 };
        out[5 * anchors + a] = 0.2;
    }
    c.bench_function("postprocess_8400_anchors", |b| {
        b.iter(|| {
            let d = decode(&out, 6, anchors, 1, 0.6).expect("decode");
            let kept: Vec<Obb> = nms_rotated(d.boxes, 0.5, 8)
                .iter()
                .map(|b| to_source(b, &lb))
                .collect();
            black_box(kept)
        })
    });
    // Measure + encode one observation's detection.
    let cam = CameraGeometry::from_config(&CameraModelConfig::Fov {
        fov_x_deg: 34.0,
        fov_y_deg: 19.125,
        width: 640,
        height: 360,
    })
    .expect("camera");
    let m = Measurer::new(
        cam,
        &TiltSettings::default(),
        &RangeConfig::None,
        &MeasurementConfig::default(),
    );
    let obb = Obb {
        cx: 300.0,
        cy: 170.0,
        w: 24.0,
        h: 9.0,
        angle: 0.26,
        score: 0.9,
        class: 0,
    };
    c.bench_function("measure_and_encode", |b| {
        b.iter(|| {
            let d = m
                .detection(black_box(&obb), protocol::ObjectClass::Uav)
                .expect("detection");
            black_box(protocol::wire::encode(&d).expect("encodable"))
        })
    });
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(20);
    targets = bench_frame
}
criterion_main!(benches);
