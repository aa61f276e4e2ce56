//! `edge-node`: the camera-side process — capture, detect (YOLO-OBB or motion), extract tilt,
//! publish observations over Zenoh; `config` prints the resolved configuration.

use anyhow::{Context, Result};
use clap::{Parser, Subcommand};
use edge_node::config::EdgeConfig;
use edge_node::node::{run, NodeOptions};
use protocol::pacing::{Pacer, Stop};
use std::path::PathBuf;

#[derive(Parser)]
#[command(name = "edge-node", version, about = "tiltfuse camera-side node")]
struct Cli {
    /// Log lines as text (coloured only on a terminal) or as JSON objects.
    #[arg(long, global = true, value_enum, default_value_t)]
    log_format: protocol::transport::LogFormat,
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Capture, detect and publish observations until the source ends or SIGINT/SIGTERM.
    Run {
        /// The node's TOML configuration.
        #[arg(long)]
        config: PathBuf,
        /// Print observations as JSON lines on stdout instead of publishing them.
        #[arg(long)]
        dry_run: bool,
        /// Write a video with the detections drawn.
        #[arg(long)]
        annotate: Option<PathBuf>,
        /// Also write the observations to this CSV (the fusion center's replay input).
        #[arg(long)]
        observations_out: Option<PathBuf>,
        /// Stop after this many processed frames.
        #[arg(long)]
        max_frames: Option<u64>,
        /// With `[roi]`: take the track from this estimates CSV (`fusion-center replay
        /// --estimates-out`, `sim-net run`) instead of subscribing to the site's track.
        #[arg(long)]
        track_csv: Option<PathBuf>,
        /// With `--track-csv`: a row becomes known this long after its time (the loop's latency).
        #[arg(long, default_value_t = 0.1)]
        track_delay: f64,
        #[command(flatten)]
        zenoh: protocol::transport::ZenohArgs,
    },
    /// Score an observations CSV of a camera rendered by `sim-net render` against the
    /// render's truth: detection rate, centre, roll and pitch-magnitude errors.
    Evaluate {
        /// `<ID>-camera.json` of the render.
        #[arg(long)]
        camera_json: PathBuf,
        /// `<ID>-truth.csv` of the render.
        #[arg(long)]
        truth: PathBuf,
        /// The edge node's `--observations-out` file.
        #[arg(long)]
        observations: PathBuf,
        /// Drones spanning fewer pixels are not counted as visible.
        #[arg(long, default_value_t = 16.0)]
        min_span: f64,
        /// Print one JSON object (detection_rate, center_err_median_px, roll_err_median_deg,
        /// pitch_abs_err_median_deg, false_alarms, visible, detected, fps) on stdout, the text
        /// on stderr.
        #[arg(long)]
        json: bool,
        /// The edge node's measured processing rate (frames/s) to include in the JSON.
        #[arg(long)]
        fps: Option<f64>,
    },
    /// Write the edge-node configuration for a camera rendered by `sim-net render`: its video
    /// (`<ID>.avi` beside the JSON), lens, nominal pose and start time, and a detector; checked
    /// by loading it back.
    RenderConfig {
        /// `<ID>-camera.json` of the render.
        #[arg(long)]
        camera_json: PathBuf,
        /// `yolo` (the ONNX model of `--model`) or `motion`.
        #[arg(long, default_value = "yolo")]
        detector: String,
        /// The YOLO-OBB ONNX model.
        #[arg(long, default_value = "models/drone-obb-640.onnx")]
        model: PathBuf,
        /// Where to write the TOML.
        #[arg(long)]
        out: PathBuf,
        /// Add a closed-loop `[roi]` with this YOLO-OBB model for the crops (defaults for the
        /// rest).
        #[arg(long)]
        roi_model: Option<PathBuf>,
    },
    /// Weak-prior auto-labeling (paper section 3): a recorded video with its gimbal and UAV
    /// attitude log becomes a YOLO-OBB dataset (images, labels, data.yaml, labels.csv,
    /// absolute.csv, contact sheet, optional preview).
    Label {
        /// The recording's TOML (see deploy/edge/label.toml).
        #[arg(long)]
        config: PathBuf,
        /// Write the dataset here instead of the config's `output.dir`.
        #[arg(long)]
        out: Option<PathBuf>,
        /// Replace the output folder if it exists.
        #[arg(long)]
        force: bool,
        /// Also write preview.avi with the boxes drawn.
        #[arg(long)]
        preview: bool,
        /// Print the resolved configuration and exit.
        #[arg(long)]
        print_config: bool,
        /// No progress bars.
        #[arg(long)]
        quiet: bool,
    },
    /// Print the configuration with every default filled in.
    Config {
        /// The node's TOML configuration.
        #[arg(long)]
        config: PathBuf,
    },
}

fn main() -> Result<()> {
    let cli = Cli::parse();
    protocol::transport::init_logging(cli.log_format);
    match cli.command {
        Command::Evaluate {
            camera_json,
            truth,
            observations,
            min_span,
            json,
            fps,
        } => {
            let q = edge_node::evaluate::evaluate(&camera_json, &truth, &observations, min_span)?;
            let name = camera_json
                .file_name()
                .map(|n| n.to_string_lossy().replace("-camera.json", ""))
                .unwrap_or_default();
            let text = edge_node::evaluate::format_quality(&name, &q, min_span);
            if json {
                // The paragraph for people on stderr, the JSON object alone on stdout.
                eprint!("{text}");
                let finite = |x: f64| x.is_finite().then_some(x);
                let v = serde_json::json!({
                    "detection_rate": q.rate(),
                    "center_err_median_px": finite(q.centre_error_px),
                    "roll_err_median_deg": finite(q.roll_error_deg),
                    "pitch_abs_err_median_deg": finite(q.pitch_abs_error_deg),
                    "false_alarms": q.false_alarms,
                    "visible": q.visible,
                    "detected": q.detected,
                    "min_span_px": min_span,
                    "fps": fps,
                });
                println!("{v}");
            } else {
                print!("{text}");
            }
        }
        Command::Label {
            config,
            out,
            force,
            preview,
            print_config,
            quiet,
        } => {
            let mut cfg = edge_node::label::config::LabelConfig::load(&config)?;
            if let Some(out) = out {
                cfg.output.dir = out;
            }
            cfg.output.preview |= preview;
            if print_config {
                print!(
                    "{}",
                    toml::to_string_pretty(&cfg).context("serialising the config")?
                );
                return Ok(());
            }
            let report = edge_node::label::pipeline::run_label(
                &cfg,
                &edge_node::label::pipeline::LabelOptions {
                    force,
                    show_progress: !quiet,
                },
            )
            .with_context(|| format!("labeling with {}", config.display()))?;
            print!("{}", report.format());
        }
        Command::RenderConfig {
            camera_json,
            detector,
            model,
            out,
            roi_model,
        } => {
            let cam = edge_node::evaluate::RenderedCamera::load(&camera_json)?;
            let mut detector = match detector.as_str() {
                "yolo" => {
                    let model = std::path::absolute(&model)
                        .with_context(|| format!("resolving {}", model.display()))?;
                    format!(
                        "[detector]\nkind = \"yolo\"\nmodel = {:?}\n",
                        model.display().to_string()
                    )
                }
                "motion" => "[detector]\nkind = \"motion\"\n".to_string(),
                other => anyhow::bail!("--detector must be yolo or motion, not `{other}`"),
            };
            if let Some(m) = roi_model {
                let m = std::path::absolute(&m)
                    .with_context(|| format!("resolving {}", m.display()))?;
                detector.push_str(&format!("[roi]\nmodel = {:?}\n", m.display().to_string()));
            }
            let video = camera_json.with_file_name(format!("{}.avi", cam.camera));
            let video = std::path::absolute(&video)
                .with_context(|| format!("resolving {}", video.display()))?;
            std::fs::write(&out, cam.edge_config(&video, &detector)?)
                .with_context(|| format!("writing {}", out.display()))?;
            EdgeConfig::load(&out).with_context(|| format!("checking {}", out.display()))?;
        }
        Command::Config { config } => {
            let cfg = EdgeConfig::load(&config)?;
            print!(
                "{}",
                toml::to_string_pretty(&cfg).context("serialising the config")?
            );
        }
        Command::Run {
            config,
            dry_run,
            annotate,
            observations_out,
            max_frames,
            track_csv,
            track_delay,
            mut zenoh,
        } => {
            anyhow::ensure!(
                track_delay.is_finite() && track_delay >= 0.0,
                "--track-delay must be finite and >= 0, got {track_delay}"
            );
            let track = track_csv
                .map(|path| {
                    protocol::files::read_estimates(&path)
                        .with_context(|| format!("reading the track {}", path.display()))
                        .map(|rows| edge_node::roi::TrackFeed::from_rows(rows, track_delay))
                })
                .transpose()?;
            let cfg = EdgeConfig::load(&config)?;
            // The command line wins over the config file's Zenoh section.
            if zenoh.zenoh_config.is_none() {
                zenoh.zenoh_config = cfg.zenoh.config.clone();
            }
            if zenoh.connect.is_empty() {
                zenoh.connect = cfg.zenoh.connect.clone();
            }
            if zenoh.listen.is_empty() {
                zenoh.listen = cfg.zenoh.listen.clone();
            }
            if zenoh.listen.is_empty() && zenoh.connect.is_empty() && zenoh.zenoh_config.is_none() {
                zenoh.connect.push("tcp/127.0.0.1:7447".to_string());
            }
            // SIGINT, SIGTERM and SIGHUP stop the node, through a tokio signal task.
            let stop = Stop::new();
            let _signals = Pacer::with_signals(stop.clone())?;
            let summary = run(
                &NodeOptions {
                    config: cfg,
                    zenoh,
                    dry_run,
                    annotate,
                    observations_out,
                    max_frames,
                    track,
                },
                stop,
            )?;
            let status = &summary.status;
            if let Some((crop_ms, full_ms)) = summary.roi_detect_ms {
                eprintln!(
                    "{}: roi: {} frames cropped, full scans {:?}, track refuted {} times; \
                     detector {crop_ms:.1} ms per crop, {full_ms:.1} ms per full scan",
                    status.camera, status.frames_roi, status.full_scans, status.roi_refutations
                );
            }
            eprintln!(
                "{}: processed {} frames ({} dropped, {} without pose of which {} pose_stale, {} with an extrapolated pose, {} read errors), {} detections, {} pose samples rejected",
                status.camera,
                status.frames_processed,
                status.frames_dropped,
                status.frames_without_pose,
                summary.poses.stale,
                summary.poses.extrapolated,
                status.read_errors,
                status.detections,
                status.poses_rejected
            );
        }
    }
    Ok(())
}
