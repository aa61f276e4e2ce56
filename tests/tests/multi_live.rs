//! The live fusion center with `[multi] enabled = true`: three virtual cameras fly
//! `crossing-3m` (two UAVs) over Zenoh, and a subscriber of `tiltfuse/<site>/tracks` decodes
//! track lists of both targets, each with its own ID, the IDs stable through the crossing; the
//! JSON topic (`--json`) carries the same lists. The status counts the lists and the tracks,
//! the recording holds every published list, and the final snapshot both tracks.

use integration_tests::{binary, free_port, repo, tmpdir, Guarded, STEP};
use std::collections::BTreeSet;
use std::process::{Command, Stdio};
use std::sync::{Arc, Mutex};
use zenoh::Wait as _;

#[test]
fn the_live_fusion_center_publishes_both_targets_with_stable_ids() {
    let dir = tmpdir("multi-live");
    let config = dir.join("fusion.toml");
    let snapshot = dir.join("fusion.snapshot");
    std::fs::write(
        &config,
        format!(
            "[multi]\nenabled = true\n[snapshot]\npath = {:?}\n",
            snapshot.display().to_string()
        ),
    )
    .unwrap();
    let port = free_port();
    let endpoint = format!("tcp/127.0.0.1:{port}");
    let mut fusion = Guarded::spawn(
        Command::new(binary("fusion-center"))
            .args([
                "run",
                "--listen",
                &endpoint,
                "--no-multicast-scouting",
                "--json",
            ])
            .arg("--config")
            .arg(&config)
            .arg("--record")
            .arg(dir.join("fusion.mcap"))
            .arg("--summary-out")
            .arg(dir.join("summary.json"))
            .args(["--exit-when-idle", "3", "--duration", "120"])
            .stdout(Stdio::null())
            .stderr(Stdio::null()),
        "fusion-center",
    );
    integration_tests::wait_for_port("fusion-center", port, STEP);
    let session = protocol::transport::ZenohArgs::loopback(&[], std::slice::from_ref(&endpoint))
        .open()
        .expect("a test session");
    // Every decoded list: the IDs of its tracks.
    let lists: Arc<Mutex<Vec<Vec<u32>>>> = Arc::default();
    let sink = lists.clone();
    let _sub = session
        .declare_subscriber(protocol::keys::tracks_key("default"))
        .callback(move |s| {
            let encoding = s.encoding().to_string();
            match protocol::wire::decode_track_list(&s.payload().to_bytes()) {
                Ok(l) if encoding == protocol::wire::Payload::TrackList.encoding() => sink
                    .lock()
                    .unwrap_or_else(|e| e.into_inner())
                    .push(l.tracks.iter().map(|t| t.id).collect()),
                other => panic!("undecodable list ({encoding}): {other:?}"),
            }
        })
        .wait()
        .expect("subscribing to the tracks");
    // The same lists as JSON (`--json`), following `protocol/schemas/tracks.json`.
    let json_lists: Arc<Mutex<Vec<Vec<u32>>>> = Arc::default();
    let json_sink = json_lists.clone();
    let _json_sub = session
        .declare_subscriber(format!("{}/json", protocol::keys::tracks_key("default")))
        .callback(move |s| {
            let bytes = s.payload().to_bytes();
            match serde_json::from_slice::<protocol::TrackList>(&bytes) {
                Ok(l) => json_sink
                    .lock()
                    .unwrap_or_else(|e| e.into_inner())
                    .push(l.tracks.iter().map(|t| t.id).collect()),
                Err(e) => panic!("undecodable JSON list: {e}"),
            }
        })
        .wait()
        .expect("subscribing to the JSON tracks");
    let cameras = Command::new(binary("sim-net"))
        .args(["cameras", "--scenario"])
        .arg(repo("sim-net/scenarios/multi/crossing-3m.toml"))
        .args(["--speed", "6", "--wait-for", "fusion"])
        .args(["--no-multicast-scouting", "--connect", &endpoint])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .status()
        .expect("running sim-net cameras");
    assert!(cameras.success());
    // It exits once idle for 3 s (`--exit-when-idle`).
    fusion.wait_timeout(STEP);
    fusion.kill();
    let lists = lists.lock().unwrap_or_else(|e| e.into_inner()).clone();
    let both: Vec<&Vec<u32>> = lists.iter().filter(|l| l.len() == 2).collect();
    assert!(
        both.len() > lists.len() / 2,
        "{} of {} lists hold two tracks",
        both.len(),
        lists.len()
    );
    let ids: BTreeSet<&Vec<u32>> = both.iter().copied().collect();
    assert_eq!(ids.len(), 1, "the pair of IDs changed: {ids:?}");
    let json = json_lists.lock().unwrap_or_else(|e| e.into_inner()).clone();
    let json_both: BTreeSet<&Vec<u32>> = json.iter().filter(|l| l.len() == 2).collect();
    assert!(json.len() > lists.len() / 2, "{} JSON lists", json.len());
    assert_eq!(json_both, ids, "the JSON lists name other tracks");
    // The final status: the multi-target part (schema v5) counts what was published.
    let status: protocol::status::FusionStatus = serde_json::from_str(
        &std::fs::read_to_string(dir.join("summary.json")).expect("the summary"),
    )
    .expect("a status");
    let multi = status.multi.expect("the multi-target part of the status");
    assert_eq!(multi.confirmed, 2, "{multi:?}");
    assert!(multi.counters.confirmations >= 2, "{multi:?}");
    assert!(
        multi.lists >= lists.len() as u64,
        "{} lists counted, {} received",
        multi.lists,
        lists.len()
    );
    assert!(
        multi.latency_p50_us > 0.0 && multi.latency_p99_us >= multi.latency_p50_us,
        "{multi:?}"
    );
    // The recording holds every published list, with the same pair of IDs.
    let recording =
        fusion_center::record::read_recording(&dir.join("fusion.mcap")).expect("the recording");
    assert_eq!(recording.track_lists.len() as u64, multi.lists);
    let recorded: BTreeSet<Vec<u32>> = recording
        .track_lists
        .iter()
        .map(|(_, l)| l.tracks.iter().map(|t| t.id).collect::<Vec<_>>())
        .filter(|ids| ids.len() == 2)
        .collect();
    assert_eq!(
        recorded.iter().collect::<BTreeSet<_>>(),
        ids,
        "the recorded lists name other tracks"
    );
    // The final snapshot holds both tracks with their IDs (the list thread's state).
    let snap = fusion_center::snapshot::Snapshot::load(&snapshot)
        .expect("a readable snapshot")
        .expect("a snapshot");
    let confirmed = snap.multi.map(|m| m.confirmed_ids()).unwrap_or_default();
    assert!(ids.contains(&confirmed), "{confirmed:?} vs {ids:?}");
    let _ = std::fs::remove_dir_all(&dir);
}
