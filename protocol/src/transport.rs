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
}

/// Logging of every tiltfuse binary: `tracing` to stderr, filtered by `RUST_LOG` (default
/// `info`, with zenoh's own chatter at `warn`).
pub fn init_logging() {
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info,zenoh=warn")),
        )
        .with_writer(std::io::stderr)
        .init();
}

#[cfg(test)]
mod tests {
    use super::*;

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
