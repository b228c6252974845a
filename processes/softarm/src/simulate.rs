//! `softarm simulate`: the closed loop in one process, with the paper's numbers beside ours.

use std::io::Write as _;
use std::path::{Path, PathBuf};

use anyhow::{Context, bail};
use clap::Args;
use serde::Serialize;
use softarm::config::Params;
use softarm::control::{ControlConfig, PresetName};
use softarm::scenario::{SCENARIO_NAMES, Scenario};
use softarm::sim::{self, Metrics, RunSpec, Sensing, WindowErrors};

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
    sensing: Sensing,
    /// Gain preset of launch/control.toml: "default" (ours) or "paper" (Table 1, sgn(s)); the
    /// presets the controller switches to by itself (on contact, on lost authority) are not
    /// accepted.
    #[arg(long, default_value = "default", value_name = "default|paper")]
    preset: PresetName,
    /// Seed of the camera noise and drops (default: the scenario's seed).
    #[arg(long)]
    seed: Option<u64>,
    /// Controller settings file (default: launch/control.toml, compiled in).
    #[arg(long, value_name = "FILE")]
    control: Option<PathBuf>,
    /// Write the results as JSON (metres, pascals; an error of a window without ticks is
    /// null), `-` for standard output (the table then goes to standard error).
    #[arg(long, value_name = "FILE")]
    json: Option<PathBuf>,
    /// Record every tick to a log (bincode, versioned; mode 0600) for `softarm report` and
    /// `export`, `-` for standard output (the table then goes to standard error). About
    /// 0.35 MB per simulated second.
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

/// Loads a scenario by name or path and refuses one whose trajectory the arm cannot follow
/// ([`Scenario::check_reachable`] with the run's parameters).
fn load_scenario(name: &str, params: &Params) -> anyhow::Result<Scenario> {
    let sc = if SCENARIO_NAMES.contains(&name) {
        Scenario::load_named(name)?
    } else if Path::new(name).exists() {
        Scenario::load(Path::new(name)).with_context(|| format!("loading scenario file {name}"))?
    } else {
        bail!(
            "unknown scenario `{name}`: give one of {} or a scenario file path",
            SCENARIO_NAMES.join(", ")
        )
    };
    sc.check_reachable(&sc.params(params))?;
    Ok(sc)
}

/// Runs one scenario and returns its JSON record (and prints nothing).
pub fn run_one(
    params: &Params,
    control: &ControlConfig,
    scenario: Scenario,
    sensing: Sensing,
    preset: &PresetName,
    seed: Option<u64>,
) -> anyhow::Result<(RunJson, sim::RunResult)> {
    let seed = seed.unwrap_or(scenario.seed);
    let spec = RunSpec {
        scenario: scenario.clone(),
        params: params.clone(),
        control: control.clone(),
        preset: preset.clone(),
        sensing,
        seed,
        vented_start: false,
    };
    let result = sim::run(&spec).with_context(|| format!("simulating {}", scenario.name))?;
    Ok((
        to_json(&scenario, sensing, preset.as_str(), seed, &result.metrics),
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

/// mm with 2 decimals; `-` for an absent figure (NaN: a window without ticks, e.g. the
/// settled part of a run shorter than its start).
fn mm(v: f64) -> String {
    if v.is_nan() {
        "-".into()
    } else {
        format!("{:.2}", v * 1e3)
    }
}

/// The table header.
fn header_text() -> String {
    [
        "errors in mm: mean/peak of |tip - desired| (whole run | settled part; - where the run has no settled part); paper = the paper's figure (mean/peak)",
        "| scenario | sensing | preset | x whole | z whole | x settled | z settled | paper x | paper z | y whole | max p (kPa) | sat % | chatter (kPa) |",
        "|---|---|---|---|---|---|---|---|---|---|---:|---:|---:|",
    ]
    .join("\n")
}

/// Prints the table header.
pub fn print_header() {
    println!("{}", header_text());
}

/// Prints one row.
pub fn print_row(r: &RunJson) {
    println!("{}", row_text(r));
}

/// One row of the table.
fn row_text(r: &RunJson) -> String {
    let e = &r.errors;
    format!(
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
    )
}

/// Runs `softarm simulate`.
pub fn run(params: &Params, args: &SimulateArgs) -> anyhow::Result<()> {
    let control = match &args.control {
        Some(p) => ControlConfig::load(p).with_context(|| format!("loading {}", p.display()))?,
        None => ControlConfig::default_control(),
    };
    softarm::pipeline::check_run_preset(&control, args.preset.as_str())
        .map_err(anyhow::Error::msg)?;
    let sensing = args.sensing;
    let to_stdout = |p: &Option<PathBuf>| p.as_deref().is_some_and(softarm::record::is_stdout);
    if to_stdout(&args.json) && to_stdout(&args.log) {
        bail!("--json - and --log - both name standard output: give one of them a file");
    }
    // Standard output may carry the JSON or the log: the table goes to standard error then.
    let table_to_stderr = to_stdout(&args.json) || to_stdout(&args.log);
    let show = |text: String| {
        if table_to_stderr {
            eprintln!("{text}");
        } else {
            println!("{text}");
        }
    };
    let mut runs = Vec::new();
    show(header_text());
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
                    load_scenario(name, params)?,
                    s,
                    &args.preset,
                    args.seed,
                ) {
                    Ok((j, _)) => {
                        show(row_text(&j));
                        runs.push(j);
                    }
                    Err(e) => {
                        show(format!(
                            "| {name} | {} | {} | failed: {e:#} |",
                            s.name(),
                            args.preset
                        ));
                        failed.push(format!("{name} ({})", s.name()));
                    }
                }
            }
        }
        if !failed.is_empty() {
            // The runs that finished still reach --json.
            write_json(args, &runs)?;
            bail!(
                "{} of {} runs failed: {}",
                failed.len(),
                2 * SCENARIO_NAMES.len(),
                failed.join(", ")
            );
        }
    } else {
        let name = args.scenario.as_deref().unwrap_or_default();
        let sc = load_scenario(name, params)?;
        let (j, result) = run_one(
            params,
            &control,
            sc.clone(),
            sensing,
            &args.preset,
            args.seed,
        )?;
        show(row_text(&j));
        if let Some(path) = &args.log {
            softarm::record::write_run_log(
                path,
                &sc,
                sensing,
                args.preset.as_str(),
                j.seed,
                &result.ticks,
            )
            .with_context(|| format!("writing log {}", path.display()))?;
        }
        runs.push(j);
    }
    write_json(args, &runs)?;
    Ok(())
}

/// Writes `--json` (a list of runs with `--all`, else the one run), if given.
fn write_json(args: &SimulateArgs, runs: &[RunJson]) -> anyhow::Result<()> {
    if let Some(path) = &args.json {
        let mut text = if args.all {
            serde_json::to_string_pretty(&runs)?
        } else {
            serde_json::to_string_pretty(&runs.first())?
        };
        text.push('\n');
        let mut out = softarm::record::create_output(path, false)
            .with_context(|| format!("creating {}", path.display()))?;
        out.write_all(text.as_bytes())
            .and_then(|()| out.flush())
            .with_context(|| format!("writing {}", path.display()))?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Issue 15, item 7: a run shorter than the start of its settled window has no settled
    /// errors: the table prints `-` and the JSON `null`, not 0.
    #[test]
    fn settled_errors_of_a_run_without_a_settled_part_are_absent() {
        let sc = Scenario::load_named("reach").expect("reach");
        // Ticks up to 0.5 s; the settled window of reach starts at 2 s.
        let ticks: Vec<sim::TickRecord> = (0..=500)
            .map(|k| sim::TickRecord {
                t_s: k as f64 * 1e-3,
                desired_m: [0.0, 0.0, 0.56],
                tip_m: [0.001, 0.0, 0.56],
                estimate_m: [0.0; 3],
                command_pa: [1e5; 6],
                feedforward_pa: [1e5; 6],
                chamber_pa: [1e5; 6],
                q_plant: vec![0.1; 12],
                saturated: false,
                contact: false,
                contact_force_n: [0.0; 3],
            })
            .collect();
        let m = sim::metrics(&ticks, sc.settled_window_s());
        assert!(m.settled.x.is_absent() && m.settled.z.is_absent());
        assert!(!m.whole.x.is_absent());
        let j = to_json(&sc, Sensing::Ideal, "default", 7, &m);
        let v = serde_json::to_value(&j).expect("json");
        assert!(v["errors"]["settled"]["x"]["mean_abs"].is_null(), "{v}");
        assert!(v["errors"]["settled"]["z"]["peak_abs"].is_null(), "{v}");
        assert!(
            (v["errors"]["whole"]["x"]["mean_abs"]
                .as_f64()
                .unwrap_or(0.0)
                - 1e-3)
                .abs()
                < 1e-12
        );
        let row = row_text(&j);
        let cells: Vec<&str> = row.split('|').map(str::trim).collect();
        assert_eq!((cells[6], cells[7]), ("-/-", "-/-"), "{row}");
        assert_eq!(cells[4], "1.00/1.00", "{row}");
    }
}
