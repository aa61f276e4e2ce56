//! The YOLO detector takes the frames real cameras give: mono (grey or IR sensors) and BGRA
//! as well as BGR. A mono frame gives exactly the boxes of the same picture as grey BGR.

use edge_node::yolo::YoloDetector;
use opencv::core::{Mat, Point, Scalar, Size, CV_8UC1};
use opencv::imgproc;
use std::path::Path;

/// A grey sky with a dark, drone-sized ellipse.
fn mono_frame() -> Mat {
    let mut m =
        Mat::new_rows_cols_with_default(360, 640, CV_8UC1, Scalar::all(200.0)).expect("a frame");
    imgproc::ellipse(
        &mut m,
        Point::new(300, 170),
        Size::new(14, 5),
        15.0,
        0.0,
        360.0,
        Scalar::all(40.0),
        -1,
        imgproc::LINE_AA,
        0,
    )
    .expect("drawing");
    m
}

fn detector() -> YoloDetector {
    let model = Path::new(env!("CARGO_MANIFEST_DIR")).join("../models/drone-obb-640.onnx");
    YoloDetector::new(&model, None, 1, 0.05, 0.5, 8)
        .expect("the committed model loads (run `eval \"$(scripts/setup.sh)\"` for ONNX Runtime)")
}

#[test]
fn mono_and_bgra_frames_give_the_boxes_of_the_same_bgr_picture() {
    let mut det = detector();
    let mono = mono_frame();
    let mut bgr = Mat::default();
    imgproc::cvt_color_def(&mono, &mut bgr, imgproc::COLOR_GRAY2BGR).expect("to BGR");
    let mut bgra = Mat::default();
    imgproc::cvt_color_def(&mono, &mut bgra, imgproc::COLOR_GRAY2BGRA).expect("to BGRA");
    let from_bgr = det.detect(&bgr).expect("a BGR frame");
    let from_mono = det.detect(&mono).expect("a mono frame is accepted");
    let from_bgra = det.detect(&bgra).expect("a BGRA frame is accepted");
    assert_eq!(from_mono, from_bgr);
    assert_eq!(from_bgra, from_bgr);
    eprintln!("{} boxes from each", from_bgr.len());
}

#[test]
fn frames_the_detector_cannot_read_are_clear_errors() {
    let mut det = detector();
    let two = Mat::new_rows_cols_with_default(360, 640, opencv::core::CV_8UC2, Scalar::all(0.0))
        .expect("a frame");
    let err = det.detect(&two).unwrap_err().to_string();
    assert!(err.contains("2 channels"), "{err}");
    let deep = Mat::new_rows_cols_with_default(360, 640, opencv::core::CV_16UC3, Scalar::all(0.0))
        .expect("a frame");
    let err = det.detect(&deep).unwrap_err().to_string();
    assert!(err.contains("8-bit"), "{err}");
}
