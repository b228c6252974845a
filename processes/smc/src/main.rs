//! `smc`: the control tick (`softarm::node::SmcNode`: sliding mode feedback on the
//! feedforward, the state watchdog and the safe commands) from `softarm/state` and
//! `softarm/setpoint` to `softarm/command`.

use std::process::ExitCode;
use std::time::Duration;

use anyhow::Context;
use clap::Parser;
use softarm::node::smc::DEFAULT_STATE_TIMEOUT;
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
/// --state-timeout-ms, or one is stale or non-finite, it sends safe commands (flag SAFE) at
/// every tick until a fresh estimate arrives; each outage is logged once and counted.
/// Non-finite setpoints are dropped.
#[derive(Debug, Parser)]
#[command(name = "smc", version, about, long_about)]
struct Cli {
    #[command(flatten)]
    common: CommonArgs,
    /// Time without a usable state estimate after which safe commands are sent, ms (the
    /// camera's frames come every 8.3 ms at 120 Hz).
    #[arg(long, default_value_t = DEFAULT_STATE_TIMEOUT.as_millis() as u64, value_name = "MS")]
    state_timeout_ms: u64,
}

fn main() -> ExitCode {
    pipeline::main_with("smc", run)
}

fn run() -> anyhow::Result<()> {
    let cli = Cli::parse();
    let setup = RunSetup::load("smc", &cli.common).context("loading the run's settings")?;
    let mut node = setup
        .smc_node(Duration::from_millis(cli.state_timeout_ms.max(1)))
        .context("building the controller")?;
    let bus = setup.bus()?;
    Driver::new(&bus, &setup).smc(&mut node)?;
    Ok(())
}
