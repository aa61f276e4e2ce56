//! Runs N update steps on the benchmark fixture, for instruction counting with
//! `valgrind --tool=callgrind` (stable where wall-clock timings on shared machines are not).
//! `update_count N` runs the single filter (`model = "adaptive"`), `update_count N imm` the
//! joint 3-model IMM bank, `update_count N shared` the default shared-camera bank.

#[path = "../benches/fixture.rs"]
mod fixture;

use fusion_center::config::ManeuverModel;
use fusion_center::FilterConfig;
use nalgebra::Vector3;

fn main() {
    let mut args = std::env::args().skip(1);
    let n: usize = args.next().and_then(|s| s.parse().ok()).unwrap_or(1000);
    let mode = args.next().unwrap_or_default();
    let imm = mode == "imm";
    let mut ok = 0;
    if imm {
        let mut cfg = FilterConfig::default();
        cfg.process.model = ManeuverModel::Imm;
        let (bank, t) = fixture::imm_warmed_up(cfg);
        let obs = fixture::observation(0, 1000, t, &Vector3::new(9.0, 0.0, -30.0));
        for _ in 0..n {
            let mut b = bank.clone();
            ok += usize::from(b.process(std::hint::black_box(&obs)).is_ok());
        }
    } else {
        let mut cfg = FilterConfig::default();
        if mode != "shared" {
            cfg.process.model = ManeuverModel::Adaptive;
        }
        let (tracker, t) = fixture::warmed_up(cfg);
        let obs = fixture::observation(0, 1000, t, &Vector3::new(9.0, 0.0, -30.0));
        for _ in 0..n {
            let mut tr = tracker.clone();
            ok += usize::from(tr.process(std::hint::black_box(&obs)).is_ok());
        }
    }
    println!("{ok} updates");
}
