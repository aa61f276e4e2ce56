//! Angle wrapping helpers. Every angular innovation in the filter passes through one of these.

use std::f64::consts::{FRAC_PI_2, PI, TAU};

/// Wraps an angle to `[-π, π)`.
pub fn wrap_pi(a: f64) -> f64 {
    if (-PI..PI).contains(&a) {
        return a;
    }
    let w = (a + PI).rem_euclid(TAU) - PI;
    // rem_euclid may return TAU for tiny negative inputs; keep the half-open range exact.
    if w >= PI {
        w - TAU
    } else {
        w
    }
}

/// Wraps an angle to `[-π/2, π/2)`: the range of a π-periodic angle such as the image roll
/// of an oriented box, which cannot tell `roll` from `roll + π`.
pub fn wrap_half_pi(a: f64) -> f64 {
    if (-FRAC_PI_2..FRAC_PI_2).contains(&a) {
        return a;
    }
    let w = (a + FRAC_PI_2).rem_euclid(PI) - FRAC_PI_2;
    if w >= FRAC_PI_2 {
        w - PI
    } else {
        w
    }
}

/// `atan(x)` for `0 ≤ x ≤ 0.66` (Cephes rational approximation, as in Go's `math.Atan`).
// The coefficients are kept exactly as published.
#[allow(clippy::excessive_precision)]
fn atan_reduced(x: f64) -> f64 {
    const P: [f64; 5] = [
        -8.750608600031904122785e-01,
        -1.615753718733365076637e+01,
        -7.500855792314704667340e+01,
        -1.228866684490136173410e+02,
        -6.485021904942025371773e+01,
    ];
    const Q: [f64; 5] = [
        2.485846490142306297962e+01,
        1.650270098316988542046e+02,
        4.328810604912902668951e+02,
        4.853903996359136964868e+02,
        1.945506571482613964425e+02,
    ];
    let z = x * x;
    let num = (((P[0] * z + P[1]) * z + P[2]) * z + P[3]) * z + P[4];
    let den = ((((z + Q[0]) * z + Q[1]) * z + Q[2]) * z + Q[3]) * z + Q[4];
    x * (z * num / den) + x
}

/// `atan(x)` for `x ≥ 0`, reduced to `[0, 0.66]`.
#[allow(clippy::excessive_precision)]
fn atan_positive(x: f64) -> f64 {
    const MORE_BITS: f64 = 6.123233995736765886130e-17; // π/2 = FRAC_PI_2 + MORE_BITS
    const TAN_3PI_8: f64 = 2.414_213_562_373_095;
    if x <= 0.66 {
        atan_reduced(x)
    } else if x > TAN_3PI_8 {
        FRAC_PI_2 - atan_reduced(1.0 / x) + MORE_BITS
    } else {
        std::f64::consts::FRAC_PI_4 + atan_reduced((x - 1.0) / (x + 1.0)) + 0.5 * MORE_BITS
    }
}

/// `atan2(y, x)` to within a few ulp of `f64::atan2`, several times faster than the system
/// libm: the observation model evaluates it three times per sigma point. Non-finite and zero
/// arguments are delegated to `f64::atan2`, so the special cases are exactly the standard ones.
#[inline]
pub fn fast_atan2(y: f64, x: f64) -> f64 {
    if !(x.is_finite() && y.is_finite()) || x == 0.0 || y == 0.0 {
        return y.atan2(x);
    }
    let (ax, ay) = (x.abs(), y.abs());
    let a = if ay <= ax {
        atan_positive(ay / ax)
    } else {
        FRAC_PI_2 - atan_positive(ax / ay)
    };
    let a = if x < 0.0 { PI - a } else { a };
    if y < 0.0 {
        -a
    } else {
        a
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fast_atan2_matches_std() {
        let mut worst: f64 = 0.0;
        let values: Vec<f64> = (-400..=400)
            .map(|k| k as f64 * 0.013)
            .chain([1e-300, -1e-300, 1e300, -1e300, 1e-9, 3.7e5])
            .collect();
        for &y in &values {
            for &x in &values {
                let (f, s) = (fast_atan2(y, x), y.atan2(x));
                let err = (f - s).abs();
                worst = worst.max(err);
                assert!(
                    err <= 4.0 * f64::EPSILON * s.abs().max(1e-300),
                    "atan2({y}, {x}): {f} vs {s}"
                );
            }
        }
        assert!(worst < 1e-15, "{worst}");
        for (y, x) in [
            (0.0, -1.0),
            (-0.0, -1.0),
            (0.0, 0.0),
            (1.0, f64::INFINITY),
            (f64::NAN, 1.0),
        ] {
            let (f, s) = (fast_atan2(y, x), y.atan2(x));
            assert!(f == s || (f.is_nan() && s.is_nan()));
        }
    }

    #[test]
    fn wrap_pi_hand_cases() {
        assert!((wrap_pi(3.0 * PI / 2.0) + PI / 2.0).abs() < 1e-12);
        assert!((wrap_pi(-3.0 * PI / 2.0) - PI / 2.0).abs() < 1e-12);
        assert_eq!(wrap_pi(PI), -PI);
        assert!((wrap_pi(0.1) - 0.1).abs() < 1e-15);
        assert!((wrap_pi(10.0 * TAU + 0.2) - 0.2).abs() < 1e-9);
    }

    #[test]
    fn wrap_half_pi_is_pi_periodic() {
        for k in -5..5 {
            let a = 0.3 + k as f64 * PI;
            assert!((wrap_half_pi(a) - 0.3).abs() < 1e-9, "k={k}");
        }
        assert_eq!(wrap_half_pi(FRAC_PI_2), -FRAC_PI_2);
        assert!((wrap_half_pi(-1.5) + 1.5).abs() < 1e-12);
    }
}
