//! Camera clock steps: a camera whose clock jumps by ±1 s is detected and its observations are
//! quarantined and counted, so the track is exactly the one without them; with detection off
//! the same samples do reach the filter.

use fusion_center::config::FusionConfig;
use fusion_center::service::{Fusion, SampleOutcome};
use protocol::keys::obs_key;
use protocol::wire::encode;
use protocol::Observation;

mod common;
use common::{observations, T0};

/// Network delay of frame `k`: 20–200 ms, every 50th frame 300–800 ms late.
fn delay_ns(k: usize) -> i64 {
    let base = 20 + (k * 7919) % 180;
    let late = if k % 50 == 17 {
        300 + (k * 31) % 500
    } else {
        0
    };
    ((base + late) * 1_000_000) as i64
}

/// `(arrival, observation)` in arrival order; camera `cam1`'s frames captured in
/// `[from_s, to_s)` carry capture times `step_s` off (arrival stays on true time).
fn stream(
    obs: &[Observation],
    from_s: f64,
    to_s: f64,
    step_s: f64,
) -> Vec<(i64, Observation, bool)> {
    let mut out: Vec<(i64, Observation, bool)> = obs
        .iter()
        .enumerate()
        .map(|(k, o)| {
            let t = (o.t_capture.ns() - T0) as f64 * 1e-9;
            let arrival = o.t_capture.ns() + delay_ns(k);
            let stepped = o.camera.as_str() == "cam1" && t >= from_s && t < to_s;
            let mut o = o.clone();
            if stepped {
                o.t_capture = o.t_capture.plus_seconds(step_s);
            }
            (arrival, o, stepped)
        })
        .collect();
    out.sort_by_key(|(a, _, _)| *a);
    out
}

fn run(cfg: &FusionConfig, samples: &[(i64, Observation, bool)], skip_stepped: bool) -> Fusion {
    let mut f = Fusion::new(cfg, "fusion", 2.0).unwrap();
    for (arrival, o, stepped) in samples {
        if skip_stepped && *stepped {
            continue;
        }
        let (out, _) = f.handle(
            &obs_key("default", o.camera.as_str()),
            &encode(o).unwrap(),
            *arrival,
        );
        if *stepped && cfg.clock.step_s > 0.0 {
            assert!(
                matches!(out, SampleOutcome::Invalid(_)),
                "stepped sample: {out:?}"
            );
        }
    }
    f
}

fn clock_steps(f: &Fusion, camera: &str) -> u64 {
    f.status()
        .cameras
        .iter()
        .find(|c| c.camera == camera)
        .and_then(|c| c.rejected.get("clock_step").copied())
        .unwrap_or(0)
}

#[test]
fn a_stepped_camera_clock_is_quarantined_and_never_reaches_the_filter() {
    let obs = observations(600, 3); // 20 s of three 30 Hz cameras
    for step_s in [1.0, -1.0] {
        let samples = stream(&obs, 8.0, 12.0, step_s);
        let stepped = samples.iter().filter(|s| s.2).count() as u64;
        assert!(stepped >= 119, "{stepped}");
        let cfg = FusionConfig::default();
        let guarded = run(&cfg, &samples, false);
        let without = run(&cfg, &samples, true);
        assert_eq!(clock_steps(&guarded, "cam1"), stepped, "step {step_s}");
        for other in ["cam0", "cam2"] {
            assert_eq!(clock_steps(&guarded, other), 0);
        }
        let (a, b) = (guarded.tracker(), without.tracker());
        assert!(a.has_track());
        assert_eq!(
            a.state(),
            b.state(),
            "step {step_s}: the track is the one without them"
        );
        assert_eq!(a.primary().covariance(), b.primary().covariance());
        // The accounting identity still holds: quarantined samples are counted as invalid.
        for c in guarded.status().cameras {
            assert_eq!(
                c.received,
                c.fused + c.gated + c.too_late + c.duplicate + c.invalid,
                "{c:?}"
            );
        }
        // With detection off, the stepped samples do reach the filter.
        let off = FusionConfig {
            clock: fusion_center::clock::ClockConfig {
                step_s: 0.0,
                ..Default::default()
            },
            ..FusionConfig::default()
        };
        let blind = run(&off, &samples, false);
        assert_eq!(clock_steps(&blind, "cam1"), 0);
        assert_ne!(blind.tracker().state(), b.state(), "step {step_s}");
    }
}

#[test]
fn the_ordinary_demo_stream_has_no_clock_steps() {
    let obs = observations(600, 4);
    let samples = stream(&obs, 0.0, 0.0, 0.0);
    let f = run(&FusionConfig::default(), &samples, false);
    for c in f.status().cameras {
        assert_eq!(c.rejected.get("clock_step"), None, "{c:?}");
    }
}
