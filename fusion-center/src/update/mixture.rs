//! JPDA's update (Bar-Shalom & Fortmann 1988, §6.4; Bar-Shalom, Willett & Tian, "Tracking and
//! Data Fusion", eq. 6.4.2-9): one camera block updated with every gated detection at once,
//! each weighted by its marginal association probability `β_j`, the chance of none `β_0`.
//!
//! With the combined innovation `ν̄ = Σ β_j ν_j` and the gain `K`,
//! `x ← x + K ν̄` and `P ← P − (1 − β_0) K P_zz Kᵀ + K (Σ β_j ν_j ν_jᵀ − ν̄ ν̄ᵀ) Kᵀ`: the
//! ordinary update's covariance reduction, scaled by the chance that one of the detections is
//! the target's, plus the spread of the innovations (the uncertainty of the origin). In the
//! square-root form of [`super::kalman_update`] (`K = U L_z⁻¹`, `w_j = L_z⁻¹ ν_j`) that is
//! `x ← x + U w̄` and `P ← P − U C Uᵀ` with the 5×5
//! `C = (1 − β_0) I − Σ β_j w_j w_jᵀ + w̄ w̄ᵀ`.

use super::{gain_factor, Applied, BlockStats, Masked};
use crate::layout::ACC;
use nalgebra::{DMatrix, DVector, Matrix5, Vector5};

/// Applies the JPDA mixture update in place: `masked` names the components every weighted
/// detection has (their measurement σ; the innovation covariance is common to all of them),
/// `innovations` holds each detection's `(β_j, ν_j)` (ν zero in the slots `masked` leaves
/// out) and `beta0` the chance that none is the target's. Returns the combined innovation and
/// the acceleration correction, or `None` (state untouched) when the weights are not a
/// distribution, a number is not finite or the covariance would lose positivity.
pub(crate) fn kalman_update_mixture<const NS: usize>(
    x: &mut DVector<f64>,
    p: &mut DMatrix<f64>,
    stats: &BlockStats<NS>,
    masked: &Masked,
    innovations: &[(f64, Vector5<f64>)],
    beta0: f64,
    inflation: f64,
) -> Option<Applied> {
    let total: f64 = beta0 + innovations.iter().map(|(b, _)| b).sum::<f64>();
    let weights_ok =
        beta0 >= 0.0 && innovations.iter().all(|(b, _)| *b >= 0.0) && (total - 1.0).abs() < 1e-9;
    if !weights_ok || innovations.is_empty() {
        return None;
    }
    let (u, lz) = gain_factor(p, stats, masked, inflation)?;
    let n = x.len();
    let mut w_bar = Vector5::zeros();
    let mut spread = Matrix5::zeros();
    let mut nu_bar = Vector5::zeros();
    for (beta, nu) in innovations {
        let w = lz.solve_lower_triangular(nu)?;
        w_bar += w * *beta;
        spread += w * w.transpose() * *beta;
        nu_bar += nu * *beta;
    }
    let c = Matrix5::identity() * (1.0 - beta0) - spread + w_bar * w_bar.transpose();
    let uk: [&[f64]; 5] = std::array::from_fn(|k| &u[k * n..(k + 1) * n]);
    let dx: Vec<f64> = (0..n)
        .map(|i| (0..5).map(|k| uk[k][i] * w_bar[k]).sum())
        .collect();
    // V = U C (n×5): P ← P − V Uᵀ, then the exact mirror (C is symmetric, the two products
    // of a pair round differently).
    let v: Vec<f64> = (0..5)
        .flat_map(|k| (0..n).map(move |i| (0..5).map(|l| uk[l][i] * c[(l, k)]).sum::<f64>()))
        .collect();
    if v.iter().chain(&dx).any(|e| !e.is_finite()) {
        return None;
    }
    let reduction = |i: usize, j: usize| (0..5).map(|k| v[k * n + i] * uk[k][j]).sum::<f64>();
    for i in 0..n {
        if p[(i, i)] - reduction(i, i) <= 0.0 {
            return None;
        }
    }
    // The correction's predicted variance for the adaptation: the ordinary update's
    // `diag(K P_zz Kᵀ) = diag(U Uᵀ)` scaled by the chance that a detection is the target's (the
    // net reduction above also holds the spread term and can be near zero on ambiguous frames).
    let acc_correction_var: [f64; 3] = std::array::from_fn(|a| {
        (1.0 - beta0) * (0..5).map(|k| uk[k][ACC + a] * uk[k][ACC + a]).sum::<f64>()
    });
    for j in 0..n {
        for i in 0..=j {
            let r = 0.5 * (reduction(i, j) + reduction(j, i));
            p[(i, j)] -= r;
            if i != j {
                p[(j, i)] = p[(i, j)];
            }
        }
    }
    for (xi, d) in x.as_mut_slice().iter_mut().zip(&dx) {
        *xi += d;
    }
    Some(Applied {
        nu: nu_bar,
        acc_correction: [dx[ACC], dx[ACC + 1], dx[ACC + 2]],
        acc_correction_var,
    })
}

#[cfg(test)]
mod tests {
    use super::kalman_update_mixture;
    use crate::update::tests::assert_close;
    use crate::update::{kalman_update, BlockStats, Masked};
    use nalgebra::{DMatrix, DVector, SMatrix};

    const NS: usize = 12;
    const N: usize = 20;

    fn setup() -> (
        DVector<f64>,
        DMatrix<f64>,
        BlockStats<NS>,
        SMatrix<f64, NS, 5>,
    ) {
        crate::update::tests::random_case(9)
    }

    fn masked(value: [f64; 5]) -> Masked {
        Masked {
            present: [true, true, false, true, true],
            value,
            sigma: [0.01, 0.02, 1.0, 0.05, 0.07],
        }
    }

    /// One detection for certain (`β = 1`, `β_0 = 0`) is the ordinary update.
    #[test]
    fn a_certain_detection_is_the_ordinary_update() {
        let (x, p, stats, _) = setup();
        let m = masked([0.13, -0.17, 0.0, 0.02, 0.04]);
        let (mut x1, mut p1) = (x.clone(), p.clone());
        let a1 = kalman_update(&mut x1, &mut p1, &stats, &m, 2.0).unwrap();
        let (mut x2, mut p2) = (x.clone(), p.clone());
        let nu = m.innovation(&stats.zbar);
        let a2 =
            kalman_update_mixture(&mut x2, &mut p2, &stats, &m, &[(1.0, nu)], 0.0, 2.0).unwrap();
        for k in 0..3 {
            let (v1, v2) = (a1.acc_correction_var[k], a2.acc_correction_var[k]);
            assert!(v1 > 0.0 && (v1 - v2).abs() < 1e-12 * v1, "{v1} {v2}");
        }
        assert_close(&x2, &x1, 1e-12);
        assert_close(&p2, &p1, 1e-12);
    }

    /// Two detections and a miss against the textbook formula with an explicit gain:
    /// `x + K ν̄`, `P − (1 − β_0) K P_zz Kᵀ + K (Σ β ν νᵀ − ν̄ ν̄ᵀ) Kᵀ` over the present slots.
    #[test]
    fn the_mixture_matches_the_textbook_jpda_update() {
        let (x, p, stats, p_sz) = setup();
        let inflation = 1.5;
        let dets = [
            (0.5, masked([0.13, -0.17, 0.0, 0.02, 0.04])),
            (0.3, masked([0.05, -0.26, 0.0, 0.09, 0.01])),
        ];
        let beta0 = 0.2;
        let common = masked([0.0; 5]);
        let innovations: Vec<_> = dets
            .iter()
            .map(|(b, m)| (*b, m.innovation(&stats.zbar)))
            .collect();
        let (mut x1, mut p1) = (x.clone(), p.clone());
        kalman_update_mixture(
            &mut x1,
            &mut p1,
            &stats,
            &common,
            &innovations,
            beta0,
            inflation,
        )
        .unwrap();

        let slots = [0usize, 1, 3, 4];
        let k_dim = slots.len();
        let pzz = DMatrix::from_fn(k_dim, k_dim, |r, c| {
            stats.s[(slots[r], slots[c])]
                + if r == c {
                    inflation * common.sigma[slots[r]].powi(2)
                } else {
                    0.0
                }
        });
        let idx = stats.idx;
        let p_ss = DMatrix::from_fn(NS, NS, |i, j| p[(idx[i], idx[j])]);
        let p_xs = DMatrix::from_fn(N, NS, |i, j| p[(i, idx[j])]);
        let p_sz_d = DMatrix::from_fn(NS, k_dim, |i, c| p_sz[(i, slots[c])]);
        let p_xz = &p_xs * p_ss.try_inverse().unwrap() * p_sz_d;
        let gain = &p_xz * pzz.clone().try_inverse().unwrap();
        let nus: Vec<(f64, DVector<f64>)> = dets
            .iter()
            .map(|(b, m)| {
                (
                    *b,
                    DVector::from_fn(k_dim, |r, _| m.value[slots[r]] - stats.zbar[slots[r]]),
                )
            })
            .collect();
        let nu_bar = nus
            .iter()
            .fold(DVector::zeros(k_dim), |acc, (b, nu)| acc + nu * *b);
        let spread = nus
            .iter()
            .fold(DMatrix::zeros(k_dim, k_dim), |acc, (b, nu)| {
                acc + nu * nu.transpose() * *b
            })
            - &nu_bar * nu_bar.transpose();
        let x2 = &x + &gain * &nu_bar;
        let p2 = &p - (&gain * &pzz * gain.transpose()) * (1.0 - beta0)
            + &gain * spread * gain.transpose();
        assert_close(&x1, &x2, 1e-10);
        assert_close(&p1, &p2, 1e-10);
        assert_eq!(p1, p1.transpose());
        // The spread term makes the mixture less certain than fusing the likelier detection.
        let (mut x3, mut p3) = (x.clone(), p.clone());
        kalman_update(&mut x3, &mut p3, &stats, &dets[0].1, inflation).unwrap();
        assert!(p1.trace() > p3.trace());
    }

    /// Weights that are not a distribution, or no detection, leave the state untouched.
    #[test]
    fn bad_weights_are_refused() {
        let (x, p, stats, _) = setup();
        let m = masked([0.13, -0.17, 0.0, 0.02, 0.04]);
        let nu = m.innovation(&stats.zbar);
        for (innovations, beta0) in [
            (vec![(0.5, nu)], 0.2),
            (vec![(1.2, nu)], -0.2),
            (vec![], 1.0),
            (vec![(f64::NAN, nu)], 0.0),
        ] {
            let (mut x1, mut p1) = (x.clone(), p.clone());
            assert!(
                kalman_update_mixture(&mut x1, &mut p1, &stats, &m, &innovations, beta0, 1.0)
                    .is_none()
            );
            assert_eq!((x1, p1), (x.clone(), p.clone()));
        }
    }
}
