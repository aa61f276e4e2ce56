//! `sim-net`: run seeded scenarios and print the paper's table, score estimates files, print a
//! resolved scenario.

use anyhow::{Context, Result};
use clap::{Parser, Subcommand};
use protocol::files::{read_estimate_tracks, read_truth_targets};
use protocol::pacing::{Pacer, Stop};
use sim_net::cameras::{run_cameras, CameraOptions};
use sim_net::impair::ImpairmentConfig;
use sim_net::run::{format_table, run_scenario};
use sim_net::scenario::Scenario;
use sim_net::truth::TruthSeries;
use std::io::IsTerminal;
use std::path::PathBuf;

/// `none`, `demo` or a TOML file of an impairment configuration.
fn load_impairment(spec: &str) -> Result<ImpairmentConfig> {
    match spec {
        "none" => Ok(ImpairmentConfig::default()),
        "demo" => Ok(ImpairmentConfig::demo_profile()),
        path => {
            let text = std::fs::read_to_string(path).with_context(|| format!("reading {path}"))?;
            toml::from_str(&text).with_context(|| format!("parsing {path}"))
        }
    }
}

/// A scenario with the command line's duration and seed overrides, validated again.
fn load_scenario(
    path: &std::path::Path,
    duration: Option<f64>,
    seed: Option<u64>,
) -> Result<Scenario> {
    let mut sc = Scenario::load(path)?;
    if let Some(d) = duration {
        sc.duration_s = d;
    }
    if let Some(s) = seed {
        sc.seed = s;
    }
    sc.validate().context("after command-line overrides")?;
    Ok(sc)
}

#[derive(Parser)]
#[command(name = "sim-net", version, about = "tiltfuse simulation harness")]
struct Cli {
    /// Log lines as text (coloured only on a terminal) or as JSON objects.
    #[arg(long, global = true, value_enum, default_value_t)]
    log_format: protocol::transport::LogFormat,
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Simulate a scenario, run every filter variant on the same data, print the table.
    Run {
        /// Scenario TOML.
        #[arg(long)]
        scenario: PathBuf,
        /// Override the scenario duration (s).
        #[arg(long)]
        duration: Option<f64>,
        /// Override the scenario seed.
        #[arg(long)]
        seed: Option<u64>,
        /// Output folder for CSV files, figures and the table.
        #[arg(long, default_value = "out/run")]
        out: PathBuf,
    },
    /// Run the scenario suite: baseline, default tilt, oracle (best fixed process noise by a
    /// grid search against truth) and tuned (from the observations alone) per scenario;
    /// prints the table and writes `DIR/suite.csv`.
    Suite {
        /// Folder of scenario files.
        #[arg(long, default_value = "sim-net/scenarios/suite")]
        scenarios: PathBuf,
        /// Override every scenario's duration (s).
        #[arg(long)]
        duration: Option<f64>,
        /// Skip the truth-free tuning (faster).
        #[arg(long)]
        no_tune: bool,
        /// Use this fusion.toml's `[filter]` for every scenario instead of the scenarios' own.
        #[arg(long)]
        config: Option<PathBuf>,
        /// Worker threads.
        #[arg(long, default_value_t = 2)]
        threads: usize,
        /// Horizontal PSD factors of the IMM bank run beside the configured filter
        /// (comma-separated, quiet first); default: the configuration's `[filter.process.imm]`.
        #[arg(long, value_delimiter = ',')]
        imm_psd_factors: Option<Vec<f64>>,
        /// Vertical PSD factors of the IMM bank, one per model (comma-separated).
        #[arg(long, value_delimiter = ',')]
        imm_vertical_factors: Option<Vec<f64>>,
        /// Mean model sojourn of the IMM bank (s).
        #[arg(long)]
        imm_sojourn: Option<f64>,
        /// Output folder.
        #[arg(long, default_value = "out/suite")]
        out: PathBuf,
    },
    /// Score an estimates CSV against a truth CSV: the prediction error, and GOSPA with ID
    /// switches and per-target errors where the truth holds several targets (`target_id`) or
    /// the estimates several tracks (`track_id`).
    Score {
        /// Truth CSV.
        #[arg(long)]
        truth: PathBuf,
        /// Estimates CSV.
        #[arg(long)]
        estimates: PathBuf,
        /// GOSPA cut-off distance c (m).
        #[arg(long, default_value_t = 10.0)]
        gospa_c: f64,
        /// GOSPA order p.
        #[arg(long, default_value_t = 2.0)]
        gospa_p: f64,
        /// Prediction horizon τ (s) the estimates were made for (checked against the file).
        #[arg(long, default_value_t = 0.5)]
        horizon: f64,
        /// Seconds after the first truth sample excluded from scoring.
        #[arg(long, default_value_t = 10.0)]
        warmup: f64,
    },
    /// Publish a scenario's simulated observations over Zenoh as virtual cameras.
    Cameras {
        /// Scenario TOML.
        #[arg(long)]
        scenario: PathBuf,
        /// Playback speed (1 = real time; the fusion center works on capture time).
        #[arg(long, default_value_t = 1.0)]
        speed: f64,
        /// Only this camera (one process per camera).
        #[arg(long)]
        camera: Option<String>,
        /// Network impairment: `none`, `demo`, or a TOML file with an `ImpairmentConfig`.
        #[arg(long, default_value = "none")]
        impairment: String,
        /// Site (key segment).
        #[arg(long, default_value = "default")]
        site: String,
        /// Wait for these fusion-center nodes' status before publishing (repeatable).
        #[arg(long)]
        wait_for: Vec<String>,
        /// Record injected impairment events to this MCAP file.
        #[arg(long)]
        record: Option<PathBuf>,
        /// Start this many seconds into the scenario (resume after a restart).
        #[arg(long, default_value_t = 0.0)]
        skip: f64,
        /// Start where the fusion center's track is (a camera restarted mid-run rejoins the
        /// others): wait for a track on the site's track topic once ready, then begin just
        /// after its capture time. Overrides --skip.
        #[arg(long, conflicts_with = "skip")]
        resume_with_track: bool,
        /// Sign each camera's observations with `DIR/<camera>.key` (`fusion-center keygen`).
        #[arg(long, value_name = "DIR")]
        signing_keys: Option<PathBuf>,
        #[command(flatten)]
        zenoh: protocol::transport::ZenohArgs,
    },
    /// Apply the harness's network impairment to real traffic: `<from>/**` → `<to>/**`.
    Proxy {
        /// Key prefix to subscribe under, e.g. `tiltfuse/raw`.
        #[arg(long)]
        from: String,
        /// Key prefix to re-publish under, e.g. `tiltfuse/default`.
        #[arg(long)]
        to: String,
        /// Network impairment: `none`, `demo`, or a TOML file.
        #[arg(long, default_value = "demo")]
        impairment: String,
        /// Seed of the impairment.
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Stop after this many seconds.
        #[arg(long)]
        duration: Option<f64>,
        #[command(flatten)]
        zenoh: protocol::transport::ZenohArgs,
    },
    /// The main job: fusion centers (tilt and baseline) and the three virtual cameras over Zenoh
    /// on loopback with the default impairment; prints the table, loss accounting, latencies.
    Demo {
        /// Scenario TOML (default: the built-in default scenario). One with extra targets
        /// (`[[target]]`) also runs the multi-target tracker in both fusion centers and prints
        /// its table.
        #[arg(long)]
        scenario: Option<PathBuf>,
        /// Override the scenario duration (s).
        #[arg(long)]
        duration: Option<f64>,
        /// Playback speed (default 4× real time).
        #[arg(long, default_value_t = 4.0)]
        speed: f64,
        /// Network impairment: `none`, `demo` (default), or a TOML file.
        #[arg(long, default_value = "demo")]
        impairment: String,
        /// Output folder.
        #[arg(long, default_value = "out/demo")]
        out: PathBuf,
        /// Serve the tilt fusion center's live view for Foxglove (Open connection → Foxglove
        /// WebSocket → `ws://IP:PORT`), on 127.0.0.1:8765 unless an address is given.
        #[arg(long, value_name = "IP:PORT", num_args = 0..=1, default_missing_value = "127.0.0.1:8765")]
        foxglove: Option<std::net::SocketAddr>,
    },
    /// Sustained observations per second one fusion-center process absorbs with no loss, end
    /// to end over Zenoh on loopback (recording on), at each playback speed.
    Throughput {
        /// Scenario TOML (default: the built-in default scenario).
        #[arg(long)]
        scenario: Option<PathBuf>,
        /// Override the scenario duration (s of capture time).
        #[arg(long, default_value_t = 3600.0)]
        duration: f64,
        /// Playback speeds, comma-separated (one fusion-center run each).
        #[arg(long, value_delimiter = ',', default_value = "100,300,600,900")]
        speeds: Vec<f64>,
        /// Run the fusion center without its MCAP recording.
        #[arg(long)]
        no_record: bool,
        /// Output folder.
        #[arg(long, default_value = "out/throughput")]
        out: PathBuf,
    },
    /// Soak: many virtual cameras through one fusion-center process in real time for a long
    /// run; prints the loss accounting, the process's memory at start and end, and latency.
    Soak {
        /// Base scenario (trajectory, noise; its cameras are replaced by a ring of cameras).
        #[arg(long)]
        scenario: Option<PathBuf>,
        /// Virtual cameras.
        #[arg(long, default_value_t = 100)]
        cameras: usize,
        /// Frame rate of every camera (Hz).
        #[arg(long, default_value_t = 30.0)]
        rate_hz: f64,
        /// Length of the run (s, real time).
        #[arg(long, default_value_t = 600.0)]
        duration: f64,
        /// Bernoulli loss injected on every link (the only loss allowed).
        #[arg(long, default_value_t = 0.0)]
        loss: f64,
        /// Run the fusion center without its MCAP recording.
        #[arg(long)]
        no_record: bool,
        /// Rotate the fusion center's recording (its `--record-rotate`: `1m`, `256MiB`, …);
        /// without it the soak records one file, whose in-memory indexes grow with the run.
        #[arg(long, conflicts_with = "no_record", value_name = "TIME|SIZE")]
        record_rotate: Option<fusion_center::record::RotateAt>,
        /// Let the virtual cameras drop when their Zenoh queue is congested, as deployed
        /// cameras do (by default they block, so that only the fusion center's losses count).
        #[arg(long)]
        drop_when_congested: bool,
        /// Cap the TCP buffers between the cameras and the fusion center (bytes: the fusion
        /// center's receive buffer, the cameras' send buffer), as a constrained link has: a
        /// stalled fusion center then congests the cameras' queues within milliseconds
        /// instead of after Linux's autotuned buffers (up to tens of MB) have filled.
        #[arg(long, value_name = "BYTES")]
        socket_buffer: Option<u32>,
        /// Output folder.
        #[arg(long, default_value = "out/soak")]
        out: PathBuf,
    },
    /// Render what one camera of a scenario sees to an MJPG video plus its truth, camera
    /// description and poses (inputs of the edge-node detector tests).
    Render {
        /// Scenario TOML.
        #[arg(long)]
        scenario: PathBuf,
        /// Camera id in the scenario.
        #[arg(long)]
        camera: String,
        /// Output folder: `<ID>.avi`, `<ID>-truth.csv`, `<ID>-camera.json`, `<ID>-pose.csv`,
        /// `truth.csv`, and the attitude logs `<ID>-imu.csv` and `Msg_<ID>.csv`.
        #[arg(long)]
        out: PathBuf,
        /// Image width (px).
        #[arg(long, default_value_t = 640)]
        width: u32,
        /// Image height (px).
        #[arg(long, default_value_t = 360)]
        height: u32,
        /// Override the scenario duration (s).
        #[arg(long)]
        duration: Option<f64>,
        /// Physical span of the drone (m): the long side of its box.
        #[arg(long, default_value_t = 1.0)]
        span_m: f64,
        /// Override the scenario seed (trajectory and appearance).
        #[arg(long)]
        seed: Option<u64>,
        /// Hide the drone in a capture-time window `START_S:END_S` after the scenario start
        /// (repeatable).
        #[arg(long)]
        occlude: Vec<sim_net::render::Occlusion>,
    },
    /// Print a scenario with every default filled in.
    Config {
        /// Scenario TOML.
        #[arg(long)]
        scenario: PathBuf,
    },
}

fn main() -> Result<()> {
    let cli = Cli::parse();
    protocol::transport::init_logging(cli.log_format);
    match cli.command {
        Command::Run {
            scenario,
            duration,
            seed,
            out,
        } => {
            let sc = load_scenario(&scenario, duration, seed)?;
            let report = run_scenario(&sc, Some(&out), std::io::stderr().is_terminal())?;
            print!("{}", format_table(&report));
            println!("\nWrote observations.csv, truth.csv, estimates-*.csv, figures and results.txt to {}", out.display());
        }
        Command::Suite {
            scenarios,
            duration,
            no_tune,
            config,
            threads,
            imm_psd_factors,
            imm_sojourn,
            imm_vertical_factors,
            out,
        } => {
            let filter = match config {
                Some(path) => Some(fusion_center::config::FusionConfig::load(&path)?.filter),
                None => None,
            };
            let opts = sim_net::suite::SuiteOptions {
                duration_s: duration,
                tune: !no_tune,
                threads,
                filter,
                imm: imm_override(imm_psd_factors, imm_vertical_factors, imm_sojourn),
                ..Default::default()
            };
            let n = sim_net::suite::scenario_files(&scenarios)?.len() as u64;
            let pb = sim_net::run::bar(n, std::io::stderr().is_terminal(), "suite");
            let rows = sim_net::suite::run_suite(&scenarios, &opts, |name| {
                pb.set_message(name.to_string());
                pb.inc(1);
            })?;
            pb.finish_and_clear();
            std::fs::create_dir_all(&out).with_context(|| format!("creating {}", out.display()))?;
            let csv = out.join("suite.csv");
            std::fs::write(&csv, sim_net::suite::format_csv(&rows))
                .with_context(|| format!("writing {}", csv.display()))?;
            let table = sim_net::suite::format_table(&rows);
            std::fs::write(out.join("suite.txt"), &table)
                .with_context(|| format!("writing {}", out.display()))?;
            print!("{table}");
            println!("\nWrote {}", csv.display());
        }
        Command::Score {
            truth,
            estimates,
            gospa_c,
            gospa_p,
            horizon,
            warmup,
        } => score_command(&truth, &estimates, gospa_c, gospa_p, horizon, warmup)?,
        Command::Cameras {
            scenario,
            speed,
            camera,
            impairment,
            site,
            wait_for,
            record,
            skip,
            resume_with_track,
            signing_keys,
            mut zenoh,
        } => {
            let sc = Scenario::load(&scenario)?;
            if zenoh.listen.is_empty() && zenoh.connect.is_empty() && zenoh.zenoh_config.is_none() {
                zenoh.connect.push("tcp/127.0.0.1:7447".to_string());
            }
            let pacer = Pacer::with_signals(Stop::new())?;
            let opts = CameraOptions {
                site,
                speed,
                only_camera: camera,
                impairment: load_impairment(&impairment)?,
                zenoh,
                wait_for,
                record,
                skip_s: skip,
                resume_with_track,
                signing_keys,
                block_when_congested: false,
            };
            for r in run_cameras(&sc, &opts, &pacer)?.links {
                println!(
                    "{}: sent {} on wire {} duplicated {} dropped {:?}",
                    r.camera, r.sent, r.delivered, r.duplicated, r.dropped
                );
            }
        }
        Command::Proxy {
            from,
            to,
            impairment,
            seed,
            duration,
            zenoh,
        } => {
            let pacer = Pacer::with_signals(Stop::new())?;
            let opts = sim_net::proxy::ProxyOptions {
                from,
                to,
                impairment: load_impairment(&impairment)?,
                seed,
                zenoh,
                duration_s: duration,
            };
            for r in sim_net::proxy::run_proxy(&opts, &pacer)? {
                println!(
                    "{}: received {} forwarded {} duplicated {} dropped {:?}",
                    r.camera, r.sent, r.delivered, r.duplicated, r.dropped
                );
            }
        }
        Command::Demo {
            scenario,
            duration,
            speed,
            impairment,
            out,
            foxglove,
        } => {
            let mut sc = match &scenario {
                Some(p) => Scenario::load(p)?,
                None => sim_net::demo::default_scenario()?,
            };
            if let Some(d) = duration {
                sc.duration_s = d;
            }
            sc.validate()?;
            anyhow::ensure!(speed > 0.0 && speed.is_finite(), "--speed must be positive");
            eprintln!(
                "tiltfuse demo: 2 fusion centers + {} virtual cameras over Zenoh on loopback, {:.0} s of scenario at {speed}x (about {:.0} s)",
                sc.cameras.len(),
                sc.duration_s,
                sc.duration_s / speed
            );
            let opts = sim_net::demo::DemoOptions {
                scenario: sc,
                speed,
                impairment: load_impairment(&impairment)?,
                out: out.clone(),
                fusion_center: sim_net::demo::sibling_fusion_center()?,
                foxglove,
            };
            if let Some(addr) = foxglove {
                let url = if addr.port() == 0 {
                    "the ws:// address the tilt fusion center logs".to_string()
                } else {
                    format!("ws://{addr}")
                };
                eprintln!(
                    "live view of the tilt fusion center: in Foxglove, Open connection → Foxglove WebSocket → {url}"
                );
            }
            let report = sim_net::demo::run_demo(&opts)?;
            print!("{}", sim_net::demo::format_demo(&report));
            println!(
                "\nWrote recordings (MCAP), estimates, received observations and results.txt to {}",
                out.display()
            );
        }
        Command::Throughput {
            scenario,
            duration,
            speeds,
            no_record,
            out,
        } => {
            let mut sc = match scenario {
                Some(p) => Scenario::load(&p)?,
                None => sim_net::demo::default_scenario()?,
            };
            sc.duration_s = duration;
            sc.validate()?;
            let opts = sim_net::throughput::ThroughputOptions {
                scenario: sc,
                speeds,
                out: out.clone(),
                fusion_center: sim_net::demo::sibling_fusion_center()?,
                record: !no_record,
            };
            let rows = sim_net::throughput::run_throughput(&opts)?;
            let table = sim_net::throughput::format_throughput(&rows);
            print!("{table}");
            std::fs::write(out.join("throughput.txt"), &table)
                .with_context(|| format!("writing {}", out.display()))?;
        }
        Command::Soak {
            scenario,
            cameras,
            rate_hz,
            duration,
            loss,
            no_record,
            record_rotate,
            drop_when_congested,
            socket_buffer,
            out,
        } => {
            let sc = match scenario {
                Some(p) => Scenario::load(&p)?,
                None => sim_net::demo::default_scenario()?,
            };
            let opts = sim_net::soak::SoakOptions {
                scenario: sc,
                cameras,
                rate_hz,
                duration_s: duration,
                loss,
                record: !no_record,
                record_rotate,
                drop_when_congested,
                socket_buffer,
                out: out.clone(),
                fusion_center: sim_net::demo::sibling_fusion_center()?,
            };
            eprintln!(
                "soak: {cameras} cameras x {rate_hz} Hz for {duration} s (simulating the observations first)"
            );
            let report = sim_net::soak::run_soak(&opts)?;
            let text = sim_net::soak::format_soak(&report);
            print!("{text}");
            std::fs::write(out.join("soak.txt"), &text)
                .with_context(|| format!("writing {}", out.display()))?;
        }
        Command::Render {
            scenario,
            camera,
            out,
            width,
            height,
            duration,
            span_m,
            seed,
            occlude,
        } => {
            let sc = load_scenario(&scenario, duration, seed)?;
            let opts = sim_net::render::RenderOptions {
                camera,
                out,
                width,
                height,
                span_m,
                occlusions: occlude,
                show_progress: std::io::stderr().is_terminal(),
            };
            let report = sim_net::render::render(&sc, &opts)
                .with_context(|| format!("rendering {}", scenario.display()))?;
            print!("{}", sim_net::render::format_report(&report));
        }
        Command::Config { scenario } => {
            let sc = Scenario::load(&scenario)?;
            print!(
                "{}",
                toml::to_string_pretty(&sc).context("serialising the scenario")?
            );
        }
    }
    Ok(())
}

/// The suite's IMM bank from the `--imm-*` options: `None` when none is given (each
/// scenario's own `[filter.process.imm]`), else the default bank with the given fields.
fn imm_override(
    psd_factors: Option<Vec<f64>>,
    vertical_factors: Option<Vec<f64>>,
    sojourn_s: Option<f64>,
) -> Option<fusion_center::config::ImmConfig> {
    if psd_factors.is_none() && vertical_factors.is_none() && sojourn_s.is_none() {
        return None;
    }
    let mut imm = fusion_center::config::ImmConfig::default();
    if let Some(f) = psd_factors {
        // Factors given without vertical ones apply to both axes.
        imm.vertical_factors = vertical_factors.clone().unwrap_or_default();
        imm.psd_factors = f;
    }
    if let Some(v) = vertical_factors {
        imm.vertical_factors = v;
    }
    if let Some(s) = sojourn_s {
        imm.sojourn_s = s;
    }
    Some(imm)
}

/// `sim-net score`: the single-target table (one target, one unnamed track) or the
/// multi-target one, and GOSPA in both cases.
fn score_command(
    truth: &std::path::Path,
    estimates: &std::path::Path,
    gospa_c: f64,
    gospa_p: f64,
    horizon: f64,
    warmup: f64,
) -> Result<()> {
    use fusion_center::gospa::GospaParams;
    use fusion_center::score::targets::score_targets;
    let truths: std::collections::BTreeMap<u32, TruthSeries> = read_truth_targets(truth)?
        .into_iter()
        .map(|(id, samples)| (id, TruthSeries::new(samples)))
        .collect();
    let rows = read_estimate_tracks(estimates)?;
    let horizon_ns = (horizon * 1e9).round() as i64;
    if let Some(bad) = rows
        .iter()
        .map(|r| &r.row)
        .find(|r| (r.pred_t_ns - r.t_ns - horizon_ns).abs() > 1_000)
    {
        anyhow::bail!(
            "estimates row at t_ns {} predicts {} s ahead, not the --horizon {horizon} s",
            bad.t_ns,
            (bad.pred_t_ns - bad.t_ns) as f64 * 1e-9
        );
    }
    let start = truths
        .values()
        .filter_map(TruthSeries::span)
        .map(|s| s.0)
        .min()
        .context("the truth file has no rows")?;
    let from_ns = start + (warmup * 1e9) as i64;
    let params = GospaParams {
        c: gospa_c,
        p: gospa_p,
        ..GospaParams::default()
    };
    let multi = score_targets(&truths, &rows, from_ns, &params).context("GOSPA parameters")?;
    let single = truths.len() == 1 && rows.iter().all(|r| r.track_id.is_none());
    if single {
        if let Some(t) = multi.targets.first() {
            let s = t.score;
            println!("rows scored      {}", s.samples);
            println!("E_cum (m*s)      {:.3}", s.e_cum);
            println!("mean (m)         {:.3}", s.mean);
            println!("RMSE (m)         {:.3}", s.rmse);
            println!("p99 (m)          {:.3}", s.p99);
            println!("max (m)          {:.3}", s.max);
        }
    } else {
        use fusion_center::score::targets::UNNAMED_TRACK;
        let tracks: std::collections::BTreeSet<u32> = rows
            .iter()
            .map(|r| r.track_id.unwrap_or(UNNAMED_TRACK))
            .collect();
        let names = |ids: &[u32]| -> String {
            let v: Vec<String> = ids
                .iter()
                .map(|&t| {
                    if t == UNNAMED_TRACK {
                        "unnamed".to_string()
                    } else {
                        t.to_string()
                    }
                })
                .collect();
            format!("[{}]", v.join(", "))
        };
        println!(
            "targets {}, tracks {}, ID switches {}, tracks paired with no target {}",
            truths.len(),
            tracks.len(),
            multi.id_switches,
            names(&multi.unassigned_tracks)
        );
        println!("target  tracks                rows    E_cum (m*s)   mean (m)   RMSE (m)");
        for t in &multi.targets {
            println!(
                "{:<7} {:<20} {:>5} {:>14.3} {:>10.3} {:>10.3}",
                t.target,
                names(&t.tracks),
                t.score.samples,
                t.score.e_cum,
                t.score.mean,
                t.score.rmse
            );
        }
    }
    let g = &multi.gospa;
    println!(
        "GOSPA (m)        mean {:.3}, RMS {:.3} over {} steps (c = {gospa_c} m, p = {gospa_p}); missed {}, false {}",
        g.mean_d().unwrap_or(f64::NAN),
        g.rms_d().unwrap_or(f64::NAN),
        g.steps(),
        g.total_missed(),
        g.total_false()
    );
    Ok(())
}
