//! Roll-back and replay: any arrival order within the horizon gives exactly the estimates of
//! the capture-ordered run, nested late arrivals included; late and duplicate observations are
//! counted.

use fusion_center::config::ManeuverModel;
use fusion_center::estimator::EstimatorState;
use fusion_center::history::{History, Ingest};
use fusion_center::{Estimator, FilterConfig};
use protocol::Observation;
use rand::{Rng, SeedableRng};

mod common;
use common::observations;

/// The default filter, or the same as an IMM bank.
fn config(model: ManeuverModel) -> FilterConfig {
    let mut cfg = FilterConfig::default();
    cfg.process.model = model;
    cfg
}

fn estimator(model: ManeuverModel) -> Estimator {
    Estimator::new(config(model)).unwrap()
}

fn sorted_run(obs: &[Observation], model: ManeuverModel) -> Estimator {
    let mut sorted: Vec<&Observation> = obs.iter().collect();
    sorted.sort_by_key(|o| (o.t_capture, o.camera.clone(), o.seq));
    let mut tr = estimator(model);
    for o in sorted {
        let _ = tr.process(o);
    }
    tr
}

/// Every model of `a` equals `b`'s (one for the single filter), and so do the tracks.
fn assert_same(a: &Estimator, b: &Estimator, what: &str) {
    assert_eq!(a.time(), b.time(), "{what}: time");
    assert_eq!(a.models().len(), b.models().len(), "{what}: models");
    for (a, b) in a.models().iter().zip(b.models()) {
        assert_eq!(a.state().len(), b.state().len(), "{what}: dimension");
        let dx = (a.state() - b.state()).abs().max();
        let dp = (a.covariance() - b.covariance()).abs().max();
        assert!(
            dx <= 1e-9 && dp <= 1e-9,
            "{what}: state differs by {dx}, covariance by {dp}"
        );
    }
    let (ea, eb) = (a.estimate(), b.estimate());
    assert_eq!(ea.is_some(), eb.is_some(), "{what}: track");
    if let (Some(ea), Some(eb)) = (ea, eb) {
        for k in 0..3 {
            assert!(
                (ea.pred_position[k] - eb.pred_position[k]).abs() <= 1e-9,
                "{what}: prediction {:?} vs {:?}",
                ea.pred_position,
                eb.pred_position
            );
        }
    }
}

/// Arrival order: capture time plus a random delay; `late` of the messages get 0.3–0.8 s more.
fn arrival_order(
    obs: &[Observation],
    rng: &mut impl Rng,
    max_delay: f64,
    late: f64,
) -> Vec<Observation> {
    let mut timed: Vec<(i64, usize)> = obs
        .iter()
        .enumerate()
        .map(|(i, o)| {
            let mut d = rng.random_range(0.0..max_delay);
            if rng.random::<f64>() < late {
                d += rng.random_range(0.3..0.8);
            }
            (o.t_capture.ns() + (d * 1e9) as i64, i)
        })
        .collect();
    timed.sort();
    timed.into_iter().map(|(_, i)| obs[i].clone()).collect()
}

/// The multi-target tracker rolls back the same way: any arrival order within the horizon
/// gives the capture-ordered run's tracks (IDs, births, confirmations and counters included),
/// and the published track lists of every observation, once final, are the sorted run's.
#[test]
fn the_multi_target_tracker_rolls_back_to_the_sorted_run() {
    use fusion_center::multi::{MultiConfig, MultiTracker};
    let obs = observations(150, 1);
    let new = || MultiTracker::new(FilterConfig::default(), MultiConfig::default()).unwrap();
    let mut sorted: Vec<&Observation> = obs.iter().collect();
    sorted.sort_by_key(|o| (o.t_capture, o.camera.clone(), o.seq));
    let mut reference = new();
    let mut published = Vec::new();
    for o in sorted {
        let _ = reference.process(o);
        published.push(reference.estimates());
    }
    assert!(
        !reference.estimates().is_empty(),
        "the flight gives a confirmed track"
    );
    for seed in 0..3u64 {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(200 + seed);
        let mut h = History::around(new(), 2.0, 1 + seed as usize * 4);
        for o in arrival_order(&obs, &mut rng, 0.2, 0.1) {
            let r = h.push(o);
            assert!(!matches!(r, Ingest::TooLate | Ingest::Duplicate), "{r:?}");
        }
        assert!(h.counters().rollbacks > 10, "the shuffle caused roll-backs");
        assert_eq!(h.tracker().counters(), reference.counters(), "seed {seed}");
        let ids = |m: &MultiTracker| m.tracks().iter().map(|t| t.id()).collect::<Vec<_>>();
        assert_eq!(ids(h.tracker()), ids(&reference), "seed {seed}");
        let all = h.take_all_estimates();
        assert_eq!(all.len(), published.len(), "seed {seed}");
        for (k, (a, b)) in all.iter().zip(&published).enumerate() {
            assert_eq!(a.len(), b.len(), "seed {seed}, observation {k}");
            for ((ia, ea), (ib, eb)) in a.iter().zip(b) {
                assert_eq!(ia, ib);
                let d = (0..3)
                    .map(|i| (ea.pred_position[i] - eb.pred_position[i]).abs())
                    .fold(0.0, f64::max);
                assert!(d <= 1e-9, "seed {seed}, observation {k}: {d} m");
            }
        }
    }
}

/// Bursts handed over at once (`push_all`, one replay each) end exactly where pushing them one
/// by one ends, for the multi-target tracker and the single filter: the same tracker, counters
/// (but roll-backs), verdicts and estimates, with fewer observations re-applied.
#[test]
fn bursts_pushed_at_once_equal_pushing_one_by_one() {
    use fusion_center::multi::{MultiConfig, MultiTracker};
    let obs = observations(150, 1);
    let new = || MultiTracker::new(FilterConfig::default(), MultiConfig::default()).unwrap();
    for seed in 0..3u64 {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(300 + seed);
        // Late ones beyond the horizon too (0.3-0.8 s more with a 0.6 s horizon), and repeats.
        let mut arrivals = arrival_order(&obs, &mut rng, 0.2, 0.1);
        for i in (0..arrivals.len()).step_by(37) {
            let again = arrivals[i].clone();
            arrivals.insert(i + 3, again);
        }
        let mut bursts = Vec::new();
        let mut rest = arrivals.as_slice();
        while !rest.is_empty() {
            let n = rng.random_range(1..=12).min(rest.len());
            bursts.push(rest[..n].to_vec());
            rest = &rest[n..];
        }
        let horizon = 0.6;
        let mut one = History::around(new(), horizon, 1);
        let mut all = History::around(new(), horizon, 1);
        // As the live service runs it: no estimates kept, the same tracker.
        let mut lean = History::around(new(), horizon, 1).without_estimates();
        let mut single_one = History::new(estimator(ManeuverModel::Adaptive), horizon, 4);
        let mut single_all = History::new(estimator(ManeuverModel::Adaptive), horizon, 4);
        for burst in &bursts {
            for o in burst {
                one.push(o.clone());
                single_one.push(o.clone());
            }
            all.push_all(burst.iter().cloned());
            lean.push_all(burst.iter().cloned());
            single_all.push_all(burst.iter().cloned());
            assert_eq!(all.len(), one.len(), "seed {seed}: window");
        }
        let (a, b) = (one.counters(), all.counters());
        assert!(a.too_late > 0 && a.duplicates > 0, "seed {seed}: {a:?}");
        assert_eq!((a.too_late, a.duplicates), (b.too_late, b.duplicates));
        assert!(b.replayed < a.replayed, "seed {seed}: {b:?} vs {a:?}");
        assert_eq!(all.buckets(), one.buckets(), "seed {seed}");
        assert_eq!(all.tracker().counters(), one.tracker().counters());
        assert_eq!(all.tracker().estimates(), one.tracker().estimates());
        assert_eq!(lean.tracker().estimates(), one.tracker().estimates());
        assert_eq!(lean.counters(), all.counters());
        assert!(lean.take_all_estimates().is_empty());
        assert_eq!(all.take_all_estimates(), one.take_all_estimates());
        assert_same(single_all.tracker(), single_one.tracker(), "single");
        assert_eq!(single_all.buckets(), single_one.buckets(), "seed {seed}");
        assert_eq!(
            single_all.take_all_estimates(),
            single_one.take_all_estimates()
        );
    }
}

#[test]
fn random_shuffles_within_the_horizon_equal_the_sorted_run() {
    let obs = observations(150, 1);
    // The IMM bank rolls back the same way (its mixing and probabilities included).
    let runs = (0..6u64)
        .map(|s| (ManeuverModel::Adaptive, s))
        .chain((0..2u64).map(|s| (ManeuverModel::Imm, s)))
        .chain((0..2u64).map(|s| (ManeuverModel::ImmShared, s)));
    for (model, seed) in runs {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(100 + seed);
        let arrival = arrival_order(&obs, &mut rng, 0.2, 0.1);
        let mut h = History::new(estimator(model), 2.0, 1 + seed as usize * 3);
        let mut pushed = Vec::new();
        for (i, o) in arrival.into_iter().enumerate() {
            pushed.push(o.clone());
            let r = h.push(o);
            assert!(
                !matches!(r, Ingest::TooLate | Ingest::Duplicate),
                "push {i}: {r:?}"
            );
            // Every prefix of the arrival order: the tracker equals the sorted run of what
            // arrived so far (late arrivals nested inside earlier roll-backs included).
            if i % 97 == 0 {
                assert_same(
                    h.tracker(),
                    &sorted_run(&pushed, model),
                    &format!("{model:?} seed {seed}, after {i} arrivals"),
                );
            }
        }
        assert_same(
            h.tracker(),
            &sorted_run(&obs, model),
            &format!("{model:?} seed {seed}, final"),
        );
        assert!(h.counters().rollbacks > 10, "the shuffle caused roll-backs");
        let b = h.buckets();
        assert_eq!(b.iter().sum::<u64>(), obs.len() as u64, "accounting");
    }
}

#[test]
fn late_beyond_the_horizon_and_duplicates_are_counted() {
    let obs = observations(120, 2);
    let mut h = History::new(estimator(ManeuverModel::Adaptive), 1.0, 10);
    let (late, rest): (Vec<_>, Vec<_>) =
        obs.iter().cloned().enumerate().partition(|(i, _)| *i == 30);
    for (_, o) in &rest {
        assert!(matches!(h.push(o.clone()), Ingest::Applied(_)));
    }
    assert_eq!(h.push(late[0].1.clone()), Ingest::TooLate);
    assert_eq!(h.push(rest[rest.len() - 1].1.clone()), Ingest::Duplicate);
    assert_eq!(h.push(rest[rest.len() - 10].1.clone()), Ingest::Duplicate);
    let c = h.counters();
    assert_eq!((c.too_late, c.duplicates), (1, 2));
    assert_eq!(h.buckets().iter().sum::<u64>(), rest.len() as u64);
    // The window stays bounded: about 1 s of observations (90/s) and a few checkpoints.
    assert!(
        h.len() < 130 && h.checkpoints() < 15,
        "{} entries, {} checkpoints",
        h.len(),
        h.checkpoints()
    );
}

#[test]
fn a_checkpoint_budget_spaces_checkpoints_without_changing_the_result() {
    let obs = observations(150, 1);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
    let arrival = arrival_order(&obs, &mut rng, 0.2, 0.1);
    let mut h = History::new(estimator(ManeuverModel::Adaptive), 2.0, 1);
    // Room for about six checkpoints of the 25-state tracker.
    h.set_checkpoint_budget(6 * (25 * 25 + 100) * 8 + 6 * 4096);
    let mut most = 0;
    for o in arrival {
        assert!(!matches!(h.push(o), Ingest::TooLate | Ingest::Duplicate));
        most = most.max(h.checkpoints());
    }
    assert!(most <= 6, "{most} checkpoints held");
    assert!(h.counters().rollbacks > 10);
    assert_same(
        h.tracker(),
        &sorted_run(&obs, ManeuverModel::Adaptive),
        "budgeted history",
    );
}

#[test]
fn a_restored_tracker_continues_and_refuses_what_is_older() {
    let obs = observations(60, 1);
    let (first, second) = obs.split_at(obs.len() / 2);
    for model in [
        ManeuverModel::Adaptive,
        ManeuverModel::Imm,
        ManeuverModel::ImmShared,
    ] {
        let mut before = History::new(estimator(model), 2.0, 8);
        for o in first {
            before.push(o.clone());
        }
        // A new process from the snapshot of the first half.
        let state = before.tracker().to_state();
        let restored = Estimator::from_state(state.clone()).unwrap();
        assert_eq!(restored.to_state(), state);
        let mut after = History::new(estimator(model), 2.0, 8);
        after.restart_from(restored);
        assert_eq!(after.push(first[first.len() - 2].clone()), Ingest::TooLate);
        for o in second {
            before.push(o.clone());
            after.push(o.clone());
        }
        assert_same(
            after.tracker(),
            before.tracker(),
            &format!("{model:?} restored"),
        );
        // A state that does not fit its configuration is refused.
        let mut bad = state.clone();
        match &mut bad {
            EstimatorState::Single(s) => {
                s.x.pop();
            }
            EstimatorState::Imm(s) => {
                s.mu.push(0.0);
            }
        }
        assert!(Estimator::from_state(bad).is_err(), "{model:?}");
        // A state of the other model kind than its configuration names is refused.
        let mut other = state;
        match &mut other {
            EstimatorState::Single(s) => s.config.process.model = ManeuverModel::Imm,
            EstimatorState::Imm(s) => s.config.process.model = ManeuverModel::Adaptive,
        }
        assert!(Estimator::from_state(other).is_err(), "{model:?}");
    }
}
