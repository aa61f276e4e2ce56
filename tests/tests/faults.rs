//! Faults: a virtual camera killed and restarted mid-run is fused again; a fusion center
//! killed with SIGKILL leaves a recording readable up to its last complete chunk.

use integration_tests::{binary, free_port, tmpdir};
use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

fn scenario() -> String {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../sim-net/scenarios/default.toml")
        .display()
        .to_string()
}

fn fusion(port: u16, dir: &Path, extra: &[&str]) -> Child {
    Command::new(binary("fusion-center"))
        .args([
            "run",
            "--listen",
            &format!("tcp/127.0.0.1:{port}"),
            "--no-multicast-scouting",
            "--record",
        ])
        .arg(dir.join("fusion.mcap"))
        .arg("--observations-out")
        .arg(dir.join("received.csv"))
        .arg("--summary-out")
        .arg(dir.join("summary.json"))
        .args(extra)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .expect("starting fusion-center")
}

fn cameras(port: u16, camera: &str, skip: f64) -> Child {
    Command::new(binary("sim-net"))
        .args([
            "cameras",
            "--scenario",
            &scenario(),
            "--speed",
            "4",
            "--camera",
            camera,
        ])
        .args([
            "--skip",
            &skip.to_string(),
            "--wait-for",
            "fusion",
            "--no-multicast-scouting",
        ])
        .args(["--connect", &format!("tcp/127.0.0.1:{port}")])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .expect("starting sim-net cameras")
}

fn kill(child: &mut Child) {
    let _ = child.kill();
    let _ = child.wait();
}

#[test]
fn restarted_camera_is_fused_again() {
    let dir = tmpdir("restart");
    let port = free_port();
    let mut fc = fusion(port, &dir, &["--duration", "20"]);
    let mut others = cameras(port, "cam2", 0.0);
    let mut cam1 = cameras(port, "cam1", 0.0);
    let started = Instant::now();
    std::thread::sleep(Duration::from_secs(5));
    kill(&mut cam1);
    std::thread::sleep(Duration::from_secs(2));
    // Resume where the scenario is now (4× speed), with a margin.
    let resume_at = started.elapsed().as_secs_f64() * 4.0 + 2.0;
    let mut cam1 = cameras(port, "cam1", resume_at);
    std::thread::sleep(Duration::from_secs(6));
    kill(&mut cam1);
    kill(&mut others);
    let _ = fc.wait();
    let received = protocol::files::read_observations(&dir.join("received.csv")).unwrap();
    let start = received
        .iter()
        .map(|r| r.observation.t_capture.ns())
        .min()
        .unwrap();
    let late_cam1 = received
        .iter()
        .filter(|r| r.observation.camera.as_str() == "cam1")
        .filter(|r| {
            r.observation
                .t_capture
                .seconds_since(protocol::CaptureTime(start))
                > resume_at - 1.0
        })
        .count();
    assert!(
        late_cam1 > 50,
        "cam1 was fused again after its restart: {late_cam1} observations"
    );
    let summary = std::fs::read_to_string(dir.join("summary.json")).unwrap();
    assert!(
        summary.contains("cam1") && summary.contains("cam2"),
        "{summary}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn recording_survives_sigkill() {
    let dir = tmpdir("sigkill");
    let port = free_port();
    let mut fc = fusion(port, &dir, &[]);
    let mut cams = cameras(port, "cam1", 0.0);
    std::thread::sleep(Duration::from_secs(6));
    kill(&mut fc); // SIGKILL: no chance to finish the file
    kill(&mut cams);
    let rec = fusion_center::record::read_recording(&dir.join("fusion.mcap")).expect("readable");
    assert!(rec.truncated, "no footer after SIGKILL");
    assert!(
        rec.observations.len() > 100,
        "{} observations survived",
        rec.observations.len()
    );
    assert!(!rec.tracks.is_empty());
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn proxy_impairs_real_traffic_on_its_way_to_the_fusion_center() {
    let dir = tmpdir("proxy");
    let (fc_port, proxy_port) = (free_port(), free_port());
    let mut fc = fusion(fc_port, &dir, &["--duration", "12"]);
    let proxy = Command::new(binary("sim-net"))
        .args([
            "proxy",
            "--from",
            "tiltfuse/raw",
            "--to",
            "tiltfuse/default",
            "--impairment",
            "demo",
        ])
        .args(["--duration", "11", "--no-multicast-scouting"])
        .args(["--listen", &format!("tcp/127.0.0.1:{proxy_port}")])
        .args(["--connect", &format!("tcp/127.0.0.1:{fc_port}")])
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .expect("starting the proxy");
    std::thread::sleep(Duration::from_secs(2));
    let mut cams = Command::new(binary("sim-net"))
        .args([
            "cameras",
            "--scenario",
            &scenario(),
            "--speed",
            "4",
            "--site",
            "raw",
            "--no-multicast-scouting",
        ])
        .args(["--connect", &format!("tcp/127.0.0.1:{proxy_port}")])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .expect("starting sim-net cameras");
    std::thread::sleep(Duration::from_secs(8));
    kill(&mut cams);
    let out = proxy.wait_with_output().expect("proxy output");
    let _ = fc.wait();
    let report = String::from_utf8_lossy(&out.stdout);
    assert!(
        report.contains("forwarded") && report.contains("dropped"),
        "{report}"
    );
    let summary: protocol::status::FusionStatus =
        serde_json::from_str(&std::fs::read_to_string(dir.join("summary.json")).unwrap()).unwrap();
    let received: u64 = summary.cameras.iter().map(|c| c.received).sum();
    assert!(
        received > 300,
        "the fusion center got traffic through the proxy: {summary:?}"
    );
    assert!(
        summary.cameras.iter().any(|c| c.duplicate > 0),
        "duplication reached the fusion center"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn cameras_reconnect_to_a_restarted_fusion_center() {
    let dir = tmpdir("fc-restart");
    let port = free_port();
    let mut fc = fusion(port, &dir, &[]);
    let mut cams = cameras(port, "cam1", 0.0);
    std::thread::sleep(Duration::from_secs(4));
    kill(&mut fc);
    std::thread::sleep(Duration::from_secs(1));
    let dir2 = dir.join("second");
    std::fs::create_dir_all(&dir2).unwrap();
    let mut fc2 = fusion(port, &dir2, &["--duration", "8"]);
    let _ = fc2.wait();
    kill(&mut cams);
    let summary: protocol::status::FusionStatus =
        serde_json::from_str(&std::fs::read_to_string(dir2.join("summary.json")).unwrap()).unwrap();
    let received: u64 = summary.cameras.iter().map(|c| c.received).sum();
    assert!(
        received > 100,
        "the camera reconnected to the new fusion center: {summary:?}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

fn router(port: u16) -> Child {
    Command::new(binary("zrouter"))
        .args(["--listen", &format!("tcp/127.0.0.1:{port}")])
        .arg("--no-multicast-scouting")
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .expect("starting zrouter")
}

#[test]
fn fusion_resumes_after_the_router_between_processes_restarts() {
    let dir = tmpdir("router-restart");
    let port = free_port();
    let mut r = router(port);
    std::thread::sleep(Duration::from_millis(500));
    let connect = format!("tcp/127.0.0.1:{port}");
    let mut fc = Command::new(binary("fusion-center"))
        .args(["run", "--mode", "client", "--connect", &connect])
        .arg("--no-multicast-scouting")
        .arg("--observations-out")
        .arg(dir.join("received.csv"))
        .arg("--summary-out")
        .arg(dir.join("summary.json"))
        .args(["--duration", "16"])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .expect("starting fusion-center");
    let mut cams = Command::new(binary("sim-net"))
        .args(["cameras", "--scenario", &scenario(), "--speed", "4"])
        .args(["--camera", "cam2", "--wait-for", "fusion"])
        .args(["--mode", "client", "--connect", &connect])
        .arg("--no-multicast-scouting")
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .expect("starting sim-net cameras");
    std::thread::sleep(Duration::from_secs(5));
    kill(&mut r);
    std::thread::sleep(Duration::from_secs(1));
    let restarted = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_nanos() as i64)
        .unwrap_or(0);
    let mut r = router(port);
    let _ = fc.wait();
    kill(&mut cams);
    kill(&mut r);
    let received = protocol::files::read_observations(&dir.join("received.csv")).unwrap();
    let before = received
        .iter()
        .filter(|o| o.t_arrival_ns < restarted)
        .count();
    let after = received.len() - before;
    assert!(before > 100, "fused before the restart: {before}");
    assert!(
        after > 100,
        "fused again through the restarted router: {after} (before: {before})"
    );
    let _ = std::fs::remove_dir_all(&dir);
}
