//! `rig-sim`: the simulated rig (`softarm::node::RigNode`). Steps the plant of
//! `Scenario::start_plant` under the pressures that pressure-io applied (`softarm/applied`) and
//! publishes its truth on `softarm/rig`. In lockstep it is the clock: it publishes
//! `RigState(t_k)` and steps `dt` only when the applied pressure of tick `k` has arrived.

use std::process::ExitCode;

use anyhow::Context;
use clap::Parser;
use softarm::pipeline::driver::Driver;
use softarm::pipeline::{self, CommonArgs, RunSetup};

/// The simulated rig: the plant (arm, actuator, contact, disturbance of the scenario) from rest
/// at the start pose (with --vented-start: hanging at rest under vented valves), stepped under
/// the applied pressures; publishes softarm/rig.
///
/// Lockstep: waits until every stage is connected, then for k = 0..=last publishes the state at
/// t_k and waits for the applied pressure of tick k before stepping 1/rate; exits after the
/// last tick. Real time: steps 1/rate on a timer with the latest applied pressure read at the
/// step (the start pressure before the first), publishing each state, until SIGINT/SIGTERM.
#[derive(Debug, Parser)]
#[command(name = "rig-sim", version, about, long_about)]
struct Cli {
    #[command(flatten)]
    common: CommonArgs,
}

fn main() -> ExitCode {
    pipeline::main_with("rig-sim", run)
}

fn run() -> anyhow::Result<()> {
    let cli = Cli::parse();
    let setup = RunSetup::load("rig-sim", &cli.common).context("loading the run's settings")?;
    let mut node = setup.rig_node().context("starting the plant")?;
    let bus = setup.bus()?;
    Driver::new(&bus, &setup).rig(&mut node)?;
    Ok(())
}
