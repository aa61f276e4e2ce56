//! Ground-truth trajectories sampled at a fixed rate, interpolated at any time.

use nalgebra::Vector3;
use protocol::files::TruthSample;

/// Position, velocity and acceleration at one time.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Kinematics {
    /// Position (m).
    pub p: Vector3<f64>,
    /// Velocity (m/s).
    pub v: Vector3<f64>,
    /// Acceleration (m/s²).
    pub a: Vector3<f64>,
}

/// A truth series with strictly increasing times.
#[derive(Debug, Clone, PartialEq)]
pub struct TruthSeries {
    samples: Vec<TruthSample>,
}

fn v3(a: [f64; 3]) -> Vector3<f64> {
    Vector3::from(a)
}

/// Cubic Hermite interpolation of `x` with derivative `dx` over an interval of length `h`.
fn hermite(
    x0: Vector3<f64>,
    d0: Vector3<f64>,
    x1: Vector3<f64>,
    d1: Vector3<f64>,
    h: f64,
    s: f64,
) -> Vector3<f64> {
    let (s2, s3) = (s * s, s * s * s);
    x0 * (2.0 * s3 - 3.0 * s2 + 1.0)
        + d0 * (h * (s3 - 2.0 * s2 + s))
        + x1 * (-2.0 * s3 + 3.0 * s2)
        + d1 * (h * (s3 - s2))
}

impl TruthSeries {
    /// Wraps samples (times must increase strictly, as `read_truth` guarantees).
    pub fn new(samples: Vec<TruthSample>) -> Self {
        Self { samples }
    }
    /// The samples.
    pub fn samples(&self) -> &[TruthSample] {
        &self.samples
    }
    /// First and last time (ns).
    pub fn span(&self) -> Option<(i64, i64)> {
        Some((self.samples.first()?.t_ns, self.samples.last()?.t_ns))
    }
    /// Kinematics at `t_ns`: position by Hermite from (p, v), velocity by Hermite from (v, a),
    /// acceleration linearly. `None` outside the sampled span.
    pub fn at(&self, t_ns: i64) -> Option<Kinematics> {
        let (t0, t1) = self.span()?;
        if t_ns < t0 || t_ns > t1 {
            return None;
        }
        let i = match self.samples.binary_search_by_key(&t_ns, |s| s.t_ns) {
            Ok(i) => {
                let s = &self.samples[i];
                return Some(Kinematics {
                    p: v3(s.p),
                    v: v3(s.v),
                    a: v3(s.a),
                });
            }
            Err(i) => i,
        };
        let (a, b) = (&self.samples[i - 1], &self.samples[i]);
        let h = (b.t_ns - a.t_ns) as f64 * 1e-9;
        let s = (t_ns - a.t_ns) as f64 * 1e-9 / h;
        Some(Kinematics {
            p: hermite(v3(a.p), v3(a.v), v3(b.p), v3(b.v), h, s),
            v: hermite(v3(a.v), v3(a.a), v3(b.v), v3(b.a), h, s),
            a: v3(a.a) * (1.0 - s) + v3(b.a) * s,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hermite_is_exact_for_cubic_motion() {
        // p(t) = t³, v = 3t², a = 6t sampled at 0.1 s.
        let samples: Vec<TruthSample> = (0..20)
            .map(|k| {
                let t = k as f64 * 0.1;
                TruthSample {
                    t_ns: (t * 1e9).round() as i64,
                    p: [t * t * t, 0.0, 0.0],
                    v: [3.0 * t * t, 0.0, 0.0],
                    a: [6.0 * t, 0.0, 0.0],
                }
            })
            .collect();
        let series = TruthSeries::new(samples);
        let k = series.at(1_234_000_000).unwrap();
        assert!((k.p.x - 1.234f64.powi(3)).abs() < 1e-9);
        assert!((k.a.x - 6.0 * 1.234).abs() < 1e-9);
        assert!(series.at(-1).is_none() && series.at(10_000_000_000).is_none());
    }
}
