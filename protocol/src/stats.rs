//! The one quantile definition of tiltfuse (fusion-center status latencies, the simulator's
//! scores and soak report): nearest rank.

/// Quantile `q` (clamped to 0–1) of ascending `sorted` values by nearest rank: the value of
/// rank ⌈q·n⌉ (at least 1), so the 0.99 quantile of 100 values is the 99th smallest and the
/// median of an even count is the lower middle value. `None` when there are no values.
pub fn quantile(sorted: &[f64], q: f64) -> Option<f64> {
    let n = sorted.len();
    if n == 0 {
        return None;
    }
    let q = if q.is_nan() { 0.0 } else { q.clamp(0.0, 1.0) };
    let rank = ((q * n as f64).ceil() as usize).clamp(1, n);
    sorted.get(rank - 1).copied()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nearest_rank_by_hand() {
        let v: Vec<f64> = (1..=100).map(f64::from).collect();
        assert_eq!(quantile(&v, 0.99), Some(99.0));
        assert_eq!(quantile(&v, 0.5), Some(50.0));
        assert_eq!(quantile(&v, 1.0), Some(100.0));
        assert_eq!(quantile(&v, 0.0), Some(1.0));
        assert_eq!(quantile(&[1.0, 2.0, 3.0, 4.0], 0.5), Some(2.0));
        assert_eq!(quantile(&[1.0, 2.0, 3.0], 0.5), Some(2.0));
        assert_eq!(quantile(&[7.0], 0.99), Some(7.0));
        assert_eq!(quantile(&[1.0, 2.0], 2.0), Some(2.0), "q clamped");
        assert_eq!(quantile(&[1.0, 2.0], f64::NAN), Some(1.0));
        assert_eq!(quantile(&[], 0.5), None);
    }
}
