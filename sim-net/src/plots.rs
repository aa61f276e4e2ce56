//! PNG figures for one simulation run: the trajectory (top view and altitude), the
//! cumulative prediction error of each filter variant, and the per-camera attitude-error
//! estimation error.
//!
//! Text is rendered from an embedded DejaVu Sans font (`assets/DejaVuSans.ttf`): plotters'
//! `ab_glyph` backend never loads system fonts, so the figures render the same on every
//! machine, including minimal CI images without any font installed.
//!
//! Drawing never panics on awkward data: non-finite samples are dropped, empty series give
//! a default axis range, constant series get a range of non-zero width, and long series
//! are decimated to at most about 5000 points each.

use std::fmt::Display;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Once;

use plotters::coord::types::RangedCoordf64;
use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};
use plotters::style::{register_font, FontStyle};

/// The embedded font, registered with plotters under the `sans-serif` family.
static FONT_BYTES: &[u8] = include_bytes!("../assets/DejaVuSans.ttf");
/// Guards the one-time font registration.
static FONT_ONCE: Once = Once::new();
/// Whether the one-time font registration succeeded.
static FONT_OK: AtomicBool = AtomicBool::new(false);

/// Most points drawn per series; longer series are decimated by a fixed stride.
const MAX_POINTS: usize = 5000;
/// Figure width in pixels.
const WIDTH: u32 = 1600;
/// Figure height in pixels (the attitude figure grows with the number of cameras).
const HEIGHT: u32 = 900;
/// Height of one camera row in the attitude figure, when that needs more than [`HEIGHT`].
const ATTITUDE_ROW_HEIGHT: u32 = 300;
/// Upper bound on the attitude figure's height (bounds the bitmap to about 75 MB).
const MAX_HEIGHT: u32 = 16_000;

/// Variant colours, in order: blue, red, green, then more distinct hues.
const PALETTE: [RGBColor; 8] = [
    RGBColor(31, 90, 220),
    RGBColor(214, 39, 40),
    RGBColor(30, 150, 40),
    RGBColor(255, 127, 14),
    RGBColor(148, 103, 189),
    RGBColor(23, 170, 190),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
];
/// Colour of the camera markers.
const CAMERA_COLOR: RGBColor = RGBColor(90, 90, 90);
/// Minor grid lines.
const LIGHT_GRID: RGBColor = RGBColor(242, 242, 242);
/// Major grid lines.
const BOLD_GRID: RGBColor = RGBColor(215, 215, 215);

/// A time series of 3-D positions (world NED: x north, y east, z down, metres).
///
/// `t_s[i]` is the time in seconds of `p[i]`; if the two lengths differ, the extra
/// entries of the longer one are ignored.
pub struct SeriesXyz {
    /// Sample times, seconds.
    pub t_s: Vec<f64>,
    /// Positions `[north, east, down]`, metres.
    pub p: Vec<[f64; 3]>,
}

/// What one filter variant contributes to the figures.
///
/// Variants are drawn in the order given, each in its own colour (first blue, second
/// red, third green, ...) that is the same in every figure.
pub struct VariantPlot {
    /// Name shown in the legends.
    pub name: String,
    /// Estimated position after each update.
    pub estimates: SeriesXyz,
    /// Cumulative prediction error E_cum(t) in m·s, as (t_s, value).
    pub cumulative_error: Vec<(f64, f64)>,
    /// Per camera: (camera id, samples of (t_s, [roll, pitch, yaw] attitude-error ESTIMATION error in degrees)).
    // The nested type is the agreed interface; an alias would only hide it.
    #[allow(clippy::type_complexity)]
    pub attitude_error_deg: Vec<(String, Vec<(f64, [f64; 3])>)>,
}

/// Everything [`write_figures`] draws for one run.
pub struct FigureInput<'a> {
    /// Run title, shown at the top of every figure.
    pub title: &'a str,
    /// True trajectory of the target.
    pub truth: &'a SeriesXyz,
    /// Camera ids and positions (NED, m).
    pub cameras: &'a [(String, [f64; 3])],
    /// The filter variants to compare.
    pub variants: &'a [VariantPlot],
}

/// Why a figure could not be written.
#[derive(Debug, thiserror::Error)]
pub enum PlotError {
    /// Creating the output folder, loading the font, drawing or encoding the PNG failed.
    #[error("figure {path}: {message}")]
    Draw {
        /// The file (or output folder) concerned.
        path: PathBuf,
        /// What went wrong.
        message: String,
    },
}

/// Writes trajectory.png, cumulative_error.png and attitude_error.png into out_dir; returns their paths.
///
/// `out_dir` is created if it does not exist. Existing files of the same names are
/// overwritten.
pub fn write_figures(out_dir: &Path, input: &FigureInput) -> Result<Vec<PathBuf>, PlotError> {
    std::fs::create_dir_all(out_dir).or_draw(out_dir)?;
    if !ensure_font() {
        return Err(PlotError::Draw {
            path: out_dir.to_path_buf(),
            message: "the embedded font DejaVuSans.ttf could not be loaded".to_string(),
        });
    }
    let trajectory = out_dir.join("trajectory.png");
    draw_trajectory(&trajectory, input)?;
    let cumulative = out_dir.join("cumulative_error.png");
    draw_cumulative_error(&cumulative, input)?;
    let attitude = out_dir.join("attitude_error.png");
    draw_attitude_error(&attitude, input)?;
    Ok(vec![trajectory, cumulative, attitude])
}

/// Registers the embedded font once per process; returns whether it is available.
fn ensure_font() -> bool {
    FONT_ONCE.call_once(|| {
        let ok = register_font("sans-serif", FontStyle::Normal, FONT_BYTES).is_ok();
        FONT_OK.store(ok, Ordering::SeqCst);
    });
    FONT_OK.load(Ordering::SeqCst)
}

/// Maps any displayable error into [`PlotError::Draw`] for the given file.
trait OrDraw<T> {
    fn or_draw(self, path: &Path) -> Result<T, PlotError>;
}

impl<T, E: Display> OrDraw<T> for Result<T, E> {
    fn or_draw(self, path: &Path) -> Result<T, PlotError> {
        self.map_err(|e| PlotError::Draw {
            path: path.to_path_buf(),
            message: e.to_string(),
        })
    }
}

/// The embedded sans-serif font at `size` pixels.
fn font(size: f64) -> FontDesc<'static> {
    FontDesc::new(FontFamily::SansSerif, size, FontStyle::Normal)
}

/// The colour of variant number `i`.
fn variant_color(i: usize) -> RGBColor {
    PALETTE[i % PALETTE.len()]
}

/// Figure heading: the run title followed by what the figure shows.
fn heading(title: &str, what: &str) -> String {
    let title = title.trim();
    if title.is_empty() {
        what.to_string()
    } else {
        format!("{title} — {what}")
    }
}

/// `Some((a, b))` when both are finite.
fn finite2(a: f64, b: f64) -> Option<(f64, f64)> {
    (a.is_finite() && b.is_finite()).then_some((a, b))
}

/// Keeps at most about [`MAX_POINTS`] points by a fixed stride, always keeping the last.
fn decimate<T: Copy>(points: Vec<T>) -> Vec<T> {
    let n = points.len();
    if n <= MAX_POINTS {
        return points;
    }
    let stride = n.div_ceil(MAX_POINTS);
    let last = points.last().copied();
    let mut out: Vec<T> = points.into_iter().step_by(stride).collect();
    if (n - 1) / stride * stride != n - 1 {
        out.extend(last);
    }
    out
}

/// Running minimum and maximum of the finite values seen.
#[derive(Clone, Copy)]
struct Span {
    lo: f64,
    hi: f64,
}

impl Span {
    fn new() -> Self {
        Self {
            lo: f64::INFINITY,
            hi: f64::NEG_INFINITY,
        }
    }

    fn add(&mut self, v: f64) {
        if v.is_finite() {
            self.lo = self.lo.min(v);
            self.hi = self.hi.max(v);
        }
    }

    fn extend(&mut self, values: impl IntoIterator<Item = f64>) {
        for v in values {
            self.add(v);
        }
    }

    /// An axis range covering the values with a 5 % margin; `(0, 1)` when there were
    /// none, and a range of non-zero width around a constant value.
    fn padded(self) -> (f64, f64) {
        if self.lo > self.hi {
            return (0.0, 1.0);
        }
        let (lo, hi) = (self.lo, self.hi);
        let width = hi - lo;
        let scale = 1.0_f64.max(lo.abs()).max(hi.abs());
        let pad = if width > 1e-9 * scale {
            width * 0.05
        } else {
            0.5_f64.max(scale * 0.05)
        };
        let (a, b) = (lo - pad, hi + pad);
        if a.is_finite() && b.is_finite() && b > a {
            (a, b)
        } else {
            // Values near f64::MAX: no sensible margin exists, fall back to a finite range.
            (-f64::MAX / 4.0, f64::MAX / 4.0)
        }
    }
}

/// Widens one of two ranges so that one metre spans the same number of pixels on both
/// axes of a `w_px` x `h_px` plot (a top view must not distort the geometry).
fn equal_aspect(x: (f64, f64), y: (f64, f64), w_px: f64, h_px: f64) -> ((f64, f64), (f64, f64)) {
    if w_px < 1.0 || h_px < 1.0 {
        return (x, y);
    }
    let per_px = ((x.1 - x.0) / w_px).max((y.1 - y.0) / h_px);
    if !per_px.is_finite() || per_px <= 0.0 {
        return (x, y);
    }
    let widen = |r: (f64, f64), px: f64| {
        let centre = 0.5 * (r.0 + r.1);
        let half = 0.5 * per_px * px;
        let out = (centre - half, centre + half);
        if out.0.is_finite() && out.1.is_finite() && out.1 > out.0 {
            out
        } else {
            r
        }
    };
    (widen(x, w_px), widen(y, h_px))
}

/// The symbol drawn before a legend entry.
#[derive(Clone, Copy)]
enum Swatch {
    /// A short line of this colour and width.
    Line(RGBColor, u32),
    /// A filled triangle of this colour (camera markers).
    Triangle(RGBColor),
}

/// The legend entries of the truth and every variant, as drawn in the trajectory.
fn trajectory_entries(input: &FigureInput) -> Vec<(String, Swatch)> {
    let mut entries = vec![("truth".to_string(), Swatch::Line(BLACK, 3))];
    entries.extend(variant_entries(input, 0..input.variants.len()));
    entries
}

/// Legend entries (name, line in its colour) of the given variants.
fn variant_entries(
    input: &FigureInput,
    indices: impl IntoIterator<Item = usize>,
) -> Vec<(String, Swatch)> {
    indices
        .into_iter()
        .filter_map(|i| {
            input
                .variants
                .get(i)
                .map(|v| (v.name.clone(), Swatch::Line(variant_color(i), 3)))
        })
        .collect()
}

/// A region of a PNG figure in pixel coordinates.
type Area<'a> = DrawingArea<BitMapBackend<'a>, Shift>;

/// Fills a new figure with white, writes its heading and splits off a legend strip;
/// returns (legend strip, body).
fn figure_frame<'a>(
    root: &Area<'a>,
    heading_text: &str,
    path: &Path,
) -> Result<(Area<'a>, Area<'a>), PlotError> {
    const HEADING_PX: u32 = 56;
    const HEADING_FONT: f64 = 32.0;
    root.fill(&WHITE).or_draw(path)?;
    let (head, rest) = root.split_vertically(HEADING_PX);
    let (w, h) = head.dim_in_pixel();
    let style = TextStyle::from(font(HEADING_FONT)).pos(Pos::new(HPos::Center, VPos::Center));
    // ab_glyph draws glyphs a little above the laid-out box; shift down to centre them.
    let y = h as i32 / 2 + (HEADING_FONT * 0.25) as i32;
    head.draw_text(heading_text, &style, (w as i32 / 2, y))
        .or_draw(path)?;
    Ok(rest.split_vertically(LEGEND_PX))
}

/// Height of the legend strip under each heading.
const LEGEND_PX: u32 = 40;

/// Draws a centred, single-line legend (swatch + name per entry) across an area.
fn draw_legend_strip<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    entries: &[(String, Swatch)],
    path: &Path,
) -> Result<(), PlotError> {
    const SWATCH: i32 = 30;
    const GAP: i32 = 8;
    const SPACING: i32 = 36;
    let style = TextStyle::from(font(20.0)).pos(Pos::new(HPos::Left, VPos::Center));
    let mut widths = Vec::with_capacity(entries.len());
    let mut total = 0i32;
    for (i, (name, _)) in entries.iter().enumerate() {
        let (w, _) = area.estimate_text_size(name, &style).or_draw(path)?;
        let w = i32::try_from(w).unwrap_or(i32::MAX / 4);
        if i > 0 {
            total = total.saturating_add(SPACING);
        }
        total = total.saturating_add(SWATCH + GAP).saturating_add(w);
        widths.push(w);
    }
    let (aw, ah) = area.dim_in_pixel();
    let aw = i32::try_from(aw).unwrap_or(i32::MAX);
    let mid = i32::try_from(ah / 2).unwrap_or(0);
    let mut x = (aw.saturating_sub(total) / 2).max(10);
    for ((name, swatch), w) in entries.iter().zip(widths) {
        match *swatch {
            Swatch::Line(c, width) => area
                .draw(&PathElement::new(
                    vec![(x, mid), (x + SWATCH, mid)],
                    c.stroke_width(width),
                ))
                .or_draw(path)?,
            Swatch::Triangle(c) => area
                .draw(&TriangleMarker::new((x + SWATCH / 2, mid), 8, c.filled()))
                .or_draw(path)?,
        }
        area.draw_text(name, &style, (x + SWATCH + GAP, mid))
            .or_draw(path)?;
        x = x.saturating_add(SWATCH + GAP + w + SPACING);
    }
    Ok(())
}

/// A chart with linear `f64` axes on a PNG figure.
type Chart<'a, 'b> =
    ChartContext<'a, BitMapBackend<'b>, Cartesian2d<RangedCoordf64, RangedCoordf64>>;

/// Draws a polyline; a series that is a single point (or repeats one point) would be
/// invisible as a line, so it is drawn as a dot instead.
fn draw_line(
    chart: &mut Chart,
    pts: Vec<(f64, f64)>,
    style: ShapeStyle,
    path: &Path,
) -> Result<(), PlotError> {
    let single = match pts.first() {
        Some(first) => pts.iter().all(|p| p == first),
        None => return Ok(()),
    };
    if single {
        let dot = ShapeStyle {
            filled: true,
            ..style
        };
        chart
            .draw_series(pts.into_iter().take(1).map(|p| Circle::new(p, 5, dot)))
            .or_draw(path)?;
    } else {
        chart
            .draw_series(LineSeries::new(pts, style))
            .or_draw(path)?;
    }
    Ok(())
}

/// Writes a note in the middle of an area (used where there is no data to plot).
fn draw_note<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    text: &str,
    path: &Path,
) -> Result<(), PlotError> {
    let (w, h) = area.dim_in_pixel();
    let style = TextStyle::from(font(26.0))
        .color(&RGBColor(110, 110, 110))
        .pos(Pos::new(HPos::Center, VPos::Center));
    area.draw_text(text, &style, (w as i32 / 2, h as i32 / 2))
        .or_draw(path)
}

/// `trajectory.png`: top view (left) and altitude over time (right).
fn draw_trajectory(path: &Path, input: &FigureInput) -> Result<(), PlotError> {
    let root = BitMapBackend::new(path, (WIDTH, HEIGHT)).into_drawing_area();
    let (legend, body) = figure_frame(&root, &heading(input.title, "trajectory"), path)?;
    let (left, right) = body.split_horizontally(WIDTH / 2);

    // Top view: horizontal axis east (y), vertical axis north (x).
    let top = |s: &SeriesXyz| -> Vec<(f64, f64)> {
        decimate(s.p.iter().filter_map(|p| finite2(p[1], p[0])).collect())
    };
    // Altitude: metres up (-z) against time.
    let alt = |s: &SeriesXyz| -> Vec<(f64, f64)> {
        decimate(
            s.t_s
                .iter()
                .zip(&s.p)
                .filter_map(|(&t, p)| finite2(t, -p[2]))
                .collect(),
        )
    };
    let truth_top = top(input.truth);
    let truth_alt = alt(input.truth);
    let variants_top: Vec<Vec<(f64, f64)>> =
        input.variants.iter().map(|v| top(&v.estimates)).collect();
    let variants_alt: Vec<Vec<(f64, f64)>> =
        input.variants.iter().map(|v| alt(&v.estimates)).collect();
    let cameras: Vec<(&str, (f64, f64))> = input
        .cameras
        .iter()
        .filter_map(|(id, p)| finite2(p[1], p[0]).map(|c| (id.as_str(), c)))
        .collect();

    let mut entries = trajectory_entries(input);
    if !cameras.is_empty() {
        entries.push(("camera".to_string(), Swatch::Triangle(CAMERA_COLOR)));
    }
    draw_legend_strip(&legend, &entries, path)?;

    let mut east = Span::new();
    let mut north = Span::new();
    for &(e, n) in truth_top
        .iter()
        .chain(variants_top.iter().flatten())
        .chain(cameras.iter().map(|(_, c)| c))
    {
        east.add(e);
        north.add(n);
    }
    let (left_w, left_h) = left.dim_in_pixel();
    // Plot area = panel less margins (2 x 15), y labels (85), x labels (55) and caption (~40).
    let (east_r, north_r) = equal_aspect(
        east.padded(),
        north.padded(),
        f64::from(left_w) - 30.0 - 85.0,
        f64::from(left_h) - 30.0 - 55.0 - 40.0,
    );

    {
        let mut chart = ChartBuilder::on(&left)
            .caption("Top view (north up)", font(24.0))
            .margin(15)
            .x_label_area_size(55)
            .y_label_area_size(85)
            .build_cartesian_2d(east_r.0..east_r.1, north_r.0..north_r.1)
            .or_draw(path)?;
        chart
            .configure_mesh()
            .x_desc("east y (m)")
            .y_desc("north x (m)")
            .axis_desc_style(font(20.0))
            .label_style(font(16.0))
            .light_line_style(LIGHT_GRID)
            .bold_line_style(BOLD_GRID)
            .draw()
            .or_draw(path)?;
        let top_empty =
            truth_top.is_empty() && variants_top.iter().all(Vec::is_empty) && cameras.is_empty();
        draw_line(&mut chart, truth_top, BLACK.stroke_width(3), path)?;
        for (i, pts) in variants_top.into_iter().enumerate() {
            draw_line(&mut chart, pts, variant_color(i).stroke_width(1), path)?;
        }
        let cam_style = CAMERA_COLOR.filled();
        chart
            .draw_series(cameras.into_iter().map(|(id, c)| {
                EmptyElement::at(c)
                    + TriangleMarker::new((0, 0), 9, cam_style)
                    + Text::new(id.to_string(), (11, -6), font(18.0))
            }))
            .or_draw(path)?;
        if top_empty {
            draw_note(
                &chart.plotting_area().strip_coord_spec(),
                "no position data",
                path,
            )?;
        }
    }

    {
        let mut time = Span::new();
        let mut up = Span::new();
        for &(t, a) in truth_alt.iter().chain(variants_alt.iter().flatten()) {
            time.add(t);
            up.add(a);
        }
        let time_r = time.padded();
        let up_r = up.padded();
        let mut chart = ChartBuilder::on(&right)
            .caption("Altitude", font(24.0))
            .margin(15)
            .x_label_area_size(55)
            .y_label_area_size(85)
            .build_cartesian_2d(time_r.0..time_r.1, up_r.0..up_r.1)
            .or_draw(path)?;
        chart
            .configure_mesh()
            .x_desc("time (s)")
            .y_desc("altitude −z (m, up)")
            .axis_desc_style(font(20.0))
            .label_style(font(16.0))
            .light_line_style(LIGHT_GRID)
            .bold_line_style(BOLD_GRID)
            .draw()
            .or_draw(path)?;
        let alt_empty = truth_alt.is_empty() && variants_alt.iter().all(Vec::is_empty);
        draw_line(&mut chart, truth_alt, BLACK.stroke_width(3), path)?;
        for (i, pts) in variants_alt.into_iter().enumerate() {
            draw_line(&mut chart, pts, variant_color(i).stroke_width(1), path)?;
        }
        if alt_empty {
            draw_note(
                &chart.plotting_area().strip_coord_spec(),
                "no altitude data",
                path,
            )?;
        }
    }

    root.present().or_draw(path)
}

/// `cumulative_error.png`: E_cum(t) of every variant.
fn draw_cumulative_error(path: &Path, input: &FigureInput) -> Result<(), PlotError> {
    let root = BitMapBackend::new(path, (WIDTH, HEIGHT)).into_drawing_area();
    let (legend, body) = figure_frame(
        &root,
        &heading(input.title, "cumulative prediction error"),
        path,
    )?;
    draw_legend_strip(
        &legend,
        &variant_entries(input, 0..input.variants.len()),
        path,
    )?;

    let series: Vec<Vec<(f64, f64)>> = input
        .variants
        .iter()
        .map(|v| {
            decimate(
                v.cumulative_error
                    .iter()
                    .filter_map(|&(t, e)| finite2(t, e))
                    .collect(),
            )
        })
        .collect();
    let mut time = Span::new();
    let mut value = Span::new();
    for &(t, e) in series.iter().flatten() {
        time.add(t);
        value.add(e);
    }
    let time_r = time.padded();
    let value_r = value.padded();

    let mut chart = ChartBuilder::on(&body)
        .margin(20)
        .x_label_area_size(60)
        .y_label_area_size(100)
        .build_cartesian_2d(time_r.0..time_r.1, value_r.0..value_r.1)
        .or_draw(path)?;
    chart
        .configure_mesh()
        .x_desc("time (s)")
        .y_desc("E_cum (m·s)")
        .axis_desc_style(font(22.0))
        .label_style(font(18.0))
        .light_line_style(LIGHT_GRID)
        .bold_line_style(BOLD_GRID)
        .draw()
        .or_draw(path)?;
    let has_data = series.iter().any(|s| !s.is_empty());
    for (i, pts) in series.into_iter().enumerate() {
        draw_line(&mut chart, pts, variant_color(i).stroke_width(2), path)?;
    }
    if input.variants.is_empty() {
        draw_note(&body, "no filter variants", path)?;
    } else if !has_data {
        draw_note(&body, "no cumulative-error samples", path)?;
    }
    root.present().or_draw(path)
}

/// One variant's finite, decimated attitude-error samples for one camera.
struct AttitudeSeries {
    variant: usize,
    samples: Vec<(f64, [f64; 3])>,
}

/// `attitude_error.png`: a grid with one row per camera and one column per angle
/// (roll, pitch, yaw); each variant is one line in its colour.
fn draw_attitude_error(path: &Path, input: &FigureInput) -> Result<(), PlotError> {
    // Cameras in the order of `input.cameras`, then any other id found in the data.
    let mut ids: Vec<&str> = input.cameras.iter().map(|(id, _)| id.as_str()).collect();
    for v in input.variants {
        for (id, _) in &v.attitude_error_deg {
            if !ids.contains(&id.as_str()) {
                ids.push(id.as_str());
            }
        }
    }
    let mut rows: Vec<(&str, Vec<AttitudeSeries>)> = Vec::new();
    for id in ids {
        let mut per_variant = Vec::new();
        for (vi, v) in input.variants.iter().enumerate() {
            let samples: Vec<(f64, [f64; 3])> = v
                .attitude_error_deg
                .iter()
                .filter(|(cid, _)| cid == id)
                .flat_map(|(_, s)| s.iter().copied())
                .filter(|(t, a)| t.is_finite() && a.iter().all(|x| x.is_finite()))
                .collect();
            if !samples.is_empty() {
                per_variant.push(AttitudeSeries {
                    variant: vi,
                    samples: decimate(samples),
                });
            }
        }
        if !per_variant.is_empty() {
            rows.push((id, per_variant));
        }
    }

    let n_rows = u32::try_from(rows.len()).unwrap_or(u32::MAX);
    let height = HEIGHT
        .max(
            ATTITUDE_ROW_HEIGHT
                .saturating_mul(n_rows)
                .saturating_add(100),
        )
        .min(MAX_HEIGHT);
    let root = BitMapBackend::new(path, (WIDTH, height)).into_drawing_area();
    let (legend, grid) = figure_frame(
        &root,
        &heading(input.title, "attitude-error estimation error"),
        path,
    )?;

    if rows.is_empty() {
        draw_note(&grid, "no attitude-error data for any camera", path)?;
        return root.present().or_draw(path);
    }

    // Legend: one entry per variant that has attitude data.
    let mut shown: Vec<usize> = rows
        .iter()
        .flat_map(|(_, s)| s.iter().map(|a| a.variant))
        .collect();
    shown.sort_unstable();
    shown.dedup();
    draw_legend_strip(&legend, &variant_entries(input, shown), path)?;

    let mut time = Span::new();
    for (_, per_variant) in &rows {
        for s in per_variant {
            time.extend(s.samples.iter().map(|(t, _)| *t));
        }
    }
    let time_r = time.padded();
    const ANGLES: [&str; 3] = ["roll", "pitch", "yaw"];
    let panels = grid.split_evenly((rows.len(), ANGLES.len()));
    let last_row = rows.len() - 1;
    for (r, (id, per_variant)) in rows.iter().enumerate() {
        for (k, angle) in ANGLES.iter().enumerate() {
            let Some(panel) = panels.get(r * ANGLES.len() + k) else {
                continue;
            };
            let mut value = Span::new();
            for s in per_variant {
                value.extend(s.samples.iter().map(|(_, a)| a[k]));
            }
            let value_r = value.padded();
            let mut chart = ChartBuilder::on(panel)
                .caption(format!("{id}: {angle}"), font(20.0))
                .margin(8)
                .x_label_area_size(if r == last_row { 45 } else { 28 })
                .y_label_area_size(70)
                .build_cartesian_2d(time_r.0..time_r.1, value_r.0..value_r.1)
                .or_draw(path)?;
            let mut mesh = chart.configure_mesh();
            mesh.axis_desc_style(font(16.0))
                .label_style(font(14.0))
                .light_line_style(LIGHT_GRID)
                .bold_line_style(BOLD_GRID);
            if r == last_row {
                mesh.x_desc("time (s)");
            }
            if k == 0 {
                mesh.y_desc("error (deg)");
            }
            mesh.draw().or_draw(path)?;
            if value_r.0 < 0.0 && value_r.1 > 0.0 {
                chart
                    .draw_series(LineSeries::new(
                        [(time_r.0, 0.0), (time_r.1, 0.0)],
                        RGBColor(150, 150, 150).stroke_width(1),
                    ))
                    .or_draw(path)?;
            }
            for s in per_variant {
                let pts = s.samples.iter().map(|(t, a)| (*t, a[k])).collect();
                draw_line(
                    &mut chart,
                    pts,
                    variant_color(s.variant).stroke_width(2),
                    path,
                )?;
            }
        }
    }
    root.present().or_draw(path)
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::TAU;

    /// A fresh, empty scratch folder for one test.
    fn scratch_dir(name: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("sim-net-plots-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        dir
    }

    /// A 60 s circle of radius 50 m at 100 Hz, climbing slowly from 20 m altitude.
    fn circle(offset: f64, noise: f64) -> SeriesXyz {
        let n = 6000;
        let mut t_s = Vec::with_capacity(n);
        let mut p = Vec::with_capacity(n);
        for i in 0..n {
            let t = i as f64 * 0.01;
            let a = TAU * t / 30.0;
            let wobble = noise * (7.3 * t + offset).sin();
            t_s.push(t);
            p.push([
                50.0 * a.cos() + wobble + offset,
                50.0 * a.sin() - wobble,
                -(20.0 + 0.1 * t) + 0.5 * wobble,
            ]);
        }
        SeriesXyz { t_s, p }
    }

    fn variant(name: &str, k: f64, cameras: &[&str]) -> VariantPlot {
        let cumulative_error = (0..600)
            .map(|i| {
                let t = i as f64 * 0.1;
                (t, k * (t + 2.0 * (1.0 - (t * 0.4).cos())))
            })
            .collect();
        let attitude_error_deg = cameras
            .iter()
            .enumerate()
            .map(|(c, id)| {
                let samples = (0..300)
                    .map(|i| {
                        let t = i as f64 * 0.2;
                        let decay = (-t / (10.0 * k)).exp();
                        let ph = c as f64;
                        (
                            t,
                            [
                                3.0 * decay * (0.7 * t + ph).cos(),
                                -2.0 * decay * (0.5 * t + ph).sin(),
                                5.0 * decay * (0.3 * t).cos() + 0.2 * k,
                            ],
                        )
                    })
                    .collect();
                (id.to_string(), samples)
            })
            .collect();
        VariantPlot {
            name: name.to_string(),
            estimates: circle(0.3 * k, 1.5 * k),
            cumulative_error,
            attitude_error_deg,
        }
    }

    #[test]
    fn writes_three_figures_for_synthetic_run() -> Result<(), Box<dyn std::error::Error>> {
        let truth = circle(0.0, 0.0);
        let cameras = vec![
            ("cam-a".to_string(), [-60.0, -70.0, -5.0]),
            ("cam-b".to_string(), [70.0, 40.0, -8.0]),
        ];
        let variants = vec![
            variant("baseline", 1.0, &["cam-a", "cam-b"]),
            variant("tilt-aware", 0.5, &["cam-a", "cam-b"]),
        ];
        let input = FigureInput {
            title: "synthetic circle",
            truth: &truth,
            cameras: &cameras,
            variants: &variants,
        };
        let dir = scratch_dir("synthetic");
        let paths = write_figures(&dir, &input)?;
        assert_eq!(paths.len(), 3);
        for name in [
            "trajectory.png",
            "cumulative_error.png",
            "attitude_error.png",
        ] {
            let path = dir.join(name);
            assert!(paths.contains(&path), "{name} not returned");
            let len = std::fs::metadata(&path)?.len();
            assert!(len > 10_000, "{name} is only {len} bytes");
        }
        let _ = std::fs::remove_dir_all(&dir);
        Ok(())
    }

    #[test]
    fn empty_series_do_not_panic() -> Result<(), Box<dyn std::error::Error>> {
        let empty = || SeriesXyz {
            t_s: Vec::new(),
            p: Vec::new(),
        };
        let truth = empty();
        let variants = vec![VariantPlot {
            name: "empty".to_string(),
            estimates: empty(),
            cumulative_error: Vec::new(),
            attitude_error_deg: vec![("cam-a".to_string(), Vec::new())],
        }];
        let input = FigureInput {
            title: "",
            truth: &truth,
            cameras: &[],
            variants: &variants,
        };
        let dir = scratch_dir("empty");
        let paths = write_figures(&dir, &input)?;
        assert_eq!(paths.len(), 3);
        for path in &paths {
            assert!(path.is_file(), "{} missing", path.display());
        }
        // No variants at all.
        let input = FigureInput {
            variants: &[],
            ..input
        };
        write_figures(&dir, &input)?;
        let _ = std::fs::remove_dir_all(&dir);
        Ok(())
    }

    #[test]
    fn constant_and_non_finite_data_do_not_panic() -> Result<(), Box<dyn std::error::Error>> {
        let truth = SeriesXyz {
            t_s: vec![1.0; 4],
            p: vec![
                [5.0, 5.0, -3.0],
                [f64::NAN, 5.0, -3.0],
                [5.0, 5.0, -3.0],
                [f64::INFINITY, 0.0, 0.0],
            ],
        };
        let variants = vec![VariantPlot {
            name: "constant".to_string(),
            estimates: SeriesXyz {
                t_s: vec![2.0],
                p: vec![[5.0, 5.0, -3.0]],
            },
            cumulative_error: vec![(1.0, 0.0), (f64::NAN, 1.0), (1.0, 0.0)],
            attitude_error_deg: vec![(
                "cam-x".to_string(),
                vec![(0.0, [0.0; 3]), (1.0, [f64::NAN, 0.0, 0.0])],
            )],
        }];
        let cameras = vec![("cam-x".to_string(), [5.0, 5.0, -3.0])];
        let input = FigureInput {
            title: "degenerate",
            truth: &truth,
            cameras: &cameras,
            variants: &variants,
        };
        let dir = scratch_dir("constant");
        let paths = write_figures(&dir, &input)?;
        assert_eq!(paths.len(), 3);
        let _ = std::fs::remove_dir_all(&dir);
        Ok(())
    }
}
