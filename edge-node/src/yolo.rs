//! The YOLO-OBB detector through ONNX Runtime (`ort`, library loaded at run time): letterbox,
//! inference, decoding, rotated NMS, mapping back to frame pixels. Each stage is timed so the
//! per-frame split can be reported.

use crate::letterbox::Letterbox;
use crate::obb::{decode, nms_rotated, to_source, Obb};
use crate::yolo_check::{check_obb_model, class_table, ModelMetadata};
use anyhow::Context as _;
use opencv::core::{Mat, Size};
use opencv::imgproc;
use opencv::prelude::*;
use ort::session::Session;
use ort::value::TensorRef;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;
use std::time::Instant;

/// The ONNX Runtime environment, created once per process from the named library.
static ENVIRONMENT: OnceLock<Result<ort::environment::Environment, String>> = OnceLock::new();

/// Where the ONNX Runtime library is: the config's path, else `$ORT_DYLIB_PATH`.
pub fn onnxruntime_library(configured: Option<&Path>) -> anyhow::Result<PathBuf> {
    let path = match configured {
        Some(p) => p.to_path_buf(),
        None => std::env::var_os("ORT_DYLIB_PATH")
            .map(PathBuf::from)
            .context(
            "no ONNX Runtime library: set detector.onnxruntime in the config or ORT_DYLIB_PATH \
             (scripts/setup.sh installs one and prints the export)",
        )?,
    };
    anyhow::ensure!(
        path.is_file(),
        "ONNX Runtime library {} does not exist (scripts/setup.sh installs it)",
        path.display()
    );
    Ok(path)
}

fn environment(library: &Path) -> anyhow::Result<&'static ort::environment::Environment> {
    let env = ENVIRONMENT.get_or_init(|| {
        ort::init_from(library)
            .map_err(|e| format!("loading {}: {e}", library.display()))?
            .with_name("tiltfuse-edge-node")
            .build()
            .map_err(|e| format!("creating the ONNX Runtime environment: {e}"))
    });
    env.as_ref().map_err(|e| anyhow::anyhow!("{e}"))
}

/// Time spent in each stage of the last frame (ms).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct StageTimes {
    /// Resize + letterbox + tensor fill.
    pub preprocess_ms: f64,
    /// `session.run`.
    pub inference_ms: f64,
    /// Decoding, NMS, mapping back.
    pub postprocess_ms: f64,
}

/// A loaded YOLO-OBB model.
pub struct YoloDetector {
    session: Session,
    input_w: u32,
    input_h: u32,
    num_classes: usize,
    classes: Vec<protocol::ObjectClass>,
    score_threshold: f32,
    iou_threshold: f32,
    max_detections: usize,
    resized: Mat,
    /// A mono or BGRA frame converted to BGR.
    colour: Mat,
    input: Vec<f32>,
    /// Stage times of the last frame.
    pub times: StageTimes,
}

impl YoloDetector {
    /// Loads `model` (input `(1, 3, H, W)`, output `(1, 4 + nc + 1, N)`).
    pub fn new(
        model: &Path,
        library: Option<&Path>,
        threads: usize,
        score_threshold: f32,
        iou_threshold: f32,
        max_detections: usize,
    ) -> anyhow::Result<Self> {
        anyhow::ensure!(
            model.is_file(),
            "model file {} does not exist",
            model.display()
        );
        let env = environment(&onnxruntime_library(library)?)?;
        let session = Session::builder(env)
            .map_err(|e| anyhow::anyhow!("creating an ONNX Runtime session: {e}"))?
            .with_intra_threads(threads.max(1))
            .map_err(|e| anyhow::anyhow!("setting the thread count: {e}"))?
            .commit_from_file(model)
            .map_err(|e| anyhow::anyhow!("loading model {}: {e}", model.display()))?;
        let dims = |shape: Option<&[i64]>, what: &str| -> anyhow::Result<Vec<i64>> {
            shape
                .map(<[i64]>::to_vec)
                .with_context(|| format!("{}: the {what} is not a tensor", model.display()))
        };
        let input = dims(
            session
                .inputs()
                .first()
                .and_then(|i| i.dtype().tensor_shape().map(|s| &**s)),
            "input",
        )?;
        let output = dims(
            session
                .outputs()
                .first()
                .and_then(|o| o.dtype().tensor_shape().map(|s| &**s)),
            "output",
        )?;
        let metadata = session
            .metadata()
            .map(|m| ModelMetadata {
                task: m.custom("task"),
                names: m.custom("names"),
                end2end: m.custom("end2end"),
            })
            .unwrap_or_default();
        let num_classes =
            check_obb_model(&model.display().to_string(), &input, &output, &metadata)?;
        let (input_h, input_w) = (input[2] as u32, input[3] as u32);
        let classes = class_table(&metadata, num_classes);
        tracing::info!(
            model = %model.display(),
            names = metadata.names.as_deref().unwrap_or("(none)"),
            ?classes,
            "detector classes"
        );
        Ok(Self {
            session,
            input_w,
            input_h,
            num_classes,
            classes,
            score_threshold,
            iou_threshold,
            max_detections,
            resized: Mat::default(),
            colour: Mat::default(),
            input: vec![0.0; 3 * input_w as usize * input_h as usize],
            times: StageTimes::default(),
        })
    }

    /// The protocol class of each of the model's classes (by class index).
    pub fn classes(&self) -> &[protocol::ObjectClass] {
        &self.classes
    }

    /// Model input size `(W, H)`.
    pub fn input_size(&self) -> (u32, u32) {
        (self.input_w, self.input_h)
    }

    /// Detects in a BGR, mono (a grey or IR camera: the model sees it as grey BGR) or BGRA
    /// 8-bit frame; boxes in frame pixels, canonical, best first.
    pub fn detect(&mut self, frame: &Mat) -> anyhow::Result<Vec<Obb>> {
        let t0 = Instant::now();
        let (w, h) = (frame.cols(), frame.rows());
        anyhow::ensure!(w > 0 && h > 0, "empty frame");
        let conversion = match frame.channels() {
            3 => None,
            1 => Some(imgproc::COLOR_GRAY2BGR),
            4 => Some(imgproc::COLOR_BGRA2BGR),
            n => anyhow::bail!("a frame of {n} channels (the detector takes 1, 3 or 4)"),
        };
        anyhow::ensure!(
            frame.depth() == opencv::core::CV_8U,
            "a frame of OpenCV depth {} (the detector takes 8-bit frames, CV_8U)",
            frame.depth()
        );
        if let Some(code) = conversion {
            imgproc::cvt_color_def(frame, &mut self.colour, code)
                .context("converting the frame to BGR")?;
            let colour = std::mem::take(&mut self.colour);
            let result = self.detect(&colour);
            self.colour = colour;
            return result;
        }
        let lb = Letterbox::new(w as u32, h as u32, self.input_w, self.input_h)?;
        imgproc::resize(
            frame,
            &mut self.resized,
            Size::new(lb.resized_w as i32, lb.resized_h as i32),
            0.0,
            0.0,
            imgproc::INTER_LINEAR,
        )
        .context("resizing the frame")?;
        anyhow::ensure!(
            self.resized.is_continuous() || self.resized.rows() > 0,
            "resized frame is empty"
        );
        let stride = self
            .resized
            .mat_step()
            .first()
            .copied()
            .context("resized frame has no row stride")?;
        let bytes = self.resized.data_bytes().context("frame bytes")?;
        lb.fill_chw(bytes, stride, &mut self.input)?;
        let t1 = Instant::now();
        let shape = [1usize, 3, self.input_h as usize, self.input_w as usize];
        let tensor = TensorRef::from_array_view((shape, self.input.as_slice()))
            .map_err(|e| anyhow::anyhow!("building the input tensor: {e}"))?;
        let outputs = self
            .session
            .run(ort::inputs![tensor])
            .map_err(|e| anyhow::anyhow!("inference: {e}"))?;
        let t2 = Instant::now();
        let (out_shape, data) = outputs[0]
            .try_extract_tensor::<f32>()
            .map_err(|e| anyhow::anyhow!("reading the output tensor: {e}"))?;
        anyhow::ensure!(
            out_shape.len() == 3,
            "output rank {} is not 3",
            out_shape.len()
        );
        let (channels, anchors) = (out_shape[1] as usize, out_shape[2] as usize);
        let decoded = decode(
            data,
            channels,
            anchors,
            self.num_classes,
            self.score_threshold,
        )?;
        let kept = nms_rotated(decoded.boxes, self.iou_threshold, self.max_detections);
        let out: Vec<Obb> = kept.iter().map(|b| to_source(b, &lb)).collect();
        let t3 = Instant::now();
        self.times = StageTimes {
            preprocess_ms: (t1 - t0).as_secs_f64() * 1e3,
            inference_ms: (t2 - t1).as_secs_f64() * 1e3,
            postprocess_ms: (t3 - t2).as_secs_f64() * 1e3,
        };
        Ok(out)
    }
}
