//! Bounded reordering of observations by capture time.
//!
//! Observations are held until the newest capture time seen is `horizon` past them, then
//! released in capture order. One arriving after a later one was already released is too late:
//! it is dropped and counted, never silently lost. The same `(capture time, camera, seq)` again
//! (a repeated delivery) is a duplicate, dropped and counted as the live service's
//! [`History`](crate::history::History) does: keys are remembered back to the horizon before the
//! newest capture time; an older repeat is too late.

use protocol::{CameraId, Observation};
use std::collections::{BTreeMap, BTreeSet};

type Key = (i64, CameraId, u64);

fn key(o: &Observation) -> Key {
    (o.t_capture.ns(), o.camera.clone(), o.seq.0)
}

/// The reorder buffer: `push` in arrival order, `pop_ready` in capture order.
#[derive(Debug, Clone)]
pub struct ReorderBuffer {
    horizon_ns: i64,
    pending: BTreeMap<Key, Observation>,
    /// Keys accepted within the horizon before `newest_ns` (released ones included).
    recent: BTreeSet<Key>,
    newest_ns: Option<i64>,
    last_released: Option<Key>,
    too_late: u64,
    duplicates: u64,
}

/// Why `push` refused an observation.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Refused {
    /// Older than an observation already released.
    TooLate,
    /// The same `(capture time, camera, seq)` was accepted before.
    Duplicate,
}

impl ReorderBuffer {
    /// A buffer holding observations for `horizon_s` seconds of capture time.
    pub fn new(horizon_s: f64) -> Self {
        Self {
            horizon_ns: (horizon_s.max(0.0) * 1e9).min(i64::MAX as f64 / 4.0) as i64,
            pending: BTreeMap::new(),
            recent: BTreeSet::new(),
            newest_ns: None,
            last_released: None,
            too_late: 0,
            duplicates: 0,
        }
    }

    /// Feeds observations given in arrival order through the buffer and hands each on to `f`
    /// in capture order, draining it at the end: the offline replays' one loop. Too-late and
    /// repeated ones are counted by the buffer and dropped.
    pub fn replay_in_capture_order<'a>(
        &mut self,
        observations: impl IntoIterator<Item = &'a Observation>,
        mut f: impl FnMut(Observation),
    ) {
        for obs in observations {
            // A too-late or duplicate observation is counted by the buffer.
            let _ = self.push(obs.clone());
            while let Some(ready) = self.pop_ready() {
                f(ready);
            }
        }
        while let Some(ready) = self.pop_any() {
            f(ready);
        }
    }

    /// Adds an observation; a repeated one is refused as a duplicate (within the horizon) or
    /// as too late.
    pub fn push(&mut self, obs: Observation) -> Result<(), Refused> {
        let k = key(&obs);
        if self.recent.contains(&k) || self.pending.contains_key(&k) {
            self.duplicates += 1;
            return Err(Refused::Duplicate);
        }
        if self.last_released.as_ref().is_some_and(|lr| &k <= lr) {
            self.too_late += 1;
            return Err(Refused::TooLate);
        }
        let newest = self.newest_ns.map_or(k.0, |n| n.max(k.0));
        self.newest_ns = Some(newest);
        let cutoff = newest.saturating_sub(self.horizon_ns);
        while self.recent.first().is_some_and(|f| f.0 < cutoff) {
            self.recent.pop_first();
        }
        if k.0 >= cutoff {
            self.recent.insert(k.clone());
        }
        self.pending.insert(k, obs);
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

    /// Observations dropped as duplicates so far.
    pub fn duplicates(&self) -> u64 {
        self.duplicates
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

    #[test]
    fn repeats_within_the_horizon_are_duplicates_older_ones_too_late() {
        let mut b = ReorderBuffer::new(0.1);
        b.push(obs(1000, "a", 1)).unwrap();
        assert_eq!(b.push(obs(1000, "a", 1)), Err(Refused::Duplicate), "held");
        // Another capture time under the same seq is another frame (as in the history).
        b.push(obs(1001, "a", 1)).unwrap();
        b.push(obs(1100, "a", 2)).unwrap();
        assert_eq!(b.pop_ready().unwrap().t_capture.ns(), 1_000_000_000);
        // Released, but exactly at the horizon: still remembered, like the live history.
        assert_eq!(
            b.push(obs(1000, "a", 1)),
            Err(Refused::Duplicate),
            "released"
        );
        b.push(obs(1102, "a", 3)).unwrap();
        while b.pop_ready().is_some() {}
        assert_eq!(
            b.push(obs(1000, "a", 1)),
            Err(Refused::TooLate),
            "forgotten"
        );
        assert_eq!((b.duplicates(), b.too_late()), (2, 1));
        assert!(b.recent.len() <= 3, "{:?}", b.recent);
    }
}
