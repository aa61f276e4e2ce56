//! The attitude logs a render comes with: what a gimbal IMU and the UAV's own IMU would have
//! logged during the rendered flight, for the weak-prior labeling pipeline (`edge-node label`).
//!
//! The samples run at [`IMU_RATE_HZ`], offset from the frame times (so a labeler must match by
//! timestamp, not by row). The gimbal attitude is the camera's TRUE `world_from_cam` (the
//! camera frame is the gimbal frame: x along the optical axis), slerped between frames; the
//! UAV attitude is the body (FRD) frame whose up axis is the thrust direction the renderer
//! draws (`protocol::tilt::thrust_direction`) and whose nose points along the horizontal
//! velocity (north when hovering). The logs carry seeded white noise ([`with_noise`]); the
//! plan's samples are exact. Two layouts:
//! - `<ID>-imu.csv`, the generic CSV ([`GENERIC_HEADER`]);
//! - `Msg_<ID>.csv`, the authors' recorder layout ([`AUTHORS_HEADER`]): `time_s` since frame 0,
//!   gimbal frame and IMU roll/pitch/yaw in degrees (`g0..g5`), the UAV quaternion
//!   `ori_x..w` written in the UAV IMU's x/y-swapped axes (as their recorder does), angular
//!   rate `av_*` (rad/s, body) and acceleration `la_*` (m/s², world).

use super::plan::FrameTruth;
use crate::truth::TruthSeries;
use nalgebra::{Matrix3, Quaternion, Rotation3, UnitQuaternion, Vector3};
use protocol::tilt::thrust_direction;

/// Rate of the synthetic attitude logs (Hz).
pub const IMU_RATE_HZ: f64 = 100.0;

/// Offset of the first attitude sample before frame 0 (ns): not a multiple of any frame period.
pub const IMU_LEAD_NS: i64 = 7_000_000;

/// White noise (1σ per axis, deg) of the logged gimbal attitude: a good gimbal IMU.
pub const GIMBAL_NOISE_DEG: f64 = 0.2;

/// White noise (1σ per axis, deg) of the logged UAV attitude: a flight controller's AHRS.
pub const UAV_NOISE_DEG: f64 = 0.5;

/// Header of `<ID>-imu.csv`.
pub const GENERIC_HEADER: &str =
    "t_ns,gimbal_qw,gimbal_qx,gimbal_qy,gimbal_qz,uav_qw,uav_qx,uav_qy,uav_qz,fov_x_deg,fov_y_deg";

/// Header of `Msg_<ID>.csv`.
pub const AUTHORS_HEADER: &str = "time_s,angle_x,angle_y,tilt,g0,g1,g2,g3,g4,g5,ori_x,ori_y,ori_z,ori_w,av_x,av_y,av_z,la_x,la_y,la_z";

/// One attitude sample of the synthetic logs.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ImuSample {
    /// Time (ns, the render's capture clock).
    pub t_ns: i64,
    /// True `world_from_cam` (= `world_from_gimbal`).
    pub world_from_gimbal: UnitQuaternion<f64>,
    /// `world_from_uav` (body FRD; its −z is the thrust direction).
    pub world_from_uav: UnitQuaternion<f64>,
    /// Acceleration (m/s², world NED).
    pub accel_world: Vector3<f64>,
}

/// The body attitude of a rotorcraft whose thrust points along `n_thrust` (unit, world), with
/// the nose along the horizontal part of `v` (north when slower than 0.1 m/s).
pub fn world_from_uav(n_thrust: &Vector3<f64>, v: &Vector3<f64>) -> UnitQuaternion<f64> {
    let z = -n_thrust.normalize();
    let heading = if v.x.hypot(v.y) > 0.1 {
        Vector3::new(v.x, v.y, 0.0)
    } else {
        Vector3::x()
    };
    // Nose: the heading with its component along z removed (z is never horizontal here: the
    // thrust of a flying rotorcraft has an upward part).
    let x = (heading - z * z.dot(&heading)).normalize();
    let y = z.cross(&x);
    UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(Matrix3::from_columns(
        &[x, y, z],
    )))
}

/// The true camera attitude at `t_ns`, slerped between the frames around it (held at the ends).
pub fn gimbal_at(frames: &[FrameTruth], t_ns: i64) -> Option<UnitQuaternion<f64>> {
    let first = frames.first()?;
    let k = frames.partition_point(|f| f.t_ns <= t_ns);
    if k == 0 {
        return Some(first.true_pose.world_from_cam);
    }
    let a = &frames[k - 1];
    let Some(b) = frames.get(k) else {
        return Some(a.true_pose.world_from_cam);
    };
    let s = (t_ns - a.t_ns) as f64 / (b.t_ns - a.t_ns) as f64;
    let (qa, qb) = (a.true_pose.world_from_cam, b.true_pose.world_from_cam);
    Some(qa.try_slerp(&qb, s, 1e-12).unwrap_or(qa))
}

/// Attitude samples every `1/IMU_RATE_HZ` from [`IMU_LEAD_NS`] before the first frame until past
/// the last one (kinematics held at the trajectory's ends).
pub fn imu_samples(
    frames: &[FrameTruth],
    trajectory: &TruthSeries,
    drag_per_s: f64,
) -> Vec<ImuSample> {
    let (Some(first), Some(last), Some((t_start, t_end))) =
        (frames.first(), frames.last(), trajectory.span())
    else {
        return Vec::new();
    };
    let step_ns = (1e9 / IMU_RATE_HZ).round() as i64;
    let mut out = Vec::new();
    let mut t = first.t_ns - IMU_LEAD_NS;
    while t <= last.t_ns + step_ns {
        let kin = trajectory.at(t.clamp(t_start, t_end));
        if let (Some(kin), Some(gimbal)) = (kin, gimbal_at(frames, t)) {
            let n = thrust_direction(&kin.a, &kin.v, drag_per_s);
            out.push(ImuSample {
                t_ns: t,
                world_from_gimbal: gimbal,
                world_from_uav: world_from_uav(&n, &kin.v),
                accel_world: kin.a,
            });
        }
        t += step_ns;
    }
    out
}

/// The sample as an IMU logs it: each attitude turned by a small random rotation
/// ([`GIMBAL_NOISE_DEG`], [`UAV_NOISE_DEG`] per axis, body frame).
pub fn with_noise(s: &ImuSample, rng: &mut impl rand::Rng) -> ImuSample {
    let mut turn = |sigma_deg: f64| match rand_distr::Normal::new(0.0, sigma_deg.to_radians()) {
        Ok(n) => UnitQuaternion::from_scaled_axis(Vector3::new(
            rng.sample(n),
            rng.sample(n),
            rng.sample(n),
        )),
        Err(_) => UnitQuaternion::identity(),
    };
    ImuSample {
        world_from_gimbal: s.world_from_gimbal * turn(GIMBAL_NOISE_DEG),
        world_from_uav: s.world_from_uav * turn(UAV_NOISE_DEG),
        ..*s
    }
}

/// The same rotation in x/y-swapped axes (`S·R·S`, `S` the x/y reflection): how the authors'
/// UAV IMU reports its attitude. An involution.
pub fn swap_xy(q: &UnitQuaternion<f64>) -> UnitQuaternion<f64> {
    UnitQuaternion::new_unchecked(Quaternion::new(q.w, -q.j, -q.i, -q.k))
}

/// One row of `<ID>-imu.csv` (without the newline).
pub fn generic_row(s: &ImuSample, fov_deg: (f64, f64)) -> String {
    let (g, u) = (&s.world_from_gimbal, &s.world_from_uav);
    format!(
        "{},{},{},{},{},{},{},{},{},{},{}",
        s.t_ns, g.w, g.i, g.j, g.k, u.w, u.i, u.j, u.k, fov_deg.0, fov_deg.1
    )
}

/// One row of `Msg_<ID>.csv` (without the newline); `t0_ns` is frame 0's time and `prev` the
/// previous sample (for the angular rate).
pub fn authors_row(s: &ImuSample, prev: Option<&ImuSample>, t0_ns: i64) -> String {
    let (gr, gp, gy) = s.world_from_gimbal.euler_angles();
    let (ur, up, _) = s.world_from_uav.euler_angles();
    let tilt = (s.world_from_uav * Vector3::z()).z.clamp(-1.0, 1.0).acos();
    let av = match prev {
        Some(p) if s.t_ns > p.t_ns => {
            let dq = p.world_from_uav.inverse() * s.world_from_uav;
            dq.scaled_axis() / ((s.t_ns - p.t_ns) as f64 * 1e-9)
        }
        _ => Vector3::zeros(),
    };
    let ori = swap_xy(&s.world_from_uav);
    let a = s.accel_world;
    let deg = f64::to_degrees;
    format!(
        "{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{}",
        (s.t_ns - t0_ns) as f64 * 1e-9,
        deg(ur),
        deg(up),
        deg(tilt),
        deg(gr),
        deg(gp),
        deg(gy),
        deg(gr),
        deg(gp),
        deg(gy),
        ori.i,
        ori.j,
        ori.k,
        ori.w,
        av.x,
        av.y,
        av.z,
        a.x,
        a.y,
        a.z
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_body_up_axis_is_the_thrust_and_the_nose_follows_the_velocity() {
        let n = Vector3::new(0.3, -0.1, -1.0).normalize();
        let v = Vector3::new(0.0, 5.0, 0.0);
        let q = world_from_uav(&n, &v);
        assert!((q * Vector3::new(0.0, 0.0, -1.0) - n).norm() < 1e-12);
        let nose = q * Vector3::x();
        assert!(nose.y > 0.9 && nose.dot(&n).abs() < 1e-12, "{nose}");
        // Hovering: level, nose north.
        let q = world_from_uav(&Vector3::new(0.0, 0.0, -1.0), &Vector3::zeros());
        assert!(q.angle() < 1e-12);
    }

    #[test]
    fn the_axis_swap_is_its_own_inverse_and_is_the_reflection_conjugate() {
        let q = UnitQuaternion::from_euler_angles(0.2, -0.4, 1.1);
        assert!(swap_xy(&swap_xy(&q)).angle_to(&q) < 1e-12);
        let s = Matrix3::new(0.0, 1.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0);
        let expected = s * q.to_rotation_matrix().matrix() * s;
        assert!((swap_xy(&q).to_rotation_matrix().into_inner() - expected).norm() < 1e-12);
    }
}
