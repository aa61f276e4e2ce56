//! The stable file interface: observations, truth and estimates CSV files.
//!
//! These formats are exchanged with tools outside tiltfuse; their headers are fixed. Empty
//! fields mean "not measured". Every malformed row is an error naming its line and column.

use crate::ids::{CameraId, CaptureTime, Seq};
use crate::observation::{Detection, Measured, Observation};
use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};
use thiserror::Error;

mod multi;
pub use multi::{
    estimate_header_with_track, read_estimate_tracks, read_truth_targets, truth_header_with_target,
    TrackRow, ESTIMATE_TRACK_COLUMN, SINGLE_TARGET, TRUTH_TARGET_COLUMN,
};

/// Header of the observations CSV (one row per detection, rows in arrival order). Files are
/// written with the two trailing [`OBSERVATION_PITCH_ABS_COLUMNS`]; files without them (the
/// original 22 columns) stay valid input.
pub const OBSERVATION_HEADER: [&str; 22] = [
    "t_capture_ns",
    "t_arrival_ns",
    "camera",
    "seq",
    "cam_x_m",
    "cam_y_m",
    "cam_z_m",
    "cam_qw",
    "cam_qx",
    "cam_qy",
    "cam_qz",
    "az_rad",
    "el_rad",
    "range_m",
    "roll_rad",
    "pitch_rad",
    "sigma_az_rad",
    "sigma_el_rad",
    "sigma_range_m",
    "sigma_roll_rad",
    "sigma_pitch_rad",
    "confidence",
];

/// Optional trailing columns of the observations CSV: the magnitude-only image pitch.
pub const OBSERVATION_PITCH_ABS_COLUMNS: [&str; 2] = ["pitch_abs_rad", "sigma_pitch_abs_rad"];

/// Optional last column of the observations CSV, after [`OBSERVATION_PITCH_ABS_COLUMNS`]: the
/// detection's class (`uav`, `bird`, `unknown`; [`crate::ObjectClass::as_str`]). Files
/// without it read every detection as `uav`, which is what their detectors found.
pub const OBSERVATION_CLASS_COLUMN: &str = "class";

/// The observations header as written: [`OBSERVATION_HEADER`], then
/// [`OBSERVATION_PITCH_ABS_COLUMNS`], then [`OBSERVATION_CLASS_COLUMN`].
pub fn observation_header_written() -> Vec<&'static str> {
    OBSERVATION_HEADER
        .iter()
        .chain(OBSERVATION_PITCH_ABS_COLUMNS.iter())
        .copied()
        .chain(std::iter::once(OBSERVATION_CLASS_COLUMN))
        .collect()
}

/// Header of the truth CSV.
pub const TRUTH_HEADER: [&str; 10] = [
    "t_ns", "x_m", "y_m", "z_m", "vx_mps", "vy_mps", "vz_mps", "ax_mps2", "ay_mps2", "az_mps2",
];

/// Header of the estimates CSV.
pub const ESTIMATE_HEADER: [&str; 17] = [
    "t_ns",
    "x_m",
    "y_m",
    "z_m",
    "vx_mps",
    "vy_mps",
    "vz_mps",
    "ax_mps2",
    "ay_mps2",
    "az_mps2",
    "pred_t_ns",
    "pred_x_m",
    "pred_y_m",
    "pred_z_m",
    "sigma_x_m",
    "sigma_y_m",
    "sigma_z_m",
];

/// Errors reading or writing the CSV files.
#[derive(Debug, Error)]
pub enum FileError {
    /// The file could not be opened, read or written.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// The header row differs from the specified one.
    #[error("{path}: line 1: header must be `{expected}`, found `{found}`")]
    Header {
        /// The file.
        path: PathBuf,
        /// Expected header.
        expected: String,
        /// Header found.
        found: String,
    },
    /// A row is malformed.
    #[error("{path}: line {line}, column `{column}`: {message}")]
    Row {
        /// The file.
        path: PathBuf,
        /// 1-based line number.
        line: u64,
        /// Column name.
        column: String,
        /// What is wrong.
        message: String,
    },
    /// A truth file of several targets (`target_id`) given where one target is scored.
    #[error("{path}: holds {targets} targets (column `target_id`); this reader takes one")]
    MultipleTargets {
        /// The file.
        path: PathBuf,
        /// How many targets it holds.
        targets: usize,
    },
    /// The CSV layer failed (e.g. wrong number of fields).
    #[error("{path}: {source}")]
    Csv {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: csv::Error,
    },
}

/// An observation with the time it arrived (ns since the epoch).
#[derive(Debug, Clone, PartialEq)]
pub struct ObservationRecord {
    /// Arrival time at the fusion center (diagnostic; ordering uses capture time).
    pub t_arrival_ns: i64,
    /// The observation.
    pub observation: Observation,
}

/// One truth sample.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TruthSample {
    /// Time (ns).
    pub t_ns: i64,
    /// Position (m).
    pub p: [f64; 3],
    /// Velocity (m/s).
    pub v: [f64; 3],
    /// Acceleration (m/s²).
    pub a: [f64; 3],
}

/// One row of an estimates file.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EstimateRow {
    /// Time of the estimate (ns).
    pub t_ns: i64,
    /// Position (m).
    pub p: [f64; 3],
    /// Velocity (m/s).
    pub v: [f64; 3],
    /// Acceleration (m/s²).
    pub a: [f64; 3],
    /// Time of the prediction (ns).
    pub pred_t_ns: i64,
    /// Predicted position (m).
    pub pred_p: [f64; 3],
    /// Standard deviation of the estimated position (m).
    pub sigma_p: [f64; 3],
}

impl From<&crate::TrackEstimate> for EstimateRow {
    /// The estimates-file row of a track: state, prediction and position standard deviations.
    fn from(t: &crate::TrackEstimate) -> Self {
        let (s, c) = (&t.state, &t.covariance);
        let sd = |k: usize| c.get(k).copied().unwrap_or(f64::NAN).max(0.0).sqrt();
        EstimateRow {
            t_ns: t.t_ns,
            p: [s[0], s[1], s[2]],
            v: [s[3], s[4], s[5]],
            a: [s[6], s[7], s[8]],
            pred_t_ns: t.pred_t_ns,
            pred_p: t.pred_position,
            sigma_p: [sd(0), sd(10), sd(20)],
        }
    }
}

struct RowReader<'a> {
    path: &'a Path,
    line: u64,
    record: &'a csv::StringRecord,
    header: &'a [&'a str],
}

impl RowReader<'_> {
    fn err(&self, col: usize, message: impl Into<String>) -> FileError {
        FileError::Row {
            path: self.path.to_path_buf(),
            line: self.line,
            column: self.header[col].to_string(),
            message: message.into(),
        }
    }
    fn raw(&self, col: usize) -> &str {
        self.record.get(col).unwrap_or("").trim()
    }
    fn opt_f64(&self, col: usize) -> Result<Option<f64>, FileError> {
        let s = self.raw(col);
        if s.is_empty() {
            return Ok(None);
        }
        let v: f64 = s
            .parse()
            .map_err(|_| self.err(col, format!("`{s}` is not a number")))?;
        if !v.is_finite() {
            return Err(self.err(col, format!("`{s}` is not finite")));
        }
        Ok(Some(v))
    }
    fn f64(&self, col: usize) -> Result<f64, FileError> {
        self.opt_f64(col)?
            .ok_or_else(|| self.err(col, "required value is empty"))
    }
    fn i64(&self, col: usize) -> Result<i64, FileError> {
        let s = self.raw(col);
        s.parse()
            .map_err(|_| self.err(col, format!("`{s}` is not an integer")))
    }
    fn u64(&self, col: usize) -> Result<u64, FileError> {
        let s = self.raw(col);
        s.parse()
            .map_err(|_| self.err(col, format!("`{s}` is not a non-negative integer")))
    }
    fn measured(&self, col: usize, sigma_col: usize) -> Result<Option<Measured>, FileError> {
        match (self.opt_f64(col)?, self.opt_f64(sigma_col)?) {
            (None, None) => Ok(None),
            (Some(v), Some(s)) => Ok(Some(Measured::new(v, s))),
            (Some(_), None) => Err(self.err(sigma_col, "value given without its sigma")),
            (None, Some(_)) => Err(self.err(col, "sigma given without its value")),
        }
    }
}

/// Opens a CSV whose header must be one of `headers`; returns which one it is.
fn open_reader_any(
    path: &Path,
    headers: &[&[&str]],
) -> Result<(csv::Reader<File>, usize), FileError> {
    let file = File::open(path).map_err(|source| FileError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    let mut reader = csv::ReaderBuilder::new()
        .has_headers(true)
        .flexible(false)
        .from_reader(file);
    let found = reader
        .headers()
        .map_err(|source| FileError::Csv {
            path: path.to_path_buf(),
            source,
        })?
        .clone();
    let found_fields: Vec<&str> = found.iter().map(str::trim).collect();
    match headers.iter().position(|h| found_fields == *h) {
        Some(k) => Ok((reader, k)),
        None => Err(FileError::Header {
            path: path.to_path_buf(),
            expected: headers
                .iter()
                .map(|h| h.join(","))
                .collect::<Vec<_>>()
                .join("` or `"),
            found: found_fields.join(","),
        }),
    }
}

fn for_each_row_of(
    path: &Path,
    mut reader: csv::Reader<File>,
    header: &[&str],
    mut f: impl FnMut(&RowReader) -> Result<(), FileError>,
) -> Result<(), FileError> {
    let mut record = csv::StringRecord::new();
    loop {
        match reader.read_record(&mut record) {
            Ok(false) => return Ok(()),
            Ok(true) => {}
            Err(source) => {
                return Err(FileError::Csv {
                    path: path.to_path_buf(),
                    source,
                })
            }
        }
        let line = record.position().map_or(0, |p| p.line());
        f(&RowReader {
            path,
            line,
            record: &record,
            header,
        })?;
    }
}

/// Reads an observations CSV, in file (arrival) order; rows are validated as observations.
///
/// Consecutive rows with the same `(t_capture_ns, camera, seq, t_arrival_ns)` form one message
/// (one row per detection, or a single row with empty measurement fields for a frame without
/// detections; an empty row inside a message with other rows is an error). A row that repeats
/// an earlier message's key after other rows, or the same frame with another arrival time,
/// starts a new message: a repeated delivery, which the replay counts and drops as a duplicate.
pub fn read_observations(path: &Path) -> Result<Vec<ObservationRecord>, FileError> {
    let mut out: Vec<ObservationRecord> = Vec::new();
    let written = observation_header_written();
    let with_pitch_abs = &written[..written.len() - 1];
    let headers: [&[&str]; 3] = [&OBSERVATION_HEADER, with_pitch_abs, &written];
    let (reader, which) = open_reader_any(path, &headers)?;
    let header = headers[which];
    for_each_row_of(path, reader, header, |r| {
        let t_capture = CaptureTime(r.i64(0)?);
        let t_arrival_ns = r.i64(1)?;
        let camera = CameraId::new(r.raw(2));
        let seq = Seq(r.u64(3)?);
        let cam_position = [r.f64(4)?, r.f64(5)?, r.f64(6)?];
        let world_from_cam = [r.f64(7)?, r.f64(8)?, r.f64(9)?, r.f64(10)?];
        let az = r.measured(11, 16)?;
        let el = r.measured(12, 17)?;
        let range = r.measured(13, 18)?;
        let roll = r.measured(14, 19)?;
        let pitch = r.measured(15, 20)?;
        let confidence = r.opt_f64(21)?;
        let pitch_abs = if which >= 1 {
            r.measured(22, 23)?
        } else {
            None
        };
        let class = match (which, r.raw(24)) {
            (2, "") | (0 | 1, _) => None,
            (_, name) => Some(
                crate::ObjectClass::parse(name)
                    .ok_or_else(|| r.err(24, format!("`{name}` is not uav, bird or unknown")))?,
            ),
        };
        let detection = match (az, el) {
            (Some(az), Some(el)) => Some(Detection {
                az,
                el,
                range,
                roll,
                pitch,
                pitch_abs,
                confidence: confidence.unwrap_or(1.0),
                class: class.unwrap_or(crate::ObjectClass::Uav),
            }),
            (None, None)
                if range.is_none()
                    && roll.is_none()
                    && pitch.is_none()
                    && pitch_abs.is_none()
                    && class.is_none() =>
            {
                None
            }
            (None, _) => return Err(r.err(11, "a detection needs az and el")),
            (Some(_), None) => return Err(r.err(12, "a detection needs az and el")),
        };
        let same_message = out.last_mut().filter(|last| {
            let o = &last.observation;
            last.t_arrival_ns == t_arrival_ns
                && o.t_capture == t_capture
                && o.camera == camera
                && o.seq == seq
        });
        if let Some(last) = same_message {
            // A message with no detections was read from its one empty row.
            match detection {
                Some(d) if !last.observation.detections.is_empty() => {
                    last.observation.detections.push(d)
                }
                _ => return Err(r.err(11, "an empty row shares its message with other rows")),
            }
        } else {
            out.push(ObservationRecord {
                t_arrival_ns,
                observation: Observation {
                    camera,
                    seq,
                    t_capture,
                    cam_position,
                    world_from_cam,
                    detections: detection.into_iter().collect(),
                },
            });
        }
        if let Some(last) = out.last() {
            last.observation
                .validate()
                .map_err(|e| r.err(0, format!("invalid observation: {e}")))?;
        }
        Ok(())
    })?;
    Ok(out)
}

fn create(path: &Path) -> Result<BufWriter<File>, FileError> {
    File::create(path)
        .map(BufWriter::new)
        .map_err(|source| FileError::Io {
            path: path.to_path_buf(),
            source,
        })
}

fn opt(v: Option<f64>) -> String {
    v.map(|x| x.to_string()).unwrap_or_default()
}

/// Writes CSV rows to a file; values are printed in Rust's shortest round-trip form so that a
/// re-read gives the same bits and identical runs give identical bytes.
pub struct CsvWriter {
    path: PathBuf,
    out: BufWriter<File>,
}

impl CsvWriter {
    fn create(path: &Path, header: &[&str]) -> Result<Self, FileError> {
        let mut w = CsvWriter {
            path: path.to_path_buf(),
            out: create(path)?,
        };
        w.line(&header.join(","))?;
        Ok(w)
    }
    fn line(&mut self, s: &str) -> Result<(), FileError> {
        writeln!(self.out, "{s}").map_err(|source| FileError::Io {
            path: self.path.clone(),
            source,
        })
    }
    /// Opens an observations CSV for writing.
    pub fn observations(path: &Path) -> Result<Self, FileError> {
        Self::create(path, &observation_header_written())
    }
    /// Opens a truth CSV for writing.
    pub fn truth(path: &Path) -> Result<Self, FileError> {
        Self::create(path, &TRUTH_HEADER)
    }
    /// Opens an estimates CSV for writing.
    pub fn estimates(path: &Path) -> Result<Self, FileError> {
        Self::create(path, &ESTIMATE_HEADER)
    }
    /// Appends one observation (one row per detection, one empty row when it has none).
    pub fn write_observation(&mut self, rec: &ObservationRecord) -> Result<(), FileError> {
        let o = &rec.observation;
        let prefix = format!(
            "{},{},{},{},{},{},{},{},{},{},{}",
            o.t_capture.ns(),
            rec.t_arrival_ns,
            o.camera,
            o.seq.0,
            o.cam_position[0],
            o.cam_position[1],
            o.cam_position[2],
            o.world_from_cam[0],
            o.world_from_cam[1],
            o.world_from_cam[2],
            o.world_from_cam[3]
        );
        if o.detections.is_empty() {
            return self.line(&format!("{prefix},,,,,,,,,,,,,,"));
        }
        for d in &o.detections {
            let v = |m: &Option<Measured>| opt(m.map(|m| m.value));
            let s = |m: &Option<Measured>| opt(m.map(|m| m.sigma));
            let row = format!(
                "{prefix},{},{},{},{},{},{},{},{},{},{},{},{},{},{}",
                d.az.value,
                d.el.value,
                v(&d.range),
                v(&d.roll),
                v(&d.pitch),
                d.az.sigma,
                d.el.sigma,
                s(&d.range),
                s(&d.roll),
                s(&d.pitch),
                d.confidence,
                v(&d.pitch_abs),
                s(&d.pitch_abs),
                d.class.as_str()
            );
            self.line(&row)?;
        }
        Ok(())
    }
    /// Appends one truth sample.
    pub fn write_truth(&mut self, t: &TruthSample) -> Result<(), FileError> {
        self.line(&truth_fields(t))
    }
    /// Appends one estimate row.
    pub fn write_estimate(&mut self, e: &EstimateRow) -> Result<(), FileError> {
        self.line(&estimate_fields(e))
    }
    /// Flushes buffered rows to disk.
    pub fn finish(mut self) -> Result<(), FileError> {
        self.out.flush().map_err(|source| FileError::Io {
            path: self.path.clone(),
            source,
        })
    }
}

/// The truth columns of one sample, comma-separated.
fn truth_fields(t: &TruthSample) -> String {
    format!(
        "{},{},{},{},{},{},{},{},{},{}",
        t.t_ns, t.p[0], t.p[1], t.p[2], t.v[0], t.v[1], t.v[2], t.a[0], t.a[1], t.a[2]
    )
}

/// The estimate columns of one row, comma-separated.
fn estimate_fields(e: &EstimateRow) -> String {
    format!(
        "{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{}",
        e.t_ns,
        e.p[0],
        e.p[1],
        e.p[2],
        e.v[0],
        e.v[1],
        e.v[2],
        e.a[0],
        e.a[1],
        e.a[2],
        e.pred_t_ns,
        e.pred_p[0],
        e.pred_p[1],
        e.pred_p[2],
        e.sigma_p[0],
        e.sigma_p[1],
        e.sigma_p[2]
    )
}

/// Writes a whole observations file.
pub fn write_observations(path: &Path, records: &[ObservationRecord]) -> Result<(), FileError> {
    let mut w = CsvWriter::observations(path)?;
    records.iter().try_for_each(|r| w.write_observation(r))?;
    w.finish()
}

/// Reads a truth CSV of one target; times must increase strictly. A `target_id` column is
/// accepted when it names one target (several: [`FileError::MultipleTargets`]; read them with
/// [`read_truth_targets`]).
pub fn read_truth(path: &Path) -> Result<Vec<TruthSample>, FileError> {
    let mut targets = read_truth_targets(path)?;
    match targets.len() {
        0 => Ok(Vec::new()),
        1 => Ok(targets.pop_first().map(|(_, v)| v).unwrap_or_default()),
        n => Err(FileError::MultipleTargets {
            path: path.to_path_buf(),
            targets: n,
        }),
    }
}

/// Reads an estimates CSV, in file order; a `track_id` column is accepted and left out (read
/// it with [`read_estimate_tracks`]).
pub fn read_estimates(path: &Path) -> Result<Vec<EstimateRow>, FileError> {
    Ok(read_estimate_tracks(path)?
        .into_iter()
        .map(|r| r.row)
        .collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tmp(name: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("tiltfuse-files-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        dir.join(name)
    }

    fn record(seq: u64, n_det: usize) -> ObservationRecord {
        ObservationRecord {
            t_arrival_ns: 1_000_000_500 + seq as i64,
            observation: Observation {
                camera: CameraId::new("cam1"),
                seq: Seq(seq),
                t_capture: CaptureTime(1_000_000_000 + seq as i64 * 33_333_333),
                cam_position: [0.5, -1.0, -2.0],
                world_from_cam: [
                    std::f64::consts::FRAC_1_SQRT_2,
                    0.0,
                    0.0,
                    std::f64::consts::FRAC_1_SQRT_2,
                ],
                detections: (0..n_det)
                    .map(|i| Detection {
                        az: Measured::new(0.1 * i as f64, 1e-3),
                        el: Measured::new(-0.01, 1e-3),
                        range: (i == 0).then(|| Measured::new(100.0, 2.0)),
                        roll: Some(Measured::new(0.3, 0.03)),
                        pitch: None,
                        pitch_abs: None,
                        confidence: 0.75,
                        class: crate::ObjectClass::Uav,
                    })
                    .collect(),
            },
        }
    }

    #[test]
    fn observations_round_trip_exactly() {
        let path = tmp("obs.csv");
        let recs = vec![record(1, 1), record(2, 0), record(3, 2)];
        write_observations(&path, &recs).unwrap();
        assert_eq!(read_observations(&path).unwrap(), recs);
    }

    #[test]
    fn pitch_magnitude_round_trips_in_the_trailing_columns() {
        let path = tmp("obs-abs.csv");
        let mut rec = record(4, 2);
        rec.observation.detections[1].pitch_abs = Some(Measured::new(0.25, 0.05));
        write_observations(&path, std::slice::from_ref(&rec)).unwrap();
        let text = std::fs::read_to_string(&path).unwrap();
        assert!(text
            .lines()
            .next()
            .unwrap()
            .ends_with(",confidence,pitch_abs_rad,sigma_pitch_abs_rad,class"));
        assert_eq!(read_observations(&path).unwrap(), vec![rec]);
    }

    #[test]
    fn the_class_round_trips_and_an_unknown_name_is_refused() {
        let path = tmp("obs-class.csv");
        let mut rec = record(5, 3);
        rec.observation.detections[1].class = crate::ObjectClass::Bird;
        rec.observation.detections[2].class = crate::ObjectClass::Unknown;
        write_observations(&path, std::slice::from_ref(&rec)).unwrap();
        let text = std::fs::read_to_string(&path).unwrap();
        assert!(
            text.contains(",bird\n") && text.contains(",unknown\n"),
            "{text}"
        );
        assert_eq!(read_observations(&path).unwrap(), vec![rec]);
        std::fs::write(&path, text.replace(",bird\n", ",plane\n")).unwrap();
        let err = read_observations(&path).unwrap_err().to_string();
        assert!(err.contains("line 3") && err.contains("`class`"), "{err}");
    }

    #[test]
    fn files_without_the_class_column_read_as_uav() {
        let path = tmp("obs-noclass.csv");
        let mut recs = vec![record(1, 1), record(2, 0), record(3, 2)];
        recs[2].observation.detections[1].pitch_abs = Some(Measured::new(0.25, 0.05));
        write_observations(&path, &recs).unwrap();
        keep_leading_columns(&path, 24);
        assert_eq!(read_observations(&path).unwrap(), recs);
    }

    #[test]
    fn files_without_the_pitch_magnitude_columns_stay_valid() {
        let path = tmp("obs-legacy.csv");
        let recs = vec![record(1, 1), record(2, 0), record(3, 2)];
        write_observations(&path, &recs).unwrap();
        // Drop the three trailing columns, as a file written before they existed.
        keep_leading_columns(&path, 22);
        assert_eq!(read_observations(&path).unwrap(), recs);
    }

    /// Rewrites a written observations file (all 25 columns) with only its first `keep`
    /// columns, as a file written before the later columns existed.
    fn keep_leading_columns(path: &Path, keep: usize) {
        let legacy: String = std::fs::read_to_string(path)
            .unwrap()
            .lines()
            .map(|l| {
                let cols: Vec<&str> = l.split(',').collect();
                assert_eq!(cols.len(), 25, "{l}");
                format!("{}\n", cols[..keep].join(","))
            })
            .collect();
        std::fs::write(path, legacy).unwrap();
    }

    #[test]
    fn malformed_row_names_line_and_column() {
        let path = tmp("bad.csv");
        write_observations(&path, &[record(1, 1)]).unwrap();
        let text = std::fs::read_to_string(&path).unwrap();
        let bad = text.replace(",0.75", ",abc");
        std::fs::write(&path, bad).unwrap();
        let err = read_observations(&path).unwrap_err().to_string();
        assert!(
            err.contains("line 2") && err.contains("confidence"),
            "{err}"
        );
    }

    #[test]
    fn repeated_deliveries_are_separate_messages() {
        let path = tmp("obs-dup.csv");
        let again = |r: &ObservationRecord, dt: i64| ObservationRecord {
            t_arrival_ns: r.t_arrival_ns + dt,
            ..r.clone()
        };
        let (empty, two) = (record(2, 0), record(3, 2));
        // The empty frame again right after itself, the two-detection frame after another one.
        let recs = vec![
            record(1, 1),
            empty.clone(),
            again(&empty, 7),
            two.clone(),
            record(4, 1),
            again(&two, 9),
        ];
        write_observations(&path, &recs).unwrap();
        assert_eq!(read_observations(&path).unwrap(), recs);
    }

    #[test]
    fn empty_row_inside_a_message_is_an_error() {
        let path = tmp("obs-empty-in.csv");
        write_observations(&path, &[record(3, 1)]).unwrap();
        let text = std::fs::read_to_string(&path).unwrap();
        let rows: Vec<&str> = text.lines().collect();
        let empty = rows[1].split(',').take(11).collect::<Vec<_>>().join(",") + ",,,,,,,,,,,,,,";
        for (body, line) in [
            (format!("{}\n{}\n", rows[1], empty), 3),
            (format!("{empty}\n{}\n", rows[1]), 3),
            (format!("{empty}\n{empty}\n"), 3),
        ] {
            std::fs::write(&path, format!("{}\n{body}", rows[0])).unwrap();
            let err = read_observations(&path).unwrap_err().to_string();
            assert!(
                err.contains(&format!("line {line}")) && err.contains("az_rad"),
                "{err}"
            );
        }
    }

    #[test]
    fn value_without_sigma_is_an_error() {
        let path = tmp("nosigma.csv");
        write_observations(&path, &[record(1, 1)]).unwrap();
        let text = std::fs::read_to_string(&path).unwrap();
        let bad = text.replace(",2,0.03,", ",,0.03,");
        std::fs::write(&path, bad).unwrap();
        let err = read_observations(&path).unwrap_err().to_string();
        assert!(err.contains("sigma_range_m"), "{err}");
    }

    #[test]
    fn wrong_header_is_an_error() {
        let path = tmp("hdr.csv");
        std::fs::write(&path, "a,b\n1,2\n").unwrap();
        assert!(matches!(read_truth(&path), Err(FileError::Header { .. })));
    }

    #[test]
    fn truth_and_estimates_round_trip() {
        let path = tmp("truth.csv");
        let t = TruthSample {
            t_ns: 5,
            p: [1.0, 2.0, 3.0],
            v: [0.1, 0.2, 0.3],
            a: [-1.0, 0.0, 1e-9],
        };
        let mut w = CsvWriter::truth(&path).unwrap();
        w.write_truth(&t).unwrap();
        w.finish().unwrap();
        assert_eq!(read_truth(&path).unwrap(), vec![t]);
        let path = tmp("est.csv");
        let e = EstimateRow {
            t_ns: 9,
            p: [1.0; 3],
            v: [2.0; 3],
            a: [3.0; 3],
            pred_t_ns: 500_000_009,
            pred_p: [4.0; 3],
            sigma_p: [0.5; 3],
        };
        let mut w = CsvWriter::estimates(&path).unwrap();
        w.write_estimate(&e).unwrap();
        w.finish().unwrap();
        assert_eq!(read_estimates(&path).unwrap(), vec![e]);
    }
}
