//! Two-state Markov chains of camera-level detection events (paper section 5.2).

use rand::Rng;

/// A two-state chain parameterised by the steady-state probability of its "episode" state and
/// the mean episode duration in frames — the paper's parameters (0.02/30 for target loss and
/// for false detections).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EpisodeChain {
    p_enter: f64,
    p_leave: f64,
    in_episode: bool,
}

impl EpisodeChain {
    /// A chain whose episode state has steady-state probability `pi` and mean duration
    /// `mean_frames` (≥ 1). The state starts outside an episode.
    pub fn new(pi: f64, mean_frames: f64) -> Self {
        let p_leave = 1.0 / mean_frames.max(1.0);
        let pi = pi.clamp(0.0, 0.999_999);
        // Stationarity: pi·p_leave = (1 − pi)·p_enter.
        let p_enter = (pi / (1.0 - pi) * p_leave).min(1.0);
        Self {
            p_enter,
            p_leave,
            in_episode: false,
        }
    }
    /// Advances one frame and returns whether the chain is in an episode.
    pub fn step(&mut self, rng: &mut impl Rng) -> bool {
        let u: f64 = rng.random();
        self.in_episode = if self.in_episode {
            u >= self.p_leave
        } else {
            u < self.p_enter
        };
        self.in_episode
    }
    /// Whether the chain is in an episode.
    pub fn in_episode(&self) -> bool {
        self.in_episode
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    fn measure(pi: f64, mean: f64, frames: usize, seed: u64) -> (f64, f64) {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let mut chain = EpisodeChain::new(pi, mean);
        let (mut on, mut episodes, mut prev) = (0usize, 0usize, false);
        for _ in 0..frames {
            let s = chain.step(&mut rng);
            on += usize::from(s);
            if s && !prev {
                episodes += 1;
            }
            prev = s;
        }
        (
            on as f64 / frames as f64,
            on as f64 / episodes.max(1) as f64,
        )
    }

    #[test]
    fn steady_state_and_mean_duration_within_5_percent() {
        // The paper's parameters, for both loss (episode = miss) and false detections.
        let (pi, mean) = measure(0.02, 30.0, 20_000_000, 1);
        assert!((pi / 0.02 - 1.0).abs() < 0.05, "steady state {pi}");
        assert!((mean / 30.0 - 1.0).abs() < 0.05, "mean duration {mean}");
        let (pi, mean) = measure(0.3, 5.0, 2_000_000, 2);
        assert!((pi / 0.3 - 1.0).abs() < 0.05, "steady state {pi}");
        assert!((mean / 5.0 - 1.0).abs() < 0.05, "mean duration {mean}");
    }
}
