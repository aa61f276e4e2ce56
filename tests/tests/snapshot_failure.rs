//! A fusion center whose snapshot file cannot be written (its folder is a regular file) keeps
//! running, and the failure is loud (issue 13): every failed write is logged as an error with
//! its running count, naming the file and the cause, in the binary's JSON log.

use integration_tests::{binary, free_port, read_or_empty, tmpdir, Guarded};
use std::process::{Command, Stdio};
use std::time::Duration;

#[test]
fn a_snapshot_that_cannot_be_written_is_a_counted_logged_error() {
    let dir = tmpdir("snapshot-unwritable");
    let blocker = dir.join("not-a-folder");
    std::fs::write(&blocker, b"a regular file").unwrap();
    let snapshot = blocker.join("fusion.snapshot");
    let cfg = dir.join("fusion.toml");
    std::fs::write(
        &cfg,
        format!(
            "[snapshot]\npath = {:?}\nevery_s = 0.2\n",
            snapshot.display().to_string()
        ),
    )
    .unwrap();
    let port = free_port();
    let mut fc = Guarded::spawn(
        Command::new(binary("fusion-center"))
            .args(["--log-format", "json", "run"])
            .args(["--listen", &format!("tcp/127.0.0.1:{port}")])
            .arg("--no-multicast-scouting")
            .arg("--config")
            .arg(&cfg)
            .args(["--duration", "2.5"])
            .arg("--summary-out")
            .arg(dir.join("summary.json"))
            .env("RUST_LOG", "info,zenoh=warn")
            .env_remove("NO_COLOR")
            .stdout(Stdio::null())
            .stderr(std::fs::File::create(dir.join("fusion.log")).unwrap()),
        "fusion-center",
    );
    let st = fc.wait_timeout(Duration::from_secs(30));
    let log = read_or_empty(&dir.join("fusion.log"));
    // A snapshot failure does not stop the service: it runs its duration and writes its
    // summary.
    assert!(
        st.is_some_and(|s| s.success()),
        "fusion center: {st:?}\n{log}"
    );
    assert!(dir.join("summary.json").is_file(), "{log}");
    assert!(!snapshot.exists());
    let errors: Vec<serde_json::Value> = log
        .lines()
        .filter_map(|l| serde_json::from_str::<serde_json::Value>(l).ok())
        .filter(|v| v["level"] == "ERROR")
        .filter(|v| {
            v["fields"]["message"]
                .as_str()
                .is_some_and(|m| m.contains("snapshot"))
        })
        .collect();
    let path = snapshot.display().to_string();
    let counts: Vec<u64> = errors
        .iter()
        .filter(|v| {
            v["fields"]["message"]
                .as_str()
                .is_some_and(|m| m.contains(&path) && m.contains("Not a directory"))
        })
        .filter_map(|v| v["fields"]["count"].as_u64())
        .collect();
    // One attempt every 0.2 s over 2.5 s, logged for the first three and then at powers of
    // two: at least 1, 2, 3 in that order.
    assert!(
        counts.len() >= 3 && counts[..3] == [1, 2, 3],
        "every failed snapshot write is an error naming {path} and its cause, with a count; \
         counts logged: {counts:?}; snapshot errors: {errors:#?}\n{log}"
    );
    // ... and the status counts them: every periodic attempt and the final one.
    let summary: protocol::status::FusionStatus =
        serde_json::from_str(&read_or_empty(&dir.join("summary.json"))).unwrap_or_default();
    assert!(
        summary.snapshot_failures > counts.len() as u64,
        "the summary counts {} snapshot failures, the log {} periodic ones and a final one",
        summary.snapshot_failures,
        counts.len()
    );
    let _ = std::fs::remove_dir_all(&dir);
}
