//! The edge node's detector: YOLO-OBB or the motion detector, on the whole frame or on the
//! closed-loop ROI's crop.

use crate::config::DetectorConfig;
use crate::motion::MotionDetector;
use crate::obb::Obb;
use crate::roi::{to_frame, Scan};
use crate::yolo::{StageTimes, YoloDetector};
use anyhow::Context as _;
use opencv::core::{Mat, Rect};
use opencv::prelude::*;
use protocol::observation::MAX_DETECTIONS;
use protocol::ObjectClass;

/// The configured detector.
pub(super) enum Detector {
    Yolo(Box<YoloDetector>),
    Motion(Box<MotionDetector>),
}

impl Detector {
    pub(super) fn from_config(cfg: &DetectorConfig) -> anyhow::Result<Self> {
        Ok(match cfg {
            DetectorConfig::Yolo {
                model,
                onnxruntime,
                score_threshold,
                iou_threshold,
                max_detections,
                threads,
            } => Detector::Yolo(Box::new(YoloDetector::new(
                model,
                onnxruntime.as_deref(),
                *threads,
                *score_threshold,
                *iou_threshold,
                (*max_detections).min(MAX_DETECTIONS),
            )?)),
            DetectorConfig::Motion(m) => Detector::Motion(Box::new(MotionDetector::new(m)?)),
        })
    }

    pub(super) fn detect(&mut self, frame: &Mat) -> anyhow::Result<Vec<Obb>> {
        match self {
            Detector::Yolo(y) => y.detect(frame),
            Detector::Motion(m) => Ok(m.detect(frame)?.into_iter().map(|b| b.obb).collect()),
        }
    }

    /// Detects on the crop of `scan`, mapped back to frame pixels, or on the whole frame.
    pub(super) fn detect_scan(
        &mut self,
        frame: &Mat,
        scan: Option<&Scan>,
        roi: Option<&mut YoloDetector>,
    ) -> anyhow::Result<Vec<Obb>> {
        match (scan, roi) {
            (Some(&Scan::Crop { x0, y0, .. }), Some(r)) => {
                let (w, h) = r.input_size();
                let rect = Rect::new(x0, y0, w as i32, h as i32);
                let crop = Mat::roi(frame, rect)
                    .and_then(|c| c.try_clone())
                    .with_context(|| format!("cropping {rect:?}"))?;
                Ok(r.detect(&crop)?
                    .iter()
                    .map(|b| to_frame(b, x0, y0))
                    .collect())
            }
            _ => self.detect(frame),
        }
    }

    /// The class table of the boxes [`Detector::detect_scan`] returns for the same `scan`:
    /// the ROI model's on a crop, the detector's otherwise (the motion detector's boxes are
    /// unclassified: an empty table, read as `unknown`).
    pub(super) fn classes_for<'a>(
        &'a self,
        scan: Option<&Scan>,
        roi: Option<&'a YoloDetector>,
    ) -> &'a [ObjectClass] {
        match (scan, roi, self) {
            (Some(Scan::Crop { .. }), Some(r), _) => r.classes(),
            (_, _, Detector::Yolo(y)) => y.classes(),
            (_, _, Detector::Motion(_)) => &[],
        }
    }

    pub(super) fn times(&self) -> Option<StageTimes> {
        match self {
            Detector::Yolo(y) => Some(y.times),
            Detector::Motion(_) => None,
        }
    }
}
