//! The whole system over Zenoh on loopback: two fusion centers and three impaired virtual
//! cameras (`sim-net demo`), checked against the in-process replay and the accounting identity.

use integration_tests::{binary, heavy_lock, run_ok, tmpdir};
use protocol::status::FusionStatus;
use std::process::Command;

#[test]
fn demo_over_zenoh_matches_in_process_replay_and_accounts_for_every_message() {
    let _heavy = heavy_lock();
    let out = tmpdir("demo");
    let run = run_ok(
        Command::new(binary("sim-net"))
            .args(["demo", "--duration", "40", "--speed", "8", "--out"])
            .arg(&out),
    );
    let stdout = String::from_utf8_lossy(&run.stdout);
    assert!(stdout.contains("Cumulative error E_cum"), "{stdout}");
    let links: Vec<serde_json::Value> =
        serde_json::from_str(&std::fs::read_to_string(out.join("links.json")).unwrap()).unwrap();
    for name in ["tilt", "baseline"] {
        let status: FusionStatus = serde_json::from_str(
            &std::fs::read_to_string(out.join(format!("summary-{name}.json"))).unwrap(),
        )
        .unwrap();
        integration_tests::assert_accounting_identity(name, &status, 3);
        for c in &status.cameras {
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
    // The corrected track equals the in-process replay of the same received observations
    // exactly: the E_cum printed for both is the same number, the difference is zero (printed
    // `-0.00%`: a negative zero), and the rows themselves are bit-identical to those of
    // `fusion-center replay` on the received observations with the same configuration.
    let results = std::fs::read_to_string(out.join("results.txt")).unwrap();
    let compared: Vec<&str> = results
        .lines()
        .filter(|l| l.contains(" corrected ") && l.contains(" difference "))
        .collect();
    assert_eq!(compared.len(), 2, "{results}");
    for line in compared {
        let field = |key: &str| -> f64 {
            let rest = line.split(key).nth(1).unwrap_or_else(|| panic!("{line}"));
            rest.trim_start()
                .split(|c: char| c.is_whitespace() || c == '%')
                .next()
                .unwrap()
                .parse()
                .unwrap_or_else(|e| panic!("{key} in {line}: {e}"))
        };
        let (corrected, replayed, diff) = (
            field(" corrected "),
            field(" replay "),
            field(" difference "),
        );
        assert!(
            corrected == replayed && diff == 0.0,
            "corrected track vs replay: {line}\n{results}"
        );
    }
    for name in ["tilt", "baseline"] {
        let replayed = out.join(format!("inprocess-{name}.csv"));
        let mut cmd = Command::new(binary("fusion-center"));
        cmd.args(["replay", "--observations"])
            .arg(out.join(format!("received-{name}.csv")))
            .arg("--out")
            .arg(&replayed);
        if name == "baseline" {
            cmd.arg("--no-tilt");
        }
        let r = cmd.output().unwrap();
        assert!(
            r.status.success(),
            "{name}: {}",
            String::from_utf8_lossy(&r.stderr)
        );
        let corrected = std::fs::read(out.join(format!("corrected-{name}.csv"))).unwrap();
        let replayed = std::fs::read(&replayed).unwrap();
        assert!(
            corrected.iter().filter(|&&b| b == b'\n').count() > 100,
            "{name}: a corrected track"
        );
        if corrected != replayed {
            let (c, r) = (
                String::from_utf8_lossy(&corrected),
                String::from_utf8_lossy(&replayed),
            );
            let first = c
                .lines()
                .zip(r.lines())
                .enumerate()
                .find(|(_, (a, b))| a != b);
            panic!(
                "{name}: corrected track ({} rows) differs from the replay ({} rows); first \
                 differing row: {first:?}",
                c.lines().count(),
                r.lines().count()
            );
        }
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

/// `sim-net demo --scenario` on a multi-target flight (`crossing-3m`, impaired links): both
/// fusion centers run the multi-target tracker over Zenoh, the published track lists score
/// within 15 % of the in-process multi-target replay of the same received observations
/// (GOSPA), without an ID switch, and the accounting identity holds.
#[test]
fn demo_runs_a_multi_target_scenario_over_zenoh() {
    let _heavy = heavy_lock();
    let out = tmpdir("demo-multi");
    let scenario = integration_tests::repo("sim-net/scenarios/multi/crossing-3m.toml");
    let run = run_ok(
        Command::new(binary("sim-net"))
            .args(["demo", "--duration", "30", "--speed", "6", "--scenario"])
            .arg(&scenario)
            .arg("--out")
            .arg(&out),
    );
    let stdout = String::from_utf8_lossy(&run.stdout);
    for name in ["tilt", "baseline"] {
        let status: FusionStatus = serde_json::from_str(
            &std::fs::read_to_string(out.join(format!("summary-{name}.json"))).unwrap(),
        )
        .unwrap();
        integration_tests::assert_accounting_identity(name, &status, 3);
        let line = stdout
            .lines()
            .skip_while(|l| !l.starts_with("Multi-target tracker"))
            .find(|l| l.trim_start().starts_with(name))
            .unwrap_or_else(|| panic!("no multi-target row for {name}:\n{stdout}"));
        let v: Vec<f64> = line
            .split_whitespace()
            .skip(1)
            .map(|x| x.parse().unwrap())
            .collect();
        let (live, live_sw, replay, replay_sw, targets) = (v[0], v[1], v[2], v[3], v[4]);
        assert_eq!((live_sw, replay_sw, targets), (0.0, 0.0, 2.0), "{line}");
        assert!(
            live <= 1.15 * replay && replay < 2.0,
            "{name}: live GOSPA {live} vs replay {replay}"
        );
        let rows =
            protocol::files::read_estimate_tracks(&out.join(format!("tracks-{name}.csv"))).unwrap();
        assert!(rows.iter().all(|r| r.track_id.is_some()) && rows.len() > 1000);
    }
}
