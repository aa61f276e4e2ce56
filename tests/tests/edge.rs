//! The camera side end to end: `sim-net render` → `edge-node` (the committed YOLO-OBB model,
//! and the motion detector) → `fusion-center replay`, scored against the render's truth; and
//! the edge node's handling of bad input.

use integration_tests::{binary, repo, run_ok as run, tmpdir};
use std::path::{Path, PathBuf};
use std::process::Command;

/// An edge config for a rendered camera, from its `<ID>-camera.json`.
fn edge_config(dir: &Path, camera: &str, detector: &str) -> PathBuf {
    let cam = edge_node::evaluate::RenderedCamera::load(&dir.join(format!("{camera}-camera.json")))
        .unwrap();
    let text = cam
        .edge_config(&dir.join(format!("{camera}.avi")), detector)
        .unwrap();
    let path = dir.join(format!("{camera}-{}.toml", detector.len()));
    std::fs::write(&path, text).unwrap();
    path
}

fn yolo_detector() -> String {
    format!(
        "[detector]\nkind = \"yolo\"\nmodel = \"{}\"\n",
        repo("models/drone-obb-640.onnx").display()
    )
}

/// Merges per-camera observation files into one, ordered by capture time.
fn merge(files: &[PathBuf], out: &Path) {
    let mut all = Vec::new();
    for f in files {
        all.extend(protocol::files::read_observations(f).unwrap());
    }
    all.sort_by_key(|r| r.observation.t_capture.ns());
    protocol::files::write_observations(out, &all).unwrap();
}

fn e_cum(truth: &Path, estimates: &Path) -> f64 {
    // GOSPA's cut-off at 1 km: a track that lost the target still counts, as its error, against
    // the filter that lost it (with the default 10 m the pinhole chain's baseline, never within
    // 10 m of the target with the default bank, is unassigned and scores no rows at all).
    let out = run(Command::new(binary("sim-net"))
        .arg("score")
        .args(["--gospa-c", "1000"])
        .arg("--truth")
        .arg(truth)
        .arg("--estimates")
        .arg(estimates));
    String::from_utf8_lossy(&out.stdout)
        .lines()
        .find_map(|l| l.strip_prefix("E_cum (m*s)"))
        .and_then(|v| v.trim().parse().ok())
        .expect("an E_cum line")
}

/// Renders the three cameras of `scenario` (20 s), runs the edge node with the committed
/// YOLO-OBB model on each, checks the detection quality, fuses them with and without tilt and
/// returns the E_cum of both (baseline, tilt) and the quality report.
fn render_edge_fusion(
    name: &str,
    scenario: &str,
    min_rate: f64,
    max_roll_error_deg: f64,
) -> ([f64; 2], String) {
    let dir = tmpdir(name);
    let cameras = ["cam1", "cam2", "cam3"];
    let scenario = repo(scenario);
    for c in cameras {
        run(Command::new(binary("sim-net"))
            .args(["render", "--camera", c, "--duration", "20"])
            .arg("--scenario")
            .arg(&scenario)
            .arg("--out")
            .arg(&dir));
    }
    let mut observations = Vec::new();
    let mut report = String::new();
    for c in cameras {
        let cfg = edge_config(&dir, c, &yolo_detector());
        let obs = dir.join(format!("{c}-obs.csv"));
        run(Command::new(binary("edge-node"))
            .args(["run", "--dry-run", "--config"])
            .arg(&cfg)
            .arg("--observations-out")
            .arg(&obs));
        let q = edge_node::evaluate::evaluate(
            &dir.join(format!("{c}-camera.json")),
            &dir.join(format!("{c}-truth.csv")),
            &obs,
            16.0,
        )
        .unwrap();
        report += &edge_node::evaluate::format_quality(c, &q, 16.0);
        assert!(q.rate() >= min_rate, "{report}");
        assert!(q.centre_error_px <= 2.0, "{report}");
        assert!(q.roll_error_deg <= max_roll_error_deg, "{report}");
        // The committed model names its one class `drone`: every detection is a `uav`.
        let records = protocol::files::read_observations(&obs).unwrap();
        let classes: Vec<_> = records
            .iter()
            .flat_map(|r| r.observation.detections.iter().map(|d| d.class))
            .collect();
        assert!(
            !classes.is_empty() && classes.iter().all(|&c| c == protocol::ObjectClass::Uav),
            "{c}: {:?}",
            classes.iter().find(|&&c| c != protocol::ObjectClass::Uav)
        );
        observations.push(obs);
    }
    println!("{report}");
    let all = dir.join("observations.csv");
    merge(&observations, &all);
    let mut scores = [0.0; 2];
    for (slot, extra) in scores.iter_mut().zip([Some("--no-tilt"), None]) {
        let est = dir.join(format!("estimates-{}.csv", extra.is_some()));
        let mut cmd = Command::new(binary("fusion-center"));
        cmd.args(["replay", "--observations"])
            .arg(&all)
            .arg("--out")
            .arg(&est);
        if let Some(e) = extra {
            cmd.arg(e);
        }
        run(&mut cmd);
        *slot = e_cum(&dir.join("truth.csv"), &est);
    }
    let reduction = 100.0 * (scores[0] - scores[1]) / scores[0];
    println!(
        "{name}: render -> edge-node -> fusion: E_cum baseline {:.2}, tilt {:.2} m*s ({reduction:+.1} % reduction)",
        scores[0], scores[1]
    );
    assert!(scores.iter().all(|s| s.is_finite() && *s > 0.0));
    // `KEEP_EDGE_DIR=1` keeps the renders, observations and estimates for a look.
    if std::env::var_os("KEEP_EDGE_DIR").is_none() {
        let _ = std::fs::remove_dir_all(&dir);
    } else {
        println!("{name}: files kept in {}", dir.display());
    }
    (scores, report)
}

#[test]
fn render_edge_node_fusion_chain() {
    let (scores, _) = render_edge_fusion("edge-chain", "sim-net/scenarios/render.toml", 0.95, 5.0);
    // README: 5.76 → 3.76 m·s, −34.7 % with the default shared-camera bank (the joint bank:
    // 5.78 → 3.73, −35.5 %; the band allows ONNX Runtime's CPU kernels to differ a little
    // between machines). The adaptive single filter read 7.03 → 3.92, −44.3 %: the banks cut
    // the baseline's error more than the tilt filter's.
    let reduction = 100.0 * (scores[0] - scores[1]) / scores[0];
    assert!(
        (32.5..=38.5).contains(&reduction),
        "the tilt cue from real detections: {scores:?}, {reduction:.1} %"
    );
}

/// Issue 12: through wide (70°) distorted pinhole lenses with the drone imaged ~22° and ~12°
/// off axis, the edge measures roll in the line-of-sight plane (`los_box`) and the tilt cue
/// keeps its gain end to end. (The committed detector, trained on FOV-linear renders only, finds
/// 87–96 % of the lens-warped drones there, not 95 % on every camera: issue 12's detector item.)
#[test]
fn render_edge_node_fusion_chain_through_wide_distorted_pinholes() {
    let (scores, report) = render_edge_fusion(
        "edge-chain-pinhole",
        "sim-net/scenarios/render-pinhole.toml",
        0.85,
        5.0,
    );
    let reduction = 100.0 * (scores[0] - scores[1]) / scores[0];
    assert!(reduction >= 40.0, "{report}\n{scores:?}: {reduction:.1} %");
    // The baseline loses the close, fast target in this geometry (E_cum ~1 370 m·s with the
    // default shared-camera bank, ~460 with the joint one), so the ratio alone says little:
    // the tilt filter's own error is bounded too. Measured 31.6 m·s with the default bank
    // (README; 31.5 with the joint bank): the flight has two windows of 2 s where one camera
    // alone sees the target at ~20 m, and every bank or fixed process noise with a high level
    // coasts them worse (fixed: PSD 0.6× → 10.1, 1× → 13.3, 2.4× → 34.4); the adaptive single
    // filter read 13.3.
    assert!((28.0..=35.0).contains(&scores[1]), "{report}\n{scores:?}");
}

#[test]
fn bad_input_gives_clear_errors() {
    let dir = tmpdir("edge-bad");
    run(Command::new(binary("sim-net"))
        .args(["render", "--camera", "cam1", "--duration", "2"])
        .arg("--scenario")
        .arg(repo("sim-net/scenarios/render.toml"))
        .arg("--out")
        .arg(&dir));
    let fails = |cfg: &Path, needle: &str| {
        let out = Command::new(binary("edge-node"))
            .args(["run", "--dry-run", "--config"])
            .arg(cfg)
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "{cfg:?} should fail");
        assert!(err.contains(needle), "expected `{needle}` in:\n{err}");
    };
    // A missing model file.
    let cfg = edge_config(
        &dir,
        "cam1",
        "[detector]\nkind = \"yolo\"\nmodel = \"/nonexistent/model.onnx\"\n",
    );
    fails(&cfg, "/nonexistent/model.onnx");
    // A video that cannot be read.
    let motion = "[detector]\nkind = \"motion\"\n";
    let cfg = edge_config(&dir, "cam1", motion);
    let video = dir.join("cam1.avi");
    let good = std::fs::read(&video).unwrap();
    std::fs::write(&video, b"not a video at all").unwrap();
    fails(&cfg, "could not open");
    // A truncated video (camera unplugged mid-recording): the frames before the cut are
    // processed and the node ends cleanly.
    std::fs::write(&video, &good[..good.len() / 2]).unwrap();
    let out = run(Command::new(binary("edge-node"))
        .args(["run", "--dry-run", "--config"])
        .arg(&cfg));
    let lines = String::from_utf8_lossy(&out.stdout).lines().count();
    assert!(
        (10..61).contains(&lines),
        "observations before the cut: {lines}"
    );
    // A config with a typo names the key.
    let typo = dir.join("typo.toml");
    std::fs::write(
        &typo,
        std::fs::read_to_string(&cfg)
            .unwrap()
            .replace("fov_x_deg", "fovx_deg"),
    )
    .unwrap();
    fails(&typo, "fovx_deg");
    // A camera model made for another image size than the video's is refused, naming both.
    std::fs::write(&video, &good).unwrap();
    let resized = dir.join("resized.toml");
    std::fs::write(
        &resized,
        std::fs::read_to_string(&cfg)
            .unwrap()
            .replace("width = 640", "width = 1280")
            .replace("height = 360", "height = 720"),
    )
    .unwrap();
    fails(&resized, "delivers 640x360 frames but the camera model");
    // The annotated video is written and readable.
    let annotated = dir.join("annotated.mp4");
    run(Command::new(binary("edge-node"))
        .args(["run", "--dry-run", "--config"])
        .arg(&cfg)
        .arg("--annotate")
        .arg(&annotated));
    assert!(
        std::fs::metadata(&annotated).map(|m| m.len()).unwrap_or(0) > 1000,
        "annotated video written"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_mobile_camera_takes_its_pose_from_the_pose_topic_and_counts_malformed_samples() {
    use protocol::pose::PoseSample;
    use zenoh::Wait;
    let dir = tmpdir("edge-mobile");
    run(Command::new(binary("sim-net"))
        .args(["render", "--camera", "cam1", "--duration", "4"])
        .arg("--scenario")
        .arg(repo("sim-net/scenarios/render.toml"))
        .arg("--out")
        .arg(&dir));
    let cfg = edge_config(&dir, "cam1", "[detector]\nkind = \"motion\"\n");
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("cam1-camera.json")).unwrap())
            .unwrap();
    let t0 = json["t0_ns"].as_i64().unwrap();
    let pos: [f64; 3] = serde_json::from_value(json["position"].clone()).unwrap();
    let q: [f64; 4] = serde_json::from_value(json["world_from_cam_wxyz"].clone()).unwrap();
    // The same camera, but mobile: its pose comes from odometry samples (body = camera here).
    let text = std::fs::read_to_string(&cfg).unwrap();
    let start = text.find("[extrinsics]").unwrap();
    let end = text.find("[detector]").unwrap();
    let mobile = format!(
        "{}[extrinsics]\nkind = \"mobile\"\nmax_gap_s = 0.2\n{}",
        &text[..start],
        &text[end..]
    );
    std::fs::write(&cfg, mobile).unwrap();
    let port = integration_tests::free_port();
    let endpoint = format!("tcp/127.0.0.1:{port}");
    let obs = dir.join("obs.csv");
    let node = Command::new(binary("edge-node"))
        .args([
            "run",
            "--dry-run",
            "--no-multicast-scouting",
            "--listen",
            &endpoint,
        ])
        .arg("--config")
        .arg(&cfg)
        .arg("--observations-out")
        .arg(&obs)
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let session = protocol::transport::ZenohArgs::loopback(&[], &[endpoint])
        .open()
        .unwrap();
    let publisher = session
        .declare_publisher(protocol::keys::pose_key("default", "cam1"))
        .wait()
        .unwrap();
    let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    let flag = stop.clone();
    let feeder = std::thread::spawn(move || {
        while !flag.load(std::sync::atomic::Ordering::Relaxed) {
            for k in -10..100 {
                let s = PoseSample {
                    t_ns: t0 + k * 50_000_000,
                    position: pos,
                    world_from_body: q,
                    gimbal_ypr: [0.0, 0.0, 0.0],
                };
                let _ = publisher.put(protocol::wire::encode(&s).unwrap()).wait();
            }
            // Garbage and an invalid (non-unit) pose: counted, never used.
            let _ = publisher.put(vec![0xFFu8, 1, 2, 3]).wait();
            let bad = PoseSample {
                t_ns: t0,
                position: [0.0; 3],
                world_from_body: [3.0, 0.0, 0.0, 0.0],
                gimbal_ypr: [0.0; 3],
            };
            let _ = publisher.put(protocol::wire::encode(&bad).unwrap()).wait();
            std::thread::sleep(std::time::Duration::from_millis(20));
        }
    });
    let out = node.wait_with_output().unwrap();
    stop.store(true, std::sync::atomic::Ordering::Relaxed);
    let _ = feeder.join();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{err}");
    let summary = err.lines().last().unwrap_or("");
    let rejected: u64 = summary
        .split(", ")
        .find_map(|p| p.strip_suffix(" pose samples rejected"))
        .and_then(|n| n.parse().ok())
        .unwrap_or(0);
    assert!(rejected > 0, "malformed poses are counted: {summary}");
    let records = protocol::files::read_observations(&obs).unwrap();
    assert!(records.len() > 30, "frames fused with a pose: {summary}");
    for r in &records {
        let o = &r.observation;
        assert!(
            (o.cam_position[0] - pos[0]).abs() < 1e-9,
            "{:?}",
            o.cam_position
        );
        assert!((o.world_from_cam[0] - q[0]).abs() < 1e-6);
        // The motion detector does not classify.
        assert!(o
            .detections
            .iter()
            .all(|d| d.class == protocol::ObjectClass::Unknown));
    }
    assert!(records.iter().any(|r| !r.observation.detections.is_empty()));
    let _ = std::fs::remove_dir_all(&dir);
}

/// An edge node killed with SIGKILL mid-video and started again: the fusion center keeps
/// running and fuses the restarted node's observations (new capture times, sequence from 0).
#[test]
fn a_killed_edge_node_restarts_and_is_fused_again() {
    use integration_tests::Guarded;
    use std::process::Stdio;
    use std::time::Duration;
    let dir = tmpdir("edge-restart");
    run(Command::new(binary("sim-net"))
        .args(["render", "--camera", "cam1", "--duration", "8"])
        .arg("--scenario")
        .arg(repo("sim-net/scenarios/render.toml"))
        .arg("--out")
        .arg(&dir));
    let cfg = edge_config(&dir, "cam1", &yolo_detector());
    // Capture times from the host clock at each start (a live camera's behaviour).
    let text = std::fs::read_to_string(&cfg).unwrap();
    let live: String = text
        .lines()
        .filter(|l| !l.starts_with("start_ns"))
        .map(|l| format!("{l}\n"))
        .collect();
    std::fs::write(&cfg, live).unwrap();
    let port = integration_tests::free_port();
    let endpoint = format!("tcp/127.0.0.1:{port}");
    let mut fc = Guarded::spawn(
        integration_tests::fusion_center_run(&dir)
            .args(["--listen", &endpoint, "--no-multicast-scouting"])
            .args(["--duration", "150", "--exit-when-idle", "15"]),
        "fusion-center run",
    );
    integration_tests::wait_for_port("the fusion center", port, integration_tests::STEP);
    let watch = integration_tests::FusionWatch::connect(&endpoint, "fusion");
    let edge = || {
        let mut cmd = Command::new(binary("edge-node"));
        cmd.args(["run", "--connect", &endpoint, "--no-multicast-scouting"])
            .arg("--config")
            .arg(&cfg)
            .env(
                "ORT_DYLIB_PATH",
                std::env::var("ORT_DYLIB_PATH").unwrap_or_default(),
            )
            .stdout(Stdio::null())
            .stderr(Stdio::null());
        Guarded::spawn(&mut cmd, "edge-node run")
    };
    let mut first = edge();
    // Killed once the fusion center has taken 30 of its frames (about 1 s of the 8 s video;
    // a fixed 4 s wait saw only 10 when the node's start-up took longer on a loaded machine).
    watch.wait_fused("cam1 fused before the kill", "cam1", 30);
    first.kill(); // SIGKILL, mid-video
    let restarted_ns = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .unwrap()
        .as_nanos() as i64;
    let mut second = edge();
    let status = second.wait_timeout(Duration::from_secs(120));
    assert!(
        status.is_some_and(|s| s.success()),
        "the restarted edge node ran the video to its end: {status:?}"
    );
    drop(watch);
    let status = fc.wait_timeout(Duration::from_secs(60));
    assert!(
        status.is_some_and(|s| s.success()),
        "the fusion center stopped when idle: {status:?}"
    );
    let received = protocol::files::read_observations(&dir.join("received.csv")).unwrap();
    let before = received
        .iter()
        // By arrival (the fusion center's clock), not capture time: the node stamps a video
        // file's frames from its start time at the file's frame rate, ahead of the host clock
        // when it decodes faster than real time (a loaded run counted 24 of 30 fused frames).
        .filter(|r| r.t_arrival_ns < restarted_ns)
        .count();
    let after = received.len() - before;
    assert!(before >= 30, "fused before the kill: {before}");
    // The whole video again (240 frames), give or take the first ones before routes settle.
    assert!(after > 200, "fused after the restart: {after}");
    let summary: protocol::status::FusionStatus =
        serde_json::from_str(&std::fs::read_to_string(dir.join("summary.json")).unwrap()).unwrap();
    let cam = summary.cameras.iter().find(|c| c.camera == "cam1").unwrap();
    assert_eq!(cam.too_late + cam.duplicate + cam.invalid, 0, "{cam:?}");
    assert_eq!(cam.received as usize, received.len());
    let _ = std::fs::remove_dir_all(&dir);
}
