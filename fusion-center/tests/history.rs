//! Roll-back and replay: any arrival order within the horizon gives exactly the estimates of
//! the capture-ordered run, nested late arrivals included; late and duplicate observations are
//! counted.

use fusion_center::history::{History, Ingest};
use fusion_center::{FilterConfig, Tracker};
use protocol::Observation;
use rand::{Rng, SeedableRng};

mod common;
use common::observations;

fn sorted_run(obs: &[Observation]) -> Tracker {
    let mut sorted: Vec<&Observation> = obs.iter().collect();
    sorted.sort_by_key(|o| (o.t_capture, o.camera.clone(), o.seq));
    let mut tr = Tracker::new(FilterConfig::default()).unwrap();
    for o in sorted {
        let _ = tr.process(o);
    }
    tr
}

fn assert_same(a: &Tracker, b: &Tracker, what: &str) {
    assert_eq!(a.time(), b.time(), "{what}: time");
    assert_eq!(a.state().len(), b.state().len(), "{what}: dimension");
    let dx = (a.state() - b.state()).abs().max();
    let dp = (a.covariance() - b.covariance()).abs().max();
    assert!(
        dx <= 1e-9 && dp <= 1e-9,
        "{what}: state differs by {dx}, covariance by {dp}"
    );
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

#[test]
fn random_shuffles_within_the_horizon_equal_the_sorted_run() {
    let obs = observations(150, 1);
    for seed in 0..6u64 {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(100 + seed);
        let arrival = arrival_order(&obs, &mut rng, 0.2, 0.1);
        let mut h = History::new(
            Tracker::new(FilterConfig::default()).unwrap(),
            2.0,
            1 + seed as usize * 3,
        );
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
                    &sorted_run(&pushed),
                    &format!("seed {seed}, after {i} arrivals"),
                );
            }
        }
        assert_same(
            h.tracker(),
            &sorted_run(&obs),
            &format!("seed {seed}, final"),
        );
        assert!(h.counters().rollbacks > 10, "the shuffle caused roll-backs");
        let b = h.buckets();
        assert_eq!(b.iter().sum::<u64>(), obs.len() as u64, "accounting");
    }
}

#[test]
fn late_beyond_the_horizon_and_duplicates_are_counted() {
    let obs = observations(120, 2);
    let mut h = History::new(Tracker::new(FilterConfig::default()).unwrap(), 1.0, 10);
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
    let mut h = History::new(Tracker::new(FilterConfig::default()).unwrap(), 2.0, 1);
    // Room for about six checkpoints of the 25-state tracker.
    h.set_checkpoint_budget(6 * (25 * 25 + 100) * 8 + 6 * 4096);
    let mut most = 0;
    for o in arrival {
        assert!(!matches!(h.push(o), Ingest::TooLate | Ingest::Duplicate));
        most = most.max(h.checkpoints());
    }
    assert!(most <= 6, "{most} checkpoints held");
    assert!(h.counters().rollbacks > 10);
    assert_same(h.tracker(), &sorted_run(&obs), "budgeted history");
}

#[test]
fn a_restored_tracker_continues_and_refuses_what_is_older() {
    let obs = observations(60, 1);
    let (first, second) = obs.split_at(obs.len() / 2);
    let mut before = History::new(Tracker::new(FilterConfig::default()).unwrap(), 2.0, 8);
    for o in first {
        before.push(o.clone());
    }
    // A new process from the snapshot of the first half.
    let state = before.tracker().to_state();
    let restored = Tracker::from_state(state.clone()).unwrap();
    assert_eq!(restored.to_state(), state);
    let mut after = History::new(Tracker::new(FilterConfig::default()).unwrap(), 2.0, 8);
    after.restart_from(restored);
    assert_eq!(after.push(first[first.len() - 2].clone()), Ingest::TooLate);
    for o in second {
        before.push(o.clone());
        after.push(o.clone());
    }
    assert_same(after.tracker(), before.tracker(), "restored");
    // A state that does not fit its configuration is refused.
    let mut bad = state;
    bad.x.pop();
    assert!(Tracker::from_state(bad).is_err());
}
