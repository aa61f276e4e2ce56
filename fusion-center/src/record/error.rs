//! Why recording or reading a recording failed.

use std::path::PathBuf;

/// Why recording or reading a recording failed. Every message names the file.
#[derive(Debug, thiserror::Error)]
pub enum RecordError {
    /// Creating, writing, flushing or reading the file failed.
    #[error("{}: {source}", path.display())]
    Io {
        /// The recording file.
        path: PathBuf,
        /// The underlying error.
        source: std::io::Error,
    },
    /// The MCAP library reported an error (the message starts with the file path).
    #[error("{0}")]
    Mcap(String),
    /// The file does not start with the MCAP magic.
    #[error("{}: not an MCAP file", path.display())]
    NotMcap {
        /// The file.
        path: PathBuf,
    },
    /// A value could not be encoded as JSON.
    #[error("{}: encoding {topic} as JSON: {source}", path.display())]
    Json {
        /// The recording file.
        path: PathBuf,
        /// Topic the value was meant for.
        topic: &'static str,
        /// The underlying error.
        source: serde_json::Error,
    },
    /// A track could not be put in its wire encoding.
    #[error("{}: encoding {topic}: {source}", path.display())]
    Encode {
        /// The recording file.
        path: PathBuf,
        /// Topic the value was meant for.
        topic: &'static str,
        /// The underlying error.
        source: protocol::wire::EncodeError,
    },
    /// The files given as one rotated recording do not form one (another recording's file, a
    /// missing or repeated part, a part that ends early before the last one).
    #[error("{}: {reason}", path.display())]
    Parts {
        /// The file the problem was found in.
        path: PathBuf,
        /// What is wrong.
        reason: String,
    },
    /// A recorded message could not be decoded (e.g. a recording from another schema version).
    #[error("{}: message on {topic} at log time {log_time_ns} ns: {reason}", path.display())]
    Decode {
        /// The recording file.
        path: PathBuf,
        /// Topic of the message.
        topic: String,
        /// Its log time.
        log_time_ns: u64,
        /// What is wrong with it.
        reason: String,
    },
}
