//! `fusion-center`: the live service over Zenoh (`run`), replay of observation files through the
//! augmented UKF (`replay`), and the resolved configuration (`config`).

use anyhow::{Context, Result};
use clap::{Parser, Subcommand};
use fusion_center::config::FusionConfig;

use fusion_center::replay::{replay, ReplayOptions, ReplayOutput};
use protocol::files::{read_observations, CsvWriter};
use std::path::{Path, PathBuf};

/// Where a fusion center listens when no endpoint is configured.
const DEFAULT_LISTEN: &str = "tcp/127.0.0.1:7447";

#[derive(Parser)]
#[command(name = "fusion-center", version, about = "tiltfuse fusion center")]
struct Cli {
    /// Log lines as text (coloured only on a terminal) or as JSON objects.
    #[arg(long, global = true, value_enum, default_value_t)]
    log_format: protocol::transport::LogFormat,
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
#[allow(clippy::large_enum_variant)] // parsed once
enum Command {
    /// Run the filter over an observations CSV (rows in arrival order) and write estimates.
    Replay {
        /// Observations CSV.
        #[arg(long, required_unless_present = "mcap", conflicts_with = "mcap")]
        observations: Option<PathBuf>,
        /// A fusion-center MCAP recording: re-run its received samples in arrival order, with
        /// the configuration recorded in it, and check that the recorded tracks are reproduced
        /// exactly (--config, --no-tilt or --horizon replace the recorded configuration).
        /// The files of a rotated recording (`--mcap a.mcap b.mcap` or `--mcap a --mcap b`, in
        /// any order) replay as one: they are put in the order of the part numbers recorded in
        /// them, and a set that mixes recordings, repeats a part or lacks one in between is
        /// refused. A set that starts after the first part replays without the comparison.
        #[arg(long, num_args = 1.., value_name = "FILE")]
        mcap: Vec<PathBuf>,
        /// Estimates CSV to write.
        #[arg(long)]
        out: PathBuf,
        /// Disable the tilt observations (the paper's baseline).
        #[arg(long)]
        no_tilt: bool,
        /// Prediction horizon τ (s); overrides the config.
        #[arg(long)]
        horizon: Option<f64>,
        /// fusion.toml; defaults apply without it.
        #[arg(long)]
        config: Option<PathBuf>,
        /// Also report the paper's self-consistency error for baseline and tilt.
        #[arg(long)]
        self_consistency: bool,
        /// Track several targets (the `[multi]` track manager over one filter per track):
        /// the estimates CSV gets a `track_id` column, one row per confirmed track after
        /// every frame; `sim-net score --truth truth-targets.csv` scores it.
        #[arg(long, conflicts_with_all = ["mcap", "self_consistency"])]
        multi: bool,
    },
    /// Choose the process-noise settings from recorded observations alone (no ground truth)
    /// and write a complete fusion.toml with them.
    Tune {
        /// Observations CSV of a recorded flight (arrival order).
        #[arg(long)]
        observations: PathBuf,
        /// fusion.toml to write.
        #[arg(long)]
        out: PathBuf,
        /// Base configuration whose other settings are kept; defaults apply without it.
        #[arg(long)]
        config: Option<PathBuf>,
        /// Overwrite an existing output file.
        #[arg(long)]
        force: bool,
    },
    /// Run the live fusion center over Zenoh until SIGINT/SIGTERM.
    Run {
        /// fusion.toml; defaults apply without it.
        #[arg(long)]
        config: Option<PathBuf>,
        #[command(flatten)]
        zenoh: protocol::transport::ZenohArgs,
        /// Node name (status key `tiltfuse/<site>/status/<node>`).
        #[arg(long, default_value = "fusion")]
        node: String,
        /// Publish the track on this key instead of `tiltfuse/<site>/track`.
        #[arg(long)]
        track_key: Option<String>,
        /// Disable the tilt observations (a baseline instance for comparison).
        #[arg(long)]
        no_tilt: bool,
        /// Record everything received (but what is shed, counted, when behind) and published to
        /// this MCAP file.
        #[arg(long)]
        record: Option<PathBuf>,
        /// Start a new recording file once the open one is this old (`30s`, `10m`, `1h`) or
        /// this large (`500MB`, `256MiB`, `1GiB`): `--record fusion.mcap` then writes
        /// `fusion-0000.mcap`, `fusion-0001.mcap`, …, each a complete MCAP that replays on its
        /// own; `replay --mcap fusion-*.mcap` replays them as one. Keeps the recorder's memory
        /// bounded on long runs.
        #[arg(long, requires = "record", value_name = "TIME|SIZE")]
        record_rotate: Option<fusion_center::record::RotateAt>,
        /// Write every published track to this estimates CSV.
        #[arg(long)]
        estimates_out: Option<PathBuf>,
        /// Write the corrected track (each estimate once no late observation can change it).
        #[arg(long)]
        corrected_out: Option<PathBuf>,
        /// Write every published multi-target track list (`[multi] enabled = true`) to this
        /// estimates CSV with a `track_id` column: one row per confirmed track and list.
        #[arg(long)]
        tracks_out: Option<PathBuf>,
        /// Write every valid received observation (arrival order) to this observations CSV.
        #[arg(long)]
        observations_out: Option<PathBuf>,
        /// Write the final status as JSON to this file at exit.
        #[arg(long)]
        summary_out: Option<PathBuf>,
        /// Observations captured further than this in the future are invalid (s).
        #[arg(long, default_value_t = 5.0)]
        max_future_s: f64,
        /// Stop after this many seconds.
        #[arg(long)]
        duration: Option<f64>,
        /// Stop once no sample arrived for this many seconds (after the first one). Time the
        /// process spent stopped (SIGSTOP, a debugger) does not count as idle.
        #[arg(long)]
        exit_when_idle: Option<f64>,
        /// Also publish the track and the status as JSON (`application/json`, one object per
        /// message, following `protocol/schemas/`) on `tiltfuse/<site>/track/json` and
        /// `tiltfuse/<site>/status/<node>/json`, for clients that are not Rust.
        #[arg(long)]
        json: bool,
        /// Serve a live view for Foxglove on this address (`IP:PORT`, e.g. `127.0.0.1:8765`;
        /// port 0 picks a free one): the recording's channels (scene, track, status, gate,
        /// observations, configuration) over the Foxglove WebSocket protocol. In Foxglove:
        /// Open connection → Foxglove WebSocket → `ws://IP:PORT`. Works with or without
        /// --record; a slow viewer loses messages, never delays the filter.
        #[arg(long, value_name = "IP:PORT")]
        foxglove: Option<std::net::SocketAddr>,
    },
    /// Print the resolved configuration (defaults filled in) as TOML.
    Config {
        /// fusion.toml; defaults apply without it.
        #[arg(long)]
        config: Option<PathBuf>,
    },
    /// Make Ed25519 observation-signing keys: `OUT/NAME.key` (secret, for the camera's
    /// `signing_key`) and `OUT/NAME.pub`; prints the `[signing.public_keys]` lines of
    /// fusion.toml.
    Keygen {
        /// Folder for the key files (created).
        #[arg(long)]
        out: PathBuf,
        /// Camera ids.
        #[arg(required = true)]
        cameras: Vec<String>,
        /// Replace existing key files.
        #[arg(long)]
        force: bool,
    },
}

/// Writes one camera's key pair; refuses to overwrite a secret key unless asked.
fn keygen(out: &Path, camera: &str, force: bool) -> Result<String> {
    anyhow::ensure!(
        protocol::observation::is_valid_camera_id(camera),
        "`{camera}` is not a valid camera id"
    );
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let secret = out.join(format!("{camera}.key"));
    anyhow::ensure!(
        force || !secret.exists(),
        "{} exists (pass --force to replace it)",
        secret.display()
    );
    let signer = protocol::signing::CameraSigner::generate()?;
    let mut opts = std::fs::OpenOptions::new();
    opts.write(true).create(true).truncate(true);
    #[cfg(unix)]
    std::os::unix::fs::OpenOptionsExt::mode(&mut opts, 0o600);
    use std::io::Write as _;
    opts.open(&secret)
        .and_then(|mut f| writeln!(f, "{}", signer.seed_hex()))
        .with_context(|| format!("writing {}", secret.display()))?;
    let public = out.join(format!("{camera}.pub"));
    std::fs::write(&public, format!("{}\n", signer.public_hex()))
        .with_context(|| format!("writing {}", public.display()))?;
    Ok(signer.public_hex())
}

fn load_config(path: Option<&Path>) -> Result<FusionConfig> {
    match path {
        Some(p) => Ok(FusionConfig::load(p)?),
        None => Ok(FusionConfig::default()),
    }
}

fn print_counters(label: &str, out: &ReplayOutput) {
    println!("{label}: {} estimates", out.steps.len());
    println!(
        "  {:<12} {:>8} {:>8} {:>8} {:>6} {:>8} {:>6}",
        "camera", "frames", "empty", "accepted", "soft", "rejected", "init"
    );
    for (id, c) in out.camera_ids.iter().zip(&out.camera_counters) {
        println!(
            "  {:<12} {:>8} {:>8} {:>8} {:>6} {:>8} {:>6}",
            id.as_str(),
            c.observations,
            c.empty,
            c.accepted,
            c.soft,
            c.rejected,
            c.initialising
        );
    }
    println!(
        "  too late (dropped by reorder buffer): {}, duplicates (dropped): {}, refused: {}, track starts: {}, losses: {}",
        out.too_late,
        out.duplicates,
        out.refused.len(),
        out.tracker_counters.initialisations,
        out.tracker_counters.track_losses
    );
    for (cam, err) in out.refused.iter().take(5) {
        println!("    refused from {cam}: {err}");
    }
}

fn main() -> Result<()> {
    let cli = Cli::parse();
    protocol::transport::init_logging(cli.log_format);
    match cli.command {
        Command::Keygen {
            out,
            cameras,
            force,
        } => {
            println!("[signing.public_keys]");
            for camera in &cameras {
                let public = keygen(&out, camera, force)?;
                println!("{camera} = \"{public}\"");
            }
        }
        Command::Tune {
            observations,
            out,
            config,
            force,
        } => tune_command(&observations, &out, config.as_deref(), force)?,
        Command::Config { config } => {
            let cfg = load_config(config.as_deref())?;
            print!(
                "{}",
                toml::to_string_pretty(&cfg).context("serialising the config")?
            );
        }
        Command::Run {
            config,
            mut zenoh,
            node,
            track_key,
            no_tilt,
            record,
            record_rotate,
            estimates_out,
            corrected_out,
            tracks_out,
            observations_out,
            summary_out,
            max_future_s,
            duration,
            exit_when_idle,
            json,
            foxglove,
        } => {
            let mut cfg = load_config(config.as_deref())?;
            if no_tilt {
                cfg.filter.use_tilt = false;
            }
            anyhow::ensure!(
                tracks_out.is_none() || cfg.multi.enabled,
                "--tracks-out needs the multi-target tracker: `[multi] enabled = true`"
            );
            if zenoh.listen.is_empty() && zenoh.connect.is_empty() && zenoh.zenoh_config.is_none() {
                zenoh.listen.push(DEFAULT_LISTEN.to_string());
            }
            let status = fusion_center::service::run(fusion_center::service::ServiceOptions {
                config: cfg,
                zenoh,
                node,
                track_key,
                record,
                record_rotate,
                estimates_out,
                corrected_out,
                observations_out,
                tracks_out,
                summary_out,
                max_future_s,
                duration_s: duration,
                exit_when_idle_s: exit_when_idle,
                json,
                foxglove,
            })?;
            for c in &status.cameras {
                println!(
                    "{}: received {} fused {} (soft {}) gated {} too-late {} duplicate {} invalid {}",
                    c.camera, c.received, c.fused, c.soft, c.gated, c.too_late, c.duplicate, c.invalid
                );
            }
        }
        Command::Replay {
            observations,
            mcap,
            out,
            no_tilt,
            horizon,
            config,
            self_consistency,
            multi,
        } => {
            // Without --config/--no-tilt/--horizon a recording replays with the configuration
            // it carries.
            let given = config.is_some() || no_tilt || horizon.is_some();
            let cfg = if given || mcap.is_empty() {
                let mut c = load_config(config.as_deref())?;
                if let Some(h) = horizon {
                    anyhow::ensure!((0.0..60.0).contains(&h), "--horizon must be in [0, 60) s");
                    c.filter.tau_s = h;
                }
                if no_tilt {
                    c.filter.use_tilt = false;
                }
                Some(c)
            } else {
                None
            };
            if !mcap.is_empty() {
                return replay_mcap(&mcap, &out, cfg);
            }
            let cfg = cfg.context("a configuration")?;
            let observations = observations.context("--observations or --mcap is required")?;
            let records = read_observations(&observations)?;
            let opts = ReplayOptions {
                reorder_horizon_s: cfg.reorder_horizon_s,
                self_consistency,
            };
            let obs = records.iter().map(|r| &r.observation);
            if multi {
                return replay_multi_command(obs, &cfg, opts, &out);
            }
            let result = replay(obs, &cfg.filter, opts)?;
            let mut w = CsvWriter::estimates(&out)?;
            for s in &result.steps {
                w.write_estimate(&s.row)?;
            }
            w.finish()?;
            let label = if cfg.filter.use_tilt {
                "tilt"
            } else {
                "baseline"
            };
            print_counters(label, &result);
            if self_consistency {
                let mut other_cfg = cfg.filter.clone();
                other_cfg.use_tilt = !cfg.filter.use_tilt;
                let other = replay(records.iter().map(|r| &r.observation), &other_cfg, opts)?;
                let (base, tilt) = if cfg.filter.use_tilt {
                    (&other, &result)
                } else {
                    (&result, &other)
                };
                print_self_consistency(base, tilt);
            }
            println!("wrote {}", out.display());
        }
    }
    Ok(())
}

/// `fusion-center replay --multi`: the multi-target tracker over the observations, its rows
/// with their track IDs written, its counters printed.
fn replay_multi_command<'a>(
    observations: impl IntoIterator<Item = &'a protocol::Observation>,
    cfg: &FusionConfig,
    opts: ReplayOptions,
    out: &Path,
) -> Result<()> {
    let result =
        fusion_center::multi::replay::replay_multi(observations, &cfg.filter, &cfg.multi, opts)?;
    let mut w = CsvWriter::estimate_tracks(out)?;
    for r in &result.rows {
        w.write_estimate_track(r.track_id.unwrap_or(u32::MAX), &r.row)?;
    }
    w.finish()?;
    let c = result.counters;
    let confirmed: Vec<String> = result
        .lives
        .iter()
        .filter(|l| l.confirmed_ns.is_some())
        .map(|l| l.id.to_string())
        .collect();
    println!(
        "multi-target: {} frames, {} detections ({} fused), {} births ({} refused), {} confirmed \
         (tracks {}), {} tentative and {} confirmed deaths ({} merged); {} too late, {} \
         duplicates, {} refused",
        c.frames,
        c.detections,
        c.fused,
        c.births,
        c.births_refused,
        c.confirmations,
        confirmed.join(", "),
        c.tentative_deaths,
        c.confirmed_deaths,
        c.merged,
        result.too_late,
        result.duplicates,
        result.refused.len()
    );
    for (camera, e) in result.refused.iter().take(5) {
        println!("  refused from {camera}: {e}");
    }
    println!("wrote {}", out.display());
    Ok(())
}

/// `fusion-center tune`: the grid search of `fusion_center::tune` with a progress bar, the
/// evaluated candidates printed, and the resolved configuration written.
fn tune_command(observations: &Path, out: &Path, config: Option<&Path>, force: bool) -> Result<()> {
    use fusion_center::tune::{tune, TuneGrid};
    anyhow::ensure!(
        force || !out.exists(),
        "{} exists (use --force to overwrite)",
        out.display()
    );
    let mut cfg = load_config(config)?;
    let records = read_observations(observations)?;
    let obs: Vec<_> = records.into_iter().map(|r| r.observation).collect();
    let grid = TuneGrid::default();
    let total = grid.candidate_count() as u64;
    let pb = if std::io::IsTerminal::is_terminal(&std::io::stderr()) {
        indicatif::ProgressBar::new(total)
    } else {
        indicatif::ProgressBar::hidden()
    };
    let report = tune(&obs, &cfg.filter, &grid, |done, _| {
        pb.set_position(done as u64)
    })
    .with_context(|| format!("tuning on {}", observations.display()))?;
    pb.finish_and_clear();
    println!("candidate                                   score (m^2)  samples");
    for e in &report.evaluated {
        let c = e.candidate;
        println!(
            "{:<8} jerk_psd {:>6} vertical {:>8.4} adaptive {:<5} {:>12} {:>8}{}",
            c.model.name(),
            c.jerk_psd,
            c.jerk_psd_vertical,
            c.adaptive,
            e.score.map_or("-".into(), |s| format!("{s:.5}")),
            e.samples,
            if *e == report.best { "  <- best" } else { "" }
        );
    }
    cfg.filter = report.config;
    let b = report.best.candidate;
    let text = format!(
        "# Written by `fusion-center tune --observations {}`: process noise chosen from the\n\
         # observations alone (trimmed mean-square 0.5 s-ahead cross-range residual {:.5} m^2).\n\
         # model = {}, jerk_psd = {}, jerk_psd_vertical = {}, adaptive = {}.\n{}",
        observations.display(),
        report.best.score.unwrap_or(f64::NAN),
        b.model.name(),
        b.jerk_psd,
        b.jerk_psd_vertical,
        b.adaptive,
        toml::to_string_pretty(&cfg).context("serialising the config")?
    );
    std::fs::write(out, text).with_context(|| format!("writing {}", out.display()))?;
    println!("wrote {}", out.display());
    Ok(())
}

/// How the replayed files are named in messages: the file, or the first and last of a set.
fn describe_files(paths: &[PathBuf]) -> String {
    match paths {
        [one] => one.display().to_string(),
        [first, .., last] => format!(
            "{} … {} ({} files)",
            first.display(),
            last.display(),
            paths.len()
        ),
        [] => "no file".to_string(),
    }
}

/// Re-runs a recording's samples (one file, or the files of a rotated recording as one)
/// through the service logic and compares the tracks.
/// Without `cfg`, the configuration recorded in the file is used (`--config` is then not
/// needed); a recording made before configurations were recorded falls back to the defaults.
fn replay_mcap(paths: &[PathBuf], out: &Path, cfg: Option<FusionConfig>) -> Result<()> {
    let rec = fusion_center::record::read_recording_set(paths)?;
    let label = describe_files(paths);
    let path = label.as_str();
    if rec.truncated {
        eprintln!("note: {path} ends early (process killed?); replaying what is complete");
    }
    // A set that starts after part 0 starts mid-recording: the fusion center's state there was
    // not recorded, so the tracks cannot be compared, and the recorded start snapshot (of part
    // 0) does not apply.
    let mid_recording = rec.part.as_ref().filter(|p| p.index > 0).map(|p| p.index);
    if let Some(index) = mid_recording {
        eprintln!(
            "note: {path} starts at part {index} of a rotated recording; replaying from a \
             fresh fusion center without comparing the tracks (give the files from part 0 \
             on for the exact check)"
        );
    }
    let recorded = rec
        .config
        .as_ref()
        .map(fusion_center::service::config_from_recording)
        .transpose()
        .with_context(|| format!("reading the configuration recorded in {path}"))?;
    let (cfg, max_future_s) = match (cfg, recorded) {
        (Some(c), recorded) => (c, recorded.map_or(5.0, |r| r.1)),
        (None, Some(r)) => {
            eprintln!("using the configuration recorded in {path}");
            r
        }
        (None, None) => {
            eprintln!("note: {path} carries no configuration; using the defaults");
            (FusionConfig::default(), 5.0)
        }
    };
    let mut fusion = fusion_center::service::Fusion::new(&cfg, "replay", max_future_s)?;
    let snapshot = rec
        .config
        .as_ref()
        .filter(|_| mid_recording.is_none())
        .map(fusion_center::service::snapshot_from_recording)
        .transpose()?
        .flatten();
    if let Some(snap) = snapshot {
        eprintln!("starting from the snapshot the recorded fusion center restored");
        fusion
            .restore(snap)
            .map_err(|e| anyhow::anyhow!("the recorded snapshot does not fit: {e}"))?;
    }
    let mut tracks = Vec::new();
    for (t, key, raw) in &rec.observations {
        if let (fusion_center::service::SampleOutcome::Processed(Some(track)), _) =
            fusion.handle(key, raw, *t as i64)
        {
            tracks.push(track);
        }
    }
    let duplicates: u64 = fusion.status().cameras.iter().map(|c| c.duplicate).sum();
    let mut w = CsvWriter::estimates(out)?;
    for t in &tracks {
        w.write_estimate(&protocol::files::EstimateRow::from(t))?;
    }
    w.finish()?;
    // Under load the service publishes only the newest of several queued updates, so the
    // recorded tracks are the replay's tracks or an ordered subset of them, bit for bit.
    let encode_all = |v: &mut dyn Iterator<Item = &protocol::TrackEstimate>| {
        v.map(protocol::wire::encode)
            .collect::<Result<Vec<_>, _>>()
            .context("encoding the tracks for the comparison")
    };
    let recorded = encode_all(&mut rec.tracks.iter().map(|(_, t)| t))?;
    let replayed_bytes = encode_all(&mut tracks.iter())?;
    let mut replayed = replayed_bytes.iter();
    let same = recorded.iter().all(|want| replayed.any(|t| t == want))
        && recorded.last() == replayed_bytes.last();
    println!(
        "replayed {} samples ({} duplicates dropped): {} tracks, recorded {}: {}",
        rec.observations.len(),
        duplicates,
        tracks.len(),
        recorded.len(),
        match (mid_recording, same) {
            (Some(_), _) => "not compared (starts mid-recording)",
            (None, true) => "reproduced exactly",
            (None, false) => "DIFFERENT",
        }
    );
    anyhow::ensure!(
        same || rec.truncated || mid_recording.is_some(),
        "the replay does not reproduce the recorded tracks"
    );
    Ok(())
}

fn print_self_consistency(base: &ReplayOutput, tilt: &ReplayOutput) {
    let (Some(b), Some(t)) = (&base.self_consistency, &tilt.self_consistency) else {
        return;
    };
    let red = |x: f64, y: f64| if x > 0.0 { 100.0 * (x - y) / x } else { 0.0 };
    println!("\nSelf-consistency (paper eq. self_consistency), E = ∫ e(t) dt");
    println!(
        "{:<34} {:>14} {:>14} {:>10}",
        "metric", "baseline", "roll/pitch", "reduction"
    );
    println!(
        "{:<34} {:>14.4} {:>14.4} {:>9.2}%",
        "E, SI residuals (rad, m)",
        b.integral,
        t.integral,
        red(b.integral, t.integral)
    );
    println!(
        "{:<34} {:>14.4} {:>14.4} {:>9.2}%",
        "E, sigma-normalised residuals",
        b.integral_normalised,
        t.integral_normalised,
        red(b.integral_normalised, t.integral_normalised)
    );
    println!(
        "{:<34} {:>14} {:>14}",
        "observations evaluated", b.samples, t.samples
    );
}
