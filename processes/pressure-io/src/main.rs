//! `pressure-io`: the only process that talks to the actuators (`softarm::node::PressureIoNode`).
//! Clamps every command of `softarm/command` to [p_min, p_max] itself (counting clamps), writes
//! it to its valves and reports what it wrote on `softarm/applied`; goes to safe pressures when
//! commands stop.

mod latency;
mod serial;

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

use anyhow::{Context, bail};
use clap::{Parser, ValueEnum};
use softarm::node::{SafePressure, SimValves, Valves};
use softarm::pipeline::driver::Driver;
use softarm::pipeline::{self, CommonArgs, RunSetup};
use softarm::services::{Bus, LatencyService};

use crate::latency::LatencyReport;

/// The actuator backend.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
enum Backend {
    /// Publish on softarm/applied for rig-sim (the simulated valves).
    Sim,
    /// The valve microcontroller on a serial port ([serial] of the rig file; protocol in
    /// README.md), real time only; publishes the measured pressures it reads back.
    Serial,
}

/// The pressure I/O: clamps each command of softarm/command to the arm's [p_min, p_max]
/// (launch/arm.toml), counts the clamped chambers, writes the pressures to the backend and
/// publishes them on softarm/applied.
///
/// Safe state: in real time it starts in it; it writes the safe pressures (--safe: hold the
/// last valid command, or a fixed pressure) flagged "safe state" when no command has arrived
/// for --command-timeout-ms, when a command is non-finite, stale (stamped more than the
/// timeout before or after now) or a safe command of the smc (in simulated time as in real
/// time), and on SIGINT/SIGTERM before exiting. Each outage is logged once with its cause and
/// counted. Lockstep: one applied sample per command; exits after the last tick.
#[derive(Debug, Parser)]
#[command(name = "pressure-io", version, about, long_about)]
struct Cli {
    #[command(flatten)]
    common: CommonArgs,
    /// Actuator backend.
    #[arg(long, value_enum, default_value = "sim")]
    backend: Backend,
    /// Safe pressures: `hold` (the last valid command) or a pressure in Pa for every chamber
    /// (clamped to the limits).
    #[arg(long, default_value = "hold", value_name = "hold|PA")]
    safe: SafePressure,
    /// Time without a good command after which the safe pressures are written, ms; also the
    /// largest age of a command written. Default: 10 control periods (10 ms at 1 kHz; see
    /// `softarm::node::watchdog::Timeouts`).
    #[arg(long, value_name = "MS")]
    command_timeout_ms: Option<u64>,
    /// Rig settings file, for --backend serial (default: launch/rig.toml, compiled in).
    #[arg(long, value_name = "FILE")]
    rig_config: Option<PathBuf>,
    /// Period of the latency summary (published on softarm/latency and logged; once more at
    /// exit), s: wall time in real time, simulated time in lockstep.
    #[arg(long, default_value_t = 2.0, value_name = "S")]
    latency_every_s: f64,
    /// Watch the launcher's heartbeat (softarm/heartbeat): when none has come for MS ms, write
    /// the safe pressures and exit with an error. Real time only; the launcher passes 100. A
    /// pressure-io run by hand has no watch.
    #[arg(long, value_name = "MS", value_parser = clap::value_parser!(u64).range(1..))]
    launcher_heartbeat_ms: Option<u64>,
}

fn main() -> ExitCode {
    pipeline::main_with("pressure-io", run)
}

fn run() -> anyhow::Result<()> {
    let cli = Cli::parse();
    if !(cli.latency_every_s.is_finite() && cli.latency_every_s > 0.0) {
        bail!(
            "--latency-every-s must be a positive number of seconds, got {}",
            cli.latency_every_s
        );
    }
    let setup = RunSetup::load("pressure-io", &cli.common).context("loading the run's settings")?;
    if cli.launcher_heartbeat_ms.is_some() && setup.clock.is_lockstep() {
        bail!("--launcher-heartbeat-ms runs in real time only (a lockstep run has no heartbeat)");
    }
    match cli.backend {
        Backend::Sim => drive(&cli, &setup, SimValves),
        Backend::Serial => {
            if setup.clock.is_lockstep() {
                bail!(
                    "--backend serial runs in real time only (a real device has no simulated clock)"
                );
            }
            let rig = softarm::rig::config::RigSettings::load_or_default(cli.rig_config.as_deref())
                .context("loading the rig settings")?;
            drive(&cli, &setup, serial::SerialBackend::open(&rig.serial)?)
        }
    }
}

/// Runs the node over `valves`.
fn drive<V: Valves>(cli: &Cli, setup: &RunSetup, valves: V) -> anyhow::Result<()> {
    let timeout = cli
        .command_timeout_ms
        .map_or(setup.timeouts().command, Duration::from_millis);
    let mut node = setup.pressure_io_node(valves, cli.safe, timeout);
    let bus: Bus = setup.bus()?;
    let mut latency = LatencyReport::new(setup.plan.dt_ns, bus.open_sender::<LatencyService>()?)?;
    let every = Duration::from_secs_f64(cli.latency_every_s);
    let heartbeat = cli.launcher_heartbeat_ms.map(Duration::from_millis);
    Driver::new(&bus, setup).pressure_io(&mut node, &mut latency, every, heartbeat)?;
    Ok(())
}
