//! The interacting-multiple-model bank (`fusion_center::imm`) against the plain tracker it is
//! made of, and its model probabilities on a flight that only one of its models can follow.

mod common;

use fusion_center::config::{ImmConfig, ManeuverModel};
use fusion_center::imm::ImmTracker;
use fusion_center::replay::{replay, ReplayOptions};
use fusion_center::FilterConfig;

fn fixed(psd: f64) -> FilterConfig {
    let mut cfg = FilterConfig {
        use_tilt: true,
        ..FilterConfig::default()
    };
    cfg.process.jerk_psd = psd;
    cfg.process.jerk_psd_vertical = psd;
    cfg.process.adaptive.enabled = false;
    cfg.process.model = ManeuverModel::Adaptive;
    cfg
}

/// `base` run as an IMM bank of these PSD factors (the same on both axes).
fn bank(base: FilterConfig, factors: &[f64]) -> FilterConfig {
    let mut cfg = base;
    cfg.process.model = ManeuverModel::Imm;
    cfg.process.imm = ImmConfig {
        psd_factors: factors.to_vec(),
        vertical_factors: Vec::new(),
        sojourn_s: 4.0,
        ..ImmConfig::default()
    };
    cfg
}

/// A bank of one model, and a bank of two identical ones, are the plain filter: mixing equal
/// Gaussians changes nothing and equal likelihoods keep the weights. Every estimate agrees.
#[test]
fn a_bank_of_identical_models_is_the_plain_filter() {
    let obs = common::observations(240, 7);
    let cfg = fixed(2.0);
    let plain = match replay(&obs, &cfg, ReplayOptions::default()) {
        Ok(o) => o,
        Err(e) => panic!("{e}"),
    };
    assert!(plain.steps.len() > 600, "{}", plain.steps.len());
    for factors in [vec![1.0], vec![1.0, 1.0]] {
        assert_same_track(&obs, &bank(cfg.clone(), &factors), &plain, &factors);
    }
}

/// Replays `obs` with `cfg`: every prediction and its σ equal `plain`'s to 1e-6 m.
fn assert_same_track(
    obs: &[protocol::Observation],
    cfg: &FilterConfig,
    plain: &fusion_center::replay::ReplayOutput,
    factors: &[f64],
) {
    let rows = match replay(obs, cfg, ReplayOptions::default()) {
        Ok(r) => r.steps.into_iter().map(|s| s.row).collect::<Vec<_>>(),
        Err(e) => panic!("{e}"),
    };
    assert_eq!(rows.len(), plain.steps.len(), "{factors:?}");
    for (a, b) in rows.iter().zip(&plain.steps) {
        for k in 0..3 {
            assert!(
                (a.pred_p[k] - b.row.pred_p[k]).abs() < 1e-6,
                "{factors:?} at {}: {:?} vs {:?}",
                a.t_ns,
                a.pred_p,
                b.row.pred_p
            );
            assert!((a.sigma_p[k] - b.row.sigma_p[k]).abs() < 1e-6);
        }
    }
}

/// The shared-camera bank (`model = "imm_shared"`) of one model, and of two identical ones,
/// is the plain filter too: with equal models its statistical linearisation is the plain
/// filter's unscented update, the merge of equal camera updates changes nothing, and equal
/// likelihoods keep the weights.
#[test]
fn a_shared_camera_bank_of_identical_models_is_the_plain_filter() {
    let obs = common::observations(240, 7);
    let cfg = fixed(2.0);
    let plain = match replay(&obs, &cfg, ReplayOptions::default()) {
        Ok(o) => o,
        Err(e) => panic!("{e}"),
    };
    for factors in [vec![1.0], vec![1.0, 1.0]] {
        let mut shared = bank(cfg.clone(), &factors);
        shared.process.model = ManeuverModel::ImmShared;
        assert_same_track(&obs, &shared, &plain, &factors);
    }
}

/// Mean 0.5 s-prediction error (m) over the second half of a replay of
/// `common::observations`, whose target flies a 20 m circle at 0.4 rad/s, 30 m up.
fn late_error(rows: &[protocol::files::EstimateRow]) -> f64 {
    let truth = |t_ns: i64| {
        let t = (t_ns - common::T0) as f64 * 1e-9;
        [20.0 * (0.4 * t).cos(), 20.0 * (0.4 * t).sin(), -30.0]
    };
    let late = &rows[rows.len() / 2..];
    late.iter()
        .map(|r| {
            let p = truth(r.pred_t_ns);
            (0..3)
                .map(|k| (r.pred_p[k] - p[k]).powi(2))
                .sum::<f64>()
                .sqrt()
        })
        .sum::<f64>()
        / late.len() as f64
}

fn fixed_error(obs: &[protocol::Observation], psd: f64) -> f64 {
    match replay(obs, &fixed(psd), ReplayOptions::default()) {
        Ok(o) => late_error(&o.steps.iter().map(|s| s.row).collect::<Vec<_>>()),
        Err(e) => panic!("{e}"),
    }
}

/// On a steady 3.2 m/s² turn (best fixed PSD about 0.5 m²/s⁵) a bank of a hopeless quiet
/// model (5e-4: 7.9 m alone) and a loud one (5: 0.17 m) predicts better than either, and a
/// bank of 0.5 and 50 puts most weight on 0.5 and predicts about as well. Measured: 0.13 m
/// and 0.11 m; a likelihood with the wrong sign, or no mixing, fails both.
#[test]
fn the_bank_follows_the_model_that_fits_the_flight() {
    let obs = common::observations(450, 11);
    let (quiet, loud, best, wild) = (
        fixed_error(&obs, 5e-4),
        fixed_error(&obs, 5.0),
        fixed_error(&obs, 0.5),
        fixed_error(&obs, 50.0),
    );
    assert!(
        quiet > 3.0 && loud < 0.3 && best < loud && wild > 2.0 * best,
        "{quiet} {loud} {best} {wild}"
    );
    let run = |factors: &[f64]| -> (f64, f64) {
        let mut imm = match ImmTracker::new(bank(fixed(5.0), factors)) {
            Ok(t) => t,
            Err(e) => panic!("{e}"),
        };
        let (mut rows, mut weights) = (Vec::new(), Vec::new());
        for o in &obs {
            if imm.process(o).is_ok() {
                if let Some(e) = imm.estimate() {
                    rows.push(protocol::files::EstimateRow::from(&e));
                    weights.push(imm.probabilities()[0]);
                }
            }
        }
        let late = &weights[weights.len() / 2..];
        (
            late_error(&rows),
            late.iter().sum::<f64>() / late.len() as f64,
        )
    };
    let (e, _) = run(&[1e-4, 1.0]);
    assert!(e < loud, "bank {e} vs its better model {loud}");
    let (e, w_quiet) = run(&[0.1, 10.0]);
    assert!(e < 1.15 * best, "bank {e} vs best fixed {best}");
    assert!(w_quiet > 0.6, "weight of the 0.5 m²/s⁵ model: {w_quiet}");
}

/// A shared-camera bank restored from its plain data (through the snapshot's encoding)
/// continues exactly as the original: the models and their probabilities are part of the
/// state, not only the combined track.
#[test]
fn a_shared_camera_bank_continues_exactly_from_its_snapshot() {
    use fusion_center::filter::{Tracker, TrackerState};
    let obs = common::observations(120, 11);
    let mut cfg = fixed(2.0);
    cfg.process.model = ManeuverModel::ImmShared;
    let mut original = Tracker::new(cfg).expect("valid config");
    let (first, rest) = obs.split_at(obs.len() / 2);
    for o in first {
        original.process(o).expect("valid observation");
    }
    let state = original.to_state();
    assert!(state.bank.as_ref().is_some_and(|b| b.models.len() == 3));
    let bytes = postcard::to_allocvec(&state).expect("encodable");
    let decoded: TrackerState = postcard::from_bytes(&bytes).expect("decodable");
    let mut restored = Tracker::from_state(decoded).expect("restorable");
    for o in rest {
        original.process(o).expect("valid observation");
        restored.process(o).expect("valid observation");
        assert_eq!(original.estimate(), restored.estimate());
    }
    assert_eq!(
        original.bank_probabilities().map(<[f64]>::to_vec),
        restored.bank_probabilities().map(<[f64]>::to_vec)
    );
    // A state of the bank is refused by a configuration without one, and the other way round.
    let mut plain = original.to_state();
    plain.config.process.model = ManeuverModel::Adaptive;
    assert!(Tracker::from_state(plain).is_err());
    let mut bankless = original.to_state();
    bankless.bank = None;
    assert!(Tracker::from_state(bankless).is_err());
}

/// The shared-camera bank's models set its process noise; the maneuver adaptation gathers
/// no evidence under it (it would be work and snapshot state for nothing), while the same
/// flight moves the adaptive single filter's.
#[test]
fn the_maneuver_adaptation_rests_under_the_shared_camera_bank() {
    use fusion_center::adapt::ManeuverAdaptation;
    use fusion_center::filter::Tracker;
    // 10 s: past the adaptation's start-up transient (2 window_s).
    let obs = common::observations(300, 11);
    let run = |model: ManeuverModel| {
        let mut cfg = FilterConfig {
            use_tilt: true,
            ..FilterConfig::default()
        };
        cfg.process.model = model;
        assert!(cfg.process.adaptive.enabled);
        let mut tracker = Tracker::new(cfg).expect("valid config");
        for o in &obs {
            tracker.process(o).expect("valid observation");
        }
        *tracker.adaptation()
    };
    let rested = run(ManeuverModel::ImmShared);
    assert_eq!(
        rested,
        ManeuverAdaptation {
            start: rested.start,
            ..ManeuverAdaptation::default()
        }
    );
    let adaptive = run(ManeuverModel::Adaptive);
    assert!(
        adaptive.made[0] > 0.0 && adaptive.t.is_some(),
        "{adaptive:?}"
    );
}
