//! ROS `camera_info` YAML import: the committed sample gives the same camera model as the
//! equivalent OpenCV FileStorage file, and malformed files are errors naming the field.

use edge_node::camera::CameraGeometry;
use edge_node::camera_info::{parse_camera_info, read_camera_info};
use edge_node::config::CameraModelConfig;
use std::path::{Path, PathBuf};

fn data(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/data")
        .join(name)
}

fn sample() -> String {
    std::fs::read_to_string(data("camera_info.yaml")).unwrap()
}

/// The error message of parsing `text` (or what it parsed to).
fn error_of(text: &str) -> String {
    parse_camera_info(text, Path::new("cam.yaml"))
        .map(|i| format!("parsed: {i:?}"))
        .unwrap_or_else(|e| e.to_string())
}

#[test]
fn ros_camera_info_gives_the_same_model_as_the_opencv_file() {
    let info = read_camera_info(&data("camera_info.yaml")).unwrap();
    assert_eq!(info.camera_name.as_deref(), Some("cam1"));
    assert_eq!(info.size, (1280, 720));
    assert_eq!(info.k, [1452.31, 1449.06, 641.87, 358.42]);
    assert_eq!(
        info.distortion,
        [-0.1213, 0.0518, 0.00042, -0.00031, -0.0087]
    );
    let ros = CameraGeometry::from_config(&CameraModelConfig::CameraInfo {
        file: data("camera_info.yaml"),
    })
    .unwrap();
    let cv = CameraGeometry::from_config(&CameraModelConfig::Calibration {
        file: data("opencv_calibration.yml"),
    })
    .unwrap();
    assert_eq!(ros.size(), cv.size());
    assert_eq!(ros.rad_per_px(), cv.rad_per_px());
    for &(u, v) in &[
        (641.87, 358.42),
        (0.0, 0.0),
        (1279.0, 719.0),
        (200.0, 600.0),
        (1000.0, 90.0),
    ] {
        let (a, b) = (ros.bearing(u, v), cv.bearing(u, v));
        assert!(
            (a.0 - b.0).abs() < 1e-12 && (a.1 - b.1).abs() < 1e-12,
            "({u}, {v}): {a:?} vs {b:?}"
        );
    }
    // Distortion is applied: a corner pixel's bearing differs from the undistorted pinhole's.
    let plain = CameraGeometry::from_config(&CameraModelConfig::Pinhole {
        fx: 1452.31,
        fy: 1449.06,
        cx: 641.87,
        cy: 358.42,
        width: 1280,
        height: 720,
        distortion: Vec::new(),
    })
    .unwrap();
    assert!((ros.bearing(0.0, 0.0).0 - plain.bearing(0.0, 0.0).0).abs() > 1e-3);
}

#[test]
fn rational_polynomial_with_zero_k4_to_k6_is_the_five_term_model() {
    let text = sample()
        .replace("plumb_bob", "rational_polynomial")
        .replace(
            "cols: 5\n  data: [-0.1213, 0.0518, 0.00042, -0.00031, -0.0087]",
            "cols: 8\n  data: [-0.1213, 0.0518, 0.00042, -0.00031, -0.0087, 0, 0, 0]",
        );
    let info = parse_camera_info(&text, Path::new("cam.yaml")).unwrap();
    assert_eq!(
        info.distortion,
        [-0.1213, 0.0518, 0.00042, -0.00031, -0.0087]
    );
    let err = error_of(&text.replace("-0.0087, 0, 0, 0]", "-0.0087, 0.01, 0, 0]"));
    assert!(
        err.contains("`distortion_coefficients`") && err.contains("k4"),
        "{err}"
    );
}

#[test]
fn malformed_camera_info_is_an_error_naming_the_field() {
    let s = sample();
    let cases: Vec<(String, &[&str])> = vec![
        // A missing matrix entry list.
        (
            s.replace(
                "  data: [1452.31, 0, 641.87, 0, 1449.06, 358.42, 0, 0, 1]\n",
                "",
            ),
            &["camera_matrix", "missing field `data`"],
        ),
        // A missing top-level field.
        (s.replace("image_height: 720\n", ""), &["image_height"]),
        // A number that is not one.
        (
            s.replace("1452.31", "fast"),
            &["camera_matrix", "data", "line 7"],
        ),
        // Wrong shape.
        (
            s.replace(
                "data: [1452.31, 0, 641.87, 0, ",
                "data: [1452.31, 641.87, 0, ",
            ),
            &["`camera_matrix`", "data has 8 entries"],
        ),
        (
            s.replace("rows: 3\n  cols: 4", "rows: 4\n  cols: 3"),
            &["`projection_matrix`", "3×4"],
        ),
        (
            s.replace("plumb_bob", "equidistant"),
            &["`distortion_model`", "equidistant"],
        ),
        (
            s.replace("image_width: 1280", "image_width: 0"),
            &["`image_width`", "positive"],
        ),
        (
            s.replace("image_width: 1280", "image_widht: 1280"),
            &["image_widht"],
        ),
        (
            s.replace("1452.31, 0, 641.87", "1452.31, 0.5, 641.87"),
            &["`camera_matrix.data`", "skew"],
        ),
        (
            format!("%YAML:1.0\n{s}"),
            &["OpenCV FileStorage", "kind = \"calibration\""],
        ),
    ];
    for (text, needles) in cases {
        let err = error_of(&text);
        eprintln!("{err}");
        assert!(err.contains("cam.yaml"), "{err}");
        for n in needles {
            assert!(err.contains(n), "`{n}` not in: {err}");
        }
    }
    // Through the config, the error names the file.
    let err = CameraGeometry::from_config(&CameraModelConfig::CameraInfo {
        file: data("no-such-camera_info.yaml"),
    })
    .err()
    .map(|e| format!("{e:#}"))
    .unwrap_or_default();
    assert!(err.contains("no-such-camera_info.yaml"), "{err}");
}
