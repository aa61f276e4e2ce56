//! Joint-probabilistic association weights for one camera frame, and the nearest-neighbour
//! JPDA choice (Fitzgerald 1986): each track takes the detection of the highest marginal
//! association probability β, conflicts settled in order of β, and updates with that one
//! detection; or the full JPDA (`association = "jpda"`): each track updates with the
//! β-weighted mixture of all its gated detections and the spread term
//! ([`crate::filter::Tracker::process_mixture`]); or JPDA* (`"jpda_star"`, Blom & Bloem
//! 2000): the same with the permuted joint events pruned, which keeps close tracks apart.
//!
//! A joint event gives each track at most one gated detection and each detection at most one
//! track. Its weight is the product over tracks of `exp(−d²/2)` for a detection (the Gaussian
//! likelihood without its determinant: tracks that compete for a detection have similar
//! innovation covariances) or `exp(−γ_hard/2)` for none (as likely as a detection on the hard
//! gate, the same price as GNN's "no detection" column). The marginal `β_kj` is the weight of
//! the events pairing `k` with `j` over the weight of all events.

use crate::filter::GateCost;
use crate::gate::{GateDecision, GateThresholds};
use std::collections::BTreeMap;

/// Most tracks in one cluster (tracks linked through shared gated detections) whose joint
/// events are enumerated; a larger cluster is left to GNN (`None`).
pub const MAX_CLUSTER_TRACKS: usize = 6;

/// One JPDA stage: the nearest-neighbour choice and every row's marginal weights.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct JpdaStage {
    /// `(track, detection)` pairs of the nearest-neighbour choice (each track and detection
    /// once, highest β first, a pair only where it is likelier than the track's miss).
    pub pairs: Vec<(usize, usize)>,
    /// Per track of the stage: its gated free detections with their marginal probabilities
    /// and the probability that none is its own.
    pub weights: Vec<TrackWeights>,
}

/// One track's association probabilities in one stage of a frame.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct TrackWeights {
    /// The track (an index into the tracker's tracks).
    pub track: usize,
    /// `(detection, β)` of each gated free detection.
    pub detections: Vec<(usize, f64)>,
    /// `β₀`: none of them is the track's.
    pub beta0: f64,
}

/// Nearest-neighbour JPDA over `rows` (track indices) and the detections not `taken`:
/// `(track, detection)` pairs, or `None` when a cluster is too large to enumerate.
#[cfg(test)]
fn nearest_neighbour_jpda(
    rows: &[usize],
    costs: &[Vec<GateCost>],
    taken: &[bool],
    thresholds: &GateThresholds,
) -> Option<Vec<(usize, usize)>> {
    jpda(rows, costs, taken, thresholds, false).map(|s| s.pairs)
}

/// JPDA over `rows` (track indices) and the detections not `taken`: the marginal weights
/// and the nearest-neighbour choice, or `None` when a cluster is too large to enumerate.
/// `star` prunes the joint events as JPDA* does (Blom & Bloem 2000, against coalescence):
/// of the events that give the same tracks the same detections in another order only the
/// likeliest is kept, so a track's weights no longer mix its neighbour's detection in at
/// the weight of the swapped pairing.
pub(crate) fn jpda(
    rows: &[usize],
    costs: &[Vec<GateCost>],
    taken: &[bool],
    thresholds: &GateThresholds,
    star: bool,
) -> Option<JpdaStage> {
    // Per row: its gated free detections with their weights, and its miss weight.
    let options: Vec<Vec<(usize, f64)>> = rows
        .iter()
        .map(|&k| {
            (0..taken.len())
                .filter(|&j| !taken[j])
                .filter_map(|j| {
                    let g = costs[k].get(j)?;
                    (g.decision != GateDecision::Reject).then(|| (j, (-0.5 * g.d2).exp()))
                })
                .collect()
        })
        .collect();
    let miss: Vec<f64> = rows
        .iter()
        .zip(&options)
        .map(|(&k, _)| {
            let dof = costs[k].first().map_or(2, |g| g.dof);
            (-0.5 * thresholds.for_dof(dof).1).exp()
        })
        .collect();
    let beta = marginals(&options, &miss, star)?;
    // Highest β first; each track and detection used once.
    let mut pairs: Vec<(f64, usize, usize)> = Vec::new();
    for (a, opts) in options.iter().enumerate() {
        for (b, &(j, _)) in opts.iter().enumerate() {
            pairs.push((beta[a][b], a, j));
        }
    }
    pairs.sort_by(|x, y| y.0.total_cmp(&x.0));
    let mut row_done = vec![false; rows.len()];
    let mut det_done = vec![false; taken.len()];
    let mut out = Vec::new();
    for (b, a, j) in pairs {
        // A track whose "no detection" is more probable than this pairing stays unassigned.
        let miss_beta = 1.0 - beta[a].iter().sum::<f64>();
        if row_done[a] || det_done[j] || b <= miss_beta {
            continue;
        }
        row_done[a] = true;
        det_done[j] = true;
        out.push((rows[a], j));
    }
    let weights = rows
        .iter()
        .zip(&options)
        .zip(&beta)
        .map(|((&k, opts), b)| {
            let taken: Vec<(usize, f64)> =
                opts.iter().zip(b).map(|(&(j, _), &bj)| (j, bj)).collect();
            let beta0 = (1.0 - b.iter().sum::<f64>()).max(0.0);
            TrackWeights {
                track: k,
                detections: taken,
                beta0,
            }
        })
        .collect();
    Some(JpdaStage {
        pairs: out,
        weights,
    })
}

/// `β[a][b]`: the marginal probability that row `a` takes its option `b`, by enumerating the
/// joint events of each cluster; `None` when a cluster has more than [`MAX_CLUSTER_TRACKS`].
fn marginals(options: &[Vec<(usize, f64)>], miss: &[f64], star: bool) -> Option<Vec<Vec<f64>>> {
    let n = options.len();
    let mut beta: Vec<Vec<f64>> = options.iter().map(|o| vec![0.0; o.len()]).collect();
    let mut cluster_of = vec![usize::MAX; n];
    for start in 0..n {
        if cluster_of[start] != usize::MAX {
            continue;
        }
        // Rows linked to `start` through shared detections.
        let mut members = vec![start];
        cluster_of[start] = start;
        let mut i = 0;
        while i < members.len() {
            let a = members[i];
            for b in 0..n {
                if cluster_of[b] == usize::MAX
                    && options[b]
                        .iter()
                        .any(|(j, _)| options[a].iter().any(|(jj, _)| jj == j))
                {
                    cluster_of[b] = start;
                    members.push(b);
                }
            }
            i += 1;
        }
        if members.len() > MAX_CLUSTER_TRACKS {
            return None;
        }
        let mut choice = vec![usize::MAX; members.len()];
        let mut used: Vec<usize> = Vec::new();
        let mut total = 0.0;
        // Every joint event is summed as it comes; under JPDA* only the likeliest of each class
        // of events that assign the same tracks the same set of detections is kept, and summed
        // afterwards.
        let mut events: Vec<(f64, Vec<usize>)> = Vec::new();
        let mut best: BTreeMap<(u32, Vec<usize>), usize> = BTreeMap::new();
        enumerate(
            options,
            miss,
            &members,
            0,
            1.0,
            &mut choice,
            &mut used,
            &mut |w, ch| {
                if !star {
                    total += w;
                    for (m, &c) in ch.iter().enumerate() {
                        if c != usize::MAX {
                            beta[members[m]][c] += w;
                        }
                    }
                    return;
                }
                let assigned = ch
                    .iter()
                    .enumerate()
                    .filter(|(_, &c)| c != usize::MAX)
                    .fold(0u32, |mask, (m, _)| mask | 1 << m);
                let mut dets: Vec<usize> = ch
                    .iter()
                    .enumerate()
                    .filter(|(_, &c)| c != usize::MAX)
                    .map(|(m, &c)| options[members[m]][c].0)
                    .collect();
                dets.sort_unstable();
                match best.entry((assigned, dets)) {
                    std::collections::btree_map::Entry::Vacant(e) => {
                        e.insert(events.len());
                        events.push((w, ch.to_vec()));
                    }
                    std::collections::btree_map::Entry::Occupied(e) => {
                        let kept = &mut events[*e.get()];
                        if w > kept.0 {
                            *kept = (w, ch.to_vec());
                        }
                    }
                }
            },
        );
        for (w, ch) in &events {
            total += w;
            for (m, &c) in ch.iter().enumerate() {
                if c != usize::MAX {
                    beta[members[m]][c] += w;
                }
            }
        }
        if total > 0.0 {
            for &a in &members {
                for v in &mut beta[a] {
                    *v /= total;
                }
            }
        }
    }
    Some(beta)
}

/// Depth-first over the members' choices (an option index, or `usize::MAX` for none), each
/// detection used once; `visit(weight, choices)` for every complete joint event.
#[allow(clippy::too_many_arguments)] // a recursion's state
fn enumerate(
    options: &[Vec<(usize, f64)>],
    miss: &[f64],
    members: &[usize],
    depth: usize,
    weight: f64,
    choice: &mut Vec<usize>,
    used: &mut Vec<usize>,
    visit: &mut dyn FnMut(f64, &[usize]),
) {
    if depth == members.len() {
        visit(weight, choice);
        return;
    }
    let a = members[depth];
    choice[depth] = usize::MAX;
    enumerate(
        options,
        miss,
        members,
        depth + 1,
        weight * miss[a],
        choice,
        used,
        visit,
    );
    for (b, &(j, w)) in options[a].iter().enumerate() {
        if used.contains(&j) {
            continue;
        }
        used.push(j);
        choice[depth] = b;
        enumerate(
            options,
            miss,
            members,
            depth + 1,
            weight * w,
            choice,
            used,
            visit,
        );
        used.pop();
    }
    choice[depth] = usize::MAX;
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::GateConfig;

    fn cost(d2: f64, th: &GateThresholds) -> GateCost {
        GateCost {
            d2,
            dof: 3,
            decision: th.decide(d2, 3),
        }
    }

    /// Two tracks and two detections, every pair gated: the marginals equal the hand-worked
    /// sums over the seven joint events, and each track takes its own detection.
    #[test]
    fn marginals_match_the_hand_worked_events() {
        let th = GateThresholds::new(&GateConfig::default());
        let d2 = [[1.0, 4.0], [5.0, 0.5]];
        let costs: Vec<Vec<GateCost>> = d2
            .iter()
            .map(|r| r.iter().map(|&d| cost(d, &th)).collect())
            .collect();
        let w = |d: f64| (-0.5 * d).exp();
        let m = (-0.5 * th.for_dof(3).1).exp();
        // Events: (none, none), (0, none), (1, none), (none, 0), (none, 1), (0, 1), (1, 0).
        let events = [
            (m * m, None, None),
            (w(1.0) * m, Some(0), None),
            (w(4.0) * m, Some(1), None),
            (m * w(5.0), None, Some(0)),
            (m * w(0.5), None, Some(1)),
            (w(1.0) * w(0.5), Some(0), Some(1)),
            (w(4.0) * w(5.0), Some(1), Some(0)),
        ];
        let total: f64 = events.iter().map(|e| e.0).sum();
        let want = |track: usize, det: usize| {
            events
                .iter()
                .filter(|e| [e.1, e.2][track] == Some(det))
                .map(|e| e.0)
                .sum::<f64>()
                / total
        };
        let options: Vec<Vec<(usize, f64)>> = d2
            .iter()
            .map(|r| r.iter().enumerate().map(|(j, &d)| (j, w(d))).collect())
            .collect();
        let beta = marginals(&options, &[m, m], false).unwrap();
        for (k, row) in beta.iter().enumerate() {
            for (j, b) in row.iter().enumerate() {
                assert!((b - want(k, j)).abs() < 1e-12, "β[{k}][{j}] = {b}");
            }
        }
        let pairs = nearest_neighbour_jpda(&[0, 1], &costs, &[false, false], &th).unwrap();
        assert_eq!(pairs, vec![(1, 1), (0, 0)]);
        // The full JPDA's weights are the same marginals, and β₀ completes each to 1.
        let stage = jpda(&[0, 1], &costs, &[false, false], &th, false).unwrap();
        assert_eq!(stage.weights.len(), 2);
        for tw in &stage.weights {
            let (k, w) = (tw.track, &tw.detections);
            assert_eq!(w.len(), 2);
            for &(j, b) in w {
                assert!((b - want(k, j)).abs() < 1e-12, "β[{k}][{j}] = {b}");
            }
            let sum: f64 = w.iter().map(|(_, b)| b).sum();
            assert!(tw.beta0 > 0.0 && (sum + tw.beta0 - 1.0).abs() < 1e-12);
        }
        // JPDA*: of the two events that give both tracks both detections, (0, 1) and (1, 0),
        // only the likelier (0, 1) is kept; every other event has a class of its own.
        let kept: Vec<_> = events
            .iter()
            .filter(|e| e.1 != Some(1) || e.2 != Some(0))
            .collect();
        let total_star: f64 = kept.iter().map(|e| e.0).sum();
        let want_star = |track: usize, det: usize| {
            kept.iter()
                .filter(|e| [e.1, e.2][track] == Some(det))
                .map(|e| e.0)
                .sum::<f64>()
                / total_star
        };
        let star = marginals(&options, &[m, m], true).unwrap();
        for (k, row) in star.iter().enumerate() {
            for (j, b) in row.iter().enumerate() {
                assert!((b - want_star(k, j)).abs() < 1e-12, "β*[{k}][{j}] = {b}");
            }
        }
        // Each track's weight on its neighbour's detection fell.
        assert!(star[0][1] < beta[0][1] && star[1][0] < beta[1][0]);
    }

    /// A detection outside the hard gate is never taken, a taken detection is skipped, and a
    /// cluster larger than the limit is left to GNN.
    #[test]
    fn gates_taken_detections_and_large_clusters() {
        let th = GateThresholds::new(&GateConfig::default());
        let far = cost(1e6, &th);
        assert_eq!(far.decision, GateDecision::Reject);
        let costs = vec![vec![far, cost(2.0, &th)]];
        assert_eq!(
            nearest_neighbour_jpda(&[0], &costs, &[false, false], &th).unwrap(),
            vec![(0, 1)]
        );
        assert!(nearest_neighbour_jpda(&[0], &costs, &[false, true], &th)
            .unwrap()
            .is_empty());
        let n = MAX_CLUSTER_TRACKS + 1;
        let costs: Vec<Vec<GateCost>> = (0..n).map(|_| vec![cost(1.0, &th); n]).collect();
        let rows: Vec<usize> = (0..n).collect();
        assert!(nearest_neighbour_jpda(&rows, &costs, &vec![false; n], &th).is_none());
    }
}
