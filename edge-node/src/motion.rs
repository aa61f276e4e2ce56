//! The paper's motion detector (section 3, step 1), shared with the labeling pipeline: MOG2
//! background model, threshold, 3×3 elliptical opening and dilation, external contours, area
//! filter `A_min ≤ A ≤ ρ_max·W·H`, and `minAreaRect` of each blob as its oriented box.

use crate::config::MotionConfig;
use crate::obb::{canonical, Obb};
use anyhow::Context as _;
use opencv::core::{Mat, Point, Ptr, Size, Vector, BORDER_CONSTANT};
use opencv::imgproc;
use opencv::prelude::*;
use opencv::video::{create_background_subtractor_mog2, BackgroundSubtractorMOG2};

/// A moving blob: its oriented box (frame pixels, canonical) and its contour area (px²).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Blob {
    /// Oriented box (`score` is 1, `class` 0).
    pub obb: Obb,
    /// Contour area (px²).
    pub area: f64,
}

/// MOG2 state and the morphology kernel.
pub struct MotionDetector {
    cfg: MotionConfig,
    mog2: Ptr<BackgroundSubtractorMOG2>,
    kernel: Mat,
    frames: u64,
    fg: Mat,
    mask: Mat,
    tmp: Mat,
}

impl MotionDetector {
    /// A fresh background model.
    pub fn new(cfg: &MotionConfig) -> anyhow::Result<Self> {
        let mog2 = create_background_subtractor_mog2(cfg.history, cfg.var_threshold, false)
            .context("creating the MOG2 background subtractor")?;
        let kernel = imgproc::get_structuring_element_def(imgproc::MORPH_ELLIPSE, Size::new(3, 3))
            .context("creating the morphology kernel")?;
        Ok(Self {
            cfg: cfg.clone(),
            mog2,
            kernel,
            frames: 0,
            fg: Mat::default(),
            mask: Mat::default(),
            tmp: Mat::default(),
        })
    }

    /// Updates the background with `frame` (BGR) and returns the moving blobs, largest first
    /// (none during the warm-up frames).
    pub fn detect(&mut self, frame: &Mat) -> anyhow::Result<Vec<Blob>> {
        // `apply` is ambiguous between two traits (E0034): call MOG2's explicitly.
        BackgroundSubtractorMOG2Trait::apply(&mut self.mog2, frame, &mut self.fg, -1.0)
            .context("MOG2 apply")?;
        self.frames += 1;
        if self.frames <= u64::from(self.cfg.warmup_frames) {
            return Ok(Vec::new());
        }
        imgproc::threshold(
            &self.fg,
            &mut self.mask,
            self.cfg.fg_threshold,
            255.0,
            imgproc::THRESH_BINARY,
        )
        .context("threshold")?;
        let border = imgproc::morphology_default_border_value().context("border value")?;
        imgproc::morphology_ex(
            &self.mask,
            &mut self.tmp,
            imgproc::MORPH_OPEN,
            &self.kernel,
            Point::new(-1, -1),
            self.cfg.open_iterations,
            BORDER_CONSTANT,
            border,
        )
        .context("opening")?;
        imgproc::dilate(
            &self.tmp,
            &mut self.mask,
            &self.kernel,
            Point::new(-1, -1),
            self.cfg.dilate_iterations,
            BORDER_CONSTANT,
            border,
        )
        .context("dilation")?;
        // Each 3×3 dilation grows a blob by one pixel on every side (the opening before it is
        // size-neutral): take that growth off the box, or its aspect ratio — the pitch
        // magnitude — reads too square.
        let grow = 2.0 * self.cfg.dilate_iterations.max(0) as f32;
        let mut blobs = blobs_of_mask(&self.mask, &self.cfg)?;
        for b in &mut blobs {
            b.obb.w = (b.obb.w - grow).max(1.0);
            b.obb.h = (b.obb.h - grow).max(1.0);
        }
        Ok(blobs)
    }
}

/// External contours of a binary mask passing the area filter, as oriented boxes, largest
/// first, at most `max_detections`.
pub fn blobs_of_mask(mask: &Mat, cfg: &MotionConfig) -> anyhow::Result<Vec<Blob>> {
    let mut contours: Vector<Vector<Point>> = Vector::new();
    imgproc::find_contours_def(
        mask,
        &mut contours,
        imgproc::RETR_EXTERNAL,
        imgproc::CHAIN_APPROX_SIMPLE,
    )
    .context("finding contours")?;
    let size = mask.size().context("mask size")?;
    let max_area = cfg.max_area_fraction * f64::from(size.width) * f64::from(size.height);
    let mut out = Vec::new();
    for c in &contours {
        let area = imgproc::contour_area_def(&c).context("contour area")?;
        if area < cfg.min_area || area > max_area {
            continue;
        }
        let r = imgproc::min_area_rect(&c).context("minAreaRect")?;
        let (cx, cy, w, h, angle) = canonical(
            r.center.x,
            r.center.y,
            r.size.width,
            r.size.height,
            r.angle.to_radians(),
        );
        out.push(Blob {
            obb: Obb {
                cx,
                cy,
                w,
                h,
                angle,
                score: 1.0,
                class: 0,
            },
            area,
        });
    }
    out.sort_by(|a, b| b.area.total_cmp(&a.area));
    out.truncate(cfg.max_detections);
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use opencv::core::{Point2f, RotatedRect, Scalar, Size2f, CV_8UC1, CV_8UC3};

    fn filled_box(mat: &mut Mat, cx: f32, cy: f32, w: f32, h: f32, deg: f32, value: f64) {
        let r = RotatedRect::new(Point2f::new(cx, cy), Size2f::new(w, h), deg).unwrap();
        let mut pts = [Point2f::default(); 4];
        r.points(&mut pts).unwrap();
        let poly: Vector<Point> = pts
            .iter()
            .map(|p| Point::new(p.x.round() as i32, p.y.round() as i32))
            .collect();
        let polys: Vector<Vector<Point>> = std::iter::once(poly).collect();
        imgproc::fill_poly_def(mat, &polys, Scalar::all(value)).unwrap();
    }

    #[test]
    fn blobs_become_canonical_oriented_boxes_and_the_area_filter_applies() {
        let mut mask =
            Mat::new_rows_cols_with_default(200, 300, CV_8UC1, Scalar::all(0.0)).unwrap();
        // A 40×12 box rolled 20° (clockwise on screen), a 2×2 speck, a huge blob.
        filled_box(&mut mask, 100.0, 80.0, 40.0, 12.0, 20.0, 255.0);
        filled_box(&mut mask, 250.0, 30.0, 2.0, 2.0, 0.0, 255.0);
        let cfg = MotionConfig::default();
        let blobs = blobs_of_mask(&mask, &cfg).unwrap();
        assert_eq!(blobs.len(), 1, "{blobs:?}");
        let b = blobs[0].obb;
        assert!(
            (b.cx - 100.0).abs() < 1.0 && (b.cy - 80.0).abs() < 1.0,
            "{b:?}"
        );
        assert!(
            (b.w - 40.0).abs() < 2.0 && (b.h - 12.0).abs() < 2.0,
            "{b:?}"
        );
        assert!((b.angle.to_degrees() - 20.0).abs() < 3.0, "{b:?}");
        let mut big = mask.clone();
        filled_box(&mut big, 150.0, 150.0, 100.0, 60.0, 0.0, 255.0);
        let blobs = blobs_of_mask(&big, &cfg).unwrap();
        assert_eq!(blobs.len(), 1, "the 6000 px² blob exceeds 1 % of the image");
    }

    #[test]
    fn a_moving_dark_box_on_a_static_sky_is_found() {
        let mut det = MotionDetector::new(&MotionConfig::default()).unwrap();
        let mut found = None;
        for k in 0..30 {
            let mut frame = Mat::new_rows_cols_with_default(
                180,
                320,
                CV_8UC3,
                Scalar::new(220.0, 190.0, 150.0, 0.0),
            )
            .unwrap();
            let cx = 60.0 + 4.0 * k as f32;
            filled_box(&mut frame, cx, 90.0, 24.0, 8.0, -15.0, 40.0);
            let blobs = det.detect(&frame).unwrap();
            if k == 29 {
                found = blobs.first().map(|b| (b.obb, cx));
            }
        }
        let (b, cx) = found.expect("the box is detected");
        assert!(
            (b.cx - cx).abs() < 3.0 && (b.cy - 90.0).abs() < 3.0,
            "{b:?}"
        );
    }
}
