//! Replay of observations that arrive out of capture order equals the replay of the ordered
//! stream, as long as they arrive within the reorder horizon; older ones are counted.

use fusion_center::replay::{replay, ReplayOptions};
use fusion_center::FilterConfig;
use protocol::files::{read_observations, write_observations, ObservationRecord};
use rand::{Rng, SeedableRng};
use sim_net::scenario::Scenario;
use sim_net::simulate::simulate;
use std::path::Path;

fn records() -> Vec<ObservationRecord> {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("scenarios/default.toml");
    let mut sc = Scenario::load(&path).unwrap();
    sc.duration_s = 40.0;
    simulate(&sc, |_| {}).records
}

/// Delays every record by up to `max_delay_s` and sorts by the new arrival time.
fn shuffle(recs: &[ObservationRecord], max_delay_s: f64, seed: u64) -> Vec<ObservationRecord> {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let mut out: Vec<ObservationRecord> = recs
        .iter()
        .map(|r| {
            let mut r = r.clone();
            r.t_arrival_ns =
                r.observation.t_capture.ns() + (rng.random_range(0.0..max_delay_s) * 1e9) as i64;
            r
        })
        .collect();
    out.sort_by_key(|r| r.t_arrival_ns);
    out
}

#[test]
fn shuffled_file_replays_like_the_ordered_file() {
    let ordered = records();
    let shuffled = shuffle(&ordered, 1.5, 11);
    assert_ne!(
        ordered
            .iter()
            .map(|r| r.observation.seq)
            .collect::<Vec<_>>(),
        shuffled
            .iter()
            .map(|r| r.observation.seq)
            .collect::<Vec<_>>(),
        "the shuffle changed the order"
    );
    // Through the file interface, as `fusion-center replay` reads it.
    let dir = std::env::temp_dir().join(format!("tiltfuse-shuffle-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let file = dir.join("shuffled.csv");
    write_observations(&file, &shuffled).unwrap();
    let from_file = read_observations(&file).unwrap();
    assert_eq!(from_file, shuffled);
    let cfg = FilterConfig::default();
    let opts = ReplayOptions::default();
    let a = replay(ordered.iter().map(|r| &r.observation), &cfg, opts).unwrap();
    let b = replay(from_file.iter().map(|r| &r.observation), &cfg, opts).unwrap();
    assert!(a.steps.len() > 3000);
    assert_eq!(b.too_late, 0);
    let rows_a: Vec<_> = a.steps.iter().map(|s| s.row).collect();
    let rows_b: Vec<_> = b.steps.iter().map(|s| s.row).collect();
    assert!(rows_a == rows_b, "estimates differ");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn rows_later_than_the_horizon_are_dropped_and_counted() {
    let ordered = records();
    let shuffled = shuffle(&ordered, 1.5, 12);
    let opts = ReplayOptions {
        reorder_horizon_s: 0.5,
        self_consistency: false,
    };
    let out = replay(
        shuffled.iter().map(|r| &r.observation),
        &FilterConfig::default(),
        opts,
    )
    .unwrap();
    assert!(out.too_late > 100, "too late: {}", out.too_late);
    let processed: u64 = out.camera_counters.iter().map(|c| c.observations).sum();
    assert_eq!(
        processed + out.too_late,
        ordered.len() as u64,
        "nothing vanishes"
    );
}

#[test]
fn self_consistency_prefers_tilt_on_simulated_data() {
    let recs = records();
    let opts = ReplayOptions {
        reorder_horizon_s: 2.0,
        self_consistency: true,
    };
    let base = replay(
        recs.iter().map(|r| &r.observation),
        &FilterConfig::default().baseline(),
        opts,
    )
    .unwrap();
    let tilt = replay(
        recs.iter().map(|r| &r.observation),
        &FilterConfig::default(),
        opts,
    )
    .unwrap();
    let (b, t) = (
        base.self_consistency.unwrap(),
        tilt.self_consistency.unwrap(),
    );
    assert!(b.samples > 3000 && b.samples == t.samples);
    println!(
        "self-consistency E: baseline {:.2}, tilt {:.2}",
        b.integral_normalised, t.integral_normalised
    );
    assert!(t.integral_normalised < b.integral_normalised);
    assert!(t.integral < b.integral);
}
