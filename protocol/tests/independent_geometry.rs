//! Independent geometry check of the image-domain tilt (issue 11, item 6).
//!
//! Everything the checks measure comes from a second implementation of the camera projection,
//! written in this file from first principles and sharing no code with `protocol::tilt` or
//! with `protocol::geometry`'s transforms, bearings and lens models: the camera attitude is
//! built from the world directions of its axes, a point goes to the camera frame by the
//! transpose of that matrix, and to pixels through (a) the paper's FOV-linear map
//! `u = W/2 + az/Θx·W, v = H/2 + el/Θy·H` and (b) an ideal pinhole `u = cx + fx·y/x,
//! v = cy + fy·z/x`. The airframe is a rotor disc (rim points in the plane ⟂ thrust) and a
//! thrust axis (two points along the thrust). The imaged roll is read off the pixels as the
//! angle of the projected thrust axis from screen-up (clockwise positive) or as the angle of
//! the disc's long axis from screen-right (clockwise positive), and |pitch| as `asin` of the
//! disc's minor/major ratio (a disc whose normal makes the angle `90° − |pitch|` with the line
//! of sight shows the ratio `|n·l| = |sin pitch|`).
//!
//! `protocol::tilt::image_tilt` is the function under test. The only calls into
//! `protocol::geometry` are in the test named `convention_*`, which checks that this file's
//! camera frame and lens models are the project's conventions (so that the other tests compare
//! like with like); no other test depends on them.
//!
//! What is found (and asserted):
//! - On the optical axis both lenses image the tilt exactly (pixel roll = roll, disc ratio =
//!   |sin pitch|).
//! - The DESIGN.md edge procedure (pixels → lens inverse → rays → plane ⟂ l → angle against
//!   camera-up/right there) recovers `image_tilt` exactly everywhere, for both lenses, rolled
//!   cameras and high elevations; a range-measuring camera also recovers the signed pitch.
//! - The FOV-linear map images the tilt exactly only on the horizon row (el = 0): off it, the
//!   map stretches the image horizontally by 1/cos el, so a raw pixel angle is NOT the
//!   line-of-sight roll there (thrust axis `atan(tan roll / cos el)`, edge-on disc
//!   `atan(tan roll · cos el)`).
//! - The pinhole maps e_u to screen-vertical but e_r to a direction turned clockwise by
//!   `atan(tan el · sin az)`, so an edge-on rotor disc of zero line-of-sight roll turns by
//!   exactly that (3.80° at az 20°/el 11°, 8.69° at 30°/17°, 20.61° at 45°/28°) while its
//!   thrust axis stays vertical; along the principal axes the pinhole stretches radially by
//!   1/cos(off-axis angle), so there too the pixel roll differs from the LOS roll unless it
//!   is 0 or 90°.
//!
//! Every check is written against the tilt function as a parameter; the last test feeds it
//! deliberately wrong conventions (roll sign flipped, e_r/e_u swapped, pitch sign flipped,
//! camera axes instead of the line-of-sight basis) and asserts that each is caught.

use nalgebra::{Matrix2, Matrix3, Vector2};
use std::f64::consts::{FRAC_PI_2, PI};

type V2 = Vector2<f64>;
#[path = "reference/mod.rs"]
mod reference;
use reference::{az_el, ray, world_from_cam, V3};

/// Standard gravity (m/s²), down in NED; written here rather than taken from `protocol`.
const G: f64 = 9.80665;

/// Tolerance of the exact identities (deg).
const EXACT_DEG: f64 = 0.01;

/// A tilt function under test: `(n_cam, p_cam) -> (roll, pitch)` in radians.
type TiltFn<'a> = &'a dyn Fn(&V3, &V3) -> (f64, f64);

fn image_tilt(n_cam: &V3, p_cam: &V3) -> (f64, f64) {
    let t = protocol::tilt::image_tilt(n_cam, p_cam);
    (t.roll, t.pitch)
}

// ---------------------------------------------------------------------------------------------
// The independent implementation.
// ---------------------------------------------------------------------------------------------

fn deg(x: f64) -> f64 {
    x.to_radians()
}

/// Angle difference wrapped to (−180°, 180°], in degrees.
fn diff_deg(a: f64, b: f64) -> f64 {
    let mut d = (a - b).to_degrees() % 360.0;
    if d > 180.0 {
        d -= 360.0;
    }
    if d <= -180.0 {
        d += 360.0;
    }
    d
}

/// Difference of two undirected axis angles (period 180°), in degrees, in (−90°, 90°].
fn axis_diff_deg(a: f64, b: f64) -> f64 {
    let mut d = (a - b).to_degrees() % 180.0;
    if d > 90.0 {
        d -= 180.0;
    }
    if d <= -90.0 {
        d += 180.0;
    }
    d
}

/// A camera: centre and attitude.
#[derive(Clone, Copy)]
struct Camera {
    centre: V3,
    world_from_cam: Matrix3<f64>,
}

impl Camera {
    fn new(centre: V3, yaw_deg: f64, pitch_deg: f64, roll_deg: f64) -> Self {
        Self {
            centre,
            world_from_cam: world_from_cam(deg(yaw_deg), deg(pitch_deg), deg(roll_deg)),
        }
    }
    fn point_cam(&self, p_world: &V3) -> V3 {
        self.world_from_cam.transpose() * (p_world - self.centre)
    }
    fn dir_cam(&self, d_world: &V3) -> V3 {
        self.world_from_cam.transpose() * d_world
    }
    fn point_world(&self, p_cam: &V3) -> V3 {
        self.centre + self.world_from_cam * p_cam
    }
}

/// The two lens models.
#[derive(Clone, Copy, Debug)]
enum Lens {
    /// The paper's linear field-of-view map.
    Fov {
        width: f64,
        height: f64,
        fov_x: f64,
        fov_y: f64,
    },
    /// An ideal (undistorted) pinhole.
    Pinhole { fx: f64, fy: f64, cx: f64, cy: f64 },
}

impl Lens {
    /// 1920×1080 with the given horizontal field of view and square pixels.
    fn fov(fov_x_deg: f64) -> Self {
        Lens::Fov {
            width: 1920.0,
            height: 1080.0,
            fov_x: deg(fov_x_deg),
            fov_y: deg(fov_x_deg * 1080.0 / 1920.0),
        }
    }
    /// 1920×1080 with focal length `f` (px), principal point at the centre.
    fn pinhole(f: f64) -> Self {
        Lens::Pinhole {
            fx: f,
            fy: f,
            cx: 960.0,
            cy: 540.0,
        }
    }
    fn project(&self, p: &V3) -> V2 {
        match *self {
            Lens::Fov {
                width,
                height,
                fov_x,
                fov_y,
            } => {
                let (az, el) = az_el(p);
                V2::new(
                    width / 2.0 + az / fov_x * width,
                    height / 2.0 + el / fov_y * height,
                )
            }
            Lens::Pinhole { fx, fy, cx, cy } => {
                assert!(p.x > 0.0, "behind the pinhole: {p:?}");
                V2::new(cx + fx * p.y / p.x, cy + fy * p.z / p.x)
            }
        }
    }
    /// Unit ray of a pixel (inverse of `project` up to range).
    fn unproject(&self, q: &V2) -> V3 {
        match *self {
            Lens::Fov {
                width,
                height,
                fov_x,
                fov_y,
            } => ray(
                (q.x - width / 2.0) / width * fov_x,
                (q.y - height / 2.0) / height * fov_y,
            ),
            Lens::Pinhole { fx, fy, cx, cy } => {
                V3::new(1.0, (q.x - cx) / fx, (q.y - cy) / fy).normalize()
            }
        }
    }
    /// Pixels per radian along u and v (for the closed forms below).
    fn focal(&self) -> (f64, f64) {
        match *self {
            Lens::Fov {
                width,
                height,
                fov_x,
                fov_y,
            } => (width / fov_x, height / fov_y),
            Lens::Pinhole { fx, fy, .. } => (fx, fy),
        }
    }
}

/// Thrust direction of a rotorcraft: `normalize(a + k_d·v − g·down)`.
fn thrust(a: V3, v: V3, k_d: f64) -> V3 {
    (a + v * k_d - V3::new(0.0, 0.0, G)).normalize()
}

/// The airframe: a rotor disc of radius `radius` centred at `centre` in the plane ⟂ `n`, and
/// a thrust axis `centre ± radius·n` (camera frame, m).
struct Airframe {
    centre: V3,
    n: V3,
    radius: f64,
}

impl Airframe {
    const RIM_POINTS: usize = 64;

    fn rim(&self) -> Vec<V3> {
        let helper = if self.n.x.abs() < 0.9 {
            V3::x()
        } else {
            V3::y()
        };
        let a = self.n.cross(&helper).normalize();
        let b = self.n.cross(&a);
        (0..Self::RIM_POINTS)
            .map(|k| {
                let t = 2.0 * PI * k as f64 / Self::RIM_POINTS as f64;
                self.centre + (a * t.cos() + b * t.sin()) * self.radius
            })
            .collect()
    }
    fn axis(&self) -> (V3, V3) {
        (
            self.centre - self.n * self.radius,
            self.centre + self.n * self.radius,
        )
    }
}

/// Principal axes of a symmetric 2×2 second-moment matrix in (right, down) coordinates: the
/// long axis' angle from +right towards +down (clockwise on screen), in [−90°, 90°), and the
/// minor/major ratio of the semi-axes.
fn axes_of(c: &Matrix2<f64>) -> (f64, f64) {
    let (a, b, d) = (c[(0, 0)], c[(0, 1)], c[(1, 1)]);
    let angle = 0.5 * (2.0 * b).atan2(a - d);
    let mean = 0.5 * (a + d);
    let half = (0.25 * (a - d) * (a - d) + b * b).sqrt();
    let ratio = ((mean - half).max(0.0) / (mean + half)).sqrt();
    (angle, ratio)
}

/// Principal axes of a point set in (right, down) coordinates (see [`axes_of`]). For points
/// spaced evenly in the parameter of an ellipse, the second moments are exactly half the
/// ellipse's `A·Aᵀ`, so these are the ellipse's axes.
fn point_axes(pts: &[V2]) -> (f64, f64) {
    let mean = pts.iter().sum::<V2>() / pts.len() as f64;
    let c = pts
        .iter()
        .map(|p| (p - mean) * (p - mean).transpose())
        .sum::<Matrix2<f64>>()
        / pts.len() as f64;
    axes_of(&c)
}

/// Angle of a (right, down) displacement from screen-up, clockwise positive.
fn angle_from_up(d: &V2) -> f64 {
    d.x.atan2(-d.y)
}

/// What a camera shows of the airframe, measured in raw pixels.
struct PixelTilt {
    /// Thrust-axis angle from screen-up, clockwise positive.
    axis_roll: f64,
    /// Disc long-axis angle from screen-right, clockwise positive (π-periodic).
    disc_roll: f64,
    /// asin(minor/major) of the disc.
    disc_pitch_abs: f64,
}

fn pixel_tilt(lens: &Lens, air: &Airframe) -> PixelTilt {
    let (base, tip) = air.axis();
    let d = lens.project(&tip) - lens.project(&base);
    let rim: Vec<V2> = air.rim().iter().map(|p| lens.project(p)).collect();
    let (disc_roll, ratio) = point_axes(&rim);
    PixelTilt {
        axis_roll: angle_from_up(&d),
        disc_roll,
        disc_pitch_abs: ratio.min(1.0).asin(),
    }
}

/// The DESIGN.md edge procedure on this file's pixels: every pixel through the lens inverse to
/// a ray, rays centrally projected onto the plane ⟂ l (l the ray of the centre's pixel) at unit
/// distance, and expressed against that plane's own up and right: up is the camera's up (−z)
/// with its l component removed, right is `l × up` (so right stays perpendicular to the camera
/// z axis). Coordinates are returned as (right, down) so that [`point_axes`] and
/// [`angle_from_up`] read them like pixels.
fn los_plane_tilt(lens: &Lens, air: &Airframe) -> PixelTilt {
    let l = lens.unproject(&lens.project(&air.centre));
    let cam_up = V3::new(0.0, 0.0, -1.0);
    let up = (cam_up - l * cam_up.dot(&l)).normalize();
    let right = l.cross(&up);
    let to_plane = |p: &V3| {
        let r = lens.unproject(&lens.project(p));
        let q = r / r.dot(&l) - l;
        V2::new(q.dot(&right), -q.dot(&up))
    };
    let (base, tip) = air.axis();
    let d = to_plane(&tip) - to_plane(&base);
    let rim: Vec<V2> = air.rim().iter().map(to_plane).collect();
    let (disc_roll, ratio) = point_axes(&rim);
    PixelTilt {
        axis_roll: angle_from_up(&d),
        disc_roll,
        disc_pitch_abs: ratio.min(1.0).asin(),
    }
}

/// Signed image pitch as a range-measuring camera sees it: the thrust tip farther than its
/// base means the thrust leans away from the camera (negative pitch).
fn ranged_pitch(air: &Airframe) -> f64 {
    let (base, tip) = air.axis();
    -((tip.norm() - base.norm()) / (tip - base).norm()).asin()
}

/// Local linear image of the line-of-sight plane at bearing `(az, el)`, derived by hand: the
/// columns are the (right, down) pixel displacements of a unit step along the plane's right and
/// up directions (common positive factors dropped; only angles and ratios are used).
///
/// FOV-linear: a step `ds` right changes az by `ds/(ρ cos el)`, a step up changes el by
/// `−ds/ρ`: columns `(fx/cos el, 0)` and `(0, −fy)`.
/// Pinhole, with `x = ρ cos el cos az`: right → `(fx cos el, fy sin el sin az)`, up →
/// `(0, −fy cos az)`, both over `ρ·cos²el·cos²az`.
fn local_image_of_los_plane(lens: &Lens, az: f64, el: f64) -> Matrix2<f64> {
    let (fx, fy) = lens.focal();
    match lens {
        Lens::Fov { .. } => Matrix2::new(fx / el.cos(), 0.0, 0.0, -fy),
        Lens::Pinhole { .. } => {
            Matrix2::new(fx * el.cos(), 0.0, fy * el.sin() * az.sin(), -fy * az.cos())
        }
    }
}

/// The pixel tilt the closed form predicts for a line-of-sight roll and pitch at `(az, el)`.
fn predicted_pixel_tilt(lens: &Lens, az: f64, el: f64, roll: f64, pitch: f64) -> PixelTilt {
    let m = local_image_of_los_plane(lens, az, el);
    // In the plane's (right, up) coordinates the projected thrust is (sin roll, cos roll)·cos
    // pitch; the disc's long axis is perpendicular to it with semi-axis 1 and its short axis
    // along it with semi-axis |sin pitch|.
    let axis = m * V2::new(roll.sin(), roll.cos());
    let long = m * V2::new(roll.cos(), -roll.sin());
    let short = m * V2::new(roll.sin(), roll.cos()) * pitch.sin().abs();
    let c = long * long.transpose() + short * short.transpose();
    let (disc_roll, ratio) = axes_of(&c);
    PixelTilt {
        axis_roll: angle_from_up(&axis),
        disc_roll,
        disc_pitch_abs: ratio.min(1.0).asin(),
    }
}

// ---------------------------------------------------------------------------------------------
// Cases.
// ---------------------------------------------------------------------------------------------

/// Camera attitudes (yaw, pitch up, roll; deg): level, rolled 10–30°, pitched up 40–70°.
const CAMERAS: [(f64, f64, f64); 7] = [
    (0.0, 0.0, 0.0),
    (30.0, 15.0, 20.0),
    (-75.0, 45.0, -25.0),
    (150.0, 70.0, 10.0),
    (200.0, 55.0, 30.0),
    (10.0, -10.0, -15.0),
    (95.0, 40.0, 0.0),
];

/// Target accelerations and velocities (NED, m/s²; m/s) and drag (1/s).
const MOTIONS: [([f64; 3], [f64; 3], f64); 7] = [
    ([0.0, 0.0, 0.0], [0.0, 0.0, 0.0], 0.0),
    ([3.0, 0.0, 0.0], [0.0, 0.0, 0.0], 0.0),
    ([0.0, -4.0, 0.0], [0.0, 0.0, 0.0], 0.0),
    ([2.0, 3.0, -1.0], [0.0, 0.0, 0.0], 0.0),
    ([-5.0, 2.0, 1.5], [0.0, 0.0, 0.0], 0.0),
    ([0.0, 6.0, 0.0], [4.0, -6.0, 0.5], 0.3),
    ([-2.0, -5.0, -2.0], [-8.0, 3.0, 0.0], 0.2),
];

/// Camera-frame bearings (az, el; deg): on axis, along both principal axes, off axis.
const OFF_AXIS: [(f64, f64); 8] = [
    (20.0, 11.0),
    (30.0, 17.0),
    (45.0, 28.0),
    (-25.0, 14.0),
    (15.0, -22.0),
    (-40.0, -20.0),
    (-10.0, 30.0),
    (35.0, -5.0),
];

/// Every (camera, motion) with the target at camera-frame bearing `(az, el)`, 80 m away:
/// the camera-frame target and thrust.
fn scenes(az_deg: f64, el_deg: f64) -> Vec<(String, V3, V3)> {
    let mut out = Vec::new();
    for (ci, &(yaw, pitch, roll)) in CAMERAS.iter().enumerate() {
        let cam = Camera::new(V3::new(5.0, -3.0, -2.0), yaw, pitch, roll);
        let p_world = cam.point_world(&(ray(deg(az_deg), deg(el_deg)) * 80.0));
        for (mi, &(a, v, k_d)) in MOTIONS.iter().enumerate() {
            let n_world = thrust(V3::from(a), V3::from(v), k_d);
            let p_cam = cam.point_cam(&p_world);
            let n_cam = cam.dir_cam(&n_world);
            let name =
                format!("camera {ci} {yaw}/{pitch}/{roll}, motion {mi}, at {az_deg}/{el_deg}");
            out.push((name, p_cam, n_cam));
        }
    }
    out
}

/// The lenses: the default simulation camera, a wide FOV-linear map, a 60° and a wide pinhole.
fn lenses() -> [Lens; 4] {
    [
        Lens::fov(60.0),
        Lens::fov(120.0),
        Lens::pinhole(960.0 / deg(30.0).tan()),
        Lens::pinhole(700.0),
    ]
}

fn check(what: &str, got_deg: f64, tol_deg: f64) -> Result<(), String> {
    if got_deg.abs() <= tol_deg && got_deg.is_finite() {
        Ok(())
    } else {
        Err(format!(
            "{what}: off by {got_deg:.4}° (tolerance {tol_deg}°)"
        ))
    }
}

/// Whether the disc is far enough from face-on for its long axis and its minor/major ratio
/// to be read to `EXACT_DEG` (near face-on the ratio is 1 and `asin` amplifies every error;
/// the same holds for the ranged pitch there).
fn disc_readable(pitch: f64) -> bool {
    pitch.sin().abs() < 0.85
}

/// Whether the thrust axis is far enough from the line of sight for its image to have a
/// direction.
fn axis_readable(pitch: f64) -> bool {
    pitch.cos() > 0.2
}

// ---------------------------------------------------------------------------------------------
// Checks, each against a tilt function given as a parameter.
// ---------------------------------------------------------------------------------------------

/// Hand cases from the definitions, no lens involved.
fn hand_cases(tilt: TiltFn) -> Result<(), String> {
    // Camera level, looking north; a hovering UAV straight ahead at its height: no tilt.
    let cam = Camera::new(V3::zeros(), 0.0, 0.0, 0.0);
    let hover = thrust(V3::zeros(), V3::zeros(), 0.0);
    let p = V3::new(60.0, 0.0, 0.0);
    let (r, q) = tilt(&cam.dir_cam(&hover), &cam.point_cam(&p));
    check("hover ahead: roll", r.to_degrees(), EXACT_DEG)?;
    check("hover ahead: pitch", q.to_degrees(), EXACT_DEG)?;
    // Accelerating east (to the camera's right) at g·tan 20°: the thrust leans right 20°.
    let east = thrust(V3::new(0.0, G * deg(20.0).tan(), 0.0), V3::zeros(), 0.0);
    let (r, q) = tilt(&cam.dir_cam(&east), &cam.point_cam(&p));
    check("east lean: roll", r.to_degrees() - 20.0, EXACT_DEG)?;
    check("east lean: pitch", q.to_degrees(), EXACT_DEG)?;
    // Accelerating north (away from the camera): the thrust leans away, pitch −20°.
    let north = thrust(V3::new(G * deg(20.0).tan(), 0.0, 0.0), V3::zeros(), 0.0);
    let (r, q) = tilt(&cam.dir_cam(&north), &cam.point_cam(&p));
    check("north lean: roll", r.to_degrees(), EXACT_DEG)?;
    check("north lean: pitch", q.to_degrees() + 20.0, EXACT_DEG)?;
    // A hover 30 m above a level camera 100 m away: it is seen from below, its thrust leans
    // away along the line of sight by the 16.7° elevation: pitch −16.7°.
    let above = V3::new(100.0, 0.0, -30.0);
    let (r, q) = tilt(&cam.dir_cam(&hover), &cam.point_cam(&above));
    check("hover above: roll", r.to_degrees(), EXACT_DEG)?;
    check(
        "hover above: pitch",
        q.to_degrees() + 30f64.atan2(100.0).to_degrees(),
        EXACT_DEG,
    )?;
    // A camera rolled +25° (its right side down) sees the world turned 25° counter-clockwise:
    // a hover on its axis reads roll −25°.
    let rolled = Camera::new(V3::zeros(), 0.0, 0.0, 25.0);
    let (r, q) = tilt(&rolled.dir_cam(&hover), &rolled.point_cam(&p));
    check("rolled camera: roll", r.to_degrees() + 25.0, EXACT_DEG)?;
    check("rolled camera: pitch", q.to_degrees(), EXACT_DEG)?;
    // A camera looking east sees an east acceleration as pitch (away), not roll.
    let east_cam = Camera::new(V3::zeros(), 90.0, 0.0, 0.0);
    let a = V3::new(0.0, 3.0, 0.0);
    let (r, q) = tilt(
        &east_cam.dir_cam(&thrust(a, V3::zeros(), 0.0)),
        &east_cam.point_cam(&V3::new(0.0, 60.0, 0.0)),
    );
    check("east camera: roll", r.to_degrees(), EXACT_DEG)?;
    check(
        "east camera: pitch",
        q.to_degrees() + (3.0 / G).atan().to_degrees(),
        EXACT_DEG,
    )?;
    Ok(())
}

/// What an exact image of the tilt shows: the thrust axis at the roll, the disc's long axis
/// at the roll (mod π), the disc's ratio `|sin pitch|`.
fn exact(roll: f64, pitch: f64) -> PixelTilt {
    PixelTilt {
        axis_roll: roll,
        disc_roll: roll,
        disc_pitch_abs: pitch.abs(),
    }
}

/// Compares a measured pixel tilt with an expected one, wherever the image has the feature.
fn compare(what: &str, got: &PixelTilt, want: &PixelTilt, pitch: f64) -> Result<(), String> {
    if axis_readable(pitch) {
        check(
            &format!("{what}: axis roll"),
            diff_deg(got.axis_roll, want.axis_roll),
            EXACT_DEG,
        )?;
    }
    if disc_readable(pitch) && disc_readable(want.disc_pitch_abs) {
        check(
            &format!("{what}: disc roll"),
            axis_diff_deg(got.disc_roll, want.disc_roll),
            EXACT_DEG,
        )?;
        check(
            &format!("{what}: disc |pitch|"),
            (got.disc_pitch_abs - want.disc_pitch_abs).to_degrees(),
            EXACT_DEG,
        )?;
    }
    Ok(())
}

/// The raw pixel tilt of every scene at bearing `(az, el)` (deg) through `lens` equals the
/// tilt function's (where the lens is conformal).
fn pixel_tilt_is_exact_at(tilt: TiltFn, lens: &Lens, az: f64, el: f64) -> Result<(), String> {
    for (name, p_cam, n_cam) in scenes(az, el) {
        let (roll, pitch) = tilt(&n_cam, &p_cam);
        let air = Airframe {
            centre: p_cam,
            n: n_cam,
            radius: 0.3,
        };
        let got = pixel_tilt(lens, &air);
        compare(
            &format!("{lens:?}, {name}"),
            &got,
            &exact(roll, pitch),
            pitch,
        )?;
    }
    Ok(())
}

/// On the optical axis both lenses are conformal: pixel roll, disc roll and disc |pitch| equal
/// the tilt function's.
fn on_axis(tilt: TiltFn) -> Result<(), String> {
    for lens in lenses() {
        pixel_tilt_is_exact_at(tilt, &lens, 0.0, 0.0)?;
    }
    Ok(())
}

/// On the horizon row (el = 0) the FOV-linear map is conformal (square pixels): the raw pixel
/// tilt equals the tilt function's at any azimuth.
fn fov_horizon_row(tilt: TiltFn) -> Result<(), String> {
    for lens in [Lens::fov(60.0), Lens::fov(120.0)] {
        for az in [-50.0, -25.0, -8.0, 12.0, 29.0, 55.0] {
            pixel_tilt_is_exact_at(tilt, &lens, az, 0.0)?;
        }
    }
    Ok(())
}

/// The DESIGN.md edge procedure recovers the tilt function's roll and |pitch| everywhere, and
/// a range-measuring camera its signed pitch.
fn los_plane_everywhere(tilt: TiltFn) -> Result<(), String> {
    let mut bearings = vec![(0.0, 0.0), (25.0, 0.0), (0.0, -20.0)];
    bearings.extend(OFF_AXIS);
    for lens in lenses() {
        for &(az, el) in &bearings {
            for (name, p_cam, n_cam) in scenes(az, el) {
                let (roll, pitch) = tilt(&n_cam, &p_cam);
                let air = Airframe {
                    centre: p_cam,
                    n: n_cam,
                    radius: 0.3,
                };
                let what = format!("{lens:?}, {name}, LOS plane");
                let got = los_plane_tilt(&lens, &air);
                compare(&what, &got, &exact(roll, pitch), pitch)?;
                if disc_readable(pitch) {
                    check(
                        &format!("{what}: ranged signed pitch"),
                        (ranged_pitch(&air) - pitch).to_degrees(),
                        EXACT_DEG,
                    )?;
                }
            }
        }
    }
    Ok(())
}

/// Off the principal point, every lens' raw pixel tilt is what the hand-derived local image of
/// the line-of-sight plane makes of the tilt function's roll and pitch.
fn pixels_follow_the_local_map(tilt: TiltFn) -> Result<(), String> {
    let mut bearings = vec![(25.0, 0.0), (0.0, -20.0), (0.0, 25.0), (-35.0, 0.0)];
    bearings.extend(OFF_AXIS);
    for lens in lenses() {
        for &(az, el) in &bearings {
            for (name, p_cam, n_cam) in scenes(az, el) {
                let (roll, pitch) = tilt(&n_cam, &p_cam);
                let air = Airframe {
                    centre: p_cam,
                    n: n_cam,
                    radius: 0.3,
                };
                let got = pixel_tilt(&lens, &air);
                let want = predicted_pixel_tilt(&lens, deg(az), deg(el), roll, pitch);
                compare(
                    &format!("{lens:?}, {name}, closed form"),
                    &got,
                    &want,
                    pitch,
                )?;
            }
        }
    }
    Ok(())
}

/// The camera-frame thrust of line-of-sight roll `roll` and pitch `pitch` at bearing `(az,
/// el)`, built from camera-up and right projected on the plane ⟂ l (not from `image_tilt`).
fn thrust_with_los_tilt(az: f64, el: f64, roll: f64, pitch: f64) -> (V3, V3) {
    let l = ray(az, el);
    let cam_up = V3::new(0.0, 0.0, -1.0);
    let up = (cam_up - l * cam_up.dot(&l)).normalize();
    let right = l.cross(&up);
    let n = (right * roll.sin() + up * roll.cos()) * pitch.cos() - l * pitch.sin();
    (l * 80.0, n)
}

/// The pinhole's documented discrepancy: an edge-on rotor disc (pitch 0) of zero line-of-sight
/// roll, at the three bearings, turns clockwise by exactly `atan(tan el · sin az)`
/// while its thrust axis stays vertical; turned by a roll it is the closed form's.
/// Returns the measured turns (deg).
fn pinhole_disc_turn(tilt: TiltFn) -> Result<Vec<f64>, String> {
    let lens = Lens::pinhole(700.0);
    let mut turns = Vec::new();
    for (az, el) in [(20.0, 11.0), (30.0, 17.0), (45.0, 28.0)] {
        let (az, el) = (deg(az), deg(el));
        for roll in [0.0, deg(15.0), deg(-30.0)] {
            let (p_cam, n_cam) = thrust_with_los_tilt(az, el, roll, 0.0);
            let (r, q) = tilt(&n_cam, &p_cam);
            check("constructed roll", diff_deg(r, roll), EXACT_DEG)?;
            check("constructed pitch", q.to_degrees(), EXACT_DEG)?;
            let air = Airframe {
                centre: p_cam,
                n: n_cam,
                radius: 0.3,
            };
            let px = pixel_tilt(&lens, &air);
            let want = predicted_pixel_tilt(&lens, az, el, r, q);
            check(
                "disc roll vs closed form",
                axis_diff_deg(px.disc_roll, want.disc_roll),
                EXACT_DEG,
            )?;
            check(
                "axis roll vs closed form",
                diff_deg(px.axis_roll, want.axis_roll),
                EXACT_DEG,
            )?;
            if roll == 0.0 {
                let expected = (el.tan() * az.sin()).atan();
                let turn = axis_diff_deg(px.disc_roll, r);
                check(
                    "edge-on disc turn vs atan(tan el · sin az)",
                    turn - expected.to_degrees(),
                    EXACT_DEG,
                )?;
                check(
                    "thrust axis stays vertical",
                    diff_deg(px.axis_roll, r),
                    EXACT_DEG,
                )?;
                turns.push(turn);
            }
        }
    }
    Ok(turns)
}

// ---------------------------------------------------------------------------------------------
// Tests.
// ---------------------------------------------------------------------------------------------

/// CONVENTION TEST (the only one calling `protocol::geometry`): this file's camera attitude,
/// camera frame and lens models are the project's, so that the other tests compare like with
/// like.
#[test]
fn convention_camera_frame_and_lens_models_match_protocol_geometry() {
    use protocol::geometry::{
        bearing_range, world_from_cam_from_ypr, CameraModel, CameraPose, FovModel, PinholeModel,
    };
    for yaw in [-170.0, -90.0, -20.0, 0.0, 35.0, 90.0, 200.0] {
        for pitch in [-60.0, -10.0, 0.0, 15.0, 45.0, 70.0, 89.0] {
            for roll in [-30.0, -10.0, 0.0, 10.0, 20.0, 30.0] {
                let mine = world_from_cam(deg(yaw), deg(pitch), deg(roll));
                let q = world_from_cam_from_ypr(deg(yaw), deg(pitch), deg(roll));
                let theirs = q.to_rotation_matrix().into_inner();
                assert!(
                    (mine - theirs).abs().max() < 1e-12,
                    "{yaw}/{pitch}/{roll}: {mine} vs {theirs}"
                );
                let c = V3::new(3.0, -4.0, -10.0);
                let pose = CameraPose::new(c, q);
                let cam = Camera::new(c, yaw, pitch, roll);
                let p = V3::new(40.0, 25.0, -60.0);
                assert!((cam.point_cam(&p) - pose.cam_from_world(&p)).norm() < 1e-9);
            }
        }
    }
    let fov = FovModel {
        width_px: 1920.0,
        height_px: 1080.0,
        fov_x_rad: deg(60.0),
        fov_y_rad: deg(33.75),
    };
    let pin = PinholeModel {
        fx: 1000.0,
        fy: 1000.0,
        cx: 960.0,
        cy: 540.0,
        width_px: 1920.0,
        height_px: 1080.0,
    };
    for p in [
        V3::new(50.0, 0.0, 0.0),
        V3::new(50.0, 12.0, -7.0),
        V3::new(30.0, -20.0, 9.0),
        V3::new(80.0, 30.0, 45.0),
    ] {
        let b = bearing_range(&p);
        let (az, el) = az_el(&p);
        assert!((az - b.az).abs() < 1e-12 && (el - b.el).abs() < 1e-12);
        let (u, v) = fov.pixel_from_bearing(b.az, b.el).unwrap();
        assert!((Lens::fov(60.0).project(&p) - V2::new(u, v)).norm() < 1e-9);
        let (u, v) = pin.pixel_from_bearing(b.az, b.el).unwrap();
        assert!((Lens::pinhole(1000.0).project(&p) - V2::new(u, v)).norm() < 1e-9);
    }
    // Image right is +u, image down is +v, the camera's +y and +z.
    let q = Lens::fov(60.0).project(&V3::new(50.0, 5.0, 3.0));
    assert!(q.x > 960.0 && q.y > 540.0);
}

#[test]
fn hand_cases_from_the_definitions() {
    hand_cases(&image_tilt).unwrap();
}

#[test]
fn on_the_optical_axis_both_lenses_image_the_tilt_exactly() {
    on_axis(&image_tilt).unwrap();
}

#[test]
fn fov_linear_images_the_tilt_exactly_on_the_horizon_row() {
    fov_horizon_row(&image_tilt).unwrap();
}

/// Off-axis positions, rolled cameras (10–30°), high elevations (camera pitched up 40–70°,
/// targets up to 28° off its axis): the DESIGN.md edge procedure gives `image_tilt`.
#[test]
fn line_of_sight_plane_measurement_equals_image_tilt_everywhere() {
    los_plane_everywhere(&image_tilt).unwrap();
}

/// Raw pixel tilt off the principal point is the hand-derived local map's image of
/// `image_tilt`'s roll and pitch, for both lenses.
#[test]
fn raw_pixel_tilt_off_axis_is_the_local_maps_image_of_image_tilt() {
    pixels_follow_the_local_map(&image_tilt).unwrap();
}

/// Documents the FOV-linear map off its horizon row: the raw pixel roll is NOT the
/// line-of-sight roll (the claim "a raw pixel angle equals it for the FOV-linear model" holds
/// on the row el = 0 only). Roll 20° at el 11° reads 20.34° on the thrust axis and 19.66° on
/// an edge-on disc; at el 17°, 20.84° and 19.19°; at el 28° (a 120° × 67.5° lens), 22.40° and
/// 17.82°; the disc's minor/major ratio reads `|sin pitch|·cos el`.
#[test]
fn fov_linear_off_the_horizon_row_pixel_roll_is_not_the_los_roll() {
    let lens = Lens::fov(120.0);
    let roll = deg(20.0);
    let mut table = Vec::new();
    for el_deg in [0.0, 11.0, 17.0, 28.0] {
        let el = deg(el_deg);
        let (p_cam, n_cam) = thrust_with_los_tilt(deg(10.0), el, roll, 0.0);
        let (r, q) = image_tilt(&n_cam, &p_cam);
        assert!(diff_deg(r, roll).abs() < 1e-9 && q.abs() < 1e-9, "{r} {q}");
        let px = pixel_tilt(
            &lens,
            &Airframe {
                centre: p_cam,
                n: n_cam,
                radius: 0.3,
            },
        );
        // Independent closed forms of the FOV map's 1/cos el horizontal stretch.
        let axis_expected = (roll.tan() / el.cos()).atan();
        let disc_expected = (roll.tan() * el.cos()).atan();
        assert!(diff_deg(px.axis_roll, axis_expected).abs() < EXACT_DEG);
        assert!(axis_diff_deg(px.disc_roll, disc_expected).abs() < EXACT_DEG);
        table.push((el_deg, px.axis_roll.to_degrees(), px.disc_roll.to_degrees()));
        // A level-in-LOS disc (roll 0) pitched 30°: the ratio shrinks by cos el.
        let (p_cam, n_cam) = thrust_with_los_tilt(deg(10.0), el, 0.0, deg(30.0));
        let (_, q) = image_tilt(&n_cam, &p_cam);
        let px = pixel_tilt(
            &lens,
            &Airframe {
                centre: p_cam,
                n: n_cam,
                radius: 0.3,
            },
        );
        let ratio_expected = q.sin().abs() * el.cos();
        assert!(
            (px.disc_pitch_abs.sin() - ratio_expected).abs() < 1e-4,
            "el {el_deg}: {} vs {ratio_expected}",
            px.disc_pitch_abs.sin()
        );
    }
    println!(
        "FOV-linear, LOS roll 20°: (el, thrust-axis px roll, edge-on disc px roll) {table:.3?}"
    );
    // On the row it is exact; off it the discrepancy grows with el (documented numbers).
    let expect = [
        (0.0, 20.0, 20.0),
        (11.0, 20.344, 19.661),
        (17.0, 20.837, 19.191),
        (28.0, 22.403, 17.816),
    ];
    for ((el, axis, disc), (e_el, e_axis, e_disc)) in table.iter().zip(expect) {
        assert_eq!(*el, e_el);
        assert!((axis - e_axis).abs() < 0.002, "el {el}: axis {axis}");
        assert!((disc - e_disc).abs() < 0.002, "el {el}: disc {disc}");
    }
}

/// Documents the pinhole off the principal point: an edge-on rotor disc of zero
/// line-of-sight roll turns clockwise by exactly `atan(tan el · sin az)`: 3.80° at az 20°/el
/// 11° (the issue says 3.9°), 8.69° at 30°/17°, 20.61° at 45°/28° (measured 3.804°, 8.691°,
/// 20.605°); its thrust axis stays
/// vertical. Along the principal axes (az = 0 or el = 0) there is no turn, but the pinhole's
/// radial stretch 1/cos(off-axis angle) still changes a non-zero roll: roll 20° at az 25°,
/// el 0 reads 21.88° on the thrust axis.
#[test]
fn pinhole_off_axis_disc_turns_by_atan_tan_el_sin_az() {
    let turns = pinhole_disc_turn(&image_tilt).unwrap();
    println!("pinhole edge-on disc turn at 20/11, 30/17, 45/28: {turns:.3?} deg");
    for (got, want) in turns.iter().zip([3.804, 8.691, 20.605]) {
        assert!((got - want).abs() < 0.002, "{got} vs {want}");
    }
    let lens = Lens::pinhole(700.0);
    let (p_cam, n_cam) = thrust_with_los_tilt(deg(25.0), 0.0, deg(20.0), 0.0);
    let px = pixel_tilt(
        &lens,
        &Airframe {
            centre: p_cam,
            n: n_cam,
            radius: 0.3,
        },
    );
    let expected = (deg(20.0).tan() / deg(25.0).cos()).atan();
    assert!(diff_deg(px.axis_roll, expected).abs() < EXACT_DEG);
    assert!(
        (px.axis_roll.to_degrees() - 21.88).abs() < 0.01,
        "{}",
        px.axis_roll.to_degrees()
    );
}

/// Every check above can fail: fed a tilt function with a wrong convention, each check that
/// should notice does.
#[test]
fn the_checks_catch_convention_errors() {
    let roll_sign = |n: &V3, p: &V3| {
        let (r, q) = image_tilt(n, p);
        (-r, q)
    };
    let swapped_basis = |n: &V3, p: &V3| {
        // atan2(n·e_u, n·e_r) instead of atan2(n·e_r, n·e_u).
        let (r, q) = image_tilt(n, p);
        (FRAC_PI_2 - r, q)
    };
    let pitch_sign = |n: &V3, p: &V3| {
        let (r, q) = image_tilt(n, p);
        (r, -q)
    };
    // Roll and pitch against the camera axes instead of the line-of-sight basis: right on the
    // optical axis, wrong off it.
    let camera_axes = |n: &V3, _p: &V3| (n.y.atan2(-n.z), -n.x.clamp(-1.0, 1.0).asin());
    let mutants: [(&str, TiltFn); 4] = [
        ("roll sign", &roll_sign),
        ("e_r/e_u swapped", &swapped_basis),
        ("pitch sign", &pitch_sign),
        ("camera axes", &camera_axes),
    ];
    for (name, m) in mutants {
        let caught = |r: Result<(), String>| r.is_err();
        let hand = caught(hand_cases(m));
        let on = caught(on_axis(m));
        let row = caught(fov_horizon_row(m));
        let los = caught(los_plane_everywhere(m));
        let local = caught(pixels_follow_the_local_map(m));
        let pin = pinhole_disc_turn(m).is_err();
        println!("{name}: hand {hand}, on-axis {on}, horizon row {row}, LOS plane {los}, local map {local}, pinhole turn {pin}");
        assert!(hand, "{name} passes the hand cases");
        assert!(los, "{name} passes the line-of-sight plane check");
        match name {
            // |pitch| and π-periodic disc angles cannot see a pitch sign; the hand cases and
            // the ranged pitch can.
            "pitch sign" => {}
            // Right on the optical axis by construction.
            "camera axes" => assert!(row && local && pin, "{name} passes an off-axis check"),
            _ => assert!(on && row && local && pin, "{name} passes a pixel check"),
        }
    }
}
