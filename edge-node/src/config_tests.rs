//! Tests of the edge-node configuration.

use super::*;

const FILE_CONFIG: &str = r#"
camera = "cam1"
[source]
kind = "file"
path = "cam1.avi"
start_ns = 1700000000000000000
[model]
kind = "fov"
fov_x_deg = 40.0
fov_y_deg = 22.5
width = 640
height = 360
[extrinsics]
kind = "fixed"
position = [0.0, -60.0, -2.0]
yaw_deg = 90.0
pitch_deg = 15.0
[detector]
kind = "motion"
"#;

#[test]
fn a_minimal_config_resolves_with_defaults() {
    let cfg: EdgeConfig = toml::from_str(FILE_CONFIG).unwrap();
    cfg.validate().unwrap();
    assert_eq!(cfg.site, "default");
    assert_eq!(
        cfg.detector,
        DetectorConfig::Motion(MotionConfig::default())
    );
    assert!(cfg.source.is_recorded());
    // The resolved config prints and parses back to the same value.
    let text = toml::to_string_pretty(&cfg).unwrap();
    assert_eq!(toml::from_str::<EdgeConfig>(&text).unwrap(), cfg);
}

#[test]
fn unknown_keys_and_bad_values_are_errors() {
    let typo = FILE_CONFIG.replace("fov_x_deg", "fovx_deg");
    assert!(toml::from_str::<EdgeConfig>(&typo).is_err());
    let extra = format!("{FILE_CONFIG}\nhistroy = 3\n");
    assert!(toml::from_str::<EdgeConfig>(&extra).is_err());
    let nested = FILE_CONFIG.replace("kind = \"motion\"", "kind = \"motion\"\nhistroy = 3");
    assert!(toml::from_str::<EdgeConfig>(&nested).is_err());
    let negative: EdgeConfig =
        toml::from_str(&FILE_CONFIG.replace("fov_x_deg = 40.0", "fov_x_deg = -4.0")).unwrap();
    assert!(negative
        .validate()
        .unwrap_err()
        .to_string()
        .contains("fov_x_deg"));
    let bad_id: EdgeConfig =
        toml::from_str(&FILE_CONFIG.replace("\"cam1\"\n", "\"cam/1\"\n")).unwrap();
    assert!(bad_id.validate().is_err());
}

#[test]
fn the_deployed_example_config_is_valid() {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../deploy/edge/cam1.toml");
    let cfg = EdgeConfig::load(&path).unwrap();
    assert!(matches!(cfg.source, SourceConfig::Device { index: 0, .. }));
    assert!(matches!(cfg.detector, DetectorConfig::Yolo { .. }));
}

#[test]
fn latency_and_pose_extrapolation_are_range_checked_and_printed() {
    let cfg: EdgeConfig = toml::from_str(FILE_CONFIG).unwrap();
    assert_eq!(cfg.capture.latency_s, 0.0);
    let text = toml::to_string_pretty(&cfg).unwrap();
    assert!(
        text.contains("[capture]") && text.contains("latency_s = 0.0"),
        "{text}"
    );
    assert!(text.contains("timestamps = \"auto\""), "{text}");
    let with = |latency: &str| -> Result<EdgeConfig, String> {
        let text = format!("{FILE_CONFIG}\n[capture]\nlatency_s = {latency}\n");
        let cfg: EdgeConfig = toml::from_str(&text).map_err(|e| e.to_string())?;
        cfg.validate().map_err(|e| e.to_string())?;
        Ok(cfg)
    };
    assert_eq!(with("0.065").map(|c| c.capture.latency_s), Ok(0.065));
    for bad in ["-0.01", "5.0", "nan", "inf"] {
        let err = with(bad).unwrap_err();
        assert!(err.contains("capture.latency_s"), "{bad}: {err}");
    }
    let typo = format!("{FILE_CONFIG}\n[capture]\nlatency = 0.1\n");
    assert!(toml::from_str::<EdgeConfig>(&typo).is_err());
    let mobile = |extra: &str| {
        let text = FILE_CONFIG.replace(
            "kind = \"fixed\"\nposition = [0.0, -60.0, -2.0]\nyaw_deg = 90.0\npitch_deg = 15.0",
            &format!("kind = \"mobile\"\n{extra}"),
        );
        toml::from_str::<EdgeConfig>(&text).map(|c| (c.validate(), c))
    };
    let (ok, cfg) = mobile("").unwrap();
    assert!(ok.is_ok());
    assert!(matches!(
        cfg.extrinsics,
        ExtrinsicsConfig::Mobile { extrapolate_max_s, .. } if extrapolate_max_s == 0.1
    ));
    let (err, _) = mobile("extrapolate_max_s = 2.0").unwrap();
    assert!(err
        .unwrap_err()
        .to_string()
        .contains("extrinsics.extrapolate_max_s"));
}

#[test]
fn an_roi_needs_the_yolo_detector_and_values_in_range() {
    let yolo = FILE_CONFIG.replace(
        "kind = \"motion\"",
        "kind = \"yolo\"\nmodel = \"m.onnx\"\n[roi]\nmodel = \"r.onnx\"",
    );
    let cfg: EdgeConfig = toml::from_str(&yolo).unwrap();
    cfg.validate().unwrap();
    let roi = cfg.roi.as_ref().expect("an roi");
    assert_eq!((roi.full_scan_every, roi.miss_limit), (30, 5));
    let motion = format!("{FILE_CONFIG}[roi]\nmodel = \"r.onnx\"\n");
    let cfg: EdgeConfig = toml::from_str(&motion).unwrap();
    assert_eq!(cfg.validate(), Err(InvalidEdgeConfig::RoiNeedsYolo));
    let zero: EdgeConfig = toml::from_str(&format!("{yolo}\nmiss_limit = 0\n")).unwrap();
    assert!(zero
        .validate()
        .unwrap_err()
        .to_string()
        .contains("roi.miss_limit must be >= 1, got 0"));
    let typo = format!("{yolo}\nmiss_limt = 2\n");
    assert!(toml::from_str::<EdgeConfig>(&typo).is_err());
}
