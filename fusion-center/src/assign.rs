//! Rectangular linear sum assignment with `f64` costs: the shortest augmenting path form of the
//! Hungarian method (Jonker & Volgenant 1987; the dual-potential formulation as in Burkard,
//! Dell'Amico & Martello, "Assignment Problems", section 4.4), O(min(r, c)² · max(r, c)).
//!
//! It serves global-nearest-neighbour association (detections to tracks in one camera frame)
//! and the GOSPA metric ([`crate::gospa`]). It is written here rather than taken from a crate:
//! `pathfinding`'s `kuhn_munkres` needs `Ord` integer weights, and scaling metric costs to
//! integers loses the ordering of close candidates. The solver is small and its tests compare
//! it with brute force over every injection.
//!
//! Forbidden pairs: a cost of `f64::INFINITY` means "never pair these". The solver then finds
//! the cheapest matching of min(rows, cols) pairs among the allowed ones, or returns
//! [`AssignError::Infeasible`] when no such matching exists. A caller that wants "leave this
//! row unassigned" as an option (GNN with a gate) adds one dummy column per row whose cost is
//! the price of not assigning it. NaN and `-∞` are rejected.

use nalgebra::DMatrix;

/// Why a cost matrix has no assignment.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum AssignError {
    /// A cost is NaN or `-∞` (`+∞`, "forbidden", is allowed).
    #[error("cost at row {row}, column {col} is {value}: costs must be finite or +inf")]
    NonFinite {
        /// Row of the offending entry.
        row: usize,
        /// Column of the offending entry.
        col: usize,
        /// The entry itself.
        value: f64,
    },
    /// A finite cost so large that sums of costs and the dual potentials could overflow.
    #[error("cost at row {row}, column {col} is {value}: magnitude above {limit:e}")]
    TooLarge {
        /// Row of the offending entry.
        row: usize,
        /// Column of the offending entry.
        col: usize,
        /// The entry itself.
        value: f64,
        /// The largest magnitude accepted for this matrix's shape.
        limit: f64,
    },
    /// The forbidden (`+∞`) entries leave no matching of min(rows, cols) pairs.
    #[error("no assignment of {pairs} pairs avoids the forbidden (+inf) costs")]
    Infeasible {
        /// The number of pairs that was required, min(rows, cols).
        pairs: usize,
    },
}

/// A minimum-cost assignment: each row has at most one column and each column at most one row,
/// with exactly min(rows, cols) pairs.
#[derive(Debug, Clone, PartialEq)]
pub struct Assignment {
    /// For every row, its column (`None` only when there are more rows than columns).
    pub row_to_col: Vec<Option<usize>>,
    /// For every column, its row (`None` only when there are more columns than rows): the
    /// inverse of `row_to_col`, which association code reads from the detection side.
    pub col_to_row: Vec<Option<usize>>,
    /// Sum of the costs of the assigned pairs (0 for an empty matrix).
    pub total: f64,
}

impl Assignment {
    /// The assigned `(row, col)` pairs in row order.
    pub fn pairs(&self) -> impl Iterator<Item = (usize, usize)> + '_ {
        self.row_to_col
            .iter()
            .enumerate()
            .filter_map(|(r, c)| c.map(|c| (r, c)))
    }
}

/// Minimum-cost assignment of rows to columns of `cost` (rows may be fewer or more than
/// columns). Ties are broken deterministically (the same matrix always gives the same pairs).
///
/// `f64::INFINITY` marks a forbidden pair (see the module doc); NaN, `-∞` and finite costs
/// whose magnitude could overflow the sums (above `f64::MAX / (4 · (rows + cols + 1))`) are
/// errors.
pub fn assign(cost: &DMatrix<f64>) -> Result<Assignment, AssignError> {
    let (rows, cols) = cost.shape();
    let limit = f64::MAX / (4.0 * (rows + cols + 1) as f64);
    for col in 0..cols {
        for row in 0..rows {
            let value = cost[(row, col)];
            if value.is_nan() || value == f64::NEG_INFINITY {
                return Err(AssignError::NonFinite { row, col, value });
            }
            if value.is_finite() && value.abs() > limit {
                return Err(AssignError::TooLarge {
                    row,
                    col,
                    value,
                    limit,
                });
            }
        }
    }
    let mut row_to_col = vec![None; rows];
    let mut col_to_row = vec![None; cols];
    if rows <= cols {
        let r2c = solve(rows, cols, |i, j| cost[(i, j)])?;
        for (r, &c) in r2c.iter().enumerate() {
            row_to_col[r] = Some(c);
            col_to_row[c] = Some(r);
        }
    } else {
        // More rows than columns: solve the transpose, whose rows are the columns.
        let c2r = solve(cols, rows, |i, j| cost[(j, i)])?;
        for (c, &r) in c2r.iter().enumerate() {
            row_to_col[r] = Some(c);
            col_to_row[c] = Some(r);
        }
    }
    let total = row_to_col
        .iter()
        .enumerate()
        .filter_map(|(r, c)| c.map(|c| cost[(r, c)]))
        .sum();
    Ok(Assignment {
        row_to_col,
        col_to_row,
        total,
    })
}

/// Shortest augmenting path for `n ≤ m`: returns the column of every row.
///
/// Rows are added one at a time; each addition grows a Dijkstra-like alternating tree on the
/// reduced costs `a(i, j) − u(i) − v(j) ≥ 0` from the new row until it reaches a free column,
/// updates the dual potentials `u`, `v` by the path length so that reduced costs stay
/// non-negative and the matched pairs tight, and flips the path. Index 0 of `u`, `p`, `way` is
/// the virtual start (the row being added), so rows and columns are 1-based inside.
///
/// Infinite costs give infinite reduced costs, which never become tight; if the tree cannot
/// reach any column through finite costs, no matching covers the rows added so far (Berge: a
/// matching that covered them would differ from the current one by an augmenting path).
fn solve(n: usize, m: usize, a: impl Fn(usize, usize) -> f64) -> Result<Vec<usize>, AssignError> {
    debug_assert!(n <= m);
    let mut u = vec![0.0_f64; n + 1];
    let mut v = vec![0.0_f64; m + 1];
    // p[j]: the row (1-based) matched to column j, 0 for none; p[0] is the row being added.
    let mut p = vec![0_usize; m + 1];
    let mut way = vec![0_usize; m + 1];
    let mut minv = vec![f64::INFINITY; m + 1];
    let mut used = vec![false; m + 1];
    for i in 1..=n {
        p[0] = i;
        let mut j0 = 0;
        minv.fill(f64::INFINITY);
        used.fill(false);
        loop {
            used[j0] = true;
            let i0 = p[j0];
            let mut delta = f64::INFINITY;
            let mut j1 = None;
            for j in 1..=m {
                if used[j] {
                    continue;
                }
                let cur = a(i0 - 1, j - 1) - u[i0] - v[j];
                if cur < minv[j] {
                    minv[j] = cur;
                    way[j] = j0;
                }
                if minv[j] < delta {
                    delta = minv[j];
                    j1 = Some(j);
                }
            }
            let Some(j1) = j1 else {
                return Err(AssignError::Infeasible { pairs: n });
            };
            for j in 0..=m {
                if used[j] {
                    u[p[j]] += delta;
                    v[j] -= delta;
                } else {
                    minv[j] -= delta;
                }
            }
            j0 = j1;
            if p[j0] == 0 {
                break;
            }
        }
        // Flip the alternating path back to the start.
        loop {
            let j1 = way[j0];
            p[j0] = p[j1];
            j0 = j1;
            if j0 == 0 {
                break;
            }
        }
    }
    let mut row_to_col = vec![0; n];
    for j in 1..=m {
        if p[j] != 0 {
            row_to_col[p[j] - 1] = j - 1;
        }
    }
    Ok(row_to_col)
}

#[cfg(test)]
mod tests;
