//! Runs N update steps on the benchmark fixture, for instruction counting with
//! `valgrind --tool=callgrind` (stable where wall-clock timings on shared machines are not).

#[path = "../benches/fixture.rs"]
mod fixture;

use fusion_center::FilterConfig;
use nalgebra::Vector3;

fn main() {
    let n: usize = std::env::args()
        .nth(1)
        .and_then(|s| s.parse().ok())
        .unwrap_or(1000);
    let (tracker, t) = fixture::warmed_up(FilterConfig::default());
    let obs = fixture::observation(0, 1000, t, &Vector3::new(9.0, 0.0, -30.0));
    let mut ok = 0;
    for _ in 0..n {
        let mut tr = tracker.clone();
        ok += usize::from(tr.process(std::hint::black_box(&obs)).is_ok());
    }
    println!("{ok} updates");
}
