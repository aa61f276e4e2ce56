//! The independent reference geometry of the `independent_geometry` tests of protocol, sim-net
//! and edge-node, written from first principles and sharing no code with `protocol::geometry`
//! or `protocol::tilt`: elementary rotations, a camera attitude built from the world
//! directions of its axes, bearings, and the image tilt taken in the plane ⟂ the line of sight
//! against the camera's up projected onto it and `right = l × up` (DESIGN.md's definition).
//! Each crate's test includes this file by path, so the three checks use one reference.

#![allow(dead_code)]

use nalgebra::{Matrix3, Vector3};
use std::f64::consts::{FRAC_PI_2, PI};

/// A 3-vector of f64.
pub type V3 = Vector3<f64>;

/// Rotation about x by `a` (rad).
#[rustfmt::skip]
pub fn rot_x(a: f64) -> Matrix3<f64> {
    let (s, c) = a.sin_cos();
    Matrix3::new(1.0, 0.0, 0.0,
                 0.0, c,   -s,
                 0.0, s,   c)
}

/// Rotation about y by `a` (rad).
#[rustfmt::skip]
pub fn rot_y(a: f64) -> Matrix3<f64> {
    let (s, c) = a.sin_cos();
    Matrix3::new(c,   0.0, s,
                 0.0, 1.0, 0.0,
                 -s,  0.0, c)
}

/// Rotation about z by `a` (rad).
#[rustfmt::skip]
pub fn rot_z(a: f64) -> Matrix3<f64> {
    let (s, c) = a.sin_cos();
    Matrix3::new(c,   -s,  0.0,
                 s,   c,   0.0,
                 0.0, 0.0, 1.0)
}

/// `world_from_cam` of a camera whose optical axis has yaw `yaw` (from north towards east) and
/// elevation `pitch_up` (up positive), turned by `roll` about the optical axis (the image's
/// right side going down for a positive roll), all in radians. Built from what the camera axes
/// point at: the columns are the world (NED) directions of the camera's forward (optical
/// axis), right and down axes (FRD).
pub fn world_from_cam(yaw: f64, pitch_up: f64, roll: f64) -> Matrix3<f64> {
    let forward = V3::new(
        pitch_up.cos() * yaw.cos(),
        pitch_up.cos() * yaw.sin(),
        -pitch_up.sin(),
    );
    // Before the roll, image right is horizontal, 90° clockwise (seen from above) from the
    // optical axis' heading; image down completes the right-handed FRD triad.
    let right0 = V3::new(-yaw.sin(), yaw.cos(), 0.0);
    let down0 = forward.cross(&right0);
    let right = right0 * roll.cos() + down0 * roll.sin();
    let down = down0 * roll.cos() - right0 * roll.sin();
    Matrix3::from_columns(&[forward, right, down])
}

/// Azimuth (right positive) and elevation (below the optical axis positive) of a camera-frame
/// direction.
pub fn az_el(p: &V3) -> (f64, f64) {
    (p.y.atan2(p.x), p.z.atan2(p.x.hypot(p.y)))
}

/// Unit camera-frame direction of an azimuth and elevation.
pub fn ray(az: f64, el: f64) -> V3 {
    V3::new(el.cos() * az.cos(), el.cos() * az.sin(), el.sin())
}

/// The camera's up projected onto the plane ⟂ `l`, and `right = l × up`: `(right, up)`.
pub fn los_basis(l: &V3) -> (V3, V3) {
    let cam_up = V3::new(0.0, 0.0, -1.0);
    let up = (cam_up - l * cam_up.dot(l)).normalize();
    (l.cross(&up), up)
}

/// Image roll and pitch of the camera-frame thrust `n` of a target at `p`.
pub fn los_tilt(n: &V3, p: &V3) -> (f64, f64) {
    let l = p.normalize();
    let (right, up) = los_basis(&l);
    (n.dot(&right).atan2(n.dot(&up)), -n.dot(&l).asin())
}

/// Wraps an angle to [−π/2, π/2) (an oriented box's roll is π-periodic).
pub fn wrap_half(a: f64) -> f64 {
    let w = (a + FRAC_PI_2).rem_euclid(PI) - FRAC_PI_2;
    if w >= FRAC_PI_2 {
        w - PI
    } else {
        w
    }
}
