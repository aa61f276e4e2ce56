//! The Generalized OSPA metric (Rahmathullah, García-Fernández & Svensson, "Generalized
//! optimal sub-pattern assignment metric", FUSION 2017) between a set of true target positions
//! and a set of track estimates, for scoring multi-target tracking (issue 15).
//!
//! With cut-off `c`, order `p` and `α = 2`, for truths `X` and estimates `Y` (the paper's
//! form of the definition for `α = 2`, over assignment sets `γ`):
//!
//! ```text
//! d(X, Y) = ( min over assignments γ ⊆ X × Y of  Σ_{(x,y) ∈ γ} d(x, y)^p
//!                                               + c^p / 2 · (|X| + |Y| − 2|γ|) )^(1/p)
//! ```
//!
//! so every truth left unassigned (missed) and every estimate left unassigned (false) costs
//! `c^p / 2`, and `d^p = localisation + c^p/2 · (missed + false)`. This decomposition holds for
//! `α = 2` only, and so does the metric property, which is why `α` is fixed. It is computed
//! as one full [`crate::assign`] over the cost `min(d, c)^p`: a pair at distance `≥ c` costs
//! `c^p`, exactly one missed plus one false, and is counted as such.

use crate::assign::{assign, AssignError};
use nalgebra::{DMatrix, Vector3};
use serde::{Deserialize, Serialize};

/// GOSPA parameters.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct GospaParams {
    /// Cut-off distance `c` (m): pairs this far apart or farther are not matched, and each
    /// missed or false target costs `c^p / 2`.
    pub c: f64,
    /// Order `p ≥ 1`: how strongly large errors weigh (2 gives a root-mean-square flavour).
    pub p: f64,
    /// `α`; only 2 is accepted (see the module doc).
    pub alpha: f64,
}

impl Default for GospaParams {
    /// Issue 15's values: `c = 10 m`, `p = 2`, `α = 2`.
    fn default() -> Self {
        Self {
            c: 10.0,
            p: 2.0,
            alpha: 2.0,
        }
    }
}

impl GospaParams {
    /// Checks `c > 0` and finite, `p ≥ 1` and finite, `α = 2`, and that `c^p` is a finite
    /// positive number (it is the price of every missed or false target).
    pub fn validate(&self) -> Result<(), GospaError> {
        if !(self.c.is_finite() && self.c > 0.0) {
            return Err(GospaError::Cutoff(self.c));
        }
        if !(self.p.is_finite() && self.p >= 1.0) {
            return Err(GospaError::Order(self.p));
        }
        if self.alpha != 2.0 {
            return Err(GospaError::Alpha(self.alpha));
        }
        let cp = self.c.powf(self.p);
        if !(cp.is_finite() && cp > 0.0) {
            return Err(GospaError::CutoffPower {
                c: self.c,
                p: self.p,
            });
        }
        Ok(())
    }
}

/// Why GOSPA could not be computed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum GospaError {
    /// The cut-off is not a finite positive number.
    #[error("GOSPA cut-off c = {0}: must be finite and > 0")]
    Cutoff(f64),
    /// The order is not a finite number ≥ 1.
    #[error("GOSPA order p = {0}: must be finite and >= 1")]
    Order(f64),
    /// `α` other than 2.
    #[error("GOSPA alpha = {0}: only alpha = 2 is supported")]
    Alpha(f64),
    /// `c^p` overflows or underflows.
    #[error("GOSPA c^p = {c}^{p} is not a finite positive number")]
    CutoffPower {
        /// The cut-off.
        c: f64,
        /// The order.
        p: f64,
    },
    /// A position with NaN or infinite coordinates.
    #[error("{set} position {index} is not finite")]
    NonFinite {
        /// `"truth"` or `"estimate"`.
        set: &'static str,
        /// Index of the position in its slice.
        index: usize,
    },
    /// The assignment failed (only for costs too large to sum, i.e. absurd set sizes).
    #[error(transparent)]
    Assign(#[from] AssignError),
}

/// GOSPA between one set of truths and one set of estimates, with its decomposition.
#[derive(Debug, Clone, PartialEq)]
pub struct Gospa {
    /// The metric `d` (m).
    pub d: f64,
    /// `Σ d(x, y)^p` over the assigned pairs closer than `c` (m^p).
    pub localisation: f64,
    /// Truths with no estimate closer than `c` in the optimal assignment.
    pub missed: usize,
    /// Estimates with no truth closer than `c` in the optimal assignment.
    pub false_tracks: usize,
    /// The assigned `(truth index, estimate index)` pairs closer than `c`, in truth order.
    pub pairs: Vec<(usize, usize)>,
}

/// GOSPA (`α = 2`) between `truths` and `estimates`, with its decomposition (see the module
/// doc). Either set may be empty; positions must be finite.
pub fn gospa(
    truths: &[Vector3<f64>],
    estimates: &[Vector3<f64>],
    params: &GospaParams,
) -> Result<Gospa, GospaError> {
    params.validate()?;
    for (set, points) in [("truth", truths), ("estimate", estimates)] {
        if let Some(index) = points.iter().position(|x| !x.iter().all(|v| v.is_finite())) {
            return Err(GospaError::NonFinite { set, index });
        }
    }
    let (c, p) = (params.c, params.p);
    let cost = DMatrix::from_fn(truths.len(), estimates.len(), |i, j| {
        (truths[i] - estimates[j]).norm().min(c).powf(p)
    });
    let assignment = assign(&cost)?;
    let mut localisation = 0.0;
    let mut pairs = Vec::new();
    for (i, j) in assignment.pairs() {
        let dist = (truths[i] - estimates[j]).norm();
        if dist < c {
            localisation += dist.powf(p);
            pairs.push((i, j));
        }
    }
    let missed = truths.len() - pairs.len();
    let false_tracks = estimates.len() - pairs.len();
    let d_p = localisation + c.powf(p) / 2.0 * (missed + false_tracks) as f64;
    Ok(Gospa {
        d: d_p.powf(1.0 / p),
        localisation,
        missed,
        false_tracks,
        pairs,
    })
}

/// GOSPA accumulated over time steps (one [`Gospa`] per fused frame time), each step weighing
/// the same.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct GospaSeries {
    steps: usize,
    sum_d: f64,
    sum_d_sq: f64,
    sum_localisation: f64,
    missed: usize,
    false_tracks: usize,
}

impl GospaSeries {
    /// An empty series.
    pub fn new() -> Self {
        Self::default()
    }

    /// Adds one time step.
    pub fn push(&mut self, step: &Gospa) {
        self.steps += 1;
        self.sum_d += step.d;
        self.sum_d_sq += step.d * step.d;
        self.sum_localisation += step.localisation;
        self.missed += step.missed;
        self.false_tracks += step.false_tracks;
    }

    /// Number of steps added.
    pub fn steps(&self) -> usize {
        self.steps
    }

    /// Mean of `d` over the steps (m); `None` before the first step.
    pub fn mean_d(&self) -> Option<f64> {
        (self.steps > 0).then(|| self.sum_d / self.steps as f64)
    }

    /// Root mean square of `d` over the steps (m); `None` before the first step.
    pub fn rms_d(&self) -> Option<f64> {
        (self.steps > 0).then(|| (self.sum_d_sq / self.steps as f64).sqrt())
    }

    /// Mean localisation cost per step (m^p); `None` before the first step.
    pub fn mean_localisation(&self) -> Option<f64> {
        (self.steps > 0).then(|| self.sum_localisation / self.steps as f64)
    }

    /// Missed targets summed over the steps (target-steps).
    pub fn total_missed(&self) -> usize {
        self.missed
    }

    /// False tracks summed over the steps (track-steps).
    pub fn total_false(&self) -> usize {
        self.false_tracks
    }
}

#[cfg(test)]
mod tests;
