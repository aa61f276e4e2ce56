//! Runs N update steps on the benchmark fixture, for instruction counting with
//! `valgrind --tool=callgrind` (stable where wall-clock timings on shared machines are not).
//! `update_count N imm` runs them through the 3-model IMM bank instead.

#[path = "../benches/fixture.rs"]
mod fixture;

use fusion_center::FilterConfig;
use nalgebra::Vector3;

fn main() {
    let mut args = std::env::args().skip(1);
    let n: usize = args.next().and_then(|s| s.parse().ok()).unwrap_or(1000);
    let imm = args.next().is_some_and(|a| a == "imm");
    let mut ok = 0;
    if imm {
        let (bank, t) = fixture::imm_warmed_up(FilterConfig::default());
        let obs = fixture::observation(0, 1000, t, &Vector3::new(9.0, 0.0, -30.0));
        for _ in 0..n {
            let mut b = bank.clone();
            ok += usize::from(b.process(std::hint::black_box(&obs)).is_ok());
        }
    } else {
        let (tracker, t) = fixture::warmed_up(FilterConfig::default());
        let obs = fixture::observation(0, 1000, t, &Vector3::new(9.0, 0.0, -30.0));
        for _ in 0..n {
            let mut tr = tracker.clone();
            ok += usize::from(tr.process(std::hint::black_box(&obs)).is_ok());
        }
    }
    println!("{ok} updates");
}
