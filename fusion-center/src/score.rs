//! Scoring of estimates against truth (paper eq. pred_error and its table).

pub mod targets;

use crate::truth::TruthSeries;
use nalgebra::{Matrix3, Vector3};
use protocol::files::EstimateRow;

/// Prediction-error statistics of one estimates series.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Score {
    /// Rows scored.
    pub samples: usize,
    /// Scored time span Σ(t_{k+1} − t_k) (s).
    pub duration_s: f64,
    /// Cumulative error `E_cum = Σ e_k (t_{k+1} − t_k)` (m·s).
    pub e_cum: f64,
    /// Time-weighted mean error `E_cum / duration` (m).
    pub mean: f64,
    /// Time-weighted RMS error (m).
    pub rmse: f64,
    /// 99th percentile of the per-update errors (m).
    pub p99: f64,
    /// Largest per-update error (m).
    pub max: f64,
}

/// Per-row prediction errors `e_k = ‖p_pred(t_k) − p_true(t_k + τ)‖` for rows at or after
/// `from_ns` whose prediction time lies inside the truth, with the row time.
pub fn prediction_errors(
    truth: &TruthSeries,
    rows: &[EstimateRow],
    from_ns: i64,
) -> Vec<(i64, f64)> {
    rows.iter()
        .filter(|r| r.t_ns >= from_ns)
        .filter_map(|r| {
            let k = truth.at(r.pred_t_ns)?;
            Some((r.t_ns, (Vector3::from(r.pred_p) - k.p).norm()))
        })
        .collect()
}

/// Scores rows from `from_ns` on (the warm-up is excluded by the caller's choice of `from_ns`).
pub fn score(truth: &TruthSeries, rows: &[EstimateRow], from_ns: i64) -> Score {
    let errors = prediction_errors(truth, rows, from_ns);
    let mut e_cum = 0.0;
    let mut e2 = 0.0;
    let mut duration = 0.0;
    for w in errors.windows(2) {
        let dt = (w[1].0 - w[0].0) as f64 * 1e-9;
        e_cum += w[0].1 * dt;
        e2 += w[0].1 * w[0].1 * dt;
        duration += dt;
    }
    let mut sorted: Vec<f64> = errors.iter().map(|e| e.1).collect();
    sorted.sort_by(f64::total_cmp);
    let p99 = protocol::stats::quantile(&sorted, 0.99).unwrap_or(f64::NAN);
    Score {
        samples: errors.len(),
        duration_s: duration,
        e_cum,
        mean: if duration > 0.0 {
            e_cum / duration
        } else {
            f64::NAN
        },
        rmse: if duration > 0.0 {
            (e2 / duration).sqrt()
        } else {
            f64::NAN
        },
        p99,
        max: sorted.last().copied().unwrap_or(f64::NAN),
    }
}

/// Normalised estimation error squared of the position, `(p̂ − p)ᵀ P⁻¹ (p̂ − p)`, or `None`
/// outside the truth or for a singular covariance.
pub fn position_nees(truth: &TruthSeries, row: &EstimateRow, pos_cov: &[f64; 9]) -> Option<f64> {
    let k = truth.at(row.t_ns)?;
    let e = Vector3::from(row.p) - k.p;
    let cov = Matrix3::from_row_slice(pos_cov);
    let inv = cov.try_inverse()?;
    Some(e.dot(&(inv * e)))
}

#[cfg(test)]
mod tests {
    use super::*;
    use protocol::files::TruthSample;

    fn row(t_s: f64, pred: [f64; 3]) -> EstimateRow {
        let t_ns = (t_s * 1e9) as i64;
        EstimateRow {
            t_ns,
            p: [0.0; 3],
            v: [0.0; 3],
            a: [0.0; 3],
            pred_t_ns: t_ns + 500_000_000,
            pred_p: pred,
            sigma_p: [1.0; 3],
        }
    }

    #[test]
    fn hand_case() {
        // Truth at rest at the origin.
        let truth = TruthSeries::new(
            (0..=100)
                .map(|k| TruthSample {
                    t_ns: k * 100_000_000,
                    p: [0.0; 3],
                    v: [0.0; 3],
                    a: [0.0; 3],
                })
                .collect(),
        );
        let rows = vec![
            row(0.0, [1.0, 0.0, 0.0]),
            row(1.0, [0.0, 2.0, 0.0]),
            row(3.0, [0.0, 0.0, 3.0]),
        ];
        let s = score(&truth, &rows, 0);
        // E_cum = 1·1 + 2·2 = 5 over 3 s.
        assert!((s.e_cum - 5.0).abs() < 1e-12);
        assert!((s.mean - 5.0 / 3.0).abs() < 1e-12);
        assert!((s.rmse - (9.0f64 / 3.0).sqrt()).abs() < 1e-12);
        assert_eq!(s.max, 3.0);
        assert_eq!(s.p99, 3.0);
        // Warm-up excludes the first row.
        let s = score(&truth, &rows, 500_000_000);
        assert!((s.e_cum - 4.0).abs() < 1e-12);
    }
}
