//! The edge node's run loop: grab → capture time → pose → detect → measure → publish, with a
//! status once a second. Recorded sources (files, image sequences) are processed frame by
//! frame; a live source is grabbed on its own thread and the newest frame wins, so frames are
//! dropped (counted) rather than queued when detection is slower than the camera.

use crate::camera::CameraGeometry;
use crate::capture_time::{now_ns, LiveClock, RecordedClock};
use crate::config::{DetectorConfig, EdgeConfig, ExtrinsicsConfig, SourceConfig};
use crate::measure::Measurer;
use crate::obb::{corners, Obb};
use crate::pose::{PoseCounts, PoseLookup, PoseSource};
use crate::roi::{RoiPlanner, Scan, TrackFeed};
use crate::yolo::YoloDetector;
use anyhow::Context as _;
use opencv::core::{Mat, Point, Scalar, Size};
use opencv::imgproc;
use opencv::prelude::*;
use opencv::videoio::{self, VideoCapture, VideoWriter};
use protocol::files::{CsvWriter, ObservationRecord};
use protocol::keys::{edge_node_name, obs_key, pose_key, status_key, track_key};
use protocol::observation::MAX_DETECTIONS;
use protocol::pacing::Stop;
use protocol::pose::PoseSample;
use protocol::status::EdgeStatus;
use protocol::transport::ZenohArgs;
use protocol::wire::{decode, encode};
use protocol::{CameraId, CaptureTime, Observation, Seq};
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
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
    /// With `[roi]`: the track from a file instead of the site's track topic.
    pub track: Option<TrackFeed>,
}

#[path = "node_detector.rs"]
mod detector;
#[path = "node_live.rs"]
mod live;
#[path = "node_recorded.rs"]
mod recorded;
use detector::Detector;
use live::{lock_recovering, next_frame, spawn_grabber, FrameSlot, StatusPeriod, FRAME_WAIT};

/// How long a recorded source waits for a mobile camera's pose stream to reach a frame.
const POSE_WAIT: Duration = Duration::from_secs(2);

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

/// What a run ends with.
#[derive(Debug, Clone)]
pub struct RunSummary {
    /// The last status.
    pub status: EdgeStatus,
    /// Frames given an extrapolated pose, and frames without a pose by reason (the status
    /// has their sum in `frames_without_pose`).
    pub poses: PoseCounts,
    /// With `[roi]`: the mean detector time (ms) of a crop and of a full scan.
    pub roi_detect_ms: Option<(f64, f64)>,
}

/// Runs until the source ends (recorded), `max_frames`, or `stop`; returns the last status.
pub fn run(opts: &NodeOptions, stop: Arc<Stop>) -> anyhow::Result<RunSummary> {
    let cfg = &opts.config;
    let geometry = CameraGeometry::from_config(&cfg.model)?;
    let measurer = Measurer::new(geometry, &cfg.tilt, &cfg.range, &cfg.measurement);
    let poses = Arc::new(Mutex::new(PoseSource::from_config(&cfg.extrinsics)?));
    let mut detector = Detector::from_config(&cfg.detector)?;
    // The closed-loop ROI: a second model for the crops, with the detector's settings.
    let mut roi = match (&cfg.roi, &cfg.detector) {
        (
            Some(r),
            DetectorConfig::Yolo {
                onnxruntime,
                score_threshold,
                iou_threshold,
                max_detections,
                threads,
                ..
            },
        ) => {
            let d = YoloDetector::new(
                &r.model,
                onnxruntime.as_deref(),
                *threads,
                *score_threshold,
                *iou_threshold,
                (*max_detections).min(MAX_DETECTIONS),
            )
            .context("loading the [roi] model")?;
            Some((RoiPlanner::new(r.clone(), d.input_size()), d))
        }
        (Some(_), _) => anyhow::bail!(crate::config::InvalidEdgeConfig::RoiNeedsYolo),
        (None, _) => None,
    };
    let track_from_topic = roi.is_some() && opts.track.is_none();
    let track_feed = Arc::new(Mutex::new(opts.track.clone().unwrap_or_default()));
    let track_recovered = Arc::new(AtomicU64::new(0));
    // Detector time (ms) and frames of crops and of full scans.
    let mut roi_ms = [(0.0_f64, 0u32); 2];
    let signer = cfg
        .signing_key
        .as_deref()
        .map(protocol::signing::CameraSigner::load)
        .transpose()?;
    let cap = open_source(&cfg.source)?;
    let mobile = matches!(cfg.extrinsics, ExtrinsicsConfig::Mobile { .. });
    let session = if !opts.dry_run || mobile || track_from_topic {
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
    let _track_sub = match &session {
        Some(s) if track_from_topic => {
            let (feed, recovered) = (track_feed.clone(), track_recovered.clone());
            Some(
                s.declare_subscriber(track_key(&cfg.site))
                    .callback(move |sample| {
                        // A track that does not decode or is not finite is not used (the
                        // frames are then scanned whole, counted as `no_track` or `stale`).
                        let bytes = sample.payload().to_bytes();
                        if let Ok(t) = decode::<protocol::TrackEstimate>(&bytes) {
                            let row = protocol::files::EstimateRow::from(&t);
                            if row
                                .p
                                .iter()
                                .chain(&row.v)
                                .chain(&row.a)
                                .all(|x| x.is_finite())
                            {
                                lock_recovering(&feed, "the track feed", &recovered).push(row);
                            }
                        }
                    })
                    .wait()
                    .map_err(|e| anyhow::anyhow!("subscribing to the track: {e}"))?,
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
    let mut recorded = RecordedClock::new(&cfg.source, &cap);
    let mailbox = Arc::new(FrameSlot::default());
    let mut cap = Some(cap);
    let grabber = if recorded.is_none() {
        cap.take().map(|c| {
            let clock = LiveClock::for_source(&cfg.source, cfg.capture.latency_s);
            spawn_grabber(c, cfg.source.clone(), clock, mailbox.clone(), stop.clone())
        })
    } else {
        None
    };
    // A recorded source is decoded one frame ahead of the detector, on its own thread.
    let reader_stop = Arc::new(AtomicBool::new(false));
    let mut prefetch = cap
        .take()
        .map(|c| recorded::Prefetch::start(c, reader_stop.clone()))
        .transpose()?;
    let mut writer: Option<VideoWriter> = None;
    let mut status = EdgeStatus {
        camera: cfg.camera.clone(),
        source_alive: true,
        ..Default::default()
    };
    let mut period = StatusPeriod::new();
    let mut pose_counts = PoseCounts::default();
    let mut frame;
    let mut seq = 0u64;
    let mut index = 0u64;
    while !stop.is_requested() && opts.max_frames.is_none_or(|m| status.frames_processed < m) {
        // Grab.
        let t_ns = if let (Some(clock), Some(reader)) = (recorded.as_mut(), prefetch.as_mut()) {
            match reader.next() {
                Some(Ok((f, pos_ms))) => {
                    frame = f;
                    status.frames_grabbed += 1;
                    index += 1;
                    clock.at(index - 1, pos_ms)
                }
                None => break, // the end of the recording (or a truncated file's last frame)
                Some(Err(e)) => {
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
            let next = next_frame(&mailbox, finished && !stop.is_requested(), &mut status)?;
            match next {
                Some((f, t)) => {
                    frame = f;
                    t
                }
                None => {
                    // Woken by the grabber's next frame; the timeout bounds how late the
                    // status and the stop are seen while the source delivers nothing.
                    mailbox.wait(FRAME_WAIT);
                    period.publish(
                        &mut status,
                        &poses_rejected,
                        &pose_counts,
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
        let mut lookup = pose_lock().lookup(t_ns);
        if !matches!(lookup, PoseLookup::Interpolated(_)) && recorded.is_some() {
            let deadline = Instant::now() + POSE_WAIT;
            while !matches!(lookup, PoseLookup::Interpolated(_))
                && Instant::now() < deadline
                && !stop.is_requested()
                && pose_lock().pending_at(t_ns)
            {
                std::thread::sleep(Duration::from_millis(5));
                lookup = pose_lock().lookup(t_ns);
            }
        }
        let recovered = poses_recovered.load(Ordering::Relaxed);
        if recovered > recoveries_reported {
            recoveries_reported = recovered;
            status.last_error = Some(format!(
                "the pose source's lock was poisoned {recovered} times (a thread panicked); recovered"
            ));
        }
        let Some(pose) = pose_counts.count(lookup, t_ns, &mut status) else {
            continue;
        };
        // Detect and measure.
        let t0 = Instant::now();
        let scan = roi.as_ref().map(|(planner, _)| {
            let track = lock_recovering(&track_feed, "the track feed", &track_recovered).at(t_ns);
            planner.plan(t_ns, track.as_ref(), &pose, &measurer.camera)
        });
        let found = detector.detect_scan(&frame, scan.as_ref(), roi.as_mut().map(|r| &mut r.1));
        if let (Some(scan), Some((planner, _))) = (scan.as_ref(), roi.as_mut()) {
            let boxes: &[Obb] = found.as_deref().unwrap_or_default();
            let ms = t0.elapsed().as_secs_f64() * 1e3;
            let slot = usize::from(!matches!(scan, Scan::Crop { .. }));
            roi_ms[slot].0 += ms;
            roi_ms[slot].1 += 1;
            tracing::debug!(t_ns, ?scan, found = boxes.len(), detect_ms = ms, "roi");
            planner.record(scan, boxes);
            status.frames_roi = planner.crops;
            status.roi_refutations = planner.refutations;
            status.full_scans = planner
                .full
                .iter()
                .map(|(k, v)| ((*k).to_string(), *v))
                .collect();
        }
        let boxes = match found {
            Ok(b) => b,
            Err(e) => {
                status.last_error = Some(format!("detector: {e:#}"));
                tracing::warn!("detector: {e:#}");
                Vec::new()
            }
        };
        period.detect_ms += t0.elapsed().as_secs_f64() * 1e3;
        let classes = detector.classes_for(scan.as_ref(), roi.as_ref().map(|r| &r.1));
        let detections: Vec<_> = boxes
            .iter()
            .filter_map(|b| {
                let class = classes.get(b.class).copied().unwrap_or_default();
                measurer.detection(b, class)
            })
            .take(MAX_DETECTIONS)
            .collect();
        let obs = observation(cfg, seq, t_ns, &pose, detections);
        seq += 1;
        if let Err(e) = obs.validate() {
            status.last_error = Some(format!("invalid observation not published: {e}"));
            continue;
        }
        status.detections += obs.detections.len() as u64;
        for d in &obs.detections {
            let by_class = &mut status.detections_by_class;
            match by_class.get_mut(d.class.as_str()) {
                Some(n) => *n += 1,
                None => {
                    by_class.insert(d.class.as_str().to_string(), 1);
                }
            }
        }
        status.frames_processed += 1;
        if status.frames_processed == 1 {
            tracing::info!(camera = %cfg.camera, "first frame processed");
        }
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
            &pose_counts,
            publishers.as_ref().map(|p| &p.1),
        );
    }
    stop.request();
    reader_stop.store(true, Ordering::Relaxed);
    drop(prefetch);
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
    // The final counters, so that what a finished recording did is on the topic too.
    if let Some((_, status_pub)) = publishers.as_ref() {
        match encode(&status) {
            Ok(bytes) => {
                if let Err(e) = status_pub.put(bytes).wait() {
                    tracing::warn!("publishing the final status: {e}");
                }
            }
            Err(e) => tracing::error!("final status not published: {e}"),
        }
    }
    pose_counts.log_summary(&cfg.camera);
    let mean = |(sum, n): (f64, u32)| if n > 0 { sum / f64::from(n) } else { f64::NAN };
    Ok(RunSummary {
        status,
        poses: pose_counts,
        roi_detect_ms: roi.is_some().then(|| (mean(roi_ms[0]), mean(roi_ms[1]))),
    })
}

#[cfg(test)]
#[path = "node_tests.rs"]
mod tests;
