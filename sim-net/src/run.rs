//! `sim-net run`: simulate a scenario, replay it through every filter variant with the fusion
//! center's own replay code, score, and write files, figures and the table.

use crate::scenario::Scenario;
use crate::score::{score, Score};
use crate::simulate::{simulate, SimOutput, SimStats};
use fusion_center::filter::CameraCounters;
use fusion_center::gospa::{GospaError, GospaParams};
use fusion_center::replay::{replay, ReplayOptions, ReplayOutput};
use fusion_center::score::targets::{score_targets, TargetsScore};
use fusion_center::{GateDecision, StepOutcome};
use indicatif::{ProgressBar, ProgressStyle};
use protocol::files::TrackRow;
use protocol::files::{write_observations, CsvWriter, FileError};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use thiserror::Error;

/// How false detections fared in one variant.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct FalseDetectionStats {
    /// False detections the cameras emitted.
    pub total: u64,
    /// Fused with normal covariance.
    pub accepted: u64,
    /// Fused with inflated covariance (soft gate).
    pub soft: u64,
    /// Rejected by the hard gate or not selected (a better detection existed).
    pub rejected_or_unused: u64,
}

/// Result of one filter variant.
#[derive(Debug, Clone)]
pub struct VariantResult {
    /// Variant name.
    pub name: String,
    /// Prediction-error statistics.
    pub score: Score,
    /// False-detection accounting.
    pub false_detections: FalseDetectionStats,
    /// RMS attitude-error estimation error per camera (deg, over the three angles).
    pub attitude_rms_deg: Vec<(String, f64)>,
    /// The replay itself (estimates, counters).
    pub replay: ReplayOutput,
    /// GOSPA, ID switches and per-target errors against every UAV target, for a scenario with
    /// extra targets (`[[target]]`); `None` for one target.
    pub targets: Option<TargetsScore>,
    /// The multi-target tracker on the same observations, for a scenario with extra targets.
    pub multi: Option<crate::multirun::MultiResult>,
}

/// Result of a whole run.
#[derive(Debug, Clone)]
pub struct RunReport {
    /// Scenario name.
    pub scenario: String,
    /// Scenario duration (s).
    pub duration_s: f64,
    /// Seed used.
    pub seed: u64,
    /// Prediction horizon (s).
    pub tau_s: f64,
    /// Warm-up excluded from scoring (s).
    pub warmup_s: f64,
    /// Capture time of the scenario's start (ns): table times are seconds after it.
    pub start_ns: i64,
    /// Number of cameras.
    pub n_cameras: usize,
    /// What the cameras produced.
    pub sim: SimStats,
    /// Per variant, in scenario order.
    pub variants: Vec<VariantResult>,
}

/// A run that could not complete.
#[derive(Debug, Error)]
pub enum RunError {
    /// Writing an output file failed.
    #[error(transparent)]
    File(#[from] FileError),
    /// Creating the output folder failed.
    #[error("{path}: {source}")]
    Dir {
        /// Folder.
        path: PathBuf,
        /// Cause.
        source: std::io::Error,
    },
    /// The filter configuration is invalid.
    #[error("filter config of variant `{variant}`: {source}")]
    Filter {
        /// Variant name.
        variant: String,
        /// What is wrong.
        source: fusion_center::InvalidConfig,
    },
    /// Drawing the figures failed.
    #[error(transparent)]
    Plot(#[from] crate::plots::PlotError),
    /// The multi-target score failed (a non-finite prediction).
    #[error("multi-target score of variant `{variant}`: {source}")]
    Targets {
        /// Variant name.
        variant: String,
        /// What is wrong.
        source: GospaError,
    },
}

/// A progress bar (hidden unless `show`): the harness's long jobs all look alike.
pub fn bar(len: u64, show: bool, msg: &str) -> ProgressBar {
    if !show {
        return ProgressBar::hidden();
    }
    let pb = ProgressBar::new(len);
    if let Ok(style) = ProgressStyle::with_template("{msg:>12} [{bar:40}] {pos}/{len} {eta}") {
        pb.set_style(style.progress_chars("=> "));
    }
    pb.set_message(msg.to_string());
    pb
}

fn false_stats(sim: &SimOutput, out: &ReplayOutput) -> FalseDetectionStats {
    let mut s = FalseDetectionStats {
        total: sim.stats.false_detections,
        ..Default::default()
    };
    for step in &out.steps {
        if let StepOutcome::Fused {
            detection,
            decision,
            ..
        } = step.outcome
        {
            let id = out.camera_ids[step.camera].as_str().to_string();
            let is_false = sim
                .false_flags
                .get(&(id, step.row.t_ns))
                .and_then(|f| f.get(detection))
                .copied()
                .unwrap_or(false);
            if is_false {
                match decision {
                    GateDecision::Soft => s.soft += 1,
                    _ => s.accepted += 1,
                }
            }
        }
    }
    s.rejected_or_unused = s.total - s.accepted - s.soft;
    s
}

/// One camera's attitude-error estimation error over time: `(id, [(t_s, [roll, pitch, yaw] deg)])`.
pub type CameraSeries = (String, Vec<(f64, [f64; 3])>);

/// A row of the table: label and how to read it from a score.
pub type MetricRow = (&'static str, fn(&Score) -> f64);

/// The paper's table rows.
pub const METRIC_ROWS: [MetricRow; 5] = [
    ("Cumulative error E_cum (m*s)", |x| x.e_cum),
    ("Mean error (m)", |x| x.mean),
    ("RMSE (m)", |x| x.rmse),
    ("p99 error (m)", |x| x.p99),
    ("Maximum error (m)", |x| x.max),
];

/// Attitude-error estimation error per step and camera (deg), after `from_ns`.
pub fn attitude_errors_deg(sim: &SimOutput, out: &ReplayOutput, from_ns: i64) -> Vec<CameraSeries> {
    let t0 = sim.truth.span().map_or(0, |s| s.0);
    out.camera_ids
        .iter()
        .enumerate()
        .filter_map(|(c, id)| {
            let truth = sim.cameras.iter().find(|t| t.id == id.as_str())?;
            let series = out
                .steps
                .iter()
                .filter(|s| s.row.t_ns >= from_ns)
                .filter_map(|s| {
                    let est = s.attitude.get(c)?;
                    let e = [0, 1, 2].map(|k| (est[k] - truth.attitude_error[k]).to_degrees());
                    Some(((s.row.t_ns - t0) as f64 * 1e-9, e))
                })
                .collect();
            Some((id.as_str().to_string(), series))
        })
        .collect()
}

/// Runs a scenario: simulation, every variant, scoring; writes files and figures to `out_dir`
/// when given.
pub fn run_scenario(
    sc: &Scenario,
    out_dir: Option<&Path>,
    show_progress: bool,
) -> Result<RunReport, RunError> {
    let expected: u64 = sc
        .cameras
        .iter()
        .map(|c| (sc.duration_s * c.frame_rate_hz) as u64)
        .sum();
    let pb = bar(expected, show_progress, "simulate");
    let sim = simulate(sc, |done| pb.set_position(done));
    pb.finish_and_clear();
    if let Some(dir) = out_dir {
        std::fs::create_dir_all(dir).map_err(|source| RunError::Dir {
            path: dir.to_path_buf(),
            source,
        })?;
        write_observations(&dir.join("observations.csv"), &sim.records)?;
        let mut w = CsvWriter::truth(&dir.join("truth.csv"))?;
        for s in sim.truth.samples() {
            w.write_truth(s)?;
        }
        w.finish()?;
        if !sim.extra_truth.is_empty() {
            crate::targets::write_truth_targets(&dir.join("truth-targets.csv"), &sim)?;
        }
        if !sim.birds.is_empty() {
            crate::targets::write_truth_birds(&dir.join("truth-birds.csv"), &sim)?;
        }
    }
    let from_ns = sim.truth.span().map_or(0, |s| s.0) + (sc.warmup_s * 1e9) as i64;
    let uav_truths = (!sim.extra_truth.is_empty()).then(|| crate::targets::target_truths(&sim));
    let mut variants = Vec::new();
    let pb = bar(sc.variants.len() as u64, show_progress, "filters");
    for v in &sc.variants {
        pb.set_message(v.name.clone());
        let cfg = v.filter(&sc.filter);
        let out = replay(
            sim.records.iter().map(|r| &r.observation),
            &cfg,
            ReplayOptions::default(),
        )
        .map_err(|source| RunError::Filter {
            variant: v.name.clone(),
            source,
        })?;
        let rows: Vec<_> = out.steps.iter().map(|s| s.row).collect();
        if let Some(dir) = out_dir {
            let mut w = CsvWriter::estimates(&dir.join(format!("estimates-{}.csv", v.name)))?;
            rows.iter().try_for_each(|r| w.write_estimate(r))?;
            w.finish()?;
        }
        let att = attitude_errors_deg(&sim, &out, from_ns);
        let attitude_rms_deg = att
            .iter()
            .map(|(id, series)| {
                let n = (series.len() * 3).max(1) as f64;
                let ss: f64 = series
                    .iter()
                    .map(|(_, e)| e.iter().map(|x| x * x).sum::<f64>())
                    .sum();
                (id.clone(), (ss / n).sqrt())
            })
            .collect();
        let targets = match &uav_truths {
            Some(truths) => {
                let tracks: Vec<TrackRow> = rows
                    .iter()
                    .map(|&row| TrackRow {
                        track_id: None,
                        row,
                    })
                    .collect();
                Some(
                    score_targets(truths, &tracks, from_ns, &GospaParams::default()).map_err(
                        |source| RunError::Targets {
                            variant: v.name.clone(),
                            source,
                        },
                    )?,
                )
            }
            None => None,
        };
        let multi = match &uav_truths {
            Some(truths) => Some(crate::multirun::run_multi(
                &sim, &cfg, &sc.multi, truths, from_ns, &v.name,
            )?),
            None => None,
        };
        if let (Some(dir), Some(m)) = (out_dir, &multi) {
            let mut w = CsvWriter::estimate_tracks(&dir.join(format!("tracks-{}.csv", v.name)))?;
            for r in &m.replay.rows {
                w.write_estimate_track(r.track_id.unwrap_or(u32::MAX), &r.row)?;
            }
            w.finish()?;
        }
        variants.push(VariantResult {
            targets,
            multi,
            name: v.name.clone(),
            score: score(&sim.truth, &rows, from_ns),
            false_detections: false_stats(&sim, &out),
            attitude_rms_deg,
            replay: out,
        });
        pb.inc(1);
    }
    pb.finish_and_clear();
    let report = RunReport {
        scenario: sc.name.clone(),
        duration_s: sc.duration_s,
        seed: sc.seed,
        tau_s: sc.filter.tau_s,
        warmup_s: sc.warmup_s,
        start_ns: sc.start_time_ns,
        n_cameras: sc.cameras.len(),
        sim: sim.stats,
        variants,
    };
    if let Some(dir) = out_dir {
        crate::figures::write(dir, sc, &sim, &report, from_ns)?;
        let table = format_table(&report);
        std::fs::write(dir.join("results.txt"), &table).map_err(|source| RunError::Dir {
            path: dir.join("results.txt"),
            source,
        })?;
    }
    Ok(report)
}

fn reduction(base: f64, x: f64) -> String {
    if base > 0.0 && base.is_finite() && x.is_finite() {
        format!("{:+.2}%", -100.0 * (base - x) / base)
    } else {
        "n/a".into()
    }
}

/// The paper's table (baseline vs variants, with reductions vs the first variant) plus gate
/// and attitude-error rows.
pub fn format_table(r: &RunReport) -> String {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "Scenario `{}`: {} cameras, {:.0} s, seed {}, tau = {} s, scored after {} s warm-up",
        r.scenario, r.n_cameras, r.duration_s, r.seed, r.tau_s, r.warmup_s
    );
    let _ = writeln!(
        s,
        "Frames {}, target visible {}, true detections {}, false detections {}",
        r.sim.frames, r.sim.visible, r.sim.true_detections, r.sim.false_detections
    );
    let base = &r.variants[0];
    let _ = write!(s, "\n{:<36}", "Metric");
    for (i, v) in r.variants.iter().enumerate() {
        let _ = write!(s, " {:>14}", v.name);
        if i > 0 {
            let _ = write!(s, " {:>10}", "change");
        }
    }
    let _ = writeln!(s);

    for (label, f) in METRIC_ROWS {
        let _ = write!(s, "{label:<36}");
        for (i, v) in r.variants.iter().enumerate() {
            let _ = write!(s, " {:>14.3}", f(&v.score));
            if i > 0 {
                let _ = write!(s, " {:>10}", reduction(f(&base.score), f(&v.score)));
            }
        }
        let _ = writeln!(s);
    }
    let _ = write!(s, "{:<36}", "Attitude-error est. RMS (deg)");
    for (i, v) in r.variants.iter().enumerate() {
        let n = v.attitude_rms_deg.len().max(1) as f64;
        let rms = (v.attitude_rms_deg.iter().map(|(_, x)| x * x).sum::<f64>() / n).sqrt();
        let _ = write!(s, " {rms:>14.3}");
        if i > 0 {
            let _ = write!(s, " {:>10}", "");
        }
    }
    let _ = writeln!(s);
    let _ = writeln!(s, "\nGate accounting of false detections (accepted / soft / rejected or not selected, of total):");
    for v in &r.variants {
        let f = v.false_detections;
        let _ = writeln!(
            s,
            "  {:<22} {} / {} / {} of {}{}",
            v.name,
            f.accepted,
            f.soft,
            f.rejected_or_unused,
            f.total,
            if f.accepted == 0 {
                "  (none accepted)"
            } else {
                ""
            }
        );
    }
    let _ = writeln!(
        s,
        "\nPer-camera gate counters (accepted / soft / rejected / frames):"
    );
    for v in &r.variants {
        let cams: Vec<String> = v
            .replay
            .camera_ids
            .iter()
            .zip(&v.replay.camera_counters)
            .map(|(id, c): (_, &CameraCounters)| {
                format!(
                    "{id}: {}/{}/{}/{}",
                    c.accepted, c.soft, c.rejected, c.observations
                )
            })
            .collect();
        let extra = match v.replay.drag {
            Some(d) => format!("  k_d = {d:.3}/s"),
            None => String::new(),
        };
        let _ = writeln!(s, "  {:<22} {}{}", v.name, cams.join("  "), extra);
    }
    if let Some(t) = r.variants.iter().find_map(|v| v.targets.as_ref()) {
        let n = t.targets.len();
        let _ = writeln!(
            s,
            "\nMulti-target ({n} UAV targets; the fusion center tracks one; GOSPA c = 10 m, p = 2, per estimate time):"
        );
        let _ = writeln!(
            s,
            "  {:<22} {:>10} {:>8} {:>8} {:>8} {:>12}",
            "variant", "GOSPA (m)", "missed", "false", "ID sw.", "target 0 (m)"
        );
        for v in &r.variants {
            let Some(t) = &v.targets else { continue };
            let main = t.targets.iter().find(|x| x.target == 0);
            let _ = writeln!(
                s,
                "  {:<22} {:>10.3} {:>8} {:>8} {:>8} {:>12.3}",
                v.name,
                t.gospa.mean_d().unwrap_or(f64::NAN),
                t.gospa.total_missed(),
                t.gospa.total_false(),
                t.id_switches,
                main.map_or(f64::NAN, |m| m.score.mean)
            );
        }
    }
    s.push_str(&crate::multirun::format_multi_table(r));
    s
}
