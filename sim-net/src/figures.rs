//! Builds the paper's figures of a run from the simulation and the replays.

use crate::plots::{write_figures, FigureInput, PlotError, SeriesXyz, VariantPlot};
use crate::run::{attitude_errors_deg, RunReport};
use crate::scenario::Scenario;
use crate::score::prediction_errors;
use crate::simulate::SimOutput;
use std::path::{Path, PathBuf};

/// Writes trajectory, cumulative-error and attitude-error figures into `dir`.
pub fn write(
    dir: &Path,
    sc: &Scenario,
    sim: &SimOutput,
    report: &RunReport,
    from_ns: i64,
) -> Result<Vec<PathBuf>, PlotError> {
    let t0 = sim.truth.span().map_or(0, |s| s.0);
    let secs = |t: i64| (t - t0) as f64 * 1e-9;
    let truth = SeriesXyz {
        t_s: sim.truth.samples().iter().map(|s| secs(s.t_ns)).collect(),
        p: sim.truth.samples().iter().map(|s| s.p).collect(),
    };
    let cameras: Vec<(String, [f64; 3])> = sim
        .cameras
        .iter()
        .map(|c| (c.id.clone(), c.position.into()))
        .collect();
    let variants: Vec<VariantPlot> = report
        .variants
        .iter()
        .map(|v| {
            let rows: Vec<_> = v.replay.steps.iter().map(|s| s.row).collect();
            let errors = prediction_errors(&sim.truth, &rows, from_ns);
            let mut acc = 0.0;
            let mut cumulative = Vec::with_capacity(errors.len());
            for w in errors.windows(2) {
                acc += w[0].1 * (w[1].0 - w[0].0) as f64 * 1e-9;
                cumulative.push((secs(w[1].0), acc));
            }
            VariantPlot {
                name: v.name.clone(),
                estimates: SeriesXyz {
                    t_s: rows.iter().map(|r| secs(r.t_ns)).collect(),
                    p: rows.iter().map(|r| r.p).collect(),
                },
                cumulative_error: cumulative,
                attitude_error_deg: attitude_errors_deg(sim, &v.replay, t0),
            }
        })
        .collect();
    write_figures(
        dir,
        &FigureInput {
            title: &sc.name,
            truth: &truth,
            cameras: &cameras,
            variants: &variants,
        },
    )
}
