//! `sim-net throughput`: the sustained observation rate one fusion-center process absorbs with
//! no loss, end to end over Zenoh on loopback (virtual cameras → decode → record → filter →
//! track published). The scenario is played `speed` times faster than real time; the fusion
//! center works on capture time, so only the offered rate changes.

use crate::cameras::{run_cameras, CameraOptions};
use crate::demo::free_port;
use crate::impair::ImpairmentConfig;
use crate::scenario::Scenario;
use anyhow::Context;
use protocol::keys::track_key;
use protocol::pacing::{Pacer, Stop};
use protocol::status::FusionStatus;
use protocol::transport::ZenohArgs;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use zenoh::Wait;

/// Site of the measurement's keys.
const SITE: &str = "default";

/// Options of the throughput measurement.
#[derive(Debug, Clone)]
pub struct ThroughputOptions {
    /// Scenario whose observations are offered (no impairment).
    pub scenario: Scenario,
    /// Playback speeds to try, one fusion-center process each.
    pub speeds: Vec<f64>,
    /// Output folder (recordings, summaries).
    pub out: PathBuf,
    /// The `fusion-center` executable.
    pub fusion_center: PathBuf,
    /// Whether the fusion center records to MCAP (as deployed) or not.
    pub record: bool,
}

/// One speed's result.
#[derive(Debug, Clone)]
pub struct ThroughputRow {
    /// Playback speed.
    pub speed: f64,
    /// Observations sent by the cameras.
    pub sent: u64,
    /// Observations the fusion center received.
    pub received: u64,
    /// Observations it shed unprocessed, behind by more than its queue or its
    /// `max_queue_wait_s` (counted, not lost).
    pub shed: u64,
    /// Observations fused (accepted by the gate).
    pub fused: u64,
    /// Wall seconds from the first to the last observation put on the wire.
    pub publish_s: f64,
    /// Wall seconds from the last observation put to the last track seen.
    pub drain_s: f64,
    /// Tracks the fusion center published (seen by the harness's subscriber).
    pub tracks_seen: u64,
    /// Arrival → track published inside the fusion center, p50 and p99 (µs).
    pub latency_us: (f64, f64),
}

impl ThroughputRow {
    /// Offered rate (observations per wall second).
    pub fn offered_per_s(&self) -> f64 {
        self.sent as f64 / self.publish_s.max(1e-9)
    }

    /// Absorbed rate: received observations over the time from the first put to the last
    /// track published (so a backlog the fusion center works off later counts against it).
    pub fn absorbed_per_s(&self) -> f64 {
        self.received as f64 / (self.publish_s + self.drain_s).max(1e-9)
    }

    /// Whether every observation sent was received: nothing lost and nothing shed.
    pub fn lossless(&self) -> bool {
        self.received == self.sent
    }

    /// Observations neither received nor shed: lost on the way, counted by no one else.
    pub fn lost(&self) -> u64 {
        self.sent.saturating_sub(self.received + self.shed)
    }
}

/// Runs one fusion center per speed and offers it the scenario's observations at that speed.
pub fn run_throughput(opts: &ThroughputOptions) -> anyhow::Result<Vec<ThroughputRow>> {
    std::fs::create_dir_all(&opts.out)
        .with_context(|| format!("creating {}", opts.out.display()))?;
    let mut rows = Vec::new();
    for &speed in &opts.speeds {
        anyhow::ensure!(speed > 0.0 && speed.is_finite(), "speeds must be positive");
        rows.push(one_speed(opts, speed)?);
    }
    Ok(rows)
}

fn one_speed(opts: &ThroughputOptions, speed: f64) -> anyhow::Result<ThroughputRow> {
    let port = free_port()?;
    let node = "throughput";
    let summary = opts.out.join(format!("summary-{speed}x.json"));
    let _ = std::fs::remove_file(&summary);
    let mut cmd = Command::new(&opts.fusion_center);
    cmd.arg("run")
        .args(["--listen", &format!("tcp/127.0.0.1:{port}")])
        .arg("--no-multicast-scouting")
        .args(["--node", node, "--exit-when-idle", "2"])
        .arg("--summary-out")
        .arg(&summary)
        .stdout(Stdio::null())
        .stderr(Stdio::inherit());
    if opts.record {
        cmd.arg("--record")
            .arg(opts.out.join(format!("fusion-{speed}x.mcap")));
    }
    let mut child = cmd
        .spawn()
        .with_context(|| format!("starting {}", opts.fusion_center.display()))?;
    let result = offer(opts, speed, port, node, &summary);
    if result.is_err() {
        let _ = child.kill();
    }
    let _ = child.wait();
    let (run_links, publish_s, drain_s, tracks_seen) = result?;
    let status = read_summary(&summary)?;
    let sent = run_links.iter().map(|l| l.sent).sum();
    let received = status.cameras.iter().map(|c| c.received).sum();
    let fused = status.cameras.iter().map(|c| c.fused).sum();
    Ok(ThroughputRow {
        speed,
        sent,
        received,
        shed: status.shed,
        fused,
        publish_s,
        drain_s,
        tracks_seen,
        latency_us: (status.latency_p50_us, status.latency_p99_us),
    })
}

type Offered = (Vec<crate::cameras::LinkReport>, f64, f64, u64);

fn offer(
    opts: &ThroughputOptions,
    speed: f64,
    port: u16,
    node: &str,
    summary: &Path,
) -> anyhow::Result<Offered> {
    let connect = [format!("tcp/127.0.0.1:{port}")];
    // The harness's own view of the published track: count and time of the last one.
    let watcher = ZenohArgs::loopback(&[], &connect).open()?;
    let tracks = Arc::new(AtomicU64::new(0));
    let last_track = Arc::new(Mutex::new(None::<Instant>));
    let (t, l) = (tracks.clone(), last_track.clone());
    let _sub = watcher
        .declare_subscriber(track_key(SITE))
        .callback(move |_| {
            t.fetch_add(1, Ordering::Relaxed);
            if let Ok(mut g) = l.lock() {
                *g = Some(Instant::now());
            }
        })
        .wait()
        .map_err(|e| anyhow::anyhow!("subscribing to the track: {e}"))?;
    let cam_opts = CameraOptions {
        site: SITE.to_string(),
        speed,
        only_camera: None,
        impairment: ImpairmentConfig::default(),
        zenoh: ZenohArgs::loopback(&[], &connect),
        wait_for: vec![node.to_string()],
        record: None,
        skip_s: 0.0,
        resume_with_track: false,
        signing_keys: None,
        block_when_congested: false,
    };
    let pacer = Pacer::new(Stop::new())?;
    let run = run_cameras(&opts.scenario, &cam_opts, &pacer)?;
    let (first, last) = (
        run.first_put.context("nothing was published")?,
        run.last_put.context("nothing was published")?,
    );
    // The fusion center exits 2 s after its last sample and then writes its summary.
    let deadline = Instant::now() + Duration::from_secs(120);
    while !summary.is_file() && Instant::now() < deadline {
        pacer.sleep(Duration::from_millis(50));
    }
    let last_seen = last_track
        .lock()
        .map_err(|_| anyhow::anyhow!("track watcher poisoned"))?
        .unwrap_or(last);
    Ok((
        run.links,
        (last - first).as_secs_f64(),
        last_seen.saturating_duration_since(last).as_secs_f64(),
        tracks.load(Ordering::Relaxed),
    ))
}

fn read_summary(p: &Path) -> anyhow::Result<FusionStatus> {
    // The summary appears once the process has finished writing it.
    let text = std::fs::read_to_string(p)
        .with_context(|| format!("reading the fusion center's summary {}", p.display()))?;
    serde_json::from_str(&text).with_context(|| format!("parsing {}", p.display()))
}

/// The report: one line per speed.
pub fn format_throughput(rows: &[ThroughputRow]) -> String {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "{:>7} {:>9} {:>9} {:>9} {:>9} {:>7} {:>10} {:>10} {:>8} {:>9} {:>9}",
        "speed",
        "sent",
        "received",
        "shed",
        "lost",
        "fused%",
        "offered/s",
        "absorbed/s",
        "drain s",
        "p50 us",
        "p99 us"
    );
    for r in rows {
        let _ = writeln!(
            s,
            "{:>6}x {:>9} {:>9} {:>9} {:>9} {:>6.1}% {:>10.0} {:>10.0} {:>8.3} {:>9.0} {:>9.0}",
            r.speed,
            r.sent,
            r.received,
            r.shed,
            r.lost(),
            100.0 * r.fused as f64 / r.received.max(1) as f64,
            r.offered_per_s(),
            r.absorbed_per_s(),
            r.drain_s,
            r.latency_us.0,
            r.latency_us.1
        );
    }
    s
}
