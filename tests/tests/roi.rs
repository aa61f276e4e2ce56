//! The closed-loop ROI (issue 12, item 3) on a 1920×1080 render of small, distant drones
//! (`sim-net/scenarios/render-far.toml`, spans ~11-20 px): the edge node detects on 320×320
//! crops around a track's prediction, which finds drones that the whole frame letterboxed into
//! the 640 model misses, puts them on the right pixels of the full frame, falls back to full
//! scans (counted) when the track is wrong, and takes the track from the site's track topic
//! when it runs live.

use integration_tests::{binary, heavy_lock, repo, run_ok as run, tmpdir, Guarded, STEP};
use protocol::files::{read_truth, CsvWriter, EstimateRow};
use std::path::{Path, PathBuf};
use std::process::Command;
use zenoh::Wait as _;

/// Renders cam1 of render-far at 1920×1080 for 3 s.
fn render(dir: &Path) {
    render_scenario(dir, "render-far", "3", (1920, 1080));
}

fn render_scenario(dir: &Path, scenario: &str, seconds: &str, size: (u32, u32)) {
    run(Command::new(binary("sim-net"))
        .args(["render", "--camera", "cam1", "--duration", seconds])
        .args([
            "--width",
            &size.0.to_string(),
            "--height",
            &size.1.to_string(),
        ])
        .arg("--scenario")
        .arg(repo(&format!("sim-net/scenarios/{scenario}.toml")))
        .arg("--out")
        .arg(dir));
}

/// The edge config of the render, with the ROI (320 crops) or without.
fn config(dir: &Path, roi: Option<&str>) -> PathBuf {
    let out = dir.join(if roi.is_some() {
        "roi.toml"
    } else {
        "full.toml"
    });
    let mut cmd = Command::new(binary("edge-node"));
    cmd.args(["render-config", "--camera-json"])
        .arg(dir.join("cam1-camera.json"))
        .arg("--model")
        .arg(repo("models/drone-obb-640.onnx"))
        .arg("--out")
        .arg(&out);
    if roi.is_some() {
        cmd.arg("--roi-model")
            .arg(repo("models/drone-obb-320.onnx"));
    }
    run(&mut cmd);
    if let Some(extra) = roi {
        let mut text = std::fs::read_to_string(&out).unwrap();
        text.push_str(extra);
        std::fs::write(&out, text).unwrap();
    }
    out
}

/// A track file made from the flight's truth, `east_m` metres east of it (west if negative), σ 0.3 m.
fn track_from_truth(dir: &Path, east_m: f64) -> PathBuf {
    let path = dir.join(format!("track-{east_m}.csv"));
    let mut w = CsvWriter::estimates(&path).unwrap();
    for t in read_truth(&dir.join("truth.csv")).unwrap() {
        let mut p = t.p;
        p[1] += east_m;
        w.write_estimate(&EstimateRow {
            t_ns: t.t_ns,
            p,
            v: t.v,
            a: t.a,
            pred_t_ns: t.t_ns,
            pred_p: p,
            sigma_p: [0.3; 3],
        })
        .unwrap();
    }
    w.finish().unwrap();
    path
}

/// What one dry run found: the evaluation's JSON and the edge node's ROI summary line.
struct Found {
    rate: f64,
    centre_err_px: f64,
    /// Frames the node processed.
    frames: f64,
    roi_line: String,
}

impl Found {
    /// A number after `label` in the ROI summary line.
    fn count(&self, label: &str) -> u64 {
        let at = self
            .roi_line
            .find(label)
            .unwrap_or_else(|| panic!("`{label}` in `{}`", self.roi_line));
        self.roi_line[..at]
            .split(|c: char| !c.is_ascii_digit())
            .rfind(|s| !s.is_empty())
            .and_then(|s| s.parse().ok())
            .unwrap_or_else(|| panic!("a count before `{label}` in `{}`", self.roi_line))
    }
}

fn dry_run(dir: &Path, cfg: &Path, track: Option<&Path>, name: &str) -> Found {
    let obs = dir.join(format!("{name}-obs.csv"));
    let mut cmd = Command::new(binary("edge-node"));
    cmd.args(["run", "--dry-run", "--config"])
        .arg(cfg)
        .arg("--observations-out")
        .arg(&obs);
    if let Some(t) = track {
        cmd.arg("--track-csv").arg(t).args(["--track-delay", "0.1"]);
    }
    let out = run(&mut cmd);
    let log = String::from_utf8_lossy(&out.stderr).to_string();
    let roi_line = log
        .lines()
        .find(|l| l.contains(" roi: "))
        .unwrap_or_default()
        .to_string();
    let eval = run(Command::new(binary("edge-node"))
        .args(["evaluate", "--json", "--min-span", "0", "--camera-json"])
        .arg(dir.join("cam1-camera.json"))
        .arg("--truth")
        .arg(dir.join("cam1-truth.csv"))
        .arg("--observations")
        .arg(&obs));
    let json: serde_json::Value =
        serde_json::from_slice(&eval.stdout).unwrap_or_else(|e| panic!("evaluate's JSON: {e}"));
    let num = |k: &str| json[k].as_f64().unwrap_or(f64::NAN);
    let frames = log
        .lines()
        .find_map(|l| l.split(": processed ").nth(1))
        .and_then(|rest| rest.split(' ').next())
        .and_then(|n| n.parse().ok())
        .unwrap_or_else(|| panic!("a `processed N frames` line in:\n{log}"));
    let found = Found {
        rate: num("detection_rate"),
        centre_err_px: num("center_err_median_px"),
        frames,
        roi_line,
    };
    eprintln!(
        "{name}: detection rate {:.3}, centre error {:.2} px; {}",
        found.rate, found.centre_err_px, found.roi_line
    );
    found
}

#[test]
fn crops_around_the_track_find_small_drones_the_full_frame_misses() {
    let _heavy = heavy_lock();
    let dir = tmpdir("roi-dry");
    render(&dir);
    let full = dry_run(&dir, &config(&dir, None), None, "full");
    let good = dry_run(
        &dir,
        &config(&dir, Some("")),
        Some(&track_from_truth(&dir, 0.0)),
        "roi",
    );
    // Letterboxed into the 640 model at a third of their size (5-6 px), the drones are not
    // found; at full resolution in the crops they mostly are, on the right pixels (the crop's
    // corner added back: an error there would show as a centre error of many pixels).
    assert!(full.rate < 0.2, "full frame: {:.3}", full.rate);
    assert!(good.rate > 0.5, "roi: {:.3}", good.rate);
    assert!(good.rate > full.rate + 0.3);
    assert!(
        good.centre_err_px < 1.5,
        "roi centre error {}",
        good.centre_err_px
    );
    let cropped = good.count(" frames cropped") as f64;
    assert!(cropped >= 0.7 * good.frames, "{}", good.roi_line);
    assert_eq!(good.count(" times;"), 0, "{}", good.roi_line);
}

#[test]
fn a_wrong_track_is_refuted_by_a_full_scan_and_the_frames_are_scanned_whole() {
    let _heavy = heavy_lock();
    let dir = tmpdir("roi-wrong");
    // 640×360 through the wide pinhole: the whole frame finds these 16-28 px drones, so a full
    // scan can tell a wrong track from an undetectable target.
    render_scenario(&dir, "render-pinhole", "6", (640, 360));
    let full = dry_run(&dir, &config(&dir, None), None, "full");
    let wrong = dry_run(
        &dir,
        &config(&dir, Some("")),
        Some(&track_from_truth(&dir, -12.0)),
        "wrong",
    );
    assert!(full.rate > 0.5, "full frame: {:.3}", full.rate);
    assert!(wrong.count(" times;") >= 1, "{}", wrong.roi_line);
    assert!(wrong.roi_line.contains("\"refuted\""), "{}", wrong.roi_line);
    assert!(
        (wrong.count(" frames cropped") as f64) < 0.5 * wrong.frames,
        "{}",
        wrong.roi_line
    );
    // Falling back costs little: nearly what the full frame alone finds. (Each time the wrong
    // track's crop, half this small frame, holds the drone again, it is confirmed, and up to
    // `miss_limit` = 5 crops are spent once the drone leaves it: 12 points measured.)
    assert!(
        wrong.rate >= full.rate - 0.2,
        "wrong track {:.3}, full frame {:.3}",
        wrong.rate,
        full.rate
    );
}

#[test]
fn a_live_edge_node_takes_the_track_from_the_site_track_topic() {
    let _heavy = heavy_lock();
    let dir = tmpdir("roi-live");
    render(&dir);
    // The drone stays within a few metres of its mean position over these seconds; a track
    // held there (no motion, no age limit to speak of) keeps it inside every crop.
    let truth = read_truth(&dir.join("truth.csv")).unwrap();
    let n = truth.len() as f64;
    let mean = |k: usize| truth.iter().map(|t| t.p[k]).sum::<f64>() / n;
    let p = [mean(0), mean(1), mean(2)];
    let cfg = config(
        &dir,
        Some("max_track_age_s = 1000000.0\nmaneuver_accel_mps2 = 0.0\ngate_sigma = 1.0\n"),
    );
    let port = integration_tests::free_port();
    let endpoint = format!("tcp/127.0.0.1:{port}");
    let session = protocol::transport::ZenohArgs::loopback(std::slice::from_ref(&endpoint), &[])
        .open()
        .unwrap();
    let status = std::sync::Arc::new(std::sync::Mutex::new(None::<protocol::status::EdgeStatus>));
    let seen = status.clone();
    let _sub = session
        .declare_subscriber(protocol::keys::status_key("default", "edge-cam1"))
        .callback(move |s| {
            if let Ok(st) = protocol::wire::decode(&s.payload().to_bytes()) {
                *seen.lock().unwrap_or_else(|e| e.into_inner()) = Some(st);
            }
        })
        .wait()
        .unwrap();
    let track = protocol::TrackEstimate {
        t_ns: truth[truth.len() / 2].t_ns,
        state: [p[0], p[1], p[2], 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
        covariance: (0..81)
            .map(|k| if k % 10 == 0 { 4.0 } else { 0.0 })
            .collect(),
        pred_t_ns: truth[truth.len() / 2].t_ns,
        pred_position: p,
        pred_covariance: [4.0, 0.0, 0.0, 0.0, 4.0, 0.0, 0.0, 0.0, 4.0],
    };
    let publisher = session
        .declare_publisher(protocol::keys::track_key("default"))
        .wait()
        .unwrap();
    let payload = protocol::wire::encode(&track).unwrap();
    // The node processes the recorded video as fast as it can, so the track is on the topic
    // before it starts and is repeated while it runs.
    let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    let repeat = {
        let stop = stop.clone();
        std::thread::spawn(move || {
            while !stop.load(std::sync::atomic::Ordering::Relaxed) {
                let _ = publisher.put(payload.clone()).wait();
                std::thread::sleep(std::time::Duration::from_millis(20));
            }
        })
    };
    let mut node = Guarded::spawn(
        Command::new(binary("edge-node"))
            .args(["run", "--config"])
            .arg(&cfg)
            .args(["--connect", &endpoint]),
        "edge-node",
    );
    let exit = node.wait_timeout(STEP);
    stop.store(true, std::sync::atomic::Ordering::Relaxed);
    let _ = repeat.join();
    assert!(exit.is_some_and(|s| s.success()), "edge-node: {exit:?}");
    // The newest status (the node publishes one a second and its final counters as it ends)
    // counts the crops.
    std::thread::sleep(std::time::Duration::from_millis(300));
    let last = status
        .lock()
        .unwrap_or_else(|e| e.into_inner())
        .clone()
        .expect("an edge status");
    assert!(last.frames_processed >= 20, "{last:?}");
    assert!(
        last.frames_roi as f64 >= 0.5 * last.frames_processed as f64,
        "crops {} of {} frames; full scans {:?}",
        last.frames_roi,
        last.frames_processed,
        last.full_scans
    );
    // The committed ROI model's one class is `drone`: every detection is counted as a uav.
    assert!(
        last.detections > 0
            && last.detections_by_class.get("uav") == Some(&last.detections)
            && last.detections_by_class.len() == 1,
        "{} detections, by class {:?}",
        last.detections,
        last.detections_by_class
    );
}
