//! Virtual cameras over Zenoh: a scenario's simulated observations published by one publisher
//! per camera, paced by the clock (`speed` × real time), through a seeded impairment per link.
//! Every injected event (loss, delay, duplicate, clock fault) is counted and can be recorded.

use crate::impair::{DropReason, Fate, ImpairmentConfig, Link};
use crate::scenario::Scenario;
use crate::simulate::{derive_seed, simulate};
use anyhow::Context as _;
use fusion_center::record::Recorder;
use protocol::keys::obs_key;
use protocol::pacing::{Pacer, Ran};
use protocol::transport::ZenohArgs;
use protocol::wire::encode;
use protocol::CaptureTime;
use std::collections::BTreeMap;
use std::path::PathBuf;
use std::time::{Duration, Instant};
use zenoh::qos::{CongestionControl, Priority};
use zenoh::Wait;

mod ready;
use ready::{wait_for_nodes, NODE_WAIT};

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
    /// Start where the fusion center is instead: once ready to publish, wait for a track on
    /// the site's track topic and begin just after its capture time (a camera restarted
    /// mid-run rejoins the others, whatever its own start-up took). Overrides `skip_s`.
    pub resume_with_track: bool,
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
    /// Observations the camera sent (each once) before the run ended or was stopped.
    pub sent: u64,
    /// Copies actually put on the wire (duplicates included).
    pub delivered: u64,
    /// Observations whose second copy was put on the wire.
    pub duplicated: u64,
    /// Sent observations the harness dropped, per reason.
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
    /// The schedule's origin: when the first planned message (capture time start + skip)
    /// was due; a message of scenario time `t` is due `(t − skip)/speed` later.
    pub schedule_start: Instant,
    /// The scenario time the schedule started at (s; the skip, or the resume point).
    pub skip_s: f64,
    /// When the first observation was put on the wire.
    pub first_put: Option<Instant>,
    /// When the last one was.
    pub last_put: Option<Instant>,
}

/// Publishes the scenario's observations until done or the pacer's stop; returns one report
/// per camera and when publishing began and ended. Every message waits on the pacer's (tokio)
/// timer for its absolute due time, so a late put never shifts the ones after it.
pub fn run_cameras(
    sc: &Scenario,
    opts: &CameraOptions,
    pacer: &Pacer,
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
            .encoding(if signers.contains_key(&c.id) {
                protocol::wire::Payload::SignedObservation.encoding()
            } else {
                protocol::wire::Payload::Observation.encoding()
            })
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
    wait_for_nodes(
        &session,
        &opts.site,
        &opts.wait_for,
        &publishers,
        pacer,
        NODE_WAIT,
    )?;
    // Decide every message's fate (the links' random processes run in capture order), then
    // carry the plan out in time order; what is counted and logged is what was carried out.
    let t0 = CaptureTime(sc.start_time_ns);
    let mut plan = Vec::new();
    for rec in &sim.records {
        let o = &rec.observation;
        let Some(link) = links.get_mut(o.camera.as_str()) else {
            continue;
        };
        let t_send = o.t_capture.seconds_since(t0);
        if t_send < opts.skip_s {
            continue;
        }
        let mut obs = o.clone();
        let skew = link.camera_clock(t_send) - t_send;
        obs.t_capture = obs.t_capture.plus_seconds(skew);
        let fate = match link.transmit(t_send) {
            Fate::Delivered(delays) => {
                let plain = encode(&obs)
                    .with_context(|| format!("encoding observation {} of {}", o.seq.0, o.camera))?;
                let payload = match signers.get(o.camera.as_str()) {
                    Some(s) => s.sign(plain),
                    None => plain,
                };
                Planned::Delivered { delays, payload }
            }
            Fate::Dropped(why) => Planned::Dropped(why),
        };
        plan.push(Message {
            camera: o.camera.as_str().to_string(),
            seq: o.seq.0,
            t_capture_ns: o.t_capture.ns(),
            t_send,
            skew,
            fate,
        });
    }
    let skip_s = if opts.resume_with_track {
        let reached = track_time(&session, &opts.site, pacer)?;
        let skip_s = reached.seconds_since(t0) + RESUME_MARGIN_S;
        plan.retain(|m| m.t_send >= skip_s);
        tracing::info!(
            "resuming {skip_s:.3} s into the scenario, where the fusion center's track is"
        );
        skip_s
    } else {
        opts.skip_s
    };
    let start = Instant::now();
    let speed = opts.speed.max(1e-3);
    let (mut first_put, mut last_put) = (None, None);
    let wait = |t: f64| {
        let due = start + Duration::from_secs_f64(((t - skip_s) / speed).max(0.0));
        pacer.sleep_until(due)
    };
    let put = |camera: &str, payload: Vec<u8>| -> anyhow::Result<()> {
        if let Some(p) = publishers.get(camera) {
            p.put(payload)
                .wait()
                .map_err(|e| anyhow::anyhow!("publishing for {camera}: {e}"))?;
            let now = Instant::now();
            first_put.get_or_insert(now);
            last_put = Some(now);
        }
        Ok(())
    };
    let log = |t: u64, event: &serde_json::Value| -> anyhow::Result<()> {
        if let Some(r) = recorder.as_mut() {
            r.impairment(t, event)?;
        }
        Ok(())
    };
    execute(plan, &mut reports, wait, put, log)?;
    if let Some(r) = recorder {
        r.finish()?;
    }
    Ok(CamerasRun {
        schedule_start: start,
        skip_s,
        links: reports.into_values().collect(),
        first_put,
        last_put,
    })
}

/// How far past the fusion center's track time a resuming camera starts (s): ahead of the
/// other cameras by this much at most, well inside the reorder horizon.
const RESUME_MARGIN_S: f64 = 0.2;

/// Longest wait for the track a resuming camera starts from.
const RESUME_WAIT: Duration = Duration::from_secs(30);

/// The capture time of the next track published on `site`'s track topic.
fn track_time(session: &zenoh::Session, site: &str, pacer: &Pacer) -> anyhow::Result<CaptureTime> {
    let subscriber = session
        .declare_subscriber(protocol::keys::track_key(site))
        .wait()
        .map_err(|e| anyhow::anyhow!("subscribing to the track of site {site}: {e}"))?;
    let first_track = async {
        loop {
            let sample = subscriber
                .recv_async()
                .await
                .map_err(|e| anyhow::anyhow!("receiving the track of site {site}: {e}"))?;
            match protocol::wire::decode_track(&sample.payload().to_bytes()) {
                Ok(track) => return Ok(CaptureTime(track.t_ns)),
                Err(e) => tracing::warn!("a track sample that does not decode: {e}"),
            }
        }
    };
    match pacer.run_for(RESUME_WAIT, first_track) {
        Ran::Stopped => anyhow::bail!("stopped while waiting for a track to resume from"),
        Ran::Done(reached) => reached,
        Ran::TimedOut => anyhow::bail!(
            "no track on {} within {} s to resume from",
            protocol::keys::track_key(site),
            RESUME_WAIT.as_secs()
        ),
    }
}

/// What the impairment decided for one observation.
#[derive(Debug, Clone, PartialEq)]
enum Planned {
    /// Put on the wire once per delay (s after sending); the payload as sent.
    Delivered {
        /// Arrival delays of the copies (a duplicate gives two).
        delays: Vec<f64>,
        /// The encoded (and signed) observation, camera clock fault applied.
        payload: Vec<u8>,
    },
    /// Dropped when sent.
    Dropped(DropReason),
}

/// One observation of the plan.
#[derive(Debug, Clone, PartialEq)]
struct Message {
    camera: String,
    seq: u64,
    t_capture_ns: i64,
    /// When the camera sends it (scenario s).
    t_send: f64,
    /// Camera clock error applied to its capture time (s).
    skew: f64,
    fate: Planned,
}

/// Carries out `plan` in time order: at each message's send time it is counted as sent (and,
/// if dropped, as dropped, with its impairment event); at each copy's arrival time the copy is
/// put on the wire (`put`), counted as delivered (the second copy also as a duplicate) and its
/// event logged (`log`, log time = capture time). `wait(t)` blocks until scenario time `t` and
/// returns false once the run is stopped: nothing due from then on is counted or logged, so
/// the reports and the log hold exactly what happened.
fn execute(
    plan: Vec<Message>,
    reports: &mut BTreeMap<String, LinkReport>,
    mut wait: impl FnMut(f64) -> bool,
    mut put: impl FnMut(&str, Vec<u8>) -> anyhow::Result<()>,
    mut log: impl FnMut(u64, &serde_json::Value) -> anyhow::Result<()>,
) -> anyhow::Result<()> {
    // (time, message, copy): `None` is the send, `Some(k)` the k-th copy's arrival. Sends come
    // first at equal times (a stable sort keeps this order), so a copy never precedes its send.
    let mut steps: Vec<(f64, usize, Option<usize>)> = Vec::new();
    for (i, m) in plan.iter().enumerate() {
        steps.push((m.t_send, i, None));
        if let Planned::Delivered { delays, .. } = &m.fate {
            steps.extend(
                delays
                    .iter()
                    .enumerate()
                    .map(|(k, d)| (m.t_send + d, i, Some(k))),
            );
        }
    }
    steps.sort_by(|a, b| a.0.total_cmp(&b.0));
    for (t, i, copy) in steps {
        if !wait(t) {
            break;
        }
        let m = &plan[i];
        let Some(report) = reports.get_mut(&m.camera) else {
            continue;
        };
        let log_time = m.t_capture_ns.max(0) as u64;
        match (&m.fate, copy) {
            (Planned::Dropped(why), None) => {
                report.sent += 1;
                *report.dropped.entry(reason(*why).to_string()).or_default() += 1;
                let event = serde_json::json!({"camera": m.camera, "seq": m.seq, "t_capture_ns": m.t_capture_ns, "dropped": reason(*why)});
                log(log_time, &event)?;
            }
            (Planned::Delivered { .. }, None) => report.sent += 1,
            (Planned::Delivered { delays, payload }, Some(k)) => {
                put(&m.camera, payload.clone())?;
                report.delivered += 1;
                if k == 1 {
                    report.duplicated += 1;
                }
                let event = serde_json::json!({"camera": m.camera, "seq": m.seq, "t_capture_ns": m.t_capture_ns, "copy": k, "delay_s": delays[k], "clock_skew_s": m.skew});
                log(log_time, &event)?;
            }
            (Planned::Dropped(_), Some(_)) => {}
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn short_scenario() -> Scenario {
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("scenarios/default.toml");
        let mut sc = Scenario::load(&path).unwrap();
        sc.duration_s = 3.0;
        sc.warmup_s = 0.0;
        sc
    }

    fn message(t_send: f64, seq: u64, fate: Planned) -> Message {
        Message {
            camera: "cam1".into(),
            seq,
            t_capture_ns: 1_000 + seq as i64,
            t_send,
            skew: 0.0,
            fate,
        }
    }

    /// Runs a three-message plan (a duplicated one, a dropped one, a plain one) stopped once
    /// scenario time passes `stop_after`; returns the report, the copies put and the log.
    fn run_until(stop_after: f64) -> (LinkReport, Vec<Vec<u8>>, Vec<serde_json::Value>) {
        let plan = vec![
            message(
                0.0,
                0,
                Planned::Delivered {
                    delays: vec![0.01, 0.05],
                    payload: vec![0],
                },
            ),
            message(0.1, 1, Planned::Dropped(DropReason::Loss)),
            message(
                0.2,
                2,
                Planned::Delivered {
                    delays: vec![0.01],
                    payload: vec![2],
                },
            ),
        ];
        let mut reports = BTreeMap::from([(
            "cam1".to_string(),
            LinkReport {
                camera: "cam1".into(),
                ..Default::default()
            },
        )]);
        let (mut puts, mut events) = (Vec::new(), Vec::new());
        execute(
            plan,
            &mut reports,
            |t| t <= stop_after,
            |_, p| {
                puts.push(p);
                Ok(())
            },
            |_, e| {
                events.push(e.clone());
                Ok(())
            },
        )
        .unwrap();
        (reports.remove("cam1").unwrap(), puts, events)
    }

    /// Issue 13: the counts and the impairment log are what was carried out before the stop.
    #[test]
    fn counts_and_log_are_what_was_published_before_the_stop() {
        let (r, puts, events) = run_until(0.03);
        assert_eq!(
            (r.sent, r.delivered, r.duplicated, r.dropped_total()),
            (1, 1, 0, 0)
        );
        assert_eq!(puts, vec![vec![0]]);
        assert_eq!(events.len(), 1);
        assert_eq!(
            (events[0]["seq"].as_u64(), events[0]["copy"].as_u64()),
            (Some(0), Some(0))
        );

        let (r, puts, events) = run_until(0.15);
        assert_eq!(
            (r.sent, r.delivered, r.duplicated, r.dropped_total()),
            (2, 2, 1, 1)
        );
        assert_eq!(puts, vec![vec![0], vec![0]]);
        assert_eq!(events.len(), 3, "two copies and one drop: {events:?}");
        assert_eq!(events[2]["dropped"], "loss");

        let (r, puts, events) = run_until(f64::INFINITY);
        assert_eq!(
            (r.sent, r.delivered, r.duplicated, r.dropped_total()),
            (3, 3, 1, 1)
        );
        assert_eq!(puts.len(), 3);
        assert_eq!(events.len(), 4);
        let copies = events.iter().filter(|e| e.get("copy").is_some()).count() as u64;
        assert_eq!(copies, r.delivered, "one event per copy put on the wire");
    }

    /// Issue 13: a run stopped before anything was published reports nothing sent and logs
    /// no impairment (it reported every planned message and logged every planned event).
    #[test]
    fn a_run_stopped_before_publishing_reports_and_logs_nothing() {
        let sc = short_scenario();
        let dir = std::env::temp_dir().join(format!("tf-cams-stop-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let record = dir.join("harness.mcap");
        let opts = CameraOptions {
            site: "default".into(),
            speed: 1.0,
            only_camera: None,
            impairment: ImpairmentConfig::demo_profile(),
            zenoh: ZenohArgs::loopback(&[], &[]),
            wait_for: Vec::new(),
            record: Some(record.clone()),
            skip_s: 0.0,
            resume_with_track: false,
            signing_keys: None,
            block_when_congested: false,
        };
        let pacer = Pacer::new(protocol::pacing::Stop::requested_now()).unwrap();
        let run = run_cameras(&sc, &opts, &pacer).unwrap();
        assert_eq!(run.links.len(), sc.cameras.len());
        for l in &run.links {
            assert_eq!((l.sent, l.delivered, l.duplicated), (0, 0, 0), "{l:?}");
            assert_eq!(l.dropped_total(), 0, "{l:?}");
        }
        assert!(run.first_put.is_none());
        let rec = fusion_center::record::read_recording(&record).unwrap();
        assert_eq!(
            rec.counts.get(fusion_center::record::TOPIC_IMPAIRMENT),
            None,
            "{:?}",
            rec.counts
        );
        let _ = std::fs::remove_dir_all(&dir);
    }
}
