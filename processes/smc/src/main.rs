//! `smc`: the control tick (`softarm::node::SmcNode`: sliding mode feedback on the
//! feedforward, the state watchdog and the safe commands) from `softarm/state` and
//! `softarm/setpoint` to `softarm/command`.

use std::process::ExitCode;
use std::time::Duration;

use anyhow::Context;
use clap::Parser;
use softarm::pipeline::driver::Driver;
use softarm::pipeline::{self, CommonArgs, RunSetup};

/// The sliding mode controller: per control tick, the latest tip estimate (softarm/state,
/// extrapolated to the tick) and the tick's setpoint (softarm/setpoint) give one pressure
/// command on softarm/command, carrying the estimate's per-hop stamps.
///
/// Lockstep: for k = 0..=last it waits until it holds the setpoint of t_k and the estimate of
/// tick k, then commands; exits after the last tick. Real time: commands on its timer at the
/// control rate (launch/control.toml) and at once when a new estimate arrives, with the newest
/// setpoint not later than now; silent until it has both an estimate and a setpoint. Its
/// watchdog (in simulated time as in real time): when no usable estimate came for
/// the state timeout (derived from the configured camera rate, see --state-timeout-ms), or one is stale or non-finite, it sends safe commands (flag SAFE) at
/// every tick until a fresh estimate arrives; each outage is logged once and counted.
/// Non-finite setpoints are dropped.
#[derive(Debug, Parser)]
#[command(name = "smc", version, about, long_about)]
struct Cli {
    #[command(flatten)]
    common: CommonArgs,
    /// Time without a usable state estimate after which safe commands are sent, ms. Default:
    /// derived from the configured camera rate (`[camera] rate_hz`, --camera-rate): the
    /// estimator's frame timeout plus 2 control periods (39.5 ms at 120 Hz; see
    /// `softarm::node::watchdog::Timeouts`).
    #[arg(long, value_name = "MS")]
    state_timeout_ms: Option<u64>,
}

fn main() -> ExitCode {
    pipeline::main_with("smc", run)
}

fn run() -> anyhow::Result<()> {
    let cli = Cli::parse();
    let setup = RunSetup::load("smc", &cli.common).context("loading the run's settings")?;
    let mut node = setup
        .smc_node(cli.state_timeout_ms.map_or(setup.timeouts().state, |ms| {
            Duration::from_millis(ms.max(1))
        }))
        .context("building the controller")?;
    let bus = setup.bus()?;
    Driver::new(&bus, &setup).smc(&mut node)?;
    Ok(())
}
