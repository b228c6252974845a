//! `camera-replay`: replays the marker samples of a recorded run (a recorder's log, or a CSV
//! of `t_s,x,y,z`) on `softarm/marker` at their recorded timing, so that a rig run can be
//! replayed through the pipeline offline (`softarm::node::ReplayNode`; the file is read here).

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Context;
use clap::Parser;
use softarm::node::ReplayNode;
use softarm::pipeline::driver::Driver;
use softarm::pipeline::{self, CommonArgs, RunSetup};

mod source;

/// Replays recorded marker samples on softarm/marker.
///
/// Real time: each sample is published when its recorded publish time (since the recorded
/// run's start) has passed since this run's epoch, with its capture time shifted the same way;
/// samples already late by more than 50 ms when it starts are skipped (counted). Lockstep: at
/// each rig state (tick k) it publishes the samples recorded for that tick (publish time in
/// (t_{k-1}, t_k]), the last one flagged "tick complete", or a "no frame" sample: a lockstep
/// log replayed in lockstep gives the recorded run's markers exactly.
#[derive(Debug, Parser)]
#[command(name = "camera-replay", version, about, long_about)]
struct Cli {
    #[command(flatten)]
    common: CommonArgs,
    /// The recorder's log, or a CSV (`.csv`) of t_s,x,y,z (s since the run's start, m).
    #[arg(long, value_name = "FILE")]
    replay: PathBuf,
}

fn main() -> ExitCode {
    pipeline::main_with("camera-replay", run)
}

fn run() -> anyhow::Result<()> {
    let cli = Cli::parse();
    let setup =
        RunSetup::load("camera-replay", &cli.common).context("loading the run's settings")?;
    let mut node = ReplayNode::new(source::load(&cli.replay)?);
    let bus = setup.bus()?;
    tracing::info!(samples = node.len(), file = %cli.replay.display(), "replaying");
    Driver::new(&bus, &setup).replay(&mut node)?;
    Ok(())
}
