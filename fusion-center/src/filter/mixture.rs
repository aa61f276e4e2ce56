//! The JPDA step of [`Tracker`]: one camera frame fused as the β-weighted mixture of its gated
//! detections ([`crate::update::mixture`]), for the multi-target tracker's `association =
//! "jpda"`. The gate pass of the same frame ([`Tracker::gate_costs`]) left the block statistics
//! in the cache, so the mixture reuses them.

use super::block::Prepared;
use super::*;
use crate::update::mixture::kalman_update_mixture;

impl Tracker {
    /// Processes one camera frame in capture order with the detections `weights` names, each
    /// with its association probability `β_j`, and `beta0`, the chance that none is the
    /// target's (they sum to 1). The reported detection is the likeliest one. Without a
    /// track, or when the track was lost, this is [`Tracker::process`] of the likeliest
    /// detection alone (a new track starts from one detection); with one weight of 1 it is the
    /// ordinary update of that detection.
    pub fn process_mixture(
        &mut self,
        obs: &Observation,
        weights: &[(usize, f64)],
        beta0: f64,
    ) -> Result<StepReport, StepError> {
        let Some(&(best, _)) = weights.iter().max_by(|a, b| a.1.total_cmp(&b.1)) else {
            return Err(StepError::NoWeights);
        };
        if weights.iter().any(|&(j, _)| j >= obs.detections.len()) {
            return Err(StepError::NoWeights);
        }
        let lost = self
            .last_accepted
            .is_none_or(|la| obs.t_capture.seconds_since(la) > self.cfg.init.lost_after_s);
        if !self.target_valid || lost {
            let mut one = obs.clone();
            one.detections = vec![obs.detections[best].clone()];
            let mut report = self.process(&one)?;
            if let StepOutcome::Fused { detection, .. } = &mut report.outcome {
                *detection = best;
            }
            return Ok(report);
        }
        obs.validate()?;
        in_capture_order(self.t, obs)?;
        let c = self.ensure_camera(&obs.camera)?;
        self.note_pose(c, obs);
        self.cameras[c].counters.observations += 1;
        self.predict_to(obs.t_capture);
        Ok(match self.layout.block_indices(c).len() {
            12 => self.update_block_mixture::<12>(c, obs, weights, beta0, best),
            13 => self.update_block_mixture::<13>(c, obs, weights, beta0, best),
            14 => self.update_block_mixture::<14>(c, obs, weights, beta0, best),
            15 => self.update_block_mixture::<15>(c, obs, weights, beta0, best),
            _ => {
                self.cameras[c].counters.numeric_failures += 1;
                StepReport::failed(c)
            }
        })
    }

    /// [`Tracker::process_mixture`]'s update of camera `c`'s block: each detection's tilt
    /// components gated on their own as in the single-detection update, the components every
    /// weighted detection keeps fused together (their measurement variances β-averaged), the
    /// soft gate's inflation when the likeliest detection `best` is in it.
    fn update_block_mixture<const NS: usize>(
        &mut self,
        c: usize,
        obs: &Observation,
        weights: &[(usize, f64)],
        beta0: f64,
        best: usize,
    ) -> StepReport {
        let mut report = StepReport::failed(c);
        let Some(Prepared {
            pitch_abs,
            stats,
            candidates,
            scored,
            ..
        }) = self.prepare_block::<NS>(c, obs)
        else {
            return report;
        };
        let (_, d2, _) = scored[best];
        let decision = self.thresholds.decide(d2, candidates[best].geometric_dof());
        if decision == GateDecision::Reject {
            // The multi-target tracker weights gated detections only, so this is defensive: a
            // rejected likeliest detection is a rejection, as in the single update.
            self.rejected(c, obs, pitch_abs);
            report.log_likelihood = log_likelihood(&stats, &candidates[best]);
            report.outcome = StepOutcome::Rejected { d2 };
            return report;
        }
        let inflation = if decision == GateDecision::Soft {
            self.cfg.gate.soft_inflation
        } else {
            1.0
        };
        let (_, hard_1dof) = self.thresholds.for_dof(1);
        let mut common = [true; 5];
        let mut var = [0.0f64; 5];
        let mut kept: Vec<(f64, Masked)> = Vec::with_capacity(weights.len());
        let total: f64 = weights.iter().map(|(_, b)| b).sum();
        for &(j, beta) in weights {
            let mut m = candidates[j];
            let nu = m.innovation(&stats.zbar);
            for k in 3..5 {
                if m.present[k] {
                    let v = stats.s[(k, k)] + inflation * m.sigma[k] * m.sigma[k];
                    if nu[k] * nu[k] > hard_1dof * v {
                        m.present[k] = false;
                        self.cameras[c].counters.tilt_rejected += 1;
                    }
                }
            }
            for k in 0..5 {
                common[k] &= m.present[k];
                var[k] += beta / total.max(f64::MIN_POSITIVE) * m.sigma[k] * m.sigma[k];
            }
            kept.push((beta, m));
        }
        let masked = Masked {
            present: common,
            value: [0.0; 5],
            sigma: std::array::from_fn(|k| if common[k] { var[k].sqrt() } else { 1.0 }),
        };
        let innovations: Vec<(f64, nalgebra::Vector5<f64>)> = kept
            .iter()
            .map(|(beta, m)| {
                let nu = m.innovation(&stats.zbar);
                (
                    *beta,
                    nalgebra::Vector5::from_fn(|k, _| if common[k] { nu[k] } else { 0.0 }),
                )
            })
            .collect();
        let Some(applied) = kalman_update_mixture(
            &mut self.x,
            &mut self.p,
            &stats,
            &masked,
            &innovations,
            beta0,
            inflation,
        ) else {
            self.cameras[c].counters.numeric_failures += 1;
            return report;
        };
        // The mixture update ran on the combined state: a shared-camera bank starts again
        // from it.
        self.reset_bank();
        self.accepted(c, obs, &applied, pitch_abs, decision);
        let comps = components(&obs.detections[best], self.cfg.use_tilt, pitch_abs);
        report.set_fused(&comps, &common, &applied.nu);
        report.log_likelihood = log_likelihood(&stats, &candidates[best]);
        report.outcome = StepOutcome::Fused {
            detection: best,
            d2,
            decision,
        };
        report
    }
}
