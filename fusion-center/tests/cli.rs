//! The `fusion-center` binary: replay and config commands, and their errors.

use std::path::{Path, PathBuf};
use std::process::Command;

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_fusion-center"))
}

/// The stdout of a command that must have succeeded (its stdout and stderr in the panic).
fn stdout_of_success(out: &std::process::Output) -> String {
    let stdout = String::from_utf8_lossy(&out.stdout).into_owned();
    assert!(
        out.status.success(),
        "{stdout}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    stdout
}

fn tmpdir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("tiltfuse-fc-cli-{name}-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// A small observations file: two cameras seeing a target move north at 3 m/s, exact values,
/// rows written in a locally shuffled arrival order.
fn write_observations(path: &Path) {
    let header = "t_capture_ns,t_arrival_ns,camera,seq,cam_x_m,cam_y_m,cam_z_m,cam_qw,cam_qx,cam_qy,cam_qz,az_rad,el_rad,range_m,roll_rad,pitch_rad,sigma_az_rad,sigma_el_rad,sigma_range_m,sigma_roll_rad,sigma_pitch_rad,confidence";
    let mut rows = Vec::new();
    let t0: i64 = 1_800_000_000_000_000_000;
    for k in 0..300i64 {
        for (cam, cy) in [("camA", -60.0f64), ("camB", 60.0f64)] {
            let t = t0 + k * 33_333_333 + if cam == "camB" { 11_000_000 } else { 0 };
            let ts = (t - t0) as f64 * 1e-9;
            // Camera at (0, cy, 0) with identity attitude (looking north, level).
            let (x, y, z) = (60.0 + 3.0 * ts, -cy, -20.0);
            let az = y.atan2(x);
            let el = f64::atan2(z, x.hypot(y));
            let range = (x * x + y * y + z * z).sqrt();
            let pitch = -(-(z / range)).asin(); // level UAV: thrust up, pitch = -asin(n·l)
            let arrival = t + 20_000_000 + if k % 7 == 3 { 150_000_000 } else { 0 };
            rows.push((arrival, format!(
                "{t},{arrival},{cam},{k},0,{cy},0,1,0,0,0,{az},{el},{range},0,{pitch},0.001,0.001,1,0.03,0.03,0.9"
            )));
        }
    }
    rows.sort();
    let body: Vec<String> = rows.into_iter().map(|r| r.1).collect();
    std::fs::write(path, format!("{header}\n{}\n", body.join("\n"))).unwrap();
}

#[test]
fn replay_writes_estimates_and_honours_flags() {
    let dir = tmpdir("replay");
    let obs = dir.join("obs.csv");
    write_observations(&obs);
    let est = dir.join("est.csv");
    let out = bin()
        .args(["replay", "--observations"])
        .arg(&obs)
        .arg("--out")
        .arg(&est)
        .args(["--horizon", "0.3", "--self-consistency"])
        .output()
        .unwrap();
    let stdout = stdout_of_success(&out);
    assert!(
        stdout.contains("Self-consistency") && stdout.contains("camA"),
        "{stdout}"
    );
    assert!(
        stdout.contains("too late (dropped by reorder buffer): 0"),
        "{stdout}"
    );
    let rows = protocol::files::read_estimates(&est).unwrap();
    assert!(rows.len() > 500);
    assert!(rows.iter().all(|r| r.pred_t_ns - r.t_ns == 300_000_000));
    let last = rows.last().unwrap();
    assert!(
        (last.v[0] - 3.0).abs() < 0.3,
        "velocity estimate {:?}",
        last.v
    );

    let est2 = dir.join("est-base.csv");
    let out = bin()
        .args(["replay", "--no-tilt", "--observations"])
        .arg(&obs)
        .arg("--out")
        .arg(&est2)
        .output()
        .unwrap();
    assert!(out.status.success());
    assert!(String::from_utf8_lossy(&out.stdout).contains("baseline"));
    let _ = std::fs::remove_dir_all(&dir);
}

/// `replay --multi`: one target gives one confirmed track whose ID is on every row, the
/// velocity is found, the counters are printed; `--multi` with `--self-consistency` and a bad
/// `[multi]` value are refused with the field named.
#[test]
fn replay_multi_writes_track_ids() {
    let dir = tmpdir("replay-multi");
    let obs = dir.join("obs.csv");
    write_observations(&obs);
    let est = dir.join("tracks.csv");
    let out = bin()
        .args(["replay", "--multi", "--observations"])
        .arg(&obs)
        .arg("--out")
        .arg(&est)
        .output()
        .unwrap();
    let stdout = stdout_of_success(&out);
    assert!(
        stdout.contains("multi-target: 600 frames") && stdout.contains("1 confirmed"),
        "{stdout}"
    );
    let rows = protocol::files::read_estimate_tracks(&est).unwrap();
    assert!(rows.len() > 500, "{} rows", rows.len());
    let ids: std::collections::BTreeSet<_> = rows.iter().map(|r| r.track_id).collect();
    assert_eq!(ids.len(), 1, "{ids:?}");
    assert!(ids.iter().all(Option::is_some));
    let last = rows.last().unwrap().row;
    assert!((last.v[0] - 3.0).abs() < 0.3, "velocity {:?}", last.v);

    let out = bin()
        .args(["replay", "--multi", "--self-consistency", "--observations"])
        .arg(&obs)
        .arg("--out")
        .arg(&est)
        .output()
        .unwrap();
    assert!(!out.status.success());

    let cfg = dir.join("fusion.toml");
    std::fs::write(&cfg, "[multi]\nconfirm_hits = 0\n").unwrap();
    let out = bin()
        .args(["replay", "--multi", "--observations"])
        .arg(&obs)
        .arg("--out")
        .arg(&est)
        .arg("--config")
        .arg(&cfg)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        !out.status.success() && stderr.contains("multi.confirm_hits"),
        "{stderr}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn malformed_and_missing_inputs_give_clear_errors() {
    let dir = tmpdir("bad");
    let obs = dir.join("obs.csv");
    write_observations(&obs);
    let text = std::fs::read_to_string(&obs).unwrap();
    let mut lines: Vec<String> = text.lines().map(String::from).collect();
    lines[5] = lines[5].replacen(",0.001,", ",-0.001,", 1);
    std::fs::write(&obs, lines.join("\n")).unwrap();
    let out = bin()
        .args(["replay", "--observations"])
        .arg(&obs)
        .arg("--out")
        .arg(dir.join("e.csv"))
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert!(err.contains("line 6") && err.contains("sigma"), "{err}");

    let out = bin()
        .args(["replay", "--observations", "/nonexistent/obs.csv", "--out"])
        .arg(dir.join("e.csv"))
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("/nonexistent/obs.csv"));
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn config_prints_the_resolved_config_and_rejects_unknown_fields() {
    let dir = tmpdir("config");
    let out = bin().arg("config").output().unwrap();
    assert!(out.status.success());
    let text = String::from_utf8_lossy(&out.stdout).to_string();
    assert!(
        text.contains("jerk_psd") && text.contains("soft_probability"),
        "{text}"
    );
    let path = dir.join("fusion.toml");
    std::fs::write(&path, &text).unwrap();
    let again = bin()
        .arg("config")
        .arg("--config")
        .arg(&path)
        .output()
        .unwrap();
    assert_eq!(String::from_utf8_lossy(&again.stdout), text, "round trip");

    std::fs::write(&path, "[filter]\ntua_s = 0.4\n").unwrap();
    let out = bin()
        .arg("config")
        .arg("--config")
        .arg(&path)
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("tua_s") && err.contains("fusion.toml"),
        "{err}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// Issue 13: a signing key that is 64 bytes but not 64 hex digits made `run` panic and
/// `config` print it as if it were fine; both now refuse it with the same message.
#[test]
fn config_and_run_refuse_a_bad_signing_key_alike() {
    let dir = tmpdir("badkey");
    let path = dir.join("fusion.toml");
    let key = format!("a{}a", "é".repeat(31));
    assert_eq!(key.len(), 64);
    std::fs::write(&path, format!("[signing.public_keys]\ncam1 = \"{key}\"\n")).unwrap();
    let config = bin()
        .arg("config")
        .arg("--config")
        .arg(&path)
        .output()
        .unwrap();
    let run = bin()
        .args([
            "run",
            "--duration",
            "0.1",
            "--listen",
            "tcp/127.0.0.1:0",
            "--config",
        ])
        .arg(&path)
        .output()
        .unwrap();
    for (what, out) in [("config", &config), ("run", &run)] {
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "{what} accepted the key: {err}");
        assert!(!err.contains("panicked"), "{what} panicked: {err}");
        assert!(
            err.contains("signing.public_keys.cam1") && err.contains("not a hex digit"),
            "{what}: {err}"
        );
    }
    let last = |o: &std::process::Output| {
        String::from_utf8_lossy(&o.stderr)
            .lines()
            .rfind(|l| l.contains("signing.public_keys"))
            .map(str::to_string)
    };
    assert_eq!(last(&config), last(&run), "the same error from both");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn record_rotate_refuses_unknown_forms_and_needs_record() {
    let out = bin()
        .args([
            "run",
            "--record",
            "/nonexistent/x.mcap",
            "--record-rotate",
            "10x",
        ])
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    assert!(
        stderr.contains("not a rotation boundary") && stderr.contains("`10m`"),
        "{stderr}"
    );
    let out = bin()
        .args(["run", "--record-rotate", "10m"])
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    assert!(stderr.contains("--record"), "{stderr}");
}
