//! Wire types, validation, file formats and the camera/tilt geometry shared by every tiltfuse
//! process. The fusion center, the edge nodes and the simulator all compute geometry through
//! this crate, so there is exactly one copy of each formula of the paper.

pub mod angle;
pub mod files;
pub mod geometry;
pub mod hex;
pub mod ids;
pub mod keys;
pub mod observation;
#[cfg(feature = "transport")]
pub mod pacing;
pub mod pose;
pub mod signing;
pub mod stats;
pub mod status;
pub mod tilt;
pub mod track;
#[cfg(feature = "transport")]
pub mod transport;
pub mod wire;

pub use ids::{CameraId, CaptureTime, Seq};
pub use observation::{Detection, Measured, ObjectClass, Observation, ValidationError};
pub use track::{IdentifiedTrack, TrackEstimate, TrackList};

/// Standard gravity (m/s²), positive down in the NED world frame.
pub const GRAVITY: f64 = 9.80665;
