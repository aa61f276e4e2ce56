//! Oriented boxes between image pixels and the line-of-sight plane (DESIGN.md, "the edge
//! measures the tilt in that same line-of-sight frame").
//!
//! The filter predicts roll and pitch in the plane ⟂ the line of sight `l` of the target,
//! against `e_r` (image right) and `e_u` (image up) of [`protocol::tilt::los_basis`]. A box's
//! pixel angle equals that roll only where the lens maps the plane to pixels by a similarity
//! (the optical axis of a square-pixel lens); off axis a pinhole turns a level rotor disc by
//! about `atan(tan el · sin az)` (3.8° at az 20°, el 11°) and lens distortion adds its own turn.
//! So the edge takes the box's axis end points through the lens inverse to rays, projects them
//! centrally onto the plane ⟂ `l` at the box centre's line of sight and measures lengths and
//! the angle there ([`plane_box`]); the labeler goes the other way ([`pixel_box`]). The carried
//! half axes are conjugate half-diameters of the box's inscribed ellipse, whose principal axes
//! give the box on the other side (an affine map takes the ellipse of an imaged rotor disc to
//! the ellipse in the plane exactly).
//!
//! Plane coordinates are `(x, y) = (q·e_r, −q·e_u)` for the point `q = r/(r·l)` of a ray `r`:
//! x right and y down like pixels, so an angle from +x towards +y is clockwise on screen, as a
//! box angle and the image roll are. Lengths are expressed in *centre pixels* (plane length
//! divided by the camera's radians per pixel), so the box model's pixel noise terms keep
//! their meaning.

use crate::camera::CameraGeometry;
use crate::obb::{canonical, Obb};
use nalgebra::{Vector2, Vector3};
use protocol::tilt::{los_basis, LosBasis};

/// An oriented box in the line-of-sight plane of its centre.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlaneBox {
    /// Length of the box's first axis (centre pixels).
    pub w: f64,
    /// Extent across the first axis (centre pixels).
    pub h: f64,
    /// Angle of the first axis from `e_r` towards `−e_u` (rad; clockwise on screen).
    pub angle: f64,
}

/// Plane coordinates of a ray in the line-of-sight frame `basis`; `None` when the ray does
/// not point into the half space in front of the plane.
fn to_plane(basis: &LosBasis, ray: &Vector3<f64>) -> Option<Vector2<f64>> {
    let along = ray.dot(&basis.l);
    if along.is_nan() || along <= 1e-6 {
        return None;
    }
    let q = ray / along;
    Some(Vector2::new(q.dot(&basis.e_r), -q.dot(&basis.e_u)))
}

/// The ray through plane coordinates `x` of the line-of-sight frame `basis`.
fn from_plane(basis: &LosBasis, x: &Vector2<f64>) -> Vector3<f64> {
    basis.l + basis.e_r * x.x - basis.e_u * x.y
}

/// Principal sides and angle of the ellipse with conjugate half-diameters `a` and `c`: the
/// eigen-decomposition of `a aᵀ + c cᵀ`. A box is carried through a lens by its half axes, which
/// a non-conformal map (a pinhole off axis stretches the image radially by 1/cos θ) leaves
/// conjugate but no longer perpendicular; the tight box of the carried shape is along the
/// principal axes, and a round trip through the inverse map returns the original box exactly
/// (to the map's linearisation). Sides are full lengths (2 × semi-axes).
fn principal(a: Vector2<f64>, c: Vector2<f64>) -> Option<(f64, f64, f64)> {
    let (sxx, syy, sxy) = (
        a.x * a.x + c.x * c.x,
        a.y * a.y + c.y * c.y,
        a.x * a.y + c.x * c.y,
    );
    let mean = 0.5 * (sxx + syy);
    let spread = (0.5 * (sxx - syy)).hypot(sxy);
    let (l1, l2) = (mean + spread, (mean - spread).max(0.0));
    if !(l1 > 0.0 && l1.is_finite()) {
        return None;
    }
    let angle = 0.5 * (2.0 * sxy).atan2(sxx - syy);
    Some((2.0 * l1.sqrt(), 2.0 * l2.sqrt(), angle))
}

/// The half axes of a box of sides `w`, `h` at `angle` (same unit as the sides).
fn half_axes(w: f64, h: f64, angle: f64) -> (Vector2<f64>, Vector2<f64>) {
    let (s, c) = angle.sin_cos();
    (
        Vector2::new(c, s) * (0.5 * w),
        Vector2::new(-s, c) * (0.5 * h),
    )
}

/// The pixel box `b` measured in the line-of-sight plane of its centre: the end points of its
/// two axes through the lens inverse, projected onto the plane. `None` for a box whose points
/// do not image in front of the camera or whose sizes are not finite and positive.
pub fn plane_box(camera: &CameraGeometry, b: &Obb) -> Option<PlaneBox> {
    plane_box_along(camera, b, &camera.ray(f64::from(b.cx), f64::from(b.cy)))
}

/// [`plane_box`] for a caller that already holds the line of sight `centre_ray` of the box
/// centre (the edge's bearing), so the lens inverse of the centre is not run twice.
pub fn plane_box_along(
    camera: &CameraGeometry,
    b: &Obb,
    centre_ray: &Vector3<f64>,
) -> Option<PlaneBox> {
    let (cx, cy) = (f64::from(b.cx), f64::from(b.cy));
    let (w, h, angle) = (f64::from(b.w), f64::from(b.h), f64::from(b.angle));
    if !([cx, cy, w, h, angle].iter().all(|x| x.is_finite()) && w > 0.0 && h > 0.0) {
        return None;
    }
    let basis = los_basis(centre_ray);
    let (a, c) = half_axes(w, h, angle);
    let centre = Vector2::new(cx, cy);
    let at = |p: Vector2<f64>| to_plane(&basis, &camera.ray(p.x, p.y));
    let scale = 0.5 / camera.rad_per_px();
    let axis = (at(centre + a)? - at(centre - a)?) * scale;
    let across = (at(centre + c)? - at(centre - c)?) * scale;
    let (w, h, angle) = principal(axis, across)?;
    Some(PlaneBox { w, h, angle })
}

/// The pixel box whose centre is `(cx, cy)` and whose line-of-sight-plane shape is `plane`:
/// the plane box's axis end points through the lens forward model (the labeler's box, the
/// inverse of [`plane_box`]). Canonical (`w ≥ h`); `None` where a point does not image.
pub fn pixel_box(camera: &CameraGeometry, cx: f64, cy: f64, plane: &PlaneBox) -> Option<Obb> {
    let basis = los_basis(&camera.ray(cx, cy));
    let rpp = camera.rad_per_px();
    let (a, c) = half_axes(plane.w * rpp, plane.h * rpp, plane.angle);
    let at = |x: Vector2<f64>| -> Option<Vector2<f64>> {
        let (u, v) = camera.pixel(&from_plane(&basis, &x))?;
        Some(Vector2::new(u, v))
    };
    let axis = (at(a)? - at(-a)?) * 0.5;
    let across = (at(c)? - at(-c)?) * 0.5;
    let (w, h, angle) = principal(axis, across)?;
    let (cx, cy, w, h, angle) = canonical(cx as f32, cy as f32, w as f32, h as f32, angle as f32);
    Some(Obb {
        cx,
        cy,
        w,
        h,
        angle,
        score: 1.0,
        class: 0,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::CameraModelConfig;
    use protocol::angle::wrap_half_pi;

    fn pinhole(distortion: Vec<f64>) -> CameraGeometry {
        CameraGeometry::from_config(&CameraModelConfig::Pinhole {
            fx: 700.0,
            fy: 700.0,
            cx: 640.0,
            cy: 360.0,
            width: 1280,
            height: 720,
            distortion,
        })
        .unwrap()
    }

    fn obb(cx: f64, cy: f64, w: f64, h: f64, angle: f64) -> Obb {
        Obb {
            cx: cx as f32,
            cy: cy as f32,
            w: w as f32,
            h: h as f32,
            angle: angle as f32,
            score: 0.9,
            class: 0,
        }
    }

    /// On the optical axis of a square-pixel undistorted pinhole the plane is a similarity of
    /// the image: the plane box is the pixel box.
    #[test]
    fn on_axis_the_plane_box_is_the_pixel_box() {
        let cam = pinhole(vec![]);
        let p = plane_box(&cam, &obb(640.0, 360.0, 30.0, 12.0, 0.4)).unwrap();
        // The box's f32 angle is 0.4 to 6e-9.
        assert!((p.angle - 0.4).abs() < 1e-7, "{p:?}");
        assert!(
            (p.w - 30.0).abs() < 1e-3 && (p.h - 12.0).abs() < 1e-3,
            "{p:?}"
        );
    }

    /// A hand case: a level segment in the plane at the pinhole's image point of (az 20°,
    /// el 11°) images turned by `atan(tan el · sin az)` (+3.8°: the derivative of
    /// `(y/x, z/x)` along `e_r`); a fatter box turns more (its principal axes feel the radial
    /// stretch), and both read back level.
    #[test]
    fn off_axis_a_level_box_images_turned_by_the_pinhole_rotation() {
        let cam = pinhole(vec![]);
        let l = protocol::geometry::los_from_bearing(20f64.to_radians(), 11f64.to_radians());
        let (u, v) = cam.pixel(&l).unwrap();
        let segment = PlaneBox {
            w: 30.0,
            h: 0.03,
            angle: 0.0,
        };
        let b = pixel_box(&cam, u, v, &segment).unwrap();
        let turn = (11f64.to_radians().tan() * 20f64.to_radians().sin()).atan();
        assert!(
            (f64::from(b.angle) - turn).abs() < 0.05f64.to_radians(),
            "{}° vs {}°",
            f64::from(b.angle).to_degrees(),
            turn.to_degrees()
        );
        let back = plane_box(&cam, &b).unwrap();
        assert!(wrap_half_pi(back.angle).abs() < 1e-3, "{back:?}");
        let level = PlaneBox { h: 10.0, ..segment };
        let fat = pixel_box(&cam, u, v, &level).unwrap();
        assert!(f64::from(fat.angle) > turn + 0.1f64.to_radians(), "{fat:?}");
        let back = plane_box(&cam, &fat).unwrap();
        assert!(wrap_half_pi(back.angle).abs() < 1e-3, "{back:?}");
    }

    /// `plane_box` inverts `pixel_box` through a distorted lens, everywhere in the image.
    #[test]
    fn plane_and_pixel_boxes_round_trip_through_a_distorted_lens() {
        let cam = pinhole(vec![-0.12, 0.03, 0.0005, -0.0003, 0.0]);
        for &(u, v) in &[
            (640.0, 360.0),
            (60.0, 40.0),
            (1220.0, 680.0),
            (900.0, 100.0),
        ] {
            for angle in [-1.2f64, -0.3, 0.0, 0.7, 1.4] {
                let plane = PlaneBox {
                    w: 40.0,
                    h: 16.0,
                    angle,
                };
                let b = pixel_box(&cam, u, v, &plane).unwrap();
                let back = plane_box(&cam, &b).unwrap();
                assert!(
                    wrap_half_pi(back.angle - angle).abs() < 2e-3,
                    "({u}, {v}) {angle}: {back:?}"
                );
                assert!(
                    (back.w - 40.0).abs() < 0.1 && (back.h - 16.0).abs() < 0.1,
                    "{back:?}"
                );
            }
        }
    }

    #[test]
    fn degenerate_boxes_give_none() {
        let cam = pinhole(vec![]);
        assert!(plane_box(&cam, &obb(640.0, 360.0, 0.0, 10.0, 0.0)).is_none());
        assert!(plane_box(&cam, &obb(f64::NAN, 360.0, 20.0, 10.0, 0.0)).is_none());
    }
}
