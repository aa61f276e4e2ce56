//! The algebra of [`super::TargetBank::update`]: each model's conditional form, the
//! statistical linearisation of the combined sigma points, the merged camera covariance and
//! each model's joint re-built from its conditional, with the small dense kernels they use.

use super::{Matrix9xX, TargetModel, Vector9, T};
use crate::motion::Matrix9;
use crate::update::{BlockStats, Masked};
use nalgebra::{DMatrix, Matrix5, SMatrix, Vector5};

/// The models' one regression on the shared states: the columns of `K = B̄ C̄⁻¹`
/// (`Kᵀ = C̄⁻¹ B̄ᵀ`, `l_c` the factor of `C̄`) and `K B̄ᵀ`, so that a model's conditional
/// covariance is `Ã_j = A_j − K B̄ᵀ`.
pub(super) fn regression(b: &Matrix9xX, l_c: &[f64], mc: usize) -> (Vec<[f64; T]>, Matrix9) {
    let b = b.as_slice();
    let mut k: Vec<[f64; T]> = b
        .chunks_exact(T)
        .map(|c| std::array::from_fn(|i| c[i]))
        .collect();
    solve_rows(l_c, mc, &mut k);
    // K B̄ᵀ = Σ_r K[:, r] B̄[:, r]ᵀ, column by column over contiguous columns (each
    // accumulated in a local, which stays in registers).
    let mut kb = Matrix9::zeros();
    let (b_cols, _) = b.as_chunks::<T>();
    for (c, col) in kb
        .as_mut_slice()
        .as_chunks_mut::<T>()
        .0
        .iter_mut()
        .enumerate()
    {
        let mut acc = *col;
        for (b_r, k_r) in b_cols.iter().zip(&k) {
            let kc = k_r[c];
            for i in 0..T {
                acc[i] += b_r[i] * kc;
            }
        }
        *col = acc;
    }
    (k, (kb + kb.transpose()) * 0.5)
}

/// The shared states' covariance after the update, `C̄ − P_cz M P_czᵀ` for the symmetric
/// `M` (5 × 5), its lower triangle computed and mirrored (exactly symmetric).
pub(super) fn merged_cov(
    mut c: Vec<f64>,
    p_cz: &[Vector5<f64>],
    m: &Matrix5<f64>,
    mc: usize,
) -> Vec<f64> {
    let q: Vec<Vector5<f64>> = p_cz.iter().map(|pr| m * pr).collect();
    for (j, col) in c.chunks_exact_mut(mc).enumerate() {
        let pj = p_cz[j];
        for (o, qi) in col[j..].iter_mut().zip(&q[j..]) {
            *o -= qi.dot(&pj);
        }
    }
    for j in 0..mc {
        for i in j + 1..mc {
            c[i * mc + j] = c[j * mc + i];
        }
    }
    c
}

/// What the models of [`rejoin`] have in common: the shared states' statistics of the
/// prediction and of the update.
pub(super) struct Shared<'a> {
    /// `B̄`, every model's cross-covariance of the target with the shared states.
    pub(super) b: &'a Matrix9xX,
    /// `K B̄ᵀ = B̄ C̄⁻¹ B̄ᵀ`.
    pub(super) kb: Matrix9,
    /// `B̄ Gᵀ = K C̄ Gᵀ`.
    pub(super) bg: SMatrix<f64, T, 5>,
    /// `G C̄ Gᵀ`.
    pub(super) gcg: Matrix5<f64>,
    /// `P_cz = C̄ Gᵀ`, by shared state.
    pub(super) p_cz: &'a [Vector5<f64>],
    /// `M = Σ μ_j S_j⁻¹ − Σ μ_j (y_j − ȳ)(y_j − ȳ)ᵀ`: `C̄⁺ = C̄ − P_cz M P_czᵀ`.
    pub(super) spread: Matrix5<f64>,
    /// `ȳ = Σ μ_j y_j`: `ē = P_cz ȳ`.
    pub(super) ybar: Vector5<f64>,
}

/// The models' joints again after an update, with the one regression on the shared states
/// they keep in common: each model's update moved its regression to `K − Γ_j G`; the models
/// take their mean `K̄⁺ = K − Γ̄ G` (`Γ̄ = Σ μ_j Γ_j`), so `B_j = B̄⁺ = K̄⁺ C̄⁺` for every
/// model, and each keeps its spread about it in its conditional covariance:
/// `A_j = Ã_j⁺ + K̄⁺ C̄⁺ K̄⁺ᵀ + (Γ_j − Γ̄) G C̄⁺ Gᵀ (Γ_j − Γ̄)ᵀ`; each mean is re-centred on the
/// new mean of the shared states, `t_j⁺ + (K − Γ_j G) ē`. The mixture of the models (mean,
/// target covariance, cross-covariance) is that of the models' exact conditional posteriors,
/// each re-joined with its own regression and `C̄⁺`: `Σ μ_j (Γ_j − Γ̄) = 0` cancels the
/// cross terms. Returns the models and their common `B̄⁺`.
///
/// `C̄⁺ = C̄ − P_cz M P_czᵀ` is a rank-5 change of `C̄` and `G C̄ = P_czᵀ`, so nothing here
/// is quadratic in the shared states: with `W = K̄⁺ P_cz = B̄ Gᵀ − Γ̄ G C̄ Gᵀ`,
/// `B̄⁺ = B̄ − (Γ̄ + W M) P_czᵀ`, `G C̄⁺ Gᵀ = G C̄ Gᵀ − (G C̄ Gᵀ) M (G C̄ Gᵀ)`,
/// `K̄⁺ C̄⁺ K̄⁺ᵀ = K B̄ᵀ − Γ̄ (B̄ Gᵀ)ᵀ − (B̄ Gᵀ) Γ̄ᵀ + Γ̄ G C̄ Gᵀ Γ̄ᵀ − W M Wᵀ`, `K ē = B̄ Gᵀ ȳ` and
/// `G ē = G C̄ Gᵀ ȳ`.
pub(super) fn rejoin(steps: &[Step], mu: &[f64], sh: &Shared) -> (Vec<TargetModel>, Matrix9xX) {
    let mut gamma = SMatrix::<f64, T, 5>::zeros();
    for (s, m) in steps.iter().zip(mu) {
        gamma += s.gain * *m;
    }
    let (m, gcg) = (&sh.spread, &sh.gcg);
    let w = sh.bg - gamma * gcg;
    let z = gamma + w * m;
    let mut b = sh.b.clone();
    for (b_r, pr) in b.as_mut_slice().chunks_exact_mut(T).zip(sh.p_cz) {
        let d = z * pr;
        for (o, v) in b_r.iter_mut().zip(d.iter()) {
            *o -= v;
        }
    }
    let gcg_post = gcg - gcg * m * gcg;
    let gcg_post = (gcg_post + gcg_post.transpose()) * 0.5;
    let cross = gamma * sh.bg.transpose();
    let kck =
        sh.kb - cross - cross.transpose() + gamma * gcg * gamma.transpose() - w * m * w.transpose();
    let k_e = sh.bg * sh.ybar;
    let g_e = gcg * sh.ybar;
    let models = steps
        .iter()
        .map(|s| {
            let d = s.gain - gamma;
            let a = s.a_post + kck + d * gcg_post * d.transpose();
            TargetModel {
                t: s.t_post + k_e - s.gain * g_e,
                a: (a + a.transpose()) * 0.5,
                b: b.clone(),
            }
        })
        .collect();
    (models, b)
}

/// Lower Cholesky factor (column-major, `m × m`) of a symmetric matrix (its lower triangle
/// is read), or `None` unless it is positive definite with finite entries: the dynamic-size
/// sibling of [`crate::ukf::cholesky_lower`].
pub(super) fn cholesky_dyn(a: &[f64], m: usize) -> Option<Vec<f64>> {
    let mut l = a.to_vec();
    crate::ukf::cholesky_in_place(&mut l, m).then_some(l)
}

/// Solves `L Lᵀ X = Y` in place for `Y` given as `m` rows of nine (`L` from
/// [`cholesky_dyn`]): forward substitution by columns of `L`, back substitution by rows of
/// `Lᵀ` (both over contiguous columns of the column-major factor).
pub(super) fn solve_rows(l: &[f64], m: usize, y: &mut [[f64; T]]) {
    for k in 0..m {
        let inv = 1.0 / l[k * m + k];
        let zk: [f64; T] = std::array::from_fn(|i| y[k][i] * inv);
        y[k] = zk;
        for (yi, lik) in y[k + 1..].iter_mut().zip(&l[k * m + k + 1..(k + 1) * m]) {
            for (o, z) in yi.iter_mut().zip(&zk) {
                *o -= z * lik;
            }
        }
    }
    for i in (0..m).rev() {
        let mut acc = y[i];
        for (yk, lki) in y[i + 1..].iter().zip(&l[i * m + i + 1..(i + 1) * m]) {
            for (o, v) in acc.iter_mut().zip(yk) {
                *o -= v * lki;
            }
        }
        let inv = 1.0 / l[i * m + i];
        y[i] = std::array::from_fn(|k| acc[k] * inv);
    }
}

/// `ln N(ν; 0, L Lᵀ)` over the present components of `m` (absent ones are a unit block).
pub(super) fn log_normal(l: &Matrix5<f64>, nu: &Vector5<f64>, m: &Masked) -> Option<f64> {
    let w = l.solve_lower_triangular(nu)?;
    let dof = m.present.iter().filter(|v| **v).count() as f64;
    let log_det: f64 = (0..5).map(|k| 2.0 * l[(k, k)].ln()).sum();
    let ll = -0.5 * (w.dot(&w) + log_det + dof * (2.0 * std::f64::consts::PI).ln());
    ll.is_finite().then_some(ll)
}

/// The statistical linearisation of the combined prediction's sigma points over one set of
/// components: `Hᵀ = P̄_ss⁻¹ P̄_sz = L⁻ᵀ M` (absent components' columns zero) and
/// `R_eff = R·inflation + Ω`, `Ω = S̄ − H P̄_ss Hᵀ = S̄ − MᵀM` (the nonlinearity), masked.
pub(super) struct Linearised {
    /// `H_t`, the target columns of H.
    pub(super) h_t: SMatrix<f64, 5, T>,
    /// The camera block's states (shared-state indices) with their columns of H.
    pub(super) h_c: Vec<(usize, Vector5<f64>)>,
    /// `R_eff`, absent components a unit block.
    pub(super) r_eff: Matrix5<f64>,
    /// The combined innovation covariance `S̄ + R·inflation`, masked.
    pub(super) s_bar: Matrix5<f64>,
}

impl Linearised {
    pub(super) fn new<const NS: usize>(
        stats: &BlockStats<NS>,
        m: &Masked,
        inflation: f64,
    ) -> Option<Self> {
        let m_cols = m.present_columns(stats.m);
        let g = stats.l.transpose().solve_upper_triangular(&m_cols)?;
        let mask = |a: Matrix5<f64>| m.with_noise(a, inflation);
        Some(Self {
            h_t: g.fixed_rows::<T>(0).transpose(),
            h_c: (T..NS)
                .map(|q| (stats.idx[q] - T, g.row(q).transpose()))
                .collect(),
            r_eff: mask(stats.s - m_cols.transpose() * m_cols),
            s_bar: mask(stats.s),
        })
    }

    /// A model's innovation covariance `S_j = S̄ + H (P_j,ss − P̄_ss) Hᵀ`: only the target
    /// rows and columns differ, so with `ΔA = A_j − P̄_tt` and `ΔB_b = B_j[:, b] − P̄_tb`,
    /// `H ΔP Hᵀ = H_t ΔA H_tᵀ + Y + Yᵀ`, `Y = H_t ΔB_b H_bᵀ`.
    pub(super) fn innovation_cov(
        &self,
        md: &TargetModel,
        ptt: &Matrix9,
        p: &DMatrix<f64>,
    ) -> Matrix5<f64> {
        let mut x_b = SMatrix::<f64, T, 5>::zeros();
        for (col, hq) in &self.h_c {
            let db = md.b.column(*col) - p.fixed_view::<T, 1>(0, col + T);
            x_b += db * hq.transpose();
        }
        let y = self.h_t * x_b;
        let s = self.s_bar + self.h_t * (md.a - ptt) * self.h_t.transpose() + y + y.transpose();
        (s + s.transpose()) * 0.5
    }
}

/// One model's update in [`TargetBank::update`], before it is committed.
pub(super) struct Step {
    /// `ln N(ν_j; 0, S_j)` over the scored components.
    pub(super) ll: f64,
    /// `y_j = S_j⁻¹ ν_j`: the shared states' correction under this model is `P_cz y_j`.
    pub(super) y: Vector5<f64>,
    /// `S_j⁻¹`: their covariance under this model is `C̄ − P_cz S_j⁻¹ P_czᵀ`.
    pub(super) s_inv: Matrix5<f64>,
    /// The conditional target mean at the prior `c̄`.
    pub(super) t_post: Vector9,
    /// The conditional target covariance `Ã_j⁺`.
    pub(super) a_post: Matrix9,
    /// The gain of the target given the shared states, `Γ_j = Ã_j H_tᵀ T_j⁻¹`: the model's
    /// regression moved to `K − Γ_j G`.
    pub(super) gain: SMatrix<f64, T, 5>,
}
