//! The weak-prior auto-labeling pipeline (paper section 3; `edge-node label`, in progress):
//! video + gimbal IMU + UAV IMU → a YOLO-OBB dataset without manual annotation. The first
//! steps are the attitude logs with their timestamp interpolation (`imu`), the trajectory
//! association (`track`), and the weak tilt labels with the adaptive boxes (`boxes`).

pub mod boxes;
pub mod imu;
pub mod track;
