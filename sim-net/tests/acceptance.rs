//! The seeded scenarios of the fusion-core issue, end to end (simulation → replay → score).
//! Every filter change must keep these: they are the paper's table, reproduced.

use sim_net::run::{run_scenario, RunReport};
use sim_net::scenario::Scenario;
use std::path::Path;

fn run(name: &str) -> RunReport {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join(format!("scenarios/{name}.toml"));
    let sc = Scenario::load(&path).unwrap();
    run_scenario(&sc, None, false).unwrap()
}

fn reduction(base: f64, x: f64) -> f64 {
    100.0 * (base - x) / base
}

#[test]
fn default_scenario_reproduces_the_papers_gain() {
    let r = run("default");
    let (base, tilt) = (&r.variants[0], &r.variants[1]);
    assert_eq!(
        (base.name.as_str(), tilt.name.as_str()),
        ("baseline", "tilt")
    );
    let e = reduction(base.score.e_cum, tilt.score.e_cum);
    let m = reduction(base.score.mean, tilt.score.mean);
    let rmse = reduction(base.score.rmse, tilt.score.rmse);
    let p99 = reduction(base.score.p99, tilt.score.p99);
    println!("E_cum -{e:.1}%  mean -{m:.1}%  RMSE -{rmse:.1}%  p99 -{p99:.1}%");
    assert!(
        e >= 50.0 && m >= 50.0,
        "E_cum/mean reduction {e:.1}%/{m:.1}%"
    );
    assert!(rmse >= 45.0, "RMSE reduction {rmse:.1}%");
    assert!(p99 > 40.0, "p99 reduction {p99:.1}%");
    assert!(
        r.sim.false_detections > 100,
        "the scenario has false detections"
    );
    for v in &r.variants {
        assert_eq!(
            v.false_detections.accepted, 0,
            "{}: a false detection was accepted",
            v.name
        );
        assert_eq!(v.false_detections.total, r.sim.false_detections);
    }
    // The attitude errors (about 1°) are estimated to better than 0.3°.
    for (cam, rms) in &tilt.attitude_rms_deg {
        assert!(*rms < 0.3, "{cam}: attitude-error RMS {rms}°");
    }
}

#[test]
fn magnitude_only_pitch_keeps_the_gain() {
    // An oriented-box detector knows |pitch| but not its sign: the filter's magnitude-only
    // pitch observation must still carry the tilt gain (roll + |pitch| as the edge node gives).
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("scenarios/default.toml");
    let mut sc = Scenario::load(&path).unwrap();
    sc.duration_s = 120.0;
    for c in &mut sc.cameras {
        c.pitch_sign_known = false;
    }
    let r = run_scenario(&sc, None, false).unwrap();
    let (base, tilt) = (&r.variants[0], &r.variants[1]);
    let e = reduction(base.score.e_cum, tilt.score.e_cum);
    println!("magnitude-only pitch: E_cum -{e:.1}%");
    assert!(e >= 45.0, "E_cum reduction {e:.1}%");
    assert_eq!(tilt.false_detections.accepted, 0);
}

/// Tilt-bias estimates of the physical scenario: within this of the truth (degrees). Measured
/// (seed 7, 300 s): 0.036° at most (cam3 roll +1.964° for +2°); about twice that is allowed.
const TOL_DEG: f64 = 0.08;

#[test]
fn physical_scenario_needs_the_drag_and_bias_states() {
    let sc = Scenario::load(&Path::new(env!("CARGO_MANIFEST_DIR")).join("scenarios/physical.toml"))
        .unwrap();
    let r = run_scenario(&sc, None, false).unwrap();
    let names: Vec<&str> = r.variants.iter().map(|v| v.name.as_str()).collect();
    assert_eq!(names, ["baseline", "tilt", "tilt-no-drag-bias"]);
    let base = r.variants[0].score.e_cum;
    let with_states = reduction(base, r.variants[1].score.e_cum);
    let without = reduction(base, r.variants[2].score.e_cum);
    println!("with drag+bias states -{with_states:.1}%, without {without:.1}%");
    assert!(with_states >= 45.0, "tilt with states: {with_states:.1}%");
    assert!(
        without < 0.0,
        "without the states the tilt filter is expected to lose: {without:.1}%"
    );
    let k_d = r.variants[1].replay.drag.unwrap();
    assert!((k_d - 0.3).abs() < 0.05, "drag estimate {k_d}");
    // The truth is a 2° roll and pitch bias per camera with the signs of the scenario file;
    // each estimate has that sign and is within TOL_DEG of it.
    let replay = &r.variants[1].replay;
    assert_eq!(replay.tilt_bias.len(), sc.cameras.len());
    for (id, bias) in replay.camera_ids.iter().zip(&replay.tilt_bias) {
        let truth = sc
            .cameras
            .iter()
            .find(|c| c.id == id.as_str())
            .unwrap_or_else(|| panic!("camera {id} is not in the scenario"))
            .tilt_bias_deg;
        let b = bias.unwrap_or_else(|| panic!("{id}: no tilt bias estimate"));
        let est = [b[0].to_degrees(), b[1].to_degrees()];
        println!(
            "{id}: tilt bias roll {:+.3}° pitch {:+.3}° (truth {truth:?})",
            est[0], est[1]
        );
        for (k, axis) in ["roll", "pitch"].iter().enumerate() {
            assert!(
                (est[k] - truth[k]).abs() < TOL_DEG,
                "{id}: {axis} bias estimate {:.3}°, truth {}°",
                est[k],
                truth[k]
            );
        }
    }
}

#[test]
fn same_seed_gives_byte_identical_files() {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("scenarios/default.toml");
    let mut sc = Scenario::load(&path).unwrap();
    sc.duration_s = 30.0;
    let base = std::env::temp_dir().join(format!("tiltfuse-determinism-{}", std::process::id()));
    let (a, b) = (base.join("a"), base.join("b"));
    run_scenario(&sc, Some(&a), false).unwrap();
    run_scenario(&sc, Some(&b), false).unwrap();
    for f in [
        "observations.csv",
        "truth.csv",
        "estimates-baseline.csv",
        "estimates-tilt.csv",
        "results.txt",
    ] {
        let (x, y) = (
            std::fs::read(a.join(f)).unwrap(),
            std::fs::read(b.join(f)).unwrap(),
        );
        assert!(!x.is_empty());
        assert!(x == y, "{f} differs between identical runs");
    }
    sc.seed += 1;
    let c = base.join("c");
    run_scenario(&sc, Some(&c), false).unwrap();
    let (x, y) = (
        std::fs::read(a.join("observations.csv")).unwrap(),
        std::fs::read(c.join("observations.csv")).unwrap(),
    );
    assert!(x != y, "another seed gives other data");
    let _ = std::fs::remove_dir_all(&base);
}
