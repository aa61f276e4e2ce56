//! Motion model: per-axis constant acceleration driven by white jerk (paper eq. f_ca), random
//! walks for the augmented states.

use crate::layout::{StateLayout, TARGET_DIM};
use nalgebra::{DMatrix, DVector, Matrix3, SMatrix};

/// 9×9 matrix over the target states `[p, v, a]`.
pub type Matrix9 = SMatrix<f64, 9, 9>;

/// The white-jerk constant-acceleration model of one target.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MotionModel {
    /// Jerk power spectral density q (m²/s⁵), the same on every axis.
    pub jerk_psd: f64,
}

/// Transition over one Δt: `x' = F x + w`, `w ~ N(0, Q)`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Transition {
    /// State transition F(Δt) over `[p, v, a]`.
    pub f: Matrix9,
    /// Process noise covariance Q(Δt).
    pub q: Matrix9,
}

impl MotionModel {
    /// Per-axis F(Δt) (paper eq. f_ca).
    #[rustfmt::skip]
    pub fn axis_f(dt: f64) -> Matrix3<f64> {
        Matrix3::new(
            1.0, dt,  0.5 * dt * dt,
            0.0, 1.0, dt,
            0.0, 0.0, 1.0,
        )
    }

    /// Per-axis Q(Δt) of white jerk with unit PSD, integrated exactly over Δt.
    #[rustfmt::skip]
    pub fn unit_axis_q(dt: f64) -> Matrix3<f64> {
        let (d2, d3) = (dt * dt, dt * dt * dt);
        let (d4, d5) = (d3 * dt, d3 * d2);
        Matrix3::new(
            d5 / 20.0, d4 / 8.0, d3 / 6.0,
            d4 / 8.0,  d3 / 3.0, d2 / 2.0,
            d3 / 6.0,  d2 / 2.0, dt,
        )
    }

    /// Per-axis Q(Δt) of white jerk with PSD q, integrated exactly over Δt.
    pub fn axis_q(&self, dt: f64) -> Matrix3<f64> {
        Self::unit_axis_q(dt) * self.jerk_psd
    }

    /// The transition of all three axes for a given Δt (s), states ordered `[p, v, a]`.
    pub fn for_dt(&self, dt: f64) -> Transition {
        transition(dt, [self.jerk_psd; 3])
    }
}

/// The transition over Δt (s) with a white-jerk PSD per axis (north, east, down; m²/s⁵):
/// the maneuver-adaptive filter drives the horizontal and vertical axes separately.
pub fn transition(dt: f64, jerk_psd: [f64; 3]) -> Transition {
    let fa = MotionModel::axis_f(dt);
    let qa = MotionModel::unit_axis_q(dt);
    let mut f = Matrix9::zeros();
    let mut q = Matrix9::zeros();
    for i in 0..3 {
        for j in 0..3 {
            for (axis, psd) in jerk_psd.iter().enumerate() {
                f[(3 * i + axis, 3 * j + axis)] = fa[(i, j)];
                q[(3 * i + axis, 3 * j + axis)] = qa[(i, j)] * psd;
            }
        }
    }
    Transition { f, q }
}

/// Applies F(Δt) to a `[p, v, a]` vector in place: `p += Δt·v + ½Δt²·a`, `v += Δt·a`.
pub(crate) fn apply_f(x: &mut [f64; TARGET_DIM], dt: f64) {
    let half = 0.5 * dt * dt;
    for axis in 0..3 {
        let (p, v, a) = (x[axis], x[3 + axis], x[6 + axis]);
        x[axis] = p + dt * v + half * a;
        x[3 + axis] = v + dt * a;
    }
}

/// Propagates an augmented state and covariance by Δt in place: the target block by the
/// transition, every other state by a random walk with the given per-state variance rate.
pub fn propagate(
    x: &mut DVector<f64>,
    p: &mut DMatrix<f64>,
    tr: &Transition,
    layout: &StateLayout,
    rw_rate: &DVector<f64>,
    dt: f64,
) {
    let n = layout.dim();
    let target = tr.f * x.fixed_rows::<TARGET_DIM>(0);
    x.fixed_rows_mut::<TARGET_DIM>(0).copy_from(&target);

    let a: Matrix9 = p.fixed_view::<TARGET_DIM, TARGET_DIM>(0, 0).into_owned();
    let a_new = tr.f * a * tr.f.transpose() + tr.q;
    // Exactly symmetric (`F A Fᵀ` is not, by rounding): the update keeps P exactly symmetric
    // only if it receives it so.
    let a_new = (a_new + a_new.transpose()) * 0.5;
    p.fixed_view_mut::<TARGET_DIM, TARGET_DIM>(0, 0)
        .copy_from(&a_new);
    if n > TARGET_DIM {
        // Cross-covariance of the target with the random-walk states: rows ← F·rows, written
        // out for F's block structure [[I, Δt·I, ½Δt²·I], [0, I, Δt·I], [0, 0, I]].
        for j in TARGET_DIM..n {
            let mut col: [f64; TARGET_DIM] = std::array::from_fn(|i| p[(i, j)]);
            apply_f(&mut col, dt);
            for (i, v) in col.iter().enumerate() {
                p[(i, j)] = *v;
                p[(j, i)] = *v;
            }
            p[(j, j)] += rw_rate[j] * dt;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn max_abs(m: &Matrix9) -> f64 {
        m.iter().fold(0.0f64, |acc, v| acc.max(v.abs()))
    }

    #[test]
    fn two_steps_equal_one_double_step() {
        let model = MotionModel { jerk_psd: 3.7 };
        let dt = 0.037;
        let one = model.for_dt(dt);
        let two = model.for_dt(2.0 * dt);
        assert!(max_abs(&(one.f * one.f - two.f)) < 1e-15);
        let q_twice = one.f * one.q * one.f.transpose() + one.q;
        assert!(max_abs(&(q_twice - two.q)) < 1e-15 * max_abs(&two.q).max(1.0));
    }

    #[test]
    fn hand_case_constant_acceleration() {
        let model = MotionModel { jerk_psd: 1.0 };
        let tr = model.for_dt(2.0);
        let mut x = nalgebra::SVector::<f64, 9>::zeros();
        x[0] = 1.0; // p_x
        x[3] = 2.0; // v_x
        x[6] = 0.5; // a_x
        let y = tr.f * x;
        assert!((y[0] - (1.0 + 4.0 + 1.0)).abs() < 1e-12);
        assert!((y[3] - 3.0).abs() < 1e-12);
        assert!((y[6] - 0.5).abs() < 1e-12);
        // Q of the acceleration is q·Δt, of the position q·Δt⁵/20.
        assert!((tr.q[(6, 6)] - 2.0).abs() < 1e-12);
        assert!((tr.q[(0, 0)] - 32.0 / 20.0).abs() < 1e-12);
    }

    #[test]
    fn per_axis_transition_two_steps_equal_one_double_step() {
        let psd = [4.0, 4.0, 0.3];
        let dt = 0.05;
        let (one, two) = (transition(dt, psd), transition(2.0 * dt, psd));
        let q_twice = one.f * one.q * one.f.transpose() + one.q;
        assert!(max_abs(&(q_twice - two.q)) < 1e-15 * max_abs(&two.q).max(1.0));
        // Axis 2 (down) carries its own PSD: Q_aa = q_v·Δt, the others q_h·Δt.
        assert!((one.q[(8, 8)] - 0.3 * dt).abs() < 1e-15);
        assert!((one.q[(6, 6)] - 4.0 * dt).abs() < 1e-15);
        assert_eq!(one.q[(6, 8)], 0.0);
        // The isotropic model is the special case of equal PSDs.
        let iso = MotionModel { jerk_psd: 4.0 }.for_dt(dt);
        assert_eq!(iso, transition(dt, [4.0; 3]));
    }

    #[test]
    fn propagate_matches_dense_formula() {
        let mut layout = StateLayout::new(true, true);
        layout.push_camera();
        let n = layout.dim();
        let mut p = DMatrix::<f64>::from_fn(n, n, |i, j| ((i * 7 + j * 3) % 5) as f64 * 0.01);
        p = &p * p.transpose() + DMatrix::identity(n, n);
        let mut x = DVector::<f64>::from_fn(n, |i, _| i as f64 * 0.1);
        let rw = DVector::<f64>::from_element(n, 0.02);
        let tr = MotionModel { jerk_psd: 2.0 }.for_dt(0.1);
        let mut f = DMatrix::<f64>::identity(n, n);
        f.view_mut((0, 0), (9, 9)).copy_from(&tr.f);
        let mut q = DMatrix::<f64>::zeros(n, n);
        q.view_mut((0, 0), (9, 9)).copy_from(&tr.q);
        for i in 9..n {
            q[(i, i)] = 0.02 * 0.1;
        }
        let p_ref = &f * &p * f.transpose() + q;
        let x_ref = &f * &x;
        propagate(&mut x, &mut p, &tr, &layout, &rw, 0.1);
        assert!((&p - p_ref).abs().max() < 1e-12);
        assert!((&x - x_ref).abs().max() < 1e-12);
    }
}
