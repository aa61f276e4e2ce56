//! Filter consistency on a scenario without false detections: the position NEES, sampled once
//! a second (so that samples are nearly independent), averages inside its 95 % χ² band.
//!
//! Sampling starts after 60 s: during the first minute the camera attitude-error states converge
//! from their 2° prior and the filter is deliberately conservative.

use fusion_center::replay::{replay, ReplayOptions};
use sim_net::scenario::Scenario;
use sim_net::score::position_nees;
use sim_net::simulate::simulate;
use statrs::distribution::{ChiSquared, ContinuousCDF};
use std::path::Path;

const STEADY_STATE_AFTER_S: f64 = 60.0;

fn scenario() -> Scenario {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("scenarios/default.toml");
    let mut sc = Scenario::load(&path).unwrap();
    sc.detection.false_probability = 0.0;
    sc
}

fn average_nees(sc: &Scenario, variant: usize) -> (f64, usize) {
    let sim = simulate(sc, |_| {});
    let cfg = sc.variants[variant].filter(&sc.filter);
    let out = replay(
        sim.records.iter().map(|r| &r.observation),
        &cfg,
        ReplayOptions::default(),
    )
    .unwrap();
    let t0 = sim.truth.span().unwrap().0 + (STEADY_STATE_AFTER_S * 1e9) as i64;
    let mut next = t0;
    let mut values = Vec::new();
    for s in &out.steps {
        if s.row.t_ns >= next {
            if let Some(v) = position_nees(&sim.truth, &s.row, &s.pos_cov) {
                values.push(v);
            }
            next = s.row.t_ns + 1_000_000_000;
        }
    }
    (
        values.iter().sum::<f64>() / values.len() as f64,
        values.len(),
    )
}

#[test]
fn position_nees_inside_95_percent_band() {
    let sc = scenario();
    for variant in 0..sc.variants.len() {
        let name = &sc.variants[variant].name;
        let (avg, k) = average_nees(&sc, variant);
        assert!(k > 200, "{name}: only {k} samples");
        let chi = ChiSquared::new(3.0 * k as f64).unwrap();
        let (lo, hi) = (
            chi.inverse_cdf(0.025) / k as f64,
            chi.inverse_cdf(0.975) / k as f64,
        );
        println!("{name}: average NEES {avg:.3} over {k} samples, band [{lo:.3}, {hi:.3}]");
        assert!(
            avg > lo && avg < hi,
            "{name}: NEES {avg} outside [{lo}, {hi}]"
        );
    }
}
