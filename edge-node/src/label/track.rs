//! Trajectory association of the labeling pipeline (paper section 3, step 2): follow the target
//! through the motion candidates of each frame — within a radius of the last position, the
//! largest candidate (then the nearest); on a miss the radius grows (1 px per frame by
//! default) up to a maximum and the frame is marked missing; gaps are filled by linear
//! interpolation up to a maximum length, longer gaps stay unlabeled.

/// A motion candidate in one frame: centre (px) and area (px²).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Candidate {
    /// Centre u (px).
    pub u: f64,
    /// Centre v (px).
    pub v: f64,
    /// Blob area (px²).
    pub area: f64,
}

impl From<&crate::motion::Blob> for Candidate {
    /// A motion blob's box centre and contour area.
    fn from(b: &crate::motion::Blob) -> Self {
        Self {
            u: f64::from(b.obb.cx),
            v: f64::from(b.obb.cy),
            area: b.area,
        }
    }
}

/// Association parameters (the authors hand-tune the start; all configurable).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrackParams {
    /// Search radius around the last position (px).
    pub radius: f64,
    /// Radius growth per missed frame (px).
    pub growth_per_frame: f64,
    /// Largest radius (px).
    pub max_radius: f64,
    /// Longest gap (frames) filled by interpolation.
    pub max_gap: usize,
}

impl Default for TrackParams {
    fn default() -> Self {
        Self {
            radius: 20.0,
            growth_per_frame: 1.0,
            max_radius: 60.0,
            max_gap: 10,
        }
    }
}

/// How a frame's target position was obtained.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum TrackedFrame {
    /// Associated with a candidate: its centre and area.
    Detected {
        /// Centre u (px).
        u: f64,
        /// Centre v (px).
        v: f64,
        /// Area (px²).
        area: f64,
    },
    /// Filled by interpolation across a short gap.
    Interpolated {
        /// Centre u (px).
        u: f64,
        /// Centre v (px).
        v: f64,
        /// Area (px²), interpolated too.
        area: f64,
    },
    /// No position (a miss inside a gap longer than the maximum, or before the start).
    Missing,
}

impl TrackedFrame {
    /// Centre and area, if the frame has a position.
    pub fn position(&self) -> Option<(f64, f64, f64)> {
        match *self {
            TrackedFrame::Detected { u, v, area } | TrackedFrame::Interpolated { u, v, area } => {
                Some((u, v, area))
            }
            TrackedFrame::Missing => None,
        }
    }
}

/// Merges candidates whose centres lie within `distance` of each other (transitively) into one
/// at their area-weighted centre with the summed area: MOG2 often splits one drone into body
/// and rotor blobs (paper section 3, step 1: `0.05·min(W, H)`).
pub fn merge_close(candidates: &[Candidate], distance: f64) -> Vec<Candidate> {
    let n = candidates.len();
    let mut group: Vec<usize> = (0..n).collect();
    fn root(group: &mut [usize], mut i: usize) -> usize {
        while group[i] != i {
            group[i] = group[group[i]];
            i = group[i];
        }
        i
    }
    for i in 0..n {
        for j in i + 1..n {
            let (a, b) = (&candidates[i], &candidates[j]);
            if (a.u - b.u).hypot(a.v - b.v) <= distance {
                let (ri, rj) = (root(&mut group, i), root(&mut group, j));
                group[ri.max(rj)] = ri.min(rj);
            }
        }
    }
    let mut sums: Vec<(f64, f64, f64)> = vec![(0.0, 0.0, 0.0); n];
    for (i, c) in candidates.iter().enumerate() {
        let r = root(&mut group, i);
        let s = &mut sums[r];
        let w = c.area.max(1e-9);
        *s = (s.0 + c.u * w, s.1 + c.v * w, s.2 + w);
    }
    sums.iter()
        .filter(|s| s.2 > 0.0)
        .map(|&(su, sv, a)| Candidate {
            u: su / a,
            v: sv / a,
            area: a,
        })
        .collect()
}

/// The largest candidate within `radius` of `(u, v)` (ties broken by distance).
pub fn pick(candidates: &[Candidate], u: f64, v: f64, radius: f64) -> Option<Candidate> {
    candidates
        .iter()
        .filter(|c| (c.u - u).hypot(c.v - v) <= radius)
        .max_by(|a, b| {
            a.area.total_cmp(&b.area).then_with(|| {
                let (da, db) = ((a.u - u).hypot(a.v - v), (b.u - u).hypot(b.v - v));
                db.total_cmp(&da)
            })
        })
        .copied()
}

/// The largest candidate of a frame (to start automatically on the biggest moving blob).
pub fn largest(candidates: &[Candidate]) -> Option<Candidate> {
    candidates
        .iter()
        .max_by(|a, b| a.area.total_cmp(&b.area))
        .copied()
}

/// Follows the target from `start` (the initial pixel) through `frames` (the candidates of
/// each frame, from the start frame on), then fills short gaps.
pub fn associate(
    frames: &[Vec<Candidate>],
    start: (f64, f64),
    p: &TrackParams,
) -> Vec<TrackedFrame> {
    let mut out = Vec::with_capacity(frames.len());
    let (mut u, mut v) = start;
    let mut radius = p.radius;
    for cands in frames {
        match pick(cands, u, v, radius) {
            Some(c) => {
                (u, v) = (c.u, c.v);
                radius = p.radius;
                out.push(TrackedFrame::Detected {
                    u: c.u,
                    v: c.v,
                    area: c.area,
                });
            }
            None => {
                radius = (radius + p.growth_per_frame).min(p.max_radius);
                out.push(TrackedFrame::Missing);
            }
        }
    }
    fill_gaps(&mut out, p.max_gap);
    out
}

/// Linear interpolation across runs of `Missing` of at most `max_gap` frames that have a
/// detection on both sides.
pub fn fill_gaps(frames: &mut [TrackedFrame], max_gap: usize) {
    let mut last: Option<usize> = None;
    for i in 0..frames.len() {
        if !matches!(frames[i], TrackedFrame::Detected { .. }) {
            continue;
        }
        if let Some(a) = last {
            let gap = i - a - 1;
            if gap > 0 && gap <= max_gap {
                if let (Some((ua, va, aa)), Some((ub, vb, ab))) =
                    (frames[a].position(), frames[i].position())
                {
                    for (k, f) in frames[a + 1..i].iter_mut().enumerate() {
                        let s = (k + 1) as f64 / (gap + 1) as f64;
                        *f = TrackedFrame::Interpolated {
                            u: ua + (ub - ua) * s,
                            v: va + (vb - va) * s,
                            area: aa + (ab - aa) * s,
                        };
                    }
                }
            }
        }
        last = Some(i);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn c(u: f64, v: f64, area: f64) -> Candidate {
        Candidate { u, v, area }
    }

    #[test]
    fn the_largest_candidate_in_the_radius_wins_then_the_nearest() {
        let cands = [c(10.0, 0.0, 50.0), c(5.0, 0.0, 80.0), c(100.0, 0.0, 500.0)];
        assert_eq!(pick(&cands, 0.0, 0.0, 20.0), Some(cands[1]));
        let tie = [c(10.0, 0.0, 50.0), c(3.0, 0.0, 50.0)];
        assert_eq!(pick(&tie, 0.0, 0.0, 20.0), Some(tie[1]));
        assert_eq!(pick(&cands, 0.0, 0.0, 2.0), None);
        assert_eq!(largest(&cands), Some(cands[2]));
    }

    #[test]
    fn close_candidates_merge_at_their_area_weighted_centre() {
        // A chain 0–1–2 within 5 px of its neighbours (but 0–2 are 8 px apart), one far away.
        let cands = [
            c(0.0, 0.0, 10.0),
            c(4.0, 0.0, 30.0),
            c(8.0, 0.0, 10.0),
            c(50.0, 50.0, 7.0),
        ];
        let mut m = merge_close(&cands, 5.0);
        m.sort_by(|a, b| a.u.total_cmp(&b.u));
        assert_eq!(m.len(), 2, "{m:?}");
        assert!((m[0].u - 4.0).abs() < 1e-12 && m[0].v == 0.0 && m[0].area == 50.0);
        assert_eq!(m[1], cands[3]);
        assert!(merge_close(&[], 5.0).is_empty());
    }

    #[test]
    fn a_short_occlusion_is_interpolated_and_a_long_one_left_unlabeled() {
        let p = TrackParams {
            radius: 5.0,
            growth_per_frame: 1.0,
            max_radius: 8.0,
            max_gap: 3,
        };
        // A target moving 1 px per frame with a distractor far away; frames 3–4 occluded
        // (gap 2, filled), frames 8–12 occluded (gap 5, left missing).
        let frames: Vec<Vec<Candidate>> = (0..16)
            .map(|k| {
                let mut v = vec![c(200.0, 200.0, 400.0)];
                if !(3..5).contains(&k) && !(8..13).contains(&k) {
                    v.push(c(k as f64, 0.0, 30.0 + k as f64));
                }
                v
            })
            .collect();
        let t = associate(&frames, (0.0, 0.0), &p);
        assert!(matches!(t[2], TrackedFrame::Detected { .. }));
        match t[3] {
            TrackedFrame::Interpolated { u, .. } => assert!((u - 3.0).abs() < 1e-12),
            other => panic!("{other:?}"),
        }
        assert!(t[8..13].iter().all(|f| *f == TrackedFrame::Missing));
        // The radius grew during the long gap (5 + 5 misses, capped at 8 px): the target,
        // 6 px from its last position when it reappears, is found again.
        assert!(matches!(t[13], TrackedFrame::Detected { u, .. } if u == 13.0));
        // The distractor was never taken.
        assert!(t
            .iter()
            .filter_map(|f| f.position())
            .all(|(u, _, _)| u < 100.0));
    }
}
