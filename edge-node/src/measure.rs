//! From an oriented box in frame pixels to a `protocol::Detection`: bearing of the box centre
//! through the (undistorted) camera model, image roll and pitch magnitude from the box's own
//! sides measured in the line-of-sight plane of its centre (`los_box`: the frame the filter's
//! `h(x)` predicts them in, for any lens), range from the known target span if configured, each
//! with a σ scaled by the detector's confidence and the box size.

use crate::camera::CameraGeometry;
use crate::config::{MeasurementConfig, RangeConfig, TiltSettings};
use crate::los_box::plane_box_along;
use crate::obb::Obb;
use crate::obb_tilt::{tilt_from_obb, TiltConfig};
use protocol::geometry::los_from_bearing;
use protocol::{Detection, Measured, ObjectClass};

/// Turns boxes into detections for one camera.
pub struct Measurer {
    /// The camera's pixel geometry.
    pub camera: CameraGeometry,
    tilt: Option<TiltConfig>,
    range: RangeConfig,
    measurement: MeasurementConfig,
}

impl Measurer {
    /// A measurer from the config sections.
    pub fn new(
        camera: CameraGeometry,
        tilt: &TiltSettings,
        range: &RangeConfig,
        measurement: &MeasurementConfig,
    ) -> Self {
        let tilt = tilt.enabled.then(|| TiltConfig {
            k_w: tilt.k_w,
            k_h: tilt.k_h,
            sigma_roll: tilt.sigma_roll_deg.to_radians(),
            sigma_pitch_abs: tilt.sigma_pitch_abs_deg.to_radians(),
            sigma_px: tilt.sigma_px,
            sigma_rel: tilt.sigma_rel,
            min_elongation: tilt.min_elongation,
        });
        Self {
            camera,
            tilt,
            range: range.clone(),
            measurement: measurement.clone(),
        }
    }

    /// The detection of a box of class `class`, or `None` when the box is degenerate or its
    /// bearing is not valid (outside ±90°).
    pub fn detection(&self, b: &Obb, class: ObjectClass) -> Option<Detection> {
        let (cx, cy, w, h) = (
            f64::from(b.cx),
            f64::from(b.cy),
            f64::from(b.w),
            f64::from(b.h),
        );
        if !(cx.is_finite() && cy.is_finite() && w > 0.0 && h > 0.0) {
            return None;
        }
        let confidence = f64::from(b.score).clamp(0.0, 1.0);
        let conf_scale = 1.0 / confidence.max(0.1).sqrt();
        let size = w.max(h);
        let size_scale = (self.measurement.reference_size_px / size).max(1.0);
        let (az, el) = self.camera.bearing(cx, cy);
        let limit = std::f64::consts::FRAC_PI_2;
        if !(az.is_finite() && el.is_finite() && az.abs() < limit && el.abs() < limit) {
            return None;
        }
        let sigma_bearing =
            self.measurement.sigma_px * size_scale * conf_scale * self.camera.rad_per_px();
        let tilt = self.tilt.as_ref().and_then(|cfg| {
            Some((
                cfg,
                plane_box_along(&self.camera, b, &los_from_bearing(az, el))?,
            ))
        });
        let (roll, pitch_abs) = match tilt {
            Some((cfg, plane)) => {
                let t = tilt_from_obb(plane.w, plane.h, plane.angle, confidence, cfg);
                (
                    t.roll.map(|m| Measured::new(m.value, m.sigma)),
                    t.pitch_abs.map(|m| Measured::new(m.value, m.sigma)),
                )
            }
            None => (None, None),
        };
        let range = match self.range {
            RangeConfig::None => None,
            RangeConfig::Span {
                span_m,
                sigma_fraction,
            } => {
                let r = span_m / (w * self.camera.rad_per_px());
                (r.is_finite() && r > 0.0)
                    .then(|| Measured::new(r, r * sigma_fraction * conf_scale))
            }
        };
        Some(Detection {
            az: Measured::new(az, sigma_bearing),
            el: Measured::new(el, sigma_bearing),
            range,
            roll,
            pitch: None,
            pitch_abs,
            confidence,
            class,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::CameraModelConfig;

    fn measurer(range: RangeConfig) -> Measurer {
        let cam = CameraGeometry::from_config(&CameraModelConfig::Fov {
            fov_x_deg: 40.0,
            fov_y_deg: 22.5,
            width: 640,
            height: 360,
        })
        .unwrap();
        Measurer::new(
            cam,
            &TiltSettings::default(),
            &range,
            &MeasurementConfig::default(),
        )
    }

    fn obb(cx: f32, cy: f32, w: f32, h: f32, deg: f32, score: f32) -> Obb {
        Obb {
            cx,
            cy,
            w,
            h,
            angle: deg.to_radians(),
            score,
            class: 0,
        }
    }

    #[test]
    fn a_box_gives_bearing_roll_pitch_magnitude_and_span_range() {
        let m = measurer(RangeConfig::Span {
            span_m: 1.0,
            sigma_fraction: 0.1,
        });
        // 30 px long, H/W = (1 + sin 30°)/3 = 0.5: pitch magnitude 30°, rolled 12°.
        let d = m
            .detection(&obb(480.0, 90.0, 30.0, 15.0, 12.0, 0.9), ObjectClass::Uav)
            .unwrap();
        let rad_px = 40f64.to_radians() / 640.0;
        assert!((d.az.value - 160.0 * rad_px).abs() < 1e-9);
        assert!((d.el.value + 90.0 * 22.5f64.to_radians() / 360.0).abs() < 1e-9);
        // Measured in the line-of-sight plane: the FOV-linear map stretches the plane's
        // horizontal by 1/cos el at elevation el, so the box's inscribed ellipse in the plane
        // is S·E·Sᵀ with S = diag(cos el, 1): its principal axes (nalgebra's eigen-solver)
        // give the expected roll (12.06° instead of 12°) and aspect (30.4° of pitch).
        let el = d.el.value;
        let rot = nalgebra::Rotation2::new(12f64.to_radians());
        let e = rot.matrix()
            * nalgebra::Matrix2::from_diagonal(&nalgebra::Vector2::new(225.0, 56.25))
            * rot.matrix().transpose();
        let stretch = nalgebra::Matrix2::from_diagonal(&nalgebra::Vector2::new(el.cos(), 1.0));
        let eig = (stretch * e * stretch).symmetric_eigen();
        let (i, j) = if eig.eigenvalues[0] > eig.eigenvalues[1] {
            (0, 1)
        } else {
            (1, 0)
        };
        let axis = eig.eigenvectors.column(i);
        let want_roll = protocol::angle::wrap_half_pi(axis[1].atan2(axis[0]));
        let ratio = (eig.eigenvalues[j] / eig.eigenvalues[i]).sqrt();
        let want_pitch = (3.0 * ratio - 1.0).asin();
        let roll = d.roll.unwrap().value;
        let pitch = d.pitch_abs.unwrap().value;
        let tol = 0.01f64.to_radians();
        assert!((roll - want_roll).abs() < tol, "{}", roll.to_degrees());
        assert!((pitch - want_pitch).abs() < tol, "{}", pitch.to_degrees());
        assert!(
            (roll.to_degrees() - 12.0).abs() > 0.03,
            "the lens is accounted for"
        );
        assert!(d.pitch.is_none(), "the sign is unknown");
        let r = d.range.unwrap();
        let rad_px_mean = 0.5 * (rad_px + 22.5f64.to_radians() / 360.0);
        assert!((r.value - 1.0 / (30.0 * rad_px_mean)).abs() < 1e-6);
        d.validate().unwrap();
    }

    #[test]
    fn sigmas_grow_for_small_and_unsure_boxes() {
        let m = measurer(RangeConfig::None);
        let big = m
            .detection(&obb(320.0, 180.0, 40.0, 14.0, 0.0, 0.9), ObjectClass::Uav)
            .unwrap();
        let small = m
            .detection(&obb(320.0, 180.0, 8.0, 3.0, 0.0, 0.9), ObjectClass::Uav)
            .unwrap();
        let unsure = m
            .detection(&obb(320.0, 180.0, 40.0, 14.0, 0.0, 0.2), ObjectClass::Uav)
            .unwrap();
        assert!(small.az.sigma > big.az.sigma * 1.9);
        assert!(unsure.az.sigma > big.az.sigma * 1.9);
        assert!(small.roll.unwrap().sigma > big.roll.unwrap().sigma);
        assert!(big.range.is_none());
        assert!(m
            .detection(&obb(320.0, 180.0, 0.0, 3.0, 0.0, 0.9), ObjectClass::Uav)
            .is_none());
        assert!(m
            .detection(&obb(f32::NAN, 180.0, 10.0, 3.0, 0.0, 0.9), ObjectClass::Uav)
            .is_none());
    }
}
