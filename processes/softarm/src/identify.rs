//! `softarm identify`: fit the arm's parameters to its own runs ([`softarm::identify`]) and
//! write them as a parameter file for `--config`.

use std::io::Write as _;
use std::path::{Path, PathBuf};

use anyhow::{Context, bail};
use clap::Args;
use plotters::prelude::*;
use softarm::config::Params;
use softarm::identify::{Estimate, Identification, ModelStructure};
use softarm::record::read_log;
use softarm::sim::TickRecord;

/// Arguments of `softarm identify`.
#[derive(Debug, Args)]
pub struct IdentifyArgs {
    /// Run logs (`softarm simulate --log`, the recorder's), ideally of the excitation scenario
    /// launch/scenarios/identify.toml, all of one arm. --config is the configuration they
    /// were run with: the starting point of the fit and the source of every key not fitted.
    #[arg(required = true, value_name = "LOG")]
    logs: Vec<PathBuf>,
    /// Write the identified parameters here: a parameter file with the keys of launch/arm.toml,
    /// for `--config`.
    #[arg(long, value_name = "FILE.toml")]
    out: PathBuf,
    /// Also write the whole result (every parameter with its 95 % interval, every hold's
    /// measured and predicted tips, the residuals) as JSON.
    #[arg(long, value_name = "REPORT.json")]
    json: Option<PathBuf>,
    /// Also plot the predicted against the measured tips and the residuals of every hold here
    /// (identify-tips.png and identify-residuals.png; the directory is created).
    #[arg(long, value_name = "DIR")]
    report: Option<PathBuf>,
    /// The arm's total mass (weighed), kg: motion alone cannot tell a common scale of modulus,
    /// areas and mass (default: --config's `arm.mass_kg`).
    #[arg(long, value_name = "M")]
    mass_kg: Option<f64>,
    /// The discretisation the physical statics are fitted on: "controller" (effective values of
    /// the [arm] keys for the controller's own model) or "plant" (the [plant] model's
    /// discretisation: physical parameters of an arm of the PCC family). The controller model's
    /// own parameters, [arm.controller_model], are fitted after them either way.
    #[arg(long, value_enum, default_value = "plant")]
    structure: ModelStructure,
}

/// The ticks of one log, refusing damaged, cut or empty logs.
fn load_ticks(path: &Path) -> anyhow::Result<Vec<TickRecord>> {
    let log = read_log(path).with_context(|| format!("reading {}", path.display()))?;
    if log.tail_cut {
        bail!(
            "{}: the log is cut short (its last record is incomplete: a crash or a copy in progress); identify needs whole runs",
            path.display()
        );
    }
    if let Some(d) = log.damaged_inside().first() {
        bail!(
            "{}: the log is damaged at {d}; identify needs whole runs",
            path.display()
        );
    }
    let ticks: Vec<TickRecord> = if log.pipeline().is_some() {
        softarm::pipeline::replay::rebuild(&log)
            .with_context(|| format!("{}: rebuilding the recorder's ticks", path.display()))?
            .ticks
    } else {
        log.ticks().cloned().collect()
    };
    if ticks.len() < 3 {
        bail!(
            "{}: the log holds {} ticks, no run",
            path.display(),
            ticks.len()
        );
    }
    if let Some((k, _)) = ticks.iter().enumerate().find(|(_, t)| {
        !t.tip_m
            .iter()
            .chain(&t.command_pa)
            .chain(&t.chamber_pa)
            .all(|v| v.is_finite())
    }) {
        bail!(
            "{}: tick {k} holds a non-finite tip or pressure",
            path.display()
        );
    }
    Ok(ticks)
}

/// Runs `softarm identify`.
pub fn run(params: &Params, args: &IdentifyArgs) -> anyhow::Result<()> {
    let mass = args.mass_kg.unwrap_or(params.arm.mass_kg);
    let mut runs = Vec::new();
    let mut segments = None;
    for p in &args.logs {
        let ticks = load_ticks(p)?;
        let seg = ticks[0].q_plant.len();
        match segments {
            None => segments = Some((seg, p)),
            Some((s, first)) if s != seg => bail!(
                "the logs are not of one arm: {} records a plant of {} coordinates, {} one of {}",
                first.display(),
                s,
                p.display(),
                seg
            ),
            _ => {}
        }
        runs.push((p.display().to_string(), ticks));
    }
    let id = softarm::identify::identify(params, mass, args.structure, &runs)?;
    let text = format!(
        "# Identified by `softarm identify` from {} (structure {:?}, mass {} kg given);\n# the keys of launch/arm.toml. Fitted: arm.elastic_modulus_pa, arm.solid_area_m2,\n# arm.chamber_area_m2, arm.chamber_angles_deg, [arm.controller_model] (the controller's own\n# model: per-section modulus and solid area, the lumped mass split, the chambers' static\n# pressure offsets, which the feedforward adds), [actuator], plant.damping_mass_rate_per_s and\n# plant.damping_stiffness_time_s (the PCC plant's damping: the simulated arm's, the controller\n# reads none) and plant.pressure_offsets_pa (the simulated arm's offsets, = the controller's);\n# every other key is the given configuration's.\n\n{}",
        args.logs
            .iter()
            .map(|p| p.display().to_string())
            .collect::<Vec<_>>()
            .join(", "),
        id.structure,
        mass,
        toml::to_string(&id.params).context("encoding the parameter file")?
    );
    // The file must load as a parameter file.
    Params::from_toml_str(&text, &args.out)
        .context("the identified parameters do not form a valid parameter file")?;
    std::fs::write(&args.out, &text).with_context(|| format!("writing {}", args.out.display()))?;
    print_summary(&id, &args.out);
    if let Some(j) = &args.json {
        let mut f = softarm::record::create_output(j, false)
            .with_context(|| format!("creating {}", j.display()))?;
        serde_json::to_writer_pretty(&mut f, &id).context("writing the JSON report")?;
        writeln!(f)?;
        f.flush()?;
    }
    if let Some(dir) = &args.report {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
        plot(&id, dir)?;
    }
    Ok(())
}

fn row(e: &Estimate) -> String {
    if e.identified {
        format!(
            "| {} | {:.6e} | {:.6e} | +- {:.3e} ({:.2} %) |",
            e.key,
            e.nominal,
            e.value,
            e.ci95,
            100.0 * e.ci95 / e.value.abs().max(1e-300)
        )
    } else if e.value == e.nominal {
        format!("| {} | {:.6e} | kept | not identified |", e.key, e.nominal)
    } else {
        // A rate limit raised to the lower bound the runs show (named below).
        format!(
            "| {} | {:.6e} | {:.6e} (a lower bound) | not identified |",
            e.key, e.nominal, e.value
        )
    }
}

fn print_summary(id: &Identification, out: &Path) {
    println!("| parameter | given | identified | 95 % interval |");
    println!("|---|---|---|---|");
    for e in id
        .statics
        .params
        .iter()
        .chain(&id.actuator.params)
        .chain(&id.damping.params)
    {
        println!("{}", row(e));
    }
    let s = &id.statics;
    let mm = |v: f64| v * 1e3;
    println!();
    println!(
        "tips (mm), identified | given: fitted holds ({}) rms {:.2} max {:.2} | rms {:.2} max {:.2}; held-out holds ({}) rms {:.2} max {:.2} | rms {:.2} max {:.2}",
        s.holds.iter().filter(|h| h.fitted).count(),
        mm(s.fitted.0.rms_m),
        mm(s.fitted.0.max_m),
        mm(s.fitted.1.rms_m),
        mm(s.fitted.1.max_m),
        s.holds.iter().filter(|h| !h.fitted).count(),
        mm(s.held_out.0.rms_m),
        mm(s.held_out.0.max_m),
        mm(s.held_out.1.rms_m),
        mm(s.held_out.1.max_m),
    );
    println!(
        "chamber pressures (kPa rms), identified | given: {:.2} | {:.2}; condition of J {:.3e}; {} unsettled holds skipped",
        id.actuator.rms_pa.0 * 1e-3,
        id.actuator.rms_pa.1 * 1e-3,
        s.condition,
        id.unsettled_holds
    );
    let a = &id.actuator;
    println!(
        "valves: the identified chambers at the rate limit for {:.3} s (summed over the chambers; identified from >= {} s); the lag alone asks for up to {:.2} MPa/s; correlation of the lag and rate limit estimates {:.2}",
        a.rate_limited_s,
        softarm::identify::RATE_LIMIT_REACHED_S,
        a.lag_slope_max_pa_per_s * 1e-6,
        a.lag_rate_correlation
    );
    for e in &s.common_offsets {
        println!(
            "{}: {:.2} kPa +- {:.2} kPa (95 %{}; it acts as a change of the section's natural length, which is taken as given)",
            e.key,
            e.value * 1e-3,
            e.ci95 * 1e-3,
            if e.identified {
                ""
            } else {
                ", the split between the sections kept: see below"
            }
        );
    }
    println!(
        "tip motion over {} dynamic segments ({:.1} s; mm rms), identified | given damping: {:.2} | {:.2}",
        id.damping.windows.len(),
        id.damping
            .windows
            .iter()
            .map(|w| w.window_s.1 - w.window_s.0)
            .sum::<f64>(),
        mm(id.damping.rms_m.0),
        mm(id.damping.rms_m.1),
    );
    let c = &id.controller_model;
    println!();
    println!(
        "the controller's model (n = {} segments, point masses at the section tips; [arm.controller_model]):",
        id.params.arm.sections
    );
    println!("| parameter | start | identified | 95 % interval |");
    println!("|---|---|---|---|");
    for e in &c.params {
        println!("{}", row(e));
    }
    println!(
        "its tips (mm), identified | physical values alone: fitted holds rms {:.2} max {:.2} | rms {:.2} max {:.2}; held-out holds rms {:.2} max {:.2} | rms {:.2} max {:.2}",
        mm(c.fitted.0.rms_m),
        mm(c.fitted.0.max_m),
        mm(c.fitted.1.rms_m),
        mm(c.fitted.1.max_m),
        mm(c.held_out.0.rms_m),
        mm(c.held_out.0.max_m),
        mm(c.held_out.1.rms_m),
        mm(c.held_out.1.max_m),
    );
    if !s.poorly_determined.is_empty() {
        println!(
            "poorly determined (95 % interval beyond 10 % or 1 deg; the model does not fit these runs well, or they excite it little): {}",
            s.poorly_determined.join(", ")
        );
    }
    for k in &id.kept {
        println!("kept from --config: {k}");
    }
    println!("wrote {}", out.display());
}

fn plot(id: &Identification, dir: &Path) -> anyhow::Result<()> {
    let font = epaint_default_fonts::UBUNTU_LIGHT;
    // Registering twice is harmless; an error means the embedded font does not load.
    plotters::style::register_font("sans-serif", FontStyle::Normal, font)
        .map_err(|_| anyhow::anyhow!("the embedded font does not load"))?;
    let tips = dir.join("identify-tips.png");
    draw_tips(id, &tips).map_err(|e| anyhow::anyhow!("drawing {}: {e}", tips.display()))?;
    let res = dir.join("identify-residuals.png");
    draw_residuals(id, &res).map_err(|e| anyhow::anyhow!("drawing {}: {e}", res.display()))?;
    println!("wrote {} and {}", tips.display(), res.display());
    Ok(())
}

type DrawResult = Result<(), Box<dyn std::error::Error>>;

/// Measured against predicted tips, x and z, per hold (identified and given).
fn draw_tips(id: &Identification, path: &Path) -> DrawResult {
    let root = BitMapBackend::new(path, (1200, 560)).into_drawing_area();
    root.fill(&WHITE)?;
    let panels = root.split_evenly((1, 2));
    for (axis, area) in [(0usize, &panels[0]), (2usize, &panels[1])] {
        let name = ["x", "y", "z"][axis];
        let vals: Vec<f64> = id
            .statics
            .holds
            .iter()
            .flat_map(|h| [h.hold.tip_m[axis], h.predicted_m[axis], h.nominal_m[axis]])
            .collect();
        let lo = vals.iter().copied().fold(f64::INFINITY, f64::min) - 0.01;
        let hi = vals.iter().copied().fold(f64::NEG_INFINITY, f64::max) + 0.01;
        let mut chart = ChartBuilder::on(area)
            .caption(
                format!("tip {name}: predicted against measured (m)"),
                ("sans-serif", 20),
            )
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(60)
            .build_cartesian_2d(lo..hi, lo..hi)?;
        chart
            .configure_mesh()
            .x_desc(format!("measured {name} (m)"))
            .y_desc(format!("predicted {name} (m)"))
            .label_style(("sans-serif", 14))
            .draw()?;
        chart.draw_series(LineSeries::new([(lo, lo), (hi, hi)], BLACK.mix(0.4)))?;
        chart
            .draw_series(id.statics.holds.iter().map(|h| {
                Cross::new(
                    (h.hold.tip_m[axis], h.nominal_m[axis]),
                    5,
                    RGBColor(214, 39, 40),
                )
            }))?
            .label("given configuration")
            .legend(|(x, y)| Cross::new((x, y), 5, RGBColor(214, 39, 40)));
        chart
            .draw_series(id.statics.holds.iter().map(|h| {
                Circle::new(
                    (h.hold.tip_m[axis], h.predicted_m[axis]),
                    4,
                    hold_colour(h.fitted).filled(),
                )
            }))?
            .label("identified (blue fitted, green held out)")
            .legend(|(x, y)| Circle::new((x, y), 4, FITTED.filled()));
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .label_font(("sans-serif", 14))
            .position(SeriesLabelPosition::UpperLeft)
            .draw()?;
    }
    root.present()?;
    Ok(())
}

/// |predicted - measured| per hold, identified and given, mm.
fn draw_residuals(id: &Identification, path: &Path) -> DrawResult {
    let root = BitMapBackend::new(path, (1000, 480)).into_drawing_area();
    root.fill(&WHITE)?;
    let n = id.statics.holds.len();
    let hi = id
        .statics
        .holds
        .iter()
        .map(|h| h.nominal_error_m().max(h.error_m()) * 1e3)
        .fold(1.0, f64::max)
        * 1.1;
    let mut chart = ChartBuilder::on(&root)
        .caption("tip error per hold (mm, log scale)", ("sans-serif", 20))
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(60)
        .build_cartesian_2d(-0.5..(n as f64 - 0.5), (1e-4..hi).log_scale())?;
    chart
        .configure_mesh()
        .x_desc("hold (in run order)")
        .y_desc("|predicted - measured| (mm)")
        .label_style(("sans-serif", 14))
        .draw()?;
    chart
        .draw_series(id.statics.holds.iter().enumerate().map(|(i, h)| {
            Cross::new(
                (i as f64, (h.nominal_error_m() * 1e3).max(1e-4)),
                5,
                RGBColor(214, 39, 40),
            )
        }))?
        .label("given configuration")
        .legend(|(x, y)| Cross::new((x, y), 5, RGBColor(214, 39, 40)));
    chart
        .draw_series(id.statics.holds.iter().enumerate().map(|(i, h)| {
            Circle::new(
                (i as f64, (h.error_m() * 1e3).max(1e-4)),
                4,
                hold_colour(h.fitted).filled(),
            )
        }))?
        .label("identified (blue fitted, green held out)")
        .legend(|(x, y)| Circle::new((x, y), 4, FITTED.filled()));
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .label_font(("sans-serif", 14))
        .draw()?;
    root.present()?;
    Ok(())
}

/// The colour of a fitted hold in the plots.
const FITTED: RGBColor = RGBColor(31, 119, 180);

/// A hold's colour in the plots: blue fitted, green held out.
fn hold_colour(fitted: bool) -> RGBColor {
    if fitted {
        FITTED
    } else {
        RGBColor(44, 160, 44)
    }
}
