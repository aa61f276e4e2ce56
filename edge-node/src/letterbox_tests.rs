//! Tests of the letterbox geometry and the CHW fill.

use super::*;

/// Python reference, written the way ultralytics writes it (round = ties-to-even):
/// returns (r, new_w, new_h, left, top).
fn ultralytics_geometry(src_w: u32, src_h: u32, in_w: u32, in_h: u32) -> (f64, u32, u32, u32, u32) {
    let r = f64::min(
        f64::from(in_h) / f64::from(src_h),
        f64::from(in_w) / f64::from(src_w),
    );
    let new_w = (f64::from(src_w) * r).round_ties_even();
    let new_h = (f64::from(src_h) * r).round_ties_even();
    let dw = (f64::from(in_w) - new_w) / 2.0;
    let dh = (f64::from(in_h) - new_h) / 2.0;
    (
        r,
        new_w as u32,
        new_h as u32,
        (dw - 0.1).round_ties_even() as u32,
        (dh - 0.1).round_ties_even() as u32,
    )
}

fn geometry(lb: &Letterbox) -> (u32, u32, u32, u32) {
    (lb.resized_w, lb.resized_h, lb.pad_left, lb.pad_top)
}

#[test]
fn hd_720p_style_640x360_into_640() -> Result<(), DecodeError> {
    let lb = Letterbox::new(640, 360, 640, 640)?;
    assert_eq!(lb.scale, 1.0);
    // dh = (640 - 360) / 2 = 140 → top = round(139.9) = 140.
    assert_eq!(geometry(&lb), (640, 360, 0, 140));
    Ok(())
}

#[test]
fn full_hd_1920x1080_into_320() -> Result<(), DecodeError> {
    let lb = Letterbox::new(1920, 1080, 320, 320)?;
    assert!((lb.scale - 1.0 / 6.0).abs() < 1e-7);
    // new = (320, 180), dh = 70 → top = 70.
    assert_eq!(geometry(&lb), (320, 180, 0, 70));
    Ok(())
}

#[test]
fn portrait_100x300_into_320_has_half_pixel_pad() -> Result<(), DecodeError> {
    let lb = Letterbox::new(100, 300, 320, 320)?;
    assert!((lb.scale - 320.0 / 300.0).abs() < 1e-6);
    // new_w = round(106.67) = 107, dw = 106.5 → left = round(106.4) = 106 (right gets 107).
    assert_eq!(geometry(&lb), (107, 320, 106, 0));
    // The left edge of the frame lands on the first image column.
    let (x0, _) = lb.to_input(0.0, 0.0);
    assert_eq!(x0, 106.0);
    let (sx, _) = lb.to_source(106.0, 0.0);
    assert!(sx.abs() < 1e-6);
    Ok(())
}

#[test]
fn matches_python_reference_on_many_sizes() -> Result<(), DecodeError> {
    let sources = [
        (640, 360),
        (1920, 1080),
        (100, 300),
        (1280, 720),
        (1280, 5),
        (3, 1000),
        (777, 333),
        (640, 640),
        (320, 240),
        (4000, 3000),
        (1, 1),
    ];
    for &(sw, sh) in &sources {
        for &(iw, ih) in &[(640, 640), (320, 320), (640, 384), (1024, 576)] {
            let lb = Letterbox::new(sw, sh, iw, ih)?;
            let (r, nw, nh, left, top) = ultralytics_geometry(sw, sh, iw, ih);
            assert_eq!(lb.scale, r as f32, "{sw}x{sh} -> {iw}x{ih}");
            assert_eq!(geometry(&lb), (nw, nh, left, top), "{sw}x{sh} -> {iw}x{ih}");
            assert!(lb.pad_left + lb.resized_w <= iw && lb.pad_top + lb.resized_h <= ih);
        }
    }
    Ok(())
}

#[test]
fn resized_side_on_an_exact_half_rounds_to_even_like_python() -> Result<(), DecodeError> {
    // r = min(640/5, 640/1280) = 0.5 → src_h·r = 2.5 → Python round → 2 (not 3).
    let lb = Letterbox::new(1280, 5, 640, 640)?;
    assert_eq!(lb.resized_h, 2);
    // dh = 319 → top = round(318.9) = 319.
    assert_eq!(lb.pad_top, 319);
    Ok(())
}

#[test]
fn zero_sizes_are_errors() {
    assert!(matches!(
        Letterbox::new(0, 10, 640, 640),
        Err(DecodeError::ZeroSize { .. })
    ));
    assert!(matches!(
        Letterbox::new(10, 0, 640, 640),
        Err(DecodeError::ZeroSize { .. })
    ));
    assert!(matches!(
        Letterbox::new(10, 10, 0, 640),
        Err(DecodeError::ZeroSize { .. })
    ));
    assert!(matches!(
        Letterbox::new(10, 10, 640, 0),
        Err(DecodeError::ZeroSize { .. })
    ));
    // 1 × 100000 into 320²: resized width round(0.0032) = 0.
    assert!(matches!(
        Letterbox::new(1, 100_000, 320, 320),
        Err(DecodeError::ZeroSize { .. })
    ));
}

#[test]
fn to_source_inverts_to_input() -> Result<(), DecodeError> {
    for &(sw, sh, iw, ih) in &[
        (640, 360, 640, 640),
        (1920, 1080, 320, 320),
        (100, 300, 320, 320),
        (1280, 720, 640, 640),
    ] {
        let lb = Letterbox::new(sw, sh, iw, ih)?;
        // Points over the frame and somewhat outside it (boxes can overhang the edges).
        for i in -10..=60 {
            for j in -10..=60 {
                let x = i as f32 * sw as f32 / 50.0;
                let y = j as f32 * sh as f32 / 50.0;
                let (ix, iy) = lb.to_input(x, y);
                let (bx, by) = lb.to_source(ix, iy);
                let tol = 1e-3 * (1.0 + x.abs().max(y.abs()) / 1000.0);
                assert!(
                    (bx - x).abs() <= tol && (by - y).abs() <= tol,
                    "({x},{y}) -> ({bx},{by})"
                );
            }
        }
        // The frame's corners land on the resized image's corners.
        let (x1, y1) = lb.to_input(sw as f32, sh as f32);
        assert!((x1 - (lb.pad_left + lb.resized_w) as f32).abs() <= 0.5);
        assert!((y1 - (lb.pad_top + lb.resized_h) as f32).abs() <= 0.5);
    }
    Ok(())
}

/// A BGR image whose pixel (x, y) is (b, g, r) = (10x + y, 100 + x, 200 + y), laid out
/// with `stride` bytes per row (extra bytes are 0xEE garbage that must be ignored).
fn synthetic_bgr(w: usize, h: usize, stride: usize) -> Vec<u8> {
    let mut img = vec![0xEE; stride * h];
    for y in 0..h {
        for x in 0..w {
            let p = y * stride + 3 * x;
            img[p] = (10 * x + y) as u8;
            img[p + 1] = (100 + x) as u8;
            img[p + 2] = (200 + y) as u8;
        }
    }
    img
}

fn at(out: &[f32], lb: &Letterbox, channel: usize, x: usize, y: usize) -> f32 {
    let (iw, ih) = (lb.input_w as usize, lb.input_h as usize);
    out[channel * iw * ih + y * iw + x]
}

#[test]
fn fill_chw_pads_rows_and_swaps_bgr_to_rgb() -> Result<(), DecodeError> {
    // 4×2 frame into 4×4: scale 1, resized 4×2, one pad row above and one below.
    let lb = Letterbox::new(4, 2, 4, 4)?;
    assert_eq!(geometry(&lb), (4, 2, 0, 1));
    let stride = 14; // 12 bytes of pixels + 2 of row padding
    let img = synthetic_bgr(4, 2, stride);
    let mut out = vec![f32::NAN; lb.chw_len()];
    lb.fill_chw(&img, stride, &mut out)?;
    let pad = 114.0_f32 / 255.0;
    for c in 0..3 {
        for x in 0..4 {
            assert_eq!(at(&out, &lb, c, x, 0), pad);
            assert_eq!(at(&out, &lb, c, x, 3), pad);
        }
    }
    for y in 0..2 {
        for x in 0..4 {
            let (b, g, r) = ((10 * x + y) as f32, (100 + x) as f32, (200 + y) as f32);
            assert_eq!(at(&out, &lb, 0, x, y + 1), r / 255.0, "R at ({x},{y})");
            assert_eq!(at(&out, &lb, 1, x, y + 1), g / 255.0, "G at ({x},{y})");
            assert_eq!(at(&out, &lb, 2, x, y + 1), b / 255.0, "B at ({x},{y})");
        }
    }
    Ok(())
}

#[test]
fn fill_chw_pads_columns_and_accepts_an_unpadded_last_row() -> Result<(), DecodeError> {
    // 2×4 frame into 4×4: resized 2×4, one pad column left and one right.
    let lb = Letterbox::new(2, 4, 4, 4)?;
    assert_eq!(geometry(&lb), (2, 4, 1, 0));
    let stride = 8;
    let mut img = synthetic_bgr(2, 4, stride);
    img.truncate(stride * 3 + 6); // an OpenCV ROI ends right after its last pixel
    let mut out = vec![f32::NAN; lb.chw_len()];
    lb.fill_chw(&img, stride, &mut out)?;
    let pad = 114.0_f32 / 255.0;
    for c in 0..3 {
        for y in 0..4 {
            assert_eq!(at(&out, &lb, c, 0, y), pad);
            assert_eq!(at(&out, &lb, c, 3, y), pad);
        }
    }
    for y in 0..4 {
        for x in 0..2 {
            assert_eq!(at(&out, &lb, 0, x + 1, y), (200 + y) as f32 / 255.0);
            assert_eq!(at(&out, &lb, 2, x + 1, y), (10 * x + y) as f32 / 255.0);
        }
    }
    assert!(out.iter().all(|v| v.is_finite()), "every element written");
    Ok(())
}

#[test]
fn fill_chw_640_frame_writes_every_element() -> Result<(), DecodeError> {
    let lb = Letterbox::new(640, 360, 640, 640)?;
    let stride = 3 * 640;
    let img = vec![7u8; stride * 360];
    let mut out = vec![f32::NAN; lb.chw_len()];
    lb.fill_chw(&img, stride, &mut out)?;
    let pad = 114.0_f32 / 255.0;
    let seven = 7.0_f32 / 255.0;
    assert_eq!(out.iter().filter(|&&v| v == pad).count(), 3 * 640 * 280);
    assert_eq!(out.iter().filter(|&&v| v == seven).count(), 3 * 640 * 360);
    Ok(())
}

#[test]
fn fill_chw_rejects_bad_buffers() -> Result<(), DecodeError> {
    let lb = Letterbox::new(4, 2, 4, 4)?;
    let img = synthetic_bgr(4, 2, 12);
    let mut out = vec![0.0; lb.chw_len()];
    let mut short_out = vec![0.0; lb.chw_len() - 1];
    assert!(matches!(
        lb.fill_chw(&img, 12, &mut short_out),
        Err(DecodeError::OutputSize {
            expected: 48,
            actual: 47
        })
    ));
    assert!(matches!(
        lb.fill_chw(&img, 11, &mut out),
        Err(DecodeError::Stride {
            stride: 11,
            row_bytes: 12
        })
    ));
    assert!(matches!(
        lb.fill_chw(&img[..23], 12, &mut out),
        Err(DecodeError::ImageSize {
            needed: 24,
            actual: 23
        })
    ));
    let broken = Letterbox { pad_top: 3, ..lb };
    assert!(matches!(
        broken.fill_chw(&img, 12, &mut out),
        Err(DecodeError::Geometry { .. })
    ));
    Ok(())
}
