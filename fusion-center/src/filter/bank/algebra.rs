//! The algebra of [`super::TargetBank::update`]: each model's conditional form, the
//! statistical linearisation of the combined sigma points, the merged camera covariance and
//! each model's joint re-built from its conditional, with the small dense kernels they use.

use super::{Matrix9xX, ModelPart, Vector9, T};
use crate::motion::Matrix9;
use crate::update::{BlockStats, Masked};
use nalgebra::{DMatrix, Matrix5, SMatrix, Vector5};

/// The products of the models' one regression on the shared states that their update
/// needs, from one forward substitution with the factor `L` of `C̄` (`l_c`): with
/// `V = L⁻¹ B̄ᵀ` and `W = L⁻¹ P_cz`, `K B̄ᵀ = B̄ C̄⁻¹ B̄ᵀ = VᵀV`, `B̄ Gᵀ = B̄ C̄⁻¹ P_cz = VᵀW`
/// and `G C̄ Gᵀ = P_czᵀ C̄⁻¹ P_cz = WᵀW` (`K = B̄ C̄⁻¹`, and `Gᵀ = C̄⁻¹ P_cz` as
/// `P_cz = C̄ Gᵀ`): neither `K` nor `G` is formed. Each product is exactly symmetric.
pub(super) fn regression(
    b: &Matrix9xX,
    p_cz: &[Vector5<f64>],
    l_c: &[f64],
    mc: usize,
) -> (Matrix9, SMatrix<f64, T, 5>, Matrix5<f64>) {
    const W: usize = T + 5;
    let mut y: Vec<[f64; W]> = b
        .as_slice()
        .as_chunks::<T>()
        .0
        .iter()
        .zip(p_cz)
        .map(|(b_r, pr)| std::array::from_fn(|i| if i < T { b_r[i] } else { pr[i - T] }))
        .collect();
    forward_rows(l_c, mc, &mut y);
    // The Gram matrix [V W]ᵀ [V W] column by column, each column accumulated in a local
    // (it stays in registers): the first nine columns whole (VᵀV over WᵀV), the last five
    // from row nine on (WᵀW).
    let mut kb = Matrix9::zeros();
    let mut bg = SMatrix::<f64, T, 5>::zeros();
    for c in 0..T {
        let mut acc = [0.0; W];
        for y_r in &y {
            let yc = y_r[c];
            for i in 0..W {
                acc[i] += y_r[i] * yc;
            }
        }
        kb.as_mut_slice()[c * T..(c + 1) * T].copy_from_slice(&acc[..T]);
        for k in 0..5 {
            bg[(c, k)] = acc[T + k];
        }
    }
    let mut gcg = Matrix5::zeros();
    for k in 0..5 {
        let mut acc = [0.0; 5];
        for y_r in &y {
            let yk = y_r[T + k];
            for i in 0..5 {
                acc[i] += y_r[T + i] * yk;
            }
        }
        gcg.as_mut_slice()[k * 5..(k + 1) * 5].copy_from_slice(&acc);
    }
    (kb, bg, gcg)
}

/// The shared states' covariance after the update, `C̄ − P_cz M P_czᵀ` for the symmetric
/// `M` (5 × 5), in place over the rows and columns from `first` on of `p`: its lower
/// triangle computed and mirrored (exactly symmetric). `false`, with `p` unchanged, where a
/// variance would not stay positive.
pub(super) fn merge_cov(
    p: &mut DMatrix<f64>,
    first: usize,
    p_cz: &[Vector5<f64>],
    m: &Matrix5<f64>,
) -> bool {
    let n = p.nrows();
    let q: Vec<Vector5<f64>> = p_cz.iter().map(|pr| m * pr).collect();
    let data = p.as_mut_slice();
    let at = |i: usize, j: usize| (first + j) * n + first + i;
    if p_cz.iter().zip(&q).enumerate().any(|(i, (pr, qi))| {
        let v = data[at(i, i)] - qi.dot(pr);
        v.is_nan() || v <= 0.0
    }) {
        return false;
    }
    for (j, pj) in p_cz.iter().enumerate() {
        for (i, qi) in q.iter().enumerate().skip(j) {
            data[at(i, j)] -= qi.dot(pj);
        }
    }
    for j in 0..p_cz.len() {
        for i in j + 1..p_cz.len() {
            data[at(j, i)] = data[at(i, j)];
        }
    }
    true
}

/// What the models of [`rejoin`] have in common: the shared states' statistics of the
/// prediction and of the update.
pub(super) struct Shared<'a> {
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
/// cross terms. The models and their common `B̄` are updated in place.
///
/// `C̄⁺ = C̄ − P_cz M P_czᵀ` is a rank-5 change of `C̄` and `G C̄ = P_czᵀ`, so nothing here
/// is quadratic in the shared states: with `W = K̄⁺ P_cz = B̄ Gᵀ − Γ̄ G C̄ Gᵀ`,
/// `B̄⁺ = B̄ − (Γ̄ + W M) P_czᵀ`, `G C̄⁺ Gᵀ = G C̄ Gᵀ − (G C̄ Gᵀ) M (G C̄ Gᵀ)`,
/// `K̄⁺ C̄⁺ K̄⁺ᵀ = K B̄ᵀ − Γ̄ (B̄ Gᵀ)ᵀ − (B̄ Gᵀ) Γ̄ᵀ + Γ̄ G C̄ Gᵀ Γ̄ᵀ − W M Wᵀ`, `K ē = B̄ Gᵀ ȳ` and
/// `G ē = G C̄ Gᵀ ȳ`.
pub(super) fn rejoin(
    steps: &[Step],
    mu: &[f64],
    sh: &Shared,
    models: &mut [ModelPart],
    b: &mut Matrix9xX,
) {
    let mut gamma = SMatrix::<f64, T, 5>::zeros();
    for (s, m) in steps.iter().zip(mu) {
        gamma += s.gain * *m;
    }
    let (m, gcg) = (&sh.spread, &sh.gcg);
    let w = sh.bg - gamma * gcg;
    let z = gamma + w * m;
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
    for (md, s) in models.iter_mut().zip(steps) {
        let d = s.gain - gamma;
        let a = s.a_post + kck + d * gcg_post * d.transpose();
        md.t = s.t_post + k_e - s.gain * g_e;
        md.a = (a + a.transpose()) * 0.5;
    }
}

/// Solves `L X = Y` in place for `Y` given as `m` rows of `W` (`L` the column-major lower
/// factor of `m × m`): forward substitution by the contiguous columns of `L`.
pub(super) fn forward_rows<const W: usize>(l: &[f64], m: usize, y: &mut [[f64; W]]) {
    for k in 0..m {
        let inv = 1.0 / l[k * m + k];
        let zk: [f64; W] = std::array::from_fn(|i| y[k][i] * inv);
        y[k] = zk;
        for (yi, lik) in y[k + 1..].iter_mut().zip(&l[k * m + k + 1..(k + 1) * m]) {
            for (o, z) in yi.iter_mut().zip(&zk) {
                *o -= z * lik;
            }
        }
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
    /// covariance differs (every model holds the combined track's cross-covariance), so
    /// `H ΔP Hᵀ = H_t (A_j − P̄_tt) H_tᵀ`.
    pub(super) fn innovation_cov(&self, md: &ModelPart, ptt: &Matrix9) -> Matrix5<f64> {
        let s = self.s_bar + self.h_t * (md.a - ptt) * self.h_t.transpose();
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
