//! The system over Zenoh mutual TLS with the router's access control (deploy/tls/README.md):
//! certificates from `deploy/tls/gen-certs.sh`, the router and clients from the committed
//! `deploy/zenoh/mtls-*.json5` templates. Three virtual cameras and a fusion center, each with
//! its own certificate, fuse through the router; a client without a certificate, or with one
//! of another CA, cannot open a session; a client with a valid certificate cannot publish on
//! another camera's key nor on the track key. On top, every camera signs its observations
//! (`fusion-center keygen`, `sim-net cameras --signing-keys`) and the fusion center verifies
//! them: defence in depth should the router's access control be misconfigured.
//!
//! Because the fusion center refuses unsigned observations anyway, "no forged observation
//! reached the fusion center" would hold with the router's access control switched off. The
//! access control is therefore checked at the router boundary itself: an independent,
//! authorised subscriber on the whole `tiltfuse/**` tree must receive the legitimate traffic
//! and not one forged sample, and the fusion center must have had nothing to reject (every
//! `rejected` counter 0). With `access_control.enabled: false` this test fails.

use integration_tests::{binary, free_port, heavy_lock, poll_until, repo, tmpdir, wait_for_port};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;
use zenoh::Wait;

/// Observations of the intruders carry sequence numbers from here on.
const FORGED_SEQ: u64 = 1_000_000_000;

fn gen_certs(out: &Path, names: &[&str]) {
    let st = Command::new(repo("deploy/tls/gen-certs.sh"))
        .arg(out)
        .args(names)
        .status()
        .expect("running gen-certs.sh");
    assert!(st.success(), "gen-certs.sh failed");
}

/// A config from a committed template: certificates from `certs`, the router on `port`, the
/// client's identity `name`.
fn config(dir: &Path, template: &str, certs: &Path, port: u16, name: &str) -> PathBuf {
    let text = std::fs::read_to_string(repo(&format!("deploy/zenoh/{template}")))
        .unwrap()
        .replace("/etc/tiltfuse/tls", &certs.display().to_string())
        .replace("127.0.0.1:7447", &format!("127.0.0.1:{port}"))
        .replace("cam1.pem", &format!("{name}.pem"))
        .replace("cam1.key", &format!("{name}.key"));
    let p = dir.join(format!("{name}-{template}"));
    std::fs::write(&p, text).unwrap();
    p
}

fn kill(c: &mut Child) {
    let _ = c.kill();
    let _ = c.wait();
}

/// Opens a session from a config file, with a deadline (an open that hangs is a failure).
fn open(path: &Path) -> Result<zenoh::Session, String> {
    let cfg = zenoh::Config::from_file(path).map_err(|e| e.to_string())?;
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        let _ = tx.send(zenoh::open(cfg).wait().map_err(|e| e.to_string()));
    });
    rx.recv_timeout(Duration::from_secs(20))
        .unwrap_or_else(|_| Err("open did not return within 20 s".into()))
}

fn forged_observation(camera: &str, seq: u64) -> Vec<u8> {
    let now = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_nanos() as i64)
        .unwrap_or(0);
    protocol::wire::encode(&protocol::Observation {
        camera: protocol::CameraId::new(camera),
        seq: protocol::Seq(seq),
        t_capture: protocol::CaptureTime(now),
        cam_position: [0.0, 0.0, -2.0],
        world_from_cam: [1.0, 0.0, 0.0, 0.0],
        detections: vec![],
    })
    .unwrap()
}

/// How the router-boundary watcher classifies one sample: `Some(true)` forged (an intruder's
/// observation, whatever its signature, or the intruders' fake track), `Some(false)` from a
/// legitimate publisher, `None` a sample that does not decode at all (itself a failure: no
/// legitimate publisher sends one).
fn forged(key: &str, payload: &[u8]) -> Option<bool> {
    if key.contains("/obs/") {
        let seq = |bytes: &[u8]| {
            protocol::wire::decode_observation(bytes)
                .ok()
                .map(|o| o.seq.0)
        };
        // Signed (the cameras' own): the body before the 64-byte signature; else unsigned.
        let s = payload
            .len()
            .checked_sub(64)
            .and_then(|n| seq(&payload[..n]))
            .or_else(|| seq(payload))?;
        Some(s >= FORGED_SEQ)
    } else {
        Some(payload == b"FORGED")
    }
}

/// Samples an independent subscriber on `tiltfuse/**` received, per key.
#[derive(Debug, Default)]
struct Boundary {
    legit: BTreeMap<String, u64>,
    forged: BTreeMap<String, u64>,
    undecodable: BTreeMap<String, u64>,
}

impl Boundary {
    fn legit(&self, key: &str) -> u64 {
        self.legit.get(key).copied().unwrap_or(0)
    }
}

#[test]
fn the_system_runs_over_mutual_tls_and_the_router_refuses_intruders() {
    let _heavy = heavy_lock();
    let dir = tmpdir("mtls");
    let certs = dir.join("certs");
    gen_certs(
        &certs,
        &["router", "fusion", "cam1", "cam2", "cam3", "stranger"],
    );
    let rogue = dir.join("rogue");
    gen_certs(&rogue, &["cam1"]);
    let port = free_port();
    let router_cfg = config(&dir, "mtls-router.json5", &certs, port, "router");
    let router_text = std::fs::read_to_string(&router_cfg).unwrap();
    assert!(
        router_text.contains("access_control: {\n    enabled: true,"),
        "the router template enables access control: {router_text}"
    );
    let mut router = Command::new(binary("zrouter"))
        .arg("--zenoh-config")
        .arg(&router_cfg)
        .stdout(Stdio::null())
        .stderr(std::fs::File::create(dir.join("router.log")).unwrap())
        .spawn()
        .expect("starting zrouter");
    wait_for_port("the router", port, Duration::from_secs(15));

    let client = |name: &str| config(&dir, "mtls-client.json5", &certs, port, name);
    let keys = dir.join("keys");
    let keygen = Command::new(binary("fusion-center"))
        .args(["keygen", "--out"])
        .arg(&keys)
        .args(["cam1", "cam2", "cam3"])
        .output()
        .expect("running keygen");
    assert!(
        keygen.status.success(),
        "{}",
        String::from_utf8_lossy(&keygen.stderr)
    );
    let public_keys = String::from_utf8_lossy(&keygen.stdout).to_string();
    assert!(
        public_keys.starts_with("[signing.public_keys]"),
        "{public_keys}"
    );
    let fusion_toml = dir.join("fusion.toml");
    std::fs::write(
        &fusion_toml,
        format!("cameras = [\"cam1\", \"cam2\", \"cam3\"]\n{public_keys}"),
    )
    .unwrap();

    // The router-boundary watcher: its own session (a session delivers its own publications
    // locally), an identity the access control lets subscribe, on the whole tree.
    let boundary = open(&client("fusion")).expect("the watcher (fusion identity) opens a session");
    let seen = Arc::new(Mutex::new(Boundary::default()));
    let b = seen.clone();
    let _boundary_sub = boundary
        .declare_subscriber("tiltfuse/**")
        .callback(move |s| {
            let key = s.key_expr().as_str().to_string();
            let verdict = forged(&key, &s.payload().to_bytes());
            let mut g = b.lock().unwrap_or_else(std::sync::PoisonError::into_inner);
            let map = match verdict {
                Some(true) => &mut g.forged,
                Some(false) => &mut g.legit,
                None => &mut g.undecodable,
            };
            *map.entry(key).or_default() += 1;
        })
        .wait()
        .expect("subscribing to tiltfuse/**");

    let mut fc = Command::new(binary("fusion-center"))
        .args(["run", "--mode", "client", "--zenoh-config"])
        .arg(client("fusion"))
        .arg("--config")
        .arg(&fusion_toml)
        .arg("--observations-out")
        .arg(dir.join("received.csv"))
        .arg("--summary-out")
        .arg(dir.join("summary.json"))
        .args(["--duration", "20"])
        .stdout(Stdio::null())
        .stderr(std::fs::File::create(dir.join("fusion.log")).unwrap())
        .spawn()
        .expect("starting fusion-center");
    let scenario = repo("sim-net/scenarios/default.toml");
    let mut cams: Vec<Child> = ["cam1", "cam2", "cam3"]
        .iter()
        .map(|cam| {
            Command::new(binary("sim-net"))
                .arg("cameras")
                .arg("--scenario")
                .arg(&scenario)
                .args(["--speed", "4", "--camera", cam, "--wait-for", "fusion"])
                .arg("--signing-keys")
                .arg(&keys)
                .args(["--mode", "client", "--zenoh-config"])
                .arg(client(cam))
                .stdout(Stdio::null())
                .stderr(std::fs::File::create(dir.join(format!("{cam}.log"))).unwrap())
                .spawn()
                .expect("starting sim-net cameras")
        })
        .collect();
    let log = |name: &str| std::fs::read_to_string(dir.join(name)).unwrap_or_default();

    // No certificate, or one of another CA: no session.
    let no_cert = {
        let text = std::fs::read_to_string(client("cam2"))
            .unwrap()
            .replace("enable_mtls: true", "enable_mtls: false")
            .lines()
            .filter(|l| !l.contains("connect_certificate") && !l.contains("connect_private_key"))
            .collect::<Vec<_>>()
            .join("\n");
        let p = dir.join("no-cert.json5");
        std::fs::write(&p, text).unwrap();
        p
    };
    assert!(
        open(&no_cert).is_err(),
        "a client without a certificate opened a session"
    );
    let rogue_cfg = {
        let text = std::fs::read_to_string(client("cam1")).unwrap().replace(
            &format!("{}/cam1", certs.display()),
            &format!("{}/cam1", rogue.display()),
        );
        let p = dir.join("rogue.json5");
        std::fs::write(&p, text).unwrap();
        p
    };
    assert!(
        open(&rogue_cfg).is_err(),
        "a certificate of another CA opened a session"
    );

    // Valid certificates, wrong keys: a stranger and camera 3 try to publish as camera 1 and
    // camera 2, and as the fusion center; a listed identity watches the track from a third session.
    let stranger = open(&client("stranger")).expect("a valid certificate opens a session");
    let cam3 = open(&client("cam3")).expect("cam3 opens a second session");
    // The watcher is its own session: a session delivers its own publications locally.
    let watcher = open(&client("cam1")).expect("cam1 opens a second session");
    let fake_tracks = Arc::new(AtomicU64::new(0));
    let real_tracks = Arc::new(AtomicU64::new(0));
    let described_tracks = Arc::new(AtomicU64::new(0));
    let (f, r, d) = (
        fake_tracks.clone(),
        real_tracks.clone(),
        described_tracks.clone(),
    );
    let track_encoding = protocol::wire::Payload::Track.encoding();
    let _watch = watcher
        .declare_subscriber("tiltfuse/default/track")
        .callback(move |s| {
            if s.payload().to_bytes().as_ref() == b"FORGED" {
                f.fetch_add(1, Ordering::Relaxed);
            } else {
                r.fetch_add(1, Ordering::Relaxed);
                // Self-describing topics: the sample names its format, schema and version.
                if s.encoding().to_string() == track_encoding {
                    d.fetch_add(1, Ordering::Relaxed);
                }
            }
        })
        .wait()
        .expect("subscribing to the track");

    // Forge only once the legitimate traffic on the forged keys flows through the router to
    // both watchers (every route is in place).
    const OBS1: &str = "tiltfuse/default/obs/cam1";
    const OBS2: &str = "tiltfuse/default/obs/cam2";
    const TRACK: &str = "tiltfuse/default/track";
    let counts = |keys: &[&str]| -> Vec<u64> {
        let g = seen
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner);
        keys.iter().map(|k| g.legit(k)).collect()
    };
    poll_until(
        "legitimate observations of cam1 and cam2 and a track at the boundary watcher, and a \
         track at the track watcher",
        Duration::from_secs(20),
        || {
            let c = counts(&[OBS1, OBS2, TRACK]);
            let t = real_tracks.load(Ordering::Relaxed);
            if c.iter().all(|n| *n > 0) && t > 0 {
                Ok(())
            } else {
                Err(format!(
                    "obs/cam1 {}, obs/cam2 {}, track {} at the boundary, {t} at the track watcher\n{}",
                    c[0],
                    c[1],
                    c[2],
                    log("fusion.log")
                ))
            }
        },
    );
    for k in 0..40u64 {
        let _ = stranger
            .put(OBS1, forged_observation("cam1", FORGED_SEQ + k))
            .wait();
        let _ = cam3
            .put(OBS2, forged_observation("cam2", FORGED_SEQ + k))
            .wait();
        let _ = stranger.put(TRACK, "FORGED").wait();
        let _ = cam3.put(TRACK, "FORGED").wait();
        std::thread::sleep(Duration::from_millis(50));
    }
    // The router still carried legitimate traffic on every forged key after the last forged
    // put: had it let the forgeries through, they would have been delivered by now.
    let after_forging = counts(&[OBS1, OBS2, TRACK]);
    poll_until(
        "legitimate traffic on every forged key after the forging",
        Duration::from_secs(10),
        || {
            let c = counts(&[OBS1, OBS2, TRACK]);
            if c.iter().zip(&after_forging).all(|(now, then)| now > then) {
                Ok(())
            } else {
                Err(format!("{c:?} (at the last forged put: {after_forging:?})"))
            }
        },
    );
    assert!(
        fc.try_wait().expect("polling the fusion center").is_none(),
        "the fusion center was still running when the forging ended\n{}",
        log("fusion.log")
    );

    let fc_status = fc.wait().expect("waiting for the fusion center");
    for c in &mut cams {
        kill(c);
    }
    drop(stranger);
    drop(cam3);
    drop(watcher);
    drop(_boundary_sub);
    drop(boundary);
    // A router that died during the run (e.g. a crash) starves every client at once: say so
    // rather than only counting what arrived.
    let router_exit = router.try_wait().expect("polling the router");
    kill(&mut router);
    assert!(
        router_exit.is_none(),
        "the router exited during the run ({})\n{}",
        router_exit.map(|s| s.to_string()).unwrap_or_default(),
        log("router.log")
    );
    assert!(
        fc_status.success(),
        "the fusion center failed ({fc_status})\n{}",
        log("fusion.log")
    );

    // The router boundary: nothing forged reached an authorised subscriber, which did receive
    // the legitimate traffic of every camera and of the fusion center.
    let seen = seen
        .lock()
        .unwrap_or_else(std::sync::PoisonError::into_inner);
    assert!(
        seen.forged.is_empty(),
        "forged samples crossed the router to an authorised subscriber of tiltfuse/**: {:?} \
         (legitimate: {:?})",
        seen.forged,
        seen.legit
    );
    assert!(
        seen.undecodable.is_empty(),
        "samples that are neither forged nor legitimate: {:?}",
        seen.undecodable
    );
    for cam in ["cam1", "cam2", "cam3"] {
        let n = seen.legit(&format!("tiltfuse/default/obs/{cam}"));
        assert!(n > 100, "{cam}: the boundary watcher got {n} observations");
    }
    assert!(
        seen.legit(TRACK) > 10,
        "the boundary watcher got {} tracks",
        seen.legit(TRACK)
    );
    // So the fusion center had nothing to refuse: its signature check never had to act.
    let summary: protocol::status::FusionStatus =
        serde_json::from_str(&log("summary.json")).expect("the fusion center's summary");
    let rejected: Vec<String> = summary
        .cameras
        .iter()
        .flat_map(|c| {
            c.rejected
                .iter()
                .filter(|(_, n)| **n > 0)
                .map(move |(why, n)| format!("{}: {why} {n}", c.camera))
        })
        .collect();
    assert!(
        rejected.is_empty(),
        "the fusion center rejected observations (forgeries got past the router): {rejected:?}"
    );

    let received = protocol::files::read_observations(&dir.join("received.csv")).unwrap();
    for cam in ["cam1", "cam2", "cam3"] {
        let n = received
            .iter()
            .filter(|o| o.observation.camera.0 == cam)
            .count();
        assert!(
            n > 100,
            "{cam}: only {n} observations arrived over mTLS\n{}\n{}\n{}\n{}",
            log("router.log"),
            log("fusion.log"),
            log(&format!("{cam}.log")),
            log("summary.json")
        );
    }
    let forged = received
        .iter()
        .filter(|o| o.observation.seq.0 >= FORGED_SEQ)
        .count();
    assert_eq!(forged, 0, "forged observations reached the fusion center");
    assert!(
        real_tracks.load(Ordering::Relaxed) > 10,
        "a listed client receives the fusion center's tracks"
    );
    assert_eq!(
        fake_tracks.load(Ordering::Relaxed),
        0,
        "a forged track was delivered"
    );
    assert_eq!(
        described_tracks.load(Ordering::Relaxed),
        real_tracks.load(Ordering::Relaxed),
        "every track sample carries the encoding {}",
        protocol::wire::Payload::Track.encoding()
    );
    let _ = std::fs::remove_dir_all(&dir);
}
