//! The `edge-node` command line: `config` prints the resolved configuration, and a broken
//! configuration is a clear error naming the file and the key. (Building this test also
//! builds the binary that the cross-process tests in `tests/` run.)

use std::path::Path;
use std::process::Command;

fn edge_node() -> Command {
    Command::new(env!("CARGO_BIN_EXE_edge-node"))
}

/// The command exited 0; its stderr is the message otherwise.
fn assert_success(out: &std::process::Output) {
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
}

#[test]
fn config_prints_the_resolved_configuration() {
    let example = Path::new(env!("CARGO_MANIFEST_DIR")).join("../deploy/edge/cam1.toml");
    let out = edge_node()
        .args(["config", "--config"])
        .arg(&example)
        .output()
        .unwrap();
    assert_success(&out);
    let text = String::from_utf8_lossy(&out.stdout);
    // A default the example leaves out is filled in: `[tilt] sigma_rel`, with the value of
    // the configuration's defaults, in the `[tilt]` table.
    let input = std::fs::read_to_string(&example).unwrap();
    assert!(
        !input.contains("sigma_rel"),
        "the example must leave `sigma_rel` out for this check"
    );
    let default = edge_node::config::TiltSettings::default().sigma_rel;
    let tilt = text
        .split("\n[tilt]\n")
        .nth(1)
        .and_then(|t| t.split("\n[").next())
        .unwrap_or_else(|| panic!("no [tilt] table: {text}"));
    assert!(
        tilt.lines()
            .any(|l| l == format!("sigma_rel = {default:?}").as_str()),
        "[tilt] sigma_rel = {default:?} filled in: {text}"
    );
    assert!(text.contains("camera = \"cam1\""), "{text}");
}

#[test]
fn the_label_example_resolves() {
    let example = Path::new(env!("CARGO_MANIFEST_DIR")).join("../deploy/edge/label.toml");
    let out = edge_node()
        .args(["label", "--print-config", "--config"])
        .arg(&example)
        .output()
        .unwrap();
    assert_success(&out);
    let text = String::from_utf8_lossy(&out.stdout);
    // Paths are resolved next to the file; defaults the example leaves out are filled in.
    assert!(text.contains("deploy/edge/Camera_1.mp4"), "{text}");
    assert!(text.contains("warmup_frames = 5"), "{text}");
    assert!(text.contains("merge_distance_fraction = 0.05"), "{text}");
}

#[test]
fn a_broken_configuration_names_the_file_and_the_key() {
    let dir = std::env::temp_dir().join(format!("tiltfuse-edge-cli-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let bad = dir.join("bad.toml");
    std::fs::write(&bad, "camera = \"cam1\"\nsorce = 3\n").unwrap();
    let out = edge_node()
        .args(["config", "--config"])
        .arg(&bad)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert!(err.contains("bad.toml") && err.contains("sorce"), "{err}");
    let missing = edge_node()
        .args(["run", "--dry-run", "--config"])
        .arg(dir.join("none.toml"))
        .output()
        .unwrap();
    assert!(!missing.status.success());
    assert!(String::from_utf8_lossy(&missing.stderr).contains("none.toml"));
    let _ = std::fs::remove_dir_all(&dir);
}

/// `render-config` turns a render's `<ID>-camera.json` (here a distorted pinhole) into a
/// configuration that loads, with the lens, pose and video of the render: what
/// `scripts/edge-eval.sh` runs the edge node with.
#[test]
fn render_config_writes_a_loadable_configuration_with_the_renders_lens() {
    let dir = std::env::temp_dir().join(format!("edge-render-config-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let json = dir.join("cam7-camera.json");
    std::fs::write(
        &json,
        r#"{"camera": "cam7", "width": 640, "height": 360, "fps": 30.0, "t0_ns": 1700000000000000000,
  "model": {"pinhole": {"fx": 457.0, "fy": 457.0, "cx": 320.0, "cy": 180.0,
                        "distortion": [-0.12, 0.03, 0.0005, -0.0003, 0.0]}},
  "position": [-22.0, 0.0, -1.5], "world_from_cam_wxyz": [1.0, 0.0, 0.0, 0.0], "span_m": 1.0}"#,
    )
    .unwrap();
    let cfg = dir.join("cam7.toml");
    let out = edge_node()
        .args(["render-config", "--detector", "motion", "--camera-json"])
        .arg(&json)
        .arg("--out")
        .arg(&cfg)
        .output()
        .unwrap();
    assert_success(&out);
    let out = edge_node()
        .args(["config", "--config"])
        .arg(&cfg)
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    assert_success(&out);
    for want in [
        "kind = \"pinhole\"",
        "fx = 457.0",
        "-0.12",
        "cam7.avi",
        "kind = \"motion\"",
    ] {
        assert!(text.contains(want), "{want} missing:\n{text}");
    }
    let bad = edge_node()
        .args(["render-config", "--detector", "sonar", "--camera-json"])
        .arg(&json)
        .arg("--out")
        .arg(&cfg)
        .output()
        .unwrap();
    assert!(!bad.status.success());
    assert!(String::from_utf8_lossy(&bad.stderr).contains("yolo or motion"));
    let _ = std::fs::remove_dir_all(&dir);
}

/// The systemd unit in `deploy/` starts the node with flags this binary has: every `--flag`
/// of its `ExecStart` is in the help of the global options or of `run`, and the same global
/// flags in front of `config` on the example configuration succeed.
#[test]
fn the_systemd_unit_uses_flags_the_node_has() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let unit =
        std::fs::read_to_string(root.join("deploy/systemd/tiltfuse-edge-node@.service")).unwrap();
    let exec = unit
        .lines()
        .find_map(|l| l.strip_prefix("ExecStart="))
        .unwrap();
    let args: Vec<&str> = exec.split_whitespace().skip(1).collect();
    let run_at = args.iter().position(|a| *a == "run").unwrap();
    let help = |sub: &[&str]| {
        let out = edge_node().args(sub).arg("--help").output().unwrap();
        String::from_utf8_lossy(&out.stdout).into_owned()
    };
    let (global_help, run_help) = (help(&[]), help(&["run"]));
    for (k, a) in args.iter().enumerate() {
        if a.starts_with("--") {
            let text = if k < run_at { &global_help } else { &run_help };
            assert!(text.contains(a), "{a} is not an option of edge-node");
        }
    }
    let example = root.join("deploy/edge/cam1.toml");
    let out = edge_node()
        .args(&args[..run_at])
        .args(["config", "--config"])
        .arg(&example)
        .output()
        .unwrap();
    assert_success(&out);
}
