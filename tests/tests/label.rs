//! The weak-prior labeling pipeline end to end (issue 5's acceptance): `sim-net render` makes a
//! video with its gimbal/UAV attitude logs and a 2 s occlusion; `edge-node label` turns it into
//! a YOLO-OBB dataset, from the generic log and from the authors' layout with its x/y swap;
//! the labels are scored against the renderer's truth, read back through the edge node's box
//! conventions, and bad inputs are refused without leaving a dataset behind.

use edge_node::obb_tilt::{tilt_from_obb, TiltConfig};
use integration_tests::{binary, repo, tmpdir};
use protocol::angle::wrap_half_pi;
use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

const OCCLUSION_FRAMES: std::ops::Range<u64> = 240..300; // --occlude 8:10 at 30 Hz

fn output(cmd: &mut Command) -> Output {
    cmd.output().expect("starting a binary")
}

fn run(cmd: &mut Command) -> String {
    let out = output(cmd);
    assert!(
        out.status.success(),
        "{cmd:?} failed:\n{}\n{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout).to_string()
}

/// A CSV as rows of column → text.
fn read_csv(path: &Path) -> Vec<HashMap<String, String>> {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let mut lines = text.lines();
    let header: Vec<String> = lines.next().unwrap().split(',').map(String::from).collect();
    lines
        .map(|l| {
            header
                .iter()
                .cloned()
                .zip(l.split(',').map(String::from))
                .collect()
        })
        .collect()
}

fn num(row: &HashMap<String, String>, k: &str) -> f64 {
    row[k]
        .parse()
        .unwrap_or_else(|_| panic!("{k} = `{}`", row[k]))
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// A label TOML for the rendered camera.
fn label_toml(dir: &Path, name: &str, attitude: &str, out: &str) -> PathBuf {
    let text = format!(
        r#"video = "cam1.avi"
t0_ns = 1767225600000000000
fps = 30.0
[attitude]
{attitude}
[model]
kind = "fov"
fov_x_deg = 34.0
fov_y_deg = 19.125
width = 640
height = 360
[init]
pixel = [301.0, 165.0]
[track]
max_radius_px = 200.0
[output]
dir = "{out}"
"#
    );
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    p
}

struct Scores {
    centre_px: f64,
    roll_deg: f64,
    pitch_abs_deg: f64,
    labeled: usize,
}

/// Scores a dataset's absolute labels against the render's truth.
fn score(dir: &Path, dataset: &str) -> Scores {
    let truth: HashMap<u64, HashMap<String, String>> = read_csv(&dir.join("cam1-truth.csv"))
        .into_iter()
        .map(|r| (r["frame"].parse().unwrap(), r))
        .collect();
    let (mut c, mut r, mut p) = (vec![], vec![], vec![]);
    for a in read_csv(&dir.join(dataset).join("absolute.csv")) {
        let t = &truth[&a["frame"].parse::<u64>().unwrap()];
        if t["cx"].is_empty() {
            continue;
        }
        c.push((num(&a, "u") - num(t, "cx")).hypot(num(&a, "v") - num(t, "cy")));
        r.push(
            wrap_half_pi(num(&a, "roll_rad") - num(t, "roll_rad"))
                .abs()
                .to_degrees(),
        );
        p.push(
            (num(&a, "pitch_abs_rad") - num(t, "pitch_abs_rad"))
                .abs()
                .to_degrees(),
        );
    }
    Scores {
        labeled: c.len(),
        centre_px: median(c),
        roll_deg: median(r),
        pitch_abs_deg: median(p),
    }
}

/// Every YOLO-OBB label line, decoded back to a box as the edge node reads a detection, gives
/// the relative tilt and box of `labels.csv`; images and labels pair up; data.yaml names them.
fn check_round_trip(ds: &Path) {
    let rows = read_csv(&ds.join("labels.csv"));
    let cfg = TiltConfig::default();
    // The labels are drawn through the camera's lens; the edge reads them back in the
    // line-of-sight plane (`los_box`), as it reads a detector's boxes.
    let camera = edge_node::camera::CameraGeometry::from_config(
        &edge_node::config::CameraModelConfig::Fov {
            fov_x_deg: 34.0,
            fov_y_deg: 19.125,
            width: 640,
            height: 360,
        },
    )
    .unwrap();
    let mut checked = 0;
    for row in rows.iter().filter(|r| !r["split"].is_empty()) {
        let image = ds.join(&row["image"]);
        assert!(image.is_file(), "{}", image.display());
        let txt = image
            .to_string_lossy()
            .replace("/images/", "/labels/")
            .replace(".jpg", ".txt");
        let line = std::fs::read_to_string(&txt).unwrap();
        let v: Vec<f64> = line
            .split_whitespace()
            .skip(1)
            .map(|x| x.parse().unwrap())
            .collect();
        assert_eq!(line.split_whitespace().next(), Some("0"));
        assert_eq!(v.len(), 8, "{line}");
        let pts: Vec<(f64, f64)> = v.chunks(2).map(|p| (p[0] * 640.0, p[1] * 360.0)).collect();
        if pts
            .iter()
            .any(|p| p.0 <= 0.0 || p.0 >= 640.0 || p.1 <= 0.0 || p.1 >= 360.0)
        {
            continue; // clamped at the image border: not a rectangle any more
        }
        let cx = pts.iter().map(|p| p.0).sum::<f64>() / 4.0;
        let cy = pts.iter().map(|p| p.1).sum::<f64>() / 4.0;
        let w = (pts[1].0 - pts[0].0).hypot(pts[1].1 - pts[0].1);
        let h = (pts[2].0 - pts[1].0).hypot(pts[2].1 - pts[1].1);
        let angle = (pts[1].1 - pts[0].1).atan2(pts[1].0 - pts[0].0);
        assert!((cx - num(row, "box_cx")).abs() < 0.01 && (cy - num(row, "box_cy")).abs() < 0.01);
        let plane = edge_node::los_box::plane_box(
            &camera,
            &edge_node::obb::Obb {
                cx: cx as f32,
                cy: cy as f32,
                w: w as f32,
                h: h as f32,
                angle: angle as f32,
                score: 1.0,
                class: 0,
            },
        )
        .unwrap();
        let back = tilt_from_obb(plane.w, plane.h, plane.angle, 1.0, &cfg);
        let roll = back.roll.expect("an elongated box has a roll").value;
        assert!(
            wrap_half_pi(roll - num(row, "roll_rel_rad")).abs() < 1e-3,
            "{line}: roll {roll} vs {}",
            row["roll_rel_rad"]
        );
        let pitch = back.pitch_abs.expect("pitch magnitude").value;
        let expected = num(row, "pitch_rel_rad").sin().abs().asin();
        assert!(
            (pitch - expected).abs() < 2e-3,
            "{line}: |pitch| {pitch} vs {expected}"
        );
        checked += 1;
    }
    assert!(checked > 200, "only {checked} labels checked");
    let yaml = std::fs::read_to_string(ds.join("data.yaml")).unwrap();
    assert!(
        yaml.contains("train: images/train") && yaml.contains("0: drone"),
        "{yaml}"
    );
    for split in ["train", "val", "test"] {
        let n = |k: &str| std::fs::read_dir(ds.join(k).join(split)).unwrap().count();
        assert_eq!(n("images"), n("labels"), "{split}");
        assert!(n("images") > 0, "{split} is empty");
    }
}

#[test]
fn weak_labels_of_a_rendered_flight_match_its_truth() {
    let dir = tmpdir("label");
    run(Command::new(binary("sim-net")).args([
        "render",
        "--scenario",
        &repo("sim-net/scenarios/render.toml").display().to_string(),
        "--camera",
        "cam1",
        "--duration",
        "20",
        "--occlude",
        "8:10",
        "--out",
        &dir.display().to_string(),
    ]));
    let generic = label_toml(
        &dir,
        "generic.toml",
        "format = \"generic\"\npath = \"cam1-imu.csv\"",
        "generic",
    );
    let authors = label_toml(
        &dir,
        "authors.toml",
        "format = \"authors\"\npath = \"Msg_cam1.csv\"\nswap_uav_xy = true",
        "authors",
    );
    let unswapped = label_toml(
        &dir,
        "unswapped.toml",
        "format = \"authors\"\npath = \"Msg_cam1.csv\"",
        "unswapped",
    );
    for cfg in [&generic, &authors, &unswapped] {
        let stdout = run(Command::new(binary("edge-node")).args([
            "label",
            "--quiet",
            "--config",
            &cfg.display().to_string(),
        ]));
        assert!(stdout.contains("labeled"), "{stdout}");
    }
    for ds in ["generic", "authors"] {
        let s = score(&dir, ds);
        eprintln!(
            "{ds}: {} labeled, centre {:.2} px, roll {:.2}°, |pitch| {:.2}° (medians)",
            s.labeled, s.centre_px, s.roll_deg, s.pitch_abs_deg
        );
        assert!(s.labeled > 300, "{ds}: {} labeled", s.labeled);
        assert!(s.centre_px <= 2.0, "{ds}: centre {}", s.centre_px);
        assert!(s.roll_deg <= 2.0, "{ds}: roll {}", s.roll_deg);
        assert!(s.pitch_abs_deg <= 3.0, "{ds}: |pitch| {}", s.pitch_abs_deg);
    }
    // Without the axis swap the authors' log gives wrong tilts: the option matters.
    let wrong = score(&dir, "unswapped");
    eprintln!(
        "unswapped: roll {:.2}°, |pitch| {:.2}° (medians)",
        wrong.roll_deg, wrong.pitch_abs_deg
    );
    assert!(
        wrong.roll_deg > 4.0 || wrong.pitch_abs_deg > 4.0,
        "unswapped: roll {} pitch {}",
        wrong.roll_deg,
        wrong.pitch_abs_deg
    );

    // The 2 s occlusion is longer than the 10-frame maximum gap: none of it is labeled.
    let rows = read_csv(&dir.join("generic").join("labels.csv"));
    for r in &rows {
        let k: u64 = r["frame"].parse().unwrap();
        if OCCLUSION_FRAMES.contains(&k) {
            assert_eq!(r["status"], "missing", "occluded frame {k} was labeled");
        }
    }
    assert!(rows.iter().any(|r| r["status"] == "detected"));
    check_round_trip(&dir.join("generic"));
    assert!(dir.join("generic").join("contact_sheet.png").is_file());

    bad_inputs(&dir, &generic);
}

/// Bad inputs: each gives an error naming the file (and line), and leaves no dataset.
fn bad_inputs(dir: &Path, good: &Path) {
    let imu = std::fs::read_to_string(dir.join("cam1-imu.csv")).unwrap();
    let lines: Vec<&str> = imu.lines().collect();
    let write = |name: &str, text: String| {
        std::fs::write(dir.join(name), text).unwrap();
    };
    write("short-imu.csv", lines[..lines.len() / 2].join("\n"));
    let mut swapped = lines.clone();
    swapped.swap(20, 21);
    write("backwards-imu.csv", swapped.join("\n"));
    write(
        "nocol-imu.csv",
        lines
            .iter()
            .map(|l| l.split(',').take(8).collect::<Vec<_>>().join(","))
            .collect::<Vec<_>>()
            .join("\n"),
    );
    write("broken.avi", "this is not a video".into());
    let base = std::fs::read_to_string(good).unwrap();
    let cases = [
        (
            "short",
            base.replace("cam1-imu.csv", "short-imu.csv"),
            vec!["short-imu.csv", "shorter than the video"],
        ),
        (
            "backwards",
            base.replace("cam1-imu.csv", "backwards-imu.csv"),
            vec!["backwards-imu.csv", "line 22"],
        ),
        (
            "nocol",
            base.replace("cam1-imu.csv", "nocol-imu.csv"),
            vec!["nocol-imu.csv", "uav_qz"],
        ),
        (
            "video",
            base.replace("\"cam1.avi\"", "\"broken.avi\""),
            vec!["broken.avi", "cannot be opened"],
        ),
        (
            "unknown",
            format!("{base}\nframe_skip = 2\n"),
            vec!["bad-unknown.toml", "frame_skip"],
        ),
    ];
    for (name, text, needles) in cases {
        let text = text.replace("dir = \"generic\"", &format!("dir = \"bad-{name}\""));
        let cfg = dir.join(format!("bad-{name}.toml"));
        std::fs::write(&cfg, text).unwrap();
        let out = output(Command::new(binary("edge-node")).args([
            "label",
            "--quiet",
            "--config",
            &cfg.display().to_string(),
        ]));
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "{name}: accepted");
        for n in needles {
            assert!(err.contains(n), "{name}: `{n}` not in: {err}");
        }
        assert!(!err.contains("panicked"), "{name}: {err}");
        let left: Vec<String> = std::fs::read_dir(dir)
            .unwrap()
            .filter_map(|e| e.ok())
            .map(|e| e.file_name().to_string_lossy().to_string())
            .filter(|f| f.contains(&format!("bad-{name}")) && !f.ends_with(".toml"))
            .collect();
        assert!(left.is_empty(), "{name}: left {left:?}");
    }
    // An existing dataset is not overwritten without --force.
    let out = output(Command::new(binary("edge-node")).args([
        "label",
        "--quiet",
        "--config",
        &good.display().to_string(),
    ]));
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("--force"));
}
