//! `sim-net suite`: the scenario suite (`sim-net/scenarios/suite/`) that checks the filter's
//! defaults on flights they were not tuned on. Per scenario: the baseline and the default tilt
//! filter, the *oracle* (the best fixed-process-noise tilt filter, found by a grid search
//! against truth) and the *tuned* filter (`fusion-center tune`'s choice from the observations
//! alone), all on the same simulated data.

use crate::scenario::{Scenario, ScenarioError};
use crate::score::{score, Score};
use crate::simulate::simulate;
use fusion_center::config::{ImmConfig, ManeuverModel};
use fusion_center::replay::{replay, ReplayOptions};
use fusion_center::tune::{tune, TuneError, TuneGrid};
use fusion_center::FilterConfig;
use protocol::Observation;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use thiserror::Error;

/// Jerk PSDs (m²/s⁵, the same on every axis, no adaptation) of the oracle's grid search.
pub const ORACLE_GRID: [f64; 14] = [
    0.1, 0.2, 0.35, 0.5, 0.75, 1.0, 1.5, 2.0, 3.0, 5.0, 8.0, 12.0, 20.0, 35.0,
];

/// A suite run that could not complete.
#[derive(Debug, Error)]
pub enum SuiteError {
    /// A scenario file is unusable.
    #[error(transparent)]
    Scenario(#[from] ScenarioError),
    /// Reading the folder or writing the outputs failed.
    #[error("{path}: {source}")]
    Io {
        /// File or folder.
        path: PathBuf,
        /// Cause.
        source: std::io::Error,
    },
    /// The folder holds no scenario.
    #[error("{0}: no scenario files (*.toml)")]
    Empty(PathBuf),
    /// A filter configuration was refused.
    #[error("scenario `{scenario}`: {source}")]
    Filter {
        /// Scenario name.
        scenario: String,
        /// What went wrong.
        source: fusion_center::InvalidConfig,
    },
    /// The oracle's grid of process noises has no entry.
    #[error("scenario `{0}`: the oracle grid is empty")]
    EmptyOracleGrid(String),
    /// The worker thread running a scenario panicked.
    #[error("scenario `{0}`: the worker running it failed")]
    Worker(String),
    /// Tuning failed.
    #[error("scenario `{scenario}`: tuning: {source}")]
    Tune {
        /// Scenario name.
        scenario: String,
        /// Cause.
        source: TuneError,
    },
}

/// One scenario's row of `suite.csv`.
#[derive(Debug, Clone, PartialEq)]
pub struct SuiteRow {
    /// Scenario name.
    pub scenario: String,
    /// RMS of the truth's acceleration over the scored span (m/s²).
    pub accel_rms_mps2: f64,
    /// Number of cameras.
    pub cameras: usize,
    /// Baseline (default filter, no tilt).
    pub baseline: Score,
    /// Default tilt filter.
    pub tilt: Score,
    /// Best fixed-PSD tilt filter (by mean error).
    pub oracle: Score,
    /// Its jerk PSD.
    pub oracle_jerk_psd: f64,
    /// The tilt filter tuned without truth.
    pub tuned: Option<Score>,
    /// The tuned settings: horizontal and vertical PSD, adaptation switch and model.
    pub tuned_settings: Option<fusion_center::tune::Candidate>,
    /// The maneuver model the configuration does not select (the IMM bank or the adaptive
    /// single filter), run as the measured alternative.
    pub other_model: ManeuverModel,
    /// Its baseline.
    pub other_baseline: Score,
    /// Its tilt filter.
    pub other_tilt: Score,
}

impl SuiteRow {
    /// E_cum reduction of the default tilt filter over the baseline (%).
    pub fn tilt_gain_percent(&self) -> f64 {
        100.0 * (self.baseline.e_cum - self.tilt.e_cum) / self.baseline.e_cum
    }
    /// How much worse the default tilt filter's mean is than the oracle's (%).
    pub fn tilt_vs_oracle_percent(&self) -> f64 {
        100.0 * (self.tilt.mean - self.oracle.mean) / self.oracle.mean
    }
    /// How much worse the other model's tilt mean is than the oracle's (%).
    pub fn other_vs_oracle_percent(&self) -> f64 {
        100.0 * (self.other_tilt.mean - self.oracle.mean) / self.oracle.mean
    }
    /// E_cum reduction of the other model's tilt filter over its baseline (%).
    pub fn other_gain_percent(&self) -> f64 {
        100.0 * (self.other_baseline.e_cum - self.other_tilt.e_cum) / self.other_baseline.e_cum
    }
    /// The same for the tuned filter.
    pub fn tuned_vs_oracle_percent(&self) -> Option<f64> {
        self.tuned
            .as_ref()
            .map(|t| 100.0 * (t.mean - self.oracle.mean) / self.oracle.mean)
    }
}

/// What a suite run does.
#[derive(Debug, Clone)]
pub struct SuiteOptions {
    /// Override of every scenario's duration (s).
    pub duration_s: Option<f64>,
    /// Run `fusion-center tune` per scenario (the slowest part).
    pub tune: bool,
    /// The oracle's grid.
    pub oracle_grid: Vec<f64>,
    /// Worker threads (scenarios run in parallel).
    pub threads: usize,
    /// A filter configuration used instead of each scenario's own `[filter]` table (a user's
    /// `fusion.toml` checked on the suite).
    pub filter: Option<FilterConfig>,
    /// The IMM bank (the default filter, or the alternative `other_*` columns of a
    /// configuration with `model = "adaptive"`); `None` keeps the configuration's
    /// `[filter.process.imm]`.
    pub imm: Option<ImmConfig>,
}

impl Default for SuiteOptions {
    fn default() -> Self {
        Self {
            duration_s: None,
            tune: true,
            oracle_grid: ORACLE_GRID.to_vec(),
            threads: 2,
            filter: None,
            imm: None,
        }
    }
}

/// The scenario files of a folder, sorted by name.
pub fn scenario_files(dir: &Path) -> Result<Vec<PathBuf>, SuiteError> {
    let io = |source| SuiteError::Io {
        path: dir.to_path_buf(),
        source,
    };
    let mut files = Vec::new();
    for entry in std::fs::read_dir(dir).map_err(io)? {
        let path = entry.map_err(io)?.path();
        if path.extension().is_some_and(|e| e == "toml") {
            files.push(path);
        }
    }
    files.sort();
    if files.is_empty() {
        return Err(SuiteError::Empty(dir.to_path_buf()));
    }
    Ok(files)
}

fn run_filter(
    sc: &Scenario,
    obs: &[Observation],
    cfg: &FilterConfig,
    truth: &crate::truth::TruthSeries,
    from_ns: i64,
) -> Result<Score, SuiteError> {
    let out = replay(obs, cfg, ReplayOptions::default()).map_err(|source| SuiteError::Filter {
        scenario: sc.name.clone(),
        source,
    })?;
    let rows: Vec<_> = out.steps.iter().map(|s| s.row).collect();
    Ok(score(truth, &rows, from_ns))
}

/// Runs one scenario of the suite.
pub fn run_one(sc: &Scenario, opts: &SuiteOptions) -> Result<SuiteRow, SuiteError> {
    let sim = simulate(sc, |_| {});
    let t0 = sim.truth.span().map_or(0, |s| s.0);
    let from_ns = t0 + (sc.warmup_s * 1e9) as i64;
    let obs: Vec<Observation> = sim.records.iter().map(|r| r.observation.clone()).collect();
    let (mut ss, mut n) = (0.0, 0usize);
    for s in sim.truth.samples().iter().filter(|s| s.t_ns >= from_ns) {
        ss += s.a.iter().map(|a| a * a).sum::<f64>();
        n += 1;
    }
    let mut tilt_cfg = FilterConfig {
        use_tilt: true,
        ..opts.filter.clone().unwrap_or_else(|| sc.filter.clone())
    };
    if let Some(imm) = &opts.imm {
        tilt_cfg.process.imm = imm.clone();
    }
    let baseline = run_filter(sc, &obs, &tilt_cfg.clone().baseline(), &sim.truth, from_ns)?;
    let tilt = run_filter(sc, &obs, &tilt_cfg, &sim.truth, from_ns)?;
    let mut oracle: Option<(f64, Score)> = None;
    for &q in &opts.oracle_grid {
        let mut cfg = tilt_cfg.clone();
        cfg.process.jerk_psd = q;
        cfg.process.jerk_psd_vertical = q;
        cfg.process.adaptive.enabled = false;
        // The oracle is one fixed-PSD filter, whatever the configured model.
        cfg.process.model = ManeuverModel::Adaptive;
        let s = run_filter(sc, &obs, &cfg, &sim.truth, from_ns)?;
        if oracle.as_ref().is_none_or(|(_, o)| s.mean < o.mean) {
            oracle = Some((q, s));
        }
    }
    let Some((oracle_jerk_psd, oracle)) = oracle else {
        return Err(SuiteError::EmptyOracleGrid(sc.name.clone()));
    };
    let (tuned, tuned_settings) = if opts.tune {
        let report = tune(&obs, &tilt_cfg, &TuneGrid::default(), |_, _| {}).map_err(|source| {
            SuiteError::Tune {
                scenario: sc.name.clone(),
                source,
            }
        })?;
        let c = report.best.candidate;
        (
            Some(run_filter(sc, &obs, &report.config, &sim.truth, from_ns)?),
            Some(c),
        )
    } else {
        (None, None)
    };
    let mut other_cfg = tilt_cfg.clone();
    other_cfg.process.model = match tilt_cfg.process.model {
        ManeuverModel::Adaptive => ManeuverModel::ImmShared,
        ManeuverModel::Imm | ManeuverModel::ImmShared => ManeuverModel::Adaptive,
    };
    let other_baseline = run_filter(sc, &obs, &other_cfg.clone().baseline(), &sim.truth, from_ns)?;
    let other_tilt = run_filter(sc, &obs, &other_cfg, &sim.truth, from_ns)?;
    Ok(SuiteRow {
        other_model: other_cfg.process.model,
        other_baseline,
        other_tilt,
        scenario: sc.name.clone(),
        accel_rms_mps2: (ss / n.max(1) as f64).sqrt(),
        cameras: sc.cameras.len(),
        baseline,
        tilt,
        oracle,
        oracle_jerk_psd,
        tuned,
        tuned_settings,
    })
}

/// Runs every scenario of `dir` (in parallel over `opts.threads`), in file-name order.
pub fn run_suite(
    dir: &Path,
    opts: &SuiteOptions,
    progress: impl Fn(&str) + Sync,
) -> Result<Vec<SuiteRow>, SuiteError> {
    let mut scenarios = Vec::new();
    for f in scenario_files(dir)? {
        let mut sc = Scenario::load(&f)?;
        if let Some(d) = opts.duration_s {
            sc.duration_s = d;
        }
        sc.validate().map_err(|source| ScenarioError::Invalid {
            path: f.display().to_string(),
            source,
        })?;
        scenarios.push(sc);
    }
    let next = std::sync::atomic::AtomicUsize::new(0);
    let results: Vec<std::sync::Mutex<Option<Result<SuiteRow, SuiteError>>>> = scenarios
        .iter()
        .map(|_| std::sync::Mutex::new(None))
        .collect();
    std::thread::scope(|s| {
        for _ in 0..opts.threads.max(1) {
            s.spawn(|| loop {
                let k = next.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                let Some(sc) = scenarios.get(k) else { break };
                let r = run_one(sc, opts);
                progress(&sc.name);
                if let Ok(mut slot) = results[k].lock() {
                    *slot = Some(r);
                }
            });
        }
    });
    let mut rows = Vec::new();
    for (slot, sc) in results.into_iter().zip(&scenarios) {
        let r = slot
            .into_inner()
            .ok()
            .flatten()
            .ok_or_else(|| SuiteError::Worker(sc.name.clone()))?;
        rows.push(r?);
    }
    Ok(rows)
}

/// The columns of `suite.csv`.
pub const SUITE_HEADER: &str = "scenario,accel_rms_mps2,cameras,baseline_mean_m,tilt_mean_m,oracle_tilt_mean_m,oracle_jerk_psd,tuned_tilt_mean_m,tuned_jerk_psd,tuned_jerk_psd_vertical,tuned_adaptive,tuned_model,baseline_ecum_ms,tilt_ecum_ms,tilt_gain_percent,tilt_vs_oracle_percent,tuned_vs_oracle_percent,other_model,other_baseline_mean_m,other_tilt_mean_m,other_tilt_ecum_ms,other_gain_percent,other_vs_oracle_percent";

fn opt(v: Option<f64>) -> String {
    v.map(|x| format!("{x:.4}")).unwrap_or_default()
}

/// `suite.csv` text.
pub fn format_csv(rows: &[SuiteRow]) -> String {
    let mut s = String::from(SUITE_HEADER);
    s.push('\n');
    for r in rows {
        let (tq, tv, ta, tm) = match r.tuned_settings {
            Some(c) => (
                format!("{}", c.jerk_psd),
                format!("{}", c.jerk_psd_vertical),
                c.adaptive.to_string(),
                c.model.name().to_string(),
            ),
            None => Default::default(),
        };
        let _ = writeln!(
            s,
            "{},{:.3},{},{:.4},{:.4},{:.4},{},{},{},{},{},{},{:.3},{:.3},{:.2},{:.2},{},{},{:.4},{:.4},{:.3},{:.2},{:.2}",
            r.scenario,
            r.accel_rms_mps2,
            r.cameras,
            r.baseline.mean,
            r.tilt.mean,
            r.oracle.mean,
            r.oracle_jerk_psd,
            opt(r.tuned.as_ref().map(|t| t.mean)),
            tq,
            tv,
            ta,
            tm,
            r.baseline.e_cum,
            r.tilt.e_cum,
            r.tilt_gain_percent(),
            r.tilt_vs_oracle_percent(),
            opt(r.tuned_vs_oracle_percent()),
            r.other_model.name(),
            r.other_baseline.mean,
            r.other_tilt.mean,
            r.other_tilt.e_cum,
            r.other_gain_percent(),
            r.other_vs_oracle_percent(),
        );
    }
    s
}

/// The printed table.
pub fn format_table(rows: &[SuiteRow]) -> String {
    let mut s = String::new();
    let other = rows.first().map_or("other", |r| r.other_model.name());
    let (other_gain, other_orc) = (format!("{other} gain"), format!("{other}/orc"));
    let _ = writeln!(
        s,
        "{:<24} {:>6} {:>4} {:>9} {:>9} {:>9} {:>7} {:>9} {:>10} {:>8} {:>9} {:>9} {:>9} {:>13} {:>12}",
        "scenario",
        "a_rms",
        "cams",
        "baseline",
        "tilt",
        "oracle",
        "q_orc",
        "tuned",
        "tuned as",
        "gain",
        "tilt/orc",
        "tuned/orc",
        other,
        other_gain,
        other_orc
    );
    for r in rows {
        let _ = writeln!(
            s,
            "{:<24} {:>6.2} {:>4} {:>9.3} {:>9.3} {:>9.3} {:>7} {:>9} {:>10} {:>7.1}% {:>+8.1}% {:>9} {:>9.3} {:>12.1}% {:>+11.1}%",
            r.scenario,
            r.accel_rms_mps2,
            r.cameras,
            r.baseline.mean,
            r.tilt.mean,
            r.oracle.mean,
            r.oracle_jerk_psd,
            r.tuned
                .as_ref()
                .map_or("-".into(), |t| format!("{:.3}", t.mean)),
            r.tuned_settings.map_or("-", |c| c.model.name()),
            r.tilt_gain_percent(),
            r.tilt_vs_oracle_percent(),
            r.tuned_vs_oracle_percent()
                .map_or("-".into(), |x| format!("{x:+.1}%")),
            r.other_tilt.mean,
            r.other_gain_percent(),
            r.other_vs_oracle_percent(),
        );
    }
    let _ = writeln!(
        s,
        "(mean 0.5 s-prediction error in m; gain = E_cum cut of tilt vs baseline; tilt/orc, tuned/orc = mean vs the oracle; {other} = the maneuver model the configuration does not select, its gain over its own baseline and its mean vs the oracle)"
    );
    s
}
