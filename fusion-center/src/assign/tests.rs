use super::*;
use proptest::prelude::*;

const INF: f64 = f64::INFINITY;

fn matrix(rows: &[&[f64]]) -> DMatrix<f64> {
    let cols = rows.first().map_or(0, |r| r.len());
    DMatrix::from_fn(rows.len(), cols, |i, j| rows[i][j])
}

/// The cheapest total over every injection of the smaller side into the larger one that
/// avoids `+∞`, by enumeration; `None` when every injection hits a forbidden entry.
fn brute_force(cost: &DMatrix<f64>) -> Option<f64> {
    let cost = if cost.nrows() <= cost.ncols() {
        cost.clone()
    } else {
        cost.transpose()
    };
    fn go(cost: &DMatrix<f64>, row: usize, used: &mut Vec<bool>, sum: f64, best: &mut f64) {
        if row == cost.nrows() {
            *best = best.min(sum);
            return;
        }
        for col in 0..cost.ncols() {
            if !used[col] && cost[(row, col)].is_finite() {
                used[col] = true;
                go(cost, row + 1, used, sum + cost[(row, col)], best);
                used[col] = false;
            }
        }
    }
    let mut best = INF;
    go(&cost, 0, &mut vec![false; cost.ncols()], 0.0, &mut best);
    best.is_finite().then_some(best)
}

/// The structural promises of an [`Assignment`] for `cost`: one column per row at most, one
/// row per column at most, min(rows, cols) pairs, the two maps inverse, no forbidden pair, and
/// `total` the sum of the chosen entries.
fn check_structure(cost: &DMatrix<f64>, a: &Assignment) {
    let (rows, cols) = cost.shape();
    assert_eq!(a.row_to_col.len(), rows);
    assert_eq!(a.col_to_row.len(), cols);
    assert_eq!(a.pairs().count(), rows.min(cols));
    let mut seen = vec![false; cols];
    let mut sum = 0.0;
    for (r, c) in a.pairs() {
        assert!(!seen[c], "column {c} assigned twice");
        seen[c] = true;
        assert_eq!(a.col_to_row[c], Some(r));
        assert!(cost[(r, c)].is_finite(), "forbidden pair ({r}, {c}) used");
        sum += cost[(r, c)];
    }
    assert_eq!(a.col_to_row.iter().flatten().count(), rows.min(cols));
    assert!((a.total - sum).abs() <= 1e-12 * (1.0 + sum.abs()));
}

#[test]
fn square_three_by_three_by_hand() {
    // The six permutations cost 6, 11, 9, 5, 7, 6: only (0→1, 1→0, 2→2) reaches 5.
    let cost = matrix(&[&[4.0, 1.0, 3.0], &[2.0, 0.0, 5.0], &[3.0, 2.0, 2.0]]);
    let a = assign(&cost).unwrap();
    assert_eq!(a.row_to_col, vec![Some(1), Some(0), Some(2)]);
    assert_eq!(a.col_to_row, vec![Some(1), Some(0), Some(2)]);
    assert_eq!(a.total, 5.0);
}

#[test]
fn two_by_four_beats_greedy() {
    // Greedy row by row takes (0, 0) = 1 and then pays 9 for row 1; the optimum swaps to
    // (0, 1) = 2 and (1, 0) = 1.
    let cost = matrix(&[&[1.0, 2.0, 9.0, 9.0], &[1.0, 9.0, 9.0, 9.0]]);
    let a = assign(&cost).unwrap();
    check_structure(&cost, &a);
    assert_eq!(a.row_to_col, vec![Some(1), Some(0)]);
    assert_eq!(a.col_to_row, vec![Some(1), Some(0), None, None]);
    assert_eq!(a.total, 3.0);
}

#[test]
fn four_by_two_beats_greedy() {
    // Greedy column by column takes (0, 0) = 0 and then 9 for column 1; the optimum is
    // (1, 0) = 1 and (0, 1) = 1, rows 2 and 3 left out.
    let cost = matrix(&[&[0.0, 1.0], &[1.0, 9.0], &[9.0, 9.0], &[9.0, 9.0]]);
    let a = assign(&cost).unwrap();
    check_structure(&cost, &a);
    assert_eq!(a.row_to_col, vec![Some(1), Some(0), None, None]);
    assert_eq!(a.col_to_row, vec![Some(1), Some(0)]);
    assert_eq!(a.total, 2.0);
}

#[test]
fn negative_costs_are_minimised_not_maximised() {
    let cost = matrix(&[&[-1.0, -5.0], &[-4.0, -1.0]]);
    let a = assign(&cost).unwrap();
    assert_eq!(a.row_to_col, vec![Some(1), Some(0)]);
    assert_eq!(a.total, -9.0);
}

#[test]
fn empty_matrices_have_empty_assignments() {
    for (rows, cols) in [(0, 0), (0, 3), (3, 0)] {
        let cost = DMatrix::<f64>::zeros(rows, cols);
        let a = assign(&cost).unwrap();
        assert_eq!(a.row_to_col, vec![None; rows]);
        assert_eq!(a.col_to_row, vec![None; cols]);
        assert_eq!(a.total, 0.0);
    }
}

#[test]
fn nan_and_negative_infinity_are_rejected_with_their_place() {
    let mut cost = DMatrix::from_element(2, 3, 1.0);
    cost[(1, 2)] = f64::NAN;
    match assign(&cost) {
        Err(AssignError::NonFinite {
            row: 1,
            col: 2,
            value,
        }) => assert!(value.is_nan()),
        other => panic!("expected NonFinite at (1, 2), got {other:?}"),
    }
    cost[(1, 2)] = 1.0;
    cost[(0, 1)] = f64::NEG_INFINITY;
    assert_eq!(
        assign(&cost),
        Err(AssignError::NonFinite {
            row: 0,
            col: 1,
            value: f64::NEG_INFINITY
        })
    );
}

#[test]
fn huge_costs_are_rejected_before_they_overflow() {
    // 1e308 + 1e308 is +inf: the total (and the potentials) would overflow.
    let cost = DMatrix::from_element(2, 2, 1e308);
    assert!(matches!(
        assign(&cost),
        Err(AssignError::TooLarge { row: 0, col: 0, .. })
    ));
    // Just under the limit is fine.
    let limit = f64::MAX / (4.0 * 5.0);
    let a = assign(&DMatrix::from_element(2, 2, limit)).unwrap();
    assert!(a.total.is_finite());
}

#[test]
fn forbidden_pairs_are_avoided() {
    // Without the +inf, (0, 0) + (1, 1) = 2 would win; with it the only choice costs 7.
    let cost = matrix(&[&[1.0, 3.0], &[4.0, INF]]);
    let a = assign(&cost).unwrap();
    assert_eq!(a.row_to_col, vec![Some(1), Some(0)]);
    assert_eq!(a.total, 7.0);
    // A row with every pair forbidden may be the one left out when rows outnumber columns.
    let cost = matrix(&[&[INF, INF], &[1.0, 2.0], &[3.0, 5.0]]);
    let a = assign(&cost).unwrap();
    check_structure(&cost, &a);
    assert_eq!(a.row_to_col, vec![None, Some(1), Some(0)]);
    assert_eq!(a.total, 5.0);
}

#[test]
fn forbidden_pairs_that_leave_no_matching_are_infeasible() {
    assert_eq!(
        assign(&matrix(&[&[INF, INF], &[1.0, 2.0]])),
        Err(AssignError::Infeasible { pairs: 2 })
    );
    // Both rows can only go to column 0 (Hall's condition fails with no all-inf row).
    assert_eq!(
        assign(&matrix(&[&[1.0, INF, INF], &[2.0, INF, INF]])),
        Err(AssignError::Infeasible { pairs: 2 })
    );
    assert_eq!(
        assign(&matrix(&[&[1.0, 2.0], &[INF, INF], &[INF, INF]])),
        Err(AssignError::Infeasible { pairs: 2 })
    );
}

#[test]
fn gnn_with_dummy_columns_leaves_gated_out_rows_unassigned() {
    // Two detections, one track, gate price 4: detection 1 is outside the gate (+inf to the
    // track), so it takes its dummy column; detection 0 pairs with the track at 1 < 4.
    let cost = matrix(&[&[1.0, 4.0, INF], &[INF, INF, 4.0]]);
    let a = assign(&cost).unwrap();
    assert_eq!(a.row_to_col, vec![Some(0), Some(2)]);
    assert_eq!(a.total, 5.0);
}

#[test]
fn a_large_random_matrix_gives_a_valid_assignment_no_worse_than_identity() {
    use rand::{Rng, SeedableRng};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(15);
    let cost = DMatrix::from_fn(60, 80, |_, _| rng.random_range(-10.0..10.0));
    let a = assign(&cost).unwrap();
    check_structure(&cost, &a);
    let identity: f64 = (0..60).map(|i| cost[(i, i)]).sum();
    assert!(a.total <= identity);
}

/// Entries from a small integer set (many ties), reals of both signs, and sometimes `+∞`.
fn entry() -> impl Strategy<Value = f64> {
    prop_oneof![
        4 => (-3_i32..=3).prop_map(f64::from),
        4 => -100.0..100.0_f64,
        1 => Just(INF),
    ]
}

fn cost_matrix() -> impl Strategy<Value = DMatrix<f64>> {
    (0_usize..=6, 0_usize..=6).prop_flat_map(|(rows, cols)| {
        proptest::collection::vec(entry(), rows * cols)
            .prop_map(move |v| DMatrix::from_vec(rows, cols, v))
    })
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(2000))]

    #[test]
    fn total_matches_brute_force_over_all_injections(cost in cost_matrix()) {
        match (assign(&cost), brute_force(&cost)) {
            (Ok(a), Some(best)) => {
                check_structure(&cost, &a);
                prop_assert!(
                    (a.total - best).abs() <= 1e-9 * (1.0 + best.abs()),
                    "solver {} brute force {} for {}", a.total, best, cost
                );
            }
            (Err(AssignError::Infeasible { pairs }), None) => {
                prop_assert_eq!(pairs, cost.nrows().min(cost.ncols()));
            }
            (got, want) => prop_assert!(false, "solver {:?} brute force {:?} for {}", got, want, cost),
        }
    }

    #[test]
    fn transposing_swaps_the_maps_and_keeps_the_total(cost in cost_matrix()) {
        let (a, t) = (assign(&cost), assign(&cost.transpose()));
        match (a, t) {
            (Ok(a), Ok(t)) => {
                prop_assert!((a.total - t.total).abs() <= 1e-9 * (1.0 + a.total.abs()));
                check_structure(&cost.transpose(), &t);
            }
            (Err(e), Err(f)) => prop_assert_eq!(e, f),
            (a, t) => prop_assert!(false, "{:?} vs transposed {:?}", a, t),
        }
    }
}
