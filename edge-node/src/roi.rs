//! The closed-loop region of interest (issue 12, item 3): the fusion center's track, predicted
//! to a frame's capture time and projected through the camera's pose and lens, picks a crop of
//! the ROI model's input size around the target, so the detector sees it at full resolution
//! (no downscaling) and on fewer pixels. The whole frame is scanned instead every
//! `full_scan_every` frames, and whenever the track is missing, stale, too uncertain for the
//! crop or predicted outside the image. When the crops find nothing `miss_limit` frames in a
//! row, a full scan checks the track: a box inside the crop confirms it, a box elsewhere
//! refutes it, and no box at all leaves it standing (the target is not detectable just now:
//! crops are cheaper than full scans that find nothing either). A refuted track is checked by
//! a full scan on every frame until one finds a box inside its crop, or `miss_limit` in a row
//! find nothing. Each full scan is counted by its reason in the edge status.
//!
//! The track comes from `tiltfuse/<site>/track` (live) or from an estimates CSV (`--track-csv`,
//! for recorded sources and the evaluation), delayed by the loop's latency.

use crate::camera::CameraGeometry;
use crate::obb::Obb;
use nalgebra::Vector3;
use protocol::files::EstimateRow;
use protocol::geometry::CameraPose;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::PathBuf;

/// `[roi]`: detect on a crop around the track's prediction.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RoiConfig {
    /// The YOLO-OBB model run on the crop; the crop is its input size (e.g.
    /// `models/drone-obb-320.onnx`: 320×320 crops, ~4× less inference than the 640 model).
    /// Thresholds, threads and the ONNX Runtime library are the `[detector]`'s.
    pub model: PathBuf,
    /// Scan the whole frame at least once every this many frames (≥ 1; 1 = never crop).
    #[serde(default = "default_full_scan_every")]
    pub full_scan_every: u32,
    /// A track older than this at the frame's capture time is stale (s, > 0).
    #[serde(default = "default_max_track_age_s")]
    pub max_track_age_s: f64,
    /// Crops in a row that found nothing before a full scan checks the track (≥ 1); also the
    /// full scans in a row that find nothing at all before a refuted track is tried again.
    #[serde(default = "default_miss_limit")]
    pub miss_limit: u32,
    /// The crop must hold the prediction's `gate_sigma`-σ disc (> 0).
    #[serde(default = "default_gate_sigma")]
    pub gate_sigma: f64,
    /// Acceleration the target may have beyond the track's own between the track's time and
    /// the frame's (m/s², ≥ 0): it widens the disc by `½ a dt²`.
    #[serde(default = "default_maneuver_accel")]
    pub maneuver_accel_mps2: f64,
    /// Room kept between the disc and the crop's edge for the box itself (px, ≥ 0).
    #[serde(default = "default_box_margin_px")]
    pub box_margin_px: f64,
}

fn default_full_scan_every() -> u32 {
    30
}
fn default_max_track_age_s() -> f64 {
    0.5
}
fn default_miss_limit() -> u32 {
    5
}
fn default_gate_sigma() -> f64 {
    3.0
}
fn default_maneuver_accel() -> f64 {
    6.0
}
fn default_box_margin_px() -> f64 {
    24.0
}

impl RoiConfig {
    /// The first value out of range, as (field, value, what it must be).
    pub fn invalid(&self) -> Option<(&'static str, f64, &'static str)> {
        let checks: [(&'static str, f64, bool, &'static str); 6] = [
            (
                "roi.full_scan_every",
                f64::from(self.full_scan_every),
                self.full_scan_every >= 1,
                ">= 1",
            ),
            (
                "roi.max_track_age_s",
                self.max_track_age_s,
                self.max_track_age_s.is_finite() && self.max_track_age_s > 0.0,
                "finite and > 0",
            ),
            (
                "roi.miss_limit",
                f64::from(self.miss_limit),
                self.miss_limit >= 1,
                ">= 1",
            ),
            (
                "roi.gate_sigma",
                self.gate_sigma,
                self.gate_sigma.is_finite() && self.gate_sigma > 0.0,
                "finite and > 0",
            ),
            (
                "roi.maneuver_accel_mps2",
                self.maneuver_accel_mps2,
                self.maneuver_accel_mps2.is_finite() && self.maneuver_accel_mps2 >= 0.0,
                "finite and >= 0",
            ),
            (
                "roi.box_margin_px",
                self.box_margin_px,
                self.box_margin_px.is_finite() && self.box_margin_px >= 0.0,
                "finite and >= 0",
            ),
        ];
        checks
            .into_iter()
            .find(|c| !c.2)
            .map(|(field, value, _, must)| (field, value, must))
    }
}

/// Why a frame was scanned whole instead of cropped (the edge status counts each).
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum FullReason {
    /// The periodic full scan (`full_scan_every`).
    Periodic,
    /// No track has arrived.
    NoTrack,
    /// The newest track is older than `max_track_age_s` at the frame's time.
    Stale,
    /// The prediction's disc does not fit in a crop.
    Uncertain,
    /// The prediction is behind the camera or outside the image.
    Outside,
    /// The frame is not larger than the crop.
    SmallFrame,
}

impl FullReason {
    /// The key in [`protocol::status::EdgeStatus::full_scans`].
    pub fn key(self) -> &'static str {
        match self {
            FullReason::Periodic => "periodic",
            FullReason::NoTrack => "no_track",
            FullReason::Stale => "stale",
            FullReason::Uncertain => "uncertain",
            FullReason::Outside => "outside",
            FullReason::SmallFrame => "small_frame",
        }
    }
}

/// What to run the detector on for one frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Scan {
    /// The crop whose top-left pixel is `(x0, y0)` (the ROI model's input size).
    Crop {
        /// Left column of the crop in the frame.
        x0: i32,
        /// Top row of the crop in the frame.
        y0: i32,
        /// Predicted pixel of the target (frame pixels).
        predicted: (f64, f64),
    },
    /// The whole frame, for this reason.
    Full(FullReason),
    /// The whole frame, to check the track: after `miss_limit` crops found nothing (counted as
    /// `verify`) and while it is refuted (`refuted`). A box in the track's crop at `(x0, y0)`
    /// confirms it, a box elsewhere refutes it.
    Verify {
        /// Left column of the track's crop.
        x0: i32,
        /// Top row of the track's crop.
        y0: i32,
        /// The track is refuted (a check found the target elsewhere).
        refuted: bool,
    },
}

/// Moves a box found in a crop whose top-left pixel is `(x0, y0)` into frame pixels: pixel
/// `(i, j)` of the crop is pixel `(x0 + i, y0 + j)` of the frame, so only the centre moves.
pub fn to_frame(b: &Obb, x0: i32, y0: i32) -> Obb {
    Obb {
        cx: b.cx + x0 as f32,
        cy: b.cy + y0 as f32,
        ..*b
    }
}

/// The target's predicted position (world, m) and the radius of its `gate_sigma` disc (m)
/// at `t_ns`, from a track of time `track.t_ns`.
pub fn predict(track: &EstimateRow, t_ns: i64, cfg: &RoiConfig) -> (Vector3<f64>, f64) {
    let dt = (t_ns - track.t_ns) as f64 * 1e-9;
    let p = Vector3::from(track.p);
    let v = Vector3::from(track.v);
    let a = Vector3::from(track.a);
    let predicted = p + v * dt + a * (0.5 * dt * dt);
    let sigma = track
        .sigma_p
        .iter()
        .copied()
        .filter(|s| s.is_finite())
        .fold(0.0_f64, f64::max);
    let radius = cfg.gate_sigma * sigma + 0.5 * cfg.maneuver_accel_mps2 * dt * dt;
    (predicted, radius)
}

/// Decides, frame by frame, whether to crop or scan whole, and keeps the counts.
#[derive(Debug, Clone)]
pub struct RoiPlanner {
    cfg: RoiConfig,
    /// Crop size (the ROI model's input, px).
    crop: (u32, u32),
    /// Frames since the last full scan.
    since_full: u32,
    /// Crops in a row that found nothing.
    misses: u32,
    /// A check found the target away from the track's crop.
    refuted: bool,
    /// Checks of the refuted track in a row that found nothing at all.
    refuted_empty: u32,
    /// The crops found nothing `miss_limit` times in a row: the next usable crop is a check.
    verify_pending: bool,
    /// Frames detected on a crop.
    pub crops: u64,
    /// Full scans by reason.
    pub full: BTreeMap<&'static str, u64>,
    /// Times a check refuted the track.
    pub refutations: u64,
}

impl RoiPlanner {
    /// A planner for crops of `crop` = (w, h) pixels.
    pub fn new(cfg: RoiConfig, crop: (u32, u32)) -> Self {
        Self {
            cfg,
            crop,
            // The first frame is a full scan.
            since_full: u32::MAX,
            misses: 0,
            refuted: false,
            refuted_empty: 0,
            verify_pending: false,
            crops: 0,
            full: BTreeMap::new(),
            refutations: 0,
        }
    }

    /// The scan for a frame of capture time `t_ns` taken from `pose`, given the newest track.
    pub fn plan(
        &self,
        t_ns: i64,
        track: Option<&EstimateRow>,
        pose: &CameraPose,
        camera: &CameraGeometry,
    ) -> Scan {
        let (w, h) = camera.size();
        let (cw, ch) = self.crop;
        if cw >= w && ch >= h {
            return Scan::Full(FullReason::SmallFrame);
        }
        if self.since_full.saturating_add(1) >= self.cfg.full_scan_every {
            return Scan::Full(FullReason::Periodic);
        }
        let Some(track) = track else {
            return Scan::Full(FullReason::NoTrack);
        };
        let age_s = (t_ns - track.t_ns) as f64 * 1e-9;
        if age_s.is_nan() || age_s.abs() > self.cfg.max_track_age_s {
            return Scan::Full(FullReason::Stale);
        }
        let (p, radius_m) = predict(track, t_ns, &self.cfg);
        let dir_cam = pose.world_from_cam.inverse() * (p - pose.position);
        let range = dir_cam.norm();
        let Some((u, v)) = camera.pixel(&dir_cam).filter(|_| range > radius_m) else {
            return Scan::Full(FullReason::Outside);
        };
        if !(u >= 0.0 && v >= 0.0 && u <= f64::from(w) - 1.0 && v <= f64::from(h) - 1.0) {
            return Scan::Full(FullReason::Outside);
        }
        // The disc's angular radius through the lens's scale near the centre; a distorted lens
        // stretches less or more off axis, which the margin covers.
        let radius_px = (radius_m / range).asin() / camera.rad_per_px() + self.cfg.box_margin_px;
        if radius_px.is_nan() || 2.0 * radius_px > f64::from(cw.min(ch)) {
            return Scan::Full(FullReason::Uncertain);
        }
        let place = |c: f64, size: u32, limit: u32| -> i32 {
            let start = (c - f64::from(size) / 2.0).round();
            start.clamp(0.0, f64::from(limit.saturating_sub(size))) as i32
        };
        let (x0, y0) = (place(u, cw, w), place(v, ch, h));
        if self.verify_pending || self.refuted {
            return Scan::Verify {
                x0,
                y0,
                refuted: self.refuted,
            };
        }
        Scan::Crop {
            x0,
            y0,
            predicted: (u, v),
        }
    }

    /// Records the boxes (frame pixels) a scan found, for the next plan.
    pub fn record(&mut self, scan: &Scan, boxes: &[Obb]) {
        match *scan {
            Scan::Crop { .. } => {
                self.crops += 1;
                self.since_full = self.since_full.saturating_add(1);
                if boxes.is_empty() {
                    self.misses += 1;
                    if self.misses >= self.cfg.miss_limit {
                        self.verify_pending = true;
                        self.misses = 0;
                    }
                } else {
                    self.misses = 0;
                }
            }
            Scan::Verify { x0, y0, refuted } => {
                let key = if refuted { "refuted" } else { "verify" };
                *self.full.entry(key).or_default() += 1;
                self.since_full = 0;
                self.verify_pending = false;
                let (cw, ch) = (self.crop.0 as f32, self.crop.1 as f32);
                let (x0, y0) = (x0 as f32, y0 as f32);
                let inside = |b: &Obb| b.cx >= x0 && b.cx < x0 + cw && b.cy >= y0 && b.cy < y0 + ch;
                if boxes.iter().any(inside) {
                    // Confirmed.
                    self.refuted = false;
                    self.refuted_empty = 0;
                } else if !boxes.is_empty() {
                    if !self.refuted {
                        self.refutations += 1;
                    }
                    self.refuted = true;
                    self.refuted_empty = 0;
                } else if self.refuted {
                    self.refuted_empty += 1;
                    if self.refuted_empty >= self.cfg.miss_limit {
                        self.refuted = false;
                        self.refuted_empty = 0;
                    }
                }
            }
            Scan::Full(reason) => {
                *self.full.entry(reason.key()).or_default() += 1;
                self.since_full = 0;
                // The frame was scanned whole anyway; crops start afresh (a refuted track
                // stays refuted until a check says otherwise).
                self.misses = 0;
                self.verify_pending = false;
            }
        }
    }
}

/// Where the newest track comes from: a subscription (live) or an estimates file (recorded
/// sources, evaluation), each seen `delay_ns` late.
#[derive(Debug, Clone, Default)]
pub struct TrackFeed {
    /// Rows of an estimates file, by time.
    rows: Vec<EstimateRow>,
    /// The newest track received live.
    live: Option<EstimateRow>,
    /// How late a file's row becomes known (the loop's latency, ns).
    delay_ns: i64,
}

impl TrackFeed {
    /// A feed from an estimates file's rows: at frame time `t` the newest row with
    /// `t_ns <= t - delay_s` is known.
    pub fn from_rows(mut rows: Vec<EstimateRow>, delay_s: f64) -> Self {
        rows.sort_by_key(|r| r.t_ns);
        Self {
            rows,
            live: None,
            delay_ns: (delay_s * 1e9).round() as i64,
        }
    }

    /// Takes a track received live (the newest by time wins).
    pub fn push(&mut self, row: EstimateRow) {
        if self.live.is_none_or(|l| l.t_ns <= row.t_ns) {
            self.live = Some(row);
        }
    }

    /// The newest track known at frame time `t_ns`.
    pub fn at(&self, t_ns: i64) -> Option<EstimateRow> {
        if self.rows.is_empty() {
            return self.live;
        }
        let known = t_ns.saturating_sub(self.delay_ns);
        let n = self.rows.partition_point(|r| r.t_ns <= known);
        n.checked_sub(1).map(|k| self.rows[k])
    }
}

#[cfg(test)]
#[path = "roi_tests.rs"]
mod tests;
