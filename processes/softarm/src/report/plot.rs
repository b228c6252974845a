//! The plot helpers of `softarm report`: the embedded fonts, one figure written as PNG and SVG,
//! colours, axis ranges, and the time-series panel every figure but the shape is made of.
//!
//! Everything is drawn with plotters' own backends and elements: `BitMapBackend` (PNG) and
//! `SVGBackend`; text through plotters' `ab_glyph` feature with a font compiled into the binary
//! ([`register_fonts`]), so a PNG has its text on a machine with no font installed, and the SVG
//! holds its text as `<text>` elements.

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use anyhow::anyhow;
use plotters::coord::Shift;
use plotters::coord::types::RangedCoordf64;
use plotters::element::DashedPathElement;
use plotters::prelude::*;

/// A chart of two f64 axes.
pub type Chart<'a, DB> = ChartContext<'a, DB, Cartesian2d<RangedCoordf64, RangedCoordf64>>;

/// The result of drawing: plotters' errors of either backend, boxed.
pub type DrawResult = Result<(), Box<dyn std::error::Error>>;

/// The font family of all text (Ubuntu Light, embedded).
pub const SANS: &str = "sans-serif";

/// Text sizes, pixels.
pub const TITLE_PX: u32 = 22;
/// Axis names.
pub const DESC_PX: u32 = 18;
/// Legend entries and annotations.
pub const LEGEND_PX: u32 = 16;
/// Tick labels.
pub const TICK_PX: u32 = 14;

/// Registers the embedded font with plotters as [`SANS`], once per process: Ubuntu Light as
/// egui's `epaint_default_fonts` crate ships it (Ubuntu Font Licence 1.0). No font is looked
/// for on the machine. (plotters' ab_glyph text places each glyph at its pen position without
/// its left side bearing, which a proportional font's small bearings hide and a monospaced
/// font's wide ones do not.)
pub fn register_fonts() -> anyhow::Result<()> {
    static REGISTERED: OnceLock<Result<(), String>> = OnceLock::new();
    REGISTERED
        .get_or_init(|| {
            let bytes = epaint_default_fonts::UBUNTU_LIGHT;
            plotters::style::register_font(SANS, FontStyle::Normal, bytes)
                .map_err(|_| "the embedded font does not load".to_string())
        })
        .clone()
        .map_err(|e| anyhow!(e))
}

/// A figure that can be drawn on any plotters backend.
pub trait Figure {
    /// The figure's size, pixels.
    fn size(&self) -> (u32, u32);
    /// Draws the figure on `root` (already filled white).
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> DrawResult
    where
        DB::ErrorType: 'static;
}

/// Writes `figure` as `{stem}.png` and `{stem}.svg` in `dir`; returns both paths.
pub fn write_figure(figure: &impl Figure, dir: &Path, stem: &str) -> anyhow::Result<[PathBuf; 2]> {
    let png = dir.join(format!("{stem}.png"));
    let svg = dir.join(format!("{stem}.svg"));
    let failed = |path: &Path| {
        let path = path.display().to_string();
        move |e: Box<dyn std::error::Error>| anyhow!("drawing {path}: {e}")
    };
    draw_on(
        BitMapBackend::new(&png, figure.size()).into_drawing_area(),
        figure,
    )
    .map_err(failed(&png))?;
    draw_on(
        SVGBackend::new(&svg, figure.size()).into_drawing_area(),
        figure,
    )
    .map_err(failed(&svg))?;
    Ok([png, svg])
}

fn draw_on<DB: DrawingBackend>(root: DrawingArea<DB, Shift>, figure: &impl Figure) -> DrawResult
where
    DB::ErrorType: 'static,
{
    root.fill(&WHITE)?;
    figure.draw(&root)?;
    root.present()?;
    Ok(())
}

/// Line colours (matplotlib's first six).
pub const BLUE_: RGBColor = RGBColor(31, 119, 180);
/// Orange.
pub const ORANGE: RGBColor = RGBColor(255, 127, 14);
/// Green.
pub const GREEN_: RGBColor = RGBColor(44, 160, 44);
/// Red.
pub const RED_: RGBColor = RGBColor(214, 39, 40);
/// Purple.
pub const PURPLE: RGBColor = RGBColor(148, 103, 189);
/// Brown.
pub const BROWN: RGBColor = RGBColor(140, 86, 75);
/// Grey, for limits.
pub const GREY: RGBColor = RGBColor(110, 110, 110);
/// The colours of successive lines.
pub const PALETTE: [RGBColor; 6] = [BLUE_, ORANGE, GREEN_, RED_, PURPLE, BROWN];
/// The colours of the x, y, z axes.
pub const AXIS_COLORS: [RGBColor; 3] = [RED_, GREEN_, BLUE_];
/// The axes' names.
pub const AXES: [&str; 3] = ["x", "y", "z"];
/// The shade of the settled window.
pub const SHADE: RGBAColor = RGBAColor(0, 0, 0, 0.08);

/// Finite min and max of `values`, padded by 5 % (and to a span of at least `min_span`).
pub fn padded_range(values: impl Iterator<Item = f64>, min_span: f64) -> (f64, f64) {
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

/// Whether both coordinates are finite.
pub fn finite2(p: &(f64, f64)) -> bool {
    p.0.is_finite() && p.1.is_finite()
}

/// The decimals that the tick labels of an axis from `lo` to `hi` need: those of plotters' key
/// points there (its mesh's bold lines).
pub fn tick_decimals(lo: f64, hi: f64) -> usize {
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

/// A tick label with `decimals` decimals, never "-0.00".
pub fn tick_label(v: f64, decimals: usize) -> String {
    let s = format!("{v:.decimals$}");
    if s.trim_start_matches('-')
        .chars()
        .all(|c| c == '0' || c == '.')
    {
        s.trim_start_matches('-').to_string()
    } else {
        s
    }
}

/// At most about `2 * buckets` points of a time series, keeping each bucket's lowest and
/// highest point in their order: the drawn line keeps its envelope (chatter included) at a
/// fraction of the points (a 20 s run at 1 kHz has 20,000 per line).
pub fn decimate(points: &[(f64, f64)], buckets: usize) -> Vec<(f64, f64)> {
    let finite: Vec<(f64, f64)> = points.iter().copied().filter(finite2).collect();
    if finite.len() <= 2 * buckets.max(1) {
        return finite;
    }
    let per = finite.len().div_ceil(buckets.max(1));
    let mut out = Vec::with_capacity(2 * buckets + 1);
    for chunk in finite.chunks(per) {
        let lo = chunk
            .iter()
            .enumerate()
            .min_by(|a, b| a.1.1.total_cmp(&b.1.1));
        let hi = chunk
            .iter()
            .enumerate()
            .max_by(|a, b| a.1.1.total_cmp(&b.1.1));
        if let (Some((i, a)), Some((j, b))) = (lo, hi) {
            if i == j {
                out.push(*a);
            } else if i < j {
                out.extend([*a, *b]);
            } else {
                out.extend([*b, *a]);
            }
        }
    }
    out
}

/// How a series is drawn.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Stroke {
    /// A solid line of this width, pixels.
    Solid(u32),
    /// A dashed line of this width, pixels.
    Dashed(u32),
    /// A dot of this radius, pixels, at each point.
    Dots(u32),
}

/// One series of a panel.
#[derive(Debug, Clone)]
pub struct Series {
    /// Legend text.
    pub label: String,
    /// Colour.
    pub color: RGBColor,
    /// Line or dots.
    pub stroke: Stroke,
    /// (t, value) points.
    pub points: Vec<(f64, f64)>,
}

impl Series {
    /// A series of `stroke` and `color`.
    pub fn new(label: impl Into<String>, color: RGBColor, stroke: Stroke) -> Self {
        Self {
            label: label.into(),
            color,
            stroke,
            points: Vec::new(),
        }
    }

    /// The series with these points.
    pub fn with(mut self, points: impl IntoIterator<Item = (f64, f64)>) -> Self {
        self.points = points.into_iter().collect();
        self
    }
}

/// A horizontal line across a panel (a limit).
#[derive(Debug, Clone)]
pub struct Level {
    /// Legend text.
    pub label: String,
    /// Its value.
    pub value: f64,
}

/// The frame of one time-series panel.
#[derive(Debug, Clone)]
pub struct Panel<'a> {
    /// A caption above the plot.
    pub caption: Option<&'a str>,
    /// Time range, s.
    pub t: (f64, f64),
    /// Name of the y axis.
    pub y_desc: &'a str,
    /// A time window to shade and its legend text, s.
    pub shade: Option<((f64, f64), &'a str)>,
    /// Smallest span of the y axis.
    pub min_span: f64,
    /// Horizontal lines (grey, dashed), inside the y range.
    pub levels: &'a [Level],
    /// Whether to draw the legend.
    pub legend: bool,
}

/// Pixels left of a plot for the y tick labels and the y axis name.
pub const Y_LABEL_AREA: u32 = 90;
/// Pixels below a plot for the x tick labels and the x axis name.
pub const X_LABEL_AREA: u32 = 52;

/// The grid, frame, tick labels and axis names of `chart`; `y_sign` -1 labels the y axis with
/// the negated coordinate (z down on the shape plot).
pub fn draw_mesh<'a, DB: DrawingBackend + 'a>(
    chart: &mut Chart<'a, DB>,
    x_desc: &str,
    y_desc: &str,
    y_sign: f64,
) -> DrawResult
where
    DB::ErrorType: 'static,
{
    let (xr, yr) = (chart.x_range(), chart.y_range());
    let (xd, yd) = (
        tick_decimals(xr.start, xr.end),
        tick_decimals(yr.start, yr.end),
    );
    let xf = |v: &f64| tick_label(*v, xd);
    let yf = |v: &f64| tick_label(y_sign * *v, yd);
    chart
        .configure_mesh()
        .max_light_lines(4)
        .light_line_style(BLACK.mix(0.05))
        .bold_line_style(BLACK.mix(0.16))
        .axis_style(BLACK.mix(0.8))
        .label_style((SANS, TICK_PX).into_font().color(&BLACK))
        .axis_desc_style((SANS, DESC_PX).into_font().color(&BLACK))
        .x_desc(x_desc)
        .y_desc(y_desc)
        .x_label_formatter(&xf)
        .y_label_formatter(&yf)
        .draw()?;
    chart.plotting_area().draw(&Rectangle::new(
        [(xr.start, yr.start), (xr.end, yr.end)],
        BLACK.mix(0.8).stroke_width(1),
    ))?;
    Ok(())
}

/// The legend corner of a plot spanning `x` by `y` that covers the fewest of `points`; the
/// upper right on a tie.
pub fn legend_corner(points: &[(f64, f64)], x: (f64, f64), y: (f64, f64)) -> SeriesLabelPosition {
    let (w, h) = (0.4 * (x.1 - x.0), 0.4 * (y.1 - y.0));
    let corners = [
        (SeriesLabelPosition::UpperRight, x.1 - w, y.1 - h),
        (SeriesLabelPosition::UpperLeft, x.0, y.1 - h),
        (SeriesLabelPosition::LowerRight, x.1 - w, y.0),
        (SeriesLabelPosition::LowerLeft, x.0, y.0),
    ];
    let stride = (points.len() / 4000).max(1);
    let covered = |c: &(SeriesLabelPosition, f64, f64)| {
        points
            .iter()
            .step_by(stride)
            .filter(|p| p.0 >= c.1 && p.0 <= c.1 + w && p.1 >= c.2 && p.1 <= c.2 + h)
            .count()
    };
    corners
        .iter()
        .min_by_key(|c| covered(c))
        .map_or(SeriesLabelPosition::UpperRight, |c| c.0.clone())
}

/// Draws the legend of the labelled series of `chart` at `corner`.
pub fn draw_legend<'a, DB: DrawingBackend + 'a>(
    chart: &mut Chart<'a, DB>,
    corner: SeriesLabelPosition,
) -> DrawResult
where
    DB::ErrorType: 'static,
{
    chart
        .configure_series_labels()
        .position(corner)
        .margin(12)
        .legend_area_size(30)
        .background_style(WHITE.mix(0.88))
        .border_style(BLACK.mix(0.45))
        .label_font((SANS, LEGEND_PX).into_font().color(&BLACK))
        .draw()?;
    Ok(())
}

/// The legend sample of a stroke: a short line (dashed: three dashes) or a dot.
pub fn legend_mark<DB: DrawingBackend>(
    color: RGBColor,
    stroke: Stroke,
) -> impl Fn((i32, i32)) -> DynElement<'static, DB, (i32, i32)> {
    move |(x, y)| match stroke {
        Stroke::Solid(w) => {
            PathElement::new(vec![(x, y), (x + 24, y)], color.stroke_width(w)).into_dyn()
        }
        Stroke::Dashed(w) => {
            DashedPathElement::new(vec![(x, y), (x + 24, y)], 6, 3, color.stroke_width(w))
                .into_dyn()
        }
        Stroke::Dots(r) => Circle::new((x + 12, y), r + 1, color.filled()).into_dyn(),
    }
}

/// The legend sample of a filled patch.
pub fn patch_mark<DB: DrawingBackend>(
    color: RGBAColor,
) -> impl Fn((i32, i32)) -> DynElement<'static, DB, (i32, i32)> {
    move |(x, y)| Rectangle::new([(x, y - 7), (x + 24, y + 7)], color.filled()).into_dyn()
}

/// Draws `series` on `chart` with their legend entries.
pub fn draw_series<'a, DB: DrawingBackend + 'a>(
    chart: &mut Chart<'a, DB>,
    series: &[Series],
) -> DrawResult
where
    DB::ErrorType: 'static,
{
    for s in series {
        let style = ShapeStyle::from(&s.color);
        let anno = match s.stroke {
            Stroke::Solid(w) => chart.draw_series(LineSeries::new(
                decimate(&s.points, 1500),
                style.stroke_width(w),
            ))?,
            Stroke::Dashed(w) => chart.draw_series(DashedLineSeries::new(
                decimate(&s.points, 1500),
                9,
                6,
                style.stroke_width(w),
            ))?,
            Stroke::Dots(r) => chart.draw_series(
                s.points
                    .iter()
                    .filter(|p| finite2(p))
                    .map(|p| Circle::new(*p, r, style.filled())),
            )?,
        };
        anno.label(s.label.clone())
            .legend(legend_mark(s.color, s.stroke));
    }
    Ok(())
}

/// One time-series panel on `area`: `series` over `panel.t`, with its levels, shade and
/// legend.
pub fn time_panel<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    panel: &Panel,
    series: &[Series],
) -> DrawResult
where
    DB::ErrorType: 'static,
{
    let (t0, t1) = panel.t;
    let values = series
        .iter()
        .flat_map(|s| s.points.iter().map(|p| p.1))
        .chain(panel.levels.iter().map(|l| l.value));
    let (y0, y1) = padded_range(values, panel.min_span);
    let mut builder = ChartBuilder::on(area);
    builder
        .margin(10)
        .margin_right(24)
        .x_label_area_size(X_LABEL_AREA)
        .y_label_area_size(Y_LABEL_AREA);
    if let Some(c) = panel.caption {
        builder.caption(c, (SANS, DESC_PX).into_font().color(&BLACK));
    }
    let mut chart = builder.build_cartesian_2d(t0..t1, y0..y1)?;
    if let Some(((a, b), label)) = panel.shade {
        let (a, b) = (a.max(t0), b.min(t1));
        if a < b {
            chart
                .draw_series(std::iter::once(Rectangle::new(
                    [(a, y0), (b, y1)],
                    SHADE.filled(),
                )))?
                .label(label)
                .legend(patch_mark(SHADE));
        }
    }
    draw_mesh(&mut chart, "t, s", panel.y_desc, 1.0)?;
    for (k, level) in panel.levels.iter().enumerate() {
        let line = DashedLineSeries::new(
            [(t0, level.value), (t1, level.value)],
            4,
            4,
            GREY.stroke_width(2),
        );
        let anno = chart.draw_series(line)?;
        // One legend entry for all the levels.
        if k == 0 {
            anno.label(level.label.clone())
                .legend(legend_mark(GREY, Stroke::Dashed(2)));
        }
    }
    draw_series(&mut chart, series)?;
    if panel.legend {
        let points: Vec<(f64, f64)> = series
            .iter()
            .flat_map(|s| s.points.iter().copied())
            .collect();
        draw_legend(&mut chart, legend_corner(&points, (t0, t1), (y0, y1)))?;
    }
    Ok(())
}

/// A title strip of `height` pixels at the top of `root`; returns the area below it.
pub fn titled<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    text: &str,
    height: u32,
) -> Result<DrawingArea<DB, Shift>, Box<dyn std::error::Error>>
where
    DB::ErrorType: 'static,
{
    let (top, rest) = root.split_vertically(height);
    top.draw(&Text::new(
        text.to_string(),
        (16, 10),
        (SANS, TITLE_PX).into_font().color(&BLACK),
    ))?;
    Ok(rest)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tick_labels_have_the_decimals_the_span_needs() {
        assert_eq!(tick_label(-0.0, 2), "0.00");
        assert_eq!(tick_label(-0.25, 2), "-0.25");
        assert_eq!(tick_decimals(-0.004, 0.084), 2);
        assert_eq!(tick_decimals(0.0, 4.0), 1);
        assert_eq!(tick_decimals(-6.6, 4.8), 0);
        assert_eq!(tick_decimals(-0.005, 0.005), 3);
    }

    /// Decimation keeps every bucket's extremes in order: a spike survives, the time order
    /// holds, and the count is bounded.
    #[test]
    fn decimation_keeps_the_envelope_in_time_order() {
        let mut pts: Vec<(f64, f64)> = (0..20_000).map(|k| (k as f64 * 1e-3, 0.0)).collect();
        pts[12_345].1 = 5.0;
        pts[777].1 = -3.0;
        pts[100].1 = f64::NAN;
        let d = decimate(&pts, 500);
        assert!(d.len() <= 1001, "{}", d.len());
        assert!(d.windows(2).all(|w| w[0].0 < w[1].0));
        assert!(d.contains(&(12.345, 5.0)) && d.contains(&(0.777, -3.0)));
        assert!(d.iter().all(finite2));
        // Short series are kept whole, less their non-finite points.
        assert_eq!(decimate(&pts[95..105], 500).len(), 9);
    }

    #[test]
    fn the_legend_goes_to_the_emptiest_corner() {
        // A line rising from lower left to upper right leaves the other two corners free.
        let pts: Vec<(f64, f64)> = (0..=100).map(|k| (k as f64, k as f64)).collect();
        let c = legend_corner(&pts, (0.0, 100.0), (0.0, 100.0));
        assert!(matches!(
            c,
            SeriesLabelPosition::UpperLeft | SeriesLabelPosition::LowerRight
        ));
        // A line along the top: a lower corner.
        let pts: Vec<(f64, f64)> = (0..=100).map(|k| (k as f64, 95.0)).collect();
        let c = legend_corner(&pts, (0.0, 100.0), (0.0, 100.0));
        assert_eq!(c, SeriesLabelPosition::LowerRight);
    }
}
