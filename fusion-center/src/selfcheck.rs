//! The paper's self-consistency metric (eq. self_consistency) for data without ground truth:
//! the state estimated at `t − τ`, predicted to `t`, against the observation at `t`.

use crate::layout::StateLayout;
use crate::motion::MotionModel;
use crate::observe::{components, pitch_magnitude_mode, predict_block, BlockState, Component};
use nalgebra::DVector;
use protocol::{CaptureTime, Observation};
use std::collections::VecDeque;

/// Squared residuals above this multiple of their median are outliers of the tuning score
/// (about 10 times the median residual: far outside what a prediction of the bulk's quality
/// misses by). A fixed fraction alone did not do: at the suite's 15 % false-alarm rate the
/// frames whose only detection was false outweighed every difference between candidates
/// (129 m² for all of them, the choice left to noise).
pub const OUTLIER_FACTOR: f64 = 100.0;

/// Accumulates `e(t)` over a replay.
#[derive(Debug, Clone)]
pub struct SelfConsistency {
    tau_s: f64,
    history: VecDeque<(CaptureTime, DVector<f64>)>,
    last_t: Option<CaptureTime>,
    last_e: f64,
    last_e_norm: f64,
    /// Integral `E = ∫ e(t) dt` with residuals in SI units (rad, m).
    pub integral: f64,
    /// Integral of the σ-normalised variant (residual / σ; unitless·s).
    pub integral_normalised: f64,
    /// Number of observations evaluated.
    pub samples: u64,
    /// Squared cross-range residual (m²) of every evaluated observation: the bearing residual
    /// times the predicted range. With the measurement noise independent of the prediction,
    /// its mean is the τ-ahead prediction error's mean square across the line of sight plus a
    /// floor that no filter setting changes, so `fusion-center tune` minimises it.
    pub cross_range_sq: Vec<f64>,
}

impl SelfConsistency {
    /// Mean of the squared cross-range residuals after dropping outliers (false detections
    /// and re-acquisitions, which no process noise explains): first every residual above
    /// [`OUTLIER_FACTOR`] times the median, then the largest `trim` fraction of the rest;
    /// `None` without samples.
    pub fn trimmed_cross_range_ms(&self, trim: f64) -> Option<f64> {
        let mut v: Vec<f64> = self
            .cross_range_sq
            .iter()
            .copied()
            .filter(|x| x.is_finite())
            .collect();
        if v.is_empty() {
            return None;
        }
        v.sort_by(f64::total_cmp);
        let limit = OUTLIER_FACTOR * v[v.len() / 2];
        if limit > 0.0 {
            v.truncate(v.partition_point(|x| *x <= limit));
        }
        let keep = ((v.len() as f64) * (1.0 - trim.clamp(0.0, 0.5))).ceil() as usize;
        let kept = &v[..keep.clamp(1, v.len())];
        Some(kept.iter().sum::<f64>() / kept.len() as f64)
    }

    /// A metric for horizon `tau_s`.
    pub fn new(tau_s: f64) -> Self {
        Self {
            tau_s,
            history: VecDeque::new(),
            last_t: None,
            last_e: 0.0,
            last_e_norm: 0.0,
            integral: 0.0,
            integral_normalised: 0.0,
            samples: 0,
            cross_range_sq: Vec::new(),
        }
    }

    /// Records the filter state after an update at `t`.
    pub fn record_state(&mut self, t: CaptureTime, x: &DVector<f64>) {
        self.history.push_back((t, x.clone()));
        // Keep one entry at or before the oldest time still needed.
        while self.history.len() > 2 && t.seconds_since(self.history[1].0) > self.tau_s + 1.0 {
            self.history.pop_front();
        }
    }

    /// Evaluates an observation of camera `camera` against the state from `τ` earlier.
    /// Uses the detection nearest to the prediction; frames without detection are skipped.
    pub fn evaluate(
        &mut self,
        obs: &Observation,
        camera: usize,
        layout: &StateLayout,
        motion: &MotionModel,
    ) {
        if obs.detections.is_empty() {
            return;
        }
        let t_ref = obs.t_capture.plus_seconds(-self.tau_s);
        let Some((t_s, x)) = self.history.iter().rev().find(|(t, _)| *t <= t_ref) else {
            return;
        };
        let dt = obs.t_capture.seconds_since(*t_s);
        let tr = motion.for_dt(dt);
        let target = tr.f * x.fixed_rows::<9>(0);
        let mut block: Vec<f64> = target.iter().copied().collect();
        let idx = layout.block_indices(camera);
        for &i in &idx[9..] {
            block.push(x.get(i).copied().unwrap_or(0.0));
        }
        let s = BlockState::from_slice(&block, layout.drag().is_some(), layout.has_bias());
        let z = predict_block(&obs.nominal_pose(), &s, true);
        let best = obs
            .detections
            .iter()
            .map(|d| {
                let comps = components(d, true, pitch_magnitude_mode(&obs.detections));
                let r: Vec<(f64, f64)> = comps
                    .iter()
                    .map(|m| {
                        let predicted = match m.component {
                            Component::PitchAbs => z[4].abs(),
                            c => z[c.slot()],
                        };
                        let r = m.component.wrap(predicted - m.value);
                        (r, r / m.sigma)
                    })
                    .collect();
                r
            })
            .min_by(|a, b| {
                let geo = |r: &Vec<(f64, f64)>| r.iter().take(3).map(|x| x.1 * x.1).sum::<f64>();
                geo(a).total_cmp(&geo(b))
            });
        let Some(r) = best else { return };
        if r.len() >= 2 {
            let (range, el) = (z[2], z[1]);
            let across = range * el.cos() * r[0].0;
            let up = range * r[1].0;
            self.cross_range_sq.push(across * across + up * up);
        }
        let k = r.len().max(1) as f64;
        let e = (r.iter().map(|x| x.0 * x.0).sum::<f64>() / k).sqrt();
        let e_norm = (r.iter().map(|x| x.1 * x.1).sum::<f64>() / k).sqrt();
        if let Some(prev) = self.last_t {
            let gap = obs.t_capture.seconds_since(prev).max(0.0);
            self.integral += self.last_e * gap;
            self.integral_normalised += self.last_e_norm * gap;
        }
        self.last_t = Some(obs.t_capture);
        self.last_e = e;
        self.last_e_norm = e_norm;
        self.samples += 1;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The tuning score at a 15 % rate of far outliers (frames whose only detection was
    /// false): the bulk's mean square, where the fixed 2 % trim alone left the outliers in
    /// charge (about 15 m² against 0.1 m²).
    #[test]
    fn far_outliers_leave_the_score_to_the_bulk() {
        let mut sc = SelfConsistency::new(0.5);
        for k in 0..1000 {
            sc.cross_range_sq.push(0.05 + 0.1 * (k % 11) as f64 / 10.0);
        }
        let bulk = sc.trimmed_cross_range_ms(0.02).unwrap();
        for k in 0..150 {
            sc.cross_range_sq.push(50.0 + k as f64);
        }
        let score = sc.trimmed_cross_range_ms(0.02).unwrap();
        assert!((score - bulk).abs() < 0.01 * bulk, "{score} vs {bulk}");
        // A maneuver's residuals, ten times the bulk, still count.
        for _ in 0..50 {
            sc.cross_range_sq.push(1.0);
        }
        assert!(sc.trimmed_cross_range_ms(0.02).unwrap() > 1.15 * bulk);
        // Nothing to score.
        assert_eq!(SelfConsistency::new(0.5).trimmed_cross_range_ms(0.02), None);
    }
}
