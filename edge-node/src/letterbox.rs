//! Letterbox geometry and CHW tensor filling, bit-compatible with ultralytics'
//! `LetterBox(auto=False, scale_fill=False, scaleup=True, center=True)` followed by the
//! predictor's `BGR → RGB`, `HWC → CHW`, `/ 255` preprocessing.
//!
//! Ultralytics (`ultralytics/data/augment.py`, `LetterBox.__call__`) computes, in Python
//! floats (f64) with Python's `round` (ties to even):
//!
//! ```text
//! r         = min(in_h / src_h, in_w / src_w)
//! new_unpad = (round(src_w * r), round(src_h * r))
//! dw, dh    = (in_w - new_w) / 2, (in_h - new_h) / 2
//! top, left = round(dh - 0.1), round(dw - 0.1)      # bottom/right take the rest
//! ```
//!
//! [`Letterbox::new`] repeats exactly that. The resize itself is left to the caller
//! (OpenCV `INTER_LINEAR` to `resized_w × resized_h`, as ultralytics does).

use crate::error::DecodeError;

/// The grey level ultralytics pads with (`(114, 114, 114)`), before the `/ 255`.
pub const PAD_VALUE: u8 = 114;

/// Geometry of ultralytics' LetterBox(auto=False, scale_fill=False, scaleup=True, center=True).
///
/// Kept as plain data so the integrator can log it and reuse it for every frame of a
/// stream (the geometry only depends on the four sizes).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Letterbox {
    /// Source (camera frame) width in pixels.
    pub src_w: u32,
    /// Source (camera frame) height in pixels.
    pub src_h: u32,
    /// Model input width in pixels.
    pub input_w: u32,
    /// Model input height in pixels.
    pub input_h: u32,
    /// Frame-to-input scale `r = min(input_h / src_h, input_w / src_w)`.
    pub scale: f32,
    /// Width the frame must be resized to before [`Letterbox::fill_chw`].
    pub resized_w: u32,
    /// Height the frame must be resized to before [`Letterbox::fill_chw`].
    pub resized_h: u32,
    /// Pad columns left of the resized image (`round(dw − 0.1)`).
    pub pad_left: u32,
    /// Pad rows above the resized image (`round(dh − 0.1)`).
    pub pad_top: u32,
}

impl Letterbox {
    /// Computes the letterbox geometry for a `src_w × src_h` frame fed to an
    /// `input_w × input_h` model, exactly as ultralytics does (see the module docs).
    ///
    /// Fails with [`DecodeError::ZeroSize`] on a zero dimension, or when the frame is so
    /// elongated that one resized side rounds to zero pixels.
    pub fn new(src_w: u32, src_h: u32, input_w: u32, input_h: u32) -> Result<Self, DecodeError> {
        if src_w == 0 || src_h == 0 {
            return Err(DecodeError::ZeroSize {
                what: "source frame",
            });
        }
        if input_w == 0 || input_h == 0 {
            return Err(DecodeError::ZeroSize {
                what: "model input",
            });
        }
        let (sw, sh) = (f64::from(src_w), f64::from(src_h));
        let (iw, ih) = (f64::from(input_w), f64::from(input_h));
        let r = (ih / sh).min(iw / sw);
        // Python's round() is round-half-to-even; `src * r` can land on .5 exactly.
        // The clamp only guards float noise: src * r <= in by construction of r.
        let new_w = (sw * r).round_ties_even().min(iw);
        let new_h = (sh * r).round_ties_even().min(ih);
        if new_w < 1.0 || new_h < 1.0 {
            return Err(DecodeError::ZeroSize {
                what: "resized frame (aspect ratio too extreme for the model input)",
            });
        }
        let dw = (iw - new_w) / 2.0;
        let dh = (ih - new_h) / 2.0;
        // dw - 0.1 is never a tie (dw is a multiple of 0.5), and it is >= -0.1, so >= 0 after rounding.
        let left = (dw - 0.1).round_ties_even().max(0.0);
        let top = (dh - 0.1).round_ties_even().max(0.0);
        // All four values are integers in [0, u32::MAX] here, so the casts are exact.
        Ok(Self {
            src_w,
            src_h,
            input_w,
            input_h,
            scale: r as f32,
            resized_w: new_w as u32,
            resized_h: new_h as u32,
            pad_left: left as u32,
            pad_top: top as u32,
        })
    }

    /// Maps a point from frame pixels to model-input pixels (`p · scale + pad`).
    pub fn to_input(&self, x: f32, y: f32) -> (f32, f32) {
        (
            x * self.scale + self.pad_left as f32,
            y * self.scale + self.pad_top as f32,
        )
    }

    /// Maps a point from model-input pixels back to frame pixels (inverse of [`Self::to_input`]).
    ///
    /// Uses the pads actually applied by `LetterBox`; see the crate docs for the 1 px
    /// difference to ultralytics' `scale_boxes` on frames whose `src · r` is fractional.
    pub fn to_source(&self, x: f32, y: f32) -> (f32, f32) {
        (
            (x - self.pad_left as f32) / self.scale,
            (y - self.pad_top as f32) / self.scale,
        )
    }

    /// Length of the CHW float buffer [`Self::fill_chw`] writes: `3 × input_h × input_w`.
    pub fn chw_len(&self) -> usize {
        3 * self.input_w as usize * self.input_h as usize
    }

    /// Fills `out` (len 3*input_h*input_w, CHW, RGB order, value/255) from an already RESIZED
    /// BGR8 image (resized_w × resized_h, row stride `stride` bytes), padding with 114/255.
    ///
    /// This is the per-frame hot path: one bounds check per row, none per pixel, and a
    /// 256-entry lookup table instead of a division (the table holds `v as f32 / 255.0`,
    /// so values are bit-identical to ultralytics' float32 `im / 255`).
    /// `resized_bgr` may be longer than needed and its last row may be unpadded
    /// (`len ≥ stride · (resized_h − 1) + 3 · resized_w`), as with an OpenCV ROI.
    pub fn fill_chw(
        &self,
        resized_bgr: &[u8],
        stride: usize,
        out: &mut [f32],
    ) -> Result<(), DecodeError> {
        let iw = self.input_w as usize;
        let ih = self.input_h as usize;
        let rw = self.resized_w as usize;
        let rh = self.resized_h as usize;
        let left = self.pad_left as usize;
        let top = self.pad_top as usize;
        if iw == 0 || ih == 0 {
            return Err(DecodeError::ZeroSize {
                what: "model input",
            });
        }
        if rw == 0 || rh == 0 {
            return Err(DecodeError::ZeroSize {
                what: "resized frame",
            });
        }
        // Guards against a hand-built, inconsistent Letterbox (the fields are public).
        let right = left
            .checked_add(rw)
            .filter(|&r| r <= iw)
            .ok_or(DecodeError::Geometry {
                what: "pad_left + resized_w exceeds input_w",
            })?;
        let bottom = top
            .checked_add(rh)
            .filter(|&b| b <= ih)
            .ok_or(DecodeError::Geometry {
                what: "pad_top + resized_h exceeds input_h",
            })?;

        let plane = iw.checked_mul(ih).ok_or(DecodeError::Overflow {
            what: "input plane size",
        })?;
        let expected = plane.checked_mul(3).ok_or(DecodeError::Overflow {
            what: "CHW buffer size",
        })?;
        if out.len() != expected {
            return Err(DecodeError::OutputSize {
                expected,
                actual: out.len(),
            });
        }
        let row_bytes = rw.checked_mul(3).ok_or(DecodeError::Overflow {
            what: "image row size",
        })?;
        if stride < row_bytes {
            return Err(DecodeError::Stride { stride, row_bytes });
        }
        let needed = stride
            .checked_mul(rh - 1)
            .and_then(|n| n.checked_add(row_bytes))
            .ok_or(DecodeError::Overflow {
                what: "image buffer size",
            })?;
        if resized_bgr.len() < needed {
            return Err(DecodeError::ImageSize {
                needed,
                actual: resized_bgr.len(),
            });
        }

        let lut: [f32; 256] = std::array::from_fn(|v| v as f32 / 255.0);
        let pad = lut[usize::from(PAD_VALUE)];

        let (r_plane, rest) = out.split_at_mut(plane);
        let (g_plane, b_plane) = rest.split_at_mut(plane);
        let rows = r_plane
            .chunks_exact_mut(iw)
            .zip(g_plane.chunks_exact_mut(iw))
            .zip(b_plane.chunks_exact_mut(iw));
        for (y, ((r_row, g_row), b_row)) in rows.enumerate() {
            if !(top..bottom).contains(&y) {
                r_row.fill(pad);
                g_row.fill(pad);
                b_row.fill(pad);
                continue;
            }
            // (y - top) < rh, so start + row_bytes <= needed <= len: in range.
            let start = (y - top) * stride;
            let Some(src) = resized_bgr.get(start..start + row_bytes) else {
                // Unreachable after the length check; fail rather than panic.
                return Err(DecodeError::ImageSize {
                    needed,
                    actual: resized_bgr.len(),
                });
            };
            for row in [&mut *r_row, &mut *g_row, &mut *b_row] {
                row[..left].fill(pad);
                row[right..].fill(pad);
            }
            let pixels = r_row[left..right]
                .iter_mut()
                .zip(g_row[left..right].iter_mut())
                .zip(b_row[left..right].iter_mut())
                .zip(src.chunks_exact(3));
            for (((r, g), b), bgr) in pixels {
                *b = lut[usize::from(bgr[0])];
                *g = lut[usize::from(bgr[1])];
                *r = lut[usize::from(bgr[2])];
            }
        }
        Ok(())
    }
}

#[cfg(test)]
#[path = "letterbox_tests.rs"]
mod tests;
