//! Publishing and recording from the service's threads: a value on its Zenoh topics (wire and
//! JSON), an item to the recorder and the live view.

use crate::live::LiveView;
use crate::recorder_thread::{Item, RecorderThread};

/// Published values that could not be encoded (counted, logged; none is sent truncated).
#[derive(Debug, Default)]
pub(super) struct EncodeFailures {
    pub(super) count: u64,
}

impl EncodeFailures {
    pub(super) fn note(&mut self, what: &str, e: &dyn std::fmt::Display) {
        self.count += 1;
        if self.count <= 10 || self.count.is_power_of_two() {
            tracing::error!(count = self.count, "{what} not published: {e}");
        }
    }
}

/// Publishes `value` in its wire encoding on `wire` and, with `--json`, as JSON on `json`. A
/// value that cannot be encoded is counted and logged (nothing truncated is sent); a failed
/// put stops the service. The puts never wait for the network (`CongestionControl::Drop`).
pub(super) fn publish<T: serde::Serialize>(
    what: &str,
    value: &T,
    wire: &zenoh::pubsub::Publisher<'_>,
    json: Option<&zenoh::pubsub::Publisher<'_>>,
    failures: &mut EncodeFailures,
) -> anyhow::Result<()> {
    use zenoh::Wait;
    match protocol::wire::encode(value) {
        Ok(bytes) => wire
            .put(bytes)
            .wait()
            .map_err(|e| anyhow::anyhow!("publishing the {what}: {e}"))?,
        Err(e) => failures.note(what, &e),
    }
    if let Some(json) = json {
        match serde_json::to_vec(value) {
            Ok(bytes) => json
                .put(bytes)
                .wait()
                .map_err(|e| anyhow::anyhow!("publishing the JSON {what}: {e}"))?,
            Err(e) => failures.note(what, &e),
        }
    }
    Ok(())
}

/// Hands an item to the recorder (lossless: blocks while its queue is full) and, when a
/// Foxglove client is subscribed to `topic`, to the live view (never blocks). The item is made
/// only when one of them takes it.
pub(super) fn emit(
    recorder: Option<&RecorderThread>,
    live: Option<&LiveView>,
    topic: &str,
    item: impl FnOnce() -> Item,
) -> Result<(), crate::record::RecordError> {
    match (recorder, live.filter(|l| l.wants(topic))) {
        (None, None) => Ok(()),
        (None, Some(l)) => {
            l.offer(item());
            Ok(())
        }
        (Some(r), None) => r.send(item()),
        (Some(r), Some(l)) => {
            let item = item();
            l.offer(item.clone());
            r.send(item)
        }
    }
}
