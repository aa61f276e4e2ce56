//! The tiltfuse fusion center: the augmented UKF with image-domain tilt observations
//! (paper section 4), per-camera gating, reordering and replay of observation streams.

pub mod adapt;
pub mod clock;
pub mod config;
pub mod filter;
pub mod gate;
pub mod history;
pub mod imm;
mod init;
pub mod layout;
pub mod motion;
pub mod observe;
pub mod record;
pub mod recorder_thread;
pub mod reorder;
pub mod replay;
pub mod selfcheck;
pub mod service;
pub mod snapshot;
pub mod tune;
pub mod ukf;
mod update;

pub use config::FilterConfig;
pub use config::InvalidConfig;
pub use filter::{CameraCounters, StateError, StepError, StepOutcome, StepReport, Tracker};
pub use gate::GateDecision;
