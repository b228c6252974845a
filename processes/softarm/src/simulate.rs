//! `softarm simulate`: the closed loop in one process, with the paper's numbers beside ours.

use std::path::{Path, PathBuf};

use anyhow::{Context, bail};
use clap::{Args, ValueEnum};
use serde::Serialize;
use softarm::config::Params;
use softarm::control::ControlConfig;
use softarm::scenario::{SCENARIO_NAMES, Scenario};
use softarm::sim::{self, Metrics, RunSpec, Sensing, WindowErrors};

/// Sensing condition on the command line.
#[derive(Debug, Clone, Copy, ValueEnum)]
pub enum SensingArg {
    /// The controller gets the true tip position and velocity (the paper's simulation).
    Ideal,
    /// The simulated camera (120 Hz, 0.5 mm noise, 8 ms delay by default) and the estimator.
    Camera,
}

/// Arguments of `softarm simulate`.
#[derive(Debug, Args)]
pub struct SimulateArgs {
    /// Scenario: a name (reach-ff, reach, reach-disturbed, circle, track, swing, collide,
    /// collide-aware) or the path of a scenario TOML file (see shared/docs/scenarios.md).
    #[arg(long, required_unless_present = "all", conflicts_with = "all")]
    scenario: Option<String>,
    /// Run all eight scenarios in both sensing conditions (with --json: a list).
    #[arg(long)]
    all: bool,
    /// Sensing condition.
    #[arg(long, value_enum, default_value = "ideal")]
    sensing: SensingArg,
    /// Gain preset of launch/control.toml: "default" (ours) or "paper" (Table 1, sgn(s)).
    #[arg(long, default_value = "default")]
    preset: String,
    /// Seed of the camera noise and drops (default: the scenario's seed).
    #[arg(long)]
    seed: Option<u64>,
    /// Controller settings file (default: launch/control.toml, compiled in).
    #[arg(long, value_name = "FILE")]
    control: Option<PathBuf>,
    /// Write the results as JSON (metres, pascals).
    #[arg(long, value_name = "FILE")]
    json: Option<PathBuf>,
    /// Record every tick to a log (bincode, versioned) for `softarm report` and `export`.
    #[arg(long, value_name = "FILE")]
    log: Option<PathBuf>,
}

#[derive(Debug, Serialize)]
struct AxisJson {
    mean_abs: f64,
    peak_abs: f64,
}

#[derive(Debug, Serialize)]
struct ErrorsJson {
    x: AxisJson,
    y: AxisJson,
    z: AxisJson,
}

impl From<&WindowErrors> for ErrorsJson {
    fn from(w: &WindowErrors) -> Self {
        let a = |s: &softarm::sim::AxisStats| AxisJson {
            mean_abs: s.mean_abs,
            peak_abs: s.peak_abs,
        };
        Self {
            x: a(&w.x),
            y: a(&w.y),
            z: a(&w.z),
        }
    }
}

#[derive(Debug, Serialize)]
struct ErrorWindows {
    whole: ErrorsJson,
    settled: ErrorsJson,
}

#[derive(Debug, Serialize)]
struct PaperJson {
    figure: String,
    condition: String,
    x: AxisJson,
    z: AxisJson,
}

/// One run's JSON record.
#[derive(Debug, Serialize)]
pub struct RunJson {
    scenario: String,
    sensing: String,
    preset: String,
    seed: u64,
    duration_s: f64,
    errors: ErrorWindows,
    relative: RelativeJson,
    paper: PaperJson,
    max_pressure_pa: f64,
    saturated_fraction: f64,
    chatter_rms_pa: f64,
    peak_contact_force_n: f64,
}

#[derive(Debug, Serialize)]
struct RelativeJson {
    note: &'static str,
    x: [f64; 2],
    y: [f64; 2],
    z: [f64; 2],
}

fn load_scenario(name: &str) -> anyhow::Result<Scenario> {
    if SCENARIO_NAMES.contains(&name) {
        Ok(Scenario::load_named(name)?)
    } else if Path::new(name).exists() {
        Scenario::load(Path::new(name)).with_context(|| format!("loading scenario file {name}"))
    } else {
        bail!(
            "unknown scenario `{name}`: give one of {} or a scenario file path",
            SCENARIO_NAMES.join(", ")
        )
    }
}

/// Runs one scenario and returns its JSON record (and prints nothing).
pub fn run_one(
    params: &Params,
    control: &ControlConfig,
    scenario: Scenario,
    sensing: Sensing,
    preset: &str,
    seed: Option<u64>,
) -> anyhow::Result<(RunJson, sim::RunResult)> {
    let seed = seed.unwrap_or(scenario.seed);
    let spec = RunSpec {
        scenario: scenario.clone(),
        params: params.clone(),
        control: control.clone(),
        preset: preset.to_string(),
        sensing,
        seed,
    };
    let result = sim::run(&spec).with_context(|| format!("simulating {}", scenario.name))?;
    Ok((
        to_json(&scenario, sensing, preset, seed, &result.metrics),
        result,
    ))
}

/// The JSON record (and table row) of a run of `sc` with metrics `m`.
pub fn to_json(sc: &Scenario, sensing: Sensing, preset: &str, seed: u64, m: &Metrics) -> RunJson {
    RunJson {
        scenario: sc.name.clone(),
        sensing: sensing.name().into(),
        preset: preset.into(),
        seed,
        duration_s: sc.duration_s,
        errors: ErrorWindows {
            whole: (&m.whole).into(),
            settled: (&m.settled).into(),
        },
        relative: RelativeJson {
            note: "[mean, peak] abs error / largest |desired coordinate| of the run",
            x: m.relative[0],
            y: m.relative[1],
            z: m.relative[2],
        },
        paper: PaperJson {
            figure: sc.paper_figure.clone(),
            condition: format!("{:?}", sc.paper.condition).to_lowercase(),
            x: AxisJson {
                mean_abs: sc.paper.x.mean_abs,
                peak_abs: sc.paper.x.peak_abs,
            },
            z: AxisJson {
                mean_abs: sc.paper.z.mean_abs,
                peak_abs: sc.paper.z.peak_abs,
            },
        },
        max_pressure_pa: m.max_pressure_pa,
        saturated_fraction: m.saturated_fraction,
        chatter_rms_pa: m.chatter_rms_pa,
        peak_contact_force_n: m.peak_contact_force_n,
    }
}

fn mm(v: f64) -> String {
    format!("{:.2}", v * 1e3)
}

/// Prints the table header.
pub fn print_header() {
    println!(
        "errors in mm: mean/peak of |tip - desired| (whole run | settled part); paper = the paper's figure (mean/peak)"
    );
    println!(
        "| scenario | sensing | preset | x whole | z whole | x settled | z settled | paper x | paper z | y whole | max p (kPa) | sat % | chatter (kPa) |"
    );
    println!("|---|---|---|---|---|---|---|---|---|---|---:|---:|---:|");
}

/// Prints one row.
pub fn print_row(r: &RunJson) {
    let e = &r.errors;
    println!(
        "| {} | {} | {} | {}/{} | {}/{} | {}/{} | {}/{} | {}/{} ({}) | {}/{} | {}/{} | {:.0} | {:.1} | {:.2} |",
        r.scenario,
        r.sensing,
        r.preset,
        mm(e.whole.x.mean_abs),
        mm(e.whole.x.peak_abs),
        mm(e.whole.z.mean_abs),
        mm(e.whole.z.peak_abs),
        mm(e.settled.x.mean_abs),
        mm(e.settled.x.peak_abs),
        mm(e.settled.z.mean_abs),
        mm(e.settled.z.peak_abs),
        mm(r.paper.x.mean_abs),
        mm(r.paper.x.peak_abs),
        r.paper.condition,
        mm(r.paper.z.mean_abs),
        mm(r.paper.z.peak_abs),
        mm(e.whole.y.mean_abs),
        mm(e.whole.y.peak_abs),
        r.max_pressure_pa / 1e3,
        r.saturated_fraction * 100.0,
        r.chatter_rms_pa / 1e3,
    );
}

/// Runs `softarm simulate`.
pub fn run(params: &Params, args: &SimulateArgs) -> anyhow::Result<()> {
    let control = match &args.control {
        Some(p) => ControlConfig::load(p).with_context(|| format!("loading {}", p.display()))?,
        None => ControlConfig::default_control(),
    };
    control.preset(&args.preset).map_err(anyhow::Error::msg)?;
    let sensing = match args.sensing {
        SensingArg::Ideal => Sensing::Ideal,
        SensingArg::Camera => Sensing::Camera,
    };
    let mut runs = Vec::new();
    print_header();
    if args.all {
        if args.log.is_some() {
            bail!("--log records one run: use it with --scenario, not --all");
        }
        // A run that fails (the plant diverged) gets its row with the reason; the table goes
        // on, and the command fails at the end.
        let mut failed = Vec::new();
        for s in [Sensing::Ideal, Sensing::Camera] {
            for name in SCENARIO_NAMES {
                match run_one(
                    params,
                    &control,
                    Scenario::load_named(name)?,
                    s,
                    &args.preset,
                    args.seed,
                ) {
                    Ok((j, _)) => {
                        print_row(&j);
                        runs.push(j);
                    }
                    Err(e) => {
                        println!(
                            "| {name} | {} | {} | failed: {e:#} |",
                            s.name(),
                            args.preset
                        );
                        failed.push(format!("{name} ({})", s.name()));
                    }
                }
            }
        }
        if !failed.is_empty() {
            if let Some(path) = &args.json {
                std::fs::write(path, serde_json::to_string_pretty(&runs)?)
                    .with_context(|| format!("writing {}", path.display()))?;
            }
            bail!(
                "{} of {} runs failed: {}",
                failed.len(),
                2 * SCENARIO_NAMES.len(),
                failed.join(", ")
            );
        }
    } else {
        let name = args.scenario.as_deref().unwrap_or_default();
        let sc = load_scenario(name)?;
        let (j, result) = run_one(
            params,
            &control,
            sc.clone(),
            sensing,
            &args.preset,
            args.seed,
        )?;
        print_row(&j);
        if let Some(path) = &args.log {
            softarm::record::write_run_log(path, &sc, sensing, &args.preset, j.seed, &result.ticks)
                .with_context(|| format!("writing log {}", path.display()))?;
        }
        runs.push(j);
    }
    if let Some(path) = &args.json {
        let text = if args.all {
            serde_json::to_string_pretty(&runs)?
        } else {
            serde_json::to_string_pretty(&runs[0])?
        };
        std::fs::write(path, text).with_context(|| format!("writing {}", path.display()))?;
    }
    Ok(())
}
