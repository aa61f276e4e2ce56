//! `sim-net soak`: many virtual cameras through one fusion-center process for a long run, in
//! real time, over Zenoh on loopback — loss beyond what the harness injected, the process's
//! memory over time, and latency. A command that prints a report, not a test of the normal run.

use crate::cameras::{run_cameras, CameraOptions, LinkReport};
use crate::demo::free_port;
use crate::impair::{ImpairmentConfig, LossModel};
use crate::scenario::{CameraConfig, Pointing, Scenario};
use anyhow::Context;
use protocol::keys::track_key;
use protocol::pacing::{Pacer, Stop};
use protocol::status::FusionStatus;
use protocol::transport::ZenohArgs;
use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use zenoh::Wait;

/// Site of the soak's keys.
const SITE: &str = "default";
/// Node name of the fusion center under test.
const NODE: &str = "soak";

/// Options of a soak run.
#[derive(Debug, Clone)]
pub struct SoakOptions {
    /// Base scenario (trajectory, noise, detection chains); its cameras are replaced.
    pub scenario: Scenario,
    /// Virtual cameras.
    pub cameras: usize,
    /// Frame rate of every camera (Hz).
    pub rate_hz: f64,
    /// Length of the run (s, real time).
    pub duration_s: f64,
    /// Bernoulli loss the harness injects on every link (the only loss allowed).
    pub loss: f64,
    /// Record the fusion center's MCAP (as deployed).
    pub record: bool,
    /// Rotate that recording (`fusion-center run --record-rotate`).
    pub record_rotate: Option<fusion_center::record::RotateAt>,
    /// Cameras drop when their Zenoh queue is congested (deployed behaviour) instead of
    /// blocking.
    pub drop_when_congested: bool,
    /// Cap of the TCP buffers on the cameras' link (bytes): the fusion center's receive
    /// buffer and the cameras' send buffer (`so_rcvbuf`, `so_sndbuf` on the endpoints).
    pub socket_buffer: Option<u32>,
    /// Output folder.
    pub out: PathBuf,
    /// The `fusion-center` executable.
    pub fusion_center: PathBuf,
}

/// One memory sample of the fusion-center process.
#[derive(Debug, Clone, Copy)]
pub struct MemorySample {
    /// Seconds since the first observation was published.
    pub t_s: f64,
    /// Resident set size (MiB).
    pub rss_mib: f64,
    /// Peak resident set size so far (MiB).
    pub peak_mib: f64,
}

/// What a soak run measured.
#[derive(Debug, Clone)]
pub struct SoakReport {
    /// Cameras, rate and length.
    pub cameras: usize,
    /// Frame rate (Hz).
    pub rate_hz: f64,
    /// Length (s).
    pub duration_s: f64,
    /// Per-link harness reports (sent, dropped by the harness).
    pub links: Vec<LinkReport>,
    /// The fusion center's final status.
    pub status: FusionStatus,
    /// Memory over the run.
    pub memory: Vec<MemorySample>,
    /// Capture → track received by the harness (ms), p50, p99, max, over every track.
    pub track_latency_ms: (f64, f64, f64),
    /// Tracks the harness received.
    pub tracks: u64,
    /// Whether the cameras dropped when congested.
    pub drop_when_congested: bool,
    /// Largest fusion-center p99 (arrival → published, µs) among its once-a-second statuses.
    pub worst_status_p99_us: f64,
}

/// The soak scenario: the base trajectory watched by `n` fixed cameras on a ring, frames
/// phase-shifted so that no two cameras share a capture time.
pub fn soak_scenario(base: &Scenario, n: usize, rate_hz: f64, duration_s: f64) -> Scenario {
    let mut sc = base.clone();
    sc.duration_s = duration_s;
    sc.name = format!("soak-{n}");
    let template = base
        .cameras
        .iter()
        .find(|c| c.pointing == Pointing::Fixed)
        .cloned();
    sc.cameras = (0..n)
        .map(|k| {
            let a = 2.0 * std::f64::consts::PI * k as f64 / n as f64;
            let (north, east) = (-120.0 * a.cos(), -120.0 * a.sin());
            let mut c: CameraConfig = template.clone().unwrap_or_else(|| base.cameras[0].clone());
            c.id = format!("cam{:03}", k + 1);
            c.position = [north, east, -2.0];
            c.path = Vec::new();
            c.pointing = Pointing::Fixed;
            c.yaw_deg = (-east).atan2(-north).to_degrees();
            c.pitch_deg = 18.0;
            c.fov_x_deg = 80.0;
            c.fov_y_deg = 45.0;
            c.frame_rate_hz = rate_hz;
            c.phase_s = k as f64 / (n as f64 * rate_hz);
            let kf = k as f64;
            c.attitude_error_deg = [0.5 * kf.sin(), 0.4 * kf.cos(), 0.6 * (2.0 * kf).sin()];
            c
        })
        .collect();
    sc
}

fn now_ns() -> i64 {
    protocol::CaptureTime::now().ns()
}

/// `(rss, peak)` of a process from `/proc/<pid>/status`, MiB.
fn memory_of(pid: u32) -> Option<(f64, f64)> {
    let text = std::fs::read_to_string(format!("/proc/{pid}/status")).ok()?;
    let field = |name: &str| {
        text.lines()
            .find(|l| l.starts_with(name))
            .and_then(|l| l.split_whitespace().nth(1))
            .and_then(|v| v.parse::<f64>().ok())
            .map(|kib| kib / 1024.0)
    };
    Some((field("VmRSS:")?, field("VmHWM:")?))
}

/// Runs the soak.
pub fn run_soak(opts: &SoakOptions) -> anyhow::Result<SoakReport> {
    anyhow::ensure!(opts.cameras >= 1, "at least one camera");
    anyhow::ensure!(
        opts.rate_hz > 0.0 && opts.duration_s > 0.0,
        "rate and duration must be > 0"
    );
    std::fs::create_dir_all(&opts.out)
        .with_context(|| format!("creating {}", opts.out.display()))?;
    let sc = soak_scenario(&opts.scenario, opts.cameras, opts.rate_hz, opts.duration_s);
    sc.validate()?;
    let cfg = fusion_center::config::FusionConfig {
        site: SITE.into(),
        filter: {
            // The many-camera deployment's filter: the single adaptive one. The IMM bank
            // triples the dense covariance work that dominates a 510-state update.
            let mut f = fusion_center::FilterConfig {
                max_cameras: opts.cameras,
                ..Default::default()
            };
            f.process.model = fusion_center::config::ManeuverModel::Adaptive;
            f
        },
        ..Default::default()
    };
    let cfg_path = opts.out.join("fusion.toml");
    std::fs::write(&cfg_path, toml::to_string(&cfg)?)
        .with_context(|| format!("writing {}", cfg_path.display()))?;
    let port = free_port()?;
    let summary = opts.out.join("summary.json");
    let _ = std::fs::remove_file(&summary);
    let mut cmd = Command::new(&opts.fusion_center);
    cmd.arg("run")
        .arg("--config")
        .arg(&cfg_path)
        .args([
            "--listen",
            &format!(
                "tcp/127.0.0.1:{port}{}",
                buffer_config(opts.socket_buffer, "so_rcvbuf")
            ),
        ])
        .arg("--no-multicast-scouting")
        .args(["--node", NODE, "--exit-when-idle", "3"])
        .arg("--summary-out")
        .arg(&summary)
        .stdout(Stdio::null())
        .stderr(Stdio::inherit());
    if opts.record {
        cmd.arg("--record").arg(opts.out.join("fusion.mcap"));
        if let Some(at) = &opts.record_rotate {
            cmd.arg("--record-rotate").arg(at.to_string());
        }
    }
    let mut child = cmd
        .spawn()
        .with_context(|| format!("starting {}", opts.fusion_center.display()))?;
    let result = drive(opts, &sc, port, child.id(), &summary);
    if result.is_err() {
        let _ = child.kill();
    }
    let _ = child.wait();
    let (links, memory, latencies, worst_p99) = result?;
    let text = std::fs::read_to_string(&summary)
        .with_context(|| format!("reading the fusion center's summary {}", summary.display()))?;
    let status: FusionStatus = serde_json::from_str(&text)?;
    let mut csv = String::from("t_s,rss_mib,peak_mib\n");
    for m in &memory {
        let _ = writeln!(csv, "{:.1},{:.1},{:.1}", m.t_s, m.rss_mib, m.peak_mib);
    }
    let mem_path = opts.out.join("memory.csv");
    std::fs::write(&mem_path, csv).with_context(|| format!("writing {}", mem_path.display()))?;
    let mut lat = latencies;
    lat.sort_by(f64::total_cmp);
    Ok(SoakReport {
        cameras: opts.cameras,
        rate_hz: opts.rate_hz,
        duration_s: opts.duration_s,
        links,
        status,
        memory,
        track_latency_ms: (
            protocol::stats::quantile(&lat, 0.5).unwrap_or(f64::NAN),
            protocol::stats::quantile(&lat, 0.99).unwrap_or(f64::NAN),
            lat.last().copied().unwrap_or(f64::NAN),
        ),
        tracks: lat.len() as u64,
        drop_when_congested: opts.drop_when_congested,
        worst_status_p99_us: worst_p99,
    })
}

/// The endpoint configuration (`#key=bytes`) that caps a TCP buffer, or nothing.
fn buffer_config(bytes: Option<u32>, key: &str) -> String {
    bytes.map_or_else(String::new, |b| format!("#{key}={b}"))
}

type Driven = (Vec<LinkReport>, Vec<MemorySample>, Vec<f64>, f64);

fn drive(
    opts: &SoakOptions,
    sc: &Scenario,
    port: u16,
    pid: u32,
    summary: &Path,
) -> anyhow::Result<Driven> {
    let connect = [format!("tcp/127.0.0.1:{port}")];
    let watcher = ZenohArgs::loopback(&[], &connect).open()?;
    // (wall time received, capture time) of every track; the capture → track latency follows
    // once the wall time of the first publication is known.
    let received = Arc::new(Mutex::new(Vec::<(i64, i64)>::with_capacity(1 << 20)));
    let l = received.clone();
    let _tracks = watcher
        .declare_subscriber(track_key(SITE))
        .callback(move |s| {
            if let Ok(t) = protocol::wire::decode_track(&s.payload().to_bytes()) {
                if let Ok(mut v) = l.lock() {
                    v.push((now_ns(), t.t_ns));
                }
            }
        })
        .wait()
        .map_err(|e| anyhow::anyhow!("subscribing to the track: {e}"))?;
    let worst = Arc::new(Mutex::new(0.0f64));
    let w = worst.clone();
    let _status = watcher
        .declare_subscriber(protocol::keys::status_key(SITE, NODE))
        .callback(move |s| {
            if let Ok(st) = protocol::wire::decode::<FusionStatus>(&s.payload().to_bytes()) {
                if let Ok(mut g) = w.lock() {
                    *g = g.max(st.latency_p99_us);
                }
            }
        })
        .wait()
        .map_err(|e| anyhow::anyhow!("subscribing to the status: {e}"))?;
    // Memory, sampled once a second by a task on the pacer's runtime while the cameras publish.
    let pacer = Pacer::new(Stop::new())?;
    let (done, started) = (Stop::new(), Instant::now());
    let d = done.clone();
    let sampler = pacer.handle().spawn(async move {
        let mut v = Vec::new();
        let mut tick = tokio::time::interval(Duration::from_secs(1));
        loop {
            tokio::select! {
                _ = d.requested() => break,
                _ = tick.tick() => {
                    if let Some((rss, peak)) = memory_of(pid) {
                        v.push(MemorySample {
                            t_s: started.elapsed().as_secs_f64(),
                            rss_mib: rss,
                            peak_mib: peak,
                        });
                    }
                }
            }
        }
        v
    });
    let impairment = ImpairmentConfig {
        loss: if opts.loss > 0.0 {
            LossModel::Bernoulli { p: opts.loss }
        } else {
            LossModel::None
        },
        ..ImpairmentConfig::default()
    };
    let cam_opts = CameraOptions {
        site: SITE.to_string(),
        speed: 1.0,
        only_camera: None,
        impairment,
        zenoh: ZenohArgs::loopback(
            &[],
            &[format!(
                "{}{}",
                connect[0],
                buffer_config(opts.socket_buffer, "so_sndbuf")
            )],
        ),
        wait_for: vec![NODE.to_string()],
        record: None,
        skip_s: 0.0,
        resume_with_track: false,
        signing_keys: None,
        block_when_congested: !opts.drop_when_congested,
    };
    let run = run_cameras(sc, &cam_opts, &pacer);
    // The fusion center exits 3 s after its last sample and then writes its summary (a file
    // of another process: looked for every 100 ms).
    let deadline = Instant::now() + Duration::from_secs(300);
    while run.is_ok() && !summary.is_file() && Instant::now() < deadline {
        pacer.sleep(Duration::from_millis(100));
    }
    done.request();
    let memory = pacer.handle().block_on(sampler).unwrap_or_default();
    let run = run?;
    // A capture time t is due at the schedule's origin + (t − start)/speed (speed 1, no skip):
    // latency is counted from when the observation was due, so a publisher running late adds
    // to it (counting from the first put instead made a late first put read as negative
    // latency).
    let origin_ns = now_ns() - run.schedule_start.elapsed().as_nanos() as i64;
    let origin_ns = origin_ns - (run.skip_s * 1e9) as i64;
    let lat = received
        .lock()
        .map_err(|_| anyhow::anyhow!("track collector poisoned"))?
        .iter()
        .map(|&(recv, t)| {
            let published = origin_ns + (t - sc.start_time_ns);
            (recv - published) as f64 * 1e-6
        })
        .collect();
    let worst = *worst
        .lock()
        .map_err(|_| anyhow::anyhow!("status watcher poisoned"))?;
    Ok((run.links, memory, lat, worst))
}

/// The report as text.
pub fn format_soak(r: &SoakReport) -> String {
    let mut s = String::new();
    let sent: u64 = r.links.iter().map(|l| l.sent).sum();
    let injected: u64 = r.links.iter().map(|l| l.dropped_total()).sum();
    let delivered: u64 = r.links.iter().map(|l| l.delivered).sum();
    let c = &r.status.cameras;
    let sum = |f: fn(&protocol::status::CameraStatus) -> u64| c.iter().map(f).sum::<u64>();
    let received = sum(|c| c.received);
    let mut rejected: BTreeMap<String, u64> = BTreeMap::new();
    for cam in c {
        for (k, v) in &cam.rejected {
            *rejected.entry(k.clone()).or_default() += v;
        }
    }
    let _ = writeln!(
        s,
        "soak: {} cameras x {} Hz for {:.0} s through one fusion center (cameras {} when congested)",
        r.cameras,
        r.rate_hz,
        r.duration_s,
        if r.drop_when_congested { "drop" } else { "block" }
    );
    let _ = writeln!(s, "  sent                 {sent}");
    let _ = writeln!(s, "  dropped by harness   {injected}");
    let _ = writeln!(s, "  delivered            {delivered}");
    let _ = writeln!(s, "  received             {received}");
    // Shed by the fusion center itself, behind by a full receive queue or by more than its
    // `max_queue_wait_s`: counted, not lost.
    let _ = writeln!(s, "  shed unprocessed     {}", r.status.shed);
    let _ = writeln!(
        s,
        "  lost beyond harness  {}",
        delivered as i64 - received as i64 - r.status.shed as i64
    );
    let _ = writeln!(s, "  fused                {}", sum(|c| c.fused));
    let _ = writeln!(s, "  gated                {}", sum(|c| c.gated));
    let _ = writeln!(s, "  too late             {}", sum(|c| c.too_late));
    let _ = writeln!(s, "  duplicate            {}", sum(|c| c.duplicate));
    let _ = writeln!(s, "  invalid              {}", sum(|c| c.invalid));
    let reasons = if rejected.is_empty() {
        "none".to_string()
    } else {
        rejected
            .iter()
            .map(|(k, v)| format!("{k} {v}"))
            .collect::<Vec<_>>()
            .join(", ")
    };
    let _ = writeln!(s, "  rejected by reason   {reasons}");
    let _ = writeln!(
        s,
        "  identity             received = fused + gated + too late + duplicate + invalid: {}",
        received
            == sum(|c| c.fused)
                + sum(|c| c.gated)
                + sum(|c| c.too_late)
                + sum(|c| c.duplicate)
                + sum(|c| c.invalid)
    );
    let at = |t: f64| {
        r.memory
            .iter()
            .min_by(|a, b| (a.t_s - t).abs().total_cmp(&(b.t_s - t).abs()))
            .copied()
    };
    if let (Some(first), Some(start), Some(end)) = (r.memory.first(), at(30.0), r.memory.last()) {
        let _ = writeln!(
            s,
            "  RSS MiB              {:.1} at {:.0} s, {:.1} at {:.0} s, {:.1} at {:.0} s (end)",
            first.rss_mib, first.t_s, start.rss_mib, start.t_s, end.rss_mib, end.t_s
        );
        let _ = writeln!(
            s,
            "  peak RSS MiB         {:.1} at {:.0} s, {:.1} at the end",
            start.peak_mib, start.t_s, end.peak_mib
        );
    }
    let _ = writeln!(
        s,
        "  capture -> track ms  p50 {:.2}, p99 {:.2}, max {:.1} ({} tracks received)",
        r.track_latency_ms.0, r.track_latency_ms.1, r.track_latency_ms.2, r.tracks
    );
    let _ = writeln!(
        s,
        "  in the fusion center arrival -> published us: p50 {:.0}, p99 {:.0} (last 20 000), worst once-a-second p99 {:.0}",
        r.status.latency_p50_us, r.status.latency_p99_us, r.worst_status_p99_us
    );
    s
}
