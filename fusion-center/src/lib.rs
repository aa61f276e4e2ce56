//! The tiltfuse fusion center: the augmented UKF with image-domain tilt observations
//! (paper section 4), per-camera gating, reordering and replay of observation streams.
//!
//! The default `service` feature adds the running service (Zenoh, MCAP recording, signals:
//! `service`, `record`, `recorder_thread`) and the `fusion-center` binary. Without it
//! (`default-features = false`) the crate is the filter, replay, tuning and scoring alone, on
//! nalgebra, serde and the wire types; `examples/replay_csv.rs` uses it that way.

pub mod adapt;
pub mod assign;
pub mod clock;
pub mod config;
pub mod estimator;
pub mod filter;
pub mod gate;
pub mod gospa;
pub mod history;
pub mod imm;
mod init;
pub mod layout;
#[cfg(feature = "service")]
pub mod live;
pub mod motion;
pub mod multi;
pub mod observe;
#[cfg(feature = "service")]
pub mod record;
#[cfg(feature = "service")]
pub mod recorder_thread;
pub mod reorder;
pub mod replay;
pub mod score;
pub mod selfcheck;
#[cfg(feature = "service")]
pub mod service;
pub mod snapshot;
pub mod truth;
pub mod tune;
pub mod ukf;
mod update;

pub use config::FilterConfig;
pub use config::InvalidConfig;
pub use estimator::Estimator;
pub use filter::{CameraCounters, StateError, StepError, StepOutcome, StepReport, Tracker};
pub use gate::GateDecision;
