//! Track initialisation from the first detections: a candidate from one detection (bearing +
//! range, or a bare bearing ray) confirmed by a consistent detection of another camera.

use crate::config::InitConfig;
use nalgebra::{Matrix3, Vector3};
use protocol::geometry::{bearing_range, los_from_bearing, CameraPose};
use protocol::{CaptureTime, Detection};

/// Most pending candidates kept; older ones are dropped first.
const MAX_CANDIDATES: usize = 32;

/// A position hypothesis from one detection.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Candidate {
    pub camera: usize,
    pub t: CaptureTime,
    pub pose: CameraPose,
    pub az: f64,
    pub el: f64,
    /// Angular standard deviation including the camera attitude prior (rad).
    pub sigma_angle: f64,
    /// Point estimate and covariance, when the detection has a range.
    pub point: Option<(Vector3<f64>, Matrix3<f64>)>,
}

/// An initial target position with its covariance.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct InitialFix {
    pub t: CaptureTime,
    pub p: Vector3<f64>,
    pub cov: Matrix3<f64>,
    /// The confirming detection's measurement is already in `p` and `cov` (its range point or
    /// its ray in a triangulation), so it must not be fused again; `false` when the fix is
    /// the older candidate's point carried forward and the new bearing is still unused.
    pub includes_new: bool,
}

/// Position of a detection with range and its covariance, by a central-difference Jacobian of
/// `p(az, el, range)`.
pub(crate) fn point_from_detection(
    pose: &CameraPose,
    az: f64,
    el: f64,
    range: f64,
    var: [f64; 3],
) -> (Vector3<f64>, Matrix3<f64>) {
    let f = |az: f64, el: f64, r: f64| pose.world_from_cam_point(&(los_from_bearing(az, el) * r));
    let p = f(az, el, range);
    let h = 1e-6;
    let j = Matrix3::from_columns(&[
        (f(az + h, el, range) - f(az - h, el, range)) / (2.0 * h),
        (f(az, el + h, range) - f(az, el - h, range)) / (2.0 * h),
        (f(az, el, range + h) - f(az, el, range - h)) / (2.0 * h),
    ]);
    (
        p,
        j * Matrix3::from_diagonal(&Vector3::from(var)) * j.transpose(),
    )
}

/// Pending candidates and the confirmation rule.
#[derive(Debug, Clone, Default)]
pub(crate) struct Initialiser {
    candidates: Vec<Candidate>,
}

impl Initialiser {
    /// Forgets every candidate.
    pub fn clear(&mut self) {
        self.candidates.clear();
    }

    /// Forgets the candidates older than the confirmation window at `t` (or newer than `t`).
    fn forget_stale(&mut self, cfg: &InitConfig, t: CaptureTime) {
        let window = cfg.confirm_window_s;
        self.candidates
            .retain(|c| t.seconds_since(c.t) <= window && t.seconds_since(c.t) >= 0.0);
    }

    /// Offers one frame's detections. Returns a fix when one of them confirms a pending
    /// candidate; otherwise the detections become candidates.
    pub fn offer(
        &mut self,
        cfg: &InitConfig,
        camera: usize,
        cameras_seen: usize,
        t: CaptureTime,
        pose: &CameraPose,
        detections: &[Detection],
    ) -> Option<InitialFix> {
        self.forget_stale(cfg, t);
        let new = candidates_of(cfg, camera, t, pose, detections);
        for c_new in &new {
            let other_camera_required = cfg.require_second_camera && cameras_seen > 1;
            for old in self.candidates.iter().rev() {
                if other_camera_required && old.camera == camera {
                    continue;
                }
                if old.camera == camera && old.t == t {
                    continue;
                }
                if let Some(fix) = confirm(cfg, old, c_new) {
                    self.candidates.clear();
                    return Some(fix);
                }
            }
        }
        self.candidates.extend(new);
        let excess = self.candidates.len().saturating_sub(MAX_CANDIDATES);
        self.candidates.drain(..excess);
        None
    }
}

/// One candidate per detection of one frame.
fn candidates_of(
    cfg: &InitConfig,
    camera: usize,
    t: CaptureTime,
    pose: &CameraPose,
    detections: &[Detection],
) -> Vec<Candidate> {
    let sigma_att = cfg.sigma_attitude_deg.to_radians();
    detections
        .iter()
        .map(|d| {
            let sigma_angle = (d.az.sigma.max(d.el.sigma).powi(2) + sigma_att.powi(2)).sqrt();
            let point = d.range.map(|r| {
                let va = d.az.sigma.powi(2) + sigma_att.powi(2);
                let ve = d.el.sigma.powi(2) + sigma_att.powi(2);
                point_from_detection(
                    pose,
                    d.az.value,
                    d.el.value,
                    r.value,
                    [va, ve, r.sigma.powi(2)],
                )
            });
            Candidate {
                camera,
                t,
                pose: *pose,
                az: d.az.value,
                el: d.el.value,
                sigma_angle,
                point,
            }
        })
        .collect()
}

/// A birth of the multi-target tracker ([`Initialiser::offer_all`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Birth {
    /// The fix at the new detection's time.
    pub fix: InitialFix,
    /// Index of the new detection (in the offered slice) that confirmed it.
    pub detection: usize,
    /// Either detection had a range.
    pub ranged: bool,
}

impl Initialiser {
    /// [`Initialiser::offer`] for several targets: every detection that confirms a pending
    /// candidate of another camera gives a birth, and only the two candidates used are
    /// consumed; the other detections become candidates.
    pub fn offer_all(
        &mut self,
        cfg: &InitConfig,
        camera: usize,
        t: CaptureTime,
        pose: &CameraPose,
        detections: &[Detection],
    ) -> Vec<Birth> {
        self.forget_stale(cfg, t);
        let mut births = Vec::new();
        for (k, c_new) in candidates_of(cfg, camera, t, pose, detections)
            .into_iter()
            .enumerate()
        {
            // Of the candidates that agree, the one that agrees best (review item: the newest
            // one that agreed paired bearing-only rays of different targets into ghosts, whose
            // two cameras then kept them alive).
            let found = self
                .candidates
                .iter()
                .enumerate()
                .filter(|(_, old)| old.camera != camera)
                .filter_map(|(i, old)| {
                    let fix = confirm(cfg, old, &c_new)?;
                    let misfit = misfit(old, &fix.p) + misfit(&c_new, &fix.p);
                    Some((misfit, i, old.point.is_some(), fix))
                })
                .min_by(|a, b| a.0.total_cmp(&b.0))
                .map(|(_, i, ranged, fix)| (i, ranged, fix));
            match found {
                Some((i, old_ranged, fix)) => {
                    self.candidates.remove(i);
                    births.push(Birth {
                        fix,
                        detection: k,
                        ranged: old_ranged || c_new.point.is_some(),
                    });
                }
                None => self.candidates.push(c_new),
            }
        }
        let excess = self.candidates.len().saturating_sub(MAX_CANDIDATES);
        self.candidates.drain(..excess);
        births
    }
}

/// How far a fix lies from what a candidate measured: the squared Mahalanobis distance from
/// its point, or for a bare bearing the squared angle off its ray in units of its angular
/// standard deviation.
fn misfit(c: &Candidate, p: &Vector3<f64>) -> f64 {
    match &c.point {
        Some((q, cov)) => {
            let d = p - q;
            match cov.try_inverse() {
                Some(inv) => d.dot(&(inv * d)),
                None => d.norm_squared() / cov.trace().max(1e-12),
            }
        }
        None => {
            let (o, dir) = ray(&c.pose, c.az, c.el);
            let to = p - o;
            let ang = angle_between(&dir, &to);
            (ang / c.sigma_angle.max(1e-12)).powi(2)
        }
    }
}

/// Whether two candidates describe the same target; if so, the fix at the newer one's time.
fn confirm(cfg: &InitConfig, old: &Candidate, new: &Candidate) -> Option<InitialFix> {
    let dt = new.t.seconds_since(old.t).max(0.0);
    let motion = cfg.max_speed_mps * dt;
    let motion_cov = Matrix3::identity() * motion * motion;
    match (&old.point, &new.point) {
        (Some((p_old, cov_old)), _) => {
            let p_cam = new.pose.cam_from_world(p_old);
            let b = bearing_range(&p_cam);
            let ang = angle_between(
                &protocol::geometry::los_from_bearing(new.az, new.el),
                &(p_cam / b.range.max(1e-9)),
            );
            let spread = (cov_old.trace() + motion * motion).sqrt() / b.range.max(1.0);
            if ang > 3.0 * new.sigma_angle + 3.0 * spread {
                return None;
            }
            if let Some((p_new, cov_new)) = &new.point {
                let d = (p_new - p_old).norm();
                let tol = 3.0 * (cov_old.trace() + cov_new.trace()).sqrt() + motion;
                if d > tol {
                    return None;
                }
                return Some(InitialFix {
                    t: new.t,
                    p: *p_new,
                    cov: *cov_new,
                    includes_new: true,
                });
            }
            Some(InitialFix {
                t: new.t,
                p: *p_old,
                cov: cov_old + motion_cov,
                includes_new: false,
            })
        }
        (None, Some((p_new, cov_new))) => {
            let d_ray = ray_distance(&old.pose, old.az, old.el, p_new);
            let dist = (p_new - old.pose.position).norm();
            if d_ray > 3.0 * (old.sigma_angle * dist + cov_new.trace().sqrt()) + motion {
                return None;
            }
            Some(InitialFix {
                t: new.t,
                p: *p_new,
                cov: *cov_new,
                includes_new: true,
            })
        }
        (None, None) => triangulate(old, new, motion),
    }
}

fn angle_between(a: &Vector3<f64>, b: &Vector3<f64>) -> f64 {
    a.cross(b).norm().atan2(a.dot(b))
}

fn ray(pose: &CameraPose, az: f64, el: f64) -> (Vector3<f64>, Vector3<f64>) {
    (
        pose.position,
        pose.world_from_cam
            .transform_vector(&los_from_bearing(az, el)),
    )
}

fn ray_distance(pose: &CameraPose, az: f64, el: f64, p: &Vector3<f64>) -> f64 {
    let (o, d) = ray(pose, az, el);
    let w = p - o;
    if w.dot(&d) < 0.0 {
        return f64::INFINITY;
    }
    (w - d * w.dot(&d)).norm()
}

/// Two-ray triangulation: midpoint of the closest points, accepted when the rays nearly meet
/// in front of both cameras at a usable intersection angle.
fn triangulate(a: &Candidate, b: &Candidate, motion: f64) -> Option<InitialFix> {
    let (o1, d1) = ray(&a.pose, a.az, a.el);
    let (o2, d2) = ray(&b.pose, b.az, b.el);
    let w0 = o1 - o2;
    let (aa, bb, cc, dd, ee) = (
        d1.dot(&d1),
        d1.dot(&d2),
        d2.dot(&d2),
        d1.dot(&w0),
        d2.dot(&w0),
    );
    let denom = aa * cc - bb * bb;
    let sin_angle = denom.max(0.0).sqrt();
    if sin_angle < 0.05 {
        return None;
    }
    let s = (bb * ee - cc * dd) / denom;
    let u = (aa * ee - bb * dd) / denom;
    if s <= 0.0 || u <= 0.0 {
        return None;
    }
    let p1 = o1 + d1 * s;
    let p2 = o2 + d2 * u;
    let miss = (p1 - p2).norm();
    let lateral = a.sigma_angle * s + b.sigma_angle * u;
    if miss > 3.0 * lateral + motion {
        return None;
    }
    let sigma = (lateral / sin_angle).max(miss);
    Some(InitialFix {
        t: b.t,
        p: (p1 + p2) * 0.5,
        cov: Matrix3::identity() * (sigma * sigma + motion * motion),
        includes_new: true,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use protocol::geometry::world_from_cam_from_ypr;
    use protocol::Measured;

    fn detection_of(pose: &CameraPose, p: &Vector3<f64>, with_range: bool) -> Detection {
        let b = bearing_range(&pose.cam_from_world(p));
        Detection {
            az: Measured::new(b.az, 1e-3),
            el: Measured::new(b.el, 1e-3),
            range: with_range.then(|| Measured::new(b.range, 1.0)),
            roll: None,
            pitch: None,
            pitch_abs: None,
            confidence: 1.0,
            class: protocol::ObjectClass::Uav,
        }
    }

    #[test]
    fn two_cameras_confirm_and_a_distractor_does_not() {
        let cfg = InitConfig::default();
        let target = Vector3::new(80.0, 20.0, -30.0);
        let cam_a = CameraPose::new(Vector3::zeros(), world_from_cam_from_ypr(0.25, 0.3, 0.0));
        let cam_b = CameraPose::new(
            Vector3::new(0.0, 100.0, 0.0),
            world_from_cam_from_ypr(-0.6, 0.3, 0.0),
        );
        for with_range in [true, false] {
            let mut init = Initialiser::default();
            let t0 = CaptureTime(1_000_000_000);
            let t1 = CaptureTime(1_010_000_000);
            assert!(init
                .offer(
                    &cfg,
                    0,
                    1,
                    t0,
                    &cam_a,
                    &[detection_of(&cam_a, &target, with_range)]
                )
                .is_none());
            // A distractor 30 m below the target in camera B does not confirm. (Bearing-only
            // rays can meet at a ghost point: a distractor on such a ray would confirm.)
            let off = target + Vector3::new(0.0, 0.0, 30.0);
            assert!(
                init.offer(
                    &cfg,
                    1,
                    2,
                    t1,
                    &cam_b,
                    &[detection_of(&cam_b, &off, with_range)]
                )
                .is_none(),
                "distractor confirmed, with_range = {with_range}"
            );
            let fix = init
                .offer(
                    &cfg,
                    1,
                    2,
                    t1,
                    &cam_b,
                    &[detection_of(&cam_b, &target, with_range)],
                )
                .expect("confirmed");
            assert!(
                (fix.p - target).norm() < 0.5,
                "{:?} range={with_range}",
                fix.p
            );
            assert!(fix.cov.trace().is_finite() && fix.cov.trace() > 0.0);
        }
    }

    #[test]
    fn point_covariance_is_along_line_of_sight() {
        let pose = CameraPose::new(Vector3::zeros(), world_from_cam_from_ypr(0.0, 0.0, 0.0));
        let (p, cov) = point_from_detection(&pose, 0.0, 0.0, 100.0, [1e-6, 1e-6, 4.0]);
        assert!((p - Vector3::new(100.0, 0.0, 0.0)).norm() < 1e-9);
        assert!((cov[(0, 0)] - 4.0).abs() < 1e-6 && (cov[(1, 1)] - 0.01).abs() < 1e-6);
    }
}
