//! `fusion-center`: replay observation files through the augmented UKF and print the resolved
//! configuration. (The live Zenoh service comes with the distributed runtime.)

use anyhow::{Context, Result};
use clap::{Parser, Subcommand};
use fusion_center::config::FusionConfig;
use fusion_center::replay::{replay, ReplayOptions, ReplayOutput};
use protocol::files::{read_observations, CsvWriter};
use std::path::{Path, PathBuf};

#[derive(Parser)]
#[command(name = "fusion-center", version, about = "tiltfuse fusion center")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Run the filter over an observations CSV (rows in arrival order) and write estimates.
    Replay {
        /// Observations CSV.
        #[arg(long)]
        observations: PathBuf,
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
    },
    /// Print the resolved configuration (defaults filled in) as TOML.
    Config {
        /// fusion.toml; defaults apply without it.
        #[arg(long)]
        config: Option<PathBuf>,
    },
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
        "  too late (dropped by reorder buffer): {}, refused: {}, track starts: {}, losses: {}",
        out.too_late,
        out.refused.len(),
        out.tracker_counters.initialisations,
        out.tracker_counters.track_losses
    );
    for (cam, err) in out.refused.iter().take(5) {
        println!("    refused from {cam}: {err}");
    }
}

fn main() -> Result<()> {
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info")),
        )
        .with_writer(std::io::stderr)
        .init();
    let cli = Cli::parse();
    match cli.command {
        Command::Config { config } => {
            let cfg = load_config(config.as_deref())?;
            print!(
                "{}",
                toml::to_string_pretty(&cfg).context("serialising the config")?
            );
        }
        Command::Replay {
            observations,
            out,
            no_tilt,
            horizon,
            config,
            self_consistency,
        } => {
            let mut cfg = load_config(config.as_deref())?;
            if let Some(h) = horizon {
                anyhow::ensure!((0.0..60.0).contains(&h), "--horizon must be in [0, 60) s");
                cfg.filter.tau_s = h;
            }
            if no_tilt {
                cfg.filter.use_tilt = false;
            }
            let records = read_observations(&observations)?;
            let opts = ReplayOptions {
                reorder_horizon_s: cfg.reorder_horizon_s,
                self_consistency,
            };
            let obs = records.iter().map(|r| &r.observation);
            let result = replay(obs, &cfg.filter, opts).map_err(anyhow::Error::msg)?;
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
                let other = replay(records.iter().map(|r| &r.observation), &other_cfg, opts)
                    .map_err(anyhow::Error::msg)?;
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
