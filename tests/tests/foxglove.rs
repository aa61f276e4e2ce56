//! The live view in Foxglove (`fusion-center run --foxglove IP:PORT`): a WebSocket client with
//! the subprotocol `foxglove.sdk.v1` (the Foxglove WebSocket protocol v1; its old name
//! `foxglove.websocket.v1` is refused by the server) gets the server's info and the advertised
//! channels (every JSON channel of a recording, with the recording's schemas), subscribes, and
//! decodes the binary message-data frames: the configuration at once, then, while three virtual
//! cameras feed the fusion center, tracks that are sane estimates and that the fusion center
//! published (its estimates file has each one). With and without the client connected, the
//! fusion center's arrival → track latency is reported.

use fusion_center::live::{live_channels, SUBPROTOCOL};
use fusion_center::record::{TOPIC_CONFIG, TOPIC_SCENE, TOPIC_TRACK};
use integration_tests::{binary, free_port, heavy_lock, tmpdir, wait_for_port, Guarded};
use protocol::status::FusionStatus;
use serde_json::{json, Value};
use std::collections::BTreeMap;
use std::net::TcpStream;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};
use tungstenite::client::IntoClientRequest;
use tungstenite::{Message, WebSocket};

/// A connected Foxglove client.
type Client = WebSocket<TcpStream>;

/// An advertised channel.
#[derive(Debug, Clone)]
struct Advertised {
    id: u64,
    encoding: String,
    schema_name: String,
    schema_encoding: String,
    schema: String,
}

/// A message-data frame: subscription id, log time, payload.
struct Frame {
    subscription: u32,
    log_time_ns: u64,
    payload: Vec<u8>,
}

fn connect(port: u16) -> Client {
    let stream = TcpStream::connect(("127.0.0.1", port)).expect("connecting to the live view");
    stream
        .set_read_timeout(Some(Duration::from_secs(10)))
        .unwrap();
    let mut request = format!("ws://127.0.0.1:{port}")
        .into_client_request()
        .unwrap();
    request
        .headers_mut()
        .insert("Sec-WebSocket-Protocol", SUBPROTOCOL.parse().unwrap());
    let (client, response) = tungstenite::client(request, stream).expect("WebSocket handshake");
    assert_eq!(
        response
            .headers()
            .get("Sec-WebSocket-Protocol")
            .and_then(|v| v.to_str().ok()),
        Some(SUBPROTOCOL),
        "the server did not accept {SUBPROTOCOL}"
    );
    client
}

/// Reads the server info and the advertisements until every live channel is advertised.
fn handshake(client: &mut Client) -> (Value, BTreeMap<String, Advertised>) {
    let mut info = None;
    let mut channels = BTreeMap::new();
    let deadline = Instant::now() + Duration::from_secs(10);
    let wanted = live_channels();
    while info.is_none() || wanted.iter().any(|c| !channels.contains_key(c.topic)) {
        assert!(
            Instant::now() < deadline,
            "advertised so far: {:?}",
            channels.keys()
        );
        let msg = client.read().unwrap_or_else(|e| {
            panic!(
                "reading the handshake: {e}; server info {info:?}, advertised {:?}",
                channels.keys()
            )
        });
        let Message::Text(text) = msg else {
            continue;
        };
        let msg: Value = serde_json::from_str(text.as_str()).unwrap();
        match msg["op"].as_str() {
            Some("serverInfo") => info = Some(msg),
            Some("advertise") => {
                for c in msg["channels"].as_array().unwrap() {
                    let s = |k: &str| c[k].as_str().unwrap_or_default().to_string();
                    channels.insert(
                        s("topic"),
                        Advertised {
                            id: c["id"].as_u64().unwrap(),
                            encoding: s("encoding"),
                            schema_name: s("schemaName"),
                            schema_encoding: s("schemaEncoding"),
                            schema: s("schema"),
                        },
                    );
                }
            }
            _ => {}
        }
    }
    (info.unwrap(), channels)
}

/// Checks the advertisements against the recording's channels, and subscribes to `topics`
/// (subscription id = index + 1).
fn subscribe(client: &mut Client, channels: &BTreeMap<String, Advertised>, topics: &[&str]) {
    for c in live_channels() {
        let a = &channels[c.topic];
        assert_eq!(a.encoding, "json", "{}", c.topic);
        assert_eq!(a.schema_name, c.schema_name, "{}", c.topic);
        assert_eq!(a.schema_encoding, "jsonschema", "{}", c.topic);
        let schema: Value = serde_json::from_str(&a.schema).unwrap();
        assert_eq!(schema, c.schema, "{}: not the recording's schema", c.topic);
    }
    let subscriptions: Vec<Value> = topics
        .iter()
        .enumerate()
        .map(|(i, t)| json!({ "id": i + 1, "channelId": channels[*t].id }))
        .collect();
    let msg = json!({ "op": "subscribe", "subscriptions": subscriptions });
    client
        .send(Message::Text(msg.to_string().into()))
        .expect("subscribing");
}

/// The next message-data frame (opcode 1), other messages skipped; `None` once the
/// connection closed or nothing came for the read timeout.
fn next_frame(client: &mut Client) -> Option<Frame> {
    loop {
        match client.read() {
            Ok(Message::Binary(b)) if b.len() >= 13 && b[0] == 0x01 => {
                return Some(Frame {
                    subscription: u32::from_le_bytes(b[1..5].try_into().unwrap()),
                    log_time_ns: u64::from_le_bytes(b[5..13].try_into().unwrap()),
                    payload: b[13..].to_vec(),
                })
            }
            Ok(_) => continue,
            Err(_) => return None,
        }
    }
}

fn numbers(v: &Value, len: usize, what: &str) -> Vec<f64> {
    let a = v
        .as_array()
        .unwrap_or_else(|| panic!("{what} is not an array: {v}"));
    assert_eq!(a.len(), len, "{what}");
    a.iter()
        .map(|x| {
            let x = x
                .as_f64()
                .unwrap_or_else(|| panic!("{what}: {x} is not a number"));
            assert!(x.is_finite(), "{what}: {x}");
            x
        })
        .collect()
}

/// A decoded track is a sane estimate with exactly the schema's fields.
fn check_track(track: &Value) {
    let schema = live_channels()
        .into_iter()
        .find(|c| c.topic == TOPIC_TRACK)
        .unwrap()
        .schema;
    let keys = |v: &Value| v.as_object().unwrap().keys().cloned().collect::<Vec<_>>();
    assert_eq!(keys(track), keys(&schema["properties"]), "{track}");
    let state = numbers(&track["state"], 9, "state");
    assert!(state[..3].iter().all(|p| p.abs() < 10_000.0), "{state:?}");
    let cov = numbers(&track["covariance"], 81, "covariance");
    assert!((0..9).all(|i| cov[i * 9 + i] >= 0.0), "{cov:?}");
    numbers(&track["pred_position"], 3, "pred_position");
    numbers(&track["pred_covariance"], 9, "pred_covariance");
    let (t, pred_t) = (
        track["t_ns"].as_i64().unwrap(),
        track["pred_t_ns"].as_i64().unwrap(),
    );
    assert!(t > 0 && pred_t > t, "{track}");
}

/// The default scenario, shortened to `duration_s`.
fn scenario(dir: &Path, duration_s: f64) -> PathBuf {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let text = std::fs::read_to_string(root.join("sim-net/scenarios/default.toml")).unwrap();
    assert!(text.contains("duration_s = 300.0"));
    let path = dir.join("scenario.toml");
    std::fs::write(
        &path,
        text.replace(
            "duration_s = 300.0",
            &format!("duration_s = {duration_s:.1}"),
        ),
    )
    .unwrap();
    path
}

/// Starts a fusion center with the live view on `live_port`, recording into `dir/name.*`.
fn fusion_center(dir: &Path, name: &str, zenoh_port: u16, live_port: u16) -> Child {
    Command::new(binary("fusion-center"))
        .args(["run", "--listen", &format!("tcp/127.0.0.1:{zenoh_port}")])
        .args(["--no-multicast-scouting", "--exit-when-idle", "3"])
        .args(["--duration", "120"])
        .args(["--foxglove", &format!("127.0.0.1:{live_port}")])
        .arg("--record")
        .arg(dir.join(format!("{name}.mcap")))
        .arg("--estimates-out")
        .arg(dir.join(format!("{name}.csv")))
        .arg("--summary-out")
        .arg(dir.join(format!("{name}.json")))
        .stdout(Stdio::null())
        .stderr(Stdio::inherit())
        .spawn()
        .expect("starting fusion-center")
}

fn cameras(scenario: &Path, zenoh_port: u16) -> Child {
    Command::new(binary("sim-net"))
        .args(["cameras", "--scenario"])
        .arg(scenario)
        .args(["--speed", "10", "--wait-for", "fusion"])
        .args(["--no-multicast-scouting", "--connect"])
        .arg(format!("tcp/127.0.0.1:{zenoh_port}"))
        .stdout(Stdio::null())
        .stderr(Stdio::inherit())
        .spawn()
        .expect("starting sim-net cameras")
}

/// Waits for the fusion center to exit (it does once idle) and reads its final status.
fn finish(fusion: Child, dir: &Path, name: &str) -> FusionStatus {
    let mut fusion = Guarded(fusion);
    let status = fusion.wait_timeout(Duration::from_secs(60));
    assert!(
        status.is_some_and(|s| s.success()),
        "{name} fusion center: {status:?}"
    );
    let text = std::fs::read_to_string(dir.join(format!("{name}.json"))).unwrap();
    serde_json::from_str(&text).unwrap()
}

#[test]
fn a_foxglove_client_gets_the_recorded_channels_and_decodes_the_track() {
    let _heavy = heavy_lock();
    let dir = tmpdir("foxglove");

    // Without --record: the channels are advertised and the configuration comes at once.
    let (zenoh_port, live_port) = (free_port(), free_port());
    let mut alone = Command::new(binary("fusion-center"))
        .args(["run", "--listen", &format!("tcp/127.0.0.1:{zenoh_port}")])
        .args(["--no-multicast-scouting", "--duration", "30"])
        .args(["--foxglove", &format!("127.0.0.1:{live_port}")])
        .stdout(Stdio::null())
        .stderr(Stdio::inherit())
        .spawn()
        .expect("starting fusion-center");
    wait_for_port("the live view", live_port, Duration::from_secs(20));
    let mut client = connect(live_port);
    let (info, channels) = handshake(&mut client);
    assert!(info["name"].as_str().unwrap().contains("fusion"), "{info}");
    subscribe(&mut client, &channels, &[TOPIC_CONFIG]);
    let frame = next_frame(&mut client).expect("the configuration");
    assert_eq!(frame.subscription, 1);
    let config: Value = serde_json::from_slice(&frame.payload).unwrap();
    assert_eq!(config["node"], "fusion", "{config}");
    assert!(config["fusion"].is_object(), "{config}");
    drop(client);
    // The protocol's old name alone is refused (HTTP 400) by the `foxglove` crate's server.
    let stream = TcpStream::connect(("127.0.0.1", live_port)).unwrap();
    let mut request = format!("ws://127.0.0.1:{live_port}")
        .into_client_request()
        .unwrap();
    request.headers_mut().insert(
        "Sec-WebSocket-Protocol",
        "foxglove.websocket.v1".parse().unwrap(),
    );
    assert!(tungstenite::client(request, stream).is_err());
    let _ = alone.kill();
    let _ = alone.wait();

    // An address that is not IP:PORT is a usage error.
    let out = Command::new(binary("fusion-center"))
        .args(["run", "--foxglove", "8765"])
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    assert!(stderr.contains("--foxglove"), "{stderr}");

    // A port in use is refused at start.
    let taken = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let port = taken.local_addr().unwrap().port();
    let out = Command::new(binary("fusion-center"))
        .args(["run", "--no-multicast-scouting", "--duration", "5"])
        .args(["--listen", &format!("tcp/127.0.0.1:{}", free_port())])
        .args(["--foxglove", &format!("127.0.0.1:{port}")])
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "{stderr}");
    assert!(stderr.contains(&format!("127.0.0.1:{port}")), "{stderr}");
    drop(taken);

    // With the recording and three cameras: a client subscribed to every channel.
    let scenario = scenario(&dir, 60.0);
    let (zenoh_port, live_port) = (free_port(), free_port());
    let fusion = fusion_center(&dir, "client", zenoh_port, live_port);
    wait_for_port("the live view", live_port, Duration::from_secs(20));
    let mut client = connect(live_port);
    let (_, channels) = handshake(&mut client);
    let topics: Vec<&str> = live_channels().iter().map(|c| c.topic).collect();
    subscribe(&mut client, &channels, &topics);
    let track_sub = topics.iter().position(|t| *t == TOPIC_TRACK).unwrap() as u32 + 1;
    let scene_sub = topics.iter().position(|t| *t == TOPIC_SCENE).unwrap() as u32 + 1;
    let reader = std::thread::spawn(move || {
        let mut tracks = Vec::new();
        let mut per_topic = BTreeMap::<u32, u64>::new();
        let mut scene_seen = false;
        while let Some(f) = next_frame(&mut client) {
            *per_topic.entry(f.subscription).or_default() += 1;
            if f.subscription == track_sub {
                let track: Value = serde_json::from_slice(&f.payload).unwrap();
                tracks.push((f.log_time_ns, track));
            } else if f.subscription == scene_sub && !scene_seen {
                let scene: Value = serde_json::from_slice(&f.payload).unwrap();
                scene_seen = scene["entities"]
                    .as_array()
                    .unwrap()
                    .iter()
                    .any(|e| e["id"] == "target");
            }
        }
        (tracks, per_topic, scene_seen)
    });
    let mut cams = cameras(&scenario, zenoh_port);
    assert!(cams.wait().unwrap().success(), "sim-net cameras failed");
    let with_client = finish(fusion, &dir, "client");
    let (tracks, per_topic, scene_seen) = reader.join().unwrap();

    let estimates = protocol::files::read_estimates(&dir.join("client.csv")).unwrap();
    assert!(tracks.len() > 100, "{} tracks decoded", tracks.len());
    let now_ns = protocol::CaptureTime::now().ns() as u64;
    for (log_time_ns, track) in &tracks {
        check_track(track);
        assert!(
            *log_time_ns <= now_ns && now_ns - log_time_ns < 300_000_000_000,
            "log time {log_time_ns}"
        );
        let t_ns = track["t_ns"].as_i64().unwrap();
        let pred = numbers(&track["pred_position"], 3, "pred_position");
        assert!(
            estimates.iter().any(|e| e.t_ns == t_ns
                && (0..3).all(|k| (e.pred_p[k] - pred[k]).abs() <= 1e-9 * (1.0 + pred[k].abs()))),
            "a live track that was not published: {track}"
        );
    }
    assert!(scene_seen, "no scene with the target");
    // Loopback and a client that keeps up: nothing lost in practice.
    assert!(
        tracks.len() * 100 >= estimates.len() * 95,
        "{} of {} published tracks reached the client",
        tracks.len(),
        estimates.len()
    );

    // The same run without a client.
    let (zenoh_port, live_port) = (free_port(), free_port());
    let fusion = fusion_center(&dir, "alone", zenoh_port, live_port);
    wait_for_port("the live view", live_port, Duration::from_secs(20));
    let mut cams = cameras(&scenario, zenoh_port);
    assert!(cams.wait().unwrap().success(), "sim-net cameras failed");
    let without = finish(fusion, &dir, "alone");

    eprintln!(
        "foxglove live view: {} tracks decoded of {} published; messages per subscription {per_topic:?}",
        tracks.len(),
        estimates.len()
    );
    for (label, s) in [("with a client", &with_client), ("without", &without)] {
        eprintln!(
            "arrival → track {label}: p50 {:.0} µs, p99 {:.0} µs",
            s.latency_p50_us, s.latency_p99_us
        );
    }
    assert!(with_client.has_track || !estimates.is_empty());
    // The live view must not slow the filter; the 1 ms bound holds in a release build on an
    // idle machine (see the README), this one is loose for debug builds on a busy one.
    assert!(
        with_client.latency_p99_us <= (3.0 * without.latency_p99_us).max(5_000.0),
        "p99 {} µs with a client, {} µs without",
        with_client.latency_p99_us,
        without.latency_p99_us
    );
    let _ = std::fs::remove_dir_all(&dir);
}
