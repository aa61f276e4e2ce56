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

mod clock;
pub use clock::ClockStep;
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
    /// Steps of the camera's clock.
    pub clock_steps: Vec<ClockStep>,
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
        in_unit_interval("correlation", self.correlation, "")?;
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
        for (i, st) in self.clock_steps.iter().enumerate() {
            let finite = st.start_s.is_finite()
                && st.step_ms.is_finite()
                && st.duration_s.is_none_or(|d| d.is_finite() && d >= 0.0);
            if !finite || st.start_s < 0.0 {
                return Err(invalid(
                    "clock_steps",
                    format!("step {i}: start_s and duration_s must be ≥ 0 and every value finite"),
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

/// Requires `v` in `[0, 1]`; `what` names the kind of value in the error.
fn in_unit_interval(field: &'static str, v: f64, what: &str) -> Result<(), ImpairmentError> {
    if (0.0..=1.0).contains(&v) {
        Ok(())
    } else {
        Err(invalid(field, format!("must be {what}in [0, 1], got {v}")))
    }
}

/// Requires `v` in `[0, 1]` (a probability).
fn probability(field: &'static str, v: f64) -> Result<(), ImpairmentError> {
    in_unit_interval(field, v, "a probability ")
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
    /// offset alone; plus any [`ClockStep`] in force.
    pub fn camera_clock(&self, t_s: f64) -> f64 {
        let steps: f64 = self.cfg.clock_steps.iter().map(|s| s.at(t_s)).sum();
        t_s * (1.0 + self.cfg.clock_drift_ppm * 1e-6) + self.cfg.clock_offset_ms * 1e-3 + steps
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
mod tests;
