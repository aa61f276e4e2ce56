//! `edge-node label`: the whole weak-prior labeling run over one recording.
//!
//! Pass 1 reads the video, runs the motion detector on every frame (frames before
//! `start_frame` only train the background) and merges close candidates; the trajectory is
//! associated and its short gaps filled; every tracked frame gets its weak tilt and box
//! (`weak`). Pass 2 reads the video again and writes the dataset (`dataset`). The attitude
//! log's coverage of the labeled frames is checked before any work; the dataset is written
//! under a temporary name and renamed when complete.

use super::config::{AttitudeSource, LabelConfig};
use super::dataset::{self, DatasetSummary};
use super::imu::AttitudeLog;
use super::track::{associate, largest, merge_close, Candidate, TrackedFrame};
use super::weak::{frame_time_ns, gimbal_from_cam, FrameLabel, WeakLabeler};
use crate::camera::CameraGeometry;
use crate::motion::MotionDetector;
use anyhow::{bail, Context, Result};
use indicatif::{ProgressBar, ProgressStyle};
use opencv::core::Mat;
use opencv::prelude::*;
use opencv::videoio::{self, VideoCapture};
use std::path::Path;
use std::time::Instant;

/// Options of one run that are not part of the recording's config.
#[derive(Debug, Clone, Default)]
pub struct LabelOptions {
    /// Replace an existing output folder.
    pub force: bool,
    /// Show progress bars on stderr.
    pub show_progress: bool,
}

/// What a run did.
#[derive(Debug, Clone)]
pub struct LabelReport {
    /// Frames decoded in pass 1 (including the background-only ones before `start_frame`).
    pub frames_read: u64,
    /// Frames in `[start_frame, end_frame)`.
    pub frames_considered: u64,
    /// Frames associated with a candidate.
    pub detected: u64,
    /// Frames filled by interpolation.
    pub interpolated: u64,
    /// Frames left unlabeled.
    pub missing: u64,
    /// Where the dataset went and its split.
    pub dataset: DatasetSummary,
    /// Wall time of pass 1 (decode + motion + association + labels), s.
    pub pass1_s: f64,
    /// Wall time of pass 2 (decode + writing), s.
    pub pass2_s: f64,
}

impl LabelReport {
    /// A few lines for the terminal.
    pub fn format(&self) -> String {
        let n = self.frames_considered.max(1) as f64;
        let total = self.pass1_s + self.pass2_s;
        format!(
            "labeled {} of {} frames ({:.1}%): {} detected, {} interpolated, {} unlabeled\n\
             dataset: {} train, {} val, {} test images in {}\n\
             time: pass 1 {:.1} s ({:.1} frames/s), pass 2 {:.1} s, total {:.1} frames/s\n",
            self.detected + self.interpolated,
            self.frames_considered,
            100.0 * (self.detected + self.interpolated) as f64 / n,
            self.detected,
            self.interpolated,
            self.missing,
            self.dataset.train,
            self.dataset.val,
            self.dataset.test,
            self.dataset.dir.display(),
            self.pass1_s,
            self.frames_read as f64 / self.pass1_s.max(1e-9),
            self.pass2_s,
            self.frames_read as f64 / total.max(1e-9),
        )
    }
}

/// Opens a video file, with an error naming it when OpenCV cannot.
pub fn open_video(path: &Path) -> Result<VideoCapture> {
    if !path.is_file() {
        bail!("video {} does not exist", path.display());
    }
    let name = path.display().to_string();
    let cap = VideoCapture::from_file(&name, videoio::CAP_ANY)
        .with_context(|| format!("opening video {name}"))?;
    if !cap.is_opened().unwrap_or(false) {
        bail!("video {name} cannot be opened (not a video OpenCV can decode)");
    }
    Ok(cap)
}

/// A progress bar over `len` frames (hidden unless asked for).
pub fn frame_bar(len: u64, show: bool, what: &str) -> ProgressBar {
    if !show {
        return ProgressBar::hidden();
    }
    let pb = if len > 0 {
        ProgressBar::new(len)
    } else {
        ProgressBar::new_spinner()
    };
    if let Ok(style) =
        ProgressStyle::with_template("{msg:>8} [{bar:40}] {pos}/{len} frames {per_sec} eta {eta}")
    {
        pb.set_style(style.progress_chars("=> "));
    }
    pb.set_message(what.to_string());
    pb
}

fn read_log(src: &AttitudeSource, t0_ns: i64) -> Result<AttitudeLog> {
    Ok(match src {
        AttitudeSource::Generic { path } => AttitudeLog::read_generic(path)?,
        AttitudeSource::Authors { path, swap_uav_xy } => {
            AttitudeLog::read_authors(path, t0_ns, *swap_uav_xy)?
        }
    })
}

/// The recording's frame rate: the config's, or what the video says.
fn frame_rate(cfg: &LabelConfig, cap: &VideoCapture) -> Result<f64> {
    if let Some(fps) = cfg.fps {
        return Ok(fps);
    }
    let fps = cap.get(videoio::CAP_PROP_FPS).unwrap_or(0.0);
    if fps.is_finite() && fps > 0.0 {
        Ok(fps)
    } else {
        bail!(
            "video {} does not report its frame rate: set `fps` in the config",
            cfg.video.display()
        )
    }
}

/// Fails early when the attitude log does not cover the frames to label.
fn check_coverage(cfg: &LabelConfig, log: &AttitudeLog, fps: f64, end: u64) -> Result<()> {
    let (Some(a), Some(b)) = (log.samples().first(), log.samples().last()) else {
        return Ok(());
    };
    let t_first = frame_time_ns(cfg.t0_ns, fps, cfg.start_frame);
    let t_last = frame_time_ns(cfg.t0_ns, fps, end.saturating_sub(1));
    if t_first < a.t_ns || t_last > b.t_ns {
        bail!(
            "attitude log {} covers {}..={} ns, but frames {}..{} of {} are captured at {}..={} ns \
             (is the log shorter than the video, or is t0_ns wrong?)",
            log_path(cfg).display(),
            a.t_ns,
            b.t_ns,
            cfg.start_frame,
            end,
            cfg.video.display(),
            t_first,
            t_last
        );
    }
    Ok(())
}

fn log_path(cfg: &LabelConfig) -> &Path {
    match &cfg.attitude {
        AttitudeSource::Generic { path } | AttitudeSource::Authors { path, .. } => path,
    }
}

/// Pass 1: candidates of the frames `[start, end)` (merged), and the number of frames read.
fn collect_candidates(
    cfg: &LabelConfig,
    cap: &mut VideoCapture,
    end: Option<u64>,
    size: (u32, u32),
    pb: &ProgressBar,
) -> Result<(Vec<Vec<Candidate>>, u64)> {
    let mut motion = MotionDetector::new(&cfg.motion)?;
    let merge = cfg.merge_distance_fraction * f64::from(size.0.min(size.1));
    let mut frame = Mat::default();
    let mut out = Vec::new();
    let mut k = 0u64;
    while end.is_none_or(|e| k < e) {
        if !cap
            .read(&mut frame)
            .with_context(|| format!("reading frame {k} of {}", cfg.video.display()))?
            || frame.empty()
        {
            break;
        }
        let (w, h) = (frame.cols(), frame.rows());
        if (w as u32, h as u32) != size {
            bail!(
                "{}: frame {k} is {w}x{h}, the camera model is for {}x{}",
                cfg.video.display(),
                size.0,
                size.1
            );
        }
        let blobs = motion.detect(&frame)?;
        if k >= cfg.start_frame {
            let cands: Vec<Candidate> = blobs.iter().map(Candidate::from).collect();
            out.push(merge_close(&cands, merge));
        }
        k += 1;
        pb.inc(1);
    }
    Ok((out, k))
}

/// The trajectory over the candidate frames: from the configured pixel, or from the largest
/// blob of the first frame that has one.
fn track(cfg: &LabelConfig, cands: &[Vec<Candidate>]) -> Vec<TrackedFrame> {
    let params = cfg.track.params();
    match cfg.init.pixel {
        Some([u, v]) => associate(cands, (u, v), &params),
        None => {
            let Some(i) = cands.iter().position(|c| !c.is_empty()) else {
                return vec![TrackedFrame::Missing; cands.len()];
            };
            let start = largest(&cands[i]).map_or((0.0, 0.0), |c| (c.u, c.v));
            let mut out = vec![TrackedFrame::Missing; i];
            out.extend(associate(&cands[i..], start, &params));
            out
        }
    }
}

/// Labels one recording (see the module documentation).
pub fn run_label(cfg: &LabelConfig, opts: &LabelOptions) -> Result<LabelReport> {
    let geometry = CameraGeometry::from_config(&cfg.model)?;
    let size = geometry.size();
    dataset::check_output(&cfg.output.dir, opts.force)?;
    let mut cap = open_video(&cfg.video)?;
    let fps = frame_rate(cfg, &cap)?;
    let log = read_log(&cfg.attitude, cfg.t0_ns)?;
    let count = cap.get(videoio::CAP_PROP_FRAME_COUNT).unwrap_or(0.0);
    let known = (count.is_finite() && count >= 1.0).then_some(count as u64);
    let end = match (cfg.end_frame, known) {
        (Some(e), Some(n)) => Some(e.min(n)),
        (e, n) => e.or(n),
    };
    if let Some(end) = end {
        if end <= cfg.start_frame {
            bail!(
                "{} has {end} frames; start_frame {} is past its end",
                cfg.video.display(),
                cfg.start_frame
            );
        }
        check_coverage(cfg, &log, fps, end)?;
    }

    let started = Instant::now();
    let pb = frame_bar(end.unwrap_or(0), opts.show_progress, "motion");
    let (cands, frames_read) = collect_candidates(cfg, &mut cap, end, size, &pb)?;
    pb.finish_and_clear();
    let tracked = track(cfg, &cands);
    let fov_model = cfg.model.fov_model();
    let labeler = WeakLabeler {
        log: &log,
        geometry: &geometry,
        fov_model,
        gimbal_from_cam: gimbal_from_cam(cfg.gimbal_from_cam_rpy_deg),
        boxes: &cfg.boxes,
        t0_ns: cfg.t0_ns,
        fps,
        size,
    };
    let labels: Vec<Option<FrameLabel>> = labeler.label(&tracked, cfg.start_frame)?;
    let pass1_s = started.elapsed().as_secs_f64();
    drop(cap);

    let started = Instant::now();
    let cap = open_video(&cfg.video)?;
    let dataset = dataset::write(cfg, opts, cap, &labels, fps, size, frames_read)?;
    let pass2_s = started.elapsed().as_secs_f64();
    let count = |f: fn(&TrackedFrame) -> bool| tracked.iter().filter(|t| f(t)).count() as u64;
    Ok(LabelReport {
        frames_read,
        frames_considered: tracked.len() as u64,
        detected: count(|t| matches!(t, TrackedFrame::Detected { .. })),
        interpolated: count(|t| matches!(t, TrackedFrame::Interpolated { .. })),
        missing: count(|t| matches!(t, TrackedFrame::Missing)),
        dataset,
        pass1_s,
        pass2_s,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cfg(pixel: Option<[f64; 2]>) -> LabelConfig {
        toml::from_str::<LabelConfig>(&format!(
            r#"video = "v.avi"
[attitude]
format = "generic"
path = "imu.csv"
[model]
kind = "fov"
fov_x_deg = 40.0
fov_y_deg = 22.5
width = 640
height = 360
[init]
{}
[output]
dir = "out"
"#,
            pixel.map_or(String::new(), |[u, v]| format!("pixel = [{u}, {v}]"))
        ))
        .unwrap()
    }

    #[test]
    fn without_a_start_pixel_the_largest_blob_of_the_first_frame_with_one_is_followed() {
        let c = |u: f64, area: f64| Candidate { u, v: 100.0, area };
        // Frames 0–1 empty; from frame 2 a big target moving right and a small bird.
        let frames: Vec<Vec<Candidate>> = (0..6)
            .map(|k| match k {
                0 | 1 => vec![],
                k => vec![c(300.0 + k as f64, 90.0), c(50.0 - k as f64, 20.0)],
            })
            .collect();
        let auto = track(&cfg(None), &frames);
        assert_eq!(auto[..2], [TrackedFrame::Missing, TrackedFrame::Missing]);
        assert!(auto[2..]
            .iter()
            .all(|t| t.position().is_some_and(|(u, _, _)| u > 300.0)));
        // A start pixel near the bird follows the bird instead.
        let manual = track(&cfg(Some([48.0, 100.0])), &frames);
        assert!(manual[2..]
            .iter()
            .all(|t| t.position().is_some_and(|(u, _, _)| u < 50.0)));
    }

    #[test]
    fn label_configs_reject_bad_values_and_resolve_paths_next_to_the_file() {
        let dir = std::env::temp_dir().join(format!("tiltfuse-labelcfg-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let text = toml::to_string(&cfg(None)).unwrap();
        let p = dir.join("rec.toml");
        std::fs::write(&p, &text).unwrap();
        let c = LabelConfig::load(&p).unwrap();
        assert_eq!(c.video, dir.join("v.avi"));
        assert_eq!(c.output.dir, dir.join("out"));
        std::fs::write(&p, text.replace("train = 0.7", "train = 0.9")).unwrap();
        let err = LabelConfig::load(&p).unwrap_err().to_string();
        assert!(
            err.contains("rec.toml") && err.contains("sum to 1"),
            "{err}"
        );
    }
}
