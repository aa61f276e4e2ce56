//! Maneuver adaptation of the process noise ([`crate::config::AdaptiveConfig`]): covariance
//! matching on the acceleration states.
//!
//! After every accepted update the filter knows the correction `Δa = K ν` it made to the
//! acceleration and the variance it expected of that correction, `diag(K S Kᵀ) = diag(P⁻ − P⁺)`.
//! For a filter whose process noise fits the flight both agree on average. Running sums of
//! both, decayed with the window `τ_w`, give the ratio `r = Σ Δa² / Σ diag(K S Kᵀ)` per
//! horizontal and vertical channel; the PSD scale follows it in the log domain,
//! `s ← clamp(s · r^(Δt/τ_w))`, so one window of evidence moves the scale by the whole
//! observed ratio and single outliers by little. This is the Sage–Husa / Mehra covariance
//! matching estimator restricted to the states the jerk drives, with a multiplicative update
//! that keeps the PSD positive.

use crate::config::{AdaptiveConfig, ProcessNoiseConfig};
use protocol::CaptureTime;
use serde::{Deserialize, Serialize};

/// Smallest summed predicted variance (m²/s⁴) that a ratio is formed from.
const MIN_PREDICTED: f64 = 1e-9;

/// Running state of the maneuver adaptation; part of the tracker's snapshot.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ManeuverAdaptation {
    /// Current scale of the horizontal and vertical jerk PSDs.
    pub scale: [f64; 2],
    /// Decayed sums of the squared acceleration corrections (horizontal, vertical; m²/s⁴).
    pub made: [f64; 2],
    /// Decayed sums of the variances the filter predicted for them.
    pub predicted: [f64; 2],
    /// Capture time of the last contribution.
    pub t: Option<CaptureTime>,
    /// Capture time of the track start: the first `2·window_s` are the initial covariance's
    /// transient (its corrections are far smaller than the wide prior predicts) and are not
    /// evidence about the flight.
    pub start: Option<CaptureTime>,
}

impl Default for ManeuverAdaptation {
    fn default() -> Self {
        Self {
            scale: [1.0; 2],
            made: [0.0; 2],
            predicted: [0.0; 2],
            t: None,
            start: None,
        }
    }
}

impl ManeuverAdaptation {
    /// The jerk PSD of each axis (north, east, down; m²/s⁵) in force now.
    pub fn psd(&self, cfg: &ProcessNoiseConfig) -> [f64; 3] {
        let (h, v) = if cfg.adaptive.enabled {
            (self.scale[0], self.scale[1])
        } else {
            (1.0, 1.0)
        };
        [
            cfg.jerk_psd * h,
            cfg.jerk_psd * h,
            cfg.jerk_psd_vertical * v,
        ]
    }

    /// Takes one accepted update at `t`: the acceleration correction (north, east, down) and
    /// the variance predicted for each of its components.
    pub fn observe(
        &mut self,
        cfg: &AdaptiveConfig,
        t: CaptureTime,
        correction: [f64; 3],
        predicted_var: [f64; 3],
    ) {
        if !cfg.enabled
            || correction
                .iter()
                .chain(&predicted_var)
                .any(|v| !v.is_finite())
        {
            return;
        }
        let start = *self.start.get_or_insert(t);
        if t.seconds_since(start) < 2.0 * cfg.window_s {
            return;
        }
        let dt = self
            .t
            .map_or(0.0, |t0| t.seconds_since(t0).max(0.0))
            .min(cfg.window_s);
        self.t = Some(t);
        let decay = (-dt / cfg.window_s).exp();
        let made = [
            correction[0].powi(2) + correction[1].powi(2),
            correction[2].powi(2),
        ];
        let predicted = [
            predicted_var[0].max(0.0) + predicted_var[1].max(0.0),
            predicted_var[2].max(0.0),
        ];
        let step = dt / cfg.window_s;
        for k in 0..2 {
            self.made[k] = decay * self.made[k] + made[k];
            self.predicted[k] = decay * self.predicted[k] + predicted[k];
        }
        if step <= 0.0 {
            return;
        }
        let ratios: [Option<f64>; 2] = if cfg.separate_vertical {
            std::array::from_fn(|k| {
                (self.predicted[k] > MIN_PREDICTED).then(|| self.made[k] / self.predicted[k])
            })
        } else {
            let p = self.predicted[0] + self.predicted[1];
            let r = (p > MIN_PREDICTED).then(|| (self.made[0] + self.made[1]) / p);
            [r, r]
        };
        for (k, ratio) in ratios.into_iter().enumerate() {
            if let Some(ratio) = ratio {
                // Quick to rise (a maneuver must not be lagged through), slow to fall.
                let gain = if ratio > 1.0 { cfg.rise_speedup } else { 1.0 };
                let s = self.scale[k] * ratio.max(1e-6).powf(step * gain);
                self.scale[k] = s.clamp(cfg.min_scale, cfg.max_scale);
            }
        }
    }

    /// Takes a hard-gate rejection at `t` while the track's last accepted update (any camera)
    /// was at `last_accepted`. Rejections that go on for longer than a quarter window with
    /// no update accepted in between are the sign of a filter lagging behind a maneuver (a
    /// quiet PSD cannot follow, so every innovation falls outside the gate and the
    /// corrections that would raise it never happen): the scale then rises by e per
    /// `window_s / rise_speedup`, the same rate as its fastest data-driven rise. A lone false
    /// detection between accepted ones changes nothing.
    pub fn rejected(&mut self, cfg: &AdaptiveConfig, t: CaptureTime, last_accepted: CaptureTime) {
        if !cfg.enabled {
            return;
        }
        if let Some(start) = self.start {
            if t.seconds_since(start) < 2.0 * cfg.window_s {
                return;
            }
        }
        let stale = t.seconds_since(last_accepted);
        let dt = self.t.map_or(0.0, |t0| t.seconds_since(t0).max(0.0));
        if stale > 0.25 * cfg.window_s && dt > 0.0 {
            let rise = (dt * cfg.rise_speedup / cfg.window_s).min(1.0).exp();
            for s in &mut self.scale {
                *s = (*s * rise).clamp(cfg.min_scale, cfg.max_scale);
            }
        }
        self.t = Some(self.t.map_or(t, |t0| t0.max(t)));
    }

    /// Starts again at the configured PSDs (a new track at `t`).
    pub fn reset(&mut self, t: CaptureTime) {
        *self = Self {
            start: Some(t),
            ..Self::default()
        };
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn at(s: f64) -> CaptureTime {
        CaptureTime((s * 1e9) as i64)
    }

    /// A tracker state just past the warm-up, with sums that hold a window of consistent
    /// corrections (ratio 1).
    fn settled(cfg: &AdaptiveConfig) -> (ManeuverAdaptation, f64) {
        let mut a = ManeuverAdaptation::default();
        a.reset(at(0.0));
        let mut t = 0.0;
        while t < 2.0 * cfg.window_s + 3.0 * cfg.window_s {
            a.observe(cfg, at(t), [0.1, 0.1, 0.1], [0.01, 0.01, 0.01]);
            t += 0.01;
        }
        (a, t)
    }

    #[test]
    fn matching_corrections_keep_the_scale_and_the_warm_up_is_ignored() {
        let cfg = AdaptiveConfig::default();
        let mut a = ManeuverAdaptation::default();
        a.reset(at(0.0));
        // Inside the warm-up even absurd corrections change nothing.
        a.observe(&cfg, at(1.0), [100.0; 3], [0.01; 3]);
        assert_eq!(a.scale, [1.0; 2]);
        let (a, _) = settled(&cfg);
        assert!((a.scale[0] - 1.0).abs() < 1e-9, "{:?}", a.scale);
        assert!((a.scale[1] - 1.0).abs() < 1e-9, "{:?}", a.scale);
    }

    /// Corrections twice the predicted size (four times the energy) for one window raise the
    /// scale several-fold (quick rise); a window of half-size corrections lowers it by about
    /// their energy ratio (slow fall, down to the floor). With `separate_vertical` the
    /// vertical channel is independent; pooled, both move together.
    #[test]
    fn the_scale_follows_the_ratio_quickly_up_and_slowly_down() {
        let cfg = AdaptiveConfig {
            separate_vertical: true,
            min_scale: 0.05,
            ..AdaptiveConfig::default()
        };
        let (mut a, mut t) = settled(&cfg);
        let t_end = t + cfg.window_s;
        while t < t_end {
            a.observe(&cfg, at(t), [0.2, 0.2, 0.1], [0.01, 0.01, 0.01]);
            t += 0.01;
        }
        assert!(a.scale[0] > 3.0, "{:?}", a.scale);
        assert!((a.scale[1] - 1.0).abs() < 0.05, "{:?}", a.scale);
        let (mut b, mut t) = settled(&cfg);
        let t_end = t + cfg.window_s;
        while t < t_end {
            b.observe(&cfg, at(t), [0.05, 0.05, 0.1], [0.01, 0.01, 0.01]);
            t += 0.01;
        }
        assert!(b.scale[0] < 0.8 && b.scale[0] > 0.2, "{:?}", b.scale);
        let pooled = AdaptiveConfig {
            separate_vertical: false,
            ..cfg.clone()
        };
        let (mut c, mut t) = settled(&pooled);
        let t_end = t + cfg.window_s;
        while t < t_end {
            c.observe(&pooled, at(t), [0.2, 0.2, 0.1], [0.01, 0.01, 0.01]);
            t += 0.01;
        }
        assert_eq!(c.scale[0], c.scale[1]);
        assert!(c.scale[0] > 2.0, "{:?}", c.scale);
        let cfg_off = AdaptiveConfig {
            enabled: false,
            ..cfg.clone()
        };
        let before = a;
        a.observe(&cfg_off, at(100.0), [10.0; 3], [0.01; 3]);
        assert_eq!(a, before, "disabled adaptation changes nothing");
    }

    /// Rejections with no accepted update for longer than a quarter window raise the scale;
    /// a rejection right after an accepted update does not.
    #[test]
    fn a_run_of_rejections_raises_the_scale() {
        let cfg = AdaptiveConfig::default();
        let (mut a, t) = settled(&cfg);
        let before = a.scale;
        a.rejected(&cfg, at(t + 0.01), at(t));
        assert_eq!(a.scale, before);
        for k in 1..=50 {
            a.rejected(&cfg, at(t + 0.01 + k as f64 * 0.02), at(t));
        }
        assert!(a.scale[0] > 2.0 * before[0], "{:?}", a.scale);
    }

    #[test]
    fn the_scale_stays_inside_its_bounds() {
        let cfg = AdaptiveConfig::default();
        let (mut a, t) = settled(&cfg);
        for k in 0..100_000 {
            a.observe(&cfg, at(t + k as f64 * 0.01), [1e-4; 3], [1.0; 3]);
        }
        assert_eq!(a.scale, [cfg.min_scale; 2]);
        for k in 0..100_000 {
            a.observe(&cfg, at(t + 1000.0 + k as f64 * 0.01), [1e3; 3], [1.0; 3]);
        }
        assert_eq!(a.scale, [cfg.max_scale; 2]);
        let pn = ProcessNoiseConfig::default();
        let psd = a.psd(&pn);
        assert_eq!(psd[0], pn.jerk_psd * cfg.max_scale);
        assert_eq!(psd[2], pn.jerk_psd_vertical * cfg.max_scale);
    }

    #[test]
    fn non_finite_input_is_ignored() {
        let cfg = AdaptiveConfig::default();
        let (mut a, t) = settled(&cfg);
        let before = a;
        a.observe(&cfg, at(t), [f64::NAN, 0.0, 0.0], [1.0; 3]);
        assert_eq!(a, before);
    }
}
