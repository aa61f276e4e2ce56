//! The whole system over Zenoh on loopback: two fusion centers and three impaired virtual
//! cameras (`sim-net demo`), checked against the in-process replay and the accounting identity.

use integration_tests::{binary, tmpdir};
use protocol::status::FusionStatus;
use std::process::Command;

#[test]
fn demo_over_zenoh_matches_in_process_replay_and_accounts_for_every_message() {
    let out = tmpdir("demo");
    let run = Command::new(binary("sim-net"))
        .args(["demo", "--duration", "40", "--speed", "8", "--out"])
        .arg(&out)
        .output()
        .expect("running sim-net demo");
    let stdout = String::from_utf8_lossy(&run.stdout);
    assert!(
        run.status.success(),
        "{stdout}\n{}",
        String::from_utf8_lossy(&run.stderr)
    );
    assert!(stdout.contains("Cumulative error E_cum"), "{stdout}");
    let links: Vec<serde_json::Value> =
        serde_json::from_str(&std::fs::read_to_string(out.join("links.json")).unwrap()).unwrap();
    for name in ["tilt", "baseline"] {
        let status: FusionStatus = serde_json::from_str(
            &std::fs::read_to_string(out.join(format!("summary-{name}.json"))).unwrap(),
        )
        .unwrap();
        assert_eq!(status.cameras.len(), 3, "{name}: {status:?}");
        for c in &status.cameras {
            assert_eq!(
                c.received,
                c.fused + c.gated + c.too_late + c.duplicate + c.invalid,
                "{name}/{}: accounting identity",
                c.camera
            );
            let link = links
                .iter()
                .find(|l| l["camera"] == c.camera.as_str())
                .unwrap();
            let on_wire = link["delivered"].as_u64().unwrap();
            assert_eq!(
                c.received, on_wire,
                "{name}/{}: received = sent − dropped + duplicated",
                c.camera
            );
            assert!(c.duplicate > 0 || link["duplicated"].as_u64().unwrap() == 0);
        }
    }
    // Live E_cum within 2 % of the replay of the same received observations.
    let results = std::fs::read_to_string(out.join("results.txt")).unwrap();
    let diffs: Vec<f64> = results
        .lines()
        .filter_map(|l| l.split("difference ").nth(1))
        .map(|rest| rest.split('%').next().unwrap().trim().parse().unwrap())
        .collect();
    assert_eq!(diffs.len(), 2, "{results}");
    for d in diffs {
        assert!(d.abs() <= 2.0, "corrected track vs replay: {d}%\n{results}");
    }
    // The recording reproduces the published tracks exactly, with the configuration it
    // carries: the baseline's `--no-tilt` is not repeated here.
    for name in ["tilt", "baseline"] {
        let r = Command::new(binary("fusion-center"))
            .args(["replay", "--mcap"])
            .arg(out.join(format!("fusion-{name}.mcap")))
            .arg("--out")
            .arg(out.join(format!("replayed-{name}.csv")))
            .output()
            .unwrap();
        let text = String::from_utf8_lossy(&r.stdout);
        let err = String::from_utf8_lossy(&r.stderr);
        assert!(
            r.status.success()
                && text.contains("reproduced exactly")
                && err.contains("using the configuration recorded"),
            "{name}: {text}{err}"
        );
    }
    let _ = std::fs::remove_dir_all(&out);
}
