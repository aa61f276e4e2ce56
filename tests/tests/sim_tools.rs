//! `sim-net soak` and `sim-net throughput`, the measurement commands, in short smoke runs
//! (issue 13): what they write is there and sane. And `sim-net soak --drop-when-congested`:
//! with the fusion center stalled (SIGSTOP) the cameras' Zenoh queues congest and drop, and
//! that loss is counted in the report (`lost beyond harness`), never silent.

use integration_tests::{
    binary, heavy_lock, poll_until, read_or_empty, tmpdir, FusionWatch, Guarded,
};
use std::collections::BTreeMap;
use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

/// The `name   value` lines of a soak report, by name.
fn report_fields(text: &str) -> BTreeMap<String, String> {
    text.lines()
        .skip(1)
        .filter_map(|l| {
            let l = l.trim();
            let split = l.find("  ")?;
            Some((l[..split].to_string(), l[split..].trim().to_string()))
        })
        .collect()
}

fn number(fields: &BTreeMap<String, String>, name: &str, text: &str) -> i64 {
    fields
        .get(name)
        .and_then(|v| v.parse().ok())
        .unwrap_or_else(|| panic!("no number `{name}` in the report:\n{text}"))
}

fn soak(out: &Path, extra: &[&str]) -> Command {
    let mut c = Command::new(binary("sim-net"));
    c.args(["soak", "--no-record"])
        .args(extra)
        .arg("--out")
        .arg(out)
        .stdout(Stdio::piped());
    c
}

#[test]
fn a_short_soak_writes_its_report_and_memory_samples() {
    let _heavy = heavy_lock();
    let dir = tmpdir("soak-smoke");
    let started = Instant::now();
    let out = soak(
        &dir,
        &["--cameras", "3", "--rate-hz", "30", "--duration", "4"],
    )
    .stderr(Stdio::piped())
    .output()
    .expect("running sim-net soak");
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{stdout}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let report = read_or_empty(&dir.join("soak.txt"));
    assert_eq!(report, stdout, "soak.txt is the printed report");
    assert!(
        report.starts_with("soak: 3 cameras x 30 Hz for 4 s"),
        "{report}"
    );
    let f = report_fields(&report);
    let sent = number(&f, "sent", &report);
    // 3 cameras × 30 Hz × 4 s, give or take the frames at the ends.
    assert!((330..=370).contains(&sent), "{report}");
    assert_eq!(number(&f, "dropped by harness", &report), 0, "{report}");
    assert_eq!(number(&f, "delivered", &report), sent, "{report}");
    assert_eq!(number(&f, "received", &report), sent, "{report}");
    assert_eq!(number(&f, "shed unprocessed", &report), 0, "{report}");
    assert_eq!(number(&f, "lost beyond harness", &report), 0, "{report}");
    assert!(number(&f, "fused", &report) > sent / 2, "{report}");
    assert!(
        f.get("identity").is_some_and(|v| v.ends_with(": true")),
        "{report}"
    );
    assert!(
        f.get("capture -> track ms")
            .is_some_and(|v| !v.contains("NaN") && !v.contains("(0 tracks")),
        "{report}"
    );
    // memory.csv: a header and one row a second, each resident size plausible (MiB).
    let memory = read_or_empty(&dir.join("memory.csv"));
    let mut lines = memory.lines();
    assert_eq!(lines.next(), Some("t_s,rss_mib,peak_mib"), "{memory}");
    let rows: Vec<Vec<f64>> = lines
        .map(|l| {
            l.split(',')
                .map(|v| v.parse().unwrap_or(f64::NAN))
                .collect()
        })
        .collect();
    assert!(rows.len() >= 3, "a sample a second over 4 s: {memory}");
    for r in &rows {
        assert!(
            r.len() == 3 && r[1] > 1.0 && r[1] < 4096.0 && r[2] >= r[1],
            "{memory}"
        );
    }
    assert!(
        rows.windows(2).all(|w| w[1][0] > w[0][0]),
        "times increase: {memory}"
    );
    println!("soak smoke: {:?}\n{report}", started.elapsed());
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_short_throughput_run_reports_a_lossless_positive_rate() {
    let _heavy = heavy_lock();
    let dir = tmpdir("throughput-smoke");
    let started = Instant::now();
    let out = Command::new(binary("sim-net"))
        .args([
            "throughput",
            "--duration",
            "10",
            "--speeds",
            "5,10",
            "--no-record",
        ])
        .arg("--out")
        .arg(&dir)
        .output()
        .expect("running sim-net throughput");
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{stdout}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let table = read_or_empty(&dir.join("throughput.txt"));
    assert_eq!(table, stdout, "throughput.txt is the printed table");
    let mut lines = table.lines();
    let header: Vec<&str> = lines.next().unwrap_or("").split_whitespace().collect();
    assert_eq!(
        header,
        [
            "speed",
            "sent",
            "received",
            "shed",
            "lost",
            "fused%",
            "offered/s",
            "absorbed/s",
            "drain",
            "s",
            "p50",
            "us",
            "p99",
            "us"
        ],
        "{table}"
    );
    let rows: Vec<Vec<&str>> = lines.map(|l| l.split_whitespace().collect()).collect();
    assert_eq!(rows.len(), 2, "one row per speed: {table}");
    for (row, speed) in rows.iter().zip(["5x", "10x"]) {
        let num = |i: usize| -> f64 {
            row.get(i)
                .and_then(|v| v.trim_end_matches('%').parse().ok())
                .unwrap_or_else(|| panic!("column {i} of {row:?}:\n{table}"))
        };
        assert_eq!(row[0], speed, "{table}");
        let (sent, received, shed, lost) = (num(1), num(2), num(3), num(4));
        // The default scenario's cameras over 10 s of capture time.
        assert!(sent > 100.0, "{table}");
        assert_eq!(received, sent, "nothing lost at {speed}: {table}");
        assert_eq!((shed, lost), (0.0, 0.0), "{table}");
        assert!(num(5) > 50.0, "most observations fused: {table}");
        let (offered, absorbed) = (num(6), num(7));
        assert!(offered > 0.0 && absorbed > 0.0, "{table}");
        // At most the offered rate (the drain time only adds), and not far below it.
        assert!(
            absorbed <= offered * 1.01 && absorbed > offered * 0.3,
            "{table}"
        );
        assert!(
            num(8) >= 0.0 && num(9) > 0.0 && num(10) >= num(9),
            "{table}"
        );
    }
    println!("throughput smoke: {:?}\n{table}", started.elapsed());
    let _ = std::fs::remove_dir_all(&dir);
}

/// The child processes of `pid` (every thread's `children` list).
fn children(pid: u32) -> Vec<u32> {
    let mut out = Vec::new();
    if let Ok(tasks) = std::fs::read_dir(format!("/proc/{pid}/task")) {
        for t in tasks.flatten() {
            let text = std::fs::read_to_string(t.path().join("children")).unwrap_or_default();
            out.extend(
                text.split_whitespace()
                    .filter_map(|p| p.parse::<u32>().ok()),
            );
        }
    }
    out.sort_unstable();
    out.dedup();
    out
}

fn kill(signal: &str, pid: u32) {
    let st = Command::new("kill")
        .args([format!("-{signal}"), pid.to_string()])
        .status();
    assert!(
        st.as_ref().is_ok_and(|s| s.success()),
        "kill -{signal} {pid}: {st:?}"
    );
}

/// One soak run (8 cameras × 500 Hz for 16 s) whose fusion center, once tracks flow, is stopped
/// (SIGSTOP) for `stall` and continued for 0.1 s, `times` times: it then drains less than the
/// cameras offer, so the loopback link's buffers fill and the cameras' queues congest. (Each
/// stop may be longer than the soak's `--exit-when-idle 3`: a stopped process is not idle.) The
/// report.
fn stalled_soak(name: &str, extra: &[&str], stall: Duration, times: u32) -> String {
    let dir = tmpdir(name);
    let mut args = vec!["--cameras", "8", "--rate-hz", "500", "--duration", "16"];
    args.extend_from_slice(extra);
    let mut soak = Guarded::spawn(
        soak(&dir, &args)
            .stdout(std::fs::File::create(dir.join("soak.out")).unwrap())
            .stderr(std::fs::File::create(dir.join("soak.err")).unwrap()),
        "sim-net soak",
    );
    let logs = || {
        format!(
            "{}{}",
            read_or_empty(&dir.join("soak.out")),
            read_or_empty(&dir.join("soak.err"))
        )
    };
    // The fusion center under test: the soak's child, listening where its command line says.
    let (fc, endpoint) = poll_until("the soak's fusion center", Duration::from_secs(30), || {
        for pid in children(soak.0.id()) {
            let cmd = std::fs::read(format!("/proc/{pid}/cmdline")).unwrap_or_default();
            let args: Vec<String> = cmd
                .split(|b| *b == 0)
                .map(|a| String::from_utf8_lossy(a).to_string())
                .collect();
            if let Some(k) = args.iter().position(|a| a == "--listen") {
                if let Some(e) = args.get(k + 1) {
                    return Ok((pid, e.clone()));
                }
            }
        }
        Err(logs())
    });
    // Tracks are flowing: the cameras publish through the fusion center.
    let watch = FusionWatch::connect(&endpoint, "soak");
    watch.wait_tracks("tracks from the soak's fusion center", 50);
    drop(watch);
    // The stalls are the fault under test, not a synchronisation.
    for _ in 0..times {
        kill("STOP", fc);
        std::thread::sleep(stall);
        kill("CONT", fc);
        std::thread::sleep(Duration::from_millis(100));
    }
    let st = soak.wait_timeout(Duration::from_secs(60));
    assert!(
        st.is_some_and(|s| s.success()),
        "sim-net soak: {st:?}\n{}",
        logs()
    );
    let report = read_or_empty(&dir.join("soak.txt"));
    let _ = std::fs::remove_dir_all(&dir);
    report
}

/// With `--drop-when-congested`, a fusion center that keeps stalling (SIGSTOP 2 s, 0.1 s running,
/// four times) makes the cameras' Zenoh queues congest and drop; the report counts that loss as
/// `lost beyond harness` (= delivered − received − shed unprocessed, nothing injected), so it is
/// never silent.
/// The link's TCP buffers are capped (`--socket-buffer`), as on a constrained link.
/// (Without the flag the cameras block instead and the same stalls lose nothing: measured
/// 64001 sent, 0 lost, against 7307 lost with it before the cap; with the cap, 35 032.)
#[test]
fn a_congested_camera_that_drops_is_counted_as_lost_in_the_soak_report() {
    let _heavy = heavy_lock();
    let started = Instant::now();
    // The link's TCP buffers are capped (64 KiB): with Linux's autotuned buffers (up to
    // 32 MiB here) the stalls' backlog sometimes fit in them and nothing was dropped (1 run
    // of 3 on 2026-12-22).
    let report = stalled_soak(
        "soak-drop",
        &["--drop-when-congested", "--socket-buffer", "65536"],
        Duration::from_secs(2),
        4,
    );
    assert!(report.contains("(cameras drop when congested)"), "{report}");
    let f = report_fields(&report);
    let (sent, delivered, received, lost) = (
        number(&f, "sent", &report),
        number(&f, "delivered", &report),
        number(&f, "received", &report),
        number(&f, "lost beyond harness", &report),
    );
    assert_eq!(number(&f, "dropped by harness", &report), 0, "{report}");
    assert_eq!(delivered, sent, "{report}");
    let shed = number(&f, "shed unprocessed", &report);
    assert_eq!(lost, delivered - received - shed, "{report}");
    assert!(
        lost > 0,
        "the stalled fusion center's congestion cost observations, and they are counted: \
         {report}"
    );
    assert!(
        f.get("identity").is_some_and(|v| v.ends_with(": true")),
        "{report}"
    );
    println!("drop when congested: {:?}\n{report}", started.elapsed());
}

/// A fusion center stopped (SIGSTOP) for longer than its `--exit-when-idle` limit is not idle:
/// once continued it reads what waited in the socket and runs to the end, and the blocking
/// cameras lose nothing. (Before, the wall time since the last sample tripped the limit at
/// once and it exited with the samples unread.) What was already queued inside it when it
/// stopped has waited past `max_queue_wait_s` (2 s) by then and is shed, counted.
#[test]
fn a_stopped_fusion_center_is_not_idle_and_loses_nothing() {
    let _heavy = heavy_lock();
    let report = stalled_soak("soak-stopped", &[], Duration::from_secs(5), 1);
    let f = report_fields(&report);
    let (sent, delivered, received) = (
        number(&f, "sent", &report),
        number(&f, "delivered", &report),
        number(&f, "received", &report),
    );
    assert_eq!(delivered, sent, "{report}");
    assert_eq!(
        received + number(&f, "shed unprocessed", &report),
        delivered,
        "a 5 s stop (limit 3 s) lost observations: {report}"
    );
    assert_eq!(number(&f, "lost beyond harness", &report), 0, "{report}");
}
