//! `shape.png` and `shape.svg`: the arm's backbone in the xoz plane at regular times, light
//! (early) to dark (late), each shape's time beside its tip; the obstacles; the desired and
//! actual tip paths; metres, equal scales, z pointing down as in the paper (the mount at the
//! top).

use nalgebra::DVector;
use plotters::coord::Shift;
use plotters::prelude::*;
use softarm::model::kinematics::{BackbonePoint, backbone_position};
use softarm::model::obstacle::Obstacle;
use softarm::sim::TickRecord;

use super::plot::{
    BLUE_, Chart, DrawResult, Figure, LEGEND_PX, ORANGE, RED_, SANS, Stroke, X_LABEL_AREA,
    Y_LABEL_AREA, draw_legend, draw_mesh, finite2, legend_mark, padded_range, patch_mark, titled,
};

/// Most arm shapes drawn.
pub const MAX_SHAPES: usize = 200;
/// Backbone points drawn per segment.
const PER_SEGMENT: usize = 12;
/// Plot width, pixels; the height follows from equal scales, within [`PLOT_H`].
const PLOT_W: u32 = 820;
/// Smallest and largest plot height, pixels.
const PLOT_H: (f64, f64) = (380.0, 1000.0);
/// Margins around the plot (left, right, top with the title, bottom), pixels.
const MARGIN: (u32, u32, u32, u32) = (15, 24, 56, 10);
/// Tips closer than this on the plot share one time label, pixels.
const LABEL_GAP_PX: i32 = 26;

/// The view of the plot in the xoz plane, m: x from `x.0` to `x.1`, z from `z.0` to `z.1`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct View {
    /// x range, m.
    pub x: (f64, f64),
    /// z range, m.
    pub z: (f64, f64),
}

/// Consecutive shapes whose tips lie close on the plot.
struct TipGroup {
    /// The first tip, chart coordinates.
    at: (f64, f64),
    /// The first tip, pixels.
    px: (i32, i32),
    /// Times of the first and the last shape, s.
    from_s: f64,
    to_s: f64,
}

/// A time label of the shape plot.
struct TimeLabel {
    /// The tip labelled, chart coordinates.
    at: (f64, f64),
    /// The text's top left from the tip, pixels.
    offset: (i32, i32),
    text: String,
}

/// The shape figure of a run.
pub struct ShapeFigure<'a> {
    /// Arm shapes: time, s, and backbone points (x, z), m.
    shapes: Vec<(f64, Vec<(f64, f64)>)>,
    /// Desired tip path (x, z), m.
    desired: Vec<(f64, f64)>,
    /// Actual tip path (x, z), m.
    tip: Vec<(f64, f64)>,
    obstacles: &'a [Obstacle],
    /// The arm's radius r_s, m, drawn around the last shape when there are obstacles.
    arm_radius_m: Option<f64>,
    shape_every_s: f64,
    title: String,
    view: View,
    plot_h: u32,
}

/// The ticks at which the arm is drawn: every `every` s from the first, and the last.
pub fn shape_ticks(ticks: &[TickRecord], every: f64) -> Vec<usize> {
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
            if !next.is_finite() || idx.len() > MAX_SHAPES {
                break;
            }
        }
    }
    if idx.last() != Some(&(ticks.len() - 1)) {
        idx.push(ticks.len() - 1);
    }
    idx
}

/// Backbone points (x, z) of configuration `q`, `per_segment` points per segment after the
/// mount.
fn backbone_xz(q: &[f64], per_segment: usize) -> Vec<(f64, f64)> {
    let qv = DVector::from_column_slice(q);
    let mut pts = vec![(0.0, 0.0)];
    for segment in 0..q.len() / 3 {
        for k in 1..=per_segment {
            let fraction = k as f64 / per_segment as f64;
            let p = backbone_position(&qv, BackbonePoint { segment, fraction });
            pts.push((p.x, p.z));
        }
    }
    pts
}

/// The bounds (x0, x1, z0, z1) of a bounded obstacle, m (None for a half-space).
fn obstacle_bounds(ob: &Obstacle) -> Option<(f64, f64, f64, f64)> {
    let b = match ob {
        Obstacle::Sphere { centre, radius } => (
            centre.x - radius,
            centre.x + radius,
            centre.z - radius,
            centre.z + radius,
        ),
        Obstacle::Capsule { a, b, radius } => (
            a.x.min(b.x) - radius,
            a.x.max(b.x) + radius,
            a.z.min(b.z) - radius,
            a.z.max(b.z) + radius,
        ),
        Obstacle::HalfSpace { .. } => return None,
    };
    [b.0, b.1, b.2, b.3]
        .iter()
        .all(|v| v.is_finite())
        .then_some(b)
}

/// The view that holds `points` and the mount, with room below for the time labels, widened
/// to the bounded obstacles within 0.25 m of it.
fn view_of(points: &[(f64, f64)], obstacles: &[Obstacle]) -> View {
    let all = || points.iter().copied().chain(std::iter::once((0.0, 0.0)));
    let (mut x0, mut x1) = padded_range(all().map(|p| p.0), 0.1);
    let (mut z0, mut z1) = padded_range(all().map(|p| p.1), 0.1);
    z1 += 0.06 * (z1 - z0);
    let near = 0.25;
    for (bx0, bx1, bz0, bz1) in obstacles.iter().filter_map(obstacle_bounds) {
        let (nx0, nx1, nz0, nz1) = (x0 - near, x1 + near, z0 - near, z1 + near);
        if bx1 > nx0 && bx0 < nx1 && bz1 > nz0 && bz0 < nz1 {
            x0 = x0.min(bx0.max(nx0) - 0.02);
            x1 = x1.max(bx1.min(nx1) + 0.02);
            z0 = z0.min(bz0.max(nz0) - 0.02);
            z1 = z1.max(bz1.min(nz1) + 0.02);
        }
    }
    View {
        x: (x0, x1),
        z: (z0, z1),
    }
}

/// Equal scales: the plot's height for [`PLOT_W`], within [`PLOT_H`]; the shorter span
/// widens to fill the plot. Returns the view and the height, pixels.
fn equal_scales(v: View) -> (View, u32) {
    let pw = f64::from(PLOT_W);
    let (mut x, mut z) = (v.x, v.z);
    let mut scale = pw / (x.1 - x.0);
    let mut ph = (z.1 - z.0) * scale;
    if ph > PLOT_H.1 {
        ph = PLOT_H.1;
        scale = ph / (z.1 - z.0);
        let mid = 0.5 * (x.0 + x.1);
        x = (mid - pw / scale / 2.0, mid + pw / scale / 2.0);
    } else if ph < PLOT_H.0 {
        ph = PLOT_H.0;
        let mid = 0.5 * (z.0 + z.1);
        z = (mid - ph / scale / 2.0, mid + ph / scale / 2.0);
    }
    (View { x, z }, ph.round() as u32)
}

/// The outline, in xoz, of the points within `r` of the segment from `p` to `q` (a circle if
/// they coincide): a sphere's or a capsule's silhouette along y.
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

/// Whether the half-space with outward normal `normal` has a section at y = 0 to draw (its
/// boundary is not parallel to the xoz plane).
pub fn has_section(normal: &nalgebra::Vector3<f64>) -> bool {
    let len = normal.x.hypot(normal.z);
    len.is_finite() && len > 1e-9 * normal.norm()
}

/// Samples across a view's width of a half-space's boundary line.
const BOUNDARY_SAMPLES: usize = 400;

/// The section at y = 0 of the half-space `n . p <= c` over the view `v`: for `n_z != 0` the
/// boundary z(x) sampled across the view and the z edge the solid lies toward; else (a
/// boundary at constant x) None.
fn half_space_boundary(n: (f64, f64), c: f64, v: View) -> Option<(Vec<(f64, f64)>, f64)> {
    if n.1 == 0.0 {
        return None;
    }
    let line = (0..=BOUNDARY_SAMPLES)
        .map(|k| {
            let x = v.x.0 + (v.x.1 - v.x.0) * k as f64 / BOUNDARY_SAMPLES as f64;
            (x, (c - n.0 * x) / n.1)
        })
        .collect();
    // Solid where n_z z <= c - n_x x: toward small z if n_z > 0.
    Some((line, if n.1 > 0.0 { v.z.0 } else { v.z.1 }))
}

/// Chart coordinates of (x, z): (x, -z), so that z grows downward.
fn flip(p: &(f64, f64)) -> (f64, f64) {
    (p.0, -p.1)
}

const OBSTACLE_FILL: RGBAColor = RGBAColor(110, 110, 110, 0.35);
const OBSTACLE_EDGE: RGBColor = RGBColor(70, 70, 70);

/// Draws one obstacle; returns whether anything was drawn.
fn draw_obstacle<'a, DB: DrawingBackend + 'a>(
    chart: &mut Chart<'a, DB>,
    ob: &Obstacle,
    v: View,
) -> Result<bool, Box<dyn std::error::Error>>
where
    DB::ErrorType: 'static,
{
    let outline = match ob {
        Obstacle::Sphere { centre, radius } => {
            stadium((centre.x, centre.z), (centre.x, centre.z), *radius)
        }
        Obstacle::Capsule { a, b, radius } => stadium((a.x, a.z), (b.x, b.z), *radius),
        Obstacle::HalfSpace { point, normal } => {
            return draw_half_space(chart, point, normal, v);
        }
    };
    if outline.len() < 3 || !outline.iter().all(finite2) {
        return Ok(false);
    }
    let pts: Vec<(f64, f64)> = outline.iter().map(flip).collect();
    chart.draw_series(std::iter::once(Polygon::new(
        pts.clone(),
        OBSTACLE_FILL.filled(),
    )))?;
    let mut closed = pts.clone();
    closed.push(pts[0]);
    chart.draw_series(LineSeries::new(closed, OBSTACLE_EDGE.stroke_width(2)))?;
    Ok(true)
}

/// Draws a half-space's section at y = 0: the solid side shaded, the boundary line.
fn draw_half_space<'a, DB: DrawingBackend + 'a>(
    chart: &mut Chart<'a, DB>,
    point: &nalgebra::Vector3<f64>,
    normal: &nalgebra::Vector3<f64>,
    v: View,
) -> Result<bool, Box<dyn std::error::Error>>
where
    DB::ErrorType: 'static,
{
    if !has_section(normal) {
        return Ok(false);
    }
    let (n, c) = ((normal.x, normal.z), normal.dot(point));
    if !c.is_finite() {
        return Ok(false);
    }
    match half_space_boundary(n, c, v) {
        Some((line, edge)) => {
            // plotters keeps every point inside the plot, so the area between the sampled
            // boundary and the view's edge is the solid's part in view.
            let area: Vec<(f64, f64)> = line.iter().map(flip).collect();
            chart.draw_series(AreaSeries::new(area, -edge, OBSTACLE_FILL))?;
            let inside: Vec<(f64, f64)> = line
                .iter()
                .filter(|p| p.1 >= v.z.0 && p.1 <= v.z.1)
                .map(flip)
                .collect();
            chart.draw_series(LineSeries::new(inside, OBSTACLE_EDGE.stroke_width(3)))?;
        }
        None => {
            // A boundary at x = c / n_x, the solid toward small x if n_x > 0.
            let xb = c / n.0;
            let (a, b) = if n.0 > 0.0 { (v.x.0, xb) } else { (xb, v.x.1) };
            chart.draw_series(std::iter::once(Rectangle::new(
                [(a, -v.z.1), (b, -v.z.0)],
                OBSTACLE_FILL.filled(),
            )))?;
            chart.draw_series(LineSeries::new(
                [(xb, -v.z.1), (xb, -v.z.0)],
                OBSTACLE_EDGE.stroke_width(3),
            ))?;
        }
    }
    Ok(true)
}

/// The colour of shape `k` of `n`: light blue (early) to dark blue (late).
fn shape_color(k: usize, n: usize) -> RGBColor {
    let s = k as f64 / (n.max(2) - 1) as f64;
    let mix = |a: u8, b: u8| (f64::from(a) + s * (f64::from(b) - f64::from(a))).round() as u8;
    RGBColor(mix(175, 10), mix(195, 40), mix(230, 120))
}

/// A time in s as a label ("2", "0.25").
fn secs(t: f64) -> String {
    let s = format!("{t:.2}");
    s.trim_end_matches('0').trim_end_matches('.').to_string()
}

impl<'a> ShapeFigure<'a> {
    /// The figure of `ticks`, with an arm shape every `shape_every_s` s.
    pub fn new(
        ticks: &[TickRecord],
        obstacles: &'a [Obstacle],
        arm_radius_m: Option<f64>,
        shape_every_s: f64,
        head: &str,
    ) -> Self {
        let shapes: Vec<(f64, Vec<(f64, f64)>)> = shape_ticks(ticks, shape_every_s)
            .iter()
            .map(|&i| (ticks[i].t_s, backbone_xz(&ticks[i].q_plant, PER_SEGMENT)))
            .collect();
        let path = |f: fn(&TickRecord) -> [f64; 3]| -> Vec<(f64, f64)> {
            let stride = (ticks.len() / 3000).max(1);
            ticks
                .iter()
                .step_by(stride)
                .chain(ticks.last())
                .map(|k| (f(k)[0], f(k)[2]))
                .filter(finite2)
                .collect()
        };
        let desired = path(|k| k.desired_m);
        let tip = path(|k| k.tip_m);
        let pts: Vec<(f64, f64)> = shapes
            .iter()
            .flat_map(|s| s.1.iter().copied())
            .chain(desired.iter().copied())
            .chain(tip.iter().copied())
            .filter(finite2)
            .collect();
        let (view, plot_h) = equal_scales(view_of(&pts, obstacles));
        Self {
            shapes,
            desired,
            tip,
            obstacles,
            arm_radius_m: arm_radius_m.filter(|r| r.is_finite() && *r > 0.0),
            shape_every_s,
            title: format!("Arm shape in the xoz plane, z down ({head})"),
            view,
            plot_h,
        }
    }

    /// Draws the obstacles and, with any, the arm's body at the end.
    fn draw_surroundings<'c, DB: DrawingBackend + 'c>(
        &self,
        chart: &mut Chart<'c, DB>,
    ) -> DrawResult
    where
        DB::ErrorType: 'static,
    {
        let mut drawn = false;
        for ob in self.obstacles {
            drawn |= draw_obstacle(chart, ob, self.view)?;
        }
        if drawn {
            // One legend entry for the obstacles.
            chart
                .draw_series(std::iter::empty::<Circle<(f64, f64), u32>>())?
                .label("obstacle")
                .legend(patch_mark(OBSTACLE_FILL));
        }
        let body_radius = self.arm_radius_m.filter(|_| !self.obstacles.is_empty());
        if let (Some(r), Some((t_end, last))) = (body_radius, self.shapes.last()) {
            let body: Vec<(f64, f64)> = band(last, r).iter().map(flip).collect();
            if body.len() >= 3 && body.iter().all(finite2) {
                let fill = RGBColor(10, 40, 120).mix(0.12);
                chart
                    .draw_series(std::iter::once(Polygon::new(body, fill.filled())))?
                    .label(format!("arm body at t = {} s (r_s = {r} m)", secs(*t_end)))
                    .legend(patch_mark(fill));
            }
        }
        // The mount.
        chart.draw_series(LineSeries::new(
            [(-0.04, 0.0), (0.04, 0.0)],
            BLACK.stroke_width(5),
        ))?;
        Ok(())
    }

    /// Draws the arm shapes, light to dark, with the segment ends marked.
    fn draw_shapes<'c, DB: DrawingBackend + 'c>(&self, chart: &mut Chart<'c, DB>) -> DrawResult
    where
        DB::ErrorType: 'static,
    {
        let n = self.shapes.len();
        for (k, (_, pts)) in self.shapes.iter().enumerate() {
            let color = shape_color(k, n);
            let pts: Vec<(f64, f64)> = pts.iter().filter(|p| finite2(p)).map(flip).collect();
            let anno = chart.draw_series(LineSeries::new(pts.clone(), color.stroke_width(3)))?;
            if k + 1 == n {
                anno.label(format!(
                    "arm every {} s, light to dark",
                    secs(self.shape_every_s)
                ))
                .legend(legend_mark(color, Stroke::Solid(3)));
            }
            chart.draw_series(
                pts.iter()
                    .skip(PER_SEGMENT)
                    .step_by(PER_SEGMENT)
                    .map(|p| Circle::new(*p, 3, color.filled())),
            )?;
        }
        Ok(())
    }

    /// The time labels of the shapes: one per group of consecutive shapes whose tips lie
    /// within [`LABEL_GAP_PX`] of the group's first ("1.5-4 s"), below and right of the first
    /// tip, moved down a line at a time (up to four) off the labels placed before it. Each is
    /// the tip (chart coordinates), the offset from it (pixels) and the text.
    fn time_labels<'c, DB: DrawingBackend + 'c>(&self, chart: &Chart<'c, DB>) -> Vec<TimeLabel> {
        let mut groups: Vec<TipGroup> = Vec::new();
        for (t, pts) in &self.shapes {
            let Some(tip) = pts.last().filter(|p| finite2(p)).map(flip) else {
                continue;
            };
            let px = chart.backend_coord(&tip);
            match groups.last_mut() {
                Some(g)
                    if (g.px.0 - px.0).abs() < LABEL_GAP_PX
                        && (g.px.1 - px.1).abs() < LABEL_GAP_PX =>
                {
                    g.to_s = *t;
                }
                _ => groups.push(TipGroup {
                    at: tip,
                    px,
                    from_s: *t,
                    to_s: *t,
                }),
            }
        }
        // Label boxes placed so far (x0, y0, x1, y1), pixels; text about 7 px a character.
        let mut boxes: Vec<(i32, i32, i32, i32)> = Vec::new();
        let line = LEGEND_PX as i32 + 2;
        let mut out = Vec::new();
        for TipGroup {
            at,
            px,
            from_s: a,
            to_s: b,
        } in groups
        {
            let text = if a == b {
                format!("{} s", secs(a))
            } else {
                format!("{}-{} s", secs(a), secs(b))
            };
            let w = 7 * text.chars().count() as i32;
            let place = |dy: i32| (px.0 + 8, px.1 + dy, px.0 + 8 + w, px.1 + dy + line);
            let overlaps = |r: &(i32, i32, i32, i32)| {
                boxes
                    .iter()
                    .any(|o| r.0 < o.2 && o.0 < r.2 && r.1 < o.3 && o.1 < r.3)
            };
            let dy = (0..5)
                .map(|k| 14 + k * line)
                .find(|dy| !overlaps(&place(*dy)))
                .unwrap_or(14);
            boxes.push(place(dy));
            out.push(TimeLabel {
                at,
                offset: (8, dy),
                text,
            });
        }
        out
    }

    /// Draws the desired and actual tip paths and the shapes' times.
    fn draw_paths<'c, DB: DrawingBackend + 'c>(&self, chart: &mut Chart<'c, DB>) -> DrawResult
    where
        DB::ErrorType: 'static,
    {
        chart
            .draw_series(DashedLineSeries::new(
                self.desired.iter().map(flip).collect::<Vec<_>>(),
                9,
                6,
                RED_.stroke_width(2),
            ))?
            .label("desired tip path")
            .legend(legend_mark(RED_, Stroke::Dashed(2)));
        chart
            .draw_series(LineSeries::new(
                self.tip.iter().map(flip).collect::<Vec<_>>(),
                ORANGE.stroke_width(2),
            ))?
            .label("tip path")
            .legend(legend_mark(ORANGE, Stroke::Solid(2)));
        let font = (SANS, LEGEND_PX).into_font().color(&BLUE_.mix(1.0));
        for TimeLabel { at, offset, text } in self.time_labels(chart) {
            chart.draw_series(std::iter::once(
                EmptyElement::at(at) + Text::new(text, offset, font.clone()),
            ))?;
        }
        Ok(())
    }

    /// The points the legend should not cover (chart coordinates).
    fn drawn_points(&self) -> Vec<(f64, f64)> {
        self.shapes
            .iter()
            .flat_map(|s| s.1.iter())
            .chain(&self.desired)
            .chain(&self.tip)
            .map(flip)
            .collect()
    }
}

impl Figure for ShapeFigure<'_> {
    fn size(&self) -> (u32, u32) {
        let (l, r, t, b) = MARGIN;
        (
            l + Y_LABEL_AREA + PLOT_W + r,
            t + self.plot_h + X_LABEL_AREA + b,
        )
    }

    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> DrawResult
    where
        DB::ErrorType: 'static,
    {
        let (l, r, t, b) = MARGIN;
        let body = titled(root, &self.title, t)?;
        let View { x, z } = self.view;
        let mut chart = ChartBuilder::on(&body)
            .margin_left(l)
            .margin_right(r)
            .margin_bottom(b)
            .x_label_area_size(X_LABEL_AREA)
            .y_label_area_size(Y_LABEL_AREA)
            .build_cartesian_2d(x.0..x.1, -z.1..-z.0)?;
        draw_mesh(&mut chart, "x, m", "z, m (down)", -1.0)?;
        self.draw_surroundings(&mut chart)?;
        self.draw_shapes(&mut chart)?;
        self.draw_paths(&mut chart)?;
        let corner = super::plot::legend_corner(&self.drawn_points(), x, (-z.1, -z.0));
        draw_legend(&mut chart, corner)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector3;

    #[test]
    fn obstacle_silhouettes_and_sections() {
        // A capsule along y is a circle in xoz.
        let s = stadium((-0.16, 0.4), (-0.16, 0.4), 0.02);
        for p in &s {
            assert!(((p.0 + 0.16).hypot(p.1 - 0.4) - 0.02).abs() < 1e-12);
        }
        let v = View {
            x: (-1.0, 1.0),
            z: (0.0, 1.0),
        };
        // A floor at z = 0.6 (outward normal -z, solid below): its boundary is z = 0.6
        // across the view, the solid toward the view's large-z edge.
        let (line, edge) = half_space_boundary((0.0, -1.0), -0.6, v).expect("boundary");
        assert!(line.iter().all(|p| (p.1 - 0.6).abs() < 1e-12));
        assert!((line[0].0 + 1.0).abs() < 1e-12 && (line[BOUNDARY_SAMPLES].0 - 1.0).abs() < 1e-12);
        assert_eq!(edge, 1.0);
        // A wall at x = 0.3 has no z(x): drawn as a band of x.
        assert!(half_space_boundary((1.0, 0.0), 0.3, v).is_none());
        // A plane parallel to xoz has no section to draw.
        assert!(!has_section(&Vector3::new(0.0, 1.0, 0.0)));
        assert!(has_section(&Vector3::new(0.2, 0.0, -1.0)));
    }

    #[test]
    fn nearby_obstacles_widen_the_view_and_scales_are_equal() {
        let pts = [(0.0, 0.5), (0.1, 0.55)];
        let ball = Obstacle::Sphere {
            centre: Vector3::new(0.3, 0.0, 0.5),
            radius: 0.05,
        };
        let v = view_of(&pts, std::slice::from_ref(&ball));
        assert!(v.x.1 >= 0.35, "{v:?}");
        let far = Obstacle::Sphere {
            centre: Vector3::new(5.0, 0.0, 0.5),
            radius: 0.05,
        };
        assert!(view_of(&pts, &[far]).x.1 < 1.0);
        let (e, h) = equal_scales(v);
        let sx = f64::from(PLOT_W) / (e.x.1 - e.x.0);
        let sz = f64::from(h) / (e.z.1 - e.z.0);
        assert!((sx / sz - 1.0).abs() < 0.01, "{sx} vs {sz}");
    }

    #[test]
    fn times_are_labelled_compactly() {
        assert_eq!(secs(2.0), "2");
        assert_eq!(secs(0.25), "0.25");
        assert_eq!(secs(1.5), "1.5");
    }
}
