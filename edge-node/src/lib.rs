//! The camera-side node of tiltfuse: frames in, compact timestamped observations out.
//!
//! A frame goes through a detector (YOLO-OBB through ONNX Runtime, or the paper's motion
//! detector), each oriented box becomes a bearing (through the camera model), an image roll
//! and a pitch magnitude (from the box's own sides, measured in the line-of-sight plane), and optionally a range (from the known
//! target span); the camera's pose at the frame's capture time completes the observation.

pub mod camera;
pub mod camera_info;
pub mod capture_time;
pub mod config;
pub mod error;
pub mod evaluate;
pub mod label;
pub mod letterbox;
pub mod los_box;
pub mod measure;
pub mod motion;
pub mod node;
pub mod obb;
pub mod obb_tilt;
pub mod pose;
pub mod roi;
pub mod yolo;
pub mod yolo_check;

pub use error::DecodeError;
