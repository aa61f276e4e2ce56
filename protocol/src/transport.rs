//! The Zenoh session settings shared by every binary, in the shape of zenoh's own examples:
//! `--zenoh-config FILE`, `--mode`, `--connect`, `--listen`, and multicast scouting switches.
//!
//! Multicast scouting is **off** unless `--multicast-scouting` is given: on a shared machine it
//! sends UDP to 224.0.0.224, and a base station knows its peers' addresses anyway.
//! `--no-multicast-scouting` is accepted (zenoh examples' spelling) and is the default.

use std::path::PathBuf;
use thiserror::Error;

/// Zenoh session mode.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Mode {
    /// Peer-to-peer (the default: no router needed).
    Peer,
    /// Client of a router.
    Client,
    /// Router.
    Router,
}

/// Command-line Zenoh settings.
#[derive(Debug, Clone, PartialEq, clap::Args)]
pub struct ZenohArgs {
    /// A zenoh JSON5 configuration file; the flags below override it.
    #[arg(long = "zenoh-config")]
    pub zenoh_config: Option<PathBuf>,
    /// Session mode.
    #[arg(long, value_enum, default_value = "peer")]
    pub mode: Mode,
    /// Endpoints to connect to, e.g. `tcp/127.0.0.1:7447` (repeatable).
    #[arg(long)]
    pub connect: Vec<String>,
    /// Endpoints to listen on, e.g. `tcp/127.0.0.1:7447` (repeatable).
    #[arg(long)]
    pub listen: Vec<String>,
    /// Enable multicast scouting (off by default).
    #[arg(long, conflicts_with = "no_multicast_scouting")]
    pub multicast_scouting: bool,
    /// Disable multicast scouting (the default; accepted for compatibility).
    #[arg(long)]
    pub no_multicast_scouting: bool,
}

/// Why a Zenoh configuration could not be built or a session opened.
#[derive(Debug, Error)]
pub enum TransportError {
    /// The configuration file or a flag value was rejected by zenoh.
    #[error("zenoh configuration: {0}")]
    Config(String),
    /// The session could not be opened.
    #[error("zenoh session: {0}")]
    Open(String),
    /// No TCP port of the local range was free on 127.0.0.1.
    #[error("no free TCP port in {LOCAL_PORTS:?} on 127.0.0.1")]
    NoFreePort,
}

/// The ports [`free_loopback_port`] hands out: below Linux's ephemeral range (32768–60999),
/// from which the kernel picks the local port of every outgoing connection.
pub const LOCAL_PORTS: std::ops::Range<u16> = 20_000..32_768;

/// A free TCP port on 127.0.0.1 for a listener that a process about to be started binds (the
/// demo's routers and fusion center, the harness's tools, the cross-process tests).
///
/// Binding port 0 and releasing it (the first version) races: the kernel may hand the same
/// ephemeral port to a connection opened before the listener binds it. These ports are never
/// ephemeral; they come from a counter of this process started at a spread given by its
/// process id, so two calls of one process never return the same port and two processes
/// rarely try the same one; each candidate is checked by binding it once, and one still held
/// (a listener, TIME_WAIT) is skipped.
pub fn free_loopback_port() -> Result<u16, TransportError> {
    use std::sync::atomic::{AtomicU32, Ordering};
    static NEXT: AtomicU32 = AtomicU32::new(0);
    let (first, count) = (
        u32::from(LOCAL_PORTS.start),
        u32::from(LOCAL_PORTS.end - LOCAL_PORTS.start),
    );
    let start = (std::process::id() % 64) * (count / 64);
    for _ in 0..count {
        let k = NEXT.fetch_add(1, Ordering::Relaxed);
        let Ok(port) = u16::try_from(first + (start + k) % count) else {
            continue;
        };
        if std::net::TcpListener::bind(("127.0.0.1", port)).is_ok() {
            return Ok(port);
        }
    }
    Err(TransportError::NoFreePort)
}

fn json_list(items: &[String]) -> String {
    let quoted: Vec<String> = items.iter().map(|s| format!("{s:?}")).collect();
    format!("[{}]", quoted.join(","))
}

impl ZenohArgs {
    /// Settings for a loopback peer listening on `listen` and connecting to `connect`, with
    /// multicast scouting off (tests, the demo).
    pub fn loopback(listen: &[String], connect: &[String]) -> Self {
        Self {
            zenoh_config: None,
            mode: Mode::Peer,
            connect: connect.to_vec(),
            listen: listen.to_vec(),
            multicast_scouting: false,
            no_multicast_scouting: true,
        }
    }

    /// Command-line arguments that reproduce these settings (for spawning processes).
    pub fn to_args(&self) -> Vec<String> {
        let mut a = Vec::new();
        if let Some(f) = &self.zenoh_config {
            a.push("--zenoh-config".into());
            a.push(f.display().to_string());
        }
        a.push("--mode".into());
        a.push(
            match self.mode {
                Mode::Peer => "peer",
                Mode::Client => "client",
                Mode::Router => "router",
            }
            .into(),
        );
        for c in &self.connect {
            a.push("--connect".into());
            a.push(c.clone());
        }
        for l in &self.listen {
            a.push("--listen".into());
            a.push(l.clone());
        }
        if self.multicast_scouting {
            a.push("--multicast-scouting".into());
        }
        a
    }

    /// The zenoh configuration these settings describe.
    pub fn to_config(&self) -> Result<zenoh::Config, TransportError> {
        let err =
            |e: Box<dyn std::error::Error + Send + Sync>| TransportError::Config(e.to_string());
        let mut cfg = match &self.zenoh_config {
            Some(path) => zenoh::Config::from_file(path)
                .map_err(|e| TransportError::Config(format!("{}: {e}", path.display())))?,
            None => zenoh::Config::default(),
        };
        let mode = match self.mode {
            Mode::Peer => "\"peer\"",
            Mode::Client => "\"client\"",
            Mode::Router => "\"router\"",
        };
        cfg.insert_json5("mode", mode).map_err(err)?;
        if !self.connect.is_empty() {
            cfg.insert_json5("connect/endpoints", &json_list(&self.connect))
                .map_err(err)?;
        }
        if !self.listen.is_empty() {
            cfg.insert_json5("listen/endpoints", &json_list(&self.listen))
                .map_err(err)?;
        }
        if self.listen.is_empty() && self.zenoh_config.is_none() && self.mode != Mode::Client {
            // Zenoh's own default listens on every interface; stay on loopback unless told.
            cfg.insert_json5("listen/endpoints", "[\"tcp/127.0.0.1:0\"]")
                .map_err(err)?;
        }
        if self.zenoh_config.is_none() {
            // Small observation messages are sent `express` (one batch each) at high priority:
            // give their queues room for bursts and a stalled sender thread 10 ms before a
            // droppable message is dropped (zenoh's defaults: 2 batches, 1 ms).
            for q in ["real_time", "interactive_high"] {
                cfg.insert_json5(&format!("transport/link/tx/queue/size/{q}"), "16")
                    .map_err(err)?;
            }
            cfg.insert_json5(
                "transport/link/tx/queue/congestion_control/drop/wait_before_drop",
                "10000",
            )
            .map_err(err)?;
        }
        let multicast = self.multicast_scouting && !self.no_multicast_scouting;
        cfg.insert_json5(
            "scouting/multicast/enabled",
            if multicast { "true" } else { "false" },
        )
        .map_err(err)?;
        Ok(cfg)
    }

    /// Opens a session with these settings.
    pub fn open(&self) -> Result<zenoh::Session, TransportError> {
        use zenoh::Wait;
        zenoh::open(self.to_config()?)
            .wait()
            .map_err(|e| TransportError::Open(e.to_string()))
    }

    /// Opens a session with these settings, from async code (a tokio runtime).
    pub async fn open_async(&self) -> Result<zenoh::Session, TransportError> {
        zenoh::open(self.to_config()?)
            .await
            .map_err(|e| TransportError::Open(e.to_string()))
    }
}

/// How a binary writes its log lines (`--log-format`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, clap::ValueEnum)]
pub enum LogFormat {
    /// Human-readable lines; ANSI colour only when stderr is a terminal and `NO_COLOR` is
    /// unset, so a file or a pipe gets plain text.
    #[default]
    Text,
    /// One JSON object per line (timestamp, level, target, fields) for log shippers.
    Json,
}

/// Whether text logs are coloured: only on a terminal, and never with `NO_COLOR` set
/// (<https://no-color.org>).
pub fn log_colour(stderr_is_terminal: bool, no_color: Option<&std::ffi::OsStr>) -> bool {
    stderr_is_terminal && no_color.is_none_or(|v| v.is_empty())
}

/// The log subscriber of [`init_logging`], writing to `writer`: separate so that a test can
/// read what a format produces.
pub fn log_subscriber<W>(format: LogFormat, colour: bool, writer: W) -> tracing::Dispatch
where
    W: for<'w> tracing_subscriber::fmt::MakeWriter<'w> + Send + Sync + 'static,
{
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info,zenoh=warn"));
    let builder = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(writer);
    match format {
        LogFormat::Text => tracing::Dispatch::new(builder.with_ansi(colour).finish()),
        LogFormat::Json => tracing::Dispatch::new(builder.json().with_ansi(false).finish()),
    }
}

/// Logging of every tiltfuse binary: `tracing` to stderr, filtered by `RUST_LOG` (default
/// `info`, with zenoh's own chatter at `warn`), in the given format.
pub fn init_logging(format: LogFormat) {
    use std::io::IsTerminal;
    let colour = log_colour(
        std::io::stderr().is_terminal(),
        std::env::var_os("NO_COLOR").as_deref(),
    );
    use tracing_subscriber::util::SubscriberInitExt;
    log_subscriber(format, colour, std::io::stderr).init();
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Ports are outside the ephemeral range, distinct within a process, and free: each can
    /// be bound (and is held while the next ones are taken).
    #[test]
    fn loopback_ports_are_distinct_free_and_not_ephemeral() {
        let mut held = Vec::new();
        let mut ports = Vec::new();
        for _ in 0..50 {
            let p = free_loopback_port().unwrap();
            assert!(LOCAL_PORTS.contains(&p), "{p}");
            held.push(std::net::TcpListener::bind(("127.0.0.1", p)).unwrap());
            ports.push(p);
        }
        ports.sort_unstable();
        ports.dedup();
        assert_eq!(ports.len(), 50);
    }

    /// A writer into a shared buffer, to read what a subscriber wrote.
    #[derive(Clone, Default)]
    struct Captured(std::sync::Arc<std::sync::Mutex<Vec<u8>>>);

    impl std::io::Write for Captured {
        fn write(&mut self, b: &[u8]) -> std::io::Result<usize> {
            if let Ok(mut v) = self.0.lock() {
                v.extend_from_slice(b);
            }
            Ok(b.len())
        }
        fn flush(&mut self) -> std::io::Result<()> {
            Ok(())
        }
    }

    fn logged(format: LogFormat, colour: bool) -> String {
        let buf = Captured::default();
        let out = buf.clone();
        let d = log_subscriber(format, colour, move || out.clone());
        tracing::dispatcher::with_default(&d, || {
            tracing::info!(camera = "cam1", dropped = 3, "frames dropped");
        });
        let bytes = buf.0.lock().map(|v| v.clone()).unwrap_or_default();
        String::from_utf8(bytes).unwrap()
    }

    /// `--log-format json` writes one parseable object per line with the message and fields;
    /// text without colour has no escape sequences (a file or pipe), with colour it has them.
    #[test]
    fn log_formats_are_what_they_say() {
        let json = logged(LogFormat::Json, true);
        let line: serde_json::Value = serde_json::from_str(json.trim()).unwrap();
        assert_eq!(line["level"], "INFO", "{json}");
        assert_eq!(line["fields"]["message"], "frames dropped", "{json}");
        assert_eq!(line["fields"]["camera"], "cam1", "{json}");
        assert_eq!(line["fields"]["dropped"], 3, "{json}");
        assert!(!json.contains('\u{1b}'));
        let plain = logged(LogFormat::Text, false);
        assert!(
            plain.contains("frames dropped") && !plain.contains('\u{1b}'),
            "{plain:?}"
        );
        assert!(logged(LogFormat::Text, true).contains('\u{1b}'));
    }

    #[test]
    fn colour_only_on_a_terminal_without_no_color() {
        use std::ffi::OsStr;
        assert!(log_colour(true, None));
        assert!(log_colour(true, Some(OsStr::new(""))));
        assert!(!log_colour(true, Some(OsStr::new("1"))));
        assert!(!log_colour(false, None));
    }

    #[test]
    fn loopback_settings_build_a_config_without_multicast() {
        let args = ZenohArgs::loopback(&["tcp/127.0.0.1:17447".into()], &[]);
        let cfg = args.to_config().unwrap();
        let text = format!("{cfg}");
        assert!(text.contains("127.0.0.1:17447"), "{text}");
        let connect_only = ZenohArgs::loopback(&[], &["tcp/127.0.0.1:17447".into()]);
        let text = format!("{}", connect_only.to_config().unwrap());
        assert!(
            text.contains("tcp/127.0.0.1:0"),
            "listens on loopback only: {text}"
        );
        assert_eq!(
            args.to_args()[..2],
            ["--mode".to_string(), "peer".to_string()]
        );
    }

    #[test]
    fn a_missing_config_file_is_an_error() {
        let mut args = ZenohArgs::loopback(&[], &[]);
        args.zenoh_config = Some("/nonexistent/zenoh.json5".into());
        assert!(matches!(args.to_config(), Err(TransportError::Config(_))));
    }
}
