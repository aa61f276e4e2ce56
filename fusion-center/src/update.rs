//! The unscented update of one camera block with fixed-size arithmetic.
//!
//! Sigma points are drawn in the block's sub-space (target, this camera's attitude error,
//! drag, this camera's biases: `NS` = 12..=15 states), which is exact for an observation that
//! depends on those states only: the cross-covariance of every other state follows from
//! `P_xz = P_xs P_ss⁻¹ P_sz`. Absent components are masked (unit variance, zero innovation and
//! zero cross-covariance), which is algebraically the update of the reduced vector while every
//! matrix keeps a fixed 5×5 (or 3×3) size.

use crate::config::{GateConfig, UkfConfig};
use crate::layout::ACC;
use crate::observe::{
    rotation_from_sin_cos, BlockModel, BlockState, Component, ComponentMeasurement,
};
use crate::ukf::{cholesky_lower, robust_cholesky, Weights};
use nalgebra::{Cholesky, DMatrix, DVector, Matrix3, Matrix5, SMatrix, SVector, Vector3, Vector5};
use protocol::geometry::CameraPose;

pub(crate) mod mixture;

const COMPONENTS: [Component; 5] = [
    Component::Az,
    Component::El,
    Component::Range,
    Component::Roll,
    Component::Pitch,
];

fn wrap5(d: &Vector5<f64>) -> Vector5<f64> {
    Vector5::from_fn(|k, _| COMPONENTS[k].wrap(d[k]))
}

/// Unscented statistics of one camera block's predicted observation.
#[derive(Clone, Copy)]
pub(crate) struct BlockStats<const NS: usize> {
    /// Full-state indices of the block states.
    pub idx: [usize; NS],
    /// Lower Cholesky factor of the block covariance `P_ss`.
    pub l: SMatrix<f64, NS, NS>,
    /// Mean predicted observation `[az, el, range, roll, pitch]`.
    pub zbar: Vector5<f64>,
    /// Covariance of the predicted observation, without R.
    pub s: Matrix5<f64>,
    /// `M = L⁻¹ P_sz` (the cross-covariance of block states and observation is `P_sz = L·M`),
    /// kept so that `P_ss⁻¹ P_sz = L⁻ᵀ M` costs one triangular solve.
    pub m: SMatrix<f64, NS, 5>,
    /// The block state at the mean.
    pub mean: BlockState,
    /// Whether the factorisation needed repair.
    pub repaired: bool,
    /// Whether the pitch slot holds a magnitude `|pitch|` (the folded prediction).
    pub pitch_abs: bool,
}

/// What the block observation depends on besides the state.
pub(crate) struct BlockContext<'a> {
    pub pose: &'a CameraPose,
    pub with_tilt: bool,
    pub has_drag: bool,
    pub has_bias: bool,
    /// The pitch slot predicts `|pitch|` (see [`crate::observe::pitch_magnitude_mode`]).
    pub pitch_abs: bool,
    /// Standard deviation (rad) of the measured magnitude's underlying signed pitch: the
    /// predicted magnitude is the folded-normal mean `E|pitch + n|`, not `|pitch|`.
    pub pitch_abs_sigma: f64,
    pub ukf: &'a UkfConfig,
}

/// `E|μ + n|` for `n ~ N(0, σ²)`: what a magnitude-only detector reads on average when the
/// signed value is `μ`. Near `μ = 0` it is `σ·√(2/π)`, not 0 (review item: predicting `|μ|`
/// biased the pitch of a level target towards the noise); far from 0 it is `|μ|`.
pub(crate) fn folded_normal_mean(mu: f64, sigma: f64) -> f64 {
    let informative = sigma > 0.0;
    if !informative {
        return mu.abs();
    }
    let u = mu / sigma;
    if u.abs() > 8.0 {
        return mu.abs();
    }
    sigma * (2.0 / std::f64::consts::PI).sqrt() * (-0.5 * u * u).exp()
        + mu * statrs::function::erf::erf(u / std::f64::consts::SQRT_2)
}

fn lower_factor<const NS: usize>(
    p_ss: &SMatrix<f64, NS, NS>,
) -> Option<(SMatrix<f64, NS, NS>, bool)> {
    if let Some(l) = cholesky_lower(p_ss) {
        return Some((l, false));
    }
    let dynamic = DMatrix::from_fn(NS, NS, |i, j| p_ss[(i, j)]);
    let (c, _) = robust_cholesky(&dynamic)?;
    let l = c.l();
    Some((SMatrix::from_fn(|i, j| l[(i, j)]), true))
}

/// Sigma-point statistics of a camera block at the current state.
pub(crate) fn block_stats<const NS: usize>(
    x: &DVector<f64>,
    p: &DMatrix<f64>,
    idx: [usize; NS],
    ctx: &BlockContext,
) -> Option<BlockStats<NS>> {
    let mean = SVector::<f64, NS>::from_fn(|i, _| x[idx[i]]);
    let p_ss = SMatrix::<f64, NS, NS>::from_fn(|i, j| p[(idx[i], idx[j])]);
    let (l, repaired) = lower_factor(&p_ss)?;
    let w = Weights::new(NS, ctx.ukf);
    let model = BlockModel::new(ctx.pose);
    let h = |s: &SVector<f64, NS>, r_err: &Matrix3<f64>| {
        let mut z = Vector5::from(model.predict_with_error_rotation(
            &BlockState::from_slice(s.as_slice(), ctx.has_drag, ctx.has_bias),
            r_err,
            ctx.with_tilt,
        ));
        if ctx.pitch_abs {
            z[4] = folded_normal_mean(z[4], ctx.pitch_abs_sigma);
        }
        z
    };
    // The attitude-error angles are block states 9..12; sin/cos(m ± d) from sin/cos of m and d.
    let sc_mean: [(f64, f64); 3] = std::array::from_fn(|k| mean[9 + k].sin_cos());
    let z0 = h(&mean, &rotation_from_sin_cos(sc_mean));
    let mut dzp = [Vector5::zeros(); NS];
    let mut dzm = [Vector5::zeros(); NS];
    let mut shift = Vector5::zeros();
    // Column j of the lower factor moves block states j.. only. From column 12 on (drag, then
    // the tilt biases) no column moves the position or the attitude error. A column that moves
    // only the biases (last two) changes the prediction by exactly the bias step (they are
    // added to the roll and pitch), and without tilt the drag and bias states do not enter it
    // at all: those sigma points need no evaluation of h (4 of 31 with tilt, 6 without).
    // A folded |pitch| is not additive in its bias, so it is evaluated.
    let exact_from = match (ctx.with_tilt, ctx.has_bias && !ctx.pitch_abs) {
        (false, _) => 12,
        (true, true) => NS - 2,
        (true, false) => NS,
    }
    .max(12);
    for j in 0..NS {
        let d = l.column(j) * w.spread;
        if j >= exact_from {
            let mut dz = Vector5::zeros();
            if ctx.with_tilt {
                dz[3] = d[NS - 2];
                dz[4] = d[NS - 1];
            }
            let (p, m) = (wrap5(&dz), wrap5(&-dz));
            dzp[j] = p;
            dzm[j] = m;
            shift += p + m;
            continue;
        }
        let sc_d: [(f64, f64); 3] = std::array::from_fn(|k| d[9 + k].sin_cos());
        let plus: [(f64, f64); 3] = std::array::from_fn(|k| {
            let ((sm, cm), (sd, cd)) = (sc_mean[k], sc_d[k]);
            (sm * cd + cm * sd, cm * cd - sm * sd)
        });
        let minus: [(f64, f64); 3] = std::array::from_fn(|k| {
            let ((sm, cm), (sd, cd)) = (sc_mean[k], sc_d[k]);
            (sm * cd - cm * sd, cm * cd + sm * sd)
        });
        dzp[j] = wrap5(&(h(&(mean + d), &rotation_from_sin_cos(plus)) - z0));
        dzm[j] = wrap5(&(h(&(mean - d), &rotation_from_sin_cos(minus)) - z0));
        shift += dzp[j] + dzm[j];
    }
    shift *= w.other;
    // Deviations from the mean: dz_j − shift (all relative to z0, so no wrap is lost).
    let d0 = -shift;
    let mut s = d0 * d0.transpose() * w.cov0;
    // P_sz = Σ_j w·(±spread·L_j)(dz_j)ᵀ = L·M with row j of M = w·spread·(a_j − b_j)ᵀ.
    let mut m = SMatrix::<f64, NS, 5>::zeros();
    for j in 0..NS {
        let (a, b) = (dzp[j] - shift, dzm[j] - shift);
        s += (a * a.transpose() + b * b.transpose()) * w.other;
        m.set_row(j, &((a - b).transpose() * (w.other * w.spread)));
    }
    Some(BlockStats {
        idx,
        l,
        // Not wrapped: every use goes through a wrapped difference.
        zbar: z0 + shift,
        s,
        m,
        mean: BlockState::from_slice(mean.as_slice(), ctx.has_drag, ctx.has_bias),
        repaired,
        pitch_abs: ctx.pitch_abs,
    })
}

/// A detection's components in the fixed `[az, el, range, roll, pitch]` slots.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Masked {
    pub present: [bool; 5],
    pub value: [f64; 5],
    pub sigma: [f64; 5],
}

impl Masked {
    /// The slots of a detection's components ([`crate::observe::components`]), without
    /// collecting them first.
    pub fn of_detection(det: &protocol::Detection, use_tilt: bool, pitch_abs_mode: bool) -> Self {
        let mut m = Self::EMPTY;
        crate::observe::each_component(det, use_tilt, pitch_abs_mode, |c| m.put(&c));
        m
    }

    const EMPTY: Self = Masked {
        present: [false; 5],
        value: [0.0; 5],
        sigma: [1.0; 5],
    };

    fn put(&mut self, c: &ComponentMeasurement) {
        let k = c.component.slot();
        self.present[k] = true;
        self.value[k] = c.value;
        self.sigma[k] = c.sigma;
    }

    /// `a` (a covariance over the five slots) plus `inflation·σ²` on the present components'
    /// diagonal, each absent component's row and column a unit block: the innovation
    /// covariance of the reduced vector, kept at a fixed 5×5.
    pub fn with_noise(&self, mut a: Matrix5<f64>, inflation: f64) -> Matrix5<f64> {
        for k in 0..5 {
            if self.present[k] {
                a[(k, k)] += inflation * self.sigma[k] * self.sigma[k];
            } else {
                for i in 0..5 {
                    a[(k, i)] = 0.0;
                    a[(i, k)] = 0.0;
                }
                a[(k, k)] = 1.0;
            }
        }
        a
    }

    /// `m` with the columns of absent components zero (their cross-covariance).
    pub fn present_columns<const NS: usize>(
        &self,
        mut m: SMatrix<f64, NS, 5>,
    ) -> SMatrix<f64, NS, 5> {
        for k in 0..5 {
            if !self.present[k] {
                m.column_mut(k).fill(0.0);
            }
        }
        m
    }

    /// Number of geometric components present.
    pub fn geometric_dof(&self) -> usize {
        self.present[..3].iter().filter(|p| **p).count()
    }
    /// Innovation of the present components against `zbar` (0 for absent ones).
    pub fn innovation(&self, zbar: &Vector5<f64>) -> Vector5<f64> {
        Vector5::from_fn(|k, _| {
            if self.present[k] {
                COMPONENTS[k].wrap(self.value[k] - zbar[k])
            } else {
                0.0
            }
        })
    }
}

/// `∂[az, el, range]/∂p_world` at a block state, analytic: the camera-frame derivatives of
/// paper eq. (az_el_range) rotated by `cam_from_world`. (The paper computes `J_p` by numerical
/// differences; this is the same quantity without the step-size error.)
pub(crate) fn position_jacobian(pose: &CameraPose, s: &BlockState) -> Matrix3<f64> {
    let true_pose = pose.with_attitude_error(&s.attitude_error);
    let pc = true_pose.cam_from_world(&s.p);
    let (x, y, z) = (pc.x, pc.y, pc.z);
    let rho2 = (x * x + y * y).max(1e-12);
    let rho = rho2.sqrt();
    let r2 = rho2 + z * z;
    let r = r2.sqrt();
    #[rustfmt::skip]
    let j_cam = Matrix3::new(
        -y / rho2,             x / rho2,              0.0,
        -x * z / (r2 * rho),   -y * z / (r2 * rho),   rho / r2,
        x / r,                 y / r,                 z / r,
    );
    let cam_from_world = true_pose.world_from_cam.inverse().to_rotation_matrix();
    j_cam * cam_from_world.matrix()
}

/// The gate's widening of the bearing/range covariance (paper eq. Ppos): the position
/// uncertainty `κ·(|v|·Δt + ½|a|·Δt²)` per axis mapped through the position Jacobian; `None`
/// when there is none (`κ = 0` or no time since the last accepted update). The same for every
/// detection of a frame, so computed once per frame and track.
pub(crate) fn gate_widening<const NS: usize>(
    stats: &BlockStats<NS>,
    gate: &GateConfig,
    widen_dt: f64,
    pose: &CameraPose,
) -> Option<Matrix3<f64>> {
    if !(gate.kappa > 0.0 && widen_dt > 0.0) {
        return None;
    }
    let mean = &stats.mean;
    let sig = Vector3::from_fn(|k, _| {
        gate.kappa * (mean.v[k].abs() * widen_dt + 0.5 * mean.a[k].abs() * widen_dt * widen_dt)
    });
    let jac = position_jacobian(pose, mean);
    Some(jac * Matrix3::from_diagonal(&sig.component_mul(&sig)) * jac.transpose())
}

/// Gate statistic `d² = νᵀ R_eff⁻¹ ν` of the geometric sub-block, with
/// `R_eff = s_R·R₀ + J_p·P_pos·J_pᵀ + ε_R·I + HPHᵀ` (paper eq. Reff plus the filter's own
/// predicted covariance — defect 4) and eq. (Ppos) widening (`widening`, from [`gate_widening`]).
pub(crate) fn gate_d2<const NS: usize>(
    stats: &BlockStats<NS>,
    m: &Masked,
    gate: &GateConfig,
    widening: Option<&Matrix3<f64>>,
) -> f64 {
    let nu5 = m.innovation(&stats.zbar);
    let nu = Vector3::new(nu5[0], nu5[1], nu5[2]);
    let mut r_eff: Matrix3<f64> = stats.s.fixed_view::<3, 3>(0, 0).into_owned();
    for k in 0..3 {
        r_eff[(k, k)] += gate.s_r * m.sigma[k] * m.sigma[k] + gate.epsilon_r;
    }
    if let Some(w) = widening {
        r_eff += w;
    }
    for k in 0..3 {
        if !m.present[k] {
            for i in 0..3 {
                r_eff[(k, i)] = 0.0;
                r_eff[(i, k)] = 0.0;
            }
            r_eff[(k, k)] = 1.0;
        }
    }
    match Cholesky::new(r_eff) {
        Some(ch) => nu.dot(&ch.solve(&nu)),
        None => f64::INFINITY,
    }
}

/// `ln N(ν; 0, S + R)` over the present components of `m` (absent slots are masked to a
/// unit block, which adds nothing to either the quadratic form or the determinant). `None`
/// when the innovation covariance is not positive definite.
pub(crate) fn log_likelihood<const NS: usize>(stats: &BlockStats<NS>, m: &Masked) -> Option<f64> {
    let nu = m.innovation(&stats.zbar);
    let s = m.with_noise(stats.s, 1.0);
    let dof = m.present.iter().filter(|p| **p).count();
    let ch = Cholesky::new(s)?;
    let log_det: f64 = (0..5).map(|k| 2.0 * ch.l_dirty()[(k, k)].ln()).sum();
    let ll =
        -0.5 * (nu.dot(&ch.solve(&nu)) + log_det + dof as f64 * (2.0 * std::f64::consts::PI).ln());
    ll.is_finite().then_some(ll)
}

/// What one applied update did.
pub(crate) struct Applied {
    /// The innovation.
    pub nu: Vector5<f64>,
    /// The correction made to the acceleration states (north, east, down).
    pub acc_correction: [f64; 3],
    /// The variance predicted for that correction, `diag(K S Kᵀ)` of the acceleration states
    /// (times `1 − β₀` in JPDA's mixture update, [`mixture`]).
    pub acc_correction_var: [f64; 3],
}

/// The square-root gain of an update: `U = P_xz L_z⁻ᵀ` (n×5, column-major) and the lower
/// Cholesky factor `L_z` of `P_zz = S + inflation·R` over the present components (masked
/// slots: a unit block, zero columns), so that `K = U L_z⁻¹` and `K P_zz Kᵀ = U Uᵀ`. Shared by
/// the single-detection update and JPDA's mixture update ([`mixture`]).
#[inline(always)]
pub(crate) fn gain_factor<const NS: usize>(
    p: &DMatrix<f64>,
    stats: &BlockStats<NS>,
    m: &Masked,
    inflation: f64,
) -> Option<(Vec<f64>, Matrix5<f64>)> {
    let pzz = m.with_noise(stats.s, inflation);
    let m_cols = m.present_columns(stats.m);
    // G = P_ss⁻¹ P_sz = L⁻ᵀ L⁻¹ L M = L⁻ᵀ M: one triangular solve.
    let g = stats.l.transpose().solve_upper_triangular(&m_cols)?;
    // With P_zz = L_z L_zᵀ, the update is P ← P − U Uᵀ and x ← x + U w, where
    // U = P_xz L_z⁻ᵀ = P_xs (G L_z⁻ᵀ) and w = L_z⁻¹ ν (K = U L_z⁻¹): no inverse, no gain
    // matrix, and the rank-5 downdate is symmetric by construction. Masked slots stay zero
    // (their row and column of P_zz are a unit block, their columns of M and ν are 0).
    let lz = cholesky_lower(&pzz)?;
    let g2t = lz.solve_lower_triangular(&g.transpose())?;
    let n = p.nrows();
    // U = P_xs · G2 (n×5, column-major), gathering the block columns of P.
    let mut u = vec![0.0f64; 5 * n];
    {
        let p_data = p.as_slice();
        let (u0, rest) = u.split_at_mut(n);
        let (u1, rest) = rest.split_at_mut(n);
        let (u2, rest) = rest.split_at_mut(n);
        let (u3, u4) = rest.split_at_mut(n);
        for (j, &col) in stats.idx.iter().enumerate() {
            let p_col = &p_data[col * n..(col + 1) * n];
            let gj: [f64; 5] = std::array::from_fn(|k| g2t[(k, j)]);
            // Equal-length zips: no bounds checks, so the loop vectorises.
            let rows = p_col
                .iter()
                .zip(u0.iter_mut())
                .zip(u1.iter_mut())
                .zip(u2.iter_mut())
                .zip(u3.iter_mut())
                .zip(u4.iter_mut());
            for (((((pc, o0), o1), o2), o3), o4) in rows {
                *o0 += pc * gj[0];
                *o1 += pc * gj[1];
                *o2 += pc * gj[2];
                *o3 += pc * gj[3];
                *o4 += pc * gj[4];
            }
        }
    }
    Some((u, lz))
}

/// Applies the Kalman update of the full state in place. Returns the innovation and the
/// acceleration correction, or `None` (state untouched) when the numbers are not finite or the
/// covariance would lose positivity.
pub(crate) fn kalman_update<const NS: usize>(
    x: &mut DVector<f64>,
    p: &mut DMatrix<f64>,
    stats: &BlockStats<NS>,
    m: &Masked,
    inflation: f64,
) -> Option<Applied> {
    let nu = m.innovation(&stats.zbar);
    let (u, lz) = gain_factor(p, stats, m, inflation)?;
    let w = lz.solve_lower_triangular(&nu)?;
    let n = x.len();
    let uk: [&[f64]; 5] = std::array::from_fn(|k| &u[k * n..(k + 1) * n]);
    let dx: Vec<f64> = (0..n)
        .map(|i| {
            uk[0][i] * w[0] + uk[1][i] * w[1] + uk[2][i] * w[2] + uk[3][i] * w[3] + uk[4][i] * w[4]
        })
        .collect();
    // Over plain slices: nalgebra's element iterators cost more than the test itself (5 % of
    // an update in callgrind).
    if u.iter().chain(&dx).any(|v| !v.is_finite()) {
        return None;
    }
    let mut acc_correction_var = [0.0; 3];
    for i in 0..n {
        let reduction = uk[0][i] * uk[0][i]
            + uk[1][i] * uk[1][i]
            + uk[2][i] * uk[2][i]
            + uk[3][i] * uk[3][i]
            + uk[4][i] * uk[4][i];
        if p[(i, i)] - reduction <= 0.0 {
            return None;
        }
        if (ACC..ACC + 3).contains(&i) {
            acc_correction_var[i - ACC] = reduction;
        }
    }
    let acc_correction = [dx[ACC], dx[ACC + 1], dx[ACC + 2]];
    for (xi, d) in x.as_mut_slice().iter_mut().zip(&dx) {
        *xi += d;
    }
    // P ← P − U·Uᵀ over the whole matrix, column by column with the five rank-one terms
    // applied in order: contiguous equal-length zips that vectorise. Element (i, j) and
    // (j, i) see the same products in the same order (multiplication commutes exactly), so a
    // symmetric P stays exactly symmetric without the strided mirror copy that was 15 % of
    // this function in `perf`. (The prediction keeps P exactly symmetric too: `propagate`.)
    // With a 510-state filter of a hundred cameras this loop is most of the fusion center's
    // time.
    {
        let p_data = p.as_mut_slice();
        for (j, col) in p_data.chunks_exact_mut(n).enumerate() {
            let cj: [f64; 5] = std::array::from_fn(|k| uk[k][j]);
            let rows = col
                .iter_mut()
                .zip(uk[0])
                .zip(uk[1])
                .zip(uk[2])
                .zip(uk[3])
                .zip(uk[4]);
            for (((((pv, a0), a1), a2), a3), a4) in rows {
                let mut v = *pv;
                v -= a0 * cj[0];
                v -= a1 * cj[1];
                v -= a2 * cj[2];
                v -= a3 * cj[3];
                v -= a4 * cj[4];
                *pv = v;
            }
        }
    }
    Some(Applied {
        nu,
        acc_correction,
        acc_correction_var,
    })
}

#[cfg(test)]
mod tests;
