//! The time-series figures of `softarm report`: curvature, tip position (desired, true,
//! estimate, markers), tip error and chamber pressures.

use plotters::coord::Shift;
use plotters::prelude::*;
use softarm::model::kinematics::curvature;
use softarm::sim::TickRecord;

use super::pipeline::Marker;
use super::plot::{
    AXES, AXIS_COLORS, BLUE_, DrawResult, Figure, GREEN_, Level, ORANGE, PALETTE, Panel, RED_,
    Series, Stroke, time_panel, titled,
};

/// Height of a figure's title strip, pixels.
const TITLE_H: u32 = 44;
/// Width of a one-column figure, pixels.
const WIDTH: u32 = 1000;

/// The time range of the ticks (never empty).
pub fn time_range(ticks: &[TickRecord]) -> (f64, f64) {
    let t0 = ticks.first().map_or(0.0, |t| t.t_s);
    let t1 = ticks.last().map_or(1.0, |t| t.t_s);
    if t0.is_finite() && t1.is_finite() && t1 > t0 {
        (t0, t1)
    } else {
        let t0 = if t0.is_finite() { t0 } else { 0.0 };
        (t0, t0 + 1.0)
    }
}

/// A series of one value of each tick over time.
fn over_time(
    ticks: &[TickRecord],
    label: impl Into<String>,
    color: RGBColor,
    stroke: Stroke,
    value: impl Fn(&TickRecord) -> f64,
) -> Series {
    Series::new(label, color, stroke).with(ticks.iter().map(|k| (k.t_s, value(k))))
}

/// A panel over the run's time with the y axis `y_desc` and a legend.
fn panel<'a>(ticks: &[TickRecord], y_desc: &'a str, min_span: f64) -> Panel<'a> {
    Panel {
        caption: None,
        t: time_range(ticks),
        y_desc,
        shade: None,
        min_span,
        levels: &[],
        legend: true,
    }
}

/// `curvature`: kx and ky (eq. 27) of each plant segment over time.
pub struct CurvatureFigure<'a> {
    /// The run's ticks.
    pub ticks: &'a [TickRecord],
    /// Plant segments in the ticks.
    pub segments: usize,
    /// Scenario and sensing, for the title.
    pub head: &'a str,
}

impl Figure for CurvatureFigure<'_> {
    fn size(&self) -> (u32, u32) {
        (WIDTH, 780)
    }

    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> DrawResult
    where
        DB::ErrorType: 'static,
    {
        let title = format!(
            "Curvature of each plant segment, eq. 27: kx = ux / l, ky = uy / l ({})",
            self.head
        );
        let body = titled(root, &title, TITLE_H)?;
        for (c, area) in body.split_evenly((2, 1)).iter().enumerate() {
            let series: Vec<Series> = (0..self.segments)
                .map(|s| {
                    let label = match s {
                        0 => "segment 1 (base)".to_string(),
                        s if s + 1 == self.segments => format!("segment {} (tip)", s + 1),
                        s => format!("segment {}", s + 1),
                    };
                    over_time(
                        self.ticks,
                        label,
                        PALETTE[s % PALETTE.len()],
                        Stroke::Solid(2),
                        |k| {
                            let q = &k.q_plant[3 * s..3 * s + 3];
                            curvature(q[0], q[1], q[2])[c]
                        },
                    )
                })
                .collect();
            let y_desc = ["kx, 1/m", "ky, 1/m"][c];
            time_panel(area, &panel(self.ticks, y_desc, 0.2), &series)?;
        }
        Ok(())
    }
}

/// `tip`: desired, true and estimated tip x, y, z over time, and the camera's markers when
/// the log has them.
pub struct TipFigure<'a> {
    /// The run's ticks.
    pub ticks: &'a [TickRecord],
    /// The camera's markers (a recorder's log), else empty.
    pub markers: &'a [Marker],
    /// Scenario and sensing, for the title.
    pub head: &'a str,
}

impl Figure for TipFigure<'_> {
    fn size(&self) -> (u32, u32) {
        (WIDTH, 1000)
    }

    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> DrawResult
    where
        DB::ErrorType: 'static,
    {
        let title = format!("Desired, true and estimated tip position ({})", self.head);
        let body = titled(root, &title, TITLE_H)?;
        for (a, area) in body.split_evenly((3, 1)).iter().enumerate() {
            let ax = AXES[a];
            let mut series = vec![
                over_time(
                    self.ticks,
                    format!("desired {ax}"),
                    RED_,
                    Stroke::Dashed(2),
                    |k| k.desired_m[a],
                ),
                over_time(
                    self.ticks,
                    format!("true {ax}"),
                    BLUE_,
                    Stroke::Solid(2),
                    |k| k.tip_m[a],
                ),
                over_time(
                    self.ticks,
                    format!("estimate {ax}"),
                    ORANGE,
                    Stroke::Solid(1),
                    |k| k.estimate_m[a],
                ),
            ];
            if !self.markers.is_empty() {
                // The markers of the run's time (not of the pre-roll).
                let (t0, t1) = time_range(self.ticks);
                let inside = self.markers.iter().filter(|m| m.t_s >= t0 && m.t_s <= t1);
                series.push(
                    Series::new(format!("marker {ax}"), GREEN_, Stroke::Dots(1))
                        .with(inside.map(|m| (m.t_s, m.position_m[a]))),
                );
            }
            let y_desc = format!("{ax}, m");
            time_panel(area, &panel(self.ticks, &y_desc, 0.01), &series)?;
        }
        Ok(())
    }
}

/// `error`: measured - desired per axis over time, mm, the settled window shaded.
pub struct ErrorFigure<'a> {
    /// The run's ticks.
    pub ticks: &'a [TickRecord],
    /// The settled window, s.
    pub settled_s: (f64, f64),
    /// Scenario and sensing, for the title.
    pub head: &'a str,
}

impl Figure for ErrorFigure<'_> {
    fn size(&self) -> (u32, u32) {
        (WIDTH, 580)
    }

    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> DrawResult
    where
        DB::ErrorType: 'static,
    {
        let title = format!("Tip error, true - desired ({})", self.head);
        let body = titled(root, &title, TITLE_H)?;
        let series: Vec<Series> = (0..3)
            .map(|a| {
                over_time(
                    self.ticks,
                    format!("{} error", AXES[a]),
                    AXIS_COLORS[a],
                    Stroke::Solid(2),
                    |k| (k.tip_m[a] - k.desired_m[a]) * 1e3,
                )
            })
            .collect();
        let p = Panel {
            shade: Some((self.settled_s, "settled window")),
            ..panel(self.ticks, "error, mm", 1.0)
        };
        time_panel(&body, &p, &series)
    }
}

/// `pressure`: per chamber, the commanded, feedforward and measured pressure over time, kPa,
/// with the limits p_min and p_max.
pub struct PressureFigure<'a> {
    /// The run's ticks.
    pub ticks: &'a [TickRecord],
    /// p_min and p_max, Pa.
    pub limits_pa: (f64, f64),
    /// Scenario and sensing, for the title.
    pub head: &'a str,
}

impl Figure for PressureFigure<'_> {
    fn size(&self) -> (u32, u32) {
        (1400, 1040)
    }

    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> DrawResult
    where
        DB::ErrorType: 'static,
    {
        let title = format!(
            "Chamber pressures: commanded, feedforward, measured; limits p_min, p_max ({})",
            self.head
        );
        let body = titled(root, &title, TITLE_H)?;
        let levels = [
            Level {
                label: "p_min, p_max".into(),
                value: self.limits_pa.0 / 1e3,
            },
            Level {
                label: String::new(),
                value: self.limits_pa.1 / 1e3,
            },
        ];
        // Three rows (the chambers' angles), two columns (section 1, section 2): chamber
        // c = 3 * section + row.
        for (k, area) in body.split_evenly((3, 2)).iter().enumerate() {
            let (row, section) = (k / 2, k % 2);
            let c = 3 * section + row;
            let kpa = |v: f64| v / 1e3;
            // The commanded line last, thin, on top of the others.
            let series = [
                over_time(self.ticks, "measured", GREEN_, Stroke::Solid(2), |t| {
                    kpa(t.chamber_pa[c])
                }),
                over_time(self.ticks, "feedforward", RED_, Stroke::Dashed(2), |t| {
                    kpa(t.feedforward_pa[c])
                }),
                over_time(self.ticks, "commanded", BLUE_, Stroke::Solid(1), |t| {
                    kpa(t.command_pa[c])
                }),
            ];
            let caption = format!(
                "chamber {} (section {}{})",
                c + 1,
                section + 1,
                if section == 0 { ", base" } else { ", tip" }
            );
            let p = Panel {
                caption: Some(&caption),
                levels: &levels,
                legend: k == 0,
                ..panel(self.ticks, "p, kPa", 10.0)
            };
            time_panel(area, &p, &series)?;
        }
        Ok(())
    }
}
