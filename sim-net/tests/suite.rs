//! The scenario suite and the truth-free tuning: the committed suite covers what the issue
//! asks for, a suite run produces the oracle and tuned columns, and `fusion-center tune`'s
//! choice, made without truth, is close to the best choice made with it.

use fusion_center::config::ManeuverModel;
use fusion_center::tune::{evaluate, tune, Candidate, TuneGrid};
use fusion_center::FilterConfig;
use sim_net::scenario::{Pointing, Scenario};
use sim_net::score::score;
use sim_net::simulate::simulate;
use sim_net::suite::{run_one, scenario_files, SuiteOptions};
use std::path::Path;

fn suite_dir() -> std::path::PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("scenarios/suite")
}

#[test]
fn the_suite_spans_the_deployments_the_issue_names() {
    let files = scenario_files(&suite_dir()).unwrap();
    assert!(files.len() >= 8, "{} scenarios", files.len());
    let suite: Vec<Scenario> = files.iter().map(|f| Scenario::load(f).unwrap()).collect();
    let cams: Vec<usize> = suite.iter().map(|s| s.cameras.len()).collect();
    assert_eq!(cams.iter().min(), Some(&2));
    assert!(cams.iter().max() >= Some(&6));
    let all = || suite.iter().flat_map(|s| s.cameras.iter());
    let fov = all().map(|c| c.fov_x_deg);
    let (fmin, fmax) = fov.fold((f64::MAX, 0.0f64), |(a, b), f| (a.min(f), b.max(f)));
    assert!(fmin <= 10.0 && fmax >= 60.0, "FOV {fmin}..{fmax}");
    let rates = all().map(|c| c.frame_rate_hz);
    let (rmin, rmax) = rates.fold((f64::MAX, 0.0f64), |(a, b), f| (a.min(f), b.max(f)));
    assert!(rmin <= 10.0 && rmax >= 60.0, "rates {rmin}..{rmax}");
    assert!(all().any(|c| c.pointing == Pointing::Track && c.path.is_empty()));
    assert!(all().any(|c| !c.path.is_empty()), "a mobile camera");
    assert!(all().any(|c| c.pointing == Pointing::Fixed));
    assert!(suite
        .iter()
        .any(|s| s.tilt_truth.drag_per_s > 0.0
            && s.cameras.iter().any(|c| c.tilt_bias_deg != [0.0; 2])));
    let pd = suite.iter().map(|s| s.detection.true_probability);
    assert!(pd.clone().fold(1.0f64, f64::min) <= 0.7);
    assert!(suite.iter().any(|s| s.detection.false_probability >= 0.1));
    // Ranges from ~50 m to ~600 m between a camera and the geofence centre.
    let ranges: Vec<f64> = suite
        .iter()
        .flat_map(|s| {
            let c = s.trajectory.geofence_center;
            s.cameras.iter().map(move |cam| {
                let d: Vec<f64> = (0..3).map(|k| cam.position[k] - c[k]).collect();
                (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt()
            })
        })
        .collect();
    let (lo, hi) = ranges
        .iter()
        .fold((f64::MAX, 0.0f64), |(a, b), r| (a.min(*r), b.max(*r)));
    assert!(lo <= 60.0 && hi >= 500.0, "ranges {lo:.0}..{hi:.0} m");
}

/// One suite row on a short run: every column is filled, the oracle is the grid's best, the
/// tilt filter (the default IMM bank) beats the baseline on an aggressive flight, and so does
/// the other model (the adaptive single filter), which the bank beats there.
#[test]
fn a_suite_row_has_baseline_tilt_oracle_and_tuned() {
    let mut sc = Scenario::load(&suite_dir().join("racing-aggressive.toml")).unwrap();
    sc.duration_s = 40.0;
    let opts = SuiteOptions {
        oracle_grid: vec![0.5, 5.0, 50.0],
        tune: true,
        ..SuiteOptions::default()
    };
    let row = run_one(&sc, &opts).unwrap();
    assert!(
        row.accel_rms_mps2 > 3.0,
        "aggressive: {}",
        row.accel_rms_mps2
    );
    assert!(row.tilt.mean < row.baseline.mean, "{row:?}");
    assert!(opts.oracle_grid.contains(&row.oracle_jerk_psd));
    assert!(row.tuned.is_some() && row.tuned_settings.is_some());
    assert_eq!(row.other_model, ManeuverModel::Adaptive);
    assert!(row.other_tilt.mean < row.other_baseline.mean, "{row:?}");
    // README: on the racing flight the IMM bank predicts better than the adaptive filter.
    assert!(row.tilt.mean < row.other_tilt.mean, "{row:?}");
    let csv = sim_net::suite::format_csv(&[row]);
    let header: Vec<&str> = csv.lines().next().unwrap().split(',').collect();
    for col in [
        "scenario",
        "baseline_mean_m",
        "tilt_mean_m",
        "oracle_tilt_mean_m",
        "oracle_jerk_psd",
        "tuned_tilt_mean_m",
        "other_model",
        "other_tilt_mean_m",
    ] {
        assert!(header.contains(&col), "{col}");
    }
    assert_eq!(csv.lines().nth(1).unwrap().split(',').count(), header.len());
}

/// The truth-free criterion ranks process-noise settings like the truth does: on a simulated
/// flight, the setting `tune` picks from the observations alone predicts within 5 % of the
/// best setting of the same grid judged against truth, and a badly wrong PSD scores worse.
#[test]
fn tuning_without_truth_finds_what_truth_would() {
    let mut sc = Scenario::load(&suite_dir().join("patrol-moderate.toml")).unwrap();
    sc.duration_s = 80.0;
    let sim = simulate(&sc, |_| {});
    let obs: Vec<_> = sim.records.iter().map(|r| r.observation.clone()).collect();
    let from_ns = sim.truth.span().unwrap().0 + 10_000_000_000;
    let base = FilterConfig::default();
    let grid = TuneGrid {
        horizontal: vec![0.05, 0.5, 5.0, 50.0],
        vertical_ratio: vec![0.2],
        try_fixed: true,
        try_imm: true,
    };
    let truth_mean = |cfg: &FilterConfig| {
        let out = fusion_center::replay::replay(&obs, cfg, Default::default()).expect("replay");
        let rows: Vec<_> = out.steps.iter().map(|s| s.row).collect();
        score(&sim.truth, &rows, from_ns).mean
    };
    let report = tune(&obs, &base, &grid, |_, _| {}).unwrap();
    let best_by_truth = report
        .evaluated
        .iter()
        .map(|e| truth_mean(&e.candidate.apply(&base)))
        .fold(f64::INFINITY, f64::min);
    let tuned = truth_mean(&report.config);
    assert!(
        tuned <= best_by_truth * 1.05,
        "tuned {tuned:.3} m vs best of the grid by truth {best_by_truth:.3} m"
    );
    let wrong = evaluate(
        &obs,
        &base,
        Candidate {
            jerk_psd: 0.05,
            jerk_psd_vertical: 0.01,
            adaptive: false,
            model: fusion_center::config::ManeuverModel::Adaptive,
        },
    )
    .unwrap();
    assert!(wrong.score.unwrap() > report.best.score.unwrap());
    // The IMM bank is tried twice and chosen unless the best single filter scores better by
    // more than the margin.
    use fusion_center::config::ManeuverModel;
    let best_of = |model: ManeuverModel| {
        report
            .evaluated
            .iter()
            .filter(|e| e.candidate.model == model)
            .filter_map(|e| e.score)
            .fold(f64::INFINITY, f64::min)
    };
    let (imm, single) = (
        best_of(ManeuverModel::ImmShared),
        best_of(ManeuverModel::Adaptive),
    );
    assert_eq!(report.evaluated.len(), grid.candidate_count());
    assert!(imm.is_finite() && single.is_finite());
    let expected = if imm <= single * (1.0 + fusion_center::tune::IMM_MARGIN) {
        ManeuverModel::ImmShared
    } else {
        ManeuverModel::Adaptive
    };
    assert_eq!(
        report.best.candidate.model, expected,
        "IMM {imm}, single {single}"
    );
    assert_eq!(report.config.process.model, expected);
    // The written configuration is a complete, valid fusion.toml filter table.
    report.config.validate().unwrap();
}

/// README and ARCHITECTURE.md (lock-out): on the suite's two-camera flight (the whole 300 s,
/// as the suite table measures it) the adaptive single filter's mean 0.5 s-prediction error is
/// 0.591 m, and 0.643 m with the lock-out switched off (`gate.lockout_frames = 0`). The joint
/// IMM bank (`model = "imm"`) does not depend on it there: 0.481 m either way (its high level
/// follows the maneuvers the single filter's gate had refused).
#[test]
fn the_lockout_keeps_the_two_camera_flight_on_track() {
    use fusion_center::config::ManeuverModel;
    let sc = Scenario::load(&suite_dir().join("two-cameras-mixed.toml")).unwrap();
    let sim = simulate(&sc, |_| {});
    let obs: Vec<_> = sim.records.iter().map(|r| r.observation.clone()).collect();
    let from_ns = sim.truth.span().unwrap().0 + (sc.warmup_s * 1e9) as i64;
    let mean = |model: ManeuverModel, lockout: u32| {
        let mut cfg = FilterConfig::default();
        cfg.process.model = model;
        cfg.gate.lockout_frames = lockout;
        let out = fusion_center::replay::replay(&obs, &cfg, Default::default()).expect("replay");
        let rows: Vec<_> = out.steps.iter().map(|s| s.row).collect();
        score(&sim.truth, &rows, from_ns).mean
    };
    let default_lockout = FilterConfig::default().gate.lockout_frames;
    let with = mean(ManeuverModel::Adaptive, default_lockout);
    let without = mean(ManeuverModel::Adaptive, 0);
    assert!(
        (with - 0.591).abs() < 0.0015,
        "with the lock-out: {with:.4} m"
    );
    assert!((without - 0.643).abs() < 0.0015, "without: {without:.4} m");
    for lockout in [default_lockout, 0] {
        let imm = mean(ManeuverModel::Imm, lockout);
        assert!(
            (imm - 0.4814).abs() < 0.0015,
            "IMM, lock-out {lockout}: {imm:.4} m"
        );
    }
}

/// The accuracy issue's acceptance, on the whole suite as `sim-net suite` runs it (300 s per
/// flight, tune included) and as the README's table prints it: the default tilt filter and the
/// truth-free tuning within 5 % of the oracle on every flight; tilt ≥ 45 % better than the
/// baseline (E_cum) on every aggressive flight (acceleration RMS ≥ 4 m/s²) and better on the
/// gentle one; and the table's tilt and tuned means to the digit printed.
#[test]
fn the_whole_suite_meets_the_accuracy_acceptance_as_the_readme_prints_it() {
    let rows = sim_net::suite::run_suite(&suite_dir(), &SuiteOptions::default(), |_| {}).unwrap();
    // README, "Accuracy on flights the defaults were not tuned on" (2026-12-24, the
    // shared-camera bank with one regression on the camera states).
    let readme: [(&str, f64, f64); 9] = [
        // 0.1885 and 0.4715: the CSV's digits where the table's last one is a tie.
        ("close-six-10hz", 0.1885, 0.188),
        ("long-range-narrow", 1.202, 1.202),
        ("mobile-high-elevation", 0.155, 0.155),
        ("patrol-moderate", 0.135, 0.136),
        ("physical-drag-bias", 0.236, 0.236),
        ("poor-detection", 0.469, 0.468),
        ("racing-aggressive", 0.402, 0.378),
        ("survey-gentle", 0.168, 0.148),
        ("two-cameras-mixed", 0.507, 0.4715),
    ];
    assert_eq!(rows.len(), readme.len());
    for (row, (name, tilt, tuned)) in rows.iter().zip(readme) {
        assert_eq!(row.scenario, name);
        let tuned_mean = row.tuned.as_ref().map_or(f64::NAN, |t| t.mean);
        assert!(
            (row.tilt.mean - tilt).abs() <= 0.0005,
            "{name}: tilt {}",
            row.tilt.mean
        );
        assert!(
            (tuned_mean - tuned).abs() <= 0.0005,
            "{name}: tuned {tuned_mean}"
        );
        assert!(row.tilt_vs_oracle_percent() <= 5.0, "{name}: {row:?}");
        assert!(
            row.tuned_vs_oracle_percent().is_some_and(|p| p <= 5.0),
            "{name}: {row:?}"
        );
        if row.accel_rms_mps2 >= 4.0 {
            assert!(row.tilt_gain_percent() >= 45.0, "{name}: {row:?}");
        }
        if row.accel_rms_mps2 < 1.0 {
            assert!(row.tilt.e_cum < row.baseline.e_cum, "{name}: {row:?}");
        }
    }
}
