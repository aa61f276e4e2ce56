//! Extra targets of a scenario (`[[target]]` tables): each flies its own trajectory, shifted by
//! an offset and alive between its start and end times, with random streams derived from seeds
//! of its own so that the main target's streams, and so a scenario without extra targets, are
//! exactly as they were before extra targets existed. An extra target of kind `bird` moves
//! like any target but is a moving false detection: a bird-like image tilt, the class `bird`
//! (or, with probability `bird_confusion`, `uav`), and its truth kept apart from the targets'.

use crate::scenario::{InvalidScenario, Scenario, TrajectoryConfig};
use crate::simulate::{derive_seed, SimOutput};
use crate::trajectory;
use crate::truth::TruthSeries;
use protocol::files::{CsvWriter, FileError, TruthSample};
use protocol::observation::MAX_DETECTIONS;
use protocol::ObjectClass;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use std::path::Path;

/// Stream index (of [`derive_seed`] on the scenario seed) from which extra target `j`'s seed
/// is derived as `BASE + j`: far above the streams of the main target (1) and of the cameras
/// (100 + camera index), so that no extra target shares a stream with them.
pub const TARGET_SEED_STREAM_BASE: u64 = 1 << 32;

/// Stream index (of [`derive_seed`] on a target's seed) of its trajectory.
pub const TRAJECTORY_STREAM: u64 = 1;

/// Stream index (of [`derive_seed`] on a target's seed) of its detections by camera `i` is
/// `CAMERA_STREAM_BASE + i` (the same layout as the main target's cameras).
pub const CAMERA_STREAM_BASE: u64 = 100;

/// Stream index (of [`derive_seed`] on the scenario seed) of camera `i`'s shuffle of the
/// detections of one frame is `SHUFFLE_STREAM_BASE + i`; used only when the scenario has extra
/// targets, so that a detection's index tells nothing about which target it is.
pub const SHUFFLE_STREAM_BASE: u64 = (1 << 32) - 1000;

/// The most extra targets: the main target, one false detection and the extra targets must fit
/// in one observation's detections.
pub const MAX_EXTRA_TARGETS: usize = MAX_DETECTIONS - 2;

/// The default [`ExtraTarget::bird_confusion`]: a fifth of a bird's detections are classed
/// `uav`.
pub const DEFAULT_BIRD_CONFUSION: f64 = 0.2;

/// A bird's image tilt (roll and pitch, each) is drawn uniformly in ± this (deg) for every
/// detection: a flapping bird's box has no thrust direction to follow.
pub const BIRD_TILT_MAX_DEG: f64 = 45.0;

/// What an extra target is (`kind` of a `[[target]]` table).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TargetKind {
    /// A UAV: a target to track and score (the default).
    #[default]
    Uav,
    /// A bird: a moving false detection, not a target for scoring.
    Bird,
}

fn default_bird_confusion() -> f64 {
    DEFAULT_BIRD_CONFUSION
}

/// One more target of a scenario (a `[[target]]` table), detected by the cameras with the same
/// detection model, noise and tilt truth as the main target (a bird: see [`TargetKind::Bird`]).
/// Its id is its position in the list plus one (the main target is target 0).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ExtraTarget {
    /// A UAV (the default) or a bird. A bird's detections carry [`ObjectClass::Bird`] (with
    /// probability `1 − bird_confusion`, else [`ObjectClass::Uav`]) and a random image tilt
    /// (uniform in ±[`BIRD_TILT_MAX_DEG`] for roll and pitch, instead of the thrust model);
    /// its truth goes to `truth-birds.csv`, not `truth-targets.csv`.
    #[serde(default)]
    pub kind: TargetKind,
    /// For a bird, the probability (0..=1) that a detection of it is classed `uav`; ignored
    /// for a UAV.
    #[serde(default = "default_bird_confusion")]
    pub bird_confusion: f64,
    /// Its motion, generated like the main target's (its own random stream).
    #[serde(default)]
    pub trajectory: TrajectoryConfig,
    /// Added to every position of its trajectory (NED, m): places a copy of a trajectory
    /// configuration elsewhere without rewriting its start and geofence.
    #[serde(default)]
    pub offset_m: [f64; 3],
    /// It enters the scene this long after the start (s); before, it is neither seen nor in
    /// the truth.
    #[serde(default)]
    pub start_s: f64,
    /// It leaves the scene this long after the start (s); `None`: it stays to the end.
    #[serde(default)]
    pub end_s: Option<f64>,
    /// Seed of its random streams; `None`: derived from the scenario seed and its id
    /// ([`target_seed`]).
    #[serde(default)]
    pub seed: Option<u64>,
}

impl ExtraTarget {
    /// Checks values the simulator cannot work with.
    pub fn validate(&self, duration_s: f64) -> Result<(), InvalidScenario> {
        let check = |ok: bool, what: &'static str| {
            if ok {
                Ok(())
            } else {
                Err(InvalidScenario::OutOfRange(what))
            }
        };
        self.trajectory.validate([
            "target.trajectory.segment_*_s",
            "target.trajectory.attitude_time_constant_s",
            "target.trajectory.geofence_half_extent",
        ])?;
        check(
            self.offset_m.iter().all(|x| x.is_finite()),
            "target.offset_m",
        )?;
        check(
            self.start_s >= 0.0 && self.start_s < duration_s,
            "target.start_s (0 <= start_s < duration_s)",
        )?;
        check(
            self.end_s.is_none_or(|e| e.is_finite() && e > self.start_s),
            "target.end_s (> start_s)",
        )?;
        check(
            (0.0..=1.0).contains(&self.bird_confusion),
            "target.bird_confusion (0..=1)",
        )?;
        Ok(())
    }
}

/// Checks a scenario's extra targets: at most [`MAX_EXTRA_TARGETS`], each valid.
pub fn validate_targets(sc: &Scenario) -> Result<(), InvalidScenario> {
    if sc.extra_targets.len() > MAX_EXTRA_TARGETS {
        return Err(InvalidScenario::OutOfRange("target (at most 62)"));
    }
    sc.extra_targets
        .iter()
        .try_for_each(|t| t.validate(sc.duration_s))
}

/// The seed of extra target `id` (1, 2, …) of a scenario seeded `scenario_seed`: its own
/// `seed` if set, otherwise a stream of the scenario seed that no other stream uses.
pub fn target_seed(scenario_seed: u64, id: u32, target: &ExtraTarget) -> u64 {
    target
        .seed
        .unwrap_or_else(|| derive_seed(scenario_seed, TARGET_SEED_STREAM_BASE + u64::from(id)))
}

/// The fine truth (every [`trajectory::STEP_S`]) of extra target `id` of `sc`: its trajectory
/// shifted by its offset, only between its start and end times (empty if it never flies).
pub fn fine_truth(sc: &Scenario, id: u32, target: &ExtraTarget) -> TruthSeries {
    let seed = derive_seed(target_seed(sc.seed, id, target), TRAJECTORY_STREAM);
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let path = trajectory::generate(
        &target.trajectory,
        sc.start_time_ns,
        sc.duration_s,
        &mut rng,
    );
    let from_ns = sc.start_time_ns + (target.start_s * 1e9).round() as i64;
    let to_ns = target
        .end_s
        .map_or(i64::MAX, |e| sc.start_time_ns + (e * 1e9).round() as i64);
    let o = target.offset_m;
    let samples: Vec<TruthSample> = path
        .samples()
        .iter()
        .filter(|s| s.t_ns >= from_ns && s.t_ns <= to_ns)
        .map(|s| TruthSample {
            p: [s.p[0] + o[0], s.p[1] + o[1], s.p[2] + o[2]],
            ..*s
        })
        .collect();
    TruthSeries::new(samples)
}

/// Whether target `id` of `sc` (0 the main one, 1, 2, … the extra ones) is a bird.
pub fn is_bird(sc: &Scenario, id: u32) -> bool {
    id > 0
        && sc
            .extra_targets
            .get(id as usize - 1)
            .is_some_and(|t| t.kind == TargetKind::Bird)
}

/// One bird detection's image tilt `(roll, pitch)` (rad), each uniform in
/// ±[`BIRD_TILT_MAX_DEG`], drawn from the bird's stream (roll first).
pub fn bird_tilt(rng: &mut impl Rng) -> (f64, f64) {
    let m = BIRD_TILT_MAX_DEG.to_radians();
    let roll = rng.random_range(-m..=m);
    let pitch = rng.random_range(-m..=m);
    (roll, pitch)
}

/// One bird detection's class, drawn from the bird's stream: [`ObjectClass::Uav`] with
/// probability `confusion`, else [`ObjectClass::Bird`].
pub fn bird_class(rng: &mut impl Rng, confusion: f64) -> ObjectClass {
    if rng.random::<f64>() < confusion {
        ObjectClass::Uav
    } else {
        ObjectClass::Bird
    }
}

/// Writes the truth of every target of a simulation, the main one as target 0 and the extra
/// UAVs under their ids (birds left out: see [`write_truth_birds`]), to a truth CSV with a
/// `target_id` column (rows in time order, then target order), so that multi-target scoring
/// has them all in one file.
pub fn write_truth_targets(path: &Path, sim: &SimOutput) -> Result<(), FileError> {
    let mut rows: Vec<(i64, u32, &TruthSample)> =
        sim.truth.samples().iter().map(|s| (s.t_ns, 0, s)).collect();
    for (id, series) in sim
        .extra_truth
        .iter()
        .filter(|(id, _)| !sim.birds.contains(id))
    {
        rows.extend(series.samples().iter().map(|s| (s.t_ns, *id, s)));
    }
    write_rows(path, rows)
}

/// The truth of a simulation's UAV targets by id (the main target 0 and the extra ones, birds
/// left out): what a multi-target score compares tracks with.
pub fn target_truths(sim: &SimOutput) -> std::collections::BTreeMap<u32, TruthSeries> {
    std::iter::once((0, sim.truth.clone()))
        .chain(
            sim.extra_truth
                .iter()
                .filter(|(id, _)| !sim.birds.contains(id))
                .cloned(),
        )
        .collect()
}

/// Writes the truth of a simulation's birds under their target ids, in the format of
/// [`write_truth_targets`] (a header only without birds).
pub fn write_truth_birds(path: &Path, sim: &SimOutput) -> Result<(), FileError> {
    let mut rows: Vec<(i64, u32, &TruthSample)> = Vec::new();
    for (id, series) in sim
        .extra_truth
        .iter()
        .filter(|(id, _)| sim.birds.contains(id))
    {
        rows.extend(series.samples().iter().map(|s| (s.t_ns, *id, s)));
    }
    write_rows(path, rows)
}

fn write_rows(path: &Path, mut rows: Vec<(i64, u32, &TruthSample)>) -> Result<(), FileError> {
    rows.sort_by_key(|(t, id, _)| (*t, *id));
    let mut w = CsvWriter::truth_targets(path)?;
    for (_, id, s) in rows {
        w.write_truth_target(id, s)?;
    }
    w.finish()
}
