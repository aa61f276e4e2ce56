//! Capture times of a video file come from the container's timestamps (`CAP_PROP_POS_MSEC`),
//! read from a file written here with OpenCV's `VideoWriter` at a non-default frame rate, and
//! the node stamps its observations with them.

use edge_node::capture_time::{RecordedClock, TimeBase};
use edge_node::config::{FileTimestamps, SourceConfig};
use edge_node::node::open_source;
use opencv::core::{Mat, Scalar, Size, CV_8UC3};
use opencv::prelude::*;
use opencv::videoio::{self, VideoWriter};
use std::path::{Path, PathBuf};
use std::process::Command;

const FPS: f64 = 12.5; // 80 ms per frame
const FRAMES: usize = 12;
const START_NS: i64 = 1_700_000_000_000_000_000;

fn temp_dir(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("tiltfuse-{name}-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// Writes `FRAMES` 64×48 frames at `FPS` with `fourcc` into `path`.
fn write_video(path: &Path, fourcc: [char; 4]) {
    let [a, b, c, d] = fourcc;
    let code = VideoWriter::fourcc(a, b, c, d).unwrap();
    let mut w =
        VideoWriter::new(path.to_str().unwrap(), code, FPS, Size::new(64, 48), true).unwrap();
    assert!(w.is_opened().unwrap(), "cannot write {}", path.display());
    for k in 0..FRAMES {
        let grey = 20.0 * k as f64;
        let frame = Mat::new_rows_cols_with_default(48, 64, CV_8UC3, Scalar::all(grey)).unwrap();
        w.write(&frame).unwrap();
    }
    w.release().unwrap();
}

fn file_source(path: &Path, fps: Option<f64>, timestamps: FileTimestamps) -> SourceConfig {
    SourceConfig::File {
        path: path.to_path_buf(),
        start_ns: Some(START_NS),
        fps,
        timestamps,
    }
}

/// Reads the file through the node's own source and clock: `(backend, POS_MSEC after each
/// read, capture times)`.
fn read_times(src: &SourceConfig) -> (String, Vec<f64>, Vec<i64>, TimeBase) {
    let mut cap = open_source(src).unwrap();
    let backend = cap.get_backend_name().unwrap_or_default();
    let mut clock = RecordedClock::new(src, &cap).unwrap();
    let (mut pos, mut times) = (Vec::new(), Vec::new());
    let mut frame = Mat::default();
    let mut k = 0u64;
    while cap.read(&mut frame).unwrap() && !frame.empty() {
        let ms = cap.get(videoio::CAP_PROP_POS_MSEC).unwrap();
        pos.push(ms);
        times.push(clock.at(k, Some(ms)));
        k += 1;
    }
    (backend, pos, times, clock.base())
}

#[test]
fn video_files_are_stamped_with_the_container_timestamps() {
    let dir = temp_dir("pos-msec");
    for (name, fourcc) in [
        ("mjpg.avi", ['M', 'J', 'P', 'G']),
        ("mp4v.mp4", ['m', 'p', '4', 'v']),
    ] {
        let path = dir.join(name);
        write_video(&path, fourcc);
        // The config's fps (30) is wrong on purpose: the container's 80 ms steps win.
        let (backend, pos, times, base) =
            read_times(&file_source(&path, Some(30.0), FileTimestamps::Auto));
        eprintln!("{name}: backend {backend}, CAP_PROP_POS_MSEC after each read: {pos:?}");
        assert_eq!(pos.len(), FRAMES, "{name}");
        for (k, ms) in pos.iter().enumerate() {
            assert!(
                (ms - 80.0 * k as f64).abs() < 1e-6,
                "{name}: frame {k} at {ms} ms"
            );
        }
        let expected: Vec<i64> = (0..FRAMES as i64)
            .map(|k| START_NS + k * 80_000_000)
            .collect();
        assert_eq!(times, expected, "{name}");
        assert_eq!(base, TimeBase::Container, "{name}");
        // Forced to the frame rate: start + k/30.
        let (_, _, times, base) =
            read_times(&file_source(&path, Some(30.0), FileTimestamps::FrameRate));
        assert_eq!(base, TimeBase::FrameRate);
        assert_eq!(times[3], START_NS + 100_000_000, "{name}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// A config for the 64×48 test video with `source` and `extra` tables.
fn node_config(dir: &Path, source: &str, extra: &str) -> PathBuf {
    let config = dir.join("cam.toml");
    std::fs::write(
        &config,
        format!(
            r#"camera = "cam1"
[source]
{source}
{extra}
[model]
kind = "fov"
fov_x_deg = 40.0
fov_y_deg = 30.0
width = 64
height = 48
[extrinsics]
kind = "fixed"
position = [0.0, 0.0, -2.0]
[detector]
kind = "motion"
"#
        ),
    )
    .unwrap();
    config
}

/// Runs `edge-node run --dry-run` with `config` and `args`: the observations' capture times
/// and the log.
fn dry_run(config: &Path, args: &[&str]) -> (Vec<i64>, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_edge-node"))
        .args(["run", "--dry-run", "--config"])
        .arg(config)
        .args(args)
        .output()
        .unwrap();
    let log = String::from_utf8_lossy(&out.stderr).into_owned();
    assert!(out.status.success(), "{log}");
    let times = String::from_utf8_lossy(&out.stdout)
        .lines()
        .map(|l| {
            let v: serde_json::Value = serde_json::from_str(l).unwrap();
            v["t_capture"]
                .as_i64()
                .unwrap_or_else(|| panic!("no t_capture in {l}"))
        })
        .collect();
    (times, log)
}

/// End to end: `edge-node run --dry-run` on the file publishes observations whose capture
/// times are the container's, and says so in the log.
#[test]
fn the_node_publishes_container_capture_times() {
    let dir = temp_dir("pos-msec-run");
    let video = dir.join("cam.avi");
    write_video(&video, ['M', 'J', 'P', 'G']);
    let source = format!(
        "kind = \"file\"\npath = \"{}\"\nstart_ns = {START_NS}\nfps = 30.0",
        video.display()
    );
    let (times, log) = dry_run(&node_config(&dir, &source, ""), &[]);
    let expected: Vec<i64> = (0..FRAMES as i64)
        .map(|k| START_NS + k * 80_000_000)
        .collect();
    assert_eq!(times, expected);
    assert!(log.contains("container's timestamps"), "{log}");
    let _ = std::fs::remove_dir_all(&dir);
}

/// End to end: a live source (a stream URL; here the file opened as one) is stamped with the
/// host clock when the frame was read minus `capture.latency_s`.
#[test]
fn a_live_source_is_stamped_with_the_host_clock_minus_the_latency() {
    let dir = temp_dir("latency-run");
    let video = dir.join("cam.avi");
    write_video(&video, ['M', 'J', 'P', 'G']);
    let source = format!("kind = \"url\"\nurl = \"{}\"", video.display());
    let config = node_config(&dir, &source, "[capture]\nlatency_s = 2.5");
    let before = protocol::CaptureTime::now().ns();
    let (times, log) = dry_run(&config, &["--max-frames", "3"]);
    let after = protocol::CaptureTime::now().ns();
    assert_eq!(times.len(), 3, "{log}");
    for t in times {
        assert!(
            (before - 2_500_000_000..=after - 2_500_000_000).contains(&t),
            "{t} not 2.5 s before [{before}, {after}]"
        );
    }
    assert!(log.contains("host clock"), "{log}");
    let _ = std::fs::remove_dir_all(&dir);
}
