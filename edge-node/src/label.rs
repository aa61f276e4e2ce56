//! The weak-prior auto-labeling pipeline (paper section 3; `edge-node label`): video + gimbal
//! IMU + UAV IMU → a YOLO-OBB dataset without manual annotation. `config` is the recording's
//! TOML, `imu` the attitude logs with their timestamp interpolation, `track` the candidate
//! merging and trajectory association, `boxes` the weak tilt and adaptive boxes, `weak` the
//! per-frame labels, `pipeline` the run and `dataset` the output folder.

pub mod boxes;
pub mod config;
pub mod dataset;
pub mod imu;
pub mod pipeline;
pub mod track;
pub mod weak;
