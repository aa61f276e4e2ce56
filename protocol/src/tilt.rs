//! Rotorcraft thrust direction and the image-domain tilt it produces (paper sections 2.3, 4.2).

use crate::angle::{fast_atan2, wrap_pi};
use crate::GRAVITY;
use nalgebra::Vector3;

/// Unit thrust direction ("equivalent normal") of a rotorcraft in the NED world:
/// `n = normalize(a + k_d·v − [0, 0, g])` (DESIGN.md; hover gives `[0, 0, −1]`).
///
/// Departs from paper eq. (normal_from_acc): the paper's `Ry(atan2(a_x,g))·Rx(atan2(a_y,g))`
/// form flips the north component for standard rotation matrices (known defect 1) and ignores
/// `a_z` and rotor drag (defect 2). `k_d ≥ 0` is a linear rotor-drag coefficient (1/s).
/// In free fall the thrust is undefined; the hover direction is returned then.
pub fn thrust_direction(a_world: &Vector3<f64>, v_world: &Vector3<f64>, k_d: f64) -> Vector3<f64> {
    let t = a_world + v_world * k_d - Vector3::new(0.0, 0.0, GRAVITY);
    let norm = t.norm();
    if norm > 1e-9 && norm.is_finite() {
        t / norm
    } else {
        Vector3::new(0.0, 0.0, -1.0)
    }
}

/// Image-domain roll and pitch of a thrust direction (paper eq. img_tilt).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ImageTilt {
    /// Image roll: lean of the thrust towards the image right, clockwise positive on screen,
    /// wrapped to `[-π, π)`. An oriented box only gives it modulo π.
    pub roll: f64,
    /// Image pitch: `−asin(n·l)`; a level UAV above the camera reads negative.
    pub pitch: f64,
}

/// The line-of-sight frame of a camera-frame point `p_cam` (paper eq. img_tilt): the unit line
/// of sight `l`, `e_r = normalize([−sin az, cos az, 0])` (image right, in the plane ⟂ `l`) and
/// `e_u = e_r × l` (image up). The edge node measures roll and pitch in this frame, the filter
/// predicts them in it: one definition for both.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LosBasis {
    /// Unit line of sight.
    pub l: Vector3<f64>,
    /// Image-right unit vector ⟂ `l`.
    pub e_r: Vector3<f64>,
    /// Image-up unit vector ⟂ `l` and `e_r`.
    pub e_u: Vector3<f64>,
}

/// [`LosBasis`] of `p_cam` (any length; the zero vector reads as the optical axis).
pub fn los_basis(p_cam: &Vector3<f64>) -> LosBasis {
    let range = p_cam.norm();
    let l = if range > 0.0 {
        p_cam / range
    } else {
        Vector3::new(1.0, 0.0, 0.0)
    };
    // With az = atan2(y, x), el = atan2(z, ρ): e_r = [−sin az, cos az, 0] and
    // e_u = e_r × l = [cos az·sin el, sin az·sin el, −cos el], written without trigonometry.
    let rho = (p_cam.x * p_cam.x + p_cam.y * p_cam.y).sqrt();
    let (e_r, e_u) = if rho > 0.0 && range > 0.0 {
        let (ca, sa) = (p_cam.x / rho, p_cam.y / rho);
        let (ce, se) = (rho / range, p_cam.z / range);
        (
            Vector3::new(-sa, ca, 0.0),
            Vector3::new(ca * se, sa * se, -ce),
        )
    } else {
        // Degenerate line of sight along the camera z axis: any orthonormal pair.
        let e_r = Vector3::new(0.0, 1.0, 0.0);
        let e_u = e_r.cross(&l);
        (e_r, e_u)
    };
    LosBasis { l, e_r, e_u }
}

/// Paper eq. (img_tilt) for a camera-frame thrust direction `n_cam` of a target at `p_cam`:
/// `e_r = normalize([−sin az, cos az, 0])`, `e_u = normalize(e_r × l)`,
/// `roll = wrap(atan2(n·e_r, n·e_u))`, `pitch = −asin(clip(n·l))`.
pub fn image_tilt(n_cam: &Vector3<f64>, p_cam: &Vector3<f64>) -> ImageTilt {
    let LosBasis { l, e_r, e_u } = los_basis(p_cam);
    ImageTilt {
        roll: wrap_pi(fast_atan2(n_cam.dot(&e_r), n_cam.dot(&e_u))),
        pitch: -(n_cam.dot(&l).clamp(-1.0, 1.0)).asin(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::{world_from_cam_from_ypr, CameraPose};
    use nalgebra::{Rotation3, Vector3};

    /// The paper's literal eq. (normal_from_acc) with standard rotation matrices.
    fn paper_literal_normal(a: &Vector3<f64>) -> Vector3<f64> {
        let theta = a.x.atan2(GRAVITY);
        let phi = a.y.atan2(GRAVITY);
        let ry = Rotation3::from_axis_angle(&Vector3::y_axis(), theta);
        let rx = Rotation3::from_axis_angle(&Vector3::x_axis(), phi);
        ry * rx * Vector3::new(0.0, 0.0, -1.0)
    }

    #[test]
    fn hover_thrust_points_up() {
        let n = thrust_direction(&Vector3::zeros(), &Vector3::zeros(), 0.0);
        assert!((n - Vector3::new(0.0, 0.0, -1.0)).norm() < 1e-15);
    }

    /// Defect 1: a rotorcraft accelerating north leans north; the literal paper formula leans
    /// it south. Our form agrees with the paper's magnitude `atan(a/g)` and on the east axis.
    #[test]
    fn defect1_north_acceleration_leans_north() {
        let a = Vector3::new(3.0, 0.0, 0.0);
        let n = thrust_direction(&a, &Vector3::zeros(), 0.0);
        assert!(n.x > 0.0, "thrust leans north: {n:?}");
        let tilt = n.x.atan2(-n.z);
        assert!((tilt - (3.0f64 / GRAVITY).atan()).abs() < 1e-12);
        let literal = paper_literal_normal(&a);
        assert!(
            literal.x < 0.0,
            "the literal paper formula has the wrong sign"
        );
        // East axis: both agree.
        let a_e = Vector3::new(0.0, 2.0, 0.0);
        let ours = thrust_direction(&a_e, &Vector3::zeros(), 0.0);
        let lit = paper_literal_normal(&a_e);
        assert!((ours - lit).norm() < 1e-12, "{ours:?} vs {lit:?}");
    }

    /// Defect 2: cruising at 10 m/s with drag 0.3/s and zero acceleration leans ~17°.
    #[test]
    fn defect2_drag_tilts_cruise() {
        let n = thrust_direction(&Vector3::zeros(), &Vector3::new(10.0, 0.0, 0.0), 0.3);
        let tilt_deg = n.x.atan2(-n.z).to_degrees();
        assert!((tilt_deg - 17.0).abs() < 0.1, "{tilt_deg}");
    }

    #[test]
    fn level_uav_at_camera_height_has_zero_tilt() {
        let pose = CameraPose::new(Vector3::zeros(), world_from_cam_from_ypr(0.3, 0.0, 0.0));
        let p_world = Vector3::new(80.0 * 0.3f64.cos(), 80.0 * 0.3f64.sin(), 0.0);
        let n_cam = pose.dir_cam_from_world(&Vector3::new(0.0, 0.0, -1.0));
        let t = image_tilt(&n_cam, &pose.cam_from_world(&p_world));
        assert!(t.roll.abs() < 1e-12 && t.pitch.abs() < 1e-12, "{t:?}");
    }

    /// Defect 3 note: a level UAV above a level camera reads a negative pitch equal to minus the
    /// elevation angle of the line of sight above the horizon.
    #[test]
    fn level_uav_above_camera_reads_negative_depression_pitch() {
        let pose = CameraPose::new(Vector3::zeros(), world_from_cam_from_ypr(0.0, 0.0, 0.0));
        let p_world = Vector3::new(100.0, 0.0, -30.0);
        let n_cam = pose.dir_cam_from_world(&Vector3::new(0.0, 0.0, -1.0));
        let t = image_tilt(&n_cam, &pose.cam_from_world(&p_world));
        let elevation_above_horizon = (30.0f64).atan2(100.0);
        assert!((t.pitch + elevation_above_horizon).abs() < 1e-12, "{t:?}");
        assert!(t.roll.abs() < 1e-12);
    }

    /// Hand case: camera looking north, UAV straight ahead accelerating east at g·tan(20°):
    /// image roll +20° (leans to the image right, clockwise), pitch 0.
    #[test]
    fn east_acceleration_seen_from_south_rolls_right() {
        let pose = CameraPose::new(Vector3::zeros(), world_from_cam_from_ypr(0.0, 0.0, 0.0));
        let a = Vector3::new(0.0, GRAVITY * 20f64.to_radians().tan(), 0.0);
        let n_cam = pose.dir_cam_from_world(&thrust_direction(&a, &Vector3::zeros(), 0.0));
        let t = image_tilt(&n_cam, &pose.cam_from_world(&Vector3::new(50.0, 0.0, 0.0)));
        assert!((t.roll - 20f64.to_radians()).abs() < 1e-12, "{t:?}");
        assert!(t.pitch.abs() < 1e-12);
        // Accelerating north (towards the camera's view direction, away from it) pitches the
        // thrust along the line of sight: pitch = -asin(n·l) = -20°.
        let a = Vector3::new(GRAVITY * 20f64.to_radians().tan(), 0.0, 0.0);
        let n_cam = pose.dir_cam_from_world(&thrust_direction(&a, &Vector3::zeros(), 0.0));
        let t = image_tilt(&n_cam, &pose.cam_from_world(&Vector3::new(50.0, 0.0, 0.0)));
        assert!((t.pitch + 20f64.to_radians()).abs() < 1e-12, "{t:?}");
        assert!(t.roll.abs() < 1e-12);
    }

    /// Defect 5: eq. (acc_tilt_simple) `roll ≈ atan(a_y/g)` holds only for a camera looking
    /// along +x. A camera looking east sees an east acceleration as pitch, not roll.
    #[test]
    fn defect5_simple_relation_fails_for_other_view_directions() {
        let pose = CameraPose::new(
            Vector3::zeros(),
            world_from_cam_from_ypr(std::f64::consts::FRAC_PI_2, 0.0, 0.0),
        );
        let a = Vector3::new(0.0, 3.0, 0.0);
        let n_cam = pose.dir_cam_from_world(&thrust_direction(&a, &Vector3::zeros(), 0.0));
        let t = image_tilt(&n_cam, &pose.cam_from_world(&Vector3::new(0.0, 60.0, 0.0)));
        assert!(t.roll.abs() < 1e-12, "no roll: {t:?}");
        assert!((t.pitch.abs() - (3.0f64 / GRAVITY).atan()).abs() < 1e-12);
    }
}
