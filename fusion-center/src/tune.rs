//! Tuning without ground truth (`fusion-center tune`): chooses the process-noise settings from
//! recorded observations alone.
//!
//! Each candidate configuration is replayed over the observations; its score is the trimmed
//! mean square of the τ-ahead cross-range residual ([`SelfConsistency::cross_range_sq`]): the
//! state from τ earlier, predicted to each observation's capture time, against the bearing the
//! camera measured then, in metres across the line of sight. The measurement noise adds the
//! same floor to every candidate, so the candidate with the smallest score predicts best at
//! the horizon the user cares about. The search is a coordinate descent on a logarithmic
//! grid of the single filter: the horizontal PSD first (with and without maneuver adaptation),
//! then the vertical; last, the IMM bank around the base configuration's PSDs and around the
//! best single filter's, scored the same way and chosen unless the single filter scores
//! clearly better ([`IMM_MARGIN`]).

use crate::config::ManeuverModel;
use crate::replay::{replay, ReplayOptions};
use crate::FilterConfig;
use protocol::Observation;
use thiserror::Error;

/// Fraction of the largest residuals left out of a score (false detections, re-acquisitions).
pub const TRIM: f64 = 0.02;

/// How much worse (relative score) the IMM bank may score than the best single filter and still
/// be chosen. The single filter's score is the least of some twenty searched candidates, biased
/// low by the search itself; the bank is tried twice. And the residual is cross-range only: on
/// the suite's two-camera flight the (joint) bank scored 2.3 % worse than a fixed single filter
/// whose true error was 20 % larger (0.578 against 0.481 m), its range error unseen by the
/// bearings. The tuner tries the configuration's kind of bank (`imm`, else `imm_shared`).
pub const IMM_MARGIN: f64 = 0.05;

/// Why tuning failed.
#[derive(Debug, Error)]
pub enum TuneError {
    /// The base configuration is invalid.
    #[error("base configuration: {0}")]
    Config(#[from] crate::config::InvalidConfig),
    /// No candidate produced a score (no track, or no detections after τ).
    #[error("no candidate produced a track long enough to score (observations: {0})")]
    NoScore(usize),
}

/// The settings one candidate varies.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Candidate {
    /// Horizontal jerk PSD (m²/s⁵).
    pub jerk_psd: f64,
    /// Vertical jerk PSD (m²/s⁵).
    pub jerk_psd_vertical: f64,
    /// Maneuver adaptation on (the single filter's; the IMM bank's models run without it).
    pub adaptive: bool,
    /// The single filter or the IMM bank (its levels are factors of the two PSDs above).
    pub model: ManeuverModel,
}

impl Candidate {
    /// `base` with this candidate's settings.
    pub fn apply(&self, base: &FilterConfig) -> FilterConfig {
        let mut cfg = base.clone();
        cfg.process.model = self.model;
        cfg.process.jerk_psd = self.jerk_psd;
        cfg.process.jerk_psd_vertical = self.jerk_psd_vertical;
        cfg.process.adaptive.enabled = self.adaptive;
        cfg
    }
}

/// One evaluated candidate.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Evaluated {
    /// The settings.
    pub candidate: Candidate,
    /// Trimmed mean-square τ-ahead cross-range residual (m²); `None` when nothing was scored.
    pub score: Option<f64>,
    /// Number of residuals behind the score.
    pub samples: usize,
}

/// The search's result.
#[derive(Debug, Clone)]
pub struct TuneReport {
    /// Every candidate in evaluation order.
    pub evaluated: Vec<Evaluated>,
    /// The best candidate.
    pub best: Evaluated,
    /// The base configuration with the best candidate's settings.
    pub config: FilterConfig,
}

/// The grids searched.
#[derive(Debug, Clone, PartialEq)]
pub struct TuneGrid {
    /// Horizontal PSDs (m²/s⁵).
    pub horizontal: Vec<f64>,
    /// Vertical PSDs as fractions of the chosen horizontal one.
    pub vertical_ratio: Vec<f64>,
    /// Also try every horizontal PSD without maneuver adaptation.
    pub try_fixed: bool,
    /// Also try the IMM bank (at the base's PSDs and at the best single filter's).
    pub try_imm: bool,
}

impl TuneGrid {
    /// How many candidates [`tune`] evaluates on this grid (for a progress bar).
    pub fn candidate_count(&self) -> usize {
        let modes = if self.try_fixed { 2 } else { 1 };
        self.horizontal.len() * modes + self.vertical_ratio.len() + if self.try_imm { 2 } else { 0 }
    }
}

impl Default for TuneGrid {
    fn default() -> Self {
        Self {
            horizontal: vec![0.25, 0.5, 1.0, 2.0, 3.5, 6.0, 10.0, 18.0, 32.0],
            vertical_ratio: vec![0.03, 0.1, 0.3, 1.0],
            try_fixed: true,
            try_imm: true,
        }
    }
}

/// Scores one candidate on the observations (arrival order).
pub fn evaluate(
    observations: &[Observation],
    base: &FilterConfig,
    candidate: Candidate,
) -> Result<Evaluated, TuneError> {
    let cfg = candidate.apply(base);
    let out = replay(
        observations,
        &cfg,
        ReplayOptions {
            self_consistency: true,
            ..ReplayOptions::default()
        },
    )
    .map_err(TuneError::Config)?;
    let sc = out.self_consistency;
    Ok(Evaluated {
        candidate,
        score: sc.as_ref().and_then(|s| s.trimmed_cross_range_ms(TRIM)),
        samples: sc.map_or(0, |s| s.cross_range_sq.len()),
    })
}

fn better(a: &Evaluated, b: &Option<Evaluated>) -> bool {
    match (a.score, b.and_then(|b| b.score)) {
        (Some(x), Some(y)) => x < y,
        (Some(_), None) => true,
        _ => false,
    }
}

/// Searches the grid; `progress` is called after every candidate with (done, total).
pub fn tune(
    observations: &[Observation],
    base: &FilterConfig,
    grid: &TuneGrid,
    mut progress: impl FnMut(usize, usize),
) -> Result<TuneReport, TuneError> {
    base.validate().map_err(TuneError::Config)?;
    let ratio0 = base.process.jerk_psd_vertical / base.process.jerk_psd;
    let modes: &[bool] = if grid.try_fixed {
        &[true, false]
    } else {
        &[true]
    };
    let total = grid.candidate_count();
    let mut evaluated = Vec::new();
    let mut best: Option<Evaluated> = None;
    for &adaptive in modes {
        for &q in &grid.horizontal {
            let e = evaluate(
                observations,
                base,
                Candidate {
                    jerk_psd: q,
                    jerk_psd_vertical: q * ratio0,
                    adaptive,
                    model: ManeuverModel::Adaptive,
                },
            )?;
            if better(&e, &best) {
                best = Some(e);
            }
            evaluated.push(e);
            progress(evaluated.len(), total);
        }
    }
    let Some(horizontal_best) = best else {
        return Err(TuneError::NoScore(observations.len()));
    };
    for &r in &grid.vertical_ratio {
        let c = Candidate {
            jerk_psd_vertical: horizontal_best.candidate.jerk_psd * r,
            ..horizontal_best.candidate
        };
        let e = evaluate(observations, base, c)?;
        if better(&e, &best) {
            best = Some(e);
        }
        evaluated.push(e);
        progress(evaluated.len(), total);
    }
    if grid.try_imm {
        // The bank's levels are factors of the PSDs: once around the base configuration's, once
        // around the best single filter's (a flight that wants less noise everywhere).
        let single = best.map(|b| b.candidate);
        // The base configuration's kind of bank (the joint one if it asks for it).
        let bank_kind = if base.process.model == ManeuverModel::Imm {
            ManeuverModel::Imm
        } else {
            ManeuverModel::ImmShared
        };
        let around = [
            Candidate {
                jerk_psd: base.process.jerk_psd,
                jerk_psd_vertical: base.process.jerk_psd_vertical,
                adaptive: false,
                model: bank_kind,
            },
            Candidate {
                adaptive: false,
                model: bank_kind,
                ..single.unwrap_or(horizontal_best.candidate)
            },
        ];
        let mut best_imm: Option<Evaluated> = None;
        for c in around {
            let e = evaluate(observations, base, c)?;
            if better(&e, &best_imm) {
                best_imm = Some(e);
            }
            evaluated.push(e);
            progress(evaluated.len(), total);
        }
        let single_score = best.and_then(|b| b.score);
        if let Some(imm) = best_imm.filter(|e| {
            e.score
                .zip(single_score)
                .map_or(e.score.is_some(), |(i, s)| i <= s * (1.0 + IMM_MARGIN))
        }) {
            best = Some(imm);
        }
    }
    let best = match best {
        Some(b) if b.score.is_some() => b,
        _ => return Err(TuneError::NoScore(observations.len())),
    };
    Ok(TuneReport {
        config: best.candidate.apply(base),
        evaluated,
        best,
    })
}
