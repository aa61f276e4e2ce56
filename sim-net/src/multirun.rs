//! `sim-net run` on a scenario with several UAV targets: the multi-target tracker
//! ([`fusion_center::multi`]) beside the single-target one, scored with GOSPA, ID switches,
//! false tracks and per-target errors, and its table.

use crate::run::{RunError, RunReport};
use crate::simulate::SimOutput;
use fusion_center::gospa::GospaParams;
use fusion_center::multi::replay::{replay_multi, MultiReplayOutput};
use fusion_center::multi::MultiConfig;
use fusion_center::replay::ReplayOptions;
use fusion_center::score::targets::{score_targets, TargetsScore};
use fusion_center::truth::TruthSeries;
use fusion_center::FilterConfig;
use nalgebra::Vector3;
use std::collections::BTreeMap;
use std::fmt::Write as _;

/// A confirmed track's estimate farther than this from every UAV target is false (m): the
/// GOSPA cut-off.
pub const FALSE_TRACK_DISTANCE_M: f64 = 10.0;

/// The multi-target tracker's result on one variant.
#[derive(Debug, Clone)]
pub struct MultiResult {
    /// GOSPA, ID switches, per-target errors.
    pub score: TargetsScore,
    /// The replay (rows, track lives, counters).
    pub replay: MultiReplayOutput,
    /// Per track, the longest stretch (s) during which its current estimate was farther than
    /// [`FALSE_TRACK_DISTANCE_M`] from every target: ghosts and bird tracks show here.
    pub false_stretch_s: BTreeMap<u32, f64>,
    /// RMS error of the reported camera attitude-error estimates (deg, all cameras and angles,
    /// after the warm-up).
    pub attitude_rms_deg: f64,
}

impl MultiResult {
    /// The longest false stretch of any track (s).
    pub fn longest_false_s(&self) -> f64 {
        self.false_stretch_s.values().copied().fold(0.0, f64::max)
    }
    /// Σ over targets of their E_cum (m·s).
    pub fn e_cum_sum(&self) -> f64 {
        self.score.targets.iter().map(|t| t.score.e_cum).sum()
    }
}

/// Per track, the longest stretch of consecutive rows whose current position is farther than
/// `max_dist` from every target alive at the row time (s; the stretch runs from its first to
/// its last such row).
pub fn false_stretches(
    truths: &BTreeMap<u32, TruthSeries>,
    rows: &[protocol::files::TrackRow],
    from_ns: i64,
    max_dist: f64,
) -> BTreeMap<u32, f64> {
    let mut open: BTreeMap<u32, i64> = BTreeMap::new();
    let mut longest: BTreeMap<u32, f64> = BTreeMap::new();
    for r in rows.iter().filter(|r| r.row.t_ns >= from_ns) {
        let id = r.track_id.unwrap_or(u32::MAX);
        let p = Vector3::from(r.row.p);
        let near = truths
            .values()
            .filter_map(|t| t.at(r.row.t_ns))
            .any(|s| (s.p - p).norm() <= max_dist);
        let best = longest.entry(id).or_insert(0.0);
        if near {
            open.remove(&id);
        } else {
            let start = *open.entry(id).or_insert(r.row.t_ns);
            *best = best.max((r.row.t_ns - start) as f64 * 1e-9);
        }
    }
    longest
}

/// Runs the multi-target tracker with `cfg` on the simulated observations and scores it.
pub fn run_multi(
    sim: &SimOutput,
    cfg: &FilterConfig,
    multi: &MultiConfig,
    truths: &BTreeMap<u32, TruthSeries>,
    from_ns: i64,
    variant: &str,
) -> Result<MultiResult, RunError> {
    let out = replay_multi(
        sim.records.iter().map(|r| &r.observation),
        cfg,
        multi,
        ReplayOptions::default(),
    )
    .map_err(|source| RunError::Filter {
        variant: variant.to_string(),
        source,
    })?;
    let score =
        score_targets(truths, &out.rows, from_ns, &GospaParams::default()).map_err(|source| {
            RunError::Targets {
                variant: variant.to_string(),
                source,
            }
        })?;
    let (mut ss, mut n) = (0.0, 0usize);
    for rec in out.attitude.iter().filter(|a| a.t_ns >= from_ns) {
        for (c, est) in rec.attitude.iter().enumerate() {
            let (Some(est), Some(truth)) = (
                est,
                sim.cameras
                    .iter()
                    .find(|t| t.id == out.camera_ids[c].as_str()),
            ) else {
                continue;
            };
            for (e, t) in est.iter().zip(&truth.attitude_error) {
                ss += (e - t).to_degrees().powi(2);
                n += 1;
            }
        }
    }
    Ok(MultiResult {
        false_stretch_s: false_stretches(truths, &out.rows, from_ns, FALSE_TRACK_DISTANCE_M),
        attitude_rms_deg: if n > 0 {
            (ss / n as f64).sqrt()
        } else {
            f64::NAN
        },
        score,
        replay: out,
    })
}

/// The multi-target tracker's table (empty when no variant ran it).
pub fn format_multi_table(r: &RunReport) -> String {
    let mut s = String::new();
    let results: Vec<(&str, &MultiResult)> = r
        .variants
        .iter()
        .filter_map(|v| Some((v.name.as_str(), v.multi.as_ref()?)))
        .collect();
    let Some((_, first)) = results.first() else {
        return s;
    };
    let _ = writeln!(
        s,
        "\nMulti-target tracker ({} UAV targets; GOSPA c = 10 m, p = 2, per fused frame; a false stretch is a confirmed track > {FALSE_TRACK_DISTANCE_M} m from every target):",
        first.score.targets.len()
    );
    let _ = writeln!(
        s,
        "  {:<14} {:>9} {:>7} {:>7} {:>6} {:>7} {:>11} {:>11} {:>9}",
        "variant",
        "GOSPA (m)",
        "missed",
        "false",
        "ID sw.",
        "tracks",
        "false (s)",
        "ΣE_cum",
        "att (deg)"
    );
    for (name, m) in &results {
        let confirmed = m
            .replay
            .lives
            .iter()
            .filter(|l| l.confirmed_ns.is_some())
            .count();
        let _ = writeln!(
            s,
            "  {:<14} {:>9.3} {:>7} {:>7} {:>6} {:>7} {:>11.2} {:>11.1} {:>9.3}",
            name,
            m.score.gospa.mean_d().unwrap_or(f64::NAN),
            m.score.gospa.total_missed(),
            m.score.gospa.total_false(),
            m.score.id_switches,
            confirmed,
            m.longest_false_s(),
            m.e_cum_sum(),
            m.attitude_rms_deg,
        );
    }
    let _ = writeln!(s, "  per-target E_cum (m·s) and mean error (m):");
    for (name, m) in &results {
        let long: Vec<String> = m
            .false_stretch_s
            .iter()
            .filter(|(_, d)| **d > 1.0)
            .map(|(id, d)| {
                let life = m.replay.lives.iter().find(|l| l.id == *id);
                let at = |t: Option<i64>| {
                    t.map_or("-".to_string(), |t| {
                        format!("{:.1}", (t - r.start_ns) as f64 * 1e-9)
                    })
                };
                format!(
                    "{id} ({d:.1} s; born {}, confirmed {}, died {})",
                    at(life.map(|l| l.born_ns)),
                    at(life.and_then(|l| l.confirmed_ns)),
                    at(life.and_then(|l| l.died_ns))
                )
            })
            .collect();
        if !long.is_empty() {
            let _ = writeln!(s, "  {name} false for over 1 s: {}", long.join(", "));
        }
    }
    for (name, m) in &results {
        let per: Vec<String> = m
            .score
            .targets
            .iter()
            .map(|t| format!("{}: {:.1}/{:.2}", t.target, t.score.e_cum, t.score.mean))
            .collect();
        let _ = writeln!(s, "  {:<14} {}", name, per.join("  "));
    }
    s
}
