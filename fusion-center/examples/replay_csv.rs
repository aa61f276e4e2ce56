//! The filter as a plain library (no Zenoh, MCAP or signals): replays an observations CSV in
//! arrival order with the default configuration, prints the last estimate and, given a truth
//! CSV, scores the τ-ahead predictions after a 10 s warm-up like `sim-net score`. Builds with
//! `cargo run -p fusion-center --no-default-features --example replay_csv -- OBS [TRUTH]`.

use fusion_center::config::FusionConfig;
use fusion_center::replay::{replay, ReplayOptions};
use fusion_center::{score::score, truth::TruthSeries};
use protocol::files::{read_observations, read_truth, EstimateRow};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let obs = args
        .first()
        .ok_or("usage: replay_csv OBSERVATIONS.csv [TRUTH.csv]")?;
    let records = read_observations(obs.as_ref())?;
    let cfg = FusionConfig::default();
    let opts = ReplayOptions {
        reorder_horizon_s: cfg.reorder_horizon_s,
        self_consistency: false,
    };
    let out = replay(records.iter().map(|r| &r.observation), &cfg.filter, opts)?;
    let rows: Vec<EstimateRow> = out.steps.iter().map(|s| s.row).collect();
    let last = rows.last().ok_or("no observation was fused")?;
    println!("estimates        {}", rows.len());
    println!("last p (m)       {:.3?} at t_ns {}", last.p, last.t_ns);
    println!(
        "predicted p (m)  {:.3?} at t_ns {}",
        last.pred_p, last.pred_t_ns
    );
    if let Some(path) = args.get(1) {
        let truth = TruthSeries::new(read_truth(path.as_ref())?);
        let start = truth.span().ok_or("the truth file has no rows")?.0;
        let s = score(&truth, &rows, start + 10_000_000_000);
        println!("E_cum (m*s)      {:.3}", s.e_cum);
        println!("mean (m)         {:.3}", s.mean);
    }
    Ok(())
}
