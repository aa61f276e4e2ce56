//! Aggressive rotorcraft trajectories: piecewise commanded velocities, a velocity loop with
//! bounded acceleration and a first-order attitude (acceleration) loop, inside a geofence.

use crate::scenario::TrajectoryConfig;
use crate::truth::TruthSeries;
use nalgebra::Vector3;
use protocol::files::TruthSample;
use rand::Rng;

/// Integration step of the generator (s).
pub const STEP_S: f64 = 0.001;

fn clamp_norm(v: Vector3<f64>, max: f64) -> Vector3<f64> {
    let n = v.norm();
    if n > max && n > 0.0 {
        v * (max / n)
    } else {
        v
    }
}

/// Draws a commanded velocity; components point back inside when the target is near the fence.
fn command(cfg: &TrajectoryConfig, p: &Vector3<f64>, rng: &mut impl Rng) -> Vector3<f64> {
    let speed = cfg.max_speed_mps * rng.random_range(0.3..=1.0);
    let heading = rng.random_range(0.0..std::f64::consts::TAU);
    let mut v = Vector3::new(
        speed * heading.cos(),
        speed * heading.sin(),
        cfg.max_vertical_speed_mps * rng.random_range(-1.0..=1.0),
    );
    for k in 0..3 {
        let off = p[k] - cfg.geofence_center[k];
        let inner = 0.6 * cfg.geofence_half_extent[k];
        if off.abs() > inner && off.signum() == v[k].signum() {
            v[k] = -v[k];
        }
    }
    v
}

/// Generates a trajectory of `duration_s` seconds sampled every [`STEP_S`], starting at
/// `t0_ns`, deterministic for a given RNG state.
pub fn generate(
    cfg: &TrajectoryConfig,
    t0_ns: i64,
    duration_s: f64,
    rng: &mut impl Rng,
) -> TruthSeries {
    let steps = (duration_s / STEP_S).ceil() as usize + 1;
    let mut samples = Vec::with_capacity(steps);
    let mut p = Vector3::from(cfg.start);
    let mut v = Vector3::zeros();
    let mut a = Vector3::zeros();
    let mut v_cmd = command(cfg, &p, rng);
    let mut segment_left = rng.random_range(cfg.segment_min_s..=cfg.segment_max_s);
    for k in 0..steps {
        samples.push(TruthSample {
            t_ns: t0_ns + (k as f64 * STEP_S * 1e9).round() as i64,
            p: p.into(),
            v: v.into(),
            a: a.into(),
        });
        segment_left -= STEP_S;
        let outside = (0..3).any(|i| {
            let off = p[i] - cfg.geofence_center[i];
            off.abs() > cfg.geofence_half_extent[i] && off.signum() == v_cmd[i].signum()
        });
        if segment_left <= 0.0 || outside {
            v_cmd = command(cfg, &p, rng);
            segment_left = rng.random_range(cfg.segment_min_s..=cfg.segment_max_s);
        }
        let dv = (v_cmd - v) * cfg.velocity_gain_per_s;
        let horizontal = clamp_norm(Vector3::new(dv.x, dv.y, 0.0), cfg.max_accel_mps2);
        let a_des = Vector3::new(
            horizontal.x,
            horizontal.y,
            dv.z.clamp(-cfg.max_vertical_accel_mps2, cfg.max_vertical_accel_mps2),
        );
        let a_next = a + (a_des - a) * (STEP_S / cfg.attitude_time_constant_s);
        // Trapezoidal integration keeps p, v, a consistent for the Hermite interpolation.
        let v_next = v + (a + a_next) * (0.5 * STEP_S);
        p += (v + v_next) * (0.5 * STEP_S);
        v = v_next;
        a = a_next;
    }
    TruthSeries::new(samples)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn trajectory_respects_bounds_and_is_deterministic() {
        let cfg = TrajectoryConfig::default();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let tr = generate(&cfg, 0, 120.0, &mut rng);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        assert_eq!(tr, generate(&cfg, 0, 120.0, &mut rng));
        let mut max_h_acc: f64 = 0.0;
        for s in tr.samples() {
            max_h_acc = max_h_acc.max(s.a[0].hypot(s.a[1]));
            for k in 0..3 {
                let off = (s.p[k] - cfg.geofence_center[k]).abs();
                assert!(
                    off < cfg.geofence_half_extent[k] * 1.5,
                    "geofence axis {k}: {off}"
                );
            }
        }
        assert!(max_h_acc <= cfg.max_accel_mps2 + 1e-9);
        assert!(
            max_h_acc > 0.8 * cfg.max_accel_mps2,
            "maneuvers are aggressive: {max_h_acc}"
        );
    }
}
