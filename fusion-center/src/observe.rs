//! Observation model of one camera block (paper sections 4.3–4.4): bearing, range and the
//! image-domain tilt predicted from the acceleration, drag and bias states.

use nalgebra::{Matrix3, Vector3};
use protocol::angle::{wrap_half_pi, wrap_pi};
use protocol::geometry::{bearing_range, CameraPose};
use protocol::tilt::{image_tilt, thrust_direction};
use protocol::{Detection, ObjectClass, Observation};

/// One measured component of a camera block.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Component {
    /// Azimuth (rad), 2π-periodic.
    Az = 0,
    /// Elevation (rad).
    El = 1,
    /// Range (m).
    Range = 2,
    /// Image roll (rad), π-periodic (an oriented box cannot tell roll from roll + π).
    Roll = 3,
    /// Image pitch (rad).
    Pitch = 4,
    /// Magnitude of the image pitch (rad): a detector that cannot tell its sign. Shares the
    /// pitch slot of the block; an observation that carries it predicts `|pitch|` there.
    PitchAbs = 5,
}

impl Component {
    /// Index of the component in the block's `[az, el, range, roll, pitch]` vector.
    pub fn slot(self) -> usize {
        match self {
            Component::PitchAbs => 4,
            c => c as usize,
        }
    }
    /// Wraps a difference of two values of this component to its principal range.
    pub fn wrap(self, d: f64) -> f64 {
        match self {
            Component::Az => wrap_pi(d),
            Component::Roll => wrap_half_pi(d),
            _ => d,
        }
    }
    /// Whether the component belongs to the geometric sub-block `[az, el, range]`.
    pub fn is_geometric(self) -> bool {
        matches!(self, Component::Az | Component::El | Component::Range)
    }
    /// Whether the component is an angle (for the self-consistency metric).
    pub fn is_angle(self) -> bool {
        !matches!(self, Component::Range)
    }
}

/// A measured component with its value and standard deviation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ComponentMeasurement {
    /// Which component.
    pub component: Component,
    /// Measured value.
    pub value: f64,
    /// Standard deviation.
    pub sigma: f64,
}

/// Whether an observation's pitch slot holds magnitudes: some detection gives `|pitch|`
/// without a signed pitch. In that case every detection of the observation contributes a
/// magnitude (a signed pitch is folded to its absolute value) so that one prediction serves
/// them all.
pub fn pitch_magnitude_mode(detections: &[Detection]) -> bool {
    detections
        .iter()
        .any(|d| d.pitch.is_none() && d.pitch_abs.is_some())
}

/// The components of a detection that the filter uses, geometric ones first; `pitch_abs_mode`
/// from [`pitch_magnitude_mode`] of the detection's observation.
pub fn components(
    det: &Detection,
    use_tilt: bool,
    pitch_abs_mode: bool,
) -> Vec<ComponentMeasurement> {
    let mut out = Vec::with_capacity(5);
    each_component(det, use_tilt, pitch_abs_mode, |m| out.push(m));
    out
}

/// [`components`] one at a time, in the same order, without collecting them (the gate pass
/// of every track against every detection of a frame needs only their slots).
pub(crate) fn each_component(
    det: &Detection,
    use_tilt: bool,
    pitch_abs_mode: bool,
    mut f: impl FnMut(ComponentMeasurement),
) {
    let mut push = |component, m: Option<&protocol::Measured>| {
        if let Some(m) = m {
            f(ComponentMeasurement {
                component,
                value: m.value,
                sigma: m.sigma,
            });
        }
    };
    push(Component::Az, Some(&det.az));
    push(Component::El, Some(&det.el));
    push(Component::Range, det.range.as_ref());
    if use_tilt {
        push(Component::Roll, det.roll.as_ref());
        if !pitch_abs_mode {
            push(Component::Pitch, det.pitch.as_ref());
        } else if let Some(p) = det.pitch {
            push(
                Component::PitchAbs,
                Some(&protocol::Measured::new(p.value.abs(), p.sigma)),
            );
        } else {
            push(Component::PitchAbs, det.pitch_abs.as_ref());
        }
    }
}

/// The part of the augmented state one camera's observation depends on.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BlockState {
    /// Target position (m).
    pub p: Vector3<f64>,
    /// Target velocity (m/s).
    pub v: Vector3<f64>,
    /// Target acceleration (m/s²).
    pub a: Vector3<f64>,
    /// Camera attitude error (roll, pitch, yaw; rad).
    pub attitude_error: Vector3<f64>,
    /// Drag coefficient (1/s); 0 without a drag state.
    pub k_d: f64,
    /// Tilt bias (roll, pitch; rad); 0 without bias states.
    pub bias: [f64; 2],
}

impl BlockState {
    /// Reads a block from a vector laid out as [`crate::layout::StateLayout::block_indices`].
    pub fn from_slice(s: &[f64], has_drag: bool, has_bias: bool) -> Self {
        let v3 = |i: usize| Vector3::new(s[i], s[i + 1], s[i + 2]);
        let mut i = 12;
        let k_d = if has_drag {
            i += 1;
            s[12]
        } else {
            0.0
        };
        let bias = if has_bias { [s[i], s[i + 1]] } else { [0.0; 2] };
        Self {
            p: v3(0),
            v: v3(3),
            a: v3(6),
            attitude_error: v3(9),
            k_d,
            bias,
        }
    }
}

/// A camera's nominal pose prepared for evaluating many block states (sigma points).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BlockModel {
    position: Vector3<f64>,
    cam_from_world: Matrix3<f64>,
}

impl BlockModel {
    /// Prepares a nominal pose.
    pub fn new(nominal: &CameraPose) -> Self {
        Self {
            position: nominal.position,
            cam_from_world: *nominal
                .world_from_cam
                .inverse()
                .to_rotation_matrix()
                .matrix(),
        }
    }

    /// Predicted `[az, el, range, roll, pitch]` of a camera block; see [`predict_block`].
    pub fn predict(&self, s: &BlockState, with_tilt: bool) -> [f64; 5] {
        let e = &s.attitude_error;
        let r_err = rotation_from_sin_cos([e.x.sin_cos(), e.y.sin_cos(), e.z.sin_cos()]);
        self.predict_with_error_rotation(s, &r_err, with_tilt)
    }

    /// [`BlockModel::predict`] with the attitude-error rotation `R_err` already computed from
    /// `s.attitude_error` (sigma points share its trigonometry).
    pub fn predict_with_error_rotation(
        &self,
        s: &BlockState,
        r_err: &Matrix3<f64>,
        with_tilt: bool,
    ) -> [f64; 5] {
        // world_from_cam_true = world_from_cam · R_err, so cam_true_from_world = R_errᵀ · R_nomᵀ.
        let r = r_err.transpose() * self.cam_from_world;
        let p_cam = r * (s.p - self.position);
        let b = bearing_range(&p_cam);
        if !with_tilt {
            return [b.az, b.el, b.range, 0.0, 0.0];
        }
        let n_cam = r * thrust_direction(&s.a, &s.v, s.k_d);
        let t = image_tilt(&n_cam, &p_cam);
        [b.az, b.el, b.range, t.roll + s.bias[0], t.pitch + s.bias[1]]
    }
}

/// `Rz(yaw)·Ry(pitch)·Rx(roll)` from the `(sin, cos)` of roll, pitch and yaw
/// (the rotation of [`protocol::geometry::attitude_error_rotation`]).
#[rustfmt::skip]
pub fn rotation_from_sin_cos(sc: [(f64, f64); 3]) -> Matrix3<f64> {
    let [(sr, cr), (sp, cp), (sy, cy)] = sc;
    Matrix3::new(
        cp * cy, sr * sp * cy - cr * sy, cr * sp * cy + sr * sy,
        cp * sy, sr * sp * sy + cr * cy, cr * sp * sy - sr * cy,
        -sp,     sr * cp,                cr * cp,
    )
}

/// Predicted `[az, el, range, roll, pitch]` of a camera block.
///
/// The true camera pose is the nominal one with the attitude error applied
/// ([`CameraPose::with_attitude_error`]); the tilt comes from the thrust direction of
/// DESIGN.md (not the paper's eq. acc_tilt_simple, which holds only for a camera looking along
/// +x — defect 5) through paper eq. (img_tilt), plus the camera's tilt bias.
pub fn predict_block(nominal: &CameraPose, s: &BlockState, with_tilt: bool) -> [f64; 5] {
    BlockModel::new(nominal).predict(s, with_tilt)
}

/// The observation with only the detections whose class is in `fused`, or `None` when every
/// detection's is (nothing to copy). The frame itself stays: with its detections all left out
/// it is an empty frame ("looked and saw nothing the filter fuses").
pub fn fused_part(obs: &Observation, fused: &[ObjectClass]) -> Option<Observation> {
    if obs.detections.iter().all(|d| fused.contains(&d.class)) {
        return None;
    }
    Some(Observation {
        detections: obs
            .detections
            .iter()
            .filter(|d| fused.contains(&d.class))
            .cloned()
            .collect(),
        ..obs.clone()
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use protocol::geometry::world_from_cam_from_ypr;

    #[test]
    fn block_state_reads_optional_states() {
        let s: Vec<f64> = (0..15).map(|i| i as f64).collect();
        let b = BlockState::from_slice(&s, true, true);
        assert_eq!(b.k_d, 12.0);
        assert_eq!(b.bias, [13.0, 14.0]);
        let b = BlockState::from_slice(&s[..14], false, true);
        assert_eq!(b.k_d, 0.0);
        assert_eq!(b.bias, [12.0, 13.0]);
        let b = BlockState::from_slice(&s[..12], false, false);
        assert_eq!((b.k_d, b.bias), (0.0, [0.0, 0.0]));
    }

    #[test]
    fn rotation_from_sin_cos_matches_euler() {
        let (r, p, y): (f64, f64, f64) = (0.3, -0.2, 1.1);
        let m = rotation_from_sin_cos([r.sin_cos(), p.sin_cos(), y.sin_cos()]);
        let q = protocol::geometry::attitude_error_rotation(&Vector3::new(r, p, y));
        assert!((m - q.to_rotation_matrix().matrix()).abs().max() < 1e-15);
    }

    /// The prepared model equals composing the protocol's geometry functions directly.
    #[test]
    fn block_model_equals_protocol_composition() {
        let nominal = CameraPose::new(
            Vector3::new(3.0, -4.0, -1.0),
            world_from_cam_from_ypr(0.4, 0.2, -0.1),
        );
        let s = BlockState {
            p: Vector3::new(70.0, 30.0, -25.0),
            v: Vector3::new(4.0, -3.0, 1.0),
            a: Vector3::new(2.0, 1.0, -0.5),
            attitude_error: Vector3::new(0.02, -0.01, 0.03),
            k_d: 0.2,
            bias: [0.01, -0.02],
        };
        let pose = nominal.with_attitude_error(&s.attitude_error);
        let p_cam = pose.cam_from_world(&s.p);
        let b = bearing_range(&p_cam);
        let t = image_tilt(
            &pose.dir_cam_from_world(&thrust_direction(&s.a, &s.v, s.k_d)),
            &p_cam,
        );
        let expected = [b.az, b.el, b.range, t.roll + 0.01, t.pitch - 0.02];
        let z = predict_block(&nominal, &s, true);
        for k in 0..5 {
            assert!(
                (z[k] - expected[k]).abs() < 1e-12,
                "component {k}: {} vs {}",
                z[k],
                expected[k]
            );
        }
    }

    #[test]
    fn bias_adds_and_yaw_error_shifts_azimuth() {
        let pose = CameraPose::new(Vector3::zeros(), world_from_cam_from_ypr(0.0, 0.0, 0.0));
        let mut s = BlockState {
            p: Vector3::new(100.0, 0.0, 0.0),
            v: Vector3::zeros(),
            a: Vector3::zeros(),
            attitude_error: Vector3::zeros(),
            k_d: 0.0,
            bias: [0.01, -0.02],
        };
        let z = predict_block(&pose, &s, true);
        assert!((z[3] - 0.01).abs() < 1e-12 && (z[4] + 0.02).abs() < 1e-12);
        // The camera actually points 0.01 rad further east (yaw error): the target appears
        // 0.01 rad to the left.
        s.attitude_error = Vector3::new(0.0, 0.0, 0.01);
        let z = predict_block(&pose, &s, true);
        assert!((z[0] + 0.01).abs() < 1e-12, "{z:?}");
    }
}
