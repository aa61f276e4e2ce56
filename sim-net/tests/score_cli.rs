//! `sim-net score` on multi-target files (a `target_id` truth column, a `track_id` estimates
//! column) and on single-target ones, through the binary.

use protocol::files::{CsvWriter, EstimateRow, TruthSample};
use std::path::{Path, PathBuf};
use std::process::Command;

const S: i64 = 1_000_000_000;

fn tmpdir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("tiltfuse-score-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// Target position at `t` s: 1 flies +x along y = 0, 2 flies −x along y = 4 (they pass at 10 s).
fn at(target: u32, t: f64) -> [f64; 3] {
    match target {
        1 => [-30.0 + 3.0 * t, 0.0, -50.0],
        _ => [30.0 - 3.0 * t, 4.0, -50.0],
    }
}

fn score(truth: &Path, estimates: &Path) -> (bool, String, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_sim-net"))
        .args(["score", "--warmup", "0", "--truth"])
        .arg(truth)
        .arg("--estimates")
        .arg(estimates)
        .output()
        .unwrap();
    (
        out.status.success(),
        String::from_utf8_lossy(&out.stdout).to_string(),
        String::from_utf8_lossy(&out.stderr).to_string(),
    )
}

fn estimate(t_ns: i64, pred: [f64; 3]) -> EstimateRow {
    EstimateRow {
        t_ns,
        p: pred,
        v: [0.0; 3],
        a: [0.0; 3],
        pred_t_ns: t_ns + S / 2,
        pred_p: pred,
        sigma_p: [0.1; 3],
    }
}

#[test]
fn two_crossing_targets_with_swapped_tracks_give_two_id_switches() {
    let dir = tmpdir("multi");
    let truth = dir.join("truth.csv");
    let mut w = CsvWriter::truth_targets(&truth).unwrap();
    for k in 0..=200 {
        for target in [1, 2] {
            let t = k as f64 * 0.1;
            let s = TruthSample {
                t_ns: k * S / 10,
                p: at(target, t),
                v: [0.0; 3],
                a: [0.0; 3],
            };
            w.write_truth_target(target, &s).unwrap();
        }
    }
    w.finish().unwrap();
    let est = dir.join("estimates.csv");
    let mut w = CsvWriter::estimate_tracks(&est).unwrap();
    for k in 0..150 {
        let pred_t = k as f64 * 0.1 + 0.5;
        // Tracks 7 and 8 follow targets 1 and 2 with 0.3 m errors, and swap at 10 s.
        let (a, b) = if k < 100 { (7, 8) } else { (8, 7) };
        let mut p1 = at(1, pred_t);
        p1[2] += 0.3;
        let mut p2 = at(2, pred_t);
        p2[2] -= 0.3;
        w.write_estimate_track(a, &estimate(k * S / 10, p1))
            .unwrap();
        w.write_estimate_track(b, &estimate(k * S / 10, p2))
            .unwrap();
    }
    w.finish().unwrap();
    let (ok, out, err) = score(&truth, &est);
    assert!(ok, "{err}");
    assert!(out.contains("targets 2, tracks 2, ID switches 2"), "{out}");
    // GOSPA of two pairs at 0.3 m each: √(2 · 0.09) at every step.
    let expected = format!(
        "mean {:.3}, RMS {:.3} over 150 steps",
        0.18f64.sqrt(),
        0.18f64.sqrt()
    );
    assert!(
        out.contains(&expected) && out.contains("missed 0, false 0"),
        "{out}"
    );
    assert!(out.lines().any(|l| l.starts_with("1       [7]")), "{out}");
    assert!(out.lines().any(|l| l.starts_with("2       [8]")), "{out}");

    // A single-target pair of files: the single-target table, and GOSPA = the error below c.
    let one = dir.join("one-truth.csv");
    let mut w = CsvWriter::truth(&one).unwrap();
    for k in 0..=200 {
        let s = TruthSample {
            t_ns: k * S / 10,
            p: at(1, k as f64 * 0.1),
            v: [0.0; 3],
            a: [0.0; 3],
        };
        w.write_truth(&s).unwrap();
    }
    w.finish().unwrap();
    let one_est = dir.join("one-estimates.csv");
    let mut w = CsvWriter::estimates(&one_est).unwrap();
    for k in 0..150 {
        let mut p = at(1, k as f64 * 0.1 + 0.5);
        p[1] += 0.4;
        w.write_estimate(&estimate(k * S / 10, p)).unwrap();
    }
    w.finish().unwrap();
    let (ok, out, err) = score(&one, &one_est);
    assert!(ok, "{err}");
    assert!(out.contains("mean (m)         0.400"), "{out}");
    assert!(
        out.contains("GOSPA (m)        mean 0.400, RMS 0.400 over 150 steps"),
        "{out}"
    );
    assert!(!out.contains("ID switches"), "{out}");

    // A broken target ID is an error naming the line and column.
    let bad = dir.join("bad-truth.csv");
    let text = std::fs::read_to_string(&truth)
        .unwrap()
        .replacen(",1\n", ",x\n", 1);
    std::fs::write(&bad, text).unwrap();
    let (ok, _, err) = score(&bad, &est);
    assert!(
        !ok && err.contains("line 2") && err.contains("target_id"),
        "{err}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}
