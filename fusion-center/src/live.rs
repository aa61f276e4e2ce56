//! The live view in Foxglove: `fusion-center run --foxglove ADDR:PORT` serves the recording's
//! JSON channels ([`live_channels`]: observations, refused samples, track, multi-target track
//! list, status, gate decisions, the `foxglove.SceneUpdate` scenes and the configuration) over the Foxglove
//! WebSocket protocol (subprotocol `foxglove.sdk.v1`, see [`SUBPROTOCOL`]) with the `foxglove`
//! crate. Topics, schemas and messages are the recording's own ([`crate::record::view`]), so a
//! live connection and a recording opened in Foxglove look the same.
//!
//! The filter is never held up by a viewer. The service loop hands items to [`LiveView::offer`],
//! which only queues them (`try_send` on a bounded queue of [`QUEUE`] items): a full queue drops
//! the item and counts it ([`LiveView::dropped`], logged). Before building an item the loop asks
//! [`LiveView::wants`] whether any client subscribed to its topic (one atomic load), so with no
//! client connected the live view costs nothing but that check. A thread of its own encodes the
//! JSON and logs it to the server, whose per-client queues ([`BACKLOG`] messages) drop the oldest
//! message when a client reads too slowly; the socket work runs on the `foxglove` crate's own
//! tokio runtime.
//!
//! The configuration is sent once at start and again to every client when it subscribes to
//! [`TOPIC_CONFIG`], since it is never repeated.

use crate::record::{view, JsonChannel, TOPIC_CONFIG, TOPIC_IMPAIRMENT};
use crate::recorder_thread::Item;
use anyhow::Context as _;
use foxglove::websocket::{ChannelView, Client, ServerListener};
use foxglove::{Context, PartialMetadata, RawChannel, Schema, WebSocketServer};
use std::net::SocketAddr;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc::{sync_channel, Receiver, SyncSender, TrySendError};
use std::sync::Arc;
use std::thread::JoinHandle;

/// Items queued between the service loop and the live thread; more are dropped and counted.
pub const QUEUE: usize = 4096;
/// Messages the server queues for each client; a slower client loses the oldest.
pub const BACKLOG: usize = 1024;
/// The WebSocket subprotocol a client asks for: the Foxglove WebSocket protocol v1 under its
/// current name. The server (the `foxglove` crate) also speaks `foxglove.sdk.v1.1`, which
/// refers to schemas by id; it does not accept the protocol's old name,
/// `foxglove.websocket.v1` (the same messages), so clients that offer only that one (older
/// Foxglove Studio, Lichtblick before its 2025-12 release, ws-protocol libraries) are refused
/// with HTTP 400.
pub const SUBPROTOCOL: &str = "foxglove.sdk.v1";

/// The channels the live view serves: every JSON channel of a fusion-center recording (the
/// harness-only impairment channel left out), in the recording's order.
pub fn live_channels() -> Vec<JsonChannel> {
    view::json_channels()
        .into_iter()
        .filter(|c| c.topic != TOPIC_IMPAIRMENT)
        .collect()
}

/// What the live view did, at the end.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct LiveSummary {
    /// Messages handed to the server (each goes to every client subscribed to its topic).
    pub sent: u64,
    /// Items dropped because the live thread was behind (the queue was full).
    pub dropped: u64,
    /// Items that could not be encoded as JSON.
    pub encode_failures: u64,
}

/// One served channel.
struct Served {
    topic: &'static str,
    channel: Arc<RawChannel>,
}

/// Declares every [`live_channels`] channel in `ctx`.
fn declare_channels(ctx: &Arc<Context>) -> anyhow::Result<Vec<Served>> {
    let mut served = Vec::new();
    for c in live_channels() {
        let channel = ctx
            .channel_builder(c.topic)
            .message_encoding(view::MESSAGE_ENCODING)
            .schema(Schema::new(
                c.schema_name,
                view::SCHEMA_ENCODING,
                c.schema.to_string().into_bytes(),
            ))
            .build_raw()
            .with_context(|| format!("declaring the live channel {}", c.topic))?;
        served.push(Served {
            topic: c.topic,
            channel,
        });
    }
    Ok(served)
}

/// Sends the configuration to each client that subscribes to its channel.
struct ConfigOnSubscribe {
    channel: Arc<RawChannel>,
    message: Vec<u8>,
    log_time_ns: u64,
}

impl ServerListener for ConfigOnSubscribe {
    fn on_subscribe(&self, client: Client, channel: ChannelView) {
        if channel.id() == self.channel.id() {
            self.channel.log_with_meta_to_sink(
                &self.message,
                PartialMetadata::with_log_time(self.log_time_ns),
                client.sink_id(),
            );
        }
    }
}

/// The running live view: the WebSocket server and the thread that feeds it.
pub struct LiveView {
    tx: Option<SyncSender<Item>>,
    served: Arc<Vec<Served>>,
    dropped: Arc<AtomicU64>,
    thread: Option<JoinHandle<LiveSummary>>,
    server: Option<foxglove::WebSocketServerHandle>,
    /// The channels' context: the server holds it weakly only, and advertises nothing
    /// without it.
    _context: Arc<Context>,
    addr: SocketAddr,
}

impl std::fmt::Debug for LiveView {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("LiveView")
            .field("addr", &self.addr)
            .finish_non_exhaustive()
    }
}

impl LiveView {
    /// Starts the server on `addr` (port 0: any free port; see [`LiveView::local_addr`]) and
    /// its feeding thread. `config` is the resolved configuration, as recorded. Fails at once
    /// when the address cannot be bound (in use, not local).
    pub fn start(
        addr: SocketAddr,
        name: &str,
        config: &serde_json::Value,
        log_time_ns: u64,
        runtime: Option<&tokio::runtime::Handle>,
    ) -> anyhow::Result<Self> {
        let ctx = Context::new();
        let served = declare_channels(&ctx)?;
        let config_channel = served
            .iter()
            .find(|s| s.topic == TOPIC_CONFIG)
            .map(|s| s.channel.clone())
            .context("the live view has no configuration channel")?;
        let listener = ConfigOnSubscribe {
            channel: config_channel,
            message: view::config_json(config).context("encoding the configuration")?,
            log_time_ns,
        };
        // `TcpListener::bind` wants an IPv6 host in brackets.
        let host = match addr {
            SocketAddr::V4(a) => a.ip().to_string(),
            SocketAddr::V6(a) => format!("[{}]", a.ip()),
        };
        let mut server = WebSocketServer::new();
        if let Some(handle) = runtime {
            server = server.tokio_runtime(handle);
        }
        let server = server
            .name(name)
            .bind(host, addr.port())
            .context(&ctx)
            .listener(Arc::new(listener))
            .message_backlog_size(BACKLOG)
            .start_blocking()
            .map_err(|e| anyhow::anyhow!("serving the Foxglove live view on {addr}: {e}"))?;
        let bound = SocketAddr::new(addr.ip(), server.port());
        let served = Arc::new(served);
        let dropped = Arc::new(AtomicU64::new(0));
        let (tx, rx) = sync_channel::<Item>(QUEUE);
        let thread = {
            let (served, dropped) = (served.clone(), dropped.clone());
            std::thread::Builder::new()
                .name("foxglove-live".into())
                .spawn(move || feed(rx, &served, &dropped))
                .context("starting the live view thread")?
        };
        tracing::info!(
            "live view: open ws://{bound} in Foxglove (Open connection → Foxglove WebSocket)"
        );
        Ok(Self {
            tx: Some(tx),
            served,
            dropped,
            thread: Some(thread),
            server: Some(server),
            _context: ctx,
            addr: bound,
        })
    }

    /// The address the server listens on.
    pub fn local_addr(&self) -> SocketAddr {
        self.addr
    }

    /// Whether a client is subscribed to `topic` (one atomic load per channel looked at): ask
    /// before building an item, so that nothing is copied for nobody.
    pub fn wants(&self, topic: &str) -> bool {
        self.served
            .iter()
            .find(|s| s.topic == topic)
            .is_some_and(|s| s.channel.has_sinks())
    }

    /// Queues an item for the clients; never blocks. A full queue drops it (counted).
    /// [`Item::Observation`], [`Item::Config`] and [`Item::Flush`] are ignored.
    pub fn offer(&self, item: Item) {
        if matches!(item, Item::Observation(..) | Item::Config(..) | Item::Flush) {
            return;
        }
        if let Some(tx) = &self.tx {
            if let Err(TrySendError::Full(_) | TrySendError::Disconnected(_)) = tx.try_send(item) {
                self.dropped.fetch_add(1, Ordering::Relaxed);
            }
        }
    }

    /// Items dropped so far because the live thread was behind.
    pub fn dropped(&self) -> u64 {
        self.dropped.load(Ordering::Relaxed)
    }

    /// Clients connected now.
    pub fn clients(&self) -> usize {
        self.server.as_ref().map_or(0, |s| s.client_count())
    }

    /// Sends what is queued, stops the server and says what the live view did.
    pub fn finish(mut self) -> LiveSummary {
        self.tx = None;
        let mut summary = match self.thread.take().map(JoinHandle::join) {
            Some(Ok(s)) => s,
            _ => LiveSummary::default(),
        };
        summary.dropped = self.dropped();
        if let Some(server) = self.server.take() {
            server.stop().wait_blocking();
        }
        summary
    }
}

impl Drop for LiveView {
    fn drop(&mut self) {
        self.tx = None;
        if let Some(server) = self.server.take() {
            server.stop().detach_all();
        }
    }
}

/// The live thread: encodes each item as the recorder does and logs it on its channel.
fn feed(rx: Receiver<Item>, served: &[Served], dropped: &AtomicU64) -> LiveSummary {
    let mut summary = LiveSummary::default();
    let mut dropped_logged = 0u64;
    let channel = |topic: &str| served.iter().find(|s| s.topic == topic).map(|s| &s.channel);
    for item in rx {
        let encoded = match &item {
            Item::Accepted(t, obs) => {
                Some((*t, crate::record::TOPIC_OBS, view::observation_json(obs)))
            }
            Item::Rejected(t, r) => Some((
                *t,
                crate::record::TOPIC_OBS_REJECTED,
                view::rejected_json(r),
            )),
            Item::Track(t, track) => {
                Some((*t, crate::record::TOPIC_TRACK, view::track_json(track)))
            }
            Item::Status(t, v) => Some((*t, crate::record::TOPIC_STATUS, view::status_json(v))),
            Item::Gate(t, g) => Some((*t, crate::record::TOPIC_GATE, view::gate_json(g))),
            Item::Scene(t, target, pred, cams) => Some((
                *t,
                crate::record::TOPIC_SCENE,
                view::scene_json(*t, *target, *pred, cams),
            )),
            Item::Tracks(t, list) => {
                Some((*t, crate::record::TOPIC_TRACKS, view::tracks_json(list)))
            }
            Item::TrackScene(t, list) => Some((
                *t,
                crate::record::TOPIC_TRACK_SCENE,
                view::track_scene_json(*t, list),
            )),
            Item::Observation(..) | Item::Config(..) | Item::Flush => None,
        };
        if let Some((t, topic, data)) = encoded {
            match (channel(topic), data) {
                (Some(c), Ok(bytes)) => {
                    c.log_with_meta(&bytes, PartialMetadata::with_log_time(t));
                    summary.sent += 1;
                }
                (_, Err(e)) => {
                    summary.encode_failures += 1;
                    if summary.encode_failures <= 10 {
                        tracing::warn!("live view: {topic} not sent: {e}");
                    }
                }
                (None, Ok(_)) => {}
            }
        }
        let d = dropped.load(Ordering::Relaxed);
        if d > dropped_logged && (dropped_logged == 0 || d >= 2 * dropped_logged) {
            dropped_logged = d;
            tracing::warn!(
                dropped = d,
                "live view behind: messages for Foxglove clients dropped (the filter is not held up)"
            );
        }
    }
    summary
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The live channels are the recording's JSON channels, the impairment one excepted.
    #[test]
    fn live_channels_are_the_recorded_json_channels() {
        let topics: Vec<_> = live_channels().iter().map(|c| c.topic).collect();
        use crate::record::*;
        for t in [
            TOPIC_OBS,
            TOPIC_OBS_REJECTED,
            TOPIC_TRACK,
            TOPIC_STATUS,
            TOPIC_GATE,
            TOPIC_SCENE,
            TOPIC_CONFIG,
            TOPIC_TRACKS,
            TOPIC_TRACK_SCENE,
        ] {
            assert!(topics.contains(&t), "{t} missing from {topics:?}");
        }
        assert!(!topics.contains(&TOPIC_IMPAIRMENT));
    }

    /// The multi-target items go to their own channels, encoded as the recorder does.
    #[test]
    fn track_list_items_go_to_their_channels() {
        let ctx = Context::new();
        let served = declare_channels(&ctx).unwrap();
        let estimate = protocol::TrackEstimate {
            t_ns: 1,
            state: [1.0, 2.0, -30.0, 0.0, 0.0, 0.0, 0.0, 0.0, f64::NAN],
            covariance: vec![0.0; 81],
            pred_t_ns: 2,
            pred_position: [1.5, 2.0, -30.0],
            pred_covariance: [0.0; 9],
        };
        let list = protocol::TrackList {
            t_ns: 1,
            tracks: vec![protocol::IdentifiedTrack { id: 4, estimate }],
        };
        let (tx, rx) = sync_channel(4);
        tx.send(Item::Tracks(10, list.clone())).unwrap();
        tx.send(Item::TrackScene(10, list)).unwrap();
        drop(tx);
        let summary = feed(rx, &served, &AtomicU64::new(0));
        assert_eq!(summary.encode_failures, 0);
        // Counted as sent only when the topic has a live channel.
        assert_eq!(summary.sent, 2, "{summary:?}");
    }

    /// A server on a port already in use fails at start, naming the address.
    #[test]
    fn a_port_in_use_is_an_error_at_start() {
        let taken = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
        let addr = taken.local_addr().unwrap();
        let err = LiveView::start(addr, "test", &serde_json::json!({}), 0, None).unwrap_err();
        let msg = format!("{err:#}");
        assert!(msg.contains(&addr.to_string()), "{msg}");
    }

    /// Offering never blocks: what the thread cannot take is dropped and counted, and
    /// finishing is clean.
    #[test]
    fn offers_never_block() {
        let live = LiveView::start(
            "127.0.0.1:0".parse().unwrap(),
            "test",
            &serde_json::json!({"node": "t"}),
            0,
            None,
        )
        .unwrap();
        assert_ne!(live.local_addr().port(), 0);
        assert!(!live.wants(crate::record::TOPIC_TRACK));
        for i in 0..(QUEUE as u64 * 2) {
            live.offer(Item::Status(i, serde_json::json!({"i": i})));
        }
        let summary = live.finish();
        assert_eq!(summary.encode_failures, 0);
        assert!(
            summary.sent + summary.dropped == QUEUE as u64 * 2,
            "{summary:?}"
        );
    }
}
