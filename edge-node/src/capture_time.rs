//! Capture times: when a frame's exposure happened, in ns since the Unix epoch.
//!
//! Convention (see [`crate::config::CaptureConfig`]): the **middle of the exposure**.
//!
//! - Video files: the container's timestamps, read through OpenCV's `CAP_PROP_POS_MSEC`
//!   after each `read()` (FFmpeg backend: the decoded frame's pts relative to the stream's
//!   start), relative to frame 0 and added to `start_ns`. When the backend gives no usable
//!   value (non-finite, negative, not increasing, all zero) the clock falls back to
//!   `start_ns + k/fps` for the rest of the file; the choice is logged once.
//!   Observed with OpenCV 4.6 (Debian 12) on files written by `VideoWriter` at 12.5 fps:
//!   FFmpeg (`CAP_FFMPEG`, what `CAP_ANY` picks for .avi and .mp4) gives 0, 80, 160, … ms
//!   after reading frames 0, 1, 2, … (MJPG/AVI and mp4v/MP4 alike); OpenCV's own MJPEG
//!   reader (`CAP_OPENCV_MJPEG`) gives 80, 160, … (the *next* frame's time; the offset
//!   cancels because times are taken relative to frame 0); `CAP_IMAGES` gives 0 for every
//!   frame (so it would fall back). GStreamer could not be tried (no `uridecodebin` here).
//! - Image sequences: `start_ns + k/fps` (there is no container).
//! - Live V4L2 devices: OpenCV's V4L2 backend returns the driver's buffer timestamp
//!   (`v4l2_buffer.timestamp`, normally `CLOCK_MONOTONIC`) as `CAP_PROP_POS_MSEC`. It is
//!   mapped to the epoch with the host's monotonic/realtime offset and used when it is a
//!   plausible clock (at most [`MAX_DRIVER_AGE_NS`] old, not in the future, not going back);
//!   otherwise the host clock when `read()` returned is used. `capture.latency_s` is
//!   subtracted from either.
//! - Live streams (RTSP/HTTP): FFmpeg's and GStreamer's `CAP_PROP_POS_MSEC` is a position
//!   since the stream started, not a clock, so the host clock at `read()` minus
//!   `capture.latency_s` is used.

use crate::config::{FileTimestamps, SourceConfig};
use opencv::prelude::*;
use opencv::videoio::{self, VideoCapture};

/// Oldest a driver timestamp may be, relative to the host clock when `read()` returned, to be
/// believed (1 s): older means it is not on the host's monotonic or realtime clock.
pub const MAX_DRIVER_AGE_NS: i64 = 1_000_000_000;

/// `latency_s` as whole nanoseconds (rounded).
pub fn latency_ns(latency_s: f64) -> i64 {
    (latency_s * 1e9).round() as i64
}

/// Wall-clock now (ns since the Unix epoch).
pub fn now_ns() -> i64 {
    protocol::CaptureTime::now().ns()
}

/// The host's monotonic clock (ns): OpenCV's tick count, `CLOCK_MONOTONIC` on Linux (the
/// clock V4L2 stamps buffers with).
pub fn monotonic_ns() -> Option<i64> {
    let ticks = opencv::core::get_tick_count().ok()?;
    let freq = opencv::core::get_tick_frequency().ok()?;
    (freq.is_finite() && freq > 0.0).then(|| (ticks as f64 * (1e9 / freq)).round() as i64)
}

/// What a capture time was derived from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TimeBase {
    /// The container's per-frame timestamps (`CAP_PROP_POS_MSEC`).
    Container,
    /// `start_ns + k/fps`.
    FrameRate,
    /// The driver's buffer timestamp (`CAP_PROP_POS_MSEC` of V4L2), minus the latency.
    Driver,
    /// The host clock when `read()` returned, minus the latency.
    Host,
}

/// Capture times of a recorded source: the container's timestamps when usable, else frame k
/// at `start + k/fps`.
pub struct RecordedClock {
    start_ns: i64,
    /// Frame rate of the `start + k/fps` fallback (and of an annotated video).
    pub fps: f64,
    base: TimeBase,
    first_ms: Option<f64>,
    last_ms: f64,
}

impl RecordedClock {
    /// The clock of `src` (`None` for a live source); `cap` gives the file's frame rate.
    pub fn new(src: &SourceConfig, cap: &VideoCapture) -> Option<Self> {
        let (start, fps, base) = match src {
            SourceConfig::File {
                start_ns,
                fps,
                timestamps,
                ..
            } => (
                *start_ns,
                *fps,
                match timestamps {
                    FileTimestamps::Auto => TimeBase::Container,
                    FileTimestamps::FrameRate => TimeBase::FrameRate,
                },
            ),
            SourceConfig::Images { start_ns, fps, .. } => {
                (*start_ns, Some(*fps), TimeBase::FrameRate)
            }
            _ => return None,
        };
        let fps = fps
            .or_else(|| cap.get(videoio::CAP_PROP_FPS).ok())
            .filter(|f| f.is_finite() && *f > 0.0)
            .unwrap_or(30.0);
        Some(Self::with(start.unwrap_or_else(now_ns), fps, base))
    }

    /// A clock starting at `start_ns` that tries the container timestamps first when `base`
    /// is [`TimeBase::Container`].
    pub fn with(start_ns: i64, fps: f64, base: TimeBase) -> Self {
        if base == TimeBase::FrameRate {
            tracing::info!(fps, "recorded source: capture time = start + k/fps");
        }
        Self {
            start_ns,
            fps,
            base,
            first_ms: None,
            last_ms: f64::NEG_INFINITY,
        }
    }

    /// What the last frame's time came from.
    pub fn base(&self) -> TimeBase {
        self.base
    }

    /// Capture time of frame `k` (from 0) just read, `pos_msec` the backend's
    /// `CAP_PROP_POS_MSEC` after that read.
    pub fn at(&mut self, k: u64, pos_msec: Option<f64>) -> i64 {
        if self.base == TimeBase::Container {
            match self.container_ms(k, pos_msec) {
                Ok(ms) => return self.start_ns + (ms * 1e6).round() as i64,
                Err(why) => {
                    tracing::warn!(
                        frame = k,
                        fps = self.fps,
                        "recorded source: the container timestamps are not usable ({why}); \
                         capture time = start + k/fps from here on"
                    );
                    self.base = TimeBase::FrameRate;
                }
            }
        }
        self.start_ns + (k as f64 * 1e9 / self.fps).round() as i64
    }

    /// Frame `k`'s container time relative to frame 0 (ms), or why it is unusable.
    fn container_ms(&mut self, k: u64, pos_msec: Option<f64>) -> Result<f64, String> {
        let ms = pos_msec.ok_or("the backend gives no CAP_PROP_POS_MSEC")?;
        if !(ms.is_finite() && ms >= 0.0) {
            return Err(format!("CAP_PROP_POS_MSEC {ms}"));
        }
        if k > 0 && ms <= self.last_ms {
            return Err(format!(
                "CAP_PROP_POS_MSEC {ms} ms does not increase (previous {} ms)",
                self.last_ms
            ));
        }
        let first = *self.first_ms.get_or_insert(ms);
        if k == 1 {
            tracing::info!(
                "recorded source: capture time = start + the container's timestamps \
                 (CAP_PROP_POS_MSEC)"
            );
        }
        self.last_ms = ms;
        Ok(ms - first)
    }
}

/// Capture times of a live source: the driver timestamp when plausible, else the host clock,
/// minus the latency.
pub struct LiveClock {
    latency_ns: i64,
    try_driver: bool,
    last_driver_ns: i64,
    base: Option<TimeBase>,
}

impl LiveClock {
    /// A clock subtracting `latency_s`; `try_driver` for sources whose `CAP_PROP_POS_MSEC`
    /// may be a clock (V4L2 devices).
    pub fn new(latency_s: f64, try_driver: bool) -> Self {
        Self {
            latency_ns: latency_ns(latency_s),
            try_driver,
            last_driver_ns: i64::MIN,
            base: None,
        }
    }

    /// The clock of a live `src`.
    pub fn for_source(src: &SourceConfig, latency_s: f64) -> Self {
        Self::new(latency_s, matches!(src, SourceConfig::Device { .. }))
    }

    /// What the last frame's time came from (`None` before the first).
    pub fn base(&self) -> Option<TimeBase> {
        self.base
    }

    /// Stamps a frame just read: `pos_msec` is the backend's `CAP_PROP_POS_MSEC`, `host_ns`
    /// the realtime clock and `mono_ns` the monotonic clock, both read right after `read()`.
    /// Logs the time base the first time and whenever it changes.
    pub fn stamp(&mut self, pos_msec: Option<f64>, host_ns: i64, mono_ns: Option<i64>) -> i64 {
        let driver = if self.try_driver {
            self.driver_ns(pos_msec, host_ns, mono_ns)
        } else {
            None
        };
        let (raw, base) = match driver {
            Some(t) => {
                self.last_driver_ns = t;
                (t, TimeBase::Driver)
            }
            None => (host_ns, TimeBase::Host),
        };
        if self.base != Some(base) {
            tracing::info!(
                latency_s = self.latency_ns as f64 * 1e-9,
                "live source: capture time = {} minus capture.latency_s",
                match base {
                    TimeBase::Driver => "the driver's buffer timestamp (CAP_PROP_POS_MSEC)",
                    _ => "the host clock when the frame was read",
                }
            );
            self.base = Some(base);
        }
        raw - self.latency_ns
    }

    /// The driver timestamp on the epoch, if `pos_msec` is a plausible monotonic or realtime
    /// clock reading.
    fn driver_ns(&self, pos_msec: Option<f64>, host_ns: i64, mono_ns: Option<i64>) -> Option<i64> {
        let ms = pos_msec.filter(|m| m.is_finite() && *m > 0.0)?;
        let raw = (ms * 1e6).round();
        if raw >= i64::MAX as f64 {
            return None;
        }
        let raw = raw as i64;
        let plausible = |t: i64| {
            let age = host_ns.saturating_sub(t);
            (0..=MAX_DRIVER_AGE_NS).contains(&age) && t >= self.last_driver_ns
        };
        // A realtime stamp (old kernels) is already on the epoch.
        if plausible(raw) {
            return Some(raw);
        }
        let on_epoch = host_ns.checked_sub(mono_ns?.checked_sub(raw)?)?;
        plausible(on_epoch).then_some(on_epoch)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const HOST: i64 = 1_700_000_000_123_456_789;

    #[test]
    fn the_latency_is_subtracted_from_the_host_clock_to_the_nanosecond() {
        let mut c = LiveClock::new(0.065, false);
        assert_eq!(c.stamp(None, HOST, None), 1_700_000_000_058_456_789);
        assert_eq!(c.base(), Some(TimeBase::Host));
        // A stream's position is never taken for a clock.
        assert_eq!(
            c.stamp(Some(40.0), HOST, Some(40_000_000)),
            1_700_000_000_058_456_789
        );
        assert_eq!(latency_ns(0.0333333333), 33_333_333);
        assert_eq!(LiveClock::new(0.0, false).stamp(None, HOST, None), HOST);
    }

    #[test]
    fn a_plausible_v4l2_timestamp_is_mapped_to_the_epoch_and_corrected() {
        let mut c = LiveClock::new(0.010, true);
        // Monotonic now 5000.5 s; the driver stamped the buffer at 5000.470 s (30 ms earlier).
        let mono = 5_000_500_000_000;
        let t = c.stamp(Some(5_000_470.0), HOST, Some(mono));
        assert_eq!(t, HOST - 30_000_000 - 10_000_000);
        assert_eq!(c.base(), Some(TimeBase::Driver));
        // A stamp from long ago (a stream position, not a clock): the host clock.
        let t = c.stamp(Some(12.0), HOST + 1, Some(mono + 1));
        assert_eq!(t, HOST + 1 - 10_000_000);
        assert_eq!(c.base(), Some(TimeBase::Host));
        // Zero (OpenCV's V4L2 value before the first capture): the host clock.
        assert_eq!(c.stamp(Some(0.0), HOST, Some(mono)), HOST - 10_000_000);
    }

    #[test]
    fn container_timestamps_win_until_they_stop_increasing() {
        let mut c = RecordedClock::with(1_000, 30.0, TimeBase::Container);
        assert_eq!(c.at(0, Some(0.0)), 1_000);
        assert_eq!(c.at(1, Some(80.0)), 1_000 + 80_000_000);
        assert_eq!(c.base(), TimeBase::Container);
        // Not increasing: start + k/fps from here on.
        assert_eq!(c.at(2, Some(80.0)), 1_000 + 66_666_667);
        assert_eq!(c.base(), TimeBase::FrameRate);
        assert_eq!(c.at(3, Some(240.0)), 1_000 + 100_000_000);
        // All zero: not a timestamp.
        let mut z = RecordedClock::with(0, 10.0, TimeBase::Container);
        assert_eq!(z.at(0, Some(0.0)), 0);
        assert_eq!(z.at(1, Some(0.0)), 100_000_000);
        assert_eq!(z.base(), TimeBase::FrameRate);
        // Relative to frame 0.
        let mut o = RecordedClock::with(0, 10.0, TimeBase::Container);
        assert_eq!(o.at(0, Some(33.0)), 0);
        assert_eq!(o.at(1, Some(73.0)), 40_000_000);
        let mut f = RecordedClock::with(0, 10.0, TimeBase::FrameRate);
        assert_eq!(f.at(1, Some(73.0)), 100_000_000);
    }
}
