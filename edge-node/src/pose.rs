//! The camera's nominal pose at a frame's capture time: fixed, from a pose log, or composed
//! from a mobile carrier's odometry and gimbal samples interpolated to that time (position
//! linear, attitude slerp), or extrapolated from the last two samples up to a limit; a frame
//! further ahead of the pose stream is dropped and counted ([`PoseCounts`]).

use crate::config::ExtrinsicsConfig;
use anyhow::Context as _;
use nalgebra::{Quaternion, UnitQuaternion, Vector3};
use protocol::geometry::{world_from_cam_from_ypr, CameraPose};
use protocol::pose::PoseSample;
use protocol::status::EdgeStatus;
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
                extrapolate_max_s,
            } => PoseSource::Mobile(
                MobilePoses::new(
                    world_from_cam_from_ypr(
                        mount_ypr_deg[0].to_radians(),
                        mount_ypr_deg[1].to_radians(),
                        mount_ypr_deg[2].to_radians(),
                    ),
                    *history_s,
                    *max_gap_s,
                )
                .with_extrapolation(*extrapolate_max_s),
            ),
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
        self.lookup(t_ns).pose()
    }

    /// The pose at `t_ns` and how it was found.
    pub fn lookup(&self, t_ns: i64) -> PoseLookup {
        match self {
            PoseSource::Fixed(p) => PoseLookup::Interpolated(*p),
            PoseSource::Log(samples) => interpolate(samples, t_ns, i64::MAX)
                .map_or(PoseLookup::Missing, PoseLookup::Interpolated),
            PoseSource::Mobile(m) => m.lookup(t_ns),
        }
    }
}

/// A pose lookup's outcome.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum PoseLookup {
    /// Between two samples (or at one; or held at the oldest within `max_gap_s`).
    Interpolated(CameraPose),
    /// Ahead of the newest sample, within `extrapolate_max_s`: extrapolated from the last
    /// two samples (held when there is only one, or they are `max_gap_s` apart).
    Extrapolated(CameraPose),
    /// Further ahead of the newest sample than `extrapolate_max_s` by `ahead_ns`.
    Stale {
        /// How far the frame is ahead of the newest sample (ns).
        ahead_ns: i64,
    },
    /// No sample near the frame's time.
    Missing,
}

impl PoseLookup {
    /// The pose, if one was found.
    pub fn pose(self) -> Option<CameraPose> {
        match self {
            PoseLookup::Interpolated(p) | PoseLookup::Extrapolated(p) => Some(p),
            PoseLookup::Stale { .. } | PoseLookup::Missing => None,
        }
    }
}

/// Pose lookups that were not interpolations, counted for the status and the logs.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct PoseCounts {
    /// Frames given an extrapolated pose.
    pub extrapolated: u64,
    /// Frames dropped because the pose stream was more than `extrapolate_max_s` behind.
    pub stale: u64,
    /// Frames dropped with no pose sample near their time.
    pub missing: u64,
}

impl PoseCounts {
    /// Counts `lookup` for the frame at `t_ns` and returns its pose. A frame without one is
    /// counted in `status.frames_without_pose`; a stale one also here, in
    /// `status.last_error` and in a (rate-limited) warning.
    pub fn count(
        &mut self,
        lookup: PoseLookup,
        t_ns: i64,
        status: &mut EdgeStatus,
    ) -> Option<CameraPose> {
        match lookup {
            PoseLookup::Interpolated(p) => return Some(p),
            PoseLookup::Extrapolated(p) => {
                self.extrapolated += 1;
                status.frames_pose_extrapolated += 1;
                return Some(p);
            }
            PoseLookup::Stale { ahead_ns } => {
                self.stale += 1;
                status.frames_pose_stale += 1;
                let message = format!(
                    "frame at {t_ns} ns dropped: the newest pose sample is {:.3} s older, more \
                     than extrinsics.extrapolate_max_s allows (pose_stale {} so far)",
                    (ahead_ns as f64 * 1e-9),
                    self.stale
                );
                if self.stale <= 10 || self.stale.is_power_of_two() {
                    tracing::warn!(pose_stale = self.stale, "{message}");
                }
                status.last_error = Some(message);
            }
            PoseLookup::Missing => self.missing += 1,
        }
        status.frames_without_pose += 1;
        None
    }

    /// Logs the totals (at the end of a run).
    pub fn log_summary(&self, camera: &str) {
        if self.extrapolated + self.stale + self.missing > 0 {
            tracing::info!(
                camera,
                pose_extrapolated = self.extrapolated,
                pose_stale = self.stale,
                pose_missing = self.missing,
                "pose lookups that were not interpolations"
            );
        }
    }
}

/// The pose at `t_ns` on the line through `(ta, a)` and `(tb, b)`: position linear, attitude
/// along the shortest rotation from `a` to `b` (slerp; beyond `b` continued at the same rate).
fn blend(ta: i64, a: &CameraPose, tb: i64, b: &CameraPose, t_ns: i64) -> CameraPose {
    let s = if tb > ta {
        (t_ns - ta) as f64 / (tb - ta) as f64
    } else {
        0.0
    };
    let position = a.position.lerp(&b.position, s);
    let q = if (0.0..=1.0).contains(&s) {
        a.world_from_cam
            .try_slerp(&b.world_from_cam, s, 1e-9)
            .unwrap_or(a.world_from_cam)
    } else {
        let mut delta = b.world_from_cam * a.world_from_cam.inverse();
        if delta.w < 0.0 {
            delta = UnitQuaternion::new_unchecked(-delta.into_inner());
        }
        delta.powf(s) * a.world_from_cam
    };
    CameraPose::new(position, q)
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
            Some(blend(*ta, a, *tb, b, t_ns))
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
    extrapolate_max_ns: i64,
    samples: VecDeque<(i64, CameraPose)>,
}

impl MobilePoses {
    /// An empty buffer.
    pub fn new(gimbal_from_cam: UnitQuaternion<f64>, history_s: f64, max_gap_s: f64) -> Self {
        Self {
            gimbal_from_cam,
            history_ns: (history_s * 1e9) as i64,
            max_gap_ns: (max_gap_s * 1e9) as i64,
            extrapolate_max_ns: (max_gap_s * 1e9) as i64,
            samples: VecDeque::new(),
        }
    }

    /// Frames up to `extrapolate_max_s` ahead of the newest sample get an extrapolated pose
    /// (default: `max_gap_s`, the limit a pose was held before).
    pub fn with_extrapolation(mut self, extrapolate_max_s: f64) -> Self {
        self.extrapolate_max_ns = (extrapolate_max_s * 1e9).round() as i64;
        self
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

    /// The pose at `t_ns`, if samples lie within the allowed gap or extrapolation limit.
    pub fn pose_at(&self, t_ns: i64) -> Option<CameraPose> {
        self.lookup(t_ns).pose()
    }

    /// The pose at `t_ns`: interpolated between the samples around it, extrapolated from
    /// the last two up to `extrapolate_max_s` past the newest, stale beyond that.
    pub fn lookup(&self, t_ns: i64) -> PoseLookup {
        // `push` keeps the buffer contiguous.
        let samples = self.samples.as_slices().0;
        let Some((tn, newest)) = samples.last() else {
            return PoseLookup::Missing;
        };
        if t_ns <= *tn {
            return interpolate(samples, t_ns, self.max_gap_ns)
                .map_or(PoseLookup::Missing, PoseLookup::Interpolated);
        }
        let ahead_ns = t_ns - tn;
        if ahead_ns > self.extrapolate_max_ns {
            return PoseLookup::Stale { ahead_ns };
        }
        let pose = match samples.len().checked_sub(2).and_then(|i| samples.get(i)) {
            Some((tp, prev)) if tn - tp <= self.max_gap_ns => blend(*tp, prev, *tn, newest, t_ns),
            _ => *newest,
        };
        PoseLookup::Extrapolated(pose)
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

    fn yawed(t_ns: i64, position: [f64; 3], yaw: f64) -> PoseSample {
        let h = 0.5 * yaw;
        PoseSample {
            t_ns,
            position,
            world_from_body: [h.cos(), 0.0, 0.0, h.sin()],
            gimbal_ypr: [0.0, 0.0, 0.0],
        }
    }

    /// Hand-worked: half way between (0,0,0) yawed 0 and (2,4,-6) yawed 90°, the camera is
    /// at (1,2,-3) yawed 45°: `world_from_cam = [cos 22.5°, 0, 0, sin 22.5°]`.
    #[test]
    fn a_frame_between_two_poses_gets_the_midpoint_and_the_slerp() {
        let mut m = MobilePoses::new(UnitQuaternion::identity(), 5.0, 0.2);
        m.push(&yawed(2_000_000_000, [0.0, 0.0, 0.0], 0.0));
        m.push(&yawed(
            2_100_000_000,
            [2.0, 4.0, -6.0],
            std::f64::consts::FRAC_PI_2,
        ));
        let PoseLookup::Interpolated(p) = m.lookup(2_050_000_000) else {
            panic!("not interpolated: {:?}", m.lookup(2_050_000_000));
        };
        assert!((p.position - Vector3::new(1.0, 2.0, -3.0)).norm() < 1e-12);
        let q = p.world_from_cam;
        let h = 22.5f64.to_radians();
        let expected = [h.cos(), 0.0, 0.0, h.sin()];
        for (got, want) in [q.w, q.i, q.j, q.k].iter().zip(expected) {
            assert!((got - want).abs() < 1e-12, "{q:?}");
        }
        // A quarter of the way: yaw 22.5°, not the midpoint.
        let p = m.pose_at(2_025_000_000).unwrap();
        let axis = p.world_from_cam * Vector3::x();
        assert!((axis.y.atan2(axis.x) - h).abs() < 1e-12);
        assert!((p.position.x - 0.5).abs() < 1e-12);
    }

    #[test]
    fn frames_ahead_of_the_pose_stream_are_extrapolated_up_to_the_limit_then_counted_stale() {
        let mut m = MobilePoses::new(UnitQuaternion::identity(), 5.0, 0.2).with_extrapolation(0.1);
        m.push(&yawed(1_000_000_000, [0.0, 0.0, -1.0], 0.0));
        m.push(&yawed(1_100_000_000, [1.0, 0.0, -1.0], 0.1));
        // 50 ms past the newest sample: moving on at 10 m/s and 1 rad/s.
        let PoseLookup::Extrapolated(p) = m.lookup(1_150_000_000) else {
            panic!("not extrapolated");
        };
        assert!((p.position.x - 1.5).abs() < 1e-12, "{}", p.position.x);
        let axis = p.world_from_cam * Vector3::x();
        assert!((axis.y.atan2(axis.x) - 0.15).abs() < 1e-12);
        // Exactly at the limit: still extrapolated.
        let at_limit = m.lookup(1_200_000_000);
        assert!(
            matches!(at_limit, PoseLookup::Extrapolated(p) if (p.position.x - 2.0).abs() < 1e-12)
        );
        // One nanosecond beyond: stale, dropped and counted.
        let beyond = m.lookup(1_200_000_001);
        assert_eq!(
            beyond,
            PoseLookup::Stale {
                ahead_ns: 100_000_001
            }
        );
        let mut counts = PoseCounts::default();
        let mut status = EdgeStatus::default();
        assert!(counts.count(at_limit, 1_200_000_000, &mut status).is_some());
        assert!(counts.count(beyond, 1_200_000_001, &mut status).is_none());
        assert!(counts
            .count(m.lookup(1_300_000_000), 1_300_000_000, &mut status)
            .is_none());
        assert_eq!(
            (counts.extrapolated, counts.stale, counts.missing),
            (1, 2, 0)
        );
        assert_eq!(status.frames_without_pose, 2);
        assert_eq!(
            (status.frames_pose_extrapolated, status.frames_pose_stale),
            (1, 2),
            "the status carries the counts"
        );
        let err = status.last_error.clone().unwrap_or_default();
        assert!(
            err.contains("pose_stale 2") && err.contains("0.200 s"),
            "{err}"
        );
        // Frames within the samples are interpolations, not counted.
        assert!(counts
            .count(m.lookup(1_050_000_000), 0, &mut status)
            .is_some());
        assert_eq!(counts.extrapolated, 1);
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
