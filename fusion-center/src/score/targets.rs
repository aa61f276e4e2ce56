//! Scoring of several tracks against several targets (multi-target tracking): GOSPA of the
//! τ-ahead predictions at every estimate time, ID switches, missed and false tracks, and each
//! target's prediction error after assigning tracks to targets.
//!
//! The steps are the estimate times (rows with the same `t_ns` form one step: the tracks
//! published after one fused frame; a track with two rows at one time counts with the later);
//! at each, the predictions are compared with the targets
//! alive at the prediction time. A time at which no track was written is not a step (the
//! estimates file cannot say "no track"), so a target unseen for a while is counted missed
//! only at the steps other tracks make. A step whose prediction time lies outside the truth
//! file's time range is not scored.

use super::{score, Score};
use crate::gospa::{gospa, GospaError, GospaParams, GospaSeries};
use crate::truth::TruthSeries;
use nalgebra::Vector3;
use protocol::files::{EstimateRow, TrackRow};
use std::collections::BTreeMap;

/// The track a row without `track_id` belongs to (a single-target file: one track).
pub const UNNAMED_TRACK: u32 = u32::MAX;

/// One target's prediction error through the tracks assigned to it.
#[derive(Debug, Clone, PartialEq)]
pub struct TargetScore {
    /// The target (`target_id`).
    pub target: u32,
    /// The tracks assigned to it: each track goes to the target it was paired with most often.
    pub tracks: Vec<u32>,
    /// Prediction error of those tracks' rows against this target ([`score`]).
    pub score: Score,
}

/// The multi-target score of one estimates file.
#[derive(Debug, Clone, PartialEq)]
pub struct TargetsScore {
    /// GOSPA per step.
    pub gospa: GospaSeries,
    /// How often a target's paired track changed from one paired step to the next.
    pub id_switches: usize,
    /// Per target, in target order.
    pub targets: Vec<TargetScore>,
    /// Tracks paired with no target at any step.
    pub unassigned_tracks: Vec<u32>,
}

/// Scores `rows` (file order; grouped by `t_ns`) from `from_ns` on against `truths`.
pub fn score_targets(
    truths: &BTreeMap<u32, TruthSeries>,
    rows: &[TrackRow],
    from_ns: i64,
    params: &GospaParams,
) -> Result<TargetsScore, GospaError> {
    params.validate()?;
    let mut steps: BTreeMap<i64, Vec<&TrackRow>> = BTreeMap::new();
    for r in rows.iter().filter(|r| r.row.t_ns >= from_ns) {
        // A track written twice at one time (a live fusion center publishes its list again
        // after a late arrival changed it) counts once, with its later row.
        let step = steps.entry(r.row.t_ns).or_default();
        match step.iter_mut().find(|s| track_of(s) == track_of(r)) {
            Some(earlier) => *earlier = r,
            None => step.push(r),
        }
    }
    let ids: Vec<u32> = truths.keys().copied().collect();
    // The truth file's time range: a prediction beyond it is not scored (as in [`score`]);
    // inside it, a target outside its own span is absent.
    let spans: Vec<(i64, i64)> = truths.values().filter_map(TruthSeries::span).collect();
    let covered = |t: i64| spans.iter().any(|s| s.0 <= t) && spans.iter().any(|s| t <= s.1);
    let mut series = GospaSeries::new();
    let mut last_track: BTreeMap<u32, u32> = BTreeMap::new();
    let mut id_switches = 0;
    // pairings[track][target] = steps paired
    let mut pairings: BTreeMap<u32, BTreeMap<u32, usize>> = BTreeMap::new();
    for step in steps.values() {
        let pred_t = step[0].row.pred_t_ns;
        if !covered(pred_t) {
            continue;
        }
        let alive: Vec<(u32, Vector3<f64>)> = ids
            .iter()
            .filter_map(|id| Some((*id, truths[id].at(pred_t)?.p)))
            .collect();
        let truth_p: Vec<Vector3<f64>> = alive.iter().map(|a| a.1).collect();
        let est_p: Vec<Vector3<f64>> = step.iter().map(|r| Vector3::from(r.row.pred_p)).collect();
        let g = gospa(&truth_p, &est_p, params)?;
        for &(i, j) in &g.pairs {
            let (target, track) = (alive[i].0, track_of(step[j]));
            *pairings
                .entry(track)
                .or_default()
                .entry(target)
                .or_default() += 1;
            if last_track.insert(target, track).is_some_and(|t| t != track) {
                id_switches += 1;
            }
        }
        for r in step {
            pairings.entry(track_of(r)).or_default();
        }
        series.push(&g);
    }
    let mut assigned: BTreeMap<u32, Vec<u32>> = BTreeMap::new();
    let mut unassigned_tracks = Vec::new();
    for (track, by_target) in &pairings {
        // The most frequent target; ties go to the lower target ID.
        match by_target
            .iter()
            .max_by(|a, b| a.1.cmp(b.1).then(b.0.cmp(a.0)))
        {
            Some((target, _)) => assigned.entry(*target).or_default().push(*track),
            None => unassigned_tracks.push(*track),
        }
    }
    let targets = ids
        .iter()
        .map(|id| {
            let tracks = assigned.remove(id).unwrap_or_default();
            // Time order; where two of its tracks overlap, the later row of each time weighs.
            let mut own: Vec<EstimateRow> = rows
                .iter()
                .filter(|r| tracks.contains(&track_of(r)))
                .map(|r| r.row)
                .collect();
            own.sort_by_key(|r| r.t_ns);
            TargetScore {
                target: *id,
                score: score(&truths[id], &own, from_ns),
                tracks,
            }
        })
        .collect();
    Ok(TargetsScore {
        gospa: series,
        id_switches,
        targets,
        unassigned_tracks,
    })
}

fn track_of(r: &TrackRow) -> u32 {
    r.track_id.unwrap_or(UNNAMED_TRACK)
}

#[cfg(test)]
mod tests;
