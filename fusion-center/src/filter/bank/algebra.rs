//! The algebra of [`super::TargetBank::update`]: each model's conditional form, the
//! statistical linearisation of the combined sigma points, the merged camera covariance and
//! each model's joint re-built from its conditional, with the small dense kernels they use.

use super::{Matrix9xX, TargetModel, Vector9, T};
use crate::motion::Matrix9;
use crate::update::{BlockStats, Masked};
use nalgebra::{DMatrix, Matrix5, SMatrix, Vector5};

/// A model's conditional form: the columns of `K_j = B_j C̄⁻¹` (`K_jᵀ = C̄⁻¹ B_jᵀ`) and
/// `Ã_j = A_j − K_j B_jᵀ`.
pub(super) fn conditional(md: &TargetModel, l_c: &[f64], mc: usize) -> (Vec<[f64; T]>, Matrix9) {
    let b = md.b.as_slice();
    let mut k: Vec<[f64; T]> = b
        .chunks_exact(T)
        .map(|c| std::array::from_fn(|i| c[i]))
        .collect();
    solve_rows(l_c, mc, &mut k);
    // Ã = A − Σ_r B[:, r] K[:, r]ᵀ, column by column over contiguous columns.
    let mut a_cond = md.a;
    let (b_cols, _) = b.as_chunks::<T>();
    for (c, col) in a_cond
        .as_mut_slice()
        .as_chunks_mut::<T>()
        .0
        .iter_mut()
        .enumerate()
    {
        // Accumulated in a local column, which stays in registers.
        let mut acc = *col;
        for (b_r, k_r) in b_cols.iter().zip(&k) {
            let kc = k_r[c];
            for i in 0..T {
                acc[i] -= b_r[i] * kc;
            }
        }
        *col = acc;
    }
    (k, (a_cond + a_cond.transpose()) * 0.5)
}

/// The shared states' covariance after the update: `C̄ + Σ μ_j ((e_j − ē)(e_j − ē)ᵀ −
/// U_c,j U_c,jᵀ)`, its lower triangle mirrored (exactly symmetric).
pub(super) fn merged_cov(
    mut c: Vec<f64>,
    steps: &[Step],
    mu: &[f64],
    ebar: &[f64],
    mc: usize,
) -> Vec<f64> {
    for (s, m) in steps.iter().zip(mu) {
        let root = m.sqrt();
        let d: Vec<f64> = s.e.iter().zip(ebar).map(|(e, b)| root * (e - b)).collect();
        let u: Vec<Vector5<f64>> = s.u_c.iter().map(|u| u * root).collect();
        // The lower triangle, column by column over contiguous rows j..mc.
        for (j, col) in c.chunks_exact_mut(mc).enumerate() {
            let (dj, uj) = (d[j], u[j]);
            for ((o, di), ui) in col[j..].iter_mut().zip(&d[j..]).zip(&u[j..]) {
                *o += di * dj - ui.dot(&uj);
            }
        }
    }
    for j in 0..mc {
        for i in j + 1..mc {
            c[i * mc + j] = c[j * mc + i];
        }
    }
    c
}

/// A model's joint again from its conditional, re-centred on the new mean of the shared
/// states and with their new covariance: `t_j⁺ + K_j⁺ ē`, `B_j = K_j⁺ C̄⁺`,
/// `A_j = Ã_j⁺ + K_j⁺ C̄⁺ K_j⁺ᵀ`.
pub(super) fn rejoin(s: &Step, c_post: &[f64], ebar: &[f64], mc: usize) -> TargetModel {
    let mut b = Matrix9xX::zeros(mc);
    // B_j = K_j⁺ C̄⁺, column by column: B[:, c] = Σ_r K[:, r] C̄⁺[r, c].
    for (col, b_c) in c_post
        .chunks_exact(mc)
        .zip(b.as_mut_slice().as_chunks_mut::<T>().0)
    {
        let mut acc = [0.0; T];
        for (kr, v) in s.k_post.iter().zip(col) {
            for i in 0..T {
                acc[i] += v * kr[i];
            }
        }
        *b_c = acc;
    }
    // A_j = Ã_j⁺ + Σ_r B[:, r] K[:, r]ᵀ, column by column.
    let mut a = s.a_post;
    let (b_cols, _) = b.as_slice().as_chunks::<T>();
    for (c, a_col) in a
        .as_mut_slice()
        .as_chunks_mut::<T>()
        .0
        .iter_mut()
        .enumerate()
    {
        let mut acc = *a_col;
        for (b_r, k_r) in b_cols.iter().zip(&s.k_post) {
            let kc = k_r[c];
            for i in 0..T {
                acc[i] += b_r[i] * kc;
            }
        }
        *a_col = acc;
    }
    let mut t = s.t_post;
    for (kr, e) in s.k_post.iter().zip(ebar) {
        for (o, k) in t.iter_mut().zip(kr) {
            *o += e * k;
        }
    }
    TargetModel {
        t,
        a: (a + a.transpose()) * 0.5,
        b,
    }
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
    /// The shared states' rows of `U = P_xz L_S⁻ᵀ` under this model.
    pub(super) u_c: Vec<Vector5<f64>>,
    /// The correction of the shared states under this model, `U_c w`.
    pub(super) e: Vec<f64>,
    /// The conditional target mean at the prior `c̄`.
    pub(super) t_post: Vector9,
    /// The conditional target covariance `Ã_j⁺`.
    pub(super) a_post: Matrix9,
    /// The regression of the target on the shared states, `K_j⁺`, column by column.
    pub(super) k_post: Vec<[f64; T]>,
}
