//! The filter as a plain library (issue 14, item 4): `fusion-center` without its default
//! `service` feature depends on no transport, recording, signal or vision crate, builds
//! without warnings, and its example replays an observations CSV to the very estimates and
//! score of `sim-net run` and `sim-net score`.

use integration_tests::{binary, heavy_lock, repo, run_ok as run, target_dir, tmpdir};
use std::path::Path;
use std::process::Command;

/// Crates a user of the filter alone must not get: transport, recording, signals, vision,
/// the async runtime, and `protocol`'s transport half (clap, tracing-subscriber).
const SERVICE_ONLY: [&str; 10] = [
    "zenoh",
    "mcap",
    "opencv",
    "ort",
    "ctrlc",
    "tokio",
    "flume",
    "clap",
    "tracing-subscriber",
    "indicatif",
];

fn cargo() -> Command {
    let mut cmd = Command::new(std::env::var_os("CARGO").unwrap_or_else(|| "cargo".into()));
    cmd.current_dir(repo(""));
    cmd
}

/// The crate names of `fusion-center`'s normal dependency tree, with `extra` cargo flags.
fn tree(extra: &[&str]) -> Vec<String> {
    let out = run(cargo()
        .args([
            "tree",
            "-p",
            "fusion-center",
            "-e",
            "normal",
            "--prefix",
            "none",
        ])
        .args(["--offline", "--locked"])
        .args(extra));
    String::from_utf8_lossy(&out.stdout)
        .lines()
        .filter_map(|l| l.split_whitespace().next())
        .map(str::to_string)
        .collect()
}

#[test]
fn the_library_without_the_service_depends_on_no_service_crate() {
    let names = tree(&["--no-default-features"]);
    let has = |c: &str| names.iter().any(|n| n == c);
    for wanted in ["fusion-center", "protocol", "nalgebra", "serde"] {
        assert!(has(wanted), "{wanted} missing from {names:?}");
    }
    let found: Vec<&str> = SERVICE_ONLY.into_iter().filter(|c| has(c)).collect();
    assert!(
        found.is_empty(),
        "the plain library pulls in {found:?}: {names:?}"
    );
    // The check itself: the service build has them.
    let full = tree(&[]);
    assert!(full.iter().any(|n| n == "zenoh"), "{full:?}");
}

/// Builds the example without the service (in the workspace's target folder: `cargo test`
/// holds no lock on it while tests run), then checks it against the command-line tools.
#[test]
fn the_example_replays_a_csv_exactly_like_the_command_line() {
    let _heavy = heavy_lock();
    let out = run(cargo().args([
        "build",
        "-p",
        "fusion-center",
        "--no-default-features",
        "--example",
        "replay_csv",
        "--offline",
        "--locked",
        "--message-format",
        "short",
    ]));
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        !stderr.contains("warning"),
        "the library warns without the service:\n{stderr}"
    );
    let example = target_dir().join("examples/replay_csv");
    let lines = std::fs::read_to_string(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../fusion-center/examples/replay_csv.rs"),
    )
    .unwrap_or_default()
    .lines()
    .count();
    assert!(
        (1..40).contains(&lines),
        "the example is {lines} lines, the README says under 40"
    );

    let dir = tmpdir("plain-library");
    run(Command::new(binary("sim-net")).args([
        "run",
        "--scenario",
        repo("sim-net/scenarios/default.toml")
            .to_str()
            .unwrap_or_default(),
        "--duration",
        "30",
        "--out",
        dir.to_str().unwrap_or_default(),
    ]));
    let obs = dir.join("observations.csv");
    let truth = dir.join("truth.csv");
    let ex = run(Command::new(&example).arg(&obs).arg(&truth));
    let ex = String::from_utf8_lossy(&ex.stdout).to_string();
    let score = run(Command::new(binary("sim-net")).args([
        "score",
        "--truth",
        truth.to_str().unwrap_or_default(),
        "--estimates",
        dir.join("estimates-tilt.csv").to_str().unwrap_or_default(),
    ]));
    let score = String::from_utf8_lossy(&score.stdout).to_string();
    let value = |text: &str, key: &str| -> String {
        text.lines()
            .find(|l| l.starts_with(key))
            .and_then(|l| l.split_whitespace().last())
            .map(str::to_string)
            .unwrap_or_else(|| panic!("no {key:?} line in:\n{text}"))
    };
    for key in ["E_cum (m*s)", "mean (m)"] {
        assert_eq!(value(&ex, key), value(&score, key), "{key}\n{ex}\n{score}");
    }
    let rows = std::fs::read_to_string(dir.join("estimates-tilt.csv"))
        .unwrap_or_default()
        .lines()
        .count()
        .saturating_sub(1);
    assert_eq!(value(&ex, "estimates"), rows.to_string(), "{ex}");
}
