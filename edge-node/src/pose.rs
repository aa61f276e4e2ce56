//! The camera's nominal pose at a frame's capture time: fixed, from a pose log, or composed
//! from a mobile carrier's odometry and gimbal samples interpolated to that time.

use crate::config::ExtrinsicsConfig;
use anyhow::Context as _;
use nalgebra::{Quaternion, UnitQuaternion, Vector3};
use protocol::geometry::{world_from_cam_from_ypr, CameraPose};
use protocol::pose::PoseSample;
use std::collections::VecDeque;
use std::path::Path;

/// Where poses come from.
pub enum PoseSource {
    /// One pose for every frame.
    Fixed(CameraPose),
    /// `world_from_cam` samples sorted by time, interpolated.
    Log(Vec<(i64, CameraPose)>),
    /// A mobile carrier: odometry + gimbal samples as they arrive.
    Mobile(MobilePoses),
}

impl PoseSource {
    /// Builds the source from the config (reading a pose log if named).
    pub fn from_config(cfg: &ExtrinsicsConfig) -> anyhow::Result<Self> {
        Ok(match cfg {
            ExtrinsicsConfig::Fixed {
                position,
                world_from_cam_wxyz,
                yaw_deg,
                pitch_deg,
                roll_deg,
            } => {
                let q = match world_from_cam_wxyz {
                    Some([w, x, y, z]) => {
                        UnitQuaternion::from_quaternion(Quaternion::new(*w, *x, *y, *z))
                    }
                    None => world_from_cam_from_ypr(
                        yaw_deg.to_radians(),
                        pitch_deg.to_radians(),
                        roll_deg.to_radians(),
                    ),
                };
                PoseSource::Fixed(CameraPose::new(Vector3::from(*position), q))
            }
            ExtrinsicsConfig::PoseFile { file } => PoseSource::Log(read_pose_log(file)?),
            ExtrinsicsConfig::Mobile {
                mount_ypr_deg,
                history_s,
                max_gap_s,
            } => PoseSource::Mobile(MobilePoses::new(
                world_from_cam_from_ypr(
                    mount_ypr_deg[0].to_radians(),
                    mount_ypr_deg[1].to_radians(),
                    mount_ypr_deg[2].to_radians(),
                ),
                *history_s,
                *max_gap_s,
            )),
        })
    }

    /// Whether a pose at `t_ns` may still become known: a mobile source whose newest sample
    /// is older than `t_ns` (an offline run then waits for the pose stream to catch up).
    pub fn pending_at(&self, t_ns: i64) -> bool {
        match self {
            PoseSource::Mobile(m) => m.newest_ns().is_none_or(|n| n < t_ns),
            _ => false,
        }
    }

    /// The pose at `t_ns`, or `None` when it is not known there.
    pub fn pose_at(&self, t_ns: i64) -> Option<CameraPose> {
        match self {
            PoseSource::Fixed(p) => Some(*p),
            PoseSource::Log(samples) => interpolate(samples, t_ns, i64::MAX),
            PoseSource::Mobile(m) => m.pose_at(t_ns),
        }
    }
}

/// Linear interpolation of positions and slerp of attitudes between the samples around
/// `t_ns`; clamped to the ends within `max_gap_ns`.
fn interpolate(samples: &[(i64, CameraPose)], t_ns: i64, max_gap_ns: i64) -> Option<CameraPose> {
    let k = samples.partition_point(|(t, _)| *t <= t_ns);
    match (
        k.checked_sub(1).and_then(|i| samples.get(i)),
        samples.get(k),
    ) {
        (Some((ta, a)), Some((tb, b))) => {
            if tb - ta > max_gap_ns && (t_ns - ta).min(tb - t_ns) > max_gap_ns {
                return None;
            }
            let s = if tb > ta {
                (t_ns - ta) as f64 / (tb - ta) as f64
            } else {
                0.0
            };
            let position = a.position.lerp(&b.position, s);
            let q = a
                .world_from_cam
                .try_slerp(&b.world_from_cam, s, 1e-9)
                .unwrap_or(a.world_from_cam);
            Some(CameraPose::new(position, q))
        }
        (Some((ta, a)), None) => (t_ns - ta <= max_gap_ns).then_some(*a),
        (None, Some((tb, b))) => (tb - t_ns <= max_gap_ns).then_some(*b),
        (None, None) => None,
    }
}

/// Reads a pose log: header `t_ns,x,y,z,qw,qx,qy,qz`, rows sorted by time.
pub fn read_pose_log(path: &Path) -> anyhow::Result<Vec<(i64, CameraPose)>> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    let mut lines = text.lines().enumerate();
    let header = lines.next().map(|(_, l)| l.trim()).unwrap_or("");
    anyhow::ensure!(
        header == "t_ns,x,y,z,qw,qx,qy,qz",
        "{}: line 1: header must be `t_ns,x,y,z,qw,qx,qy,qz`, found `{header}`",
        path.display()
    );
    let mut out: Vec<(i64, CameraPose)> = Vec::new();
    for (i, line) in lines {
        if line.trim().is_empty() {
            continue;
        }
        let at = || format!("{}: line {}", path.display(), i + 1);
        let cols: Vec<&str> = line.split(',').map(str::trim).collect();
        anyhow::ensure!(cols.len() == 8, "{}: expected 8 columns", at());
        let t: i64 = cols[0]
            .parse()
            .with_context(|| format!("{}: t_ns `{}` is not an integer", at(), cols[0]))?;
        let mut v = [0.0; 7];
        for (slot, c) in v.iter_mut().zip(&cols[1..]) {
            *slot = c
                .parse::<f64>()
                .ok()
                .filter(|x| x.is_finite())
                .with_context(|| format!("{}: `{c}` is not a finite number", at()))?;
        }
        let q = Quaternion::new(v[3], v[4], v[5], v[6]);
        anyhow::ensure!(
            (q.norm() - 1.0).abs() < 1e-3,
            "{}: the quaternion is not unit (norm {})",
            at(),
            q.norm()
        );
        if let Some((prev, _)) = out.last() {
            anyhow::ensure!(t > *prev, "{}: times must increase", at());
        }
        let pose = CameraPose::new(
            Vector3::new(v[0], v[1], v[2]),
            UnitQuaternion::from_quaternion(q),
        );
        out.push((t, pose));
    }
    anyhow::ensure!(!out.is_empty(), "{}: no poses", path.display());
    Ok(out)
}

/// Recent carrier samples of a mobile camera.
pub struct MobilePoses {
    gimbal_from_cam: UnitQuaternion<f64>,
    history_ns: i64,
    max_gap_ns: i64,
    samples: VecDeque<(i64, CameraPose)>,
}

impl MobilePoses {
    /// An empty buffer.
    pub fn new(gimbal_from_cam: UnitQuaternion<f64>, history_s: f64, max_gap_s: f64) -> Self {
        Self {
            gimbal_from_cam,
            history_ns: (history_s * 1e9) as i64,
            max_gap_ns: (max_gap_s * 1e9) as i64,
            samples: VecDeque::new(),
        }
    }

    /// Adds a validated sample (out-of-order ones are inserted in place); returns false for a
    /// sample older than the history (dropped).
    pub fn push(&mut self, s: &PoseSample) -> bool {
        let [w, x, y, z] = s.world_from_body;
        let world_from_body = UnitQuaternion::from_quaternion(Quaternion::new(w, x, y, z));
        let body_from_gimbal =
            world_from_cam_from_ypr(s.gimbal_ypr[0], s.gimbal_ypr[1], s.gimbal_ypr[2]);
        let pose = CameraPose::new(
            Vector3::from(s.position),
            world_from_body * body_from_gimbal * self.gimbal_from_cam,
        );
        let newest = self.samples.back().map_or(i64::MIN, |(t, _)| *t);
        if s.t_ns < newest.saturating_sub(self.history_ns) {
            return false;
        }
        let k = self.samples.partition_point(|(t, _)| *t <= s.t_ns);
        self.samples.insert(k, (s.t_ns, pose));
        let newest = self.samples.back().map_or(s.t_ns, |(t, _)| *t);
        while self
            .samples
            .front()
            .is_some_and(|(t, _)| *t < newest.saturating_sub(self.history_ns))
        {
            self.samples.pop_front();
        }
        // Kept in one slice so that every frame's lookup is a binary search, no copy.
        self.samples.make_contiguous();
        true
    }

    /// Time of the newest sample, if any.
    pub fn newest_ns(&self) -> Option<i64> {
        self.samples.back().map(|(t, _)| *t)
    }

    /// The pose at `t_ns`, if samples lie within the allowed gap.
    pub fn pose_at(&self, t_ns: i64) -> Option<CameraPose> {
        // `push` keeps the buffer contiguous.
        interpolate(self.samples.as_slices().0, t_ns, self.max_gap_ns)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample(t_ns: i64, north: f64, gimbal_yaw: f64) -> PoseSample {
        PoseSample {
            t_ns,
            position: [north, 0.0, -1.0],
            world_from_body: [1.0, 0.0, 0.0, 0.0],
            gimbal_ypr: [gimbal_yaw, 0.0, 0.0],
        }
    }

    #[test]
    fn mobile_poses_interpolate_position_and_gimbal_to_the_frame_time() {
        let mut m = MobilePoses::new(UnitQuaternion::identity(), 5.0, 0.2);
        assert!(m.pose_at(1_000).is_none());
        m.push(&sample(1_000_000_000, 0.0, 0.0));
        m.push(&sample(1_100_000_000, 1.0, 0.2));
        let p = m.pose_at(1_025_000_000).unwrap();
        assert!((p.position.x - 0.25).abs() < 1e-12);
        // A quarter of the way from yaw 0 to 0.2 rad: the optical axis points at yaw 0.05.
        let axis = p.world_from_cam * Vector3::x();
        assert!((axis.y.atan2(axis.x) - 0.05).abs() < 1e-9);
        // Out of order samples are placed by time.
        m.push(&sample(1_050_000_000, 0.5, 0.1));
        assert!((m.pose_at(1_050_000_000).unwrap().position.x - 0.5).abs() < 1e-12);
        // Too far from every sample: no pose.
        assert!(m.pose_at(1_500_000_000).is_none());
        assert!(m.pose_at(1_250_000_000).is_some());
    }

    #[test]
    fn mobile_history_is_bounded() {
        let mut m = MobilePoses::new(UnitQuaternion::identity(), 1.0, 0.2);
        for k in 0..100 {
            assert!(m.push(&sample(1_000_000_000 + k * 100_000_000, 0.0, 0.0)));
        }
        assert!(m.samples.len() <= 11, "{}", m.samples.len());
        assert!(!m.push(&sample(1_000_000_000, 0.0, 0.0)), "too old");
    }

    #[test]
    fn pose_logs_are_checked_line_by_line() {
        let dir = std::env::temp_dir().join(format!("tiltfuse-pose-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let f = dir.join("pose.csv");
        std::fs::write(
            &f,
            "t_ns,x,y,z,qw,qx,qy,qz\n10,0,0,0,1,0,0,0\n20,2,0,0,1,0,0,0\n",
        )
        .unwrap();
        let log = read_pose_log(&f).unwrap();
        let p = interpolate(&log, 15, i64::MAX).unwrap();
        assert!((p.position.x - 1.0).abs() < 1e-12);
        std::fs::write(
            &f,
            "t_ns,x,y,z,qw,qx,qy,qz\n10,0,0,0,1,0,0,0\n5,2,0,0,1,0,0,0\n",
        )
        .unwrap();
        let err = read_pose_log(&f).unwrap_err().to_string();
        assert!(err.contains("line 3") && err.contains("increase"), "{err}");
        std::fs::write(&f, "t_ns,x,y,z,qw,qx,qy,qz\n10,0,0,nan,1,0,0,0\n").unwrap();
        let err = read_pose_log(&f).unwrap_err().to_string();
        assert!(err.contains("line 2"), "{err}");
        let _ = std::fs::remove_dir_all(&dir);
    }
}
