//! Pixels to bearings: the configured camera model, with lens distortion removed first for a
//! calibrated pinhole camera (the shared `protocol::geometry` models are distortion-free).

use crate::config::CameraModelConfig;
use anyhow::Context as _;
use nalgebra::Vector3;
pub use protocol::geometry::Distortion;
use protocol::geometry::{FovModel, Lens, PinholeModel};
use std::path::Path;

/// A camera's pixel geometry: its lens and the image size it was calibrated for.
pub struct CameraGeometry {
    lens: Lens,
    size: (u32, u32),
}

impl CameraGeometry {
    /// Builds the geometry from the config (reading a calibration file if named).
    pub fn from_config(cfg: &CameraModelConfig) -> anyhow::Result<Self> {
        match cfg {
            CameraModelConfig::Fov {
                fov_x_deg,
                fov_y_deg,
                width,
                height,
            } => {
                let m = FovModel {
                    width_px: f64::from(*width),
                    height_px: f64::from(*height),
                    fov_x_rad: fov_x_deg.to_radians(),
                    fov_y_rad: fov_y_deg.to_radians(),
                };
                Ok(Self::fov(m, (*width, *height)))
            }
            CameraModelConfig::Pinhole {
                fx,
                fy,
                cx,
                cy,
                width,
                height,
                distortion,
            } => Ok(Self::pinhole(
                [*fx, *fy, *cx, *cy],
                (*width, *height),
                distortion,
            )),
            CameraModelConfig::Calibration { file } => read_calibration(file),
            CameraModelConfig::CameraInfo { file } => {
                let info = crate::camera_info::read_camera_info(file)?;
                Ok(Self::pinhole(info.k, info.size, &info.distortion))
            }
        }
    }

    /// The geometry of a linear field-of-view model (the paper's eq. uv_fov) of `size` pixels.
    pub fn fov(m: FovModel, size: (u32, u32)) -> Self {
        Self {
            lens: Lens::Fov(m),
            size,
        }
    }

    fn pinhole(k: [f64; 4], size: (u32, u32), distortion: &[f64]) -> Self {
        let [fx, fy, cx, cy] = k;
        let mut d = [0.0; 5];
        for (slot, v) in d.iter_mut().zip(distortion) {
            *slot = *v;
        }
        let m = PinholeModel {
            fx,
            fy,
            cx,
            cy,
            width_px: f64::from(size.0),
            height_px: f64::from(size.1),
        };
        Self {
            lens: Lens::pinhole(m, d),
            size,
        }
    }

    /// Bearing `(az, el)` of a (distorted) image pixel.
    pub fn bearing(&self, u: f64, v: f64) -> (f64, f64) {
        self.lens.bearing(u, v)
    }

    /// Unit line of sight (camera FRD) of a (distorted) image pixel: the lens inverse.
    pub fn ray(&self, u: f64, v: f64) -> Vector3<f64> {
        self.lens.ray(u, v)
    }

    /// The (distorted) pixel a camera-frame direction images to: the lens forward model;
    /// `None` behind the camera or for a non-finite direction.
    pub fn pixel(&self, dir_cam: &Vector3<f64>) -> Option<(f64, f64)> {
        self.lens.pixel(dir_cam)
    }

    /// Angle one pixel subtends near the image centre (rad).
    pub fn rad_per_px(&self) -> f64 {
        1.0 / self.lens.px_per_rad()
    }

    /// Image size the model was made for (px).
    pub fn size(&self) -> (u32, u32) {
        self.size
    }
}

/// Reads an OpenCV calibration file (`camera_matrix`, `distortion_coefficients`,
/// `image_width`, `image_height`).
fn read_calibration(path: &Path) -> anyhow::Result<CameraGeometry> {
    use opencv::core::{FileStorage, FileStorageTraitConst, Mat, MatTraitConst};
    use opencv::prelude::FileNodeTraitConst;
    let name = path.display().to_string();
    anyhow::ensure!(path.is_file(), "calibration file {name} does not exist");
    let fs = FileStorage::new_def(&name, opencv::core::FileStorage_READ)
        .with_context(|| format!("opening calibration file {name}"))?;
    anyhow::ensure!(
        fs.is_opened().unwrap_or(false),
        "calibration file {name} could not be opened"
    );
    let mat = |key: &str| -> anyhow::Result<Vec<f64>> {
        let node = fs
            .get(key)
            .with_context(|| format!("{name}: reading `{key}`"))?;
        let m: Mat = node
            .mat()
            .with_context(|| format!("{name}: `{key}` is not a matrix"))?;
        let mut out = Vec::new();
        for r in 0..m.rows() {
            for c in 0..m.cols() {
                out.push(
                    *m.at_2d::<f64>(r, c)
                        .with_context(|| format!("{name}: `{key}` is not a matrix of doubles"))?,
                );
            }
        }
        Ok(out)
    };
    let int = |key: &str| -> anyhow::Result<u32> {
        let node = fs
            .get(key)
            .with_context(|| format!("{name}: reading `{key}`"))?;
        let v = node
            .to_i32()
            .with_context(|| format!("{name}: `{key}` is not an integer"))?;
        u32::try_from(v)
            .ok()
            .filter(|v| *v > 0)
            .with_context(|| format!("{name}: `{key}` must be positive, got {v}"))
    };
    let k = mat("camera_matrix")?;
    anyhow::ensure!(
        k.len() == 9,
        "{name}: camera_matrix must be 3×3, has {} entries",
        k.len()
    );
    let d = mat("distortion_coefficients")?;
    anyhow::ensure!(
        d.len() <= 5,
        "{name}: only the 5-coefficient distortion model is supported ({} given)",
        d.len()
    );
    let size = (int("image_width")?, int("image_height")?);
    anyhow::ensure!(
        k[0] > 0.0 && k[4] > 0.0,
        "{name}: focal lengths must be positive"
    );
    Ok(CameraGeometry::pinhole([k[0], k[4], k[2], k[5]], size, &d))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn undistortion_inverts_the_forward_model() {
        let d = Distortion {
            fx: 800.0,
            fy: 790.0,
            cx: 320.0,
            cy: 180.0,
            k: [-0.28, 0.09, 0.001, -0.0005, -0.01],
        };
        for &(x, y) in &[(0.0, 0.0), (0.3, -0.2), (-0.35, 0.18), (0.1, 0.22)] {
            let (u, v) = d.distort_normalised(x, y);
            let (ui, vi) = d.undistort_pixel(u, v);
            assert!((ui - (320.0 + 800.0 * x)).abs() < 1e-6, "{x},{y}: {ui}");
            assert!((vi - (180.0 + 790.0 * y)).abs() < 1e-6, "{x},{y}: {vi}");
        }
    }

    #[test]
    fn calibration_files_are_read_and_checked() {
        let dir = std::env::temp_dir().join(format!("tiltfuse-calib-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let good = dir.join("calib.yml");
        std::fs::write(
            &good,
            "%YAML:1.0\n---\nimage_width: 640\nimage_height: 360\ncamera_matrix: !!opencv-matrix\n   rows: 3\n   cols: 3\n   dt: d\n   data: [ 800., 0., 320., 0., 790., 180., 0., 0., 1. ]\ndistortion_coefficients: !!opencv-matrix\n   rows: 1\n   cols: 5\n   dt: d\n   data: [ -0.28, 0.09, 0.001, -0.0005, -0.01 ]\n",
        )
        .unwrap();
        let g =
            CameraGeometry::from_config(&CameraModelConfig::Calibration { file: good }).unwrap();
        assert_eq!(g.size(), (640, 360));
        let (az, el) = g.bearing(320.0, 180.0);
        assert!(az.abs() < 1e-12 && el.abs() < 1e-12);
        // A pixel to the right of the centre looks right (positive azimuth).
        assert!(g.bearing(500.0, 180.0).0 > 0.0);
        let missing = CameraModelConfig::Calibration {
            file: dir.join("none.yml"),
        };
        let err = CameraGeometry::from_config(&missing)
            .err()
            .unwrap()
            .to_string();
        assert!(err.contains("none.yml"), "{err}");
        let broken = dir.join("broken.yml");
        std::fs::write(&broken, "%YAML:1.0\n---\nimage_width: 640\n").unwrap();
        let err = CameraGeometry::from_config(&CameraModelConfig::Calibration { file: broken })
            .err()
            .unwrap();
        assert!(format!("{err:#}").contains("camera_matrix"), "{err:#}");
        let _ = std::fs::remove_dir_all(&dir);
    }
}
