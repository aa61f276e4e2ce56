//! Idle time of the service loop, for `--exit-when-idle`.

use std::time::Duration;

/// How long the service has been idle for `--exit-when-idle`: the sum of the receive waits
/// that found nothing since the last sample, each counted for at most its nominal length. A
/// process that was stopped (SIGSTOP, a debugger, a paused VM) for longer than the limit has
/// not been idle (its samples wait in the socket), and the wall time since the last sample
/// would make it exit with them unread.
#[derive(Debug, Default, Clone, Copy, PartialEq)]
pub(crate) struct IdleTime(Option<Duration>);

impl IdleTime {
    /// A sample arrived.
    pub(crate) fn sample(&mut self) {
        self.0 = Some(Duration::ZERO);
    }
    /// A wait of nominal length `nominal` returned empty after `elapsed`.
    pub(crate) fn waited(&mut self, elapsed: Duration, nominal: Duration) {
        if let Some(idle) = self.0.as_mut() {
            *idle += elapsed.min(nominal);
        }
    }
    /// Idle seconds since the last sample; `None` before the first.
    pub(crate) fn seconds(&self) -> Option<f64> {
        self.0.map(|d| d.as_secs_f64())
    }
}

#[cfg(test)]
mod tests {
    use super::IdleTime;
    use std::time::Duration;

    /// Idle time counts only what the receive waits could have seen: a 5 s stop inside one
    /// 50 ms wait is 50 ms of idleness, not 5 s; a sample resets it; nothing counts before
    /// the first sample.
    #[test]
    fn a_stopped_wait_counts_only_its_nominal_length() {
        let nominal = Duration::from_millis(50);
        let mut idle = IdleTime::default();
        idle.waited(nominal, nominal);
        assert_eq!(idle.seconds(), None);
        idle.sample();
        idle.waited(Duration::from_secs(5), nominal);
        assert_eq!(idle.seconds(), Some(0.05));
        for _ in 0..59 {
            idle.waited(Duration::from_millis(51), nominal);
        }
        assert!((idle.seconds().unwrap() - 3.0).abs() < 1e-9);
        idle.waited(Duration::from_millis(10), nominal);
        assert!((idle.seconds().unwrap() - 3.01).abs() < 1e-9);
        idle.sample();
        assert_eq!(idle.seconds(), Some(0.0));
    }
}
