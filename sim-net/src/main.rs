//! `sim-net`: run seeded scenarios and print the paper's table, score estimates files, print a
//! resolved scenario.

use anyhow::{Context, Result};
use clap::{Parser, Subcommand};
use protocol::files::{read_estimates, read_truth};
use sim_net::run::{format_table, run_scenario};
use sim_net::scenario::Scenario;
use sim_net::score::score;
use sim_net::truth::TruthSeries;
use std::io::IsTerminal;
use std::path::PathBuf;

#[derive(Parser)]
#[command(name = "sim-net", version, about = "tiltfuse simulation harness")]
struct Cli {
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
    /// Score an estimates CSV against a truth CSV.
    Score {
        /// Truth CSV.
        #[arg(long)]
        truth: PathBuf,
        /// Estimates CSV.
        #[arg(long)]
        estimates: PathBuf,
        /// Prediction horizon τ (s) the estimates were made for (checked against the file).
        #[arg(long, default_value_t = 0.5)]
        horizon: f64,
        /// Seconds after the first truth sample excluded from scoring.
        #[arg(long, default_value_t = 10.0)]
        warmup: f64,
    },
    /// Print a scenario with every default filled in.
    Config {
        /// Scenario TOML.
        #[arg(long)]
        scenario: PathBuf,
    },
}

fn main() -> Result<()> {
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info")),
        )
        .with_writer(std::io::stderr)
        .init();
    match Cli::parse().command {
        Command::Run {
            scenario,
            duration,
            seed,
            out,
        } => {
            let mut sc = Scenario::load(&scenario)?;
            if let Some(d) = duration {
                sc.duration_s = d;
            }
            if let Some(s) = seed {
                sc.seed = s;
            }
            sc.validate()
                .map_err(anyhow::Error::msg)
                .context("after command-line overrides")?;
            let report = run_scenario(&sc, Some(&out), std::io::stderr().is_terminal())?;
            print!("{}", format_table(&report));
            println!("\nWrote observations.csv, truth.csv, estimates-*.csv, figures and results.txt to {}", out.display());
        }
        Command::Score {
            truth,
            estimates,
            horizon,
            warmup,
        } => {
            let truth = TruthSeries::new(read_truth(&truth)?);
            let rows = read_estimates(&estimates)?;
            let horizon_ns = (horizon * 1e9).round() as i64;
            if let Some(bad) = rows
                .iter()
                .find(|r| (r.pred_t_ns - r.t_ns - horizon_ns).abs() > 1_000)
            {
                anyhow::bail!(
                    "estimates row at t_ns {} predicts {} s ahead, not the --horizon {horizon} s",
                    bad.t_ns,
                    (bad.pred_t_ns - bad.t_ns) as f64 * 1e-9
                );
            }
            let start = truth.span().context("the truth file has no rows")?.0;
            let s = score(&truth, &rows, start + (warmup * 1e9) as i64);
            println!("rows scored      {}", s.samples);
            println!("E_cum (m*s)      {:.3}", s.e_cum);
            println!("mean (m)         {:.3}", s.mean);
            println!("RMSE (m)         {:.3}", s.rmse);
            println!("p99 (m)          {:.3}", s.p99);
            println!("max (m)          {:.3}", s.max);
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
