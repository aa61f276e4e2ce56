//! The per-camera block step of [`Tracker`]: the predicted observation of one camera's block,
//! the gate statistic of every detection, and the update with the most plausible one. The
//! multi-target tracker ([`crate::multi`]) reads the same gate statistics through
//! [`Tracker::gate_costs`] to associate detections with tracks.

use super::cache::BlockKey;
use super::*;

/// One camera frame's predicted observation and every detection's gate statistic.
pub(super) struct Prepared<const NS: usize> {
    pub key: BlockKey,
    pub pitch_abs: bool,
    pub stats: crate::update::BlockStats<NS>,
    /// Per detection: its components' slots (the components themselves are collected only
    /// for the detection fused, [`crate::observe::components`]).
    pub candidates: Vec<Masked>,
    /// Per detection: its index, `d²` and geometric dof.
    pub scored: Vec<(usize, f64, f64)>,
}

/// A detection's gate statistic against the track ([`Tracker::gate_costs`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GateCost {
    /// Mahalanobis `d²` of its geometric components (with the widening); `+inf` when it
    /// cannot be computed.
    pub d2: f64,
    /// Geometric degrees of freedom (2 for a bearing, 3 with range).
    pub dof: usize,
    /// The gate's decision for it.
    pub decision: GateDecision,
}

impl Tracker {
    /// The gate statistic of each of `obs`'s detections against the track at `obs`'s capture
    /// time, without updating: the track is predicted to that time (as [`Tracker::process`]
    /// would), and the camera is registered. Empty when there is no track, the camera cannot
    /// be added, or the observation is older than the track. Every detection is taken as
    /// fused (the caller filters classes).
    pub fn gate_costs(&mut self, obs: &Observation) -> Vec<GateCost> {
        if !self.target_valid || self.t.is_some_and(|t| obs.t_capture < t) {
            return Vec::new();
        }
        let Ok(c) = self.ensure_camera(&obs.camera) else {
            return Vec::new();
        };
        self.predict_to(obs.t_capture);
        let costs = match self.layout.block_indices(c).len() {
            12 => self.gate_block::<12>(c, obs),
            13 => self.gate_block::<13>(c, obs),
            14 => self.gate_block::<14>(c, obs),
            15 => self.gate_block::<15>(c, obs),
            _ => None,
        };
        costs.unwrap_or_default()
    }

    /// [`Tracker::gate_costs`] for a block of `NS` states; the statistics are kept for the
    /// update with one of the frame's detections that usually follows (see [`cache`]).
    fn gate_block<const NS: usize>(
        &mut self,
        c: usize,
        obs: &Observation,
    ) -> Option<Vec<GateCost>> {
        let p = self.prepare_block::<NS>(c, obs)?;
        let costs = p.costs(&self.thresholds);
        self.block_cache.put(p.key, &self.x, &self.p, p.stats);
        Some(costs)
    }

    pub(super) fn update(&mut self, c: usize, obs: &Observation) -> StepReport {
        match self.layout.block_indices(c).len() {
            12 => self.update_block::<12>(c, obs),
            13 => self.update_block::<13>(c, obs),
            14 => self.update_block::<14>(c, obs),
            15 => self.update_block::<15>(c, obs),
            _ => {
                self.cameras[c].counters.numeric_failures += 1;
                StepReport::failed(c)
            }
        }
    }

    /// Camera `c`'s predicted observation and the gate statistic of every detection; `None`
    /// (counted) when the sigma-point statistics fail.
    pub(super) fn prepare_block<const NS: usize>(
        &mut self,
        c: usize,
        obs: &Observation,
    ) -> Option<Prepared<NS>> {
        let pose = obs.nominal_pose();
        let use_tilt = self.cfg.use_tilt;
        let with_tilt = use_tilt
            && obs
                .detections
                .iter()
                .any(|d| d.roll.is_some() || d.pitch.is_some() || d.pitch_abs.is_some());
        let pitch_abs = with_tilt && pitch_magnitude_mode(&obs.detections);
        let ctx = BlockContext {
            pose: &pose,
            with_tilt,
            has_drag: self.layout.drag().is_some(),
            has_bias: self.layout.has_bias(),
            pitch_abs,
            pitch_abs_sigma: obs
                .detections
                .iter()
                .find_map(|d| d.pitch_abs.or(d.pitch).map(|m| m.sigma))
                .unwrap_or(0.0),
            ukf: &self.cfg.ukf,
        };
        let key = BlockKey::new(c, NS, obs, with_tilt, pitch_abs, ctx.pitch_abs_sigma);
        let stats = match self.block_cache.take::<NS>(&key, &self.x, &self.p) {
            Some(kept) => Some(kept),
            None => self
                .layout
                .block_indices(c)
                .try_into()
                .ok()
                .and_then(|idx: [usize; NS]| block_stats::<NS>(&self.x, &self.p, idx, &ctx)),
        };
        let Some(stats) = stats else {
            self.cameras[c].counters.numeric_failures += 1;
            return None;
        };
        if stats.repaired {
            self.counters.repaired_factorisations += 1;
        }
        // Paper eq. (Ppos), with the time since the *track's* last accepted update (review
        // item): while other cameras keep the track, one camera's gap says nothing about the
        // target, and widening by it let false detections metres off through; when the whole
        // track went unconfirmed, the white-jerk covariance understates how far a maneuvering
        // target may be, and the widening re-acquires it.
        // A locked-out camera (`lockout_frames` hard rejections in a row while the track went
        // on) widens with its own gap instead: the paper's eq. (Ppos) proper.
        let lockout = self.cfg.gate.lockout_frames;
        let locked_out = lockout > 0 && self.cameras[c].rejection_streak >= lockout;
        let widen_from = if locked_out {
            self.cameras[c].last_valid.or(self.last_accepted)
        } else {
            self.last_accepted
        };
        let widen_dt = widen_from
            .map_or(self.cfg.gate.widen_cap_s, |t| {
                obs.t_capture.seconds_since(t)
            })
            .clamp(0.0, self.cfg.gate.widen_cap_s);
        let candidates: Vec<Masked> = obs
            .detections
            .iter()
            .map(|d| Masked::of_detection(d, use_tilt, pitch_abs))
            .collect();
        // The most plausible detection: the smallest χ² tail probability of its d² for its own
        // dof (review item: comparing d² across detections with and without range favoured
        // the one with fewer components); d² breaks ties and is the rule for one dof count.
        let widening = gate_widening(&stats, &self.cfg.gate, widen_dt, &pose);
        let scored: Vec<(usize, f64, f64)> = candidates
            .iter()
            .enumerate()
            .map(|(k, m)| {
                let d2 = gate_d2(&stats, m, &self.cfg.gate, widening.as_ref());
                (k, d2, m.geometric_dof() as f64)
            })
            .collect();
        Some(Prepared {
            key,
            pitch_abs,
            stats,
            candidates,
            scored,
        })
    }

    /// Gating and update of camera `c`'s block (`NS` block states): predict the observation
    /// once, gate every detection's geometric sub-block, fuse the most plausible one.
    fn update_block<const NS: usize>(&mut self, c: usize, obs: &Observation) -> StepReport {
        let mut report = StepReport::failed(c);
        let Some(Prepared {
            key: _,
            pitch_abs,
            stats,
            candidates,
            scored,
        }) = self.prepare_block::<NS>(c, obs)
        else {
            return report;
        };
        let mixed_dof = scored.windows(2).any(|w| w[0].2 != w[1].2);
        let plausibility = |d2: f64, dof: f64| {
            if mixed_dof {
                statrs::distribution::ChiSquared::new(dof)
                    .map(|c| statrs::distribution::ContinuousCDF::cdf(&c, d2))
                    .unwrap_or(1.0)
            } else {
                0.0
            }
        };
        let (best, d2, _) = scored
            .iter()
            .map(|&(k, d2, dof)| (k, d2, plausibility(d2, dof)))
            .fold((0, f64::INFINITY, f64::INFINITY), |acc, (k, d2, p)| {
                if !d2.is_finite() {
                    acc
                } else if p < acc.2 || (p == acc.2 && d2 < acc.1) {
                    (k, d2, p)
                } else {
                    acc
                }
            });
        let masked = &candidates[best];
        report.log_likelihood = log_likelihood(&stats, masked);
        let decision = self.thresholds.decide(d2, masked.geometric_dof());
        if decision == GateDecision::Reject {
            self.rejected(c, obs, pitch_abs);
            report.outcome = StepOutcome::Rejected { d2 };
            return report;
        }
        let inflation = if decision == GateDecision::Soft {
            self.cfg.gate.soft_inflation
        } else {
            1.0
        };
        // The tilt components are gated on their own (1 dof each, the hard threshold): an
        // outlier roll or pitch is left out while the bearing is still fused.
        let mut masked = *masked;
        let nu_all = masked.innovation(&stats.zbar);
        let (_, hard_1dof) = self.thresholds.for_dof(1);
        for k in 3..5 {
            if masked.present[k] {
                let var = stats.s[(k, k)] + inflation * masked.sigma[k] * masked.sigma[k];
                let within = nu_all[k] * nu_all[k] <= hard_1dof * var;
                if !within {
                    masked.present[k] = false;
                    masked.value[k] = 0.0;
                    masked.sigma[k] = 1.0;
                    self.cameras[c].counters.tilt_rejected += 1;
                }
            }
        }
        let masked = &masked;
        let applied = match &mut self.bank {
            // The models' likelihoods weigh every component of the detection, the tilt left
            // out by its own gate included, against the plain R: what tells the models apart
            // at a maneuver's onset is the very tilt or bearing that one of them did not
            // expect (with only the fused components and the soft gate's inflated R, the
            // bank switched late: racing 0.438 against 0.402 m, two cameras 0.584 against
            // 0.505 m on the suite). A tilt the gate left out may also be a gross outlier:
            // the bank weighs it as one with `[filter.process.imm] tilt_outlier_probability`.
            Some(bank) => {
                match bank.update(
                    &mut self.x,
                    &mut self.p,
                    &stats,
                    masked,
                    &candidates[best],
                    inflation,
                ) {
                    Some(applied) => Some(applied),
                    // A model whose update cannot be factorised (its conditional `T_j` with an
                    // indefinite nonlinearity Ω, the camera covariance): the combined track is
                    // updated as the single filter would, counted as a repair, and the
                    // models start again from it.
                    None => {
                        let applied =
                            kalman_update(&mut self.x, &mut self.p, &stats, masked, inflation);
                        if applied.is_some() {
                            self.counters.repaired_factorisations += 1;
                            self.reset_bank();
                        }
                        applied
                    }
                }
            }
            None => kalman_update(&mut self.x, &mut self.p, &stats, masked, inflation),
        };
        let Some(applied) = applied else {
            self.cameras[c].counters.numeric_failures += 1;
            return report;
        };
        self.accepted(c, obs, &applied, pitch_abs, decision);
        let comps = components(&obs.detections[best], self.cfg.use_tilt, pitch_abs);
        report.set_fused(&comps, &masked.present, &applied.nu);
        report.outcome = StepOutcome::Fused {
            detection: best,
            d2,
            decision,
        };
        report
    }

    /// What follows a hard rejection of camera `c`'s detection: the adaptation's evidence (a
    /// maneuver makes the gate miss), the camera's counters and rejection streak.
    pub(super) fn rejected(&mut self, c: usize, obs: &Observation, pitch_abs: bool) {
        // The shared-camera bank sets its process noise by its models' probabilities, not by
        // the adaptation: its evidence is not gathered there.
        if let (Some(last), false, true) = (self.last_accepted, pitch_abs, self.bank.is_none()) {
            self.adaptation
                .rejected(&self.cfg.process.adaptive, obs.t_capture, last);
        }
        self.cameras[c].counters.rejected += 1;
        self.cameras[c].rejection_streak = self.cameras[c].rejection_streak.saturating_add(1);
    }

    /// What follows an applied update of camera `c`'s block (single or mixture): the
    /// adaptation's evidence, drag kept physical, the camera's counters and times.
    pub(super) fn accepted(
        &mut self,
        c: usize,
        obs: &Observation,
        applied: &crate::update::Applied,
        pitch_abs: bool,
        decision: GateDecision,
    ) {
        // Soft-gated updates count too: at a maneuver's onset they are the evidence. A
        // magnitude-only pitch is left out: its folded, sign-ambiguous correction is far from
        // the Gaussian the matching assumes, and fed to it the scale ran away (the default
        // scenario with |pitch| cameras diverged); such blocks keep the PSD in force. The
        // shared-camera bank does not use the adaptation (its models set the process noise).
        if !pitch_abs && self.bank.is_none() {
            self.adaptation.observe(
                &self.cfg.process.adaptive,
                obs.t_capture,
                applied.acc_correction,
                applied.acc_correction_var,
            );
        }
        if let Some(d) = self.layout.drag() {
            // Rotor drag is dissipative: k_d < 0 has no physical meaning, and an estimate
            // pushed below 0 by noise would tilt the predicted thrust against the velocity.
            self.x[d] = self.x[d].max(0.0);
        }
        let counters = &mut self.cameras[c].counters;
        match decision {
            GateDecision::Soft => counters.soft += 1,
            _ => counters.accepted += 1,
        }
        self.cameras[c].last_valid = Some(obs.t_capture);
        self.cameras[c].rejection_streak = 0;
        self.last_accepted = Some(obs.t_capture);
    }
}

impl<const NS: usize> Prepared<NS> {
    fn costs(&self, thresholds: &GateThresholds) -> Vec<GateCost> {
        self.scored
            .iter()
            .map(|&(_, d2, dof)| {
                let dof = dof as usize;
                GateCost {
                    d2: if d2.is_finite() { d2 } else { f64::INFINITY },
                    dof,
                    decision: thresholds.decide(d2, dof),
                }
            })
            .collect()
    }
}
