//! Interacting multiple models (Blom & Bar-Shalom 1988): a bank of augmented UKFs that differ
//! only in their white-jerk PSDs, mixed before every observation and weighted by the
//! likelihood of its innovation: the joint bank (`[filter.process] model = "imm"`,
//! [`crate::config::ImmConfig`]), the default estimator until 2026-12-24. The default is now
//! the shared-camera bank ([`crate::filter`]'s `bank`, `model = "imm_shared"`), as accurate
//! at about half this one's cost; the adaptive single filter ([`crate::adapt`], covariance
//! matching) costs about a quarter as much. `sim-net suite` runs the default and the adaptive
//! filter on every scenario (`other_*` columns; ARCHITECTURE.md, "Maneuver adaptation and
//! tuning").
//!
//! Every model sees every observation, so their layouts and times agree; the mixing is the
//! textbook one on the full augmented state (the attitude-error angles are small, so a
//! weighted mean of them is meaningful). Model switching is a continuous-time Markov chain
//! with mean sojourn `sojourn_s` ([`ImmTracker`]'s `transition`).

use crate::config::InvalidConfig;
use crate::filter::{StateError, StepError, StepOutcome, StepReport, Tracker, TrackerState};
use crate::FilterConfig;
use nalgebra::{DMatrix, DVector, Vector3};
use protocol::{CaptureTime, Observation, TrackEstimate};
use serde::{Deserialize, Serialize};

/// An IMM bank as plain data ([`ImmTracker::from_state`] restores it; part of the snapshot).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ImmState {
    /// The configuration the bank was built from (its `process.imm` names the models).
    pub config: FilterConfig,
    /// Every model's tracker, in `psd_factors` order.
    pub models: Vec<TrackerState>,
    /// The model probabilities.
    pub mu: Vec<f64>,
    /// Capture time of the last mixing.
    pub t_mix: Option<CaptureTime>,
}

/// A bank of trackers, mixed and weighted as one IMM estimator.
#[derive(Debug, Clone)]
pub struct ImmTracker {
    config: FilterConfig,
    models: Vec<Tracker>,
    mu: Vec<f64>,
    t_mix: Option<CaptureTime>,
}

impl ImmTracker {
    /// One model per entry of `base.process.imm`, all else from `base`.
    pub fn new(base: FilterConfig) -> Result<Self, InvalidConfig> {
        base.validate()?;
        let models = base
            .process
            .imm
            .factors()
            .into_iter()
            .map(|(h, v)| Tracker::new(model_config(&base, h, v)))
            .collect::<Result<Vec<_>, _>>()?;
        let m = models.len();
        Ok(Self {
            config: base,
            models,
            mu: vec![1.0 / m as f64; m],
            t_mix: None,
        })
    }

    /// The configuration the bank was built from.
    pub fn config(&self) -> &FilterConfig {
        &self.config
    }

    /// Capture time of the bank's state.
    pub fn time(&self) -> Option<CaptureTime> {
        self.primary().time()
    }

    /// The most probable model: what the bank reports for anything not mixed (the layout,
    /// the cameras, the gate counters).
    pub fn primary(&self) -> &Tracker {
        let best = (0..self.mu.len())
            .max_by(|a, b| self.mu[*a].total_cmp(&self.mu[*b]))
            .unwrap_or(0);
        &self.models[best]
    }

    /// The models, in `psd_factors` order.
    pub fn models(&self) -> &[Tracker] {
        &self.models
    }

    /// The probability-weighted mean of a per-model quantity over the models that have it.
    fn weighted<const N: usize>(
        &self,
        f: impl Fn(&Tracker) -> Option<[f64; N]>,
    ) -> Option<[f64; N]> {
        let mut sum = [0.0; N];
        let mut total = 0.0;
        for (m, mu) in self.models.iter().zip(&self.mu) {
            if let Some(v) = f(m) {
                for (s, x) in sum.iter_mut().zip(v) {
                    *s += mu * x;
                }
                total += mu;
            }
        }
        (total > 0.0).then(|| sum.map(|s| s / total))
    }

    /// The mixed attitude-error estimate of camera slot `c` (rad).
    pub fn attitude_error(&self, c: usize) -> Vector3<f64> {
        self.weighted(|m| Some(m.attitude_error(c).into()))
            .map_or_else(Vector3::zeros, Vector3::from)
    }

    /// The mixed tilt-bias estimate of camera slot `c` (rad).
    pub fn tilt_bias(&self, c: usize) -> Option<[f64; 2]> {
        self.weighted(|m| m.tilt_bias(c))
    }

    /// The mixed drag estimate (1/s).
    pub fn drag(&self) -> Option<f64> {
        self.weighted(|m| m.drag().map(|d| [d])).map(|[d]| d)
    }

    /// The bank as plain data.
    pub fn to_state(&self) -> ImmState {
        ImmState {
            config: self.config.clone(),
            models: self.models.iter().map(Tracker::to_state).collect(),
            mu: self.mu.clone(),
            t_mix: self.t_mix,
        }
    }

    /// Restores a bank from [`ImmTracker::to_state`]'s data; refuses models that do not
    /// belong to its configuration or probabilities that are not a distribution over them.
    pub fn from_state(state: ImmState) -> Result<Self, StateError> {
        let factors = state.config.process.imm.factors();
        let fits = state.models.len() == factors.len()
            && state.mu.len() == factors.len()
            && state
                .models
                .iter()
                .zip(&factors)
                .all(|(m, (h, v))| m.config == model_config(&state.config, *h, *v));
        let total: f64 = state.mu.iter().sum();
        if !fits
            || !state.mu.iter().all(|m| m.is_finite() && *m >= 0.0)
            || !(total - 1.0).abs().lt(&1e-6)
        {
            return Err(StateError::Imm);
        }
        let models = state
            .models
            .into_iter()
            .map(Tracker::from_state)
            .collect::<Result<Vec<_>, _>>()?;
        Ok(Self {
            config: state.config,
            models,
            mu: state.mu,
            t_mix: state.t_mix,
        })
    }

    /// The model probabilities, in `psd_factors` order.
    pub fn probabilities(&self) -> &[f64] {
        &self.mu
    }

    /// Whether any model holds a confirmed track.
    pub fn has_track(&self) -> bool {
        self.models.iter().any(Tracker::has_track)
    }

    /// Transition probabilities over `dt` seconds: of keeping a model, and of switching to
    /// each one other. The chain leaves a model at rate `1/T` towards the others uniformly,
    /// so `P(dt) = e^(−κ) I + (1 − e^(−κ))/M · 11ᵀ` with `κ = M/(M−1) · dt/T`, which makes
    /// `P(a + b) = P(a) P(b)` (how often observations arrive does not change the chain).
    fn transition(&self, dt: f64) -> (f64, f64) {
        let m = self.models.len();
        if m == 1 {
            return (1.0, 0.0);
        }
        let m = m as f64;
        let kappa = m / (m - 1.0) * dt.max(0.0) / self.config.process.imm.sojourn_s;
        let decay = (-kappa).exp();
        let switch = (1.0 - decay) / m;
        (decay + switch, switch)
    }

    /// The predicted model probabilities `c_j = Σ_i p_ij μ_i` over `dt`.
    fn predicted(&self, dt: f64) -> Vec<f64> {
        let (stay, switch) = self.transition(dt);
        (0..self.mu.len())
            .map(|j| {
                self.mu
                    .iter()
                    .enumerate()
                    .map(|(i, mu)| if i == j { stay * mu } else { switch * mu })
                    .sum()
            })
            .collect()
    }

    /// The interaction step: each model restarts from the mixture of all models' estimates
    /// weighted by `μ_{i|j}`, with `c` the predicted probabilities over `dt`. Skipped while
    /// the models do not share one track (one lost it).
    fn mix(&mut self, dt: f64, c: &[f64]) {
        let all_tracking = self.models.iter().all(Tracker::has_track);
        let n = self.models[0].state().len();
        if !all_tracking || self.models.iter().any(|m| m.state().len() != n) {
            return;
        }
        let (stay, switch) = self.transition(dt);
        // Every model's mixture from the models as they are, then the overwrites (each moves
        // its mixture in: no copy of the models' states).
        let mixed: Vec<Option<(DVector<f64>, DMatrix<f64>)>> = (0..self.models.len())
            .map(|j| {
                (c[j] > 0.0).then(|| {
                    let w: Vec<f64> = (0..self.models.len())
                        .map(|i| (if i == j { stay } else { switch }) * self.mu[i] / c[j])
                        .collect();
                    let parts: Vec<(&DVector<f64>, &DMatrix<f64>)> = self
                        .models
                        .iter()
                        .map(|m| (m.state(), m.covariance()))
                        .collect();
                    mixture(&parts, &w)
                })
            })
            .collect();
        for (model, mixed) in self.models.iter_mut().zip(mixed) {
            if let Some((x, p)) = mixed {
                // A failed overwrite (non-finite mixture) keeps the model's own state.
                let _ = model.overwrite_state(x, p);
            }
        }
    }

    /// Processes one observation in capture-time order: mixing, every model's step, the
    /// probability update. Returns the most probable model's report.
    pub fn process(&mut self, obs: &Observation) -> Result<StepReport, StepError> {
        let dt = self
            .t_mix
            .map_or(0.0, |t0| obs.t_capture.seconds_since(t0).max(0.0));
        let predicted = self.predicted(dt);
        self.mix(dt, &predicted);
        let mut reports = Vec::with_capacity(self.models.len());
        for model in &mut self.models {
            reports.push(model.process(obs)?);
        }
        self.t_mix = Some(obs.t_capture);
        let mut mu = predicted;
        let any_fused = reports
            .iter()
            .any(|r| matches!(r.outcome, StepOutcome::Fused { .. }));
        let lls: Option<Vec<f64>> = reports.iter().map(|r| r.log_likelihood).collect();
        if let (true, Some(lls)) = (any_fused, lls) {
            let top = lls.iter().copied().fold(f64::NEG_INFINITY, f64::max);
            for (m, ll) in mu.iter_mut().zip(&lls) {
                *m *= (ll - top).exp();
            }
        }
        let total: f64 = mu.iter().sum();
        if total.is_finite() && total > 0.0 {
            self.mu = mu.iter().map(|m| m / total).collect();
        }
        // Models that all restarted a track start again from equal weights.
        if reports
            .iter()
            .all(|r| r.outcome == StepOutcome::Initialised)
        {
            let m = self.mu.len();
            self.mu = vec![1.0 / m as f64; m];
        }
        let best = (0..self.mu.len())
            .max_by(|a, b| self.mu[*a].total_cmp(&self.mu[*b]))
            .unwrap_or(0);
        Ok(reports.swap_remove(best))
    }

    /// The combined track: the probability-weighted mixture of the models that hold one
    /// (mean and covariance of the Gaussian mixture, prediction included).
    pub fn estimate(&self) -> Option<TrackEstimate> {
        let parts: Vec<(f64, TrackEstimate)> = self
            .models
            .iter()
            .zip(&self.mu)
            .filter_map(|(m, mu)| m.estimate().map(|e| (*mu, e)))
            .collect();
        let total: f64 = parts.iter().map(|(w, _)| w).sum();
        let first = parts.first()?.1.clone();
        if total.is_nan() || total <= 0.0 {
            return Some(first);
        }
        let w: Vec<f64> = parts.iter().map(|(w, _)| w / total).collect();
        let states: Vec<(DVector<f64>, DMatrix<f64>)> = parts
            .iter()
            .map(|(_, e)| {
                (
                    DVector::from_column_slice(&e.state),
                    DMatrix::from_row_slice(9, 9, &e.covariance),
                )
            })
            .collect();
        let preds: Vec<(DVector<f64>, DMatrix<f64>)> = parts
            .iter()
            .map(|(_, e)| {
                (
                    DVector::from_column_slice(&e.pred_position),
                    DMatrix::from_row_slice(3, 3, &e.pred_covariance),
                )
            })
            .collect();
        let (x, p) = mixture(&as_parts(&states), &w);
        let (xp, pp) = mixture(&as_parts(&preds), &w);
        let mut state = [0.0; 9];
        state.copy_from_slice(x.as_slice());
        let mut pred_position = [0.0; 3];
        pred_position.copy_from_slice(xp.as_slice());
        let mut pred_covariance = [0.0; 9];
        for k in 0..9 {
            pred_covariance[k] = pp[(k / 3, k % 3)];
        }
        Some(TrackEstimate {
            t_ns: first.t_ns,
            state,
            covariance: (0..81).map(|k| p[(k / 9, k % 9)]).collect(),
            pred_t_ns: first.pred_t_ns,
            pred_position,
            pred_covariance,
        })
    }
}

/// Borrowed `(mean, covariance)` pairs, as [`mixture`] takes them.
fn as_parts(v: &[(DVector<f64>, DMatrix<f64>)]) -> Vec<(&DVector<f64>, &DMatrix<f64>)> {
    v.iter().map(|(x, p)| (x, p)).collect()
}

/// Mean and covariance of a Gaussian mixture with weights `w` (summing to 1):
/// `x = Σ wᵢ xᵢ`, `P = Σ wᵢ (Pᵢ + dᵢ dᵢᵀ)` with `dᵢ = xᵢ − x`, accumulated in place in that
/// order (the IMM mixes before every observation: this is most of the bank's own cost).
fn mixture(parts: &[(&DVector<f64>, &DMatrix<f64>)], w: &[f64]) -> (DVector<f64>, DMatrix<f64>) {
    let n = parts[0].0.len();
    let mut x = DVector::zeros(n);
    for ((xi, _), wi) in parts.iter().zip(w) {
        x.axpy(*wi, xi, 1.0);
    }
    let mut p = DMatrix::zeros(n, n);
    let mut d = DVector::zeros(n);
    for ((xi, pi), wi) in parts.iter().zip(w) {
        d.copy_from(*xi);
        d -= &x;
        // Column-major slices, one column at a time (vectorised).
        let d = d.as_slice();
        let columns = p.as_mut_slice().chunks_exact_mut(n);
        for ((out, pi_col), db) in columns.zip(pi.as_slice().chunks_exact(n)).zip(d) {
            for ((o, pab), da) in out.iter_mut().zip(pi_col).zip(d) {
                *o += (pab + da * db) * wi;
            }
        }
    }
    (x, p)
}

/// A model's configuration: `base` with its PSDs scaled by `(horizontal, vertical)` and the
/// adaptation off.
fn model_config(base: &FilterConfig, horizontal: f64, vertical: f64) -> FilterConfig {
    let mut cfg = base.clone();
    cfg.process.jerk_psd *= horizontal;
    cfg.process.jerk_psd_vertical *= vertical;
    cfg.process.adaptive.enabled = false;
    cfg.process.model = crate::config::ManeuverModel::Adaptive;
    cfg
}

#[cfg(test)]
mod tests;
