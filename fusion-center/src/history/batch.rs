//! Several arrivals at once ([`History::push_all`]): one replay for a burst of late
//! observations instead of one per observation. A service that coalesces its output (the
//! multi-target tracker's list, [`crate::service`]) hands each burst over in one call.

use super::*;

impl<T: Rewindable> History<T> {
    /// Offers several observations (in arrival order) with at most one replay. Each is judged
    /// as [`History::push`] would judge it (duplicate, too late, appended, inserted into the
    /// past; counted the same way), and the tracker, the window and every estimate end
    /// exactly where pushing them one by one ends; but the observations after the oldest
    /// insertion are re-applied once, not once per late arrival (one roll-back is counted per
    /// replay). Returns the observations re-applied.
    pub fn push_all(&mut self, batch: impl IntoIterator<Item = Observation>) -> usize {
        // Whether one went into the past: the timeline is re-applied from the last checkpoint
        // before the oldest such insertion.
        let mut inserted = false;
        for obs in batch {
            let k = key(&obs);
            let Some(newest) = self.newest().cloned() else {
                self.push(obs);
                continue;
            };
            if !inserted && k > newest {
                self.push(obs);
                continue;
            }
            if k == newest {
                self.counters.duplicates += 1;
                continue;
            }
            if k > newest {
                // Behind a pending insertion: applied by the replay.
                self.entries.push_back(Entry::unapplied(k, obs));
                continue;
            }
            if k.0 < newest.0.saturating_sub(self.horizon_ns) {
                self.counters.too_late += 1;
                continue;
            }
            let pos = match self.entries.binary_search_by(|e| e.key.cmp(&k)) {
                Ok(_) => {
                    self.counters.duplicates += 1;
                    continue;
                }
                Err(pos) => pos,
            };
            let abs = self.base + pos as u64;
            let Some(ci) = self.checkpoints.iter().rposition(|(i, _)| *i <= abs) else {
                self.counters.too_late += 1;
                continue;
            };
            self.checkpoints.truncate(ci + 1);
            self.entries.insert(pos, Entry::unapplied(k, obs));
            inserted = true;
        }
        if !inserted {
            return 0;
        }
        // Every checkpoint after the oldest insertion was dropped: the last one is where the
        // replay starts (pruning never drops it, see `prune`).
        self.replay_from_last_checkpoint(None).0
    }
}
