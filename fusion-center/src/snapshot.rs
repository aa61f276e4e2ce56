//! The fusion center's periodic state snapshot: the tracker's estimate, the multi-target
//! tracker's tracks and the signing replay guard, written atomically (temporary file, fsync, rename) so that a process killed at any
//! moment leaves either the previous snapshot or the new one, never a torn file.

use crate::estimator::EstimatorState;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::io::Write as _;
use std::path::{Path, PathBuf};

/// First bytes of a snapshot file.
const MAGIC: &[u8; 8] = b"TFSNAP\0\x06";

/// What a restarted fusion center needs to continue.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Snapshot {
    /// Site of the fusion center that wrote it.
    pub site: String,
    /// Wall time of writing (ns since the Unix epoch).
    pub written_ns: i64,
    /// The tracker (the single filter or the IMM bank).
    pub tracker: EstimatorState,
    /// Newest `(seq, capture time)` of each signing camera (the replay guard).
    pub signed_high: BTreeMap<String, (u64, i64)>,
    /// The multi-target tracker's tracks, when it runs (`[multi] enabled`; format 5).
    pub multi: Option<crate::multi::MultiTrackerState>,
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
    /// The snapshot could not be encoded (a value postcard cannot represent).
    #[error("encoding the snapshot: {0}")]
    Encode(postcard::Error),
    /// The writer thread stopped (panicked) before the last snapshot was written.
    #[error("{path}: the snapshot writer thread stopped")]
    WriterStopped {
        /// The snapshot file.
        path: PathBuf,
    },
    /// The writer thread could not be started.
    #[error("starting the snapshot writer thread for {path}: {source}")]
    Thread {
        /// The snapshot file.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
}

impl Snapshot {
    /// The file contents. An encoding failure is an error, never an empty body.
    pub fn encode(&self) -> Result<Vec<u8>, SnapshotError> {
        postcard::to_extend(self, MAGIC.to_vec()).map_err(SnapshotError::Encode)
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
    pub fn to_hex(&self) -> Result<String, SnapshotError> {
        Ok(protocol::hex::encode(&self.encode()?))
    }

    /// Decodes [`Snapshot::to_hex`] text (the strict codec of [`protocol::hex`]).
    pub fn from_hex(text: &str, what: &Path) -> Result<Self, SnapshotError> {
        let bytes = protocol::hex::decode(text).map_err(|e| SnapshotError::Format {
            path: what.to_path_buf(),
            reason: format!("not hexadecimal: {e}"),
        })?;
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
    path: PathBuf,
    tx: Option<std::sync::mpsc::SyncSender<Vec<u8>>>,
    /// The writer thread; it ends with the error of its last write, if that one failed.
    thread: Option<std::thread::JoinHandle<Option<SnapshotError>>>,
    /// Writes that failed on the disk (shared with the thread; see [`SnapshotWriter::write_failures`]).
    write_failures: std::sync::Arc<std::sync::atomic::AtomicU64>,
    /// Snapshots skipped because the writer was busy.
    pub skipped: u64,
    /// Snapshots lost because they could not be encoded or the writer thread had stopped
    /// (each one logged, see [`SnapshotWriter::offer`]).
    pub failed: u64,
}

impl SnapshotWriter {
    /// A writer to `path`; a thread that cannot be started is an error here, at start, not a
    /// writer that silently never writes.
    pub fn start(path: PathBuf) -> Result<Self, SnapshotError> {
        Self::start_with(path, std::thread::Builder::new())
    }

    /// [`SnapshotWriter::start`] with the thread built by `builder` (its name is set here).
    pub fn start_with(path: PathBuf, builder: std::thread::Builder) -> Result<Self, SnapshotError> {
        let (tx, rx) = std::sync::mpsc::sync_channel::<Vec<u8>>(1);
        let file = path.clone();
        let write_failures = std::sync::Arc::new(std::sync::atomic::AtomicU64::new(0));
        let counter = write_failures.clone();
        let thread = builder
            .name("snapshot".into())
            .spawn(move || {
                let mut last = None;
                for bytes in rx {
                    last = write_atomic(&file, &bytes).err();
                    if let Some(e) = &last {
                        let failures =
                            counter.fetch_add(1, std::sync::atomic::Ordering::Relaxed) + 1;
                        if failures <= 3 || failures.is_power_of_two() {
                            tracing::error!(count = failures, "writing the snapshot: {e}");
                        }
                    }
                }
                last
            })
            .map_err(|source| SnapshotError::Thread {
                path: path.clone(),
                source,
            })?;
        Ok(Self {
            path,
            tx: Some(tx),
            thread: Some(thread),
            write_failures,
            skipped: 0,
            failed: 0,
        })
    }

    /// Snapshots the writer thread failed to put on disk so far (each logged; the status
    /// carries the count).
    pub fn write_failures(&self) -> u64 {
        self.write_failures
            .load(std::sync::atomic::Ordering::Relaxed)
    }

    /// Offers a snapshot: skipped (counted in `skipped`) while the previous one is still being
    /// written; one that cannot be encoded, or finds the writer thread gone, is logged and
    /// counted in `failed`.
    pub fn offer(&mut self, snap: &Snapshot) {
        let Some(tx) = &self.tx else {
            return;
        };
        let failure = match snap.encode() {
            Ok(bytes) => match tx.try_send(bytes) {
                Ok(()) => return,
                Err(std::sync::mpsc::TrySendError::Full(_)) => {
                    self.skipped += 1;
                    return;
                }
                Err(std::sync::mpsc::TrySendError::Disconnected(_)) => {
                    "the snapshot writer thread has stopped".to_string()
                }
            },
            Err(e) => e.to_string(),
        };
        self.failed += 1;
        if self.failed <= 3 || self.failed.is_power_of_two() {
            tracing::error!(count = self.failed, "snapshot not written: {failure}");
        }
    }

    /// Writes `snap` and waits until it is on disk (at shutdown). Fails when it cannot be
    /// encoded, cannot be written (the disk's error), or the writer thread stopped (panicked)
    /// before writing it.
    pub fn finish(mut self, snap: &Snapshot) -> Result<(), SnapshotError> {
        let stopped = || SnapshotError::WriterStopped {
            path: self.path.clone(),
        };
        let sent = snap.encode().and_then(|bytes| match self.tx.take() {
            Some(tx) => tx.send(bytes).map_err(|_| stopped()),
            None => Ok(()),
        });
        self.tx = None; // ends the thread's loop
        let joined = self.thread.take().map(std::thread::JoinHandle::join);
        sent?;
        match joined {
            None | Some(Ok(None)) => Ok(()),
            // The final snapshot was the last one sent: its write failed.
            Some(Ok(Some(last_write))) => Err(last_write),
            Some(Err(_)) => Err(stopped()),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::FilterConfig;
    use crate::Estimator;

    fn snapshot() -> Snapshot {
        Snapshot {
            site: "s".into(),
            written_ns: 5,
            tracker: Estimator::new(FilterConfig::default()).unwrap().to_state(),
            signed_high: BTreeMap::from([("cam1".to_string(), (7, 9))]),
            multi: None,
        }
    }

    #[test]
    fn round_trips_and_refuses_damage() {
        let s = snapshot();
        let bytes = s.encode().unwrap();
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
        assert_eq!(Snapshot::from_hex(&s.to_hex().unwrap(), p).unwrap(), s);
        assert!(Snapshot::from_hex("0g", p).is_err());
    }

    /// Issue 13: a writer thread that cannot start is an error at start (it was a writer that
    /// counted every snapshot as "skipped while the disk was busy" and never wrote).
    #[test]
    fn a_writer_that_cannot_start_is_an_error() {
        // No address space holds a 4 EiB stack: the spawn fails.
        let builder = std::thread::Builder::new().stack_size(1 << 62);
        let err = SnapshotWriter::start_with(PathBuf::from("/nonexistent/x.snapshot"), builder)
            .err()
            .map(|e| e.to_string());
        assert!(
            err.as_deref()
                .is_some_and(|e| e.contains("starting the snapshot writer thread")),
            "{err:?}"
        );
    }

    #[test]
    fn failed_writes_are_counted_and_the_final_one_is_an_error() {
        let dir = std::env::temp_dir().join(format!("tf-snap-fail-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let file = dir.join("a-file");
        std::fs::write(&file, b"").unwrap();
        // A snapshot path under a regular file cannot be written.
        let s = snapshot();
        let mut w = SnapshotWriter::start(file.join("fusion.snapshot")).unwrap();
        w.offer(&s);
        let deadline = std::time::Instant::now() + std::time::Duration::from_secs(10);
        while w.write_failures() == 0 && std::time::Instant::now() < deadline {
            std::thread::sleep(std::time::Duration::from_millis(10));
        }
        assert_eq!(w.write_failures(), 1, "the failed write is counted");
        let err = w.finish(&s).unwrap_err().to_string();
        assert!(err.contains("fusion.snapshot"), "{err}");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn written_atomically_and_missing_is_none() {
        let dir = std::env::temp_dir().join(format!("tf-snap-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("fusion.snapshot");
        assert!(Snapshot::load(&path).unwrap().is_none());
        let s = snapshot();
        let mut w = SnapshotWriter::start(path.clone()).unwrap();
        w.offer(&s);
        w.finish(&s).unwrap();
        assert_eq!(Snapshot::load(&path).unwrap(), Some(s));
        // No temporary file left behind.
        assert_eq!(std::fs::read_dir(&dir).unwrap().count(), 1);
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
