//! report.md: the run's metrics beside the paper's, a recorder's safe-state episodes, losses
//! and latency, the y oscillation, and the figures.

use std::fmt::Write as _;
use std::path::Path;

use softarm::model::obstacle::Obstacle;
use softarm::record::LogContents;
use softarm::sim::AxisStats;

use super::FIGURES;
use super::figures::time_range;
use super::oscillation::Oscillation;
use super::pipeline::PipelineFacts;
use super::plot::AXES;
use super::shape::has_section;
use crate::report_table::{Scored, latency_line, latency_table};

/// What report.md is written from.
#[derive(Debug, Clone, Copy)]
pub struct Inputs<'a> {
    /// The log's path, as given.
    pub source: &'a Path,
    /// The log.
    pub log: &'a LogContents,
    /// Its ticks, settled window and metrics.
    pub scored: &'a Scored,
    /// A recorder's log: what it holds beyond the ticks.
    pub facts: Option<&'a PipelineFacts>,
    /// The strongest oscillation of the y error in the settled window.
    pub y_oscillation: Option<Oscillation>,
}

/// Metres as millimetres with 3 decimals; `-` for an absent figure (NaN: a window without
/// ticks, e.g. the settled part of a run too short to have one).
pub fn mm(v: f64) -> String {
    if v.is_nan() {
        "-".into()
    } else {
        format!("{:.3}", v * 1e3)
    }
}

/// The markdown report.
pub fn markdown(r: &Inputs) -> String {
    let mut out = String::new();
    run_section(&mut out, r);
    error_section(&mut out, r);
    command_section(&mut out, r);
    if let Some(f) = r.facts {
        pipeline_section(&mut out, r.log, f);
    }
    oscillation_section(&mut out, r.y_oscillation, &r.log.header.sensing);
    figure_section(&mut out, &r.log.header.paper.1);
    out
}

fn run_section(out: &mut String, r: &Inputs) {
    let h = &r.log.header;
    let _ = writeln!(
        out,
        "# Run report: {} ({} sensing, preset {}, seed {})\n",
        h.scenario, h.sensing, h.preset, h.seed
    );
    let _ = writeln!(
        out,
        "- log: `{}`, written by `{}`",
        r.source.display(),
        h.writer
    );
    let (t0, t1) = time_range(&r.scored.ticks);
    let ticks = r.log.ticks().count();
    let _ = writeln!(
        out,
        "- read: {} records (header + {} others, {ticks} of them ticks); {}",
        r.log.records.len() + 1,
        r.log.records.len(),
        if r.log.tail_cut {
            "**the tail was cut**: the file ends in an incomplete or corrupt record, dropped with anything after it; the figures below cover the records read"
        } else {
            "the log is complete"
        }
    );
    if let Some(f) = r.facts {
        let _ = writeln!(
            out,
            "- a pipeline run ({} clock, {} Hz, prefix `{}`): {} ticks rebuilt from the recorder's samples, {} incomplete (a sample missing, not scored)",
            f.header.clock,
            f.header.rate_hz,
            f.header.prefix,
            r.scored.ticks.len(),
            r.scored.incomplete
        );
    }
    let (s0, s1) = r.scored.settled_window_s;
    let _ = writeln!(
        out,
        "- scored: {} ticks, t = {t0} .. {t1} s; settled window {s0} .. {s1} s (the log header's, as `softarm report-table` scores it); plant segments: {}",
        r.scored.ticks.len(),
        h.plant_segments,
    );
    obstacle_lines(out, &h.obstacles);
    let _ = writeln!(
        out,
        "- the paper's figure of this scenario: {}\n",
        h.paper.1
    );
}

fn obstacle_lines(out: &mut String, obstacles: &[Obstacle]) {
    if obstacles.is_empty() {
        let _ = writeln!(out, "- obstacles: none");
        return;
    }
    let _ = writeln!(out, "- obstacles (base frame, m):");
    let v = |p: &nalgebra::Vector3<f64>| format!("[{}, {}, {}]", p.x, p.y, p.z);
    for ob in obstacles {
        let (what, drawn) = match ob {
            Obstacle::Sphere { centre, radius } => {
                (format!("sphere at {}, radius {radius}", v(centre)), true)
            }
            Obstacle::Capsule { a, b, radius } => (
                format!("capsule from {} to {}, radius {radius}", v(a), v(b)),
                true,
            ),
            Obstacle::HalfSpace { point, normal } => (
                format!(
                    "half-space through {}, outward normal {}",
                    v(point),
                    v(normal)
                ),
                has_section(normal),
            ),
        };
        let note = if drawn {
            ""
        } else {
            " (not in the shape figure: its boundary is parallel to the xoz plane)"
        };
        let _ = writeln!(out, "  - {what}{note}");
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

fn error_section(out: &mut String, r: &Inputs) {
    let m = &r.scored.metrics;
    let p = r.log.header.paper.0;
    let _ = writeln!(out, "## Tip error, mm\n");
    let _ = writeln!(
        out,
        "Mean and peak of |true - desired| per axis, over the whole run and the settled window, beside the paper's figures (the paper reports x and z).\n"
    );
    let _ = writeln!(
        out,
        "| axis | whole mean | whole peak | settled mean | settled peak | paper mean | paper peak |"
    );
    let _ = writeln!(out, "|---|---:|---:|---:|---:|---:|---:|");
    axis_row(out, "x", &m.whole.x, &m.settled.x, Some((p[0], p[1])));
    axis_row(out, "y", &m.whole.y, &m.settled.y, None);
    axis_row(out, "z", &m.whole.z, &m.settled.z, Some((p[2], p[3])));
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
}

fn command_section(out: &mut String, r: &Inputs) {
    let m = &r.scored.metrics;
    let _ = writeln!(out, "\n## Commands and contact\n");
    let _ = writeln!(out, "| metric | value |");
    let _ = writeln!(out, "|---|---:|");
    let rows = [
        ("max commanded pressure (kPa)", m.max_pressure_pa / 1e3),
        ("saturated ticks (%)", m.saturated_fraction * 100.0),
        (
            "chatter: RMS tick-to-tick command change (kPa)",
            m.chatter_rms_pa / 1e3,
        ),
        ("peak contact force (N)", m.peak_contact_force_n),
    ];
    for (name, v) in rows {
        let _ = writeln!(out, "| {name} | {v:.3} |");
    }
}

fn pipeline_section(out: &mut String, log: &LogContents, f: &PipelineFacts) {
    let _ = writeln!(out, "\n## Pipeline run\n");
    let _ = writeln!(out, "### Safe-state episodes\n");
    let (applied, clamped) = f.applied;
    let _ = writeln!(
        out,
        "{applied} applied samples, {clamped} of them with a pressure clamped to a limit; {} safe commands from the smc.\n",
        f.safe_commands
    );
    if f.episodes.is_empty() {
        let _ = writeln!(out, "None: pressure-io never entered its safe state.");
    } else {
        let _ = writeln!(
            out,
            "| from (s) | to (s) | duration (ms) | samples | flagged |"
        );
        let _ = writeln!(out, "|---:|---:|---:|---:|---|");
        for e in &f.episodes {
            let _ = writeln!(
                out,
                "| {:.3} | {}{:.3} | {:.1} | {} | {} |",
                e.from_s,
                if e.open { "end of run, " } else { "" },
                e.to_s,
                (e.to_s - e.from_s) * 1e3,
                e.samples,
                if e.causes.is_empty() {
                    "—".to_string()
                } else {
                    e.causes.join(", ")
                }
            );
        }
    }
    let _ = writeln!(out, "\n### Lost samples\n");
    if f.losses.is_empty() {
        let _ = writeln!(
            out,
            "The recorder wrote no loss record (it is written at the end of the run: the recorder was stopped before)."
        );
    } else {
        let _ = writeln!(out, "| service | received | lost | publisher restarts |");
        let _ = writeln!(out, "|---|---:|---:|---:|");
        for l in &f.losses {
            let _ = writeln!(
                out,
                "| {} | {} | {} | {} |",
                l.service, l.received, l.lost, l.restarts
            );
        }
    }
    let _ = writeln!(out, "\n### Latency\n");
    if f.header.clock == "lockstep" {
        let _ = writeln!(
            out,
            "A lockstep run's stamps are simulated time: the hops take no time and the camera's delay is all the latency; a real-time run measures them.\n"
        );
    }
    for line in latency_table(log, &f.header) {
        let _ = writeln!(out, "{line}");
    }
    if let Some(s) = &f.summary {
        let _ = writeln!(
            out,
            "\npressure-io's last latency summary, ms, over {} commands ({} missed deadlines, {} camera frames without a command):\n",
            s.count, s.missed_deadlines, s.lost_frames
        );
        let _ = writeln!(out, "| stage | p50 | p99 | p99.9 | max |");
        let _ = writeln!(out, "|---|---:|---:|---:|---:|");
        for stage in softarm::msg::LatencyStage::ALL {
            let _ = writeln!(out, "{}", latency_line(stage.label(), &s.stage(stage)));
        }
    }
}

fn oscillation_section(out: &mut String, y: Option<Oscillation>, sensing: &str) {
    let _ = writeln!(out, "\n## The y oscillation\n");
    match y {
        Some(o) => {
            let _ = writeln!(
                out,
                "Strongest component of the y error in the settled window ({:.1} s): {:.2} Hz, amplitude {} mm; peak-to-peak of the y error less its trend {} mm.\n",
                o.window_s,
                o.frequency_hz,
                mm(o.amplitude_m),
                mm(o.peak_to_peak_m)
            );
        }
        None => {
            let _ = writeln!(
                out,
                "The settled window holds less than 1 s of ticks: not analysed.\n"
            );
        }
    }
    let note = if sensing == "ideal" {
        Y_NOTE_IDEAL
    } else {
        Y_NOTE_CAMERA
    };
    let _ = writeln!(out, "{note}");
}

/// What the about 5 Hz oscillation is, as measured with `softarm simulate` (the numbers are in
/// the softarm README's report section): a run with the camera.
const Y_NOTE_CAMERA: &str = "With the camera in the loop every run shows a lightly damped closed-loop mode at 4.5-5.5 Hz, in x and z as well; y shows it plainly because its desired value is constant. It is the loop's phase lag: the camera's 8 ms delay, the tip filter's smoothing (the mode grows as the filter's acceleration noise is lowered and leaves 5 Hz when it is raised tenfold) and the actuator's lag; it grows with the camera delay, and in y it disappears without the camera's noise, which is what keeps exciting it there. The estimate swings more than the true tip (the filter's extrapolation overshoots at each turn), so the controller sees a larger, later y than there is. Ideal sensing has no such mode. The frequency is that of the arm's second bending mode (4.4 Hz on the Cosserat rod, lightly damped), where the camera loop has the least margin: shared/docs/model.md, section 9.4, and `softarm margins` measure it.";

/// The same note for a run with ideal sensing.
const Y_NOTE_IDEAL: &str = "This run has ideal sensing: the 4.5-5.5 Hz mode that the camera loop shows (its delay, the tip filter's lag and the actuator's lag, excited by the camera's noise) is absent; what remains in y is the arm's slow lateral motion.";

fn figure_section(out: &mut String, paper_figure: &str) {
    let _ = writeln!(out, "\n## Figures\n");
    let _ = writeln!(
        out,
        "Compare with the paper's {paper_figure}. Each figure is a PNG and an SVG of the same drawing.\n"
    );
    for (stem, caption) in FIGURES {
        let _ = writeln!(
            out,
            "**{caption}** ([{stem}.png]({stem}.png), [{stem}.svg]({stem}.svg))\n\n![{caption}]({stem}.png)\n"
        );
    }
}
