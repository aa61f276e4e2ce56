//! ROS `camera_info` YAML import: the calibration file ROS `camera_calibration` writes
//! (`image_width`, `image_height`, `camera_name`, `camera_matrix`, `distortion_model`,
//! `distortion_coefficients`, `rectification_matrix`, `projection_matrix`), read with
//! `serde_yaml`, whose errors name the field and the line.
//!
//! The edge node works on unrectified frames, so only the camera matrix `K` and the
//! distortion are used; the rectification and projection matrices are checked for shape only.

use serde::Deserialize;
use std::path::{Path, PathBuf};

/// Why a `camera_info` file was rejected; every message names the file and the field.
#[derive(Debug, thiserror::Error)]
pub enum CameraInfoError {
    /// The file could not be read.
    #[error("camera_info file {}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The underlying error.
        source: std::io::Error,
    },
    /// Not YAML of the `camera_info` layout (the message names the field and line).
    #[error("camera_info file {}: {source}", path.display())]
    Yaml {
        /// The file.
        path: PathBuf,
        /// The parser's error.
        source: serde_yaml::Error,
    },
    /// A field with a value that cannot be used.
    #[error("camera_info file {}: `{field}`: {message}", path.display())]
    Field {
        /// The file.
        path: PathBuf,
        /// The field, e.g. `camera_matrix.data`.
        field: &'static str,
        /// What is wrong with it.
        message: String,
    },
}

/// The intrinsics read from a `camera_info` file.
#[derive(Debug, Clone, PartialEq)]
pub struct CameraInfo {
    /// `camera_name`, if given.
    pub camera_name: Option<String>,
    /// Image size the calibration is for (px).
    pub size: (u32, u32),
    /// `fx, fy, cx, cy` from the camera matrix (px).
    pub k: [f64; 4],
    /// Brown–Conrady `[k1, k2, p1, p2, k3]`.
    pub distortion: [f64; 5],
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawInfo {
    image_width: i64,
    image_height: i64,
    #[serde(default)]
    camera_name: Option<String>,
    camera_matrix: RawMatrix,
    distortion_model: String,
    distortion_coefficients: RawMatrix,
    #[serde(default)]
    rectification_matrix: Option<RawMatrix>,
    #[serde(default)]
    projection_matrix: Option<RawMatrix>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawMatrix {
    rows: usize,
    cols: usize,
    data: Vec<f64>,
}

/// Reads and checks a `camera_info` YAML file.
pub fn read_camera_info(path: &Path) -> Result<CameraInfo, CameraInfoError> {
    let text = std::fs::read_to_string(path).map_err(|source| CameraInfoError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    parse_camera_info(&text, path)
}

/// Parses `camera_info` YAML text (`path` names it in errors).
pub fn parse_camera_info(text: &str, path: &Path) -> Result<CameraInfo, CameraInfoError> {
    let field = |field: &'static str, message: String| CameraInfoError::Field {
        path: path.to_path_buf(),
        field,
        message,
    };
    if text.trim_start().starts_with("%YAML:1.0") {
        return Err(field(
            "%YAML:1.0",
            "this is an OpenCV FileStorage file: use model kind = \"calibration\"".into(),
        ));
    }
    let raw: RawInfo = serde_yaml::from_str(text).map_err(|source| CameraInfoError::Yaml {
        path: path.to_path_buf(),
        source,
    })?;
    let size = |name: &'static str, v: i64| {
        u32::try_from(v)
            .ok()
            .filter(|v| *v > 0)
            .ok_or_else(|| field(name, format!("must be a positive pixel count, got {v}")))
    };
    let size = (
        size("image_width", raw.image_width)?,
        size("image_height", raw.image_height)?,
    );
    let k = matrix(&raw.camera_matrix, "camera_matrix", Some((3, 3)), &field)?;
    let (fx, fy, cx, cy) = (k[0], k[4], k[2], k[5]);
    if !(fx > 0.0 && fy > 0.0) {
        return Err(field(
            "camera_matrix.data",
            format!("focal lengths must be positive, got fx {fx}, fy {fy}"),
        ));
    }
    if k[1] != 0.0 || k[3] != 0.0 || k[6] != 0.0 || k[7] != 0.0 || k[8] != 1.0 {
        return Err(field(
            "camera_matrix.data",
            format!("must be [fx, 0, cx, 0, fy, cy, 0, 0, 1] (no skew), got {k:?}"),
        ));
    }
    let d = matrix(
        &raw.distortion_coefficients,
        "distortion_coefficients",
        None,
        &field,
    )?;
    let distortion = match raw.distortion_model.as_str() {
        "plumb_bob" if d.len() <= 5 => d.as_slice(),
        "plumb_bob" => {
            return Err(field(
                "distortion_coefficients",
                format!("plumb_bob has at most 5 coefficients, got {}", d.len()),
            ))
        }
        "rational_polynomial" if d.len() <= 8 && d.iter().skip(5).all(|c| *c == 0.0) => {
            &d[..d.len().min(5)]
        }
        "rational_polynomial" => {
            return Err(field(
                "distortion_coefficients",
                format!(
                    "rational_polynomial is supported only with k4, k5, k6 zero (the 5-term \
                     model), got {d:?}"
                ),
            ))
        }
        other => {
            return Err(field(
                "distortion_model",
                format!("`{other}` is not supported (plumb_bob or rational_polynomial)"),
            ))
        }
    };
    let mut coefficients = [0.0; 5];
    for (slot, c) in coefficients.iter_mut().zip(distortion) {
        *slot = *c;
    }
    if let Some(r) = &raw.rectification_matrix {
        matrix(r, "rectification_matrix", Some((3, 3)), &field)?;
    }
    if let Some(p) = &raw.projection_matrix {
        matrix(p, "projection_matrix", Some((3, 4)), &field)?;
    }
    Ok(CameraInfo {
        camera_name: raw.camera_name,
        size,
        k: [fx, fy, cx, cy],
        distortion: coefficients,
    })
}

/// The matrix's data after checking `rows × cols == data.len()`, the shape if one is
/// required, and that every entry is finite.
fn matrix(
    m: &RawMatrix,
    name: &'static str,
    shape: Option<(usize, usize)>,
    field: &dyn Fn(&'static str, String) -> CameraInfoError,
) -> Result<Vec<f64>, CameraInfoError> {
    if let Some((rows, cols)) = shape {
        if (m.rows, m.cols) != (rows, cols) {
            return Err(field(
                name,
                format!("must be {rows}×{cols}, is {}×{}", m.rows, m.cols),
            ));
        }
    }
    if m.rows.checked_mul(m.cols) != Some(m.data.len()) {
        return Err(field(
            name,
            format!(
                "rows × cols = {} × {} but data has {} entries",
                m.rows,
                m.cols,
                m.data.len()
            ),
        ));
    }
    if let Some(bad) = m.data.iter().find(|v| !v.is_finite()) {
        return Err(field(name, format!("entry {bad} is not finite")));
    }
    Ok(m.data.clone())
}
