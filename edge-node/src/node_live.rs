//! The live source's frame grabber thread and its mailbox, the pose lock's recovery, and the
//! once-a-second status.

use super::open_source;
use crate::capture_time::{monotonic_ns, now_ns, LiveClock};
use crate::config::SourceConfig;
use crate::pose::PoseCounts;
use opencv::core::Mat;
use opencv::prelude::*;
use opencv::videoio::{self, VideoCapture};
use protocol::pacing::Stop;
use protocol::status::EdgeStatus;
use protocol::wire::encode;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Condvar, Mutex, MutexGuard};
use std::time::{Duration, Instant};
use zenoh::Wait;

/// Longest wait of the detector loop for a live frame before it looks at its status period
/// and the stop again.
pub(crate) const FRAME_WAIT: Duration = Duration::from_millis(50);

/// The mailbox of a live source and the signal of its grabber's next frame or event: the
/// detector loop sleeps on it instead of polling, so a frame is taken microseconds after it
/// was grabbed.
#[derive(Default)]
pub(crate) struct FrameSlot {
    pub(super) mailbox: Mutex<Mailbox>,
    arrived: Condvar,
}

impl FrameSlot {
    /// Waits until the mailbox holds a frame, the grabber notified an event, or `timeout`
    /// passed; at once if a frame is waiting.
    pub(super) fn wait(&self, timeout: Duration) {
        if let Ok(m) = self.mailbox.lock() {
            if m.frame.is_none() {
                let _ = self.arrived.wait_timeout(m, timeout);
            }
        }
    }

    /// Wakes the detector loop (after the mailbox was changed).
    pub(super) fn notify(&self) {
        self.arrived.notify_one();
    }
}

/// The newest grabbed frame of a live source.
#[derive(Default)]
pub(super) struct Mailbox {
    pub(super) frame: Option<(Mat, i64)>,
    pub(super) grabbed: u64,
    pub(super) dropped: u64,
    pub(super) read_errors: u64,
    pub(super) alive: bool,
    pub(super) last_error: Option<String>,
}

/// Locks the pose source. A lock poisoned by a thread that panicked while holding it (the pose
/// subscriber's callback) is recovered, never read as "no pose" for ever: the poses are used
/// as that thread left them, the poison is cleared, and the recovery is logged and counted in
/// `recovered`.
pub(super) fn lock_recovering<'a, T>(
    m: &'a Mutex<T>,
    what: &str,
    recovered: &AtomicU64,
) -> MutexGuard<'a, T> {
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
pub(super) fn next_frame(
    slot: &FrameSlot,
    grabber_finished: bool,
    status: &mut EdgeStatus,
) -> anyhow::Result<Option<(Mat, i64)>> {
    let mut m = slot.mailbox.lock().map_err(|_| {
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

/// Starts the grabber thread: it reads the live source as fast as it delivers (a blocking
/// OpenCV read, so a thread of its own), keeps only the newest frame in the mailbox and wakes
/// the detector loop; a source that stops delivering is reopened once a second.
pub(super) fn spawn_grabber(
    mut cap: VideoCapture,
    src: SourceConfig,
    mut clock: LiveClock,
    slot: Arc<FrameSlot>,
    stop: Arc<Stop>,
) -> std::thread::JoinHandle<()> {
    std::thread::spawn(move || {
        let mut frame = Mat::default();
        while !stop.is_requested() {
            let ok = cap.read(&mut frame).unwrap_or(false) && !frame.empty();
            let (host, mono) = (now_ns(), monotonic_ns());
            let pos_msec = cap.get(videoio::CAP_PROP_POS_MSEC).ok();
            let t = clock.stamp(pos_msec, host, mono);
            {
                let Ok(mut m) = slot.mailbox.lock() else {
                    return;
                };
                if ok {
                    m.grabbed += 1;
                    m.alive = true;
                    if m.frame.replace((frame.clone(), t)).is_some() {
                        m.dropped += 1;
                    }
                } else {
                    m.read_errors += 1;
                    m.alive = false;
                    m.last_error = Some("the source stopped delivering frames; reopening".into());
                }
            }
            slot.notify();
            if ok {
                continue;
            }
            std::thread::sleep(Duration::from_secs(1));
            if let Ok(c) = open_source(&src) {
                cap = c;
            }
        }
    })
}

/// The status period: frames and detector time since the last status.
pub(super) struct StatusPeriod {
    since: Instant,
    pub(super) frames: u64,
    pub(super) detect_ms: f64,
}

impl StatusPeriod {
    pub(super) fn new() -> Self {
        Self {
            since: Instant::now(),
            frames: 0,
            detect_ms: 0.0,
        }
    }

    /// Once a second: fills the period's rates into `status`, logs and publishes it.
    pub(super) fn publish(
        &mut self,
        status: &mut EdgeStatus,
        poses_rejected: &AtomicU64,
        pose_counts: &PoseCounts,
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
            without_pose = status.frames_without_pose,
            pose_stale = pose_counts.stale,
            pose_extrapolated = pose_counts.extrapolated,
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
