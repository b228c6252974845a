//! `softarm report`: the plots of a run log like the paper's Figures 6-14, and a markdown table
//! of its metrics.
//!
//! Writes into the output directory:
//! - `shape.png`: the arm's backbone in the xoz plane at regular times (light to dark), the
//!   obstacles' sections or silhouettes, the desired and actual tip paths; metres, equal scales,
//!   z pointing down as in the paper (the mount at the top);
//! - `curvature.png`: the curvature components kx, ky of each plant segment over time (the
//!   paper's eq. 27), 1/m;
//! - `tip.png`: desired and measured tip x, y, z over time, m;
//! - `error.png`: the tip error (measured - desired) per axis over time, mm, the settled window
//!   shaded;
//! - `report.md`: the run's metrics ([`softarm::sim::metrics`] with the log's settled window)
//!   beside the paper's figures, and links to the plots.
//!
//! Text is rasterised in pure Rust (ab_glyph) from a TrueType font file found at run time
//! ([`FONT_CANDIDATES`], or `--font`); with none, the plots are drawn without text and a
//! warning says so. Words (titles, axis names, legends) are laid out here, glyph by glyph with
//! their side bearings; plotters' own ab_glyph text, which drops the bearings, is used only for
//! the numeric tick labels.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use ab_glyph::{Font, FontRef, ScaleFont};
use anyhow::{Context, anyhow, bail};
use clap::Args;
use nalgebra::DVector;
use plotters::coord::Shift;
use plotters::coord::types::RangedCoordf64;
use plotters::prelude::*;
use softarm::config::Params;
use softarm::model::kinematics::{BackbonePoint, backbone_position, curvature};
use softarm::model::obstacle::Obstacle;
use softarm::record::LogContents;
use softarm::sim::{AxisStats, Metrics, TickRecord, metrics};

use crate::export::{check_ticks, load, read_summary};

/// Arguments of `softarm report`.
#[derive(Debug, Args)]
pub struct ReportArgs {
    /// The run log (written by `softarm simulate --log`).
    #[arg(value_name = "LOG")]
    log: PathBuf,
    /// Output directory (created if missing; the four PNGs and report.md in it are replaced).
    #[arg(long, value_name = "DIR")]
    out: PathBuf,
    /// Time between the arm shapes drawn in shape.png, s.
    #[arg(long, default_value_t = 0.5, value_name = "S")]
    shape_every: f64,
    /// TrueType font for the plots' text (default: the first found of DejaVu Sans, Liberation
    /// Sans, FreeSans in the usual system font folders).
    #[arg(long, value_name = "FILE")]
    font: Option<PathBuf>,
}

/// Font files tried, in order, when `--font` is not given (Debian's `fonts-dejavu-core`
/// installs the first).
pub const FONT_CANDIDATES: &[&str] = &[
    "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf",
    "/usr/share/fonts/dejavu/DejaVuSans.ttf",
    "/usr/share/fonts/TTF/DejaVuSans.ttf",
    "/usr/share/fonts/dejavu-sans-fonts/DejaVuSans.ttf",
    "/usr/share/fonts/truetype/liberation/LiberationSans-Regular.ttf",
    "/usr/share/fonts/liberation-sans/LiberationSans-Regular.ttf",
    "/usr/share/fonts/truetype/freefont/FreeSans.ttf",
    "/usr/local/share/fonts/DejaVuSans.ttf",
    "/Library/Fonts/Arial.ttf",
    "/System/Library/Fonts/Supplemental/Arial.ttf",
];

/// The font family name plotters' tick labels use (registered from the font file).
const FAMILY: &str = "sans-serif";

/// Names of the plot files written, in order.
pub const PLOTS: [&str; 4] = ["shape.png", "curvature.png", "tip.png", "error.png"];

/// Most arm shapes drawn in shape.png.
const MAX_SHAPES: usize = 200;

/// Draws words with a TrueType font.
#[derive(Clone, Copy)]
pub struct Painter {
    font: &'static FontRef<'static>,
}

impl std::fmt::Debug for Painter {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("Painter")
    }
}

/// Where a text's anchor point lies along the text.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Align {
    Left,
    Center,
}

impl Painter {
    /// Advance width of `text` at `px` pixels, pixels.
    fn width(&self, text: &str, px: f32) -> f32 {
        let sf = self.font.as_scaled(px);
        let mut w = 0.0;
        let mut prev = None;
        for c in text.chars() {
            let id = sf.glyph_id(c);
            if let Some(p) = prev {
                w += sf.kern(p, id);
            }
            w += sf.h_advance(id);
            prev = Some(id);
        }
        w
    }

    /// Draws `text` in black on `area` at `px` pixels; `at` (the area's pixels) is the top of the text
    /// line at the `align` point; `vertical` turns it a quarter turn anticlockwise (reading
    /// upward, `at` then on its left edge).
    fn draw(
        &self,
        area: &Area,
        text: &str,
        at: (i32, i32),
        px: f32,
        align: Align,
        vertical: bool,
    ) -> DrawResult {
        let sf = self.font.as_scaled(px);
        let w = self.width(text, px);
        let mut u = match align {
            Align::Left => 0.0,
            Align::Center => -w / 2.0,
        };
        let ascent = sf.ascent();
        let mut prev = None;
        for c in text.chars() {
            let id = sf.glyph_id(c);
            if let Some(p) = prev {
                u += sf.kern(p, id);
            }
            let mut result = Ok(());
            let glyph = id.with_scale_and_position(px, ab_glyph::point(u, ascent));
            if let Some(outline) = self.font.outline_glyph(glyph) {
                let b = outline.px_bounds();
                outline.draw(|gx, gy, coverage| {
                    if coverage <= 0.0 || result.is_err() {
                        return;
                    }
                    let du = b.min.x as i32 + gx as i32;
                    let dv = b.min.y as i32 + gy as i32;
                    let p = if vertical {
                        (at.0 + dv, at.1 - du)
                    } else {
                        (at.0 + du, at.1 + dv)
                    };
                    result = area.draw_pixel(p, &BLACK.mix(f64::from(coverage.min(1.0))));
                });
            }
            result?;
            u += sf.h_advance(id);
            prev = Some(id);
        }
        Ok(())
    }
}

/// Loads the plots' font: `explicit`, or the first of [`FONT_CANDIDATES`] that loads, once per
/// process (later calls return the first outcome). Returns the file and its painter, or why
/// none could be had.
pub fn register_font(explicit: Option<&Path>) -> Result<(PathBuf, Painter), String> {
    static REGISTERED: OnceLock<Result<(PathBuf, Painter), String>> = OnceLock::new();
    REGISTERED
        .get_or_init(|| {
            let candidates: Vec<PathBuf> = match explicit {
                Some(p) => vec![p.to_path_buf()],
                None => FONT_CANDIDATES.iter().map(PathBuf::from).collect(),
            };
            for path in &candidates {
                let Ok(bytes) = std::fs::read(path) else {
                    continue;
                };
                // plotters keeps fonts for the whole process: the file is read once and kept.
                let bytes: &'static [u8] = Box::leak(bytes.into_boxed_slice());
                let Ok(font) = FontRef::try_from_slice(bytes) else {
                    continue;
                };
                if plotters::style::register_font(FAMILY, FontStyle::Normal, bytes).is_ok() {
                    let font: &'static FontRef<'static> = Box::leak(Box::new(font));
                    return Ok((path.clone(), Painter { font }));
                }
            }
            Err(match explicit {
                Some(p) => format!("{} is not a readable TrueType font", p.display()),
                None => format!("no font found (tried {})", FONT_CANDIDATES.join(", ")),
            })
        })
        .clone()
}

type Area<'a> = DrawingArea<BitMapBackend<'a>, Shift>;
type Chart<'a, 'b> =
    ChartContext<'a, BitMapBackend<'b>, Cartesian2d<RangedCoordf64, RangedCoordf64>>;
type DrawResult = Result<(), Box<dyn std::error::Error>>;

/// How the plots are drawn.
#[derive(Debug, Clone, Copy)]
pub struct PlotStyle {
    /// The font for text (titles, axis names and labels, legends); None: no text.
    pub painter: Option<Painter>,
    /// Time between arm shapes, s.
    pub shape_every_s: f64,
    /// The arm's cross-section radius r_s, m: with obstacles, its body (what touches them) is
    /// drawn around the last shape; None: not drawn.
    pub arm_radius_m: Option<f64>,
}

/// One line of a plot.
struct Line {
    label: String,
    color: RGBColor,
    dashed: bool,
    points: Vec<(f64, f64)>,
}

/// A legend entry's sample.
#[derive(Clone, Copy)]
enum Mark {
    /// A line of this colour and width, dashed or not.
    Line(RGBColor, u32, bool),
    /// A filled patch.
    Patch(RGBAColor),
}

const BLUE_: RGBColor = RGBColor(31, 119, 180);
const ORANGE: RGBColor = RGBColor(255, 127, 14);
const GREEN_: RGBColor = RGBColor(44, 160, 44);
const RED_: RGBColor = RGBColor(214, 39, 40);
const PURPLE: RGBColor = RGBColor(148, 103, 189);
const BROWN: RGBColor = RGBColor(140, 86, 75);
const PALETTE: [RGBColor; 6] = [BLUE_, ORANGE, GREEN_, RED_, PURPLE, BROWN];
const AXIS_COLORS: [RGBColor; 3] = [RED_, GREEN_, BLUE_];
const AXES: [&str; 3] = ["x", "y", "z"];

/// The shade of the settled window.
const SHADE: RGBAColor = RGBAColor(0, 0, 0, 0.08);

/// Text sizes, pixels.
const TITLE_PX: f32 = 20.0;
const DESC_PX: f32 = 16.0;
const LEGEND_PX: f32 = 15.0;
const TICK_PX: u32 = 14;

/// Finite min and max of `values`, padded by 5 % (and to a span of at least `min_span`).
fn padded_range(values: impl Iterator<Item = f64>, min_span: f64) -> (f64, f64) {
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for v in values.filter(|v| v.is_finite()) {
        lo = lo.min(v);
        hi = hi.max(v);
    }
    if lo > hi {
        return (-min_span / 2.0, min_span / 2.0);
    }
    let pad = 0.05 * (hi - lo);
    let (mut lo, mut hi) = (lo - pad, hi + pad);
    if hi - lo < min_span {
        let mid = 0.5 * (lo + hi);
        lo = mid - min_span / 2.0;
        hi = mid + min_span / 2.0;
    }
    if (hi - lo).is_finite() {
        (lo, hi)
    } else {
        // Beyond what a plot can show (a damaged log): a range around 0.
        (-min_span / 2.0, min_span / 2.0)
    }
}

fn finite2(p: &(f64, f64)) -> bool {
    p.0.is_finite() && p.1.is_finite()
}

/// The time range of the ticks (never empty).
fn time_range(ticks: &[TickRecord]) -> (f64, f64) {
    let t0 = ticks.first().map_or(0.0, |t| t.t_s);
    let t1 = ticks.last().map_or(1.0, |t| t.t_s);
    if t0.is_finite() && t1.is_finite() && t1 > t0 {
        (t0, t1)
    } else {
        let t0 = if t0.is_finite() { t0 } else { 0.0 };
        (t0, t0 + 1.0)
    }
}

/// The decimals that the tick labels of an axis from `lo` to `hi` need: those of plotters' key
/// points there (its mesh's 11 bold lines).
fn tick_decimals(lo: f64, hi: f64) -> usize {
    if !(lo.is_finite() && hi.is_finite()) || lo == hi {
        return 2;
    }
    let points = RangedCoordf64::from(lo.min(hi)..lo.max(hi)).key_points(11usize);
    let step = points
        .windows(2)
        .map(|w| (w[1] - w[0]).abs())
        .fold(f64::INFINITY, f64::min);
    let tol = if step.is_finite() { step * 1e-3 } else { 1e-9 };
    (0..=6)
        .find(|&d| {
            let f = 10f64.powi(d as i32);
            points
                .iter()
                .all(|v| ((v * f).round() / f - v).abs() <= tol)
        })
        .unwrap_or(6)
}

/// A tick label with `decimals` decimals.
fn label(v: f64, decimals: usize) -> String {
    let s = format!("{v:.decimals$}");
    // No "-0.00".
    if s.trim_start_matches('-')
        .chars()
        .all(|c| c == '0' || c == '.')
    {
        s.trim_start_matches('-').to_string()
    } else {
        s
    }
}

/// Pixels left of the plot that the y tick labels and the y axis name take.
const Y_LABEL_AREA: u32 = 80;
/// Pixels below the plot that the x tick labels and the x axis name take.
const X_LABEL_AREA: u32 = 48;

/// Grid, frame and (with a font) tick labels and axis names, drawn on `root`; `y_sign` = -1
/// labels the y axis with the negated coordinate (z down).
fn draw_mesh(
    root: &Area,
    chart: &mut Chart,
    style: PlotStyle,
    x_desc: &str,
    y_desc: &str,
    y_sign: f64,
) -> DrawResult {
    let xr = chart.x_range();
    let yr = chart.y_range();
    let (xd, yd) = (
        tick_decimals(xr.start, xr.end),
        tick_decimals(yr.start, yr.end),
    );
    let xf = |v: &f64| label(*v, xd);
    let yf = |v: &f64| label(y_sign * *v, yd);
    let light = BLACK.mix(0.06);
    let bold = BLACK.mix(0.18);
    if style.painter.is_some() {
        chart
            .configure_mesh()
            .max_light_lines(4)
            .light_line_style(light)
            .bold_line_style(bold)
            .label_style((FAMILY, TICK_PX).into_font().color(&BLACK))
            .x_label_formatter(&xf)
            .y_label_formatter(&yf)
            .draw()?;
    } else {
        // No font: the grid without labels.
        chart
            .configure_mesh()
            .max_light_lines(4)
            .light_line_style(light)
            .bold_line_style(bold)
            .disable_axes()
            .draw()?;
    }
    chart.plotting_area().draw(&Rectangle::new(
        [(xr.start, yr.start), (xr.end, yr.end)],
        BLACK.stroke_width(1),
    ))?;
    if let Some(p) = style.painter {
        let (px, py) = chart.plotting_area().get_pixel_range();
        p.draw(
            root,
            x_desc,
            ((px.start + px.end) / 2, py.end + 24),
            DESC_PX,
            Align::Center,
            false,
        )?;
        p.draw(
            root,
            y_desc,
            (px.start - Y_LABEL_AREA as i32 + 2, (py.start + py.end) / 2),
            DESC_PX,
            Align::Center,
            true,
        )?;
    }
    Ok(())
}

fn draw_lines(chart: &mut Chart, lines: &[Line]) -> DrawResult {
    for l in lines {
        let pts: Vec<(f64, f64)> = l
            .points
            .iter()
            .copied()
            .filter(|(a, b)| a.is_finite() && b.is_finite())
            .collect();
        let style = ShapeStyle::from(&l.color).stroke_width(2);
        if l.dashed {
            chart.draw_series(DashedLineSeries::new(pts, 9, 6, style))?;
        } else {
            chart.draw_series(LineSeries::new(pts, style))?;
        }
    }
    Ok(())
}

/// A legend box in the corner of the chart's plot that covers the fewest of the points `avoid`
/// (chart coordinates), upper right on a tie, drawn on `root`.
fn draw_legend(
    root: &Area,
    chart: &Chart,
    style: PlotStyle,
    entries: &[(String, Mark)],
    avoid: &[(f64, f64)],
) -> DrawResult {
    let Some(p) = style.painter else {
        return Ok(());
    };
    if entries.is_empty() {
        return Ok(());
    }
    let (px, py) = chart.plotting_area().get_pixel_range();
    let row = 21;
    let text_w = entries
        .iter()
        .map(|(t, _)| p.width(t, LEGEND_PX).ceil() as i32)
        .max()
        .unwrap_or(0);
    let (sample, pad) = (28, 8);
    let w = pad + sample + 8 + text_w + pad;
    let h = 2 * pad + row * entries.len() as i32 - 4;
    let stride = (avoid.len() / 4000).max(1);
    let pixels: Vec<(i32, i32)> = avoid
        .iter()
        .step_by(stride)
        .filter(|p| p.0.is_finite() && p.1.is_finite())
        .map(|p| chart.backend_coord(p))
        .collect();
    let corners = [
        (px.end - 10 - w, py.start + 10),
        (px.start + 10, py.start + 10),
        (px.end - 10 - w, py.end - 10 - h),
        (px.start + 10, py.end - 10 - h),
    ];
    let covered = |c: &(i32, i32)| {
        pixels
            .iter()
            .filter(|p| {
                p.0 >= c.0 - 4 && p.0 <= c.0 + w + 4 && p.1 >= c.1 - 4 && p.1 <= c.1 + h + 4
            })
            .count()
    };
    let (x0, y0) = corners
        .iter()
        .copied()
        .min_by_key(covered)
        .unwrap_or(corners[0]);
    let x1 = x0 + w;
    root.draw(&Rectangle::new(
        [(x0, y0), (x1, y0 + h)],
        WHITE.mix(0.88).filled(),
    ))?;
    root.draw(&Rectangle::new(
        [(x0, y0), (x1, y0 + h)],
        BLACK.mix(0.45).stroke_width(1),
    ))?;
    for (k, (text, mark)) in entries.iter().enumerate() {
        let top = y0 + pad + row * k as i32;
        let mid = top + 9;
        let (a, b) = (x0 + pad, x0 + pad + sample);
        match *mark {
            Mark::Line(color, width, dashed) => {
                if dashed {
                    for s in [a, a + 11, a + 22] {
                        root.draw(&PathElement::new(
                            vec![(s, mid), ((s + 7).min(b), mid)],
                            color.stroke_width(width),
                        ))?;
                    }
                } else {
                    root.draw(&PathElement::new(
                        vec![(a, mid), (b, mid)],
                        color.stroke_width(width),
                    ))?;
                }
            }
            Mark::Patch(color) => {
                root.draw(&Rectangle::new(
                    [(a, mid - 7), (b, mid + 7)],
                    color.filled(),
                ))?;
            }
        }
        p.draw(root, text, (b + 8, top), LEGEND_PX, Align::Left, false)?;
    }
    Ok(())
}

fn line_entries(lines: &[Line]) -> Vec<(String, Mark)> {
    lines
        .iter()
        .map(|l| (l.label.clone(), Mark::Line(l.color, 2, l.dashed)))
        .collect()
}

/// A title strip of `height` pixels at the top of `root`; returns the rest.
fn title<'a>(
    root: &Area<'a>,
    text: &str,
    height: u32,
    style: PlotStyle,
) -> Result<Area<'a>, Box<dyn std::error::Error>> {
    let (_, rest) = root.split_vertically(height);
    if let Some(p) = style.painter {
        p.draw(root, text, (15, 10), TITLE_PX, Align::Left, false)?;
    }
    Ok(rest)
}

/// The frame of a time-series panel.
struct Panel<'a> {
    /// Time range, s.
    t: (f64, f64),
    /// Name of the y axis.
    y_desc: &'a str,
    /// A time window to shade, s.
    shade: Option<(f64, f64)>,
    /// Smallest span of the y axis.
    min_span: f64,
}

/// One time-series panel on `area`, a part of `root`.
fn time_panel(
    root: &Area,
    area: &Area,
    panel: Panel,
    lines: &[Line],
    style: PlotStyle,
) -> DrawResult {
    let Panel {
        t,
        y_desc,
        shade,
        min_span,
    } = panel;
    let (y0, y1) = padded_range(
        lines.iter().flat_map(|l| l.points.iter().map(|p| p.1)),
        min_span,
    );
    let mut chart = ChartBuilder::on(area)
        .margin(10)
        .margin_right(20)
        .x_label_area_size(X_LABEL_AREA)
        .y_label_area_size(Y_LABEL_AREA)
        .build_cartesian_2d(t.0..t.1, y0..y1)?;
    if let Some((a, b)) = shade {
        let (a, b) = (a.max(t.0), b.min(t.1));
        if a < b {
            chart.draw_series(std::iter::once(Rectangle::new(
                [(a, y0), (b, y1)],
                SHADE.filled(),
            )))?;
        }
    }
    draw_mesh(root, &mut chart, style, "t, s", y_desc, 1.0)?;
    draw_lines(&mut chart, lines)?;
    let mut entries = line_entries(lines);
    if shade.is_some() {
        entries.push(("settled window".into(), Mark::Patch(SHADE)));
    }
    let avoid: Vec<(f64, f64)> = lines
        .iter()
        .flat_map(|l| l.points.iter().copied())
        .collect();
    draw_legend(root, &chart, style, &entries, &avoid)?;
    Ok(())
}

fn save(root: &Area) -> DrawResult {
    root.present()?;
    Ok(())
}

/// `tip.png`: desired and measured x, y, z over time.
fn tip_plot(path: &Path, ticks: &[TickRecord], head: &str, style: PlotStyle) -> DrawResult {
    let root = BitMapBackend::new(path, (1000, 980)).into_drawing_area();
    root.fill(&WHITE)?;
    let body = title(
        &root,
        &format!("Desired and measured tip position ({head})"),
        40,
        style,
    )?;
    let t = time_range(ticks);
    for (a, area) in body.split_evenly((3, 1)).iter().enumerate() {
        let lines = [
            Line {
                label: format!("desired {}", AXES[a]),
                color: RED_,
                dashed: true,
                points: ticks.iter().map(|k| (k.t_s, k.desired_m[a])).collect(),
            },
            Line {
                label: format!("measured {}", AXES[a]),
                color: BLUE_,
                dashed: false,
                points: ticks.iter().map(|k| (k.t_s, k.tip_m[a])).collect(),
            },
        ];
        let panel = Panel {
            t,
            y_desc: &format!("{}, m", AXES[a]),
            shade: None,
            min_span: 0.01,
        };
        time_panel(&root, area, panel, &lines, style)?;
    }
    save(&root)
}

/// `error.png`: measured - desired per axis over time, mm.
fn error_plot(
    path: &Path,
    ticks: &[TickRecord],
    settled: (f64, f64),
    head: &str,
    style: PlotStyle,
) -> DrawResult {
    let root = BitMapBackend::new(path, (1000, 580)).into_drawing_area();
    root.fill(&WHITE)?;
    let body = title(
        &root,
        &format!("Tip error, measured - desired ({head})"),
        40,
        style,
    )?;
    let lines: Vec<Line> = (0..3)
        .map(|a| Line {
            label: format!("{} error", AXES[a]),
            color: AXIS_COLORS[a],
            dashed: false,
            points: ticks
                .iter()
                .map(|k| (k.t_s, (k.tip_m[a] - k.desired_m[a]) * 1e3))
                .collect(),
        })
        .collect();
    let panel = Panel {
        t: time_range(ticks),
        y_desc: "error, mm",
        shade: Some(settled),
        min_span: 1.0,
    };
    time_panel(&root, &body, panel, &lines, style)?;
    save(&root)
}

/// `curvature.png`: kx and ky (eq. 27) of each segment over time.
fn curvature_plot(
    path: &Path,
    ticks: &[TickRecord],
    segments: usize,
    head: &str,
    style: PlotStyle,
) -> DrawResult {
    let root = BitMapBackend::new(path, (1000, 780)).into_drawing_area();
    root.fill(&WHITE)?;
    let body = title(
        &root,
        &format!("Curvature of each plant segment, eq. 27: kx = ux / l, ky = uy / l ({head})"),
        40,
        style,
    )?;
    let t = time_range(ticks);
    for (c, area) in body.split_evenly((2, 1)).iter().enumerate() {
        let lines: Vec<Line> = (0..segments)
            .map(|s| Line {
                label: match s {
                    0 => "segment 1 (base)".to_string(),
                    s if s + 1 == segments => format!("segment {} (tip)", s + 1),
                    s => format!("segment {}", s + 1),
                },
                color: PALETTE[s % PALETTE.len()],
                dashed: false,
                points: ticks
                    .iter()
                    .map(|k| {
                        let q = &k.q_plant[3 * s..3 * s + 3];
                        (k.t_s, curvature(q[0], q[1], q[2])[c])
                    })
                    .collect(),
            })
            .collect();
        let panel = Panel {
            t,
            y_desc: ["kx, 1/m", "ky, 1/m"][c],
            shade: None,
            min_span: 0.2,
        };
        time_panel(&root, area, panel, &lines, style)?;
    }
    save(&root)
}

/// Backbone points (x, z) of configuration `q`, `per_segment` points per segment after the
/// mount.
fn backbone_xz(q: &[f64], per_segment: usize) -> Vec<(f64, f64)> {
    let qv = DVector::from_column_slice(q);
    let mut pts = vec![(0.0, 0.0)];
    for segment in 0..q.len() / 3 {
        for k in 1..=per_segment {
            let p = backbone_position(
                &qv,
                BackbonePoint {
                    segment,
                    fraction: k as f64 / per_segment as f64,
                },
            );
            pts.push((p.x, p.z));
        }
    }
    pts
}

/// The outline, in xoz, of the points within `r` of the segment from `p` to `q` (a circle if
/// they coincide).
fn stadium(p: (f64, f64), q: (f64, f64), r: f64) -> Vec<(f64, f64)> {
    let (dx, dz) = (q.0 - p.0, q.1 - p.1);
    let ang = if dx.hypot(dz) > 1e-12 {
        dz.atan2(dx)
    } else {
        0.0
    };
    let n = 48;
    let half = std::f64::consts::PI;
    let mut pts = Vec::with_capacity(2 * n + 2);
    for (c, from) in [(q, ang - half / 2.0), (p, ang + half / 2.0)] {
        for k in 0..=n {
            let a = from + half * k as f64 / n as f64;
            pts.push((c.0 + r * a.cos(), c.1 + r * a.sin()));
        }
    }
    pts
}

/// The part of polygon `poly` where `n . x <= c` (Sutherland-Hodgman against one line).
fn clip_half_plane(poly: &[(f64, f64)], n: (f64, f64), c: f64) -> Vec<(f64, f64)> {
    let f = |p: (f64, f64)| n.0 * p.0 + n.1 * p.1 - c;
    let mut out = Vec::new();
    for i in 0..poly.len() {
        let a = poly[i];
        let b = poly[(i + 1) % poly.len()];
        let (fa, fb) = (f(a), f(b));
        if fa <= 0.0 {
            out.push(a);
        }
        if (fa < 0.0 && fb > 0.0) || (fa > 0.0 && fb < 0.0) {
            let s = fa / (fa - fb);
            out.push((a.0 + s * (b.0 - a.0), a.1 + s * (b.1 - a.1)));
        }
    }
    out
}

/// An obstacle drawn in xoz: its filled outline (x, z) and, for a half-space, the boundary
/// line.
struct ObstacleShape {
    outline: Vec<(f64, f64)>,
    boundary: Option<[(f64, f64); 2]>,
}

/// The obstacle in the xoz view `(x0, x1, z0, z1)`: a sphere's and a capsule's silhouettes
/// along y (a capsule along y is a circle), a half-space's section at y = 0 (None if its
/// boundary is parallel to xoz).
fn obstacle_shape(ob: &Obstacle, view: (f64, f64, f64, f64)) -> Option<ObstacleShape> {
    match ob {
        Obstacle::Sphere { centre, radius } => Some(ObstacleShape {
            outline: stadium((centre.x, centre.z), (centre.x, centre.z), *radius),
            boundary: None,
        }),
        Obstacle::Capsule { a, b, radius } => Some(ObstacleShape {
            outline: stadium((a.x, a.z), (b.x, b.z), *radius),
            boundary: None,
        }),
        Obstacle::HalfSpace { point, normal } => {
            let n = (normal.x, normal.z);
            let len = n.0.hypot(n.1);
            if len < 1e-9 * normal.norm() || !len.is_finite() {
                return None;
            }
            // Section at y = 0: n_x x + n_z z <= n . point.
            let c = normal.dot(point);
            let (x0, x1, z0, z1) = view;
            let rect = [(x0, z0), (x1, z0), (x1, z1), (x0, z1)];
            let outline = clip_half_plane(&rect, n, c);
            // The boundary line, clipped to the view: the solid's outline minus the view's
            // edges is awkward; clip a long line instead.
            let foot = (n.0 * c / (len * len), n.1 * c / (len * len));
            let dir = (-n.1 / len, n.0 / len);
            let big = 10.0 * ((x1 - x0) + (z1 - z0) + foot.0.abs() + foot.1.abs());
            let mut seg = vec![
                (foot.0 - big * dir.0, foot.1 - big * dir.1),
                (foot.0 + big * dir.0, foot.1 + big * dir.1),
            ];
            for (nn, cc) in [
                ((1.0, 0.0), x1),
                ((-1.0, 0.0), -x0),
                ((0.0, 1.0), z1),
                ((0.0, -1.0), -z0),
            ] {
                seg = clip_segment(&seg, nn, cc);
            }
            Some(ObstacleShape {
                outline,
                boundary: (seg.len() == 2).then(|| [seg[0], seg[1]]),
            })
        }
    }
}

/// The part of the segment `seg` (two points) where `n . x <= c`.
fn clip_segment(seg: &[(f64, f64)], n: (f64, f64), c: f64) -> Vec<(f64, f64)> {
    if seg.len() != 2 {
        return Vec::new();
    }
    let f = |p: (f64, f64)| n.0 * p.0 + n.1 * p.1 - c;
    let (a, b) = (seg[0], seg[1]);
    let (fa, fb) = (f(a), f(b));
    match (fa <= 0.0, fb <= 0.0) {
        (true, true) => vec![a, b],
        (false, false) => Vec::new(),
        _ => {
            let s = fa / (fa - fb);
            let m = (a.0 + s * (b.0 - a.0), a.1 + s * (b.1 - a.1));
            if fa <= 0.0 { vec![a, m] } else { vec![m, b] }
        }
    }
}

/// The outline of the points within `r` of the polyline `pts` (x, z), with square ends: the
/// arm's body about its backbone.
fn band(pts: &[(f64, f64)], r: f64) -> Vec<(f64, f64)> {
    let n = pts.len();
    if n < 2 {
        return Vec::new();
    }
    let normal = |i: usize| {
        let (a, b) = (pts[i.saturating_sub(1)], pts[(i + 1).min(n - 1)]);
        let (dx, dz) = (b.0 - a.0, b.1 - a.1);
        let len = dx.hypot(dz);
        if len > 0.0 {
            (-dz / len, dx / len)
        } else {
            (1.0, 0.0)
        }
    };
    let mut left = Vec::with_capacity(2 * n);
    let mut right = Vec::with_capacity(n);
    for (i, p) in pts.iter().enumerate() {
        let (nx, nz) = normal(i);
        left.push((p.0 + r * nx, p.1 + r * nz));
        right.push((p.0 - r * nx, p.1 - r * nz));
    }
    left.extend(right.into_iter().rev());
    left
}

/// The ticks at which the arm is drawn: every `every` s from the first, and the last.
fn shape_ticks(ticks: &[TickRecord], every: f64) -> Vec<usize> {
    let mut idx = Vec::new();
    let Some(first) = ticks.first() else {
        return idx;
    };
    let t0 = first.t_s;
    let mut next = t0;
    for (i, t) in ticks.iter().enumerate() {
        if t.t_s >= next - 1e-9 {
            idx.push(i);
            // The first multiple of `every` after this tick (in one step: a log's times may
            // jump).
            next = t0 + every * (((t.t_s - t0 + 1e-9) / every).floor() + 1.0);
            if !next.is_finite() {
                break;
            }
        }
        if idx.len() > MAX_SHAPES {
            break;
        }
    }
    if idx.last() != Some(&(ticks.len() - 1)) {
        idx.push(ticks.len() - 1);
    }
    idx
}

/// Plot width of shape.png, pixels; its height follows from equal scales.
const SHAPE_PLOT_W: u32 = 800;

/// `shape.png`: the arm in xoz at regular times, obstacles, tip paths; z down.
fn shape_plot(
    path: &Path,
    ticks: &[TickRecord],
    obstacles: &[Obstacle],
    head: &str,
    style: PlotStyle,
) -> DrawResult {
    let idx = shape_ticks(ticks, style.shape_every_s);
    let shapes: Vec<(f64, Vec<(f64, f64)>)> = idx
        .iter()
        .map(|&i| (ticks[i].t_s, backbone_xz(&ticks[i].q_plant, 12)))
        .collect();
    let desired: Vec<(f64, f64)> = ticks
        .iter()
        .map(|k| (k.desired_m[0], k.desired_m[2]))
        .filter(finite2)
        .collect();
    let tip: Vec<(f64, f64)> = ticks
        .iter()
        .map(|k| (k.tip_m[0], k.tip_m[2]))
        .filter(finite2)
        .collect();
    // The view: the arm, the paths and the mount, with the bounded obstacles near them.
    let arm_pts = || {
        shapes
            .iter()
            .flat_map(|s| s.1.iter().copied())
            .chain(desired.iter().copied())
            .chain(tip.iter().copied())
            .chain(std::iter::once((0.0, 0.0)))
            .filter(|p| p.0.is_finite() && p.1.is_finite())
    };
    let (mut x0, mut x1) = padded_range(arm_pts().map(|p| p.0), 0.1);
    let (mut z0, mut z1) = padded_range(arm_pts().map(|p| p.1), 0.1);
    let near = 0.25;
    for ob in obstacles {
        let bounds = match ob {
            Obstacle::Sphere { centre, radius } => Some((
                centre.x - radius,
                centre.x + radius,
                centre.z - radius,
                centre.z + radius,
            )),
            Obstacle::Capsule { a, b, radius } => Some((
                a.x.min(b.x) - radius,
                a.x.max(b.x) + radius,
                a.z.min(b.z) - radius,
                a.z.max(b.z) + radius,
            )),
            Obstacle::HalfSpace { .. } => None,
        };
        let finite = |b: &(f64, f64, f64, f64)| {
            b.0.is_finite() && b.1.is_finite() && b.2.is_finite() && b.3.is_finite()
        };
        if let Some((bx0, bx1, bz0, bz1)) = bounds.filter(finite) {
            let (nx0, nx1, nz0, nz1) = (x0 - near, x1 + near, z0 - near, z1 + near);
            if bx1 > nx0 && bx0 < nx1 && bz1 > nz0 && bz0 < nz1 {
                x0 = x0.min(bx0.max(nx0) - 0.02);
                x1 = x1.max(bx1.min(nx1) + 0.02);
                z0 = z0.min(bz0.max(nz0) - 0.02);
                z1 = z1.max(bz1.min(nz1) + 0.02);
            }
        }
    }
    // Equal scales: the plot's pixel height follows from its width, within limits; the
    // shorter span widens to fill the plot.
    let pw = f64::from(SHAPE_PLOT_W);
    let mut scale = pw / (x1 - x0);
    let mut ph = (z1 - z0) * scale;
    if ph > 1000.0 {
        ph = 1000.0;
        scale = ph / (z1 - z0);
        let mid = 0.5 * (x0 + x1);
        (x0, x1) = (mid - pw / scale / 2.0, mid + pw / scale / 2.0);
    } else if ph < 360.0 {
        ph = 360.0;
        let mid = 0.5 * (z0 + z1);
        (z0, z1) = (mid - ph / scale / 2.0, mid + ph / scale / 2.0);
    }
    let (ml, mr, mt, mb) = (15u32, 20u32, 50u32, 10u32);
    let ph = ph.round() as u32;
    let root = BitMapBackend::new(
        path,
        (
            ml + Y_LABEL_AREA + SHAPE_PLOT_W + mr,
            mt + ph + X_LABEL_AREA + mb,
        ),
    )
    .into_drawing_area();
    root.fill(&WHITE)?;
    if let Some(p) = style.painter {
        p.draw(
            &root,
            &format!("Arm shape in the xoz plane, z down ({head})"),
            (15, 12),
            TITLE_PX,
            Align::Left,
            false,
        )?;
    }
    // Chart coordinates: (x, -z), so that z grows downward; the labels show z.
    let mut chart = ChartBuilder::on(&root)
        .margin_top(mt)
        .margin_bottom(mb)
        .margin_left(ml)
        .margin_right(mr)
        .x_label_area_size(X_LABEL_AREA)
        .y_label_area_size(Y_LABEL_AREA)
        .build_cartesian_2d(x0..x1, -z1..-z0)?;
    draw_mesh(&root, &mut chart, style, "x, m", "z, m (down)", -1.0)?;
    let flip = |p: &(f64, f64)| (p.0, -p.1);
    let ob_fill = RGBColor(110, 110, 110).mix(0.35);
    let ob_edge = RGBColor(70, 70, 70);
    let mut entries = Vec::new();
    for ob in obstacles {
        let Some(shape) = obstacle_shape(ob, (x0, x1, z0, z1)) else {
            continue;
        };
        if !shape.outline.iter().all(finite2) {
            continue;
        }
        let outline: Vec<(f64, f64)> = shape.outline.iter().map(flip).collect();
        if outline.len() >= 3 {
            chart.draw_series(std::iter::once(Polygon::new(
                outline.clone(),
                ob_fill.filled(),
            )))?;
            if shape.boundary.is_none() {
                let mut closed = outline.clone();
                closed.push(outline[0]);
                chart.draw_series(std::iter::once(PathElement::new(
                    closed,
                    ob_edge.stroke_width(2),
                )))?;
            }
        }
        if let Some([a, b]) = shape.boundary {
            chart.draw_series(std::iter::once(PathElement::new(
                vec![flip(&a), flip(&b)],
                ob_edge.stroke_width(3),
            )))?;
        }
        if entries.is_empty() {
            entries.push(("obstacle".to_string(), Mark::Patch(ob_fill)));
        }
    }
    // The arm's body at the end, to show what touches the obstacles (if any).
    let body_radius = style.arm_radius_m.filter(|_| !obstacles.is_empty());
    if let (Some(r), Some((t_end, last))) = (body_radius, shapes.last()) {
        let body: Vec<(f64, f64)> = band(last, r).iter().map(flip).collect();
        if body.len() >= 3 && r.is_finite() && r > 0.0 {
            let fill = RGBColor(10, 40, 120).mix(0.12);
            chart.draw_series(std::iter::once(Polygon::new(body, fill.filled())))?;
            entries.push((
                format!("arm body at t = {t_end} s (r_s = {r} m)"),
                Mark::Patch(fill),
            ));
        }
    }
    // The mount.
    chart.draw_series(std::iter::once(PathElement::new(
        vec![(-0.04, 0.0), (0.04, 0.0)],
        BLACK.stroke_width(5),
    )))?;
    // Arm shapes, light (early) to dark (late), with the segment ends marked.
    let n = shapes.len().max(2) - 1;
    let mut last_color = BLUE_;
    for (k, (_, pts)) in shapes.iter().enumerate() {
        let s = k as f64 / n as f64;
        let mix = |a: u8, b: u8| (f64::from(a) + s * (f64::from(b) - f64::from(a))).round() as u8;
        let color = RGBColor(mix(175, 10), mix(195, 40), mix(230, 120));
        last_color = color;
        let pts: Vec<(f64, f64)> = pts.iter().filter(|p| finite2(p)).map(flip).collect();
        chart.draw_series(LineSeries::new(pts.clone(), color.stroke_width(3)))?;
        chart.draw_series(
            pts.iter()
                .skip(12)
                .step_by(12)
                .map(|p| Circle::new(*p, 3, color.filled())),
        )?;
    }
    entries.push((
        format!("arm every {} s, light to dark", style.shape_every_s),
        Mark::Line(last_color, 3, false),
    ));
    chart.draw_series(DashedLineSeries::new(
        desired.iter().map(flip).collect::<Vec<_>>(),
        9,
        6,
        RED_.stroke_width(2),
    ))?;
    entries.push(("desired tip path".into(), Mark::Line(RED_, 2, true)));
    chart.draw_series(LineSeries::new(
        tip.iter().map(flip).collect::<Vec<_>>(),
        ORANGE.stroke_width(2),
    ))?;
    entries.push(("tip path".into(), Mark::Line(ORANGE, 2, false)));
    if let Some(p) = style.painter {
        // The first and last shapes' times beside their tips.
        let mut marked = Vec::new();
        for k in [0, shapes.len() - 1] {
            if marked.contains(&k) {
                continue;
            }
            marked.push(k);
            let (t, pts) = &shapes[k];
            if let Some(tip) = pts.last() {
                let (x, y) = chart.backend_coord(&flip(tip));
                p.draw(
                    &root,
                    &format!("t = {t} s"),
                    (x + 8, y + 4),
                    LEGEND_PX,
                    Align::Left,
                    false,
                )?;
            }
        }
    }
    let avoid: Vec<(f64, f64)> = shapes
        .iter()
        .flat_map(|s| s.1.iter())
        .chain(&desired)
        .chain(&tip)
        .map(flip)
        .collect();
    draw_legend(&root, &chart, style, &entries, &avoid)?;
    save(&root)
}

/// mm with 3 decimals; `-` for an absent figure (NaN: a window without ticks).
fn mm(v: f64) -> String {
    if v.is_nan() {
        "-".into()
    } else {
        format!("{:.3}", v * 1e3)
    }
}

fn axis_row(
    out: &mut String,
    axis: &str,
    whole: &AxisStats,
    settled: &AxisStats,
    paper: Option<(f64, f64)>,
) {
    let (pm, pp) = paper.map_or(("—".to_string(), "—".to_string()), |(m, p)| {
        (mm(m), mm(p))
    });
    let _ = writeln!(
        out,
        "| {axis} | {} | {} | {} | {} | {pm} | {pp} |",
        mm(whole.mean_abs),
        mm(whole.peak_abs),
        mm(settled.mean_abs),
        mm(settled.peak_abs),
    );
}

/// The markdown report of a log with metrics `m`; `source` names the log.
pub fn markdown(
    source: &Path,
    log: &LogContents,
    m: &Metrics,
    ticks: &[TickRecord],
    style: PlotStyle,
) -> String {
    let h = &log.header;
    let mut out = String::new();
    let _ = writeln!(
        out,
        "# Run report: {} ({} sensing, preset {}, seed {})\n",
        h.scenario, h.sensing, h.preset, h.seed
    );
    let _ = writeln!(
        out,
        "- log: `{}`, written by `{}`",
        source.display(),
        h.writer
    );
    let (t0, t1) = time_range(ticks);
    let _ = writeln!(
        out,
        "- read: {} records (header + {} ticks), t = {t0} .. {t1} s; {}",
        log.records.len() + 1,
        ticks.len(),
        if log.tail_cut {
            "**the tail was cut**: the file ends in an incomplete or corrupt record, dropped with anything after it; the figures below cover the ticks read"
        } else {
            "the log is complete"
        }
    );
    let _ = writeln!(
        out,
        "- settled window: {} .. {} s; plant segments: {}",
        h.settled_window_s.0, h.settled_window_s.1, h.plant_segments,
    );
    if h.obstacles.is_empty() {
        let _ = writeln!(out, "- obstacles: none");
    } else {
        let _ = writeln!(out, "- obstacles (base frame, m):");
        let v = |p: &nalgebra::Vector3<f64>| format!("[{}, {}, {}]", p.x, p.y, p.z);
        for ob in &h.obstacles {
            let what = match ob {
                Obstacle::Sphere { centre, radius } => {
                    format!("sphere at {}, radius {radius}", v(centre))
                }
                Obstacle::Capsule { a, b, radius } => {
                    format!("capsule from {} to {}, radius {radius}", v(a), v(b))
                }
                Obstacle::HalfSpace { point, normal } => format!(
                    "half-space through {}, outward normal {}",
                    v(point),
                    v(normal)
                ),
            };
            let drawn = if obstacle_shape(ob, (-1.0, 1.0, -1.0, 1.0)).is_some() {
                ""
            } else {
                " (not in shape.png: its boundary is parallel to the xoz plane)"
            };
            let _ = writeln!(out, "  - {what}{drawn}");
        }
    }
    let _ = writeln!(out, "- the paper's figure: {}\n", h.paper.1);
    let _ = writeln!(out, "## Tip error, mm\n");
    let _ = writeln!(
        out,
        "Mean and peak of |measured - desired| per axis, over the whole run and the settled window, beside the paper's figures (the paper reports x and z).\n"
    );
    let _ = writeln!(
        out,
        "| axis | whole mean | whole peak | settled mean | settled peak | paper mean | paper peak |"
    );
    let _ = writeln!(out, "|---|---:|---:|---:|---:|---:|---:|");
    let p = h.paper.0;
    axis_row(&mut out, "x", &m.whole.x, &m.settled.x, Some((p[0], p[1])));
    axis_row(&mut out, "y", &m.whole.y, &m.settled.y, None);
    axis_row(&mut out, "z", &m.whole.z, &m.settled.z, Some((p[2], p[3])));
    let _ = writeln!(
        out,
        "\nRelative errors of the whole run, mean / peak abs error divided by the largest |desired coordinate| (%):\n"
    );
    let _ = writeln!(out, "| axis | relative mean (%) | relative peak (%) |");
    let _ = writeln!(out, "|---|---:|---:|");
    for (a, axis) in AXES.iter().enumerate() {
        let _ = writeln!(
            out,
            "| {axis} | {:.3} | {:.3} |",
            m.relative[a][0] * 100.0,
            m.relative[a][1] * 100.0
        );
    }
    let _ = writeln!(out, "\n## Commands and contact\n");
    let _ = writeln!(out, "| metric | value |");
    let _ = writeln!(out, "|---|---:|");
    let _ = writeln!(
        out,
        "| max commanded pressure (kPa) | {:.3} |",
        m.max_pressure_pa / 1e3
    );
    let _ = writeln!(
        out,
        "| saturated ticks (%) | {:.3} |",
        m.saturated_fraction * 100.0
    );
    let _ = writeln!(
        out,
        "| chatter: RMS tick-to-tick command change (kPa) | {:.3} |",
        m.chatter_rms_pa / 1e3
    );
    let _ = writeln!(
        out,
        "| peak contact force (N) | {:.3} |",
        m.peak_contact_force_n
    );
    let _ = writeln!(out, "\n## Plots\n");
    if style.painter.is_none() {
        let _ = writeln!(out, "(drawn without text: no font was found)\n");
    }
    let captions = [
        "arm shape in the xoz plane, z down (paper Figs. 6-9 a)",
        "curvature of each segment, eq. 27 (Figs. 6-9 b)",
        "desired and measured tip position (Figs. 6-9 c)",
        "tip error (Figs. 6-9 d)",
    ];
    for (file, caption) in PLOTS.iter().zip(captions) {
        let _ = writeln!(
            out,
            "**{caption}** ([{file}]({file}))\n\n![{caption}]({file})\n"
        );
    }
    out
}

/// What a report wrote.
#[derive(Debug)]
pub struct Written {
    /// The metrics in report.md.
    pub metrics: Metrics,
    /// The files written.
    pub files: Vec<PathBuf>,
}

/// Writes the plots and report.md of `log` into `out`.
pub fn write_report(
    source: &Path,
    log: &LogContents,
    out: &Path,
    style: PlotStyle,
) -> anyhow::Result<Written> {
    if !(style.shape_every_s.is_finite() && style.shape_every_s > 0.0) {
        bail!(
            "--shape-every must be a positive number of seconds, got {}",
            style.shape_every_s
        );
    }
    let segments = check_ticks(log)?;
    let ticks: Vec<TickRecord> = log.ticks().cloned().collect();
    if ticks.is_empty() {
        bail!("the log holds no tick records: nothing to plot");
    }
    if segments == 0 {
        bail!("the log's header says the plant has no segments: no shape to draw");
    }
    let shapes = shape_ticks(&ticks, style.shape_every_s).len();
    if shapes > MAX_SHAPES {
        bail!(
            "--shape-every {} s would draw {shapes} arm shapes (at most {MAX_SHAPES}): give a longer interval",
            style.shape_every_s
        );
    }
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let h = &log.header;
    let head = format!("{}, {} sensing", h.scenario, h.sensing);
    let m = metrics(&ticks, h.settled_window_s);
    let files: Vec<PathBuf> = PLOTS.iter().map(|f| out.join(f)).collect();
    let draw_err = |file: &Path| {
        let file = file.display().to_string();
        move |e: Box<dyn std::error::Error>| anyhow!("drawing {file}: {e}")
    };
    shape_plot(&files[0], &ticks, &h.obstacles, &head, style).map_err(draw_err(&files[0]))?;
    curvature_plot(&files[1], &ticks, segments, &head, style).map_err(draw_err(&files[1]))?;
    tip_plot(&files[2], &ticks, &head, style).map_err(draw_err(&files[2]))?;
    error_plot(&files[3], &ticks, h.settled_window_s, &head, style).map_err(draw_err(&files[3]))?;
    let md = out.join("report.md");
    std::fs::write(&md, markdown(source, log, &m, &ticks, style))
        .with_context(|| format!("writing {}", md.display()))?;
    let mut files = files;
    files.push(md);
    Ok(Written { metrics: m, files })
}

/// A recorder's log (a pipeline run) with its samples replaced by the ticks rebuilt from them
/// (`softarm::pipeline::replay`); any other log as it is.
fn with_pipeline_ticks(log: LogContents) -> anyhow::Result<LogContents> {
    if log.pipeline().is_none() {
        return Ok(log);
    }
    let rebuilt = softarm::pipeline::replay::rebuild(&log).context("rebuilding the ticks")?;
    println!(
        "rebuilt {} ticks from the recorder's samples ({} incomplete)",
        rebuilt.ticks.len(),
        rebuilt.incomplete
    );
    Ok(LogContents {
        header: log.header,
        records: rebuilt
            .ticks
            .into_iter()
            .map(softarm::record::Record::Tick)
            .collect(),
        tail_cut: log.tail_cut,
        damaged: log.damaged,
    })
}

/// Runs `softarm report`.
pub fn run(params: &Params, args: &ReportArgs) -> anyhow::Result<()> {
    let log = load(&args.log)?;
    println!("{}", read_summary(&args.log, &log));
    let log = with_pipeline_ticks(log)?;
    let painter = match register_font(args.font.as_deref()) {
        Ok((_, painter)) => Some(painter),
        Err(why) => {
            if args.font.is_some() {
                bail!("--font: {why}");
            }
            eprintln!(
                "softarm: warning: {why}; the plots are drawn without text (install a TrueType font, e.g. Debian's fonts-dejavu-core, or pass --font FILE)"
            );
            None
        }
    };
    let style = PlotStyle {
        painter,
        shape_every_s: args.shape_every,
        arm_radius_m: Some(params.arm.contact_radius_m),
    };
    let written = write_report(&args.log, &log, &args.out, style)?;
    let s = &written.metrics.settled;
    println!(
        "settled tip error, mm (mean/peak): x {}/{}, y {}/{}, z {}/{}",
        mm(s.x.mean_abs),
        mm(s.x.peak_abs),
        mm(s.y.mean_abs),
        mm(s.y.peak_abs),
        mm(s.z.mean_abs),
        mm(s.z.peak_abs)
    );
    for f in &written.files {
        println!("wrote {}", f.display());
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::export::tests::tiny_log_bytes;
    use softarm::record::parse_log;

    const PNG_SIGNATURE: [u8; 8] = [0x89, b'P', b'N', b'G', 0x0D, 0x0A, 0x1A, 0x0A];

    fn out_dir(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("softarm-report-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        d
    }

    /// With text if a font is installed.
    fn style(text: bool) -> PlotStyle {
        PlotStyle {
            painter: if text {
                register_font(None).ok().map(|f| f.1)
            } else {
                None
            },
            shape_every_s: 0.25,
            arm_radius_m: Some(0.05),
        }
    }

    fn check_pngs(dir: &Path) {
        for f in PLOTS {
            let bytes = std::fs::read(dir.join(f)).expect(f);
            assert!(bytes.len() > 1000, "{f} is {} bytes", bytes.len());
            assert_eq!(bytes[..8], PNG_SIGNATURE, "{f} is not a PNG");
        }
    }

    /// The numbers of the first table row starting `| {name} |`.
    fn row(md: &str, name: &str) -> Vec<f64> {
        let prefix = format!("| {name} |");
        let line = md
            .lines()
            .find(|l| l.starts_with(&prefix))
            .unwrap_or_else(|| panic!("no row {name} in\n{md}"));
        line[prefix.len()..]
            .split('|')
            .filter_map(|f| f.trim().parse::<f64>().ok())
            .collect()
    }

    /// `a`, printed with 3 decimals, is `b`.
    fn close(a: f64, b: f64) {
        assert!((a - b).abs() <= 5.0001e-4, "{a} vs {b}");
    }

    #[test]
    fn report_writes_plots_and_the_metrics_of_sim() {
        let log = parse_log(tiny_log_bytes()).expect("log");
        let dir = out_dir("full");
        let written = write_report(Path::new("tiny.log"), &log, &dir, style(true)).expect("report");
        check_pngs(&dir);
        let ticks: Vec<TickRecord> = log.ticks().cloned().collect();
        let m = metrics(&ticks, log.header.settled_window_s);
        assert_eq!(written.metrics, m);
        let md = std::fs::read_to_string(dir.join("report.md")).expect("report.md");
        assert!(md.contains("the log is complete"), "{md}");
        let p = log.header.paper.0;
        let x = row(&md, "x");
        assert_eq!(x.len(), 6, "{x:?}");
        for (got, want) in x.iter().zip([
            m.whole.x.mean_abs,
            m.whole.x.peak_abs,
            m.settled.x.mean_abs,
            m.settled.x.peak_abs,
            p[0],
            p[1],
        ]) {
            close(*got, want * 1e3);
        }
        let y = row(&md, "y");
        assert_eq!(y.len(), 4, "{y:?}");
        for (got, want) in y.iter().zip([
            m.whole.y.mean_abs,
            m.whole.y.peak_abs,
            m.settled.y.mean_abs,
            m.settled.y.peak_abs,
        ]) {
            close(*got, want * 1e3);
        }
        let z = row(&md, "z");
        assert_eq!(z.len(), 6, "{z:?}");
        for (got, want) in z.iter().zip([
            m.whole.z.mean_abs,
            m.whole.z.peak_abs,
            m.settled.z.mean_abs,
            m.settled.z.peak_abs,
            p[2],
            p[3],
        ]) {
            close(*got, want * 1e3);
        }
        close(
            row(&md, "max commanded pressure (kPa)")[0],
            m.max_pressure_pa / 1e3,
        );
        close(
            row(&md, "saturated ticks (%)")[0],
            m.saturated_fraction * 100.0,
        );
        close(
            row(&md, "chatter: RMS tick-to-tick command change (kPa)")[0],
            m.chatter_rms_pa / 1e3,
        );
        close(
            row(&md, "peak contact force (N)")[0],
            m.peak_contact_force_n,
        );
        for f in PLOTS {
            assert!(md.contains(&format!("]({f})")), "no link to {f}");
        }
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn relative_errors_are_those_of_sim() {
        let log = parse_log(tiny_log_bytes()).expect("log");
        let ticks: Vec<TickRecord> = log.ticks().cloned().collect();
        let m = metrics(&ticks, log.header.settled_window_s);
        let md = markdown(Path::new("tiny.log"), &log, &m, &ticks, style(false));
        let rel: Vec<&str> = md
            .lines()
            .skip_while(|l| !l.starts_with("| axis | relative"))
            .skip(2)
            .take(3)
            .collect();
        assert_eq!(rel.len(), 3, "{md}");
        for (a, line) in rel.iter().enumerate() {
            let nums: Vec<f64> = line
                .split('|')
                .filter_map(|f| f.trim().parse::<f64>().ok())
                .collect();
            close(nums[0], m.relative[a][0] * 100.0);
            close(nums[1], m.relative[a][1] * 100.0);
        }
    }

    #[test]
    fn truncated_log_is_reported_as_cut_and_still_reported() {
        let bytes = tiny_log_bytes();
        let log = parse_log(&bytes[..bytes.len() * 2 / 3 + 5]).expect("cut log");
        assert!(log.tail_cut);
        let summary = read_summary(Path::new("cut.log"), &log);
        assert!(summary.contains("tail was cut"), "{summary}");
        let dir = out_dir("cut");
        let written = write_report(Path::new("cut.log"), &log, &dir, style(true)).expect("report");
        check_pngs(&dir);
        let md = std::fs::read_to_string(dir.join("report.md")).expect("report.md");
        assert!(md.contains("the tail was cut"), "{md}");
        let ticks: Vec<TickRecord> = log.ticks().cloned().collect();
        assert_eq!(
            written.metrics,
            metrics(&ticks, log.header.settled_window_s)
        );
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn plots_are_drawn_without_a_font() {
        let log = parse_log(tiny_log_bytes()).expect("log");
        let dir = out_dir("nofont");
        write_report(Path::new("tiny.log"), &log, &dir, style(false)).expect("report");
        check_pngs(&dir);
        let md = std::fs::read_to_string(dir.join("report.md")).expect("report.md");
        assert!(md.contains("without text"));
        let _ = std::fs::remove_dir_all(&dir);
    }

    /// Obstacles of every kind are drawn (the tiny run has none, so they are added to its
    /// header here).
    #[test]
    fn obstacles_of_every_kind_are_drawn() {
        use nalgebra::Vector3;
        let mut log = parse_log(tiny_log_bytes()).expect("log");
        log.header.obstacles = vec![
            Obstacle::Capsule {
                a: Vector3::new(-0.2, -0.3, 0.4),
                b: Vector3::new(-0.2, 0.3, 0.4),
                radius: 0.02,
            },
            Obstacle::Capsule {
                a: Vector3::new(0.15, -0.3, 0.2),
                b: Vector3::new(0.25, 0.3, 0.25),
                radius: 0.03,
            },
            Obstacle::Sphere {
                centre: Vector3::new(0.25, 0.0, 0.3),
                radius: 0.04,
            },
            Obstacle::HalfSpace {
                point: Vector3::new(0.0, 0.0, 0.6),
                normal: Vector3::new(0.2, 0.0, -1.0),
            },
            Obstacle::HalfSpace {
                point: Vector3::new(0.0, 0.2, 0.0),
                normal: Vector3::new(0.0, 1.0, 0.0),
            },
        ];
        let dir = std::env::var_os("SOFTARM_REPORT_KEEP")
            .map_or_else(|| out_dir("obstacles"), PathBuf::from);
        write_report(Path::new("tiny.log"), &log, &dir, style(true)).expect("report");
        check_pngs(&dir);
        if std::env::var_os("SOFTARM_REPORT_KEEP").is_none() {
            let _ = std::fs::remove_dir_all(&dir);
        }
    }

    /// A log with absurd numbers is still drawn, without a panic.
    #[test]
    fn damaged_values_are_drawn_without_panic() {
        let mut log = parse_log(tiny_log_bytes()).expect("log");
        let n = log.records.len();
        for (k, r) in log.records.iter_mut().enumerate() {
            if let softarm::record::Record::Tick(t) = r {
                match k % 4 {
                    0 => t.tip_m[0] = f64::NAN,
                    1 => t.q_plant[4] = f64::INFINITY,
                    2 => t.desired_m[2] = 1e308,
                    _ => t.q_plant[0] = 0.0,
                }
                if k + 1 == n {
                    t.t_s = 1e300;
                }
            }
        }
        let dir = out_dir("damaged");
        write_report(Path::new("x.log"), &log, &dir, style(true)).expect("report");
        check_pngs(&dir);
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn header_only_log_is_an_error() {
        let mut log = parse_log(tiny_log_bytes()).expect("log");
        log.records.clear();
        let err = write_report(Path::new("x.log"), &log, &out_dir("empty"), style(false))
            .expect_err("empty");
        assert!(err.to_string().contains("no tick records"), "{err}");
    }

    #[test]
    fn bad_shape_interval_is_an_error() {
        let log = parse_log(tiny_log_bytes()).expect("log");
        for every in [0.0, -1.0, f64::NAN, 1e-5] {
            let s = PlotStyle {
                painter: None,
                shape_every_s: every,
                arm_radius_m: None,
            };
            assert!(write_report(Path::new("x.log"), &log, &out_dir("every"), s).is_err());
        }
    }

    #[test]
    fn shapes_are_taken_at_regular_times_and_at_the_end() {
        let log = parse_log(tiny_log_bytes()).expect("log");
        let ticks: Vec<TickRecord> = log.ticks().cloned().collect();
        let idx = shape_ticks(&ticks, 0.25);
        let times: Vec<f64> = idx.iter().map(|&i| ticks[i].t_s).collect();
        assert_eq!(times.len(), 5, "{times:?}");
        for (k, t) in times.iter().enumerate() {
            assert!((t - 0.25 * k as f64).abs() < 2e-3, "{times:?}");
        }
    }

    #[test]
    fn tick_labels_have_the_decimals_the_span_needs() {
        assert_eq!(label(-0.0, 2), "0.00");
        assert_eq!(label(-0.25, 2), "-0.25");
        assert_eq!(tick_decimals(-0.004, 0.084), 2);
        assert_eq!(tick_decimals(0.0, 4.0), 1);
        assert_eq!(tick_decimals(-6.6, 4.8), 0);
        assert_eq!(tick_decimals(-0.005, 0.005), 3);
    }

    #[test]
    fn obstacle_outlines() {
        use nalgebra::Vector3;
        // A capsule along y is a circle in xoz.
        let cap = Obstacle::Capsule {
            a: Vector3::new(-0.16, -0.3, 0.4),
            b: Vector3::new(-0.16, 0.3, 0.4),
            radius: 0.02,
        };
        let s = obstacle_shape(&cap, (-1.0, 1.0, 0.0, 1.0)).expect("shape");
        for p in &s.outline {
            assert!(((p.0 + 0.16).hypot(p.1 - 0.4) - 0.02).abs() < 1e-12);
        }
        // A floor at z = 0.6 (solid below): the view's part below the line.
        let floor = Obstacle::HalfSpace {
            point: Vector3::new(0.0, 0.0, 0.6),
            normal: Vector3::new(0.0, 0.0, -1.0),
        };
        let s = obstacle_shape(&floor, (-1.0, 1.0, 0.0, 1.0)).expect("shape");
        assert!(s.outline.iter().all(|p| p.1 >= 0.6 - 1e-12));
        assert_eq!(s.outline.len(), 4);
        let [a, b] = s.boundary.expect("boundary");
        assert!((a.1 - 0.6).abs() < 1e-12 && (b.1 - 0.6).abs() < 1e-12);
        assert!((a.0 - b.0).abs() > 1.99);
        // A plane parallel to xoz has no section to draw.
        let wall = Obstacle::HalfSpace {
            point: Vector3::new(0.0, 0.2, 0.0),
            normal: Vector3::new(0.0, 1.0, 0.0),
        };
        assert!(obstacle_shape(&wall, (-1.0, 1.0, 0.0, 1.0)).is_none());
    }
}
