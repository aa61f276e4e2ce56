//! Faults: a virtual camera killed and restarted mid-run is fused again; a fusion center
//! killed with SIGKILL leaves a recording readable up to its last complete chunk; cameras
//! reconnect to a restarted fusion center and through a restarted router; a killed fusion
//! center restarts from its snapshot. Each step waits on the fusion center's own progress (its
//! published tracks and status, seen by a `FusionWatch`), not on fixed sleeps: only the faults
//! themselves (a router down for 1 s) are timed.

use integration_tests::{
    binary, free_port, fusion_center_run, heavy_lock, poll_until, tmpdir, wait_for_port,
    FusionWatch as Watch, Guarded, STEP,
};
use std::path::Path;
use std::process::{Command, Stdio};
use std::time::Duration;

/// Stops a process the way a service manager does (SIGTERM: it finishes its files) and
/// waits for it.
fn terminate(process: &mut Guarded) {
    process.signal("TERM");
    if process.wait_timeout(STEP).is_none() {
        process.kill();
    }
}

fn scenario() -> String {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../sim-net/scenarios/default.toml")
        .display()
        .to_string()
}

fn fusion(port: u16, dir: &Path, extra: &[&str]) -> Command {
    let mut cmd = fusion_center_run(dir);
    cmd.args([
        "--listen",
        &format!("tcp/127.0.0.1:{port}"),
        "--no-multicast-scouting",
        "--record",
    ])
    .arg(dir.join("fusion.mcap"))
    .args(extra);
    cmd
}

fn cameras(port: u16, camera: &str, extra: &[&str]) -> Command {
    let mut cmd = Command::new(binary("sim-net"));
    cmd.args([
        "cameras",
        "--scenario",
        &scenario(),
        "--speed",
        "4",
        "--camera",
        camera,
    ])
    .args(["--wait-for", "fusion", "--no-multicast-scouting"])
    .args(["--connect", &format!("tcp/127.0.0.1:{port}")])
    .args(extra)
    .stdout(Stdio::null())
    .stderr(Stdio::null());
    cmd
}

/// Wall time (ns since the Unix epoch), the clock of `t_arrival_ns` and of the snapshots.
fn wall_ns() -> i64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_nanos() as i64)
        .unwrap_or(0)
}

fn summary(dir: &Path) -> protocol::status::FusionStatus {
    serde_json::from_str(&std::fs::read_to_string(dir.join("summary.json")).unwrap()).unwrap()
}

/// Observations of `camera` the fusion center fused after `since_ns` (wall time), at least:
/// its final `fused` counter less every observation of that camera it received before (it
/// cannot have fused more than it received).
fn fused_after(dir: &Path, camera: &str, since_ns: i64) -> (i64, u64, usize) {
    let fused = summary(dir)
        .cameras
        .iter()
        .find(|c| c.camera.as_str() == camera)
        .map_or(0, |c| c.fused);
    let received_before = protocol::files::read_observations(&dir.join("received.csv"))
        .unwrap()
        .iter()
        .filter(|r| r.observation.camera.as_str() == camera && r.t_arrival_ns < since_ns)
        .count();
    (
        fused as i64 - received_before as i64,
        fused,
        received_before,
    )
}

/// Issue 13 (overload): a fusion center that falls behind sheds what waited longer than
/// `max_queue_wait_s` for its filter, counted in its status (`shed`) and in no camera's
/// counters, rather than fusing ever staler input. A limit below any real wait sheds every
/// sample: nothing is received, everything the camera put on the wire is shed.
#[test]
fn samples_that_waited_past_max_queue_wait_are_shed_and_counted() {
    let _heavy = heavy_lock();
    let dir = tmpdir("shed");
    let text = std::fs::read_to_string(scenario()).unwrap();
    let short = dir.join("short.toml");
    std::fs::write(
        &short,
        text.replace("duration_s = 300.0", "duration_s = 3.0"),
    )
    .unwrap();
    let cfg = dir.join("fusion.toml");
    std::fs::write(&cfg, "max_queue_wait_s = 1e-9\n").unwrap();
    let port = free_port();
    let mut fc = Guarded::spawn(
        &mut fusion(port, &dir, &["--config", cfg.to_str().unwrap()]),
        "fusion-center",
    );
    wait_for_port("the fusion center", port, STEP);
    let watch = Watch::connect(&format!("tcp/127.0.0.1:{port}"), "fusion");
    let out = Command::new(binary("sim-net"))
        .args(["cameras", "--speed", "4", "--camera", "cam1", "--scenario"])
        .arg(&short)
        .args(["--wait-for", "fusion", "--no-multicast-scouting"])
        .args(["--connect", &format!("tcp/127.0.0.1:{port}")])
        .stderr(Stdio::null())
        .output()
        .unwrap();
    assert!(out.status.success(), "{out:?}");
    let report = String::from_utf8_lossy(&out.stdout).to_string();
    // The harness's report: "... sent N on wire M ...".
    let on_wire: u64 = report
        .split("on wire")
        .nth(1)
        .and_then(|r| r.split_whitespace().next())
        .and_then(|n| n.trim_matches(|c: char| !c.is_ascii_digit()).parse().ok())
        .unwrap_or_else(|| panic!("no `on wire` count in {report}"));
    assert!(on_wire > 20, "{report}");
    // Stopped only once its status has counted every sample (a stop is handled before what
    // is still queued).
    poll_until("every sample on the wire shed", STEP, || {
        let shed = watch.with(|s| s.status.as_ref().map_or(0, |st| st.shed));
        (shed >= on_wire)
            .then_some(())
            .ok_or_else(|| format!("{shed} of {on_wire} shed"))
    });
    terminate(&mut fc);
    let summary = summary(&dir);
    let received: u64 = summary.cameras.iter().map(|c| c.received).sum();
    assert_eq!(received, 0, "{summary:?}");
    assert_eq!(summary.shed, on_wire, "{summary:?}\n{report}");
    let _ = std::fs::remove_dir_all(&dir);
}

/// A camera killed and restarted mid-run is fused again. It resumes where the fusion center's
/// track is (`sim-net cameras --resume-with-track`), so that its observations neither arrive
/// too late for the reorder buffer nor alone ahead of the other camera, whatever its start-up
/// took (from wall time it missed by seconds under load).
#[test]
fn restarted_camera_is_fused_again() {
    let _heavy = heavy_lock();
    let dir = tmpdir("restart");
    let port = free_port();
    let mut fc = Guarded::spawn(&mut fusion(port, &dir, &[]), "fusion-center");
    wait_for_port("the fusion center", port, STEP);
    let watch = Watch::connect(&format!("tcp/127.0.0.1:{port}"), "fusion");
    let _others = Guarded::spawn(&mut cameras(port, "cam2", &[]), "cam2");
    let mut cam1 = Guarded::spawn(&mut cameras(port, "cam1", &[]), "cam1");
    watch.wait_fused("cam1 fused before its kill", "cam1", 100);
    cam1.kill();
    // cam2 alone for a while: the fusion center runs on without cam1.
    watch.wait_tracks("tracks from cam2 alone", 60);
    let fused_before = watch.fused("cam1");
    let _cam1 = Guarded::spawn(
        &mut cameras(port, "cam1", &["--resume-with-track"]),
        "cam1 again",
    );
    watch.wait_fused(
        &format!("cam1 fused again after its restart (had {fused_before})"),
        "cam1",
        fused_before + 150,
    );
    fc.signal("TERM");
    let _ = fc.wait_timeout(STEP);
    let summary = summary(&dir);
    let cam1 = summary
        .cameras
        .iter()
        .find(|c| c.camera.as_str() == "cam1")
        .cloned()
        .unwrap_or_else(|| panic!("no cam1 in {summary:?}"));
    eprintln!("cam1: {fused_before} fused before the kill; in all {cam1:?}");
    assert!(cam1.fused >= fused_before + 150, "{summary:?}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn recording_survives_sigkill() {
    let _heavy = heavy_lock();
    let dir = tmpdir("sigkill");
    let port = free_port();
    let mut fc = Guarded::spawn(&mut fusion(port, &dir, &[]), "fusion-center");
    wait_for_port("the fusion center", port, STEP);
    let watch = Watch::connect(&format!("tcp/127.0.0.1:{port}"), "fusion");
    let mut cams = Guarded::spawn(&mut cameras(port, "cam1", &[]), "sim-net cameras");
    watch.wait_tracks("tracks before the SIGKILL", 600);
    fc.kill(); // SIGKILL: no chance to finish the file
    cams.kill();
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
    let _heavy = heavy_lock();
    let dir = tmpdir("proxy");
    let (fc_port, proxy_port) = (free_port(), free_port());
    let mut fc = Guarded::spawn(&mut fusion(fc_port, &dir, &[]), "fusion-center");
    wait_for_port("the fusion center", fc_port, STEP);
    let watch = Watch::connect(&format!("tcp/127.0.0.1:{fc_port}"), "fusion");
    let mut proxy = Guarded::spawn(
        Command::new(binary("sim-net"))
            .args([
                "proxy",
                "--from",
                "tiltfuse/raw",
                "--to",
                "tiltfuse/default",
                "--impairment",
                "demo",
            ])
            .arg("--no-multicast-scouting")
            .args(["--listen", &format!("tcp/127.0.0.1:{proxy_port}")])
            .args(["--connect", &format!("tcp/127.0.0.1:{fc_port}")])
            .stdout(Stdio::piped())
            .stderr(Stdio::null()),
        "the proxy",
    );
    wait_for_port("the proxy", proxy_port, STEP);
    let mut cams = Guarded::spawn(
        Command::new(binary("sim-net"))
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
            .stderr(Stdio::null()),
        "sim-net cameras",
    );
    // Until the impairment has shown: duplicates reached the fusion center, with traffic.
    poll_until("duplicated traffic through the proxy", STEP, || {
        watch.with(|s| {
            let st = s.status.as_ref().ok_or("no status yet")?;
            let received: u64 = st.cameras.iter().map(|c| c.received).sum();
            let duplicate: u64 = st.cameras.iter().map(|c| c.duplicate).sum();
            (received > 300 && duplicate > 0)
                .then_some(())
                .ok_or_else(|| format!("{received} received, {duplicate} duplicates"))
        })
    });
    cams.kill();
    terminate(&mut proxy);
    let mut report = String::new();
    if let Some(mut out) = proxy.0.stdout.take() {
        let _ = std::io::Read::read_to_string(&mut out, &mut report);
    }
    terminate(&mut fc);
    assert!(
        report.contains("forwarded") && report.contains("dropped"),
        "{report}"
    );
    let summary = summary(&dir);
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
    let _heavy = heavy_lock();
    let dir = tmpdir("fc-restart");
    let port = free_port();
    let endpoint = format!("tcp/127.0.0.1:{port}");
    let mut fc = Guarded::spawn(&mut fusion(port, &dir, &[]), "fusion-center");
    wait_for_port("the fusion center", port, STEP);
    let watch = Watch::connect(&endpoint, "fusion");
    let mut cams = Guarded::spawn(&mut cameras(port, "cam1", &[]), "sim-net cameras");
    watch.wait_tracks("tracks before the kill", 100);
    drop(watch);
    fc.kill();
    let dir2 = dir.join("second");
    std::fs::create_dir_all(&dir2).unwrap();
    let mut fc2 = Guarded::spawn(&mut fusion(port, &dir2, &[]), "fusion-center");
    wait_for_port("the restarted fusion center", port, STEP);
    let watch = Watch::connect(&endpoint, "fusion");
    // The new process fuses what the reconnected camera sends, not only receives it.
    watch.wait_fused("cam1 fused by the restarted fusion center", "cam1", 100);
    // A hang-up (the terminal or SSH session of a hand-started fusion center closing) stops it
    // as SIGTERM does: a clean exit with its files finished (the summary read below).
    fc2.signal("HUP");
    let status = fc2.wait_timeout(STEP);
    assert!(
        status.is_some_and(|s| s.success()),
        "SIGHUP: a clean exit, got {status:?}"
    );
    cams.kill();
    let summary = summary(&dir2);
    let fused: u64 = summary
        .cameras
        .iter()
        .filter(|c| c.camera.as_str() == "cam1")
        .map(|c| c.fused)
        .sum();
    eprintln!("cam1: {fused} fused by the restarted fusion center");
    assert!(
        fused > 100,
        "the camera reconnected to the new fusion center and is fused: {summary:?}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

fn router(port: u16) -> Guarded {
    Guarded::spawn(
        Command::new(binary("zrouter"))
            .args(["--listen", &format!("tcp/127.0.0.1:{port}")])
            .arg("--no-multicast-scouting")
            .stdout(Stdio::null())
            .stderr(Stdio::null()),
        "zrouter",
    )
}

#[test]
fn fusion_resumes_after_the_router_between_processes_restarts() {
    let _heavy = heavy_lock();
    let dir = tmpdir("router-restart");
    let port = free_port();
    let mut r = router(port);
    wait_for_port("the router", port, STEP);
    let connect = format!("tcp/127.0.0.1:{port}");
    let mut fc = Guarded::spawn(
        fusion_center_run(&dir)
            .args(["--mode", "client", "--connect", &connect])
            .arg("--no-multicast-scouting"),
        "fusion-center",
    );
    let mut cams = Guarded::spawn(
        Command::new(binary("sim-net"))
            .args(["cameras", "--scenario", &scenario(), "--speed", "4"])
            .args(["--camera", "cam2", "--wait-for", "fusion"])
            .args(["--mode", "client", "--connect", &connect])
            .arg("--no-multicast-scouting")
            .stdout(Stdio::null())
            .stderr(Stdio::null()),
        "sim-net cameras",
    );
    let watch = Watch::connect(&connect, "fusion");
    watch.wait_fused("cam2 fused through the router", "cam2", 100);
    let fused_before = watch.fused("cam2");
    drop(watch);
    r.kill();
    // The fault under test: the router is away for a second.
    std::thread::sleep(Duration::from_secs(1));
    let restarted = wall_ns();
    let mut r = router(port);
    wait_for_port("the restarted router", port, STEP);
    let watch = Watch::connect(&connect, "fusion");
    watch.wait_fused(
        "cam2 fused again through the restarted router",
        "cam2",
        fused_before + 300,
    );
    terminate(&mut fc);
    cams.kill();
    r.kill();
    let received = protocol::files::read_observations(&dir.join("received.csv")).unwrap();
    let before = received
        .iter()
        .filter(|o| o.t_arrival_ns < restarted)
        .count();
    assert!(before > 100, "received before the restart: {before}");
    // Fused, not only received, after the restart: the fused counter grew by more than
    // everything that arrived before it.
    let (after, fused, _) = fused_after(&dir, "cam2", restarted);
    eprintln!("cam2: {fused} fused, {before} received before the restart: {after} after");
    assert!(
        after > 100,
        "fused again through the restarted router: at least {after} ({fused} fused in all, \
         {before} received before the restart)"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// σ (largest axis, m) below which the restarted fusion center's first estimate counts as the
/// restored, converged track rather than a new initialisation.
const SIGMA_CONVERGED_M: f64 = 1.0;

fn snapshot_fusion(connect: &str, node: &str, cfg: &Path, out: &Path, extra: &[&str]) -> Guarded {
    std::fs::create_dir_all(out).unwrap();
    Guarded::spawn(
        Command::new(binary("fusion-center"))
            .args(["run", "--node", node, "--connect", connect])
            .arg("--no-multicast-scouting")
            .arg("--config")
            .arg(cfg)
            .arg("--estimates-out")
            .arg(out.join("estimates.csv"))
            .arg("--observations-out")
            .arg(out.join("received.csv"))
            .args(extra)
            .env("RUST_LOG", "info")
            .stdout(Stdio::null())
            .stderr(std::fs::File::create(out.join("stderr.txt")).unwrap()),
        "fusion-center",
    )
}

/// A fusion center killed with SIGKILL and started again restores its last periodic snapshot:
/// it has the track from its first observation on, and within 1 s of data it agrees with a
/// fusion center that never stopped.
#[test]
fn a_killed_fusion_center_restarts_from_its_snapshot() {
    let _heavy = heavy_lock();
    let dir = tmpdir("snapshot");
    let port = free_port();
    let endpoint = format!("tcp/127.0.0.1:{port}");
    let with_snapshot = dir.join("fusion.toml");
    std::fs::write(
        &with_snapshot,
        format!(
            "[snapshot]\npath = {:?}\nevery_s = 0.2\n",
            dir.join("fusion.snapshot").display().to_string()
        ),
    )
    .unwrap();
    let plain = dir.join("plain.toml");
    std::fs::write(&plain, "").unwrap();
    // The cameras listen and the fusion centers connect, so either side can go away.
    let mut reference = snapshot_fusion(&endpoint, "reference", &plain, &dir.join("ref"), &[]);
    let mut victim = snapshot_fusion(&endpoint, "fusion", &with_snapshot, &dir.join("v1"), &[]);
    let mut cams = Guarded::spawn(
        Command::new(binary("sim-net"))
            .args(["cameras", "--scenario", &scenario(), "--speed", "1"])
            .args(["--wait-for", "fusion", "--wait-for", "reference"])
            .args(["--listen", &endpoint, "--no-multicast-scouting"])
            .stdout(Stdio::null())
            .stderr(Stdio::null()),
        "sim-net cameras",
    );
    wait_for_port("the cameras", port, STEP);
    let watch = Watch::connect(&endpoint, "fusion");
    // Until the victim's track has converged (10 s of three cameras at speed 1).
    poll_until("the victim's converged track", STEP, || {
        watch.with(|s| {
            let st = s.status.as_ref().ok_or("no status yet")?;
            let fused: u64 = st.cameras.iter().map(|c| c.fused).sum();
            (st.has_track && fused >= 900)
                .then_some(())
                .ok_or_else(|| format!("track {}, {fused} fused", st.has_track))
        })
    });
    drop(watch);
    victim.kill(); // SIGKILL
    let killed_ns = wall_ns();
    let mut restarted = snapshot_fusion(
        &endpoint,
        "fusion",
        &with_snapshot,
        &dir.join("v2"),
        &[
            "--duration",
            "5",
            "--record",
            dir.join("v2.mcap").to_str().unwrap(),
        ],
    );
    let _ = restarted.wait_timeout(STEP);
    cams.kill();
    reference.kill();
    let log = std::fs::read_to_string(dir.join("v2/stderr.txt")).unwrap();
    assert!(log.contains("restored the snapshot"), "{log}");
    // Not only the log: the recording's configuration carries the snapshot the process
    // restored (a cold start records none), one with a track, written by the killed process
    // shortly before the kill (every 0.2 s).
    let rec = fusion_center::record::read_recording(&dir.join("v2.mcap")).expect("readable");
    let config = rec.config.as_ref().expect("a recorded configuration");
    let snap = fusion_center::service::snapshot_from_recording(config)
        .expect("a readable restored snapshot")
        .unwrap_or_else(|| panic!("the restarted fusion center restored no snapshot\n{log}"));
    assert!(
        snap.tracker.has_track(),
        "the restored snapshot has a track"
    );
    let snap_age = killed_ns - snap.written_ns;
    assert!(
        (0..1_000_000_000).contains(&snap_age),
        "snapshot written {snap_age} ns before the kill"
    );
    let snap_t = snap.tracker.time().expect("the restored track's time").ns();
    let received = protocol::files::read_observations(&dir.join("v2/received.csv")).unwrap();
    let first = received
        .iter()
        .map(|r| r.observation.t_capture.ns())
        .min()
        .expect("the restarted fusion center received observations");
    let est = protocol::files::read_estimates(&dir.join("v2/estimates.csv")).unwrap();
    let reference = protocol::files::read_estimates(&dir.join("ref/estimates.csv")).unwrap();
    assert!(
        est.first().is_some_and(|e| e.t_ns - first < 100_000_000),
        "a track from the first observations on"
    );
    // ... continuing the restored track, not a new one: the first estimate is after the
    // snapshot's state and already as certain as a converged track (a fresh initialisation
    // starts with metres of σ).
    let e0 = est.first().unwrap();
    let sigma0 = e0.sigma_p.iter().fold(0.0_f64, |m, s| m.max(*s));
    eprintln!(
        "first estimate {:.3} s after the snapshot's state, σ {sigma0:.3} m",
        (e0.t_ns - snap_t) as f64 * 1e-9
    );
    assert!(e0.t_ns > snap_t, "the first estimate follows the snapshot");
    assert!(sigma0 < SIGMA_CONVERGED_M, "first estimate's σ {sigma0} m");
    // One second of data later: the same estimate as the fusion center that never stopped.
    let at = est
        .iter()
        .find(|e| e.t_ns >= first + 1_000_000_000)
        .expect("a track 1 s after the restart");
    let twin = reference
        .iter()
        .min_by_key(|r| (r.t_ns - at.t_ns).abs())
        .unwrap();
    assert!((twin.t_ns - at.t_ns).abs() < 20_000_000);
    let dp = (0..3)
        .map(|k| (at.p[k] - twin.p[k]).powi(2))
        .sum::<f64>()
        .sqrt();
    let dv = (0..3)
        .map(|k| (at.v[k] - twin.v[k]).powi(2))
        .sum::<f64>()
        .sqrt();
    eprintln!("1 s after the restart: position differs by {dp:.3} m, velocity by {dv:.3} m/s");
    assert!(dp < 1.0 && dv < 1.5, "dp {dp} m, dv {dv} m/s");
    // The recording carries the snapshot it started from, so a replay reproduces it.
    let replay = Command::new(binary("fusion-center"))
        .args(["replay", "--mcap"])
        .arg(dir.join("v2.mcap"))
        .arg("--out")
        .arg(dir.join("v2-replay.csv"))
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&replay.stdout);
    assert!(
        replay.status.success() && text.contains("reproduced exactly"),
        "{text}{}",
        String::from_utf8_lossy(&replay.stderr)
    );
    let _ = std::fs::remove_dir_all(&dir);
}
