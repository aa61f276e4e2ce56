//! Out-of-order fusion by roll-back and replay.
//!
//! Observations are applied as soon as they arrive when they are the newest. A bounded
//! history (default 2 s of capture time) keeps every applied observation and periodic
//! checkpoints of the whole tracker (attitude, drag and bias states included). An observation
//! older than the newest applied one rolls the tracker back to the checkpoint before it and
//! replays everything after it in capture order, so the result equals — bit for bit — the
//! tracker run on the same observations sorted by capture time. Older than the horizon: dropped
//! and counted. The same `(capture time, camera, seq)` twice: dropped and counted.

use crate::estimator::Estimator;
use crate::filter::{StepError, StepOutcome, StepReport};
use crate::multi::{MultiStep, MultiTracker};
use protocol::{CameraId, CaptureTime, Observation, TrackEstimate};
use std::collections::{BTreeMap, VecDeque};

/// What the roll-back history needs of a tracker: the single-target [`Estimator`] or the
/// multi-target [`MultiTracker`].
pub trait Rewindable: Clone {
    /// One observation's result.
    type Report: Clone + std::fmt::Debug + PartialEq;
    /// What the tracker publishes after an observation.
    type Published: Clone;
    /// Processes one observation in capture order.
    fn process(&mut self, obs: &Observation) -> Result<Self::Report, StepError>;
    /// Time of the last processed observation.
    fn time(&self) -> Option<CaptureTime>;
    /// What to publish now, if anything.
    fn published(&self) -> Option<Self::Published>;
    /// The accounting bucket of a result.
    fn bucket(result: &Result<Self::Report, StepError>) -> Bucket;
    /// Memory one checkpoint (a clone) takes, roughly (bytes).
    fn checkpoint_bytes(&self) -> usize;
}

impl Rewindable for Estimator {
    type Report = StepReport;
    type Published = TrackEstimate;
    fn process(&mut self, obs: &Observation) -> Result<StepReport, StepError> {
        Estimator::process(self, obs)
    }
    fn time(&self) -> Option<CaptureTime> {
        Estimator::time(self)
    }
    fn published(&self) -> Option<TrackEstimate> {
        self.estimate()
    }
    fn bucket(result: &Result<StepReport, StepError>) -> Bucket {
        Bucket::of(result)
    }
    fn checkpoint_bytes(&self) -> usize {
        let n = self.state().len();
        // A shared-camera bank adds each model's target mean and covariance, and the
        // cross-covariance they share.
        let bank = self
            .bank_models()
            .map_or(0, |m| m * (9 + 81) + 9 * n.saturating_sub(9));
        (self.model_count() * (n * n + 4 * n) + bank) * std::mem::size_of::<f64>() + 4096
    }
}

impl Rewindable for MultiTracker {
    type Report = MultiStep;
    /// Every confirmed track's `(ID, estimate)` (empty while none is).
    type Published = Vec<(u32, TrackEstimate)>;
    fn process(&mut self, obs: &Observation) -> Result<MultiStep, StepError> {
        MultiTracker::process(self, obs)
    }
    fn time(&self) -> Option<CaptureTime> {
        MultiTracker::time(self)
    }
    fn published(&self) -> Option<Self::Published> {
        Some(self.estimates())
    }
    /// A processed frame entered the timeline (the tracks gate its detections one by one, so
    /// there is no frame-wide gate decision); a refused one is invalid.
    fn bucket(result: &Result<MultiStep, StepError>) -> Bucket {
        match result {
            Ok(_) => Bucket::Fused,
            Err(_) => Bucket::Invalid,
        }
    }
    fn checkpoint_bytes(&self) -> usize {
        let per_track: usize = self
            .tracks()
            .iter()
            .map(|t| {
                let n = t.tracker().state().len();
                (n * n + 4 * n) * std::mem::size_of::<f64>() + 1024
            })
            .sum();
        per_track + 4096
    }
}

type Key = (i64, CameraId, u64);

/// Memory the checkpoints of one history may take (bytes). A 3-camera filter stays far below
/// it (a checkpoint every `checkpoint_every` observations); a filter of a hundred cameras
/// (a 2 MB covariance) spaces its checkpoints out instead of holding gigabytes.
pub const CHECKPOINT_BUDGET_BYTES: usize = 128 << 20;

mod batch;

fn key(o: &Observation) -> Key {
    (o.t_capture.ns(), o.camera.clone(), o.seq.0)
}

/// What happened to one observation offered to the history.
#[derive(Debug, Clone, PartialEq)]
pub enum Ingest<R = StepReport> {
    /// Applied at the end of the timeline.
    Applied(Result<R, StepError>),
    /// Inserted into the past: the tracker was rolled back and `replayed` observations
    /// (this one included) were applied again.
    Replayed {
        /// Observations re-applied.
        replayed: usize,
        /// The inserted observation's own result.
        result: Result<R, StepError>,
    },
    /// Older than the horizon (or than the oldest checkpoint): dropped.
    TooLate,
    /// Already applied: dropped.
    Duplicate,
}

/// Final bucket of an observation, for the accounting identity
/// `received = fused + gated + too_late + duplicate + invalid`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Bucket {
    /// Entered the filter's timeline (fused, soft-fused, empty frame, or track start).
    Fused,
    /// Rejected by the hard gate.
    Gated,
    /// Refused by the filter (invalid, out of range).
    Invalid,
}

impl Bucket {
    /// The bucket of a tracker result.
    pub fn of(result: &Result<StepReport, StepError>) -> Bucket {
        match result {
            Ok(r) => match r.outcome {
                StepOutcome::Rejected { .. } => Bucket::Gated,
                _ => Bucket::Fused,
            },
            Err(_) => Bucket::Invalid,
        }
    }
}

/// Counters of the history, final once an observation leaves the window.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct HistoryCounters {
    /// Roll-backs performed.
    pub rollbacks: u64,
    /// Observations re-applied by roll-backs.
    pub replayed: u64,
    /// Dropped as older than the horizon.
    pub too_late: u64,
    /// Dropped as duplicates.
    pub duplicates: u64,
}

struct Entry<P> {
    key: Key,
    obs: Observation,
    bucket: Bucket,
    /// What was published right after this observation, as of its latest (re)application.
    estimate: Option<P>,
}

/// The roll-back history around a tracker (the single-target [`Estimator`] by default).
pub struct History<T: Rewindable = Estimator> {
    horizon_ns: i64,
    checkpoint_every: usize,
    checkpoint_budget: usize,
    /// Whether each entry keeps what was published after it (for [`History::take_finalized`]).
    keep_estimates: bool,
    tracker: T,
    /// Applied observations in capture order; `entries[i]` has absolute index `base + i`.
    entries: VecDeque<Entry<T::Published>>,
    base: u64,
    /// `(absolute index, tracker before applying that entry)`, ascending.
    checkpoints: VecDeque<(u64, T)>,
    counters: HistoryCounters,
    /// Final estimates of entries that left the window, not yet taken.
    finalized: Vec<T::Published>,
    /// Buckets of entries that left the window, per camera.
    committed: BTreeMap<CameraId, [u64; 3]>,
}

impl<P> Entry<P> {
    /// An entry not applied yet (its bucket and estimate come with its application).
    fn unapplied(key: Key, obs: Observation) -> Self {
        Self {
            key,
            obs,
            bucket: Bucket::Fused,
            estimate: None,
        }
    }
}

fn bucket_index(b: Bucket) -> usize {
    match b {
        Bucket::Fused => 0,
        Bucket::Gated => 1,
        Bucket::Invalid => 2,
    }
}

impl History<Estimator> {
    /// A history of `horizon_s` seconds of capture time around `tracker`, with a checkpoint
    /// every `checkpoint_every` observations.
    pub fn new(tracker: impl Into<Estimator>, horizon_s: f64, checkpoint_every: usize) -> Self {
        Self::around(tracker.into(), horizon_s, checkpoint_every)
    }

    /// Continues from `tracker` (a restored snapshot): the window and its checkpoints are
    /// emptied, the counters kept.
    pub fn restart_from(&mut self, tracker: impl Into<Estimator>) {
        self.restart_with(tracker.into());
    }
}

impl<T: Rewindable> History<T> {
    /// [`History::new`] around any [`Rewindable`] tracker (the multi-target one).
    pub fn around(tracker: T, horizon_s: f64, checkpoint_every: usize) -> Self {
        Self {
            horizon_ns: (horizon_s.max(0.0) * 1e9) as i64,
            checkpoint_every: checkpoint_every.max(1),
            checkpoint_budget: CHECKPOINT_BUDGET_BYTES,
            keep_estimates: true,
            checkpoints: VecDeque::from([(0, tracker.clone())]),
            tracker,
            entries: VecDeque::new(),
            base: 0,
            counters: HistoryCounters::default(),
            committed: BTreeMap::new(),
            finalized: Vec::new(),
        }
    }

    /// [`History::restart_from`] for any [`Rewindable`] tracker.
    pub fn restart_with(&mut self, tracker: T) {
        for e in self.entries.drain(..) {
            self.committed.entry(e.key.1).or_insert([0; 3])[bucket_index(e.bucket)] += 1;
            self.finalized.extend(e.estimate);
        }
        self.base = 0;
        self.checkpoints = VecDeque::from([(0, tracker.clone())]);
        self.tracker = tracker;
    }

    /// Checkpoints the budget allows for the current state size.
    fn max_checkpoints(&self) -> usize {
        let bytes = self.tracker.checkpoint_bytes().max(1);
        (self.checkpoint_budget / bytes).max(4)
    }

    /// Keeps no estimates: [`History::take_finalized`] and [`History::take_all_estimates`]
    /// give nothing, and nothing is computed for them (the live multi-target tracker, whose
    /// lists are published as they are made, skips every track's τ-ahead prediction per
    /// replayed frame).
    pub fn without_estimates(mut self) -> Self {
        self.keep_estimates = false;
        self
    }

    /// What is kept as published after an entry.
    fn published(&self) -> Option<T::Published> {
        self.keep_estimates
            .then(|| self.tracker.published())
            .flatten()
    }

    /// Replaces the checkpoint memory budget ([`CHECKPOINT_BUDGET_BYTES`] by default).
    pub fn set_checkpoint_budget(&mut self, bytes: usize) {
        self.checkpoint_budget = bytes;
    }

    /// Observations between checkpoints: the configured spacing, or wider when the window
    /// holds more observations than the budget has checkpoints for.
    fn spacing(&self) -> u64 {
        self.checkpoint_every
            .max(self.entries.len().div_ceil(self.max_checkpoints())) as u64
    }

    /// Keeps the checkpoint count within the budget by dropping every second one (the oldest,
    /// which the horizon needs, and the newest stay).
    fn thin_checkpoints(&mut self) {
        let max = self.max_checkpoints();
        if self.checkpoints.len() <= max {
            return;
        }
        let last = self.checkpoints.len() - 1;
        let mut i = 0;
        self.checkpoints.retain(|_| {
            let keep = i % 2 == 0 || i == last;
            i += 1;
            keep
        });
    }

    /// The tracker after everything applied so far.
    pub fn tracker(&self) -> &T {
        &self.tracker
    }

    /// Counters.
    pub fn counters(&self) -> HistoryCounters {
        self.counters
    }

    /// Observations per final bucket `[fused, gated, invalid]`: committed ones plus those
    /// still in the window.
    pub fn buckets(&self) -> [u64; 3] {
        let mut b = [0; 3];
        for per_camera in self.buckets_by_camera().values() {
            for k in 0..3 {
                b[k] += per_camera[k];
            }
        }
        b
    }

    /// [`History::buckets`] per camera.
    pub fn buckets_by_camera(&self) -> BTreeMap<CameraId, [u64; 3]> {
        let mut b = self.committed.clone();
        for e in &self.entries {
            b.entry(e.key.1.clone()).or_insert([0; 3])[bucket_index(e.bucket)] += 1;
        }
        b
    }

    fn newest(&self) -> Option<&Key> {
        self.entries.back().map(|e| &e.key)
    }

    /// Offers one observation (in arrival order).
    pub fn push(&mut self, obs: Observation) -> Ingest<T::Report> {
        let k = key(&obs);
        let Some(newest) = self.newest().cloned() else {
            if self.tracker.time().is_some_and(|t| k.0 < t.ns()) {
                // Older than a restored tracker: nothing to roll back to.
                self.counters.too_late += 1;
                return Ingest::TooLate;
            }
            return self.append(k, obs);
        };
        if k > newest {
            return self.append(k, obs);
        }
        if k == newest {
            self.counters.duplicates += 1;
            return Ingest::Duplicate;
        }
        if k.0 < newest.0.saturating_sub(self.horizon_ns) {
            self.counters.too_late += 1;
            return Ingest::TooLate;
        }
        let pos = match self.entries.binary_search_by(|e| e.key.cmp(&k)) {
            Ok(_) => {
                self.counters.duplicates += 1;
                return Ingest::Duplicate;
            }
            Err(pos) => pos,
        };
        let abs = self.base + pos as u64;
        // The latest checkpoint at or before the insertion point.
        let Some(ci) = self.checkpoints.iter().rposition(|(i, _)| *i <= abs) else {
            self.counters.too_late += 1;
            return Ingest::TooLate;
        };
        self.checkpoints.truncate(ci + 1);
        self.entries.insert(pos, Entry::unapplied(k, obs));
        let (replayed, result) = self.replay_from_last_checkpoint(Some(pos));
        match result {
            Some(result) => Ingest::Replayed { replayed, result },
            None => Ingest::TooLate,
        }
    }

    /// Rolls the tracker back to the last checkpoint and re-applies every entry after it
    /// (checkpointing on the way, one roll-back counted); returns how many, and the result of
    /// entry `keep` (an index into the window).
    fn replay_from_last_checkpoint(
        &mut self,
        keep: Option<usize>,
    ) -> (usize, Option<Result<T::Report, StepError>>) {
        let Some((cp_abs, cp)) = self.checkpoints.back() else {
            return (0, None);
        };
        let cp_abs = *cp_abs;
        self.tracker = cp.clone();
        self.counters.rollbacks += 1;
        let start = (cp_abs - self.base) as usize;
        let mut result = None;
        let spacing = self.spacing();
        for i in start..self.entries.len() {
            let abs_i = self.base + i as u64;
            if abs_i > cp_abs && (abs_i - self.base).is_multiple_of(spacing) {
                self.checkpoints.push_back((abs_i, self.tracker.clone()));
            }
            let r = self.tracker.process(&self.entries[i].obs);
            self.entries[i].bucket = T::bucket(&r);
            self.entries[i].estimate = self.published();
            if Some(i) == keep {
                result = Some(r);
            }
        }
        let replayed = self.entries.len() - start;
        self.counters.replayed += replayed as u64;
        self.thin_checkpoints();
        self.prune();
        (replayed, result)
    }

    fn append(&mut self, k: Key, obs: Observation) -> Ingest<T::Report> {
        let abs = self.base + self.entries.len() as u64;
        let due = self
            .checkpoints
            .back()
            .is_none_or(|(i, _)| abs - i >= self.spacing());
        if due && abs > 0 {
            self.checkpoints.push_back((abs, self.tracker.clone()));
            self.thin_checkpoints();
        }
        let r = self.tracker.process(&obs);
        self.entries.push_back(Entry {
            key: k,
            obs,
            bucket: T::bucket(&r),
            estimate: self.published(),
        });
        self.prune();
        Ingest::Applied(r)
    }

    /// Drops entries and checkpoints that no observation within the horizon can need.
    fn prune(&mut self) {
        let Some(newest_t) = self.newest().map(|k| k.0) else {
            return;
        };
        let cutoff = newest_t.saturating_sub(self.horizon_ns);
        // Keep the last checkpoint whose entries start before the cutoff: an observation at the
        // cutoff rolls back to it.
        while self.checkpoints.len() > 1 {
            let next_abs = self.checkpoints[1].0;
            let next_idx = (next_abs - self.base) as usize;
            let starts_before_cutoff = self.entries.get(next_idx).is_some_and(|e| e.key.0 < cutoff);
            if !starts_before_cutoff {
                break;
            }
            self.checkpoints.pop_front();
            let drop = (next_abs - self.base) as usize;
            for e in self.entries.drain(..drop) {
                self.committed.entry(e.key.1).or_insert([0; 3])[bucket_index(e.bucket)] += 1;
                self.finalized.extend(e.estimate);
            }
            self.base = next_abs;
        }
    }

    /// Takes the final estimates of observations that left the window: the track after each
    /// observation once no late arrival can change it any more (equal to the capture-ordered
    /// run), in capture order.
    pub fn take_finalized(&mut self) -> Vec<T::Published> {
        std::mem::take(&mut self.finalized)
    }

    /// [`History::take_finalized`] plus the current estimates of everything still in the
    /// window (at shutdown).
    pub fn take_all_estimates(&mut self) -> Vec<T::Published> {
        let mut out = self.take_finalized();
        out.extend(self.entries.iter().filter_map(|e| e.estimate.clone()));
        out
    }

    /// Observations held in the window.
    pub fn len(&self) -> usize {
        self.entries.len()
    }

    /// Whether the window is empty.
    pub fn is_empty(&self) -> bool {
        self.entries.is_empty()
    }

    /// Checkpoints held.
    pub fn checkpoints(&self) -> usize {
        self.checkpoints.len()
    }
}
