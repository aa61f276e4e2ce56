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
use crate::ukf::{cholesky_in_place, cholesky_lower};
use crate::update::{Applied, BlockStats, Masked};
use nalgebra::{DMatrix, DVector, Matrix5, SVector, Vector5};
use serde::{Deserialize, Serialize};

mod algebra;
use algebra::{log_normal, merge_cov, regression, rejoin, Linearised, Shared, Step};

/// Q(Δt) of the target with a white-jerk PSD per axis ([`transition`]'s).
fn axis_q(dt: f64, psd: [f64; 3]) -> Matrix9 {
    transition(dt, psd).q
}

const T: usize = TARGET_DIM;
type Vector9 = SVector<f64, T>;
type Matrix9xX = nalgebra::OMatrix<f64, nalgebra::U9, nalgebra::Dyn>;

/// One model's target part as plain data ([`BankState`]).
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

/// One model's own part of a running bank: its target mean and covariance (the
/// cross-covariance is the bank's, every model's).
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct ModelPart {
    /// Target mean `[p, v, a]`.
    pub t: Vector9,
    /// Target covariance.
    pub a: Matrix9,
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
    models: Vec<ModelPart>,
    /// `B̄`, the cross-covariance of the target with the shared states that every model
    /// holds (`9 × (n − 9)`; empty before the first track).
    cross: Matrix9xX,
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
            cross: Matrix9xX::zeros(0),
        }
    }

    /// The model probabilities.
    pub fn probabilities(&self) -> &[f64] {
        &self.mu
    }

    /// Whether the bank holds models (it has none before the first track).
    pub fn has_models(&self) -> bool {
        !self.models.is_empty()
    }

    /// The bank as plain data: each model's target part with the cross-covariance they share.
    pub fn to_state(&self) -> BankState {
        BankState {
            mu: self.mu.clone(),
            models: self
                .models
                .iter()
                .map(|md| TargetModel {
                    t: md.t,
                    a: md.a,
                    b: self.cross.clone(),
                })
                .collect(),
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
        self.cross = match state.models.first() {
            Some(first) if shared => first.b.clone(),
            _ => Matrix9xX::zeros(0),
        };
        self.models = if shared {
            state
                .models
                .iter()
                .map(|md| ModelPart { t: md.t, a: md.a })
                .collect()
        } else {
            Vec::new()
        };
        Some(())
    }

    /// The models' joints as plain data (each with the shared cross-covariance).
    #[cfg(test)]
    fn joints(&self) -> Vec<TargetModel> {
        self.to_state().models
    }

    /// Sets the models from joints that share one cross-covariance.
    #[cfg(test)]
    fn set_joints(&mut self, models: Vec<TargetModel>) {
        assert!(models.windows(2).all(|w| w[0].b == w[1].b));
        self.cross = models[0].b.clone();
        self.models = models
            .into_iter()
            .map(|md| ModelPart { t: md.t, a: md.a })
            .collect();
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
        let model = ModelPart {
            t: Vector9::from_fn(|i, _| x[i]),
            a: Matrix9::from_fn(|i, j| p[(i, j)]),
        };
        self.cross = Matrix9xX::from_fn(n - T, |i, j| p[(i, T + j)]);
        let m = self.psd.len();
        self.models = vec![model; m];
        self.mu = vec![1.0 / m as f64; m];
    }

    /// A camera block was appended: the new states have no cross-covariance with any
    /// model's target yet.
    pub fn grow(&mut self, n: usize) {
        if !self.models.is_empty() {
            self.cross = std::mem::replace(&mut self.cross, Matrix9xX::zeros(0))
                .resize_horizontally(n - T, 0.0);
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
        self.models.len() == self.psd.len() && self.cross.ncols() + T == n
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
        let pi = |i: usize, j: usize| if i == j { stay } else { switch };
        let c: Vec<f64> = (0..m)
            .map(|j| (0..m).map(|i| pi(i, j) * self.mu[i]).sum())
            .collect();
        // The models' one cross-covariance with the shared states, propagated once.
        for col in self.cross.as_mut_slice().as_chunks_mut::<T>().0 {
            apply_f(col, dt);
        }
        let mixed: Vec<ModelPart> = (0..m)
            .map(|j| {
                if c[j] > 0.0 {
                    mixed_target(&self.models, |i| pi(i, j) * self.mu[i] / c[j])
                } else {
                    self.models[j]
                }
            })
            .collect();
        for ((md, mix), psd) in self.models.iter_mut().zip(mixed).zip(&self.psd) {
            let mut t: [f64; T] = mix.t.into();
            apply_f(&mut t, dt);
            // F A Fᵀ: F applied to every column of A, then to every column of (F A)ᵀ = A Fᵀ
            // (F's block structure).
            let mut a = mix.a;
            for col in a.as_mut_slice().as_chunks_mut::<T>().0 {
                apply_f(col, dt);
            }
            let mut a = a.transpose();
            for col in a.as_mut_slice().as_chunks_mut::<T>().0 {
                apply_f(col, dt);
            }
            let a = a + axis_q(dt, *psd);
            md.t = Vector9::from(t);
            // Exactly symmetric, as the update needs (`F A Fᵀ` is not, by rounding).
            md.a = (a + a.transpose()) * 0.5;
        }
        let total: f64 = c.iter().sum();
        if total.is_finite() && total > 0.0 {
            for (mu, v) in self.mu.iter_mut().zip(&c) {
                *mu = v / total;
            }
        }
        for j in T..n {
            p[(j, j)] += rw_rate[j] * dt;
        }
        self.write_combined(x, p);
    }

    /// Writes the mixture of the models and their common cross-covariance into the target
    /// rows and columns of `(x, P)`.
    fn write_combined(&self, x: &mut DVector<f64>, p: &mut DMatrix<f64>) {
        let ModelPart { t, a } = mixed_target(&self.models, |i| self.mu[i]);
        let n = x.len();
        x.as_mut_slice()[..T].copy_from_slice(t.as_slice());
        let p_data = p.as_mut_slice();
        for (k, a_col) in a.as_slice().chunks_exact(T).enumerate() {
            p_data[k * n..k * n + T].copy_from_slice(a_col);
        }
        // The cross-covariance: the target rows (strided) and the target columns.
        for (j, b_col) in self.cross.as_slice().chunks_exact(T).enumerate() {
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
    /// uniform over its range, [`outlier_ln_density`]);
    /// then the merge of the shared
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
    /// conditional posteriors, each re-joined with its own regression. Nothing but the factor
    /// of `C̄` and one forward substitution with it ([`regression`]) is quadratic or worse in
    /// the shared states. (Keeping each model's own exact regression costs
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
        // their range (ε), so a gross outlier cannot decide between the models.
        let left_out: Vec<usize> = (0..5)
            .filter(|&k| scored.present[k] && !fused.present[k])
            .collect();
        let outlier = if !left_out.is_empty() && self.tilt_outlier > 0.0 {
            let kept = Linearised::new(stats, fused, 1.0)?;
            let ln_weight = self.tilt_outlier.ln() + outlier_ln_density(&left_out, stats.pitch_abs);
            Some((kept, ln_weight, (1.0 - self.tilt_outlier).ln()))
        } else {
            None
        };
        let tbar = Vector9::from_fn(|i, _| x[i]);
        let ptt = Matrix9::from_fn(|i, k| p[(i, k)]);
        let p_data = p.as_slice();
        // The lower Cholesky factor of C̄ (column-major, mc × mc), over a copy of it.
        let mut l_c = Vec::with_capacity(mc * mc);
        for j in 0..mc {
            l_c.extend_from_slice(&p_data[(T + j) * n + T..(T + j + 1) * n]);
        }
        if !cholesky_in_place(&mut l_c, mc) {
            return None;
        }
        // B̄, the models' one cross-covariance with the shared states: the combined track's.
        for (j, col) in self
            .cross
            .as_mut_slice()
            .as_chunks_mut::<T>()
            .0
            .iter_mut()
            .enumerate()
        {
            col.copy_from_slice(&p_data[(T + j) * n..(T + j) * n + T]);
        }
        // P_cz = C̄ Gᵀ = B̄ᵀ H_tᵀ + C̄[:, b] H_bᵀ per shared state (G = H_t K + H_c, K = B̄ C̄⁻¹).
        let p_cz: Vec<Vector5<f64>> = self
            .cross
            .as_slice()
            .as_chunks::<T>()
            .0
            .iter()
            .enumerate()
            .map(|(r, b_r)| {
                let mut v = upd.h_t * Vector9::from_column_slice(b_r);
                for (col, hq) in &upd.h_c {
                    v += hq * p_data[(col + T) * n + T + r];
                }
                v
            })
            .collect();
        // K B̄ᵀ, so that model j's conditional covariance is Ã_j = A_j − K B̄ᵀ; B̄ Gᵀ; and
        // G C̄ Gᵀ, the part of every model's innovation covariance the shared states make.
        let (kb, bg, gcg) = regression(&self.cross, &p_cz, &l_c, mc);
        let mut steps = Vec::with_capacity(self.models.len());
        for md in &self.models {
            // A_j, K B̄ᵀ and G C̄ Gᵀ are exactly symmetric, and so are Ã_j and S_j.
            let a_cond = md.a - kb;
            // T_j = H_t Ã_j H_tᵀ + R_eff (the target given c) and S_j = T_j + G C̄ Gᵀ.
            let ht_a = upd.h_t * a_cond;
            let t_cov = ht_a * upd.h_t.transpose() + upd.r_eff;
            let t_cov = (t_cov + t_cov.transpose()) * 0.5;
            let s = t_cov + gcg;
            let ls = cholesky_lower(&s)?;
            let ls_inv = ls.solve_lower_triangular(&Matrix5::identity())?;
            let nu = fused.innovation(&(stats.zbar + upd.h_t * (md.t - tbar)));
            let ll = match &lik {
                None => log_normal(&ls, &nu, fused)?,
                Some(l) => {
                    let l_s = cholesky_lower(&l.innovation_cov(md, &ptt))?;
                    let nu_s = scored.innovation(&(stats.zbar + l.h_t * (md.t - tbar)));
                    let ll = log_normal(&l_s, &nu_s, scored)?;
                    match &outlier {
                        None => ll,
                        Some((kept, ln_weight, ln_inlier)) => {
                            let l_k = cholesky_lower(&kept.innovation_cov(md, &ptt))?;
                            let ll_kept = log_normal(&l_k, &nu, fused)?;
                            log_sum_exp(ln_inlier + ll, ln_weight + ll_kept)
                        }
                    }
                }
            };
            // The shared states under this model: c̄ + P_cz y_j and C̄ − P_cz S_j⁻¹ P_czᵀ,
            // y_j = S_j⁻¹ ν_j (P_cz is every model's). S_j⁻¹ = L⁻ᵀ L⁻¹ is exactly symmetric.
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
                s_inv,
                t_post,
                a_post,
                gain,
            });
        }
        // Model probabilities: μ_j ∝ c_j · N(ν_j; 0, S_j).
        let top = steps.iter().map(|s| s.ll).fold(f64::NEG_INFINITY, f64::max);
        let mut mu: Vec<f64> = self
            .mu
            .iter()
            .zip(&steps)
            .map(|(mu, s)| mu * (s.ll - top).exp())
            .collect();
        let total: f64 = mu.iter().sum();
        if !(total.is_finite() && total > 0.0) {
            return None;
        }
        for w in &mut mu {
            *w /= total;
        }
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
            // Every S_j⁻¹ and d dᵀ is exactly symmetric, so the sum is too.
            spread += (st.s_inv - d * d.transpose()) * *m;
        }
        let before: [f64; 6] = std::array::from_fn(|k| {
            if k < 3 {
                x[ACC + k]
            } else {
                p[(ACC + k - 3, ACC + k - 3)]
            }
        });
        if !merge_cov(p, T, &p_cz, &spread) {
            return None;
        }
        for (xj, pr) in x.as_mut_slice()[T..].iter_mut().zip(&p_cz) {
            *xj += pr.dot(&ybar);
        }
        rejoin(
            &steps,
            &mu,
            &Shared {
                kb,
                bg,
                gcg,
                p_cz: &p_cz,
                spread,
                ybar,
            },
            &mut self.models,
            &mut self.cross,
        );
        self.mu = mu;
        self.write_combined(x, p);
        Some(Applied {
            nu: fused.innovation(&stats.zbar),
            acc_correction: std::array::from_fn(|k| x[ACC + k] - before[k]),
            acc_correction_var: std::array::from_fn(|k| {
                (before[3 + k] - p[(ACC + k, ACC + k)]).max(0.0)
            }),
        })
    }
}

/// `ln` of the joint density of the tilt components `left_out` (slots 3 roll, 4 pitch) as
/// outliers, each uniform over the range a measurement can take: the roll over its period π
/// (a box's roll is known modulo π), a signed pitch over (−π/2, π/2], a magnitude-only pitch
/// (`pitch_abs`) over [0, π/2].
fn outlier_ln_density(left_out: &[usize], pitch_abs: bool) -> f64 {
    use std::f64::consts::{FRAC_PI_2, PI};
    left_out
        .iter()
        .map(|&k| {
            let range = if k == 4 && pitch_abs { FRAC_PI_2 } else { PI };
            -range.ln()
        })
        .sum()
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
    let parts: Vec<ModelPart> = models
        .iter()
        .map(|md| ModelPart { t: md.t, a: md.a })
        .collect();
    let ModelPart { t, a } = mixed_target(&parts, |i| w[i]);
    let mut b = Matrix9xX::zeros(models.first().map_or(0, |md| md.b.ncols()));
    for (md, wi) in models.iter().zip(w) {
        b += &md.b * *wi;
    }
    TargetModel { t, a, b }
}

/// The target mean and covariance of the models' mixture with weights `w(i)` (summing to 1).
fn mixed_target(models: &[ModelPart], w: impl Fn(usize) -> f64) -> ModelPart {
    let mut t = Vector9::zeros();
    for (i, md) in models.iter().enumerate() {
        t += md.t * w(i);
    }
    let mut a = Matrix9::zeros();
    for (i, md) in models.iter().enumerate() {
        let d = md.t - t;
        // d dᵀ and every Aᵢ are exactly symmetric, so the sum is too.
        a += (md.a + d * d.transpose()) * w(i);
    }
    ModelPart { t, a }
}

#[cfg(test)]
mod tests;
