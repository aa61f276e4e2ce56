//! Several targets in one truth file and several tracks in one estimates file (multi-target
//! tracking): the single-target formats with one more column at the end, `target_id` and
//! `track_id`. Files without it stay valid and read as one target or untracked rows, so every
//! single-target file, written before or after, is read the same way.

use super::{
    for_each_row_of, open_reader_any, CsvWriter, EstimateRow, FileError, RowReader, TruthSample,
    ESTIMATE_HEADER, TRUTH_HEADER,
};
use std::collections::BTreeMap;
use std::path::Path;

/// The column naming the target of a truth sample.
pub const TRUTH_TARGET_COLUMN: &str = "target_id";

/// The column naming the track of an estimate row.
pub const ESTIMATE_TRACK_COLUMN: &str = "track_id";

/// The target a truth file without a `target_id` column describes.
pub const SINGLE_TARGET: u32 = 0;

/// The truth header with its `target_id` column.
pub fn truth_header_with_target() -> Vec<&'static str> {
    TRUTH_HEADER
        .iter()
        .copied()
        .chain(std::iter::once(TRUTH_TARGET_COLUMN))
        .collect()
}

/// The estimates header with its `track_id` column.
pub fn estimate_header_with_track() -> Vec<&'static str> {
    ESTIMATE_HEADER
        .iter()
        .copied()
        .chain(std::iter::once(ESTIMATE_TRACK_COLUMN))
        .collect()
}

/// One estimate row and the track it belongs to (`None` in a file without `track_id`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrackRow {
    /// The track's ID, stable for the track's life.
    pub track_id: Option<u32>,
    /// The row.
    pub row: EstimateRow,
}

fn u32_at(r: &RowReader, col: usize) -> Result<u32, FileError> {
    let v = r.u64(col)?;
    u32::try_from(v).map_err(|_| r.err(col, format!("`{v}` is larger than {}", u32::MAX)))
}

fn truth_at(r: &RowReader) -> Result<TruthSample, FileError> {
    Ok(TruthSample {
        t_ns: r.i64(0)?,
        p: [r.f64(1)?, r.f64(2)?, r.f64(3)?],
        v: [r.f64(4)?, r.f64(5)?, r.f64(6)?],
        a: [r.f64(7)?, r.f64(8)?, r.f64(9)?],
    })
}

fn estimate_at(r: &RowReader) -> Result<EstimateRow, FileError> {
    Ok(EstimateRow {
        t_ns: r.i64(0)?,
        p: [r.f64(1)?, r.f64(2)?, r.f64(3)?],
        v: [r.f64(4)?, r.f64(5)?, r.f64(6)?],
        a: [r.f64(7)?, r.f64(8)?, r.f64(9)?],
        pred_t_ns: r.i64(10)?,
        pred_p: [r.f64(11)?, r.f64(12)?, r.f64(13)?],
        sigma_p: [r.f64(14)?, r.f64(15)?, r.f64(16)?],
    })
}

/// Reads a truth CSV with or without `target_id`: every target's samples, in time order (times
/// must increase strictly within a target; the targets' rows may interleave). A file without
/// the column is one target, [`SINGLE_TARGET`].
pub fn read_truth_targets(path: &Path) -> Result<BTreeMap<u32, Vec<TruthSample>>, FileError> {
    let with_target = truth_header_with_target();
    let headers: [&[&str]; 2] = [&TRUTH_HEADER, &with_target];
    let (reader, which) = open_reader_any(path, &headers)?;
    let mut out: BTreeMap<u32, Vec<TruthSample>> = BTreeMap::new();
    for_each_row_of(path, reader, headers[which], |r| {
        let s = truth_at(r)?;
        let target = if which == 1 {
            u32_at(r, 10)?
        } else {
            SINGLE_TARGET
        };
        let samples = out.entry(target).or_default();
        if samples.last().is_some_and(|l| l.t_ns >= s.t_ns) {
            return Err(r.err(
                0,
                format!("times of target {target} must increase strictly"),
            ));
        }
        samples.push(s);
        Ok(())
    })?;
    Ok(out)
}

/// Reads an estimates CSV with or without `track_id`, in file order.
pub fn read_estimate_tracks(path: &Path) -> Result<Vec<TrackRow>, FileError> {
    let with_track = estimate_header_with_track();
    let headers: [&[&str]; 2] = [&ESTIMATE_HEADER, &with_track];
    let (reader, which) = open_reader_any(path, &headers)?;
    let mut out = Vec::new();
    for_each_row_of(path, reader, headers[which], |r| {
        out.push(TrackRow {
            track_id: if which == 1 {
                Some(u32_at(r, 17)?)
            } else {
                None
            },
            row: estimate_at(r)?,
        });
        Ok(())
    })?;
    Ok(out)
}

impl CsvWriter {
    /// Opens a truth CSV with a `target_id` column for writing.
    pub fn truth_targets(path: &Path) -> Result<Self, FileError> {
        Self::create(path, &truth_header_with_target())
    }
    /// Appends one truth sample of `target` (a file opened by [`CsvWriter::truth_targets`]).
    pub fn write_truth_target(&mut self, target: u32, t: &TruthSample) -> Result<(), FileError> {
        let fields = super::truth_fields(t);
        self.line(&format!("{fields},{target}"))
    }
    /// Opens an estimates CSV with a `track_id` column for writing.
    pub fn estimate_tracks(path: &Path) -> Result<Self, FileError> {
        Self::create(path, &estimate_header_with_track())
    }
    /// Appends one estimate row of `track` (a file opened by [`CsvWriter::estimate_tracks`]).
    pub fn write_estimate_track(&mut self, track: u32, e: &EstimateRow) -> Result<(), FileError> {
        let fields = super::estimate_fields(e);
        self.line(&format!("{fields},{track}"))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tmp(name: &str) -> std::path::PathBuf {
        let dir = std::env::temp_dir().join(format!("tiltfuse-files-multi-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        dir.join(name)
    }

    fn sample(t_ns: i64, x: f64) -> TruthSample {
        TruthSample {
            t_ns,
            p: [x, 2.0, -30.0],
            v: [1.0, 0.0, 0.0],
            a: [0.0, 0.5, 0.0],
        }
    }

    fn row(t_ns: i64, x: f64) -> EstimateRow {
        EstimateRow {
            t_ns,
            p: [x, 0.1, -29.0],
            v: [0.0; 3],
            a: [0.0; 3],
            pred_t_ns: t_ns + 500_000_000,
            pred_p: [x + 0.3, 0.1, -29.0],
            sigma_p: [0.2; 3],
        }
    }

    #[test]
    fn interleaved_targets_round_trip_and_a_single_target_file_is_target_0() {
        let p = tmp("targets.csv");
        let mut w = CsvWriter::truth_targets(&p).unwrap();
        for k in 0..4 {
            w.write_truth_target(7, &sample(k * 10, 0.1 * k as f64))
                .unwrap();
            w.write_truth_target(3, &sample(k * 10 + 5, -0.7)).unwrap();
        }
        w.finish().unwrap();
        let got = read_truth_targets(&p).unwrap();
        assert_eq!(got.keys().copied().collect::<Vec<_>>(), vec![3, 7]);
        assert_eq!(got[&7].len(), 4);
        assert_eq!(got[&7][2], sample(20, 0.2));
        assert_eq!(got[&3][3], sample(35, -0.7));
        // The single-target reader refuses it, naming the count.
        let e = super::super::read_truth(&p).unwrap_err().to_string();
        assert!(e.contains("2 targets"), "{e}");

        let single = tmp("single.csv");
        let mut w = CsvWriter::truth(&single).unwrap();
        w.write_truth(&sample(0, 1.0)).unwrap();
        w.write_truth(&sample(10, 2.0)).unwrap();
        w.finish().unwrap();
        let got = read_truth_targets(&single).unwrap();
        assert_eq!(got.len(), 1);
        assert_eq!(
            got[&SINGLE_TARGET],
            super::super::read_truth(&single).unwrap()
        );
        // A one-target file with the column reads through the single-target reader too.
        let one = tmp("one.csv");
        let mut w = CsvWriter::truth_targets(&one).unwrap();
        w.write_truth_target(9, &sample(0, 1.0)).unwrap();
        w.write_truth_target(9, &sample(10, 2.0)).unwrap();
        w.finish().unwrap();
        assert_eq!(
            super::super::read_truth(&one).unwrap(),
            super::super::read_truth(&single).unwrap()
        );
    }

    #[test]
    fn times_must_increase_within_a_target_and_ids_must_be_integers() {
        let p = tmp("bad-times.csv");
        let mut w = CsvWriter::truth_targets(&p).unwrap();
        w.write_truth_target(1, &sample(10, 0.0)).unwrap();
        w.write_truth_target(2, &sample(5, 0.0)).unwrap();
        w.write_truth_target(1, &sample(10, 0.0)).unwrap();
        w.finish().unwrap();
        let e = read_truth_targets(&p).unwrap_err().to_string();
        assert!(e.contains("line 4") && e.contains("target 1"), "{e}");

        let q = tmp("bad-id.csv");
        let line = super::super::truth_fields(&sample(0, 0.0));
        let text = format!("{}\n{line},-1\n", truth_header_with_target().join(","));
        std::fs::write(&q, text).unwrap();
        let e = read_truth_targets(&q).unwrap_err().to_string();
        assert!(e.contains("target_id") && e.contains("`-1`"), "{e}");
        let text = format!(
            "{}\n{line},4294967296\n",
            truth_header_with_target().join(",")
        );
        std::fs::write(&q, text).unwrap();
        let e = read_truth_targets(&q).unwrap_err().to_string();
        assert!(e.contains("larger than"), "{e}");
    }

    #[test]
    fn track_ids_round_trip_and_old_files_have_none() {
        let p = tmp("tracks.csv");
        let mut w = CsvWriter::estimate_tracks(&p).unwrap();
        w.write_estimate_track(1, &row(0, 1.0)).unwrap();
        w.write_estimate_track(2, &row(0, -4.0)).unwrap();
        w.write_estimate_track(1, &row(10, 1.5)).unwrap();
        w.finish().unwrap();
        let got = read_estimate_tracks(&p).unwrap();
        let ids: Vec<_> = got.iter().map(|r| r.track_id).collect();
        assert_eq!(ids, vec![Some(1), Some(2), Some(1)]);
        assert_eq!(got[1].row, row(0, -4.0));
        // The single-track reader takes the rows and leaves the IDs.
        let rows = super::super::read_estimates(&p).unwrap();
        assert_eq!(rows, got.iter().map(|r| r.row).collect::<Vec<_>>());

        let old = tmp("old-estimates.csv");
        let mut w = CsvWriter::estimates(&old).unwrap();
        w.write_estimate(&row(0, 1.0)).unwrap();
        w.finish().unwrap();
        let got = read_estimate_tracks(&old).unwrap();
        assert_eq!(
            got,
            vec![TrackRow {
                track_id: None,
                row: row(0, 1.0)
            }]
        );
    }
}
