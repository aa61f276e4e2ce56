//! Attitude logs of the weak-prior labeling pipeline (paper section 3): gimbal attitude and
//! UAV attitude over time, read from the documented generic CSV or from the authors'
//! recorder layout (`Msg_*.csv`), and interpolated to each video frame's time — matched by
//! timestamp, never by row index (quaternions by slerp).

use nalgebra::{Quaternion, Rotation3, UnitQuaternion};
use std::collections::HashMap;
use std::path::{Path, PathBuf};
use thiserror::Error;

/// Why an attitude log cannot be used. Every message names the file (and line or column).
#[derive(Debug, Error)]
pub enum ImuError {
    /// The file could not be read.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The underlying error.
        source: std::io::Error,
    },
    /// A required column is missing from the header.
    #[error("{}: line 1: missing column `{column}`", path.display())]
    MissingColumn {
        /// The file.
        path: PathBuf,
        /// The column.
        column: String,
    },
    /// A value does not parse or is not finite.
    #[error("{}: line {line}: column `{column}`: `{value}` is not a finite number", path.display())]
    BadValue {
        /// The file.
        path: PathBuf,
        /// 1-based line.
        line: usize,
        /// The column.
        column: String,
        /// The text found.
        value: String,
    },
    /// Timestamps do not increase.
    #[error("{}: line {line}: time {t_ns} ns does not increase (previous {previous_ns} ns)", path.display())]
    NotMonotonic {
        /// The file.
        path: PathBuf,
        /// 1-based line.
        line: usize,
        /// This row's time.
        t_ns: i64,
        /// The previous row's time.
        previous_ns: i64,
    },
    /// A quaternion's norm is far from 1.
    #[error("{}: line {line}: quaternion norm {norm} is not 1", path.display())]
    NotUnit {
        /// The file.
        path: PathBuf,
        /// 1-based line.
        line: usize,
        /// Its norm.
        norm: f64,
    },
    /// The log does not cover a requested time (e.g. the log is shorter than the video).
    #[error("{}: no attitude at {t_ns} ns: the log covers {start_ns}..={end_ns} ns", path.display())]
    OutOfRange {
        /// The file.
        path: PathBuf,
        /// The requested time.
        t_ns: i64,
        /// First sample.
        start_ns: i64,
        /// Last sample.
        end_ns: i64,
    },
    /// Fewer than two samples.
    #[error("{}: fewer than two attitude samples", path.display())]
    TooShort {
        /// The file.
        path: PathBuf,
    },
}

/// Gimbal and UAV attitude at one time.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AttitudeSample {
    /// Time (ns; the video's clock).
    pub t_ns: i64,
    /// `world_from_gimbal` (the camera looks along the gimbal's x axis).
    pub world_from_gimbal: UnitQuaternion<f64>,
    /// `world_from_uav` (body FRD).
    pub world_from_uav: UnitQuaternion<f64>,
    /// Field of view `(x, y)` (deg), when logged.
    pub fov_deg: Option<(f64, f64)>,
}

/// A time-sorted attitude log.
#[derive(Debug, Clone)]
pub struct AttitudeLog {
    path: PathBuf,
    samples: Vec<AttitudeSample>,
}

/// `Rz(yaw)·Ry(pitch)·Rx(roll)` (aerospace ZYX) from degrees.
pub fn from_roll_pitch_yaw_deg(roll: f64, pitch: f64, yaw: f64) -> UnitQuaternion<f64> {
    UnitQuaternion::from_rotation_matrix(&Rotation3::from_euler_angles(
        roll.to_radians(),
        pitch.to_radians(),
        yaw.to_radians(),
    ))
}

/// The same physical rotation expressed in a frame whose x and y axes are swapped (a
/// reflection `S`): `S·R·S`, i.e. `(w, x, y, z) → (w, −y, −x, −z)`. The authors' UAV IMU
/// logs need it.
pub fn swap_xy(q: &UnitQuaternion<f64>) -> UnitQuaternion<f64> {
    let (w, x, y, z) = (q.w, q.i, q.j, q.k);
    UnitQuaternion::new_unchecked(Quaternion::new(w, -y, -x, -z))
}

struct Table<'a> {
    path: &'a Path,
    columns: HashMap<&'a str, usize>,
}

impl<'a> Table<'a> {
    fn col(&self, name: &str) -> Result<usize, ImuError> {
        self.columns
            .get(name)
            .copied()
            .ok_or_else(|| ImuError::MissingColumn {
                path: self.path.to_path_buf(),
                column: name.to_string(),
            })
    }
    fn has(&self, name: &str) -> bool {
        self.columns.contains_key(name)
    }
    fn num(&self, fields: &[&str], line: usize, name: &str) -> Result<f64, ImuError> {
        let k = self.col(name)?;
        let text = fields.get(k).map_or("", |s| s.trim());
        text.parse::<f64>()
            .ok()
            .filter(|v| v.is_finite())
            .ok_or_else(|| ImuError::BadValue {
                path: self.path.to_path_buf(),
                line,
                column: name.to_string(),
                value: text.to_string(),
            })
    }
}

fn unit(path: &Path, line: usize, q: Quaternion<f64>) -> Result<UnitQuaternion<f64>, ImuError> {
    let norm = q.norm();
    if (norm - 1.0).abs() > 1e-2 {
        return Err(ImuError::NotUnit {
            path: path.to_path_buf(),
            line,
            norm,
        });
    }
    Ok(UnitQuaternion::from_quaternion(q))
}

fn read_rows(
    path: &Path,
    mut row: impl FnMut(&Table, &[&str], usize) -> Result<AttitudeSample, ImuError>,
) -> Result<AttitudeLog, ImuError> {
    let text = std::fs::read_to_string(path).map_err(|source| ImuError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    let mut lines = text.lines();
    let header = lines.next().unwrap_or("");
    let table = Table {
        path,
        columns: header
            .split(',')
            .enumerate()
            .map(|(i, h)| (h.trim(), i))
            .collect(),
    };
    let mut samples: Vec<AttitudeSample> = Vec::new();
    for (i, l) in lines.enumerate() {
        if l.trim().is_empty() {
            continue;
        }
        let line = i + 2;
        let fields: Vec<&str> = l.split(',').collect();
        let s = row(&table, &fields, line)?;
        if let Some(prev) = samples.last() {
            if s.t_ns <= prev.t_ns {
                return Err(ImuError::NotMonotonic {
                    path: path.to_path_buf(),
                    line,
                    t_ns: s.t_ns,
                    previous_ns: prev.t_ns,
                });
            }
        }
        samples.push(s);
    }
    if samples.len() < 2 {
        return Err(ImuError::TooShort {
            path: path.to_path_buf(),
        });
    }
    Ok(AttitudeLog {
        path: path.to_path_buf(),
        samples,
    })
}

impl AttitudeLog {
    /// The generic CSV: `t_ns`, the gimbal as `gimbal_roll_deg,gimbal_pitch_deg,gimbal_yaw_deg`
    /// or `gimbal_qw,gimbal_qx,gimbal_qy,gimbal_qz`, the UAV as `uav_qw,uav_qx,uav_qy,uav_qz`,
    /// and optionally `fov_x_deg,fov_y_deg`.
    pub fn read_generic(path: &Path) -> Result<Self, ImuError> {
        read_rows(path, |t, f, line| {
            let t_ns = {
                let k = t.col("t_ns")?;
                let text = f.get(k).map_or("", |s| s.trim());
                text.parse::<i64>().map_err(|_| ImuError::BadValue {
                    path: path.to_path_buf(),
                    line,
                    column: "t_ns".into(),
                    value: text.to_string(),
                })?
            };
            let world_from_gimbal = if t.has("gimbal_qw") {
                let q = Quaternion::new(
                    t.num(f, line, "gimbal_qw")?,
                    t.num(f, line, "gimbal_qx")?,
                    t.num(f, line, "gimbal_qy")?,
                    t.num(f, line, "gimbal_qz")?,
                );
                unit(path, line, q)?
            } else {
                from_roll_pitch_yaw_deg(
                    t.num(f, line, "gimbal_roll_deg")?,
                    t.num(f, line, "gimbal_pitch_deg")?,
                    t.num(f, line, "gimbal_yaw_deg")?,
                )
            };
            let uav = Quaternion::new(
                t.num(f, line, "uav_qw")?,
                t.num(f, line, "uav_qx")?,
                t.num(f, line, "uav_qy")?,
                t.num(f, line, "uav_qz")?,
            );
            let fov_deg = if t.has("fov_x_deg") {
                Some((t.num(f, line, "fov_x_deg")?, t.num(f, line, "fov_y_deg")?))
            } else {
                None
            };
            Ok(AttitudeSample {
                t_ns,
                world_from_gimbal,
                world_from_uav: unit(path, line, uav)?,
                fov_deg,
            })
        })
    }

    /// The authors' recorder layout (`Msg_*.csv` next to `Camera_*.mp4`): `time_s` (seconds,
    /// offset by `t0_ns`), gimbal frame roll/pitch/yaw in `g0,g1,g2` (deg), UAV orientation
    /// `ori_x,ori_y,ori_z,ori_w`; `swap_uav_xy` applies the x/y axis swap their UAV IMU needs.
    pub fn read_authors(path: &Path, t0_ns: i64, swap_uav_xy: bool) -> Result<Self, ImuError> {
        read_rows(path, |t, f, line| {
            let t_s = t.num(f, line, "time_s")?;
            let world_from_gimbal = from_roll_pitch_yaw_deg(
                t.num(f, line, "g0")?,
                t.num(f, line, "g1")?,
                t.num(f, line, "g2")?,
            );
            let q = unit(
                path,
                line,
                Quaternion::new(
                    t.num(f, line, "ori_w")?,
                    t.num(f, line, "ori_x")?,
                    t.num(f, line, "ori_y")?,
                    t.num(f, line, "ori_z")?,
                ),
            )?;
            Ok(AttitudeSample {
                t_ns: t0_ns + (t_s * 1e9).round() as i64,
                world_from_gimbal,
                world_from_uav: if swap_uav_xy { swap_xy(&q) } else { q },
                fov_deg: None,
            })
        })
    }

    /// The samples, sorted by time.
    pub fn samples(&self) -> &[AttitudeSample] {
        &self.samples
    }

    /// Attitudes at `t_ns`, interpolated between the samples around it (slerp); an error
    /// outside the log's time span.
    pub fn at(&self, t_ns: i64) -> Result<AttitudeSample, ImuError> {
        let (first, last) = match (self.samples.first(), self.samples.last()) {
            (Some(a), Some(b)) => (a, b),
            _ => {
                return Err(ImuError::TooShort {
                    path: self.path.clone(),
                })
            }
        };
        if t_ns < first.t_ns || t_ns > last.t_ns {
            return Err(ImuError::OutOfRange {
                path: self.path.clone(),
                t_ns,
                start_ns: first.t_ns,
                end_ns: last.t_ns,
            });
        }
        let k = self.samples.partition_point(|s| s.t_ns <= t_ns);
        let a = &self.samples[k.saturating_sub(1)];
        let Some(b) = self.samples.get(k) else {
            return Ok(*a);
        };
        let s = (t_ns - a.t_ns) as f64 / (b.t_ns - a.t_ns) as f64;
        let slerp = |p: &UnitQuaternion<f64>, q: &UnitQuaternion<f64>| {
            p.try_slerp(q, s, 1e-12).unwrap_or(*p)
        };
        Ok(AttitudeSample {
            t_ns,
            world_from_gimbal: slerp(&a.world_from_gimbal, &b.world_from_gimbal),
            world_from_uav: slerp(&a.world_from_uav, &b.world_from_uav),
            fov_deg: match (a.fov_deg, b.fov_deg) {
                (Some(x), Some(y)) => Some((x.0 + (y.0 - x.0) * s, x.1 + (y.1 - x.1) * s)),
                (x, _) => x,
            },
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Matrix3, Vector3};

    fn tmp(name: &str, text: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("tiltfuse-imu-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join(name);
        std::fs::write(&p, text).unwrap();
        p
    }

    #[test]
    fn the_swap_equals_conjugation_by_the_axis_reflection() {
        let s = Matrix3::new(0.0, 1.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0);
        for (axis, angle) in [(Vector3::new(0.3, -0.5, 0.8), 0.7), (Vector3::z(), -1.2)] {
            let q = UnitQuaternion::from_axis_angle(&nalgebra::Unit::new_normalize(axis), angle);
            let expected = s * q.to_rotation_matrix().matrix() * s;
            let got = swap_xy(&q).to_rotation_matrix().into_inner();
            assert!((got - expected).norm() < 1e-12, "{got} vs {expected}");
        }
    }

    #[test]
    fn interpolation_is_by_timestamp_with_slerp() {
        let p = tmp(
            "generic.csv",
            "t_ns,gimbal_roll_deg,gimbal_pitch_deg,gimbal_yaw_deg,uav_qw,uav_qx,uav_qy,uav_qz\n\
             1000,0,0,0,1,0,0,0\n\
             3000,0,0,40,0.9396926207859084,0,0,0.3420201433256687\n",
        );
        let log = AttitudeLog::read_generic(&p).unwrap();
        let mid = log.at(1500).unwrap();
        // A quarter of the way: 10° of gimbal yaw, 10° of UAV yaw.
        let (_, _, yaw) = mid.world_from_gimbal.euler_angles();
        assert!((yaw.to_degrees() - 10.0).abs() < 1e-9);
        assert!((mid.world_from_uav.angle().to_degrees() - 10.0).abs() < 1e-9);
        let err = log.at(5000).unwrap_err().to_string();
        assert!(
            err.contains("generic.csv") && err.contains("covers"),
            "{err}"
        );
    }

    #[test]
    fn bad_logs_name_the_file_and_the_line() {
        let header =
            "t_ns,gimbal_roll_deg,gimbal_pitch_deg,gimbal_yaw_deg,uav_qw,uav_qx,uav_qy,uav_qz\n";
        let p = tmp(
            "backwards.csv",
            &format!("{header}2000,0,0,0,1,0,0,0\n1000,0,0,0,1,0,0,0\n"),
        );
        let err = AttitudeLog::read_generic(&p).unwrap_err().to_string();
        assert!(
            err.contains("backwards.csv") && err.contains("line 3"),
            "{err}"
        );
        let p = tmp(
            "missing.csv",
            "t_ns,uav_qw,uav_qx,uav_qy,uav_qz\n1,1,0,0,0\n2,1,0,0,0\n",
        );
        let err = AttitudeLog::read_generic(&p).unwrap_err().to_string();
        assert!(err.contains("gimbal_roll_deg"), "{err}");
        let p = tmp(
            "nan.csv",
            &format!("{header}1000,0,x,0,1,0,0,0\n2000,0,0,0,1,0,0,0\n"),
        );
        let err = AttitudeLog::read_generic(&p).unwrap_err().to_string();
        assert!(
            err.contains("line 2") && err.contains("gimbal_pitch_deg"),
            "{err}"
        );
        let p = tmp(
            "nonunit.csv",
            &format!("{header}1000,0,0,0,2,0,0,0\n2000,0,0,0,1,0,0,0\n"),
        );
        assert!(matches!(
            AttitudeLog::read_generic(&p),
            Err(ImuError::NotUnit { line: 2, .. })
        ));
    }

    #[test]
    fn the_authors_layout_is_read_with_its_time_base_and_axis_swap() {
        let p = tmp(
            "Msg_1.csv",
            "time_s,angle_x,angle_y,tilt,g0,g1,g2,g3,g4,g5,ori_x,ori_y,ori_z,ori_w\n\
             0.0,1,2,3,0,10,0,0,0,0,0.1,0,0,0.99498743710662\n\
             0.5,1,2,3,0,10,20,0,0,0,0.1,0,0,0.99498743710662\n",
        );
        let plain = AttitudeLog::read_authors(&p, 7_000, false).unwrap();
        let swapped = AttitudeLog::read_authors(&p, 7_000, true).unwrap();
        assert_eq!(plain.samples()[1].t_ns, 7_000 + 500_000_000);
        let q = plain.samples()[0].world_from_uav;
        let r = swapped.samples()[0].world_from_uav;
        // A roll about x becomes a (negated) rotation about y after the swap.
        assert!((q.i - 0.1).abs() < 1e-12 && r.i.abs() < 1e-12 && (r.j + 0.1).abs() < 1e-12);
        let (_, pitch, _) = plain.at(7_000).unwrap().world_from_gimbal.euler_angles();
        assert!((pitch.to_degrees() - 10.0).abs() < 1e-9);
    }
}
