use super::*;
use protocol::files::TruthSample;

const S: i64 = 1_000_000_000;
const TAU: i64 = S / 2;

/// A target moving along x at `vx` m/s from `x0`, at `y`, sampled every 0.1 s for 20 s.
fn line(x0: f64, y: f64, vx: f64) -> TruthSeries {
    TruthSeries::new(
        (0..=200)
            .map(|k| {
                let t = k as f64 * 0.1;
                TruthSample {
                    t_ns: k * S / 10,
                    p: [x0 + vx * t, y, -50.0],
                    v: [vx, 0.0, 0.0],
                    a: [0.0; 3],
                }
            })
            .collect(),
    )
}

/// A row at `t_ns` predicting `truth`'s position at `t_ns + τ`, offset by `dy` in y.
fn row(truth: &TruthSeries, t_ns: i64, dy: f64, track: Option<u32>) -> TrackRow {
    let k = truth.at(t_ns + TAU).expect("inside the truth");
    let pred = [k.p.x, k.p.y + dy, k.p.z];
    TrackRow {
        track_id: track,
        row: EstimateRow {
            t_ns,
            p: pred,
            v: [0.0; 3],
            a: [0.0; 3],
            pred_t_ns: t_ns + TAU,
            pred_p: pred,
            sigma_p: [0.1; 3],
        },
    }
}

fn params() -> GospaParams {
    GospaParams::default()
}

#[test]
fn one_target_and_one_unnamed_track_score_as_the_single_target_scorer_does() {
    let truth = line(0.0, 0.0, 3.0);
    // Errors 0.5 m, then 12 m (beyond c = 10: missed and false at those steps), then 1 m.
    let rows: Vec<TrackRow> = (0..150)
        .map(|k| {
            let dy = match k {
                0..=49 => 0.5,
                50..=59 => 12.0,
                _ => 1.0,
            };
            row(&truth, k * S / 10, dy, None)
        })
        .collect();
    let truths = BTreeMap::from([(0, truth.clone())]);
    let s = score_targets(&truths, &rows, S, &params()).unwrap();
    let plain: Vec<EstimateRow> = rows.iter().map(|r| r.row).collect();
    assert_eq!(s.targets.len(), 1);
    assert_eq!(s.targets[0].score, score(&truth, &plain, S));
    assert_eq!(s.targets[0].tracks, vec![UNNAMED_TRACK]);
    assert_eq!(s.id_switches, 0);
    // Steps from t = 1 s: 40 at 0.5 m, 10 at 12 m, 90 at 1 m.
    assert_eq!(s.gospa.steps(), 140);
    assert_eq!((s.gospa.total_missed(), s.gospa.total_false()), (10, 10));
    // GOSPA of one pair is its distance below c, and c (= (c²/2 · 2)^½) beyond.
    let expected = (40.0 * 0.5 + 10.0 * 10.0 + 90.0 * 1.0) / 140.0;
    let mean = s.gospa.mean_d().unwrap();
    assert!((mean - expected).abs() < 1e-9, "{mean} vs {expected}");
}

#[test]
fn crossing_targets_whose_tracks_swap_count_two_switches() {
    // Target 1 flies +x along y = 0, target 2 -x along y = 4: they pass at t = 10 s.
    let (a, b) = (line(-30.0, 0.0, 3.0), line(30.0, 4.0, -3.0));
    let truths = BTreeMap::from([(1, a.clone()), (2, b.clone())]);
    let mut rows = Vec::new();
    for k in 0..150 {
        let t = k * S / 10;
        // Track 7 follows target 1 and track 8 target 2 until 10 s, then they swap.
        let (ta, tb) = if k < 100 { (7, 8) } else { (8, 7) };
        rows.push(row(&a, t, 0.2, Some(ta)));
        rows.push(row(&b, t, -0.2, Some(tb)));
    }
    let s = score_targets(&truths, &rows, 0, &params()).unwrap();
    assert_eq!(s.id_switches, 2);
    assert_eq!((s.gospa.total_missed(), s.gospa.total_false()), (0, 0));
    assert!((s.gospa.mean_d().unwrap() - (2.0f64 * 0.04).sqrt()).abs() < 1e-9);
    // Each track is paired with its first target for 100 steps and the other for 50.
    assert_eq!(s.targets[0].tracks, vec![7]);
    assert_eq!(s.targets[1].tracks, vec![8]);
    assert!(s.unassigned_tracks.is_empty());
    // Scored through the assigned track alone, target 1 sees track 7's second half on target 2.
    assert!(s.targets[0].score.max > 5.0);
}

#[test]
fn a_ghost_track_is_false_and_a_target_without_track_is_missed() {
    let (a, b) = (line(0.0, 0.0, 2.0), line(0.0, 50.0, 2.0));
    let truths = BTreeMap::from([(1, a.clone()), (2, b)]);
    let ghost_truth = line(0.0, -80.0, 2.0);
    let mut rows = Vec::new();
    for k in 0..100 {
        let t = k * S / 10;
        rows.push(row(&a, t, 0.0, Some(1)));
        rows.push(row(&ghost_truth, t, 0.0, Some(9)));
    }
    let s = score_targets(&truths, &rows, 0, &params()).unwrap();
    assert_eq!(s.gospa.steps(), 100);
    assert_eq!(s.gospa.total_missed(), 100);
    assert_eq!(s.gospa.total_false(), 100);
    assert_eq!(s.unassigned_tracks, vec![9]);
    assert_eq!(s.targets[1].tracks, Vec::<u32>::new());
    assert_eq!(s.targets[1].score.samples, 0);
    // d = (0 + c²/2 · (1 + 1))^½ = c at every step.
    assert!((s.gospa.mean_d().unwrap() - 10.0).abs() < 1e-9);
}

/// A list published twice at one time (a late arrival changed it) counts each track once,
/// with its later row: no false track, and the later rows' error.
#[test]
fn a_track_written_twice_at_one_time_counts_once_with_its_later_row() {
    let a = line(0.0, 0.0, 2.0);
    let truths = BTreeMap::from([(1, a.clone())]);
    let mut rows = Vec::new();
    for k in 0..100 {
        let t = k * S / 10;
        rows.push(row(&a, t, 3.0, Some(1)));
        rows.push(row(&a, t, 1.0, Some(1)));
    }
    let s = score_targets(&truths, &rows, 0, &params()).unwrap();
    assert_eq!(s.gospa.steps(), 100);
    assert_eq!((s.gospa.total_false(), s.gospa.total_missed()), (0, 0));
    assert!((s.gospa.mean_d().unwrap() - 1.0).abs() < 1e-9);
}

#[test]
fn invalid_parameters_are_errors() {
    let truths = BTreeMap::from([(1, line(0.0, 0.0, 1.0))]);
    let bad = GospaParams {
        c: -1.0,
        ..GospaParams::default()
    };
    assert!(score_targets(&truths, &[], 0, &bad).is_err());
}

#[test]
fn predictions_beyond_the_truth_file_are_not_scored_but_a_departed_target_is_absent() {
    // Target 1 lives 0–20 s, target 2 only 0–5 s; one track follows 1 through 25 s.
    let a = line(0.0, 0.0, 1.0);
    let b = TruthSeries::new(a.samples().iter().take(51).copied().collect());
    let truths = BTreeMap::from([(1, a.clone()), (2, b.clone())]);
    let mut rows: Vec<TrackRow> = (0..195)
        .map(|k| row(&a, k * S / 10, 0.0, Some(1)))
        .collect();
    for k in 195..250 {
        let mut r = rows[194];
        r.row.t_ns = k * S / 10;
        r.row.pred_t_ns = r.row.t_ns + TAU;
        rows.push(r);
    }
    let s = score_targets(&truths, &rows, 0, &params()).unwrap();
    // Predictions at or before 20 s are scored (t ≤ 19.5 s: 196 steps); target 2 is missed
    // at the steps predicting into its life (pred ≤ 5 s: t ≤ 4.5 s, 46 steps).
    assert_eq!(s.gospa.steps(), 196);
    assert_eq!(s.gospa.total_missed(), 46);
    assert_eq!(s.gospa.total_false(), 0);
}
