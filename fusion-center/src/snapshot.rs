//! The fusion center's periodic state snapshot: the tracker's estimate and the signing replay
//! guard, written atomically (temporary file, fsync, rename) so that a process killed at any
//! moment leaves either the previous snapshot or the new one, never a torn file.

use crate::filter::TrackerState;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::io::Write as _;
use std::path::{Path, PathBuf};

/// First bytes of a snapshot file.
const MAGIC: &[u8; 8] = b"TFSNAP\0\x02";

/// What a restarted fusion center needs to continue.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Snapshot {
    /// Site of the fusion center that wrote it.
    pub site: String,
    /// Wall time of writing (ns since the Unix epoch).
    pub written_ns: i64,
    /// The tracker.
    pub tracker: TrackerState,
    /// Newest `(seq, capture time)` of each signing camera (the replay guard).
    pub signed_high: BTreeMap<String, (u64, i64)>,
}

/// A snapshot that could not be read or written.
#[derive(Debug, thiserror::Error)]
pub enum SnapshotError {
    /// File system error.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// Not a snapshot of this version, or damaged.
    #[error("{path}: not a tiltfuse snapshot of this version ({reason})")]
    Format {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        reason: String,
    },
}

impl Snapshot {
    /// The file contents.
    pub fn encode(&self) -> Vec<u8> {
        let mut out = MAGIC.to_vec();
        // Plain data of finite size: encoding cannot fail.
        out.extend(postcard::to_allocvec(self).unwrap_or_default());
        out
    }

    /// Decodes file contents (`path` only names the source in errors).
    pub fn decode(bytes: &[u8], path: &Path) -> Result<Self, SnapshotError> {
        let format = |reason: String| SnapshotError::Format {
            path: path.to_path_buf(),
            reason,
        };
        let body = bytes
            .strip_prefix(MAGIC.as_slice())
            .ok_or_else(|| format("bad magic".into()))?;
        let (snap, rest): (Snapshot, _) =
            postcard::take_from_bytes(body).map_err(|e| format(e.to_string()))?;
        if !rest.is_empty() {
            return Err(format(format!("{} trailing bytes", rest.len())));
        }
        Ok(snap)
    }

    /// Reads a snapshot file; `Ok(None)` when there is none.
    pub fn load(path: &Path) -> Result<Option<Self>, SnapshotError> {
        match std::fs::read(path) {
            Ok(bytes) => Self::decode(&bytes, path).map(Some),
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(None),
            Err(source) => Err(SnapshotError::Io {
                path: path.to_path_buf(),
                source,
            }),
        }
    }
}

impl Snapshot {
    /// The file contents as hexadecimal text (the snapshot a recording started from is kept in
    /// its configuration record, so a replay starts from the same state).
    pub fn to_hex(&self) -> String {
        use std::fmt::Write as _;
        let bytes = self.encode();
        let mut out = String::with_capacity(2 * bytes.len());
        for b in bytes {
            let _ = write!(out, "{b:02x}");
        }
        out
    }

    /// Decodes [`Snapshot::to_hex`] text.
    pub fn from_hex(text: &str, what: &Path) -> Result<Self, SnapshotError> {
        let bad = || SnapshotError::Format {
            path: what.to_path_buf(),
            reason: "not hexadecimal".into(),
        };
        if !text.len().is_multiple_of(2) || !text.is_ascii() {
            return Err(bad());
        }
        let bytes = (0..text.len())
            .step_by(2)
            .map(|i| u8::from_str_radix(&text[i..i + 2], 16).map_err(|_| bad()))
            .collect::<Result<Vec<u8>, _>>()?;
        Self::decode(&bytes, what)
    }
}

/// Writes `bytes` to `path` atomically: a temporary file next to it, fsync, rename.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), SnapshotError> {
    let io = |source| SnapshotError::Io {
        path: path.to_path_buf(),
        source,
    };
    let mut tmp = path.as_os_str().to_owned();
    tmp.push(format!(".tmp-{}", std::process::id()));
    let tmp = PathBuf::from(tmp);
    let mut f = std::fs::File::create(&tmp).map_err(io)?;
    f.write_all(bytes).map_err(io)?;
    f.sync_all().map_err(io)?;
    drop(f);
    std::fs::rename(&tmp, path).map_err(io)?;
    Ok(())
}

/// Writes snapshots on a thread of its own, so the filter loop never waits for the disk; a
/// snapshot offered while the previous one is still being written is skipped (the next one
/// supersedes it).
pub struct SnapshotWriter {
    tx: Option<std::sync::mpsc::SyncSender<Vec<u8>>>,
    thread: Option<std::thread::JoinHandle<()>>,
    /// Snapshots skipped because the writer was busy.
    pub skipped: u64,
}

impl SnapshotWriter {
    /// A writer to `path`.
    pub fn start(path: PathBuf) -> Self {
        let (tx, rx) = std::sync::mpsc::sync_channel::<Vec<u8>>(1);
        let thread = std::thread::Builder::new()
            .name("snapshot".into())
            .spawn(move || {
                let mut failures = 0u64;
                for bytes in rx {
                    if let Err(e) = write_atomic(&path, &bytes) {
                        failures += 1;
                        if failures <= 3 || failures.is_power_of_two() {
                            tracing::error!(count = failures, "writing the snapshot: {e}");
                        }
                    }
                }
            })
            .ok();
        Self {
            tx: Some(tx),
            thread,
            skipped: 0,
        }
    }

    /// Offers a snapshot.
    pub fn offer(&mut self, snap: &Snapshot) {
        if let Some(tx) = &self.tx {
            if tx.try_send(snap.encode()).is_err() {
                self.skipped += 1;
            }
        }
    }

    /// Writes `snap` and waits until it is on disk (at shutdown).
    pub fn finish(mut self, snap: &Snapshot) {
        if let Some(tx) = self.tx.take() {
            let _ = tx.send(snap.encode());
        }
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::FilterConfig;
    use crate::Tracker;

    fn snapshot() -> Snapshot {
        Snapshot {
            site: "s".into(),
            written_ns: 5,
            tracker: Tracker::new(FilterConfig::default()).unwrap().to_state(),
            signed_high: BTreeMap::from([("cam1".to_string(), (7, 9))]),
        }
    }

    #[test]
    fn round_trips_and_refuses_damage() {
        let s = snapshot();
        let bytes = s.encode();
        let p = Path::new("x");
        assert_eq!(Snapshot::decode(&bytes, p).unwrap(), s);
        for cut in [0, 4, 8, bytes.len() / 2, bytes.len() - 1] {
            assert!(Snapshot::decode(&bytes[..cut], p).is_err(), "cut {cut}");
        }
        let mut longer = bytes.clone();
        longer.push(0);
        assert!(Snapshot::decode(&longer, p).is_err());
        let mut other_version = bytes;
        other_version[7] = 1;
        assert!(Snapshot::decode(&other_version, p).is_err());
        assert_eq!(Snapshot::from_hex(&s.to_hex(), p).unwrap(), s);
        assert!(Snapshot::from_hex("0g", p).is_err());
    }

    #[test]
    fn written_atomically_and_missing_is_none() {
        let dir = std::env::temp_dir().join(format!("tf-snap-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("fusion.snapshot");
        assert!(Snapshot::load(&path).unwrap().is_none());
        let s = snapshot();
        let mut w = SnapshotWriter::start(path.clone());
        w.offer(&s);
        w.finish(&s);
        assert_eq!(Snapshot::load(&path).unwrap(), Some(s));
        // No temporary file left behind.
        assert_eq!(std::fs::read_dir(&dir).unwrap().count(), 1);
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
