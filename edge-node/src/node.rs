//! The edge node's run loop: grab → capture time → pose → detect → measure → publish, with a
//! status once a second. Recorded sources (files, image sequences) are processed frame by
//! frame; a live source is grabbed on its own thread and the newest frame wins, so frames are
//! dropped (counted) rather than queued when detection is slower than the camera.

use crate::camera::CameraGeometry;
use crate::config::{DetectorConfig, EdgeConfig, ExtrinsicsConfig, SourceConfig};
use crate::measure::Measurer;
use crate::motion::MotionDetector;
use crate::obb::{corners, Obb};
use crate::pose::PoseSource;
use crate::yolo::{StageTimes, YoloDetector};
use anyhow::Context as _;
use opencv::core::{Mat, Point, Scalar, Size};
use opencv::imgproc;
use opencv::prelude::*;
use opencv::videoio::{self, VideoCapture, VideoWriter};
use protocol::files::{CsvWriter, ObservationRecord};
use protocol::keys::{edge_node_name, obs_key, pose_key, status_key};
use protocol::observation::MAX_DETECTIONS;
use protocol::pose::PoseSample;
use protocol::status::EdgeStatus;
use protocol::transport::ZenohArgs;
use protocol::wire::{decode, encode};
use protocol::{CameraId, CaptureTime, Observation, Seq};
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::{Duration, Instant};
use zenoh::qos::{CongestionControl, Priority};
use zenoh::Wait;

/// How to run the node.
#[derive(Debug, Clone)]
pub struct NodeOptions {
    /// The resolved configuration.
    pub config: EdgeConfig,
    /// Zenoh settings (config file merged with the command line).
    pub zenoh: ZenohArgs,
    /// Print observations as JSON lines instead of publishing them.
    pub dry_run: bool,
    /// Write an annotated video here.
    pub annotate: Option<PathBuf>,
    /// Also write the observations to this CSV.
    pub observations_out: Option<PathBuf>,
    /// Stop after this many frames.
    pub max_frames: Option<u64>,
}

/// How long a recorded source waits for a mobile camera's pose stream to reach a frame.
const POSE_WAIT: Duration = Duration::from_secs(2);

/// Wall-clock now (ns since the Unix epoch).
fn now_ns() -> i64 {
    protocol::CaptureTime::now().ns()
}

enum Detector {
    Yolo(Box<YoloDetector>),
    Motion(Box<MotionDetector>),
}

impl Detector {
    fn from_config(cfg: &DetectorConfig) -> anyhow::Result<Self> {
        Ok(match cfg {
            DetectorConfig::Yolo {
                model,
                onnxruntime,
                score_threshold,
                iou_threshold,
                max_detections,
                threads,
            } => Detector::Yolo(Box::new(YoloDetector::new(
                model,
                onnxruntime.as_deref(),
                *threads,
                *score_threshold,
                *iou_threshold,
                (*max_detections).min(MAX_DETECTIONS),
            )?)),
            DetectorConfig::Motion(m) => Detector::Motion(Box::new(MotionDetector::new(m)?)),
        })
    }

    fn detect(&mut self, frame: &Mat) -> anyhow::Result<Vec<Obb>> {
        match self {
            Detector::Yolo(y) => y.detect(frame),
            Detector::Motion(m) => Ok(m.detect(frame)?.into_iter().map(|b| b.obb).collect()),
        }
    }

    fn times(&self) -> Option<StageTimes> {
        match self {
            Detector::Yolo(y) => Some(y.times),
            Detector::Motion(_) => None,
        }
    }
}

/// Opens the configured source.
pub fn open_source(src: &SourceConfig) -> anyhow::Result<VideoCapture> {
    let (cap, what) = match src {
        SourceConfig::File { path, .. } => {
            anyhow::ensure!(
                path.is_file(),
                "video file {} does not exist",
                path.display()
            );
            let name = path.display().to_string();
            (
                VideoCapture::from_file(&name, videoio::CAP_ANY)
                    .with_context(|| format!("opening video {name}"))?,
                name,
            )
        }
        SourceConfig::Images { pattern, .. } => (
            VideoCapture::from_file(pattern, videoio::CAP_IMAGES)
                .with_context(|| format!("opening image sequence {pattern}"))?,
            pattern.clone(),
        ),
        SourceConfig::Url { url } => (
            VideoCapture::from_file(url, videoio::CAP_ANY)
                .with_context(|| format!("opening stream {url}"))?,
            url.clone(),
        ),
        SourceConfig::Device {
            index,
            width,
            height,
            fps,
        } => {
            let mut cap = VideoCapture::new(*index, videoio::CAP_V4L2)
                .with_context(|| format!("opening /dev/video{index}"))?;
            if let Some(w) = width {
                cap.set(videoio::CAP_PROP_FRAME_WIDTH, f64::from(*w))?;
            }
            if let Some(h) = height {
                cap.set(videoio::CAP_PROP_FRAME_HEIGHT, f64::from(*h))?;
            }
            if let Some(f) = fps {
                cap.set(videoio::CAP_PROP_FPS, *f)?;
            }
            (cap, format!("/dev/video{index}"))
        }
    };
    anyhow::ensure!(
        cap.is_opened().unwrap_or(false),
        "could not open {what} (unreadable or unsupported)"
    );
    Ok(cap)
}

/// Capture times of a recorded source: frame k at `start + k/fps`.
struct RecordedClock {
    start_ns: i64,
    fps: f64,
}

impl RecordedClock {
    fn new(src: &SourceConfig, cap: &VideoCapture) -> Option<Self> {
        let (start, fps) = match src {
            SourceConfig::File { start_ns, fps, .. } => (*start_ns, *fps),
            SourceConfig::Images { start_ns, fps, .. } => (*start_ns, Some(*fps)),
            _ => return None,
        };
        let fps = fps
            .or_else(|| cap.get(videoio::CAP_PROP_FPS).ok())
            .filter(|f| f.is_finite() && *f > 0.0)
            .unwrap_or(30.0);
        Some(Self {
            start_ns: start.unwrap_or_else(now_ns),
            fps,
        })
    }
    fn at(&self, k: u64) -> i64 {
        self.start_ns + (k as f64 * 1e9 / self.fps).round() as i64
    }
}

/// The newest grabbed frame of a live source.
#[derive(Default)]
struct Mailbox {
    frame: Option<(Mat, i64)>,
    grabbed: u64,
    dropped: u64,
    read_errors: u64,
    alive: bool,
    last_error: Option<String>,
}

/// Locks the pose source. A lock poisoned by a thread that panicked while holding it (the pose
/// subscriber's callback) is recovered, never read as "no pose" for ever: the poses are used
/// as that thread left them, the poison is cleared, and the recovery is logged and counted in
/// `recovered`.
fn lock_recovering<'a, T>(m: &'a Mutex<T>, what: &str, recovered: &AtomicU64) -> MutexGuard<'a, T> {
    match m.lock() {
        Ok(g) => g,
        Err(poisoned) => {
            let n = recovered.fetch_add(1, Ordering::Relaxed) + 1;
            tracing::error!(
                count = n,
                "{what}: a thread panicked while holding it; continuing with its data"
            );
            let g = poisoned.into_inner();
            m.clear_poison();
            g
        }
    }
}

/// The newest frame of a live source, with the grabber's counters copied into `status`. The
/// grabber thread panicking (with or without the mailbox locked) is an error, not "no frame"
/// for ever.
fn next_frame(
    mailbox: &Mutex<Mailbox>,
    grabber_finished: bool,
    status: &mut EdgeStatus,
) -> anyhow::Result<Option<(Mat, i64)>> {
    let mut m = mailbox.lock().map_err(|_| {
        anyhow::anyhow!("the frame grabber thread panicked while holding the frame mailbox")
    })?;
    status.frames_grabbed = m.grabbed;
    status.frames_dropped = m.dropped;
    status.read_errors = m.read_errors;
    status.source_alive = m.alive;
    if m.last_error.is_some() {
        status.last_error = m.last_error.clone();
    }
    let frame = m.frame.take();
    anyhow::ensure!(
        frame.is_some() || !grabber_finished,
        "the frame grabber thread stopped (it panicked)"
    );
    Ok(frame)
}

fn spawn_grabber(
    mut cap: VideoCapture,
    src: SourceConfig,
    mailbox: Arc<Mutex<Mailbox>>,
    stop: Arc<AtomicBool>,
) -> std::thread::JoinHandle<()> {
    std::thread::spawn(move || {
        let mut frame = Mat::default();
        while !stop.load(Ordering::Relaxed) {
            let ok = cap.read(&mut frame).unwrap_or(false) && !frame.empty();
            let t = now_ns();
            let Ok(mut m) = mailbox.lock() else { return };
            if ok {
                m.grabbed += 1;
                m.alive = true;
                if m.frame.replace((frame.clone(), t)).is_some() {
                    m.dropped += 1;
                }
                continue;
            }
            m.read_errors += 1;
            m.alive = false;
            m.last_error = Some("the source stopped delivering frames; reopening".into());
            drop(m);
            std::thread::sleep(Duration::from_secs(1));
            if let Ok(c) = open_source(&src) {
                cap = c;
            }
        }
    })
}

fn observation(
    cfg: &EdgeConfig,
    seq: u64,
    t_ns: i64,
    pose: &protocol::geometry::CameraPose,
    detections: Vec<protocol::Detection>,
) -> Observation {
    let q = pose.world_from_cam;
    Observation {
        camera: CameraId::new(&cfg.camera),
        seq: Seq(seq),
        t_capture: CaptureTime(t_ns),
        cam_position: [pose.position.x, pose.position.y, pose.position.z],
        world_from_cam: [q.w, q.i, q.j, q.k],
        detections,
    }
}

/// Draws an oriented box's outline (annotated videos, label previews, contact sheets).
pub fn draw_obb(frame: &mut Mat, b: &Obb, colour: Scalar, thickness: i32) -> opencv::Result<()> {
    let c = corners(b);
    for k in 0..4 {
        let (a, z) = (c[k], c[(k + 1) % 4]);
        imgproc::line(
            frame,
            Point::new(a.0.round() as i32, a.1.round() as i32),
            Point::new(z.0.round() as i32, z.1.round() as i32),
            colour,
            thickness,
            imgproc::LINE_AA,
            0,
        )?;
    }
    Ok(())
}

/// An error unless `frame` has the size (`width`, `height`) the camera model was made for.
fn check_frame_size(frame: &Mat, model: (u32, u32), camera: &str) -> anyhow::Result<()> {
    let got = (frame.cols(), frame.rows());
    let matches = u32::try_from(got.0).is_ok_and(|w| w == model.0)
        && u32::try_from(got.1).is_ok_and(|h| h == model.1);
    anyhow::ensure!(
        matches,
        "camera {camera}: the source delivers {}x{} frames but the camera model (`[model]` \
         width/height or the calibration file) is for {}x{}: the bearings would be wrong; \
         set the source's resolution or calibrate at this one",
        got.0,
        got.1,
        model.0,
        model.1
    );
    Ok(())
}

fn draw(frame: &mut Mat, boxes: &[Obb]) -> anyhow::Result<()> {
    for b in boxes {
        draw_obb(frame, b, Scalar::new(0.0, 0.0, 255.0, 0.0), 1)?;
        imgproc::put_text(
            frame,
            &format!("{:.2}", b.score),
            Point::new(b.cx as i32 + 6, b.cy as i32 - 6),
            imgproc::FONT_HERSHEY_SIMPLEX,
            0.35,
            Scalar::new(0.0, 0.0, 255.0, 0.0),
            1,
            imgproc::LINE_AA,
            false,
        )?;
    }
    Ok(())
}

/// Runs until the source ends (recorded), `max_frames`, or `stop`; returns the last status.
pub fn run(opts: &NodeOptions, stop: Arc<AtomicBool>) -> anyhow::Result<EdgeStatus> {
    let cfg = &opts.config;
    let geometry = CameraGeometry::from_config(&cfg.model)?;
    let measurer = Measurer::new(geometry, &cfg.tilt, &cfg.range, &cfg.measurement);
    let poses = Arc::new(Mutex::new(PoseSource::from_config(&cfg.extrinsics)?));
    let mut detector = Detector::from_config(&cfg.detector)?;
    let signer = cfg
        .signing_key
        .as_deref()
        .map(protocol::signing::CameraSigner::load)
        .transpose()?;
    let cap = open_source(&cfg.source)?;
    let mobile = matches!(cfg.extrinsics, ExtrinsicsConfig::Mobile { .. });
    let session = if !opts.dry_run || mobile {
        Some(opts.zenoh.open()?)
    } else {
        None
    };
    let poses_rejected = Arc::new(AtomicU64::new(0));
    // Times the pose lock was found poisoned and recovered (logged each time).
    let poses_recovered = Arc::new(AtomicU64::new(0));
    let mut recoveries_reported = 0u64;
    let mut encode_failures = 0u64;
    let _pose_sub = match (&session, mobile) {
        (Some(s), true) => {
            let (p, rejected, recovered) = (
                poses.clone(),
                poses_rejected.clone(),
                poses_recovered.clone(),
            );
            Some(
                s.declare_subscriber(pose_key(&cfg.site, &cfg.camera))
                    .callback(move |sample| {
                        let bytes = sample.payload().to_bytes();
                        let accepted = decode::<PoseSample>(&bytes)
                            .ok()
                            .filter(|s| s.validate().is_ok())
                            .is_some_and(|s| {
                                match &mut *lock_recovering(&p, "the pose source", &recovered) {
                                    PoseSource::Mobile(m) => m.push(&s),
                                    _ => false,
                                }
                            });
                        if !accepted {
                            rejected.fetch_add(1, Ordering::Relaxed);
                        }
                    })
                    .wait()
                    .map_err(|e| anyhow::anyhow!("subscribing to poses: {e}"))?,
            )
        }
        _ => None,
    };
    let publishers = match &session {
        Some(s) if !opts.dry_run => Some((
            s.declare_publisher(obs_key(&cfg.site, &cfg.camera))
                .encoding(if signer.is_some() {
                    protocol::wire::Payload::SignedObservation.encoding()
                } else {
                    protocol::wire::Payload::Observation.encoding()
                })
                .congestion_control(CongestionControl::Drop)
                .priority(Priority::RealTime)
                .express(true)
                .wait()
                .map_err(|e| anyhow::anyhow!("declaring the observation publisher: {e}"))?,
            s.declare_publisher(status_key(&cfg.site, &edge_node_name(&cfg.camera)))
                .encoding(protocol::wire::Payload::EdgeStatus.encoding())
                .congestion_control(CongestionControl::Drop)
                .priority(Priority::DataLow)
                .wait()
                .map_err(|e| anyhow::anyhow!("declaring the status publisher: {e}"))?,
        )),
        _ => None,
    };
    let mut csv = opts
        .observations_out
        .as_deref()
        .map(CsvWriter::observations)
        .transpose()?;
    let recorded = RecordedClock::new(&cfg.source, &cap);
    let mailbox = Arc::new(Mutex::new(Mailbox::default()));
    let mut cap = Some(cap);
    let grabber = if recorded.is_none() {
        cap.take()
            .map(|c| spawn_grabber(c, cfg.source.clone(), mailbox.clone(), stop.clone()))
    } else {
        None
    };
    let mut writer: Option<VideoWriter> = None;
    let mut status = EdgeStatus {
        camera: cfg.camera.clone(),
        source_alive: true,
        ..Default::default()
    };
    let mut period = StatusPeriod::new();
    let mut frame = Mat::default();
    let mut seq = 0u64;
    let mut index = 0u64;
    while !stop.load(Ordering::Relaxed)
        && opts.max_frames.is_none_or(|m| status.frames_processed < m)
    {
        // Grab.
        let t_ns = if let (Some(clock), Some(c)) = (&recorded, cap.as_mut()) {
            match c.read(&mut frame) {
                Ok(true) if !frame.empty() => {
                    status.frames_grabbed += 1;
                    index += 1;
                    clock.at(index - 1)
                }
                Ok(_) => break, // end of the recording (or a truncated file's last frame)
                Err(e) => {
                    status.read_errors += 1;
                    status.last_error = Some(format!("reading a frame: {e}"));
                    tracing::warn!("reading a frame: {e}");
                    break;
                }
            }
        } else {
            let finished = grabber
                .as_ref()
                .is_some_and(std::thread::JoinHandle::is_finished);
            let next = next_frame(
                &mailbox,
                finished && !stop.load(Ordering::Relaxed),
                &mut status,
            )?;
            match next {
                Some((f, t)) => {
                    frame = f;
                    t
                }
                None => {
                    std::thread::sleep(Duration::from_millis(2));
                    period.publish(
                        &mut status,
                        &poses_rejected,
                        publishers.as_ref().map(|p| &p.1),
                    );
                    continue;
                }
            }
        };
        // A frame of another size than the camera model was made for (a V4L2 mode fallback,
        // a stream re-encoded at another resolution) would turn every box into wrong bearings:
        // stop with a clear error instead.
        check_frame_size(&frame, measurer.camera.size(), &cfg.camera)?;
        // Pose at the capture time. A recorded source runs ahead of real time, so it waits
        // (up to POSE_WAIT) for a mobile camera's pose stream to reach the frame's time.
        let pose_lock = || lock_recovering(&poses, "the pose source", &poses_recovered);
        let mut pose = pose_lock().pose_at(t_ns);
        if pose.is_none() && recorded.is_some() {
            let deadline = Instant::now() + POSE_WAIT;
            while pose.is_none()
                && Instant::now() < deadline
                && !stop.load(Ordering::Relaxed)
                && pose_lock().pending_at(t_ns)
            {
                std::thread::sleep(Duration::from_millis(5));
                pose = pose_lock().pose_at(t_ns);
            }
        }
        let recovered = poses_recovered.load(Ordering::Relaxed);
        if recovered > recoveries_reported {
            recoveries_reported = recovered;
            status.last_error = Some(format!(
                "the pose source's lock was poisoned {recovered} times (a thread panicked); recovered"
            ));
        }
        let Some(pose) = pose else {
            status.frames_without_pose += 1;
            continue;
        };
        // Detect and measure.
        let t0 = Instant::now();
        let boxes = match detector.detect(&frame) {
            Ok(b) => b,
            Err(e) => {
                status.last_error = Some(format!("detector: {e:#}"));
                tracing::warn!("detector: {e:#}");
                Vec::new()
            }
        };
        period.detect_ms += t0.elapsed().as_secs_f64() * 1e3;
        let detections: Vec<_> = boxes
            .iter()
            .filter_map(|b| measurer.detection(b))
            .take(MAX_DETECTIONS)
            .collect();
        let obs = observation(cfg, seq, t_ns, &pose, detections);
        seq += 1;
        if let Err(e) = obs.validate() {
            status.last_error = Some(format!("invalid observation not published: {e}"));
            continue;
        }
        status.detections += obs.detections.len() as u64;
        status.frames_processed += 1;
        period.frames += 1;
        if opts.dry_run {
            println!("{}", serde_json::to_string(&obs)?);
        } else if let Some((obs_pub, _)) = publishers.as_ref() {
            match encode(&obs) {
                Ok(plain) => {
                    let payload = match &signer {
                        Some(s) => s.sign(plain),
                        None => plain,
                    };
                    obs_pub
                        .put(payload)
                        .wait()
                        .map_err(|e| anyhow::anyhow!("publishing an observation: {e}"))?;
                }
                Err(e) => {
                    encode_failures += 1;
                    status.last_error = Some(format!(
                        "observation {} not published ({encode_failures} so far): {e}",
                        obs.seq.0
                    ));
                    if encode_failures <= 10 || encode_failures.is_power_of_two() {
                        tracing::error!(count = encode_failures, "observation not published: {e}");
                    }
                }
            }
        }
        if let Some(w) = csv.as_mut() {
            w.write_observation(&ObservationRecord {
                t_arrival_ns: t_ns,
                observation: obs,
            })?;
        }
        if let Some(path) = &opts.annotate {
            if writer.is_none() {
                let size = Size::new(frame.cols(), frame.rows());
                let fourcc = VideoWriter::fourcc('m', 'p', '4', 'v')?;
                let fps = recorded.as_ref().map_or(30.0, |c| c.fps);
                let w =
                    VideoWriter::new(path.display().to_string().as_str(), fourcc, fps, size, true)
                        .with_context(|| format!("creating {}", path.display()))?;
                anyhow::ensure!(
                    w.is_opened().unwrap_or(false),
                    "could not create the annotated video {}",
                    path.display()
                );
                writer = Some(w);
            }
            if let Some(w) = writer.as_mut() {
                draw(&mut frame, &boxes)?;
                w.write(&frame)?;
            }
        }
        if let Some(t) = detector.times() {
            tracing::trace!(?t, "stage times");
        }
        period.publish(
            &mut status,
            &poses_rejected,
            publishers.as_ref().map(|p| &p.1),
        );
    }
    stop.store(true, Ordering::Relaxed);
    if let Some(g) = grabber {
        let _ = g.join();
    }
    if let Some(mut w) = writer {
        w.release()?;
    }
    if let Some(w) = csv {
        w.finish()?;
    }
    status.poses_rejected = poses_rejected.load(Ordering::Relaxed);
    status.t_ns = now_ns();
    Ok(status)
}

/// The status period: frames and detector time since the last status.
struct StatusPeriod {
    since: Instant,
    frames: u64,
    detect_ms: f64,
}

impl StatusPeriod {
    fn new() -> Self {
        Self {
            since: Instant::now(),
            frames: 0,
            detect_ms: 0.0,
        }
    }

    /// Once a second: fills the period's rates into `status`, logs and publishes it.
    fn publish(
        &mut self,
        status: &mut EdgeStatus,
        poses_rejected: &AtomicU64,
        publisher: Option<&zenoh::pubsub::Publisher<'_>>,
    ) {
        let elapsed = self.since.elapsed().as_secs_f64();
        if elapsed < 1.0 {
            return;
        }
        status.fps = self.frames as f64 / elapsed;
        status.detect_ms = if self.frames > 0 {
            self.detect_ms / self.frames as f64
        } else {
            0.0
        };
        status.poses_rejected = poses_rejected.load(Ordering::Relaxed);
        status.t_ns = now_ns();
        *self = Self::new();
        tracing::info!(
            fps = format!("{:.1}", status.fps),
            detect_ms = format!("{:.1}", status.detect_ms),
            processed = status.frames_processed,
            dropped = status.frames_dropped,
            detections = status.detections,
            "status"
        );
        if let Some(p) = publisher {
            match encode(&*status) {
                Ok(bytes) => {
                    if let Err(e) = p.put(bytes).wait() {
                        tracing::warn!("publishing the status: {e}");
                    }
                }
                Err(e) => tracing::error!("status not published: {e}"),
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Poisons `m` by panicking on another thread while holding it.
    fn poison<T: Send>(m: &Mutex<T>) {
        std::thread::scope(|s| {
            let _ = s
                .spawn(|| {
                    let _held = m.lock();
                    panic!("poisoning the lock on purpose");
                })
                .join();
        });
        assert!(m.is_poisoned());
    }

    /// Issue 13: a poisoned pose lock read as "no pose" for ever; it is recovered, logged and
    /// counted, and the lock works again.
    #[test]
    fn a_poisoned_pose_lock_is_recovered_and_counted() {
        let poses = Mutex::new(vec![1, 2, 3]);
        poison(&poses);
        let recovered = AtomicU64::new(0);
        assert_eq!(*lock_recovering(&poses, "test", &recovered), vec![1, 2, 3]);
        assert_eq!(recovered.load(Ordering::Relaxed), 1);
        assert!(!poses.is_poisoned(), "the poison is cleared");
        lock_recovering(&poses, "test", &recovered).push(4);
        assert_eq!(
            recovered.load(Ordering::Relaxed),
            1,
            "a healthy lock is not counted"
        );
        assert_eq!(poses.lock().map(|p| p.len()).ok(), Some(4));
    }

    /// Issue 13: a grabber that panicked (holding the mailbox, or not) is an error, not "no
    /// frame" for ever.
    #[test]
    fn a_dead_grabber_is_an_error_not_an_empty_mailbox() {
        let mut status = EdgeStatus::default();
        let mailbox = Mutex::new(Mailbox {
            grabbed: 5,
            ..Default::default()
        });
        assert!(next_frame(&mailbox, false, &mut status).unwrap().is_none());
        assert_eq!(status.frames_grabbed, 5);
        let err = next_frame(&mailbox, true, &mut status)
            .unwrap_err()
            .to_string();
        assert!(err.contains("grabber thread stopped"), "{err}");
        poison(&mailbox);
        let err = next_frame(&mailbox, false, &mut status)
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("panicked while holding the frame mailbox"),
            "{err}"
        );
    }
}
