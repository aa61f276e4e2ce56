//! The one error type of the decoding layer.

/// Why a letterbox, a preprocessing buffer or a raw model tensor was rejected.
///
/// Every variant describes a caller/model mismatch that would otherwise surface as a
/// panic or as silently wrong boxes, so the integrator can log it and skip the frame.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum DecodeError {
    /// A dimension that must be positive was zero (image sizes, anchors, classes...).
    #[error("zero-sized input: {what}")]
    ZeroSize {
        /// Which dimension was zero.
        what: &'static str,
    },

    /// The tensor's channel count is not `4 + num_classes + 1` (box, scores, angle).
    #[error(
        "tensor has {channels} channels, but 4 box + {num_classes} class + 1 angle = {expected} were expected"
    )]
    ChannelMismatch {
        /// Channels the caller said the tensor has.
        channels: usize,
        /// Classes the caller said the model predicts.
        num_classes: usize,
        /// `4 + num_classes + 1`.
        expected: usize,
    },

    /// The flat tensor length is not `channels × anchors`.
    #[error("tensor has {actual} values, but channels × anchors = {expected}")]
    TensorLength {
        /// `channels × anchors`.
        expected: usize,
        /// `output.len()`.
        actual: usize,
    },

    /// The CHW output buffer of [`crate::letterbox::Letterbox::fill_chw`] has the wrong length.
    #[error("output buffer has {actual} floats, but 3 × input_h × input_w = {expected}")]
    OutputSize {
        /// `3 × input_h × input_w`.
        expected: usize,
        /// `out.len()`.
        actual: usize,
    },

    /// The resized BGR image is too short for `resized_h` rows of `stride` bytes.
    #[error("resized image has {actual} bytes, but at least {needed} are needed")]
    ImageSize {
        /// `stride × (resized_h − 1) + 3 × resized_w`.
        needed: usize,
        /// `resized_bgr.len()`.
        actual: usize,
    },

    /// The row stride is shorter than one row of BGR pixels.
    #[error("row stride {stride} bytes is shorter than one row of {row_bytes} bytes")]
    Stride {
        /// The stride the caller passed.
        stride: usize,
        /// `3 × resized_w`.
        row_bytes: usize,
    },

    /// A hand-built [`crate::letterbox::Letterbox`] whose resized image plus padding
    /// does not fit inside the model input.
    #[error("inconsistent letterbox geometry: {what}")]
    Geometry {
        /// Which axis does not fit.
        what: &'static str,
    },

    /// A size computation overflowed `usize`.
    #[error("size overflow computing {what}")]
    Overflow {
        /// Which size overflowed.
        what: &'static str,
    },
}
