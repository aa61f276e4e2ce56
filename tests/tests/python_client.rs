//! A client that is not Rust: `tests/python/track_client.py` (eclipse-zenoh, installed by
//! `scripts/setup.sh`) subscribes to a live fusion center's JSON track and status while three
//! virtual cameras feed it, and every track it decoded is one the fusion center wrote to its
//! estimates file, number for number.

use integration_tests::{binary, free_port, tmpdir};
use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

fn python_path() -> PathBuf {
    std::env::var_os("TILTFUSE_PYTHONPATH")
        .map(PathBuf::from)
        .unwrap_or_else(|| Path::new(env!("CARGO_MANIFEST_DIR")).join("../.cache/python"))
}

#[test]
fn a_python_client_decodes_the_json_track() {
    let py = python_path();
    assert!(
        py.join("zenoh").is_dir(),
        "the Python zenoh binding is missing in {}: run scripts/setup.sh",
        py.display()
    );
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let dir = tmpdir("python-client");
    let port = free_port();
    let endpoint = format!("tcp/127.0.0.1:{port}");
    let mut fusion = Command::new(binary("fusion-center"))
        .args([
            "run",
            "--listen",
            &endpoint,
            "--no-multicast-scouting",
            "--json",
        ])
        .args(["--exit-when-idle", "3", "--duration", "60"])
        .arg("--estimates-out")
        .arg(dir.join("estimates.csv"))
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .expect("starting fusion-center");
    // The client waits for the fusion center's port itself (zenoh retries the connection).
    let mut client = Command::new("python3")
        .arg(root.join("tests/python/track_client.py"))
        .args(["--connect", &endpoint, "--seconds", "90", "--schema"])
        .arg(root.join("protocol/schemas/track.json"))
        .arg("--out")
        .arg(dir.join("tracks.jsonl"))
        .env("PYTHONPATH", &py)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("starting python3");
    let mut lines = BufReader::new(client.stdout.take().expect("piped stdout")).lines();
    let ready = lines.next().and_then(Result::ok);
    assert_eq!(
        ready.as_deref(),
        Some("ready"),
        "the client did not subscribe"
    );
    let cameras = Command::new(binary("sim-net"))
        .args(["cameras", "--scenario"])
        .arg(root.join("sim-net/scenarios/default.toml"))
        .args([
            "--speed",
            "10",
            "--wait-for",
            "fusion",
            "--no-multicast-scouting",
        ])
        .args(["--connect", &endpoint])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .status()
        .expect("running sim-net cameras");
    assert!(cameras.success());
    let deadline = Instant::now() + Duration::from_secs(20);
    while fusion.try_wait().ok().flatten().is_none() && Instant::now() < deadline {
        std::thread::sleep(Duration::from_millis(100));
    }
    let _ = fusion.kill();
    let _ = fusion.wait();
    let _ = Command::new("kill")
        .args(["-TERM", &client.id().to_string()])
        .status();
    let summary: String = lines.map_while(Result::ok).collect::<Vec<_>>().join("\n");
    let status = client.wait().expect("waiting for the client");
    let mut stderr = String::new();
    if let Some(mut e) = client.stderr.take() {
        let _ = std::io::Read::read_to_string(&mut e, &mut stderr);
    }
    assert!(status.success(), "client failed: {summary}\n{stderr}");
    let counts: serde_json::Value = serde_json::from_str(summary.trim()).unwrap();
    assert!(counts["status"].as_u64().unwrap() >= 3, "{counts}");

    let estimates = protocol::files::read_estimates(&dir.join("estimates.csv")).unwrap();
    let tracks: Vec<serde_json::Value> = std::fs::read_to_string(dir.join("tracks.jsonl"))
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert!(tracks.len() > 200, "{} tracks decoded", tracks.len());
    let mut matched = 0;
    for t in &tracks {
        let t_ns = t["t_ns"].as_i64().unwrap();
        let pred: Vec<f64> = (0..3)
            .map(|k| t["pred_position"][k].as_f64().unwrap())
            .collect();
        let same = estimates.iter().any(|e| {
            e.t_ns == t_ns
                && (0..3).all(|k| (e.pred_p[k] - pred[k]).abs() <= 1e-6 * (1.0 + pred[k].abs()))
        });
        matched += usize::from(same);
    }
    eprintln!(
        "python client: {counts}; {matched} of {} decoded tracks in the {} estimates rows",
        tracks.len(),
        estimates.len()
    );
    assert_eq!(
        matched,
        tracks.len(),
        "tracks decoded in Python that are not in the estimates file"
    );
    // Loopback loses nothing in practice (measured: every published track arrived).
    assert!(
        tracks.len() * 100 >= estimates.len() * 99,
        "{} of {} published tracks reached the client",
        tracks.len(),
        estimates.len()
    );
    let _ = std::fs::remove_dir_all(&dir);
}
