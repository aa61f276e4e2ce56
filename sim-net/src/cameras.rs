//! Virtual cameras over Zenoh: a scenario's simulated observations published by one publisher
//! per camera, paced by the clock (`speed` × real time), through a seeded impairment per link.
//! Every injected event (loss, delay, duplicate, clock fault) is counted and can be recorded.

use crate::impair::{DropReason, Fate, ImpairmentConfig, Link};
use crate::scenario::Scenario;
use crate::simulate::{derive_seed, simulate};
use fusion_center::record::Recorder;
use protocol::keys::{obs_key, status_key};
use protocol::transport::ZenohArgs;
use protocol::wire::encode;
use protocol::CaptureTime;
use std::collections::BTreeMap;
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};
use zenoh::qos::{CongestionControl, Priority};
use zenoh::Wait;

/// How to run the virtual cameras.
#[derive(Debug, Clone)]
pub struct CameraOptions {
    /// Site (key segment).
    pub site: String,
    /// Playback speed (1 = real time).
    pub speed: f64,
    /// Only this camera (separate processes per camera), or all.
    pub only_camera: Option<String>,
    /// Impairment of every link (seeded per camera).
    pub impairment: ImpairmentConfig,
    /// Zenoh settings.
    pub zenoh: ZenohArgs,
    /// Fusion-center nodes whose status must be seen before publishing starts.
    pub wait_for: Vec<String>,
    /// Harness MCAP of injected events.
    pub record: Option<PathBuf>,
    /// Start this many seconds into the scenario (a camera restarted mid-run resumes there).
    pub skip_s: f64,
    /// Folder of `<camera>.key` files: sign each camera's observations with its key.
    pub signing_keys: Option<PathBuf>,
    /// Block instead of dropping when the local Zenoh queue is congested. Cameras drop (the
    /// deployed behaviour, DESIGN.md); the soak blocks, so that what it counts as lost is lost
    /// on the way to or inside the fusion center, not by a publisher starved of CPU on the
    /// same machine.
    pub block_when_congested: bool,
}

/// What one link did.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct LinkReport {
    /// Camera id.
    pub camera: String,
    /// Observations the camera produced (each sent once).
    pub sent: u64,
    /// Copies put on the wire (duplicates included).
    pub delivered: u64,
    /// Duplicated observations.
    pub duplicated: u64,
    /// Dropped by the harness, per reason.
    pub dropped: BTreeMap<String, u64>,
}

impl LinkReport {
    /// Observations dropped by the harness, all reasons.
    pub fn dropped_total(&self) -> u64 {
        self.dropped.values().sum()
    }
}

fn reason(r: DropReason) -> &'static str {
    match r {
        DropReason::Loss => "loss",
        DropReason::Outage => "outage",
        DropReason::RateLimit => "rate_limit",
    }
}

/// What a run of the virtual cameras did.
#[derive(Debug, Clone)]
pub struct CamerasRun {
    /// One report per camera link.
    pub links: Vec<LinkReport>,
    /// When the first observation was put on the wire.
    pub first_put: Option<Instant>,
    /// When the last one was.
    pub last_put: Option<Instant>,
}

/// Publishes the scenario's observations until done or `stop`; returns one report per camera
/// and when publishing began and ended.
pub fn run_cameras(
    sc: &Scenario,
    opts: &CameraOptions,
    stop: Arc<AtomicBool>,
) -> anyhow::Result<CamerasRun> {
    let sim = simulate(sc, |_| {});
    let session = opts.zenoh.open()?;
    let mut recorder = opts.record.as_deref().map(Recorder::create).transpose()?;
    let cameras: Vec<&crate::scenario::CameraConfig> = sc
        .cameras
        .iter()
        .filter(|c| opts.only_camera.as_ref().is_none_or(|id| &c.id == id))
        .collect();
    anyhow::ensure!(
        !cameras.is_empty(),
        "no camera `{}` in the scenario",
        opts.only_camera.clone().unwrap_or_default()
    );
    let mut signers = BTreeMap::new();
    if let Some(dir) = &opts.signing_keys {
        for c in &cameras {
            let path = dir.join(format!("{}.key", c.id));
            signers.insert(c.id.clone(), protocol::signing::CameraSigner::load(&path)?);
        }
    }
    let mut publishers = BTreeMap::new();
    let mut links = BTreeMap::new();
    let mut reports = BTreeMap::new();
    for (i, c) in sc.cameras.iter().enumerate() {
        if !cameras.iter().any(|k| k.id == c.id) {
            continue;
        }
        let publisher = session
            .declare_publisher(obs_key(&opts.site, &c.id))
            .congestion_control(if opts.block_when_congested {
                CongestionControl::Block
            } else {
                CongestionControl::Drop
            })
            .priority(Priority::RealTime)
            .express(true)
            .wait()
            .map_err(|e| anyhow::anyhow!("declaring the publisher of {}: {e}", c.id))?;
        publishers.insert(c.id.clone(), publisher);
        links.insert(
            c.id.clone(),
            Link::new(&opts.impairment, derive_seed(sc.seed, 1000 + i as u64))?,
        );
        reports.insert(
            c.id.clone(),
            LinkReport {
                camera: c.id.clone(),
                ..Default::default()
            },
        );
    }
    wait_for_nodes(&session, &opts.site, &opts.wait_for, &stop)?;
    // Schedule every delivery in capture-time seconds since the start.
    let t0 = CaptureTime(sc.start_time_ns);
    let mut events: Vec<(f64, String, Vec<u8>)> = Vec::new();
    for rec in &sim.records {
        let o = &rec.observation;
        let (Some(link), Some(report)) = (
            links.get_mut(o.camera.as_str()),
            reports.get_mut(o.camera.as_str()),
        ) else {
            continue;
        };
        let t_send = o.t_capture.seconds_since(t0);
        if t_send < opts.skip_s {
            continue;
        }
        report.sent += 1;
        let mut obs = o.clone();
        let skew = link.camera_clock(t_send) - t_send;
        obs.t_capture = obs.t_capture.plus_seconds(skew);
        match link.transmit(t_send) {
            Fate::Delivered(delays) => {
                if delays.len() > 1 {
                    report.duplicated += 1;
                }
                let payload = match signers.get(o.camera.as_str()) {
                    Some(s) => s.sign(encode(&obs)),
                    None => encode(&obs),
                };
                for d in &delays {
                    report.delivered += 1;
                    events.push((t_send + d, o.camera.as_str().to_string(), payload.clone()));
                }
                if let Some(r) = recorder.as_mut() {
                    let event = serde_json::json!({"camera": o.camera.as_str(), "seq": o.seq.0, "t_capture_ns": o.t_capture.ns(), "delays_s": delays, "clock_skew_s": skew});
                    r.impairment(o.t_capture.ns().max(0) as u64, &event)?;
                }
            }
            Fate::Dropped(why) => {
                *report.dropped.entry(reason(why).to_string()).or_default() += 1;
                if let Some(r) = recorder.as_mut() {
                    let event = serde_json::json!({"camera": o.camera.as_str(), "seq": o.seq.0, "t_capture_ns": o.t_capture.ns(), "dropped": reason(why)});
                    r.impairment(o.t_capture.ns().max(0) as u64, &event)?;
                }
            }
        }
    }
    events.sort_by(|a, b| a.0.total_cmp(&b.0));
    let start = Instant::now();
    let speed = opts.speed.max(1e-3);
    let (mut first_put, mut last_put) = (None, None);
    for (t, camera, payload) in events {
        if stop.load(Ordering::Relaxed) {
            break;
        }
        let due = Duration::from_secs_f64(((t - opts.skip_s) / speed).max(0.0));
        if let Some(wait) = due.checked_sub(start.elapsed()) {
            std::thread::sleep(wait);
        }
        if let Some(p) = publishers.get(&camera) {
            p.put(payload)
                .wait()
                .map_err(|e| anyhow::anyhow!("publishing for {camera}: {e}"))?;
            let now = Instant::now();
            first_put.get_or_insert(now);
            last_put = Some(now);
        }
    }
    if let Some(r) = recorder {
        r.finish()?;
    }
    Ok(CamerasRun {
        links: reports.into_values().collect(),
        first_put,
        last_put,
    })
}

/// Waits until every named fusion-center node has published a status (its subscription is
/// then routed to us too), for at most 20 s.
fn wait_for_nodes(
    session: &zenoh::Session,
    site: &str,
    nodes: &[String],
    stop: &AtomicBool,
) -> anyhow::Result<()> {
    if nodes.is_empty() {
        return Ok(());
    }
    let sub = session
        .declare_subscriber(format!("tiltfuse/{site}/status/**"))
        .wait()
        .map_err(|e| anyhow::anyhow!("subscribing to status: {e}"))?;
    let mut seen: Vec<String> = Vec::new();
    let deadline = Instant::now() + Duration::from_secs(20);
    while seen.len() < nodes.len() {
        anyhow::ensure!(!stop.load(Ordering::Relaxed), "stopped");
        anyhow::ensure!(
            Instant::now() < deadline,
            "no status from fusion nodes {nodes:?} within 20 s (seen {seen:?})"
        );
        if let Ok(Some(s)) = sub.recv_timeout(Duration::from_millis(100)) {
            let key = s.key_expr().as_str().to_string();
            for n in nodes {
                if key == status_key(site, n) && !seen.contains(n) {
                    seen.push(n.clone());
                }
            }
        }
    }
    // Routes of the subscriptions settle shortly after the first status.
    std::thread::sleep(Duration::from_millis(300));
    Ok(())
}
