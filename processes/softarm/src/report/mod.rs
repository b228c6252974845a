//! `softarm report`: the figures of a run log like the paper's Figures 6-14 (each a PNG and an
//! SVG) and report.md with its metrics.
//!
//! Writes into the output directory, each figure as `NAME.png` and `NAME.svg`:
//! - `shape`: the arm's backbone in the xoz plane at regular times (light to dark, each time
//!   beside its tip), the obstacles' sections or silhouettes, the desired and actual tip paths;
//!   metres, equal scales, z pointing down as in the paper (the mount at the top);
//! - `curvature`: the curvature components kx, ky of each plant segment over time (the paper's
//!   eq. 27), 1/m;
//! - `tip`: desired, true and estimated tip x, y, z over time, with the camera's markers when
//!   the log has them (a recorder's log), m;
//! - `error`: the tip error (true - desired) per axis over time, mm, the settled window shaded;
//! - `pressure`: per chamber the commanded, feedforward and measured pressure, kPa, with the
//!   limits p_min and p_max;
//! - `report.md`: the run's metrics (those of `softarm report-table`, [`crate::report_table::score`])
//!   beside the paper's, for a recorder's log its safe-state episodes, lost samples and latency,
//!   the y oscillation, and the figures.
//!
//! The figures are drawn by plotters' own backends and elements; the text's fonts are compiled
//! in (`plot::register_fonts`): nothing is looked for on the machine.

mod figures;
mod markdown;
mod oscillation;
mod pipeline;
mod plot;
mod shape;

use std::path::{Path, PathBuf};

use anyhow::{Context, bail};
use clap::Args;
use softarm::config::Params;
use softarm::record::LogContents;
use softarm::sim::Metrics;

use crate::export::{check_ticks, load, read_summary};
use crate::report_table::{Scored, score};
use figures::{CurvatureFigure, ErrorFigure, PressureFigure, TipFigure};
use pipeline::PipelineFacts;
use plot::write_figure;
use shape::{MAX_SHAPES, ShapeFigure, shape_ticks};

/// Arguments of `softarm report`.
#[derive(Debug, Args)]
pub struct ReportArgs {
    /// The run log (written by `softarm simulate --log` or by the pipeline's recorder).
    #[arg(value_name = "LOG")]
    log: PathBuf,
    /// Output directory (created if missing; the figures and report.md in it are replaced).
    #[arg(long, value_name = "DIR")]
    out: PathBuf,
    /// Time between the arm shapes drawn in the shape figure, s.
    #[arg(long, default_value_t = 0.5, value_name = "S")]
    shape_every: f64,
}

/// The figures, in the order of report.md: file stem and caption.
pub const FIGURES: [(&str, &str); 5] = [
    ("shape", "arm shape in the xoz plane, z down"),
    ("curvature", "curvature of each segment, eq. 27"),
    ("tip", "desired, true and estimated tip position"),
    ("error", "tip error"),
    ("pressure", "chamber pressures and their limits"),
];

/// How the report is drawn.
#[derive(Debug, Clone, Copy)]
pub struct Settings {
    /// Time between arm shapes, s.
    pub shape_every_s: f64,
    /// The arm's cross-section radius r_s, m: with obstacles, its body (what touches them) is
    /// drawn around the last shape; None: not drawn.
    pub arm_radius_m: Option<f64>,
    /// The chamber pressure limits (p_min, p_max), Pa.
    pub limits_pa: (f64, f64),
}

impl Settings {
    /// The settings for parameters `params` (the arm's radius and pressure limits; a
    /// scenario's own tables do not change them).
    pub fn of(params: &Params, shape_every_s: f64) -> Self {
        Self {
            shape_every_s,
            arm_radius_m: Some(params.arm.contact_radius_m),
            limits_pa: (params.arm.p_min_pa, params.arm.p_max_pa),
        }
    }
}

/// What a report wrote.
#[derive(Debug)]
pub struct Written {
    /// The metrics in report.md.
    pub metrics: Metrics,
    /// The files written.
    pub files: Vec<PathBuf>,
}

/// Checks what the figures need of `log` and `s`; returns the plant's segments.
fn check(log: &LogContents, scored: &Scored, s: Settings) -> anyhow::Result<usize> {
    if !(s.shape_every_s.is_finite() && s.shape_every_s > 0.0) {
        bail!(
            "--shape-every must be a positive number of seconds, got {}",
            s.shape_every_s
        );
    }
    let segments = check_ticks(log)?;
    if segments == 0 {
        bail!("the log's header says the plant has no segments: no shape to draw");
    }
    if let Some((k, t)) = scored
        .ticks
        .iter()
        .enumerate()
        .find(|(_, t)| t.q_plant.len() != 3 * segments)
    {
        bail!(
            "tick {k} (t = {} s) holds {} configuration values, not 3 per segment of {segments}",
            t.t_s,
            t.q_plant.len()
        );
    }
    let shapes = shape_ticks(&scored.ticks, s.shape_every_s).len();
    if shapes > MAX_SHAPES {
        bail!(
            "--shape-every {} s would draw {shapes} arm shapes (at most {MAX_SHAPES}): give a longer interval",
            s.shape_every_s
        );
    }
    Ok(segments)
}

/// Writes the figures and report.md of `log` into `out`; `source` names the log.
pub fn write_report(
    source: &Path,
    log: &LogContents,
    out: &Path,
    settings: Settings,
) -> anyhow::Result<Written> {
    let scored = score(log)?;
    let segments = check(log, &scored, settings)?;
    plot::register_fonts()?;
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let h = &log.header;
    let head = format!("{}, {} sensing", h.scenario, h.sensing);
    let facts = PipelineFacts::of(log);
    let ticks = &scored.ticks;
    let markers = facts.as_ref().map_or(&[][..], |f| &f.markers[..]);
    let mut files = Vec::new();
    let shape = ShapeFigure::new(
        ticks,
        &h.obstacles,
        settings.arm_radius_m,
        settings.shape_every_s,
        &head,
    );
    files.extend(write_figure(&shape, out, FIGURES[0].0)?);
    let curvature = CurvatureFigure {
        ticks,
        segments,
        head: &head,
    };
    files.extend(write_figure(&curvature, out, FIGURES[1].0)?);
    let tip = TipFigure {
        ticks,
        markers,
        head: &head,
    };
    files.extend(write_figure(&tip, out, FIGURES[2].0)?);
    let error = ErrorFigure {
        ticks,
        settled_s: scored.settled_window_s,
        head: &head,
    };
    files.extend(write_figure(&error, out, FIGURES[3].0)?);
    let pressure = PressureFigure {
        ticks,
        limits_pa: settings.limits_pa,
        head: &head,
    };
    files.extend(write_figure(&pressure, out, FIGURES[4].0)?);
    let md = out.join("report.md");
    let inputs = markdown::Inputs {
        source,
        log,
        scored: &scored,
        facts: facts.as_ref(),
        y_oscillation: oscillation::strongest(ticks, 1, scored.settled_window_s),
    };
    std::fs::write(&md, markdown::markdown(&inputs))
        .with_context(|| format!("writing {}", md.display()))?;
    files.push(md);
    Ok(Written {
        metrics: scored.metrics,
        files,
    })
}

/// Runs `softarm report`.
pub fn run(params: &Params, args: &ReportArgs) -> anyhow::Result<()> {
    let log = load(&args.log)?;
    println!("{}", read_summary(&args.log, &log));
    let settings = Settings::of(params, args.shape_every);
    let written = write_report(&args.log, &log, &args.out, settings)?;
    let s = &written.metrics.settled;
    let mm = markdown::mm;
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
    use softarm::model::obstacle::Obstacle;
    use softarm::record::{Record, parse_log};
    use softarm::sim::metrics;

    fn out_dir(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("softarm-report-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        d
    }

    fn settings() -> Settings {
        Settings {
            shape_every_s: 0.25,
            arm_radius_m: Some(0.05),
            limits_pa: (0.0, 1.2e6),
        }
    }

    /// Every figure is a PNG that decodes to its figure's size with ink on it, and an SVG
    /// whose text is text.
    fn check_figures(dir: &Path) {
        for (stem, _) in FIGURES {
            let png = dir.join(format!("{stem}.png"));
            let file = std::fs::File::open(&png).expect("png");
            let mut reader = png::Decoder::new(std::io::BufReader::new(file))
                .read_info()
                .unwrap_or_else(|e| panic!("{stem}.png does not decode: {e}"));
            let mut buf = vec![0; reader.output_buffer_size()];
            let info = reader.next_frame(&mut buf).expect("frame");
            assert!(info.width >= 800 && info.height >= 400, "{stem}: {info:?}");
            let dark = buf.iter().filter(|b| **b < 100).count();
            assert!(
                dark > 1000,
                "{stem}.png is nearly blank ({dark} dark bytes)"
            );
            let svg = std::fs::read_to_string(dir.join(format!("{stem}.svg"))).expect("svg");
            assert!(svg.starts_with("<svg"), "{stem}.svg");
            assert!(svg.contains("</text>"), "{stem}.svg has no text");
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
    fn report_writes_figures_and_the_metrics_of_sim() {
        let log = parse_log(tiny_log_bytes()).expect("log");
        let dir = out_dir("full");
        let written = write_report(Path::new("tiny.log"), &log, &dir, settings()).expect("report");
        check_figures(&dir);
        assert_eq!(written.files.len(), 2 * FIGURES.len() + 1);
        let ticks: Vec<_> = log.ticks().cloned().collect();
        let m = metrics(&ticks, log.header.settled_window_s);
        assert_eq!(written.metrics, m);
        let md = std::fs::read_to_string(dir.join("report.md")).expect("report.md");
        assert!(md.contains("the log is complete"), "{md}");
        let p = log.header.paper.0;
        let (w, s) = (&m.whole, &m.settled);
        let expect = [
            (
                "x",
                vec![
                    w.x.mean_abs,
                    w.x.peak_abs,
                    s.x.mean_abs,
                    s.x.peak_abs,
                    p[0],
                    p[1],
                ],
            ),
            (
                "y",
                vec![w.y.mean_abs, w.y.peak_abs, s.y.mean_abs, s.y.peak_abs],
            ),
            (
                "z",
                vec![
                    w.z.mean_abs,
                    w.z.peak_abs,
                    s.z.mean_abs,
                    s.z.peak_abs,
                    p[2],
                    p[3],
                ],
            ),
        ];
        for (axis, want) in expect {
            let got = row(&md, axis);
            assert_eq!(got.len(), want.len(), "{axis}: {got:?}");
            for (g, w) in got.iter().zip(want) {
                close(*g, w * 1e3);
            }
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
        for (stem, _) in FIGURES {
            assert!(
                md.contains(&format!("]({stem}.png)")),
                "no link to {stem}.png"
            );
            assert!(
                md.contains(&format!("]({stem}.svg)")),
                "no link to {stem}.svg"
            );
        }
        assert!(
            md.contains(&format!("the paper's {}", log.header.paper.1)),
            "{md}"
        );
        assert!(
            !md.contains("## Pipeline run"),
            "a simulate log is no pipeline run"
        );
        let _ = std::fs::remove_dir_all(&dir);
    }

    /// The texts of an SVG's `<text>` elements, trimmed.
    fn svg_texts(svg: &str) -> Vec<String> {
        svg.split("<text")
            .skip(1)
            .filter_map(|t| {
                let body = &t[t.find('>')? + 1..];
                Some(body[..body.find("</text>")?].trim().to_string())
            })
            .collect()
    }

    /// The SVGs hold their titles, axis names, legends and the shapes' times as text
    /// (plotters' SVG backend), and the pressure figure names its limits.
    #[test]
    fn svg_figures_hold_their_axis_names_as_text() {
        let log = parse_log(tiny_log_bytes()).expect("log");
        let dir = out_dir("svg");
        write_report(Path::new("tiny.log"), &log, &dir, settings()).expect("report");
        let want = [
            (
                "shape",
                &["x, m", "z, m (down)", "desired tip path", "0 s"][..],
            ),
            (
                "curvature",
                &["kx, 1/m", "ky, 1/m", "t, s", "segment 1 (base)"],
            ),
            ("tip", &["x, m", "y, m", "z, m", "true x", "estimate z"]),
            ("error", &["error, mm", "settled window", "t, s"]),
            (
                "pressure",
                &[
                    "p, kPa",
                    "p_min, p_max",
                    "chamber 6 (section 2, tip)",
                    "feedforward",
                    "measured",
                    "commanded",
                ],
            ),
        ];
        for (stem, texts) in want {
            let svg = std::fs::read_to_string(dir.join(format!("{stem}.svg"))).expect("svg");
            let found = svg_texts(&svg);
            for t in texts {
                assert!(
                    found.iter().any(|f| f == t),
                    "{stem}.svg lacks {t:?}: {found:?}"
                );
            }
            assert!(
                found.iter().any(|f| f.contains("tiny, ideal sensing")),
                "{stem}: title"
            );
        }
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn relative_errors_are_those_of_sim() {
        let log = parse_log(tiny_log_bytes()).expect("log");
        let dir = out_dir("relative");
        let written = write_report(Path::new("tiny.log"), &log, &dir, settings()).expect("report");
        let md = std::fs::read_to_string(dir.join("report.md")).expect("report.md");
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
            close(nums[0], written.metrics.relative[a][0] * 100.0);
            close(nums[1], written.metrics.relative[a][1] * 100.0);
        }
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn truncated_log_is_reported_as_cut_and_still_reported() {
        let bytes = tiny_log_bytes();
        let log = parse_log(&bytes[..bytes.len() * 2 / 3 + 5]).expect("cut log");
        assert!(log.tail_cut);
        let dir = out_dir("cut");
        let written = write_report(Path::new("cut.log"), &log, &dir, settings()).expect("report");
        check_figures(&dir);
        let md = std::fs::read_to_string(dir.join("report.md")).expect("report.md");
        assert!(md.contains("the tail was cut"), "{md}");
        let ticks: Vec<_> = log.ticks().cloned().collect();
        assert_eq!(
            written.metrics,
            metrics(&ticks, log.header.settled_window_s)
        );
        let _ = std::fs::remove_dir_all(&dir);
    }

    /// Obstacles of every kind are drawn (the tiny run has none, so they are added to its
    /// header here). `SOFTARM_REPORT_KEEP=DIR` keeps the figures there, to look at.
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
                point: Vector3::new(-0.3, 0.0, 0.0),
                normal: Vector3::new(-1.0, 0.0, 0.0),
            },
            Obstacle::HalfSpace {
                point: Vector3::new(0.0, 0.2, 0.0),
                normal: Vector3::new(0.0, 1.0, 0.0),
            },
        ];
        let keep = std::env::var_os("SOFTARM_REPORT_KEEP").map(PathBuf::from);
        let dir = keep.clone().unwrap_or_else(|| out_dir("obstacles"));
        write_report(Path::new("tiny.log"), &log, &dir, settings()).expect("report");
        check_figures(&dir);
        let md = std::fs::read_to_string(dir.join("report.md")).expect("report.md");
        assert!(md.contains("parallel to the xoz plane"), "{md}");
        assert!(
            std::fs::read_to_string(dir.join("shape.svg"))
                .expect("svg")
                .contains("obstacle")
        );
        if keep.is_none() {
            let _ = std::fs::remove_dir_all(&dir);
        }
    }

    /// A log with absurd numbers is still drawn, without a panic.
    #[test]
    fn damaged_values_are_drawn_without_panic() {
        let mut log = parse_log(tiny_log_bytes()).expect("log");
        let n = log.records.len();
        for (k, r) in log.records.iter_mut().enumerate() {
            if let Record::Tick(t) = r {
                match k % 5 {
                    0 => t.tip_m[0] = f64::NAN,
                    1 => t.q_plant[4] = f64::INFINITY,
                    2 => t.desired_m[2] = 1e308,
                    3 => t.command_pa[2] = f64::NEG_INFINITY,
                    _ => t.q_plant[0] = 0.0,
                }
                if k + 1 == n {
                    t.t_s = 1e300;
                }
            }
        }
        let dir = out_dir("damaged");
        write_report(Path::new("x.log"), &log, &dir, settings()).expect("report");
        check_figures(&dir);
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn header_only_log_is_an_error() {
        let mut log = parse_log(tiny_log_bytes()).expect("log");
        log.records.clear();
        let err = write_report(Path::new("x.log"), &log, &out_dir("empty"), settings())
            .expect_err("empty");
        assert!(err.to_string().contains("no complete tick"), "{err}");
    }

    #[test]
    fn bad_shape_interval_is_an_error() {
        let log = parse_log(tiny_log_bytes()).expect("log");
        for every in [0.0, -1.0, f64::NAN, 1e-5] {
            let s = Settings {
                shape_every_s: every,
                ..settings()
            };
            assert!(write_report(Path::new("x.log"), &log, &out_dir("every"), s).is_err());
        }
    }

    #[test]
    fn shapes_are_taken_at_regular_times_and_at_the_end() {
        let log = parse_log(tiny_log_bytes()).expect("log");
        let ticks: Vec<_> = log.ticks().cloned().collect();
        let idx = shape_ticks(&ticks, 0.25);
        let times: Vec<f64> = idx.iter().map(|&i| ticks[i].t_s).collect();
        assert_eq!(times.len(), 5, "{times:?}");
        for (k, t) in times.iter().enumerate() {
            assert!((t - 0.25 * k as f64).abs() < 2e-3, "{times:?}");
        }
    }
}
