//! Numerics of the unscented update: weights, a Cholesky that never panics, and the update of
//! a full augmented state from sigma points drawn in a camera's sub-space.

use crate::config::UkfConfig;
use nalgebra::{Cholesky, DMatrix, DVector, Dyn, SMatrix, SymmetricEigen};

/// Scaled unscented-transform weights for dimension n.
#[derive(Debug, Clone, PartialEq)]
pub struct Weights {
    /// Sigma-point spread `√(n + λ)`.
    pub spread: f64,
    /// Mean weight of the central point.
    pub mean0: f64,
    /// Covariance weight of the central point.
    pub cov0: f64,
    /// Weight of every other point (mean and covariance).
    pub other: f64,
}

impl Weights {
    /// Weights of the scaled unscented transform (Julier/Van der Merwe).
    pub fn new(n: usize, cfg: &UkfConfig) -> Self {
        let n = n as f64;
        let lambda = cfg.alpha * cfg.alpha * (n + cfg.kappa) - n;
        let c = n + lambda;
        Self {
            spread: c.sqrt(),
            mean0: lambda / c,
            cov0: lambda / c + (1.0 - cfg.alpha * cfg.alpha + cfg.beta),
            other: 1.0 / (2.0 * c),
        }
    }
}

/// How a factorisation had to be obtained.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Factorisation {
    /// Plain Cholesky succeeded.
    Direct,
    /// Needed diagonal jitter.
    Jitter,
    /// Needed eigenvalue clamping.
    EigenClamp,
}

/// Cholesky of a symmetric matrix with fallbacks: diagonal jitter, then eigenvalue clamping.
/// Returns `None` only for non-finite input.
///
/// The repairs work on the correlation matrix `D⁻¹ M D⁻¹` (`D = sqrt|diag M|`), so the jitter
/// and the eigenvalue floor are relative to each state's own variance: a covariance that mixes
/// m² position states with rad² attitude states is repaired without swamping the small ones
/// (review item: a jitter scaled by the trace was ~50 % of an attitude variance).
pub fn robust_cholesky(m: &DMatrix<f64>) -> Option<(Cholesky<f64, Dyn>, Factorisation)> {
    if m.iter().any(|v| !v.is_finite()) {
        return None;
    }
    if let Some(c) = Cholesky::new(m.clone()) {
        return Some((c, Factorisation::Direct));
    }
    let n = m.nrows();
    let d: Vec<f64> = (0..n).map(|i| m[(i, i)].abs().max(1e-300).sqrt()).collect();
    let corr = DMatrix::from_fn(n, n, |i, j| m[(i, j)] / (d[i] * d[j]));
    let scaled = |c: &DMatrix<f64>| DMatrix::from_fn(n, n, |i, j| c[(i, j)] * d[i] * d[j]);
    let mut jitter = 1e-12;
    for _ in 0..6 {
        let mut j = corr.clone();
        for i in 0..n {
            j[(i, i)] += jitter;
        }
        if Cholesky::new(j.clone()).is_some() {
            if let Some(c) = Cholesky::new(scaled(&j)) {
                return Some((c, Factorisation::Jitter));
            }
        }
        jitter *= 100.0;
    }
    let eig = SymmetricEigen::new(corr);
    let clamped = eig.eigenvalues.map(|l| l.max(1e-9));
    let rebuilt =
        &eig.eigenvectors * DMatrix::from_diagonal(&clamped) * eig.eigenvectors.transpose();
    let rebuilt = (&rebuilt + rebuilt.transpose()) * 0.5;
    Cholesky::new(scaled(&rebuilt)).map(|c| (c, Factorisation::EigenClamp))
}

/// Lower Cholesky factor of a small fixed-size symmetric matrix (its lower triangle is read),
/// or `None` unless it is positive definite with finite entries. The per-update factorisations
/// (a camera block's `P_ss`, the innovation covariance) go through here: written out for the
/// fixed size it costs a third of nalgebra's general routine in callgrind. The same
/// right-looking steps as [`cholesky_in_place`], in the same order (bit for bit the same
/// factor), as plain index loops: at these sizes the set-up of vectorised loops costs more
/// than it saves (5 × 5: a third of the instructions).
pub fn cholesky_lower<const N: usize>(a: &SMatrix<f64, N, N>) -> Option<SMatrix<f64, N, N>> {
    let mut l = *a;
    for j in 0..N {
        let d = l[(j, j)];
        // Also refuses NaN.
        if !(d > 0.0 && d.is_finite()) {
            return None;
        }
        let root = d.sqrt();
        let inv = 1.0 / root;
        l[(j, j)] = root;
        for i in j + 1..N {
            l[(i, j)] *= inv;
        }
        for i in 0..j {
            l[(i, j)] = 0.0;
        }
        for k in j + 1..N {
            let lkj = l[(k, j)];
            for i in k..N {
                l[(i, k)] -= l[(i, j)] * lkj;
            }
        }
    }
    Some(l)
}

/// The lower Cholesky factor of the `n × n` column-major matrix in `data`, in place (its lower
/// triangle is read, the strict upper triangle zeroed); `false` unless it is positive
/// definite with finite entries. Used for the shared-camera bank's factor of the camera
/// covariance (`crate::filter`'s `bank`), whose size is only known at run time.
#[inline(always)]
pub(crate) fn cholesky_in_place(data: &mut [f64], n: usize) -> bool {
    // Right-looking over the column-major data: each column is finished, then the trailing
    // lower triangle is reduced, always walking down contiguous columns. A non-finite entry
    // of the lower triangle reaches a later diagonal (`l_ii −= l_ij²`) and fails its test.
    for j in 0..n {
        let (done, rest) = data.split_at_mut((j + 1) * n);
        let col_j = &mut done[j * n..];
        let d = col_j[j];
        // Also refuses NaN.
        if !(d > 0.0 && d.is_finite()) {
            return false;
        }
        let root = d.sqrt();
        let inv = 1.0 / root;
        col_j[j] = root;
        for v in &mut col_j[j + 1..] {
            *v *= inv;
        }
        col_j[..j].fill(0.0);
        let col_j = &*col_j;
        for (k, col_k) in ((j + 1)..n).zip(rest.chunks_exact_mut(n)) {
            let lkj = col_j[k];
            for (v, lij) in col_k[k..].iter_mut().zip(&col_j[k..]) {
                *v -= lij * lkj;
            }
        }
    }
    true
}

/// Makes a matrix exactly symmetric.
pub fn symmetrize(m: &mut DMatrix<f64>) {
    let n = m.nrows();
    for i in 0..n {
        for j in (i + 1)..n {
            let v = 0.5 * (m[(i, j)] + m[(j, i)]);
            m[(i, j)] = v;
            m[(j, i)] = v;
        }
    }
}

/// Sigma points `[x, x + s·L_j, x − s·L_j]` as columns for a mean and a Cholesky factor.
pub fn sigma_points(mean: &DVector<f64>, chol_l: &DMatrix<f64>, spread: f64) -> DMatrix<f64> {
    let n = mean.len();
    let mut pts = DMatrix::<f64>::zeros(n, 2 * n + 1);
    pts.set_column(0, mean);
    for j in 0..n {
        let d = chol_l.column(j) * spread;
        pts.set_column(1 + j, &(mean + &d));
        pts.set_column(1 + n + j, &(mean - &d));
    }
    pts
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn weights_sum_to_one() {
        for cfg in [
            UkfConfig::default(),
            UkfConfig {
                alpha: 0.5,
                beta: 2.0,
                kappa: 0.0,
            },
        ] {
            let w = Weights::new(15, &cfg);
            assert!((w.mean0 + 30.0 * w.other - 1.0).abs() < 1e-12);
        }
    }

    #[test]
    fn sigma_points_reproduce_mean_and_covariance() {
        let p = DMatrix::from_row_slice(2, 2, &[4.0, 1.0, 1.0, 2.0]);
        let mean = DVector::from_vec(vec![1.0, -1.0]);
        let w = Weights::new(2, &UkfConfig::default());
        let (c, _) = robust_cholesky(&p).unwrap();
        let pts = sigma_points(&mean, &c.l(), w.spread);
        let mut m = DVector::zeros(2);
        for j in 0..5 {
            m += pts.column(j) * if j == 0 { w.mean0 } else { w.other };
        }
        assert!((&m - &mean).norm() < 1e-12);
        let mut cov = DMatrix::zeros(2, 2);
        for j in 0..5 {
            let d = pts.column(j) - &mean;
            cov += &d * d.transpose() * if j == 0 { w.cov0 } else { w.other };
        }
        assert!((cov - p).norm() < 1e-12);
    }

    /// Against nalgebra's general Cholesky on random positive definite matrices; refuses
    /// indefinite, semi-definite and NaN input as nalgebra does.
    #[test]
    fn fixed_size_cholesky_matches_nalgebra() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        for _ in 0..20 {
            let b = SMatrix::<f64, 15, 15>::from_fn(|_, _| rng.random_range(-1.0..1.0));
            let scale =
                SMatrix::<f64, 15, 15>::from_diagonal(&nalgebra::SVector::from_fn(|i, _| {
                    10f64.powi(i as i32 % 7 - 3)
                }));
            let a = scale * (b * b.transpose() + SMatrix::identity() * 1e-3) * scale;
            let mine = cholesky_lower(&a).unwrap();
            let theirs = Cholesky::new(a).unwrap().l();
            let err = (mine - theirs).amax() / theirs.amax();
            assert!(err < 1e-12, "{err}");
            assert!((mine * mine.transpose() - a).amax() < 1e-12 * a.amax());
        }
        let indefinite = nalgebra::Matrix2::new(1.0, 2.0, 2.0, 1.0);
        assert!(cholesky_lower(&indefinite).is_none());
        assert!(cholesky_lower(&nalgebra::Matrix2::new(1.0, 1.0, 1.0, 1.0)).is_none());
        assert!(cholesky_lower(&nalgebra::Matrix2::new(f64::NAN, 0.0, 0.0, 1.0)).is_none());
        assert!(cholesky_lower(&nalgebra::Matrix2::new(1.0, f64::NAN, f64::NAN, 1.0)).is_none());
    }

    #[test]
    fn indefinite_matrix_is_repaired_not_panicking() {
        let m = DMatrix::from_row_slice(2, 2, &[1.0, 2.0, 2.0, 1.0]);
        let (c, how) = robust_cholesky(&m).unwrap();
        assert_eq!(how, Factorisation::EigenClamp);
        assert!(c.l().iter().all(|v| v.is_finite()));
        let singular = DMatrix::from_row_slice(2, 2, &[1.0, 1.0, 1.0, 1.0]);
        assert!(robust_cholesky(&singular).is_some());
        let nan = DMatrix::from_row_slice(1, 1, &[f64::NAN]);
        assert!(robust_cholesky(&nan).is_none());
    }

    /// Review item: a nearly singular attitude block (rad²) beside m² position states. The
    /// repair keeps the small variances within a part per million; a trace-scaled jitter
    /// (the first round's) moved them by tens of per cent.
    #[test]
    fn repair_is_relative_to_each_states_own_variance() {
        let (big, small) = (1e4, 1e-8);
        let mut m = DMatrix::zeros(4, 4);
        m[(0, 0)] = big;
        m[(1, 1)] = big;
        m[(2, 2)] = small;
        m[(3, 3)] = small;
        // Correlation 1 + 1e-14: indefinite by rounding, as after many updates.
        m[(2, 3)] = small * (1.0 + 1e-14);
        m[(3, 2)] = m[(2, 3)];
        let (c, how) = robust_cholesky(&m).unwrap();
        assert_ne!(how, Factorisation::Direct);
        let rebuilt = c.l() * c.l().transpose();
        for i in 0..4 {
            let rel = (rebuilt[(i, i)] - m[(i, i)]).abs() / m[(i, i)];
            assert!(rel < 1e-6, "variance {i} moved by {rel}");
        }
    }
}
