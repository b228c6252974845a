//! The `softarm` command: plant simulation, the offline closed-loop simulation, benchmarks,
//! reports and exports of run logs.

mod bench;
mod bench_chain;
mod bench_pipeline;
mod config_cmd;
mod export;
mod identify;
mod margins;
mod mcap_export;
mod plant_cmd;
mod report;
mod report_table;
mod robustness;
mod simulate;
mod top;
mod topics;

use std::path::PathBuf;

use anyhow::Context;
use clap::{Args, Parser, Subcommand};
use softarm::config::Params;

/// softarm: sliding mode control with contact-aware feedforward for a hydraulic soft arm.
///
/// Units are SI throughout: metres, seconds, pascals (gauge), newtons. The base frame has its
/// origin at the arm's mount and z pointing down, along gravity.
///
/// softarm prints its results on standard output (or the files given) and its errors on
/// standard error; it installs no log. The pipeline's processes and softarm-launch log to
/// standard error as `RUST_LOG` selects (README, "Logging").
#[derive(Debug, Parser)]
#[command(name = "softarm", version, about, long_about)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

/// The arm's parameters, for the commands that use them.
#[derive(Debug, Args)]
pub(crate) struct ConfigArgs {
    /// Parameter file (arm, plant, contact, actuator, camera, feedforward); default: the
    /// project's launch/arm.toml, compiled in.
    #[arg(long, value_name = "FILE")]
    pub(crate) config: Option<PathBuf>,
}

/// The arm's parameters and the simulated plant's own, for the commands that run a plant.
#[derive(Debug, Args)]
pub(crate) struct PlantParamArgs {
    #[command(flatten)]
    pub(crate) config: ConfigArgs,
    /// The plant's own parameter file (the keys of --config): the plant runs on it while the
    /// controller keeps --config (a real arm never matches its model).
    #[arg(long, value_name = "FILE")]
    pub(crate) plant_config: Option<PathBuf>,
    /// The plant model, overriding `[plant] model` of the plant's parameters: "pcc" (the
    /// controller's model family) or "cosserat" (an independent Cosserat rod).
    #[arg(long, value_enum, value_name = "MODEL")]
    pub(crate) plant: Option<softarm::config::PlantModel>,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Run the simulated plant from rest with constant chamber pressures and print where the
    /// tip settles.
    Plant {
        #[command(flatten)]
        params: PlantParamArgs,
        #[command(flatten)]
        args: plant_cmd::PlantArgs,
    },
    /// Run a scenario closed-loop in one process (plant, actuator, camera, estimator,
    /// feedforward, controller) and print its error table beside the paper's.
    Simulate {
        #[command(flatten)]
        params: PlantParamArgs,
        #[command(flatten)]
        args: simulate::SimulateArgs,
    },
    /// Measure the closed loop's gain and phase margins in simulation, one direction of tip
    /// force at a time, by a stepped-sine injection at the command, at the final poses of
    /// scenarios, on both plants; print them against >= 6 dB and >= 30 deg (exit 0 either way).
    Margins {
        #[command(flatten)]
        params: PlantParamArgs,
        #[command(flatten)]
        args: margins::MarginsArgs,
    },
    /// Measure the pipeline's critical-path latency in real time beside a bare iceoryx2 chain
    /// and a Unix domain socket chain of the same shape, the lockstep throughput, the cost of
    /// tracing spans, and the cost of the model's computations (medians and p99).
    Bench {
        #[command(flatten)]
        params: PlantParamArgs,
        #[command(flatten)]
        args: bench::BenchArgs,
    },
    /// One process of a benchmark chain (started by `softarm bench`).
    #[command(hide = true)]
    BenchHop(bench_chain::HopArgs),
    /// Plot a run log like the paper's figures (arm shape, curvature, tip, error, pressures;
    /// PNG and SVG) and write its metrics as markdown (report.md).
    Report {
        #[command(flatten)]
        params: ConfigArgs,
        #[command(flatten)]
        args: report::ReportArgs,
    },
    /// Write every tick of a run log as CSV, one header row naming each column with its unit
    /// (--csv), and/or a recorder's samples as MCAP for Foxglove and PlotJuggler (--mcap).
    Export(export::ExportArgs),
    /// List the services of a running pipeline with their publishers and subscribers (node
    /// names and pids).
    List(topics::ListArgs),
    /// Print the samples of a running pipeline's service as they arrive, decoded (`field:
    /// value` blocks, or one JSON object a line to a file or `-` with --json FILE).
    Echo(topics::EchoArgs),
    /// Print the rate and lost samples of a running pipeline's service, one line per window.
    Hz(topics::HzArgs),
    /// A live view of a running pipeline: stages (state, pid, CPU %), services (rate, lost),
    /// latency per hop, tip error, pressures with their limits, safe state, scenario progress;
    /// --once prints one frame as plain text.
    Top {
        #[command(flatten)]
        params: ConfigArgs,
        #[command(flatten)]
        args: top::TopArgs,
    },
    /// Print the error table (as `softarm simulate` does) and the latency summary of a run
    /// log, e.g. the pipeline recorder's.
    ReportTable(report_table::ReportTableArgs),
    /// The mismatch sweep: draw plant and camera mismatches from a documented family
    /// (shared/docs/robustness.md), run the scenarios in the in-process simulation with the
    /// controller's nominal settings, and report the error percentiles and the failures
    /// (divergence, safe-state outage, saturation); shards for batch schedulers.
    Robustness {
        #[command(flatten)]
        params: PlantParamArgs,
        #[command(flatten)]
        args: robustness::RobustnessArgs,
    },
    /// Fit the arm's parameters (modulus, solid and chamber areas, chamber angles, the
    /// controller model's per-section moduli, solid areas and mass split, the actuator's lag,
    /// rate limit and hysteresis) to the settled holds and pressure traces of its runs, with
    /// 95 % intervals and held-out predictions; write them as a parameter file for --config
    /// (README, "A new arm").
    Identify {
        #[command(flatten)]
        params: ConfigArgs,
        #[command(flatten)]
        args: identify::IdentifyArgs,
    },
    /// Remove the shared-memory and iceoryx2 files a run with the given prefix left behind.
    Cleanup(report_table::CleanupArgs),
    /// The effective settings: `softarm config show [params|plant|control]` prints them as
    /// TOML (the defaults compiled in, or the files given) that loads back with --config,
    /// --plant-config or --control.
    Config(config_cmd::ConfigCmdArgs),
}

fn load_params(path: Option<&PathBuf>) -> anyhow::Result<Params> {
    match path {
        Some(p) => {
            Params::load(p).with_context(|| format!("loading parameters from {}", p.display()))
        }
        None => Ok(Params::default_arm()),
    }
}

/// The parameters of `--config` with the plant's own of `--plant-config` and `--plant`.
pub(crate) fn load_all_params(p: &PlantParamArgs) -> anyhow::Result<Params> {
    let plant_config = p
        .plant_config
        .as_ref()
        .map(|p| load_params(Some(p)))
        .transpose()?;
    Ok(load_params(p.config.config.as_ref())?.with_plant(plant_config, p.plant))
}

fn main() -> std::process::ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Plant { params, args } => {
            load_all_params(&params).and_then(|p| plant_cmd::run(&p, &args))
        }
        Command::Bench { params, args } => {
            load_all_params(&params).and_then(|p| bench::run(&p, &args))
        }
        Command::BenchHop(args) => bench_chain::hop(&args),
        Command::Simulate { params, args } => {
            load_all_params(&params).and_then(|p| simulate::run(&p, &args))
        }
        Command::Margins { params, args } => {
            load_all_params(&params).and_then(|p| margins::run(&p, &args))
        }
        Command::Report { params, args } => {
            load_params(params.config.as_ref()).and_then(|p| report::run(&p, &args))
        }
        Command::Export(args) => export::run(&args),
        Command::List(args) => topics::list(&args),
        Command::Echo(args) => topics::echo(&args),
        Command::Hz(args) => topics::hz(&args),
        Command::Top { params, args } => {
            load_params(params.config.as_ref()).and_then(|p| top::run(&p, &args))
        }
        Command::ReportTable(args) => report_table::run(&args),
        Command::Cleanup(args) => report_table::cleanup(&args),
        Command::Config(args) => config_cmd::run(&args),
        Command::Robustness { params, args } => {
            load_all_params(&params).and_then(|p| robustness::run(&p, &args))
        }
        Command::Identify { params, args } => {
            load_params(params.config.as_ref()).and_then(|p| identify::run(&p, &args))
        }
    };
    match result {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("softarm: error: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}
