//! Seeded network impairment for the virtual cameras' links: `tc netem` parity plus clock faults.
//!
//! The harness publishes each simulated camera's observations over a network link; a [`Link`]
//! decides, per message, what that link does to it ([`Fate`]): drop it (outage, random loss, rate
//! limit) or deliver it once or twice after some delay. Everything is deterministic for a given
//! seed.
//!
//! # Order of decisions (as in netem)
//!
//! For a message sent at `t`:
//!
//! 1. **Outage** — sent inside any `[start_s, start_s + duration_s)` window: dropped
//!    ([`DropReason::Outage`]).
//! 2. **Loss** — the loss model says lost: dropped ([`DropReason::Loss`]). Loss is decided before
//!    any delay.
//! 3. **Rate limit** — a token bucket refilled at `rate_limit_per_s` messages/s holding at most
//!    one second's worth of tokens (and never less than one token). A message that finds a token
//!    leaves at once; otherwise it queues behind the messages already waiting and leaves when its
//!    token has accrued, which adds that wait to its delay. A message that would wait more than
//!    one second (a backlog of more than 1 s) is dropped ([`DropReason::RateLimit`]) and uses no
//!    token. Messages dropped by outage or loss never reach the bucket. Sending at twice the limit
//!    therefore delivers, after the initial burst and once the queue has filled, half of the
//!    messages, each about 1 s late, and drops the other half.
//! 4. **Delay** — `max(0, delay_ms + jitter)` where the jitter sample comes from
//!    [`DelayDistribution`] and is correlated with the previous one as
//!    `next = (1 − ρ)·fresh + ρ·previous` (netem's formula; like netem's it narrows the spread:
//!    the stationary standard deviation is `σ·√((1 − ρ)/(1 + ρ))`). The first message has no
//!    previous sample and takes the fresh one.
//! 5. **Late** — with probability `late.probability` the message gets an extra delay uniform in
//!    `[late.min_ms, late.max_ms]`, which reorders it behind later messages.
//! 6. **Duplicate** — with probability `duplicate` a second copy arrives `[0, 1)` ms after the
//!    first (it shares the first copy's queueing and delay and does not use a token).
//!
//! # Random streams
//!
//! Loss, jitter, lateness and duplication each draw from their own ChaCha8 stream of the seed,
//! and each stream advances for every message sent, whatever that message's fate. Changing one
//! impairment (say, the loss rate) therefore leaves the others' per-message outcomes unchanged
//! (common random numbers), which keeps comparisons between profiles fair. The Gilbert–Elliott
//! chain and the jitter memory also advance during outages: they model the link's condition per
//! message, not per delivered message.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use serde::{Deserialize, Serialize};

/// Shape α of the Pareto jitter distribution: 3 keeps the variance finite while giving a heavy
/// right tail (netem's `pareto` table is likewise a finite-variance Pareto).
const PARETO_SHAPE: f64 = 3.0;
/// A duplicate arrives up to this long (s) after the first copy.
const DUPLICATE_GAP_MAX_S: f64 = 1e-3;
/// Beyond this much queueing (s) the rate limiter drops instead of queueing.
const MAX_BACKLOG_S: f64 = 1.0;
/// Slack on the backlog comparison so that a wait of exactly 1 s (up to rounding) is kept.
const BACKLOG_EPS_S: f64 = 1e-9;
/// ChaCha stream numbers of the independent random processes.
const STREAM_LOSS: u64 = 1;
const STREAM_DELAY: u64 = 2;
const STREAM_LATE: u64 = 3;
const STREAM_DUPLICATE: u64 = 4;

/// Shape of the jitter added to the base delay. The default is `uniform`, as netem uses when a
/// jitter is given without a distribution.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum DelayDistribution {
    /// No jitter: every message gets exactly `delay_ms` (the jitter value is ignored).
    Constant,
    /// Jitter uniform in `[−jitter_ms, +jitter_ms)`.
    #[default]
    Uniform,
    /// Gaussian jitter with mean 0 and standard deviation `jitter_ms`.
    Normal,
    /// Heavy-tailed jitter: a Pareto variable of scale `jitter_ms` and shape 3 shifted by its mean
    /// (1.5·`jitter_ms`), so the jitter has mean 0, lies in `[−0.5·jitter_ms, ∞)` and has
    /// standard deviation `√3/2·jitter_ms`; mostly a little early, occasionally very late.
    Pareto,
}

/// Random-loss model of a link, tagged by `model` in scenario files.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(tag = "model", rename_all = "snake_case", deny_unknown_fields)]
pub enum LossModel {
    /// No random loss.
    #[default]
    None,
    /// Each message is lost independently with probability `p`.
    Bernoulli {
        /// Loss probability per message, in `[0, 1]`.
        p: f64,
    },
    /// Two-state Markov (Gilbert–Elliott) bursty loss. Per message the chain first moves (good →
    /// bad with `p_good_to_bad`, bad → good with `p_bad_to_good`), then the message is lost with
    /// the new state's loss probability. The chain starts in the good state.
    GilbertElliott {
        /// Probability of moving from the good to the bad state, per message.
        p_good_to_bad: f64,
        /// Probability of moving from the bad to the good state, per message; with
        /// `loss_in_bad = 1` the mean loss burst is `1 / p_bad_to_good` messages.
        p_bad_to_good: f64,
        /// Loss probability in the good state (default 0).
        #[serde(default)]
        loss_in_good: f64,
        /// Loss probability in the bad state (default 1).
        #[serde(default = "one")]
        loss_in_bad: f64,
    },
}

/// Serde default of `loss_in_bad`: the bad state loses everything, the classic Gilbert model.
fn one() -> f64 {
    1.0
}

impl LossModel {
    /// Long-run fraction of messages this model loses. For Gilbert–Elliott it is
    /// `π_good·loss_in_good + π_bad·loss_in_bad` with `π_bad = p_gb / (p_gb + p_bg)`; a chain
    /// that never moves (both transition probabilities 0) stays good.
    pub fn steady_state_loss(&self) -> f64 {
        match *self {
            LossModel::None => 0.0,
            LossModel::Bernoulli { p } => p,
            LossModel::GilbertElliott {
                p_good_to_bad,
                p_bad_to_good,
                loss_in_good,
                loss_in_bad,
            } => {
                let moves = p_good_to_bad + p_bad_to_good;
                let pi_bad = if moves > 0.0 {
                    p_good_to_bad / moves
                } else {
                    0.0
                };
                (1.0 - pi_bad) * loss_in_good + pi_bad * loss_in_bad
            }
        }
    }
}

/// Extra delay for a random fraction of messages, which makes them arrive after later ones
/// (netem's reordering). The default is off.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LateConfig {
    /// Fraction of delivered messages that are late, in `[0, 1]`.
    pub probability: f64,
    /// Smallest extra delay of a late message, ms.
    pub min_ms: f64,
    /// Largest extra delay of a late message, ms (≥ `min_ms`).
    pub max_ms: f64,
}

/// A window in which the link is down: every message sent in `[start_s, start_s + duration_s)`
/// is lost.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Outage {
    /// Start of the outage, seconds since the run start.
    pub start_s: f64,
    /// Length of the outage, seconds.
    pub duration_s: f64,
}

impl Outage {
    /// Whether a message sent at `t_s` falls inside the outage (start inclusive, end exclusive).
    pub fn contains(&self, t_s: f64) -> bool {
        t_s >= self.start_s && t_s < self.start_s + self.duration_s
    }
}

/// Per-link impairment, as in a scenario file or from the CLI. All fields have defaults (no
/// impairment), so a scenario names only what it impairs; unknown fields are rejected.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ImpairmentConfig {
    /// Base one-way delay, ms.
    pub delay_ms: f64,
    /// Spread of the delay distribution, ms (see [`DelayDistribution`] for its meaning per shape).
    pub jitter_ms: f64,
    /// Correlation ρ in `[0, 1]` of successive jitter samples: `next = (1 − ρ)·fresh + ρ·previous`.
    pub correlation: f64,
    /// Shape of the jitter.
    pub distribution: DelayDistribution,
    /// Random-loss model.
    pub loss: LossModel,
    /// Probability in `[0, 1]` that a delivered message arrives twice (second copy 0–1 ms later).
    pub duplicate: f64,
    /// Extra delay for a fraction of messages (reordering).
    pub late: LateConfig,
    /// Token bucket on messages per second (burst: one second's worth); messages over the limit
    /// queue, and beyond 1 s of backlog they are dropped. `None`: unlimited.
    pub rate_limit_per_s: Option<f64>,
    /// Windows in which everything sent is lost.
    pub outages: Vec<Outage>,
    /// Offset of the camera's clock from true time, ms (what netem cannot do).
    pub clock_offset_ms: f64,
    /// Drift of the camera's clock, parts per million (positive: the camera clock runs fast).
    pub clock_drift_ppm: f64,
}

impl ImpairmentConfig {
    /// The default profile of the demo: delay 20–200 ms (uniform: `delay_ms` 110, `jitter_ms` 90),
    /// 2 % of messages 300–800 ms late, 3 % Gilbert–Elliott loss in bursts of 3 messages on
    /// average (`p_bad_to_good` 1/3, `loss_in_bad` 1, `p_good_to_bad` 1/97 so that
    /// `π_bad = (1/97)/(1/97 + 1/3) = 0.03`) and 1 % duplication.
    pub fn demo_profile() -> Self {
        Self {
            delay_ms: 110.0,
            jitter_ms: 90.0,
            distribution: DelayDistribution::Uniform,
            loss: LossModel::GilbertElliott {
                p_good_to_bad: 1.0 / 97.0,
                p_bad_to_good: 1.0 / 3.0,
                loss_in_good: 0.0,
                loss_in_bad: 1.0,
            },
            duplicate: 0.01,
            late: LateConfig {
                probability: 0.02,
                min_ms: 300.0,
                max_ms: 800.0,
            },
            ..Self::default()
        }
    }

    /// Steady-state loss probability of the configured loss model (for reports and tests); it
    /// leaves out outages and rate limiting, which depend on the traffic.
    pub fn expected_loss(&self) -> f64 {
        self.loss.steady_state_loss()
    }

    /// Checks every field's range (probabilities in `[0, 1]`, times non-negative, all finite,
    /// rate positive, `late.min_ms ≤ late.max_ms`, drift above −10⁶ ppm so the camera clock moves
    /// forward), so a scenario can be rejected when it is loaded. The error names the field.
    pub fn validate(&self) -> Result<(), ImpairmentError> {
        non_negative("delay_ms", self.delay_ms)?;
        non_negative("jitter_ms", self.jitter_ms)?;
        unit_interval("correlation", self.correlation)?;
        match self.loss {
            LossModel::None => {}
            LossModel::Bernoulli { p } => probability("loss.p", p)?,
            LossModel::GilbertElliott {
                p_good_to_bad,
                p_bad_to_good,
                loss_in_good,
                loss_in_bad,
            } => {
                probability("loss.p_good_to_bad", p_good_to_bad)?;
                probability("loss.p_bad_to_good", p_bad_to_good)?;
                probability("loss.loss_in_good", loss_in_good)?;
                probability("loss.loss_in_bad", loss_in_bad)?;
            }
        }
        probability("duplicate", self.duplicate)?;
        probability("late.probability", self.late.probability)?;
        non_negative("late.min_ms", self.late.min_ms)?;
        non_negative("late.max_ms", self.late.max_ms)?;
        if self.late.max_ms < self.late.min_ms {
            return Err(invalid(
                "late.max_ms",
                format!(
                    "must be at least late.min_ms ({}), got {}",
                    self.late.min_ms, self.late.max_ms
                ),
            ));
        }
        if let Some(rate) = self.rate_limit_per_s {
            if !(rate.is_finite() && rate > 0.0) {
                return Err(invalid(
                    "rate_limit_per_s",
                    format!("must be a positive finite rate (messages/s), got {rate}"),
                ));
            }
        }
        for (i, outage) in self.outages.iter().enumerate() {
            if !(outage.start_s.is_finite() && outage.start_s >= 0.0) {
                return Err(invalid(
                    "outages.start_s",
                    format!(
                        "must be finite and non-negative, got {} (outage {i})",
                        outage.start_s
                    ),
                ));
            }
            if !(outage.duration_s.is_finite() && outage.duration_s >= 0.0) {
                return Err(invalid(
                    "outages.duration_s",
                    format!(
                        "must be finite and non-negative, got {} (outage {i})",
                        outage.duration_s
                    ),
                ));
            }
        }
        if !self.clock_offset_ms.is_finite() {
            return Err(invalid(
                "clock_offset_ms",
                format!("must be finite, got {}", self.clock_offset_ms),
            ));
        }
        if !(self.clock_drift_ppm.is_finite() && self.clock_drift_ppm > -1e6) {
            return Err(invalid(
                "clock_drift_ppm",
                format!(
                    "must be finite and above -1e6 (the clock must move forward), got {}",
                    self.clock_drift_ppm
                ),
            ));
        }
        Ok(())
    }
}

/// An impairment configuration that cannot be used, naming the offending field.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ImpairmentError {
    /// A field is out of range or not finite.
    #[error("impairment: `{field}` {message}")]
    Invalid {
        /// The field's path in the configuration, e.g. `loss.p` or `late.max_ms`.
        field: &'static str,
        /// What is wrong with it.
        message: String,
    },
}

/// Builds an [`ImpairmentError::Invalid`].
fn invalid(field: &'static str, message: String) -> ImpairmentError {
    ImpairmentError::Invalid { field, message }
}

/// Requires `v` finite and ≥ 0.
fn non_negative(field: &'static str, v: f64) -> Result<(), ImpairmentError> {
    if v.is_finite() && v >= 0.0 {
        Ok(())
    } else {
        Err(invalid(
            field,
            format!("must be finite and non-negative, got {v}"),
        ))
    }
}

/// Requires `v` in `[0, 1]` (a probability).
fn probability(field: &'static str, v: f64) -> Result<(), ImpairmentError> {
    if (0.0..=1.0).contains(&v) {
        Ok(())
    } else {
        Err(invalid(
            field,
            format!("must be a probability in [0, 1], got {v}"),
        ))
    }
}

/// Requires `v` in `[0, 1]` (a correlation coefficient).
fn unit_interval(field: &'static str, v: f64) -> Result<(), ImpairmentError> {
    if (0.0..=1.0).contains(&v) {
        Ok(())
    } else {
        Err(invalid(field, format!("must be in [0, 1], got {v}")))
    }
}

/// What happened to one message.
#[derive(Debug, Clone, PartialEq)]
pub enum Fate {
    /// Delivered once or more; arrival delays in seconds after sending (one entry per copy, in
    /// arrival order; a duplicate gives two).
    Delivered(Vec<f64>),
    /// Lost, with the reason.
    Dropped(DropReason),
}

/// Why a message was lost.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum DropReason {
    /// The random loss model dropped it.
    Loss,
    /// It was sent during an outage.
    Outage,
    /// The rate limiter's backlog was over 1 s.
    RateLimit,
}

/// Token bucket on messages with a FIFO queue: the token level goes negative by the number of
/// messages queued, so a message's wait is the time its token takes to accrue.
#[derive(Debug, Clone)]
struct TokenBucket {
    rate_per_s: f64,
    capacity: f64,
    tokens: f64,
    last_s: f64,
}

impl TokenBucket {
    /// A full bucket holding one second's worth of tokens (at least one token).
    fn new(rate_per_s: f64) -> Self {
        let capacity = rate_per_s.max(1.0);
        Self {
            rate_per_s,
            capacity,
            tokens: capacity,
            last_s: 0.0,
        }
    }

    /// The queueing delay (s) of a message arriving at `t_s`, or `None` when the backlog would
    /// exceed [`MAX_BACKLOG_S`] (the message is dropped and uses no token). Out-of-order or
    /// non-finite times refill nothing.
    fn admit(&mut self, t_s: f64) -> Option<f64> {
        // `max` ignores NaN, so a NaN time neither refills nor moves the clock.
        let dt = (t_s - self.last_s).max(0.0);
        self.last_s = self.last_s.max(t_s);
        self.tokens = (self.tokens + self.rate_per_s * dt).min(self.capacity);
        let after = self.tokens - 1.0;
        let wait_s = (-after).max(0.0) / self.rate_per_s;
        if wait_s > MAX_BACKLOG_S + BACKLOG_EPS_S {
            return None;
        }
        self.tokens = after;
        Some(wait_s)
    }
}

/// A link's state: its configuration, the random streams, the Gilbert–Elliott state, the jitter
/// correlation memory and the token bucket. One per camera link; deterministic for its seed.
#[derive(Debug, Clone)]
pub struct Link {
    cfg: ImpairmentConfig,
    loss_rng: ChaCha8Rng,
    delay_rng: ChaCha8Rng,
    late_rng: ChaCha8Rng,
    duplicate_rng: ChaCha8Rng,
    ge_bad: bool,
    jitter_memory_s: Option<f64>,
    bucket: Option<TokenBucket>,
}

/// Stream `stream` of the ChaCha8 generator of `seed`.
fn stream_rng(seed: u64, stream: u64) -> ChaCha8Rng {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(stream);
    rng
}

impl Link {
    /// A link impaired by `cfg` whose random processes derive from `seed`. Fails, naming the
    /// field, when `cfg` is out of range (see [`ImpairmentConfig::validate`]).
    pub fn new(cfg: &ImpairmentConfig, seed: u64) -> Result<Self, ImpairmentError> {
        cfg.validate()?;
        Ok(Self {
            cfg: cfg.clone(),
            loss_rng: stream_rng(seed, STREAM_LOSS),
            delay_rng: stream_rng(seed, STREAM_DELAY),
            late_rng: stream_rng(seed, STREAM_LATE),
            duplicate_rng: stream_rng(seed, STREAM_DUPLICATE),
            ge_bad: false,
            jitter_memory_s: None,
            bucket: cfg.rate_limit_per_s.map(TokenBucket::new),
        })
    }

    /// The configuration this link applies.
    pub fn config(&self) -> &ImpairmentConfig {
        &self.cfg
    }

    /// Fate of a message sent at `t_send_s` (seconds since the run start; calls come in
    /// non-decreasing time order — an earlier time is served as if sent at the latest time seen
    /// by the rate limiter). See the module documentation for the order of decisions.
    pub fn transmit(&mut self, t_send_s: f64) -> Fate {
        // Every stream advances once per message, whatever its fate (common random numbers).
        let lost = self.draw_loss();
        let jitter_s = self.draw_jitter_s();
        let late_s = self.draw_late_s();
        let duplicate_gap_s = self.draw_duplicate_gap_s();

        if self.cfg.outages.iter().any(|o| o.contains(t_send_s)) {
            return Fate::Dropped(DropReason::Outage);
        }
        if lost {
            return Fate::Dropped(DropReason::Loss);
        }
        let queue_s = match self.bucket.as_mut() {
            Some(bucket) => match bucket.admit(t_send_s) {
                Some(wait_s) => wait_s,
                None => return Fate::Dropped(DropReason::RateLimit),
            },
            None => 0.0,
        };
        let first_s = queue_s + (self.cfg.delay_ms * 1e-3 + jitter_s).max(0.0) + late_s;
        match duplicate_gap_s {
            Some(gap_s) => Fate::Delivered(vec![first_s, first_s + gap_s]),
            None => Fate::Delivered(vec![first_s]),
        }
    }

    /// The camera's clock reading at true time `t_s` (offset + drift), in seconds:
    /// `t_s·(1 + drift_ppm·10⁻⁶) + offset_ms·10⁻³`, so at the run start the clocks differ by the
    /// offset alone.
    pub fn camera_clock(&self, t_s: f64) -> f64 {
        t_s * (1.0 + self.cfg.clock_drift_ppm * 1e-6) + self.cfg.clock_offset_ms * 1e-3
    }

    /// Advances the loss model by one message and says whether that message is lost.
    fn draw_loss(&mut self) -> bool {
        match self.cfg.loss {
            LossModel::None => false,
            LossModel::Bernoulli { p } => self.loss_rng.random::<f64>() < p,
            LossModel::GilbertElliott {
                p_good_to_bad,
                p_bad_to_good,
                loss_in_good,
                loss_in_bad,
            } => {
                let u_move: f64 = self.loss_rng.random();
                let u_loss: f64 = self.loss_rng.random();
                self.ge_bad = if self.ge_bad {
                    u_move >= p_bad_to_good
                } else {
                    u_move < p_good_to_bad
                };
                u_loss
                    < if self.ge_bad {
                        loss_in_bad
                    } else {
                        loss_in_good
                    }
            }
        }
    }

    /// The next correlated jitter sample, in seconds (not yet added to the base delay).
    fn draw_jitter_s(&mut self) -> f64 {
        let jitter_s = self.cfg.jitter_ms * 1e-3;
        let fresh = match self.cfg.distribution {
            DelayDistribution::Constant => 0.0,
            DelayDistribution::Uniform => jitter_s * (2.0 * self.delay_rng.random::<f64>() - 1.0),
            DelayDistribution::Normal => {
                let z: f64 = self.delay_rng.sample(StandardNormal);
                jitter_s * z
            }
            DelayDistribution::Pareto => {
                // Inverse transform with u in (0, 1]: x = scale·u^(−1/α) ≥ scale, mean α/(α−1)·scale.
                let u = 1.0 - self.delay_rng.random::<f64>();
                let x = u.powf(-1.0 / PARETO_SHAPE);
                jitter_s * (x - PARETO_SHAPE / (PARETO_SHAPE - 1.0))
            }
        };
        let rho = self.cfg.correlation;
        let sample = match self.jitter_memory_s {
            Some(previous) => (1.0 - rho) * fresh + rho * previous,
            None => fresh,
        };
        self.jitter_memory_s = Some(sample);
        sample
    }

    /// The extra delay of a late message (s), or 0 for a message on time.
    fn draw_late_s(&mut self) -> f64 {
        let u: f64 = self.late_rng.random();
        let v: f64 = self.late_rng.random();
        let late = &self.cfg.late;
        if u < late.probability {
            (late.min_ms + v * (late.max_ms - late.min_ms)) * 1e-3
        } else {
            0.0
        }
    }

    /// The gap (s) after the first copy at which a duplicate arrives, or `None` for no duplicate.
    fn draw_duplicate_gap_s(&mut self) -> Option<f64> {
        let u: f64 = self.duplicate_rng.random();
        let v: f64 = self.duplicate_rng.random();
        (u < self.cfg.duplicate).then_some(v * DUPLICATE_GAP_MAX_S)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Sends `n` messages `dt_s` apart and returns their fates.
    fn run(cfg: &ImpairmentConfig, seed: u64, n: usize, dt_s: f64) -> Vec<Fate> {
        let mut link = Link::new(cfg, seed).unwrap();
        (0..n).map(|i| link.transmit(i as f64 * dt_s)).collect()
    }

    fn lost(f: &Fate) -> bool {
        matches!(f, Fate::Dropped(_))
    }

    fn first_delay(f: &Fate) -> Option<f64> {
        match f {
            Fate::Delivered(d) => Some(d[0]),
            Fate::Dropped(_) => None,
        }
    }

    fn mean(xs: &[f64]) -> f64 {
        xs.iter().sum::<f64>() / xs.len() as f64
    }

    fn std_dev(xs: &[f64]) -> f64 {
        let m = mean(xs);
        (xs.iter().map(|x| (x - m).powi(2)).sum::<f64>() / xs.len() as f64).sqrt()
    }

    fn lag1_correlation(xs: &[f64]) -> f64 {
        let m = mean(xs);
        let var: f64 = xs.iter().map(|x| (x - m).powi(2)).sum();
        let cov: f64 = xs.windows(2).map(|w| (w[0] - m) * (w[1] - m)).sum();
        cov / var
    }

    fn rel_err(measured: f64, expected: f64) -> f64 {
        (measured - expected).abs() / expected
    }

    #[test]
    fn no_impairment_by_default() {
        let cfg = ImpairmentConfig::default();
        assert_eq!(cfg.expected_loss(), 0.0);
        for f in run(&cfg, 1, 1000, 0.01) {
            assert_eq!(f, Fate::Delivered(vec![0.0]));
        }
        let link = Link::new(&cfg, 1).unwrap();
        assert_eq!(link.camera_clock(12.5), 12.5);
    }

    #[test]
    fn bernoulli_loss_rate() {
        let cfg = ImpairmentConfig {
            loss: LossModel::Bernoulli { p: 0.1 },
            ..Default::default()
        };
        let fates = run(&cfg, 7, 200_000, 0.001);
        assert!(fates
            .iter()
            .all(|f| matches!(f, Fate::Delivered(_) | Fate::Dropped(DropReason::Loss))));
        let rate = fates.iter().filter(|f| lost(f)).count() as f64 / fates.len() as f64;
        assert_eq!(cfg.expected_loss(), 0.1);
        assert!(rel_err(rate, 0.1) < 0.05, "loss rate {rate}");
    }

    #[test]
    fn gilbert_elliott_steady_state_and_bursts() {
        let cfg = ImpairmentConfig::demo_profile();
        assert!((cfg.expected_loss() - 0.03).abs() < 1e-12);
        let mut link = Link::new(&cfg, 11).unwrap();
        let n = 1_000_000;
        let (mut losses, mut bursts, mut prev) = (0usize, 0usize, false);
        for i in 0..n {
            let l = lost(&link.transmit(i as f64 * 0.001));
            losses += usize::from(l);
            bursts += usize::from(l && !prev);
            prev = l;
        }
        let rate = losses as f64 / n as f64;
        assert!(
            rel_err(rate, cfg.expected_loss()) < 0.05,
            "loss rate {rate}"
        );
        // With loss_in_bad = 1 and loss_in_good = 0 a burst is a stay in the bad state:
        // geometric with mean 1 / p_bad_to_good = 3.
        let burst = losses as f64 / bursts as f64;
        assert!(rel_err(burst, 3.0) < 0.05, "mean burst {burst}");

        // A leaky good state and a not-quite-dead bad state.
        let cfg = ImpairmentConfig {
            loss: LossModel::GilbertElliott {
                p_good_to_bad: 0.05,
                p_bad_to_good: 0.2,
                loss_in_good: 0.01,
                loss_in_bad: 0.6,
            },
            ..Default::default()
        };
        let expected = 0.8 * 0.01 + 0.2 * 0.6;
        assert!((cfg.expected_loss() - expected).abs() < 1e-12);
        let fates = run(&cfg, 12, 400_000, 0.001);
        let rate = fates.iter().filter(|f| lost(f)).count() as f64 / fates.len() as f64;
        assert!(rel_err(rate, expected) < 0.05, "loss rate {rate}");
    }

    #[test]
    fn duplication_rate_and_gap() {
        let cfg = ImpairmentConfig {
            delay_ms: 5.0,
            duplicate: 0.01,
            ..Default::default()
        };
        let fates = run(&cfg, 3, 200_000, 0.001);
        let mut dups = 0usize;
        for f in &fates {
            match f {
                Fate::Delivered(d) if d.len() == 2 => {
                    dups += 1;
                    let gap = d[1] - d[0];
                    assert!((0.0..DUPLICATE_GAP_MAX_S).contains(&gap), "gap {gap}");
                }
                Fate::Delivered(d) => assert_eq!(d.len(), 1),
                Fate::Dropped(_) => panic!("nothing should be dropped"),
            }
        }
        let rate = dups as f64 / fates.len() as f64;
        assert!(rel_err(rate, 0.01) < 0.1, "duplicate rate {rate}");
    }

    #[test]
    fn demo_profile_uniform_delay_and_late_fraction() {
        let cfg = ImpairmentConfig::demo_profile();
        let fates = run(&cfg, 5, 200_000, 0.01);
        let delays: Vec<f64> = fates.iter().filter_map(first_delay).collect();
        // On-time messages: 20–200 ms; late ones: 20–200 ms + 300–800 ms = 320–1000 ms.
        let (on_time, late): (Vec<f64>, Vec<f64>) = delays.iter().partition(|&&d| d <= 0.2);
        for &d in &on_time {
            assert!((0.020..=0.200).contains(&d), "on-time delay {d}");
        }
        for &d in &late {
            assert!((0.320..=1.000).contains(&d), "late delay {d}");
        }
        let m = mean(&on_time);
        assert!((m - 0.110).abs() < 0.001, "mean delay {m}");
        let lo = on_time.iter().cloned().fold(f64::INFINITY, f64::min);
        let hi = on_time.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
        assert!(lo < 0.021 && hi > 0.199, "range {lo}..{hi}");
        // Uniform: σ = 180 ms / √12.
        let s = std_dev(&on_time);
        assert!(rel_err(s, 0.180 / 12f64.sqrt()) < 0.02, "std {s}");
        let late_fraction = late.len() as f64 / delays.len() as f64;
        assert!(rel_err(late_fraction, 0.02) < 0.1, "late {late_fraction}");
    }

    #[test]
    fn late_fraction_and_extra_delay() {
        let cfg = ImpairmentConfig {
            delay_ms: 10.0,
            distribution: DelayDistribution::Constant,
            jitter_ms: 50.0, // ignored by `constant`
            late: LateConfig {
                probability: 0.2,
                min_ms: 50.0,
                max_ms: 100.0,
            },
            ..Default::default()
        };
        let delays: Vec<f64> = run(&cfg, 9, 100_000, 0.01)
            .iter()
            .filter_map(first_delay)
            .collect();
        let late: Vec<f64> = delays.iter().cloned().filter(|&d| d > 0.010).collect();
        assert!(delays
            .iter()
            .all(|&d| d == 0.010 || (0.060..=0.110).contains(&d)));
        let fraction = late.len() as f64 / delays.len() as f64;
        assert!(rel_err(fraction, 0.2) < 0.05, "late fraction {fraction}");
        assert!((mean(&late) - 0.085).abs() < 0.001);
    }

    #[test]
    fn correlation_makes_successive_delays_correlated() {
        let base = ImpairmentConfig {
            delay_ms: 100.0,
            jitter_ms: 10.0,
            distribution: DelayDistribution::Normal,
            ..Default::default()
        };
        let series = |rho: f64| -> Vec<f64> {
            let cfg = ImpairmentConfig {
                correlation: rho,
                ..base.clone()
            };
            run(&cfg, 21, 100_000, 0.01)
                .iter()
                .filter_map(first_delay)
                .collect()
        };
        let uncorrelated = series(0.0);
        let r0 = lag1_correlation(&uncorrelated);
        assert!(r0.abs() < 0.02, "rho 0 gives lag-1 {r0}");
        assert!((mean(&uncorrelated) - 0.100).abs() < 0.0002);
        assert!(rel_err(std_dev(&uncorrelated), 0.010) < 0.02);
        for rho in [0.5, 0.9] {
            let xs = series(rho);
            let r = lag1_correlation(&xs);
            // An AR(1) process x = (1 − ρ)·f + ρ·x' has lag-1 correlation ρ.
            assert!((r - rho).abs() < 0.03, "rho {rho} gives lag-1 {r}");
            // ...and stationary spread σ·√((1 − ρ)/(1 + ρ)).
            let s = std_dev(&xs);
            let expected = 0.010 * ((1.0 - rho) / (1.0 + rho)).sqrt();
            assert!(rel_err(s, expected) < 0.05, "rho {rho} std {s}");
        }
    }

    #[test]
    fn pareto_jitter_is_zero_mean_and_right_skewed() {
        let cfg = ImpairmentConfig {
            delay_ms: 100.0,
            jitter_ms: 10.0,
            distribution: DelayDistribution::Pareto,
            ..Default::default()
        };
        let delays: Vec<f64> = run(&cfg, 4, 200_000, 0.01)
            .iter()
            .filter_map(first_delay)
            .collect();
        let lo = delays.iter().cloned().fold(f64::INFINITY, f64::min);
        let hi = delays.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
        assert!((0.095 - 1e-12..0.0955).contains(&lo), "min {lo}");
        assert!(hi > 0.150, "max {hi}");
        let m = mean(&delays);
        assert!((m - 0.100).abs() < 0.0003, "mean {m}");
        let median = {
            let mut s = delays.clone();
            s.sort_by(f64::total_cmp);
            s[s.len() / 2]
        };
        assert!(median < m, "median {median} mean {m}");
    }

    #[test]
    fn delay_is_clamped_at_zero() {
        let cfg = ImpairmentConfig {
            delay_ms: 0.0,
            jitter_ms: 10.0,
            distribution: DelayDistribution::Uniform,
            ..Default::default()
        };
        let delays: Vec<f64> = run(&cfg, 2, 20_000, 0.01)
            .iter()
            .filter_map(first_delay)
            .collect();
        assert!(delays.iter().all(|&d| (0.0..0.010).contains(&d)));
        let zeros = delays.iter().filter(|&&d| d == 0.0).count() as f64 / delays.len() as f64;
        assert!((zeros - 0.5).abs() < 0.02, "zero fraction {zeros}");
    }

    #[test]
    fn outage_drops_exactly_the_messages_inside_it() {
        let outage = Outage {
            start_s: 2.0,
            duration_s: 1.5,
        };
        let cfg = ImpairmentConfig {
            delay_ms: 20.0,
            jitter_ms: 5.0,
            outages: vec![
                outage,
                Outage {
                    start_s: 7.0,
                    duration_s: 0.0,
                },
            ],
            ..Default::default()
        };
        let mut link = Link::new(&cfg, 8).unwrap();
        let mut dropped = 0;
        for i in 0..1000 {
            let t = i as f64 / 100.0;
            let fate = link.transmit(t);
            if (2.0..3.5).contains(&t) {
                assert_eq!(fate, Fate::Dropped(DropReason::Outage), "t = {t}");
                dropped += 1;
            } else {
                assert!(matches!(fate, Fate::Delivered(_)), "t = {t}: {fate:?}");
            }
        }
        assert_eq!(dropped, 150);
        // Outages come before loss: with everything lost, the outage still names the reason.
        let cfg = ImpairmentConfig {
            loss: LossModel::Bernoulli { p: 1.0 },
            outages: vec![outage],
            ..Default::default()
        };
        let mut link = Link::new(&cfg, 8).unwrap();
        assert_eq!(link.transmit(1.0), Fate::Dropped(DropReason::Loss));
        assert_eq!(link.transmit(2.5), Fate::Dropped(DropReason::Outage));
    }

    #[test]
    fn rate_limit_at_twice_the_limit() {
        let rate = 100.0;
        let cfg = ImpairmentConfig {
            rate_limit_per_s: Some(rate),
            ..Default::default()
        };
        let mut link = Link::new(&cfg, 1).unwrap();
        // 200 messages/s for 30 s.
        let sent: Vec<(f64, Fate)> = (0..6000)
            .map(|i| {
                let t = i as f64 / 200.0;
                (t, link.transmit(t))
            })
            .collect();
        for (_, f) in &sent {
            match f {
                Fate::Delivered(d) => assert!(d[0] <= MAX_BACKLOG_S + 1e-6, "wait {}", d[0]),
                Fate::Dropped(r) => assert_eq!(*r, DropReason::RateLimit),
            }
        }
        // The first second's worth goes through the full bucket without waiting.
        assert!(sent[..150]
            .iter()
            .all(|(_, f)| matches!(f, Fate::Delivered(d) if d[0] == 0.0)));
        // Once the queue is full (after ~3 s): half dropped, the other half about 1 s late.
        let steady: Vec<&Fate> = sent
            .iter()
            .filter(|(t, _)| *t >= 5.0)
            .map(|(_, f)| f)
            .collect();
        let drop_fraction = steady.iter().filter(|f| lost(f)).count() as f64 / steady.len() as f64;
        assert!(
            (drop_fraction - 0.5).abs() < 0.01,
            "dropped {drop_fraction}"
        );
        let waits: Vec<f64> = steady.iter().filter_map(|f| first_delay(f)).collect();
        assert!(waits.iter().all(|&w| w > 0.98), "steady waits near 1 s");
        // Delivered throughput equals the limit: departures t + wait are 1 / rate apart.
        let mut departures: Vec<f64> = sent
            .iter()
            .filter_map(|(t, f)| first_delay(f).map(|w| t + w))
            .filter(|&d| d >= 5.0)
            .collect();
        departures.sort_by(f64::total_cmp);
        let span = departures[departures.len() - 1] - departures[0];
        let throughput = (departures.len() - 1) as f64 / span;
        assert!(rel_err(throughput, rate) < 0.01, "throughput {throughput}");

        // Under the limit nothing waits or drops.
        let fates = run(&cfg, 1, 2000, 1.0 / 50.0);
        assert!(fates.iter().all(|f| *f == Fate::Delivered(vec![0.0])));
    }

    #[test]
    fn rate_limit_below_one_message_per_second() {
        let cfg = ImpairmentConfig {
            rate_limit_per_s: Some(0.5),
            ..Default::default()
        };
        let mut link = Link::new(&cfg, 1).unwrap();
        // The bucket still holds one message; the next one would wait 2 s > 1 s.
        assert_eq!(link.transmit(0.0), Fate::Delivered(vec![0.0]));
        assert_eq!(link.transmit(0.1), Fate::Dropped(DropReason::RateLimit));
        // After 1.5 s the token is 3/4 back: a wait of 0.5 s.
        match link.transmit(1.5) {
            Fate::Delivered(d) => assert!((d[0] - 0.5).abs() < 1e-9, "{d:?}"),
            f => panic!("{f:?}"),
        }
    }

    #[test]
    fn determinism() {
        let mut cfg = ImpairmentConfig::demo_profile();
        cfg.rate_limit_per_s = Some(80.0);
        cfg.correlation = 0.3;
        let a = run(&cfg, 42, 10_000, 0.01);
        let b = run(&cfg, 42, 10_000, 0.01);
        let c = run(&cfg, 43, 10_000, 0.01);
        assert_eq!(a, b);
        assert_ne!(a, c);
        // Common random numbers: removing loss leaves the survivors' delays unchanged.
        let mut no_loss = cfg.clone();
        no_loss.loss = LossModel::None;
        no_loss.rate_limit_per_s = None;
        let mut lossy = no_loss.clone();
        lossy.loss = LossModel::Bernoulli { p: 0.3 };
        let clean = run(&no_loss, 42, 5_000, 0.01);
        let dirty = run(&lossy, 42, 5_000, 0.01);
        for (c, d) in clean.iter().zip(&dirty) {
            if let Fate::Delivered(_) = d {
                assert_eq!(c, d);
            }
        }
    }

    #[test]
    fn invalid_configs_name_the_field() {
        type Mutate = fn(&mut ImpairmentConfig);
        let ge = |c: &mut ImpairmentConfig| {
            c.loss = LossModel::GilbertElliott {
                p_good_to_bad: 0.1,
                p_bad_to_good: 0.1,
                loss_in_good: 0.0,
                loss_in_bad: 1.0,
            }
        };
        let cases: Vec<(&str, Mutate)> = vec![
            ("delay_ms", |c| c.delay_ms = -1.0),
            ("delay_ms", |c| c.delay_ms = f64::INFINITY),
            ("jitter_ms", |c| c.jitter_ms = f64::NAN),
            ("correlation", |c| c.correlation = 1.5),
            ("loss.p", |c| c.loss = LossModel::Bernoulli { p: 1.2 }),
            ("loss.p", |c| c.loss = LossModel::Bernoulli { p: f64::NAN }),
            ("loss.p_good_to_bad", |c| {
                c.loss = LossModel::GilbertElliott {
                    p_good_to_bad: -0.1,
                    p_bad_to_good: 0.1,
                    loss_in_good: 0.0,
                    loss_in_bad: 1.0,
                }
            }),
            ("loss.p_bad_to_good", |c| {
                c.loss = LossModel::GilbertElliott {
                    p_good_to_bad: 0.1,
                    p_bad_to_good: 1.1,
                    loss_in_good: 0.0,
                    loss_in_bad: 1.0,
                }
            }),
            ("loss.loss_in_good", |c| {
                c.loss = LossModel::GilbertElliott {
                    p_good_to_bad: 0.1,
                    p_bad_to_good: 0.1,
                    loss_in_good: -0.5,
                    loss_in_bad: 1.0,
                }
            }),
            ("loss.loss_in_bad", |c| {
                c.loss = LossModel::GilbertElliott {
                    p_good_to_bad: 0.1,
                    p_bad_to_good: 0.1,
                    loss_in_good: 0.0,
                    loss_in_bad: 2.0,
                }
            }),
            ("duplicate", |c| c.duplicate = -0.01),
            ("late.probability", |c| c.late.probability = 2.0),
            ("late.min_ms", |c| c.late.min_ms = -1.0),
            ("late.max_ms", |c| {
                c.late = LateConfig {
                    probability: 0.1,
                    min_ms: 10.0,
                    max_ms: 5.0,
                }
            }),
            ("rate_limit_per_s", |c| c.rate_limit_per_s = Some(0.0)),
            ("rate_limit_per_s", |c| c.rate_limit_per_s = Some(f64::NAN)),
            ("outages.start_s", |c| {
                c.outages = vec![Outage {
                    start_s: -1.0,
                    duration_s: 1.0,
                }]
            }),
            ("outages.duration_s", |c| {
                c.outages = vec![
                    Outage {
                        start_s: 1.0,
                        duration_s: 1.0,
                    },
                    Outage {
                        start_s: 5.0,
                        duration_s: f64::INFINITY,
                    },
                ]
            }),
            ("clock_offset_ms", |c| c.clock_offset_ms = f64::NEG_INFINITY),
            ("clock_drift_ppm", |c| c.clock_drift_ppm = -2e6),
        ];
        for (expected, mutate) in cases {
            let mut cfg = ImpairmentConfig::demo_profile();
            mutate(&mut cfg);
            let err = Link::new(&cfg, 0).err().unwrap();
            let ImpairmentError::Invalid { field, .. } = &err;
            assert_eq!(*field, expected, "{err}");
            assert!(
                err.to_string()
                    .starts_with(&format!("impairment: `{expected}` ")),
                "{err}"
            );
        }
        // Edges are valid.
        let mut cfg = ImpairmentConfig::demo_profile();
        ge(&mut cfg);
        cfg.correlation = 1.0;
        cfg.duplicate = 1.0;
        cfg.clock_offset_ms = -500.0;
        cfg.clock_drift_ppm = -100.0;
        cfg.late.min_ms = cfg.late.max_ms;
        assert!(Link::new(&cfg, 0).is_ok());
    }

    #[test]
    fn camera_clock_offset_and_drift() {
        let cfg = ImpairmentConfig {
            clock_offset_ms: 50.0,
            clock_drift_ppm: 100.0,
            ..Default::default()
        };
        let link = Link::new(&cfg, 0).unwrap();
        assert!((link.camera_clock(0.0) - 0.05).abs() < 1e-12);
        assert!((link.camera_clock(1000.0) - (1000.1 + 0.05)).abs() < 1e-9);
        let cfg = ImpairmentConfig {
            clock_offset_ms: -20.0,
            clock_drift_ppm: -50.0,
            ..Default::default()
        };
        let link = Link::new(&cfg, 0).unwrap();
        assert!((link.camera_clock(100.0) - (100.0 - 0.005 - 0.02)).abs() < 1e-9);
    }

    #[test]
    fn scenario_file_syntax() {
        let cfg: ImpairmentConfig = toml::from_str(
            r#"
            delay_ms = 50
            jitter_ms = 10.0
            correlation = 0.25
            distribution = "normal"
            duplicate = 0.01
            rate_limit_per_s = 30
            clock_offset_ms = -12.5
            clock_drift_ppm = 40
            [loss]
            model = "gilbert_elliott"
            p_good_to_bad = 0.01
            p_bad_to_good = 0.3
            [late]
            probability = 0.02
            min_ms = 300
            max_ms = 800
            [[outages]]
            start_s = 5.0
            duration_s = 2.0
            "#,
        )
        .unwrap();
        assert_eq!(cfg.delay_ms, 50.0);
        assert_eq!(cfg.distribution, DelayDistribution::Normal);
        assert_eq!(
            cfg.loss,
            LossModel::GilbertElliott {
                p_good_to_bad: 0.01,
                p_bad_to_good: 0.3,
                loss_in_good: 0.0,
                loss_in_bad: 1.0,
            }
        );
        assert_eq!(cfg.rate_limit_per_s, Some(30.0));
        assert_eq!(cfg.outages.len(), 1);
        assert!(cfg.validate().is_ok());

        let empty: ImpairmentConfig = toml::from_str("").unwrap();
        assert_eq!(empty, ImpairmentConfig::default());
        let bern: ImpairmentConfig =
            toml::from_str("loss = { model = \"bernoulli\", p = 0.05 }").unwrap();
        assert_eq!(bern.loss, LossModel::Bernoulli { p: 0.05 });
        let none: ImpairmentConfig = toml::from_str("loss = { model = \"none\" }").unwrap();
        assert_eq!(none.loss, LossModel::None);

        for bad in [
            "delay = 5",
            "loss = { model = \"bernoulli\", p = 0.1, q = 0.2 }",
            "loss = { model = \"burst\" }",
            "distribution = \"lognormal\"",
            "late = { probability = 0.1, extra_ms = 5 }",
            "outages = [{ start_s = 1.0 }]",
        ] {
            assert!(toml::from_str::<ImpairmentConfig>(bad).is_err(), "{bad}");
        }

        let demo = ImpairmentConfig::demo_profile();
        let text = toml::to_string(&demo).unwrap();
        let back: ImpairmentConfig = toml::from_str(&text).unwrap();
        assert_eq!(back, demo);
    }
}
