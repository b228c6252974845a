//! `feedforward`: the feedforward stage (`softarm::node::FeedforwardNode`) over the scenario's
//! trajectory, off the critical path: publishes the setpoint of every control tick on
//! `softarm/setpoint` ahead of time.

use std::process::ExitCode;

use anyhow::Context;
use clap::Parser;
use softarm::pipeline::driver::Driver;
use softarm::pipeline::{self, CommonArgs, RunSetup};

/// The feedforward: for every control tick k the setpoint of trajectory time (k - pre-roll)/rate
/// (the start point held during the 3 s pre-roll), published on softarm/setpoint before the
/// tick, at most --lead ticks ahead.
///
/// Lockstep: follows the rig's clock (softarm/rig) and keeps the setpoints of ticks up to
/// t_k + lead published; exits after the last tick's. Real time: ticks are counted from the
/// run's epoch (SOFTARM_EPOCH_NS, else this process's start); after the trajectory's end it
/// holds its final point, until SIGINT/SIGTERM.
///
/// External runs (a scenario with an `[external]` table): the setpoints follow the goals clients
/// send on softarm/goal, each answered on softarm/goal-status (accepted, or refused with a
/// reason); in lockstep it first waits up to the scenario's wait_for_client_s for a client. In
/// any other run every goal is refused as not external.
#[derive(Debug, Parser)]
#[command(name = "feedforward", version, about, long_about)]
struct Cli {
    #[command(flatten)]
    common: CommonArgs,
    /// How many ticks ahead of the clock setpoints are published (at most 500: the setpoint
    /// service keeps 512 for late subscribers).
    #[arg(long, default_value_t = softarm::node::feedforward::DEFAULT_LEAD,
          value_parser = clap::value_parser!(u64).range(1..=500))]
    lead: u64,
}

fn main() -> ExitCode {
    pipeline::main_with("feedforward", run)
}

fn run() -> anyhow::Result<()> {
    let cli = Cli::parse();
    let setup = RunSetup::load("feedforward", &cli.common).context("loading the run's settings")?;
    // The start point warm-starts the solver, as in the simulation.
    let mut node = setup.feedforward_node();
    let bus = setup.bus()?;
    Driver::new(&bus, &setup).feedforward(&mut node, cli.lead)?;
    Ok(())
}
