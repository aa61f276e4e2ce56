//! Bounded reordering of observations by capture time.
//!
//! Observations are held until the newest capture time seen is `horizon` past them, then
//! released in capture order. One arriving after a later one was already released is too late:
//! it is dropped and counted, never silently lost.

use protocol::{CameraId, Observation};
use std::collections::BTreeMap;

type Key = (i64, CameraId, u64);

fn key(o: &Observation) -> Key {
    (o.t_capture.ns(), o.camera.clone(), o.seq.0)
}

/// The reorder buffer: `push` in arrival order, `pop_ready` in capture order.
#[derive(Debug, Clone)]
pub struct ReorderBuffer {
    horizon_ns: i64,
    pending: BTreeMap<Key, Observation>,
    newest_ns: Option<i64>,
    last_released: Option<Key>,
    too_late: u64,
}

/// Why `push` refused an observation.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Refused {
    /// Older than an observation already released.
    TooLate,
}

impl ReorderBuffer {
    /// A buffer holding observations for `horizon_s` seconds of capture time.
    pub fn new(horizon_s: f64) -> Self {
        Self {
            horizon_ns: (horizon_s.max(0.0) * 1e9).min(i64::MAX as f64 / 4.0) as i64,
            pending: BTreeMap::new(),
            newest_ns: None,
            last_released: None,
            too_late: 0,
        }
    }

    /// Adds an observation. Rows of one frame that arrive separately are merged.
    pub fn push(&mut self, obs: Observation) -> Result<(), Refused> {
        let k = key(&obs);
        if self.last_released.as_ref().is_some_and(|lr| &k <= lr) {
            self.too_late += 1;
            return Err(Refused::TooLate);
        }
        self.newest_ns = Some(self.newest_ns.map_or(k.0, |n| n.max(k.0)));
        match self.pending.get_mut(&k) {
            Some(existing) => existing.detections.extend(obs.detections),
            None => {
                self.pending.insert(k, obs);
            }
        }
        Ok(())
    }

    /// The oldest held observation, once the horizon has passed it.
    pub fn pop_ready(&mut self) -> Option<Observation> {
        let newest = self.newest_ns?;
        let first = self.pending.keys().next()?;
        if first.0.saturating_add(self.horizon_ns) > newest {
            return None;
        }
        self.pop_first()
    }

    /// Releases everything held, in capture order (end of a file).
    pub fn pop_any(&mut self) -> Option<Observation> {
        self.pop_first()
    }

    fn pop_first(&mut self) -> Option<Observation> {
        let (k, o) = self.pending.pop_first()?;
        self.last_released = Some(k);
        Some(o)
    }

    /// Observations dropped as too late so far.
    pub fn too_late(&self) -> u64 {
        self.too_late
    }

    /// Observations currently held.
    pub fn len(&self) -> usize {
        self.pending.len()
    }

    /// Whether nothing is held.
    pub fn is_empty(&self) -> bool {
        self.pending.is_empty()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use protocol::{CaptureTime, Seq};

    fn obs(t_ms: i64, cam: &str, seq: u64) -> Observation {
        Observation {
            camera: CameraId::new(cam),
            seq: Seq(seq),
            t_capture: CaptureTime(t_ms * 1_000_000),
            cam_position: [0.0; 3],
            world_from_cam: [1.0, 0.0, 0.0, 0.0],
            detections: vec![],
        }
    }

    #[test]
    fn releases_in_capture_order_after_horizon() {
        let mut b = ReorderBuffer::new(0.1);
        b.push(obs(1000, "a", 1)).unwrap();
        b.push(obs(980, "b", 1)).unwrap();
        assert!(b.pop_ready().is_none());
        b.push(obs(1081, "a", 2)).unwrap();
        assert_eq!(b.pop_ready().unwrap().t_capture.ns(), 980_000_000);
        assert!(b.pop_ready().is_none(), "1000 + 100 > 1081");
        b.push(obs(1100, "a", 3)).unwrap();
        assert_eq!(b.pop_ready().unwrap().t_capture.ns(), 1_000_000_000);
        // Older than the last released: too late.
        assert_eq!(b.push(obs(990, "c", 1)), Err(Refused::TooLate));
        assert_eq!(b.too_late(), 1);
        let rest: Vec<i64> = std::iter::from_fn(|| b.pop_any())
            .map(|o| o.t_capture.ns())
            .collect();
        assert_eq!(rest, vec![1_081_000_000, 1_100_000_000]);
    }
}
