//! Edge-node features end to end through the real binaries (issue 13): a camera posed from a
//! pose file publishes the file's pose, interpolated to each capture time; observations the
//! edge node signs are accepted by a fusion center holding its public key and rejected
//! (counted) by one holding another; a video file given as a live source (a URL) is grabbed on
//! its own thread and the frames the slower detector never sees are counted as dropped; and
//! SIGTERM stops a node on a live source cleanly.

use integration_tests::{
    binary, free_port, heavy_lock, poll_until, read_or_empty, repo, run_ok as run, tmpdir,
    wait_for_port, Guarded, STEP,
};
use protocol::status::FusionStatus;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::Duration;

/// Renders `seconds` of camera cam1 of the render scenario into `dir`; its description.
fn render(dir: &Path, seconds: f64) -> edge_node::evaluate::RenderedCamera {
    run(Command::new(binary("sim-net"))
        .args([
            "render",
            "--camera",
            "cam1",
            "--duration",
            &seconds.to_string(),
        ])
        .arg("--scenario")
        .arg(repo("sim-net/scenarios/render.toml"))
        .arg("--out")
        .arg(dir));
    edge_node::evaluate::RenderedCamera::load(&dir.join("cam1-camera.json")).unwrap()
}

/// The rendered camera's edge config with `detector`, its `[extrinsics]` table replaced by
/// `extrinsics` when given, `top` inserted among the top-level keys and the `start_ns` line
/// dropped when `live_clock` (capture times from the host clock at start).
fn edge_config(
    dir: &Path,
    name: &str,
    cam: &edge_node::evaluate::RenderedCamera,
    detector: &str,
    extrinsics: Option<&str>,
    top: &str,
    live_clock: bool,
) -> PathBuf {
    let mut text = cam.edge_config(&dir.join("cam1.avi"), detector).unwrap();
    if let Some(e) = extrinsics {
        let start = text.find("[extrinsics]").expect("an [extrinsics] table");
        let end = text.find("[detector]").expect("a [detector] table");
        text = format!("{}{e}{}", &text[..start], &text[end..]);
    }
    let first = text.find('\n').unwrap() + 1;
    text.insert_str(first, top);
    if live_clock {
        text = text
            .lines()
            .filter(|l| !l.starts_with("start_ns"))
            .map(|l| format!("{l}\n"))
            .collect();
    }
    let path = dir.join(format!("{name}.toml"));
    std::fs::write(&path, text).unwrap();
    path
}

const MOTION: &str = "[detector]\nkind = \"motion\"\n";

fn yolo() -> String {
    format!(
        "[detector]\nkind = \"yolo\"\nmodel = {:?}\n",
        repo("models/drone-obb-640.onnx").display().to_string()
    )
}

/// `q` normalised.
fn unit(q: [f64; 4]) -> [f64; 4] {
    let n = q.iter().map(|x| x * x).sum::<f64>().sqrt();
    q.map(|x| x / n)
}

/// Hamilton product `a ⊗ b` (`[w, x, y, z]`).
fn mul(a: [f64; 4], b: [f64; 4]) -> [f64; 4] {
    [
        a[0] * b[0] - a[1] * b[1] - a[2] * b[2] - a[3] * b[3],
        a[0] * b[1] + a[1] * b[0] + a[2] * b[3] - a[3] * b[2],
        a[0] * b[2] - a[1] * b[3] + a[2] * b[0] + a[3] * b[1],
        a[0] * b[3] + a[1] * b[2] - a[2] * b[1] + a[3] * b[0],
    ]
}

/// Spherical interpolation from `a` to `b` (same hemisphere, not parallel) at `s`.
fn slerp(a: [f64; 4], b: [f64; 4], s: f64) -> [f64; 4] {
    let dot: f64 = a.iter().zip(&b).map(|(x, y)| x * y).sum();
    let theta = dot.clamp(-1.0, 1.0).acos();
    let (wa, wb) = (
        ((1.0 - s) * theta).sin() / theta.sin(),
        (s * theta).sin() / theta.sin(),
    );
    [0, 1, 2, 3].map(|i| wa * a[i] + wb * b[i])
}

/// The angle between two attitudes (rad), sign of the quaternions ignored.
fn angle(a: [f64; 4], b: [f64; 4]) -> f64 {
    let dot: f64 = a.iter().zip(&b).map(|(x, y)| x * y).sum();
    2.0 * dot.abs().min(1.0).acos()
}

/// A camera whose `[extrinsics]` is a pose file (`kind = "pose_file"`): every observation
/// carries the file's pose interpolated to its capture time — the position linearly, the
/// attitude by slerp — not the rendered camera's fixed pose.
#[test]
fn a_camera_posed_from_a_pose_file_publishes_the_files_pose_at_each_capture_time() {
    let dir = tmpdir("edge-posefile");
    let cam = render(&dir, 2.0);
    // Two samples bracketing the video (2 s from t0): the camera moves 4 m north and 2 m up
    // and turns 20° about its down axis in between.
    let (ta, tb) = (cam.t0_ns - 500_000_000, cam.t0_ns + 2_500_000_000);
    let pa = cam.position;
    let pb = [pa[0] + 4.0, pa[1], pa[2] - 2.0];
    let qa = unit(cam.world_from_cam_wxyz);
    let half = 10f64.to_radians();
    let qb = unit(mul([half.cos(), 0.0, 0.0, half.sin()], qa));
    let row = |t: i64, p: [f64; 3], q: [f64; 4]| {
        format!(
            "{t},{},{},{},{},{},{},{}\n",
            p[0], p[1], p[2], q[0], q[1], q[2], q[3]
        )
    };
    let log = dir.join("cam1-moving-pose.csv");
    std::fs::write(
        &log,
        format!(
            "t_ns,x,y,z,qw,qx,qy,qz\n{}{}",
            row(ta, pa, qa),
            row(tb, pb, qb)
        ),
    )
    .unwrap();
    let extrinsics = format!(
        "[extrinsics]\nkind = \"pose_file\"\nfile = {:?}\n",
        log.display().to_string()
    );
    let cfg = edge_config(&dir, "posefile", &cam, MOTION, Some(&extrinsics), "", false);
    let obs = dir.join("obs.csv");
    let out = run(Command::new(binary("edge-node"))
        .args(["run", "--dry-run", "--config"])
        .arg(&cfg)
        .arg("--observations-out")
        .arg(&obs)
        .stdout(Stdio::null()));
    let err = String::from_utf8_lossy(&out.stderr);
    let records = protocol::files::read_observations(&obs).unwrap();
    assert!(
        records.len() >= 50,
        "{} observations of a 2 s video at {} fps: {err}",
        records.len(),
        cam.fps
    );
    let mut worst = (0.0f64, 0.0f64);
    for r in &records {
        let o = &r.observation;
        let s = (o.t_capture.ns() - ta) as f64 / (tb - ta) as f64;
        let p: Vec<f64> = (0..3).map(|i| pa[i] + s * (pb[i] - pa[i])).collect();
        let q = slerp(qa, qb, s);
        let dp = (0..3)
            .map(|i| (o.cam_position[i] - p[i]).abs())
            .fold(0.0, f64::max);
        let dq = angle(o.world_from_cam, q);
        assert!(
            dp < 1e-6 && dq < 1e-6,
            "seq {} at s = {s:.3}: position {:?}, expected {p:?}; attitude {:?} is {:.3e} rad \
             from the interpolated {q:?}",
            o.seq.0,
            o.cam_position,
            o.world_from_cam,
            dq
        );
        worst = (worst.0.max(dp), worst.1.max(dq));
    }
    // The poses really vary over the video (not the same pose for every frame).
    let first = &records.first().unwrap().observation;
    let last = &records.last().unwrap().observation;
    assert!(
        last.cam_position[0] - first.cam_position[0] > 2.0,
        "{:?} .. {:?}",
        first.cam_position,
        last.cam_position
    );
    assert!(angle(first.world_from_cam, last.world_from_cam) > 8f64.to_radians());
    println!(
        "{} observations, worst errors {:.1e} m, {:.1e} rad",
        records.len(),
        worst.0,
        worst.1
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// The `[signing.public_keys]` lines `fusion-center keygen` prints, as `(camera, hex)`.
fn keygen(out: &Path, cameras: &[&str]) -> Vec<(String, String)> {
    let o = run(Command::new(binary("fusion-center"))
        .args(["keygen", "--out"])
        .arg(out)
        .args(cameras));
    String::from_utf8_lossy(&o.stdout)
        .lines()
        .filter_map(|l| l.split_once(" = "))
        .map(|(c, k)| (c.trim().to_string(), k.trim().to_string()))
        .collect()
}

/// Two edge nodes sign their observations with their own keys (`signing_key`); the fusion
/// center holds cam1's public key and, for cam2, the public key of another key pair. cam1's
/// observations are accepted and fused with nothing rejected; every cam2 observation that
/// arrives is rejected as forged, counted, and none is fused.
#[test]
fn signed_edge_observations_are_accepted_with_the_right_key_and_rejected_with_a_wrong_one() {
    let _heavy = heavy_lock();
    let dir = tmpdir("edge-signing");
    let cam = render(&dir, 3.0);
    let keys = keygen(&dir.join("keys"), &["cam1", "cam2"]);
    let other = keygen(&dir.join("other"), &["cam2"]);
    let key_of = |set: &[(String, String)], c: &str| {
        set.iter()
            .find(|(k, _)| k == c)
            .map(|(_, v)| v.clone())
            .unwrap_or_else(|| panic!("keygen printed no key of {c}: {set:?}"))
    };
    let fusion_toml = dir.join("fusion.toml");
    std::fs::write(
        &fusion_toml,
        format!(
            "cameras = [\"cam1\", \"cam2\"]\n[signing.public_keys]\ncam1 = {}\ncam2 = {}\n",
            key_of(&keys, "cam1"),
            key_of(&other, "cam2")
        ),
    )
    .unwrap();
    let port = free_port();
    let endpoint = format!("tcp/127.0.0.1:{port}");
    let mut fc = integration_tests::Guarded::spawn(
        integration_tests::fusion_center_run(&dir)
            .args(["--listen", &endpoint, "--no-multicast-scouting"])
            .arg("--config")
            .arg(&fusion_toml)
            .args(["--duration", "60", "--exit-when-idle", "3"])
            .stderr(std::fs::File::create(dir.join("fusion.log")).unwrap()),
        "fusion-center",
    );
    wait_for_port("the fusion center", port, Duration::from_secs(15));
    let nodes: Vec<(String, integration_tests::Guarded)> = ["cam1", "cam2"]
        .iter()
        .map(|c| {
            let top = format!(
                "signing_key = {:?}\n",
                dir.join("keys")
                    .join(format!("{c}.key"))
                    .display()
                    .to_string()
            );
            let cfg = edge_config(&dir, c, &cam, MOTION, None, &top, true);
            let text = std::fs::read_to_string(&cfg).unwrap().replacen(
                "camera = \"cam1\"",
                &format!("camera = {c:?}"),
                1,
            );
            std::fs::write(&cfg, text).unwrap();
            let node = integration_tests::Guarded::spawn(
                Command::new(binary("edge-node"))
                    .args(["run", "--connect", &endpoint, "--no-multicast-scouting"])
                    .arg("--config")
                    .arg(&cfg)
                    .stdout(Stdio::null())
                    .stderr(std::fs::File::create(dir.join(format!("{c}.log"))).unwrap()),
                "edge-node",
            );
            (c.to_string(), node)
        })
        .collect();
    for (c, mut node) in nodes {
        let st = node.wait_timeout(Duration::from_secs(40));
        assert!(
            st.is_some_and(|s| s.success()),
            "edge node {c}: {st:?}\n{}",
            read_or_empty(&dir.join(format!("{c}.log")))
        );
    }
    let st = fc.wait_timeout(Duration::from_secs(30));
    let fusion_log = read_or_empty(&dir.join("fusion.log"));
    assert!(
        st.is_some_and(|s| s.success()),
        "fusion center: {st:?}\n{fusion_log}"
    );
    let summary: FusionStatus = serde_json::from_str(&read_or_empty(&dir.join("summary.json")))
        .unwrap_or_else(|e| panic!("the fusion center's summary: {e}\n{fusion_log}"));
    let camera = |c: &str| {
        summary
            .cameras
            .iter()
            .find(|s| s.camera == c)
            .unwrap_or_else(|| panic!("no {c} in {summary:?}"))
            .clone()
    };
    let (good, bad) = (camera("cam1"), camera("cam2"));
    let processed = |c: &str| -> u64 {
        let log = read_or_empty(&dir.join(format!("{c}.log")));
        log.lines()
            .last()
            .and_then(|l| l.split("processed ").nth(1))
            .and_then(|r| r.split_whitespace().next())
            .and_then(|n| n.parse().ok())
            .unwrap_or_else(|| panic!("no summary line in {c}'s log:\n{log}"))
    };
    let (sent_good, sent_bad) = (processed("cam1"), processed("cam2"));
    // The first samples may precede the subscription's route; the rest arrives.
    assert!(
        good.received * 2 > sent_good && good.fused > 0,
        "cam1 (right key): {good:?} of {sent_good} sent\n{fusion_log}"
    );
    assert!(
        good.rejected.values().all(|n| *n == 0),
        "cam1 (right key) had rejections: {good:?}"
    );
    let forged = bad.rejected.get("forged").copied().unwrap_or(0);
    assert!(
        forged * 2 > sent_bad,
        "cam2 (wrong key): {forged} rejected as forged of {sent_bad} sent: {bad:?}\n{fusion_log}"
    );
    assert_eq!(
        bad.rejected.values().sum::<u64>(),
        forged,
        "cam2: every rejection is a bad signature: {bad:?}"
    );
    assert_eq!(bad.fused, 0, "cam2 (wrong key) fused: {bad:?}");
    let received = protocol::files::read_observations(&dir.join("received.csv")).unwrap();
    assert!(
        received
            .iter()
            .all(|r| r.observation.camera.as_str() == "cam1"),
        "only cam1's observations are accepted"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// A video file given as a stream URL is a live source: a grabber thread reads it as fast as
/// it decodes and the detector (YOLO, far slower) takes the newest frame, so most frames are
/// never processed — counted as dropped in the node's report, not silently skipped.
#[test]
fn a_live_source_faster_than_the_detector_counts_the_frames_it_drops() {
    let _heavy = heavy_lock();
    let dir = tmpdir("edge-live");
    let cam = render(&dir, 4.0);
    let cfg = live_config(&dir, &cam);
    let obs = dir.join("obs.csv");
    let started = std::time::Instant::now();
    let out = run(Command::new(binary("edge-node"))
        .args(["run", "--dry-run", "--max-frames", "12", "--config"])
        .arg(&cfg)
        .arg("--observations-out")
        .arg(&obs)
        .stdout(Stdio::null()));
    let err = String::from_utf8_lossy(&out.stderr);
    let summary = err.lines().last().unwrap_or("");
    let number_before = |suffix: &str| -> u64 {
        summary
            .split(['(', ','])
            .find_map(|p| p.trim().strip_suffix(suffix))
            .and_then(|n| n.split_whitespace().last())
            .and_then(|n| n.parse().ok())
            .unwrap_or_else(|| panic!("no `{suffix}` in the summary `{summary}`\n{err}"))
    };
    let processed: u64 = summary
        .split("processed ")
        .nth(1)
        .and_then(|r| r.split_whitespace().next())
        .and_then(|n| n.parse().ok())
        .unwrap_or_else(|| panic!("no `processed N` in `{summary}`\n{err}"));
    let dropped = number_before(" dropped");
    assert_eq!(processed, 12, "--max-frames 12: {summary}");
    assert!(
        dropped >= 12,
        "a YOLO detector cannot keep up with decoding an MJPG file, so frames are dropped and \
         counted: {summary}"
    );
    let records = protocol::files::read_observations(&obs).unwrap();
    assert_eq!(records.len() as u64, processed, "{summary}");
    // Capture times increase and sequence numbers count processed frames (a dropped frame is
    // not a lost message: no gap in seq).
    for (k, w) in records.windows(2).enumerate() {
        assert!(
            w[1].observation.t_capture.ns() > w[0].observation.t_capture.ns(),
            "capture times must increase: {:?}",
            &records[k..k + 2]
        );
        assert_eq!(w[1].observation.seq.0, w[0].observation.seq.0 + 1);
    }
    println!("{summary} in {:?}", started.elapsed());
    let _ = std::fs::remove_dir_all(&dir);
}

/// An edge-node config whose source is the rendered video in `dir` opened as a live source
/// (a URL: grabbed on its own thread as fast as it decodes, reopened at its end).
fn live_config(dir: &Path, cam: &edge_node::evaluate::RenderedCamera) -> PathBuf {
    let cfg = edge_config(dir, "live", cam, &yolo(), None, "", false);
    let text = std::fs::read_to_string(&cfg).unwrap();
    let start = text.find("[source]").unwrap();
    let end = text.find("[model]").unwrap();
    let live = format!(
        "{}[source]\nkind = \"url\"\nurl = {:?}\n{}",
        &text[..start],
        dir.join("cam1.avi").display().to_string(),
        &text[end..]
    );
    std::fs::write(&cfg, live).unwrap();
    cfg
}

/// Issue 14, item 3: SIGTERM stops an edge node on a live source (signals through a tokio
/// signal task; the detector loop sleeps on the grabber's mailbox): it exits 0 and prints its
/// summary, with the frames it processed written. The live source is the rendered file
/// opened as a URL, which the grabber reopens at its end, so the node runs until stopped.
#[test]
fn sigterm_stops_an_edge_node_on_a_live_source_cleanly() {
    let _heavy = heavy_lock();
    let dir = tmpdir("edge-sigterm");
    let cam = render(&dir, 2.0);
    let cfg = live_config(&dir, &cam);
    let obs = dir.join("obs.csv");
    let log = dir.join("edge.log");
    let mut node = Guarded::spawn(
        Command::new(binary("edge-node"))
            .args(["run", "--dry-run", "--config"])
            .arg(&cfg)
            .arg("--observations-out")
            .arg(&obs)
            .stdout(Stdio::null())
            .stderr(std::fs::File::create(&log).unwrap()),
        "edge-node",
    );
    // The node is processing frames before the stop.
    poll_until("the live node's first frame", STEP, || {
        let text = std::fs::read_to_string(&log).unwrap_or_default();
        text.contains("first frame processed")
            .then_some(())
            .ok_or_else(|| text.lines().last().unwrap_or("").to_string())
    });
    node.signal("TERM");
    let exit = node.wait_timeout(Duration::from_secs(20));
    let err = std::fs::read_to_string(&log).unwrap_or_default();
    assert!(
        exit.is_some_and(|s| s.success()),
        "SIGTERM: a clean exit, not {exit:?}\n{err}"
    );
    assert!(err.contains("SIGTERM: stopping"), "{err}");
    let summary = err.lines().last().unwrap_or("");
    assert!(
        summary.contains("processed "),
        "the summary is printed: {err}"
    );
    let records = protocol::files::read_observations(&obs).unwrap();
    assert!(
        !records.is_empty(),
        "the frames processed are written: {err}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}
