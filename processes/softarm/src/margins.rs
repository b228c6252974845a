//! `softarm margins`: the closed loop's gain and phase margins, measured in simulation by a
//! stepped-sine injection at the command (softarm::margins; shared/docs/model.md, "Stability
//! margins").

use std::io::Write as _;
use std::path::{Path, PathBuf};

use anyhow::{Context, bail};
use clap::Args;
use serde::Serialize;
use softarm::config::{Params, PlantModel};
use softarm::control::{ControlConfig, PresetName};
use softarm::margins::{
    self, Crossover, Direction, LoopResult, LoopSetup, REQUIRED_GAIN_MARGIN_DB,
    REQUIRED_PHASE_MARGIN_DEG, SweepSettings,
};
use softarm::scenario::{SCENARIO_NAMES, Scenario};
use softarm::sim::Sensing;

/// Arguments of `softarm margins`.
#[derive(Debug, Args)]
pub struct MarginsArgs {
    /// The plants, comma separated (each overrides --plant).
    #[arg(
        long,
        value_enum,
        value_delimiter = ',',
        default_value = "pcc,cosserat"
    )]
    plants: Vec<PlantModel>,
    /// The poses, comma separated: each the pose where a scenario ends (its final hold), held
    /// from the start; a scenario name or file path (free of obstacles and disturbances).
    #[arg(long, value_delimiter = ',', default_value = "reach,track")]
    poses: Vec<String>,
    /// The directions of tip force whose loops are measured, one at a time, comma separated.
    #[arg(long, value_enum, value_delimiter = ',', default_value = "x,y,z")]
    directions: Vec<Direction>,
    /// Gain preset of the controller settings: "default" or "paper" (not the ones the controller
    /// switches to by itself).
    #[arg(long, default_value = "default", value_name = "default|paper")]
    preset: PresetName,
    /// Sensing condition.
    #[arg(long, value_enum, default_value = "camera")]
    sensing: Sensing,
    /// Seed of the camera noise and drops (default: each pose's scenario's seed).
    #[arg(long)]
    seed: Option<u64>,
    /// Number of frequencies, log spaced from --f-min-hz to --f-max-hz (2-200).
    #[arg(long, default_value_t = 24)]
    points: usize,
    /// Lowest frequency, Hz.
    #[arg(long, default_value_t = 0.2)]
    f_min_hz: f64,
    /// Highest frequency, Hz (at most a quarter of the control rate's Nyquist frequency).
    #[arg(long, default_value_t = 20.0)]
    f_max_hz: f64,
    /// Injection amplitude along the unit pressure pattern, Pa (no chamber moves by more;
    /// above 0, at most 50000).
    #[arg(long, default_value_t = 10000.0)]
    amplitude_pa: f64,
    /// Measurement window of each point, s: at least this long, and at least 3 whole periods.
    #[arg(long, default_value_t = 6.0)]
    window_s: f64,
    /// Threads running the points (default: the machine's cores); the results do not depend
    /// on it.
    #[arg(long)]
    threads: Option<usize>,
    /// Controller settings file (default: launch/control.toml, compiled in).
    #[arg(long, value_name = "FILE")]
    control: Option<PathBuf>,
    /// Write every loop's points and margins as JSON, `-` for standard output (the table then
    /// goes to standard error).
    #[arg(long, value_name = "FILE")]
    json: Option<PathBuf>,
}

#[derive(Debug, Serialize)]
struct MarginsJson<'a> {
    preset: &'a str,
    sensing: &'static str,
    required_gain_margin_db: f64,
    required_phase_margin_deg: f64,
    settings: &'a SweepSettings,
    loops: &'a [LoopResult],
}

fn load_scenario(name: &str) -> anyhow::Result<Scenario> {
    if SCENARIO_NAMES.contains(&name) {
        Ok(Scenario::load_named(name)?)
    } else if Path::new(name).exists() {
        Scenario::load(Path::new(name)).with_context(|| format!("loading scenario file {name}"))
    } else {
        bail!(
            "unknown pose `{name}`: give a scenario (one of {}) or a scenario file path",
            SCENARIO_NAMES.join(", ")
        )
    }
}

fn crossover(c: Option<Crossover>, unit: &str) -> String {
    match c {
        Some(c) => format!("{:.1} {unit} at {:.2} Hz", c.margin, c.freq_hz),
        None => "none in range".to_string(),
    }
}

fn header_text(settings: &SweepSettings) -> String {
    [
        format!(
            "stability margins by stepped-sine injection at the command: {} points {}-{} Hz, {} Pa, windows >= {} s; pass: |gain margin| >= {REQUIRED_GAIN_MARGIN_DB} dB and phase margin >= {REQUIRED_PHASE_MARGIN_DEG} deg (worst crossover in range)",
            settings.points, settings.f_min_hz, settings.f_max_hz, settings.amplitude_pa, settings.measure_min_s
        ),
        "(u rms before: the command's own RMS along the direction before the injection; sat %, clipped %: the worst point's ticks saturated by the allocation, and beyond the limits or in safe state; fund. %: the least share of the command's response at the injected frequency among the points within 10 dB of |L| = 1)".to_string(),
        "| plant | pose | direction | gain margin | phase margin | pass | u rms before (kPa) | sat % | clipped % | fund. % |".to_string(),
        "|---|---|---|---|---|---|---:|---:|---:|---:|".to_string(),
    ]
    .join("\n")
}

fn row_text(r: &LoopResult) -> String {
    format!(
        "| {} | {} | {} | {} | {} | {} | {:.2} | {:.1} | {:.1} | {:.0} |",
        r.plant.name(),
        r.pose,
        r.direction.name(),
        crossover(r.margins.worst_gain(), "dB"),
        crossover(r.margins.worst_phase(), "deg"),
        if r.pass { "pass" } else { "FAIL" },
        r.pre_rms_pa / 1e3,
        r.max_saturated_fraction * 100.0,
        r.max_clipped_fraction * 100.0,
        r.min_u_fundamental_fraction * 100.0,
    )
}

/// Runs `softarm margins`.
pub fn run(params: &Params, args: &MarginsArgs) -> anyhow::Result<()> {
    let control = match &args.control {
        Some(p) => ControlConfig::load(p).with_context(|| format!("loading {}", p.display()))?,
        None => ControlConfig::default_control(),
    };
    softarm::pipeline::check_run_preset(&control, args.preset.as_str())
        .map_err(anyhow::Error::msg)?;
    if args.plants.is_empty() || args.poses.is_empty() || args.directions.is_empty() {
        bail!("--plants, --poses and --directions each need at least one value");
    }
    if args.threads == Some(0) {
        bail!("--threads must be at least 1");
    }
    let sensing = args.sensing;
    let settings = SweepSettings {
        f_min_hz: args.f_min_hz,
        f_max_hz: args.f_max_hz,
        points: args.points,
        amplitude_pa: args.amplitude_pa,
        measure_min_s: args.window_s,
        ..SweepSettings::default()
    };
    settings.validate(1.0 / control.rate_hz)?;
    let mut loops = Vec::new();
    for plant in &args.plants {
        for pose in &args.poses {
            let sc = load_scenario(pose)?;
            for dir in &args.directions {
                loops.push(
                    LoopSetup::new(
                        params,
                        *plant,
                        &sc,
                        *dir,
                        &control,
                        &args.preset,
                        sensing,
                        args.seed,
                    )
                    .with_context(|| {
                        format!("setting up the {} loop at the {pose} pose", dir.name())
                    })?,
                );
            }
        }
    }
    let threads = args.threads.unwrap_or_else(|| {
        std::thread::available_parallelism().map_or(1, std::num::NonZeroUsize::get)
    });
    let results = margins::measure_loops(&loops, &settings, threads)?;
    let to_stdout = args.json.as_deref().is_some_and(softarm::record::is_stdout);
    let mut table = vec![header_text(&settings)];
    table.extend(results.iter().map(row_text));
    let table = table.join("\n");
    if to_stdout {
        eprintln!("{table}");
    } else {
        println!("{table}");
    }
    if let Some(path) = &args.json {
        let doc = MarginsJson {
            preset: args.preset.as_str(),
            sensing: sensing.name(),
            required_gain_margin_db: REQUIRED_GAIN_MARGIN_DB,
            required_phase_margin_deg: REQUIRED_PHASE_MARGIN_DEG,
            settings: &settings,
            loops: &results,
        };
        let text = serde_json::to_string_pretty(&doc)?;
        if to_stdout {
            let mut out = std::io::stdout().lock();
            writeln!(out, "{text}")?;
        } else {
            std::fs::write(path, text + "\n")
                .with_context(|| format!("writing {}", path.display()))?;
        }
    }
    Ok(())
}
