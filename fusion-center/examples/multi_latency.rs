//! The multi-target tracker's cost per arrival, without the network or other processes: the
//! observations a fusion center received (`received-<variant>.csv` of `sim-net demo`, or any
//! `--observations-out` file) are fed in their arrival order to the live service's
//! multi-target roll-back history (`[multi] reorder_horizon_s`, a checkpoint at every frame),
//! and each arrival's processing time and replay length are summarised.
//!
//! Builds without the service (`--no-default-features`) too:
//!
//! ```text
//! cargo run --release -p fusion-center --example multi_latency -- \
//!     out/demo/fusion-multi.toml out/demo/received-tilt.csv
//! ```

use fusion_center::config::FusionConfig;
use fusion_center::history::History;
use fusion_center::multi::{MultiTracker, TrackStatus};
use std::path::PathBuf;
use std::time::Instant;

/// Nearest-rank quantile of unsorted values.
fn quantile(v: &[f64], q: f64) -> f64 {
    let mut s = v.to_vec();
    s.sort_by(f64::total_cmp);
    s.get(((s.len().max(1) - 1) as f64 * q).round() as usize)
        .copied()
        .unwrap_or(0.0)
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args_os().skip(1).map(PathBuf::from);
    let (Some(config), Some(received)) = (args.next(), args.next()) else {
        return Err("usage: multi_latency FUSION.toml RECEIVED.csv".into());
    };
    let text = std::fs::read_to_string(&config)
        .map_err(|e| format!("reading {}: {e}", config.display()))?;
    let cfg: FusionConfig =
        toml::from_str(&text).map_err(|e| format!("parsing {}: {e}", config.display()))?;
    let records = protocol::files::read_observations(&received)
        .map_err(|e| format!("reading {}: {e}", received.display()))?;
    let tracker = MultiTracker::new(cfg.filter.clone(), cfg.multi.clone())?;
    let mut history = History::around(tracker, cfg.multi.reorder_horizon_s, 1).without_estimates();
    let (mut cost_us, mut replays) = (Vec::new(), Vec::new());
    let (mut held, mut tentative) = (0usize, 0usize);
    let start = Instant::now();
    for r in &records {
        let before = history.counters().replayed;
        let t0 = Instant::now();
        history.push(r.observation.clone());
        cost_us.push(t0.elapsed().as_secs_f64() * 1e6);
        replays.push((history.counters().replayed - before) as f64);
        let tracks = history.tracker().tracks();
        held += tracks.len();
        tentative += tracks
            .iter()
            .filter(|t| t.status() == TrackStatus::Tentative)
            .count();
    }
    let total_s = start.elapsed().as_secs_f64();
    let c = history.counters();
    let n = records.len().max(1) as f64;
    println!(
        "{} arrivals in {:.0} ms: per arrival p50 {:.0} µs, p90 {:.0} µs, p99 {:.0} µs, max {:.0} µs",
        records.len(),
        total_s * 1e3,
        quantile(&cost_us, 0.5),
        quantile(&cost_us, 0.9),
        quantile(&cost_us, 0.99),
        quantile(&cost_us, 1.0)
    );
    println!(
        "frames replayed per arrival: p50 {}, p90 {}, p99 {}, max {} ({} roll-backs, {} too late)",
        quantile(&replays, 0.5),
        quantile(&replays, 0.9),
        quantile(&replays, 0.99),
        quantile(&replays, 1.0),
        c.rollbacks,
        c.too_late
    );
    println!(
        "{:.1} µs per frame processed; {:.2} tracks held per frame ({:.2} tentative)",
        total_s * 1e6 / (records.len() as f64 + c.replayed as f64).max(1.0),
        held as f64 / n,
        tentative as f64 / n
    );
    Ok(())
}
