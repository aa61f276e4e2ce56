//! The tiltfuse harness: seeded scenarios, simulated cameras with Markov dropouts and false
//! detections, scoring against truth, and the paper's figures. It runs the fusion center's own
//! filter and replay code; it has no private copy of the geometry or the filter.

pub mod cameras;
pub mod demo;
pub mod figures;
pub mod impair;
pub mod markov;
pub mod multirun;
pub mod plots;
pub mod proxy;
pub mod render;
pub mod run;
pub mod scenario;
pub mod simulate;
pub mod soak;
pub mod suite;
pub mod targets;
pub mod throughput;
pub mod trajectory;

/// Scoring against truth and the truth series live in the fusion center's library, so that a
/// user of the filter alone can score it; re-exported here under their old paths.
pub use fusion_center::{score, truth};
