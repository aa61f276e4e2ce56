//! Camera clock steps: a camera whose clock jumps (an NTP step, a reset RTC, a bad GPS fix)
//! stamps its frames with times that are off by the jump, and fusing them would corrupt the
//! track. Each camera's capture times are checked against its own sequence numbers (frames
//! come at a steady period) and against the fusion center's clock (arrival − capture is the
//! network delay plus a constant offset). A step moves the capture time against the sequence
//! and the lag by the same amount the other way; a source stall or a restarted camera moves
//! only the first, a late packet only the second, so neither is mistaken for a step.

use serde::{Deserialize, Serialize};
use std::collections::VecDeque;

/// Clock-step detection settings (`[clock]` in `fusion.toml`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ClockConfig {
    /// Smallest step detected (s); 0 turns detection off. Frame-time irregularity and network
    /// jitter must stay below it.
    pub step_s: f64,
    /// A camera that stays on its stepped clock this long (s of arrival time) is trusted again
    /// on its new time (logged); until then its observations are quarantined. Use a very large
    /// value to quarantine until the clock steps back.
    pub reanchor_after_s: f64,
}

impl Default for ClockConfig {
    fn default() -> Self {
        Self {
            step_s: 0.5,
            reanchor_after_s: 10.0,
        }
    }
}

impl ClockConfig {
    /// Checks the ranges.
    pub fn validate(&self) -> Result<(), crate::config::InvalidConfig> {
        use crate::config::InvalidConfig::Range;
        if !(self.step_s.is_finite() && self.step_s >= 0.0) {
            return Err(Range {
                field: "clock.step_s",
                rule: "finite and ≥ 0",
            });
        }
        if self.reanchor_after_s.is_nan() || self.reanchor_after_s < 0.0 {
            return Err(Range {
                field: "clock.reanchor_after_s",
                rule: "≥ 0",
            });
        }
        Ok(())
    }
}

/// What the monitor makes of one observation's capture time.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ClockVerdict {
    /// Consistent with the camera's trusted clock.
    Trusted,
    /// On a stepped clock: do not fuse. `step_s` is the estimated step.
    Quarantined {
        /// Estimated step (s), positive when the camera's clock jumped ahead.
        step_s: f64,
        /// Whether this observation started the quarantine.
        new: bool,
    },
    /// The camera stayed on its stepped clock long enough to be trusted again on it.
    Reanchored {
        /// The step accepted (s).
        step_s: f64,
    },
}

/// Frame intervals kept for the period estimate.
const INTERVALS: usize = 31;
/// Lags (arrival − capture) of trusted observations kept for the reference lag.
const LAGS: usize = 64;
/// Frame intervals needed before steps are judged.
const MIN_INTERVALS: usize = 3;

#[derive(Debug, Clone, Copy)]
struct Anchor {
    seq: u64,
    t_ns: i64,
}

#[derive(Debug, Clone, Copy)]
struct Quarantine {
    since_arrival_ns: i64,
    step_ns: i64,
}

/// Clock-step detector of one camera.
#[derive(Debug, Clone, Default)]
pub struct ClockMonitor {
    anchor: Option<Anchor>,
    intervals: VecDeque<i64>,
    lags: VecDeque<i64>,
    quarantine: Option<Quarantine>,
}

fn push_ring(v: &mut VecDeque<i64>, x: i64, cap: usize) {
    if v.len() == cap {
        v.pop_front();
    }
    v.push_back(x);
}

impl ClockMonitor {
    /// The median frame interval (ns), once enough intervals were seen.
    fn period_ns(&self) -> Option<f64> {
        if self.intervals.len() < MIN_INTERVALS {
            return None;
        }
        let mut v: Vec<i64> = self.intervals.iter().copied().collect();
        v.sort_unstable();
        Some(v[v.len() / 2] as f64)
    }

    fn trust(&mut self, seq: u64, t_ns: i64, lag_ns: i64) {
        if let Some(a) = self.anchor {
            // Frame interval from near neighbours in either arrival order.
            let ds = seq as i128 - a.seq as i128;
            let dt = t_ns as i128 - a.t_ns as i128;
            if (1..=4).contains(&ds.abs()) {
                let interval = dt / ds;
                if interval > 0 && interval < 1_000_000_000 {
                    push_ring(&mut self.intervals, interval as i64, INTERVALS);
                }
            }
        }
        push_ring(&mut self.lags, lag_ns, LAGS);
        self.anchor = Some(Anchor { seq, t_ns });
    }

    /// Judges one observation (sequence number, capture time, arrival time on the fusion
    /// center's clock).
    pub fn check(
        &mut self,
        cfg: &ClockConfig,
        seq: u64,
        t_ns: i64,
        arrival_ns: i64,
    ) -> ClockVerdict {
        let lag = arrival_ns.saturating_sub(t_ns);
        let threshold = cfg.step_s * 1e9;
        let (Some(anchor), Some(period), Some(&lag_ref)) =
            (self.anchor, self.period_ns(), self.lags.iter().min())
        else {
            self.trust(seq, t_ns, lag);
            return ClockVerdict::Trusted;
        };
        if threshold <= 0.0 {
            self.trust(seq, t_ns, lag);
            return ClockVerdict::Trusted;
        }
        // Capture time against the sequence, and lag against the trusted lag.
        let expected = anchor.t_ns as f64 + (seq as f64 - anchor.seq as f64) * period;
        let r = t_ns as f64 - expected;
        let d = lag.saturating_sub(lag_ref) as f64;
        if let Some(q) = self.quarantine {
            if r.abs() <= threshold {
                // Back on the trusted clock.
                self.quarantine = None;
                self.trust(seq, t_ns, lag);
                return ClockVerdict::Trusted;
            }
            if arrival_ns.saturating_sub(q.since_arrival_ns) as f64 >= cfg.reanchor_after_s * 1e9 {
                self.quarantine = None;
                self.lags.clear();
                self.trust(seq, t_ns, lag);
                return ClockVerdict::Reanchored {
                    step_s: q.step_ns as f64 * 1e-9,
                };
            }
            return ClockVerdict::Quarantined {
                step_s: q.step_ns as f64 * 1e-9,
                new: false,
            };
        }
        let step = r.abs() > threshold && d.abs() > threshold && r.signum() != d.signum();
        if step {
            let step_ns = r as i64;
            self.quarantine = Some(Quarantine {
                since_arrival_ns: arrival_ns,
                step_ns,
            });
            return ClockVerdict::Quarantined {
                step_s: step_ns as f64 * 1e-9,
                new: true,
            };
        }
        // A stall, a restarted camera (sequence reset), a late packet or an ordinary frame.
        self.trust(seq, t_ns, lag);
        ClockVerdict::Trusted
    }

    /// Whether the camera is quarantined now.
    pub fn quarantined(&self) -> bool {
        self.quarantine.is_some()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const PERIOD: i64 = 33_333_333;
    const T0: i64 = 1_800_000_000_000_000_000;

    /// Feeds frames `seqs` of a 30 Hz camera (frame `s` taken at `base_ns + s·period`) with
    /// delay `delay_ms(seq)` and clock error `step_ns(seq)`; returns the verdicts.
    fn feed(
        m: &mut ClockMonitor,
        seqs: impl Iterator<Item = u64>,
        base_ns: i64,
        delay_ms: impl Fn(u64) -> i64,
        step_ns: impl Fn(u64) -> i64,
    ) -> Vec<ClockVerdict> {
        let cfg = ClockConfig::default();
        seqs.map(|s| {
            let t_true = T0 + base_ns + s as i64 * PERIOD;
            let arrival = t_true + 20_000_000 + delay_ms(s) * 1_000_000;
            m.check(&cfg, s, t_true + step_ns(s), arrival)
        })
        .collect()
    }

    fn quarantined(v: &[ClockVerdict]) -> usize {
        v.iter()
            .filter(|x| matches!(x, ClockVerdict::Quarantined { .. }))
            .count()
    }

    #[test]
    fn steps_both_ways_are_quarantined_until_the_clock_returns() {
        for step in [1_000_000_000i64, -1_000_000_000] {
            let mut m = ClockMonitor::default();
            // Jitter up to 180 ms; frames 100..160 stamped `step` off.
            let v = feed(
                &mut m,
                0..300,
                0,
                |s| ((s * 7919) % 180) as i64,
                |s| if (100..160).contains(&s) { step } else { 0 },
            );
            assert_eq!(quarantined(&v), 60, "step {step}");
            assert!(
                matches!(v[100], ClockVerdict::Quarantined { new: true, step_s } if (step_s - step as f64 * 1e-9).abs() < 0.05)
            );
            assert!(v[160..].iter().all(|x| *x == ClockVerdict::Trusted));
        }
    }

    #[test]
    fn late_packets_stalls_and_restarts_are_not_steps() {
        let mut m = ClockMonitor::default();
        // 2 % of packets 300–800 ms late.
        let late = |s: u64| {
            if s % 50 == 7 {
                300 + (s % 500) as i64
            } else {
                (s % 40) as i64
            }
        };
        assert_eq!(quarantined(&feed(&mut m, 0..400, 0, late, |_| 0)), 0);
        // Lost packets: the sequence skips 150 frames.
        assert_eq!(quarantined(&feed(&mut m, 550..700, 0, late, |_| 0)), 0);
        // A 5 s stall of the source: the sequence goes on, capture and arrival 5 s later.
        assert_eq!(
            quarantined(&feed(&mut m, 700..800, 5_000_000_000, late, |_| 0)),
            0
        );
        // A restarted camera: sequence from 0 again, 40 s on.
        assert_eq!(
            quarantined(&feed(&mut m, 0..100, 40_000_000_000, late, |_| 0)),
            0
        );
    }

    #[test]
    fn a_camera_staying_on_its_new_clock_is_trusted_again() {
        let mut m = ClockMonitor::default();
        let v = feed(
            &mut m,
            0..800,
            0,
            |_| 0,
            |s| if s >= 100 { 1_000_000_000 } else { 0 },
        );
        // Quarantined for reanchor_after_s = 10 s of arrival time (300 frames), then trusted.
        let back = v
            .iter()
            .position(|x| matches!(x, ClockVerdict::Reanchored { .. }))
            .expect("re-anchored");
        assert!((400..=401).contains(&back), "{back}");
        assert_eq!(quarantined(&v), back - 100);
        assert!(v[back + 1..].iter().all(|x| *x == ClockVerdict::Trusted));
    }

    #[test]
    fn out_of_order_arrival_is_not_a_step() {
        let mut m = ClockMonitor::default();
        let cfg = ClockConfig::default();
        let mut verdicts = Vec::new();
        for block in 0..50u64 {
            for s in (block * 8..block * 8 + 8).rev() {
                let t = T0 + s as i64 * PERIOD;
                verdicts.push(m.check(
                    &cfg,
                    s,
                    t,
                    T0 + (block * 8 + 8) as i64 * PERIOD + 5_000_000,
                ));
            }
        }
        assert_eq!(quarantined(&verdicts), 0);
        // The period was learned from reversed neighbours, so a step would have been judged.
        assert!(m
            .period_ns()
            .is_some_and(|p| (p - PERIOD as f64).abs() < 2.0));
    }

    #[test]
    fn detection_can_be_turned_off() {
        let mut m = ClockMonitor::default();
        let cfg = ClockConfig {
            step_s: 0.0,
            ..ClockConfig::default()
        };
        for s in 0..200u64 {
            let step = if s > 100 { 2_000_000_000 } else { 0 };
            let t = T0 + s as i64 * PERIOD;
            assert_eq!(
                m.check(&cfg, s, t + step, t + 10_000_000),
                ClockVerdict::Trusted
            );
        }
    }
}
