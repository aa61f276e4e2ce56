//! The weak-prior auto-labeling pipeline (paper section 3; `edge-node label`, in progress):
//! video + gimbal IMU + UAV IMU → a YOLO-OBB dataset without manual annotation. This first
//! step holds the attitude logs and their timestamp interpolation.

pub mod imu;
