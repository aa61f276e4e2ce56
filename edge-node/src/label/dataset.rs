//! The labeling run's output: an ultralytics YOLO-OBB dataset folder.
//!
//! ```text
//! <dir>/images/{train,val,test}/<video>_<frame>.jpg
//! <dir>/labels/{train,val,test}/<video>_<frame>.txt   one line: 0 x1 y1 … x4 y4 (normalised)
//! <dir>/data.yaml                                   path, train, val, test, names {0: drone}
//! <dir>/labels.csv       every considered frame: status, centre, area, relative tilt, box, split
//! <dir>/absolute.csv     the absolute weak tilt of every labeled frame (side file)
//! <dir>/contact_sheet.png, <dir>/preview.avi          optional
//! ```
//!
//! The split is by blocks of consecutive frames (neighbouring frames are near copies; a
//! per-frame split would put copies of validation frames in training), shuffled with a seed.
//! Everything is written to `.<dir>.partial-<pid>` next to `<dir>` and renamed at the end; on
//! an error the partial folder is removed.

use super::config::{ImageFormat, LabelConfig};
use super::pipeline::{frame_bar, LabelOptions};
use super::weak::FrameLabel;
use crate::node::draw_obb;
use crate::obb::Obb;
use anyhow::{bail, Context, Result};
use opencv::core::{Mat, Point, Rect, Scalar, Size, Vector, CV_8UC3};
use opencv::imgcodecs;
use opencv::imgproc;
use opencv::prelude::*;
use opencv::videoio::{VideoCapture, VideoWriter, CAP_OPENCV_MJPEG};
use rand::seq::SliceRandom;
use rand::SeedableRng;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// Consecutive frames that always land in the same split.
pub const SPLIT_BLOCK_FRAMES: u64 = 30;

/// Cells of the contact sheet (8 per row) and their size (px).
const SHEET_CELLS: usize = 48;
const SHEET_COLUMNS: usize = 8;
const CELL_PX: i32 = 128;

/// Where a dataset went.
#[derive(Debug, Clone, Default)]
pub struct DatasetSummary {
    /// The dataset folder.
    pub dir: PathBuf,
    /// Training images.
    pub train: u64,
    /// Validation images.
    pub val: u64,
    /// Test images.
    pub test: u64,
}

/// One of the three splits.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Split {
    /// Training.
    Train,
    /// Validation.
    Val,
    /// Test.
    Test,
}

impl Split {
    /// Folder name.
    pub fn name(self) -> &'static str {
        match self {
            Split::Train => "train",
            Split::Val => "val",
            Split::Test => "test",
        }
    }
}

/// Fails when the output folder exists and may not be replaced.
pub fn check_output(dir: &Path, force: bool) -> Result<()> {
    if dir.exists() && !force {
        bail!(
            "output folder {} already exists (pass --force to replace it)",
            dir.display()
        );
    }
    Ok(())
}

/// Splits frames by blocks of [`SPLIT_BLOCK_FRAMES`]: blocks are shuffled with `seed`, then
/// filled into train until its fraction is reached, then val, then test.
pub fn assign_splits(frames: &[u64], train: f64, val: f64, seed: u64) -> Vec<Split> {
    let mut sizes: std::collections::BTreeMap<u64, usize> = Default::default();
    for f in frames {
        *sizes.entry(f / SPLIT_BLOCK_FRAMES).or_default() += 1;
    }
    let mut order: Vec<(u64, usize)> = sizes.into_iter().collect();
    order.shuffle(&mut rand_chacha::ChaCha8Rng::seed_from_u64(seed));
    let n = frames.len() as f64;
    let mut of_block = std::collections::HashMap::new();
    let mut taken = 0usize;
    for (b, in_block) in order {
        let done = taken as f64 / n.max(1.0);
        let split = if done < train - 1e-12 {
            Split::Train
        } else if done < train + val - 1e-12 {
            Split::Val
        } else {
            Split::Test
        };
        of_block.insert(b, split);
        taken += in_block;
    }
    frames
        .iter()
        .map(|f| of_block[&(f / SPLIT_BLOCK_FRAMES)])
        .collect()
}

/// Removes the partial folder unless the dataset was completed.
struct Partial {
    dir: PathBuf,
    done: bool,
}

impl Drop for Partial {
    fn drop(&mut self) {
        if !self.done {
            let _ = std::fs::remove_dir_all(&self.dir);
        }
    }
}

fn create(dir: &Path) -> Result<()> {
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))
}

fn write_text(path: &Path, text: &str) -> Result<()> {
    std::fs::write(path, text).with_context(|| format!("writing {}", path.display()))
}

fn colour(label: &FrameLabel) -> Scalar {
    if label.interpolated {
        Scalar::new(0.0, 220.0, 255.0, 0.0)
    } else {
        Scalar::new(0.0, 255.0, 0.0, 0.0)
    }
}

/// Draws a label's box and a short caption.
fn draw_label(frame: &mut Mat, label: &FrameLabel, thickness: i32) -> Result<()> {
    draw_obb(frame, &label.obb, colour(label), thickness)?;
    imgproc::put_text(
        frame,
        &format!(
            "{} r{:+.0} p{:+.0}",
            label.frame,
            label.roll_rel.to_degrees(),
            label.pitch_rel.to_degrees()
        ),
        Point::new(label.u as i32 + 8, label.v as i32 - 8),
        imgproc::FONT_HERSHEY_SIMPLEX,
        0.4,
        colour(label),
        1,
        imgproc::LINE_AA,
        false,
    )?;
    Ok(())
}

/// A contact-sheet cell: the frame around the label, box drawn, scaled to the cell.
fn crop_cell(frame: &Mat, label: &FrameLabel) -> Result<Mat> {
    let (w, h) = (frame.cols(), frame.rows());
    let side = (4.0 * label.obb.w.max(label.obb.h)).clamp(64.0, w.min(h) as f32) as i32;
    let x = (label.u as i32 - side / 2).clamp(0, w - side);
    let y = (label.v as i32 - side / 2).clamp(0, h - side);
    let mut crop = Mat::roi(frame, Rect::new(x, y, side, side))?.try_clone()?;
    let shifted = Obb {
        cx: label.obb.cx - x as f32,
        cy: label.obb.cy - y as f32,
        ..label.obb
    };
    draw_obb(&mut crop, &shifted, colour(label), 1)?;
    let mut cell = Mat::default();
    imgproc::resize(
        &crop,
        &mut cell,
        Size::new(CELL_PX, CELL_PX),
        0.0,
        0.0,
        imgproc::INTER_LINEAR,
    )?;
    imgproc::put_text(
        &mut cell,
        &label.frame.to_string(),
        Point::new(3, 12),
        imgproc::FONT_HERSHEY_SIMPLEX,
        0.35,
        Scalar::new(255.0, 255.0, 255.0, 0.0),
        1,
        imgproc::LINE_AA,
        false,
    )?;
    Ok(cell)
}

/// Writes the dataset of a labeled recording (see the module documentation), reading the
/// video's first `frames_read` frames again from `cap`.
pub fn write(
    cfg: &LabelConfig,
    opts: &LabelOptions,
    mut cap: VideoCapture,
    labels: &[Option<FrameLabel>],
    fps: f64,
    size: (u32, u32),
    frames_read: u64,
) -> Result<DatasetSummary> {
    let out = &cfg.output;
    let name = out
        .dir
        .file_name()
        .map(|n| n.to_string_lossy().to_string())
        .unwrap_or_else(|| "dataset".into());
    let parent = out.dir.parent().unwrap_or(Path::new("."));
    let final_dir = std::path::absolute(&out.dir).unwrap_or_else(|_| out.dir.clone());
    let mut partial = Partial {
        dir: parent.join(format!(".{name}.partial-{}", std::process::id())),
        done: false,
    };
    let tmp = partial.dir.clone();
    let tmp = tmp.as_path();
    let _ = std::fs::remove_dir_all(tmp);
    for kind in ["images", "labels"] {
        for split in [Split::Train, Split::Val, Split::Test] {
            create(&tmp.join(kind).join(split.name()))?;
        }
    }
    let stem: String = cfg
        .video
        .file_stem()
        .map(|s| s.to_string_lossy().to_string())
        .unwrap_or_else(|| "frame".into())
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '-' {
                c
            } else {
                '_'
            }
        })
        .collect();
    let ext = match out.image_format {
        ImageFormat::Jpg => "jpg",
        ImageFormat::Png => "png",
    };
    let params: Vector<i32> = match out.image_format {
        ImageFormat::Jpg => Vector::from_slice(&[imgcodecs::IMWRITE_JPEG_QUALITY, 95]),
        ImageFormat::Png => Vector::from_slice(&[imgcodecs::IMWRITE_PNG_COMPRESSION, 3]),
    };

    // Which labeled frames go into the dataset, and where.
    let kept: Vec<&FrameLabel> = labels
        .iter()
        .flatten()
        .filter(|l| (l.frame - cfg.start_frame).is_multiple_of(out.every_nth))
        .collect();
    let kept_frames: Vec<u64> = kept.iter().map(|l| l.frame).collect();
    let splits = assign_splits(&kept_frames, cfg.split.train, cfg.split.val, cfg.split.seed);
    let split_of: std::collections::HashMap<u64, Split> = kept_frames
        .iter()
        .copied()
        .zip(splits.iter().copied())
        .collect();
    let label_of: std::collections::HashMap<u64, &FrameLabel> =
        labels.iter().flatten().map(|l| (l.frame, l)).collect();
    let sheet_frames: std::collections::HashSet<u64> = if kept.is_empty() {
        Default::default()
    } else {
        let n = kept.len().min(SHEET_CELLS);
        (0..n).map(|i| kept[i * kept.len() / n].frame).collect()
    };

    let mut preview = if out.preview {
        let path = tmp.join("preview.avi");
        let fourcc = VideoWriter::fourcc('M', 'J', 'P', 'G')?;
        let (w, h) = size;
        let writer = VideoWriter::new_with_backend(
            path.display().to_string().as_str(),
            CAP_OPENCV_MJPEG,
            fourcc,
            fps,
            Size::new(w as i32, h as i32),
            true,
        )
        .with_context(|| format!("creating {}", path.display()))?;
        anyhow::ensure!(
            writer.is_opened().unwrap_or(false),
            "{}: OpenCV could not open an MJPG writer",
            path.display()
        );
        Some(writer)
    } else {
        None
    };

    let mut cells: Vec<Mat> = Vec::new();
    let mut summary = DatasetSummary {
        dir: final_dir.clone(),
        ..Default::default()
    };
    let pb = frame_bar(frames_read, opts.show_progress, "write");
    let mut frame = Mat::default();
    for k in 0..frames_read {
        if !cap
            .read(&mut frame)
            .with_context(|| format!("reading frame {k} of {} again", cfg.video.display()))?
            || frame.empty()
        {
            bail!(
                "{}: frame {k} could not be read on the second pass (the file changed?)",
                cfg.video.display()
            );
        }
        pb.inc(1);
        let label = label_of.get(&k).copied();
        if let (Some(l), Some(split)) = (label, split_of.get(&k)) {
            let file = format!("{stem}_{k:06}");
            let image = tmp
                .join("images")
                .join(split.name())
                .join(format!("{file}.{ext}"));
            let ok = imgcodecs::imwrite(image.display().to_string(), &frame, &params)
                .with_context(|| format!("writing {}", image.display()))?;
            anyhow::ensure!(ok, "OpenCV could not write {}", image.display());
            let txt = tmp
                .join("labels")
                .join(split.name())
                .join(format!("{file}.txt"));
            write_text(&txt, &format!("{}\n", l.yolo_line))?;
            match split {
                Split::Train => summary.train += 1,
                Split::Val => summary.val += 1,
                Split::Test => summary.test += 1,
            }
            if out.contact_sheet && sheet_frames.contains(&k) {
                cells.push(crop_cell(&frame, l)?);
            }
        }
        if let Some(w) = preview.as_mut() {
            if k >= cfg.start_frame {
                if let Some(l) = label {
                    draw_label(&mut frame, l, 1)?;
                }
                w.write(&frame)?;
            }
        }
    }
    pb.finish_and_clear();
    if let Some(mut w) = preview {
        w.release()?;
    }
    if out.contact_sheet && !cells.is_empty() {
        let rows = cells.len().div_ceil(SHEET_COLUMNS);
        let mut sheet = Mat::new_rows_cols_with_default(
            rows as i32 * CELL_PX,
            (SHEET_COLUMNS as i32) * CELL_PX,
            CV_8UC3,
            Scalar::all(0.0),
        )?;
        for (i, cell) in cells.iter().enumerate() {
            let (r, c) = ((i / SHEET_COLUMNS) as i32, (i % SHEET_COLUMNS) as i32);
            let mut dst = Mat::roi_mut(
                &mut sheet,
                Rect::new(c * CELL_PX, r * CELL_PX, CELL_PX, CELL_PX),
            )?;
            cell.copy_to(&mut dst)?;
        }
        let path = tmp.join("contact_sheet.png");
        imgcodecs::imwrite_def(path.display().to_string(), &sheet)
            .with_context(|| format!("writing {}", path.display()))?;
    }

    write_text(
        &tmp.join("labels.csv"),
        &labels_csv(cfg, labels, &split_of, &stem, ext),
    )?;
    write_text(&tmp.join("absolute.csv"), &absolute_csv(labels))?;
    write_text(
        &tmp.join("data.yaml"),
        &format!(
            "# Weak-prior YOLO-OBB labels made by `edge-node label` from {}\n\
             path: {}\ntrain: images/train\nval: images/val\ntest: images/test\nnames:\n  0: drone\n",
            cfg.video.display(),
            final_dir.display()
        ),
    )?;
    if out.dir.exists() {
        std::fs::remove_dir_all(&out.dir)
            .with_context(|| format!("removing the old {}", out.dir.display()))?;
    }
    std::fs::rename(tmp, &out.dir)
        .with_context(|| format!("renaming {} to {}", tmp.display(), out.dir.display()))?;
    partial.done = true;
    Ok(summary)
}

/// `labels.csv`: one row per considered frame.
fn labels_csv(
    cfg: &LabelConfig,
    labels: &[Option<FrameLabel>],
    split_of: &std::collections::HashMap<u64, Split>,
    stem: &str,
    ext: &str,
) -> String {
    let mut s = String::from(
        "frame,t_ns,status,u,v,area_px2,roll_rel_rad,pitch_rel_rad,box_cx,box_cy,box_w,box_h,box_angle_rad,split,image\n",
    );
    for (i, l) in labels.iter().enumerate() {
        let frame = cfg.start_frame + i as u64;
        match l {
            None => {
                let _ = writeln!(s, "{frame},,missing,,,,,,,,,,,,");
            }
            Some(l) => {
                let split = split_of.get(&frame);
                let _ = writeln!(
                    s,
                    "{frame},{},{},{},{},{},{},{},{},{},{},{},{},{},{}",
                    l.t_ns,
                    if l.interpolated {
                        "interpolated"
                    } else {
                        "detected"
                    },
                    l.u,
                    l.v,
                    l.area,
                    l.roll_rel,
                    l.pitch_rel,
                    l.obb.cx,
                    l.obb.cy,
                    l.obb.w,
                    l.obb.h,
                    l.obb.angle,
                    split.map_or("", |s| s.name()),
                    split.map_or(String::new(), |s| format!(
                        "images/{}/{stem}_{frame:06}.{ext}",
                        s.name()
                    ))
                );
            }
        }
    }
    s
}

/// `absolute.csv`: the absolute weak tilt of every labeled frame, with its line of sight.
fn absolute_csv(labels: &[Option<FrameLabel>]) -> String {
    let mut s = String::from("frame,t_ns,u,v,az_rad,el_rad,roll_rad,pitch_rad,pitch_abs_rad\n");
    for l in labels.iter().flatten() {
        let _ = writeln!(
            s,
            "{},{},{},{},{},{},{},{},{}",
            l.frame,
            l.t_ns,
            l.u,
            l.v,
            l.az,
            l.el,
            l.absolute.roll,
            l.absolute.pitch,
            l.absolute.pitch.abs()
        );
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn splits_follow_the_fractions_by_whole_blocks() {
        let frames: Vec<u64> = (0..3000).collect();
        let s = assign_splits(&frames, 0.7, 0.2, 7);
        let count = |x: Split| s.iter().filter(|y| **y == x).count() as f64 / 3000.0;
        assert!(
            (count(Split::Train) - 0.7).abs() < 0.011,
            "{}",
            count(Split::Train)
        );
        assert!((count(Split::Val) - 0.2).abs() < 0.011);
        assert!((count(Split::Test) - 0.1).abs() < 0.011);
        for (f, split) in frames.iter().zip(&s) {
            assert_eq!(
                *split,
                s[(f / SPLIT_BLOCK_FRAMES * SPLIT_BLOCK_FRAMES) as usize]
            );
        }
        assert_eq!(s, assign_splits(&frames, 0.7, 0.2, 7), "seeded");
        assert_ne!(s, assign_splits(&frames, 0.7, 0.2, 8));
        assert!(assign_splits(&[], 0.7, 0.2, 0).is_empty());
    }
}
