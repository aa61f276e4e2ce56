//! Snapshots and recordings at the service's start: the snapshot a fusion center continues
//! from, and the configuration (and snapshot) a recording carries for its replay.

use super::{now_ns, Fusion};
use crate::config::FusionConfig;
use crate::snapshot::{Snapshot, SnapshotWriter};
use anyhow::Context as _;

/// Restores the snapshot at `path`, if there is one that fits; a missing, damaged or foreign
/// snapshot means a fresh start (logged), never a failure to start.
pub(super) fn restore_snapshot(fusion: &mut Fusion, path: &std::path::Path) -> Option<Snapshot> {
    if path.as_os_str().is_empty() {
        return None;
    }
    let snap = match Snapshot::load(path) {
        Ok(Some(s)) => s,
        Ok(None) => {
            tracing::info!(path = %path.display(), "no snapshot yet; starting fresh");
            return None;
        }
        Err(e) => {
            tracing::warn!("{e}; starting fresh");
            return None;
        }
    };
    let age_s = (now_ns() - snap.written_ns) as f64 * 1e-9;
    let has_track = snap.tracker.has_track();
    match fusion.restore(snap.clone()) {
        Ok(()) => {
            tracing::info!(path = %path.display(), age_s, has_track, "restored the snapshot");
            Some(snap)
        }
        Err(e) => {
            tracing::warn!(path = %path.display(), "snapshot not used ({e}); starting fresh");
            None
        }
    }
}

/// The snapshot a recording's fusion center started from ([`run`] keeps it in the
/// configuration record), if any.
pub fn snapshot_from_recording(value: &serde_json::Value) -> anyhow::Result<Option<Snapshot>> {
    value
        .get("restored_snapshot")
        .map(|v| {
            let text = v
                .as_str()
                .context("`restored_snapshot` of the recorded configuration is not a string")?;
            Snapshot::from_hex(text, std::path::Path::new("recorded snapshot"))
                .map_err(anyhow::Error::from)
        })
        .transpose()
}

/// The configuration a recording carries on `/tiltfuse/config`: everything a replay needs to
/// re-run the same logic (see [`config_from_recording`]).
pub fn recorded_config(
    node: &str,
    max_future_s: f64,
    config: &FusionConfig,
) -> anyhow::Result<serde_json::Value> {
    Ok(serde_json::json!({
        "node": node,
        "max_future_s": max_future_s,
        "fusion": serde_json::to_value(config).context("encoding the configuration")?,
    }))
}

/// The fusion configuration and future-time limit recorded by [`recorded_config`].
pub fn config_from_recording(value: &serde_json::Value) -> anyhow::Result<(FusionConfig, f64)> {
    let fusion = value
        .get("fusion")
        .context("the recorded configuration has no `fusion` member")?;
    let config: FusionConfig = serde_json::from_value(fusion.clone())
        .context("the recorded configuration does not parse as this version's fusion.toml")?;
    let max_future_s = value
        .get("max_future_s")
        .and_then(serde_json::Value::as_f64)
        .context("the recorded configuration has no `max_future_s`")?;
    Ok((config, max_future_s))
}

/// Snapshots a writer lost so far: not offered (encoding, thread gone) or not written (disk).
pub(super) fn snapshot_failures(w: &SnapshotWriter) -> u64 {
    w.failed + w.write_failures()
}
