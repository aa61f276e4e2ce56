//! Mahalanobis gating of a camera block's geometric sub-block (paper section 4.5).

use crate::config::GateConfig;
use statrs::distribution::{ChiSquared, ContinuousCDF};

/// Outcome of gating one camera block.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum GateDecision {
    /// `d² ≤ γ_soft`: accepted as is.
    Accept,
    /// `γ_soft < d² ≤ γ_hard`: accepted with inflated geometric and tilt covariance.
    Soft,
    /// `d² > γ_hard`: the block is rejected.
    Reject,
}

/// χ² thresholds for each possible number of geometric components (1–3).
#[derive(Debug, Clone, PartialEq)]
pub struct GateThresholds {
    soft: [f64; 3],
    hard: [f64; 3],
}

impl GateThresholds {
    /// Thresholds `χ²_dof(p_soft)`, `χ²_dof(p_hard)` for dof 1..=3.
    pub fn new(cfg: &GateConfig) -> Self {
        let q = |dof: usize, p: f64| {
            ChiSquared::new(dof as f64)
                .map(|d| d.inverse_cdf(p))
                .unwrap_or(f64::INFINITY)
        };
        Self {
            soft: [1, 2, 3].map(|d| q(d, cfg.soft_probability)),
            hard: [1, 2, 3].map(|d| q(d, cfg.hard_probability)),
        }
    }
    /// `(γ_soft, γ_hard)` for `dof` geometric components.
    pub fn for_dof(&self, dof: usize) -> (f64, f64) {
        let i = dof.clamp(1, 3) - 1;
        (self.soft[i], self.hard[i])
    }
    /// The gate rule for a statistic `d²` with `dof` components. Non-finite `d²` is rejected.
    pub fn decide(&self, d2: f64, dof: usize) -> GateDecision {
        let (soft, hard) = self.for_dof(dof);
        if !d2.is_finite() || d2 > hard {
            GateDecision::Reject
        } else if d2 > soft {
            GateDecision::Soft
        } else {
            GateDecision::Accept
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn three_dof_thresholds_match_tables() {
        let g = GateThresholds::new(&GateConfig::default());
        let (soft, hard) = g.for_dof(3);
        // χ²₃(0.99) = 11.345, χ²₃(0.999) = 16.266 (standard tables).
        assert!((soft - 11.3449).abs() < 1e-3, "{soft}");
        assert!((hard - 16.2662).abs() < 1e-3, "{hard}");
        let (soft2, hard2) = g.for_dof(2);
        assert!((soft2 - 9.2103).abs() < 1e-3 && (hard2 - 13.8155).abs() < 1e-3);
    }

    #[test]
    fn decisions_at_the_three_thresholds() {
        let g = GateThresholds::new(&GateConfig::default());
        let (soft, hard) = g.for_dof(3);
        assert_eq!(g.decide(soft * 0.999, 3), GateDecision::Accept);
        assert_eq!(g.decide(soft, 3), GateDecision::Accept);
        assert_eq!(g.decide(soft * 1.001, 3), GateDecision::Soft);
        assert_eq!(g.decide(hard, 3), GateDecision::Soft);
        assert_eq!(g.decide(hard * 1.001, 3), GateDecision::Reject);
        assert_eq!(g.decide(f64::NAN, 3), GateDecision::Reject);
        // The same d² can pass with 3 dof and fail with 2.
        assert_eq!(g.decide(14.0, 3), GateDecision::Soft);
        assert_eq!(g.decide(14.0, 2), GateDecision::Reject);
    }
}
