//! Angle wrapping helpers. Every angular innovation in the filter passes through one of these.

use std::f64::consts::{FRAC_PI_2, PI, TAU};

/// Wraps an angle to `[-π, π)`.
pub fn wrap_pi(a: f64) -> f64 {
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
    let w = (a + FRAC_PI_2).rem_euclid(PI) - FRAC_PI_2;
    if w >= FRAC_PI_2 {
        w - PI
    } else {
        w
    }
}

#[cfg(test)]
mod tests {
    use super::*;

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
