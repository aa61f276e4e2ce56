//! Reading a recorded source (a video file, an image sequence) one frame ahead on its own
//! thread, so that decoding the next frame overlaps detecting this one: at 1920×1080 the
//! decode is a sizeable part of a frame's time, more so when the detector only sees a crop.
//! Frames still come in order and none is dropped (a recorded source is processed whole).

use opencv::core::Mat;
use opencv::prelude::*;
use opencv::videoio::{self, VideoCapture};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{sync_channel, Receiver};
use std::sync::Arc;
use std::thread::JoinHandle;

/// Frames decoded ahead of the one being processed.
const AHEAD: usize = 2;

/// One read of the source: the frame and the backend's position (`CAP_PROP_POS_MSEC`), or the
/// read error.
pub(super) type Read = Result<(Mat, Option<f64>), String>;

/// The reading thread and what it has read.
pub(super) struct Prefetch {
    frames: Receiver<Read>,
    thread: Option<JoinHandle<()>>,
}

impl Prefetch {
    /// Starts reading `cap` until its end, a read error, or `stop`.
    pub(super) fn start(mut cap: VideoCapture, stop: Arc<AtomicBool>) -> anyhow::Result<Self> {
        let (tx, frames) = sync_channel(AHEAD);
        let thread = std::thread::Builder::new()
            .name("edge-read".into())
            .spawn(move || {
                while !stop.load(Ordering::Relaxed) {
                    let mut frame = Mat::default();
                    let read = match cap.read(&mut frame) {
                        Ok(true) if !frame.empty() => {
                            let pos = cap.get(videoio::CAP_PROP_POS_MSEC).ok();
                            Ok((frame, pos))
                        }
                        // The end of the recording (or a truncated file's last frame).
                        Ok(_) => break,
                        Err(e) => Err(e.to_string()),
                    };
                    let failed = read.is_err();
                    if tx.send(read).is_err() || failed {
                        break;
                    }
                }
            })
            .map_err(|e| anyhow::anyhow!("starting the reading thread: {e}"))?;
        Ok(Self {
            frames,
            thread: Some(thread),
        })
    }

    /// The next read, or `None` at the end of the source.
    pub(super) fn next(&mut self) -> Option<Read> {
        self.frames.recv().ok()
    }
}

impl Drop for Prefetch {
    fn drop(&mut self) {
        // Unblock a thread waiting to hand over a frame, then reap it.
        while self.frames.try_recv().is_ok() {}
        let (_, dead) = sync_channel(1);
        drop(std::mem::replace(&mut self.frames, dead));
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}
