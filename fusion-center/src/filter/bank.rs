//! The shared-camera IMM bank of a [`Tracker`] (`[filter.process] model = "imm_shared"`, the
//! default): the interacting multiple models of Blom & Bar-Shalom over the *target* states
//! only.
//!
//! The models differ only in their white-jerk PSDs, which act on the target states
//! `[p, v, a]`; the camera states (attitude errors, tilt biases) and the drag are one site's
//! and follow the same random walks in every model. So each model `j` holds its own target
//! mean `t_j` and covariance `A_j`, and all models share the other states' mean `c̄` and
//! covariance `C̄` and the target's cross-covariance `B̄` with them, i.e. one regression
//! `K = B̄ C̄⁻¹` of the target on the shared states: model `j`'s Gaussian is
//! `N([t_j; c̄], [[A_j, B̄], [B̄ᵀ, C̄]])`. The tracker's own `(x, P)` is always the
//! moment-matched mixture of the models, so everything that reads the tracker (gating, the
//! estimate, the camera states, the snapshot) sees the combined track.
//!
//! Per observation the sigma points are drawn once, from the combined prediction; each
//! model's update uses the statistical linearisation they give (`H = P_zs P_ss⁻¹` over the
//! camera block, the combined nonlinearity `Ω = S̄ − H P̄_ss Hᵀ` added to R), so that its
//! innovation covariance is `S_j = H P_j,ss Hᵀ + Ω + R`. (Sigma points of each model's own
//! Gaussian changed the suite's means by at most 1.7 %.) Each model is updated exactly, in
//! its conditional form ([`TargetBank::update`]); the camera states take the mixture of the
//! models' posteriors and the models the mean of their updated regressions, each keeping its
//! spread about it in its own target covariance, so that the mixture is that of the models'
//! exact conditional posteriors, each re-joined with its own regression and the merged camera
//! covariance. With one regression the work that grows with the camera states is done once,
//! not once per model. The joint bank (`model = "imm"`, [`crate::imm`]) instead runs one
//! whole augmented UKF per model, camera states included; this one costs about half of it,
//! two single filters (ARCHITECTURE.md, "Maneuver adaptation and tuning").

use crate::config::ProcessNoiseConfig;
use crate::layout::{ACC, TARGET_DIM};
use crate::motion::{apply_f, transition, Matrix9};
use crate::ukf::cholesky_lower;
use crate::update::{Applied, BlockStats, Masked};
use nalgebra::{DMatrix, DVector, Matrix5, SMatrix, SVector, Vector5};
use serde::{Deserialize, Serialize};

mod algebra;
use algebra::{cholesky_dyn, log_normal, merged_cov, regression, rejoin, Linearised, Shared, Step};

/// Q(Δt) of the target with a white-jerk PSD per axis ([`transition`]'s).
fn axis_q(dt: f64, psd: [f64; 3]) -> Matrix9 {
    transition(dt, psd).q
}

const T: usize = TARGET_DIM;
type Vector9 = SVector<f64, T>;
type Matrix9xX = nalgebra::OMatrix<f64, nalgebra::U9, nalgebra::Dyn>;

/// One model's target part ([`BankState`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TargetModel {
    /// Target mean `[p, v, a]`.
    pub t: Vector9,
    /// Target covariance.
    pub a: Matrix9,
    /// Cross-covariance of the target with every other state (`9 × (n − 9)`): the same in
    /// every model (one regression on the shared states); a restored bank whose models'
    /// differ starts its models again from the combined track.
    pub b: Matrix9xX,
}

/// A bank as plain data (part of [`super::TrackerState`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BankState {
    /// The model probabilities, in `psd_factors` order.
    pub mu: Vec<f64>,
    /// The models' target parts (empty before the first track).
    pub models: Vec<TargetModel>,
}

/// The models of a [`Tracker`](super::Tracker) that runs the shared-camera bank.
#[derive(Debug, Clone)]
pub(crate) struct TargetBank {
    /// Per model: the white-jerk PSD per axis (north, east, down).
    psd: Vec<[f64; 3]>,
    sojourn_s: f64,
    /// [`crate::config::ImmConfig::tilt_outlier_probability`].
    tilt_outlier: f64,
    mu: Vec<f64>,
    models: Vec<TargetModel>,
}

impl TargetBank {
    /// One model per entry of `process.imm`, equal probabilities, no track yet.
    pub fn new(process: &ProcessNoiseConfig) -> Self {
        let psd: Vec<[f64; 3]> = process
            .imm
            .factors()
            .into_iter()
            .map(|(h, v)| {
                let (ph, pv) = (process.jerk_psd * h, process.jerk_psd_vertical * v);
                [ph, ph, pv]
            })
            .collect();
        let m = psd.len();
        Self {
            psd,
            sojourn_s: process.imm.sojourn_s,
            tilt_outlier: process.imm.tilt_outlier_probability,
            mu: vec![1.0 / m.max(1) as f64; m],
            models: Vec::new(),
        }
    }

    /// The model probabilities.
    pub fn probabilities(&self) -> &[f64] {
        &self.mu
    }

    /// The models' target parts.
    pub fn models(&self) -> &[TargetModel] {
        &self.models
    }

    /// The bank as plain data.
    pub fn to_state(&self) -> BankState {
        BankState {
            mu: self.mu.clone(),
            models: self.models.clone(),
        }
    }

    /// Restores the models of `state` for a state of dimension `n`; `None` when they do not
    /// fit (model count, dimensions, probabilities that are not a distribution, non-finite
    /// numbers). Models whose cross-covariances differ are dropped (the track restarts them).
    pub fn restore(&mut self, state: BankState, n: usize) -> Option<()> {
        let m = self.psd.len();
        let total: f64 = state.mu.iter().sum();
        let fits = state.mu.len() == m
            && state.mu.iter().all(|v| v.is_finite() && *v >= 0.0)
            && (total - 1.0).abs() < 1e-6
            && (state.models.is_empty() || state.models.len() == m)
            && state.models.iter().all(|md| {
                md.b.nrows() == T
                    && md.b.ncols() + T == n
                    && md
                        .t
                        .iter()
                        .chain(md.a.iter())
                        .chain(md.b.iter())
                        .all(|v| v.is_finite())
            });
        if !fits {
            return None;
        }
        // Models with cross-covariances of their own (snapshots of the first version of the
        // bank, with a regression per model) do not fit one regression: they start again
        // from the combined track, which the caller restores.
        let shared = state.models.split_first().is_none_or(|(first, others)| {
            others
                .iter()
                .all(|md| md.b.as_slice() == first.b.as_slice())
        });
        self.mu = state.mu;
        self.models = if shared { state.models } else { Vec::new() };
        Some(())
    }

    /// The probability-weighted PSD per axis: the τ-ahead prediction of the mixture adds
    /// `Σ μ_j Q_j = Q(Σ μ_j q_j)` (Q is linear in the PSD).
    pub fn mean_psd(&self) -> [f64; 3] {
        let mut q = [0.0; 3];
        for (psd, mu) in self.psd.iter().zip(&self.mu) {
            for k in 0..3 {
                q[k] += mu * psd[k];
            }
        }
        q
    }

    /// Every model starts again from the tracker's combined `(x, P)`, with equal
    /// probabilities (a new track, or a state replaced from outside the bank).
    pub fn reset(&mut self, x: &DVector<f64>, p: &DMatrix<f64>) {
        let n = x.len();
        let model = TargetModel {
            t: Vector9::from_fn(|i, _| x[i]),
            a: Matrix9::from_fn(|i, j| p[(i, j)]),
            b: Matrix9xX::from_fn(n - T, |i, j| p[(i, T + j)]),
        };
        let m = self.psd.len();
        self.models = vec![model; m];
        self.mu = vec![1.0 / m as f64; m];
    }

    /// A camera block was appended: the new states have no cross-covariance with any
    /// model's target yet.
    pub fn grow(&mut self, n: usize) {
        for md in &mut self.models {
            md.b =
                std::mem::replace(&mut md.b, Matrix9xX::zeros(0)).resize_horizontally(n - T, 0.0);
        }
    }

    /// Transition probabilities over `dt` of keeping a model and of switching to each other
    /// one: the continuous-time chain of [`crate::imm`] (mean sojourn `sojourn_s`).
    fn transition(&self, dt: f64) -> (f64, f64) {
        let m = self.models.len();
        if m <= 1 {
            return (1.0, 0.0);
        }
        let m = m as f64;
        let kappa = m / (m - 1.0) * dt.max(0.0) / self.sojourn_s;
        let decay = (-kappa).exp();
        let switch = (1.0 - decay) / m;
        (decay + switch, switch)
    }

    fn fits(&self, n: usize) -> bool {
        self.models.len() == self.psd.len() && self.models.iter().all(|md| md.b.ncols() + T == n)
    }

    /// The IMM cycle's interaction and prediction over `dt > 0`: each model restarts from
    /// the mixture of all models weighted by `μ_{i|j}`, is predicted with its own PSD, and the
    /// combined target is written into `(x, P)`; the shared states take their random walks.
    pub fn predict(
        &mut self,
        dt: f64,
        x: &mut DVector<f64>,
        p: &mut DMatrix<f64>,
        rw_rate: &DVector<f64>,
    ) {
        let n = x.len();
        if !self.fits(n) {
            self.reset(x, p);
        }
        let m = self.models.len();
        let (stay, switch) = self.transition(dt);
        let c: Vec<f64> = (0..m)
            .map(|j| {
                (0..m)
                    .map(|i| if i == j { stay } else { switch } * self.mu[i])
                    .sum()
            })
            .collect();
        // The models' one cross-covariance with the shared states (their μ-weighted mean
        // where a restored bank's differ), propagated once.
        let mut b = mixed_cross(&self.models, &self.mu);
        for col in b.as_mut_slice().chunks_exact_mut(T) {
            let mut v: [f64; T] = std::array::from_fn(|i| col[i]);
            apply_f(&mut v, dt);
            col.copy_from_slice(&v);
        }
        let mut next = Vec::with_capacity(m);
        for j in 0..m {
            let (t, a) = if c[j] > 0.0 {
                let w: Vec<f64> = (0..m)
                    .map(|i| if i == j { stay } else { switch } * self.mu[i] / c[j])
                    .collect();
                mixed_target(&self.models, &w)
            } else {
                (self.models[j].t, self.models[j].a)
            };
            let q = axis_q(dt, self.psd[j]);
            let mut t: [f64; T] = t.into();
            apply_f(&mut t, dt);
            // F A Fᵀ: F applied to every column, then to every row (F's block structure).
            let mut a = a;
            for c in 0..T {
                let mut v: [f64; T] = a.column(c).into_owned().into();
                apply_f(&mut v, dt);
                a.set_column(c, &Vector9::from(v));
            }
            for r in 0..T {
                let mut v: [f64; T] = a.row(r).transpose().into();
                apply_f(&mut v, dt);
                a.set_row(r, &Vector9::from(v).transpose());
            }
            let a = a + q;
            next.push(TargetModel {
                t: Vector9::from(t),
                // Exactly symmetric, as the update needs (`F A Fᵀ` is not, by rounding).
                a: (a + a.transpose()) * 0.5,
                b: b.clone(),
            });
        }
        self.models = next;
        let total: f64 = c.iter().sum();
        if total.is_finite() && total > 0.0 {
            self.mu = c.iter().map(|v| v / total).collect();
        }
        for j in T..n {
            p[(j, j)] += rw_rate[j] * dt;
        }
        self.write_combined_with(x, p, &b);
    }

    /// Writes the mixture of the models into the target rows and columns of `(x, P)`.
    #[cfg(test)]
    fn write_combined(&self, x: &mut DVector<f64>, p: &mut DMatrix<f64>) {
        self.write_combined_with(x, p, &mixed_cross(&self.models, &self.mu));
    }

    /// Writes the mixture of the models, whose common cross-covariance is `b`, into the target
    /// rows and columns of `(x, P)`.
    fn write_combined_with(&self, x: &mut DVector<f64>, p: &mut DMatrix<f64>, b: &Matrix9xX) {
        let (t, a) = mixed_target(&self.models, &self.mu);
        let n = x.len();
        x.as_mut_slice()[..T].copy_from_slice(t.as_slice());
        let p_data = p.as_mut_slice();
        for (k, a_col) in a.as_slice().chunks_exact(T).enumerate() {
            p_data[k * n..k * n + T].copy_from_slice(a_col);
        }
        // The cross-covariance: the target rows (strided) and the target columns.
        for (j, b_col) in b.as_slice().chunks_exact(T).enumerate() {
            let col = T + j;
            for (i, v) in b_col.iter().enumerate() {
                p_data[i * n + col] = *v;
            }
            p_data[col * n..col * n + T].copy_from_slice(b_col);
        }
    }

    /// The update of every model with one detection's `fused` components (inflated R), from
    /// the sigma-point statistics of the combined prediction; the model probabilities from
    /// the likelihood of all its `scored` components (plain R; a tilt the gate left out
    /// weighed as the mixture of a Gaussian and, with probability `tilt_outlier`, an outlier
    /// uniform over its period); then the merge of the shared
    /// states and the combined target in `(x, P)`. `None` (nothing changed) when a model's
    /// numbers are not finite or a factorisation fails.
    ///
    /// Each model is updated in its conditional form: given the shared states `c`, its target
    /// is `t_j + K (c − c̄) + ε`, `ε ~ N(0, Ã_j)` (`K = B̄ C̄⁻¹`, `Ã_j = A_j − K B̄ᵀ`), and the
    /// observation measures `ε` with the noise alone: the exact posterior has the gain
    /// `Γ_j = Ã_j H_tᵀ T_j⁻¹` and the regression `K − Γ_j G` (`G = H_t K + H_c`). The shared
    /// states take the mixture of the models' posteriors, a rank-5 change of `C̄` because
    /// `P_cz = C̄ Gᵀ` is every model's; the models take the mean regression and keep their
    /// spread about it ([`rejoin`]), so every model's joint stays positive definite and the
    /// mixture's mean, target covariance and cross-covariance are those of the models' exact
    /// conditional posteriors, each re-joined with its own regression. Nothing but the factor of `C̄` and the regression `K` is quadratic or
    /// worse in the shared states. (Keeping each model's own exact regression costs
    /// `O(9·m²)` per model and changed no suite flight by more than 0.4 %. Keeping each
    /// model's joint cross-covariance against a merged `C̄` loses positivity: the tilt
    /// biases, which the models explain differently, did within seconds.)
    pub fn update<const NS: usize>(
        &mut self,
        x: &mut DVector<f64>,
        p: &mut DMatrix<f64>,
        stats: &BlockStats<NS>,
        fused: &Masked,
        scored: &Masked,
        inflation: f64,
    ) -> Option<Applied> {
        let n = x.len();
        if !self.fits(n) || NS <= T {
            return None;
        }
        let mc = n - T;
        let upd = Linearised::new(stats, fused, inflation)?;
        // The likelihood's components and R differ from the update's only after a tilt
        // rejection or a soft gate.
        let lik = if scored == fused && inflation == 1.0 {
            None
        } else {
            Some(Linearised::new(stats, scored, 1.0)?)
        };
        // The tilts the tilt gate left out: each model's likelihood is the mixture of all
        // components' (probability 1 − ε) and the fused ones' with those tilts uniform over
        // their period (ε), so a gross outlier cannot decide between the models.
        let left_out = (0..5)
            .filter(|&k| scored.present[k] && !fused.present[k])
            .count();
        let outlier = if left_out > 0 && self.tilt_outlier > 0.0 {
            let kept = Linearised::new(stats, fused, 1.0)?;
            let ln_weight = self.tilt_outlier.ln() - left_out as f64 * std::f64::consts::PI.ln();
            Some((kept, ln_weight, (1.0 - self.tilt_outlier).ln()))
        } else {
            None
        };
        let tbar = Vector9::from_fn(|i, _| x[i]);
        let ptt = Matrix9::from_fn(|i, k| p[(i, k)]);
        let p_data = p.as_slice();
        // C̄ (column-major, mc × mc) and its lower Cholesky factor.
        let mut c_cov = Vec::with_capacity(mc * mc);
        for j in 0..mc {
            c_cov.extend_from_slice(&p_data[(T + j) * n + T..(T + j + 1) * n]);
        }
        let l_c = cholesky_dyn(&c_cov, mc)?;
        // The models' one regression on the shared states: their cross-covariance B̄ (the
        // combined track's, equal to every model's) and K = B̄ C̄⁻¹, with K B̄ᵀ, so that
        // model j's conditional covariance is Ã_j = A_j − K B̄ᵀ.
        let b_bar = Matrix9xX::from_fn(mc, |i, j| p_data[(T + j) * n + i]);
        let (k, kb) = regression(&b_bar, &l_c, mc);
        // G = H_t K + H_c and P_cz = C̄ Gᵀ = B̄ᵀ H_tᵀ + C̄[:, b] H_bᵀ, per shared state, and
        // G C̄ Gᵀ: the part of every model's innovation covariance the shared states make.
        let mut g: Vec<Vector5<f64>> = k.iter().map(|kr| upd.h_t * Vector9::from(*kr)).collect();
        for (col, hq) in &upd.h_c {
            g[*col] += hq;
        }
        let p_cz: Vec<Vector5<f64>> = b_bar
            .as_slice()
            .chunks_exact(T)
            .enumerate()
            .map(|(r, b_r)| {
                let mut v = upd.h_t * Vector9::from_column_slice(b_r);
                for (col, hq) in &upd.h_c {
                    v += hq * p_data[(col + T) * n + T + r];
                }
                v
            })
            .collect();
        // G C̄ Gᵀ = Σ_r G[:, r] P_cz[r, :] and B̄ Gᵀ = K C̄ Gᵀ = Σ_r B̄[:, r] G[:, r]ᵀ.
        let mut gcg = Matrix5::zeros();
        let mut bg = SMatrix::<f64, T, 5>::zeros();
        for ((gr, pr), b_r) in g.iter().zip(&p_cz).zip(b_bar.as_slice().chunks_exact(T)) {
            gcg += gr * pr.transpose();
            bg += Vector9::from_column_slice(b_r) * gr.transpose();
        }
        let gcg = (gcg + gcg.transpose()) * 0.5;
        let mut steps = Vec::with_capacity(self.models.len());
        for md in &self.models {
            let a_cond = md.a - kb;
            let a_cond = (a_cond + a_cond.transpose()) * 0.5;
            // T_j = H_t Ã_j H_tᵀ + R_eff (the target given c) and S_j = T_j + G C̄ Gᵀ.
            let ht_a = upd.h_t * a_cond;
            let t_cov = ht_a * upd.h_t.transpose() + upd.r_eff;
            let t_cov = (t_cov + t_cov.transpose()) * 0.5;
            let s = t_cov + gcg;
            let s = (s + s.transpose()) * 0.5;
            let ls = cholesky_lower(&s)?;
            let ls_inv = ls.solve_lower_triangular(&Matrix5::identity())?;
            let nu = fused.innovation(&(stats.zbar + upd.h_t * (md.t - tbar)));
            let ll = match &lik {
                None => log_normal(&ls, &nu, fused)?,
                Some(l) => {
                    let l_s = cholesky_lower(&l.innovation_cov(md, &ptt, p))?;
                    let nu_s = scored.innovation(&(stats.zbar + l.h_t * (md.t - tbar)));
                    let ll = log_normal(&l_s, &nu_s, scored)?;
                    match &outlier {
                        None => ll,
                        Some((kept, ln_weight, ln_inlier)) => {
                            let l_k = cholesky_lower(&kept.innovation_cov(md, &ptt, p))?;
                            let ll_kept = log_normal(&l_k, &nu, fused)?;
                            log_sum_exp(ln_inlier + ll, ln_weight + ll_kept)
                        }
                    }
                }
            };
            // The shared states under this model: c̄ + P_cz y_j and C̄ − P_cz S_j⁻¹ P_czᵀ,
            // y_j = S_j⁻¹ ν_j (P_cz is every model's).
            let s_inv = ls_inv.transpose() * ls_inv;
            let y = ls_inv.transpose() * (ls_inv * nu);
            // The target given c: ε measured with R_eff alone, gain Γ_j = Ã_j H_tᵀ T_j⁻¹;
            // the model's regression becomes K − Γ_j G.
            let lt = cholesky_lower(&t_cov)?;
            let lt_inv = lt.solve_lower_triangular(&Matrix5::identity())?;
            let v = ht_a.transpose() * lt_inv.transpose();
            let gain = v * lt_inv;
            let a_post = a_cond - v * v.transpose();
            let t_post = md.t + gain * nu;
            if (0..T).any(|i| a_post[(i, i)].is_nan() || a_post[(i, i)] <= 0.0)
                || t_post
                    .iter()
                    .chain(y.iter())
                    .chain(gain.iter())
                    .any(|v| !v.is_finite())
            {
                return None;
            }
            steps.push(Step {
                ll,
                y,
                s_inv: (s_inv + s_inv.transpose()) * 0.5,
                t_post,
                a_post,
                gain,
            });
        }
        // Model probabilities: μ_j ∝ c_j · N(ν_j; 0, S_j).
        let top = steps.iter().map(|s| s.ll).fold(f64::NEG_INFINITY, f64::max);
        let weights: Vec<f64> = self
            .mu
            .iter()
            .zip(&steps)
            .map(|(mu, s)| mu * (s.ll - top).exp())
            .collect();
        let total: f64 = weights.iter().sum();
        if !(total.is_finite() && total > 0.0) {
            return None;
        }
        let mu: Vec<f64> = weights.iter().map(|w| w / total).collect();
        // The shared states: the mixture of the models' posteriors, mean c̄ + ē, ē = P_cz ȳ,
        // and covariance C̄ − P_cz (Σ μ_j S_j⁻¹ − Σ μ_j (y_j − ȳ)(y_j − ȳ)ᵀ) P_czᵀ: one
        // rank-5 update, as P_cz is every model's.
        let mut ybar = Vector5::zeros();
        for (st, m) in steps.iter().zip(&mu) {
            ybar += st.y * *m;
        }
        let mut spread = Matrix5::zeros();
        for (st, m) in steps.iter().zip(&mu) {
            let d = st.y - ybar;
            spread += (st.s_inv - d * d.transpose()) * *m;
        }
        let spread = (spread + spread.transpose()) * 0.5;
        let ebar: Vec<f64> = p_cz.iter().map(|pr| pr.dot(&ybar)).collect();
        let c_post = merged_cov(c_cov, &p_cz, &spread, mc);
        if (0..mc).any(|i| c_post[i * mc + i].is_nan() || c_post[i * mc + i] <= 0.0) {
            return None;
        }
        let (next, b_post) = rejoin(
            &steps,
            &mu,
            &Shared {
                b: &b_bar,
                kb,
                bg,
                gcg,
                p_cz: &p_cz,
                spread,
                ybar,
            },
        );
        let before: [f64; 6] = std::array::from_fn(|k| {
            if k < 3 {
                x[ACC + k]
            } else {
                p[(ACC + k - 3, ACC + k - 3)]
            }
        });
        {
            let p_data = p.as_mut_slice();
            for (j, col) in c_post.chunks_exact(mc).enumerate() {
                p_data[(T + j) * n + T..(T + j + 1) * n].copy_from_slice(col);
            }
        }
        for (xj, e) in x.as_mut_slice()[T..].iter_mut().zip(&ebar) {
            *xj += e;
        }
        self.models = next;
        self.mu = mu;
        self.write_combined_with(x, p, &b_post);
        Some(Applied {
            nu: fused.innovation(&stats.zbar),
            acc_correction: std::array::from_fn(|k| x[ACC + k] - before[k]),
            acc_correction_var: std::array::from_fn(|k| {
                (before[3 + k] - p[(ACC + k, ACC + k)]).max(0.0)
            }),
        })
    }
}

/// `ln(eᵃ + eᵇ)` without overflow.
fn log_sum_exp(a: f64, b: f64) -> f64 {
    let top = a.max(b);
    top + ((a - top).exp() + (b - top).exp()).ln()
}

/// The mixture of the models' Gaussians with weights `w` (summing to 1): their camera
/// states are shared, so only the target mean and covariance spread (`A = Σ wᵢ (Aᵢ + dᵢ dᵢᵀ)`)
/// and the cross-covariance is the weighted mean.
#[cfg(test)]
fn mixture(models: &[TargetModel], w: &[f64]) -> TargetModel {
    let (t, a) = mixed_target(models, w);
    TargetModel {
        t,
        a,
        b: mixed_cross(models, w),
    }
}

/// The target mean and covariance of the models' mixture with weights `w`.
fn mixed_target(models: &[TargetModel], w: &[f64]) -> (Vector9, Matrix9) {
    let mut t = Vector9::zeros();
    for (md, wi) in models.iter().zip(w) {
        t += md.t * *wi;
    }
    let mut a = Matrix9::zeros();
    for (md, wi) in models.iter().zip(w) {
        let d = md.t - t;
        // d dᵀ and every Aᵢ are exactly symmetric, so the sum is too.
        a += (md.a + d * d.transpose()) * *wi;
    }
    (t, a)
}

/// The weighted mean of the models' cross-covariances: the one they share, as the update and
/// the prediction leave them, to rounding (a restored bank's may differ).
fn mixed_cross(models: &[TargetModel], w: &[f64]) -> Matrix9xX {
    let mut b = Matrix9xX::zeros(models.first().map_or(0, |md| md.b.ncols()));
    for (md, wi) in models.iter().zip(w) {
        for (o, v) in b.as_mut_slice().iter_mut().zip(md.b.as_slice()) {
            *o += v * wi;
        }
    }
    b
}

#[cfg(test)]
mod tests;
