//! A one-slot cache of the last camera block's sigma-point statistics, so that the multi-target
//! tracker's gate pass ([`Tracker::gate_costs`]) and its update of the same track with one of
//! the same frame's detections compute them once. An entry is used only when everything the
//! statistics depend on is bitwise the same: the camera and its block size, the frame's pose
//! and tilt context, and the whole state and covariance. The statistics are deterministic, so
//! a hit gives exactly what a recomputation would.

use super::*;
use std::any::Any;

/// What the block statistics of one camera frame depend on besides the state.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct BlockKey {
    pub camera: usize,
    pub block_len: usize,
    pub with_tilt: bool,
    pub pitch_abs: bool,
    /// Bit patterns: pitch-magnitude σ, camera position, `world_from_cam`.
    pub bits: [u64; 8],
}

impl BlockKey {
    pub(super) fn new(
        camera: usize,
        block_len: usize,
        obs: &Observation,
        with_tilt: bool,
        pitch_abs: bool,
        pitch_abs_sigma: f64,
    ) -> Self {
        let p = obs.cam_position;
        let q = obs.world_from_cam;
        let bits = [pitch_abs_sigma, p[0], p[1], p[2], q[0], q[1], q[2], q[3]].map(f64::to_bits);
        Self {
            camera,
            block_len,
            with_tilt,
            pitch_abs,
            bits,
        }
    }
}

struct Entry {
    key: BlockKey,
    x: DVector<f64>,
    p: DMatrix<f64>,
    /// A `BlockStats<NS>`; its allocation and the state copies stay for the next `put`.
    stats: Box<dyn Any + Send + Sync>,
    /// Whether `stats` is still to be taken (an update takes it once).
    fresh: bool,
}

/// The cache slot of a [`Tracker`]. A clone starts empty (a checkpoint needs no cache).
#[derive(Default)]
pub(super) struct BlockCache(Option<Entry>, u64);

impl Clone for BlockCache {
    fn clone(&self) -> Self {
        Self(None, 0)
    }
}

impl std::fmt::Debug for BlockCache {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(if self.0.as_ref().is_some_and(|e| e.fresh) {
            "BlockCache(1)"
        } else {
            "BlockCache(0)"
        })
    }
}

impl Tracker {
    /// Updates that took the gate pass's block statistics instead of computing them.
    #[cfg(test)]
    pub(crate) fn block_cache_hits(&self) -> u64 {
        self.block_cache.1
    }
}

impl BlockCache {
    /// Keeps `stats`, computed for `key` at state `(x, p)`, in the previous entry's buffers
    /// where their sizes fit (the multi-target gate pass keeps one per track and frame).
    pub(super) fn put<const NS: usize>(
        &mut self,
        key: BlockKey,
        x: &DVector<f64>,
        p: &DMatrix<f64>,
        stats: crate::update::BlockStats<NS>,
    ) {
        if let Some(e) = &mut self.0 {
            let kept = e.stats.downcast_mut::<crate::update::BlockStats<NS>>();
            if let (Some(kept), true) = (kept, e.x.len() == x.len() && e.p.shape() == p.shape()) {
                *kept = stats;
                e.key = key;
                e.x.copy_from(x);
                e.p.copy_from(p);
                e.fresh = true;
                return;
            }
        }
        self.0 = Some(Entry {
            key,
            x: x.clone(),
            p: p.clone(),
            stats: Box::new(stats),
            fresh: true,
        });
    }

    /// The statistics kept for `key` at exactly state `(x, p)`, taken from the slot (once);
    /// `None` otherwise, and the slot holds nothing to take until the next `put`.
    pub(super) fn take<const NS: usize>(
        &mut self,
        key: &BlockKey,
        x: &DVector<f64>,
        p: &DMatrix<f64>,
    ) -> Option<crate::update::BlockStats<NS>> {
        let e = self.0.as_mut()?;
        if !std::mem::take(&mut e.fresh) {
            return None;
        }
        let same = |a: &[f64], b: &[f64]| {
            a.len() == b.len() && a.iter().zip(b).all(|(u, v)| u.to_bits() == v.to_bits())
        };
        if e.key != *key
            || !same(e.x.as_slice(), x.as_slice())
            || !same(e.p.as_slice(), p.as_slice())
        {
            return None;
        }
        let stats = *e.stats.downcast_ref::<crate::update::BlockStats<NS>>()?;
        self.1 += 1;
        Some(stats)
    }
}
